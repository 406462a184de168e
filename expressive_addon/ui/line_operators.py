"""Operators of the line layers: the list, Render Lines, and the compositor link."""

import os
import time

import bpy
from bpy.props import EnumProperty

from ..blender.descriptor import descriptor_frames
from ..blender.passes_io import export, exr, images, passes
from ..blender.compositor import lines_compositor
from ..blender.lines import lines_stage
from .frame_job import FrameJob
from .properties import LINE_KINDS

#: The Blender image that shows the last frame Render Lines drew.
RESULT_IMAGE = "Expressive Lines"

#: Starting points of a new layer, by line type (colour, weight mode, size).
_NEW_LAYER = {
    'contour': dict(mode='ink', size=3.0, color=(0.0, 0.0, 0.0)),
    'surface_edge': dict(mode='ink', size=2.0, color=(0.1, 0.1, 0.1)),
    'luminance_edge': dict(mode='pencil', size=2.0, color=(0.05, 0.05, 0.05)),
    'ridge': dict(mode='pencil', size=3.0, color=(0.35, 0.15, 0.05)),
    'valley': dict(mode='pencil', size=3.0, color=(0.05, 0.1, 0.35)),
    'inflection': dict(mode='airbrush', size=3.0, color=(0.2, 0.2, 0.2)),
}


def _layers(context):
    return context.scene.expressive.line_layers


class EXPRESSIVE_OT_line_layer_add(bpy.types.Operator):
    """Add a line layer of the chosen type above the active one"""
    bl_idname = "expressive.line_layer_add"
    bl_label = "Add Line Layer"
    bl_options = {'REGISTER', 'UNDO'}

    kind: EnumProperty(name="Type", items=LINE_KINDS, default='contour',
                       description="Which lines the new layer draws")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        st = context.scene.expressive
        layer = st.line_layers.add()
        layer.kind = self.kind
        label = dict((k, n) for k, n, _ in LINE_KINDS)[self.kind]
        names = {l.name for l in st.line_layers}
        name, n = label, 2
        while name in names:
            name, n = "%s %d" % (label, n), n + 1
        layer.name = name
        for key, value in _NEW_LAYER[self.kind].items():
            setattr(layer, key, value)
        st.line_layer_index = len(st.line_layers) - 1
        if st.enabled:
            st.lines_on_render = True     # the pipeline is on: draw the new layer too
        return {'FINISHED'}


class EXPRESSIVE_OT_line_layer_remove(bpy.types.Operator):
    """Remove the active line layer"""
    bl_idname = "expressive.line_layer_remove"
    bl_label = "Remove Line Layer"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and len(context.scene.expressive.line_layers) > 0

    def execute(self, context):
        st = context.scene.expressive
        i = min(st.line_layer_index, len(st.line_layers) - 1)
        st.line_layers.remove(i)
        st.line_layer_index = max(0, min(i, len(st.line_layers) - 1))
        return {'FINISHED'}


class EXPRESSIVE_OT_line_layer_move(bpy.types.Operator):
    """Move the active line layer up (drawn later, on top) or down"""
    bl_idname = "expressive.line_layer_move"
    bl_label = "Move Line Layer"
    bl_options = {'REGISTER', 'UNDO'}

    direction: EnumProperty(items=[('UP', "Up", "Toward the top of the list (drawn first)"),
                                   ('DOWN', "Down", "Toward the bottom of the list (drawn last)")],
                            name="Direction", description="Where to move the layer")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and len(context.scene.expressive.line_layers) > 1

    def execute(self, context):
        st = context.scene.expressive
        i = st.line_layer_index
        j = i - 1 if self.direction == 'UP' else i + 1
        if not (0 <= i < len(st.line_layers) and 0 <= j < len(st.line_layers)):
            return {'CANCELLED'}
        st.line_layers.move(i, j)
        st.line_layer_index = j
        return {'FINISHED'}


def _read_line_settings(op, scene):
    """The engine, samples and line settings a frame job of ``op`` renders
    with, after the scene's checks; refuses a scene with no enabled layer."""
    st = scene.expressive
    op._engine = None if st.engine == 'SCENE' else st.engine
    op._samples = st.samples or None
    passes.check_scene(scene, op._engine)
    op._settings = lines_stage.LinesSettings.from_scene(scene)
    if not op._settings.enabled:
        raise ValueError("no line layer is enabled")


