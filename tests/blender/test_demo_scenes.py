"""The demo scene builders (demo_blend/build_demos.py): content, animation, determinism.

Run with each bpy-module environment, e.g.
``.venvs/bpy-4.5/bin/python -m pytest tests/blender/test_demo_scenes.py -q``.
"""

import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from demo_blend import build_demos as bd  # noqa: E402
from expressive_addon.blender import compat

NAMES = ("relief", "wavy", "turntable", "deforming")


def fresh_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def build(name):
    scene = fresh_scene()
    main_obj = bd.BUILDERS[name](scene)
    return scene, main_obj


def coords(mesh):
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def evaluated_coords(obj, scene, frame):
    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        return coords(me).copy()
    finally:
        ev.to_mesh_clear()


def scene_hashes(scene):
    """Vertex hashes of every mesh object, keyed by name, plus evaluated ones at frame 13."""
    out = {}
    meshes = sorted((o for o in scene.objects if o.type == 'MESH'), key=lambda o: o.name)
    for o in meshes:
        out[o.name] = bd.vertex_hash(o)
    scene.frame_set(13)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for o in meshes:
        out[o.name + "@13"] = bd.vertex_hash(o, evaluated=True, depsgraph=depsgraph)
    return out


# --------------------------------------------------------------------------
# Every scene

