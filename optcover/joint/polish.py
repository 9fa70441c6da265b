"""Polish a verified answer: with its bases fixed (and then with each one left out in turn), choose
again the fewest views those bases verifiably serve, and keep what lowers the objective.

With the bases fixed the joint model is small (only the views those few bases reach), so HiGHS
solves it exactly in well under a second where the whole model stops on its time limit; each
polished answer is verified lazily again (:class:`~optcover.joint.lazy.LazyVerification`, the same
check, whose answers the verifier caches), a round's failed views replaced by views of the same
cost the fixed bases verifiably serve where there are such (a repair at no extra cost: the
round's solve, exact to its MIP gap, then bounds the attempt). A polished answer is kept only if
it sees every point the original saw and costs less.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np
from scipy import sparse

from .lazy import LazyVerification
from .problem import JointProblem
from .verified import VerifiedPlan

log = logging.getLogger(__name__)


def _cost(plan: VerifiedPlan) -> float:
    return plan.problem.objective(plan.views, plan.bases)


def polish(
    plan: VerifiedPlan,
    check: Callable,
    solve: Callable,
    max_rounds: int,
    order: Callable | None = None,
    drop: bool = True,
    alike: Callable | None = None,
    max_drops: int | None = None,
    beat: float | None = None,
    repair_checks: int = 20,
    ahead: dict | None = None,
) -> VerifiedPlan:
    """The best of ``plan`` and its polished variants (see the module docstring).

    Parameters
    ----------
    plan : VerifiedPlan
        A verified answer (its ``problem`` holds the pairs still allowed).
    check, order, alike : callables
        As for :class:`LazyVerification`.
    solve : callable
        ``solve(problem, warm) -> JointSolution`` for the small fixed-base models.
    max_rounds : int
    drop : bool
        Also try leaving out each base in turn (fewest views first).
    max_drops : int, optional
        Leave out at most this many bases in turn (the least loaded; None: every one). Each try
        is a solve and a lazy verification: on the bunny's 39 bases, trying all took 104 s.
    beat : float, optional
        A variant must cost less than this too (another answer's cost, which a variant of
        ``plan`` is only useful to beat): an attempt stops once its bound reaches it. Measured
        on the bundled tank with the mission: polishing the repair the lazy verification passed
        over took 6.4 s (seed 0) and 4.1 s (seed 1) to end above the polished answer's cost.
        A variant cheaper than ``plan`` but not than ``beat`` is not kept, so the bases left
        out in turn are those of ``plan`` (not of that variant): what it returns may differ from
        a polish without ``beat`` that beat ``beat`` only after such a step (seeds 0 and 1 of
        the tank: the same plans).
    repair_checks : int
        New pair checks an attempt's round may spend per failed view on a repair of the same
        cost (:class:`LazyVerification`'s ``repair_checks``, at ``repair_gap`` 0; 0: solve
        again instead). Measured on the bundled tank with its mission, seed 0: without it, both
        attempts stopped at ``max_rounds`` (8 solves each, one more failing view a round; 7.7 s)
        and the plan kept 448 s; with it, 2.1 s and 440 s.
    ahead : dict, optional
        ``prefetch``, ``lookahead`` and ``lookahead_depth`` of each attempt's
        :class:`LazyVerification`: where its checks are computed (on an executor's workers, in
        the planner).

    Returns
    -------
    VerifiedPlan
    """
    best = plan
    target = plan.problem.seen(plan.views)
    tried: set = set()
    ceiling = math.inf if beat is None else float(beat)

    def cutoff() -> float:
        return min(_cost(best), ceiling) - 1e-9

    def attempt(bases, below) -> VerifiedPlan | None:
        key = tuple(sorted(int(b) for b in bases))
        if key in tried or not key:
            return None
        tried.add(key)
        return solve_with_bases(
            plan.problem, key, target, check, solve, max_rounds, order=order, alike=alike,
            cutoff=below, repair_checks=repair_checks, ahead=ahead,
        )  # fmt: skip

    improved = attempt(plan.bases, cutoff())
    if improved is not None and _cost(improved) < cutoff():
        best = improved
    if drop:
        load = {b: 0 for b in best.bases.tolist()}
        for b in best.assignment.values():
            load[b] += 1
        ranked = sorted(load, key=lambda b: (load[b], b))
        for base in ranked if max_drops is None else ranked[:max_drops]:
            if base not in best.bases:
                continue
            result = attempt(np.setdiff1d(best.bases, [base]), cutoff())
            if result is not None and _cost(result) < cutoff():
                best = result
    if best is not plan:
        log.info(
            "polish: %d views from %d bases -> %d views from %d bases (objective %.6g -> %.6g)",
            len(plan.views), len(plan.bases), len(best.views), len(best.bases), _cost(plan),
            _cost(best),
        )  # fmt: skip
    return best


def solve_with_bases(
    problem: JointProblem,
    bases,
    target: np.ndarray,
    check: Callable,
    solve: Callable,
    max_rounds: int,
    order: Callable | None = None,
    alike: Callable | None = None,
    cutoff: float | None = None,
    repair_checks: int = 20,
    ahead: dict | None = None,
) -> VerifiedPlan | None:
    """The least-cost views that ``bases`` verifiably serve, seeing every point of ``target``:
    the joint model restricted to those bases, solved exactly and verified lazily; None if those
    bases cannot see ``target`` (or, with ``cutoff``, cannot end below it).

    Parameters
    ----------
    problem : JointProblem
        The model (its reach without the pairs forbidden so far).
    bases : sequence of int
    target : (n_points,) int
        What must stay seen: ``problem.seen(views)`` of the answer being replaced.
    check, solve, max_rounds, order, alike, repair_checks
        As for :func:`polish`.
    cutoff : float, optional
        Stop at the first bound not below it (an attempt that cannot improve).
    ahead : dict, optional
        As for :func:`polish`.
    """
    mask = np.zeros(problem.n_bases, dtype=np.float64)
    mask[[int(b) for b in bases]] = 1.0
    sub_reach = (problem.reach.tocsr() @ sparse.diags(mask)).astype(bool).tocsr()
    sub_reach.eliminate_zeros()
    sub = JointProblem(problem.matrix, sub_reach, problem.view_cost, problem.base_cost)
    if (sub.seen(sub.usable) < target).any():
        return None  # these bases cannot see all the original saw
    # a round's failed views are replaced only at no extra cost (the solve's bound then holds
    # for it); a costlier repair is the incumbent while the loop solves again
    result = LazyVerification(
        sub, check, solve, max_rounds, order=order, repair_checks=repair_checks, repair_gap=0.0,
        alike=alike, cutoff=cutoff, trial=True, **(ahead or {}),
    ).run()  # fmt: skip
    if result.stopped or (sub.seen(result.views) < target).any():
        return None
    return result
