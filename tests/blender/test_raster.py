"""GPU raster of the evaluated meshes (raster.raster_passes) against Cycles' passes.

Tolerances (measured on 4.5 and 5.2 under Mesa llvmpipe, Cycles 1 sample,
default filter): on the sphere the raster's normals are within 0.03 deg
(median 0), its depth within 4e-4 relative (median 5e-6), and no pixel's
coverage differs; on meshes with flat faces, sharp edges and backfaces only
pixels on a normal discontinuity differ (5.2's one sample may land on the
neighbouring face). The bounds below leave about 10x of margin.
"""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import passes, raster

from bpy_scenes import reset, add_camera, add_sphere, add_light  # noqa: E402


def _angles(a, b, mask):
    dot = np.clip((a.normal[mask] * b.normal[mask]).sum(1), -1.0, 1.0)
    return np.degrees(np.arccos(dot))


def _rim(cov):
    """Pixels with a 4-neighbour of the other coverage state."""
    pad = np.pad(cov, 1, mode='edge')
    rim = np.zeros_like(cov)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        rim |= pad[dy:dy + cov.shape[0], dx:dx + cov.shape[1]] != cov
    return rim


def _check_conventions(r):
    h, w = r.depth.shape
    assert r.engine == raster.ENGINE
    assert r.normal.shape == (h, w, 3) and r.normal.dtype == np.float32
    assert r.depth.dtype == np.float32 and r.coverage.dtype == bool
    assert r.object_index.dtype == np.int32
    assert r.beauty.shape == (h, w, 4) and not r.beauty.any()  # no shading: zeros
    bg = ~r.coverage
    assert np.isinf(r.depth[bg]).all() and (r.normal[bg] == 0).all()
    assert (r.object_index[bg] == 0).all()
    fg = r.coverage
    assert np.isfinite(r.depth[fg]).all() and (r.depth[fg] > 0).all()
    assert np.allclose(np.linalg.norm(r.normal[fg], axis=1), 1.0, atol=1e-5)


def _check_against(r, c, median_deg=0.5, p99_deg=1.0, depth_rel=1e-3):
    assert r.shape == c.shape
    # Coverage may differ only along the rim of the render's silhouette.
    diff = r.coverage != c.coverage
    assert not (diff & ~_rim(c.coverage)).any(), int(diff.sum())
    both = r.coverage & c.coverage
    ang = _angles(r, c, both)
    assert np.median(ang) < median_deg and np.percentile(ang, 99) < p99_deg, \
        (np.median(ang), np.percentile(ang, 99))
    inner = both & ~_rim(c.coverage)
    rel = np.abs(r.depth[inner] - c.depth[inner]) / c.depth[inner]
    assert rel.max() < depth_rel, rel.max()
    assert np.array_equal(r.object_index[both], c.object_index[both])
    assert np.allclose(r.camera.projection_matrix, c.camera.projection_matrix)
    assert np.allclose(r.camera.view_matrix, c.camera.view_matrix)
    assert r.camera.region == c.camera.region and r.camera.full_size == c.camera.full_size
    return ang, rel


PROJECTIONS = [('ORTHO', False), ('ORTHO', True), ('PERSP', False), ('PERSP', True)]


@pytest.mark.render
@pytest.mark.parametrize("projection,rotated", PROJECTIONS)
def test_sphere_matches_cycles(sphere_scene, projection, rotated):
    scene = sphere_scene(projection, rotated=rotated)
    r = raster.raster_passes(scene)
    c = passes.render_passes(scene, engine='CYCLES', samples=1)
    _check_conventions(r)
    ang, rel = _check_against(r, c, median_deg=0.5, p99_deg=0.5, depth_rel=1e-3)
    assert np.median(rel) < 1e-4
    assert r.object_names == c.object_names == ["Sphere"]
    assert r.warnings == []
    assert r.frame == scene.frame_current


@pytest.mark.render
@pytest.mark.parametrize("projection", ['ORTHO', 'PERSP'])
def test_descriptor_from_raster_matches_cycles(sphere_scene, projection):
    scene = sphere_scene(projection, rotated=True)
    r = raster.raster_passes(scene)
    c = passes.render_passes(scene, engine='CYCLES', samples=1)
    settings = descriptor_frames.DescriptorSettings(iterations=10, backend='NUMPY')
    dr, dc = descriptor_frames.compute(r, settings), descriptor_frames.compute(c, settings)
    assert np.array_equal(dr.valid, dc.valid)
    inner = dr.valid & dc.valid & (dr.conductance > 0.9) & (dc.conductance > 0.9)
    assert inner.sum() > 300
    # Measured: at most 2.1e-4 of the largest mean curvature; bound 1e-3.
    scale = np.abs(dc.mean[inner]).max()
    for key in ("k1", "k2", "mean"):
        err = np.abs(getattr(dr, key)[inner] - getattr(dc, key)[inner]).max()
        assert err <= 1e-3 * scale, (key, err, scale)
    assert np.abs(dr.silhouette - dc.silhouette).max() < 5e-3


# --------------------------------------------------------------------------
# Shading-normal rules, backfaces, negative scale, non-mesh objects, instances


