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

import numpy as np

from . import config as cfg
from ._data import data_dir
from .bases import clustering
from .errors import ConfigError
from .plan import Base, Plan, Viewpoint
from .sampling import PoolBuilder
from .surface import load_surface
from .visibility import RayCaster
from .workspace import build_roadmap, footprint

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
    builder : optcover.sampling.PoolBuilder
        What grew the pool (the repair loop grows a fork of it).
    """

    surface: object
    footprint: object
    roadmap: object
    pool: object
    options: cfg.PlannerOptions
    timings_s: dict = field(default_factory=dict)
    n_rays: int = 0
    builder: object = None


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
    where = {"path": source} if isinstance(source, (str, Path)) else {"mesh": source}
    surface = load_surface(**where, scale=scale, max_edge=options.max_edge, ground=options.ground)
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
    builder = PoolBuilder(surface, roadmap, options, rng, caster)
    pool = builder.run(report)
    timings["candidates"] = time.perf_counter() - t0
    return Problem(surface, fp, roadmap, pool, options, timings, caster.n_rays, builder)


def _check_size(surface, options) -> None:
    """Warn when the structure's size makes no sense for the robot (wrong units, say)."""
    size = surface.size
    reach = options.robot.arm_reach + options.sensor.d_max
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
    dropped: dict[int, str] = {}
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


def replace_pool(problem: Problem, pool) -> Problem:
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
    from .bases import placement

    robot = options.robot
    positions = problem.pool.positions[chosen]
    regions = clustering.feasible_regions(positions, problem.roadmap, robot)
    distances = clustering.viewpoint_distances(positions, problem.roadmap, robot, regions)
    labels, linkage = clustering.complete_linkage(distances, 2.0 * robot.arm_reach)
    n_clusters = len(np.unique(labels))
    popts = _placement_options(options)
    obstacles = placement.as_footprint(problem.footprint)
    result = placement.place_bases(positions, labels, robot, obstacles, popts)
    unreachable = [
        (int(u.index), f"no base position reaches it ({u.reason})") for u in result.unreachable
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
    from .robot import load_robot_spec
    from .verify import Verifier

    robot = options.robot
    spec = load_robot_spec(robot.spec)
    for name, given, model in (
        ("urdf", robot.urdf and str(Path(robot.urdf).resolve()), str(spec.urdf)),
        ("camera_frame", robot.camera_frame, spec.camera_frame),
        ("optical_axis", robot.optical_axis, spec.optical_axis),
    ):
        if given and given != model:
            raise ConfigError(
                f"robot {name} {given!r} differs from the robot config's {model!r}: choose the robot "
                "with --robot TOML (robot.spec), which names its URDF, camera frame and optical axis"
            )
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
    viewpoint that no base serves, ``{index into chosen: reason}``.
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
                failed[int(i)] = c.reason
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
    obstacles = placement.as_footprint(problem.footprint)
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
    """Base order (open tour over roadmap distances, 2-opt) and the floor path through them."""
    from .bases import route as routing
    from .errors import OptcoverError

    n = len(layout.positions)
    if n == 0:
        return {"order": [], "path": [], "length_m": 0.0, "legs": [], "complete": True}
    lengths, paths = problem.roadmap.pairwise_routes(np.array(layout.positions))
    try:
        order, length = routing.tour(lengths)
        complete = True
    except OptcoverError as exc:
        log.warning("route: %s", exc)
        order, length, complete = list(range(n)), float("inf"), False
    order = [int(k) for k in order]
    legs, path = [], [layout.positions[order[0]]]
    for a, b in zip(order[:-1], order[1:]):
        key = (min(a, b), max(a, b))
        leg = paths.get(key)
        if leg is None:
            legs.append({"from": a, "to": b, "length_m": None, "path": []})
            continue
        leg = leg if a < b else leg[::-1]
        legs.append({"from": a, "to": b, "length_m": float(lengths[a, b]), "path": leg})
        path.extend(leg[1:])
    return {
        "order": order,
        "path": np.array(path),
        "length_m": float(length),
        "legs": legs,
        "complete": complete,
    }


def _assemble(
    problem, options, result, chosen, layout, checks, route, dropped, rounds, timings, verifier
):
    from .bases import route as routing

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
    seen = np.zeros(surface.n_points, dtype=bool)
    for v in viewpoints:
        seen[list(v.sees)] = True
    uncoverable = np.flatnonzero(~seen)
    pool_reason = dict(zip(pool.uncoverable.tolist(), pool.reasons))
    lost = _lost_reasons(pool, dropped, uncoverable, pool_reason)
    reasons = [pool_reason.get(int(i), lost.get(int(i), "not covered")) for i in uncoverable]
    areas = surface.areas
    total_area = float(areas.sum())
    robot = cfg.to_dict(options.robot)
    verification = {"ik": False, "collision": False}
    if verifier is not None:
        robot.update(
            urdf=str(verifier.spec.urdf),
            camera_frame=verifier.spec.camera_frame,
            optical_axis=verifier.spec.optical_axis,
            spec=str(verifier.spec.source) if verifier.spec.source else None,
        )
        verification = {
            "ik": True,
            "collision": True,
            "verified": len(checks),
            "rounds": rounds,
            "dropped_candidates": len(dropped),
            "dropped_reasons": _count(dropped.values()),
            "ik_checks": verifier.n_checks,
        }
    elif dropped:
        verification["dropped_candidates"] = len(dropped)
        verification["dropped_reasons"] = _count(dropped.values())
    route_json = {
        "order": list(range(len(bases))),
        "path": route["path"],
        "length_m": route["length_m"],
        "legs": [
            {**leg, "from": renumber[leg["from"]], "to": renumber[leg["to"]]}
            for leg in route["legs"]
        ],
        "complete": route["complete"],
    }
    return Plan(
        mesh={
            "path": surface.path,
            "n_faces": surface.n_faces_loaded,
            "sha256": surface.sha256,
            "scale": surface.scale,
            "watertight": bool(surface.mesh.is_watertight),
            "ground": surface.ground,
            "below_floor": surface.below_floor,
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
            "n_candidates_allowed": int(pool.matrix.shape[0] - len(dropped)),
        },
        points={
            "positions": surface.points,
            "normals": surface.normals,
            "face": surface.source_face,
            "area": areas,
        },
        viewpoints=tuple(viewpoints),
        bases=tuple(bases),
        coverage={
            "n_points": int(surface.n_points),
            "covered": int(seen.sum()),
            "uncoverable": uncoverable,
            "uncoverable_reason": reasons,
            "area_fraction": float(areas[seen].sum() / total_area) if total_area > 0 else 1.0,
        },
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


def _count(values) -> dict:
    from collections import Counter

    return dict(Counter(_short(v) for v in values).most_common())


def _short(reason: str) -> str:
    return reason.split(" (")[0]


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
                "was unreachable"
                if why[0].startswith("no base position")
                else "failed robot checks"
            )
            out[i] = f"every camera position that sees it {kind}: " + _short(why[0])
        elif why:
            out[i] = "the repair loop stopped before covering it again"
    return out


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