@pytest.mark.parametrize("name", NAMES)
def test_scene_has_camera_light_world_mesh_and_settings(name):
    scene, main_obj = build(name)
    assert main_obj.name in scene.objects

    cam = scene.camera
    assert cam is not None and cam.type == 'CAMERA' and cam.data.type == 'PERSP'
    lights = [o for o in scene.objects if o.type == 'LIGHT']
    assert lights and any(o.data.type in ('SUN', 'AREA') for o in lights)

    world = scene.world
    assert world is not None and world.node_tree is not None
    bg = [n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground"]
    assert bg and bg[0].inputs["Strength"].default_value > 0
    assert bg[0].outputs["Background"].is_linked

    meshes = [o for o in scene.objects if o.type == 'MESH']
    assert meshes
    for o in meshes:
        assert o.pass_index >= 1
        assert o.active_material is not None
        nodes = o.active_material.node_tree.nodes
        bsdf = [n for n in nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"]
        assert len(bsdf) == 1 and bsdf[0].outputs["BSDF"].is_linked
    assert len({o.pass_index for o in meshes}) == len(meshes)
    assert main_obj.pass_index == 1

    r = scene.render
    assert (r.resolution_x, r.resolution_y, r.resolution_percentage) == (640, 480, 100)
    assert r.engine == compat.EEVEE
    assert scene.eevee.taa_render_samples == 16
    assert scene.cycles.samples == 16
    assert scene.cycles.device == 'CPU'

    # The camera sees the main object: its origin projects inside the frame.
    from bpy_extras.object_utils import world_to_camera_view
    p = world_to_camera_view(scene, cam, main_obj.matrix_world.translation)
    assert 0.0 < p.x < 1.0 and 0.0 < p.y < 1.0 and p.z > 0.0


@pytest.mark.parametrize("name", NAMES)
def test_builds_are_deterministic(name):
    first = scene_hashes(build(name)[0])
    second = scene_hashes(build(name)[0])
    assert first == second


# --------------------------------------------------------------------------
# relief

def test_relief_has_dense_geometry_with_fine_detail():
    scene, tablet = build("relief")
    me = tablet.data
    assert len(me.vertices) >= 20000
    assert len(me.vertices) <= 200000
    nx, ny = tablet["relief_grid"]
    co = coords(me)
    z = co[:nx * ny, 2].reshape(ny, nx).astype(np.float64)
    xs = co[:nx, 0]
    dx = float(xs[1] - xs[0])
    assert np.allclose(np.diff(xs), dx, atol=1e-5)

    # The detail is in the vertices: engraved grooves some 3-4 cm deep.
    assert np.ptp(z) > 0.05
    assert 0.05 < np.mean(z < -0.02) < 0.5

    # High-frequency energy: wavelengths under 0.2 (a twentieth of the tablet)
    # carry a large share of the height field's variance.
    zc = z - z.mean()
    power = np.abs(np.fft.rfft2(zc)) ** 2
    fy = np.fft.fftfreq(ny, dx)[:, None]
    fx = np.fft.rfftfreq(nx, dx)[None, :]
    f = np.hypot(fx, fy)
    power[0, 0] = 0.0
    assert power[f > 5.0].sum() / power.sum() > 0.2
    assert power[f > 20.0].sum() > 0.0

    # A closed slab: every edge borders exactly two faces.
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(me)
    try:
        assert all(e.is_manifold for e in bm.edges)
    finally:
        bm.free()


# --------------------------------------------------------------------------
# wavy

def test_wavy_vertices_follow_the_height_field():
    scene, obj = build("wavy")
    co = coords(obj.data).astype(np.float64)
    assert len(co) >= 20000
    r = np.hypot(co[:, 0], co[:, 1])
    h = np.cos(r) / (1.0 + 0.2 * r)
    assert np.max(np.abs(co[:, 2] - h)) < 1e-5
    # Several full waves: the grid reaches r = 6 pi along the axes.
    assert np.max(np.abs(co[:, 0])) == pytest.approx(6.0 * math.pi, rel=1e-6)
    assert tuple(obj.scale) == (1.0, 1.0, 1.0)
    # Viewed obliquely: the camera looks down at 15-60 degrees.
    back = scene.camera.matrix_world.to_3x3().col[2].normalized()  # opposite the view
    elevation = math.degrees(math.asin(back.z))
    assert 15.0 < elevation < 60.0


# --------------------------------------------------------------------------
# turntable

def test_turntable_turns_once_linearly():
    scene, obj = build("turntable")
    assert scene.frame_start == 1
    assert scene.frame_end - scene.frame_start + 1 >= 24
    assert obj.modifiers and obj.modifiers[0].type == 'SUBSURF'

    fcurves = compat.action_fcurves(obj)
    assert fcurves
    assert all(k.interpolation == 'LINEAR' for fc in fcurves for k in fc.keyframe_points)

    n = scene.frame_end - scene.frame_start + 1

    def heading(frame):
        scene.frame_set(frame)
        x_axis = obj.matrix_world.to_3x3().col[0]
        return math.atan2(x_axis.y, x_axis.x), obj.matrix_world.copy()

    a1, m1 = heading(1)
    a13, m13 = heading(13)
    assert not np.allclose(np.array(m1), np.array(m13), atol=1e-3)
    turned = math.degrees((a13 - a1) % (2 * math.pi))
    assert turned == pytest.approx(360.0 * 12 / n, abs=0.5)
    if n == 24:
        assert turned == pytest.approx(180.0, abs=0.5)
    # Linear: equal steps per frame.
    steps = [math.degrees((heading(f + 1)[0] - heading(f)[0]) % (2 * math.pi))
             for f in (1, 5, 11, 20)]
    assert np.allclose(steps, 360.0 / n, atol=0.05)
    # A seamless loop: the frame after the last is the first again.
    a_end, _ = heading(scene.frame_end + 1)
    assert math.isclose(math.cos(a_end - a1), 1.0, abs_tol=1e-6)


# --------------------------------------------------------------------------
# deforming

def test_deforming_mesh_changes_over_frames():
    scene, obj = build("deforming")
    assert scene.frame_start == 1
    assert scene.frame_end - scene.frame_start + 1 >= 24
    key = obj.data.shape_keys
    assert key is not None and compat.action_fcurves(key)

    rest = coords(obj.data)
    c1 = evaluated_coords(obj, scene, 1)
    c13 = evaluated_coords(obj, scene, 13)
    c37 = evaluated_coords(obj, scene, 37)
    assert c1.shape == c13.shape == rest.shape
    np.testing.assert_allclose(c1, rest, atol=1e-5)
    assert np.max(np.linalg.norm(c13 - c1, axis=1)) > 0.5
    # Bends right at frame 13 and left at frame 37; the base stays put.
    top = rest[:, 2] > 0.99 * rest[:, 2].max()
    assert c13[top, 0].mean() > 1.0 and c37[top, 0].mean() < -1.0
    base = rest[:, 2] < 1e-6
    np.testing.assert_allclose(c13[base], rest[base], atol=1e-5)
    # The object itself does not move: the deformation is in the mesh.
    scene.frame_set(1)
    m1 = np.array(obj.matrix_world)
    scene.frame_set(13)
    assert np.allclose(m1, np.array(obj.matrix_world))


# --------------------------------------------------------------------------
# The command line and the saved files

def test_main_writes_reloadable_files(tmp_path):
    paths = bd.main(["--out", str(tmp_path), "--only", "relief,turntable"])
    assert [os.path.basename(p) for p in paths] == ["relief.blend", "turntable.blend"]
    assert sorted(os.listdir(tmp_path)) == ["relief.blend", "turntable.blend"]
    assert os.path.getsize(tmp_path / "relief.blend") < 20e6

    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "turntable.blend"))
    scene = bpy.context.scene
    obj = scene.objects["Suzanne"]
    assert scene.camera is not None and scene.render.engine == compat.EEVEE
    scene.frame_set(1)
    m1 = np.array(obj.matrix_world)
    scene.frame_set(13)
    assert not np.allclose(m1, np.array(obj.matrix_world), atol=1e-3)

    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "relief.blend"))
    assert len(bpy.context.scene.objects["StoneTablet"].data.vertices) >= 20000


