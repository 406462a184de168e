"""Light Warping (thesis section 5.2 and appendix A; Vergne et al., "Light
Warping for Enhanced Surface Depiction", SIGGRAPH 2009).

Each incoming light direction is warped about the view direction so that
curved regions reflect a larger (convex) or smaller (concave) part of the
environment: reflected patterns get compressed or stretched along the
principal directions, a curvature cue (Fleming et al. 2004, 2009). The
reflection equation becomes (eq. 5.2)::

    L'(p -> e) = int rho(e, l) (n.l) L(p <- W(l)) dl

Frame {u, v, z}: u = t1, v = t2 (image-plane principal directions, camera
space, v = z x u) and z = (0, 0, 1), the view direction (toward the camera).
W = S^-1 o W_S o S: stereographic projection from the antipode -z onto the
plane, scaling by (lam_u, lam_v), back-projection. It fixes z and -z, maps
great circles through z to great circles through z, and is a bijection of the
sphere.

Curvatures are convex = positive (project convention). With alpha > 0 a
convex direction gets lam > 1: light directions are pushed away from z, the
point gathers light from a wider solid angle, and reflected patterns are
compressed; concave lam < 1 stretches them. That is the thesis's message
(5.2.2: "correler les convexites et concavites aux compressions et
dilatations des motifs lumineux"). alpha < 0 inverts it.

Float32 in and out; vectorised over pixels and chunks of environment samples
(a Python loop over the chunks only; about 40 MB of temporaries whatever the
image size). No bpy.
"""

from __future__ import annotations

import math

import numpy as np

from ._checks import count, f32, param, vec3

__all__ = [
    "warp_factors",
    "warp",
    "inverse_warp",
    "jacobian",
    "frame_from_directions",
    "to_frame",
    "from_frame",
    "fibonacci_sphere",
    "ashikhmin_shirley",
    "light_warping_shade",
    "warped_ambient_occlusion",
]

_F32 = np.float32


def warp_factors(k, alpha):
    """Scale factor lam = tan(arctan(alpha k)/6 + pi/4) (thesis 5.2.2).

    lam = 1 at k = 0, lam(-k) = 1/lam(k), lam in (1/sqrt(3), sqrt(3)). Since
    the stereographic radius is tan(theta/2) (theta: angle to the view), a
    direction perpendicular to the view (tan(theta/2) = 1) is tilted by
    arctan(alpha k)/3, at most 30 degrees ("at most half the light of a
    hemisphere moves to the other one"). k: curvature,
    convex positive (any units, alpha converts); alpha: any real (0 disables,
    negative inverts). Float32 out.
    """
    alpha = param(alpha, "alpha")
    k = f32(k)
    return np.tan(np.arctan(alpha * k) / 6 + _F32(np.pi / 4)).astype(_F32, copy=False)


def _one_plus_z(lu, lv, lz):
    """1 + lz for unit vectors, without cancellation near the antipode."""
    s2 = lu * lu + lv * lv
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(lz >= 0, 1 + lz, s2 / (1 - lz))


def warp(l, lam_u, lam_v):
    """W(l) in the frame {u, v, z} (thesis 5.2.2)::

        W(l) = (2 t lam_u l_u / (1 + l_z), 2 t lam_v l_v / (1 + l_z), 2 t - 1)
        t = (1 + l_z)^2 / ((1 + l_z)^2 + lam_u^2 l_u^2 + lam_v^2 l_v^2)

    l: (..., 3) unit directions expressed in the frame (:func:`to_frame`);
    lam_u, lam_v broadcast against l[..., 0]. Evaluated as
    (2 lam_u l_u h, 2 lam_v l_v h, 2 h^2 - Q) / Q with h = 1 + l_z and
    Q = h^2 + lam_u^2 l_u^2 + lam_v^2 l_v^2, which has unit norm exactly and no
    division by zero except at the antipode l = -z, a fixed point returned
    as (0, 0, -1). The inverse is ``warp(l, 1/lam_u, 1/lam_v)``
    (:func:`inverse_warp`). Float32 (..., 3) out.
    """
    l = vec3(l, "l")
    lu, lv, lz = l[..., 0], l[..., 1], l[..., 2]
    lam_u, lam_v = f32(lam_u), f32(lam_v)
    h = _one_plus_z(lu, lv, lz)
    pu, pv = lam_u * lu, lam_v * lv
    q = h * h + pu * pu + pv * pv
    ok = q > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1 / q, 0.0)
        out = np.stack(np.broadcast_arrays(2 * pu * h * inv, 2 * pv * h * inv,
                                           np.where(ok, 2 * h * h * inv - 1, -1.0)), -1)
    return out.astype(_F32, copy=False)


