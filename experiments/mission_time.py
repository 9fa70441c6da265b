"""The executable mission on the benchmark cases: motions straight vs planned, the mission stage's
seconds against the whole run (and against a run without the mission), the measured mission
against the model's estimate, the tolerance verified at every base, `optcover check`, determinism.

Cases: the bundled tank (defaults), ElevatedTank (report parameters), the bunny (2 m, defaults)
and TIAGo on the tank; each case at each seed.

Every measured plan runs in a fresh Python process of its own, as ``optcover plan`` does: planned
one after the other in one process, the second plan finds the first's caches warm (the capability
map, the ray caster, the imports), and a run without the mission measured after a run with it
looked up to 45 % faster than it is (the tank, seed 0: in one process +45 %, in fresh processes
+12 %). Each child times ``planner.plan`` alone (``plan_s``: the imports are outside it) and the
parent times the child's whole life (``process_s``). Before a case's first measured plan, one
untimed child builds its problem: the capability map is cached on disk
(:func:`optcover.reach.default_cache_dir`), and the first plan of a robot on a machine builds it
(58 s more for the tank's first row on a fresh cache), as a user's first run does and the next do
not.

Three plans a case and seed: the mission with its parking tolerance (the defaults), the mission
with the tolerance off (``base_tolerance = 0``), and no mission (``mission.enabled = false``, which
also turns the tolerance off). ``stage_adds``: the mission stage's own seconds over the rest of
its run; ``adds``: the plan with the mission and its tolerance against the plan without, both as
``plan_s`` ratios minus one; ``tolerance_adds`` and ``mission_adds`` split that into the
tolerance's part (the same mission verified at the tolerance's 8 corners, with the lazy rounds
that the corners' failures cause) and the rest. Then ``optcover check`` of the first plan, and
(unless ``--no-repeat``) the same plan again in another process: the canonical plan.json must be
the same. ``--mission-only``: the first plan, its check and the repeat only (every plan holds a
complete mission that checks, on more seeds in less time).

    PYTHONPATH=$PWD python experiments/mission_time.py [--cases tank,tiago-tank] [--seeds 0,1,2,11]
        [--no-repeat] [--mission-only]

Prints a table; writes experiments/out/mission_time.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import OUT, REPO, REPORT, benchmark_mesh, print_table, write_csv
from plan_identity import canonical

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


#: The plans of a case and seed (the child's mode): the mission with its tolerance, the mission
#: without a tolerance, no mission; ``"warm"`` builds the problem only.
MODES = ("on", "notol", "off", "warm")
#: The child's exit status when the case's benchmark mesh is not in ../shared.
MISSING_MESH = 3


def _options(name: str, seed: int, mode: str) -> PlannerOptions:
    options = replace(cases()[name][1](), seed=seed)
    if mode == "off":
        options = replace(options, mission=replace(options.mission, enabled=False))
    elif mode == "notol":
        mission = replace(options.mission, base_tolerance_xy_m=0.0, base_tolerance_yaw_deg=0.0)
        options = replace(options, mission=mission)
    return options


def child(name: str, seed: int, mode: str, out: Path) -> None:
    """Plan one case in this (fresh) process; write plan.json and the timings beside it.
    ``mode`` ``"warm"``: only build the problem, untimed (the capability map's disk cache)."""
    from optcover import planner

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    try:
        mesh = cases()[name][0]()
    except SystemExit as exc:  # benchmark_mesh: the mesh is not in ../shared
        print(exc, file=sys.stderr)
        raise SystemExit(MISSING_MESH) from None
    if mode == "warm":
        planner.build_problem(mesh, _options(name, seed, "on"))
        return
    options = _options(name, seed, mode)
    t0, c0 = time.perf_counter(), time.process_time()
    plan = planner.plan(mesh, options)
    plan_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    plan.save(out / "plan.json")
    meta = {"plan_s": plan_s, "cpu_s": cpu_s}
    (out / "meta.json").write_text(json.dumps(meta))


def fresh(name: str, seed: int, flag: str, out: Path) -> tuple[dict, dict]:
    """Run :func:`child` in a new interpreter; its plan (dict) and timings (``{}, {}`` for
    ``"warm"``)."""
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "experiments")]))
    cmd = [sys.executable, __file__, "--child", name, str(seed), flag, str(out)]
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    process_s = time.perf_counter() - start
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        if proc.returncode == MISSING_MESH:
            raise FileNotFoundError(tail)
        raise RuntimeError(f"{name} seed {seed} mission {flag}: {tail}")
    if flag == "warm":
        return {}, {}
    plan = json.loads((out / "plan.json").read_text())
    meta = json.loads((out / "meta.json").read_text())
    return plan, {**meta, "process_s": process_s}


