"""Display images on disk (PNG through the bundled OpenImageIO)."""


import numpy as np

from .. import compat
from . import exr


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
    return exr.write_atomic(path, oiio.ImageSpec(w, h, c, "uint8"), data)


# --------------------------------------------------------------------------
# Blender images (bpy)

OWNER_KEY = "expressive_generated"


def find_own_image(name):
    import bpy
    img = bpy.data.images.get(name)
    if img is not None and img.get(OWNER_KEY):
        return img
    for img in bpy.data.images:
        if img.get(OWNER_KEY) == name:
            return img
    return None


def set_image(name, array, *, float_buffer=True, non_color=True):
    """Create or update the add-on's image ``name`` from a top-down (H, W, C) array.

    float_buffer + non_color: raw data (curvature, directions), stored 32-bit
    float and never colour-managed. Otherwise an 8-bit sRGB picture whose
    values are display-referred. An image of that name that the user made is
    left alone: Blender gives ours a new name (``.001``).
    """
    import bpy
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    h, w, c = a.shape
    if c > 4 or h < 1 or w < 1:
        raise ValueError("set_image needs (H, W) or (H, W, <=4), got %s" % (a.shape,))
    rgba = np.ones((h, w, 4), np.float32)
    rgba[:, :, :c] = a
    if c == 1:
        rgba[:, :, 1] = rgba[:, :, 2] = a[:, :, 0]
    img = find_own_image(name)
    if img is not None and (tuple(img.size) != (w, h) or img.is_float != float_buffer):
        bpy.data.images.remove(img)
        img = None
    if img is None:
        img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=float_buffer)
        img[OWNER_KEY] = name
    img.colorspace_settings.name = 'Non-Color' if non_color else 'sRGB'
    if non_color:
        img.alpha_mode = 'CHANNEL_PACKED'  # alpha is data too: never premultiply RGB by it
    if float_buffer and hasattr(img, "use_half_precision"):
        img.use_half_precision = False  # EEVEE would otherwise sample data as half floats
    # Blender stores rows bottom-up.
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1]).ravel())
    img.update()
    return img


def image_to_array(img, shape=None, channel=None):
    """Top-down float32 pixels of a Blender image, resampled (nearest) to ``shape`` if given."""
    w, h = img.size
    if w == 0 or h == 0:
        raise ValueError("image %r has no pixels (is its file missing?)" % img.name)
    buf = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(buf)
    a = buf.reshape(h, w, 4)[::-1]
    if shape is not None and tuple(shape) != (h, w):
        rows = ((np.arange(shape[0]) + 0.5) * h / shape[0]).astype(int)
        cols = ((np.arange(shape[1]) + 0.5) * w / shape[1]).astype(int)
        a = a[rows][:, cols]
    a = np.ascontiguousarray(a)
    return a if channel is None else a[:, :, channel].copy()
