"""Traced lines (:mod:`expressive_addon.core.trace`) as SVG 1.1 files.

Plain SVG 1.1, no scripts, no CSS: every style is an attribute, so browsers
and Inkscape-class editors read the same thing. The viewBox is the frame in
its own pixel coordinates, ``0 0 W H`` (x right, y down), and ``width`` /
``height`` are the render size in px, so the SVG lies exactly over the PNG
frame.

Each line layer is a group (``<g>``, an Inkscape layer too, through the
``inkscape:groupmode`` attribute, which other readers ignore) with the
layer's opacity. Variable width is drawn in one of two ways (``style``):

``"stroke"`` (default)  centre-line paths with ``stroke-width``, round caps
    and joins: each stroke is cut into runs where its width stays within
    ``width_step`` (10 %) and its opacity and colour within 1/32, each run
    one ``<path>`` with that run's mean width, opacity and colour. Constant
    width (ink) gives one path per stroke, editable as a stroke.
``"outline"``  one filled outline polygon per stroke: the centre line
    offset by half the per-vertex width on both sides (mitred, limited to
    2x), round end caps (SVG arcs); closed strokes are a ring (outer and
    inner boundary, nonzero fill). Width varies continuously; opacity and
    colour are the stroke's mean.

The background is optional: none (transparent), a paper colour, and/or a
raster image linked by relative path (e.g. the PNG frame the SVG sits on).
"""

from __future__ import annotations

import os
import tempfile
from xml.sax.saxutils import escape, quoteattr

import numpy as np

__all__ = ["layer_group", "document", "write", "STYLES"]

STYLES = ("stroke", "outline")

_SVG_NS = "http://www.w3.org/2000/svg"
_XLINK_NS = "http://www.w3.org/1999/xlink"
_INKSCAPE_NS = "http://www.inkscape.org/namespaces/inkscape"


def _hex(rgb):
    c = np.clip(np.rint(np.asarray(rgb, np.float64) * 255), 0, 255).astype(int)
    return "#%02x%02x%02x" % tuple(c[:3])


def _num(v):
    s = "%.2f" % v
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("-0", "") else s


def _coords(p):
    return " ".join("%s %s" % (_num(x), _num(y)) for x, y in p)


def _path_d(points, closed):
    if len(points) == 1:
        x, y = points[0]
        return "M%s %s L%s %s" % (_num(x), _num(y), _num(x), _num(y))   # a dot (round caps)
    d = "M" + _coords(points[:1]) + " L" + _coords(points[1:])
    return d + ("Z" if closed else "")


def _runs(stroke, width_step, attr_step):
    """Runs of vertices (start, stop inclusive) whose width, opacity and colour
    stay within the steps; consecutive runs share their boundary vertex."""
    n = len(stroke)
    if n <= 1:
        return [(0, max(n - 1, 0))]
    w = np.maximum(np.asarray(stroke.width, np.float64), 1e-3)
    key = np.stack((np.rint(np.log(w) / np.log1p(width_step)),
                    np.rint(np.asarray(stroke.opacity, np.float64) / attr_step),
                    *np.rint(np.asarray(stroke.color, np.float64).T / attr_step)), 1)
    change = np.flatnonzero(np.any(key[1:] != key[:-1], axis=1)) + 1
    bounds = [0] + change.tolist() + [n - 1]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            out.append((a, b))
    return out or [(0, n - 1)]


