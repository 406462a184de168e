"""Shading driven by the apparent relief map and by mean curvature (thesis
section 5.1; Vergne et al., "Apparent Relief", NPAR 2008).

The principal curvatures, normalised by tanh, place every pixel in a 2D shape
domain (Koenderink & van Doorn's shape space): flat at the centre,
convex / concave umbilics on the diagonal x = y, saddles on the
anti-diagonal x = -y. A greyscale **relief map** over that domain assigns a
relief value r in [0, 1] to every shape type (r = 1: selected, shown); the
styles below combine r with a rendering.

Texture layout (relief maps and X-Toon textures alike): NumPy image order,
row 0 at the *top*; texel centres at ((j + 0.5)/W, 1 - (i + 0.5)/H) in UV,
bilinear interpolation, clamped at the edges: what Blender's Image Texture
node does with Linear interpolation and Extend, for UV = (s, t) given below.

Curvatures are convex = positive (project convention). Float32 in and out,
vectorised over pixels; a lookup's working set is ~10 float32 temporaries per
pixel. No bpy.
"""

from __future__ import annotations

import numpy as np

from ._checks import count, f32, param

__all__ = [
    "normalise_curvatures",
    "relief_uv",
    "relief_map_lookup",
    "relief_map_preset",
    "RELIEF_PRESETS",
    "pencil",
    "minimal_intensity",
    "minimal",
    "xtoon",
    "xtoon_preset",
    "XTOON_PRESETS",
    "mean_curvature_cartoon",
    "soft_quantise",
]

_F32 = np.float32

RELIEF_PRESETS = ("all_but_flat_and_saddle", "convex", "concave", "saddle", "flat")
XTOON_PRESETS = ("hard", "smooth", "fade")


def normalise_curvatures(k1, k2, alpha):
    """(x, y) = (tanh(alpha k1), tanh(alpha k2)) in (-1, 1)^2: the relief-map
    domain. alpha > 0 sets which curvature counts as strong (same units as
    1/k). Float32 out."""
    alpha = param(alpha, "alpha", 0.0, lo_open=True)
    return (np.tanh(alpha * f32(k1)).astype(_F32, copy=False),
            np.tanh(alpha * f32(k2)).astype(_F32, copy=False))


def relief_uv(k1, k2, alpha, symmetric=True):
    """Texture coordinates (s, t) in [0, 1]^2 of a relief map lookup:
    s = (x + 1)/2 along the larger normalised curvature x, t = (y + 1)/2
    along the smaller y (t = 1 is the top row). With ``symmetric`` (default)
    the pair is sorted, x >= y, so only the half of the map on and below the
    diagonal (in the picture: s >= t) is ever read and a painted map need not
    be symmetric about the diagonal; k1 >= k2 already holds for descriptor
    output. With symmetric=False (k1, k2) are used as given."""
    x, y = normalise_curvatures(k1, k2, alpha)
    if symmetric:
        x, y = np.maximum(x, y), np.minimum(x, y)
    return ((x + 1) * _F32(0.5)).astype(_F32, copy=False), ((y + 1) * _F32(0.5)).astype(_F32, copy=False)


def _bilinear(tex, s, t):
    """Bilinear lookup, pixel-centred, clamped: tex (H, W) or (H, W, C),
    s along columns (0 left .. 1 right), t along rows (0 bottom .. 1 top)."""
    tex = f32(tex)
    if tex.ndim not in (2, 3) or tex.shape[0] < 1 or tex.shape[1] < 1:
        raise ValueError(f"texture must have shape (H, W) or (H, W, C); got {tex.shape}")
    Ht, Wt = tex.shape[:2]
    s, t = np.broadcast_arrays(f32(s), f32(t))
    cx = np.clip(s * Wt - 0.5, 0.0, Wt - 1)
    cy = np.clip((1 - t) * Ht - 0.5, 0.0, Ht - 1)
    cx = np.nan_to_num(cx, nan=0.0)
    cy = np.nan_to_num(cy, nan=0.0)
    j0 = np.minimum(cx.astype(np.intp), Wt - 1)
    i0 = np.minimum(cy.astype(np.intp), Ht - 1)
    j1 = np.minimum(j0 + 1, Wt - 1)
    i1 = np.minimum(i0 + 1, Ht - 1)
    fx = (cx - j0).astype(_F32)
    fy = (cy - i0).astype(_F32)
    if tex.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    top = tex[i0, j0] * (1 - fx) + tex[i0, j1] * fx
    bot = tex[i1, j0] * (1 - fx) + tex[i1, j1] * fx
    return (top * (1 - fy) + bot * fy).astype(_F32, copy=False)


