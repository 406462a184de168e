"""Object-space curvature of a triangle mesh (thesis section 4.1).

Per-vertex curvature tensor after S. Rusinkiewicz, "Estimating curvatures and
their derivatives on triangle meshes", 3DPVT 2004 ([Rus04] in the thesis), the
estimator the thesis uses for the object-space part of the apparent relief
descriptor (section 4.2.2):

1. each face gets a second fundamental form II_f = [[e, f], [f, g]], fitted by
   least squares so that II_f applied to each edge vector gives the difference
   of the vertex normals at its two ends, in an orthonormal frame (t, b) of the
   face plane;
2. II_f is re-expressed in each corner vertex's tangent frame, the frame being
   first rotated (minimal rotation) so that its normal matches the face normal;
3. the vertex sums the re-expressed tensors of its faces, weighted by the
   mixed Voronoi area of its corner (Meyer, Desbrun, Schroeder, Barr 2002)
   over the vertex's total area;
4. the 2x2 vertex tensor is diagonalised: k1 >= k2, dir1, dir2.

Sign: curvature is the derivative of the normal along the surface, so with
*outward* normals convex regions are positive (a sphere of radius r has
k1 = k2 = +1/r). Reversing the face winding (or passing inward normals)
flips every sign. The thesis reports the opposite sign; the project reports
convex = positive throughout (see ``expressive_addon.core``).

Units: 1 / (unit of the vertex coordinates).

Input is triangles only: the caller triangulates quads and n-gons (Blender:
``mesh.loop_triangles``). Everything is vectorised over faces and vertices;
internal arithmetic is float64 (measured peak 250 MB of temporaries for a
100k-vertex, 200k-face mesh), outputs are float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MeshCurvature", "vertex_curvature", "vertex_normals", "corner_areas"]

# A face whose area is below this fraction of its longest squared edge is
# treated as degenerate and ignored (its tensor fit is ill-conditioned:
# the normal-equation determinant is 12 * area**2 * (sum of squared edges)).
_DEGENERATE_REL_AREA = 1e-10


@dataclass(frozen=True)
class MeshCurvature:
    """Per-vertex curvature of a triangle mesh; all arrays float32.

    k1, k2:     (N,) principal curvatures, k1 >= k2, convex = positive.
    dir1, dir2: (N, 3) unit principal directions, orthogonal to each other
                and to ``normal``; (dir1, dir2, normal) is right-handed.
    mean:       (N,) H = (k1 + k2) / 2.
    gaussian:   (N,) K = k1 * k2.
    normal:     (N, 3) unit vertex normals used by the estimate.

    Isolated vertices (no non-degenerate face) get zero curvature, an
    arbitrary orthonormal frame and, unless normals were given, the normal
    (0, 0, 1).
    """

    k1: np.ndarray
    k2: np.ndarray
    dir1: np.ndarray
    dir2: np.ndarray
    mean: np.ndarray
    gaussian: np.ndarray
    normal: np.ndarray


# --------------------------------------------------------------------------
# input checking


def _check_vertices(vertices) -> np.ndarray:
    v = np.asarray(vertices)
    if v.ndim == 1 and v.size == 0:
        v = v.reshape(0, 3)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (N, 3), got {v.shape}")
    if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
        raise ValueError(f"vertices must be real numbers, got dtype {v.dtype}")
    v = v.astype(np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices contain NaN or infinite coordinates")
    return v


def _check_faces(faces, n_vertices: int) -> np.ndarray:
    f = np.asarray(faces)
    if f.ndim == 1 and f.size == 0:
        f = f.reshape(0, 3).astype(np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(
            f"faces must have shape (M, 3) (triangles; triangulate quads and "
            f"n-gons first), got {f.shape}"
        )
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"faces must hold integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64)
    if f.size and (f.min() < 0 or f.max() >= n_vertices):
        raise ValueError(
            f"face indices must lie in [0, {n_vertices}), got range "
            f"[{f.min()}, {f.max()}]"
        )
    return f


def _check_normals(normals, n_vertices: int) -> np.ndarray:
    n = np.asarray(normals)
    if n.ndim != 2 or n.shape != (n_vertices, 3):
        raise ValueError(f"normals must have shape ({n_vertices}, 3), got {n.shape}")
    if not np.issubdtype(n.dtype, np.floating) and not np.issubdtype(n.dtype, np.integer):
        raise ValueError(f"normals must be real numbers, got dtype {n.dtype}")
    n = n.astype(np.float64)
    if not np.all(np.isfinite(n)):
        raise ValueError("normals contain NaN or infinite values")
    length = np.linalg.norm(n, axis=1)
    if np.any(length < 1e-12):
        raise ValueError("normals contain zero-length vectors")
    return n / length[:, None]


# --------------------------------------------------------------------------
# per-face geometry


def _face_geometry(v: np.ndarray, f: np.ndarray):
    """Edges e_j (opposite corner j, e_j = p[j-1] - p[j+1]), doubled-area
    normal, area, squared edge lengths and the non-degenerate mask."""
    p = v[f]  # (M, 3 corners, 3)
    # e0 = p2 - p1, e1 = p0 - p2, e2 = p1 - p0
    e = p[:, [2, 0, 1]] - p[:, [1, 2, 0]]
    cross = np.cross(e[:, 0], e[:, 1])  # = (p1 - p0) x (p2 - p0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    l2 = np.einsum("mjk,mjk->mj", e, e)
    ok = area > _DEGENERATE_REL_AREA * l2.max(axis=1, initial=0.0)
    return e, cross, area, l2, ok


def _corner_areas(e, area, l2, ok) -> np.ndarray:
    """Meyer et al. mixed Voronoi area of each corner, (M, 3)."""
    # d_j = |a||b| cos(angle at corner j), a and b the edges leaving corner j
    d = -np.einsum("mjk,mjk->mj", e[:, [1, 2, 0]], e[:, [2, 0, 1]])
    safe_area = np.where(ok, area, 1.0)
    cot = d / (2.0 * safe_area[:, None])
    w = l2 * cot  # |e_j|^2 cot(angle_j)
    voronoi = 0.125 * (w[:, [1, 2, 0]] + w[:, [2, 0, 1]])
    obtuse = d < 0.0
    any_obtuse = obtuse.any(axis=1)
    mixed = np.where(obtuse, 0.5, 0.25) * area[:, None]
    out = np.where(any_obtuse[:, None], mixed, voronoi)
    out[~ok] = 0.0
    return out


def corner_areas(vertices, faces) -> np.ndarray:
    """Mixed Voronoi area of each face corner (Meyer et al. 2002).

    Returns (M, 3) float32; each row sums to the face area, degenerate faces
    get zeros. The area of vertex i is the sum of its corners' areas.
    """
    v = _check_vertices(vertices)
    f = _check_faces(faces, len(v))
    e, _, area, l2, ok = _face_geometry(v, f)
    return _corner_areas(e, area, l2, ok).astype(np.float32)


def _accumulate(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum rows of ``values`` (K,) or (K, C) into ``n`` bins by ``index``."""
    if values.ndim == 1:
        return np.bincount(index, weights=values, minlength=n)
    return np.stack(
        [np.bincount(index, weights=values[:, c], minlength=n) for c in range(values.shape[1])],
        axis=1,
    )


