"""IK at the corners of the parking tolerance, on the branch of the centre's answer.

A (view, base) pair holds under a parking tolerance (:mod:`optcover.robot.tolerance`) only if
IK reaches the view, collision-free, from each of the tolerance's 8 corners as well as from its
centre; :class:`CornerIK` finds those answers for the verifier
(:class:`~optcover.robot.verifier.Verifier`, whose IK at the centre accepts only an answer whose
branch holds at every corner).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..config.stages import IKOptions
from ..plan.reasons import PairFailure, Reason, contact_pairs, contact_words

__all__ = ["CORNER_STEPS", "CornerIK"]

#: How a view's answer is followed from the centre of the parking tolerance to a corner: IK
#: solves seeded with the previous answer, straight to the corner (1), else in 4 steps.
CORNER_STEPS = (1, 4)


@dataclass(frozen=True)
class CornerIK:
    """IK and collision from the corners of a parking tolerance (see the module docstring).

    Parameters
    ----------
    robot : module
        :mod:`optcover.robot` (``solve_ik``, ``in_collision``).
    model : RobotModel
    margin : float, metres
        Collision margin.
    seed : int
        Seed of the random restarts (one stream per corner).
    ik_options : IKOptions
        The tolerances an answer must meet.
    corner_options : IKOptions
        IK with random restarts at a corner the tracking did not reach.
    """

    robot: object
    model: object
    margin: float
    seed: int
    ik_options: IKOptions
    corner_options: IKOptions

    @property
    def track_options(self) -> IKOptions:
        """IK from the previous answer only (no random restart): the corners' tracking."""
        return replace(self.ik_options, restarts=0)

    def answers(self, structure, q, poses, position, direction):
        """IK and collision against ``structure`` (:class:`~optcover.robot.collision.Structure`)
        from each corner of the parking tolerance (``poses``, centre first, as
        :func:`~optcover.robot.tolerance.tolerance_corners` gives them), for the centre's answer
        ``q`` reaching the camera pose ``position, direction``:
        ``(corner configurations (8, nq), None)`` or ``(None, Reason)`` at the first failure.

        Each corner's answer follows the centre's branch: IK at the corner seeded with the
        centre's answer, and where that does not give a collision-free answer, the base moved
        from the centre to the corner in steps, IK seeded at each with the previous answer
        (:data:`CORNER_STEPS`; a base parked a few centimetres off moves the arm a little, not to
        another branch, which may collide where the centre's does not). Where that fails too, IK
        from the centre's answer with random restarts, the first collision-free answer
        accepted."""
        import math

        robot, margin = self.robot, self.margin
        base_xy, yaw = poses[0, :2], poses[0, 2]
        out = []
        for k, (x, y, a) in enumerate(poses[1:]):
            xy = np.array([x, y])

            def clear(qc, xy=xy, a=a) -> bool:
                return not robot.in_collision(
                    self.model, qc, xy, a, structure, margin=margin
                ).collides

            for steps in CORNER_STEPS:
                tracked = self._track(q, base_xy, yaw, xy, a, position, direction, steps)
                if tracked is not None and clear(tracked):
                    break
            else:
                tracked = None
            if tracked is not None:
                out.append(tracked)
                continue
            rng = np.random.default_rng([self.seed, 7919, k])
            ik = robot.solve_ik(
                self.model, xy, a, position, direction, rng, self.corner_options,
                q_init=q, accept=clear,
            )  # fmt: skip
            reached = ik.reaches(self.ik_options)
            where = (
                f"base off by ({x - base_xy[0]:+.3f}, {y - base_xy[1]:+.3f}) m, "
                f"{math.degrees(a - yaw):+.1f} deg"
            )
            if not reached:
                return None, Reason(PairFailure.TOLERANCE, f"no IK with the {where}")
            report = robot.in_collision(self.model, ik.q, xy, a, structure, margin=margin)
            if report.collides:
                return None, Reason(
                    PairFailure.TOLERANCE,
                    f"collides with the {where}: {contact_words(report.contacts)}",
                    links=contact_pairs(report.contacts),
                )
            if not ik.ok:  # reached and free: outside the joint limits
                return None, Reason(
                    PairFailure.TOLERANCE, f"no IK within the joint limits with the {where}"
                )
            out.append(np.array(ik.q, dtype=float))
        return np.array(out), None

    def _track(self, q, base_xy, yaw, xy, a, position, direction, steps: int):
        """The centre's answer ``q`` followed to the base pose ``(xy, a)`` in ``steps`` IK
        solves (no random seed), or None if a step does not converge within the IK
        tolerances."""
        current = np.asarray(q, dtype=float)
        start = np.asarray(base_xy, dtype=float)
        for step in range(1, steps + 1):
            f = step / steps
            ik = self.robot.solve_ik(
                self.model, start + f * (xy - start), yaw + f * (a - yaw), position, direction,
                0, self.track_options, q_init=current,
            )  # fmt: skip
            if not ik.ok:  # its tolerances are the centre's (track_options)
                return None
            current = np.array(ik.q, dtype=float)
        return current
