"""Radiance Scaling (thesis section 5.3; Vergne et al., "Radiance Scaling for
Versatile Surface Enhancement", I3D 2010).

The reflected radiance of each light is scaled by a function of curvature and
of the material's reflectance (eq. 5.4)::

    L'(p -> e) = int rho(e, l) (n.l) sigma(kappa(p, l), delta(e, l)) L(p <- l) dl

* ``kappa`` in [-1, 1]: curvature mapping, -1 most concave, 0 flat, +1 most
  convex (:func:`curvature_mapping`, :func:`curvature_mapping_iso`);
* ``delta`` in [0, 1]: reflectance mapping, 1 where a light direction
  contributes most (:func:`reflectance_phong`, :func:`sub_lambertian`);
* ``sigma``: the scaling function of eq. 5.5 (:func:`sigma`), **with the sign
  of the exponent fixed** (see there).

Curvatures are convex = positive (project convention, :mod:`expressive_addon.core`).
Every function broadcasts its array arguments and returns float32; the working
set is a few float32 temporaries of the broadcast shape (about 4 bytes x 8 per
pixel for :func:`radiance_scaling_phong`). Pure NumPy, no ``bpy``.
"""

from __future__ import annotations

import numpy as np

from ._checks import f32, param

__all__ = [
    "sigma",
    "curvature_mapping",
    "curvature_mapping_iso",
    "reflectance_phong",
    "sub_lambertian",
    "radiance_scaling_phong",
    "prefiltered",
    "prefiltered_specular",
    "LUMINANCE",
    "lobe_delta",
    "deferred",
]

#: Rec.709 luminance weights (scene-linear): the reflectance mapping of a
#: lobe's light is the luminance of that light.
LUMINANCE = (0.2126, 0.7152, 0.0722)

_F32 = np.float32


def sigma(kappa, delta, alpha, gamma):
    """Scaling function sigma_{alpha,gamma}(kappa, delta) of eq. 5.5, sign fixed.

    As printed, eq. 5.5 reads (E = e^(gamma kappa))::

        sigma = (alpha E + delta (1 - alpha (1 + E))) / (alpha + delta (E - alpha (1 + E)))

    which gives sigma(delta=1) = 1/E and sigma(delta=0) = E: with convex
    kappa > 0 bright values would be *darkened*, the opposite of the text
    ("sur les convexites, les intensites au-dessus de alpha sont eclaircies")
    and of the authors' MeshLab shader ``warp()``. Here E = e^(-gamma kappa),
    so that for kappa > 0: sigma(delta=1) = e^(gamma kappa) > 1 and
    sigma(delta=0) = e^(-gamma kappa) < 1; concave kappa < 0 the opposite.

    Properties (tested): sigma = 1 iff kappa = 0 or delta = alpha;
    sigma(kappa) sigma(-kappa) = 1; sigma_alpha(kappa, 1 - delta) =
    1/sigma_{1-alpha}(kappa, delta); sigma > 0 and monotone in delta on [0, 1]
    (a Moebius map whose pole lies outside [0, 1]). The scaled value
    sigma*delta is monotone in delta for kappa >= 0; for kappa < 0 only while
    the scaling is mild (for alpha = 1/2, while e^(gamma |kappa|) <= golden
    ratio, i.e. gamma |kappa| <= 0.481): stronger concave scaling darkens the
    brightest values below the middle ones.

    Parameters
    ----------
    kappa : array_like
        Mapped curvature, normally in [-1, 1], convex positive.
    delta : array_like
        Reflectance mapping; clipped to [0, 1].
    alpha : float or array_like in (0, 1)
        Invariance point (MeshLab uses 0.1, its WebGL port 0.5).
    gamma : float or array_like >= 0
        Strength (thesis figures: 10, 20).

    Returns float32 of the broadcast shape. Evaluated, with g = e^(-gamma |kappa|),
    as s = (alpha g (1 - delta) + (1 - alpha) delta) / (alpha (1 - delta) +
    (1 - alpha) g delta) (eq. 5.5 regrouped into sums of non-negative terms)
    and sigma = s for kappa >= 0, 1/s for kappa < 0: no cancellation, and
    large gamma |kappa| underflows instead of overflowing.
    """
    alpha = param(alpha, "alpha", 0.0, 1.0, lo_open=True, hi_open=True)
    gamma = param(gamma, "gamma", 0.0)
    kappa = f32(kappa)
    delta = np.clip(f32(delta), 0.0, 1.0)
    g = np.exp(-gamma * np.abs(kappa))                      # in (0, 1]
    # eq. 5.5 regrouped as sums of non-negative terms (no cancellation)
    num = alpha * g * (1 - delta) + (1 - alpha) * delta
    den = alpha * (1 - delta) + (1 - alpha) * g * delta
    with np.errstate(divide="ignore", over="ignore"):
        out = np.where(kappa >= 0, num / den, den / num)
    return out.astype(_F32, copy=False)


