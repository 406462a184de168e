"""Radiance Scaling reference maths (thesis 5.3): identities of sigma, the
sign of eq. 5.5, curvature and reflectance mappings, Phong and pre-filtered
forms."""

import numpy as np
import pytest

from expressive_addon.core import scaling  # noqa: E402
from expressive_addon.core.scaling import (
    curvature_mapping,
    curvature_mapping_iso,
    prefiltered,
    prefiltered_specular,
    radiance_scaling_phong,
    reflectance_phong,
    sigma,
    sub_lambertian,
)

KAPPA = np.linspace(-1, 1, 21)[:, None]
DELTA = np.linspace(0, 1, 41)[None, :]
ALPHAS = (0.01, 0.1, 0.2, 0.5, 0.8, 0.99)
GAMMAS = (0.5, 2.5, 10.0, 20.0)


def printed_eq_5_5(kappa, delta, alpha, gamma):
    """Eq. 5.5 exactly as printed (E = e^(+gamma kappa)), for the sign-trap test."""
    E = np.exp(gamma * kappa)
    return (alpha * E + delta * (1 - alpha * (1 + E))) / (alpha + delta * (E - alpha * (1 + E)))


def test_sigma_is_float32_and_broadcasts():
    s = sigma(KAPPA.astype(np.float32), DELTA, 0.5, 2.0)
    assert s.dtype == np.float32
    assert s.shape == (21, 41)
    assert np.all(np.isfinite(s)) and np.all(s > 0)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_sigma_is_one_when_flat_or_at_invariance_point(alpha, gamma):
    np.testing.assert_allclose(sigma(0.0, DELTA, alpha, gamma), 1.0, rtol=1e-6)
    np.testing.assert_allclose(sigma(KAPPA, alpha, alpha, gamma), 1.0, rtol=2e-5)
    # and only there: away from kappa = 0 and delta = alpha, sigma != 1
    k = np.array([-1.0, -0.3, 0.3, 1.0])[:, None]
    d = np.array([0.0, 1.0])[None, :]
    d = d[:, np.abs(d[0] - alpha) > 1e-3]
    assert np.all(np.abs(sigma(k, d, alpha, gamma) - 1) > 1e-3)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_sigma_convex_concave_reciprocal(alpha, gamma):
    prod = sigma(KAPPA, DELTA, alpha, gamma).astype(np.float64) * sigma(-KAPPA, DELTA, alpha, gamma)
    np.testing.assert_allclose(prod, 1.0, rtol=1e-5)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_sigma_symmetry_about_invariance_point(alpha, gamma):
    lhs = sigma(KAPPA, 1 - DELTA, alpha, gamma).astype(np.float64)
    rhs = 1.0 / sigma(KAPPA, DELTA, 1 - alpha, gamma).astype(np.float64)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-5)


def test_sign_trap_convex_bright_gets_brighter():
    """Thesis text: on convexities values above alpha brighten, below darken."""
    alpha, gamma = 0.3, 4.0
    for k in (0.2, 0.7, 1.0):
        assert sigma(k, 1.0, alpha, gamma) > 1.0
        assert sigma(k, 0.9, alpha, gamma) > 1.0
        assert sigma(k, 0.1, alpha, gamma) < 1.0
        assert sigma(k, 0.0, alpha, gamma) < 1.0
        assert sigma(-k, 1.0, alpha, gamma) < 1.0     # concave: the opposite
        assert sigma(-k, 0.0, alpha, gamma) > 1.0
    # the end values are e^(+-gamma kappa), like MeshLab's warp()
    np.testing.assert_allclose(sigma(0.5, 1.0, alpha, gamma), np.exp(gamma * 0.5), rtol=1e-6)
    np.testing.assert_allclose(sigma(0.5, 0.0, alpha, gamma), np.exp(-gamma * 0.5), rtol=1e-6)
    # ... and the printed eq. 5.5 is exactly the kappa -> -kappa mirror of it
    np.testing.assert_allclose(printed_eq_5_5(-KAPPA, DELTA, alpha, gamma),
                               sigma(KAPPA, DELTA, alpha, gamma), rtol=1e-5)
    assert printed_eq_5_5(0.5, 1.0, alpha, gamma) < 1.0


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_sigma_monotone_in_delta(alpha, gamma):
    d = np.linspace(0, 1, 1001)[None, :]
    ds = np.diff(sigma(KAPPA, d, alpha, gamma).astype(np.float64), axis=1)
    k = KAPPA[:, 0]
    assert np.all(ds[k > 0] >= -1e-6) and np.all(ds[k < 0] <= 1e-6)


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_scaled_value_monotone_in_delta_on_convex(alpha, gamma):
    d = np.linspace(0, 1, 1001)[None, :]
    k = np.linspace(0, 1, 11)[:, None]
    v = sigma(k, d, alpha, gamma).astype(np.float64) * d
    assert np.all(np.diff(v, axis=1) >= -1e-6)


