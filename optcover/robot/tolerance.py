"""The parking tolerance: a real base parks within ``(xy_m, yaw_deg)`` of its goal, and every
(view, base) pair is verified from the centre and the 8 corners of that box
(:mod:`optcover.robot.verifier`, :mod:`optcover.mission.clearance`,
:mod:`optcover.reach.tolerant`)."""

from __future__ import annotations

import numpy as np

__all__ = ["parking_tolerance", "tolerance_corners"]


def tolerance_corners(base_xy, yaw, tolerance_xy: float, tolerance_yaw_deg: float) -> np.ndarray:
    """The base poses a parking tolerance is verified at: the centre, then the 8 corners.

    Parameters
    ----------
    base_xy : (2,) float, metres
    yaw : float, radians
    tolerance_xy : float, metres
        Offset along world x and along world y.
    tolerance_yaw_deg : float, degrees

    Returns
    -------
    (9, 3) float
        ``x, y, yaw`` rows: the centre, then ``(x +- t, y +- t, yaw +- a)`` in the order
        ``(-,-,-), (-,-,+), (-,+,-), ..., (+,+,+)``. Only the centre when both are 0.
    """
    import itertools
    import math

    x, y = (float(v) for v in base_xy)
    t, a = float(tolerance_xy), math.radians(float(tolerance_yaw_deg))
    rows = [(x, y, float(yaw))]
    if t > 0 or a > 0:
        for sx, sy, sa in itertools.product((-1.0, 1.0), repeat=3):
            rows.append((x + sx * t, y + sy * t, float(yaw) + sa * a))
    return np.array(rows, dtype=float)


def parking_tolerance(options) -> tuple[float, float]:
    """The parking tolerance ``(xy_m, yaw_deg)`` every pair is verified to under planner options
    (``PlannerOptions``): the mission's when the mission is built, none otherwise."""
    mission = options.mission
    if not mission.enabled:
        return (0.0, 0.0)
    return (float(mission.base_tolerance_xy_m), float(mission.base_tolerance_yaw_deg))
