"""Set Up Expressive Compositing: the user's tree, bad input, and frames
rendered by Blender itself, with and without the add-on.

The render tests use a small Cycles scene (a lit sphere on a grey world)
with one contour layer of black ink: its silhouette ring must come out
dark inside Blender's own frame.
"""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from bpy_scenes import add_camera, add_light, add_sphere, reset  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.compositor import groups, live, setup

pytestmark = pytest.mark.usefixtures("registered")

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _scene(size=(64, 48), percentage=100):
    sc = reset()
    add_camera(sc, 'ORTHO')
    add_sphere(sc)
    add_light(sc)
    sc.render.engine = 'CYCLES'
    sc.cycles.samples = 1
    sc.cycles.use_denoising = False
    sc.render.resolution_x, sc.render.resolution_y = size
    sc.render.resolution_percentage = percentage
    world = bpy.data.worlds.new("World")
    sc.world = world
    compat.ensure_node_tree(world).nodes["Background"].inputs["Color"].default_value = (0.5, 0.5, 0.5, 1)
    sc.view_settings.view_transform = 'Standard'
    sc.render.compositor_device = 'CPU'
    layer = sc.expressive.line_layers.add()
    layer.name = "Contours"
    layer.kind = 'contour'
    layer.size = 3.0
    layer.threshold = 0.05
    bpy.data.lights["Sun"].energy = 2.0
    return sc


def _user_tree(sc):
    """Render Layers -> Glare -> Color Balance -> output, and a File Output on the side."""
    tree, out, _ = compat.ensure_compositor_tree(sc)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    glare = tree.nodes.new('CompositorNodeGlare')
    glare.name = "My Glare"
    cb = tree.nodes.new('CompositorNodeColorBalance')
    cb.name = "My Balance"
    fo = tree.nodes.new('CompositorNodeOutputFile')
    fo.name = "My File Output"
    tree.links.new(rl.outputs["Image"], glare.inputs[0])
    tree.links.new(glare.outputs[0], cb.inputs["Image"])
    tree.links.new(cb.outputs[0], out.inputs[0])
    tree.links.new(rl.outputs["Image"], fo.inputs[0])
    return tree, out


def _feeder(sock):
    """The node that feeds input ``sock``, through reroutes."""
    node = sock.links[0].from_node if sock.links else None
    while node is not None and node.bl_idname == 'NodeReroute':
        node = node.inputs[0].links[0].from_node if node.inputs[0].links else None
    return node


