"""Importance maps for the descriptor's per-pixel level of detail (thesis 4.3.3, figs 4.5, 4.7).

An importance map holds values in [0, 1]; pixel p diffuses for
``round(importance * iterations)`` steps, so importance 0 keeps the finest
detail and 1 gives the coarsest scale. Pure NumPy, float32.
"""

import numpy as np


def from_depth(depth, focus, falloff, *, sharp_in_focus=True):
    """Importance from the distance to a focus depth (a depth-of-field of detail).

    ``sharp_in_focus``: pixels at ``focus`` keep full detail (importance 0)
    and the importance rises to 1 as ``|depth - focus|`` reaches ``falloff``
    (smoothstep), so detail fades away from the focus. False inverts it.
    Background (non-finite depth) gets 0.
    """
    if not np.isfinite(focus) or not np.isfinite(falloff) or falloff <= 0:
        raise ValueError("importance.from_depth needs a finite focus and a falloff > 0, got "
                         "focus=%r falloff=%r" % (focus, falloff))
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError("importance.from_depth needs an (H, W) depth map, got shape %s" % (d.shape,))
    ok = np.isfinite(d)
    x = np.clip(np.abs(np.where(ok, d, focus) - np.float32(focus)) / np.float32(falloff), 0, 1)
    s = x * x * (3 - 2 * x)
    imp = s if sharp_in_focus else 1 - s
    return np.where(ok, imp, 0).astype(np.float32)


def from_point(shape, centre, radius):
    """Importance from the image distance to a focus point (x, y-up pixel coordinates).

    0 at ``centre``, rising smoothly to 1 at ``radius`` pixels.
    """
    h, w = shape
    if radius <= 0:
        raise ValueError("importance.from_point needs a radius > 0, got %r" % (radius,))
    cols = np.arange(w, dtype=np.float32) + 0.5
    ys = h - (np.arange(h, dtype=np.float32) + 0.5)
    dx = cols[None, :] - np.float32(centre[0])
    dy = ys[:, None] - np.float32(centre[1])
    x = np.clip(np.sqrt(dx * dx + dy * dy) / np.float32(radius), 0, 1)
    return (x * x * (3 - 2 * x)).astype(np.float32)
