"""Operators of the extension."""

import bpy

import time

from .frame_job import FrameJob
from ..blender import compat
from ..blender.descriptor import descriptor_frames, hybrid
from ..blender.passes_io import export, exr, passes
from ..blender.shading import materials
from ..blender.nodes import node_builder
from ..blender.pipeline import render_hooks


def _export_args(scene):
    st = scene.expressive
    engine = None if st.engine == 'SCENE' else st.engine
    samples = st.samples or None
    return engine, samples


class EXPRESSIVE_OT_export_passes(FrameJob, bpy.types.Operator):
    """Render camera-space normal, depth, beauty and object-index passes into multilayer EXR files"""
    bl_idname = "expressive.export_passes"
    bl_label = "Export Passes"
    bl_options = {'REGISTER'}


    @classmethod
    def poll(cls, context):
        if context.scene is None or context.scene.camera is None:
            cls.poll_message_set("The scene needs an active camera")
            return False
        return True

    # -- shared set-up ---------------------------------------------------
    def _prepare(self, context):
        scene = context.scene
        st = scene.expressive
        engine, samples = _export_args(scene)
        passes.check_scene(scene, engine)
        folder = export.resolve_folder(st.output_dir)
        export.check_writable(folder)
        self._scene = scene
        self._folder = folder
        self._frames = export.frame_list(scene, st.frames)
        self._engine, self._samples, self._overwrite = engine, samples, st.overwrite
        self._descriptor = (descriptor_frames.DescriptorSettings.from_scene(scene)
                            if st.export_descriptor else None)
        self._written, self._skipped, self._warnings = [], [], []
        self._i = 0

    def _step(self, context):
        """Export one frame; returns False when all are done."""
        frame = self._frames[self._i]
        path = exr.frame_path(self._folder, frame)
        done, warn = export.export_frame(
            self._scene, frame, path, engine=self._engine, samples=self._samples,
            overwrite=self._overwrite, descriptor=self._descriptor)
        (self._written if done else self._skipped).append(path)
        self._warnings += warn
        self._i += 1
        context.window_manager.progress_update(self._i)
        return self._i < len(self._frames)

    def _finish(self, context, cancelled=False):
        wm = context.window_manager
        wm.progress_end()
        for msg in self._warnings:
            self.report({'WARNING'}, msg)
        msg = "Wrote %d frame(s) of passes to %s" % (len(self._written), self._folder)
        if self._skipped:
            msg += "; kept %d existing file(s) (enable Overwrite to replace them)" % len(self._skipped)
        if cancelled:
            msg = "Cancelled after %d of %d frame(s); finished frames kept. " % (
                self._i, len(self._frames)) + msg
        self.report({'WARNING'} if cancelled else {'INFO'}, msg)

    def _fail(self, context, exc):
        context.window_manager.progress_end()
        self.report({'ERROR'}, str(exc))
        return {'CANCELLED'}