def curvature_mapping(H, k1, k2, l_u, l_v, l_z, lam=0.0, scale=1.0):
    """Anisotropic curvature mapping kappa(p, l) in (-1, 1) (thesis 5.3.1)::

        kappa = tanh(scale ((H + lam dk) l_u^2 + (H - lam dk) l_v^2 + H l_z^2))

    with dk = (k1 - k2)/2. The thesis prints dk = k1 - k2, but then its stated
    properties (lam = 1: kappa(p, u) = tanh(k1); lam = -1: kappa(p, u) =
    tanh(k2)) need the half difference, which is used here. l = (l_u, l_v,
    l_z) is the light direction in the frame {u = t1, v = t2, z = view}
    (:func:`expressive_addon.core.warping.to_frame`); for a unit l the
    argument is H + lam dk (l_u^2 - l_v^2). lam = 0 is isotropic, tanh(scale H).

    H, k1, k2: curvatures, convex positive (any units: ``scale`` converts them,
    e.g. pixels per curvature unit). lam in [-1, 1], scale >= 0.
    """
    lam = param(lam, "lam", -1.0, 1.0)
    scale = param(scale, "scale", 0.0)
    H, k1, k2 = f32(H), f32(k1), f32(k2)
    l_u, l_v, l_z = f32(l_u), f32(l_v), f32(l_z)
    dk = 0.5 * (k1 - k2)
    arg = (H + lam * dk) * (l_u * l_u) + (H - lam * dk) * (l_v * l_v) + H * (l_z * l_z)
    return np.tanh(scale * arg).astype(_F32, copy=False)


def curvature_mapping_iso(H, scale=1.0):
    """Isotropic curvature mapping kappa = tanh(scale H) (lam = 0, or a light
    without direction such as the ambient term)."""
    scale = param(scale, "scale", 0.0)
    return np.tanh(scale * f32(H)).astype(_F32, copy=False)


def reflectance_phong(n_dot_l, r_dot_e, shininess):
    """Reflectance mappings of the Phong lobes (thesis 5.3.2, delta_j = rho_j).

    Returns float32 (delta_a, delta_d, delta_s):

    * delta_a = 1: the ambient lobe is the constant function at its maximum;
    * delta_d = clip(n.l, 0, 1);
    * delta_s = clip(r.e, 0, 1)^shininess where n.l > 0, else 0 (no highlight
      from a light behind the surface).

    ``r`` is the light direction mirrored about n, ``e`` the view direction.
    shininess (eta) >= 0.
    """
    eta = param(shininess, "shininess", 0.0)
    nl, re = f32(n_dot_l), f32(r_dot_e)
    shape = np.broadcast_shapes(nl.shape, re.shape, eta.shape)
    d_a = np.ones(shape, _F32)
    d_d = np.broadcast_to(np.clip(nl, 0.0, 1.0), shape).astype(_F32)
    d_s = np.where(nl > 0, np.clip(re, 0.0, 1.0) ** eta, 0.0)
    return d_a, d_d, np.broadcast_to(d_s, shape).astype(_F32)


