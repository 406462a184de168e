"""The "Expressive" panel in Render properties."""

import bpy


class _RenderPanel:
    """Where every Expressive panel lives: Properties editor, Render tab."""
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"


class EXPRESSIVE_PT_main(_RenderPanel, bpy.types.Panel):
    bl_label = "Expressive"
    bl_idname = "EXPRESSIVE_PT_main"

    def draw_header(self, context):
        self.layout.prop(context.scene.expressive, "enabled", text="")

    def draw_header_preset(self, context):
        row = self.layout.row(align=True)
        row.menu("EXPRESSIVE_MT_presets", text="Presets", icon='PRESET')
        row.operator("expressive.preset_save", text="", icon='ADD')

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        st = scene.expressive
        if scene.camera is None:
            layout.label(text="The scene has no active camera", icon='ERROR')
        if st.enabled:
            from ..blender.pipeline import render_hooks
            col = layout.column(align=True)
            col.label(text="Each rendered frame: %s" % ", ".join(
                [s for s, on in (("descriptor refresh", st.refresh_descriptor),
                                 ("lines", st.lines_on_render),
                                 ("descriptor EXR", st.descriptor_on_render)) if on] or ["nothing"]))
            if st.lines_on_render or st.descriptor_on_render:
                problems = render_hooks.check_render_setup(scene)
                for msg in problems:
                    col.label(text=msg[:1].upper() + msg[1:], icon='ERROR')
                if problems:
                    col.operator("expressive.setup_render_output")
        row = layout.row(align=True)
        row.operator("expressive.render_lines", text="Render Image", icon='RENDER_STILL')
        op = row.operator("expressive.render_lines", text="Render Animation",
                          icon='RENDER_ANIMATION')
        op.frames = 'RANGE'



class EXPRESSIVE_PT_output(_RenderPanel, bpy.types.Panel):
    bl_label = "Output"
    bl_idname = "EXPRESSIVE_PT_output"
    bl_parent_id = EXPRESSIVE_PT_main.bl_idname

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        st = context.scene.expressive
        layout.prop(st, "output_dir")
        layout.prop(st, "frames")
        layout.prop(st, "engine")
        layout.prop(st, "samples")
        layout.prop(st, "overwrite")
        layout.prop(st, "export_descriptor")
        layout.prop(st, "keep_passes")
        layout.prop(st, "lines_naming")
        layout.prop(st, "lines_write_layers")
        _draw_svg_options(layout, context.scene)
        layout.operator("expressive.export_passes", icon='RENDER_ANIMATION')


class EXPRESSIVE_PT_descriptor(_RenderPanel, bpy.types.Panel):
    bl_label = "Descriptor"
    bl_idname = "EXPRESSIVE_PT_descriptor"
    bl_parent_id = EXPRESSIVE_PT_main.bl_idname

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        st = context.scene.expressive
        layout.prop(st, "descriptor_type")
        if st.descriptor_type == 'HYBRID':
            layout.prop(st, "relief_sigma")
            layout.prop(st, "relief_gain")
            layout.operator("expressive.compute_descriptor", icon='SHADING_RENDERED')
            return
        layout.prop(st, "backend")
        layout.prop(st, "foreshortening")
        layout.prop(st, "descriptor_scale")
        row = layout.row()
        row.active = st.descriptor_scale == 0
        row.prop(st, "iterations")
        layout.prop(st, "units")
        layout.prop(st, "importance_mode")
        if st.importance_mode == 'DEPTH':
            layout.prop(st, "focus_distance")
            layout.prop(st, "focus_falloff")
        elif st.importance_mode == 'IMAGE':
            layout.prop(st, "importance_image")
        layout.operator("expressive.compute_descriptor", icon='SHADING_RENDERED')
        from ..blender.pipeline import viewport
        layout.prop(st, "viewport_descriptor")
        if st.viewport_descriptor:
            layout.prop(st, "viewport_triangle_budget")
        layout.label(text=viewport.status_line(context.scene), icon='VIEW3D')
        layout.prop(st, "refresh_descriptor")
        layout.prop(st, "descriptor_on_render")
        if st.descriptor_on_render:
            from ..blender.pipeline import render_hooks
            problems = render_hooks.check_render_setup(context.scene)
            for msg in problems:
                layout.label(text=msg[:1].upper() + msg[1:], icon='ERROR')
            if problems:
                layout.operator("expressive.setup_render_output")


class EXPRESSIVE_PT_object_curvature(_RenderPanel, bpy.types.Panel):
    bl_label = "Object Curvature"
    bl_idname = "EXPRESSIVE_PT_object_curvature"
    bl_parent_id = EXPRESSIVE_PT_main.bl_idname
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        ob = context.active_object
        if ob is not None and ob.type == 'MESH':
            layout.prop(ob, "expressive_follow")
        else:
            layout.label(text="The active object is not a mesh", icon='INFO')
        layout.operator("expressive.object_curvature", icon='MESH_DATA')
        col = layout.column(align=True)
        col.label(text="Attribute node names: expressive_k1, _k2, _mean,")
        col.label(text="_dir1, _dir2 (object space, 1/unit, convex > 0)")


