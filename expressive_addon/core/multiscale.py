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

__all__ = ["Plan", "plan", "diffuse", "restrict", "restrict_conductance", "prolong",
           "cells", "DEFAULT_PRE", "DEFAULT_POST", "DEFAULT_COARSE_MAX", "MIN_LEVEL_SIZE"]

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


def _pad_axis(a, axis, before, after):
    """``a`` with ``before`` / ``after`` copies of its first / last slice along ``axis``."""
    if not before and not after:
        return a
    n = a.shape[axis]
    shape = list(a.shape)
    shape[axis] = n + before + after
    out = np.empty(shape, a.dtype)
    out[_sl(a.ndim, axis, slice(before, before + n))] = a
    if before:
        out[_sl(a.ndim, axis, slice(0, before))] = a[_sl(a.ndim, axis, slice(0, 1))]
    if after:
        out[_sl(a.ndim, axis, slice(before + n, None))] = a[_sl(a.ndim, axis, slice(n - 1, n))]
    return out


def _axis_restrict(a, axis):
    n = a.shape[axis]
    m = cells(n)
    o = (2 * m - n) // 2
    p = _pad_axis(a, axis, o, 2 * m - n - o)          # cell i = pixels 2i, 2i + 1 of p
    out = np.add(p[_sl(a.ndim, axis, slice(0, 2 * m, 2))], p[_sl(a.ndim, axis, slice(1, 2 * m, 2))])
    out *= _F32(0.5)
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
    r = _axis_restrict(a[..., ::-1, :], a.ndim - 2)[..., ::-1, :]
    return _axis_restrict(r, a.ndim - 1)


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
    g = np.array(grad, _F32, copy=True)
    squeeze = g.ndim == 2
    if squeeze:
        g = g[None]
    c = np.asarray(conductance, _F32)
    if c.shape != g.shape[1:]:
        raise ValueError(f"conductance shape {c.shape} does not match the field's {g.shape[1:]}")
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
    try:
        out = _level(g, c, t, the_plan, 0, pool)
    finally:
        if pool is not None:
            pool.shutdown()
    return out[0] if squeeze else out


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
    return binomial_rows(x, 0, x.shape[-2], top=True, bottom=True)


def step_weights(c):
    """(a, S(a)) of a level: ``a = sqrt(c)`` and its binomial filter."""
    a = np.sqrt(np.maximum(np.asarray(c, _F32), _F32(0.0)))
    return a, binomial(a)


def _steps(g, a, sa, n, first, t, dt, pool=None):
    """``n`` steps numbered from ``first`` (1-based), in place, of

        g' = g + (dt / 1/4) a (S(a g) - g S(a)),

    S the binomial filter (:func:`binomial`), i.e. the flux
    ``k_q sqrt(c_p c_q) (g_q - g_p)`` from each of the 8 neighbours q with
    the binomial weights k_q: an explicit Perona-Malik step on the 3x3
    binomial stencil, which spreads as far as a 4-neighbour step of ``dt``
    and is stable for ``dt <= 1/4``. A pixel with c = 0 neither gives nor
    takes. (The compositor's Filter node clamps negatives: it filters the
    positive and negative parts of ``a g`` apart, which is the same sum.)
    Pixel p takes step j only where its time ``t(p) + 1/2 > j``."""
    if n <= 0 or dt <= 0:
        return g
    lam = _F32(dt / 0.25)
    if np.ndim(t) == 0:
        k = min(n, int(math.floor(float(t) + 0.5 - (first - 1))))
    else:
        k = n
    if k <= 0:
        return g
    C, H, W = g.shape
    x = np.empty_like(g)
    wa = a * lam                                  # a (dt / 1/4), once per call
    bands = _bands(H, pool)

    def products(rows):
        r0, r1 = rows
        np.multiply(g[:, r0:r1], a[r0:r1], out=x[:, r0:r1])

    def update(rows, i):
        r0, r1 = rows
        h0, h1 = max(r0 - 1, 0), min(r1 + 1, H)
        d = binomial_rows(x[:, h0:h1], r0 - h0, r1 - h0, top=r0 == 0, bottom=r1 == H)
        gs = g[:, r0:r1] * sa[r0:r1]
        d -= gs
        if np.ndim(t) == 0:
            d *= wa[r0:r1]
        else:
            d *= wa[r0:r1] * (t[r0:r1] > _F32(first - 0.5 + i))
        g[:, r0:r1] += d

    for i in range(k):
        _map(pool, products, bands)
        _map(pool, lambda rows: update(rows, i), bands)
    return g


