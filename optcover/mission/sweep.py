"""How far the robot moves: the sweep bound behind the dense collision check of a straight
joint-space segment (:func:`sweep_radii`, :func:`segment_samples`), and the joint-value limits
(:func:`joint_bounds`). Used by :mod:`optcover.mission.motion` (and re-exported there).

Joint values are one per arm joint, ``(nv,)``, by velocity index (radians or metres).
"""

from __future__ import annotations

import math

import numpy as np

from ..robot.model import RobotModel

__all__ = ["joint_bounds", "segment_samples", "shape_sweep_radii", "sweep_radii"]


def sweep_radii(model: RobotModel) -> np.ndarray:
    """Per arm joint, how fast any point of the robot's collision shapes can move per unit of that
    joint's motion, at most, over all configurations.

    For a revolute or continuous joint ``j`` (unit axis through its origin ``o_j``), a point ``p``
    that it moves has velocity ``w x (p - o_j)`` per unit joint rate, of norm at most
    ``|p - o_j|``. A point of shape ``s`` on the link of joint ``k`` (``j`` an ancestor of ``k``
    or ``k`` itself) lies at ``p = o_k + R_k (c_s + u)`` with ``c_s`` the shape's origin in joint
    ``k``'s frame and ``|u| <= bounding_radius(s)``; and ``o_k - o_j`` is the sum, along the chain
    from ``j`` down to ``k``, of each joint ``i``'s fixed placement offset in its parent's frame
    (rotated), plus its own travel if ``i`` is prismatic. The triangle inequality then gives, for
    every configuration::

        |p - o_j| <= sum_{i in chain(j, k], i != j} (|t_i| + travel_i) + |c_s| + bounding_radius(s)

    and ``r_j`` is the largest of these over the shapes that ``j`` moves (0 if none). A prismatic
    joint translates every point it moves at its own rate: ``r_j = 1``. Links fixed to the base do
    not move.

    Moving all joints along a straight joint-space segment ``dq``, a point's velocity is the sum
    of the joints' contributions, so its path is at most ``sum_j r_j |dq_j|`` long; checking the
    segment at ``n = ceil(sum_j r_j |dq_j| / resolution) + 1`` evenly spaced configurations
    (:func:`segment_samples`) leaves no point moving more than ``resolution`` between two checks.
    The bound is conservative (it takes every link at full stretch); its tightness is measured by
    ``experiments/motion_sweep.py``.

    Parameters
    ----------
    model : RobotModel

    Returns
    -------
    (nv,) float
        Metres per radian (revolute, continuous) or 1 (prismatic), indexed by velocity index.
    """
    radii = shape_sweep_radii(model).max(axis=1, initial=0.0)
    pm = model.model
    for i in range(1, int(pm.njoints)):  # a prismatic joint moves what it carries at its rate
        joint = pm.joints[i]
        if joint.nq == 1 and model.prismatic[joint.idx_q]:
            radii[joint.idx_v] = 1.0
    return radii


def shape_sweep_radii(model: RobotModel) -> np.ndarray:
    """:func:`sweep_radii` per collision shape: ``R[j, s]`` bounds, over all configurations, how
    fast any point of shape ``s`` (:attr:`RobotModel.shapes`) moves per unit of joint ``j``'s
    motion (0 if ``j`` does not move it; 1 for a prismatic joint that does).

    Moving the joints along a straight joint-space segment ``dq``, no point of shape ``s`` moves
    more than ``sum_j R[j, s] |dq_j|``.

    Returns
    -------
    (nv, len(model.shapes)) float
        Metres per radian (revolute, continuous) or 1 (prismatic).
    """
    pm = model.model
    njoints = int(pm.njoints)
    parents = [int(p) for p in pm.parents]
    prismatic = np.zeros(njoints, dtype=bool)
    travel = np.zeros(njoints)
    step = np.zeros(njoints)  # bound on |o_i - o_parent(i)|
    for i in range(1, njoints):
        joint = pm.joints[i]
        step[i] = float(np.linalg.norm(pm.jointPlacements[i].translation))
        if joint.nq == 1 and model.prismatic[joint.idx_q]:
            prismatic[i] = True
            travel[i] = max(abs(model.lower[joint.idx_q]), abs(model.upper[joint.idx_q]))
    out = np.zeros((model.nv, len(model.shapes)))
    for n, s in enumerate(model.shapes):
        k = int(s.joint)
        if k == 0:
            continue
        frame = pm.frames[s.frame_id].placement
        centre = frame.rotation @ s.origin[:3, 3] + frame.translation
        along = float(np.linalg.norm(centre)) + s.bounding_radius
        i = k
        while i != 0:  # i runs from k up the chain; ``along`` bounds |p - o_i|
            out[pm.joints[i].idx_v, n] = 1.0 if prismatic[i] else along
            along += step[i] + travel[i]
            i = parents[i]
    return out


def segment_samples(qa, qb, radii, resolution_m: float) -> np.ndarray:
    """The configurations at which the segment ``qa -> qb`` is checked.

    ``n = ceil(sum_j radii_j |qb_j - qa_j| / resolution_m) + 1`` evenly spaced configurations,
    ``qa`` and ``qb`` included (exactly); one (``qa``) when ``qa == qb``.

    Parameters
    ----------
    qa, qb : (nv,) float
    radii : (nv,) float
        :func:`sweep_radii` of the robot.
    resolution_m : float, metres

    Returns
    -------
    (n, nv) float
    """
    qa = np.asarray(qa, dtype=float)
    qb = np.asarray(qb, dtype=float)
    sweep = float(np.sum(np.asarray(radii, dtype=float) * np.abs(qb - qa)))
    if sweep == 0.0:
        return qa[None, :].copy()
    n = math.ceil(sweep / resolution_m) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    samples = qa + t * (qb - qa)
    samples[0], samples[-1] = qa, qb
    return samples


def joint_bounds(model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limits of the joint values, by velocity index.

    Returns
    -------
    lower, upper : (nv,) float
        The URDF limits of bounded joints; -inf, inf for continuous joints.
    continuous : (nv,) bool
    """
    lower = np.full(model.nv, -np.inf)
    upper = np.full(model.nv, np.inf)
    continuous = np.zeros(model.nv, dtype=bool)
    for j in range(1, model.model.njoints):
        joint = model.model.joints[j]
        if joint.nq == 2:
            continuous[joint.idx_v] = True
        else:
            lower[joint.idx_v] = model.lower[joint.idx_q]
            upper[joint.idx_v] = model.upper[joint.idx_q]
    return lower, upper, continuous
