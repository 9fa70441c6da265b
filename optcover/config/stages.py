"""Options of the stages: the joint planner's candidate pool, IK, the robot verification, the
sequential path's base placement and repair loop, and the joint planner's base refinement.

Declared like every option (``name: type = option(default, Constraint)``, :mod:`.constraints`),
nested in :class:`~optcover.config.options.PlannerOptions` (``verify``, ``placement``,
``repair``, ``refine``, ``pool``), validated by the one validator and recorded in
``plan.options``. The algorithms that read them are
:func:`optcover.views.dense_pool.build_dense_pool`, :func:`optcover.robot.solve_ik`,
:class:`optcover.robot.verifier.Verifier`, :func:`optcover.sequential.placement.place_base`,
:mod:`optcover.sequential.pipeline` and :func:`optcover.joint.refine.refine_bases`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .constraints import Boolean, Choice, Integer, Number, option

__all__ = [
    "PLACEMENT_OBJECTIVES",
    "IKOptions",
    "MissionOptions",
    "PlacementOptions",
    "PoolOptions",
    "RefineOptions",
    "RepairOptions",
    "VerifyOptions",
]


@dataclass(frozen=True)
class PoolOptions:
    """The dense candidate pool of the joint planner (:mod:`optcover.views.dense_pool`).

    Attributes
    ----------
    candidates_per_patch : int
        Camera poses kept per surface patch (those the capability map says some base reaches).
    patch_size : float, metres
        Side of the cubic cells that, with 26 normal bins, cut the surface into patches.
    oversample : int
        Cone samples drawn per candidate wanted (most fail a filter near the structure's top or
        the floor).
    second_round_below : int
        A point seen by fewer of the first round's candidates (of any patch) seeds a second
        round of its own (see :mod:`optcover.views.dense_pool`). With 1 (only the points none
        sees) and ``second_oversample`` 4, the pools and plans of optcover before these two
        options existed.
    second_oversample : int
        Cone samples drawn per candidate wanted in the second round, while the round draws no
        more samples in all than the first (:func:`~optcover.views.dense_pool.second_draws`).
    dominance_work : int
        About how many word operations the removal of dominated candidates may spend in all (a
        work limit, so the same pool gives the same answer on any machine): on huge pools fewer
        supersets are tried per candidate (never fewer than 8), and some dominated candidates
        stay.
    corridor : bool
        A base pose reaches a camera only if the straight segment from its shoulder (the base
        centre, ``arm_base_height`` up) to the camera misses the structure: the arm does not reach
        through it. The capability map knows nothing of the structure; this is its cheapest test
        (one ray per pair).
    """

    candidates_per_patch: int = option(96, Integer(1, 100_000))
    patch_size: float = option(0.25, Number(low=0, low_open=True))
    oversample: int = option(4, Integer(1, 1000))
    second_round_below: int = option(48, Integer(1, 100_000))
    second_oversample: int = option(80, Integer(1, 100_000))
    dominance_work: int = option(400_000_000, Integer(0, 10**15))
    corridor: bool = option(False, Boolean())


#: Objectives of a base placement (:class:`PlacementOptions`).
PLACEMENT_OBJECTIVES = ("max_margin", "standoff")


@dataclass(frozen=True)
class IKOptions:
    """Options of :func:`optcover.robot.solve_ik` (damped least squares with restarts).

    Attributes
    ----------
    max_iterations : int
        Iterations per seed.
    damping : float
        Damping ``lambda^2`` of the least-squares step ``J^T (J J^T + lambda^2 I)^-1 e``.
    step : float
        Fraction of the least-squares step taken per iteration, in (0, 1].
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

    max_iterations: int = option(150, Integer(1, 100_000))
    damping: float = option(1e-4, Number(low=0))
    step: float = option(1.0, Number(low=0, high=1, low_open=True))
    restarts: int = option(10, Integer(0, 10_000))
    position_tolerance: float = option(1e-3, Number(low=0, low_open=True))
    angle_tolerance_deg: float = option(1.0, Number(low=0, high=180, low_open=True))
    null_space_gain: float = option(0.2, Number(low=0))


@dataclass(frozen=True)
class VerifyOptions:
    """Options of the robot verification of a (base, camera pose) pair: IK (with the planner's
    ``ik`` options), then collision.

    Attributes
    ----------
    collision_margin : float, metres
        Inflate the robot's collision shapes by this much against the structure and the floor.
    screening_restarts : int
        Random IK restarts of a quick screening check (a new candidate's first look; its failure is
        never taken as a full check's answer).
    sight_lines : bool
        Fail a pair whose configuration puts a robot link between the camera and one of the
        view's points (:mod:`optcover.robot.occlusion`; the joint pipeline, and the mission's
        choice of IK branch).
    collision_faces : int or None
        A structure of more faces is tested for collision against a coarser copy of at most
        this many (vertex clustering, :func:`optcover.structure.reduce.covering_copy`), with the
        robot inflated by the copy's measured deviation from the mesh: conservative, and about
        490 bytes of collision BVH a face instead of every face's (511 MB at a million faces).
        None: always the mesh itself.
    """

    collision_margin: float = option(0.0, Number(low=0, high=1.0))
    screening_restarts: int = option(2, Integer(0, 10_000))
    sight_lines: bool = option(True, Boolean())
    collision_faces: int | None = option(300_000, Integer(1000, optional=True))


