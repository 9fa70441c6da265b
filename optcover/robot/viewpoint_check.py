"""The robot's answer for one viewpoint from one base (:class:`ViewpointCheck`), as
:class:`optcover.robot.verifier.Verifier` gives it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..plan.reasons import Reason

__all__ = ["ViewpointCheck"]


@dataclass(frozen=True)
class ViewpointCheck:
    """The robot's answer for one viewpoint from one base.

    Attributes
    ----------
    ok : bool
        IK within 1 mm and 1 degree, within joint limits, and collision-free.
    q : (nq,) float
        The configuration of the robot model (``RobotModel.model``: arm joints only).
    position_error_m, angle_error_deg : float
        Forward-kinematics errors of ``q`` (inf when the check failed before IK: ``q`` is then
        the drive pose, :attr:`~optcover.plan.reasons.PairFailure.DRIVE_POSE`).
    collision_free : bool
    failure : optcover.reasons.Reason or None
        Why it failed (None when ok): a :class:`~optcover.reasons.PairFailure` with details.
    contacts : tuple
        ``(link, what)`` pairs in contact, when it collides.
    q_full : (nq_full,) float or None
        The same configuration for the model ``pinocchio.buildModelFromUrdf(urdf)`` builds from
        the URDF as shipped (locked joints at their values, continuous joints as cos, sin):
        what :meth:`to_json` writes as ``q``. None: ``q`` itself.
    tolerance_q : (8, nq) float or None
        The verified configuration from each corner of the parking tolerance
        (:func:`~optcover.robot.tolerance.tolerance_corners` rows 1..8), when a tolerance was checked and passed.
    """

    ok: bool
    q: np.ndarray
    position_error_m: float
    angle_error_deg: float
    collision_free: bool
    failure: Reason | None = None
    contacts: tuple = field(default_factory=tuple)
    q_full: np.ndarray | None = None
    tolerance_q: np.ndarray | None = None

    @property
    def reason(self) -> str:
        """Why it failed, in words ("" when ok)."""
        return "" if self.failure is None else str(self.failure)

    def to_json(self) -> dict:
        q = self.q if self.q_full is None else self.q_full
        return {
            "ok": bool(self.ok),
            "q": [float(x) for x in q],
            "position_error_m": float(self.position_error_m),
            "angle_error_deg": float(self.angle_error_deg),
            "collision_free": bool(self.collision_free),
            **({"reason": self.reason} if self.reason else {}),
        }
