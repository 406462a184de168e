"""The lines stage in Blender: line layers, Render Lines, lines on render, compositor, farms."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat
from expressive_addon.blender.compositor import lines_compositor
from expressive_addon.blender.lines import lines_stage
from bpy_scenes import reset, add_camera, add_light  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CENTRE = (31.5, 23.5)          # pixel-centre coordinates of the frame centre (64x48)
RADIUS = 64 / 3.0              # unit sphere, orthographic scale 3, 64 px wide


def read(path):
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)


def add_layer(kind, **props):
    assert bpy.ops.expressive.line_layer_add(kind=kind) == {'FINISHED'}
    st = bpy.context.scene.expressive
    layer = st.line_layers[st.line_layer_index]
    for k, v in props.items():
        setattr(layer, k, v)
    return layer


def radii(alpha, thresh=0.5):
    r, c = np.nonzero(alpha > thresh)
    return np.hypot(c - CENTRE[0], r - CENTRE[1]), np.arctan2(r - CENTRE[1], c - CENTRE[0])


@pytest.fixture
def lines_scene(sphere_scene, registered, tmp_path):
    scene = sphere_scene('ORTHO', 'CYCLES')
    scene.cycles.samples = 2
    scene.expressive.output_dir = str(tmp_path / "out")
    return scene


def test_render_lines_draws_the_sphere_silhouette(lines_scene, tmp_path):
    add_layer('contour', size=2.0)
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    out = tmp_path / "out"
    names = sorted(os.listdir(out))
    assert names == ["lines.0001.png", "lines_Occluding_Contours.0001.png"]
    layer = read(str(out / "lines_Occluding_Contours.0001.png"))
    assert layer.shape == (48, 64, 4)
    r, ang = radii(layer[..., 3])
    assert r.size > 0.8 * 2 * np.pi * RADIUS
    assert np.abs(r - RADIUS).max() < 2.0
    # The whole circle: every 10-degree sector has line pixels.
    assert len(np.unique(np.floor((ang + np.pi) / (np.pi / 18)))) == 36
    # Black ink, opaque where drawn (its anti-aliased edges aside); the composite is the
    # render with the line over it.
    on = layer[..., 3] > 0.95
    assert on.sum() > 0.2 * r.size
    assert np.allclose(layer[on, :3], 0, atol=1 / 255)
    comp = read(str(out / "lines.0001.png"))
    assert np.allclose(comp[..., 3], 1)
    assert np.all(comp[on, :3] <= (1 - layer[on, 3:4]) + 1 / 255)    # black ink over the render
    assert comp[24, 32, :3].mean() > 0.3          # the lit sphere centre is untouched
    assert images_has("Expressive Lines")


def images_has(name):
    from expressive_addon.blender.passes_io import images
    img = images.find_own_image(name)
    return img is not None and tuple(img.size) == (64, 48)


def test_flat_plane_gets_no_lines(registered, tmp_path):
    scene = reset()
    add_camera(scene, 'PERSP', location=(0, 0, 4))
    bpy.ops.mesh.primitive_plane_add(size=20)
    add_light(scene)
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x, scene.render.resolution_y = 48, 32
    scene.expressive.output_dir = str(tmp_path)
    for kind in ('contour', 'surface_edge', 'ridge', 'valley'):
        add_layer(kind)
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    for name in os.listdir(tmp_path):
        if name.startswith("lines_"):
            assert read(str(tmp_path / name))[..., 3].max() == 0, name


def test_normal_mapped_plane_gets_ridges(registered, tmp_path):
    """Lines follow the shading normal: a bump-mapped flat plane has ridges."""
    scene = reset()
    add_camera(scene, 'ORTHO', location=(0, 0, 4), ortho_scale=2.0)
    bpy.ops.mesh.primitive_plane_add(size=4)
    plane = bpy.context.active_object
    mat = bpy.data.materials.new("Bumpy")
    tree = compat.ensure_node_tree(mat)
    bsdf = next(n for n in tree.nodes if n.bl_idname == 'ShaderNodeBsdfPrincipled')
    wave = tree.nodes.new('ShaderNodeTexWave')
    wave.inputs["Scale"].default_value = 3.0           # bands about 10 px apart
    wave.inputs["Distortion"].default_value = 0.0
    bump = tree.nodes.new('ShaderNodeBump')
    bump.inputs["Strength"].default_value = 1.0
    bump.inputs["Distance"].default_value = 0.03        # normals tilt by up to ~0.2
    tree.links.new(wave.outputs["Fac"], bump.inputs["Height"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    plane.data.materials.append(mat)
    add_light(scene)
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 2
    scene.render.resolution_x = scene.render.resolution_y = 48
    scene.expressive.output_dir = str(tmp_path)
    scene.expressive.iterations = 2
    add_layer('ridge', mode='ink', size=2.0)
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    bumpy = read(str(tmp_path / "lines_Ridges.0001.png"))[..., 3]
    assert (bumpy > 0.5).mean() > 0.02
    # The same plane without the normal map: nothing.
    tree.links.remove(bump.outputs["Normal"].links[0])
    scene.expressive.overwrite = True
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert read(str(tmp_path / "lines_Ridges.0001.png"))[..., 3].max() == 0


def test_existing_frames_are_kept_unless_overwrite(lines_scene, tmp_path):
    add_layer('contour')
    out = tmp_path / "out"
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    path = out / "lines.0001.png"
    path.write_bytes(b"user file")
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert path.read_bytes() == b"user file"
    lines_scene.expressive.overwrite = True
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert path.read_bytes().startswith(b"\x89PNG")


def test_bad_input_is_reported_and_nothing_written(lines_scene, tmp_path):
    assert not bpy.ops.expressive.render_lines.poll()          # no layer yet
    layer = add_layer('contour')
    assert bpy.ops.expressive.render_lines.poll()
    layer.footprint = 'IMAGE'
    with pytest.raises(RuntimeError, match="no image is set"):
        bpy.ops.expressive.render_lines()
    layer.footprint = 'disk'
    blocker = tmp_path / "file"
    blocker.write_text("x")
    lines_scene.expressive.output_dir = str(blocker / "sub")
    with pytest.raises(RuntimeError):
        bpy.ops.expressive.render_lines()
    assert blocker.read_text() == "x"
    lines_scene.camera = None
    assert not bpy.ops.expressive.render_lines.poll()
    assert not (tmp_path / "out").exists()


def test_all_background_frame_gives_empty_lines(lines_scene, tmp_path):
    add_layer('contour')
    lines_scene.camera.location.z = -5          # looking away from the sphere
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    layer = read(str(tmp_path / "out" / "lines_Occluding_Contours.0001.png"))
    assert layer[..., 3].max() == 0


def test_lines_on_render_during_an_animation_render(lines_scene, tmp_path):
    scene = lines_scene
    add_layer('contour', size=2.0)
    from expressive_addon.blender.pipeline import render_hooks
    render_hooks.prepare_render_setup(scene)
    scene.expressive.lines_on_render = True
    scene.render.filepath = str(tmp_path / "render" / "frame_")
    scene.frame_start, scene.frame_end = 1, 2
    scene.objects["Sphere"].location.x = 0.0
    scene.objects["Sphere"].keyframe_insert("location", frame=1)
    scene.objects["Sphere"].location.x = 0.3
    scene.objects["Sphere"].keyframe_insert("location", frame=2)
    bpy.ops.render.render(animation=True)
    out = tmp_path / "out"
    assert (out / "lines.0001.png").exists() and (out / "lines.0002.png").exists()
    a1 = read(str(out / "lines_Occluding_Contours.0001.png"))[..., 3]
    a2 = read(str(out / "lines_Occluding_Contours.0002.png"))[..., 3]
    c1 = np.nonzero(a1 > 0.5)[1].mean()
    c2 = np.nonzero(a2 > 0.5)[1].mean()
    assert abs((c2 - c1) - 0.3 * 64 / 3) < 1.0        # the circle moved with the sphere


def test_compositor_keeps_user_nodes_and_reads_the_sequence(lines_scene, tmp_path):
    scene = lines_scene
    world = bpy.data.worlds.new("White")
    compat.ensure_node_tree(world).nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
    scene.world = world
    add_layer('contour', size=2.0)
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    # A user's compositor tree with a node of their own.
    tree, out_node, _ = compat.ensure_compositor_tree(scene)
    mine = tree.nodes.new('CompositorNodeInvert')
    mine.name = "Mine"
    before = {(l.from_node.name, l.to_node.name) for l in tree.links}
    assert bpy.ops.expressive.lines_to_compositor() == {'FINISHED'}
    assert bpy.ops.expressive.lines_to_compositor() == {'FINISHED'}   # reuses its nodes
    tree = compat.compositor_tree(scene)
    assert "Mine" in tree.nodes
    assert before <= {(l.from_node.name, l.to_node.name) for l in tree.links}
    groups = [n for n in tree.nodes if n.get(lines_compositor.NODE_KEY)
              and n.bl_idname == 'CompositorNodeGroup']
    assert len(groups) == 1
    # Wire it to the output ourselves (as the user would) and render the composite.
    tree.links.new(groups[0].outputs[0], out_node.inputs[0])
    scene.render.filepath = str(tmp_path / "comp.png")
    scene.render.image_settings.file_format = 'PNG'
    bpy.ops.render.render(write_still=True)
    comp = read(str(tmp_path / "comp.png"))
    layer = read(str(tmp_path / "out" / "lines_Occluding_Contours.0001.png"))
    on = layer[..., 3] > 0.99
    off = (layer[..., 3] == 0)
    assert comp[on, :3].mean() < 0.1                 # black lines from the image sequence
    assert comp[off, :3].mean() > 0.5


def _run(code):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.path.join(ROOT, "tests"))
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    return res.stdout


SPLIT = """
import bpy, expressive_addon
bpy.ops.wm.open_mainfile(filepath={blend!r})
expressive_addon.register()
scene = bpy.context.scene
scene.render.resolution_percentage = 20
scene.render.engine = 'CYCLES'
scene.cycles.samples = 2
st = scene.expressive
st.output_dir = {out!r}
st.frames = 'RANGE'
scene.frame_start, scene.frame_end = {a}, {b}
bpy.ops.expressive.line_layer_add(kind='contour')
st.line_layers[0].size = 10.0              # sizes are at 100 %: 2 px at 20 %
bpy.ops.expressive.line_layer_add(kind='ridge')
st.line_layers[1].interruptions = 0.5
assert bpy.ops.expressive.render_lines() == {{'FINISHED'}}
expressive_addon.unregister()
"""


def test_split_range_gives_byte_identical_frames_on_the_deforming_demo(tmp_path):
    from demo_blend import build_demos
    build_demos.main(["--out", str(tmp_path / "demo"), "--only", "deforming"])
    blend = str(tmp_path / "demo" / "deforming.blend")
    whole, split = str(tmp_path / "whole"), str(tmp_path / "split")
    _run(SPLIT.format(blend=blend, out=whole, a=1, b=3))
    _run(SPLIT.format(blend=blend, out=split, a=1, b=1))
    _run(SPLIT.format(blend=blend, out=split, a=2, b=3))
    names = sorted(os.listdir(whole))
    assert len(names) == 9 and names == sorted(os.listdir(split))
    for n in names:
        with open(os.path.join(whole, n), "rb") as f1, open(os.path.join(split, n), "rb") as f2:
            assert f1.read() == f2.read(), n
    # Non-empty contours that follow the deformation.
    a1 = read(os.path.join(whole, "lines_Occluding_Contours.0001.png"))[..., 3]
    a3 = read(os.path.join(whole, "lines_Occluding_Contours.0003.png"))[..., 3]
    assert (a1 > 0.5).sum() > 50 and (a3 > 0.5).sum() > 50
    assert np.any((a1 > 0.5) != (a3 > 0.5))


PIPELINE = """
import bpy, sys, expressive_addon
expressive_addon.register()
bpy.ops.wm.open_mainfile(filepath={blend!r})
scene = bpy.context.scene
assert scene.expressive.enabled and scene.expressive.lines_on_render
bpy.ops.render.render(animation=True)      # what blender -b file.blend -a does
expressive_addon.unregister()
"""


def test_expressive_toggle_drives_plain_animation_renders(lines_scene, tmp_path):
    """The master toggle, saved in the .blend, is all a farm's blender -b -a needs."""
    scene = lines_scene
    add_layer('contour', size=2.0)
    from expressive_addon.blender.pipeline import render_hooks
    render_hooks.prepare_render_setup(scene)
    scene.expressive.enabled = True
    assert scene.expressive.lines_on_render and not scene.expressive.refresh_descriptor
    scene.expressive.output_dir = "//lines/"
    scene.render.filepath = "//render/f_"
    scene.frame_start, scene.frame_end = 3, 4
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    _run(PIPELINE.format(blend=str(blend)))
    for f in (3, 4):
        assert (tmp_path / "render" / ("f_%04d.exr" % f)).exists()
        assert (tmp_path / "lines" / ("lines.%04d.png" % f)).exists()
    # Off again: the stages it turned on are off.
    scene.expressive.enabled = False
    assert not scene.expressive.lines_on_render and not scene.expressive.refresh_descriptor
    # On with no layer yet: adding one while on turns its stage on.
    scene.expressive.line_layers.clear()
    scene.expressive.enabled = True
    assert not scene.expressive.lines_on_render
    add_layer('valley')
    assert scene.expressive.lines_on_render


