"""Relief-map styles and mean-curvature cartoon (thesis 5.1)."""

import numpy as np
import pytest

from expressive_addon.core.toon import (
    RELIEF_PRESETS,
    XTOON_PRESETS,
    mean_curvature_cartoon,
    minimal,
    minimal_intensity,
    normalise_curvatures,
    pencil,
    relief_map_lookup,
    relief_map_preset,
    relief_uv,
    soft_quantise,
    xtoon,
    xtoon_preset,
)

BIG = 1e3       # a curvature that tanh maps to +-1


def test_normalise_curvatures():
    x, y = normalise_curvatures(np.array([0.0, 1.0, -2.0]), np.array([0.0, -1.0, -3.0]), 0.5)
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, np.tanh([0, 0.5, -1]), rtol=1e-6)
    np.testing.assert_allclose(y, np.tanh([0, -0.5, -1.5]), rtol=1e-6)
    assert np.all(np.abs(normalise_curvatures(1e6, -1e6, 1.0)) <= 1)
    with pytest.raises(ValueError, match="alpha"):
        normalise_curvatures(0, 0, 0.0)


def coords_map(R=8):
    """A map whose texel value encodes its (x, y) centre: 10 x + y."""
    c = -1 + (2 * np.arange(R) + 1) / R
    return (10 * c[None, :] + c[::-1, None]).astype(np.float32), c


def test_relief_lookup_layout():
    """Column j <-> x (larger curvature, left to right), row i <-> y (top = +1)."""
    m, c = coords_map()
    # texel centres are hit exactly: k = atanh(c)/alpha
    alpha = 2.0
    k = np.arctanh(c) / alpha
    for j in range(8):
        for i in range(j, 8):                       # x >= y half only
            x, y = c[j], c[7 - i]
            if x < y:
                continue
            r = relief_map_lookup(m, k[j], k[7 - i], alpha)
            np.testing.assert_allclose(r, 10 * x + y, atol=1e-5)
    # bilinear between centres, clamped beyond the outer centres
    mid = np.arctanh(0.5 * (c[3] + c[4])) / alpha
    np.testing.assert_allclose(relief_map_lookup(m, mid, -BIG, alpha), 10 * 0.5 * (c[3] + c[4]) + c[0], atol=1e-5)
    np.testing.assert_allclose(relief_map_lookup(m, BIG, -BIG, alpha), 10 * c[-1] + c[0], atol=1e-5)
    # UV of the lookup: Blender's (s, t) with t = 1 at the top row
    s, t = relief_uv(BIG, 0.0, alpha)
    np.testing.assert_allclose([s, t], [1.0, 0.5], atol=1e-6)


def test_relief_lookup_symmetric_by_sorting():
    rng = np.random.default_rng(0)
    m = rng.uniform(size=(16, 16)).astype(np.float32)       # not symmetric
    a, b = rng.normal(size=(2, 100))
    r1 = relief_map_lookup(m, a, b, 1.3)
    r2 = relief_map_lookup(m, b, a, 1.3)
    np.testing.assert_array_equal(r1, r2)
    assert r1.dtype == np.float32 and r1.shape == (100,)
    # only the x >= y half is read: changing the other half changes nothing
    m2 = m.copy()
    c = -1 + (2 * np.arange(16) + 1) / 16
    upper = c[None, :] < c[::-1, None] - 2 / 16 - 1e-9     # strictly above the diagonal band
    m2[upper] = 7.0
    np.testing.assert_array_equal(relief_map_lookup(m2, a, b, 1.3), r1)
    # unsorted lookups do read it
    assert np.any(relief_map_lookup(m2, np.minimum(a, b), np.maximum(a, b), 1.3, symmetric=False) == 7.0)


