"""Keep the compositor nodes in step with the panel while the add-on runs.

A ``depsgraph_update_post`` handler, and a half-second timer for the edits
that do not reach the depsgraph, compare a signature of the settings
that the nodes hold (descriptor settings, line layers, render height) with
the one it last wrote, and calls :func:`setup.sync` when it changed: the
panel and the presets stay the one source of truth, and the .blend always
holds node values that render without the add-on.
"""

import bpy

from .. import compat
from ..pipeline import handlers
from . import setup

_LAYER_FIELDS = ("enabled", "kind", "iterations", "relative_scale", "samples", "size", "threshold",
                 "height_scale", "color_source", "color", "ramp_low", "ramp_high", "opacity", "mode",
                 "pencil_sigma", "paper", "interruptions", "noise_scale", "seed")
_last = {}


def signature(scene):
    st = scene.expressive
    parts = [st.foreshortening, st.iterations, st.descriptor_scale, scene.render.resolution_y,
             st.importance_mode, st.focus_distance, st.focus_falloff,
             st.importance_image.name if st.importance_image else None,
             st.deferred_style, sorted(setup.deferred_values(st).items())]
    for l in st.line_layers:
        parts.append(tuple(tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v
                           for v in (getattr(l, f) for f in _LAYER_FIELDS)))
    return repr(parts)


def refresh(scene):
    """Sync ``scene``'s nodes if its settings changed since the last sync."""
    if not setup.is_set_up(scene) or compat.compositor_tree(scene) is None:
        return False
    sig = signature(scene)
    key = scene.as_pointer()
    if _last.get(key) == sig:
        return False
    _last[key] = sig
    setup.sync(scene)
    return True


@bpy.app.handlers.persistent
def _on_depsgraph(scene, *_args):
    try:
        refresh(scene)
    except Exception as exc:  # never raise into Blender's update loop
        print("Expressive: compositor nodes not updated: %s" % exc)


@bpy.app.handlers.persistent
def _on_load(*_args):
    _last.clear()


HANDLERS = (("depsgraph_update_post", _on_depsgraph), ("load_post", _on_load))
TIMER_S = 0.5


def _tick():
    try:
        for scene in bpy.data.scenes:
            refresh(scene)
    except Exception as exc:  # never raise into Blender's event loop
        print("Expressive: compositor nodes not updated: %s" % exc)
    return TIMER_S


def register():
    handlers.install(HANDLERS)
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=TIMER_S, persistent=True)


def unregister():
    handlers.remove(HANDLERS)
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
    _last.clear()
