"""Object-space curvature of mesh objects as mesh attributes (thesis 4.1).

``write_attributes(obj)`` estimates per-vertex principal curvatures and
directions (``core.mesh_curvature``, Rusinkiewicz 2004) on the object's
*evaluated* mesh (shape keys, armature and other deform modifiers applied)
and stores them as POINT-domain attributes of the object's original mesh
``obj.data``:

=====================  ============  ======================================
``expressive_k1``      FLOAT         larger principal curvature
``expressive_k2``      FLOAT         smaller principal curvature
``expressive_mean``    FLOAT         H = (k1 + k2) / 2
``expressive_dir1``    FLOAT_VECTOR  unit direction of k1 (object space)
``expressive_dir2``    FLOAT_VECTOR  unit direction of k2 (object space)
=====================  ============  ======================================

Materials read them with an Attribute node (type "Geometry", name as above),
in EEVEE and Cycles alike. Curvature is convex-positive (a sphere of radius
r gives +1/r) in 1 / (object unit): it is measured on the mesh coordinates,
so the object's transform is ignored. A uniform object scale s divides the
world-space curvature by s; a *non-uniform* scale (or shear from parents)
distorts the surface in a way these object-space values do not follow, and
the directions, mapped to world space by the object matrix, are then no
longer orthogonal unit vectors (a warning says so).

Deforming meshes: objects whose ``expressive_follow`` property is on are
recomputed by a ``frame_change_post`` handler on every frame change,
animation renders included (see :func:`add_handler`).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

import bpy

from ...core import mesh_curvature
from .. import compat

__all__ = [
    "ATTRIBUTES", "CurvatureResult", "mesh_arrays", "write_attributes", "follow_frame",
    "add_handler", "remove_handler", "handler_installed",
]

#: Our attributes: name -> (data type, foreach field, MeshCurvature field).
ATTRIBUTES = {
    "expressive_k1": ('FLOAT', "value", "k1"),
    "expressive_k2": ('FLOAT', "value", "k2"),
    "expressive_mean": ('FLOAT', "value", "mean"),
    "expressive_dir1": ('FLOAT_VECTOR', "vector", "dir1"),
    "expressive_dir2": ('FLOAT_VECTOR', "vector", "dir2"),
}
DOMAIN = 'POINT'

# Modifier types that only move vertices (same count and order): never
# blamed for a change of vertex count.
_DEFORM_ONLY = {
    'ARMATURE', 'CAST', 'CLOTH', 'COLLISION', 'CORRECTIVE_SMOOTH', 'CURVE', 'DATA_TRANSFER',
    'DISPLACE', 'DYNAMIC_PAINT', 'HOOK', 'LAPLACIANDEFORM', 'LAPLACIANSMOOTH', 'LATTICE',
    'MESH_CACHE', 'MESH_DEFORM', 'NORMAL_EDIT', 'SHRINKWRAP', 'SIMPLE_DEFORM', 'SMOOTH',
    'SOFT_BODY', 'SURFACE', 'SURFACE_DEFORM', 'UV_PROJECT', 'UV_WARP', 'VERTEX_WEIGHT_EDIT',
    'VERTEX_WEIGHT_MIX', 'VERTEX_WEIGHT_PROXIMITY', 'VOLUME_DISPLACE', 'WARP', 'WAVE',
    'WEIGHTED_NORMAL', 'TRIANGULATE',
}


@dataclass(frozen=True)
class CurvatureResult:
    """What :func:`write_attributes` computed.

    source: 'EVALUATED' (the evaluated mesh: shape keys and modifiers) or
    'BASE' (``obj.data`` itself). warnings: messages for the user (empty when
    all went as asked); ``warning`` joins them, or is None.
    """
    object_name: str
    mesh_name: str
    source: str
    n_vertices: int
    n_triangles: int
    seconds: float
    warnings: tuple
    curvature: mesh_curvature.MeshCurvature

    @property
    def warning(self):
        return "; ".join(self.warnings) if self.warnings else None


# --------------------------------------------------------------------------
# Mesh data


def mesh_arrays(mesh):
    """(vertices (N, 3) float32, triangles (M, 3) int32, vertex normals (N, 3) float32).

    Object-space coordinates, ``mesh.loop_triangles`` (quads and n-gons
    triangulated the way Blender renders them) and Blender's vertex normals.
    """
    n = len(mesh.vertices)
    co = np.empty(n * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    nor = np.empty(n * 3, dtype=np.float32)
    mesh.vertex_normals.foreach_get("vector", nor)
    return co.reshape(n, 3), tris.reshape(-1, 3), nor.reshape(n, 3)


def _curvature(mesh):
    verts, tris, nor = mesh_arrays(mesh)
    bad = ~np.isfinite(nor).all(axis=1) | (np.linalg.norm(nor, axis=1) < 1e-6)
    if bad.any():  # loose or degenerate vertices: the estimator's own normals
        nor = nor.copy()
        nor[bad] = mesh_curvature.vertex_normals(verts, tris)[bad]
    return mesh_curvature.vertex_curvature(verts, tris, nor), len(verts), len(tris)


# --------------------------------------------------------------------------
# Checks


def _check_object(obj):
    if obj is None:
        raise ValueError("no object given")
    if obj.type != 'MESH':
        raise ValueError("object %r is of type %s, not a mesh: convert it to a mesh first "
                         "(Object > Convert > Mesh)" % (obj.name, obj.type))
    me = obj.data
    if me.is_editmode:
        raise ValueError("object %r is in Edit Mode: switch to Object Mode first" % obj.name)
    if me.library is not None:
        raise ValueError("mesh %r of object %r is linked from a library and cannot be written: "
                         "make it local first" % (me.name, obj.name))
    if len(me.polygons) == 0:
        raise ValueError("mesh %r of object %r has no faces: curvature needs a surface"
                         % (me.name, obj.name))


def _check_names(obj):
    """Raise, before anything is written, if a name of ours is taken by something else."""
    me = obj.data
    clashes = []
    for name, (dtype, _, _) in ATTRIBUTES.items():
        a = me.attributes.get(name)
        if a is not None and (a.data_type != dtype or a.domain != DOMAIN):
            clashes.append("%r (%s on %s, expected %s on %s)"
                           % (name, a.data_type, a.domain, dtype, DOMAIN))
        elif a is None and obj.vertex_groups.get(name) is not None:
            clashes.append("%r (a vertex group)" % name)
    if clashes:
        raise ValueError("mesh %r already has attribute(s) %s that are not the add-on's: "
                         "rename them; nothing was changed" % (me.name, ", ".join(clashes)))


def _topology_modifiers(obj, depsgraph):
    render = getattr(depsgraph, "mode", 'VIEWPORT') == 'RENDER'
    names = []
    for md in obj.modifiers:
        on = md.show_render if render else md.show_viewport
        if on and md.type not in _DEFORM_ONLY:
            names.append("%s (%s)" % (md.name, md.type.replace("_", " ").title()))
    return names


def _scale_warning(obj):
    s = np.abs(np.asarray(obj.matrix_world.to_scale(), dtype=np.float64))
    if s.min() > 0 and s.max() / s.min() > 1.0 + 1e-4:
        return ("object %r has a non-uniform scale (%.3g, %.3g, %.3g): curvature is in object "
                "space and does not follow it (apply the scale to measure the shape you see)"
                % (obj.name, s[0], s[1], s[2]))
    return None


def _shared_warning(obj):
    me = obj.data
    users = [o.name for o in bpy.data.objects if o.data is me and o is not obj]
    if users:
        return ("mesh %r is shared with %s: they all show the curvature computed for %r"
                % (me.name, ", ".join(repr(u) for u in users[:3]) +
                   (" and %d more" % (len(users) - 3) if len(users) > 3 else ""), obj.name))
    return None


# --------------------------------------------------------------------------
# Writing


def _write(me, curv):
    n = len(me.vertices)
    # Create every missing layer first: creating a layer can move the others,
    # so attribute references are fetched afresh after.
    for name, (dtype, _, _) in ATTRIBUTES.items():
        if me.attributes.get(name) is None:
            a = me.attributes.new(name, dtype, DOMAIN)
            if a is None or a.name != name:  # name taken after all (Blender renamed or refused)
                if a is not None:
                    me.attributes.remove(a)
                raise ValueError("could not create attribute %r on mesh %r (name in use)"
                                 % (name, me.name))
    for name, (_, field, src) in ATTRIBUTES.items():
        values = np.ascontiguousarray(getattr(curv, src), dtype=np.float32).ravel()
        expect = n * (3 if field == "vector" else 1)
        if values.size != expect:
            raise RuntimeError("internal: %s has %d values for %d vertices" % (name, values.size, n))
        me.attributes[name].data.foreach_set(field, values)
    me.update_tag()


def write_attributes(obj, depsgraph=None, *, evaluated=True):
    """Compute object-space curvature and store it as attributes of ``obj.data``.

    obj: a mesh object in Object Mode. depsgraph: the depsgraph whose
    evaluated state is measured (default: the context's, brought up to
    date). evaluated: measure the evaluated mesh (shape keys, armature and
    other modifiers) when True, ``obj.data`` itself when False.

    Topology rule: the attributes live on the original mesh's vertices, so
    the evaluated mesh is used only when it has as many vertices as
    ``obj.data``. When a modifier changes the vertex count (Subdivision,
    Remesh, Geometry Nodes, ...) the curvature is computed on the base mesh
    ``obj.data`` (no shape keys or deformation) and a warning names the
    modifier(s); the modifier then interpolates these base-mesh values.

    Curvature is in 1 / (object unit), convex positive, directions in object
    space: the object transform is not applied, and a non-uniform object
    scale is not followed (a warning says so).

    Returns a :class:`CurvatureResult`. Raises ValueError, with nothing
    written, for a non-mesh object, a mesh without faces, Edit Mode, linked
    data, or an attribute (or vertex group) of one of our names that is not
    ours (another type or domain): user data is never replaced.
    """
    t0 = time.perf_counter()
    _check_object(obj)
    _check_names(obj)
    me = obj.data
    warnings = []
    source = 'BASE'
    curv = None
    if evaluated:
        if depsgraph is None:
            depsgraph = bpy.context.evaluated_depsgraph_get()
        ob_eval = obj.evaluated_get(depsgraph)
        tmp = ob_eval.to_mesh()
        try:
            if tmp is not None and len(tmp.vertices) == len(me.vertices):
                if len(tmp.polygons) == 0:
                    raise ValueError("the evaluated mesh of object %r has no faces" % obj.name)
                curv, nv, nt = _curvature(tmp)
                source = 'EVALUATED'
            else:
                n_eval = 0 if tmp is None else len(tmp.vertices)
                mods = _topology_modifiers(obj, depsgraph)
                warnings.append(
                    "object %r: %s change%s the vertex count (%d -> %d): curvature was computed "
                    "on the base mesh (no shape keys or deformation) and does not follow %s" % (
                        obj.name,
                        ("modifier " if len(mods) == 1 else "modifiers ") + ", ".join(mods)
                        if mods else "the modifier stack",
                        "s" if len(mods) <= 1 else "", len(me.vertices), n_eval,
                        "it" if len(mods) <= 1 else "them"))
        finally:
            ob_eval.to_mesh_clear()
    if curv is None:
        curv, nv, nt = _curvature(me)
    _write(me, curv)
    for w in (_scale_warning(obj), _shared_warning(obj)):
        if w:
            warnings.append(w)
    return CurvatureResult(object_name=obj.name, mesh_name=me.name, source=source,
                           n_vertices=nv, n_triangles=nt, seconds=time.perf_counter() - t0,
                           warnings=tuple(warnings), curvature=curv)


# --------------------------------------------------------------------------
# Following deformation


_busy = False
_reported = set()  # (object, message) already printed by the handler


def _say(obj_name, msg, key=None):
    """Print ``msg`` unless (object, key or msg) was printed before."""
    key = (obj_name, msg if key is None else key)
    if key not in _reported:
        _reported.add(key)
        print("Expressive: %s" % msg, file=sys.stderr)


def follow_frame(scene, depsgraph=None):
    """Recompute the attributes of every object with ``expressive_follow`` on.

    Measures each object's evaluated mesh in ``depsgraph`` (the one of the
    frame change: the viewport's, or the render's during a render). The
    written original data is tagged, so Blender's second update pass of the
    same frame change re-evaluates it and the frame is rendered with its own
    curvature. Returns the names of the objects written. Errors are printed
    (once per object and message), never raised.
    """
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    todo, seen = [], set()
    for ob_eval in depsgraph.objects:
        ob = ob_eval.original
        if ob.type != 'MESH' or not getattr(ob, "expressive_follow", False):
            continue
        key = ob.data.as_pointer()
        if key in seen:  # a shared mesh holds one set of attributes
            continue
        seen.add(key)
        todo.append(ob)
    done = []
    for ob in todo:
        try:
            res = write_attributes(ob, depsgraph)
        except (ValueError, RuntimeError) as exc:
            _say(ob.name, "curvature of %r not updated (first on frame %d): %s"
                 % (ob.name, scene.frame_current, exc), key=str(exc))
            continue
        for w in res.warnings:
            _say(ob.name, w)
        done.append(ob.name)
    return done


@bpy.app.handlers.persistent
def _frame_change_post(scene, depsgraph=None):
    global _busy
    if _busy:  # writing data must never re-enter (e.g. a nested frame_set)
        return
    _busy = True
    try:
        follow_frame(scene, depsgraph)
    finally:
        _busy = False


def _ours(fn):
    return (getattr(fn, "__module__", None) == __name__
            and getattr(fn, "__name__", None) == _frame_change_post.__name__)


def handler_installed():
    return any(_ours(fn) for fn in bpy.app.handlers.frame_change_post)


_exit_hook = None


def add_handler():
    """Install the frame_change_post handler (once); :func:`remove_handler` undoes it."""
    global _exit_hook
    remove_handler()
    bpy.app.handlers.frame_change_post.append(_frame_change_post)
    _exit_hook = compat.remove_handler_at_exit(bpy.app.handlers.frame_change_post,
                                               _frame_change_post)


def remove_handler():
    """Remove our handler(s), also copies left by an earlier load of this module."""
    global _exit_hook
    hs = bpy.app.handlers.frame_change_post
    for fn in [fn for fn in hs if _ours(fn)]:
        hs.remove(fn)
    if _exit_hook is not None:
        import atexit
        atexit.unregister(_exit_hook)
        _exit_hook = None
    _reported.clear()
