"""Timing of one line layer in pure NumPy (thesis chapters 7-8).

Run: ``python benchmarks/lines_core.py [--repeat N] [--sizes 1024x768,1920x1080]
[--iterations 0,10,30] [--kinds contour,ridge] [--modes ink,pencil]
[--workers K] [--cpu]``

Scene (synthetic, float32): three spheres in front of a plane carrying
overlapping bumps and concentric rings; the spheres' outlines against the
plane and the frame's background strip are silhouettes. Normals and depth are
analytic; the ridge kind reads a view-centred descriptor computed once per
size (untimed: it belongs to the shading prepass, see
``benchmarks/descriptor.py``).

For each size, kind and diffusion iteration count it prints the median wall
time (ms) over ``--repeat`` runs of each stage:

* features     ``lines.features(kind, iterations=I)`` (diffusion included;
               ridges ignore I, their scale is the descriptor's);
* singularity  ``lines.singularity(theta, depth=...)``;
* profiles     ``lines.extract_profiles(h, theta, gamma)``;
* render MODE  ``brushes.render(profiles, MODE, footprint='disk', size=10)``;
* layer MODE   the sum of the four: one full line layer.

It also prints the diffusion alone (``descriptor.diffuse`` on the first-order
field with the same thread count, the part of ``features`` that
``lines.py`` does not own) and the number of active (splatted) ink pixels.

``--workers K`` passes ``workers=K`` to features, singularity and
extract_profiles (default: their own default, all cores; versions without
the keyword ignore it). ``--cpu`` reports process CPU time (all threads)
instead of wall time: steadier on a shared machine, but it counts both
cores when threads run.
"""

import argparse
import inspect
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from expressive_addon.core import brushes, descriptor, lines  # noqa: E402


