# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m expressive_addon lines``: implicit-brush lines on pass sequences from any renderer.

No Blender scene is needed (thesis 8.2, compositing packages): give a beauty
image sequence alone (luminance edges, fig. 8.9: plain photographs or video
frames) and/or normal and depth EXR sequences (contours, surface edges, and
with both, ridges, valleys and inflections through the descriptor)::

    python -m expressive_addon lines --beauty shot/beauty.####.exr \\
        --normal shot/normal.####.exr --depth shot/depth.####.exr \\
        --frames 1-48 --output out/ --layer kind=contour,size=3 \\
        --layer kind=ridge,mode=pencil,color=0.4/0.2/0.1

``#`` runs in a path are the frame number, zero-padded to their length (a
path without them is a single image). Conventions: normals in camera space
(x right, y up, z toward the viewer), depth the view-axis distance (inf or 0
on background), as Blender's Normal and Z passes after our export; a
``--passes`` sequence of this add-on's ``passes.####.exr`` files gives all
three. EXR/HDR beauty is taken as scene-linear and shown with the sRGB
transfer function; PNG, JPEG or TIFF as display colours.

Layers: ``--layer`` (repeatable) takes ``key=value`` pairs separated by commas,
with the fields of :class:`core.line_layers.LayerSpec` (colours as r/g/b);
``--layers FILE.json`` a JSON list of such mappings. Values are parsed by
type, never evaluated. Without layers, one layer is chosen from the inputs
(contours with depth, else luminance edges).

