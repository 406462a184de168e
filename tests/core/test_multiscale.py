"""core.multiscale: the pyramid form of the descriptor's diffusion.

Checked against the explicit scheme it replaces (the reference), on
analytic fields: the time it reproduces, barriers that stay shut at every
level, fidelity of k1 and k2, the importance map, the grid that Blender's
Scale node uses, and work that stays flat as the scale grows.
"""

import numpy as np
import pytest

from expressive_addon.core import descriptor, multiscale as ms


def _time(pl):
    """Diffusion time of a plan, in fine px^2 (a step of 1/4 is 1/4)."""
    t = 0.0
    for level in range(pl.levels):
        t += 0.25 * (pl.pre + pl.post) * 4 ** level
    return t + pl.coarse_steps * pl.coarse_dt * 4 ** pl.levels


@pytest.mark.parametrize("n", [0, 3, 8, 9, 40, 149, 336, 2000, 33800])
def test_plan_reproduces_the_explicit_time_with_bounded_steps(n):
    pl = ms.plan(n)
    assert _time(pl) == pytest.approx(0.25 * n, rel=1e-9, abs=1e-12)
    assert pl.coarse_steps <= ms.DEFAULT_COARSE_MAX
    assert 0 < pl.coarse_dt <= 0.25
    # a level removes 4x the time: levels grow as log4(n), steps stay bounded
    assert pl.levels <= max(0, int(np.ceil(np.log(max(n, 1) / ms.DEFAULT_COARSE_MAX) / np.log(4))) + 1)
    assert pl.steps <= pl.levels * (pl.pre + pl.post) + ms.DEFAULT_COARSE_MAX


def test_plan_stops_before_tiny_levels_and_rejects_bad_input():
    pl = ms.plan(5000, shape=(40, 60))
    coarse = 40
    for _ in range(pl.levels):
        coarse = ms.cells(coarse)
    assert coarse >= ms.MIN_LEVEL_SIZE
    assert _time(pl) == pytest.approx(1250.0)
    for bad in (-1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="iterations"):
            ms.plan(bad)
    with pytest.raises(ValueError, match="coarse_max"):
        ms.plan(10, pre=4, post=4, coarse_max=6)


def test_grid_is_blenders_scale_node():
    """The cells measured on Blender 5.2's Scale node (relative 0.5, bilinear,
    extended): a side of 6 px gets 4 cells {-1,0} {1,2} {3,4} {5,6}, clamped;
    8 px gets {0,1}..{6,7}; 7 px gets {0,1} {2,3} {4,5} {6,7}, counted from
    the bottom row."""
    assert [ms.cells(n) for n in (4, 5, 6, 7, 8, 9)] == [2, 4, 4, 4, 4, 6]
    x = np.arange(6, dtype=np.float32)[None].repeat(4, 0)
    np.testing.assert_allclose(ms.restrict(x)[0], [0.0, 1.5, 3.5, 5.0])
    x = np.arange(8, dtype=np.float32)[None].repeat(4, 0)
    np.testing.assert_allclose(ms.restrict(x)[0], [0.5, 2.5, 4.5, 6.5])
    # rows: Blender's y is up, so the odd side's clamped cell is the top row
    y = np.arange(7, dtype=np.float32)[:, None].repeat(4, 1)
    np.testing.assert_allclose(ms.restrict(y)[:, 0], [0.0, 1.5, 3.5, 5.5])
    # prolongation: bilinear with quarter weights on an even side
    b = np.zeros((2, 4), np.float32)
    b[:, 1] = 1.0
    np.testing.assert_allclose(ms.prolong(b, (4, 8))[0], [0, 0.25, 0.75, 0.75, 0.25, 0, 0, 0], atol=1e-7)
    # constants and (away from the border) linear ramps survive a round trip
    for shape in ((30, 41), (33, 32), (27, 18)):
        c = np.full(shape, 3.0, np.float32)
        np.testing.assert_allclose(ms.prolong(ms.restrict(c), shape), 3.0, rtol=1e-6)
    ramp = np.arange(40, dtype=np.float32)[None].repeat(8, 0)
    np.testing.assert_allclose(ms.prolong(ms.restrict(ramp), ramp.shape)[:, 2:-2], ramp[:, 2:-2], atol=1e-4)


def test_restricted_conductance_keeps_every_barrier_pixel():
    rng = np.random.default_rng(3)
    c = rng.uniform(0.05, 1.0, (37, 50)).astype(np.float32)
    c[rng.random(c.shape) < 0.05] = 0.0
    cc = ms.restrict_conductance(c)
    mean = ms.restrict(c)
    # a cell holding a zero is a barrier; elsewhere between min and 4^(1/4) min
    bars = ms.restrict((c == 0).astype(np.float32)) > 0
    assert (cc[bars] == 0).all()
    assert (cc[~bars] > 0).all()
    assert (cc <= mean + 1e-6).all()
    # an averaged conductance would open the barrier cells
    assert (mean[bars] > 0.1).any()


