"""Line quality measures on line images, in pure NumPy (issue 13).

Every measure takes a line image's alpha (coverage) in [0, 1], (H, W), rows
top-down, and is meant to be applied alike to our line layers and to
Freestyle's line pass of the same frame (``benchmarks/line_quality.py``):

* :func:`fragments` -- specks: connected components of line pixels
  (alpha > 0.5, 8-connected) with fewer than 12 pixels;
* :func:`aa_share` -- anti-aliasing: the share of the line's edge pixels
  whose alpha is strictly between 0.1 and 0.9 (edge pixels defined there);
* :func:`silhouette_coverage` -- the share of the object's outline pixels
  (from the depth pass) within 2 pixels of a line pixel;
* :func:`double_lines` -- doubled silhouettes: the share of the outline
  pixels whose cross-section along the depth gradient, within 4 px, crosses
  into ink (alpha > 0.5) more than once;
* :func:`flicker` -- temporal flicker: the residual between frame t's line
  image warped onto frame t+1 by frame t+1's Vector pass and frame t+1's own
  line image (:func:`warp_previous`, :func:`residual`), averaged over the pairs.

Blender's Vector pass (Cycles, motion blur off), as measured on bpy 4.5.15
and 5.2.3 (``tests/blender/test_lines_coherence.py`` checks it on a
translating cube): four channels per pixel, in pixels, x right and y *up*;

* X, Y: the displacement from where the surface seen at this pixel is now to
  where it was on the *previous* frame (``pos(t-1) - pos(t)``);
* Z, W: the displacement to the *next* frame with the opposite sign
  (``pos(t) - pos(t+1)``).

A backward warp of frame t onto frame t+1 therefore reads frame t, at each
pixel ``(row, col)`` of frame t+1, at ``(row - Y, col + X)`` with X, Y taken
from frame t+1's Vector pass. Background pixels have zero vectors.

No bpy here; connected components come from :mod:`core.components`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import components

__all__ = ["LINE_THRESHOLD", "FRAGMENT_PIXELS", "AA_LOW", "AA_HIGH", "OUTLINE_STEP",
           "COVERAGE_RADIUS", "Fragments", "line_mask", "fragments", "fragments_per_100k",
           "edge_pixels", "aa_share", "outline", "dilate_disk", "silhouette_coverage",
           "bilinear", "backward_warp", "source_offsets", "warp_previous", "residual",
           "flicker", "nearest_distance", "chamfer", "dilate", "moving_region", "double_lines"]

_F32 = np.float32

#: A pixel is a line pixel when its alpha is above this.
LINE_THRESHOLD = 0.5
#: Components of line pixels with fewer pixels than this are fragments (specks).
FRAGMENT_PIXELS = 12
#: Anti-aliased edge pixels have LOW < alpha < HIGH.
AA_LOW, AA_HIGH = 0.1, 0.9
#: A depth step is an outline when the far side is this much (relative) deeper.
OUTLINE_STEP = 0.02
#: An outline pixel is covered when a line pixel is within this many pixels.
COVERAGE_RADIUS = 2.0

#: The 8-neighbourhood as four forward offsets (row, col); with their
#: opposites they give all eight.
_FORWARD8 = ((0, 1), (1, 0), (1, 1), (1, -1))


def _alpha(image, what="alpha"):
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (2, 4):   # RGBA / grey-alpha: take the alpha
        a = a[..., -1]
    if a.ndim != 2:
        raise ValueError(f"{what} must have shape (H, W) (or (H, W, 4)); got {a.shape}")
    a = np.asarray(a, _F32)
    return np.where(np.isfinite(a), a, 0).astype(_F32)


def _pairs(h, w):
    """For each forward 8-neighbour offset: slices (a, b) such that image[a]
    and image[b] are the two ends of every pair at that offset."""
    out = []
    for dr, dc in _FORWARD8:
        c0, c1 = max(0, -dc), w - max(0, dc)
        a = (slice(0, h - dr), slice(c0, c1))
        b = (slice(dr, h), slice(c0 + dc, c1 + dc))
        out.append((a, b))
    return out


# ---------------------------------------------------------------------------
# fragments


def line_mask(alpha, threshold=LINE_THRESHOLD):
    """Line pixels: alpha > ``threshold`` (0.5)."""
    return _alpha(alpha) > threshold


@dataclass
class Fragments:
    """Result of :func:`fragments`."""

    count: int          # components with fewer than ``max_pixels`` pixels
    components: int     # all components of line pixels
    line_pixels: int    # pixels with alpha > threshold
    pixels: int         # pixels in the image
    sizes: np.ndarray   # pixel count of every component (label order)

    @property
    def per_100k(self):
        """Fragments per 100 000 image pixels (the photographs' measure)."""
        return 1e5 * self.count / max(self.pixels, 1)


def fragments(alpha, max_pixels=FRAGMENT_PIXELS, threshold=LINE_THRESHOLD):
    """Specks: 8-connected components of line pixels (alpha > ``threshold``)
    with fewer than ``max_pixels`` (12) pixels. Returns :class:`Fragments`."""
    m = line_mask(alpha, threshold)
    labels, n = components.label(m, connectivity=8)
    sizes, _ = components.component_stats(labels, n)
    sizes = sizes[1:]
    return Fragments(count=int(np.count_nonzero(sizes < max_pixels)), components=int(n),
                     line_pixels=int(m.sum()), pixels=int(m.size), sizes=sizes)


def fragments_per_100k(alpha, max_pixels=FRAGMENT_PIXELS, threshold=LINE_THRESHOLD):
    """:func:`fragments` per 100 000 pixels of the image."""
    return fragments(alpha, max_pixels, threshold).per_100k


# ---------------------------------------------------------------------------
# anti-aliasing


def edge_pixels(alpha, level=LINE_THRESHOLD):
    """The edge pixels of the line mask (alpha > ``level``), as a bool (H, W).

    Definition: for every pair of 8-neighbours (p, q) that straddle the
    mask's boundary, ``alpha(p) > level >= alpha(q)``, the one of the two
    whose alpha is nearer ``level`` is an edge pixel (p on a tie). That is
    the pixel that carries the edge: on a binary mask (alpha 0 or 1) it is
    a 0 or a 1 pixel, on an anti-aliased line the partly covered pixel on
    whichever side of the 0.5 level the boundary passes, on a Gaussian
    (pencil) profile the pixel nearest the half-height. Pixels of the line's
    interior and of the empty background are never edge pixels, whatever the
    line's width."""
    a = _alpha(alpha)
    h, w = a.shape
    out = np.zeros((h, w), bool)
    dist = np.abs(a - level)
    for sa, sb in _pairs(h, w):
        pa, pb = a[sa], a[sb]
        da, db = dist[sa], dist[sb]
        a_in = (pa > level) & (pb <= level)      # a inside, b outside
        b_in = (pb > level) & (pa <= level)      # b inside, a outside
        # the inside one wins a tie
        pick_a = (a_in & (da <= db)) | (b_in & (da < db))
        pick_b = (a_in & (db < da)) | (b_in & (db <= da))
        out[sa] |= pick_a
        out[sb] |= pick_b
    return out


def aa_share(alpha, low=AA_LOW, high=AA_HIGH, level=LINE_THRESHOLD):
    """Anti-aliasing share: the share of :func:`edge_pixels` with
    ``low < alpha < high`` (0.1, 0.9). 0 for a binary mask; about 0.6 for a
    box-filtered (exact-coverage) curved line of any width (its edge pixels
    are partly covered except where the boundary runs near a pixel edge or a
    diagonal pair straddles it with a large jump); above 0.7 for a Gaussian
    (pencil) profile of sigma 1 px.
    NaN when the image has no edge pixels (no line)."""
    a = _alpha(alpha)
    e = edge_pixels(a, level)
    n = int(e.sum())
    if n == 0:
        return float("nan")
    v = a[e]
    return float(np.count_nonzero((v > low) & (v < high)) / n)


# ---------------------------------------------------------------------------
# silhouette coverage


def _valid_depth(depth):
    d = np.asarray(depth, np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must have shape (H, W); got {d.shape}")
    valid = np.isfinite(d) & (d > 0) & (d < 1e9)
    return d, valid


def outline(depth, step=OUTLINE_STEP, coverage=None):
    """The object's outline pixels, bool (H, W): object pixels (finite depth
    > 0, or ``coverage`` when given) with an 8-neighbour that is background
    (depth inf, NaN, <= 0 or huge, or outside ``coverage``) or whose depth is
    more than ``step`` (2 %) larger: the near side of every silhouette and of
    every depth step over 2 %. Image borders are not outlines."""
    d, valid = _valid_depth(depth)
    if coverage is not None:
        valid = valid & np.asarray(coverage, bool)
    h, w = d.shape
    far = np.where(valid, d, np.inf)
    out = np.zeros((h, w), bool)
    for sa, sb in _pairs(h, w):
        da, db = far[sa], far[sb]
        va, vb = valid[sa], valid[sb]
        with np.errstate(invalid="ignore"):
            out[sa] |= va & (db > (1.0 + step) * da)   # b background (inf) or deeper
            out[sb] |= vb & (da > (1.0 + step) * db)
    return out


def dilate_disk(mask, radius):
    """Binary dilation of ``mask`` by the disk of pixel offsets with
    dr^2 + dc^2 <= radius^2."""
    m = np.asarray(mask, bool)
    h, w = m.shape
    r = int(np.floor(radius))
    p = np.pad(m, r)
    out = np.zeros_like(m)
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            if dr * dr + dc * dc <= radius * radius:
                out |= p[r + dr:r + dr + h, r + dc:r + dc + w]
    return out


def silhouette_coverage(alpha, depth, radius=COVERAGE_RADIUS, step=OUTLINE_STEP,
                        threshold=LINE_THRESHOLD, coverage=None):
    """Share of the :func:`outline` pixels of ``depth`` within ``radius`` (2)
    pixels (Euclidean) of a line pixel (alpha > ``threshold``). NaN when the
    depth has no outline."""
    ol = outline(depth, step, coverage)
    n = int(ol.sum())
    if n == 0:
        return float("nan")
    a = _alpha(alpha)
    if a.shape != ol.shape:
        raise ValueError(f"alpha {a.shape} and depth {ol.shape} differ in size")
    near = dilate_disk(a > threshold, radius)
    return float(np.count_nonzero(near & ol) / n)


def double_lines(alpha, depth, reach=4.0, step=0.5, threshold=LINE_THRESHOLD):
    """Share of the :func:`outline` pixels whose cross-section has two
    separate lines: ``alpha`` read bilinearly every ``step`` px along the
    direction of the contour line type (``lines.features("contour")``: the
    depth gradient, the background replaced by a far plane), from ``-reach``
    to ``+reach`` px, goes above ``threshold`` more than once. One line
    across each silhouette gives 0. NaN when the depth has no outline."""
    from .lines import features
    a = _alpha(alpha)
    d, valid = _valid_depth(depth)
    if a.shape != d.shape:
        raise ValueError(f"alpha {a.shape} and depth {d.shape} differ in size")
    ol = outline(depth)
    if not valid.any() or not ol.any():
        return float("nan")
    _h, theta = features("contour", depth=np.where(valid, d, np.inf).astype(_F32))
    r, c = np.nonzero(ol & np.any(theta != 0, axis=2))
    if r.size == 0:
        return float("nan")
    ux, uy = theta[r, c, 0], theta[r, c, 1]
    above = np.stack([bilinear(a, r - t * uy, c + t * ux) > threshold
                      for t in np.arange(-reach, reach + 1e-6, step, dtype=_F32)], axis=1)
    runs = above[:, 0].astype(int) + (above[:, 1:] & ~above[:, :-1]).sum(axis=1)
    return float(np.count_nonzero(runs >= 2) / r.size)


# ---------------------------------------------------------------------------
# warping and temporal flicker


def bilinear(image, rows, cols):
    """``image`` ((H, W) or (H, W, C)) sampled bilinearly at float ``rows``,
    ``cols`` ((H', W')), edge-clamped. Integer coordinates read exact pixels."""
    img = np.asarray(image, _F32)
    H, W = img.shape[:2]
    r = np.clip(np.asarray(rows, np.float64), 0, H - 1)
    c = np.clip(np.asarray(cols, np.float64), 0, W - 1)
    r0 = np.minimum(np.floor(r).astype(np.intp), max(H - 2, 0))
    c0 = np.minimum(np.floor(c).astype(np.intp), max(W - 2, 0))
    r1 = np.minimum(r0 + 1, H - 1)
    c1 = np.minimum(c0 + 1, W - 1)
    fr = (r - r0).astype(_F32)
    fc = (c - c0).astype(_F32)
    if img.ndim == 3:
        fr, fc = fr[..., None], fc[..., None]
    top = img[r0, c0] * (1 - fc) + img[r0, c1] * fc
    bot = img[r1, c0] * (1 - fc) + img[r1, c1] * fc
    return (top * (1 - fr) + bot * fr).astype(_F32)


def backward_warp(image, dcol, drow):
    """Backward warp: ``out[r, c] = image(r + drow[r, c], c + dcol[r, c])``.

    ``dcol``, ``drow`` ((H, W), or scalars) give, at every pixel of the
    *target* frame, the offset to where its content is in ``image``."""
    img = np.asarray(image, _F32)
    H, W = img.shape[:2]
    rows, cols = np.mgrid[0:H, 0:W].astype(np.float64)
    return bilinear(img, rows + np.asarray(drow, np.float64), cols + np.asarray(dcol, np.float64))


def source_offsets(vector):
    """(dcol, drow) for :func:`backward_warp` from the Vector pass ((H, W, 4)
    or (H, W, 2), rows top-down) of the frame warped *onto*: the previous
    frame's content at a pixel is at ``+X`` columns and ``-Y`` rows (Y is up)."""
    v = np.asarray(vector, _F32)
    if v.ndim != 3 or v.shape[2] < 2:
        raise ValueError(f"vector must have shape (H, W, 2 or 4); got {v.shape}")
    v = np.where(np.isfinite(v[..., :2]), v[..., :2], 0)
    return v[..., 0], -v[..., 1]


def warp_previous(image_prev, vector_next):
    """Frame t (``image_prev``) warped onto frame t+1 with frame t+1's Vector pass."""
    dcol, drow = source_offsets(vector_next)
    return backward_warp(image_prev, dcol, drow)


def residual(predicted, target):
    """Normalised L1 residual of two line images (alpha or coverage in [0, 1]):

        sum |predicted - target| / sum (predicted + target)

    in [0, 1]: 0 when they are equal, 1 when the lines do not overlap at all;
    for binary masks it is 1 - Dice overlap. It counts a line pixel that moved
    as one miss where it was and one where it is, relative to how much line
    there is, so it does not depend on line length or image size."""
    p = np.asarray(predicted, np.float64)
    t = np.asarray(target, np.float64)
    if p.shape != t.shape:
        raise ValueError(f"shapes differ: {p.shape} and {t.shape}")
    den = float(np.sum(p) + np.sum(t))
    if den <= 0:
        raise ValueError("both line images are empty: the residual is undefined")
    return float(np.sum(np.abs(p - t)) / den)


def flicker(alphas, vectors, region=None):
    """Temporal flicker of a line sequence: the mean over consecutive pairs
    (t, t+1) of ``residual(warp_previous(alphas[t], vectors[t+1]), alphas[t+1])``.

    alphas  : sequence of (H, W) line alphas (or RGBA), frames in order
    vectors : the frames' Vector passes (H, W, 4), same order (``vectors[0]``
              is not used)
    region  : optional bool (H, W) or callable vector -> bool mask (e.g.
              :func:`moving_region`): measure inside it only.
    0 for lines that follow the surface exactly; the residual of two unrelated
    line images is about 1."""
    a = [_alpha(x) for x in alphas]
    if len(a) < 2 or len(vectors) != len(a):
        raise ValueError("flicker needs at least two frames and one Vector pass per frame; "
                         f"got {len(a)} line images and {len(vectors)} vector passes")
    out = []
    for t in range(len(a) - 1):
        w = warp_previous(a[t], vectors[t + 1])
        b = a[t + 1]
        if region is not None:
            m = region(vectors[t + 1]) if callable(region) else np.asarray(region, bool)
            w, b = w * m, b * m
        out.append(residual(w, b))
    return float(np.mean(out))


def nearest_distance(points_from, points_to, chunk=2048):
    """For each (row, col) in ``points_from`` ((N, 2)), the Euclidean distance
    to the nearest point of ``points_to`` ((M, 2)); brute force in chunks
    (for small images)."""
    a = np.asarray(points_from, np.float32)
    b = np.asarray(points_to, np.float32)
    if len(b) == 0:
        return np.full(len(a), np.inf, np.float32)
    out = np.empty(len(a), np.float32)
    b2 = (b * b).sum(1)
    for i in range(0, len(a), chunk):
        x = a[i:i + chunk]
        d2 = (x * x).sum(1)[:, None] + b2[None, :] - 2 * x @ b.T
        out[i:i + chunk] = np.sqrt(np.maximum(d2.min(1), 0))
    return out


def chamfer(predicted, target, threshold=LINE_THRESHOLD):
    """Symmetric mean chamfer distance in pixels between the line pixels
    (alpha > ``threshold``) of two line images: the mean, over the line pixels
    of each image, of the distance to the nearest line pixel of the other,
    averaged over both directions. Unlike :func:`residual` it hardly depends
    on line width: lines one pixel apart give about 1 whatever their width."""
    pa = np.argwhere(np.asarray(predicted) > threshold)
    pb = np.argwhere(np.asarray(target) > threshold)
    if len(pa) == 0 or len(pb) == 0:
        raise ValueError("a line image has no line pixels: the chamfer distance is undefined")
    return float(0.5 * (nearest_distance(pa, pb).mean() + nearest_distance(pb, pa).mean()))


def dilate(mask, radius):
    """Binary dilation of ``mask`` by a (2 radius + 1)^2 square."""
    m = np.asarray(mask, bool)
    H, W = m.shape
    p = np.pad(m, radius)
    out = np.zeros_like(m)
    for dr in range(2 * radius + 1):
        for dc in range(2 * radius + 1):
            out |= p[dr:dr + H, dc:dc + W]
    return out


def moving_region(vector, radius=3, min_motion=0.05):
    """Pixels whose Vector pass (X, Y) moves by more than ``min_motion``
    pixels, dilated by ``radius``: the moving objects and their outlines."""
    v = np.nan_to_num(np.asarray(vector, np.float32)[..., :2])
    return dilate(np.hypot(v[..., 0], v[..., 1]) > min_motion, radius)
