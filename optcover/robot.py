"""The robot: its description, kinematics (FK and IK) and collision model.

A robot is described by a URDF and a small TOML config (:class:`RobotSpec`) naming what optcover
needs from it: the camera frame and its optical axis, the six arm joints, the shoulder (the centre
of the reach sphere), the base link, the radius of the base footprint and the height of the base
body. The bundled robot is a skid-steer base carrying a UR5e with an RGB-D camera on the flange
(``data/robots/mm_ur5e.toml``).

Base pose convention (a contract other modules rely on):

* the robot's root frame stands at ``(x, y, 0)`` of its base, turned by ``yaw`` (radians,
  counter-clockwise about the world z axis);
* ``q`` is the configuration of the model that ``pinocchio.buildModelFromUrdf(urdf)`` builds
  (fixed base at the URDF root), in the order of ``model.joint_names``;
* the camera sits at the origin of ``camera_frame`` and looks along its ``optical_axis``.

Pinocchio and python-fcl are imported where they are used, so ``import optcover.robot`` stays
light. A :class:`RobotModel` holds a ``pinocchio.Data`` work buffer: use one model per thread.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._data import data_dir
from .config import RobotParams
from .errors import ConfigError, MeshError, RobotError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

logger = logging.getLogger(__name__)

ROBOTS_DIR = data_dir() / "robots"
"""Directory of the bundled robot descriptions."""

DEFAULT_ROBOT = ROBOTS_DIR / "mm_ur5e.toml"
"""The bundled robot's config."""

_AXES = {
    "x": (0, 1.0),
    "y": (1, 1.0),
    "z": (2, 1.0),
    "-x": (0, -1.0),
    "-y": (1, -1.0),
    "-z": (2, -1.0),
}

__all__ = [
    "DEFAULT_ROBOT",
    "CollisionReport",
    "IKOptions",
    "IKResult",
    "LinkShape",
    "RobotModel",
    "RobotSpec",
    "Structure",
    "base_in_collision",
    "base_transform",
    "camera_pose",
    "in_collision",
    "kinematic_reach",
    "load_robot_spec",
    "robot_meshes",
    "robot_params",
    "solve_ik",
    "structure_bvh",
]


# --------------------------------------------------------------------------------------------
# The config
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotSpec:
    """What optcover needs to know about a robot, read from its TOML config.

    Attributes
    ----------
    urdf : pathlib.Path
        Absolute path of the URDF (relative paths in the TOML are resolved against the TOML's
        directory).
    camera_frame : str
        Frame (link) of the camera; its origin is the camera's optical centre.
    optical_axis : str
        Axis of ``camera_frame`` the camera looks along: one of x, y, z, -x, -y, -z.
    arm_joints : tuple of str
        Names of the arm's joints: exactly the movable joints of the URDF.
    shoulder_frame : str
        Frame or joint whose origin is the centre of the reach sphere; it must not move with q.
    base_link : str
        Root link of the URDF; its frame is on the floor at the centre of the base.
    radius : float, metres
        Radius of a disc about the base centre that contains the base footprint.
    body_height : float, metres
        Height of the top of the base body: structure below it is an obstacle for the base.
    arm_reach : float or None, metres
        Measured reach of the arm from the shoulder (see ``experiments/bench_ik.py``); None if
        not measured yet.
    arm_reach_method : str
        How ``arm_reach`` was measured (free text, for the record).
    home : tuple of float or None, radians
        A collision-free configuration away from singularities; the first IK seed. None: the
        middle of the joint limits.
    source : pathlib.Path or None
        The TOML file this spec was read from.
    """

    urdf: Path
    camera_frame: str
    optical_axis: str
    arm_joints: tuple[str, ...]
    shoulder_frame: str
    base_link: str
    radius: float
    body_height: float
    arm_reach: float | None = None
    arm_reach_method: str = ""
    home: tuple[float, ...] | None = None
    source: Path | None = None


_REQUIRED_KEYS = (
    "urdf",
    "camera_frame",
    "optical_axis",
    "arm_joints",
    "shoulder_frame",
    "base_link",
    "radius",
    "body_height",
)
_OPTIONAL_KEYS = ("arm_reach", "arm_reach_method", "home", "name", "description")


