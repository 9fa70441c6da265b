"""The calibrated objective (option ``time_model.calibrate``, ``optcover plan --calibrate``).

Solve; measure the plan's executable mission; fit ``stop_s`` and ``view_s`` to its stops
(:func:`optcover.mission.calibrate.fit_time_model`); solve the same problem again (the pool, the
base grid, the capability map and the verifier's answers are reused: only the joint model's costs
change) with the fitted costs; keep the plan whose **measured** mission is shorter, provided it
covers at least as many points.

The kept plan records, under ``mission.calibration`` (:func:`calibration_record`), the fit and
both solves; its ``objective.time_model`` and mission estimate are those of the solve that made
it, its ``options`` the options given (``time_model.calibrate`` on, the costs the first solve
used), so ``--config plan.json`` runs the same two solves again and keeps the same plan.
"""

from __future__ import annotations

import dataclasses
import logging
import time

from ..config import options as cfg
from ..errors import InternalError
from ..mission.calibrate import TimeFit, fit_time_model
from ..mission.record import mission_from_json
from ..plan.record import Plan

log = logging.getLogger(__name__)

#: Names of the two solves in ``mission.calibration``.
INITIAL, CALIBRATED = "initial", "calibrated"


def solve_calibrated(problem, solve=None) -> Plan:
    """Solve, fit the time model to the measured mission, solve again, keep the shorter mission.

    Parameters
    ----------
    problem : optcover.planner.JointInput
        Built with ``time_model.calibrate`` on (validated: the joint pipeline, the ``time``
        objective, ``verify`` and ``mission.enabled``).
    solve : callable, optional
        ``solve(problem) -> Plan`` (default :func:`optcover.joint.pipeline.solve_joint_plan`).

    Returns
    -------
    Plan
        The kept plan, with ``mission.calibration`` and ``timings_s["calibration"]`` (the seconds
        of the solve not kept).
    """
    if solve is None:
        from .pipeline import solve_joint_plan as solve
    given = problem.options
    plain = cfg.replace(given, time_model=cfg.replace(given.time_model, calibrate=False))
    t0 = time.perf_counter()
    first = solve(dataclasses.replace(problem, options=plain))
    first_s = time.perf_counter() - t0
    fit = fit_time_model(mission_from_json(_mission(first)))
    stop_s, view_s = fit.costs()
    tm = plain.time_model
    solves = {INITIAL: _summary(first, tm.stop_s, tm.view_s, first_s)}
    second = None
    if (stop_s, view_s) != (tm.stop_s, tm.view_s):
        fitted = cfg.replace(plain, time_model=cfg.replace(tm, stop_s=stop_s, view_s=view_s))
        cfg.validate_options(fitted)
        t0 = time.perf_counter()
        second = solve(dataclasses.replace(problem, options=fitted))
        solves[CALIBRATED] = _summary(second, stop_s, view_s, time.perf_counter() - t0)
    kept = _choose(solves)
    record = calibration_record(fit, solves, kept)
    log.info(
        "calibrated: stop_s %.3g s, view_s %.3g s (residual %.3g s); measured mission %.1f s -> "
        "%s; kept the %s plan",
        fit.stop_s, fit.view_s, fit.residual_s, solves[INITIAL]["measured_s"],
        f"{solves[CALIBRATED]['measured_s']:.1f} s" if CALIBRATED in solves else "not solved again",
        kept,
    )  # fmt: skip
    plan, other = (first, second) if kept == INITIAL else (second, first)
    timings = dict(plan.timings_s)
    if other is not None:  # the seconds of the solve not kept
        timings["calibration"] = round(
            solves[CALIBRATED if kept == INITIAL else INITIAL]["solve_s"], 4
        )
        timings["total"] = round(timings.get("total", 0.0) + timings["calibration"], 4)
    extra = dict(plan.extra)
    extra["mission"] = {**extra["mission"], "calibration": record}
    return dataclasses.replace(plan, options=cfg.to_dict(given), timings_s=timings, extra=extra)


def _mission(plan: Plan) -> dict:
    mission = plan.extra.get("mission") or {}
    if "stops" not in mission:  # the options' relation requires the mission: a bug if absent
        raise InternalError("calibration: the plan has no measured mission to fit")
    return mission


def _summary(plan: Plan, stop_s: float, view_s: float, seconds: float) -> dict:
    mission = _mission(plan)
    return {
        "stop_s": float(stop_s),
        "view_s": float(view_s),
        "measured_s": float(mission["measured"]["total_s"]),
        "estimate_s": float(mission["time_s"]),
        "views": int(plan.n_viewpoints),
        "bases": int(plan.n_bases),
        "covered": int(plan.coverage["covered"]),
        "solve_s": float(seconds),
    }


def _choose(solves: dict) -> str:
    """The calibrated solve if its measured mission is shorter and it covers as many points."""
    first, second = solves[INITIAL], solves.get(CALIBRATED)
    if (
        second is not None
        and second["covered"] >= first["covered"]
        and second["measured_s"] < first["measured_s"]
    ):
        return CALIBRATED
    return INITIAL


def calibration_record(fit: TimeFit, solves: dict, kept: str) -> dict:
    """``mission.calibration``: ``fit`` (:meth:`TimeFit.to_json`, fitted to the initial solve's
    mission), ``solves`` (``initial`` and, unless the fit gave the same costs, ``calibrated``:
    each its ``stop_s``, ``view_s`` (the costs it used), ``measured_s``, ``estimate_s``, ``views``,
    ``bases``, ``covered``, ``solve_s``), ``kept`` (which one the plan is) and ``saved_s``
    (the initial measured mission less the kept one)."""
    return {
        "fit": fit.to_json(),
        "solves": solves,
        "kept": kept,
        "saved_s": float(solves[INITIAL]["measured_s"] - solves[kept]["measured_s"]),
    }


def calibration_line(plan: Plan) -> str | None:
    """One line for the command line's summary (None for a plan made without calibration)."""
    record = (plan.extra.get("mission") or {}).get("calibration")
    if not record:
        return None
    fit, solves = record["fit"], record["solves"]
    after = solves.get(CALIBRATED)
    return (
        f"  calibrated: stop_s {fit['stop_s']:.2f} s, view_s {fit['view_s']:.2f} s fitted to the "
        f"measured mission (residual {fit['residual_s']:.2f} s per stop); measured mission "
        f"{solves[INITIAL]['measured_s']:.0f} s with the options' costs, "
        + (f"{after['measured_s']:.0f} s with the fitted ones" if after else "the same costs")
        + f": kept the {record['kept']} plan"
    )
