"""A robot's TOML config (:class:`RobotSpec`), its package directories and its URDF's joints.

The config names what optcover needs from a stock URDF: the camera frame and optical axis, the arm
joints, the joints to lock (at values, so the URDF stays as shipped), where ``package://`` URIs
resolve, and the link pairs whose collisions do not count. Keys are documented in the README
("Robots") and in :class:`RobotSpec`.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import logging
import math
import site
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from .._data import data_dir
from ..errors import RobotError

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

logger = logging.getLogger(__name__)

ROBOTS_DIR = data_dir() / "robots"
"""Directory of the bundled robot descriptions."""

DEFAULT_ROBOT = ROBOTS_DIR / "mm_ur5e.toml"
"""The bundled robot's config."""

AXES = {
    "x": (0, 1.0),
    "y": (1, 1.0),
    "z": (2, 1.0),
    "-x": (0, -1.0),
    "-y": (1, -1.0),
    "-z": (2, -1.0),
}
"""Optical axis name -> (column of the frame's rotation, sign)."""

_MOVABLE = ("revolute", "continuous", "prismatic")

#: Acceleration limit (rad/s^2) of a revolute or continuous arm joint when the TOML gives no
#: ``max_acceleration``: URScript's default joint acceleration for ``movej`` (1.4 rad/s^2), a
#: conservative figure for the arms of mobile manipulators.
DEFAULT_ACCELERATION = 1.4


