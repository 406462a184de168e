"""Hybrid "apparent relief" descriptor (thesis section 4.2.2; NPAR 2008).

The object-space tensor II (Rusinkiewicz, see ``mesh_curvature``) keeps its
principal directions, and its magnitude is replaced by a view-dependent
curvature strength L measured on the screen-space normal map:

1. nx and ny are convolved with separable Gaussian derivatives at scale
   sigma (``gaussian_derivatives``);
2. the two gradients are combined into the Di Zenzo (1986) structure tensor
   T = [[gx.gx, gx.gy], [gx.gy, gy.gy]], gx = (dnx/dx, dny/dx),
   gy = (dnx/dy, dny/dy) (``di_zenzo``);
3. L = tanh(scale * sqrt(lambda_max(T))) in [0, 1): sqrt(lambda_max) is the
   largest directional derivative of the projected normal, in 1 / pixel
   (1 / r at the centre of an orthographic sphere of radius r pixels);
4. II' = (L / |H|) II with H = (e + g) / 2, so |H'| = L (``apparent_relief``).

Conventions (see ``expressive_addon.core``): row 0 at the top, x = columns,
y up = minus rows, tensors stored as (..., 3) arrays (e, f, g) of
[[e, f], [f, g]] in image-plane (x, y) coordinates, convex = positive.

Working set of ``apparent_relief`` for an H x W frame: peak about 16 float32
values per pixel (measured 126 MB at 1920 x 1080, sigma = 1), padded filter
copies included.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["gaussian_kernels", "gaussian_derivatives", "di_zenzo", "apparent_relief", "image_plane_tensor"]

# |H| below this (absolute, in the units of II) counts as zero tensor.
_TINY = 1e-12


def _check_sigma(sigma) -> float:
    try:
        s = float(sigma)
    except (TypeError, ValueError):
        raise ValueError(f"sigma must be a positive number, got {sigma!r}") from None
    if not (math.isfinite(s) and s > 0.0):
        raise ValueError(f"sigma must be a positive finite number, got {sigma!r}")
    return s


def gaussian_kernels(sigma: float):
    """1-D Gaussian and Gaussian-derivative taps at offsets -R..R, R = ceil(3 sigma).

    Returns (g, dg), float64 arrays of length 2R + 1, applied as correlations
    (out[i] = sum_k img[i + k] * w[k]). ``g`` sums to 1; ``dg`` is
    antisymmetric with sum_k k * dg[k] = 1, so it returns the exact slope of
    a linear (and of a quadratic) signal despite the truncation.
    """
    s = _check_sigma(sigma)
    radius = max(1, int(math.ceil(3.0 * s)))
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    g = np.exp(-0.5 * (k / s) ** 2)
    g /= g.sum()
    dg = k * g
    dg /= (k * dg).sum()
    return g, dg


def _correlate1d(img: np.ndarray, w: np.ndarray, axis: int) -> np.ndarray:
    """Correlation along ``axis`` with a symmetric or antisymmetric kernel,
    edge replication; loops over the taps only. Taps are paired (+k with -k)
    so that an antisymmetric kernel gives exactly zero on a constant."""
    radius = (len(w) - 1) // 2
    odd = w[radius] == 0.0 and np.allclose(w, -w[::-1])
    pad = [(0, 0)] * img.ndim
    pad[axis] = (radius, radius)
    p = np.pad(img, pad, mode="edge")
    n = img.shape[axis]
    index = [slice(None)] * img.ndim

    def shifted(k):
        index[axis] = slice(radius + k, radius + k + n)
        return p[tuple(index)]

    out = np.zeros(img.shape, dtype=np.float32)
    if not odd:
        out += np.float32(w[radius]) * shifted(0)
    for k in range(1, radius + 1):
        pair = shifted(k) - shifted(-k) if odd else shifted(k) + shifted(-k)
        out += np.float32(w[radius + k]) * pair
    return out


def _check_image(img, name="img") -> np.ndarray:
    a = np.asarray(img)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} must be a non-empty (H, W) array, got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")
    a = a.astype(np.float32)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def gaussian_derivatives(img, sigma: float):
    """Gaussian derivatives (d/dx, d/dy) of a single-channel image.

    Thesis 4.2.2: g_x(p, sigma) = g'(p_x, sigma) g(p_y, sigma) and
    g_y = g(p_x) g'(p_y), applied separably; see ``gaussian_kernels``.

    Parameters
    ----------
    img : (H, W) array of float, finite.
    sigma : float > 0, scale in pixels; kernels are truncated at ceil(3 sigma).

    Returns
    -------
    (dx, dy) : two (H, W) float32 arrays, per pixel; x = columns (right),
        y = up (toward row 0), so dy = -d/drow. Borders are edge-replicated
        (derivatives fade toward zero within 3 sigma of the border).
    """
    return _derivatives(_check_image(img), sigma)


def _derivatives(a: np.ndarray, sigma: float):
    g, dg = gaussian_kernels(sigma)
    dx = _correlate1d(_correlate1d(a, g, axis=0), dg, axis=1)
    d_row = _correlate1d(_correlate1d(a, g, axis=1), dg, axis=0)
    return dx, -d_row


def _check_normal(normal) -> np.ndarray:
    n = np.asarray(normal)
    if n.ndim != 3 or n.shape[2] not in (2, 3) or n.shape[0] == 0 or n.shape[1] == 0:
        raise ValueError(f"normal must have shape (H, W, 3) or (H, W, 2), got {n.shape}")
    if not np.issubdtype(n.dtype, np.floating):
        raise ValueError(f"normal must be floating point, got dtype {n.dtype}")
    return n


def _dominant_eigenvalue(t: np.ndarray) -> np.ndarray:
    a, b, c = t[..., 0], t[..., 1], t[..., 2]
    return 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)


def di_zenzo(normal, sigma: float, *, return_tensor: bool = False):
    """Di Zenzo structure tensor of the projected normal (nx, ny).

    Thesis 4.2.2 ([Zen86]): gx = (dnx/dx, dny/dx), gy = (dnx/dy, dny/dy),
    T = [[gx.gx, gx.gy], [gx.gy, gy.gy]], derivatives from
    ``gaussian_derivatives`` at scale ``sigma``.

    Parameters
    ----------
    normal : (H, W, 3) or (H, W, 2) float array, camera-space normal map
        (only nx, ny are used); must be finite.
    sigma : float > 0, derivative scale in pixels.
    return_tensor : also return T.

    Returns
    -------
    lam : (H, W) float32, dominant eigenvalue of T (>= 0), in 1 / pixel**2.
    T : (H, W, 3) float32 (T11, T12, T22), only if ``return_tensor``.
    """
    n = _check_normal(normal)[..., :2].astype(np.float32)
    if not np.all(np.isfinite(n)):
        raise ValueError("normal contains NaN or infinite values")
    nx_dx, nx_dy = _derivatives(n[..., 0], sigma)
    ny_dx, ny_dy = _derivatives(n[..., 1], sigma)
    t = np.empty(n.shape[:2] + (3,), dtype=np.float32)
    t[..., 0] = nx_dx * nx_dx + ny_dx * ny_dx
    t[..., 1] = nx_dx * nx_dy + ny_dx * ny_dy
    t[..., 2] = nx_dy * nx_dy + ny_dy * ny_dy
    lam = np.maximum(_dominant_eigenvalue(t), 0.0).astype(np.float32)
    return (lam, t) if return_tensor else lam


def apparent_relief(
    normal,
    tensor_os,
    *,
    sigma: float = 1.0,
    scale: float = 1.0,
    valid=None,
    min_mean_ratio: float = 0.05,
):
    """Apparent relief tensor II' = (L / |H|) II (thesis 4.2.2, NPAR 2008).

    Parameters
    ----------
    normal : (H, W, 3) or (H, W, 2) float array
        Camera-space normal map; nx, ny drive L.
    tensor_os : (H, W, 3) float array
        Object-space tensor II = [[e, f], [f, g]] per pixel as (e, f, g), in
        image-plane coordinates (the caller projects the mesh's principal
        directions to the screen), convex = positive.
    sigma : float > 0
        Derivative scale in pixels (level of detail).
    scale : float >= 0
        Gain before the tanh, in pixels: L = tanh(scale * sqrt(lambda_max)),
        lambda_max the dominant eigenvalue of ``di_zenzo(normal, sigma)``.
    valid : (H, W) bool array, optional
        Surface mask; False pixels (background) give zero tensor and L = 0,
        and their normal is replaced by (0, 0) before filtering, so NaN is
        allowed there. Default: every pixel valid.
    min_mean_ratio : float in (0, 1]
        Guard for saddles: |H| is floored at min_mean_ratio * max(|k1|, |k2|),
        so the rescaled principal curvatures stay within L / min_mean_ratio;
        elsewhere |H'| = L exactly. A tensor with max(|k1|, |k2|) <= 1e-12
        gives zero.

    Returns
    -------
    tensor : (H, W, 3) float32 (e', f', g'), same eigenvectors and sign of H
        as II, |H'| = L where |H| >= min_mean_ratio * max(|k1|, |k2|).
    L : (H, W) float32 in [0, 1), zero on background.
    """
    n = _check_normal(normal)
    ii = np.asarray(tensor_os)
    h, w = n.shape[:2]
    if ii.shape != (h, w, 3):
        raise ValueError(f"tensor_os must have shape ({h}, {w}, 3), got {ii.shape}")
    if not (np.issubdtype(ii.dtype, np.floating) or np.issubdtype(ii.dtype, np.integer)):
        raise ValueError(f"tensor_os must be real numbers, got dtype {ii.dtype}")
    s = float(scale)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"scale must be a finite number >= 0, got {scale!r}")
    r = float(min_mean_ratio)
    if not (0.0 < r <= 1.0):
        raise ValueError(f"min_mean_ratio must lie in (0, 1], got {min_mean_ratio!r}")
    if valid is None:
        mask = np.ones((h, w), dtype=bool)
    else:
        mask = np.asarray(valid)
        if mask.shape != (h, w):
            raise ValueError(f"valid must have shape ({h}, {w}), got {mask.shape}")
        mask = mask.astype(bool)

    nxy = np.where(mask[..., None], n[..., :2], 0.0).astype(np.float32)
    ii = np.where(mask[..., None], ii, 0.0).astype(np.float32)
    if not np.all(np.isfinite(nxy)):
        raise ValueError("normal contains NaN or infinite values on valid pixels")
    if not np.all(np.isfinite(ii)):
        raise ValueError("tensor_os contains NaN or infinite values on valid pixels")

    lam = di_zenzo(nxy, sigma)
    L = np.tanh(s * np.sqrt(lam)).astype(np.float32)
    L[~mask] = 0.0

    e, f, g = ii[..., 0], ii[..., 1], ii[..., 2]
    mean = 0.5 * (e + g)
    kmax = np.abs(mean) + np.hypot(0.5 * (e - g), f)  # max(|k1|, |k2|)
    nonzero = kmax > _TINY
    denom = np.maximum(np.abs(mean), r * kmax)
    factor = np.where(nonzero, L / np.where(nonzero, denom, 1.0), 0.0).astype(np.float32)
    return ii * factor[..., None], L


def image_plane_tensor(k1, k2, dir1, valid=None):
    """Per-pixel tensor (e, f, g) from principal curvatures and an image-plane direction.

    II = k1 t1 t1^T + k2 t2 t2^T with t1 = dir1 / |dir1| (x right, y up) and
    t2 = t1 rotated by +90 degrees. Pixels whose direction is (nearly) zero,
    e.g. a principal direction pointing at the camera, or where ``valid`` is
    False, get zero. Returns (H, W, 3) float32.
    """
    k1 = np.asarray(k1, np.float32)
    k2 = np.asarray(k2, np.float32)
    d = np.asarray(dir1, np.float32)
    if k1.shape != k2.shape or k1.ndim != 2 or d.shape != k1.shape + (2,):
        raise ValueError("image_plane_tensor needs (H, W) k1, k2 and (H, W, 2) dir1, got %s, %s, %s"
                         % (k1.shape, k2.shape, d.shape))
    norm = np.hypot(d[..., 0], d[..., 1])
    ok = norm > 1e-6
    if valid is not None:
        ok &= np.asarray(valid, bool)
    safe = np.where(ok, norm, 1.0)
    cx, cy = d[..., 0] / safe, d[..., 1] / safe
    out = np.empty(k1.shape + (3,), np.float32)
    out[..., 0] = k1 * cx * cx + k2 * cy * cy
    out[..., 1] = (k1 - k2) * cx * cy
    out[..., 2] = k1 * cy * cy + k2 * cx * cx
    out[~ok] = 0.0
    return out
