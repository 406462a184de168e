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
   :mod:`expressive_addon.core.brushes` stylise;
4. :func:`hysteresis` keeps the lines worth drawing (strong somewhere, long
   enough: no specks) and :func:`smooth_skeleton` lets neighbouring pixels
   agree on a line's sub-pixel position (the staircase of point-sampled
   passes halves).

Conventions (see :mod:`expressive_addon.core`): row 0 is the top of the image;
image-plane vectors are (x, y) with x = column and y *up* (= -row); depth is
the view-axis distance, background where it is inf, NaN or <= 0; curvature is
convex positive, so ridges are maxima of k1 (= k_max). Pure NumPy, float32,
vectorised over pixels; the Python loops are over the 2k+1 samples of a
profile, the 8 neighbours of a pixel and bands of rows.

Speed (``benchmarks/lines_core.py``): :func:`singularity` and
:func:`extract_profiles` work band by band of rows (about 32k pixels, so
temporaries stay in cache), on ``workers`` threads (default all cores, at
most 8; NumPy releases the GIL in its loops); the bands and the threads do
not change a bit of the result, which is also bit-identical to the former
full-image implementation. :func:`extract_profiles` visits only the pixels
with a finite h and a direction, reads h and gamma together from one
interleaved (complex64) padded plane with one set of bilinear weights per
sample, fits the cubic from the unit-step samples of the singularity scan
(only the pixels whose step shrank, a few percent, are sampled again) and
reuses per-thread scratch arrays (fresh large temporaries cost a page fault
per 4 kB). At 1920x1080 on one core of a shared 2-core machine it takes
0.35-0.6 s (it was 1.5-3 s), singularity 60-90 ms (120-250), features
without diffusion 20-60 ms (110-280). The diffusion of :func:`features`
(``iterations``) is the multiscale form of :mod:`core.multiscale` by
default, whose cost does not grow with the iterations (the explicit
:func:`descriptor.diffuse`, about 15 ms per iteration at 1920x1080 on one
core, stays as ``method="explicit"``); both run on ``workers`` threads.

