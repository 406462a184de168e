"""Deterministic builders of the demo scenes (no downloaded assets).

Five scenes, each built by ``build_<name>(scene)`` into an empty scene:

* ``relief``     an engraved stone tablet: a 401 x 301 height-field grid whose
                 vertices carry engraved letters, a border, rosettes, pits and
                 weathering (thesis fig. 8.5), closed into a solid slab.
* ``wavy``       the height field h(x) = cos(|x|) / (1 + 0.2 |x|) (thesis fig. 7.2)
                 on a 301 x 301 grid over [-6 pi, 6 pi]^2, viewed obliquely.
* ``turntable``  a subdivided Suzanne on a pedestal turning 360 degrees over
                 frames 1-24 (linear keyframes, seamless loop).
* ``deforming``  a fluted column that bends and twists over frames 1-48
                 (keyframed shape keys).
* ``scan``       a scan-like rock: a closed, smooth-shaded triangle mesh of
                 55 488 faces (a cube-sphere deformed by a few low-frequency
                 lobes, with five octaves of fine Perlin displacement, like a
                 3D scan's bumpy surface), no ground (the silhouette meets a
                 background of infinite depth), 960x720, turning 4 degrees per
                 frame over frames 1-8 (issue 13: line quality on real scans).

Command line (from the repository root, with a bpy-module Python)::

    python demo_blend/build_demos.py [--out DIR] [--only relief,wavy]

The same seed (``np.random.default_rng(0)``) and the same arithmetic give the
same vertex data on every run.
"""

import argparse
import math
import os
import sys
import time

import numpy as np

import bpy
import bmesh
from mathutils import Vector

try:
    from expressive_addon.blender import compat
except ImportError:  # run as a script: put the repository root on sys.path
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from expressive_addon.blender import compat

DEMO_DIR = os.path.dirname(os.path.abspath(__file__))
SEED = 0

RES_X, RES_Y = 640, 480
EEVEE_SAMPLES = 16
CYCLES_SAMPLES = 16


# --------------------------------------------------------------------------
# Shared helpers

def mesh_from_arrays(name, verts, faces_flat, face_sizes):
    """A mesh from NumPy arrays: (N, 3) vertices, flat corner indices, corners per face."""
    verts = np.ascontiguousarray(verts, dtype=np.float32).reshape(-1, 3)
    faces_flat = np.ascontiguousarray(faces_flat, dtype=np.int32).ravel()
    face_sizes = np.ascontiguousarray(face_sizes, dtype=np.int32).ravel()
    if int(face_sizes.sum()) != faces_flat.size:
        raise ValueError("face sizes sum to %d, but %d corner indices were given"
                         % (int(face_sizes.sum()), faces_flat.size))
    starts = np.zeros(face_sizes.size, dtype=np.int32)
    np.cumsum(face_sizes[:-1], out=starts[1:])

    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.ravel())
    me.loops.add(faces_flat.size)
    me.loops.foreach_set("vertex_index", faces_flat)
    me.polygons.add(face_sizes.size)
    me.polygons.foreach_set("loop_start", starts)
    me.update(calc_edges=True)
    return me


def grid_faces(nx, ny, offset=0):
    """Quad corner indices of an nx x ny vertex grid (index = j * nx + i), normals +z."""
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
    v00 = (j * nx + i).ravel() + offset
    quads = np.stack([v00, v00 + 1, v00 + nx + 1, v00 + nx], axis=1)
    return quads.ravel(), np.full(len(v00), 4, dtype=np.int32)


def set_smooth(me, smooth=True, face_mask=None):
    flags = np.full(len(me.polygons), bool(smooth))
    if face_mask is not None:
        flags = np.where(face_mask, bool(smooth), not smooth)
    me.polygons.foreach_set("use_smooth", flags)


def principled_material(name, color, roughness=0.5, metallic=0.0):
    """A material with one plain Principled BSDF into the Material Output."""
    mat = bpy.data.materials.new(name)
    tree = compat.ensure_node_tree(mat)
    tree.nodes.clear()
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (-300, 0)
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    out.location = (0, 0)
    tree.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*color, 1.0)
    return mat


def add_object(scene, name, data, material=None, pass_index=1, location=(0, 0, 0)):
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    obj.pass_index = pass_index
    if material is not None:
        data.materials.append(material)
    scene.collection.objects.link(obj)
    return obj