class EXPRESSIVE_OT_render_lines(FrameJob, bpy.types.Operator):
    """Render the current frame or the frame range and draw the line layers over it. Each frame
    is written as lines.<frame>.png (and one image per layer) into the output folder, or at the
    scene's output path (Lines Output); Esc stops after the current frame and keeps the
    finished ones"""
    bl_idname = "expressive.render_lines"
    bl_label = "Render Lines"
    bl_options = {'REGISTER'}
    STAGES = 3      # progress steps per frame: render, lines, write

    frames: EnumProperty(
        name="Frames", description="Which frames to render",
        items=[('SETTING', "As Set", "The Frames setting of the Expressive panel"),
               ('CURRENT', "Current Frame", "The current frame only"),
               ('RANGE', "Frame Range", "The scene's frame range")],
        default='SETTING', options={'SKIP_SAVE'})

    @classmethod
    def poll(cls, context):
        scene = context.scene
        if scene is None or scene.camera is None:
            cls.poll_message_set("The scene needs an active camera")
            return False
        if not any(l.enabled for l in scene.expressive.line_layers):
            cls.poll_message_set("Add a line layer first")
            return False
        return True

    def _prepare(self, context):
        scene = context.scene
        st = scene.expressive
        _read_line_settings(self, scene)
        self._folder = export.resolve_folder(st.output_dir)
        self._scene = scene
        self._frames = export.frame_list(scene, st.frames if self.frames == 'SETTING' else self.frames)
        export.check_writable(lines_stage.layer_folder(self._folder, self._frames[0],
                                                       self._settings))
        self._overwrite = self._settings.overwrite
        self._frame0 = scene.frame_current
        self._i, self._written, self._skipped, self._warnings = 0, 0, 0, []

    def _step(self, context):
        frame = self._frames[self._i]
        path = lines_stage.composite_path(self._folder, frame, self._settings)
        hold = lines_stage.Placeholder(path, self._settings.placeholders)
        exists = os.path.exists(path)
        if (exists and not self._overwrite) or (not exists and not hold.claim()):
            self._skipped += 1
        else:
            try:
                t0 = time.perf_counter()
                self._scene.frame_set(frame)       # descriptor refresh handlers run here
                p = passes.render_passes(self._scene, frame, engine=self._engine,
                                         samples=self._samples)
                self._progress(context, self._i, 1)
                t1 = time.perf_counter()
                inputs = lines_stage.frame_inputs(
                    p, self._settings, self._warnings,
                    matrices=lines_stage.object_matrices(self._scene, p.object_names))
                inputs.keep_profiles = bool(self._scene.expressive.lines_write_svg)
                comp, layers = lines_stage.draw(
                    inputs, self._settings,
                    progress=lambda k, n, name: self._progress(context, self._i, 1 + k / max(n, 1)))
                self._progress(context, self._i, 2)
                t2 = time.perf_counter()
                st = self._scene.expressive
                if st.lines_write_svg:          # before the composite, which marks the frame done
                    from ..blender.lines import svg_stage
                    _, kept = svg_stage.write_svgs(
                        self._folder, frame, svg_stage.trace_frame(inputs, self._settings),
                        self._settings, style=st.lines_svg_style.lower(),
                        overwrite=self._overwrite)
                    self._warnings += ["kept %s (it exists; enable Overwrite to redo it)"
                                       % os.path.basename(k) for k in kept]
                lines_stage.write_frame(self._folder, frame, comp, layers, self._settings)
                if self._scene.expressive.keep_passes:
                    self._keep_passes(p, inputs)
                print("Expressive: frame %d (%d/%d): render %.2f s, lines %.2f s, write %.2f s"
                      % (frame, self._i + 1, len(self._frames), t1 - t0, t2 - t1,
                         time.perf_counter() - t2))
            except BaseException:
                hold.release_if_unfinished()
                raise
            images.set_image(RESULT_IMAGE, comp, float_buffer=False, non_color=False)
            self._warnings += [w for w in p.warnings if w not in self._warnings]
            self._written += 1
        self._i += 1
        self._progress(context, self._i)
        return self._i < len(self._frames)

    def _keep_passes(self, p, inputs):
        """passes.<frame>.exr (with the descriptor when Descriptor AOVs is on)."""
        extra = meta = None
        if self._scene.expressive.export_descriptor:
            extra, meta = descriptor_frames.aov_layers_of(
                inputs.get_descriptor(), self._settings.descriptor, 'NUMPY')
        p.save(exr.frame_path(self._folder, p.frame), extra, meta)

    def _finish(self, context, cancelled=False):
        context.window_manager.progress_end()
        if self._scene.frame_current != self._frame0:
            self._scene.frame_set(self._frame0)
        for msg in self._warnings:
            self.report({'WARNING'}, msg)
        where = lines_stage.layer_folder(self._folder, self._frames[0], self._settings)
        msg = "Drew the lines of %d frame(s) into %s" % (self._written, where)
        if self._skipped:
            msg += "; kept %d finished frame(s) (enable Overwrite to redo them)" % self._skipped
        if cancelled:
            msg = "Cancelled after %d of %d frame(s); finished frames kept. " % (
                self._i, len(self._frames)) + msg
        self.report({'WARNING'} if cancelled else {'INFO'}, msg)
        _show_result(context)

    def _fail(self, context, exc):
        self._stop_timer(context)
        context.window_manager.progress_end()
        if self._scene.frame_current != self._frame0:
            self._scene.frame_set(self._frame0)
        self.report({'ERROR'}, "Frame %d: %s" % (self._frames[self._i], exc))
        return {'CANCELLED'}


