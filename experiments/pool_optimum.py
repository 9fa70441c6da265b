"""How far the candidate pool itself lets a plan go: the exact optimum of the joint model over
the pool, before any verification, beside the verified plan.

For each case and seed it builds the planner's pool (views, base poses and the reach between
them) and solves, without the robot's verifier:

- ``pool``: the whole joint model (20 s a base, 4 s a view) to HiGHS's optimum or its limits;
- ``fewest bases`` / ``fewest views``: exact set covers of the coverable points by the bases
  (a base covers what some view it reaches sees) and by the views alone;
- ``dense``: the same model over a pool of ``--dense`` times the candidates per patch (and twice
  the oversampling), restricted to the points the default pool covers (a denser pool finds a
  few more coverable points, which a plan would then have to cover too);
- ``map alone`` (cases with ``robot.arm_reach``): the default pool without the reach sphere
  (the capability map alone), restricted to the same points.

and, with ``--plans``, the planner's verified plan from the same pool. A verified plan that
covers every coverable point can be no cheaper than the pool's optimum: the verification only
forbids pairs (a plan whose failed pairs left points unseen covers fewer, compare
``plan_covered`` with ``coverable``). The costs are the objective's (:func:`costs_for`).

    PYTHONPATH=$PWD python experiments/pool_optimum.py [--cases tank,elevated]
        [--seeds 0,1,2,3,4,11] [--dense 2] [--plans] [--time-limit 300]

Prints a table; writes experiments/out/pool_optimum.csv.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import OUT, REPORT, benchmark_mesh, print_table, write_csv

from optcover import cover, planner
from optcover.config.options import PlannerOptions, replace
from optcover.joint.problem import JointProblem, costs_for, solve_joint
from optcover.joint.rows import point_bases, with_rows

#: (mesh factory, options factory, seeds by default)
CASES = {
    "tank": (lambda: None, PlannerOptions, (0, 11)),
    "elevated": (lambda: benchmark_mesh("ElevatedTank.stl"), lambda: REPORT, (0, 1, 2, 3, 4, 11)),
}


def joint_problem(mesh, options: PlannerOptions):
    """The planner's problem and the joint model of its pool, at the objective's costs."""
    problem = planner.build_problem(mesh, options)
    pool = problem.pool
    view_cost, base_cost = costs_for(options.objective, options.time_model, pool.matrix.shape[1])
    return problem, JointProblem(pool.matrix.tocsr(), pool.reach.tocsr(), view_cost, base_cost)


def optimum(problem: JointProblem, options: PlannerOptions, time_limit: float) -> dict:
    """The joint MIP over the whole model, stopped only by a large node limit or the clock."""
    joint = replace(options.joint, mip_max_nodes=1_000_000, mip_work=0)
    t0 = time.perf_counter()
    sol = solve_joint(problem, "ilp", time_limit=time_limit, options=joint)
    return {
        "objective": sol.objective,
        "bound": round(sol.lower_bound, 1),
        "views": len(sol.views),
        "bases": len(sol.bases),
        "status": sol.status,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def fewest(problem: JointProblem, time_limit: float) -> tuple[str, str]:
    """(fewest bases, fewest views) covering the model's coverable points: the count, with the
    status after it where the set cover is not proven optimal."""
    base_points = point_bases(problem, problem.coverable)
    bases = np.flatnonzero(np.diff(base_points.indptr) > 0)
    views = problem.matrix.tocsr()[problem.usable][:, problem.coverable].tocsr()
    n = []
    for m in (base_points[bases].tocsr(), views):
        res = cover.solve(m, strategy="ilp", time_limit=time_limit, seed=0)
        n.append(str(len(res.chosen)) + ("" if res.status == "OPTIMAL" else f" ({res.status})"))
    return n[0], n[1]


def one(case: str, seed: int, args) -> dict:
    make_mesh, make_options, _ = CASES[case]
    mesh, options = make_mesh(), replace(make_options(), seed=seed)
    row: dict = {"case": case, "seed": seed}
    built, base = joint_problem(mesh, options)
    points = base.coverable
    row["coverable"] = len(points)
    row["fewest_bases"], row["fewest_views"] = fewest(base, args.time_limit)
    for key, value in optimum(base, options, args.time_limit).items():
        row[f"pool_{key}"] = value
    if args.dense > 1:
        pool = options.pool
        dense_options = replace(
            options,
            pool=replace(
                pool,
                candidates_per_patch=pool.candidates_per_patch * args.dense,
                oversample=pool.oversample * 2,
            ),
        )
        _, dense = joint_problem(mesh, dense_options)
        row["dense_coverable"] = len(dense.coverable)
        shared = np.intersect1d(points, dense.coverable)
        row["dense_on_same"] = len(shared)
        result = optimum(with_rows(dense, shared), options, args.time_limit)
        for key, value in result.items():
            row[f"dense_{key}"] = value
    if options.robot.arm_reach is not None:
        _, alone = joint_problem(
            mesh, replace(options, robot=replace(options.robot, arm_reach=None))
        )
        shared = np.intersect1d(points, alone.coverable)
        row["map_alone_on_same"] = len(shared)
        result = optimum(with_rows(alone, shared), options, args.time_limit)
        for key, value in result.items():
            row[f"map_alone_{key}"] = value
    if args.plans:
        t0 = time.perf_counter()
        plan = planner.solve_problem(built)  # the same pool
        objective = plan.extra.get("objective", {})
        row["plan_objective"] = objective.get("value")
        row["plan_bound"] = objective.get("lower_bound")
        row["plan_views"], row["plan_bases"] = plan.n_viewpoints, plan.n_bases
        row["plan_covered"] = plan.coverage["covered"]
        row["plan_solve_seconds"] = round(time.perf_counter() - t0, 1)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="elevated")
    parser.add_argument("--seeds", default=None, help="comma-separated (default: per case)")
    parser.add_argument("--dense", type=int, default=2, help="candidates factor (1: skip)")
    parser.add_argument("--plans", action="store_true", help="also plan, verified")
    parser.add_argument("--time-limit", type=float, default=300.0)
    args = parser.parse_args(argv)
    rows = []
    for case in args.cases.split(","):
        seeds = CASES[case][2] if args.seeds is None else [int(s) for s in args.seeds.split(",")]
        for seed in seeds:
            rows.append(one(case, seed, args))
            print_table(rows[-1:])
            write_csv(rows, OUT / "pool_optimum.csv")  # as rows finish
    keys = list(dict.fromkeys(k for r in rows for k in r))
    print_table([{k: r.get(k, "") for k in keys} for r in rows])
    print("written", write_csv(rows, OUT / "pool_optimum.csv"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
