"""Operators of the extension."""

import bpy

import time

from ..blender import (compat, descriptor_frames, export, exr, hybrid, materials, node_builder,
                       passes, render_hooks)


def _export_args(scene):
    st = scene.expressive
    engine = None if st.engine == 'SCENE' else st.engine
    samples = st.samples or None
    return engine, samples


class EXPRESSIVE_OT_export_passes(bpy.types.Operator):
    """Render camera-space normal, depth, beauty and object-index passes into multilayer EXR files"""
    bl_idname = "expressive.export_passes"
    bl_label = "Export Passes"
    bl_options = {'REGISTER'}

    _timer = None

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

    # -- entry points ----------------------------------------------------
    def execute(self, context):
        try:
            self._prepare(context)
        except (ValueError, OSError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        context.window_manager.progress_begin(0, len(self._frames))
        try:
            while self._step(context):
                pass
        except (ValueError, OSError, RuntimeError) as exc:
            return self._fail(context, exc)
        self._finish(context)
        return {'FINISHED'}

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._prepare(context)
        except (ValueError, OSError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        wm = context.window_manager
        wm.progress_begin(0, len(self._frames))
        self._timer = wm.event_timer_add(0.05, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC':
            self._stop_timer(context)
            self._finish(context, cancelled=True)
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        try:
            more = self._step(context)
        except (ValueError, OSError, RuntimeError) as exc:
            self._stop_timer(context)
            return self._fail(context, exc)
        if more:
            return {'RUNNING_MODAL'}
        self._stop_timer(context)
        self._finish(context)
        return {'FINISHED'}

    def _stop_timer(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None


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
        for msg in materials.style_problems(scene, self.style, self.object_space):
            self.report({'WARNING'}, msg)
        self.report({'INFO'}, "%s on %d material slot(s); originals kept" % (st["label"], len(made)))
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
        from ..blender import object_curvature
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


CLASSES = (EXPRESSIVE_OT_export_passes, EXPRESSIVE_OT_compute_descriptor,
           EXPRESSIVE_OT_add_material, EXPRESSIVE_OT_restore_materials,
           EXPRESSIVE_OT_setup_render_output,
           EXPRESSIVE_OT_object_curvature)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
