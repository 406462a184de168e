"""Every setting and operator of the add-on explains itself (tooltips)."""

import pytest

bpy = pytest.importorskip("bpy")

from expressive_addon.ui import line_operators, operators, preset_ui, properties  # noqa: E402

SKIP = {"rna_type", "name"}        # Blender's own


def _props(rna):
    return [p for p in rna.properties if p.identifier not in SKIP and not p.is_hidden]


def test_every_property_has_a_tooltip(registered):
    missing = []
    for cls in properties.CLASSES:
        for p in _props(cls.bl_rna):
            if not p.description.strip():
                missing.append("%s.%s" % (cls.__name__, p.identifier))
    ob = bpy.types.Object.bl_rna.properties["expressive_follow"]
    if not ob.description.strip():
        missing.append("Object.expressive_follow")
    assert not missing, "no tooltip: " + ", ".join(missing)


def test_every_operator_has_a_description_and_its_options_tooltips(registered):
    missing = []
    for cls in operators.CLASSES + line_operators.CLASSES + preset_ui.CLASSES:
        if not issubclass(cls, bpy.types.Operator):
            continue
        mod, name = cls.bl_idname.split(".")
        rna = getattr(getattr(bpy.ops, mod), name).get_rna_type()
        if not rna.description.strip():
            missing.append(cls.__name__)
        for p in _props(rna):
            if p.identifier in ("filepath", "menu_idname", "directory") and p.is_skip_save:
                continue
            if not p.description.strip():
                missing.append("%s.%s" % (cls.__name__, p.identifier))
    assert not missing, "no tooltip: " + ", ".join(missing)
