"""Tests of the set-cover package optcover.cover."""

from __future__ import annotations

import dataclasses
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import shared_path
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from optcover.cover import (
    CoverResult,
    check_cover,
    read_orlib,
    solve,
    strategies,
    strategy_options,
)
from optcover.errors import ConfigError, InternalError, OptcoverError

STRATEGIES = ("greedy", "greedy_random", "ilp", "lp")
REPO = Path(__file__).resolve().parents[1]


def brute_force(matrix: np.ndarray, costs: np.ndarray) -> float:
    """Minimum cost of covering the coverable points, by enumerating subsets."""
    matrix = np.asarray(matrix, dtype=bool)
    coverable = matrix.any(axis=0)
    best = float(costs.sum()) if coverable.any() else 0.0
    n = matrix.shape[0]
    for size in range(n + 1):
        for subset in itertools.combinations(range(n), size):
            cost = float(costs[list(subset)].sum())
            if cost >= best:
                continue
            covered = matrix[list(subset)].any(axis=0) if subset else np.zeros_like(coverable)
            if np.all(covered | ~coverable):
                best = cost
    return best


@st.composite
def instances(draw, max_candidates=10, max_points=12):
    n = draw(st.integers(0, max_candidates))
    m = draw(st.integers(0, max_points))
    density = draw(st.sampled_from([0.1, 0.25, 0.5]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    dense = rng.random((n, m)) < density
    kind = draw(st.sampled_from(["unit", "int", "float"]))
    if kind == "unit":
        costs = None
    elif kind == "int":
        costs = rng.integers(1, 6, size=n).astype(float)
    else:
        costs = rng.uniform(0.1, 3.0, size=n)
    return dense, costs


def assert_valid(result: CoverResult, dense: np.ndarray, costs) -> None:
    costs = np.ones(dense.shape[0]) if costs is None else np.asarray(costs)
    assert result.chosen.dtype == np.int64
    assert np.all(np.diff(result.chosen) > 0)
    coverable = dense.any(axis=0)
    assert result.uncoverable.tolist() == np.flatnonzero(~coverable).tolist()
    covered = dense[result.chosen].any(axis=0) if result.chosen.size else np.zeros_like(coverable)
    assert np.all(covered | ~coverable)
    assert result.objective == pytest.approx(float(costs[result.chosen].sum()))
    assert result.lower_bound <= result.objective + 1e-9
    assert result.status in ("OPTIMAL", "FEASIBLE", "TIME_LIMIT")
    assert 0.0 <= result.gap <= 1.0
    if result.status == "OPTIMAL":
        assert result.gap < 1e-6 or result.objective - result.lower_bound < 1


# --- every strategy covers, bounds are valid, the ILP is optimal ------------------------------


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instance=instances())
def test_every_strategy_covers_with_valid_bound(instance):
    dense, costs = instance
    matrix = sp.csr_array(dense)
    optimum = brute_force(dense, np.ones(dense.shape[0]) if costs is None else costs)
    results = {s: solve(matrix, s, costs=costs, seed=1) for s in STRATEGIES}
    for result in results.values():
        assert_valid(result, dense, costs)
        assert result.lower_bound <= optimum + 1e-9
        assert result.objective >= optimum - 1e-9
    assert results["ilp"].objective == pytest.approx(optimum)
    assert results["ilp"].status == "OPTIMAL"
    assert results["ilp"].objective <= results["greedy"].objective + 1e-9


@settings(max_examples=40, deadline=None)
@given(
    instance=instances(),
    prune=st.booleans(),
    bound=st.sampled_from(["auto", "lp", "lagrangian", "disjoint"]),
)
def test_greedy_bounds_are_valid(instance, prune, bound):
    dense, costs = instance
    optimum = brute_force(dense, np.ones(dense.shape[0]) if costs is None else costs)
    for strategy in ("greedy", "greedy_random"):
        result = solve(dense, strategy, costs=costs, seed=3, prune=prune, bound=bound)
        assert_valid(result, dense, costs)
        assert result.lower_bound <= optimum + 1e-9


def test_ilp_matches_brute_force_on_fixed_instances():
    rng = np.random.default_rng(7)
    for _ in range(15):
        dense = rng.random((10, 14)) < 0.3
        costs = rng.integers(1, 9, size=10).astype(float)
        result = solve(sp.csc_array(dense), "ilp", costs=costs)
        assert result.objective == brute_force(dense, costs)
        assert result.lower_bound == result.objective
        assert result.status == "OPTIMAL"
        assert result.solver.startswith("highs-")


def test_ilp_node_limit_stops_with_a_verified_cover_and_its_bound():
    # a random instance HiGHS needs thousands of nodes to close: one node leaves a gap
    rng = np.random.default_rng(2)
    matrix = rng.random((300, 90)) < 0.05  # about 240 nodes, in seconds
    exact = solve(matrix, "ilp")
    limited = solve(matrix, "ilp", mip_max_nodes=1)
    assert exact.status == "OPTIMAL" and exact.info["highs_nodes"] > 1
    assert limited.info["highs_nodes"] <= 1
    # a work limit is not a time limit: the same answer on any machine, honestly not optimal
    assert limited.status == "FEASIBLE"
    assert limited.lower_bound <= exact.objective <= limited.objective
    again = solve(matrix, "ilp", mip_max_nodes=1)
    assert np.array_equal(again.chosen, limited.chosen)
    assert again.lower_bound == limited.lower_bound


def test_ilp_survives_highs_warm_start_misreport():
    # HiGHS 1.16 with this warm start (greedy: candidates 0 and 3) reports objective 1 and stops
    # as "Optimal"; the true optimum is 2 (point 4 needs a second candidate). Column 8: nobody.
    rows = ["0001101001", "1111000000", "1101101000", "1111011101", "1000001000", "1011110100"]
    rows.append("0001111101")
    dense = np.array([[c == "1" for c in r] for r in rows])
    result = solve(dense, "ilp")
    assert result.objective == 2 and result.lower_bound == 2
    assert result.status == "OPTIMAL"
    assert result.uncoverable.tolist() == [8]


def test_ilp_falls_back_to_greedy_when_highs_returns_nothing(monkeypatch):
    from optcover.cover import ilp

    real = ilp._run_mip

    def no_solution(problem, options, warm, time_left):
        run = real(problem, options, warm, time_left)
        return ilp._MipRun(**{**run.__dict__, "chosen": None, "objective": float("inf")})

    monkeypatch.setattr(ilp, "_run_mip", no_solution)
    rng = np.random.default_rng(3)
    matrix = sp.random_array((60, 40), density=0.1, rng=rng, format="csr") > 0
    result = solve(matrix, "ilp")
    greedy = solve(matrix, "greedy")
    assert result.objective == greedy.objective
    assert check_cover(matrix, result.chosen).size == 0
    assert "greedy" in result.solver


def test_bounds_below_ilp_below_greedy_on_larger_instance():
    rng = np.random.default_rng(11)
    matrix = sp.random_array((400, 120), density=0.04, rng=rng, format="csr") > 0
    costs = rng.integers(1, 20, size=400).astype(float)
    ilp = solve(matrix, "ilp", costs=costs)
    for strategy in ("greedy", "greedy_random", "lp"):
        other = solve(matrix, strategy, costs=costs, seed=0)
        assert other.lower_bound <= ilp.objective + 1e-9
        assert ilp.objective <= other.objective + 1e-9
    assert ilp.status == "OPTIMAL"


# --- problem reduction, trivial cases --------------------------------------------------------


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_uncoverable_points_are_reported_and_excluded(strategy):
    dense = np.array(
        [
            [1, 0, 0, 1, 0],
            [0, 0, 1, 1, 0],
            [1, 0, 1, 0, 0],
        ],
        dtype=bool,
    )
    result = solve(dense, strategy)
    assert result.uncoverable.tolist() == [1, 4]
    assert result.uncoverable.dtype == np.int64
    assert result.objective == 2
    assert check_cover(dense, result.chosen).size == 0


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("shape", [(3, 4), (0, 4), (3, 0), (0, 0)])
def test_nothing_coverable_gives_empty_optimal_cover(strategy, shape):
    result = solve(sp.csr_array(shape, dtype=bool), strategy)
    assert result.chosen.size == 0
    assert result.status == "OPTIMAL"
    assert result.objective == 0 and result.lower_bound == 0 and result.gap == 0
    assert result.uncoverable.tolist() == list(range(shape[1]))


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_costs_are_honoured(strategy):
    # One set covering all four points at cost 10 against four singletons at cost 1 each.
    dense = np.vstack([np.ones((1, 4)), np.eye(4)]).astype(bool)
    weighted = solve(dense, strategy, costs=[10, 1, 1, 1, 1])
    assert weighted.chosen.tolist() == [1, 2, 3, 4]
    assert weighted.objective == 4
    unit = solve(dense, strategy)
    assert unit.chosen.tolist() == [0]
    assert unit.objective == 1 and unit.status == "OPTIMAL"


def test_greedy_ties_go_to_lowest_index_and_pruning_drops_redundant():
    # Candidates 0 and 1 tie on the first pick; 2 covers what 0 and 1 cover together.
    dense = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 1, 1, 1]], dtype=bool)
    assert solve(dense, "greedy", costs=[1, 1, 2]).chosen.tolist() == [0, 1]
    # With costs making 0 the best first pick: 0 (2 points / 0.5), then 1 (2 / 1.5) over 2 (2 / 2).
    assert solve(dense, "greedy", costs=[0.5, 1.5, 2.0]).chosen.tolist() == [0, 1]
    # Greedy takes 0 (4 points), then 1 and 2 (one new point each): 0 is then redundant.
    dense = np.array([[1, 1, 1, 1, 0, 0], [1, 1, 0, 0, 1, 0], [0, 0, 1, 1, 0, 1]], dtype=bool)
    assert solve(dense, "greedy").chosen.tolist() == [1, 2]
    assert solve(dense, "greedy", prune=False).chosen.tolist() == [0, 1, 2]
    assert solve(dense, "greedy_random", seed=0).objective >= 2