def _vertex_normals(v, f, e, cross, ok):
    """Angle-weighted vertex normals (Thuermer and Wuethrich 1998), float64;
    rows of zeros where a vertex touches no non-degenerate face."""
    n = len(v)
    if not f.size:
        return np.zeros((n, 3))
    norm = np.linalg.norm(cross, axis=1)
    fn = cross / np.where(ok, norm, 1.0)[:, None]
    fn[~ok] = 0.0
    d = -np.einsum("mjk,mjk->mj", e[:, [1, 2, 0]], e[:, [2, 0, 1]])
    angle = np.arctan2(norm[:, None], d)  # (M, 3), |a x b| is the same at every corner
    contrib = (angle[:, :, None] * fn[:, None, :]).reshape(-1, 3)
    acc = _accumulate(f.reshape(-1), contrib, n)
    length = np.linalg.norm(acc, axis=1)
    good = length > 1e-12
    acc[good] /= length[good, None]
    acc[~good] = 0.0
    return acc


def vertex_normals(vertices, faces) -> np.ndarray:
    """Unit vertex normals, face normals weighted by the corner angle.

    Orientation follows the face winding (counter-clockwise seen from the
    outside gives outward normals). Vertices without a non-degenerate face
    get (0, 0, 1). Returns (N, 3) float32.
    """
    v = _check_vertices(vertices)
    f = _check_faces(faces, len(v))
    e, cross, _, _, ok = _face_geometry(v, f)
    n = _vertex_normals(v, f, e, cross, ok)
    n[np.linalg.norm(n, axis=1) == 0.0] = (0.0, 0.0, 1.0)
    return n.astype(np.float32)


