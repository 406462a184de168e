"""Implicit brushes (thesis chapter 8; Vergne et al., Eurographics 2011).

A line image is the convolution of a per-pixel weight with a per-pixel brush,
both driven by the pixel's profile (:class:`lines.Profiles`), eq. 8.1:

    I(y) = sum_x w_p(x) b_p(y - x)        over RGBA (premultiplied),

    w_p(x) = lambda_p exp(-d_s^2 / (2 sigma_p^2))          (8.2)
    b_p(u) = f_p(T_p(u))                                    (8.3)

with d_s = |offset| the distance to the skeleton, T_p a similarity (rotation
that aligns the footprint's u axis with the skeleton, i.e. perpendicular to
the profile direction, and a scale), f_p the footprint times its colour.
Footprints (:data:`FOOTPRINTS`): 'disk', 'square', and the procedural disks
'soft' (smooth falloff) and 'rough' (noisy edge) of
:func:`procedural_footprint`, or any image or callable.
The sum is done as the thesis's GPU does it (one quad per pixel, additive
blending), here as a loop over the footprint's integer offsets o = y - x,
each vectorised over the pixels with a non-zero weight; then
:func:`tone_map` brings RGBA into [0, 1]. All images are float32, row 0 at
the top, vectors (x right, y up).

Coherent noise (8.1, [BCGF10]): :func:`value_noise` is a multi-scale value
noise evaluated at *anchor* coordinates, not at image coordinates. The caller
passes an anchor map (H, W, D), e.g. the object-space position of the
surface seen by each pixel (or depth-scaled coordinates). Everything that
belongs to a line reads it at each pixel's *skeleton point*: interruptions
(lambda * eta), colour jitter (hue and value of f_p) and wobble (a
displacement along the profile direction and a rotation of T_p), so all the
pixels of a line's cross-section get the same value; the paper effect
(I * eta) reads it at the output pixel. The noise therefore moves with the
surface and its lines instead of staying glued to the screen (the
"shower-door" effect). Without an anchor map the skeleton point's image
position is used: the noise then follows the lines' positions in the frame,
but not the surface. Every noise is a pure function of the coordinates and
``seed``, and every amount at 0 leaves the image unchanged, bit for bit.

Anti-aliasing (default, 'disk' footprint): coverage is analytic, the
distance of each output pixel to the brush through a 2 px tent filter
(:func:`band_coverage`); ink brushes sit on the sub-pixel skeleton point and
are combined by maximum (see :func:`render`).

Speed (``benchmarks/lines_core.py``): only the pixels whose weight is over
1e-3 are visited. Each footprint offset splats, with one scatter per
accumulated plane into a padded accumulator (no bounds tests), only the
pixels whose footprint can reach it (pixels sorted by reach, so these are a
prefix). Anti-aliased disks evaluate their coverage at every (pixel, offset)
pair they reach: a 1080p ink layer with a 10 px disk renders in 70-120 ms;
the point-sampled 'disk' (``antialias=False``) is not evaluated at all
except on its rim. With one
colour only alpha is accumulated and RGB = colour * alpha (within a float32
rounding of the per-pixel sum); noise, paper and tone mapping touch only
the pixels that were drawn. Single-threaded.
A 1920x1080 ink or pencil layer with a 10-pixel disk takes 50-200 ms on
one core of a shared 2-core machine (it was 0.3-2.6 s), most of it in the
scatters; colour jitter and wobble add a few noise evaluations per active
pixel, and wobble (or a footprint other than the disk) evaluates the
footprint at every (pixel, offset) pair it can reach.

Memory: one padded float32 accumulator plane per channel (1 with a fixed
colour, 4 otherwise: 9 or 36 MB at 1920x1080 with a 10-pixel footprint),
the (H, W) weights and the (H, W, 4) output, plus a few tens of floats per
active pixel: :func:`render` peaks at about 50 MB for an ink layer and
105 MB with ``color_image`` at 1920x1080 (tracemalloc; it was 160-220 MB).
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
    "procedural_footprint",
    "ProceduralFootprint",
    "tone_map",
    "render",
    "composite",
    "band_coverage",
    "profile_ink",
    "profile_gathered",
    "GATHER_TAPS",
]

#: Quadrature points across a brush in :func:`profile_gathered`.
GATHER_TAPS = 9

MODES = ("ink", "pencil", "airbrush", "custom")
FOOTPRINTS = ("disk", "square", "soft", "rough")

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
    height <= min_height, as are invalid pixels. The formula is evaluated on
    the remaining pixels only.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}; got {mode!r}")
    valid = profiles.valid & (np.abs(profiles.curvature) >= min_curvature)
    valid &= profiles.height > min_height
    idx = np.flatnonzero(valid)
    shape = profiles.offset.shape

    def sub(a):
        """``a`` (scalar or broadcastable to the image) at the valid pixels."""
        a = np.asarray(a)
        if a.ndim == 0:
            return a
        return np.broadcast_to(a, shape).reshape(-1)[idx]

    ds = np.abs(sub(profiles.offset))
    if mode == "ink":
        wv = (ds <= _F32(0.5 * ink_width)).astype(_F32)
    else:
        if mode == "pencil":
            if height_scale <= 0:
                raise ValueError(f"height_scale must be > 0; got {height_scale!r}")
            lam_ = np.clip(sub(profiles.height) / _F32(height_scale), 0, 1)
            sig = _F32(pencil_sigma)
        elif mode == "airbrush":
            lam_ = _F32(1)
            with np.errstate(divide="ignore"):
                sig = _F32(sigma_scale) / np.sqrt(np.abs(sub(profiles.curvature)))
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
            lam_, sig = sub(lam_), sub(sig)
        with np.errstate(invalid="ignore", over="ignore"):
            wv = lam_ * np.exp(-(ds * ds) / (2 * np.square(sig)))
    w = np.zeros(shape, _F32)
    w.reshape(-1)[idx] = np.nan_to_num(np.asarray(wv, _F32), nan=0.0, posinf=0.0, neginf=0.0)
    return w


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


def splat(weight, color, direction, scale, footprint="disk", *, displacement=None,
          rotation=None):
    """Unnormalised RGBA image ``I(y) = sum_x w(x) b(y - x)`` (eq. 8.1).

    weight : (H, W) float, w_p (0 where nothing is drawn).
    color : (3,) or (H, W, 3) float, the footprint colour of each pixel.
    direction : (H, W, 2) unit profile direction (x right, y up); the
        footprint's u axis is the skeleton tangent ``(-theta_y, theta_x)``,
        its v axis theta.
    scale : float or (H, W) float > 0, the footprint's size in pixels (its
        parametric square [-1/2, 1/2]^2 maps to scale x scale pixels).
    footprint : a name of :data:`FOOTPRINTS` ('disk', 'square', 'soft',
        'rough'), an (h, w) array in [0, 1] (row 0 = top of the footprint,
        v up; bilinear, 0 outside), or a callable ``f(u, v) -> [0, 1]``
        vectorised over arrays, u, v in [-1/2, 1/2] (see
        :func:`procedural_footprint`).
    displacement : optional (H, W, 2) float, pixels (x right, y up): the
        brush of pixel x is centred at ``x + displacement`` (wobble, 8.1).
    rotation : optional (H, W) float, radians counter-clockwise: the
        footprint's axes are turned by it (wobble of T_p's rotation).

    The brush is point-sampled at pixel centres: T_p^-1 maps the integer
    offset o = y - x (x right, y up) to ``(o . tangent, o . theta) / scale``.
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
    fp = _footprint(footprint)
    disp = rot = None
    if displacement is not None:
        disp = np.asarray(displacement, _F32)
        if disp.shape != (H, W, 2):
            raise ValueError(f"displacement must have shape {(H, W, 2)}; got {disp.shape}")
    if rotation is not None:
        rot = np.asarray(rotation, _F32)
        if rot.shape != (H, W):
            raise ValueError(f"rotation must have shape {(H, W)}; got {rot.shape}")
    with np.errstate(invalid="ignore"):
        act = (w > _W_MIN) & np.isfinite(s) & (s > 0) & np.all(np.isfinite(th), axis=2)
        if disp is not None:
            act &= np.all(np.isfinite(disp), axis=2)
        if rot is not None:
            act &= np.isfinite(rot)
    idx = np.flatnonzero(act)
    thf = th.reshape(-1, 2)
    rgb = col.reshape(-1, 3)[idx] if col.ndim == 3 else col
    planes = _accumulate(H, W, idx, w.reshape(-1)[idx], rgb, thf[idx, 0], thf[idx, 1],
                         s.reshape(-1)[idx], fp,
                         None if disp is None else disp.reshape(-1, 2)[idx],
                         None if rot is None else rot.reshape(-1)[idx])
    return _rgba(planes, rgb if col.ndim == 1 else None)