@dataclass(frozen=True)
class RobotSpec:
    """What optcover needs to know about a robot, read from its TOML config.

    Attributes
    ----------
    urdf : pathlib.Path
        Absolute path of the URDF (the TOML gives a path relative to itself, or a
        ``package://`` URI resolved through ``package_dirs``).
    camera_frame : str
        Frame (link) of the camera; its origin is the camera's optical centre.
    optical_axis : str
        Axis of ``camera_frame`` the camera looks along: one of x, y, z, -x, -y, -z.
    arm_joints : tuple of str
        The joints IK moves (revolute, continuous or prismatic). With ``locked_joints`` they are
        exactly the movable joints of the URDF.
    base_link : str
        Root link of the URDF; its frame is on the floor at the centre of the base.
    radius : float, metres
        Radius of a disc about the base centre that contains the base footprint. Left out of
        the TOML: derived from the collision geometry (:mod:`optcover.robot.derive`), and
        ``derived`` says so.
    body_height : float, metres
        Height of the top of the base body (everything but the arm, a torso lift taken at its
        top): structure below it is an obstacle for the base. Derived when left out.
    shoulder_frame : str or None
        Frame or joint fixed to the base whose origin is the centre of a reach sphere (only the
        sphere reach model needs it); None: no sphere.
    arm_reach : float or None, metres
        Measured reach of the arm from ``shoulder_frame`` (sphere model only); None if not
        measured.
    arm_reach_method : str
        How ``arm_reach`` was measured (free text, for the record).
    home : tuple of float or None, radians or metres
        A collision-free configuration away from singularities, one value per arm joint in
        ``arm_joints`` order (an angle for continuous joints); the first IK seed. None: the
        middle of the joint limits (0 for continuous joints).
    locked_joints : tuple of (str, float)
        Movable joints held at a value (radians or metres; an angle for continuous joints):
        wheels, head, the other arm, grippers.
    package_dirs : tuple of pathlib.Path
        Directories searched, in order, for ``package://NAME/...``: those of the TOML, then the
        ones found automatically (:func:`default_package_dirs`).
    srdf : pathlib.Path or None
        SRDF whose ``disable_collisions`` pairs are not checked.
    srdf_pairs : tuple of (str, str)
        Those pairs (sorted names), restricted to links of the URDF.
    ignore_collision_pairs : tuple of (str, str)
        Link pairs from the TOML whose collisions are not checked (sorted names).
    drive_pose : tuple of float or None, radians or metres
        The arm's pose while the base drives, one value per arm joint (``arm_joints`` order);
        every stop of a mission starts and ends in it. None: ``home``. Checked when the robot
        loads: within the limits, collision-free, and every link of the arm within ``radius`` of
        the base centre (driving cannot sweep it into the structure).
    max_acceleration : tuple of float or None, rad/s^2 or m/s^2
        Acceleration limit of each arm joint (``arm_joints`` order), for timing the motions.
        None: :data:`DEFAULT_ACCELERATION` for revolute and continuous joints, and the joint's
        velocity limit per second for prismatic ones (full speed in 1 s).
    drive_speed : float, m/s
        Speed of the base along the route.
    turn_rate : float, degrees/s
        Rate of the base's turns in place.
    reach : tuple of (str, value)
        The ``[reach]`` table: options of the robot's capability map
        (:class:`optcover.config.CapabilityMapOptions` fields) that differ from the defaults,
        chosen for this robot (see :meth:`planner_options`).
    source : pathlib.Path or None
        The TOML file this spec was read from.
    auto_lock : bool
        The TOML said ``locked_joints = "auto"``: every movable joint that is not an arm joint
        is locked at a value chosen from the geometry (:func:`optcover.robot.derive.auto_locks`);
        ``locked_joints`` holds the values chosen.
    derived : tuple of (str, value)
        Keys the TOML left out and their derived values (``radius``, ``body_height``,
        ``locked_joints``), in that order: what ``optcover robot check`` prints and plans record.
    """

    urdf: Path
    camera_frame: str
    optical_axis: str
    arm_joints: tuple[str, ...]
    base_link: str
    radius: float | None
    body_height: float | None
    shoulder_frame: str | None = None
    arm_reach: float | None = None
    arm_reach_method: str = ""
    home: tuple[float, ...] | None = None
    locked_joints: tuple[tuple[str, float], ...] = ()
    package_dirs: tuple[Path, ...] = ()
    srdf: Path | None = None
    srdf_pairs: tuple[tuple[str, str], ...] = ()
    ignore_collision_pairs: tuple[tuple[str, str], ...] = ()
    reach: tuple[tuple[str, object], ...] = ()
    source: Path | None = None
    auto_lock: bool = False
    derived: tuple[tuple[str, object], ...] = ()
    drive_pose: tuple[float, ...] | None = None
    max_acceleration: tuple[float, ...] | None = None
    drive_speed: float = 0.5
    turn_rate: float = 30.0

    @property
    def locked(self) -> dict[str, float]:
        """``locked_joints`` as a dict (joint name -> value)."""
        return dict(self.locked_joints)

    def planner_options(self, options):
        """``options`` (:class:`optcover.config.PlannerOptions`) planning with this robot: its
        radius, body height, camera frame and optical axis, its map options (``[reach]``) over
        ``options.reach``, the config as ``robot.spec`` and no ``arm_reach`` limit (the capability
        map is the reach model)."""
        from ..config import options as cfg

        robot = cfg.replace(
            options.robot, radius=self.radius, body_height=self.body_height, arm_reach=None,
            camera_frame=self.camera_frame, optical_axis=self.optical_axis, urdf=None,
            spec=None if self.source is None else str(self.source),
        )  # fmt: skip
        reach = cfg.replace(options.reach, **dict(self.reach))
        return cfg.replace(options, robot=robot, reach=reach)

    @property
    def ignored_pairs(self) -> frozenset[tuple[str, str]]:
        """Every link pair (sorted names) whose collisions are not checked: TOML and SRDF."""
        return frozenset(self.ignore_collision_pairs) | frozenset(self.srdf_pairs)

    def to_json(self) -> dict:
        """The robot's description for ``plan.json`` (``plan.robot``), enough to rebuild it.

        Keys: ``spec`` (the TOML), ``urdf`` (absolute path of the file as shipped),
        ``package_dirs``, ``base_link``, ``camera_frame``, ``optical_axis``, ``arm_joints``,
        ``locked_joints`` ({name: value}, radians or metres; continuous joints as angles),
        ``srdf`` (path or null: its ``disable_collisions`` pairs are not checked) and
        ``ignore_collision_pairs`` (the TOML's pairs, [[link, link], ...]), ``drive_pose`` and
        ``max_acceleration`` (as the TOML gives them, arm_joints order, or null for the
        defaults), ``drive_speed`` (m/s) and ``turn_rate`` (deg/s); when the TOML left keys to
        derive, ``derived`` ({key: value}: ``radius``, ``body_height`` in metres,
        ``locked_joints`` {name: value}). The plan adds ``files`` beside them
        (:func:`optcover.robot.refs.robot_files`).
        """
        return {
            "spec": None if self.source is None else str(self.source),
            "urdf": str(self.urdf),
            "package_dirs": [str(d) for d in self.package_dirs],
            "base_link": self.base_link,
            "camera_frame": self.camera_frame,
            "optical_axis": self.optical_axis,
            "arm_joints": list(self.arm_joints),
            "locked_joints": {name: float(v) for name, v in self.locked_joints},
            "srdf": None if self.srdf is None else str(self.srdf),
            "ignore_collision_pairs": [list(p) for p in self.ignore_collision_pairs],
            **derived_json(self),
            "drive_pose": None if self.drive_pose is None else list(self.drive_pose),
            "max_acceleration": (
                None if self.max_acceleration is None else list(self.max_acceleration)
            ),
            "drive_speed": float(self.drive_speed),
            "turn_rate": float(self.turn_rate),
        }


