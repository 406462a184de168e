"""Set Up Expressive Compositing: the operator and its panel."""

import bpy

from ..blender.compositor import groups, live, setup
from ..blender.shading import materials
from .panels import _RenderPanel


class EXPRESSIVE_OT_setup_compositing(bpy.types.Operator):
    """Add the Expressive descriptor and one lines node per line layer to this scene's
    compositor, before its output, and turn on the passes and the viewport compositor. Your
    own nodes and links stay as they are; F12, Ctrl+F12 and blender -b then render the lines
    inside every frame, with no add-on needed on the render machine"""
    bl_idname = "expressive.setup_compositing"
    bl_label = "Set Up Expressive Compositing"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        scene = context.scene
        try:
            res = setup.setup(scene)
        except setup.SetupError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        for w in res["warnings"]:
            self.report({'WARNING'}, w)
        for obj, style in res.get("moved", ()):
            self.report({'INFO'}, "Object %r: its %s material is now the scene's deferred %s "
                                  "(its original materials are back), so Blender's own frames "
                                  "show it" % (obj, materials.style_label(style),
                                               setup.deferred_label(scene.expressive.deferred_style)))
        self.report({'INFO'}, "Expressive compositing: descriptor and %d line node(s) in %s%s" % (
            len(res["lines"]), "a new compositor tree" if res["created"] else "your compositor tree",
            "; viewport compositor on in %d view(s)" % res["views"] if res["views"] else ""))
        if res.get("views_off"):
            self.report({'INFO'}, "%d 3D view(s) left without the viewport compositor: %s"
                        % (res["views_off"], setup.NO_PASSES_WHY))
        return {'FINISHED'}


class EXPRESSIVE_OT_remove_compositing(bpy.types.Operator):
    """Take the Expressive nodes out of this scene's compositor again (your nodes stay) and let
    the output read what fed them"""
    bl_idname = "expressive.remove_compositing"
    bl_label = "Remove Expressive Compositing"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and setup.is_set_up(context.scene)

    def execute(self, context):
        try:
            setup.remove(context.scene)
        except setup.SetupError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, "Expressive nodes removed from the compositor")
        return {'FINISHED'}


class EXPRESSIVE_PT_compositing(_RenderPanel, bpy.types.Panel):
    bl_label = "Compositor"
    bl_idname = "EXPRESSIVE_PT_compositing"
    bl_parent_id = "EXPRESSIVE_PT_main"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        on = setup.is_set_up(scene)
        col = layout.column(align=True)
        if on:
            col.label(text="Lines and descriptor render inside every frame", icon='CHECKMARK')
        else:
            col.label(text="Render the lines inside Blender's own frames:", icon='NODE_COMPOSITING')
        problems = setup.check(scene)
        err = live.last_error(scene)
        if err:
            problems.append(('ERROR', "The last update of the Expressive nodes failed (tried again "
                                      "at the next change): " + err))
        for level, msg in problems:
            col.label(text=msg if len(msg) < 90 else msg[:87] + "...",
                      icon='ERROR' if level == 'ERROR' else 'INFO')
        if on and setup.cycles_views(scene):
            col.label(text="Cycles views: no live lines (no Cycles passes in the viewport; F12 "
                           "has them)", icon='INFO')
        others = setup.sharing(scene)
        if others:              # a 5.x tree used by several scenes: one of them drives it
            col.label(text="Tree shared with %s: only the scene that set it up drives its "
                           "Expressive nodes" % ", ".join(repr(o.name) for o in others), icon='INFO')
        st = scene.expressive
        box = layout.column()
        box.use_property_split = True
        box.prop(st, "deferred_style")
        for name in setup.DEFERRED_SETTINGS.get(st.deferred_style, ()):
            box.prop(st, name)
        row = layout.row(align=True)
        row.operator(EXPRESSIVE_OT_setup_compositing.bl_idname,
                     text="Update Expressive Compositing" if on else None, icon='NODE_COMPOSITING')
        if on:
            row.operator(EXPRESSIVE_OT_remove_compositing.bl_idname, text="", icon='X')
        if not groups.lines_supported():
            layout.label(text="Blender %s: compositor lines need 5.x (descriptor only)"
                         % bpy.app.version_string, icon='INFO')


CLASSES = (EXPRESSIVE_OT_setup_compositing, EXPRESSIVE_OT_remove_compositing,
           EXPRESSIVE_PT_compositing)

_register, _unregister = bpy.utils.register_classes_factory(CLASSES)


def register():
    _register()
    live.register()


def unregister():
    live.unregister()
    _unregister()
