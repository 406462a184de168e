"""The compositor definitions (node_groups/compositor/): every one builds on
this Blender line, with a tooltip on every socket; parameter sets give
separate trees; a user's group of the same name is left alone; and the
builder refuses a definition that would compute on a translated grid."""

import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import groups  # noqa: E402
from expressive_addon.blender.nodes import node_builder, node_ops  # noqa: E402

PARAMS = {
    groups.DESCRIPTOR: groups.descriptor_params(30, shape=(64, 64)),
    groups.LINES: groups.lines_params("contour", 3, 2),
    groups.PYRAMID: groups.descriptor_params(30, shape=(64, 64)).get("pyramid"),
    "Expressive Pyramid Step (Compositor)": {"gated": 1},
    "Expressive Sobel (Compositor)": {"compat": 0 if compat.IS_5 else 1},
}


def test_every_compositor_definition_builds_with_tooltips_and_upgrades_in_place():
    defs = node_builder.load_definitions("compositor")
    assert groups.DESCRIPTOR in defs
    assert (groups.LINES in defs) == compat.IS_5          # the lines need 5.x
    for name, d in defs.items():
        assert name.startswith("Expressive ") and name.endswith(("(Compositor)", "(Deferred)")), name
        tree = node_builder.ensure_group(name, defs, params=PARAMS.get(name))
        assert tree.bl_idname == 'CompositorNodeTree'
        for item in tree.interface.items_tree:
            if item.item_type == 'SOCKET':
                assert item.description, "%s: socket %s has no tooltip" % (name, item.name)
        assert node_builder.ensure_group(name, defs, params=PARAMS.get(name)) == tree
        tree[node_builder.VERSION_KEY] = 0
        assert node_builder.ensure_group(name, defs, params=PARAMS.get(name)) == tree
        assert tree[node_builder.VERSION_KEY] == d.get("version", 1)


def test_parameter_sets_are_separate_trees():
    a = groups.ensure_descriptor_group(2)
    b = groups.ensure_descriptor_group(5)
    assert a != b
    assert groups.ensure_descriptor_group(2) == a
    step = ("Expressive Pyramid Step (Compositor)" if groups.pyramid_supported()
            else "Expressive Diffusion Step (Compositor)")

    def steps(t):
        return sum(1 + steps(n.node_tree) if n.node_tree.get(node_builder.NAME_KEY) == step
                   else steps(n.node_tree)
                   for n in t.nodes if n.bl_idname == 'CompositorNodeGroup') if t else 0
    assert (steps(a), steps(b)) == (2, 5)


def test_users_group_of_the_same_name_is_left_alone():
    user = bpy.data.node_groups.new(groups.DESCRIPTOR, 'CompositorNodeTree')
    user.nodes.new('CompositorNodeBlur')
    ours = groups.ensure_descriptor_group(1)
    assert ours != user and len(user.nodes) == 1


def test_translated_first_input_is_refused():
    defn = {"name": "Expressive Bad (Compositor)", "type": "CompositorNodeTree",
            "inputs": [{"name": "Image", "type": "NodeSocketVector", "description": "x"}],
            "outputs": [{"name": "Out", "type": "NodeSocketVector", "description": "y"}],
            "ops": [["t", "translate", "input.Image", 1.0, 0.0],
                    ["s", "vmath:ADD", "t", "input.Image"]],
            "outputs_from": {"Out": "s"}}
    with pytest.raises(node_builder.DefinitionError, match="shifted grid"):
        node_ops.check_domains(defn, "test")
    defn["ops"][1] = ["s", "vmath:ADD", "input.Image", "t"]          # frame's grid first: fine
    node_ops.check_domains(defn, "test")


def test_lines_group_refused_or_built_per_kind():
    if not compat.IS_5:
        with pytest.raises(RuntimeError, match="5.x"):
            groups.ensure_lines_group("ridge")
        return
    trees = {k: groups.ensure_lines_group(k, 3) for k in groups.KINDS}
    assert len(set(trees.values())) == len(groups.KINDS)
    with pytest.raises(ValueError, match="kind must be one of"):
        groups.lines_params("crease")
