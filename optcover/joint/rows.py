"""Row generation: solve the joint model over representative points, then cover the rest.

On a large mesh the joint model's rows (one per coverable point) make its LP relaxation huge: the
bunny at 2 m has 11,879 coverable points, each seen by a median of 2,223 of 58,768 views (28 M
nonzeros), and HiGHS does not finish the root LP of the restricted MIP in a minute. Nearby,
similarly facing points are seen by nearly the same views, so covering one of them almost always
covers the others:

1. The *active rows* start as one representative per surface patch (cells of ``row_cell`` metres
   crossed with the 26 normal bins of :func:`optcover.patches.surface_patches`): the point of the
   patch that the fewest views see (the hardest to cover).
2. The inner solver solves the model with only the active rows. Its lower bound holds for the whole
   model: dropping rows can only lower the optimum.
3. Coverable points the answer leaves unseen join the active rows, and the model is solved again,
   warm started, at most ``row_rounds`` times. Then what is still unseen is covered greedily
   (:func:`~optcover.joint.problem.greedy_completion`: views the chosen bases serve first); those
   points stay active rows, so the next call (the lazy verification's next round) solves for
   them.

The answer covers every coverable point of the whole model and is re-checked on it; its objective
is recomputed there. The loop is one object (:class:`RowGeneration`) that owns its state: the active
rows, kept from one call to the next (the lazy verification calls it again after forbidding pairs).
Models with at most ``row_points`` coverable points are passed straight to the inner solver.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable

import numpy as np
from scipy import sparse

from .problem import ROW_BLOCK, JointProblem, JointSolution, bound_status, greedy_completion

log = logging.getLogger(__name__)


def representatives(points, normals, candidates, matrix, cell: float) -> np.ndarray:
    """Per patch of ``candidates``, the point the fewest views see.

    Parameters
    ----------
    points, normals : (n, 3) float
        Every point (metres) and its unit normal.
    candidates : (c,) int
        The points to choose among (the coverable ones).
    matrix : (n_views, n) sparse bool
        Visibility (of the views that count: those some base serves).
    cell : float, metres
        Side of the patches' cells.

    Returns
    -------
    (p,) int, sorted: one point per patch.
    """
    from ..structure.patches import surface_patches

    candidates = np.asarray(candidates, dtype=int)
    if len(candidates) == 0:
        return candidates
    labels, _ = surface_patches(points[candidates], normals[candidates], cell)
    seen_by = np.diff(sparse.csc_matrix(matrix).indptr)[candidates]
    order = np.lexsort((candidates, seen_by, labels))  # per patch: fewest views, then lowest index
    first = np.r_[True, labels[order][1:] != labels[order][:-1]]
    return np.sort(candidates[order[first]])


def with_rows(problem: JointProblem, rows, block: int = ROW_BLOCK) -> JointProblem:
    """The model with only ``rows`` as points to cover (the other columns emptied), built in
    blocks of ``block`` views (no float copy of the matrix)."""
    keep = np.zeros(problem.n_points, dtype=bool)
    keep[np.asarray(rows, dtype=int)] = True
    full = problem.matrix.tocsr()
    parts = []
    for a in range(0, full.shape[0], block):
        block_ = full[a : a + block]  # a copy: the problem's matrix stays as it is
        block_.data = keep[block_.indices]
        block_.eliminate_zeros()
        parts.append(block_)
    matrix = sparse.vstack(parts, format="csr") if parts else full.copy()
    return JointProblem(matrix, problem.reach, problem.view_cost, problem.base_cost)


def point_bases(problem: JointProblem, points=None) -> sparse.csr_matrix:
    """``(n_bases, n_points)`` bool: base b can cover point i with some view it serves (only the
    columns ``points``, in their order, when given)."""
    usable = problem.usable
    matrix = problem.matrix if points is None else problem.matrix.tocsc()[:, points]
    a = matrix.tocsr()[usable].astype(np.int32)
    r = problem.reach.tocsr()[usable].astype(np.int32)
    pb = (r.T @ a).tocsr()
    pb.data[:] = 1
    return pb.astype(bool)


class RowGeneration:
    """``solver(problem, warm) -> JointSolution`` over every row (see the module docstring).

    Parameters
    ----------
    inner : callable
        ``inner(problem, warm) -> JointSolution``, e.g. a :class:`~optcover.joint.solver.JointSolver`.
    points, normals : (n, 3) float
        The model's points (metres) and unit normals.
    options : optcover.config.JointOptions
        ``row_points``, ``row_cell``, ``row_rounds`` and ``round_gap``.
    """

    def __init__(self, inner: Callable, points, normals, options):
        self.inner = inner
        self.points = np.asarray(points, dtype=float)
        self.normals = np.asarray(normals, dtype=float)
        self.row_points, self.row_rounds = int(options.row_points), int(options.row_rounds)
        self.cell = float(options.row_cell)
        self.round_gap = float(options.round_gap)
        # the active rows, kept between calls (None: every row, or no call yet)
        self.active: np.ndarray | None = None
        self.solves = 0
        self.rows_added = 0

    def coarse(self, problem: JointProblem, warm=None) -> JointSolution:
        """As a call, with the joint MIP's gap ``options.round_gap`` (see
        :meth:`~optcover.joint.solver.JointSolver.coarse`)."""
        return self(problem, warm, gap=self.round_gap)

    def __call__(self, problem: JointProblem, warm=None, gap=None) -> JointSolution:
        """The inner solve's answer over the active rows, the points it leaves unseen added;
        ``gap``: the joint MIP's relative gap, passed on (None: the inner solve's own)."""
        coverable = problem.coverable
        pass_on = {} if gap is None else {"gap": gap}
        if len(coverable) <= self.row_points:
            return self.inner(problem, warm, **pass_on)
        start = time.perf_counter()
        if self.active is None:
            usable = problem.matrix.tocsr()[problem.usable]  # views some base serves
            self.active = representatives(self.points, self.normals, coverable, usable, self.cell)
            log.info(
                "row generation: %d representative points of %d coverable (%.2f m patches)",
                len(self.active), len(coverable), self.cell,
            )  # fmt: skip
        rounds, missing = 0, coverable[:0]
        while True:
            rounds += 1
            self.solves += 1
            solution = self.inner(with_rows(problem, self.active), warm, **pass_on)
            missing = coverable[~problem.seen(solution.views)[coverable]]
            if len(missing) == 0:
                break
            # the points left unseen join the active rows (kept for the next call too)
            self.active = np.union1d(self.active, missing)
            self.rows_added += len(missing)
            log.info(
                "row generation: %d points the answer leaves unseen join the %d active rows",
                len(missing), len(self.active),
            )  # fmt: skip
            if rounds > self.row_rounds:
                break
            warm = (solution.views, solution.bases)
        views, bases = solution.views, solution.bases
        if len(missing):
            views, bases = greedy_completion(problem, views, bases)
        problem.verify(views, bases)  # every coverable point of the whole model
        objective = problem.objective(views, bases)
        bound = min(float(solution.lower_bound), objective)  # a relaxation's bound
        status = bound_status(objective, bound, solution.status, "row generation")
        info = {
            **solution.info,
            "row_generation": {
                "active_rows": int(len(self.active)),  # with the points left unseen
                "coverable_points": int(len(coverable)),
                "rounds": rounds,
                "solves_in_all": self.solves,
                "rows_added_in_all": self.rows_added,
                "completed_points": int(len(missing)),
                "completed_views": int(len(np.setdiff1d(views, solution.views))),
            },
        }
        return dataclasses.replace(
            solution, views=views, bases=bases, objective=objective, lower_bound=bound,
            status=status, info=info, time_s=time.perf_counter() - start,
            uncoverable=np.setdiff1d(np.arange(problem.n_points), coverable),
        )  # fmt: skip
