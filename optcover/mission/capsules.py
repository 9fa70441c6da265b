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

from ..robot.collision import SQRT3, Structure
from ..robot.model import RobotModel
from .distance import StructureDistance, segment_distances

__all__ = ["CapsuleBounds", "Pass"]

#: Points of a capsule's axis whose distance to a box bounds their gap
#: (:meth:`CapsuleBounds.box_gaps`).
BOX_SAMPLES = 17


def _capsule(shape) -> tuple[np.ndarray, np.ndarray, float]:
    """End points (in the shape's own frame) and radius of a capsule enclosing ``shape``."""
    if shape.kind == "cylinder":
        r, h = float(shape.size[0]), float(shape.size[1])
        return np.array([0, 0, -h / 2]), np.array([0, 0, h / 2]), r
    if shape.kind == "box":
        size = np.asarray(shape.size, dtype=float)
        k = int(np.argmax(size))
        others = np.delete(size, k)
        a, b = np.zeros(3), np.zeros(3)
        a[k], b[k] = -size[k] / 2, size[k] / 2
        return a, b, float(np.linalg.norm(others / 2))
    if shape.kind == "sphere":
        return np.zeros(3), np.zeros(3), float(shape.size[0])
    return np.zeros(3), np.zeros(3), float(shape.bounding_radius)