def _rough_grid(name, location, smooth, sharp_every=0, pass_index=1):
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=8, y_subdivisions=8, size=2.0, location=location)
    ob = bpy.context.object
    ob.name = name
    me = ob.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 2] = np.random.default_rng(1).uniform(-0.12, 0.12, len(co))  # non-planar quads
    me.vertices.foreach_set("co", co.ravel())
    me.polygons.foreach_set("use_smooth", smooth(len(me.polygons)))
    if sharp_every:
        me.edges.foreach_set("use_edge_sharp", np.arange(len(me.edges)) % sharp_every == 0)
    me.update()
    ob.pass_index = pass_index
    return ob


def _shading_scene():
    scene = reset()
    add_camera(scene, 'PERSP', location=(0.2, -8.5, 5.5), rotation=(math.radians(57), 0, 0))
    add_light(scene)
    # Flat, mixed flat/smooth (the 4.x Cycles vertex-normal case), and
    # smooth with sharp edges (corner normals).
    _rough_grid("Flat", (-2.3, 0, 0), lambda n: np.zeros(n, bool), pass_index=1)
    _rough_grid("Mixed", (0, 0, 0), lambda n: np.arange(n) % 2 == 1, pass_index=2)
    _rough_grid("Sharp", (2.3, 0, 0), lambda n: np.arange(n) % 3 > 0, sharp_every=3, pass_index=3)
    # A mirrored cube (negative scale) and a plane seen from behind.
    bpy.ops.mesh.primitive_cube_add(size=0.9, location=(-2.0, -2.2, 0.5))
    cube = bpy.context.object
    cube.rotation_euler = (0.3, 0.2, 0.5)
    cube.scale = (-1, 1, 1)
    cube.pass_index = 4
    bpy.ops.mesh.primitive_plane_add(size=1.2, location=(2.0, -2.0, 0.6),
                                     rotation=(math.radians(-80), 0, 0))
    back = bpy.context.object
    back.pass_index = 5
    for ob in scene.objects:
        ob.select_set(False)
    scene.render.engine = compat.CYCLES
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    return scene


@pytest.mark.render
def test_flat_smooth_sharp_and_backfaces_match_cycles(capsys):
    scene = _shading_scene()
    domains = {o.name: o.data.normals_domain for o in scene.objects if o.type == 'MESH'}
    assert domains["Flat"] == 'FACE' and domains["Mixed"] == 'CORNER'
    assert domains["Sharp"] == 'CORNER'
    r = raster.raster_passes(scene)
    c = passes.render_passes(scene, engine='CYCLES', samples=1)
    _check_conventions(r)
    ang, _rel = _check_against(r, c, median_deg=0.1, p99_deg=90.0)
    both = r.coverage & c.coverage
    for pi in range(1, 6):
        m = both & (c.object_index == pi)
        a = _angles(r, c, m)
        # Only pixels on a normal discontinuity may differ (a few percent).
        assert m.sum() > 100 and np.median(a) < 0.1 and (a > 1.0).mean() < 0.05, \
            (pi, np.median(a), (a > 1.0).mean())
    # The backfacing plane's normals face the camera, as Cycles' do.
    plane = both & (c.object_index == 5)
    assert (r.normal[plane][:, 2] > 0).all()
    # Without the engine's rules the flat and mixed grids would be far off.
    wrong = raster.raster_passes(scene, engine='EEVEE')  # corner normals everywhere
    m = both & (c.object_index == 1)
    assert np.median(_angles(wrong, c, m)) > 5.0


@pytest.mark.render
def test_text_curve_and_instances_are_rasterised():
    scene = reset()
    add_camera(scene, 'PERSP', location=(0, -7, 3), rotation=(math.radians(68), 0, 0))
    add_light(scene)
    bpy.ops.object.text_add(location=(-1.6, 0, 0), rotation=(math.radians(80), 0, 0))
    text = bpy.context.object
    text.data.body = "Ab"
    text.data.extrude = 0.05
    text.pass_index = 1
    bpy.ops.curve.primitive_bezier_circle_add(radius=0.5, location=(1.0, 0, 0.4),
                                              rotation=(math.radians(70), 0, 0))
    curve = bpy.context.object
    curve.data.bevel_depth = 0.1
    curve.pass_index = 2
    # Two instances of a collection holding a sphere that is not in the scene.
    coll = bpy.data.collections.new("Instanced")
    inst_src = add_sphere(scene, radius=0.35, pass_index=3, name="InstSphere")
    scene.collection.objects.unlink(inst_src)
    coll.objects.link(inst_src)
    for name, x in (("InstA", -0.6), ("InstB", 0.4)):
        e = bpy.data.objects.new(name, None)
        e.instance_type = 'COLLECTION'
        e.instance_collection = coll
        e.location = (x, 1.5, 1.3)
        scene.collection.objects.link(e)
    # Hidden for render: must not be drawn.
    hidden = add_sphere(scene, radius=0.5, location=(0, -2, 0.5), pass_index=9, name="Hidden")
    hidden.hide_render = True
    scene.render.engine = compat.CYCLES
    scene.render.resolution_x, scene.render.resolution_y = 128, 96
    scene.render.resolution_percentage = 100

    r = raster.raster_passes(scene)
    c = passes.render_passes(scene, engine='CYCLES', samples=1)
    _check_conventions(r)
    assert r.object_names == ["BézierCircle", "InstSphere", "Text"]
    assert 9 not in r.object_index
    for pi in (1, 2, 3):
        assert (r.object_index == pi).sum() > 30, pi
    # Coverage (instances included) as Cycles renders it, up to the rim.
    diff = r.coverage != c.coverage
    assert not (diff & ~_rim(c.coverage)).any()
    both = r.coverage & c.coverage
    ang = _angles(r, c, both)
    assert np.median(ang) < 0.1 and (ang > 1.0).mean() < 0.05
    rel = np.abs(r.depth[both] - c.depth[both]) / c.depth[both]
    assert np.median(rel) < 1e-5
    # (passes.render_passes names only objects of the scene: the instanced
    # sphere is not in its Cryptomatte map; the raster knows it.)
    scene_objects = both & (c.object_index > 0)
    assert np.array_equal(r.object_index[scene_objects], c.object_index[scene_objects])