def look_at(obj, target):
    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat('-Z', 'Y').to_euler()


def add_camera(scene, location, target, lens=50.0, name="Camera"):
    cam = bpy.data.cameras.new(name)
    cam.type = 'PERSP'
    cam.lens = lens
    cam.clip_start = 0.05
    cam.clip_end = 500.0
    obj = bpy.data.objects.new(name, cam)
    obj.location = location
    look_at(obj, target)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def add_sun(scene, direction, strength=3.0, angle_deg=2.0, name="Sun"):
    """A sun shining along ``direction`` (pointing from the sun toward the scene)."""
    light = bpy.data.lights.new(name, 'SUN')
    light.energy = strength
    light.angle = math.radians(angle_deg)
    obj = bpy.data.objects.new(name, light)
    obj.location = -Vector(direction).normalized() * 10.0
    obj.rotation_euler = Vector(direction).to_track_quat('-Z', 'Y').to_euler()
    scene.collection.objects.link(obj)
    return obj


def add_area(scene, location, target, power=200.0, size=3.0, name="Fill"):
    light = bpy.data.lights.new(name, 'AREA')
    light.energy = power
    light.size = size
    obj = bpy.data.objects.new(name, light)
    obj.location = location
    look_at(obj, target)
    scene.collection.objects.link(obj)
    return obj


def add_world(scene, color, strength=1.0, name="World"):
    world = bpy.data.worlds.new(name)
    tree = compat.ensure_node_tree(world)
    tree.nodes.clear()
    bg = tree.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    out = tree.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    tree.links.new(bg.outputs["Background"], out.inputs["Surface"])
    world.color = color
    scene.world = world
    return world


def ground_plane(scene, size, z, material, pass_index, name="Ground"):
    h = size / 2.0
    verts = [(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)]
    me = mesh_from_arrays(name, verts, [0, 1, 2, 3], [4])
    return add_object(scene, name, me, material, pass_index)


def setup_render(scene, frame_start=1, frame_end=1):
    """Render settings shared by the demos; called last by each builder."""
    r = scene.render
    r.engine = compat.EEVEE
    r.resolution_x, r.resolution_y = RES_X, RES_Y
    r.resolution_percentage = 100
    r.fps = 24
    compat.set_eevee_samples(scene, EEVEE_SAMPLES)
    scene.cycles.samples = CYCLES_SAMPLES
    scene.cycles.device = 'CPU'
    scene.frame_start = frame_start
    scene.frame_end = frame_end
    # Evaluate at the first frame so matrix_world and the like are valid at once.
    scene.frame_set(frame_start)


def vertex_hash(obj, evaluated=False, depsgraph=None):
    """SHA-256 of an object's vertex coordinates (float32), for determinism checks."""
    import hashlib
    if evaluated:
        ev = obj.evaluated_get(depsgraph)
        me = ev.to_mesh()
        try:
            co = np.empty(len(me.vertices) * 3, dtype=np.float32)
            me.vertices.foreach_get("co", co)
        finally:
            ev.to_mesh_clear()
    else:
        co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
        obj.data.vertices.foreach_get("co", co)
    return hashlib.sha256(co.tobytes()).hexdigest()


# --------------------------------------------------------------------------
# relief: engraved stone tablet

TABLET_HALF = (2.0, 1.5)       # half extent in x, y
TABLET_GRID = (401, 301)       # vertices in x, y (spacing 0.01)
TABLET_THICKNESS = 0.3
GROOVE_HALF_WIDTH = 0.04
GROOVE_DEPTH = 0.035

# A small stroke font: polylines in a cell of width 0.6 and height 1.
_ARC_R = [(0.32 + 0.25 * math.cos(a), 0.75 + 0.25 * math.sin(a))
          for a in np.linspace(math.pi / 2, -math.pi / 2, 13)]
STROKE_FONT = {
    "R": [[(0, 0), (0, 1)], [(0, 1)] + _ARC_R + [(0, 0.5)], [(0.22, 0.5), (0.6, 0)]],
    "E": [[(0.58, 1), (0, 1), (0, 0), (0.58, 0)], [(0, 0.52), (0.42, 0.52)]],
    "L": [[(0, 1), (0, 0), (0.58, 0)]],
    "I": [[(0.3, 0), (0.3, 1)], [(0.1, 1), (0.5, 1)], [(0.1, 0), (0.5, 0)]],
    "F": [[(0.58, 1), (0, 1), (0, 0)], [(0, 0.52), (0.42, 0.52)]],
}


