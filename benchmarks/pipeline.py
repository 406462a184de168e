"""Wall time per frame of the full pipeline beside a plain render of the frame; peak memory at 4K.

Run (a bpy-module Python, from the repository root)::

    python benchmarks/pipeline.py [--quick] [--resolution 1920x1080] [--samples 16]
                                  [--engine CYCLES|EEVEE] [--frame 1] [--repeats 2]
                                  [--style RADIANCE_SCALING] [--share-descriptor]
                                  [--no-layer-images] [--no-prepass]
                                  [--mem-resolution 3840x2160] [--render-4k] [--no-memory]
                                  [--keep DIR] [--verbose]

``--quick`` (640x360, 4 samples, 1 pair, memory at 1280x720) is for checking
the script; the default run takes about 5-9 minutes on 2 shared CPUs.

A benchmark, not a test: it asserts nothing, it prints tables.

Scene: the turntable demo, built with ``demo_blend/build_demos.py`` into a
temporary folder and opened from ``turntable.blend``; frame ``--frame`` at
``--resolution`` (100 %), ``--engine`` with ``--samples`` samples (Cycles:
adaptive sampling off, device and denoiser as built; printed).

Plain: the unstyled frame as a user renders it, ``bpy.ops.render.render
(write_still=True)`` to a PNG (scene sync, BVH, sampling, denoiser, PNG).

Pipeline, one frame, with the ``--style`` shading style on every mesh
(``materials.apply_style``, the gallery's curvature gain) and the gallery's
two turntable line layers (``render_gallery.LINE_STYLES['turntable']``:
ridges in pencil, contours in ink, over the render):

1. passes: ``passes.render_passes`` -- ONE render of a temporary copy of the
   scene (beauty + normal + depth + Cryptomatte, multilayer EXR read back).
   This IS the frame's final render: its beauty is what the lines are drawn
   over; there is no second render per frame;
2. descriptor: ``descriptor_frames.compute`` (NumPy);
3. store images: ``descriptor_frames.store_images`` -- the Blender images the
   styled materials read (material update);
4. lines: ``lines_stage.frame_inputs`` (display colours, anchor), then
   ``lines_stage.draw``, timed per layer and for the composite (by wrapping
   ``line_layers.render_layer`` and ``line_layers.compose`` for the run);
5. write: ``lines_stage.write_frame`` (composite PNG + one PNG per layer
   unless ``--no-layer-images``).

By default the lines get their descriptor as the add-on does
(``frame_inputs`` gives a callable that computes it again for the ridge
layer: shown as "of which descriptor"); ``--share-descriptor`` hands them the
one of stage 2 instead.

The styled materials read the descriptor in screen space, so a styled frame's
render needs its descriptor *before* the render. In an animation the add-on
gets it from the per-frame refresh (``frame_refresh.refresh``: GPU raster +
descriptor + store images); here that prepass fills the images once before
the timed runs (and sets the style's gain), and since every run renders the
same frame, the images each run stores are this frame's for the next. The
prepass is timed after every pair (unless ``--no-prepass``) and NOT counted
in the pipeline total; a second ratio includes it. Without a GPU raster one
full-size untimed pipeline frame stands in.

Timing: untimed warm-ups of both kinds at 25 % of the size (first-use costs:
kernels, EEVEE shader compilation, the OpenColorIO config), then
``--repeats`` pairs in ABBA order (plain, pipeline, pipeline, plain, ...) so
slow drift of a shared machine cancels; every figure is a median over the
repeats; the headline is median(pipeline) / median(plain), beside the median
of the per-pair ratios. Beside wall time, the process's CPU time (user +
system, all threads: Cycles renders in this process) is shown: on a machine
shared with other work it moves far less than wall time. The default (2 pairs,
16 samples) is sized for a few minutes at 1080p on 2 CPUs; use more --repeats
where renders are faster.

Memory (``--mem-resolution``, default 3840x2160): the non-render stages run
in two fresh child processes (started through ``sh``, so that their
``ru_maxrss`` does not start at this big process's peak) on the last render's
passes upscaled to that size (nearest neighbour: normals, depth, coverage,
beauty, object index; camera size scaled), so no 4K render is needed;
``--render-4k`` renders real passes at that size first (timed). Child A runs
the stages of the issue (descriptor, lines, composite, write) after one reset
of the kernel's peak-RSS counter (``/proc/self/clear_refs``): VmHWM - VmRSS
at the start = their peak RSS increase, with the ``ru_maxrss`` increase beside
it (peak since the child started: lower when loading the inputs peaked
higher); the stage times at that size come from A. Child B runs them in the
pipeline's order with store images in place (its Blender images stay while
the lines run), with the counter reset before each stage (peak RSS above
that stage's start, RSS kept after it) and ``tracemalloc`` on (NumPy reports
its buffers to it: the NumPy peak). Blender's image buffers count in RSS but
not in tracemalloc; freed memory that the allocator keeps counts as kept.
"""

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from demo_blend import build_demos, render_gallery  # noqa: E402
from expressive_addon.blender.shading import colour, materials
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames
from expressive_addon.blender.passes_io import exr, passes, raster
from expressive_addon.blender.lines import lines_stage
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import line_layers  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402
from _machine import log, cpu_model, load_average  # noqa: E402