def test_greedy_random_seed_determinism_and_generator():
    rng = np.random.default_rng(5)
    matrix = sp.random_array((300, 200), density=0.03, rng=rng, format="csr") > 0
    a = solve(matrix, "greedy_random", seed=42)
    b = solve(matrix, "greedy_random", seed=42)
    c = solve(matrix, "greedy_random", seed=np.random.default_rng(42))
    assert a.chosen.tolist() == b.chosen.tolist() == c.chosen.tolist()
    d = solve(matrix, "lp", seed=9, rounds=4)
    e = solve(matrix, "lp", seed=9, rounds=4)
    assert d.chosen.tolist() == e.chosen.tolist()
    outcomes = {tuple(solve(matrix, "greedy_random", seed=s).chosen) for s in range(5)}
    assert len(outcomes) > 1  # the seed matters


def test_greedy_random_prune_never_hurts():
    rng = np.random.default_rng(2)
    matrix = sp.random_array((200, 150), density=0.05, rng=rng, format="csr") > 0
    plain = solve(matrix, "greedy_random", seed=1)
    pruned = solve(matrix, "greedy_random", seed=1, prune=True)
    assert set(pruned.chosen) <= set(plain.chosen)
    assert check_cover(matrix, pruned.chosen).size == 0


def test_lp_threshold_rounding_gives_cover():
    rng = np.random.default_rng(4)
    matrix = sp.random_array((120, 60), density=0.08, rng=rng, format="csr") > 0
    costs = rng.uniform(1, 5, size=120)
    result = solve(matrix, "lp", costs=costs, rounding="threshold", threshold=0.3)
    assert check_cover(matrix, result.chosen).size == 0
    assert result.lower_bound <= solve(matrix, "ilp", costs=costs).objective + 1e-9


