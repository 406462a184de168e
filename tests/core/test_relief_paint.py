"""Picking shapes into a relief map (core.relief_paint): no bpy."""

import numpy as np
import pytest

from expressive_addon.core import toon
from expressive_addon.core.relief_paint import bump, raise_shape, shape_at, texel_at, texel_centres


def _flat(value=0.25, shape=(64, 64)):
    return np.full(shape, value, np.float32)


def test_shape_at_matches_relief_uv():
    k1 = np.array([0.3, -0.2, 0.05, 0.0])
    k2 = np.array([0.1, 0.4, -0.5, 0.0])
    s, t = toon.relief_uv(k1, k2, 4.0)
    x, y = shape_at(k1, k2, 4.0)
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, 2 * s - 1, atol=1e-6)
    np.testing.assert_allclose(y, 2 * t - 1, atol=1e-6)
    assert np.all(x >= y)
    # Scalars give floats; unsorted on request.
    xs, ys = shape_at(-0.1, 0.2, 2.0, symmetric=False)
    assert isinstance(xs, float) and xs == pytest.approx(np.tanh(-0.2), abs=1e-6)
    assert ys == pytest.approx(np.tanh(0.4), abs=1e-6)
    with pytest.raises(ValueError, match="alpha"):
        shape_at(0.1, 0.1, 0.0)


def test_texel_layout_is_core_toon():
    xs, ys = texel_centres((4, 8))
    np.testing.assert_allclose(xs, -1 + (2 * np.arange(8) + 1) / 8)
    np.testing.assert_allclose(ys, 1 - (2 * np.arange(4) + 1) / 4)
    assert texel_at((4, 8), 1.0, 1.0) == (0, 7)        # top right: convex umbilic
    assert texel_at((4, 8), -1.0, -1.0) == (3, 0)      # bottom left: concave
    assert texel_at((4, 8), 0.01, -0.01) == (2, 4)
    # A lookup at the texel centre reads exactly that texel.
    m = np.zeros((4, 8), np.float32)
    m[1, 5] = 1.0
    k1, k2 = np.arctanh(xs[5]), np.arctanh(ys[1])
    assert toon.relief_map_lookup(m, k1, k2, 1.0, symmetric=False) == pytest.approx(1.0)


@pytest.mark.parametrize("x, y", [(0.5, -0.2), (0.7, 0.7), (0.0, 0.0), (0.9, -0.9)])
def test_bump_is_centred_at_the_shape_point(x, y):
    base = _flat()
    out = raise_shape(base, x, y, radius=0.2, symmetric=False)
    assert out.dtype == np.float32 and out.shape == base.shape
    row, col = texel_at(base.shape, x, y)
    xs, ys = texel_centres(base.shape)
    # The highest texel is one whose centre is nearest (x, y) (ties on texel edges).
    top = np.argwhere(out == out.max())
    assert [row, col] in top.tolist()
    assert np.all(np.abs(xs[top[:, 1]] - x) <= 1 / base.shape[1] + 1e-9)
    assert np.all(np.abs(ys[top[:, 0]] - y) <= 1 / base.shape[0] + 1e-9)
    # The weighted centre of the raise is (x, y) (inside the domain).
    d = out - base
    cx = (d.sum(0) * xs).sum() / d.sum()
    cy = (d.sum(1) * ys).sum() / d.sum()
    assert (cx, cy) == (pytest.approx(x, abs=0.02), pytest.approx(y, abs=0.02))
    # Far points unchanged, near ones raised, the centre texel almost to 1.
    X, Y = xs[None, :], ys[:, None]
    far = (X - x) ** 2 + (Y - y) ** 2 >= 0.2 ** 2
    np.testing.assert_array_equal(out[far], base[far])
    assert np.all(out[~far] > base[~far])
    assert out[row, col] > 0.95


def test_amount_one_sets_the_centre_texel_to_one():
    m = _flat(0.0, (5, 5))
    out = raise_shape(m, 0.0, 0.0, radius=0.5, amount=1.0)   # (0, 0) is the centre of texel (2, 2)
    assert out[2, 2] == 1.0
    half = raise_shape(m, 0.0, 0.0, radius=0.5, amount=0.5)
    assert half[2, 2] == pytest.approx(0.5)


def test_symmetric_mirrors_about_the_diagonal():
    base = toon.relief_map_preset("saddle", 48)                # itself symmetric
    out = raise_shape(base, 0.6, -0.1, radius=0.25, symmetric=True)
    np.testing.assert_allclose(out, out[::-1, ::-1].T, atol=1e-6)
    # Both (x, y) and its mirror (y, x) are raised.
    for p in [(0.6, -0.1), (-0.1, 0.6)]:
        r, c = texel_at(base.shape, *p)
        assert out[r, c] > base[r, c] + 0.5
    one = raise_shape(base, 0.6, -0.1, radius=0.25, symmetric=False)
    r, c = texel_at(base.shape, -0.1, 0.6)
    assert one[r, c] == base[r, c]
    # Near the diagonal the two halves overlap without adding up.
    diag = raise_shape(_flat(0.0), 0.3, 0.3, radius=0.3, amount=0.5)
    assert diag.max() <= 0.5 + 1e-6


def test_values_stay_in_unit_interval_and_input_untouched():
    rng = np.random.default_rng(1)
    base = rng.uniform(-0.5, 1.5, (32, 40)).astype(np.float32)   # out of range on purpose
    keep = base.copy()
    for amount in (1.0, 0.3, -0.4, -1.0):
        out = raise_shape(base, 0.2, 0.1, radius=0.6, amount=amount)
        assert out.min() >= 0.0 and out.max() <= 1.0
    np.testing.assert_array_equal(base, keep)
    saturated = raise_shape(_flat(1.0), 0.2, 0.1)
    np.testing.assert_array_equal(saturated, 1.0)


def test_lower():
    base = _flat(0.8)
    out = raise_shape(base, -0.4, -0.6, radius=0.2, amount=-1.0, symmetric=False)
    r, c = texel_at(base.shape, -0.4, -0.6)
    assert np.unravel_index(np.argmin(out), out.shape) == (r, c)
    assert out[r, c] < 0.05
    assert np.all(out <= base)
    assert np.count_nonzero(out < base) < base.size // 10
    assert raise_shape(_flat(0.0), 0.0, 0.0, amount=-1.0).max() == 0.0


def test_bump_weights():
    w = bump((16, 16), 0.0, 0.0, radius=0.5)
    assert w.dtype == np.float32 and 0.0 <= w.min() and w.max() <= 1.0
    np.testing.assert_allclose(w, w[::-1, ::-1].T, atol=1e-7)
    np.testing.assert_allclose(w, w.T, atol=1e-7)   # centred on the diagonal and anti-diagonal


@pytest.mark.parametrize("kwargs, match", [
    (dict(x=1.5, y=0.0), "x must"),
    (dict(x=0.0, y=float("nan")), "y must"),
    (dict(x=0.0, y=0.0, radius=0.0), "radius"),
    (dict(x=0.0, y=0.0, amount=2.0), "amount"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        raise_shape(_flat(), **kwargs)


def test_bad_maps():
    with pytest.raises(ValueError, match="2D"):
        raise_shape(np.zeros((4, 4, 3)), 0, 0)
    with pytest.raises(ValueError, match="non-finite"):
        raise_shape(np.full((4, 4), np.nan), 0, 0)
