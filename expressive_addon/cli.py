# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: render a frame range of a .blend with the add-on on, frame by frame.

From the repository root, with a Python that has the ``bpy`` module::

    python -m expressive_addon render FILE.blend --frames 1-48 --output DIR \\
        [--resolution-percentage N] [--engine EEVEE|CYCLES] [--samples N] [--overwrite] \\
        [--preset NAME|FILE.json]

Inside Blender: ``blender -b --python-expr "import sys; from expressive_addon import cli;
sys.exit(cli.main(['render', 'FILE.blend', '--frames', '1-48', '--output', 'DIR']))"``.

Each frame f is rendered in its own ``bpy.ops.render.render(write_still=True)``
after ``scene.frame_set(f)``, with ``scene.expressive.refresh_descriptor`` on,
so styled materials get that frame's descriptor (the add-on's
``frame_change_post`` handler runs on the still render's depsgraph). Frames go
to ``DIR/frame_####.<ext>``; existing ones are skipped unless ``--overwrite``, so
a killed job can be restarted and a range can be split over processes. Blender
writes the image; this module renders into ``frame_####.partial.<ext>`` and
renames it into place only once the render is written, so a frame file that
exists is complete.

With line layers (the scene's, or a ``--preset``'s), each frame goes through
the lines stage instead: one render of the passes and beauty from a copy of
the scene, the lines drawn and composed, and ``frame_####.png`` written as the
composited frame (plus ``lines_<layer>.####.png`` when the scene writes layer
images; with ``--svg``, or the scene's Lines > SVG option, the lines traced as
vectors too: ``frame_####.svg`` and ``lines_<layer>.####.svg``).
``--preset`` applies a shipped preset by name ("Comic ink") or a preset file, its style on every mesh of the scene (material copies).

Determinism (farms): PNG frames lose the engine's render-time text chunks
(``cycles.*.render_time`` ...), so a frame rendered in any process has the same
bytes, provided the scene is deterministic itself: Cycles seed fixed and not
animated, no denoising, Date and Render Time metadata off (Output properties >
Metadata). Other formats keep all metadata.

Exit codes: 0 done, 2 bad input (nothing rendered), 1 a render failed.
"""

import argparse
import os
import sys
import time

__all__ = ["main", "parse_frames", "EXIT_OK", "EXIT_RENDER_FAILED", "EXIT_BAD_INPUT"]

EXIT_OK = 0
EXIT_RENDER_FAILED = 1
EXIT_BAD_INPUT = 2

#: File formats that make a movie, not one file per frame (5.x uses media_type too).
MOVIE_FORMATS = {"FFMPEG", "AVI_JPEG", "AVI_RAW", "FRAMESERVER", "H264", "XVID", "THEORA", "QUICKTIME"}


class BadInput(Exception):
    """Input the command cannot render; the message says what and why."""


def parse_frames(spec):
    """``"1-48"``, ``"7"``, ``"1-10,20,30-32"`` -> sorted unique frame list. ValueError if bad."""
    if spec is None or not str(spec).strip():
        raise ValueError("empty frame spec")
    frames = set()
    for part in str(spec).split(","):
        part = part.strip()
        try:
            if "-" in part[1:]:  # allow a leading minus sign on the first number
                i = part.index("-", 1)
                a, b = int(part[:i]), int(part[i + 1:])
            else:
                a = b = int(part)
        except ValueError:
            raise ValueError("bad frame spec %r: use N, A-B or a comma list such as 1-10,20" % spec) from None
        if b < a:
            raise ValueError("bad frame spec %r: range %d-%d ends before it starts" % (spec, a, b))
        frames.update(range(a, b + 1))
    return sorted(frames)


def _frames_arg(spec):
    try:
        return parse_frames(spec)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not an integer" % text) from None
    if v < 1:
        raise argparse.ArgumentTypeError("must be at least 1, got %d" % v)
    return v


def build_parser():
    p = argparse.ArgumentParser(
        prog="python -m expressive_addon",
        description="Expressive rendering add-on, command line (needs the bpy module or Blender).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    r = sub.add_parser(
        "render", help="render frames of a .blend with the add-on registered",
        description="Open FILE.blend, register the add-on, turn on Refresh Descriptor Each Frame and "
                    "render the frames one by one into OUTPUT/frame_####.<ext>. Exit codes: 0 done, "
                    "2 bad input (nothing rendered), 1 a render failed.")
    r.add_argument("blend", metavar="FILE.blend", help="the .blend file to render")
    r.add_argument("--frames", type=_frames_arg, default=None,
                   help="frames to render: N, A-B or a comma list (1-10,20); default: the scene's range")
    r.add_argument("--output", "-o", required=True, metavar="DIR",
                   help="output folder (created if needed); '//' is relative to the .blend")
    r.add_argument("--resolution-percentage", type=_positive_int, default=None, metavar="N",
                   help="override the scene's resolution percentage")
    r.add_argument("--engine", type=str.upper, choices=("EEVEE", "CYCLES"), default=None,
                   help="override the scene's render engine")
    r.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                   help="override the render samples of the engine used")
    r.add_argument("--overwrite", action="store_true",
                   help="render frames whose output file already exists (default: skip them)")
    r.add_argument("--preset", default=None, metavar="NAME|FILE.json",
                   help="apply a preset first: a shipped one by name (e.g. 'Comic ink') or a "
                        "preset file; its style goes on every mesh of the scene")
    r.add_argument("--svg", action="store_true",
                   help="with line layers, also write each frame's lines as SVG beside the PNGs "
                        "(lines_<layer>.####.svg and frame_####.svg); also on when the scene's "
                        "Lines > SVG option is")
    from . import lines_cli
    lines_cli.add_parser(sub, _frames_arg)
    return p


def _err(msg):
    print("expressive: error: " + msg, file=sys.stderr, flush=True)


def _out(msg):
    print(msg, flush=True)


def main(argv=None):
    """Run the command line; returns the exit code (never calls sys.exit itself, except argparse)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return EXIT_OK if not exc.code else EXIT_BAD_INPUT
    if args.command == "render":
        return _render_command(args)
    if args.command == "lines":
        from . import lines_cli
        return lines_cli.run(args, _out, _err)
    return EXIT_BAD_INPUT  # pragma: no cover (argparse requires a command)


def _check_file(path):
    if not os.path.exists(path):
        raise BadInput("file %r does not exist" % path)
    if not os.path.isfile(path):
        raise BadInput("%r is not a file" % path)
    if not path.lower().endswith(".blend"):
        raise BadInput("%r is not a .blend file (its name must end in .blend)" % path)


def _render_command(args):
    blend = os.path.abspath(args.blend)
    try:
        _check_file(blend)
    except BadInput as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    try:
        import bpy  # noqa: F401
    except ImportError:
        _err("the bpy module is not available: run with a bpy-module Python or inside blender -b")
        return EXIT_BAD_INPUT

    import expressive_addon
    try:
        bpy.ops.wm.open_mainfile(filepath=blend)
    except RuntimeError as exc:
        _err("cannot open %r as a .blend file: %s" % (blend, str(exc).strip()))
        return EXIT_BAD_INPUT

    registered_here = not expressive_addon._registered
    if registered_here:
        expressive_addon.register()
    try:
        try:
            scene, frames, folder = _prepare(bpy.context.scene, args)
        except BadInput as exc:
            _err(str(exc))
            return EXIT_BAD_INPUT
        want_svg = bool(getattr(args, "svg", False)
                        or getattr(scene.expressive, "lines_write_svg", False))
        if any(l.enabled for l in scene.expressive.line_layers):
            return _render_lines_frames(scene, frames, folder, args.overwrite, svg=want_svg)
        if getattr(args, "svg", False):
            _out("--svg: the scene has no enabled line layer, so there are no lines to write "
                 "as SVG")
        return _render_frames(scene, frames, folder, args.overwrite)
    finally:
        if registered_here:
            expressive_addon.unregister()


def _prepare(scene, args):
    """Validate and configure the scene; returns (scene, frames, folder). Raises BadInput."""
    from .blender import compat
    from .blender.passes_io import export, passes

    if args.engine is not None:
        scene.render.engine = compat.normalise_engine(args.engine)
    try:
        eng = passes.check_scene(scene, resolution_percentage=args.resolution_percentage)
    except passes.PassExportError as exc:
        raise BadInput(str(exc)) from None
    if args.resolution_percentage is not None:
        scene.render.resolution_percentage = args.resolution_percentage
    if args.samples is not None:
        if eng == compat.CYCLES:
            scene.cycles.samples = args.samples
        else:
            compat.set_eevee_samples(scene, args.samples)

    frames = args.frames
    if frames is None:
        frames = list(range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step)))
        if not frames:
            raise BadInput("the scene's frame range %d-%d is empty: give --frames"
                           % (scene.frame_start, scene.frame_end))

    try:
        folder = export.resolve_folder(args.output)
        export.check_writable(folder)
    except (ValueError, OSError) as exc:
        raise BadInput(str(exc)) from None

    im = scene.render.image_settings
    media = getattr(im, "media_type", None)
    is_movie = (media == 'VIDEO' or im.file_format in MOVIE_FORMATS
                or bool(getattr(scene.render, "is_movie_format", False)))
    if is_movie:
        _out("scene output format %s is a movie format: writing PNG frames instead" % im.file_format)
        if media is not None and media != 'IMAGE':
            im.media_type = 'IMAGE'
        im.file_format = 'PNG'
    scene.render.use_file_extension = True

    if args.preset is not None:
        _apply_preset(scene, args.preset)
    scene.expressive.refresh_descriptor = True
    return scene, frames, folder