def sub_lambertian(n_dot_l, zeta):
    """Sub-Lambertian lobe rho_sl = (n.l)^zeta, zeta in [0, 1] (thesis: [0, 1),
    zeta = 1 is Lambert; the Moon of fig 5.18d uses 0.5). Zero where n.l <= 0.
    Used as its own reflectance mapping, delta_sl = rho_sl."""
    zeta = param(zeta, "zeta", 0.0, 1.0)
    nl = f32(n_dot_l)
    out = np.where(nl > 0, np.clip(nl, 0.0, 1.0) ** zeta, 0.0)
    return out.astype(_F32, copy=False)


def radiance_scaling_phong(n_dot_l, r_dot_e, H, k1, k2, l_u, l_v, l_z, *,
                           ka=0.1, kd=0.7, ks=0.2, shininess=32.0,
                           alpha=0.5, gamma_a=0.0, gamma_d=0.0, gamma_s=0.0,
                           lam=0.0, scale=1.0, light=1.0, ambient_light=1.0):
    """Phong shading with Radiance Scaling, one light (thesis 5.3.2)::

        L' = ka sigma_a La + kd sigma_d delta_d L + ks sigma_s delta_s L
        sigma_a = sigma(tanh(scale H), 1, alpha, gamma_a)
        sigma_j = sigma(kappa(p, l), delta_j, alpha, gamma_j),  j = d, s

    with the lobes delta_j of :func:`reflectance_phong` and kappa(p, l) of
    :func:`curvature_mapping` (l = (l_u, l_v, l_z) the light direction in the
    {t1, t2, view} frame). The ambient light has no direction, so its
    curvature mapping is the isotropic one; with delta_a = 1,
    sigma_a = e^(gamma_a tanh(scale H)), independent of alpha: on ambient
    only, Radiance Scaling is mean-curvature shading (fig 5.18b).

    Coefficients and lights broadcast (give them a trailing axis of 3 and
    the per-pixel inputs a trailing axis of 1 for colour). gamma_* = 0 gives
    plain Phong. Returns float32.
    """
    g_a = param(gamma_a, "gamma_a", 0.0)
    g_d = param(gamma_d, "gamma_d", 0.0)
    g_s = param(gamma_s, "gamma_s", 0.0)
    d_a, d_d, d_s = reflectance_phong(n_dot_l, r_dot_e, shininess)
    kap_a = curvature_mapping_iso(H, scale)
    kap = curvature_mapping(H, k1, k2, l_u, l_v, l_z, lam, scale)
    out = (f32(ka) * sigma(kap_a, d_a, alpha, g_a) * d_a * f32(ambient_light)
           + (f32(kd) * sigma(kap, d_d, alpha, g_d) * d_d
              + f32(ks) * sigma(kap, d_s, alpha, g_s) * d_s) * f32(light))
    return out.astype(_F32, copy=False)


def prefiltered(kappa, irradiance, irradiance_max, alpha, gamma):
    """Pre-filtered (production) form, eq. 5.6, diffuse term::

        L' = sigma(kappa, delta_bar) * irradiance,   delta_bar = irradiance / irradiance_max

    sigma is taken out of the integral and driven by the irradiance Lbar(n)
    read from a pre-filtered environment (or a MatCap / lit sphere), over its
    maximum Lbar* = max_n Lbar(n) (delta_bar clipped to [0, 1]; 0 where
    irradiance_max <= 0). Multiply by the albedo rho_d and the ambient
    occlusion A(p) as in the thesis (L' ~ sigma_bar rho_d A Lbar(n)); they
    commute with sigma. kappa: an isotropic mapping, e.g.
    :func:`curvature_mapping_iso`. For colour, pass a luminance as
    ``irradiance`` to get one sigma per pixel, or colours to scale each
    channel by its own delta_bar.
    """
    irr = f32(irradiance)
    imax = f32(irradiance_max)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(imax > 0, irr / imax, 0.0)
    return (sigma(kappa, d, alpha, gamma) * irr).astype(_F32, copy=False)


