"""Frames of the robot in the world: the base pose convention (the root frame on the floor)."""

from __future__ import annotations

import math

import numpy as np

from .checks import as_scalar, as_vector

__all__ = ["base_transform", "rotz"]


def rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def base_transform(base_xy, yaw) -> np.ndarray:
    """Pose of the robot's root frame in the world.

    Parameters
    ----------
    base_xy : array_like, shape (2,), metres
        Position of the base centre on the floor.
    yaw : float, radians
        Heading of the base (counter-clockwise about z; 0: x forward along world x).

    Returns
    -------
    ndarray, shape (4, 4)
        Homogeneous transform base -> world: the root frame at ``(x, y, 0)`` turned by ``yaw``.
    """
    xy = as_vector("base_xy", base_xy, 2)
    yaw = as_scalar("yaw", yaw)
    T = np.eye(4)
    T[:3, :3] = rotz(yaw)
    T[:2, 3] = xy
    return T


def pose_key(xy, yaw) -> tuple:
    """A base pose ``xy (2,)`` (m), ``yaw`` (rad) as a dictionary key (rounded to 1e-9: the
    same pose computed two ways is one key)."""
    return (*np.round(np.asarray(xy, dtype=float), 9), round(float(yaw), 9))
