"""Set-up owns the preset's look (issue 19): a preset applied before Set Up
Expressive Compositing gives the same written frame as the preset applied
after it, in a process without the add-on; screen-space material styles move
to their deferred form, and those without one are reported with what the
frame shows and how to get the full look."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import compositor_eval as ce  # noqa: E402
from bpy_scenes import cycles_sphere  # noqa: E402
from expressive_addon.blender import compat  # noqa: E402
from expressive_addon.blender.compositor import setup  # noqa: E402
from expressive_addon.blender.pipeline import presets  # noqa: E402
from expressive_addon.blender.shading import materials  # noqa: E402

pytestmark = pytest.mark.usefixtures("registered")


def _scene():
    return cycles_sphere(samples=2, seed=3)


def _mesh(sc):
    return next(o for o in sc.objects if o.type == 'MESH')


def _preset(name):
    return presets.load(presets.shipped()[name])


def test_setup_moves_a_material_style_to_its_deferred_form():
    # X-Toon's deferred form needs 5.x (Map UV); radiance scaling has one on both lines
    name, style = ("Comic ink", 'XTOON') if compat.IS_5 else ("Enhanced realism (RS)", 'RADIANCE_SCALING')
    sc = _scene()
    obj = _mesh(sc)
    original = obj.material_slots[0].material if obj.material_slots else None
    made = presets.apply(sc, _preset(name), [obj])
    assert made and obj.material_slots[0].material.get(materials.STYLE_KEY) == style
    res = setup.setup(sc)
    assert sc.expressive.deferred_style == style
    assert res["moved"] == [(obj.name, style)]
    mat = obj.material_slots[0].material
    assert mat is original and (mat is None or not mat.get(materials.STYLE_KEY))
    assert not [m for _l, m in setup.check(sc) if "keeps its" in m]


def test_style_without_a_deferred_form_is_reported():
    sc = _scene()
    obj = _mesh(sc)
    materials.apply_style(obj, 'LIGHT_WARPING')
    res = setup.setup(sc)
    assert res["moved"] == []
    assert sc.expressive.deferred_style == 'NONE'
    assert obj.material_slots[0].material.get(materials.STYLE_KEY) == 'LIGHT_WARPING'
    msgs = [m for m in res["warnings"] if "keeps its" in m]
    assert len(msgs) == 1
    assert "Light Warping" in msgs[0] and "no compositor form" in msgs[0]
    assert "Render Lines" in msgs[0] and "python -m expressive_addon render" in msgs[0]


def test_a_second_style_stays_and_is_reported():
    sc = _scene()
    first = _mesh(sc)
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(1.5, 0.0, 0.0))
    second = bpy.context.active_object
    second.name = "Zcube"
    materials.apply_style(first, 'MEAN_CURVATURE_CARTOON')
    materials.apply_style(second, 'RADIANCE_SCALING')
    res = setup.setup(sc)
    assert res["moved"] == [(first.name, 'MEAN_CURVATURE_CARTOON')]
    assert second.material_slots[0].material.get(materials.STYLE_KEY) == 'RADIANCE_SCALING'
    msgs = [m for m in res["warnings"] if "keeps its" in m]
    assert len(msgs) == 1 and "Zcube" in msgs[0] and "one deferred style" in msgs[0]


@pytest.mark.parametrize("name", sorted(presets.shipped()))
def test_preset_before_or_after_setup_writes_the_same_frame(name, tmp_path):
    frames = {}
    for order in ("before", "after"):
        sc = _scene()
        obj = _mesh(sc)
        if order == "before":
            presets.apply(sc, _preset(name), [obj])
            setup.setup(sc)
        else:
            setup.setup(sc)
            presets.apply(sc, _preset(name), [obj])
        sc.render.image_settings.file_format = 'OPEN_EXR'
        sc.render.image_settings.color_depth = '32'
        blend = tmp_path / ("%s.blend" % order)
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
        out = tmp_path / ("%s.exr" % order)
        ce.render_without_addon(blend, out, tmp_path)
        frames[order] = ce.read_exr_rgb(out)
    diff = np.abs(frames["before"] - frames["after"])
    assert diff.mean() <= 0.01, (name, float(diff.mean()))
