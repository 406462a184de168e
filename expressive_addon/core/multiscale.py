"""Multiscale form of the descriptor's Perona-Malik diffusion: the same
edge-stopping, in work that does not grow with the scale.

The explicit scheme of thesis 4.3.3 (``descriptor.diffuse``) needs ``N``
steps for a reach of ``sqrt(N / 2)`` px, so a reach given as a fraction of
the frame height costs (scale x height)^2 steps. This module runs the same
diffusion on a pyramid, coarse to fine, in the spirit of cascadic multigrid
(Bornemann and Deuflhard, "The cascadic multigrid method for elliptic
problems", Numer. Math. 1996) and of edge-aware pyramids: a step on a level
``l`` times coarser moves as far as ``4^l`` fine steps, so a few steps per
level, and a bounded number at the coarsest level, reach any scale. Every
level keeps the thesis's edge-stopping: the conductance of silhouettes and
creases, ``min(c_p, c_q)`` per edge.

One level (:func:`diffuse`, recursively):

1. ``pre`` explicit steps on this level (they remove what the coarser grid
   cannot hold, so restriction does not alias noise);
2. restriction: the conductance by a power mean of exponent -4 over each
   2x2 cell (:func:`restrict_conductance`: at most 1.41 times the cell's
   minimum, and exactly 0 where the cell holds a barrier pixel, so nothing
   leaks around a barrier; a plain mean would open it), the field by its
   conductance-weighted cell mean (barrier pixels do not vote);
3. the coarser level diffuses for the rest of the time, divided by 4;
4. prolongation of the coarse *result*, bilinear with the coarse
   conductance as weights (barrier cells give nothing, so a pixel next to a
   silhouette takes its value from its own side); pixels with no coarse
   support, and barrier pixels themselves (``c = 0``, which the explicit
   scheme never updates), keep this level's own value;
5. ``post`` explicit steps on this level, with this level's conductance (the
   fine barriers, exactly), which also smooth the interpolation.

The explicit steps (:func:`_steps`) are Perona-Malik steps on the 3x3
binomial stencil with the edge conductance ``sqrt(c_p c_q)``:
``g' = g + a (S(a g) - g S(a))``, ``a = sqrt(c)``, S the binomial filter.
An edge that touches a barrier pixel (c = 0) is shut, as with the explicit
form's ``min(c_p, c_q)``; written this way a step is one 3x3 filter of a
packed image, which Blender's compositor runs as one Filter node (four
neighbour reads cost four full-frame resamplings there: 40 ms each at
1080p on this machine). Against the 4-neighbour ``min`` scheme it changes
k1 and k2 by well under 1 % on the demos (measured on relief, wavy and
scan at 1080p).

The coarsest level runs ``k <= coarse_max`` steps, with a time step chosen
so that the total time is exactly that of ``N`` explicit steps of 1/4.
Work: ``(pre + post)`` steps per pixel on every level, 4/3 of the fine
level's in all, plus the coarsest level's: O(pixels), whatever the scale.

**Grid.** Restriction and prolongation are those of Blender's compositor
Scale node (relative 0.5 and 2, bilinear, extended borders), measured
pixel by pixel on Blender 4.5 and 5.2 (``docs/how-it-works.md``), so the
compositor groups built from the same :class:`Plan` compute the same
numbers: a side of ``n`` pixels gets ``2 ceil(n / 4)`` cells, cell ``i``
averages pixels ``2i - o`` and ``2i - o + 1`` (clamped) with ``o = (2m -
n) // 2``, counted from the bottom row (Blender's y is up), and the
prolongation samples the cells bilinearly at ``u = (x + o - 1/2) / 2``. (A
node of Blender's that reads a Scale of 2 on an odd side samples it 1.5
fine pixels further; the compositor groups translate it back.)

**Importance** (thesis 4.3.3, a per-pixel level of detail): pixel p asks
for ``importance(p) * N`` steps (times ``time_scale``: a frame smaller than
the plan's, such as the compositor's viewport, asks for less time from the
same levels). Each level's explicit steps update only the
pixels that asked for them (the explicit scheme's rule), and each level
blends its own field with the prolonged coarser one by how far the pixel's
time reaches into the coarser level's span, so the level of detail is
chosen per pixel, continuously.

Pure NumPy, float32; no ``bpy``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Plan", "plan", "diffuse", "diffuse_padded", "padded", "inner", "restrict",
           "restrict_conductance", "prolong", "cells", "DEFAULT_PRE", "DEFAULT_POST",
           "DEFAULT_COARSE_MAX", "MIN_LEVEL_SIZE"]

_F32 = np.float32

#: Explicit steps on each level before restriction and after prolongation.
DEFAULT_PRE = 2
DEFAULT_POST = 3
#: At most this many steps on the coarsest level.
DEFAULT_COARSE_MAX = 8
#: No level is made smaller than this many pixels on its shorter side (the
#: coarsest level then takes more steps: it is tiny).
MIN_LEVEL_SIZE = 8
#: Below this, a coarse weight (conductance) counts as no support.
_EPS = 1e-6
#: The conductance restriction's power mean: exponent (computed by two
#: squarings), floor and cut.
C_POWER = 4
C_FLOOR = 1e-6
C_CUT = 1e-5

_CONST = {}


def const(value, like):
    """A read-only float32 array of ``value`` with the shape of ``like``
    (cached): NumPy's maximum, minimum and clip run about three times faster
    against an array than against a scalar (measured with NumPy 1.26 and
    2.2 here), for the same numbers."""
    n = int(np.size(like))
    key = float(value)
    a = _CONST.get(key)
    if a is None or a.size < n:
        if len(_CONST) > 32:
            _CONST.clear()
        a = np.full(max(n, 1 << 16), value, _F32)
        a.flags.writeable = False
        _CONST[key] = a
    return a[:n].reshape(np.shape(like))


@dataclass(frozen=True)
class Plan:
    """The shape of one multiscale diffusion: ``levels`` restrictions, ``pre``
    and ``post`` explicit steps on each finer level, and ``coarse_steps``
    steps of ``coarse_dt`` on the coarsest level. ``iterations`` is the
    explicit step count (of 1/4) whose time it reproduces."""

    iterations: float
    levels: int
    pre: int
    post: int
    coarse_steps: int
    coarse_dt: float

    @property
    def steps(self):
        """Explicit steps run in all, counted per level (the node count of a
        compositor group grows with this, not with ``iterations``)."""
        return self.levels * (self.pre + self.post) + self.coarse_steps

    def level_span(self, level):
        """Steps, in units of ``level``'s own steps, that the levels from
        ``level`` down run for a pixel that takes them all."""
        if level >= self.levels:
            return self.coarse_steps * self.coarse_dt / 0.25
        return (self.pre + self.post) + 4.0 * self.level_span(level + 1)

    def as_params(self):
        return {"levels": self.levels, "pre": self.pre, "post": self.post,
                "coarse_steps": self.coarse_steps, "coarse_dt": float(self.coarse_dt)}


def plan(iterations, *, shape=None, pre=DEFAULT_PRE, post=DEFAULT_POST,
         coarse_max=DEFAULT_COARSE_MAX, min_size=MIN_LEVEL_SIZE):
    """The :class:`Plan` that reproduces ``iterations`` explicit steps of 1/4
    (any non-negative real): no level when ``iterations <= coarse_max``, else
    the fewest levels that leave at most ``coarse_max`` steps for the
    coarsest one. ``shape`` (H, W), when given, stops the descent before a
    level's shorter side falls under ``min_size`` pixels; that level then
    runs the rest of the time itself (more steps, on a tiny grid)."""
    n = float(iterations)
    if not math.isfinite(n) or n < 0:
        raise ValueError(f"iterations must be finite and >= 0; got {iterations!r}")
    for name, v in (("pre", pre), ("post", post), ("coarse_max", coarse_max)):
        if int(v) != v or v < 0:
            raise ValueError(f"{name} must be a non-negative integer; got {v!r}")
    pre, post, coarse_max = int(pre), int(post), int(coarse_max)
    if coarse_max < max(1, pre + post):
        raise ValueError(f"coarse_max ({coarse_max}) must be at least pre + post ({pre + post}) and 1")
    short = None if shape is None else min(int(shape[0]), int(shape[1]))
    levels, rest = 0, n
    while rest > coarse_max:
        if short is not None:
            coarse = short
            for _ in range(levels + 1):
                coarse = cells(coarse)
            if coarse < min_size:
                break
        rest = (rest - pre - post) / 4.0
        levels += 1
    k = int(math.ceil(rest - 1e-9)) if rest > 0 else 0
    dt = 0.25 * rest / k if k else 0.25
    return Plan(iterations=n, levels=levels, pre=pre, post=post, coarse_steps=k, coarse_dt=float(dt))


# ---------------------------------------------------------------------------
# the grid (Blender's Scale node, relative 0.5 and 2, bilinear, extended)


def cells(n):
    """Coarse cells along a side of ``n`` pixels: ``2 ceil(n / 4)``."""
    return 2 * (-(-int(n) // 4))


def _sl(ndim, axis, sl):
    out = [slice(None)] * ndim
    out[axis] = sl
    return tuple(out)


def _pairs(n, before):
    """The two pixels (clamped) that each of the ``cells(n)`` cells of a side
    of ``n`` pixels averages, the side padded with ``before`` copies of its
    first pixel: (j0, j1, special), the cells [j0, j1) averaging pixels
    ``2j - before`` and ``2j - before + 1``, and (j, p, q) for the others."""
    m = cells(n)
    inside = [j for j in range(m) if 2 * j - before >= 0 and 2 * j - before + 1 <= n - 1]
    j0, j1 = (inside[0], inside[-1] + 1) if inside else (0, 0)
    special = [(j, min(max(2 * j - before, 0), n - 1), min(max(2 * j - before + 1, 0), n - 1))
               for j in range(m) if not j0 <= j < j1]
    return j0, j1, special


def _pair_sums(a, axis, before):
    """Sums of the pixel pairs of every cell along ``axis`` (-2 or -1) of ``a``."""
    n = a.shape[axis]
    j0, j1, special = _pairs(n, before)
    shape = list(a.shape)
    shape[axis] = cells(n)
    out = np.empty(shape, _F32)
    nd = a.ndim
    ax = nd + axis if axis < 0 else axis
    if j1 > j0:
        s0 = 2 * j0 - before
        np.add(a[_sl(nd, ax, slice(s0, s0 + 2 * (j1 - j0), 2))],
               a[_sl(nd, ax, slice(s0 + 1, s0 + 2 * (j1 - j0), 2))],
               out=out[_sl(nd, ax, slice(j0, j1))])
    for j, p, q in special:
        np.add(a[_sl(nd, ax, slice(p, p + 1))], a[_sl(nd, ax, slice(q, q + 1))],
               out=out[_sl(nd, ax, slice(j, j + 1))])
    return out


def _axis_prolong(b, n, axis):
    m = b.shape[axis]
    if m != cells(n):
        raise ValueError(f"a coarse side of {m} cells does not belong to a fine side of {n} pixels")
    o = (2 * m - n) // 2
    nd = b.ndim
    # position k = x + o on the 2m grid: cell k // 2, with a quarter of the
    # cell before it (k even) or after it (k odd): u = (k - 1/2) / 2, clamped
    shape = list(b.shape)
    shape[axis] = 2 * m
    full = np.empty(shape, _F32)
    even = full[_sl(nd, axis, slice(0, 2 * m, 2))]
    odd = full[_sl(nd, axis, slice(1, 2 * m, 2))]
    np.multiply(b, _F32(0.75), out=even)
    np.copyto(odd, even)
    q = b * _F32(0.25)
    even[_sl(nd, axis, slice(1, m))] += q[_sl(nd, axis, slice(0, m - 1))]
    even[_sl(nd, axis, slice(0, 1))] += q[_sl(nd, axis, slice(0, 1))]
    odd[_sl(nd, axis, slice(0, m - 1))] += q[_sl(nd, axis, slice(1, m))]
    odd[_sl(nd, axis, slice(m - 1, m))] += q[_sl(nd, axis, slice(m - 1, m))]
    if o == 0 and n == 2 * m:
        return full
    return np.ascontiguousarray(full[_sl(nd, axis, slice(o, o + n))])


def restrict(a):
    """2x2 cell means of ``a`` ((..., H, W) float32), on Blender's grid (see
    the module docstring); rows are top-down here, cells are counted from the
    bottom row as Blender does."""
    a = np.asarray(a, _F32)
    H, W = a.shape[-2:]
    dh, dw = 2 * cells(H) - H, 2 * cells(W) - W
    r = _pair_sums(a, -2, dh - dh // 2)      # top-down: the bottom row's padding is (2m - n) // 2
    r = _pair_sums(r, -1, dw // 2)
    r *= _F32(0.25)                          # the two halvings of the cell means, at once (exact)
    return r


def prolong(b, shape):
    """Bilinear prolongation of cells ``b`` ((..., h, w)) to ``shape`` (H, W)
    on Blender's grid, with extended borders."""
    b = np.asarray(b, _F32)
    H, W = int(shape[0]), int(shape[1])
    p = _axis_prolong(b[..., ::-1, :], H, b.ndim - 2)[..., ::-1, :]
    return _axis_prolong(p, W, b.ndim - 1)


