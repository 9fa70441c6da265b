"""The joint model of bases and views: exact against brute force, and the lazy verification loop."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from unittest.mock import ANY

import numpy as np
import pytest
from scipy import sparse

from optcover.config.options import JointOptions
from optcover.cover.problem import FEASIBLE
from optcover.errors import ConfigError, InternalError
from optcover.joint import JointProblem, LazyVerification, costs_for, solve_joint
from optcover.plan.reasons import PairFailure, Reason

EXACT = JointOptions(mip_rel_gap=0.0)  # HiGHS closes the gap completely


def brute_force(matrix: np.ndarray, reach: np.ndarray, view_cost: float, base_cost: float):
    """Minimum cost over every subset of bases and views (tiny instances only)."""
    n_views, n_points = matrix.shape
    n_bases = reach.shape[1]
    coverable = matrix[reach.any(axis=1)].any(axis=0)
    best = np.inf
    for nb in range(n_bases + 1):
        for bases in itertools.combinations(range(n_bases), nb):
            served = reach[:, list(bases)].any(axis=1) if bases else np.zeros(n_views, bool)
            views = np.flatnonzero(served)
            # the fewest served views covering the coverable points
            for nv in range(len(views) + 1):
                if base_cost * nb + view_cost * nv >= best:
                    break
                if any(
                    (matrix[list(c)].any(axis=0) >= coverable).all()
                    for c in itertools.combinations(views, nv)
                ):
                    best = base_cost * nb + view_cost * nv
                    break
    return best


def random_instance(rng, n_views=7, n_points=6, n_bases=4, density=0.35, reach_density=0.4):
    matrix = rng.random((n_views, n_points)) < density
    reach = rng.random((n_views, n_bases)) < reach_density
    return matrix, reach


@pytest.mark.parametrize("objective", ["time", "views", "bases"])
@pytest.mark.parametrize("seed", range(12))
def test_ilp_matches_brute_force(objective, seed):
    rng = np.random.default_rng(seed)
    matrix, reach = random_instance(rng)

    @dataclass
    class Tm:
        stop_s: float = 20.0
        view_s: float = 4.0

    view_cost, base_cost = costs_for(objective, Tm(), matrix.shape[1])
    problem = JointProblem(
        sparse.csr_matrix(matrix), sparse.csr_matrix(reach), view_cost, base_cost
    )
    solution = solve_joint(problem, "ilp", options=EXACT)
    expected = brute_force(matrix, reach, view_cost, base_cost)
    assert solution.objective == pytest.approx(expected)
    assert solution.status == "OPTIMAL"
    assert solution.lower_bound <= solution.objective + 1e-9
    # the answer is a real cover, every view served by a chosen base
    coverable = matrix[reach.any(axis=1)].any(axis=0)
    assert (matrix[solution.views].any(axis=0) >= coverable).all()
    for v in solution.views:
        assert reach[v, solution.bases].any()


@pytest.mark.parametrize("seed", range(12))
def test_two_stage_ilp_finds_the_fewest_views(seed):
    # the views objective's first stage is exact: the fewest views brute force finds, each
    # served by a chosen base; its bound holds
    rng = np.random.default_rng(seed)
    matrix, reach = random_instance(rng)
    view_cost, base_cost = costs_for("views", None, matrix.shape[1])
    problem = JointProblem(
        sparse.csr_matrix(matrix), sparse.csr_matrix(reach), view_cost, base_cost
    )
    solution = solve_joint(problem, "ilp", options=EXACT, two_stage=True)
    fewest = brute_force(matrix, reach, 1.0, 0.0)
    assert len(solution.views) == fewest
    lexicographic = brute_force(matrix, reach, view_cost, base_cost)
    assert solution.lower_bound <= lexicographic + 1e-9 <= solution.objective + 2e-9
    problem.verify(solution.views, solution.bases)


@pytest.mark.parametrize("strategy", ["greedy", "greedy_random", "lp"])
def test_two_stage_strategies_give_valid_answers(strategy):
    rng = np.random.default_rng(5)
    matrix, reach = random_instance(rng, n_views=12, n_points=10, n_bases=5)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 1.0, 0.01)
    solution = solve_joint(problem, strategy)
    exact = solve_joint(problem, "ilp", options=EXACT)
    assert solution.objective >= exact.objective - 1e-9
    assert solution.lower_bound <= exact.objective + 1e-9
    coverable = matrix[reach.any(axis=1)].any(axis=0)
    assert (matrix[solution.views].any(axis=0) >= coverable).all()


@pytest.mark.parametrize("seed", range(6))
def test_greedy_completion_keeps_the_feasible_part_and_completes_it(seed):
    from optcover.joint.problem import greedy_completion

    rng = np.random.default_rng(seed)
    matrix, reach = random_instance(rng, n_views=40, n_points=30, n_bases=8, density=0.1)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    coverable = matrix[reach.any(axis=1)].any(axis=0)
    views, bases = greedy_completion(problem)
    problem.verify(views, bases)  # a cover, each view served by a chosen base
    # an optimal answer is kept as it is; with one of its bases gone, it is completed again
    exact = solve_joint(problem, "ilp", options=EXACT)
    views, bases = greedy_completion(problem, exact.views, exact.bases)
    assert views.tolist() == exact.views.tolist() and bases.tolist() == exact.bases.tolist()
    views, bases = greedy_completion(problem, exact.views, exact.bases[1:])
    problem.verify(views, bases)
    assert (matrix[views].any(axis=0) >= coverable).all()


def test_ilp_at_a_tiny_time_limit_still_answers_with_a_cover():
    # too large to solve in a millisecond: the greedy start is what HiGHS returns
    rng = np.random.default_rng(3)
    matrix, reach = random_instance(rng, n_views=3000, n_points=400, n_bases=300, density=0.01,
                                    reach_density=0.02)  # fmt: skip
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    solution = solve_joint(problem, "ilp", time_limit=1e-3)
    problem.verify(solution.views, solution.bases)
    assert solution.status in ("TIME_LIMIT", "FEASIBLE")
    assert solution.lower_bound <= solution.objective


def test_base_stops_traded_against_views():
    # two points; views 0 and 1 each see one point from base 0 and base 1 respectively; view 2
    # sees both but only from base 1: a stop costs more than a view, so base 1 with view 2 alone
    matrix = np.array([[1, 0], [0, 1], [1, 1]], dtype=bool)
    reach = np.array([[1, 0], [0, 1], [0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    solution = solve_joint(problem, "ilp")
    assert solution.bases.tolist() == [1]
    assert solution.views.tolist() == [2]
    assert solution.objective == pytest.approx(24.0)


def test_uncoverable_points_are_reported_not_covered():
    matrix = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=bool)
    reach = np.array([[1], [1], [0]], dtype=bool)  # nothing reaches the view of point 2
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 1.0, 1.0)
    solution = solve_joint(problem, "ilp")
    assert solution.uncoverable.tolist() == [2]
    assert solution.views.tolist() == [0, 1]


def test_point_bases_says_which_base_can_cover_which_point():
    from optcover.joint.rows import point_bases

    # views 0 and 1 served by base 0, view 2 by base 1, view 3 by none
    matrix = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 1], [1, 1, 1]], dtype=bool)
    reach = np.array([[1, 0], [1, 0], [0, 1], [0, 0]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    expected = np.array([[1, 1, 0], [0, 1, 1]], dtype=bool)  # view 3 serves nobody: not counted
    assert np.array_equal(point_bases(problem).toarray(), expected)
    assert np.array_equal(point_bases(problem, [2, 0]).toarray(), expected[:, [2, 0]])


def test_verify_refuses_a_non_cover():
    matrix = np.array([[1, 0], [0, 1]], dtype=bool)
    reach = np.array([[1], [1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 1.0, 1.0)
    with pytest.raises(InternalError, match="uncovered"):
        problem.verify([0], [0])
    with pytest.raises(InternalError, match="no chosen base"):
        problem.verify([0, 1], [])


def test_bad_costs_and_shapes_are_config_errors():
    m = sparse.csr_matrix(np.ones((2, 2), dtype=bool))
    with pytest.raises(ConfigError, match="view_cost"):
        JointProblem(m, m, 0.0, 1.0)
    with pytest.raises(ConfigError, match="disagree"):
        JointProblem(m, sparse.csr_matrix(np.ones((3, 1), dtype=bool)), 1.0, 1.0)
    with pytest.raises(ConfigError, match="objective"):
        costs_for("speed", None, 3)


@dataclass(frozen=True)
class Answer:
    ok: bool
    failure: Reason | None = None


class ScriptedChecker:
    """A fake robot: pairs in ``bad`` fail, every other pair passes; records every call."""

    def __init__(self, bad):
        self.bad = set(bad)
        self.calls = []

    def __call__(self, view, base):
        self.calls.append((view, base))
        ok = (view, base) not in self.bad
        return Answer(ok=ok, failure=None if ok else Reason(PairFailure.COLLISION, f"{view, base}"))


def _solver(strategy="ilp"):
    rounds = []

    def solve(problem, warm):
        rounds.append(warm)
        return solve_joint(problem, strategy, options=EXACT)

    return solve, rounds


def _base_zero_fails():
    """Four views of one point each; base 0 reaches all of them on the map but fails every pair,
    base 1 serves views 0 and 1, base 2 views 2 and 3."""
    matrix = np.eye(4, dtype=bool)
    reach = np.array([[1, 1, 0], [1, 1, 0], [1, 0, 1], [1, 0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    return problem, ScriptedChecker(bad={(v, 0) for v in range(4)})


def test_lazy_verification_forbids_failures_and_re_solves():
    problem, checker = _base_zero_fails()
    solve, rounds = _solver()
    plan = LazyVerification(problem, checker, solve, max_rounds=10, repair_checks=0).run()
    assert plan.rounds == 2  # base 0 alone first, then bases 1 and 2
    assert rounds[1] is not None  # the second solve was warm-started
    assert sorted(plan.bases.tolist()) == [1, 2]
    assert all((v, b) not in checker.bad for v, b in plan.assignment.items())
    assert all(plan.checks[v].ok for v in plan.assignment)
    assert plan.n_forbidden == 4
    # failures are counted by kind, whatever their details
    assert plan.failures == {PairFailure.COLLISION: 4}
    assert len(set(checker.calls)) == len(checker.calls)  # each pair checked once
    assert not plan.stopped


def test_lazy_verification_stops_at_a_cutoff_its_bound_reaches():
    # the first solve (base 0 alone) costs 20 + 16 = 36; the verified answer (bases 1, 2) 56
    problem, checker = _base_zero_fails()
    solve, _ = _solver()
    cut = LazyVerification(problem, checker, solve, max_rounds=10, repair_checks=0, cutoff=36.0)
    plan = cut.run()
    assert plan.stopped and plan.rounds == 1 and not plan.assignment
    assert checker.calls == []  # nothing checked: no answer can cost less than 36
    # below the first bound it runs on, and a cutoff under the verified answer's cost stops it
    # in the second round, before checking the answer it cannot use
    checker = _base_zero_fails()[1]
    plan = LazyVerification(
        problem, checker, solve, max_rounds=10, repair_checks=0, cutoff=56.0
    ).run()
    assert plan.stopped and plan.rounds == 2
    assert len(checker.calls) == 4  # base 0's pairs only
    checker = _base_zero_fails()[1]
    plan = LazyVerification(
        problem, checker, solve, max_rounds=10, repair_checks=0, cutoff=57
    ).run()
    assert not plan.stopped and sorted(plan.bases.tolist()) == [1, 2]


def failing_instances(seed: int, count: int, share: int, n_views: int = 10):
    """``count`` random instances ``(matrix, reach, bad, problem, good)``: ``bad`` one pair in
    ``share`` of the map's pairs, failing; ``good`` the reach without them."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        matrix, reach = random_instance(rng, n_views=n_views, n_points=8, n_bases=4, density=0.4,
                                        reach_density=0.6)  # fmt: skip
        pairs = list(zip(*np.nonzero(reach)))
        bad = {pairs[k] for k in rng.choice(len(pairs), size=len(pairs) // share, replace=False)}
        problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
        good = reach.copy()
        for v, b in bad:
            good[v, b] = False
        yield matrix, reach, bad, problem, good


def test_lazy_verification_never_returns_an_unverified_pair():
    for matrix, _, bad, problem, good in failing_instances(3, 15, share=2):
        checker = ScriptedChecker(bad)
        solve, rounds = _solver()
        plan = LazyVerification(problem, checker, solve, max_rounds=1000).run()
        for view, base in plan.assignment.items():
            assert (view, base) not in bad
        # it ends with every coverable point of the verified pairs covered
        coverable = matrix[good.any(axis=1)].any(axis=0)
        assert (
            (matrix[plan.views].any(axis=0) >= coverable).all()
            if len(plan.views)
            else (not coverable.any())
        )
        assert not plan.stopped
        assert plan.rounds <= len(bad) + 1  # each extra round forbids a new pair


def test_lazy_verification_stops_at_max_rounds_with_only_verified_pairs():
    matrix = np.eye(3, dtype=bool)
    reach = np.ones((3, 3), dtype=bool)
    # every pair fails: the loop can only forbid, round after round
    checker = ScriptedChecker(bad={(v, b) for v in range(3) for b in range(3)})
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 1.0, 1.0)
    solve, _ = _solver()
    plan = LazyVerification(problem, checker, solve, max_rounds=2, repair_checks=0).run()
    assert plan.stopped
    assert plan.rounds == 2
    assert plan.assignment == {}


def _blind(problem, pairs, bound=0.0):
    """The exact answer of ``problem`` without ``pairs`` (view, base), claimed with ``bound`` and
    not proven optimal: what a solve that stops at a loose gap may return."""
    import dataclasses

    without = problem.reach.tolil()
    for view, base in pairs:
        without[view, base] = False
    sub = JointProblem(problem.matrix, without.tocsr(), problem.view_cost, problem.base_cost)
    return dataclasses.replace(
        solve_joint(sub, "ilp", options=EXACT), lower_bound=bound, status=FEASIBLE
    )


def _one_view_or_two():
    """Two points: view 0 sees both and only base 0 serves it (24 s with it); views 1 and 2 see
    one each and base 1 serves both (28 s). The coarse solve knows only the costly answer."""
    matrix = np.array([[1, 1], [1, 0], [0, 1]], dtype=bool)
    reach = np.array([[1, 0], [0, 1], [0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    calls, warms = [], []

    def coarse(p, warm):
        calls.append("coarse")
        return _blind(p, [(0, 0)])  # blind to the cheap answer, as a loose gap may stop short

    def tight(p, warm):
        calls.append("tight")
        warms.append(warm)
        return solve_joint(p, "ilp", options=EXACT)

    return problem, coarse, tight, calls, warms


def test_lazy_verification_solves_tight_from_the_coarse_solves_verified_answer():
    problem, coarse, tight, calls, warms = _one_view_or_two()
    plan = LazyVerification(
        problem, ScriptedChecker(bad=set()), tight, max_rounds=10, coarse=coarse
    ).run()
    assert calls == ["coarse", "tight"]  # coarse only until an answer verifies
    views, bases = warms[0]  # warm-started with the coarse answer
    assert views.tolist() == [1, 2] and bases.tolist() == [1]
    assert plan.assignment == {0: 0} and plan.problem.cost(plan.assignment) == 24.0
    assert not plan.stopped and plan.rounds == 2


def test_a_coarse_answer_proven_optimal_is_the_answer():
    problem, _, tight, calls, _ = _one_view_or_two()

    def proven(p, warm):
        calls.append("coarse")
        return solve_joint(p, "ilp", options=EXACT)

    plan = LazyVerification(problem, ScriptedChecker(set()), tight, coarse=proven).run()
    assert calls == ["coarse"] and plan.assignment == {0: 0}


def test_lazy_verification_keeps_the_coarse_answer_when_the_cheaper_one_fails():
    problem, coarse, tight, calls, _ = _one_view_or_two()
    checker = ScriptedChecker(bad={(0, 0)})
    plan = LazyVerification(problem, checker, tight, max_rounds=10, repair_checks=0,
                            coarse=coarse).run()  # fmt: skip
    # round 2's tight answer (view 0 from base 0) fails; round 3 finds nothing cheaper than the
    # coarse answer, which stands
    assert calls == ["coarse", "tight", "tight"]
    assert plan.assignment == {1: 1, 2: 1} and plan.rounds == 3 and not plan.stopped
    # stopped by max_rounds after the failure: the verified coarse answer, not a stopped one
    problem, coarse, tight, calls, _ = _one_view_or_two()
    plan = LazyVerification(problem, ScriptedChecker(bad={(0, 0)}), tight, max_rounds=2,
                            repair_checks=0, coarse=coarse).run()  # fmt: skip
    assert plan.assignment == {1: 1, 2: 1} and not plan.stopped and plan.rounds == 2


def test_the_switch_to_the_tight_solve_keeps_max_rounds():
    for bad in (set(), {(0, 0)}):
        problem, coarse, tight, calls, _ = _one_view_or_two()
        plan = LazyVerification(problem, ScriptedChecker(bad), tight, max_rounds=1,
                                repair_checks=0, coarse=coarse).run()  # fmt: skip
        assert calls == ["coarse"] and plan.rounds == 1  # one solve at most
        assert plan.assignment == {1: 1, 2: 1} and not plan.stopped  # the verified answer


def test_a_cheaper_repair_passed_over_beats_the_coarse_answer():
    """Round 1 (view 0 from base 0, 24 s) fails; its repair (views 1 and 2 from base 1, 28 s) is
    over the repair gap and held. Round 2's coarse answer (views 3 and 4 from bases 2 and 3,
    48 s) verifies, and the tight solve, blind to base 1 like a restricted MIP, finds nothing
    below 48 s: the held repair is the answer, not the verified 48 s one."""
    matrix = np.array([[1, 1], [1, 0], [0, 1], [1, 0], [0, 1]], dtype=bool)
    reach = np.zeros((5, 4), dtype=bool)
    reach[0, 0] = reach[1, 1] = reach[2, 1] = reach[3, 2] = reach[4, 3] = True
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    no_base_1 = [(1, 1), (2, 1)]
    loop = LazyVerification(
        problem, ScriptedChecker({(0, 0)}), lambda p, w: _blind(p, no_base_1, bound=24.0),
        max_rounds=10, coarse=lambda p, w: _blind(p, no_base_1),
    )  # fmt: skip
    plan = loop.run()
    assert plan.assignment == {1: 1, 2: 1} and plan.problem.cost(plan.assignment) == 28.0
    assert loop.alternative is None  # the repair is the answer, not a second start


def test_a_repair_passed_over_for_a_cheaper_answer_is_the_polishs_second_start():
    # view 0 sees both points from base 0 (fails); its repair, views 1 and 2 from bases 1 and 2,
    # costs 48 s, over the gap; views 3 and 4 from base 3 (28 s) verify next round
    matrix = np.array([[1, 1], [1, 0], [0, 1], [1, 0], [0, 1]], dtype=bool)
    reach = np.zeros((5, 4), dtype=bool)
    reach[0, 0] = reach[1, 1] = reach[2, 2] = reach[3, 3] = reach[4, 3] = True
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    for coarse in (None, lambda p, w: _blind(p, [])):
        loop = LazyVerification(problem, ScriptedChecker({(0, 0)}), _solver()[0], max_rounds=10,
                                coarse=coarse)  # fmt: skip
        plan = loop.run()
        assert plan.assignment == {3: 3, 4: 3}
        assert loop.alternative is not None and loop.alternative.assignment == {1: 1, 2: 2}


def test_lazy_verification_with_a_coarse_solve_ends_at_the_verified_optimum():
    for matrix, _, bad, problem, good in failing_instances(5, 15, share=3):
        solve, _ = _solver()
        loose = []

        def greedy(p, warm, loose=loose):
            loose.append(solve_joint(p, "greedy"))
            return loose[-1]

        checker = ScriptedChecker(bad)
        plan = LazyVerification(
            problem, checker, solve, max_rounds=1000, repair_checks=0, coarse=greedy
        ).run()
        assert all((v, b) not in bad for v, b in plan.assignment.items())
        assert all(plan.checks[v].ok for v in plan.assignment)
        coverable = matrix[good.any(axis=1)].any(axis=0)
        seen = matrix[plan.views].any(axis=0) if len(plan.views) else np.zeros(8, bool)
        assert (seen >= coverable).all() and not plan.stopped
        # without repairs it ends at the exact optimum over the pairs that verify: the tight
        # solve's answer verifies, or it proves the coarse one optimal
        assert plan.problem.cost(plan.assignment) == pytest.approx(
            brute_force(matrix, good, 4.0, 20.0)
        )
        assert loose  # the coarse solve ran


def test_polish_keeps_only_verified_pairs_and_never_costs_more():
    from optcover.joint.polish import polish

    for matrix, _reach, bad, problem, _ in failing_instances(11, 10, share=3, n_views=12):
        checker = ScriptedChecker(bad)

        def greedy(p, warm):  # a deliberately weak solver, so there is something to polish
            return solve_joint(p, "greedy")

        first = LazyVerification(problem, checker, greedy, max_rounds=100).run()
        solve, _ = _solver()
        best = polish(first, checker, solve, max_rounds=100)
        cost = problem.objective(best.views, best.bases)
        assert cost <= problem.objective(first.views, first.bases) + 1e-9
        assert all((v, b) not in bad for v, b in best.assignment.items())
        seen_before = matrix[first.views].any(axis=0) if len(first.views) else np.zeros(8, bool)
        seen_after = matrix[best.views].any(axis=0) if len(best.views) else np.zeros(8, bool)
        assert (seen_after >= seen_before).all()


def test_polish_drops_a_base_that_is_not_needed():
    from optcover.joint.polish import polish

    # two points; views 0 and 1 from bases 0 and 1; view 2 sees both from base 1: the greedy answer
    # (view 0 at base 0, view 1 at base 1) costs two stops; polishing leaves base 0 out
    matrix = np.array([[1, 0], [0, 1], [1, 1]], dtype=bool)
    reach = np.array([[1, 0], [0, 1], [0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    checker = ScriptedChecker(bad=set())
    from optcover.joint.verified import VerifiedPlan

    start = VerifiedPlan(
        solution=solve_joint(problem, "ilp"), problem=problem, assignment={0: 0, 1: 1},
        checks={0: Answer(True), 1: Answer(True)}, rounds=1, n_forbidden=0, n_checks=2,
    )  # fmt: skip
    solve, _ = _solver()
    best = polish(start, checker, solve, max_rounds=10)
    assert best.assignment == {2: 1}


def test_a_polish_attempt_replaces_a_failed_view_by_an_equal_one_without_solving_again():
    """With its bases fixed, a polish attempt whose solve chose a view that fails takes a view
    of the same cost that the same base verifiably serves, in that round (measured on the bundled
    tank with its mission, seed 0: before, each round solved again and found one more failing
    view, 8 rounds without an answer; now 1 or 2 rounds and a cheaper plan). A repair that costs
    more than the round's solve is not taken in its place."""
    from optcover.joint.polish import solve_with_bases

    # views 0 and 1 both see points 0 and 1 from base 0; view 2 sees point 0 only, view 3 point 1
    matrix = np.array([[1, 1], [1, 1], [1, 0], [0, 1]], dtype=bool)
    reach = np.ones((4, 1), dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    target = np.ones(2, dtype=bool)
    for bad in ({(0, 0)}, {(1, 0)}):  # whichever of the two equal views the solve picks fails
        solve, rounds = _solver()
        fixed = solve_with_bases(problem, [0], target, ScriptedChecker(bad), solve, max_rounds=1)
        assert fixed is not None, bad
        assert len(rounds) == 1  # one solve
        ((view, base),) = fixed.assignment.items()
        assert view in (0, 1) and (view, base) not in bad
    # both wide views fail: the repair (views 2 and 3, 28 s) costs more than the solve's 24 s,
    # so it is not the round's answer: the attempt solves again and proves it optimal
    solve, rounds = _solver()
    fixed = solve_with_bases(
        problem, [0], target, ScriptedChecker({(0, 0), (1, 0)}), solve, max_rounds=3
    )
    assert fixed is not None and fixed.assignment == {2: 0, 3: 0}
    assert len(rounds) >= 2


def test_polish_told_a_cost_to_beat_keeps_the_plan_when_no_variant_beats_it():
    """``beat``: a variant must also cost less than another answer's cost (the pipeline's
    polish of the repair the lazy verification passed over, against the polished answer)."""
    from optcover.joint.polish import polish
    from optcover.joint.verified import VerifiedPlan

    matrix = np.array([[1, 0], [0, 1], [1, 1]], dtype=bool)  # as above: polished, 24 s
    reach = np.array([[1, 0], [0, 1], [0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    start = VerifiedPlan(
        solution=solve_joint(problem, "ilp"), problem=problem, assignment={0: 0, 1: 1},
        checks={0: Answer(True), 1: Answer(True)}, rounds=1, n_forbidden=0, n_checks=2,
    )  # fmt: skip
    solve, _ = _solver()
    for beat, expected in ((20.0, {0: 0, 1: 1}), (24.0, {0: 0, 1: 1}), (30.0, {2: 1})):
        best = polish(start, ScriptedChecker(bad=set()), solve, max_rounds=10, beat=beat)
        assert best.assignment == expected, beat


def test_a_pair_failed_after_the_answer_is_served_again_from_the_same_bases():
    """A view whose arm motion failed at its base (LazyVerification.fail) is replaced: exactly by
    the views the same bases serve (polish.solve_with_bases, the polish's attempt; None when those
    bases cannot see what the answer saw), or by the repair the planner runs before it solves the
    whole model again (LazyVerification.repair: only what the failed view alone saw)."""
    from optcover.joint.polish import solve_with_bases

    # points 0..2; view 0 sees {0, 1} from base 0; views 1 and 2 see {0} and {1} from base 0;
    # view 3 sees {2} from base 0; view 4 sees {0, 1} from base 1 only
    matrix = np.array([[1, 1, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], dtype=bool)
    reach = np.array([[1, 0], [1, 0], [1, 0], [1, 0], [0, 1]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    solve, _ = _solver()
    target = problem.seen(np.array([0, 3]))  # the answer: views 0 and 3 at base 0
    lazy = LazyVerification(problem, ScriptedChecker(bad=set()), solve, 10, repair_gap=1.0)
    lazy.fail({(0, 0): Answer(False)})  # view 0's motion failed at base 0
    less = reach.copy()
    less[0, 0] = False  # the model less the failed pair
    reduced = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(less), 4.0, 20.0)
    fixed = solve_with_bases(reduced, [0], target, ScriptedChecker(bad=set()), solve, 10)
    assert fixed is not None and fixed.assignment == {1: 0, 2: 0, 3: 0}
    assert (fixed.problem.seen(fixed.views) >= target).all()
    # with view 2 failing its check too, base 0 cannot see point 1 any more: None
    fixed = solve_with_bases(reduced, [0], target, ScriptedChecker(bad={(2, 0)}), solve, 10)
    assert fixed is None
    # the cheaper repair: only what view 0 alone saw is covered again, from base 0 first
    checks = {0: Answer(True), 3: Answer(True)}
    assert lazy.repair({0: 0, 3: 0}, checks, [0]) == ({3: 0, 1: 0, 2: 0}, {3: checks[3], 1: ANY,
                                                                            2: ANY})  # fmt: skip
    assert checks == {0: Answer(True), 3: Answer(True)}  # its arguments are not changed
    # view 2 failing too: view 4 from base 1 covers point 1 (a base that verifies joins)
    other = LazyVerification(problem, ScriptedChecker(bad={(2, 0)}), solve, 10, repair_gap=1.0)
    other.fail({(0, 0): Answer(False)})
    assignment, _ = other.repair({0: 0, 3: 0}, checks, [0])
    assert assignment == {3: 0, 1: 0, 4: 1}
    # within the default 5 %: neither repair (32 and 52 against 28) is taken
    strict = LazyVerification(problem, ScriptedChecker(bad=set()), solve, max_rounds=10)
    strict.fail({(0, 0): Answer(False)})
    assert strict.repair({0: 0, 3: 0}, checks, [0]) is None
    # no repair budget: None
    none = LazyVerification(problem, ScriptedChecker(bad=set()), solve, 10, repair_checks=0)
    none.fail({(0, 0): Answer(False)})
    assert none.repair({0: 0, 3: 0}, checks, [0]) is None


def test_repair_replaces_failed_views_from_other_bases_without_solving_again():
    problem, checker = _base_zero_fails()
    solve, rounds = _solver()
    plan = LazyVerification(
        problem, checker, solve, max_rounds=10, repair_checks=5, repair_gap=1.0
    ).run()
    assert plan.rounds == 1 and len(rounds) == 1  # repaired (56 <= 2 x 36), not solved again
    assert sorted(plan.bases.tolist()) == [1, 2]
    assert all((v, b) not in checker.bad for v, b in plan.assignment.items())
    assert sorted(plan.assignment) == [0, 1, 2, 3]


def test_a_costly_repair_is_only_the_incumbent_while_the_loop_solves_on():
    """The repair (bases 1 and 2: 56) costs more than 1.05 x the round's solve (base 0: 36): the
    loop solves again; the second solve's bound (56) reaches the repair's cost, so the repair is
    returned without checking the second answer."""
    problem, checker = _base_zero_fails()
    solve, rounds = _solver()
    plan = LazyVerification(problem, checker, solve, max_rounds=10, repair_checks=5).run()
    assert plan.rounds == 2 and len(rounds) == 2
    assert sorted(plan.bases.tolist()) == [1, 2] and sorted(plan.assignment) == [0, 1, 2, 3]
    assert problem.objective(plan.views, plan.bases) == 56.0
    assert not plan.stopped
    assert len(checker.calls) == 4 + 4  # base 0's failed pairs, then the repair's, once each


def test_a_costly_repair_loses_to_a_cheaper_verified_solve():
    """Base 0 serves view 4 (points 0 and 1) and views 2, 3: 20 + 3 x 4 = 32, the cheapest; view
    4 fails there. Its repair needs base 1 for views 0 and 1: 2 x 20 + 4 x 4 = 56 > 1.05 x 32,
    so the loop solves on: base 2 serves views 0 to 3 for 36, verified and returned."""
    matrix = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 1, 0, 0]], bool)
    reach = np.array([[0, 1, 1], [0, 1, 1], [1, 0, 1], [1, 0, 1], [1, 0, 0]], dtype=bool)
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    checker = ScriptedChecker(bad={(4, 0)})
    solve, _ = _solver()
    lazy = LazyVerification(problem, checker, solve, max_rounds=10, repair_checks=5)
    plan = lazy.run()
    assert plan.rounds == 2
    assert plan.bases.tolist() == [2] and sorted(plan.assignment) == [0, 1, 2, 3]
    assert problem.objective(plan.views, plan.bases) == 36.0
    # the repair passed over is kept for the polish: views 2, 3 at base 0, 0 and 1 at base 1
    assert lazy.alternative.assignment == {0: 1, 1: 1, 2: 0, 3: 0}


def _row_instance(seed):
    rng = np.random.default_rng(seed)
    matrix, reach = random_instance(rng, n_views=9, n_points=8, n_bases=4, density=0.35)
    # points in two patches of four (cells of 1 m), all facing +z
    points = np.array([[0.1 * k + (2.0 if k >= 4 else 0.0), 0.0, 0.0] for k in range(8)])
    normals = np.tile([0.0, 0.0, 1.0], (8, 1))
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    return matrix, reach, points, normals, problem


@pytest.mark.parametrize("rounds", [0, 1, 3])
@pytest.mark.parametrize("seed", range(8))
def test_row_generation_covers_every_point_and_its_bound_holds(seed, rounds):
    from optcover.joint.rows import RowGeneration

    matrix, reach, points, normals, problem = _row_instance(seed)
    options = JointOptions(row_points=0, row_cell=1.0, row_rounds=rounds, mip_rel_gap=0.0)
    seen_rows = []

    def inner(p, warm):
        seen_rows.append(p.coverable.copy())
        return solve_joint(p, "ilp", options=options)

    solution = RowGeneration(inner, points, normals, options)(problem)
    problem.verify(solution.views, solution.bases)  # every coverable point of the whole model
    assert solution.objective == pytest.approx(problem.objective(solution.views, solution.bases))
    optimum = brute_force(matrix, reach, 4.0, 20.0)
    assert solution.lower_bound <= optimum + 1e-9 <= solution.objective + 1e-9
    # the first solve sees one representative per patch: of each, the point fewest views see
    first = seen_rows[0]
    coverable = problem.coverable
    assert len(first) == len({int(points[i, 0] >= 2.0) for i in coverable})
    assert 1 <= len(seen_rows) <= rounds + 1
    for earlier, later in zip(seen_rows, seen_rows[1:]):
        assert set(earlier) < set(later)  # solving again only when rows were added


def test_row_generation_leaves_small_models_to_the_inner_solver():
    from optcover.joint.rows import RowGeneration

    _, _, points, normals, problem = _row_instance(0)
    calls = []

    def inner(p, warm):
        calls.append(p)
        return solve_joint(p, "ilp")

    RowGeneration(inner, points, normals, JointOptions(row_points=100))(problem)
    assert calls == [problem]  # the model itself, every row


def test_lazy_verification_sets_aside_pairs_alike_to_a_failed_one():
    # views 0..3; base 0 serves all, base 1 serves 0 and 1, base 2 serves 2 and 3. Every pair of
    # base 0 fails, and its failure says the pairs of "its cell" (here: view 0 at base 0 and view
    # 1 at base 1) are alike; (1, 1) then must never be checked nor used, even though it would pass
    problem, checker = _base_zero_fails()
    cells = {(0, 0): [(1, 0), (1, 1)], (1, 0): [(0, 1)]}

    def alike(view, base, result):
        assert not result.ok
        return cells.get((view, base), [])

    solve, _ = _solver()
    lazy = LazyVerification(problem, checker, solve, max_rounds=10, repair_checks=0, alike=alike)
    plan = lazy.run()
    assert (1, 1) not in checker.calls
    assert all((v, b) not in lazy.set_aside for v, b in plan.assignment.items())
    assert all(plan.checks[v].ok for v in plan.assignment)
    # view 1 is only served by bases 0 (failed) and 1 (set aside): the plan leaves it out, and
    # says so through the model it answers with
    assert 1 not in plan.assignment and 1 not in plan.problem.coverable
    # (1, 0) and (1, 1) were set aside; only checked failures count as forbidden
    assert plan.n_set_aside == 2 and plan.set_aside == {(1, 0), (1, 1)}
    assert plan.n_forbidden == sum(1 for p in checker.calls if p in checker.bad)


def test_alike_pairs_by_map_cell_and_by_neighbouring_base():
    import types

    from optcover.joint.pairs import alike_pairs

    # 3 views x 4 base poses on a line 0.15 m apart; every pair reached
    reach = sparse.csr_matrix(np.ones((3, 4), dtype=bool))
    grid = types.SimpleNamespace(
        xy=np.array([[0.15 * k, 0.0] for k in range(4)]), step=0.15, yaw_dependent=False
    )
    pool = types.SimpleNamespace(
        reach=reach, positions=np.zeros((3, 3)), directions=np.ones((3, 3))
    )
    # the stub map's cell of a pair: (view + base) % 3, so (0, 0), (1, 2), (2, 1) share cell 0
    capmap = types.SimpleNamespace(
        cell_index=lambda xy, yaw, p, d: np.array(
            [(v + b) % 3 for v in range(3) for b in range(4)], dtype=np.int64
        )
    )
    alike = alike_pairs(capmap, pool, grid, np.zeros(4))

    def failed(kind):
        return Answer(ok=False, failure=Reason(kind, "x"))

    same_cell = {(0, 0), (0, 3), (1, 2), (2, 1)}
    assert set(alike(0, 0, failed(PairFailure.SELF_COLLISION))) == same_cell
    assert set(alike(0, 0, failed(PairFailure.NO_IK))) == same_cell
    # a collision with the structure: the same view from the neighbouring base poses only
    assert set(alike(1, 1, failed(PairFailure.COLLISION))) == {(1, 0), (1, 2)}
    assert set(alike(1, 0, failed(PairFailure.COLLISION))) == {(1, 1)}
    # the drive pose collides at the base: every other view of that base pose
    assert set(alike(1, 2, failed(PairFailure.DRIVE_POSE))) == {(0, 2), (2, 2)}
    assert list(alike(1, 0, Answer(ok=False))) == []  # no kind: nothing alike


@pytest.mark.parametrize("seed", range(6))
def test_restricted_solver_widens_when_forbidden_pairs_leave_points_uncovered(seed):
    from optcover.joint.solver import JointSolver

    rng = np.random.default_rng(seed)
    matrix, reach = random_instance(rng, n_views=10, n_points=8, n_bases=6, density=0.3,
                                    reach_density=0.5)  # fmt: skip
    xy = np.column_stack([np.arange(6) * 1.0, np.zeros(6)])  # 1 m apart: no neighbours at 0.35 m
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    solver = JointSolver("ilp", "time", xy, None, 0, JointOptions(exact_pairs=0, mip_rel_gap=0.0))
    first = solver(problem)
    problem.verify(first.views, first.bases)
    assert solver.method == "restricted"
    # forbid every pair of the first answer's bases: the restriction cannot serve its points now
    cut = reach.copy()
    cut[:, first.bases] = False
    assert cut.any()  # these seeds leave pairs to plan with
    second_problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(cut), 4.0, 20.0)
    second = solver(second_problem, (first.views, first.bases))
    second_problem.verify(second.views, second.bases)  # every point it can cover, covered
    assert not set(second.bases.tolist()) & set(first.bases.tolist())
    optimum = brute_force(matrix, cut, 4.0, 20.0)
    assert second.lower_bound <= optimum + 1e-9 <= second.objective + 1e-9
    if len(second_problem.coverable):
        assert solver.widenings >= 1


def test_collision_alike_keeps_to_the_same_yaw_on_a_yaw_dependent_grid():
    import types

    from optcover.joint.pairs import alike_pairs

    reach = sparse.csr_matrix(np.ones((2, 4), dtype=bool))
    # two cells 0.15 m apart, two yaws each: poses 0, 1 at the first cell, 2, 3 at the second
    grid = types.SimpleNamespace(
        xy=np.array([[0.0, 0.0], [0.0, 0.0], [0.15, 0.0], [0.15, 0.0]]), step=0.15,
        yaw=np.array([0.0, 1.0, 0.0, 1.0]), yaw_dependent=True,
    )  # fmt: skip
    pool = types.SimpleNamespace(
        reach=reach, positions=np.zeros((2, 3)), directions=np.ones((2, 3))
    )
    capmap = types.SimpleNamespace(cell_index=lambda xy, yaw, p, d: np.arange(8, dtype=np.int64))
    alike = alike_pairs(capmap, pool, grid, grid.yaw)
    collided = Answer(ok=False, failure=Reason(PairFailure.COLLISION, "x"))
    assert set(alike(1, 0, collided)) == {(1, 2)}  # not the other yaw of its own cell, nor (1, 3)


@pytest.mark.parametrize("repair_checks, max_rounds", [(0, 1), (20, 1), (20, 100)])
def test_the_plans_bound_holds_for_what_it_covers_even_when_verification_stops(
    repair_checks, max_rounds
):
    from optcover.joint.pipeline import _bound_for_final, _claim
    from optcover.joint.solver import JointSolver

    # view 1 is reached from bases 0 and 1; (1, 0) fails. Stopped after one round, the plan
    # leaves view 1 out: it covers point 0 alone, which costs 24 (one base, one view), below the
    # first solve's bound of 28 for both points; the bound it claims must be for what it covers
    problem = JointProblem(
        sparse.csr_matrix(np.eye(2, dtype=bool)),
        sparse.csr_matrix(np.array([[1, 0], [1, 1]], dtype=bool)), 4.0, 20.0,
    )  # fmt: skip
    checker = ScriptedChecker(bad={(1, 0)})
    solver = JointSolver("ilp", "time", np.array([[0.0, 0.0], [1.0, 0.0]]), None, 0, EXACT)
    plan = LazyVerification(
        problem, checker, solver, max_rounds=max_rounds, repair_checks=repair_checks
    ).run()
    solution = _bound_for_final(plan, solver)
    value = plan.problem.objective(plan.views, plan.bases)
    claim = _claim(value, solution.lower_bound, solution.status)  # no InternalError
    covered = plan.problem.matrix.tocsr()[plan.views].indices
    # the least cost of covering those points without the failed pair
    optimum = brute_force(np.eye(2, dtype=bool)[:, np.unique(covered)],
                          np.array([[1, 0], [0, 1]], dtype=bool), 4.0, 20.0)  # fmt: skip
    assert claim["lower_bound"] <= optimum + 1e-9 <= value + 1e-9


def _large_instance():
    rng = np.random.default_rng(3)
    matrix, reach = random_instance(rng, n_views=3000, n_points=400, n_bases=300, density=0.01,
                                    reach_density=0.02)  # fmt: skip
    return JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)


def test_a_solve_stopped_by_the_clock_is_counted_and_warned_about(caplog):
    from optcover.joint.solver import JointSolver

    problem = _large_instance()
    solver = JointSolver("ilp", "time", np.zeros((300, 2)), 1e-3, 0, JointOptions())
    with caplog.at_level("WARNING", logger="optcover.joint.solver"):
        solution = solver(problem)
    problem.verify(solution.views, solution.bases)
    assert solution.status == "TIME_LIMIT" and solver.time_limited == 1
    assert "depends on this machine" in caplog.text


def test_the_joint_mip_node_limit_is_a_work_limit_not_a_clock():
    problem = _large_instance()
    options = JointOptions(mip_max_nodes=0)
    first = solve_joint(problem, "ilp", options=options)
    again = solve_joint(problem, "ilp", options=options)
    problem.verify(first.views, first.bases)
    assert first.status in ("FEASIBLE", "OPTIMAL")  # never TIME_LIMIT: no clock involved
    assert first.info["highs_nodes"] <= 1
    assert np.array_equal(first.views, again.views) and np.array_equal(first.bases, again.bases)
    assert first.lower_bound == again.lower_bound


def test_the_joint_mip_node_limit_shrinks_with_the_models_size():
    """``mip_work`` (nodes x nonzeros) lowers the node limit of a large model, never below
    MIN_MIP_NODES nor above ``mip_max_nodes``; the limit a solve had is recorded."""
    from optcover.joint.problem import MIN_MIP_NODES, mip_node_limit

    options = JointOptions(mip_max_nodes=10_000, mip_work=100_000_000)
    assert mip_node_limit(options, 92_000) == 1086  # the bundled tank's restricted model
    assert mip_node_limit(options, 388_000) == 257  # TIAGo's on the tank
    assert mip_node_limit(options, 5_000) == 10_000  # small: mip_max_nodes binds
    assert mip_node_limit(options, 10**9) == MIN_MIP_NODES
    assert mip_node_limit(JointOptions(mip_max_nodes=50, mip_work=10**12), 1) == 50
    assert mip_node_limit(JointOptions(mip_work=0), 10**9) == JointOptions().mip_max_nodes
    rng = np.random.default_rng(5)
    matrix, reach = random_instance(rng, n_views=600, n_points=150, n_bases=60, density=0.02,
                                    reach_density=0.05)  # fmt: skip
    problem = JointProblem(sparse.csr_matrix(matrix), sparse.csr_matrix(reach), 4.0, 20.0)
    tight = JointOptions(mip_work=1)  # every model: MIN_MIP_NODES
    solution = solve_joint(problem, "ilp", options=tight)
    problem.verify(solution.views, solution.bases)
    assert solution.info["highs_node_limit"] == MIN_MIP_NODES
    assert solution.status != "TIME_LIMIT" and solution.info["highs_nodes"] < 2 * MIN_MIP_NODES


def test_pair_limit_corridor_refuses_an_arm_through_the_structure():
    import trimesh

    from optcover.config.options import PlannerOptions, PoolOptions
    from optcover.joint.pairs import pair_limit
    from optcover.views.visibility import RayCaster

    wall = trimesh.creation.box(extents=[0.1, 2.0, 2.0])
    wall.apply_translation([1.0, 0.0, 1.0])
    caster = RayCaster(wall)
    base_xy = np.zeros((2, 2))
    h = PlannerOptions().robot.arm_base_height
    cameras = np.array([[2.0, 0.0, h], [0.5, 0.0, h]])  # behind the wall; on this side
    assert pair_limit(PlannerOptions(), caster) is None  # off by default, no arm_reach
    limit = pair_limit(PlannerOptions(pool=PoolOptions(corridor=True)), caster)
    assert limit(base_xy, cameras).tolist() == [False, True]


def test_dominated_candidates_are_removed_and_ties_keep_the_first():
    from optcover.views.dense_pool import undominated

    # 0 sees {0, 1} from base 0; 1 sees {0} from base 0 (dominated by 0); 2 sees {0, 1, 2} from
    # base 1 only (not comparable: other base); 3 is a copy of 0 (a tie: the first stays);
    # 4 sees {2} from bases 0 and 1 (only 2 sees point 2 too, and it lacks base 0)
    matrix = sparse.csr_matrix(np.array(
        [[1, 1, 0], [1, 0, 0], [1, 1, 1], [1, 1, 0], [0, 0, 1]], dtype=bool
    ))  # fmt: skip
    reach = sparse.csr_matrix(np.array([[1, 0], [1, 0], [0, 1], [1, 0], [1, 1]], dtype=bool))
    keep = undominated(matrix, reach, work=10**9)
    assert keep.tolist() == [True, False, True, False, True]


def test_points_lost_to_set_aside_pairs_say_so():
    import types

    from optcover.joint.pipeline import _reasons
    from optcover.plan.reasons import Uncoverable

    # point 0: uncoverable in the pool; point 1: lost, its only view's pair set aside; point 2:
    # lost, its view's pair failed; point 3: coverable, left out when the loop stopped
    matrix = sparse.csr_matrix(np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=bool))
    pool = types.SimpleNamespace(
        uncoverable=np.array([0]), reasons=(Uncoverable.HEIGHT,), matrix=matrix
    )
    result = types.SimpleNamespace(
        problem=types.SimpleNamespace(coverable=np.array([3])), set_aside=frozenset({(0, 5)})
    )
    reason = _reasons(pool, result)
    assert [reason(i) for i in range(4)] == [
        Uncoverable.HEIGHT,
        Uncoverable.SET_ASIDE,
        Uncoverable.ROBOT,
        Uncoverable.LAZY_STOPPED,
    ]


@pytest.mark.parametrize("block", [1, 3, 1000])
def test_with_rows_empties_the_other_columns_in_any_block_size(block):
    from optcover.joint.problem import JointProblem, row_products
    from optcover.joint.rows import with_rows

    rng = np.random.default_rng(block)
    matrix = sparse.random(10, 8, density=0.4, format="csr", random_state=block).astype(bool)
    reach = sparse.csr_matrix(np.ones((10, 2), dtype=bool))
    problem = JointProblem(matrix, reach, 4.0, 20.0)
    rows = [1, 4, 6]
    sub = with_rows(problem, rows, block=block)
    dense = matrix.toarray()
    expected = np.zeros_like(dense)
    expected[:, rows] = dense[:, rows]
    assert sub.matrix.dtype == bool and np.array_equal(sub.matrix.toarray(), expected)
    assert np.array_equal(problem.matrix.toarray(), dense)  # the problem's own is unchanged
    x = rng.random(8)
    assert np.allclose(row_products(matrix, x), dense.astype(float) @ x)
    assert np.array_equal(row_products(matrix, x > 0.5), dense.astype(float) @ (x > 0.5))
    assert np.array_equal(problem.seen([0, 9]), dense[[0, 9]].any(axis=0))


def test_lexicographic_objectives_take_a_repair_only_at_no_extra_cost(monkeypatch):
    """The planner's lazy loop gets ``joint.repair_gap`` with the time objective and 0 with
    ``views`` and ``bases``: 5 % of their count lets one more view (or base) through."""
    import trimesh

    from optcover import planner
    from optcover.config.options import PlannerOptions, PoolOptions, replace
    from optcover.config.stages import CapabilityMapOptions
    from optcover.joint import pipeline

    gaps = []
    real = pipeline.LazyVerification

    def spy(*args, **kwargs):
        gaps.append(kwargs["repair_gap"])
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "LazyVerification", spy)
    box = trimesh.creation.box(extents=(1.0, 0.6, 0.8))
    box.apply_translation((0.0, 0.0, 0.4))
    base = PlannerOptions(
        seed=0, roadmap_samples=300, pool=PoolOptions(candidates_per_patch=12),
        reach=CapabilityMapOptions(samples=150_000), joint=JointOptions(repair_gap=0.2),
    )  # fmt: skip
    for objective, want in (("time", 0.2), ("views", 0.0), ("bases", 0.0)):
        gaps.clear()
        plan = planner.plan(box, replace(base, objective=objective))
        assert gaps == [want], objective
        assert plan.options["joint"]["repair_gap"] == 0.2  # the option, as given
