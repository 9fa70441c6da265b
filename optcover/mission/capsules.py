"""Level 1 of :class:`optcover.mission.clearance.ToleranceChecker`: the robot's collision
shapes as capsules, tested against the floor, each other and the structure's distance field,
vectorised over many configurations at once (:class:`CapsuleBounds`; the module docstring of
:mod:`optcover.mission.clearance` gives the bounds).

Joint values are one per arm joint, ``(nv,)`` (radians, metres), as in
:mod:`optcover.mission.record`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot.capsules import RobotCapsules, segment_distances
from ..robot.collision import SQRT3, Structure
from ..robot.model import RobotModel
from .distance import StructureDistance

__all__ = ["CapsuleBounds", "Pass"]


class CapsuleBounds(RobotCapsules):
    """Level 1's capsules of a robot at one parking tolerance (see
    :mod:`optcover.mission.clearance`).

    Parameters
    ----------
    model : RobotModel
    structure : Structure or None
    poses : (p, 3) float
        ``x, y`` (m), ``yaw`` (rad) of the base poses, the centre first.
    margin : float, metres
    distance : StructureDistance or None
        The structure's distance field; None: no shape is proved clear of the structure.

    Attributes
    ----------
    shift, turn : float
        The most the tolerance moves the base (m) and turns it (rad) from the centre.
    R, t : (3, 3), (3,) float
        The centre pose's rotation and translation (base frame to world).
    (and those of :class:`~optcover.robot.capsules.RobotCapsules`)
    """

    def __init__(
        self,
        model: RobotModel,
        structure: Structure | None,
        poses,
        margin: float = 0.0,
        distance: StructureDistance | None = None,
    ):
        super().__init__(model)
        self.structure = structure
        self.poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        self.margin = float(margin)
        self.distance = distance if structure is not None else None
        centre = self.poses[0]
        self.shift = float(np.max(np.linalg.norm(self.poses[:, :2] - centre[:2], axis=1)))
        self.turn = float(np.max(np.abs(self.poses[:, 2] - centre[2])))
        c, s = math.cos(centre[2]), math.sin(centre[2])
        self.R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.t = np.array([centre[0], centre[1], 0.0])
        shapes, ends = model.shapes, self.ends
        # fractions along each capsule's axis at which the distance field is read
        pitch = distance.pitch if distance is not None else 1.0
        self.fractions = []
        for i in range(len(shapes)):
            length = float(np.linalg.norm(ends[i, 1] - ends[i, 0]))
            n = max(1, int(math.ceil(length / pitch))) + 1 if length > 0 else 1
            self.fractions.append(np.linspace(0.0, 1.0, n))
        self.spacing = np.array(
            [
                np.linalg.norm(ends[i, 1] - ends[i, 0]) / max(len(f) - 1, 1)
                for i, f in enumerate(self.fractions)
            ]
        )
        self.owner = np.concatenate([np.full(len(f), i) for i, f in enumerate(self.fractions)])
        self._first = np.cumsum([0] + [len(f) for f in self.fractions[:-1]])  # each shape's first
        # the points of the shapes that move with the arm (those fixed to the base are read
        # once: their distance does not change at one base pose)
        self._moving_points = np.flatnonzero(self.moving[self.owner])
        self._moving_first = np.flatnonzero(np.diff(self.owner[self._moving_points], prepend=-1))
        self._fixed_lower: np.ndarray | None = None  # (k,), of the shapes fixed to the base
        self.along = np.concatenate(self.fractions)

    def level1(self, samples: np.ndarray) -> Pass:
        """Level 1 over ``samples (n, nv)``, with what the later levels need."""
        local, frames = self.capsules(samples)  # (n, k, 2, 3), base frame
        r = self.radius
        n, k = len(samples), len(r)
        floor_self = np.ones(n, dtype=bool)
        # floor: heights do not depend on the base's planar pose
        # a box inflated by the margin reaches sqrt(3) margin out at its corners (fcl's and
        # in_collision's inflation): level 1 allows for that much
        low = local[..., 2].min(axis=2) - r[None] - SQRT3 * self.margin  # (n, k)
        low[:, ~self.moving] = np.inf
        floor_self &= np.all(low >= 0, axis=1)
        gaps = np.full((n, 0), np.inf)
        if len(self.pairs):
            i, j = self.pairs[:, 0], self.pairs[:, 1]
            d = segment_distances(local[:, i, 0], local[:, i, 1], local[:, j, 0], local[:, j, 1])
            gaps = d - r[i] - r[j]
            if len(self.boxed):
                gaps[:, self.boxed[:, 0]] = np.maximum(
                    gaps[:, self.boxed[:, 0]], self.box_gaps(local, frames)
                )
            near = ~(gaps > 0)  # (n, pairs): shapes that may touch: the exact shapes
            for s in np.flatnonzero(floor_self & near.any(axis=1)):
                floor_self[s] = not self._self_contact(frames[s], np.flatnonzero(near[s]))
        if self.structure is None:
            inf = np.full((n, k), np.inf)
            return Pass(floor_self, floor_self, inf, np.zeros((n, k)), frames, low, gaps)
        # the largest displacement any point of a capsule suffers at a corner of the tolerance
        rho = np.linalg.norm(local[..., :2], axis=3).max(axis=2) + r[None]  # (n, k)
        grow = self.shift + self.turn * rho
        if self.distance is None:
            lower = np.full((n, k), -np.inf)
        else:
            world = local @ self.R.T + self.t
            if self._fixed_lower is None:
                self._fixed_lower = self._field_lower(world[:1], slice(None), self._first)[0]
            lower = np.repeat(self._fixed_lower[None], n, axis=0)
            lower[:, self.moving] = self._field_lower(
                world, self._moving_points, self._moving_first
            )
            lower -= self.spacing[None] / 2 + r[None]  # of each shape's distance
        clear = lower > SQRT3 * self.margin + grow
        free = floor_self & np.all(clear, axis=1)
        return Pass(free, floor_self, lower, grow, frames, low, gaps)

    def _field_lower(self, world: np.ndarray, points, first: np.ndarray) -> np.ndarray:
        """The least distance bound (:class:`StructureDistance`) over the field points
        ``points`` (indices into :attr:`owner`, shape by shape, each shape's first at ``first``)
        of capsules with end points ``world (n, k, 2, 3)`` (world frame): ``(n, len(first))``,
        metres, before the spacing and the radius are taken off."""
        owner, along = self.owner[points], self.along[points]
        pts = world[:, owner, 0] + along[None, :, None] * (world[:, owner, 1] - world[:, owner, 0])
        lb = self.distance.lower_bound(pts.reshape(-1, 3)).reshape(len(world), -1)
        return np.minimum.reduceat(lb, first, axis=1)


@dataclass(frozen=True)
class Pass:
    """Level 1's answers for ``n`` samples of ``k`` shapes: ``free (n,)``; ``floor_self (n,)``
    (clear of the floor and the robot itself); ``lower (n, k)``, a lower bound of each shape's
    distance to the structure's surface at the centre pose (m); ``grow (n, k)``, the most any
    of its points moves at a pose of the tolerance (m); ``frames (n, k, 4, 4)``, each shape's
    link frame in the base frame; ``low (n, k)``, the height of each shape's capsule above the
    floor less the margin (inf for a shape fixed to the base; m); ``gaps (n, pairs)``, the gap
    between the capsules of each self-collision pair (m)."""

    free: np.ndarray
    floor_self: np.ndarray
    lower: np.ndarray
    grow: np.ndarray
    frames: np.ndarray
    low: np.ndarray
    gaps: np.ndarray
