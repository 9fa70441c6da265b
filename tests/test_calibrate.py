"""The calibrated objective: ``stop_s`` and ``view_s`` fitted to measured missions
(:mod:`optcover.mission.calibrate`) and ``--calibrate`` (:mod:`optcover.joint.calibrate`): solve,
measure, solve again with the fitted costs, keep the shorter measured mission."""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field

import numpy as np
import pytest
import trimesh

from optcover.check import check_plan
from optcover.cli import main
from optcover.config import options as cfg
from optcover.config.file import load_config
from optcover.errors import ConfigError, OptcoverError
from optcover.joint.calibrate import solve_calibrated
from optcover.mission.calibrate import (
    MIN_COST_S,
    StopTime,
    fit_stop_times,
    fit_time_model,
    stop_times,
)
from optcover.mission.record import Mission, Motion, Stop, Trajectory, mission_to_json
from optcover.plan.record import Plan

# ---------------------------------------------------------------------------------------------
# the fit


def _stops(stop_s, view_s, counts, split=0.3):
    """Stops whose seconds are exactly ``stop_s + view_s * n``, split unevenly into parts."""
    out = []
    for i, n in enumerate(counts):
        total = stop_s + view_s * n
        fixed = total * (split + 0.05 * (i % 3))
        out.append(StopTime(n_views=n, fixed_s=fixed, views_s=total - fixed, drive_s=2.0 * i))
    return out


@pytest.mark.parametrize(
    "stop_s, view_s, counts",
    [(14.5, 3.25, [1, 2, 3, 5, 2, 1]), (9.0, 0.5, [0, 4]), (30.0, 7.0, [3, 3, 3, 8])],
)
def test_the_fit_recovers_known_costs_exactly(stop_s, view_s, counts):
    fit = fit_stop_times(_stops(stop_s, view_s, counts))
    assert fit.method == "least_squares"
    assert fit.stop_s == pytest.approx(stop_s, abs=1e-9)
    assert fit.view_s == pytest.approx(view_s, abs=1e-9)
    assert fit.residual_s == pytest.approx(0.0, abs=1e-9)
    assert fit.max_residual_s == pytest.approx(0.0, abs=1e-9)
    assert (fit.n_stops, fit.n_views) == (len(counts), sum(counts))


def test_the_fit_is_least_squares_with_noise():
    rng = np.random.default_rng(0)
    counts = rng.integers(1, 8, size=60)
    stops = [
        StopTime(int(n), 10.0 + e, 2.5 * n) for n, e in zip(counts, rng.normal(0, 0.5, len(counts)))
    ]
    fit = fit_stop_times(stops)
    a = np.column_stack([np.ones(len(counts)), counts])
    want, *_ = np.linalg.lstsq(a, [s.total_s for s in stops], rcond=None)
    assert (fit.stop_s, fit.view_s) == pytest.approx(tuple(want), abs=1e-9)
    assert 0.3 < fit.residual_s < 0.7


def test_the_fit_is_never_negative_and_its_costs_are_valid_options():
    # more views, less time: unconstrained least squares would give view_s < 0
    stops = [StopTime(1, 20.0, 0.0), StopTime(2, 15.0, 0.0), StopTime(3, 10.0, 0.0)]
    fit = fit_stop_times(stops)
    assert fit.view_s == 0.0 and fit.stop_s >= 0.0
    assert fit.stop_s == pytest.approx(15.0)  # the mean, the best with view_s at 0
    stop_s, view_s = fit.costs()
    assert view_s == MIN_COST_S and stop_s == pytest.approx(15.0)
    tm = cfg.replace(cfg.TimeModel(), stop_s=stop_s, view_s=view_s)
    cfg.validate_options(cfg.replace(cfg.PlannerOptions(), time_model=tm))
    # and a stop_s that wants to be negative: views alone explain the totals
    fit = fit_stop_times([StopTime(1, 0.0, 1.0), StopTime(4, 0.0, 8.0)])
    assert fit.stop_s == 0.0 and fit.view_s > 0 and fit.costs()[0] == MIN_COST_S


