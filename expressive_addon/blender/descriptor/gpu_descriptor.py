"""The view-centred curvature descriptor on the GPU, through Blender's ``gpu`` module.

Same result as :func:`expressive_addon.core.descriptor.compute` with
``method="explicit"`` (thesis 4.3), within float32 rounding: the same
formulas in the same order, texel by texel. (It runs the explicit steps, one
draw each, not yet the multiscale form that NumPy and the compositor groups
use by default.)

Five fragment-shader passes over a full-screen triangle, into float
framebuffers; every read is a ``texelFetch`` (no filtering):

A. normals renormalised, validity, gradient ``g0`` (step 1); silhouette
   weight from a Sobel of log depth with the same smoothstep ramp, ws = 1 next
   to background; crease weight from the 3x3 dihedral angles; conductance
   (step 2). Output ``(gx, gy, c, valid)`` and ``(ws, wc)``.
B. Perona-Malik diffusion, one draw per iteration, ping-pong between two RG32F
   textures; the flux between p and q is ``step * min(c_p, c_q) * (g_q - g_p)``
   and pixel p is frozen after ``round(importance * iterations)`` steps (step 3).
C. ``II = -Sobel(g_s)`` lerped by c, then the closed-form eigen-decomposition
   (steps 4-5). Output ``(k1, k2, dir1)`` and ``(e, f, g)``.

The image borders are edge-replicated for the Sobel filters and have no
neighbour beyond them for the crease test and the diffusion, as in NumPy.
Textures hold row 0 of the NumPy image in texel row 0, so texel y is the row
index (down) and the y-up sign conventions are those of the NumPy code.

Done on the CPU: the finiteness tests that make a pixel valid (GLSL gives no
reliable NaN/inf handling), the argument checks (shared with the NumPy code),
and the trivial end: division by ``pixel_size``, mean and Gaussian curvature,
``dir2`` and zeroing the background.

Known differences from NumPy, all at the float32 rounding level: GLSL ``log``,
``pow`` and ``sqrt`` may differ by an ulp, and the compiler may fuse
multiply-adds. They can move a pixel's ws or wc by about 1e-4 near the ramp
thresholds; see tests/blender/test_gpu_descriptor.py for the measured bounds.

Call from the main thread (Blender's rule for the ``gpu`` module).
"""

from __future__ import annotations

import numpy as np

from ...core import descriptor as _np_desc
from ...core.descriptor import DEFAULT_CREASE_ANGLE, DEFAULT_SILHOUETTE_THRESHOLD, Descriptor
from .. import compat

__all__ = ["available", "compute", "renderer"]

_F32 = np.float32

# ---------------------------------------------------------------------------
# GLSL

_VERT = "void main() { gl_Position = vec4(pos, 0.0, 1.0); }"

_COMMON = """
ivec2 xd_clamp(ivec2 q, ivec2 size) { return clamp(q, ivec2(0), size - ivec2(1)); }

/* core.descriptor._smoothstep: in place, x -= e0; x *= inv; clip; x = (3 - 2x) x^2. */
float xd_smoothstep(float x, float e0, float inv)
{
  x = x - e0;
  x = x * inv;
  x = clamp(x, 0.0, 1.0);
  float t = x * x;
  x = x * -2.0;
  x = x + 3.0;
  return x * t;
}

/* hypot without overflow or underflow (np.hypot). */
float xd_hypot(float a, float b)
{
  a = abs(a);
  b = abs(b);
  float m = max(a, b);
  if (m == 0.0) {
    return 0.0;
  }
  float n = min(a, b) / m;
  return m * sqrt(1.0 + n * n);
}
"""