def test_time_limited_ilp_returns_cover_with_valid_bound():
    # Unit-cost random instances are hard for branch and cut: 0.05 s does not prove them.
    rng = np.random.default_rng(0)
    matrix = sp.random_array((1500, 400), density=0.02, rng=rng, format="csr") > 0
    result = solve(matrix, "ilp", time_limit=0.05)
    assert check_cover(matrix, result.chosen).size == 0
    assert result.status in ("TIME_LIMIT", "OPTIMAL")
    assert 0 < result.lower_bound <= result.objective
    greedy = solve(matrix, "greedy")
    assert result.objective <= greedy.objective
    if result.status == "TIME_LIMIT":
        assert result.gap > 0


# --- validation --------------------------------------------------------------------------------


def test_unknown_strategy_lists_valid_names():
    with pytest.raises(ConfigError) as info:
        solve(np.eye(2, dtype=bool), "simulated_annealing")
    for name in strategies():
        assert name in str(info.value)
    assert set(strategies()) == set(STRATEGIES)


def test_unknown_option_lists_valid_options():
    with pytest.raises(ConfigError) as info:
        solve(np.eye(2, dtype=bool), "greedy", mip_rel_gap=0.1)
    assert "prune" in str(info.value) and "bound" in str(info.value)
    assert "mip_rel_gap" in {f for f in strategy_options("ilp").__dataclass_fields__}


