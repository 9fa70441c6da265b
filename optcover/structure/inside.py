"""Repeated "inside a closed body?" queries, answered from a grid worked out once per body.

:func:`optcover.structure.surface.inside_closed_bodies` is the one definition of inside the
structure; it casts rays for every point it is asked about. Collision checks ask it about a few
points at a time, many thousand times over (each robot part's centre, from each base pose of a
parking tolerance, at every sample of every arm motion), and each call costs about a millisecond
whatever its size. :class:`InsideQuery` gives the same answers from a grid: a point whose
nearest grid point is far enough from the surface that the segment between them crosses none has
that grid point's answer; a point near the surface is asked of the definition directly. The grid
points far from the surface fall into connected sets none of whose neighbour-to-neighbour
segments crosses it: the definition is asked once per set, when the grid is built (before, once
per grid point on its first query: 10,833 of the 17,872 queries of the bundled tank's mission at
seed 2 cast rays, 4 s).

A grid of spacing ``pitch`` over a body's box: points of the surface no farther than ``pitch``
from any of it (:func:`~optcover.structure.surface.surface_samples`) each mark their nearest grid
point, and the Euclidean distance transform gives ``e(g)``, the distance of grid point ``g`` to
the nearest mark. A surface point is within ``pitch`` of a sample, a sample within
``h = pitch sqrt(3) / 2`` of its mark, and a query point
within ``h`` of its grid point, so the surface is farther than ``h`` from ``g`` (and the segment
from the query point to ``g`` crosses none) when ``e(g) > 2 h + pitch``.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .surface import inside_closed_bodies, surface_samples

log = logging.getLogger(__name__)

__all__ = ["InsideQuery", "surface_distance_grid"]

#: Grid points per body at most (a bool and an int8 each kept; the distance transform's float64
#: and index arrays while it is built).
MAX_CELLS = 4_000_000
#: Surface points the grid's samples may make, about (``body.area / pitch**2``).
MAX_VERTICES = 2_000_000


def surface_distance_grid(vertices, faces, lo, shape, pitch: float) -> np.ndarray:
    """``e(g)`` on the grid of ``shape`` points ``pitch`` metres apart from ``lo (3,)``: each
    grid point's distance (m) to the nearest grid point marked by a sample of the mesh's
    surface (:func:`~optcover.structure.surface.surface_samples` at ``pitch``: every surface
    point within ``pitch`` of one, each within ``pitch sqrt(3) / 2`` of its mark). Samples off
    the grid mark its nearest boundary point."""
    from scipy.ndimage import distance_transform_edt

    samples = surface_samples(vertices, faces, pitch)
    idx = np.rint((samples - np.asarray(lo, dtype=float)) / pitch).astype(np.int64)
    np.clip(idx, 0, np.array(shape) - 1, out=idx)
    marks = np.zeros(shape, dtype=bool)
    marks[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return distance_transform_edt(~marks, sampling=pitch)


class _BodyGrid:
    """One closed body's grid: each grid point's answer (0 out, 1 in; -1: the point near the
    surface, or in a set left to the definition), deciding the points of its cell."""

    def __init__(self, body, max_cells: int):
        self.body = body
        lo, hi = (np.asarray(b, dtype=float) for b in body.bounds)
        extent = np.maximum(hi - lo, 1e-6)
        pitch = (float(np.prod(extent)) / max_cells) ** (1 / 3)
        # a thin body: its surface, not its volume, bounds the samples (MAX_VERTICES)
        pitch = max(pitch, math.sqrt(float(body.area) / MAX_VERTICES), 1e-4)
        while np.prod(np.ceil((extent + 2 * pitch) / pitch) + 1) > max_cells:  # with the padding
            pitch *= 1.1
        self.pitch = pitch
        self.lo = lo - pitch
        self.shape = tuple(int(math.ceil(v)) + 1 for v in (extent + 2 * pitch) / pitch)
        edt = surface_distance_grid(body.vertices, body.faces, self.lo, self.shape, pitch)
        self.answer = self._component_answers(edt > math.sqrt(3) * pitch + pitch)
        log.debug("inside query: grid %s at %.3f m", self.shape, pitch)

    def _component_answers(self, safe: np.ndarray) -> np.ndarray:
        """Each ``safe`` grid point's answer (the points far from the surface; 0 out, 1 in, -1
        elsewhere), by the definition at the first and last point of each connected set of
        safe points (face neighbours): the surface is
        farther than ``h = pitch sqrt(3) / 2`` from each safe point, and every point of the
        segment between two neighbours lies within ``pitch / 2 < h`` of one of them, so no
        segment crosses the surface and a set lies wholly inside or wholly outside the body.
        Asked once for all sets: a set whose two answers differ (a ray cast gone wrong) is left
        to the definition point by point (-1). A query for a point far from the surface then
        casts no ray."""
        from scipy.ndimage import label

        labels, n = label(safe)
        answer = np.full(self.shape, -1, dtype=np.int8)
        if n == 0:
            return answer
        flat = labels.ravel()
        _, first = np.unique(flat, return_index=True)  # the first point of each set (and of 0)
        _, last = np.unique(flat[::-1], return_index=True)
        last = len(flat) - 1 - last
        keep = flat[first] != 0
        first, last = first[keep], last[keep]
        ends = np.concatenate([first, last])
        points = self.lo + np.column_stack(np.unravel_index(ends, self.shape)) * self.pitch
        inside = inside_closed_bodies((self.body,), points)
        per_set = np.full(n + 1, -1, dtype=np.int8)
        agree = inside[: len(first)] == inside[len(first) :]
        per_set[flat[first][agree]] = inside[: len(first)][agree]
        answer[safe] = per_set[labels[safe]]
        return answer

    def contains(self, points: np.ndarray) -> np.ndarray:
        idx = np.rint((points - self.lo) / self.pitch).astype(np.int64)
        within = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)
        out = np.zeros(len(points), dtype=bool)
        cells = np.zeros(len(points), dtype=bool)
        cells[within] = self.answer[idx[within, 0], idx[within, 1], idx[within, 2]] >= 0
        direct = ~cells
        if direct.any():
            out[direct] = inside_closed_bodies((self.body,), points[direct])
        if cells.any():
            i = idx[cells]
            out[cells] = self.answer[i[:, 0], i[:, 1], i[:, 2]] == 1
        return out


class InsideQuery:
    """Whether points lie inside one of a structure's closed bodies: the answers of
    :func:`~optcover.structure.surface.inside_closed_bodies`, remembered on a grid per body.

    The grids are built on the first query (a body's surface sampled at the grid's pitch, a
    distance transform and a labelling of the points far from the surface: about a second for
    the bundled tank); the query object owns them and answers only for the bodies it was made
    with.

    Parameters
    ----------
    bodies : sequence of trimesh.Trimesh
        Watertight bodies (:attr:`optcover.structure.surface.Surface.closed_bodies`).
    max_cells : int
        Grid points per body at most (the pitch follows from the body's box).
    """

    def __init__(self, bodies, max_cells: int = MAX_CELLS):
        self.bodies = tuple(bodies)
        self.max_cells = int(max_cells)
        self._grids: list | None = None

    def __len__(self) -> int:
        return len(self.bodies)

    def build(self) -> None:
        """Build the grids now (the first query does otherwise): a process that will query
        builds them ahead, while it has nothing else to do."""
        if self._grids is None:
            self._grids = [_BodyGrid(body, self.max_cells) for body in self.bodies]

    def __call__(self, points) -> np.ndarray:
        """``(n,)`` bool: inside a closed body, for ``points (n, 3)`` (metres)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        inside = np.zeros(len(points), dtype=bool)
        if not self.bodies or not len(points):
            return inside
        self.build()
        for grid in self._grids:
            lo, hi = grid.body.bounds
            cand = ~inside & np.all((points >= lo) & (points <= hi), axis=1)
            if cand.any():
                idx = np.flatnonzero(cand)
                inside[idx[grid.contains(points[idx])]] = True
        return inside