def _text_segments(text, origin, height, advance):
    """Line segments (M, 2, 2) of ``text`` in the stroke font."""
    segs = []
    for k, ch in enumerate(text):
        for poly in STROKE_FONT[ch]:
            p = np.array(poly, dtype=np.float64) * height
            p[:, 0] += origin[0] + k * advance
            p[:, 1] += origin[1]
            segs.extend(zip(p[:-1], p[1:]))
    return np.array(segs, dtype=np.float64)


def _distance_to_segments(px, py, segs):
    """Distance from each point to the nearest of the segments (vectorised)."""
    d2 = np.full(px.shape, np.inf)
    for (ax, ay), (bx, by) in segs:
        ex, ey = bx - ax, by - ay
        t = ((px - ax) * ex + (py - ay) * ey) / max(ex * ex + ey * ey, 1e-12)
        t = np.clip(t, 0.0, 1.0)
        dx, dy = px - (ax + t * ex), py - (ay + t * ey)
        np.minimum(d2, dx * dx + dy * dy, out=d2)
    return np.sqrt(d2)


def relief_height(x, y, rng):
    """Height of the tablet's top surface at (x, y) (float64 arrays)."""
    hx, hy = TABLET_HALF
    # Engraved strokes: letters, a rule, a border and rosette rings, all one
    # distance field, cut with a U-shaped chisel profile.
    text = "RELIEF"
    height, advance = 0.78, 0.57
    width = (len(text) - 1) * advance + 0.6 * height
    segs = _text_segments(text, (-width / 2.0, 0.05), height, advance)
    d = _distance_to_segments(x, y, segs)
    rule = np.array([[(-1.55, -0.2), (1.55, -0.2)]])
    d = np.minimum(d, _distance_to_segments(x, y, rule))
    # border: distance to a rectangle inset 0.17 from the edge
    qx, qy = np.abs(x) - (hx - 0.17), np.abs(y) - (hy - 0.17)
    box = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
    d = np.minimum(d, np.abs(box))
    # rosettes: two concentric rings each, with a raised boss in the middle
    boss = np.zeros_like(x)
    centres = [(-1.3 + 0.65 * k, -0.78) for k in range(5)]
    for cx, cy in centres:
        r = np.hypot(x - cx, y - cy)
        d = np.minimum(d, np.abs(r - 0.26))
        d = np.minimum(d, np.abs(r - 0.14))
        boss += 0.03 * np.exp(-(r / 0.06) ** 2)
    u = np.clip(d / GROOVE_HALF_WIDTH, 0.0, 1.0)
    z = -GROOVE_DEPTH * (1.0 - u * u) + boss

    # Pits: small random dimples.
    n_pits = 70
    px = rng.uniform(-hx + 0.1, hx - 0.1, n_pits)
    py = rng.uniform(-hy + 0.1, hy - 0.1, n_pits)
    pr = rng.uniform(0.015, 0.045, n_pits)
    pd = rng.uniform(0.004, 0.012, n_pits)
    for cx, cy, rr, dd in zip(px, py, pr, pd):
        z -= dd * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (rr * rr))

    # Weathering: a sum of plane waves with a 1/f spectrum.
    n_waves = 48
    freq = rng.uniform(8.0, 90.0, n_waves)
    theta = rng.uniform(0.0, 2.0 * math.pi, n_waves)
    phase = rng.uniform(0.0, 2.0 * math.pi, n_waves)
    amp = 0.012 / freq
    for f, th, ph, a in zip(freq, theta, phase, amp):
        z += a * np.cos(f * (x * math.cos(th) + y * math.sin(th)) + ph)

    # Rounded outer edge: a quarter-circle bevel of radius 0.08.
    e = np.minimum(hx - np.abs(x), hy - np.abs(y))
    rb = 0.08
    t = np.clip(rb - e, 0.0, rb)
    z -= rb - np.sqrt(rb * rb - t * t)
    return z


