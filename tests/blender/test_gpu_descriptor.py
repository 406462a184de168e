"""The GPU-module descriptor against the NumPy reference, and the backend choice.

Run with each bpy-module environment, e.g.
``.venvs/bpy-4.5/bin/python -m pytest tests/blender/test_gpu_descriptor.py -q``.
Here the GPU is Mesa's llvmpipe through EGL (software OpenGL), so the images
stay small.

Tolerances (asserted by :func:`assert_matches`; ``kmax`` = max |k1|, |k2| of
the NumPy result):

- ``valid``: identical.
- ``silhouette``, ``crease``, ``conductance``: max abs difference <= 2e-4, and
  fewer than 0.1 % of the pixels differ by more than 1e-4. (GLSL ``log`` may
  differ from NumPy's by an ulp; the silhouette ramp has a slope of 150 per
  unit of |grad log d|, so ws moves by up to ~1e-4 on the ramp.)
- ``k1``, ``k2``, ``mean``, ``tensor``: max abs difference <= 1e-4 * kmax on
  pixels more than one pixel away from any pixel whose conductance differs;
  <= 1e-3 * kmax everywhere (the lerp by c carries the ws difference above
  onto the large curvatures next to silhouettes); median <= 1e-5 * kmax
  (the tensor is a difference of gradients, which can be 20 times kmax, so
  an ulp of the gradient is ~1e-6 kmax).
- ``gaussian``: the same bounds times 2 * kmax (it is k1 * k2).
- ``gradient``: max abs difference <= 1e-5 * max |gradient|.
- ``dir1``: up to sign, <= 1e-3 where k1 - k2 > 1e-2 * kmax (the direction
  is undefined where the tensor is isotropic); ``dir2`` is dir1 turned +90
  degrees exactly.
"""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from demo_blend import build_demos  # noqa: E402
from expressive_addon.blender.descriptor import descriptor_backend, gpu_descriptor
from expressive_addon.blender.passes_io import passes
from expressive_addon.core import descriptor as np_descriptor  # noqa: E402

GPU_OK, GPU_REASON = gpu_descriptor.available()
needs_gpu = pytest.mark.skipif(not GPU_OK, reason=GPU_REASON)

F32 = np.float32


# ---------------------------------------------------------------------------
# synthetic maps (camera space: x right, y up; depth = view-axis distance)

def _grid(H, W):
    r, c = np.mgrid[0:H, 0:W].astype(np.float64)
    return c + 0.5 - W / 2, -(r + 0.5 - H / 2)


