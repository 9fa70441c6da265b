"""Minimum-cost set cover as a binary program solved by HiGHS (branch and cut).

The greedy cover is the warm start and the fallback: whatever HiGHS returns is checked (it must
cover every point; its objective is recomputed from the columns) and the better of the two is
kept, so ``ilp`` is never worse than ``greedy``. HiGHS's dual bound is the lower bound.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import highs as _highs
from .bounds import disjoint_bound
from .greedy import greedy_fill, prune_redundant
from .problem import FEASIBLE, OPTIMAL, TIME_LIMIT, CoverProblem

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class IlpOptions:
    """Options of the ``ilp`` strategy.

    Attributes
    ----------
    mip_rel_gap : float
        HiGHS stops when ``(incumbent - dual bound) / incumbent`` falls below this. For integral
        costs any gap below ``1 / objective`` already proves optimality.
    mip_lp_solver : {"choose", "simplex", "ipm", "pdlp"}
        LP solver of the root and node relaxations. ``"ipm"`` helps on dense random matrices
        (pitfalls) but measured slower on OR-Library (see ``experiments/orlib.py``).
    warm_start : bool
        Hand the greedy cover to HiGHS as its first incumbent.
    """

    mip_rel_gap: float = 1e-6
    mip_lp_solver: str = "choose"
    warm_start: bool = True

    def validate(self) -> None:
        gap = self.mip_rel_gap
        if not isinstance(gap, (int, float)) or not math.isfinite(gap) or not 0 <= gap < 1:
            raise ConfigError(f"mip_rel_gap must lie in [0, 1), got {gap!r}")
        if self.mip_lp_solver not in _highs.LP_SOLVERS:
            raise ConfigError(
                f"unknown mip_lp_solver {self.mip_lp_solver!r}; valid: {', '.join(_highs.LP_SOLVERS)}"
            )


def solve_ilp(problem: CoverProblem, options: IlpOptions, time_limit, rng, deadline):
    """Run the ILP strategy; returns ``(chosen, lower_bound, status, solver, info)``."""
    import highspy

    start = time.perf_counter()
    greedy = prune_redundant(problem, greedy_fill(problem))
    greedy_objective = problem.objective(greedy)

    highs_options = {
        "mip_rel_gap": float(options.mip_rel_gap),
        "mip_lp_solver": options.mip_lp_solver,
    }
    if time_limit is not None:
        highs_options["time_limit"] = max(1e-3, deadline - time.perf_counter())
    highs = _highs.new_highs(**highs_options)
    _highs.pass_cover_model(highs, problem, integer=True)
    if options.warm_start:
        warm = highspy.HighsSolution()
        values = np.zeros(problem.n_candidates)
        values[greedy] = 1.0
        warm.col_value = values
        if highs.setSolution(warm) == highspy.HighsStatus.kError:
            logger.warning("HiGHS rejected the greedy warm start")
    name = _highs.run(highs)
    model_status = highs.getModelStatus()
    info = highs.getInfo()
    solution = highs.getSolution()
    time_limited = model_status == highspy.HighsModelStatus.kTimeLimit
    details = {
        "highs_status": name,
        "highs_objective": float(info.objective_function_value),
        "highs_mip_gap": float(info.mip_gap),
        "highs_dual_bound": float(info.mip_dual_bound),
        "highs_nodes": int(info.mip_node_count),
        "greedy_objective": greedy_objective,
        "highs_time_s": time.perf_counter() - start,
    }

    chosen, source = greedy, "greedy"
    if solution.value_valid:
        values = np.asarray(solution.col_value, dtype=np.float64)
        candidate = np.flatnonzero(values > 0.5).astype(np.int64)
        missing = problem.uncovered(candidate)
        if missing.size:
            logger.warning(
                "HiGHS returned a solution leaving %d points uncovered; keeping greedy's",
                missing.size,
            )
        else:
            objective = problem.objective(candidate)
            reported = details["highs_objective"]
            if abs(objective - reported) > 1e-6 * max(1.0, abs(objective)):
                logger.warning(
                    "HiGHS reported objective %g for a solution costing %g", reported, objective
                )
            if objective <= greedy_objective:
                chosen, source = candidate, "highs"
    else:
        logger.warning("HiGHS returned no valid solution (status %r); keeping greedy's", name)
    chosen = prune_redundant(problem, chosen)
    objective = problem.objective(chosen)
    details["source"] = source

    bound = float(info.mip_dual_bound)
    if not math.isfinite(bound):
        bound = 0.0
    bound = problem.round_bound(bound)
    if not problem.is_proven(objective, bound):
        # Stopped early (perhaps before the root LP): a cheap bound of our own may be stronger.
        own = problem.round_bound(disjoint_bound(problem))
        details["disjoint_bound"] = own
        bound = max(bound, own)
    if bound > objective + 1e-9 * max(1.0, objective):
        logger.warning("HiGHS dual bound %g exceeds the cover's cost %g; clamped", bound, objective)
        bound = objective
    if problem.is_proven(objective, bound):
        status = OPTIMAL
    elif time_limited:
        status = TIME_LIMIT
    else:
        status = FEASIBLE
        if model_status == highspy.HighsModelStatus.kOptimal:
            logger.info(
                "HiGHS stopped on its gap tolerance (gap %.3g) without proving optimality",
                info.mip_gap,
            )
    solver = f"highs-{_highs.version()} mip"
    if source == "greedy":
        solver += " (greedy incumbent)"
    return chosen, bound, status, solver, details