def test_one_view_count_splits_by_the_components():
    stops = [StopTime(2, 10.0, 6.0), StopTime(2, 12.0, 8.0)]  # per-view part 14 s over 4 views
    fit = fit_stop_times(stops)
    assert fit.method == "components"
    assert fit.view_s == pytest.approx(3.5)
    assert fit.stop_s + 2 * fit.view_s == pytest.approx(18.0)  # the mean stop: least squares
    assert fit.residual_s == pytest.approx(2.0)


def test_the_components_fit_reads_the_split_and_sums_to_the_total():
    stops = [StopTime(1, 12.0, 3.0), StopTime(2, 14.0, 5.0), StopTime(4, 16.0, 13.0)]
    fit = fit_stop_times(stops, method="components")
    assert fit.method == "components"
    assert fit.stop_s == pytest.approx(14.0) and fit.view_s == pytest.approx(3.0)
    total = sum(s.total_s for s in stops)
    assert fit.stop_s * len(stops) + fit.view_s * 7 == pytest.approx(total)
    with pytest.raises(ConfigError, match="unknown method"):
        fit_stop_times(stops, method="median")


def test_no_stop_is_refused_with_a_config_error():
    for empty in ([], Mission((), np.zeros(0), 0.01, (0.0, 0.0), ())):
        with pytest.raises(ConfigError, match="no measured stop"):
            fit_time_model(empty)
    with pytest.raises(OptcoverError):
        fit_stop_times([])
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ConfigError, match="finite"):
        fit_stop_times([StopTime(1, float("nan"), 1.0), StopTime(2, 1.0, 1.0)])


def _trajectory(duration: float) -> Trajectory:
    t = np.array([0.0, duration])
    return Trajectory(t, np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)))


def _stop(base, durations, capture=1.0, settle=3.0, turn=2.0, drive=4.0, leg=2.0) -> Stop:
    k = len(durations) - 1 if durations else 0
    motions = tuple(
        Motion("drive", 0, np.zeros((2, 1)), "straight", _trajectory(d)) for d in durations
    )
    return Stop(
        base=base, pose=np.zeros(3), views=tuple(range(k)), q=np.zeros((k, 1)), motions=motions,
        leg_m=leg, drive_s=drive, turn_s=turn, arm_s=float(sum(durations)),
        capture_s=capture * k, settle_s=settle,
    )  # fmt: skip


def _mission(stops) -> Mission:
    return Mission(("j",), np.zeros(1), 0.01, (0.05, 3.0), tuple(stops))


def test_a_stop_splits_into_its_fixed_and_per_view_parts():
    # out of the drive pose 2.5 s, between views 1.5 s and 0.5 s, back 3 s; 3 views
    (st,) = stop_times(_mission([_stop(0, [2.5, 1.5, 0.5, 3.0])]))
    assert st.n_views == 3
    assert st.fixed_s == pytest.approx(3.0 + 2.0 + 2.5 + 3.0)  # settle, turn, out and back
    assert st.views_s == pytest.approx(1.5 + 0.5 + 3 * 1.0)  # between views, captures
    assert st.total_s == pytest.approx(
        _mission([_stop(0, [2.5, 1.5, 0.5, 3.0])]).totals()["total_s"] - 4.0
    )
    (bare,) = stop_times(_mission([_stop(0, [])]))  # a stop without views: settle and turn
    assert (bare.n_views, bare.fixed_s, bare.views_s) == (0, 5.0, 0.0)


def test_the_fit_reads_several_missions_and_the_drive_speed():
    a = _mission([_stop(0, [2.0, 2.0]), _stop(1, [2.0, 1.0, 2.0])])
    b = _mission([_stop(0, [2.0, 1.0, 1.0, 2.0], leg=3.0, drive=6.0)])
    fit = fit_time_model([a, b])
    # per stop: 3 + 2 + 4 = 9 s fixed; per view: 1 s capture + 1 s between views
    assert fit.stop_s == pytest.approx(8.0) and fit.view_s == pytest.approx(2.0)
    assert fit.n_stops == 3 and fit.n_views == 6
    assert fit.drive_speed == pytest.approx(7.0 / 14.0)


# ---------------------------------------------------------------------------------------------
# solve, measure, solve again: which plan is kept


