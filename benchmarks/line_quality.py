"""Line quality on a scan-like mesh, ours beside Freestyle on the same frames (issue 13).

Run (from the repository root, with a bpy-module Python)::

    python benchmarks/line_quality.py [--quick] [--sizes 960x720,1920x1080] [--frames 3]
                                      [--samples 4] [--photos DIR] [--no-photos] [--verbose]
                                      [--compositor]

A benchmark that prints measures and goals, not a test (nothing is asserted).

Scene: the ``scan`` demo (``demo_blend/build_demos.py``): a scan-like rock of
55 488 smooth-shaded triangles with fine fractal displacement, no ground (its
silhouette meets a background of infinite depth), turning 4 degrees a frame.
Each frame of the turntable (1..``--frames``) is rendered once per size
(``--sizes``, default 960x720 and 1920x1080; ``--quick``: 960x720 only) with
Cycles on the CPU (``--samples``, default 4; no denoising), giving in the
same render: Combined, Normal, Depth, Cryptomatte, Vector (motion blur off)
and Freestyle's default line set (silhouettes, borders, creases; 3-pixel
lines) as its own render pass (``render_gallery.render_with_freestyle``).

Ours: every shipped preset with line layers goes through the product's own
code path: ``presets.apply`` on the scene, ``lines_stage.LinesSettings.from_scene``,
``lines_stage.frame_inputs`` (with the object matrices of the frame, for
noise fixed on the rock) and ``lines_stage.draw``, which runs
``core.line_layers.render_layers``. Each layer's alpha is measured alone;
Freestyle's pass alpha the same way (``core/line_metrics.py``):

* ink%: the share of the frame's pixels that are line pixels (alpha > 0.5)
  on frame 1 (0: the layer draws nothing that the measures below can see);
* frag: fragments, components of line pixels (alpha > 0.5, 8-connected)
  under 12 pixels, on frame 1;
* AA: anti-aliasing share, the share of the line's edge pixels with
  0.1 < alpha < 0.9 (``line_metrics.edge_pixels``), on frame 1;
* cover: silhouette coverage, the share of the rock's outline pixels (depth
  steps over 2 % or background next to it) within 2 px of a line pixel, on
  frame 1 (contour layers and Freestyle);
* flicker: the mean over consecutive frames of the residual between frame t's
  line alpha warped onto t+1 by t+1's Vector pass and frame t+1's
  (``line_metrics.flicker``; 0: lines follow the surface, about 1: unrelated).

* double: doubled silhouettes, the share of the outline pixels whose
  cross-section along the depth gradient (within 4 px) crosses two separate
  lines (``line_metrics.double_lines``; goal <= 2 %, issue 19), contour
  layers and Freestyle;
* IoU: with ``--compositor``, the compositor layer's line pixels against the
  Python stage's layer of the same preset and frame, both dilated by 1 px
  (goal >= 0.85, issue 19).

The compositor path (``--compositor``, issue 19): every preset with lines is
set up with Set Up Expressive Compositing on the same scene, and each frame
is Blender's own render (the same render settings as the Freestyle render,
so the same passes), with each line node's premultiplied layer output's
alpha routed to the frame (three layers a render): what F12 and a farm
worker draw. Its rows are labelled "comp", the Python stage's "py".

Goals (issue 13): fragments <= Freestyle's + 2 on contours and <= 5 per layer
for creases (surface_edge), ridges and valleys; AA share >= Freestyle's;
silhouette coverage >= 95 % on contours; flicker ours vs Freestyle's
(reported as a ratio, goal <= 1). The luminance_edge layer of a preset has no
fragments goal on renders (shown for reference).

Photographs: the ``lines`` command (``python -m expressive_addon lines
--beauty PHOTO --output DIR``, run in this process through ``cli.main``)
with its default settings, which give one luminance_edge layer; its layer
image's fragments per 100 000 pixels (goal <= 5). The repository has no
photographs and the machine no internet: with scikit-image importable, its
bundled samples are used (``skimage.data.chelsea``, ``coffee``,
``astronaut``); ``--photos DIR`` takes every PNG / JPEG / TIFF there
instead; otherwise the case is reported as skipped. scikit-image is not a
requirement of the product or the tests; for the runs reported in issue 13
it was installed into the benchmark's own environment only
(``.venvs/bpy-5.2/bin/python -m pip install scikit-image``, 0.26.0).

On the 2-core machines the quick run takes about a minute, the default one
(both sizes, 3 frames) a few minutes.
"""