def inverse_warp(l_warped, lam_u, lam_v):
    """W^-1(l') = W with 1/lam (alpha -> -alpha)."""
    return warp(l_warped, 1 / f32(lam_u), 1 / f32(lam_v))


def jacobian(l_warped, lam_u, lam_v):
    """J(l') = dl / dl', the area ratio of W^-1 at the *warped* direction l'.

    With l = W^-1(l') (W built from lam_u, lam_v), J is |det D(W^-1)| at l',
    i.e. 1 / |det DW| at l. It is the density of the change of variables used
    by :func:`light_warping_shade` (thesis 5.2.3)::

        int f(l) L(W(l)) dl = int f(W^-1(l')) L(l') J(l') dl'

    The formula printed in chapter 5 and at the end of appendix A is correct
    (for unit l')::

        J = 4 lam_u^3 lam_v^3 (1 + l'_z)^2
            / (lam_u^2 lam_v^2 (1 + l'_z)^2 + lam_v^2 l'_u^2 + lam_u^2 l'_v^2)^2

    (derivation: the sphere's area element in stereographic coordinates
    a = l_u/(1 + l_z) is 4/(1 + a^2 + b^2)^2 da db; a' = lam_u a, b' = lam_v b).
    Checked numerically by the tests: J = 1 for lam = 1, its mean over a
    uniform (Fibonacci) sphere is 1, it matches finite-difference area ratios
    of W^-1, and it satisfies the identity above. Two slips in the printed
    derivation do not reach the result: appendix A writes dtau = 2/(1 + tau^2)
    dtheta (it is dtheta = 2/(1 + tau^2) dtau) and eq. A.5 has 4 lam_u lam_v
    where A.4 gives 4 lam_u^3 lam_v^3 (A.7 onwards is right again).

    Evaluated as 4 lam_u^3 lam_v^3 / (lam_u^2 lam_v^2 h + (1 - l'_z)
    (lam_v^2 c_u + lam_u^2 c_v))^2 with h = 1 + l'_z and c_u = l'_u^2 /
    (l'_u^2 + l'_v^2) (divide the printed form by h^2 and use
    l'_u^2 + l'_v^2 = (1 - l'_z) h): the denominator never vanishes. At the
    poles c_u = c_v = 1/2: J(z) = 1/(lam_u lam_v) exactly; at the antipode the
    limit depends on the direction of approach when lam_u != lam_v, and the
    value returned there (lam_u lam_v)^3 / ((lam_u^2 + lam_v^2)/2)^2 is exact
    in the isotropic case (lam^2).

    The Jacobian of W itself at an unwarped l, dl'/dl, is
    ``jacobian(l, 1/lam_u, 1/lam_v)``. Float32 out, shape of l'[..., 0].
    """
    l = vec3(l_warped, "l_warped")
    lu, lv, lz = l[..., 0], l[..., 1], l[..., 2]
    lam_u, lam_v = f32(lam_u), f32(lam_v)
    s2 = lu * lu + lv * lv
    with np.errstate(divide="ignore", invalid="ignore"):
        cu = np.where(s2 > 0, lu * lu / s2, 0.5)
    cv = 1 - cu
    lu2, lv2 = lam_u * lam_u, lam_v * lam_v
    den = lu2 * lv2 * (1 + lz) + (1 - lz) * (lv2 * cu + lu2 * cv)
    return (4 * lu2 * lam_u * lv2 * lam_v / (den * den)).astype(_F32, copy=False)


def frame_from_directions(dir1_xy):
    """Camera-space frame vectors (u, v) from the image-plane principal
    direction dir1 (..., 2) (x right, y up, as in
    :class:`expressive_addon.core.descriptor.Descriptor`): u = (d, 0)
    normalised, v = z x u = (-d_y, d_x, 0), z = (0, 0, 1); {u, v, z} is
    right-handed and v is the descriptor's dir2. Zero directions (background)
    give u = (1, 0, 0). Returns float32 (u, v), each (..., 3)."""
    d = f32(dir1_xy)
    if d.ndim == 0 or d.shape[-1] != 2:
        raise ValueError(f"dir1_xy must have shape (..., 2); got {d.shape}")
    norm = np.hypot(d[..., 0], d[..., 1])
    ok = norm > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = np.where(ok, d[..., 0] / norm, 1.0)
        dy = np.where(ok, d[..., 1] / norm, 0.0)
    z = np.zeros_like(dx)
    u = np.stack([dx, dy, z], -1).astype(_F32, copy=False)
    v = np.stack([-dy, dx, z], -1).astype(_F32, copy=False)
    return u, v