def test_scaled_value_monotone_on_mild_concave_only():
    """sigma*delta stays monotone on concave regions while e^(gamma |k|) <=
    golden ratio (alpha = 1/2); stronger scaling reverses the brightest values."""
    d = np.linspace(0, 1, 2001)
    mild = np.log((1 + np.sqrt(5)) / 2) * 0.99
    v = sigma(-1.0, d, 0.5, mild).astype(np.float64) * d
    assert np.all(np.diff(v) >= -1e-7)
    v = sigma(-1.0, d, 0.5, 2.0).astype(np.float64) * d
    assert v[-1] < v.max() - 0.1


def test_sigma_large_gamma_is_finite():
    s = sigma(np.array([-1.0, 1.0]), 0.5, 0.5, 60.0)
    assert np.all(np.isfinite(s)) and np.all(s > 0)


@pytest.mark.parametrize("bad", [dict(alpha=0.0), dict(alpha=1.0), dict(alpha=np.nan),
                                 dict(alpha=[0.5, 1.2]), dict(gamma=-0.1), dict(gamma=np.inf)])
def test_sigma_validation(bad):
    args = dict(kappa=0.5, delta=0.5, alpha=0.5, gamma=1.0)
    args.update(bad)
    with pytest.raises(ValueError, match="alpha|gamma"):
        sigma(**args)


def unit_dirs(n=200, seed=1):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_curvature_mapping_lambda_extremes():
    k1, k2 = 0.8, -0.3
    H = (k1 + k2) / 2
    s = 1.7
    u, v, z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
    np.testing.assert_allclose(curvature_mapping(H, k1, k2, *u, lam=1, scale=s), np.tanh(s * k1), rtol=1e-6)
    np.testing.assert_allclose(curvature_mapping(H, k1, k2, *u, lam=-1, scale=s), np.tanh(s * k2), rtol=1e-6)
    np.testing.assert_allclose(curvature_mapping(H, k1, k2, *v, lam=1, scale=s), np.tanh(s * k2), rtol=1e-6)
    np.testing.assert_allclose(curvature_mapping(H, k1, k2, *v, lam=-1, scale=s), np.tanh(s * k1), rtol=1e-6)
    for lam in (-1, -0.4, 0, 0.6, 1):      # along the view only H counts
        np.testing.assert_allclose(curvature_mapping(H, k1, k2, *z, lam=lam, scale=s), np.tanh(s * H), rtol=1e-6)
    d = unit_dirs()
    iso = curvature_mapping(H, k1, k2, d[:, 0], d[:, 1], d[:, 2], lam=0, scale=s)
    np.testing.assert_allclose(iso, curvature_mapping_iso(H, s), rtol=1e-6)
    # for unit l: tanh(s (H + lam dk (lu^2 - lv^2))), bounded by the principal values
    k = curvature_mapping(H, k1, k2, d[:, 0], d[:, 1], d[:, 2], lam=1, scale=s)
    expect = np.tanh(s * (H + (k1 - k2) / 2 * (d[:, 0] ** 2 - d[:, 1] ** 2)))
    np.testing.assert_allclose(k, expect, rtol=1e-5, atol=1e-6)
    assert np.all(k <= np.tanh(s * k1) + 1e-6) and np.all(k >= np.tanh(s * k2) - 1e-6)
    assert k.dtype == np.float32
    with pytest.raises(ValueError, match="lam"):
        curvature_mapping(H, k1, k2, *u, lam=1.5)


