"""Display images of passes: pure NumPy, float32 in [0, 1], rows top-down."""

import numpy as np


def linear_to_srgb(rgb):
    """sRGB transfer function (IEC 61966-2-1) of scene-linear values clipped to [0, 1]."""
    x = np.clip(np.asarray(rgb, dtype=np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def normal_rgb(normal, coverage=None, background=0.0):
    """Camera-space normals as colour, (n + 1) / 2 per channel; ``background`` elsewhere."""
    n = np.asarray(normal, dtype=np.float32)
    if n.ndim != 3 or n.shape[2] != 3:
        raise ValueError("normal_rgb needs an (H, W, 3) normal map, got shape %s" % (n.shape,))
    rgb = np.clip(0.5 * (n + 1.0), 0.0, 1.0)
    if coverage is not None:
        rgb = np.where(np.asarray(coverage, bool)[..., None], rgb, np.float32(background))
    return rgb.astype(np.float32)


def depth_grey(depth, coverage=None, background=0.0):
    """Depth as grey: nearest covered pixel white, farthest dark grey (0.15), background black.

    The ramp is linear in depth over the covered range of this frame.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError("depth_grey needs an (H, W) depth map, got shape %s" % (d.shape,))
    cov = np.isfinite(d) if coverage is None else (np.asarray(coverage, bool) & np.isfinite(d))
    out = np.full(d.shape, np.float32(background), np.float32)
    if not cov.any():
        return out
    near, far = float(d[cov].min()), float(d[cov].max())
    span = far - near if far > near else 1.0
    out[cov] = 1.0 - 0.85 * (d[cov] - near) / span
    return out
