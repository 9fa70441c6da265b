"""The joint planner (objective time, objective views) against the sequential path, and a dense reference.

Per mesh and seed, three plans, each timed from the mesh file to the finished plan:

- ``joint-time``: the default pipeline and objective (mission time of the time model);
- ``joint-views``: the joint pipeline with ``objective = "views"`` (fewest views, then fewest bases);
- ``sequential``: the report's path (``pipeline = "sequential"``: set cover, clustering, placement,
  repair loop); its mission time is computed here with the same time model.

and a **reference** of this script's own: the same capability map and base grid, a much denser pool
(``REFERENCE_POOL``: many more candidates per surface patch, about one face per patch), no robot
verification, the joint model with the ``time`` objective solved by the planner's joint ILP
(:class:`optcover.joint.solver.JointSolver`: the exact MIP when the model is small, else the MIP
restricted to base poses near a minimum base cover) with a generous time limit. Its lower bound is
the solver's bound over the whole dense model (fewest bases and fewest views, each proven), so it
holds for every plan drawn from that pool and base grid, verified or not; ``--exact-limit S`` also
hands the incumbent to the unrestricted joint MIP (:func:`optcover.joint.problem.solve_joint`) for
``S`` seconds and keeps its answer and bound if better.

Every mission time is recomputed here from the plan's counts and route length
(``stop_s * bases + view_s * views + route / drive_speed``) and checked against ``plan.extra
["mission"]`` where the plan has one. Coverage is the points the plan's viewpoints see over the
points its own candidate pool can see ("coverable"). Prints a table and writes one CSV row per
(mesh, seed, method) to ``experiments/out/joint_vs_sequential.csv``.

    python experiments/joint_vs_sequential.py                         # tank, ElevatedTank, bunny
    python experiments/joint_vs_sequential.py --meshes tank --seeds 0 1 2
    python experiments/joint_vs_sequential.py --quick                 # smaller, shorter reference
"""

from __future__ import annotations

import argparse
import logging
import resource
import time
import traceback
from dataclasses import dataclass

import numpy as np
from common import OUT, REPORT, benchmark_mesh, print_table, write_csv

from optcover import planner
from optcover.config.options import PlannerOptions, PoolOptions, TimeModel, replace
from optcover.joint.problem import JointProblem, costs_for, solve_joint
from optcover.joint.solver import JointSolver
from optcover.route.legs import plan_route


@dataclass(frozen=True)
class Case:
    """A mesh, the options its plans use and the dense pool of its reference.

    ``mesh``: a file of ``../shared/benchmarks/meshes`` (placed by ``common.benchmark_mesh``) or
    None for the bundled tank.
    """

    mesh: str | None
    options: PlannerOptions
    reference_pool: PoolOptions
    reference_time_limit: float = 300.0


#: The bundled tank with the defaults; ElevatedTank with the report's parameters; the bunny scaled to
#: 2 m with the defaults. Reference pools: 400 candidates per patch (96 by default), patches of about
#: one face (976 and 276 faces; 0.25 m by default: 524 and 236 patches). The bunny's reference only
#: doubles the default (192 per 0.25 m patch): its default pool already holds 28 M visibility pairs
#: (2.5 GB); its restricted MIP found no solution in 300 s, so it gets 900 s.
CASES = {
    "tank": Case(None, PlannerOptions(), PoolOptions(candidates_per_patch=400, patch_size=0.02)),
    "ElevatedTank": Case(
        "ElevatedTank.stl", REPORT, PoolOptions(candidates_per_patch=400, patch_size=0.02)
    ),
    "bunny": Case(
        "bunny.ply", PlannerOptions(), PoolOptions(candidates_per_patch=192, patch_size=0.25), 900.0
    ),
}

#: The plans compared: name -> changes to the case's options.
METHODS = {
    "joint-time": {"pipeline": "joint", "objective": "time"},
    "joint-views": {"pipeline": "joint", "objective": "views"},
    "sequential": {"pipeline": "sequential"},
}


def mission(n_bases: int, n_views: int, route_m: float, model: TimeModel) -> dict:
    """Seconds on site of a plan under ``model``: stops, views, drive and their sum."""
    out = {
        "stops_s": model.stop_s * n_bases,
        "views_s": model.view_s * n_views,
        "drive_s": route_m / model.drive_speed,
    }
    out["mission_s"] = out["stops_s"] + out["views_s"] + out["drive_s"]
    return out


def relative_gap(value: float, bound: float) -> float:
    """``(value - bound) / value`` (0 for a zero value)."""
    return max(0.0, (value - bound) / value) if value > 0 else 0.0


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def coverable(problem) -> int:
    """Points the problem's candidate pool can see."""
    return int(problem.surface.n_points - len(problem.pool.uncoverable))


