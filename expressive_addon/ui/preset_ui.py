"""Preset menu and operators (Blender's preset menus over JSON presets)."""

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from ..blender.compositor import setup
from ..blender.pipeline import presets


class EXPRESSIVE_MT_presets(bpy.types.Menu):
    """Looks that set the descriptor, the line layers and a shading style at once"""
    bl_label = "Expressive Presets"
    bl_idname = "EXPRESSIVE_MT_presets"

    def draw(self, context):
        self.path_menu(presets.search_dirs(), "expressive.preset_apply",
                       filter_ext=lambda ext: ext.lower() == ".json",
                       display_name=lambda name: bpy.path.display_name(name, title_case=False))


class EXPRESSIVE_OT_preset_apply(bpy.types.Operator):
    """Apply a preset: Expressive settings and line layers of the scene, and its shading style on
    copies of the selected meshes' materials"""
    bl_idname = "expressive.preset_apply"
    bl_label = "Apply Expressive Preset"
    bl_options = {'REGISTER', 'UNDO'}

    filepath: StringProperty(name="Preset File", subtype='FILE_PATH',
                             description="The preset's JSON file", options={'SKIP_SAVE'})
    menu_idname: StringProperty(options={'HIDDEN', 'SKIP_SAVE'})   # passed by path_menu
    apply_style: BoolProperty(name="Style Selected Meshes", default=True,
                              description="Also give the selected meshes the preset's shading "
                                          "style (their materials are copied, never changed)")
    form: EnumProperty(
        name="Style Form", default='AUTO',
        description="Where the preset's shading style goes when it has a deferred (compositor) form",
        items=[('AUTO', "Deferred if Compositing",
                "The deferred form where the scene renders through Expressive Compositing, "
                "else materials"),
               ('DEFERRED', "Deferred (Compositor)",
                "The scene's Deferred Style, on the render's own lights (sets up Expressive "
                "Compositing if needed: it adds nodes and changes none of yours); materials "
                "stay as they are"),
               ('MATERIAL', "Materials", "Copies of the selected meshes' materials, as before")])

    def execute(self, context):
        try:
            preset = presets.load(self.filepath)
        except ValueError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        objects = [o for o in context.selected_objects if o.type == 'MESH'] if self.apply_style else []
        deferred = self.apply_style and presets.uses_deferred(context.scene, preset, self.form)
        try:
            made = presets.apply(context.scene, preset, objects,
                                 form=self.form if self.apply_style else 'MATERIAL')
        except ValueError as exc:          # SetupError: the scene cannot be set up
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        msg = "Preset %r: %d line layer(s)" % (preset.name, len(preset.lines))
        if deferred:
            msg += ", deferred %s in the compositor (materials unchanged)" % (
                setup.deferred_label(context.scene.expressive.deferred_style))
        elif preset.style and self.apply_style:
            msg += ", style on %d material slot(s)%s" % (
                len(made), "" if objects else " (select meshes to style them)")
        self.report({'INFO'}, msg)
        return {'FINISHED'}


class EXPRESSIVE_OT_preset_save(bpy.types.Operator):
    """Save the scene's Expressive settings and line layers as a preset of your own"""
    bl_idname = "expressive.preset_save"
    bl_label = "Save Expressive Preset"
    bl_options = {'REGISTER'}

    name: StringProperty(name="Name", description="Preset name", default="My look")
    overwrite: BoolProperty(name="Overwrite", default=False,
                            description="Replace a preset of yours that has this name")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        try:
            preset = presets.from_scene(context.scene, self.name)
        except ValueError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        folder = presets.user_dir(create=True)
        path = os.path.join(folder, presets.file_name(self.name))
        if os.path.exists(path) and not self.overwrite:
            self.report({'ERROR'}, "A preset %r exists (%s): enable Overwrite to replace it"
                        % (self.name, path))
            return {'CANCELLED'}
        from ..core import presets as core_presets
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(core_presets.dumps(preset))
        os.replace(tmp, path)
        self.report({'INFO'}, "Saved preset %r to %s" % (self.name, path))
        return {'FINISHED'}


CLASSES = (EXPRESSIVE_MT_presets, EXPRESSIVE_OT_preset_apply, EXPRESSIVE_OT_preset_save)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
