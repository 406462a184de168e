"""Pass export: analytic spheres in both engines, both projections, and scene hygiene."""

import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import export, passes

from bpy_scenes import analytic_sphere, reset, add_camera, add_sphere  # noqa: E402

ENGINES = ['CYCLES', 'EEVEE']


def _interior(hit, margin=2):
    """Pixels at least ``margin`` pixels inside the analytic silhouette."""
    inside = hit.copy()
    for _ in range(margin):
        inside[1:-1, 1:-1] &= inside[:-2, 1:-1] & inside[2:, 1:-1] & inside[1:-1, :-2] & inside[1:-1, 2:]
        inside[[0, -1], :] = False
        inside[:, [0, -1]] = False
    return inside


def _check_sphere(p, radius=1.0, cam_distance=5.0):
    t, n_ref, hit = analytic_sphere(p, cam_distance, radius)
    h, w = p.depth.shape
    assert p.normal.shape == (h, w, 3) and p.normal.dtype == np.float32
    assert p.depth.dtype == np.float32 and p.coverage.dtype == bool
    assert p.beauty.shape == (h, w, 4) and p.beauty.dtype == np.float32

    inner = _interior(hit)
    # Coverage agrees with the analytic disc away from its rim.
    assert p.coverage[inner].all()
    assert not p.coverage[_interior(~hit)].any()
    # Background is masked: inf depth, zero normals.
    bg = ~p.coverage
    assert bg.any() and np.isinf(p.depth[bg]).all() and (p.normal[bg] == 0).all()

    # Depth within 1% of the analytic sphere.
    rel = np.abs(p.depth[inner] - t[inner]) / t[inner]
    assert rel.max() < 0.01, rel.max()

    # Normals: unit, match the analytic ones, and the landmarks.
    assert np.allclose(np.linalg.norm(p.normal[p.coverage], axis=1), 1.0, atol=1e-3)
    ang = np.degrees(np.arccos(np.clip((p.normal[inner] * n_ref[inner]).sum(1), -1, 1)))
    assert np.median(ang) < 1.0 and ang.max() < 6.0, (np.median(ang), ang.max())
    cy, cx = h // 2, w // 2
    centre = p.normal[cy - 1:cy + 1, cx - 1:cx + 1].reshape(-1, 3).mean(0)
    assert centre[2] > 0.99
    row = p.coverage[cy]
    right = np.flatnonzero(row)[-1]
    left = np.flatnonzero(row)[0]
    assert p.normal[cy, right, 0] > 0.8, "right rim must face +x"
    assert p.normal[cy, left, 0] < -0.8, "left rim must face -x"
    assert abs(p.normal[cy, right, 2]) < 0.45, "rim normals are nearly perpendicular to the view"
    top = np.flatnonzero(p.coverage[:, cx])[0]
    assert p.normal[top, cx, 1] > 0.8, "top rim must face +y (rows are top-down)"


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_orthographic_sphere(sphere_scene, engine):
    scene = sphere_scene('ORTHO', engine)
    p = passes.render_passes(scene, samples=1)
    assert p.engine == compat.normalise_engine(engine)
    _check_sphere(p)
    # Orthographic pixel size is a scalar: ortho_scale / width.
    assert p.pixel_size == pytest.approx(3.0 / 64, rel=1e-6)
    # Object index of the sphere (pass_index 1) from Cryptomatte in both engines.
    assert (p.object_index[p.coverage & _interior(p.coverage)] == 1).all()
    assert (p.object_index[~p.coverage] == 0).all()
    assert p.object_names == ["Sphere"]


@pytest.mark.render
@pytest.mark.parametrize("engine", ENGINES)
def test_perspective_sphere_rotated_camera(sphere_scene, engine):
    scene = sphere_scene('PERSP', engine, rotated=True)
    p = passes.render_passes(scene, samples=1)
    assert p.camera.projection == 'PERSP'
    _check_sphere(p)
    # Perspective pixel size is a map proportional to depth.
    ps = p.pixel_size
    assert ps.shape == p.depth.shape
    cam = scene.camera.data
    expect = p.depth * cam.sensor_width / cam.lens / 64
    m = p.coverage
    assert np.allclose(ps[m], expect[m], rtol=1e-5)