def procedural_footprint(falloff=0.5, roughness=0.0, seed=0):
    """A procedural disk footprint ``f(u, v)`` (thesis 8.3: "texture or
    procedural disk"), usable as ``footprint=``.

    falloff : in [0, 1], the width of the soft rim as a fraction of the
        radius: f = 1 inside ``(1 - falloff) R``, smoothstep down to 0 at R
        (0: a hard disk, 1: a smooth bump).
    roughness : in [0, 1), noisy edge: the radius is ``R(phi) = 0.5 (1 -
        roughness eta(phi))`` with eta a periodic value noise of the angle in
        brush space (about 12 bumps around), deterministic given ``seed``.
        The noise turns and scales with the brush (it is anchored to T_p);
        with ``wobble_rotation`` in :func:`render` every brush shows a
        different part of its edge.
    """
    return ProceduralFootprint(falloff, roughness, seed)


class ProceduralFootprint:
    """See :func:`procedural_footprint`. ``support`` = 0.5: f = 0 outside the
    inscribed disk (splat evaluates it only where it can be non-zero)."""

    support = 0.5
    _TABLE = 256

    def __init__(self, falloff=0.5, roughness=0.0, seed=0):
        for name, v, hi in (("falloff", falloff, 1.0), ("roughness", roughness, 1.0)):
            v = float(v)
            if not (0 <= v <= hi) or (name == "roughness" and v >= 1):
                raise ValueError(f"{name} must be in [0, 1{']' if name == 'falloff' else ')'}; got {v!r}")
        self.falloff = float(falloff)
        self.roughness = float(roughness)
        self.seed = int(seed)
        if self.roughness > 0:
            a = np.arange(self._TABLE + 1) * (2 * np.pi / self._TABLE)
            eta = value_noise(np.stack((np.cos(a), np.sin(a)), -1) * 2.0, scale=1.0, octaves=2,
                              seed=self.seed).astype(np.float64)
            eta = (eta - eta.min()) / max(eta.max() - eta.min(), 1e-12)
            eta[-1] = eta[0]
            self._radius = (0.5 * (1 - self.roughness * eta)).astype(_F32)
        else:
            self._radius = None

    def __repr__(self):
        return (f"procedural_footprint(falloff={self.falloff}, roughness={self.roughness}, "
                f"seed={self.seed})")

    def __call__(self, u, v):
        u = np.asarray(u, _F32)
        v = np.asarray(v, _F32)
        r = np.sqrt(u * u + v * v)
        if self._radius is None:
            R = _F32(0.5)
        else:
            t = (np.arctan2(v, u) + _F32(np.pi)) * _F32(self._TABLE / (2 * np.pi))
            i0 = np.clip(np.floor(t), 0, self._TABLE - 1).astype(np.intp)
            ft = np.clip(t - i0, 0, 1)
            R = self._radius[i0] + ft * (self._radius[i0 + 1] - self._radius[i0])
        if self.falloff == 0:
            return (r <= R).astype(_F32)
        x = np.clip((R - r) / (_F32(self.falloff) * R), 0, 1)
        return (x * x * (3 - 2 * x)).astype(_F32)


