"""Surface patches: nearby, similarly facing points grouped together.

One definition, used wherever the package groups points by place and facing: the dense pool samples
its candidates per patch (:mod:`optcover.dense`), the joint model's representative rows are one
point per patch (:mod:`optcover.joint.rows`), and a large mesh's inspection points are one per patch
(:mod:`optcover.surface`).
"""

from __future__ import annotations

import numpy as np

#: 26 unit directions (the cube's faces, edges and corners): normal bins of the patches.
_BINS = np.array(
    [
        (x, y, z)
        for x in (-1, 0, 1)
        for y in (-1, 0, 1)
        for z in (-1, 0, 1)
        if (x, y, z) != (0, 0, 0)
    ],
    dtype=float,
)
_BINS /= np.linalg.norm(_BINS, axis=1)[:, None]


def surface_patches(points, normals, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Group points into patches of nearby, similarly facing points.

    Parameters
    ----------
    points : (n, 3) float, metres
    normals : (n, 3) float
        Unit normals.
    size : float, metres
        Side of the cubic cells.

    Returns
    -------
    labels : (n,) int
        Patch of each point, numbered in order of first appearance.
    representatives : (p,) int
        Per patch, the point nearest its centroid.
    """
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    cells = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
    direction = np.argmax(np.asarray(normals, dtype=float) @ _BINS.T, axis=1)
    key = np.column_stack([cells, direction])
    _, first, labels = np.unique(key, axis=0, return_index=True, return_inverse=True)
    labels = labels.reshape(-1)
    # renumber patches by first appearance: stable under reordering of np.unique's sort
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    labels = rank[labels]
    n = len(order)
    counts = np.bincount(labels, minlength=n)
    centroid = np.zeros((n, 3))
    np.add.at(centroid, labels, points)
    centroid /= counts[:, None]
    gap = np.linalg.norm(points - centroid[labels], axis=1)
    by = np.lexsort((gap, labels))  # per patch, nearest first
    starts = np.searchsorted(labels[by], np.arange(n))
    return labels, by[starts]


def patch_count(points, normals, size: float) -> int:
    """The number of patches :func:`surface_patches` makes of ``points (n, 3)`` (metres) with
    unit ``normals (n, 3)`` at cells of ``size`` metres, without labelling them."""
    return patch_counter(points, normals)(size)


def patch_counter(points, normals):
    """``count(size) -> int``: :func:`patch_count` of these points at any cell size, their normal
    bins and offsets computed once (a search over sizes)."""
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return lambda size: 0
    offset = points - points.min(axis=0)
    direction = np.argmax(np.asarray(normals, dtype=float) @ _BINS.T, axis=1)

    def count(size: float) -> int:
        cells = np.floor(offset / size).astype(np.int64)
        span = cells.max(axis=0) + 1
        if float(np.prod(span.astype(float))) * len(_BINS) < 2.0**62:  # one integer per patch
            key = ((cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]) * len(_BINS)
            return int(len(np.unique(key + direction)))
        return int(len(np.unique(np.column_stack([cells, direction]), axis=0)))

    return count