@pytest.mark.parametrize("name", RELIEF_PRESETS)
def test_relief_presets_range_and_symmetry(name):
    m = relief_map_preset(name, 64)
    assert m.shape == (64, 64) and m.dtype == np.float32
    assert m.min() >= 0 and m.max() <= 1
    np.testing.assert_allclose(m, m[::-1, ::-1].T, atol=1e-6)   # about the diagonal x = y
    if name != "convex" and name != "concave":
        np.testing.assert_allclose(m, m.T, atol=1e-6)            # convex <-> concave
    # smooth: neighbouring texels differ little
    assert np.abs(np.diff(m, axis=0)).max() < 0.25 and np.abs(np.diff(m, axis=1)).max() < 0.25


def test_relief_presets_select_the_right_shapes():
    look = {n: (lambda k1, k2, m=relief_map_preset(n): relief_map_lookup(m, k1, k2, 1.0))
            for n in RELIEF_PRESETS}
    flat, cap, cup, saddle, ridge = (0, 0), (BIG, BIG), (-BIG, -BIG), (BIG, -BIG), (BIG, 0)
    sel = look["all_but_flat_and_saddle"]
    assert sel(*flat) < 0.05 and sel(*saddle) < 0.05
    assert sel(*cap) > 0.95 and sel(*cup) > 0.95 and sel(*ridge) > 0.95
    assert look["convex"](*cap) > 0.95 and look["convex"](*cup) < 0.05 and look["convex"](*flat) < 0.05
    assert look["concave"](*cup) > 0.95 and look["concave"](*cap) < 0.05
    assert look["saddle"](*saddle) > 0.95 and look["saddle"](*cap) < 0.05 and look["saddle"](*flat) < 0.05
    assert look["flat"](*flat) > 0.95 and look["flat"](*cap) < 0.05 and look["flat"](*saddle) < 0.05
    np.testing.assert_allclose(relief_map_preset("concave"), relief_map_preset("convex").T)
    with pytest.raises(ValueError, match="preset"):
        relief_map_preset("nope")


