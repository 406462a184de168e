"""Apparent relief descriptor (thesis 4.2.2): filters, Di Zenzo, rescaling."""

import numpy as np
import pytest

from expressive_addon.core.relief import (
    apparent_relief,
    di_zenzo,
    gaussian_derivatives,
    gaussian_kernels,
)

H, W = 48, 64


def pixel_grid(h=H, w=W):
    """x = column, y = up (minus row), both in pixels."""
    row, col = np.mgrid[0:h, 0:w].astype(np.float64)
    return col, -row


def interior(a, margin):
    return a[margin:-margin, margin:-margin]


def tensor_eig(t):
    """(k1, k2, angle of t1) of (..., 3) tensors (e, f, g), k1 >= k2."""
    e, f, g = (t[..., i].astype(np.float64) for i in range(3))
    m = 0.5 * (e + g)
    rad = np.hypot(0.5 * (e - g), f)
    return m + rad, m - rad, 0.5 * np.arctan2(2 * f, e - g)


def sphere_normals(r, h=H, w=W, cx=None, cy=None):
    """Orthographic sphere of radius r pixels centred at pixel (cx, cy)."""
    row, col = np.mgrid[0:h, 0:w].astype(np.float64)
    cx = (w - 1) / 2 if cx is None else cx
    cy = (h - 1) / 2 if cy is None else cy
    x, y = (col - cx) / r, -(row - cy) / r
    inside = x * x + y * y < 1.0
    nz = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, None))
    n = np.stack([x, y, nz], -1).astype(np.float32)
    n[~inside] = (0.0, 0.0, 1.0)
    return n, inside


# --------------------------------------------------------------------------
# Gaussian derivatives


def test_kernels():
    for sigma in (0.5, 1.0, 2.3):
        g, dg = gaussian_kernels(sigma)
        radius = (len(g) - 1) // 2
        assert radius == max(1, int(np.ceil(3 * sigma)))
        k = np.arange(-radius, radius + 1)
        np.testing.assert_allclose(g.sum(), 1.0)
        np.testing.assert_allclose(g, g[::-1])
        np.testing.assert_allclose(dg, -dg[::-1])
        np.testing.assert_allclose((k * dg).sum(), 1.0)


@pytest.mark.parametrize("sigma", [0.7, 1.0, 2.5])
def test_linear_ramp_slope_is_exact(sigma):
    x, y = pixel_grid()
    img = 0.3 * x - 0.7 * y + 5.0
    dx, dy = gaussian_derivatives(img, sigma)
    assert dx.dtype == np.float32 and dy.dtype == np.float32 and dx.shape == img.shape
    m = int(np.ceil(3 * sigma))
    np.testing.assert_allclose(interior(dx, m), 0.3, atol=2e-5)
    np.testing.assert_allclose(interior(dy, m), -0.7, atol=2e-5)


def test_row_ramp_gives_negative_dy():
    # brighter downward (increasing row) = decreasing with y up
    img = np.tile(np.arange(H, dtype=np.float32)[:, None], (1, W))
    dx, dy = gaussian_derivatives(img, 1.0)
    np.testing.assert_allclose(interior(dy, 3), -1.0, atol=1e-5)
    np.testing.assert_allclose(interior(dx, 3), 0.0, atol=1e-5)


def test_quadratic_gives_linear_derivative():
    x, y = pixel_grid()
    x0, y0 = 30.0, -20.0
    img = 0.01 * (x - x0) ** 2 + 0.02 * (y - y0) ** 2 + 0.005 * (x - x0) * (y - y0)
    dx, dy = gaussian_derivatives(img, 1.5)
    m = 5
    np.testing.assert_allclose(
        interior(dx, m), interior(0.02 * (x - x0) + 0.005 * (y - y0), m), atol=1e-4)
    np.testing.assert_allclose(
        interior(dy, m), interior(0.04 * (y - y0) + 0.005 * (x - x0), m), atol=1e-4)


def test_edges_are_replicated_not_zero_padded():
    img = np.full((10, 12), 7.0)
    dx, dy = gaussian_derivatives(img, 2.0)
    np.testing.assert_array_equal(dx, 0.0)  # zero padding would show a step at the border
    np.testing.assert_array_equal(dy, 0.0)


@pytest.mark.parametrize("sigma", [0.0, -1.0, np.nan, np.inf, "a", None])
def test_bad_sigma(sigma):
    with pytest.raises(ValueError, match="sigma"):
        gaussian_derivatives(np.zeros((5, 5)), sigma)


@pytest.mark.parametrize(
    "img", [np.zeros(5), np.zeros((4, 4, 3)), np.zeros((0, 4)), np.array([[1.0, np.nan]])])
def test_bad_image(img):
    with pytest.raises(ValueError):
        gaussian_derivatives(img, 1.0)


# --------------------------------------------------------------------------
# Di Zenzo