_REQUIRED_KEYS = (
    "urdf",
    "camera_frame",
    "optical_axis",
    "arm_joints",
    "base_link",
)
_OPTIONAL_KEYS = (
    "radius",
    "body_height",
    "shoulder_frame",
    "arm_reach",
    "arm_reach_method",
    "home",
    "locked_joints",
    "package_dirs",
    "srdf",
    "ignore_collision_pairs",
    "reach",
    "drive_pose",
    "max_acceleration",
    "drive_speed",
    "turn_rate",
    "name",
    "description",
)


# --------------------------------------------------------------------------------------------
# package directories


def default_package_dirs() -> tuple[Path, ...]:
    """Package directories found without configuration (existing ones only, in this order).

    ``<sys.prefix>/share`` and every ``cmeel.prefix/share`` in the
    site-packages (where ``pip install example-robot-data`` puts its files), each followed by
    its ``example-robot-data/robots`` folder, so that both ``package://example-robot-data/robots/
    tiago_description/...`` (the URIs inside those URDFs) and ``package://tiago_description/...``
    resolve.
    """
    shares: list[Path] = []
    roots = [Path(sys.prefix)]
    try:
        sites = [*site.getsitepackages(), site.getusersitepackages()]
    except AttributeError:  # pragma: no cover - virtualenv's old site module
        sites = []
    for s in sites:
        roots.append(Path(s) / "cmeel.prefix")
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        roots.append(Path(str(dist.locate_file("cmeel.prefix"))))
    except importlib.metadata.PackageNotFoundError:
        pass
    for root in roots:
        shares.append(root / "share")
    out: list[Path] = []
    for share in shares:
        for d in (share, share / "example-robot-data" / "robots"):
            if d.is_dir():
                d = d.resolve()
                if d not in out:
                    out.append(d)
    return tuple(out)


def resolve_uri(uri: str, package_dirs, relative_to: Path, what: str) -> Path:
    """The file a URDF or config names: ``package://NAME/rest``, ``file://path`` or a path.

    Parameters
    ----------
    uri : str
    package_dirs : sequence of Path
        Searched in order for ``NAME/rest``.
    relative_to : Path
        Directory of relative paths.
    what : str
        What is being resolved, for the error message.

    Raises
    ------
    RobotError
        A ``package://`` URI whose package is in none of ``package_dirs``.
    """
    if uri.startswith("package://"):
        rest = uri[len("package://") :]
        package = rest.split("/", 1)[0]
        for d in package_dirs:
            if (Path(d) / package).is_dir():
                return (Path(d) / rest).resolve()
        dirs = ", ".join(str(d) for d in package_dirs) or "none"
        raise RobotError(
            f"{what} {uri!r}: package {package!r} not found in the package dirs ({dirs}); "
            "install it (e.g. pip install example-robot-data) or set package_dirs"
        )
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    if "://" in uri:
        raise RobotError(f"{what} {uri!r}: only package://, file:// and plain paths are supported")
    path = Path(uri).expanduser()
    if not path.is_absolute():
        path = relative_to / path
    return path.resolve()


# --------------------------------------------------------------------------------------------
# reading the TOML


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


def _joint_list(where: str, key: str, value, n: int, positive: bool = False):
    """One number per arm joint (a list of ``n``), or None when the key is absent."""
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != n:
        raise RobotError(
            f"{where}: {key} must be a list of {n} values, one per arm joint, got {value!r}"
        )
    return tuple(_number(where, key, v, positive=positive) for v in value)


