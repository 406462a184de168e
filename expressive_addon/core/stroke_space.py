"""Traced strokes (:mod:`core.trace`) placed in 3D from the depth pass, for
the Grease Pencil bake. Pure NumPy, no bpy.

Each vertex (x, y) in frame pixel coordinates (x right, y down, pixel
centres at +0.5) is put on the camera ray through that sub-pixel position,
at a view-axis depth read from the frame's depth pass:

- where the 3x3 pixels around the vertex are all surface and their depths
  agree within ``jump`` (2 %), the depth is bilinear at the vertex;
- otherwise (a silhouette, a crease of occlusion, background next to it)
  the vertex takes the *nearest* finite depth of those pixels: silhouette
  strokes go on the near side, on the occluding surface, never on the
  background or behind;
- a vertex with no surface around it takes a depth interpolated along its
  stroke between the vertices that have one (the end ones' beyond them); a
  stroke with none is dropped.

Because every point lies on its own pixel's ray, it projects back onto its
vertex exactly (up to float rounding), wherever the depth puts it. Radii are
the stroke's half-width in world units at that depth: ``width / 2`` pixels
times the size of a pixel there (``depth * 2 / (P[0, 0] * W)`` in
perspective, ``2 / (P[0, 0] * W)`` in orthographic).
"""

from __future__ import annotations

import numpy as np

__all__ = ["vertex_depths", "rays_to_world", "place_strokes", "PlacedStroke"]

_F32 = np.float32


class PlacedStroke:
    """A stroke in world space: ``points`` (n, 3), ``radius`` (n,) world units,
    ``opacity`` (n,), ``color`` (n, 3), ``closed``; ``pixels`` (n, 2) the
    frame coordinates it came from."""

    __slots__ = ("points", "radius", "opacity", "color", "closed", "pixels")

    def __init__(self, points, radius, opacity, color, closed, pixels):
        self.points, self.radius, self.opacity = points, radius, opacity
        self.color, self.closed, self.pixels = color, closed, pixels

    def __len__(self):
        return len(self.points)


