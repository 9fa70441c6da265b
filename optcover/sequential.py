"""The report's sequential path (kept for comparison): set cover of the lazy pool, complete-linkage
clustering of the chosen viewpoints, cvxpy base placement, IK/collision verification and the repair
loop, then a set cover of viewpoints by verified bases and the route.

Select it with ``pipeline = "sequential"``; the default is the joint planner (:mod:`optcover.joint`).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from . import config as cfg
from .assembly import coverage_record, mesh_record, points_record
from .bases import clustering
from .plan import Base, Plan, Viewpoint
from .reasons import PairFailure, Reason, Uncoverable, counts

log = logging.getLogger(__name__)


def solve_sequential(problem, strategy: str | None = None, *, time_limit=None) -> Plan:
    """Choose viewpoints, place and verify bases, order the route: the finished plan.

    The repair loop: solve the cover; cluster the chosen viewpoints and place a base per cluster
    (cvxpy); verify every viewpoint from its base (IK and collision, when ``options.verify``); a
    viewpoint that fails is moved to another base that serves it, else its candidate is dropped and
    the cover is solved again with the same strategy, until every viewpoint is verified or its points
    are reported uncoverable with the reason.
    """
    from . import cover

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
    homes: dict[int, tuple] = {}  # candidate -> a base pose from which it was verified
    reseeded = np.zeros(pool.matrix.shape[1], dtype=bool)
    budget = [_RESEED_CHECKS]  # robot checks left for sampling again, over all rounds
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
        layout = _place_bases(replace_pool(problem, pool), options, chosen)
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
            if builder is not None:
                pool, allowed = _reseed(builder, verifier, pool, allowed, reseeded, homes, budget)
        timings["verify"] += time.perf_counter() - t0
        if not new:
            break
        log.info("repair round %d: %d viewpoints failed, solving the cover again", rounds, len(new))
        if rounds >= _MAX_ROUNDS:
            log.warning(
                "repair loop stopped after %d rounds; failing viewpoints are left out", rounds
            )
            layout, checks = _without_failed(layout, chosen, dropped, checks)
            capped = True
            break

    if len(layout.positions) > 1:
        t0 = time.perf_counter()
        layout, checks = _fewest_bases(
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


def _reseed(builder, verifier, pool, allowed, reseeded, homes, budget):
    """Sample again, once each, around points that lost every candidate to failed robot checks.

    New candidates are kept only if the robot, standing behind them on free floor, reaches them
    without collision (:meth:`Verifier.find_base`); that pose becomes their home base.
    """
    m = pool.matrix
    alive = np.zeros(m.shape[1], dtype=bool)
    rows = np.flatnonzero(allowed)
    if len(rows):
        alive[m[rows].indices] = True
    ever = np.zeros(m.shape[1], dtype=bool)
    ever[m.indices] = True
    lost = np.flatnonzero(ever & ~alive & ~reseeded)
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
        if budget[0] - (verifier.n_checks - start) <= 0:
            log.info("repair: reseeding budget of %d robot checks spent; %d points left",
                     _RESEED_CHECKS, int((~covered[order]).sum()))  # fmt: skip
            break
        reseeded[s] = True
        for j in builder.seed(int(s), covered=covered, accept=accept, keep=2):
            covered[builder.cols[j]] = True
            homes[j] = found[tuple(builder.positions[j])]
    budget[0] -= verifier.n_checks - start
    grown = builder.pool()
    if grown.matrix.shape[0] == m.shape[0]:
        return pool, allowed
    log.info("repair: %d new verified candidates for %d points that lost theirs",
             grown.matrix.shape[0] - m.shape[0], int(reseeded.sum()))  # fmt: skip
    extra = np.ones(grown.matrix.shape[0] - m.shape[0], dtype=bool)
    # points covered only by the original pool keep their original reasons
    grown = _keep_reasons(grown, pool)
    return grown, np.concatenate([allowed, extra])


def _keep_reasons(grown, pool):
    reasons = dict(zip(pool.uncoverable.tolist(), pool.reasons))
    new = dict(zip(grown.uncoverable.tolist(), grown.reasons))
    merged = tuple(reasons.get(int(i), new[int(i)]) for i in grown.uncoverable)
    return dataclasses.replace(grown, reasons=merged)


#: Safety cap on repair rounds (each drops at least one candidate and points are reseeded once, so
#: the loop ends anyway).
_MAX_ROUNDS = 200
#: Robot checks the repair loop may spend, over all rounds, on sampling verified candidates for
#: points that lost theirs (a work limit, not a clock, so the same seed gives the same plan anywhere).
_RESEED_CHECKS = 15000
#: Rounds of the set cover of viewpoints by verified bases.
_BASE_COVER_ROUNDS = 150


@dataclass
class _Layout:
    """Bases of one round: positions, yaws, member viewpoints (indices into ``chosen``)."""

    positions: list
    yaws: list
    members: list
    statuses: list
    unreachable: list
    linkage: object
    n_clusters: int
    splits: int = 0
    merges: int = 0
    before_cover: int | None = None


def _place_bases(problem, options, chosen) -> _Layout:
    """Complete-linkage clusters (report 2.3), one cvxpy-placed base each (split when infeasible).

    Merging bases is left to :func:`_fewest_bases`, which runs once after the repair loop.
    """
    from .bases.cluster_bases import place_bases
    from .bases.footprint import as_footprint

    robot = options.robot
    positions = problem.pool.positions[chosen]
    regions = clustering.feasible_regions(positions, problem.roadmap, robot)
    distances = clustering.viewpoint_distances(positions, problem.roadmap, robot, regions)
    labels, linkage = clustering.complete_linkage(distances, 2.0 * robot.arm_reach)
    n_clusters = len(np.unique(labels))
    popts = _placement_options(options)
    obstacles = as_footprint(problem.footprint)
    result = place_bases(positions, labels, robot, obstacles, popts)
    unreachable = [
        (int(u.index), Reason(PairFailure.NO_BASE, u.reason)) for u in result.unreachable
    ]
    return _Layout(
        positions=[np.asarray(b.position, float) for b in result.bases],
        yaws=[float(b.yaw) for b in result.bases],
        members=[np.asarray(b.viewpoints, int) for b in result.bases],
        statuses=[b.status for b in result.bases],
        unreachable=unreachable, linkage=linkage, n_clusters=n_clusters, splits=int(result.splits),
    )  # fmt: skip


def _placement_options(options):
    from .bases import placement

    # standoff: the base stands back from its viewpoints, away from the structure; measured on the
    # bundled tank it leaves fewer viewpoints failing IK or collision than max_margin
    return placement.PlacementOptions(objective="standoff")


def _verifier(problem, options):
    from .verify import Verifier, robot_spec

    robot = options.robot
    spec = robot_spec(robot)
    verifier = Verifier(spec, problem.surface.mesh, seed=options.seed)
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
    _drop_empty_bases(layout)
    index = {int(i): k for k, m in enumerate(layout.members) for i in m}
    checks = {i: (index[i], kc[1]) for i, kc in checks.items()}
    return checks, failed


def _fewest_bases(problem, options, chosen, layout, checks, verifier):
    """Serve the viewpoints from as few bases as possible: a set cover of viewpoints by bases.

    Candidate bases are the placed ones and the free roadmap nodes; a base covers a viewpoint it
    reaches (and, with a verifier, that passes IK and collision checks from it: pairs that fail are
    removed and the cover solved again). The minimum is found with the ILP strategy; each group is
    then re-placed by the cvxpy program and keeps that position only if every one of its viewpoints
    still verifies there. The result is kept only if it uses fewer bases than ``layout``.
    """
    from scipy import sparse

    from . import cover
    from .bases import placement
    from .bases.footprint import as_footprint

    pool, robot = problem.pool, options.robot
    targets = pool.positions[chosen]
    member_of = {int(i): b for b, m in enumerate(layout.members) for i in m}
    nodes = problem.roadmap.nodes
    reach_nodes = clustering.arm_distances(nodes, targets, robot.arm_base_height) <= robot.arm_reach
    useful = np.flatnonzero(reach_nodes.any(axis=1))
    # one roadmap node per 0.25 m cell: candidate bases a few cm apart behave alike
    _, first = np.unique(np.floor(nodes[useful] / 0.25).astype(int), axis=0, return_index=True)
    useful = useful[np.sort(first)]
    columns = [np.asarray(x, dtype=float) for x in layout.positions] + [nodes[n] for n in useful]
    yaws = list(layout.yaws) + [0.0] * len(useful)
    reach = np.vstack([
        clustering.arm_distances(np.array(layout.positions), targets, robot.arm_base_height)
        <= robot.arm_reach,
        reach_nodes[useful],
    ])  # fmt: skip
    for c in range(len(layout.positions), len(columns)):
        yaws[c] = clustering.heading(columns[c], targets[reach[c]])
    good = {(b, i) for i, b in member_of.items()}  # verified already
    for c, i in good:  # a base serves its own viewpoints, whatever rounding says
        reach[c, i] = True
    for c in range(len(layout.positions)):
        for i in np.flatnonzero(reach[c]):
            if (c, int(i)) not in good and verifier is None:
                good.add((c, int(i)))
    alive = np.array(sorted(member_of), dtype=int)  # viewpoints still in the plan
    bad: set = set()
    settled: set = set()  # bases whose every pair has been checked
    cached = {(member_of[i], i): checks[i][1] for i in checks if i in member_of}
    best = None
    # placed bases cost a little less: among equally small covers, keep the verified ones
    costs = np.ones(len(columns))
    costs[: len(layout.positions)] = 1.0 - 1e-3
    for _ in range(_BASE_COVER_ROUNDS):
        allowed = reach.copy()
        for c, i in bad:
            allowed[c, i] = False
        result = cover.solve(
            sparse.csr_matrix(allowed[:, alive]), strategy="ilp", costs=costs, time_limit=10.0
        )
        picked = np.asarray(result.chosen, dtype=int)
        if len(result.uncoverable):
            break
        failures = []
        if verifier is not None:  # learn every pair of each picked base, so the next cover knows
            for c in picked:
                if c in settled:
                    continue
                settled.add(c)
                for i in alive[allowed[c, alive]]:
                    i = int(i)
                    if (c, i) in good:
                        continue
                    j = int(chosen[i])
                    check = verifier.check(
                        j, columns[c], yaws[c], pool.positions[j], pool.directions[j], quick=False
                    )
                    if check.ok:
                        good.add((c, i))
                        cached[(c, i)] = check
                    else:
                        failures.append((c, i))
        if failures:
            bad.update(failures)
            continue
        assign = {}
        for i in alive:
            served = [c for c in picked if allowed[c, i]]
            gaps = [
                np.linalg.norm(np.r_[columns[c], robot.arm_base_height] - targets[i])
                for c in served
            ]
            assign[int(i)] = served[int(np.argmin(gaps))]  # the largest reach margin
        best = (picked, assign)
        break
    if best is None or len(best[0]) >= len(layout.positions):
        log.info("bases: no cover by fewer than %d verified bases found", len(layout.positions))
        return layout, checks
    picked, assign = best
    new = _Layout(
        [], [], [], [], [], layout.linkage, layout.n_clusters, layout.splits, layout.merges
    )
    new_checks = {}
    popts = _placement_options(options)
    obstacles = as_footprint(problem.footprint)
    for c in picked:
        members = np.array(sorted(i for i, cc in assign.items() if cc == c), dtype=int)
        if len(members) == 0:
            continue
        position, yaw = columns[c], yaws[c]
        status = layout.statuses[c] if c < len(layout.positions) else "ROADMAP_NODE"
        group_checks = {int(i): cached.get((c, int(i))) for i in members}
        refined = placement.place_base(targets[members], robot, obstacles, options=popts)
        if refined.feasible:
            trial = {}
            for i in members:
                j = int(chosen[i])
                if verifier is None:
                    trial[int(i)] = None
                    continue
                check = verifier.check(
                    j,
                    refined.position,
                    refined.yaw,
                    pool.positions[j],
                    pool.directions[j],
                    quick=True,
                )
                if not check.ok:
                    break
                trial[int(i)] = check
            else:
                position, yaw, status = (
                    np.asarray(refined.position, float),
                    float(refined.yaw),
                    refined.status,
                )
                group_checks = trial
        b = len(new.positions)
        new.positions.append(np.asarray(position, dtype=float))
        new.yaws.append(float(yaw))
        new.members.append(members)
        new.statuses.append(status)
        if verifier is not None:
            new_checks.update({i: (b, ch) for i, ch in group_checks.items()})
    new.merges += len(layout.positions) - len(new.positions)
    new.before_cover = len(layout.positions)
    log.info(
        "bases: %d -> %d by a set cover of viewpoints by bases",
        len(layout.positions),
        len(new.positions),
    )
    return new, new_checks


def _drop_empty_bases(layout) -> None:
    keep = [k for k, m in enumerate(layout.members) if len(m)]
    for name in ("positions", "yaws", "members", "statuses"):
        values = getattr(layout, name)
        setattr(layout, name, [values[k] for k in keep])


def _without_failed(layout, chosen, dropped, checks):
    bad = {i for i, j in enumerate(chosen) if int(j) in dropped}
    layout.members = [np.array([i for i in m if i not in bad], dtype=int) for m in layout.members]
    _drop_empty_bases(layout)
    return layout, {i: c for i, c in checks.items() if i not in bad}


def _route(problem, layout) -> dict:
    from .bases.route import plan_route

    return plan_route(problem.roadmap, np.array(layout.positions).reshape(-1, 2))


def _assemble(
    problem, options, result, chosen, layout, checks, route, dropped, rounds, timings, verifier
):
    from .bases import route as routing
    from .bases.route import route_in_order

    surface, pool, robot = problem.surface, problem.pool, options.robot
    clearances = problem.footprint.clearance(np.array(layout.positions).reshape(-1, 2))
    n_bases_clustering = _report_method_bases(problem, options, chosen, layout)
    # viewpoints in execution order: bases along the route, then a joint-motion order at each base
    base_order = route["order"]
    renumber = {old: new for new, old in enumerate(base_order)}
    viewpoints, bases = [], []
    for k in base_order:
        members = [int(i) for i in layout.members[k]]
        if checks and len(members) > 1:
            qs = np.array([checks[i][1].q for i in members])
            members = [members[t] for t in routing.order_viewpoints(qs)]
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
        verification = {
            "ik": True,
            "collision": True,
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
        timings_s={k: round(v, 4) for k, v in timings.items()},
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


def _report_method_bases(problem, options, chosen, layout) -> int:
    """Bases the report's method alone would use for the plan's viewpoints (geometric only:
    complete linkage at 2 x reach, one roadmap node per cluster, splitting), for comparison."""
    kept = np.array(sorted(int(i) for m in layout.members for i in m), dtype=int)
    positions = problem.pool.positions[chosen[kept]]
    regions = clustering.feasible_regions(positions, problem.roadmap, options.robot)
    distances = clustering.viewpoint_distances(positions, problem.roadmap, options.robot, regions)
    labels, _ = clustering.complete_linkage(distances, 2.0 * options.robot.arm_reach)
    return len(clustering.choose_bases(positions, labels, problem.roadmap, options.robot, regions))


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
