"""Bake Lines to Grease Pencil: the traced line layers as Grease Pencil
strokes, frame by frame (issue 22).

Each frame is rendered as Render Lines renders it (passes from a copy of the
scene), every enabled line layer is traced (:func:`svg_stage.trace_frame`,
the same profiles as the raster layer) and its strokes are placed in 3D
from the depth pass (:func:`core.stroke_space.place_strokes`: on the
surfaces, silhouettes on the near side, every point on its own pixel's
camera ray). They go into one Grease Pencil object (v3, Blender 4.5 and
5.x; the difference is :func:`compat.grease_pencil_data`):

- one GP layer per line layer (its name, its opacity);
- one drawing (keyframe) per baked frame, replaced when that frame is baked
  again;
- per point: position, radius (the brush's half-width in world units at
  that depth), opacity and vertex colour (the brush's colour, vertex-colour
  mix 1 over one "Expressive Lines" stroke material); closed lines are
  cyclic strokes.

A frame without lines gets an empty drawing. The bake object is marked as
ours (a custom property): an object of the same name that is not ours is
never touched; the bake gets another name instead.
"""

import numpy as np

import bpy

from ...core import stroke_space
from .. import compat
from ..passes_io import passes
from . import lines_stage, svg_stage

__all__ = ["OBJECT_NAME", "OWNER_KEY", "MATERIAL_NAME", "bake_object", "bake_frame",
           "write_drawing", "layer_names"]

OBJECT_NAME = "Expressive Lines"
OWNER_KEY = "expressive_lines_bake"
MATERIAL_NAME = "Expressive Lines Stroke"


def layer_names(specs):
    """Unique GP layer names for the line layers, in order."""
    seen, out = set(), []
    for s in specs:
        base = s.name or "Lines"
        name, n = base, 2
        while name in seen:
            name, n = "%s.%03d" % (base, n - 1), n + 1
        seen.add(name)
        out.append(name)
    return out


def _material():
    mat = bpy.data.materials.get(MATERIAL_NAME)
    if mat is None or not mat.is_grease_pencil:
        mat = bpy.data.materials.new(MATERIAL_NAME)
        bpy.data.materials.create_gpencil_data(mat)
        mat[OWNER_KEY] = True
    gps = mat.grease_pencil
    gps.show_stroke = True
    gps.show_fill = False
    gps.color = (0.0, 0.0, 0.0, 1.0)
    return mat


def bake_object(scene, name=OBJECT_NAME):
    """The bake's Grease Pencil object in ``scene``: ours if it exists (marked
    with :data:`OWNER_KEY`), else a new one (named ``name``, or ``name.001``...
    when a user object has that name), linked to the scene's collection."""
    ob = bpy.data.objects.get(name)
    if ob is not None and ob.get(OWNER_KEY) and ob.type == compat.GREASE_PENCIL_OBJECT:
        if scene.collection.objects.get(ob.name) is None and ob.name not in scene.objects:
            scene.collection.objects.link(ob)
        return ob
    data = compat.grease_pencil_data().new(name)
    ob = bpy.data.objects.new(name, data)     # Blender picks name.001 if the name is taken
    ob[OWNER_KEY] = True
    data.materials.append(_material())
    scene.collection.objects.link(ob)
    return ob


def _attribute(attrs, name, kind, domain):
    a = attrs.get(name)
    if a is None:
        a = attrs.new(name, kind, domain)
    return a


def write_drawing(gp_layer, frame, placed, world_to_object):
    """Replace ``gp_layer``'s drawing at ``frame`` with the
    :class:`stroke_space.PlacedStroke` list ``placed`` (world space; stored in
    the object's space). Returns the drawing."""
    frame = int(frame)
    if any(f.frame_number == frame for f in gp_layer.frames):
        gp_layer.frames.remove(frame)
    drawing = gp_layer.frames.new(frame).drawing
    strokes = [s for s in placed if len(s) > 0]
    if not strokes:
        return drawing
    drawing.add_strokes([len(s) for s in strokes])
    P = np.concatenate([s.points for s in strokes]).astype(np.float64)
    M = np.asarray(world_to_object, np.float64)
    P = P @ M[:3, :3].T + M[:3, 3]
    scale = float(np.cbrt(abs(np.linalg.det(M[:3, :3])))) or 1.0
    R = np.concatenate([s.radius for s in strokes]) * scale
    A = np.concatenate([s.opacity for s in strokes])
    C = np.concatenate([s.color for s in strokes])
    RGBA = np.concatenate((C, np.ones((len(C), 1), np.float32)), 1)
    attrs = drawing.attributes
    attrs["position"].data.foreach_set("vector", P.astype(np.float32).ravel())
    _attribute(attrs, "radius", 'FLOAT', 'POINT').data.foreach_set("value", R.astype(np.float32))
    _attribute(attrs, "opacity", 'FLOAT', 'POINT').data.foreach_set("value", A.astype(np.float32))
    _attribute(attrs, "vertex_color", 'FLOAT_COLOR', 'POINT').data.foreach_set(
        "color", RGBA.astype(np.float32).ravel())
    cyc = np.array([s.closed for s in strokes], bool)
    if cyc.any():
        _attribute(attrs, "cyclic", 'BOOLEAN', 'CURVE').data.foreach_set("value", cyc)
    drawing.tag_positions_changed()
    return drawing


def bake_frame(scene, ob, frame, settings, *, engine=None, samples=None, progress=None,
               warnings=None, record=None):
    """Render ``frame``, trace its line layers and write one drawing per layer
    into the GP object ``ob``. Returns ``{layer name: stroke count}``.
    ``progress(stage)`` with stage in [0, 1] after the render and each layer.
    ``record``: a dict that gets ``{layer name: [PlacedStroke]}`` (for checks)."""
    scene.frame_set(int(frame))
    p = passes.render_passes(scene, int(frame), engine=engine, samples=samples)
    if progress is not None:
        progress(0.5)
    if warnings is not None:
        warnings += [w for w in p.warnings if w not in warnings]
    inputs = lines_stage.frame_inputs(p, settings, warnings,
                                      matrices=lines_stage.object_matrices(scene, p.object_names))
    traced = svg_stage.trace_frame(inputs, settings)
    data = ob.data
    inv = np.linalg.inv(np.array(ob.matrix_world, np.float64))
    counts = {}
    for spec, name, layer in zip(settings.enabled, layer_names(settings.enabled), traced):
        gl = data.layers.get(name)
        if gl is None:
            gl = data.layers.new(name)
        gl.opacity = float(spec.opacity)
        placed = stroke_space.place_strokes(layer.strokes, p.depth, p.camera)
        write_drawing(gl, frame, placed, inv)
        counts[name] = len(placed)
        if record is not None:
            record[name] = placed
    if progress is not None:
        progress(1.0)
    return counts
