"""Export passes of a frame range to frame-numbered multilayer EXR files."""

import os
import tempfile

import bpy

from ..descriptor import descriptor_frames
from . import exr, passes


class ExportCancelled(Exception):
    """Raised between frames when the user cancels; finished frames stay on disk."""


def resolve_folder(path):
    """Absolute folder for a user path; ``//`` is relative to the saved .blend.

    Raises ValueError for ``//`` paths in an unsaved file.
    """
    if not path:
        raise ValueError("no output folder given")
    if path.startswith("//") and not bpy.data.filepath:
        raise ValueError("the output folder %r is relative to the .blend file, which is not "
                         "saved yet: save the file or choose an absolute folder" % path)
    return os.path.normpath(bpy.path.abspath(path))


def check_writable(folder):
    """Create ``folder`` if needed and prove it takes a file; clear OSError otherwise."""
    try:
        os.makedirs(folder, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".expressive_probe_", dir=folder)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise OSError("cannot write into the output folder %r: %s" % (folder, exc.strerror or exc)) from exc
    return folder


def frame_list(scene, mode="CURRENT", start=None, end=None, step=None):
    if mode == "CURRENT":
        return [scene.frame_current]
    start = scene.frame_start if start is None else int(start)
    end = scene.frame_end if end is None else int(end)
    step = scene.frame_step if step is None else int(step)
    if end < start or step < 1:
        raise ValueError("empty frame range %d-%d (step %d)" % (start, end, step))
    return list(range(start, end + 1, step))


def export_frame(scene, frame, path, *, engine=None, samples=None, resolution_percentage=None,
                 overwrite=False, descriptor=None):
    """Render one frame's passes (and descriptor AOVs) into ``path``; no up-front checks.

    Returns ``(written_path or None, warnings)``; None when the file existed
    and ``overwrite`` is off (the file is kept).
    """
    if os.path.exists(path) and not overwrite:
        return None, []
    p = passes.render_passes(scene, frame, engine=engine, samples=samples,
                             resolution_percentage=resolution_percentage)
    extra, meta = (None, None) if descriptor is None else descriptor_frames.aov_layers(p, descriptor)
    return p.save(path, extra, meta), p.warnings


def export_frames(scene, frames, folder, *, prefix="passes", engine=None, samples=None,
                  resolution_percentage=None, overwrite=False, descriptor=None, progress=None,
                  cancelled=None):
    """Render each frame's passes and write ``<folder>/<prefix>.<frame>.exr``.

    Everything is checked before the first render (camera, engine, folder), so
    bad input writes nothing. ``progress(i, n, frame)`` is called after each
    frame; ``cancelled()`` is polled before each frame and stops the export
    with :class:`ExportCancelled`; frames already written are kept (each file
    appears atomically). Existing files are skipped unless ``overwrite``.
    ``descriptor``: a :class:`descriptor_frames.DescriptorSettings` to add the
    descriptor of each frame as EXR AOVs.
    Returns ``(written, skipped, warnings)``, lists of paths and messages.
    """
    passes.check_scene(scene, engine, resolution_percentage=resolution_percentage)
    check_writable(folder)
    written, skipped, warnings = [], [], []
    for i, frame in enumerate(frames):
        if cancelled is not None and cancelled():
            raise ExportCancelled(written)
        path = exr.frame_path(folder, frame, prefix)
        done, warn = export_frame(scene, frame, path, engine=engine, samples=samples,
                                  resolution_percentage=resolution_percentage,
                                  overwrite=overwrite, descriptor=descriptor)
        (written if done else skipped).append(path)
        warnings.extend(warn)
        if progress is not None:
            progress(i + 1, len(frames), frame)
    return written, skipped, warnings