@pytest.mark.parametrize(
    "kwargs",
    [
        {"strategy": "greedy", "bound": "magic"},
        {"strategy": "ilp", "mip_rel_gap": -1},
        {"strategy": "ilp", "mip_lp_solver": "barrier"},
        {"strategy": "ilp", "mip_max_nodes": -1},
        {"strategy": "ilp", "mip_max_nodes": 2.5},
        {"strategy": "ilp", "mip_max_nodes": True},
        {"strategy": "lp", "rounding": "dice"},
        {"strategy": "lp", "rounds": 0},
        {"strategy": "ilp", "time_limit": 0},
        {"strategy": "ilp", "time_limit": -3},
        {"strategy": "ilp", "time_limit": "soon"},
        {"strategy": "greedy_random", "seed": "abc"},
        {"strategy": "greedy", "costs": [1, 2]},
        {"strategy": "greedy", "costs": [1, 0, 1]},
        {"strategy": "greedy", "costs": [1, -1, 1]},
        {"strategy": "greedy", "costs": [1, np.nan, 1]},
        {"strategy": "greedy", "costs": [1, np.inf, 1]},
    ],
)
def test_bad_parameters_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        solve(np.eye(3, dtype=bool), **kwargs)


@pytest.mark.parametrize(
    "matrix",
    [np.ones(3, dtype=bool), np.full((2, 2), 2), np.array([[0.5, 1]]), np.array([[-1, 0]])],
)
def test_bad_matrix_raises_config_error(matrix):
    with pytest.raises(ConfigError):
        solve(matrix, "greedy")


def test_matrix_forms_are_equivalent():
    dense = np.array([[1, 0, 1], [0, 1, 1], [1, 1, 0]])
    forms = [dense, dense.astype(bool), sp.csr_matrix(dense), sp.coo_array(dense), dense.tolist()]
    answers = {tuple(solve(m, "ilp").chosen) for m in forms}
    assert len(answers) == 1


def test_check_cover():
    dense = np.array([[1, 1, 0, 0], [0, 0, 1, 0]], dtype=bool)
    assert check_cover(dense, [0]).tolist() == [2]
    assert check_cover(dense, [0, 1]).tolist() == []  # point 3 is uncoverable, not uncovered
    assert check_cover(dense, []).tolist() == [0, 1, 2]
    with pytest.raises(ConfigError):
        check_cover(dense, [2])


def _with_broken_greedy(monkeypatch, run):
    from optcover.cover import registry

    entry = registry._STRATEGIES["greedy"]
    monkeypatch.setitem(
        registry._STRATEGIES, "greedy", registry.Strategy("greedy", run, entry.options)
    )


@pytest.mark.parametrize(
    "answer, message",
    [
        ((np.zeros(0, dtype=np.int64), 0.0, "FEASIBLE"), "non-cover"),
        ((np.array([0, 5]), 0.0, "FEASIBLE"), "outside"),
        ((np.array([0, 1]), 3.0, "FEASIBLE"), "lower bound 3.0 outside"),
        ((np.array([0, 1]), float("nan"), "FEASIBLE"), "lower bound nan outside"),
        ((np.array([0, 1]), 0.0, "OPTIMAL"), "claims OPTIMAL"),
        ((np.array([0, 1]), 2.0, "DONE"), "unknown status"),
    ],
)
def test_strategy_answer_failing_the_recheck_is_an_internal_error(monkeypatch, answer, message):
    """A strategy's wrong answer is a bug of ours: InternalError, which no caller catching
    OptcoverError (bad input) swallows."""
    _with_broken_greedy(monkeypatch, lambda *args: (*answer, "broken", {}))
    with pytest.raises(InternalError, match=message) as info:
        solve(np.eye(2, dtype=bool), "greedy")
    assert not isinstance(info.value, OptcoverError)


def test_own_lower_bound_above_the_cost_is_an_internal_error():
    from optcover.cover.problem import clamp_bound

    assert clamp_bound(3.0 + 1e-12, 3.0, "test") == 3.0  # rounding: clamped
    with pytest.raises(InternalError, match="lagrangian lower bound 3.5 exceeds"):
        clamp_bound(3.5, 3.0, "lagrangian")


