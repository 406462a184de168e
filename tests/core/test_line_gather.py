"""core.line_gather: the compositor's gather forms of hysteresis and brush
stamping (issue 19), on analytic profiles and a noisy sphere."""

import numpy as np
import pytest

from expressive_addon.core import brushes, line_gather as lg, line_metrics, lines
from noisy_scenes import contour_profiles as _contour_profiles, noisy_sphere as _noisy_sphere

_F32 = np.float32


def _segment(H=40, W=64, row=20.3, c0=20, c1=40, height=1.0, reach=1.5):
    """Profiles of a horizontal line along ``row`` from column c0 to c1: the
    pixels within ``reach`` rows see its skeleton straight up or down."""
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    off = (rows - _F32(row)).astype(_F32)             # skeleton = p + off * (0, 1) (y up)
    valid = (np.abs(off) <= reach) & (cols >= c0) & (cols <= c1)
    direction = np.zeros((H, W, 2), _F32)
    direction[..., 1] = 1.0
    h = np.broadcast_to(np.asarray(height, _F32), (H, W)).astype(_F32)
    return lines.Profiles(offset=np.where(valid, off, 0).astype(_F32),
                          height=np.where(valid, h, 0).astype(_F32),
                          curvature=np.where(valid, -1.0, 0).astype(_F32),
                          step=np.ones((H, W), _F32), direction=np.where(valid[..., None], direction, 0),
                          valid=valid)


def test_levels_and_passes():
    assert lg.chain_levels(0) == 2 and lg.chain_levels(4) == 2
    assert lg.chain_levels(8) == 3 and lg.chain_levels(9) == 4 and lg.chain_levels(20) == 5
    assert lg.chain_levels(1000) == lg.MAX_LEVELS
    assert lg.chain_reach(3) == 9.0
    assert lg.spread_passes(0.5) == 2 and lg.spread_passes(2.0) == 3 and lg.spread_passes(4.0) == 4
    assert lg.spread_passes(100.0) == lg.MAX_PASSES
    with pytest.raises(ValueError):
        lg.chain_levels(-1)
    with pytest.raises(ValueError):
        lg.spread_passes(0)


def test_round_end_caps_match_a_disk():
    """Past the segment's end the ink is the disk of the last skeleton point
    (within 0.1), where the per-pixel ink (profile_ink) ends square."""
    row, c1, size = 20.3, 40, 4.0
    p = _segment(row=row, c1=c1)
    alpha, _ = lg.ink(p, size, strong=0.5)
    H, W = alpha.shape
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    disk = brushes.band_coverage(np.hypot(rows - row, cols - c1), size)
    cap = (cols > c1) & (disk > 0.02)
    assert cap.sum() > 8
    assert np.abs(alpha - disk)[cap].max() < 0.1
    # along the line, the band of width `size`
    mid = (cols >= 25) & (cols <= 35)
    band = brushes.band_coverage(np.abs(rows - row), size)
    assert np.abs(alpha - band)[mid].max() < 1e-5
    # today's per-pixel ink has no cap
    square = brushes.profile_ink(p, size)
    assert np.abs(square - disk)[cap].max() > 0.3


def test_maxima_that_no_pixel_sits_on_are_not_drawn():
    """Noise: every pixel's skeleton is 1.2-2.5 px away and the pixels there
    are not on a line either; the per-pixel ink draws them, the gather does not."""
    rng = np.random.default_rng(3)
    H, W = 48, 48
    ang = rng.uniform(0, 2 * np.pi, (H, W)).astype(_F32)
    d = np.stack([np.cos(ang), np.sin(ang)], 2).astype(_F32)
    off = (rng.uniform(1.2, 2.5, (H, W)) * rng.choice([-1, 1], (H, W))).astype(_F32)
    p = lines.Profiles(offset=off, height=np.full((H, W), 0.5, _F32),
                       curvature=np.full((H, W), -1.0, _F32), step=np.ones((H, W), _F32),
                       direction=d, valid=np.ones((H, W), bool))
    assert (brushes.profile_ink(p, 3.0) > 0.5).sum() > 100
    alpha, _ = lg.ink(p, 3.0)
    assert alpha.max() == 0.0


