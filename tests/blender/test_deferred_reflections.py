"""Mirrors and glass under the deferred styles (issue 11).

A diffuse sphere, a mirror and a glass sphere over a ground plane, in Cycles.
Deferred radiance scaling scales the diffuse and glossy lobes by their own
sigma (a mirror's reflection is glossy light: it is scaled by the curvature
of the mirror's own surface) and passes transmission through unchanged: the
glass keeps the renderer's shading. A view layer that hides objects (holdout,
indirect only, excluded) and a denoised Combined still give back Combined at
strength 0: the style adds its change of the lobes to the rendered frame. The deferred X-Toon puts its tones in
place of the diffuse lobe only, so at Reflections 1 the mirror and the glass
(no diffuse lobe) keep the renderer's shading; at Reflections 0 only the
tones remain and they go dark.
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
          "glossy_indirect": "Glossy Indirect", "glossy_color": "Glossy Color",
          "transmission_direct": ("Transmission Direct", "TransDir"),
          "transmission_indirect": ("Transmission Indirect", "TransInd"),
          "transmission_color": ("Transmission Color", "TransCol")}


def _box(name, r=3):
    c, row = ce.MIRROR_GLASS_CENTRES[name]
    return slice(row - r, row + r), slice(c - r, c + r)


def _luma(a):
    return a @ np.float32(scaling.LUMINANCE)


def _read(sc, res, styled_from="Styled"):
    tree, node = res["tree"], res["deferred"]
    out = compat.compositor_output(tree)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    passes = ce.read_passes(sc, tree, out, rl, PASSES)
    comb = ce.read_rgb(sc, tree, out, rl.outputs["Image"])
    return passes, comb, ce.read_rgb(sc, tree, out, node.outputs[styled_from])


def test_radiance_scaling_keeps_glass_and_scales_the_mirror_by_its_own_curvature():
    sc = ce.mirror_glass_row("CYCLES")
    st = sc.expressive
    st.deferred_style = 'RADIANCE_SCALING'
    st.deferred_diffuse_strength, st.deferred_specular_strength = 3.0, 6.0
    st.deferred_curvature_scale = 30.0
    res = setup.setup(sc)
    vl = setup.render_layer(sc)                # read the glass's light too (the style does not)
    vl.use_pass_transmission_direct = vl.use_pass_transmission_indirect = True
    vl.use_pass_transmission_color = True
    passes, comb, styled = _read(sc, res)
    tree, node = res["tree"], res["deferred"]
    kappa = ce.render_channels(sc, tree, compat.compositor_output(tree).inputs[0],
                               [node.outputs["Kappa"]])[0]
    ref = scaling.deferred(passes, kappa, diffuse=(0.5, 3.0), specular=(0.5, 6.0), combined=comb)
    assert np.abs(styled - ref).max() < 1e-4 * max(1.0, float(ref.max()))
    trans = (passes["transmission_direct"] + passes["transmission_indirect"]) * passes["transmission_color"]
    glass, mirror = _box("glass"), _box("mirror")
    # the glass is mostly transmitted light, and that part is the render's own: the frame
    # changes there by the diffuse and glossy lobes' change alone (the pass-sum form, with the
    # transmission passed through, is the same frame)
    assert _luma(trans[glass]).mean() > 0.3 * _luma(comb[glass]).mean()
    summed = scaling.deferred(passes, kappa, diffuse=(0.5, 3.0), specular=(0.5, 6.0))
    assert np.abs(summed - styled)[glass].max() < 1e-3 * max(1.0, float(comb.max()))
    # the mirror's reflection is glossy light, scaled: the frame changes there
    gloss = passes["glossy_direct"] + passes["glossy_indirect"]
    assert _luma(gloss[mirror]).mean() > 0.5 * _luma(comb[mirror]).mean()
    assert np.abs(styled - comb)[mirror].mean() > 0.01


@pytest.mark.skipif(not compat.IS_5, reason="bilinear Map UV: Blender 5.x")
def test_xtoon_keeps_reflections_and_glass_at_reflections_one():
    sc = ce.mirror_glass_row("CYCLES")
    st = sc.expressive
    st.deferred_style, st.deferred_curvature_scale = 'XTOON', 20.0
    res = setup.setup(sc)
    passes, comb, kept = _read(sc, res)
    st.deferred_reflections = 0.0
    setup.sync(sc)
    _p, _c, tones = _read(sc, res)
    diffuse, mirror, glass = _box("diffuse"), _box("mirror"), _box("glass")
    scale = float(comb.max())
    # no diffuse lobe on the mirror and the glass: the render as it is
    for box in (mirror, glass):
        assert np.abs(kept - comb)[box].max() < 1e-3 * scale
    # the diffuse sphere is toned either way, and only it (the glossy rest is tiny there)
    assert np.abs(tones - comb)[diffuse].mean() > 0.02
    # Reflections 0: the tones alone, times Diffuse Color: the mirror and the glass go dark
    for box in (mirror, glass):
        assert tones[box].max() < 0.05 * comb[box].max() + 1e-3


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
@pytest.mark.parametrize("hide", ["holdout", "indirect_only", "exclude"])
def test_a_view_layer_that_hides_objects_gives_back_combined(engine, hide):
    sc = ce.mirror_glass_row(engine)
    coll = bpy.data.collections.new("Hidden")
    sc.collection.children.link(coll)
    for name in ("mirror", "glass"):
        obj = bpy.data.objects[name]
        sc.collection.objects.unlink(obj)
        coll.objects.link(obj)
    setattr(sc.view_layers[0].layer_collection.children["Hidden"], hide, True)
    st = sc.expressive
    st.deferred_style = 'RADIANCE_SCALING'
    st.deferred_diffuse_strength = st.deferred_specular_strength = 0.0
    res = setup.setup(sc)
    _passes, comb, styled = _read(sc, res)
    # EEVEE's Indirect Only objects leave the passes 2.6 % short of Combined (measured): the
    # change is added to Combined, so the frame comes back all the same
    assert np.abs(styled - comb).max() < (1e-5 if engine == "CYCLES" else 2e-3) * float(comb.max())


def test_a_denoised_frame_comes_back_at_strength_zero():
    sc = ce.mirror_glass_row("CYCLES")
    sc.cycles.use_denoising = True
    sc.cycles.denoiser = 'OPENIMAGEDENOISE'
    st = sc.expressive
    st.deferred_style = 'RADIANCE_SCALING'
    st.deferred_diffuse_strength = st.deferred_specular_strength = 0.0
    res = setup.setup(sc)
    _passes, comb, styled = _read(sc, res)
    sc.cycles.use_denoising = False
    _passes, noisy, _styled = _read(sc, res)
    assert np.abs(noisy - comb).mean() > 0.01 * float(comb.max())     # the denoiser did something
    assert np.abs(styled - comb).max() < 1e-5 * float(comb.max())
