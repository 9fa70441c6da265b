"""The lazy verification's coarse rounds (``joint.round_gap``) against solving every round to
``joint.mip_rel_gap``: wall time, HiGHS's seconds, rounds and the plan, per seed.

Cases: the bundled tank (defaults, with its mission) and ElevatedTank (report parameters, when
``../shared`` is present). ``round_gap = mip_rel_gap`` is the loop without coarse rounds.

    PYTHONPATH=$PWD python experiments/round_gap.py [--seeds 0,1,2,11] [--cases tank,elevated]
        [--gaps 0.0001,0.03,0.06]

Prints a table; writes experiments/out/round_gap.csv.
"""

from __future__ import annotations

import argparse
import json
import time

from common import OUT, REPORT, benchmark_mesh, print_table, write_csv

from optcover import planner
from optcover.config.options import PlannerOptions, replace


def cases() -> dict:
    return {
        "tank": (lambda: None, PlannerOptions),
        "elevated": (lambda: benchmark_mesh("ElevatedTank.stl"), lambda: REPORT),
    }


def run(case: str, mesh, options: PlannerOptions, gap: float) -> dict:
    options = replace(options, joint=replace(options.joint, round_gap=gap))
    t0 = time.perf_counter()
    plan = planner.plan(mesh, options)
    wall = time.perf_counter() - t0
    data = json.loads(plan.to_json())
    objective = data.get("objective", {})
    return {
        "case": case,
        "seed": options.seed,
        "round_gap": gap,
        "wall_s": round(wall, 1),
        "solve_verify_s": round(data["timings_s"].get("solve_verify", float("nan")), 1),
        "polish_s": round(data["timings_s"].get("polish", float("nan")), 1),
        "mission_s": round(data["timings_s"].get("mission", float("nan")), 1),
        "rounds": data.get("verification", {}).get("rounds"),
        "views": len(data["viewpoints"]),
        "bases": len(data["bases"]),
        "objective": objective.get("value"),
        "bound": objective.get("lower_bound"),
        "gap": objective.get("gap"),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,11")
    parser.add_argument("--cases", default="tank")
    parser.add_argument(
        "--gaps", default=None,
        help="round gaps to run, comma-separated (default: mip_rel_gap and the default round_gap)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    rows = []
    for case in args.cases.split(","):
        mesh_thunk, options_thunk = cases()[case]
        try:
            mesh = mesh_thunk()
        except SystemExit as exc:  # a benchmark mesh not on this machine
            print(f"{case}: skipped ({exc})")
            continue
        for seed in (int(s) for s in args.seeds.split(",")):
            options = replace(options_thunk(), seed=seed)
            gaps = (
                [float(g) for g in args.gaps.split(",")]
                if args.gaps
                else [options.joint.mip_rel_gap, options.joint.round_gap]
            )
            for gap in gaps:
                rows.append(run(case, mesh, options, gap))
                print(json.dumps(rows[-1]), flush=True)
    if rows:
        print_table(rows)
        print("wrote", write_csv(rows, OUT / "round_gap.csv"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
