"""Pure-NumPy helpers for the temporal-coherence test of the lines and for
``benchmarks/lines.py``: motion-vector warping, the residual between two line
images, and our line layers from a frame's passes through the public core API.

No bpy here: the Blender side (rendering the passes, the Vector pass and
Freestyle) lives in ``tests/blender/test_lines_coherence.py`` and the benchmark.

Blender's Vector pass (Cycles, motion blur off), as measured on bpy 4.5.15
and 5.2.3 (``test_vector_pass_convention`` checks it on a translating cube):
four channels per pixel, in pixels, x right and y *up*;

* X, Y: the displacement from where the surface seen at this pixel is now to
  where it was on the *previous* frame (``pos(t-1) - pos(t)``);
* Z, W: the displacement to the *next* frame with the opposite sign
  (``pos(t) - pos(t+1)``), so Z, W of frame t approximate X, Y of frame t+1.

A backward warp of frame t onto frame t+1 therefore reads frame t, at each
pixel ``(row, col)`` of frame t+1, at ``(row - Y, col + X)`` with X, Y taken
from frame t+1's Vector pass (rows top-down, as ``exr.read_channels`` gives).
Background pixels have zero vectors: they stay in place.
"""

from __future__ import annotations

import numpy as np

_F32 = np.float32


# ---------------------------------------------------------------------------
# warping


def bilinear(image, rows, cols):
    """``image`` ((H, W) or (H, W, C)) sampled bilinearly at float ``rows``,
    ``cols`` ((H', W')), edge-clamped. Integer coordinates read exact pixels."""
    img = np.asarray(image, _F32)
    H, W = img.shape[:2]
    r = np.clip(np.asarray(rows, np.float64), 0, H - 1)
    c = np.clip(np.asarray(cols, np.float64), 0, W - 1)
    r0 = np.minimum(np.floor(r).astype(np.intp), max(H - 2, 0))
    c0 = np.minimum(np.floor(c).astype(np.intp), max(W - 2, 0))
    r1 = np.minimum(r0 + 1, H - 1)
    c1 = np.minimum(c0 + 1, W - 1)
    fr = (r - r0).astype(_F32)
    fc = (c - c0).astype(_F32)
    if img.ndim == 3:
        fr, fc = fr[..., None], fc[..., None]
    top = img[r0, c0] * (1 - fc) + img[r0, c1] * fc
    bot = img[r1, c0] * (1 - fc) + img[r1, c1] * fc
    return (top * (1 - fr) + bot * fr).astype(_F32)


def backward_warp(image, dcol, drow):
    """Backward warp: ``out[r, c] = image(r + drow[r, c], c + dcol[r, c])``.

    ``dcol``, ``drow`` ((H, W), or scalars) give, at every pixel of the
    *target* frame, the offset to where its content is in ``image``."""
    img = np.asarray(image, _F32)
    H, W = img.shape[:2]
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
    return bilinear(img, rows + np.asarray(drow, np.float64), cols + np.asarray(dcol, np.float64))


def source_offsets(vector):
    """(dcol, drow) for :func:`backward_warp` from the Vector pass ((H, W, 4)
    or (H, W, 2), rows top-down) of the frame warped *onto*: the previous
    frame's content at a pixel is at ``+X`` columns and ``-Y`` rows (Y is up)."""
    v = np.asarray(vector, _F32)
    if v.ndim != 3 or v.shape[2] < 2:
        raise ValueError(f"vector must have shape (H, W, 2 or 4); got {v.shape}")
    v = np.where(np.isfinite(v[..., :2]), v[..., :2], 0)
    return v[..., 0], -v[..., 1]


def warp_previous(image_prev, vector_next):
    """Frame t (``image_prev``) warped onto frame t+1 with frame t+1's Vector pass."""
    dcol, drow = source_offsets(vector_next)
    return backward_warp(image_prev, dcol, drow)


# ---------------------------------------------------------------------------
# residual


