"""Short animations of the gallery: animated GIF (pure NumPy + LZW) and MP4 (Blender's FFmpeg).

The bundled OpenImageIO reads GIF but cannot write it, so :func:`write_gif`
encodes it here: one global palette of the 256 most frequent colours (on a
5-bit-per-channel grid) shared by every frame, nearest-colour mapping
through a 32768-entry lookup table, LZW-compressed GIF89a with a looping
NETSCAPE2.0 block. :func:`write_mp4` puts PNG frames on a temporary
sequencer scene and renders it to H.264 with Blender's own FFmpeg.
"""

import os
import struct

import numpy as np


def palette_of(frames, size=256):
    """(palette (N, 3) uint8, lookup (32768,) uint8) of uint8 RGB frames."""
    q = np.concatenate([(f[..., :3] >> 3).reshape(-1, 3).astype(np.int32) for f in frames])
    keys = (q[:, 0] << 10) | (q[:, 1] << 5) | q[:, 2]
    counts = np.bincount(keys, minlength=32768)
    top = np.argsort(-counts, kind="stable")[:size]
    top = top[counts[top] > 0]
    pal5 = np.stack(((top >> 10) & 31, (top >> 5) & 31, top & 31), 1)
    pal = (pal5 * 255 + 15) // 31
    grid = np.arange(32768)
    g5 = np.stack(((grid >> 10) & 31, (grid >> 5) & 31, grid & 31), 1)
    g8 = (g5 * 255 + 15) // 31
    lut = np.empty(32768, np.uint8)
    for i in range(0, 32768, 4096):           # nearest palette colour, in blocks
        d = ((g8[i:i + 4096, None, :] - pal[None]) ** 2).sum(-1)
        lut[i:i + 4096] = np.argmin(d, axis=1)
    return pal.astype(np.uint8), lut


def indices(frame, lut):
    q = (frame[..., :3] >> 3).astype(np.int32)
    return lut[(q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]]


def _lzw(data, min_size=8):
    """GIF LZW code stream of the byte string ``data`` (variable code width, clear at 4096)."""
    clear, end = 1 << min_size, (1 << min_size) + 1
    out, acc, nbits = bytearray(), 0, 0
    width = min_size + 1

    def emit(code):
        nonlocal acc, nbits
        acc |= code << nbits
        nbits += width
        while nbits >= 8:
            out.append(acc & 255)
            acc >>= 8
            nbits -= 8

    table = {bytes([i]): i for i in range(clear)}
    nxt = end + 1
    emit(clear)
    cur = b""
    for b in data:
        nb = cur + bytes([b])
        if nb in table:
            cur = nb
            continue
        emit(table[cur])
        if nxt < 4096:
            table[nb] = nxt
            if nxt == (1 << width) and width < 12:
                width += 1
            nxt += 1
        else:
            emit(clear)
            table = {bytes([i]): i for i in range(clear)}
            nxt, width = end + 1, min_size + 1
        cur = bytes([b])
    if cur:
        emit(table[cur])
    emit(end)
    if nbits:
        out.append(acc & 255)
    return bytes(out)


def write_gif(path, frames, fps=12):
    """Write uint8 RGB frames (H, W, 3), all the same size, as a looping GIF. Returns path."""
    frames = [np.asarray(f, np.uint8) for f in frames]
    if not frames:
        raise ValueError("write_gif needs at least one frame")
    h, w = frames[0].shape[:2]
    if any(f.shape[:2] != (h, w) for f in frames):
        raise ValueError("all GIF frames must have the same size")
    pal, lut = palette_of(frames)
    table = np.zeros((256, 3), np.uint8)
    table[:len(pal)] = pal
    delay = max(2, int(round(100 / fps)))
    parts = [b"GIF89a", struct.pack("<HHBBB", w, h, 0xF7, 0, 0), table.tobytes(),
             b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"]
    for f in frames:
        idx = indices(f, lut).astype(np.uint8).tobytes()
        parts.append(struct.pack("<BBBBHBB", 0x21, 0xF9, 4, 0, delay, 0, 0))
        parts.append(b"\x2c" + struct.pack("<HHHHB", 0, 0, w, h, 0) + b"\x08")
        code = _lzw(idx)
        for i in range(0, len(code), 255):
            chunk = code[i:i + 255]
            parts.append(bytes([len(chunk)]) + chunk)
        parts.append(b"\x00")
    parts.append(b"\x3b")
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(b"".join(parts))
    os.replace(tmp, path)
    return path


def write_mp4(path, pngs, fps=12):
    """Render PNG files (same size) into an H.264 MP4 with Blender's FFmpeg. Returns path."""
    import bpy
    from expressive_addon.blender import compat
    if not pngs:
        raise ValueError("write_mp4 needs at least one frame")
    oiio = compat.import_oiio()
    spec = oiio.ImageInput.open(pngs[0]).spec()
    sc = bpy.data.scenes.new("Expressive movie")
    try:
        sc.render.resolution_x, sc.render.resolution_y = spec.width, spec.height
        sc.render.resolution_percentage = 100
        sc.render.fps = int(fps)
        strips = compat.sequencer_strips(sc)
        folder = os.path.dirname(pngs[0])
        s = strips.new_image("frames", pngs[0], 1, 1)
        for p in pngs[1:]:
            if os.path.dirname(p) != folder:
                raise ValueError("write_mp4: frames must share one folder")
            s.elements.append(os.path.basename(p))
        sc.frame_start, sc.frame_end = 1, len(pngs)
        compat.set_movie_output(sc.render.image_settings)
        sc.render.ffmpeg.format = 'MPEG4'
        sc.render.ffmpeg.codec = 'H264'
        sc.render.filepath = path
        sc.render.use_file_extension = False
        bpy.ops.render.render(animation=True, scene=sc.name)
    finally:
        bpy.data.scenes.remove(sc)
    if not os.path.isfile(path):
        raise RuntimeError("Blender wrote no movie at %r" % path)
    return path
