"""Gather forms of the line stage's hysteresis and brush stamping (issue 19).

A compositor node graph can read other pixels (gather) but cannot write
them (scatter), follow a line, or label connected pieces. The Python lines
stage does all three: :func:`core.lines.hysteresis` labels the line pieces
and keeps the strong, long ones, and :func:`core.brushes.render` stamps a
round brush on every kept pixel's skeleton point. This module defines what
the compositor's ``Expressive Lines (Compositor)`` group computes instead,
as gathers; it is the NumPy reference the group is tested against, and the
Python stage keeps its exact forms.

**On the line.** A pixel is *on* its line when its profile is valid, high
enough (``height > threshold``), curved enough, and its skeleton point is
less than ``band`` (1) px away, as in :func:`lines.hysteresis`: these are
the pixels the line passes through. A pixel further from its skeleton is
*confirmed* only when the pixel nearest to its skeleton point is on. A profile whose maximum no pixel sits on is noise:
on a scanned surface near a silhouette, the weak depth-gradient bumps give
maxima that move by a pixel or more from one pixel to the next, which the
per-pixel ink drew as a thin second line along the contour.

**Strong somewhere near** (the gather form of hysteresis's *Strong*).
From each pixel, the line is followed straight along its tangent T (the
profile direction turned by 90 degrees), by pointer doubling: with
``X_0 = centre * height``, where a *centre* pixel is on the line and closer
than half a pixel to its skeleton (the pixels hysteresis counts for a
line's length),

    X_{k+1}(p) = max(X_k(p), X_k(p + round(2^k T)), X_k(p - round(2^k T)))

(each read at a pixel: the displacement is rounded, ``floor(d + 0.5)`` per
axis, x right and y up), so after K levels X is the strongest height of the
centre pixels within ``2^(K+1) - 1`` px along the tangent. A pixel is kept
when it is confirmed, ``X >= strong`` and ``X > 0``, with its own X if it is
on the line, else that of the pixel nearest to its skeleton point. A true
line always passes within half a pixel of some pixel centre (within 0.35 px
at 45 degrees); a piece of maxima that each lie 0.5-1 px off, alternating
sides, has no centre and is dropped, as hysteresis drops it (length 0):
on a faceted sphere these pieces drew a second ring 3 px inside the
contour at 45 degrees. K levels cost 2K
reads; K covers the layer's *Minimum Length* (at least 2 levels, 7 px).

Not built: the *Minimum Length* test itself. Counting a line's length along
straight taps was measured on the scan demo's creases (``surface_edge``,
whose profile direction is not the normal of the line): the count of a
line that hysteresis keeps has a median of 11 px of the 31 px it spans, and
the test dropped 88 % of the kept pixels. Following the line itself
(pointer jumping along linked pixels) is the way to it; it is not done.

Limits: the taps go straight, so a line curving away is searched for its
strength only near the pixel; a strong line within the band of a weak one
lends it its strength; lines fading below *Threshold* are cut there, as
with hysteresis.

**Ink by the nearest skeleton** (the gather form of stamping). Every kept
pixel is a *seed*: its skeleton point (as the offset ``r = s - p`` from the
pixel, x right, y up) and its brush radius. Each pass reads the four
neighbours' seeds (outside the frame: none), moves each to this pixel
(``r + (dx, dy)``) and keeps the one whose disk reaches furthest past this
pixel (largest ``radius - |r|``; a tie keeps the current seed, then the
first of +x, -x, +y, -y). After P passes every pixel within P px (4-
neighbour steps) of a seed knows its nearest skeleton point, and its ink is
``band_coverage(|r|, 2 radius)``: the union of round brushes on the
skeleton points, through the same 2 px tent filter as the Python stage's
ink, with round line ends. ``P = ceil(sqrt(2) (radius + 0.5))`` passes
reach the anti-aliased edge of a brush of that radius from the pixels next
to the line, across diagonal lines too (on the scan demo's 4 px contour at
960x720, 2 passes left the edge cut: an anti-aliasing share of 0.54,
against 0.85 with 4). A seed is
``(rx, ry, height)``; ``height > 0`` marks a seed (a kept profile is
higher than the threshold, which is at least 0), and the radius is the
layer's, one number, as in the compositor.
"""

