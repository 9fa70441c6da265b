"""Lazy verification: solve the joint model, verify the chosen (base, view) pairs, forbid the
failing ones, solve again from the previous answer, until every chosen pair verifies.

The loop is one object (:class:`LazyVerification`) that owns its state: the pairs verified (cached
answers), the pairs forbidden, the rounds run. Its collaborators are passed in: ``check(view, base)``
answers whether the robot serves a view from a base (IK and collision, in the planner), ``solve(problem,
warm)`` solves a joint model. It never returns an unverified pair: a view is in the answer only with
a base whose check passed.

It ends: every round that solves again has forbidden at least one pair that was allowed before (a
chosen view all of whose chosen bases failed), and there are finitely many pairs. ``max_rounds`` caps
the rounds anyway; when it is reached, the views without a verified base are left out and the answer
says so (``stopped``).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable

import numpy as np

from ..cover.problem import OPTIMAL
from ..errors import InternalError
from .pairs import handed_ahead
from .problem import JointProblem
from .verified import VerifiedPlan, failure_kind, failure_kinds

log = logging.getLogger(__name__)

#: Pairs handed to ``prefetch`` per view at the start of a round, and when a view's pair is not
#: ready (work ahead only: no answer depends on them).
PREFETCH_FIRST, PREFETCH_MORE = 2, 4


class LazyVerification:
    """Solve, verify, forbid, solve again (see the module docstring).

    Parameters
    ----------
    problem : JointProblem
    check : callable
        ``check(view, base) -> result`` with ``result.ok`` (bool) and ``result.failure`` (an
        :class:`optcover.reasons.Reason` or a failure kind; what :attr:`VerifiedPlan.failures`
        counts).
    solve : callable
        ``solve(problem, warm) -> JointSolution``; ``warm`` is ``(views, bases)`` of the previous
        answer or None.
    max_rounds : int
        Most solves.
    order : callable, optional
        ``order(view, bases) -> bases`` in the order to try them (default: as given).
    repair_checks : int
        New pair checks a round may spend, per view left without a verified base, covering what
        those views left uncovered with other views the chosen bases verifiably serve (0: always
        solve again instead). A repaired answer keeps the solve's bases; its objective is
        recomputed from what it uses.
    repair_gap : float
        A repair is returned only within ``1 + repair_gap`` times the round's solve; else it is the
        incumbent, returned when a bound reaches it, a verified solve costs more, or at the end.
    alike : callable, optional
        ``alike(view, base, result) -> iterable of (view, base)``: pairs a failed check says
        are likely to fail too (in the planner: the same capability-map cell, for failures that
        depend only on the pose relative to the base). They are forbidden unchecked (set aside),
        unless they passed a check already. None: only the failed pair itself.
    prefetch : callable, optional
        ``prefetch(pairs)``: the pairs ``(view, base)`` the loop is about to check, in the order it
        would check them, so that they can be computed ahead in parallel (the planner: on Dask
        workers). It must not change any answer: ``check`` still answers every pair, and only the
        pairs it is asked for count as checked.
    lookahead : callable, optional
        ``lookahead(pairs)``: as ``prefetch``, but it returns at once, and ``check`` waits for the
        pair it is asked for while the rest are computed (the planner: a task a check on Dask
        workers). The repair, which checks one pair at a time in an order only its answers end,
        hands it the next ``lookahead_depth`` pairs as it goes. It must not change any answer.
    lookahead_depth : int
        Pairs of the repair's order kept handed to ``lookahead``, the one it checks included.
    cutoff : float, optional
        Stop (``stopped``, nothing verified that round) as soon as a solve's proven lower bound
        reaches it: every answer the loop could still return costs at least that bound (each
        round only forbids pairs), so a caller that wants an answer cheaper than ``cutoff`` (the
        polish) learns at once that there is none.
    trial : bool
        A trial whose stopped answer the caller drops (the polish's attempts): its stop is
        logged at debug level, not as a warning.
    coarse : callable, optional
        ``coarse(problem, warm) -> JointSolution``, a cheaper solve (a looser MIP gap) for the
        rounds before the first verified answer (one whose pairs all verify, or a round's
        repair): those answers mostly fail, and proving each one optimal is wasted. From the
        first verified answer on (unless its solve proved it optimal: then it is the answer),
        ``solve`` solves, warm-started with it, and that answer is kept unless a verified one
        costs less (it is also the answer when ``max_rounds`` stops the loop; the switch counts
        as no extra round: each solve is one). None: ``solve`` throughout.
    """

    def __init__(
        self,
        problem: JointProblem,
        check: Callable,
        solve: Callable,
        max_rounds: int = 100,
        order: Callable | None = None,
        repair_checks: int = 20,
        alike: Callable | None = None,
        prefetch: Callable | None = None,
        cutoff: float | None = None,
        trial: bool = False,
        repair_gap: float = 0.05,
        coarse: Callable | None = None,
        lookahead: Callable | None = None,
        lookahead_depth: int = 6,
    ):
        self._problem = problem
        self._lookahead = lookahead
        self.lookahead_depth = int(lookahead_depth)
        self._coarse = coarse
        self.cutoff = None if cutoff is None else float(cutoff)
        self.trial = bool(trial)
        self._prefetch = prefetch
        self._asked: set[tuple[int, int]] = set()  # pairs handed to ``prefetch``
        self._alike = alike
        self.set_aside: set[tuple[int, int]] = set()
        self._check = check
        self._solve = solve
        self._order = order
        self.max_rounds = int(max_rounds)
        self._reach = problem.reach.tocsr().astype(bool).copy()
        self._reach.sort_indices()
        self.results: dict[tuple[int, int], object] = {}
        self.forbidden: set[tuple[int, int]] = set()
        self._pending: list[tuple[int, int]] = []  # forbidden, not yet out of ``_reach``
        self.rounds = 0
        self.repair_checks = int(repair_checks)
        self.repair_gap = float(repair_gap)
        #: the cheapest repaired answer a run passed over for a cheaper verified solve (or None):
        #: another start for the polish, whose bases it may choose better from
        self.alternative: VerifiedPlan | None = None

    def _result(self, view: int, base: int):
        key = (view, base)
        if key not in self.results:
            result = self._check(view, base)
            self.results[key] = result
            if not result.ok and self._alike is not None:
                self._set_aside(self._alike(view, base, result))
        return self.results[key]

    def _bases_to_try(self, problem, solution, view: int) -> list:
        """The chosen bases serving ``view``, in the order the loop tries them."""
        bases = problem.serving(view, solution.bases)
        if self._order is not None and len(bases) > 1:
            bases = self._order(view, bases)
        # pairs that passed before first: no new check needed
        return sorted(
            (int(b) for b in bases),
            key=lambda b: 0 if getattr(self.results.get((view, b)), "ok", False) else 1,
        )

    def _ahead(self, tries, depth: int) -> None:
        """Hand ``prefetch`` the first ``depth`` pairs still to check of each ``(view, bases)``."""
        if self._prefetch is None:
            return
        pairs = []
        for view, bases in tries:
            todo = [
                (view, b) for b in bases
                if (view, b) not in self.results and (view, b) not in self.set_aside
            ]  # fmt: skip
            pairs.extend(todo[:depth])
        if pairs:
            self._hand(self._prefetch, pairs)

    def _hand(self, to, pairs) -> None:
        """Hand ``pairs`` to ``prefetch`` or ``lookahead`` (``to``), remembered as asked."""
        self._asked.update(pairs)
        to(pairs)

    def _set_aside(self, pairs) -> None:
        """Forbid unchecked pairs alike to a failed one (never one that passed)."""
        pairs = [(int(v), int(b)) for v, b in pairs]
        fresh = [
            p for p in pairs
            if p not in self.forbidden and getattr(self.results.get(p), "ok", None) is not True
        ]  # fmt: skip
        if fresh:
            self.set_aside.update(p for p in fresh if p not in self.results)
            self._forbid(fresh)

    def take_alternative(self) -> VerifiedPlan | None:
        """The repaired answer the last run passed over (:attr:`alternative`), handed out once."""
        alternative, self.alternative = self.alternative, None
        return alternative

    def _current(self) -> JointProblem:
        """The model less every pair forbidden so far."""
        if self._pending:
            reach = self._reach.copy()  # the answers handed out keep the matrix they were given
            for view, base in self._pending:
                row = slice(reach.indptr[view], reach.indptr[view + 1])
                k = np.searchsorted(reach.indices[row], base)
                if k < row.stop - row.start and reach.indices[row.start + k] == base:
                    reach.data[row.start + k] = False
            reach.eliminate_zeros()
            self._reach, self._pending = reach, []
        p = self._problem
        return JointProblem(p.matrix, self._reach, p.view_cost, p.base_cost)

    def _forbid(self, pairs) -> None:
        for pair in pairs:
            if pair not in self.forbidden:
                self.forbidden.add(pair)
                self._pending.append(pair)

    def fail(self, failures: dict) -> None:
        """Record pairs that failed a later check (the mission's arm motions, in the planner) as
        failed and forbid them: the next :meth:`run` solves without them.

        Parameters
        ----------
        failures : dict
            ``(view, base) -> result`` with ``result.ok`` False and its ``failure``.
        """
        for (view, base), result in failures.items():
            if getattr(result, "ok", True):
                raise InternalError(f"pair {view, base} recorded as failed is ok")
            self.results[(int(view), int(base))] = result
        self._forbid([(int(v), int(b)) for v, b in failures])

    def run(self) -> VerifiedPlan:
        """Run the loop to its end; returns the verified answer. Run again after :meth:`fail`:
        it solves once more without the newly failed pairs (the rounds count on)."""
        warm = None
        incumbent = None  # (cost, solution, problem, assignment, checks): a costly repair
        verified = None  # the same for the verified answer the coarse rounds ended with
        coarse = self._coarse is not None
        self.alternative = None
        while True:
            self.rounds += 1
            problem = self._current()
            solution = (self._coarse if coarse else self._solve)(problem, warm)
            if self.cutoff is not None and solution.lower_bound >= self.cutoff:
                return self._answer(solution, problem, {}, {}, stopped=True)
            if incumbent is not None and solution.lower_bound >= incumbent[0] - 1e-9:
                return self._settle(solution, None, verified, incumbent)  # nothing is cheaper
            if verified is not None and solution.objective >= verified[0] - 1e-9:
                # the tight solve, warm-started with the verified answer, finds nothing cheaper
                return self._settle(solution, None, verified, incumbent)
            assignment, checks, failed, unserved = {}, {}, [], []
            tries = [(int(view), self._bases_to_try(problem, solution, int(view)))
                     for view in solution.views]  # fmt: skip
            self._ahead(tries, PREFETCH_FIRST)
            for view, bases in tries:
                for k, base in enumerate(bases):
                    if (view, base) in self.set_aside:
                        continue  # alike to a failed pair: not checked
                    if (view, base) not in self.results and (view, base) not in self._asked:
                        self._ahead([(view, bases[k:])], PREFETCH_MORE)
                    result = self._result(view, base)
                    if result.ok:
                        assignment[view], checks[view] = base, result
                        break
                    failed.append((view, base))
                else:
                    unserved.append(view)
            if failed:
                self._forbid(failed)
            warm = (np.array(sorted(assignment), dtype=int), solution.bases)
            # a coarse answer not proven optimal, verified or repaired: the tight solve goes on
            # from it (proven optimal, it is the answer: nothing cheaper is left to find)
            go_on = coarse and solution.status != OPTIMAL
            if unserved and self.repair_checks > 0:
                taken, incumbent = self._round_repair(
                    solution, assignment, checks, unserved, incumbent
                )
                if taken is not None and go_on:
                    coarse = False
                    verified = (taken[1].cost(taken[2]), *taken)
                    warm = (np.array(sorted(taken[2]), dtype=int),
                            np.array(sorted(set(taken[2].values())), dtype=int))  # fmt: skip
                    if self.rounds >= self.max_rounds:
                        return self._settle(solution, None, verified, incumbent)
                    continue
                if taken is not None:
                    return self._settle(solution, (taken[1].cost(taken[2]), *taken), verified,
                                        incumbent)  # fmt: skip
            if not unserved:
                # the model as it now stands (less this round's failed pairs): what it cannot
                # cover any more is what the robot failed on
                current = self._current()
                answer = (current.cost(assignment), solution, current, assignment, checks)
                if go_on:
                    coarse, verified = False, answer
                    log.info(
                        "lazy verification round %d: every pair of the coarse solve (objective "
                        "%.6g) verifies; solving to the tight gap from it", self.rounds,
                        answer[0],
                    )  # fmt: skip
                    if self.rounds < self.max_rounds:
                        continue
                    answer = None
                return self._settle(solution, answer, verified, incumbent)
            log.info(
                "lazy verification round %d: %d of %d views have no verified base (failed this "
                "round: %s); %d pairs forbidden in all, solving again",
                self.rounds, len(unserved), len(solution.views), failure_kinds(self.results, failed),
                len(self.forbidden),
            )  # fmt: skip
            if self.rounds >= self.max_rounds:
                if incumbent is not None or verified is not None:
                    return self._settle(solution, None, verified, incumbent)
                # a trial's stop (the polish drops the attempt) is no news for the user
                log.log(
                    logging.DEBUG if self.trial else logging.WARNING,
                    "lazy verification stopped after %d rounds: %d views without a verified base "
                    "are left out",
                    self.rounds, len(unserved),
                )  # fmt: skip
                return self._answer(solution, self._current(), assignment, checks, stopped=True)

    def _settle(self, solution, answer, verified, incumbent) -> VerifiedPlan:
        """The cheapest of the verified answers held, each ``(cost, solution, problem,
        assignment, checks)`` or None: this round's ``answer``, the coarse rounds' ``verified``
        one, the ``incumbent`` repair (the earlier on a tie). The incumbent, when it is not the
        answer, is the polish's second start (:attr:`alternative`). The answer is reported
        with the model as it now stands, and with the last ``solution`` unless it is the
        incumbent (its own round's solve)."""
        held = [k for k in (answer, verified, incumbent) if k is not None]
        best = min(held, key=lambda k: k[0])  # the first of the cheapest
        if incumbent is not None and best is not incumbent:
            self.alternative = self._answer(incumbent[1], self._current(), *incumbent[3:],
                                            stopped=False)  # fmt: skip
        reported = best[1] if best is incumbent else solution
        return self._answer(reported, self._current(), *best[3:], stopped=False)

    def _round_repair(self, solution, assignment, checks, unserved, incumbent):
        """A round's repair: ``(taken, incumbent)``; ``taken`` the repaired ``(solution, problem,
        assignment, checks)`` within ``repair_gap`` of the solve, else None and ``incumbent``
        ``(cost, solution, problem, assignment, checks)`` the cheaper of it and the given one."""
        budget = self.repair_checks * len(unserved)
        fixed, fixed_checks = dict(assignment), dict(checks)
        current = self._current()
        if not self._repair(current, solution.bases, fixed, fixed_checks, budget):
            return None, incumbent
        cost = current.cost(fixed)
        if cost <= (1.0 + self.repair_gap) * solution.objective + 1e-9:
            log.info(
                "lazy verification round %d: %d views without a verified base replaced by "
                "verified views from the chosen bases", self.rounds, len(unserved),
            )  # fmt: skip
            return (solution, current, fixed, fixed_checks), incumbent
        log.info(
            "lazy verification round %d: repairing its %d views without a verified base costs "
            "%.6g against the solve's %.6g: solving again", self.rounds, len(unserved), cost,
            solution.objective,
        )  # fmt: skip
        if incumbent is None or cost < incumbent[0]:
            incumbent = (cost, solution, current, fixed, fixed_checks)
        return None, incumbent

    def repair(self, assignment: dict, checks: dict, dropped) -> tuple[dict, dict] | None:
        """An answer without the ``dropped`` views (pairs that failed after it, already
        :meth:`fail`-ed), what they alone saw covered again by other verified views, from the
        answer's bases first, within ``repair_checks`` new checks per dropped view, and costing
        at most ``1 + repair_gap`` times the answer (as a round repairs): ``(assignment,
        checks)``, new dicts; None if no such repair covers it.

        Parameters
        ----------
        assignment, checks : dict
            The answer's ``view -> base`` and ``view -> check``.
        dropped : iterable of int
            Views that leave it.
        """
        dropped = {int(v) for v in dropped}
        kept = {v: b for v, b in assignment.items() if v not in dropped}
        kept_checks = {v: checks[v] for v in kept}
        bases = np.array(sorted(set(assignment.values())), dtype=int)
        budget = self.repair_checks * max(len(dropped), 1)
        current = self._current()
        if budget <= 0 or not self._repair(current, bases, kept, kept_checks, budget):
            return None
        if current.cost(kept) > (1.0 + self.repair_gap) * current.cost(assignment) + 1e-9:
            return None
        return kept, kept_checks

    def _repair(self, problem: JointProblem, bases, assignment, checks, budget: int) -> bool:
        """Cover what the unserved views left uncovered with other verified views, most new points
        first, within ``budget`` new checks: first only from the chosen bases, then from any base
        (a base that verifies joins the chosen ones). On success the views join ``assignment`` and
        ``checks`` (which are changed only then) and it returns True."""
        matrix = problem.matrix.tocsr()
        covered = np.zeros(problem.n_points, dtype=bool)
        for view in assignment:
            covered[matrix.indices[matrix.indptr[view] : matrix.indptr[view + 1]]] = True
        missing = np.zeros(problem.n_points, dtype=bool)
        missing[problem.coverable] = True
        missing &= ~covered
        chosen = {int(b) for b in bases}
        added, extra_checks = {}, {}
        left = [int(budget)]
        for anywhere in (False, True):
            if not missing.any() or left[0] <= 0:
                break
            self._cover_missing(problem, matrix, chosen, missing, added, extra_checks, left,
                                anywhere)  # fmt: skip
        if missing.any():
            return False
        assignment.update(added)
        checks.update(extra_checks)
        return True

    def _cover_missing(self, problem, matrix, chosen, missing, added, extra, left, anywhere):
        """The greedy loop of :meth:`_repair` over views served by the ``chosen`` bases (or by any
        base when ``anywhere``); changes ``chosen``, ``missing``, ``added``, ``extra``, ``left``."""
        reach = problem.reach.tocsr()
        if anywhere:
            served = problem.usable
        else:
            sub = reach[:, np.array(sorted(chosen), dtype=int)]
            served = np.flatnonzero(np.diff(sub.indptr) > 0)
        while missing.any() and left[0] > 0:
            gain = matrix[served] @ missing.astype(np.int32)
            order = np.argsort(-gain, kind="stable")
            order = order[gain[order] > 0]
            found = False
            pairs = self._in_order(served[order], reach, chosen, anywhere, added)
            for view, base in pairs:
                if (view, base) in self.forbidden:
                    continue
                if (view, base) not in self.results:
                    left[0] -= 1
                result = self._result(view, base)
                if result.ok:
                    added[view], extra[view] = base, result
                    chosen.add(base)
                    missing[matrix.indices[matrix.indptr[view] : matrix.indptr[view + 1]]] = False
                    found = True
                    break
                self._forbid([(view, base)])
                if left[0] <= 0:
                    break
            if not found:
                return

    def _in_order(self, views, reach, chosen, anywhere, added):
        """The pairs :meth:`_cover_missing` tries, in its order: each of ``views`` not yet
        ``added``, from the ``chosen`` bases that reach it, then (``anywhere``) from the others in
        the order the ``order`` collaborator gives. The pairs of a window of
        :attr:`lookahead_depth` not yet checked are handed to ``lookahead`` as it goes
        (:func:`~optcover.joint.pairs.handed_ahead`)."""

        def every():
            for view in views.tolist():
                if view in added:
                    continue
                row = reach.indices[reach.indptr[view] : reach.indptr[view + 1]].tolist()
                mine = [b for b in row if b in chosen]
                others = [b for b in row if b not in chosen] if anywhere else []
                if self._order is not None and len(others) > 1:
                    others = [int(b) for b in self._order(view, np.array(others))]
                for base in mine + others:
                    yield view, int(base)

        if self._lookahead is None:
            return every()

        def known(pair) -> bool:
            return pair in self.results or pair in self.forbidden or pair in self._asked

        hand = functools.partial(self._hand, self._lookahead)
        return handed_ahead(every(), self.lookahead_depth, known, hand)

    def _answer(self, solution, problem, assignment, checks, stopped) -> VerifiedPlan:
        from collections import Counter

        failures = Counter(failure_kind(r) for r in self.results.values() if not r.ok)
        pairs = Counter(
            label
            for key in sorted(self.results)
            if not self.results[key].ok
            for label in getattr(getattr(self.results[key], "failure", None), "pair_labels", ())
        )
        for view, base in assignment.items():  # the invariant the planner relies on
            if not self.results[(view, base)].ok:
                raise InternalError(f"lazy verification would return the failed pair {view, base}")
        return VerifiedPlan(
            solution=solution,
            problem=problem,
            assignment=dict(assignment),
            checks=dict(checks),
            rounds=self.rounds,
            n_forbidden=len(self.forbidden - self.set_aside),
            n_checks=len(self.results),
            n_set_aside=len(self.set_aside),
            set_aside=frozenset(self.set_aside),
            failures=dict(failures.most_common()),
            stopped=stopped,
            failure_pairs=dict(sorted(pairs.items(), key=lambda kv: (-kv[1], kv[0]))),
        )
