"""A coarser copy of a large mesh that stays within a known distance of it, for collision BVHs.

A collision test against a mesh of millions of faces needs a BVH of as many (python-fcl: about
490 bytes a face, 511 MB at a million). The robot does not need that detail to stay clear: a copy
``M'`` such that every point of the structure ``M`` lies within ``deviation`` of ``M'`` is enough,
when the robot is tested against ``M'`` inflated by ``deviation`` (if a shape is farther than
``deviation`` from ``M'``, it misses ``M``). The copy is conservative, never exact: it may call a
configuration colliding that a test against ``M`` would pass, never the reverse.

The copy is made by **vertex clustering** (Rossignac and Borrel): vertices are merged per cubic
cell into their mean, and each face is mapped to the face of its vertices' cells. A point
``p = sum l_i v_i`` of a face then maps to ``p' = sum l_i r(v_i)`` on its image, at most
``max |v - r(v)|`` away (the ``deviation``, measured, not the cell's diagonal). An image that is
a proper triangle is a face of the copy; one that collapsed to an edge or a point lies on the
copy when that edge or point is an edge or a vertex of a proper face, and otherwise the original
face is kept as it is. So the bound holds for every point, whatever the mesh.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from trimesh import triangles

from ..errors import ConfigError
from .patches import unique_rows

log = logging.getLogger(__name__)

__all__ = ["CoveringCopy", "GridClusters", "cluster_vertices", "covering_copy", "grid_clusters"]

#: Least growth of the cell between attempts of :func:`covering_copy`.
CELL_GROWTH = 1.05

#: The largest deviation (m) :func:`covering_copy` accepts: every collision test inflates the
#: robot by it. A mesh that cannot be brought to ``max_faces`` within it (many small separate
#: parts, each kept whole) keeps the fewest faces found within it, or is its own copy.
MAX_DEVIATION = 0.02

#: Cells :func:`covering_copy` tries between the last within :data:`MAX_DEVIATION` and one past it.
SPLITS = 4


@dataclass(frozen=True)
class CoveringCopy:
    """A mesh whose surface lies within ``deviation`` of every point of another's.

    Attributes
    ----------
    vertices : (k, 3) float, metres
    faces : (f, 3) int64
    deviation : float, metres
        Every point of the original surface lies within this distance of this copy's surface
        (0: the copy is the original).
    cell : float, metres
        The clustering cell (0: none).
    """

    vertices: np.ndarray
    faces: np.ndarray
    deviation: float
    cell: float


@dataclass(frozen=True)
class GridClusters:
    """Vertex clustering on a grid of cubic cells (Rossignac and Borrel): the vertices in each
    cell merge into their mean, and each face becomes the face of its corners' cells.

    Attributes
    ----------
    centre : (k, 3) float, metres
        One vertex per cell holding a vertex of the mesh: the mean of those vertices.
    of_vertex : (n,) int
        The cell of each vertex of the mesh.
    corners : (f, 3) int
        The cell of each corner of each face (``of_vertex[faces]``).
    kept : (t,) int
        The faces whose corners fall in three different cells, one per set of three cells
        (the first in the mesh's order, whatever the winding), in the mesh's order.
    of_face : (f,) int
        For each face, the index into ``kept`` of the face it became, -1 if it collapsed.
    """

    centre: np.ndarray
    of_vertex: np.ndarray
    corners: np.ndarray
    kept: np.ndarray
    of_face: np.ndarray


def grid_clusters(vertices, faces, cell: float, lo=None) -> GridClusters:
    """:class:`GridClusters` of a mesh at cells of ``cell`` metres from ``lo`` ``(3,)`` (None: the
    vertices' lowest corner); the one vertex clustering of the package (the collision copy here,
    the drawn meshes of :mod:`optcover.outputs.decimate`)."""
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not cell > 0:
        raise ConfigError(f"cell must be positive, got {cell!r}")
    lo = vertices.min(axis=0) if lo is None else np.asarray(lo, dtype=float)
    _, of_vertex, counts = unique_rows(np.floor((vertices - lo) / cell).astype(np.int64))
    k = len(counts)
    centre = np.stack([np.bincount(of_vertex, vertices[:, d], k) for d in range(3)], axis=1)
    centre /= counts[:, None]
    corners = of_vertex[faces]
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    alive = np.flatnonzero((a != b) & (b != c) & (a != c))
    first, which, _ = unique_rows(np.sort(corners[alive], axis=1))
    order = np.argsort(first, kind="stable")  # kept faces in the mesh's order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    of_face = np.full(len(faces), -1, dtype=np.int64)
    of_face[alive] = rank[which]
    return GridClusters(centre, of_vertex, corners, alive[np.sort(first)], of_face)


def cluster_vertices(vertices, faces, cell: float) -> CoveringCopy:
    """The vertex-clustered copy of a mesh at ``cell`` (:func:`grid_clusters`), covering it (see
    the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (m, 3) int
    cell : float, metres
        Side of the cubic cells whose vertices merge (> 0).

    Returns
    -------
    CoveringCopy
        Proper faces first (each distinct one once), then the original faces whose collapsed
        image does not lie on them; ``deviation`` the largest distance a vertex moved.
    """
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    g = grid_clusters(vertices, faces, cell)
    k = len(g.centre)
    moved = np.linalg.norm(vertices - g.centre[g.of_vertex], axis=1)
    kept = g.corners[g.kept]
    # a collapsed image lies on the copy if it is a vertex (point) or an edge (segment) of it
    on_vertex = np.zeros(k, dtype=bool)
    on_vertex[kept.ravel()] = True
    edges = np.sort(np.concatenate([kept[:, [0, 1]], kept[:, [1, 2]], kept[:, [2, 0]]]), axis=1)
    edge_keys = np.unique(edges[:, 0] * k + edges[:, 1])
    a, b, c = g.corners[:, 0], g.corners[:, 1], g.corners[:, 2]
    point = (g.of_face < 0) & (a == b) & (b == c)
    segment = (g.of_face < 0) & ~point
    lost = np.zeros(len(faces), dtype=bool)
    lost[point] = ~on_vertex[a[point]]
    ends = np.sort(g.corners[segment], axis=1)  # (s, 3): the two distinct cells are min and max
    lost[segment] = ~_sorted_member(ends[:, 0] * k + ends[:, 2], edge_keys)
    extra = faces[lost]
    used, inverse = np.unique(extra.ravel(), return_inverse=True)
    out_vertices = np.vstack([g.centre, vertices[used]])
    out_faces = np.vstack([kept, k + inverse.reshape(-1, 3)]) if len(extra) else kept
    # a kept original face moved nothing; the bound over every vertex still holds. The
    # vertices of the faces that moved, as a mask (a sort of every corner took 3 of the 4 s of
    # an attempt on the 4 M-face bunny)
    moving = np.zeros(len(vertices), dtype=bool)
    moving[faces[~lost].ravel()] = True
    deviation = float(moved[moving].max()) if moving.any() else 0.0
    return CoveringCopy(out_vertices, out_faces.astype(np.int64), deviation, float(cell))


def _sorted_member(values: np.ndarray, sorted_unique: np.ndarray) -> np.ndarray:
    """``np.isin(values, sorted_unique)`` for a sorted array of distinct keys, by binary search
    (no sort of ``values``)."""
    if len(sorted_unique) == 0:
        return np.zeros(len(values), dtype=bool)
    at = np.minimum(np.searchsorted(sorted_unique, values), len(sorted_unique) - 1)
    return sorted_unique[at] == values


def covering_copy(vertices, faces, max_faces: int | None) -> CoveringCopy:
    """The mesh itself when it has at most ``max_faces`` faces (or ``max_faces`` is None), else
    its vertex-clustered copy (:func:`cluster_vertices`) at the first cell tried that leaves at
    most ``max_faces`` faces: from the side at which ``max_faces`` squares tile the surface, grown
    by the square root of the faces' excess (at least :data:`CELL_GROWTH`), while the deviation
    stays within :data:`MAX_DEVIATION` (then the fewest faces found within it, or the mesh
    itself, with a warning).

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (m, 3) int
    max_faces : int or None

    Returns
    -------
    CoveringCopy
    """
    vertices = np.asarray(vertices, dtype=float).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    itself = CoveringCopy(vertices, faces, 0.0, 0.0)
    if max_faces is None or len(faces) <= max_faces:
        return itself
    area = triangles.area(vertices[faces])
    # from the side at which max_faces squares tile the surface, or the largest whose
    # deviation (at most the cell's diagonal) is sure to stay within the bound
    cell = min(math.sqrt(max(float(area.sum()), 1e-12) / max_faces), MAX_DEVIATION / math.sqrt(3))
    extent = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    best, good, halvings = None, None, 0
    while cell <= 2 * extent:  # past it every vertex is in one cell
        copy = cluster_vertices(vertices, faces, cell)
        if copy.deviation > MAX_DEVIATION:
            # coarser cells only grow it (every test inflates the robot that much): back towards
            # the last cell within the bound, a few times, then stop
            if good is None or halvings >= SPLITS or cell < good * (1 + CELL_GROWTH) / 2:
                break
            cell, halvings = math.sqrt(good * cell), halvings + 1
            continue
        good = cell
        if best is None or len(copy.faces) < len(best.faces):
            best = copy
        if len(copy.faces) <= max_faces:
            break
        # faces go as the inverse square of the cell: aim at max_faces, a little beyond
        cell *= max(CELL_GROWTH, math.sqrt(len(copy.faces) / max_faces) * 1.02)
    if best is None or len(best.faces) >= len(faces):
        log.warning(
            "collision copy of the structure: no copy within %.3f m of the mesh has fewer faces "
            "(small separate parts keep their own); collided with all %d faces",
            MAX_DEVIATION, len(faces),
        )  # fmt: skip
        return itself
    if len(best.faces) > max_faces:
        log.warning(
            "collision copy of the structure: within %.3f m of the mesh, %d faces are the fewest "
            "(more than %d: small separate parts keep their own)",
            MAX_DEVIATION, len(best.faces), max_faces,
        )  # fmt: skip
    log.info(
        "collision copy of the structure: %d of %d faces (cells of %.4f m), every point of the "
        "surface within %.4f m of it",
        len(best.faces), len(faces), best.cell, best.deviation,
    )  # fmt: skip
    return best
