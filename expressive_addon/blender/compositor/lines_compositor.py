"""Bring the line layers' image sequences into the user's own compositor tree.

:func:`add_to_compositor` adds, for every line layer, an Image node reading
``lines_<layer>.<frame>.png`` (written by the lines stage) as an image
sequence and an "Expressive Lines Over" group node (Alpha Over with an
Opacity input) that lays it over the previous one, starting from the Render
Layers image. Nodes and links already in the tree are never removed or
rewired; the last group's output is connected to the compositor's output
only in a tree made here. Running it again reuses the nodes it made.
"""

import os

import bpy

from .. import compat
from ..passes_io import export
from ..lines import lines_stage

GROUP_NAME = "Expressive Lines Over"
NODE_KEY = "expressive_lines_layer"
GROUP_KEY = "expressive_lines_group"


def ensure_group():
    """The compositor group ``Expressive Lines Over`` (made once; a user's group
    of the same name is left alone)."""
    for g in bpy.data.node_groups:
        if g.get(GROUP_KEY):
            return g
    g = bpy.data.node_groups.new(GROUP_NAME, 'CompositorNodeTree')
    g[GROUP_KEY] = 1
    g.interface.new_socket("Image", in_out='INPUT', socket_type='NodeSocketColor')
    g.interface.new_socket("Lines", in_out='INPUT', socket_type='NodeSocketColor')
    op = g.interface.new_socket("Opacity", in_out='INPUT', socket_type='NodeSocketFloat')
    op.default_value, op.min_value, op.max_value = 1.0, 0.0, 1.0
    op.description = "How much of the line layer is laid over the image"
    g.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    gi, go = g.nodes.new('NodeGroupInput'), g.nodes.new('NodeGroupOutput')
    ao = g.nodes.new('CompositorNodeAlphaOver')
    gi.location, ao.location, go.location = (-300, 0), (0, 0), (300, 0)
    fac, bg, fg = compat.alpha_over_sockets(ao)
    g.links.new(gi.outputs[0], bg)
    g.links.new(gi.outputs[1], fg)
    g.links.new(gi.outputs[2], fac)
    g.links.new(ao.outputs[0], go.inputs[0])
    return g


def _stored_path(path):
    """``path`` as a saved .blend should hold it: relative to the file (``//``), so the project
    folder can move or go to a farm; absolute while the file is unsaved or on another drive."""
    if not bpy.data.filepath:
        return path
    try:
        return bpy.path.relpath(path)
    except ValueError:              # another drive (Windows): no relative form
        return path


def _sequence_image(path, name):
    for img in bpy.data.images:
        if img.source == 'SEQUENCE' and os.path.normpath(bpy.path.abspath(img.filepath)) == \
                os.path.normpath(path):
            if img.filepath != _stored_path(path):
                img.filepath = _stored_path(path)
            return img
    img = bpy.data.images.new(name, 8, 8, alpha=True)
    img.source = 'SEQUENCE'
    img.filepath = _stored_path(path)
    return img


def add_to_compositor(scene):
    """Add the line layers to ``scene``'s compositor. Returns the group nodes, in order."""
    st = scene.expressive
    specs = [l.to_spec() for l in st.line_layers if l.enabled]
    if not specs:
        raise ValueError("no line layer is enabled")
    folder = lines_stage.layer_folder(export.resolve_folder(st.output_dir), scene.frame_start,
                                      lines_stage.LinesSettings.from_scene(scene))
    tree, out, created = compat.ensure_compositor_tree(scene)
    group = ensure_group()
    rl = next((n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers'), None)
    prev = rl.outputs["Image"] if rl is not None else None
    x0, y0 = (rl.location.x + 300, rl.location.y - 300) if rl is not None else (0, -300)
    made = []
    for i, (spec, stem) in enumerate(zip(specs, lines_stage.layer_file_names(specs))):
        path = lines_stage.frame_file(folder, scene.frame_start, stem)
        key = os.path.basename(lines_stage.frame_file(folder, 0, stem))
        img_node = next((n for n in tree.nodes if n.get(NODE_KEY) == key
                         and n.bl_idname == 'CompositorNodeImage'), None)
        if img_node is None:
            img_node = tree.nodes.new('CompositorNodeImage')
            img_node[NODE_KEY] = key
            img_node.location = (x0 + 250 * i, y0 - 250)
        img_node.image = _sequence_image(path, stem)
        img_node.label = "Lines: " + spec.name
        img_node.frame_start = scene.frame_start
        img_node.frame_offset = scene.frame_start - 1
        img_node.frame_duration = scene.frame_end - scene.frame_start + 1
        img_node.use_auto_refresh = True
        grp = next((n for n in tree.nodes if n.get(NODE_KEY) == key
                    and n.bl_idname == 'CompositorNodeGroup'), None)
        if grp is None:
            grp = tree.nodes.new('CompositorNodeGroup')
            grp[NODE_KEY] = key
            grp.node_tree = group
            grp.location = (x0 + 250 * i, y0)
            if prev is not None:
                tree.links.new(prev, grp.inputs[0])
            tree.links.new(img_node.outputs["Image"], grp.inputs[1])
        grp.label = "Over: " + spec.name
        grp.inputs[2].default_value = 1.0          # the layer image already has its opacity
        prev = grp.outputs[0]
        made.append(grp)
    if created and out is not None and prev is not None:
        tree.links.new(prev, out.inputs[0])
    return made