def _string(where: str, key: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise RobotError(f"{where}: {key} must be a non-empty string, got {value!r}")
    return value


def _names(where: str, key: str, value) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(j, str) for j in value):
        raise RobotError(f"{where}: {key} must be a non-empty list of names, got {value!r}")
    if len(set(value)) != len(value):
        raise RobotError(f"{where}: {key} names something twice: {value!r}")
    return tuple(value)


def _read_toml(path: Path) -> dict:
    where = str(path)
    if not path.is_file():
        raise RobotError(f"robot config not found: {where}")
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{where}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise RobotError(f"{where}: not a text (TOML) file") from None
    except OSError as exc:
        raise RobotError(f"{where}: cannot read: {exc}") from None


def _package_dirs(where: str, raw: dict, toml_dir: Path) -> tuple[Path, ...]:
    given = raw.get("package_dirs", [])
    if not isinstance(given, list) or not all(isinstance(d, str) and d for d in given):
        raise RobotError(f"{where}: package_dirs must be a list of directories, got {given!r}")
    dirs = []
    for d in given:
        path = Path(d).expanduser()
        path = (path if path.is_absolute() else toml_dir / path).resolve()
        if not path.is_dir():
            raise RobotError(f"{where}: package dir {d!r} is not a directory ({path})")
        dirs.append(path)
    for d in default_package_dirs():
        if d not in dirs:
            dirs.append(d)
    return tuple(dirs)


def _pairs(where: str, raw: dict) -> tuple[tuple[str, str], ...]:
    given = raw.get("ignore_collision_pairs", [])
    ok = isinstance(given, list) and all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) and n for n in p)
        for p in given
    )
    if not ok:
        raise RobotError(
            f"{where}: ignore_collision_pairs must be a list of [link, link] pairs, got {given!r}"
        )
    return tuple(dict.fromkeys(tuple(sorted(p)) for p in given))


def _reach(where: str, raw: dict) -> tuple[tuple[str, object], ...]:
    """The ``[reach]`` table, each value checked as its CapabilityMapOptions field."""
    from ..config.constraints import validate
    from ..config.stages import CapabilityMapOptions
    from ..errors import ConfigError

    given = raw.get("reach", {})
    if not isinstance(given, dict):
        raise RobotError(f"{where}: reach must be a table of capability map options, got {given!r}")
    fields = [f.name for f in dataclasses.fields(CapabilityMapOptions)]
    for key in given:
        if key not in fields:
            raise RobotError(f"{where}: unknown key {key!r} in [reach]; valid: {', '.join(fields)}")
    try:
        validate(CapabilityMapOptions(**given), prefix="reach.")
    except ConfigError as exc:
        raise RobotError(f"{where}: {exc}") from None
    return tuple(sorted(given.items()))