def _apply_preset(scene, name):
    from .blender.pipeline import presets
    try:
        if name.lower().endswith(".json"):
            path = name
        else:
            shipped = presets.shipped()
            path = shipped.get(name)
            if path is None:
                raise BadInput("no preset named %r; shipped: %s" % (
                    name, ", ".join(sorted(shipped))))
        preset = presets.load(path)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    presets.apply(scene, preset, [o for o in scene.objects if o.type == 'MESH'])
    _out("preset %r: %d line layer(s)%s" % (preset.name, len(preset.lines),
                                            ", style %s" % preset.style if preset.style else ""))


def _render_lines_frames(scene, frames, folder, overwrite, svg=False):
    """Frames through the lines stage: render passes + beauty, lines, composite
    (and with ``svg`` the traced lines as SVG, before the composite)."""
    import bpy
    from .blender.lines import lines_stage
    from .blender.passes_io import passes

    try:
        settings = lines_stage.LinesSettings.from_scene(scene)
    except ValueError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    # The command's own naming: DIR/frame_####.png, the layer images beside it.
    settings.scene_frame_path = lambda f: os.path.join(folder, "frame_%04d.png" % f)
    n = len(frames)
    _out("rendering %d frame%s of %r (%s) with %d line layer(s) into %s"
         % (n, "" if n == 1 else "s", bpy.data.filepath, scene.render.engine,
            len(settings.enabled), folder))
    t_all = time.perf_counter()
    rendered = skipped = 0
    for i, f in enumerate(frames, 1):
        final = lines_stage.composite_path(folder, f, settings)
        if os.path.exists(final) and not overwrite:
            _out("frame %d (%d/%d) skipped: %s exists (use --overwrite)"
                 % (f, i, n, os.path.basename(final)))
            skipped += 1
            continue
        t0 = time.perf_counter()
        try:
            scene.frame_set(f)
            p = passes.render_passes(scene, f)
            t1 = time.perf_counter()
            warnings = []
            inputs = lines_stage.frame_inputs(
                p, settings, warnings, matrices=lines_stage.object_matrices(scene, p.object_names))
            inputs.keep_profiles = svg          # the SVGs trace the layers' own profiles
            comp, layers = lines_stage.draw(inputs, settings)
            if svg:
                from .blender.lines import svg_stage
                style = getattr(scene.expressive, "lines_svg_style", "stroke")
                _, kept = svg_stage.write_svgs(folder, f, svg_stage.trace_frame(inputs, settings),
                                               settings, style=style.lower(), overwrite=overwrite)
                for k in kept:
                    _out("  kept %s: it exists (use --overwrite)" % os.path.basename(k))
            lines_stage.write_frame(folder, f, comp, layers, settings)   # the frame last
            for w in warnings:
                _out("  warning: " + w)
        except Exception as exc:
            _err("frame %d failed: %s: %s" % (f, type(exc).__name__, str(exc).strip()))
            return EXIT_RENDER_FAILED
        rendered += 1
        _out("frame %d (%d/%d) ... %.2f s (render %.2f s, lines %.2f s)"
             % (f, i, n, time.perf_counter() - t0, t1 - t0, time.perf_counter() - t1))
    _out("done: %d rendered, %d skipped, %.1f s" % (rendered, skipped, time.perf_counter() - t_all))
    return EXIT_OK


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_TEXT_CHUNKS = (b"tEXt", b"zTXt", b"iTXt")


