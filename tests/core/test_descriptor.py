"""View-centred curvature descriptor (thesis 4.3) on synthetic orthographic maps.

Every surface is a height field z(x, y) seen by an orthographic camera looking
down -z: x = column, y = up (minus row), both in pixels unless stated; the
normal is (-z_x, -z_y, 1) normalised and the depth D0 - z. The expected tensor
is minus the Hessian of z (convex positive).
"""

import numpy as np
import pytest

from expressive_addon.core import descriptor
from expressive_addon.core.descriptor import (
    Descriptor,
    compute,
    curvedness,
    diffuse,
    exaggerate,
    shape_index,
    visualise,
)

D0 = 1000.0
FIELDS = ("k1", "k2", "dir1", "dir2", "mean", "gaussian", "tensor", "gradient",
          "silhouette", "crease", "conductance")


# --------------------------------------------------------------------------
# synthetic maps


def grid(h, w, cx=None, cy=None):
    row, col = np.mgrid[0:h, 0:w].astype(np.float64)
    cx = (w - 1) / 2 if cx is None else cx
    cy = (h - 1) / 2 if cy is None else cy
    return col - cx, cy - row


def maps(zx, zy, z, inside=None):
    n = np.stack([-zx, -zy, np.ones_like(zx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    depth = D0 - z
    if inside is not None:
        n[~inside] = (0.0, 0.0, 1.0)
        depth = np.where(inside, depth, np.inf)
    return n.astype(np.float32), depth.astype(np.float32)


def sphere(r, h=256, w=256, cx=None, cy=None, depth0=D0, concave=False):
    """Convex cap z = sqrt(r^2 - rho^2), or the concave cup z = -sqrt(...)."""
    x, y = grid(h, w, cx, cy)
    rho2 = x * x + y * y
    inside = rho2 < r * r
    s = np.sqrt(np.clip(r * r - rho2, 0.0, None))
    sign = -1.0 if concave else 1.0
    n = np.stack([sign * x, sign * y, s], -1) / r
    n[~inside] = (0.0, 0.0, 1.0)
    depth = np.where(inside, depth0 - sign * s, np.inf)
    sz = np.where(inside, s, 1.0)
    e = sign * (r * r - y * y) / sz ** 3
    f = sign * x * y / sz ** 3
    g = sign * (r * r - x * x) / sz ** 3
    return n.astype(np.float32), depth.astype(np.float32), inside, np.stack([e, f, g], -1), rho2


def bumps(h, w, wavelength_px, *, amp_slope=0.15, pixel_size=1.0):
    """Plane with sinusoid bumps z = A sin(kx) sin(ky), in world units; a pixel
    is ``pixel_size`` world units. Returns maps and the analytic energy
    mean(e^2 + 2 f^2 + g^2) = A^2 k^4 in 1/world^2."""
    x, y = grid(h, w)
    lam = wavelength_px * pixel_size
    k = 2 * np.pi / lam
    A = amp_slope / k
    X, Y = x * pixel_size, y * pixel_size
    z = A * np.sin(k * X) * np.sin(k * Y)
    zx = A * k * np.cos(k * X) * np.sin(k * Y)
    zy = A * k * np.sin(k * X) * np.cos(k * Y)
    n, _ = maps(zx, zy, z)
    depth = (100 * lam - z).astype(np.float32)
    return n, depth, A * A * k ** 4


def central(h, w, frac=0.6):
    m = np.zeros((h, w), bool)
    r0, c0 = int(round(h * (1 - frac) / 2)), int(round(w * (1 - frac) / 2))
    m[r0:h - r0, c0:w - c0] = True
    return m


def rel_error(tensor, truth):
    """Per-pixel Frobenius error of (e, f, g) tensors, relative to the truth."""
    t = tensor.astype(np.float64)
    w = np.array([1.0, 2.0, 1.0])
    num = np.sqrt(((t - truth) ** 2 * w).sum(-1))
    den = np.sqrt((truth ** 2 * w).sum(-1))
    return num / den


def assert_finite(desc):
    for name in FIELDS:
        a = getattr(desc, name)
        assert a.dtype == np.float32, name
        assert np.isfinite(a).all(), name
    assert desc.valid.dtype == bool


def assert_zero_where_invalid(desc):
    inval = ~desc.valid
    for name in FIELDS:
        assert not getattr(desc, name)[inval].any(), name


# --------------------------------------------------------------------------
# analytic surfaces


def test_sphere_tensor_matches_minus_hessian():
    r = 100.0
    n, depth, inside, truth, rho2 = sphere(r)
    d = compute(n, depth)
    assert_finite(d)
    assert isinstance(d, Descriptor)
    assert d.valid.tolist() == inside.tolist()
    mask = rho2 < (0.6 * r) ** 2
    assert np.median(rel_error(d.tensor[mask], truth[mask])) < 0.05
    # 1/r per pixel at the centre, convex positive, growing toward the rim.
    c = (128, 128)
    assert d.k1[c] == pytest.approx(1 / r, rel=0.01)
    assert d.k2[c] == pytest.approx(1 / r, rel=0.01)
    assert d.mean[c] > 0 and d.gaussian[c] > 0
    ring = (rho2 > (0.85 * r) ** 2) & (rho2 < (0.9 * r) ** 2)
    assert np.median(d.k1[ring]) > 3 / r
    assert (d.k1 >= d.k2).all()


def test_concave_cup_is_negative():
    r = 100.0
    n, depth, inside, truth, rho2 = sphere(r, concave=True)
    d = compute(n, depth)
    mask = rho2 < (0.6 * r) ** 2
    assert np.median(rel_error(d.tensor[mask], truth[mask])) < 0.05
    assert (d.mean[mask] < 0).all()
    assert d.k1[128, 128] == pytest.approx(-1 / r, rel=0.01)


@pytest.mark.parametrize("phi_deg", [0.0, 30.0])
def test_cylinder_curvature_and_directions(phi_deg):
    """Axis at angle phi from +x (counter-clockwise, y up): k1 = r^2/z^3 across
    the axis, k2 = 0 along it."""
    h, w, r = 200, 240, 80.0
    phi = np.radians(phi_deg)
    axis = np.array([np.cos(phi), np.sin(phi)])
    across = np.array([-np.sin(phi), np.cos(phi)])
    x, y = grid(h, w)
    u = x * across[0] + y * across[1]
    inside = np.abs(u) < r
    s = np.sqrt(np.clip(r * r - u * u, 0.0, None))
    sz = np.where(inside, s, 1.0)
    zx, zy = -u / sz * across[0], -u / sz * across[1]
    n, depth = maps(zx, zy, s, inside)
    n[inside] = (np.stack([u * across[0], u * across[1], s], -1) / r)[inside]
    d = compute(n, depth)
    assert_finite(d)
    kk = r * r / sz ** 3
    truth = np.stack([kk * across[0] ** 2, kk * across[0] * across[1], kk * across[1] ** 2], -1)
    mask = central(h, w) & (np.abs(u) < 0.6 * r)
    assert np.median(rel_error(d.tensor[mask], truth[mask])) < 0.05
    assert np.median(np.abs(d.k1[mask] / kk[mask] - 1)) < 0.05
    assert np.abs(d.k2[mask]).max() < 0.02 * kk[mask].min()
    assert np.abs(d.dir1[mask] @ across).min() > 0.99
    assert np.abs(d.dir2[mask] @ axis).min() > 0.99
    np.testing.assert_allclose(np.linalg.norm(d.dir1[mask], axis=-1), 1, atol=1e-5)
    np.testing.assert_allclose((d.dir1[mask] * d.dir2[mask]).sum(-1), 0, atol=1e-5)


def test_saddle_signs_and_directions():
    """z = (x^2 - y^2) / (2a): along x the curvature is -1/a, along y +1/a."""
    h, w, a = 160, 200, 150.0
    x, y = grid(h, w)
    n, depth = maps(x / a, -y / a, (x * x - y * y) / (2 * a))
    d = compute(n, depth)
    assert_finite(d)
    m = central(h, w)
    truth = np.broadcast_to([-1 / a, 0.0, 1 / a], (h, w, 3))
    assert np.median(rel_error(d.tensor[m], truth[m])) < 0.05
    assert np.median(d.k1[m]) == pytest.approx(1 / a, rel=0.05)
    assert np.median(d.k2[m]) == pytest.approx(-1 / a, rel=0.05)
    assert np.abs(d.dir1[m][:, 1]).min() > 0.99      # dir1 ~ (0, +-1)
    assert np.abs(d.dir2[m][:, 0]).min() > 0.99      # dir2 ~ (+-1, 0)
    assert np.abs(np.median(d.mean[m])) < 0.05 / a


def test_rotated_saddle_off_diagonal_sign():
    """z = x y / a: II = [[0, -1/a], [-1/a, 0]], so k1 = +1/a along (1, -1)
    (down-right in the picture, y up)."""
    h, w, a = 160, 160, 150.0
    x, y = grid(h, w)
    n, depth = maps(y / a, x / a, x * y / a)
    d = compute(n, depth)
    m = central(h, w)
    truth = np.broadcast_to([0.0, -1 / a, 0.0], (h, w, 3))
    assert np.median(rel_error(d.tensor[m], truth[m])) < 0.05
    t1 = np.array([1.0, -1.0]) / np.sqrt(2)
    assert np.abs(d.dir1[m] @ t1).min() > 0.99
    assert np.median(d.k1[m]) == pytest.approx(1 / a, rel=0.05)


def test_tilted_plane_is_flat():
    h, w = 120, 150
    x, y = grid(h, w)
    n, depth = maps(np.full_like(x, 0.7), np.full_like(x, -0.4), 0.7 * x - 0.4 * y)
    d = compute(n, depth, iterations=10)
    assert_finite(d)
    assert d.valid.all()
    assert np.abs(d.tensor).max() < 1e-5
    assert np.abs(d.k1).max() < 1e-5 and np.abs(d.k2).max() < 1e-5
    assert d.silhouette.max() == 0 and d.crease.max() == 0
    # the gradient is the plane's slope, untouched by diffusion
    np.testing.assert_allclose(d.gradient[..., 0], 0.7, rtol=1e-5)
    np.testing.assert_allclose(d.gradient[..., 1], -0.4, rtol=1e-5)


def test_foreshortening_scales_gradient():
    r = 60.0
    n, depth, inside, _, _ = sphere(r, 128, 128)
    nz = np.maximum(n[..., 2], 0.01)
    for fs in (0.0, 0.4, 1.0):
        d = compute(n, depth, foreshortening=fs)
        want = -n[..., :2] / nz[..., None] ** fs
        np.testing.assert_allclose(d.gradient[inside], want[inside], rtol=1e-4, atol=1e-6)
    # f = 0 makes curvature grow less toward the silhouette than f = 1.
    k0 = compute(n, depth, foreshortening=0.0).k1
    k1 = compute(n, depth, foreshortening=1.0).k1
    x, y = grid(128, 128)
    ring = (x * x + y * y > (0.8 * r) ** 2) & (x * x + y * y < (0.9 * r) ** 2)
    assert np.median(k0[ring]) < 0.7 * np.median(k1[ring])


# --------------------------------------------------------------------------
# singularities


def test_silhouette_from_relative_depth_step():
    h, w = 40, 60
    n = np.zeros((h, w, 3), np.float32)
    n[..., 2] = 1
    for jump, expect in ((0.2, 1.0), (0.01, 0.0)):
        for base in (1.0, 100.0):        # relative: the same at any distance
            depth = np.full((h, w), base, np.float32)
            depth[:, 30:] = base * (1 + jump)
            d = compute(n, depth)
            assert d.silhouette[5:-5, 29:31].min() == pytest.approx(expect)
            assert d.silhouette[:, :28].max() == 0 and d.silhouette[:, 32:].max() == 0


def test_background_border_is_silhouette():
    n, depth, inside, _, _ = sphere(30.0, 80, 80)
    d = compute(n, depth)
    edge = inside & ~np.pad(inside, 1)[2:, 1:-1] | inside & ~np.pad(inside, 1)[:-2, 1:-1]
    assert edge.any()
    assert (d.silhouette[edge] == 1).all() and (d.conductance[edge] == 0).all()
    assert (d.tensor[edge] == 0).all()
    assert (d.conductance[~inside] == 0).all()
    # a disc at depth 1 (log depth 0): the border is found from coverage alone
    disc = compute(np.broadcast_to([0, 0, 1.0], n.shape), np.where(inside, 1.0, np.inf))
    assert (disc.silhouette[edge] == 1).all() and (disc.conductance[edge] == 0).all()


def test_crease_blocks_diffusion():
    """Roof z = -0.8 |x|: a 77 degree ridge. The gradient on either side stays
    the plane's slope however long it diffuses; without crease detection the
    ridge is smoothed."""
    h, w = 60, 80                           # ridge between two columns
    x, y = grid(h, w)
    z = -0.8 * np.abs(x)
    zx = -0.8 * np.sign(x)
    n, depth = maps(zx, np.zeros_like(x), z)
    d = compute(n, depth, iterations=30)
    ridge = np.abs(x) <= 1
    assert d.crease[ridge].min() == 1.0 and d.crease[np.abs(x) > 1].max() == 0.0
    off = np.abs(x) >= 2
    np.testing.assert_allclose(d.gradient[..., 0][off], zx[off], rtol=1e-5)
    assert np.abs(d.tensor[off]).max() < 1e-5
    loose = compute(n, depth, iterations=30, crease_angle=np.pi)
    assert np.abs(loose.gradient[..., 0][off] - zx[off]).max() > 0.05


def two_spheres(front_bumpy=False):
    h, w = 200, 260
    fr, br = 60.0, 75.0
    nf, df, inf_, _, _ = sphere(fr, h, w, cx=100, cy=100, depth0=500.0)
    nb, db, inb, _, _ = sphere(br, h, w, cx=160, cy=110, depth0=900.0)
    if front_bumpy:
        x, y = grid(h, w)
        nf = nf.copy()
        nf[..., 0] += 0.2 * np.sin(x / 3.0) * inf_
        nf[..., 1] += 0.2 * np.cos(y / 4.0) * inf_
        nf /= np.linalg.norm(nf, axis=-1, keepdims=True)
    front = df < db
    n = np.where(front[..., None], nf, nb)
    depth = np.where(front, df, db)
    return (n, depth), (nf, df), (nb, db), inf_, inb & ~front


def _dilate(mask, k):
    """Pixels within Chebyshev distance k of a True pixel."""
    m = mask.copy()
    for _ in range(k):
        o = m.copy()
        o[1:] |= m[:-1]
        o[:-1] |= m[1:]
        m = o.copy()
        m[:, 1:] |= o[:, :-1]
        m[:, :-1] |= o[:, 1:]
    return m


def test_no_leak_across_occluding_contour():
    it = 20
    (n, depth), (nf, df), (nb, db), front, back_vis = two_spheres()
    both = compute(n, depth, iterations=it)
    alone_f = compute(nf, df, iterations=it)
    alone_b = compute(nb, db, iterations=it)
    assert_finite(both)
    # The occluder comes out exactly as when rendered alone.
    assert np.abs(both.tensor[front] - alone_f.tensor[front]).max() < 1e-6
    # The occluded sphere: far from the contour (beyond what I steps can reach)
    # it is exactly the lone sphere; near it, only its own boundary moved.
    far = back_vis & ~_dilate(front, it + 2)
    assert far.sum() > 1000
    assert np.abs(both.tensor[far] - alone_b.tensor[far]).max() < 1e-6
    # Leak: change the occluder's normals only; the occluded sphere must not move.
    (n2, depth2), *_ = two_spheres(front_bumpy=True)
    bumpy = compute(n2, depth2, iterations=it)
    scale = np.abs(both.mean[back_vis]).max()
    leak = np.abs(bumpy.mean[back_vis] - both.mean[back_vis]).max() / scale
    assert leak < 1e-6
    assert np.abs(bumpy.gradient[back_vis] - both.gradient[back_vis]).max() < 1e-6
    # The same measure sees a leak once silhouettes and creases are ignored.
    kw = dict(iterations=it, silhouette_threshold=1e9, crease_angle=np.pi)
    a, b = compute(n, depth, **kw), compute(n2, depth2, **kw)
    leaky = np.abs(b.mean[back_vis] - a.mean[back_vis]).max() / scale
    assert leaky > 1e-2


# --------------------------------------------------------------------------
# level of detail


def _energy(d, m):
    t = d.tensor[m].astype(np.float64)
    return float((t[:, 0] ** 2 + 2 * t[:, 1] ** 2 + t[:, 2] ** 2).mean())


def test_detail_energy_falls_with_iterations():
    h = w = 128
    n, depth, e_true = bumps(h, w, 16)
    m = central(h, w)
    ratios = [_energy(compute(n, depth, iterations=i), m) / e_true for i in (0, 5, 20, 50)]
    assert 0.8 < ratios[0] < 1.05
    assert all(a > 1.5 * b for a, b in zip(ratios, ratios[1:])), ratios


def test_detail_energy_falls_as_surface_recedes():
    """The same bumpy surface with 32, 16 then 8 pixels per bump: in world units,
    a fixed number of iterations removes more of its detail the farther it is."""
    h = w = 128
    m = central(h, w)
    out = {}
    for it in (0, 10):
        rs = []
        for px_per_bump in (32, 16, 8):
            p = 1.0 / px_per_bump            # world size of a pixel; bump = 1 unit
            n, depth, e_true = bumps(h, w, px_per_bump, pixel_size=p)
            d = compute(n, depth, iterations=it, pixel_size=p)
            rs.append(_energy(d, m) / e_true)
        out[it] = rs
    r10 = out[10]
    assert r10[0] > 1.5 * r10[1] > 1.5 * 1.5 * r10[2], out
    assert r10[2] < 0.1 * r10[0]
    assert out[0][2] > 0.5 * out[0][0]      # without diffusion most detail survives


def test_importance_map():
    """The explicit reference's importance: a pixel is frozen after its steps."""
    h, w, it = 96, 128, 20
    n, depth, _ = bumps(h, w, 12)
    imp = np.zeros((h, w), np.float32)
    imp[:, w // 2:] = 1.0
    d = compute(n, depth, iterations=it, importance=imp, method="explicit")
    d0 = compute(n, depth, iterations=0, method="explicit")
    dn = compute(n, depth, iterations=it, method="explicit")
    left = np.zeros((h, w), bool)
    left[:, :w // 2 - 1] = True            # 1 pixel for the Sobel stencil
    np.testing.assert_array_equal(d.tensor[left], d0.tensor[left])
    np.testing.assert_array_equal(d.gradient[:, :w // 2], d0.gradient[:, :w // 2])
    right = np.zeros((h, w), bool)
    right[:, w // 2 + it + 2:] = True
    np.testing.assert_allclose(d.tensor[right], dn.tensor[right], atol=1e-7)
    assert np.abs(d.tensor[:, w // 2 + 4:] - d0.tensor[:, w // 2 + 4:]).max() > 1e-3
    # a uniform importance of 1/2 is half the iterations
    half = compute(n, depth, iterations=it, importance=np.full((h, w), 0.5), method="explicit")
    np.testing.assert_array_equal(half.tensor, compute(n, depth, iterations=it // 2, method="explicit").tensor)
    # NaN importance counts as 0
    nan = compute(n, depth, iterations=it, importance=np.full((h, w), np.nan), method="explicit")
    np.testing.assert_array_equal(nan.tensor, d0.tensor)


def naive_diffusion(g, c, iterations, counts=None, step=0.25):
    """Whole-frame float64 reference: g += step * sum_q min(c_p, c_q) (g_q - g_p)."""
    g = g.astype(np.float64).copy()
    c = c.astype(np.float64)
    cx = step * np.minimum(c[:, 1:], c[:, :-1])
    cy = step * np.minimum(c[1:], c[:-1])
    for it in range(1, iterations + 1):
        u = np.zeros_like(g)
        fx = (g[:, :, 1:] - g[:, :, :-1]) * cx
        fy = (g[:, 1:] - g[:, :-1]) * cy
        u[:, :, :-1] += fx
        u[:, :, 1:] -= fx
        u[:, :-1] += fy
        u[:, 1:] -= fy
        if counts is not None:
            u *= counts >= it
        g += u
    return g


def test_diffusion_matches_reference_and_ignores_strips_and_threads(monkeypatch):
    rng = np.random.default_rng(1)
    h, w, it = 70, 50, 9
    g = rng.standard_normal((2, h, w)).astype(np.float32)
    c = rng.random((h, w)).astype(np.float32)
    c[rng.random((h, w)) < 0.2] = 0.0
    counts = rng.integers(0, it + 1, (h, w))
    for cnt in (None, counts):
        want = naive_diffusion(g, c, it, cnt)
        ref = diffuse(g.copy(), c, it, counts=cnt)
        np.testing.assert_allclose(ref, want, atol=2e-6)
        # pixels with c = 0 all around never move, nor do pixels with count 0
        monkeypatch.setattr(descriptor, "_BLOCK_PIXELS", 7 * w)      # strips of 8 rows
        for workers in (1, 2, 3):
            got = diffuse(g.copy(), c, it, counts=cnt, workers=workers)
            np.testing.assert_array_equal(got, ref)
        monkeypatch.undo()
    frozen = counts == 0
    np.testing.assert_array_equal(diffuse(g.copy(), c, it, counts=counts)[:, frozen], g[:, frozen])


def test_threads_and_bands_do_not_change_the_result(monkeypatch):
    """A frame big enough to be threaded, with background and importance."""
    n, depth, _, _, _ = sphere(150.0, 400, 420)
    bn, bd, _ = bumps(400, 420, 10)
    inside = np.isfinite(depth)
    n = np.where(inside[..., None], n, bn)
    depth = np.where(inside, depth, bd + 1000)
    depth[:20, :30] = np.inf
    imp = np.linspace(0, 1, 420, dtype=np.float32)[None].repeat(400, 0)
    a = compute(n, depth, iterations=7, importance=imp, workers=1)
    monkeypatch.setattr(descriptor, "_BLOCK_PIXELS", 420 * 15)    # bands of 15 rows
    for k in (1, 2, 3):
        b = compute(n, depth, iterations=7, importance=imp, workers=k)
        for name in FIELDS + ("valid",):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)


# --------------------------------------------------------------------------
# units


def test_pixel_size_gives_world_units():
    n, depth, inside, _, _ = sphere(50.0, 128, 128)
    px = compute(n, depth, iterations=5)
    p = 0.02
    wd = compute(n, depth, iterations=5, pixel_size=p)
    for name in ("k1", "k2", "mean", "tensor"):
        np.testing.assert_allclose(getattr(wd, name), getattr(px, name) / p, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(wd.gaussian, px.gaussian / p ** 2, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(wd.dir1, px.dir1)
    np.testing.assert_array_equal(wd.gradient, px.gradient)
    # sphere of radius 50 px = 1 world unit: k = 1 at the centre
    assert wd.k1[64, 64] == pytest.approx(1.0, rel=0.01)
    # a per-pixel map (perspective); non-finite entries make pixels invalid
    pmap = np.linspace(0.01, 0.03, 128, dtype=np.float32)[None, :].repeat(128, 0)
    pmap[0:3, 60:70] = np.inf
    m = compute(n, depth, iterations=5, pixel_size=pmap)
    ok = m.valid
    np.testing.assert_allclose(m.k1[ok], px.k1[ok] / pmap[ok], rtol=1e-5, atol=1e-6)
    assert not m.valid[0:3, 60:70].any() and not m.k1[0:3, 60:70].any()


# --------------------------------------------------------------------------
# bad input


def test_bad_normals_never_give_nan():
    n, depth, inside, _, _ = sphere(40.0, 100, 100)
    ref = compute(n, depth, iterations=5)
    bad = n.copy()
    bad[50, 50] = (np.nan, 0, 1)
    bad[40, 45] = (np.inf, 0, 0)
    bad[60, 55] = (0, 0, 0)
    bad[55, 40] = (0.3, 0.2, -0.5)          # back-facing: clamped, still valid
    bad[45, 60] = (3e38, 3e38, 3e38)        # overflows when squared
    d = compute(bad, depth, iterations=5)
    assert_finite(d)
    assert_zero_where_invalid(d)
    assert not d.valid[50, 50] and not d.valid[40, 45] and not d.valid[60, 55]
    assert d.valid[55, 40] and d.valid[45, 60]
    # far from the damage nothing changed
    np.testing.assert_array_equal(d.tensor[:25], ref.tensor[:25])


def test_non_unit_normals_are_renormalised():
    n, depth, inside, _, _ = sphere(40.0, 100, 100)
    scale = np.linspace(0.2, 5.0, 100, dtype=np.float32)[:, None, None]
    a = compute(n, depth, iterations=3)
    b = compute(n * scale, depth, iterations=3)
    np.testing.assert_allclose(b.tensor, a.tensor, rtol=1e-4, atol=1e-6)
    c = compute(n.astype(np.float64), depth.astype(np.float64), iterations=3)
    assert c.k1.dtype == np.float32
    np.testing.assert_allclose(c.tensor, a.tensor, rtol=1e-5, atol=1e-7)


def test_inputs_are_not_modified():
    n, depth, inside, _, _ = sphere(40.0, 100, 100)
    n[5, 5] = (np.nan, 0, 0)
    n[50, 50] *= 3
    depth[6, 6] = -1
    imp = np.full((100, 100), np.nan, np.float32)
    pmap = np.full((100, 100), 0.5, np.float32)
    copies = [a.copy() for a in (n, depth, imp, pmap)]
    compute(n, depth, iterations=3, importance=imp, pixel_size=pmap)
    for a, b in zip((n, depth, imp, pmap), copies):
        np.testing.assert_array_equal(a, b)


def test_bad_depth_is_background():
    n, depth, inside, _, _ = sphere(40.0, 100, 100)
    dep = depth.copy()
    dep[50, 50] = np.nan
    dep[51, 51] = 0.0
    dep[52, 52] = -3.0
    d = compute(n, dep, iterations=5)
    assert_finite(d)
    assert not d.valid[50, 50] and not d.valid[51, 51] and not d.valid[52, 52]
    assert d.silhouette[49, 49] == 1.0


def test_all_background():
    n = np.zeros((30, 40, 3), np.float32)
    for depth in (np.full((30, 40), np.inf), np.full((30, 40), np.nan), np.zeros((30, 40))):
        d = compute(n, depth, iterations=4, importance=np.ones((30, 40)), pixel_size=0.1)
        assert_finite(d)
        assert not d.valid.any()
        for name in FIELDS:
            assert not getattr(d, name).any(), name
        assert d.dir1.shape == (30, 40, 2) and d.tensor.shape == (30, 40, 3)
        rgb = visualise(d)
        assert rgb.shape == (30, 40, 3) and np.isfinite(rgb).all()


@pytest.mark.parametrize("h,w", [(1, 1), (1, 7), (7, 1), (2, 2)])
def test_tiny_images(h, w):
    n = np.zeros((h, w, 3), np.float32)
    n[..., 0], n[..., 2] = 0.3, 0.9
    d = compute(n, np.full((h, w), 5.0), iterations=3, importance=np.ones((h, w)))
    assert_finite(d)
    assert d.valid.all()
    assert np.abs(d.tensor).max() < 1e-6
    assert d.k1.shape == (h, w)


def test_shape_errors_are_clear():
    n = np.zeros((10, 12, 3), np.float32)
    n[..., 2] = 1
    depth = np.ones((10, 12), np.float32)
    with pytest.raises(ValueError, match=r"normal must have shape \(H, W, 3\); got shape \(10, 12\)"):
        compute(depth, depth)
    with pytest.raises(ValueError, match=r"\(H, W, 3\); got shape \(10, 12, 4\)"):
        compute(np.zeros((10, 12, 4)), depth)
    with pytest.raises(ValueError, match=r"depth must have shape \(H, W\); got shape \(10, 12, 1\)"):
        compute(n, depth[..., None])
    with pytest.raises(ValueError, match=r"depth shape \(12, 10\) does not match normal shape \(10, 12, 3\)"):
        compute(n, depth.T)
    with pytest.raises(ValueError, match=r"importance must have shape \(10, 12\).*got shape \(12, 10\)"):
        compute(n, depth, iterations=3, importance=np.ones((12, 10)))
    with pytest.raises(ValueError, match=r"pixel_size must be a scalar or have shape \(10, 12\)"):
        compute(n, depth, pixel_size=np.ones(3))
    with pytest.raises(ValueError, match="pixel_size must be finite and > 0"):
        compute(n, depth, pixel_size=0.0)
    with pytest.raises(ValueError, match="iterations must be a non-negative integer"):
        compute(n, depth, iterations=-1)
    with pytest.raises(ValueError, match="iterations must be a non-negative integer"):
        compute(n, depth, iterations=2.5)
    with pytest.raises(ValueError, match="step must be finite"):
        compute(n, depth, step=0.3)
    with pytest.raises(ValueError, match="eps must be finite"):
        compute(n, depth, eps=0.0)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        compute(n, depth, workers=0)
    with pytest.raises(ValueError, match="at least 1x1"):
        compute(np.zeros((0, 4, 3)), np.zeros((0, 4)))


# --------------------------------------------------------------------------
# shape space and exaggeration


def test_exaggerate_identities():
    x = np.linspace(0, 1, 101, dtype=np.float32)
    np.testing.assert_allclose(exaggerate(x, 0.0), x, atol=1e-7)
    for beta in (-4.0, -1.0, 0.5, 3.0):
        e = exaggerate(x, beta)
        assert e.dtype == np.float32
        assert e[0] == 0.0 and e[-1] == pytest.approx(1.0)
        assert (np.diff(e) > 0).all()
        inner = e[1:-1] - x[1:-1]
        assert (inner < 0).all() if beta > 0 else (inner > 0).all()
        np.testing.assert_allclose(exaggerate(-x, beta), -e)
    assert exaggerate(0.5, np.log(3.0)) == pytest.approx(0.25)   # 0.5 / (3 * 0.5 + 0.5)
    for beta in (-1e3, 1e3):                                      # extreme: a step, no NaN
        e = exaggerate(x, beta)
        assert np.isfinite(e).all() and e[0] == 0 and e[-1] == 1


def test_shape_index_and_curvedness():
    assert shape_index(1.0, 1.0) == pytest.approx(1.0)
    assert shape_index(-2.0, -2.0) == pytest.approx(-1.0)
    assert shape_index(1.0, -1.0) == pytest.approx(0.0)
    assert shape_index(1.0, 0.0) == pytest.approx(0.5)
    assert shape_index(0.0, -1.0) == pytest.approx(-0.5)
    assert shape_index(0.0, 0.0) == 0.0
    assert shape_index(-1.0, 1.0) == pytest.approx(0.0)          # unsorted input
    assert curvedness(3.0, -3.0) == pytest.approx(3.0)
    assert curvedness(0.0, 0.0) == 0.0
    # on descriptors
    r = 80.0
    for concave, want in ((False, 1.0), (True, -1.0)):
        n, depth, inside, _, rho2 = sphere(r, 200, 200, concave=concave)
        d = compute(n, depth)
        # The camera's height field is umbilic only at the centre of the cap.
        m = rho2 < (0.1 * r) ** 2
        s = shape_index(d.k1, d.k2)
        assert s.dtype == np.float32 and np.isfinite(s).all()
        assert np.abs(s[m] - want).max() < 0.02
        np.testing.assert_allclose(np.median(curvedness(d.k1, d.k2)[m]), 1 / r, rtol=0.02)
    h, w, a = 100, 100, 100.0
    x, y = grid(h, w)
    n, depth = maps(x / a, -y / a, (x * x - y * y) / (2 * a))
    s = shape_index(*(lambda d: (d.k1, d.k2))(compute(n, depth)))
    assert np.abs(s[central(h, w)]).max() < 0.02
    flat = compute(*maps(np.zeros((8, 8)), np.zeros((8, 8)), np.zeros((8, 8))))
    assert not shape_index(flat.k1, flat.k2).any()


def test_visualise_colours():
    n, depth, inside, _, _ = sphere(60.0, 160, 160)
    cup = sphere(60.0, 160, 160, concave=True)
    for nn, dd, convex in ((n, depth, True), (cup[0], cup[1], False)):
        d = compute(nn, dd, iterations=2)
        rgb = visualise(d)
        assert rgb.shape == (160, 160, 3) and rgb.dtype == np.float32
        assert np.isfinite(rgb).all() and rgb.min() >= 0 and rgb.max() <= 1
        r, g, b = rgb[80, 80]
        assert (b > r + 0.2) if convex else (r > b + 0.2)
        assert (rgb[~inside] == 1).all()                    # background white
        assert (rgb[d.valid & (d.conductance == 0)] == 0).all()   # singularities black
