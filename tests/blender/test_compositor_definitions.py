"""Every JSON definition (node_groups/ and node_groups/compositor/) read as data:
no sentence said twice in a tooltip, no key that nothing reads, no socket
named "None", input ranges that hold the panel's, every optional (``?``)
input checked against compat on this Blender line (a renamed socket fails
loudly), and the builder below the modules that extend it (issue 20)."""

import ast
import collections
import glob
import json
import os
import re

import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.blender.nodes import node_builder, node_ops  # noqa: E402
from expressive_addon.ui import properties  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FILES = sorted(glob.glob(os.path.join(ROOT, "node_groups", "*.json"))
               + glob.glob(os.path.join(ROOT, "node_groups", "compositor", "*.json")))


def _load(path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def _by_name():
    out = collections.defaultdict(list)
    for f in FILES:
        d = _load(f)
        out[d["name"]].append(d)
    return out


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_no_tooltip_repeats_a_sentence(path):
    d = _load(path)
    texts = [("the group", d.get("description", ""))] + [
        ("socket %r" % i["name"], i.get("description", "")) for i in d.get("inputs", []) + d.get("outputs", [])]
    for who, text in texts:
        sentences = [s.strip() for s in re.split(r"(?<=[.;!?])\s+", text) if len(s.strip()) > 15]
        twice = [s for s, n in collections.Counter(sentences).items() if n > 1]
        assert not twice, "%s, %s says %d time(s) again: %r" % (os.path.basename(path), who,
                                                               len(twice), twice[0][:80])


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_no_key_that_nothing_reads_and_no_socket_named_none(path):
    d = _load(path)
    assert node_builder.unknown_keys(d) == []
    for item in d.get("inputs", []) + d.get("outputs", []):
        assert item["name"].strip() and item["name"] not in ("None", "none", "null"), item


def test_a_dead_key_is_refused_when_definitions_load(tmp_path, monkeypatch):
    (tmp_path / "bad.json").write_text(json.dumps({
        "name": "Expressive Bad (Compositor)", "type": "CompositorNodeTree",
        "inputs": [{"name": "X", "type": "NodeSocketFloat", "description": "x", "soft_max": 2}]}))
    monkeypatch.setattr(node_builder, "COMPOSITOR_DIR", str(tmp_path))
    with pytest.raises(node_builder.DefinitionError, match="soft_max in socket 'X'"):
        node_builder.load_definitions("compositor")


#: Group inputs that set-up writes straight from a panel setting: (group, input, RNA struct, property).
PANEL_INPUTS = [("Expressive Lines (Compositor)", name, "ExpressiveLineLayer", prop) for name, prop in (
    ("Size", "size"), ("Opacity", "opacity"), ("Softness", "pencil_sigma"), ("Paper", "paper"),
    ("Interruptions", "interruptions"), ("Noise Scale", "noise_scale"), ("Seed", "seed"))] + [
    (setup.IMPORTANCE_GROUP, "Focus Distance", "ExpressiveSettings", "focus_distance"),
    (setup.IMPORTANCE_GROUP, "Falloff", "ExpressiveSettings", "focus_falloff"),
    ("Expressive Descriptor (Compositor)", "Foreshortening", "ExpressiveSettings", "foreshortening"),
] + [(group, setup.DEFERRED_INPUTS[prop], "ExpressiveSettings", prop)
     for style, group in setup.DEFERRED_GROUPS.items() for prop in setup.DEFERRED_SETTINGS[style]]


def test_group_input_ranges_hold_the_panels(registered):
    defs = _by_name()
    wrong, checked = [], 0
    for group, name, struct, prop in PANEL_INPUTS:
        p = getattr(properties, struct).bl_rna.properties[prop]
        if p.type not in ('FLOAT', 'INT') or getattr(p, "array_length", 0):
            continue
        for d in defs[group]:
            item = next(i for i in d["inputs"] if i["name"] == name)
            checked += 1
            lo, hi = item.get("min", float("-inf")), item.get("max", float("inf"))
            tol = lambda v: 1e-6 * max(1.0, abs(v))          # float32 property limits
            if lo > p.hard_min + tol(p.hard_min) or hi < p.hard_max - tol(p.hard_max):
                wrong.append("%s %r: [%s, %s] cuts the panel's %s [%s, %s] (values clamped silently)"
                             % (group, name, lo, hi, prop, p.hard_min, p.hard_max))
    assert checked > 20
    assert not wrong, "\n".join(wrong)


def _optional_inputs():
    """``{(node type, input)}`` of every ``?`` input of every definition (both lines')."""
    kinds = {k: v[0] for k, v in node_ops._KINDS.items()}
    found = set()
    for f in FILES:
        d = _load(f)
        for spec in d.get("nodes", {}).values():
            for key in spec.get("inputs", {}):
                if key.endswith("?"):
                    found.add((spec["type"], key[:-1]))
        for op in d.get("ops", []):
            if len(op) > 2 and isinstance(op[-1], dict):
                family, _, mode = op[1].partition(":")
                idname = mode if family == "node" else kinds.get(family)
                for key in op[-1].get("in", {}):
                    if key.endswith("?"):
                        assert idname, "%s: op %r has an optional input on a %r" % (f, op[0], op[1])
                        found.add((idname, key[:-1]))
    return found


def test_every_optional_input_is_where_compat_says():
    found = _optional_inputs()
    assert ("CompositorNodeTranslate", "Interpolation") in found
    tree = bpy.data.node_groups.new("probe", 'CompositorNodeTree')
    wrong = []
    try:
        for idname, key in sorted(found):
            assert (idname, key) in compat.OPTIONAL_INPUTS, "%s %r is not listed in compat" % (idname, key)
            node = tree.nodes.new(idname)
            has = any(s.name == key for s in node.inputs)
            if has != compat.has_optional_input(idname, key):
                wrong.append("%s %r: node %s it, compat says %s" % (
                    idname, key, "has" if has else "lacks", compat.has_optional_input(idname, key)))
    finally:
        bpy.data.node_groups.remove(tree)
    assert not wrong, "\n".join(wrong)


def test_a_renamed_optional_input_fails_loudly(monkeypatch):
    defn = {"name": "Expressive Probe (Compositor)", "type": "CompositorNodeTree",
            "inputs": [{"name": "Image", "type": "NodeSocketVector", "description": "x"}],
            "outputs": [{"name": "Image", "type": "NodeSocketVector", "description": "y"}],
            "ops": [["t", "translate", "input.Image", 1.0, 0.0, {"in": {"Interpolation?": "'Nearest'"}}],
                    ["s", "vmath:ADD", "input.Image", "t"]],
            "outputs_from": {"Image": "s"}}
    node_builder.build(defn)                                  # as listed: fine on both lines
    monkeypatch.setitem(compat.OPTIONAL_INPUTS, ("CompositorNodeTranslate", "Interpolation"),
                        not compat.IS_5)                      # the table and the node disagree
    with pytest.raises(node_builder.DefinitionError, match="renamed"):
        node_builder.build(defn)
    defn["ops"][0][-1]["in"] = {"Interpolatoin?": "'Nearest'"}
    with pytest.raises(node_builder.DefinitionError, match="not listed in compat"):
        node_builder.build(defn)


def _imports(path):
    tree = ast.parse(open(path, encoding="utf-8").read())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out.update(a.name for a in node.names)
            out.add(node.module or "")
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_the_builder_is_below_the_ops_form_and_the_osl_support():
    base = os.path.join(ROOT, "expressive_addon", "blender")
    builder = _imports(os.path.join(base, "nodes", "node_builder.py"))
    assert not builder & {"node_ops", "osl_support", "shading", "..shading"}, builder
    assert "node_builder" in _imports(os.path.join(base, "nodes", "node_ops.py"))
    assert "node_builder" in _imports(os.path.join(base, "shading", "osl_support.py"))
    src = open(os.path.join(base, "nodes", "node_builder.py"), encoding="utf-8").read()
    assert not re.search(r"bpy\.app\.version\b(?!_string)", src), "version checks belong in compat.py"


def test_version_checks_live_in_compat():
    offenders = []
    for path in glob.glob(os.path.join(ROOT, "expressive_addon", "**", "*.py"), recursive=True):
        if path.endswith(os.path.join("blender", "compat.py")):
            continue
        src = open(path, encoding="utf-8").read()
        if re.search(r"bpy\.app\.version\b(?!_string)", src) or re.search(r"[\"']Blender 4\.5", src):
            offenders.append(os.path.relpath(path, ROOT))
    assert not offenders, offenders