# Pass A. nd: (nx, ny, nz, depth) with depth < 0 on invalid pixels, whose
# normal is (0, 0, 1) (as core.descriptor._normalise leaves them).
_FRAG_A = _COMMON + """
void xd_fetch(ivec2 q, out vec3 n, out float logd, out bool ok)
{
  vec4 t = texelFetch(nd, q, 0);
  ok = t.w >= 0.0;
  float n2 = t.x * t.x;
  n2 = n2 + t.y * t.y;
  n2 = n2 + t.z * t.z;
  n = t.xyz / sqrt(n2);
  logd = ok ? log(t.w) : 0.0;
}

void main()
{
  ivec2 size = textureSize(nd, 0);
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec3 n[9];
  float L[9];
  bool ok[9];
  bool inside[9];
  for (int j = 0; j < 3; j++) {
    for (int i = 0; i < 3; i++) {
      ivec2 q = p + ivec2(i - 1, j - 1);
      int k = j * 3 + i;
      inside[k] = q == xd_clamp(q, size);
      xd_fetch(xd_clamp(q, size), n[k], L[k], ok[k]);
    }
  }
  /* k = 3 * (row offset + 1) + (column offset + 1); centre 4. */
  bool valid = ok[4];
  float fv = valid ? 1.0 : 0.0;

  /* Silhouette: Sobel (kernel / 8) of log depth, edge-replicated. */
  float sl = L[0] + L[6];
  sl = sl + L[3];
  sl = sl + L[3];
  float sr = L[2] + L[8];
  sr = sr + L[5];
  sr = sr + L[5];
  float dcol = (sr - sl) * 0.125;
  float su = L[0] + L[2];
  su = su + L[1];
  su = su + L[1];
  float sd = L[6] + L[8];
  sd = sd + L[7];
  sd = sd + L[7];
  float drow = (sd - su) * 0.125;
  float mag = sqrt(dcol * dcol + drow * drow);
  float ws = xd_smoothstep(mag, sil_e0, sil_inv);
  bool near_bg = false;
  for (int k = 0; k < 9; k++) {
    near_bg = near_bg || !ok[k];
  }
  ws = max(ws, near_bg ? 1.0 : 0.0) * fv;

  /* Crease: smallest dot product with the valid neighbours inside the image. */
  float mindot = 1.0;
  for (int k = 0; k < 9; k++) {
    if (k != 4 && inside[k] && ok[k] && valid) {
      float t = n[4].x * n[k].x;
      t = t + n[4].y * n[k].y;
      t = t + n[4].z * n[k].z;
      mindot = min(mindot, t);
    }
  }
  float wc = xd_smoothstep(mindot, cr_e0, cr_inv) * fv;

  /* Step 1: g0 = -(nx, ny) / max(nz, eps)^f. */
  vec2 g;
  if (fs_mode == 0) {
    g = -n[4].xy;
  }
  else {
    float s = max(n[4].z, eps);
    if (fs_mode == 2) {
      s = pow(s, fs);
    }
    s = -1.0 / s;
    g = n[4].xy * s;
  }
  g = g * fv;
  float c = (1.0 - max(ws, wc)) * fv;
  out_gcv = vec4(g, c, fv);
  out_w = vec2(ws, wc);
}
"""

# Pass B: one explicit step. grad: xy; stat: z = conductance; counts: x.
# Order of the sums as in core.descriptor._diffuse_band: right, left, down, up.
_FRAG_B = _COMMON + """
void main()
{
  ivec2 size = textureSize(stat, 0);
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec2 gp = texelFetch(grad, p, 0).xy;
  float cp = texelFetch(stat, p, 0).z;
#ifdef XD_COUNTS
  vec2 acc = vec2(0.0);
#else
  vec2 acc = gp;
#endif
  if (p.x + 1 < size.x) {
    ivec2 q = p + ivec2(1, 0);
    acc += (texelFetch(grad, q, 0).xy - gp) * (min(cp, texelFetch(stat, q, 0).z) * step);
  }
  if (p.x > 0) {
    ivec2 q = p - ivec2(1, 0);
    acc -= (gp - texelFetch(grad, q, 0).xy) * (min(texelFetch(stat, q, 0).z, cp) * step);
  }
  if (p.y + 1 < size.y) {
    ivec2 q = p + ivec2(0, 1);
    acc += (texelFetch(grad, q, 0).xy - gp) * (min(cp, texelFetch(stat, q, 0).z) * step);
  }
  if (p.y > 0) {
    ivec2 q = p - ivec2(0, 1);
    acc -= (gp - texelFetch(grad, q, 0).xy) * (min(texelFetch(stat, q, 0).z, cp) * step);
  }
#ifdef XD_COUNTS
  acc = acc * ((texelFetch(counts, p, 0).x >= float(it)) ? 1.0 : 0.0);
  acc = gp + acc;
#endif
  out_g = acc;
}
"""

