"""Display images on disk (PNG through the bundled OpenImageIO)."""

import os

import numpy as np

from . import compat


def write_png(path, image):
    """Write a float image in [0, 1] (H, W), (H, W, 3) or (H, W, 4), rows top-down, as 8-bit PNG.

    The values are written as given (display-referred); the write is atomic.
    """
    oiio = compat.import_oiio()
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError("write_png needs (H, W), (H, W, 3) or (H, W, 4), got %s" % (a.shape,))
    data = np.ascontiguousarray(np.round(np.clip(a, 0, 1) * 255).astype(np.uint8))
    h, w, c = data.shape
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, ".%s.tmp.png" % os.path.basename(path))
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise OSError("OpenImageIO cannot write PNG %r: %s" % (path, oiio.geterror()))
    try:
        if not out.open(tmp, oiio.ImageSpec(w, h, c, "uint8")) or not out.write_image(data):
            raise OSError("writing %r failed: %s" % (path, out.geterror()))
        out.close()
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path
