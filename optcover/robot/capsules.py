"""The robot's collision shapes as capsules, vectorised over many configurations.

Each collision shape is enclosed by a capsule rigid with its link (:func:`shape_capsule`);
:class:`RobotCapsules` places them in the base frame for a batch of configurations by batched
forward kinematics along the camera's chain
(:class:`~optcover.reach.chain_fk.ChainKinematics`) and screens the batch for self-collision
(:meth:`RobotCapsules.clear_of_self`: the capability map drops the samples it cannot clear,
:mod:`optcover.reach.build`). The mission's tolerance checks add the floor's margin and the
structure (:class:`optcover.mission.capsules.CapsuleBounds`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["BOX_SAMPLES", "RobotCapsules", "SelfScreen", "segment_distances", "shape_capsule"]

#: Points of a capsule's axis whose distance to a box bounds their gap
#: (:meth:`RobotCapsules.box_gaps`).
BOX_SAMPLES = 17


def shape_capsule(shape) -> tuple[np.ndarray, np.ndarray, float]:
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


def segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Distances between segments ``p0-p1`` and ``q0-q1``, each ``(..., 3)``; ``(...)``.

    The closest points of two segments (Ericson, Real-Time Collision Detection, 5.1.9),
    vectorised; degenerate segments (points) included."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    eps = 1e-12
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.where(denom > eps, denom, 1), 0, 1), 0)
    s = np.where(a <= eps, 0.0, s)
    t = np.where(e > eps, (b * s + f) / np.where(e > eps, e, 1), 0.0)
    # t outside [0, 1]: clamp it and recompute s
    low, high = t < 0, t > 1
    t = np.clip(t, 0, 1)
    s_low = np.where(a > eps, np.clip(-c / np.where(a > eps, a, 1), 0, 1), 0.0)
    s_high = np.where(a > eps, np.clip((b - c) / np.where(a > eps, a, 1), 0, 1), 0.0)
    s = np.where(low, s_low, np.where(high, s_high, s))
    # the second segment a point (t = 0): the first's point nearest it
    s = np.where(e <= eps, s_low, s)
    cp = p0 + d1 * s[..., None]
    cq = q0 + d2 * t[..., None]
    return np.linalg.norm(cp - cq, axis=-1)


class RobotCapsules:
    """The capsules of a robot's collision shapes (:func:`shape_capsule`), placed in the base
    frame for batches of configurations.

    Parameters
    ----------
    model : RobotModel

    Attributes
    ----------
    ends : (k, 2, 3) float
        Each shape's capsule axis in its link frame (m).
    radius : (k,) float
        The capsules' radii (m).
    moving : (k,) bool
        The shapes that move with a joint (not fixed to the base).
    pairs : (p, 2) int
        The self-collision pairs of shapes.
    boxed : (b, 3) int
        ``(pair, box, other)`` of the pairs with a box.
    half : (b, 3) float
        The half sizes of those boxes (m).
    origins : (k, 4, 4) float
        Each shape's pose in its link frame.
    """

    def __init__(self, model):
        from ..errors import RobotError
        from ..reach.chain_fk import ChainKinematics

        self.model = model
        shapes = model.shapes
        self.frames = np.array([s.frame_id for s in shapes], dtype=np.int64)
        self.moving = np.array([s.joint != 0 for s in shapes], dtype=bool)
        unique, inverse = np.unique(self.frames, return_inverse=True)
        self._unique = ([int(f) for f in unique], inverse)
        ends = np.zeros((len(shapes), 2, 3))
        radius = np.zeros(len(shapes))
        for i, sh in enumerate(shapes):
            a, b, r = shape_capsule(sh)
            pose = np.asarray(sh.origin, dtype=float)
            ends[i, 0] = pose[:3, :3] @ a + pose[:3, 3]
            ends[i, 1] = pose[:3, :3] @ b + pose[:3, 3]
            radius[i] = r
        self.ends, self.radius = ends, radius
        #: each capsule's bounding sphere about its axis' midpoint (m)
        self.sphere = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / 2 + radius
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
        self._box_row = np.full(len(self.pairs), -1, dtype=np.int64)
        self._box_row[self.boxed[:, 0]] = np.arange(len(self.boxed))
        self.origins = np.array([np.asarray(sh.origin, dtype=float) for sh in shapes])
        self._screen = None  # (pairs, floor shapes) of clear_of_self, once asked
        try:
            self._chain = ChainKinematics(model.model, model.camera_frame_id)
        except RobotError:
            self._chain = None
        self.on_chain = False  # every shape rides the camera's chain or the base
        if self._chain is not None:
            self._place_on_chain()

    def _place_on_chain(self) -> None:
        """Each shape's frame as ``joint frame of its nearest ancestor on the chain (or the
        root) @ a fixed placement``, the placement taken with the joints off the chain
        neutral (as :meth:`ChainKinematics.sample` leaves them)."""
        import pinocchio as pin

        pm, chain = self.model.model, self._chain
        slot = {j: k for k, j in enumerate(chain.joints)}
        data = pm.createData()
        pin.framesForwardKinematics(pm, data, pin.neutral(pm))
        slots, placements, self.on_chain = [], [], True
        for s in self.model.shapes:
            parent = int(pm.frames[s.frame_id].parentJoint)
            ancestor = parent
            while ancestor != 0 and ancestor not in slot:
                ancestor = int(pm.parents[ancestor])
            slots.append(slot.get(ancestor, -1))
            if ancestor == parent:  # the frame's own placement on its joint
                placements.append(pm.frames[s.frame_id].placement.homogeneous)
            else:  # a shape off the chain: placed as the joints off it stand (neutral)
                self.on_chain = False
                inverse = data.oMi[ancestor].inverse()
                placements.append((inverse * data.oMf[s.frame_id]).homogeneous)
        self._slot, self._placement = np.array(slots), np.array(placements)
        self._layout = [
            (int(pm.joints[j].idx_v), int(pm.joints[j].idx_q), pm.joints[j].nq == 2)
            for j in range(1, pm.njoints)
        ]

    def capsules(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Capsule end points in the base frame ``(n, shapes, 2, 3)``, and each shape's link
        frame in the base frame ``(n, shapes, 4, 4)``, of joint values ``samples (n, nv)`` (one
        per arm joint)."""
        return self._place(self._shape_frames(samples))

    def capsules_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`capsules`, of configurations ``q (n, nq)`` in Pinocchio's layout whose
        joints off the camera's chain are neutral (the capability map's samples)."""
        return self._place(self._chain_frames(q))

    def _place(self, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot, trans = M[..., :3, :3], M[..., :3, 3]
        return np.einsum("nkij,kej->nkei", rot, self.ends) + trans[:, :, None, :], M

    def _chain_frames(self, q: np.ndarray) -> np.ndarray:
        """Each shape's frame in the base frame, ``(n, shapes, 4, 4)``, of ``q (n, nq)``."""
        joints = self._chain.joint_frames(q)  # (n, c, 4, 4)
        parent = np.concatenate([np.eye(4)[None, None].repeat(len(q), 0), joints], axis=1)
        return parent[:, self._slot + 1] @ self._placement

    def _shape_frames(self, samples: np.ndarray) -> np.ndarray:
        """Each shape's frame (Pinocchio's ``oMf``) in the base frame, ``(n, shapes, 4, 4)``:
        vectorised over the samples along the arm's chain when every shape rides it
        (:meth:`~optcover.reach.chain_fk.ChainKinematics.joint_frames`), else Pinocchio's FK
        sample by sample."""
        if self.on_chain:
            q = np.empty((len(samples), self.model.nq))
            for iv, iq, two in self._layout:
                if two:
                    q[:, iq], q[:, iq + 1] = np.cos(samples[:, iv]), np.sin(samples[:, iv])
                else:
                    q[:, iq] = samples[:, iv]
            return self._chain_frames(q)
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

    def _screened(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pairs (p,) int, shapes (k,) bool)``: the self-collision pairs and the moving shapes
        against the floor that :meth:`clear_of_self` tests: those of primitive shapes (a mesh's
        capsule is its bounding sphere: too loose to refuse anything on), less the pairs whose
        capsules touch at home (the robot's collision-free home: their capsules are too loose
        for them); computed once."""
        if self._screen is None:
            primitive = np.array(
                [s.kind in ("box", "cylinder", "sphere") for s in self.model.shapes], dtype=bool
            )
            pairs = np.flatnonzero(primitive[self.pairs[:, 0]] & primitive[self.pairs[:, 1]])
            if len(pairs) and self._chain is not None:
                local, frames = self.capsules_at(np.asarray(self.model.home, dtype=float)[None])
                pairs = np.array(
                    [p for p in pairs if not self._touching(local, frames, [p])[0]],
                    dtype=np.int64,
                )
            self._screen = (pairs, self.moving & primitive)
        return self._screen

    def clear_of_self(self, local: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``(n,) bool``: the configurations whose capsules (end points ``local (n, k, 2, 3)``,
        link frames ``frames (n, k, 4, 4)``, base frame, from :meth:`capsules`) prove the
        screened self-collision pairs apart and the screened moving shapes above the floor
        (:meth:`_screened`: those of primitive shapes); a capsule encloses its shape, so False
        may still be free, and True is free of every screened pair."""
        pairs, floor = self._screened()
        low = local[..., 2].min(axis=2) - self.radius[None]
        ok = np.all(low[:, floor] >= 0, axis=1)
        if len(pairs):
            ok[ok] = ~self._touching(local[ok], frames[ok], pairs)
        return ok

    def _touching(self, local: np.ndarray, frames: np.ndarray, pairs) -> np.ndarray:
        """``(n,) bool``: whether any of the self-collision ``pairs`` (indices into
        :attr:`pairs`) may touch, by their capsules (as :meth:`clear_of_self` takes them).

        A pair is apart when the bounding spheres of its capsules are, else when its capsules'
        axes are farther apart than their radii, or, for a pair with a box, when the other
        capsule's axis misses the box grown by its radius (a slab test in the box's frame)."""
        pairs = np.asarray(pairs, dtype=np.int64)
        r = self.radius
        i, j = self.pairs[pairs, 0], self.pairs[pairs, 1]
        centre = local.mean(axis=2)  # (n, k, 3)
        gap = np.linalg.norm(centre[:, i] - centre[:, j], axis=2) - (
            self.sphere[i] + self.sphere[j]
        )
        sn, sk = np.nonzero(gap <= 0)  # the (sample, pair) whose spheres meet
        sp = pairs[sk]
        apart = np.ones(len(sn), dtype=bool)
        row = self._box_row[sp]
        plain = row < 0
        a, p = sn[plain], sp[plain]
        pi, pj = self.pairs[p, 0], self.pairs[p, 1]
        apart[plain] = segment_distances(
            local[a, pi, 0], local[a, pi, 1], local[a, pj, 0], local[a, pj, 1]
        ) > (r[pi] + r[pj])
        a, k = sn[~plain], row[~plain]
        box, other = self.boxed[k, 1], self.boxed[k, 2]
        ends = _in_box_frame(frames[a, box] @ self.origins[box], local[a, other])
        grown = self.half[k] + r[other][:, None]
        apart[~plain] = ~_segment_meets_box(ends[:, 0], ends[:, 1], grown)
        touching = np.zeros(len(local), dtype=bool)
        touching[sn[~apart]] = True
        return touching

    def box_gaps(self, local: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """``(n, b)`` metres: a lower bound of the gap between the box and the other shape of
        each self-collision pair with a box (:attr:`boxed`), from the capsule end points
        ``local (n, k, 2, 3)`` and link frames ``frames (n, k, 4, 4)`` (base frame): the box's
        distance to :data:`BOX_SAMPLES` points of the other capsule's axis, less half their
        spacing along it (the distance moves no faster than the point) and the capsule's
        radius."""
        _, box, other = self.boxed.T
        ends = _in_box_frame(frames[:, box] @ self.origins[box], local[:, other])  # (n, b, 2, 3)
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


class SelfScreen:
    """Which sampled configurations are clear of self-collision: the robot's capsules
    (:meth:`RobotCapsules.clear_of_self`: the screened self-collision pairs apart, the screened
    moving shapes above the floor), conservative: a configuration it refuses may be free, one it
    clears is free of the pairs it screens.

    The map keeps only the samples it clears (``CapabilityMapOptions.self_clear``,
    :mod:`optcover.reach.build`): a pose where every configuration the samples found folds the
    arm into the base, a wheel or itself is not in the map, so the planner does not choose it
    and then lose it to the verifier (the bundled tank with its mission: 38 % of the verifier's
    checks passed without the screen, seed 2; 65 % with it, seeds 1 and 11)."""

    #: configurations per batch (memory: about 3 kB each)
    BLOCK = 20_000

    def __init__(self, robot_model):
        self.capsules = RobotCapsules(robot_model)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """``(n,) bool`` of configurations ``q (n, nq)`` (Pinocchio's layout, the joints off the
        camera's chain neutral)."""
        out = np.zeros(len(q), dtype=bool)
        for a in range(0, len(q), self.BLOCK):
            local, frames = self.capsules.capsules_at(q[a : a + self.BLOCK])
            out[a : a + self.BLOCK] = self.capsules.clear_of_self(local, frames)
        return out


def _in_box_frame(T: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Capsule end points ``ends (..., 2, 3)`` (base frame) in the frames of boxes posed ``T
    (..., 4, 4)`` (base frame)."""
    return np.einsum("...ji,...ej->...ei", T[..., :3, :3], ends - T[..., None, :3, 3])


def _segment_meets_box(a: np.ndarray, b: np.ndarray, half: np.ndarray) -> np.ndarray:
    """``(m,) bool``: whether segments ``a-b`` (``(m, 3)`` each) meet the boxes
    ``[-half, half]`` (``(m, 3)``), all in the boxes' frames (slab test)."""
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    for k in range(3):
        still = np.abs(d[:, k]) < 1e-15
        inside = np.abs(a[:, k]) <= half[:, k]
        step = np.where(still, 1.0, d[:, k])
        ta, tb = (-half[:, k] - a[:, k]) / step, (half[:, k] - a[:, k]) / step
        lo = np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
        hi = np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
        t0, t1 = np.maximum(t0, lo), np.minimum(t1, hi)
    return t0 <= t1
