"""Inverse kinematics of the camera: damped least squares in Pinocchio's tangent space.

Steps are taken with ``pinocchio.integrate`` (a continuous joint's cos/sin stay on the unit
circle) and clipped to the joint limits; the null-space pull towards ``q_init`` uses
``pinocchio.difference``. Every answer's errors are recomputed by forward kinematics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config.constraints import validate
from ..config.stages import IKOptions
from ..errors import ConfigError, RobotError
from .checks import as_configuration, as_direction, as_vector, check_model
from .frames import base_transform
from .kinematics import camera_in_base
from .model import RobotModel


def _validate_ik_options(options: IKOptions) -> None:
    if not isinstance(options, IKOptions):
        raise ConfigError(f"options must be IKOptions, got {type(options).__name__}")
    validate(options, prefix="IKOptions.")


@dataclass(frozen=True, eq=False)
class IKResult:
    """Answer of :func:`solve_ik`; the errors are those of FK of ``q``, not the solver's.

    Attributes
    ----------
    ok : bool
        Errors within the tolerances and ``q`` within the joint limits.
    q : ndarray, shape (nq,)
        The best configuration found (read-only).
    position_error_m : float, metres
        Distance from the camera to the target position.
    angle_error_deg : float, degrees
        Angle between the optical axis and the target direction.
    iterations : int
        Iterations over all seeds.
    restarts_used : int
        Seeds tried after the first.
    rejected : int
        Converged answers that ``accept`` turned down.
    """

    ok: bool
    q: np.ndarray
    position_error_m: float
    angle_error_deg: float
    iterations: int
    restarts_used: int
    rejected: int = 0

    def reaches(self, options: IKOptions) -> bool:
        """Whether ``q`` puts the camera within ``options``' position and angle tolerances
        (whatever the joint limits and ``accept`` said)."""
        return (
            self.position_error_m <= options.position_tolerance
            and self.angle_error_deg <= options.angle_tolerance_deg
        )


def _rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise RobotError(
        f"rng must be a numpy.random.Generator or a non-negative int seed, got {rng!r}"
    )


def _dls(model: RobotModel, q0, p_t, d_t, opts: IKOptions, tol_p, tol_a, q_ref):
    """Damped least squares from ``q0`` towards (p_t, d_t) in the base frame.

    Returns (q, iterations, score) with score the normalised error of q (<= 1: converged)."""
    import pinocchio as pin

    m, data, fid = model.model, model.data, model.camera_frame_id
    k, sign = model.axis_index, model.axis_sign
    others = [(k + 1) % 3, (k + 2) % 3]
    lam = opts.damping * np.eye(5)
    nv = model.nv
    bq = np.flatnonzero(model.bounded)  # bounded coordinates of q and their velocity indices
    bv = model.coordinate_velocity[bq]
    lo_b, hi_b = model.lower[bq] + 1e-12, model.upper[bq] - 1e-12
    q = q0.copy()
    best_q, best_score = q.copy(), math.inf
    last_progress, it = 0, 0
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    eye = np.eye(nv)
    for it in range(1, opts.max_iterations + 1):
        pin.computeJointJacobians(m, data, q)
        M = pin.updateFramePlacement(m, data, fid)
        R = M.rotation
        a = sign * R[:, k]
        e_p = p_t - M.translation
        ax, ay, az = a
        cross = np.array(
            [ay * d_t[2] - az * d_t[1], az * d_t[0] - ax * d_t[2], ax * d_t[1] - ay * d_t[0]]
        )
        sn = math.sqrt(float(cross @ cross))
        ang = math.atan2(sn, float(a @ d_t))
        n_p = math.sqrt(float(e_p @ e_p))
        score = max(n_p / tol_p, ang / tol_a)
        if score < best_score:
            if score < 0.99 * best_score:
                last_progress = it
            best_q, best_score = q.copy(), score
        if score <= 1.0 or it - last_progress > 25:
            break
        if sn > 1e-9:
            w = cross * (ang / sn)
        elif ang > 1.0:  # pointing backwards: turn about any axis normal to a
            w = math.pi * R[:, others[0]]
        else:
            w = np.zeros(3)
        J = pin.getFrameJacobian(m, data, fid, world)
        B = R[:, others]  # (3, 2): unit vectors normal to the optical axis
        Jt = np.empty((5, nv))
        Jt[:3] = J[:3]
        Jt[3:] = B.T @ J[3:]
        e = np.empty(5)
        e[:3] = e_p
        e[3:] = B.T @ w
        # limit the step so that the linearisation stays meaningful far from the target
        if n_p > 0.2:
            e[:3] *= 0.2 / n_p
        n_w = math.sqrt(float(e[3:] @ e[3:]))
        if n_w > 0.8:
            e[3:] *= 0.8 / n_w
        A = Jt @ Jt.T + lam
        dq = Jt.T @ np.linalg.solve(A, e)
        # joints at a limit that the step pushes further out: solve again without them
        qb, vb = q[bq], dq[bv]
        blocked = ((qb <= lo_b) & (vb < 0)) | ((qb >= hi_b) & (vb > 0))
        if blocked.any():
            Jt[:, bv[blocked]] = 0.0
            A = Jt @ Jt.T + lam
            dq = Jt.T @ np.linalg.solve(A, e)
        if q_ref is not None and opts.null_space_gain > 0:
            pinv = Jt.T @ np.linalg.inv(A)
            pull = opts.null_space_gain * pin.difference(m, q, q_ref)
            dq += (eye - pinv @ Jt) @ pull
        q = model.clip(pin.integrate(m, q, opts.step * dq))
    return best_q, it, best_score


def _wrap_towards(model: RobotModel, q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Shift revolute joints by multiples of 2 pi (FK unchanged) towards ``ref``, within limits."""
    q = q.copy()
    two_pi = 2 * math.pi
    for j in np.flatnonzero(model.revolute & (model.upper - model.lower >= two_pi)):
        best = q[j]
        for n in range(-2, 3):
            v = q[j] + n * two_pi
            if model.lower[j] <= v <= model.upper[j] and abs(v - ref[j]) < abs(best - ref[j]):
                best = v
        q[j] = best
    return q


