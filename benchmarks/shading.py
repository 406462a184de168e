"""Render time with and without each shading style, EEVEE and Cycles, and the descriptor prepass.

Run (a bpy-module Python, from the repository root)::

    python benchmarks/shading.py [--engines CYCLES,EEVEE] [--styles RADIANCE_SCALING,...]
                                 [--repeats 3] [--percentage 50] [--resolution 640x480]
                                 [--samples 16] [--iterations 10] [--backends NUMPY,GPU]

A benchmark, not a test: it asserts nothing, it prints. Scene: the turntable
demo (``demo_blend.build_demos.build_turntable``: subdivided Suzanne on a
pedestal, sun, area light, world colour) built into a fresh file
(``read_factory_settings(use_empty=True)``), frame 1, at ``--percentage`` of
``--resolution`` with ``--samples`` render samples for both engines; the
scene's other settings are left as built (Cycles on the CPU, its denoiser as
the factory default; printed).

Every style is applied to every mesh with ``materials.apply_style`` (screen
space: the frame's descriptor images, computed first from a GPU raster, with
the gallery's curvature gain), as the Add Material operator does. Per engine:
one untimed plain render first (warm-up); then per style one untimed styled
render (EEVEE compiles the style's shaders there: compilation is never timed),
then ``--repeats`` pairs of renders alternating plain and styled materials
(swapping the slots' materials, so nothing recompiles). A row gives the medians
of the plain and styled renders of that style and their ratio; alternating
keeps slow drift (thermal, other load) out of the ratio. Styles that use Open
Shading Language (Light Warping) render with OSL on, and so does their plain
baseline (OSL slows plain Cycles too); the others with Cycles' SVM. A render's
time is the wall time of ``bpy.ops.render.render()`` (no file written): scene
sync, BVH or shader set-up, sampling and the denoiser, i.e. a frame.

Prepass: the per-frame descriptor refresh (``frame_refresh.refresh``): GPU
raster of the evaluated meshes (``raster.raster_passes``), descriptor compute
(NumPy; and the GPU backend where one exists), ``store_images`` into Blender
images; one untimed warm-up, then the median of ``--repeats`` runs, as a
percentage of the plain EEVEE and Cycles frames measured above. Goals of the
issue, stated at 1920x1080 (``--percentage 100 --resolution 1920x1080``):
prepass + descriptor < 30 % of an EEVEE frame, Radiance Scaling's extra cost
< 10 % of a Cycles frame. The header says the machine (CPUs, GL renderer,
whether it is a software rasteriser): under software GL EEVEE and the GPU
raster run on the CPU, so their numbers say little about a real GPU.

Seen under Mesa llvmpipe (2 CPUs, 5.2): identical EEVEE renders vary by up to
about +-40 %, and the first render after a material change was repeatedly
faster than the next ones with identical pixels, so the warm-up render is not
only shader compilation there; use more --repeats for EEVEE on such machines.
"""

import argparse
import os
import platform
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

from demo_blend import build_demos  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.descriptor import descriptor_frames, gpu_descriptor
from expressive_addon.blender.shading import materials
from expressive_addon.blender.passes_io import raster

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _machine  # noqa: E402
from _machine import log, cpu_model  # noqa: E402

ENGINES = {"CYCLES": compat.CYCLES, "EEVEE": compat.EEVEE}


def gl_description():
    """(text, software?) of the GPU module's renderer (initialising it if needed)."""
    try:
        compat.ensure_gpu()
        import gpu
        text = "%s %s, %s (%s)" % (gpu.platform.vendor_get(), gpu.platform.renderer_get(),
                                   gpu.platform.version_get(), gpu.platform.backend_type_get())
        return text, gpu_descriptor.is_software_renderer()
    except Exception as exc:  # no GPU context at all
        return "no GPU context (%s: %s)" % (type(exc).__name__, exc), None


def build_scene(resolution, percentage, samples):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    build_demos.build_turntable(scene)
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = percentage
    scene.cycles.samples = samples
    compat.set_eevee_samples(scene, samples)
    scene.frame_set(1)
    return scene


#: Blender's render log (``Fra:1 Mem:...``, one line per step) is written straight to
#: file descriptor 1; :func:`render_ms` sends it to /dev/null unless --verbose.
VERBOSE = False


def quiet_stdout():
    return _machine.quiet_stdout(not VERBOSE)


def render_ms(scene):
    with quiet_stdout():
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        t = time.perf_counter() - t0
    return t * 1e3


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def view_gain(desc):
    """The gallery's curvature gain: the 90th percentile of |H| on smooth pixels maps to 1."""
    smooth = desc.valid & (desc.conductance > 0)
    scale = float(np.percentile(np.abs(desc.mean[smooth]), 90)) if smooth.any() else 1.0
    return 1.0 / max(scale, 1e-6)