def read_robot_spec(path: str | Path | None = None) -> RobotSpec:
    """Read a robot's TOML config and check it against its URDF, as written: what it leaves out
    (``radius``, ``body_height``, ``locked_joints = "auto"``) stays unset; :func:`optcover.robot
    .derive.load_robot_spec` derives it from the geometry.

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
        type, a package, the URDF or the SRDF is missing or unreadable, a named frame, link or
        joint is not in the URDF, or a movable joint is neither an arm joint nor locked.
    """
    path = DEFAULT_ROBOT if path is None else Path(path)
    where = str(path)
    raw = _read_toml(path)
    unknown = sorted(set(raw) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        valid = ", ".join(_REQUIRED_KEYS + _OPTIONAL_KEYS)
        raise RobotError(f"{where}: unknown key {unknown[0]!r}; valid: {valid}")
    for key in _REQUIRED_KEYS:
        if key not in raw:
            raise RobotError(f"{where}: missing key {key!r}")
    toml_dir = path.resolve().parent

    package_dirs = _package_dirs(where, raw, toml_dir)
    urdf = resolve_uri(_string(where, "urdf", raw["urdf"]), package_dirs, toml_dir, "urdf")
    optical_axis = _string(where, "optical_axis", raw["optical_axis"])
    if optical_axis not in AXES:
        raise RobotError(
            f"{where}: optical_axis must be one of x, y, z, -x, -y, -z; got {optical_axis!r}"
        )
    joints = _names(where, "arm_joints", raw["arm_joints"])

    locked, auto_lock = _locked_joints(where, raw)
    both = sorted(set(joints) & {k for k, _ in locked})
    if both:
        raise RobotError(f"{where}: joint {both[0]!r} is both an arm joint and locked")

    shoulder = raw.get("shoulder_frame")
    if shoulder is not None:
        shoulder = _string(where, "shoulder_frame", shoulder)
    arm_reach = raw.get("arm_reach")
    if arm_reach is not None:
        arm_reach = _number(where, "arm_reach", arm_reach, positive=True)
    home = _joint_list(where, "home", raw.get("home"), len(joints))
    drive_pose = _joint_list(where, "drive_pose", raw.get("drive_pose"), len(joints))
    accel = _joint_list(where, "max_acceleration", raw.get("max_acceleration"), len(joints), True)
    drive_speed = _number(where, "drive_speed", raw.get("drive_speed", 0.5), positive=True)
    turn_rate = _number(where, "turn_rate", raw.get("turn_rate", 30.0), positive=True)
    method = raw.get("arm_reach_method", "")
    if not isinstance(method, str):
        raise RobotError(f"{where}: arm_reach_method must be a string, got {method!r}")
    srdf = raw.get("srdf")
    if srdf is not None:
        srdf = resolve_uri(_string(where, "srdf", srdf), package_dirs, toml_dir, "srdf")

    spec = RobotSpec(
        urdf=urdf,
        camera_frame=_string(where, "camera_frame", raw["camera_frame"]),
        optical_axis=optical_axis,
        arm_joints=joints,
        base_link=_string(where, "base_link", raw["base_link"]),
        radius=_optional_number(where, raw, "radius", positive=True),
        body_height=_optional_number(where, raw, "body_height", nonnegative=True),
        shoulder_frame=shoulder,
        arm_reach=arm_reach,
        arm_reach_method=method,
        home=home,
        locked_joints=locked,
        package_dirs=package_dirs,
        srdf=srdf,
        ignore_collision_pairs=_pairs(where, raw),
        reach=_reach(where, raw),
        source=path.resolve(),
        auto_lock=auto_lock,
        drive_pose=drive_pose,
        max_acceleration=accel,
        drive_speed=drive_speed,
        turn_rate=turn_rate,
    )
    return _check_against_urdf(spec, where)


# --------------------------------------------------------------------------------------------
# the URDF and SRDF as text


def read_xml(path: Path, root_tag: str, what: str) -> ET.Element:
    """Parse an XML file (URDF, SRDF) and check its root element.

    Raises
    ------
    RobotError
        Missing file, invalid XML or another root element.
    """
    if not path.is_file():
        raise RobotError(f"{what} not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise RobotError(f"{path}: not valid XML: {exc}") from None
    if root.tag != root_tag:
        raise RobotError(f"{path}: root element is <{root.tag}>, expected <{root_tag}>")
    return root


def _limits(joint: ET.Element) -> tuple[float, float] | None:
    limit = joint.find("limit")
    if limit is None:
        return None
    try:
        return float(limit.get("lower", "0")), float(limit.get("upper", "0"))
    except ValueError:
        return None


def _check_against_urdf(spec: RobotSpec, where: str) -> RobotSpec:
    """Check the names of ``spec`` against its URDF; returns it with the SRDF's pairs read."""
    name = spec.urdf.name
    root = read_xml(spec.urdf, "robot", "URDF")
    links = {e.get("name") for e in root.findall("link")}
    joints = {e.get("name"): e for e in root.findall("joint")}
    children = {j.find("child").get("link") for j in joints.values() if j.find("child") is not None}
    roots = sorted(links - children)
    if spec.base_link not in links:
        raise RobotError(f"{where}: base_link {spec.base_link!r} is not a link of {name}")
    if roots != [spec.base_link]:
        raise RobotError(
            f"{where}: base_link {spec.base_link!r} must be the root link of {name}; "
            f"its root links are {roots}"
        )
    if spec.camera_frame not in links:
        raise RobotError(f"{where}: camera_frame {spec.camera_frame!r} is not a link of {name}")
    if spec.shoulder_frame is not None and not (
        spec.shoulder_frame in links or spec.shoulder_frame in joints
    ):
        raise RobotError(
            f"{where}: shoulder_frame {spec.shoulder_frame!r} is neither a link nor a joint of "
            f"{name}"
        )
    for role, names in (("arm joint", spec.arm_joints), ("locked joint", spec.locked)):
        for joint in names:
            if joint not in joints:
                raise RobotError(f"{where}: {role} {joint!r} is not a joint of {name}")
            kind = joints[joint].get("type")
            if kind not in _MOVABLE:
                raise RobotError(
                    f"{where}: {role} {joint!r} has type {kind!r}; {role}s must be revolute, "
                    "continuous or prismatic"
                )
    for joint, value in spec.locked_joints:
        kind = joints[joint].get("type")
        limits = _limits(joints[joint]) if kind != "continuous" else None
        if limits is not None and not limits[0] - 1e-9 <= value <= limits[1] + 1e-9:
            raise RobotError(
                f"{where}: locked joint {joint!r} = {value} is outside its limits "
                f"[{limits[0]}, {limits[1]}]"
            )
    movable = sorted(n for n, j in joints.items() if j.get("type") not in ("fixed", None))
    unsupported = [n for n in movable if joints[n].get("type") not in _MOVABLE]
    if unsupported:
        n = unsupported[0]
        raise RobotError(
            f"{where}: joint {n!r} of {name} has type {joints[n].get('type')!r}; only revolute, "
            "continuous, prismatic and fixed joints are supported (the base moves as a rigid body)"
        )
    free = [n for n in movable if n not in spec.arm_joints and n not in spec.locked]
    if free and not spec.auto_lock:
        raise RobotError(
            f"{where}: {len(free)} movable joint(s) of {name} are neither arm joints nor locked: "
            f"{', '.join(free)}; add them to locked_joints = {{name = value}}, or say "
            'locked_joints = "auto"'
        )
    for pair in spec.ignore_collision_pairs:
        for link in pair:
            if link not in links:
                raise RobotError(
                    f"{where}: ignore_collision_pairs names {link!r}, not a link of {name}"
                )
    srdf_pairs = () if spec.srdf is None else read_srdf_pairs(spec.srdf, links)
    return dataclasses.replace(spec, srdf_pairs=srdf_pairs)


def read_srdf_pairs(srdf: Path, links) -> tuple[tuple[str, str], ...]:
    """The ``disable_collisions`` pairs of an SRDF (sorted names) whose links are in ``links``.

    Raises
    ------
    RobotError
        The file is missing or not an SRDF, or a ``disable_collisions`` lacks a link name.
    """
    root = read_xml(srdf, "robot", "SRDF")
    pairs, skipped = [], 0
    for e in root.iter("disable_collisions"):
        a, b = e.get("link1"), e.get("link2")
        if not a or not b:
            raise RobotError(f"{srdf}: a <disable_collisions> lacks link1 or link2")
        if a in links and b in links:
            pairs.append(tuple(sorted((a, b))))
        else:
            skipped += 1
    if skipped:
        logger.debug("%s: %d disable_collisions pairs name links not in the URDF", srdf, skipped)
    return tuple(dict.fromkeys(pairs))


# --------------------------------------------------------------------------------------------
# keys a minimal TOML may leave out: radius, body_height, locked_joints = "auto"


def _optional_number(where: str, raw: dict, key: str, **kw) -> float | None:
    """``raw[key]`` checked as a number, or None when the TOML leaves it out (derived later)."""
    return None if key not in raw else _number(where, key, raw[key], **kw)


def _locked_joints(where: str, raw: dict) -> tuple[tuple[tuple[str, float], ...], bool]:
    """The ``locked_joints`` table as ``((name, value), ...)``, and whether it said ``"auto"``."""
    locked = raw.get("locked_joints", {})
    if locked == "auto":
        return (), True
    if not isinstance(locked, dict):
        raise RobotError(
            f'{where}: locked_joints must be a table {{joint = value}} or "auto", got {locked!r}'
        )
    return tuple(
        (str(k), _number(where, f"locked_joints.{k}", v)) for k, v in locked.items()
    ), False


def derived_json(spec: RobotSpec) -> dict:
    """``{"derived": {key: value}}`` for :meth:`RobotSpec.to_json` ({} when nothing was)."""
    if not spec.derived:
        return {}
    out = {}
    for key, value in spec.derived:
        if key == "locked_joints":
            out[key] = {n: float(v) for n, v in value}
        elif key == "drive_pose":
            out[key] = [float(v) for v in value]
        else:
            out[key] = float(value)
    return {"derived": out}