@pytest.mark.parametrize("r", [10.0, 20.0])
def test_di_zenzo_sphere_centre(r):
    n, _ = sphere_normals(r, 64, 64)
    lam, t = di_zenzo(n, 1.0, return_tensor=True)
    c = 32, 32  # within r / 2 of the centre, where nx, ny are exactly linear
    assert lam.dtype == np.float32 and lam.shape == (64, 64)
    np.testing.assert_allclose(lam[c], 1 / r**2, rtol=1e-4)
    np.testing.assert_allclose(np.sqrt(lam[c]), 1 / r, rtol=1e-4)
    np.testing.assert_allclose(t[c], [1 / r**2, 0.0, 1 / r**2], rtol=1e-4, atol=1e-8)


def test_di_zenzo_sphere_uniform_inside_and_strong_at_silhouette():
    # orthographic sphere: (nx, ny) = (x, y) / r is linear, so T = I / r^2
    # everywhere 3 sigma inside the rim; the jump to the background (n = 0)
    # makes the silhouette strong (the overflow noted at the end of 4.2.2)
    r = 25.0
    n, inside = sphere_normals(r, 64, 64)
    row, col = np.mgrid[0:64, 0:64]
    dist = np.hypot(col - 31.5, row - 31.5)
    lam = di_zenzo(np.where(inside[..., None], n, 0), 1.0)
    deep = dist < r - 4
    np.testing.assert_allclose(lam[deep], 1 / r**2, rtol=1e-3)
    rim = np.abs(dist - r) < 1
    assert np.median(lam[rim]) > 20 / r**2


def test_di_zenzo_cylinder_is_rank_one():
    # nx varies with x only: T = diag(a^2, 0), dominant eigenvalue a^2
    x, y = pixel_grid()
    a = 0.01
    n = np.zeros((H, W, 3), np.float32)
    n[..., 0] = a * (x - W / 2)
    n[..., 2] = 1.0
    lam, t = di_zenzo(n, 2.0, return_tensor=True)
    np.testing.assert_allclose(interior(lam, 6), a * a, rtol=1e-3)
    np.testing.assert_allclose(interior(t[..., 2], 6), 0.0, atol=1e-9)
    np.testing.assert_allclose(interior(t[..., 1], 6), 0.0, atol=1e-9)


def test_di_zenzo_rotation_invariant():
    # a ramp of the normal along a diagonal gives the same strength
    x, y = pixel_grid()
    a = 0.02
    d = (x + y) / np.sqrt(2)
    n = np.zeros((H, W, 3), np.float32)
    n[..., 0] = a * d / np.sqrt(2)
    n[..., 1] = a * d / np.sqrt(2)
    n[..., 2] = 1.0
    np.testing.assert_allclose(interior(di_zenzo(n, 1.0), 4), a * a, rtol=1e-3)


@pytest.mark.parametrize("normal", [np.zeros((4, 4)), np.zeros((4, 4, 1)), np.zeros((4, 4, 4)),
                                    np.zeros((4, 4, 3), int)])
def test_di_zenzo_bad_normal(normal):
    with pytest.raises(ValueError, match="normal"):
        di_zenzo(normal, 1.0)


# --------------------------------------------------------------------------
# apparent relief


def random_tensor(rng, h=H, w=W):
    k1 = rng.uniform(-2, 2, (h, w))
    k2 = rng.uniform(-2, 2, (h, w))
    ang = rng.uniform(0, np.pi, (h, w))
    c, s = np.cos(ang), np.sin(ang)
    e = k1 * c * c + k2 * s * s
    g = k1 * s * s + k2 * c * c
    f = (k1 - k2) * c * s
    return np.stack([e, f, g], -1).astype(np.float32)


def test_apparent_relief_keeps_directions_and_sets_mean():
    rng = np.random.default_rng(0)
    n, inside = sphere_normals(20.0)
    ii = random_tensor(rng)
    out, L = apparent_relief(n, ii, sigma=1.5, scale=10.0, valid=inside)
    assert out.dtype == np.float32 and L.dtype == np.float32
    assert out.shape == ii.shape and L.shape == inside.shape
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(L))
    assert np.all((L >= 0) & (L <= 1))

    lam = di_zenzo(np.where(inside[..., None], n, 0), 1.5)
    np.testing.assert_allclose(L[inside], np.tanh(10.0 * np.sqrt(lam[inside])), rtol=1e-5)
    assert L[inside].min() > 0.3

    k1, k2, a = tensor_eig(ii)
    k1p, k2p, ap = tensor_eig(out)
    h = 0.5 * (k1 + k2)
    ok = inside & (np.abs(h) >= 0.05 * np.maximum(np.abs(k1), np.abs(k2))) & (np.abs(k1 - k2) > 1e-3)
    assert ok.sum() > 500
    # same principal directions (angles modulo pi) ...
    diff = np.angle(np.exp(2j * (ap - a))) / 2
    np.testing.assert_allclose(diff[ok], 0.0, atol=1e-3)
    # ... same sign of H, |H'| = L
    hp = 0.5 * (k1p + k2p)
    np.testing.assert_allclose(np.abs(hp[ok]), L[ok], rtol=1e-4)
    assert np.all(np.sign(hp[ok]) == np.sign(h[ok]))
    # the ratio k2/k1 is unchanged
    np.testing.assert_allclose(k1p[ok] * k2[ok], k2p[ok] * k1[ok], atol=1e-4)