def _show_result(context):
    """Show the drawn frame in an Image editor, if one is open."""
    img = images.find_own_image(RESULT_IMAGE)
    screen = getattr(context, "screen", None)
    if img is None or screen is None:
        return
    for area in screen.areas:
        if area.type == 'IMAGE_EDITOR':
            area.spaces.active.image = img
            break


class EXPRESSIVE_OT_lines_to_compositor(bpy.types.Operator):
    """Add the line layers' image sequences to the scene's compositor, each laid over the render
    by an 'Expressive Lines Over' node group. Existing nodes and links are kept"""
    bl_idname = "expressive.lines_to_compositor"
    bl_label = "Add Lines to Compositor"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.scene is None or not len(context.scene.expressive.line_layers):
            cls.poll_message_set("Add a line layer first")
            return False
        return True

    def execute(self, context):
        try:
            nodes = lines_compositor.add_to_compositor(context.scene)
        except (ValueError, OSError, RuntimeError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, "Added %d line layer node(s) to the compositor; connect the last "
                    "'Expressive Lines Over' output where you want the lines" % len(nodes))
        return {'FINISHED'}


class EXPRESSIVE_OT_render_key(bpy.types.Operator):
    """F12 and Ctrl+F12 with the Expressive toggle on: render with the lines stage (Render
    Image / Render Animation). With the toggle off, or once Set Up Expressive Compositing has
    put the lines in the compositor (Blender 5.x), the key goes on to Blender's own render"""
    bl_idname = "expressive.render_key"
    bl_label = "Render (Expressive)"
    bl_options = {'REGISTER'}

    animation: bpy.props.BoolProperty(name="Animation", default=False,
                                      description="The frame range (Ctrl+F12) instead of the "
                                                  "current frame (F12)")

    def _active(self, context):
        from ..blender.compositor import groups, setup
        st = getattr(context.scene, "expressive", None) if context.scene else None
        if st is not None and setup.is_set_up(context.scene) and groups.lines_supported():
            return False    # the compositor draws the lines: F12 is Blender's own render
        return (st is not None and st.enabled and any(l.enabled for l in st.line_layers)
                and EXPRESSIVE_OT_render_lines.poll(context))

    def invoke(self, context, event):
        from ..blender.pipeline import viewport
        viewport.release(context.scene)  # the render reads the camera descriptor, not the view's
        if not self._active(context):
            return {'PASS_THROUGH'}     # Blender's F12 / Ctrl+F12 keymap item runs
        return bpy.ops.expressive.render_lines(
            'INVOKE_DEFAULT', frames='RANGE' if self.animation else 'CURRENT')

    def execute(self, context):
        if not self._active(context):
            return {'PASS_THROUGH'}
        return bpy.ops.expressive.render_lines(frames='RANGE' if self.animation else 'CURRENT')


