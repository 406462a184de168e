"""Generalised lines (thesis chapter 7; Vergne et al., "Implicit Brushes for
Stylized Line-based Rendering", Eurographics 2011).

Every line type is the set of local maxima of a height field h along a
direction field theta (eq. 7.1): ``S = {s : dh/dtheta = 0, d2h/dtheta2 < 0}``.

1. :func:`features` builds (h, theta) for the six line types of table 7.1;
2. :func:`singularity` builds gamma, where theta is undefined or the surface
   is occluded (junctions, silhouettes);
3. :func:`extract_profiles` samples h along ``c(t) = x + t theta(x)`` on each
   pixel, stops before singularities, fits a cubic by least squares and keeps
   the maximum: the pixel's *profile* (distance to the skeleton, height and
   curvature of the detail), the message the implicit brushes of
   :mod:`expressive_addon.core.brushes` stylise.

Conventions (see :mod:`expressive_addon.core`): row 0 is the top of the image;
image-plane vectors are (x, y) with x = column and y *up* (= -row); depth is
the view-axis distance, background where it is inf, NaN or <= 0; curvature is
convex positive, so ridges are maxima of k1 (= k_max). Pure NumPy, float32,
vectorised over pixels; the only Python loops are over the 2k+1 samples of a
profile and the 8 neighbours of a pixel.

Memory: :func:`extract_profiles` holds about 14 float32 planes at a time
(four cubic coefficients, the per-pixel step, sample coordinates and the
outputs): about 115 MB at 1920x1080.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import descriptor as _desc

__all__ = [
    "KINDS",
    "GAMMA_MAX",
    "Profiles",
    "features",
    "singularity",
    "extract_profiles",
    "skeleton_points",
]

KINDS = ("contour", "surface_edge", "luminance_edge", "ridge", "valley", "inflection")

#: Thesis Gamma_max: the accumulated singularity at which profile sampling stops.
GAMMA_MAX = 1.0

_F32 = np.float32
_TINY = 1e-12


@dataclass
class Profiles:
    """Per-pixel profiles from :func:`extract_profiles` (thesis 7.2). Float32
    (H, W) arrays except ``direction`` (H, W, 2) and ``valid`` (bool).

    offset     signed distance in pixels, along ``direction``, from the pixel
               to its skeleton point: skeleton = pixel + offset * direction
               (x right, y up). The thesis's d_s is ``abs(offset)``.
    height     p(t_x), the fitted profile at the skeleton.
    curvature  p''(t_x) in 1/pixel^2 units of h; negative (a maximum).
    step       sampling step in pixels (1, or less where a singularity was near).
    direction  the unit direction field used (zero where invalid).
    valid      True where a maximum was found inside the sampled range.
    Every float field is 0 where ``valid`` is False.
    """

    offset: np.ndarray
    height: np.ndarray
    curvature: np.ndarray
    step: np.ndarray
    direction: np.ndarray
    valid: np.ndarray


# ---------------------------------------------------------------------------
# feature fields (table 7.1)


def features(kind, *, normal=None, depth=None, luminance=None, descriptor=None,
             iterations=0, eps=0.01, step=0.25):
    """Height and direction fields (h, theta) of one line type (table 7.1).

    kind : one of :data:`KINDS`
        'contour'        h = |g_d|, theta = g_d/|g_d|, g_d = Sobel of depth
                         (needs ``depth``). Background is replaced by a far
                         plane ``max + (max - min) + 1`` of the finite depths
                         so that silhouettes against it are strong edges.
        'surface_edge'   g_n = (-nx/nz, -ny/nz) with nz >= eps (``normal``
                         (H, W, 3) camera space; ``depth`` optional, marks
                         background).
        'luminance_edge' Sobel of luminance = mean of RGB (``luminance``
                         (H, W) or (H, W, C)); works on plain video.
        'ridge'          h = k_max = k1, theta = dir1 (``descriptor``).
        'valley'         h = -k_min = -k2, theta = dir2 (``descriptor``).
        'inflection'     h = |g_H|, g_H = Sobel of the descriptor's mean
                         curvature (``descriptor``).
    iterations : int >= 0
        Scale: Perona-Malik diffusion (:func:`descriptor.diffuse`) of the
        first-order vector field before taking its norm and direction, so h
        and theta are smoothed together. Silhouettes insulate: the
        conductance is the descriptor's when given, else ``1 -`` the
        silhouette weight of the depth (background 0), else 1. Ignored for
        ridges and valleys, whose scale is the descriptor's own ``iterations``.

    Returns h (H, W) float32 >= 0 for gradient kinds, theta (H, W, 2) float32
    unit (x right, y up), zero where h has no direction or on background.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    iterations = _desc._check_int(iterations, "iterations")
    if kind in ("ridge", "valley", "inflection"):
        if descriptor is None:
            raise ValueError(f"kind {kind!r} needs a descriptor")
        valid = np.asarray(descriptor.valid, bool)
        if kind == "ridge":
            h = np.where(valid, descriptor.k1, 0).astype(_F32)
            theta = _unit(np.asarray(descriptor.dir1, _F32) * valid[..., None])
            return h, theta
        if kind == "valley":
            h = np.where(valid, -np.asarray(descriptor.k2, _F32), 0).astype(_F32)
            theta = _unit(np.asarray(descriptor.dir2, _F32) * valid[..., None])
            return h, theta
        H_ = np.where(valid, descriptor.mean, 0).astype(_F32)
        g = _sobel_xy(H_)
        g *= valid
        cond = np.asarray(descriptor.conductance, _F32)
        return _finish(g, cond, iterations, step, valid)

    if kind == "contour":
        if depth is None:
            raise ValueError("kind 'contour' needs depth")
        d = _as_plane(depth, "depth")
        valid = np.isfinite(d) & (d > 0)
        if valid.any():
            lo, hi = float(d[valid].min()), float(d[valid].max())
            far = hi + (hi - lo) + 1.0
        else:
            far = 1.0
        d = np.where(valid, d, far).astype(_F32)
        g = _sobel_xy(d)
        return _finish(g, None, iterations, step, None)

    if kind == "surface_edge":
        if normal is None:
            raise ValueError("kind 'surface_edge' needs normal")
        n = np.asarray(normal, _F32)
        if n.ndim != 3 or n.shape[2] != 3:
            raise ValueError(f"normal must have shape (H, W, 3); got {n.shape}")
        valid = np.all(np.isfinite(n), axis=2)
        if depth is not None:
            d = _as_plane(depth, "depth")
            if d.shape != n.shape[:2]:
                raise ValueError(f"depth shape {d.shape} does not match normal {n.shape}")
            valid &= np.isfinite(d) & (d > 0)
        n = np.where(valid[..., None], n, 0)
        nz = np.maximum(n[..., 2], _F32(eps))
        g = np.stack((-n[..., 0] / nz, -n[..., 1] / nz)).astype(_F32)
        g *= valid
        cond = None
        if depth is not None and iterations > 0:
            cond = _depth_conductance(d, valid)
        return _finish(g, cond, iterations, step, valid)

    # luminance_edge
    if luminance is None:
        raise ValueError("kind 'luminance_edge' needs luminance")
    lum = np.asarray(luminance, _F32)
    if lum.ndim == 3:
        lum = lum[..., :3].mean(axis=2, dtype=_F32) if lum.shape[2] >= 3 else lum.mean(axis=2)
    if lum.ndim != 2:
        raise ValueError(f"luminance must have shape (H, W) or (H, W, C); got {np.shape(luminance)}")
    valid = np.isfinite(lum)
    lum = np.where(valid, lum, 0).astype(_F32)
    g = _sobel_xy(lum)
    return _finish(g, None, iterations, step, valid)


