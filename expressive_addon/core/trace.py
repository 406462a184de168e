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
2. **Links.** Each point has two ends, along its tangent and against it.
   Each end picks the nearest point ahead of it in a 5x5 window whose
   skeleton lies within ``max_across`` px of the tangent line and whose
   direction is within ``max_turn`` of its own; a link is kept only when
   the end it reaches picks it back (mutual). Every point then has at most
   two links: the links form chains and closed loops (a loop closes when
   its links go all the way round).
3. **Junctions** (the rule, also in ``docs/lines.md``). Lines that cross
   or meet are not linked to each other: their directions differ, and the
   profile fit gives no skeleton at the junction itself (it is singular,
   thesis 7.2). A chain end is then joined to another chain end (or to its
   own other end, closing a loop) when the gap is at most ``bridge`` px,
   both ends point at each other within ``bridge_angle`` and their
   tangents agree within it too; the best-aligned pairs are joined first,
   each end once. At a crossing the straight continuation wins, so each
   line goes on through the crossing as one path; at a T the stem ends at
   the bar, and the bar stays one path.
4. **Smoothing and simplification.** Positions are smoothed along each
   chain (``smooth`` passes of a [1 2 1] / 4 filter: the pixel staircase of
   point-sampled passes goes, a circle of radius R shrinks by about
   ``smooth / (4 R)`` px), then simplified by Douglas-Peucker, all chains at
   once: a vertex is dropped when the polyline without it stays within
   ``tolerance`` (0.25 px) of every point, in position and in half-width;
   opacity and colour are kept within ``attribute_tolerance`` (0.05).