def restrict_conductance(c):
    """The coarse conductance: the power mean of exponent -4 of each cell,
    ``(mean(max(c, 1e-6)^-4))^(-1/4)``, set to 0 under 1e-5. It lies between
    the cell's minimum and 4^(1/4) times it, so a cell that holds a barrier
    pixel (c = 0) is a barrier (exactly 0) and a cell across the ramp of a
    silhouette weight takes its lowest conductance, where a mean would let
    the coarse level diffuse across it."""
    q = np.maximum(np.asarray(c, _F32), _F32(C_FLOOR))
    np.divide(_F32(1.0), q, out=q)
    q *= q
    q *= q                                   # c^-4
    r = restrict(q)
    np.divide(_F32(1.0), r, out=r)
    np.sqrt(r, out=r)
    np.sqrt(r, out=r)                        # (mean c^-4)^(-1/4)
    r[r < _F32(C_CUT)] = 0.0
    return r


# ---------------------------------------------------------------------------
# the diffusion


def diffuse(grad, conductance, the_plan, *, importance=None, time_scale=1.0, workers=1):
    """Diffuse ``grad`` ((C, H, W) or (H, W) float32) with ``conductance``
    ((H, W) in [0, 1]) following ``the_plan`` (:func:`plan`); returns a new
    array of the same shape. ``importance`` ((H, W) in [0, 1], optional): the
    fraction of the plan's time each pixel asks for. ``time_scale`` in
    [0, 1] scales every pixel's time (a frame smaller than the one the plan
    was made for, such as the compositor's viewport): the plan's levels are
    then gated per pixel, as for importance."""
    g = np.asarray(grad, _F32)
    squeeze = g.ndim == 2
    if squeeze:
        g = g[None]
    C, H, W = g.shape
    gp = padded(g)
    diffuse_padded(gp, conductance, the_plan, importance=importance, time_scale=time_scale,
                   workers=workers)
    out = np.array(inner(gp, H, W))
    return out[0] if squeeze else out


