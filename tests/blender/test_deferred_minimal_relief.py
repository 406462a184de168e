"""Deferred Minimal and Relief Map (Pencil) on the render's own lighting, and the
light coordinate of the deferred toon styles under two coloured lamps (issue 11;
Blender 5.x: the relief map is read with bilinear Map UV).

Against ``core.toon`` on passes, curvatures and the relief image read back
from the same render; the deferred styles read the relief map the material
styles read (one choice of image serves both).
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.blender.nodes import node_builder  # noqa: E402
from expressive_addon.blender.shading import relief_maps  # noqa: E402
from expressive_addon.core import scaling, toon  # noqa: E402

pytestmark = [pytest.mark.usefixtures("registered"),
              pytest.mark.skipif(not compat.IS_5, reason="bilinear Map UV: Blender 5.x")]

SCALE = 25.0


def _relief_image():
    img = node_builder.find_group("Expressive Relief Value (Compositor)").nodes["relief"].image
    w, h = img.size
    a = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, 4)[::-1, :, 0]


def _read_back(sc, res, extra=()):
    """Diffuse light, Combined, k1, k2, Valid and the node's Styled colour (and
    ``extra`` float outputs of the node) from renders of the set-up scene."""
    tree, node, dnode = res["tree"], res["deferred"], res["descriptor"]
    out = compat.compositor_output(tree)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    got = {}
    if setup.render_layer(sc).use_pass_diffuse_direct:             # the styles that read light
        light = ce.read_passes(sc, tree, out, rl, {"d": "Diffuse Direct", "i": "Diffuse Indirect"})
        got["light"] = light["d"] + light.get("i", 0)
    got.update({"comb": ce.read_rgb(sc, tree, out, rl.outputs["Image"]),
           "styled": ce.read_rgb(sc, tree, out, node.outputs["Styled"])})
    names = ["k1", "k2", "Valid"]
    planes = ce.render_channels(sc, tree, out.inputs[0], [dnode.outputs[n] for n in names])
    got.update(zip(names, planes))
    for name in extra:
        got[name] = ce.render_channels(sc, tree, out.inputs[0], [node.outputs[name]])[0]
    return got


@pytest.mark.parametrize("device", ["CPU", "GPU"])
def test_minimal_matches_numpy_on_the_same_render(device):
    sc = ce.lit_glossy_sphere("CYCLES")
    sc.render.compositor_device = device     # 'GPU': what the viewport compositor runs
    st = sc.expressive
    st.deferred_style, st.deferred_curvature_scale, st.deferred_threshold = 'MINIMAL', SCALE, 0.4
    st.deferred_light_colour, st.deferred_dark_colour = (0.9, 0.85, 0.7), (0.05, 0.1, 0.2)
    got = _read_back(sc, setup.setup(sc), extra=["Intensity"])
    nl = scaling.lobe_delta(got["light"])
    r = toon.relief_map_lookup(_relief_image(), got["k1"], got["k2"], SCALE)
    I = toon.minimal_intensity(r, nl)
    inner = got["Valid"] > 0.5
    assert inner.sum() > 200
    assert np.abs(got["Intensity"] - I)[inner].max() < 2e-3
    lit = toon.minimal(r, nl, 0.4)
    ref = np.where(lit[..., None] > 0.5, [0.9, 0.85, 0.7], [0.05, 0.1, 0.2])
    ref = np.where(inner[..., None], ref, got["comb"])
    clear = inner & (np.abs(I - 0.4) > 2e-3)          # away from the threshold, where rounding may flip
    assert clear.sum() > 0.9 * inner.sum()
    assert np.abs(got["styled"] - ref)[clear].max() < 1e-4
    assert 0.05 < lit[inner].mean() < 0.95             # both tones show
    assert np.abs(got["styled"] - got["comb"])[~inner].max() < 1e-5      # background kept


def test_relief_map_is_pencil_of_the_relief_value():
    sc = ce.lit_glossy_sphere("CYCLES")
    st = sc.expressive
    st.deferred_style, st.deferred_curvature_scale = 'RELIEF_MAP', SCALE
    st.deferred_base_colour, st.deferred_detail_colour = (1.0, 0.95, 0.9), (0.1, 0.1, 0.3)
    got = _read_back(sc, setup.setup(sc), extra=["Relief"])
    r = toon.relief_map_lookup(_relief_image(), got["k1"], got["k2"], SCALE)
    inner = got["Valid"] > 0.5
    assert np.abs(got["Relief"] - r)[inner].max() < 2e-3
    ref = np.where(inner[..., None], toon.pencil(r, (1.0, 0.95, 0.9), (0.1, 0.1, 0.3)), got["comb"])
    assert np.abs(got["styled"] - ref)[inner].max() < 2e-3
    assert r[inner].max() - r[inner].min() > 0.3                    # the map selects something


def test_deferred_styles_read_the_relief_map_the_materials_read():
    sc = ce.lit_glossy_sphere("CYCLES")
    sc.expressive.deferred_style = 'RELIEF_MAP'
    setup.setup(sc)
    convex = relief_maps.relief_map_image("convex")
    relief_maps.use_image("Expressive Relief Map", convex)
    node = node_builder.find_group("Expressive Relief Value (Compositor)").nodes["relief"]
    assert node.image == convex
    sc.expressive.deferred_style = 'MINIMAL'         # a rebuild keeps the choice
    setup.sync(sc)
    assert node_builder.find_group("Expressive Relief Value (Compositor)").nodes["relief"].image == convex


def _styled_two_lamps(style, colour_left, left_angle=-0.8, scale=SCALE):
    sc, res = ce.two_lamps_sphere(colour_left, left_angle, style, deferred_curvature_scale=scale)
    tree = res["tree"]
    return ce.read_rgb(sc, tree, compat.compositor_output(tree), res["deferred"].outputs["Styled"])


@pytest.mark.parametrize("style", ['XTOON', 'MINIMAL'])
def test_toon_light_follows_each_lamp(style):
    # Curvature Scale 0 reads the relief map's flat centre (r = 0): the tones are the light's alone
    red = _styled_two_lamps(style, (1.0, 0.1, 0.1), scale=0.0)
    bright = _styled_two_lamps(style, (1.0, 1.0, 1.0), scale=0.0)
    turned = _styled_two_lamps(style, (1.0, 1.0, 1.0), left_angle=0.8, scale=0.0)   # turned right
    H, W = red.shape[:2]
    left = (slice(H // 2 - 3, H // 2 + 3), slice(W // 2 - 12, W // 2 - 8))
    right = (slice(H // 2 - 3, H // 2 + 3), slice(W // 2 + 8, W // 2 + 12))
    # the light is over the frame's brightest: the right side, lit by the blue lamp alone,
    # is the brightest under a dim red left lamp and darker beside a bright white one
    assert red[right].mean() > bright[right].mean() + 0.1
    # and the left lamp's direction decides the left side: turned away, it loses its light
    assert turned[left].mean() < bright[left].mean() - 0.1


def test_relief_map_reads_no_light():
    a = _styled_two_lamps('RELIEF_MAP', (1.0, 0.1, 0.1))
    b = _styled_two_lamps('RELIEF_MAP', (1.0, 1.0, 1.0), left_angle=0.8)
    H, W = a.shape[:2]
    inner = (slice(H // 2 - 8, H // 2 + 8), slice(W // 2 - 8, W // 2 + 8))
    assert np.abs(a[inner] - b[inner]).max() < 1e-4
