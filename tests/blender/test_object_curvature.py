"""Object-space curvature as mesh attributes (blender/descriptor/object_curvature.py) and its operator."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import expressive_addon  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import object_curvature as oc
from expressive_addon.core import mesh_curvature  # noqa: E402

from bpy_scenes import reset, add_camera, add_sphere  # noqa: E402

NAMES = ("expressive_k1", "expressive_k2", "expressive_mean", "expressive_dir1", "expressive_dir2")


def attr(mesh, name):
    a = mesh.attributes[name]
    width = 3 if a.data_type == 'FLOAT_VECTOR' else 1
    out = np.empty(len(mesh.vertices) * width, dtype=np.float32)
    a.data.foreach_get("vector" if width == 3 else "value", out)
    return out.reshape(-1, 3) if width == 3 else out


def fresh(obj, depsgraph):
    """Curvature of obj's evaluated geometry, straight from the core."""
    ob_eval = obj.evaluated_get(depsgraph)
    me = ob_eval.to_mesh()
    try:
        v, t, n = oc.mesh_arrays(me)
    finally:
        ob_eval.to_mesh_clear()
    return mesh_curvature.vertex_curvature(v, t, n)


def add_torus(major=3.0, minor=1.0, segments=(96, 48)):
    bpy.ops.mesh.primitive_torus_add(major_radius=major, minor_radius=minor,
                                     major_segments=segments[0], minor_segments=segments[1])
    return bpy.context.active_object


def faceless_mesh(scene, name="Wire"):
    me = bpy.data.meshes.new(name)
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1), (1, 2)], [])
    ob = bpy.data.objects.new(name, me)
    scene.collection.objects.link(ob)
    return ob


def curve_object(scene, name="Curve"):
    cu = bpy.data.curves.new(name, 'CURVE')
    sp = cu.splines.new('POLY')
    sp.points.add(1)
    ob = bpy.data.objects.new(name, cu)
    scene.collection.objects.link(ob)
    return ob


# --------------------------------------------------------------------------
# accuracy


def test_mesh_arrays_triangulates_in_object_space():
    scene = reset()
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(5, 0, 0))
    ob = bpy.context.active_object
    v, t, n = oc.mesh_arrays(ob.data)
    assert v.shape == (8, 3) and n.shape == (8, 3) and t.shape == (12, 3)
    assert np.issubdtype(t.dtype, np.integer)
    np.testing.assert_allclose(np.abs(v), 1.0)  # object space: the location is not applied
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    assert scene.objects[ob.name] is ob


def test_sphere_radius_2():
    scene = reset()
    ob = add_sphere(scene, radius=2.0)
    res = oc.write_attributes(ob)
    assert res.source == 'EVALUATED' and res.warnings == () and res.warning is None
    me = ob.data
    for name in NAMES:
        a = me.attributes[name]
        assert a.domain == 'POINT'
        assert a.data_type == ('FLOAT_VECTOR' if "dir" in name else 'FLOAT')
    for name in ("expressive_mean", "expressive_k1", "expressive_k2"):
        rel = np.abs(attr(me, name) - 0.5) / 0.5
        assert np.median(rel) < 0.05, (name, np.median(rel))
        assert np.median(rel) < 0.002  # measured 2e-4 (128 x 64 UV sphere)
    d1, d2 = attr(me, "expressive_dir1"), attr(me, "expressive_dir2")
    v, _, n = oc.mesh_arrays(me)
    np.testing.assert_allclose(np.linalg.norm(d1, axis=1), 1.0, atol=1e-4)
    assert np.abs((d1 * d2).sum(1)).max() < 1e-4
    assert np.abs((d1 * n).sum(1)).max() < 1e-3