@dataclass(frozen=True)
class _Problem:
    options: cfg.PlannerOptions = field(
        default_factory=lambda: cfg.PlannerOptions(time_model=cfg.TimeModel(calibrate=True))
    )


def _fake_solve(per_view_arm: float, covered_after: int = 10):
    """A solve whose mission is 2 stops of 1 and 3 views: 5 + 1.5 per view s at the options'
    costs, then (with other costs) a mission of one stop with 4 views, ``per_view_arm`` s a view."""
    seen = []

    def solve(problem):
        tm = problem.options.time_model
        assert not tm.calibrate  # each solve is a plain one
        seen.append((tm.stop_s, tm.view_s))
        if len(seen) == 1:
            stops = [_stop(0, [1.0, 1.0], turn=0.0), _stop(1, [1.0, 0.5, 0.5, 1.0], turn=0.0)]
            covered = 10
        else:
            stops = [_stop(0, [1.0, *[per_view_arm] * 3, 1.0], turn=0.0)]
            covered = covered_after
        mission = _mission(stops)
        n = sum(len(s.views) for s in stops)
        estimate = {"stops_s": tm.stop_s * len(stops), "views_s": tm.view_s * n, "drive_s": 0.0}
        estimate["time_s"] = sum(estimate.values())
        return Plan(
            mesh={}, sensor={}, robot={}, strategy="ilp", seed=0, cover={}, points={},
            viewpoints=tuple(range(n)), bases=tuple(range(len(stops))),
            coverage={"covered": covered}, timings_s={"solve": 1.0, "total": 3.0},
            options=cfg.to_dict(problem.options),
            extra={"mission": {**estimate, **mission_to_json(mission)}},
        )  # fmt: skip

    return solve, seen


@pytest.mark.parametrize(
    "per_view_arm, covered_after, kept",
    [(0.5, 10, "calibrated"), (9.0, 10, "initial"), (0.5, 9, "initial")],
)
def test_calibrate_keeps_the_shorter_measured_mission(per_view_arm, covered_after, kept):
    solve, seen = _fake_solve(per_view_arm, covered_after)
    plan = solve_calibrated(_Problem(), solve)
    record = plan.extra["mission"]["calibration"]
    fit = record["fit"]
    # the first mission: stops of 1 view (3 + 2 + 1 = 6 s) and 3 views (3 + 2 + 1 + 3 = 9 s)
    assert (fit["stop_s"], fit["view_s"]) == pytest.approx((4.5, 1.5))
    assert seen == [(20.0, 4.0), pytest.approx((4.5, 1.5))]
    solves = record["solves"]
    assert solves["initial"]["stop_s"] == 20.0 and solves["calibrated"]["view_s"] == 1.5
    assert record["kept"] == kept
    assert plan.extra["mission"]["measured"]["total_s"] == solves[kept]["measured_s"]
    shorter = solves["calibrated"]["measured_s"] < solves["initial"]["measured_s"]
    assert shorter == (per_view_arm < 1.0)
    assert record["saved_s"] == pytest.approx(
        solves["initial"]["measured_s"] - solves[kept]["measured_s"]
    )
    # the options given are recorded: calibrate on, the first solve's costs
    assert plan.options["time_model"] == {
        "stop_s": 20.0, "view_s": 4.0, "drive_speed": 0.5, "calibrate": True
    }  # fmt: skip
    assert plan.timings_s["calibration"] == pytest.approx(solves[
        "initial" if kept == "calibrated" else "calibrated"
    ]["solve_s"], abs=1e-3)  # fmt: skip


def test_calibrate_needs_the_joint_time_objective_with_the_mission():
    good = cfg.PlannerOptions(time_model=cfg.TimeModel(calibrate=True))
    cfg.validate_options(good)
    for bad, word in [
        (cfg.replace(good, pipeline="sequential"), "joint pipeline"),
        (cfg.replace(good, objective="views"), "--objective time"),
        (cfg.replace(good, verify=False), "--no-verify"),
        (cfg.replace(good, mission=cfg.replace(good.mission, enabled=False)), "--no-mission"),
    ]:
        with pytest.raises(ConfigError, match=word):
            cfg.validate_options(bad)
    # recorded only when on
    assert "calibrate" not in cfg.to_dict(cfg.PlannerOptions())["time_model"]
    assert cfg.to_dict(good)["time_model"]["calibrate"] is True