def diffuse_padded(gp, conductance, the_plan, *, importance=None, time_scale=1.0, workers=1):
    """:func:`diffuse` in place on the padded planes ``gp`` ((C, (H + 2) (W +
    2)) float32, C-contiguous: the field with its edges replicated one pixel
    out, as :func:`padded` makes them), which it leaves padded the same way;
    ``conductance`` (H, W). Returns ``gp``."""
    c = np.asarray(conductance, _F32)
    if c.ndim != 2 or gp.ndim != 2 or gp.shape[1] != (c.shape[0] + 2) * (c.shape[1] + 2):
        raise ValueError(f"padded planes of shape {gp.shape} do not match a conductance of shape {c.shape}")
    if gp.dtype != _F32 or not gp.flags.c_contiguous:
        raise ValueError("the padded planes must be C-contiguous float32")
    s = float(time_scale)
    if not math.isfinite(s) or s < 0 or s > 1:
        raise ValueError(f"time_scale must be in [0, 1]; got {time_scale!r}")
    # Every pixel's time, in fine steps of 1/4: the plan's, times its
    # importance, times the time scale (a plain number when it is uniform).
    if importance is None:
        t = float(s * the_plan.iterations)
    else:
        imp = np.asarray(importance)
        if imp.shape != c.shape:
            raise ValueError(f"importance must have shape {c.shape}; got {imp.shape}")
        t = np.nan_to_num(np.asarray(imp, _F32), nan=0.0, posinf=1.0, neginf=0.0)
        t = np.clip(t, 0.0, 1.0) * _F32(s * the_plan.iterations)
    pool = None
    if workers and int(workers) > 1 and c.size >= 1 << 17:
        from concurrent.futures import ThreadPoolExecutor
        pool = ThreadPoolExecutor(int(workers))
        pool.expressive_workers = int(workers)      # the bands to cut (one per thread)
    H, W = c.shape
    try:
        _level(gp, c, t, the_plan, 0, pool, _Work(gp.shape[0], H, W, pool))
    finally:
        if pool is not None:
            pool.shutdown()
    R = W + 2
    gp[:, :R] = gp[:, R:2 * R]                  # the steps keep the padding columns, not rows
    gp[:, (H + 1) * R:] = gp[:, H * R:(H + 1) * R]
    return gp