def _adds(seconds: float, base_s: float) -> float:
    """How much longer ``seconds`` is than ``base_s``: the ratio minus one."""
    return round(seconds / max(base_s, 1e-9) - 1, 3)


def run(name: str, repeat: bool, seed: int, tmp: Path, compare: bool = True) -> dict:
    from optcover.check import check_plan

    data, meta = fresh(name, seed, "on", tmp / "with")
    t1 = time.perf_counter()
    report = check_plan(tmp / "with" / "plan.json")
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
        "objective_s": data.get("objective", {}).get("value"),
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
        "stage_adds": round(
            timings.get("mission", 0.0)
            / max(timings.get("total", 1.0) - timings.get("mission", 0.0), 1e-9),
            3,
        ),
        "plan_s": round(meta["plan_s"], 1),
        "cpu_s": round(meta["cpu_s"], 1),
        "process_s": round(meta["process_s"], 1),
        "measured_s": round(mission.get("measured", {}).get("total_s", float("nan")), 1),
        "estimate_s": round(mission.get("time_s", float("nan")), 1),
        "difference_s": round(mission.get("difference_s", float("nan")), 1),
        "tolerance_every_base": at_tolerance,
        "check_ok": report.ok,
        "check_failed": ",".join(report.failed),
        "check_s": round(check_s, 1),
    }
    if compare:
        _, meta1 = fresh(name, seed, "notol", tmp / "notol")
        row["plan_no_tolerance_s"] = round(meta1["plan_s"], 1)
        without, meta0 = fresh(name, seed, "off", tmp / "without")
        row["plan_without_mission_s"] = round(meta0["plan_s"], 1)
        row["cpu_without_mission_s"] = round(meta0["cpu_s"], 1)
        row["run_without_mission_s"] = round(without["timings_s"]["total"], 2)
        row["adds"] = _adds(meta["plan_s"], meta0["plan_s"])
        row["adds_cpu"] = _adds(meta["cpu_s"], meta0["cpu_s"])
        row["tolerance_adds"] = _adds(meta["plan_s"], meta1["plan_s"])
        row["mission_adds"] = _adds(meta1["plan_s"], meta0["plan_s"])
    if repeat:
        again, _ = fresh(name, seed, "on", tmp / "again")
        row["deterministic"] = canonical(again) == canonical(data)
    return row


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child":
        name, seed, flag, out = argv[1:5]
        child(name, int(seed), flag, Path(out))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(cases()))
    parser.add_argument("--seeds", default="0", help="comma-separated seeds, each case at each")
    parser.add_argument("--no-repeat", action="store_true", help="skip the determinism run")
    parser.add_argument(
        "--mission-only", action="store_true",
        help="only the plan with the mission (its check and repeat), not the two to compare with",
    )  # fmt: skip
    args = parser.parse_args(argv)
    rows = []
    seeds = [int(s) for s in args.seeds.split(",")]
    for name in args.cases.split(","):
        try:
            with tempfile.TemporaryDirectory() as tmp:
                fresh(name, seeds[0], "warm", Path(tmp))
        except FileNotFoundError as exc:  # a benchmark mesh not here
            print(f"{name}: skipped ({exc})")
            continue
        for seed in seeds:
            try:
                with tempfile.TemporaryDirectory() as tmp:
                    rows.append(
                        run(name, not args.no_repeat, seed, Path(tmp), not args.mission_only)
                    )
            except FileNotFoundError as exc:  # a benchmark mesh not here
                print(f"{name}: skipped ({exc})")
                break
            print(json.dumps(rows[-1]), flush=True)
    if rows:
        print_table(rows)
        print("wrote", write_csv(rows, OUT / "mission_time.csv"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