def build_relief(scene):
    """An engraved stone tablet with the detail in its vertices. Returns the tablet."""
    rng = np.random.default_rng(SEED)
    nx, ny = TABLET_GRID
    hx, hy = TABLET_HALF
    xs = np.linspace(-hx, hx, nx)
    ys = np.linspace(-hy, hy, ny)
    x, y = np.meshgrid(xs, ys)
    z = relief_height(x, y, rng)
    top = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)

    # Boundary loop of the top grid, counter-clockwise seen from above.
    idx = np.arange(nx * ny).reshape(ny, nx)
    ring = np.concatenate([idx[0, :], idx[1:, -1], idx[-1, -2::-1], idx[-2:0:-1, 0]])
    nr = len(ring)
    bottom = top[ring].copy()
    bottom[:, 2] = -TABLET_THICKNESS
    verts = np.concatenate([top, bottom])

    tf, ts = grid_faces(nx, ny)
    b = nx * ny + np.arange(nr)
    k1 = (np.arange(nr) + 1) % nr
    sides = np.stack([ring, b, b[k1], ring[k1]], axis=1).ravel()
    cap = b[::-1]
    faces = np.concatenate([tf, sides, cap])
    sizes = np.concatenate([ts, np.full(nr, 4, dtype=np.int32), [nr]])

    me = mesh_from_arrays("StoneTablet", verts, faces, sizes)
    smooth = np.zeros(len(sizes), dtype=bool)
    smooth[:len(ts)] = True
    set_smooth(me, True, smooth)

    stone = principled_material("Stone", (0.62, 0.58, 0.52), roughness=0.7)
    tablet = add_object(scene, "StoneTablet", me, stone, pass_index=1)
    tablet["expressive_demo"] = "relief"
    tablet["relief_grid"] = [nx, ny]
    ground = principled_material("GroundMat", (0.25, 0.27, 0.3), roughness=0.9)
    ground_plane(scene, 30.0, -TABLET_THICKNESS, ground, pass_index=2)

    add_camera(scene, (0.0, -4.2, 4.1), (0.0, -0.1, -0.05), lens=42.0)
    add_sun(scene, (0.6, 0.45, -0.45), strength=4.0, angle_deg=1.5, name="Sun")
    add_area(scene, (-4.0, -4.0, 4.0), (0, 0, 0), power=300.0, size=4.0, name="Fill")
    add_world(scene, (0.42, 0.46, 0.52), strength=0.4)
    setup_render(scene)
    return tablet


# --------------------------------------------------------------------------
# wavy: h(x) = cos(|x|) / (1 + 0.2 |x|)

WAVY_EXTENT = 6.0 * math.pi
WAVY_GRID = 301


def wavy_height(x, y):
    r = np.hypot(x, y)
    return np.cos(r) / (1.0 + 0.2 * r)


def build_wavy(scene):
    """The radial height field of thesis fig. 7.2 as a grid mesh. Returns the surface."""
    n = WAVY_GRID
    s = np.linspace(-WAVY_EXTENT, WAVY_EXTENT, n)
    x, y = np.meshgrid(s, s)
    # Heights from the float32 coordinates actually stored, so z = h(x, y) holds
    # for the mesh data to float32 rounding.
    x32, y32 = x.astype(np.float32), y.astype(np.float32)
    z = wavy_height(x32.astype(np.float64), y32.astype(np.float64))
    verts = np.stack([x32.ravel(), y32.ravel(), z.ravel()], axis=1)
    faces, sizes = grid_faces(n, n)
    me = mesh_from_arrays("WavySurface", verts, faces, sizes)
    set_smooth(me, True)

    mat = principled_material("WavyMat", (0.72, 0.74, 0.78), roughness=0.45)
    obj = add_object(scene, "WavySurface", me, mat, pass_index=1)
    obj["expressive_demo"] = "wavy"
    obj["height_field"] = "cos(r) / (1 + 0.2 r), r = |(x, y)|"
    obj["extent"] = WAVY_EXTENT

    add_camera(scene, (0.0, -27.0, 11.0), (0.0, 0.0, -2.0), lens=32.0)
    add_sun(scene, (0.35, 0.8, -0.4), strength=3.5, name="Sun")
    add_world(scene, (0.5, 0.55, 0.62), strength=0.5)
    setup_render(scene)
    return obj


# --------------------------------------------------------------------------
# turntable: Suzanne turning 360 degrees

TURNTABLE_FRAMES = 24


def _bmesh_to_mesh(bm, name):
    me = bpy.data.meshes.new(name)
    bm.to_mesh(me)
    bm.free()
    return me