def _plane_maps(H, W, slope=(0.3, -0.2), depth0=50.0):
    n = np.empty((H, W, 3), np.float32)
    n[..., 0], n[..., 1], n[..., 2] = -slope[0], -slope[1], 1.0
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    row, col = np.mgrid[0:H, 0:W].astype(np.float32)
    depth = depth0 - (slope[0] * col - slope[1] * row) * 0.01
    return n, depth.astype(np.float32)


def _ring(mask, lo, hi):
    """Pixels at Chebyshev distance in [lo, hi] from ``mask``."""
    d = np.full(mask.shape, 10 ** 6)
    d[mask] = 0
    cur = mask.copy()
    for k in range(1, hi + 1):
        nxt = cur.copy()
        nxt[1:] |= cur[:-1]
        nxt[:-1] |= cur[1:]
        nxt[:, 1:] |= nxt[:, :-1].copy()
        nxt[:, :-1] |= nxt[:, 1:].copy()
        d[nxt & ~cur] = k
        cur = nxt
    return (d >= lo) & (d <= hi)


@pytest.mark.parametrize("method", ["explicit", "multiscale"])
def test_barrier_sphere_in_front_of_a_plane(method):
    """2 to 6 px outside a sphere's silhouette, the plane behind keeps its
    curvature (zero) to 1e-4, as with the explicit form."""
    H, W = 160, 200
    n, depth = _plane_maps(H, W)
    row, col = np.mgrid[0:H, 0:W].astype(np.float32)
    R = 45.0
    rho2 = (col - 90) ** 2 + (row - 80) ** 2
    ins = rho2 < R * R
    sz = np.sqrt(np.clip(R * R - rho2, 0, None))
    ns = np.stack([(col - 90) / R, (80 - row) / R, sz / R], -1)
    n2 = np.where(ins[..., None], ns, n).astype(np.float32)
    d2 = np.where(ins, 20.0 - sz * 0.05, depth).astype(np.float32)
    N = 150
    kw = dict(iterations=N, foreshortening=1.0, method=method)
    alone = descriptor.compute(n, depth, **kw)
    both = descriptor.compute(n2, d2, **kw)
    ring = _ring(ins, 2, 6) & both.valid
    ring &= both.conductance > 0      # outside the silhouette's own band
    assert ring.sum() > 200
    for k in ("k1", "k2"):
        a, b = getattr(alone, k), getattr(both, k)
        assert np.abs(b[ring] - a[ring]).max() < 1e-4, k
    # without barriers the sphere's slope would flood the plane
    leaky = descriptor.compute(n2, d2, silhouette_threshold=1e9, crease_angle=np.pi, **kw)
    assert np.abs(leaky.k1[ring]).max() > 1e-3


@pytest.mark.parametrize("method", ["explicit", "multiscale"])
def test_barrier_crease_on_a_folded_plane(method):
    """Two planes meeting at a 70-degree fold: each side stays flat to 1e-4
    between 2 and 6 px from the crease."""
    H, W = 120, 160
    nl, dl = _plane_maps(H, W, slope=(0.9, 0.1))
    nr, dr = _plane_maps(H, W, slope=(-0.8, 0.1))
    right = np.zeros((H, W), bool)
    right[:, 81:] = True
    n = np.where(right[..., None], nr, nl)
    depth = np.full((H, W), 50.0, np.float32)
    d = descriptor.compute(n, depth, iterations=200, method=method)
    assert d.crease.max() == 1.0
    fold = np.zeros((H, W), bool)
    fold[:, 80:82] = True
    ring = _ring(fold, 2, 6) & (d.conductance > 0)
    ring[:3] = ring[-3:] = False
    assert ring.sum() > 400
    assert np.abs(d.k1[ring]).max() < 1e-4 and np.abs(d.k2[ring]).max() < 1e-4


