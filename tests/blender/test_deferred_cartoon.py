"""Deferred mean-curvature cartoon on the render's own lighting (issue 11).

The group against ``core.toon`` on given arrays, and a render with two
lamps of different colours: the styled frame follows each lamp's colour and
direction, which a style driven by one light-direction input could not.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.core import toon  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")
GROUP = "Expressive Mean Curvature Cartoon (Deferred)"


def test_cartoon_matches_numpy():
    rng = np.random.default_rng(3)
    H, W = 24, 32
    L = rng.uniform(0.0, 1.0, (H, W, 3)).astype(np.float32)
    mean = rng.uniform(-0.1, 0.1, (H, W)).astype(np.float32)
    res = ce.evaluate(GROUP, {"Combined": L, "Image": L, "Mean": mean},
                      ["Styled.R", "Styled.G", "Styled.B", "Image.R"], size=(W, H),
                      values={"Contrast": 0.6, "Curvature Scale": 12.0, "Levels": 4.0, "Sharpness": 15.0})
    ref = toon.soft_quantise(toon.mean_curvature_cartoon(L, mean[..., None], 12.0, 0.6), 4, 15.0)
    got = np.dstack([res["Styled.R"], res["Styled.G"], res["Styled.B"]])
    assert np.abs(got - ref).max() < 1e-4
    assert np.abs(res["Image.R"] - ref[..., 0]).max() < 1e-4          # Image = Combined here


def _two_lamps(colour_left, left_angle=-0.8):
    sc, res = ce.two_lamps_sphere(colour_left, left_angle)
    tree = res["tree"]
    return ce.read_rgb(sc, tree, compat.compositor_output(tree), res["deferred"].outputs["Styled"])


def test_two_lamps_of_different_colours_drive_the_cartoon():
    red = _two_lamps((1.0, 0.1, 0.1))
    green = _two_lamps((0.1, 1.0, 0.1))
    turned = _two_lamps((1.0, 0.1, 0.1), left_angle=0.8)       # the red lamp moves to the right
    H, W = red.shape[:2]
    left = (slice(H // 2 - 3, H // 2 + 3), slice(W // 2 - 12, W // 2 - 8))
    right = (slice(H // 2 - 3, H // 2 + 3), slice(W // 2 + 8, W // 2 + 12))
    # the left side is lit by the left lamp: its colour follows that lamp
    assert red[left][..., 0].mean() > red[left][..., 1].mean() + 0.1
    assert green[left][..., 1].mean() > green[left][..., 0].mean() + 0.1
    # the right side is the blue lamp's, whatever the left lamp's colour
    assert np.abs(red[right] - green[right]).mean() < 0.1
    # and the left lamp's direction matters: turned away, its red leaves the left side
    assert turned[left][..., 0].mean() < red[left][..., 0].mean() - 0.1