def build_turntable(scene):
    """Subdivided Suzanne on a pedestal, one turn over frames 1-24. Returns Suzanne."""
    bm = bmesh.new()
    bmesh.ops.create_monkey(bm)
    me = _bmesh_to_mesh(bm, "Suzanne")
    set_smooth(me, True)
    mat = principled_material("SuzanneMat", (0.8, 0.45, 0.3), roughness=0.4)
    suzanne = add_object(scene, "Suzanne", me, mat, pass_index=1, location=(0.0, 0.0, 0.0))
    sub = suzanne.modifiers.new("Subdivision", 'SUBSURF')
    sub.levels = 2
    sub.render_levels = 2
    suzanne["expressive_demo"] = "turntable"

    # One full turn from frame 1 to frame 1 + N; the scene ends at frame N, so
    # the loop is seamless and frame 1 + N/2 is the half turn.
    suzanne.rotation_euler = (0.0, 0.0, 0.0)
    suzanne.keyframe_insert("rotation_euler", index=2, frame=1)
    suzanne.rotation_euler = (0.0, 0.0, 2.0 * math.pi)
    suzanne.keyframe_insert("rotation_euler", index=2, frame=1 + TURNTABLE_FRAMES)
    suzanne.rotation_euler = (0.0, 0.0, 0.0)
    compat.set_keyframe_interpolation(suzanne, 'LINEAR')

    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=True, cap_tris=False, segments=64,
                          radius1=1.5, radius2=1.5, depth=0.4)
    # A smooth round side with sharp rims: the 64 facets would otherwise be
    # creases (and ridge lines) of their own.
    for f in bm.faces:
        f.smooth = True
    for e in bm.edges:
        e.smooth = not (e.is_manifold and e.calc_face_angle(0.0) > math.radians(30.0))
    pedestal_me = _bmesh_to_mesh(bm, "Pedestal")
    pmat = principled_material("PedestalMat", (0.55, 0.57, 0.6), roughness=0.6)
    add_object(scene, "Pedestal", pedestal_me, pmat, pass_index=2, location=(0.0, 0.0, -1.2))

    add_camera(scene, (0.0, -6.5, 1.6), (0.0, 0.0, -0.1), lens=50.0)
    add_sun(scene, (0.5, 0.7, -0.6), strength=3.0, name="Sun")
    add_area(scene, (-3.0, -3.0, 2.5), (0, 0, 0), power=150.0, size=2.0, name="Fill")
    add_world(scene, (0.35, 0.38, 0.45), strength=0.5)
    setup_render(scene, 1, TURNTABLE_FRAMES)
    return suzanne


# --------------------------------------------------------------------------
# deforming: a fluted column bending and twisting (shape keys)

COLUMN_HEIGHT = 3.0
COLUMN_RINGS = 61
COLUMN_SEGMENTS = 48
DEFORM_FRAMES = 48


def _column_section(phi):
    """Radius of the fluted cross-section (eight flutes)."""
    return 0.35 * (1.0 + 0.12 * np.cos(8.0 * phi))


