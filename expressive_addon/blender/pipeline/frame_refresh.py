"""Refresh the descriptor images before every frame of an animation render.

The shading node groups read the frame's descriptor images (``Expressive
Curvature`` ...) at window coordinates, so during an animation render each
frame must get its own descriptor *before* its final render. A render cannot
be started from inside a render, so the descriptor comes from a GPU raster of
the evaluated meshes (:func:`raster.raster_passes`), computed by a persistent
``frame_change_post`` handler while ``scene.expressive.refresh_descriptor`` is
on.

When it runs: only on the frame changes of a render (the handler's depsgraph
is a render depsgraph: ``blender -b file.blend -a``, ``bpy.ops.render.render
(animation=True)`` from a script). Blender calls ``frame_change_post`` there
after evaluating the frame and before rendering it. Frame changes in the
viewport (scrubbing, playback, a script's ``frame_set``, the frame restore
after a render) are left alone: Compute Descriptor serves those. The
descriptor uses NumPy (``DescriptorSettings.from_scene`` with the NumPy
backend); only the raster uses the ``gpu`` module.

Threads: the ``gpu`` module may only be used from the main thread. In the
interface, Blender renders animations in a job whose handlers run on a render
thread; there the handler does nothing but report (once per render) that an
interface render cannot refresh the descriptor: render with ``blender -b``.

Blender 4.5 has no ``gpu.init``: its GPU module is started by a small
Workbench render (see :func:`compat.ensure_gpu`), impossible inside a render.
So the GPU is started beforehand, on the main thread, when the toggle is
switched on, when a file with it on is loaded, and when the add-on registers
while a scene has it on. Errors are reported once per render and message,
never raised into Blender's render loop.
"""

import sys
import threading

import bpy

from .. import compat
from ..descriptor import descriptor_frames
from ..passes_io import raster

__all__ = ["refresh", "last_problem", "register", "unregister", "handler_installed"]

#: Custom property on the refreshed images: the frame they describe.
FRAME_KEY = "expressive_frame"

_state = {"busy": False, "reported": set(), "problem": "", "frames": []}


def _report(msg):
    """Print ``msg`` once per render; keep it for the panel."""
    _state["problem"] = msg
    if msg not in _state["reported"]:
        _state["reported"].add(msg)
        print("Expressive: " + msg, file=sys.stderr)


def last_problem():
    """The last reason the refresh could not run ('' when none since the last render start)."""
    return _state["problem"]


def refreshed_frames():
    """Frames refreshed since the last render start (for checks and the console)."""
    return list(_state["frames"])


def refresh(scene, depsgraph):
    """Raster ``depsgraph``, compute the descriptor, store the images. Returns the images.

    Main thread only. Raises on failure (the handler reports it).
    """
    p = raster.raster_passes(scene, depsgraph)
    settings = descriptor_frames.DescriptorSettings.from_scene(scene)
    desc = descriptor_frames.compute(p, settings, backend='NUMPY')
    imgs = descriptor_frames.store_images(desc)
    for img in imgs.values():
        img[FRAME_KEY] = int(p.frame)
    return imgs


def _why_not(scene, depsgraph):
    """None when the handler should refresh, else '' (silently skip) or a message."""
    st = getattr(scene, "expressive", None)
    if st is None or not st.refresh_descriptor:
        return ""
    if depsgraph is None or depsgraph.mode != 'RENDER':
        return ""  # a viewport frame change
    if threading.current_thread() is not threading.main_thread():
        return ("Refresh Descriptor Each Frame cannot run in a render started from the "
                "interface (its frames are rendered off the main thread, where the GPU raster "
                "may not run): the descriptor images keep their content. Render the animation "
                "with blender -b file.blend -a instead")
    if st.descriptor_type == 'HYBRID':
        return ("Refresh Descriptor Each Frame computes the view-dependent descriptor only; "
                "the Apparent Relief descriptor needs a render prepass and is not refreshed")
    return None


@bpy.app.handlers.persistent
def _frame_change_post(scene, depsgraph=None):
    why = _why_not(scene, depsgraph)
    if why is not None:
        if why:
            _report(why)
        return
    if _state["busy"]:  # never re-enter (a nested frame change from our own work)
        return
    _state["busy"] = True
    try:
        refresh(scene, depsgraph)
        _state["frames"].append(int(scene.frame_current))
    except Exception as exc:  # never break Blender's render loop
        _report("descriptor not refreshed for frame %d: %s: %s"
                % (scene.frame_current, type(exc).__name__, exc))
    finally:
        _state["busy"] = False


@bpy.app.handlers.persistent
def _render_init(scene, *_args):
    # Touches Python state only: safe on the render thread of an interface render.
    _state["reported"].clear()
    _state["problem"] = ""
    _state["frames"] = []


def start_gpu():
    """Start the ``gpu`` module if it is not (main thread, outside renders). True if usable.

    On 4.5 this renders a 4x4 Workbench frame of a temporary scene, once
    per process; on 5.x it calls ``gpu.init()``.
    """
    if threading.current_thread() is not threading.main_thread():
        return False
    try:
        compat.ensure_gpu()
    except RuntimeError as exc:
        _report("the GPU raster is unavailable, the descriptor will not be refreshed: %s" % exc)
        return False
    return True


def _any_scene_on():
    try:
        scenes = bpy.data.scenes
    except AttributeError:  # restricted data while add-ons register at startup
        return False
    return any(getattr(getattr(sc, "expressive", None), "refresh_descriptor", False)
               for sc in scenes)


def on_toggle(settings, _context=None):
    """Update callback of ``refresh_descriptor``: start the GPU while it is safe to."""
    if settings.refresh_descriptor and not compat.gpu_is_initialised():
        start_gpu()


@bpy.app.handlers.persistent
def _load_post(*_args):
    if _any_scene_on() and not compat.gpu_is_initialised():
        start_gpu()


HANDLERS = (("frame_change_post", _frame_change_post), ("render_init", _render_init),
            ("load_post", _load_post))

_exit_hooks = []


def _ours(fn, name):
    return (getattr(fn, "__module__", None) == __name__
            and getattr(fn, "__name__", None) == name)


def handler_installed():
    return any(_ours(fn, _frame_change_post.__name__) for fn in bpy.app.handlers.frame_change_post)


def register():
    unregister()
    compat.add_handlers(HANDLERS, _exit_hooks)
    if _any_scene_on() and not compat.gpu_is_initialised():
        start_gpu()


def unregister():
    """Remove our handlers, also copies left by an earlier load of this module."""
    compat.remove_handlers(HANDLERS, _exit_hooks)
    _state.update(busy=False, problem="", frames=[])
    _state["reported"].clear()