Coordinates of strokes are the frame's pixel coordinates as SVG reads them:
x right, y down, the image's top-left corner at (0, 0), so the centre of
pixel (row r, column c) is (c + 0.5, r + 0.5). Width is in pixels (the
stroke's full width), opacity in [0, 1], colour display-referred RGB.

Speed: vectorised over points except the walk along the links (a Python
loop over points, about 1 us each) and the bridging of chain ends (over
ends). ``benchmarks/vector.py`` prints the time per layer at 1920x1080.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import lines as _lines

__all__ = ["Stroke", "LayerStrokes", "TraceSettings", "line_points", "trace_profiles",
           "trace_layer", "brush_attributes", "raster_components", "DEFAULT_TOLERANCE"]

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
    smooth: float = 2.0               # sigma (px) of the smoothing along the chain
    tolerance: float = DEFAULT_TOLERANCE
    attribute_tolerance: float = 0.05

    def validate(self):
        for name in ("band", "max_across", "bridge", "smooth", "tolerance", "attribute_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"trace setting {name} must be a finite number >= 0; got {v!r}")
        for name in ("max_turn", "bridge_angle"):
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
# links


def _dedupe(idx, xy, tan, shape, radius=0.35, cos_turn=0.77):
    """Drop the second of two neighbouring points whose skeleton points
    coincide (within ``radius`` px, directions parallel): a skeleton on the
    boundary between two pixels is found by both. Returns a keep mask."""
    H, W = shape
    n = idx.size
    slot = np.full(H * W, -1, np.int64)
    slot[idx] = np.arange(n)
    rows = idx // W
    cols = idx % W
    drop = np.zeros(n, bool)
    r2 = _F32(radius * radius)
    for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):   # later neighbours in row-major order
        rr, cc = rows + dr, cols + dc
        inside = (rr < H) & (cc >= 0) & (cc < W)
        j = np.full(n, -1, np.int64)
        j[inside] = slot[rr[inside] * W + cc[inside]]
        m = np.flatnonzero(j >= 0)
        jm = j[m]
        d = xy[jm] - xy[m]
        close = (d * d).sum(1) <= r2
        close &= np.abs((tan[m] * tan[jm]).sum(1)) >= _F32(cos_turn)
        close &= ~drop[m]
        drop[jm[close]] = True
    return ~drop


_WINDOW = [(dr, dc) for dr in range(-2, 3) for dc in range(-2, 3) if dr or dc]


def _links(idx, xy, tan, shape, s):
    """Mutual nearest-ahead links: (n, 2) int array, column 0 the link of the
    end against the tangent, column 1 the end along it (-1: none)."""
    H, W = shape
    n = idx.size
    slot = np.full(H * W, -1, np.int64)
    slot[idx] = np.arange(n)
    rows = idx // W
    cols = idx % W
    best = np.full((n, 2), -1, np.int64)
    score = np.full((n, 2), np.inf, _F32)
    cos_turn = _F32(np.cos(np.radians(s.max_turn)))
    max_across = _F32(s.max_across)
    ar = np.arange(n)
    for dr, dc in _WINDOW:
        rr, cc = rows + dr, cols + dc
        inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        j = np.full(n, -1, np.int64)
        j[inside] = slot[rr[inside] * W + cc[inside]]
        m = np.flatnonzero(j >= 0)
        if m.size == 0:
            continue
        jm = j[m]
        d = xy[jm] - xy[m]
        t = tan[m]
        along = d[:, 0] * t[:, 0] + d[:, 1] * t[:, 1]
        across = d[:, 0] * t[:, 1] - d[:, 1] * t[:, 0]
        par = np.abs(t[:, 0] * tan[jm, 0] + t[:, 1] * tan[jm, 1])
        ok = (np.abs(across) <= max_across) & (par >= cos_turn) & (np.abs(along) > _F32(1e-3))
        sc = along * along + 4 * across * across
        end = (along > 0).astype(np.int64)
        mm, jm, end, sc = m[ok], jm[ok], end[ok], sc[ok]
        better = sc < score[mm, end]
        mm, jm, end, sc = mm[better], jm[better], end[better], sc[better]
        score[mm, end] = sc
        best[mm, end] = jm
    # mutual: the end of j that faces i must pick i
    links = np.full((n, 2), -1, np.int64)
    for e in (0, 1):
        i = np.flatnonzero(best[:, e] >= 0)
        j = best[i, e]
        back = xy[i] - xy[j]
        ej = ((back[:, 0] * tan[j, 0] + back[:, 1] * tan[j, 1]) > 0).astype(np.int64)
        mutual = best[j, ej] == i
        links[i[mutual], e] = j[mutual]
    del ar
    return links


def _walk(links):
    """Chains of point indices along the links: ``[(order array, closed)]``.
    Every point is in exactly one chain. Each point leaves through the link
    it did not enter by."""
    n = len(links)
    a = links[:, 0].tolist()
    b = links[:, 1].tolist()
    seen = bytearray(n)
    chains = []

    def follow(start):
        out = [start]
        seen[start] = 1
        prev, cur = start, (a[start] if a[start] >= 0 else b[start])
        while cur >= 0:
            if seen[cur]:
                return out, cur == start
            seen[cur] = 1
            out.append(cur)
            nxt = b[cur] if a[cur] == prev else a[cur]
            prev, cur = cur, nxt
        return out, False

    deg = (links >= 0).sum(axis=1)
    for st in np.flatnonzero(deg <= 1).tolist():
        if not seen[st]:
            chain, _ = follow(st)
            chains.append((np.array(chain, np.int64), False))
    for st in range(n):                    # what is left is closed loops
        if not seen[st]:
            chain, closed = follow(st)
            chains.append((np.array(chain, np.int64), closed and len(chain) > 2))
    return chains


def _end_dirs(xy, tan, chain):
    """Positions and outward unit directions of the two ends of a chain."""
    p = xy[chain]
    if len(chain) == 1:
        t = tan[chain[0]]
        return (p[0], -t), (p[0], t)
    m = min(3, len(chain) - 1)
    d0 = p[0] - p[m]
    d1 = p[-1] - p[-1 - m]
    d0 = d0 / max(float(np.hypot(*d0)), 1e-6)
    d1 = d1 / max(float(np.hypot(*d1)), 1e-6)
    return (p[0], d0), (p[-1], d1)


def _bridge(chains, links, xy, tan, s):
    """Join chain ends across junction gaps (the rule of the module
    docstring). Returns the new list of chains."""
    open_ids = [c for c, (ch, closed) in enumerate(chains) if not closed]
    if not open_ids or s.bridge <= 0:
        return chains
    P, D, owner = [], [], []
    for c in open_ids:
        e0, e1 = _end_dirs(xy, tan, chains[c][0])
        P += [e0[0], e1[0]]
        D += [e0[1], e1[1]]
        owner += [c, c]
    P = np.asarray(P, np.float64)
    D = np.asarray(D, np.float64)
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
        return chains
    i = np.concatenate(cand_i)
    j = np.concatenate(cand_j)
    own_i = np.asarray(owner)[i]
    own_j = np.asarray(owner)[j]
    same = own_i == own_j
    # a chain's own two ends: only chains long enough to be a loop
    lens = np.array([len(chains[c][0]) for c in range(len(chains))])
    v = P[j] - P[i]
    dist = np.hypot(v[:, 0], v[:, 1])
    u = v / np.maximum(dist, 1e-9)[:, None]
    face_i = (D[i] * u).sum(1)
    face_j = -(D[j] * u).sum(1)
    agree = -(D[i] * D[j]).sum(1)
    near = dist < 0.5
    ok = (dist <= G) & (agree >= cosa) & (near | ((face_i >= cosa) & (face_j >= cosa)))
    ok &= ~same | (lens[own_i] >= 4)
    if not ok.any():
        return chains
    i, j, dist = i[ok], j[ok], dist[ok]
    cost = dist * (3.0 - np.where(near[ok], 1, face_i[ok]) - np.where(near[ok], 1, face_j[ok])
                   - agree[ok]) + dist * 0.01
    order = np.argsort(cost, kind="stable")
    used = np.zeros(m, bool)
    partner = np.full(m, -1, np.int64)
    # union-find over chains so that no join makes a second loop of open chains
    parent = list(range(len(chains)))

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    closes = set()
    for k in order.tolist():
        a, b = int(i[k]), int(j[k])
        if used[a] or used[b]:
            continue
        ra, rb = root(owner[a]), root(owner[b])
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
        return chains
    # Join at point level: each joined end's point links to its partner's point
    # through a free link slot, then the chains are walked again.
    links = links.copy()
    pt = np.array([chains[owner[e]][0][0 if e % 2 == 0 else -1] for e in range(m)], np.int64)
    for e in np.flatnonzero(partner >= 0).tolist():
        p, q = pt[e], pt[partner[e]]
        slot = 0 if links[p, 0] < 0 else 1
        links[p, slot] = q
    return _walk(links)


# ---------------------------------------------------------------------------
# smoothing and simplification


def _smooth(xy, chains, passes):
    """[1 2 1] / 4 along each chain, ``passes`` times; open chains keep their
    end points. Returns the concatenated, smoothed points and the offsets."""
    lens = np.array([len(c) for c, _ in chains], np.int64)
    starts = np.concatenate(([0], np.cumsum(lens)[:-1])) if len(lens) else np.zeros(0, np.int64)
    order = np.concatenate([c for c, _ in chains]) if chains else np.zeros(0, np.int64)
    p = xy[order].astype(np.float64)
    if passes <= 0 or p.size == 0:
        return p, starts, lens, order
    N = len(p)
    k = np.arange(N)
    prev = k - 1
    nxt = k + 1
    fixed = np.zeros(N, bool)
    for (c, closed), s0, ln in zip(chains, starts, lens):
        e = s0 + ln - 1
        if closed:
            prev[s0] = e
            nxt[e] = s0
        else:
            prev[s0] = s0
            nxt[e] = e
            fixed[s0] = fixed[e] = True
    def blur(a):
        for _ in range(n_pass):
            b = 0.25 * (a[prev] + 2 * a + a[nxt])
            b[fixed] = a[fixed]
            a = b
        return a

    # Gaussian of sigma px along the chain (binomial passes of variance 1/2),
    # "twiced" (2 G - G G): flat response to second order at low frequencies,
    # so curves keep their radius, corners round off by about sigma / 2.
    n_pass = max(1, int(round(2 * float(passes) ** 2)))
    g = blur(p)
    p = 2 * g - blur(g)
    return p, starts, lens, order


def _simplify(pts, attrs, starts, lens, closed, tol, atol):
    """Douglas-Peucker on every chain at once. ``pts`` (N, 2), ``attrs``
    (N, A) with their own tolerances ``atol`` (A,) (one tol unit of error
    at atol). Returns a bool mask of the kept points."""
    N = len(pts)
    keep = np.zeros(N, bool)
    if N == 0:
        return keep
    keep[starts] = True
    keep[starts + lens - 1] = True
    A, B = [], []
    for s0, ln, cl in zip(starts.tolist(), lens.tolist(), closed):
        e = s0 + ln - 1
        if ln < 3:
            continue
        if cl:
            # split at the point farthest from the start, which is kept
            d = np.hypot(*(pts[s0:e + 1] - pts[s0]).T)
            f = s0 + int(np.argmax(d))
            keep[f] = True
            A += [s0, f]
            B += [f, e]
            # the closing segment e -> s0 is a straight edge between kept points
        else:
            A.append(s0)
            B.append(e)
    A = np.asarray(A, np.int64)
    B = np.asarray(B, np.int64)
    tol = float(tol)
    atol = np.asarray(atol, np.float64)
    while A.size:
        cnt = B - A - 1
        sel = cnt > 0
        A, B, cnt = A[sel], B[sel], cnt[sel]
        if A.size == 0:
            break
        seg = np.repeat(np.arange(A.size), cnt)
        inner = np.repeat(A + 1, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))
        a, b = A[seg], B[seg]
        pa, pb = pts[a], pts[b]
        ab = pb - pa
        L2 = (ab * ab).sum(1)
        t = np.where(L2 > 1e-12, ((pts[inner] - pa) * ab).sum(1) / np.maximum(L2, 1e-12), 0.0)
        t = np.clip(t, 0, 1)
        proj = pa + t[:, None] * ab
        err = np.hypot(*(pts[inner] - proj).T)
        if attrs.shape[1]:
            ti = ((inner - a) / (b - a))[:, None]
            interp = attrs[a] + ti * (attrs[b] - attrs[a])
            aerr = (np.abs(attrs[inner] - interp) / atol).max(1) * tol
            err = np.maximum(err, aerr)
        # per segment: max error and where
        orderk = np.lexsort((-err, seg))
        first = np.concatenate(([0], np.cumsum(cnt)[:-1]))
        top = orderk[first]
        emax = err[top]
        split = emax > tol
        mid = inner[top][split]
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
    links = _links(idx, xy, tan, shape, s)
    chains = _walk(links)
    chains = _bridge(chains, links, xy, tan, s)
    pts, starts, lens, order = _smooth(xy, chains, s.smooth)
    at = attrs[order]
    closed = [cl for _, cl in chains]
    atol = np.array([s.tolerance] + [s.attribute_tolerance] * 4)
    keep = _simplify(pts, at, starts, lens, closed, s.tolerance, atol)
    out = []
    for s0, ln, cl in zip(starts.tolist(), lens.tolist(), closed):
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