@pytest.mark.parametrize(
    "flags, word",
    [
        (["--pipeline", "sequential"], "joint pipeline"),
        (["--no-mission"], "--no-mission"),
        (["--no-verify"], "--no-verify"),
        (["--objective", "views"], "--objective time"),
        (["--pipeline", "sequential", "--no-mission"], "--no-mission"),
    ],
)
def test_calibrate_bad_combinations_are_one_line_and_exit_2(tmp_path, capsys, flags, word):
    out = tmp_path / "out"
    code = main(["plan", "--calibrate", *flags, "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1 and word in err, err
    assert "--calibrate" in err
    assert not out.exists()  # refused before any work


# ---------------------------------------------------------------------------------------------
# a real plan: the box of the mission tests


@pytest.fixture(scope="module")
def box_plan(tmp_path_factory):
    """``optcover plan --calibrate`` of a 0.6 m box with the bundled robot (two solves)."""
    tmp = tmp_path_factory.mktemp("calibrate")
    mesh = trimesh.creation.box(extents=(0.6, 0.6, 0.8))
    mesh.apply_translation((0, 0, 0.4))
    path = tmp / "box.stl"
    mesh.export(path)
    out = tmp / "out"
    code = main(
        ["plan", str(path), "--out", str(out), "--no-pictures", "--point-spacing", "0.15",
         "--no-progress", "--calibrate"]
    )  # fmt: skip
    assert code == 0
    return out / "plan.json"


def test_calibrate_on_a_box_keeps_the_shorter_measured_mission(box_plan, capsys):
    plan = json.loads(box_plan.read_text())
    mission = plan["mission"]
    record = mission["calibration"]
    solves, kept = record["solves"], record["kept"]
    assert set(solves) == {"initial", "calibrated"}
    assert mission["measured"]["total_s"] == pytest.approx(solves[kept]["measured_s"])
    assert solves[kept]["measured_s"] == min(s["measured_s"] for s in solves.values()) or (
        kept == "initial" and solves["calibrated"]["covered"] < solves["initial"]["covered"]
    )
    # the fit: the measured stops less their drive, recomputed here
    stops = mission["stops"] if kept == "initial" else None
    if stops is not None:
        n = np.array([len(s["views"]) for s in stops])
        t = np.array([s["total_s"] - s["drive_s"] for s in stops])
        fit = record["fit"]
        assert np.sqrt(np.mean((t - fit["stop_s"] - fit["view_s"] * n) ** 2)) == pytest.approx(
            fit["residual_s"]
        )
    # objective and estimate are the kept solve's; the options are those given
    used = (solves[kept]["stop_s"], solves[kept]["view_s"])
    assert (
        plan["objective"]["time_model"]["stop_s"],
        plan["objective"]["time_model"]["view_s"],
    ) == used
    assert mission["stops_s"] == pytest.approx(used[0] * len(plan["bases"]))
    assert plan["options"]["time_model"]["calibrate"] is True
    assert plan["options"]["time_model"]["stop_s"] == 20.0
    options, _ = load_config(box_plan)  # --config plan.json calibrates again
    assert options.time_model.calibrate
    report = check_plan(plan, plan_path=box_plan)
    for name in ("options", "claims", "mission_times", "mission_continuity"):
        assert report[name].ok and report[name].n_checked > 0, report.format_report()


def test_a_tampered_calibration_record_is_caught(box_plan):
    plan = json.loads(box_plan.read_text())
    record = plan["mission"]["calibration"]
    bad = copy.deepcopy(plan)
    other = "initial" if record["kept"] == "calibrated" else "calibrated"
    bad["mission"]["calibration"]["kept"] = other
    assert not check_plan(bad, plan_path=box_plan)["options"].ok
    bad = copy.deepcopy(plan)
    bad["objective"]["time_model"]["stop_s"] += 1.0
    assert not check_plan(bad, plan_path=box_plan)["options"].ok
