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
    first, labels, _ = unique_rows(_patch_keys(points - points.min(axis=0), _bins(normals), size))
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


def patch_counter(points, normals):
    """``count(size) -> int``: the number of patches :func:`surface_patches` makes of ``points
    (n, 3)`` (metres) with unit ``normals (n, 3)`` at cells of ``size`` metres, without labelling
    them; the normal bins and offsets computed once (a search over sizes)."""
    points = np.asarray(points, dtype=float)
    if len(points) == 0:
        return lambda size: 0
    offset, direction = points - points.min(axis=0), _bins(normals)
    return lambda size: len(unique_rows(_patch_keys(offset, direction, size))[0])


def _bins(normals) -> np.ndarray:
    """``(n,) int``: the normal bin of each unit normal."""
    return np.argmax(np.asarray(normals, dtype=float) @ _BINS.T, axis=1)


def _patch_keys(offset: np.ndarray, direction: np.ndarray, size: float) -> np.ndarray:
    """``(n, 4) int64``: the cell (of ``size`` metres) of each offset ``(n, 3)`` from the points'
    lowest corner, and its normal bin: one row per patch."""
    return np.column_stack([np.floor(offset / size).astype(np.int64), direction])


def unique_rows(rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_index=True, return_inverse=True, return_counts=True)``
    without the rows themselves, for non-negative integer rows ``(n, d)``: each row packed into
    one int64 where their spans allow (a 1-D unique, several times faster), else row-wise.

    Returns
    -------
    first : (u,) int
        The index of each distinct row's first occurrence, distinct rows in sorted order.
    inverse : (n,) int
        The distinct row of each row.
    counts : (u,) int
    """
    rows = np.asarray(rows, dtype=np.int64)
    rows = rows.reshape(len(rows), -1)
    span = rows.max(axis=0) + 1 if len(rows) else np.ones(rows.shape[1], dtype=np.int64)
    if float(np.prod(span.astype(float))) < 2.0**62:
        key = np.zeros(len(rows), dtype=np.int64)
        for d in range(rows.shape[1]):  # mixed radix: the same order as the rows' own
            key = key * span[d] + rows[:, d]
        _, first, inverse, counts = np.unique(
            key, return_index=True, return_inverse=True, return_counts=True
        )
    else:
        _, first, inverse, counts = np.unique(
            rows, axis=0, return_index=True, return_inverse=True, return_counts=True
        )
    return first, inverse.reshape(-1), counts
