"""Lines as vectors (issue 22): figures, not timed tests.

On the scan demo and the relief demo (``demo_blend/build_demos.py``) at
1920x1080, per line layer, in one run:

- paths, vertices and mean path length of the tracing (core.trace);
- the raster layer's connected components (alpha > 0.5, 8-connected), and
  the ratio paths / components, also counting only the paths at least the
  layer's min_length long (the length the raster's own hysteresis keeps a
  line for; shorter paths are blots and stubs on a longer line's component),
  and against a lower bound on the paths any tracing needs
  (core.trace.raster_min_paths: per component max(1, ceil(ends / 2)) of its
  skeleton, so a T or a crossing counts 2);
- tracing time (from the layer's profiles: the tracer's own cost), beside
  the time of the profiles and of the raster layer in the same run;
- the IoU between the SVG rasterised by headless Chromium and the raster
  layer (alpha > 0.5 both), and ("IoU s1") the same with
  ``TraceSettings(spread=1)``: each stroke's half-width grown by the RMS
  scatter of its skeleton points across the smoothed line, as the raster
  layer's brushes on every skeleton point widen the line it draws.

Goals (issue 22): tracing <= 0.2 s per layer; paths <= 1.2 x components;
IoU >= 0.85 on ink layers. Run from the repository root with a bpy Python:

    .venvs/bpy-5.2/bin/python benchmarks/vector.py [--size 1920x1080] [--samples 2]
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import bpy  # noqa: E402

from demo_blend import build_demos as bd  # noqa: E402
from expressive_addon.blender.lines import lines_stage  # noqa: E402
from expressive_addon.blender.passes_io import passes  # noqa: E402
from expressive_addon.core import line_layers, svg, trace  # noqa: E402
from expressive_addon.core.line_layers import LayerSpec  # noqa: E402
from svg_raster import find_chromium, iou, rasterise, read_png_oiio  # noqa: E402

LAYERS = [
    LayerSpec(name="Contours", kind="contour", mode="ink", size=3.0),
    LayerSpec(name="Ridges", kind="ridge", mode="ink", size=2.0),
    LayerSpec(name="Valleys", kind="valley", mode="pencil", size=2.0),
]


def scene_of(name):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = name
    getattr(bd, "build_" + name)(scene)
    return scene


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--samples", type=int, default=2)
    ap.add_argument("--scenes", default="scan,relief")
    args = ap.parse_args(argv)
    W, H = (int(v) for v in args.size.lower().split("x"))
    chromium = find_chromium()
    print("vector lines benchmark: %dx%d, Cycles %d samples; Chromium: %s"
          % (W, H, args.samples, chromium or "not found (no IoU)"))
    print("%-7s %-9s %6s %8s %9s %6s %6s %8s %8s %8s %6s %7s %7s %7s %6s" % (
        "scene", "layer", "paths", "vertices", "mean len", "comps", "bound", "trace s", "prof s",
        "raster s", "IoU", "p/comp", "long/c", "p/bnd", "IoU s1"))
    tmp = tempfile.mkdtemp(prefix="vector_bench_")
    for name in args.scenes.split(","):
        scene = scene_of(name)
        frame = scene.frame_start
        t0 = time.perf_counter()
        p = passes.render_passes(scene, frame, engine='CYCLES', samples=args.samples,
                                 resolution=(W, H), resolution_percentage=100)
        t_render = time.perf_counter() - t0
        settings = lines_stage.LinesSettings(LAYERS, background="PAPER")
        inp = lines_stage.frame_inputs(p, settings)
        inp.get_descriptor()
        print("  (%s: render %.1f s, %d x %d)" % (name, t_render, p.depth.shape[1], p.depth.shape[0]))
        for spec in LAYERS:
            t0 = time.perf_counter()
            rgba = line_layers.render_layer(spec, inp)
            t_raster = time.perf_counter() - t0
            t0 = time.perf_counter()
            prof = line_layers.profiles_of(spec, inp)
            t_prof = time.perf_counter() - t0
            t0 = time.perf_counter()
            layer = trace.trace_layer(spec, inp, profiles=prof)
            t_trace = time.perf_counter() - t0
            comps = trace.raster_components(rgba[..., 3])
            n = len(layer.strokes)
            verts = layer.vertex_count
            mean_len = np.mean([s.length for s in layer.strokes]) if n else 0.0
            score = score_s = float("nan")
            if chromium:
                def svg_iou(lay):
                    path = os.path.join(tmp, "%s_%s.svg" % (name, spec.name))
                    svg.write(path, svg.document([lay], (W, H)), overwrite=True)
                    img = rasterise(path, W, H, reader=read_png_oiio)
                    return iou((1 - img.mean(axis=2)) > 0.5, rgba[..., 3] > 0.5)
                score = svg_iou(layer)
                score_s = svg_iou(trace.trace_layer(spec, inp, profiles=prof,
                                                    settings=trace.TraceSettings(spread=1.0)))
            long_ = sum(s.length >= spec.min_length for s in layer.strokes)
            bound, _ = trace.raster_min_paths(rgba[..., 3])
            print("%-7s %-9s %6d %8d %9.1f %6d %6d %8.3f %8.3f %8.3f %6.3f %7.2f %7.2f %7.2f %6.3f%s"
                  % (name, spec.name, n, verts, mean_len, comps, bound, t_trace, t_prof, t_raster,
                     score, n / max(comps, 1), long_ / max(comps, 1), n / max(bound, 1), score_s,
                     "" if spec.mode == "ink" else " (pencil)"))
    print("goals: trace <= 0.2 s per layer; paths <= 1.2 x components; IoU >= 0.85 on ink layers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
