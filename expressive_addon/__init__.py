# SPDX-License-Identifier: GPL-3.0-or-later
"""Expressive rendering: view-dependent curvature, shape-enhancing shading, implicit-brush lines.

Importing this package does not import ``bpy``: ``expressive_addon.core`` is
usable from plain Python. ``register``/``unregister`` load the Blender layer.
"""

__version__ = "0.1.0"

_registered = []


def _modules():
    from .ui import properties, operators, line_operators, preset_ui, panels, compositor_ui
    from .blender.pipeline import render_hooks, frame_refresh, viewport
    from .blender.shading import shape_picking
    return (properties, operators, line_operators, preset_ui, panels, compositor_ui, render_hooks,
            frame_refresh, shape_picking, viewport)


def _unregister_at_exit():
    # bpy 4.5 used as a Python module never exits while Python classes or
    # handlers are registered; take ours out before its exit code runs.
    if _registered:
        try:
            unregister()
        except Exception:  # interpreter shutting down: nothing left to protect
            pass


def register():
    import atexit
    if _registered:             # registered already (by Blender, or by a script): once is enough
        return
    for mod in _modules():
        mod.register()
    if not _registered:
        atexit.register(_unregister_at_exit)
    _registered.append(True)


def unregister():
    """Take everything out again; a no-op when not registered. Blender disables add-ons at
    exit after the at-exit hook may already have unregistered (the bpy module), so this is
    called twice there: the second call must not unregister classes a second time."""
    import atexit
    if not _registered:
        return
    for mod in reversed(_modules()):
        mod.unregister()
    _registered.clear()
    atexit.unregister(_unregister_at_exit)