def _number(
    where: str, key: str, value, positive: bool = False, nonnegative: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotError(f"{where}: {key} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise RobotError(f"{where}: {key} must be finite, got {value}")
    if positive and value <= 0:
        raise RobotError(f"{where}: {key} must be positive, got {value}")
    if nonnegative and value < 0:
        raise RobotError(f"{where}: {key} must be >= 0, got {value}")
    return value


def _string(where: str, key: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise RobotError(f"{where}: {key} must be a non-empty string, got {value!r}")
    return value


def load_robot_spec(path: str | Path | None = None) -> RobotSpec:
    """Read a robot's TOML config and check it against its URDF.

    Parameters
    ----------
    path : str or Path or None
        The TOML file; None reads the bundled robot (``data/robots/mm_ur5e.toml``).

    Returns
    -------
    RobotSpec

    Raises
    ------
    RobotError
        The file is missing or is not valid TOML, a key is missing, unknown or of the wrong
        type, the URDF is missing or unreadable, or a named frame or joint is not in the URDF.
    """
    path = DEFAULT_ROBOT if path is None else Path(path)
    where = str(path)
    if not path.is_file():
        raise RobotError(f"robot config not found: {where}")
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{where}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise RobotError(f"{where}: not a text (TOML) file") from None
    except OSError as exc:
        raise RobotError(f"{where}: cannot read: {exc}") from None

    unknown = sorted(set(raw) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        valid = ", ".join(_REQUIRED_KEYS + _OPTIONAL_KEYS)
        raise RobotError(f"{where}: unknown key {unknown[0]!r}; valid: {valid}")
    for key in _REQUIRED_KEYS:
        if key not in raw:
            raise RobotError(f"{where}: missing key {key!r}")

    urdf = Path(_string(where, "urdf", raw["urdf"]))
    if not urdf.is_absolute():
        urdf = path.resolve().parent / urdf
    urdf = urdf.resolve()
    optical_axis = _string(where, "optical_axis", raw["optical_axis"])
    if optical_axis not in _AXES:
        raise RobotError(
            f"{where}: optical_axis must be one of x, y, z, -x, -y, -z; got {optical_axis!r}"
        )
    joints = raw["arm_joints"]
    if not isinstance(joints, list) or not joints or not all(isinstance(j, str) for j in joints):
        raise RobotError(
            f"{where}: arm_joints must be a non-empty list of joint names, got {joints!r}"
        )
    if len(set(joints)) != len(joints):
        raise RobotError(f"{where}: arm_joints names a joint twice: {joints!r}")

    arm_reach = raw.get("arm_reach")
    if arm_reach is not None:
        arm_reach = _number(where, "arm_reach", arm_reach, positive=True)
    home = raw.get("home")
    if home is not None:
        if not isinstance(home, list) or len(home) != len(joints):
            raise RobotError(
                f"{where}: home must be a list of {len(joints)} joint values, got {home!r}"
            )
        home = tuple(_number(where, "home", v) for v in home)
    method = raw.get("arm_reach_method", "")
    if not isinstance(method, str):
        raise RobotError(f"{where}: arm_reach_method must be a string, got {method!r}")

    spec = RobotSpec(
        urdf=urdf,
        camera_frame=_string(where, "camera_frame", raw["camera_frame"]),
        optical_axis=optical_axis,
        arm_joints=tuple(joints),
        shoulder_frame=_string(where, "shoulder_frame", raw["shoulder_frame"]),
        base_link=_string(where, "base_link", raw["base_link"]),
        radius=_number(where, "radius", raw["radius"], positive=True),
        body_height=_number(where, "body_height", raw["body_height"], nonnegative=True),
        arm_reach=arm_reach,
        arm_reach_method=method,
        home=home,
        source=path.resolve(),
    )
    _check_against_urdf(spec, where)
    return spec


def _read_urdf(urdf: Path) -> ET.Element:
    if not urdf.is_file():
        raise RobotError(f"URDF not found: {urdf}")
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise RobotError(f"{urdf}: not valid XML: {exc}") from None
    if root.tag != "robot":
        raise RobotError(f"{urdf}: root element is <{root.tag}>, expected <robot>")
    return root


def _check_against_urdf(spec: RobotSpec, where: str) -> None:
    root = _read_urdf(spec.urdf)
    links = {e.get("name") for e in root.findall("link")}
    joints = {e.get("name"): e for e in root.findall("joint")}
    children = {j.find("child").get("link") for j in joints.values() if j.find("child") is not None}
    roots = sorted(links - children)
    if spec.base_link not in links:
        raise RobotError(f"{where}: base_link {spec.base_link!r} is not a link of {spec.urdf.name}")
    if roots != [spec.base_link]:
        raise RobotError(
            f"{where}: base_link {spec.base_link!r} must be the root link of {spec.urdf.name}; "
            f"its root links are {roots}"
        )
    if spec.camera_frame not in links:
        raise RobotError(
            f"{where}: camera_frame {spec.camera_frame!r} is not a link of {spec.urdf.name}"
        )
    if spec.shoulder_frame not in links and spec.shoulder_frame not in joints:
        raise RobotError(
            f"{where}: shoulder_frame {spec.shoulder_frame!r} is neither a link nor a joint of "
            f"{spec.urdf.name}"
        )
    for name in spec.arm_joints:
        if name not in joints:
            raise RobotError(f"{where}: arm joint {name!r} is not a joint of {spec.urdf.name}")
        kind = joints[name].get("type")
        if kind not in ("revolute", "prismatic"):
            raise RobotError(
                f"{where}: arm joint {name!r} has type {kind!r}; only revolute and prismatic "
                "joints with limits are supported"
            )
    movable = sorted(n for n, j in joints.items() if j.get("type") not in ("fixed", None))
    extra = sorted(set(movable) - set(spec.arm_joints))
    if extra:
        raise RobotError(
            f"{where}: joint {extra[0]!r} of {spec.urdf.name} is movable but not in arm_joints; "
            "the base moves as a rigid body, so make its joints fixed"
        )


# --------------------------------------------------------------------------------------------
# The loaded model
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LinkShape:
    """One collision primitive of a link, from the URDF.

    Attributes
    ----------
    link : str
        Name of the link.
    kind : str
        ``"box"``, ``"cylinder"`` (axis along the local z), ``"sphere"`` or ``"mesh"``.
    size : tuple of float, metres
        box: (x, y, z) edge lengths; cylinder: (radius, length); sphere: (radius,); mesh: ().
    origin : ndarray, shape (4, 4)
        Pose of the primitive in the link frame.
    frame_id : int
        Pinocchio frame of the link.
    joint : int
        Pinocchio joint the link moves with (0: fixed to the base).
    vertices, faces : ndarray or None
        The mesh of a ``"mesh"`` shape (in the primitive's frame), else None.
    """

    link: str
    kind: str
    size: tuple[float, ...]
    origin: np.ndarray
    frame_id: int
    joint: int
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the primitive's origin that contains it (metres)."""
        if self.kind == "box":
            return 0.5 * float(np.linalg.norm(self.size))
        if self.kind == "cylinder":
            return float(math.hypot(self.size[0], 0.5 * self.size[1]))
        if self.kind == "sphere":
            return float(self.size[0])
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(text: str | None, n: int, what: str, urdf: Path) -> list[float]:
    if text is None:
        return [0.0] * n
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise RobotError(f"{urdf.name}: {what} must be {n} numbers, got {text!r}")
    return values


def _parse_collisions(urdf: Path) -> list[tuple[str, str, tuple, np.ndarray, Any, Any]]:
    """(link, kind, size, origin (4, 4), vertices, faces) of every <collision> of the URDF."""
    root = _read_urdf(urdf)
    shapes = []
    for link in root.findall("link"):
        name = link.get("name")
        for col in link.findall("collision"):
            origin = np.eye(4)
            o = col.find("origin")
            if o is not None:
                xyz = _floats(o.get("xyz"), 3, f"collision origin xyz of link {name!r}", urdf)
                rpy = _floats(o.get("rpy"), 3, f"collision origin rpy of link {name!r}", urdf)
                origin[:3, :3] = _rpy_matrix(*rpy)
                origin[:3, 3] = xyz
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                raise RobotError(f"{urdf.name}: collision of link {name!r} has no geometry")
            g = geom[0]
            verts = faces = None
            if g.tag == "box":
                size = tuple(_floats(g.get("size"), 3, f"box size of link {name!r}", urdf))
            elif g.tag == "cylinder":
                size = (
                    _floats(g.get("radius"), 1, f"cylinder radius of link {name!r}", urdf)[0],
                    _floats(g.get("length"), 1, f"cylinder length of link {name!r}", urdf)[0],
                )
            elif g.tag == "sphere":
                size = (_floats(g.get("radius"), 1, f"sphere radius of link {name!r}", urdf)[0],)
            elif g.tag == "mesh":
                verts, faces = _load_collision_mesh(urdf, name, g)
                size = ()
            else:
                raise RobotError(
                    f"{urdf.name}: collision geometry <{g.tag}> of link {name!r} is not supported"
                )
            if any(s <= 0 for s in size):
                raise RobotError(
                    f"{urdf.name}: collision {g.tag} of link {name!r} has a non-positive size {size}"
                )
            shapes.append((name, g.tag, size, origin, verts, faces))
    return shapes


def _load_collision_mesh(urdf: Path, link: str, g: ET.Element):
    import trimesh

    filename = g.get("filename") or ""
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    if "://" in filename:
        raise RobotError(
            f"{urdf.name}: collision mesh {filename!r} of link {link!r}: only plain file paths "
            "are supported (no package:// URIs); better, use primitives"
        )
    mesh_path = Path(filename)
    if not mesh_path.is_absolute():
        mesh_path = urdf.parent / mesh_path
    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as exc:  # trimesh raises many types
        raise RobotError(
            f"{urdf.name}: cannot load collision mesh {mesh_path} of link {link!r}: {exc}"
        ) from None
    scale = _floats(g.get("scale") or "1 1 1", 3, f"mesh scale of link {link!r}", urdf)
    verts = np.asarray(mesh.vertices, dtype=float) * np.asarray(scale)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise RobotError(f"{urdf.name}: collision mesh {mesh_path} of link {link!r} is empty")
    return verts, faces


class RobotModel:
    """A robot loaded for kinematics and collision checking.

    Build it with :meth:`from_spec`. It holds a ``pinocchio.Data`` work buffer, so it is not
    thread-safe: use one model per thread.

    Attributes
    ----------
    spec : RobotSpec
    model : pinocchio.Model
        The fixed-base model of the URDF; ``nq == nv == len(spec.arm_joints)``.
    data : pinocchio.Data
    joint_names : tuple of str
        Names of the joints in the order of ``q``.
    lower, upper : ndarray, shape (nq,)
        Joint position limits (radians or metres).
    velocity_limits : ndarray, shape (nq,)
    home : ndarray, shape (nq,)
        The home configuration (first IK seed).
    camera_frame_id, shoulder_frame_id : int
        Pinocchio frame ids.
    shoulder_position : ndarray, shape (3,)
        The reach-sphere centre in the base frame (constant).
    shapes : tuple of LinkShape
        Collision primitives of all links.
    self_collision_pairs : tuple of (int, int)
        Index pairs into ``shapes`` checked for self-collision: shapes on different joints that
        are neither parent nor child of each other, excluding pairs of shapes fixed to the base.
    """

    def __init__(self, spec: RobotSpec, model, shapes: list[LinkShape], home: np.ndarray):
        self.spec = spec
        self.model = model
        self.data = model.createData()
        self.joint_names = tuple(model.names[1:])
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(model.velocityLimit, dtype=float)
        self.home = home
        self.camera_frame_id = _frame_id(model, spec.camera_frame, spec)
        self.shoulder_frame_id = _frame_id(model, spec.shoulder_frame, spec)
        self.axis_index, self.axis_sign = _AXES[spec.optical_axis]
        self.shapes = tuple(shapes)
        parents = list(model.parents)
        pairs = []
        for i, a in enumerate(self.shapes):
            for j in range(i + 1, len(self.shapes)):
                b = self.shapes[j]
                if a.joint == b.joint or parents[a.joint] == b.joint or parents[b.joint] == a.joint:
                    continue
                pairs.append((i, j))
        self.self_collision_pairs = tuple(pairs)
        self._pair_index = np.array(pairs, dtype=np.int64).reshape(-1, 2)
        self._radii = np.array([sh.bounding_radius for sh in self.shapes])
        self._objects: dict[float, list] = {}
        self.shoulder_position = self._shoulder_position()

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @classmethod
    def from_spec(cls, spec: RobotSpec | None = None) -> RobotModel:
        """Load the robot of ``spec`` (None: the bundled robot).

        Raises
        ------
        RobotError
            Pinocchio cannot build the URDF, the model's joints are not exactly ``arm_joints``,
            a joint has no finite limits, or the home configuration is outside them.
        """
        import pinocchio as pin

        if spec is None:
            spec = load_robot_spec()
        if not isinstance(spec, RobotSpec):
            raise RobotError(f"spec must be a RobotSpec, got {type(spec).__name__}")
        try:
            model = pin.buildModelFromUrdf(str(spec.urdf))
        except (RuntimeError, ValueError) as exc:
            raise RobotError(f"pinocchio cannot build {spec.urdf}: {exc}") from None
        if model.nq != model.nv:
            raise RobotError(
                f"{spec.urdf.name}: nq ({model.nq}) != nv ({model.nv}); continuous or "
                "floating joints are not supported, give every arm joint limits"
            )
        names = list(model.names[1:])
        if sorted(names) != sorted(spec.arm_joints):
            raise RobotError(
                f"{spec.urdf.name}: the model's joints {names} are not the arm_joints "
                f"{list(spec.arm_joints)}"
            )
        lower = np.asarray(model.lowerPositionLimit, dtype=float)
        upper = np.asarray(model.upperPositionLimit, dtype=float)
        for k, name in enumerate(names):
            if not (np.isfinite(lower[k]) and np.isfinite(upper[k]) and lower[k] < upper[k]):
                raise RobotError(
                    f"{spec.urdf.name}: joint {name!r} needs finite limits lower < upper, got "
                    f"[{lower[k]}, {upper[k]}]"
                )
        if spec.home is None:
            home = 0.5 * (lower + upper)
        else:
            # home is given in arm_joints order; q is in model order
            by_name = dict(zip(spec.arm_joints, spec.home, strict=True))
            home = np.array([by_name[n] for n in names], dtype=float)
            bad = np.flatnonzero((home < lower - 1e-12) | (home > upper + 1e-12))
            if bad.size:
                k = int(bad[0])
                raise RobotError(
                    f"home value {home[k]} of joint {names[k]!r} is outside its limits "
                    f"[{lower[k]}, {upper[k]}]"
                )
        shapes = []
        for link, kind, size, origin, verts, faces in _parse_collisions(spec.urdf):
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
        return cls(spec, model, shapes, home)

    def _shoulder_position(self) -> np.ndarray:
        import pinocchio as pin

        positions = []
        for q in (self.home, self.lower + 0.3 * (self.upper - self.lower)):
            pin.framesForwardKinematics(self.model, self.data, q)
            positions.append(np.array(self.data.oMf[self.shoulder_frame_id].translation))
        if np.linalg.norm(positions[0] - positions[1]) > 1e-6:
            raise RobotError(
                f"shoulder_frame {self.spec.shoulder_frame!r} moves with the arm's joints; name a "
                "frame fixed to the base or on the first joint's axis"
            )
        return positions[0]

    def fcl_objects(self, margin: float = 0.0) -> list:
        """python-fcl collision objects of :attr:`shapes`, inflated by ``margin`` metres (cached).

        Boxes grow by ``2 margin`` along each edge, cylinders and spheres by ``margin`` in radius
        (cylinders also ``2 margin`` in length); meshes are not inflated.
        """
        import fcl

        margin = float(margin)
        if margin not in self._objects:
            if margin > 0 and any(s.kind == "mesh" for s in self.shapes):
                logger.warning("collision meshes of the robot are not inflated by the margin")
            objs = []
            for s in self.shapes:
                if s.kind == "box":
                    geom = fcl.Box(*(v + 2 * margin for v in s.size))
                elif s.kind == "cylinder":
                    geom = fcl.Cylinder(s.size[0] + margin, s.size[1] + 2 * margin)
                elif s.kind == "sphere":
                    geom = fcl.Sphere(s.size[0] + margin)
                else:
                    geom = fcl.BVHModel()
                    geom.beginModel(len(s.vertices), len(s.faces))
                    geom.addSubModel(s.vertices, s.faces)
                    geom.endModel()
                objs.append(fcl.CollisionObject(geom, fcl.Transform()))
            self._objects[margin] = objs
        return self._objects[margin]

    def __repr__(self) -> str:
        return (
            f"RobotModel({self.spec.urdf.name!r}, nq={self.nq}, camera={self.spec.camera_frame!r}, "
            f"shapes={len(self.shapes)})"
        )


def _frame_id(model, name: str, spec: RobotSpec) -> int:
    if not model.existFrame(name):
        raise RobotError(f"frame {name!r} is not in the model of {spec.urdf.name}")
    return int(model.getFrameId(name))


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _check_model(model) -> None:
    if not isinstance(model, RobotModel):
        raise RobotError(
            f"model must be a RobotModel (RobotModel.from_spec), got {type(model).__name__}"
        )


def _vector(name: str, value, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RobotError(f"{name} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise RobotError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise RobotError(f"{name} must be finite, got {arr}")
    return arr


def _scalar(name: str, value) -> float:
    if isinstance(value, bool):
        raise RobotError(f"{name} must be a number, got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise RobotError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise RobotError(f"{name} must be finite, got {value}")
    return value


def _configuration(model: RobotModel, q, name: str = "q") -> np.ndarray:
    q = _vector(name, q, model.nq)
    bad = np.flatnonzero((q < model.lower - 1e-9) | (q > model.upper + 1e-9))
    if bad.size:
        k = int(bad[0])
        raise RobotError(
            f"{name}[{k}] = {q[k]} ({model.joint_names[k]}) is outside its limits "
            f"[{model.lower[k]}, {model.upper[k]}]"
        )
    return q


def _direction(name: str, value) -> np.ndarray:
    d = _vector(name, value, 3)
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise RobotError(f"{name} must be non-zero, got {d}")
    return d / n


def _rotz(yaw: float) -> np.ndarray:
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
    xy = _vector("base_xy", base_xy, 2)
    yaw = _scalar("yaw", yaw)
    T = np.eye(4)
    T[:3, :3] = _rotz(yaw)
    T[:2, 3] = xy
    return T


# --------------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------------


def _camera_in_base(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import pinocchio as pin

    pin.forwardKinematics(model.model, model.data, q)
    M = pin.updateFramePlacement(model.model, model.data, model.camera_frame_id)
    return (
        np.array(M.translation),
        model.axis_sign * np.array(M.rotation[:, model.axis_index]),
    )


def camera_pose(model: RobotModel, q, base_xy, yaw) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and viewing direction in the world, by forward kinematics.

    Parameters
    ----------
    model : RobotModel
    q : array_like, shape (nq,)
        Arm configuration (within the joint limits).
    base_xy : array_like, shape (2,), metres
    yaw : float, radians

    Returns
    -------
    position : ndarray, shape (3,), metres
        Origin of the camera frame.
    direction : ndarray, shape (3,)
        Unit optical axis.
    """
    _check_model(model)
    q = _configuration(model, q)
    T = base_transform(base_xy, yaw)
    p, d = _camera_in_base(model, q)
    return T[:3, :3] @ p + T[:3, 3], T[:3, :3] @ d


def kinematic_reach(model: RobotModel) -> float:
    """Upper bound of the distance from the shoulder to the camera, over all configurations.

    The sum of the distances between consecutive joint origins along the chain from the
    shoulder frame to the camera frame (each is constant, so by the triangle inequality no
    configuration puts the camera farther).

    Returns
    -------
    float, metres
    """
    _check_model(model)
    m = model.model
    cam = m.frames[model.camera_frame_id]
    sh = m.frames[model.shoulder_frame_id]
    chain = []
    j = int(cam.parentJoint)
    while j != int(sh.parentJoint):
        if j == 0:
            raise RobotError(
                f"camera_frame {model.spec.camera_frame!r} is not below shoulder_frame "
                f"{model.spec.shoulder_frame!r} in the kinematic tree"
            )
        chain.append(j)
        j = int(m.parents[j])
    chain.reverse()
    total = 0.0
    previous = np.array(sh.placement.translation)  # in the frame of sh.parentJoint
    for j in chain:
        total += float(np.linalg.norm(np.array(m.jointPlacements[j].translation) - previous))
        previous = np.zeros(3)
    total += float(np.linalg.norm(np.array(cam.placement.translation) - previous))
    return total


def robot_params(spec: RobotSpec | None = None, model: RobotModel | None = None) -> RobotParams:
    """The planner's view of the robot, derived from its config and kinematic model.

    ``arm_base_height`` is the height of the shoulder frame above the floor in the kinematic
    model; ``arm_reach`` is the measured value stored in the TOML, checked against the
    kinematic bound :func:`kinematic_reach`.

    Parameters
    ----------
    spec : RobotSpec or None
        None: the bundled robot.
    model : RobotModel or None
        The loaded model of ``spec`` if already at hand (saves loading it again).

    Raises
    ------
    RobotError
        ``arm_reach`` is missing or exceeds the kinematic bound, or the shoulder is below the
        floor.
    """
    if spec is None:
        spec = load_robot_spec() if model is None else model.spec
    if model is None:
        model = RobotModel.from_spec(spec)
    where = str(spec.source or spec.urdf)
    height = float(model.shoulder_position[2])
    if height < 0:
        raise RobotError(f"{where}: the shoulder frame is below the floor (z = {height:.4f} m)")
    offset = float(np.hypot(*model.shoulder_position[:2]))
    if offset > 1e-3:
        logger.warning(
            "shoulder of %s is %.3f m off the base centre: the reach sphere moves with the base yaw",
            spec.urdf.name,
            offset,
        )
    bound = kinematic_reach(model)
    if spec.arm_reach is None:
        raise RobotError(
            f"{where}: arm_reach is not set; measure it with "
            "`python experiments/bench_ik.py --robot <toml>` and store it in the TOML"
        )
    if spec.arm_reach > bound:
        raise RobotError(
            f"{where}: arm_reach {spec.arm_reach} m exceeds the kinematic bound {bound:.4f} m "
            "(sum of link lengths from the shoulder to the camera)"
        )
    return RobotParams(
        radius=spec.radius,
        arm_reach=spec.arm_reach,
        arm_base_height=height,
        body_height=spec.body_height,
        urdf=str(spec.urdf),
        camera_frame=spec.camera_frame,
        optical_axis=spec.optical_axis,
    )


@dataclass(frozen=True)
class IKOptions:
    """Options of :func:`solve_ik` (damped least squares with restarts).

    Attributes
    ----------
    max_iterations : int
        Iterations per seed.
    damping : float
        Damping ``lambda^2`` of the least-squares step ``J^T (J J^T + lambda^2 I)^-1 e``.
    step : float
        Fraction of the least-squares step taken per iteration (0, 1].
    restarts : int
        Random seeds tried after the given and home seeds fail.
    position_tolerance : float, metres
        Largest position error of an answer.
    angle_tolerance_deg : float, degrees
        Largest angle between the optical axis and the target direction.
    null_space_gain : float
        Pull towards ``q_init`` in the task's null space per iteration (roll about the optical
        axis is free), when ``q_init`` is given.
    """

    max_iterations: int = 150
    damping: float = 1e-4
    step: float = 1.0
    restarts: int = 10
    position_tolerance: float = 1e-3
    angle_tolerance_deg: float = 1.0
    null_space_gain: float = 0.2


def _validate_ik_options(options: IKOptions) -> None:
    if not isinstance(options, IKOptions):
        raise ConfigError(f"options must be IKOptions, got {type(options).__name__}")
    for name in ("max_iterations", "restarts"):
        v = getattr(options, name)
        minimum = 1 if name == "max_iterations" else 0
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise ConfigError(f"IKOptions.{name} must be an integer >= {minimum}, got {v!r}")
    for name in ("damping", "null_space_gain"):
        v = getattr(options, name)
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ConfigError(f"IKOptions.{name} must be a number >= 0, got {v!r}")
    for name in ("step", "position_tolerance", "angle_tolerance_deg"):
        v = getattr(options, name)
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"IKOptions.{name} must be a positive number, got {v!r}")
    if options.step > 1:
        raise ConfigError(f"IKOptions.step must lie in (0, 1], got {options.step}")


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
    lo, hi = model.lower, model.upper
    others = [(k + 1) % 3, (k + 2) % 3]
    lam = opts.damping * np.eye(5)
    nq = model.nq
    q = q0.copy()
    best_q, best_score = q.copy(), math.inf
    last_progress, it = 0, 0
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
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
        Jt = np.empty((5, nq))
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
        if q_ref is not None and opts.null_space_gain > 0:
            pinv = Jt.T @ np.linalg.inv(A)
            dq += (np.eye(nq) - pinv @ Jt) @ (opts.null_space_gain * (q_ref - q))
        q = np.clip(q + opts.step * dq, lo, hi)
    return best_q, it, best_score


def _wrap_towards(model: RobotModel, q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Shift revolute joints by multiples of 2 pi (FK unchanged) towards ``ref``, within limits."""
    q = q.copy()
    two_pi = 2 * math.pi
    for j in range(model.nq):
        if model.upper[j] - model.lower[j] < two_pi:
            continue
        best = q[j]
        for n in range(-2, 3):
            v = q[j] + n * two_pi
            if model.lower[j] <= v <= model.upper[j] and abs(v - ref[j]) < abs(best - ref[j]):
                best = v
        q[j] = best
    return q


def _pan_towards(model: RobotModel, q: np.ndarray, target: np.ndarray) -> np.ndarray | None:
    """``q`` with its first joint turned so the camera's azimuth about the shoulder matches the
    target's (a good seed), or None if the first joint is not a vertical revolute axis."""
    import pinocchio as pin

    pin.framesForwardKinematics(model.model, model.data, q)
    if model.model.joints[1].shortname() != "JointModelRZ":
        return None
    axis = np.array(model.data.oMi[1].rotation[:, 2])
    if abs(axis[2]) < 1 - 1e-9:  # not a vertical axis
        return None
    cam = np.array(model.data.oMf[model.camera_frame_id].translation) - model.shoulder_position
    rel = target - model.shoulder_position
    if np.hypot(*cam[:2]) < 1e-6 or np.hypot(*rel[:2]) < 1e-6:
        return None
    turn = math.atan2(rel[1], rel[0]) - math.atan2(cam[1], cam[0])
    turn *= float(np.sign(axis[2]))
    seed = q.copy()
    seed[0] = math.remainder(seed[0] + turn, 2 * math.pi)
    return np.clip(seed, model.lower, model.upper)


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
    _check_model(model)
    _validate_ik_options(options)
    T = base_transform(base_xy, yaw)
    p_w = _vector("target_position", target_position, 3)
    d_w = _direction("target_direction", target_direction)
    gen = _rng(rng)
    ref = None if q_init is None else _configuration(model, q_init, "q_init")
    Rt = T[:3, :3].T
    p_t = Rt @ (p_w - T[:3, 3])
    d_t = Rt @ d_w
    tol_p = options.position_tolerance
    tol_a = math.radians(options.angle_tolerance_deg)
    # converge well inside the tolerances so that the FK check below cannot fail on rounding
    tol_p_in, tol_a_in = 0.1 * tol_p, 0.1 * tol_a

    seeds = []
    if ref is not None:
        seeds.append(ref)
    aimed = _pan_towards(model, model.home, p_t)
    seeds.append(model.home if aimed is None else aimed)
    lo = np.maximum(model.lower, -math.pi)
    hi = np.minimum(model.upper, math.pi)

    wrap_ref = model.home if ref is None else ref
    best = None  # (q, score, accepted)
    iterations = rejected = tried = 0
    total_seeds = len(seeds) + options.restarts
    while tried < total_seeds:
        seed = seeds[tried] if tried < len(seeds) else gen.uniform(lo, hi)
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
    p, d = _camera_in_base(model, q)
    pos_err = float(np.linalg.norm(p - p_t))
    ang_err = math.degrees(math.atan2(float(np.linalg.norm(np.cross(d, d_t))), float(d @ d_t)))
    within = bool(np.all(q >= model.lower) and np.all(q <= model.upper))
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


# --------------------------------------------------------------------------------------------
# Collision
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Structure:
    """A structure mesh prepared for collision checks (see :func:`structure_bvh`).

    Attributes
    ----------
    mesh : trimesh.Trimesh
    bvh : fcl.BVHModel
    object : fcl.CollisionObject
        The BVH at the identity pose.
    closed_bodies : tuple of trimesh.Trimesh
        Watertight connected components (trimesh fills holes of one triangle or quad first): a
        robot part inside one of them collides, although its surface touches none.
    bounds : ndarray, shape (2, 3)
        Axis-aligned bounding box of the mesh (min, max corners).
    """

    mesh: Any
    bvh: Any
    object: Any
    closed_bodies: tuple = field(default_factory=tuple)
    bounds: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))


def structure_bvh(mesh) -> Structure:
    """Build the fcl BVH of a structure mesh once, for :func:`in_collision`.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The structure, in world coordinates (metres).

    Raises
    ------
    MeshError
        Not a mesh, no faces, or non-finite vertices.
    """
    import fcl
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"structure must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise MeshError("structure mesh has no faces")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if not np.all(np.isfinite(vertices)):
        raise MeshError("structure mesh has non-finite vertices")
    bvh = fcl.BVHModel()
    bvh.beginModel(len(vertices), len(mesh.faces))
    bvh.addSubModel(vertices, np.asarray(mesh.faces, dtype=np.int64))
    bvh.endModel()
    obj = fcl.CollisionObject(bvh, fcl.Transform())
    bodies = tuple(mesh.split(only_watertight=True))
    logger.debug("structure: %d faces, %d closed bodies", len(mesh.faces), len(bodies))
    return Structure(
        mesh=mesh,
        bvh=bvh,
        object=obj,
        closed_bodies=bodies,
        bounds=np.array(mesh.bounds, dtype=float),
    )


@dataclass(frozen=True)
class CollisionReport:
    """Answer of :func:`in_collision` and :func:`base_in_collision`.

    Attributes
    ----------
    collides : bool
    links : tuple of str
        Links in contact with anything (sorted, unique).
    contacts : tuple of (str, str)
        ``(link, what)`` with ``what`` one of ``"structure"`` (surfaces touch),
        ``"inside structure"`` (the link lies in a closed body), ``"floor"`` or another link's
        name (self-collision; such a pair is listed in both orders).
    min_distance : float or None, metres
        Smallest distance between the robot and the structure, if asked for and nothing
        collides; None otherwise.
    """

    collides: bool
    links: tuple[str, ...]
    contacts: tuple[tuple[str, str], ...]
    min_distance: float | None = None


def _shape_transforms(model: RobotModel, q: np.ndarray, T_base: np.ndarray) -> list[np.ndarray]:
    import pinocchio as pin

    pin.framesForwardKinematics(model.model, model.data, q)
    out = []
    for s in model.shapes:
        M = model.data.oMf[s.frame_id]
        T = np.eye(4)
        T[:3, :3] = M.rotation
        T[:3, 3] = M.translation
        out.append(T_base @ T @ s.origin)
    return out


def _min_z(s: LinkShape, T: np.ndarray, margin: float) -> float:
    R, c = T[:3, :3], T[:3, 3]
    if s.kind == "box":
        return float(c[2] - 0.5 * np.abs(R[2]) @ (np.asarray(s.size) + 2 * margin))
    if s.kind == "cylinder":
        r, h = s.size[0] + margin, s.size[1] + 2 * margin
        az = abs(R[2, 2])
        return float(c[2] - 0.5 * h * az - r * math.sqrt(max(0.0, 1 - az * az)))
    if s.kind == "sphere":
        return float(c[2] - s.size[0] - margin)
    return float(np.min(s.vertices @ R[2] + c[2]))


def _check(
    model: RobotModel,
    transforms: list[np.ndarray],
    indices: list[int],
    structure: Structure | None,
    margin: float,
    floor: bool,
    self_collision: bool,
    distance: bool,
) -> CollisionReport:
    import fcl

    contacts: list[tuple[str, str]] = []
    objs = model.fcl_objects(margin)
    for i in indices:
        T = transforms[i]
        objs[i].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
    request = fcl.CollisionRequest()

    if floor:
        for i in indices:
            s = model.shapes[i]
            if s.joint != 0 and _min_z(s, transforms[i], margin) < -1e-9:
                contacts.append((s.link, "floor"))

    if structure is not None:
        centres = np.array([transforms[i][:3, 3] for i in indices]).reshape(-1, 3)
        reach = model._radii[indices] + margin
        lo, hi = structure.bounds
        # bounding spheres that miss the structure's box cannot touch it
        near = np.all((centres + reach[:, None] >= lo) & (centres - reach[:, None] <= hi), axis=1)
        free = []
        for k, i in enumerate(indices):
            if near[k] and fcl.collide(objs[i], structure.object, request, fcl.CollisionResult()):
                contacts.append((model.shapes[i].link, "structure"))
            else:
                free.append(i)
        # a convex part that crosses no surface is wholly inside or wholly outside each closed
        # body: one point of it decides
        if free and structure.closed_bodies:
            points = np.array(
                [
                    transforms[i][:3, 3]
                    if model.shapes[i].kind != "mesh"
                    else transforms[i][:3, :3] @ model.shapes[i].vertices[0] + transforms[i][:3, 3]
                    for i in free
                ]
            )
            inside = np.zeros(len(free), dtype=bool)
            for body in structure.closed_bodies:
                b_lo, b_hi = body.bounds
                cand = ~inside & np.all((points >= b_lo) & (points <= b_hi), axis=1)
                if cand.any():
                    idx = np.flatnonzero(cand)
                    inside[idx] = body.contains(points[idx])
            for i in np.asarray(free)[inside]:
                contacts.append((model.shapes[int(i)].link, "inside structure"))

    if self_collision and len(model._pair_index):
        exact = model.fcl_objects(0.0)
        if margin != 0.0:
            for i in indices:
                T = transforms[i]
                exact[i].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        chosen = np.zeros(len(model.shapes), dtype=bool)
        chosen[indices] = True
        a, b = model._pair_index[:, 0], model._pair_index[:, 1]
        all_centres = np.array([T[:3, 3] for T in transforms])
        gap = (
            np.linalg.norm(all_centres[a] - all_centres[b], axis=1)
            - model._radii[a]
            - model._radii[b]
        )
        for k in np.flatnonzero(chosen[a] & chosen[b] & (gap <= 0)):
            i, j = int(a[k]), int(b[k])
            if fcl.collide(exact[i], exact[j], request, fcl.CollisionResult()) > 0:
                contacts.append((model.shapes[i].link, model.shapes[j].link))
                contacts.append((model.shapes[j].link, model.shapes[i].link))

    unique = tuple(dict.fromkeys(contacts))
    links = tuple(sorted({c[0] for c in unique}))
    min_distance = None
    if distance and structure is not None and not unique:
        min_distance = min(
            float(
                fcl.distance(objs[i], structure.object, fcl.DistanceRequest(), fcl.DistanceResult())
            )
            for i in indices
        )
    return CollisionReport(
        collides=bool(unique), links=links, contacts=unique, min_distance=min_distance
    )


def _structure_arg(structure) -> Structure | None:
    if structure is None or isinstance(structure, Structure):
        return structure
    raise RobotError(
        f"structure must be a Structure (structure_bvh(mesh)) or None, got {type(structure).__name__}"
    )


def _margin(margin) -> float:
    margin = _scalar("margin", margin)
    if margin < 0:
        raise RobotError(f"margin must be >= 0, got {margin}")
    return margin


def in_collision(
    model: RobotModel,
    q,
    base_xy,
    yaw,
    structure: Structure | None = None,
    margin: float = 0.0,
    self_collision: bool = True,
    distance: bool = False,
) -> CollisionReport:
    """Check the whole robot at a configuration and base pose.

    Checks, in order: links below the floor (z < 0; links fixed to the base are exempt), link
    primitives against the structure's surfaces (fcl), link primitives lying inside a closed
    body of the structure (fcl sees surfaces only), and the arm against itself and the base
    (pairs :attr:`RobotModel.self_collision_pairs`: adjacent links are skipped).

    Parameters
    ----------
    model : RobotModel
    q : array_like, shape (nq,)
    base_xy : array_like, shape (2,), metres
    yaw : float, radians
    structure : Structure or None
        From :func:`structure_bvh`; None checks the floor and self-collision only.
    margin : float, metres
        Clearance demanded from the structure and the floor (primitives are inflated by it);
        self-collision uses the exact primitives.
    self_collision : bool
    distance : bool
        Also compute the smallest robot-structure distance when nothing collides (about
        1 ms per link on large meshes).

    Returns
    -------
    CollisionReport
    """
    _check_model(model)
    q = _configuration(model, q)
    T = base_transform(base_xy, yaw)
    structure = _structure_arg(structure)
    margin = _margin(margin)
    transforms = _shape_transforms(model, q, T)
    return _check(
        model,
        transforms,
        list(range(len(model.shapes))),
        structure,
        margin,
        floor=True,
        self_collision=bool(self_collision),
        distance=bool(distance),
    )


def base_in_collision(
    model: RobotModel,
    base_xy,
    yaw,
    structure: Structure,
    margin: float = 0.0,
    distance: bool = False,
) -> CollisionReport:
    """Check the base alone (the links fixed to the root: body, wheels, arm pedestal).

    Parameters are as for :func:`in_collision`; the arm's configuration does not matter.
    """
    _check_model(model)
    T = base_transform(base_xy, yaw)
    structure = _structure_arg(structure)
    margin = _margin(margin)
    transforms = _shape_transforms(model, model.home, T)
    indices = [i for i, s in enumerate(model.shapes) if s.joint == 0]
    return _check(
        model,
        transforms,
        indices,
        structure,
        margin,
        floor=False,
        self_collision=False,
        distance=bool(distance),
    )


def robot_meshes(model: RobotModel, q, base_xy, yaw) -> list[tuple[str, Any]]:
    """The robot's collision primitives as trimesh meshes in the world (for pictures).

    Returns
    -------
    list of (link name, trimesh.Trimesh)
    """
    import trimesh

    _check_model(model)
    q = _configuration(model, q)
    T = base_transform(base_xy, yaw)
    out = []
    for s, M in zip(model.shapes, _shape_transforms(model, q, T), strict=True):
        if s.kind == "box":
            mesh = trimesh.creation.box(extents=s.size)
        elif s.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=s.size[0], height=s.size[1], sections=24)
        elif s.kind == "sphere":
            mesh = trimesh.creation.icosphere(subdivisions=2, radius=s.size[0])
        else:
            mesh = trimesh.Trimesh(s.vertices, s.faces, process=False)
        mesh.apply_transform(M)
        out.append((s.link, mesh))
    return out