def build_deforming(scene):
    """A fluted column with BendRight, BendLeft and Twist shape keys keyed over frames 1-48."""
    nr, ns, L = COLUMN_RINGS, COLUMN_SEGMENTS, COLUMN_HEIGHT
    phi = np.linspace(0.0, 2.0 * math.pi, ns, endpoint=False)
    zz = np.linspace(0.0, L, nr)
    P, Z = np.meshgrid(phi, zz)  # (nr, ns)
    R = _column_section(P)
    side = np.stack([(R * np.cos(P)).ravel(), (R * np.sin(P)).ravel(), Z.ravel()], axis=1)
    verts = np.concatenate([side, [[0.0, 0.0, 0.0], [0.0, 0.0, L]]])
    c0, c1 = nr * ns, nr * ns + 1

    # Side quads (outward normals), then triangle fans for the caps.
    j, i = np.meshgrid(np.arange(nr - 1), np.arange(ns), indexing="ij")
    a = (j * ns + i).ravel()
    b = (j * ns + (i + 1) % ns).ravel()
    quads = np.stack([a, b, b + ns, a + ns], axis=1).ravel()
    k = np.arange(ns)
    bottom = np.stack([np.full(ns, c0), (k + 1) % ns, k], axis=1).ravel()
    topr = (nr - 1) * ns
    top = np.stack([np.full(ns, c1), topr + k, topr + (k + 1) % ns], axis=1).ravel()
    faces = np.concatenate([quads, bottom, top])
    sizes = np.concatenate([np.full(len(a), 4), np.full(2 * ns, 3)])
    me = mesh_from_arrays("FlutedColumn", verts, faces, sizes)
    smooth = np.zeros(len(sizes), dtype=bool)
    smooth[:len(a)] = True
    set_smooth(me, True, smooth)

    mat = principled_material("ColumnMat", (0.35, 0.55, 0.8), roughness=0.35)
    col = add_object(scene, "FlutedColumn", me, mat, pass_index=1)
    col["expressive_demo"] = "deforming"

    col.shape_key_add(name="Basis", from_mix=False)
    base = np.asarray(verts, dtype=np.float64)
    x, y, z = base[:, 0], base[:, 1], base[:, 2]

    # Bend: the axis becomes a quarter circle in the xz plane, base fixed,
    # toward +x (right) or -x (left). Left is its own key: a negative value of
    # the right key would extrapolate linearly instead of bending.
    theta = math.pi / 2.0
    Rb = L / theta
    ang = theta * z / L

    def bend(sign):
        arm = Rb - sign * x
        return np.stack([sign * (Rb - arm * np.cos(ang)), y, arm * np.sin(ang)], axis=1)

    bent, bent_left = bend(1.0), bend(-1.0)
    # Twist: the cross-section turns by 120 degrees from bottom to top.
    tw = (2.0 * math.pi / 3.0) * z / L
    twisted = np.stack([x * np.cos(tw) - y * np.sin(tw), x * np.sin(tw) + y * np.cos(tw), z], axis=1)
    for name, co in (("BendRight", bent), ("BendLeft", bent_left), ("Twist", twisted)):
        kb = col.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", co.astype(np.float32).ravel())
    key = col.data.shape_keys
    key.name = "FlutedColumnKeys"

    # Bend right, back, left, back; twist in and out once: a 48-frame loop.
    keys = {
        "BendRight": ((1, 0.0), (13, 1.0), (25, 0.0), (49, 0.0)),
        "BendLeft": ((1, 0.0), (25, 0.0), (37, 1.0), (49, 0.0)),
        "Twist": ((1, 0.0), (25, 1.0), (49, 0.0)),
    }
    for name, points in keys.items():
        kb = key.key_blocks[name]
        for frame, value in points:
            kb.value = value
            kb.keyframe_insert("value", frame=frame)
        kb.value = 0.0

    gmat = principled_material("GroundMat", (0.3, 0.3, 0.32), roughness=0.9)
    ground_plane(scene, 30.0, 0.0, gmat, pass_index=2)

    add_camera(scene, (0.0, -7.5, 2.4), (0.0, 0.0, 1.5), lens=42.0)
    add_sun(scene, (0.4, 0.6, -0.6), strength=3.0, name="Sun")
    add_area(scene, (-3.5, -3.5, 3.0), (0, 0, 1.5), power=200.0, size=3.0, name="Fill")
    add_world(scene, (0.4, 0.42, 0.48), strength=0.5)
    setup_render(scene, 1, DEFORM_FRAMES)
    return col


# --------------------------------------------------------------------------
# scan: a scan-like rock with fine fractal displacement

SCAN_CELLS = 68            # cube-sphere cells per cube-face side: 6 * 68^2 * 2 = 55 488 triangles
SCAN_FRAMES = 8
SCAN_DEGREES_PER_FRAME = 4.0
SCAN_RES = (960, 720)
#: Low-frequency lobes of the base shape: (direction, amplitude, width).
SCAN_LOBES = (
    ((0.1, 0.0, 1.0), 0.30, 0.12),     # a domed top
    ((0.9, -0.4, 0.35), 0.30, 0.10),   # shoulders
    ((-0.8, -0.45, 0.1), 0.26, 0.12),
    ((0.0, -1.0, -0.25), -0.16, 0.06), # a hollow facing the camera
    ((-0.3, 0.9, 0.5), 0.22, 0.10),
    ((0.55, 0.3, -0.9), -0.14, 0.10),
    ((0.3, -0.7, 0.75), 0.12, 0.05),   # a brow
)
#: Medium-scale irregularity of the shape (octaves of 3D Perlin noise, see
#: :func:`fractal_noise`) and the fine displacement, relative to the radius.
SCAN_SHAPE_NOISE = dict(octaves=2, frequency=0.9, amplitude=0.16, lacunarity=2.1, gain=0.45)
SCAN_NOISE = dict(octaves=5, frequency=3.5, amplitude=0.026, lacunarity=2.0, gain=0.55)


