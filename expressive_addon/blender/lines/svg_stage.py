"""SVG files of a frame's line layers, beside the PNG layers (issue 22).

For one frame's :class:`core.line_layers.FrameInputs` and the
:class:`lines_stage.LinesSettings`, every enabled layer is traced
(:func:`core.trace.trace_layer`, from the same profiles the raster layer is
drawn from) and written as

``lines_<layer>.<frame>.svg``   each layer alone (the PNG layer's stem), and
``<composite>.svg``             all layers, one group each, first at the
                                bottom (``lines.<frame>.svg``, or the
                                composite's own name, e.g. ``frame_0001.svg``
                                for the ``render`` command)

in the folder of the composite PNG. With the *Paper* background the
all-layers file has the paper colour under the lines; otherwise it is
transparent (the render is not embedded). Files that exist are kept unless
``overwrite``: a kept file is reported, not replaced. Used by the Render
Lines operator, the ``render`` and ``lines`` commands (``--svg``); no bpy.

Cost: the callers that draw the raster layers first (Render Lines, the
``render`` and ``lines`` commands) set ``FrameInputs.keep_profiles``, so
the tracing reads the profiles the raster layer was drawn from instead of
computing them again; the tracing itself is 0.02-0.15 s per layer at
1920x1080 (``benchmarks/vector.py``).
"""

import os

from ...core import svg as core_svg
from ...core import trace as core_trace
from . import lines_stage

__all__ = ["trace_frame", "svg_paths", "write_svgs", "STYLES"]

STYLES = core_svg.STYLES


def trace_frame(inputs, settings, progress=None):
    """``[LayerStrokes]`` of the enabled layers of ``settings`` on one frame.
    ``progress(i, n, name)`` before each layer (may raise to stop)."""
    todo = settings.enabled
    out = []
    for i, spec in enumerate(todo):
        if progress is not None:
            progress(i, len(todo), spec.name)
        out.append(core_trace.trace_layer(spec, inputs))
    return out


def svg_paths(folder, frame, settings):
    """``(all-layers path, [per-layer paths])`` of a frame, beside its PNGs."""
    comp = lines_stage.composite_path(folder, frame, settings)
    where = os.path.dirname(comp)
    stems = lines_stage.layer_file_names(settings.enabled)
    return (os.path.splitext(comp)[0] + ".svg",
            [lines_stage.frame_file(where, frame, stem, ".svg") for stem in stems])


def write_svgs(folder, frame, layers, settings, *, style="stroke", overwrite=False):
    """Write a frame's SVGs from its traced ``layers``. Returns ``(written,
    kept)``: the paths written and the existing ones left alone."""
    if style not in STYLES:
        raise ValueError("SVG style must be one of %s; got %r" % (", ".join(STYLES), style))
    first, per_layer = svg_paths(folder, frame, settings)
    if not layers:
        size = None
    else:
        size = layers[0].size
    written, kept = [], []

    def put(path, text):
        try:
            core_svg.write(path, text, overwrite=overwrite)
            written.append(path)
        except FileExistsError:
            kept.append(path)

    if size is None:
        return written, kept
    title = "frame %d" % int(frame)
    for path, layer in zip(per_layer, layers):
        put(path, core_svg.document([layer], size, style=style,
                                    title="%s, layer %s" % (title, layer.name)))
    paper = settings.paper_color if settings.background == "PAPER" else None
    put(first, core_svg.document(layers, size, style=style, paper=paper, title=title))
    return written, kept
