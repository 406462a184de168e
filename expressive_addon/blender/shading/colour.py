"""Scene-linear render colours to display colours, as Blender shows them.

Lines are drawn in display space (the colour an artist picks is the colour
seen), over the render converted with the scene's own colour management:
view transform (Standard, AgX, Filmic, ...), display device, exposure and
gamma, through the bundled OpenImageIO with Blender's OpenColorIO config.
No bpy call is needed once the settings are read, so this is safe inside
render handlers. Looks other than None are not applied (a warning says so).
"""

import os

import numpy as np

from .. import compat


def ocio_config():
    """Path of Blender's own OpenColorIO config, or None."""
    import bpy
    path = os.path.join(bpy.utils.resource_path('LOCAL'), "datafiles", "colormanagement",
                        "config.ocio")
    return path if os.path.isfile(path) else None


def view_settings(scene):
    """The plain colour-management settings of ``scene`` (read on the main thread)."""
    vs, ds = scene.view_settings, scene.display_settings
    return {"display": ds.display_device, "view": vs.view_transform, "look": vs.look,
            "exposure": float(vs.exposure), "gamma": float(vs.gamma)}


def srgb_encode(rgb):
    """The sRGB transfer function (Blender's Standard view on an sRGB display)."""
    x = np.clip(np.asarray(rgb, np.float32), 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).astype(np.float32)


def to_display(rgb, settings, warnings=None):
    """(H, W, 3) scene-linear Rec.709 -> display-referred (H, W, 3) in [0, 1]."""
    a = np.nan_to_num(np.asarray(rgb, np.float32)[..., :3], nan=0.0, posinf=0.0, neginf=0.0)
    a = a * np.float32(2.0 ** settings.get("exposure", 0.0))
    view = settings.get("view", "Standard")
    if settings.get("look") not in (None, "", "None") and warnings is not None:
        warnings.append("look %r is not applied to the lines' background" % settings["look"])
    out = None if view == "Raw" else _ocio(a, settings.get("display", "sRGB"), view)
    if out is None:
        if view != "Raw" and view != "Standard" and warnings is not None:
            warnings.append("view transform %r unavailable: used Standard" % view)
        out = a if view == "Raw" else srgb_encode(a)
    g = settings.get("gamma", 1.0)
    if g and g != 1.0:
        out = np.power(np.clip(out, 0, 1), 1.0 / g)
    return np.clip(out, 0, 1).astype(np.float32)


def _ocio(a, display, view):
    cfg = ocio_config()
    if cfg is None:
        return None
    oiio = compat.import_oiio()
    h, w = a.shape[:2]
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), np.ascontiguousarray(a))
    for src in ("Linear Rec.709", "Linear"):
        res = oiio.ImageBufAlgo.ociodisplay(buf, display, view, src, colorconfig=cfg)
        if not res.has_error:
            return np.asarray(res.get_pixels(oiio.FLOAT), np.float32).reshape(h, w, 3)
    return None