def test_torus_against_analytic():
    reset()
    ob = add_torus(3.0, 1.0)
    oc.write_attributes(ob)
    me = ob.data
    v, _, _ = oc.mesh_arrays(me)
    rho = np.hypot(v[:, 0], v[:, 1])
    cos_v = np.clip(rho - 3.0, -1.0, 1.0)  # v = 0 on the outer equator
    k1_true = np.ones_like(cos_v)
    k2_true = cos_v / (3.0 + cos_v)
    k1, k2 = attr(me, "expressive_k1"), attr(me, "expressive_k2")
    assert np.median(np.abs(k1 - k1_true)) < 0.05  # measured 1.0e-3
    big = np.abs(k2_true) > 0.05  # relative error is meaningless where k2 crosses 0
    assert np.median(np.abs(k2 - k2_true)[big] / np.abs(k2_true[big])) < 0.05  # measured 4.7e-3
    assert np.median(np.abs(k2 - k2_true)) < 0.05 * 0.5  # measured 1.7e-3 (k2 spans [-0.5, 0.25])
    h_true = 0.5 * (k1_true + k2_true)
    assert np.median(np.abs(attr(me, "expressive_mean") - h_true) / h_true) < 0.05
    # dir2 runs along the big circle (around the z axis), dir1 around the tube.
    phi = np.stack([-v[:, 1], v[:, 0], np.zeros(len(v))], axis=1) / rho[:, None]
    assert np.median(np.abs((attr(me, "expressive_dir2") * phi).sum(1))) > 0.99
    assert np.median(np.abs((attr(me, "expressive_dir1") * phi).sum(1))) < 0.01


# --------------------------------------------------------------------------
# evaluated mesh, topology rule


def test_shape_keys_measured_on_the_evaluated_mesh():
    scene = reset()
    ob = add_sphere(scene, radius=1.0)
    ob.shape_key_add(name="Basis", from_mix=False)
    kb = ob.shape_key_add(name="Big", from_mix=False)
    co = np.empty(len(ob.data.vertices) * 3, dtype=np.float32)
    ob.data.vertices.foreach_get("co", co)
    kb.data.foreach_set("co", 4.0 * co)  # radius 4
    kb.value = 1.0
    res = oc.write_attributes(ob)
    assert res.source == 'EVALUATED'
    assert abs(np.median(attr(ob.data, "expressive_mean")) - 0.25) < 0.0125
    res = oc.write_attributes(ob, evaluated=False)
    assert res.source == 'BASE'
    assert abs(np.median(attr(ob.data, "expressive_mean")) - 1.0) < 0.05


def test_topology_changing_modifier_falls_back_to_base_mesh_with_warning():
    scene = reset()
    ob = add_sphere(scene, radius=2.0)
    ob.modifiers.new("MySubdiv", 'SUBSURF')
    ob.modifiers.new("Bend", 'SIMPLE_DEFORM')
    res = oc.write_attributes(ob)
    assert res.source == 'BASE'
    assert len(res.warnings) == 1
    assert "MySubdiv" in res.warning and "Bend" not in res.warning
    assert "base mesh" in res.warning
    assert res.n_vertices == len(ob.data.vertices)
    assert abs(np.median(attr(ob.data, "expressive_mean")) - 0.5) < 0.025
    # The modifier interpolates the base values onto its vertices.
    dg = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(dg).data
    assert len(ev.vertices) > len(ob.data.vertices)
    assert abs(np.median(attr(ev, "expressive_mean")) - 0.5) < 0.025


def test_non_uniform_scale_warns():
    scene = reset()
    ob = add_sphere(scene, radius=1.0)
    ob.scale = (1.0, 1.0, 3.0)
    res = oc.write_attributes(ob)
    assert "non-uniform scale" in res.warning


# --------------------------------------------------------------------------
# errors and user data


@pytest.mark.parametrize("kind", ["CURVE", "FONT", "EMPTY"])
def test_non_mesh_objects_raise(kind):
    scene = reset()
    if kind == 'CURVE':
        ob = curve_object(scene, "MyCurve")
    elif kind == 'FONT':
        ob = bpy.data.objects.new("MyText", bpy.data.curves.new("MyText", 'FONT'))
        scene.collection.objects.link(ob)
    else:
        ob = bpy.data.objects.new("MyEmpty", None)
        scene.collection.objects.link(ob)
    with pytest.raises(ValueError, match=r"%r is of type %s.*convert it to a mesh" % (ob.name, kind)):
        oc.write_attributes(ob)


def test_mesh_without_faces_raises():
    scene = reset()
    ob = faceless_mesh(scene)
    with pytest.raises(ValueError, match="has no faces"):
        oc.write_attributes(ob)
    assert not any(n in ob.data.attributes for n in NAMES)