def _is_timing_key(key):
    # Render engines' per-render statistics (Cycles: cycles.<layer>.total_time,
    # render_time, synchronization_time): they change from run to run.
    return key.endswith(b"_time") and b"." in key


def strip_timing_metadata(path):
    """Drop the engine's render-time text chunks from the PNG ``path`` (in place). Returns how many.

    Frames rendered twice then have identical bytes (provided the scene's own
    Date and Render Time metadata are off). Non-PNG files are left alone.
    """
    import struct
    with open(path, "rb") as fh:
        data = fh.read()
    if not data.startswith(_PNG_SIGNATURE):
        return 0
    out, pos, dropped = [_PNG_SIGNATURE], len(_PNG_SIGNATURE), 0
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        end = pos + 12 + length
        if kind in _TEXT_CHUNKS and _is_timing_key(data[pos + 8:end - 4].split(b"\0", 1)[0]):
            dropped += 1
        else:
            out.append(data[pos:end])
        pos = end
    out.append(data[pos:])
    if dropped:
        with open(path, "wb") as fh:
            fh.write(b"".join(out))
    return dropped


def _frame_paths(scene, folder, frame):
    """(final path, partial path) of ``frame``'s image."""
    scene.render.filepath = os.path.join(folder, "frame_####")
    final = scene.render.frame_path(frame=frame)
    root, ext = os.path.splitext(final)
    return final, root + ".partial" + ext