def tone_map(image, exposure=1.0):
    """Homogeneous tone mapping of RGBA into [0, 1]^4 (thesis 8.1, after
    [Sch94b]): every channel of a pixel is divided by the same factor,
    ``I' = E I / max(1, E max_c I_c)`` with E = ``exposure``. Pixels already in
    [0, 1] are unchanged (E = 1), overlapping strokes saturate instead of
    clipping per channel, and the ratios between channels (hue, and colour
    to alpha) are kept. Negative values are clipped to 0 first."""
    I = np.asarray(image, _F32)
    if I.ndim != 3 or I.shape[2] != 4:
        raise ValueError(f"image must have shape (H, W, 4); got {np.shape(image)}")
    I = np.maximum(I, 0)
    if exposure != 1:
        I *= _F32(exposure)
    _tone_map_inplace(I)
    return I


def _tone_map_inplace(I):
    """Divide, in place, the pixels of I (H, W, 4) whose largest channel is
    over 1 by it (the others would be divided by 1)."""
    m = np.maximum(np.maximum(I[..., 0], I[..., 1]), np.maximum(I[..., 2], I[..., 3]))
    flat = I.reshape(-1, 4)
    over = np.flatnonzero(m.reshape(-1) > 1)
    if over.size:
        flat[over] /= m.reshape(-1)[over, None]
    return I


