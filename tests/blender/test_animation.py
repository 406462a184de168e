"""Gallery animations: the GIF encoder (decoded back by OpenImageIO) and the MP4 writer."""

import os
import struct

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from demo_blend import animation  # noqa: E402
from expressive_addon.blender import compat
from expressive_addon.blender.passes_io import images


def decode_gif(path):
    """An independent GIF reader (the bundled OpenImageIO has none): frames as (H, W, 3)."""
    data = open(path, "rb").read()
    assert data[:6] == b"GIF89a" and data[-1:] == b"\x3b"
    w, h, flags = struct.unpack("<HHB", data[6:11])
    pos = 13
    pal = None
    if flags & 0x80:
        n = 2 << (flags & 7)
        pal = np.frombuffer(data[pos:pos + 3 * n], np.uint8).reshape(n, 3)
        pos += 3 * n
    frames, loop = [], False
    while data[pos] != 0x3B:
        if data[pos] == 0x21:                      # extension: label, sub-blocks
            loop |= data[pos + 3:pos + 14] == b"NETSCAPE2.0"
            pos += 2
            while data[pos]:
                pos += data[pos] + 1
            pos += 1
            continue
        assert data[pos] == 0x2C
        _, _, fw, fh, fl = struct.unpack("<HHHHB", data[pos + 1:pos + 10])
        assert (fw, fh) == (w, h) and not fl & 0x80
        min_size = data[pos + 10]
        pos += 11
        code = bytearray()
        while data[pos]:
            code += data[pos + 1:pos + 1 + data[pos]]
            pos += data[pos] + 1
        pos += 1
        bits = int.from_bytes(bytes(code), "little")
        clear, end = 1 << min_size, (1 << min_size) + 1
        out, k, width, table, prev = [], 0, min_size + 1, None, None
        while True:
            c = (bits >> k) & ((1 << width) - 1)
            k += width
            if c == clear:
                table = [[i] for i in range(clear)] + [None, None]
                width, prev = min_size + 1, None
                continue
            if c == end:
                break
            if c < len(table):
                entry = table[c]
                if prev is not None:
                    table.append(prev + entry[:1])
            else:
                entry = prev + prev[:1]
                table.append(entry)
            out += entry
            prev = entry
            if len(table) == (1 << width) and width < 12:
                width += 1
        frames.append(pal[np.array(out, np.uint8).reshape(h, w)])
    assert loop
    return frames


def test_gif_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    h, w = 37, 53
    frames = []
    for i in range(4):
        f = np.zeros((h, w, 3), np.uint8)
        f[..., 0] = np.linspace(0, 255, w)[None].astype(np.uint8)
        f[..., 1] = 40 * i
        f[5:20, 5 + 5 * i:25 + 5 * i] = (0, 0, 0)           # a moving black square
        f[30:, :10] = rng.integers(0, 255, (h - 30, 10, 3))   # noise: > 256 colours in all
        frames.append(f)
    path = animation.write_gif(str(tmp_path / "a.gif"), frames, fps=10)
    pal, lut = animation.palette_of(frames)
    decoded = decode_gif(path)
    assert len(decoded) == 4
    for f, d in zip(frames, decoded):
        assert np.array_equal(d, pal[animation.indices(f, lut)])
    # Few colours: the gradient and the black square survive within the palette's 5-bit grid.
    assert np.abs(decoded[2][:28].astype(int) - frames[2][:28].astype(int)).max() <= 8
    assert np.all(decoded[3][5:20, 20:40] <= 8)


def test_lzw_handles_table_resets(tmp_path):
    rng = np.random.default_rng(0)
    f = rng.integers(0, 255, (200, 200, 3)).astype(np.uint8)    # forces 4096-code clears
    frames = [f, np.zeros_like(f)]
    path = animation.write_gif(str(tmp_path / "n.gif"), frames)
    pal, lut = animation.palette_of(frames)
    got = decode_gif(path)
    assert np.array_equal(got[0], pal[animation.indices(f, lut)])
    assert np.array_equal(got[1], pal[animation.indices(frames[1], lut)])


def test_mp4_from_png_frames(tmp_path):
    pngs = []
    for i in range(3):
        p = str(tmp_path / ("f.%04d.png" % (i + 1)))
        images.write_png(p, np.full((32, 48, 3), i / 3, np.float32))
        pngs.append(p)
    out = animation.write_mp4(str(tmp_path / "m.mp4"), pngs, fps=12)
    with open(out, "rb") as fh:
        head = fh.read(12)
    assert head[4:8] == b"ftyp"
    assert "Expressive movie" not in bpy.data.scenes