def _render_frames(scene, frames, folder, overwrite):
    import bpy

    n = len(frames)
    _out("rendering %d frame%s of %r (%s) into %s"
         % (n, "" if n == 1 else "s", bpy.data.filepath, scene.render.engine, folder))
    t_all = time.perf_counter()
    rendered = skipped = 0
    for i, f in enumerate(frames, 1):
        final, partial = _frame_paths(scene, folder, f)
        if os.path.exists(final) and not overwrite:
            _out("frame %d (%d/%d) skipped: %s exists (use --overwrite)" % (f, i, n, os.path.basename(final)))
            skipped += 1
            continue
        t0 = time.perf_counter()
        try:
            if os.path.exists(partial):
                os.remove(partial)
            scene.frame_set(f)
            scene.render.filepath = partial
            bpy.ops.render.render(write_still=True, scene=scene.name)
            if not os.path.isfile(partial):
                raise RuntimeError("Blender wrote no file %r" % partial)
            strip_timing_metadata(partial)
            os.replace(partial, final)
        except Exception as exc:
            _err("frame %d failed: %s: %s" % (f, type(exc).__name__, str(exc).strip()))
            if os.path.exists(partial):
                os.remove(partial)
            return EXIT_RENDER_FAILED
        finally:
            scene.render.filepath = os.path.join(folder, "frame_####")
        rendered += 1
        _out("frame %d (%d/%d) ... %.2f s" % (f, i, n, time.perf_counter() - t0))
    _out("done: %d rendered, %d skipped, %.1f s" % (rendered, skipped, time.perf_counter() - t_all))
    return EXIT_OK