def residual(predicted, target):
    """Normalised L1 residual of two line images (alpha or coverage in [0, 1]):

        sum |predicted - target| / sum (predicted + target)

    in [0, 1]: 0 when they are equal, 1 when the lines do not overlap at all;
    for binary masks it is 1 - Dice overlap. It counts a line pixel that moved
    as one miss where it was and one where it is, relative to how much line
    there is, so it does not depend on line length or image size."""
    p = np.asarray(predicted, np.float64)
    t = np.asarray(target, np.float64)
    if p.shape != t.shape:
        raise ValueError(f"shapes differ: {p.shape} and {t.shape}")
    den = float(np.sum(p) + np.sum(t))
    if den <= 0:
        raise ValueError("both line images are empty: the residual is undefined")
    return float(np.sum(np.abs(p - t)) / den)


# ---------------------------------------------------------------------------
# our lines (core API only)

#: Contour style of the coherence test: ink, 2-pixel disk. ``ink_width`` 2:
#: the depth-Sobel maximum of a depth step lies between the two pixels that
#: straddle it (|offset| = 0.5 on both), so the default width 1 keeps one or
#: the other by rounding and draws dashes; 2 keeps both, which gives
#: continuous lines about 3 pixels wide, like Freestyle's default 3-pixel line.
CONTOUR_STYLE = {"mode": "ink", "size": 2.0, "ink_width": 2.0}
#: Contours whose h = |grad depth| (per pixel) is below this fraction of the
#: median depth are skipped: a depth step of about 1 % (a step D gives about
#: D / 2 on the two pixels that straddle it). Ink draws every maximum of h
#: however weak, and the piecewise-linear depth of a coarse mesh has one at
#: every kink between facets; this keeps the occluding contours only.
CONTOUR_MIN_STEP = 0.005
#: Ridge style: pencil (weight fades with the ridge's height), 2-pixel disk.
RIDGE_STYLE = {"mode": "pencil", "size": 2.0}


def over(top, bottom):
    """Premultiplied RGBA ``top`` over ``bottom`` (both (H, W, 4))."""
    return top + (1 - top[..., 3:4]) * bottom


def contour_min_height(depth, fraction=CONTOUR_MIN_STEP):
    """``fraction`` times the median finite, positive depth (0 if none)."""
    d = np.asarray(depth)
    d = d[np.isfinite(d) & (d > 0)]
    return float(fraction * np.median(d)) if d.size else 0.0


def contour_layer(depth, *, iterations=0, min_step=0.0, **style):
    """Occluding-contour line layer (H, W, 4) premultiplied RGBA: features,
    singularity, profiles, then brush and tone map (``brushes.render``).
    ``min_step``: skip contours below :func:`contour_min_height` of it
    (0: every maximum, the thesis's ink; :data:`CONTOUR_MIN_STEP`: about 1 %
    depth steps and up). ``style``: ``brushes.render`` arguments (default
    :data:`CONTOUR_STYLE`)."""
    from expressive_addon.core import brushes, lines
    style = {**CONTOUR_STYLE, **style}
    if min_step and "min_height" not in style:
        style["min_height"] = contour_min_height(depth, min_step)
    mode = style.pop("mode")
    h, theta = lines.features("contour", depth=depth, iterations=iterations)
    gamma = lines.singularity(theta, depth=depth)
    prof = lines.extract_profiles(h, theta, gamma, samples=4)
    return brushes.render(prof, mode, **style)


def ridge_height_scale(descriptor):
    """The 99th percentile of the positive k1 of a descriptor: the pencil's
    height scale (ridges this marked get full weight)."""
    k1 = np.asarray(descriptor.k1)
    pos = k1[np.asarray(descriptor.valid, bool) & (k1 > 0)]
    return max(float(np.percentile(pos, 99)) if pos.size else 1.0, 1e-6)