class CapsuleBounds:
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
    ends : (k, 2, 3) float
        Each shape's capsule axis in its link frame (m).
    radius : (k,) float
        The capsules' radii (m).
    pairs : (p, 2) int
        The self-collision pairs of shapes.
    boxed : (b, 3) int
        ``(pair, box, other)`` of the pairs with a box.
    origins : (k, 4, 4) float
        Each shape's pose in its link frame.
    R, t : (3, 3), (3,) float
        The centre pose's rotation and translation (base frame to world).
    """

    def __init__(
        self,
        model: RobotModel,
        structure: Structure | None,
        poses,
        margin: float = 0.0,
        distance: StructureDistance | None = None,
    ):
        self.model = model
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
        shapes = model.shapes
        self.frames = np.array([s.frame_id for s in shapes], dtype=np.int64)
        self.moving = np.array([s.joint != 0 for s in shapes], dtype=bool)
        unique, inverse = np.unique(self.frames, return_inverse=True)
        self._unique = ([int(f) for f in unique], inverse)
        ends = np.zeros((len(shapes), 2, 3))
        radius = np.zeros(len(shapes))
        for i, sh in enumerate(shapes):
            a, b, r = _capsule(sh)
            pose = np.asarray(sh.origin, dtype=float)
            ends[i, 0] = pose[:3, :3] @ a + pose[:3, 3]
            ends[i, 1] = pose[:3, :3] @ b + pose[:3, 3]
            radius[i] = r
        self.ends, self.radius = ends, radius
        self.pairs = np.array(model.self_collision_pairs, dtype=np.int64).reshape(-1, 2)
        # pairs with a box: the gap from the box itself (its capsule is loose: a flat base
        # plate's reaches far above it), the other shape's capsule axis sampled
        boxed = [
            (p, *sorted((a, b), key=lambda x: (shapes[x].kind != "box", -radius[x])))
            for p, (a, b) in enumerate(self.pairs)
            if "box" in (shapes[a].kind, shapes[b].kind)
        ]
        self.boxed = np.array(boxed, dtype=np.int64).reshape(-1, 3)  # (pair, box, other)
        self.half = np.array([np.asarray(shapes[b].size, float) / 2 for _, b, _ in boxed])
        self.half = self.half.reshape(-1, 3)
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
        self.origins = np.array([np.asarray(sh.origin, dtype=float) for sh in shapes])
        self._chain = _chain_of(model)
        if self._chain is not None:
            pm = model.model
            slot = {j: k for k, j in enumerate(self._chain.joints)}
            self._slot = np.array(
                [slot.get(int(pm.frames[s.frame_id].parentJoint), -1) for s in shapes]
            )
            self._placement = np.array(
                [pm.frames[s.frame_id].placement.homogeneous for s in shapes]
            )
            self._layout = [
                (int(pm.joints[j].idx_v), int(pm.joints[j].idx_q), pm.joints[j].nq == 2)
                for j in range(1, pm.njoints)
            ]

    def capsules(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Capsule end points in the base frame ``(n, shapes, 2, 3)``, and each shape's link
        frame in the base frame ``(n, shapes, 4, 4)``."""
        M = self._shape_frames(samples)
        rot, trans = M[..., :3, :3], M[..., :3, 3]
        return np.einsum("nkij,kej->nkei", rot, self.ends) + trans[:, :, None, :], M

    def _shape_frames(self, samples: np.ndarray) -> np.ndarray:
        """Each shape's frame (Pinocchio's ``oMf``) in the base frame, ``(n, shapes, 4, 4)``:
        vectorised over the samples along the arm's chain
        (:meth:`~optcover.reach.chain_fk.ChainKinematics.joint_frames`), else Pinocchio's FK
        sample by sample."""
        if self._chain is not None:
            q = np.empty((len(samples), self.model.nq))
            for iv, iq, two in self._layout:
                if two:
                    q[:, iq], q[:, iq + 1] = np.cos(samples[:, iv]), np.sin(samples[:, iv])
                else:
                    q[:, iq] = samples[:, iv]
            joints = self._chain.joint_frames(q)  # (n, c, 4, 4)
            parent = np.concatenate([np.eye(4)[None, None].repeat(len(q), 0), joints], axis=1)
            return parent[:, self._slot + 1] @ self._placement
        import pinocchio as pin

        pm, data = self.model.model, self.model.data
        unique, inverse = self._unique
        configuration = self.model.configuration
        oMf = data.oMf
        M = np.empty((len(samples), len(unique), 4, 4))
        for s, values in enumerate(samples):
            pin.framesForwardKinematics(pm, data, configuration(values))
            M[s] = [oMf[f].homogeneous for f in unique]
        return M[:, inverse]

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

    def box_gaps(self, local: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``(n, b)`` metres: a lower bound of the gap between the box and the other shape of
        each self-collision pair with a box (:attr:`boxed`), from the capsule end points
        ``local (n, k, 2, 3)`` and link frames ``frames (n, k, 4, 4)`` (base frame): the box's
        distance to :data:`BOX_SAMPLES` points of the other capsule's axis, less half their
        spacing along it (the distance moves no faster than the point) and the capsule's
        radius."""
        _, box, other = self.boxed.T
        T = frames[:, box] @ self.origins[box]  # (n, b, 4, 4): the boxes' poses
        rel = local[:, other] - T[:, :, None, :3, 3]  # (n, b, 2, 3)
        ends = np.einsum("nbji,nbej->nbei", T[..., :3, :3], rel)  # in the box's frame
        t = np.linspace(0.0, 1.0, BOX_SAMPLES)[None, None, :, None]
        axis = ends[:, :, 1:] - ends[:, :, :1]  # (n, b, 1, 3)
        out = np.maximum(np.abs(ends[:, :, :1] + t * axis) - self.half[None, :, None], 0.0)
        d = np.sqrt(np.einsum("nbti,nbti->nbt", out, out)).min(axis=2)
        spacing = np.linalg.norm(axis[:, :, 0], axis=2) / (BOX_SAMPLES - 1)
        return d - spacing / 2 - self.radius[other][None]

    def _self_contact(self, frames: np.ndarray, pairs) -> bool:
        """Whether any of the self-collision ``pairs`` (indices into :attr:`pairs`) touch, the
        exact shapes (python-fcl, as :func:`in_collision`) with link frames ``frames (k, 4, 4)``
        in the base frame."""
        import fcl

        objs = self.model.fcl_solids()
        shapes = self.model.shapes
        request = fcl.CollisionRequest()
        placed = set()
        for p in pairs:
            a, b = (int(v) for v in self.pairs[p])
            for k in (a, b):
                if k not in placed:
                    T = frames[k] @ shapes[k].origin
                    objs[k].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
                    placed.add(k)
            if fcl.collide(objs[a], objs[b], request, fcl.CollisionResult()) > 0:
                return True
        return False


def _chain_of(model: RobotModel):
    """The arm's chain to the camera (:class:`~optcover.reach.chain_fk.ChainKinematics`) when
    every collision shape rides a joint of it or the base, else None."""
    from ..errors import RobotError
    from ..reach.chain_fk import ChainKinematics

    try:
        chain = ChainKinematics(model.model, model.camera_frame_id)
    except RobotError:
        return None
    on = {0, *chain.joints}
    parents = [int(model.model.frames[s.frame_id].parentJoint) for s in model.shapes]
    return chain if all(p in on for p in parents) else None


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
