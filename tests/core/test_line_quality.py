"""Line quality (issue 13): analytic anti-aliasing against a supersampled
reference, no specks on a noisy surface, sub-pixel widths that fade, and
whole silhouettes against a background at infinite depth."""

import numpy as np
import pytest

from expressive_addon.core import descriptor as D
from expressive_addon.core import line_metrics as M
from expressive_addon.core.brushes import band_coverage, render, value_noise
from expressive_addon.core.line_layers import FrameInputs, LayerSpec, profiles_of, render_layer
from expressive_addon.core.lines import Profiles, hysteresis, smooth_skeleton

N = 64
CENTRE = (31.3, 32.6)       # (col, row): off the pixel grid
RHO = 20.2


def ring_reference(width, n=N, centre=CENTRE, rho=RHO, ss=16):
    """Exact coverage of the ring | |p - c| - rho | <= width / 2, by 16 x 16
    supersampling of every pixel."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float64)
    acc = np.zeros((n, n))
    for a in o:
        for b in o:
            acc += np.abs(np.hypot(cols + b - centre[0], rows + a - centre[1]) - rho) <= width / 2
    return acc / ss ** 2


def circle_profiles(n=N, centre=CENTRE, rho=RHO):
    """The exact profiles of a circular line: every pixel's skeleton is its
    nearest point on the circle."""
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float64)
    x, y = cols - centre[0], -(rows - centre[1])
    r = np.hypot(x, y)
    off = (rho - r).astype(np.float32)
    valid = np.abs(off) <= 4
    d = np.where(valid[..., None], np.stack((x / r, y / r), -1), 0).astype(np.float32)
    z = (lambda a: np.where(valid, a, 0).astype(np.float32))
    return Profiles(offset=z(off), height=z(np.ones_like(off)), curvature=z(-np.ones_like(off)),
                    step=np.ones((n, n), np.float32), direction=d, valid=valid)


def disk_depth(n=N, centre=CENTRE, rho=RHO):
    """A flat disk at depth 5 over a background at infinite depth, point-sampled."""
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float64)
    r = np.hypot(cols - centre[0], rows - centre[1])
    return np.where(r <= rho, 5.0, np.inf).astype(np.float32)


def edge_error(alpha, ref):
    edge = (ref > 0) & (ref < 1)
    return float(np.abs(alpha - ref)[edge].mean())


@pytest.mark.parametrize("width", [3.0, 1.5])
def test_ink_coverage_matches_a_16x_supersampled_ring(width):
    ref = ring_reference(width)
    p = circle_profiles()
    aa = render(p, "ink", size=width, ink_width=1.5)[..., 3]
    point = render(p, "ink", size=width, ink_width=1.5, antialias=False)[..., 3]
    assert edge_error(aa, ref) < 0.08           # the 2 px tent is a little softer than the area
    assert edge_error(point, ref) > 0.15          # the point-sampled brush did not pass
    # crisp: the core of the line is opaque (within the 2 px filter's reach)
    assert aa[ref == 1].min() > 0.85 and aa[ref == 1].mean() > 0.9


@pytest.mark.parametrize("width", [3.0, 2.0, 1.0])
def test_disk_contour_from_a_point_sampled_depth(width):
    """The whole path from a point-sampled depth: the remaining error is the
    input's own staircase (one depth per pixel), halved by the skeleton
    smoothing; the point-sampled brush on the raw skeleton was 0.16-0.24."""
    ref = ring_reference(width)
    inp = FrameInputs(depth=disk_depth())
    spec = LayerSpec(kind="contour", size=width)
    a = render_layer(spec, inp)[..., 3]
    assert edge_error(a, ref) < 0.13
    raw = render(profiles_of(LayerSpec(kind="contour"), inp), "ink", size=width,
                 ink_width=1.5, antialias=False)[..., 3]
    assert edge_error(a, ref) < 0.75 * edge_error(raw, ref)
    # the same amount of ink as the exact ring, within 15 %
    assert abs(a.sum() - ref.sum()) < 0.15 * ref.sum()


def test_sub_pixel_widths_fade_instead_of_breaking():
    p = circle_profiles()
    for width in (0.5, 0.25):
        a = render(p, "ink", size=width, ink_width=1.5)[..., 3]
        assert 0.8 * band_coverage(0.0, width) < a.max() <= band_coverage(0.0, width) + 1e-6
        assert a.max() < 0.8
        # unbroken: one 8-connected ring of faint ink, every 10-degree sector drawn
        frag = M.fragments(a, threshold=0.3 * width)
        assert frag.components == 1 and frag.count == 0
        rows, cols = np.nonzero(a > 0.3 * width)
        ang = np.degrees(np.arctan2(-(rows - CENTRE[1]), cols - CENTRE[0])) % 360
        assert len(np.unique((ang // 10).astype(int))) == 36
    # the point-sampled brush draws them at full strength
    assert render(p, "ink", size=0.5, ink_width=1.5, antialias=False)[..., 3].max() == 1


def test_band_coverage_is_the_tent_filtered_band():
    # the band's edge: half covered, a smooth step of the filter's width
    assert band_coverage(0.0, 3.0) == 1
    assert band_coverage(1.5, 3.0) == pytest.approx(0.5)
    assert band_coverage(2.5, 3.0) == 0 and band_coverage(0.5, 3.0) == 1
    assert 0.5 < band_coverage(1.0, 3.0) < band_coverage(0.6, 3.0) < 1
    # the coverage integrates the band: the sum over a dense row of offsets is its width
    r = np.abs(np.arange(-4, 4, 1 / 64) + 1 / 128)
    for w in (3.0, 0.4):
        assert band_coverage(r, w).sum() / 64 == pytest.approx(w, rel=1e-3)
    # thin bands: peak about 2 width / filter width (a 2 px tent)
    assert band_coverage(0.0, 0.4) == pytest.approx(1 - (1 - 0.2) ** 2, rel=1e-5)
    # a one-pixel tent is sharper than the default
    assert band_coverage(1.0, 3.0, 1.0) > band_coverage(1.0, 3.0)
    with pytest.raises(ValueError, match="filter_width"):
        band_coverage(0.0, 1.0, 0.0)


# ---------------------------------------------------------------------------
# no specks on a noisy, scan-like surface


def noisy_sphere(n=160, radius=60.0, amp=0.6, scale=3.0, seed=0):
    """A sphere seen orthographically (1 unit = 1 px) whose surface carries
    fine fractal bumps (amplitude ``amp`` px, feature size ``scale`` px), like
    a 3D scan. Returns camera-space normals and depth (inf on background)."""
    rows, cols = np.mgrid[0:n, 0:n].astype(np.float64)
    x, y = cols - n / 2 + 0.3, -(rows - n / 2 + 0.2)
    r2 = x * x + y * y
    inside = r2 < radius * radius
    z0 = np.sqrt(np.maximum(radius * radius - r2, 0))
    eta = value_noise(np.stack((x, y, z0), -1), scale=scale, octaves=3, seed=seed) - 0.5
    z = z0 + amp * eta * inside
    gr, gc = np.gradient(z)
    bumpy = np.stack((-gc, gr, np.ones_like(z)), -1)        # -dz/dx, -dz/dy (y up = -row)
    smooth = np.stack((x, y, z0), -1)
    nrm = np.where((inside & (z0 > 0.3 * radius))[..., None], bumpy, smooth)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-9)
    nrm = np.where(inside[..., None], nrm, 0).astype(np.float32)
    depth = np.where(inside, 2000.0 - z, np.inf).astype(np.float32)
    return nrm, depth


@pytest.fixture(scope="module")
def noisy():
    nrm, depth = noisy_sphere()
    return FrameInputs(normal=nrm, depth=depth,
                       descriptor=D.compute(nrm, depth, foreshortening=0.4, iterations=10))


@pytest.mark.parametrize("kind", ["contour", "ridge", "surface_edge"])
def test_noisy_sphere_default_layers_have_no_fragments(noisy, kind):
    clean = render_layer(LayerSpec(kind=kind), noisy)[..., 3]
    speckled = render_layer(LayerSpec(kind=kind, strong=0.0, min_length=0.0), noisy)[..., 3]
    assert M.fragments(clean).count == 0
    if kind != "contour":
        assert M.fragments(speckled).count >= 3          # the noise does make specks
        assert (clean > 0.5).sum() > 0.3 * (speckled > 0.5).sum()   # long lines stay


def test_contour_covers_the_whole_silhouette_against_infinite_depth(noisy):
    a = render_layer(LayerSpec(kind="contour"), noisy)[..., 3]
    assert M.silhouette_coverage(a, noisy.depth) > 0.99
    # no halo: every line pixel lies within 2.5 px of the outline
    ol = M.outline(noisy.depth)
    assert not ((a > 0.1) & ~M.dilate_disk(ol, 2.5)).any()
    assert M.aa_share(a) > 0.4


# ---------------------------------------------------------------------------
# hysteresis and minimum length


def line_profiles(shape, pieces):
    """Horizontal lines: ``pieces`` = [(row, col0, col1, heights)]; the pixels
    of rows row-1..row+1 get profiles pointing at the skeleton row + 0.2."""
    off = np.zeros(shape, np.float32)
    h = np.zeros(shape, np.float32)
    valid = np.zeros(shape, bool)
    d = np.zeros(shape + (2,), np.float32)
    for row, c0, c1, hts in pieces:
        for dr in (-1, 0, 1):
            off[row + dr, c0:c1] = dr - 0.2               # skeleton row = row + dr - offset
            h[row + dr, c0:c1] = hts
            valid[row + dr, c0:c1] = True
            d[row + dr, c0:c1] = (0, 1)
    return Profiles(offset=off, height=h, curvature=np.where(valid, -1, 0).astype(np.float32),
                    step=np.ones(shape, np.float32), direction=d, valid=valid)


def test_hysteresis_keeps_long_lines_through_weak_parts_and_drops_specks():
    weak_long = np.full(40, 0.3, np.float32)
    weak_long[20] = 0.9                                   # strong somewhere
    pieces = [(5, 5, 45, weak_long),                      # kept whole
              (15, 5, 45, np.full(40, 0.3, np.float32)),  # never strong: dropped
              (25, 10, 14, np.full(4, 1.0, np.float32)),  # strong but a 4 px speck
              (35, 5, 45, np.linspace(0.05, 0.8, 40).astype(np.float32))]
    p = line_profiles((45, 50), pieces)
    keep = hysteresis(p, low=0.2, high=0.6, min_length=8)
    assert keep[4:7, 5:45].all()
    assert not keep[14:17].any() and not keep[24:27].any()
    row = keep[34:37].any(axis=0)                         # only where above low, in one piece
    assert not row[5:10].any() and row[15:45].all()
    assert not (keep & ~p.valid).any()
    # no minimum length: the speck stays
    assert hysteresis(p, low=0.2, high=0.6, min_length=0)[24:27, 10:14].all()
    with pytest.raises(ValueError, match="low"):
        hysteresis(p, low=-1, high=0.5)


def test_smooth_skeleton_keeps_straight_lines_and_flattens_a_staircase():
    p = line_profiles((20, 40), [(10, 2, 38, np.ones(36, np.float32))])
    q = smooth_skeleton(p)
    assert np.allclose(q.offset, p.offset)
    # a staircase: the skeleton alternates by 0.5 px from column to column
    st = Profiles(**{k: np.array(v) for k, v in p.__dict__.items()})
    st.offset[9:12, 2:38:2] += 0.5
    s = smooth_skeleton(st)
    rows = np.arange(20)[:, None]
    y_sk = lambda pr: (rows - pr.offset)[10, 4:36]        # skeleton row of the middle pixels
    assert np.ptp(y_sk(s)) < 0.5 * np.ptp(y_sk(st))


# ---------------------------------------------------------------------------
# resolution independence: sizes are defined at 100 % and follow the frame


def test_half_resolution_shows_the_same_lines_only_smaller():
    full_n, half_n = 160, 80
    nrm, depth = noisy_sphere(n=full_n, radius=60.0, amp=0.0)
    nrm_h, depth_h = noisy_sphere(n=half_n, radius=30.0, amp=0.0)
    spec = LayerSpec(kind="contour", size=4.0, iterations=8, min_length=16)
    full = render_layer(spec, FrameInputs(normal=nrm, depth=depth))[..., 3]
    half = render_layer(spec, FrameInputs(normal=nrm_h, depth=depth_h, pixel_scale=0.5))[..., 3]
    up = np.repeat(np.repeat(half, 2, 0), 2, 1)
    a, b = full > 0.5, up > 0.5
    iou = (a & b).sum() / (a | b).sum()
    assert iou > 0.6
    # the same amount of ink per unit area: half the width on half the length
    assert abs(half.sum() * 4 - full.sum()) < 0.15 * full.sum()
    # without the pixel scale, the half frame's line is twice as thick
    thick = render_layer(spec, FrameInputs(normal=nrm_h, depth=depth_h))[..., 3]
    assert thick.sum() > 1.6 * half.sum()
    assert LayerSpec(iterations=8).effective_iterations(80, 0.5) == 2
    assert LayerSpec(scale=0.01).effective_iterations(200) == 8
    assert LayerSpec(kind="luminance_edge").effective_iterations(1000) == 72