# Pass C: tensor (Sobel of the gradient, lerped by c) and eigen-decomposition.
_FRAG_C = _COMMON + """
void main()
{
  ivec2 size = textureSize(stat, 0);
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec2 G[9];
  for (int j = 0; j < 3; j++) {
    for (int i = 0; i < 3; i++) {
      G[j * 3 + i] = texelFetch(grad, xd_clamp(p + ivec2(i - 1, j - 1), size), 0).xy;
    }
  }
  vec2 sl = G[0] + G[6];
  sl = sl + G[3];
  sl = sl + G[3];
  vec2 sr = G[2] + G[8];
  sr = sr + G[5];
  sr = sr + G[5];
  vec2 dcol = (sr - sl) * 0.125;
  vec2 su = G[0] + G[2];
  su = su + G[1];
  su = su + G[1];
  vec2 sd = G[6] + G[8];
  sd = sd + G[7];
  sd = sd + G[7];
  vec2 drow = (sd - su) * 0.125;
  float c = texelFetch(stat, p, 0).z;
  float e = -dcol.x;
  float g = drow.y;           /* y up: -dgy/dy = +dgy/drow */
  float f = drow.x - dcol.y;
  f = f * 0.5;
  e = e * c;
  f = f * c;
  g = g * c;

  /* core.descriptor.principal */
  float v = (e - g) * 0.5;
  float r = xd_hypot(v, f);
  float m = (e + g) * 0.5;
  float k2 = m - r;
  float k1 = m + r;
  bool pos = v >= 0.0;
  float u = r + abs(v);
  u = max(u, 1e-30);
  float h = xd_hypot(u, f);
  u = u / h;
  float w = f / h;
  out_k = vec4(k1, k2, pos ? u : w, pos ? w : u);
  out_t = vec4(e, f, g, 0.0);
}
"""


# ---------------------------------------------------------------------------
# shaders, cached per process

_CACHE = {}
_STATE = {"checked": False, "ok": False, "reason": "not checked yet"}


def _shader(name):
    sh = _CACHE.get(name)
    if sh is not None:
        return sh
    import gpu
    from gpu_extras.batch import batch_for_shader

    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, 'VEC2', 'pos')
    info.vertex_source(_VERT)
    if name == "A":
        info.sampler(0, 'FLOAT_2D', 'nd')
        for u in ("eps", "fs", "sil_e0", "sil_inv", "cr_e0", "cr_inv"):
            info.push_constant('FLOAT', u)
        info.push_constant('INT', 'fs_mode')
        info.fragment_out(0, 'VEC4', 'out_gcv')
        info.fragment_out(1, 'VEC2', 'out_w')
        info.fragment_source(_FRAG_A)
    elif name in ("B", "Bc"):
        info.sampler(0, 'FLOAT_2D', 'grad')
        info.sampler(1, 'FLOAT_2D', 'stat')
        info.push_constant('FLOAT', 'step')
        if name == "Bc":
            info.sampler(2, 'FLOAT_2D', 'counts')
            info.push_constant('INT', 'it')
            info.define("XD_COUNTS", "1")
        info.fragment_out(0, 'VEC2', 'out_g')
        info.fragment_source(_FRAG_B)
    elif name == "C":
        info.sampler(0, 'FLOAT_2D', 'grad')
        info.sampler(1, 'FLOAT_2D', 'stat')
        info.fragment_out(0, 'VEC4', 'out_k')
        info.fragment_out(1, 'VEC4', 'out_t')
        info.fragment_source(_FRAG_C)
    else:
        raise KeyError(name)
    shader = gpu.shader.create_from_info(info)
    batch = batch_for_shader(shader, 'TRIS', {"pos": ((-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0))})
    _CACHE[name] = (shader, batch)
    return _CACHE[name]


