"""The executable mission on the benchmark cases: motions straight vs planned, the mission stage's
seconds against the whole run (and against a run without the mission), the measured mission
against the model's estimate, the tolerance verified at every base, `optcover check`, determinism.

Cases: the bundled tank (defaults), ElevatedTank (report parameters), the bunny (2 m, defaults)
and TIAGo on the tank. Each case is planned twice with the mission (determinism: canonical JSON of
experiments/plan_identity.py) and once without (``mission.enabled = false``: what the mission adds).

    PYTHONPATH=$PWD python experiments/mission_time.py [--cases tank,tiago-tank] [--seeds 0,1,2,11]
        [--no-repeat]

Prints a table; writes experiments/out/mission_time.csv.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from common import OUT, REPO, REPORT, benchmark_mesh, print_table, write_csv
from plan_identity import canonical

from optcover import planner
from optcover.check import check_plan
from optcover.config.options import PlannerOptions, replace


def _tiago(options: PlannerOptions) -> PlannerOptions:
    from optcover.robot import load_robot_spec

    return load_robot_spec(REPO / "data" / "robots" / "tiago.toml").planner_options(options)


def cases() -> dict:
    return {
        "tank": (lambda: None, lambda: PlannerOptions()),
        "elevated": (lambda: benchmark_mesh("ElevatedTank.stl"), lambda: REPORT),
        "bunny": (lambda: benchmark_mesh("bunny.ply"), lambda: PlannerOptions()),
        "tiago-tank": (lambda: None, lambda: _tiago(PlannerOptions())),
    }


def _no_mission(options: PlannerOptions) -> PlannerOptions:
    return replace(options, mission=replace(options.mission, enabled=False))


def run(name: str, mesh_thunk, options_thunk, repeat: bool, seed: int = 0) -> dict:
    mesh = mesh_thunk()
    seeded = options_thunk
    options_thunk = lambda: replace(seeded(), seed=seed)  # noqa: E731
    options = options_thunk()
    t0, c0 = time.perf_counter(), time.process_time()
    plan = planner.plan(mesh, options)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    data = json.loads(plan.to_json())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plan.json"
        plan.save(path)
        t1 = time.perf_counter()
        report = check_plan(path)
        check_s = time.perf_counter() - t1
    mission = data.get("mission", {})
    stage = mission.get("stage", {})
    timings = data.get("timings_s", {})
    tol = mission.get("tolerance", {})
    bases = data.get("bases", [])
    at_tolerance = all(
        b.get("tolerance", {}).get("xy_m") == tol.get("xy_m") == 0.05
        and b.get("tolerance", {}).get("yaw_deg") == tol.get("yaw_deg") == 3.0
        for b in bases
    )
    row = {
        "case": name,
        "seed": seed,
        "views": len(data.get("viewpoints", [])),
        "bases": len(bases),
        "motions": stage.get("motions"),
        "straight": stage.get("straight"),
        "via": stage.get("via"),
        "planned": stage.get("planned"),
        "detour": stage.get("detour"),
        "failed_pairs": sum(mission.get("failed_pairs", {}).values()),
        "resolves": stage.get("resolves"),
        "mission_stage_s": round(timings.get("mission", float("nan")), 2),
        "run_s": round(timings.get("total", float("nan")), 2),
        "stage_share": round(timings.get("mission", 0.0) / max(timings.get("total", 1.0), 1e-9), 3),
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "measured_s": round(mission.get("measured", {}).get("total_s", float("nan")), 1),
        "estimate_s": round(mission.get("time_s", float("nan")), 1),
        "difference_s": round(mission.get("difference_s", float("nan")), 1),
        "tolerance_every_base": at_tolerance,
        "check_ok": report.ok,
        "check_failed": ",".join(report.failed),
        "check_s": round(check_s, 1),
    }
    t2, c2 = time.perf_counter(), time.process_time()
    without = planner.plan(mesh_thunk(), _no_mission(options_thunk()))
    row["wall_without_mission_s"] = round(time.perf_counter() - t2, 1)
    row["adds_wall"] = round(wall / max(row["wall_without_mission_s"], 1e-9) - 1, 3)
    row["cpu_without_mission_s"] = round(time.process_time() - c2, 1)
    row["run_without_mission_s"] = round(json.loads(without.to_json())["timings_s"]["total"], 2)
    row["adds"] = round(row["cpu_s"] / max(row["cpu_without_mission_s"], 1e-9) - 1, 3)
    if repeat:
        again = json.loads(planner.plan(mesh_thunk(), options_thunk()).to_json())
        row["deterministic"] = canonical(again) == canonical(data)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(cases()))
    parser.add_argument("--seeds", default="0", help="comma-separated seeds, each case at each")
    parser.add_argument("--no-repeat", action="store_true", help="skip the determinism run")
    args = parser.parse_args(argv)
    table = cases()
    rows = []
    seeds = [int(s) for s in args.seeds.split(",")]
    for name in args.cases.split(","):
        try:
            # untimed: the process's start-up (imports, the capability map from its cache, the
            # ray caster) would otherwise fall on the first case's first plan alone, with the
            # mission, and inflate what the mission adds (the tank, seed 0: a fresh process
            # 37.6 s without the mission, the same plan 26.9 s once warm)
            planner.build_problem(table[name][0](), table[name][1]())
        except (FileNotFoundError, SystemExit) as exc:
            print(f"{name}: skipped ({exc})")
            continue
        for seed in seeds:
            try:
                rows.append(run(name, *table[name], repeat=not args.no_repeat, seed=seed))
            except (FileNotFoundError, SystemExit) as exc:  # a benchmark mesh not here
                print(f"{name}: skipped ({exc})")
                break
            print(json.dumps(rows[-1]), flush=True)
    if rows:
        print_table(rows)
        print("wrote", write_csv(rows, OUT / "mission_time.csv"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
