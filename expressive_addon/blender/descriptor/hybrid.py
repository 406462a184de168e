"""Hybrid "apparent relief" descriptor (thesis 4.2, NPAR 2008) of a rendered frame.

Object-space principal directions and curvature signs come from the mesh
attributes written by :mod:`object_curvature` (``expressive_k1``,
``expressive_k2``, ``expressive_dir1``); their view-dependent magnitude comes
from the screen-space variation of the normals (Di Zenzo tensor, ``core.relief``).

The per-pixel object-space values are rendered in a data prepass: a temporary
copy of the scene renders with a temporary override material that writes them
as shader AOVs, so the user's materials are never touched. The prepass always
uses Cycles (1 sample): Blender 4.5's EEVEE writes no AOVs from an override
material.
"""

import numpy as np

import bpy

from ...core import descriptor, relief
from .. import compat
from ..passes_io import passes

ATTR_K1, ATTR_K2, ATTR_DIR1 = "expressive_k1", "expressive_k2", "expressive_dir1"
AOV_K, AOV_DIR = "expressive_os_k", "expressive_os_dir"


def _override_material():
    mat = bpy.data.materials.new("~expressive_object_space")
    compat.ensure_node_tree(mat)
    nt = mat.node_tree
    nt.nodes.clear()
    k1 = nt.nodes.new('ShaderNodeAttribute')
    k1.attribute_name = ATTR_K1
    k2 = nt.nodes.new('ShaderNodeAttribute')
    k2.attribute_name = ATTR_K2
    d1 = nt.nodes.new('ShaderNodeAttribute')
    d1.attribute_name = ATTR_DIR1
    comb = nt.nodes.new('ShaderNodeCombineXYZ')
    nt.links.new(k1.outputs['Fac'], comb.inputs[0])
    nt.links.new(k2.outputs['Fac'], comb.inputs[1])
    vt = nt.nodes.new('ShaderNodeVectorTransform')
    vt.vector_type, vt.convert_from, vt.convert_to = 'VECTOR', 'OBJECT', 'CAMERA'
    nt.links.new(d1.outputs['Vector'], vt.inputs[0])
    for name, sock in ((AOV_K, comb.outputs[0]), (AOV_DIR, vt.outputs[0])):
        aov = nt.nodes.new('ShaderNodeOutputAOV')
        aov.aov_name = name
        nt.links.new(sock, aov.inputs['Color'])
    # A surface shader is needed, or Cycles skips the AOV outputs.
    diff = nt.nodes.new('ShaderNodeBsdfDiffuse')
    out = nt.nodes.new('ShaderNodeOutputMaterial')
    nt.links.new(diff.outputs[0], out.inputs['Surface'])
    return mat


def object_space_prepass(scene, frame=None, *, resolution_percentage=None):
    """Render the object-space curvature attributes per pixel.

    Returns ``(passes, k1, k2, dir1)``: the prepass :class:`Passes` (its normals
    and depth are valid too), per-pixel k1, k2 (1/object unit) and the
    image-plane projection (x right, y up, not normalised) of dir1.
    """
    mat = _override_material()
    try:
        p = passes.render_passes(scene, frame, engine='CYCLES', samples=1,
                                 resolution_percentage=resolution_percentage,
                                 aovs={AOV_K: 'COLOR', AOV_DIR: 'COLOR'}, material_override=mat)
    finally:
        bpy.data.materials.remove(mat)
    k = p.aovs[AOV_K]
    # Cycles camera space: x right, y up, z forward.
    d = np.ascontiguousarray(p.aovs[AOV_DIR][..., :2])
    return p, k[..., 0].copy(), k[..., 1].copy(), d


def compute(normal, k1, k2, dir1, valid, *, sigma=1.0, scale=10.0):
    """The hybrid descriptor as a :class:`core.descriptor.Descriptor`.

    ``tensor`` is II' = (L / |H|) II; ``k1``..``gaussian`` are its principal
    values (1/pixel, |H| = L in [0, 1)). ``gradient`` is zero and
    ``silhouette``/``crease`` are zero (this descriptor has none);
    ``conductance`` holds L, the view-dependent strength.
    """
    valid = np.asarray(valid, bool) & (np.hypot(dir1[..., 0], dir1[..., 1]) > 1e-6)
    ii = relief.image_plane_tensor(k1, k2, dir1, valid)
    t, L = relief.apparent_relief(normal, ii, sigma=sigma, scale=scale, valid=valid)
    e, f, g = (np.ascontiguousarray(t[..., i]) for i in range(3))
    a1, a2, d1 = descriptor.principal(e, f, g)
    d2 = np.stack([-d1[..., 1], d1[..., 0]], axis=-1)
    zero = np.zeros_like(a1)
    inval = ~valid
    for a in (a1, a2, d1, d2):
        a[inval] = 0
    return descriptor.Descriptor(
        k1=a1, k2=a2, dir1=d1, dir2=d2, mean=(0.5 * (a1 + a2)).astype(np.float32),
        gaussian=(a1 * a2).astype(np.float32), tensor=t, gradient=np.zeros(a1.shape + (2,), np.float32),
        silhouette=zero, crease=zero.copy(), conductance=L, valid=valid)


def hybrid_descriptor(scene, frame=None, *, sigma=1.0, scale=10.0, resolution_percentage=None):
    """Prepass + :func:`compute` for one frame of ``scene``. Returns ``(descriptor, passes)``."""
    p, k1, k2, d = object_space_prepass(scene, frame, resolution_percentage=resolution_percentage)
    if not (np.any(k1[p.coverage]) or np.any(k2[p.coverage])):
        p.warnings.append("no visible object carries curvature attributes: run Compute Object "
                          "Curvature on the meshes first")
    return compute(p.normal, k1, k2, d, p.coverage, sigma=sigma, scale=scale), p