def _pan_towards(model: RobotModel, q: np.ndarray, target: np.ndarray) -> np.ndarray | None:
    """``q`` with its pan joint turned so that the camera's azimuth about the joint's axis
    matches the target's (a good seed), or None if there is no pan joint.

    The pan joint is the first revolute (or continuous) joint on the camera's chain from the
    root (prismatic joints before it, a torso lift, are skipped), if its axis is vertical.
    """
    import pinocchio as pin

    m, data = model.model, model.data
    chain = []
    j = int(m.frames[model.camera_frame_id].parentJoint)
    while j != 0:
        chain.append(j)
        j = int(m.parents[j])
    pan = next((j for j in reversed(chain) if not model.prismatic[m.joints[j].idx_q]), None)
    if pan is None:
        return None
    joint = m.joints[pan]
    pin.computeJointJacobians(m, data, q)
    axis = np.array(pin.getJointJacobian(m, data, pan, pin.ReferenceFrame.WORLD)[3:, joint.idx_v])
    if abs(abs(axis[2]) - 1.0) > 1e-9:  # not a vertical axis
        return None
    pin.updateFramePlacements(m, data)
    centre = np.array(data.oMi[pan].translation)  # on the axis
    cam = np.array(data.oMf[model.camera_frame_id].translation) - centre
    rel = target - centre
    if np.hypot(*cam[:2]) < 1e-6 or np.hypot(*rel[:2]) < 1e-6:
        return None
    turn = (math.atan2(rel[1], rel[0]) - math.atan2(cam[1], cam[0])) * float(np.sign(axis[2]))
    seed = q.copy()
    iq = joint.idx_q
    if joint.nq == 2:  # continuous: rotate (cos, sin)
        angle = math.atan2(seed[iq + 1], seed[iq]) + turn
        seed[iq : iq + 2] = (math.cos(angle), math.sin(angle))
        return seed
    seed[iq] = math.remainder(seed[iq] + turn, 2 * math.pi)
    return model.clip(seed)


def _seeds(model: RobotModel, ref, p_t, gen: np.random.Generator, restarts: int):
    """The seeds of :func:`solve_ik`, each made only when it is tried: ``ref`` (if given), the
    home pose turned towards the target ``p_t`` (base frame; a tracking solve seeded near its
    answer rarely gets there), then ``restarts`` random configurations from ``gen``."""
    if ref is not None:
        yield ref
    aimed = _pan_towards(model, model.home, p_t)
    yield model.home if aimed is None else aimed
    for _ in range(restarts):
        yield model.random_configuration(gen)


