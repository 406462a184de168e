"""Render time with and without each shading style (material and deferred forms), and the prepass.

Run (a bpy-module Python, from the repository root)::

    python benchmarks/shading.py [--engines CYCLES,EEVEE] [--styles RADIANCE_SCALING,...]
                                 [--repeats 3] [--percentage 50] [--resolution 640x480]
                                 [--samples 16] [--iterations 10] [--backends NUMPY,GPU]
                                 [--deferred RADIANCE_SCALING,...] [--deferred-resolution 1920x1080]
                                 [--deferred-samples 1] [--production-samples 128]
                                 [--production-percentage 25] [--deferred-denoise]

Two parts, in this order, one process: the material styles with the
descriptor prepass (``--engines ''`` skips both), then the deferred styles in
the compositor (``--deferred ''`` skips it). A benchmark, not a test: it
asserts nothing, it prints. The header says the machine (CPUs, load average,
GL renderer).

Material part. Scene: the turntable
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

Deferred part: each deferred style of Set Up Expressive Compositing
(``compositor.setup.DEFERRED_GROUPS``, those ``deferred_supported`` on this
Blender, or the keys of ``--deferred``), i.e. the compositor's added time
beside the material form's. Goal of the issue: a deferred style adds at most
5 % to a 1920x1080 Cycles frame at production samples (128 by default) on the
CPU compositor device. Scene: the same turntable, built afresh at
``--deferred-resolution`` (100 %), Cycles on the CPU with its denoiser off
(``--deferred-denoise`` keeps it: the denoiser is a per-pixel cost of its
own, about 70 s a 1080p frame on this CPU, and the deferred styles compute
their change from the light passes, which Cycles does not denoise), adaptive sampling as built;
``compositor_device = 'CPU'``; the add-on is registered for the set-up. Every
render is preceded by its configuration and an untimed warm-up render (the
first render that reads a just-enabled light pass can return wrong values),
and the kinds of render alternate, in ABBA order over ``--repeats`` rounds so
that linear drift cancels; each row is the median of its timed renders:

* plain: the passes as built (no light, Normal or Depth pass), no compositor;
* (a), the baseline: Normal, Depth and every light pass set-up turns on (the
  union over the styles), no compositor (``compositing_node_group`` None on
  5.x, ``use_nodes`` off on 4.5);
* (b) set up with ``deferred_style`` 'NONE': the Expressive Descriptor
  (Compositor) node alone, its k1 mixed into the image by a factor of 0 as in
  ``benchmarks/compositor.py`` (the compositor skips nodes nobody reads);
* (c) set up with each deferred style (its node reads the descriptor), as a
  user gets it: no extra mix;
* the production frame, passes on and as built, at ``--production-samples``.

The compositor's cost scales with pixels, the sampling's with pixels x
samples: so the compositor is timed on ``--deferred-samples`` (1) renders at
the full size, and the production frame, too slow to render at 1080p x 128
on 2 CPUs for every round, is rendered at ``--production-percentage`` (25 %)
at both sample counts and extrapolated per pixel: T(full, 1 spp) +
[T(small, 128 spp) - T(small, 1 spp)] x pixel ratio (the per-frame cost,
sync and BVH, is counted once; the printout says so and gives the terms).
``--production-percentage 100`` renders the production frame itself. Printed
per style: added seconds over (a), over (b) (the style node alone), the range
of its timed renders, the % of the production frame, and the material form's
added render time in Cycles and EEVEE from the material part (at its size),
then a goal line per style. The passes' own cost (a minus plain, at 1 spp
and extrapolated at production samples) is printed separately and left out
of the goal's figure. The default deferred part (1080p, 128 samples at 25 %,
3 repeats, five styles) took 529 s on 2 CPUs shared with other jobs (load
average 4 to 5), Blender 5.2; rows' ranges there were as large as the added
times, so use more --repeats on a quiet machine for tighter figures. The GPU
compositor device is not timed (here Mesa software OpenGL, no GPU).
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



# --------------------------------------------------------------------------
# the deferred (compositor) forms of the styles

BENCH_KEY = "expressive_benchmark"      # the nodes this script adds (the 0 x k1 mix)


def light_pass_flags(vl):
    """The view layer flags set-up turns on for the light-pass styles, plus Normal and Depth."""
    from expressive_addon.blender.compositor import setup
    return ["use_pass_normal", "use_pass_z"] + [f for f, _n, _o in setup.LIGHT_PASSES
                                                 if hasattr(vl, f)]


def set_passes(vl, flags):
    """``flags``: {flag: on} for every flag of :func:`light_pass_flags`."""
    for flag, on in flags.items():
        if getattr(vl, flag) != on:
            setattr(vl, flag, on)


def force_descriptor(tree, dnode):
    """Mix the image with itself by 0 x k1 before the output (as benchmarks/compositor.py
    does): the compositor skips nodes whose outputs nobody reads, and with no deferred
    style and no line layer nothing reads the descriptor."""
    out = compat.compositor_output(tree)
    src = out.inputs[0].links[0].from_socket
    zero = tree.nodes.new('ShaderNodeMath')
    zero[BENCH_KEY] = 1
    zero.operation = 'MULTIPLY'
    tree.links.new(dnode.outputs["k1"], zero.inputs[0])
    zero.inputs[1].default_value = 0.0
    mix = tree.nodes.new('ShaderNodeMix')
    mix[BENCH_KEY] = 1
    mix.data_type = 'RGBA'
    tree.links.new(zero.outputs[0], mix.inputs["Factor"])
    tree.links.new(src, mix.inputs[6])
    tree.links.new(src, mix.inputs[7])
    tree.links.new(mix.outputs[2], out.inputs[0])


def unforce_descriptor(tree):
    """Take :func:`force_descriptor`'s nodes out, relinking what fed them to the output."""
    out = compat.compositor_output(tree)
    for n in [n for n in tree.nodes if n.get(BENCH_KEY)]:
        if n.bl_idname == 'ShaderNodeMix' and out is not None and n.inputs[6].links:
            tree.links.new(n.inputs[6].links[0].from_socket, out.inputs[0])
        tree.nodes.remove(n)