def test_render_menu_entries_and_f12_keys_are_removed_on_unregister():
    import expressive_addon
    from expressive_addon.ui import line_operators
    expressive_addon.register()
    km = bpy.context.window_manager.keyconfigs.addon.keymaps.get("Screen")
    try:
        assert line_operators._render_menu in bpy.types.TOPBAR_MT_render._dyn_ui_initialize()
        keys = [(k.type, k.ctrl, k.properties.animation) for k in km.keymap_items
                if k.idname == "expressive.render_key"]
        assert sorted(keys) == [('F12', False, False), ('F12', True, True)]
    finally:
        expressive_addon.unregister()
    assert line_operators._render_menu not in bpy.types.TOPBAR_MT_render._dyn_ui_initialize()
    km = bpy.context.window_manager.keyconfigs.addon.keymaps.get("Screen")
    assert km is None or not [k for k in km.keymap_items if k.idname == "expressive.render_key"]


def test_one_descriptor_per_frame_for_descriptor_exr_and_ridge_lines(lines_scene, tmp_path,
                                                                     monkeypatch):
    from expressive_addon.blender.descriptor import descriptor_frames
    from expressive_addon.blender.pipeline import render_hooks
    scene = lines_scene
    add_layer('ridge')
    render_hooks.prepare_render_setup(scene)
    scene.expressive.lines_on_render = True
    scene.expressive.descriptor_on_render = True
    scene.render.filepath = str(tmp_path / "render" / "f_")
    scene.frame_start = scene.frame_end = 1
    calls = []
    real = descriptor_frames.compute_with_report
    monkeypatch.setattr(descriptor_frames, "compute_with_report",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    bpy.ops.render.render(animation=True)
    out = tmp_path / "out"
    assert (out / "descriptor.0001.exr").exists() and (out / "lines.0001.png").exists()
    assert len(calls) == 1


def test_scene_output_naming_with_blender_overwrite_and_placeholders(lines_scene, tmp_path,
                                                                     monkeypatch):
    scene = lines_scene
    add_layer('contour', size=2.0)
    st = scene.expressive
    st.lines_naming = 'SCENE'
    st.frames = 'RANGE'
    scene.frame_start, scene.frame_end = 1, 3
    scene.render.filepath = str(tmp_path / "render" / "shot_")
    scene.render.use_overwrite = False
    scene.render.use_placeholder = True
    render = tmp_path / "render"
    render.mkdir()
    (render / "shot_0002.png").write_bytes(b"")      # another machine is on frame 2
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    assert read(str(render / "shot_0001.png")).shape == (48, 64, 4)
    assert read(str(render / "shot_0003.png")).shape == (48, 64, 4)
    assert (render / "shot_0002.png").read_bytes() == b""    # left to the other machine
    assert (render / "lines_Occluding_Contours.0001.png").exists()
    assert scene.render.frame_path(frame=1).startswith(str(render / "shot_0001"))
    # Blender's Overwrite on: the frames are redone.
    scene.render.use_overwrite = True
    before = (render / "shot_0001.png").stat().st_mtime_ns
    assert bpy.ops.expressive.render_lines(frames='CURRENT') == {'FINISHED'}
    assert (render / "shot_0001.png").stat().st_mtime_ns != before
    # A frame that fails leaves no placeholder behind.
    from expressive_addon.blender.passes_io import passes as passes_mod
    scene.render.use_overwrite = False
    scene.render.filepath = str(tmp_path / "fail" / "shot_")

    def broken(*a, **k):
        raise RuntimeError("render failed")
    monkeypatch.setattr(passes_mod, "render_passes", broken)
    with pytest.raises(RuntimeError, match="render failed"):
        bpy.ops.expressive.render_lines()
    assert not (tmp_path / "fail").exists() or os.listdir(tmp_path / "fail") == []


def test_f12_key_operator_runs_the_pipeline_only_with_the_toggle(lines_scene, tmp_path,
                                                                  monkeypatch):
    from expressive_addon.blender.pipeline import render_hooks
    add_layer('contour', size=2.0)
    st = lines_scene.expressive
    assert bpy.ops.expressive.render_key() == {'PASS_THROUGH'}      # toggle off: Blender's F12
    assert not (tmp_path / "out").exists()
    st.enabled = True
    st.descriptor_on_render = True
    hooks = []
    monkeypatch.setattr(render_hooks, "lines_for_written_frame", lambda *a, **k: hooks.append(a))
    monkeypatch.setattr(render_hooks, "descriptor_for_written_frame",
                        lambda *a, **k: hooks.append(a))
    assert bpy.ops.expressive.render_key() == {'FINISHED'}
    assert (tmp_path / "out" / "lines.0001.png").exists()
    assert hooks == []          # the pass render's own write did not run the stages again


def test_keep_passes_writes_the_frame_passes_and_descriptor(lines_scene, tmp_path):
    from expressive_addon.blender.passes_io import passes as passes_mod
    add_layer('ridge')
    lines_scene.expressive.keep_passes = True
    assert bpy.ops.expressive.render_lines() == {'FINISHED'}
    kept = passes_mod.Passes.load(str(tmp_path / "out" / "passes.0001.exr"))
    assert kept.depth.shape == (48, 64) and np.isfinite(kept.depth[24, 32])
    from expressive_addon.blender.passes_io import exr as exr_mod
    layers, _ = exr_mod.read_layers(str(tmp_path / "out" / "passes.0001.exr"))
    assert "k1" in layers


def test_noise_follows_a_rotating_object_not_the_world(sphere_scene, registered):
    """A sphere turned 90 degrees about the view axis: its image is the same disk, and the
    coherent noise that the brushes read (at the anchors of the frame inputs) turns with it."""
    import math
    from expressive_addon.blender.passes_io import passes as passes_mod
    from expressive_addon.core import brushes
    scene = sphere_scene('ORTHO', 'CYCLES', size=(64, 64))
    scene.cycles.samples = 2
    settings = lines_stage.LinesSettings([])

    def noise(object_space=True):
        p = passes_mod.render_passes(scene, 1)
        m = lines_stage.object_matrices(scene, p.object_names) if object_space else None
        a = lines_stage.frame_inputs(p, settings, matrices=m).anchor
        return np.where(p.coverage, brushes.value_noise(a, scale=0.3), np.nan)

    n0, w0 = noise(), noise(object_space=False)
    scene.objects["Sphere"].rotation_euler[2] = math.pi / 2
    n1, w1 = noise(), noise(object_space=False)
    inner = np.isfinite(n0) & np.isfinite(n1) & np.isfinite(np.rot90(n0))
    assert inner.sum() > 1000 and np.nanstd(n0) > 0.05
    # Object space: the noise turned with the sphere (counter-clockwise, like np.rot90).
    d = np.abs(n1 - np.rot90(n0))[inner]
    assert d.max() < 0.01 and d.mean() < 1e-3           # up to the rim's depth noise
    # World space (no matrices): it stayed where it was while the sphere turned.
    assert np.abs(w1 - w0)[inner].mean() < 1e-3
    assert np.abs(w1 - np.rot90(w0))[inner].mean() > 0.05
