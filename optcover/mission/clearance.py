"""Fast, conservative collision checks of arm configurations at a parking tolerance.

The exact check of one configuration from the 9 base poses of a tolerance
(:func:`optcover.robot.collision.in_collision_at_poses`) costs tens of milliseconds in python-fcl;
a motion checked every centimetre needs hundreds of them. :class:`ToleranceChecker` answers the
same question in three levels, each conservative (it never calls a colliding configuration
free, and calls a configuration colliding only when an exact check at one of the poses says
so):

1. **Capsules against a distance field** (vectorised over all samples of a segment). Every
   collision shape is enclosed in a capsule in its link frame (cylinder: its axis and radius;
   box: its longest axis and the half-diagonal of its cross-section; sphere: itself; mesh: its
   bounding sphere). A capsule is clear of the structure from every base pose of the tolerance
   when the lower bound of the structure's distance along its axis (:class:`StructureDistance`)
   exceeds its radius plus ``margin`` plus the largest displacement the tolerance causes to any
   of its points at this configuration: ``|dxy| + |dyaw| * rho`` (``rho`` the capsule's
   horizontal distance from the base axis, plus its radius; the base turns about its own
   origin). The floor (a planar move of the base does not change heights) and self-collision
   (the arm relative to the base does not change either) are tested on the capsules too
   (segment-segment distances; a box against the other capsule's axis, where a pair has one;
   the exact shapes, python-fcl, for pairs that may touch).
   The closed-body containment of a point of every shape is tested for every sample at once
   (:class:`~optcover.structure.inside.InsideQuery`): a shape clear of every surface lies
   wholly inside or wholly outside each closed body.
2. **Exact distances of the shapes level 1 left near** (python-fcl, at the centre pose): a
   shape farther than ``sqrt(3) margin`` plus its displacement bound is free from every pose;
   a nearer one is checked exactly from each of the 9 poses (only that shape). A sample proved
   free this way, or by level 1, is a **certificate** for the other samples of the call: joint
   motion moves each shape by at most its sweep bound
   (:func:`~optcover.mission.sweep.shape_sweep_radii`), so a sample whose joint values are
   close enough to a certificate's is free without a check of its own
   (:meth:`ToleranceChecker.all_free`, which takes a call's samples in chunks, coarse to fine).
3. **The exact check** at the 9 poses (:func:`~optcover.robot.collision.in_collision_at_poses`),
   for the samples whose capsules may touch the floor or the robot itself.

A configuration is free when a level says so; it collides only when the exact check says so.
Answers are remembered (the checks are pure functions of the joint values).

Joint values are one per arm joint, ``(nv,)`` (radians, metres), as in
:mod:`optcover.mission.record`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..robot.collision import Structure, in_collision_at_poses
from ..robot.frames import base_transform
from ..robot.model import RobotModel
from .distance import StructureDistance, segment_distances
from .sweep import shape_sweep_radii

log = logging.getLogger(__name__)

__all__ = ["ToleranceChecker"]

#: Most answers a :class:`ToleranceChecker` remembers.
MEMO_SIZE = 1_000_000

#: Samples of a call :meth:`ToleranceChecker.all_free` checks first (then chunks as large as all
#: before them).
CHUNK = 8

#: Points of a capsule's axis whose distance to a box bounds their gap (:meth:`_box_gaps`).
BOX_SAMPLES = 17

#: Sample-certificate pairs :meth:`ToleranceChecker._vouched` compares at once (memory).
VOUCH_BLOCK = 4096

SQRT3 = math.sqrt(3.0)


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


class ToleranceChecker:
    """Collision-free from every base pose of a parking tolerance (see the module docstring).

    Parameters
    ----------
    model : RobotModel
    structure : Structure or None
    poses : (p, 3) float
        ``x, y`` (m), ``yaw`` (rad) of the base poses, the centre first
        (:func:`optcover.robot.tolerance.tolerance_corners`).
    margin : float, metres
        Clearance from the structure and the floor (as :func:`in_collision`).
    distance : StructureDistance or None
        The structure's distance field (built once per structure and shared); None skips
        level 1.

    Attributes
    ----------
    counts : dict
        ``level1``, ``level2``, ``certified`` (by a sample proved free, :meth:`all_free`),
        ``exact``: configurations each level decided.
    shapes_checked_at_poses : int
        Shapes level 2 checked exactly from every pose.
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
        self._boxed = np.array(boxed, dtype=np.int64).reshape(-1, 3)  # (pair, box, other)
        self._half = np.array([np.asarray(shapes[b].size, float) / 2 for _, b, _ in boxed])
        self._half = self._half.reshape(-1, 3)
        self.bodies = [] if structure is None else list(structure.closed_bodies)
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
        self._memo: dict[bytes, bool] = {}
        self.counts = {"level1": 0, "level2": 0, "certified": 0, "exact": 0}
        self.shapes_checked_at_poses = 0
        self.origins = np.array([np.asarray(sh.origin, dtype=float) for sh in shapes])
        self.anchor = np.array(
            [
                np.zeros(3) if sh.kind != "mesh" else np.asarray(sh.vertices[0], float)
                for sh in shapes
            ]
        ).reshape(-1, 3)
        self.shape_radii = shape_sweep_radii(model)  # (nv, k)
        # how fast the gap of each self-collision pair can change per unit of each joint: the
        # gap depends only on the joints that move one of its shapes and not the other
        R, (a, b) = self.shape_radii, self.pairs.T
        only = (R[:, a] > 0) != (R[:, b] > 0)  # (nv, pairs)
        self._reach = np.hstack([R, np.where(only, R[:, a] + R[:, b], 0.0)])  # (nv, k + pairs)
        self._base = np.eye(4)
        self._base[:3, :3], self._base[:3, 3] = self.R, self.t
        self._pose_transforms = [base_transform(p[:2], p[2]) for p in self.poses]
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

    # ------------------------------------------------------------------ level 1

    def _capsules(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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

    def _level1(self, samples: np.ndarray) -> _Pass:
        """Level 1 over ``samples (n, nv)``, with what the later levels need."""
        local, frames = self._capsules(samples)  # (n, k, 2, 3), base frame
        r = self.radius
        n, k = len(samples), len(r)
        floor_self = np.ones(n, dtype=bool)
        # floor: heights do not depend on the base's planar pose
        low = local[..., 2].min(axis=2) - r[None] - self.margin  # (n, k)
        low[:, ~self.moving] = np.inf
        floor_self &= np.all(low >= 0, axis=1)
        gaps = np.full((n, 0), np.inf)
        if len(self.pairs):
            i, j = self.pairs[:, 0], self.pairs[:, 1]
            d = segment_distances(local[:, i, 0], local[:, i, 1], local[:, j, 0], local[:, j, 1])
            gaps = d - r[i] - r[j]
            if len(self._boxed):
                gaps[:, self._boxed[:, 0]] = np.maximum(
                    gaps[:, self._boxed[:, 0]], self._box_gaps(local, frames)
                )
            near = ~(gaps > 0)  # (n, pairs): shapes that may touch: the exact shapes
            for s in np.flatnonzero(floor_self & near.any(axis=1)):
                floor_self[s] = not self._self_contact(frames[s], np.flatnonzero(near[s]))
        if self.structure is None:
            inf = np.full((n, k), np.inf)
            return _Pass(floor_self, floor_self, inf, np.zeros((n, k)), frames, low, gaps)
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
        clear = lower > self.margin + grow
        free = floor_self & np.all(clear, axis=1)
        return _Pass(free, floor_self, lower, grow, frames, low, gaps)

    def _field_lower(self, world: np.ndarray, points, first: np.ndarray) -> np.ndarray:
        """The least distance bound (:class:`StructureDistance`) over the field points
        ``points`` (indices into :attr:`owner`, shape by shape, each shape's first at ``first``)
        of capsules with end points ``world (n, k, 2, 3)`` (world frame): ``(n, len(first))``,
        metres, before the spacing and the radius are taken off."""
        owner, along = self.owner[points], self.along[points]
        pts = world[:, owner, 0] + along[None, :, None] * (world[:, owner, 1] - world[:, owner, 0])
        lb = self.distance.lower_bound(pts.reshape(-1, 3)).reshape(len(world), -1)
        return np.minimum.reduceat(lb, first, axis=1)

    def _box_gaps(self, local: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``(n, b)`` metres: a lower bound of the gap between the box and the other shape of
        each self-collision pair with a box (:attr:`_boxed`), from the capsule end points
        ``local (n, k, 2, 3)`` and link frames ``frames (n, k, 4, 4)`` (base frame): the box's
        distance to :data:`BOX_SAMPLES` points of the other capsule's axis, less half their
        spacing along it (the distance moves no faster than the point) and the capsule's
        radius."""
        _, box, other = self._boxed.T
        T = frames[:, box] @ self.origins[box]  # (n, b, 4, 4): the boxes' poses
        rel = local[:, other] - T[:, :, None, :3, 3]  # (n, b, 2, 3)
        ends = np.einsum("nbji,nbej->nbei", T[..., :3, :3], rel)  # in the box's frame
        t = np.linspace(0.0, 1.0, BOX_SAMPLES)[None, None, :, None]
        axis = ends[:, :, 1:] - ends[:, :, :1]  # (n, b, 1, 3)
        out = np.maximum(np.abs(ends[:, :, :1] + t * axis) - self._half[None, :, None], 0.0)
        d = np.sqrt(np.einsum("nbti,nbti->nbt", out, out)).min(axis=2)
        spacing = np.linalg.norm(axis[:, :, 0], axis=2) / (BOX_SAMPLES - 1)
        return d - spacing / 2 - self.radius[other][None]

    def level1(self, samples) -> np.ndarray:
        """``(n,) bool``: the samples level 1 proves clear of the floor, the robot itself and
        the structure's surface at every pose of the tolerance (the closed-body containment,
        which every answer of :meth:`all_free` includes, aside)."""
        samples = np.asarray(samples, dtype=float).reshape(-1, self.model.nv)
        if len(samples) == 0:
            return np.zeros(0, dtype=bool)
        return self._level1(samples).free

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

    def _anchors(self, frames: np.ndarray) -> np.ndarray:
        """A point of each shape (the centre of a primitive, a vertex of a mesh) at the centre
        pose, world frame, ``(n, k, 3)``, from link frames ``(n, k, 4, 4)`` (base frame)."""
        T = self._base @ frames @ self.origins  # (n, k, 4, 4), world frame
        return np.einsum("nkij,kj->nki", T[..., :3, :3], self.anchor) + T[..., :3, 3]

    # ------------------------------------------------------------------ levels 2, 3

    def _shapes_free(self, frames: np.ndarray, grow: np.ndarray, shapes) -> np.ndarray | None:
        """Level 2 for one configuration: the exact distance at the centre pose of each of
        ``shapes`` (indices; link frames ``frames (k, 4, 4)``, base frame; displacement bounds
        ``grow (k,)``, metres) to the structure's surface, and the exact check from every pose of
        the tolerance of those that come within the margin and their displacement of it.

        Returns the distances ``(len(shapes),)`` (a lower bound of each shape's distance, for
        :meth:`all_free`'s certificates) when every shape is free from every pose, else None."""
        import fcl

        objs = self.model.fcl_objects(0.0)
        shapes_ = self.model.shapes
        out = np.empty(len(shapes))
        close = []
        for n, k in enumerate(shapes):
            T = self._base @ frames[k] @ shapes_[k].origin
            objs[k].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
            d = float(
                fcl.distance(
                    objs[k], self.structure.object, fcl.DistanceRequest(), fcl.DistanceResult()
                )
            )
            out[n] = d
            if not d > SQRT3 * self.margin + grow[k]:
                close.append(k)
        if close:
            self.shapes_checked_at_poses += len(close)
            if not self._shapes_free_at_poses(frames, close):
                return None
        return out

    def _shapes_free_at_poses(self, frames: np.ndarray, shapes) -> bool:
        """The exact check of ``shapes`` (indices) from every pose of the tolerance: their
        surfaces, inflated by the margin as :func:`in_collision` does, against the structure's
        (python-fcl), and their anchor points against its closed bodies."""
        import fcl

        objs = self.model.fcl_objects(self.margin)
        shapes_ = self.model.shapes
        request = fcl.CollisionRequest()
        points = []
        for B in self._pose_transforms:
            for k in shapes:
                T = B @ frames[k] @ shapes_[k].origin
                objs[k].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
                if fcl.collide(objs[k], self.structure.object, request, fcl.CollisionResult()) > 0:
                    return False
                points.append(T[:3, :3] @ self.anchor[k] + T[:3, 3])
        return not (self.bodies and self.structure.inside(np.array(points)).any())

    def exact(self, values) -> bool:
        """Level 3 for one configuration: free from every pose (the exact check at each,
        :func:`~optcover.robot.collision.in_collision_at_poses`)?"""
        self.counts["exact"] += 1
        q = self.model.configuration(values)
        report = in_collision_at_poses(self.model, q, self.poses, self.structure, self.margin)
        return not report.collides

    # ------------------------------------------------------------------ public

    def _remember(self, key: bytes, free: bool) -> None:
        if len(self._memo) < MEMO_SIZE:
            self._memo[key] = free

    def valid(self, values) -> bool:
        """Whether joint values ``(nv,)`` are free from every pose of the tolerance."""
        return self.all_free(np.asarray(values, dtype=float)[None])

    def all_free(self, samples) -> bool:
        """Whether every configuration of ``samples (n, nv)`` is free from every pose of the
        tolerance.

        The samples are taken in bisection order (both ends, then midpoints of ever smaller
        intervals: a collision in a long run is found early), in chunks (:data:`CHUNK` first,
        then each as large as all before it: a collision is found at a fraction of the cost of
        the whole). Per chunk, level 1 is vectorised over its samples, and the closed-body
        containment of every shape tested at once; each sample level 1 leaves open is decided
        by level 2 (or 3, where the floor or the robot itself may touch).

        A sample proved free is a **certificate** for the later samples of the call: a straight
        joint-space move from it to another sample ``j`` moves no point of shape ``s`` more than
        ``m_s = sum_v R[v, s] |q_j - q_i|_v`` (:func:`~optcover.mission.sweep.shape_sweep_radii`).

        - A sample level 2 proved free vouches for shape ``s`` at a sample ``j`` of its chunk or
          a later one whose level 1 left it open: it stays clear of the structure from every
          pose when its distance at the certificate exceeds ``m_s`` plus the margin (times sqrt
          3, as an inflated box's corners reach) and its displacement bound at ``j``.
        - Any sample proved free (level 1 or 2) vouches for the whole of a sample ``j`` of a
          later chunk, which level 1 then skips, when every shape's ``m_s`` is below its slack
          there: its height above the floor less the margin, and its clearance of the structure
          (the distance bound less the margin and its displacement bound) over ``1 + turn``
          (moving ``m_s`` also takes it at most ``m_s`` farther from the base axis, which adds
          ``turn m_s`` to its displacement at a corner); and when the gap of each
          self-collision pair exceeds the most it can shrink: the gap depends only on the joints
          that move one of its shapes and not the other (the rest move both rigidly), each
          moving that shape's points ``R[v, s] |q_j - q_i|_v`` at most.

        Either way each shape stays clear of every surface all along the move, so on the side
        of every closed body it was on. Stops at the first collision. The answer does not
        depend on the order: a sample is free when a level or a certificate proves it, and
        collides only when an exact check says so."""
        samples = np.asarray(samples, dtype=float).reshape(-1, self.model.nv)
        keys = [s.tobytes() for s in samples]
        known = [self._memo.get(k) for k in keys]
        if any(v is False for v in known):
            return False
        order = np.array([i for i in _bisection(len(samples)) if known[i] is None], dtype=int)
        certificates: list = []  # level 2's: (joint values (nv,), distance bound (k,)), metres
        vouch = ([], [])  # any sample proved free: joint values (nv,), slack (k,) metres
        done, size = 0, CHUNK
        while done < len(order):
            chunk = order[done : done + size]
            done += len(chunk)
            size = done
            if vouch[0]:
                covered = self._vouched(samples[chunk], vouch)
                for i in chunk[covered]:
                    self.counts["certified"] += 1
                    self._remember(keys[i], True)
                chunk = chunk[~covered]
            if len(chunk) and not self._chunk_free(
                samples[chunk], [keys[i] for i in chunk], certificates, vouch
            ):
                return False
        return True

    def _vouched(self, S: np.ndarray, vouch) -> np.ndarray:
        """``(m,) bool``: the samples ``S (m, nv)`` some certificate of ``vouch`` (joint values,
        slack per shape) proves free (:meth:`all_free`)."""
        values, slack = np.array(vouch[0]), np.array(vouch[1])  # (c, nv), (c, k + pairs)
        out = np.zeros(len(S), dtype=bool)
        step = max(1, VOUCH_BLOCK // len(values))
        for a in range(0, len(S), step):
            moved = np.abs(S[a : a + step, None] - values[None]) @ self._reach  # (b, c, k + p)
            out[a : a + step] = np.all(moved < slack[None], axis=2).any(axis=1)
        return out

    def _slack(self, p: _Pass, r: int, bound: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """``(k + pairs,)`` metres: how far each shape of sample ``r`` of a level-1 pass ``p``
        (proved free) may move, and the gap of each self-collision pair change, with every
        sample it reaches free (:meth:`all_free`), for a structure distance ``bound (k,)``
        that must exceed ``limit (k,)``."""
        return np.concatenate(
            [np.minimum(p.low[r], (bound - limit) / (1.0 + self.turn)), p.gaps[r]]
        )

    def _chunk_free(self, S: np.ndarray, keys: list, certificates: list, vouch) -> bool:
        """:meth:`all_free` over one chunk ``S (m, nv)`` (``keys``: their bytes), in its order;
        its samples proved free join ``vouch``, those level 2 proved ``certificates`` (those of
        the chunks before it certify its samples too)."""
        p = self._level1(S)
        if self.structure is not None and self.bodies:
            inside = self.structure.inside(self._anchors(p.frames).reshape(-1, 3))
            inside = inside.reshape(len(S), -1).any(axis=1)
            if inside.any():
                self.counts["level1"] += 1
                self._remember(keys[int(np.flatnonzero(inside)[0])], False)
                return False
        self.counts["level1"] += int(p.free.sum())
        for r in np.flatnonzero(p.free):
            self._remember(keys[r], True)
            vouch[0].append(S[r])
            vouch[1].append(self._slack(p, r, p.lower[r], self.margin + p.grow[r]))
        open_ = ~p.free
        if not open_.any():
            return True
        limit = SQRT3 * self.margin + p.grow  # (m, k): what each shape's distance must exceed
        clear = p.lower > self.margin + p.grow  # (m, k): shapes level 1 proved clear

        def certify(values, bound) -> None:  # the open samples a certificate proves free
            rest = np.flatnonzero(open_ & p.floor_self)
            if len(rest) == 0:
                return
            moved = np.abs(S[rest] - values) @ self.shape_radii  # (m', k)
            ok = np.all((bound[None] - moved > limit[rest]) | clear[rest], axis=1)
            for c in rest[ok]:
                open_[c] = False
                self.counts["certified"] += 1
                self._remember(keys[c], True)

        for values, bound in certificates:
            certify(values, bound)
        for r in range(len(S)):
            if not open_[r]:
                continue
            open_[r] = False
            if not p.floor_self[r]:
                free = self.exact(S[r])
                self._remember(keys[r], free)
                if not free:
                    return False
                continue
            near = np.flatnonzero(~clear[r])
            self.counts["level2"] += 1
            distances = self._shapes_free(p.frames[r], p.grow[r], near)
            if distances is None:
                self._remember(keys[r], False)
                return False
            self._remember(keys[r], True)
            bound = p.lower[r].copy()
            bound[near] = np.maximum(bound[near], distances)
            certificates.append((S[r], bound))
            vouch[0].append(S[r])
            vouch[1].append(self._slack(p, r, bound, limit[r]))
            certify(S[r], bound)
        return True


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
class _Pass:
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


def _bisection(n: int) -> list[int]:
    """Indices 0..n-1: both ends, then midpoints of ever smaller intervals."""
    if n <= 2:
        return list(range(n))
    order, intervals = [0, n - 1], [(0, n - 1)]
    while intervals:
        nxt = []
        for a, b in intervals:
            if b - a > 1:
                m = (a + b) // 2
                order.append(m)
                nxt.extend(((a, m), (m, b)))
        intervals = nxt
    return order
