"""The mission played back: where the base stands and what the arm's joints read at any time.

Built on the measured timeline (:func:`optcover.mission.ros2_timeline.measured_timeline`): stop
``i`` starts when stop ``i - 1`` ends. Over its first ``drive_s + turn_s`` the base drives the
leg that brings it there (the route's ``legs`` path from the previous base, else the straight
line): it turns in place into the first segment, drives each segment, turns between them and
finally to the stop's yaw, the stop's ``turn_s`` shared among the turns by their angles and its
``drive_s`` among the segments by their lengths (so the timeline is the one the mission records,
whatever speed it was timed at). The arm holds the drive pose until the arm starts (after
``settle_s``), then runs the stop's trajectory (:func:`~optcover.mission.ros2_timeline.
stop_trajectory`: the motions with the capture dwell at each view), back to the drive pose.
Between samples, base pose and joint values are interpolated linearly (the yaw unwrapped, so the
base never turns the long way round).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanFormatError
from .drive import wrap_angle
from .ros2_timeline import measured_timeline, plan_mission, plan_parts

__all__ = ["Playback", "StopSpan", "mission_playback", "sample_times"]


@dataclass(frozen=True)
class StopSpan:
    """When one stop's phases happen, seconds from the mission start.

    Attributes
    ----------
    index, base : int
        The stop's index (route order) and its base in the plan.
    start, arrive, arm_start, end : float
        The leg starts; the base arrives; the arm starts (settled); the arm is back in the drive
        pose and the stop ends (the next stop's ``start``).
    views : tuple of int
    captures : tuple of float
        When each view's capture starts.
    dwell : float
        How long each capture holds its view.
    """

    index: int
    base: int
    start: float
    arrive: float
    arm_start: float
    end: float
    views: tuple
    captures: tuple
    dwell: float


@dataclass(frozen=True)
class Playback:
    """The mission as functions of time (see the module docstring).

    Attributes
    ----------
    joint_names : tuple of str
        The columns of :meth:`at`'s joint values (the mission's arm joints).
    duration : float, seconds
    stops : tuple of StopSpan
    """

    joint_names: tuple
    duration: float
    stops: tuple
    _base_t: np.ndarray
    _base: np.ndarray
    _arm_t: np.ndarray
    _arm: np.ndarray

    def at(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Base poses ``(n, 3)`` (x, y m; yaw rad, unwrapped) and joint values ``(n, nv)`` at
        ``times`` (seconds; clipped to the mission)."""
        t = np.clip(np.asarray(times, dtype=float).reshape(-1), 0.0, self.duration)
        return _piecewise(self._base_t, self._base, t), _piecewise(self._arm_t, self._arm, t)