import argparse
import glob
import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HERE = os.path.dirname(os.path.abspath(__file__))
for p in (ROOT, HERE):
    if p not in sys.path:
        sys.path.insert(0, p)

import numpy as np  # noqa: E402

import bpy  # noqa: E402

import _machine  # noqa: E402
from _machine import log, cpu_model, load_average  # noqa: E402
from demo_blend import build_demos as bd  # noqa: E402
from demo_blend import render_gallery as rg  # noqa: E402
from expressive_addon.core import line_metrics as lm  # noqa: E402

VERBOSE = False

#: Kinds with the "<= 5 fragments per layer" goal.
FEW_FRAGMENT_KINDS = ("surface_edge", "ridge", "valley")
MAX_FRAGMENTS = 5
CONTOUR_SLACK = 2
MIN_COVERAGE = 0.95
PHOTO_MAX_PER_100K = 5.0


def quiet():
    return _machine.quiet_stdout(not VERBOSE)


# --------------------------------------------------------------------------
# renders and our layers


def build_scan():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "scan"
    rock = bd.build_scan(scene)
    rock.data.calc_loop_triangles()
    return scene, len(rock.data.loop_triangles)


def render_frames(scene, size, frames, samples, folder):
    """Per frame: (passes, vector, Freestyle alpha, render seconds)."""
    out = {}
    for f in frames:
        t0 = time.perf_counter()
        with quiet():
            p, vec, fs = rg.render_with_freestyle(scene, f, folder, resolution=size, percentage=100,
                                                  samples=samples)
        out[f] = (p, vec, fs[..., 3].copy(), time.perf_counter() - t0)
    return out


def our_layers(scene, shots):
    """{preset name: [(spec, {frame: alpha})]} for every shipped preset with lines,
    and the seconds each preset's layers took per frame (median)."""
    from expressive_addon.blender.lines import lines_stage
    from expressive_addon.blender.pipeline import presets
    result, seconds = {}, {}
    for name, path in sorted(presets.shipped().items()):
        per_frame, times = {}, []
        specs = None
        for f, (p, _vec, _fs, _t) in shots.items():
            scene.frame_set(f)
            matrices = lines_stage.object_matrices(scene, p.object_names)
            t0 = time.perf_counter()
            _pre, _settings, layers = rg.preset_line_layers(
                scene, path, lambda st: lines_stage.frame_inputs(p, st, matrices=matrices))
            times.append(time.perf_counter() - t0)
            if not layers:
                break
            specs = [s for s, _ in layers]
            per_frame[f] = [np.asarray(rgba[..., 3], np.float32).copy() for _, rgba in layers]
        if not specs:
            continue
        result[name] = [(spec, {f: per_frame[f][i] for f in per_frame})
                        for i, spec in enumerate(specs)]
        seconds[name] = float(np.median(times))
    return result, seconds


