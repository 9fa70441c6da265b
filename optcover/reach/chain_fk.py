"""Forward kinematics of one kinematic chain for millions of configurations at once (numpy).

:class:`ChainKinematics` reads the chain from a Pinocchio model's root to one frame (the camera)
and evaluates, for a batch of configurations ``q`` (in Pinocchio's layout, ``(n, nq)``), the
position of every joint origin on the chain and the frame's pose, with stacked 3 x 3 products
instead of a Python loop over samples. It also samples configurations uniformly within the joint
limits and decides whether the chain's reach depends on the base yaw (:meth:`yaw_invariant`).

Supported joints: revolute about x, y, z or any axis (``RX``, ``RY``, ``RZ``,
``RevoluteUnaligned``), continuous ones (``RUBX``, ``RUBY``, ``RUBZ``,
``RevoluteUnboundedUnaligned``: two configuration values cos, sin, so ``model.nq`` may exceed
``model.nv``) and prismatic ones (``PX``, ``PY``, ``PZ``, ``PrismaticUnaligned``). Any other joint
on the chain is refused with a :class:`~optcover.errors.RobotError` naming it. Joints off the chain
(another arm, a head) do not move the frame and are left at their neutral values.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import RobotError

__all__ = ["ChainKinematics"]

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {
    "JointModelRUBX",
    "JointModelRUBY",
    "JointModelRUBZ",
    "JointModelRevoluteUnboundedUnaligned",
}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}

_FULL_TURN = 2 * math.pi - 1e-9
_ON_AXIS = 1e-6  # metres / unit-vector components: "vertical through the base centre"


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations by ``angle`` (n,) about the unit ``axis`` (3,) -> (n, 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return _rotation_cs(axis, c, s)


def _rotation_cs(axis: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    x, y, z = axis
    t = 1.0 - c
    R = np.empty((len(c), 3, 3))
    R[:, 0, 0] = c + x * x * t
    R[:, 0, 1] = x * y * t - z * s
    R[:, 0, 2] = x * z * t + y * s
    R[:, 1, 0] = y * x * t + z * s
    R[:, 1, 1] = c + y * y * t
    R[:, 1, 2] = y * z * t - x * s
    R[:, 2, 0] = z * x * t - y * s
    R[:, 2, 1] = z * y * t + x * s
    R[:, 2, 2] = c + z * z * t
    return R


class ChainKinematics:
    """Batched forward kinematics of the chain from the root of ``model`` to ``frame_id``.

    Parameters
    ----------
    model : pinocchio.Model
        A fixed-base model (possibly reduced, with locked joints); its root frame is the base
        frame.
    frame_id : int
        The frame at the end of the chain (the camera).

    Attributes
    ----------
    joints : tuple of int
        Pinocchio joint ids on the chain, from the root outwards.
    names : tuple of str
        Their names.
    kinds : tuple of str
        ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per chain joint.
    axes : ndarray, shape (k, 3)
        Unit joint axes, each in its joint's own frame.
    lower, upper : ndarray, shape (k,)
        Limits of the chain joints (radians or metres; ``-pi, pi`` for continuous joints).

    Raises
    ------
    RobotError
        A joint on the chain is of an unsupported type, or a bounded joint has no finite limits
        ``lower <= upper``.
    """

    def __init__(self, model, frame_id: int):
        import pinocchio as pin

        self.model = model
        self.frame_id = int(frame_id)
        frame = model.frames[self.frame_id]
        chain = []
        j = int(frame.parentJoint)
        while j != 0:
            chain.append(j)
            j = int(model.parents[j])
        chain.reverse()
        self.joints = tuple(chain)
        self.names = tuple(model.names[j] for j in chain)

        lo_all = np.asarray(model.lowerPositionLimit, dtype=float)
        hi_all = np.asarray(model.upperPositionLimit, dtype=float)
        kinds, axes, lower, upper, idx = [], [], [], [], []
        for j in chain:
            jm = model.joints[j]
            short, name = jm.shortname(), model.names[j]
            if short in _REVOLUTE:
                kind = "revolute"
            elif short in _CONTINUOUS:
                kind = "continuous"
            elif short in _PRISMATIC:
                kind = "prismatic"
            else:
                raise RobotError(
                    f"joint {name!r} ({short}) on the chain to frame {frame.name!r} is not "
                    "supported: only revolute, continuous and prismatic joints"
                )
            if kind == "continuous":
                lo, hi = -math.pi, math.pi
            else:
                lo, hi = float(lo_all[jm.idx_q]), float(hi_all[jm.idx_q])
                if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                    raise RobotError(
                        f"joint {name!r} needs finite limits lower <= upper, got [{lo}, {hi}]"
                    )
            kinds.append(kind)
            axes.append(self._axis(pin, j, kind))
            lower.append(lo)
            upper.append(hi)
            idx.append(int(jm.idx_q))
        self.kinds = tuple(kinds)
        self.axes = np.array(axes, dtype=float).reshape(-1, 3)
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)
        self._idx_q = tuple(idx)
        self._placements = [
            (
                np.array(model.jointPlacements[j].rotation, dtype=float),
                np.array(model.jointPlacements[j].translation, dtype=float),
            )
            for j in chain
        ]
        self._frame_R = np.array(frame.placement.rotation, dtype=float)
        self._frame_p = np.array(frame.placement.translation, dtype=float)
        self._neutral = np.array(pin.neutral(model), dtype=float)

    def _axis(self, pin, j: int, kind: str) -> np.ndarray:
        """The joint's unit axis in its own frame, read from Pinocchio's motion of one unit."""
        jm = self.model.joints[j]
        data = self.model.createData()
        q = np.array(pin.neutral(self.model), dtype=float)
        if kind == "continuous":
            q[jm.idx_q : jm.idx_q + 2] = (math.cos(1.0), math.sin(1.0))
        else:
            q[jm.idx_q] = 1.0
        pin.forwardKinematics(self.model, data, q)
        motion = self.model.jointPlacements[j].inverse() * data.liMi[j]
        if kind == "prismatic":
            axis = np.array(motion.translation, dtype=float)
        else:
            axis = np.array(pin.log3(motion.rotation), dtype=float)
        return axis / np.linalg.norm(axis)

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` configurations uniform within the limits of the chain joints.

        Continuous joints get a uniform angle stored as (cos, sin); joints off the chain stay
        neutral.

        Returns
        -------
        ndarray, shape (n, nq)
        """
        q = np.tile(self._neutral, (n, 1))
        values = rng.uniform(self.lower, self.upper, size=(n, len(self.joints)))
        for k, i in enumerate(self._idx_q):
            if self.kinds[k] == "continuous":
                q[:, i] = np.cos(values[:, k])
                q[:, i + 1] = np.sin(values[:, k])
            else:
                q[:, i] = values[:, k]
        return q

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses along the chain for a batch of configurations, in the root (base) frame.

        Parameters
        ----------
        q : ndarray, shape (n, nq)
            Configurations in Pinocchio's layout.

        Returns
        -------
        origins : ndarray, shape (n, k, 3), metres
            Origin of every chain joint's frame (after its motion, as Pinocchio's ``oMi``).
        rotation : ndarray, shape (n, 3, 3)
            Orientation of the end frame.
        position : ndarray, shape (n, 3), metres
            Origin of the end frame.
        """
        frames = self.joint_frames(q)
        origins = frames[..., :3, 3]
        if len(self.joints):
            R, p = frames[:, -1, :3, :3], frames[:, -1, :3, 3]
        else:  # the frame rides the root
            R, p = np.broadcast_to(np.eye(3), (len(frames), 3, 3)), np.zeros((len(frames), 3))
        position = p + R @ self._frame_p
        return origins, R @ self._frame_R, position

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """Every chain joint's frame (after its motion, as Pinocchio's ``oMi``) in the root
        frame, for a batch of configurations ``q (n, nq)`` (Pinocchio's layout).

        Returns
        -------
        ndarray, shape (n, k, 4, 4)
            Homogeneous transforms, ``k = len(self.joints)``.
        """
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.nq:
            raise RobotError(f"q must have shape (n, {self.nq}), got {q.shape}")
        n = len(q)
        R = np.broadcast_to(np.eye(3), (n, 3, 3))
        p = np.zeros((n, 3))
        out = np.zeros((n, len(self.joints), 4, 4))
        out[..., 3, 3] = 1.0
        for k, (Rp, tp) in enumerate(self._placements):
            p = p + R @ tp
            R = R @ Rp
            i, axis = self._idx_q[k], self.axes[k]
            if self.kinds[k] == "prismatic":
                p = p + q[:, i, None] * (R @ axis)
            elif self.kinds[k] == "continuous":
                R = R @ _rotation_cs(axis, q[:, i], q[:, i + 1])
            else:
                R = R @ _rotation(axis, q[:, i])
            out[:, k, :3, :3] = R
            out[:, k, :3, 3] = p
        return out

    def reach_bound(self) -> float:
        """Upper bound of the frame's distance from the root origin over all configurations:
        the lengths of the joint placements, the frame's offset and the prismatic travels
        (metres)."""
        total = sum(float(np.linalg.norm(tp)) for _, tp in self._placements)
        total += float(np.linalg.norm(self._frame_p))
        for k, kind in enumerate(self.kinds):
            if kind == "prismatic":
                total += max(abs(self.lower[k]), abs(self.upper[k]))
        return total

    def moving_origins(self, rng: np.random.Generator, probes: int = 64) -> np.ndarray:
        """Which chain joint origins move with ``q`` (by FK of ``probes`` random configurations).

        Returns
        -------
        ndarray, shape (k,) bool
            False for an origin that stays put (e.g. the shoulder on a pan axis).
        """
        origins, _, _ = self.forward(self.sample(rng, probes))
        return np.ptp(origins, axis=0).max(axis=1) > 1e-9

    def yaw_invariant(self) -> bool:
        """Whether the frame's reachable set is the same for every base yaw.

        Walking from the root: prismatic joints along the vertical keep the question open; the
        first revolute joint decides: it must turn about the vertical through the base centre
        (its axis and origin at x = y = 0 in the base frame) all the way round (continuous, or
        ``upper - lower >= 2 pi``). Anything else (an arm off centre, a limited pan, a
        horizontal slide, no revolute joint) makes the reach depend on the yaw.
        """
        R = np.eye(3)
        p = np.zeros(3)
        for k, (Rp, tp) in enumerate(self._placements):
            p = p + R @ tp
            R = R @ Rp
            axis = R @ self.axes[k]
            vertical = math.hypot(axis[0], axis[1]) < _ON_AXIS
            if self.kinds[k] == "prismatic":
                if not vertical:
                    return False
                continue  # a vertical slide moves p along z only
            centred = math.hypot(p[0], p[1]) < _ON_AXIS
            full = self.kinds[k] == "continuous" or self.upper[k] - self.lower[k] >= _FULL_TURN
            return bool(vertical and centred and full)
        return False