def _subdivide(stroke, width_step, attr_step):
    """The stroke with points inserted on segments whose width, opacity or
    colour changes by more than a step, so that runs can follow it."""
    from .trace import Stroke

    n = len(stroke)
    if n < 2:
        return stroke
    closed = stroke.closed
    P = np.asarray(stroke.points, np.float64)
    A = np.concatenate((np.log(np.maximum(np.asarray(stroke.width, np.float64), 1e-3))[:, None]
                        / np.log1p(width_step),
                        np.asarray(stroke.opacity, np.float64)[:, None] / attr_step,
                        np.asarray(stroke.color, np.float64) / attr_step), 1)
    nxt = np.arange(1, n + 1) % n if closed else np.arange(1, n)
    cur = np.arange(n) if closed else np.arange(n - 1)
    pieces = np.maximum(1, np.ceil(np.abs(A[nxt] - A[cur]).max(1))).astype(int)
    if pieces.max() == 1:
        return stroke
    t = np.concatenate([np.arange(k) / k for k in pieces])
    a = np.repeat(cur, pieces)
    b = np.repeat(nxt, pieces)
    if not closed:
        a, b, t = np.append(a, n - 1), np.append(b, n - 1), np.append(t, 0.0)

    def lerp(x):
        x = np.asarray(x, np.float64)
        tt = t.reshape((-1,) + (1,) * (x.ndim - 1))
        return (x[a] + tt * (x[b] - x[a])).astype(np.float32)
    w = np.exp(lerp(np.log(np.maximum(np.asarray(stroke.width, np.float64), 1e-3))))
    return Stroke(points=lerp(P), width=w.astype(np.float32), opacity=lerp(stroke.opacity),
                  color=lerp(stroke.color), closed=closed)


def _stroke_paths(stroke, width_step, attr_step):
    out = []
    stroke = _subdivide(stroke, width_step, attr_step)
    runs = _runs(stroke, width_step, attr_step)
    pts = np.asarray(stroke.points, np.float64)
    whole = len(runs) == 1
    if stroke.closed and not whole:
        # the closing segment is a run of its own, from the last vertex to the first
        runs = runs + [(len(pts) - 1, len(pts))]
        pts = np.concatenate((pts, pts[:1]))
    for a, b in runs:
        sl = slice(a, b + 1)
        k = np.arange(a, b + 1) % len(stroke)
        w = float(np.mean(stroke.width[k]))
        op = float(np.mean(stroke.opacity[k]))
        col = np.mean(stroke.color[k], axis=0)
        if w <= 0 or op <= 0:
            continue
        d = _path_d(pts[sl], stroke.closed and whole)
        attrs = 'd="%s" stroke="%s" stroke-width="%s"' % (d, _hex(col), _num(max(w, 0.01)))
        if op < 0.999:
            attrs += ' stroke-opacity="%s"' % _num(op)
        out.append("<path %s/>" % attrs)
    return out


def _offsets(p, hw, closed):
    """Left and right offset polylines of ``p`` (n, 2) by half-widths ``hw``."""
    n = len(p)
    q = np.concatenate((p, p[:1])) if closed else p
    seg = np.diff(q, axis=0)
    L = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-9)
    t = seg / L[:, None]
    nrm = np.stack((t[:, 1], -t[:, 0]), 1)           # left of the direction (y down)
    if closed:
        n_in = nrm[np.arange(n) - 1]
        n_out = nrm
    else:
        n_in = np.concatenate((nrm[:1], nrm))
        n_out = np.concatenate((nrm, nrm[-1:]))
    m = n_in + n_out
    ml = np.hypot(m[:, 0], m[:, 1])
    m = np.where(ml[:, None] > 1e-9, m / np.maximum(ml, 1e-9)[:, None], n_out)
    cos_half = np.clip((m * n_out).sum(1), 0.5, 1.0)     # miter limit 2
    off = m * (hw / cos_half)[:, None]
    return p + off, p - off


def _stroke_outline(stroke):
    p = np.asarray(stroke.points, np.float64)
    hw = np.maximum(np.asarray(stroke.width, np.float64), 0.01) * 0.5
    col = np.mean(stroke.color, axis=0)
    op = float(np.mean(stroke.opacity))
    if op <= 0:
        return []
    fill = ' fill="%s"' % _hex(col) + (' fill-opacity="%s"' % _num(op) if op < 0.999 else "")
    if len(p) == 1:
        return ['<circle cx="%s" cy="%s" r="%s"%s/>' % (_num(p[0, 0]), _num(p[0, 1]), _num(hw[0]), fill)]
    left, right = _offsets(p, hw, stroke.closed)
    if stroke.closed:
        d = ("M" + _coords(left[:1]) + " L" + _coords(left[1:]) + "Z M" + _coords(right[-1:])
             + " L" + _coords(right[::-1][1:]) + "Z")
    else:
        r0, r1 = _num(hw[0]), _num(hw[-1])
        d = ("M" + _coords(left[:1]) + " L" + _coords(left[1:])
             + " A%s %s 0 0 1 %s" % (r1, r1, _coords(right[-1:]))
             + " L" + _coords(right[::-1][1:])
             + " A%s %s 0 0 1 %s" % (r0, r0, _coords(left[:1])) + "Z")
    return ['<path d="%s"%s/>' % (d, fill)]


