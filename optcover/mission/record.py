"""The executable mission of a plan: what the robot runs, stop by stop, and its JSON form.

A mission is the plan's route driven stop by stop. At each stop (a base of the plan) the base parks
at its pose, the arm leaves its drive pose, visits the stop's views in order, each at the joint
configuration that is executed, and returns to the drive pose before the base drives on. Every
arm motion between two consecutive configurations is a collision-free path, timed under the robot's
joint velocity and acceleration limits.

Joint values. Every configuration and trajectory here holds **one value per arm joint**
(``joint_names``: the robot's ``arm_joints`` in the URDF's tree order; radians or metres), what a
``trajectory_msgs/JointTrajectory`` carries. A continuous joint's value is its angle, unwrapped along
a motion (it may leave (-pi, pi]). :meth:`optcover.robot.RobotModel.configuration` turns values into
Pinocchio's configuration of the reduced model (cos, sin for continuous joints), and
:meth:`~optcover.robot.RobotModel.full_configuration` into the ``q`` a plan's ``ik.q`` records.

JSON form: ``plan.json``'s ``mission.stops`` (see :func:`stop_to_json`); arrays are packed as
:func:`optcover.plan.packed.pack` packs them (float64, ``<f8``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PlanFormatError
from ..plan.packed import pack, unpack

__all__ = [
    "DRIVE",
    "Mission",
    "Motion",
    "Stop",
    "Trajectory",
    "mission_from_json",
    "mission_to_json",
    "stop_to_json",
]

#: The name of the drive pose where a motion starts or ends (``Motion.start``, ``Motion.end``).
DRIVE = "drive"


@dataclass(frozen=True)
class Trajectory:
    """A timed arm motion, sampled.

    Attributes
    ----------
    t : (m,) float, seconds
        Sample times, from 0, strictly increasing; ``t[-1]`` is the motion's duration.
    q : (m, nv) float
        Joint values at the samples (radians, metres).
    qd : (m, nv) float
        Joint velocities at the samples (rad/s, m/s).
    qdd : (m, nv) float
        Joint accelerations at the samples (rad/s^2, m/s^2).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


@dataclass(frozen=True)
class Motion:
    """The arm's motion between two consecutive configurations of a stop.

    Attributes
    ----------
    start, end : str or int
        :data:`DRIVE` (the drive pose) or the index of a viewpoint of the plan.
    path : (k, nv) float
        The geometric path: waypoints joined by straight joint-space segments, each checked free of
        collision so that no point of the robot moves more than the mission's ``resolution_m``
        between two checked configurations. ``path[0]`` and ``path[-1]`` are the configurations of
        ``start`` and ``end``.
    method : str
        ``"straight"`` (one segment), ``"via"`` (two segments through a configuration that moves
        the shoulder or the wrist joints first), ``"planned"`` (a sampling planner's
        simplified path) or ``"detour"`` (two of these joined at the drive pose).
    trajectory : Trajectory
        ``path`` timed; ``trajectory.q[0] == path[0]`` and ``trajectory.q[-1] == path[-1]``.
    """

    start: str | int
    end: str | int
    path: np.ndarray
    method: str
    trajectory: Trajectory


@dataclass(frozen=True)
class Stop:
    """One stop of the mission: the base parked, the arm through its views and back.

    Attributes
    ----------
    base : int
        Index into the plan's ``bases`` (route order: stop ``i`` is base ``i``).
    pose : (3,) float
        ``x, y`` (m) and ``yaw`` (rad) of the base.
    views : tuple of int
        Indices into the plan's ``viewpoints``, in execution order.
    q : (k, nv) float
        The executed joint values of each view, in ``views`` order.
    motions : tuple of Motion
        ``k + 1`` motions: drive pose -> ``views[0]`` -> ... -> ``views[-1]`` -> drive pose (none
        for a stop without views).
    leg_m : float
        Length of the drive leg that brings the base here (0 for the first stop).
    drive_s, turn_s : float
        Seconds of that leg: driving at the robot's ``drive_speed``, turning in place at its
        ``turn_rate`` (into the leg, between its segments, and to the stop's yaw).
    arm_s : float
        Sum of the motions' durations.
    capture_s : float
        Dwell at the views (``capture_s`` per view).
    settle_s : float
        Settling after parking.
    """

    base: int
    pose: np.ndarray
    views: tuple
    q: np.ndarray
    motions: tuple
    leg_m: float
    drive_s: float
    turn_s: float
    arm_s: float
    capture_s: float
    settle_s: float

    @property
    def total_s(self) -> float:
        return self.drive_s + self.turn_s + self.arm_s + self.capture_s + self.settle_s


@dataclass(frozen=True)
class Mission:
    """The whole mission.

    Attributes
    ----------
    joint_names : tuple of str
        The arm joints, the columns of every configuration.
    drive_pose : (nv,) float
        The arm's pose while the base drives; every stop starts and ends in it.
    resolution_m : float
        The largest distance any point of the robot moves between two collision checks of a motion.
    tolerance : tuple of (float, float)
        The parking tolerance every stop was verified to: ``(xy_m, yaw_deg)``; (0, 0) when off.
    stops : tuple of Stop
    """

    joint_names: tuple
    drive_pose: np.ndarray
    resolution_m: float
    tolerance: tuple
    stops: tuple

    def totals(self) -> dict:
        """Measured seconds by component: ``drive_s``, ``turn_s``, ``arm_s``, ``capture_s``,
        ``settle_s`` and their sum ``total_s``."""
        keys = ("drive_s", "turn_s", "arm_s", "capture_s", "settle_s")
        out = {k: float(sum(getattr(s, k) for s in self.stops)) for k in keys}
        out["total_s"] = float(sum(out.values()))
        return out