def _piecewise(keys: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` (k, d) at ``keys`` (k,) non-decreasing; at a repeated
    key (a jump) the later value holds."""
    if len(keys) == 1:
        return np.repeat(values[:1], len(t), axis=0)
    i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, len(keys) - 2)
    t0, t1 = keys[i], keys[i + 1]
    span = t1 - t0
    f = np.where(span > 0, (t - t0) / np.where(span > 0, span, 1.0), 1.0)
    f = np.clip(f, 0.0, 1.0)[:, None]
    return values[i] * (1.0 - f) + values[i + 1] * f


def _leg_path(view: dict, previous: int, base: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The route's floor path from base ``previous`` to ``base`` (its ``legs``), from ``a`` to
    ``b``; the straight line without one."""
    route = view.get("route")
    legs = (route.get("legs") if isinstance(route, dict) else None) or []
    for leg in legs:
        if isinstance(leg, dict) and leg.get("from") == previous and leg.get("to") == base:
            raw = leg.get("path")
            try:  # a list (plan.json) or an array (a plan in memory)
                path = np.asarray([] if raw is None else raw, dtype=float).reshape(-1, 2)
            except (TypeError, ValueError):
                raise PlanFormatError(
                    f"route.legs {previous}->{base}: path must be [x, y] points"
                ) from None
            if len(path) and np.all(np.isfinite(path)):
                ends = [a[None]] if np.linalg.norm(path[0] - a) > 1e-9 else []
                tail = [b[None]] if np.linalg.norm(path[-1] - b) > 1e-9 else []
                return np.vstack([*ends, path, *tail])
    return np.vstack([a, b])


def _leg_keys(path, yaw0: float, end_yaw: float, t0: float, drive_s: float, turn_s: float):
    """Key times and poses ``(t, x, y, yaw)`` of a drive leg starting at ``t0`` with the yaw
    ``yaw0`` (unwrapped); the last key at ``t0 + drive_s + turn_s``."""
    steps = np.diff(path, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    moving = lengths > 1e-9
    starts, steps, lengths = path[:-1][moving], steps[moving], lengths[moving]
    targets = [math.atan2(s[1], s[0]) for s in steps] + [float(end_yaw)]
    yaws, cur = [], float(yaw0)
    for h in targets:
        cur += wrap_angle(h - cur)
        yaws.append(cur)
    angles = np.abs(np.diff([float(yaw0), *yaws]))
    turn = angles / angles.sum() * turn_s if angles.sum() > 1e-12 else np.zeros(len(angles))
    drive = lengths / lengths.sum() * drive_s if lengths.sum() > 1e-12 else np.zeros(len(lengths))
    t, (x, y) = t0, path[0]
    keys = [(t, x, y, float(yaw0))]
    for k in range(len(targets)):
        t += float(turn[k])
        keys.append((t, x, y, yaws[k]))
        if k < len(steps):
            t += float(drive[k])
            x, y = starts[k] + steps[k]
            keys.append((t, x, y, yaws[k]))
    x, y = path[-1]
    keys.append((t0 + drive_s + turn_s, x, y, yaws[-1]))  # the rest of the time, if any: held
    return keys


def mission_playback(plan) -> Playback | None:
    """The plan's mission as functions of time, or None when the plan holds no mission (no
    ``mission.stops``: the mission was not built, or the sequential pipeline).

    Parameters
    ----------
    plan : Plan or dict

    Raises
    ------
    PlanFormatError
        A malformed plan or mission (:func:`~optcover.mission.ros2_timeline.measured_timeline`).
    """
    bases, positions, _, _, view = plan_parts(plan)
    mission = plan_mission(view)
    if mission is None or not mission.stops:
        return None
    timeline = measured_timeline(mission, len(bases), len(positions))
    drive = np.asarray(mission.drive_pose, dtype=float)
    base_keys, arm_t, arm_q, spans = [], [], [], []
    start, yaw, previous = 0.0, None, None
    for stop, times in zip(mission.stops, timeline):
        pose = times.pose
        if previous is None:
            yaw = float(pose[2])
            base_keys.append((start, pose[0], pose[1], yaw))
        else:
            path = _leg_path(view, previous[0], stop.base, previous[1], pose[:2])
            keys = _leg_keys(path, yaw, float(pose[2]), start, stop.drive_s, stop.turn_s)
            base_keys += keys
            yaw = keys[-1][3]
        arm_t += [start, times.arm_start]
        arm_q += [drive, drive]
        end = times.arm_start
        if times.points is not None:
            t, q = times.points[0], times.points[1]
            arm_t += list(times.arm_start + t)
            arm_q += list(q)
            end = times.arm_start + float(t[-1])
        end = max(end, start + stop.total_s)
        base_keys.append((end, pose[0], pose[1], yaw))
        dwell = stop.capture_s / len(stop.views) if stop.views else 0.0
        spans.append(
            StopSpan(times.index, stop.base, start, times.arrive, times.arm_start, end,
                     tuple(stop.views), tuple(times.captures), float(dwell))
        )  # fmt: skip
        previous = (stop.base, pose[:2])
        start = end
    arm_t.append(start)
    arm_q.append(drive)
    base = np.array(base_keys, dtype=float)
    return Playback(
        joint_names=tuple(mission.joint_names),
        duration=float(start),
        stops=tuple(spans),
        _base_t=base[:, 0],
        _base=base[:, 1:],
        _arm_t=np.asarray(arm_t, dtype=float),
        _arm=np.asarray(arm_q, dtype=float).reshape(len(arm_t), -1),
    )


def sample_times(duration: float, rate: float, max_frames: int) -> np.ndarray:
    """Evenly spaced times from 0 to ``duration`` (both included), ``rate`` per second or fewer:
    at most ``max_frames`` (at least 2, or 1 for a mission of no time)."""
    if not duration > 0:
        return np.zeros(1)
    n = min(int(max_frames), int(math.ceil(duration * float(rate))) + 1)
    return np.linspace(0.0, duration, max(n, 2))