def render(profiles: Profiles, mode="ink", *, footprint="disk", size=3.0,
           scale_with_height=None, color=(0.0, 0.0, 0.0), color_image=None,
           ramp=None, ramp_range=None, anchor=None, paper=0.0,
           interruptions=0.0, noise_scale=8.0, octaves=3, seed=0, exposure=1.0,
           color_jitter=0.0, wobble=0.0, wobble_rotation=0.0, antialias=True,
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
    color_jitter : amount in [0, 1] of colour variation on f_p, read at the
        skeleton point's anchor (two noises, seeds ``seed + 11`` and ``+ 13``):
        the hue turns about the grey axis by up to ``+-90 deg * amount`` and
        the value moves toward white or black by up to ``0.5 * amount`` (a
        black line gets lighter, never darker). Alpha is unchanged.
    wobble : amount >= 0 in pixels: the brush of each pixel moves along the
        profile direction by ``wobble * (2 eta - 1)`` (eta at the skeleton
        point's anchor, seed ``seed + 17``), so the line wanders by at most
        ``wobble`` pixels and all the pixels of a cross-section move together.
    wobble_rotation : amount >= 0 in radians: the footprint turns by
        ``wobble_rotation * (2 eta - 1)`` (seed ``seed + 19``); visible with
        non-round footprints ('square', 'rough', images).
    The noises use ``noise_scale`` and ``octaves``; every amount at 0 gives
    exactly the image without it.
    antialias : True (:data:`FILTER_WIDTH`, 2 px), a filter width in px, or
        False / 0. With the 'disk' footprint, coverage is then analytic
        instead of point-sampled: each output pixel gets
        :func:`band_coverage` of its distance to the brush (a tent pixel
        filter that wide). Ink brushes are then centred on the pixel's *skeleton point*
        (pixel + offset * direction, the sub-pixel line position the profile
        fit found) as capsules along the skeleton tangent, and combined by
        maximum: alpha is the coverage of the union of the brushes (ink's
        binary sum, tone mapped, is that union), so ink is crisp, of width
        ``size``, without staircases, and fades in opacity below one pixel.
        Pencil and airbrush keep eq. 8.1 as it is (brushes at the pixels,
        summed, Gaussian weights), with anti-aliased disks. A round brush
        does not turn, so ``wobble_rotation`` leaves it unchanged. False, or
        any other footprint: point-sampled brushes at the pixels (the
        previous behaviour).
    Returns (H, W, 4) float32 premultiplied RGBA in [0, 1].
    """
    H, W = profiles.offset.shape
    for name, amt in (("paper", paper), ("interruptions", interruptions),
                      ("color_jitter", color_jitter)):
        if not (0 <= amt <= 1):
            raise ValueError(f"{name} must be in [0, 1]; got {amt!r}")
    if not isinstance(antialias, bool) and not (np.isfinite(antialias) and 0 <= antialias <= 8):
        raise ValueError(f"antialias must be True, False or a filter width in [0, 8] px; "
                         f"got {antialias!r}")
    for name, amt in (("wobble", wobble), ("wobble_rotation", wobble_rotation)):
        if not (np.isfinite(amt) and amt >= 0):
            raise ValueError(f"{name} must be finite and >= 0; got {amt!r}")
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    fp = _footprint(footprint)
    w = weights(profiles, mode, **weight_args)
    valid = profiles.valid & (w > 0)
    if anchor is not None:
        A = np.asarray(anchor, np.float64)
        if A.ndim != 3 or A.shape[:2] != (H, W) or A.shape[2] not in (1, 2, 3):
            raise ValueError(f"anchor must have shape ({H}, {W}, D), D in 1..3; got {A.shape}")
    if scale_with_height is not None and scale_with_height <= 0:
        raise ValueError(f"scale_with_height must be > 0; got {scale_with_height!r}")
    # Everything per pixel is evaluated on the pixels that can draw: w only
    # decreases below (interruptions), and inactive pixels splat nothing.
    dirs = np.asarray(profiles.direction, _F32)
    scale = _F32(size)
    if scale_with_height is not None:
        scale = _F32(size) * np.clip(profiles.height / _F32(scale_with_height), 0, 1)
    s_full = np.broadcast_to(np.asarray(scale, _F32), (H, W))
    idx = np.flatnonzero(w > _W_MIN)
    sa = s_full.reshape(-1)[idx]
    tx = dirs[..., 0].reshape(-1)[idx]
    ty = dirs[..., 1].reshape(-1)[idx]
    with np.errstate(invalid="ignore"):
        keep = np.flatnonzero(np.isfinite(sa) & (sa > 0) & np.isfinite(tx) & np.isfinite(ty))
    if keep.size < idx.size:
        idx, sa, tx, ty = idx[keep], sa[keep], tx[keep], ty[keep]
    wa = w.reshape(-1)[idx]
    rr = (idx // W).astype(_F32)
    cc = (idx % W).astype(_F32)
    off = np.asarray(profiles.offset, _F32).reshape(-1)[idx]
    sc = cc + off * tx                      # skeleton point (col, row)
    sr = rr - off * ty
    del rr, cc

    def noise(sd):
        if anchor is None:
            coords = np.stack((sc, -sr), axis=-1)
        else:
            coords = _nearest(A, sr, sc)
        return value_noise(coords, scale=noise_scale, octaves=octaves, seed=sd)

    if interruptions > 0:
        eta = noise(seed)
        wa = wa * (1 - interruptions + interruptions * eta)
        keep = np.flatnonzero(wa > _W_MIN)
        idx, wa, tx, ty, sc, sr = idx[keep], wa[keep], tx[keep], ty[keep], sc[keep], sr[keep]
        sa, off = sa[keep], off[keep]
    # colour
    const = None
    if ramp is not None:
        rp = np.asarray(ramp, _F32)
        if rp.ndim != 2 or rp.shape[1] != 3 or rp.shape[0] < 1:
            raise ValueError(f"ramp must have shape (N, 3); got {rp.shape}")
        hv = profiles.height
        if ramp_range is None:
            lo, hi = (float(hv[valid].min()), float(hv[valid].max())) if valid.any() else (0.0, 1.0)
        else:
            lo, hi = map(float, ramp_range)
        t = np.clip((np.asarray(hv).reshape(-1)[idx] - lo) / max(hi - lo, 1e-12), 0, 1) \
            * (rp.shape[0] - 1)
        i0 = np.minimum(np.floor(t).astype(int), rp.shape[0] - 1)
        i1 = np.minimum(i0 + 1, rp.shape[0] - 1)
        ft = (t - i0)[..., None].astype(_F32)
        col = (rp[i0] * (1 - ft) + rp[i1] * ft).astype(_F32)
    elif color_image is not None:
        ci = np.asarray(color_image, _F32)
        if ci.shape[:2] != (H, W) or ci.ndim != 3 or ci.shape[2] < 3:
            raise ValueError(f"color_image must have shape ({H}, {W}, 3); got {ci.shape}")
        from .lines import _bilinear
        col = np.stack([_bilinear(np.pad(np.nan_to_num(ci[..., ch]), 1, mode="edge"),
                                  np.nan_to_num(sr), np.nan_to_num(sc)) for ch in range(3)], -1)
    else:
        const = np.asarray(color, _F32)
        if const.shape != (3,):
            raise ValueError(f"color must be an RGB triple; got shape {const.shape}")
        col = const
    if color_jitter > 0:
        col = _jitter(np.broadcast_to(col, (idx.size, 3)), color_jitter,
                      noise(seed + 11), noise(seed + 13))
        const = None
    disp = rot = None
    if wobble > 0:
        amt = _F32(wobble) * (2 * noise(seed + 17) - 1)
        disp = np.stack((amt * tx, amt * ty), axis=1)
    if wobble_rotation > 0:
        rot = (_F32(wobble_rotation) * (2 * noise(seed + 19) - 1)).astype(_F32)
    if antialias and fp.disk:
        fw = FILTER_WIDTH if antialias is True else float(antialias)
        if mode == "ink":
            planes = _accumulate_coverage(H, W, idx, wa, col, tx, ty, sa, centre_off=off,
                                          disp=disp, combine="max",
                                          half_length=CAPSULE_HALF_LENGTH, filter_width=fw)
        else:
            planes = _accumulate_coverage(H, W, idx, wa, col, tx, ty, sa, disp=disp,
                                          combine="sum", filter_width=fw)
    else:
        planes = _accumulate(H, W, idx, wa, col, tx, ty, sa, fp, disp, rot, sparse=True)
    del off
    on, V = _rgba_sparse(planes, const)       # the image is 0 outside ``on``
    if paper > 0:
        if anchor is None:
            coords = np.stack((on % W, -(on // W)), axis=-1).astype(np.float64)
            eta = value_noise(coords, scale=noise_scale, octaves=octaves, seed=seed + 7)
        else:
            Af = A.reshape(-1, A.shape[2])[on]
            eta = value_noise(Af, scale=noise_scale, octaves=octaves, seed=seed + 7)
            eta[~np.all(np.isfinite(Af), axis=1)] = 1
        V *= (1 - paper + paper * eta)[..., None]
    np.maximum(V, 0, out=V)
    if exposure != 1:
        V *= _F32(exposure)
    _tone_map_inplace(V.reshape(-1, 1, 4))
    I = np.zeros((H, W, 4), _F32)
    I.reshape(-1, 4)[on] = V
    return I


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


_RIM_TOL = 1e-3     # relative band around a disk's rim where the footprint is evaluated


class _Footprint:
    """fn(u, v) -> float32 in [0, 1]; support: radius (in footprint units)
    outside which fn is 0 for unit directions, None if unknown; disk: the
    'disk' footprint (rotation invariant); binary: fn is 0 or 1."""

    __slots__ = ("fn", "support", "disk", "binary")

    def __init__(self, fn, support, disk=False, binary=False):
        self.fn, self.support, self.disk, self.binary = fn, support, disk, binary


def _footprint(fp):
    if isinstance(fp, _Footprint):
        return fp
    if isinstance(fp, ProceduralFootprint):
        return _Footprint(fp, fp.support, binary=fp.falloff == 0 and fp.roughness == 0)
    if callable(fp):
        def f(u, v):
            return np.clip(np.nan_to_num(np.asarray(fp(u, v), _F32)), 0, 1)
        return _Footprint(f, None)
    if isinstance(fp, str):
        if fp == "disk":
            return _Footprint(lambda u, v: ((u * u + v * v) <= 0.25).astype(_F32), 0.5,
                              disk=True, binary=True)
        if fp == "square":
            return _Footprint(
                lambda u, v: ((np.abs(u) <= 0.5) & (np.abs(v) <= 0.5)).astype(_F32),
                float(np.sqrt(0.5)), binary=True)
        if fp in _PROCEDURAL:
            return _footprint(procedural_footprint(**_PROCEDURAL[fp]))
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
    return _Footprint(f, float(np.sqrt(0.5)))


def _accumulate(H, W, idx, wa, col, tx, ty, sa, fp, disp=None, rot=None, sparse=False):
    """Sum of the brushes of the active pixels (flat indices ``idx``, weights
    ``wa`` > 0, colours ``col`` (N, 3) or one (3,) colour, unit directions
    (tx, ty), scales ``sa`` (N,), optional displacement (N, 2) and rotation
    (N,)). Returns [R, G, B, A] (premultiplied) (H, W) float32 planes for
    per-pixel colours, [A] for one colour. With ``sparse``: (on, [values])
    instead, ``on`` the flat indices of the pixels with A != 0 (the planes
    are 0 elsewhere) and the planes' values there.

    Loop over the integer offsets o of the footprint's circumscribed circle
    (in the same order as the reference implementation, so every output
    pixel adds its terms in the same order); each offset splats, with one
    scatter per plane into a padded accumulator (no bounds tests), only the
    pixels whose footprint can reach o: pixels are sorted by decreasing
    scale so these are a prefix. A 'disk' without displacement is not
    evaluated at all, except on its rim (|o| within 0.1 % of scale / 2)
    where the reference formula decides.
    """
    per_pixel = np.ndim(col) == 2
    n_planes = 4 if per_pixel else 1
    N = idx.size
    if N == 0:
        if sparse:
            return np.zeros(0, np.intp), [np.zeros(0, _F32) for _ in range(n_planes)]
        return [np.zeros((H, W), _F32) for _ in range(n_planes)]
    smax = float(sa.max())
    if smax > max(H, W):
        raise ValueError(
            f"footprint of {smax:g} px is larger than the {H}x{W} image; lower scale or size")
    if rot is not None:
        cr, sr_ = np.cos(rot).astype(_F32), np.sin(rot).astype(_F32)
        tx, ty = tx * cr - ty * sr_, tx * sr_ + ty * cr
    dmax = 0.0
    if disp is not None:
        dmax = float(np.sqrt(disp[:, 0] ** 2 + disp[:, 1] ** 2).max())
    n2 = tx * tx + ty * ty
    unit = bool(np.abs(n2 - 1).max() <= 1e-5)
    if sa.min() != sa.max():
        order = np.argsort(-sa, kind="stable")
        idx, wa, tx, ty, sa = idx[order], wa[order], tx[order], ty[order], sa[order]
        if per_pixel:
            col = col[order]
        if disp is not None:
            disp = disp[order]
    neg_s = -sa                                           # ascending
    R = int(np.ceil(smax * np.sqrt(0.5) + 0.5 + dmax))
    Hp, Wp = H + 2 * R, W + 2 * R
    acc = [np.zeros(Hp * Wp, _F32) for _ in range(n_planes)]
    base = (idx // W + R) * Wp + (idx % W + R)
    vals = [col[:, 0] * wa, col[:, 1] * wa, col[:, 2] * wa, wa] if per_pixel else [wa]
    nty = -ty
    if disp is not None:
        dx, dy = disp[:, 0], disp[:, 1]
    restrict = unit and fp.support is not None
    fast_disk = fp.disk and disp is None and unit

    def count_ge(x):                    # pixels with scale >= x (a prefix)
        return int(np.searchsorted(neg_s, _F32(-x), side="right"))

    def count_gt(x):                    # pixels with scale > x
        return int(np.searchsorted(neg_s, _F32(-x), side="left"))

    def add(t, sel=None, fv=None):
        for a, v in zip(acc, vals):
            if sel is None:
                a[t] += v[:t.size]
            elif fv is None:
                a[t] += v[sel]
            else:
                a[t] += v[sel] * fv

    for dr in range(-R, R + 1):
        for dc in range(-R, R + 1):
            d2 = dr * dr + dc * dc
            if d2 > (R + 0.5) ** 2:
                continue
            ox, oy = _F32(dc), _F32(-dr)
            shift = dr * Wp + dc
            n = N
            if restrict:
                lo = (np.sqrt(d2) - dmax) / fp.support
                if lo > 0:
                    n = count_ge(lo * (1 - _RIM_TOL) - 1e-6)
            if n == 0:
                continue
            if fast_disk:
                n_in = count_gt(np.sqrt(4.0 * d2 / (1 - _RIM_TOL))) if d2 else n
                n_rim = min(n, count_ge(np.sqrt(4.0 * d2 / (1 + _RIM_TOL))))
                n_in = min(n_in, n_rim)
                if n_in:
                    add(base[:n_in] + shift)
                if n_rim > n_in:
                    sl = slice(n_in, n_rim)
                    u = (ox * nty[sl] + oy * tx[sl]) / sa[sl]
                    v = (ox * tx[sl] + oy * ty[sl]) / sa[sl]
                    sel = np.flatnonzero((u * u + v * v) <= 0.25)
                    if sel.size:
                        sel += n_in
                        add(base[sel] + shift, sel)
                continue
            sl = slice(0, n)
            if disp is None:
                u = (ox * nty[sl] + oy * tx[sl]) / sa[sl]
                v = (ox * tx[sl] + oy * ty[sl]) / sa[sl]
            else:
                ex, ey = ox - dx[sl], oy - dy[sl]
                u = (ex * nty[sl] + ey * tx[sl]) / sa[sl]
                v = (ex * tx[sl] + ey * ty[sl]) / sa[sl]
            fv = fp.fn(u, v)
            sel = np.flatnonzero(fv > 0)
            if sel.size == 0:
                continue
            add(base[sel] + shift, sel, None if fp.binary else fv[sel])
    if sparse:
        on = np.flatnonzero(acc[-1].reshape(Hp, Wp)[R:R + H, R:R + W])
        pidx = (on // W + R) * Wp + (on % W + R)
        return on, [a[pidx] for a in acc]
    return [a.reshape(Hp, Wp)[R:R + H, R:R + W].copy() for a in acc]


#: Half-length (px) of the capsule an anti-aliased ink pixel paints along its
#: skeleton's tangent: neighbouring skeleton points are about a pixel apart,
#: so their capsules join into one band instead of a string of beads.
CAPSULE_HALF_LENGTH = 0.5


#: Width (px) of the tent filter of anti-aliased brushes: the reconstruction
#: filter of bilinear interpolation (standard deviation 0.41 px), about as
#: soft as Freestyle's strokes; the box of one pixel is 0.29 px.
FILTER_WIDTH = 2.0


def band_coverage(r, width, filter_width=FILTER_WIDTH):
    """Coverage in [0, 1] of a pixel whose centre lies at distance ``r`` >= 0
    (px) from the centre line of a band ``width`` px wide, seen through a
    tent (triangle) pixel filter ``filter_width`` px wide:
    ``F(r + width/2) - F(r - width/2)`` with F the filter's cumulative
    distribution. 1 inside a band wider than the filter, a smooth step of
    ``filter_width`` px at its edge, and at most about ``2 width /
    filter_width`` for bands thinner than a pixel, which therefore fade in
    opacity instead of breaking into dots. Float32, vectorised."""
    if not filter_width > 0:
        raise ValueError(f"filter_width must be > 0; got {filter_width!r}")
    r = np.asarray(r, _F32)
    half = np.asarray(width, _F32) * _F32(0.5)
    h = _F32(0.5 * filter_width)
    inv = _F32(1.0 / (2.0 * h * h))

    def cdf(x):
        x = np.clip(x, -h, h)
        return np.where(x <= 0, (x + h) * (x + h) * inv, 1 - (h - x) * (h - x) * inv)
    return np.clip(cdf(r + half) - cdf(r - half), 0, 1).astype(_F32, copy=False)


def profile_ink(profiles: Profiles, size=3.0, *, threshold=0.0, opacity=1.0,
                min_curvature=1e-4, filter_width=FILTER_WIDTH):
    """Ink alpha (H, W) float32 drawn by each pixel from its *own* profile:
    ``band_coverage(|offset|, size)`` where the profile is valid, its height
    over ``threshold`` and its curvature at least ``min_curvature``, times
    ``opacity``. Along a line this is the band of width ``size`` about the
    skeleton that :func:`render`'s ink (the union of round brushes on the
    skeleton points) draws; it differs at line ends (no round caps) and
    where lines meet, and draws only where profiles reach (``size`` up to
    about 2 k px). The compositor's "Expressive Lines (Compositor)" group
    drew this until it gained the gather forms of hysteresis and stamping
    (:func:`core.line_gather.ink`, its reference now); it stays as the plain
    per-pixel form they are measured against."""
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    ok = np.asarray(profiles.valid, bool) & (np.abs(profiles.curvature) >= min_curvature)
    ok &= np.asarray(profiles.height) > _F32(threshold)
    cov = band_coverage(np.abs(np.asarray(profiles.offset, _F32)), size, filter_width)
    return (cov * ok * _F32(opacity)).astype(_F32)


def profile_gathered(profiles: Profiles, mode="pencil", size=3.0, *, height_scale=1.0,
                     pencil_sigma=1.0, sigma_scale=1.0, sigma_max=8.0, min_height=0.0,
                     min_curvature=1e-4, opacity=1.0, taps=GATHER_TAPS):
    """Pencil or airbrush alpha (H, W) float32 gathered by each pixel from its
    *own* profile: eq. 8.1's sum of the weights of the pixels whose round
    brush (diameter ``size``) covers it, for a straight line, is

        I(s) = int w(t) chord(t - s) dt,   chord(u) = 2 sqrt(r^2 - u^2),  r = size / 2,

    with s = |offset| the pixel's distance to the skeleton and w the weight
    of :func:`weights` (pencil: lambda = clip(height / height_scale),
    sigma = ``pencil_sigma``; airbrush: lambda = 1, sigma = sigma_scale /
    sqrt(|p''|) clipped to [0.5, sigma_max]) at distance t from it: the
    cross-section's pixels, one per pixel of line. Evaluated by the midpoint
    rule on ``taps`` points across the brush, then tone mapped (min(1, I)),
    times ``opacity``. The compositor's lines group computes it at the
    distance to the nearest kept skeleton point (:func:`core.line_gather.pencil`,
    :func:`core.line_gather.airbrush`); a compositor gathers where
    :func:`render` scatters, and along a line the two agree up to the pixel
    sampling of the sum."""
    if mode not in ("pencil", "airbrush"):
        raise ValueError(f"mode must be 'pencil' or 'airbrush'; got {mode!r}")
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    ok = np.asarray(profiles.valid, bool) & (np.abs(profiles.curvature) >= min_curvature)
    ok &= np.asarray(profiles.height) > _F32(min_height)
    s = np.abs(np.asarray(profiles.offset, _F32))
    if mode == "pencil":
        if not height_scale > 0:
            raise ValueError(f"height_scale must be > 0; got {height_scale!r}")
        lam = np.clip(np.asarray(profiles.height, _F32) / _F32(height_scale), 0, 1)
        sig = np.full(s.shape, _F32(pencil_sigma))
    else:
        lam = np.ones(s.shape, _F32)
        with np.errstate(divide="ignore"):
            sig = _F32(sigma_scale) / np.sqrt(np.abs(np.asarray(profiles.curvature, _F32)))
        sig = np.clip(np.where(np.isfinite(sig), sig, sigma_max), 0.5, sigma_max).astype(_F32)
    r = _F32(0.5 * size)
    dt = _F32(2.0 * r / taps)
    inv = _F32(-0.5) / (sig * sig)
    acc = np.zeros(s.shape, _F32)
    for j in range(taps):
        u = _F32(-1.0 + (2 * j + 1) / taps)
        chord = _F32(2.0) * r * np.sqrt(_F32(1.0) - u * u) * dt
        t = s + r * u
        acc += np.exp(t * t * inv) * chord
    out = np.minimum(lam * acc, _F32(1.0)) * ok * _F32(opacity)
    return out.astype(_F32)


def _accumulate_coverage(H, W, idx, wa, col, tx, ty, sa, centre_off=None, disp=None,
                         combine="max", half_length=0.0, filter_width=FILTER_WIDTH):
    """Anti-aliased 'disk' brushes: pixel ``idx[i]`` paints, with weight
    ``wa[i]``, a round brush of diameter ``sa[i]`` whose centre is the pixel
    moved by ``centre_off[i]`` along its direction (the skeleton point, for
    ink) and by ``disp[i]``; with ``half_length`` > 0 the brush is a capsule
    of that half-length along the skeleton tangent ``(-ty, tx)``. The value
    at an output pixel is ``wa * band_coverage(distance, sa, filter_width)``, the distance
    being from the pixel centre to the brush's centre point (or segment).

    combine 'max': alpha is the largest contribution (the coverage of the
    union of the brushes, the limit of ink's binary sum after tone mapping)
    and RGB is alpha times the coverage-weighted mean colour; 'sum': eq. 8.1
    as it is (pencil, airbrush). Returns the sparse ``(on, planes)`` of
    :func:`_accumulate`: [R, G, B, A] premultiplied for per-pixel colours,
    [A] for one colour.
    """
    per_pixel = np.ndim(col) == 2
    N = idx.size
    n_planes = 4 if per_pixel else 1
    if N == 0:
        return np.zeros(0, np.intp), [np.zeros(0, _F32) for _ in range(n_planes)]
    smax = float(sa.max())
    if smax > max(H, W):
        raise ValueError(
            f"footprint of {smax:g} px is larger than the {H}x{W} image; lower scale or size")
    # centre of each brush relative to its pixel, (x right, y up)
    cx = np.zeros(N, _F32)
    cy = np.zeros(N, _F32)
    if centre_off is not None:
        cx += centre_off * tx
        cy += centre_off * ty
    if disp is not None:
        cx += disp[:, 0]
        cy += disp[:, 1]
    L = _F32(half_length)
    reach = sa * _F32(0.5) + _F32(0.5 * filter_width) + L + np.sqrt(cx * cx + cy * cy)
    order = np.argsort(-reach, kind="stable")
    idx, wa, tx, ty, sa, cx, cy, reach = (a[order] for a in (idx, wa, tx, ty, sa, cx, cy, reach))
    if per_pixel:
        col = col[order]
    neg_reach = -reach
    R = int(np.ceil(float(reach[0])))
    Hp, Wp = H + 2 * R, W + 2 * R
    base = (idx // W + R) * Wp + (idx % W + R)
    if combine == "max":
        amax = np.zeros(Hp * Wp, _F32)
        asum = np.zeros(Hp * Wp, _F32) if per_pixel else None
    else:
        amax = None
        asum = np.zeros(Hp * Wp, _F32)
    rgb = [np.zeros(Hp * Wp, _F32) for _ in range(3)] if per_pixel else None
    for dr in range(-R, R + 1):
        for dc in range(-R, R + 1):
            dist0 = np.sqrt(dr * dr + dc * dc)
            n = int(np.searchsorted(neg_reach, _F32(-dist0), side="right"))   # reach >= |o|
            if n == 0:
                continue
            ex = _F32(dc) - cx[:n]
            ey = _F32(-dr) - cy[:n]
            if L > 0:
                dp = ex * tx[:n] + ey * ty[:n]
                dt = np.maximum(np.abs(ey * tx[:n] - ex * ty[:n]) - L, 0)
                r = np.sqrt(dp * dp + dt * dt)
            else:
                r = np.sqrt(ex * ex + ey * ey)
            cov = band_coverage(r, sa[:n], filter_width)
            sel = np.flatnonzero(cov > 0)
            if sel.size == 0:
                continue
            v = cov[sel] * wa[sel]
            t = base[sel] + (dr * Wp + dc)
            if amax is not None:
                amax[t] = np.maximum(amax[t], v)
            if asum is not None:
                asum[t] += v
            if per_pixel:
                for ch in range(3):
                    rgb[ch][t] += v * col[sel, ch]
    A = amax if amax is not None else asum
    on = np.flatnonzero(A.reshape(Hp, Wp)[R:R + H, R:R + W])
    pidx = (on // W + R) * Wp + (on % W + R)
    a_on = A[pidx]
    if not per_pixel:
        return on, [a_on]
    if amax is not None:
        # premultiplied colour: alpha times the coverage-weighted mean colour
        s = asum[pidx]
        f = np.divide(a_on, s, out=np.zeros_like(a_on), where=s > 0)
        return on, [rgb[ch][pidx] * f for ch in range(3)] + [a_on]
    return on, [rgb[ch][pidx] for ch in range(3)] + [a_on]


def _rgba(planes, const):
    """(H, W, 4) premultiplied RGBA from [R, G, B, A] planes, or from [A] and
    one colour ``const`` (rgb = const * A)."""
    A = planes[-1]
    H, W = A.shape
    I = np.empty((H, W, 4), _F32)
    I[..., 3] = A
    if len(planes) == 4:
        for ch in range(3):
            I[..., ch] = planes[ch]
    else:
        for ch in range(3):
            np.multiply(A, _F32(const[ch]), out=I[..., ch])
    return I


def _rgba_sparse(planes, const):
    """(on, V): V (n, 4) premultiplied RGBA at the flat pixels ``on``, from
    sparse [R, G, B, A] or [A] and one colour ``const``."""
    on, vals = planes
    V = np.empty((on.size, 4), _F32)
    V[:, 3] = vals[-1]
    if len(vals) == 4:
        for ch in range(3):
            V[:, ch] = vals[ch]
    else:
        for ch in range(3):
            np.multiply(vals[-1], _F32(const[ch]), out=V[:, ch])
    return on, V


def _jitter(col, amount, eta_h, eta_v):
    """Colour variation of f_p: hue turned about the grey axis by
    ``amount * (eta_h - 1/2) * pi``, value moved toward white (or black) by
    ``amount * (eta_v - 1/2)``; clipped to [0, max(1, colour)]."""
    col = np.asarray(col, _F32)
    top = max(1.0, float(col.max())) if col.size else 1.0
    a = (_F32(amount * np.pi) * (eta_h - _F32(0.5))).astype(_F32)
    ca, sa = np.cos(a)[:, None], np.sin(a)[:, None]
    r, g, b = col[:, 0], col[:, 1], col[:, 2]
    cross = np.stack((g - b, b - r, r - g), axis=1) * _F32(1 / np.sqrt(3))
    mean = ((r + g + b) / 3)[:, None]
    out = col * ca + cross * sa + mean * (1 - ca)
    dv = (_F32(amount) * (eta_v - _F32(0.5)))[:, None]
    out = np.where(dv > 0, out + (1 - out) * dv, out * (1 + dv))
    return np.clip(out, 0, top).astype(_F32)


def _nearest(A, sr, sc):
    """The anchor at the pixel nearest to each skeleton point, or, where that one is not
    finite (a contour's skeleton lies on the silhouette, half of its pixels are
    background), at the nearest finite corner of the skeleton point's pixel cell."""
    H, W = A.shape[:2]
    r, c = np.nan_to_num(sr), np.nan_to_num(sc)
    ri = np.clip(np.rint(r), 0, H - 1).astype(int)
    ci = np.clip(np.rint(c), 0, W - 1).astype(int)
    out = A[ri, ci]
    bad = ~np.all(np.isfinite(out), axis=-1)
    if bad.any():
        r0, c0 = np.floor(r[bad]), np.floor(c[bad])
        fill = out[bad]
        todo = np.ones(fill.shape[0], bool)
        for dr, dc in ((0, 0), (0, 1), (1, 0), (1, 1)):
            rr = np.clip(r0 + dr, 0, H - 1).astype(int)
            cc = np.clip(c0 + dc, 0, W - 1).astype(int)
            cand = A[rr, cc]
            ok = todo & np.all(np.isfinite(cand), axis=-1)
            fill[ok] = cand[ok]
            todo &= ~ok
        out[bad] = fill
    return out


#: Parameters of the named procedural footprints.
_PROCEDURAL = {
    "soft": dict(falloff=0.5),
    "rough": dict(falloff=0.15, roughness=0.35, seed=0),
}
