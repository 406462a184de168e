"""Presets (core.presets): shipped files parse; wrong values are refused with the field named."""

import glob
import json
import os

import pytest

from expressive_addon.core import presets
from expressive_addon.core.line_layers import LayerSpec

SHIPPED = os.path.join(os.path.dirname(__file__), "..", "..", "expressive_addon", "presets")
NAMES = {"Scientific illustration", "Comic ink", "Pencil sketch", "Minimal noir",
         "Enhanced realism (RS)", "Watercolour lines"}
STYLES = {"XTOON", "MINIMAL", "PENCIL", "RADIANCE_SCALING", "RELIEF_MAP"}


def test_shipped_presets_parse():
    found = {}
    for path in glob.glob(os.path.join(SHIPPED, "*.json")):
        p = presets.load(path, styles=STYLES)
        found[p.name] = p
        assert all(isinstance(l, LayerSpec) for l in p.lines)
    assert set(found) == NAMES
    assert found["Enhanced realism (RS)"].lines == []
    assert found["Minimal noir"].style == "MINIMAL"
    assert found["Watercolour lines"].settings["lines_background"] == "PAPER"


def good():
    return {"format": presets.FORMAT, "name": "Mine", "settings": {"iterations": 4},
            "style": "XTOON", "lines": [{"kind": "contour"}]}


@pytest.mark.parametrize("change, field", [
    (lambda d: d["settings"].update(iterations=2.5), "settings.iterations"),
    (lambda d: d["settings"].update(iterations="__import__('os').system('x')"), "settings.iterations"),
    (lambda d: d["settings"].update(foreshortening=3), "settings.foreshortening"),
    (lambda d: d["settings"].update(foreshortening=True), "settings.foreshortening"),
    (lambda d: d["settings"].update(units="INCH"), "settings.units"),
    (lambda d: d["settings"].update(paper_color=[1, 1]), "settings.paper_color"),
    (lambda d: d["settings"].update(lines_write_layers=1), "settings.lines_write_layers"),
    (lambda d: d["settings"].update(bogus=1), "bogus"),
    (lambda d: d.update(style="SKETCHY"), "style"),
    (lambda d: d.update(style_inputs={"Gain": "1+1"}), "style_inputs"),
    (lambda d: d.update(lines=[{"kind": "contour", "size": 0}]), "lines[0].size"),
    (lambda d: d.update(lines=[{"kind": "contour"}, {"kind": "crease"}]), "lines[1].kind"),
    (lambda d: d.update(lines="contour"), "lines"),
    (lambda d: d.update(name=""), "name"),
    (lambda d: d.update(format="v9"), "format"),
    (lambda d: d.update(script="import os"), "script"),
])
def test_wrong_values_are_refused_with_the_field_named(tmp_path, change, field):
    d = good()
    change(d)
    path = tmp_path / "Bad one.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError) as err:
        presets.load(str(path), styles=STYLES)
    assert field in str(err.value) and "Bad one.json" in str(err.value)


def test_not_json_and_round_trip(tmp_path):
    path = tmp_path / "p.json"
    path.write_text("{'name': 'python dict, not JSON'}")
    with pytest.raises(ValueError, match="not valid JSON"):
        presets.load(str(path))
    p = presets.parse(good(), styles=STYLES)
    path.write_text(presets.dumps(p))
    q = presets.load(str(path), styles=STYLES)
    assert q == p