def available():
    """``(True, renderer)`` when the GPU path can run here, else ``(False, reason)``.

    Initialises the ``gpu`` module in background mode (see
    :func:`compat.ensure_gpu`), creates a small RGBA32F offscreen buffer and
    compiles the shaders. The answer is cached for the process.
    """
    if _STATE["checked"]:
        return _STATE["ok"], _STATE["reason"]
    try:
        import gpu
        compat.ensure_gpu()
        off = gpu.types.GPUOffScreen(4, 4, format='RGBA32F')
        off.free()
        for name in ("A", "B", "Bc", "C"):
            _shader(name)
        ok, reason = True, renderer()
    except Exception as exc:  # any failure means: use NumPy, and say why
        ok, reason = False, "GPU path unavailable: %s: %s" % (type(exc).__name__, exc)
    _STATE.update(checked=True, ok=ok, reason=reason)
    return ok, reason


def renderer():
    """Backend, renderer and version, e.g. 'OPENGL llvmpipe (...) 4.5 (Core Profile) Mesa ...'."""
    import gpu
    p = gpu.platform
    return "%s %s %s" % (p.backend_type_get(), p.renderer_get(), p.version_get())


def is_software_renderer():
    """True for CPU rasterisers (Mesa llvmpipe/softpipe, SwiftShader, WARP)."""
    try:
        name = renderer().lower()
    except Exception:
        return False
    return any(k in name for k in ("llvmpipe", "softpipe", "swiftshader", "software", "warp"))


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
    workers=None,
) -> Descriptor:
    """:func:`core.descriptor.compute` on the GPU: same arguments, same result
    within float32 rounding. ``workers`` is accepted and ignored.

    Raises ValueError on bad arguments (the NumPy messages) and RuntimeError
    when the GPU path cannot run (see :func:`available`).
    """
    normal, depth = _np_desc._check_maps(normal, depth)
    H, W = depth.shape
    iterations = _np_desc._check_int(iterations, "iterations")
    foreshortening = _np_desc._check_float(foreshortening, "foreshortening", lo=0.0)
    eps = _np_desc._check_float(eps, "eps", lo=0.0, lo_open=True)
    silhouette_threshold = _np_desc._check_float(
        silhouette_threshold, "silhouette_threshold", lo=0.0, lo_open=True)
    crease_angle = _np_desc._check_float(
        crease_angle, "crease_angle", lo=0.0, lo_open=True, hi=np.pi)
    step = _np_desc._check_float(step, "step", lo=0.0, lo_open=True, hi=0.25)
    counts = _np_desc._prepare_importance(importance, (H, W), iterations)
    psize = _np_desc._prepare_pixel_size(pixel_size, (H, W))

    ok, reason = available()
    if not ok:
        raise RuntimeError(reason)
    import gpu
    limit = gpu.capabilities.max_texture_size_get()
    if max(H, W) > limit:
        raise RuntimeError("image %dx%d exceeds the GPU's largest texture (%d)" % (W, H, limit))

    nd, valid = _pack_input(normal, depth)
    if not valid.any():
        return _np_desc._empty(H, W)
    if counts is not None:
        iterations = min(iterations, int(counts.max()))

    gcv, w, grad, kd, ten = _run_passes(
        nd, H, W, foreshortening, eps, silhouette_threshold, crease_angle, step,
        iterations, counts)
    return _assemble(gcv, w, grad, kd, ten, valid, psize)