def test_strong_is_looked_for_along_the_line():
    """A line whose height rises from 0.2 to 1 along x is kept within the
    search's reach of where it passes Strong; a weak line 4 px beside a
    strong one does not borrow its strength."""
    H, W = 48, 80
    cols = np.arange(W, dtype=_F32)
    ramp = np.clip(0.2 + 0.8 * (cols - 10) / 50.0, 0.2, 1.0)       # passes 0.9 at column 53.75
    p = _segment(H, W, row=20.0, c0=10, c1=60, height=ramp[None, :])
    keep = lg.kept(p, 0.1, 0.9, levels=3)                           # 8 px along each side
    on_row = keep[20]
    assert on_row[46:61].all() and not on_row[10:46].any()
    # a weak line at row 30 beside the strong one at row 26: the weak one goes
    strong = _segment(H, W, row=26.0, c0=10, c1=60, height=1.0)
    weak = _segment(H, W, row=30.0, c0=10, c1=60, height=0.3)
    near_weak = np.abs(np.arange(H)[:, None] - 30.0) < np.abs(np.arange(H)[:, None] - 26.0)
    both = lines.Profiles(**{f: np.where(near_weak[..., None] if f == "direction" else near_weak,
                                         getattr(weak, f), getattr(strong, f))
                             for f in ("offset", "height", "curvature", "step", "direction", "valid")})
    keep = lg.kept(both, 0.1, 0.9, levels=3)
    assert keep[26, 10:61].all() and not keep[29:32].any()


def _ring(R=15.0, H=48, W=48, start=None, stop=None):
    """Profiles of a circle of radius R about the frame's centre (an arc
    between the angles ``start`` and ``stop`` when given)."""
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    x, y = cols - W / 2 + 0.5, -(rows - H / 2 + 0.5)
    r = np.hypot(x, y)
    ang = np.arctan2(y, x)
    valid = np.abs(r - R) <= 1.5
    if start is not None:
        valid &= (ang >= start) & (ang <= stop)
    d = np.stack([x / r, y / r], 2).astype(_F32)
    z = lambda a: np.where(valid, a, 0).astype(_F32)
    return lines.Profiles(offset=z(R - r), height=z(np.ones_like(r)), curvature=z(-np.ones_like(r)),
                          step=np.ones((H, W), _F32), direction=np.where(valid[..., None], d, 0),
                          valid=valid)


def test_minimum_length_follows_curved_lines():
    """Pointer jumping counts a line along its own course: a whole circle (94 px)
    and a quarter arc (24 px) are longer than 20 px and stay whole, a 10 px arc
    goes; the straight taps it replaces counted a curved line short."""
    ring = _ring()
    keep = lg.kept(ring, 0.1, 0.5, 20.0)
    ok, on = lg.on_line(ring, 0.1)
    assert keep[on].all()
    S, _X = lg.chain(ring, on, lg.chain_levels(20.0))
    assert S[on].min() >= 21                    # at least min(20, 2^5 + 1) along the circle
    quarter = _ring(start=0.0, stop=np.pi / 2)
    _ok, qon = lg.on_line(quarter, 0.1)
    assert lg.kept(quarter, 0.1, 0.5, 20.0)[qon].all()
    short = _ring(start=0.0, stop=10.0 / 15.0)
    _ok, son = lg.on_line(short, 0.1)
    assert son.sum() >= 8 and not lg.kept(short, 0.1, 0.5, 20.0).any()


def test_short_straight_pieces_are_specks():
    long_ = _segment(c0=10, c1=30)              # 21 px
    short = _segment(c0=10, c1=15)              # 6 px
    assert lg.kept(long_, 0.1, 0.5, 12.0)[20, 10:31].all()
    assert not lg.kept(short, 0.1, 0.5, 12.0).any()
    assert lg.kept(short, 0.1, 0.5, 4.0)[20, 10:16].all()


def test_noisy_sphere_contour_is_one_clean_line():
    depth = _noisy_sphere()
    p = _contour_profiles(depth)
    thr, strong = 0.2 * 0.02, 0.5 * 0.02
    alpha, _ = lg.ink(p, 4.0, threshold=thr, strong=strong, min_length=8.0)
    assert line_metrics.silhouette_coverage(alpha, depth) > 0.95
    assert line_metrics.fragments(alpha).count == 0
    assert line_metrics.double_lines(alpha, depth) <= 0.02
    # the per-pixel ink the compositor drew before: doubled
    old = brushes.profile_ink(p, 4.0, threshold=thr)
    assert line_metrics.double_lines(old, depth) > 0.5 and line_metrics.fragments(old).count > 2


