"""The report's sequential path (kept for comparison): set cover of the lazy pool, complete-linkage
clustering of the chosen viewpoints, cvxpy base placement, IK/collision verification and the repair
loop, then a set cover of viewpoints by verified bases and the route. The bases (clustering,
placement, the fewest-bases cover) are :mod:`optcover.sequential_bases`'s.

Select it with ``pipeline = "sequential"``; the default is the joint planner (:mod:`optcover.joint`).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from ..config import options as cfg
from ..parallel import timings_record
from ..plan.assembly import coverage_record, mesh_record, points_record
from ..plan.reasons import PairFailure, Reason, Uncoverable, counts
from ..plan.record import Base, Plan, Viewpoint
from .bases import cluster_and_place, drop_empty_bases, fewest_bases, report_method_bases

log = logging.getLogger(__name__)


def solve_sequential(problem, strategy: str | None = None, *, time_limit=None) -> Plan:
    """Choose viewpoints, place and verify bases, order the route: the finished plan.

    The repair loop: solve the cover; cluster the chosen viewpoints and place a base per cluster
    (cvxpy); verify every viewpoint from its base (IK and collision, when ``options.verify``); a
    viewpoint that fails is moved to another base that serves it, else its candidate is dropped and
    the cover is solved again with the same strategy, until every viewpoint is verified or its points
    are reported uncoverable with the reason.
    """
    from .. import cover

    options = problem.options
    if strategy is not None and strategy != options.strategy:
        options = cfg.replace(options, strategy=strategy)
    if time_limit is not None:
        options = cfg.replace(options, time_limit=time_limit)
    pool = problem.pool
    timings = dict(problem.timings_s)
    timings.update(cover=0.0, bases=0.0, verify=0.0)
    verifier = _verifier(problem, options) if options.verify else None
    builder = problem.builder.fork() if verifier is not None and problem.builder else None
    reseeding = (
        Reseeding(builder, verifier, pool.matrix.shape[1], options.repair.reseed_checks)
        if builder is not None
        else None
    )
    homes = reseeding.homes if reseeding is not None else {}
    allowed = np.ones(pool.matrix.shape[0], dtype=bool)
    dropped: dict[int, Reason] = {}
    rounds = 0
    capped = False
    while True:
        rounds += 1
        t0 = time.perf_counter()
        rows = np.flatnonzero(allowed)
        result = cover.solve(
            pool.matrix[rows], strategy=options.strategy, time_limit=options.time_limit,
            seed=options.seed,
        )  # fmt: skip
        chosen = rows[np.asarray(result.chosen, dtype=int)]
        timings["cover"] += time.perf_counter() - t0

        t0 = time.perf_counter()
        layout = cluster_and_place(replace_pool(problem, pool), options, chosen)
        for local, reason in layout.unreachable:
            dropped[int(chosen[local])] = reason
        timings["bases"] += time.perf_counter() - t0

        t0 = time.perf_counter()
        checks = {}
        if verifier is not None:
            checks, failed = _verify(verifier, pool, chosen, layout, homes)
            dropped.update({int(chosen[i]): why for i, why in failed.items()})
        new = [j for j in dropped if allowed[j]]
        if new:
            allowed[new] = False
            if reseeding is not None:
                pool, allowed = reseeding.run(pool, allowed)
        timings["verify"] += time.perf_counter() - t0
        if not new:
            break
        log.info("repair round %d: %d viewpoints failed, solving the cover again", rounds, len(new))
        if rounds >= options.repair.max_rounds:
            log.warning(
                "repair loop stopped after %d rounds; failing viewpoints are left out", rounds
            )
            layout, checks = _without_failed(layout, chosen, dropped, checks)
            capped = True
            break

    if len(layout.positions) > 1:
        t0 = time.perf_counter()
        layout, checks = fewest_bases(
            replace_pool(problem, pool), options, chosen, layout, checks, verifier
        )
        timings["bases"] += time.perf_counter() - t0

    t0 = time.perf_counter()
    route = _route(problem, layout)
    timings["route"] = time.perf_counter() - t0
    timings["total"] = sum(v for k, v in timings.items() if k != "total")
    problem = replace_pool(problem, pool)
    plan = _assemble(
        problem, options, result, chosen, layout, checks, route, dropped, rounds, timings, verifier
    )
    if capped:
        plan.extra["verification"]["stopped_after_rounds"] = rounds
    return plan


def replace_pool(problem, pool):
    """The problem with a grown pool (the repair loop adds verified candidates)."""
    return problem if pool is problem.pool else dataclasses.replace(problem, pool=pool)


class Reseeding:
    """Sampling again, once each, around points that lost every candidate to failed robot checks.

    New candidates are kept only if the robot, standing behind them on free floor, reaches them
    without collision (:meth:`Verifier.find_base`); that pose becomes their home base. The object
    owns what the repair loop's rounds share: which points were sampled again (each once), the home
    base of each new candidate, and the robot checks left of ``budget`` (over all rounds).
    """

    def __init__(self, builder, verifier, n_points: int, budget: int):
        self.builder = builder
        self.verifier = verifier
        self.reseeded = np.zeros(n_points, dtype=bool)
        self.homes: dict[int, tuple] = {}  # candidate -> a base pose from which it was verified
        self.budget = int(budget)
        self.total = int(budget)

    def run(self, pool, allowed):
        """The pool grown around points no allowed candidate sees any more, and the allowed mask
        extended to the new candidates (``pool, allowed`` unchanged when nothing is added)."""
        builder, verifier = self.builder, self.verifier
        m = pool.matrix
        alive = np.zeros(m.shape[1], dtype=bool)
        rows = np.flatnonzero(allowed)
        if len(rows):
            alive[m[rows].indices] = True
        ever = np.zeros(m.shape[1], dtype=bool)
        ever[m.indices] = True
        lost = np.flatnonzero(ever & ~alive & ~self.reseeded)
        if len(lost) == 0:
            return pool, allowed
        found: dict[tuple, tuple] = {}

        def accept(position, direction) -> bool:
            pose = verifier.find_base(builder.roadmap, position, direction)
            if pose is not None:
                found[tuple(position)] = pose
            return pose is not None

        covered = alive.copy()
        order = builder.rng.permutation(lost)
        start = verifier.n_checks
        for s in order:
            if covered[s]:
                continue
            if self.budget - (verifier.n_checks - start) <= 0:
                log.info("repair: reseeding budget of %d robot checks spent; %d points left",
                         self.total, int((~covered[order]).sum()))  # fmt: skip
                break
            self.reseeded[s] = True
            for j in builder.seed(int(s), covered=covered, accept=accept, keep=2):
                covered[builder.cols[j]] = True
                self.homes[j] = found[tuple(builder.positions[j])]
        self.budget -= verifier.n_checks - start
        grown = builder.pool()
        if grown.matrix.shape[0] == m.shape[0]:
            return pool, allowed
        log.info("repair: %d new verified candidates for %d points that lost theirs",
                 grown.matrix.shape[0] - m.shape[0], int(self.reseeded.sum()))  # fmt: skip
        extra = np.ones(grown.matrix.shape[0] - m.shape[0], dtype=bool)
        # points covered only by the original pool keep their original reasons
        grown = _keep_reasons(grown, pool)
        return grown, np.concatenate([allowed, extra])


def _keep_reasons(grown, pool):
    reasons = dict(zip(pool.uncoverable.tolist(), pool.reasons))
    new = dict(zip(grown.uncoverable.tolist(), grown.reasons))
    merged = tuple(reasons.get(int(i), new[int(i)]) for i in grown.uncoverable)
    return dataclasses.replace(grown, reasons=merged)


def _verifier(problem, options):
    from ..robot.derive import robot_spec
    from ..robot.tolerance import parking_tolerance
    from ..robot.verifier import Verifier

    robot = options.robot
    spec = robot_spec(robot)
    verifier = Verifier(
        spec,
        problem.surface.mesh,
        options.verification,
        seed=options.seed,
        ik_options=options.ik,
        tolerance=parking_tolerance(options),
        closed_bodies=problem.surface.closed_bodies,
    )
    model = verifier.params
    if abs(model.arm_base_height - robot.arm_base_height) > 1e-3:
        log.warning(
            "the robot model's shoulder is %.3f m high, the options say %.3f m: planning with the "
            "options; IK verifies every viewpoint", model.arm_base_height, robot.arm_base_height,
        )  # fmt: skip
    if robot.arm_reach > model.arm_reach + 1e-9:
        log.warning(
            "arm_reach %.3f m exceeds the %.3f m the robot model reaches reliably: expect viewpoints "
            "to fail IK", robot.arm_reach, model.arm_reach,
        )  # fmt: skip
    # the planner's geometry (reach, shoulder) is the options' everywhere, so plans re-check
    verifier.use_params(robot)
    verifier.footprint = problem.footprint
    return verifier


def _verify(verifier, pool, chosen, layout, homes=None):
    """IK and collision of every viewpoint from its base; a failing one tries the other bases in
    reach, nearest first, then the base pose it was verified from when it was sampled (``homes``),
    which becomes a base of its own.

    Returns the passing checks, ``{index into chosen: (base, ViewpointCheck)}``, and the reason of each
    viewpoint that no base serves, ``{index into chosen: Reason}``.
    """
    reach, height = verifier.params.arm_reach, verifier.params.arm_base_height
    checks: dict[int, tuple[int, object]] = {}
    failed: dict[int, str] = {}
    home_of = {}
    for k, members in enumerate(layout.members):
        for i in members:
            j = int(chosen[i])
            home_of[int(i)] = k
            c = verifier.check(
                j, layout.positions[k], layout.yaws[k], pool.positions[j], pool.directions[j]
            )
            if c.ok:
                checks[int(i)] = (k, c)
            else:
                failed[int(i)] = c.failure
    for i in list(failed):
        j = int(chosen[i])
        v, u = pool.positions[j], pool.directions[j]
        others = sorted(
            (k for k in range(len(layout.positions)) if k != home_of[i]),
            key=lambda k: np.linalg.norm(layout.positions[k] - v[:2]),
        )
        poses = [(layout.positions[k], layout.yaws[k], k) for k in others
                 if np.linalg.norm(np.r_[layout.positions[k], height] - v) <= reach]  # fmt: skip
        if homes and j in homes:
            poses.append((*homes[j], None))
        for xy, yaw, k in poses:
            c = verifier.check(j, xy, yaw, v, u)
            if not c.ok:
                continue
            if k is None:  # its own verified pose becomes a new base
                k = len(layout.positions)
                layout.positions.append(np.asarray(xy, dtype=float))
                layout.yaws.append(float(yaw))
                layout.members.append(np.zeros(0, dtype=int))
                layout.statuses.append("VERIFIED_POSE")
            home = home_of[i]
            layout.members[home] = layout.members[home][layout.members[home] != i]
            layout.members[k] = np.sort(np.append(layout.members[k], i))
            checks[i] = (k, c)
            del failed[i]
            break
    drop_empty_bases(layout)
    index = {int(i): k for k, m in enumerate(layout.members) for i in m}
    checks = {i: (index[i], kc[1]) for i, kc in checks.items()}
    return checks, failed


def _without_failed(layout, chosen, dropped, checks):
    bad = {i for i, j in enumerate(chosen) if int(j) in dropped}
    layout.members = [np.array([i for i in m if i not in bad], dtype=int) for m in layout.members]
    drop_empty_bases(layout)
    return layout, {i: c for i, c in checks.items() if i not in bad}


def _route(problem, layout) -> dict:
    from ..route.legs import plan_route

    return plan_route(problem.roadmap, np.array(layout.positions).reshape(-1, 2))


def _assemble(
    problem, options, result, chosen, layout, checks, route, dropped, rounds, timings, verifier
):
    from ..route.legs import route_in_order
    from ..route.view_order import order_viewpoints

    surface, pool, robot = problem.surface, problem.pool, options.robot
    clearances = problem.footprint.clearance(np.array(layout.positions).reshape(-1, 2))
    n_bases_clustering = report_method_bases(problem, options, chosen, layout)
    # viewpoints in execution order: bases along the route, then a joint-motion order at each base
    base_order = route["order"]
    renumber = {old: new for new, old in enumerate(base_order)}
    viewpoints, bases = [], []
    for k in base_order:
        members = [int(i) for i in layout.members[k]]
        if checks and len(members) > 1:
            qs = np.array([checks[i][1].q for i in members])
            members = [members[t] for t in order_viewpoints(qs)]
        first = len(viewpoints)
        for i in members:
            j = int(chosen[i])
            extra = {"candidate": j}
            if i in checks:
                extra["ik"] = checks[i][1].to_json()
            viewpoints.append(
                Viewpoint(
                    position=tuple(pool.positions[j]),
                    direction=tuple(pool.directions[j]),
                    base=renumber[k],
                    sees=tuple(pool.matrix[j].indices.tolist()),
                    seed_point=int(pool.seed_points[j]),
                    extra=extra,
                )
            )
        shoulder = np.r_[layout.positions[k], robot.arm_base_height]
        served = pool.positions[chosen[np.asarray(members, dtype=int)]]
        margin = robot.arm_reach - np.linalg.norm(served - shoulder, axis=1).max()
        bases.append(
            Base(
                position=tuple(layout.positions[k]),
                yaw=float(layout.yaws[k]),
                viewpoints=tuple(range(first, len(viewpoints))),
                margin=float(margin),
                extra={"status": layout.statuses[k], "clearance_m": float(clearances[k])},
            )
        )
    pool_reason = dict(zip(pool.uncoverable.tolist(), pool.reasons))
    seen = np.zeros(surface.n_points, dtype=bool)
    for v in viewpoints:
        seen[list(v.sees)] = True
    lost = _lost_reasons(pool, dropped, np.flatnonzero(~seen), pool_reason)
    coverage = coverage_record(
        surface, viewpoints, lambda i: pool_reason.get(i, lost.get(i, Uncoverable.NOT_COVERED))
    )
    robot = cfg.to_dict(options.robot)
    verification = {"ik": False, "collision": False}
    if verifier is not None:
        robot.update(verifier.spec.to_json())
        from ..robot.refs import robot_files

        robot["files"] = robot_files(verifier.spec)
        verification = {
            "ik": True,
            "collision": True,
            "collision_body": verifier.collision_body(),
            "verified": len(checks),
            "rounds": rounds,
            "dropped_candidates": len(dropped),
            "dropped_reasons": counts(dropped.values()),
            "ik_checks": verifier.n_checks,
        }
    elif dropped:
        verification["dropped_candidates"] = len(dropped)
        verification["dropped_reasons"] = counts(dropped.values())
    route_json = route_in_order(route)
    return Plan(
        mesh=mesh_record(surface),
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
            "n_candidates_allowed": int(pool.matrix.shape[0] - len(dropped)),
        },
        points=points_record(surface),
        viewpoints=tuple(viewpoints),
        bases=tuple(bases),
        coverage=coverage,
        timings_s=timings_record(timings, problem.executor),
        options=cfg.to_dict(options),
        extra={
            "route": route_json,
            "verification": verification,
            "stats": {
                "n_seeds": pool.n_seeds,
                "n_cone_samples": pool.n_sampled,
                "n_candidates_evaluated": pool.n_evaluated,
                "n_rays": problem.n_rays,
                "pool_capped": pool.capped,
                "roadmap_nodes": int(len(problem.roadmap.nodes)),
                "n_clusters": layout.n_clusters,
                "n_bases_clustering": n_bases_clustering,
                "placement_splits": layout.splits,
                "placement_merges": layout.merges,
                "n_bases_before_base_cover": layout.before_cover or len(layout.positions),
            },
            "linkage": None if layout.linkage is None else layout.linkage.tolist(),
        },
    )


def _lost_reasons(pool, dropped, uncoverable, pool_reason) -> dict:
    """Why points that the pool covered end up uncovered: every candidate seeing them was dropped."""
    out = {}
    if not dropped:
        return out
    m = pool.matrix.tocsc()
    for i in uncoverable:
        i = int(i)
        if i in pool_reason:
            continue
        rows = m.indices[m.indptr[i] : m.indptr[i + 1]]
        why = [dropped[int(j)] for j in rows if int(j) in dropped]
        if why and len(why) == len(rows):
            kind = (
                Uncoverable.ALL_UNREACHABLE
                if why[0].kind is PairFailure.NO_BASE
                else Uncoverable.ALL_FAILED
            )
            out[i] = Reason(kind, why[0].kind.value)
        elif why:
            out[i] = Uncoverable.REPAIR_STOPPED
    return out