Writes ``OUTPUT/lines.####.png`` (and ``lines_<layer>.####.png`` per layer);
with ``--svg`` also ``lines.####.svg`` and ``lines_<layer>.####.svg`` (the
lines traced as vectors, :mod:`core.trace`); existing frames are kept unless
``--overwrite``. Exit codes: 0 done, 2 bad
input (nothing written), 1 a frame failed (finished frames kept).
"""

import glob
import json
import os
import re
import time

import numpy as np

from .core import brushes
from .core import descriptor as core_descriptor
from .core.line_layers import FrameInputs, LayerSpec, needs

_HASHES = re.compile(r"#+")
_FIELDS = LayerSpec.__dataclass_fields__


class BadInput(Exception):
    pass


def add_parser(sub, frames_type):
    p = sub.add_parser(
        "lines", help="draw implicit-brush lines on image / pass sequences (no .blend needed)",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--beauty", metavar="PATH", help="colour image (sequence): background, "
                   "luminance edges, colour from render")
    p.add_argument("--normal", metavar="PATH", help="camera-space normal EXR (sequence)")
    p.add_argument("--depth", metavar="PATH", help="view-axis depth EXR (sequence)")
    p.add_argument("--passes", metavar="PATH", help="this add-on's passes.####.exr sequence "
                   "(normal, depth and beauty in one file)")
    p.add_argument("--frames", type=frames_type, default=None,
                   help="frames: N, A-B or a comma list; default: every frame found on disk")
    p.add_argument("--output", "-o", required=True, metavar="DIR", help="output folder")
    p.add_argument("--layer", action="append", default=[], metavar="KEY=VALUE,...",
                   help="a line layer, e.g. kind=contour,mode=ink,size=3,color=0/0/0 (repeatable)")
    p.add_argument("--layers", metavar="FILE.json", help="a JSON list of line layers")
    p.add_argument("--background", type=str.upper, choices=("RENDER", "PAPER", "TRANSPARENT"),
                   default=None, help="draw over the beauty (default when given), white paper, "
                   "or transparency")
    p.add_argument("--no-layer-images", action="store_true",
                   help="write only the composited frame, not one image per layer")
    p.add_argument("--overwrite", action="store_true", help="redo frames that exist")
    p.add_argument("--svg", action="store_true",
                   help="also write the lines as vectors: lines_<layer>.####.svg per layer and "
                        "lines.####.svg with every layer (SVG 1.1)")
    p.add_argument("--svg-style", choices=("stroke", "outline"), default="stroke",
                   help="SVG variable width as centre-line paths grouped by width (stroke, "
                        "default) or one filled outline per stroke (outline)")
    return p


# ---------------------------------------------------------------------------
# argument parsing (typed, no eval)

def parse_value(key, text, where):
    if key not in _FIELDS:
        raise BadInput("%s: unknown field %r; known: %s" % (where, key, ", ".join(sorted(_FIELDS))))
    default = _FIELDS[key].default
    text = text.strip()
    try:
        if isinstance(default, bool):
            low = text.lower()
            if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                raise ValueError(text)
            return low in ("1", "true", "yes", "on")
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, tuple):
            return tuple(float(c) for c in text.split("/"))
    except ValueError:
        raise BadInput("%s: %s=%r is not a valid %s" % (
            where, key, text, "r/g/b colour" if isinstance(default, tuple)
            else type(default).__name__)) from None
    return text


def parse_layer(text, where):
    d = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, eq, value = part.partition("=")
        if not eq:
            raise BadInput("%s: %r is not key=value" % (where, part))
        d[key.strip()] = parse_value(key.strip(), value, where)
    try:
        return LayerSpec.from_dict(d, where=where)
    except ValueError as exc:
        raise BadInput(str(exc)) from None


def load_layers_file(path):
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError) as exc:
        raise BadInput("cannot read layers file %r: %s" % (path, exc)) from None
    if isinstance(data, dict):
        data = data.get("lines", data.get("layers"))
    if not isinstance(data, list):
        raise BadInput("%r must hold a JSON list of line layers (or {\"lines\": [...]})" % path)
    out = []
    for i, d in enumerate(data):
        try:
            out.append(LayerSpec.from_dict(d, where="%s: layer %d" % (os.path.basename(path), i + 1)))
        except ValueError as exc:
            raise BadInput(str(exc)) from None
    return out


# ---------------------------------------------------------------------------
# sequences

def frame_file(pattern, frame):
    m = list(_HASHES.finditer(pattern))
    if not m:
        return pattern
    last = m[-1]
    n = len(last.group())
    num = ("%0" + str(n) + "d") % frame if frame >= 0 else "-" + ("%0" + str(n) + "d") % -frame
    return pattern[:last.start()] + num + pattern[last.end():]


def frames_on_disk(pattern):
    m = list(_HASHES.finditer(pattern))
    if not m:
        return None
    last = m[-1]
    rx = re.compile(re.escape(pattern[:last.start()]) + r"(-?\d+)" + re.escape(pattern[last.end():]) + "$")
    found = []
    for path in glob.glob(pattern[:last.start()] + "*" + pattern[last.end():]):
        mm = rx.match(path)
        if mm:
            found.append(int(mm.group(1)))
    return sorted(found)


def _read(path, what):
    from .blender import compat
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(path)
    if buf.has_error or buf.spec().width < 1:
        raise BadInput("cannot read the %s image %r: %s" % (what, path, buf.geterror().strip()))
    a = np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
    names = list(buf.spec().channelnames)
    if a.ndim == 2:
        a = a[:, :, None]
    return a, names


def _pick(a, names, wanted):
    """Channels by name (any case, with or without a layer prefix), else the first ones."""
    low = [n.lower() for n in names]
    for group in wanted:
        idx = []
        for comp in group:
            hit = [i for i, n in enumerate(low) if n == comp or n.endswith("." + comp)]
            if not hit:
                break
            idx.append(hit[0])
        if len(idx) == len(group):
            return a[..., idx]
    n = len(wanted[0])
    if a.shape[2] < n:
        raise BadInput("need %d channels, the image has %d" % (n, a.shape[2]))
    return a[..., :n]


def load_frame(args, frame):
    """The :class:`core.line_layers.FrameInputs` of one frame of the sequences."""
    from .blender.shading import colour
    normal = depth = color = None
    if args.passes:
        path = frame_file(args.passes, frame)
        a, names = _read(path, "passes")
        normal = _pick(a, names, [("normal.x", "normal.y", "normal.z")])
        depth = _pick(a, names, [("depth.z",), ("depth.v",)])[..., 0]
        bt = _pick(a, names, [("beauty.r", "beauty.g", "beauty.b")])
        color = colour.srgb_encode(bt)
    if args.normal:
        a, names = _read(frame_file(args.normal, frame), "normal")
        normal = _pick(a, names, [("x", "y", "z"), ("r", "g", "b")])
    if args.depth:
        a, names = _read(frame_file(args.depth, frame), "depth")
        depth = _pick(a, names, [("z",), ("depth.v",), ("v",), ("y",), ("r",)])[..., 0]
    if args.beauty:
        path = frame_file(args.beauty, frame)
        a, names = _read(path, "beauty")
        rgb = np.repeat(a[..., :1], 3, axis=2) if a.shape[2] < 3 else a[..., :3]
        linear = os.path.splitext(path)[1].lower() in (".exr", ".hdr")
        color = colour.srgb_encode(rgb) if linear else np.clip(rgb, 0, 1)
    shapes = {k: v.shape[:2] for k, v in (("normal", normal), ("depth", depth), ("beauty", color))
              if v is not None}
    if len(set(shapes.values())) > 1:
        raise BadInput("frame %d: the images differ in size: %s" % (
            frame, ", ".join("%s %dx%d" % (k, s[1], s[0]) for k, s in shapes.items())))
    desc = None
    if normal is not None and depth is not None:
        n, d = normal, depth
        desc = lambda: core_descriptor.compute(n, d)  # noqa: E731
    inp = FrameInputs(normal=normal, depth=depth, luminance=color, color=color,
                      descriptor=desc, video=depth is None)
    return inp


def _default_layers(args):
    if args.depth or args.passes:
        return [LayerSpec(name="Contours", kind="contour", size=2.0)]
    # strong 0.8: a pencil line is drawn only where it gets dark somewhere, so texture that
    # stays faint (fur, grain) leaves no specks on photographs
    return [LayerSpec(name="Edges", kind="luminance_edge", mode="pencil", size=2.0, strong=0.8)]


def _check_layers(specs, args):
    have = {"depth": bool(args.depth or args.passes), "normal": bool(args.normal or args.passes),
            "luminance": bool(args.beauty or args.passes)}
    have["descriptor"] = have["depth"] and have["normal"]
    for s in specs:
        missing = [n for n in needs(s.kind) if not have[n]]
        if missing:
            need = {"descriptor": "--normal and --depth", "depth": "--depth",
                    "normal": "--normal", "luminance": "--beauty"}
            raise BadInput("layer %r (%s) needs %s" % (s.name, s.kind,
                                                       " and ".join(need[m] for m in missing)))
        if s.color_source == "RENDER" and not have["luminance"]:
            raise BadInput("layer %r takes its colour from the render: give --beauty" % s.name)
        if s.footprint not in brushes.FOOTPRINTS and not os.path.isfile(s.footprint):
            raise BadInput("layer %r: footprint %r is neither one of %s nor an image file"
                           % (s.name, s.footprint, ", ".join(brushes.FOOTPRINTS)))


def run(args, out, err):
    from .blender.passes_io import export
    from .blender.lines import lines_stage
    try:
        inputs = [p for p in (args.passes, args.beauty, args.normal, args.depth) if p]
        if not inputs:
            raise BadInput("give at least one of --beauty, --normal, --depth or --passes")
        specs = []
        if args.layers:
            specs += load_layers_file(args.layers)
        specs += [parse_layer(t, "--layer %d" % (i + 1)) for i, t in enumerate(args.layer)]
        specs = specs or _default_layers(args)
        _check_layers(specs, args)
        frames = args.frames
        seq = [p for p in inputs if _HASHES.search(p)]
        if frames is None:
            if seq:
                found = frames_on_disk(seq[0])
                if not found:
                    raise BadInput("no file matches %r" % seq[0])
                frames = found
            else:
                frames = [0]
        for f in frames:
            for p in inputs:
                path = frame_file(p, f)
                if not os.path.isfile(path):
                    raise BadInput("frame %d: %r does not exist" % (f, path))
        folder = os.path.abspath(args.output)
        try:
            export.check_writable(folder)
        except (OSError, ValueError) as exc:
            raise BadInput(str(exc)) from None
        background = args.background or ("RENDER" if (args.beauty or args.passes) else "PAPER")
        settings = lines_stage.LinesSettings(specs, background=background,
                                             write_layers=not args.no_layer_images)
        for s in specs:                 # read image footprints now: bad ones are bad input
            try:
                settings.footprint_image(s)
            except ValueError as exc:
                raise BadInput(str(exc)) from None
    except BadInput as exc:
        err(str(exc))
        return 2
    n = len(frames)
    out("drawing %d layer(s) on %d frame(s) into %s" % (len(settings.enabled), n, folder))
    t_all = time.perf_counter()
    for i, f in enumerate(frames, 1):
        if lines_stage.is_done(folder, f) and not args.overwrite:
            out("frame %d (%d/%d) skipped: lines.%04d.png exists (use --overwrite)" % (f, i, n, f))
            continue
        t0 = time.perf_counter()
        try:
            inp = load_frame(args, f)
            inp.keep_profiles = bool(args.svg)  # the SVGs trace the layers' own profiles
            comp, layers = lines_stage.draw(inp, settings)
            if args.svg:                # before the composite, which marks the frame done
                from .blender.lines import svg_stage
                _, kept = svg_stage.write_svgs(folder, f, svg_stage.trace_frame(inp, settings),
                                               settings, style=args.svg_style,
                                               overwrite=args.overwrite)
                for k in kept:
                    out("  kept %s: it exists (use --overwrite)" % os.path.basename(k))
            lines_stage.write_frame(folder, f, comp, layers, settings)
        except (BadInput, ValueError, OSError, RuntimeError) as exc:
            err("frame %d failed: %s" % (f, exc))
            return 1
        out("frame %d (%d/%d) ... %.2f s" % (f, i, n, time.perf_counter() - t0))
    out("done in %.1f s" % (time.perf_counter() - t_all))
    return 0
