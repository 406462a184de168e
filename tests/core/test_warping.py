"""Light Warping reference maths (thesis 5.2, appendix A): W, W^-1, the
Jacobian J, the frame, Ashikhmin-Shirley, warped shading and AO."""

import numpy as np
import pytest

from expressive_addon.core.warping import (
    ashikhmin_shirley,
    fibonacci_sphere,
    frame_from_directions,
    from_frame,
    inverse_warp,
    jacobian,
    light_warping_shade,
    to_frame,
    warp,
    warp_factors,
    warped_ambient_occlusion,
)

SPHERE = fibonacci_sphere(20000)
LAMBDAS = [(1.0, 1.0), (1.5, 0.7), (1.7, 1.7), (0.6, 0.6), (1.7, 0.58), (0.8, 1.3)]
Z = np.array([0.0, 0.0, 1.0], np.float32)


def printed_jacobian(l, lu, lv):
    """Chapter 5 / appendix A formula, evaluated literally in float64."""
    l = np.asarray(l, np.float64)
    h = 1 + l[..., 2]
    return 4 * lu**3 * lv**3 * h**2 / (lu**2 * lv**2 * h**2 + lv**2 * l[..., 0]**2 + lu**2 * l[..., 1]**2)**2


def stereo(l):
    l = np.asarray(l, np.float64)
    return l[..., :2] / (1 + l[..., 2:3])


def test_warp_factors():
    k = np.linspace(-5, 5, 101)
    lam = warp_factors(k, 0.8)
    assert lam.dtype == np.float32
    np.testing.assert_allclose(warp_factors(0.0, 3.0), 1.0)
    np.testing.assert_allclose(lam * warp_factors(-k, 0.8), 1.0, rtol=1e-6)
    assert np.all(lam[k > 0] > 1) and np.all(lam[k < 0] < 1)      # convex positive
    assert np.all(np.diff(lam) > 0)
    big = warp_factors(np.array([-1e9, 1e9]), 1.0)
    np.testing.assert_allclose(big, [1 / np.sqrt(3), np.sqrt(3)], rtol=1e-5)
    np.testing.assert_allclose(warp_factors(k, 0.0), 1.0)


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_warp_is_a_bijection_of_the_sphere(lu, lv):
    w = warp(SPHERE, lu, lv)
    assert w.dtype == np.float32 and w.shape == SPHERE.shape
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=2e-6)
    np.testing.assert_allclose(inverse_warp(w, lu, lv), SPHERE, atol=2e-5)
    np.testing.assert_allclose(warp(inverse_warp(SPHERE, lu, lv), lu, lv), SPHERE, atol=2e-5)
    # fixed points: the view direction and its antipode
    np.testing.assert_allclose(warp(Z, lu, lv), Z, atol=1e-7)
    np.testing.assert_allclose(warp(-Z, lu, lv), -Z, atol=1e-7)
    assert np.all(np.isfinite(warp(-Z, lu, lv)))


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_warp_scales_the_stereographic_plane(lu, lv):
    """W = S^-1 o diag(lam_u, lam_v) o S (thesis fig 5.9)."""
    sel = SPHERE[SPHERE[:, 2] > -0.9]
    w = warp(sel, lu, lv)
    np.testing.assert_allclose(stereo(w), stereo(sel) * [lu, lv], rtol=1e-4, atol=1e-6)


def test_warp_identity_and_direction_of_motion():
    np.testing.assert_allclose(warp(SPHERE, 1.0, 1.0), SPHERE, atol=1e-6)
    side = SPHERE[np.abs(SPHERE[:, 2]) < 0.99]
    assert np.all(warp(side, 1.4, 1.4)[:, 2] < side[:, 2])          # lam > 1: away from z
    assert np.all(warp(side, 0.7, 0.7)[:, 2] > side[:, 2])          # lam < 1: toward z
    # the plane through z and u is kept when only lam_u changes
    l = np.array([0.6, 0.0, 0.8], np.float32)
    assert warp(l, 1.5, 0.3)[1] == 0.0


def test_warp_near_antipode_is_stable():
    eps = np.array([1e-3, 1e-5, 1e-8, 1e-12])
    l = np.stack([eps, 0 * eps, -np.sqrt(1 - eps**2)], -1).astype(np.float32)
    w = warp(l, 1.5, 0.7)
    assert np.all(np.isfinite(w))
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(inverse_warp(w, 1.5, 0.7), l, atol=1e-6)
    # near -z, stereographic coordinates are large: a = lu/(1+lz) ~ 2/eps, a' = lam a
    # so the warped direction is closer to -z by 1/lam: w_u ~ eps / lam
    np.testing.assert_allclose(w[:, 0], eps / 1.5, rtol=1e-3)


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_jacobian_matches_printed_formula(lu, lv):
    sel = SPHERE[SPHERE[:, 2] > -0.99].astype(np.float64)
    sel /= np.linalg.norm(sel, axis=-1, keepdims=True)
    J = jacobian(sel, lu, lv)
    assert J.dtype == np.float32
    np.testing.assert_allclose(J, printed_jacobian(sel, lu, lv), rtol=2e-5)


