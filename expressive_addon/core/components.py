"""Connected components of a binary image, in pure NumPy.

Used by the line stage to tell a line from a speck (hysteresis and minimum
length, :func:`expressive_addon.core.lines.hysteresis`) and by the line
quality measures (``benchmarks/line_quality.py``). Blender bundles no SciPy,
so this is a vectorised union-find: every pass hooks the larger root of each
edge onto the smaller one (``np.minimum.at``), then shortcuts the parent
pointers until every pixel points at its root; it stops when no edge joins
two roots. A component of diameter D is found in O(log D) passes in
practice. Labels are deterministic: components are numbered 1..n in the
order of their first pixel in row-major order.
"""

from __future__ import annotations

import numpy as np

__all__ = ["label", "component_stats"]

#: Forward neighbour offsets (row, col) whose union with their opposites is
#: the 8-neighbourhood (4-connectivity uses the first two).
_FORWARD8 = ((0, 1), (1, 0), (1, 1), (1, -1))


def label(mask, connectivity=8):
    """Connected components of ``mask`` (H, W) bool.

    connectivity : 8 (default, diagonal neighbours join) or 4.
    Returns ``(labels, n)``: labels (H, W) int32, 0 outside the mask and
    1..n inside, numbered by the first pixel of each component in row-major
    order.
    """
    m = np.asarray(mask, bool)
    if m.ndim != 2:
        raise ValueError(f"mask must have shape (H, W); got {m.shape}")
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8; got {connectivity!r}")
    H, W = m.shape
    out = np.zeros((H, W), np.int32)
    flat = np.flatnonzero(m)
    n_px = flat.size
    if n_px == 0:
        return out, 0
    # compact index of each mask pixel
    comp = np.full(H * W, -1, np.int64)
    comp[flat] = np.arange(n_px)
    comp = comp.reshape(H, W)
    ea, eb = [], []
    for dr, dc in _FORWARD8[:2 if connectivity == 4 else 4]:
        r0, r1 = 0, H - dr
        c0, c1 = max(0, -dc), W - max(0, dc)
        a = comp[r0:r1, c0:c1]
        b = comp[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        both = (a >= 0) & (b >= 0)
        ea.append(a[both])
        eb.append(b[both])
    ea = np.concatenate(ea)
    eb = np.concatenate(eb)
    parent = np.arange(n_px, dtype=np.int64)
    while ea.size:
        ra, rb = parent[ea], parent[eb]
        diff = ra != rb
        if not diff.any():
            break
        ra, rb = ra[diff], rb[diff]
        ea, eb = ea[diff], eb[diff]
        np.minimum.at(parent, np.maximum(ra, rb), np.minimum(ra, rb))
        while True:
            pp = parent[parent]
            if np.array_equal(pp, parent):
                break
            parent = pp
    # roots are the smallest compact index of their component, so numbering
    # roots in increasing order numbers components by their first pixel
    roots, inv = np.unique(parent, return_inverse=True)
    out.reshape(-1)[flat] = (inv.reshape(-1) + 1).astype(np.int32)
    return out, int(roots.size)


def component_stats(labels, n, values=None):
    """Per-component pixel counts and, with ``values`` (H, W), the maximum of
    ``values`` over each component. Returns ``(sizes, maxima)``, arrays of
    length n + 1 indexed by label (entry 0 is the background: size of the
    unlabelled area, maximum -inf); maxima is None without values."""
    lab = np.asarray(labels).reshape(-1)
    sizes = np.bincount(lab, minlength=n + 1)
    if values is None:
        return sizes, None
    v = np.asarray(values, np.float64).reshape(-1)
    mx = np.full(n + 1, -np.inf)
    np.maximum.at(mx, lab, v)
    mx[0] = -np.inf
    return sizes, mx