class EXPRESSIVE_PT_shading(_RenderPanel, bpy.types.Panel):
    bl_label = "Shading"
    bl_idname = "EXPRESSIVE_PT_shading"
    bl_parent_id = EXPRESSIVE_PT_main.bl_idname

    def draw(self, context):
        layout = self.layout
        layout.operator_menu_enum("expressive.add_material", "style", icon='MATERIAL')
        layout.operator("expressive.restore_materials", icon='LOOP_BACK')
        layout.operator("expressive.pick_shape", icon='EYEDROPPER')
        layout.operator("expressive.create_asset_library", icon='ASSET_MANAGER')


class EXPRESSIVE_UL_line_layers(bpy.types.UIList):
    """The line layers, drawn in list order (the first at the bottom)."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "enabled", text="")
        row.prop(item, "name", text="", emboss=False)
        row.label(text=item.bl_rna.properties["kind"].enum_items[item.kind].name)


class EXPRESSIVE_PT_lines(_RenderPanel, bpy.types.Panel):
    bl_label = "Lines"
    bl_idname = "EXPRESSIVE_PT_lines"
    bl_parent_id = EXPRESSIVE_PT_main.bl_idname

    def draw(self, context):
        layout = self.layout
        st = context.scene.expressive
        row = layout.row()
        row.template_list("EXPRESSIVE_UL_line_layers", "", st, "line_layers", st,
                          "line_layer_index", rows=3)
        col = row.column(align=True)
        col.operator_menu_enum("expressive.line_layer_add", "kind", text="", icon='ADD')
        col.operator("expressive.line_layer_remove", text="", icon='REMOVE')
        col.separator()
        col.operator("expressive.line_layer_move", text="", icon='TRIA_UP').direction = 'UP'
        col.operator("expressive.line_layer_move", text="", icon='TRIA_DOWN').direction = 'DOWN'
        layout.use_property_split = True
        if 0 <= st.line_layer_index < len(st.line_layers):
            l = st.line_layers[st.line_layer_index]
            box = layout.column()
            box.prop(l, "kind")
            box.prop(l, "relative_scale")
            row = box.row()
            row.active = l.relative_scale == 0
            row.prop(l, "iterations")
            box.prop(l, "height_scale")
            box.prop(l, "threshold")
            box.prop(l, "strong")
            box.prop(l, "min_length")
            box.prop(l, "mode")
            if l.mode == 'ink':
                box.prop(l, "ink_width")
            elif l.mode == 'pencil':
                box.prop(l, "pencil_sigma")
            box.prop(l, "footprint")
            if l.footprint == 'IMAGE':
                box.prop(l, "footprint_image")
            box.prop(l, "size")
            box.prop(l, "scale_with_height")
            box.prop(l, "color_source")
            if l.color_source == 'FIXED':
                box.prop(l, "color")
            elif l.color_source == 'RAMP':
                box.prop(l, "ramp_low")
                box.prop(l, "ramp_high")
            box.prop(l, "opacity")
            sub = box.column(heading="Noise")
            sub.prop(l, "paper")
            sub.prop(l, "interruptions")
            sub.prop(l, "color_jitter")
            sub.prop(l, "wobble")
            sub.prop(l, "wobble_rotation")
            sub.prop(l, "noise_scale")
            sub.prop(l, "seed")
            box.prop(l, "samples")
        layout.separator()
        layout.prop(st, "lines_background")
        if st.lines_background == 'PAPER':
            layout.prop(st, "paper_color")
        layout.prop(st, "lines_naming")
        layout.prop(st, "lines_write_layers")
        _draw_svg_options(layout, context.scene)
        layout.operator("expressive.render_lines", icon='RENDER_STILL')
        layout.operator("expressive.bake_lines_gpencil", icon='OUTLINER_OB_GREASEPENCIL')
        layout.prop(st, "lines_on_render")
        if st.lines_on_render:
            from ..blender.pipeline import render_hooks
            problems = render_hooks.check_render_setup(context.scene)
            for msg in problems:
                layout.label(text=msg[:1].upper() + msg[1:], icon='ERROR')
            if problems:
                layout.operator("expressive.setup_render_output")
        layout.operator("expressive.lines_to_compositor", icon='NODE_COMPOSITING')


def _draw_svg_options(layout, scene):
    """SVG beside the PNG layers, and where the vectors come from."""
    st = scene.expressive
    layout.prop(st, "lines_write_svg")
    if not st.lines_write_svg:
        return
    layout.prop(st, "lines_svg_style")
    try:
        from ..blender.compositor import setup as compositor_setup
        compositing = compositor_setup.is_set_up(scene)
    except Exception:       # the compositor path is optional here
        compositing = False
    if compositing or st.lines_on_render:
        col = layout.column(align=True)
        col.label(text="A compositor cannot write vectors: SVG comes from", icon='INFO')
        col.label(text="Render Lines, the render command (--svg) or the bake")


class EXPRESSIVE_PT_view_layer_lines(bpy.types.Panel):
    """The same line layers, where compositing artists look for them (View Layer tab)."""
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "view_layer"
    bl_label = "Expressive Lines"
    bl_idname = "EXPRESSIVE_PT_view_layer_lines"
    bl_options = {'DEFAULT_CLOSED'}

    draw = EXPRESSIVE_PT_lines.draw


CLASSES = (EXPRESSIVE_PT_main, EXPRESSIVE_PT_descriptor, EXPRESSIVE_PT_shading,
           EXPRESSIVE_UL_line_layers, EXPRESSIVE_PT_lines, EXPRESSIVE_PT_output,
           EXPRESSIVE_PT_object_curvature, EXPRESSIVE_PT_view_layer_lines)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
