"""A reach model asked from every pose of a parking tolerance.

A real base parks within a tolerance of its goal, and the verifier (:mod:`optcover.robot.verifier`)
accepts a (view, base) pair only if IK reaches the view from the centre and from each of the 8
corners of the tolerance (:func:`optcover.robot.tolerance.tolerance_corners`). A pool built on the
map's answer at the centre alone holds pairs at the edge of the arm's reach that fail there: on the
bundled tank, 20 of the 41 views of the first answer failed at a corner, and the lazy verification
needed 8 solves to replace them. :class:`TolerantReach` asks the map the verifier's question: a
camera pose is reached from a base pose when the map reaches it from the centre and from every
corner. A map that does not depend on the yaw (:attr:`CapabilityMap.yaw_invariant`) is asked at
the distinct planar offsets only, and only about the poses outside its interior cells
(:meth:`CapabilityMap.interior`: cells every offset reaches, a sufficient test; on the bundled
tank 21 % of the poses the centre reaches, 1.6 s of the pool's 12 s).
"""

from __future__ import annotations

import numpy as np

__all__ = ["TolerantReach", "within_tolerance"]


class TolerantReach:
    """A reach model (``reaches``, ``reaches_yaws``, as :class:`~optcover.reach.capmap.CapabilityMap`)
    that reaches a camera pose from a base pose only if ``reach`` does so from every pose of the
    parking tolerance around it.

    Parameters
    ----------
    reach : CapabilityMap
    tolerance_xy : float, metres
    tolerance_yaw_deg : float, degrees
    """

    def __init__(self, reach, tolerance_xy: float, tolerance_yaw_deg: float):
        from ..robot.tolerance import tolerance_corners

        self.reach = reach
        self.tolerance = (float(tolerance_xy), float(tolerance_yaw_deg))
        offsets = tolerance_corners((0.0, 0.0), 0.0, *self.tolerance)
        if reach.yaw_invariant:
            offsets[:, 2] = 0.0
            offsets = np.unique(offsets, axis=0)
        self.offsets = offsets
        self._interior: np.ndarray | None = None

    def _inner(self) -> np.ndarray | None:
        """The map's cells reached from every planar offset (:meth:`CapabilityMap.interior`;
        None unless the map is yaw-invariant), computed once."""
        if not self.reach.yaw_invariant or not hasattr(self.reach, "interior"):
            return None
        if self._interior is None:
            self._interior = self.reach.interior(float(np.hypot(*self.offsets[:, :2].T).max()))
        return self._interior

    @property
    def key(self) -> str | None:
        """A content key: the map's and the tolerance's (None when the map has none)."""
        from ..parallel import content_key

        inner = getattr(self.reach, "key", None)
        if inner is None:
            return None
        return content_key("tolerant-reach", inner, self.tolerance)

    @property
    def max_radius(self) -> float:
        return float(self.reach.max_radius)

    @property
    def z_range(self) -> tuple[float, float]:
        return self.reach.z_range

    @property
    def yaw_invariant(self) -> bool:
        return bool(self.reach.yaw_invariant)

    def reaches(self, base_xy, base_yaw, positions, directions) -> np.ndarray:
        """``(n,) bool``: elementwise pairs (as :meth:`CapabilityMap.reaches`), each reached from
        every pose of the tolerance."""
        xy = np.asarray(base_xy, dtype=float).reshape(-1, 2)
        yaw = np.broadcast_to(np.asarray(base_yaw, dtype=float), (len(xy),))
        ok = np.ones(len(xy), dtype=bool)
        for dx, dy, da in self.offsets:
            if not ok.any():
                break
            i = np.flatnonzero(ok)
            ok[i] = self.reach.reaches(
                xy[i] + (dx, dy), yaw[i] + da, np.asarray(positions)[i], np.asarray(directions)[i]
            )
        return ok

    def reaches_yaws(self, base_xy, yaws, positions, directions) -> np.ndarray:
        """``(n, k) bool``: as :meth:`CapabilityMap.reaches_yaws`, each reached from every pose of
        the tolerance."""
        xy = np.asarray(base_xy, dtype=float).reshape(-1, 2)
        yaws = np.asarray(yaws, dtype=float).reshape(-1)
        positions, directions = np.asarray(positions), np.asarray(directions)
        interior, offsets = self._inner(), self.offsets
        if interior is not None:
            # the centre, and which poses lie in cells every offset reaches: only the others
            # are asked from the other offsets
            ok, inner = self.reach.reaches_yaws_within(xy, yaws, positions, directions, interior)
            todo = np.flatnonzero((ok & ~inner).any(axis=1))
            offsets = offsets[np.any(offsets != 0, axis=1)]
        else:
            ok = np.ones((len(xy), len(yaws)), dtype=bool)
            todo = np.arange(len(xy))
        for dx, dy, da in offsets:
            todo = todo[ok[todo].any(axis=1)]
            if len(todo) == 0:
                break
            ok[todo] &= self.reach.reaches_yaws(
                xy[todo] + (dx, dy), yaws + da, positions[todo], directions[todo]
            )  # fmt: skip
        return ok


def within_tolerance(reach, tolerance: tuple[float, float]):
    """``reach`` asked from every pose of ``tolerance = (xy_m, yaw_deg)``: a
    :class:`TolerantReach`, or ``reach`` itself when the tolerance is zero."""
    if tolerance[0] <= 0 and tolerance[1] <= 0:
        return reach
    return TolerantReach(reach, *tolerance)