@dataclass(frozen=True)
class PlacementOptions:
    """Options of :func:`optcover.sequential.placement.place_base` and
    :func:`optcover.sequential.cluster_bases.place_bases` (the sequential path's bases).

    Attributes
    ----------
    objective : {"max_margin", "standoff"}
        ``"max_margin"`` maximises the smallest horizontal reach margin ``min_i r_i - |b - v_i,xy|``:
        the distance the base may end up off its planned spot and still reach every viewpoint (the
        optimum is >= 0 iff a base exists). ``"standoff"`` first does the same to decide
        feasibility, then minimises ``|b - p|**2`` for the preferred point ``p`` = the viewpoints'
        centroid moved ``standoff`` metres away from the structure (the base "behind" the
        viewpoints, as in the reference report), keeping a margin >= ``min_margin``. The planner
        uses ``"standoff"``: measured on the bundled tank it leaves fewer viewpoints failing IK or
        collision than ``"max_margin"``.
    standoff : float or None, metres
        Preferred distance of the base behind the viewpoints' centroid (``"standoff"`` only; None:
        half the arm reach).
    min_margin : float, metres
        Smallest acceptable horizontal reach margin; a base with less counts as infeasible.
    min_reach : float, metres
        Smallest horizontal distance from the shoulder axis to a viewpoint (``r_min``; 0 turns the
        check off). Non-convex: handled outside the convex programme by checking the answer and, if
        needed, re-solving with keep-out half-planes linearised around it.
    tolerance : float, metres
        Slack of every numerical recheck, and the step below which re-linearisation stops.
    max_iterations : int
        Re-linearisations (solves) per starting point.
    max_starts : int
        Starting points tried when the reach-only optimum is blocked by the structure.
    max_depth : int or None
        Splits deep into one cluster after which the remaining viewpoints of a failing cluster are
        placed one by one (None: no limit; splitting terminates anyway).
    reuse_problems : bool
        Solve cached parametrised (DPP) problems instead of building each one anew (the same
        answers, faster).
    """

    objective: str = option("max_margin", Choice(PLACEMENT_OBJECTIVES))
    standoff: float | None = option(None, Number(low=0, optional=True))
    min_margin: float = option(0.0, Number(low=0))
    min_reach: float = option(0.0, Number(low=0))
    tolerance: float = option(1e-6, Number(low=0, high=0.1, low_open=True))
    max_iterations: int = option(6, Integer(1, 1000))
    max_starts: int = option(3, Integer(1, 1000))
    max_depth: int | None = option(16, Integer(0, 10_000, optional=True))
    reuse_problems: bool = option(True, Boolean())


@dataclass(frozen=True)
class RepairOptions:
    """Work limits of the sequential path's repair loop (:mod:`optcover.sequential.pipeline`).

    Attributes
    ----------
    max_rounds : int
        Safety cap on repair rounds (each drops at least one candidate and points are sampled again
        once, so the loop ends anyway).
    reseed_checks : int
        Robot checks the loop may spend, over all rounds, on sampling verified candidates for points
        that lost theirs (a work limit, not a clock: the same seed gives the same plan anywhere).
    """

    max_rounds: int = option(200, Integer(1, 100_000))
    reseed_checks: int = option(15_000, Integer(0, 10_000_000))


@dataclass(frozen=True)
class RefineOptions:
    """Options of the joint planner's base refinement (:func:`optcover.joint.refine.refine_bases`;
    ``joint.refine`` turns it on or off).

    Attributes
    ----------
    radius : float, metres
        Trust region: how far off its grid cell a base may move.
    probe_step : float, metres
        Spacing of the reach probes (radial ranges and margin rings).
    margin_max : float, metres
        Largest margin probed (and largest tolerance the programme aims for).
    directions : int
        Probed positions per margin ring.
    backtracks : int
        Halvings of a move that fails a check before the base stays on its cell.
    min_gain : float, metres
        Smallest gain of tolerance worth a move.
    """

    radius: float = option(0.15, Number(low=0, low_open=True))
    probe_step: float = option(0.01, Number(low=0, low_open=True))
    margin_max: float = option(0.3, Number(low=0, low_open=True))
    directions: int = option(32, Integer(3, 3600))
    backtracks: int = option(2, Integer(0, 20))
    min_gain: float = option(0.005, Number(low=0))