def run_plan(name: str, source, options: PlannerOptions) -> dict:
    """Plan ``source`` with ``options`` and measure it (one row)."""
    t0 = time.perf_counter()
    problem = planner.build_problem(source, options)
    plan = planner.solve_problem(problem)
    wall = time.perf_counter() - t0
    route_m = float(plan.extra["route"]["length_m"])
    times = mission(plan.n_bases, plan.n_viewpoints, route_m, options.time_model)
    recorded = plan.extra.get("mission")
    if recorded is not None and not np.isclose(recorded["time_s"], times["mission_s"]):
        raise SystemExit(f"{name}: plan says mission {recorded['time_s']} s, recomputed {times}")
    objective = plan.extra.get("objective", {})
    value, bound = objective.get("value"), objective.get("lower_bound")
    return {
        "method": name,
        "views": plan.n_viewpoints,
        "bases": plan.n_bases,
        "route_m": route_m,
        **times,
        "covered": int(plan.coverage["covered"]),
        "coverable": coverable(problem),
        "verified": plan.extra["verification"].get("verified", 0),
        "objective": value,
        "lower_bound": bound,
        "gap": None if value is None else relative_gap(value, bound),
        "plan_gap": objective.get("gap"),  # the plan's own (of its value), recomputed above too
        "status": objective.get("status", plan.cover["status"]),
        "candidates": int(plan.cover["n_candidates"]),
        **{f"t_{k}": v for k, v in plan.timings_s.items()},
        "wall_s": wall,
        "peak_rss_mb": peak_rss_mb(),
    }


def run_reference(source, options: PlannerOptions, time_limit: float, exact_limit: float) -> dict:
    """The dense reference (see the module docstring): one row."""
    t0 = time.perf_counter()
    problem = planner.build_problem(source, options)
    timings = dict(problem.timings_s)
    pool, grid = problem.pool, problem.grid
    view_cost, base_cost = costs_for("time", options.time_model, int(problem.surface.n_points))
    model = JointProblem(pool.matrix, pool.reach, view_cost, base_cost)
    j = options.joint
    t1 = time.perf_counter()
    solver = JointSolver("ilp", "time", grid.xy, time_limit, options.seed, j)
    solution = solver(model)
    timings["solve"] = time.perf_counter() - t1
    bound, method = solution.lower_bound, solver.method
    if exact_limit > 0:
        t1 = time.perf_counter()
        warm = (solution.views, solution.bases)
        exact = solve_joint(model, "ilp", exact_limit, options.seed, warm, j)
        timings["exact"] = time.perf_counter() - t1
        bound = max(bound, exact.lower_bound)
        if exact.objective < solution.objective:
            solution, method = exact, "exact"
    t1 = time.perf_counter()
    route = plan_route(problem.roadmap, grid.xy[solution.bases])
    timings["route"] = time.perf_counter() - t1
    timings["total"] = sum(v for k, v in timings.items() if k != "total")
    seen = np.zeros(problem.surface.n_points, dtype=bool)
    seen[pool.matrix[solution.views].indices] = True
    objective = model.objective(solution.views, solution.bases)
    return {
        "method": "reference",
        "views": len(solution.views),
        "bases": len(solution.bases),
        "route_m": float(route["length_m"]),
        **mission(len(solution.bases), len(solution.views), route["length_m"], options.time_model),
        "covered": int(seen.sum()),
        "coverable": coverable(problem),
        "verified": 0,
        "objective": objective,
        "lower_bound": bound,
        "gap": relative_gap(objective, bound),
        "status": f"{solution.status} ({method})",
        "candidates": int(pool.n_candidates),
        "base_poses": int(len(grid)),
        **{f"t_{k}": v for k, v in timings.items()},
        "wall_s": time.perf_counter() - t0,
        "peak_rss_mb": peak_rss_mb(),
    }


def attempt(method: str, run, *args) -> dict:
    """``run(*args)``'s row, or, if it raises, a row naming the error (its traceback on stderr)."""
    t0 = time.perf_counter()
    try:
        return run(*args)
    except Exception as error:  # a crash is a result here: record it and go on with the rest
        traceback.print_exc()
        return {
            "method": method,
            "error": f"{type(error).__name__}: {error}",
            "wall_s": time.perf_counter() - t0,
            "peak_rss_mb": peak_rss_mb(),
        }


