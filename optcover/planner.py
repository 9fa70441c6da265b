"""The planner end to end: mesh in, plan out (report Algorithm 2, with a choice of set cover).

Stages: load and validate the surface; free floor space (footprint and roadmap); the candidate pool
and its visibility matrix; the set cover; clustering of the chosen viewpoints into bases. Every stage
is timed. :func:`build_problem` stops after the visibility matrix, so several strategies can solve the
same matrix (:func:`solve_problem`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import config as cfg
from .bases import clustering
from .errors import ConfigError, SolverError
from .plan import Base, Plan, Viewpoint
from .sampling import build_pool
from .surface import load_surface
from .visibility import RayCaster
from .workspace import build_roadmap, footprint

log = logging.getLogger(__name__)

DATA = Path(__file__).resolve().parents[1] / "data"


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
class Problem:
    """Everything up to the visibility matrix, shared by every set-cover strategy.

    Attributes
    ----------
    surface : optcover.surface.Surface
    footprint : optcover.workspace.Footprint
    roadmap : optcover.workspace.Roadmap
    pool : optcover.sampling.CandidatePool
    options : PlannerOptions
    timings_s : dict
        Seconds per stage so far.
    n_rays : int
        Occlusion rays cast while building the pool.
    """

    surface: object
    footprint: object
    roadmap: object
    pool: object
    options: cfg.PlannerOptions
    timings_s: dict = field(default_factory=dict)
    n_rays: int = 0


def build_problem(
    source=None,
    options: cfg.PlannerOptions | None = None,
    *,
    scale: float = 1.0,
    progress=None,
    caster=None,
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
    if isinstance(source, (str, Path)):
        surface = load_surface(source, scale=scale, max_edge=options.max_edge)
    else:
        surface = load_surface(mesh=source, scale=scale, max_edge=options.max_edge)
    _check_size(surface, options)
    timings["load"] = time.perf_counter() - t0
    rng = np.random.default_rng(options.seed)

    t0 = time.perf_counter()
    robot = options.robot
    fp = footprint(surface.mesh, robot.body_height)
    margin = options.sensor.d_max + robot.arm_reach
    roadmap = build_roadmap(
        surface.mesh, fp, robot.radius, margin, options.roadmap_samples, rng,
        neighbors=options.roadmap_neighbors,
    )  # fmt: skip
    timings["roadmap"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    caster = caster(surface.mesh) if callable(caster) else RayCaster(surface.mesh)
    report = None if progress is None else (lambda done, total: progress("candidates", done, total))
    pool = build_pool(surface, roadmap, options, rng, caster=caster, progress=report)
    timings["candidates"] = time.perf_counter() - t0
    return Problem(surface, fp, roadmap, pool, options, timings, caster.n_rays)


def _check_size(surface, options) -> None:
    """Warn when the structure's size makes no sense for the robot (wrong units, say)."""
    size = surface.size
    reach = options.robot.arm_reach + options.sensor.d_max
    if size > 500 * reach:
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
    """Choose viewpoints with a set-cover strategy and place bases: the finished plan."""
    from . import cover

    options = problem.options
    if strategy is not None and strategy != options.strategy:
        options = cfg.replace(options, strategy=strategy)
    if time_limit is not None:
        options = cfg.replace(options, time_limit=time_limit)
    pool = problem.pool
    timings = dict(problem.timings_s)

    t0 = time.perf_counter()
    result = cover.solve(
        pool.matrix, strategy=options.strategy, time_limit=options.time_limit, seed=options.seed
    )
    chosen = np.asarray(result.chosen, dtype=int)
    seen = np.zeros(pool.matrix.shape[1], dtype=bool)
    if len(chosen):
        seen[pool.matrix[chosen].indices] = True
    coverable = np.ones_like(seen)
    coverable[pool.uncoverable] = False
    if (coverable & ~seen).any():
        raise SolverError(
            f"strategy {options.strategy!r} returned a non-cover: "
            f"{int((coverable & ~seen).sum())} coverable points unseen"
        )
    timings["cover"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    positions = pool.positions[chosen]
    regions = clustering.feasible_regions(positions, problem.roadmap, options.robot)
    distances = clustering.viewpoint_distances(positions, problem.roadmap, options.robot, regions)
    labels, linkage = clustering.complete_linkage(distances, 2.0 * options.robot.arm_reach)
    choices = clustering.choose_bases(positions, labels, problem.roadmap, options.robot, regions)
    timings["bases"] = time.perf_counter() - t0
    timings["total"] = sum(v for k, v in timings.items() if k != "total")

    base_of = np.full(len(chosen), -1)
    for k, choice in enumerate(choices):
        base_of[choice.viewpoints] = k
    viewpoints = tuple(
        Viewpoint(
            position=tuple(pool.positions[j]),
            direction=tuple(pool.directions[j]),
            base=int(base_of[i]),
            sees=tuple(pool.matrix[j].indices.tolist()),
            seed_point=int(pool.seed_points[j]),
            extra={"candidate": int(j)},
        )
        for i, j in enumerate(chosen)
    )
    bases = tuple(
        Base(tuple(c.position), c.yaw, tuple(int(i) for i in c.viewpoints), c.margin)
        for c in choices
    )
    return _assemble(problem, options, result, viewpoints, bases, seen, timings, linkage)


def _assemble(problem, options, result, viewpoints, bases, seen, timings, linkage) -> Plan:
    surface, pool = problem.surface, problem.pool
    areas = surface.areas
    total_area = float(areas.sum())
    robot = cfg.to_dict(options.robot)
    plan = Plan(
        mesh={
            "path": surface.path,
            "n_faces": int(len(surface.mesh.faces) + 0),
            "sha256": surface.sha256,
            "scale": surface.scale,
            "watertight": bool(surface.mesh.is_watertight),
        },
        sensor=cfg.to_dict(options.sensor),
        robot=robot,
        strategy=options.strategy,
        seed=options.seed,
        cover={
            "status": result.status,
            "objective": float(result.objective),
            "lower_bound": float(result.lower_bound),
            "gap": float(result.gap),
            "solver": result.solver,
            "time_s": float(result.time_s),
            "n_candidates": int(pool.matrix.shape[0]),
        },
        points={
            "positions": surface.points,
            "normals": surface.normals,
            "face": surface.source_face,
            "area": areas,
        },
        viewpoints=viewpoints,
        bases=bases,
        coverage={
            "n_points": int(surface.n_points),
            "covered": int(seen.sum()),
            "uncoverable": pool.uncoverable,
            "uncoverable_reason": list(pool.reasons),
            "area_fraction": float(areas[seen].sum() / total_area) if total_area > 0 else 1.0,
        },
        timings_s={k: round(v, 4) for k, v in timings.items()},
        options=cfg.to_dict(options),
        extra={
            "stats": {
                "n_seeds": pool.n_seeds,
                "n_cone_samples": pool.n_sampled,
                "n_candidates_evaluated": pool.n_evaluated,
                "n_rays": problem.n_rays,
                "pool_capped": pool.capped,
                "roadmap_nodes": int(len(problem.roadmap.nodes)),
            },
            "linkage": None if linkage is None else linkage.tolist(),
        },
    )
    return plan


def plan(
    source=None, options: cfg.PlannerOptions | None = None, *, scale: float = 1.0, progress=None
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

    Returns
    -------
    Plan
    """
    problem = build_problem(source, options, scale=scale, progress=progress)
    return solve_problem(problem)
