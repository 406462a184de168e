"""Editing an apparent relief map by picking shapes (thesis 3.1 and 5.1.1:
"users paint the map, or pick a shape on the object to select it").

A pixel's principal curvatures place it at one point (x, y) of the shape
domain (:func:`shape_at`); :func:`raise_shape` raises (or lowers) the relief
map around that point with a smooth bump, so every pixel of that shape type,
anywhere in the picture, gets a higher relief value r.

Map layout: that of :mod:`core.toon` (``relief_map_lookup``): NumPy image
order, row 0 at the top; column j is x_j = -1 + (2j + 1)/W (x =
tanh(alpha k_max), left to right), row i is y_i = 1 - (2i + 1)/H (y =
tanh(alpha k_min), top to bottom). Float32 out, no bpy.
"""

from __future__ import annotations

import numpy as np

from . import toon
from ._checks import f32, param

__all__ = ["shape_at", "texel_centres", "texel_at", "bump", "raise_shape"]

_F32 = np.float32


def shape_at(k1, k2, alpha, symmetric=True):
    """(x, y) in (-1, 1)^2 where the relief-map lookup of curvatures (k1, k2)
    reads: (tanh(alpha k1), tanh(alpha k2)), sorted x >= y with ``symmetric``
    (as :func:`core.toon.relief_uv`, which the Expressive Relief Map group
    follows). Python floats for scalar input, float32 arrays otherwise."""
    x, y = toon.normalise_curvatures(k1, k2, alpha)
    if symmetric:
        x, y = np.maximum(x, y), np.minimum(x, y)
    if x.ndim == 0:
        return float(x), float(y)
    return x.astype(_F32, copy=False), y.astype(_F32, copy=False)


def texel_centres(shape):
    """``(xs, ys)``: the domain x of each column (W,) and y of each row (H,) of a
    map of ``shape`` (H, W, ...). Float64."""
    h, w = int(shape[0]), int(shape[1])
    xs = -1 + (2 * np.arange(w) + 1) / w
    ys = 1 - (2 * np.arange(h) + 1) / h
    return xs, ys


def texel_at(shape, x, y):
    """``(row, column)`` of the texel of a map of ``shape`` nearest to the domain
    point (x, y) (clamped to the map)."""
    h, w = int(shape[0]), int(shape[1])
    col = int(np.clip(np.floor((float(x) + 1) / 2 * w), 0, w - 1))
    row = int(np.clip(np.floor((1 - float(y)) / 2 * h), 0, h - 1))
    return row, col


def _weight(d2, radius):
    """(1 - d^2/r^2)^2 inside the radius, 0 outside: 1 at the centre, smooth
    (zero slope) at the rim, exactly 0 beyond it."""
    t = np.clip(1 - d2 / (radius * radius), 0.0, 1.0)
    return t * t


def bump(shape, x, y, *, radius=0.15, symmetric=True):
    """The (H, W) float32 weight in [0, 1] of a brush centred at the domain point
    (x, y): (1 - d^2/radius^2)^2 for a texel centre at domain distance
    d < radius, else 0. With ``symmetric`` it is the maximum of that and its
    mirror centred at (y, x) (the mirror image about the diagonal x = y:
    shape types (k1, k2) and (k2, k1) are the same), so a map symmetric about
    the diagonal (``m == m[::-1, ::-1].T`` for square maps) stays so."""
    x = float(param(x, "x", -1.0, 1.0))
    y = float(param(y, "y", -1.0, 1.0))
    radius = float(param(radius, "radius", 0.0, lo_open=True))
    xs, ys = texel_centres(shape)
    X, Y = xs[None, :], ys[:, None]
    w = _weight((X - x) ** 2 + (Y - y) ** 2, radius)
    if symmetric:
        w = np.maximum(w, _weight((X - y) ** 2 + (Y - x) ** 2, radius))
    return w.astype(_F32)


def raise_shape(relief_map, x, y, *, radius=0.15, amount=1.0, symmetric=True):
    """A copy of ``relief_map`` (H, W) raised around the shape-domain point (x, y)
    in [-1, 1]^2 (see :func:`shape_at`), as a brush of opacity ``amount``:

        m' = m + a w (1 - m)   for a = amount >= 0 (towards 1: selected)
        m' = m + a w m         for a < 0           (towards 0: lowering)

    with w the :func:`bump` of ``radius`` (domain units: the domain is 2 wide)
    at (x, y), mirrored about the diagonal with ``symmetric``. With
    amount = 1 the texel at the centre becomes 1; texels farther than
    ``radius`` from (x, y) (and from (y, x)) are unchanged. ``amount`` is in
    [-1, 1]. The input is clipped to [0, 1] first and the result lies in
    [0, 1]. Float32 (H, W); the input is not modified.
    """
    m = f32(relief_map)
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ValueError(f"relief_map must be a 2D greyscale array; got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("relief_map has non-finite values")
    a = float(param(amount, "amount", -1.0, 1.0))
    w = bump(m.shape, x, y, radius=radius, symmetric=symmetric)
    m = np.clip(m, 0.0, 1.0)
    target = 1.0 - m if a >= 0 else m
    out = m + _F32(a) * w * target
    return np.clip(out, 0.0, 1.0).astype(_F32)