def vertex_depths(depth, xy, jump=0.02):
    """View-axis depth (n,) float32 at frame coordinates ``xy`` (n, 2), by the
    rule of the module docstring; NaN where no surface is within the 3x3
    pixels around the vertex."""
    d = np.asarray(depth, np.float64)
    H, W = d.shape
    ok = np.isfinite(d) & (d > 0)
    xy = np.asarray(xy, np.float64)
    cx = xy[:, 0] - 0.5                      # pixel-centre coordinates (col, row)
    cy = xy[:, 1] - 0.5
    c0 = np.clip(np.floor(cx), 0, W - 1).astype(np.intp)
    r0 = np.clip(np.floor(cy), 0, H - 1).astype(np.intp)
    c1 = np.minimum(c0 + 1, W - 1)
    r1 = np.minimum(r0 + 1, H - 1)
    fc = np.clip(cx - c0, 0, 1)
    fr = np.clip(cy - r0, 0, 1)
    # the 3x3 pixels around the nearest pixel
    rn = np.clip(np.rint(cy), 0, H - 1).astype(np.intp)
    cn = np.clip(np.rint(cx), 0, W - 1).astype(np.intp)
    lo = np.full(len(xy), np.inf)
    hi = np.full(len(xy), -np.inf)
    all_ok = np.ones(len(xy), bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            rr = np.clip(rn + dr, 0, H - 1)
            cc = np.clip(cn + dc, 0, W - 1)
            v = d[rr, cc]
            good = ok[rr, cc]
            all_ok &= good
            lo = np.where(good, np.minimum(lo, v), lo)
            hi = np.where(good, np.maximum(hi, v), hi)
    smooth = all_ok & ok[r0, c0] & ok[r0, c1] & ok[r1, c0] & ok[r1, c1] & (hi <= lo * (1 + jump))
    with np.errstate(invalid="ignore"):
        bil = ((d[r0, c0] * (1 - fc) + d[r0, c1] * fc) * (1 - fr)
               + (d[r1, c0] * (1 - fc) + d[r1, c1] * fc) * fr)
    out = np.where(smooth, bil, np.where(np.isfinite(lo), lo, np.nan))
    return out.astype(_F32)


def rays_to_world(xy, z, projection, projection_matrix, matrix_world, full_size, region):
    """World positions (n, 3) float64 of frame coordinates ``xy`` (n, 2) at
    view-axis depths ``z`` (n,): the inverse of the camera projection, as
    :func:`core.camera.unproject` for pixel centres, here at sub-pixel
    positions. ``region`` = (x0, y0, w, h) of the rendered part of the full
    frame (``full_size`` = (W, H)), y0 from the top."""
    P = np.asarray(projection_matrix, np.float64)
    M = np.asarray(matrix_world, np.float64)
    Wf, Hf = float(full_size[0]), float(full_size[1])
    x0, y0 = float(region[0]), float(region[1])
    xy = np.asarray(xy, np.float64)
    z = np.asarray(z, np.float64)
    ndc_x = 2.0 * (xy[:, 0] + x0) / Wf - 1.0
    ndc_y = 1.0 - 2.0 * (xy[:, 1] + y0) / Hf
    if projection == 'ORTHO':
        x = (ndc_x - P[0, 3] - P[0, 2] * -z) / P[0, 0]
        y = (ndc_y - P[1, 3] - P[1, 2] * -z) / P[1, 1]
    elif projection == 'PERSP':
        x = z * (ndc_x + P[0, 2]) / P[0, 0]
        y = z * (ndc_y + P[1, 2]) / P[1, 1]
    else:
        raise ValueError("projection must be 'PERSP' or 'ORTHO'; got %r" % (projection,))
    cam = np.stack((x, y, -z, np.ones_like(z)), 1)
    return (cam @ M.T)[:, :3]


def pixel_size(z, projection, projection_matrix, full_size):
    """World size of one pixel at view-axis depth ``z`` (array)."""
    P = np.asarray(projection_matrix, np.float64)
    per = 2.0 / (P[0, 0] * float(full_size[0]))
    z = np.asarray(z, np.float64)
    return per * z if projection == 'PERSP' else np.full(z.shape, per)


def place_strokes(strokes, depth, camera, *, jump=0.02):
    """:class:`PlacedStroke` list of the :class:`trace.Stroke` list
    ``strokes`` on a frame with ``depth`` (H, W) and ``camera`` (anything
    with ``projection``, ``projection_matrix``, ``matrix_world``,
    ``full_size`` and ``region``, e.g. :class:`passes.CameraInfo`). Strokes
    with no surface under any vertex are dropped."""
    d = np.asarray(depth)
    if d.ndim != 2:
        raise ValueError("depth must have shape (H, W); got %s" % (d.shape,))
    if camera.projection not in ('PERSP', 'ORTHO'):
        raise ValueError("strokes can be placed for perspective and orthographic cameras, "
                         "not %r" % (camera.projection,))
    out = []
    for s in strokes:
        if len(s) == 0:
            continue
        z = vertex_depths(d, s.points, jump).astype(np.float64)
        good = np.isfinite(z)
        if not good.any():
            continue
        if not good.all():
            k = np.arange(len(z))
            z = np.interp(k, k[good], z[good])
        pts = rays_to_world(s.points, z, camera.projection, camera.projection_matrix,
                            camera.matrix_world, camera.full_size, camera.region)
        rad = 0.5 * np.asarray(s.width, np.float64) * pixel_size(
            z, camera.projection, camera.projection_matrix, camera.full_size)
        out.append(PlacedStroke(pts.astype(_F32), rad.astype(_F32),
                                np.asarray(s.opacity, _F32), np.asarray(s.color, _F32),
                                bool(s.closed), np.asarray(s.points, _F32)))
    return out
