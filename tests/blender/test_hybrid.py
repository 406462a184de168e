"""The hybrid apparent-relief descriptor on a rendered cylinder with known object-space curvature."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.descriptor import hybrid

from bpy_scenes import reset, add_camera, add_light  # noqa: E402


def _cylinder_scene():
    scene = reset()
    add_camera(scene, 'ORTHO', ortho_scale=4.0)
    add_light(scene)
    bpy.ops.mesh.primitive_cylinder_add(vertices=96, radius=1.0, depth=6.0, rotation=(math.pi / 2, 0, 0))
    ob = bpy.context.active_object
    for poly in ob.data.polygons:
        poly.use_smooth = True
    me = ob.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    # Object space: axis z; k1 = 1/r around the axis, k2 = 0 along it.
    around = np.stack([-co[:, 1], co[:, 0], np.zeros(len(co))], 1)
    around /= np.linalg.norm(around, axis=1, keepdims=True)
    for name, val in ((hybrid.ATTR_K1, np.ones(len(co))), (hybrid.ATTR_K2, np.zeros(len(co)))):
        me.attributes.new(name, 'FLOAT', 'POINT').data.foreach_set("value", val.astype(np.float32))
    me.attributes.new(hybrid.ATTR_DIR1, 'FLOAT_VECTOR', 'POINT').data.foreach_set(
        "vector", around.astype(np.float32).ravel())
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    return scene


@pytest.mark.render
def test_hybrid_keeps_object_directions_with_view_magnitude():
    scene = _cylinder_scene()
    n_mat = len(bpy.data.materials)
    desc, p = hybrid.hybrid_descriptor(scene, sigma=1.0, scale=10.0)
    assert len(bpy.data.materials) == n_mat, "the override material must be removed"
    h, w = p.shape
    core = np.zeros((h, w), bool)
    core[8:40, 24:40] = True  # the middle of the cylinder, away from its silhouettes
    core &= desc.valid
    assert core.sum() > 200
    # Object-space k1 direction runs around the axis: image x (axis is image y).
    assert np.median(np.abs(desc.dir1[core][:, 0])) > 0.99
    # |H'| = L, convex: k1' > 0 and k2' ~ 0.
    L = desc.conductance[core]
    assert np.all(L > 0) and np.all(L < 1)
    assert np.allclose(desc.mean[core], L, rtol=1e-3, atol=1e-6)
    assert np.median(np.abs(desc.k2[core])) < 1e-3 * np.median(desc.k1[core])
    # View-dependent magnitude: L grows toward the silhouette (normal varies faster).
    row = desc.conductance[24, 20:44]
    assert row[0] > row[len(row) // 2] and row[-1] > row[len(row) // 2]


@pytest.mark.render
def test_hybrid_warns_without_attributes():
    scene = reset()
    add_camera(scene, 'ORTHO')
    bpy.ops.mesh.primitive_uv_sphere_add()
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    desc, p = hybrid.hybrid_descriptor(scene)
    assert any("Compute Object Curvature" in w for w in p.warnings)
    assert not desc.valid.any()


@pytest.mark.render
def test_compute_descriptor_operator_hybrid_mode():
    import expressive_addon
    from expressive_addon.blender.passes_io import images
    expressive_addon.register()
    try:
        scene = _cylinder_scene()
        scene.expressive.descriptor_type = 'HYBRID'
        assert bpy.ops.expressive.compute_descriptor() == {'FINISHED'}
        curv = next(i for i in bpy.data.images if i.get(images.OWNER_KEY) == "Expressive Curvature")
        a = images.image_to_array(curv)
        assert a[24, 32, 0] > 0 and abs(a[24, 32, 1]) < 1e-3 * a[24, 32, 0]  # k1 > 0, k2 ~ 0
    finally:
        expressive_addon.unregister()
