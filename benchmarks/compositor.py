"""The compositor path's added render time beside the Python path and Freestyle.

Run (from the repository root, with a bpy-module Python)::

    python benchmarks/compositor.py [--size 1920x1080] [--triangles 100000]
                                    [--iterations 10,30] [--devices CPU,GPU] [--repeat 3]

Scene: the blob of ``benchmarks/lines.py`` (a sphere with two octaves of
relief) at about 100k triangles, a perspective camera, a sun, a grey
world; Cycles CPU at 1 sample, so the render itself is short and the
compositor's share shows. Every time is a median over ``--repeat``
renders after an untimed one, in this order, all in one process:

* the render without a compositor tree (the baseline);
* Set Up Expressive Compositing with no line layer: the descriptor alone
  at each iteration count; then with one contour layer (ink, 3 px) at the
  first iteration count (Blender 5.x: 4.5 has no compositor lines);
  each on every compositor device (``scene.render.compositor_device``).
  In every row the descriptor's k1 is mixed into the image by a factor of
  0, since the compositor skips what no output reads (a contour layer
  alone reads only the descriptor's silhouettes, and costs less);
* the Python path on the same frame's passes: ``core.descriptor.compute``
  and one contour layer of ``core.line_layers.render_layer``;
* Freestyle's added time: the same render with ``use_freestyle`` on.

Printed: added seconds over the baseline, and ratios to the Python path and
to Freestyle.

``--presets`` (issue 18) measures instead every shipped preset, set up for
compositing (descriptor, deferred style and all its line layers), at each
``--size`` (e.g. ``1920x1080,3840x2160``): the file is saved and rendered
in a fresh Python that never imports the add-on (what a stock farm worker
runs), and its render time less the same file's without a compositor is
printed beside Freestyle's added time (rendered the same way) and the
Python stage's time for the same descriptor and layers on the frame's
passes, with the number of nodes the compositor evaluates (groups counted
with their contents). The goal for this CPU: descriptor and one line layer at 1080p
and 10 iterations add at most 1.5 s on the CPU device. The GPU device here
is Mesa's software OpenGL (the machine has no GPU): its figures say nothing
of a real GPU.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for p in (ROOT, os.path.join(ROOT, "tests"), os.path.dirname(os.path.abspath(__file__))):
    if p not in sys.path:
        sys.path.insert(0, p)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import _machine  # noqa: E402
import lines as lines_bench  # noqa: E402
import expressive_addon  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import passes
from expressive_addon.blender.compositor import groups, setup
from expressive_addon.blender.nodes import node_builder
from expressive_addon.core import descriptor, line_layers  # noqa: E402


def render(scene, repeat):
    times = []
    for i in range(repeat + 1):
        with _machine.quiet_stdout():
            t0 = time.perf_counter()
            bpy.ops.render.render()
            dt = time.perf_counter() - t0
        if i:
            times.append(dt)
    return statistics.median(times)


def configure(scene, iterations, layers):
    if setup.is_set_up(scene):
        setup.remove(scene)
    st = scene.expressive
    st.descriptor_scale = 0.0
    st.iterations = iterations
    st.line_layers.clear()
    for kind in layers:
        layer = st.line_layers.add()
        layer.kind = kind
        layer.size = 3.0
        layer.strong = 0.0
        layer.min_length = 0.0
    res = setup.setup(scene)
    if True:
        # A contour layer reads only the descriptor's silhouettes, and the compositor skips
        # what no output reads: mix the image with itself by a factor of 0 x k1, so that the
        # whole descriptor runs in every row.
        tree, d = res["tree"], res["descriptor"]
        out = compat.compositor_output(tree)
        src = out.inputs[0].links[0].from_socket
        zero = tree.nodes.new('ShaderNodeMath')
        zero.operation = 'MULTIPLY'
        tree.links.new(d.outputs["k1"], zero.inputs[0])
        zero.inputs[1].default_value = 0.0
        mix = tree.nodes.new('ShaderNodeMix')
        mix.data_type = 'RGBA'
        tree.links.new(zero.outputs[0], mix.inputs["Factor"])
        tree.links.new(src, mix.inputs[6])
        tree.links.new(src, mix.inputs[7])
        tree.links.new(mix.outputs[2], out.inputs[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--triangles", type=int, default=100000)
    ap.add_argument("--iterations", default="10,30")
    ap.add_argument("--devices", default="CPU,GPU")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--presets", action="store_true",
                    help="every shipped preset through a saved file rendered without the add-on")
    args = ap.parse_args(argv)
    if args.presets:
        return presets_main(args)
    (W, H), = _machine.parse_sizes(args.size)
    iters = [int(i) for i in args.iterations.split(",")]
    devices = args.devices.split(",")
    print("Blender %s, numpy %s, %d CPUs (%s), load %s; %dx%d, Cycles CPU 1 sample, medians of %d"
          % (bpy.app.version_string, np.__version__, os.cpu_count(), _machine.cpu_model(),
             _machine.load_average(), W, H, args.repeat))
    expressive_addon.register()
    try:
        with _machine.quiet_stdout():
            scene, blobs = lines_bench.build_scene([args.triangles])
        lines_bench.show(blobs, 0)
        scene.render.resolution_x, scene.render.resolution_y = W, H
        scene.render.resolution_percentage = 100
        print("mesh: %d triangles" % blobs[0][1])
        base = render(scene, args.repeat)
        print("baseline render (no compositor): %.3f s" % base)

        # the Python path on the same frame
        with _machine.quiet_stdout():
            p = passes.render_passes(scene, samples=1)
        py = {}
        for it in iters:
            t0 = time.perf_counter()
            d = descriptor.compute(p.normal, p.depth, foreshortening=0.4, iterations=it)
            py[("descriptor", it)] = time.perf_counter() - t0
        spec = line_layers.LayerSpec(name="c", kind="contour", size=3.0, strong=0.0, min_length=0.0)
        inp = line_layers.FrameInputs(depth=p.depth, normal=p.normal, descriptor=d)
        t0 = time.perf_counter()
        line_layers.render_layer(spec, inp)
        py["contour"] = time.perf_counter() - t0

        rows = []
        for dev in devices:
            scene.render.compositor_device = dev
            for it in iters:
                configure(scene, it, [])
                rows.append((dev, "descriptor, %d iterations" % it, render(scene, args.repeat) - base,
                             py[("descriptor", it)]))
            if groups.lines_supported():
                configure(scene, iters[0], ["contour"])
                rows.append((dev, "descriptor %d + 1 contour layer" % iters[0],
                             render(scene, args.repeat) - base,
                             py[("descriptor", iters[0])] + py["contour"]))
            setup.remove(scene)
        tree = compat.compositor_tree(scene)
        if tree is not None and compat.IS_5:
            scene.compositing_node_group = None
        elif tree is not None:
            scene.use_nodes = False
        scene.render.use_freestyle = True
        fs = render(scene, args.repeat) - base
        scene.render.use_freestyle = False
    finally:
        expressive_addon.unregister()

    print()
    print("%-5s %-34s %10s %10s %8s %8s" % ("dev", "compositor", "added s", "python s", "/python",
                                            "/FS"))
    for dev, what, added, pyt in rows:
        print("%-5s %-34s %10.3f %10.3f %8.2f %8.2f" % (dev, what, added, pyt, added / pyt, added / fs))
    print("Freestyle added (default line set): %.3f s" % fs)
    goal = [r for r in rows if r[0] == "CPU" and "layer" in r[1]]
    if goal:
        added = goal[0][2]
        print("goal: descriptor + 1 layer at %dx%d, %d iterations, CPU device <= 1.5 s: %.3f s -> %s"
              % (W, H, iters[0], added, "met" if added <= 1.5 else "NOT met"))


_RENDER = """
import sys, time, statistics, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
n = int(sys.argv[2])
t = []
for i in range(n + 1):
    t0 = time.perf_counter()
    bpy.ops.render.render()
    if i:
        t.append(time.perf_counter() - t0)