ENGINES = {"CYCLES": compat.CYCLES, "EEVEE": compat.EEVEE}
#: Resolution percentage of the untimed warm-up renders.
WARM_PERCENTAGE = 25
MB = 2.0 ** 20
VERBOSE = False


# --------------------------------------------------------------------------
# machine, process


def proc_status_kb(key):
    """``VmRSS`` / ``VmHWM`` of this process in bytes (Linux), or None."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def reset_peak_rss():
    """Reset the kernel's peak-RSS counter (VmHWM) to the current RSS. False if impossible."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def cpu_seconds():
    """User + system CPU time of this process, all its threads (Cycles renders in threads)."""
    t = os.times()
    return t.user + t.system


def ru_maxrss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def quiet_stdout():
    return _machine.quiet_stdout(not VERBOSE)


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def parse_size(text, ap, flag):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        assert w > 0 and h > 0
        return w, h
    except (ValueError, AssertionError):
        ap.error("%s must be WxH, e.g. 1920x1080; got %r" % (flag, text))


# --------------------------------------------------------------------------
# stage meter


class Meter:
    """Wall time of named stages; optionally peak RSS (VmHWM reset per stage) and tracemalloc.

    Stages nest: an inner stage ("passes / read EXR") only records its time,
    memory is measured for outermost stages only.
    """

    def __init__(self, memory=False):
        self.memory = memory
        self.times = {}
        self.cpu = {}
        self.mem = {}
        self.order = []
        self.depth = 0
        self.parents = []

    @contextlib.contextmanager
    def stage(self, name):
        full = " / ".join(self.parents + [name])
        if full not in self.order:
            self.order.append(full)
        outer = self.depth == 0
        if outer and self.memory:
            rss0 = proc_status_kb("VmRSS")
            reset_peak_rss()
            tr = tracemalloc.is_tracing()
            if tr:
                tracemalloc.reset_peak()
                tm0 = tracemalloc.get_traced_memory()[0]
        self.depth += 1
        self.parents.append(name)
        t0, c0 = time.perf_counter(), cpu_seconds()
        try:
            yield
        finally:
            dt, dc = time.perf_counter() - t0, cpu_seconds() - c0
            self.parents.pop()
            self.depth -= 1
            self.times[full] = self.times.get(full, 0.0) + dt
            self.cpu[full] = self.cpu.get(full, 0.0) + dc
            if outer and self.memory:
                rec = {"rss_start": rss0, "hwm": proc_status_kb("VmHWM"),
                       "rss_end": proc_status_kb("VmRSS")}
                if tr:
                    cur, peak = tracemalloc.get_traced_memory()
                    rec.update(tm_start=tm0, tm_peak=peak, tm_end=cur)
                self.mem[full] = rec


