"""Multilayer OpenEXR input and output through Blender's bundled OpenImageIO.

A file holds named *layers*; each layer is an (H, W) or (H, W, C) float32
array stored as float32 channels ``<layer>.<component>`` (for example
``normal.X``, ``depth.Z``, ``beauty.R``), so Nuke, Fusion and Blender's own
compositor see them as layers. Rows are top-down, as everywhere in ``core``.

Writes are atomic: the file is written beside its target under a temporary
name and renamed over it only once complete, so a cancelled or failed write
never leaves a truncated frame.
"""

import json
import os

import numpy as np

from .. import compat

#: Component names by channel count, unless a layer names its own.
COMPONENTS = {1: ("V",), 2: ("X", "Y"), 3: ("X", "Y", "Z"), 4: ("R", "G", "B", "A")}
#: Preferred component names for known layers (what outside compositors expect).
KNOWN_COMPONENTS = {"depth": ("Z",), "beauty": ("R", "G", "B", "A")}

_META_PREFIX = "expressive/"


def frame_path(folder, frame, prefix="passes"):
    """``<folder>/<prefix>.<frame:04d>.exr`` (negative frames keep their sign)."""
    return os.path.join(folder, "%s.%04d.exr" % (prefix, int(frame)))


def _components(name, channels):
    comp = KNOWN_COMPONENTS.get(name)
    if comp is not None and len(comp) == channels:
        return comp
    if channels in COMPONENTS:
        return COMPONENTS[channels]
    return tuple("C%d" % i for i in range(channels))


def write_layers(path, layers, metadata=None):
    """Write ``{name: array}`` as one float32 multilayer EXR at ``path``.

    All arrays share (H, W). Booleans and integers are stored as float32
    (exact for integers below 2**24). ``metadata`` values are JSON-encoded
    into ``expressive/<key>`` header attributes.
    """
    oiio = compat.import_oiio()
    if not layers:
        raise ValueError("write_layers: no layers given for %r" % path)
    planes, names, shape = [], [], None
    for name, arr in layers.items():
        if "." in name:
            raise ValueError("layer name %r must not contain '.'" % name)
        a = np.asarray(arr)
        if a.ndim == 2:
            a = a[:, :, None]
        if a.ndim != 3:
            raise ValueError("layer %r: need (H, W) or (H, W, C), got shape %s" % (name, a.shape))
        if shape is None:
            shape = a.shape[:2]
        elif a.shape[:2] != shape:
            raise ValueError("layer %r has size %s, other layers %s" % (name, a.shape[:2], shape))
        planes.append(a.astype(np.float32, copy=False))
        names.extend("%s.%s" % (name, c) for c in _components(name, a.shape[2]))
    h, w = shape
    if h < 1 or w < 1:
        raise ValueError("write_layers: empty image %dx%d for %r" % (w, h, path))
    data = np.ascontiguousarray(np.concatenate(planes, axis=2))

    spec = oiio.ImageSpec(w, h, data.shape[2], "float")
    spec.channelnames = tuple(names)
    spec.attribute("compression", "zip")
    for key, value in (metadata or {}).items():
        spec.attribute(_META_PREFIX + key, json.dumps(value))

    return write_atomic(path, spec, data)


def write_atomic(path, spec, data):
    """Write ``data`` with OpenImageIO ``spec`` to ``path`` through a temporary file.

    The file appears under its name only once complete, so a cancelled or
    failed write never leaves a truncated image; the format follows the
    extension of ``path``.
    """
    oiio = compat.import_oiio()
    folder = os.path.dirname(os.path.abspath(path))
    stem, ext = os.path.splitext(os.path.basename(path))
    tmp = os.path.join(folder, ".%s.%d.tmp%s" % (stem, os.getpid(), ext))
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise OSError("OpenImageIO cannot create %r: %s" % (tmp, oiio.geterror()))
    try:
        if not out.open(tmp, spec):
            raise OSError("cannot open %r for writing: %s" % (path, out.geterror()))
        ok = out.write_image(data)
        err = out.geterror()
        closed = out.close()
        err = err or out.geterror()
        if not ok or closed is False or err:
            raise OSError("writing %r failed: %s" % (path, err or "the write did not complete "
                                                     "(disk full?)"))
        if ext.lower() != ".exr":    # the EXR writer reports a short write itself
            _verify(tmp, path, spec)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def _verify(tmp, path, spec):
    """Read the written file back: OpenImageIO can report success for a PNG whose
    bytes never reached the disk (disk full), and such a frame must not appear."""
    oiio = compat.import_oiio()
    buf = oiio.ImageBuf(tmp)
    ok = buf.read(force=True) if not buf.has_error else False
    got = buf.spec() if ok else None
    if not ok or buf.has_error or got.width != spec.width or got.height != spec.height:
        msg = buf.geterror() if buf.has_error else "incomplete file"
        raise OSError("writing %r failed: the file does not read back (%s; disk full?)"
                      % (path, msg.strip() or "incomplete file"))


def read_channels(path):
    """Every channel of an EXR as ``{full_name: (H, W) float32}``, plus its header.

    Handles single-part files (Blender 4.5: ``ViewLayer.Normal.X``) and
    multi-part files (Blender 5.x: part ``ViewLayer.Normal``, channel ``X``).
    """
    oiio = compat.import_oiio()
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise OSError("cannot read EXR %r: %s" % (path, oiio.geterror()))
    channels, header = {}, {}
    try:
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            data = inp.read_image(sub, 0, 0, spec.nchannels, "float")
            if data is None:
                raise OSError("cannot read pixels of %r: %s" % (path, inp.geterror()))
            data = np.asarray(data, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
            part = spec.getattribute("oiio:subimagename") or None
            for i, cname in enumerate(spec.channelnames):
                full = cname if (part is None or cname.startswith(part + ".") or "." in cname) else part + "." + cname
                channels[full] = data[:, :, i].copy()
            for attr in spec.extra_attribs:
                header.setdefault(attr.name, attr.value)
            sub += 1
    finally:
        inp.close()
    return channels, header


_ORDER = ("R", "G", "B", "A", "X", "Y", "Z", "V")


def _component_rank(comp):
    if comp in _ORDER:
        return (0, _ORDER.index(comp))
    if comp[:1] == "C" and comp[1:].isdigit():
        return (1, int(comp[1:]))
    return (2, comp)


def read_layers(path):
    """Read a file written by :func:`write_layers`: ``({name: array}, metadata)``.

    Arrays come back as float32 (H, W) for one channel, else (H, W, C), in the
    order written.
    """
    channels, header = read_channels(path)
    groups = {}
    for full, plane in channels.items():
        layer, _, comp = full.rpartition(".")
        groups.setdefault(layer or full, []).append((_component_rank(comp), plane))
    layers = {}
    for name, planes in groups.items():
        # EXR stores channels sorted by name; put them back in component order.
        planes = [p for _, p in sorted(planes, key=lambda rp: rp[0])]
        layers[name] = planes[0] if len(planes) == 1 else np.stack(planes, axis=2)
    meta = {}
    for key, value in header.items():
        if key.startswith(_META_PREFIX):
            meta[key[len(_META_PREFIX):]] = json.loads(value)
    return layers, meta
