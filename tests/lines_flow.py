"""Pure-NumPy helpers for the temporal-coherence test of the lines and for
``benchmarks/lines.py``: our line layers from a frame's passes through the
public core API. The motion-vector warp, the residual and the chamfer
distance are in :mod:`expressive_addon.core.line_metrics`.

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