def test_deforming_mesh_rasterises_differently_at_two_frames():
    from demo_blend import build_demos
    scene = reset()
    build_demos.build_deforming(scene)
    scene.frame_set(1)
    a = raster.raster_passes(scene, resolution_percentage=10)
    scene.frame_set(13)  # fully bent to the right
    b = raster.raster_passes(scene, resolution_percentage=10)
    assert a.shape == b.shape == (48, 64)
    col_a, col_b = a.object_index == 1, b.object_index == 1
    assert col_a.sum() > 50 and col_b.sum() > 50
    assert (col_a != col_b).sum() > 20  # the silhouette moved
    both = col_a & col_b
    assert np.abs(a.depth[both] - b.depth[both]).max() > 0.05
    assert a.object_names == b.object_names == ["FlutedColumn", "Ground"]
    # The same frame twice gives the same passes (deterministic).
    c = raster.raster_passes(scene, resolution_percentage=10)
    assert np.array_equal(c.depth, b.depth) and np.array_equal(c.normal, b.normal)


def test_objects_and_frame_come_from_the_depsgraph(sphere_scene):
    scene = sphere_scene('ORTHO')
    sphere = scene.objects["Sphere"]
    sphere.location = (-0.15, 0, 0)
    sphere.keyframe_insert("location", frame=1)
    sphere.location = (0.15, 0, 0)
    sphere.keyframe_insert("location", frame=3)
    scene.frame_set(1)
    at1 = raster.raster_passes(scene)
    scene.frame_set(3)
    at3 = raster.raster_passes(scene, bpy.context.evaluated_depsgraph_get())
    assert at1.frame == 1 and at3.frame == 3
    cols1 = np.flatnonzero(at1.coverage.any(0))
    cols3 = np.flatnonzero(at3.coverage.any(0))
    # 0.3 units is 0.3 * 64 / 3 = 6.4 pixels at ortho scale 3.
    assert cols3.mean() - cols1.mean() == pytest.approx(6.4, abs=0.75)


@pytest.mark.render
@pytest.mark.parametrize("crop", [True, False])
def test_percentage_and_border_as_render_passes(sphere_scene, crop):
    scene = sphere_scene('PERSP', size=(80, 60))
    r = raster.raster_passes(scene, resolution_percentage=50)
    assert r.shape == (30, 40) and r.camera.full_size == (40, 30)
    assert scene.render.resolution_percentage == 100  # the scene is left alone
    rr = scene.render
    rr.use_border, rr.use_crop_to_border = True, crop
    rr.border_min_x, rr.border_max_x, rr.border_min_y, rr.border_max_y = 0.2, 0.65, 0.3, 0.9
    r = raster.raster_passes(scene)
    c = passes.render_passes(scene, engine='CYCLES', samples=1)
    assert r.shape == c.shape == ((36, 36) if crop else (60, 80))
    _check_against(r, c, median_deg=0.5, p99_deg=0.5)
    if not crop:
        assert not r.coverage[:, :16].any() and not r.coverage[:, 52:].any()


def test_bad_input_is_named(sphere_scene):
    scene = sphere_scene('ORTHO')
    scene.camera.data.type = 'PANO'
    with pytest.raises(passes.PassExportError, match="panoramic"):
        raster.raster_passes(scene)
    scene.camera.data.type = 'ORTHO'
    with pytest.raises(passes.PassExportError, match="empty"):
        raster.raster_passes(scene, resolution_percentage=0)
    scene.camera = None
    with pytest.raises(passes.PassExportError, match="no active camera"):
        raster.raster_passes(scene)


def test_empty_view_warns(sphere_scene):
    scene = sphere_scene('ORTHO')
    scene.objects["Sphere"].location = (50, 0, 0)
    r = raster.raster_passes(scene)
    assert not r.coverage.any() and r.object_names == []
    assert any("all background" in w for w in r.warnings)
