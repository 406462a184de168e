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
to Freestyle. The goal for this CPU: descriptor and one line layer at 1080p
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
    args = ap.parse_args(argv)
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


if __name__ == "__main__":
    main()