def singularity(theta, *, depth=None, video=False,
                silhouette_threshold=_desc.DEFAULT_SILHOUETTE_THRESHOLD):
    """Singularity field gamma in [0, 1] (thesis 7.2).

    ``gamma_theta(x) = 1 - sum_i |theta(x) . theta_i(x)| / 8`` over the 8
    neighbours (edge-replicated at the border); 0 where theta is locally
    parallel, up to 1 where it is undefined (zero) or turns.
    ``gamma_d`` is the depth-gradient magnitude normalised to [0, 1]: the
    descriptor's silhouette weight, a smoothstep of |grad log depth| from
    ``threshold / 2`` to ``threshold`` (so a relative depth step of 4 % is a
    full occlusion), 1 next to background. ``gamma = max(gamma_theta,
    gamma_d)``; only gamma_theta when ``video`` or without ``depth``.
    theta: (H, W, 2). Returns (H, W) float32.
    """
    th = np.asarray(theta, _F32)
    if th.ndim != 3 or th.shape[2] != 2:
        raise ValueError(f"theta must have shape (H, W, 2); got {th.shape}")
    th = np.where(np.isfinite(th), th, 0).astype(_F32)
    H, W, _ = th.shape
    p = np.pad(th, ((1, 1), (1, 1), (0, 0)), mode="edge")
    s = np.zeros((H, W), _F32)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            q = p[1 + dr:1 + dr + H, 1 + dc:1 + dc + W]
            s += np.abs(th[..., 0] * q[..., 0] + th[..., 1] * q[..., 1])
    gamma = 1 - s / 8
    np.clip(gamma, 0, 1, out=gamma)
    if depth is not None and not video:
        d = _as_plane(depth, "depth")
        if d.shape != (H, W):
            raise ValueError(f"depth shape {d.shape} does not match theta {th.shape}")
        valid = np.isfinite(d) & (d > 0)
        dd = np.where(valid, d, 1).astype(_F32)
        gd = _desc.silhouette_weight(dd, valid, silhouette_threshold)
        gd[~valid] = 1
        np.maximum(gamma, gd, out=gamma)
    return gamma.astype(_F32)


# ---------------------------------------------------------------------------
# profiles (7.2)


def extract_profiles(height, direction, singularity=None, samples=4) -> Profiles:
    """Profiles of the height field ``height`` along ``direction`` (thesis 7.2).

    height : (H, W) float, h. Non-finite pixels are invalid and act as
        singularities (sampling stops before them).
    direction : (H, W, 2) float, theta, unit (x right, y up); renormalised
        here, zero or non-finite vectors give invalid pixels.
    singularity : (H, W) float >= 0, optional, gamma (see :func:`singularity`);
        default 0.
    samples : int >= 1, k: 2k+1 samples t_i = i * step, i = -k..k.

    On each pixel x, gamma is sampled at ``c(+-j) = x +- j theta(x)``,
    j = 1..k (bilinear) and accumulated; tau+- is the first j where the sum
    exceeds Gamma_max = 1 (k + 1 if none). The step is
    ``min(tau-, tau+) / (k + 1)``, so every sample lies strictly before the
    first singularity on both sides (step 1 when there is none); it is also
    at most ``exit / k`` with ``exit`` the distance to the image border along
    theta, so no sample leaves the image (pixels on the border whose theta
    points out of it are invalid). h is sampled
    bilinearly at ``c(i step)`` and fitted by ``p(u) = a u^3 + b u^2 + c u + d``
    (u = t / step) with the precomputed pseudo-inverse ``(X^T X)^-1 X^T``.
    The cubic has at most one maximum, ``u = c / (sqrt(b^2 - 3ac) - b)`` (the
    root ``(-b - sqrt(b^2 - 3ac)) / 3a`` written so that it also covers the
    quadratic case a = 0), where ``p'' = -2 sqrt(b^2 - 3ac) < 0``; it is the
    skeleton if ``|u| <= k``, else the pixel is invalid (ramps, planes,
    minima). Offsets and curvature are rescaled to pixels by ``step``.
    """
    h = np.asarray(height)
    th = np.asarray(direction)
    if h.ndim != 2:
        raise ValueError(f"height must have shape (H, W); got {h.shape}")
    H, W = h.shape
    if H == 0 or W == 0:
        raise ValueError(f"image must be at least 1x1; got {H}x{W}")
    if th.shape != (H, W, 2):
        raise ValueError(f"direction must have shape {(H, W, 2)}; got {th.shape}")
    k = _desc._check_int(samples, "samples")
    if k < 1:
        raise ValueError(f"samples must be >= 1; got {samples!r}")
    with np.errstate(invalid="ignore", over="ignore"):
        h = h.astype(_F32)
        th = th.astype(_F32)
        n = np.sqrt(th[..., 0] ** 2 + th[..., 1] ** 2)
        valid = np.isfinite(h) & np.isfinite(n) & (n > 1e-6)
    ux = np.where(valid, th[..., 0] / np.where(valid, n, 1), 0).astype(_F32)
    uy = np.where(valid, th[..., 1] / np.where(valid, n, 1), 0).astype(_F32)
    if singularity is None:
        g = np.zeros((H, W), _F32)
    else:
        g = np.asarray(singularity, _F32)
        if g.shape != (H, W):
            raise ValueError(f"singularity must have shape {(H, W)}; got {g.shape}")
        g = np.where(np.isfinite(g), g, 1).astype(_F32)
    g = np.where(np.isfinite(h), g, 1).astype(_F32)
    h = np.where(np.isfinite(h), h, 0).astype(_F32)

    # Padded planes: h edge-replicated, gamma = 1 outside the image.
    hp = np.pad(h, 1, mode="edge")
    gp = np.pad(g, 1, constant_values=1)
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    drow, dcol = -uy, ux     # one unit of t in (row, col)

    # Singularity scan: tau+- in units of the unit step.
    tau = np.full((H, W), k + 1, _F32)
    for sgn in ((1, -1) if g.any() else ()):
        acc = np.zeros((H, W), _F32)
        for j in range(1, k + 1):
            acc += _bilinear(gp, rows + (sgn * j) * drow, cols + (sgn * j) * dcol)
            hit = (acc > GAMMA_MAX) & (tau > j)
            tau[hit] = j
    # The image border stops sampling too: every sample stays inside.
    with np.errstate(divide="ignore", invalid="ignore"):
        ex = np.full((H, W), np.inf, _F32)
        for dv, lim in ((dcol, W - 1), (drow, H - 1)):
            pos = rows if dv is drow else cols
            a = np.abs(dv)
            ahead = np.where(dv > 0, lim - pos, pos)       # along +theta
            behind = np.where(dv > 0, pos, lim - pos)      # along -theta
            ex = np.minimum(ex, np.where(a > 1e-6, np.minimum(ahead, behind) / a, np.inf))
    step = np.minimum(tau / _F32(k + 1), ex / _F32(k)).astype(_F32)
    valid &= step > 1e-3

    # Least-squares cubic in u = t / step (pseudo-inverse for unit step).
    u = np.arange(-k, k + 1, dtype=np.float64)
    X = np.stack((u ** 3, u ** 2, u, np.ones_like(u)), axis=1)
    P = np.linalg.solve(X.T @ X, X.T).astype(_F32)        # (4, 2k+1)
    coef = np.zeros((4, H, W), _F32)
    sr, sc = step * drow, step * dcol
    for i in range(-k, k + 1):
        hi = _bilinear(hp, rows + i * sr, cols + i * sc)
        for m in range(4):
            coef[m] += P[m, i + k] * hi
    del sr, sc
    a, b, c, d = coef
    disc = b * b - 3 * a * c
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        sq = np.sqrt(np.maximum(disc, 0))
        den = sq - b
        scale = np.abs(a) + np.abs(b) + np.abs(c) + np.abs(d) + _F32(_TINY)
        ok = valid & (disc > 0) & (den > 1e-6 * scale)
        um = np.where(ok, c / np.where(ok, den, 1), 0).astype(_F32)
        ok &= np.abs(um) <= k
    um = np.where(ok, um, 0).astype(_F32)
    ph = ((a * um + b) * um + c) * um + d
    st = np.where(ok, step, 1)
    curv = -2 * sq / (st * st)
    off = um * step
    z = _F32(0)
    return Profiles(
        offset=np.where(ok, off, z).astype(_F32),
        height=np.where(ok, ph, z).astype(_F32),
        curvature=np.where(ok, curv, z).astype(_F32),
        step=np.where(valid, step, z).astype(_F32),
        direction=np.stack((ux, uy), axis=2) * ok[..., None],
        valid=ok,
    )


