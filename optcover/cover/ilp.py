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
from .bounds import disjoint_bound, lagrangian_bound
from .greedy import greedy_fill, prune_redundant
from .problem import FEASIBLE, OPTIMAL, OPTIMAL_RTOL, TIME_LIMIT, CoverProblem, clamp_bound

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
        LP solver of the MIP's relaxations. ``"ipm"`` helps on dense random matrices
        (pitfalls) but is slower on OR-Library: all 45 weighted instances took 177 s in total
        with it against 95-109 s with ``"choose"`` (dual simplex).
    warm_start : bool
        Hand the greedy cover to HiGHS as its first incumbent (OR-Library total: 95-109 s with,
        115 s without). HiGHS 1.16 with a warm start sometimes misreports the objective and
        stops early; that is detected and the model solved again cold.
    mip_max_nodes : int or None
        Branch-and-bound nodes HiGHS may explore (a work limit: unlike ``time_limit``, the same
        on any machine); on it the incumbent is returned with its bound (``FEASIBLE``). None: no
        limit.
    """

    mip_rel_gap: float = 1e-6
    mip_lp_solver: str = "choose"
    warm_start: bool = True
    mip_max_nodes: int | None = None

    def validate(self) -> None:
        gap = self.mip_rel_gap
        if not isinstance(gap, (int, float)) or not math.isfinite(gap) or not 0 <= gap < 1:
            raise ConfigError(f"mip_rel_gap must lie in [0, 1), got {gap!r}")
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ConfigError(f"warm_start must be True or False, got {self.warm_start!r}")
        nodes = self.mip_max_nodes
        if nodes is not None and (
            isinstance(nodes, (bool, np.bool_))
            or not isinstance(nodes, (int, np.integer))
            or nodes < 0
        ):
            raise ConfigError(f"mip_max_nodes must be None or an integer >= 0, got {nodes!r}")
        if self.mip_lp_solver not in _highs.LP_SOLVERS:
            raise ConfigError(
                f"unknown mip_lp_solver {self.mip_lp_solver!r}; valid: {', '.join(_highs.LP_SOLVERS)}"
            )


@dataclass(frozen=True)
class _MipRun:
    chosen: np.ndarray | None  # a verified cover, or None
    objective: float  # recomputed cost of ``chosen`` (inf without one)
    reported: float  # HiGHS's objective value
    dual_bound: float
    model_status: str
    optimal: bool  # HiGHS said "Optimal"
    time_limited: bool
    nodes: int
    mip_gap: float

    @property
    def consistent(self) -> bool:
        """HiGHS's objective matches the cost of the columns it returned."""
        return self.chosen is not None and abs(self.objective - self.reported) <= 1e-6 * max(
            1.0, abs(self.objective)
        )


def _run_mip(problem: CoverProblem, options: IlpOptions, warm, time_left) -> _MipRun:
    import highspy

    highs_options = {
        "mip_rel_gap": float(options.mip_rel_gap),
        "mip_lp_solver": options.mip_lp_solver,
    }
    if options.mip_max_nodes is not None:
        highs_options["mip_max_nodes"] = int(options.mip_max_nodes)
    if time_left is not None:
        highs_options["time_limit"] = float(max(1e-3, time_left))
    highs = _highs.new_highs(**highs_options)
    _highs.pass_cover_model(highs, problem, integer=True)
    if warm is not None:
        solution = highspy.HighsSolution()
        values = np.zeros(problem.n_candidates)
        values[warm] = 1.0
        solution.col_value = values
        if highs.setSolution(solution) == highspy.HighsStatus.kError:
            logger.warning("HiGHS rejected the greedy warm start")
    name = _highs.run(highs)
    model_status = highs.getModelStatus()
    info = highs.getInfo()
    solution = highs.getSolution()
    chosen, objective = None, math.inf
    if solution.value_valid:
        values = np.asarray(solution.col_value, dtype=np.float64)
        candidate = np.flatnonzero(values > 0.5).astype(np.int64)
        missing = problem.uncovered(candidate)
        if missing.size:
            logger.warning("HiGHS returned a solution leaving %d points uncovered", missing.size)
        else:
            chosen, objective = candidate, problem.objective(candidate)
    else:
        logger.warning("HiGHS returned no valid solution (status %r)", name)
    bound = float(info.mip_dual_bound)
    return _MipRun(
        chosen=chosen,
        objective=objective,
        reported=float(info.objective_function_value),
        dual_bound=bound if math.isfinite(bound) else 0.0,
        model_status=name,
        optimal=model_status == highspy.HighsModelStatus.kOptimal,
        time_limited=model_status == highspy.HighsModelStatus.kTimeLimit,
        nodes=int(info.mip_node_count),
        mip_gap=float(info.mip_gap),
    )