@contextlib.contextmanager
def instrumented(meter):
    """Time the layers, the composite, the descriptor inside the lines and the EXR read-back.

    Wraps module attributes for the duration (``line_layers.render_layer``,
    ``line_layers.compose``, ``descriptor_frames.compute``,
    ``exr.read_channels``, ``passes._assemble``); the code itself is unchanged.
    """
    saved = [(line_layers, "render_layer"), (line_layers, "compose"),
             (descriptor_frames, "compute"), (exr, "read_channels"), (passes, "_assemble")]
    orig = {(m, a): getattr(m, a) for m, a in saved}

    def render_layer(spec, inp, **kw):
        with meter.stage("layer %s (%s %s, %g px)" % (spec.name, spec.kind, spec.mode, spec.size)):
            return orig[(line_layers, "render_layer")](spec, inp, **kw)

    def compose(*a, **kw):
        with meter.stage("composite"):
            return orig[(line_layers, "compose")](*a, **kw)

    def compute(*a, **kw):
        if not (meter.parents and meter.parents[-1].startswith("layer ")):
            return orig[(descriptor_frames, "compute")](*a, **kw)  # timed by its caller
        with meter.stage("of which descriptor"):
            return orig[(descriptor_frames, "compute")](*a, **kw)

    def read_channels(*a, **kw):
        with meter.stage("of which read EXR"):
            return orig[(exr, "read_channels")](*a, **kw)

    def assemble(*a, **kw):
        with meter.stage("of which assemble passes"):
            return orig[(passes, "_assemble")](*a, **kw)

    repl = {(line_layers, "render_layer"): render_layer, (line_layers, "compose"): compose,
            (descriptor_frames, "compute"): compute, (exr, "read_channels"): read_channels,
            (passes, "_assemble"): assemble}
    try:
        for (m, a), f in repl.items():
            setattr(m, a, f)
        yield
    finally:
        for (m, a), f in orig.items():
            setattr(m, a, f)


# --------------------------------------------------------------------------
# the stages after the render (shared by the timed frames and the memory children)


def after_render(p, settings, folder, meter, share_descriptor, store=True):
    """Descriptor, store images, lines, composite, write. Returns the descriptor."""
    with meter.stage("descriptor (NumPy)"):
        desc = descriptor_frames.compute(p, settings.descriptor, backend='NUMPY')
    if store:
        with meter.stage("store images (material update)"):
            descriptor_frames.store_images(desc)
    with meter.stage("lines: frame inputs (display colour, anchor)"):
        inputs = lines_stage.frame_inputs(p, settings)
        if share_descriptor:
            inputs.descriptor = desc
    comp, layers = lines_stage.draw(inputs, settings)   # layers and composite time themselves
    with meter.stage("write PNGs (%d)" % (1 + (len(layers) if settings.write_layers else 0))):
        lines_stage.write_frame(folder, p.frame, comp, layers, settings)
    return desc


def line_settings(view, write_layers):
    (_, background, specs), = render_gallery.LINE_STYLES["turntable"]
    return lines_stage.LinesSettings(specs, background=background, view=view,
                                     write_layers=write_layers,
                                     descriptor=descriptor_frames.DescriptorSettings(
                                         backend='NUMPY'))


# --------------------------------------------------------------------------
# scene


def open_turntable(blend_dir):
    with quiet_stdout():
        build_demos.main(["--out", blend_dir, "--only", "turntable"])
        bpy.ops.wm.open_mainfile(filepath=os.path.join(blend_dir, "turntable.blend"))
    return bpy.context.scene


def configure(scene, engine, resolution, samples, frame, osl):
    r = scene.render
    r.engine = ENGINES[engine]
    r.resolution_x, r.resolution_y = resolution
    r.resolution_percentage = 100
    if engine == "CYCLES":
        scene.cycles.samples = samples
        scene.cycles.use_adaptive_sampling = False   # as passes.render_passes does
        scene.cycles.shading_system = osl
    else:
        compat.set_eevee_samples(scene, samples)
    r.image_settings.file_format = 'PNG'
    r.use_file_extension = True
    scene.frame_set(frame)


def view_gain(desc):
    """The gallery's curvature gain: the 90th percentile of |H| on smooth pixels maps to 1."""
    smooth = desc.valid & (desc.conductance > 0)
    scale = float(np.percentile(np.abs(desc.mean[smooth]), 90)) if smooth.any() else 1.0
    return 1.0 / max(scale, 1e-6)


def set_gain(made, gain):
    for m in made:
        for node in m.node_tree.nodes:
            if node.bl_idname != 'ShaderNodeGroup':
                continue
            sock = node.inputs.get("Curvature Scale")
            if sock is not None:
                sock.default_value = gain