class Compositor:
    """Puts the scene's compositor tree on (set up with one deferred style) and off
    (our nodes removed and the tree detached: the render then skips the compositor)."""

    def __init__(self, scene):
        self.scene = scene
        self.tree = None

    def off(self):
        from expressive_addon.blender.compositor import setup
        scene = self.scene
        tree = compat.compositor_tree(scene)
        if tree is not None:
            unforce_descriptor(tree)
        if setup.is_set_up(scene):
            setup.remove(scene)
        if tree is not None:
            self.tree = tree
            if compat.IS_5:
                tree.use_fake_user = True        # kept for the next set-up, not rebuilt
                scene.compositing_node_group = None
            else:
                scene.use_nodes = False
        scene.expressive.deferred_style = 'NONE'

    def on(self, style):
        """Set up with ``style`` ('NONE': the descriptor alone, forced to run)."""
        from expressive_addon.blender.compositor import setup
        self.off()
        scene = self.scene
        if self.tree is not None:
            if compat.IS_5:
                scene.compositing_node_group = self.tree
            else:
                scene.use_nodes = True
        scene.expressive.deferred_style = style
        res = setup.setup(scene)
        if style == 'NONE':
            force_descriptor(res["tree"], res["descriptor"])
        elif res.get("deferred") is None:
            raise RuntimeError("set-up made no node for the deferred style %s" % style)
        return res


def deferred_kinds(styles, prod_pct, dsamples, psamples):
    """[(name, compositor style or None, passes on?, percentage, samples)] of one round."""
    kinds = [("plain", None, False, 100, dsamples), ("passes", None, True, 100, dsamples),
             ("descriptor", 'NONE', True, 100, dsamples)]
    kinds += [("style " + s, s, True, 100, dsamples) for s in styles]
    kinds += [("production passes", None, True, prod_pct, psamples),
              ("production plain", None, False, prod_pct, psamples)]
    if prod_pct != 100:
        kinds += [("production passes 1", None, True, prod_pct, dsamples),
                  ("production plain 1", None, False, prod_pct, dsamples)]
    return kinds


