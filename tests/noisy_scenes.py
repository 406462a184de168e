"""Scan-like test inputs shared by the core and compositor line tests (issue 19)."""

import numpy as np

from expressive_addon.core import line_layers, lines

_F32 = np.float32


def noisy_sphere(H=96, W=128, radius=34.0, noise=0.05, seed=5):
    """View-axis depth of a sphere in front of the sky, with scan-like bumps
    (smooth random depth noise) on it."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    X, Y = (xx + 0.5 - W / 2) / radius, (yy + 0.5 - H / 2) / radius
    r2 = X * X + Y * Y
    hit = r2 < 1
    bumps = rng.normal(size=(H // 4 + 2, W // 4 + 2))
    bumps = np.kron(bumps, np.ones((4, 4)))[:H, :W]
    k = np.array([1, 4, 6, 4, 1], float) / 16
    for _ in range(2):
        bumps = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), 0, bumps)
        bumps = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), 1, bumps)
    z = np.sqrt(np.clip(1 - r2, 0, 1))
    depth = np.where(hit, 1000.0 - radius * z + noise * radius * bumps, np.inf)
    return depth.astype(_F32)


def contour_profiles(depth):
    h, th = lines.features("contour", depth=depth)
    h = h / _F32(line_layers.contour_depth_scale(depth))
    g = lines.singularity(th, depth=depth)
    return lines.extract_profiles(h, th, g, samples=4)
