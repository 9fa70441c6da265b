"""The robot playing the plan's mission in ``scene.html``: its collision shapes, posed by forward
kinematics at evenly spaced times of the mission.

:func:`robot_frames` samples the mission (:func:`optcover.mission.playback.mission_playback`) at
:data:`FRAME_RATE` frames a second, at most :data:`MAX_FRAMES` frames (a longer mission gets a
lower rate), and at each frame poses the robot with Pinocchio (:class:`optcover.robot.RobotModel`).
The robot is drawn with the collision shapes of its URDF (:attr:`RobotModel.shapes`: boxes,
cylinders, spheres; a mesh as its convex hull of at most :data:`MAX_HULL_FACES` faces), grouped
into *bodies*, one per joint of the model they move with (body 0: the base and what is fixed to
it). A frame holds each body's world pose (position, quaternion ``x, y, z, w``; float32); a shape
stands at a fixed pose in its body. :func:`plan_robot` loads the plan's robot the way
``--config plan.json`` does (the files ``robot.files`` names, found and checked by
:func:`optcover.robot.refs.resolve_robot_files`, then :func:`optcover.robot.load_robot_spec` and
:meth:`RobotModel.from_spec`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OptcoverError, RobotError
from ..mission.playback import mission_playback, sample_times
from ..plan.packed import pack
from ..plan.record import plan_view

log = logging.getLogger(__name__)

__all__ = ["FRAME_RATE", "MAX_FRAMES", "MAX_HULL_FACES", "RobotFrames", "plan_robot",
           "robot_frames", "robot_frames_or_none"]  # fmt: skip

FRAME_RATE = 15.0
"""Frames per second of mission time the scene stores (fewer for a mission past
``MAX_FRAMES / FRAME_RATE`` seconds)."""

MAX_FRAMES = 4000
"""Most frames the scene stores (4000 frames of the bundled robot's 7 bodies: about 1 MB of
base64 in ``scene.html``)."""

MAX_HULL_FACES = 400
"""Most faces of the convex hull a collision mesh is drawn as."""


@dataclass(frozen=True)
class RobotFrames:
    """The robot at each frame of the mission.

    Attributes
    ----------
    times : (n,) float, seconds
        Evenly spaced from 0 to the mission's duration.
    bodies : tuple of tuple of dict
        Per body, its shapes: ``kind`` (``box``, ``cylinder`` (axis z), ``sphere``, ``mesh``),
        ``size`` (box: edges; cylinder: radius, length; sphere: radius), ``origin`` (the shape's
        pose in its body, 16 numbers of the 4x4 matrix in column-major order, as three.js's
        ``Matrix4.fromArray`` reads it), ``link`` and for a mesh ``vertices`` (packed ``<f4``
        (v, 3)) and ``faces`` (packed ``<u4`` (f, 3)).
    body_joints : tuple of int
        The joint of :attr:`RobotModel.model` each body moves with (0: the base).
    poses : (n, n_bodies, 7) float32
        World pose of each body at each frame: position (m), quaternion (x, y, z, w).
    base : (n, 3) float
        ``x, y`` (m), ``yaw`` (rad) of the base at each frame.
    values : (n, nv) float
        The arm's joint values at each frame (the mission's ``joint_names`` order).
    stops : tuple of StopSpan
    joint_names : tuple of str
    """

    times: np.ndarray
    bodies: tuple
    body_joints: tuple
    poses: np.ndarray
    base: np.ndarray
    values: np.ndarray
    stops: tuple
    joint_names: tuple

    @property
    def dt(self) -> float:
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else 0.0

    def to_json(self) -> dict:
        """What ``scene.html``'s player reads: ``dt``, ``frames``, ``duration``, ``bodies``,
        ``poses`` (packed ``<f4``), ``stops`` (``base``, ``start``, ``arrive``, ``arm_start``,
        ``end``, ``views``, ``captures``, ``dwell``) and ``joint_names``."""
        return {
            "dt": self.dt,
            "frames": len(self.times),
            "duration": float(self.times[-1]),
            "bodies": [list(b) for b in self.bodies],
            "poses": pack(self.poses, "<f4"),
            "stops": [
                {
                    "base": s.base,
                    "start": s.start,
                    "arrive": s.arrive,
                    "arm_start": s.arm_start,
                    "end": s.end,
                    "views": list(s.views),
                    "captures": list(s.captures),
                    "dwell": s.dwell,
                }
                for s in self.stops
            ],
            "joint_names": list(self.joint_names),
        }


def plan_robot(plan, plan_dir=None):
    """The plan's robot as a :class:`~optcover.robot.RobotModel`.

    Parameters
    ----------
    plan : Plan or dict
    plan_dir : str or Path, optional
        The plan's folder: relative robot paths are looked up there first.

    Raises
    ------
    RobotError
        The plan names no robot config, or its files are missing or changed since it was made.
    OptcoverError
        The robot cannot be loaded (:meth:`~optcover.robot.RobotModel.from_spec`).
    """
    from ..robot import RobotModel, load_robot_spec
    from ..robot.refs import resolve_robot_files

    robot = plan_view(plan).get("robot") or {}
    files = resolve_robot_files(robot, None if plan_dir is None else Path(plan_dir))
    for role in ("spec", "urdf"):
        if role in files.problems:
            raise RobotError(files.problems[role])
    spec = files.paths.get("spec")
    if spec is None:
        raise RobotError("the plan names no robot config (robot.spec, robot.files.spec)")
    return RobotModel.from_spec(load_robot_spec(spec), check_home=False)


def _pose7(T: np.ndarray) -> np.ndarray:
    """Position and quaternion ``x, y, z, w`` (..., 7) of transforms (..., 4, 4)."""
    from scipy.spatial.transform import Rotation

    R = T[..., :3, :3].reshape(-1, 3, 3)
    quat = Rotation.from_matrix(R).as_quat().reshape(*T.shape[:-2], 4)
    return np.concatenate([T[..., :3, 3], quat], axis=-1)


def _se3(M) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = M.rotation
    T[:3, 3] = M.translation
    return T


def _shape_json(shape, origin: np.ndarray) -> dict:
    out = {
        "link": shape.link,
        "kind": shape.kind,
        "size": [float(v) for v in shape.size],
        "origin": [round(float(v), 7) for v in origin.T.reshape(-1)],  # column-major
    }
    if shape.kind == "mesh":
        import trimesh

        vertices = np.asarray(shape.vertices, dtype=float)
        hull = trimesh.Trimesh(vertices, np.asarray(shape.faces), process=False).convex_hull
        step = 2
        while len(hull.faces) > MAX_HULL_FACES and len(hull.vertices) > 8:
            hull = trimesh.Trimesh(hull.vertices[::step]).convex_hull
            step += 1
        out["vertices"] = pack(hull.vertices, "<f4")
        out["faces"] = pack(hull.faces, "<u4")
    return out


def robot_frames(plan, model, rate: float = FRAME_RATE, max_frames: int = MAX_FRAMES):
    """The robot posed at evenly spaced times of the plan's mission (see the module docstring).

    Parameters
    ----------
    plan : Plan or dict
    model : optcover.robot.RobotModel
        The plan's robot (:func:`plan_robot`).
    rate : float
        Frames per second of mission time (fewer when the mission is longer than
        ``max_frames / rate`` seconds).
    max_frames : int

    Returns
    -------
    RobotFrames or None
        None when the plan holds no mission.

    Raises
    ------
    PlanFormatError
        A malformed mission.
    RobotError
        The mission's joints are not the model's arm joints.
    """
    import pinocchio as pin

    from ..robot.frames import base_transform

    playback = mission_playback(plan)
    if playback is None:
        return None
    names = tuple(model.joint_names)
    if sorted(playback.joint_names) != sorted(names):
        raise RobotError(
            f"the mission's joints {list(playback.joint_names)} are not the robot's arm joints "
            f"{list(names)}"
        )
    column = [playback.joint_names.index(n) for n in names]
    times = sample_times(playback.duration, rate, max_frames)
    base, values = playback.at(times)
    shapes = model.shapes
    joints = sorted({0, *(int(s.joint) for s in shapes)})
    index = {j: k for k, j in enumerate(joints)}
    pm, data = model.model, model.data
    world = np.empty((len(times), len(joints), 4, 4))
    for i in range(len(times)):
        pin.forwardKinematics(pm, data, model.configuration(values[i, column]))
        world[i] = [_se3(data.oMi[j]) for j in joints]
    T_base = np.stack([base_transform(b[:2], b[2]) for b in base])[:, None]
    poses = _pose7(T_base @ world).astype(np.float32)
    # each shape's pose in its body: fixed (the drive pose's kinematics are as good as any)
    pin.framesForwardKinematics(pm, data, model.configuration(values[0, column]))
    bodies = [[] for _ in joints]
    for s in shapes:
        offset = np.linalg.inv(_se3(data.oMi[s.joint])) @ _se3(data.oMf[s.frame_id]) @ s.origin
        bodies[index[int(s.joint)]].append(_shape_json(s, offset))
    return RobotFrames(
        times=times,
        bodies=tuple(tuple(b) for b in bodies),
        body_joints=tuple(joints),
        poses=poses,
        base=base,
        values=values,
        stops=playback.stops,
        joint_names=playback.joint_names,
    )


def robot_frames_or_none(plan, robot=None, plan_dir=None):
    """:func:`robot_frames` of the plan with ``robot`` (None: :func:`plan_robot`), or None when
    the plan holds no mission or its robot or mission cannot be read (a warning is logged: the
    scene is then written without the robot)."""
    view = plan_view(plan)
    section = view.get("mission")
    if not (isinstance(section, dict) and section.get("stops")) and not hasattr(section, "stops"):
        return None
    try:
        model = plan_robot(view, plan_dir) if robot is None else robot
        frames = robot_frames(view, model)
    except OptcoverError as exc:
        log.warning("scene: the robot cannot play the mission (%s); drawn without it", exc)
        return None
    log.info(
        "scene: the robot in %d frames (%.3g s apart) over %.1f s of mission, %d bodies",
        len(frames.times), frames.dt, frames.times[-1], len(frames.bodies),
    )  # fmt: skip
    return frames
