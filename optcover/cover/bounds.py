"""Lower bounds on the minimum cost of a set cover.

Every bound here is checked by construction: a vector ``y >= 0`` of point prices with
``sum(y[i] for i covered by j) <= cost[j]`` for every candidate ``j`` is a feasible dual of the LP
relaxation, so ``sum(y)`` bounds every cover's cost (weak duality). :func:`dual_bound` turns
*any* nonnegative ``y`` (an LP solver's duals, which we do not trust blindly) into such a vector
by scaling it down, so a bound survives an inaccurate or interrupted LP solve.
"""

from __future__ import annotations

import logging

import numpy as np

from .problem import CoverProblem

logger = logging.getLogger(__name__)

#: Below this many nonzeros, ``bound="auto"`` solves the LP relaxation (measured: about 0.1-0.4 s
#: on OR-Library sets C and D, 80k-100k nonzeros) instead of the combinatorial bound.
AUTO_LP_MAX_NNZ = 2_000_000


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


def lp_bound(problem: CoverProblem, time_limit: float | None = None):
    """Lower bound from the LP relaxation solved by HiGHS.

    Returns
    -------
    bound : float or None
        A proven bound (see :func:`dual_bound`) or None if HiGHS gave no usable duals.
    lp : LpSolution or None
        The LP solution, for reuse (primal values for rounding).
    """
    from .highs import solve_lp

    lp = solve_lp(problem, time_limit=time_limit)
    if lp.duals is None:
        return None, lp
    return dual_bound(problem, lp.duals), lp


def lower_bound(problem: CoverProblem, kind: str = "auto", time_limit: float | None = None):
    """A proven lower bound of the requested kind, as a ``(bound, description)`` pair.

    ``kind`` is ``"lp"``, ``"disjoint"`` or ``"auto"`` (``"lp"`` if the matrix has at most
    :data:`AUTO_LP_MAX_NNZ` nonzeros). An LP that fails or runs out of time falls back to the
    combinatorial bound.
    """
    if problem.n_points == 0:
        return 0.0, "empty"
    if kind == "auto":
        kind = "lp" if problem.csr.nnz <= AUTO_LP_MAX_NNZ else "disjoint"
    if kind == "lp":
        bound, _ = lp_bound(problem, time_limit=time_limit)
        if bound is not None:
            return problem.round_bound(bound), "lp"
        logger.warning("LP relaxation gave no usable duals; using the combinatorial bound")
    return problem.round_bound(disjoint_bound(problem)), "disjoint"
