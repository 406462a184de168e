"""Presets in Blender: apply the shipped looks, save your own, refuse bad files."""

import json
import os

import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.pipeline import presets


@pytest.fixture
def scene_with_mesh(sphere_scene, registered):
    scene = sphere_scene('ORTHO', 'CYCLES')
    sphere = scene.objects["Sphere"]
    for o in scene.objects:
        o.select_set(o is sphere)
    bpy.context.view_layer.objects.active = sphere
    return scene, sphere


def test_every_shipped_preset_applies(scene_with_mesh):
    scene, sphere = scene_with_mesh
    shipped = presets.shipped()
    assert len(shipped) == 6
    for name, path in shipped.items():
        assert bpy.ops.expressive.preset_apply(filepath=path) == {'FINISHED'}, name
        p = presets.load(path)
        st = scene.expressive
        assert [l.name for l in st.line_layers] == [l.name for l in p.lines]
        assert [l.to_spec().kind for l in st.line_layers] == [l.kind for l in p.lines]
        for key, value in p.settings.items():
            got = getattr(st, key)
            assert (tuple(got) if key == "paper_color" else got) == pytest.approx(value), key
        mat = sphere.material_slots[0].material
        if p.style:
            assert mat.get("expressive_style") == p.style, name
    # Comic ink gave the X-Toon style; the original material is kept aside.
    assert bpy.ops.expressive.preset_apply(filepath=shipped["Comic ink"]) == {'FINISHED'}
    assert sphere.material_slots[0].material.get("expressive_style") == "XTOON"
    assert bpy.ops.expressive.restore_materials() == {'FINISHED'}
    assert not sphere.material_slots[0].material or \
        not sphere.material_slots[0].material.get("expressive_style")


def test_save_and_reload_your_own(scene_with_mesh, tmp_path, monkeypatch):
    scene, _ = scene_with_mesh
    monkeypatch.setattr(presets, "user_dir", lambda create=False: str(tmp_path))
    bpy.ops.expressive.line_layer_add(kind='ridge')
    layer = scene.expressive.line_layers[0]
    layer.size, layer.color, layer.paper = 4.5, (0.2, 0.3, 0.4), 0.25
    scene.expressive.iterations = 7
    assert bpy.ops.expressive.preset_save(name="My/look") == {'FINISHED'}
    path = tmp_path / "My_look.json"
    data = json.loads(path.read_text())
    assert data["settings"]["iterations"] == 7 and data["lines"][0]["kind"] == "ridge"
    with pytest.raises(RuntimeError, match="enable Overwrite"):
        bpy.ops.expressive.preset_save(name="My/look")
    scene.expressive.line_layers.clear()
    scene.expressive.iterations = 1
    assert bpy.ops.expressive.preset_apply(filepath=str(path), apply_style=False) == {'FINISHED'}
    l = scene.expressive.line_layers[0]
    assert (l.kind, l.size, l.paper) == ('ridge', pytest.approx(4.5), pytest.approx(0.25))
    assert tuple(l.color) == pytest.approx((0.2, 0.3, 0.4))
    assert scene.expressive.iterations == 7
    assert str(tmp_path) in presets.search_dirs()


def test_bad_preset_is_refused_and_nothing_changes(scene_with_mesh, tmp_path):
    scene, sphere = scene_with_mesh
    bpy.ops.expressive.line_layer_add(kind='contour')
    path = tmp_path / "broken.json"
    path.write_text(json.dumps({"name": "Broken", "settings": {"iterations": -3},
                                "lines": [{"kind": "ridge"}]}))
    with pytest.raises(RuntimeError, match="settings.iterations"):
        bpy.ops.expressive.preset_apply(filepath=str(path))
    assert [l.kind for l in scene.expressive.line_layers] == ['contour']
    assert scene.expressive.iterations == 10


def test_presets_choose_the_deferred_form_where_it_exists(scene_with_mesh):
    from expressive_addon.blender.compositor import setup
    scene, sphere = scene_with_mesh
    shipped = presets.shipped()
    sphere.data.materials.append(bpy.data.materials.new("Mine"))
    before = sphere.material_slots[0].material
    # not set up for compositing: AUTO keeps the material form, and the compositor is untouched
    assert bpy.ops.expressive.preset_apply(filepath=shipped["Enhanced realism (RS)"]) == {'FINISHED'}
    assert sphere.material_slots[0].material.get("expressive_style") == "RADIANCE_SCALING"
    assert not setup.is_set_up(scene) and scene.expressive.deferred_style == 'NONE'
    assert bpy.ops.expressive.restore_materials() == {'FINISHED'}
    # DEFERRED: the scene's deferred style, set up in the compositor; materials unchanged
    for name, path in shipped.items():
        p = presets.load(path)
        assert bpy.ops.expressive.preset_apply(filepath=path, form='DEFERRED') == {'FINISHED'}, name
        form = presets.deferred_form(p.style)
        if form is None:                      # no deferred form on this Blender: the material
            assert sphere.material_slots[0].material.get("expressive_style") == p.style, name
            assert bpy.ops.expressive.restore_materials() == {'FINISHED'}
            continue
        assert scene.expressive.deferred_style == form[0], name
        assert sphere.material_slots[0].material == before, name
        node = next(n for n in setup.sync(scene)["tree"].nodes if n.get(setup.NODE_KEY) == "deferred")
        assert node.node_tree.name.startswith(setup.DEFERRED_GROUPS[form[0]])
    # Pencil is the deferred relief map in pencil colours
    scene.expressive.deferred_style = 'NONE'
    pencil = presets.load(shipped["Pencil sketch"])
    if presets.deferred_form("PENCIL") is not None:
        presets.apply(scene, pencil, [sphere])         # AUTO, now set up: deferred
        assert scene.expressive.deferred_style == 'RELIEF_MAP'
        assert tuple(scene.expressive.deferred_base_colour) == pytest.approx((1.0, 1.0, 1.0))
        assert sphere.material_slots[0].material == before
    with pytest.raises(ValueError):
        presets.apply(scene, pencil, [sphere], form='SOMETIMES')


def test_deferred_preset_needs_a_camera_and_changes_nothing_without_one(scene_with_mesh):
    scene, sphere = scene_with_mesh
    scene.camera = None
    layers = len(scene.expressive.line_layers)
    p = presets.load(presets.shipped()["Enhanced realism (RS)"])
    with pytest.raises(ValueError, match="camera"):
        presets.apply(scene, p, [sphere], form='DEFERRED')
    assert len(scene.expressive.line_layers) == layers and scene.expressive.deferred_style == 'NONE'
