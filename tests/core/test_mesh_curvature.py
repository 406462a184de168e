"""Per-vertex curvature (Rusinkiewicz 2004) on surfaces of known curvature."""

import numpy as np
import pytest

from expressive_addon.core.mesh_curvature import (
    corner_areas,
    vertex_curvature,
    vertex_normals,
)

# --------------------------------------------------------------------------
# analytic meshes (outward normals with counter-clockwise winding)


def icosphere(level, r=1.0):
    t = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=float,
    )
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
         [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
         [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    )
    v /= np.linalg.norm(v, axis=1)[:, None]
    for _ in range(level):
        m = len(f)
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.reshape(-1) + len(v)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1)[:, None]
        a, b, c = inv[:m], inv[m:2 * m], inv[2 * m:]
        v = np.concatenate([v, mid])
        f = np.concatenate([
            np.stack([f[:, 0], a, c], 1), np.stack([f[:, 1], b, a], 1),
            np.stack([f[:, 2], c, b], 1), np.stack([a, b, c], 1),
        ])
    return v * r, f


def grid_faces(nu, nv, wrap_u, wrap_v, rng=None):
    """Two triangles per quad of an nu x nv vertex grid (index i * nv + j);
    with ``rng`` each quad's diagonal is chosen at random."""
    iu = np.arange(nu if wrap_u else nu - 1)
    jv = np.arange(nv if wrap_v else nv - 1)
    i, j = np.meshgrid(iu, jv, indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = ((i + 1) % nu) * nv + (j + 1) % nv
    d = i * nv + (j + 1) % nv
    flip = np.zeros(len(a), bool) if rng is None else rng.random(len(a)) < 0.5
    t1 = np.where(flip[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(flip[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    return np.concatenate([t1, t2])


def torus(R, r, nu, nv):
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    u, v = u.ravel(), v.ravel()
    p = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], 1)
    return p, grid_faces(nu, nv, True, True), u, v


def cylinder(r, height, nu, nz, rng=None):
    """Open cylinder about the z axis, outward normals."""
    u, z = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.linspace(0, height, nz), indexing="ij")
    u, z = u.ravel(), z.ravel()
    p = np.stack([r * np.cos(u), r * np.sin(u), z], 1)
    return p, grid_faces(nu, nz, True, False, rng), z


def rel_err(est, ref):
    return np.abs(est - ref) / np.abs(ref)


# --------------------------------------------------------------------------
# sphere


@pytest.mark.parametrize("level", [3, 5])
def test_sphere_principal_curvatures(level):
    r = 2.5
    v, f = icosphere(level, r)
    c = vertex_curvature(v, f)
    assert np.median(rel_err(c.k1, 1 / r)) < 0.05
    assert np.median(rel_err(c.k2, 1 / r)) < 0.05
    assert np.max(rel_err(c.k1, 1 / r)) < 0.10
    assert np.max(rel_err(c.k2, 1 / r)) < 0.10
    np.testing.assert_allclose(c.mean, 1 / r, rtol=0.05)
    np.testing.assert_allclose(c.gaussian, 1 / r**2, rtol=0.10)


def test_sphere_error_decreases_with_resolution():
    r = 1.0
    errs = []
    for level in (3, 5):
        c = vertex_curvature(*icosphere(level, r))
        errs.append(np.median(np.maximum(rel_err(c.k1, 1 / r), rel_err(c.k2, 1 / r))))
    assert errs[1] < 0.5 * errs[0]
    assert errs[1] < 0.01


@pytest.mark.parametrize("level", [0, 1])
def test_coarse_sphere_is_exact(level):
    # vertex normals are radial, so every face fit is I / r exactly; the
    # result stays exact only if each vertex frame is rotated into the face
    # plane (face and vertex normals differ by up to 37 degrees here)
    r = 3.0
    c = vertex_curvature(*icosphere(level, r))
    np.testing.assert_allclose(c.k1, 1 / r, rtol=1e-5)
    np.testing.assert_allclose(c.k2, 1 / r, rtol=1e-5)


def test_sphere_irregular_tessellation():
    # random tangential jitter, then back onto the sphere: irregular triangles
    rng = np.random.default_rng(1)
    v, f = icosphere(4)
    edge = np.linalg.norm(v[f[0, 0]] - v[f[0, 1]])
    # (the error tracks the irregularity, not the resolution: about 2 % at
    # 0.1 edge of jitter, 4 % at 0.2)
    v = v + rng.normal(scale=0.1 * edge, size=v.shape)
    v /= np.linalg.norm(v, axis=1)[:, None]
    c = vertex_curvature(v, f)
    assert np.median(rel_err(c.k1, 1.0)) < 0.05
    assert np.median(rel_err(c.k2, 1.0)) < 0.05


def test_sphere_normals_are_outward_and_frames_orthonormal():
    v, f = icosphere(3, 2.0)
    c = vertex_curvature(v, f)
    radial = v / np.linalg.norm(v, axis=1)[:, None]
    assert np.min(np.einsum("ij,ij->i", c.normal, radial)) > 0.999
    for a in (c.dir1, c.dir2, c.normal):
        assert a.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
    for a, b in ((c.dir1, c.dir2), (c.dir1, c.normal), (c.dir2, c.normal)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0.0, atol=1e-5)
    # right-handed (dir1, dir2, normal)
    np.testing.assert_allclose(np.cross(c.dir1, c.dir2), c.normal, atol=1e-5)
    for a in (c.k1, c.k2, c.mean, c.gaussian):
        assert a.dtype == np.float32 and a.shape == (len(v),)


def test_inverted_winding_flips_sign():
    r = 1.5
    v, f = icosphere(3, r)
    out = vertex_curvature(v, f)
    inv = vertex_curvature(v, f[:, ::-1])
    np.testing.assert_allclose(inv.normal, -out.normal, atol=1e-6)
    np.testing.assert_allclose(inv.k1, -out.k2, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(inv.k2, -out.k1, rtol=1e-4, atol=1e-6)
    assert np.median(rel_err(inv.mean, -1 / r)) < 0.05
    # inward normals passed explicitly, original winding: same flip
    given = vertex_curvature(v, f, normals=-out.normal)
    np.testing.assert_allclose(given.mean, -out.mean, rtol=1e-4, atol=1e-6)


def test_given_normals_match_computed():
    v, f = icosphere(3)
    c = vertex_curvature(v, f)
    g = vertex_curvature(v, f, normals=3.0 * v)  # exact radial normals, any length
    np.testing.assert_allclose(g.normal, v, atol=1e-6)
    assert np.median(rel_err(g.mean, 1.0)) < 0.05
    np.testing.assert_allclose(g.mean, c.mean, rtol=0.05)


# --------------------------------------------------------------------------
# torus


@pytest.mark.parametrize("nu,nv", [(90, 45), (240, 120)])
def test_torus_curvatures_and_directions(nu, nv):
    R, r = 3.0, 1.0
    p, f, u, v = torus(R, r, nu, nv)
    c = vertex_curvature(p, f)
    k1_true = np.full_like(u, 1 / r)
    k2_true = np.cos(v) / (R + r * np.cos(v))
    assert np.median(rel_err(c.k1, k1_true)) < 0.05
    assert np.median(rel_err(c.k2, k2_true)) < 0.05
    # k2 changes sign: inner half negative (saddle), outer half positive
    assert np.all(np.sign(c.k2[np.cos(v) > 0.2]) > 0)
    assert np.all(np.sign(c.k2[np.cos(v) < -0.2]) < 0)
    np.testing.assert_allclose(c.gaussian, c.k1 * c.k2, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(c.mean, 0.5 * (c.k1 + c.k2), rtol=1e-5, atol=1e-7)
    meridian = np.stack([-np.sin(v) * np.cos(u), -np.sin(v) * np.sin(u), np.cos(v)], 1)
    parallel = np.stack([-np.sin(u), np.cos(u), np.zeros_like(u)], 1)
    assert np.median(np.abs(np.einsum("ij,ij->i", c.dir1, meridian))) > 0.95
    assert np.median(np.abs(np.einsum("ij,ij->i", c.dir2, parallel))) > 0.95
    assert np.all(c.k1 >= c.k2)


# --------------------------------------------------------------------------
# cylinder and plane


def test_cylinder():
    r = 0.8
    rng = np.random.default_rng(0)
    p, f, z = cylinder(r, 4.0, 96, 60, rng)
    c = vertex_curvature(p, f)
    inner = (z > 0.3) & (z < 3.7)  # boundary rings are one-sided estimates
    assert np.median(rel_err(c.k1[inner], 1 / r)) < 0.05
    assert np.median(np.abs(c.k2[inner])) < 0.05 / r
    axis = np.array([0.0, 0.0, 1.0])
    assert np.median(np.abs(c.dir2[inner] @ axis)) > 0.95
    assert np.median(np.abs(c.dir1[inner] @ axis)) < 0.1
    np.testing.assert_allclose(c.gaussian, c.k1 * c.k2, rtol=1e-5, atol=1e-7)


def test_plane_is_flat():
    rng = np.random.default_rng(2)
    nu, nv = 20, 30
    x, y = np.meshgrid(np.arange(nu, dtype=float), np.arange(nv, dtype=float), indexing="ij")
    p = np.stack([x.ravel(), y.ravel(), np.zeros(nu * nv)], 1)
    p[:, :2] += rng.uniform(-0.3, 0.3, size=(nu * nv, 2))
    # tilt the plane so that no axis is special
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    p = p @ q.T + np.array([1.0, -2.0, 3.0])
    f = grid_faces(nu, nv, False, False, rng)
    c = vertex_curvature(p, f)
    for a in (c.k1, c.k2, c.mean, c.gaussian):
        np.testing.assert_allclose(a, 0.0, atol=1e-5)
    np.testing.assert_allclose(np.abs(c.normal @ q[:, 2]), 1.0, atol=1e-5)


# --------------------------------------------------------------------------
# helpers


def test_corner_areas_sum_to_face_area_and_sphere_area():
    v, f = icosphere(3, 2.0)
    ca = corner_areas(v, f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    np.testing.assert_allclose(ca.sum(1), area, rtol=1e-5)
    assert np.all(ca > 0)
    np.testing.assert_allclose(ca.sum(), 4 * np.pi * 4.0, rtol=0.01)


def test_corner_areas_obtuse_triangle():
    v = np.array([[0, 0, 0], [4, 0, 0], [2, 0.5, 0]], float)  # obtuse at vertex 2
    ca = corner_areas(v, [[0, 1, 2]])
    np.testing.assert_allclose(ca[0], [0.25, 0.25, 0.5], rtol=1e-6)


def test_vertex_normals_radial_on_sphere():
    v, f = icosphere(3)
    n = vertex_normals(v, f)
    assert n.dtype == np.float32
    assert np.min(np.einsum("ij,ij->i", n, v)) > 0.9999


# --------------------------------------------------------------------------
# robustness


def test_degenerate_faces_are_skipped():
    v, f = icosphere(3)
    ref = vertex_curvature(v, f)
    # zero-area faces: repeated index, and three collinear vertices
    extra_v = np.array([[0, 0, 2.0], [0, 0, 3.0], [0, 0, 4.0]])
    v2 = np.concatenate([v, extra_v])
    n0 = len(v)
    f2 = np.concatenate([f, [[0, 0, 1], [5, 7, 7], [n0, n0 + 1, n0 + 2]]])
    c = vertex_curvature(v2, f2)
    for name in ("k1", "k2", "mean", "gaussian", "dir1", "dir2", "normal"):
        a = getattr(c, name)
        assert np.all(np.isfinite(a)), name
    np.testing.assert_allclose(c.k1[:n0], ref.k1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(c.k2[:n0], ref.k2, rtol=1e-5, atol=1e-6)
    # the collinear vertices only touch a degenerate face: isolated
    np.testing.assert_array_equal(c.k1[n0:], 0.0)


def test_isolated_vertices_get_zero_curvature_and_valid_frame():
    v, f = icosphere(2)
    v2 = np.concatenate([v, [[5.0, 5.0, 5.0], [-3.0, 0.0, 1.0]]])
    c = vertex_curvature(v2, f)
    iso = slice(len(v), None)
    for a in (c.k1, c.k2, c.mean, c.gaussian):
        np.testing.assert_array_equal(a[iso], 0.0)
    d1, d2, n = c.dir1[iso], c.dir2[iso], c.normal[iso]
    for a in (d1, d2, n):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d1, d2), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d1, n), 0.0, atol=1e-6)


def test_empty_inputs():
    c = vertex_curvature(np.zeros((0, 3)), np.zeros((0, 3), int))
    assert c.k1.shape == (0,) and c.dir1.shape == (0, 3) and c.normal.shape == (0, 3)
    c = vertex_curvature([[0, 0, 0], [1, 0, 0]], np.zeros((0, 3), int))
    np.testing.assert_array_equal(c.k1, 0.0)
    np.testing.assert_allclose(np.linalg.norm(c.dir1, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize(
    "vertices,faces,normals,match",
    [
        (np.zeros((4, 2)), [[0, 1, 2]], None, "vertices must have shape"),
        (np.zeros((4, 3, 1)), [[0, 1, 2]], None, "vertices must have shape"),
        (np.eye(3), [[0, 1, 2, 0]], None, "faces must have shape"),
        (np.eye(3), [0, 1, 2], None, "faces must have shape"),
        (np.eye(3), [[0, 1, 3]], None, "face indices"),
        (np.eye(3), [[0, -1, 2]], None, "face indices"),
        (np.eye(3), [[0.0, 1.0, 2.0]], None, "integer"),
        (np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]], None, "NaN"),
        (np.array([[0, 0, np.inf], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]], None, "NaN"),
        (np.array([["a", "b", "c"]]), np.zeros((0, 3), int), None, "real numbers"),
        (np.eye(3), [[0, 1, 2]], np.ones((2, 3)), "normals must have shape"),
        (np.eye(3), [[0, 1, 2]], np.zeros((3, 3)), "zero-length"),
        (np.eye(3), [[0, 1, 2]], np.full((3, 3), np.nan), "NaN"),
    ],
)
def test_bad_input_raises(vertices, faces, normals, match):
    with pytest.raises(ValueError, match=match):
        vertex_curvature(vertices, faces, normals)
