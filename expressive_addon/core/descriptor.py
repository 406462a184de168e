"""View-centred curvature descriptor (thesis section 4.3; Vergne et al., "Light
Warping for Enhanced Surface Depiction", SIGGRAPH 2009).

From a camera-space normal map and a depth map only, build per pixel the
second-order tensor II = [[e, f], [f, g]] of the height field the camera sees,
at a scale chosen by Perona-Malik anisotropic diffusion of its gradient:

1. ``g0 = -(nx, ny) / max(nz, eps)**foreshortening``  (4.3.2);
2. silhouette weight ``ws`` (Sobel of log depth, so the threshold is relative)
   and crease weight ``wc`` (dihedral angle to the 3x3 neighbours); conductance
   ``c = 1 - max(ws, wc)``  (4.3.4, steps 1-2);
3. ``dg/ds = div(c grad g)`` iterated ``I(p)`` times  (4.3.3, [PM90]);
4. ``II = -Sobel(g_s)``, lerped toward the zero matrix by ``c``  (4.3.4, step 7);
5. closed-form eigen-decomposition: ``k1 >= k2``, ``dir1``, ``dir2``.

Conventions (see :mod:`expressive_addon.core`): row 0 is the top of the image;
image-plane vectors are (x, y) with x = column and y *up* (= -row); depth is the
view-axis distance, background where it is inf, NaN or <= 0. Curvature is
reported **convex = positive** (the thesis shows convexities negative). Units
are 1/pixel unless ``pixel_size`` is given. Background pixels hold zero in
every output field; use ``Descriptor.valid``.

Pure NumPy, float32 end to end; no ``bpy``. :func:`compute` works on bands of
rows (3x3 stencils need one row of halo) so that its temporaries stay in cache,
each band padded by one replicated pixel and flattened so that a neighbour is a
fixed offset and every NumPy operation one contiguous loop, and spreads them
over threads (NumPy releases the GIL in its loops); results do not depend on
the number of threads, bit for bit.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .multiscale import const as _const

__all__ = [
    "Descriptor",
    "compute",
    "gradient_from_normals",
    "silhouette_weight",
    "crease_weight",
    "diffuse",
    "MAX_ITERATIONS",
    "diffusion_sigma",
    "iterations_for_scale",
    "rescaled_iterations",
    "tensor_from_gradient",
    "principal",
    "shape_index",
    "curvedness",
    "exaggerate",
    "visualise",
    "DEFAULT_SILHOUETTE_THRESHOLD",
    "DEFAULT_CREASE_ANGLE",
]

#: |grad log depth| per pixel at which a pixel is fully a silhouette; the ramp
#: starts at half this value. A depth step of relative size h between two
#: pixels gives about h/2 on both of them, so steps above 4 % of the depth are
#: full silhouettes and steps below 2 % are ignored.
DEFAULT_SILHOUETTE_THRESHOLD = 0.02

#: Dihedral angle (radians) at which a pixel is fully a crease; the ramp (in
#: cosine) starts at half this angle.
DEFAULT_CREASE_ANGLE = float(np.radians(40.0))

_F32 = np.float32
_BLOCK_PIXELS = 1 << 17     # pixels per band of rows: 512 kB per float32 plane
_MIN_THREADED_PIXELS = 1 << 17


@dataclass
class Descriptor:
    """Per-pixel output of :func:`compute`. All arrays are float32 except
    ``valid``; H, W is the image size. Zero wherever ``valid`` is False.

    k1, k2      (H, W)    principal curvatures, k1 >= k2, convex positive.
    dir1, dir2  (H, W, 2) unit principal directions (x right, y up); dir2 is
                          dir1 rotated by +90 degrees. Sign is arbitrary.
    mean        (H, W)    (k1 + k2) / 2, convex positive.
    gaussian    (H, W)    k1 * k2.
    tensor      (H, W, 3) (e, f, g) of II = [[e, f], [f, g]] in (x, y-up).
    gradient    (H, W, 2) diffused depth-field gradient g_s, (x, y-up).
    silhouette  (H, W)    ws in [0, 1].
    crease      (H, W)    wc in [0, 1].
    conductance (H, W)    c = 1 - max(ws, wc) in [0, 1].
    valid       (H, W)    bool, False on background.
    """

    k1: np.ndarray
    k2: np.ndarray
    dir1: np.ndarray
    dir2: np.ndarray
    mean: np.ndarray
    gaussian: np.ndarray
    tensor: np.ndarray
    gradient: np.ndarray
    silhouette: np.ndarray
    crease: np.ndarray
    conductance: np.ndarray
    valid: np.ndarray


# ---------------------------------------------------------------------------
# public entry point


def compute(
    normal,
    depth,
    *,
    foreshortening: float = 1.0,
    iterations: int = 0,
    importance=None,
    pixel_size=None,
    eps: float = 0.01,
    silhouette_threshold: float = DEFAULT_SILHOUETTE_THRESHOLD,
    crease_angle: float = DEFAULT_CREASE_ANGLE,
    step: float = 0.25,
    workers: int | None = None,
    method: str = "multiscale",
    plan=None,
    time_scale: float = 1.0,
) -> Descriptor:
    """View-centred curvature descriptor of one frame (thesis 4.3).

    Parameters
    ----------
    normal : (H, W, 3) float
        Camera-space normals (x right, y up, z toward the camera). Renormalised
        here; zero, NaN or inf normals mark the pixel invalid. ``nz <= 0`` is
        clamped to ``eps``. Not modified.
    depth : (H, W) float
        View-axis distance. inf, NaN or <= 0 is background. Not modified.
    foreshortening : float >= 0
        Thesis f: 1 gives the exact height-field gradient (curvature grows
        without bound toward silhouettes, capped by ``eps``), 0 gives
        ``-(nx, ny)``. MeshLab's radiance-scaling shader uses 0.4.
    iterations : int >= 0
        Number of diffusion steps I (the scale of the descriptor: the kernel
        has a standard deviation of about sqrt(2 * step * I) pixels).
    importance : (H, W) float in [0, 1], optional
        Per-pixel scale: pixel p is updated for ``round(importance * iterations)``
        steps, then frozen. NaN counts as 0; values are clipped to [0, 1].
    pixel_size : float or (H, W) float, optional
        World size of a pixel (a map under perspective). Curvatures and the
        tensor are divided by it (Gaussian curvature by its square) to give
        1/world units; pixels where the map is not finite and > 0 become
        invalid. Default: 1/pixel units, which drive the automatic level of
        detail.
    eps : float > 0
        Lower bound of nz in step 1.
    silhouette_threshold : float > 0
        See :data:`DEFAULT_SILHOUETTE_THRESHOLD` (0.02).
    crease_angle : float in (0, pi], radians
        See :data:`DEFAULT_CREASE_ANGLE` (40 degrees).
    step : float in (0, 0.25]
        Explicit diffusion time step; 0.25 is the stability limit of the
        4-neighbour scheme.
    workers : int >= 1, optional
        Threads to use; default: the CPUs this process may run on (at most 8).
        Frames under 128k pixels use one.
    method : "multiscale" or "explicit"
        "multiscale" (default): the same diffusion on a pyramid
        (:mod:`core.multiscale`), whose work does not grow with
        ``iterations``; the compositor groups compute the same numbers.
        "explicit": the thesis's explicit scheme, step by step (the
        reference; its cost grows linearly with ``iterations``).
    plan : multiscale.Plan, optional
        The pyramid to use (multiscale only); default
        ``multiscale.plan(iterations, shape=depth.shape)``. ``step`` is then
        ignored (the plan's steps are 1/4).
    time_scale : float in [0, 1]
        Multiscale only: multiplies every time step of the plan (a frame
        smaller than the plan's, as in the compositor's viewport).

    Returns
    -------
    Descriptor

    Notes
    -----
    Pixels whose 3x3 neighbourhood holds background are silhouettes (ws = 1),
    so the Sobel filters never read background values; the image border is
    treated by edge replication, not as a silhouette. The edge flux between
    neighbours p, q uses ``min(c_p, c_q)``: nothing crosses a silhouette or a
    crease, and background never takes part.

    Memory: the outputs are 16 float32 planes plus a bool plane (about 135 MB
    at 1920x1080); the working set adds the gradient, padded (2 planes), and
    while it diffuses the multiscale form's products and the finest level's
    weights (5 planes more, a quarter of that per coarser level; the explicit
    form: two edge-conductance planes and the int32 importance counts), the
    importance when given, and per-thread band buffers of a few MB. Measured
    peak of NumPy allocations at 1920x1080 (``benchmarks/descriptor.py``,
    tracemalloc): 157 MB at 0, 10 and 30 steps, of which 135 MB are the
    returned arrays (the diffusion's buffers are freed before those are
    made).
    """
    normal, depth = _check_maps(normal, depth)
    H, W = depth.shape
    iterations = _check_int(iterations, "iterations")
    foreshortening = _check_float(foreshortening, "foreshortening", lo=0.0)
    eps = _check_float(eps, "eps", lo=0.0, lo_open=True)
    silhouette_threshold = _check_float(
        silhouette_threshold, "silhouette_threshold", lo=0.0, lo_open=True
    )
    crease_angle = _check_float(crease_angle, "crease_angle", lo=0.0, lo_open=True, hi=np.pi)
    step = _check_float(step, "step", lo=0.0, lo_open=True, hi=0.25)
    if method not in ("multiscale", "explicit"):
        raise ValueError(f"method must be 'multiscale' or 'explicit'; got {method!r}")
    counts = None
    if method == "explicit":
        counts = _prepare_importance(importance, (H, W), iterations)
    else:
        _check_importance_shape(importance, (H, W))     # core.multiscale reads the values
    psize = _prepare_pixel_size(pixel_size, (H, W))
    workers = _resolve_workers(workers, H, W)

    from . import multiscale
    gp = np.empty((2, (H + 2) * (W + 2)), _F32)     # the gradient, padded (core.multiscale.padded)
    ws = np.empty((H, W), _F32)
    wc = np.empty((H, W), _F32)
    c = np.empty((H, W), _F32)
    valid = np.empty((H, W), bool)
    S = _block_rows(W)
    blocks = [(r, min(r + S, H)) for r in range(0, H, S)]

    pool = ThreadPoolExecutor(workers) if workers > 1 else None
    try:
        # Steps 1-2, band by band.
        def stage_a(rows):
            _singularities_and_gradient(
                normal, depth, rows, foreshortening, eps, silhouette_threshold,
                crease_angle, gp, ws, wc, c, valid,
            )

        _run(pool, stage_a, blocks)
        if not valid.any():
            return _empty(H, W)

        # Step 3.
        if method == "multiscale":
            pl = plan if plan is not None else multiscale.plan(iterations * step / 0.25, shape=(H, W))
            if pl.iterations > 0:
                multiscale.diffuse_padded(gp, c, pl, importance=importance,
                                          time_scale=time_scale, workers=workers)
        elif iterations > 0:
            grad = np.array(multiscale.inner(gp, H, W))
            _diffuse(grad, c, iterations, counts, step, pool, workers)
            gp = multiscale.padded(grad)
            del grad
        del counts

        # Steps 4-5 and units, band by band.
        out = Descriptor(
            k1=np.empty((H, W), _F32), k2=np.empty((H, W), _F32),
            dir1=np.empty((H, W, 2), _F32), dir2=np.empty((H, W, 2), _F32),
            mean=np.empty((H, W), _F32), gaussian=np.empty((H, W), _F32),
            tensor=np.empty((H, W, 3), _F32), gradient=np.empty((H, W, 2), _F32),
            silhouette=ws, crease=wc, conductance=c, valid=valid,
        )

        def stage_b(rows):
            _curvature(gp, c, psize, rows, out)

        _run(pool, stage_b, blocks)
    finally:
        if pool is not None:
            pool.shutdown()
    return out


# ---------------------------------------------------------------------------
# steps (public for reuse and tests; arrays in, arrays out)


def gradient_from_normals(nx, ny, nz, *, foreshortening=1.0, eps=0.01, valid=None, out=None):
    """Step 1 (thesis 4.3.2): ``g0 = -(nx, ny) / max(nz, eps)**foreshortening``.

    nx, ny, nz: (H, W) float32 unit normal components. Returns a (2, H, W)
    float32 array (x, y-up components; written into ``out`` if given), zero
    where ``valid`` is False. With ``foreshortening = 1`` this is the gradient
    of the height field z(x, y) seen by an orthographic camera.
    """
    nx = np.asarray(nx, _F32)
    ny = np.asarray(ny, _F32)
    nz = np.asarray(nz, _F32)
    grad = np.empty((2,) + nx.shape, _F32) if out is None else out
    if foreshortening == 0.0:
        np.negative(nx, out=grad[0])
        np.negative(ny, out=grad[1])
    else:
        s = np.maximum(nz, _const(eps, nz))
        if foreshortening != 1.0:
            np.power(s, _F32(foreshortening), out=s)
        np.divide(_F32(-1.0), s, out=s)
        np.multiply(nx, s, out=grad[0])
        np.multiply(ny, s, out=grad[1])
    if valid is not None:
        np.multiply(grad, valid, out=grad)
    return grad


def silhouette_weight(depth, valid, threshold=DEFAULT_SILHOUETTE_THRESHOLD, *, near_background=None):
    """Step 1 of the thesis algorithm: ws in [0, 1] from a Sobel filter on
    log depth (a relative threshold), ``smoothstep(threshold / 2, threshold,
    |grad log d|)`` with the Sobel normalised to a per-pixel derivative.
    Pixels with background in their 3x3 neighbourhood get ws = 1; background
    itself gets 0. depth, valid: (H, W). Returns (H, W) float32.
    """
    logd = np.zeros(depth.shape, _F32)
    np.log(depth, out=logd, where=valid)
    dx, drow = _sobel(logd)
    del logd
    np.multiply(dx, dx, out=dx)
    np.multiply(drow, drow, out=drow)
    dx += drow
    del drow
    np.sqrt(dx, out=dx)
    ws = _smoothstep(dx, 0.5 * threshold, threshold)
    if near_background is None:
        near_background = _touches_background(valid)
    np.maximum(ws, near_background, out=ws)
    np.multiply(ws, valid, out=ws)
    return ws


def _pair_dot(nx, ny, nz, bg, a, b, t, t2):
    """``n[a] . n[b]`` into ``t`` (``t2`` scratch), for the pixel pairs at
    index ``a`` and ``b``; at least 1 where either is background (``bg``, or
    None when there is none): a pair with background is no crease (it is a
    silhouette)."""
    np.multiply(nx[a], nx[b], out=t)
    np.multiply(ny[a], ny[b], out=t2)
    t += t2
    np.multiply(nz[a], nz[b], out=t2)
    t += t2
    if bg is not None:
        np.maximum(t, bg[a], out=t)
        np.maximum(t, bg[b], out=t)
    return t


def crease_weight(nx, ny, nz, valid, angle=DEFAULT_CREASE_ANGLE):
    """Step 2: wc in [0, 1] from the largest dihedral angle between n(p) and
    its valid 3x3 neighbours; a smoothstep in cosine from ``cos(angle / 2)``
    (wc = 0) to ``cos(angle)`` (wc = 1). (H, W) float32; 0 on background.
    """
    H, W = nx.shape
    mindot = np.ones((H, W), _F32)
    tmp = np.empty((H, W), _F32)
    tmp2 = np.empty((H, W), _F32)
    bg = ~valid
    any_bg = bool(bg.any())
    # Four offsets cover the eight neighbours: each pair updates both pixels.
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = _shift_slices(H, W, dr, dc, first=True)
        b = _shift_slices(H, W, dr, dc, first=False)
        if a is None:
            continue
        t = _pair_dot(nx, ny, nz, bg if any_bg else None, a, b, tmp[a], tmp2[a])
        np.minimum(mindot[a], t, out=mindot[a])
        np.minimum(mindot[b], t, out=mindot[b])
    del tmp, tmp2
    wc = _smoothstep(mindot, float(np.cos(0.5 * angle)), float(np.cos(angle)))
    np.multiply(wc, valid, out=wc)
    return wc


#: No cap on the diffusion steps by default: the multiscale form's cost does
#: not grow with them (``core.multiscale``), and a cap would silently change
#: the look at high resolutions. Pass ``max_iterations`` to bound them.
MAX_ITERATIONS = None


def diffusion_sigma(iterations, step=0.25):
    """The reach, in pixels, of ``iterations`` explicit diffusion steps of
    size ``step`` with conductance 1: the heat equation run for a time
    ``t = step * iterations`` blurs by a Gaussian of standard deviation
    ``sqrt(2 t)`` px per axis."""
    return float(np.sqrt(2.0 * step * max(float(iterations), 0.0)))


def rescaled_iterations(iterations, ratio, *, max_iterations=MAX_ITERATIONS):
    """The diffusion steps that reach as far, on a frame ``ratio`` times as
    large, as ``iterations`` steps do on the original: ``round(iterations *
    ratio^2)`` (the reach grows as the square root of the steps; see
    :func:`diffusion_sigma`), at most ``max_iterations`` when given. A 50 % preview gets
    a quarter of the steps and shows the same features, only smaller."""
    ratio = float(ratio)
    if not np.isfinite(ratio) or ratio <= 0:
        raise ValueError(f"ratio must be finite and > 0; got {ratio!r}")
    n = max(0, round(int(iterations) * ratio * ratio))
    return int(n if max_iterations is None else min(max_iterations, n))


def iterations_for_scale(scale, height, *, step=0.25, max_iterations=MAX_ITERATIONS):
    """Diffusion steps whose reach (:func:`diffusion_sigma`) is ``scale`` times
    the frame ``height``: ``round((scale * height)^2 / (2 step))``, at most
    ``max_iterations``. A scale given as a fraction of the frame height
    keeps the same look at any resolution: half the height, a quarter of the
    steps, the same features. ``scale`` 0 gives 0. No cap unless
    ``max_iterations`` is given: an 8K frame at 3 % needs about 34,000
    steps, which the multiscale form runs in bounded work."""
    scale = float(scale)
    if not np.isfinite(scale) or scale < 0:
        raise ValueError(f"scale must be finite and >= 0; got {scale!r}")
    height = _check_int(height, "height")
    sigma = scale * height
    n = round(sigma * sigma / (2.0 * step))
    return int(n if max_iterations is None else min(max_iterations, n))


def diffuse(grad, conductance, iterations, *, counts=None, step=0.25, workers=1):
    """Step 3 (thesis 4.3.3): Perona-Malik diffusion ``dg/ds = div(c grad g)``
    in place on ``grad`` ((C, H, W) or (H, W) float32), explicit 4-neighbour
    scheme with time step ``step`` <= 1/4.

    The flux between neighbours p and q is ``step * min(c_p, c_q) * (g_q - g_p)``,
    so a pixel with c = 0 (silhouette, crease, background) neither gives nor
    takes. ``counts`` ((H, W) int, optional): pixel p is updated only during
    the first ``counts[p]`` iterations. Returns ``grad``.

    Works strip by strip (about 128k pixels each) so that a strip's fluxes
    stay in cache, on ``workers`` threads; the result does not depend on the
    strips or the threads, bit for bit.
    """
    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            return _diffuse(grad, conductance, iterations, counts, step, pool, workers)
    return _diffuse(grad, conductance, iterations, counts, step, None, 1)


def _diffuse(grad, conductance, iterations, counts, step, pool, workers):
    g = grad if grad.ndim == 3 else grad[None]
    C, H, W = g.shape
    c = np.asarray(conductance, _F32)
    s = _F32(step)
    cx = np.minimum(c[:, 1:], c[:, :-1]) if W > 1 else None    # col j | j+1
    cy = np.minimum(c[1:, :], c[:-1, :]) if H > 1 else None    # row i | i+1
    if cx is not None:
        cx *= s
    if cy is not None:
        cy *= s
    S = _block_rows(W)
    strips = [(a, min(a + S, H)) for a in range(0, H, S)]
    if counts is not None:
        counts = np.asarray(counts)
        iterations = min(int(iterations), int(counts.max()))
        strip_min = [int(counts[a:b].min()) for a, b in strips]
    else:
        strip_min = None
    # Bands of whole strips, one per thread; the flux across a band boundary
    # is computed before the bands run, so no thread reads another's rows.
    nb = max(1, min(int(workers), len(strips)))
    cuts = [len(strips) * k // nb for k in range(nb + 1)]
    bands = [(cuts[k], cuts[k + 1]) for k in range(nb)]
    edges = [strips[cuts[k]][0] for k in range(1, nb)]       # first row of band k
    bound = np.empty((len(edges), C, W), _F32)
    bufs = [_StripBuffers(C, S, W) for _ in range(nb)]

    def run_band(k, it):
        i0, i1 = bands[k]
        top = bound[k - 1] if k > 0 else None
        bottom = bound[k] if k < nb - 1 else None
        _diffuse_band(g, cx, cy, strips[i0:i1], top, bottom, it, counts,
                      strip_min[i0:i1] if strip_min is not None else None, bufs[k])

    for it in range(1, int(iterations) + 1):
        for j, m in enumerate(edges):
            np.subtract(g[:, m], g[:, m - 1], out=bound[j])
            bound[j] *= cy[m - 1]
        if pool is None or nb == 1:
            for k in range(nb):
                run_band(k, it)
        else:
            for f in [pool.submit(run_band, k, it) for k in range(nb)]:
                f.result()
    return grad


def tensor_from_gradient(grad, conductance=None):
    """Step 4: II = minus the Sobel derivative of the gradient (minus, so that
    convex is positive), ``e = -dgx/dx``, ``g = -dgy/dy``,
    ``f = -(dgx/dy + dgy/dx) / 2`` with x = column and y = up. The Sobel is
    normalised (/8) to a per-pixel derivative, with edge replication at the
    image border. Multiplied by ``conductance`` if given (the thesis's lerp to
    the zero matrix on singularities). grad: (2, H, W) float32. Returns
    e, f, g as (H, W) float32.
    """
    dcol, drow = _sobel(grad)               # (2, H, W) each, per pixel
    e = dcol[0]
    np.negative(e, out=e)
    g = drow[1]                              # y up: -dgy/dy = +dgy/drow
    f = drow[0]                              # (dgx/drow - dgy/dx) / 2
    f -= dcol[1]
    f *= _F32(0.5)
    if conductance is not None:
        for a in (e, f, g):
            a *= conductance
    return e, f, g


def principal(e, f, g, *, out=None):
    """Step 5: closed-form eigen-decomposition of [[e, f], [f, g]].

    ``k1,2 = (e+g)/2 +- r`` with ``r = sqrt(((e-g)/2)**2 + f**2)``; dir1
    (H, W, 2) is the unit eigenvector of k1, proportional to (u, f) where
    e >= g and to (f, u) elsewhere, with u = r + |e - g|/2 >= |f| (no
    cancellation, no underflow); (1, 0) where the tensor is isotropic.
    Returns k1, k2, dir1 (float32), written into ``out = (k1, k2, dir1)`` if
    given. Branch-free: the sign of e - g is noise on flat regions.
    """
    H, W = e.shape
    if out is None:
        k1, k2, dir1 = np.empty((H, W), _F32), np.empty((H, W), _F32), np.empty((H, W, 2), _F32)
    else:
        k1, k2, dir1 = out
    v = e - g
    v *= _F32(0.5)
    r = np.multiply(v, v)
    q = np.multiply(f, f)
    r += q
    np.sqrt(r, out=r)
    m = np.add(e, g)
    m *= _F32(0.5)
    np.subtract(m, r, out=k2)
    np.add(m, r, out=k1)
    pos = np.greater_equal(v, 0).astype(_F32)
    np.abs(v, out=v)
    r += v                                   # u
    np.maximum(r, _const(1e-30, r), out=r)   # isotropic: u > 0, f = 0 -> (1, 0)
    np.divide(f, r, out=q)                   # f / u in [-1, 1]
    np.multiply(q, q, out=m)
    m += _F32(1.0)
    np.sqrt(m, out=m)
    np.divide(_F32(1.0), m, out=m)           # a = u / |(u, f)|
    q *= m                                   # b = f / |(u, f)|
    np.subtract(m, q, out=v)
    v *= pos                                 # pos * (a - b)
    np.add(q, v, out=dir1[..., 0])           # pos ? a : b
    np.subtract(m, v, out=dir1[..., 1])      # pos ? b : a
    return k1, k2, dir1


# ---------------------------------------------------------------------------
# shape-space helpers


def shape_index(k1, k2):
    """Koenderink's shape index ``(2/pi) atan((k1 + k2) / (k1 - k2))`` in
    [-1, 1] (k1, k2 are sorted here). With convex-positive curvature a convex
    cap is +1, a concave cup -1, a symmetric saddle 0; flat (k1 = k2 = 0) is
    defined as 0. NaN-free. Float32 out for float32 in.
    """
    k1 = np.asarray(k1)
    k2 = np.asarray(k2)
    hi = np.maximum(k1, k2)
    lo = np.minimum(k1, k2)
    dt = np.result_type(k1.dtype, k2.dtype, _F32)
    s = np.arctan2(hi + lo, hi - lo).astype(dt, copy=False)
    s *= dt.type(2.0 / np.pi)
    return np.nan_to_num(s, nan=0.0)


def curvedness(k1, k2):
    """Koenderink's curvedness ``sqrt((k1**2 + k2**2) / 2)`` (same units as k)."""
    k1 = np.asarray(k1)
    k2 = np.asarray(k2)
    dt = np.result_type(k1.dtype, k2.dtype, _F32)
    out = np.hypot(k1, k2).astype(dt, copy=False)
    out *= dt.type(np.sqrt(0.5))
    return out


def exaggerate(x, beta):
    """Schlick's rational exaggeration ``E_beta(x) = x / (exp(beta)(1 - x) + x)``
    on [0, 1] (thesis 4.2, fig 4.4): beta > 0 attenuates, beta < 0
    accentuates, beta = 0 is the identity; E(0) = 0, E(1) = 1, monotone.
    Values in [-1, 0) are mapped odd-symmetrically (-E(-x)), so a signed
    curvature mapped to [-1, 1] keeps its sign; inputs are clipped to [-1, 1]
    and beta to [-80, 80] (a step function already, and finite in float32).
    """
    x = np.asarray(x)
    dt = np.result_type(x.dtype, _F32)
    x = np.clip(x, -1.0, 1.0).astype(dt, copy=False)
    a = np.abs(x)
    k = dt.type(np.exp(min(max(float(beta), -80.0), 80.0)))
    den = k * (1 - a) + a
    out = np.divide(a, den, out=np.zeros_like(a), where=den > 0)
    return np.copysign(out, x)


def visualise(desc: Descriptor, *, scale=None, background=(1.0, 1.0, 1.0)):
    """Colour picture of the mean curvature like thesis fig 4.7: concave warm
    (orange-red), convex cool (blue), flat white, silhouettes and creases black
    (the colour is multiplied by the conductance), intensity
    ``tanh(|mean| / scale)``. ``scale`` defaults to the median |mean| over
    valid non-singular pixels (a typical curvature reaches tanh(1) = 0.76).
    Background is ``background``. Returns (H, W, 3) float32 RGB in [0, 1].
    """
    H, W = desc.mean.shape
    rgb = np.empty((H, W, 3), _F32)
    rgb[...] = np.asarray(background, _F32)
    if not desc.valid.any():
        return rgb
    m = desc.mean
    if scale is None:
        smooth = desc.valid & (desc.conductance > 0)
        scale = float(np.median(np.abs(m[smooth]))) if smooth.any() else 1.0
    if not np.isfinite(scale) or scale <= 0:
        scale = 1.0
    t = np.tanh(np.abs(m) / _F32(scale)).astype(_F32, copy=False)
    cool = np.array([0.10, 0.30, 1.00], _F32)
    warm = np.array([1.00, 0.40, 0.05], _F32)
    col = np.where((m > 0)[..., None], cool, warm)
    out = (1 - t)[..., None] + t[..., None] * col
    out *= desc.conductance[..., None]
    rgb[desc.valid] = out[desc.valid]
    return rgb


# ---------------------------------------------------------------------------
# internals


class _StripBuffers:
    def __init__(self, C, S, W):
        self.fx = np.empty((C, S, max(W - 1, 0)), _F32)
        self.fy = np.empty((C, S, W), _F32)
        self.delta = np.empty((C, S, W), _F32)
        self.prev = np.empty((C, W), _F32)


def _diffuse_band(g, cx, cy, strips, top, bottom, it, counts, strip_min, buf):
    """One explicit step on rows strips[0][0] .. strips[-1][1], in place.

    Every pixel receives, in this order: +flux to its right, -flux from its
    left, +flux to the row below, -flux from the row above; fluxes come from
    the old values. The flux from the row above the band is ``top`` and the
    one to the row below is ``bottom`` (precomputed, scaled by conductance).
    """
    H = g.shape[1]
    prev = top
    for si, (a, b) in enumerate(strips):
        n = b - a
        last = si == len(strips) - 1
        # pairs (r, r + 1) for r in [a, pe)
        pe = b if (not last or bottom is not None) else min(b, H - 1)
        m = pe - a
        if cx is not None:
            fx = buf.fx[:, :n]
            np.subtract(g[:, a:b, 1:], g[:, a:b, :-1], out=fx)
            fx *= cx[a:b]
        fy = buf.fy[:, :m]
        if m > 0:
            own = m - 1 if (last and bottom is not None) else m
            if own > 0:
                np.subtract(g[:, a + 1:a + 1 + own], g[:, a:a + own], out=fy[:, :own])
                fy[:, :own] *= cy[a:a + own]
            if own < m:
                fy[:, own] = bottom
        masked = strip_min is not None and strip_min[si] < it
        if masked:
            tgt = buf.delta[:, :n]
            tgt.fill(0.0)
        else:
            tgt = g[:, a:b]
        if cx is not None:
            tgt[:, :, :-1] += fx
            tgt[:, :, 1:] -= fx
        if m > 0:
            tgt[:, :m] += fy
        if n > 1:
            tgt[:, 1:n] -= fy[:, :n - 1]
        if prev is not None:
            tgt[:, 0] -= prev
        if masked:
            tgt *= counts[a:b] >= it
            g[:, a:b] += tgt
        if not last:
            np.copyto(buf.prev, fy[:, n - 1])
            prev = buf.prev


# Steps 1-2 and 4 work on bands of rows padded by one replicated pixel on
# every side and flattened, (rows + 2) x (W + 2): every neighbour is then a
# fixed offset (1 across, W + 2 down) and each NumPy operation one loop over
# the band (on a view of a few columns of an image it runs about three
# times slower). The gradient is kept padded so for the whole frame
# (``core.multiscale.padded``): the diffusion and the Sobel of step 4 read it
# as it is.


def _singularities_and_gradient(normal, depth, rows, fs, eps, threshold, angle,
                                gp, ws, wc, c, valid):
    """Steps 1-2 for rows [r0, r1): the silhouette and crease weights, the
    conductance and validity (into the (H, W) planes), and the gradient into
    the padded planes ``gp`` (2, (H + 2) (W + 2)), padding included."""
    r0, r1 = rows
    H, W = depth.shape
    R = W + 2
    n = r1 - r0
    m = n + 2                     # image rows r0 - 1 .. r1, replicated past the image
    h0, h1 = max(r0 - 1, 0), min(r1 + 1, H)
    top = h0 - (r0 - 1)           # 1 where row r0 - 1 is a replica of row 0
    comp = np.empty((4, m, R), _F32)
    with np.errstate(invalid="ignore", over="ignore"):
        for k in range(3):
            comp[k, top:top + h1 - h0, 1:W + 1] = normal[h0:h1, :, k]
        comp[3, top:top + h1 - h0, 1:W + 1] = depth[h0:h1]
    if top:
        comp[:, 0] = comp[:, 1]
    if top + h1 - h0 < m:
        comp[:, m - 1] = comp[:, m - 2]
    comp[:, :, 0] = comp[:, :, 1]
    comp[:, :, W + 1] = comp[:, :, W]
    comp = comp.reshape(4, m * R)
    nx, ny, nz, d, v = _normalise_planes(comp[0], comp[1], comp[2], comp[3])
    band = slice(R, (n + 1) * R)               # the band's own rows, with their padding
    # silhouettes: the Sobel of log depth (0 where invalid: d = 1 there)
    dcol, drow = _sobel_flat(np.log(d)[None], R, 1, n + 1)
    w_s = dcol[0]
    np.multiply(w_s, w_s, out=w_s)
    t = drow[0]
    np.multiply(t, t, out=t)
    w_s += t
    np.sqrt(w_s, out=w_s)                      # 8 |grad log d|: the Sobel's 1/8 is in the ramp
    _smoothstep(w_s, 0.5 * threshold, threshold, scale=8)
    near_bg = _touches_background_flat(v, R)
    if near_bg is not None:
        np.maximum(w_s, near_bg[band], out=w_s)
    # creases
    w_c = _min_dot_flat(nx, ny, nz, v, R, m, first=r0 == 0, last=r1 == H)[band]
    _smoothstep(w_c, float(np.cos(0.5 * angle)), float(np.cos(angle)))
    # the gradient, with its padding (and the replicated rows past the image)
    vf = v.astype(_F32)                        # 0 / 1: multiplying by it is faster than by bools
    g0 = R if r0 > 0 else 0
    g1 = (m - 1) * R if r1 < H else m * R
    gradient_from_normals(nx[g0:g1], ny[g0:g1], nz[g0:g1], foreshortening=fs, eps=eps,
                          valid=vf[g0:g1], out=gp[:, r0 * R + g0:r0 * R + g1])
    # the planes
    vi = vf[band]
    np.multiply(w_s, vi, out=w_s)
    np.multiply(w_c, vi, out=w_c)
    cc = np.maximum(w_s, w_c)
    np.subtract(_F32(1.0), cc, out=cc)
    cc *= vi
    for plane, x in ((ws, w_s), (wc, w_c), (c, cc), (valid, v[band])):
        plane[r0:r1] = x.reshape(n, R)[:, 1:W + 1]


def _sobel_flat(p, R, i0, i1):
    """Per-pixel Sobel derivatives (kernel / 8, the 1/8 left out) of padded
    flattened planes ``p`` (K, rows x R) at rows [i0, i1) (1 <= i0, i1 <=
    rows - 1), summed as :func:`_sobel` sums them: (d/dcol, d/drow), each
    (K, (i1 - i0) R) for those rows, padding included (the values there are
    not derivatives, and 0 at the first and last position)."""
    K = p.shape[0]
    P0, P1 = i0 * R, i1 * R
    n = P1 - P0
    # d/dcol: [1, 2, 1] down the rows, then a central difference.
    s = p[:, P0 - R:P1 - R] + p[:, P0 + R:P1 + R]
    s += p[:, P0:P1]
    s += p[:, P0:P1]
    dcol = np.empty((K, n), _F32)
    np.subtract(s[:, 2:], s[:, :-2], out=dcol[:, 1:-1])
    # d/drow: [1, 2, 1] across the columns, then a central difference.
    s = p[:, P0 - R:P1 + R - 2] + p[:, P0 - R + 2:P1 + R]
    s += p[:, P0 - R + 1:P1 + R - 1]
    s += p[:, P0 - R + 1:P1 + R - 1]
    drow = np.empty((K, n), _F32)
    np.subtract(s[:, 2 * R:], s[:, :-2 * R], out=drow[:, 1:-1])
    for x in (dcol, drow):
        x[:, 0] = 0.0
        x[:, -1] = 0.0
    return dcol, drow


def _touches_background_flat(v, R):
    """:func:`_touches_background` of a padded flattened band: None when it
    holds no background."""
    bg = ~v
    if not bg.any():
        return None
    out = bg.copy()
    out[1:] |= bg[:-1]
    out[:-1] |= bg[1:]
    rows = out.copy()
    out[R:] |= rows[:-R]
    out[:-R] |= rows[R:]
    return out


def _min_dot_flat(nx, ny, nz, v, R, m, first, last):
    """The smallest dot product of each pixel's normal with its valid 3x3
    neighbours' (as :func:`crease_weight`), on a padded flattened band of
    ``m`` rows; ``first`` / ``last``: its first / last row is a replica
    (the band touches the image's top / bottom). Pairs with a padding pixel
    or a replica row are left out."""
    mindot = np.ones(m * R, _F32)
    bg = ~v
    any_bg = bool(bg.any())
    ra = 1 if first else 0                    # vertical pairs (r, r + 1), r in [ra, rb)
    rb = m - 2 if last else m - 1
    #  offset, first pair row, last + 1, the columns of the pairs' first pixel to leave out
    for off, q0, q1, bad in ((1, R, (m - 1) * R, (0, R - 2)),
                             (R, ra * R, rb * R, ()),
                             (R + 1, ra * R, rb * R, (0, R - 2)),
                             (R - 1, ra * R, rb * R, (1, R - 1))):
        q1 = min(q1, m * R - off)
        if q1 <= q0:
            continue
        a, b = slice(q0, q1), slice(q0 + off, q1 + off)
        t = _pair_dot(nx, ny, nz, bg if any_bg else None, a, b,
                      np.empty(q1 - q0, _F32), np.empty(q1 - q0, _F32))
        for col in bad:                     # q0 is a row start: t[col::R] is that column
            t[col::R] = 2.0
        np.minimum(mindot[a], t, out=mindot[a])
        np.minimum(mindot[b], t, out=mindot[b])
    return mindot


def _curvature(gp, c, psize, rows, out):
    """Steps 4-5 and units for rows [r0, r1), from the padded gradient ``gp``."""
    r0, r1 = rows
    H, W = c.shape
    R = W + 2
    n = r1 - r0
    dcol, drow = _sobel_flat(gp, R, r0 + 1, r1 + 1)

    def view(x):
        return x.reshape(n, R)[:, 1:W + 1]

    ci = c[r0:r1]
    # II = -Sobel(g) / 8 times c: e = -dgx/dcol, f = (dgx/drow - dgy/dcol) / 2, g = dgy/drow
    e = np.multiply(view(dcol[0]), ci * _F32(-0.125))
    g = np.multiply(view(drow[1]), ci * _F32(0.125))
    f = np.subtract(view(drow[0]), view(dcol[1]))
    f *= ci * _F32(0.0625)
    k1, k2, dir1 = out.k1[r0:r1], out.k2[r0:r1], out.dir1[r0:r1]
    principal(e, f, g, out=(k1, k2, dir1))
    if psize is not None:
        if np.ndim(psize) == 0:
            inv = _F32(1.0 / float(psize))
        else:
            p = psize[r0:r1]
            ok = np.isfinite(p) & (p > 0)
            out.valid[r0:r1] &= ok
            inv = np.zeros(p.shape, _F32)
            np.divide(_F32(1.0), p, out=inv, where=ok)
        for a in (e, f, g, k1, k2):
            a *= inv
    mean = out.mean[r0:r1]
    np.add(k1, k2, out=mean)
    mean *= _F32(0.5)
    np.multiply(k1, k2, out=out.gaussian[r0:r1])
    d2 = out.dir2[r0:r1]
    # dir1 rotated by +90 degrees, (-y, x): i dir1 as complex numbers (exact)
    np.multiply(dir1.view(np.complex64), np.complex64(1j), out=d2.view(np.complex64))
    t = out.tensor[r0:r1]
    t[..., 0] = e
    t[..., 1] = f
    t[..., 2] = g
    gr = out.gradient[r0:r1]
    g3 = gp.reshape(2, H + 2, R)
    gr[..., 0] = g3[0, r0 + 1:r1 + 1, 1:W + 1]
    gr[..., 1] = g3[1, r0 + 1:r1 + 1, 1:W + 1]
    vi = out.valid[r0:r1]
    if not vi.all():
        for a in (k1, k2, mean, out.gaussian[r0:r1], out.silhouette[r0:r1],
                  out.crease[r0:r1], out.conductance[r0:r1]):
            a *= vi
        vi3 = vi[..., None]
        for a in (dir1, d2, t, gr):
            a *= vi3


def _run(pool, fn, items):
    if pool is None:
        for x in items:
            fn(x)
    else:
        for _ in pool.map(fn, items):
            pass


def _resolve_workers(workers, H, W):
    if workers is None:
        try:
            workers = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            workers = os.cpu_count() or 1
        workers = min(workers, 8)
    else:
        workers = _check_int(workers, "workers")
        if workers < 1:
            raise ValueError(f"workers must be >= 1; got {workers}")
    if H * W < _MIN_THREADED_PIXELS:
        return 1
    return max(1, min(workers, -(-H // _block_rows(W))))


def _block_rows(W):
    return max(8, -(-_BLOCK_PIXELS // W))


def _check_maps(normal, depth):
    normal = np.asarray(normal)
    depth = np.asarray(depth)
    if normal.ndim != 3 or normal.shape[2] != 3:
        raise ValueError(f"normal must have shape (H, W, 3); got shape {normal.shape}")
    if depth.ndim != 2:
        raise ValueError(f"depth must have shape (H, W); got shape {depth.shape}")
    if depth.shape != normal.shape[:2]:
        raise ValueError(
            f"depth shape {depth.shape} does not match normal shape "
            f"{normal.shape}; need depth (H, W) with normal (H, W, 3)"
        )
    H, W = depth.shape
    if H == 0 or W == 0:
        raise ValueError(f"image must be at least 1x1; got {H}x{W}")
    for name, a in (("normal", normal), ("depth", depth)):
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"{name} must be a real numeric array; got dtype {a.dtype}")
    return normal, depth


def _normalise(normal, depth):
    """float32 copies: unit normals (0, 0, 1) and depth 1 where invalid."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        d = np.array(depth, _F32)
        nx = np.array(normal[..., 0], _F32)
        ny = np.array(normal[..., 1], _F32)
        nz = np.array(normal[..., 2], _F32)
    return _normalise_planes(nx, ny, nz, d)


def _normalise_planes(nx, ny, nz, d):
    """:func:`_normalise` in place on float32 planes of any shape; returns
    (nx, ny, nz, d, valid)."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        valid = np.isfinite(d)
        valid &= d > 0
        n2 = nx * nx
        t = ny * ny
        n2 += t
        np.multiply(nz, nz, out=t)
        n2 += t
        ok = np.isfinite(n2)
        if not ok.all():
            # Finite components whose squares overflow: rescale those.
            fin = np.isfinite(nx) & np.isfinite(ny) & np.isfinite(nz) & ~ok
            if fin.any():
                comp = np.stack((nx[fin], ny[fin], nz[fin]))
                comp /= np.abs(comp).max(axis=0)
                nx[fin], ny[fin], nz[fin] = comp
                n2[fin] = (comp * comp).sum(axis=0)
                ok |= fin
        ok &= n2 > _F32(1e-12)
        valid &= ok
        if valid.all():
            np.sqrt(n2, out=n2)
            for a in (nx, ny, nz):
                a /= n2
        else:
            inval = ~valid
            n2[inval] = 1.0
            np.sqrt(n2, out=n2)
            for a in (nx, ny, nz):
                a /= n2
                a[inval] = 0.0
            nz[inval] = 1.0
            d[inval] = 1.0
    return nx, ny, nz, d, valid


def _check_int(x, name):
    try:
        ok = float(x) == int(x)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or int(x) < 0:
        raise ValueError(f"{name} must be a non-negative integer; got {x!r}")
    return int(x)


def _check_float(x, name, lo=None, hi=None, lo_open=False):
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number; got {x!r}") from None
    bad = not np.isfinite(v)
    if lo is not None:
        bad |= v <= lo if lo_open else v < lo
    if hi is not None:
        bad |= v > hi
    if bad:
        left = "(" if lo_open else "["
        right = f"{hi}]" if hi is not None else "inf)"
        raise ValueError(f"{name} must be finite and in {left}{lo}, {right}; got {x!r}")
    return v


def _check_importance_shape(importance, shape):
    if importance is not None and np.shape(importance) != shape:
        raise ValueError(
            f"importance must have shape {shape} (the depth map's); got shape {np.shape(importance)}"
        )


def _prepare_importance(importance, shape, iterations):
    if importance is None:
        return None
    _check_importance_shape(importance, shape)
    imp = np.asarray(importance)
    with np.errstate(invalid="ignore"):
        imp = np.nan_to_num(np.asarray(imp, _F32), nan=0.0, posinf=1.0, neginf=0.0)
        np.clip(imp, 0.0, 1.0, out=imp)
        imp *= _F32(iterations)
        return np.rint(imp).astype(np.int32)


def _prepare_pixel_size(pixel_size, shape):
    if pixel_size is None:
        return None
    p = np.asarray(pixel_size)
    if p.ndim == 0:
        v = float(p)
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"pixel_size must be finite and > 0; got {pixel_size!r}")
        return _F32(v)
    if p.shape != shape:
        raise ValueError(
            f"pixel_size must be a scalar or have shape {shape}; got shape {p.shape}"
        )
    return np.asarray(p, _F32)


def _empty(H, W):
    def z(*s):
        return np.zeros((H, W) + s, _F32)
    return Descriptor(
        k1=z(), k2=z(), dir1=z(2), dir2=z(2), mean=z(), gaussian=z(),
        tensor=z(3), gradient=z(2), silhouette=z(), crease=z(),
        conductance=z(), valid=np.zeros((H, W), bool),
    )


def _smoothstep(x, edge0, edge1, scale=1):
    """In place on x (float32): 0 at edge0, 1 at edge1 (either order), of
    ``x / scale`` for a power of two ``scale`` (folded into the ramp's
    constants, exactly: the same numbers as dividing first)."""
    x -= _F32(edge0) * _F32(scale)
    x *= _F32(1.0 / (edge1 - edge0)) / _F32(scale)
    np.maximum(x, _const(0.0, x), out=x)     # clip to [0, 1]
    np.minimum(x, _const(1.0, x), out=x)
    t = x * x
    x *= _F32(-2.0)
    x += _F32(3.0)
    x *= t
    return x


def _touches_background(valid):
    """True where the 3x3 neighbourhood (edge-replicated) holds background."""
    bg = ~valid
    if not bg.any():
        return bg
    out = bg.copy()
    out[:, 1:] |= bg[:, :-1]
    out[:, :-1] |= bg[:, 1:]
    rows = out.copy()
    out[1:, :] |= rows[:-1, :]
    out[:-1, :] |= rows[1:, :]
    return out


def _shift_slices(H, W, dr, dc, first):
    """Slices for the pixel pairs (p, p + (dr, dc)); p's side if ``first``."""
    if H - dr <= 0 or W - abs(dc) <= 0:
        return None
    if first:
        rs = slice(0, H - dr)
        cs = slice(0, W - dc) if dc >= 0 else slice(-dc, W)
    else:
        rs = slice(dr, H)
        cs = slice(dc, W) if dc >= 0 else slice(0, W + dc)
    return rs, cs


def _sobel(a):
    """Per-pixel Sobel derivatives (kernel / 8) along columns and rows of the
    last two axes, edge-replicated. Returns (d/dcol, d/drow), float32."""
    *lead, H, W = a.shape
    p = np.empty(tuple(lead) + (H + 2, W + 2), _F32)
    p[..., 1:-1, 1:-1] = a
    p[..., 0, 1:-1] = a[..., 0, :]
    p[..., -1, 1:-1] = a[..., -1, :]
    p[..., :, 0] = p[..., :, 1]
    p[..., :, -1] = p[..., :, -2]
    # d/dcol: [1, 2, 1] down the rows, then a central difference.
    s = p[..., :-2, :] + p[..., 2:, :]
    s += p[..., 1:-1, :]
    s += p[..., 1:-1, :]
    dcol = s[..., :, 2:] - s[..., :, :-2]
    # d/drow: [1, 2, 1] across the columns, then a central difference.
    s = p[..., :, :-2] + p[..., :, 2:]
    s += p[..., :, 1:-1]
    s += p[..., :, 1:-1]
    drow = s[..., 2:, :] - s[..., :-2, :]
    del s, p
    dcol *= _F32(0.125)
    drow *= _F32(0.125)
    return dcol, drow