def bench_deferred(args, styles, material_added, material_size):
    """The deferred part (see the module docstring): builds its own scene, prints its table."""
    import expressive_addon
    from expressive_addon.blender.compositor import setup
    res = args.deferred_resolution
    scene = build_scene(res, 100, args.deferred_samples)
    scene.render.engine = compat.CYCLES
    scene.cycles.use_denoising = bool(args.deferred_denoise)
    registered_here = not expressive_addon._registered
    if registered_here:
        expressive_addon.register()
    try:
        scene.render.compositor_device = 'CPU'
        vl = setup.render_layer(scene)
        flags = light_pass_flags(vl)
        plain_flags = {f: bool(getattr(vl, f)) for f in flags}
        on_flags = {f: True for f in flags}
        W, H = res
        pw, ph = W * args.production_percentage // 100, H * args.production_percentage // 100
        ratio = (W * H) / float(pw * ph)
        c = scene.cycles
        log()
        log("deferred styles: turntable demo, frame 1, Cycles %s, compositor device %s "
            "(precision %s), medians of %d" % (c.device, scene.render.compositor_device,
                                                getattr(scene.render, "compositor_precision", "?"),
                                                args.repeats))
        log("  compositor timed at %dx%d with %d render sample%s; production frame: %d samples "
            "%s" % (W, H, args.deferred_samples, "" if args.deferred_samples == 1 else "s",
                    args.production_samples,
                    "rendered at %dx%d" % (W, H) if args.production_percentage == 100 else
                    "rendered at %dx%d (%d %%) and extrapolated per pixel to %dx%d (x %.2f)"
                    % (pw, ph, args.production_percentage, W, H, ratio)))
        log("  Cycles: adaptive sampling %s (threshold %g), denoising %s; load average %s" % ("on" if c.use_adaptive_sampling else "off", c.adaptive_threshold,
                                 "on" if c.use_denoising else "off", _machine.load_average()))
        log("  passes on: %s (as built: %s)" % (
            ", ".join(f[len("use_pass_"):] for f in flags),
            ", ".join(f[len("use_pass_"):] for f, on in plain_flags.items() if on) or "none"))
        comp = Compositor(scene)
        kinds = deferred_kinds(styles, args.production_percentage, args.deferred_samples,
                               args.production_samples)
        times = {k[0]: [] for k in kinds}
        t_start = time.perf_counter()
        for rnd in range(args.repeats):
            order = kinds if rnd % 2 == 0 else kinds[::-1]   # ABBA: linear drift cancels
            for name, style, passes_on, pct, samples in order:
                comp.off()                 # and on() again: each render after a set-up
                set_passes(vl, on_flags if passes_on else plain_flags)
                scene.render.resolution_percentage = pct
                if style is not None:
                    comp.on(style)
                # untimed warm-up after every change (the first render that reads a just
                # enabled light pass can return wrong values; compositor caches), 1 sample
                scene.cycles.samples = args.deferred_samples
                render_ms(scene)
                scene.cycles.samples = samples
                times[name].append(render_ms(scene) / 1e3)
            log("  round %d/%d done (%.0f s): %s" % (
                rnd + 1, args.repeats, time.perf_counter() - t_start,
                " ".join("%s %.2f" % (k[0].replace("style ", ""), times[k[0]][-1]) for k in kinds)))
        comp.off()
        set_passes(vl, plain_flags)
    finally:
        if registered_here:
            expressive_addon.unregister()

    m = {k: median(v) for k, v in times.items()}
    spread = {k: (max(v) - min(v)) for k, v in times.items()}
    base = m["passes"]
    spp = "%d spp" % args.deferred_samples

    def frame(passes_on):
        """The production frame at W x H (see the printout for how)."""
        key = "production passes" if passes_on else "production plain"
        if args.production_percentage == 100:
            return m[key]
        return m["passes" if passes_on else "plain"] + (m[key] - m[key + " 1"]) * ratio

    prod, prod_plain = frame(True), frame(False)
    log()
    log("deferred part: %.0f s; load average now %s" % (time.perf_counter() - t_start,
                                                       _machine.load_average()))
    if args.production_percentage == 100:
        how = "rendered"
    else:
        how = ("extrapolated: T(%dx%d, %s) + [T(%dx%d, %d spp) - T(%dx%d, %s)] x %.2f pixels, "
               "= %.2f + [%.2f - %.2f] x %.2f" % (
                   W, H, spp, pw, ph, args.production_samples, pw, ph, spp, ratio,
                   base, m["production passes"], m["production passes 1"], ratio))
    log("production Cycles frame, %dx%d at %d samples, passes on, no compositor: %.1f s (%s)" % (
        W, H, args.production_samples, prod, how))
    log("  (sampling costs pixels x samples, the compositor pixels only: so the compositor is "
        "timed at %dx%d on %s renders, and divided by this frame)" % (W, H, spp))
    log("(a) baseline: %dx%d, %s, passes on, no compositor: %.2f s (range %.2f); passes as "
        "built: %.2f s" % (W, H, spp, base, spread["passes"], m["plain"]))

    def pct(s):
        return "%+7.1f %%" % (100 * s / prod) if prod else "      -"

    def mat(sid, engine):
        v = material_added.get((engine, sid))
        return "%+7.0f ms %+6.1f %%" % (v[0], 100 * v[1]) if v else "%19s" % "-"

    log()
    log("%-40s %8s %8s %8s %9s | material form, added (%s)" % (
        "compositor at %dx%d, CPU device" % (W, H), "added s", "node s", "range s", "% frame",
        material_size))
    log("%-40s %8s %8s %8s %9s | %19s %19s" % ("", "over (a)", "over (b)", "", "", "Cycles",
                                                "EEVEE"))
    log("-" * 126)
    log("%-40s %8.2f %8s %8s %9s |" % ("passes on vs as built, %s" % spp, base - m["plain"], "",
                                        "", ""))
    log("%-40s %8.2f %8s %8s %9s |" % ("passes on vs as built, %d spp%s" % (
        args.production_samples, "" if args.production_percentage == 100 else " (extrap.)"),
        prod - prod_plain, "", "", pct(prod - prod_plain)))
    desc = m["descriptor"] - base
    log("%-40s %8.2f %8s %8.2f %9s |" % ("(b) descriptor only (0 x k1 mix)", desc, "",
                                          spread["descriptor"], pct(desc)))
    rows = []
    for s in styles:
        added = m["style " + s] - base
        rows.append((s, added))
        log("%-40s %8.2f %8.2f %8.2f %9s | %19s %19s" % (
            "(c) " + setup.deferred_label(s), added, m["style " + s] - m["descriptor"],
            spread["style " + s], pct(added), mat(s, "CYCLES"), mat(s, "EEVEE")))
    log()
    log("added s: median render time minus (a)'s; node s: minus (b)'s, the style node alone "
        "where it reads k1 as (b) does (a style that reads only Mean runs less of the descriptor "
        "and can come out below (b)); range s: max - min of the row's timed renders; % frame: added s / the "
        "production frame. Material form: styled minus plain render, medians, at the material "
        "part's size (its table above)")
    for s, added in rows:
        share = added / prod if prod else float("nan")
        log("goal: the deferred %s adds <= 5 %% to a %dx%d Cycles frame at %d samples: "
            "%+.1f %% -> %s%s" % (setup.deferred_label(s), W, H, args.production_samples,
                                  100 * share, "met" if share <= 0.05 else "NOT met",
                                  "" if (W, H) == (1920, 1080) else " (not the goal's size)"))
    if prod:
        log("(not in the goal's figure: the passes' own cost, %+.1f %% of the frame at %d samples, "
            "%s)" % (100 * (prod - prod_plain) / prod, args.production_samples,
                     "extrapolated, so noisy" if args.production_percentage != 100 else "rendered"))
    return m