class EXPRESSIVE_OT_compute_descriptor(bpy.types.Operator):
    """Render normal and depth for the current frame and compute the view-dependent curvature
descriptor into float images (Image Editor: "Expressive Curvature", "Expressive Descriptor View")"""
    bl_idname = "expressive.compute_descriptor"
    bl_label = "Compute Descriptor"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return EXPRESSIVE_OT_export_passes.poll(context)

    def execute(self, context):
        scene = context.scene
        engine, samples = _export_args(scene)
        wm = context.window_manager
        wm.progress_begin(0, 3)
        t0 = time.perf_counter()
        st = scene.expressive
        settings = descriptor_frames.DescriptorSettings.from_scene(scene)
        try:
            if st.descriptor_type == 'HYBRID':
                desc, p = hybrid.hybrid_descriptor(scene, sigma=st.relief_sigma, scale=st.relief_gain)
                used, backend_msg = settings.backend, "apparent relief, NumPy"
            else:
                p = passes.render_passes(scene, engine=engine, samples=samples)
                wm.progress_update(1)
                desc, used, backend_msg = descriptor_frames.compute_with_report(p, settings)
            wm.progress_update(2)
            imgs = descriptor_frames.store_images(desc)
        except (ValueError, OSError, RuntimeError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        finally:
            wm.progress_end()
        for msg in p.warnings:
            self.report({'WARNING'}, msg)
        if used != settings.backend and settings.backend != 'AUTO':
            self.report({'WARNING'}, backend_msg)
        self.report({'INFO'}, "Descriptor of frame %d (%dx%d, %s) in %.1f s: images %s" % (
            p.frame, p.shape[1], p.shape[0], backend_msg, time.perf_counter() - t0,
            ", ".join(repr(i.name) for i in imgs.values())))
        return {'FINISHED'}


_STYLE_ITEMS = []


def _style_items(self, context):
    # Blender needs the item strings kept alive while the enum is shown.
    _STYLE_ITEMS[:] = [(sid, st["label"], st.get("description", ""))
                       for sid, _name, st in materials.styles()] or [("NONE", "No styles", "")]
    return _STYLE_ITEMS


def _selected_meshes(context):
    return [o for o in context.selected_objects if o.type == 'MESH']


class EXPRESSIVE_OT_add_material(bpy.types.Operator):
    """Give the selected meshes a shape-enhancing style. Their materials are copied, never
changed: Restore Original Materials puts them back"""
    bl_idname = "expressive.add_material"
    bl_label = "Add Expressive Material"
    bl_options = {'REGISTER', 'UNDO'}

    style: bpy.props.EnumProperty(name="Style", description="Shading style to apply",
                                  items=_style_items)
    object_space: bpy.props.BoolProperty(
        name="Object Space", default=False,
        description="Read curvature from the mesh attributes (Compute Object Curvature) instead of "
                    "the frame's descriptor images: right in reflections, refractions and later "
                    "bounces, and on GPU Cycles without OSL")

    @classmethod
    def poll(cls, context):
        if not _selected_meshes(context):
            cls.poll_message_set("Select one or more mesh objects")
            return False
        return True

    def execute(self, context):
        scene = context.scene
        try:
            _group, st = materials.style_by_id(self.style)
        except ValueError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        made = []
        for obj in _selected_meshes(context):
            made += materials.apply_style(obj, self.style, self.object_space)
        if made and scene.expressive.enabled and not self.object_space:
            scene.expressive.refresh_descriptor = True   # the pipeline is on: refresh per frame
        for msg in materials.style_problems(scene, self.style, self.object_space):
            self.report({'WARNING'}, msg)
        self.report({'INFO'}, "%s on %d material slot(s); originals kept" % (st["label"], len(made)))
        from ..blender.pipeline import presets
        key = "RADIANCE_SCALING" if self.style.startswith("RADIANCE_SCALING") else self.style
        form = presets.deferred_form(key)
        if form is not None and not self.object_space:
            from ..blender.compositor import setup
            self.report({'INFO'}, "For screen-space %s with the scene's own lights, live in the "
                                  "EEVEE viewport: Expressive > Compositor > Deferred Style '%s' "
                                  "does it on the render's light passes instead (no material "
                                  "change)" % (st["label"], setup.deferred_label(form[0])))
        return {'FINISHED'}


class EXPRESSIVE_OT_restore_materials(bpy.types.Operator):
    """Put back the original materials of the selected meshes"""
    bl_idname = "expressive.restore_materials"
    bl_label = "Restore Original Materials"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return EXPRESSIVE_OT_add_material.poll(context)

    def execute(self, context):
        n = sum(materials.restore(o) for o in _selected_meshes(context))
        self.report({'INFO'}, "Restored %d material slot(s)" % n)
        return {'FINISHED'}


class EXPRESSIVE_OT_setup_render_output(bpy.types.Operator):
    """Enable the Normal and Z passes and OpenEXR MultiLayer output, which the per-frame
descriptor on render needs"""
    bl_idname = "expressive.setup_render_output"
    bl_label = "Set Up Render Output"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        scene = context.scene
        before = render_hooks.check_render_setup(scene)
        render_hooks.prepare_render_setup(scene)
        self.report({'INFO'}, "Render output ready for the descriptor: " + (
            "; ".join(before) if before else "nothing needed changing"))
        return {'FINISHED'}


class EXPRESSIVE_OT_object_curvature(bpy.types.Operator):
    """Estimate per-vertex principal curvatures of the selected meshes (shape keys and modifiers
applied) into mesh attributes expressive_k1, expressive_k2, expressive_mean, expressive_dir1,
expressive_dir2, for Attribute nodes in materials"""
    bl_idname = "expressive.object_curvature"
    bl_label = "Compute Object Curvature"
    bl_options = {'REGISTER', 'UNDO'}

    follow_animation: bpy.props.BoolProperty(
        name="Follow Animation",
        description="Also recompute on every frame change (sets the objects' Follow Deformation); "
                    "left unset, each object keeps its own setting",
        default=False,
    )

    @classmethod
    def poll(cls, context):
        if not any(o.type == 'MESH' for o in getattr(context, "selected_objects", None) or ()):
            cls.poll_message_set("Select a mesh object")
            return False
        return True

    def execute(self, context):
        from ..blender.descriptor import object_curvature
        t0 = time.perf_counter()
        set_follow = self.properties.is_property_set("follow_animation")
        depsgraph = context.evaluated_depsgraph_get()
        done, warnings, skipped = [], [], 0
        for ob in sorted(context.selected_objects, key=lambda o: o.name):
            if ob.type != 'MESH':
                warnings.append("Skipped %r (%s): not a mesh, convert it to a mesh first"
                                % (ob.name, ob.type.title()))
                skipped += 1
                continue
            try:
                res = object_curvature.write_attributes(ob, depsgraph)
            except ValueError as exc:
                warnings.append("Skipped %r: %s" % (ob.name, exc))
                skipped += 1
                continue
            if set_follow:
                ob.expressive_follow = self.follow_animation
            done.append(res)
            warnings.extend(res.warnings)
        if not done:
            self.report({'ERROR'}, "; ".join(warnings) or "No mesh object selected")
            return {'CANCELLED'}
        for msg in warnings:
            self.report({'WARNING'}, msg)
        self.report({'INFO'}, "Object curvature of %d mesh(es), %d vertices, %d triangles, in %.2f s%s" % (
            len(done), sum(r.n_vertices for r in done), sum(r.n_triangles for r in done),
            time.perf_counter() - t0, "; %d object(s) skipped" % skipped if skipped else ""))
        return {'FINISHED'}


class EXPRESSIVE_OT_pick_shape(bpy.types.Operator):
    """Select the shape under a pixel of the render in the apparent relief map: raise (or lower)
the map around that pixel's principal curvatures, so every pixel of that shape type changes.
Click a pixel in an Image Editor showing the render or a descriptor image, or in a 3D viewport
in camera view"""
    bl_idname = "expressive.pick_shape"
    bl_label = "Pick Shape"
    bl_options = {'REGISTER', 'UNDO'}

    # Pixel of the render in the descriptor images' coordinates: origin at the bottom-left
    # pixel, as Blender images (pixel_y = 0 is the bottom row).
    pixel_x: bpy.props.IntProperty(
        name="Pixel X", min=0, options={'SKIP_SAVE'},
        description="Column of the render's pixel whose shape is picked (0: left), in the "
                    "descriptor images (Compute Descriptor)")
    pixel_y: bpy.props.IntProperty(
        name="Pixel Y", min=0, options={'SKIP_SAVE'},
        description="Row of the render's pixel whose shape is picked (0: bottom, as in "
                    "Blender images)")
    image: bpy.props.StringProperty(
        name="Relief Map", options={'SKIP_SAVE'},
        description="Relief map image to edit. Empty: the one the active material's Expressive "
                    "Relief Map group reads, else the default preset. Only the add-on's relief "
                    "map presets and the image the group reads are edited")
    curvature_scale: bpy.props.FloatProperty(
        name="Curvature Scale", default=10.0, min=1e-6, soft_max=1000.0, options={'SKIP_SAVE'},
        description="Thesis alpha of the lookup (x, y) = tanh(alpha k). Unset: the Curvature "
                    "Scale of the active material's relief-map group node")
    radius: bpy.props.FloatProperty(
        name="Radius", default=0.15, min=0.005, max=2.0,
        description="Radius of the bump in the shape domain (which is 2 wide)")
    amount: bpy.props.FloatProperty(
        name="Amount", default=1.0, min=0.0, max=1.0, subtype='FACTOR',
        description="How far the map moves towards 1 (or 0 with Lower) at the picked shape")
    lower: bpy.props.BoolProperty(
        name="Lower", default=False,
        description="Lower the map at the picked shape (deselect) instead of raising it")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column(align=True)
        col.prop(self, "pixel_x")
        col.prop(self, "pixel_y")
        layout.prop_search(self, "image", bpy.data, "images")
        for name in ("curvature_scale", "radius", "amount", "lower"):
            layout.prop(self, name)

    def execute(self, context):
        from ..blender.shading import shape_picking
        from ..blender.pipeline import viewport
        viewport.release(context.scene)     # pick from the camera's descriptor, not a view's
        alpha = (self.curvature_scale if self.properties.is_property_set("curvature_scale")
                 else None)
        # Adjust Last Operation runs this instance again after an undo, which leaves the
        # pixels of an unpacked image as this run left them: take that edit back first.
        last = getattr(self, "_last_edit", None)
        if last is not None:
            shape_picking.restore_if_stale(*last)
        try:
            res = shape_picking.pick(self.pixel_x, self.pixel_y, image=self.image,
                                     obj=context.active_object, alpha=alpha, radius=self.radius,
                                     amount=self.amount, lower=self.lower)
        except ValueError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        img = res["image"]
        self._last_edit = (img.name, res["before"], res["after"])
        # Redo (Adjust Last Operation) edits the same image with the same alpha.
        self.image, self.curvature_scale = img.name, res["alpha"]
        if res["object_space"]:
            self.report({'WARNING'}, "The material reads object-space curvature; the shape was "
                        "picked from the frame's descriptor, in other units")
        if img.packed_file is None:
            self.report({'WARNING'}, "%r is not packed: it changed in memory only (undo does not "
                        "revert it); save it from the Image Editor, or pack it" % img.name)
        self.report({'INFO'}, "%s %r at shape (%.2f, %.2f) (k1 %.3g, k2 %.3g, alpha %g)" % (
            "Lowered" if self.lower else "Raised", img.name, res["x"], res["y"], res["k1"],
            res["k2"], res["alpha"]))
        return {'FINISHED'}

    # -- interactive -----------------------------------------------------
    def _pixel_at(self, context, mouse_x, mouse_y):
        """(pixel, message): the render pixel under window point (mouse_x, mouse_y), or
        (None, why not)."""
        from ..blender.shading import shape_picking
        size = shape_picking.descriptor_size()
        if size is None:
            return None, "No descriptor image: run Compute Descriptor first"
        for area in context.window.screen.areas:
            if not (area.x <= mouse_x < area.x + area.width and
                    area.y <= mouse_y < area.y + area.height):
                continue
            region = next((r for r in area.regions if r.type == 'WINDOW' and
                           r.x <= mouse_x < r.x + r.width and r.y <= mouse_y < r.y + r.height),
                          None)
            if region is None:
                break
            mx, my = mouse_x - region.x, mouse_y - region.y
            if area.type == 'IMAGE_EDITOR':
                u, v = shape_picking.image_editor_uv(region, mx, my)
            elif area.type == 'VIEW_3D':
                uv = shape_picking.camera_view_uv(region, region.data, context.scene, mx, my)
                if uv is None:
                    return None, ("The 3D viewport is not in camera view: give Pixel X / Y "
                                  "instead")
                u, v = uv
            else:
                break
            px = shape_picking.uv_to_pixel(u, v, *size)
            return (px, None) if px is not None else (None, "Outside the image")
        return None, ("Click a pixel in an Image Editor showing the render, or in a 3D viewport "
                      "in camera view")

    def invoke(self, context, event):
        from ..blender.shading import shape_picking
        if context.window is None or context.area is None:
            return self.execute(context)
        size = shape_picking.descriptor_size()
        if size is None:
            return self.execute(context)        # reports "run Compute Descriptor first"
        if context.area.type in {'IMAGE_EDITOR', 'VIEW_3D'}:
            px, why = self._pixel_at(context, event.mouse_x, event.mouse_y)
            if px is not None:
                self.pixel_x, self.pixel_y = px
                return self.execute(context)
            if context.area.type == 'VIEW_3D':
                # Not in camera view: ask for the pixel (the frame's centre to start with).
                node, _tree = shape_picking.active_relief_node(context.active_object)
                self.pixel_x, self.pixel_y = size[0] // 2, size[1] // 2
                self.curvature_scale = shape_picking.default_curvature_scale(node)
                self.report({'INFO'}, why)
                return context.window_manager.invoke_props_dialog(self)
        # From a button: wait for a click in an Image Editor or a camera view.
        context.window.cursor_modal_set('EYEDROPPER')
        context.workspace.status_text_set("Pick Shape: click a pixel of the render (Image Editor "
                                          "or camera view); Esc / right click: cancel")
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _end_modal(self, context):
        context.window.cursor_modal_restore()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            self._end_modal(context)
            return {'CANCELLED'}
        if event.type == 'LEFTMOUSE' and event.value == 'PRESS':
            px, why = self._pixel_at(context, event.mouse_x, event.mouse_y)
            if px is None:
                self.report({'WARNING'}, why)
                return {'RUNNING_MODAL'}
            self._end_modal(context)
            self.pixel_x, self.pixel_y = px
            return self.execute(context)
        return {'RUNNING_MODAL'} if event.type in {'LEFTMOUSE', 'MOUSEMOVE'} else {'PASS_THROUGH'}


class EXPRESSIVE_OT_create_asset_library(bpy.types.Operator):
    """Write the add-on's node groups, marked as assets, into expressive_node_groups.blend in a
folder and list that folder as an asset library in the Preferences"""
    bl_idname = "expressive.create_asset_library"
    bl_label = "Create Asset Library"
    bl_options = {'REGISTER'}

    directory: bpy.props.StringProperty(
        name="Folder", subtype='DIR_PATH',
        description="Folder of the library: expressive_node_groups.blend is written into it")
    overwrite: bpy.props.BoolProperty(
        name="Overwrite", default=False,
        description="Replace an existing expressive_node_groups.blend in the folder")
    filter_folder: bpy.props.BoolProperty(default=True, options={'HIDDEN', 'SKIP_SAVE'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        import os
        from ..blender.shading import asset_library
        if not self.directory:
            self.report({'ERROR'}, "Choose a folder for the asset library")
            return {'CANCELLED'}
        folder = bpy.path.abspath(self.directory)
        path = os.path.join(folder, asset_library.FILE_NAME)
        try:
            names = asset_library.write_library(path, overwrite=self.overwrite)
            lib, added = asset_library.register_library(folder)
        except (ValueError, OSError, RuntimeError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, "Wrote %d node groups as assets to %s; asset library %r %s" % (
            len(names), path, lib.name,
            "added to the Preferences" if added else "was already listed"))
        return {'FINISHED'}


CLASSES = (EXPRESSIVE_OT_export_passes, EXPRESSIVE_OT_compute_descriptor,
           EXPRESSIVE_OT_add_material, EXPRESSIVE_OT_restore_materials,
           EXPRESSIVE_OT_setup_render_output,
           EXPRESSIVE_OT_object_curvature,
           EXPRESSIVE_OT_pick_shape, EXPRESSIVE_OT_create_asset_library)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
