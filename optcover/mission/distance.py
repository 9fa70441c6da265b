"""Distances behind the fast collision checks of :mod:`optcover.mission.clearance`: a lower bound
of the distance to the structure's surface on a grid (:class:`StructureDistance`; the distance
between the capsules' axes is :func:`optcover.robot.capsules.segment_distances`)."""

from __future__ import annotations

import logging
import math

import numpy as np

from ..robot.collision import Structure

log = logging.getLogger(__name__)

__all__ = ["StructureDistance"]


class StructureDistance:
    """A lower bound of the distance from any point to the structure's surface.

    A grid of spacing ``pitch`` over the structure's box grown by ``pad``: points of the
    surface no farther than ``pitch`` from any of it
    (:func:`~optcover.structure.surface.surface_samples`) each mark their nearest grid point;
    the Euclidean distance transform then gives, at each grid point ``g``, the distance
    ``e(g)`` to the nearest marked point. Any surface point ``s`` is within ``pitch`` of a
    sample, itself within ``h = pitch sqrt(3) / 2`` of its marked point, and a query point ``x``
    within ``h`` of its nearest grid point ``g``, so ``|x - s| >= e(g) - 2 h - pitch`` (less the
    :attr:`~optcover.robot.collision.Structure.deviation` of a structure collided as a coarser
    copy, whose surface it then marks: every surface point is that near the copy's). Outside
    the grid (and wherever it is larger) the distance to the structure's bounding box is used.
    The surface only: a point inside a closed body is far from it (see
    :class:`ToleranceChecker` for the containment test).

    Parameters
    ----------
    structure : Structure
    pitch : float or None, metres
        Grid spacing; None: the smallest of at least 2 cm that keeps ``max_points`` grid points.
    pad : float, metres
    max_points : int
    """

    def __init__(self, structure: Structure, pitch=None, pad: float = 0.3, max_points=3_000_000):
        from ..structure.inside import surface_distance_grid

        lo, hi = np.asarray(structure.bounds, dtype=float)
        self.box_lo, self.box_hi = lo.copy(), hi.copy()
        lo, hi = lo - pad, hi + pad
        if pitch is None:
            pitch = max(0.02, (float(np.prod(hi - lo)) / max_points) ** (1 / 3))
        self.pitch = float(pitch)
        self.lo = lo
        self.shape = tuple(int(math.ceil(v)) + 1 for v in (hi - lo) / self.pitch)
        # the surface the collision BVH holds (a coarser copy: its deviation more slack)
        copy = structure.copy
        edt = surface_distance_grid(copy.vertices, copy.faces, lo, self.shape, self.pitch)
        slack = math.sqrt(3) * self.pitch + self.pitch + copy.deviation
        self.field = (edt - slack).astype(np.float32)
        self.slack = slack
        log.debug("distance field: %s points at %.3f m", self.shape, self.pitch)

    def lower_bound(self, points) -> np.ndarray:
        """``(n,)`` lower bounds (m; may be negative) of the distance of ``points (n, 3)`` to the
        structure's surface."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        gap = np.maximum(self.box_lo - points, 0.0) + np.maximum(points - self.box_hi, 0.0)
        out = np.sqrt(np.einsum("ij,ij->i", gap, gap))
        idx = np.rint((points - self.lo) / self.pitch).astype(np.int64)
        shape = np.array(self.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=1)
        np.clip(idx, 0, shape - 1, out=idx)  # read anywhere, kept only inside
        field = self.field.ravel()[np.ravel_multi_index(idx.T, self.shape)]
        return np.where(inside, np.maximum(out, field), out)