@pytest.mark.render
def test_resolution_percentage_and_border(sphere_scene):
    scene = sphere_scene('ORTHO', 'CYCLES', size=(128, 96))
    scene.render.resolution_percentage = 50
    scene.render.use_border = True
    scene.render.use_crop_to_border = True
    scene.render.border_min_x, scene.render.border_max_x = 0.25, 0.75
    scene.render.border_min_y, scene.render.border_max_y = 0.25, 1.0
    p = passes.render_passes(scene, samples=1)
    assert p.camera.full_size == (64, 48)
    assert p.depth.shape == (36, 32)
    assert p.camera.region == (16, 0, 32, 36)
    t, _, hit = analytic_sphere(p)
    inner = _interior(hit)
    assert inner.sum() > 100
    assert np.abs(p.depth[inner] - t[inner]).max() / 4.0 < 0.01


def _snapshot(scene):
    r = scene.render
    vl = scene.view_layers[0]
    tree = compat.compositor_tree(scene)
    return {
        "engine": r.engine, "filepath": r.filepath, "format": r.image_settings.file_format,
        "depth": r.image_settings.color_depth, "res": (r.resolution_x, r.resolution_y,
                                                          r.resolution_percentage),
        "compositing": r.use_compositing, "frame": scene.frame_current,
        "passes": (vl.use_pass_normal, vl.use_pass_z, vl.use_pass_cryptomatte_object),
        "cycles_samples": scene.cycles.samples, "eevee_samples": scene.eevee.taa_render_samples,
        "tree": None if tree is None else (tree.name, sorted(n.bl_idname for n in tree.nodes)),
        "scenes": sorted(s.name for s in bpy.data.scenes),
        "groups": sorted(g.name for g in bpy.data.node_groups),
        "cam": tuple(round(v, 6) for v in scene.camera.location),
    }


def _user_compositor(scene):
    """A small compositor set-up of the user's own: Render Layers -> Blur -> output."""
    if compat.IS_5:
        tree = bpy.data.node_groups.new("User Comp", 'CompositorNodeTree')
        tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
        out = tree.nodes.new('NodeGroupOutput')
        scene.compositing_node_group = tree
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
        out = tree.nodes.new('CompositorNodeComposite')
    rl = tree.nodes.new('CompositorNodeRLayers')
    blur = tree.nodes.new('CompositorNodeBlur')
    tree.links.new(rl.outputs[0], blur.inputs[0])
    tree.links.new(blur.outputs[0], out.inputs[0])


@pytest.mark.render
def test_user_scene_left_exactly_as_it_was(sphere_scene):
    scene = sphere_scene('ORTHO', 'CYCLES')
    _user_compositor(scene)
    scene.render.filepath = "/tmp/user_render_####"
    scene.render.image_settings.file_format = 'PNG'
    scene.cycles.samples = 37
    scene.eevee.taa_render_samples = 5
    cam = scene.camera
    cam.location = (0, 0, 5)
    cam.keyframe_insert("location", frame=1)
    cam.location = (0, 0, 7)
    cam.keyframe_insert("location", frame=11)
    scene.frame_set(1)
    before = _snapshot(scene)
    p = passes.render_passes(scene, frame=11, engine='CYCLES', samples=1)
    assert _snapshot(scene) == before
    # The passes were taken at frame 11, with the camera where it is then.
    assert p.frame == 11
    assert p.camera.matrix_world[2, 3] == pytest.approx(7.0)
    assert float(np.min(p.depth)) == pytest.approx(6.0, rel=0.01)


@pytest.mark.render
def test_exr_round_trip_is_exact(sphere_scene, tmp_path):
    scene = sphere_scene('PERSP', 'CYCLES')
    p = passes.render_passes(scene, samples=1)
    path = p.save(str(tmp_path / "passes.0001.exr"))
    q = passes.Passes.load(path)
    for name in ("normal", "depth", "coverage", "beauty", "object_index"):
        a, b = getattr(p, name), getattr(q, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b), name
    assert np.isinf(q.depth[~q.coverage]).all()
    assert np.array_equal(q.camera.projection_matrix, p.camera.projection_matrix)
    assert q.frame == p.frame and q.object_names == p.object_names
    assert os.listdir(tmp_path) == ["passes.0001.exr"], "no temporary file may be left"


# ---------------------------------------------------------------- bad input

def test_no_camera():
    scene = reset()
    add_sphere(scene)
    with pytest.raises(passes.PassExportError, match="no active camera"):
        passes.render_passes(scene)


def test_panoramic_camera():
    scene = reset()
    cam = add_camera(scene, 'PANO')
    assert cam.data.type == 'PANO'
    with pytest.raises(passes.PassExportError, match="panoramic"):
        passes.render_passes(scene)


def test_zero_resolution():
    scene = reset()
    add_camera(scene)
    with pytest.raises(passes.PassExportError, match="resolution 0x48"):
        passes.render_passes(scene, resolution=(0, 48))


