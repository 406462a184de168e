"""The compositor path: the thesis's per-pixel methods as Blender compositor
node groups (defined as data in ``node_groups/compositor/``), which render
inside every frame Blender writes, live in the EEVEE viewport, and need no
add-on at render time.

- :mod:`.groups` turns settings into build parameters and ensures the groups
  ("Expressive Descriptor (Compositor)", "Expressive Lines (Compositor)");
- :mod:`.setup` inserts them into a scene's compositor tree without touching
  the user's nodes, and checks a scene for what the compositor path needs.
"""