def plain_render(scene, path):
    scene.render.filepath = path
    with quiet_stdout():
        t0, c0 = time.perf_counter(), cpu_seconds()
        bpy.ops.render.render(write_still=True)
        return time.perf_counter() - t0, cpu_seconds() - c0


def pipeline_frame(scene, args, settings, folder):
    """One pipeline frame. Returns (meter, passes, descriptor)."""
    meter = Meter()
    with instrumented(meter):
        t0, c0 = time.perf_counter(), cpu_seconds()
        with meter.stage("passes render (= the final render)"):
            with quiet_stdout():
                p = passes.render_passes(scene, args.frame, engine=args.engine,
                                         samples=args.samples, resolution_percentage=100)
        desc = after_render(p, settings, folder, meter, args.share_descriptor)
        meter.total, meter.total_cpu = time.perf_counter() - t0, cpu_seconds() - c0
    return meter, p, desc


def prepass(scene, engine):
    """The per-frame refresh of a styled animation, as ``frame_refresh.refresh`` does it:
    GPU raster of the evaluated meshes + descriptor (NumPy) + store images. (``refresh``
    itself reads ``scene.expressive``, which needs the add-on registered.)"""
    t0 = time.perf_counter()
    p = raster.raster_passes(scene, engine=ENGINES[engine])
    desc = descriptor_frames.compute(p, descriptor_frames.DescriptorSettings(backend='NUMPY'))
    descriptor_frames.store_images(desc)
    return time.perf_counter() - t0, desc


# --------------------------------------------------------------------------
# memory children