def cube_sphere(n):
    """(unit vertices (V, 3) float64, triangles (F, 3) int) of a cube whose six
    faces are n x n grids, projected on the sphere with the equal-angle map
    (cells of about equal size). Seams are welded (vertices are keyed on the
    cube's integer lattice), so the mesh is closed; triangles face outward."""
    k = np.arange(n + 1) - n / 2.0                       # lattice coordinates
    a, b = np.meshgrid(k, k, indexing="ij")
    h = np.full_like(a, n / 2.0)
    faces_pts = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            comp = [None, None, None]
            comp[axis] = sign * h
            others = [i for i in range(3) if i != axis]
            comp[others[0]], comp[others[1]] = a, b
            faces_pts.append(np.stack(comp, -1))         # (n+1, n+1, 3)
    lattice = np.stack(faces_pts)                         # (6, n+1, n+1, 3)
    keys = np.round(2 * lattice).astype(np.int64).reshape(-1, 3)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    idx = inv.reshape(6, n + 1, n + 1)
    # equal-angle projection: cube coordinate u in [-1, 1] -> tan(u pi / 4)
    cube = uniq / float(n)                                 # in [-1, 1]
    v = np.tan(cube * (np.pi / 4.0))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    i00 = idx[:, :-1, :-1].reshape(-1)
    i10 = idx[:, 1:, :-1].reshape(-1)
    i11 = idx[:, 1:, 1:].reshape(-1)
    i01 = idx[:, :-1, 1:].reshape(-1)
    return v, (i00, i10, i11, i01)


def _perlin3(p, perm, grads):
    """Perlin gradient noise at points p (N, 3), about in [-1, 1]."""
    pi = np.floor(p).astype(np.int64)
    f = p - pi
    u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)        # quintic fade
    out = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                h = perm[(perm[(perm[(pi[:, 0] + dx) & 255] + pi[:, 1] + dy) & 255]
                          + pi[:, 2] + dz) & 255]
                g = grads[h & 15]
                d = f - np.array([dx, dy, dz], np.float64)
                dot = (g * d).sum(1)
                wx = u[:, 0] if dx else 1.0 - u[:, 0]
                wy = u[:, 1] if dy else 1.0 - u[:, 1]
                wz = u[:, 2] if dz else 1.0 - u[:, 2]
                out = out + wx * wy * wz * dot
    return out


def fractal_noise(p, rng, octaves, frequency, amplitude, lacunarity, gain):
    """Sum of ``octaves`` of Perlin noise at points p (N, 3): octave i has
    frequency frequency * lacunarity^i and amplitude amplitude * gain^i, each
    its own permutation and offset (from ``rng``)."""
    grads = np.array([[1, 1, 0], [-1, 1, 0], [1, -1, 0], [-1, -1, 0], [1, 0, 1], [-1, 0, 1],
                      [1, 0, -1], [-1, 0, -1], [0, 1, 1], [0, -1, 1], [0, 1, -1], [0, -1, -1],
                      [1, 1, 0], [-1, 1, 0], [0, -1, 1], [0, -1, -1]], np.float64)
    out = np.zeros(len(p))
    for i in range(octaves):
        perm = rng.permutation(256)
        offset = rng.uniform(0.0, 256.0, 3)
        out += amplitude * gain ** i * _perlin3(p * (frequency * lacunarity ** i) + offset,
                                                perm, grads)
    return out