from __future__ import annotations

import math

import numpy as np

from .brushes import FILTER_WIDTH, band_coverage
from .lines import Profiles

__all__ = ["BAND", "CENTRE", "MAX_LEVELS", "MAX_PASSES", "support_levels", "strength_levels",
           "spread_passes", "on_line", "support", "kept", "seeds", "spread", "ink"]

_F32 = np.float32

#: A pixel is on its line when its skeleton point is closer than this (px).
BAND = 1.0
#: At most this many doubling levels (a reach of 63 px).
MAX_LEVELS = 5
#: At most this many spreading passes (brushes up to about 7 px wide reach their edge).
MAX_PASSES = 6
#: The score of "no seed".
_NONE = _F32(-1e9)


def support_levels(min_length):
    """Doubling levels K whose reach ``2^(K+1) - 1`` px covers ``min_length``
    px (0 for 1 px or less), at most :data:`MAX_LEVELS`."""
    m = float(min_length)
    if not (np.isfinite(m) and m >= 0):
        raise ValueError(f"min_length must be finite and >= 0; got {min_length!r}")
    if m <= 1.0:
        return 0
    return min(MAX_LEVELS, int(math.ceil(math.log2(m + 1.0))) - 1)


def spread_passes(size):
    """Spreading passes for a brush ``size`` px wide: ``ceil(sqrt(2) (size /
    2 + 0.5))``, at most :data:`MAX_PASSES`: 4-neighbour steps reach
    ``1 / sqrt(2)`` px per pass across a diagonal line, and the brush's
    anti-aliased edge ends half a pixel beyond the pixels next to the line."""
    s = float(size)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    return max(1, min(MAX_PASSES, int(math.ceil(math.sqrt(2.0) * (0.5 * s + 0.5) - 1e-9))))


def _planes(profiles):
    off = np.asarray(profiles.offset, _F32)
    d = np.asarray(profiles.direction, _F32)
    return off, d[..., 0], d[..., 1]


def on_line(profiles: Profiles, threshold=0.0, *, band=BAND, min_curvature=1e-4):
    """``(ok, on)`` bool (H, W): ``ok`` where a profile may draw (valid,
    ``height > threshold``, ``|curvature| >= min_curvature``), ``on`` where
    it also has its skeleton closer than ``band`` px."""
    off = np.asarray(profiles.offset, _F32)
    ok = (np.asarray(profiles.valid, bool) & (np.abs(profiles.curvature) >= min_curvature)
          & (np.asarray(profiles.height) > _F32(threshold)))
    return ok, ok & (np.abs(off) < _F32(band))


def _round(x):
    return np.floor(np.asarray(x, _F32) + _F32(0.5))


def _read(plane, rows, cols, dx, dy):
    """``plane`` at (x + dx, y + dy) from each pixel (row, col), for whole
    displacements ``dx``, ``dy`` (y up), clamped to the frame."""
    H, W = plane.shape
    r = np.clip(rows - dy, 0, H - 1).astype(np.intp)
    c = np.clip(cols + dx, 0, W - 1).astype(np.intp)
    return plane[r, c]


#: A pixel on its line is a *centre* when its skeleton point is closer than this (px).
CENTRE = 0.5


def support(profiles: Profiles, on, levels):
    """X (H, W) float32: the strongest height of the centre pixels (``on``
    and ``|offset| < CENTRE``) within reach along the tangent after
    ``levels`` doubling levels (module doc)."""
    H, W = on.shape
    off, dx, dy = _planes(profiles)
    tx, ty = -dy, dx                                  # the tangent (x right, y up)
    rows, cols = np.mgrid[0:H, 0:W]
    centre = on & (np.abs(off) < _F32(CENTRE))
    X = np.where(centre, np.asarray(profiles.height, _F32), 0).astype(_F32)
    for k in range(int(levels)):
        t = _F32(2 ** k)
        ux, uy = _round(t * tx), _round(t * ty)
        X = np.maximum(X, np.maximum(_read(X, rows, cols, ux, uy), _read(X, rows, cols, -ux, -uy)))
    return X