def relief_map_lookup(relief_map, k1, k2, alpha, symmetric=True):
    """Relief value r = map(x, y) per pixel (thesis 5.1.1).

    relief_map: (R, R') greyscale in [0, 1], row 0 at the top. Column j
    spans x = tanh(alpha k_max) from -1 (left) to +1 (right), row i spans
    y = tanh(alpha k_min) from +1 (top) to -1 (bottom): viewed as a picture,
    x right and y up, flat in the centre, convex umbilics top-right, concave
    bottom-left, saddles on the anti-diagonal from top-left to bottom-right.
    Sorting (see :func:`relief_uv`) means only the lower-right half (x >= y)
    is read. Bilinear, texel centres at x_j = -1 + (2j + 1)/R', clamped.
    Returns float32 of the pixel shape.
    """
    s, t = relief_uv(k1, k2, alpha, symmetric)
    rm = f32(relief_map)
    if rm.ndim != 2:
        raise ValueError(f"relief_map must be a 2D greyscale array; got shape {rm.shape}")
    return _bilinear(rm, s, t)


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def relief_map_preset(name, size=64):
    """A (size, size) float32 relief map in [0, 1], smooth, symmetric about
    the diagonal (``m == m[::-1, ::-1].T``), in the layout of
    :func:`relief_map_lookup`. Built from the curvedness
    c = sqrt((x^2 + y^2)/2) in [0, 1] and the shape index
    s = (2/pi) atan2(x + y, |x - y|) in [-1, 1] of each texel (x, y):

    * "all_but_flat_and_saddle" (fig 5.3c): 0 on flat and saddle shapes,
      1 on convex / concave ones: ramp(c) * smoothstep(0.1, 0.5, |s|);
    * "convex": ramp(c) * smoothstep(0, 0.5, s); "concave": its mirror
      (``m.T`` of "convex"); "saddle": ramp(c) * (1 - smoothstep(0, 0.4, |s|));
    * "flat": 1 - ramp(c).

    ramp(c) = smoothstep(0.05, 0.35, c). The flat, saddle and
    all-but presets are also symmetric convex <-> concave (``m == m.T``).
    """
    if name not in RELIEF_PRESETS:
        raise ValueError(f"unknown relief preset {name!r}; choose one of {RELIEF_PRESETS}")
    size = count(size, "size", 2)
    centres = -1 + (2 * np.arange(size) + 1) / size
    x = centres[None, :]
    y = centres[::-1, None]
    c = np.sqrt((x * x + y * y) / 2)
    s = (2 / np.pi) * np.arctan2(x + y, np.abs(x - y))
    ramp = _smoothstep(0.05, 0.35, c)
    if name == "all_but_flat_and_saddle":
        m = ramp * _smoothstep(0.1, 0.5, np.abs(s))
    elif name == "convex":
        m = ramp * _smoothstep(0.0, 0.5, s)
    elif name == "concave":
        m = ramp * _smoothstep(0.0, 0.5, -s)
    elif name == "saddle":
        m = ramp * (1 - _smoothstep(0.0, 0.4, np.abs(s)))
    else:
        m = 1 - ramp
    return np.clip(m, 0.0, 1.0).astype(_F32)


def pencil(r, low=0.0, high=1.0):
    """"Pencil" style (fig 5.4): the relief value is the colour,
    lerp(low, high, r). low / high may be colours (C,): the output is then
    (..., C); with the defaults the output is r itself (black where r = 0)."""
    r = f32(r)
    low, high = f32(low), f32(high)
    if low.ndim or high.ndim:
        r = r[..., None]
    return (low + (high - low) * r).astype(_F32, copy=False)


def minimal_intensity(r, n_dot_l):
    """I = (1 - r)(n.l) + r (1 - n.l) (thesis 5.1.2, "style minimal"), with
    n.l clipped to [0, 1]: r = 0 keeps Lambert shading, r = 1 inverts it."""
    r = np.clip(f32(r), 0.0, 1.0)
    nl = np.clip(f32(n_dot_l), 0.0, 1.0)
    return ((1 - r) * nl + r * (1 - nl)).astype(_F32, copy=False)


