"""Default lit-sphere (MatCap) pictures of the "Expressive Lit Sphere" group.

A lit sphere is the picture of a shaded sphere; a surface takes the colour
found at its camera-space normal ``(x, y) * 0.5 + 0.5`` (Sloan et al. 2001,
thesis 3.3.1). The group reads two images by name: :data:`CONVEX` on
convexities and :data:`CONCAVE` in concavities (thesis fig. 3.6b).
:func:`ensure_images` paints simple defaults procedurally: a warm clay sphere
lit from the upper left with a highlight, and a darker, cooler one for the
hollows. Images the user made are never overwritten (see
:func:`images.set_image`), and our own images are only created, never
repainted, so a user who replaced their pixels keeps them.
"""

import numpy as np

from ..passes_io import images

CONVEX = "Expressive Lit Sphere"
CONCAVE = "Expressive Lit Sphere Concave"

#: Direction towards the light of the default pictures (x right, y up, z to the viewer).
_LIGHT = np.array([-0.45, 0.55, 0.70])

#: name -> (base colour, shadow colour, highlight colour), display-referred sRGB.
_PALETTES = {
    CONVEX: ((0.92, 0.72, 0.55), (0.22, 0.12, 0.10), (1.0, 0.97, 0.90)),
    CONCAVE: ((0.50, 0.46, 0.62), (0.06, 0.05, 0.12), (0.75, 0.75, 0.85)),
}


def sphere_normals(size):
    """(size, size, 3) unit normals of a sphere seen head-on, rows top-down.

    Outside the disc the normal of the nearest rim point (z = 0) is used, so
    bilinear lookups at the silhouette stay on the rim colour.
    """
    c = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(c, -c)              # y up: the first (top) row is y = +1
    r2 = x * x + y * y
    rim = np.sqrt(np.maximum(r2, 1e-12))
    inside = r2 < 1
    nx = np.where(inside, x, x / rim)
    ny = np.where(inside, y, y / rim)
    nz = np.sqrt(np.clip(1 - nx * nx - ny * ny, 0, 1))
    return np.dstack([nx, ny, nz]).astype(np.float32)


def paint(size, base, shadow, highlight, light=_LIGHT, shininess=24.0):
    """A (size, size, 3) lit sphere in [0, 1]: Lambert between ``shadow`` and
    ``base``, a soft wrap so the dark side keeps some shape, and a Phong
    highlight of colour ``highlight`` (viewer on +z)."""
    n = sphere_normals(size)
    l = np.asarray(light, np.float64)
    l = l / np.linalg.norm(l)
    nl = n @ l
    wrap = np.clip((nl + 0.3) / 1.3, 0, 1)          # soft terminator
    col = np.asarray(shadow) + (np.asarray(base) - np.asarray(shadow)) * wrap[..., None]
    r_z = 2 * nl * n[..., 2] - l[2]                 # reflected light . view (0, 0, 1)
    spec = np.where(nl > 0, np.clip(r_z, 0, 1) ** shininess, 0.0)[..., None]
    col = col * (1 - spec) + np.asarray(highlight) * spec
    return np.clip(col, 0, 1).astype(np.float32)


def _pack(img):
    """Pack a painted image into the .blend (generated pixels are not saved otherwise)."""
    try:
        img.pack()
    except RuntimeError:  # nothing to pack, or packing refused: the image still renders now
        pass


def ensure_images(size=256):
    """Create the default lit-sphere images that are missing; return ``{name: image}``.

    New images are packed into the .blend file. Existing images of ours are
    left as they are (the user may have replaced their pixels); afterwards every node of our groups that reads them is
    bound to them (:func:`node_builder.bind_images`).
    """
    from ..nodes import node_builder
    out = {}
    for name, (base, shadow, highlight) in _PALETTES.items():
        img = images.find_own_image(name)
        if img is None:
            img = images.set_image(name, paint(size, base, shadow, highlight),
                                   float_buffer=False, non_color=False)
            _pack(img)
        out[name] = img
    node_builder.bind_images()
    return out