def test_pencil():
    r = np.array([0.0, 0.25, 1.0], np.float32)
    np.testing.assert_array_equal(pencil(r), r)
    c = pencil(r, low=(0.1, 0.2, 0.3), high=(1.0, 1.0, 1.0))
    assert c.shape == (3, 3) and c.dtype == np.float32
    np.testing.assert_allclose(c[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(c[2], [1, 1, 1])


def test_minimal_flips():
    nl = np.linspace(-0.5, 1, 31)
    nlc = np.clip(nl, 0, 1)
    np.testing.assert_allclose(minimal_intensity(0.0, nl), nlc, atol=1e-7)
    np.testing.assert_allclose(minimal_intensity(1.0, nl), 1 - nlc, atol=1e-7)
    np.testing.assert_allclose(minimal_intensity(0.5, nl), 0.5, atol=1e-7)
    bw = minimal(0.0, nl)
    assert bw.dtype == np.float32 and set(np.unique(bw)) <= {0.0, 1.0}
    np.testing.assert_array_equal(bw, (nlc >= 0.5).astype(np.float32))
    np.testing.assert_array_equal(minimal(1.0, nl), (nlc <= 0.5).astype(np.float32))
    # a detail (r = 1) on a lit (white) region turns black, on a dark one white
    assert minimal(1.0, 0.9) == 0.0 and minimal(1.0, 0.1) == 1.0
    assert minimal(0.0, 0.9) == 1.0 and minimal(0.0, 0.1) == 0.0


def test_xtoon_lookup_orientation():
    H, W = 4, 5
    nl_c = (np.arange(W) + 0.5) / W
    r_c = 1 - (np.arange(H) + 0.5) / H
    tex = np.zeros((H, W, 2), np.float32)
    tex[..., 0] = nl_c[None, :]                 # channel 0 encodes n.l
    tex[..., 1] = r_c[:, None]                  # channel 1 encodes r (top row = high r)
    nl = np.array([nl_c[1], nl_c[3], 0.5 * (nl_c[2] + nl_c[3]), 0.0, 1.0])
    r = np.array([r_c[0], r_c[2], r_c[3], 0.5 * (r_c[1] + r_c[2]), 1.0])
    out = xtoon(tex, nl, r)
    assert out.shape == (5, 2) and out.dtype == np.float32
    np.testing.assert_allclose(out[:, 0], np.clip(nl, nl_c[0], nl_c[-1]), atol=1e-6)
    np.testing.assert_allclose(out[:, 1], np.clip(r, r_c[-1], r_c[0]), atol=1e-6)
    grey = xtoon(tex[..., 0], nl, r)
    assert grey.shape == (5,)


@pytest.mark.parametrize("name", XTOON_PRESETS)
def test_xtoon_presets(name):
    t = xtoon_preset(name)
    assert t.shape == (64, 256, 4) and t.dtype == np.float32
    assert t.min() >= 0 and t.max() <= 1
    # brighter with n.l, more contrast with r
    v = xtoon(t, np.array([0.05, 0.95, 0.05, 0.95]), np.array([1.0, 1.0, 0.0, 0.0]))
    assert v[1, 0] > v[0, 0] and v[3, 0] > v[2, 0]
    assert v[1, 0] - v[0, 0] > v[3, 0] - v[2, 0]
    if name == "hard":
        assert len(np.unique(t[0, :, 0])) == 3
    if name == "fade":
        assert v[0, 3] < 0.05 and v[2, 3] > 0.95


def test_mean_curvature_cartoon():
    L = np.full((3, 4), 0.5, np.float32)
    H = np.array([[-2.0, 0.0, 0.5, 3.0]] * 3)
    np.testing.assert_allclose(mean_curvature_cartoon(L, H, 1.0, 0.0), L)
    out = mean_curvature_cartoon(L, H, 1.0, 0.6)
    np.testing.assert_allclose(out, 0.5 * (1 + 0.6 * np.tanh(H)), rtol=1e-6)
    assert out.dtype == np.float32
    assert np.all(out[:, 1] == 0.5)                                   # flat unchanged
    assert np.all(out[:, 3] > 0.5) and np.all(out[:, 0] < 0.5)       # lam > 0: convex brighter
    dark = mean_curvature_cartoon(L, H, 1.0, -0.6)
    assert np.all(dark[:, 3] < 0.5) and np.all(dark[:, 0] > 0.5)
    colour = mean_curvature_cartoon(np.ones((2, 3)), np.array([1.0, -1.0])[:, None], 2.0, 1.0)
    assert colour.shape == (2, 3)
    with pytest.raises(ValueError, match="lam"):
        mean_curvature_cartoon(L, H, 1.0, 2.0)


def test_soft_quantise_tends_to_hard_quantisation():
    levels = 4
    dq = 1 / levels
    L = np.linspace(0, 1, 4001)
    hard = (np.floor(L / dq) + 0.5) * dq
    hard = np.where(L >= 1, 1 - dq / 2, hard)
    boundary = np.abs(L / dq - np.round(L / dq)) * dq
    away = boundary > 0.01
    errs = []
    for phi in (10, 50, 200, 1000, 10000):
        q = soft_quantise(L, levels, phi)
        assert q.dtype == np.float32
        errs.append(np.abs(q - hard)[away].max())
    assert errs[0] > 0.01 and all(b < a or b < 1e-6 for a, b in zip(errs, errs[1:]))
    assert errs[-1] < 1e-6
    # with a moderate phi it is continuous across the boundaries
    q = soft_quantise(L, levels, 40)
    near = np.abs(L - 0.5) < 0.02
    assert np.abs(np.diff(q[near])).max() < 0.01
    # phi = 0 snaps to the nearest boundary
    np.testing.assert_allclose(soft_quantise(np.array([0.1, 0.2, 0.4]), levels, 0), [0, 0.25, 0.5])
    with pytest.raises(ValueError, match="levels"):
        soft_quantise(L, 0, 10)
