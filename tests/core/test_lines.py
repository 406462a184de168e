"""Generalised lines (thesis chapter 7): profiles of synthetic height fields
with known ridges. Grids are in pixels, x = column, y up = -row."""

import numpy as np
import pytest

from expressive_addon.core import lines
from expressive_addon.core.lines import Profiles, extract_profiles, features, singularity

S = 4.0          # pixels per unit of the thesis fig. 7.2 field
N = 161
C = (N - 1) / 2


def wavy(n=N, s=S, shift=(0.0, 0.0)):
    """h(x) = cos(|x|) / (1 + 0.2 |x|) (fig. 7.2), |x| in units of s pixels,
    with the radial unit direction."""
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x = col - C - shift[0]
    y = C - row - shift[1]
    r = np.hypot(x, y)
    h = np.cos(r / s) / (1 + 0.2 * r / s)
    d = np.stack((x, y), -1) / np.maximum(r, 1e-9)[..., None]
    return h.astype(np.float32), d.astype(np.float32), r


def exact_maxima(count=3, s=S):
    """Radii (pixels) of the maxima of cos(r)/(1 + 0.2 r), r > 0, by dense
    search then Newton on h'(r) = 0."""
    f = lambda r: np.cos(r) / (1 + 0.2 * r)
    out = []
    for n in range(1, count + 1):
        g = np.linspace(2 * np.pi * n - 1, 2 * np.pi * n + 1, 20001)
        out.append(g[np.argmax(f(g))] * s)
    return np.array(out)


def skeleton_radius(p):
    sc, sr = lines.skeleton_points(p)
    return np.hypot(sc - C, C - sr)


def test_wavy_skeletons_on_analytic_rings():
    h, d, r = wavy()
    p = extract_profiles(h, d)
    assert isinstance(p, Profiles)
    for f in ("offset", "height", "curvature", "step"):
        assert getattr(p, f).dtype == np.float32 and getattr(p, f).shape == h.shape
    assert p.valid.dtype == bool
    rings = exact_maxima()
    assert abs(rings[0] - 2 * np.pi * S) < 1.0          # near 2 pi n, not exactly
    m = p.valid & (r > 8) & (r < 78)
    assert m.sum() > 2000
    srad = skeleton_radius(p)[m]
    err = np.min(np.abs(srad[:, None] - rings[None]), axis=1)
    assert err.max() < 1.0
    # Pixels within 3 px of a ring all find it.
    for R in rings:
        near = (np.abs(r - R) < 3) & (r < 78)
        assert p.valid[near].all()


def test_wavy_heights_fall_ring_by_ring_and_curvature_negative():
    h, d, r = wavy()
    p = extract_profiles(h, d)
    srad = skeleton_radius(p)
    means = []
    for R in exact_maxima():
        m = p.valid & (np.abs(srad - R) < 1) & (r < 78)
        assert m.any()
        assert np.all(p.curvature[m] < 0)
        analytic = np.cos(R / S) / (1 + 0.2 * R / S)
        assert abs(np.median(p.height[m]) - analytic) < 0.05
        means.append(p.height[m].mean())
    assert means[0] > means[1] > means[2]
    # offset: pixel + offset * direction is the skeleton; |offset| within range
    assert np.all(np.abs(p.offset[p.valid]) <= 4 * p.step[p.valid] + 1e-5)


def test_ramp_and_plane_have_no_maxima():
    row, col = np.mgrid[0:40, 0:50].astype(np.float32)
    d = np.zeros((40, 50, 2), np.float32)
    d[..., 0] = 1
    for h in (0.3 * col, np.full((40, 50), 2.0, np.float32), -0.01 * col + 5):
        p = extract_profiles(h, d)
        assert not p.valid.any()
        assert np.all(p.offset == 0) and np.all(p.height == 0)


