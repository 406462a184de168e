"""The descriptor as named image layers (EXR AOVs), and back.

Layer names are what outside compositors (Nuke, Fusion, Blender) show; each
is an (H, W) or (H, W, C) float32 array, rows top-down. Vectors are image
plane (x right, y up); curvature is convex-positive.
"""

import numpy as np

from .descriptor import Descriptor

#: Descriptor field -> EXR layer name.
LAYER_NAMES = {
    "k1": "k1", "k2": "k2", "dir1": "dir1", "dir2": "dir2", "mean": "mean_curvature",
    "gaussian": "gaussian_curvature", "tensor": "curvature_tensor", "gradient": "gradient",
    "silhouette": "silhouette", "crease": "crease", "conductance": "conductance", "valid": "valid",
}


def descriptor_layers(desc):
    """``{layer: array}`` for every field of a :class:`Descriptor` (``valid`` as 0/1)."""
    out = {}
    for field, layer in LAYER_NAMES.items():
        a = getattr(desc, field)
        out[layer] = a.astype(np.float32) if a.dtype == bool else a
    return out


def descriptor_from_layers(layers):
    """Rebuild a :class:`Descriptor` from :func:`descriptor_layers` output (e.g. read from EXR)."""
    missing = [name for name in LAYER_NAMES.values() if name not in layers]
    if missing:
        raise ValueError("not a descriptor: missing layer(s) %s" % ", ".join(missing))
    kw = {field: np.asarray(layers[layer], np.float32) for field, layer in LAYER_NAMES.items()}
    kw["valid"] = kw["valid"] > 0.5
    return Descriptor(**kw)
