"""Per-frame descriptor during Blender's own renders (F12, Ctrl+F12, ``blender -b -a``).

When ``scene.expressive.descriptor_on_render`` is on, every frame Blender
writes as a multilayer EXR with Normal and Z passes gets its descriptor
written beside it into the Expressive output folder as
``descriptor.<frame>.exr`` (passes + descriptor AOVs). This works per frame,
so a farm that splits the frame range over machines gets the same files.
When ``scene.expressive.lines_on_render`` is on, the same written frame gets
its line layers drawn (:mod:`lines_stage`): ``lines.<frame>.png`` and one
image per layer. The handler only reads the written file and writes its own:
it never changes the scene, and an error is reported (once per render)
without stopping it.
"""

import os

import bpy

from .. import compat
from ..descriptor import descriptor_frames
from ..passes_io import export, exr, passes
from . import handlers
from ..lines import lines_stage

_state = {"reported": set()}


def _report(msg):
    if msg not in _state["reported"]:
        _state["reported"].add(msg)
        print("Expressive: " + msg)


def output_path(scene, frame):
    folder = export.resolve_folder(scene.expressive.output_dir)
    return exr.frame_path(folder, frame, "descriptor")


def _written_passes(scene, frame):
    src = scene.render.frame_path(frame=frame)
    if not os.path.exists(src):
        raise FileNotFoundError("Blender's output %r for frame %d is missing" % (src, frame))
    return passes.from_render_file(src, scene, frame)


def descriptor_for_written_frame(scene, frame=None, p=None, keep=None):
    """Compute and write the descriptor of the frame Blender just wrote. Returns the path or
    None. ``keep``: a list that receives the descriptor, for the lines of the same frame."""
    st = scene.expressive
    frame = scene.frame_current if frame is None else frame
    out = output_path(scene, frame)
    if os.path.exists(out) and not st.overwrite:
        _report("kept existing %s (enable Overwrite to replace it)" % out)
        return None
    p = p or _written_passes(scene, frame)
    export.check_writable(os.path.dirname(out))
    # NumPy inside render handlers: the GPU module may not be used from the
    # render thread, and starting it on 4.5 would need a render of its own.
    settings = descriptor_frames.DescriptorSettings.from_scene(scene)
    desc, used, _msg = descriptor_frames.compute_with_report(p, settings, backend='NUMPY')
    if keep is not None:
        keep.append(desc)
    return p.save(out, *descriptor_frames.aov_layers_of(desc, settings, used))


def lines_for_written_frame(scene, frame=None, p=None, descriptor=None):
    """Draw and write the line layers of the frame Blender just wrote. Returns the paths."""
    st = scene.expressive
    frame = scene.frame_current if frame is None else frame
    folder = export.resolve_folder(st.output_dir)
    settings = lines_stage.LinesSettings.from_scene(scene)
    if lines_stage.is_done(folder, frame, settings) and not settings.overwrite:
        _report("kept existing lines of frame %d: %s (enable Overwrite to replace them)"
                % (frame, lines_stage.composite_path(folder, frame, settings)))
        return []
    p = p or _written_passes(scene, frame)
    export.check_writable(lines_stage.layer_folder(folder, frame, settings))
    paths, warnings = lines_stage.lines_for_passes(
        p, settings, folder, overwrite=True, descriptor=descriptor,
        matrices=lines_stage.object_matrices(scene, p.object_names))
    for w in warnings:
        _report(w)
    return paths


@bpy.app.handlers.persistent
def _on_render_write(scene, *_args):
    st = getattr(scene, "expressive", None)
    if st is None or not (st.descriptor_on_render or st.lines_on_render):
        return
    frame = scene.frame_current
    p, keep = None, []       # the frame's passes and descriptor, computed once for both
    if st.descriptor_on_render:
        try:
            p = _written_passes(scene, frame)
            path = descriptor_for_written_frame(scene, frame, p, keep)
            if path:
                print("Expressive: wrote %s" % path)
        except Exception as exc:  # never raise into Blender's render loop
            _report("descriptor of frame %d not written: %s" % (frame, exc))
    if st.lines_on_render:
        try:
            desc = keep[0] if keep else None
            for path in lines_for_written_frame(scene, frame, p, desc)[-1:]:
                print("Expressive: wrote %s" % path)
        except Exception as exc:  # never raise into Blender's render loop
            _report("lines of frame %d not written: %s" % (frame, exc))


@bpy.app.handlers.persistent
def _on_render_init(scene, *_args):
    _state["reported"].clear()


def check_render_setup(scene):
    """Problems that stop the per-frame descriptor, as a list of messages (empty: ready)."""
    problems = []
    vl = next((v for v in scene.view_layers if v.use), None)
    if vl is None or not (vl.use_pass_normal and vl.use_pass_z):
        problems.append("enable the Normal and Z passes of the view layer")
    if not compat.is_multilayer_exr(scene.render.image_settings):
        problems.append("set the output format to OpenEXR MultiLayer")
    return problems


def prepare_render_setup(scene):
    """Enable what :func:`check_render_setup` asks for (an explicit user action)."""
    for vl in scene.view_layers:
        if vl.use:
            vl.use_pass_normal = True
            vl.use_pass_z = True
    if not compat.is_multilayer_exr(scene.render.image_settings):
        compat.set_multilayer_exr(scene.render.image_settings)


HANDLERS = (("render_write", _on_render_write), ("render_init", _on_render_init))


def register():
    handlers.install(HANDLERS)


def unregister():
    handlers.remove(HANDLERS)
