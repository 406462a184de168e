"""Implicit brushes (thesis chapter 8; Vergne et al., Eurographics 2011).

A line image is the convolution of a per-pixel weight with a per-pixel brush,
both driven by the pixel's profile (:class:`lines.Profiles`), eq. 8.1:

    I(y) = sum_x w_p(x) b_p(y - x)        over RGBA (premultiplied),

    w_p(x) = lambda_p exp(-d_s^2 / (2 sigma_p^2))          (8.2)
    b_p(u) = f_p(T_p(u))                                    (8.3)

with d_s = |offset| the distance to the skeleton, T_p a similarity (rotation
that aligns the footprint's u axis with the skeleton, i.e. perpendicular to
the profile direction, and a scale), f_p the footprint times its colour.
The sum is done as the thesis's GPU does it (one quad per pixel, additive
blending), here as a loop over the footprint's integer offsets o = y - x,
each vectorised over the pixels with a non-zero weight; then
:func:`tone_map` brings RGBA into [0, 1]. All images are float32, row 0 at
the top, vectors (x right, y up).

Coherent noise (8.1, [BCGF10]): :func:`value_noise` is a multi-scale value
noise evaluated at *anchor* coordinates, not at image coordinates. The caller
passes an anchor map (H, W, D), e.g. the object-space position of the
surface seen by each pixel (or depth-scaled coordinates); interruptions
(lambda * eta) read it at each pixel's *skeleton point*, the paper effect
(I * eta) at the output pixel. The noise therefore moves with the surface and
its lines instead of staying glued to the screen (the "shower-door" effect).
Without an anchor map the skeleton point's image position is used: the
noise then follows the lines' positions in the frame, but not the surface.

Memory: the accumulator is 4 float32 planes (33 MB at 1920x1080) plus
per-active-pixel buffers (a few floats per pixel whose weight is not zero).
"""

from __future__ import annotations

import numpy as np

from .lines import Profiles

__all__ = [
    "MODES",
    "FOOTPRINTS",
    "weights",
    "value_noise",
    "splat",
    "tone_map",
    "render",
    "composite",
]

MODES = ("ink", "pencil", "airbrush", "custom")
FOOTPRINTS = ("disk", "square")

_F32 = np.float32
_W_MIN = 1e-3       # weights below this are not splatted


# ---------------------------------------------------------------------------
# weight (8.2)