def test_apparent_relief_background_is_zero():
    n, inside = sphere_normals(15.0)
    n[~inside] = np.nan  # background may hold anything
    ii = np.ones((H, W, 3), np.float32)
    ii[~inside] = np.nan
    out, L = apparent_relief(n, ii, sigma=1.0, scale=5.0, valid=inside)
    np.testing.assert_array_equal(out[~inside], 0.0)
    np.testing.assert_array_equal(L[~inside], 0.0)
    assert np.all(np.isfinite(out)) and np.all(out[inside] != 0)


def test_apparent_relief_flat_and_saddle_tensors_are_finite():
    n, _ = sphere_normals(20.0)
    ii = np.zeros((H, W, 3), np.float32)
    ii[: H // 2] = 0.0                   # flat: II = 0
    ii[H // 2:] = (1.0, 0.3, -1.0)       # pure saddle: H = 0
    out, L = apparent_relief(n, ii, sigma=1.0, scale=4.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[: H // 2], 0.0)
    k1, k2, a = tensor_eig(out[H // 2:])
    _, _, ao = tensor_eig(ii[H // 2:])
    # bounded by L / min_mean_ratio, directions kept
    assert np.all(np.maximum(np.abs(k1), np.abs(k2)) <= L[H // 2:] / 0.05 * (1 + 1e-5))
    lit = L[H // 2:] > 1e-3
    assert lit.sum() > 100
    np.testing.assert_allclose(np.angle(np.exp(2j * (a - ao)))[lit] / 2, 0.0, atol=1e-4)


def test_apparent_relief_flat_normals_give_zero():
    n = np.zeros((H, W, 3), np.float32)
    n[..., 2] = 1.0
    rng = np.random.default_rng(3)
    out, L = apparent_relief(n, random_tensor(rng), sigma=2.0, scale=3.0)
    np.testing.assert_array_equal(L, 0.0)
    np.testing.assert_array_equal(out, 0.0)


def test_apparent_relief_scale_increases_L():
    n, inside = sphere_normals(20.0)
    ii = np.ones((H, W, 3), np.float32)
    _, l1 = apparent_relief(n, ii, scale=1.0, valid=inside)
    _, l2 = apparent_relief(n, ii, scale=5.0, valid=inside)
    assert np.all(l2[inside] > l1[inside])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(tensor_os=np.zeros((H, W, 2))), "tensor_os"),
        (dict(tensor_os=np.zeros((H + 1, W, 3))), "tensor_os"),
        (dict(valid=np.ones((H, W + 1), bool)), "valid"),
        (dict(sigma=0.0), "sigma"),
        (dict(scale=-1.0), "scale"),
        (dict(scale=np.nan), "scale"),
        (dict(min_mean_ratio=0.0), "min_mean_ratio"),
        (dict(normal=np.zeros((H, W))), "normal"),
        (dict(normal=np.full((H, W, 3), np.nan, np.float32)), "normal"),
        (dict(tensor_os=np.full((H, W, 3), np.inf, np.float32)), "tensor_os"),
    ],
)
def test_apparent_relief_bad_input(kwargs, match):
    args = dict(normal=np.zeros((H, W, 3), np.float32), tensor_os=np.zeros((H, W, 3), np.float32))
    args.update(kwargs)
    normal, tensor = args.pop("normal"), args.pop("tensor_os")
    with pytest.raises(ValueError, match=match):
        apparent_relief(normal, tensor, **args)


def test_image_plane_tensor_reproduces_principal_frame():
    from expressive_addon.core import relief
    from expressive_addon.core.descriptor import principal
    rng = np.random.default_rng(3)
    k1 = rng.uniform(0.5, 2.0, (4, 5)).astype(np.float32)
    k2 = rng.uniform(-1.0, 0.4, (4, 5)).astype(np.float32)
    ang = rng.uniform(0, np.pi, (4, 5))
    d = np.dstack([np.cos(ang), np.sin(ang)]).astype(np.float32) * 3.0  # not unit on purpose
    t = relief.image_plane_tensor(k1, k2, d)
    a1, a2, e1 = principal(t[..., 0], t[..., 1], t[..., 2])
    assert np.allclose(a1, k1, atol=1e-5) and np.allclose(a2, k2, atol=1e-5)
    assert np.allclose(np.abs((e1 * d / 3.0).sum(-1)), 1.0, atol=1e-4)
    # A direction pointing at the camera (zero in the image plane) gives zero.
    d[0, 0] = 0
    assert (relief.image_plane_tensor(k1, k2, d)[0, 0] == 0).all()
    with pytest.raises(ValueError):
        relief.image_plane_tensor(k1, k2, d[..., :1])
