"""Presets: a whole look (descriptor settings, a shading style and line layers) as JSON.

A preset file is plain JSON, read with :func:`json.loads` and checked field
by field; nothing in it is ever evaluated. Every error names the file and the
field, e.g. ``"Comic ink.json: settings.iterations must be an integer in
[0, 500]; got 2.5"``. Format::

    {
      "format": "expressive-preset-1",
      "name": "Comic ink",
      "description": "...",
      "settings": {"foreshortening": 0.4, "iterations": 10, ...},   # SETTINGS
      "style": "XTOON" | null,           # applied to the selected meshes
      "style_inputs": {"Curvature Scale": 10.0, ...},              # numbers only
      "lines": [ {LayerSpec fields}, ... ]                          # bottom to top
    }

Pure Python (no bpy): the Blender layer (:mod:`blender.presets`) applies it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

from .line_layers import BACKGROUNDS, LayerSpec

__all__ = ["FORMAT", "SETTINGS", "Preset", "parse", "load", "dumps"]

FORMAT = "expressive-preset-1"

#: Scene settings a preset may set: name -> (kind, details).
SETTINGS = {
    "foreshortening": ("float", 0.0, 1.0),
    "iterations": ("int", 0, 500),
    "descriptor_scale": ("float", 0.0, 0.1),
    "units": ("enum", ("PIXEL", "WORLD")),
    "descriptor_type": ("enum", ("VIEW", "HYBRID")),
    "importance_mode": ("enum", ("NONE", "DEPTH", "IMAGE")),
    "focus_distance": ("float", 0.0, 1e6),
    "focus_falloff": ("float", 0.001, 1e6),
    "lines_background": ("enum", BACKGROUNDS),
    "paper_color": ("color",),
    "lines_write_layers": ("bool",),
}

_TOP = {"format", "name", "description", "settings", "style", "style_inputs", "lines"}


@dataclass
class Preset:
    name: str
    description: str = ""
    settings: dict = field(default_factory=dict)
    style: str | None = None
    style_inputs: dict = field(default_factory=dict)
    lines: list = field(default_factory=list)

    def to_dict(self):
        return {"format": FORMAT, "name": self.name, "description": self.description,
                "settings": dict(self.settings), "style": self.style,
                "style_inputs": dict(self.style_inputs),
                "lines": [l.to_dict() for l in self.lines]}


def _number(v, kind):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    if not math.isfinite(v):
        return None
    if kind == "int":
        return int(v) if float(v) == int(v) else None
    return float(v)


def _check_setting(key, v, where):
    spec = SETTINGS[key]
    kind = spec[0]
    if kind in ("float", "int"):
        lo, hi = spec[1], spec[2]
        x = _number(v, kind)
        if x is None or not (lo <= x <= hi):
            what = "an integer" if kind == "int" else "a number"
            raise ValueError(f"{where}.{key} must be {what} in [{lo:g}, {hi:g}]; got {v!r}")
        return x
    if kind == "enum":
        if v not in spec[1]:
            raise ValueError(f"{where}.{key} must be one of {', '.join(spec[1])}; got {v!r}")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"{where}.{key} must be true or false; got {v!r}")
        return v
    # colour
    if (not isinstance(v, list) or len(v) != 3
            or any(_number(c, "float") is None or not 0 <= c <= 1 for c in v)):
        raise ValueError(f"{where}.{key} must be three numbers in [0, 1]; got {v!r}")
    return tuple(float(c) for c in v)


def parse(data, *, styles=None, where="preset"):
    """A validated :class:`Preset` from decoded JSON ``data``. ``styles``: the
    known style ids (None: not checked)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a JSON object; got {type(data).__name__}")
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}; known: "
                         f"{', '.join(sorted(_TOP))}")
    if data.get("format", FORMAT) != FORMAT:
        raise ValueError(f"{where}.format must be {FORMAT!r}; got {data.get('format')!r}")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"{where}.name must be a non-empty string; got {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ValueError(f"{where}.description must be a string; got {desc!r}")
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ValueError(f"{where}.settings must be an object; got {settings!r}")
    bad = sorted(set(settings) - set(SETTINGS))
    if bad:
        raise ValueError(f"{where}.settings: unknown field(s) {', '.join(bad)}; known: "
                         f"{', '.join(sorted(SETTINGS))}")
    checked = {k: _check_setting(k, v, where + ".settings") for k, v in settings.items()}
    style = data.get("style")
    if style is not None and (not isinstance(style, str)
                              or (styles is not None and style not in styles)):
        known = ", ".join(sorted(styles)) if styles is not None else "a style id"
        raise ValueError(f"{where}.style must be null or one of {known}; got {style!r}")
    inputs = data.get("style_inputs", {})
    if not isinstance(inputs, dict):
        raise ValueError(f"{where}.style_inputs must be an object; got {inputs!r}")
    for k, v in inputs.items():
        if _number(v, "float") is None:
            raise ValueError(f"{where}.style_inputs[{k!r}] must be a finite number; got {v!r}")
    lines = data.get("lines", [])
    if not isinstance(lines, list):
        raise ValueError(f"{where}.lines must be a list of line layers; got {lines!r}")
    specs = [LayerSpec.from_dict(l, where=f"{where}.lines[{i}]") for i, l in enumerate(lines)]
    return Preset(name=name.strip(), description=desc, settings=checked, style=style,
                  style_inputs={k: float(v) for k, v in inputs.items()}, lines=specs)


def load(path, *, styles=None):
    """Read and validate the preset file ``path`` (JSON)."""
    where = os.path.basename(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ValueError(f"cannot read preset {path!r}: {exc}") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"{where} is not valid JSON: {exc}") from None
    return parse(data, styles=styles, where=where)


def dumps(preset):
    return json.dumps(preset.to_dict(), indent=2, sort_keys=False) + "\n"
