"""Line quality measures (core/line_metrics.py) on synthetic images with known answers."""

import math

import numpy as np
import pytest

from expressive_addon.core import line_metrics as lm

H, W = 96, 128
CY, CX = 47.3, 63.6      # off-grid centre: the boundary crosses pixels at every offset


def supersampled(inside, n=8, shape=(H, W)):
    """Exact-ish pixel coverage (box filter) of the region ``inside(y, x)``
    (pixel (r, c) spans [r, r+1) x [c, c+1)), n x n samples per pixel."""
    h, w = shape
    s = (np.arange(n) + 0.5) / n
    y = (np.arange(h)[:, None] + s[None, :]).reshape(-1)
    x = (np.arange(w)[:, None] + s[None, :]).reshape(-1)
    Y, X = np.meshgrid(y, x, indexing="ij")
    cov = inside(Y, X).astype(np.float64)
    return cov.reshape(h, n, w, n).mean(axis=(1, 3)).astype(np.float32)


def ring(r0, r1):
    return lambda y, x: (np.hypot(y - CY, x - CX) >= r0) & (np.hypot(y - CY, x - CX) < r1)


def disk_depth(radius=30.0, depth=5.0, background=np.inf):
    rr, cc = np.mgrid[0:H, 0:W] + 0.5
    d = np.full((H, W), background, np.float32)
    d[np.hypot(rr - CY, cc - CX) < radius] = depth
    return d


# --------------------------------------------------------------------------
# fragments


def test_three_isolated_dots_are_three_fragments():
    a = np.zeros((H, W), np.float32)
    a[10, 10] = a[50, 70] = 1.0
    a[80:82, 100:102] = 0.9            # a 2x2 dot is one fragment
    f = lm.fragments(a)
    assert (f.count, f.components, f.line_pixels) == (3, 3, 6)
    assert f.per_100k == pytest.approx(3e5 / (H * W))
    assert lm.fragments_per_100k(a) == pytest.approx(f.per_100k)


def test_long_lines_are_not_fragments_and_the_size_limit_is_12_pixels():
    a = np.zeros((H, W), np.float32)
    a[20, 5:100] = 1.0                      # a long line
    a[40, 5:16] = 1.0                       # 11 pixels: a fragment
    a[60, 5:17] = 1.0                       # 12 pixels: not a fragment
    for k in range(30):                     # a diagonal line: 8-connected, one component
        a[65 + k, 40 + k] = 1.0
    a[5, 120] = 0.5                         # alpha 0.5 is not a line pixel (> 0.5 is)
    f = lm.fragments(a)
    assert f.components == 4
    assert f.count == 1
    assert sorted(f.sizes.tolist()) == [11, 12, 30, 95]


def test_fragments_take_rgba_and_empty_images():
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[30, 30, 3] = 1.0
    assert lm.fragments(rgba).count == 1
    f = lm.fragments(np.zeros((H, W)))
    assert (f.count, f.components) == (0, 0)
    with pytest.raises(ValueError):
        lm.fragments(np.zeros((3, 4, 5, 6)))


# --------------------------------------------------------------------------
# anti-aliasing share


def test_anti_aliased_ring_has_a_high_share_binary_none():
    aa = supersampled(ring(20.0, 23.0))
    assert 0.2 < aa.max() <= 1.0 and aa.min() == 0.0
    share = lm.aa_share(aa)
    assert share > 0.5
    binary = (aa > 0.5).astype(np.float32)
    assert lm.aa_share(binary) == 0.0
    # the binary ring's edge pixels are its boundary on both sides
    e = lm.edge_pixels(binary)
    assert e.sum() > 2 * 2 * math.pi * 20


def test_box_filtered_rings_are_about_six_tenths_at_any_width():
    """Exact coverage (box filter) leaves an edge pixel outside (0.1, 0.9)
    where the boundary runs near a pixel edge, and where a diagonal pair
    straddles the edge with a larger jump: about 0.6 (measured 0.61-0.64),
    whatever the ring's width; any binary line gives 0."""
    for r0, r1 in ((15.0, 30.0), (20.0, 21.5), (10.0, 40.0)):
        assert 0.55 < lm.aa_share(supersampled(ring(r0, r1), n=16)) < 0.75


def test_gaussian_pencil_line_is_anti_aliased():
    rr, cc = np.mgrid[0:H, 0:W].astype(np.float64)
    dist = np.abs(np.hypot(rr + 0.5 - CY, cc + 0.5 - CX) - 25.0)
    pencil = np.exp(-0.5 * (dist / 1.0) ** 2).astype(np.float32)
    assert lm.aa_share(pencil) > 0.7


def test_edge_pixels_are_never_interior_or_background():
    a = np.zeros((H, W), np.float32)
    a[20:60, 30:90] = 1.0
    e = lm.edge_pixels(a)
    # the square's inner boundary (ties go to the inside pixel)
    inner = np.zeros_like(e)
    inner[20:60, 30:90] = True
    inner[21:59, 31:89] = False
    assert np.array_equal(e, inner)
    # a soft rim outside: the rim pixel nearer 0.5 carries the edge
    a[19, 30:90] = 0.4
    e = lm.edge_pixels(a)
    assert e[19, 40] and not e[20, 40]
    assert np.isnan(lm.aa_share(np.zeros((H, W))))


# --------------------------------------------------------------------------
# silhouette coverage


def outline_ring_alpha(depth):
    return lm.outline(depth).astype(np.float32)