def ridge_layer(descriptor, depth, *, height_scale=None, **style):
    """Apparent-ridge line layer (h = k1 along dir1) from a descriptor
    (``descriptor.compute``, whose time is counted apart). Ridges below a tenth
    of ``height_scale`` (default :func:`ridge_height_scale`) are skipped.
    ``style``: ``brushes.render`` arguments (default :data:`RIDGE_STYLE`)."""
    from expressive_addon.core import brushes, lines
    style = {**RIDGE_STYLE, **style}
    mode = style.pop("mode")
    if height_scale is None:
        height_scale = ridge_height_scale(descriptor)
    style.setdefault("height_scale", height_scale)
    style.setdefault("min_height", 0.1 * height_scale)
    h, theta = lines.features("ridge", descriptor=descriptor)
    gamma = lines.singularity(theta, depth=depth)
    prof = lines.extract_profiles(h, theta, gamma, samples=4)
    return brushes.render(prof, mode, **style)


def our_lines(normal, depth, *, ridges=True, ridge_scale=None, descriptor_iterations=2,
              contour_min_step=0.0):
    """Our line image of one frame: contours (ink; ``contour_min_step``, see
    :func:`contour_layer`) over ridges (pencil).

    Returns ``(rgba, parts, ridge_scale)``: the composite, the layers by name
    ('contour', and 'ridge' when ``ridges``) and the ridge height scale used;
    pass that back as ``ridge_scale`` for the next frame, so every frame of a
    sequence weighs its ridges alike."""
    from expressive_addon.core import descriptor as desc
    parts = {"contour": contour_layer(depth, min_step=contour_min_step)}
    out = parts["contour"]
    if ridges:
        d = desc.compute(normal, depth, foreshortening=0.4, iterations=descriptor_iterations)
        if ridge_scale is None:
            ridge_scale = ridge_height_scale(d)
        parts["ridge"] = ridge_layer(d, depth, height_scale=ridge_scale)
        out = over(parts["contour"], parts["ridge"])
    return out.astype(_F32), parts, ridge_scale

def nearest_distance(points_from, points_to, chunk=2048):
    """For each (row, col) in ``points_from`` ((N, 2)), the Euclidean distance
    to the nearest point of ``points_to`` ((M, 2)); brute force in chunks
    (the images here are small)."""
    a = np.asarray(points_from, np.float32)
    b = np.asarray(points_to, np.float32)
    if len(b) == 0:
        return np.full(len(a), np.inf, np.float32)
    out = np.empty(len(a), np.float32)
    b2 = (b * b).sum(1)
    for i in range(0, len(a), chunk):
        x = a[i:i + chunk]
        d2 = (x * x).sum(1)[:, None] + b2[None, :] - 2 * x @ b.T
        out[i:i + chunk] = np.sqrt(np.maximum(d2.min(1), 0))
    return out


def chamfer(predicted, target, threshold=0.5):
    """Symmetric mean chamfer distance in pixels between the line pixels
    (alpha > ``threshold``) of two line images: the mean, over the line pixels
    of each image, of the distance to the nearest line pixel of the other,
    averaged over both directions. Unlike :func:`residual` it hardly depends
    on line width: lines one pixel apart give about 1 whatever their width."""
    pa = np.argwhere(np.asarray(predicted) > threshold)
    pb = np.argwhere(np.asarray(target) > threshold)
    if len(pa) == 0 or len(pb) == 0:
        raise ValueError("a line image has no line pixels: the chamfer distance is undefined")
    return float(0.5 * (nearest_distance(pa, pb).mean() + nearest_distance(pb, pa).mean()))


def dilate(mask, radius):
    """Binary dilation of ``mask`` by a (2 radius + 1)^2 square."""
    m = np.asarray(mask, bool)
    H, W = m.shape
    p = np.pad(m, radius)
    out = np.zeros_like(m)
    for dr in range(2 * radius + 1):
        for dc in range(2 * radius + 1):
            out |= p[dr:dr + H, dc:dc + W]
    return out


def moving_region(vector, radius=3, min_motion=0.05):
    """Pixels whose Vector pass (X, Y) moves by more than ``min_motion``
    pixels, dilated by ``radius``: the moving objects and their outlines."""
    v = np.nan_to_num(np.asarray(vector, np.float32)[..., :2])
    return dilate(np.hypot(v[..., 0], v[..., 1]) > min_motion, radius)