def _links(tree):
    return {(l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
            for l in tree.links}


def test_user_tree_keeps_every_node_and_link_after_two_setups():
    sc = _scene()
    tree, out = _user_tree(sc)
    nodes_before = {n.name: n.bl_idname for n in tree.nodes}
    links_before = _links(tree)
    into_out = {l for l in links_before if l[2] == out.name}
    for _ in range(2):
        res = setup.setup(sc)
        assert res["tree"] == tree
        for name, kind in nodes_before.items():
            assert tree.nodes[name].bl_idname == kind
        kept = links_before - into_out
        assert kept <= _links(tree)
        ours = [n for n in tree.nodes if n.get(setup.NODE_KEY)]
        assert len([n for n in ours if n.get(setup.NODE_KEY) == "descriptor"]) == 1
    lines = [n for n in tree.nodes if n.get(setup.NODE_KEY) == "lines"]
    if groups.lines_supported():
        assert len(lines) == 1
        assert lines[0].inputs["Image"].links[0].from_node.name == "My Balance"
        assert _feeder(out.inputs[0]) == lines[0]
    else:
        assert not lines and _feeder(out.inputs[0]).name == "My Balance"
    # taking them out gives back the user's tree exactly
    setup.remove(sc)
    assert {n.name: n.bl_idname for n in tree.nodes} == nodes_before
    assert _links(tree) == links_before


def test_layers_drive_the_nodes():
    sc = _scene()
    res = setup.setup(sc)
    if not groups.lines_supported():
        pytest.skip("compositor lines need Blender 5.x")
    node = res["lines"][0]
    layer = sc.expressive.line_layers[0]
    layer.size = 5.0
    layer.kind = 'ridge'
    assert live.refresh(sc)
    assert node.inputs["Size"].default_value == 5.0
    assert json.loads(node.node_tree["expressive_params"])["kind"] == "ridge"
    assert not live.refresh(sc)          # nothing changed since
    layer.enabled = False
    live.refresh(sc)
    assert not [n for n in res["tree"].nodes if n.get(setup.NODE_KEY) == "lines"]


def test_setup_operator_is_undoable_and_reports():
    sc = _scene()
    assert "UNDO" in bpy.types.EXPRESSIVE_OT_setup_compositing.bl_options
    assert bpy.ops.expressive.setup_compositing() == {'FINISHED'}
    assert setup.is_set_up(sc)
    assert sc.view_layers[0].use_pass_normal and sc.view_layers[0].use_pass_z


@pytest.mark.parametrize("case", ["no_camera", "panoramic"])
def test_bad_scenes_are_refused_with_a_clear_message(case):
    sc = _scene()
    if case == "no_camera":
        sc.camera = None
        match = "no camera"
    else:
        sc.camera.data.type = 'PANO'
        match = "panoramic"
    with pytest.raises(setup.SetupError, match=match):
        setup.setup(sc)
    with pytest.raises(RuntimeError, match=match):      # the operator reports it as an error
        bpy.ops.expressive.setup_compositing()
    assert compat.compositor_tree(sc) is None or not any(
        n.get(setup.NODE_KEY) for n in compat.compositor_tree(sc).nodes)


def test_limits_are_reported():
    sc = _scene()
    setup.setup(sc)
    sc.view_layers[0].use_pass_z = False
    sc.render.use_border = True
    msgs = setup.check(sc)
    errors = [m for level, m in msgs if level == 'ERROR']
    warnings = [m for level, m in msgs if level == 'WARNING']
    assert any("Z (Depth) pass" in m and "is off" in m for m in errors)
    assert any("Render Region" in m for m in warnings)
    assert any("Cycles" in m and "viewport" in m for m in warnings)
    assert any("followed pixel to pixel for Minimum Length" in m for m in warnings)


# --------------------------------------------------------------------------
# frames rendered by Blender


_fresh_render = ce.render_without_addon


_still = ce.render_still


def _ring(H, W, radius_px):
    yy, xx = np.mgrid[0:H, 0:W]
    r = np.hypot(xx + 0.5 - W / 2, yy + 0.5 - H / 2)
    return np.abs(r - radius_px) < 1.0


@pytest.mark.skipif(not groups.lines_supported(), reason="compositor lines need Blender 5.x")
def test_saved_file_renders_the_same_without_the_addon(tmp_path):
    sc = _scene()
    plain = _still(sc, tmp_path / "plain.exr")
    setup.setup(sc)
    with_addon = _still(sc, tmp_path / "with.exr")
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    _fresh_render(blend, tmp_path / "without.exr", tmp_path)
    assert np.array_equal(with_addon, ce.read_exr_rgb(tmp_path / "without.exr"))
    # and the frame holds the lines: the sphere's outline (radius 1 of an ortho scale 3 frame
    # 64 px wide: 21.3 px) is inked black where the plain render is grey or lit
    H, W = plain.shape[:2]
    ring = _ring(H, W, 64 / 3.0)
    lum_lines = with_addon.mean(2)[ring]
    lum_plain = plain.mean(2)[ring]
    assert np.median(lum_lines) < 0.5 * np.median(lum_plain)
    # away from the outline the frame is Blender's own
    yy, xx = np.mgrid[0:H, 0:W]
    far = np.abs(np.hypot(xx + 0.5 - W / 2, yy + 0.5 - H / 2) - 64 / 3.0) > 4
    assert (np.abs(with_addon - plain).max(2)[far] > 0.05).mean() < 0.03


@pytest.mark.skipif(not groups.lines_supported(), reason="compositor lines need Blender 5.x")
def test_animation_frames_contain_the_lines_in_the_scene_output(tmp_path):
    sc = _scene()
    sc.frame_start, sc.frame_end = 1, 2
    out_dir = tmp_path / "frames"
    sc.render.filepath = str(out_dir) + "/shot_"
    sc.render.image_settings.file_format = 'PNG'
    setup.setup(sc)
    blend = tmp_path / "anim.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    _fresh_render(blend, "animation", tmp_path)
    assert sorted(os.listdir(out_dir)) == ["shot_0001.png", "shot_0002.png"]   # no extra files
    from expressive_addon.blender.passes_io import images
    for name in ("shot_0001.png", "shot_0002.png"):
        img = images.read_image(str(out_dir / name)) if hasattr(images, "read_image") else None
        if img is None:
            oiio = compat.import_oiio()
            inp = oiio.ImageInput.open(str(out_dir / name))
            img = np.asarray(inp.read_image("float"))
            inp.close()
        H, W = img.shape[:2]
        lum = img[..., :3].mean(2)
        ring = np.median(lum[_ring(H, W, 64 / 3.0)])
        inside, outside = np.median(lum[_ring(H, W, 64 / 3.0 - 4)]), np.median(lum[_ring(H, W, 64 / 3.0 + 4)])
        assert ring < 0.7 * min(inside, outside), (ring, inside, outside)


def _upscale2(a):
    """Bilinear 2x upscale with pixel centres aligned (full-res pixel i sits at
    (i + 0.5) / 2 - 0.5 in half-res pixels), edges clamped."""
    def axis(n):
        x = np.clip((np.arange(2 * n) + 0.5) / 2 - 0.5, 0, n - 1)
        i0 = np.minimum(np.floor(x).astype(int), n - 2)
        return i0, x - i0
    (r0, fr), (c0, fc) = axis(a.shape[0]), axis(a.shape[1])
    top = a[r0][:, c0] * (1 - fc) + a[r0][:, c0 + 1] * fc
    bot = a[r0 + 1][:, c0] * (1 - fc) + a[r0 + 1][:, c0 + 1] * fc
    return top * (1 - fr)[:, None] + bot * fr[:, None]


@pytest.mark.skipif(not groups.lines_supported(), reason="compositor lines need Blender 5.x")
def test_half_resolution_draws_the_same_lines(tmp_path):
    """The 50 % frame, upscaled, against the 100 % frame: the line pixels overlap
    (sizes and scales are defined at 100 %)."""
    sc = _scene(size=(128, 96))
    ink = {}
    for pct in (100, 50):
        sc.render.resolution_percentage = pct
        if setup.is_set_up(sc):
            setup.remove(sc)
        plain = _still(sc, tmp_path / ("plain%d.exr" % pct)).mean(2)
        setup.setup(sc)
        lines = _still(sc, tmp_path / ("lines%d.exr" % pct)).mean(2)
        ink[pct] = 1 - lines / np.maximum(plain, 1e-3)       # how much the lines darken
    up = _upscale2(ink[50])
    a, b = ink[100] > 0.3, up > 0.3
    iou = (a & b).sum() / max((a | b).sum(), 1)
    print("line overlap 50 %% vs 100 %%: IoU %.3f (%d / %d line pixels)" % (iou, a.sum(), b.sum()))
    assert a.sum() > 200
    assert iou > 0.5


def test_importance_modes_drive_the_descriptor_input():
    sc = _scene()
    st = sc.expressive
    st.importance_mode = 'DEPTH'
    st.focus_distance, st.focus_falloff = 4.2, 0.5
    res = setup.setup(sc)
    sock = res["descriptor"].inputs["Importance"]
    src = sock.links[0].from_node
    assert src.get(setup.NODE_KEY) == "importance_DEPTH"
    assert src.inputs["Focus Distance"].default_value == pytest.approx(4.2)
    st.importance_mode = 'NONE'
    live.refresh(sc)
    assert not sock.links and sock.default_value == 1.0
    assert not [n for n in res["tree"].nodes if str(n.get(setup.NODE_KEY, "")).startswith("importance")]