# ---------------------------------------------------------------------------
# internals


def _pack_input(normal, depth):
    """(H, W, 4) float32 (nx, ny, nz, depth) and the validity mask.

    Validity exactly as core.descriptor._normalise: finite depth > 0 and a
    finite normal with |n|^2 > 1e-12 (components whose squares overflow are
    rescaled first). Invalid pixels get (0, 0, 1, -1).
    """
    H, W = depth.shape
    nd = np.empty((H, W, 4), _F32)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        d = nd[..., 3]
        d[...] = depth
        valid = np.isfinite(d)
        valid &= d > 0
        n = nd[..., :3]
        n[...] = normal
        nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
        n2 = nx * nx
        t = ny * ny
        n2 += t
        np.multiply(nz, nz, out=t)
        n2 += t
        fin_n2 = np.isfinite(n2)
        if not fin_n2.all():
            fin = np.isfinite(nx) & np.isfinite(ny) & np.isfinite(nz) & ~fin_n2
            if fin.any():
                comp = n[fin]
                comp /= np.abs(comp).max(axis=1, keepdims=True)
                n[fin] = comp
                n2[fin] = (comp * comp).sum(axis=1)
                fin_n2 |= fin
        valid &= fin_n2
        valid &= n2 > _F32(1e-12)
    if not valid.all():
        nd[~valid] = (0.0, 0.0, 1.0, -1.0)
    return nd, valid


def _texture(arr, fmt):
    import gpu
    H, W = arr.shape[:2]
    flat = np.ascontiguousarray(arr, _F32).reshape(-1)
    buf = gpu.types.Buffer('FLOAT', flat.size, flat)
    return gpu.types.GPUTexture((W, H), format=fmt, data=buf)


def _read(tex, H, W, C):
    """The texture as an (H, W, C) float32 array.

    Read through a framebuffer into a one-dimensional Buffer: on 4.5 a
    multi-dimensional Buffer (what ``GPUTexture.read()`` returns) exposes
    Fortran-order strides through the buffer protocol, so ``np.asarray`` of
    it comes out transposed; a flat Buffer reads the same on every line.
    """
    import gpu
    buf = gpu.types.Buffer('FLOAT', H * W * C)
    fb = gpu.types.GPUFrameBuffer(color_slots=(tex,))
    with fb.bind():
        fb.read_color(0, 0, W, H, C, 0, 'FLOAT', data=buf)
    return np.asarray(buf, dtype=_F32).reshape(H, W, C)


def _draw(name, targets, W, H, samplers, floats=(), ints=()):
    import gpu
    shader, batch = _shader(name)
    fb = gpu.types.GPUFrameBuffer(color_slots=tuple(targets))
    with fb.bind():
        gpu.state.viewport_set(0, 0, W, H)
        shader.bind()
        for k, tex in samplers:
            shader.uniform_sampler(k, tex)
        for k, v in floats:
            shader.uniform_float(k, float(v))
        for k, v in ints:
            shader.uniform_int(k, int(v))
        batch.draw(shader)


