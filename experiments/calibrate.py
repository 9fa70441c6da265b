"""The calibrated objective on the benchmark cases: ``stop_s`` and ``view_s`` fitted to the measured
mission of a plan made with the default costs (20 s a stop, 4 s a view), the plan solved again with
the fitted costs (``--calibrate``), and the two measured missions.

Cases (as experiments/mission_time.py): the bundled tank (defaults), TIAGo on the tank and
ElevatedTank (the report's parameters); the bunny (2 m, defaults) on request. Per case one problem
is built and solved twice (:func:`optcover.joint.calibrate.solve_calibrated`); the fit is also made
again on the calibrated solve's mission (does it move?) and on both missions' stops together.

    PYTHONPATH=$PWD python experiments/calibrate.py [--cases tank,tiago-tank,elevated] [--csv PATH]
        [--variants components,drive]

``--variants`` solves again with other fits of the initial mission: ``components`` (the mean
per-stop part, the per-view parts per view: ``fit_stop_times(..., method="components")``) and
``drive`` (least squares with each stop's drive leg counted in its seconds, so in ``stop_s``: the
joint model prices bases and views only, the route comes after it).

Prints a table; writes experiments/out/calibrate.csv and each solve's plan to
experiments/out/calibrate/CASE_STOP_VIEW.json (read back instead of solving again when present: a
run killed half way resumes; the resumed solve's verifier then starts without the earlier one's
cached answers).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import OUT, write_csv
from mission_time import cases

from optcover import planner
from optcover.config.options import replace
from optcover.joint.calibrate import CALIBRATED, INITIAL, solve_calibrated
from optcover.joint.pipeline import solve_joint_plan
from optcover.mission.calibrate import fit_stop_times, fit_time_model, stop_times
from optcover.mission.record import mission_from_json
from optcover.plan.record import Plan


def _components(missions) -> dict:
    """Mean seconds per stop of each part (and per view of the per-view part)."""
    stops = [s for m in missions for s in m.stops]
    times = [t for m in missions for t in stop_times(m)]
    views = max(sum(len(s.views) for s in stops), 1)
    between = sum(t.views_s - s.capture_s for s, t in zip(stops, times))
    out_back = sum(t.fixed_s - s.settle_s - s.turn_s for s, t in zip(stops, times))
    return {
        "settle_per_stop_s": round(float(np.mean([s.settle_s for s in stops])), 2),
        "turn_per_stop_s": round(float(np.mean([s.turn_s for s in stops])), 2),
        "unfold_fold_per_stop_s": round(out_back / len(stops), 2),
        "between_views_per_view_s": round(between / views, 2),
        "capture_per_view_s": round(float(sum(s.capture_s for s in stops)) / views, 2),
        "views_per_stop": round(views / len(stops), 2),
    }


def _variant(problem, mission, row: dict, kind: str) -> None:
    """A third solve with other fitted costs, both fitted on the initial mission: ``components``
    (the mean per-stop part, the per-view parts per view) or ``drive`` (least squares with each
    stop's drive leg counted in its seconds: the joint model does not see the route)."""
    import dataclasses

    stops = stop_times(mission)
    if kind == "drive":
        stops = [dataclasses.replace(s, fixed_s=s.fixed_s + s.drive_s) for s in stops]
    fit = fit_stop_times(stops, "components" if kind == "components" else "least_squares")
    stop_s, view_s = fit.costs()
    tm = replace(problem.options.time_model, calibrate=False, stop_s=stop_s, view_s=view_s)
    options = replace(problem.options, time_model=tm)
    t0 = time.perf_counter()
    plan = solve_joint_plan(dataclasses.replace(problem, options=options))
    row[f"{kind}_stop_s"] = round(fit.stop_s, 2)
    row[f"{kind}_view_s"] = round(fit.view_s, 2)
    row[f"{kind}_residual_s"] = round(fit.residual_s, 2)
    row[f"measured_{kind}_s"] = round(plan.extra["mission"]["measured"]["total_s"], 1)
    row[f"estimate_{kind}_s"] = round(plan.extra["mission"]["time_s"], 1)
    row[f"views_bases_{kind}"] = f"{plan.n_viewpoints}/{plan.n_bases}"
    row[f"covered_{kind}"] = plan.coverage["covered"]
    row[f"solve_{kind}_s"] = round(time.perf_counter() - t0, 1)


def run(name: str, mesh_thunk, options_thunk, variants=()) -> dict:
    options = options_thunk()
    options = replace(options, time_model=replace(options.time_model, calibrate=True))
    t0 = time.perf_counter()
    problem = planner.build_problem(mesh_thunk(), options)
    build_s = time.perf_counter() - t0
    plans = []

    def solve(p):  # each solve's plan kept on disk: a run killed half way resumes from it
        tm = p.options.time_model
        path = OUT / "calibrate" / f"{name}_{tm.stop_s:g}_{tm.view_s:g}.json"
        if path.exists():
            plans.append(Plan.load(path))
        else:
            plans.append(solve_joint_plan(p))
            path.parent.mkdir(parents=True, exist_ok=True)
            plans[-1].save(path)
        return plans[-1]

    t0 = time.perf_counter()
    kept = solve_calibrated(problem, solve)
    solve_s = time.perf_counter() - t0
    record = kept.extra["mission"]["calibration"]
    fit, solves = record["fit"], record["solves"]
    before, after = solves[INITIAL], solves.get(CALIBRATED, {})
    missions = [mission_from_json(json.loads(p.to_json())["mission"]) for p in plans]
    refit = fit_time_model(missions[-1]) if len(missions) > 1 else None
    pooled = fit_time_model(missions)
    row = {
        "case": name,
        "fit_stop_s": round(fit["stop_s"], 2),
        "fit_view_s": round(fit["view_s"], 2),
        "residual_s": round(fit["residual_s"], 2),
        "max_residual_s": round(fit["max_residual_s"], 2),
        "method": fit["method"],
        "stops": fit["n_stops"],
        "views": fit["n_views"],
        "measured_before_s": round(before["measured_s"], 1),
        "measured_after_s": round(after.get("measured_s", float("nan")), 1),
        "estimate_before_s": round(before["estimate_s"], 1),
        "estimate_after_s": round(after.get("estimate_s", float("nan")), 1),
        "views_bases_before": f"{before['views']}/{before['bases']}",
        "views_bases_after": f"{after.get('views')}/{after.get('bases')}",
        "covered_before": before["covered"],
        "covered_after": after.get("covered"),
        "kept": record["kept"],
        "saved_s": round(record["saved_s"], 1),
        "saved_pct": round(100 * record["saved_s"] / before["measured_s"], 1),
        "refit_stop_s": None if refit is None else round(refit.stop_s, 2),
        "refit_view_s": None if refit is None else round(refit.view_s, 2),
        "pooled_stop_s": round(pooled.stop_s, 2),
        "pooled_view_s": round(pooled.view_s, 2),
        "pooled_residual_s": round(pooled.residual_s, 2),
        "drive_speed": None if fit["drive_speed"] is None else round(fit["drive_speed"], 3),
        **_components(missions[:1]),
        "build_s": round(build_s, 1),
        "solve_before_s": round(before["solve_s"], 1),
        "solve_after_s": round(after.get("solve_s", float("nan")), 1),
        "solves_s": round(solve_s, 1),
    }
    for kind in variants:
        _variant(problem, missions[0], row, kind)
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="tank,tiago-tank,elevated")
    parser.add_argument(
        "--variants", default="",
        help="comma-separated extra solves with other fits of the initial mission: components "
        "(mean per-stop part, per-view parts per view), drive (least squares, drive in the stops)",
    )  # fmt: skip
    parser.add_argument(
        "--csv", default=str(OUT / "calibrate.csv"), help="where to write the table"
    )
    args = parser.parse_args(argv)
    table = cases()
    rows = []
    for name in args.cases.split(","):
        mesh_thunk, options_thunk = table[name]
        try:
            variants = [v for v in args.variants.split(",") if v]
            rows.append(run(name, mesh_thunk, options_thunk, variants))
        except (FileNotFoundError, SystemExit) as exc:  # a benchmark mesh not on this machine
            print(f"{name}: skipped ({exc})")
            continue
        print(json.dumps(rows[-1]), flush=True)
        write_csv(rows, args.csv)  # after each case: a long run keeps what it has
    if rows:
        keys = ["case", "fit_stop_s", "fit_view_s", "residual_s", "measured_before_s",
                "measured_after_s", "kept", "saved_pct"]  # fmt: skip
        print(" | ".join(keys))
        for r in rows:
            print(" | ".join(str(r.get(k, "")) for k in keys))
        print("wrote", args.csv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
