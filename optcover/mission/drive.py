"""The drive leg between two stops: the route's floor path at the robot's ``drive_speed``, turning
in place at its ``turn_rate`` (:mod:`optcover.mission.build`, :mod:`optcover.mission.playback`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["drive_leg", "wrap_angle"]


def drive_leg(path, start_yaw: float, end_yaw: float, speed: float, turn_rate_deg: float):
    """Length and times of one drive leg: straight segments at ``speed``, turns in place.

    Parameters
    ----------
    path : (m, 2) float, metres
        Floor path, from the previous base to this one.
    start_yaw, end_yaw : float, radians
        The base's yaw at the previous stop and at this one.
    speed : float, m/s
    turn_rate_deg : float, degrees/s

    Returns
    -------
    length_m, drive_s, turn_s : float
        The turns: into the first segment, between segments, and to ``end_yaw`` (each the
        smaller angle, in place).
    """
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    steps = np.diff(path, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    steps, lengths = steps[lengths > 1e-9], lengths[lengths > 1e-9]
    length = float(lengths.sum())
    headings = [math.atan2(s[1], s[0]) for s in steps]
    turns = [float(start_yaw), *headings, float(end_yaw)]
    angle = sum(abs(wrap_angle(b - a)) for a, b in zip(turns[:-1], turns[1:]))
    return length, length / float(speed), math.degrees(angle) / float(turn_rate_deg)


def wrap_angle(a: float) -> float:
    """``a`` (radians) turned into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi
