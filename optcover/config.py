"""Configuration of a planning run: frozen dataclasses holding parameters only.

Validation happens where the work starts (:func:`validate_options`), not in the constructors,
in the style of scikit-learn. Units are metres and degrees throughout.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class SensorModel:
    """The camera's view model.

    A point ``p`` with unit normal ``n`` is seen from a camera at ``c`` looking along unit ``u`` iff
    ``d_min <= |p - c| <= d_max``, ``angle(u, p - c) <= fov_deg / 2``,
    ``angle(n, c - p) <= incidence_deg`` and the segment ``c -> p`` crosses no face before ``p``.

    Attributes
    ----------
    d_min, d_max : float, metres
        Range of distances at which the camera resolves the surface.
    incidence_deg : float, degrees
        Largest angle between a surface normal and the direction back to the camera.
    fov_deg : float, degrees
        Full apex angle of the view cone.
    """

    d_min: float = 0.6
    d_max: float = 2.0
    incidence_deg: float = 30.0
    fov_deg: float = 90.0


@dataclass(frozen=True)
class RobotParams:
    """The robot as the planner sees it.

    Attributes
    ----------
    radius : float, metres
        Radius of a disc that contains the base footprint; the base centre stays at least this
        far from the structure's footprint.
    arm_reach : float, metres
        Largest distance from the arm's shoulder to a camera position the arm reaches.
    arm_base_height : float, metres
        Height of the arm's shoulder above the floor (the centre of the reach sphere).
    body_height : float, metres
        Height of the base body: parts of the structure below it are obstacles for the base.
    urdf : str or None
        Path of the robot's URDF (None: the bundled robot, or no robot model at all).
    camera_frame : str
        Name of the camera frame in the URDF.
    optical_axis : str
        Axis of ``camera_frame`` the camera looks along (``"z"``).
    spec : str or None
        Path of the robot's config TOML (``data/robots/*.toml``; None: the bundled robot).

    The defaults are the bundled robot's (``data/robots/mm_ur5e.toml``): reach measured by IK,
    shoulder height from its URDF.
    """

    radius: float = 0.6
    arm_reach: float = 0.92
    arm_base_height: float = 0.5
    body_height: float = 0.25
    urdf: str | None = None
    camera_frame: str = "camera_optical_frame"
    optical_axis: str = "z"
    spec: str | None = None


@dataclass(frozen=True)
class PlannerOptions:
    """Every option of a planning run.

    Attributes
    ----------
    sensor, robot :
        The camera and robot models.
    min_height, max_height : float, metres
        Allowed band of camera heights above the floor (z = 0).
    samples : int
        ``mu``: candidate viewpoints sampled in the clipped cone of each seed point.
    strategy : str
        Name of the set-cover strategy (see :func:`optcover.cover.strategies`): ``ilp`` (exact,
        HiGHS; the default: it proved the optimum in under 0.5 s on every benchmark mesh),
        ``lp`` (LP relaxation and rounding), ``greedy`` (lazy classic greedy with pruning) or
        ``greedy_random`` (the report's algorithm).
    seed : int
        Seed of the ``numpy.random.Generator`` behind every random choice.
    max_edge : float or None, metres
        Subdivide the mesh until no edge is longer than this before taking inspection points.
    clearance : float, metres
        A candidate closer than this to the surface is dropped.
    roadmap_samples : int
        Floor samples of the probabilistic roadmap.
    roadmap_neighbors : int
        Neighbours each roadmap sample tries to connect to.
    keep_per_seed : int
        Candidates kept in the pool from each seed point's ``samples``: the best by new coverage.
    max_candidates : int or None
        Cap on the candidate pool (None: no cap); reaching it is logged.
    time_limit : float or None, seconds
        Time limit of the set-cover solver (strategies that honour one); on the limit the ILP
        returns its incumbent (never worse than greedy) with its proven bound.
    verify : bool
        Verify every viewpoint with the robot model (Pinocchio IK, fcl collision) and repair the
        plan until all are verified. Off: the plan says its viewpoints are not verified.
    ground : bool
        Recognise faces lying on the floor plane facing up as a scanned ground and drop them from
        the structure and from the points to cover (reported in the plan's ``mesh.ground``). Off
        (``--keep-ground``): every face is structure.
    """

    sensor: SensorModel = field(default_factory=SensorModel)
    robot: RobotParams = field(default_factory=RobotParams)
    min_height: float = 0.1
    max_height: float = 2.0
    samples: int = 500
    strategy: str = "ilp"
    seed: int = 0
    max_edge: float | None = None
    clearance: float = 0.05
    roadmap_samples: int = 3000
    roadmap_neighbors: int = 10
    keep_per_seed: int = 8
    max_candidates: int | None = None
    time_limit: float | None = 60.0
    verify: bool = True
    ground: bool = True


#: Largest accepted value of each count option: beyond these a run exhausts memory or never ends.
MAX_COUNTS = {
    "samples": 1_000_000,
    "roadmap_samples": 1_000_000,
    "roadmap_neighbors": 1_000,
    "keep_per_seed": 1_000_000,
}


def _is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _finite(name: str, value) -> float:
    # a string or a bool is no number here, even when float() would convert it: the option would
    # keep its non-numeric value and fail far from here
    if isinstance(value, (bool, str)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value}")
    return value


def _positive(name: str, value) -> float:
    value = _finite(name, value)
    if value <= 0:
        raise ConfigError(f"{name} must be positive, got {value}")
    return value


def validate_sensor(sensor: SensorModel) -> None:
    """Raise :class:`ConfigError` if the sensor model is inconsistent."""
    d_min = _finite("d_min", sensor.d_min)
    d_max = _positive("d_max", sensor.d_max)
    if d_min < 0:
        raise ConfigError(f"d_min must be >= 0, got {d_min}")
    if d_min >= d_max:
        raise ConfigError(f"d_min ({d_min}) must be smaller than d_max ({d_max})")
    inc = _finite("incidence_deg", sensor.incidence_deg)
    if not 0 < inc < 90:
        raise ConfigError(f"incidence_deg must lie in (0, 90), got {inc}")
    fov = _finite("fov_deg", sensor.fov_deg)
    if not 0 < fov < 180:
        raise ConfigError(f"fov_deg must lie in (0, 180), got {fov}")


def validate_robot(robot: RobotParams) -> None:
    """Raise :class:`ConfigError` if the robot parameters are out of range."""
    _positive("robot radius", robot.radius)
    _positive("arm_reach", robot.arm_reach)
    h = _finite("arm_base_height", robot.arm_base_height)
    if h < 0:
        raise ConfigError(f"arm_base_height must be >= 0, got {h}")
    b = _finite("body_height", robot.body_height)
    if b < 0:
        raise ConfigError(f"body_height must be >= 0, got {b}")
    for name in ("urdf", "spec"):
        value = getattr(robot, name)
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"robot {name} must be a file path (str) or None, got {value!r}")
    if not isinstance(robot.camera_frame, str) or not robot.camera_frame:
        raise ConfigError(f"camera_frame must be a frame name, got {robot.camera_frame!r}")
    if not isinstance(robot.optical_axis, str) or robot.optical_axis not in (
        "x", "y", "z", "-x", "-y", "-z"
    ):  # fmt: skip
        raise ConfigError(
            f"optical_axis must be one of x, y, z, -x, -y, -z; got {robot.optical_axis!r}"
        )


def validate_options(options: PlannerOptions) -> None:
    """Raise :class:`ConfigError` naming the first option that is out of range."""
    if not isinstance(options, PlannerOptions):
        raise ConfigError(f"options must be PlannerOptions, got {type(options).__name__}")
    if not isinstance(options.sensor, SensorModel):
        raise ConfigError(f"sensor must be a SensorModel, got {type(options.sensor).__name__}")
    if not isinstance(options.robot, RobotParams):
        raise ConfigError(f"robot must be RobotParams, got {type(options.robot).__name__}")
    validate_sensor(options.sensor)
    validate_robot(options.robot)
    lo = _finite("min_height", options.min_height)
    hi = _finite("max_height", options.max_height)
    if lo >= hi:
        raise ConfigError(f"min_height ({lo}) must be smaller than max_height ({hi})")
    if not isinstance(options.strategy, str):
        raise ConfigError(f"strategy must be a strategy name, got {options.strategy!r}")
    for name, most in MAX_COUNTS.items():
        value = getattr(options, name)
        if not _is_int(value) or value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if value > most:
            raise ConfigError(f"{name} must be at most {most}, got {value}")
    if options.max_candidates is not None and (
        not _is_int(options.max_candidates) or options.max_candidates < 1
    ):
        raise ConfigError(
            f"max_candidates must be a positive integer or None, got {options.max_candidates!r}"
        )
    if options.max_edge is not None:
        _positive("max_edge", options.max_edge)
    c = _finite("clearance", options.clearance)
    if c < 0:
        raise ConfigError(f"clearance must be >= 0, got {c}")
    if options.time_limit is not None:
        _positive("time_limit", options.time_limit)
    if not isinstance(options.verify, (bool, np.bool_)):
        raise ConfigError(f"verify must be true or false, got {options.verify!r}")
    if not isinstance(options.ground, (bool, np.bool_)):
        raise ConfigError(f"ground must be true or false, got {options.ground!r}")
    if not _is_int(options.seed) or options.seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {options.seed!r}")


def replace(obj, **changes):
    """``dataclasses.replace`` that names the unknown field instead of a TypeError."""
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = set(changes) - names
    if unknown:
        from .errors import unknown_option

        raise unknown_option(f"{type(obj).__name__} field", sorted(unknown)[0], names)
    return dataclasses.replace(obj, **changes)


def to_dict(obj) -> dict:
    """Nested plain-dict form of a config dataclass (for plan.json and TOML)."""
    return dataclasses.asdict(obj)
