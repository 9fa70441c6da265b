"""LP relaxation plus rounding: a bound and a cover from one LP solve.

The LP optimum (made rigorous through its duals, :func:`bounds.dual_bound`) is the lower bound.
The cover comes from rounding the LP solution, completing it with greedy (repair) and dropping
redundant candidates, so it is always a cover:

* ``"randomized"``: each trial takes candidate ``j`` with probability ``x_j`` (``x_j = 1``
  always), repairs and prunes; the cheapest of ``rounds`` trials, together with the threshold
  rounding, is kept.
* ``"threshold"``: take every ``x_j >= threshold``, repair, prune.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import highs as _highs
from .bounds import disjoint_bound, dual_bound
from .greedy import greedy_fill, prune_redundant
from .problem import FEASIBLE, OPTIMAL, TIME_LIMIT, CoverProblem

logger = logging.getLogger(__name__)

ROUNDINGS = ("randomized", "threshold")


@dataclass(frozen=True)
class LpOptions:
    """Options of the ``lp`` strategy.

    Attributes
    ----------
    rounding : {"randomized", "threshold"}
        How the fractional LP solution becomes a set (see the module docstring).
    rounds : int
        Trials of randomised rounding.
    threshold : float
        Threshold of ``"threshold"`` rounding (also the first trial of ``"randomized"``).
    lp_solver : {"choose", "simplex", "ipm", "pdlp"}
        HiGHS LP solver.
    """

    rounding: str = "randomized"
    rounds: int = 16
    threshold: float = 0.5
    lp_solver: str = "choose"

    def validate(self) -> None:
        if self.rounding not in ROUNDINGS:
            raise ConfigError(f"unknown rounding {self.rounding!r}; valid: {', '.join(ROUNDINGS)}")
        if not isinstance(self.rounds, (int, np.integer)) or self.rounds < 1:
            raise ConfigError(f"rounds must be a positive integer, got {self.rounds!r}")
        t = self.threshold
        if not isinstance(t, (int, float)) or not (0 < t <= 1):
            raise ConfigError(f"threshold must lie in (0, 1], got {t!r}")
        if self.lp_solver not in _highs.LP_SOLVERS:
            raise ConfigError(
                f"unknown lp_solver {self.lp_solver!r}; valid: {', '.join(_highs.LP_SOLVERS)}"
            )


def _repair(problem: CoverProblem, partial: np.ndarray) -> np.ndarray:
    return prune_redundant(problem, greedy_fill(problem, partial))


def solve_lp_rounding(problem: CoverProblem, options: LpOptions, time_limit, rng, deadline):
    """Run the LP strategy; returns ``(chosen, lower_bound, status, solver, info)``."""
    lp_time = None if time_limit is None else max(1e-3, deadline - time.perf_counter())
    lp = _highs.solve_lp(problem, time_limit=lp_time, solver=options.lp_solver)
    details = {"lp_status": lp.model_status, "lp_objective": lp.objective}

    if lp.duals is not None:
        bound = dual_bound(problem, lp.duals)
        details["bound"] = "lp"
    else:
        logger.warning(
            "LP relaxation gave no duals (status %r); combinatorial bound", lp.model_status
        )
        bound = disjoint_bound(problem)
        details["bound"] = "disjoint"
    bound = problem.round_bound(bound)

    if lp.values is None:
        logger.warning("LP relaxation gave no primal values; greedy cover instead of rounding")
        chosen = _repair(problem, np.zeros(0, dtype=np.int64))
        details["rounding"] = "none (greedy)"
    else:
        x = lp.values
        tol = 1e-9
        chosen = _repair(problem, np.flatnonzero(x >= options.threshold - tol))
        best = problem.objective(chosen)
        details["threshold_objective"] = best
        if options.rounding == "randomized":
            ones = x >= 1 - tol
            support = np.flatnonzero((x > tol) & ~ones)
            fixed = np.flatnonzero(ones)
            for trial in range(options.rounds):
                if deadline is not None and time.perf_counter() > deadline:
                    details["rounds_done"] = trial
                    break
                draw = support[rng.random(support.size) < x[support]]
                candidate = _repair(problem, np.concatenate([fixed, draw]))
                objective = problem.objective(candidate)
                if objective < best:
                    chosen, best = candidate, objective
            else:
                details["rounds_done"] = options.rounds
        details["rounding"] = options.rounding

    objective = problem.objective(chosen)
    if bound > objective:
        logger.warning("LP bound %g exceeds the cover's cost %g; clamped", bound, objective)
        bound = objective
    if problem.is_proven(objective, bound):
        status = OPTIMAL
    elif lp.time_limited:
        status = TIME_LIMIT
    else:
        status = FEASIBLE
    solver = f"highs-{_highs.version()} lp+{details['rounding'].split()[0]} rounding"
    return chosen, bound, status, solver, details