def level_blend(pl, level):
    """(inv, shift) of a finer ``level``'s blend weight with the coarser one,
    ``clip(t * inv + shift, 0, 1)`` for a pixel's time ``t`` in this level's
    steps: 0 until the level's own steps are used up, 1 once the pixel's time
    covers the coarser levels' whole span."""
    span = 4.0 * pl.level_span(level + 1)
    inv = 1.0 / span if span > 0 else 1e6
    return inv, -(pl.pre + pl.post) * inv


def binomial(x):
    """The 3x3 binomial filter [1 2 1]^T [1 2 1] / 16 over the last two axes,
    edge-replicated: Blender's compositor Filter node, type Soften."""
    x = np.asarray(x, _F32)
    *lead, H, W = x.shape
    xp = padded(x.reshape((-1, H, W)))
    K = xp.shape[0]
    z = np.empty((K, H * (W + 2)), _F32)
    b1, b2 = np.empty(K * (H + 1) * (W + 2), _F32), np.empty(K * H * (W + 2), _F32)
    z[:, 1:-1] = _filter16(xp, 0, H, W, b1, b2)
    z *= _F32(1.0 / 16.0)
    return np.array(z.reshape(K, H, W + 2)[:, :, 1:W + 1]).reshape(x.shape)


def step_weights(c):
    """(a, S(a)) of a level: ``a = sqrt(c)`` and its binomial filter."""
    a = np.sqrt(np.maximum(np.asarray(c, _F32), _F32(0.0)))
    return a, binomial(a)


# The levels keep their planes padded by one replicated pixel on every side
# and flattened, (K, (H + 2) (W + 2)): a band of rows is then one contiguous
# run of each plane, and every neighbour is a fixed offset (1 across, W + 2
# down), so NumPy runs each operation as one loop over the band (a view of
# a few columns of an image would run about three times slower). The
# padding is what the edge replication reads.