def weights(profiles: Profiles, mode="ink", *, lam=None, sigma=None,
            ink_width=1.0, height_scale=1.0, sigma_scale=1.0, pencil_sigma=1.0,
            sigma_max=8.0, min_height=0.0, min_curvature=1e-4):
    """Per-pixel weight w_p in [0, 1] (eq. 8.2), (H, W) float32.

    mode
        'ink'      lambda = 1, sigma -> eps: the limit of the Gaussian is
                   binary; implemented as ``w = [|d_s| <= ink_width / 2]``
                   (pixels whose skeleton point lies within half a pixel for
                   the default width 1), so lines are binary and thin.
        'pencil'   lambda = clip(height / height_scale, 0, 1),
                   sigma = ``pencil_sigma``: lines fade with the detail.
        'airbrush' lambda = 1, sigma = sigma_scale / sqrt(|p''|) clipped to
                   [0.5, sigma_max]: the thesis's "sigma from the profile
                   curvature", read so that lines spread around smooth (low
                   curvature) details as fig. 8.2c shows; a parabola of
                   curvature p'' falls by a given amount over a width
                   proportional to 1/sqrt(|p''|).
        'custom'   ``lam`` and ``sigma``: scalars, (H, W) arrays, or
                   callables of the profiles returning either.
    Nearly flat profiles are skipped (w = 0): |p''| < min_curvature or
    height <= min_height, as are invalid pixels.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}; got {mode!r}")
    valid = profiles.valid & (np.abs(profiles.curvature) >= min_curvature)
    valid &= profiles.height > min_height
    ds = np.abs(profiles.offset)
    if mode == "ink":
        w = (ds <= _F32(0.5 * ink_width)).astype(_F32)
    else:
        if mode == "pencil":
            if height_scale <= 0:
                raise ValueError(f"height_scale must be > 0; got {height_scale!r}")
            lam_ = np.clip(profiles.height / _F32(height_scale), 0, 1)
            sig = _F32(pencil_sigma)
        elif mode == "airbrush":
            lam_ = _F32(1)
            with np.errstate(divide="ignore"):
                sig = _F32(sigma_scale) / np.sqrt(np.abs(profiles.curvature))
            sig = np.clip(np.where(np.isfinite(sig), sig, sigma_max), 0.5, sigma_max)
        else:
            if lam is None or sigma is None:
                raise ValueError("mode 'custom' needs lam and sigma")
            lam_ = lam(profiles) if callable(lam) else lam
            sig = sigma(profiles) if callable(sigma) else sigma
            lam_ = np.clip(np.asarray(lam_, _F32), 0, 1)
            sig = np.asarray(sig, _F32)
            if np.any(~np.isfinite(sig)) or np.any(sig <= 0):
                raise ValueError("custom sigma must be finite and > 0")
        w = lam_ * np.exp(-(ds * ds) / (2 * np.square(sig)))
    w = np.where(valid, w, 0).astype(_F32)
    return np.nan_to_num(w, nan=0.0, posinf=0.0, neginf=0.0)


# ---------------------------------------------------------------------------
# coherent noise


def value_noise(coords, *, scale=8.0, octaves=3, seed=0):
    """Multi-scale (fractal) value noise in [0, 1] at ``coords`` (..., D),
    D = 1..3 arbitrary units (e.g. object-space position): hashed lattice
    values, smoothstep multilinear interpolation, octaves of period
    ``scale / 2^o`` and amplitude ``2^-o``, normalised by the amplitude sum.
    A pure function of the coordinates: the same surface point gets the same
    value in every frame. Non-finite coordinates give 0.5."""
    x = np.asarray(coords, np.float64)
    if x.ndim == 0 or x.shape[-1] not in (1, 2, 3):
        raise ValueError(f"coords must have shape (..., D), D in 1..3; got {x.shape}")
    if scale <= 0:
        raise ValueError(f"scale must be > 0; got {scale!r}")
    bad = ~np.all(np.isfinite(x), axis=-1)
    x = np.where(bad[..., None], 0, x)
    D = x.shape[-1]
    total = np.zeros(x.shape[:-1], np.float64)
    amp_sum = 0.0
    for o in range(int(octaves)):
        f = (2.0 ** o) / scale
        p = x * f + 17.0 * o
        i0 = np.floor(p)
        t = p - i0
        t = t * t * (3 - 2 * t)
        i0 = i0.astype(np.int64)
        acc = np.zeros(x.shape[:-1], np.float64)
        for corner in range(1 << D):
            wgt = np.ones(x.shape[:-1], np.float64)
            idx = []
            for a in range(D):
                bit = (corner >> a) & 1
                wgt *= t[..., a] if bit else 1 - t[..., a]
                idx.append(i0[..., a] + bit)
            acc += wgt * _hash(idx, seed + 1013 * o)
        amp = 0.5 ** o
        total += amp * acc
        amp_sum += amp
    out = (total / max(amp_sum, 1e-12)).astype(_F32)
    out[bad] = 0.5
    return out


def _hash(idx, seed):
    h = np.uint64(seed * 0x9E3779B1 + 0x85EBCA6B) * np.ones(idx[0].shape, np.uint64)
    primes = (0x8DA6B343, 0xD8163841, 0xCB1AB31F)
    with np.errstate(over="ignore"):
        for a, i in enumerate(idx):
            h ^= i.astype(np.uint64) * np.uint64(primes[a])
            h *= np.uint64(0x2545F4914F6CDD1D)
            h ^= h >> np.uint64(29)
    return (h >> np.uint64(40)).astype(np.float64) / float(1 << 24)


# ---------------------------------------------------------------------------
# brush and splatting (8.1, 8.3)


def splat(weight, color, direction, scale, footprint="disk"):
    """Unnormalised RGBA image ``I(y) = sum_x w(x) b(y - x)`` (eq. 8.1).

    weight : (H, W) float, w_p (0 where nothing is drawn).
    color : (3,) or (H, W, 3) float, the footprint colour of each pixel.
    direction : (H, W, 2) unit profile direction (x right, y up); the
        footprint's u axis is the skeleton tangent ``(-theta_y, theta_x)``,
        its v axis theta.
    scale : float or (H, W) float > 0, the footprint's size in pixels (its
        parametric square [-1/2, 1/2]^2 maps to scale x scale pixels).
    footprint : 'disk', 'square', an (h, w) array in [0, 1] (row 0 = top of
        the footprint, v up; bilinear, 0 outside), or a callable
        ``f(u, v) -> [0, 1]`` vectorised over arrays, u, v in [-1/2, 1/2].

    The brush is point-sampled at pixel centres: T_p^-1 maps the integer
    offset o = y - x (x right, y up) to ``(o . tangent, o . theta) / scale``.
    Loop over the offsets within the footprint's circumscribed circle.
    Returns (H, W, 4) float32, premultiplied RGB and alpha, unbounded.
    """
    w = np.asarray(weight, _F32)
    if w.ndim != 2:
        raise ValueError(f"weight must have shape (H, W); got {w.shape}")
    H, W = w.shape
    th = np.asarray(direction, _F32)
    if th.shape != (H, W, 2):
        raise ValueError(f"direction must have shape {(H, W, 2)}; got {th.shape}")
    col = np.asarray(color, _F32)
    if col.shape not in ((3,), (H, W, 3)):
        raise ValueError(f"color must have shape (3,) or {(H, W, 3)}; got {col.shape}")
    s = np.broadcast_to(np.asarray(scale, _F32), (H, W))
    f = _footprint_fn(footprint)
    w = np.where(np.isfinite(w), w, 0)
    act = (w > _W_MIN) & np.isfinite(s) & (s > 0) & np.all(np.isfinite(th), axis=2)
    out = np.zeros((H * W, 4), _F32)
    if not act.any():
        return out.reshape(H, W, 4)
    smax = float(s[act].max())
    if smax > max(H, W):
        raise ValueError(
            f"footprint of {smax:g} px is larger than the {H}x{W} image; lower scale or size")
    r, c = np.nonzero(act)
    wa = w[act]
    sa = s[act]
    tx, ty = th[act, 0], th[act, 1]         # v axis; u axis = (-ty, tx)
    rgb = col[act] if col.ndim == 3 else np.broadcast_to(col, (wa.size, 3))
    vals = np.concatenate((rgb * wa[:, None], wa[:, None]), axis=1).astype(_F32)
    R = int(np.ceil(smax * np.sqrt(0.5) + 0.5))
    for dr in range(-R, R + 1):
        rr = r + dr
        okr = (rr >= 0) & (rr < H)
        for dc in range(-R, R + 1):
            if dr * dr + dc * dc > (R + 0.5) ** 2:
                continue
            ox, oy = _F32(dc), _F32(-dr)
            u = (ox * -ty + oy * tx) / sa
            v = (ox * tx + oy * ty) / sa
            fv = f(u, v)
            cc = c + dc
            ok = okr & (cc >= 0) & (cc < W) & (fv > 0)
            if not ok.any():
                continue
            # Targets are distinct for one offset, so += by fancy index is exact.
            out[rr[ok] * W + cc[ok]] += vals[ok] * fv[ok, None]
    return out.reshape(H, W, 4)


def tone_map(image, exposure=1.0):
    """Homogeneous tone mapping of RGBA into [0, 1]^4 (thesis 8.1, after
    [Sch94b]): every channel of a pixel is divided by the same factor,
    ``I' = E I / max(1, E max_c I_c)`` with E = ``exposure``. Pixels already in
    [0, 1] are unchanged (E = 1), overlapping strokes saturate instead of
    clipping per channel, and the ratios between channels (hue, and colour
    to alpha) are kept. Negative values are clipped to 0 first."""
    I = np.maximum(np.asarray(image, _F32), 0) * _F32(exposure)
    if I.ndim != 3 or I.shape[2] != 4:
        raise ValueError(f"image must have shape (H, W, 4); got {I.shape}")
    m = np.maximum(I.max(axis=2, keepdims=True), 1)
    return (I / m).astype(_F32)


def render(profiles: Profiles, mode="ink", *, footprint="disk", size=3.0,
           scale_with_height=None, color=(0.0, 0.0, 0.0), color_image=None,
           ramp=None, ramp_range=None, anchor=None, paper=0.0,
           interruptions=0.0, noise_scale=8.0, octaves=3, seed=0, exposure=1.0,
           **weight_args):
    """One line layer: weight, brush, splat, tone map (chapter 8).

    mode, weight_args : see :func:`weights`.
    footprint, size : see :func:`splat`; ``size`` in pixels.
    scale_with_height : None, or a reference height h0: T_p scales the
        footprint by ``clip(height / h0, 0, 1)`` (fig. 8.3b).
    colour (first that is given) : ``ramp`` ((N, 3) colours over the profile
        height, from ``ramp_range = (lo, hi)``, default the valid heights'
        min and max); ``color_image`` ((H, W, 3) render, read bilinearly at
        the skeleton point, fig. 8.3c); else the fixed ``color``.
    anchor : (H, W, D) noise coordinates (see the module docstring).
    paper, interruptions : amounts in [0, 1] of the noise eta:
        ``eta = 1 - amount + amount * value_noise(...)``;
        interruptions: lambda * eta at the skeleton point's anchor; paper:
        I * eta at the output pixel's anchor (1 where it is not finite).
    Returns (H, W, 4) float32 premultiplied RGBA in [0, 1].
    """
    H, W = profiles.offset.shape
    for name, amt in (("paper", paper), ("interruptions", interruptions)):
        if not (0 <= amt <= 1):
            raise ValueError(f"{name} must be in [0, 1]; got {amt!r}")
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    w = weights(profiles, mode, **weight_args)
    valid = profiles.valid & (w > 0)
    sc, sr = _skeleton(profiles)
    if anchor is not None:
        A = np.asarray(anchor, np.float64)
        if A.ndim != 3 or A.shape[:2] != (H, W) or A.shape[2] not in (1, 2, 3):
            raise ValueError(f"anchor must have shape ({H}, {W}, D), D in 1..3; got {A.shape}")
    if interruptions > 0:
        if anchor is None:
            coords = np.stack((sc, -sr), axis=-1)
        else:
            coords = _nearest(A, sr, sc)
        eta = value_noise(coords, scale=noise_scale, octaves=octaves, seed=seed)
        w = w * (1 - interruptions + interruptions * eta)
    # colour
    if ramp is not None:
        rp = np.asarray(ramp, _F32)
        if rp.ndim != 2 or rp.shape[1] != 3 or rp.shape[0] < 1:
            raise ValueError(f"ramp must have shape (N, 3); got {rp.shape}")
        hv = profiles.height
        if ramp_range is None:
            lo, hi = (float(hv[valid].min()), float(hv[valid].max())) if valid.any() else (0.0, 1.0)
        else:
            lo, hi = map(float, ramp_range)
        t = np.clip((hv - lo) / max(hi - lo, 1e-12), 0, 1) * (rp.shape[0] - 1)
        i0 = np.minimum(np.floor(t).astype(int), rp.shape[0] - 1)
        i1 = np.minimum(i0 + 1, rp.shape[0] - 1)
        ft = (t - i0)[..., None].astype(_F32)
        col = rp[i0] * (1 - ft) + rp[i1] * ft
    elif color_image is not None:
        ci = np.asarray(color_image, _F32)
        if ci.shape[:2] != (H, W) or ci.ndim != 3 or ci.shape[2] < 3:
            raise ValueError(f"color_image must have shape ({H}, {W}, 3); got {ci.shape}")
        from .lines import _bilinear
        col = np.stack([_bilinear(np.pad(np.nan_to_num(ci[..., ch]), 1, mode="edge"),
                                  np.nan_to_num(sr), np.nan_to_num(sc)) for ch in range(3)], -1)
    else:
        col = np.asarray(color, _F32)
        if col.shape != (3,):
            raise ValueError(f"color must be an RGB triple; got shape {col.shape}")
    scale = _F32(size)
    if scale_with_height is not None:
        if scale_with_height <= 0:
            raise ValueError(f"scale_with_height must be > 0; got {scale_with_height!r}")
        scale = _F32(size) * np.clip(profiles.height / _F32(scale_with_height), 0, 1)
    I = splat(w, col, profiles.direction, scale, footprint)
    if paper > 0:
        if anchor is None:
            rows, cols = np.mgrid[0:H, 0:W]
            coords = np.stack((cols, -rows), axis=-1).astype(np.float64)
            eta = value_noise(coords, scale=noise_scale, octaves=octaves, seed=seed + 7)
        else:
            eta = value_noise(A, scale=noise_scale, octaves=octaves, seed=seed + 7)
            eta[~np.all(np.isfinite(A), axis=2)] = 1
        I *= (1 - paper + paper * eta)[..., None]
    return tone_map(I, exposure)


def composite(layers, background=(1.0, 1.0, 1.0)):
    """Over-composite premultiplied RGBA layers (H, W, 4) in order, the first
    at the bottom, onto ``background`` (an RGB triple, or an (H, W, 3) / (H,
    W, 4) image, opaque). Returns (H, W, 3) float32:
    ``out = layer_rgb + (1 - layer_alpha) * out``."""
    layers = [np.asarray(l, _F32) for l in layers]
    if not layers:
        raise ValueError("composite needs at least one layer")
    H, W = layers[0].shape[:2]
    for l in layers:
        if l.shape != (H, W, 4):
            raise ValueError(f"every layer must have shape {(H, W, 4)}; got {l.shape}")
    bg = np.asarray(background, _F32)
    if bg.shape == (3,):
        out = np.broadcast_to(bg, (H, W, 3)).copy()
    elif bg.ndim == 3 and bg.shape[:2] == (H, W) and bg.shape[2] in (3, 4):
        out = bg[..., :3].copy()
    else:
        raise ValueError(f"background must be RGB or ({H}, {W}, 3|4); got {bg.shape}")
    for l in layers:
        out = l[..., :3] + (1 - l[..., 3:4]) * out
    return out.astype(_F32)


# ---------------------------------------------------------------------------
# helpers


def _skeleton(p):
    H, W = p.offset.shape
    rows, cols = np.mgrid[0:H, 0:W].astype(_F32)
    sc = cols + p.offset * p.direction[..., 0]
    sr = rows - p.offset * p.direction[..., 1]
    return sc, sr


def _nearest(A, sr, sc):
    H, W = A.shape[:2]
    ri = np.clip(np.rint(np.nan_to_num(sr)), 0, H - 1).astype(int)
    ci = np.clip(np.rint(np.nan_to_num(sc)), 0, W - 1).astype(int)
    return A[ri, ci]


def _footprint_fn(fp):
    if callable(fp):
        def f(u, v):
            return np.clip(np.nan_to_num(np.asarray(fp(u, v), _F32)), 0, 1)
        return f
    if isinstance(fp, str):
        if fp == "disk":
            return lambda u, v: ((u * u + v * v) <= 0.25).astype(_F32)
        if fp == "square":
            return lambda u, v: ((np.abs(u) <= 0.5) & (np.abs(v) <= 0.5)).astype(_F32)
        raise ValueError(f"footprint must be one of {FOOTPRINTS}, an array or a callable; got {fp!r}")
    img = np.asarray(fp, _F32)
    if img.ndim != 2 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"a footprint image must have shape (h, w); got {img.shape}")
    if not np.all(np.isfinite(img)):
        raise ValueError("footprint image must be finite")
    img = np.clip(img, 0, 1)
    fh, fw = img.shape
    pad = np.pad(img, 1, mode="edge")

    def f(u, v):
        from .lines import _bilinear
        inside = (np.abs(u) <= 0.5) & (np.abs(v) <= 0.5)
        cols = (u + 0.5) * fw - 0.5
        rows = (0.5 - v) * fh - 0.5
        return np.where(inside, _bilinear(pad, rows, cols), 0).astype(_F32)
    return f
