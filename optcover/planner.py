"""The planner end to end: mesh in, plan out (report Algorithm 2, with a choice of set cover).

Stages: load and validate the surface; free floor space (footprint and roadmap); the candidate pool
and its visibility matrix; the set cover; clustering of the chosen viewpoints into bases. Every stage
is timed. :func:`build_problem` stops after the visibility matrix, so several strategies can solve the
same matrix (:func:`solve_problem`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._data import data_dir
from .config import options as cfg
from .errors import ConfigError

if TYPE_CHECKING:  # annotations only: each stage is imported where it runs
    from .floorspace.footprint import Footprint
    from .floorspace.grid import BaseGrid
    from .floorspace.roadmap import Roadmap
    from .reach.capmap import CapabilityMap
    from .robot.verifier import Verifier
    from .structure.surface import Surface
    from .views.dense_pool import DensePool
    from .views.lazy_pool import CandidatePool
from .floorspace.footprint import footprint
from .floorspace.roadmap import build_roadmap
from .plan.record import Plan
from .structure.surface import load_surface
from .views.lazy_pool import PoolBuilder
from .views.visibility import RayCaster

log = logging.getLogger(__name__)

DATA = data_dir()


def default_mesh_path() -> Path:
    """The bundled elevated tank, ``data/tank.stl``."""
    path = DATA / "tank.stl"
    if not path.exists():
        raise ConfigError(
            f"the bundled tank {path} is missing: install optcover from its repository "
            "(pip install -e .) or run data/make_tank.py"
        )
    return path


@dataclass(frozen=True)
class SequentialInput:
    """What the report's sequential path reads (:func:`optcover.sequential.solve_sequential`):
    the structure, the free floor and the lazy candidate pool with its visibility matrix.

    Attributes
    ----------
    surface : Surface
    footprint : Footprint
    roadmap : Roadmap
    pool : CandidatePool
    builder : PoolBuilder
        What grew the pool (the repair loop grows a fork of it).
    options : PlannerOptions
    timings_s : dict
        Seconds per stage so far.
    n_rays : int
        Occlusion rays cast while building the pool.
    executor : Executor or None
        Where the heavy stages run (None: in this process); it never changes the plan and is not
        an option (the plan records it under ``timings_s["execution"]``).
    """

    surface: Surface
    footprint: Footprint
    roadmap: Roadmap
    pool: CandidatePool
    builder: PoolBuilder
    options: cfg.PlannerOptions
    timings_s: dict = field(default_factory=dict)
    n_rays: int = 0
    executor: object = None


@dataclass(frozen=True)
class JointInput:
    """What the joint planner reads (:func:`optcover.joint.pipeline.solve_joint_plan`): the
    structure, the free floor, the base grid, the capability map, the dense pool and the robot's
    verifier.

    Attributes
    ----------
    surface : Surface
    footprint : Footprint
    roadmap : Roadmap
    pool : DensePool
    grid : BaseGrid
        Candidate base poses.
    capmap : CapabilityMap
        The reach model.
    verifier : Verifier or None
        The robot model checking (base, view) pairs (None without ``options.verify``).
    options : PlannerOptions
    timings_s : dict
    n_rays : int
    executor : Executor or None
        Where the heavy stages run (None: in this process); it never changes the plan and is not
        an option (the plan records it under ``timings_s["execution"]``).
    """

    surface: Surface
    footprint: Footprint
    roadmap: Roadmap
    pool: DensePool
    grid: BaseGrid
    capmap: CapabilityMap
    verifier: Verifier | None
    options: cfg.PlannerOptions
    timings_s: dict = field(default_factory=dict)
    n_rays: int = 0
    executor: object = None


#: Everything up to the visibility matrix, shared by every set-cover strategy: one pipeline's input.
Problem = SequentialInput | JointInput


def build_problem(
    source=None,
    options: cfg.PlannerOptions | None = None,
    *,
    scale: float = 1.0,
    progress=None,
    caster=None,
    executor=None,
) -> Problem:
    """Load the structure, build the free space and the candidate pool with its visibility matrix.

    Parameters
    ----------
    source : str, Path, trimesh.Trimesh or None
        Mesh file or in-memory mesh (None: the bundled tank).
    options : PlannerOptions
    scale : float
        Factor applied to the mesh's vertices (0.001 for a file in millimetres).
    progress : callable, optional
        ``progress(stage, done, total)``, called as the candidate pool grows.
    caster : callable, optional
        ``caster(mesh) -> RayCaster``, to use a configured ray caster (benchmarks record rays).
    executor : optcover.parallel.Executor, optional
        Where the pool's ray casting, the map's samples and (later) the pair checks and the
        refinement run: ``optcover.parallel.make_executor(workers=2)`` for two local Dask workers.
        None: here. The plan is the same on any executor.

    Returns
    -------
    Problem
    """
    options = options or cfg.PlannerOptions()
    cfg.validate_options(options)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if source is None:
        source = default_mesh_path()
    where = {"path": source} if isinstance(source, (str, Path)) else {"mesh": source}
    surface = load_surface(
        **where, scale=scale, max_edge=options.max_edge, ground=options.ground,
        point_spacing=options.point_spacing, max_points=options.max_points,
    )  # fmt: skip
    _check_size(surface, options)
    timings["load"] = time.perf_counter() - t0
    rng = np.random.default_rng(options.seed)

    robot = options.robot
    joint = options.pipeline == "joint"
    capmap = verifier = None
    if joint:
        t0 = time.perf_counter()
        capmap, verifier = _robot(surface, options, progress, executor)
        timings["capability_map"] = time.perf_counter() - t0
        reach = float(capmap.max_radius)
    else:
        if robot.arm_reach is None:  # the sequential path needs a reach sphere: the measured one
            robot = cfg.replace(robot, arm_reach=_measured_reach(options))
            options = cfg.replace(options, robot=robot)
        reach = robot.arm_reach
    t0 = time.perf_counter()
    fp = footprint(surface.mesh, robot.body_height)
    roadmap = build_roadmap(
        surface.mesh, fp, robot.radius, options.sensor.d_max + reach, options.roadmap_samples, rng,
        neighbors=options.roadmap_neighbors,
    )  # fmt: skip
    timings["roadmap"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    caster = caster(surface.mesh) if callable(caster) else RayCaster(surface.mesh)
    report = None if progress is None else (lambda done, total: progress("candidates", done, total))
    if joint:
        from .joint.pipeline import build_joint_pool

        grid, pool = build_joint_pool(
            surface, fp, roadmap, capmap, options, rng, caster, report, executor
        )
        timings["candidates"] = time.perf_counter() - t0
        return JointInput(
            surface, fp, roadmap, pool, grid, capmap, verifier, options, timings, caster.n_rays,
            executor,
        )  # fmt: skip
    builder = PoolBuilder(surface, roadmap, options, rng, caster)
    pool = builder.run(report)
    timings["candidates"] = time.perf_counter() - t0
    return SequentialInput(
        surface, fp, roadmap, pool, builder, options, timings, caster.n_rays, executor
    )


def _robot(surface, options, progress, executor=None):
    """The capability map of the options' robot, and its verifier when ``options.verify``."""
    from .parallel import runs_elsewhere
    from .reach.build import capability_map
    from .robot import RobotModel
    from .robot.derive import robot_spec
    from .robot.tolerance import parking_tolerance
    from .robot.verifier import Verifier

    spec = robot_spec(options.robot)
    report = None if progress is None else (lambda done, total: progress("reach map", done, total))
    if options.verify:
        verifier = Verifier(
            spec,
            surface.mesh,
            options.verification,
            seed=options.seed,
            ik_options=options.ik,
            tolerance=parking_tolerance(options),
            drive=options.mission.enabled,
            closed_bodies=surface.closed_bodies,
        )
        model = verifier.model
    else:
        verifier, model = None, RobotModel.from_spec(spec)
    capmap = capability_map(model, options.reach, progress=report, executor=executor)
    if verifier is not None and runs_elsewhere(executor):
        from .robot.verifier_tasks import warm_verifier

        # the workers build their verifier while the roadmap and the pool run here (after the
        # map, whose samples, when it is not cached, are the workers' own tasks)
        executor.warm(warm_verifier, {"verifier": verifier.resource()})
    return capmap, verifier


