"""LP relaxation plus rounding: a bound and a cover from one LP solve.

The LP optimum (made rigorous through its duals, :func:`bounds.dual_bound`) is the lower bound,
rounded up for integral costs. The cover comes from rounding the LP solution, completing it with
greedy (repair) and dropping redundant candidates, so it is always a cover; the cheapest of

* plain greedy (no LP information; it wins when the LP was interrupted),
* threshold rounding: every ``x_j >= threshold``,
* and, for ``rounding="randomized"`` (the default), ``rounds`` trials that each take candidate
  ``j`` with probability ``x_j``

is returned. Measured on the 45 weighted OR-Library instances (``experiments/orlib.py``): mean
excess over the optimum 2.33 % with threshold rounding, 1.71 % randomised with 16 rounds (the
default), 1.27 % with 64 rounds; greedy alone 5.33 %.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from . import highs as _highs
from .bounds import disjoint_bound, dual_bound, lagrangian_bound
from .greedy import greedy_fill, prune_redundant
from .problem import FEASIBLE, OPTIMAL, TIME_LIMIT, CoverProblem, clamp_bound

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
        Threshold of the threshold rounding (done for ``"randomized"`` too).
    lp_solver : {"choose", "simplex", "ipm", "pdlp"}
        HiGHS LP solver. Interior point (with HiGHS's crossover) is as fast as dual simplex on
        OR-Library and 7x faster on geometric visibility-like matrices.
    """

    rounding: str = "randomized"
    rounds: int = 16
    threshold: float = 0.5
    lp_solver: str = "ipm"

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

    bound, details["bound"] = disjoint_bound(problem), "disjoint"
    if lp.duals is not None:
        lp_bound = dual_bound(problem, lp.duals)
        if lp_bound >= bound:
            bound, details["bound"] = lp_bound, "lp"
    else:
        logger.warning("LP relaxation gave no duals (status %r)", lp.model_status)
    if lp.duals is None or lp.time_limited:
        # An interrupted LP: the subgradient bound may be stronger (its fixed iteration count).
        lagrangian = lagrangian_bound(problem)
        if lagrangian > bound:
            bound, details["bound"] = lagrangian, "lagrangian"
    bound = problem.round_bound(bound)

    # Plain greedy is cheap and sometimes beats the rounding of an interrupted LP.
    chosen = _repair(problem, np.zeros(0, dtype=np.int64))
    best = problem.objective(chosen)
    details["greedy_objective"] = best
    source = "greedy"
    if lp.values is None:
        logger.warning("LP relaxation gave no primal values; greedy cover instead of rounding")
    else:
        x = lp.values
        tol = 1e-9
        candidate = _repair(problem, np.flatnonzero(x >= options.threshold - tol))
        objective = problem.objective(candidate)
        details["threshold_objective"] = objective
        if objective <= best:
            chosen, best, source = candidate, objective, "threshold"
        if options.rounding == "randomized":
            ones = x >= 1 - tol
            support = np.flatnonzero((x > tol) & ~ones)
            fixed = np.flatnonzero(ones)
            details["rounds_done"] = 0
            for trial in range(options.rounds):
                if deadline is not None and time.perf_counter() > deadline:
                    break
                draw = support[rng.random(support.size) < x[support]]
                candidate = _repair(problem, np.concatenate([fixed, draw]))
                objective = problem.objective(candidate)
                details["rounds_done"] = trial + 1
                if objective < best:
                    chosen, best, source = candidate, objective, "randomized"
    details["source"] = source

    objective = problem.objective(chosen)
    bound = clamp_bound(bound, objective, details["bound"])
    if problem.is_proven(objective, bound):
        status = OPTIMAL
    elif lp.time_limited:
        status = TIME_LIMIT
    else:
        status = FEASIBLE
    solver = f"highs-{_highs.version()} lp+{options.rounding} rounding"
    return chosen, bound, status, solver, details