def solve_ik(
    model: RobotModel,
    base_xy,
    yaw,
    target_position,
    target_direction,
    rng,
    options: IKOptions = IKOptions(),  # noqa: B008 - frozen, immutable
    q_init=None,
    accept: Callable[[np.ndarray], bool] | None = None,
) -> IKResult:
    """Arm configuration that puts the camera at a position looking along a direction.

    A 5-D task: the camera frame's origin at ``target_position`` and its optical axis along
    ``target_direction``; the roll about the optical axis is free. Damped least squares on the
    frame Jacobian, clipped to the joint limits after every step, from several seeds: ``q_init``
    (if given), the home pose turned towards the target, then ``options.restarts`` random
    configurations from ``rng``; the first seed that converges wins, else the best one is
    returned. Its errors are recomputed by forward kinematics.

    Parameters
    ----------
    model : RobotModel
    base_xy : array_like, shape (2,), metres
    yaw : float, radians
        Pose of the base (see the module's base pose convention).
    target_position : array_like, shape (3,), metres
        Camera position in the world.
    target_direction : array_like, shape (3,)
        Viewing direction in the world (normalised here; must be non-zero).
    rng : numpy.random.Generator or int
        Source of the random restarts.
    options : IKOptions
    q_init : array_like, shape (nq,), optional
        Configuration to stay close to (for smooth motion between consecutive viewpoints): the
        first seed, and the target of a null-space pull; revolute joints are also shifted by
        multiples of 2 pi towards it.
    accept : callable, optional
        ``accept(q) -> bool`` for a converged ``q`` (e.g. "not in collision"): a rejected answer
        does not count and the next seed is tried.

    Returns
    -------
    IKResult
        ``ok`` is False (not an exception) when no seed reaches the target (or none is
        accepted).
    """
    check_model(model)
    _validate_ik_options(options)
    T = base_transform(base_xy, yaw)
    p_w = as_vector("target_position", target_position, 3)
    d_w = as_direction("target_direction", target_direction)
    gen = _rng(rng)
    ref = None if q_init is None else as_configuration(model, q_init, "q_init")
    Rt = T[:3, :3].T
    p_t = Rt @ (p_w - T[:3, 3])
    d_t = Rt @ d_w
    tol_p = options.position_tolerance
    tol_a = math.radians(options.angle_tolerance_deg)
    # converge well inside the tolerances so that the FK check below cannot fail on rounding
    tol_p_in, tol_a_in = 0.1 * tol_p, 0.1 * tol_a

    wrap_ref = model.home if ref is None else ref
    best = None  # (q, score, accepted)
    iterations = rejected = tried = 0
    for seed in _seeds(model, ref, p_t, gen, options.restarts):
        tried += 1
        q, its, score = _dls(model, seed, p_t, d_t, options, tol_p_in, tol_a_in, ref)
        iterations += its
        q = _wrap_towards(model, q, wrap_ref)
        good = score <= 1.0
        if good and accept is not None and not accept(q.copy()):
            rejected += 1
            good = False
            score = max(score, 1.0 + 1e-9)  # a rejected answer ranks after any accepted one
        if best is None or score < best[1]:
            best = (q, score, good)
        if good:
            break
    q, _, accepted = best
    p, d = camera_in_base(model, q)
    pos_err = float(np.linalg.norm(p - p_t))
    ang_err = math.degrees(math.atan2(float(np.linalg.norm(np.cross(d, d_t))), float(d @ d_t)))
    b = model.bounded
    within = bool(np.all(q[b] >= model.lower[b]) and np.all(q[b] <= model.upper[b]))
    ok = within and pos_err <= tol_p and ang_err <= options.angle_tolerance_deg
    if accept is not None:
        ok = ok and accepted
    q.setflags(write=False)
    return IKResult(
        ok=ok,
        q=q,
        position_error_m=pos_err,
        angle_error_deg=ang_err,
        iterations=iterations,
        restarts_used=tried - 1,
        rejected=rejected,
    )