def _from_height(z, zx, zy, z0):
    n = np.stack([-zx, -zy, np.ones_like(z)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n, z0 - z


def _sphere(x, y, cx, cy, r, z0):
    dx, dy = (x - cx) / r, (y - cy) / r
    q = 1 - dx * dx - dy * dy
    nz = np.sqrt(np.clip(q, 0, None))
    return np.stack([dx, dy, nz], -1), np.where(q > 0, z0 - nz * r, np.inf)


def sphere(H=48, W=64):
    """A sphere on background, with bad pixels the validity test must catch."""
    x, y = _grid(H, W)
    n, d = _sphere(x, y, 0.0, 0.0, 0.4 * min(H, W), 80.0)
    n[~np.isfinite(d)] = 0
    n[H // 2, W // 2 + 3] = np.nan
    n[H // 2 + 2, W // 2] = 0
    n[H // 2 - 3, W // 2 - 1, 0] = np.inf
    d[H // 2 + 4, W // 2 + 4] = np.nan
    d[H // 2 - 4, W // 2 + 5] = -1
    return n.astype(F32), d.astype(F32)


def saddle(H=48, W=64, R=30.0):
    """z = (x^2 - y^2) / 2R over the whole frame (no background: borders only)."""
    x, y = _grid(H, W)
    n, d = _from_height((x * x - y * y) / (2 * R), x / R, -y / R, 200.0)
    return n.astype(F32), d.astype(F32)


def two_spheres(H=48, W=64):
    """Two overlapping spheres, the right one nearer: a silhouette inside the surface."""
    x, y = _grid(H, W)
    n1, d1 = _sphere(x, y, -10.0, 2.0, 16.0, 80.0)
    n2, d2 = _sphere(x, y, 9.0, -3.0, 13.0, 70.0)
    n = np.where((d2 < d1)[..., None], n2, n1)
    d = np.minimum(d1, d2)
    n[~np.isfinite(d)] = 0
    return n.astype(F32), d.astype(F32)


def roof(H=48, W=64, R=40.0):
    """Two curved slopes meeting at a 77-degree ridge: a crease."""
    x, y = _grid(H, W)
    z = -0.8 * np.abs(x) - y * y / (2 * R)
    n, d = _from_height(z, -0.8 * np.sign(x), -y / R, 150.0)
    return n.astype(F32), d.astype(F32)


MAPS = {"sphere": sphere, "saddle": saddle, "two_spheres": two_spheres, "roof": roof}


def radial_importance(H=48, W=64):
    x, y = _grid(H, W)
    return np.clip(1.2 - np.hypot(x, y) / (0.5 * min(H, W)), 0, 1).astype(F32)


# ---------------------------------------------------------------------------
# comparison

K_FIELDS = ("k1", "k2", "mean", "tensor")


def _dilate(mask):
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    m = out.copy()
    out[:, 1:] |= m[:, :-1]
    out[:, :-1] |= m[:, 1:]
    return out


def _absdiff(a, b):
    d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    return d.max(-1) if d.ndim == 3 else d


def differences(ref, gpu):
    """{field: (max, median over valid pixels)}, curvature fields relative to kmax."""
    kmax = max(float(np.abs(ref.k1).max()), float(np.abs(ref.k2).max())) or 1.0
    gmax = float(np.abs(ref.gradient).max()) or 1.0
    v = ref.valid if ref.valid.any() else np.ones_like(ref.valid)
    out = {"valid (mismatched pixels)": int(np.count_nonzero(ref.valid != gpu.valid))}
    for f in ("silhouette", "crease", "conductance"):
        d = _absdiff(getattr(ref, f), getattr(gpu, f))
        out[f] = (d.max(), float(np.median(d[v])))
    for f, s in [(f, kmax) for f in K_FIELDS] + [("gaussian", kmax * kmax), ("gradient", gmax)]:
        d = _absdiff(getattr(ref, f), getattr(gpu, f)) / s
        out[f + (" / max|grad|" if f == "gradient" else " / kmax")] = (d.max(), float(np.median(d[v])))
    return out


def assert_matches(ref, gpu):
    assert np.array_equal(ref.valid, gpu.valid)
    n = ref.valid.size
    for f in ("silhouette", "crease", "conductance"):
        d = _absdiff(getattr(ref, f), getattr(gpu, f))
        assert d.max() <= 2e-4, f
        assert np.count_nonzero(d > 1e-4) < 1e-3 * n, f
    kmax = max(float(np.abs(ref.k1).max()), float(np.abs(ref.k2).max())) or 1.0
    far = ~_dilate(_absdiff(ref.conductance, gpu.conductance) > 0)
    for f, s in [(f, kmax) for f in K_FIELDS] + [("gaussian", 2 * kmax * kmax)]:
        d = _absdiff(getattr(ref, f), getattr(gpu, f)) / s
        assert d.max() <= 1e-3, f
        assert not far.any() or d[far].max() <= 1e-4, f
        assert np.median(d) <= 1e-5, f
    gmax = float(np.abs(ref.gradient).max()) or 1.0
    assert _absdiff(ref.gradient, gpu.gradient).max() <= 1e-5 * gmax
    aniso = ref.valid & ((ref.k1 - ref.k2) > 1e-2 * kmax)
    if aniso.any():
        dd = np.minimum(np.linalg.norm(ref.dir1 - gpu.dir1, axis=-1),
                        np.linalg.norm(ref.dir1 + gpu.dir1, axis=-1))
        assert dd[aniso].max() <= 1e-3
    np.testing.assert_array_equal(gpu.dir2[..., 0], -gpu.dir1[..., 1])
    np.testing.assert_array_equal(gpu.dir2[..., 1], gpu.dir1[..., 0])
    for f in ("k1", "k2", "mean", "gaussian", "silhouette", "crease", "conductance"):
        assert not getattr(gpu, f)[~gpu.valid].any(), f
        assert getattr(gpu, f).dtype == np.float32 and getattr(gpu, f).shape == ref.valid.shape


def both(normal, depth, **kw):
    # the gpu module runs the explicit scheme: compare it with the explicit reference
    return (np_descriptor.compute(normal, depth, method="explicit", **kw),
            gpu_descriptor.compute(normal, depth, **kw))


# ---------------------------------------------------------------------------
# the synthetic maps exercise what they are meant to


def test_synthetic_maps_have_their_features():
    d = np_descriptor.compute(*sphere())
    assert (~d.valid).sum() > 5 + 48 * 64 // 2            # background and the 5 bad pixels
    assert ((d.silhouette > 0) & (d.silhouette < 1)).any()   # the ramp is used
    d = np_descriptor.compute(*two_spheres())
    inner = d.valid & ~_dilate(~d.valid) & (d.silhouette == 1)
    assert inner.sum() > 10                                 # silhouette between the spheres
    d = np_descriptor.compute(*roof())
    assert (d.crease == 1).sum() >= 2 * 48                  # the ridge
    d = np_descriptor.compute(*saddle())
    assert d.valid.all() and (d.conductance == 1).all()
    assert np.median(d.k1) > 0 > np.median(d.k2)


# ---------------------------------------------------------------------------
# GPU vs NumPy

CASES = {
    "it0": {},
    "it10": {"iterations": 10},
    "it10-importance": {"iterations": 10, "importance": radial_importance()},
}


@needs_gpu
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", list(MAPS))
def test_gpu_matches_numpy_on_synthetic_maps(name, case):
    ref, gpu = both(*MAPS[name](), **CASES[case])
    assert_matches(ref, gpu)


@needs_gpu
@pytest.mark.parametrize("kw", [
    {"foreshortening": 0.0, "iterations": 3},
    {"foreshortening": 0.4, "iterations": 7, "step": 0.2, "eps": 0.05},
    {"silhouette_threshold": 0.05, "crease_angle": np.radians(20.0), "iterations": 2},
], ids=["f0", "f0.4-step-eps", "thresholds"])
def test_gpu_matches_numpy_with_other_parameters(kw):
    for make in (two_spheres, roof):
        ref, gpu = both(*make(), **kw)
        assert_matches(ref, gpu)


@needs_gpu
def test_pixel_size_scalar_and_map():
    n, d = two_spheres()
    ref, gpu = both(n, d, iterations=5, pixel_size=0.01)
    assert_matches(ref, gpu)
    ps = np.full(d.shape, 0.02, F32)
    ps[:, :5] = np.nan
    ps[3, 30] = 0.0
    ref, gpu = both(n, d, iterations=5, pixel_size=ps)
    assert not gpu.valid[:, :5].any() and not gpu.valid[3, 30]
    assert_matches(ref, gpu)


@needs_gpu
@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (2, 3), (33, 35)])
def test_tiny_and_odd_sizes(shape):
    H, W = shape
    n, d = saddle(H, W, R=5.0)
    n[0, 0] = 0  # one invalid pixel
    ref, gpu = both(n, d, iterations=4)
    assert_matches(ref, gpu)


@needs_gpu
def test_all_background_gives_the_empty_descriptor():
    n = np.zeros((4, 5, 3), F32)
    d = np.full((4, 5), np.inf, F32)
    desc = gpu_descriptor.compute(n, d, iterations=3)
    assert not desc.valid.any() and not desc.k1.any() and desc.dir1.shape == (4, 5, 2)


def test_bad_arguments_raise_the_numpy_errors():
    n, d = sphere(16, 16)
    for kw in ({"iterations": -1}, {"step": 0.3}, {"importance": np.ones((3, 3))}):
        with pytest.raises(ValueError) as e_np:
            np_descriptor.compute(n, d, **kw)
        with pytest.raises(ValueError) as e_gpu:
            gpu_descriptor.compute(n, d, **kw)
        assert str(e_np.value) == str(e_gpu.value)
    with pytest.raises(ValueError, match="depth shape"):
        gpu_descriptor.compute(n, d[:4])


@needs_gpu
def test_inputs_are_not_modified():
    n, d = sphere()
    n0, d0 = n.copy(), d.copy()
    gpu_descriptor.compute(n, d, iterations=2, importance=radial_importance())
    np.testing.assert_array_equal(n, n0)
    np.testing.assert_array_equal(d, d0)


# ---------------------------------------------------------------------------
# the passes of a demo scene


@pytest.fixture(scope="module")
def relief_passes():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    build_demos.build_relief(scene)
    return passes.render_passes(scene, samples=1, engine='CYCLES', resolution=(160, 120),
                                resolution_percentage=100)


@needs_gpu
@pytest.mark.render
@pytest.mark.parametrize("case", ["it0", "it10", "it10-world", "it10-importance"])
def test_gpu_matches_numpy_on_relief_demo_passes(relief_passes, case):
    p = relief_passes
    kw = {"iterations": 0 if case == "it0" else 10}
    if case == "it10-world":
        kw["pixel_size"] = p.pixel_size
    if case == "it10-importance":
        kw["importance"] = radial_importance(*p.shape)
    ref, gpu = both(p.normal, p.depth, **kw)
    assert ref.valid.sum() > 0.5 * ref.valid.size
    assert (ref.crease > 0).any() and (ref.silhouette > 0).any()
    assert_matches(ref, gpu)


# ---------------------------------------------------------------------------
# backend choice and fallback


def test_backend_numpy_is_the_reference():
    n, d = sphere()
    desc, used, msg = descriptor_backend.compute(n, d, backend='NUMPY', iterations=3)
    ref = np_descriptor.compute(n, d, iterations=3)
    assert used == 'NUMPY' and msg
    np.testing.assert_array_equal(desc.k1, ref.k1)


def test_backend_gpu_unavailable_falls_back_to_numpy_with_a_message(monkeypatch):
    monkeypatch.setattr(gpu_descriptor, "available", lambda: (False, "no GPU context (test)"))
    n, d = two_spheres()
    for backend in ('GPU', 'AUTO'):
        desc, used, msg = descriptor_backend.compute(n, d, backend=backend, iterations=4)
        assert used == 'NUMPY'
        assert "no GPU context (test)" in msg and "NumPy" in msg
        ref = np_descriptor.compute(n, d, iterations=4)
        for f in ("k1", "k2", "tensor", "gradient", "conductance", "valid"):
            np.testing.assert_array_equal(getattr(desc, f), getattr(ref, f))


def test_backend_gpu_failure_falls_back_to_numpy_with_a_message(monkeypatch):
    monkeypatch.setattr(gpu_descriptor, "available", lambda: (True, "fake GPU"))
    monkeypatch.setattr(gpu_descriptor, "is_software_renderer", lambda: False)

    def broken(*a, **k):
        raise RuntimeError("framebuffer incomplete (test)")

    monkeypatch.setattr(gpu_descriptor, "compute", broken)
    desc, used, msg = descriptor_backend.compute(*sphere(), backend='GPU')
    assert used == 'NUMPY' and "framebuffer incomplete (test)" in msg
    assert desc.valid.any()


@needs_gpu
def test_backend_gpu_when_available():
    n, d = two_spheres()
    desc, used, msg = descriptor_backend.compute(n, d, backend='gpu', iterations=4, workers=2)
    assert used == 'GPU' and GPU_REASON in msg
    assert_matches(np_descriptor.compute(n, d, iterations=4, method="explicit"), desc)


@needs_gpu
def test_backend_auto_says_what_it_chose():
    desc, used, msg = descriptor_backend.compute(*sphere(), backend='AUTO')
    if gpu_descriptor.is_software_renderer():
        assert used == 'NUMPY' and "software" in msg
    else:
        assert used == 'GPU'
    assert msg


def test_backend_rejects_unknown_names_and_bad_arguments():
    n, d = sphere(16, 16)
    with pytest.raises(ValueError, match="backend must be one of"):
        descriptor_backend.compute(n, d, backend='CUDA')
    for backend in ('NUMPY', 'GPU', 'AUTO'):
        with pytest.raises(ValueError, match="iterations"):
            descriptor_backend.compute(n, d, backend=backend, iterations=-2)
