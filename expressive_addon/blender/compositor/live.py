"""Keep the compositor nodes in step with the panel while the add-on runs.

A ``depsgraph_update_post`` handler, and a half-second timer for the edits
that do not reach the depsgraph, compare the signature of the settings that
the nodes hold (:func:`setup.signature`: descriptor settings, line layers,
render height) with the one written into the tree at the last sync, and call
:func:`setup.sync` when they differ: the panel and the presets stay the one
source of truth, and the .blend always holds node values that render without
the add-on.

- The signature is stored on the compositor tree, beside the node values it
  describes, so memfile undo and redo restore both together: after an undo
  the next panel change is always compared with what the nodes really hold.
- It is stored only after a sync succeeds: a failed sync is tried again at
  the next check, and its message is kept for the panel (:func:`last_error`),
  printed once.
- Nothing is synced while Blender renders, nor in background mode
  (``blender -b`` workers render the node values saved in the file; scripts
  call :func:`setup.sync` themselves).
"""

import bpy

from .. import compat
from ..pipeline import handlers
from . import setup

#: ``{scene name: message}`` of the last failed sync (cleared by a sync that succeeds).
_errors = {}


def signature(scene):
    return setup.signature(scene)


def last_error(scene):
    """The message of ``scene``'s last failed sync, or None."""
    return _errors.get(scene.name)


def refresh(scene):
    """Sync ``scene``'s nodes if its settings changed since the last sync. Returns whether it
    synced; raises what the sync raised (the handlers catch it)."""
    if not setup.is_set_up(scene):
        return False
    tree = compat.compositor_tree(scene)
    if tree is None or setup.driver(tree) != scene:
        return False
    if tree.get(setup.SIGNATURE_KEY) == setup.signature(scene):
        return False
    setup.sync(scene)
    _errors.pop(scene.name, None)
    return True


def _busy():
    return bpy.app.is_job_running('RENDER')


def _refresh_reported(scene):
    try:
        refresh(scene)
    except Exception as exc:  # never raise into Blender's update loop; retried next time
        msg = "%s: %s" % (type(exc).__name__, exc)
        if _errors.get(scene.name) != msg:
            print("Expressive: compositor nodes of scene %r not updated (tried again at the next "
                  "change): %s" % (scene.name, msg))
        _errors[scene.name] = msg


@bpy.app.handlers.persistent
def _on_depsgraph(scene, *_args):
    if not _busy():
        _refresh_reported(scene)


@bpy.app.handlers.persistent
def _on_load(*_args):
    _errors.clear()


HANDLERS = (("depsgraph_update_post", _on_depsgraph), ("load_post", _on_load))
TIMER_S = 0.5


def _tick():
    if not _busy():
        for scene in bpy.data.scenes:
            _refresh_reported(scene)
    return TIMER_S


def register():
    if bpy.app.background:
        return                  # render workers and scripts: the saved node values, no edits
    handlers.install(HANDLERS)
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=TIMER_S, persistent=True)


def unregister():
    handlers.remove(HANDLERS)
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
    _errors.clear()
