"""Timing and memory of the view-centred curvature descriptor (thesis 4.3).

Run: ``python benchmarks/descriptor.py [--repeat N] [--workers K]``

Scene: three overlapping spheres in front of a bumpy plane that fills the
frame (synthetic orthographic maps, float32). For each size and iteration
count it prints

* ms      best wall time of ``descriptor.compute`` over the repeats;
* ms/MP/it  (ms(I) - ms(0)) / megapixels / I: the cost of one diffusion step;
* x copy  ms divided by one ``np.copyto`` of a (2, H, W) float32 array (the
          gradient's size) timed in the same run: a bandwidth floor;
* cpu ms  (``--scales``) best CPU time of the process per call (user +
          system, all threads): on a machine other jobs share it moves less
          than the wall time;
* peak MB tracemalloc peak of NumPy allocations during one call (inputs not
          counted).
"""

import argparse
import os
import sys
import time
import tracemalloc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

try:
    import resource  # noqa: E402
except ImportError:         # not on Windows: no CPU times there
    resource = None

from expressive_addon.core import descriptor  # noqa: E402


def scene(h, w):
    """Normals and depth of three spheres over a bumpy plane, float32."""
    row, col = np.mgrid[0:h, 0:w].astype(np.float32)
    s = min(h, w)
    x, y = col - w / 2, h / 2 - row
    k = np.float32(2 * np.pi / (s / 20))
    amp = np.float32(0.15) / k
    nx = -amp * k * np.cos(k * x) * np.sin(k * y)
    ny = -amp * k * np.sin(k * x) * np.cos(k * y)
    nz = np.ones_like(x)
    depth = np.full((h, w), 10.0 * s, np.float32) - amp * np.sin(k * x) * np.sin(k * y)
    for cx, cy, r, d0 in ((-0.2, 0.0, 0.3, 4.0), (0.15, 0.1, 0.25, 3.0), (0.05, -0.2, 0.2, 2.0)):
        cx, cy, r, d0 = cx * s, cy * s, r * s, d0 * s
        dx, dy = x - cx, y - cy
        z2 = r * r - dx * dx - dy * dy
        m = z2 > 0
        z = np.sqrt(np.maximum(z2, 0))
        dep = d0 - z
        m &= dep < depth
        nx[m], ny[m], nz[m] = dx[m] / r, dy[m] / r, z[m] / r
        depth[m] = dep[m]
    n = np.stack([nx, ny, nz], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n, depth


def best(fn, repeat):
    fn()
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t) * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--workers", type=int, default=None,
                    help="threads for compute (default: its own choice)")
    ap.add_argument("--scales", action="store_true",
                    help="instead: the multiscale and explicit forms at 0.25-3 %% of the height, "
                         "1080p and 2160p (issue 18)")
    ap.add_argument("--no-explicit", action="store_true",
                    help="with --scales: skip the explicit form (minutes at large scales)")
    ap.add_argument("--fidelity", action="store_true",
                    help="instead: the multiscale form against the explicit one on the relief, wavy "
                         "and scan demos rendered here (needs a bpy Python)")
    ap.add_argument("--size", default="1920x1080", help="with --fidelity: the render size")
    args = ap.parse_args()
    if args.scales:
        return scales(args)
    if args.fidelity:
        return fidelity(args)
    kw = {} if args.workers is None else {"workers": args.workers}
    print(f"numpy {np.__version__}, python {sys.version.split()[0]}, "
          f"{os.cpu_count()} CPUs, workers {args.workers or 'default'}, best of {args.repeat}")
    print(f"{'size':>10} {'iter':>5} {'ms':>8} {'ms/MP/it':>9} {'x copy':>7} {'peak MB':>8}")
    for w, h in ((800, 600), (1920, 1080)):
        n, depth = scene(h, w)
        src = np.ones((2, h, w), np.float32)
        dst = np.empty_like(src)
        t_copy = best(lambda: np.copyto(dst, src), args.repeat * 4)
        mp = h * w / 1e6
        t0 = None
        for it in (0, 10, 30):
            t = best(lambda: descriptor.compute(n, depth, iterations=it, **kw), args.repeat)
            tracemalloc.start()
            tracemalloc.reset_peak()
            descriptor.compute(n, depth, iterations=it, **kw)
            peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
            tracemalloc.stop()
            if it == 0:
                t0 = t
                per = "-"
            else:
                per = f"{(t - t0) / mp / it:.2f}"
            print(f"{w:>5}x{h:<4} {it:>5} {t:>8.1f} {per:>9} {t / t_copy:>7.1f} {peak:>8.0f}")
        print(f"{'':>10} copyto (2,{h},{w}) float32: {t_copy:.2f} ms")


def best_cpu(fn, repeat):
    """(best wall ms, best CPU ms of this process, user + system) over the
    repeats, after one warm-up call. CPU time counts every thread, so on a
    machine shared with other jobs it moves less than the wall time."""
    def used():
        if resource is None:
            return float("nan")
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        c0 = used()
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(used() - c0)
    return min(wall) * 1e3, min(cpu) * 1e3


