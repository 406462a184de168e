"""Rasterising SVG files for the vector-line tests and ``benchmarks/vector.py``:
headless Chromium draws the SVG (the browser path the issue asks about), and
a small PNG reader (zlib + the five PNG filters, 8-bit RGB/RGBA) brings its
screenshot back into NumPy, so no imaging package is needed."""

import os
import shutil
import struct
import subprocess
import tempfile
import zlib

import numpy as np


def find_chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def read_png(path):
    """(H, W, C) uint8 of an 8-bit, non-interlaced PNG (grey, RGB or RGBA)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("%s is not a PNG file" % path)
    pos, idat, meta = 8, [], None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        chunk = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            meta = struct.unpack(">IIBBBBB", chunk)
        elif kind == b"IDAT":
            idat.append(chunk)
        pos += 12 + n
    W, H, depth, ctype, _, _, interlace = meta
    if depth != 8 or interlace:
        raise ValueError("only 8-bit non-interlaced PNGs are read here")
    C = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(H, 1 + W * C)
    out = np.zeros((H, W * C), np.int32)
    prev = np.zeros(W * C, np.int32)
    for r in range(H):
        f, line = raw[r, 0], raw[r, 1:].astype(np.int32)
        if f == 0:
            cur = line
        elif f == 1:                          # Sub: a running sum per channel
            cur = np.cumsum(line.reshape(W, C), axis=0).reshape(-1) & 255
        elif f == 2:                          # Up
            cur = (line + prev) & 255
        else:                                 # Average, Paeth: pixel by pixel
            L = line.reshape(W, C)
            P = prev.reshape(W, C)
            cur2 = np.zeros((W, C), np.int32)
            a = np.zeros(C, np.int32)
            c = np.zeros(C, np.int32)
            for i in range(W):
                b = P[i]
                if f == 3:
                    pred = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = np.abs(p - a), np.abs(p - b), np.abs(p - c)
                    pred = np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, b, c))
                a = (L[i] + pred) & 255
                cur2[i] = a
                c = b
            cur = cur2.reshape(-1)
        out[r] = cur
        prev = cur
    return out.reshape(H, W, C).astype(np.uint8)


def read_png_oiio(path):
    """The same with Blender's bundled OpenImageIO (fast at 1080p; imports bpy's
    compatibility module), falling back to :func:`read_png`."""
    try:
        from expressive_addon.blender import compat
        oiio = compat.import_oiio()
    except Exception:
        return read_png(path)
    buf = oiio.ImageBuf(path)
    a = np.asarray(buf.get_pixels(oiio.UINT8))
    return a if a.ndim == 3 else a[:, :, None]


def rasterise(svg_path, width, height, timeout=120, reader=read_png):
    """RGB (H, W, 3) float32 in [0, 1] of the SVG drawn by headless Chromium
    over white, at 1 px per user unit. Raises RuntimeError without Chromium."""
    chromium = find_chromium()
    if chromium is None:
        raise RuntimeError("headless Chromium is needed to rasterise SVG and was not found on PATH "
                           "(tools/setup_envs.sh installs the Debian package 'chromium')")
    with tempfile.TemporaryDirectory() as tmp:
        shot = os.path.join(tmp, "shot.png")
        cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-dev-shm-usage", "--hide-scrollbars", "--force-device-scale-factor=1",
               "--user-data-dir=%s" % os.path.join(tmp, "profile"),
               "--window-size=%d,%d" % (width, height), "--screenshot=%s" % shot,
               "file://" + os.path.abspath(svg_path)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if not os.path.exists(shot):
            raise RuntimeError("Chromium wrote no screenshot (exit %d): %s"
                               % (proc.returncode, proc.stderr[-2000:]))
        img = reader(shot)
    return (img[:height, :width, :3].astype(np.float32) / 255.0)


def iou(a, b):
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    u = (a | b).sum()
    return float((a & b).sum() / u) if u else 1.0