def compositor_layers(scene, size, frames, samples, folder):
    """{preset name: [(spec, {frame: alpha})]} through the compositor path
    (see the module doc), and the seconds each preset's render took per frame."""
    from expressive_addon.blender import compat
    from expressive_addon.blender.compositor import setup
    from expressive_addon.blender.lines import lines_stage
    from expressive_addon.blender.passes_io import exr
    from expressive_addon.blender.pipeline import presets
    r = scene.render
    saved = (r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage, r.use_motion_blur,
             r.use_compositing, r.filepath, r.image_settings.file_format,
             r.image_settings.color_depth, scene.view_settings.view_transform, r.compositor_device,
             scene.cycles.samples, scene.cycles.use_adaptive_sampling, scene.cycles.use_denoising,
             scene.cycles.device, scene.frame_current)
    r.engine = compat.CYCLES
    r.resolution_x, r.resolution_y = int(size[0]), int(size[1])
    r.resolution_percentage = 100
    r.use_motion_blur = False
    r.use_compositing = True
    r.image_settings.file_format = 'OPEN_EXR'
    r.image_settings.color_depth = '32'
    scene.view_settings.view_transform = 'Standard'
    r.compositor_device = 'CPU'
    scene.cycles.samples = int(samples)
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.device = 'CPU'
    result, seconds = {}, {}
    try:
        for name, path in sorted(presets.shipped().items()):
            presets.apply(scene, presets.load(path), [])
            specs = lines_stage.LinesSettings.from_scene(scene).specs
            if not [sp for sp in specs if sp.enabled]:
                continue
            res = setup.setup(scene)
            tree = res["tree"]
            out = setup._output(tree)
            feed = out.inputs[0].links[0].from_socket if out.inputs[0].links else None
            nodes = sorted(res["lines"], key=lambda n: n["expressive_layer"])
            extra = []
            per_frame, times = {}, []
            for f in frames:
                scene.frame_set(f)
                planes = []
                t0 = time.perf_counter()
                for k in range(0, len(nodes), 3):
                    comb = tree.nodes.new('CompositorNodeCombineColor')
                    extra.append(comb)
                    for i, node in enumerate(nodes[k:k + 3]):
                        sep = tree.nodes.new('CompositorNodeSeparateColor')
                        extra.append(sep)
                        tree.links.new(node.outputs["Layer"], sep.inputs[0])
                        tree.links.new(sep.outputs[3], comb.inputs[i])
                    tree.links.new(comb.outputs[0], out.inputs[0])
                    r.filepath = os.path.join(folder, "comp_%s_%d_%d.exr" % (len(result), f, k))
                    with quiet():
                        bpy.ops.render.render(write_still=True)
                    ch, _ = exr.read_channels(r.filepath)
                    by = {key.rpartition(".")[2]: v for key, v in ch.items()}
                    planes += [np.asarray(by[c], np.float32) for c in "RGB"[:len(nodes[k:k + 3])]]
                times.append(time.perf_counter() - t0)
                per_frame[f] = planes
            for node in extra:
                tree.nodes.remove(node)
            if feed is not None:
                tree.links.new(feed, out.inputs[0])
            setup.remove(scene)
            enabled = [sp for sp in specs if sp.enabled]
            result[name] = [(spec, {f: per_frame[f][i] for f in per_frame})
                            for i, spec in enumerate(enabled)]
            seconds[name] = float(np.median(times))
    finally:
        if setup.is_set_up(scene):
            setup.remove(scene)
        (r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage, r.use_motion_blur,
         r.use_compositing, r.filepath, r.image_settings.file_format, r.image_settings.color_depth,
         scene.view_settings.view_transform, r.compositor_device, scene.cycles.samples,
         scene.cycles.use_adaptive_sampling, scene.cycles.use_denoising, scene.cycles.device,
         frame) = saved
        scene.frame_set(frame)
    return result, seconds


# --------------------------------------------------------------------------
# measures


def measure(alphas, shots):
    """Measures of one line sequence {frame: alpha} on the frames' passes."""
    frames = sorted(alphas)
    a1 = alphas[frames[0]]
    p1 = shots[frames[0]][0]
    fr = lm.fragments(a1)
    m = {"frag": fr.count, "components": fr.components, "aa": lm.aa_share(a1),
         "cover": lm.silhouette_coverage(a1, p1.depth, coverage=p1.coverage),
         "double": lm.double_lines(a1, p1.depth),
         "ink": float((a1 > 0.5).mean())}
    if len(frames) > 1:
        try:
            m["flicker"] = lm.flicker([alphas[f] for f in frames], [shots[f][1] for f in frames])
        except ValueError:          # an empty layer
            m["flicker"] = float("nan")
    else:
        m["flicker"] = float("nan")
    return m