def solve_ilp(problem: CoverProblem, options: IlpOptions, time_limit, rng, deadline):
    """Run the ILP strategy; returns ``(chosen, lower_bound, status, solver, info)``."""
    greedy = prune_redundant(problem, greedy_fill(problem))
    greedy_objective = problem.objective(greedy)

    def time_left():
        return None if deadline is None else deadline - time.perf_counter()

    run = _run_mip(problem, options, greedy if options.warm_start else None, time_left())
    runs = [run]
    if run.chosen is not None and not run.consistent:
        # Measured on HiGHS 1.16: with a warm start and presolve, about 1 small instance in 150
        # reports a lower objective than its columns cost and stops early as "Optimal".
        logger.info(
            "HiGHS reported objective %g for a solution costing %g; solving again without "
            "the warm start",
            run.reported,
            run.objective,
        )
        left = time_left()
        if options.warm_start and (left is None or left > 0):
            runs.append(_run_mip(problem, options, None, left))

    chosen, objective, source = greedy, greedy_objective, "greedy"
    for r in runs:
        if r.chosen is not None and r.objective <= objective:
            chosen, objective, source = r.chosen, r.objective, "highs"
    chosen = prune_redundant(problem, chosen)
    objective = problem.objective(chosen)
    last = runs[-1]

    # Each run's dual bound is valid up to HiGHS's tolerances; the best of them counts. A solver's
    # bound is re-checked, not trusted: one above the cost of a verified cover is dropped.
    bound = 0.0
    for r in runs:
        dual = problem.round_bound(r.dual_bound)
        if dual > objective + OPTIMAL_RTOL * max(1.0, objective):
            logger.warning(
                "HiGHS dual bound %g exceeds the cost %g of a verified cover; not used",
                dual, objective,
            )  # fmt: skip
            continue
        bound = max(bound, min(dual, objective))
    details = {
        "highs_status": last.model_status,
        "highs_objective": last.reported,
        "highs_mip_gap": last.mip_gap,
        "highs_dual_bound": last.dual_bound,
        "highs_nodes": last.nodes,
        "highs_runs": len(runs),
        "greedy_objective": greedy_objective,
        "source": source,
    }
    if not problem.is_proven(objective, bound):
        # Stopped early (perhaps before the root LP): a cheap bound of our own may be stronger
        # (its fixed iteration count, not a time budget, so the same on any machine).
        own = problem.round_bound(
            max(disjoint_bound(problem), lagrangian_bound(problem, objective))
        )
        details["own_bound"] = own
        bound = max(bound, clamp_bound(own, objective, "combinatorial/Lagrangian"))
    if problem.is_proven(objective, bound):
        status = OPTIMAL
    elif last.time_limited:
        status = TIME_LIMIT
    else:
        status = FEASIBLE
        if last.optimal:
            logger.info(
                "HiGHS stopped on its gap tolerance (gap %.3g) without proving optimality",
                last.mip_gap,
            )
    solver = f"highs-{_highs.version()} mip"
    if source == "greedy":
        solver += " (greedy incumbent)"
    return chosen, bound, status, solver, details
