"""Lines as vectors: the implicit-brush lines of a layer traced into strokes.

Every pixel near a line already knows its sub-pixel skeleton point
(``pixel + offset * direction``, :func:`lines.skeleton_points`), the line's
direction (perpendicular to the profile direction theta) and, through the
brush that draws the raster layer, a width, an opacity and a colour. This
module chains those skeleton points into polylines (:class:`Stroke`), in
pure NumPy, with no bpy:

1. **Points.** The pixels whose own centre lies within ``band`` (0.5) px of
   their skeleton, with a profile the brush draws: about one per pixel of
   line, each at its sub-pixel skeleton point, not at its centre.
2. **Links.** Each point's tangent is the main axis of the skeleton
   points around it (:func:`_tangents`; the profile's own tangent where
   they are too few or not elongated). Each point has two ends, along its
   tangent and against it. Each end picks the nearest point ahead of it in
   a 5x5 window whose skeleton lies within ``max_across`` px of the tangent
   line and whose direction is within ``max_turn`` of its own; a link is
   kept only when the end it reaches picks it back (mutual). Every point
   then has at most two links: the links form chains and closed loops,
   walked by pointer jumping (:func:`_walk`).
3. **Merging fragments** (the rule, also in ``docs/lines.md``). Open
   chains lying along a longer chain (every point within ``absorb`` px,
   direction within ``bridge_angle``) and specks (shorter than ``speck`` px,
   every point within ``speck`` px of a longer chain) are dropped. Lines
   that cross or meet are not linked to each other (their directions
   differ, and the profile fit gives no skeleton at the junction itself: it
   is singular, thesis 7.2). Two chain ends (or a chain's own two ends,
   closing a loop) join when either (a) *aligned*: the gap is at most
   ``bridge`` px, their outward directions are opposite within
   ``bridge_angle``, each points at the other within it or they lie side by
   side (within ``near`` px across), and each is within max(``near``,
   gap / 4) of the other's tangent line; or (b) *a kink*: within ``near`` px
   of each other, directions opposite within ``kink_angle``. The
   best-aligned pairs are joined first (aligned before kinks), each end
   once. At a crossing the straight continuation wins, so each line goes on
   through the crossing as one path; at a T the stem ends at the bar, and
   the bar stays one path.
4. **Smoothing and simplification.** Positions are smoothed along each
   chain (``smooth`` passes of a [1 2 1] / 4 filter: the pixel staircase of
   point-sampled passes goes, a circle of radius R shrinks by about
   ``smooth / (4 R)`` px), then simplified by Douglas-Peucker, all chains at
   once: a vertex is dropped when the polyline without it stays within
   ``tolerance`` (0.25 px) of every point, in position and in half-width;
   opacity and colour are kept within ``attribute_tolerance`` (0.05).
   With ``spread`` > 0 (default 0) each stroke's half-width grows by
   ``spread`` times the RMS distance of its skeleton points from the
   smoothed line, across it (one value per stroke): the raster layer draws a brush on
   every skeleton point, so their scatter makes the line it draws wider
   than the brush (see ``docs/lines.md`` for what it does to the IoU).

Coordinates of strokes are the frame's pixel coordinates as SVG reads them:
x right, y down, the image's top-left corner at (0, 0), so the centre of
pixel (row r, column c) is (c + 0.5, r + 0.5). Width is in pixels (the
stroke's full width), opacity in [0, 1], colour display-referred RGB.

Speed: vectorised over points (no Python loop over points or chains but
the greedy pairing of the candidate joins, a few hundred per frame, and the
construction of the :class:`Stroke` objects). At 1920x1080 on the scan and
relief demos a layer traces in 0.015-0.15 s on one core of a shared 2-core
machine (``benchmarks/vector.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import lines as _lines

__all__ = ["Stroke", "LayerStrokes", "TraceSettings", "line_points", "trace_profiles",
           "trace_layer", "brush_attributes", "raster_components", "raster_min_paths",
           "DEFAULT_TOLERANCE"]

_F32 = np.float32

#: Default simplification tolerance in pixels.
DEFAULT_TOLERANCE = 0.25


@dataclass
class Stroke:
    """One traced polyline. ``points`` (n, 2) float32 frame pixel coordinates
    (x right, y down, pixel centres at +0.5); ``width`` (n,) px; ``opacity``
    (n,) in [0, 1]; ``color`` (n, 3) display RGB; ``closed``: the last point
    joins the first."""

    points: np.ndarray
    width: np.ndarray
    opacity: np.ndarray
    color: np.ndarray
    closed: bool = False

    def __len__(self):
        return len(self.points)

    @property
    def length(self):
        p = self.points
        if len(p) < 2:
            return 0.0
        if self.closed:
            p = np.concatenate((p, p[:1]))
        return float(np.hypot(*np.diff(p, axis=0).T).sum())


@dataclass
class LayerStrokes:
    """The strokes of one line layer on one frame of ``size`` = (W, H) px.
    ``opacity`` is the layer's own opacity (applied to the whole group)."""

    name: str
    size: tuple
    strokes: list = field(default_factory=list)
    opacity: float = 1.0
    mode: str = "ink"

    @property
    def vertex_count(self):
        return int(sum(len(s) for s in self.strokes))