def _endpoint(value):
    return value if value == DRIVE else int(value)


def trajectory_to_json(tr: Trajectory) -> dict:
    return {
        "t": pack(tr.t, "<f8"),
        "q": pack(tr.q, "<f8"),
        "qd": pack(tr.qd, "<f8"),
        "qdd": pack(tr.qdd, "<f8"),
        "duration_s": tr.duration,
    }


def stop_to_json(stop: Stop) -> dict:
    """One stop as ``plan.json`` records it under ``mission.stops``.

    Keys: ``base``, ``pose`` [x, y, yaw], ``views``, ``q`` (packed (k, nv)), ``leg_m``, ``drive_s``,
    ``turn_s``, ``arm_s``, ``capture_s``, ``settle_s``, ``total_s`` and ``motions``: each
    ``start``, ``end`` (``"drive"`` or a viewpoint index), ``method``, ``path`` (packed (k, nv))
    and ``trajectory`` (``t``, ``q``, ``qd``, ``qdd`` packed, ``duration_s``).
    """
    return {
        "base": int(stop.base),
        "pose": [float(v) for v in stop.pose],
        "views": [int(v) for v in stop.views],
        "q": pack(stop.q, "<f8"),
        "leg_m": float(stop.leg_m),
        "drive_s": float(stop.drive_s),
        "turn_s": float(stop.turn_s),
        "arm_s": float(stop.arm_s),
        "capture_s": float(stop.capture_s),
        "settle_s": float(stop.settle_s),
        "total_s": float(stop.total_s),
        "motions": [
            {
                "start": m.start,
                "end": m.end,
                "method": m.method,
                "path": pack(m.path, "<f8"),
                "trajectory": trajectory_to_json(m.trajectory),
            }
            for m in stop.motions
        ],
    }


def mission_to_json(mission: Mission) -> dict:
    """The mission's part of ``plan.json``'s ``mission`` section (the planner adds the model's
    estimate beside it): ``joint_names``, ``drive_pose``, ``resolution_m``, ``tolerance``
    (``xy_m``, ``yaw_deg``), ``stops`` and the measured ``measured`` totals."""
    return {
        "joint_names": list(mission.joint_names),
        "drive_pose": [float(v) for v in mission.drive_pose],
        "resolution_m": float(mission.resolution_m),
        "tolerance": {"xy_m": float(mission.tolerance[0]), "yaw_deg": float(mission.tolerance[1])},
        "stops": [stop_to_json(s) for s in mission.stops],
        "measured": mission.totals(),
    }


def _array(value, where: str, ndim: int) -> np.ndarray:
    a = unpack(value, "f")
    if a.ndim != ndim and not (a.size == 0 and ndim == 2):
        raise PlanFormatError(f"{where} must be a {ndim}-d array, got shape {a.shape}")
    return a


def mission_from_json(data: dict) -> Mission:
    """The :class:`Mission` of a plan's ``mission`` section (as :func:`mission_to_json` writes it).

    Raises
    ------
    PlanFormatError
        A key is missing or an array is malformed.
    """
    try:
        names = tuple(str(n) for n in data["joint_names"])
        nv = len(names)
        stops = []
        for i, s in enumerate(data["stops"]):
            where = f"mission.stops[{i}]"
            motions = []
            for j, m in enumerate(s["motions"]):
                tr = m["trajectory"]
                w = f"{where}.motions[{j}]"
                motions.append(
                    Motion(
                        start=_endpoint(m["start"]),
                        end=_endpoint(m["end"]),
                        path=_array(m["path"], f"{w}.path", 2).reshape(-1, nv),
                        method=str(m["method"]),
                        trajectory=Trajectory(
                            t=_array(tr["t"], f"{w}.trajectory.t", 1),
                            q=_array(tr["q"], f"{w}.trajectory.q", 2).reshape(-1, nv),
                            qd=_array(tr["qd"], f"{w}.trajectory.qd", 2).reshape(-1, nv),
                            qdd=_array(tr["qdd"], f"{w}.trajectory.qdd", 2).reshape(-1, nv),
                        ),
                    )
                )
            stops.append(
                Stop(
                    base=int(s["base"]),
                    pose=np.array(s["pose"], dtype=float).reshape(3),
                    views=tuple(int(v) for v in s["views"]),
                    q=_array(s["q"], f"{where}.q", 2).reshape(-1, nv),
                    motions=tuple(motions),
                    leg_m=float(s["leg_m"]),
                    drive_s=float(s["drive_s"]),
                    turn_s=float(s["turn_s"]),
                    arm_s=float(s["arm_s"]),
                    capture_s=float(s["capture_s"]),
                    settle_s=float(s["settle_s"]),
                )
            )
        tol = data["tolerance"]
        return Mission(
            joint_names=names,
            drive_pose=np.array(data["drive_pose"], dtype=float).reshape(nv),
            resolution_m=float(data["resolution_m"]),
            tolerance=(float(tol["xy_m"]), float(tol["yaw_deg"])),
            stops=tuple(stops),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFormatError(f"malformed mission section ({type(exc).__name__}: {exc})") from None