def prepass(scene, settings, backends, repeats):
    """Median ms of raster, descriptor compute per backend, store_images; and the descriptor."""
    out = {}
    desc = None
    for i in range(repeats + 1):   # the first run is the warm-up (shader compilation, caches)
        t0 = time.perf_counter()
        p = raster.raster_passes(scene, engine=compat.EEVEE)
        t1 = time.perf_counter()
        if i:
            out.setdefault("raster", []).append((t1 - t0) * 1e3)
        for be in backends:
            t0 = time.perf_counter()
            d, used, _msg = descriptor_frames.compute_with_report(p, settings, backend=be)
            t1 = time.perf_counter()
            if used != be:
                out.setdefault("skipped", {})[be] = _msg
                continue
            if i:
                out.setdefault("descriptor " + be, []).append((t1 - t0) * 1e3)
            if desc is None or be == "NUMPY":
                desc = d
        t0 = time.perf_counter()
        descriptor_frames.store_images(desc)
        t1 = time.perf_counter()
        if i:
            out.setdefault("store_images", []).append((t1 - t0) * 1e3)
    shape = p.shape
    return {k: (median(v) if isinstance(v, list) else v) for k, v in out.items()}, desc, shape


def uses_osl(style_id):
    group_name, _st = materials.style_by_id(style_id)
    from expressive_addon.blender.nodes import node_builder
    return materials._uses_osl(node_builder.ensure_group(group_name))


