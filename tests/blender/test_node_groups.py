"""Node groups built from node_groups/*.json, checked by rendering them against NumPy."""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender.descriptor import descriptor_frames, object_curvature
from expressive_addon.blender.nodes import node_builder
from expressive_addon.blender.passes_io import passes

from bpy_scenes import emission_probe, raw_output  # noqa: E402


def test_every_definition_builds_and_rebuild_is_stable():
    defs = node_builder.load_definitions()
    assert "Expressive Descriptor" in defs
    for name, d in defs.items():
        assert name.startswith("Expressive "), name
        tree = node_builder.ensure_group(name, defs)
        assert tree.get(node_builder.VERSION_KEY) == d.get("version", 1)
        # Every socket of the group's API has a tooltip.
        for item in tree.interface.items_tree:
            if item.item_type == 'SOCKET':
                assert item.description, "%s: socket %s has no tooltip" % (name, item.name)
        # Ensuring again reuses it; an older version is upgraded in place.
        assert node_builder.ensure_group(name, defs) == tree
        tree[node_builder.VERSION_KEY] = 0
        assert node_builder.ensure_group(name, defs) == tree
        assert tree.get(node_builder.VERSION_KEY) == d.get("version", 1)


def test_user_group_with_same_name_is_not_touched():
    user = bpy.data.node_groups.new("Expressive Descriptor", 'ShaderNodeTree')
    user.nodes.new('ShaderNodeMath')
    ours = node_builder.ensure_group("Expressive Descriptor")
    assert ours != user and len(user.nodes) == 1


def test_bad_definition_names_the_problem(tmp_path, monkeypatch):
    (tmp_path / "bad.json").write_text(json.dumps({
        "name": "Expressive Broken", "nodes": {"m": {"type": "ShaderNodeMath"}},
        "links": [["m.Value", "output.Nope"]]}))
    monkeypatch.setattr(node_builder, "DEFINITIONS_DIR", str(tmp_path))
    with pytest.raises(node_builder.DefinitionError, match="Expressive Broken.*no input socket 'Nope'"):
        node_builder.ensure_group("Expressive Broken")


@pytest.mark.render
@pytest.mark.parametrize("engine", ['CYCLES', 'EEVEE'])
def test_descriptor_group_reads_screen_and_object_space(sphere_scene, engine):
    scene = sphere_scene('ORTHO', engine, size=(64, 48))
    raw_output(scene)
    sphere = scene.objects["Sphere"]
    settings = descriptor_frames.DescriptorSettings(foreshortening=1.0, iterations=0, units='WORLD')
    # The group exists before the images: storing them binds the group to them.
    group = node_builder.ensure_group("Expressive Descriptor")
    assert "Expressive Curvature" in node_builder.bind_images()
    p = passes.render_passes(scene, samples=1)
    desc = descriptor_frames.compute(p, settings)
    descriptor_frames.store_images(desc)
    assert node_builder.bind_images() == []
    emission_probe(sphere, group, "Mean", {"Object Space": 0.0})
    shot = passes.render_passes(scene, samples=1)
    inner = desc.valid & (desc.conductance == 1)
    assert inner.sum() > 300
    got = shot.beauty[..., 0][inner]
    want = desc.mean[inner]
    # EEVEE's film stores half floats: 2**-11 relative precision.
    tol = 1e-4 if engine == 'CYCLES' else 1e-3
    assert np.median(np.abs(got - want) / np.abs(want)) < tol
    assert np.max(np.abs(got - want) / np.abs(want)) < 10 * tol
    # Object space: the mesh attributes, 1/r = 1 for the unit sphere.
    object_curvature.write_attributes(sphere)
    emission_probe(sphere, group, "Mean", {"Object Space": 1.0}, name="Probe OS")
    shot = passes.render_passes(scene, samples=1)
    assert np.median(shot.beauty[..., 0][inner]) == pytest.approx(1.0, rel=0.02)