def minimal(r, n_dot_l, threshold=0.5):
    """Minimal black-and-white style (fig 5.6): 1 (white) where
    :func:`minimal_intensity` >= threshold, else 0 (black). Float32."""
    threshold = param(threshold, "threshold", 0.0, 1.0)
    return (minimal_intensity(r, n_dot_l) >= threshold).astype(_F32)


def xtoon(toon_texture, n_dot_l, r):
    """X-Toon lookup (Barla et al. 2006; thesis 5.1.2, fig 5.5).

    toon_texture: (H, W) or (H, W, C) (RGBA: the alpha channel fades
    details). Columns span the Lambert term n.l from 0 (left) to 1 (right),
    rows the relief value r from 1 (top row) to 0 (bottom row), i.e. Blender
    UV = (n.l, r). Bilinear, clamped; n.l and r clipped to [0, 1].
    Returns float32 (...) or (..., C).
    """
    s = np.clip(f32(n_dot_l), 0.0, 1.0)
    t = np.clip(f32(r), 0.0, 1.0)
    return _bilinear(toon_texture, s, t)


def xtoon_preset(name, height=64, width=256):
    """An (height, width, 4) float32 RGBA X-Toon texture in the layout of
    :func:`xtoon` (grey ramps, alpha 1 unless stated):

    * "hard": three flat tones (steps at n.l = 1/3, 2/3) whose contrast
      grows with r, from 0.3 (r = 0) to full black-white (r = 1);
    * "smooth": smoothstep(n.l) with the same r-driven contrast;
    * "fade": "smooth" with alpha = 1 - r (strong details fade out, fig 5.5d).
    """
    if name not in XTOON_PRESETS:
        raise ValueError(f"unknown X-Toon preset {name!r}; choose one of {XTOON_PRESETS}")
    height, width = count(height, "height", 2), count(width, "width", 2)
    nl = ((np.arange(width) + 0.5) / width)[None, :]
    r = (1 - (np.arange(height) + 0.5) / height)[:, None]
    tone = np.floor(np.minimum(nl * 3, 2.0)) / 2 if name == "hard" else _smoothstep(0.0, 1.0, nl)
    value = 0.5 + (0.3 + 0.7 * r) * (tone - 0.5)
    out = np.empty((height, width, 4), _F32)
    out[..., :3] = value[..., None]
    out[..., 3] = (1 - r) if name == "fade" else 1.0
    return out


def mean_curvature_cartoon(L, H, alpha, lam):
    """Environment cartoon with mean curvature (thesis 5.1.2, eq. 5.1)::

        L' = L (1 + lam tanh(alpha H))

    Eq. 5.1 prints L' = tanh(alpha H) lam L, which would blacken every flat
    region (H = 0); the text's intent, a contrast change between convexities
    and concavities chosen by lam in [-1, 1] (lam > 0 brightens convex H > 0
    and darkens concave), is what is implemented. L: radiance (any shape,
    e.g. (..., 3)); H broadcasts against it (give it a trailing axis for
    colour). Quantise afterwards with :func:`soft_quantise`. Float32.
    """
    alpha = param(alpha, "alpha", 0.0)
    lam = param(lam, "lam", -1.0, 1.0)
    return (f32(L) * (1 + lam * np.tanh(alpha * f32(H)))).astype(_F32, copy=False)


def soft_quantise(L, levels, sharpness):
    """Soft colour quantisation (Winnemoeller et al. 2006, "Real-time video
    abstraction", eq. 3)::

        Q(L) = q_nearest + (dq / 2) tanh(phi (L - q_nearest))

    with ``levels`` bins of width dq = 1/levels over [0, 1] (continued
    periodically beyond), q_nearest the bin *boundary* nearest to L (as in
    the paper) and phi = ``sharpness`` >= 0. As phi grows Q tends to hard
    quantisation, the centre of L's bin (floor(L/dq) + 1/2) dq, except at the
    boundaries themselves; phi = 0 snaps to the nearest boundary. Like the
    paper, Q jumps slightly at bin centres for small phi (by
    dq (1 - tanh(phi dq/2))). Apply to luminance or per channel. Float32.
    """
    levels = count(levels, "levels", 1)
    phi = param(sharpness, "sharpness", 0.0)
    L = f32(L)
    dq = _F32(1.0 / levels)
    q = np.round(L / dq) * dq
    return (q + dq / 2 * np.tanh(phi * (L - q))).astype(_F32, copy=False)