def test_user_attribute_of_another_type_is_not_clobbered():
    scene = reset()
    ob = add_sphere(scene, radius=2.0)
    me = ob.data
    user = me.attributes.new("expressive_mean", 'FLOAT', 'FACE')
    user.data.foreach_set("value", np.full(len(me.polygons), 7.0, dtype=np.float32))
    other = me.attributes.new("my_weights", 'FLOAT', 'POINT')
    other.data.foreach_set("value", np.full(len(me.vertices), 3.0, dtype=np.float32))
    with pytest.raises(ValueError, match=r"'expressive_mean' \(FLOAT on FACE"):
        oc.write_attributes(ob)
    a = me.attributes["expressive_mean"]
    assert (a.domain, a.data_type) == ('FACE', 'FLOAT')
    vals = np.empty(len(me.polygons), dtype=np.float32)
    a.data.foreach_get("value", vals)
    assert np.all(vals == 7.0)
    # Nothing else was written either.
    assert not any(n in me.attributes for n in NAMES if n != "expressive_mean")
    # Once the user renames theirs, ours is written and theirs is untouched.
    a.name = "users_mean"
    oc.write_attributes(ob)
    assert me.attributes["users_mean"].domain == 'FACE'
    assert np.all(attr(me, "my_weights") == 3.0)
    assert abs(np.median(attr(me, "expressive_mean")) - 0.5) < 0.025


def test_vector_attribute_and_vertex_group_clash():
    scene = reset()
    ob = add_sphere(scene, radius=2.0)
    ob.data.attributes.new("expressive_dir1", 'FLOAT_COLOR', 'POINT')
    with pytest.raises(ValueError, match="expressive_dir1"):
        oc.write_attributes(ob)
    ob.data.attributes.remove(ob.data.attributes["expressive_dir1"])
    ob.vertex_groups.new(name="expressive_k2")
    with pytest.raises(ValueError, match="vertex group"):
        oc.write_attributes(ob)
    assert not any(n in ob.data.attributes for n in NAMES)


def test_rewrite_keeps_our_attributes_in_place():
    scene = reset()
    ob = add_sphere(scene, radius=2.0)
    oc.write_attributes(ob)
    n_attr = len(ob.data.attributes)
    ob.data.transform(__import__("mathutils").Matrix.Scale(2.0, 4))  # radius 4
    oc.write_attributes(ob)
    assert len(ob.data.attributes) == n_attr
    assert abs(np.median(attr(ob.data, "expressive_mean")) - 0.25) < 0.0125


# --------------------------------------------------------------------------
# following deformation


def evaluated_attr(obj, name):
    """The attribute as the current evaluated state holds it, without re-evaluating."""
    dg = bpy.context.view_layer.depsgraph
    return attr(obj.evaluated_get(dg).data, name), dg


def test_handler_added_and_removed_once(registered):
    assert sum(oc._ours(f) for f in bpy.app.handlers.frame_change_post) == 1
    expressive_addon.unregister()
    assert not oc.handler_installed()
    expressive_addon.register()
    assert sum(oc._ours(f) for f in bpy.app.handlers.frame_change_post) == 1


def test_attributes_follow_deforming_column(registered):
    from demo_blend.build_demos import build_deforming
    scene = reset()
    col = build_deforming(scene)
    scene.frame_set(1)
    oc.write_attributes(col)
    bpy.context.evaluated_depsgraph_get()  # a direct write shows after the next evaluation
    start, _ = evaluated_attr(col, "expressive_mean")
    # Control: without Follow Deformation the attributes stay those of frame 1.
    scene.frame_set(13)
    np.testing.assert_array_equal(evaluated_attr(col, "expressive_mean")[0], start)

    col.expressive_follow = True
    seen = {}
    for f in (1, 13, 25, 37):
        scene.frame_set(f)
        mean, dg = evaluated_attr(col, "expressive_mean")
        ref = fresh(col, dg)  # this frame's evaluated geometry
        np.testing.assert_allclose(mean, ref.mean, atol=1e-5)
        np.testing.assert_allclose(evaluated_attr(col, "expressive_k1")[0], ref.k1, atol=1e-5)
        np.testing.assert_allclose(evaluated_attr(col, "expressive_dir2")[0], ref.dir2, atol=1e-4)
        seen[f] = mean
    np.testing.assert_allclose(seen[1], start, atol=1e-6)
    for f in (13, 25, 37):
        assert np.abs(seen[f] - seen[1]).max() > 0.1, f  # bent (~16) or twisted (~0.3)
    assert np.abs(seen[13] - seen[37]).max() > 1.0  # bent right vs bent left