#: Pixels of a band of rows (per plane). Measured on 2 cores at 1080p and
#: 2160p: smaller bands lose more to NumPy's per-call cost than they gain in
#: cache, larger ones fall out of cache.
_BAND_PIXELS = 1 << 17


def padded(x):
    """(K, H, W) -> (K, (H + 2) (W + 2)) with the edges replicated."""
    K, H, W = x.shape
    p = np.empty((K, H + 2, W + 2), _F32)
    p[:, 1:H + 1, 1:W + 1] = x
    p[:, 1:H + 1, 0] = x[:, :, 0]
    p[:, 1:H + 1, W + 1] = x[:, :, W - 1]
    p[:, 0] = p[:, 1]
    p[:, H + 1] = p[:, H]
    return p.reshape(K, (H + 2) * (W + 2))


def inner(p, H, W):
    """The (K, H, W) view of the image in a padded plane."""
    return p.reshape(p.shape[0], H + 2, W + 2)[:, 1:H + 1, 1:W + 1]


def _fix_columns(p, r0, r1, H, W):
    """Replicate the first and last columns of rows [r0, r1) into the padding."""
    q = p.reshape(p.shape[0], H + 2, W + 2)[:, r0 + 1:r1 + 1]
    q[:, :, 0] = q[:, :, 1]
    q[:, :, W + 1] = q[:, :, W]


class _Work:
    """Buffers that every level and step of one diffusion reuses: the padded
    products ``a g`` of a step and two flat band buffers per thread."""

    def __init__(self, C, H, W, pool):
        self.x = np.empty(C * (H + 2) * (W + 2), _F32)
        n = 1 if pool is None else getattr(pool, "expressive_workers", 1)
        self.bufs = [[np.empty(0, _F32), np.empty(0, _F32)] for _ in range(n)]

    def products(self, C, H, W):
        return self.x[:C * (H + 2) * (W + 2)].reshape(C, (H + 2) * (W + 2))

    def band(self, k, *sizes):
        """Thread ``k``'s two buffers, of at least these sizes."""
        out = []
        for j, size in enumerate(sizes):
            if self.bufs[k][j].size < size:
                self.bufs[k][j] = np.empty(size, _F32)
            out.append(self.bufs[k][j])
        return out