def test_full_outline_covers_one_half_covers_half():
    d = disk_depth()
    ol = lm.outline(d)
    # the outline is the disk's boundary: object pixels next to background
    assert 2 * math.pi * 30 * 0.9 < ol.sum() < 2 * math.pi * 30 * 1.6
    assert np.isfinite(d[ol]).all()
    line = ol.astype(np.float32)
    assert lm.silhouette_coverage(line, d) == 1.0
    left = line.copy()
    left[:, int(CX):] = 0
    assert lm.silhouette_coverage(left, d) == pytest.approx(0.5, abs=0.05)
    assert lm.silhouette_coverage(np.zeros((H, W)), d) == 0.0


def test_coverage_counts_lines_within_two_pixels():
    d = disk_depth()
    rr, cc = np.mgrid[0:H, 0:W] + 0.5
    r = np.hypot(rr - CY, cc - CX)
    # a 1-pixel ring just outside the silhouette still covers it; 5 px out does not
    near = ((r >= 30.0) & (r < 31.0)).astype(np.float32)
    far = ((r >= 35.0) & (r < 36.0)).astype(np.float32)
    assert lm.silhouette_coverage(near, d) > 0.95
    assert lm.silhouette_coverage(far, d) == 0.0


def test_outline_includes_depth_steps_over_two_percent_only():
    d = np.full((H, W), 10.0, np.float32)      # a wall filling the frame: no silhouette
    assert not lm.outline(d).any()
    assert np.isnan(lm.silhouette_coverage(np.ones((H, W)), d))
    d[30:60, 40:80] = 9.0                       # a box 10 % nearer: its rim is an outline
    ol = lm.outline(d)
    assert ol[30, 50] and ol[45, 40] and not ol[45, 60] and not ol[29, 50]
    d2 = np.full((H, W), 10.0, np.float32)
    d2[30:60, 40:80] = 9.9                      # a 1 % step is not
    assert not lm.outline(d2).any()
    d3 = d2.copy()
    d3[:, :10] = np.inf                         # background (inf, 0, NaN) is excluded
    d3[:, 10:12] = 0.0
    d3[0, 20] = np.nan
    ol3 = lm.outline(d3)
    assert ol3[:, 12].all() and not ol3[:, :12].any()
    assert ol3[1, 20] and ol3[0, 21] and not ol3[0, 20]


def test_dilate_disk_is_a_disk():
    m = np.zeros((11, 11), bool)
    m[5, 5] = True
    d = lm.dilate_disk(m, 2.0)
    assert d.sum() == 13          # offsets with dr^2 + dc^2 <= 4
    assert d[5, 3] and d[4, 4] and not d[3, 3]


# --------------------------------------------------------------------------
# warping and flicker


def test_backward_warp_is_exact_on_translations():
    rng = np.random.default_rng(0)
    img = rng.random((40, 50)).astype(np.float32)
    out = lm.backward_warp(img, -3.0, 2.0)
    assert np.array_equal(out[:-2, 3:], img[2:, :-3])
    rows, cols = np.mgrid[0:40, 0:50].astype(np.float32)
    ramp = 0.3 * rows + 0.7 * cols
    out = lm.backward_warp(ramp, 0.25, -0.5)
    assert np.allclose(out[1:, :-1], (0.3 * (rows - 0.5) + 0.7 * (cols + 0.25))[1:, :-1], atol=1e-5)
    # Zero vectors leave the image as it is (channels too).
    rgba = rng.random((8, 9, 4)).astype(np.float32)
    assert np.array_equal(lm.warp_previous(rgba, np.zeros((8, 9, 4))), rgba)


def moving_square(n_frames=4, step=(2, -3)):
    """A square outline moving ``step`` (rows, cols) per frame under a camera
    pan (everything moves alike, so no pixel is disoccluded), with the Vector
    pass Blender would give (X = pos(t-1) - pos(t) in columns, Y up)."""
    alphas, vectors = [], []
    for t in range(n_frames):
        r0, c0 = 20 + step[0] * t, 60 + step[1] * t
        a = np.zeros((H, W), np.float32)
        a[r0:r0 + 20, c0:c0 + 20] = 1.0
        a[r0 + 2:r0 + 18, c0 + 2:c0 + 18] = 0.0
        v = np.zeros((H, W, 4), np.float32)
        v[..., 0] = -step[1]        # X: columns back to t-1
        v[..., 1] = step[0]         # Y is up: rows back to t-1 are -Y
        alphas.append(a)
        vectors.append(v)
    return alphas, vectors


def test_flicker_is_zero_for_lines_that_follow_the_motion():
    alphas, vectors = moving_square()
    assert lm.flicker(alphas, vectors) == pytest.approx(0.0, abs=1e-6)
    # without the vectors the same lines do not overlap where they moved
    still = [np.zeros((H, W, 4), np.float32)] * len(alphas)
    assert lm.flicker(alphas, still) > 0.5
    # lines that blink on and off every other frame flicker
    blink = [a if t % 2 == 0 else 0.5 * a for t, a in enumerate(alphas)]
    assert lm.flicker(blink, vectors) == pytest.approx(0.5 / 1.5, abs=1e-6)
    # inside the moving region only: the same
    assert lm.flicker(alphas, vectors, region=lm.moving_region) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError):
        lm.flicker(alphas[:1], vectors[:1])


def test_residual_and_chamfer():
    a = np.zeros((20, 20), np.float32)
    a[:, 5] = 1
    b = np.roll(a, 1, axis=1)
    assert lm.residual(a, a) == 0 and lm.residual(a, b) == 1
    assert lm.residual(a, 0.5 * a) == pytest.approx(0.5 / 1.5)
    assert lm.chamfer(a, a) == 0 and lm.chamfer(a, b) == pytest.approx(1.0)
    wide = a + np.roll(a, 1, axis=1)
    assert lm.chamfer(wide, np.roll(wide, 1, axis=1)) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        lm.residual(np.zeros((3, 3)), np.zeros((3, 3)))