def test_jacobian_is_one_without_warp():
    np.testing.assert_allclose(jacobian(SPHERE, 1.0, 1.0), 1.0, rtol=1e-6)
    np.testing.assert_allclose(jacobian(-Z, 1.0, 1.0), 1.0)


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_jacobian_mean_over_sphere_is_one(lu, lv):
    """int J dl' = 4 pi: the warp neither creates nor destroys solid angle."""
    mean = jacobian(SPHERE, lu, lv).astype(np.float64).mean()
    assert abs(mean - 1.0) < 1e-3


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_jacobian_is_the_area_ratio_of_inverse_warp(lu, lv):
    """J(l') = area(W^-1(dA')) / area(dA') on small spherical triangles at l'."""
    rng = np.random.default_rng(7)
    c = SPHERE[rng.choice(len(SPHERE), 300)].astype(np.float64)
    c = c[c[:, 2] > -0.9]
    t = np.cross(c, rng.normal(size=c.shape))
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(c, t)
    def tri_area(p0, p1, p2):
        return 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=-1)

    def ratio(h):
        """Flat-triangle area ratio: exact to O(h), the edges' bulge."""
        pts = [c + h * (np.cos(a) * t + np.sin(a) * b) for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
        pts = [p / np.linalg.norm(p, axis=-1, keepdims=True) for p in pts]
        back = [inverse_warp(p, lu, lv).astype(np.float64) for p in pts]
        return tri_area(*back) / tri_area(*pts)

    h = 2e-3
    richardson = 2 * ratio(h) - ratio(2 * h)          # triangles centred on c: O(h^2)
    np.testing.assert_allclose(jacobian(c, lu, lv), richardson, rtol=1e-3)
    # and the Jacobian of W at an unwarped l is J(l; 1/lam) = 1 / J(W(l); lam)
    np.testing.assert_allclose(jacobian(c, 1 / lu, 1 / lv) * jacobian(warp(c, lu, lv), lu, lv),
                               1.0, rtol=1e-4)


@pytest.mark.parametrize("lu,lv", LAMBDAS)
def test_change_of_variables(lu, lv):
    """int f(W^-1(l')) J(l') dl' = int f(l) dl for a smooth test function."""
    a = np.array([0.3, -0.5, 0.81])
    b = np.array([-0.7, 0.2, 0.1])

    def f(l):
        l = np.asarray(l, np.float64)
        return np.maximum(l @ a, 0) ** 2 + np.exp(l @ b) + 0.5 * l[:, 0] * l[:, 2]

    lhs = np.mean(f(inverse_warp(SPHERE, lu, lv)) * jacobian(SPHERE, lu, lv))
    rhs = np.mean(f(SPHERE))
    assert abs(lhs - rhs) < 1e-3 * abs(rhs)
    if (lu, lv) != (1.0, 1.0):            # without J the identity fails: J matters
        assert abs(np.mean(f(inverse_warp(SPHERE, lu, lv))) - rhs) > 5e-3 * abs(rhs)


def test_frame_from_directions_and_round_trip():
    d = np.array([[[2.0, 0.0], [0.0, 3.0]], [[1.0, 1.0], [0.0, 0.0]]], np.float32)
    u, v = frame_from_directions(d)
    assert u.shape == v.shape == (2, 2, 3) and u.dtype == np.float32
    np.testing.assert_allclose(u[0, 0], [1, 0, 0])
    np.testing.assert_allclose(v[0, 0], [0, 1, 0])
    np.testing.assert_allclose(u[0, 1], [0, 1, 0])
    np.testing.assert_allclose(v[0, 1], [-1, 0, 0])
    np.testing.assert_allclose(u[1, 1], [1, 0, 0])               # background default
    np.testing.assert_allclose(np.cross(u, v), np.broadcast_to(Z, u.shape), atol=1e-6)  # right-handed
    np.testing.assert_allclose(np.linalg.norm(u[1, 0]), 1.0, rtol=1e-6)
    l = SPHERE[:4].reshape(2, 2, 3)
    lf = to_frame(l, u, v)
    np.testing.assert_allclose(lf[..., 2], l[..., 2])
    np.testing.assert_allclose(from_frame(lf, u, v), l, atol=1e-6)
    np.testing.assert_allclose(to_frame(u, u, v), np.broadcast_to([1, 0, 0], u.shape), atol=1e-6)


def test_ashikhmin_shirley_reciprocity_and_domain():
    rng = np.random.default_rng(5)
    n = np.broadcast_to(Z, (500, 3))
    l = SPHERE[rng.choice(len(SPHERE), 500)]
    e = SPHERE[rng.choice(len(SPHERE), 500)]
    tang = np.array([1.0, 0.3, 0.0])
    for nu, nv in [(10, 10), (100, 5)]:
        f1 = ashikhmin_shirley(n, l, e, 0.6, 0.2, nu, nv, tangent=tang)
        f2 = ashikhmin_shirley(n, e, l, 0.6, 0.2, nu, nv, tangent=tang)
        assert f1.dtype == np.float32
        np.testing.assert_allclose(f1, f2, rtol=1e-5, atol=1e-7)
        below = (l[:, 2] <= 0) | (e[:, 2] <= 0)
        assert np.all(f1[below] == 0) and np.all(f1[~below] > 0) and np.all(np.isfinite(f1))
    with pytest.raises(ValueError, match="tangent"):
        ashikhmin_shirley(n, l, e, 0.6, 0.2, 100, 5)


def test_ashikhmin_shirley_energy():
    d = fibonacci_sphere(400000)
    hemi = d[d[:, 2] > 0]
    w = 4 * np.pi / len(d)
    for theta in (0, 30, 60, 80, 89):
        t = np.radians(theta)
        e = np.array([np.sin(t), 0, np.cos(t)], np.float32)
        diff = ashikhmin_shirley(Z, hemi, e, 1.0, 0.0, 10, lobe="diffuse")
        albedo = np.sum(diff * hemi[:, 2], dtype=np.float64) * w
        assert abs(albedo - (1 - (1 - e[2] / 2) ** 5)) < 1e-3           # exact value
        for nu in (1, 10, 100):
            spec = ashikhmin_shirley(Z, hemi, e, 0.0, 1.0, nu, lobe="specular")
            assert np.sum(spec * hemi[:, 2], dtype=np.float64) * w < 1.0
            both = ashikhmin_shirley(Z, hemi, e, 0.5, 0.5, nu)
            assert np.sum(both * hemi[:, 2], dtype=np.float64) * w < 1.0
    np.testing.assert_allclose(ashikhmin_shirley(Z, hemi[:10], Z, 0.7, 0.3, 5),
                               ashikhmin_shirley(Z, hemi[:10], Z, 0.7, 0.3, 5, lobe="diffuse")
                               + ashikhmin_shirley(Z, hemi[:10], Z, 0.7, 0.3, 5, lobe="specular"),
                               rtol=1e-6)


def pixels():
    """A few pixels: normals, principal directions and curvatures."""
    n = np.array([[0, 0, 1], [0.6, 0, 0.8], [0, -0.6, 0.8], [0.3, 0.4, np.sqrt(0.75)]], np.float32)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    t1 = np.array([[1, 0], [0.6, 0.8], [0, 1], [-0.8, 0.6]], np.float32)
    k1 = np.array([2.0, 1.0, 0.5, -0.5], np.float32)
    k2 = np.array([0.5, -1.0, -2.0, -1.5], np.float32)
    return n, t1, k1, k2


def env_radiance(dirs):
    d = np.asarray(dirs, np.float64)
    r = 1 + 0.8 * d[:, 0] + 0.5 * d[:, 1] ** 2 + 0.4 * np.maximum(d @ [0.3, 0.5, 0.81], 0) ** 4
    return np.stack([r, 1.5 - 0.4 * d[:, 2], np.ones_like(r)], -1).astype(np.float32)


def test_light_warping_without_warp_is_plain_shading():
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(500)
    L = env_radiance(dirs)
    out = light_warping_shade(n, Z, t1, k1, k2, dirs, L, alpha=0.0, rd=0.7, rs=0.1, nu=30)
    assert out.dtype == np.float32 and out.shape == (4, 3)
    f = ashikhmin_shirley(n[:, None], dirs[None], Z, 0.7, 0.1, 30) * np.maximum(n @ dirs.T, 0)
    np.testing.assert_allclose(out, f @ L * (4 * np.pi / 500), rtol=1e-4)


@pytest.mark.parametrize("alpha", [0.8, -0.8])
def test_light_warping_change_of_variables_matches_direct_form(alpha):
    """Sampled (warped) form == eq. 5.2 evaluated directly with L(W(l))."""
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(20000)
    out = light_warping_shade(n, Z, t1, k1, k2, dirs, env_radiance(dirs), alpha,
                              rd=0.8, rs=0.0, nu=1.0, gamma=0.0)
    u, v = frame_from_directions(t1)
    lu, lv = warp_factors(k1, alpha), warp_factors(k2, alpha)
    direct = np.zeros_like(out)
    for p in range(4):
        lw = from_frame(warp(to_frame(dirs, u[p], v[p]), lu[p], lv[p]), u[p], v[p])
        f = ashikhmin_shirley(n[p], dirs, Z, 0.8, 0.0, 1.0) * np.maximum(dirs @ n[p], 0)
        direct[p] = f @ env_radiance(lw) * (4 * np.pi / len(dirs))
    np.testing.assert_allclose(out, direct, rtol=3e-3)
    plain = light_warping_shade(n, Z, t1, k1, k2, dirs, env_radiance(dirs), 0.0, rd=0.8, rs=0.0, nu=1.0)
    assert np.max(np.abs(out - plain) / plain) > 0.02          # the warp does something


def test_light_warping_uniform_environment_changes_nothing():
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(20000)
    L = np.ones(len(dirs), np.float32)
    warped = light_warping_shade(n, Z, t1, k1, k2, dirs, L, 1.5, rd=0.8, rs=0.0, nu=1.0)
    plain = light_warping_shade(n, Z, t1, k1, k2, dirs, L, 0.0, rd=0.8, rs=0.0, nu=1.0)
    assert warped.shape == (4,)
    np.testing.assert_allclose(warped, plain, rtol=3e-3)


def test_light_warping_cartoon_gamma():
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(200)
    L = env_radiance(dirs)
    base = light_warping_shade(n, Z, t1, k1, k2, dirs, L, 0.7)
    toon = light_warping_shade(n, Z, t1, k1, k2, dirs, L, 0.7, gamma=2.0)
    c = (warp_factors(k1, 0.7) * warp_factors(k2, 0.7)) ** 2.0
    np.testing.assert_allclose(toon, base * c[:, None], rtol=1e-5)
    flat = light_warping_shade(n, Z, t1, 0 * k1, 0 * k2, dirs, L, 0.7, gamma=2.0)
    np.testing.assert_allclose(flat, light_warping_shade(n, Z, t1, 0 * k1, 0 * k2, dirs, L, 0.0), rtol=1e-5)


def test_light_warping_image_shaped_inputs():
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(64)
    L = env_radiance(dirs)
    img = light_warping_shade(n.reshape(2, 2, 3), Z, t1.reshape(2, 2, 2), k1.reshape(2, 2),
                              k2.reshape(2, 2), dirs, L, 0.5)
    flat = light_warping_shade(n, Z, t1, k1, k2, dirs, L, 0.5)
    assert img.shape == (2, 2, 3)
    np.testing.assert_allclose(img.reshape(4, 3), flat, rtol=1e-6)
    with pytest.raises(ValueError, match="env_radiance"):
        light_warping_shade(n, Z, t1, k1, k2, dirs, L[:10], 0.5)


def test_warped_ambient_occlusion():
    n, t1, k1, k2 = pixels()
    dirs = fibonacci_sphere(20000)
    # unoccluded, no warp: 1 (cosine-weighted hemisphere / pi)
    for form in ("printed", "lookup"):
        a = warped_ambient_occlusion(n, t1, k1, k2, 0.0, None, dirs, form=form)
        np.testing.assert_allclose(a, 1.0, atol=2e-3)
    np.testing.assert_allclose(warped_ambient_occlusion(n, t1, k1, k2, 1.0, None, dirs, form="lookup"),
                               1.0, atol=2e-3)

    def vis(d):                      # an occluder: the half-space x < -0.2 is blocked
        return (d[..., 0] > -0.2).astype(np.float32)

    a0 = warped_ambient_occlusion(n, t1, k1, k2, 0.0, vis, dirs)
    cos = np.maximum(n @ dirs.T, 0) * (dirs[:, 0] > -0.2)
    np.testing.assert_allclose(a0, cos.mean(-1) * 4, rtol=1e-4)
    # printed form == J-weighted AO in the warped directions (change of variables)
    alpha = 1.0
    a1 = warped_ambient_occlusion(n, t1, k1, k2, alpha, vis, dirs, form="printed")
    u, v = frame_from_directions(t1)
    lu, lv = warp_factors(k1, alpha), warp_factors(k2, alpha)
    for p in range(4):
        J = jacobian(to_frame(dirs, u[p], v[p]), lu[p], lv[p])
        ref = np.mean(np.maximum(dirs @ n[p], 0) * vis(dirs) * J) * 4
        np.testing.assert_allclose(a1[p], ref, rtol=3e-3)
    assert np.max(np.abs(a1 - a0)) > 0.01
    with pytest.raises(ValueError, match="form"):
        warped_ambient_occlusion(n, t1, k1, k2, alpha, vis, dirs, form="other")
