"""Implicit brushes (thesis chapter 8) on the profiles of synthetic fields."""

import numpy as np
import pytest

from expressive_addon.core import brushes, lines
from expressive_addon.core.brushes import band_coverage, composite, render, splat, tone_map, value_noise, weights
from expressive_addon.core.lines import Profiles, extract_profiles

S = 4.0
N = 161
C = (N - 1) / 2


def wavy(n=N, shift=(0, 0)):
    row, col = np.mgrid[0:n, 0:n].astype(np.float64)
    x = col - C - shift[0]
    y = C - row - shift[1]
    r = np.hypot(x, y)
    h = np.cos(r / S) / (1 + 0.2 * r / S)
    d = np.stack((x, y), -1) / np.maximum(r, 1e-9)[..., None]
    anchor = np.stack((x, y), -1)           # object-space position of the surface
    return h.astype(np.float32), d.astype(np.float32), anchor, r


def runs(mask_1d):
    """Lengths of the runs of True."""
    m = np.concatenate(([0], mask_1d.astype(int), [0]))
    d = np.diff(m)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


def single_pixel_profile(n, direction):
    z = np.zeros((n, n), np.float32)
    valid = np.zeros((n, n), bool)
    valid[n // 2, n // 2] = True
    dirs = np.zeros((n, n, 2), np.float32)
    dirs[n // 2, n // 2] = direction
    return Profiles(offset=z.copy(), height=np.where(valid, 1, 0).astype(np.float32),
                    curvature=np.where(valid, -1, 0).astype(np.float32),
                    step=np.ones((n, n), np.float32), direction=dirs, valid=valid)


def assert_thin_lines_on_the_rings(a, r, tol):
    """``a`` > 0 draws the three rings of :func:`wavy`: three crossings at most
    2 px wide along each ray (diagonally too: a ray may pass between staircase
    steps), every line pixel within ``tol`` px of a ring."""
    for ray in (a[int(C), int(C) + 8:], a[int(C) + 8:, int(C)], a[int(C), :int(C) - 8]):
        widths = runs(ray > 0)
        assert len(widths) == 3 and widths.max() <= 2
    assert runs(np.diagonal(a)[int(C) + 8:] > 0).max() <= 2
    rings = np.array([24.78, 50.04, 75.23])
    on = (a > 0) & (r > 8) & (r < 88)
    assert np.min(np.abs(r[on][:, None] - rings[None]), 1).max() < tol


def test_ink_is_crisp_and_thin():
    h, d, _, r = wavy()
    p = extract_profiles(h, d)
    out = render(p, "ink", size=1.0)
    assert out.dtype == np.float32 and out.shape == (N, N, 4)
    # Anti-aliased: the lines' cores are opaque, their edges partial.
    a = out[..., 3]
    assert a.max() > 0.95 * band_coverage(0.0, 1.0)     # a 1 px line seen through the filter
    assert ((a > 0.1) & (a < 0.9)).sum() > 0.3 * (a > 0.1).sum()
    assert np.allclose(out[..., :3], 0)                  # black ink
    assert_thin_lines_on_the_rings((a > 0.5).astype(np.float32), r, tol=1.0)


def test_ink_point_sampled_is_binary_and_thin():
    h, d, _, r = wavy()
    p = extract_profiles(h, d)
    out = render(p, "ink", size=1.0, antialias=False)
    assert out.dtype == np.float32 and out.shape == (N, N, 4)
    a = out[..., 3]
    assert set(np.unique(a).tolist()) <= {0.0, 1.0}
    assert np.allclose(out[..., :3], 0)                  # black ink
    assert_thin_lines_on_the_rings(a, r, tol=1.5)


def test_pencil_fades_with_profile_height():
    h, d, _, r = wavy()
    p = extract_profiles(h, d)
    out = render(p, "pencil", size=1.0, height_scale=1.0, pencil_sigma=0.7)
    a = out[..., 3]
    peaks = [a[(np.abs(r - R) < 1.5)].max() for R in (24.78, 50.04, 75.23)]
    assert peaks[0] > peaks[1] > peaks[2] > 0
    assert set(np.unique(a).tolist()) - {0.0, 1.0}          # not binary


def test_airbrush_spreads_around_smooth_details():
    z = np.zeros((1, 2), np.float32)
    p = Profiles(offset=np.full((1, 2), 2, np.float32), height=np.ones((1, 2), np.float32),
                 curvature=np.array([[-1.0, -0.05]], np.float32), step=np.ones((1, 2), np.float32),
                 direction=np.zeros((1, 2, 2), np.float32), valid=np.ones((1, 2), bool))
    w = weights(p, "airbrush")
    assert w[0, 1] > w[0, 0] > 0
    flat = Profiles(**{**p.__dict__, "curvature": np.full((1, 2), -1e-6, np.float32)})
    assert np.all(weights(flat, "airbrush") == 0)            # nearly flat: skipped
    w = weights(p, "custom", lam=0.5, sigma=lambda q: np.full(q.offset.shape, 2.0))
    assert np.allclose(w, 0.5 * np.exp(-0.5))


@pytest.mark.parametrize("angle", [0.0, 30.0, 55.0])
def test_square_footprint_follows_the_skeleton(angle):
    n = 31
    a = np.radians(angle)
    theta = (np.cos(a), np.sin(a))
    p = single_pixel_profile(n, theta)
    out = render(p, "ink", footprint="square", size=11.0)
    row, col = np.mgrid[0:n, 0:n]
    ox, oy = col - n // 2, n // 2 - row
    u = ox * -theta[1] + oy * theta[0]           # along the skeleton
    v = ox * theta[0] + oy * theta[1]            # across it
    expected = (np.abs(u) <= 5.5) & (np.abs(v) <= 5.5)
    assert np.array_equal(out[..., 3] > 0, expected)


def test_image_footprint_orientation():
    n = 31
    fp = np.zeros((8, 8), np.float32)
    fp[:4] = 1                                   # the v > 0 half (row 0 = top = +v)
    theta = (0.0, 1.0)                           # profile direction up: skeleton horizontal
    out = render(single_pixel_profile(n, theta), "ink", footprint=fp, size=12.0)
    a = out[..., 3]
    assert a[: n // 2].sum() > 10 and a[n // 2 + 2:].sum() == 0
    theta = (1.0, 0.0)                           # +v now points right
    a = render(single_pixel_profile(n, theta), "ink", footprint=fp, size=12.0)[..., 3]
    assert a[:, n // 2 + 1:].sum() > 10 and a[:, : n // 2 - 1].sum() == 0
    proc = render(single_pixel_profile(n, theta), "ink", size=12.0,
                  footprint=lambda u, v: np.clip(1 - 2 * np.hypot(u, v), 0, 1))[..., 3]
    assert proc[n // 2, n // 2] == 1 and 0 < proc[n // 2, n // 2 + 3] < 1


def test_scale_with_height():
    n = 41
    p = single_pixel_profile(n, (1.0, 0.0))
    big = render(p, "ink", size=20.0, scale_with_height=1.0)[..., 3]
    p.height[n // 2, n // 2] = 0.25
    small = render(p, "ink", size=20.0, scale_with_height=1.0)[..., 3]
    assert (big > 0).sum() > 8 * (small > 0).sum()


def test_tone_map_keeps_ratios_and_range():
    rng = np.random.default_rng(1)
    I = rng.uniform(0, 5, (20, 20, 4)).astype(np.float32)
    T = tone_map(I)
    assert T.dtype == np.float32 and T.min() >= 0 and T.max() <= 1 + 1e-6
    ratio = I / I[..., 3:4]
    assert np.allclose(T / T[..., 3:4], ratio, rtol=1e-5)
    assert np.allclose(T.max(axis=2), 1)                       # all over 1 here
    small = rng.uniform(0, 1, (5, 5, 4)).astype(np.float32)
    assert np.allclose(tone_map(small), small)
    with pytest.raises(ValueError):
        tone_map(I[..., :3])


def test_colour_sources():
    h, d, _, r = wavy(81)
    p = extract_profiles(h, d)
    img = np.empty((81, 81, 3), np.float32)
    img[:] = (0.2, 0.4, 0.8)
    out = render(p, "ink", size=2.0, color_image=img)
    m = out[..., 3] > 0
    assert m.any() and np.allclose(out[m, :3] / out[m, 3:4], (0.2, 0.4, 0.8), atol=1e-5)
    out = render(p, "ink", size=1.0, ramp=[(1, 0, 0), (0, 0, 1)])
    m = out[..., 3] > 0
    inner = m & (r < 35)
    outer = m & (r > 45)
    assert out[inner, 2].mean() > out[outer, 2].mean()           # higher = bluer


def test_noise_is_anchored_to_the_surface_no_shower_door():
    h, d, anchor, _ = wavy(121)
    dx, dy = 3, -2                     # shift in pixels: +x right, +y up
    h2, d2, anchor2, _ = wavy(121, shift=(dx, dy))
    args = dict(size=3.0, interruptions=1.0, paper=0.6, noise_scale=6.0)
    a = render(extract_profiles(h, d), "pencil", anchor=anchor, **args)
    b = render(extract_profiles(h2, d2), "pencil", anchor=anchor2, **args)
    # b(row, col) = a(row + dy, col - dx)
    sa = a[20:100, 20:100]
    sb = b[20 - dy:100 - dy, 20 + dx:100 + dx]
    assert np.abs(sa).max() > 0.2
    assert np.allclose(sa, sb, atol=1e-5)
    # The noise really modulates the lines.
    plain = render(extract_profiles(h, d), "pencil", size=3.0)
    assert np.abs(plain - a).max() > 0.1
    # Without the anchor a paper texture sits on the screen and does not follow.
    a0 = render(extract_profiles(h, d), "pencil", size=3.0, paper=0.6, noise_scale=6.0)
    b0 = render(extract_profiles(h2, d2), "pencil", size=3.0, paper=0.6, noise_scale=6.0)
    assert not np.allclose(a0[20:100, 20:100], b0[20 - dy:100 - dy, 20 + dx:100 + dx], atol=1e-3)


def test_value_noise():
    x = np.random.default_rng(0).uniform(-50, 50, (1000, 3))
    v = value_noise(x)
    assert v.dtype == np.float32 and v.min() >= 0 and v.max() <= 1 and v.std() > 0.05
    assert np.array_equal(v, value_noise(x))
    assert not np.array_equal(v, value_noise(x, seed=3))
    near = value_noise(x + 1e-4)
    assert np.abs(near - v).max() < 1e-2                         # continuous
    assert value_noise(np.array([[np.nan, 0.0]]))[0] == 0.5
    with pytest.raises(ValueError):
        value_noise(np.zeros((3, 4)))


def test_composite_order():
    H, W = 4, 5
    red = np.zeros((H, W, 4), np.float32)
    red[..., 0] = red[..., 3] = 1
    half_blue = np.zeros((H, W, 4), np.float32)
    half_blue[..., 2] = half_blue[..., 3] = 0.5
    out = composite([red, half_blue], (1, 1, 1))
    assert np.allclose(out, (0.5, 0, 0.5))
    out = composite([half_blue, red], np.zeros((H, W, 3)))
    assert np.allclose(out, (1, 0, 0))
    with pytest.raises(ValueError):
        composite([red, half_blue[:2]])
    with pytest.raises(ValueError):
        composite([])


def test_bad_inputs():
    n = 21
    p = single_pixel_profile(n, (1.0, 0.0))
    with pytest.raises(ValueError, match="larger than"):
        render(p, "ink", size=50.0)
    with pytest.raises(ValueError, match="mode"):
        render(p, "felt")
    with pytest.raises(ValueError, match="footprint"):
        render(p, "ink", footprint="star")
    with pytest.raises(ValueError, match="footprint"):
        render(p, "ink", footprint=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="anchor"):
        render(p, "ink", anchor=np.zeros((n, n)), interruptions=0.5)
    with pytest.raises(ValueError, match="direction"):
        splat(np.ones((n, n)), (0, 0, 0), np.zeros((n, 3, 2)), 3.0)
    with pytest.raises(ValueError, match="color"):
        render(p, "ink", color=(1, 0))
    with pytest.raises(ValueError, match="custom"):
        weights(p, "custom")
    with pytest.raises(ValueError, match="paper"):
        render(p, "ink", paper=2)
    # NaN in the profiles: masked, not propagated.
    q = Profiles(**{k: np.array(v) for k, v in p.__dict__.items()})
    q.offset[n // 2, n // 2] = np.nan
    q.valid[0, 0] = True
    q.height[0, 0] = np.nan
    out = render(q, "pencil", size=3.0)
    assert np.all(np.isfinite(out)) and out[..., 3].max() == 0


# ---------------------------------------------------------------------------
# fast splatting paths, colour jitter, wobble, procedural footprints (8.1, 8.3)


@pytest.mark.parametrize("scale_with_height", [None, 0.8])
@pytest.mark.parametrize("size", [1.0, 4.0, 5.0, 10.0])
def test_disk_fast_path_matches_the_evaluated_footprint(size, scale_with_height):
    """'disk' is splatted without evaluating the footprint away from its rim;
    the same disk as a callable is evaluated everywhere: same bits."""
    h, d, _, r = wavy(81)
    p = extract_profiles(h, d)
    kw = dict(size=size, scale_with_height=scale_with_height, color=(0.3, 0.6, 0.9))
    fast = render(p, "pencil", antialias=False, **kw)
    slow = render(p, "pencil", footprint=lambda u, v: (u * u + v * v) <= 0.25, **kw)
    assert fast[..., 3].max() > 0
    assert np.array_equal(fast, slow)


def test_amounts_zero_give_exactly_the_plain_image():
    h, d, anchor, _ = wavy(81)
    p = extract_profiles(h, d)
    for fp in ("disk", "square", "rough"):
        plain = render(p, "pencil", size=4.0, footprint=fp, anchor=anchor, color=(0.7, 0.2, 0.1))
        zero = render(p, "pencil", size=4.0, footprint=fp, anchor=anchor, color=(0.7, 0.2, 0.1),
                      color_jitter=0.0, wobble=0.0, wobble_rotation=0.0)
        assert np.array_equal(plain, zero)


def test_color_jitter_changes_colour_but_not_alpha():
    h, d, anchor, r = wavy(121)
    p = extract_profiles(h, d)
    base = (0.8, 0.3, 0.1)
    plain = render(p, "pencil", size=3.0, color=base, anchor=anchor, noise_scale=6.0)
    jit = render(p, "pencil", size=3.0, color=base, anchor=anchor, noise_scale=6.0,
                 color_jitter=0.8)
    assert np.array_equal(jit[..., 3], plain[..., 3])               # alpha and positions
    on = jit[..., 3] > 0.05
    assert on.sum() > 500
    ratio = jit[on, :3] / jit[on, 3:4]
    assert np.allclose(plain[on, :3] / plain[on, 3:4], base, atol=1e-5)
    assert np.abs(ratio - base).max() > 0.1                         # the colour varies
    assert ratio.std(axis=0).max() > 0.02
    assert jit.min() >= 0 and jit.max() <= 1
    assert np.all(jit[..., :3] <= jit[..., 3:4] + 1e-6)             # still premultiplied
    # Coherent: neighbouring pixels of a line have close colours.
    # (straight colours: anti-aliased ink edges have partial alpha)
    a = render(p, "ink", size=3.0, color=base, anchor=anchor, noise_scale=6.0, color_jitter=1.0)
    m = (a[..., 3] > 0.05)[:, :-1] & (a[..., 3] > 0.05)[:, 1:]
    sc = a[..., :3] / np.maximum(a[..., 3:4], 1e-6)
    assert np.median(np.abs(sc[:, :-1] - sc[:, 1:]).max(axis=2)[m]) < 0.05
    # A black line gets lighter, never darker; deterministic given the seed.
    b = render(p, "ink", size=3.0, anchor=anchor, color_jitter=1.0)
    assert b[..., :3].max() > 0.1 and np.array_equal(b[..., 3], render(p, "ink", size=3.0)[..., 3])
    assert np.array_equal(b, render(p, "ink", size=3.0, anchor=anchor, color_jitter=1.0))
    assert not np.array_equal(b, render(p, "ink", size=3.0, anchor=anchor, color_jitter=1.0, seed=5))


def test_jitter_and_wobble_follow_the_surface_no_shower_door():
    h, d, anchor, _ = wavy(121)
    dx, dy = 3, -2
    h2, d2, anchor2, _ = wavy(121, shift=(dx, dy))
    args = dict(size=4.0, footprint="rough", color=(0.2, 0.5, 0.8), color_jitter=1.0,
                wobble=2.0, wobble_rotation=0.8, noise_scale=6.0)
    a = render(extract_profiles(h, d), "pencil", anchor=anchor, **args)
    b = render(extract_profiles(h2, d2), "pencil", anchor=anchor2, **args)
    sa = a[20:100, 20:100]
    sb = b[20 - dy:100 - dy, 20 + dx:100 + dx]
    assert np.abs(sa).max() > 0.2
    assert np.allclose(sa, sb, atol=1e-5)
    plain = render(extract_profiles(h, d), "pencil", anchor=anchor, size=4.0, footprint="rough",
                   color=(0.2, 0.5, 0.8), noise_scale=6.0)
    assert np.abs(plain - a).max() > 0.1


def brute_distance(src, dst):
    """For every True pixel of src, the distance to the nearest True of dst."""
    ps = np.argwhere(src).astype(float)
    pd = np.argwhere(dst).astype(float)
    out = np.empty(len(ps))
    for i in range(0, len(ps), 256):
        q = ps[i:i + 256]
        out[i:i + 256] = np.sqrt(((q[:, None] - pd[None]) ** 2).sum(-1)).min(1)
    return out


@pytest.mark.parametrize("amount", [1.0, 2.5])
def test_wobble_displaces_lines_by_at_most_the_amount(amount):
    h, d, anchor, r = wavy(101)
    p = extract_profiles(h, d)
    kw = dict(size=1.0, anchor=anchor, noise_scale=10.0)
    plain = render(p, "ink", **kw)[..., 3] > 0          # size 1: the lit pixels are the active ones
    wob = render(p, "ink", wobble=amount, **kw)[..., 3] > 0
    assert not np.array_equal(plain, wob)
    dist = brute_distance(wob, plain)
    # A 1-pixel brush centred at x + delta, |delta| <= amount, lights pixels
    # within amount + 1/2 of x.
    assert dist.max() <= amount + 0.5 + 1e-6
    assert dist.max() > 0.5 * amount                    # the lines do move
    # The displacement is along the profile direction: rings stay rings.
    rr = r[wob]
    rings = np.array([24.78, 50.04])
    near = rr[rr < 60]
    assert np.min(np.abs(near[:, None] - rings[None]), 1).max() <= amount + 1.5


def test_wobble_rotation_turns_non_round_footprints():
    n = 31
    p = single_pixel_profile(n, (1.0, 0.0))
    sq = render(p, "ink", footprint="square", size=9.0)[..., 3]
    turned = render(p, "ink", footprint="square", size=9.0, wobble_rotation=np.pi / 2,
                    noise_scale=1e-3)[..., 3]
    assert turned.sum() > 0 and not np.array_equal(sq, turned)
    assert abs(turned.sum() - sq.sum()) <= 0.25 * sq.sum()         # same area, turned
    disk = render(p, "ink", size=9.0)[..., 3]
    assert np.array_equal(disk, render(p, "ink", size=9.0, wobble_rotation=1.0)[..., 3])


def test_procedural_footprints():
    assert {"soft", "rough"} <= set(brushes.FOOTPRINTS)
    n = 41
    p = single_pixel_profile(n, (1.0, 0.0))
    row, col = np.mgrid[0:n, 0:n]
    rad = np.hypot(col - n // 2, row - n // 2)
    soft = render(p, "ink", footprint="soft", size=20.0)[..., 3]
    assert soft[n // 2, n // 2] == 1
    assert np.all(soft[rad > 10] == 0) and np.all(soft[rad < 4.9] == 1)
    mid = soft[(rad > 5.5) & (rad < 9.5)]
    assert np.all((mid > 0) & (mid < 1))
    assert np.all(np.diff(soft[n // 2, n // 2:]) <= 0)                # falls off outward
    rough = render(p, "ink", footprint="rough", size=20.0)[..., 3]
    disk = render(p, "ink", footprint="disk", size=20.0)[..., 3]
    assert np.all(rough[rad > 10] == 0) and rough[n // 2, n // 2] == 1
    assert (rough > 0).sum() < 0.95 * (disk > 0).sum()                 # bitten edges
    f = brushes.procedural_footprint(falloff=0.0, roughness=0.5, seed=3)
    u = np.linspace(-0.5, 0.5, 101, dtype=np.float32)
    U, V = np.meshgrid(u, u)
    a = f(U, V)
    assert set(np.unique(a).tolist()) <= {0.0, 1.0}
    assert np.array_equal(a, brushes.procedural_footprint(falloff=0.0, roughness=0.5, seed=3)(U, V))
    assert not np.array_equal(a, brushes.procedural_footprint(falloff=0.0, roughness=0.5, seed=4)(U, V))
    out = render(p, "ink", footprint=f, size=20.0)[..., 3]
    assert out.sum() > 0 and np.all(out[rad > 10] == 0)
    for bad in (dict(falloff=-0.1), dict(falloff=float("nan")), dict(roughness=1.0),
                dict(roughness=-1)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            brushes.procedural_footprint(**bad)


def test_noise_amount_validation_names_the_argument():
    p = single_pixel_profile(21, (1.0, 0.0))
    for name, bad in (("color_jitter", -0.1), ("color_jitter", 1.5), ("color_jitter", np.nan),
                      ("wobble", -1.0), ("wobble", np.nan), ("wobble", np.inf),
                      ("wobble_rotation", -0.5), ("wobble_rotation", np.nan)):
        with pytest.raises(ValueError, match=name):
            render(p, "ink", **{name: bad})


def test_render_is_deterministic_with_every_noise():
    h, d, anchor, _ = wavy(81)
    p = extract_profiles(h, d)
    kw = dict(size=5.0, footprint="rough", anchor=anchor, paper=0.5, interruptions=0.5,
              color_jitter=0.7, wobble=1.5, wobble_rotation=0.5, scale_with_height=0.9,
              color=(0.4, 0.2, 0.6))
    a = render(p, "pencil", **kw)
    assert np.array_equal(a, render(p, "pencil", **kw))
    assert np.array_equal(a, render(Profiles(**{k: np.array(v) for k, v in p.__dict__.items()}),
                                    "pencil", **kw))


def test_skeleton_anchor_falls_back_to_a_finite_neighbour():
    """A contour's skeleton lies on the silhouette: where the nearest pixel is background
    (anchor NaN), the noise is read at a finite corner of the skeleton's cell, not 0.5."""
    A = np.full((4, 4, 3), np.nan)
    A[:, :2] = np.arange(8, dtype=float).reshape(4, 2)[..., None]
    out = brushes._nearest(A, np.array([1.0, 2.0]), np.array([1.6, 1.4]))
    assert np.all(np.isfinite(out))
    assert np.allclose(out[0], A[1, 1]) and np.allclose(out[1], A[2, 1])


def _line_profiles(offsets, height=1.0, curvature=-1.0):
    """One row of pixels at signed distances ``offsets`` from a straight skeleton."""
    off = np.asarray(offsets, np.float32)[None, :]
    n = off.shape[1]
    d = np.zeros((1, n, 2), np.float32)
    d[..., 0] = 1
    return Profiles(offset=off, height=np.full((1, n), height, np.float32),
                    curvature=np.full((1, n), curvature, np.float32), step=np.ones((1, n), np.float32),
                    direction=d, valid=np.ones((1, n), bool))


def test_profile_gathered_integrates_the_brush_over_the_line():
    """A flat weight (huge sigma) gathers lambda x the disk's area; a narrow one
    falls with the distance to the skeleton; invalid profiles draw nothing."""
    p = _line_profiles([0.0, 0.5, 1.0, 2.0, 4.0], height=0.01)
    flat = brushes.profile_gathered(p, "pencil", 2.0, height_scale=1.0, pencil_sigma=1e6)
    assert np.allclose(flat, 0.01 * np.pi, rtol=0.03)
    narrow = brushes.profile_gathered(_line_profiles([0.0, 0.5, 1.0, 2.0, 4.0], height=0.2), "pencil",
                                      3.0, height_scale=1.0, pencil_sigma=0.5)[0]
    assert narrow[0] < 1 and np.all(np.diff(narrow) < 0) and narrow[-1] < 1e-6
    # on the skeleton: lambda int exp(-t^2 / (2 sigma^2)) 2 sqrt(r^2 - t^2) dt, finely integrated
    t = np.linspace(-1.5, 1.5, 20001)
    exact = 0.2 * np.sum(np.exp(-t * t / (2 * 0.25)) * 2 * np.sqrt(np.maximum(2.25 - t * t, 0))) * (t[1] - t[0])
    assert narrow[0] == pytest.approx(exact, rel=0.02)
    q = _line_profiles([0.0])
    q.valid[:] = False
    assert brushes.profile_gathered(q, "airbrush", 3.0).max() == 0
    with pytest.raises(ValueError, match="pencil' or 'airbrush"):
        brushes.profile_gathered(p, "ink")
