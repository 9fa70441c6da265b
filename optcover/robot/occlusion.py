"""Whether the robot's own links hide a view's points from its camera.

The visibility matrix is cast against the structure alone: it cannot know where the arm will be.
At the configuration that serves a view, a link of the arm (the upper arm folded in front of the
camera, say) may stand between the camera and the points the view claims; measured on the bundled
tank's plan in simulation, 16 of 698 claimed points were in no image for that reason. The sight
lines from the camera to the points are tested against the robot's collision shapes: bounding
spheres first (vectorised point-segment distances), then python-fcl for the shapes that may
cross, each sight line as a thin cylinder. The shapes rigid with the camera (its link and every
shape of its joint: the housing, the bracket, a tool around it) do not count: no configuration
moves them out of the way, they are in every image alike, and ``optcover robot check`` warns
when the optical axis runs into one at home (shapes of the camera's joint beyond
:data:`OWN_RADIUS` of it; measured: tiago_dual's hand_right_safety_box around its tool frame). A
sight line starts :data:`START` ahead of the camera and stops :data:`END` short of its point.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "END", "OWN_RADIUS", "START", "SightCheck", "hidden_points", "sight_failure", "sight_line",
]  # fmt: skip

#: Sight lines start this far ahead of the camera (m): the lens housing is not in the way.
START = 0.03
#: ... and stop this far short of their points (m).
END = 0.02
#: Shapes of the camera's joint this close to the camera (m) are its housing (the robot check's
#: optical-axis test does not warn of them).
OWN_RADIUS = 0.05
#: Radius of a sight line (m).
LINE_RADIUS = 0.002


def hidden_points(model, q, base_xy, yaw, targets) -> tuple[np.ndarray, tuple[str, ...]]:
    """Which of ``targets`` the robot's own links hide from its camera at ``q``.

    Parameters
    ----------
    model : RobotModel
    q : (nq,) float
        The configuration (Pinocchio's reduced model).
    base_xy : (2,) float, metres
    yaw : float, radians
    targets : (k, 3) float, metres, world
        The points the view claims.

    Returns
    -------
    hidden : (k,) bool
    links : tuple of str
        The links in the way (sorted).
    """
    import fcl

    from .collision import shape_transforms
    from .frames import base_transform
    from .kinematics import camera_pose

    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    hidden = np.zeros(len(targets), dtype=bool)
    if len(targets) == 0:
        return hidden, ()
    camera, _ = camera_pose(model, q, base_xy, yaw)
    rays = targets - camera
    length = np.linalg.norm(rays, axis=1)
    usable = length > START + END
    unit = rays / np.maximum(length, 1e-12)[:, None]
    a = camera + START * unit  # (k, 3) sight line ends
    b = targets - END * unit
    transforms = shape_transforms(model, q, base_transform(base_xy, yaw))
    cam_joint = int(model.model.frames[model.camera_frame_id].parentJoint)
    own = model.spec.camera_frame
    objs = model.fcl_objects(0.0)
    request = fcl.CollisionRequest()
    links = set()
    for s, T, obj, radius in zip(model.shapes, transforms, objs, model._radii, strict=True):
        centre = T[:3, 3]
        if s.link == own or s.joint == cam_joint:  # rigid with the camera
            continue
        # the distance of the shape's bounding sphere centre to each sight line
        d = b - a
        t = np.clip(np.einsum("ij,ij->i", centre - a, d) / np.einsum("ij,ij->i", d, d), 0, 1)
        near = usable & ~hidden & (np.linalg.norm(a + t[:, None] * d - centre, axis=1) <= radius)
        if not near.any():
            continue
        obj.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        for i in np.flatnonzero(near):
            line = sight_line(a[i], b[i])
            if fcl.collide(line, obj, request, fcl.CollisionResult()) > 0:
                hidden[i] = True
                links.add(s.link)
    return hidden, tuple(sorted(links))


def sight_line(a: np.ndarray, b: np.ndarray, radius: float = LINE_RADIUS):
    """A thin fcl cylinder from ``a`` to ``b`` ((3,) float, metres): a line of sight as a shape."""
    import fcl

    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return fcl.CollisionObject(fcl.Cylinder(radius, length), fcl.Transform(R, (a + b) / 2))


def sight_failure(model, q, base_xy, yaw, targets):
    """The :attr:`~optcover.plan.reasons.PairFailure.SELF_OCCLUSION` failure of a configuration
    ``q`` that hides some of ``targets`` (:func:`hidden_points`, same arguments), or None."""
    from ..plan.reasons import PairFailure, Reason

    hidden, links = hidden_points(model, q, base_xy, yaw, targets)
    if not hidden.any():
        return None
    return Reason(
        PairFailure.SELF_OCCLUSION,
        f"{', '.join(links)} in the way of {int(hidden.sum())} of its {len(hidden)} points",
        links=tuple((link, "view") for link in links),
    )


class SightCheck:
    """The points each view claims, for the screen of the robot's own links in the camera's way.

    A pair whose configuration hides one of the view's points (the points its row of the
    visibility matrix claims) fails with
    :attr:`~optcover.plan.reasons.PairFailure.SELF_OCCLUSION` (:func:`sight_failure`; the
    verifier tests it, :meth:`optcover.robot.verifier.Verifier.check` given the view's
    :meth:`targets`): the lazy verification then serves the view from another base, as for any
    failed check.

    The screen runs after IK, on the answer IK found, rather than inside IK's acceptance test:
    measured on the bundled tank's default plan, IK that looked on for an answer hiding nothing
    found configurations the mission could less often reach from the drive pose (5 pairs without
    a motion, 3 re-solves, objective 500) than this screen (1, 1, objective 472).

    Parameters
    ----------
    model : RobotModel
    points : (n, 3) float, metres
        The inspection points.
    matrix : scipy.sparse matrix of bool, (views, n)
        What each view claims to see.
    """

    def __init__(self, model, points, matrix):
        self.model = model
        self.points = np.asarray(points, dtype=float).reshape(-1, 3)
        self.matrix = matrix.tocsr()

    def targets(self, view: int) -> np.ndarray:
        """The points view ``view`` claims, ``(k, 3)``."""
        row = self.matrix.indices[self.matrix.indptr[view] : self.matrix.indptr[view + 1]]
        return self.points[row]
