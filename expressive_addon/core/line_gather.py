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
enough (``height > threshold``) and its skeleton point is less than
``band`` (1) px away, as in :func:`lines.hysteresis`: these are the pixels
the line passes through. Whether its profile is curved enough
(``|curvature| >= min_curvature``) decides only whether the pixel may draw,
as the Python stage's brush weights decide it: a line is followed and
measured through its flatter pixels too (on the scan demo's Pencil sketch
valleys, at 1.2 % of the frame height, 46 % of the kept pixels are under
the curvature floor; requiring it on the line cut those lines into pieces
too short and too weak to be kept). A pixel further from its skeleton is
*confirmed* only when the pixel nearest to its skeleton point is on. A
profile whose maximum no pixel sits on is noise: on a scanned surface near
a silhouette, the weak depth-gradient bumps give
maxima that move by a pixel or more from one pixel to the next, which the
per-pixel ink drew as a thin second line along the contour.

**Following the line** (the gather form of hysteresis's *Strong* and
*Minimum Length*). Each pixel on the line links to the next pixel along it
on either side, and the links are composed by pointer jumping, so that
after K levels every pixel on the line knows how many line pixels lie
within ``2^K`` steps along the line on each side, and the strongest height
among them:

- **links** (level 0): from the pixel's skeleton point s (the line's
  centre) one pixel along the tangent T (the profile direction turned by
  90 degrees, x right and y up), the pixel nearest to ``s + T``, else to
  ``s + T + N``, else to ``s + T - N`` (N the profile direction), the first
  of them that is on the line (and is not the pixel itself). Stepping from
  the skeleton, not from the pixel, keeps the chain on the line's centre;
  the two side candidates keep it where T is not quite along the line (the
  profile direction of a crease need not be its normal: straight taps
  along T alone were measured to end a chain every 6 px on the scan demo's
  creases, the side candidates every 26 px). Each side's link carries
  ``(dx, dy, S, X)``: the step, 1 line pixel, and that pixel's *centre*
  height (a centre pixel is on the line and within half a pixel of its
  skeleton: the pixels hysteresis counts for a line's length; 0 for others);
- **jumping** (level k to k + 1): the pixel reads, at the end q of its
  level-k link, q's two level-k links, takes the one that goes on the same
  way (the larger dot product with its own step: a line's direction field
  may flip sign from one pixel to the next), and adds it: the step and S
  add up, X takes the maximum. A link that does not move (the line ended)
  adds nothing;
- **the decision**: with S the count of both sides plus the pixel itself,
  and X the strongest centre height among them, a pixel on the line is kept
  when ``S >= min(min_length, 2^K + 1) - 0.5``, ``X >= strong`` and
  ``X > 0``; a pixel off the line (but confirmed) takes the S and X of the
  pixel nearest to its skeleton point. With ``2^K >= min_length`` even the
  end pixels of a long enough line count it whole, so a line is kept or
  dropped as a whole, as with hysteresis. A line of maxima that each lie
  0.5-1 px off, alternating sides, has no centre pixel (X = 0) and is
  dropped, as hysteresis drops it (length 0): on a faceted sphere these
  drew a second ring 3 px inside the contour at 45 degrees.

K levels cost 4K + 6 reads (3 link candidates per side, 2 links at the end
of each side's link per level): ``K = ceil(log2(min_length))``, at least 2
and at most :data:`MAX_LEVELS` (a minimum length of 32 px; longer ones count
as 33).

Limits: a chain that misses a link (a gap of more than a pixel, a sharp
turn, a junction where the next pixel belongs to another line) ends there,
so a line broken that way is judged in pieces; chains that meet at a
junction count each other's pixels; two chains that run into each other
can count a stretch twice (a loop shorter than ``2^K`` counts its pixels
more than once, so a small closed speck may pass). Lines fading below
*Threshold* are cut there, as with hysteresis.

**Ink by the nearest skeleton** (the gather form of stamping). Every kept
pixel is a *seed*: its skeleton point (as the offset ``r = s - p`` from the
pixel, x right, y up) and its brush radius. Each pass reads the four
neighbours' seeds (outside the frame: none), moves each to this pixel
(``r + (dx, dy)``) and keeps the nearest (smallest ``|r|^2``, which is the
disk that reaches furthest past this pixel, since the radius is the
layer's; a tie keeps the current seed, then the first of +x, -x, +y, -y).
The compositor scores a seed once, its squared distance plus 1e9 where
there is none, so a pass costs four reads and 45 nodes (it took 88 when
it compared ``radius - |r|`` with the no-seed case apart). After P passes every pixel within P px (4-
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

from .brushes import FILTER_WIDTH, band_coverage, profile_gathered
from .lines import Profiles

__all__ = ["BAND", "CENTRE", "MAX_LEVELS", "MAX_PASSES", "chain_levels", "chain_reach",
           "spread_passes", "pencil_reach", "on_line", "chain", "kept", "seeds", "spread", "ink",
           "pencil", "airbrush_sigma", "airbrush"]

_F32 = np.float32

#: A pixel is on its line when its skeleton point is closer than this (px).
BAND = 1.0
#: At most this many pointer-jumping levels (a minimum length of up to 32 px).
MAX_LEVELS = 5
#: At most this many spreading passes (brushes up to about 7 px wide reach their edge).
MAX_PASSES = 6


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
    it is valid, ``height > threshold`` and has its skeleton closer than
    ``band`` px, curved enough or not (the pixels :func:`lines.hysteresis`
    follows)."""
    off = np.asarray(profiles.offset, _F32)
    high = np.asarray(profiles.valid, bool) & (np.asarray(profiles.height) > _F32(threshold))
    ok = high & (np.abs(profiles.curvature) >= min_curvature)
    return ok, high & (np.abs(off) < _F32(band))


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


def _links(profiles, on, centre_height):
    """Level-0 links ``[(dx, dy, S, X)] * 2`` (forward, backward) of every
    pixel on the line (module doc)."""
    H, W = on.shape
    off, dx, dy = _planes(profiles)
    tx, ty = -dy, dx
    rows, cols = np.mgrid[0:H, 0:W]
    onf = on.astype(_F32)
    rx, ry = off * dx, off * dy                       # to the skeleton point
    out = []
    for sign in (_F32(1), _F32(-1)):
        bx, by, got = np.zeros_like(rx), np.zeros_like(rx), np.zeros_like(rx)
        for side in (_F32(0), _F32(1), _F32(-1)):
            fx = _round(rx + sign * tx + side * dx)
            fy = _round(ry + sign * ty + side * dy)
            moved = ((fx * fx + fy * fy) > _F32(0.25)).astype(_F32)
            hit = _read(onf, rows, cols, fx, fy) * moved * (1 - got)
            bx += hit * fx
            by += hit * fy
            got += hit
        link = onf * got
        out.append([bx * link, by * link, link, link * _read(centre_height, rows, cols, bx, by)])
    return out


def chain(profiles: Profiles, on, levels):
    """``(S, X)`` (H, W) float32: the line pixels within ``2^levels`` steps
    along the line on both sides and the pixel itself, and the strongest
    centre height among them (module doc)."""
    H, W = on.shape
    off = np.asarray(profiles.offset, _F32)
    rows, cols = np.mgrid[0:H, 0:W]
    centre = on & (np.abs(off) < _F32(CENTRE))
    xc = np.where(centre, np.asarray(profiles.height, _F32), 0).astype(_F32)
    sides = _links(profiles, on, xc)
    for _ in range(int(levels)):
        new = []
        for px, py, S, X in sides:
            moved = ((px * px + py * py) > _F32(0.25)).astype(_F32)
            qa = [_read(a, rows, cols, px, py) for a in sides[0]]
            qb = [_read(a, rows, cols, px, py) for a in sides[1]]
            use_a = _F32(1) - ((qb[0] * px + qb[1] * py) > (qa[0] * px + qa[1] * py))
            c = [b * (1 - use_a) + a * use_a for a, b in zip(qa, qb)]
            new.append([px + moved * c[0], py + moved * c[1], S + moved * c[2],
                        np.maximum(X, moved * c[3])])
        sides = new
    S = sides[0][2] + sides[1][2] + on.astype(_F32)
    X = np.maximum(np.maximum(sides[0][3], sides[1][3]), xc)
    return S.astype(_F32), X.astype(_F32)


def chain_levels(min_length):
    """Pointer-jumping levels K for ``min_length`` px: ``ceil(log2(min_length))``,
    at least 2, at most :data:`MAX_LEVELS`."""
    m = float(min_length)
    if not (np.isfinite(m) and m >= 0):
        raise ValueError(f"min_length must be finite and >= 0; got {min_length!r}")
    need = int(math.ceil(math.log2(m))) if m > 1 else 0
    return max(2, min(MAX_LEVELS, need))


def chain_reach(levels):
    """The longest line (px) ``levels`` levels count from its end pixel."""
    return float(2 ** int(levels) + 1)


def kept(profiles: Profiles, threshold=0.0, strong=0.0, min_length=0.0, *, levels=None,
         band=BAND, min_curvature=1e-4):
    """Bool (H, W): the pixels whose line the compositor keeps (module doc):
    confirmed, long enough along the line and reaching ``strong`` (and a
    centre pixel). ``levels`` defaults to :func:`chain_levels` of
    ``min_length``."""
    if levels is None:
        levels = chain_levels(min_length)
    ok, on = on_line(profiles, threshold, band=band, min_curvature=min_curvature)
    S, X = chain(profiles, on, levels)
    off, dx, dy = _planes(profiles)
    H, W = on.shape
    rows, cols = np.mgrid[0:H, 0:W]
    ux, uy = _round(off * dx), _round(off * dy)       # to the skeleton's pixel
    S_s = np.where(on, S, _read(S, rows, cols, ux, uy))    # a pixel on the line judges itself
    X_s = np.where(on, X, _read(X, rows, cols, ux, uy))
    on_s = _read(on.astype(_F32), rows, cols, ux, uy) > 0.5
    need = _F32(min(float(min_length), chain_reach(levels)) - 0.5)
    return ok & (on | on_s) & ~(X_s < _F32(strong)) & (X_s > 0) & ~(S_s < need)


def seeds(profiles: Profiles, keep):
    """``(rx, ry, height)`` (H, W) float32: the skeleton offset of the kept
    pixels (x right, y up) and their height; all 0 elsewhere."""
    off, dx, dy = _planes(profiles)
    keep = np.asarray(keep, bool)
    return (np.where(keep, off * dx, 0).astype(_F32), np.where(keep, off * dy, 0).astype(_F32),
            np.where(keep, np.asarray(profiles.height, _F32), 0).astype(_F32))


def _score(rx, ry, h):
    """A seed's squared distance, plus 1e9 where there is no seed (``h <= 0``),
    in the compositor's order of operations."""
    pen = np.where(h > 0, _F32(0), _F32(1e9)).astype(_F32)
    return (ry * ry + (rx * rx + pen)).astype(_F32)


def _neighbour(a, dx, dy):
    """``a`` read at the neighbour (x + dx, y + dy) (y up: row - dy); 0 outside."""
    H, W = a.shape
    out = np.zeros_like(a)
    rs, cs = np.arange(H) - dy, np.arange(W) + dx
    okr, okc = (rs >= 0) & (rs < H), (cs >= 0) & (cs < W)
    out[np.ix_(okr, okc)] = a[np.ix_(rs[okr], cs[okc])]
    return out


def spread(seed, passes):
    """``seed`` (the planes of :func:`seeds`) after ``passes`` spreading
    passes (module doc): each pass moves the four neighbours' seeds to the
    pixel (``r + (dx, dy)``; a neighbour without a seed gives none) and keeps
    the nearest, the current one on a tie. The brush radius is one number per
    layer, so the nearest seed is the one whose disk reaches furthest."""
    cur = tuple(np.asarray(p, _F32) for p in seed)
    for _ in range(int(passes)):
        best = cur
        bs = _score(*cur)
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = [_neighbour(p, dx, dy) for p in cur]
            cand = (n[0] + _F32(dx), n[1] + _F32(dy), n[2])
            cs = _score(*cand)
            m = cs < bs
            best = tuple(np.where(m, c, b) for c, b in zip(cand, best))
            bs = np.minimum(cs, bs)
        cur = best
    return cur


def _spread_kept(profiles, threshold, strong, min_length, levels, passes, mark=None):
    """The kept lines' seeds after ``passes`` spreading passes; ``mark``
    (H, W, > 0), when given, is what a seed carries in place of its height."""
    keep = kept(profiles, threshold, strong, min_length, levels=levels)
    rx, ry, h = seeds(profiles, keep)
    if mark is not None:
        h = np.where(keep, np.asarray(mark, _F32), 0).astype(_F32)
    return spread((rx, ry, h), passes)


def ink(profiles: Profiles, size=3.0, *, threshold=0.0, strong=0.0, min_length=0.0,
        opacity=1.0, levels=None, passes=None, filter_width=FILTER_WIDTH):
    """``(alpha, seed)``: the ink alpha (H, W) float32 the compositor draws
    for a layer (kept lines, round brushes of diameter ``size`` on the
    nearest skeleton point) and the spread seed planes ``(rx, ry, height)``
    (a pixel's colour is read at ``p + r``). ``levels`` defaults to
    :func:`chain_levels` of ``min_length``, ``passes`` to
    :func:`spread_passes` of ``size``."""
    if not (np.isfinite(size) and size > 0):
        raise ValueError(f"size must be finite and > 0; got {size!r}")
    seed = _spread_kept(profiles, threshold, strong, min_length, levels,
                        spread_passes(size) if passes is None else passes)
    rx, ry, h = seed
    cov = band_coverage(np.sqrt(rx * rx + ry * ry), size, filter_width)
    return (np.where(h > 0, cov, 0) * _F32(opacity)).astype(_F32), seed


def pencil_reach(size, pencil_sigma):
    """How far (px) from its skeleton a pencil line of brush ``size`` and
    softness ``pencil_sigma`` draws: ``size / 2 + 2 pencil_sigma``."""
    return 0.5 * float(size) + 2.0 * float(pencil_sigma)


def pencil(profiles: Profiles, size=3.0, *, threshold=0.0, strong=0.0, min_length=0.0,
           height_scale=1.0, pencil_sigma=1.0, opacity=1.0, levels=None, passes=None):
    """``(alpha, seed)``: the pencil weight (eq. 8.1) the compositor draws for
    a layer: the kept lines' seeds spread as for :func:`ink` over
    :func:`pencil_reach`, and each pixel's cross-section weight
    (:func:`brushes.profile_gathered`) at its distance to the nearest
    skeleton point, with that line's height. ``passes`` defaults to
    :func:`spread_passes` of twice the reach."""
    reach = pencil_reach(size, pencil_sigma)
    seed = _spread_kept(profiles, threshold, strong, min_length, levels,
                        spread_passes(2 * reach) if passes is None else passes)
    rx, ry, h = seed
    has = h > 0
    near = Profiles(offset=np.sqrt(rx * rx + ry * ry).astype(_F32), height=h,
                    curvature=np.where(has, _F32(-1), _F32(0)), step=np.ones_like(h),
                    direction=np.zeros(h.shape + (2,), _F32), valid=has)
    alpha = profile_gathered(near, "pencil", size, height_scale=height_scale,
                             pencil_sigma=pencil_sigma, min_height=0.0, opacity=opacity)
    return alpha, seed


def airbrush_sigma(profiles: Profiles, sigma_scale=1.0, sigma_max=8.0):
    """The airbrush's cross-section width of each pixel's profile (as
    :func:`brushes.profile_gathered`): ``sigma_scale / sqrt(|p''|)`` clipped
    to [0.5, ``sigma_max``] (float32)."""
    with np.errstate(divide="ignore"):
        sig = _F32(sigma_scale) / np.sqrt(np.abs(np.asarray(profiles.curvature, _F32)))
    return np.clip(np.where(np.isfinite(sig), sig, _F32(sigma_max)), 0.5, sigma_max).astype(_F32)


def airbrush(profiles: Profiles, size=3.0, *, threshold=0.0, strong=0.0, min_length=0.0,
             sigma_scale=1.0, sigma_max=8.0, opacity=1.0, levels=None, passes=None):
    """``(alpha, seed)``: the airbrush weight the compositor draws for a
    layer, as :func:`pencil` draws the pencil: the kept lines' seeds, which
    carry their profile's width (:func:`airbrush_sigma`, at least 0.5 px, in
    place of the height: it marks a seed as well), spread over the brush
    (``passes`` defaults to :func:`spread_passes` of ``size``), and each
    pixel's cross-section weight at its distance to the nearest skeleton
    point with that width. Before, each pixel gathered its own profile's
    weight, so the airbrush stopped where the profiles end, inside the
    Python stage's splat."""
    seed = _spread_kept(profiles, threshold, strong, min_length, levels,
                        spread_passes(size) if passes is None else passes,
                        mark=airbrush_sigma(profiles, sigma_scale, sigma_max))
    rx, ry, s = seed
    has = s > 0
    # profile_gathered takes the width from the curvature: give it the one of that width
    curv = np.where(has, (_F32(sigma_scale) / np.maximum(s, _F32(0.5))) ** 2, 0).astype(_F32)
    near = Profiles(offset=np.sqrt(rx * rx + ry * ry).astype(_F32), height=has.astype(_F32),
                    curvature=curv, step=np.ones_like(s),
                    direction=np.zeros(s.shape + (2,), _F32), valid=has)
    alpha = profile_gathered(near, "airbrush", size, sigma_scale=sigma_scale, sigma_max=sigma_max,
                             min_height=0.0, min_curvature=0.0, opacity=opacity)
    return alpha, seed