def _bands(H, pool):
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


def binomial_rows(x, i0, i1, top, bottom):
    """Rows [i0, i1) of :func:`binomial` of ``x`` (..., h, W), where ``x``
    holds those rows and at most one row of halo on each side; ``top`` /
    ``bottom``: the band touches the image's first / last row (edge
    replication there)."""
    up = x[..., i0 - 1:i1 - 1, :] if i0 > 0 else None
    dn = x[..., i0 + 1:i1 + 1, :] if i1 < x.shape[-2] else None
    mid = x[..., i0:i1, :]
    y = mid * _F32(2.0)
    if up is not None and up.shape[-2] == mid.shape[-2]:
        y += up
    else:
        y[..., 1:, :] += mid[..., :-1, :]
        y[..., :1, :] += mid[..., :1, :] if top else x[..., i0 - 1:i0, :]
    if dn is not None and dn.shape[-2] == mid.shape[-2]:
        y += dn
    else:
        y[..., :-1, :] += mid[..., 1:, :]
        y[..., -1:, :] += mid[..., -1:, :] if bottom else x[..., i1:i1 + 1, :]
    z = y * _F32(2.0)
    z[..., :, 1:] += y[..., :, :-1]
    z[..., :, :1] += y[..., :, :1]
    z[..., :, :-1] += y[..., :, 1:]
    z[..., :, -1:] += y[..., :, -1:]
    z *= _F32(1.0 / 16.0)
    return z


def _level(g, c, t, pl, level, pool=None):
    a, sa = step_weights(c)
    if level >= pl.levels:
        # the coarsest level's steps are of coarse_dt: count the time in them
        return _steps(g, a, sa, pl.coarse_steps, 1, t * (0.25 / pl.coarse_dt), pl.coarse_dt, pool)
    _steps(g, a, sa, pl.pre, 1, t, 0.25, pool)
    C, H, W = g.shape
    # restriction: (c g, c) in one pass; the conductance by its power mean
    packed = np.empty((C + 1, H, W), _F32)
    np.multiply(g, c, out=packed[:C])
    packed[C] = c
    r = restrict(packed)
    gc = np.zeros((C, r.shape[1], r.shape[2]), _F32)
    np.divide(r[:C], r[C], out=gc, where=r[C] > _EPS)
    del packed, r
    cc = restrict_conductance(c)
    if np.ndim(t) == 0:
        tc = (float(t) - (pl.pre + pl.post)) * 0.25
    else:
        tc = restrict(t)
        tc -= _F32(pl.pre + pl.post)
        tc *= _F32(0.25)
    uc = _level(gc, cc, tc, pl, level + 1, pool)
    # prolongation of (cc u, cc) in one pass: bilinear, weighted by the coarse conductance
    packed = np.empty((C + 1,) + cc.shape, _F32)
    np.multiply(uc, cc, out=packed[:C])
    packed[C] = cc
    p = prolong(packed, (H, W))
    pden = p[C]
    up = p[:C]
    np.divide(up, pden, out=up, where=pden > _EPS)
    gate = (pden > _EPS) & (c > 0)
    inv, shift = level_blend(pl, level)
    if np.ndim(t) == 0:
        w = min(max(float(t) * inv + shift, 0.0), 1.0)
        if w <= 0.0:
            gate = None
        else:
            gate = gate.astype(_F32)
            if w < 1.0:
                gate *= _F32(w)
    else:
        w = t * _F32(inv)
        w += _F32(shift)
        gate = gate * np.clip(w, 0.0, 1.0)
    if gate is not None:
        up -= g
        up *= gate
        g += up
    del p, up
    _steps(g, a, sa, pl.post, pl.pre + 1, t, 0.25, pool)
    return g