# --------------------------------------------------------------------------
# frames


def _tangent_frame(n: np.ndarray):
    """Orthonormal (u, v) with u x v = n, for unit normals n (K, 3)."""
    axis = np.zeros_like(n)
    axis[np.arange(len(n)), np.argmin(np.abs(n), axis=1)] = 1.0
    u = axis - np.einsum("ij,ij->i", axis, n)[:, None] * n
    u /= np.linalg.norm(u, axis=1)[:, None]
    w = np.cross(n, u)
    return u, w


def _rotate_frame(u, w, old_n, new_n):
    """Rotate the frame (u, w) about old_n x new_n so that old_n becomes new_n
    (Rusinkiewicz's rot_coord_sys). Opposite normals: flip both axes."""
    ndot = np.einsum("ij,ij->i", old_n, new_n)
    opposite = ndot <= -1.0 + 1e-9
    perp_old = new_n - ndot[:, None] * old_n
    dperp = (old_n + new_n) / np.where(opposite, 1.0, 1.0 + ndot)[:, None]
    ru = u - dperp * np.einsum("ij,ij->i", u, perp_old)[:, None]
    rw = w - dperp * np.einsum("ij,ij->i", w, perp_old)[:, None]
    ru[opposite] = -u[opposite]
    rw[opposite] = -w[opposite]
    return ru, rw


# --------------------------------------------------------------------------
# curvature


def _face_tensors(e, cross, ok, vn, f):
    """Least-squares second fundamental form of each non-degenerate face in
    the frame (t, b): returns t, b, face normal and (e, f, g), each (K, ...)."""
    ef = e[ok]
    t = ef[:, 0] / np.linalg.norm(ef[:, 0], axis=1)[:, None]
    nf = cross[ok] / np.linalg.norm(cross[ok], axis=1)[:, None]
    b = np.cross(nf, t)
    fo = f[ok]
    # dn_j = n[j-1] - n[j+1], matching e_j = p[j-1] - p[j+1]
    dn = vn[fo[:, [2, 0, 1]]] - vn[fo[:, [1, 2, 0]]]
    u = np.einsum("mjk,mk->mj", ef, t)
    w = np.einsum("mjk,mk->mj", ef, b)
    dnu = np.einsum("mjk,mk->mj", dn, t)
    dnv = np.einsum("mjk,mk->mj", dn, b)
    suu = (u * u).sum(1)
    suv = (u * w).sum(1)
    svv = (w * w).sum(1)
    a = np.zeros((len(ef), 3, 3))
    a[:, 0, 0] = suu
    a[:, 0, 1] = a[:, 1, 0] = suv
    a[:, 1, 1] = suu + svv
    a[:, 1, 2] = a[:, 2, 1] = suv
    a[:, 2, 2] = svv
    rhs = np.stack([(dnu * u).sum(1), (dnu * w + dnv * u).sum(1), (dnv * w).sum(1)], axis=1)
    efg = np.linalg.solve(a, rhs[:, :, None])[:, :, 0]
    return t, b, nf, efg