print("EXPRESSIVE_TIME %.4f" % statistics.median(t))
print("ADDON_LOADED", "expressive_addon" in sys.modules)
"""


def _render_without_addon(blend, repeat, tmp):
    import subprocess
    script = os.path.join(tmp, "render.py")
    with open(script, "w") as fh:
        fh.write(_RENDER)
    env = dict(os.environ, PYTHONPATH="")
    r = subprocess.run([sys.executable, script, blend, str(repeat)], capture_output=True, text=True,
                       cwd=tmp, env=env, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(r.stdout[-1500:] + r.stderr[-1500:])
    if "ADDON_LOADED False" not in r.stdout:
        raise RuntimeError("the add-on was imported in the render process")
    return float(r.stdout.split("EXPRESSIVE_TIME")[1].split()[0])


def presets_main(args):
    import tempfile
    from expressive_addon.blender.pipeline import presets as bl_presets
    from expressive_addon.core import presets as core_presets
    from expressive_addon.blender.descriptor import descriptor_frames
    sizes = _machine.parse_sizes(args.size)
    print("Blender %s, numpy %s, %d CPUs (%s), load %s; Cycles CPU 1 sample, CPU compositor device, "
          "medians of %d, rendered in a process without the add-on"
          % (bpy.app.version_string, np.__version__, os.cpu_count(), _machine.cpu_model(),
             _machine.load_average(), args.repeat))
    folder = os.path.join(ROOT, "expressive_addon", "presets")
    files = sorted(f for f in os.listdir(folder) if f.endswith(".json"))
    expressive_addon.register()
    rows = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for (W, H) in sizes:
                with _machine.quiet_stdout():
                    bpy.ops.wm.read_factory_settings(use_empty=True)
                    scene, blobs = lines_bench.build_scene([args.triangles])
                lines_bench.show(blobs, 0)
                scene.render.resolution_x, scene.render.resolution_y = W, H
                scene.render.resolution_percentage = 100
                scene.render.compositor_device = 'CPU'
                plain = os.path.join(tmp, "plain.blend")
                bpy.ops.wm.save_as_mainfile(filepath=plain, copy=True)
                base = _render_without_addon(plain, args.repeat, tmp)
                scene.render.use_freestyle = True
                fsb = os.path.join(tmp, "freestyle.blend")
                bpy.ops.wm.save_as_mainfile(filepath=fsb, copy=True)
                fs = _render_without_addon(fsb, args.repeat, tmp) - base
                scene.render.use_freestyle = False
                with _machine.quiet_stdout():
                    p = passes.render_passes(scene, samples=1)
                print("%dx%d, %d triangles: baseline %.2f s, Freestyle adds %.2f s"
                      % (W, H, blobs[0][1], base, fs), flush=True)
                for f in files:
                    preset = core_presets.load(os.path.join(folder, f))
                    if setup.is_set_up(scene):
                        setup.remove(scene)
                    setup.setup(scene)
                    bl_presets.apply(scene, preset, form='DEFERRED')
                    setup.setup(scene)
                    tree = compat.compositor_tree(scene)
                    nodes = node_builder.evaluated_nodes(tree)
                    blend = os.path.join(tmp, "preset.blend")
                    bpy.ops.wm.save_as_mainfile(filepath=blend, copy=True)
                    added = _render_without_addon(blend, args.repeat, tmp) - base
                    # the Python stage on the same passes: the descriptor and every layer
                    st = descriptor_frames.DescriptorSettings.from_scene(scene)
                    t0 = time.perf_counter()
                    d = descriptor.compute(p.normal, p.depth, foreshortening=st.foreshortening,
                                           iterations=st.iterations_for(H))
                    rgb = np.clip(p.beauty[..., :3], 0, 1)
                    inp = line_layers.FrameInputs(depth=p.depth, normal=p.normal, descriptor=d,
                                                  luminance=rgb, color=rgb)
                    for spec in preset.lines:
                        line_layers.render_layer(spec, inp)
                    py = time.perf_counter() - t0
                    rows.append((W, H, preset.name, len(preset.lines), nodes, added, fs, py))
                    print("%-28s %dx%d layers %d nodes %5d added %6.2f s  Freestyle %5.2f s  x%.2f  "
                          "python %5.2f s" % (preset.name, W, H, len(preset.lines), nodes, added, fs,
                                              added / fs if fs > 0 else float("nan"), py), flush=True)
                setup.remove(scene)
    finally:
        expressive_addon.unregister()
    print()
    print("goals (1080p): every preset adds at most 2x Freestyle; at most 1,500 nodes")
    for W, H, name, nl, nodes, added, fs, py in rows:
        print("  %-28s %dx%d: %s, %s" % (name, W, H,
                                        "time met" if added <= 2 * fs else "time NOT met (%.1fx)" % (added / fs),
                                        "nodes met" if nodes <= 1500 else "nodes NOT met (%d)" % nodes))


if __name__ == "__main__":
    main()