@dataclass(frozen=True)
class MissionOptions:
    """The executable mission (:mod:`optcover.mission`): the views of each stop ordered, one IK
    branch chosen for each, collision-free arm motions timed under the robot's limits, and the
    parking tolerance every (base, view) pair is verified to.

    Attributes
    ----------
    enabled : bool
        Build the mission (only when the robot model verifies the plan, ``verify``).
    resolution_m : float, metres
        Largest distance any point of the robot moves between two collision checks of a motion.
    capture_s : float, seconds
        Dwell at each view (settle the arm, capture).
    settle_s : float, seconds
        Per stop: settle and localise after parking.
    base_tolerance_xy_m : float, metres
        A base parks within this distance of its goal along x and along y: a (base, view) pair
        counts only if IK and collision hold from the 8 corners of the tolerance (x, y, yaw each
        at +-) and the centre, and the stop's motions are free at all 9 poses (0 and 0: off).
    base_tolerance_yaw_deg : float, degrees
        The yaw tolerance.
    max_branches : int
        IK branches considered per view (the verified configuration first).
    branch_seeds : int
        Random IK seeds tried for more branches (a work limit).
    planner_iterations : int
        Iterations of one sampling-planner attempt (OMPL RRTConnect; a work limit).
    planner_attempts : int
        Planner attempts before a motion fails.
    rescue_iterations : int
        Iterations of one more planner attempt, from the drive pose, for a view whose every
        branch failed, before its (base, view) pair fails (and the plan is solved again without
        it); 0: none.
    planner_range_rad : float, radians
        Longest tree extension of the planner (short edges: fewer dense checks wasted on an
        edge that collides).
    order_exact_max : int
        Views up to which a stop is ordered exactly (dynamic programming).
    max_resolves : int
        Most times the plan is solved again after pairs failed in the mission (no motion, or
        not within the tolerance); what still fails then is left out, its points uncovered.
    time_step_s : float, seconds
        Sample spacing of the recorded trajectories.
    """

    enabled: bool = option(True, Boolean())
    resolution_m: float = option(0.01, Number(0, 1, low_open=True))
    capture_s: float = option(1.0, Number(low=0))
    settle_s: float = option(3.0, Number(low=0))
    base_tolerance_xy_m: float = option(0.05, Number(0, 1))
    base_tolerance_yaw_deg: float = option(3.0, Number(0, 45))
    max_branches: int = option(3, Integer(1, 64))
    branch_seeds: int = option(4, Integer(0, 10_000))
    planner_iterations: int = option(150, Integer(1, 10_000_000))
    planner_attempts: int = option(2, Integer(1, 100))
    rescue_iterations: int = option(1500, Integer(0, 10_000_000))
    planner_range_rad: float = option(1.0, Number(low=0, low_open=True))
    order_exact_max: int = option(10, Integer(0, 16))
    max_resolves: int = option(4, Integer(0, 1000))
    time_step_s: float = option(0.05, Number(0, 10, low_open=True))

    @property
    def tolerance(self) -> tuple:
        """``(xy_m, yaw_deg)``."""
        return (float(self.base_tolerance_xy_m), float(self.base_tolerance_yaw_deg))


@dataclass(frozen=True)
class CapabilityMapOptions:
    """Options of the capability map (:func:`optcover.reach.capability_map`).

    Attributes
    ----------
    samples : int or "auto"
        Joint configurations sampled (before dropping those under the floor or in the base).
        ``"auto"``: 1.5 M, doubled until the map converges (its occupied cells grow by less than
        25 % over the map of half the samples; at most 24 M; see
        :data:`optcover.reach.build.AUTO_START`), the count chosen cached with the map.
    r_step, z_step : float, metres
        Bin sizes of the horizontal distance and the height of the camera.
    angle_step_deg : float, degrees
        Largest bin of the optical axis' elevation and azimuth.
    yaw_step_deg : float, degrees
        Largest bin of the camera's bearing in the base frame (only for yaw-dependent maps).
    erode : int
        Bins of erosion in ``r`` and ``z`` (0: the map as sampled and closed).
    seed : int
        Seed of the joint samples.
    self_clear : bool
        Keep only the samples clear of self-collision and of the floor by the robot's capsules
        (:class:`optcover.robot.capsules.SelfScreen`); False: every sample clear of the floor and
        the base body by its joint origins, as the map was before.
    """

    samples: int | str = option("auto", Integer(1, 100_000_000, auto=True))
    r_step: float = option(0.04, Number(0, 1, low_open=True))
    z_step: float = option(0.04, Number(0, 1, low_open=True))
    angle_step_deg: float = option(12.0, Number(0, 90, low_open=True))
    yaw_step_deg: float = option(12.0, Number(0, 180, low_open=True))
    erode: int = option(1, Integer(0, 1_000))
    seed: int = option(0, Integer(0))
    self_clear: bool = option(True, Boolean())