def test_minima_are_not_skeletons():
    row, col = np.mgrid[0:30, 0:64].astype(np.float32)
    h = np.cos(2 * np.pi * (col - 8) / 16)          # maxima at 8, 24, 40; minima at 16, 32
    d = np.zeros((30, 64, 2), np.float32)
    d[..., 0] = 1
    p = extract_profiles(h, d)
    sk = col + p.offset
    v = p.valid & (col > 4) & (col < 60)
    assert np.all(np.min(np.abs(sk[v][:, None] - np.array([8, 24, 40, 56])[None]), 1) < 0.5)


def test_singular_band_stops_sampling():
    row, col = np.mgrid[0:20, 0:48].astype(np.float32)
    h = np.cos(2 * np.pi * (col - 8) / 16)          # ridge at column 8
    d = np.zeros((20, 48, 2), np.float32)
    d[..., 0] = 1
    free = extract_profiles(h, d)
    # Without the band, columns 11 and 12 reach the ridge at 8.
    assert free.valid[:, 11:13].all()
    assert np.allclose((col + free.offset)[:, 11:13], 8, atol=0.5)
    gamma = np.zeros((20, 48), np.float32)
    gamma[:, 10] = 1.0
    gamma[:, 9] = 0.5          # accumulated > Gamma_max = 1 within the band
    p = extract_profiles(h, d, gamma)
    sk = col + p.offset
    right = p.valid & (col >= 11)
    left = p.valid & (col <= 8)
    assert np.all(sk[right] > 9)           # never jumps across the band
    assert np.all(sk[left] < 10)
    assert np.all(p.step[:, 11] < 1)       # the step shrank
    assert np.allclose(p.step[:, 30], 1)   # far from it, unit step


def test_direction_sign_does_not_move_skeleton():
    h, d, r = wavy()
    a = extract_profiles(h, d)
    b = extract_profiles(h, -d)
    assert np.array_equal(a.valid, b.valid)
    sa, sb = lines.skeleton_points(a), lines.skeleton_points(b)
    v = a.valid
    assert np.allclose(sa[0][v], sb[0][v], atol=1e-3)
    assert np.allclose(sa[1][v], sb[1][v], atol=1e-3)


def test_bad_inputs():
    h, d, r = wavy(33)
    with pytest.raises(ValueError, match="height"):
        extract_profiles(h[..., None], d)
    with pytest.raises(ValueError, match="direction"):
        extract_profiles(h, d[:-1])
    with pytest.raises(ValueError, match="singularity"):
        extract_profiles(h, d, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="samples"):
        extract_profiles(h, d, samples=0)
    h2 = h.copy()
    h2[5, 5] = np.nan
    d2 = d.copy()
    d2[20, 20] = np.nan
    p = extract_profiles(h2, d2)
    assert not p.valid[5, 5] and not p.valid[20, 20]
    assert all(np.all(np.isfinite(getattr(p, f))) for f in ("offset", "height", "curvature"))
    with pytest.raises(ValueError, match="kind"):
        features("bogus", depth=h)
    with pytest.raises(ValueError, match="depth"):
        features("contour")


def test_singularity_field():
    th = np.zeros((10, 12, 2), np.float32)
    th[..., 0] = 1
    g = singularity(th)
    assert g.dtype == np.float32 and np.allclose(g, 0)
    th[:, 6:] = (0, 1)           # theta turns by 90 degrees at column 6
    g = singularity(th)
    assert np.allclose(g[:, 5], 3 / 8) and np.allclose(g[:, 6], 3 / 8)
    assert np.allclose(g[:, :4], 0)
    assert np.allclose(singularity(np.zeros((4, 4, 2))), 1)   # undefined theta
    depth = np.full((10, 12), 5.0)
    depth[:, :3] = np.inf
    g = singularity(th, depth=depth)
    assert np.all(g[:, :4] == 1)
    assert np.allclose(singularity(th, depth=depth, video=True), singularity(th))