def scan_arrays(n=SCAN_CELLS, seed=SEED):
    """(vertices (V, 3) float64, triangles (F, 3) int32) of the scan-like rock."""
    rng = np.random.default_rng(seed)
    d, (i00, i10, i11, i01) = cube_sphere(n)
    # base shape: an ellipsoid with lobes (smooth bumps and hollows)
    r = np.ones(len(d))
    for c, amp, width in SCAN_LOBES:
        c = np.asarray(c, np.float64) / np.linalg.norm(c)
        r += amp * np.exp(-(1.0 - d @ c) / width)
    r *= 1.0 + fractal_noise(d, rng, **SCAN_SHAPE_NOISE)
    base = d * r[:, None] * np.array([1.0, 0.82, 1.1])
    # fine fractal displacement along the direction from the centre
    bumps = fractal_noise(base, rng, **SCAN_NOISE)
    verts = base * (1.0 + bumps)[:, None]
    # each quad split along a random diagonal (a scan's triangulation is irregular)
    flip = rng.random(len(i00)) < 0.5
    t1 = np.where(flip[:, None], np.stack([i00, i10, i11], 1), np.stack([i00, i10, i01], 1))
    t2 = np.where(flip[:, None], np.stack([i00, i11, i01], 1), np.stack([i10, i11, i01], 1))
    tris = np.concatenate([t1, t2])
    # outward winding: the normal points away from the centre
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    inward = (np.cross(b - a, c - a) * (a + b + c)).sum(1) < 0
    tris[inward] = tris[inward][:, ::-1]
    return verts, tris.astype(np.int32)


def build_scan(scene):
    """A scan-like rock (55 488 smooth-shaded triangles, fine bumpy detail) on an
    infinite-depth background, turning 4 degrees per frame over frames 1-8.
    Returns the rock."""
    verts, tris = scan_arrays()
    me = mesh_from_arrays("ScanRock", verts, tris.ravel(), np.full(len(tris), 3, np.int32))
    set_smooth(me, True)
    mat = principled_material("ScanClay", (0.45, 0.42, 0.38), roughness=0.7)
    rock = add_object(scene, "ScanRock", me, mat, pass_index=1)
    rock["expressive_demo"] = "scan"

    rock.rotation_euler = (0.0, 0.0, 0.0)
    rock.keyframe_insert("rotation_euler", index=2, frame=1)
    rock.rotation_euler = (0.0, 0.0, math.radians(SCAN_DEGREES_PER_FRAME * SCAN_FRAMES))
    rock.keyframe_insert("rotation_euler", index=2, frame=1 + SCAN_FRAMES)
    rock.rotation_euler = (0.0, 0.0, 0.0)
    compat.set_keyframe_interpolation(rock, 'LINEAR')

    add_camera(scene, (0.0, -5.6, 1.1), (0.0, 0.0, 0.05), lens=50.0)
    add_sun(scene, (0.85, 0.3, -0.45), strength=2.5, angle_deg=3.0, name="Sun")
    add_area(scene, (-3.5, -3.0, 1.5), (0, 0, 0), power=120.0, size=3.0, name="Fill")
    add_world(scene, (0.36, 0.38, 0.42), strength=0.5)
    setup_render(scene, 1, SCAN_FRAMES)
    scene.render.resolution_x, scene.render.resolution_y = SCAN_RES
    return rock


# --------------------------------------------------------------------------

BUILDERS = {
    "relief": build_relief,
    "wavy": build_wavy,
    "turntable": build_turntable,
    "deforming": build_deforming,
    "scan": build_scan,
}


def build_file(name, out_dir):
    """Reset to factory settings, build scene ``name`` and save ``<out_dir>/<name>.blend``."""
    if name not in BUILDERS:
        raise ValueError("unknown demo scene %r; known: %s" % (name, ", ".join(BUILDERS)))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups
    scene = bpy.context.scene
    scene.name = name
    BUILDERS[name](scene)
    path = os.path.join(os.path.abspath(out_dir), name + ".blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, check_existing=False)
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description="Build the deterministic demo .blend files.")
    parser.add_argument("--out", default=DEMO_DIR, help="output folder (default: demo_blend/)")
    parser.add_argument("--only", default=None,
                        help="comma-separated scenes to build (default: all of %s)"
                        % ",".join(BUILDERS))
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    names = list(BUILDERS) if not args.only else [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in BUILDERS]
    if unknown:
        parser.error("unknown scene(s) %s; known: %s" % (", ".join(unknown), ", ".join(BUILDERS)))
    os.makedirs(args.out, exist_ok=True)
    paths = []
    for name in names:
        t0 = time.perf_counter()
        path = build_file(name, args.out)
        size = os.path.getsize(path) / 1e6
        print("built %s (%.1f MB) in %.1f s" % (path, size, time.perf_counter() - t0))
        paths.append(path)
    return paths


if __name__ == "__main__":
    main()
