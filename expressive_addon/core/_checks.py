"""Parameter validation shared by the shading-style modules (private)."""

from __future__ import annotations

import numpy as np

_F32 = np.float32


def param(x, name, lo=None, hi=None, *, lo_open=False, hi_open=False):
    """``x`` as a float32 array (a scalar or anything that broadcasts), checked
    finite and inside the interval; a ValueError names the parameter."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number or array; got {x!r}") from None
    bad = ~np.isfinite(a)
    if lo is not None:
        bad |= (a <= lo) if lo_open else (a < lo)
    if hi is not None:
        bad |= (a >= hi) if hi_open else (a > hi)
    if np.any(bad):
        left = "(" if lo_open or lo is None else "["
        right = ")" if hi_open or hi is None else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        shown = x if a.ndim == 0 else f"array with {int(np.count_nonzero(bad))} bad value(s)"
        raise ValueError(f"{name} must be finite and in {left}{lo_s}, {hi_s}{right}; got {shown!r}")
    return a.astype(_F32)


def count(x, name, lo=1):
    """A positive integer parameter."""
    try:
        ok = float(x) == int(x)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or int(x) < lo:
        raise ValueError(f"{name} must be an integer >= {lo}; got {x!r}")
    return int(x)


def f32(x):
    """Data array as float32 (no copy when it already is)."""
    return np.asarray(x, dtype=_F32)


def vec3(x, name):
    a = f32(x)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3); got {a.shape}")
    return a