def _principal(ku, kuv, kv, u, w):
    """Closed-form eigen-decomposition of [[ku, kuv], [kuv, kv]] in frame
    (u, w): k1 >= k2 and dir1 = cos(theta) u + sin(theta) w."""
    half_sum = 0.5 * (ku + kv)
    radius = np.hypot(0.5 * (ku - kv), kuv)
    theta = 0.5 * np.arctan2(2.0 * kuv, ku - kv)
    d1 = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * w
    return half_sum + radius, half_sum - radius, d1


def vertex_curvature(vertices, faces, normals=None) -> MeshCurvature:
    """Per-vertex principal curvatures and directions of a triangle mesh.

    Thesis section 4.1 (object-space descriptor), estimator of
    Rusinkiewicz 2004; see the module docstring for the steps.

    Parameters
    ----------
    vertices : (N, 3) array of float
        Vertex positions. Must be finite.
    faces : (M, 3) array of int
        Triangles as vertex indices in [0, N). Quads and n-gons must be
        triangulated by the caller. Degenerate (zero-area) faces are skipped.
    normals : (N, 3) array of float, optional
        Vertex normals (normalised here; zero length is an error). Default:
        angle-weighted face normals, oriented by the face winding.

    Returns
    -------
    MeshCurvature
        float32 fields k1, k2, dir1, dir2, mean, gaussian, normal; curvature
        in 1 / (coordinate unit), convex = positive for outward normals.

    Raises
    ------
    ValueError
        On wrong shapes or dtypes, out-of-range indices, non-finite values.
    """
    v = _check_vertices(vertices)
    f = _check_faces(faces, len(v))
    n_vert = len(v)

    e, cross, area, l2, ok = _face_geometry(v, f)
    if normals is None:
        vn = _vertex_normals(v, f, e, cross, ok)
        vn[np.linalg.norm(vn, axis=1) == 0.0] = (0.0, 0.0, 1.0)
    else:
        vn = _check_normals(normals, n_vert)

    u_v, w_v = _tangent_frame(vn)
    ku = np.zeros(n_vert)
    kuv = np.zeros(n_vert)
    kv = np.zeros(n_vert)

    if ok.any():
        t, b, nf, efg = _face_tensors(e, cross, ok, vn, f)
        ca = _corner_areas(e, area, l2, ok)[ok]  # (K, 3)
        fo = f[ok]
        point_area = _accumulate(fo.reshape(-1), ca.reshape(-1), n_vert)

        # one row per corner of a good face
        vi = fo.reshape(-1)
        t3, b3, nf3, efg3 = (np.repeat(x, 3, axis=0) for x in (t, b, nf, efg))
        fe, ff, fg = efg3[:, 0], efg3[:, 1], efg3[:, 2]
        ru, rw = _rotate_frame(u_v[vi], w_v[vi], vn[vi], nf3)
        u1 = np.einsum("ij,ij->i", ru, t3)
        v1 = np.einsum("ij,ij->i", ru, b3)
        u2 = np.einsum("ij,ij->i", rw, t3)
        v2 = np.einsum("ij,ij->i", rw, b3)
        c_u = fe * u1 * u1 + ff * 2.0 * u1 * v1 + fg * v1 * v1
        c_uv = fe * u1 * u2 + ff * (u1 * v2 + u2 * v1) + fg * v1 * v2
        c_v = fe * u2 * u2 + ff * 2.0 * u2 * v2 + fg * v2 * v2
        wt = ca.reshape(-1) / np.where(point_area > 0.0, point_area, 1.0)[vi]
        ku = _accumulate(vi, wt * c_u, n_vert)
        kuv = _accumulate(vi, wt * c_uv, n_vert)
        kv = _accumulate(vi, wt * c_v, n_vert)

    k1, k2, d1 = _principal(ku, kuv, kv, u_v, w_v)
    d2 = np.cross(vn, d1)
    f32 = np.float32
    return MeshCurvature(
        k1=k1.astype(f32),
        k2=k2.astype(f32),
        dir1=d1.astype(f32),
        dir2=d2.astype(f32),
        mean=(0.5 * (k1 + k2)).astype(f32),
        gaussian=(k1 * k2).astype(f32),
        normal=vn.astype(f32),
    )
