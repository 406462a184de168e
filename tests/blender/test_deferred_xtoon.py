"""Deferred X-Toon on the render's own diffuse lighting (issue 11; Blender 5.x).

The light coordinate is the diffuse light passes' luminance over its frame
maximum, the relief value comes from the relief map at the descriptor's
normalised curvatures, and the tones are read from the X-Toon texture: the
group's result equals ``core.toon.xtoon`` x Diffuse Color with
``core.toon.relief_map_lookup`` on passes, curvatures and images read back
from the same render.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.blender.nodes import node_builder  # noqa: E402
from expressive_addon.core import scaling, toon  # noqa: E402


pytestmark = [pytest.mark.usefixtures("registered"),
              pytest.mark.skipif(not compat.IS_5, reason="bilinear Map UV: Blender 5.x")]


def relief_node():
    """The image node the deferred styles read the relief map with."""
    return node_builder.find_group("Expressive Relief Value (Compositor)").nodes["relief"]


def _image_array(img):
    w, h = img.size
    a = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, 4)[::-1]


def test_xtoon_matches_numpy_on_the_same_render():
    sc = ce.lit_glossy_sphere("CYCLES")
    sc.expressive.deferred_style = 'XTOON'
    sc.expressive.deferred_curvature_scale = 25.0
    res = setup.setup(sc)
    tree, node, dnode = res["tree"], res["deferred"], res["descriptor"]
    out = compat.compositor_output(tree)
    rl = next(n for n in tree.nodes if n.bl_idname == 'CompositorNodeRLayers')
    p = ce.read_passes(sc, tree, out, rl, {"dd": "Diffuse Direct", "di": "Diffuse Indirect",
                                           "dc": "Diffuse Color"})
    dd, di, dc = p["dd"], p.get("di", 0), p["dc"]
    comb = ce.read_rgb(sc, tree, out, rl.outputs["Image"])
    k1, k2, valid = ce.render_channels(sc, tree, out.inputs[0],
                                       [dnode.outputs["k1"], dnode.outputs["k2"], dnode.outputs["Valid"]])
    styled = ce.read_rgb(sc, tree, out, node.outputs["Styled"])
    relief = _image_array(relief_node().image)[..., 0]
    tex = _image_array(node.node_tree.nodes["toon"].image)
    nl = scaling.lobe_delta(dd + di)
    r = toon.relief_map_lookup(relief, k1, k2, 25.0)
    # the tones take the diffuse lobe's place; the glossy light stays over them (Reflections 1)
    ref = toon.xtoon(tex, nl, r)[..., :3] * dc + (comb - (dd + di) * dc)
    ref = np.where(valid[..., None] > 0.5, ref, comb)
    inner = valid > 0.5
    assert inner.sum() > 200 and len(np.unique(np.round(ref[inner], 2), axis=0)) > 3   # several tones
    assert np.abs(styled - ref)[inner].max() < 2e-3
    assert np.abs(styled - comb)[~inner].max() < 1e-5                                # background kept