def _band_rows(H, W):
    return max(4, min(H, -(-_BAND_PIXELS // max(W, 1))))


def _chunks(H, pool):
    """Rows [R0, R1) of each thread: one contiguous chunk per thread."""
    n = 1 if pool is None else getattr(pool, "expressive_workers", 1)
    n = max(1, min(n, H // 16 or 1))
    cuts = [H * j // n for j in range(n + 1)]
    return [(cuts[j], cuts[j + 1]) for j in range(n)]


def _map(pool, fn, items):
    if pool is None or len(items) == 1:
        for it in items:
            fn(it)
    else:
        for _ in pool.map(fn, items):
            pass


def _filter16(xp, r0, n, W, b1, b2, out=None):
    """16 times the binomial filter of rows [r0, r0 + n) of the padded planes
    ``xp`` (K, (H + 2) (W + 2)): [1 1] sums down the rows twice, then across
    twice, on the flattened rows. Returns (K, n (W + 2) - 2), a view of
    ``b2`` (or ``out``): the flattened padded rows less their first and last
    pixel (the values in the padding columns are not the filter's)."""
    K = xp.shape[0]
    R = W + 2
    P0, L = (r0 + 1) * R, n * R
    u = b1[:K * (L + R)].reshape(K, L + R)
    np.add(xp[:, P0 - R:P0 + L], xp[:, P0:P0 + L + R], out=u)
    y = b2[:K * L].reshape(K, L)
    np.add(u[:, :L], u[:, R:], out=y)                    # [1 2 1] down the rows
    s = b1[:K * (L - 1)].reshape(K, L - 1)
    np.add(y[:, :-1], y[:, 1:], out=s)
    z = b2[:K * (L - 2)].reshape(K, L - 2) if out is None else out
    np.add(s[:, :-1], s[:, 1:], out=z)                   # [1 2 1] across
    return z


def _weights(c, lam, work, pool=None):
    """The padded planes of a level's step: ``a = sqrt(c)`` (its padding
    replicated), ``sa16 = 16 S(a)``, and ``wa16 = a lam / 16`` for steps of
    ``lam`` / 4 (the factors of 16 are exact)."""
    H, W = c.shape
    R = W + 2
    a = padded(c[None])
    np.maximum(a, const(0.0, a), out=a)
    np.sqrt(a, out=a)
    sa16 = np.empty_like(a)
    wa16 = np.empty_like(a)
    lam16 = _F32(lam) * _F32(1.0 / 16.0)
    chunks = _chunks(H, pool)
    B = _band_rows(H, W)

    def sweep(j):
        R0, R1 = chunks[j]
        for r0 in range(R0, R1, B):
            n = min(B, R1 - r0)
            b1, b2 = work.band(j, (n + 1) * R, n * R)
            P0 = (r0 + 1) * R
            _filter16(a, r0, n, W, b1, b2, out=sa16[:, P0 + 1:P0 + n * R - 1])
            np.multiply(a[:, P0:P0 + n * R], lam16, out=wa16[:, P0:P0 + n * R])

    _map(pool, sweep, range(len(chunks)))
    for x in (sa16, wa16):
        x[:, :R + 1] = 0.0
        x[:, -R - 1:] = 0.0
    return a[0], sa16[0], wa16[0]


def _steps(g, a, sa16, wa16, n, first, t, H, W, work, pool=None):
    """``n`` steps numbered from ``first`` (1-based), in place on the padded
    planes ``g`` (C, (H + 2) (W + 2)), of

        g' = g + (dt / 1/4) a (S(a g) - g S(a)),

    S the binomial filter (:func:`binomial`), i.e. the flux
    ``k_q sqrt(c_p c_q) (g_q - g_p)`` from each of the 8 neighbours q with
    the binomial weights k_q: an explicit Perona-Malik step on the 3x3
    binomial stencil, which spreads as far as a 4-neighbour step of ``dt``
    and is stable for ``dt <= 1/4``. A pixel with c = 0 neither gives nor
    takes. (The compositor's Filter node clamps negatives: it filters the
    positive and negative parts of ``a g`` apart, which is the same sum.)
    Pixel p takes step j only where its time ``t(p) + 1/2 > j``.

    ``a``, ``sa16``, ``wa16``: the padded planes of :func:`_weights`, so a
    step is ``g += wa16 (16 S(a g) - g sa16)``. It runs band by band down
    each thread's chunk of rows: a band first forms the products ``a g`` of
    the rows that it and the next band read (from values no band has updated
    yet), then updates its own rows; the products of the rows where two
    chunks meet are formed before the threads start, so the result does not
    depend on the threads."""
    if n <= 0:
        return g
    if np.ndim(t) == 0:
        k = min(n, int(math.floor(float(t) + 0.5 - (first - 1))))
    else:
        k = n
    if k <= 0:
        return g
    C = g.shape[0]
    R = W + 2
    x = work.products(C, H, W)
    chunks = _chunks(H, pool)
    B = _band_rows(H, W)
    gated = np.ndim(t) != 0

    def products(q0, q1):
        # the padding columns of g and a are replicated, so are the products'
        np.multiply(g[:, (q0 + 1) * R:(q1 + 1) * R], a[(q0 + 1) * R:(q1 + 1) * R],
                    out=x[:, (q0 + 1) * R:(q1 + 1) * R])
        if q0 == 0:
            x[:, :R] = x[:, R:2 * R]
        if q1 == H:
            x[:, (H + 1) * R:] = x[:, H * R:(H + 1) * R]

    def sweep(j, i):
        R0, R1 = chunks[j]
        done = R0 + 1 if R0 > 0 else 0           # products this chunk forms: [done, hi)
        hi = R1 - 1 if R1 < H else H
        thr = _F32(first - 0.5 + i)
        for r0 in range(R0, R1, B):
            r1 = min(r0 + B, R1)
            need = min(r1 + 1, hi)
            if need > done:
                products(done, need)
                done = need
            m = r1 - r0
            b1, b2 = work.band(j, C * (m + 1) * R, C * m * R)
            d = _filter16(x, r0, m, W, b1, b2)
            P0, P1 = (r0 + 1) * R + 1, (r1 + 1) * R - 1
            gs = b1[:d.size].reshape(d.shape)
            gb = g[:, P0:P1]
            np.multiply(gb, sa16[P0:P1], out=gs)
            d -= gs
            if gated:
                d *= wa16[P0:P1] * (t[P0:P1] > thr)
            else:
                d *= wa16[P0:P1]
            gb += d
            _fix_columns(g, r0, r1, H, W)

    for i in range(k):
        for R0, _ in chunks[1:]:
            products(R0 - 1, R0 + 1)
        _map(pool, lambda j: sweep(j, i), range(len(chunks)))
    return g


def _rows_of_cells(H, m):
    """The prolongation down the (top-down) rows: fine row r of parity p
    reads coarse row ``J0 + (r - p) // 2`` with weight 3/4 and row ``O0 + (r
    - p) // 2`` of the coarse rows padded by one (replicated) on each side
    with weight 1/4; returns [(p, J0, O0)]."""
    o = (2 * m - H) // 2
    out = []
    for p in (0, 1):
        if p >= H:
            break
        k = H - 1 - p + o                       # position on the 2m grid, bottom-up
        J = m - 1 - k // 2
        out.append((p, J, J + 2 if k % 2 == 0 else J))
    return out


def _columns_prolonged(b, W):
    """The prolongation across the columns of ``b`` (K, m, w) to W columns,
    padded by one replicated column on each side: (K, m, W + 2)."""
    K, m, w = b.shape
    q = b * _F32(0.25)
    b75 = b * _F32(0.75)
    full = np.empty((K, m, 2 * w), _F32)
    even = full[..., 0::2]
    odd = full[..., 1::2]
    np.add(b75[..., 1:], q[..., :-1], out=even[..., 1:])
    np.add(b75[..., :1], q[..., :1], out=even[..., :1])
    np.add(b75[..., :-1], q[..., 1:], out=odd[..., :-1])
    np.add(b75[..., -1:], q[..., -1:], out=odd[..., -1:])
    o = (2 * w - W) // 2
    out = np.empty((K, m, W + 2), _F32)
    out[..., 1:W + 1] = full[..., o:o + W]
    out[..., 0] = out[..., 1]
    out[..., W + 1] = out[..., W]
    return out


def _prolong_blend(g, a, t, uc, cc, wgt, inv, shift, H, W, work, pool):
    """g += gate (prolong(cc uc) / prolong(cc) - g), in place on the padded
    planes ``g``: the coarse result ``uc`` ((C, h, w)) prolonged with the
    coarse conductance ``cc`` as weights, where that weight is over 1e-6 and
    a > 0, times the blend weight (``wgt``, or ``clip(t inv + shift, 0, 1)``
    per pixel, ``t`` padded then). Band by band, the columns first on the
    coarse rows a band reads; the padding columns come out replicated (every
    input's are)."""
    C = g.shape[0]
    m, w = cc.shape
    R = W + 2
    parities = _rows_of_cells(H, m)
    o = (2 * m - H) // 2
    chunks = _chunks(H, pool)
    B = _band_rows(H, W)
    gated = np.ndim(t) != 0

    def cell(r):                                  # the coarse row (top-down) fine row r reads with 3/4
        return m - 1 - (H - 1 - r + o) // 2

    def sweep(j):
        R0, R1 = chunks[j]
        for r0 in range(R0, R1, B):
            r1 = min(r0 + B, R1)
            n = r1 - r0
            # the coarse rows the band reads: [Jf - 1, Jl + 1], clamped
            Jf, Jl = cell(r0), cell(r1 - 1)
            ca, cb = max(Jf - 1, 0), min(Jl + 2, m)
            b = np.empty((C + 1, cb - ca, w), _F32)
            np.multiply(uc[:, ca:cb], cc[ca:cb], out=b[:C])
            b[C] = cc[ca:cb]
            cols = _columns_prolonged(b, W)           # (C + 1, cb - ca, R)
            q75 = cols[:, Jf - ca:Jl + 1 - ca] * _F32(0.75)
            q25 = np.empty((C + 1, Jl - Jf + 3, R), _F32)     # coarse rows Jf - 1 .. Jl + 1
            lo, hi = ca - (Jf - 1), cb - (Jf - 1)
            np.multiply(cols, _F32(0.25), out=q25[:, lo:hi])
            if lo:
                q25[:, :lo] = q25[:, lo:lo + 1]
            if hi < q25.shape[1]:
                q25[:, hi:] = q25[:, hi - 1:hi]
            b1, b2 = work.band(j, (C + 1) * n * R, n * R)
            pk = b1[:(C + 1) * n * R].reshape(C + 1, n, R)
            for p, J0, O0 in parities:
                s = r0 + ((p - r0) % 2)               # the band's first row of parity p
                if s >= r1:
                    continue
                cnt = (r1 - s + 1) // 2
                u = (s - p) // 2
                jm, jo = J0 + u - Jf, O0 + u - Jf       # local rows of q75 and q25
                np.add(q75[:, jm:jm + cnt], q25[:, jo:jo + cnt], out=pk[:, s - r0::2])
            pk = pk.reshape(C + 1, n * R)
            num, den = pk[:C], pk[C]
            P0, P1 = (r0 + 1) * R, (r1 + 1) * R
            ok = den > _F32(_EPS)
            np.maximum(den, const(_EPS, den), out=den)     # the same quotients where ok; the rest is gated off
            np.divide(num, den, out=num)
            ok &= a[P0:P1] > 0
            gf = b2[:n * R]
            np.copyto(gf, ok)
            if gated:
                wt = t[P0:P1] * _F32(inv)
                wt += _F32(shift)
                np.maximum(wt, const(0.0, wt), out=wt)     # clip to [0, 1]
                np.minimum(wt, const(1.0, wt), out=wt)
                gf *= wt
            elif wgt < 1.0:
                gf *= _F32(wgt)
            gb = g[:, P0:P1]
            num -= gb
            num *= gf
            gb += num

    _map(pool, sweep, range(len(chunks)))


def _restricted(g, c, H, W, pool):
    """The cell means (Blender's grid, as :func:`restrict`) of ``c g`` (the
    padded planes ``g``), ``c`` and ``max(c, 1e-6)^-4``: (C + 2, h, w), band
    by band of coarse rows."""
    C = g.shape[0]
    m, n = cells(H), cells(W)
    dh, dw = 2 * m - H, 2 * n - W
    before = dh - dh // 2                         # top-down: the bottom row's padding is dh // 2
    gi = inner(g, H, W)
    out = np.empty((C + 2, m, n), _F32)

    def fine(j, k):                               # fine row k (0, 1) of cell row j
        return min(max(2 * j - before + k, 0), H - 1)

    B = max(4, -(-_BAND_PIXELS // W))              # cell rows
    bands = [(j0, min(j0 + B, m)) for j0 in range(0, m, B)]

    def band(rows):
        j0, j1 = rows
        fa, fb = fine(j0, 0), fine(j1 - 1, 1) + 1
        x = np.empty((C + 2, fb - fa, W), _F32)
        np.multiply(gi[:, fa:fb], c[fa:fb], out=x[:C])
        x[C] = c[fa:fb]
        q = x[C + 1]
        np.maximum(c[fa:fb], const(C_FLOOR, q), out=q)
        np.divide(_F32(1.0), q, out=q)
        q *= q
        q *= q                                    # c^-4
        rs = np.empty((C + 2, j1 - j0, W), _F32)
        inside = [j for j in range(j0, j1) if fine(j, 0) == 2 * j - before and fine(j, 1) == fine(j, 0) + 1]
        if inside:
            ja, jb = inside[0], inside[-1] + 1
            s0 = fine(ja, 0) - fa
            np.add(x[:, s0:s0 + 2 * (jb - ja):2], x[:, s0 + 1:s0 + 2 * (jb - ja):2], out=rs[:, ja - j0:jb - j0])
        for jj in range(j0, j1):
            if not inside or not ja <= jj < jb:
                np.add(x[:, fine(jj, 0) - fa], x[:, fine(jj, 1) - fa], out=rs[:, jj - j0])
        r = _pair_sums(rs, -1, dw // 2)
        np.multiply(r, _F32(0.25), out=out[:, j0:j1])

    _map(pool, band, bands)
    return out


def _level(g, c, t, pl, level, pool, work):
    """One level, in place on the padded planes ``g`` (C, (H + 2) (W + 2));
    ``c`` (H, W), ``t`` a number or (H, W)."""
    H, W = c.shape
    C = g.shape[0]
    tp = None if np.ndim(t) == 0 else padded(t[None])[0]
    if level >= pl.levels:
        # the coarsest level's steps are of coarse_dt: count the time in them
        a, sa16, wa16 = _weights(c, pl.coarse_dt / 0.25, work, pool)
        ts = t * (0.25 / pl.coarse_dt)
        tsp = ts if tp is None else tp * _F32(0.25 / pl.coarse_dt)
        return _steps(g, a, sa16, wa16, pl.coarse_steps, 1, tsp, H, W, work, pool)
    a, sa16, wa16 = _weights(c, 1.0, work, pool)
    _steps(g, a, sa16, wa16, pl.pre, 1, t if tp is None else tp, H, W, work, pool)
    # restriction: the field by its conductance-weighted mean, the
    # conductance by its power mean (as restrict_conductance)
    r = _restricted(g, c, H, W, pool)
    h, w = r.shape[1:]
    gc = np.zeros((C, h, w), _F32)
    np.divide(r[:C], r[C], out=gc, where=r[C] > _EPS)
    cc = r[C + 1]
    np.divide(_F32(1.0), cc, out=cc)
    np.sqrt(cc, out=cc)
    np.sqrt(cc, out=cc)                          # (mean c^-4)^(-1/4)
    cc[cc < _F32(C_CUT)] = 0.0
    cc = np.array(cc)
    del r
    if np.ndim(t) == 0:
        tc = (float(t) - (pl.pre + pl.post)) * 0.25
    else:
        tc = restrict(t)
        tc -= _F32(pl.pre + pl.post)
        tc *= _F32(0.25)
    ucp = padded(gc)
    del gc
    _level(ucp, cc, tc, pl, level + 1, pool, work)
    uc = inner(ucp, h, w)
    # prolongation of (cc u, cc): bilinear, weighted by the coarse conductance
    inv, shift = level_blend(pl, level)
    wgt = None
    if np.ndim(t) == 0:
        wgt = min(max(float(t) * inv + shift, 0.0), 1.0)
    if wgt is None or wgt > 0.0:
        _prolong_blend(g, a, tp, uc, cc, wgt, inv, shift, H, W, work, pool)
    del uc, ucp, cc
    _steps(g, a, sa16, wa16, pl.post, pl.pre + 1, t if tp is None else tp, H, W, work, pool)
    return g