def skeleton_points(profiles: Profiles):
    """Image positions (x = column, y up = -row) of each pixel's skeleton
    point, as (col, row) float32 (H, W) arrays (NaN where invalid)."""
    H, W = profiles.offset.shape
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    o = profiles.offset
    sc = cols + o * profiles.direction[..., 0]
    sr = rows - o * profiles.direction[..., 1]
    sc[~profiles.valid] = np.nan
    sr[~profiles.valid] = np.nan
    return sc, sr


# ---------------------------------------------------------------------------
# helpers


def _bilinear(padded, rows, cols):
    """Bilinear lookup in a 1-pixel padded plane at unpadded (row, col),
    clamped to the padding."""
    Hp, Wp = padded.shape
    r = np.clip(rows + 1, 0, Hp - 1)
    c = np.clip(cols + 1, 0, Wp - 1)
    r0 = np.minimum(np.floor(r), Hp - 2).astype(np.intp)
    c0 = np.minimum(np.floor(c), Wp - 2).astype(np.intp)
    fr = (r - r0).astype(_F32)
    fc = (c - c0).astype(_F32)
    flat = padded.ravel()
    idx = r0 * Wp + c0
    v00 = flat[idx]
    v01 = flat[idx + 1]
    v10 = flat[idx + Wp]
    v11 = flat[idx + Wp + 1]
    top = v00 + fc * (v01 - v00)
    bot = v10 + fc * (v11 - v10)
    return top + fr * (bot - top)


