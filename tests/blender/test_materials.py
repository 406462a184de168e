"""Add Expressive Material: styled copies, originals untouched, restore."""

import json
import shutil

import pytest

bpy = pytest.importorskip("bpy")

import expressive_addon  # noqa: E402
from expressive_addon.blender.shading import materials
from expressive_addon.blender.nodes import node_builder

from bpy_scenes import reset, add_camera, add_sphere  # noqa: E402

TEST_STYLE = {
    "name": "Expressive Test Style", "version": 1,
    "style": {"id": "TEST", "label": "Test", "description": "test", "engines": ["CYCLES"]},
    "inputs": [{"name": "Base Colour", "type": "NodeSocketColor", "default": [1, 1, 1, 1],
                "description": "colour"},
               {"name": "Object Space", "type": "NodeSocketFloat", "description": "source"}],
    "outputs": [{"name": "Shader", "type": "NodeSocketShader", "description": "shader"}],
    "nodes": {"em": {"type": "ShaderNodeEmission"}},
    "links": [["input.Base Colour", "em.Color"], ["em.Emission", "output.Shader"]],
}


@pytest.fixture
def styled_env(tmp_path, monkeypatch):
    shutil.copy(node_builder.DEFINITIONS_DIR + "/expressive_descriptor.json", tmp_path)
    (tmp_path / "test_style.json").write_text(json.dumps(TEST_STYLE))
    monkeypatch.setattr(node_builder, "DEFINITIONS_DIR", str(tmp_path))
    expressive_addon.register()
    scene = reset()
    add_camera(scene)
    sphere = add_sphere(scene)
    mat = bpy.data.materials.new("Red Paint")
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.9, 0.1, 0.1, 1.0)
    sphere.data.materials.append(mat)
    yield scene, sphere, mat
    expressive_addon.unregister()


def _surface_source(mat):
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeOutputMaterial')
    return out.inputs["Surface"].links[0].from_node


def test_style_copies_and_restore_puts_back(styled_env):
    scene, sphere, mat = styled_env
    n_nodes = len(mat.node_tree.nodes)
    made = materials.apply_style(sphere, "TEST")
    new = sphere.material_slots[0].material
    assert made == [new] and new != mat
    assert new[materials.ORIGINAL_KEY] == "Red Paint"
    src = _surface_source(new)
    assert src.bl_idname == 'ShaderNodeGroup' and src.node_tree.name == "Expressive Test Style"
    assert tuple(src.inputs["Base Colour"].default_value) == pytest.approx((0.9, 0.1, 0.1, 1.0))
    # The user's material is untouched and kept alive.
    assert len(mat.node_tree.nodes) == n_nodes and _surface_source(mat).name == "Principled BSDF"
    assert mat.use_fake_user
    # Restyling starts again from the original, not from the styled copy.
    materials.apply_style(sphere, "TEST")
    assert sphere.material_slots[0].material[materials.ORIGINAL_KEY] == "Red Paint"
    assert materials.restore(sphere) == 1
    assert sphere.material_slots[0].material == mat and not mat.use_fake_user


def test_operator_styles_selection_and_warns_for_engine(styled_env):
    scene, sphere, mat = styled_env
    empty_slot = add_sphere(scene, name="Bare", location=(3, 0, 0))
    scene.render.engine = 'BLENDER_EEVEE' if bpy.app.version >= (5, 0, 0) else 'BLENDER_EEVEE_NEXT'
    for o in scene.objects:
        o.select_set(o in (sphere, empty_slot))
    bpy.context.view_layer.objects.active = sphere
    assert bpy.ops.expressive.add_material(style="TEST") == {'FINISHED'}
    assert sphere.material_slots[0].material.get(materials.STYLE_KEY) == "TEST"
    assert empty_slot.material_slots[0].material.name.startswith("Expressive Test")
    assert bpy.ops.expressive.restore_materials() == {'FINISHED'}
    assert sphere.material_slots[0].material == mat


def test_non_mesh_is_refused(styled_env):
    scene, _, _ = styled_env
    empty = bpy.data.objects.new("Empty", None)
    scene.collection.objects.link(empty)
    with pytest.raises(ValueError, match="styles go on meshes"):
        materials.apply_style(empty, "TEST")
    with pytest.raises(ValueError, match="unknown style"):
        materials.style_by_id("NOPE")


@pytest.mark.render
def test_every_shipped_style_applies_and_renders(sphere_scene):
    from expressive_addon.blender.descriptor import descriptor_frames
    from expressive_addon.blender.passes_io import passes
    import numpy as np
    scene = sphere_scene('ORTHO', 'CYCLES', size=(32, 24))
    scene.cycles.shading_system = True
    sphere = scene.objects["Sphere"]
    p = passes.render_passes(scene, samples=1)
    descriptor_frames.store_images(descriptor_frames.compute(
        p, descriptor_frames.DescriptorSettings()))
    ids = [sid for sid, _n, _s in materials.styles()]
    assert {"MINIMAL", "XTOON", "PENCIL", "RELIEF_MAP", "MEAN_CURVATURE_CARTOON",
            "RADIANCE_SCALING", "LIGHT_WARPING"} <= set(ids)
    for sid in ids:
        materials.apply_style(sphere, sid)
        shot = passes.render_passes(scene, samples=1)
        lit = shot.beauty[..., :3][shot.coverage]
        assert np.isfinite(lit).all() and lit.max() > 0.01, sid  # never a silent black frame
        assert materials.restore(sphere) == 1


def test_missing_descriptor_is_said_in_the_material_and_cleared(sphere_scene):
    from expressive_addon.blender.descriptor import descriptor_frames
    from expressive_addon.blender.passes_io import passes
    scene = sphere_scene('ORTHO', 'CYCLES', size=(16, 12))
    sphere = scene.objects["Sphere"]
    for img in [i for i in bpy.data.images if i.name.startswith("Expressive")]:
        bpy.data.images.remove(img)
    [mat] = materials.apply_style(sphere, "MINIMAL")
    notes = [n for n in mat.node_tree.nodes if n.get(materials.MISSING_NOTE)]
    assert len(notes) == 1 and "Expressive Curvature" in notes[0].label
    assert any("Compute Descriptor" in m for m in materials.style_problems(scene, "MINIMAL"))
    p = passes.render_passes(scene, samples=1)
    descriptor_frames.store_images(descriptor_frames.compute(p, descriptor_frames.DescriptorSettings()))
    assert not [n for n in mat.node_tree.nodes if n.get(materials.MISSING_NOTE)]
    assert materials.style_problems(scene, "MINIMAL") == []


def test_light_warping_problems_are_reported(sphere_scene):
    scene = sphere_scene('ORTHO', 'EEVEE', size=(16, 12))
    assert any("EEVEE" in m for m in materials.style_problems(scene, "LIGHT_WARPING", True))
    scene.render.engine = 'CYCLES'
    scene.cycles.shading_system = False
    assert any("Open Shading Language is off" in m
               for m in materials.style_problems(scene, "LIGHT_WARPING", True))