def _f(x, fmt="%.3f"):
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else fmt % x


def _ok(flag):
    return "-" if flag is None else ("yes" if flag else "NO")


MAX_DOUBLE = 0.02
MIN_IOU = 0.85
GOALS = ("fragments", "AA share", "coverage", "flicker", "single line", "IoU")


def _iou(a, b):
    da, db = lm.dilate(a > lm.LINE_THRESHOLD, 1), lm.dilate(b > lm.LINE_THRESHOLD, 1)
    union = int((da | db).sum())
    return float((da & db).sum() / union) if union else float("nan")


def report(size, shots, ours, fs_m, seconds, comp=None, comp_seconds=None):
    w, h = size
    log()
    log("%dx%d, frames %s; Freestyle: %d fragments, AA %s, cover %s, double %s, flicker %s, "
        "ink %.2f %%" % (w, h, ",".join(str(f) for f in sorted(shots)), fs_m["frag"],
                         _f(fs_m["aa"]), _f(fs_m["cover"]), _f(fs_m["double"]),
                         _f(fs_m["flicker"]), 100 * fs_m["ink"]))
    head = ("%-23s %-9s %-14s %-4s %6s | %4s %3s | %4s %4s | %5s %5s | %6s | %6s %6s %5s | %5s | %s"
            % ("preset", "layer", "kind", "path", "ink%", "frag", "FS", "AA", "FS", "cover", "FS",
               "double", "flickr", "FS", "ratio", "IoU", "goals: frag AA cover flicker single IoU"))
    log(head)
    log("-" * len(head))
    verdicts = []
    for name, layers in ours.items():
        rows = [("py", layers)]
        if comp is not None and name in comp:
            rows.append(("comp", comp[name]))
        py_alpha = {spec.name: alphas for spec, alphas in layers}
        for i in range(len(layers)):
            for path, lay in rows:
                if i >= len(lay):
                    continue
                spec, alphas = lay[i]
                m = measure(alphas, shots)
                contour = spec.kind == "contour"
                if contour:
                    g_frag = m["frag"] <= fs_m["frag"] + CONTOUR_SLACK
                elif spec.kind in FEW_FRAGMENT_KINDS:
                    g_frag = m["frag"] <= MAX_FRAGMENTS
                else:
                    g_frag = None
                g_aa = None if np.isnan(m["aa"]) or np.isnan(fs_m["aa"]) else m["aa"] >= fs_m["aa"]
                g_cov = (m["cover"] >= MIN_COVERAGE) if contour else None
                ratio = (m["flicker"] / fs_m["flicker"]
                         if not np.isnan(m["flicker"]) and fs_m["flicker"] > 0 else float("nan"))
                g_fl = None if np.isnan(ratio) else ratio <= 1.0
                g_dbl = (m["double"] <= MAX_DOUBLE) if contour and not np.isnan(m["double"]) else None
                iou = float("nan")
                if path == "comp" and spec.name in py_alpha:
                    f1 = sorted(alphas)[0]
                    iou = _iou(alphas[f1], py_alpha[spec.name][f1])
                g_iou = None if np.isnan(iou) else iou >= MIN_IOU
                verdicts.append((name, "%s %s" % (spec.name, path), g_frag, g_aa, g_cov, g_fl,
                                 g_dbl, g_iou))
                log("%-23s %-9s %-14s %-4s %6.2f | %4d %3d | %4s %4s | %5s %5s | %6s | %6s %6s %5s "
                    "| %5s | %s %s %s %s %s %s"
                    % (name[:23], spec.name[:9], spec.kind, path, 100 * m["ink"], m["frag"],
                       fs_m["frag"], _f(m["aa"], "%.2f"), _f(fs_m["aa"], "%.2f"),
                       _f(m["cover"] if contour else None, "%.3f"), _f(fs_m["cover"], "%.3f"),
                       _f(m["double"] if contour else None, "%.4f"),
                       _f(m["flicker"]), _f(fs_m["flicker"]), _f(ratio, "%.2f"), _f(iou, "%.3f"),
                       _ok(g_frag), _ok(g_aa), _ok(g_cov), _ok(g_fl), _ok(g_dbl), _ok(g_iou)))
    render_s = np.median([t for *_x, t in shots.values()])
    log("render (Cycles + Freestyle pass) %.1f s per frame; Python stage layers per preset and "
        "frame: %s" % (render_s, ", ".join("%s %.2f s" % (n, t) for n, t in seconds.items())))
    if comp_seconds:
        log("compositor path: Blender's render (Cycles and the compositor) per preset and frame, "
            "one render per 3 layers: %s"
            % ", ".join("%s %.1f s" % (n, t) for n, t in comp_seconds.items()))
    return verdicts