@dataclass
class TraceSettings:
    """Tracing parameters (see the module docstring); all lengths in pixels."""

    band: float = 0.5
    max_across: float = 0.75
    max_turn: float = 40.0            # degrees
    bridge: float = 9.0               # 2k + 1 px: the singular gap at a junction
    bridge_angle: float = 30.0        # degrees
    near: float = 1.5                 # ends side by side within this join (a step, a kink)
    kink_angle: float = 60.0          # degrees: ends within `near` px turning up to this join
    speck: float = 2.5                # a chain shorter than this near a longer one is dropped
    absorb: float = 1.5               # a chain along a longer one within this is dropped
    smooth: float = 2.0               # sigma (px) of the smoothing along the chain
    spread: float = 0.0               # half-width += spread x RMS of the points about the line
    tolerance: float = DEFAULT_TOLERANCE
    attribute_tolerance: float = 0.05

    def validate(self):
        for name in ("band", "max_across", "bridge", "near", "absorb", "speck", "smooth", "spread",
                     "tolerance",
                     "attribute_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"trace setting {name} must be a finite number >= 0; got {v!r}")
        for name in ("max_turn", "bridge_angle", "kink_angle"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= 90):
                raise ValueError(f"trace setting {name} must be in [0, 90] degrees; got {v!r}")
        return self


# ---------------------------------------------------------------------------
# points


def line_points(profiles, *, band=0.5, min_height=0.0, min_curvature=1e-4):
    """The pixels that give a point of the traced lines: valid profile,
    ``|offset| <= band``, curvature at least ``min_curvature`` and height
    over ``min_height`` (the pixels the brush draws from). Returns
    ``(idx, xy, tangent)``: flat pixel indices (n,), skeleton points (n, 2)
    float32 in frame coordinates (x right, y down, pixel centres at +0.5)
    and unit tangents (n, 2) in the same axes."""
    off = np.asarray(profiles.offset, _F32)
    H, W = off.shape
    ok = np.asarray(profiles.valid, bool) & (np.abs(off) <= _F32(band))
    ok &= np.abs(np.asarray(profiles.curvature, _F32)) >= _F32(min_curvature)
    ok &= np.asarray(profiles.height, _F32) > _F32(min_height)
    idx = np.flatnonzero(ok)
    o = off.reshape(-1)[idx]
    d = np.asarray(profiles.direction, _F32).reshape(-1, 2)[idx]
    tx, ty = d[:, 0], d[:, 1]                      # theta, x right, y up
    rows = (idx // W).astype(_F32)
    cols = (idx % W).astype(_F32)
    xy = np.empty((idx.size, 2), _F32)
    xy[:, 0] = cols + o * tx + _F32(0.5)
    xy[:, 1] = rows - o * ty + _F32(0.5)
    # theta in (x right, y down) is (tx, -ty); the tangent is perpendicular to it
    tan = np.empty((idx.size, 2), _F32)
    tan[:, 0] = ty
    tan[:, 1] = tx
    n = np.hypot(tan[:, 0], tan[:, 1])
    good = np.isfinite(n) & (n > 1e-6) & np.all(np.isfinite(xy), axis=1)
    if not good.all():
        idx, xy, tan, n = idx[good], xy[good], tan[good], n[good]
    tan /= n[:, None]
    return idx, xy, tan


# ---------------------------------------------------------------------------
# neighbours, tangents and links


def _dedupe(idx, xy, tan, shape, radius=0.35, cos_turn=0.77):
    """Drop the second of two neighbouring points whose skeleton points
    coincide (within ``radius`` px, directions parallel): a skeleton on the
    boundary between two pixels is found by both. Returns a keep mask."""
    H, W = shape
    n = idx.size
    slot = np.full((H + 2) * (W + 2), -1, np.int32)
    rows = idx // W
    cols = idx % W
    pad = (rows + 1) * (W + 2) + cols + 1
    slot[pad] = np.arange(n, dtype=np.int32)
    drop = np.zeros(n, bool)
    r2 = _F32(radius * radius)
    for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):   # later neighbours in row-major order
        j = slot[pad + dr * (W + 2) + dc]
        m = np.flatnonzero(j >= 0)
        jm = j[m]
        d = xy[jm] - xy[m]
        close = (d * d).sum(1) <= r2
        close &= np.abs((tan[m] * tan[jm]).sum(1)) >= _F32(cos_turn)
        close &= ~drop[m]
        drop[jm[close]] = True
    return ~drop


_WINDOW = np.array([(dr, dc) for dr in range(-2, 3) for dc in range(-2, 3) if dr or dc], np.int64)


def _pairs(idx, shape):
    """Every ordered pair ``(I, J)`` of distinct points whose pixels are
    within a 5x5 window of each other (int arrays, grouped by I)."""
    H, W = shape
    n = idx.size
    Wp = W + 4
    slot = np.full((H + 4) * Wp, -1, np.int32)
    pad = (idx // W + 2) * Wp + idx % W + 2
    slot[pad] = np.arange(n, dtype=np.int32)
    j = slot[pad[:, None] + (_WINDOW[:, 0] * Wp + _WINDOW[:, 1])[None, :]]
    I, k = np.nonzero(j >= 0)
    return I, j[I, k].astype(np.int64)


def _tangents(xy, tan, I, J, radius=2.25, cos_same=0.7):
    """Unit tangents from the skeleton points themselves: the main axis of
    the second moments of the neighbours within ``radius`` px (directions
    within 45 degrees, so a crossing line does not count), where there are
    at least two and they are clearly elongated; the profile's own tangent
    (perpendicular to theta) elsewhere, and for the sign. The profile
    direction of ridges and valleys (the principal direction) need not be
    perpendicular to the line in the image: linking along it alone breaks
    oblique lines into pieces."""
    n = len(xy)
    d = (xy[J] - xy[I]).astype(np.float64)
    ok = ((d * d).sum(1) <= radius * radius) & (np.abs((tan[I] * tan[J]).sum(1)) >= cos_same)
    I, d = I[ok], d[ok]
    a = np.bincount(I, d[:, 0] * d[:, 0], n)
    b = np.bincount(I, d[:, 0] * d[:, 1], n)
    c = np.bincount(I, d[:, 1] * d[:, 1], n)
    cnt = np.bincount(I, minlength=n)
    aniso = np.sqrt((a - c) ** 2 + 4 * b * b) / np.maximum(a + c, 1e-12)
    ang = 0.5 * np.arctan2(2 * b, a - c)
    g = np.stack((np.cos(ang), np.sin(ang)), 1).astype(_F32)
    g *= np.where((g * tan).sum(1) < 0, _F32(-1), _F32(1))[:, None]
    use = (cnt >= 2) & (aniso >= 0.5)
    return np.where(use[:, None], g, tan)


def _links(xy, tan, I, J, s):
    """Mutual nearest-ahead links: (n, 2) int array, column 0 the link of the
    end against the tangent, column 1 the end along it (-1: none)."""
    n = len(xy)
    d = xy[J] - xy[I]
    t = tan[I]
    along = d[:, 0] * t[:, 0] + d[:, 1] * t[:, 1]
    across = d[:, 0] * t[:, 1] - d[:, 1] * t[:, 0]
    par = np.abs(t[:, 0] * tan[J, 0] + t[:, 1] * tan[J, 1])
    ok = ((np.abs(across) <= _F32(s.max_across)) & (par >= _F32(np.cos(np.radians(s.max_turn))))
          & (np.abs(along) > _F32(1e-3)))
    I, J, along, across = I[ok], J[ok], along[ok], across[ok]
    sc = (along * along + 4 * across * across).astype(np.float64)     # < 16 in the window
    key = 2 * I + (along > 0)
    o = np.argsort(key * 16.0 + sc, kind="stable")
    ks = key[o]
    first = np.ones(ks.size, bool)
    first[1:] = ks[1:] != ks[:-1]
    best = np.full(2 * n, -1, np.int64)
    best[ks[first]] = J[o[first]]
    best = best.reshape(n, 2)
    # mutual: the end of j that faces i must pick i
    links = np.full((n, 2), -1, np.int64)
    for e in (0, 1):
        i = np.flatnonzero(best[:, e] >= 0)
        j = best[i, e]
        back = xy[i] - xy[j]
        ej = ((back[:, 0] * tan[j, 0] + back[:, 1] * tan[j, 1]) > 0).astype(np.int64)
        mutual = best[j, ej] == i
        links[i[mutual], e] = j[mutual]
    return links


@dataclass
class _Chains:
    """Chains of points, flat: ``order`` the point indices chain after
    chain, chain k is ``order[starts[k]:starts[k] + lens[k]]``."""

    order: np.ndarray
    starts: np.ndarray
    lens: np.ndarray
    closed: np.ndarray

    def __len__(self):
        return len(self.lens)

    def heads(self):
        return self.order[self.starts]

    def tails(self):
        return self.order[self.starts + self.lens - 1]

    def chain_of(self, n):
        """Chain index of every point (-1: in none) of ``n`` points."""
        out = np.full(n, -1, np.int64)
        out[self.order] = np.repeat(np.arange(len(self.lens)), self.lens)
        return out

    def select(self, keep):
        keep = np.asarray(keep, bool)
        lens = self.lens[keep]
        starts = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
        mask = np.repeat(keep, self.lens)
        return _Chains(self.order[mask], starts, lens, self.closed[keep])


def _jump(ptr):
    """Pointer jumping: follow ``ptr`` (self-loops at the roots) to the root
    of every node; returns (root, steps to it)."""
    far = ptr.copy()
    steps = (far != np.arange(far.size)).astype(np.int64)
    act = np.flatnonzero(far[far] != far)
    while act.size:
        f = far[act]
        steps[act] += steps[f]
        far[act] = far[f]
        f = far[act]
        act = act[far[f] != f]
    return far, steps


def _walk(links):
    """The chains and loops of a symmetric link graph of degree <= 2
    (:class:`_Chains`), vectorised: node ``2 i + s`` is "at point i, leaving
    through its link s"; its successor is the next point's node leaving
    through the other link, so each chain is a path of nodes in each
    direction (a loop a cycle). Pointer jumping finds the loops (and their
    lowest node, where they are cut), then each node's tail and rank; of
    the two directions of a chain the one with the lower tail (loops: lowest
    node) is kept."""
    n = len(links)
    N = 2 * n
    if n == 0:
        z = np.zeros(0, np.int64)
        return _Chains(z, z, z, np.zeros(0, bool))
    j = links.reshape(-1)
    has = np.flatnonzero(j >= 0)
    i = has // 2
    jj = j[has]
    back = np.where(links[jj, 0] == i, 0, 1)
    succ = np.full(N, -1, np.int64)
    succ[has] = 2 * jj + 1 - back
    # loops: nodes whose successors never end; their lowest node
    nodes = np.arange(N)
    nxt = succ.copy()
    low = nodes.copy()
    for _ in range(int(np.ceil(np.log2(N))) + 2):
        live = np.flatnonzero(nxt >= 0)
        if live.size == 0:
            break
        low[live] = np.minimum(low[live], low[nxt[live]])
        nxt[live] = nxt[nxt[live]]
    cyc = nxt >= 0
    if cyc.any():
        cut = cyc & (succ >= 0)
        cut[cut] = succ[cut] == low[cut]
        succ[cut] = -1
    ptr = np.where(succ >= 0, succ, nodes)
    tail, rank = _jump(ptr)
    tkey = np.where(cyc, low, tail)
    keep = np.flatnonzero(tkey < tkey[nodes ^ 1])  # one direction of each chain
    k = keep[np.argsort(tkey[keep] * (N + 1) + (N - rank[keep]), kind="stable")]
    tk = tkey[k]
    first = np.ones(k.size, bool)
    first[1:] = tk[1:] != tk[:-1]
    starts = np.flatnonzero(first)
    lens = np.diff(np.append(starts, k.size))
    closed = cyc[k[starts]] & (lens > 2)
    return _Chains(k // 2, starts.astype(np.int64), lens.astype(np.int64), closed)


def _absorb(ch, xy, tan, I, J, s):
    """Drop the open chains lying along a longer one: every point within
    ``s.absorb`` px of a point of a longer chain whose direction agrees
    within ``s.bridge_angle`` (side detections of one line, which the
    raster draws as one). Returns the kept chains."""
    if s.absorb <= 0 or len(ch) == 0:
        return ch
    n = len(xy)
    own = ch.chain_of(n)
    ln = np.append(ch.lens, 0)
    oi, oj = own[I], own[J]
    d = xy[J] - xy[I]
    ok = (oi >= 0) & (oj >= 0) & (oi != oj)
    ok &= (d * d).sum(1) <= _F32(s.absorb ** 2)
    ok &= np.abs((tan[I] * tan[J]).sum(1)) >= _F32(np.cos(np.radians(s.bridge_angle)))
    ok &= (ln[oj] > ln[oi]) | ((ln[oj] == ln[oi]) & (oj < oi))
    covered = np.zeros(n, bool)
    covered[I[ok]] = True
    full = np.bincount(own[own >= 0], covered[own >= 0], len(ch)) >= ch.lens
    # specks: chains under `speck` px long with every point within `speck` px
    # of a longer chain, whatever its direction (a blot on that line)
    if s.speck > 0:
        p = xy[ch.order].astype(np.float64)
        seg = np.hypot(*np.diff(p, axis=0).T)
        seg[(ch.starts + ch.lens - 1)[:-1]] = 0             # no segment between chains
        arc = np.add.reduceat(np.append(seg, 0), ch.starts) if len(seg) else np.zeros(len(ch))
        arc = np.where(ch.lens > 1, arc, 0.0)
        short = np.append(arc < s.speck, False)
        near = (oi >= 0) & (oj >= 0) & (oi != oj) & short[oi] & ~short[oj]
        near &= (d * d).sum(1) <= _F32(s.speck ** 2)
        cov2 = np.zeros(n, bool)
        cov2[I[near]] = True
        full |= np.bincount(own[own >= 0], cov2[own >= 0], len(ch)) >= ch.lens
    return ch.select(~(full & ~ch.closed))


def _end_dirs(ch, xy, tan):
    """Positions (m, 2) and outward unit directions (m, 2) of the two ends
    of every chain, end 2k at its head, 2k + 1 at its tail: along the last
    three links of chains of four points or more, else the point's tangent
    turned outward."""
    L = ch.lens
    m = np.minimum(3, L - 1)
    h, t = ch.heads(), ch.tails()
    h_in = ch.order[ch.starts + m]
    t_in = ch.order[ch.starts + L - 1 - m]
    P = np.stack((xy[h], xy[t]), 1).reshape(-1, 2).astype(np.float64)
    chord = np.stack((xy[h] - xy[h_in], xy[t] - xy[t_in]), 1).reshape(-1, 2).astype(np.float64)
    tg = np.stack((tan[h], tan[t]), 1).reshape(-1, 2).astype(np.float64)
    Ls = np.repeat(L, 2)
    sgn = np.where((tg * chord).sum(1) < 0, -1.0, 1.0)
    sgn[Ls == 1] = np.tile([-1.0, 1.0], len(L))[Ls == 1]
    cn = np.hypot(chord[:, 0], chord[:, 1])
    D = np.where(((Ls >= 4) & (cn > 1e-6))[:, None], chord / np.maximum(cn, 1e-6)[:, None],
                 tg * sgn[:, None])
    return P, D / np.maximum(np.hypot(D[:, 0], D[:, 1]), 1e-9)[:, None]


def _bridge(ch, links, xy, tan, s, alive):
    """Join chain ends across junction gaps and short breaks (the rule of
    the module docstring). Returns the new chains (of the ``alive``
    points)."""
    opened = np.flatnonzero(~ch.closed)
    if opened.size == 0 or s.bridge <= 0:
        return ch
    sub = ch.select(~ch.closed)
    P, D = _end_dirs(sub, xy, tan)
    owner = np.repeat(np.arange(len(sub)), 2)
    m = len(P)
    G = float(s.bridge)
    cosa = np.cos(np.radians(s.bridge_angle))
    # candidate pairs: ends within G px (grid of G px cells)
    cell = np.floor(P / G).astype(np.int64)
    key = cell[:, 0] * 1_000_003 + cell[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    cand_i, cand_j = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            k2 = (cell[:, 0] + dx) * 1_000_003 + (cell[:, 1] + dy)
            lo = np.searchsorted(ks, k2, "left")
            hi = np.searchsorted(ks, k2, "right")
            cnt = hi - lo
            if cnt.sum() == 0:
                continue
            i = np.repeat(np.arange(m), cnt)
            start = np.repeat(lo, cnt)
            within = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            j = order[start + within]
            keep = i < j
            cand_i.append(i[keep])
            cand_j.append(j[keep])
    if not cand_i:
        return ch
    i = np.concatenate(cand_i)
    j = np.concatenate(cand_j)
    own_i = owner[i]
    own_j = owner[j]
    same = own_i == own_j
    v = P[j] - P[i]
    dist = np.hypot(v[:, 0], v[:, 1])
    u = v / np.maximum(dist, 1e-9)[:, None]
    face_i = (D[i] * u).sum(1)
    face_j = -(D[j] * u).sum(1)
    agree = -(D[i] * D[j]).sum(1)
    lat_i = np.abs(v[:, 0] * D[i, 1] - v[:, 1] * D[i, 0])       # j's end off i's line
    lat_j = np.abs(v[:, 0] * D[j, 1] - v[:, 1] * D[j, 0])
    cos_kink = np.cos(np.radians(s.kink_angle))
    # (a) aligned: tangents agree, each end points at the other, or the ends
    #     are side by side within `near` px across (a step in the line)
    side = ((np.maximum(lat_i, lat_j) <= s.near)
            & (np.minimum((D[i] * v).sum(1), -(D[j] * v).sum(1)) >= -s.near))
    fi = np.where(side, np.maximum(face_i, cosa), face_i)
    fj = np.where(side, np.maximum(face_j, cosa), face_j)
    aligned = (dist <= G) & (agree >= cosa) & (fi >= cosa) & (fj >= cosa)
    aligned &= np.maximum(lat_i, lat_j) <= np.maximum(s.near, 0.25 * dist)   # not a side jog
    # (b) a kink: ends within `near` px whose tangents agree within kink_angle
    kink = ~aligned & (dist <= s.near) & (agree >= cos_kink)
    ok = (aligned | kink) & (~same | (sub.lens[own_i] >= 4))     # own two ends: a loop
    if not ok.any():
        return ch
    cost = np.where(aligned, 3.0 - fi - fj - agree, 3.0 + (1.0 - agree)) + dist / G
    i, j, cost = i[ok], j[ok], cost[ok]
    order = np.argsort(cost, kind="stable")
    used = np.zeros(m, bool)
    partner = np.full(m, -1, np.int64)
    # union-find over chains so that a chain closes at most once
    parent = list(range(len(sub)))

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    closes = set()
    own = owner.tolist()
    for a, b in zip(i[order].tolist(), j[order].tolist()):
        if used[a] or used[b]:
            continue
        ra, rb = root(own[a]), root(own[b])
        if ra == rb:
            if ra in closes:
                continue
            closes.add(ra)        # joining ends of one (merged) chain closes it
        else:
            parent[ra] = rb
            if ra in closes:
                closes.add(rb)
        used[a] = used[b] = True
        partner[a], partner[b] = b, a
    if not used.any():
        return ch
    # join at point level: each joined end's point links to its partner's
    # point through a free link, then the chains are walked again
    links = links.copy()
    pt = np.stack((sub.heads(), sub.tails()), 1).reshape(-1)
    for e in np.flatnonzero(partner >= 0).tolist():
        p, q = pt[e], pt[partner[e]]
        links[p, 0 if links[p, 0] < 0 else 1] = q
    new = _walk(links)
    return new.select(alive[new.heads()])


# ---------------------------------------------------------------------------
# smoothing and simplification


def _smooth(xy, ch, sigma):
    """Positions along every chain smoothed at once (see the module
    docstring); open chains keep their end points. Returns (N, 2) float64
    in the order of ``ch.order``."""
    p = xy[ch.order].astype(np.float64)
    if sigma <= 0 or p.size == 0:
        return p
    N = len(p)
    k = np.arange(N)
    prev = k - 1
    nxt = k + 1
    s0 = ch.starts
    e = ch.starts + ch.lens - 1
    cl = ch.closed
    prev[s0] = np.where(cl, e, s0)
    nxt[e] = np.where(cl, s0, e)
    fixed = np.zeros(N, bool)
    fixed[s0[~cl]] = True
    fixed[e[~cl]] = True
    # Gaussian of sigma px along the chain (binomial passes of variance 1/2),
    # "twiced" (2 G - G G): flat response to second order at low frequencies,
    # so curves keep their radius, corners round off by about sigma / 2.
    n_pass = max(1, int(round(2 * float(sigma) ** 2)))

    inner = np.ones(N, bool)
    inner[s0] = False
    inner[e] = False
    ends = np.flatnonzero(~inner & ~fixed)           # loop ends: wrap around

    def blur(a):
        for _ in range(n_pass):
            b = np.empty_like(a)
            b[1:-1] = 0.25 * (a[:-2] + a[2:]) + 0.5 * a[1:-1]
            b[ends] = 0.25 * (a[prev[ends]] + a[nxt[ends]]) + 0.5 * a[ends]
            b[fixed] = a[fixed]
            a = b
        return a

    g = blur(p)
    return 2 * g - blur(g)


def _seg_argmax(vals, first, cnt):
    """Index of the (first) largest value of each segment
    ``vals[first[k]:first[k] + cnt[k]]`` (every cnt > 0) and the values."""
    mx = np.maximum.reduceat(vals, first)
    pos = np.arange(vals.size)
    cand = np.where(vals >= np.repeat(mx, cnt), pos, vals.size)
    return np.minimum.reduceat(cand, first), mx


def _simplify(pts, attrs, ch, tol, atol):
    """Douglas-Peucker on every chain at once. ``pts`` (N, 2), ``attrs``
    (N, A) with their own tolerances ``atol`` (A,) (one tol unit of error
    at atol). Returns a bool mask of the kept points."""
    N = len(pts)
    keep = np.zeros(N, bool)
    if N == 0:
        return keep
    s0 = ch.starts
    e = ch.starts + ch.lens - 1
    keep[s0] = True
    keep[e] = True
    big = ch.lens >= 3
    op = big & ~ch.closed
    A = [s0[op]]
    B = [e[op]]
    cl = np.flatnonzero(big & ch.closed)
    if cl.size:
        # a loop is split at the point farthest from its start, which is kept
        # (the closing segment e -> s0 is a straight edge between kept points)
        cs, cn = s0[cl], ch.lens[cl]
        inner = np.repeat(cs, cn) + np.arange(cn.sum()) - np.repeat(np.cumsum(cn) - cn, cn)
        d = np.hypot(*(pts[inner] - pts[np.repeat(cs, cn)]).T)
        first = np.concatenate(([0], np.cumsum(cn)[:-1]))
        f, _ = _seg_argmax(d, first, cn)
        f = inner[f]
        keep[f] = True
        A += [cs, f]
        B += [f, e[cl]]
    A = np.concatenate(A)
    B = np.concatenate(B)
    tol = float(tol)
    atol = np.asarray(atol, np.float64)
    # only the attributes that vary anywhere can exceed their tolerance
    var = np.flatnonzero(np.ptp(attrs, axis=0) > 0) if len(attrs) else np.zeros(0, np.int64)
    scaled = [attrs[:, c] * (tol / atol[c]) for c in var.tolist()]
    px, py = pts[:, 0], pts[:, 1]
    while A.size:
        cnt = B - A - 1
        sel = cnt > 0
        A, B, cnt = A[sel], B[sel], cnt[sel]
        if A.size == 0:
            break
        first = np.concatenate(([0], np.cumsum(cnt)[:-1]))
        inner = np.repeat(A + 1 - first, cnt) + np.arange(cnt.sum())
        a = np.repeat(A, cnt)
        b = np.repeat(B, cnt)
        ax, ay = px[a], py[a]
        abx, aby = px[b] - ax, py[b] - ay
        qx, qy = px[inner] - ax, py[inner] - ay
        L2 = abx * abx + aby * aby
        t = np.clip((qx * abx + qy * aby) / np.maximum(L2, 1e-12), 0, 1)
        qx -= t * abx
        qy -= t * aby
        err = np.sqrt(qx * qx + qy * qy)
        if scaled:
            ti = (inner - a) / (b - a)
            for v in scaled:
                va = v[a]
                np.maximum(err, np.abs(v[inner] - va - ti * (v[b] - va)), out=err)
        top, emax = _seg_argmax(err, first, cnt)
        split = emax > tol
        mid = inner[top[split]]
        keep[mid] = True
        A = np.concatenate((A[split], mid))
        B = np.concatenate((mid, B[split]))
    return keep


# ---------------------------------------------------------------------------
# brush attributes


def brush_attributes(spec, profiles, idx, inp=None):
    """Width (px), opacity and colour (n, 3) at the pixels ``idx`` of a layer
    ``spec`` (:class:`line_layers.LayerSpec`), as its brush draws them:

    width    the brush size (times the resolution's ``pixel_scale``), times
             ``clip(height / height_scale)`` when *Size Follows Strength*;
    opacity  ink and airbrush 1; pencil ``clip(height / height_scale)``
             (the weight lambda, eq. 8.2); the layer's own opacity is kept
             apart (:attr:`LayerStrokes.opacity`);
    colour   fixed, the ramp from ``threshold`` to full strength, or the
             render's colour at the skeleton point (bilinear, as the brush).
    Paper, interruptions, colour jitter and wobble are noise on the raster
    and are not traced."""
    ref = spec.reference_height
    px = 1.0 if inp is None else float(inp.pixel_scale)
    h = np.asarray(profiles.height, _F32).reshape(-1)[idx]
    n = idx.size
    width = np.full(n, _F32(spec.size * px), _F32)
    strength = np.clip(h / _F32(ref), 0, 1).astype(_F32)
    if spec.scale_with_height:
        width *= strength
    opacity = strength.copy() if spec.mode == "pencil" else np.ones(n, _F32)
    if spec.color_source == "RAMP":
        lo = float(spec.threshold) * ref
        t = np.clip((h - lo) / max(ref - lo, 1e-12), 0, 1)[:, None]
        c0 = np.asarray(spec.ramp_low, _F32)
        c1 = np.asarray(spec.ramp_high, _F32)
        color = (c0 + t * (c1 - c0)).astype(_F32)
    elif spec.color_source == "RENDER" and inp is not None and inp.color is not None:
        H, W = profiles.offset.shape
        sc, sr = _lines.skeleton_points(profiles)
        sr = np.nan_to_num(sr.reshape(-1)[idx])
        sc = np.nan_to_num(sc.reshape(-1)[idx])
        ci = np.asarray(inp.color, _F32)
        color = np.stack([_lines._bilinear(np.pad(np.nan_to_num(ci[..., ch]), 1, mode="edge"), sr, sc)
                          for ch in range(3)], -1).astype(_F32)
        color = np.clip(color, 0, 1)
    else:
        color = np.broadcast_to(np.asarray(spec.color, _F32), (n, 3)).copy()
    return width, opacity, color


# ---------------------------------------------------------------------------
# entry points


def trace_profiles(profiles, *, width=1.0, opacity=1.0, color=(0.0, 0.0, 0.0), settings=None,
                   min_height=0.0, attributes=None):
    """Strokes (list of :class:`Stroke`) of the lines of ``profiles``.

    width, opacity, color : constants for every vertex, unless
        ``attributes(idx)`` is given: a function of the flat pixel indices of
        the points returning (width (n,), opacity (n,), colour (n, 3)).
    settings : :class:`TraceSettings` (default: the documented defaults).
    min_height : points need a profile height above it (the layer's
        threshold).
    """
    s = (settings or TraceSettings()).validate()
    shape = profiles.offset.shape
    idx, xy, tan = line_points(profiles, band=s.band, min_height=min_height)
    if idx.size == 0:
        return []
    if attributes is not None:
        w, a, c = attributes(idx)
    else:
        w = np.full(idx.size, _F32(width), _F32)
        a = np.full(idx.size, _F32(opacity), _F32)
        c = np.broadcast_to(np.asarray(color, _F32), (idx.size, 3))
    attrs = np.concatenate((np.asarray(w, np.float64)[:, None] * 0.5,
                            np.asarray(a, np.float64)[:, None],
                            np.asarray(c, np.float64).reshape(-1, 3)), axis=1)
    keep = _dedupe(idx, xy, tan, shape)
    idx, xy, tan, attrs = idx[keep], xy[keep], tan[keep], attrs[keep]
    I, J = _pairs(idx, shape)
    tan = _tangents(xy, tan, I, J)
    links = _links(xy, tan, I, J, s)
    ch = _walk(links)
    ch = _absorb(ch, xy, tan, I, J, s)
    alive = np.zeros(len(xy), bool)
    alive[ch.order] = True
    ch = _bridge(ch, links, xy, tan, s, alive)
    pts = _smooth(xy, ch, s.smooth)
    at = attrs[ch.order]
    if s.spread > 0 and len(pts):
        # the raster draws a brush on every skeleton point: their spread about
        # the smoothed line (RMS over the stroke, one value per stroke so that
        # a constant width stays constant) widens the line it draws
        dev = xy[ch.order].astype(np.float64) - pts
        t = tan[ch.order].astype(np.float64)
        across = dev[:, 0] * t[:, 1] - dev[:, 1] * t[:, 0]        # not along the line
        var = np.add.reduceat(across * across, ch.starts) / ch.lens
        at = at.copy()
        at[:, 0] += s.spread * np.repeat(np.sqrt(var), ch.lens)
    atol = np.array([s.tolerance] + [s.attribute_tolerance] * 4)
    keep = _simplify(pts, at, ch, s.tolerance, atol)
    out = []
    for s0, ln, cl in zip(ch.starts.tolist(), ch.lens.tolist(), ch.closed.tolist()):
        k = np.flatnonzero(keep[s0:s0 + ln]) + s0
        if cl and len(k) > 1 and np.allclose(pts[k[0]], pts[k[-1]]):
            k = k[:-1]
        out.append(Stroke(points=pts[k].astype(_F32), width=(2 * at[k, 0]).astype(_F32),
                          opacity=at[k, 1].astype(_F32), color=at[k, 2:5].astype(_F32),
                          closed=bool(cl and len(k) > 2)))
    return out


def trace_layer(spec, inp, *, profiles=None, settings=None):
    """The :class:`LayerStrokes` of one line layer (``spec`` a
    :class:`line_layers.LayerSpec`) on a frame (``inp`` a
    :class:`line_layers.FrameInputs`): the same profiles as the raster layer
    (:func:`line_layers.profiles_of`, unless ``profiles`` are given), traced
    with the brush's widths, opacities and colours."""
    from . import line_layers

    spec.validate(f"layer {spec.name!r}")
    H, W = inp.shape
    if profiles is None:
        line_layers._check_inputs(spec, inp)
        profiles = line_layers.profiles_of(spec, inp)
    ref = spec.reference_height
    strokes = trace_profiles(
        profiles, settings=settings, min_height=float(spec.threshold) * ref,
        attributes=lambda idx: brush_attributes(spec, profiles, idx, inp))
    return LayerStrokes(name=spec.name, size=(int(W), int(H)), strokes=strokes,
                        opacity=float(spec.opacity), mode=spec.mode)


def raster_components(alpha, threshold=0.5):
    """Connected components (8-connected) of a raster layer's ``alpha > threshold``:
    the count a tracing is compared with."""
    from .components import label

    return label(np.asarray(alpha) > threshold, connectivity=8)[1]


def _thin(m):
    """Zhang-Suen thinning of a bool image (8-connected skeleton, one pixel wide)."""
    m = np.asarray(m, bool).copy()
    while True:
        changed = False
        for step in (0, 1):
            P = np.pad(m, 1)
            nb = [P[:-2, 1:-1], P[:-2, 2:], P[1:-1, 2:], P[2:, 2:],        # p2 .. p9, clockwise
                  P[2:, 1:-1], P[2:, :-2], P[1:-1, :-2], P[:-2, :-2]]      # from the top
            B = sum(x.astype(np.uint8) for x in nb)
            A = sum((~nb[k] & nb[(k + 1) % 8]).astype(np.uint8) for k in range(8))
            p2, p4, p6, p8 = nb[0], nb[2], nb[4], nb[6]
            if step == 0:
                c = ~(p2 & p4 & p6) & ~(p4 & p6 & p8)
            else:
                c = ~(p2 & p4 & p8) & ~(p2 & p6 & p8)
            rem = m & (B >= 2) & (B <= 6) & (A == 1) & c
            if rem.any():
                m &= ~rem
                changed = True
        if not changed:
            return m


def raster_min_paths(alpha, threshold=0.5, prune=3, per_component=False):
    """A lower bound on the paths that can draw a raster layer: per
    8-connected component of ``alpha > threshold``, ``max(1, ceil(E / 2))``
    with E the end points of its skeleton (Zhang-Suen thinning, spurs up to
    ``prune`` px removed first): every path has two ends, so a component
    with a T (3 ends) needs 2 paths, a crossing (4 ends) 2, a loop 1.
    Returns ``(bound, components)``, or with ``per_component`` the labels
    (H, W) and the bound of each label (index 0 unused). For the figures of
    ``benchmarks/vector.py``: paths / bound is a ratio a perfect tracing
    could reach 1.0 on (a component made of loops needs more)."""
    from .components import label

    mask = np.asarray(alpha) > threshold
    lab, n = label(mask, connectivity=8)
    if n == 0:
        return (lab, np.zeros(1, np.int64)) if per_component else (0, 0)
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    sk = _thin(mask[r0:r1, c0:c1])

    def ends_of(s):
        # an end: one neighbour, or two that touch each other (a staircase's end)
        P = np.pad(s, 1)
        nb = [P[:-2, 1:-1], P[:-2, 2:], P[1:-1, 2:], P[2:, 2:],
              P[2:, 1:-1], P[2:, :-2], P[1:-1, :-2], P[:-2, :-2]]
        B = sum(x.astype(np.uint8) for x in nb)
        A = sum((~nb[k] & nb[(k + 1) % 8]).astype(np.uint8) for k in range(8))
        return s & ((B <= 1) | ((B == 2) & (A == 1)))

    for _ in range(int(prune)):
        sk &= ~ends_of(sk)
    ends = ends_of(sk)
    e = np.bincount(lab[r0:r1, c0:c1][ends], minlength=n + 1)
    bound = np.maximum(1, (e + 1) // 2)
    bound[0] = 0
    if per_component:
        return lab, bound
    return int(bound.sum()), int(n)