def prefiltered_specular(kappa, env_radiance_r, env_radiance_max, alpha, gamma):
    """Pre-filtered form for mirror / refractive materials (thesis 5.3.2)::

        L' = sigma(kappa, Lenv(r) / Lenv*) * Lenv(r)

    with r the reflected (or refracted) view direction and Lenv* = max Lenv.
    Same arithmetic as :func:`prefiltered`; named for what is passed in."""
    return prefiltered(kappa, env_radiance_r, env_radiance_max, alpha, gamma)


def lobe_delta(light):
    """Reflectance mapping of one lobe from its render pass (deferred form of
    eq. 5.6): ``delta = Y / max Y`` with Y the Rec.709 luminance of the
    lobe's light (Direct + Indirect) and the maximum over the frame, so 1
    where the lobe reflects most light in this frame, as the thesis's
    delta_bar = Lbar / Lbar*. 0 where the frame has no light of that lobe.
    light: (H, W, 3). Returns (H, W) float32."""
    L = f32(light)
    Y = L[..., 0] * _F32(LUMINANCE[0]) + L[..., 1] * _F32(LUMINANCE[1]) + L[..., 2] * _F32(LUMINANCE[2])
    m = float(Y.max()) if Y.size else 0.0
    if not m > 0:
        return np.zeros(Y.shape, _F32)
    return np.clip(Y / _F32(m), 0.0, 1.0).astype(_F32)


def deferred(passes, kappa, *, diffuse=(0.5, 1.0), specular=(0.5, 1.0), combined=None):
    """Radiance scaling of a rendered frame per lobe, from its light passes
    (thesis eq. 5.6, deferred): each lobe's reflected light is scaled by its
    own sigma(kappa, delta_lobe) and recombined like Blender's pass arithmetic::

        (DD + DI) sigma_d DC + (GD + GI) sigma_s GC
            + (TD + TI) TC + VD + VI + E + Env

    passes: {name: (H, W, 3)} with any of "diffuse_direct",
    "diffuse_indirect", "diffuse_color", "glossy_direct", "glossy_indirect",
    "glossy_color", "transmission_direct", "transmission_indirect",
    "transmission_color", "volume_direct", "volume_indirect", "emission",
    "environment" (a missing light is 0, a missing colour 1). kappa: (H, W)
    curvature mapping in [-1, 1]. diffuse, specular: (alpha, gamma) of each
    lobe (:func:`sigma`); gamma = 0 gives back the pass sum, which is the
    Combined pass in Cycles without denoising. Transmission, volume,
    emission and environment pass through unchanged. (H, W, 3) float32.

    combined: the rendered frame (H, W, 3), or None. Given, the result is
    ``combined + sum over lobes of light (sigma - 1) colour``, the form the
    compositor group computes: the same where the passes add up to
    Combined, and exactly Combined at gamma = 0 where they do not (a
    denoised Combined, EEVEE's Indirect Only objects); the other passes are
    then not read.
    """
    shape = None
    for v in passes.values():
        shape = np.shape(v)[:2]
        break
    if shape is None:
        raise ValueError("deferred needs at least one pass")

    def get(name, default):
        v = passes.get(name)
        return f32(v)[..., :3] if v is not None else np.full(shape + (3,), default, _F32)

    out = np.zeros(shape + (3,), _F32) if combined is None else f32(combined)[..., :3].copy()
    for lobe, (alpha, gamma) in (("diffuse", diffuse), ("glossy", specular)):
        light = get(lobe + "_direct", 0.0) + get(lobe + "_indirect", 0.0)
        sg = sigma(kappa, lobe_delta(light), alpha, gamma)
        out += light * (sg if combined is None else sg - 1)[..., None] * get(lobe + "_color", 1.0)
    if combined is not None:
        return out
    out += (get("transmission_direct", 0.0) + get("transmission_indirect", 0.0)) * get("transmission_color", 1.0)
    for name in ("volume_direct", "volume_indirect", "emission", "environment"):
        out += get(name, 0.0)
    return out