# --------------------------------------------------------------------------
# photographs through the lines command


def sample_photos(folder):
    """[(name, path)] of the photographs to use, written into ``folder`` from
    scikit-image's bundled samples; [] when scikit-image is not importable."""
    try:
        from skimage import data
    except ImportError:
        return []
    from expressive_addon.blender.passes_io import images
    out = []
    for name in ("chelsea", "coffee", "astronaut"):
        img = np.asarray(getattr(data, name)(), np.float32) / 255.0
        path = os.path.join(folder, name + ".png")
        images.write_png(path, img[..., :3])
        out.append((name, path))
    return out


def read_alpha(path):
    from expressive_addon.blender import compat
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(path)
    a = np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
    return a[..., 3] if a.ndim == 3 and a.shape[2] == 4 else a[..., -1]


def photographs(photos, folder):
    """Fragments per 100k pixels of the lines command's default layer on each photo."""
    from expressive_addon import cli
    rows = []
    for name, path in photos:
        out = os.path.join(folder, "lines_" + name)
        t0 = time.perf_counter()
        with quiet():
            code = cli.main(["lines", "--beauty", path, "--output", out, "--overwrite"])
        dt = time.perf_counter() - t0
        layer = sorted(glob.glob(os.path.join(out, "lines_*.png")))
        if code != 0 or not layer:
            rows.append((name, None, None, None, None, dt, "the lines command exited %d" % code))
            continue
        a = read_alpha(layer[0])
        fr = lm.fragments(a)
        rows.append((name, a.shape, fr.count, fr.per_100k, lm.aa_share(a), dt,
                     os.path.basename(layer[0])))
    return rows


# --------------------------------------------------------------------------