def _sobel_xy(a):
    """Per-pixel Sobel gradient (2, H, W) in (x right, y up)."""
    dcol, drow = _desc._sobel(np.asarray(a, _F32))
    return np.stack((dcol, -drow)).astype(_F32)


def _finish(g, conductance, iterations, step, valid):
    if iterations > 0:
        if conductance is None:
            conductance = np.ones(g.shape[1:], _F32) if valid is None else valid.astype(_F32)
        _desc.diffuse(g, np.asarray(conductance, _F32), iterations, step=step)
    h = np.sqrt(g[0] * g[0] + g[1] * g[1])
    theta = _unit(np.moveaxis(g, 0, -1))
    if valid is not None:
        h *= valid
        theta *= valid[..., None]
    return h.astype(_F32), theta.astype(_F32)


def _unit(v):
    v = np.asarray(v, _F32)
    n = np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)
    ok = np.isfinite(n) & (n > _TINY)
    out = np.zeros(v.shape, _F32)
    out[ok] = v[ok] / n[ok, None]
    return out


def _depth_conductance(d, valid):
    dd = np.where(valid, d, 1).astype(_F32)
    ws = _desc.silhouette_weight(dd, valid)
    return ((1 - ws) * valid).astype(_F32)


def _as_plane(a, name):
    a = np.asarray(a, _F32)
    if a.ndim != 2:
        raise ValueError(f"{name} must have shape (H, W); got {a.shape}")
    return a