def bench_engine(scene, engine, style_ids, repeats, gain):
    """[(style label, osl?, plain ms list, styled ms list)] for ``engine``."""
    scene.render.engine = ENGINES[engine]
    meshes = [o for o in scene.objects if o.type == 'MESH']
    rows = []
    warmed = set()
    for sid in style_ids:
        _group, st = materials.style_by_id(sid)
        if compat.normalise_engine(ENGINES[engine]) not in [compat.normalise_engine(e)
                                                            for e in st["engines"]]:
            continue
        osl = engine == "CYCLES" and uses_osl(sid)
        scene.cycles.shading_system = osl
        if osl not in warmed:               # the plain warm-up, once per shading system
            render_ms(scene)
            warmed.add(osl)
        plain = [[s.material for s in o.material_slots] for o in meshes]
        made = [m for o in meshes for m in materials.apply_style(o, sid)]
        try:
            for m in made:
                for node in m.node_tree.nodes:
                    sock = node.inputs.get("Curvature Scale") if node.bl_idname == 'ShaderNodeGroup' else None
                    if sock is not None:
                        sock.default_value = gain
            styled = [[s.material for s in o.material_slots] for o in meshes]

            def put(mats):
                for o, ms in zip(meshes, mats):
                    for slot, m in zip(o.material_slots, ms):
                        slot.material = m
            t_warm = render_ms(scene)        # compiles the style's shaders: not counted
            tp, ts = [], []
            for _ in range(repeats):
                put(plain)
                tp.append(render_ms(scene))
                put(styled)
                ts.append(render_ms(scene))
        finally:
            for o in meshes:
                materials.restore(o)
            for m in made:
                bpy.data.materials.remove(m)
        rows.append((st["label"], osl, tp, ts, t_warm))
        log("  %-36s %-6s warm-up %8.0f ms, plain %s, styled %s" % (
            st["label"], engine, t_warm, " ".join("%.0f" % t for t in tp),
            " ".join("%.0f" % t for t in ts)))
    scene.cycles.shading_system = False
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", default="CYCLES,EEVEE", help="comma-separated: CYCLES, EEVEE")
    ap.add_argument("--styles", default="", help="comma-separated style ids (default: all)")
    ap.add_argument("--repeats", type=int, default=3, help="timed renders of each kind (median)")
    ap.add_argument("--percentage", type=int, default=50, help="resolution percentage")
    ap.add_argument("--resolution", default="640x480", help="WxH before the percentage")
    ap.add_argument("--samples", type=int, default=16, help="render samples, both engines")
    ap.add_argument("--iterations", type=int, default=10, help="descriptor diffusion iterations")
    ap.add_argument("--backends", default="NUMPY,GPU",
                    help="descriptor backends timed in the prepass (NUMPY, GPU)")
    ap.add_argument("--verbose", action="store_true", help="keep Blender's render log")
    args = ap.parse_args(argv)
    global VERBOSE
    VERBOSE = args.verbose

    engines = [e.strip().upper() for e in args.engines.split(",") if e.strip()]
    bad = [e for e in engines if e not in ENGINES]
    if bad:
        ap.error("unknown engine(s) %s; choose from %s" % (", ".join(bad), ", ".join(ENGINES)))
    try:
        resolution = tuple(int(v) for v in args.resolution.lower().split("x"))
        assert len(resolution) == 2 and min(resolution) > 0
    except (ValueError, AssertionError):
        ap.error("--resolution must be WxH, e.g. 1920x1080")
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    known = [s[0] for s in materials.styles()]
    style_ids = [s.strip().upper() for s in args.styles.split(",") if s.strip()] or known
    bad = [s for s in style_ids if s not in known]
    if bad:
        ap.error("unknown style(s) %s; choose from %s" % (", ".join(bad), ", ".join(known)))
    backends = [b.strip().upper() for b in args.backends.split(",") if b.strip()]

    scene = build_scene(resolution, args.percentage, args.samples)
    w = resolution[0] * args.percentage // 100
    h = resolution[1] * args.percentage // 100
    gl, software = gl_description()
    log("shading benchmark: turntable demo, frame 1, %dx%d (%d%% of %dx%d), %d samples, "
        "median of %d" % (w, h, args.percentage, resolution[0], resolution[1], args.samples,
                          args.repeats))
    log("machine: %d CPUs (%s), %s %s; Blender %s, Python %s, NumPy %s" % (
        os.cpu_count(), cpu_model(), platform.system(), platform.machine(),
        bpy.app.version_string, platform.python_version(), np.__version__))
    log("GL: %s%s" % (gl, {True: " -- SOFTWARE rasteriser: EEVEE and the raster run on the CPU",
                           False: " (hardware)", None: ""}[software]))
    log("Cycles: device %s, %s threads, denoising %s; EEVEE: %d TAA samples" % (
        scene.cycles.device, scene.render.threads if scene.render.threads_mode == 'FIXED'
        else "auto (%d)" % scene.render.threads, "on" if scene.cycles.use_denoising else "off",
        scene.eevee.taa_render_samples))

    settings = descriptor_frames.DescriptorSettings(iterations=args.iterations)
    log("prepass (raster + descriptor, %d iterations, PIXEL units) ..." % args.iterations)
    pre, desc, shape = prepass(scene, settings, backends, args.repeats)
    gain = view_gain(desc)

    results = {}
    for engine in engines:
        log("%s ..." % engine)
        results[engine] = bench_engine(scene, engine, style_ids, args.repeats, gain)

    log()
    log("%-36s %-6s %4s %10s %10s %7s" % ("style", "engine", "osl", "ms plain", "ms styled", "ratio"))
    log("-" * 78)
    plain_ms = {}
    for engine in engines:
        for label, osl, tp, ts, _warm in results[engine]:
            mp, ms = median(tp), median(ts)
            plain_ms.setdefault((engine, osl), []).extend(tp)
            log("%-36s %-6s %4s %10.0f %10.0f %7.2f" % (label, engine, "on" if osl else "-", mp, ms,
                                                       ms / mp))
    log()
    frames = {k: median(v) for k, v in plain_ms.items()}
    for (engine, osl), ms in sorted(frames.items()):
        log("plain %s frame%s: %.0f ms (median of %d)" % (
            engine, " (OSL on)" if osl else "", ms, len(plain_ms[(engine, osl)])))
    eevee = frames.get(("EEVEE", False))
    cycles = frames.get(("CYCLES", False))

    def pct(ms, frame):
        return "%6.1f %%" % (100 * ms / frame) if frame else "      -"

    log()
    log("prepass at %dx%d %26s %10s %10s" % (shape[1], shape[0], "ms", "% EEVEE", "% Cycles"))
    log("-" * 78)
    total = {}
    for key in ["raster"] + ["descriptor " + b for b in backends] + ["store_images"]:
        if key not in pre:
            continue
        log("  %-36s %10.1f %10s %10s" % (key, pre[key], pct(pre[key], eevee), pct(pre[key], cycles)))
    for be in backends:
        if "descriptor " + be not in pre:
            continue
        t = pre["raster"] + pre["descriptor " + be] + pre["store_images"]
        total[be] = t
        log("  %-36s %10.1f %10s %10s" % ("total with " + be, t, pct(t, eevee), pct(t, cycles)))
    for be, msg in pre.get("skipped", {}).items():
        log("  descriptor %s not timed: %s" % (be, msg))

    log()
    rs = [r for r in results.get("CYCLES", []) if r[0] == "Radiance Scaling"]
    here = "here at %dx%d%s" % (w, h, "" if (w, h) == (1920, 1080) else " (not the goal's size)")
    if eevee and total:
        be, t = min(total.items(), key=lambda kv: kv[1])
        log("goal 1 (at 1920x1080): raster prepass + descriptor < 30 %% of an EEVEE frame; "
            "%s: %.1f %% with %s -> %s" % (here, 100 * t / eevee, be,
                                            "met" if t < 0.3 * eevee else "NOT met"))
    if rs:
        extra = median(rs[0][3]) / median(rs[0][2]) - 1
        log("goal 2 (at 1920x1080): Radiance Scaling adds < 10 %% to a Cycles frame; "
            "%s: %+.1f %% -> %s" % (here, 100 * extra, "met" if extra < 0.1 else "NOT met"))
    if software:
        log("note: software GL -- EEVEE frame times and the raster are CPU-bound here; "
            "rerun on a GPU machine for the goals' real numbers")
    return results, pre


if __name__ == "__main__":
    main()