def layer_group(layer, *, style="stroke", width_step=0.1, attr_step=1.0 / 32, ident=None):
    """The ``<g>`` element (text) of one :class:`trace.LayerStrokes`."""
    if style not in STYLES:
        raise ValueError("style must be one of %s; got %r" % (", ".join(STYLES), style))
    if not (np.isfinite(width_step) and width_step > 0):
        raise ValueError("width_step must be > 0; got %r" % (width_step,))
    ident = ident or "layer"
    head = '<g id=%s inkscape:groupmode="layer" inkscape:label=%s' % (quoteattr(ident),
                                                                      quoteattr(layer.name))
    if layer.opacity < 0.999:
        head += ' opacity="%s"' % _num(layer.opacity)
    if style == "stroke":
        head += ' fill="none" stroke-linecap="round" stroke-linejoin="round"'
    else:
        head += ' stroke="none" fill-rule="nonzero"'
    body = []
    for s in layer.strokes:
        if len(s) == 0:
            continue
        body += (_stroke_paths(s, width_step, attr_step) if style == "stroke"
                 else _stroke_outline(s))
    return "\n".join([head + ">"] + body + ["</g>"])


def document(layers, size, *, style="stroke", paper=None, background_href=None, title=None):
    """A complete SVG 1.1 document (text) of the :class:`trace.LayerStrokes`
    ``layers`` (first at the bottom) on a ``size`` = (W, H) px frame.
    ``paper``: an RGB triple for a paper rectangle under the lines (None: no
    background); ``background_href``: a raster image (relative path) drawn
    under the lines, over the paper."""
    W, H = (int(v) for v in size)
    if W < 1 or H < 1:
        raise ValueError("the frame size must be at least 1x1 px; got %rx%r" % (W, H))
    for l in layers:
        if tuple(int(v) for v in l.size) != (W, H):
            raise ValueError("layer %r was traced on a %dx%d frame, not %dx%d"
                             % (l.name, l.size[0], l.size[1], W, H))
    out = ['<?xml version="1.0" encoding="UTF-8" standalone="no"?>',
           '<svg xmlns="%s" xmlns:xlink="%s" xmlns:inkscape="%s" version="1.1" '
           'width="%dpx" height="%dpx" viewBox="0 0 %d %d">' % (_SVG_NS, _XLINK_NS, _INKSCAPE_NS,
                                                                  W, H, W, H)]
    if title:
        out.append("<title>%s</title>" % escape(str(title)))
    if paper is not None:
        out.append('<rect id="paper" x="0" y="0" width="%d" height="%d" fill="%s"/>'
                   % (W, H, _hex(paper)))
    if background_href:
        out.append('<image id="background" x="0" y="0" width="%d" height="%d" '
                   'preserveAspectRatio="none" xlink:href=%s/>' % (W, H, quoteattr(background_href)))
    seen = set()
    for i, l in enumerate(layers):
        base = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in l.name) or "layer"
        ident, k = "lines_" + base, 2
        while ident in seen:
            ident, k = "lines_%s_%d" % (base, k), k + 1
        seen.add(ident)
        out.append(layer_group(l, style=style, ident=ident))
    out.append("</svg>")
    return "\n".join(out) + "\n"


def write(path, text, *, overwrite=False):
    """Write ``text`` to ``path`` atomically (a temporary file renamed into
    place). An existing file is kept (FileExistsError) unless ``overwrite``."""
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError("%s exists; not overwritten" % path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".svg", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path