def strength_levels(min_length):
    """Doubling levels of the *Strong* search: :func:`support_levels` of
    ``min_length``, at least 2."""
    return max(2, support_levels(min_length))


def kept(profiles: Profiles, threshold=0.0, strong=0.0, *, levels=2, band=BAND,
         min_curvature=1e-4):
    """Bool (H, W): the pixels whose line the compositor keeps (module doc):
    confirmed, and ``X >= strong``, ``X > 0`` after ``levels`` doubling levels."""
    ok, on = on_line(profiles, threshold, band=band, min_curvature=min_curvature)
    X = support(profiles, on, levels)
    off, dx, dy = _planes(profiles)
    H, W = on.shape
    rows, cols = np.mgrid[0:H, 0:W]
    ux, uy = _round(off * dx), _round(off * dy)       # to the skeleton's pixel
    X_s = np.where(on, X, _read(X, rows, cols, ux, uy))   # a pixel on the line judges itself
    on_s = _read(on.astype(_F32), rows, cols, ux, uy) > 0.5
    return ok & (on | on_s) & ~(X_s < _F32(strong)) & (X_s > 0)


def seeds(profiles: Profiles, keep):
    """``(rx, ry, height)`` (H, W) float32: the skeleton offset of the kept
    pixels (x right, y up) and their height; all 0 elsewhere."""
    off, dx, dy = _planes(profiles)
    keep = np.asarray(keep, bool)
    return (np.where(keep, off * dx, 0).astype(_F32), np.where(keep, off * dy, 0).astype(_F32),
            np.where(keep, np.asarray(profiles.height, _F32), 0).astype(_F32))


def _score(rx, ry, h, radius):
    return np.where(h > 0, _F32(radius) - np.sqrt(rx * rx + ry * ry), _NONE).astype(_F32)


def _neighbour(a, dx, dy):
    """``a`` read at the neighbour (x + dx, y + dy) (y up: row - dy); 0 outside."""
    H, W = a.shape
    out = np.zeros_like(a)
    rs, cs = np.arange(H) - dy, np.arange(W) + dx
    okr, okc = (rs >= 0) & (rs < H), (cs >= 0) & (cs < W)
    out[np.ix_(okr, okc)] = a[np.ix_(rs[okr], cs[okc])]
    return out


def spread(seed, passes, radius):
    """``seed`` (the planes of :func:`seeds`) after ``passes`` spreading
    passes for brushes of ``radius`` px (module doc)."""
    cur = tuple(np.asarray(p, _F32) for p in seed)
    for _ in range(int(passes)):
        best = cur
        bs = _score(*cur, radius)
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = [_neighbour(p, dx, dy) for p in cur]
            has = (n[2] > 0).astype(_F32)
            cand = (n[0] + _F32(dx) * has, n[1] + _F32(dy) * has, n[2])
            cs = _score(*cand, radius)
            m = cs > bs
            best = tuple(np.where(m, c, b) for c, b in zip(cand, best))
            bs = np.where(m, cs, bs)
        cur = best
    return cur


def ink(profiles: Profiles, size=3.0, *, threshold=0.0, strong=0.0, min_length=0.0,
        opacity=1.0, levels=None, passes=None, filter_width=FILTER_WIDTH):
    """``(alpha, seed)``: the ink alpha (H, W) float32 the compositor draws
    for a layer (kept lines, round brushes of diameter ``size`` on the
    nearest skeleton point) and the spread seed planes ``(rx, ry, height)``
    (a pixel's colour is read at ``p + r``). ``levels`` defaults to
    :func:`strength_levels` of ``min_length``, ``passes`` to
    :func:`spread_passes` of ``size``."""
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    keep = kept(profiles, threshold, strong,
                levels=strength_levels(min_length) if levels is None else levels)
    radius = 0.5 * float(size)
    seed = spread(seeds(profiles, keep), spread_passes(size) if passes is None else passes, radius)
    rx, ry, h = seed
    cov = band_coverage(np.sqrt(rx * rx + ry * ry), size, filter_width)
    return (np.where(h > 0, cov, 0) * _F32(opacity)).astype(_F32), seed