def to_frame(l_cam, u, v):
    """Camera-space directions (..., 3) to the frame {u, v, z}: (l.u, l.v, l_z)."""
    l_cam, u, v = vec3(l_cam, "l_cam"), vec3(u, "u"), vec3(v, "v")
    lu = np.sum(l_cam * u, -1)
    lv = np.sum(l_cam * v, -1)
    lz = l_cam[..., 2]
    return np.stack(np.broadcast_arrays(lu, lv, lz), -1).astype(_F32, copy=False)


def from_frame(l_frame, u, v):
    """Frame coordinates (..., 3) back to camera space: l_u u + l_v v + l_z z."""
    l_frame, u, v = vec3(l_frame, "l_frame"), vec3(u, "u"), vec3(v, "v")
    out = l_frame[..., 0:1] * u + l_frame[..., 1:2] * v
    out = out + l_frame[..., 2:3] * np.array([0, 0, 1], _F32)
    return out.astype(_F32, copy=False)


def fibonacci_sphere(n):
    """n deterministic, nearly uniform unit directions (n, 3) float32 (the
    Fibonacci lattice): each stands for a solid angle of 4 pi / n."""
    n = count(n, "n")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    phi = i * (np.pi * (3 - np.sqrt(5)))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1).astype(_F32)


def _normalise(x):
    n = np.sqrt(np.sum(x * x, -1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(n > 0, x / n, 0.0).astype(_F32, copy=False)


def ashikhmin_shirley(n, l, e, rd, rs, nu, nv=None, *, tangent=None, lobe="both"):
    """Ashikhmin-Shirley BRDF (Ashikhmin & Shirley 2000; thesis 3 and 5.2.3).

    rho = rho_d + rho_s with, for n.l > 0 and n.e > 0 (0 otherwise)::

        rho_d = 28 rd / (23 pi) (1 - rs) (1 - (1 - n.l/2)^5) (1 - (1 - n.e/2)^5)
        rho_s = sqrt((nu + 1)(nv + 1)) / (8 pi)
                * (n.h)^((nu (h.x)^2 + nv (h.y)^2) / (1 - (n.h)^2))
                / ((h.l) max(n.l, n.e)) * F(h.l)
        F = rs + (1 - rs)(1 - e.h)^5                       (Schlick)

    h = normalise(l + e); x, y: the surface tangent frame (x = tangent
    projected onto the tangent plane, y = n x x), needed only when nu != nv
    (ValueError otherwise). Reciprocal in (l, e). The diffuse directional
    albedo is exactly rd (1 - rs)(1 - (1 - n.e/2)^5) <= 1, the specular one
    stays below 1 for rs = 1 (both tested). lobe: "both", "diffuse" or
    "specular" (Radiance Scaling scales the two lobes separately, 5.3.2).

    n, l, e: (..., 3) unit vectors, e toward the viewer. rd, rs in [0, 1],
    nu, nv >= 0 (nv defaults to nu) broadcast against the pixel shape; for
    colour, call per channel. Returns float32 of the broadcast pixel shape.
    """
    if lobe not in ("both", "diffuse", "specular"):
        raise ValueError(f"lobe must be 'both', 'diffuse' or 'specular'; got {lobe!r}")
    rd = param(rd, "rd", 0.0, 1.0)
    rs = param(rs, "rs", 0.0, 1.0)
    nu = param(nu, "nu", 0.0)
    nv = nu if nv is None else param(nv, "nv", 0.0)
    n, l, e = vec3(n, "n"), vec3(l, "l"), vec3(e, "e")
    nl = np.sum(n * l, -1)
    ne = np.sum(n * e, -1)
    h = _normalise(l + e)
    nh = np.clip(np.sum(n * h, -1), -1.0, 1.0)
    hl = np.sum(h * l, -1)
    if np.any(nu != nv):
        if tangent is None:
            raise ValueError("an anisotropic Ashikhmin-Shirley lobe (nu != nv) needs a tangent")
        t = vec3(tangent, "tangent")
        x = _normalise(t - np.sum(t * n, -1, keepdims=True) * n)
        y = np.cross(n, x)
        hx, hy = np.sum(h * x, -1), np.sum(h * y, -1)
        s2 = hx * hx + hy * hy
        with np.errstate(divide="ignore", invalid="ignore"):
            expo = np.where(s2 > 1e-12, (nu * hx * hx + nv * hy * hy) / s2, 0.5 * (nu + nv))
    else:
        expo = nu
    f = rs + (1 - rs) * (1 - hl) ** 5
    ok = (nl > 0) & (ne > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        spec = (np.sqrt((nu + 1) * (nv + 1)) / _F32(8 * np.pi)
                * np.maximum(nh, 0.0) ** expo / (hl * np.maximum(nl, ne)) * f)
    nlc, nec = np.clip(nl, 0.0, 1.0), np.clip(ne, 0.0, 1.0)
    diff = (_F32(28 / (23 * np.pi)) * rd * (1 - rs)
            * (1 - (1 - nlc / 2) ** 5) * (1 - (1 - nec / 2) ** 5))
    spec = np.where(ok, spec, 0.0)
    total = diff if lobe == "diffuse" else spec if lobe == "specular" else diff + spec
    out = np.where(ok, total, 0.0)
    return out.astype(_F32, copy=False)


def _pixel_shape(*arrays_and_vectors):
    shapes = []
    for a, is_vec in arrays_and_vectors:
        shapes.append(a.shape[:-1] if is_vec else a.shape)
    return np.broadcast_shapes(*shapes)


def _solid_angles(solid_angle, n_samples):
    if solid_angle is None:
        return np.full(n_samples, 4 * np.pi / n_samples, _F32)
    w = param(solid_angle, "solid_angle", 0.0)
    return np.broadcast_to(w, (n_samples,)).astype(_F32)


#: pixels x samples per chunk: ~30 float32 temporaries of this many elements
#: (x3 for vectors), i.e. about 40 MB of working set whatever the image size.
_CHUNK_ELEMENTS = 1 << 17


def _prepare(n, t1, k1, k2, alpha, extra=()):
    """Flattened per-pixel frame and warp factors: shape, (P, 1, 3) vectors,
    (P, 1) lambdas."""
    u, v = frame_from_directions(t1[..., :2])
    shape = _pixel_shape((n, True), (u, True), (k1, False), (k2, False), *extra)
    P = int(np.prod(shape, dtype=np.int64))

    def flat(a, vec):
        return np.broadcast_to(a, shape + ((3,) if vec else ())).reshape((P, 1, 3) if vec else (P, 1))

    lam_u = flat(warp_factors(k1, alpha), False)
    lam_v = flat(warp_factors(k2, alpha), False)
    return shape, P, flat, flat(n, True), flat(u, True), flat(v, True), lam_u, lam_v


def _chunks(P, N):
    step = max(1, _CHUNK_ELEMENTS // max(P, 1))
    return [(i, min(i + step, N)) for i in range(0, N, step)]


def light_warping_shade(n, e, t1, k1, k2, env_dirs, env_radiance, alpha, *,
                        rd=0.8, rs=0.04, nu=20.0, nv=None, gamma=0.0,
                        solid_angle=None, brdf=None):
    """Light-warped shading from a pre-sampled environment (thesis 5.2.3)::

        L' = sum_i rho(e, l_i) max(n.l_i, 0) L(l'_i) J(l'_i) w_i,   l_i = W^-1(l'_i)
        L'_gamma = (lam_u lam_v)^gamma L'                           (eq. 5.3)

    The environment samples l'_i are taken as the *warped* directions (their
    radiance is known only there), W^-1 gives the incident direction where
    the BRDF and the cosine are evaluated, and J (:func:`jacobian`) makes the
    sum estimate eq. 5.2 (tested against the direct form). lam_u =
    warp_factors(k1, alpha), lam_v = warp_factors(k2, alpha), frame u = t1.

    n, e: (..., 3) camera-space unit normal and view direction (toward the
    camera; (0, 0, 1) under orthographic projection). t1: (..., 2) image-plane
    direction of k1 (descriptor ``dir1``) or (..., 3) with zero z. k1, k2:
    curvatures, convex positive. env_dirs: (N, 3) camera-space unit
    directions; env_radiance: (N,) or (N, C). solid_angle: per-sample weight
    w_i, scalar or (N,), default 4 pi / N (uniform sphere samples; use 1 for
    samples that carry integrated power). brdf: callable (n, l, e) -> values,
    called with (P, 1, 3), (P, C, 3), (P, 1, 3) arrays (P pixels, C samples)
    and returning (P, C); default :func:`ashikhmin_shirley` with rd, rs, nu,
    nv (its anisotropy, if any, aligned with t1). gamma: cartoon contrast of
    eq. 5.3 (0: off; the thesis writes its range as [-1, 1]). alpha = 0 is
    plain shading. Vectorised over pixels x chunks of samples (about 40 MB
    of temporaries). Returns float32 (...) or (..., C).
    """
    n, e = vec3(n, "n"), vec3(e, "e")
    t1, k1, k2 = f32(t1), f32(k1), f32(k2)
    gamma = param(gamma, "gamma")
    dirs = vec3(env_dirs, "env_dirs").reshape(-1, 3)
    rad = f32(env_radiance)
    N = dirs.shape[0]
    if rad.shape[:1] != (N,) or rad.ndim > 2:
        raise ValueError(f"env_radiance must have shape ({N},) or ({N}, C); got {rad.shape}")
    rad2 = rad.reshape(N, -1)
    w = _solid_angles(solid_angle, N)
    shape, P, flat, n_, u, v, lam_u, lam_v = _prepare(n, t1, k1, k2, alpha, ((e, True),))
    e_ = flat(e, True)
    inv_u, inv_v = 1 / lam_u, 1 / lam_v
    if brdf is None:
        def brdf(nn, ll, ee):
            return ashikhmin_shirley(nn, ll, ee, rd, rs, nu, nv, tangent=u)
    acc = np.zeros((P, rad2.shape[1]), _F32)
    for i0, i1 in _chunks(P, N):
        lp = to_frame(dirs[None, i0:i1], u, v)                         # (P, C, 3)
        l_cam = from_frame(warp(lp, inv_u, inv_v), u, v)
        cos = np.maximum(np.sum(n_ * l_cam, -1), 0.0)
        f = f32(brdf(n_, l_cam, e_)) * cos * jacobian(lp, lam_u, lam_v) * w[i0:i1]
        acc += f @ rad2[i0:i1]
    if np.any(gamma != 0):
        acc *= (lam_u * lam_v) ** gamma
    return acc.reshape(shape + rad.shape[1:])


def warped_ambient_occlusion(n, t1, k1, k2, alpha, visibility=None, dirs=None, *,
                             solid_angle=None, form="printed"):
    """Warped ambient occlusion (thesis 5.2.3, fig 5.11).

    form="printed" is the thesis's formula, over the whole sphere of l::

        A'(p) = 1/pi int max(n.W(l), 0) V(W(l)) dl
              = 1/pi int max(n.l', 0) V(l') J(l') dl'      (change of variables)

    an occlusion where each direction l' is weighted by the density J; note
    that an unoccluded point does not get exactly 1 unless lam = 1.
    form="lookup" keeps the cosine unwarped, as in eq. 5.2::

        A'(p) = 1/pi int max(n.l, 0) V(W(l)) dl

    which is 1 wherever V = 1. Both are standard AO for alpha = 0.

    visibility: callable taking camera-space directions of shape (P, C, 3)
    (P = the pixels, flattened in C order; C = a chunk of samples) and
    returning V in [0, 1] of shape (P, C); None means unoccluded. dirs:
    (N, 3) unit sample directions, default a 256-point Fibonacci sphere;
    solid_angle default 4 pi / N. Returns float32 of the pixel shape.
    """
    if form not in ("printed", "lookup"):
        raise ValueError(f"form must be 'printed' or 'lookup'; got {form!r}")
    n = vec3(n, "n")
    t1, k1, k2 = f32(t1), f32(k1), f32(k2)
    dirs = fibonacci_sphere(256) if dirs is None else vec3(dirs, "dirs").reshape(-1, 3)
    N = dirs.shape[0]
    w = _solid_angles(solid_angle, N)
    shape, P, flat, n_, u, v, lam_u, lam_v = _prepare(n, t1, k1, k2, alpha)
    acc = np.zeros(P, _F32)
    for i0, i1 in _chunks(P, N):
        d = dirs[None, i0:i1]
        lw = from_frame(warp(to_frame(d, u, v), lam_u, lam_v), u, v)   # (P, C, 3)
        cos = np.maximum(np.sum(n_ * (lw if form == "printed" else d), -1), 0.0)
        if visibility is not None:
            cos = cos * f32(visibility(lw))
        acc += cos @ w[i0:i1]
    acc *= _F32(1 / math.pi)
    return acc.reshape(shape)
