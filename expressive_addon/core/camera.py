"""Camera projection as Blender computes it, in NumPy (no bpy).

Lets the passes of any frame be mapped to world units without a depsgraph,
so it is safe in render handlers. Follows Blender's viewplane rules
(``BKE_camera_params_compute_viewplane``): sensor fit, shift, pixel aspect.
"""

import numpy as np


def projection_matrix(projection, *, lens, sensor_width, sensor_height, sensor_fit, ortho_scale,
                      shift_x, shift_y, clip_start, clip_end, width, height,
                      aspect_x=1.0, aspect_y=1.0):
    """4x4 camera-to-clip matrix (OpenGL convention) for a ``width`` x ``height`` frame.

    projection: 'PERSP' or 'ORTHO'; sensor_fit: 'AUTO', 'HORIZONTAL' or 'VERTICAL'.
    """
    if width <= 0 or height <= 0:
        raise ValueError("projection_matrix needs a non-empty frame, got %sx%s" % (width, height))
    xasp, yasp = width * aspect_x, height * aspect_y
    if sensor_fit == 'AUTO':
        fit = 'HORIZONTAL' if xasp >= yasp else 'VERTICAL'
        sensor = sensor_width
    else:
        fit = sensor_fit
        sensor = sensor_width if fit == 'HORIZONTAL' else sensor_height
    if projection == 'ORTHO':
        pixsize = ortho_scale
    elif projection == 'PERSP':
        pixsize = sensor * clip_start / lens
    else:
        raise ValueError("unsupported projection %r" % (projection,))
    viewfac = xasp if fit == 'HORIZONTAL' else yasp
    pixsize /= viewfac
    xmin = -0.5 * xasp + shift_x * viewfac
    xmax = 0.5 * xasp + shift_x * viewfac
    ymin = -0.5 * yasp + shift_y * viewfac
    ymax = 0.5 * yasp + shift_y * viewfac
    xmin, xmax, ymin, ymax = (v * pixsize for v in (xmin, xmax, ymin, ymax))
    n, f = clip_start, clip_end
    m = np.zeros((4, 4))
    if projection == 'PERSP':
        m[0, 0] = 2 * n / (xmax - xmin)
        m[1, 1] = 2 * n / (ymax - ymin)
        m[0, 2] = (xmax + xmin) / (xmax - xmin)
        m[1, 2] = (ymax + ymin) / (ymax - ymin)
        m[2, 2] = -(f + n) / (f - n)
        m[2, 3] = -2 * f * n / (f - n)
        m[3, 2] = -1.0
    else:
        m[0, 0] = 2 / (xmax - xmin)
        m[1, 1] = 2 / (ymax - ymin)
        m[0, 3] = -(xmax + xmin) / (xmax - xmin)
        m[1, 3] = -(ymax + ymin) / (ymax - ymin)
        m[2, 2] = -2 / (f - n)
        m[2, 3] = -(f + n) / (f - n)
        m[3, 3] = 1.0
    return m


def unproject(depth, projection, projection_matrix, matrix_world, full_size, region):
    """World position (H, W, 3) float32 of each pixel centre at its view-axis
    ``depth`` (NaN on background): the inverse of the camera projection.

    ``projection`` 'PERSP' or 'ORTHO'; ``projection_matrix`` the 4x4
    camera-to-clip matrix of the full frame (``full_size`` = (W, H) pixels);
    ``region`` = (x0, y0, w, h) of the rendered part, y0 from the top;
    ``matrix_world`` 4x4 camera-to-world. Row 0 of ``depth`` is the top.
    Used as an anchor for coherent noise: the same surface point keeps its
    coordinates while the camera moves.
    """
    d = np.asarray(depth, np.float64)
    if d.ndim != 2:
        raise ValueError("depth must have shape (H, W); got %s" % (d.shape,))
    H, W = d.shape
    P = np.asarray(projection_matrix, np.float64)
    M = np.asarray(matrix_world, np.float64)
    Wf, Hf = float(full_size[0]), float(full_size[1])
    x0, y0 = float(region[0]), float(region[1])
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
    ndc_x = 2.0 * (cols + x0 + 0.5) / Wf - 1.0
    ndc_y = 1.0 - 2.0 * (rows + y0 + 0.5) / Hf
    ok = np.isfinite(d) & (d > 0)
    d = np.where(ok, d, np.nan)
    if projection == 'ORTHO':
        x = (ndc_x - P[0, 3] - P[0, 2] * -d) / P[0, 0]
        y = (ndc_y - P[1, 3] - P[1, 2] * -d) / P[1, 1]
    elif projection == 'PERSP':
        x = d * (ndc_x + P[0, 2]) / P[0, 0]
        y = d * (ndc_y + P[1, 2]) / P[1, 1]
    else:
        raise ValueError("projection must be 'PERSP' or 'ORTHO'; got %r" % (projection,))
    out = np.empty((H, W, 3), np.float32)
    for i in range(3):      # row by row of M: no (H, W, 4) temporary
        out[..., i] = M[i, 0] * x + M[i, 1] * y - M[i, 2] * d + M[i, 3]
    return out