def _run_passes(nd, H, W, fs, eps, threshold, angle, step, iterations, counts):
    import gpu

    blend, depth_test = gpu.state.blend_get(), gpu.state.depth_test_get()
    gpu.state.blend_set('NONE')
    gpu.state.depth_test_set('NONE')
    try:
        t_nd = _texture(nd, 'RGBA32F')
        t_gcv = gpu.types.GPUTexture((W, H), format='RGBA32F')
        t_w = gpu.types.GPUTexture((W, H), format='RG32F')
        # Ramp constants exactly as core.descriptor._smoothstep forms them.
        sil_e0, sil_e1 = 0.5 * threshold, threshold
        cr_e0, cr_e1 = float(np.cos(0.5 * angle)), float(np.cos(angle))
        fs_mode = 0 if fs == 0.0 else (1 if fs == 1.0 else 2)
        _draw("A", (t_gcv, t_w), W, H, (("nd", t_nd),),
              floats=(("eps", _F32(eps)), ("fs", _F32(fs)),
                      ("sil_e0", _F32(sil_e0)), ("sil_inv", _F32(1.0 / (sil_e1 - sil_e0))),
                      ("cr_e0", _F32(cr_e0)), ("cr_inv", _F32(1.0 / (cr_e1 - cr_e0)))),
              ints=(("fs_mode", fs_mode),))
        del t_nd

        src = t_gcv
        if iterations > 0:
            pp = [gpu.types.GPUTexture((W, H), format='RG32F') for _ in range(2)]
            t_counts = _texture(counts.astype(_F32), 'R32F') if counts is not None else None
            for it in range(1, iterations + 1):
                dst = pp[it % 2]
                samplers = [("grad", src), ("stat", t_gcv)]
                if t_counts is not None:
                    samplers.append(("counts", t_counts))
                    _draw("Bc", (dst,), W, H, samplers,
                          floats=(("step", _F32(step)),), ints=(("it", it),))
                else:
                    _draw("B", (dst,), W, H, samplers, floats=(("step", _F32(step)),))
                src = dst

        t_k = gpu.types.GPUTexture((W, H), format='RGBA32F')
        t_t = gpu.types.GPUTexture((W, H), format='RGBA32F')
        _draw("C", (t_k, t_t), W, H, (("grad", src), ("stat", t_gcv)))

        gcv = _read(t_gcv, H, W, 4)
        w = _read(t_w, H, W, 2)
        grad = _read(src, H, W, 4 if src is t_gcv else 2)[..., :2]
        kd = _read(t_k, H, W, 4)
        ten = _read(t_t, H, W, 4)
    finally:
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set(depth_test)
    return gcv, w, grad, kd, ten


def _assemble(gcv, w, grad, kd, ten, valid_in, psize):
    """NumPy end: units, mean, Gaussian, dir2, background zeroed (as _curvature)."""
    H, W = valid_in.shape
    valid = gcv[..., 3] > 0.5
    if not np.array_equal(valid, valid_in):
        raise RuntimeError("GPU validity differs from the input mask (%d pixels)"
                           % int(np.count_nonzero(valid != valid_in)))
    k1 = np.ascontiguousarray(kd[..., 0])
    k2 = np.ascontiguousarray(kd[..., 1])
    dir1 = np.ascontiguousarray(kd[..., 2:4])
    tensor = np.ascontiguousarray(ten[..., :3])
    if psize is not None:
        if np.ndim(psize) == 0:
            inv = _F32(1.0 / float(psize))
        else:
            ok = np.isfinite(psize) & (psize > 0)
            valid &= ok
            inv = np.zeros(psize.shape, _F32)
            np.divide(_F32(1.0), psize, out=inv, where=ok)
        k1 *= inv
        k2 *= inv
        tensor *= inv if np.ndim(inv) == 0 else inv[..., None]
    mean = np.add(k1, k2)
    mean *= _F32(0.5)
    gaussian = np.multiply(k1, k2)
    dir2 = np.empty((H, W, 2), _F32)
    np.negative(dir1[..., 1], out=dir2[..., 0])
    dir2[..., 1] = dir1[..., 0]
    out = Descriptor(
        k1=k1, k2=k2, dir1=dir1, dir2=dir2, mean=mean, gaussian=gaussian,
        tensor=tensor, gradient=np.ascontiguousarray(grad),
        silhouette=np.ascontiguousarray(w[..., 0]), crease=np.ascontiguousarray(w[..., 1]),
        conductance=np.ascontiguousarray(gcv[..., 2]), valid=valid,
    )
    if not valid.all():
        for a in (out.k1, out.k2, out.mean, out.gaussian, out.silhouette, out.crease,
                  out.conductance):
            a *= valid
        v3 = valid[..., None]
        for a in (out.dir1, out.dir2, out.tensor, out.gradient):
            a *= v3
    return out
