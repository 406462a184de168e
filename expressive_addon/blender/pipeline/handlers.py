"""Install and remove ``bpy.app.handlers`` entries given as ``(list name, function)`` pairs."""

import bpy


def install(pairs):
    for name, fn in pairs:
        lst = getattr(bpy.app.handlers, name)
        if fn not in lst:
            lst.append(fn)


def remove(pairs):
    for name, fn in pairs:
        lst = getattr(bpy.app.handlers, name)
        while fn in lst:
            lst.remove(fn)
