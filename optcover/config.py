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
from .reach import CapabilityMapOptions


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
    arm_reach : float or None, metres
        An optional extra limit on top of the capability map (the reach model): no camera farther
        than this from the shoulder. None: the map alone. The sequential pipeline needs a reach
        sphere and uses the robot config's measured ``arm_reach`` when this is None.
    arm_base_height : float, metres
        Height of the arm's shoulder above the floor (the centre of the ``arm_reach`` sphere).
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
    arm_reach: float | None = None
    arm_base_height: float = 0.5
    body_height: float = 0.25
    urdf: str | None = None
    camera_frame: str = "camera_optical_frame"
    optical_axis: str = "z"
    spec: str | None = None


@dataclass(frozen=True)
class PoolOptions:
    """The dense candidate pool of the joint planner (:mod:`optcover.dense`).

    Attributes
    ----------
    candidates_per_patch : int
        Camera poses kept per surface patch (those the capability map says some base reaches).
    patch_size : float, metres
        Side of the cubic cells that, with 26 normal bins, cut the surface into patches.
    """

    candidates_per_patch: int = 96
    patch_size: float = 0.25


@dataclass(frozen=True)
class TimeModel:
    """Mission time of a plan: the objective ``time`` and the plan's ``mission`` figures.

    ``time = stop_s * bases + view_s * views + route length / drive_speed``. The joint model weighs
    the first two terms; the route is planned after the bases are chosen (a second pass) and its
    drive time added.

    Attributes
    ----------
    stop_s : float, seconds
        One base stop: drive in, settle, localise, unfold the arm.
    view_s : float, seconds
        One view: move the arm there, settle, capture.
    drive_speed : float, m/s
        Base speed along the roadmap.
    """

    stop_s: float = 20.0
    view_s: float = 4.0
    drive_speed: float = 0.5


@dataclass(frozen=True)
class JointOptions:
    """The joint choice of bases and views (:mod:`optcover.joint`).

    Attributes
    ----------
    base_step : float, metres
        Spacing of the grid of candidate base cells.
    yaw_bins : int
        Base yaws per cell when the robot's reach depends on the base yaw.
    max_rounds : int
        Most solves of the lazy verification loop.
    mip_rel_gap : float
        HiGHS's relative gap tolerance for the joint ILP.
    neighborhood : float, metres
        On a model too large for the exact MIP, the MIP is restricted to base poses within this
        distance of a minimum base cover's bases (:mod:`optcover.joint.solver`).
    """

    base_step: float = 0.15
    yaw_bins: int = 8
    max_rounds: int = 100
    mip_rel_gap: float = 1e-4
    neighborhood: float = 0.35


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
        Time limit of each solve: the set cover (strategies that honour one), or the joint model
        in each round of the lazy verification; on the limit the ILP returns its incumbent with
        its proven bound.
    verify : bool
        Verify every viewpoint with the robot model (Pinocchio IK, fcl collision) and repair the
        plan until all are verified. Off: the plan says its viewpoints are not verified.
    pipeline : {"joint", "sequential"}
        ``joint`` (default): bases and views chosen together on the capability map, verified
        lazily. ``sequential``: the report's path (lazy pool, set cover, clustering, placement,
        repair loop), kept for comparison.
    objective : {"time", "views", "bases"}
        What the joint planner minimises: the mission time of ``time_model``; the fewest views,
        then the fewest bases (the report's order); or the fewest bases, then views.
    pool, time_model, joint, reach :
        Options of the dense pool, the time model, the joint model and the capability map (the
        robot's reach model, :mod:`optcover.reach`).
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
    time_limit: float | None = 10.0
    verify: bool = True
    pipeline: str = "joint"
    objective: str = "time"
    pool: PoolOptions = field(default_factory=PoolOptions)
    time_model: TimeModel = field(default_factory=TimeModel)
    joint: JointOptions = field(default_factory=JointOptions)
    reach: CapabilityMapOptions = field(default_factory=CapabilityMapOptions)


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
    if robot.arm_reach is not None:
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
    if not _is_int(options.seed) or options.seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {options.seed!r}")
    validate_joint(options)


PIPELINES = ("joint", "sequential")
OBJECTIVES = ("time", "views", "bases")


def _count(name: str, value, most: int) -> None:
    if not _is_int(value) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    if value > most:
        raise ConfigError(f"{name} must be at most {most}, got {value}")


def validate_joint(options: PlannerOptions) -> None:
    """Raise :class:`ConfigError` naming the first joint-planner option out of range."""
    if options.pipeline not in PIPELINES:
        raise ConfigError(f"pipeline must be one of {', '.join(PIPELINES)}; got {options.pipeline!r}")
    if options.objective not in OBJECTIVES:
        raise ConfigError(
            f"objective must be one of {', '.join(OBJECTIVES)}; got {options.objective!r}"
        )
    for name, kind in (("pool", PoolOptions), ("time_model", TimeModel), ("joint", JointOptions)):
        if not isinstance(getattr(options, name), kind):
            raise ConfigError(f"{name} must be a {kind.__name__}, got {getattr(options, name)!r}")
    pool, tm, joint = options.pool, options.time_model, options.joint
    _count("pool.candidates_per_patch", pool.candidates_per_patch, 100_000)
    _positive("pool.patch_size", pool.patch_size)
    _positive("time_model.stop_s", tm.stop_s)
    _positive("time_model.view_s", tm.view_s)
    _positive("time_model.drive_speed", tm.drive_speed)
    _positive("joint.base_step", joint.base_step)
    _count("joint.yaw_bins", joint.yaw_bins, 360)
    _count("joint.max_rounds", joint.max_rounds, 100_000)
    _positive("joint.neighborhood", joint.neighborhood)
    gap = _finite("joint.mip_rel_gap", joint.mip_rel_gap)
    if not 0 <= gap < 1:
        raise ConfigError(f"joint.mip_rel_gap must lie in [0, 1), got {gap}")
    if (
        options.pipeline == "joint"
        and options.objective != "views"
        and options.strategy not in ("ilp",)
    ):
        raise ConfigError(
            f"strategy {options.strategy!r} solves --objective views only (fewest views, then "
            f"fewest bases); --objective {options.objective} needs --strategy ilp"
        )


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