def upscale(p, size):
    """``p`` resampled (nearest neighbour) to ``size`` = (W, H), camera size scaled."""
    h, w = p.shape
    w2, h2 = size
    rows = (np.arange(h2) * h // h2).astype(np.intp)
    cols = (np.arange(w2) * w // w2).astype(np.intp)

    def rs(a):
        return np.ascontiguousarray(np.take(np.take(a, rows, axis=0), cols, axis=1))

    cam = dataclasses.replace(p.camera, full_size=(w2, h2), region=(0, 0, w2, h2))
    return dataclasses.replace(p, normal=rs(p.normal), depth=rs(p.depth), coverage=rs(p.coverage),
                               beauty=rs(p.beauty), object_index=rs(p.object_index), camera=cam)


def passes_bytes(p):
    return sum(a.nbytes for a in (p.normal, p.depth, p.coverage, p.beauty, p.object_index))


def memory_child(args):
    """Run the non-render stages once in this fresh process; write the measurements as JSON.

    Child A: the stages of the issue (descriptor, lines, composite, write), one
    peak-RSS reset before them. Child B: the pipeline's order with store images
    in place after the descriptor (its Blender images stay while the lines
    run), peak-RSS reset and tracemalloc per stage.
    """
    src = passes.Passes.load(args._passes)
    size = tuple(int(v) for v in args._size.split("x")) if args._size else None
    p = upscale(src, size) if size and size != (src.shape[1], src.shape[0]) else src
    del src
    settings = line_settings(json.loads(args._view), not args.no_layer_images)
    folder = tempfile.mkdtemp(prefix="expressive_bench_mem_")
    per_stage = args._child == "B"
    if per_stage:
        tracemalloc.start()
    meter = Meter(memory=per_stage)
    out = {"size": list(p.shape[::-1]), "inputs": passes_bytes(p)}
    try:
        with instrumented(meter):
            out["rss_start"], out["ru_start"] = proc_status_kb("VmRSS"), ru_maxrss()
            out["reset"] = reset_peak_rss()
            t0 = time.perf_counter()
            after_render(p, settings, folder, meter, args.share_descriptor, store=per_stage)
            out["t_stages"] = time.perf_counter() - t0
            out["hwm_end"], out["ru_end"] = proc_status_kb("VmHWM"), ru_maxrss()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    out.update(times=meter.times, order=meter.order, mem=meter.mem)
    with open(args._out, "w", encoding="utf-8") as fh:
        json.dump(out, fh)


def run_child(kind, exr_path, size, view, args, tmp):
    out = os.path.join(tmp, "mem_%s.json" % kind)
    # Through sh, which forks the child: a child exec'd straight from this big process would
    # start with this process's peak in its ru_maxrss (the kernel keeps it across exec).
    cmd = ["/bin/sh", "-c", '"$0" "$@"; exit $?', sys.executable, os.path.abspath(__file__),
           "--_child", kind, "--_passes", exr_path, "--_view", json.dumps(view), "--_out", out]
    if size:
        cmd += ["--_size", "%dx%d" % size]
    if args.share_descriptor:
        cmd.append("--share-descriptor")
    if args.no_layer_images:
        cmd.append("--no-layer-images")
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    if res.returncode != 0 or not os.path.exists(out):
        raise RuntimeError("memory child %s failed (exit %d):\n%s"
                           % (kind, res.returncode, res.stdout[-3000:]))
    with open(out, encoding="utf-8") as fh:
        d = json.load(fh)
    d["wall"] = time.perf_counter() - t0
    return d


def memory_report(a, b, source):
    w, h = a["size"]
    log()
    log("Peak memory of the non-render stages at %dx%d, %s" % (w, h, source))
    log("inputs held (passes arrays): %.0f MB; RSS of a child at the start of the stages: %.0f MB"
        % (a["inputs"] / MB, a["rss_start"] / MB))
    if not (a.get("reset") and b.get("reset")):
        log("note: /proc/self/clear_refs not writable: VmHWM figures include the set-up's peak")
    log("A (descriptor + lines + composite + write; one peak reset before them; %.1f s):"
        % a["t_stages"])
    log("  peak RSS increase %.0f MB (VmHWM - VmRSS at the start); ru_maxrss increase %.0f MB"
        % ((a["hwm_end"] - a["rss_start"]) / MB, (a["ru_end"] - a["ru_start"]) / MB))
    log("B, per stage in the pipeline's order (store images in place; tracemalloc on; "
        "peak reset before each stage):")
    log("%-48s %8s %12s %10s %12s" % ("stage", "s (A)", "peak RSS +MB", "kept +MB",
                                     "NumPy peak MB"))
    log("-" * 96)
    firsts = [m for m in b["mem"].values()]
    base_rss = firsts[0]["rss_start"] if firsts else 0
    base_tm = firsts[0]["tm_start"] if firsts else 0
    for name in b["order"]:
        t = a["times"].get(name)
        ts = "%8.2f" % t if t is not None else "%7.2f*" % b["times"].get(name, float("nan"))
        m = b["mem"].get(name)
        if m is None:     # inner stage: time only
            log("  %-46s %s" % (name.split(" / ")[-1], ts))
            continue
        log("%-48s %s %12.0f %10.0f %12.0f" % (
            name, ts, (m["hwm"] - m["rss_start"]) / MB, (m["rss_end"] - m["rss_start"]) / MB,
            (m["tm_peak"] - m["tm_start"]) / MB))
    log("-" * 96)
    if firsts:
        log("B overall (all stages, store images in place): peak RSS increase %.0f MB; NumPy "
            "peak %.0f MB above the start; RSS after the last stage +%.0f MB" % (
                (max(m["hwm"] for m in firsts) - base_rss) / MB,
                (max(m["tm_peak"] for m in firsts) - base_tm) / MB,
                (firsts[-1]["rss_end"] - base_rss) / MB))
    log("(peak RSS +MB: VmHWM - VmRSS at the stage's start; kept +MB: RSS after - before; "
        "NumPy peak: tracemalloc peak during the stage above its start; * time from B)")


# --------------------------------------------------------------------------
# main


def timing_report(args, resolution, plains, pipes, pres, raster_problem):
    plain_w, plain_c = median([w for w, _ in plains]), median([c for _, c in plains])
    pipe_w, pipe_c = median([m.total for m in pipes]), median([m.total_cpu for m in pipes])
    names = []
    for m in pipes:
        names += [n for n in m.order if n not in names]
    outer = [n for n in names if " / " not in n]
    log()
    log("Per frame at %dx%d, %s %d samples; medians of %d runs; wall and process CPU seconds "
        "(all threads)" % (resolution[0], resolution[1], args.engine, args.samples, args.repeats))
    head = "%-48s %8s %8s %7s %8s %8s %8s" % ("stage", "wall s", "min", "% pipe", "x plain",
                                              "CPU s", "x plain")
    log(head)
    log("-" * len(head))

    def row(label, walls, cpus, indent=False, pct=True):
        w, c = median(walls), median(cpus)
        log("%-48s %8.2f %8.2f %7s %8.3f %8.2f %8.3f" % (
            ("  " if indent else "") + label, w, min(walls),
            "%6.1f%%" % (100 * w / pipe_w) if pct else "", w / plain_w, c, c / plain_c))

    def pick(n):
        return [m.times.get(n, 0.0) for m in pipes], [m.cpu.get(n, 0.0) for m in pipes]

    def total(ns):
        return ([sum(m.times.get(n, 0.0) for n in ns) for m in pipes],
                [sum(m.cpu.get(n, 0.0) for n in ns) for m in pipes])

    for n in names:
        parts = n.split(" / ")
        row(parts[-1], *pick(n), indent=len(parts) > 1)
        if n.startswith("passes render") and len(parts) == 1:
            inner = [k for k in names if k.startswith(n + " / ")]
            w, c = pick(n)
            iw, ic = total(inner)
            row("of which render + scene copy + EXR write", [a - b for a, b in zip(w, iw)],
                [a - b for a, b in zip(c, ic)], indent=True)
    log("-" * len(head))
    row("lines total (inputs + layers + composite)",
        *total([n for n in outer if n.startswith(("lines:", "layer ", "composite"))]))
    row("composite + write", *total([n for n in outer if n.startswith(("composite", "write"))]))
    after = total(outer[1:])
    row("all stages after the render", *after)
    row("pipeline total (one frame)", [m.total for m in pipes], [m.total_cpu for m in pipes])
    row("plain render + PNG (unstyled)", [w for w, _ in plains], [c for _, c in plains],
        pct=False)
    log("-" * len(head))
    pairs = [m.total / w for m, (w, _) in zip(pipes, plains)]
    log("RATIO pipeline / plain: %.2f wall (median of per-pair ratios %.2f: %s); %.2f CPU time"
        % (pipe_w / plain_w, median(pairs), " ".join("%.2f" % r for r in pairs), pipe_c / plain_c))
    rw, rc = pick(outer[0])
    log("  the passes render IS the pipeline's final render (one render per frame, its beauty is "
        "the frame): passes render / plain = %.2f wall, %.2f CPU" % (median(rw) / plain_w,
                                                                     median(rc) / plain_c))
    log("  (the difference: the style's shader, the normal/depth/Cryptomatte passes, the "
        "multilayer EXR instead of a PNG, compositing off)")
    log("  stages after the render / plain = %.3f wall, %.3f CPU" % (
        median(after[0]) / plain_w, median(after[1]) / plain_c))
    log("  the plain render used %.2f CPUs on average (os.cpu_count() = %d): %s" % (
        plain_c / plain_w, os.cpu_count(),
        "the machine is shared, trust the CPU-time ratio more" if plain_c / plain_w
        < 0.8 * (os.cpu_count() or 1) else "little contention"))
    if pres:
        log("per-frame descriptor refresh of a styled animation (as frame_refresh.refresh: raster "
            "+ descriptor + store images), NOT in the total: %.2f s median -> wall ratio with it "
            "%.2f" % (median(pres), (pipe_w + median(pres)) / plain_w))
    elif raster_problem:
        log("per-frame descriptor refresh not timed: %s" % raster_problem)
    log("raw wall seconds: plain %s; pipeline %s" % (
        " ".join("%.2f" % w for w, _ in plains), " ".join("%.2f" % m.total for m in pipes)))


def uses_osl(style_id):
    group_name, _st = materials.style_by_id(style_id)
    return materials._uses_osl(node_builder.ensure_group(group_name))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="debug run: 640x360, 4 samples, 1 pair, memory at 1280x720")
    ap.add_argument("--resolution", default=None, help="WxH at 100 %% (default 1920x1080)")
    ap.add_argument("--samples", type=int, default=None, help="render samples (default 16)")
    ap.add_argument("--engine", default="CYCLES", choices=sorted(ENGINES))
    ap.add_argument("--frame", type=int, default=1, help="turntable frame (1-24)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed pairs (plain + pipeline), ABBA order (default 2)")
    ap.add_argument("--style", default="RADIANCE_SCALING", help="shading style id")
    ap.add_argument("--share-descriptor", action="store_true",
                    help="give the lines the pipeline's descriptor instead of computing their own")
    ap.add_argument("--no-layer-images", action="store_true",
                    help="write the composite only (not one PNG per layer)")
    ap.add_argument("--no-prepass", action="store_true",
                    help="skip timing the per-frame descriptor refresh (raster prepass)")
    ap.add_argument("--mem-resolution", default=None, help="WxH of the memory stage (3840x2160)")
    ap.add_argument("--render-4k", action="store_true",
                    help="render real passes at --mem-resolution instead of upscaling")
    ap.add_argument("--no-memory", action="store_true", help="skip the memory stage")
    ap.add_argument("--keep", default=None, help="keep the written images in this folder")
    ap.add_argument("--verbose", action="store_true", help="keep Blender's render log")
    for hidden in ("--_child", "--_passes", "--_size", "--_view", "--_out"):
        ap.add_argument(hidden, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    global VERBOSE
    VERBOSE = args.verbose
    if args._child:
        return memory_child(args)

    resolution = parse_size(args.resolution or ("640x360" if args.quick else "1920x1080"), ap,
                            "--resolution")
    mem_res = parse_size(args.mem_resolution or ("1280x720" if args.quick else "3840x2160"), ap,
                         "--mem-resolution")
    args.samples = args.samples or (4 if args.quick else 16)
    args.repeats = args.repeats or (1 if args.quick else 2)
    if args.repeats < 1 or args.samples < 1:
        ap.error("--repeats and --samples must be at least 1")
    known = [s[0] for s in materials.styles()]
    if args.style not in known:
        ap.error("unknown style %r; choose from %s" % (args.style, ", ".join(known)))
    _group, st = materials.style_by_id(args.style)
    if compat.normalise_engine(ENGINES[args.engine]) not in [compat.normalise_engine(e)
                                                             for e in st["engines"]]:
        ap.error("style %s does not support %s" % (args.style, args.engine))

    tmp = tempfile.mkdtemp(prefix="expressive_bench_pipeline_")
    out_dir = args.keep or os.path.join(tmp, "out")
    os.makedirs(out_dir, exist_ok=True)
    t_start = time.perf_counter()
    try:
        scene = open_turntable(os.path.join(tmp, "blend"))
        osl = args.engine == "CYCLES" and uses_osl(args.style)
        configure(scene, args.engine, resolution, args.samples, args.frame, osl)
        view = colour.view_settings(scene)
        settings = line_settings(view, not args.no_layer_images)
        meshes = [o for o in scene.objects if o.type == 'MESH']

        log("pipeline benchmark: turntable demo, frame %d, %dx%d, %s %d samples%s, style %s, "
            "%d timed pair(s) (ABBA) after warm-ups" % (
                args.frame, resolution[0], resolution[1], args.engine, args.samples,
                " (OSL)" if osl else "", st["label"], args.repeats))
        log("machine: %d CPUs (%s), %s %s; Blender %s, Python %s, NumPy %s; load average %s" % (
            os.cpu_count(), cpu_model(), platform.system(), platform.machine(),
            bpy.app.version_string, platform.python_version(), np.__version__, load_average()))
        if args.engine == "CYCLES":
            log("Cycles: device %s, threads %s, denoising %s, adaptive sampling off" % (
                scene.cycles.device, scene.render.threads if scene.render.threads_mode == 'FIXED'
                else "auto (%d)" % scene.render.threads,
                "on (%s)" % scene.cycles.denoiser if scene.cycles.use_denoising else "off"))
        log("lines: %s over the %s; layer images %s; descriptor for the lines %s" % (
            ", ".join("%s (%s %s)" % (s.name, s.kind, s.mode) for s in settings.specs),
            settings.background.lower(), "off" if args.no_layer_images else "on",
            "shared with stage 2" if args.share_descriptor else "computed again (as the add-on)"))

        plain_mats = [[s.material for s in o.material_slots] for o in meshes]
        made = [m for o in meshes for m in materials.apply_style(o, args.style)]
        styled_mats = [[s.material for s in o.material_slots] for o in meshes]

        def put(mats):
            for o, ms in zip(meshes, mats):
                for slot, m in zip(o.material_slots, ms):
                    slot.material = m

        folder = os.path.join(out_dir, "lines")
        os.makedirs(folder, exist_ok=True)
        plain_png = os.path.join(out_dir, "plain")

        # Warm-ups (untimed), at WARM_PERCENTAGE of the size: first-use costs (kernels,
        # EEVEE shader compilation, OpenColorIO config, ...) without a full-size render. Then the
        # descriptor of this frame at full size from the raster prepass, as an animation gets it:
        # it sets the style's gain and fills the images the first timed styled render reads.
        log("warm-up (%d %% renders) ..." % WARM_PERCENTAGE)
        t0 = time.perf_counter()
        put(plain_mats)
        scene.render.resolution_percentage = WARM_PERCENTAGE
        plain_render(scene, plain_png)
        scene.render.resolution_percentage = 100
        put(styled_mats)
        with quiet_stdout():
            pw = passes.render_passes(scene, args.frame, engine=args.engine, samples=args.samples,
                                      resolution_percentage=WARM_PERCENTAGE)
        os.makedirs(os.path.join(tmp, "warm"), exist_ok=True)
        after_render(pw, settings, os.path.join(tmp, "warm"), Meter(), args.share_descriptor)
        raster_problem = None
        try:
            prepass(scene, args.engine)             # the raster's own warm-up
            _t, desc = prepass(scene, args.engine)  # this frame's descriptor images
        except (raster.RasterError, RuntimeError) as exc:
            raster_problem = "%s: %s" % (type(exc).__name__, exc)
            log("  no raster prepass (%s): a full-size warm-up frame instead" % raster_problem)
            desc = pipeline_frame(scene, args, settings, folder)[2]
        set_gain(made, view_gain(desc))
        if args.engine == "EEVEE":   # the gain changed: let EEVEE recompile untimed
            with quiet_stdout():
                passes.render_passes(scene, args.frame, engine=args.engine, samples=args.samples,
                                     resolution_percentage=WARM_PERCENTAGE)
        log("  %.1f s" % (time.perf_counter() - t0))

        plains, pipes, pres = [], [], []
        for i in range(args.repeats):
            order = ("plain", "pipeline") if i % 2 == 0 else ("pipeline", "plain")
            got = {}
            for kind in order:
                if kind == "plain":
                    put(plain_mats)
                    got["plain"] = plain_render(scene, plain_png)
                    put(styled_mats)
                else:
                    got["pipeline"], p, _desc = pipeline_frame(scene, args, settings, folder)
            plains.append(got["plain"])
            pipes.append(got["pipeline"])
            if not args.no_prepass and raster_problem is None:
                try:
                    pres.append(prepass(scene, args.engine)[0])
                except (raster.RasterError, RuntimeError) as exc:
                    raster_problem = "%s: %s" % (type(exc).__name__, exc)
            extra = ", prepass %.1f s" % pres[-1] if len(pres) == i + 1 else ""
            log("  pair %d (%s first): plain %.1f s (CPU %.1f s), pipeline %.1f s (CPU %.1f s)%s"
                % (i + 1, order[0], got["plain"][0], got["plain"][1], got["pipeline"].total,
                   got["pipeline"].total_cpu, extra))
        timing_report(args, resolution, plains, pipes, pres, raster_problem)
        log("load average now %s; timed part %.0f s" % (load_average(),
                                                        time.perf_counter() - t_start))

        # ---- memory
        if not args.no_memory:
            exr_path = os.path.join(tmp, "passes_mem.exr")
            if args.render_4k:
                log()
                log("rendering real passes at %dx%d ..." % mem_res)
                t0 = time.perf_counter()
                with quiet_stdout():
                    p4 = passes.render_passes(scene, args.frame, engine=args.engine,
                                              samples=args.samples, resolution=mem_res,
                                              resolution_percentage=100)
                log("  %dx%d passes render: %.1f s" % (mem_res[0], mem_res[1],
                                                       time.perf_counter() - t0))
                p4.save(exr_path)
                del p4
                size, source = None, "on real passes rendered at that size (--render-4k)"
            else:
                p.save(exr_path)
                size = mem_res
                source = ("on the %dx%d render's passes upscaled (nearest neighbour)"
                          % (p.shape[1], p.shape[0]))
            log()
            log("memory: two fresh child processes ...")
            a = run_child("A", exr_path, size, view, args, tmp)
            b = run_child("B", exr_path, size, view, args, tmp)
            memory_report(a, b, source)
        log()
        log("total wall time %.0f s" % (time.perf_counter() - t_start))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