def test_reflectance_phong_lobes():
    nl = np.array([-0.5, 0.0, 0.3, 1.0])
    re = np.array([0.9, 0.9, -0.2, 0.8])
    d_a, d_d, d_s = reflectance_phong(nl, re, 8.0)
    np.testing.assert_array_equal(d_a, 1.0)
    np.testing.assert_allclose(d_d, [0.0, 0.0, 0.3, 1.0], rtol=1e-6)
    np.testing.assert_allclose(d_s, [0.0, 0.0, 0.0, 0.8 ** 8], rtol=1e-6)
    for d in (d_a, d_d, d_s):
        assert d.dtype == np.float32 and d.shape == (4,)
    np.testing.assert_allclose(sub_lambertian([-0.2, 0.0, 0.25, 1.0], 0.5), [0, 0, 0.5, 1], rtol=1e-6)
    with pytest.raises(ValueError, match="zeta"):
        sub_lambertian(0.5, 1.5)


def test_phong_gamma_zero_is_plain_phong():
    rng = np.random.default_rng(3)
    nl, re = rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50)
    H, k1, k2 = rng.normal(size=(3, 50))
    d = unit_dirs(50)
    out = radiance_scaling_phong(nl, re, H, k1, k2, d[:, 0], d[:, 1], d[:, 2],
                                 ka=0.1, kd=0.6, ks=0.3, shininess=16, lam=0.5)
    expect = 0.1 + 0.6 * np.clip(nl, 0, 1) + 0.3 * np.where(nl > 0, np.clip(re, 0, 1) ** 16, 0)
    np.testing.assert_allclose(out, expect, rtol=1e-5, atol=1e-7)
    assert out.dtype == np.float32


def test_ambient_only_is_mean_curvature_shading():
    """Fig 5.18b. Precise identity: with kd = ks = 0 and delta_a = 1,
    L' = ka La exp(gamma_a tanh(scale H)) for every alpha: a function of the
    mean curvature alone, increasing with it, 1 x ka La on flat regions."""
    H = np.linspace(-3, 3, 61)
    k1, k2 = H + 0.7, H - 0.7                  # anisotropy and light play no role
    d = unit_dirs(61)
    for alpha in (0.1, 0.5, 0.9):
        out = radiance_scaling_phong(0.4, 0.9, H, k1, k2, d[:, 0], d[:, 1], d[:, 2],
                                     ka=0.3, kd=0.0, ks=0.0, alpha=alpha,
                                     gamma_a=2.0, gamma_d=5.0, gamma_s=5.0, lam=1.0,
                                     scale=0.8, ambient_light=0.9)
        np.testing.assert_allclose(out, 0.3 * 0.9 * np.exp(2.0 * np.tanh(0.8 * H)), rtol=1e-5)
        assert np.all(np.diff(out) > 0)


def test_phong_diffuse_scaling_brightens_convex_lit_side():
    kw = dict(ka=0.0, kd=1.0, ks=0.0, alpha=0.5, gamma_d=3.0)
    lit = radiance_scaling_phong(0.95, 0.0, 0.5, 0.5, 0.5, 0, 0, 1, **kw)
    dark = radiance_scaling_phong(0.1, 0.0, 0.5, 0.5, 0.5, 0, 0, 1, **kw)
    assert lit > 0.95 and dark < 0.1
    lit_c = radiance_scaling_phong(0.95, 0.0, -0.5, -0.5, -0.5, 0, 0, 1, **kw)
    assert lit_c < 0.95


def test_prefiltered_forms():
    irr = np.array([0.0, 0.2, 0.5, 1.0, 2.0])
    imax = 2.0
    kap = 0.6
    out = prefiltered(kap, irr, imax, 0.25, 3.0)
    np.testing.assert_allclose(out, sigma(kap, irr / imax, 0.25, 3.0) * irr, rtol=1e-6)
    assert out.dtype == np.float32
    # the brightest value of a convex pixel brightens by e^(gamma kappa)
    np.testing.assert_allclose(out[-1], 2.0 * np.exp(3.0 * kap), rtol=1e-5)
    np.testing.assert_allclose(prefiltered(0.0, irr, imax, 0.25, 3.0), irr, rtol=1e-6)
    np.testing.assert_allclose(prefiltered_specular(kap, irr, imax, 0.25, 3.0), out)
    np.testing.assert_array_equal(prefiltered(kap, irr, 0.0, 0.25, 3.0),
                                  sigma(kap, 0.0, 0.25, 3.0) * irr.astype(np.float32))


