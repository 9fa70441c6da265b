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
2. **Exact distances of the shapes level 1 left near** (python-fcl, at the centre pose, less
   the structure's :attr:`~optcover.robot.collision.Structure.deviation`): a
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

Level 1 is :class:`~optcover.mission.capsules.CapsuleBounds`; this module holds the checker,
levels 2 and 3 and the certificates.

Joint values are one per arm joint, ``(nv,)`` (radians, metres), as in
:mod:`optcover.mission.record`.
"""

from __future__ import annotations

import logging

import numpy as np

from ..robot.collision import SQRT3, Structure, in_collision_at_poses
from ..robot.frames import base_transform
from ..robot.model import RobotModel
from .capsules import CapsuleBounds, Pass
from .distance import StructureDistance
from .sweep import shape_sweep_radii

log = logging.getLogger(__name__)

__all__ = ["ToleranceChecker"]

#: Most answers a :class:`ToleranceChecker` remembers.
MEMO_SIZE = 1_000_000

#: Samples of a call :meth:`ToleranceChecker.all_free` checks first (then chunks as large as all
#: before them).
CHUNK = 8

#: Sample-certificate pairs :meth:`ToleranceChecker._vouched` compares at once (memory).
VOUCH_BLOCK = 4096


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
    bounds : CapsuleBounds
        Level 1.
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
        self.bounds = CapsuleBounds(model, structure, poses, margin, distance)
        self.model, self.structure = model, structure
        self.poses, self.margin, self.turn = self.bounds.poses, self.bounds.margin, self.bounds.turn
        shapes = model.shapes
        self.bodies = [] if structure is None else list(structure.closed_bodies)
        self._memo: dict[bytes, bool] = {}
        self.counts = {"level1": 0, "level2": 0, "certified": 0, "exact": 0}
        self.shapes_checked_at_poses = 0
        self.anchor = np.array(
            [
                np.zeros(3) if sh.kind != "mesh" else np.asarray(sh.vertices[0], float)
                for sh in shapes
            ]
        ).reshape(-1, 3)
        self.shape_radii = shape_sweep_radii(model)  # (nv, k)
        # how fast the gap of each self-collision pair can change per unit of each joint: the
        # gap depends only on the joints that move one of its shapes and not the other
        R, (a, b) = self.shape_radii, self.bounds.pairs.T
        only = (R[:, a] > 0) != (R[:, b] > 0)  # (nv, pairs)
        self._reach = np.hstack([R, np.where(only, R[:, a] + R[:, b], 0.0)])  # (nv, k + pairs)
        self._base = np.eye(4)
        self._base[:3, :3], self._base[:3, 3] = self.bounds.R, self.bounds.t
        self._pose_transforms = [base_transform(p[:2], p[2]) for p in self.poses]

    # ------------------------------------------------------------------ level 1

    def level1(self, samples) -> np.ndarray:
        """``(n,) bool``: the samples level 1 proves clear of the floor, the robot itself and
        the structure's surface at every pose of the tolerance (the closed-body containment,
        which every answer of :meth:`all_free` includes, aside)."""
        samples = np.asarray(samples, dtype=float).reshape(-1, self.model.nv)
        if len(samples) == 0:
            return np.zeros(0, dtype=bool)
        return self.bounds.level1(samples).free

    def _anchors(self, frames: np.ndarray) -> np.ndarray:
        """A point of each shape (the centre of a primitive, a vertex of a mesh) at the centre
        pose, world frame, ``(n, k, 3)``, from link frames ``(n, k, 4, 4)`` (base frame)."""
        T = self._base @ frames @ self.bounds.origins  # (n, k, 4, 4), world frame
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
            d = (
                float(
                    fcl.distance(
                        objs[k], self.structure.object, fcl.DistanceRequest(), fcl.DistanceResult()
                    )
                )
                - self.structure.deviation
            )  # a lower bound when the BVH is a coarser copy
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

        objs = self.model.fcl_objects(self.margin + self.structure.deviation)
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

    def _slack(self, p: Pass, r: int, bound: np.ndarray, limit: np.ndarray) -> np.ndarray:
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
        p = self.bounds.level1(S)
        if self.structure is not None and self.bodies:
            inside = self.structure.inside(self._anchors(p.frames).reshape(-1, 3))
            inside = inside.reshape(len(S), -1).any(axis=1)
            if inside.any():
                self.counts["level1"] += 1
                self._remember(keys[int(np.flatnonzero(inside)[0])], False)
                return False
        limit = SQRT3 * self.margin + p.grow  # (m, k): what each shape's distance must exceed
        self.counts["level1"] += int(p.free.sum())
        for r in np.flatnonzero(p.free):
            self._remember(keys[r], True)
            vouch[0].append(S[r])
            vouch[1].append(self._slack(p, r, p.lower[r], limit[r]))
        open_ = ~p.free
        if not open_.any():
            return True
        clear = p.lower > limit  # (m, k): shapes level 1 proved clear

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
