"""Configuration of a planning run: frozen dataclasses holding parameters only.

Validation happens where the work starts (:func:`validate_options`), not in the constructors,
in the style of scikit-learn. Units are metres and degrees throughout.

Every field declares what it accepts, in one line: ``name: type = option(default, Constraint)``
(:class:`Number`, :class:`Integer`, :class:`Boolean`, :class:`Choice`, :class:`Text`,
:class:`Nested`), and a class may declare relations between its fields (``_relations``, e.g.
:class:`Smaller`). One validator, :func:`validate`, walks them; each constraint also names values it
refuses (:meth:`Constraint.invalid`), from which the tests generate a bad value for every field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from ..errors import ConfigError, unknown_option
from .constraints import (
    Boolean,
    Choice,
    Integer,
    Nested,
    Number,
    Smaller,
    Text,
    option,
)
from .relations import Calibration
from .stages import (
    CapabilityMapOptions,
    IKOptions,
    MissionOptions,
    PlacementOptions,
    PoolOptions,
    RefineOptions,
    RepairOptions,
    VerifyOptions,
)


def _strategies() -> tuple:
    from ..cover import strategies

    return strategies()


@dataclass(frozen=True)
class _JointStrategy:
    """A relation of PlannerOptions: ``time`` and ``bases`` objectives of the joint pipeline need
    the ``ilp`` strategy (the set-cover strategies solve the ``views`` order only)."""

    def check(self, obj, prefix: str = "") -> None:
        if obj.pipeline == "joint" and obj.objective != "views" and obj.strategy != "ilp":
            raise ConfigError(
                f"strategy {obj.strategy!r} solves --objective views only (fewest views, then "
                f"fewest bases); --objective {obj.objective} needs --strategy ilp"
            )


#: Largest accepted value of the count options (samples, roadmap samples, kept candidates):
#: beyond it a run exhausts memory or never ends.
MAX_COUNT = 1_000_000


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
        Full apex angle of the view cone; the smaller side of the image spans it.
    image_width, image_height : int, pixels
        The camera's image size (used by ``max_mm_per_px`` and by ``optcover simulate``).
    max_mm_per_px : float or None, millimetres per pixel
        When set, a point is seen only if the camera samples it at least this finely:
        ``d x pitch / cos(incidence) <= max_mm_per_px`` with ``d`` its distance, ``incidence``
        the angle between its normal and the direction back to the camera, and ``pitch =
        2 tan(fov / 2) / min(image_width, image_height)`` the angular pitch of the central pixel
        (the largest: this bounds the sampling distance of every pixel on the point). None (the
        default): no resolution limit. The three fields are recorded in a plan only when they
        differ from their defaults, so plans made without them are unchanged.
    """

    d_min: float = option(0.6, Number(low=0))
    d_max: float = option(2.0, Number(low=0, low_open=True))
    incidence_deg: float = option(30.0, Number(0, 90, low_open=True, high_open=True))
    fov_deg: float = option(90.0, Number(0, 180, low_open=True, high_open=True))
    image_width: int = option(640, Integer(1, 16384), omit_default=True)
    image_height: int = option(480, Integer(1, 16384), omit_default=True)
    max_mm_per_px: float | None = option(
        None, Number(low=0, low_open=True, optional=True), omit_default=True
    )

    @property
    def pixel_pitch(self) -> float:
        """Angular pitch of the central pixel, radians."""
        import math

        return (
            2.0
            * math.tan(math.radians(self.fov_deg) / 2.0)
            / min(self.image_width, self.image_height)
        )

    _relations: ClassVar[tuple] = (Smaller("d_min", "d_max"),)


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

    The defaults are the bundled robot's (``data/robots/mm_ur5e.toml``); its reach is its
    capability map.
    """

    radius: float = option(0.6, Number(low=0, low_open=True), label="robot radius")
    arm_reach: float | None = option(None, Number(low=0, low_open=True, optional=True))
    arm_base_height: float = option(0.5, Number(low=0))
    body_height: float = option(0.25, Number(low=0))
    urdf: str | None = option(None, Text("a file path (str)", optional=True), label="robot urdf")
    camera_frame: str = option("camera_optical_frame", Text("a frame name"))
    optical_axis: str = option("z", Choice(("x", "y", "z", "-x", "-y", "-z")))
    spec: str | None = option(None, Text("a file path (str)", optional=True), label="robot spec")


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
    calibrate : bool
        Solve, fit ``stop_s`` and ``view_s`` to the measured mission, solve again with them, keep
        the shorter measured mission (:mod:`optcover.joint.calibrate`; recorded only when on).
    """

    stop_s: float = option(20.0, Number(low=0, low_open=True))
    view_s: float = option(4.0, Number(low=0, low_open=True))
    drive_speed: float = option(0.5, Number(low=0, low_open=True))
    calibrate: bool = option(False, Boolean(), omit_default=True)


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
    round_gap : float
        HiGHS's relative gap for the lazy verification's solves before its first verified
        answer (all pairs verified, or a round's repair); from that answer on, ``mip_rel_gap``
        (:class:`~optcover.joint.lazy.LazyVerification`, ``coarse``; the joint MIP's only, and
        none when it is not above ``mip_rel_gap``). The early answers mostly
        fail verification, and proving each one optimal was up to half the run: the bundled
        tank with its mission, seeds 0, 1, 2, 11: 218 s in all at ``mip_rel_gap`` throughout,
        168 s with 0.03, the same total objective (``experiments/round_gap.py``). 0.06 against
        0.03: the bundled tank's objectives 440/468/464/480 against 440/488/464/484 in the same
        time, ElevatedTank (report parameters) seeds 0-4 and 11 the same plans, TIAGo on the tank
        seeds 0/1/2/11 268 s against 346 s in all (seed 11: 736 s against 732 s, the rest the
        same plans), the 1M-face bunny the same objective, its solve and verification 88.8 s
        against 97.9 s.
    neighborhood : float, metres
        On a model too large for the exact MIP, the MIP is restricted to base poses within this
        distance of a minimum base cover's bases (:mod:`optcover.joint.solver`).
    repair_checks : int
        Pair checks a lazy-verification round may spend, per view that failed, replacing the
        failed views by views the chosen bases verifiably serve (0: always solve again); the
        polish's attempts too, where only a repair of the same cost is taken.
    repair_gap : float
        A repair is taken within ``1 + repair_gap`` times the round's solve; a costlier one is the
        incumbent while the loop solves on (tank, seed 0: 552 s against 392 s; solving on: 460 s).
        The ``time`` objective's only: the lexicographic objectives take a repair only at no
        extra cost (:func:`optcover.joint.pipeline.repair_gap`).
    mip_max_nodes : int
        Branch-and-bound nodes each joint MIP (and each set-cover ILP of the joint planner) may
        explore: a work limit, so the same options give the same plan on any machine. A solve
        that reaches it keeps its incumbent with its proven bound (status ``FEASIBLE``).
        ``time_limit`` stays a wall-clock safety net above it.
    mip_work : int
        Branch-and-bound work each joint MIP may spend, in nodes times the model's nonzeros (a
        node's LP costs about that much): the solve's node limit is the least of
        ``mip_max_nodes`` and ``mip_work`` / nonzeros, at least
        :data:`optcover.joint.problem.MIN_MIP_NODES` (0: ``mip_max_nodes`` alone). A large model then stops on work well inside ``time_limit``
        on a slower machine too: TIAGo on the bundled tank (388 k nonzeros, about 60 ms a node
        here) reached a 60 s safety net at 958 nodes, which made its plan depend on the
        machine's speed; the bundled tank's solves (92 k nonzeros) stay under 300 nodes. A node
        can cost more than its nonzeros say (TIAGo's coarse solves with the mission: 0.28 s a
        node at 350 k), which is why ``time_limit`` sits well above.
    lp_bound_nnz : int
        Nonzeros of the view cover up to which its LP relaxation gives the whole model's bound on
        views (beyond: the bound of points no two views share, weaker but one pass).
    point_base_nnz : int
        Nonzeros up to which the joint MIP gets its point-base rows (point i is covered by a
        chosen base that serves some view seeing it: valid, and they tighten the relaxation).
    alike : bool
        When a pair fails verification, also forbid, unchecked, the pairs likely to fail alike
        (:func:`optcover.joint.pairs.alike_pairs`): for a reason that depends only on the camera
        pose relative to the base (IK, the robot's own links, the floor), the pairs in the same
        capability-map cell (:meth:`optcover.reach.CapabilityMap.cell_index`); for a collision with
        the structure, the same view from the base poses within one grid step.
    row_points : int
        Coverable points up to which every point is a row of the joint model; beyond, row
        generation over representative points (:mod:`optcover.joint.rows`).
    row_cell : float, metres
        Side of the patches whose hardest point is a representative row.
    row_rounds : int
        Solves again, within one call, with the points an answer left unseen added as rows,
        before the rest is covered greedily (those points stay rows for the next round of the
        lazy verification either way). Measured on the bunny (2 m): 0 plans in 100 s with a
        1310 s mission, 1 in 126 s with 1276 s.
    polish : bool
        With ``ilp`` and the ``time`` or ``bases`` objective: fix the verified bases (and each one
        left out in turn) and choose the fewest views again, exactly, keeping what lowers the
        objective (:mod:`optcover.joint.polish`). Not on a model solved by row generation (more
        than ``row_points`` coverable points), where it would be neither exact nor cheap.
    exact_pairs : int
        Base-view pairs up to which the whole joint MIP is solved (beyond: restricted to base
        poses near a minimum base cover, whose answer claims only the weaker bound of the fewest
        bases' and the fewest views' costs, the views' by their LP). ElevatedTank (the report's
        parameters, 276 faces) has 203k to 208k pairs on seeds 0-4 and 11: restricted (at the
        former 200k), its plans cost 464, 460, 500, 452, 516 and 460 s with gaps of 9.7 to
        17.1 %; whole, 460, 452, 460, 432, 464 and 456 s with gaps of 0.9 to 4.4 %, in 25 to 90 s
        a run instead of 18 to 30 s (without the mission up to 153 s). The bundled tank (1.3 M
        pairs; its whole MIP still 412 against a bound of 344 after 300 s, seed 0) and TIAGo on
        it (2.4 M) stay restricted.
    restricted_pairs : int
        Pairs a restricted model may hold before its neighbourhood is halved (HiGHS closes models
        of about this size in seconds; the bundled tank's holds 72k at 0.35 m).
    polish_drops : int
        Bases the polish tries leaving out, one at a time, the least loaded first (0: none).
    polish_rounds : int
        Most solves of each polish attempt's lazy verification (an attempt that needs more is
        dropped).
    refine : bool
        Move each chosen base off its grid cell, within ``refine.radius``, where that raises the
        position error it tolerates (reach margin on the capability map, clearance) and every one
        of its views verifies again there (:mod:`optcover.joint.refine`).
    """

    base_step: float = option(0.15, Number(low=0, low_open=True))
    yaw_bins: int = option(8, Integer(1, 360))
    max_rounds: int = option(100, Integer(1, 100_000))
    mip_rel_gap: float = option(1e-4, Number(0, 1, high_open=True))
    round_gap: float = option(0.06, Number(0, 1, high_open=True))
    neighborhood: float = option(0.35, Number(low=0, low_open=True))
    repair_checks: int = option(20, Integer(0, 1_000_000))
    repair_gap: float = option(0.05, Number(low=0))
    polish: bool = option(True, Boolean())
    polish_rounds: int = option(8, Integer(1, 100_000))
    polish_drops: int = option(8, Integer(0, 100_000))
    exact_pairs: int = option(400_000, Integer(0, 1_000_000_000))
    restricted_pairs: int = option(150_000, Integer(1, 1_000_000_000))
    mip_max_nodes: int = option(10_000, Integer(0, 1_000_000_000))
    mip_work: int = option(100_000_000, Integer(0, 10**15))
    lp_bound_nnz: int = option(3_000_000, Integer(0, 1_000_000_000))
    point_base_nnz: int = option(3_000_000, Integer(0, 1_000_000_000))
    alike: bool = option(True, Boolean())
    row_points: int = option(4000, Integer(0, 1_000_000_000))
    row_cell: float = option(0.15, Number(low=0, low_open=True))
    row_rounds: int = option(0, Integer(0, 1000))
    refine: bool = option(True, Boolean())


@dataclass(frozen=True)
class PlannerOptions:
    """Every option of a planning run.

    Attributes
    ----------
    sensor, robot :
        The camera and robot models.
    min_height, max_height : float, metres
        Allowed band of camera heights above the floor (z = 0); ``min_height >= 0`` (nothing is
        seen from below the floor).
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
    point_spacing : float or None, metres
        One inspection point per surface patch of this side and normal direction, standing for
        the patch's area (None: one per face; see :mod:`optcover.surface`).
    max_points : int or None
        Without ``point_spacing``, a mesh with more faces than this gets one inspection point per
        patch, the patch side searched for about this many patches, within 5 %
        (``plan.mesh.point_spacing_m`` says which); None: one per face, however many.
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
        Wall-clock safety net of each solve: the set cover (strategies that honour one), or the
        joint model in each round of the lazy verification; on the limit the ILP returns its
        incumbent with its proven bound (status ``TIME_LIMIT``). A plan whose solve stopped on it
        depends on the machine's speed and load (a warning says so); the joint planner's own work
        limit is ``joint.mip_max_nodes`` (and ``joint.mip_work``). 180 s: TIAGo on the bundled
        tank with its mission, seed 11, spent 60 s on 212 of a coarse solve's 285 work-limited
        nodes (0.28 s a node): a 60 s net, not the work limit, decided that plan here.
    verify : bool
        Verify every viewpoint with the robot model (Pinocchio IK, fcl collision) and repair the
        plan until all are verified. Off: the plan says its viewpoints are not verified.
    pipeline : {"joint", "sequential"}
        ``joint`` (default): bases and views chosen together on the capability map, verified
        lazily. ``sequential``: the report's path (lazy pool, set cover, clustering, placement,
        repair loop), kept for comparison.
    objective : {"time", "views", "bases"}
        What the joint planner minimises: the mission time of ``time_model``; the fewest views,
        then the fewest bases (the report's order); or the fewest bases, then views. ``time`` and
        ``bases`` need the ``ilp`` strategy.
    pool, time_model, joint, reach, mission :
        Options of the dense pool, the time model, the joint model, the capability map (the
        robot's reach model, :mod:`optcover.reach`) and the executable mission.
    ik, verification, placement, repair, refine :
        Options of the IK of each verification, the verification itself, the sequential path's base
        placement and repair loop, and the joint planner's base refinement
        (:mod:`optcover.config.stages`).
    ground : bool
        Recognise faces lying on the floor plane facing up as a scanned ground and drop them from
        the structure and from the points to cover (reported in the plan's ``mesh.ground``). Off
        (``--keep-ground``): every face is structure.
    """

    sensor: SensorModel = option(check=Nested(SensorModel), factory=SensorModel)
    robot: RobotParams = option(check=Nested(RobotParams), factory=RobotParams)
    min_height: float = option(0.1, Number(low=0))  # the floor is opaque: no camera below it
    max_height: float = option(2.0, Number())
    samples: int = option(500, Integer(1, MAX_COUNT))
    strategy: str = option("ilp", Choice(_strategies))
    seed: int = option(0, Integer(0))
    max_edge: float | None = option(None, Number(low=0, low_open=True, optional=True))
    point_spacing: float | None = option(None, Number(low=0, low_open=True, optional=True))
    max_points: int | None = option(10_000, Integer(1, optional=True))
    clearance: float = option(0.05, Number(low=0))
    roadmap_samples: int = option(3000, Integer(1, MAX_COUNT))
    roadmap_neighbors: int = option(10, Integer(1, 1_000))
    keep_per_seed: int = option(8, Integer(1, MAX_COUNT))
    max_candidates: int | None = option(None, Integer(1, optional=True))
    time_limit: float | None = option(180.0, Number(low=0, low_open=True, optional=True))
    verify: bool = option(True, Boolean())
    ground: bool = option(True, Boolean())
    pipeline: str = option("joint", Choice(("joint", "sequential")))
    objective: str = option("time", Choice(("time", "views", "bases")))
    pool: PoolOptions = option(check=Nested(PoolOptions, qualify=True), factory=PoolOptions)
    time_model: TimeModel = option(check=Nested(TimeModel, qualify=True), factory=TimeModel)
    joint: JointOptions = option(check=Nested(JointOptions, qualify=True), factory=JointOptions)
    reach: CapabilityMapOptions = option(
        check=Nested(CapabilityMapOptions, qualify=True), factory=CapabilityMapOptions
    )
    ik: IKOptions = option(
        check=Nested(IKOptions, qualify=True), factory=lambda: IKOptions(restarts=8)
    )
    verification: VerifyOptions = option(
        check=Nested(VerifyOptions, qualify=True), factory=VerifyOptions
    )
    placement: PlacementOptions = option(
        check=Nested(PlacementOptions, qualify=True),
        factory=lambda: PlacementOptions(objective="standoff"),
    )
    repair: RepairOptions = option(check=Nested(RepairOptions, qualify=True), factory=RepairOptions)
    refine: RefineOptions = option(check=Nested(RefineOptions, qualify=True), factory=RefineOptions)
    mission: MissionOptions = option(
        check=Nested(MissionOptions, qualify=True), factory=MissionOptions
    )

    _relations: ClassVar[tuple] = (
        Smaller("min_height", "max_height"),
        _JointStrategy(),
        Calibration(),
    )


def validate_sensor(sensor: SensorModel) -> None:
    """Raise :class:`ConfigError` if the sensor model is inconsistent."""
    Nested(SensorModel).check("sensor", sensor)


def validate_robot(robot: RobotParams) -> None:
    """Raise :class:`ConfigError` if the robot parameters are out of range."""
    Nested(RobotParams).check("robot", robot)


def validate_options(options: PlannerOptions) -> None:
    """Raise :class:`ConfigError` naming the first option that is out of range."""
    Nested(PlannerOptions).check("options", options)


def replace(obj, **changes):
    """``dataclasses.replace`` that names the unknown field instead of a TypeError."""
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = set(changes) - names
    if unknown:
        raise unknown_option(f"{type(obj).__name__} field", sorted(unknown)[0], names)
    return dataclasses.replace(obj, **changes)


def to_dict(obj) -> dict:
    """Nested plain-dict form of a config dataclass (for plan.json and TOML). A field declared
    with ``option(..., omit_default=True)`` is left out while it holds its default (reading
    gives the default back)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("omit_default") and f.default is not dataclasses.MISSING:
            if value == f.default:
                continue
        out[f.name] = to_dict(value) if dataclasses.is_dataclass(value) else _copy(value)
    return out


def _copy(value):
    import copy

    return copy.deepcopy(value)
