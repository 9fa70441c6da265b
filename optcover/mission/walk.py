"""The walk that makes a stop's order executable (:func:`walk_stop`): the views ordered over
their IK branches, the order's motions asked of a motion function, branches that cannot be
reached dropped and the stop ordered again."""

from __future__ import annotations

import numpy as np

from ..errors import InternalError
from ..plan.reasons import PairFailure, Reason
from .record import DRIVE

__all__ = ["DETOUR", "walk_stop"]

#: The method of a motion made of two joined at the drive pose.
DETOUR = "detour"


def _unplanned_sibling(branches: dict, owner, drive, motion) -> bool:
    """Whether another branch of the view ``owner = (index, branch)`` reaches the drive pose
    without the planner (straight or via)."""
    i, b = owner
    return any(
        c != b and (res := motion(drive, q, plan=False)) is not None and res.ok
        for c, q in enumerate(branches[i])
    )


def _detour(start, end, out, back) -> tuple:
    """The walk's path entry ``start -> end`` of the motions ``out`` (into the drive pose) and
    ``back`` (out of it), joined there."""
    return start, end, np.vstack([out.path, back.path[1:]]), DETOUR


def walk_stop(stop, branches: dict, motion, drive, cost, order_options, rescue=None):
    """The executed order of ``stop`` (a :class:`~optcover.mission.build.StopInput`) over its
    views' IK ``branches`` ``{view index: (b, nv) configurations}``, with ``motion(qa, qb,
    plan=True)`` (a :class:`~optcover.mission.motion.MotionResult`, or None where only the
    planner could and ``plan`` is False), the drive pose ``drive (nv,)``, the edge ``cost`` and
    ``order_options`` of :func:`~optcover.mission.order.order_stop`: ``(StopOrder, views' indices in order, their
    configurations, [(from, to, path, method), ...], the branches left {index: list}, the
    failed pairs {(view, base): Reason})``, drive pose to drive pose.

    The views are ordered over all their branches (:func:`~.order.order_stop`), then the
    order's motions are found. A motion between two views that is neither straight nor via
    goes through the drive pose where both legs need no planner (measured on the bundled tank,
    seeds 0 and 1: the planner's direct paths, which stop at each waypoint, took longer to
    execute than that detour, 7.5 s against 5.4 and 13.6 against 5.8, and 4 of 6 such plans
    failed after their attempts); else it is planned, and where that fails it goes through the
    drive pose too; a branch that cannot reach the drive pose then is dropped and the stop
    ordered again, and a view left without branches fails (its pair, with the failed motion's
    reason). Only the motions a mission executes are planned: a branch is tested against the
    drive pose only where a motion needs it (lazily). A branch only the planner reaches is
    dropped unplanned where another branch of its view reaches the drive pose without it, and
    the configuration before it does too; else it is first planned from the drive pose (which
    joins every configuration the walk reached) and dropped at once where that fails, though a
    planner stopped by its work limit might have found a motion from the view before (tank,
    seed 2: 23 -> 14 failed plans). A view about to lose its last branch is planned once more
    from the drive pose with ``rescue`` (a larger work limit,
    :attr:`~optcover.config.stages.MissionOptions.rescue_iterations`) before it fails: a failed
    pair makes the planner solve the whole plan again."""
    from .order import order_stop

    branches = {i: list(b) for i, b in branches.items()}
    failed: dict = {}
    rescued: set = set()  # the configurations planned once more (their bytes)
    while True:
        live = sorted(i for i in branches if branches[i])
        order = order_stop(drive, [np.array(branches[i]) for i in live], cost, order_options)
        sequence = [live[k] for k in order.order]
        chosen = [order.branch[k] for k in order.order]
        configs = [branches[i][b] for i, b in zip(sequence, chosen, strict=True)]
        ends = [DRIVE, *[int(stop.views[i]) for i in sequence], DRIVE]
        points = [drive, *configs, drive]
        owner = [None, *zip(sequence, chosen, strict=True), None]
        paths, dropped = [], {}
        for a in range(len(points) - 1 if sequence else 0):  # no views: the arm stays
            res = motion(points[a], points[a + 1], plan=False)
            if res is None and owner[a + 1] is not None:  # a branch the drive pose reaches?
                # "no planner" below: no new plan (``plan=False`` returns a motion found before)
                out = motion(points[a], drive, plan=False) if owner[a] is not None else None
                back = motion(drive, points[a + 1], plan=False)
                if (
                    back is None
                    and (owner[a] is None or (out is not None and out.ok))
                    and _unplanned_sibling(branches, owner[a + 1], drive, motion)
                ):  # another branch of the view, reached from here through the drive pose
                    dropped[owner[a + 1]] = None
                    break  # order again without it
                back = back if back is not None else motion(drive, points[a + 1])
                if not back.ok:
                    dropped[owner[a + 1]] = back.failure
                    break  # order again without it
                if out is not None and out.ok:  # the detour through the drive pose
                    paths.append(_detour(ends[a], ends[a + 1], out, back))
                    continue
            res = res if res is not None else motion(points[a], points[a + 1])
            if res.ok:
                paths.append((ends[a], ends[a + 1], res.path, res.method))
                continue
            out, back = motion(points[a], drive), motion(drive, points[a + 1])
            if out.ok and back.ok:
                paths.append(_detour(ends[a], ends[a + 1], out, back))
                continue
            before = len(dropped)
            for end, res_end in ((a, out), (a + 1, back)):
                if not res_end.ok and owner[end] is not None:
                    dropped.setdefault(owner[end], res_end.failure)
            if len(dropped) == before and not any(owner[e] in dropped for e in (a, a + 1)):
                raise InternalError(f"stop {stop.base}: motion {a} failed with no branch to drop")
            break  # order again without the dropped branches
        if not dropped:
            return order, sequence, configs, paths, branches, failed
        if rescue is not None:  # a view losing its last branch: its first, once more
            for i in sorted({i for i, _ in dropped}):
                q = np.asarray(branches[i][0], dtype=float)
                last = all((i, c) in dropped for c in range(len(branches[i])))
                if last and q.tobytes() not in rescued:
                    rescued.add(q.tobytes())
                    if rescue(drive, q).ok:
                        del dropped[(i, 0)]
        for (i, b), reason in sorted(dropped.items(), key=lambda d: (d[0][0], -d[0][1])):
            del branches[i][b]  # highest branch first: the lower indices stay valid
            if not branches[i]:
                failed[(int(stop.views[i]), int(stop.base))] = reason or Reason(
                    PairFailure.NO_MOTION
                )