def test_contour_feature_and_profile_on_a_step():
    depth = np.full((40, 40), 10.0)
    depth[:, 20:] = np.inf           # background on the right
    h, th = features("contour", depth=depth)
    assert h.dtype == np.float32 and th.shape == (40, 40, 2)
    assert h[:, 19:21].min() > 0.4      # Sobel / 8 of a step of 1 (far plane)
    assert np.allclose(th[:, 19:21, 0], 1)      # depth grows toward +x
    p = extract_profiles(h, th)
    v = p.valid[:, 17:23]
    assert v.any()
    col = np.arange(40)[None, 17:23] + p.offset[:, 17:23]
    assert np.all(np.abs(col[v] - 19.5) <= 1)


def test_luminance_edges_and_diffusion():
    lum = np.zeros((30, 30, 3), np.float32)
    lum[:, 15:] = 1
    h, th = features("luminance_edge", luminance=lum)
    assert h[:, 14:16].min() > 0.4 and np.allclose(h[:, :12], 0)
    h2, th2 = features("luminance_edge", luminance=lum, iterations=10)
    assert h2[:, 14:16].max() < h[:, 14:16].max()       # smoothed, wider
    assert h2[:, 12].min() > 0


def test_surface_edge_ridge_valley_inflection_from_descriptor():
    from expressive_addon.core import descriptor
    n = 64
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x = col - 32
    # z = A cos(2 pi x / P): ridges at x = 0, valleys at x = +-P/2
    A, P = 3.0, 32.0
    zx = -A * 2 * np.pi / P * np.sin(2 * np.pi * x / P)
    nrm = np.stack((-zx, np.zeros_like(zx), np.ones_like(zx)), -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    depth = 100 - A * np.cos(2 * np.pi * x / P)
    desc = descriptor.compute(nrm, depth)
    h, th = features("ridge", descriptor=desc)
    p = extract_profiles(h, th)
    sk = col + p.offset * th[..., 0]
    v = p.valid & (np.abs(x) < 5) & (row > 3) & (row < n - 4)
    assert v.sum() > 100
    assert np.all(np.abs(sk[v] - 32) < 1)
    h, th = features("valley", descriptor=desc)
    p = extract_profiles(h, th)
    sk = col + p.offset * th[..., 0]
    v = p.valid & (np.abs(x - 16) < 4) & (row > 3) & (row < n - 4)
    assert v.sum() > 50 and np.all(np.abs(sk[v] - 48) < 1)
    h, th = features("surface_edge", normal=nrm, depth=depth)
    assert h.max() > 0.5 and np.allclose(th[..., 1], 0)
    h, th = features("inflection", descriptor=desc)
    assert h.shape == (n, n) and np.all(np.isfinite(h))


def test_bands_and_threads_do_not_change_results(monkeypatch):
    """Profiles and singularities are computed band by band of rows, on
    threads: any banding and any thread count give the same bits."""
    h, d, r = wavy(97)
    gamma = singularity(d)
    gamma[40:44, 10:60] = 0.7
    h[5, 7] = np.nan
    ref = extract_profiles(h, d, gamma, workers=1)
    gref = singularity(d, workers=1)
    for band_pixels, workers in ((97, 3), (97 * 5, 2), (1 << 20, 4)):
        monkeypatch.setattr(lines, "_BAND_PIXELS", band_pixels)
        p = extract_profiles(h, d, gamma, workers=workers)
        for f in ("offset", "height", "curvature", "step", "direction", "valid"):
            assert np.array_equal(getattr(p, f), getattr(ref, f)), f
        assert np.array_equal(singularity(d, workers=workers), gref)
    again = extract_profiles(h, d, gamma, workers=1)
    assert all(np.array_equal(getattr(again, f), getattr(ref, f))
               for f in ("offset", "height", "curvature", "step", "direction", "valid"))


def test_samples_must_determine_a_cubic():
    h, d, r = wavy(33)
    with pytest.raises(ValueError, match="samples"):
        extract_profiles(h, d, samples=1)
    with pytest.raises(ValueError, match="workers"):
        extract_profiles(h, d, workers=0)
    p = extract_profiles(h, d, samples=2)
    assert p.valid.any()