class EXPRESSIVE_OT_bake_lines_gpencil(FrameJob, bpy.types.Operator):
    """Trace the line layers into strokes and bake them into a Grease Pencil object: one layer
    per line layer, one drawing per frame, with per-point radius, opacity and colour, placed on
    the surfaces from the depth pass (silhouettes on the near side). Esc stops after the current
    frame and keeps the baked ones; undoable"""
    bl_idname = "expressive.bake_lines_gpencil"
    bl_label = "Bake Lines to Grease Pencil"
    bl_options = {'REGISTER', 'UNDO'}
    STAGES = 2      # progress steps per frame: render, trace and write

    frames: EnumProperty(
        name="Frames", description="Which frames to bake",
        items=[('SETTING', "As Set", "The Frames setting of the Expressive panel"),
               ('CURRENT', "Current Frame", "The current frame only"),
               ('RANGE', "Frame Range", "The scene's frame range")],
        default='SETTING', options={'SKIP_SAVE'})

    poll = EXPRESSIVE_OT_render_lines.poll

    def _prepare(self, context):
        from ..blender.lines import gp_bake
        scene = context.scene
        st = scene.expressive
        _read_line_settings(self, scene)
        self._scene = scene
        self._frames = export.frame_list(scene, st.frames if self.frames == 'SETTING' else self.frames)
        self._frame0 = scene.frame_current
        self._ob = gp_bake.bake_object(scene)
        self._i, self._strokes, self._warnings = 0, 0, []

    def _step(self, context):
        from ..blender.lines import gp_bake
        frame = self._frames[self._i]
        counts = gp_bake.bake_frame(
            self._scene, self._ob, frame, self._settings, engine=self._engine,
            samples=self._samples, warnings=self._warnings,
            progress=lambda s: self._progress(context, self._i, s * self.STAGES))
        self._strokes += sum(counts.values())
        self._i += 1
        self._progress(context, self._i)
        return self._i < len(self._frames)

    def _finish(self, context, cancelled=False):
        context.window_manager.progress_end()
        if self._scene.frame_current != self._frame0:
            self._scene.frame_set(self._frame0)
        for msg in self._warnings:
            self.report({'WARNING'}, msg)
        msg = "Baked %d stroke(s) on %d frame(s) into the Grease Pencil object %r" % (
            self._strokes, self._i, self._ob.name)
        if cancelled:
            msg = "Cancelled after %d of %d frame(s); baked frames kept. " % (
                self._i, len(self._frames)) + msg
        self.report({'WARNING'} if cancelled else {'INFO'}, msg)

    def _fail(self, context, exc):
        self._stop_timer(context)
        context.window_manager.progress_end()
        if self._scene.frame_current != self._frame0:
            self._scene.frame_set(self._frame0)
        self.report({'ERROR'}, "Frame %d: %s" % (self._frames[self._i], exc))
        return {'CANCELLED'}


CLASSES = (EXPRESSIVE_OT_line_layer_add, EXPRESSIVE_OT_line_layer_remove,
           EXPRESSIVE_OT_line_layer_move, EXPRESSIVE_OT_render_lines,
           EXPRESSIVE_OT_bake_lines_gpencil,
           EXPRESSIVE_OT_lines_to_compositor, EXPRESSIVE_OT_render_key)


def _render_menu(self, context):
    layout = self.layout
    layout.separator()
    layout.operator("expressive.render_lines", text="Expressive Image",
                    icon='RENDER_STILL').frames = 'CURRENT'
    layout.operator("expressive.render_lines", text="Expressive Animation",
                    icon='RENDER_ANIMATION').frames = 'RANGE'


_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


_keymaps = []


def _add_keys():
    """F12 / Ctrl+F12 in the add-on keyconfig (none in background mode)."""
    kc = bpy.context.window_manager.keyconfigs.addon if bpy.context.window_manager else None
    if kc is None:
        return
    km = kc.keymaps.new(name="Screen", space_type='EMPTY')
    for ctrl, anim in ((False, False), (True, True)):
        kmi = km.keymap_items.new(EXPRESSIVE_OT_render_key.bl_idname, 'F12', 'PRESS', ctrl=ctrl)
        kmi.properties.animation = anim
        _keymaps.append((km, kmi))


def register():
    _register_classes()
    bpy.types.TOPBAR_MT_render.append(_render_menu)
    _add_keys()


def unregister():
    for km, kmi in _keymaps:
        km.keymap_items.remove(kmi)
    _keymaps.clear()
    bpy.types.TOPBAR_MT_render.remove(_render_menu)
    _unregister_classes()