def main(argv=None):
    global VERBOSE
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="960x720 only")
    ap.add_argument("--sizes", default=None, help="frame sizes, e.g. 960x720,1920x1080")
    ap.add_argument("--frames", type=int, default=3,
                    help="turntable frames 1..N rendered per size (flicker needs 2; default 3)")
    ap.add_argument("--samples", type=int, default=4, help="Cycles samples (default 4)")
    ap.add_argument("--photos", default=None, metavar="DIR",
                    help="photographs for the lines command (default: scikit-image's samples)")
    ap.add_argument("--no-photos", action="store_true", help="skip the photographs case")
    ap.add_argument("--verbose", action="store_true", help="show Blender's render log")
    ap.add_argument("--compositor", action="store_true",
                    help="also the compositor path: each preset set up and rendered by Blender "
                         "(Blender 5.x; slow: one render per 3 layers, preset and frame)")
    args = ap.parse_args(argv)
    VERBOSE = args.verbose
    sizes = _machine.parse_sizes(args.sizes or ("960x720" if args.quick else "960x720,1920x1080"))
    frames = list(range(1, max(1, args.frames) + 1))
    if not bpy.app.build_options.freestyle:
        sys.exit("this bpy module is built without Freestyle: nothing to compare against")

    import expressive_addon
    t_start = time.perf_counter()
    log("Blender %s, numpy %s, python %s, %s, %d CPUs; load average %s"
        % (bpy.app.version_string, np.__version__, sys.version.split()[0], cpu_model(),
           os.cpu_count(), load_average()))
    tmp = tempfile.mkdtemp(prefix="line_quality_")
    summary = []
    try:
        with quiet():
            scene, tris = build_scan()
            if not expressive_addon._registered:
                expressive_addon.register()
        log("scene: scan, %d triangles; Cycles CPU %d samples; frames %s (turntable, %g degrees "
            "a frame)" % (tris, args.samples, frames, bd.SCAN_DEGREES_PER_FRAME))
        for size in sizes:
            shots = render_frames(scene, size, frames, args.samples, tmp)
            fs_alpha = {f: s[2] for f, s in shots.items()}
            if max(a.max() for a in fs_alpha.values()) <= 0.5:
                log("warning: Freestyle drew no lines at %dx%d" % size)
            fs_m = measure(fs_alpha, shots)
            ours, seconds = our_layers(scene, shots)
            comp = comp_s = None
            if args.compositor:
                from expressive_addon.blender.compositor import groups
                if groups.lines_supported():
                    comp, comp_s = compositor_layers(scene, size, frames, args.samples, tmp)
                else:
                    log("compositor path: skipped (Blender %s: compositor lines need 5.x)"
                        % bpy.app.version_string)
            summary += [(size,) + v for v in report(size, shots, ours, fs_m, seconds, comp, comp_s)]
            log("(%.0f s so far)" % (time.perf_counter() - t_start))
            del shots

        log()
        if args.no_photos:
            log("photographs: skipped (--no-photos)")
        else:
            if args.photos:
                photos = [(os.path.splitext(os.path.basename(p))[0], p)
                          for p in sorted(glob.glob(os.path.join(args.photos, "*")))
                          if p.lower().endswith((".png", ".jpg", ".jpeg", ".tif", ".tiff"))]
                source = args.photos
            else:
                photos = sample_photos(tmp)
                source = "scikit-image's samples" if photos else None
            if not photos:
                log("photographs: skipped (no --photos DIR given and scikit-image is not importable)")
            else:
                log("photographs (%s): the lines command, default settings (one luminance_edge "
                    "layer); goal <= %g fragments per 100k pixels" % (source, PHOTO_MAX_PER_100K))
                log("%-12s %10s %6s %9s %5s %7s | %s" % ("photo", "size", "frag", "per 100k",
                                                          "AA", "time", "goal"))
                for name, shape, n, per, aa, dt, note in photographs(photos, tmp):
                    if shape is None:
                        log("%-12s %s" % (name, note))
                        continue
                    ok = per <= PHOTO_MAX_PER_100K
                    summary.append(("photo", name, "Edges", ok, None, None, None))
                    log("%-12s %10s %6d %9.2f %5s %6.2fs | %s"
                        % (name, "%dx%d" % (shape[1], shape[0]), n, per, _f(aa, "%.2f"), dt,
                           _ok(ok)))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    log()
    checks = [v for row in summary for v in row[3:] if v is not None]
    log("goals met: %d of %d checks (%.0f s in all)"
        % (sum(checks), len(checks), time.perf_counter() - t_start))
    missed = [row for row in summary if any(v is False for v in row[3:])]
    for row in missed:
        what = [k for k, v in zip(GOALS, row[3:]) if v is False]
        size = "%dx%d" % row[0] if isinstance(row[0], tuple) else row[0]
        log("  missed at %s: %s / %s: %s" % (size, row[1], row[2], ", ".join(what)))


if __name__ == "__main__":
    main()