def test_workbench_engine():
    scene = reset()
    add_camera(scene)
    scene.render.engine = 'BLENDER_WORKBENCH'
    with pytest.raises(passes.PassExportError, match="Workbench gives no normal"):
        passes.render_passes(scene)


@pytest.mark.render
def test_empty_scene_and_non_mesh_objects_warn():
    scene = reset()
    add_camera(scene)
    empty = bpy.data.objects.new("Empty", None)
    scene.collection.objects.link(empty)
    scene.render.engine = 'CYCLES'
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    p = passes.render_passes(scene, samples=1)
    assert not p.coverage.any() and np.isinf(p.depth).all()
    assert any("all background" in w for w in p.warnings)
    # A text object (not a mesh) still renders and has passes.
    curve = bpy.data.curves.new("Text", 'FONT')
    curve.body = "O"
    text = bpy.data.objects.new("Text", curve)
    text.scale = (3, 3, 3)
    text.location = (-1, -1, 0)
    scene.collection.objects.link(text)
    p = passes.render_passes(scene, samples=1)
    assert p.coverage.any()


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    scene = reset()
    add_camera(scene)
    add_sphere(scene)
    with pytest.raises(OSError, match="cannot write into the output folder"):
        export.export_frames(scene, [1], str(blocker / "sub"))
    assert sorted(os.listdir(tmp_path)) == ["a_file"]


# ---------------------------------------------------------------- export

def _small_scene(frames=4):
    scene = reset()
    add_camera(scene)
    add_sphere(scene)
    scene.render.engine = 'CYCLES'
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    scene.frame_start, scene.frame_end = 1, frames
    return scene


@pytest.mark.render
def test_export_range_cancel_keeps_finished_frames(tmp_path):
    scene = _small_scene()
    calls = []

    def cancelled():
        return len(calls) >= 2

    with pytest.raises(export.ExportCancelled):
        export.export_frames(scene, [1, 2, 3, 4], str(tmp_path), samples=1,
                             progress=lambda i, n, f: calls.append((i, n, f)), cancelled=cancelled)
    assert calls == [(1, 4, 1), (2, 4, 2)]
    assert sorted(os.listdir(tmp_path)) == ["passes.0001.exr", "passes.0002.exr"]
    assert passes.Passes.load(str(tmp_path / "passes.0002.exr")).frame == 2


@pytest.mark.render
def test_export_never_clobbers_without_overwrite(tmp_path):
    scene = _small_scene(2)
    target = tmp_path / "passes.0001.exr"
    target.write_bytes(b"user data")
    written, skipped, _ = export.export_frames(scene, [1, 2], str(tmp_path), samples=1)
    assert skipped == [str(target)] and target.read_bytes() == b"user data"
    assert written == [str(tmp_path / "passes.0002.exr")]
    written, skipped, _ = export.export_frames(scene, [1], str(tmp_path), samples=1, overwrite=True)
    assert written == [str(target)] and passes.Passes.load(str(target)).frame == 1


def test_relative_folder_needs_saved_file():
    reset()
    with pytest.raises(ValueError, match="not saved yet"):
        export.resolve_folder("//passes")


@pytest.mark.parametrize("projection", ['PERSP', 'ORTHO'])
@pytest.mark.parametrize("fit,size,shift,aspect", [
    ('AUTO', (64, 48), (0, 0), (1, 1)), ('AUTO', (48, 64), (0.1, -0.2), (1, 1)),
    ('HORIZONTAL', (50, 70), (0, 0.3), (1, 1)), ('VERTICAL', (80, 40), (-0.25, 0), (2, 1))])
def test_projection_matrix_matches_blender(projection, fit, size, shift, aspect):
    from expressive_addon.core import camera
    scene = reset()
    cam = add_camera(scene, projection, lens=35.0, ortho_scale=4.5)
    cd = cam.data
    cd.sensor_fit, cd.sensor_height, (cd.shift_x, cd.shift_y) = fit, 20.0, shift
    cd.clip_start, cd.clip_end = 0.3, 250.0
    ours = camera.projection_matrix(
        projection, lens=cd.lens, sensor_width=cd.sensor_width, sensor_height=cd.sensor_height,
        sensor_fit=fit, ortho_scale=cd.ortho_scale, shift_x=cd.shift_x, shift_y=cd.shift_y,
        clip_start=cd.clip_start, clip_end=cd.clip_end, width=size[0], height=size[1],
        aspect_x=aspect[0], aspect_y=aspect[1])
    theirs = np.array(cam.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=size[0],
                                             y=size[1], scale_x=aspect[0], scale_y=aspect[1]))
    assert np.allclose(ours, theirs, rtol=1e-5, atol=1e-6), (ours, theirs)