def test_highs_dual_bound_above_a_verified_cover_is_not_used(monkeypatch, caplog):
    """HiGHS's bound is an answer we re-check: one above the cost of a cover is dropped (with a
    warning) and our own bound takes its place."""
    from optcover.cover import ilp

    real = ilp._run_mip

    def lying(*args, **kwargs):
        run = real(*args, **kwargs)
        return dataclasses.replace(run, dual_bound=run.objective + 5)

    monkeypatch.setattr(ilp, "_run_mip", lying)
    dense = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 0, 1, 0], [0, 1, 0, 1]], dtype=bool)
    with caplog.at_level("WARNING", logger="optcover.cover.ilp"):
        result = solve(dense, "ilp")
    assert result.objective == 2 and result.lower_bound == 2  # the disjoint bound proves it
    assert "HiGHS dual bound 7 exceeds the cost 2" in caplog.text


# --- quiet: the library never prints -----------------------------------------------------------


def test_solve_prints_nothing(capfd):
    dense = np.random.default_rng(0).random((30, 20)) < 0.2
    for strategy in STRATEGIES:
        solve(dense, strategy, time_limit=10)
    out, err = capfd.readouterr()
    assert out == ""
    assert err == ""


def test_highs_banner_suppressed_in_fresh_process():
    # HiGHS prints its banner once per process, on the first Highs(): check a fresh one.
    code = (
        "import numpy as np\n"
        "from optcover.cover import solve\n"
        "r = solve(np.eye(3, dtype=bool), 'ilp')\n"
        "import sys; sys.stderr.write(r.status)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == ""
    assert done.stderr.endswith("OPTIMAL")


# --- OR-Library reader -------------------------------------------------------------------------


def test_read_orlib_tiny_file(tmp_path):
    path = tmp_path / "tiny.txt"
    # 3 rows, 4 columns; costs; row 1 covered by columns 1, 2; row 2 by 2, 3; row 3 by 4.
    path.write_text("3 4\n 5 1 2\n 7\n2 1 2\n2\n2 3 1\n4\n")
    matrix, costs = read_orlib(path)
    assert matrix.shape == (4, 3)
    assert matrix.dtype == bool
    assert costs.tolist() == [5.0, 1.0, 2.0, 7.0]
    expected = np.array([[1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1]], dtype=bool)
    assert np.array_equal(matrix.toarray(), expected)
    result = solve(matrix, "ilp", costs=costs)
    assert result.chosen.tolist() == [1, 3] and result.objective == 8


@pytest.mark.parametrize(
    "text, problem",
    [
        ("", "empty"),
        ("3", "empty"),
        ("2 x\n", "not a number"),
        ("0 3\n1 1 1\n", "positive integers"),
        ("2 3\n1 1\n", "costs"),
        ("2 3\n1 1 0\n1 1\n1 2\n", "positive"),
        ("2 3\n1 1 1\n1 1\n", "row 2"),
        ("2 3\n1 1 1\n1 1\n2 3\n", "inside row 2"),
        ("2 3\n1 1 1\n1 4\n1 2\n", "outside 1..3"),
        ("2 3\n1 1 1\n1 0\n1 2\n", "outside 1..3"),
        ("2 3\n1 1 1\n1 1\n1 2\n9\n", "unexpected"),
        ("2 3\n1 1 1\n1.5 1\n1 2\n", "count"),
    ],
)
def test_read_orlib_malformed(tmp_path, text, problem):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(OptcoverError) as info:
        read_orlib(path)
    assert "bad.txt" in str(info.value)
    assert problem in str(info.value)


def test_read_orlib_missing_file(tmp_path):
    with pytest.raises(OptcoverError, match="cannot read"):
        read_orlib(tmp_path / "nope.txt")


def test_read_orlib_real_instances():
    orlib = shared_path("benchmarks", "orlib")  # skips without ../shared
    matrix, costs = read_orlib(orlib / "scp41.txt")
    assert matrix.shape == (1000, 200)
    assert costs.shape == (1000,)
    assert np.all(matrix.sum(axis=0) > 0)
    result = solve(matrix, "ilp", costs=costs, time_limit=60)
    assert result.objective == 429 and result.status == "OPTIMAL"
    for name, shape in [("scpa1", (3000, 300)), ("scpd1", (4000, 400))]:
        matrix, costs = read_orlib(orlib / f"{name}.txt")
        assert matrix.shape == shape and costs.size == shape[0]