def run_case(name: str, case: Case, seed: int, args) -> list[dict]:
    """The three plans and the reference of one mesh and seed, ratios to the reference added."""
    source = None if case.mesh is None else benchmark_mesh(case.mesh)
    options = replace(case.options, seed=seed)
    if args.time_limit is not None:
        options = replace(options, time_limit=args.time_limit)
    rows = []
    for method, changes in METHODS.items():
        if method in args.methods:
            rows.append(attempt(method, run_plan, method, source, replace(options, **changes)))
            report(name, seed, rows[-1])
    if "reference" in args.methods:
        pool, limit = case.reference_pool, args.ref_time_limit or case.reference_time_limit
        if args.quick:
            pool = replace(pool, candidates_per_patch=max(1, pool.candidates_per_patch // 4))
            limit = min(limit, 60.0)
        ref_options = replace(options, pipeline="joint", objective="time", verify=False, pool=pool)
        ref = attempt("reference", run_reference, source, ref_options, limit, args.exact_limit)
        report(name, seed, ref)
        rows.append(ref)
        for row in rows:
            if "error" not in row and "error" not in ref:
                row["x_ref"] = row["mission_s"] / ref["mission_s"]
                row["x_bound"] = (row["stops_s"] + row["views_s"]) / ref["lower_bound"]
    return [{"mesh": name, "seed": seed, **row} for row in rows]


def report(mesh: str, seed: int, row: dict) -> None:
    where = f"  {mesh} seed {seed} {row['method']}:"
    if "error" in row:
        print(f"{where} FAILED after {row['wall_s']:.1f} s: {row['error']}", flush=True)
        return
    print(
        f"{where} {row['views']} views, {row['bases']} bases, mission {row['mission_s']:.0f} s, "
        f"covered {row['covered']}/{row['coverable']}, {row['wall_s']:.1f} s, "
        f"peak {row['peak_rss_mb']:.0f} MB",
        flush=True,
    )


def stages(row: dict) -> str:
    """The stage times of a row, compact: ``load 0.5 cand 10.5 ...``."""
    short = {"capability_map": "map", "candidates": "cand", "solve_verify": "solve"}
    skip = {"total", "verify"}  # verify: inside solve_verify and polish (joint)
    if row["method"] == "sequential":
        skip = {"total"}
    parts = [
        f"{short.get(k[2:], k[2:])} {v:.1f}"
        for k, v in row.items()
        if k.startswith("t_") and k[2:] not in skip and isinstance(v, (int, float)) and v >= 0.05
    ]
    return " ".join(parts)


#: Columns of the printed table.
HEADS = ("mesh", "seed", "method", "views", "bases", "route m", "mission s", "x ref", "covered",
         "objective", "bound", "gap", "stages s", "total s")  # fmt: skip


def table(rows: list[dict]) -> list[dict]:
    """The printed table: one line per row; a failed run shows its error in place of numbers."""

    def num(row, key, fmt):
        value = row.get(key)
        return "" if value is None else format(value, fmt)

    out = []
    for r in rows:
        line = dict.fromkeys(HEADS, "") | {"mesh": r["mesh"], "seed": r["seed"]}
        line |= {"method": r["method"], "total s": f"{r['wall_s']:.1f}"}
        if "error" in r:
            out.append(line | {"views": "FAILED", "stages s": r["error"][:100]})
            continue
        out.append(
            line
            | {
                "views": r["views"],
                "bases": r["bases"],
                "route m": f"{r['route_m']:.1f}",
                "mission s": f"{r['mission_s']:.0f}",
                "x ref": num(r, "x_ref", ".2f"),
                "covered": f"{r['covered']}/{r['coverable']}",
                "objective": num(r, "objective", ".6g"),
                "bound": num(r, "lower_bound", ".6g"),
                "gap": num(r, "gap", ".1%"),
                "stages s": stages(r),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    methods = [*METHODS, "reference"]
    parser.add_argument("--methods", nargs="+", default=methods, choices=methods)
    parser.add_argument(
        "--quick", action="store_true",
        help="a reference of a quarter of the candidates per patch, its ILP 60 s at most",
    )  # fmt: skip
    parser.add_argument(
        "--ref-time-limit", type=float, default=None,
        help="seconds of the reference's joint ILP (default: the case's, 300 or 900; 60 at most "
        "with --quick)",
    )  # fmt: skip
    parser.add_argument(
        "--exact-limit", type=float, default=0.0,
        help="seconds of the unrestricted joint MIP from the reference's answer (default 0: skip)",
    )  # fmt: skip
    parser.add_argument(
        "--time-limit", type=float, default=None,
        help="the plans' time_limit (default: the case's options, 10 s)",
    )  # fmt: skip
    parser.add_argument("--out", default=str(OUT / "joint_vs_sequential.csv"))
    parser.add_argument("-v", "--verbose", action="store_true", help="the planner's log on stderr")
    args = parser.parse_args()
    if args.verbose:
        logging.basicConfig(
            level=logging.INFO, format="%(relativeCreated)8.0f %(name)s %(message)s"
        )

    rows: list[dict] = []
    t0 = time.perf_counter()
    for name in args.meshes:
        for seed in args.seeds:
            rows += run_case(name, CASES[name], seed, args)
            write_csv(rows, args.out)  # after every case: a long run keeps what it measured
    print()
    print_table(table(rows))
    print(f"\nwrote {args.out} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
