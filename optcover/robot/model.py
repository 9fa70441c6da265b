"""The loaded robot (:class:`RobotModel`): Pinocchio's model of the URDF, reduced to the arm joints,
and the collision shapes of its links (read by :mod:`.urdf`).

The URDF is used as shipped: ``locked_joints`` are fixed at their values with
``pinocchio.buildReducedModel``. The reduced model's configuration ``q`` is Pinocchio's: a
continuous joint takes two values (cos, sin), so ``nq`` may exceed ``nv``.
:meth:`RobotModel.full_configuration` maps it to the configuration of
``pinocchio.buildModelFromUrdf(urdf)`` (what ``plan.json`` records).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ..errors import RobotError
from .checks import as_configuration, as_vector
from .spec import AXES, RobotSpec, read_robot_spec
from .urdf import LinkShape, build_model, parse_collisions

logger = logging.getLogger(__name__)

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {
    "JointModelRUBX",
    "JointModelRUBY",
    "JointModelRUBZ",
    "JointModelRevoluteUnboundedUnaligned",
}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}

__all__ = ["LinkShape", "RobotModel"]


# --------------------------------------------------------------------------------------------
# The loaded model


class RobotModel:
    """A robot loaded for kinematics and collision checking.

    Build it with :meth:`from_spec`. It holds a ``pinocchio.Data`` work buffer, so it is not
    thread-safe: use one model per thread.

    Attributes
    ----------
    spec : RobotSpec
    model : pinocchio.Model
        The fixed-base model of the URDF reduced to the arm joints (locked joints fixed at
        their values); its joints are ``spec.arm_joints`` in the URDF's tree order.
    data : pinocchio.Data
    full_model : pinocchio.Model
        ``pinocchio.buildModelFromUrdf(urdf)``, every movable joint free.
    joint_names : tuple of str
        Names of the joints of ``model``, in the order of ``q``.
    nq, nv : int
        Sizes of a configuration and of a velocity (nq > nv with continuous joints).
    lower, upper : ndarray, shape (nq,)
        Joint position limits (radians or metres; meaningless on continuous joints' cos/sin).
    bounded : ndarray of bool, shape (nq,)
        Coordinates that are a joint's angle or length, within ``lower .. upper``.
    revolute, prismatic : ndarray of bool, shape (nq,)
        Bounded coordinates of revolute and of prismatic joints.
    continuous : tuple of (int, int)
        ``(idx_q, idx_v)`` of each continuous joint: ``q[idx_q : idx_q + 2]`` is (cos, sin).
    coordinate_joint : tuple of str
        The joint of each coordinate of ``q``.
    coordinate_velocity : ndarray of int, shape (nq,)
        Index into a velocity (nv,) of each coordinate's joint.
    velocity_limits : ndarray, shape (nv,)
    home : ndarray, shape (nq,)
        The home configuration (first IK seed, collision-free).
    drive_pose : ndarray, shape (nq,)
        The arm's configuration while the base drives (the spec's ``drive_pose``, else ``home``):
        collision-free, every arm link within ``spec.radius`` of the base centre.
    acceleration_limits : ndarray, shape (nv,)
        Acceleration limit of each joint, in ``joint_names`` order (rad/s^2 or m/s^2): the spec's
        ``max_acceleration``, else :data:`optcover.robot.spec.DEFAULT_ACCELERATION` for revolute
        and continuous joints and the velocity limit per second for prismatic ones.
    camera_frame_id : int
    axis_index, axis_sign : int, float
        The optical axis: column of the camera frame's rotation and sign.
    shoulder_frame_id : int or None
    shoulder_position : ndarray, shape (3,), or None
        The reach-sphere centre in the base frame (constant), if the spec names a shoulder.
    shapes : tuple of LinkShape
        Collision primitives of all links.
    self_collision_pairs : tuple of (int, int)
        Index pairs into ``shapes`` checked for self-collision: shapes on different joints that
        are neither parent nor child of each other (links fixed together or at a joint never
        count), without the spec's ignored link pairs (TOML and SRDF).
    """

    def __init__(self, spec: RobotSpec, model, full_model, q_locked, shapes, home, drive_pose=None):
        self.spec = spec
        self.model = model
        self.data = model.createData()
        self.full_model = full_model
        self._q_locked = np.array(q_locked, dtype=float)  # full configuration, locked values
        self._q_locked.setflags(write=False)
        self.joint_names = tuple(model.names[1:])
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(model.velocityLimit, dtype=float)
        layout = _joint_layout(model)
        self.bounded, self.revolute, self.continuous, self.coordinate_joint = layout
        self.coordinate_velocity = np.array(
            [model.joints[model.getJointId(n)].idx_v for n in self.coordinate_joint], dtype=int
        )
        self.prismatic = self.bounded & ~self.revolute
        self.prismatic.setflags(write=False)
        index = []  # where each coordinate of q sits in the full model's configuration
        for j, name in enumerate(self.joint_names, start=1):
            start = full_model.joints[full_model.getJointId(name)].idx_q
            index.extend(range(start, start + model.joints[j].nq))
        self._full_index = np.array(index, dtype=np.int64)
        self.home = np.array(home, dtype=float)
        self.home.setflags(write=False)
        self.drive_pose = np.array(home if drive_pose is None else drive_pose, dtype=float)
        self.drive_pose.setflags(write=False)
        self.acceleration_limits = _acceleration_limits(model, spec, self.velocity_limits)
        self.acceleration_limits.setflags(write=False)
        self.camera_frame_id = _frame_id(model, spec.camera_frame, spec)
        self.axis_index, self.axis_sign = AXES[spec.optical_axis]
        self.shapes = tuple(shapes)
        parents = list(model.parents)
        ignored = spec.ignored_pairs
        pairs = []
        for i, a in enumerate(self.shapes):
            for j in range(i + 1, len(self.shapes)):
                b = self.shapes[j]
                if a.joint == b.joint or parents[a.joint] == b.joint or parents[b.joint] == a.joint:
                    continue
                if tuple(sorted((a.link, b.link))) in ignored:
                    continue
                pairs.append((i, j))
        self.self_collision_pairs = tuple(pairs)
        self._pair_index = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        self._radii = np.array([sh.bounding_radius for sh in self.shapes])
        self._objects: dict = {}  # margin (or "solids") -> python-fcl objects
        self.shoulder_frame_id = None
        self.shoulder_position = None
        if spec.shoulder_frame is not None:
            self.shoulder_frame_id = _frame_id(model, spec.shoulder_frame, spec)
            self.shoulder_position = self._shoulder_position()

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @classmethod
    def from_spec(cls, spec: RobotSpec | None = None, check_home: bool = True) -> RobotModel:
        """Load the robot of ``spec`` (None: the bundled robot).

        ``check_home=False`` skips the home pose's collision check (for tools that search
        configurations, :mod:`optcover.robot.derive`).

        Raises
        ------
        RobotError
            Pinocchio cannot build the URDF, a movable joint is neither an arm joint nor
            locked, an arm joint is of an unsupported kind or has no finite limits, a
            frame, package or collision mesh is missing, or the home configuration is
            outside the limits or in collision (with itself or the floor; the message names
            the pair).
        """
        import pinocchio as pin

        if spec is None:
            spec = read_robot_spec()
        if not isinstance(spec, RobotSpec):
            raise RobotError(f"spec must be a RobotSpec, got {type(spec).__name__}")
        where = str(spec.source or spec.urdf)
        full = build_model(spec.urdf)
        names = list(full.names[1:])
        free = [n for n in names if n not in spec.arm_joints and n not in spec.locked]
        if free:
            raise RobotError(
                f"{where}: movable joint(s) of {spec.urdf.name} neither arm joints nor locked: "
                f"{', '.join(free)}; add them to locked_joints = {{name = value}}"
            )
        missing = [n for n in (*spec.arm_joints, *spec.locked) if n not in names]
        if missing:
            raise RobotError(
                f"{where}: joint {missing[0]!r} is not a movable joint of the model of "
                f"{spec.urdf.name}"
            )
        q_locked = pin.neutral(full)
        lock_ids = []
        for name, value in spec.locked_joints:
            jid = full.getJointId(name)
            joint = full.joints[jid]
            if joint.shortname() in _CONTINUOUS:
                q_locked[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
            elif joint.nq == 1:
                q_locked[joint.idx_q] = value
            else:
                raise RobotError(f"{where}: joint {name!r} ({joint.shortname()}) cannot be locked")
            lock_ids.append(jid)
        model = pin.buildReducedModel(full, sorted(lock_ids), q_locked) if lock_ids else full
        if sorted(model.names[1:]) != sorted(spec.arm_joints):
            raise RobotError(
                f"{where}: the reduced model's joints {list(model.names[1:])} are not the "
                f"arm_joints {list(spec.arm_joints)}"
            )
        home = _home(model, spec, where)
        drive = None
        if spec.drive_pose is not None:
            drive = _home(model, spec, where, spec.drive_pose, "drive_pose")
        shapes = []
        for link, kind, size, origin, verts, faces in parse_collisions(
            spec.urdf, spec.package_dirs
        ):
            fid = _frame_id(model, link, spec)
            shapes.append(
                LinkShape(
                    link=link,
                    kind=kind,
                    size=size,
                    origin=origin,
                    frame_id=fid,
                    joint=int(model.frames[fid].parentJoint),
                    vertices=verts,
                    faces=faces,
                )
            )
        robot = cls(spec, model, full, q_locked, shapes, home, drive)
        if check_home:
            robot.check_home(where)
            robot.check_drive_pose(where)
        return robot

    def check_drive_pose(self, where: str) -> None:
        """RobotError (prefixed ``where``) when the drive pose collides or reaches outside the
        footprint radius."""
        from .collision import in_collision

        report = in_collision(self, self.drive_pose, [0.0, 0.0], 0.0)
        if report.collides and self.spec.drive_pose is not None:  # else home: check_home's
            link, what = report.contacts[0]
            other = "the floor" if what == "floor" else what
            raise RobotError(f"{where}: the drive pose collides: {link} with {other}")
        if self.spec.radius is None:  # derived from the geometry later (robot/derive.py)
            return
        out = self.outside_footprint(self.drive_pose)
        if out:
            link, r = out[0]
            raise RobotError(
                f"{where}: in the drive pose, link {link} reaches {r:.3f} m from the base "
                f"centre, outside the footprint radius {self.spec.radius} m; fold the arm "
                "(drive_pose) so that driving cannot sweep it into the structure"
            )

    def outside_footprint(self, q) -> list:
        """Arm links (on a moving joint) reaching beyond ``spec.radius`` from the base centre,
        horizontally, at configuration ``q`` (nq,): ``[(link, distance_m), ...]``, farthest first.
        Boxes and meshes by their corners or vertices, cylinders and spheres by their radius."""
        import pinocchio as pin

        q = as_configuration(self, q)
        pin.framesForwardKinematics(self.model, self.data, q)
        out = {}
        for s in self.shapes:
            if s.joint == 0:
                continue
            M = self.data.oMf[s.frame_id]
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = M.rotation, M.translation
            T = T @ s.origin
            r = _horizontal_reach(s, T)
            if r > self.spec.radius + 1e-9:
                out[s.link] = max(r, out.get(s.link, 0.0))
        return sorted(out.items(), key=lambda kv: -kv[1])

    def check_home(self, where: str) -> None:
        """RobotError (prefixed ``where``) when ``home`` collides."""
        from .collision import in_collision

        report = in_collision(self, self.home, [0.0, 0.0], 0.0)
        if report.collides:
            link, what = report.contacts[0]
            other = "the floor" if what == "floor" else what
            raise RobotError(
                f"{where}: the home pose collides: {link} with {other}; change home, or if "
                "the pair always touches, add it to ignore_collision_pairs (or give an srdf)"
            )

    def _shoulder_position(self) -> np.ndarray:
        import pinocchio as pin

        positions = []
        rng = np.random.default_rng(0)
        for q in (self.home, self.random_configuration(rng), self.random_configuration(rng)):
            pin.framesForwardKinematics(self.model, self.data, q)
            positions.append(np.array(self.data.oMf[self.shoulder_frame_id].translation))
        if max(np.linalg.norm(p - positions[0]) for p in positions) > 1e-6:
            raise RobotError(
                f"shoulder_frame {self.spec.shoulder_frame!r} moves with the arm's joints; name a "
                "frame fixed to the base or on the first joint's axis, or leave it out"
            )
        return positions[0]

    # ------------------------------------------------------------------ configurations

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the limits (revolute joints within
        [-pi, pi] too; continuous joints at a uniform angle).

        Returns
        -------
        ndarray, shape (nq,)
        """
        lo = np.where(self.revolute, np.maximum(self.lower, -math.pi), self.lower)
        hi = np.where(self.revolute, np.minimum(self.upper, math.pi), self.upper)
        q = np.where(self.bounded, rng.uniform(np.where(self.bounded, lo, 0.0), hi), 0.0)
        for iq, _ in self.continuous:
            angle = rng.uniform(-math.pi, math.pi)
            q[iq], q[iq + 1] = math.cos(angle), math.sin(angle)
        return q

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` with its angles and lengths clipped to the limits (cos/sin untouched)."""
        # np.clip's own value (it is minimum(maximum(q, lower), upper)) at a fifth of its cost
        return np.where(self.bounded, np.minimum(np.maximum(q, self.lower), self.upper), q)

    def configuration(self, values) -> np.ndarray:
        """The configuration (nq,) of one value per arm joint (nv,), in ``joint_names`` order
        (radians or metres; an angle for continuous joints)."""
        values = np.asarray(values, dtype=float)
        if values.shape != (self.nv,):
            raise RobotError(f"joint values must have shape ({self.nv},), got {values.shape}")
        q = np.empty(self.nq)
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            v = values[joint.idx_v]
            if joint.nq == 2:
                q[joint.idx_q : joint.idx_q + 2] = (math.cos(v), math.sin(v))
            else:
                q[joint.idx_q] = v
        return q

    def joint_values(self, q) -> np.ndarray:
        """One value per arm joint (nv,) of the configuration ``q`` (nq,): the inverse of
        :meth:`configuration` (continuous joints as angles in (-pi, pi])."""
        q = as_configuration(self, q)
        values = np.empty(self.nv)
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            iq = joint.idx_q
            values[joint.idx_v] = math.atan2(q[iq + 1], q[iq]) if joint.nq == 2 else q[iq]
        return values

    def full_configuration(self, q) -> np.ndarray:
        """The configuration of ``pinocchio.buildModelFromUrdf(urdf)`` for the reduced ``q``.

        Locked joints are at their locked values (continuous ones as cos/sin).

        Parameters
        ----------
        q : array_like, shape (nq,)

        Returns
        -------
        ndarray, shape (full_model.nq,)
        """
        q = as_configuration(self, q)
        out = np.array(self._q_locked)
        out[self._full_index] = q
        return out

    def reduced_configuration(self, q_full) -> np.ndarray:
        """The inverse of :meth:`full_configuration`.

        Raises
        ------
        RobotError
            ``q_full`` has the wrong size, or a locked joint is not at its locked value.
        """
        q_full = as_vector("q_full", q_full, int(self.full_model.nq))
        locked = np.ones(len(q_full), dtype=bool)
        locked[self._full_index] = False
        off = np.flatnonzero(locked & (np.abs(q_full - self._q_locked) > 1e-9))
        if off.size:
            k = int(off[0])
            raise RobotError(
                f"q_full[{k}] = {q_full[k]} but the locked joints put {self._q_locked[k]} there"
            )
        return as_configuration(self, q_full[self._full_index])

    def fcl_objects(self, margin: float = 0.0) -> list:
        """python-fcl collision objects of :attr:`shapes`, inflated by ``margin`` metres (cached).

        Boxes grow by ``2 margin`` along each edge, cylinders and spheres by ``margin`` in radius
        (cylinders also ``2 margin`` in length); a mesh (its convex hull) becomes the hull of its
        vertices moved by ``+-margin`` along each axis (its sum with a cube of half-side
        ``margin``, which holds the ball: every point within ``margin`` of the mesh, and none
        farther than ``sqrt(3) margin``).
        """
        import fcl

        margin = float(margin)
        if margin not in self._objects:
            objs = [
                fcl.CollisionObject(_fcl_geometry(s, margin), fcl.Transform()) for s in self.shapes
            ]
            self._objects[margin] = objs
        return self._objects[margin]

    def fcl_solids(self) -> list:
        """python-fcl collision objects of :attr:`shapes` as solids, for self-collision (cached):
        primitives as in :meth:`fcl_objects`, a mesh's hull as an ``fcl.Convex``, so that a link
        wholly inside another's hull collides (two BVH surfaces that do not cross do not).

        Not for the structure: python-fcl's distance from an ``fcl.Convex`` to a triangle mesh
        is wrong (measured: 1.66 m for a true 1.5 m), so structure queries take the hull's BVH
        (:meth:`fcl_objects`) and test containment in closed bodies apart."""
        import fcl

        if not any(s.kind == "mesh" for s in self.shapes):
            return self.fcl_objects(0.0)  # primitives are solids already
        if "solids" not in self._objects:
            self._objects["solids"] = [
                fcl.CollisionObject(_fcl_geometry(s, 0.0, solid=True), fcl.Transform())
                for s in self.shapes
            ]
        return self._objects["solids"]

    def __repr__(self) -> str:
        return (
            f"RobotModel({self.spec.urdf.name!r}, nq={self.nq}, nv={self.nv}, "
            f"camera={self.spec.camera_frame!r}, shapes={len(self.shapes)})"
        )


def _fcl_geometry(s: LinkShape, margin: float, solid: bool = False):
    """The python-fcl geometry of a shape, primitives inflated by ``margin`` (m); a mesh's hull
    as a BVH of its triangles, or with ``solid`` as an ``fcl.Convex``."""
    import fcl

    if s.kind == "box":
        return fcl.Box(*(v + 2 * margin for v in s.size))
    if s.kind == "cylinder":
        return fcl.Cylinder(s.size[0] + margin, s.size[1] + 2 * margin)
    if s.kind == "sphere":
        return fcl.Sphere(s.size[0] + margin)
    if solid:
        faces = np.hstack([np.full((len(s.faces), 1), 3), s.faces]).ravel()
        return fcl.Convex(np.asarray(s.vertices, dtype=float), len(s.faces), faces)
    vertices, faces = np.asarray(s.vertices, dtype=float), np.asarray(s.faces, dtype=np.int64)
    if margin > 0:
        vertices, faces = _cube_sum(vertices, margin)
    geom = fcl.BVHModel()
    geom.beginModel(len(vertices), len(faces))
    geom.addSubModel(vertices, faces)
    geom.endModel()
    return geom


def _cube_sum(vertices: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of ``vertices (n, 3)`` moved to each corner of a cube of half-side
    ``margin`` (m): ``(vertices, faces)`` of the hull, which holds every point within ``margin``
    of the vertices' hull."""
    import trimesh

    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * margin
    hull = trimesh.convex.convex_hull((vertices[:, None, :] + corners[None]).reshape(-1, 3))
    return np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int64)


def _joint_layout(model):
    """Per coordinate: bounded, bounded revolute, the joint's name; continuous (idx_q, idx_v)."""
    nq = int(model.nq)
    bounded = np.zeros(nq, dtype=bool)
    revolute = np.zeros(nq, dtype=bool)
    names = [""] * nq
    continuous = []
    lower = np.asarray(model.lowerPositionLimit, dtype=float)
    upper = np.asarray(model.upperPositionLimit, dtype=float)
    for j in range(1, model.njoints):
        joint, name = model.joints[j], model.names[j]
        kind = joint.shortname()
        iq = joint.idx_q
        names[iq : iq + joint.nq] = [name] * joint.nq
        if kind in _CONTINUOUS:
            continuous.append((iq, joint.idx_v))
            continue
        if kind not in _REVOLUTE and kind not in _PRISMATIC:
            raise RobotError(
                f"joint {name!r} is a {kind}; arm joints must be revolute, continuous or prismatic"
            )
        if not (math.isfinite(lower[iq]) and math.isfinite(upper[iq]) and lower[iq] < upper[iq]):
            raise RobotError(
                f"joint {name!r} needs finite limits lower < upper, got [{lower[iq]}, {upper[iq]}]"
            )
        bounded[iq] = True
        revolute[iq] = kind in _REVOLUTE
    for a in (bounded, revolute):
        a.setflags(write=False)
    return bounded, revolute, tuple(continuous), tuple(names)


def _horizontal_reach(s, T: np.ndarray) -> float:
    """Largest horizontal distance from the base axis of a collision shape posed at ``T``."""
    import itertools

    R, c = T[:3, :3], T[:3, 3]
    if s.kind == "box":
        half = 0.5 * np.asarray(s.size, dtype=float)
        corners = np.array(list(itertools.product(*[(-h, h) for h in half])))
        pts = corners @ R.T + c
        return float(np.max(np.linalg.norm(pts[:, :2], axis=1)))
    if s.kind == "mesh":
        pts = np.asarray(s.vertices) @ R.T + c
        return float(np.max(np.linalg.norm(pts[:, :2], axis=1)))
    if s.kind == "cylinder":
        r, h = float(s.size[0]), float(s.size[1])
        ends = np.array([c + 0.5 * h * R[:, 2], c - 0.5 * h * R[:, 2]])
        return float(np.max(np.linalg.norm(ends[:, :2], axis=1)) + r)
    return float(np.linalg.norm(c[:2]) + s.size[0])


def _acceleration_limits(model, spec: RobotSpec, velocity: np.ndarray) -> np.ndarray:
    from .spec import DEFAULT_ACCELERATION

    out = np.empty(int(model.nv))
    given = dict(zip(spec.arm_joints, spec.max_acceleration or (), strict=False))
    for j in range(1, model.njoints):
        joint, name = model.joints[j], model.names[j]
        iv = joint.idx_v
        if name in given:
            out[iv] = given[name]
        elif joint.shortname() in _PRISMATIC:
            out[iv] = float(velocity[iv])
        else:
            out[iv] = DEFAULT_ACCELERATION
    return out


def _home(model, spec: RobotSpec, where: str, values=None, key: str = "home") -> np.ndarray:
    bounded, _, continuous, _ = _joint_layout(model)
    lower = np.asarray(model.lowerPositionLimit, dtype=float)
    upper = np.asarray(model.upperPositionLimit, dtype=float)
    home = np.where(bounded, 0.5 * (lower + upper), 0.0)
    for iq, _ in continuous:
        home[iq] = 1.0
    values = spec.home if values is None else values
    if values is None:
        return home
    # home is given in arm_joints order; q is in model order
    for name, value in zip(spec.arm_joints, values, strict=True):
        joint = model.joints[model.getJointId(name)]
        iq = joint.idx_q
        if joint.nq == 2:
            home[iq : iq + 2] = (math.cos(value), math.sin(value))
        elif not lower[iq] - 1e-12 <= value <= upper[iq] + 1e-12:
            raise RobotError(
                f"{where}: {key} value {value} of joint {name!r} is outside its limits "
                f"[{lower[iq]}, {upper[iq]}]"
            )
        else:
            home[iq] = value
    return home


def _frame_id(model, name: str, spec: RobotSpec) -> int:
    if not model.existFrame(name):
        raise RobotError(f"frame {name!r} is not in the model of {spec.urdf.name}")
    return int(model.getFrameId(name))
