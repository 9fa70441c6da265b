"""Lower bounds on the minimum cost of a set cover.

Every bound here is checked by construction: a vector ``y >= 0`` of point prices with
``sum(y[i] for i covered by j) <= cost[j]`` for every candidate ``j`` is a feasible dual of the LP
relaxation, so ``sum(y)`` bounds every cover's cost (weak duality). :func:`dual_bound` turns
*any* nonnegative ``y`` (an LP solver's duals, which we do not trust blindly) into such a vector
by scaling it down, so a bound survives an inaccurate or interrupted LP solve.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from .problem import CoverProblem, gather

logger = logging.getLogger(__name__)

#: Up to this many nonzeros, ``bound="auto"`` solves the LP relaxation (interior point); above,
#: it runs the Lagrangian subgradient. Measured: LP 0.02-0.2 s on OR-Library (4k-80k nonzeros),
#: 3 s on a geometric 5000 x 2000 instance with 313k nonzeros (dual simplex: 22 s), where the
#: Lagrangian bound came within 5 % of it in 0.24 s.
AUTO_LP_MAX_NNZ = 200_000
#: Time cap, seconds, of the ``bound="auto"`` computation.
AUTO_TIME = 5.0


def dual_bound(problem: CoverProblem, prices: np.ndarray) -> float:
    """A proven lower bound from arbitrary point prices.

    Parameters
    ----------
    problem : CoverProblem
    prices : (n_points,) float
        Any prices (negative entries and NaN become 0), e.g. an LP solver's row duals.

    Returns
    -------
    float
        The better of two bounds valid for any ``y >= 0``: the Lagrangian bound
        ``sum(y) - sum_j max(0, load_j - cost_j)`` (``load_j`` the total price of the points
        candidate ``j`` covers; valid because every ``x_j <= 1``) and the scaled bound
        ``sum(y) / max_j(load_j / cost_j)`` (``y`` scaled to be dual feasible). For the duals of
        an optimal LP both equal the LP optimum. 0 for all-zero prices.
    """
    y = np.clip(np.nan_to_num(np.asarray(prices, dtype=np.float64), nan=0.0), 0.0, None)
    if problem.n_points == 0 or not np.any(y > 0):
        return 0.0
    loads = problem.csr @ y
    total = float(y.sum())
    lagrangian = total - float(np.clip(loads - problem.costs, 0.0, None).sum())
    scale = float(np.max(loads / problem.costs))
    scaled = total / scale if scale > 0 else 0.0
    # Floating sums err by ~n*eps relative; shave that off so the bound stays valid.
    return max(0.0, lagrangian, scaled) * (1.0 - 1e-12 * max(1, problem.n_points))


def disjoint_bound(problem: CoverProblem) -> float:
    """Cheap combinatorial lower bound (no LP).

    The better of two dual-feasible price vectors:

    * disjoint points: points no two of which share a candidate, taken greedily in order of
      decreasing ``cheapest cost / degree``; each needs its own candidate, so the sum of their
      cheapest covering costs is a bound;
    * greedy dual ascent: in the same order, raise each point's price to the smallest remaining
      slack among its candidates (this generalises the first and is usually stronger).

    Returns
    -------
    float
    """
    m = problem.n_points
    if m == 0:
        return 0.0
    csc, costs = problem.csc, problem.costs
    indptr, indices = csc.indptr, csc.indices
    degrees = np.diff(indptr)
    cheapest = np.minimum.reduceat(costs[indices], indptr[:-1])
    order = np.lexsort((np.arange(m), -(cheapest / degrees)))

    used = np.zeros(problem.n_candidates, dtype=bool)
    slack = costs.copy()
    disjoint = 0.0
    ascent = 0.0
    for i in order.tolist():
        candidates = indices[indptr[i] : indptr[i + 1]]
        if not used[candidates].any():
            used[candidates] = True
            disjoint += cheapest[i]
        price = slack[candidates].min()
        if price > 0:
            slack[candidates] -= price
            ascent += price
    # Slacks stay >= 0 in floating point, but the prices' true sums may exceed a cost by
    # rounding: shave the relative error of the sums off.
    ascent *= 1.0 - 1e-12 * max(1, m)
    return max(float(disjoint), float(ascent))


def lagrangian_bound(
    problem: CoverProblem,
    upper: float | None = None,
    iterations: int = 300,
    time_budget: float | None = None,
) -> float:
    """Lagrangian lower bound by subgradient optimisation (Beasley's scheme), no LP solver.

    Relaxing the cover rows with prices ``y >= 0`` gives
    ``L(y) = sum(y) + sum_j min(0, cost_j - load_j)``, a bound for every ``y`` (evaluated
    exactly by :func:`dual_bound`). Prices start at each point's cheapest cost per covered point
    and move along the subgradient ``1 - (points' coverage by the candidates with negative
    reduced cost)`` with Polyak steps towards ``upper``; the step factor halves after 10
    iterations without progress.

    Parameters
    ----------
    problem : CoverProblem
    upper : float, optional
        Cost of a known cover (the greedy one if None), the step target.
    iterations : int
        Most subgradient steps.
    time_budget : float, optional, seconds
        Stop after this long (checked once per step).

    Returns
    -------
    float
        Measured: within 0.5 % of the LP optimum on OR-Library sets 4 and D in 0.01-0.06 s;
        5 % below it on a 5000 x 2000 geometric instance in 0.24 s.
    """
    if problem.n_points == 0:
        return 0.0
    start = time.perf_counter()
    csr, costs = problem.csr, problem.costs
    if upper is None:
        from .greedy import greedy_fill

        upper = problem.objective(greedy_fill(problem))
    sizes = np.maximum(np.diff(csr.indptr), 1)
    per_point = costs / sizes
    y = np.minimum.reduceat(per_point[problem.csc.indices], problem.csc.indptr[:-1])
    y = y.astype(np.float64)
    best, best_y = -np.inf, y
    factor, stall = 2.0, 0
    for _ in range(iterations):
        reduced = costs - csr @ y
        negative = np.flatnonzero(reduced < 0)
        value = float(y.sum() + reduced[negative].sum())
        if value > best + 1e-9 * max(1.0, abs(value)):
            best, best_y, stall = value, y, 0
        else:
            stall += 1
            if stall >= 10:
                factor, stall = factor / 2, 0
        if value >= upper - 1e-9 or factor < 1e-4:
            break
        coverage = np.bincount(
            gather(csr.indptr, csr.indices, negative), minlength=problem.n_points
        )
        step = 1.0 - coverage
        step[(y <= 0) & (step < 0)] = 0.0
        norm = float(step @ step)
        if norm <= 0:
            break
        y = np.maximum(0.0, y + factor * (1.05 * upper - value) / norm * step)
        if time_budget is not None and time.perf_counter() - start > time_budget:
            break
    return dual_bound(problem, best_y)


def lp_bound(problem: CoverProblem, time_limit: float | None = None, solver: str = "ipm"):
    """Lower bound from the LP relaxation solved by HiGHS.

    Returns
    -------
    bound : float or None
        A proven bound (see :func:`dual_bound`), valid even if HiGHS stopped on its time limit;
        None if HiGHS gave no duals.
    lp : LpSolution
        The LP solution, for reuse (primal values for rounding).
    """
    from .highs import solve_lp

    lp = solve_lp(problem, time_limit=time_limit, solver=solver)
    if lp.duals is None:
        return None, lp
    return dual_bound(problem, lp.duals), lp


def lower_bound(
    problem: CoverProblem,
    kind: str = "auto",
    time_limit: float | None = None,
    upper: float | None = None,
) -> tuple[float, str]:
    """A proven lower bound of the requested kind, as a ``(bound, description)`` pair.

    ``kind``:

    * ``"disjoint"``: :func:`disjoint_bound` only (milliseconds);
    * ``"lagrangian"``: :func:`lagrangian_bound` (no LP solver; within ``time_limit``);
    * ``"lp"``: the LP relaxation (within ``time_limit``; an interrupted LP still gives a
      valid, weaker bound);
    * ``"auto"``: ``"lp"`` capped at :data:`AUTO_TIME` seconds if the matrix has at most
      :data:`AUTO_LP_MAX_NNZ` nonzeros, else ``"lagrangian"`` at its fixed iteration count.

    The combinatorial bound is always computed too and the larger one kept. ``upper`` (the cost
    of a known cover) guides the Lagrangian steps. For integral costs the bound is rounded up.
    """
    if problem.n_points == 0:
        return 0.0, "empty"
    auto = kind == "auto"
    if auto:
        kind = "lp" if problem.csr.nnz <= AUTO_LP_MAX_NNZ else "lagrangian"
        time_limit = AUTO_TIME if time_limit is None else min(time_limit, AUTO_TIME)
    best, used = disjoint_bound(problem), "disjoint"
    if kind == "lp":
        bound, lp = lp_bound(problem, time_limit=time_limit)
        if bound is None:
            logger.warning(
                "LP relaxation gave no duals (%s); using the combinatorial bound", lp.model_status
            )
        elif bound >= best:
            best, used = bound, "lp (time limit)" if lp.time_limited else "lp"
    elif kind == "lagrangian":
        # the automatic choice runs its fixed iteration count (the same bound on any machine);
        # asked for by name, it also honours the caller's time limit
        budget = None if auto else time_limit
        bound = lagrangian_bound(problem, upper=upper, time_budget=budget)
        if bound >= best:
            best, used = bound, "lagrangian"
    return problem.round_bound(best), used
