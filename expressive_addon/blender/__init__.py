"""The Blender layer: the only package (with ``ui``) that imports ``bpy``."""