def test_main_rejects_unknown_scene(tmp_path):
    with pytest.raises(SystemExit):
        bd.main(["--out", str(tmp_path), "--only", "nosuch"])
    assert not os.listdir(tmp_path)


def test_tiny_cycles_render(tmp_path):
    """One 32x24, 1-sample Cycles render: the scene renders and is not blank."""
    scene, obj = build("turntable")
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = 32, 24
    scene.render.image_settings.file_format = 'PNG'
    scene.render.filepath = str(tmp_path / "tiny.png")
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(tmp_path / "tiny.png"))
    px = np.array(img.pixels[:], dtype=np.float32).reshape(24, 32, 4)
    assert np.isfinite(px).all()
    assert px[..., :3].std() > 0.02


# --------------------------------------------------------------------------
# scan: a scan-like rock (issue 13)

def test_scan_is_a_dense_closed_smooth_mesh_with_fine_bumps(monkeypatch):
    scene, rock = build("scan")
    me = rock.data
    assert len(me.polygons) >= 50000
    assert all(len(p.vertices) == 3 for p in me.polygons)       # a triangle mesh, like a scan
    flags = np.empty(len(me.polygons), bool)
    me.polygons.foreach_get("use_smooth", flags)
    assert flags.all()
    import bmesh
    bm = bmesh.new()
    bm.from_mesh(me)
    try:
        assert all(e.is_manifold and e.is_contiguous for e in bm.edges)   # closed, consistent
    finally:
        bm.free()
    # No ground: the rock is the only mesh, so its silhouette meets the background.
    assert [o.name for o in scene.objects if o.type == 'MESH'] == [rock.name]
    assert (scene.render.resolution_x, scene.render.resolution_y) == bd.SCAN_RES
    # Fine displacement, small against the shape: the same build without it
    # differs by a bumpy field of about 1-3 % of the radius.
    verts = coords(me).astype(np.float64)
    monkeypatch.setitem(bd.SCAN_NOISE, "amplitude", 0.0)
    smooth, _ = bd.scan_arrays()
    rel = np.linalg.norm(verts - smooth, axis=1) / np.linalg.norm(smooth, axis=1)
    assert 0.005 < rel.mean() < 0.05 and rel.max() < 0.12
    extent = np.ptp(verts, axis=0)
    assert extent.min() > 1.2 and extent.max() / extent.min() < 2.0     # a blob, not a slab


def test_scan_build_is_deterministic_and_turns():
    scene, rock = build("scan")
    first = scene_hashes(scene)
    assert scene.frame_start == 1 and scene.frame_end == bd.SCAN_FRAMES
    fcurves = compat.action_fcurves(rock)
    assert fcurves and all(k.interpolation == 'LINEAR' for fc in fcurves for k in fc.keyframe_points)
    headings = []
    for f in (1, 2, 5):
        scene.frame_set(f)
        x = rock.matrix_world.to_3x3().col[0]
        headings.append(math.degrees(math.atan2(x.y, x.x)))
    assert headings[1] - headings[0] == pytest.approx(bd.SCAN_DEGREES_PER_FRAME, abs=1e-3)
    assert headings[2] - headings[0] == pytest.approx(4 * bd.SCAN_DEGREES_PER_FRAME, abs=1e-3)
    second = scene_hashes(build("scan")[0])
    assert first == second


def test_scan_renders_tiny(tmp_path):
    """A 96x72, 2-sample Cycles render of the scan: the rock fills the middle,
    the background stays around it (infinite depth in the passes)."""
    from expressive_addon.blender.passes_io import passes
    scene, rock = build("scan")
    p = passes.render_passes(scene, 1, engine='CYCLES', samples=2, resolution=(96, 72),
                             resolution_percentage=100)
    assert p.shape == (72, 96)
    assert 0.2 < p.coverage.mean() < 0.8
    assert p.coverage[36, 48] and not p.coverage[0, 0] and not p.coverage[-1, -1]
    assert not np.isfinite(p.depth[~p.coverage]).any() or (p.depth[~p.coverage] > 1e9).all()
    lum = p.beauty[..., :3].mean(axis=2)
    assert np.isfinite(lum).all() and lum[p.coverage].std() > 0.01