def _measured_reach(options) -> float:
    from .robot import robot_params
    from .robot.derive import robot_spec

    return float(robot_params(robot_spec(options.robot)).arm_reach)


def _check_size(surface, options) -> None:
    """Warn when the structure's size makes no sense for the robot (wrong units, say)."""
    size = surface.size
    reach = (options.robot.arm_reach or 1.0) + options.sensor.d_max  # about an arm's length
    if size > 100 * reach:
        log.warning(
            "the structure is %.0f m across, %.0fx the robot's reach: is the mesh in millimetres? "
            "pass --scale 0.001",
            size, size / reach,
        )  # fmt: skip
    elif size < 0.01 * reach:
        log.warning(
            "the structure is only %.3g m across for a robot reaching %.2f m: is the mesh in another "
            "unit? pass --scale",
            size, reach,
        )  # fmt: skip


def solve_problem(problem: Problem, strategy: str | None = None, *, time_limit=None) -> Plan:
    """Choose bases and viewpoints, verify them, order the route: the finished plan.

    ``options.pipeline`` picks the joint planner (:func:`optcover.joint.pipeline.solve_joint_plan`,
    the default) or the report's sequential path (:func:`optcover.sequential.solve_sequential`).
    With ``options.time_model.calibrate`` the joint planner solves twice, the second time with
    ``stop_s`` and ``view_s`` fitted to the first plan's measured mission, and keeps the shorter
    measured mission (:func:`optcover.joint.calibrate.solve_calibrated`). ``strategy`` and
    ``time_limit`` override the options'.
    """
    options = problem.options
    changes = {}
    if strategy is not None and strategy != options.strategy:
        changes["strategy"] = strategy
    if time_limit is not None:
        changes["time_limit"] = time_limit
    if changes:
        options = cfg.replace(options, **changes)
        cfg.validate_options(options)
        problem = dataclasses.replace(problem, options=options)
    if options.pipeline == "sequential":
        from .sequential.pipeline import solve_sequential

        return solve_sequential(problem)
    if options.time_model.calibrate:
        from .joint.calibrate import solve_calibrated

        return solve_calibrated(problem)
    from .joint.pipeline import solve_joint_plan

    return solve_joint_plan(problem)


def plan(
    source=None,
    options: cfg.PlannerOptions | None = None,
    *,
    scale: float = 1.0,
    progress=None,
    executor=None,
):
    """Plan the inspection of a structure.

    Parameters
    ----------
    source : str, Path, trimesh.Trimesh or None
        Mesh file or mesh (None: the bundled tank).
    options : PlannerOptions, optional
    scale : float
        Factor applied to the mesh's vertices.
    progress : callable, optional
        ``progress(stage, done, total)``.
    executor : optcover.parallel.Executor, optional
        Where the heavy stages run (see :func:`build_problem`); the caller closes it. The plan is
        the same on any executor; ``plan.timings_s["execution"]`` says which ran it.

    Returns
    -------
    Plan
    """
    problem = build_problem(source, options, scale=scale, progress=progress, executor=executor)
    return solve_problem(problem)