Memory at 1920x1080 (tracemalloc peaks): :func:`extract_profiles` about
90 MB, of which 49 MB are its outputs (the padded (h, gamma) plane is 17 MB,
scratch about 9 MB per thread; it was 360 MB); :func:`singularity` about
65 MB (97) including the descriptor's silhouette weight; :func:`features`
about 60 MB (120).
"""

from __future__ import annotations

import os
import queue
from concurrent.futures import ThreadPoolExecutor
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
    "cubic_fit_weights",
    "skeleton_points",
    "hysteresis",
    "smooth_skeleton",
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


def display_luminance(rgb):
    """The luminance that luminance edges read from a scene-linear render
    (H, W, C >= 3): each of R, G, B clipped to [0, 1] and display-encoded
    with the fixed sRGB transfer (12.92 x up to 0.0031308, else 1.055
    x^(1/2.4) - 0.055), then their mean; (H, W) float32. It is the one
    definition of both paths: the Python lines stage (and the ``lines``
    command on EXR passes) and the compositor's lines group, which computes
    it in Math nodes. The scene's view transform (Standard, AgX, Filmic) is
    not applied: a compositor group cannot read it, and the lines then do
    not change with it. Heights of luminance edges (``height_scale``) are in
    these units: a step from black to white is 1."""
    a = np.clip(np.nan_to_num(np.asarray(rgb, _F32)[..., :3]), 0, 1)
    enc = np.where(a <= _F32(0.0031308), _F32(12.92) * a,
                   _F32(1.055) * np.power(a, _F32(1 / 2.4)) - _F32(0.055))
    return enc.mean(axis=2, dtype=_F32).astype(_F32)



def features(kind, *, normal=None, depth=None, luminance=None, descriptor=None,
             iterations=0, eps=0.01, step=0.25, workers=None, method="multiscale"):
    """Height and direction fields (h, theta) of one line type (table 7.1).

    kind : one of :data:`KINDS`
        'contour'        h = |g_d|, theta = g_d/|g_d|, g_d = Sobel of depth
                         (needs ``depth``). Background is replaced by a far
                         plane ``2 max + 1`` of the finite depths (a jump
                         of at least the object's own depth: a silhouette
                         against infinity is the strongest contour, however
                         small the object's depth range).
        'surface_edge'   g_n = (-nx/nz, -ny/nz) with nz >= eps (``normal``
                         (H, W, 3) camera space; ``depth`` optional, marks
                         background).
        'luminance_edge' Sobel of luminance = mean of RGB (``luminance``
                         (H, W) or (H, W, C), display-encoded: from a
                         render, :func:`display_luminance`); works on plain
                         video.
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
    workers : int >= 1 or None (all cores, at most 8): threads of the
        diffusion; the result does not depend on it, bit for bit.
    method : "multiscale" (default) or "explicit"
        The diffusion's form, as :func:`descriptor.compute`'s: the pyramid
        of :mod:`core.multiscale` (the compositor's lines groups run the
        same), or the thesis's explicit steps (the reference).

    Returns h (H, W) float32 >= 0 for gradient kinds, theta (H, W, 2) float32
    unit (x right, y up), zero where h has no direction or on background.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    if method not in ("multiscale", "explicit"):
        raise ValueError(f"method must be 'multiscale' or 'explicit'; got {method!r}")
    iterations = _desc._check_int(iterations, "iterations")
    if kind in ("ridge", "valley", "inflection"):
        if descriptor is None:
            raise ValueError(f"kind {kind!r} needs a descriptor")
        valid = np.asarray(descriptor.valid, bool)
        if kind == "ridge":
            h = np.where(valid, descriptor.k1, 0).astype(_F32)
            d1 = np.asarray(descriptor.dir1, _F32)
            return h, _unit_planes(d1[..., 0], d1[..., 1], valid)
        if kind == "valley":
            h = np.where(valid, -np.asarray(descriptor.k2, _F32), 0).astype(_F32)
            d2 = np.asarray(descriptor.dir2, _F32)
            return h, _unit_planes(d2[..., 0], d2[..., 1], valid)
        H_ = np.where(valid, descriptor.mean, 0).astype(_F32)
        g = _sobel_xy(H_)
        g *= valid
        cond = np.asarray(descriptor.conductance, _F32)
        return _finish(g, cond, iterations, step, valid, workers, method)

    if kind == "contour":
        if depth is None:
            raise ValueError("kind 'contour' needs depth")
        d = _as_plane(depth, "depth")
        valid = np.isfinite(d) & (d > 0)
        if valid.any():
            lo, hi = float(d[valid].min()), float(d[valid].max())
            far = 2.0 * hi + 1.0
        else:
            far = 1.0
        d = np.where(valid, d, far).astype(_F32)
        g = _sobel_xy(d)
        return _finish(g, None, iterations, step, None, workers, method)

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
        return _finish(g, cond, iterations, step, valid, workers, method)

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
    return _finish(g, None, iterations, step, valid, workers, method)


def singularity(theta, *, depth=None, video=False,
                silhouette_threshold=_desc.DEFAULT_SILHOUETTE_THRESHOLD, workers=None):
    """Singularity field gamma in [0, 1] (thesis 7.2).

    ``gamma_theta(x) = 1 - sum_i |theta(x) . theta_i(x)| / 8`` over the 8
    neighbours (edge-replicated at the border); 0 where theta is locally
    parallel, up to 1 where it is undefined (zero) or turns.
    ``gamma_d`` is the depth-gradient magnitude normalised to [0, 1]: the
    descriptor's silhouette weight, a smoothstep of |grad log depth| from
    ``threshold / 2`` to ``threshold`` (so a relative depth step of 4 % is a
    full occlusion), 1 next to background. ``gamma = max(gamma_theta,
    gamma_d)``; only gamma_theta when ``video`` or without ``depth``.
    theta: (H, W, 2). workers: threads over bands of rows (None: all cores,
    at most 8); the result does not depend on it. Returns (H, W) float32.

    Each neighbour pair's |dot product| is computed once and used by both
    pixels, band by band of rows; the eight terms are still added in the
    same order for every pixel.
    """
    th = np.asarray(theta, _F32)
    if th.ndim != 3 or th.shape[2] != 2:
        raise ValueError(f"theta must have shape (H, W, 2); got {th.shape}")
    H, W, _ = th.shape
    d = None
    if depth is not None and not video:
        d = _as_plane(depth, "depth")
        if d.shape != (H, W):
            raise ValueError(f"depth shape {d.shape} does not match theta {th.shape}")
    nw = _resolve_workers(workers)
    # Edge-replicated component planes, non-finite components -> 0.
    px = np.empty((H + 2, W + 2), _F32)
    py = np.empty((H + 2, W + 2), _F32)
    for comp, pp in ((0, px), (1, py)):
        inner = pp[1:-1, 1:-1]
        np.copyto(inner, th[..., comp])
        inner[~np.isfinite(inner)] = 0
        pp[1:-1, 0] = inner[:, 0]
        pp[1:-1, -1] = inner[:, -1]
        pp[0] = pp[1]
        pp[-1] = pp[-2]
    gamma = np.empty((H, W), _F32)
    # Neighbours in the reference order; (dr, dc) forward pairs are stored
    # at the first pixel, backward ones read them at x - o.
    order = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    forward = ((0, 1), (1, -1), (1, 0), (1, 1))

    def band(rows):
        r0, r1 = rows
        n = r1 - r0
        # local row l = padded row r0 + l, l = 0..n+1
        X = px[r0:r1 + 2]
        Y = py[r0:r1 + 2]
        D = {}
        for dr, dc in forward:
            c0, c1 = max(0, -dc), W + 2 - max(0, dc)
            t = np.zeros((n + 2, W + 2), _F32)
            a = slice(0, n + 2 - dr), slice(c0, c1)
            b = slice(dr, n + 2), slice(c0 + dc, c1 + dc)
            tt = t[a]
            np.multiply(X[a], X[b], out=tt)
            tt += Y[a] * Y[b]
            np.abs(tt, out=tt)
            D[(dr, dc)] = t
        s = None
        for dr, dc in order:
            if (dr, dc) in D:
                term = D[(dr, dc)][1:n + 1, 1:W + 1]
            else:
                term = D[(-dr, -dc)][1 + dr:n + 1 + dr, 1 + dc:W + 1 + dc]
            if s is None:
                s = term.copy()
            else:
                s += term
        s /= 8
        g = gamma[r0:r1]
        np.subtract(1, s, out=g)
        np.clip(g, 0, 1, out=g)

    _run_bands(band, H, W, nw)
    del px, py
    if d is not None:
        valid = np.isfinite(d) & (d > 0)
        dd = np.where(valid, d, 1).astype(_F32)
        gd = _desc.silhouette_weight(dd, valid, silhouette_threshold)
        gd[~valid] = 1
        np.maximum(gamma, gd, out=gamma)
    return gamma


# ---------------------------------------------------------------------------
# profiles (7.2)


def extract_profiles(height, direction, singularity=None, samples=4, *, workers=None) -> Profiles:
    """Profiles of the height field ``height`` along ``direction`` (thesis 7.2).

    height : (H, W) float, h. Non-finite pixels are invalid and act as
        singularities (sampling stops before them).
    direction : (H, W, 2) float, theta, unit (x right, y up); renormalised
        here, zero or non-finite vectors give invalid pixels.
    singularity : (H, W) float >= 0, optional, gamma (see :func:`singularity`);
        default 0.
    samples : int >= 2, k: 2k+1 samples t_i = i * step, i = -k..k.
    workers : int >= 1 or None (all cores, at most 8): threads over bands of
        rows. The result does not depend on it, bit for bit.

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

    Work is done on the valid pixels only, band by band of about 32k pixels
    (cache-sized temporaries); h and gamma are interleaved in one padded
    plane so that a sample reads both with one set of bilinear weights, and
    the unit-step h samples are those of the singularity scan (only the
    pixels whose step shrank are sampled again).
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
    if k < 2:
        # 2k + 1 = 3 samples do not determine a cubic (the normal equations
        # are singular): this used to fail with numpy's LinAlgError.
        raise ValueError(f"samples must be >= 2 (a cubic needs at least 4 samples); got {samples!r}")
    if singularity is not None:
        g = np.asarray(singularity, _F32)
        if g.shape != (H, W):
            raise ValueError(f"singularity must have shape {(H, W)}; got {g.shape}")
    nw = _resolve_workers(workers)
    h = np.asarray(h, _F32)
    th = np.asarray(th, _F32)
    hfin = np.isfinite(h)

    # Interleaved padded plane: (h edge-replicated, gamma = 1 outside the
    # image), P = k + 1 pixels wide so that no sample needs clamping.
    P = k + 1
    Hp, Wp = H + 2 * P, W + 2 * P
    HG = np.empty((Hp, Wp, 2), _F32)
    hin = HG[P:P + H, P:P + W, 0]
    np.copyto(hin, h)
    hin[~hfin] = 0
    HG[P:P + H, :P, 0] = hin[:, :1]
    HG[P:P + H, P + W:, 0] = hin[:, -1:]
    HG[:P, :, 0] = HG[P, :, 0]
    HG[P + H:, :, 0] = HG[P + H - 1, :, 0]
    HG[..., 1] = 1
    gin = HG[P:P + H, P:P + W, 1]
    if singularity is None:
        gin[hfin] = 0
    else:
        np.copyto(gin, g)
        gin[~(np.isfinite(g) & hfin)] = 1
    scan = bool(gin.any())
    del gin, hin
    HGc = HG.view(np.complex64).reshape(-1)

    Pinv = cubic_fit_weights(k)                          # (4, 2k+1)

    out_off = np.zeros((H, W), _F32)
    out_h = np.zeros((H, W), _F32)
    out_c = np.zeros((H, W), _F32)
    out_s = np.zeros((H, W), _F32)
    out_d = np.zeros((H, W, 2), _F32)
    out_v = np.zeros((H, W), bool)
    kf = _F32(k)
    k1f = _F32(k + 1)

    base = (P - 1) * Wp + (P - 1)
    # Float32 holds the padded flat index exactly below 2^24 pixels.
    float_index = Hp * Wp < (1 << 24)
    Wpf, basef = _F32(Wp), _F32(base)

    def sample(ws, n, rf, cf, off_r, off_c, out):
        """(h, gamma) bilinear at unpadded (rf + off_r, cf + off_c) into
        ``out`` (complex64, real = h, imag = gamma). The position is rounded
        as an absolute coordinate plus one (the 1-pixel padded frame of the
        reference implementation) so that the weights, hence the results,
        are those of :func:`_bilinear`. Scratch arrays come from ``ws``."""
        r, c = ws.f32("r", n), ws.f32("c", n)
        fl_r, fl_c = ws.f32("fl_r", n), ws.f32("fl_c", n)
        np.add(rf, off_r, out=r)
        r += 1
        np.add(cf, off_c, out=c)
        c += 1
        np.floor(r, out=fl_r)
        np.floor(c, out=fl_c)
        r -= fl_r
        c -= fl_c
        ii = ws.get("ii", np.intp, n)
        if float_index:
            fl_r *= Wpf
            fl_r += fl_c
            fl_r += basef
            np.copyto(ii, fl_r, casting="unsafe")
        else:
            np.copyto(ii, fl_r, casting="unsafe")
            ii *= Wp
            ij = ws.get("ij", np.intp, n)
            np.copyto(ij, fl_c, casting="unsafe")
            ii += ij
            ii += base
        # complex64 = (h, gamma): a real weight times it is exactly the two
        # float32 products, without NumPy's slow (N, 2) broadcasting. Every
        # index is inside the padded plane ('wrap' only skips the checks).
        v00, v01 = ws.c64("v00", n), ws.c64("v01", n)
        v10, v11 = ws.c64("v10", n), ws.c64("v11", n)
        HGc.take(ii, out=v00, mode="wrap")
        ii += 1
        HGc.take(ii, out=v01, mode="wrap")
        ii += Wp
        HGc.take(ii, out=v11, mode="wrap")
        ii -= 1
        HGc.take(ii, out=v10, mode="wrap")
        np.subtract(v01, v00, out=v01)
        v01 *= c
        v01 += v00                      # top
        np.subtract(v11, v10, out=out)
        out *= c
        out += v10                      # bottom
        out -= v01
        out *= r
        out += v01
        return out

    def band(rows, ws):
        r0, r1 = rows
        m = (r1 - r0) * W
        tx, ty, nrm = ws.f32("tx", m), ws.f32("ty", m), ws.f32("nrm", m)
        np.copyto(tx.reshape(r1 - r0, W), th[r0:r1, :, 0])
        np.copyto(ty.reshape(r1 - r0, W), th[r0:r1, :, 1])
        with np.errstate(invalid="ignore", over="ignore"):
            np.multiply(tx, tx, out=nrm)
            t2 = ws.f32("t2", m)
            np.multiply(ty, ty, out=t2)
            nrm += t2
            np.sqrt(nrm, out=nrm)
            ok, ok2 = ws.get("ok", bool, m), ws.get("ok2", bool, m)
            np.isfinite(nrm, out=ok)
            ok &= hfin[r0:r1].reshape(-1)
            np.greater(nrm, 1e-6, out=ok2)
            ok &= ok2
        sel = np.flatnonzero(ok)
        n = sel.size
        if n == 0:
            return
        ux, uy, nr = ws.f32("ux", n), ws.f32("uy", n), ws.f32("nr", n)
        tx.take(sel, out=ux, mode="wrap")
        ty.take(sel, out=uy, mode="wrap")
        nrm.take(sel, out=nr, mode="wrap")
        ux /= nr
        uy /= nr
        rr, cc = ws.get("rr", np.intp, n), ws.get("cc", np.intp, n)
        np.floor_divide(sel, W, out=rr)
        np.multiply(rr, W, out=cc)
        np.subtract(sel, cc, out=cc)
        rr += r0
        rf, cf = ws.f32("rf", n), ws.f32("cf", n)
        np.copyto(rf, rr, casting="unsafe")
        np.copyto(cf, cc, casting="unsafe")
        drow = ws.f32("drow", n)
        np.negative(uy, out=drow)
        dcol = ux
        # Singularity scan at unit step; its h samples are kept for the fit.
        hs = {i: ws.f32(f"h{i}", n) for i in range(-k, k + 1)}
        h[r0:r1].reshape(-1).take(sel, out=hs[0], mode="wrap")
        tau = ws.f32("tau", n)
        tau.fill(k1f)
        acc, offr, offc = ws.f32("acc", n), ws.f32("offr", n), ws.f32("offc", n)
        v = ws.c64("v", n)
        hit = ws.get("hit", bool, n)
        for sgn in (1, -1):
            acc.fill(0)
            for j in range(1, k + 1):
                np.multiply(sgn * j, drow, out=offr)
                np.multiply(sgn * j, dcol, out=offc)
                sample(ws, n, rf, cf, offr, offc, v)
                np.copyto(hs[sgn * j], v.real)
                if scan:
                    acc += v.imag
                    np.greater(acc, GAMMA_MAX, out=hit)
                    np.minimum(tau, _F32(j), out=tau, where=hit)
        # The image border stops sampling too: every sample stays inside.
        ex, near, a = ws.f32("ex", n), ws.f32("near", n), ws.f32("a", n)
        ex.fill(np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for dv, lim, pos in ((dcol, W - 1, cf), (drow, H - 1, rf)):
                np.abs(dv, out=a)
                np.subtract(_F32(lim), pos, out=near)
                np.minimum(pos, near, out=near)
                np.greater(a, 1e-6, out=hit)
                np.divide(near, a, out=near, where=hit)
                np.minimum(ex, near, out=ex, where=hit)
        step = ws.f32("step", n)
        np.divide(tau, k1f, out=step)
        ex /= kf
        np.minimum(step, ex, out=step)
        # Pixels whose step shrank: sample h again at i * step.
        redo = np.flatnonzero(step != 1)
        if redo.size:
            q = redo.size
            sr = step[redo] * drow[redo]
            sc = step[redo] * dcol[redo]
            rf_, cf_ = rf[redo], cf[redo]
            vq = np.empty(q, np.complex64)
            for i in range(1, k + 1):
                for sgn in (1, -1):
                    hs[sgn * i][redo] = sample(ws, q, rf_, cf_, (sgn * i) * sr, (sgn * i) * sc,
                                               vq).real
            del sr, sc, rf_, cf_, vq
        np.greater(step, 1e-3, out=hit)
        keep = np.flatnonzero(hit)
        if keep.size < n:
            sel, step, ux, uy = sel[keep], step[keep], ux[keep], uy[keep]
            hs = {i: x[keep] for i, x in hs.items()}
            n = keep.size
            if n == 0:
                return
        # Least-squares cubic in u = t / step, summed in the order i = -k..k.
        tmp = ws.f32("tmp", n)
        coef = []
        for mm in range(4):
            cm = ws.f32(f"coef{mm}", n)
            np.multiply(hs[-k], Pinv[mm, 0], out=cm)
            for i in range(-k + 1, k + 1):
                np.multiply(Pinv[mm, i + k], hs[i], out=tmp)
                cm += tmp
            coef.append(cm)
        a, b, c, d = coef
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            disc, sq, den = ws.f32("disc", n), ws.f32("sq", n), ws.f32("den", n)
            np.multiply(b, b, out=disc)
            np.multiply(3, a, out=tmp)
            tmp *= c
            disc -= tmp
            np.maximum(disc, 0, out=sq)
            np.sqrt(sq, out=sq)
            np.subtract(sq, b, out=den)
            scale = ws.f32("scale", n)
            np.abs(a, out=scale)
            for x in (b, c, d):
                np.abs(x, out=tmp)
                scale += tmp
            scale += _F32(_TINY)
            okf = ws.get("okf", bool, n)
            np.greater(disc, 0, out=okf)
            scale *= 1e-6
            np.greater(den, scale, out=hit[:n])
            okf &= hit[:n]
            um = ws.f32("um", n)
            um.fill(0)
            np.divide(c, den, out=um, where=okf)
            np.abs(um, out=tmp)
            np.less_equal(tmp, k, out=hit[:n])
            okf &= hit[:n]
        gi = sel + r0 * W                         # flat image index
        out_s.reshape(-1)[gi] = step
        okk = np.flatnonzero(okf)
        if okk.size == 0:
            return
        um = um[okk]
        a, b, c, d = a[okk], b[okk], c[okk], d[okk]
        st = step[okk]
        gi = gi[okk]
        out_off.reshape(-1)[gi] = um * st
        out_h.reshape(-1)[gi] = ((a * um + b) * um + c) * um + d
        out_c.reshape(-1)[gi] = -2 * sq[okk] / (st * st)
        od = out_d.reshape(-1, 2)
        od[gi, 0] = ux[okk]
        od[gi, 1] = uy[okk]
        out_v.reshape(-1)[gi] = True

    _run_bands(band, H, W, nw, workspaces=True)
    return Profiles(offset=out_off, height=out_h, curvature=out_c, step=out_s,
                    direction=out_d, valid=out_v)


def cubic_fit_weights(samples):
    """The least-squares weights of the profile fit: a (4, 2k+1) float32
    array P such that the cubic ``a u^3 + b u^2 + c u + d`` closest to the
    samples h(u), u = -k..k, has ``(a, b, c, d) = P @ h`` (the
    pseudo-inverse ``(X^T X)^-1 X^T``). Shared by :func:`extract_profiles`
    and the compositor's "Expressive Lines (Compositor)" group, which
    carries them as constants."""
    k = _desc._check_int(samples, "samples")
    if k < 2:
        raise ValueError(f"samples must be >= 2 (a cubic needs at least 4 samples); got {samples!r}")
    u = np.arange(-k, k + 1, dtype=np.float64)
    X = np.stack((u ** 3, u ** 2, u, np.ones_like(u)), axis=1)
    return np.linalg.solve(X.T @ X, X.T).astype(_F32)


def hysteresis(profiles: Profiles, low, high, *, min_length=0.0, band=1.0):
    """Which pixels belong to a line worth drawing: hysteresis on the profile
    height along each line, and a minimum line length (Canny 1986, applied
    to the implicit lines of 7.2).

    The pixels *on* a line are those with a valid profile, ``height > low``
    and a skeleton within ``band`` px (``|offset| <= band``): along every
    skeleton they form a connected band about two pixels wide. Each
    8-connected component of them is one line piece. A piece is kept when
    its height reaches ``high`` somewhere (a strong detail, followed along
    the line while it stays above ``low``) and when its length, the number
    of its pixels within half a pixel of the skeleton (about one per pixel
    of line), is at least ``min_length`` px. Every other valid pixel
    follows the piece of the pixel nearest to its skeleton point, so a
    brush's whole cross-section (pencil, airbrush) is kept or dropped with
    its line.

    Small, weak, isolated responses (specks of noise on a scanned surface,
    dots of texture) are dropped; long lines are kept whole even where they
    fade to ``low``. Returns (H, W) bool, True where the pixel's line is
    kept (always within ``profiles.valid``).
    """
    from .components import component_stats, label

    for name, v in (("low", low), ("high", high), ("min_length", min_length), ("band", band)):
        if not np.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be finite and >= 0; got {v!r}")
    valid = np.asarray(profiles.valid, bool)
    h = np.asarray(profiles.height, _F32)
    ao = np.abs(np.asarray(profiles.offset, _F32))
    on = valid & (h > _F32(low)) & (ao <= _F32(band))
    lab, n = label(on, connectivity=8)
    if n == 0:
        return np.zeros_like(valid)
    _, hmax = component_stats(lab, n, np.where(on, h, -np.inf))
    length = np.bincount(lab[on & (ao <= 0.5)], minlength=n + 1)
    good = (hmax >= high) & (length >= min_length)
    good[0] = False
    # every valid pixel follows the piece at its skeleton point (nearest pixel)
    H, W = valid.shape
    sc, sr = skeleton_points(profiles)
    ri = np.clip(np.rint(np.nan_to_num(sr)), 0, H - 1).astype(np.intp)
    ci = np.clip(np.rint(np.nan_to_num(sc)), 0, W - 1).astype(np.intp)
    at_skel = lab[ri, ci]
    own = np.where(at_skel > 0, at_skel, lab)
    return valid & good[own] & (h > _F32(low))


def smooth_skeleton(profiles: Profiles, *, radius=1, sigma=1.0, band=1.5, parallel=0.85,
                    gap=1.0):
    """Sub-pixel skeleton positions agreed between neighbouring pixels.

    Passes are point-sampled (one depth per pixel), so the skeleton a pixel
    finds follows the pixel staircase of the silhouette by up to half a
    pixel. Each pixel near a line (``|offset| <= band``) has a skeleton
    point; its neighbours within ``radius`` px that see the same line (a
    valid profile within ``band``, a direction within ``arccos(parallel)``
    of its own, and a skeleton line within ``gap`` px of its own) each give
    another estimate of where that line crosses the pixel's profile: their
    skeleton point projected on the pixel's direction. The new offset is
    the mean of these estimates, weighted by ``exp(-t^2 / (2 sigma^2))``
    with t the neighbour's distance along the line (the pixel itself has
    weight 1). A straight line's estimates agree, so it is unchanged; on a
    circle of radius rho the projection moves the skeleton by about
    ``sigma^2 / (2 rho)`` px inward. Returns new Profiles (only ``offset``
    differs).
    """
    H, W = profiles.offset.shape
    off = np.asarray(profiles.offset, _F32)
    v = np.asarray(profiles.valid, bool) & (np.abs(off) <= band)
    idx = np.flatnonzero(v)
    if radius < 1 or idx.size == 0:
        return profiles
    # sparse: only the pixels near a line are visited
    o = off.reshape(-1)[idx]
    tx = np.asarray(profiles.direction[..., 0], _F32).reshape(-1)[idx]
    ty = np.asarray(profiles.direction[..., 1], _F32).reshape(-1)[idx]
    rows = (idx // W).astype(np.intp)
    cols = (idx % W).astype(np.intp)
    sc = cols + o * tx                                # skeleton point (col, row)
    sr = rows - o * ty
    slot = np.full(H * W, -1, np.intp)                # pixel -> position in idx
    slot[idx] = np.arange(idx.size)
    num = o.copy()
    den = np.ones_like(o)
    inv2s2 = _F32(1.0 / (2.0 * sigma * sigma))
    R = int(radius)
    for dr in range(-R, R + 1):
        for dc in range(-R, R + 1):
            if dr == 0 and dc == 0:
                continue
            rr, cc = rows + dr, cols + dc
            inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
            j = np.full(idx.size, -1, np.intp)
            j[inside] = slot[rr[inside] * W + cc[inside]]
            m = np.flatnonzero(j >= 0)
            if m.size == 0:
                continue
            jm = j[m]
            ex = sc[jm] - cols[m]                     # neighbour's skeleton point - pixel
            ey = rows[m] - sr[jm]                     # (x right, y up)
            txm, tym = tx[m], ty[m]
            proj = ex * txm + ey * tym
            tan = ey * txm - ex * tym
            ok = (np.abs(txm * tx[jm] + tym * ty[jm]) >= parallel) & (np.abs(proj - o[m]) <= gap)
            w = np.where(ok, np.exp(-tan * tan * inv2s2), 0).astype(_F32)
            num[m] += w * proj
            den[m] += w
    new = off.copy()
    new.reshape(-1)[idx] = num / den
    return Profiles(offset=new, height=profiles.height, curvature=profiles.curvature,
                    step=profiles.step, direction=profiles.direction, valid=profiles.valid)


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


_BAND_PIXELS = 1 << 15      # pixels per band of rows: temporaries stay in cache


def _resolve_workers(workers):
    if workers is None:
        try:
            n = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            n = os.cpu_count() or 1
        return max(1, min(n, 8))
    workers = _desc._check_int(workers, "workers")
    if workers < 1:
        raise ValueError(f"workers must be >= 1; got {workers}")
    return workers


class _Workspace:
    """Scratch arrays reused from band to band (named, grown on demand):
    fresh large temporaries cost a page fault per 4 kB in NumPy, more than
    most of the arithmetic done on them."""

    def __init__(self):
        self._a = {}

    def get(self, name, dtype, n):
        a = self._a.get(name)
        if a is None or a.size < n or a.dtype != dtype:
            a = self._a[name] = np.empty(max(n, 1), dtype)
        return a[:n]

    def f32(self, name, n):
        return self.get(name, _F32, n)

    def c64(self, name, n):
        return self.get(name, np.complex64, n)


def _run_bands(fn, H, W, workers, workspaces=False):
    """Call ``fn((r0, r1))`` on bands of rows covering [0, H), about
    ``_BAND_PIXELS`` pixels each, on ``workers`` threads (NumPy releases the
    GIL in its loops); with ``workspaces``, ``fn((r0, r1), ws)`` with a
    :class:`_Workspace` of its thread. ``fn`` must write only its own rows:
    the result is then independent of the bands and the threads."""
    rows = max(1, -(-_BAND_PIXELS // max(W, 1)))
    bands = [(r, min(r + rows, H)) for r in range(0, H, rows)]
    nw = max(1, min(workers, len(bands)))
    if workspaces:
        free = queue.SimpleQueue()
        for _ in range(nw):
            free.put(_Workspace())

        def call(b):
            ws = free.get()
            try:
                fn(b, ws)
            finally:
                free.put(ws)
    else:
        call = fn
    if nw == 1:
        for b in bands:
            call(b)
        return
    with ThreadPoolExecutor(nw) as pool:
        for _ in pool.map(call, bands):
            pass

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


def _finish(g, conductance, iterations, step, valid, workers=None, method="multiscale"):
    if iterations > 0:
        if conductance is None:
            conductance = np.ones(g.shape[1:], _F32) if valid is None else valid.astype(_F32)
        if method == "multiscale":
            from . import multiscale
            pl = multiscale.plan(iterations * step / 0.25, shape=g.shape[1:])
            g = multiscale.diffuse(g, np.asarray(conductance, _F32), pl,
                                   workers=_resolve_workers(workers))
        else:
            _desc.diffuse(g, np.asarray(conductance, _F32), iterations, step=step,
                          workers=_resolve_workers(workers))
    h = np.sqrt(g[0] * g[0] + g[1] * g[1])
    theta = _unit_planes(g[0], g[1], valid, n=h)
    if valid is not None:
        h *= valid
    return h.astype(_F32, copy=False), theta


def _unit_planes(vx, vy, valid=None, n=None):
    """(H, W, 2) float32 unit vectors of the components ``vx``, ``vy``; zero
    where the norm ``n`` (computed if not given) is not finite or <= _TINY,
    or where ``valid`` is False."""
    vx = np.asarray(vx, _F32)
    vy = np.asarray(vy, _F32)
    with np.errstate(invalid="ignore", over="ignore"):
        if n is None:
            n = np.sqrt(vx * vx + vy * vy)
        ok = np.isfinite(n) & (n > _TINY)
    if valid is not None:
        ok &= valid
    out = np.zeros(vx.shape + (2,), _F32)
    np.divide(vx, n, out=out[..., 0], where=ok)
    np.divide(vy, n, out=out[..., 1], where=ok)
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
