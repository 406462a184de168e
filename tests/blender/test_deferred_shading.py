"""Deferred radiance scaling on the render's own light passes (issue 11).

A lit sphere with a glossy material is rendered in Cycles (4 samples, no
denoising, a 0.01 px pixel filter so that the passes multiply back exactly)
and in EEVEE. Set Up Expressive Compositing with the Radiance Scaling
deferred style puts the group before the output.

- Strength 0 gives back Blender's Combined pass: to float rounding in
  Cycles (measured 2e-7 relative), within 2e-3 relative in EEVEE (its
  passes are stored at lower precision: measured 1e-3).
- With strength, the group's result equals ``core.scaling.deferred`` (the
  change of each lobe added to Combined) on the passes and curvature
  mapping read back from the same render, and in Cycles, where the passes
  add up, the pass-sum form on the sphere too.
- Bad input: a light pass turned off after set-up is reported by name;
  Cycles denoising is reported (the passes are not denoised).
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.core import scaling  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")

PASSES = {"diffuse_direct": "Diffuse Direct", "diffuse_indirect": "Diffuse Indirect",
          "diffuse_color": "Diffuse Color", "glossy_direct": "Glossy Direct",
          "glossy_indirect": "Glossy Indirect", "glossy_color": "Glossy Color"}


def _scene(engine):
    sc = ce.lit_glossy_sphere(engine)
    sc.expressive.deferred_style = 'RADIANCE_SCALING'
    sc.expressive.iterations = 3
    return sc


_rgb = ce.read_rgb


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_strength_zero_gives_back_combined(engine):
    sc = _scene(engine)
    st = sc.expressive
    st.deferred_diffuse_strength = 0.0
    st.deferred_specular_strength = 0.0
    res = setup.setup(sc)
    tree = res["tree"]
    out = compat.compositor_output(tree)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    styled = _rgb(sc, tree, out, res["deferred"].outputs["Styled"])
    combined = _rgb(sc, tree, out, rl.outputs["Image"])
    rel = np.abs(styled - combined).max() / combined.max()
    assert combined.max() > 0.5
    assert rel < (1e-5 if engine == "CYCLES" else 2e-3), rel


@pytest.mark.parametrize("engine,device", [("CYCLES", "CPU"), ("EEVEE", "CPU"), ("CYCLES", "GPU")])
def test_scaled_lobes_match_numpy_on_the_same_passes(engine, device):
    sc = _scene(engine)
    sc.render.compositor_device = device     # 'GPU': what the viewport compositor runs
    st = sc.expressive
    st.deferred_diffuse_strength, st.deferred_diffuse_invariance = 3.0, 0.4
    st.deferred_specular_strength, st.deferred_specular_invariance = 6.0, 0.6
    st.deferred_curvature_scale = 30.0
    res = setup.setup(sc)
    tree, node = res["tree"], res["deferred"]
    out = compat.compositor_output(tree)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    passes = ce.read_passes(sc, tree, out, rl, PASSES)
    kappa = ce.render_channels(sc, tree, out.inputs[0], [node.outputs["Kappa"]])[0]
    styled = _rgb(sc, tree, out, node.outputs["Styled"])
    comb = _rgb(sc, tree, out, rl.outputs["Image"])
    ref = scaling.deferred(passes, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0), combined=comb)
    plain = scaling.deferred(passes, kappa, diffuse=(0.4, 0.0), specular=(0.6, 0.0), combined=comb)
    if engine == "CYCLES":             # the passes add up: the pass-sum form is the same on the sphere
        valid = ce.render_channels(sc, tree, out.inputs[0], [res["descriptor"].outputs["Valid"]])[0] > 0.5
        summed = scaling.deferred(passes, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0))
        assert np.abs(summed - ref)[valid].max() < 1e-4 * max(1.0, float(ref.max()))
    assert np.abs(kappa).max() > 0.3                       # the sphere is curved
    assert np.abs(ref - plain).max() > 0.05                # and the scaling shows
    assert np.abs(styled - ref).max() < 1e-4 * max(1.0, float(ref.max()))


def test_light_pass_off_and_denoising_are_reported():
    sc = _scene("CYCLES")
    setup.setup(sc)
    sc.view_layers[0].use_pass_glossy_color = False
    sc.cycles.use_denoising = True
    msgs = setup.check(sc)
    assert any(level == 'ERROR' and "Glossy Color pass" in m for level, m in msgs)
    assert any(level == 'WARNING' and "denoises" in m for level, m in msgs)


def test_style_off_takes_the_node_out():
    sc = _scene("CYCLES")
    res = setup.setup(sc)
    assert res["deferred"] is not None
    sc.expressive.deferred_style = 'NONE'
    res = setup.sync(sc)
    assert res["deferred"] is None
    assert not [n for n in res["tree"].nodes if n.get(setup.NODE_KEY) == "deferred"]


@pytest.mark.parametrize("style", sorted(setup.DEFERRED_GROUPS))
def test_every_style_is_set_up_with_its_settings_or_reported(style):
    sc = _scene("CYCLES")
    st = sc.expressive
    st.deferred_style = style
    st.deferred_curvature_scale = 17.0
    st.deferred_light_colour = (0.3, 0.6, 0.9)
    res = setup.setup(sc)
    node = res["deferred"]
    if not setup.deferred_supported(style):            # 4.5 and a Map UV style: the material, reported
        assert node is None
        assert any(setup.deferred_label(style) in m and "5.x" in m for _l, m in setup.check(sc))
        return
    assert node.node_tree.name.startswith(setup.DEFERRED_GROUPS[style])
    for prop in setup.DEFERRED_SETTINGS[style]:         # every panel setting reaches an input
        assert node.inputs.get(setup.DEFERRED_INPUTS[prop]) is not None, prop
    assert node.inputs["Curvature Scale"].default_value == pytest.approx(17.0)
    if style == 'MINIMAL':
        assert tuple(node.inputs["Light Colour"].default_value) == pytest.approx((0.3, 0.6, 0.9, 1.0))
    links = {l.to_socket.name for l in res["tree"].links if l.to_node == node}
    assert {"Image", "Combined"} <= links
    if style in setup.PASS_STYLES:
        assert "Diffuse Direct" in links and setup.render_layer(sc).use_pass_diffuse_direct


@pytest.mark.parametrize("style", [s for s in sorted(setup.DEFERRED_GROUPS) if setup.deferred_supported(s)])
def test_saved_file_renders_the_style_without_the_addon(style, tmp_path):
    sc = _scene("CYCLES")
    sc.expressive.deferred_style = style
    sc.expressive.deferred_curvature_scale = 25.0
    plain = ce.render_still(sc, tmp_path / "plain.exr")            # no compositor yet
    setup.setup(sc)
    ce.render_still(sc, tmp_path / "warm.exr")          # the first read of a new pass: see above
    with_addon = ce.render_still(sc, tmp_path / "with.exr")
    assert np.abs(with_addon - plain).max() > 0.02               # the style is in the frame
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    ce.render_without_addon(blend, tmp_path / "without.exr", tmp_path)
    assert np.array_equal(with_addon, ce.read_exr_rgb(tmp_path / "without.exr"))


def test_switching_style_links_only_what_the_new_style_reads():
    styles = [s for s in sorted(setup.DEFERRED_GROUPS) if setup.deferred_supported(s)]

    def links(sc):
        tree = compat.compositor_tree(sc)
        node = next(n for n in tree.nodes if n.get(setup.NODE_KEY) == "deferred")
        return sorted((l.from_socket.name, l.to_socket.name) for l in tree.links if l.to_node == node)
    fresh = {}
    for style in styles:
        sc = _scene("CYCLES")
        sc.expressive.deferred_style = style
        setup.setup(sc)
        fresh[style] = links(sc)
    sc = _scene("CYCLES")
    for before in styles:                    # every style after every other, in one scene
        for after in styles:
            sc.expressive.deferred_style = before
            setup.setup(sc)
            sc.expressive.deferred_style = after
            setup.sync(sc)
            assert links(sc) == fresh[after], (before, after)