def _wavy(H, W, px_per_unit):
    row, col = np.mgrid[0:H, 0:W].astype(np.float64)
    X = (col - W / 2) / px_per_unit
    Y = (H / 2 - row) / px_per_unit
    r = np.hypot(X, Y)
    amp = 0.6 * px_per_unit
    h = amp * np.cos(r) / (1 + 0.2 * r)
    dr = amp * (-np.sin(r) * (1 + 0.2 * r) - 0.2 * np.cos(r)) / (1 + 0.2 * r) ** 2
    rs = np.maximum(r, 1e-9)
    zx = dr * X / rs / px_per_unit
    zy = dr * Y / rs / px_per_unit
    n = np.stack([-zx, -zy, np.ones_like(zx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32), (1000.0 - h).astype(np.float32)


def _rel(a, b, m):
    return float(np.sqrt(((a - b)[m] ** 2).sum() / (b[m] ** 2).sum()))


@pytest.mark.parametrize("iterations", [40, 150])
def test_fidelity_on_the_wavy_surface(iterations):
    """Fig. 7.2's h = cos(r) / (1 + 0.2 r): k1 and k2 within 5 % (relative L2
    over the valid pixels) of the explicit diffusion of the same reach."""
    n, depth = _wavy(240, 320, 30.0)
    ref = descriptor.compute(n, depth, iterations=iterations, foreshortening=0.4, method="explicit")
    got = descriptor.compute(n, depth, iterations=iterations, foreshortening=0.4)
    assert ms.plan(iterations, shape=depth.shape).levels >= 2
    v = ref.valid
    assert _rel(got.k1, ref.k1, v) < 0.05
    assert _rel(got.k2, ref.k2, v) < 0.05
    big = v & (np.abs(ref.mean) > np.median(np.abs(ref.mean[v])))
    assert (np.sign(got.mean[big]) == np.sign(ref.mean[big])).mean() > 0.99
    # and it did diffuse: far from the undiffused field
    raw = descriptor.compute(n, depth, iterations=0, foreshortening=0.4)
    assert _rel(raw.k1, ref.k1, v) > 4 * _rel(got.k1, ref.k1, v)


def test_importance_chooses_the_level_per_pixel():
    """Importance 0 keeps the undiffused field, 1 the full diffusion, and
    detail falls steadily in between (thesis 4.3.3)."""
    rng = np.random.default_rng(5)
    H, W = 96, 256
    g = rng.standard_normal((2, H, W)).astype(np.float32)
    c = np.ones((H, W), np.float32)
    imp = np.ones((H, W), np.float32)
    imp[:, :224] = np.linspace(0, 1, 224, dtype=np.float32)
    pl = ms.plan(200, shape=(H, W))
    full = ms.diffuse(g, c, pl)
    out = ms.diffuse(g, c, pl, importance=imp)
    np.testing.assert_allclose(out[:, :, :1], g[:, :, :1], atol=1e-6)
    np.testing.assert_allclose(out[:, 8:-8, -8:], full[:, 8:-8, -8:], atol=1e-4)
    # detail (the field's deviation from its smooth version) falls with importance
    energy = [float(np.abs(out[:, 8:-8, a:a + 32] - full[:, 8:-8, a:a + 32]).mean()) for a in range(0, 224, 32)]
    assert all(x >= y - 1e-6 for x, y in zip(energy, energy[1:]))
    assert energy[0] > 5 * energy[-1]


def test_time_scale_and_bad_input():
    rng = np.random.default_rng(1)
    g = rng.standard_normal((64, 64)).astype(np.float32)
    c = np.ones_like(g)
    pl = ms.plan(100, shape=g.shape)
    np.testing.assert_array_equal(ms.diffuse(g, c, pl, time_scale=0.0), g)
    # a quarter of the time (a smaller frame in the compositor's viewport),
    # from the same levels: a finer field than the whole plan's (its detail,
    # the deviation from the whole plan's, grows as the time shrinks)
    full = ms.diffuse(g, c, pl)
    inner = (slice(8, -8),) * 2
    dev = [float(np.abs(ms.diffuse(g, c, pl, time_scale=s) - full)[inner].mean()) for s in (1.0, 0.5, 0.25, 0.0)]
    assert dev[0] == 0.0
    assert dev[1] < dev[2] < dev[3]
    with pytest.raises(ValueError, match="time_scale"):
        ms.diffuse(g, c, pl, time_scale=2.0)
    with pytest.raises(ValueError, match="conductance"):
        ms.diffuse(g, c[:10], pl)
    with pytest.raises(ValueError, match="method"):
        descriptor.compute(np.zeros((4, 4, 3)), np.ones((4, 4)), method="fast")


def test_resolution_independence_of_the_features():
    """The same surface at 50 %, 100 % and 200 %, with the scale given as a
    fraction of the height: the convex/concave masks agree (IoU >= 0.8) after
    rescaling, with no step cap at 200 %."""
    masks = {}
    for f in (0.5, 1.0, 2.0):
        H, W = int(120 * f), int(160 * f)
        n, depth = _wavy(H, W, 12.0 * f)
        it = descriptor.iterations_for_scale(0.02, H)
        d = descriptor.compute(n, depth, iterations=it, foreshortening=0.4)
        m = d.mean > 0
        step = int(2 * f)           # sample back onto the 50 % grid
        masks[f] = m[step // 2::step, step // 2::step] if step > 1 else m
    assert descriptor.iterations_for_scale(0.02, 2160) > 500     # no silent cap at 4K
    for f in (1.0, 2.0):
        a, b = masks[0.5], masks[f][:masks[0.5].shape[0], :masks[0.5].shape[1]]
        iou = (a & b).sum() / max((a | b).sum(), 1)
        assert iou >= 0.8, (f, iou)


def test_threads_do_not_change_a_bit():
    """The steps run on row bands over threads; the result is the same bit
    for bit with one thread or several (farms split frames across machines
    with different core counts)."""
    rng = np.random.default_rng(7)
    H, W = 700, 260                      # over the threading threshold
    g = rng.standard_normal((2, H, W)).astype(np.float32)
    c = rng.uniform(0.0, 1.0, (H, W)).astype(np.float32)
    c[rng.random(c.shape) < 0.1] = 0.0
    pl = ms.plan(90, shape=(H, W))
    one = ms.diffuse(g, c, pl, workers=1)
    imp = rng.uniform(0, 1, (H, W)).astype(np.float32)
    for k in (2, 3, 8):
        np.testing.assert_array_equal(ms.diffuse(g, c, pl, workers=k), one)
        np.testing.assert_array_equal(ms.diffuse(g, c, pl, importance=imp, workers=k),
                                      ms.diffuse(g, c, pl, importance=imp, workers=1))


def _scene_maps(f):
    """A bumpy plane with a sphere in front, at ``f`` times 120x160: normals,
    depth (scene sizes in frame fractions, so every size shows the same)."""
    H, W = int(120 * f), int(160 * f)
    row, col = np.mgrid[0:H, 0:W].astype(np.float64)
    u, v = col / H, row / H                          # frame-height units
    k = 2 * np.pi / 0.12
    zx = 0.25 * np.cos(k * u) * np.sin(k * v)
    zy = -0.25 * np.sin(k * u) * np.cos(k * v)
    n = np.stack([-zx, -zy, np.ones_like(zx)], -1)
    depth = 10.0 + 0.0 * u
    R = 0.3
    rho2 = (u - 0.55) ** 2 + (v - 0.5) ** 2
    ins = rho2 < R * R
    sz = np.sqrt(np.clip(R * R - rho2, 0, None))
    ns = np.stack([(u - 0.55) / R, (0.5 - v) / R, sz / R], -1)
    n = np.where(ins[..., None], ns, n)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    depth = np.where(ins, 5.0 - sz, depth)
    return n.astype(np.float32), depth.astype(np.float32)


@pytest.mark.parametrize("kind", ["contour", "ridge", "valley"])
def test_line_masks_hold_across_resolution_percentages(kind):
    """Issue 18: the same scene at 50 %, 100 % and 200 %, its layer drawn with
    scales and sizes given at 100 %: the ink masks, brought onto the 100 %
    grid (50 %: each pixel doubled; 200 %: 2x2 blocks, ink where half of the
    block is), agree with 100 % (IoU >= 0.8 at 200 % after a 1 px dilation:
    a line a pixel wide may sit a pixel aside; >= 0.7 at 50 %, where the
    2 px line is 1 px wide: the explicit form gives the same 0.75), with no
    step cap at 200 %. Ridges and valleys too: their heights (curvatures,
    per pixel) are measured in pixels at 100 % (FrameInputs.pixel_scale):
    at 200 % ridges give 0.85 and valleys 0.86, where the heights per pixel
    of the frame gave 0.14 and 0.04; at 50 % their 1 px lines on the bumps
    give 0.64 and 0.71 either way, hence a goal of 0.6 there.)"""
    from expressive_addon.core import line_layers
    masks = {}
    for f in (0.5, 1.0, 2.0):
        n, depth = _scene_maps(4 * f)                 # 100 % is 480x640
        d = descriptor.compute(n, depth, foreshortening=0.4,
                               iterations=descriptor.iterations_for_scale(0.01, depth.shape[0]))
        spec = line_layers.LayerSpec(name=kind, kind=kind, size=2.0, scale=0.01,
                                     threshold=0.3, strong=0.0, min_length=0.0)
        inp = line_layers.FrameInputs(depth=depth, normal=n, descriptor=d, pixel_scale=f)
        a = line_layers.render_layer(spec, inp)[..., 3]
        if f == 0.5:
            a = np.repeat(np.repeat(a, 2, 0), 2, 1)
        elif f == 2.0:
            a = a.reshape(a.shape[0] // 2, 2, a.shape[1] // 2, 2).mean(axis=(1, 3))
        masks[f] = a > 0.3
    base = masks[1.0]
    assert base.sum() > 300

    def dil(x):
        return x | np.roll(x, 1, 0) | np.roll(x, -1, 0) | np.roll(x, 1, 1) | np.roll(x, -1, 1)
    for f, goal in ((0.5, 0.7 if kind == "contour" else 0.6), (2.0, 0.8)):
        m = masks[f]
        iou = (dil(base) & dil(m)).sum() / max((dil(base) | dil(m)).sum(), 1)
        assert iou >= goal, (kind, f, iou)
