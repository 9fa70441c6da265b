"""The joint planner's mission stage: the verified, refined and routed answer handed to
:class:`optcover.mission.build.MissionBuilder`, and the mission's part of ``plan.json``.

The stage runs after the lazy verification (and polish, refinement, route). Pairs whose mission
fails (no arm motion; no IK branch free at the parking tolerance) go back to the lazy verification
as failed pairs (:meth:`optcover.joint.lazy.LazyVerification.fail`), which solves again without
them; the planner (:func:`optcover.joint.pipeline.solve_joint_plan`) runs that loop.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..plan.reasons import Reason


@dataclass(frozen=True)
class Failed:
    """A pair that failed in the mission, as the lazy verification records a failed check."""

    failure: Reason
    ok: bool = False


def reason_counts(failed: dict) -> str:
    """``"2 NO_MOTION, 1 TOLERANCE"`` over ``{pair: Reason}``."""
    counts = Counter(r.kind.name for r in failed.values())
    return ", ".join(f"{n} {k}" for k, n in counts.most_common()) or "none"


def sight_check(problem):
    """The robot's sight-line screen of a joint problem's pairs
    (:class:`~optcover.robot.occlusion.SightCheck`), or None when ``verification.sight_lines`` is
    off or nothing is verified."""
    from ..robot.occlusion import SightCheck

    if not problem.options.verification.sight_lines or problem.verifier is None:
        return None
    return SightCheck(problem.verifier.model, problem.surface.points, problem.pool.matrix)


def stop_inputs(problem, result, yaws, refined, route) -> list:
    """The :class:`~optcover.mission.build.StopInput` of every base, in route order."""
    from ..mission.build import StopInput

    pool, grid = problem.pool, problem.grid
    sight = sight_check(problem)
    legs = {(leg["from"], leg["to"]): leg for leg in route.get("legs", [])}
    stops, previous = [], None
    for k in route["order"]:
        b = int(result.bases[k])
        members = sorted(v for v, base in result.assignment.items() if base == b)
        if refined is not None:
            here = refined.bases[k]
            checks = dict(zip(members, here.checks))
            xy = np.asarray(here.xy, dtype=float)
        else:
            checks = {v: result.checks[v] for v in members}
            xy = np.asarray(grid.xy[b], dtype=float)
        leg = None
        if previous is not None:
            found = legs.get((previous, k))
            if found is not None and found["path"] is not None and len(found["path"]):
                leg = np.asarray(found["path"], dtype=float).reshape(-1, 2)
        previous = k
        idx = np.array(members, dtype=int)
        stops.append(
            StopInput(
                base=b,
                xy=xy,
                yaw=float(yaws[b]),
                views=tuple(int(v) for v in members),
                positions=pool.positions[idx].reshape(-1, 3),
                directions=pool.directions[idx].reshape(-1, 3),
                q=np.array([checks[v].q for v in members], dtype=float).reshape(len(members), -1),
                leg=leg,
                targets=None if sight is None else tuple(sight.targets(v) for v in members),
            )
        )
    return stops


def build_mission(builder, problem, result, yaws, refined, route, executor=None):
    """The mission of the answer (:class:`~optcover.mission.build.MissionResult`; view keys are
    candidate indices), its stops' arm parts on ``executor``'s workers when it has them."""
    return builder.build(stop_inputs(problem, result, yaws, refined, route), executor)


def renumbered(mission, index: dict):
    """``mission`` with its view keys replaced by ``index[key]`` (the plan's viewpoint indices)
    and each stop's base key (a base pose of the grid) by its index in the plan's ``bases``
    (stop ``i`` is base ``i``: both are in route order)."""
    from ..mission.record import DRIVE

    def key(v):
        return v if v == DRIVE else int(index[int(v)])

    stops = []
    for i, s in enumerate(mission.stops):
        motions = tuple(
            dataclasses.replace(m, start=key(m.start), end=key(m.end)) for m in s.motions
        )
        views = tuple(key(v) for v in s.views)
        stops.append(dataclasses.replace(s, base=i, views=views, motions=motions))
    return dataclasses.replace(mission, stops=tuple(stops))


def mission_record(result, index: dict, model_estimate: dict, failed: dict, resolves: int) -> dict:
    """The ``mission`` section of ``plan.json``: the model's estimate (``stops_s``, ``views_s``,
    ``drive_s``, ``time_s``), the mission (:func:`optcover.mission.record.mission_to_json`:
    ``stops`` and the ``measured`` components), ``difference_s`` (measured total less the
    estimate's ``time_s``), ``stage`` (its statistics) and ``failed_pairs`` (the pairs that failed
    in the mission and were solved around, by reason)."""
    from ..mission.record import mission_to_json

    mission = renumbered(result.mission, index)
    out = {**model_estimate, **mission_to_json(mission)}
    out["difference_s"] = float(out["measured"]["total_s"] - model_estimate["time_s"])
    stats = dict(result.stats)
    out["stage"] = {
        **{k: (float(v) if isinstance(v, float) else v) for k, v in stats.items()},
        "resolves": int(resolves),
    }
    out["failed_pairs"] = {
        kind: n for kind, n in Counter(r.kind.value for r in failed.values()).most_common()
    }
    return out
