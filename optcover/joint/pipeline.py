"""The joint planner end to end: bases and views chosen together, verified lazily.

Stages (each takes the previous one's typed result):

1. :func:`build_joint_pool`: candidate base poses on a grid of free floor cells
   (:mod:`optcover.bases.grid`) and the dense candidate pool (:mod:`optcover.dense`), every
   candidate reached by some base pose on the capability map (:mod:`optcover.reach`).
2. :func:`solve_joint_plan`: the joint model (:mod:`optcover.joint.problem`) with the objective's
   costs, solved and verified lazily (:class:`~optcover.joint.lazy.LazyVerification`: IK and
   collision of every chosen (base, view) pair); the route over the roadmap between the chosen bases
   (a second pass); the plan with its mission time and a lower bound whose scope is spelled out.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from ..config import options as cfg
from ..cover.problem import relative_gap
from ..floorspace.grid import BaseGrid, base_grid
from ..parallel import runs_elsewhere, timings_record
from ..plan.record import Base, Plan, Viewpoint
from .lazy import LazyVerification
from .mission_stage import Failed as _Failed
from .mission_stage import build_mission, mission_record, sight_check
from .mission_stage import reason_counts as _reason_counts
from .pairs import alike_pairs, pair_limit, pair_prefetcher, reach_model
from .polish import polish
from .problem import JointProblem, bound_status, costs_for
from .rows import RowGeneration
from .solver import JointSolver
from .verified import VerifiedPlan

log = logging.getLogger(__name__)

#: The lazy verification's repair window (the pair it checks and those started ahead), per
#: worker, on an executor that runs checks elsewhere
#: (:meth:`optcover.robot.verifier.Verifier.prefetch` with ``wait`` False): never an answer,
#: only where it is computed.
LOOKAHEAD_PER_WORKER = 3


def repair_gap(options) -> float:
    """The lazy verification's repair gap: ``joint.repair_gap`` for the ``time`` objective, 0
    for the lexicographic ones (``views``, ``bases``). A share of their cost lets one more of
    what they minimise through: 5 % of 35 views is more than a view. Measured on the bundled
    tank with ``--objective views``, seeds 0, 1, 2, 11: 36, 36, 35, 35 views at 5 %, 35, 35,
    35, 34 at 0 (in 53, 81, 85, 47 s against 88, 89, 88, 42 s)."""
    return float(options.joint.repair_gap) if options.objective == "time" else 0.0


def _workers(executor) -> int:
    return int(executor.n_workers) if runs_elsewhere(executor) else 0


def build_joint_pool(
    surface, footprint, roadmap, capmap, options, rng, caster, progress=None, executor=None
):
    """Candidate base poses and the dense pool.

    Parameters
    ----------
    surface : optcover.surface.Surface
    footprint : optcover.workspace.Footprint
    roadmap : optcover.workspace.Roadmap
    capmap : optcover.reach.CapabilityMap
    options : PlannerOptions
    rng : numpy.random.Generator
    caster : optcover.visibility.RayCaster
    progress : callable, optional
        ``progress(done, total)`` over the patches.
    executor : optcover.parallel.Executor, optional
        Where the ray casting runs (None: here).

    Returns
    -------
    grid : BaseGrid
    pool : optcover.dense.DensePool
    """
    from ..reach.tolerant import within_tolerance
    from ..robot.tolerance import parking_tolerance
    from ..views.dense_pool import build_dense_pool

    margin = options.sensor.d_max + float(capmap.max_radius)
    points = surface.points
    # only points a camera the arm can hold might see: cameras lie within d_max of their points
    low, high = capmap.z_range
    near = points[
        (points[:, 2] >= low - options.sensor.d_max) & (points[:, 2] <= high + options.sensor.d_max)
    ]
    n_yaws = 1 if capmap.yaw_invariant else options.joint.yaw_bins
    grid = base_grid(
        footprint, roadmap, options.robot.radius, near[:, :2], margin, options.joint.base_step,
        n_yaws,
    )  # fmt: skip
    if not capmap.yaw_invariant:
        log.info("the robot's reach depends on the base yaw: %d yaws per base cell", n_yaws)
    limit = pair_limit(options, caster)
    # pairs the map reaches from every pose of the parking tolerance (the verifier's question)
    reach = within_tolerance(capmap, parking_tolerance(options))
    pool = build_dense_pool(surface, grid, reach, options, rng, caster, limit, progress, executor)
    return grid, pool


def base_yaws(grid: BaseGrid, surface) -> np.ndarray:
    """Yaw of each base pose: its own where the reach depends on it, else turned towards the nearest
    inspection point (any yaw reaches the same poses then; this one faces the work)."""
    if grid.yaw_dependent or len(grid) == 0:
        return np.asarray(grid.yaw, dtype=float)
    from scipy.spatial import cKDTree

    _, idx = cKDTree(surface.points[:, :2]).query(grid.xy)
    delta = surface.points[idx, :2] - grid.xy
    return np.arctan2(delta[:, 1], delta[:, 0])


@dataclass(frozen=True)
class _Unverified:
    """The answer for a pair when the robot model is not used (``verify = False``)."""

    ok: bool = True
    failure: None = None


def solve_joint_plan(problem) -> Plan:
    """Choose, verify and route: the finished plan of the joint planner.

    Parameters
    ----------
    problem : optcover.planner.Problem
        Built with ``pipeline = "joint"`` (it holds the base grid, the capability map and the dense
        pool).

    Returns
    -------
    Plan
    """
    options = problem.options
    pool, grid, surface = problem.pool, problem.grid, problem.surface
    timings = dict(problem.timings_s)
    t0 = time.perf_counter()
    view_cost, base_cost = costs_for(options.objective, options.time_model, int(surface.n_points))
    model = JointProblem(pool.matrix, pool.reach, view_cost, base_cost)
    yaws = base_yaws(grid, surface)

    solver = JointSolver(
        options.strategy, options.objective, grid.xy, options.time_limit, options.seed,
        options.joint, options.pool.dominance_work,
    )  # fmt: skip
    # large meshes: the model over representative points, the rest covered after
    solve = RowGeneration(solver, surface.points, surface.normals, options.joint)

    verifier = problem.verifier if options.verify else None
    executor = problem.executor
    workers = _workers(executor)  # 0: every check computed here
    prefetch = lookahead = None
    if verifier is not None:
        sight = sight_check(problem)

        def check(view, base):
            return verifier.check(
                view, grid.xy[base], yaws[base], pool.positions[view], pool.directions[view],
                targets=None if sight is None else sight.targets(view),
            )  # fmt: skip

        if workers:

            def on_grid(fetch):  # pairs (view, base pose) as the prefetcher's requests
                return lambda pairs: fetch([(v, grid.xy[b], yaws[b], None) for v, b in pairs])

            prefetch = on_grid(pair_prefetcher(verifier, executor, pool, sight))
            lookahead = on_grid(pair_prefetcher(verifier, executor, pool, sight, wait=False))

    else:

        def check(view, base):
            return _Unverified()

    def nearest(view, bases):
        gap = np.linalg.norm(grid.xy[bases] - pool.positions[view, :2], axis=1)
        return np.asarray(bases)[np.argsort(gap, kind="stable")]

    alike = None
    if verifier is not None and options.joint.alike:
        alike = alike_pairs(problem.capmap, pool, grid, yaws)
    # where the checks are computed, for the lazy loop and the polish's attempts alike
    ahead = {
        "prefetch": prefetch, "lookahead": lookahead,
        "lookahead_depth": LOOKAHEAD_PER_WORKER * workers,
    }  # fmt: skip
    lazy = LazyVerification(
        model, check, solve, options.joint.max_rounds, order=nearest,
        repair_checks=options.joint.repair_checks, alike=alike, repair_gap=repair_gap(options),
        coarse=solve.coarse if solver.coarsens else None, **ahead,
    )  # fmt: skip
    builder = None
    if verifier is not None and options.mission.enabled:
        from ..mission.build import MissionBuilder

        builder = MissionBuilder(
            verifier.model, lambda: verifier.structure, options.mission, options.seed,
            verifier.options.collision_margin,
            verifier_resource=verifier.resource() if workers else None,
        )  # fmt: skip
    timings["solve_verify"] = timings["mission"] = 0.0
    resolves, mission_failed = 0, {}
    answer = None
    while True:
        if answer is None:
            result, before, refined, positions, route = _verified_answer(
                problem, lazy, solver, solve, check, nearest, alike, yaws, verifier, timings, ahead
            )
        else:
            result, refined, positions, route = answer
        if builder is None:
            mission = None
            break
        t0 = time.perf_counter()
        mission = build_mission(builder, problem, result, yaws, refined, route, executor)
        timings["mission"] += time.perf_counter() - t0
        if not mission.failed or resolves >= options.mission.max_resolves:
            break
        # a pair the mission cannot serve is forbidden like a failed IK check: solve again
        resolves += 1
        mission_failed.update(mission.failed)
        log.info(
            "mission: %d (view, base) pairs failed (%s); solving again (%d of at most %d)",
            len(mission.failed), _reason_counts(mission.failed), resolves,
            options.mission.max_resolves,
        )  # fmt: skip
        lazy.fail({pair: _Failed(reason) for pair, reason in mission.failed.items()})
        answer = _repaired(problem, lazy, result, mission.failed, yaws, verifier, timings)
        if answer is None:
            log.info("mission: no repair covers what the failed views saw; solving again")
    if mission is not None and mission.failed:
        log.warning(
            "mission: %d views still fail after %d re-solves (%s): left out of the plan",
            len(mission.failed), resolves, _reason_counts(mission.failed),
        )  # fmt: skip
    timings["total"] = sum(v for k, v in timings.items() if k not in ("total", "verify"))
    return _assemble(
        problem, result, yaws, route, timings, verifier, before, refined, solver.time_limited,
        mission_result=mission, mission_failed=mission_failed, resolves=resolves,
    )  # fmt: skip


def _verified_answer(
    problem, lazy, solver, solve, check, nearest, alike, yaws, verifier, timings, ahead
):
    """The lazy verification run (again), polished, refined and routed:
    ``(result, before, refined, positions, route)``; adds to ``timings``. ``ahead``: where the
    polish's checks are computed (:func:`~optcover.joint.polish.polish`; the lazy loop's)."""
    options = problem.options
    t0 = time.perf_counter()
    result = lazy.run()
    result = dataclasses.replace(
        result, solution=_bound_for_final(result, solver)
    )  # the bound of the model the plan answers for
    timings["solve_verify"] = timings.get("solve_verify", 0.0) + time.perf_counter() - t0
    before = (len(result.views), len(result.bases))
    # polish re-solves min-cost covers with the bases fixed, exactly: quick where stops dominate
    # the cost (time, bases); for the views order it is the hard set cover itself (measured: 410 s
    # on the bundled tank), and on a model with row generation it is neither exact nor cheap
    # (the bunny: 32-77 s for under 2 % of its objective), so it is not run there
    if (
        options.strategy == "ilp"
        and options.objective != "views"
        and options.joint.polish
        and solve.active is None
        and len(result.bases)
    ):
        t0 = time.perf_counter()
        polished = polish(
            result, check, solver.exact, options.joint.polish_rounds, order=nearest, alike=alike,
            max_drops=options.joint.polish_drops, repair_checks=options.joint.repair_checks,
            ahead=ahead,
        )  # fmt: skip
        alternative = lazy.take_alternative()
        if alternative is not None:  # a repair the loop passed over: polished too
            other = polish(
                alternative, check, solver.exact, options.joint.polish_rounds,
                order=nearest, alike=alike, max_drops=options.joint.polish_drops,
                beat=polished.problem.objective(polished.views, polished.bases),
                repair_checks=options.joint.repair_checks, ahead=ahead,
            )  # fmt: skip
            if (
                other.problem.objective(other.views, other.bases)
                < polished.problem.objective(polished.views, polished.bases) - 1e-9
            ):
                log.info("polish: the repaired answer the lazy verification passed over polishes "
                         "cheaper")  # fmt: skip
                polished = other
        # the main solve's bound and record stay; the plan uses the polished assignment
        result = dataclasses.replace(result, assignment=polished.assignment, checks=polished.checks)
        timings["polish"] = timings.get("polish", 0.0) + time.perf_counter() - t0
    refined, positions, route = _refined_and_routed(problem, result, yaws, verifier, timings)
    return result, before, refined, positions, route


def _refined_and_routed(problem, result, yaws, verifier, timings):
    """The bases of a verified answer refined and routed: ``(refined, positions, route)``; adds
    to ``timings``."""
    options, grid = problem.options, problem.grid
    refined = None
    if options.joint.refine and len(result.bases):
        refined = _refine(problem, result, yaws, verifier)
        timings["refine"] = timings.get("refine", 0.0) + refined.seconds
    if verifier is not None:
        timings["verify"] = verifier.seconds
    t0 = time.perf_counter()
    positions = (
        np.array([b.xy for b in refined.bases]).reshape(-1, 2)
        if refined is not None
        else grid.xy[result.bases]
    )
    route = _route(problem, positions)
    timings["route"] = timings.get("route", 0.0) + time.perf_counter() - t0
    return refined, positions, route


def _repaired(problem, lazy, result, failed, yaws, verifier, timings):
    """After the mission failed some pairs (``failed``, forbidden in ``lazy``): what their views
    alone saw covered again by other verified views, from the answer's bases first
    (:meth:`LazyVerification.repair`, a few checks), refined and routed: ``(result, refined,
    positions, route)``. None when the repair does not cover it, or costs more than ``1 +
    repair_gap(options)`` times the answer did: then the whole model is solved again
    (:func:`_verified_answer`). Cheap: the stops that keep their views keep their missions
    (:class:`~optcover.mission.build.MissionBuilder` caches them)."""
    if not len(result.bases):
        return None
    t0 = time.perf_counter()
    before = result.problem.cost(result.assignment)
    repaired = lazy.repair(result.assignment, result.checks, {v for v, _ in failed})
    timings["solve_verify"] = timings.get("solve_verify", 0.0) + time.perf_counter() - t0
    if repaired is None:
        return None
    result = dataclasses.replace(result, assignment=repaired[0], checks=repaired[1])
    log.info(
        "mission: repaired: %d views from %d bases serve every point (objective %.6g -> %.6g)",
        len(result.views), len(result.bases), before, result.problem.cost(result.assignment),
    )  # fmt: skip
    return (result, *_refined_and_routed(problem, result, yaws, verifier, timings))


def _members(result: VerifiedPlan, base: int) -> list:
    return sorted(v for v, b in result.assignment.items() if b == base)


def _refine(problem, result: VerifiedPlan, yaws, verifier):
    """The refinement stage (:mod:`optcover.joint.refine`) over the verified bases, in the order
    of ``result.bases``."""
    from .refine import BaseViews, refine_bases

    pool, grid = problem.pool, problem.grid
    inputs = []
    for b in result.bases:
        members = np.array(_members(result, int(b)), dtype=int)
        inputs.append(
            BaseViews(
                xy=grid.xy[b],
                yaw=float(yaws[b]),
                views=members,
                positions=pool.positions[members],
                directions=pool.directions[members],
                checks=tuple(result.checks[int(v)] for v in members),
            )  # fmt: skip
        )
    prefetch = None
    if verifier is not None:
        sight = sight_check(problem)

        def check(view, xy, yaw, q_init):
            return verifier.check(
                view, xy, yaw, pool.positions[view], pool.directions[view], q_init=q_init,
                targets=None if sight is None else sight.targets(view),
            )  # fmt: skip

        if runs_elsewhere(problem.executor):
            prefetch = pair_prefetcher(verifier, problem.executor, pool, sight)

    else:

        def check(view, xy, yaw, q_init):
            return _Unverified()

    options = problem.options.refine
    return refine_bases(
        inputs, reach_model(problem), check, problem.footprint, problem.roadmap,
        problem.options.robot.radius, options, prefetch,
    )  # fmt: skip


def _bound_for_final(result: VerifiedPlan, solver: JointSolver):
    """The last solve with a lower bound on the cost of covering what the plan covers, in the
    model the lazy verification ends with.

    The solve's own bound holds while the plan covers every point the solve had to cover (fewer
    pairs and more points only raise the optimum). When some are left out (their pairs failed in
    the last round, or the loop stopped at ``max_rounds`` with views unserved), fewer points to
    cover can cost less: the whole-model bound is computed again for the points the plan covers.
    """
    from .rows import with_rows

    sol = result.solution
    solved = np.setdiff1d(np.arange(result.problem.n_points), sol.uncoverable)
    covered = result.problem.seen(result.views)
    lost = ~covered[solved]
    stale = bool(sol.info.get("whole_bound_stale", False))
    if not lost.any() and not stale:
        return sol
    target = with_rows(result.problem, np.flatnonzero(covered))
    bound = float(solver.whole_bound(target))  # the solve's own was for other points
    log.info(
        "lower bound %.6g for the %d points the plan covers (%d the last solve covered left out%s)",
        bound, int(covered.sum()), int(lost.sum()), "; the solve's bound was stale" if stale else "",
    )  # fmt: skip
    return dataclasses.replace(sol, lower_bound=bound)


def _route(problem, positions) -> dict:
    from ..route.legs import plan_route

    return plan_route(problem.roadmap, positions)


def _assemble(
    problem,
    result: VerifiedPlan,
    yaws,
    route,
    timings,
    verifier,
    before,
    refined=None,
    time_limited: int = 0,
    mission_result=None,
    mission_failed=None,
    resolves: int = 0,
) -> Plan:
    from ..plan.assembly import coverage_record, mesh_record, points_record
    from ..route.legs import route_in_order
    from ..route.view_order import order_viewpoints
    from .refine import GRID_CELL, map_margin

    options, pool, grid, surface = problem.options, problem.pool, problem.grid, problem.surface
    bases_used = result.bases  # grid pose indices
    order = route["order"]
    reach = reach_model(problem)
    viewpoints, bases, index = [], [], {}
    for new, k in enumerate(order):
        b = int(bases_used[k])
        members = _members(result, b)
        if refined is not None:
            here = refined.bases[k]
            checks = dict(zip(members, here.checks))
            position, clearance, margin, status = here.xy, here.clearance, here.margin, here.status
        else:
            checks = {v: result.checks[v] for v in members}
            position, clearance, status = grid.xy[b], float(grid.clearance[b]), GRID_CELL
            margin = map_margin(
                reach, position, float(yaws[b]), pool.positions[members],
                pool.directions[members], problem.options.refine,
            )  # fmt: skip
        executed = {}
        if mission_result is not None:  # the mission's order and branch (failed views out)
            stop = mission_result.mission.stops[new]
            members = list(stop.views)
            executed = dict(zip(members, stop.q))
        elif verifier is not None and len(members) > 1:
            qs = np.array([checks[v].q for v in members])
            members = [members[t] for t in order_viewpoints(qs)]
        first = len(viewpoints)
        for v in members:
            extra = {"candidate": int(v)}
            if verifier is not None:
                extra["ik"] = checks[v].to_json()
            if v in executed:
                model = verifier.model
                q = model.configuration(executed[v])
                extra["ik"]["q"] = [float(x) for x in model.full_configuration(q)]
                same = np.allclose(q, checks[v].q, atol=1e-9)
                extra["ik"]["branch"] = "verified" if same else "other"
                if not same:  # the executed branch's own residual, by forward kinematics
                    p, d = verifier.camera_pose(q, position, float(yaws[b]))
                    want = pool.directions[v] / np.linalg.norm(pool.directions[v])
                    cos = float(np.clip(d @ want / np.linalg.norm(d), -1.0, 1.0))
                    extra["ik"]["position_error_m"] = float(np.linalg.norm(p - pool.positions[v]))
                    extra["ik"]["angle_error_deg"] = float(np.degrees(np.arccos(cos)))
            index[int(v)] = len(viewpoints)
            viewpoints.append(
                Viewpoint(
                    position=tuple(pool.positions[v]),
                    direction=tuple(pool.directions[v]),
                    base=new,
                    sees=tuple(pool.matrix[v].indices.tolist()),
                    seed_point=int(pool.seed_points[v]),
                    extra=extra,
                )
            )
        extra = {"status": status, "clearance_m": float(clearance), "pose": int(b)}
        if verifier is not None:
            tol = verifier.tolerance
            extra["tolerance"] = {"xy_m": float(tol[0]), "yaw_deg": float(tol[1])}
        if refined is not None:
            extra["refine"] = refined.bases[k].to_json()
        bases.append(
            Base(
                position=tuple(float(x) for x in position),
                yaw=float(yaws[b]),
                viewpoints=tuple(range(first, len(viewpoints))),
                margin=float(margin),
                extra=extra,
            )
        )
    coverage = coverage_record(surface, viewpoints, _reasons(pool, result))
    tm = options.time_model
    drive = route["length_m"] / tm.drive_speed if np.isfinite(route["length_m"]) else float("inf")
    mission = {
        "stops_s": tm.stop_s * len(bases),
        "views_s": tm.view_s * len(viewpoints),
        "drive_s": drive,
    }
    mission["time_s"] = mission["stops_s"] + mission["views_s"] + mission["drive_s"]
    if mission_result is not None:
        mission = mission_record(mission_result, index, mission, mission_failed or {}, resolves)
    sol = result.solution
    value = float(result.problem.objective(result.views, result.bases))
    claim = _claim(value, float(sol.lower_bound), sol.status)
    robot = cfg.to_dict(options.robot)
    verification = {"ik": False, "collision": False}
    if verifier is not None:
        robot.update(verifier.spec.to_json())
        from ..robot.refs import robot_files

        robot["files"] = robot_files(verifier.spec)
        verification = {
            "ik": True,
            "collision": True,
            "collision_body": verifier.collision_body(problem.executor),
            "verified": len(viewpoints),
            "rounds": result.rounds,
            "pairs_checked": result.n_checks,
            "pairs_forbidden": result.n_forbidden,
            "pairs_set_aside": result.n_set_aside,
            "failure_reasons": {
                getattr(kind, "value", "unknown" if kind is None else str(kind)): n
                for kind, n in result.failures.items()
            },
            "failure_pairs": dict(result.failure_pairs),
            "stopped_after_rounds": result.rounds if result.stopped else None,
            "before_polish": {"views": before[0], "bases": before[1]},
            "ik_checks": verifier.n_checks,
        }
    scope = {
        "scope": "candidate pool",
        "n_candidates": int(pool.n_candidates),
        "n_candidates_sampled": int(pool.n_before_dominance),
        "candidates_per_patch": int(options.pool.candidates_per_patch),
        "n_patches": int(pool.n_patches),
        "n_base_poses": int(len(grid)),
        "base_step_m": float(grid.step),
        "pairs_forbidden": int(result.n_forbidden),
        "pairs_set_aside": int(result.n_set_aside),
        "holds_for": (
            "the joint model over this candidate pool and base grid, on the capability map, less "
            "the pairs that failed verification and those set aside as alike to them; not over "
            "every camera pose or base position"
        ),
    }
    objective = {
        "name": options.objective,
        "time_model": cfg.to_dict(tm),
        "route": "second pass: planned after the bases are chosen; its drive time is not in the "
        "model's objective",
        "model_view_cost": float(result.problem.view_cost),
        "model_base_cost": float(result.problem.base_cost),
        "value": value,
        "solve_objective": float(sol.objective),
        "time_limited_solves": int(time_limited),
        **claim,
        **scope,
    }
    return Plan(
        mesh=mesh_record(surface),
        sensor=cfg.to_dict(options.sensor),
        robot=robot,
        strategy=options.strategy,
        seed=options.seed,
        cover={
            "objective": value,
            **claim,
            "solver": sol.solver,
            "time_s": float(sol.time_s),
            "n_candidates": int(pool.n_candidates),
            "n_candidates_allowed": int(len(result.problem.usable)),
            **scope,
        },
        points=points_record(surface),
        viewpoints=tuple(viewpoints),
        bases=tuple(bases),
        coverage=coverage,
        timings_s=timings_record(timings, problem.executor),
        options=cfg.to_dict(options),
        extra={
            "objective": objective,
            "mission": mission,
            "route": route_in_order(route),
            "verification": verification,
            "refine": refined.summary() if refined is not None else {"enabled": False},
            "stats": {
                "pipeline": "joint",
                "n_patches": int(pool.n_patches),
                "n_cone_samples": int(pool.n_sampled),
                "n_candidates": int(pool.n_candidates),
                "n_candidates_before_dominance": int(pool.n_before_dominance),
                "n_base_poses": int(len(grid)),
                "n_base_cells": int(grid.n_cells),
                "n_rays": int(problem.n_rays),
                "roadmap_nodes": int(len(problem.roadmap.nodes)),
                "capability_map": _capmap_summary(problem.capmap),
                "solver_info": sol.info,
            },
        },
    )


def _claim(value: float, bound: float, solve_status: str) -> dict:
    """Status, bound and gap of the plan's own objective ``value`` (not of a solve before lazy
    verification, repair or polish changed the answer): ``OPTIMAL`` only when it meets the bound."""
    status = bound_status(value, bound, solve_status, "the plan")
    return {"status": status, "lower_bound": bound, "gap": relative_gap(value, bound)}


def _capmap_summary(capmap) -> dict:
    return {
        "key": capmap.key,
        "shape": list(capmap.shape),
        "occupied_fraction": float(capmap.occupied_fraction),
        "yaw_invariant": bool(capmap.yaw_invariant),
        "max_radius_m": float(capmap.max_radius),
        "erode": int(capmap.options.erode),
        "samples": int(capmap.options.samples),  # with samples = "auto": the count it chose
    }


def _reasons(pool, result: VerifiedPlan):
    """Why each point the plan leaves unseen is uncovered."""
    from ..plan.reasons import Uncoverable

    pool_reason = dict(zip(pool.uncoverable.tolist(), pool.reasons))
    coverable = set(result.problem.coverable.tolist())
    # points some of whose views lost a pair unchecked (set aside as alike to a failed one)
    aside = np.zeros(pool.matrix.shape[1], dtype=bool)
    if result.set_aside:
        views = np.unique(np.fromiter((v for v, _ in result.set_aside), dtype=np.int64))
        aside[pool.matrix.tocsr()[views].indices] = True

    def reason(i: int) -> Uncoverable:
        if i in pool_reason:
            return pool_reason[i]
        if i not in coverable:
            return Uncoverable.SET_ASIDE if aside[i] else Uncoverable.ROBOT
        return Uncoverable.LAZY_STOPPED

    return reason