def scales(args):
    """Descriptor time at scales given as fractions of the frame height: the
    multiscale form (the default) beside the explicit one and np.copyto, and
    the multiscale plan's levels and steps; then the 2160p / 1080p ratio and
    the issue 18 goals (1080p within 200 ms at every scale, 2160p within 4.5
    times 1080p)."""
    from expressive_addon.core import multiscale
    kw = {} if args.workers is None else {"workers": args.workers}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"numpy {np.__version__}, {os.cpu_count()} CPUs, workers {args.workers or 'default'}, "
          f"best of {args.repeat}, load average {load:.2f} at the start")
    print(f"{'size':>10} {'scale':>6} {'N':>6} {'levels':>6} {'steps':>5} {'multi ms':>9} "
          f"{'cpu ms':>7} {'explicit ms':>11} {'x copy':>7}")
    times = {}
    for w, h in ((1920, 1080), (3840, 2160)):
        n, depth = scene(h, w)
        src = np.ones((2, h, w), np.float32)
        dst = np.empty_like(src)
        t_copy = best(lambda: np.copyto(dst, src), args.repeat * 4)
        for scale in (0.0025, 0.005, 0.01, 0.02, 0.03):
            N = descriptor.iterations_for_scale(scale, h)
            pl = multiscale.plan(N, shape=(h, w))
            tm, cm = best_cpu(lambda: descriptor.compute(n, depth, iterations=N, **kw), args.repeat)
            times[h, scale] = tm
            te = float("nan")
            if not args.no_explicit:
                te = best(lambda: descriptor.compute(n, depth, iterations=N, method="explicit", **kw), 0)
            print(f"{w:>5}x{h:<4} {scale * 100:>5.2f}% {N:>6} {pl.levels:>6} {pl.steps:>5} {tm:>9.0f} "
                  f"{cm:>7.0f} {te:>11.0f} {tm / t_copy:>7.0f}", flush=True)
        print(f"{'':>10} copyto (2,{h},{w}) float32: {t_copy:.2f} ms")
    ratio = [times[2160, s] / times[1080, s] for s in (0.0025, 0.005, 0.01, 0.02, 0.03)]
    worst = max(times[1080, s] for s in (0.0025, 0.005, 0.01, 0.02, 0.03))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"2160p / 1080p: {min(ratio):.2f}-{max(ratio):.2f}x; load average {load:.2f} at the end")
    print(f"goal: 1080p <= 200 ms at every scale: {worst:.0f} ms, {'met' if worst <= 200 else 'not met'}; "
          f"2160p <= 4.5x 1080p: {max(ratio):.2f}x, {'met' if max(ratio) <= 4.5 else 'not met'}")


def fidelity(args):
    """k1 and k2 of the multiscale form against the explicit one at the same
    reach (relative L2 over valid pixels), the sign agreement of the mean
    curvature where |H| is above its median, and both times, on the demos'
    passes (Cycles, 1 sample) at 0.5, 0.8 and 1.2 % of the height."""
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from bpy_scenes import reset
    from demo_blend import build_demos
    from expressive_addon.blender.passes_io import passes
    W, H = (int(v) for v in args.size.lower().split("x"))
    print(f"numpy {np.__version__}, {os.cpu_count()} CPUs; demos at {W}x{H}, foreshortening 0.4")
    print(f"{'demo':>7} {'scale':>6} {'N':>5} {'k1 err':>7} {'k2 err':>7} {'sign H':>7} "
          f"{'multi s':>8} {'explicit s':>10}")
    for demo in ("relief", "wavy", "scan"):
        sc = reset()
        getattr(build_demos, "build_" + demo)(sc)
        sc.render.engine = 'CYCLES'
        sc.render.resolution_x, sc.render.resolution_y = W, H
        sc.render.resolution_percentage = 100
        p = passes.render_passes(sc, samples=1)
        for scale in (0.005, 0.008, 0.012):
            N = descriptor.iterations_for_scale(scale, H)
            t0 = time.perf_counter()
            ref = descriptor.compute(p.normal, p.depth, foreshortening=0.4, iterations=N, method="explicit")
            te = time.perf_counter() - t0
            t0 = time.perf_counter()
            m = descriptor.compute(p.normal, p.depth, foreshortening=0.4, iterations=N)
            tm = time.perf_counter() - t0
            v = ref.valid
            err = [float(np.sqrt(((getattr(m, k) - getattr(ref, k))[v] ** 2).sum()
                                 / max((getattr(ref, k)[v] ** 2).sum(), 1e-30))) for k in ("k1", "k2")]
            big = v & (np.abs(ref.mean) > np.median(np.abs(ref.mean[v])))
            sign = float((np.sign(m.mean[big]) == np.sign(ref.mean[big])).mean())
            print(f"{demo:>7} {scale * 100:>5.1f}% {N:>5} {err[0]:>7.3f} {err[1]:>7.3f} {sign:>7.4f} "
                  f"{tm:>8.2f} {te:>10.2f}", flush=True)
    print("goals: k1, k2 within 5 % on wavy and relief; sign of H on >= 97 % of the scan's pixels")


if __name__ == "__main__":
    main()
