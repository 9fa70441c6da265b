"""Synthetic trajectories for the tests that read a mission (the ROS 2 export, the scene's player):
the record's dataclasses filled with known motions, not the mission builder's output."""

import numpy as np

from optcover.mission.record import Trajectory


def smooth(qa, qb, duration: float, m: int) -> Trajectory:
    """A rest-to-rest motion of ``m`` samples over ``duration`` seconds: q = qa + h(s) (qb - qa),
    h the cubic smoothstep (zero velocity at both ends)."""
    s = np.linspace(0.0, 1.0, m)
    d = np.asarray(qb) - np.asarray(qa)
    h, hd, hdd = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / duration, (6 - 12 * s) / duration**2
    return Trajectory(
        t=s * duration, q=qa + h[:, None] * d, qd=hd[:, None] * d, qdd=hdd[:, None] * d
    )
