"""The solver the lazy verification loop calls: which method fits the model, and a bound over all of it.

- ``views`` objective (any strategy), or a set-cover strategy: two stages, the report's order (the
  fewest views, then the fewest bases serving them; with ``ilp`` both exact set covers).
- ``time`` and ``bases`` with ``ilp``: the exact joint MIP when the model is small; on a large model
  (a dense pool on a fine base grid has millions of base-view pairs, more than HiGHS closes in a
  minute) a MIP *restricted* to the base poses near a minimum base cover (every pose within
  ``neighborhood`` of one of its bases; half that, or the cover's bases alone, when the
  restricted model would still hold more than ``restricted_pairs`` pairs). The restriction is chosen once and chosen again only when
  forbidden pairs leave it unable to cover a coverable point.

The lower bound always holds for the whole model: ``base_cost * (fewest bases) + view_cost * (fewest
views)``, each a proven bound of its own set cover (the base cover by HiGHS, the view cover by its LP
relaxation). It is computed on the first round and holds while the model still has to cover every
point it was computed for (forbidding pairs then only raises the optimum); once forbidden pairs
leave one of them uncoverable, an answer claims no bound (``info["whole_bound_stale"]``) and the
planner computes one for the points its final answer covers.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from ..cover.problem import TIME_LIMIT
from ..errors import InternalError
from .problem import JointProblem, JointSolution, bound_status, solve_joint
from .rows import point_bases

log = logging.getLogger(__name__)


class JointSolver:
    """``solver(problem, warm) -> JointSolution`` (see the module docstring).

    Parameters
    ----------
    strategy : str
        ``ilp`` or a set-cover strategy.
    objective : {"time", "views", "bases"}
    base_xy : (b, 2) float, metres
        Position of every base pose (the restriction's neighbourhoods).
    time_limit : float or None, seconds
        Wall-clock safety net of each solve (counted in ``time_limited``, with a warning: a plan
        it stopped depends on the machine).
    seed : int
    options : optcover.config.JointOptions
        ``mip_rel_gap``, ``mip_max_nodes``, ``neighborhood``, ``exact_pairs``,
        ``restricted_pairs``, ``lp_bound_nnz`` and ``point_base_nnz``.
    dominance_work : int, optional
        Work limit of the dominance test within a restriction (``PoolOptions.dominance_work``;
        None: its default).
    """

    def __init__(
        self, strategy: str, objective: str, base_xy, time_limit=None, seed: int = 0, options=None,
        dominance_work: int | None = None,
    ):  # fmt: skip
        from ..config.options import JointOptions, PoolOptions

        options = options or JointOptions()
        self.dominance_work = (
            PoolOptions().dominance_work if dominance_work is None else int(dominance_work)
        )
        self.strategy, self.objective = strategy, objective
        self.base_xy = np.asarray(base_xy, dtype=float).reshape(-1, 2)
        self.time_limit, self.seed, self.options = time_limit, int(seed), options
        self.neighborhood = float(options.neighborhood)
        self.exact_pairs, self.restricted_pairs = options.exact_pairs, options.restricted_pairs
        self._allowed = None  # (b,) bool: the restriction
        self._bound = None
        self._bound_for = None  # the coverable points of the model the bound was computed on
        self._first_cover = None
        self.restrictions = 0
        self.widenings = 0
        self.time_limited = 0  # solves stopped by the wall-clock safety net

    @property
    def method(self) -> str:
        if self.objective == "views" or self.strategy != "ilp":
            return "two_stage"
        return "restricted" if self._allowed is not None else "exact"

    def _solve(self, problem, strategy: str, warm=None, two_stage=False, gap=None) -> JointSolution:
        options = self.options
        if gap is not None:
            options = dataclasses.replace(options, mip_rel_gap=float(gap))
        solution = solve_joint(
            problem, strategy, self.time_limit, self.seed, warm, options, two_stage
        )
        if solution.status == TIME_LIMIT:
            self._stopped_on_time("a joint solve")
        return solution

    def exact(self, problem: JointProblem, warm=None) -> JointSolution:
        """The exact joint MIP of ``problem`` (the polish's small fixed-base models), counted
        and warned about like every solve when the safety net stops it."""
        return self._solve(problem, "ilp", warm)

    def _stopped_on_time(self, what: str) -> None:
        self.time_limited += 1
        log.warning(
            "%s stopped on its wall-clock time limit (%g s): the plan depends on this machine's "
            "speed and load; raise time_limit for a plan the options alone decide "
            "(joint.mip_max_nodes is the work limit)", what, self.time_limit,
        )  # fmt: skip

    @property
    def coarsens(self) -> bool:
        """Whether :meth:`coarse` solves otherwise than a call: a joint MIP (not the two-stage
        set covers) at a ``round_gap`` looser than ``mip_rel_gap``."""
        return self.method != "two_stage" and self.options.round_gap > self.options.mip_rel_gap

    def coarse(self, problem: JointProblem, warm=None) -> JointSolution:
        """As a call, with the joint MIP's gap ``options.round_gap`` (the lazy verification's
        rounds before its first verified answer)."""
        return self(problem, warm, gap=self.options.round_gap)

    def __call__(self, problem: JointProblem, warm=None, gap=None) -> JointSolution:
        """The joint model's answer (exact, restricted or two-stage, as the model's size and the
        objective decide); ``gap``: the joint MIP's relative gap (None: ``options.mip_rel_gap``;
        the two-stage set covers keep theirs)."""
        if self.objective == "views" or self.strategy != "ilp":
            return self._solve(problem, self.strategy, warm, two_stage=True)  # set covers: fast
        if self._allowed is None and problem.reach.nnz <= self.exact_pairs:
            return self._solve(problem, "ilp", warm, gap=gap)
        start = time.perf_counter()
        # the bound holds while every point it was computed for must still be covered: fewer
        # pairs or more points only raise the optimum. Once a point is lost (all its pairs
        # forbidden) it is stale: this answer then claims no bound (0), and the planner computes
        # one for its final answer (computing it again every round cost 7 s a round on the bunny)
        if self._bound is None:
            self._bound = self.whole_bound(problem)
            self._bound_for = problem.coverable.copy()
        stale = not np.isin(self._bound_for, problem.coverable).all()
        sub = self._restricted(problem, warm)
        if warm is None or not _feasible(sub, warm):
            # a fresh two-stage greedy answer: HiGHS then starts from an incumbent. Measured on
            # the bunny, it prunes far better than the previous answer completed greedily (the
            # restricted MIPs closed in 5 s from it, against a 10 % gap at the node limit)
            greedy = solve_joint(sub, "greedy", self.time_limit, self.seed, quick_bound=True)
            warm = (greedy.views, greedy.bases)
        solution = self._solve(sub, "ilp", warm, gap=gap)
        problem.verify(solution.views, solution.bases)
        bound = 0.0 if stale else min(self._bound, solution.objective)
        status = bound_status(solution.objective, bound, solution.status, "restricted joint MIP")
        info = {
            **solution.info,
            "method": "restricted",
            "restricted_base_poses": int(self._allowed.sum()),
            "restrictions": self.restrictions,
            "widenings": self.widenings,
            "restricted_bound": solution.lower_bound,
            "whole_bound": self._bound,
            "whole_bound_stale": bool(stale),
        }
        return dataclasses.replace(
            solution, lower_bound=float(bound), status=status, info=info,
            time_s=time.perf_counter() - start,
        )  # fmt: skip

    def _restricted(self, problem: JointProblem, warm) -> JointProblem:
        if self._allowed is None:
            self._allowed = self._restriction(problem, warm)
            self.restrictions += 1
        sub = self._apply(problem)
        missing = np.setdiff1d(problem.coverable, sub.coverable)
        if len(missing):
            # forbidden pairs (or new rows) left points the restriction cannot cover: widen it by
            # the base poses that cover them (greedy), keeping the rest of the restriction
            self._allowed = self._widened(problem, missing)
            self.widenings += 1
            sub = self._apply(problem)
        return sub

    def _widened(self, problem: JointProblem, missing) -> np.ndarray:
        """The restriction plus, greedily, base poses whose views see the ``missing`` points."""
        pb = point_bases(problem, missing)
        allowed = self._allowed.copy()
        left = np.ones(len(missing), dtype=bool)
        while left.any():
            gain = pb @ left.astype(np.float64)
            gain[allowed] = 0.0
            best = int(np.argmax(gain))
            if gain[best] <= 0:
                raise InternalError("a coverable point has no base pose whose views see it")
            allowed[best] = True
            left[pb.indices[pb.indptr[best] : pb.indptr[best + 1]]] = False
        log.info(
            "joint model restriction widened by %d base poses for %d points it could no longer "
            "cover", int(allowed.sum() - self._allowed.sum()), len(missing),
        )  # fmt: skip
        return allowed

    def _apply(self, problem: JointProblem) -> JointProblem:
        from ..views.dense_pool import undominated

        reach = problem.reach.tocsr() @ sparse.diags(self._allowed.astype(np.float64))
        reach = reach.astype(bool).tocsr()
        reach.eliminate_zeros()
        # views dominated within the restriction (same or fewer points from fewer of its bases)
        # are left out of it: they cannot improve a solution of the restricted model
        served = np.diff(reach.indptr) > 0
        keep = np.zeros(problem.n_views, dtype=bool)
        rows = np.flatnonzero(served)
        keep[rows[undominated(problem.matrix.tocsr()[rows], reach[rows], self.dominance_work)]] = (
            True
        )
        reach = sparse.diags(keep.astype(np.float64)) @ reach
        reach = reach.astype(bool).tocsr()
        reach.eliminate_zeros()
        return JointProblem(problem.matrix, reach, problem.view_cost, problem.base_cost)

    def _restriction(self, problem: JointProblem, warm) -> np.ndarray:
        if self._first_cover is not None:  # the whole bound's base cover, on the same model
            centres, self._first_cover = self._first_cover, None
        else:
            pb = point_bases(problem)
            useful = np.flatnonzero(np.diff(pb.indptr) > 0)
            result = self._base_cover(pb[useful])
            centres = useful[result.chosen]
        n_cover = len(centres)
        if warm is not None:
            centres = np.union1d(centres, np.asarray(warm[1], dtype=int))
        tree = cKDTree(self.base_xy)
        per_base = np.diff(problem.reach.tocsc().indptr)  # pairs each base pose brings
        # the neighbourhood, halved while the restricted model stays too large, down to the
        # cover's own bases
        for radius in (self.neighborhood, self.neighborhood / 2, 0.0):
            allowed = np.zeros(problem.n_bases, dtype=bool)
            allowed[centres] = True
            if radius > 0:
                for near in tree.query_ball_point(self.base_xy[centres], radius + 1e-9):
                    allowed[near] = True
            if per_base[allowed].sum() <= self.restricted_pairs:
                break
        log.info(
            "joint model restricted to %d of %d base poses within %.2f m of a %d-base cover",
            int(allowed.sum()), problem.n_bases, radius, n_cover,
        )  # fmt: skip
        return allowed

    def _base_cover(self, point_bases):
        """The fewest bases whose views could see every coverable point (a set cover, ILP)."""
        from .. import cover

        result = cover.solve(
            point_bases, strategy="ilp", time_limit=self.time_limit, seed=self.seed,
            mip_max_nodes=self.options.mip_max_nodes, mip_rel_gap=self.options.mip_rel_gap,
        )  # fmt: skip
        if result.status == TIME_LIMIT:
            self._stopped_on_time("the base cover")
        return result

    def whole_bound(self, problem: JointProblem) -> float:
        """``base_cost * (fewest bases) + view_cost * (fewest views)``, both proven bounds, for
        covering ``problem.coverable``."""
        from ..cover.bounds import disjoint_bound, dual_bound
        from ..cover.highs import solve_lp
        from ..cover.problem import make_problem

        pb = point_bases(problem)
        useful = np.flatnonzero(np.diff(pb.indptr) > 0)
        bases = self._base_cover(pb[useful])
        if self._allowed is None:  # the restriction, still to choose, will start from it
            self._first_cover = useful[bases.chosen]
        views = make_problem(problem.matrix.tocsr()[problem.usable])
        view_bound = disjoint_bound(views)  # cheap; the LP's is better where it is affordable
        if views.csr.nnz <= self.options.lp_bound_nnz:  # a huge pool's LP takes minutes (IPM)
            lp = solve_lp(views, time_limit=self.time_limit)
            if lp.time_limited:
                self._stopped_on_time("the views' LP bound")
            if lp.duals is not None:
                view_bound = max(view_bound, dual_bound(views, lp.duals))
        view_bound = views.round_bound(view_bound)
        bound = problem.base_cost * bases.lower_bound + problem.view_cost * view_bound
        log.info(
            "joint bound: at least %g bases and %g views, %.6g in all",
            bases.lower_bound, view_bound, bound,
        )  # fmt: skip
        return float(bound) if math.isfinite(bound) else 0.0


def _feasible(problem: JointProblem, warm) -> bool:
    """Whether ``warm`` = (views, bases) is an answer of ``problem``."""
    try:
        problem.verify(np.asarray(warm[0], dtype=int), np.asarray(warm[1], dtype=int))
    except InternalError:
        return False
    return True