def test_double_lines_measure():
    H, W = 80, 80
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    r = np.hypot(yy + 0.5 - H / 2, xx + 0.5 - W / 2)
    depth = np.where(r < 25, 10.0, np.inf)
    one = brushes.band_coverage(np.abs(r - 25), 3.0)
    two = np.maximum(one, brushes.band_coverage(np.abs(r - 21), 1.5))
    assert line_metrics.double_lines(one, depth) == 0.0
    assert line_metrics.double_lines(two, depth) > 0.9
    assert np.isnan(line_metrics.double_lines(one, np.full((H, W), np.inf)))


def test_pencil_reaches_past_the_profiles_with_its_own_weights():
    """A pencil line's weight (eq. 8.1 across the line) where the line's own
    profiles end (1.5 px here) comes from the nearest skeleton point: along
    the middle of the segment it equals profile_gathered of profiles that
    reach everywhere."""
    size, sigma = 3.0, 1.0
    short = _segment(row=20.3, reach=1.5)
    wide = _segment(row=20.3, reach=10.0)
    alpha, _ = lg.pencil(short, size, strong=0.5, height_scale=1.0, pencil_sigma=sigma)
    ref = brushes.profile_gathered(wide, "pencil", size, height_scale=1.0, pencil_sigma=sigma)
    mid = (slice(14, 27), slice(26, 34))
    assert np.abs(alpha - ref)[mid].max() < 1e-5
    assert alpha[23, 30] > 0.05 and not short.valid[23, 30]      # past the profiles
    assert brushes.profile_gathered(short, "pencil", size, height_scale=1.0,
                                    pencil_sigma=sigma)[23, 30] == 0


def test_flat_pixels_carry_the_line_but_do_not_draw():
    """A pixel on the line whose profile is under the curvature floor (a broad,
    smooth feature) is followed and counted as hysteresis follows it: the
    chain goes through it, so a line whose every third pixel is that flat is
    still one line, kept as lines.hysteresis keeps it; those pixels do not
    draw themselves (``ok``), their neighbours' brushes cover them. Before,
    they cut the chain into pieces of two pixels, all dropped under Minimum
    Length (the Pencil sketch valleys of the scan demo, issue 19)."""
    p = _segment(c0=20, c1=40, reach=1.5)
    flat = p.valid & (np.arange(p.valid.shape[1])[None, :] % 3 == 0)
    p = lines.Profiles(offset=p.offset, height=p.height,
                       curvature=np.where(flat, _F32(-1e-5), p.curvature).astype(_F32),
                       step=p.step, direction=p.direction, valid=p.valid)
    ok, on = lg.on_line(p, 0.1)
    assert (on & flat).any() and not (ok & flat).any()
    keep = lg.kept(p, 0.1, 0.5, min_length=15)
    assert keep[p.valid & ~flat].all()
    ref = lines.hysteresis(p, 0.1, 0.5, min_length=15)
    assert ref[p.valid].all()
    alpha, _ = lg.ink(p, 3.0, threshold=0.1, strong=0.5, min_length=15)
    assert alpha[20, 22:39].min() > 0.8           # one line, no gap (the neighbours cover)


def test_airbrush_reaches_across_the_brush_from_the_nearest_skeleton():
    """The airbrush draws like the pencil, from the nearest kept skeleton
    point (the seed carries its profile's width): rows that have no profile
    of their own, 2-3 px from the line, get the cross-section weight of
    their distance, the same on both sides, where the own-profile gather
    (the compositor's form before) drew nothing."""
    p = _segment(reach=1.0)
    alpha, seed = lg.airbrush(p, 6.0, sigma_scale=1.0)
    own = brushes.profile_gathered(p, "airbrush", 6.0, sigma_scale=1.0)
    col = 30
    for d in (2, 3):
        above, below = alpha[20 - d, col], alpha[20 + d + 1, col]     # 2.3-3.7 px from row 20.3
        assert own[20 - d, col] == 0 and own[20 + d + 1, col] == 0
        assert above > 0.05 and below > 0.05
    # the weight at a distance is the cross-section weight of that distance: the same as the
    # own-profile form where a pixel has its profile
    on = p.valid & (np.abs(p.offset) < 1)
    assert np.abs(alpha - own)[on].max() < 1e-4
    assert np.all(seed[2][alpha > 0] >= 0.5)          # seeds carry widths (>= 0.5 px)