# --------------------------------------------------------------------------
# deferred form on render passes (issue 11)


def _passes(seed=0, shape=(6, 7)):
    rng = np.random.default_rng(seed)
    names = ("diffuse_direct", "diffuse_indirect", "diffuse_color", "glossy_direct",
             "glossy_indirect", "glossy_color", "transmission_direct", "transmission_indirect",
             "transmission_color", "emission", "environment")
    return {n: rng.uniform(0.0, 1.0, shape + (3,)).astype(np.float32) for n in names}


def test_lobe_delta_is_luminance_over_the_frame_maximum():
    light = np.zeros((2, 3, 3), np.float32)
    light[0, 0] = (1.0, 0.0, 0.0)
    light[1, 2] = (0.0, 1.0, 0.0)
    d = scaling.lobe_delta(light)
    assert d[1, 2] == pytest.approx(1.0)
    assert d[0, 0] == pytest.approx(0.2126 / 0.7152, rel=1e-5)
    assert not scaling.lobe_delta(np.zeros((2, 2, 3))).any()       # no light: 0, not NaN


def test_deferred_at_strength_zero_is_the_pass_sum_and_combined():
    p = _passes()
    kappa = np.random.default_rng(1).uniform(-1, 1, (6, 7)).astype(np.float32)
    out = scaling.deferred(p, kappa, diffuse=(0.3, 0.0), specular=(0.7, 0.0))
    total = ((p["diffuse_direct"] + p["diffuse_indirect"]) * p["diffuse_color"]
             + (p["glossy_direct"] + p["glossy_indirect"]) * p["glossy_color"]
             + (p["transmission_direct"] + p["transmission_indirect"]) * p["transmission_color"]
             + p["emission"] + p["environment"])
    assert np.abs(out - total).max() < 1e-5
    other = total * 0.9 + 0.05             # a Combined the passes do not add up to (denoised)
    got = scaling.deferred(p, kappa, diffuse=(0.3, 0.0), specular=(0.7, 0.0), combined=other)
    assert np.abs(got - other).max() < 1e-6


def test_deferred_added_to_combined_is_the_pass_sum_where_they_agree():
    p = _passes(2)
    kappa = np.random.default_rng(3).uniform(-1, 1, (6, 7)).astype(np.float32)
    summed = scaling.deferred(p, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0))
    combined = scaling.deferred(p, kappa, diffuse=(0.4, 0.0), specular=(0.6, 0.0))
    added = scaling.deferred(p, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0), combined=combined)
    assert np.abs(summed - combined).max() > 0.1                      # the scaling shows
    assert np.abs(added - summed).max() < 1e-5
    # transmission, emission and the world pass through: changing them moves the frame 1:1
    q = dict(p, transmission_direct=p["transmission_direct"] + 0.25, emission=p["emission"] * 2)
    moved = scaling.deferred(q, kappa, diffuse=(0.4, 3.0), specular=(0.6, 6.0))
    delta = 0.25 * p["transmission_color"] + p["emission"]
    assert np.abs((moved - summed) - delta).max() < 1e-5


def test_deferred_scales_each_lobe_by_its_own_delta():
    p = _passes(4)
    kappa = np.full((6, 7), 0.8, np.float32)                          # convex everywhere
    only_diffuse = scaling.deferred(p, kappa, diffuse=(0.5, 4.0), specular=(0.5, 0.0))
    light = p["diffuse_direct"] + p["diffuse_indirect"]
    sg = scaling.sigma(kappa, scaling.lobe_delta(light), 0.5, 4.0)
    plain = scaling.deferred(p, kappa, diffuse=(0.5, 0.0), specular=(0.5, 0.0))
    assert np.abs((only_diffuse - plain) - light * (sg - 1)[..., None] * p["diffuse_color"]).max() < 1e-5
    brightest = np.unravel_index(scaling.lobe_delta(light).argmax(), (6, 7))
    assert sg[brightest] > 1.0                                         # convex: bright values brighten