def scene(h, w):
    """Camera-space normals (H, W, 3) and depth (H, W) of three spheres over a
    plane with bumps and rings; the top strip of the frame is background."""
    row, col = np.mgrid[0:h, 0:w].astype(np.float64)
    s = min(h, w)
    x, y = col - w / 2, h / 2 - row
    # height field z(x, y) of the plane: gaussian bumps + ringed ripples
    z = np.zeros((h, w))
    zx = np.zeros((h, w))
    zy = np.zeros((h, w))
    for cx, cy, r, a in ((-0.5, 0.3, 0.18, 0.08), (0.45, -0.25, 0.22, -0.06),
                         (0.6, 0.3, 0.12, 0.05), (-0.35, -0.3, 0.15, 0.07)):
        cx, cy, r, a = cx * s, cy * s, r * s, a * s
        dx, dy = x - cx, y - cy
        g = a * np.exp(-(dx * dx + dy * dy) / (2 * r * r))
        z += g
        zx += -g * dx / (r * r)
        zy += -g * dy / (r * r)
    for cx, cy, per, a in ((0.1, 0.35, 0.06, 0.01), (-0.6, -0.1, 0.05, 0.008)):
        cx, cy, per, a = cx * s, cy * s, per * s, a * s
        dx, dy = x - cx, y - cy
        rr = np.hypot(dx, dy) + 1e-9
        k = 2 * np.pi / per
        env = np.exp(-rr / (3 * per))
        z += a * env * np.cos(k * rr)
        dz = a * env * (-k * np.sin(k * rr) - np.cos(k * rr) / (3 * per))
        zx += dz * dx / rr
        zy += dz * dy / rr
    nx, ny, nz = -zx, -zy, np.ones_like(zx)
    depth = 10.0 * s - z
    for cx, cy, r, d0 in ((-0.2, 0.0, 0.3, 4.0), (0.15, 0.1, 0.25, 3.0), (0.05, -0.2, 0.2, 2.0)):
        cx, cy, r, d0 = cx * s, cy * s, r * s, d0 * s
        dx, dy = x - cx, y - cy
        z2 = r * r - dx * dx - dy * dy
        m = z2 > 0
        zz = np.sqrt(np.maximum(z2, 0))
        dep = d0 - zz
        m &= dep < depth
        nx[m], ny[m], nz[m] = dx[m] / r, dy[m] / r, zz[m] / r
        depth[m] = dep[m]
    depth[: h // 12] = np.inf           # background strip: silhouettes
    n = np.stack([nx, ny, nz], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(np.float32), depth.astype(np.float32)


CLOCK = time.perf_counter


def median_ms(fn, repeat):
    t = []
    out = None
    for _ in range(repeat):
        t0 = CLOCK()
        out = fn()
        t.append(CLOCK() - t0)
    return statistics.median(t) * 1e3, out


def takes_workers(fn):
    return "workers" in inspect.signature(fn).parameters


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per stage (median)")
    ap.add_argument("--sizes", default="1024x768,1920x1080")
    ap.add_argument("--iterations", default="0,10,30")
    ap.add_argument("--kinds", default="contour,ridge")
    ap.add_argument("--modes", default="ink,pencil")
    ap.add_argument("--footprint", default="disk")
    ap.add_argument("--size", type=float, default=10.0, help="footprint size in pixels")
    ap.add_argument("--workers", type=int, default=None, help="threads (default: library default)")
    ap.add_argument("--cpu", action="store_true", help="process CPU time instead of wall time")
    args = ap.parse_args()
    global CLOCK
    if args.cpu:
        CLOCK = time.process_time
    wk = {} if args.workers is None else {"workers": args.workers}

    def kw_for(fn):
        return wk if takes_workers(fn) else {}
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]
    its = [int(v) for v in args.iterations.split(",")]
    kinds = args.kinds.split(",")
    modes = args.modes.split(",")
    print(f"numpy {np.__version__}, python {sys.version.split()[0]}, {os.cpu_count()} CPUs, "
          f"median of {args.repeat} ({'CPU' if args.cpu else 'wall'} ms), "
          f"footprint {args.footprint} {args.size:g} px, workers {args.workers or 'default'}")
    cols = ["features", "singularity", "profiles"] + [f"render {m}" for m in modes] \
        + [f"layer {m}" for m in modes]
    print(f"{'size':>10} {'kind':>8} {'it':>3} " + " ".join(f"{c:>13}" for c in cols)
          + f" {'diffuse':>8} {'active':>8}")
    for w, h in sizes:
        n, depth = scene(h, w)
        desc = descriptor.compute(n, depth, iterations=10)
        for kind in kinds:
            for it in its:
                if kind in ("ridge", "valley") and it != its[0]:
                    continue        # iterations are ignored: same numbers
                fkw = dict(depth=depth, normal=n, descriptor=desc, iterations=it,
                           **kw_for(lines.features))
                t_f, (hh, th) = median_ms(lambda: lines.features(kind, **fkw), args.repeat)
                skw = kw_for(lines.singularity)
                t_s, gamma = median_ms(lambda: lines.singularity(th, depth=depth, **skw),
                                       args.repeat)
                pkw = kw_for(lines.extract_profiles)
                t_p, prof = median_ms(lambda: lines.extract_profiles(hh, th, gamma, **pkw),
                                      args.repeat)
                hs = float(np.percentile(prof.height[prof.valid], 90)) if prof.valid.any() else 1.0
                t_r = []
                active = 0
                for m in modes:
                    kw = dict(height_scale=hs) if m == "pencil" else {}
                    t, _ = median_ms(lambda: brushes.render(
                        prof, m, footprint=args.footprint, size=args.size, **kw), args.repeat)
                    t_r.append(t)
                    if m == modes[0]:
                        active = int((brushes.weights(prof, m, **kw) > 1e-3).sum())
                t_d = 0.0
                if it > 0 and kind not in ("ridge", "valley"):
                    g = np.ones((2, h, w), np.float32)
                    c = np.ones((h, w), np.float32)
                    dw = descriptor._resolve_workers(args.workers, h, w) \
                        if takes_workers(lines.features) else 1
                    t_d, _ = median_ms(lambda: descriptor.diffuse(g, c, it, workers=dw), args.repeat)
                base = t_f + t_s + t_p
                row = [t_f, t_s, t_p] + t_r + [base + t for t in t_r]
                print(f"{w:>5}x{h:<4} {kind:>8} {it:>3} " + " ".join(f"{v:>13.0f}" for v in row)
                      + f" {t_d:>8.0f} {active:>8}", flush=True)


if __name__ == "__main__":
    main()
