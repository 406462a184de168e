# SPDX-License-Identifier: GPL-3.0-or-later
"""Expressive rendering: view-dependent curvature, shape-enhancing shading, implicit-brush lines.

Importing this package does not import ``bpy``: ``expressive_addon.core`` is
usable from plain Python. ``register``/``unregister`` load the Blender layer.
"""

__version__ = "0.1.0"


def _modules():
    from .ui import properties, operators, panels
    from .blender import render_hooks
    return (properties, operators, panels, render_hooks)


def register():
    for mod in _modules():
        mod.register()


def unregister():
    for mod in reversed(_modules()):
        mod.unregister()