@pytest.mark.render
def test_attributes_follow_in_render(registered):
    """The render pipeline's own frame update runs the handler (animation renders)."""
    from demo_blend.build_demos import build_deforming
    scene = reset()
    col = build_deforming(scene)
    col.expressive_follow = True
    scene.frame_set(1)
    at1 = attr(col.data, "expressive_mean")
    scene.frame_current = 13  # no frame_set: only the render will update the frame
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 1
    scene.render.resolution_x, scene.render.resolution_y = 8, 6
    bpy.ops.render.render()
    at13 = attr(col.data, "expressive_mean")
    assert np.abs(at13 - at1).max() > 1.0
    scene.frame_set(13)
    np.testing.assert_allclose(at13, fresh(col, bpy.context.evaluated_depsgraph_get()).mean,
                               atol=1e-5)


def test_handler_reports_errors_without_raising(registered, capfd):
    scene = reset()
    ob = add_sphere(scene)
    ob.expressive_follow = True
    ob.data.attributes.new("expressive_k1", 'INT', 'POINT')
    scene.frame_set(2)
    scene.frame_set(3)
    err = capfd.readouterr().err
    assert err.count("not updated") == 1 and "expressive_k1" in err  # printed once, not per frame


# --------------------------------------------------------------------------
# operator


def select(*objs):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for o in objs:
        o.select_set(True)
    bpy.context.view_layer.objects.active = objs[0] if objs else None


def test_operator_computes_selected_meshes_and_skips_others(registered, capfd):
    scene = reset()
    sph = add_sphere(scene, radius=2.0)
    cu = curve_object(scene, "MyCurve")
    select(cu, sph)
    assert bpy.ops.expressive.object_curvature() == {'FINISHED'}
    assert abs(np.median(attr(sph.data, "expressive_mean")) - 0.5) < 0.025
    assert sph.expressive_follow is False
    out = capfd.readouterr()
    assert "Skipped 'MyCurve' (Curve)" in out.out + out.err
    assert bpy.ops.expressive.object_curvature(follow_animation=True) == {'FINISHED'}
    assert sph.expressive_follow is True
    # Left unset, the property leaves each object's setting alone.
    assert bpy.ops.expressive.object_curvature() == {'FINISHED'}
    assert sph.expressive_follow is True


def test_operator_poll_needs_a_selected_mesh(registered):
    scene = reset()
    cu = curve_object(scene)
    select(cu)
    assert not bpy.ops.expressive.object_curvature.poll()
    with pytest.raises(RuntimeError, match="poll"):
        bpy.ops.expressive.object_curvature()


def test_operator_error_when_nothing_could_be_computed(registered):
    scene = reset()
    wire = faceless_mesh(scene, "Wire")
    cu = curve_object(scene, "MyCurve")
    select(wire, cu)
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.expressive.object_curvature()


# --------------------------------------------------------------------------
# materials read the attributes


@pytest.mark.render
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_attribute_node_renders_mean_curvature(engine):
    from expressive_addon.blender.passes_io import passes
    scene = reset()
    add_camera(scene)  # orthographic, 5 units up +Z, looking down
    ob = add_sphere(scene, radius=2.0)
    oc.write_attributes(ob)
    mat = bpy.data.materials.new("ShowMean")
    nt = compat.ensure_node_tree(mat)
    nt.nodes.clear()
    at = nt.nodes.new("ShaderNodeAttribute")
    at.attribute_type = 'GEOMETRY'
    at.attribute_name = "expressive_mean"
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1, 1, 1, 1)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(at.outputs["Fac"], em.inputs["Strength"])
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    ob.data.materials.append(mat)
    p = passes.render_passes(scene, engine=engine, samples=1, resolution=(32, 24))
    centre = p.beauty[12, 16, 0]
    assert math.isclose(centre, 0.5, rel_tol=0.05), centre  # measured 0.501 (Cycles)