def material_added_of(results, engines):
    """{(engine, style id): (added ms, added fraction)} of the material part's rows."""
    label_to_id = {materials.style_by_id(s[0])[1]["label"]: s[0] for s in materials.styles()}
    out = {}
    for engine in engines:
        for label, _osl, tp, ts, _warm in results.get(engine, []):
            mp, ms = median(tp), median(ts)
            out[(engine, label_to_id.get(label, label))] = (ms - mp, ms / mp - 1)
    return out


def material_part(args, engines, style_ids, backends, resolution, software):
    """The prepass and the material styles per engine; prints their tables."""
    scene = build_scene(resolution, args.percentage, args.samples)
    w = resolution[0] * args.percentage // 100
    h = resolution[1] * args.percentage // 100
    log()
    log("material styles: turntable demo, frame 1, %dx%d (%d%% of %dx%d), %d samples, "
        "median of %d" % (w, h, args.percentage, resolution[0], resolution[1], args.samples,
                          args.repeats))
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
    return results, material_added_of(results, engines), "%dx%d, %d spp" % (w, h, args.samples)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", default="CYCLES,EEVEE",
                    help="comma-separated: CYCLES, EEVEE (empty: skip the material part and "
                         "the prepass)")
    ap.add_argument("--styles", default="", help="comma-separated style ids (default: all)")
    ap.add_argument("--repeats", type=int, default=3, help="timed renders of each kind (median)")
    ap.add_argument("--percentage", type=int, default=50, help="resolution percentage")
    ap.add_argument("--resolution", default="640x480", help="WxH before the percentage")
    ap.add_argument("--samples", type=int, default=16, help="render samples, both engines")
    ap.add_argument("--iterations", type=int, default=10, help="descriptor diffusion iterations")
    ap.add_argument("--backends", default="NUMPY,GPU",
                    help="descriptor backends timed in the prepass (NUMPY, GPU)")
    ap.add_argument("--deferred", default=None,
                    help="comma-separated deferred style keys (default: all this Blender "
                         "supports; empty: skip the deferred part)")
    ap.add_argument("--deferred-resolution", default="1920x1080",
                    help="the deferred part's frame (at 100 %%), WxH")
    ap.add_argument("--deferred-samples", type=int, default=1,
                    help="render samples of the renders that time the compositor")
    ap.add_argument("--production-samples", type=int, default=128,
                    help="Cycles samples of the production frame the %% column divides by")
    ap.add_argument("--production-percentage", type=int, default=25,
                    help="size of the production renders, %% of --deferred-resolution "
                         "(100: render the production frame itself, no extrapolation)")
    ap.add_argument("--deferred-denoise", action="store_true",
                    help="keep Cycles' denoiser on in the deferred part (default off)")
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
    try:
        (args.deferred_resolution,) = _machine.parse_sizes(args.deferred_resolution)
        assert min(args.deferred_resolution) > 0
    except (ValueError, AssertionError):
        ap.error("--deferred-resolution must be WxH, e.g. 1920x1080")
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    if not 1 <= args.production_percentage <= 100:
        ap.error("--production-percentage must be 1 to 100")
    if not 1 <= args.deferred_samples <= args.production_samples:
        ap.error("need 1 <= --deferred-samples <= --production-samples")
    known = [s[0] for s in materials.styles()]
    style_ids = [s.strip().upper() for s in args.styles.split(",") if s.strip()] or known
    bad = [s for s in style_ids if s not in known]
    if bad:
        ap.error("unknown style(s) %s; choose from %s" % (", ".join(bad), ", ".join(known)))
    backends = [b.strip().upper() for b in args.backends.split(",") if b.strip()]
    from expressive_addon.blender.compositor import setup
    supported = [k for k in setup.DEFERRED_GROUPS if setup.deferred_supported(k)]
    unsupported = [k for k in setup.DEFERRED_GROUPS if k not in supported]
    if args.deferred is None:
        deferred = supported
    else:
        deferred = [s.strip().upper() for s in args.deferred.split(",") if s.strip()]
        bad = [s for s in deferred if s not in setup.DEFERRED_GROUPS]
        if bad:
            ap.error("unknown deferred style(s) %s; choose from %s" % (
                ", ".join(bad), ", ".join(setup.DEFERRED_GROUPS)))
        skipped = [s for s in deferred if s not in supported]
        deferred = [s for s in deferred if s in supported]
        unsupported = skipped

    gl, software = gl_description()
    log("shading benchmark (benchmarks/shading.py %s)" % " ".join(
        sys.argv[1:] if argv is None else argv))
    log("machine: %d CPUs (%s), %s %s, load average %s; Blender %s, Python %s, NumPy %s" % (
        os.cpu_count(), cpu_model(), platform.system(), platform.machine(),
        _machine.load_average(), bpy.app.version_string, platform.python_version(),
        np.__version__))
    log("GL: %s%s" % (gl, {True: " -- SOFTWARE rasteriser: EEVEE and the raster run on the CPU",
                           False: " (hardware)", None: ""}[software]))

    material_added, material_size = {}, "not run"
    if engines:
        _results, material_added, material_size = material_part(
            args, engines, style_ids, backends, resolution, software)
    if args.deferred is None or deferred:
        if unsupported:
            log()
            log("deferred style(s) not timed, not supported on Blender %s: %s" % (
                bpy.app.version_string, ", ".join(unsupported)))
        if deferred:
            bench_deferred(args, deferred, material_added, material_size)


if __name__ == "__main__":
    main()
