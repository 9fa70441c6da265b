"""The ``options`` check: the plan's sections agree with the options it records it was made with.

A plan states its sensor and robot twice: in ``sensor`` / ``robot`` (what every other check uses)
and in ``options`` (what ``--config plan.json`` plans again with). A plan whose ``sensor`` was
edited, or whose options no longer describe it, is caught here. Compared, each only when both
sides are recorded:

- ``sensor.{d_min, d_max, incidence_deg, fov_deg}`` = ``options.sensor.*``;
- ``robot.{radius, arm_base_height, body_height, camera_frame, optical_axis}`` =
  ``options.robot.*``; ``robot.arm_reach`` = ``options.robot.arm_reach`` unless the latter is null
  (the sequential pipeline then records the robot config's measured reach it used);
- ``seed``, ``strategy`` = ``options.seed``, ``options.strategy``;
- ``mesh.ground.dropped`` = ``options.ground``; ``verification.ik`` = ``options.verify``;
- joint pipeline: ``objective.name`` = ``options.objective``, ``objective.time_model`` =
  ``options.time_model``, ``objective.base_step_m`` = ``options.joint.base_step``,
  ``objective.candidates_per_patch`` = ``options.pool.candidates_per_patch``.
- a plan made with ``time_model.calibrate`` (``mission.calibration``): its
  ``objective.time_model.{stop_s, view_s}`` are the kept solve's costs
  (``mission.calibration.solves[kept]``), the options' are the initial solve's; the kept solve's
  ``measured_s`` is ``mission.measured.total_s``, and it is the shorter of the two.
"""

from __future__ import annotations

import math

from .report import CheckResult, Tally, skip_result

#: (path in the plan, path in ``options``); a path is a tuple of keys.
PAIRS = (
    *((("sensor", k), ("sensor", k)) for k in ("d_min", "d_max", "incidence_deg", "fov_deg")),
    *(
        (("robot", k), ("robot", k))
        for k in ("radius", "arm_base_height", "body_height", "camera_frame", "optical_axis")
    ),
    (("seed",), ("seed",)),
    (("strategy",), ("strategy",)),
    (("mesh", "ground", "dropped"), ("ground",)),
    (("verification", "ik"), ("verify",)),
    (("objective", "name"), ("objective",)),
    *(
        (("objective", "time_model", k), ("time_model", k))
        for k in ("stop_s", "view_s", "drive_speed")
    ),
    (("objective", "base_step_m"), ("joint", "base_step")),
    (("objective", "candidates_per_patch"), ("pool", "candidates_per_patch")),
)

_MISSING = object()


def _get(data, path):
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return _MISSING
        data = data[key]
    return data


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    return a == b


def check_options(plan: dict) -> CheckResult:
    """The ``options`` check (see the module docstring)."""
    options = plan.get("options")
    if not isinstance(options, dict) or not options:
        return skip_result("options", "the plan records no options")
    t = Tally("options")
    calibration = _get(plan, ("mission", "calibration"))
    calibrated = isinstance(calibration, dict)
    if calibrated:
        _check_calibration(t, plan, calibration)
    for where, key in PAIRS:
        stated, option = _get(plan, where), _get(options, key)
        if stated is _MISSING or option is _MISSING:
            continue
        if calibrated and where[:2] == ("objective", "time_model") and key[1] != "drive_speed":
            solves = (
                calibration.get("solves") if isinstance(calibration.get("solves"), dict) else {}
            )
            used = _get(solves, (calibration.get("kept"), key[1]))
            initial = _get(solves, ("initial", key[1]))
            t.check(
                _same(stated, used) and _same(initial, option),
                f"objective.time_model.{key[1]} is {stated!r} and options.time_model.{key[1]} "
                f"{option!r}; the calibration's kept solve used {used!r}, its initial one "
                f"{initial!r}",
            )
            continue
        t.check(
            _same(stated, option),
            f"{'.'.join(where)} is {stated!r}, options.{'.'.join(key)} is {option!r}",
        )
    reach, option = _get(plan, ("robot", "arm_reach")), _get(options, ("robot", "arm_reach"))
    if reach is not _MISSING and option is not _MISSING and option is not None:
        t.check(
            _same(reach, option),
            f"robot.arm_reach is {reach!r}, options.robot.arm_reach is {option!r}",
        )
    return t.result()


def _check_calibration(t: Tally, plan: dict, calibration: dict) -> None:
    """The kept solve is the plan's mission, and the shorter measured one."""
    solves, kept = calibration.get("solves"), calibration.get("kept")
    if not isinstance(solves, dict) or not isinstance(solves.get(kept), dict):
        t.check(False, f"mission.calibration.kept {kept!r} names none of its solves")
        return
    measured = _get(plan, ("mission", "measured", "total_s"))
    t.check(
        _same(solves[kept].get("measured_s"), measured),
        f"mission.calibration.solves.{kept}.measured_s is {solves[kept].get('measured_s')!r}, "
        f"mission.measured.total_s {measured!r}",
    )
    if "calibrated" not in solves:  # the fit gave the options' own costs: one solve
        return
    try:
        first, second = solves["initial"], solves["calibrated"]
        better = float(second["measured_s"]) < float(first["measured_s"]) and int(
            second["covered"]
        ) >= int(first["covered"])
    except (KeyError, TypeError, ValueError):
        t.check(False, "mission.calibration: a solve lacks its measured_s or covered")
        return
    t.check(  # the calibrated solve is kept iff its measured mission is shorter, covering as much
        better == (kept == "calibrated"),
        f"mission.calibration kept the {kept} solve: not the shorter measured mission of those "
        "covering the most points",
    )
