"""The joint model of bases and views, and its solvers.

With candidate views ``v`` (rows of the visibility matrix ``A``) and candidate base poses ``b``
(columns of the reach matrix ``R``: ``R[v, b]`` iff base ``b`` reaches view ``v`` on the capability
map and the pair has not failed verification)::

    min   base_cost * sum_b y_b + view_cost * sum_v x_v
    s.t.  sum_{v : A[v, i]} x_v >= 1                 every coverable point i
          x_v <= sum_{b : R[v, b]} y_b               every view v (a view needs a chosen base)
          sum_{b : b reaches a view of i} y_b >= 1   every coverable point i (implied; tightens the LP)
          x, y binary

A point is coverable when some view that some base reaches sees it. The objectives
(:data:`OBJECTIVES`) differ only in the two costs (:func:`costs_for`): ``time`` weighs a base stop
and a view by the time model's seconds; ``views`` and ``bases`` are lexicographic (the second term's
unit cost is below ``1 / (number of points + 1)``, so no number of the second kind outweighs one of
the first). The route between bases is not in this model: it is planned after the bases are chosen
and its drive time added to the mission (a second pass).

``ilp`` solves the model exactly with HiGHS (branch and cut). The set-cover strategies (``greedy``,
``greedy_random``, ``lp``) solve it in two stages, the report's order: the fewest views by the
strategy, then the fewest bases serving them by the same strategy; ``two_stage`` asks the same of
``ilp`` (two exact set covers: on a dense pool the fewest views alone is a hard set cover, and the
whole lexicographic MIP is far harder; measured on the bundled tank: the views cover is proven
in 21 s, the whole MIP has no bound after 60 s). Every answer is re-checked here
(:meth:`JointProblem.verify`) and its objective recomputed from its columns.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import sparse

from ..cover import highs as _highs
from ..cover.problem import FEASIBLE, OPTIMAL, TIME_LIMIT, relative_gap
from ..errors import ConfigError, InternalError

log = logging.getLogger(__name__)

OBJECTIVES = ("time", "views", "bases")


def costs_for(objective: str, time_model, n_points: int) -> tuple[float, float]:
    """``(view_cost, base_cost)`` of an objective.

    Parameters
    ----------
    objective : {"time", "views", "bases"}
    time_model : optcover.config.TimeModel
        Seconds per base stop and per view (``time``).
    n_points : int
        Points to cover: the lexicographic objectives weigh the second kind by ``1 / (n + 1)``.
    """
    eps = 1.0 / (n_points + 1.0)
    if objective == "time":
        return float(time_model.view_s), float(time_model.stop_s)
    if objective == "views":
        return 1.0, eps
    if objective == "bases":
        return eps, 1.0
    raise ConfigError(f"unknown objective {objective!r}; valid: {', '.join(OBJECTIVES)}")


@dataclass(frozen=True)
class JointProblem:
    """Candidate views and base poses (see the module docstring).

    Attributes
    ----------
    matrix : scipy.sparse.csr_matrix of bool, (n_views, n_points)
        ``matrix[v, i]`` iff view ``v`` sees point ``i``.
    reach : scipy.sparse.csr_matrix of bool, (n_views, n_bases)
        ``reach[v, b]`` iff base ``b`` may serve view ``v``.
    view_cost, base_cost : float
        Positive costs of a view and of a base.
    """

    matrix: object
    reach: object
    view_cost: float
    base_cost: float

    def __post_init__(self):
        if self.matrix.shape[0] != self.reach.shape[0]:
            raise ConfigError(
                f"visibility ({self.matrix.shape[0]} views) and reach ({self.reach.shape[0]} "
                "views) matrices disagree"
            )
        for name in ("view_cost", "base_cost"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")

    @property
    def n_views(self) -> int:
        return int(self.matrix.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.matrix.shape[1])

    @property
    def n_bases(self) -> int:
        return int(self.reach.shape[1])

    @cached_property
    def usable(self) -> np.ndarray:
        """Views some base may serve, sorted."""
        return np.flatnonzero(np.diff(self.reach.tocsr().indptr) > 0)

    @cached_property
    def coverable(self) -> np.ndarray:
        """Points some usable view sees, sorted."""
        return np.flatnonzero(self.seen(self.usable))

    def objective(self, views, bases) -> float:
        return float(self.view_cost * len(views) + self.base_cost * len(bases))

    def cost(self, assignment: dict) -> float:
        """The objective of an assignment ``view -> base``."""
        return self.objective(assignment, set(assignment.values()))

    def seen(self, views) -> np.ndarray:
        """``(n_points,)`` bool: the points some of ``views`` see (in blocks of
        :data:`ROW_BLOCK` views: no copy of the whole matrix)."""
        seen = np.zeros(self.n_points, dtype=bool)
        views = np.asarray(views, dtype=int)
        matrix = self.matrix.tocsr()
        for a in range(0, len(views), ROW_BLOCK):
            seen[matrix[views[a : a + ROW_BLOCK]].indices] = True
        return seen

    def serving(self, view: int, bases) -> np.ndarray:
        """The bases among ``bases`` that may serve ``view``."""
        reach = self.reach.tocsr()
        row = reach.indices[reach.indptr[view] : reach.indptr[view + 1]]
        return np.intersect1d(row, bases)

    def verify(self, views, bases) -> None:
        """Raise :class:`InternalError` unless the views cover every coverable point and each has a
        chosen base that may serve it."""
        views = np.asarray(views, dtype=int)
        missing = np.setdiff1d(self.coverable, np.flatnonzero(self.seen(views)))
        if len(missing):
            raise InternalError(
                f"joint solution leaves {len(missing)} coverable points uncovered (e.g. point "
                f"{int(missing[0])})"
            )
        for v in views:
            if len(self.serving(int(v), bases)) == 0:
                raise InternalError(f"joint solution's view {int(v)} has no chosen base serving it")


@dataclass(frozen=True)
class JointSolution:
    """An answer of :func:`solve_joint`.

    Attributes
    ----------
    views, bases : sorted int arrays
        Chosen views and base poses.
    objective : float
        Recomputed cost of the chosen columns.
    lower_bound : float
        Proven lower bound of the model's optimum (the model: this candidate pool and base grid).
    status : str
        ``OPTIMAL`` (objective meets the bound), ``FEASIBLE`` or ``TIME_LIMIT``.
    solver : str
    time_s : float, seconds
    uncoverable : sorted int array
        Points no usable view sees.
    info : dict
    """

    views: np.ndarray
    bases: np.ndarray
    objective: float
    lower_bound: float
    status: str
    solver: str
    time_s: float
    uncoverable: np.ndarray
    info: dict = field(default_factory=dict, compare=False)

    @property
    def gap(self) -> float:
        """Relative gap ``(objective - bound) / objective`` (:func:`~optcover.cover.problem
        .relative_gap`)."""
        return relative_gap(self.objective, self.lower_bound)


def solve_joint(
    problem: JointProblem,
    strategy: str = "ilp",
    time_limit: float | None = None,
    seed: int = 0,
    warm: tuple | None = None,
    options=None,
    two_stage: bool = False,
    quick_bound: bool = False,
) -> JointSolution:
    """Choose views and bases (see the module docstring).

    Parameters
    ----------
    problem : JointProblem
    strategy : str
        ``ilp`` (exact, HiGHS), or a set-cover strategy of :mod:`optcover.cover` for two stages.
    time_limit : float, optional, seconds
        Wall-clock safety net (status ``TIME_LIMIT`` when it stops the solve).
    seed : int
        Randomness of the randomised set-cover strategies.
    warm : (views, bases), optional
        A previous answer: its still-feasible part seeds HiGHS.
    options : optcover.config.JointOptions, optional
        ``mip_rel_gap``, ``mip_max_nodes`` (the work limit of HiGHS, here and in the set-cover
        ILPs of two stages) and ``point_base_nnz``; defaults when None.
    two_stage : bool
        ``ilp`` in two stages (the fewest views, then the fewest bases serving them); the other
        strategies always are.
    quick_bound : bool
        The greedy strategies report only their cheap combinatorial bound (a warm start, whose
        bound nobody reads: the Lagrangian one cost 0.6 s of a 0.8 s start, measured).

    Returns
    -------
    JointSolution, re-checked.
    """
    from ..config.options import JointOptions

    options = JointOptions() if options is None else options
    start = time.perf_counter()
    if len(problem.coverable) == 0:
        views = bases = np.zeros(0, dtype=int)
        bound, status, solver, info = 0.0, OPTIMAL, "trivial", {}
    elif strategy == "ilp" and not two_stage:
        views, bases, bound, status, solver, info = _solve_mip(
            problem, time_limit, warm, options, start
        )
    else:
        views, bases, bound, status, solver, info = _solve_two_stage(
            problem, strategy, time_limit, seed, options, quick_bound
        )
    views, bases = _prune(problem, np.unique(views), np.unique(bases))
    problem.verify(views, bases)
    objective = problem.objective(views, bases)
    status = bound_status(objective, bound, status, f"joint {strategy}")
    elapsed = time.perf_counter() - start
    log.info(
        "joint %s: %d views, %d bases, objective %.6g, bound %.6g, %s in %.2f s",
        strategy, len(views), len(bases), objective, bound, status, elapsed,
    )  # fmt: skip
    return JointSolution(
        views=views,
        bases=bases,
        objective=objective,
        lower_bound=float(bound),
        status=status,
        solver=solver,
        time_s=elapsed,
        uncoverable=np.setdiff1d(np.arange(problem.n_points), problem.coverable),
        info=info,
    )


def bound_status(objective: float, bound: float, solve_status: str, what: str) -> str:
    """The status an answer of cost ``objective`` claims with the lower ``bound``: ``OPTIMAL``
    only when it meets the bound (relative 1e-6), else ``TIME_LIMIT`` when the solve behind it
    stopped on the clock, else ``FEASIBLE``.

    Raises
    ------
    InternalError
        The bound exceeds the objective (``what`` names whose).
    """
    if bound > objective * (1 + 1e-9) + 1e-9:
        raise InternalError(f"{what}: bound {bound} exceeds its objective {objective}")
    if objective - bound <= 1e-6 * max(1.0, objective):
        return OPTIMAL
    return TIME_LIMIT if solve_status == TIME_LIMIT else FEASIBLE


def _prune(problem: JointProblem, views, bases):
    """Drop redundant views (costliest-last order: least coverage first), then unneeded bases."""
    if len(views) == 0:
        return views, bases[:0]
    matrix = problem.matrix.tocsr()
    count = np.zeros(problem.n_points, dtype=int)
    sub = matrix[views]
    np.add.at(count, sub.indices, 1)
    keep = np.ones(len(views), dtype=bool)
    for k in np.argsort(np.diff(sub.indptr), kind="stable"):
        cols = sub.indices[sub.indptr[k] : sub.indptr[k + 1]]
        if len(cols) == 0 or count[cols].min() > 1:
            keep[k] = False
            count[cols] -= 1
    views = views[keep]
    reach = problem.reach.tocsr()[views][:, bases].tocsc()
    served = np.diff(reach.tocsr().indptr)  # chosen bases serving each view
    need = np.ones(len(bases), dtype=bool)
    for k in np.argsort(np.diff(reach.indptr), kind="stable"):
        rows = reach.indices[reach.indptr[k] : reach.indptr[k + 1]]
        if len(rows) == 0 or served[rows].min() > 1:
            need[k] = False
            served[rows] -= 1
    return views, bases[need]


#: Views taken at once by :meth:`JointProblem.seen` (a fancy index copies the rows it takes).
ROW_BLOCK = 8192


def row_products(matrix, x) -> np.ndarray:
    """``matrix @ x`` as float64 ``(m,)``, for a sparse ``matrix (m, n)`` (CSR, boolean) and
    ``x (n,)``, summed per row over ``x`` gathered at the matrix's columns: no copy of the
    matrix (scipy's product copies it as floats: 320 MB for the 40 M nonzeros of the 1 M-face
    bunny's pool, at every step of the greedy completion)."""
    matrix = matrix.tocsr()
    x = np.asarray(x)
    out = np.zeros(matrix.shape[0])
    if matrix.nnz == 0:
        return out
    values = x[matrix.indices]  # one byte a nonzero for a boolean x
    if matrix.data.dtype != bool or not matrix.data.all():  # stored zeros or weights
        values = values * matrix.data
    rows = np.diff(matrix.indptr) > 0  # reduceat sums from one start to the next
    out[rows] = np.add.reduceat(values, matrix.indptr[:-1][rows], dtype=np.float64)
    return out


def greedy_completion(problem: JointProblem, views=(), bases=()) -> tuple[np.ndarray, np.ndarray]:
    """A feasible answer that keeps what is still feasible of ``(views, bases)``.

    The given bases stay, and the given views some of them serve; then, while a coverable point is
    uncovered, the served view seeing the most uncovered points is added, or, when no served view
    sees one, the base whose views see the most.

    Returns
    -------
    views, bases : sorted int arrays
    """
    matrix, reach = problem.matrix.tocsr(), problem.reach.tocsr()
    chosen = np.zeros(problem.n_bases, dtype=bool)
    bases = np.asarray(bases, dtype=int)
    chosen[bases[(bases >= 0) & (bases < problem.n_bases)]] = True
    served = row_products(reach, chosen) > 0
    views = np.asarray(views, dtype=int)
    views = np.unique(views[(views >= 0) & (views < problem.n_views)])
    views = list(views[served[views]])
    uncovered = np.zeros(problem.n_points, dtype=bool)
    uncovered[problem.coverable] = True
    if views:
        uncovered[matrix[views].indices] = False
    point_bases = by_base = None
    while uncovered.any():
        gain = np.where(served, row_products(matrix, uncovered), 0.0)
        best = int(np.argmax(gain))
        if gain[best] > 0:
            views.append(best)
            uncovered[matrix.indices[matrix.indptr[best] : matrix.indptr[best + 1]]] = False
            continue
        if point_bases is None:  # (bases, points): some view of the base sees the point
            point_bases = (reach.T.astype(np.float64) @ matrix.astype(np.float64)).tocsr()
            by_base = reach.tocsc()
        gain = point_bases @ uncovered.astype(np.float64)
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            raise InternalError("a coverable point has no view any base serves")
        chosen[best] = True
        served[by_base.indices[by_base.indptr[best] : by_base.indptr[best + 1]]] = True
    return _prune(problem, np.unique(np.asarray(views, dtype=int)), np.flatnonzero(chosen))


def _solve_two_stage(problem: JointProblem, strategy, time_limit, seed, options, quick=False):
    """The fewest views by ``strategy``, then the fewest bases serving them by ``strategy``."""
    import dataclasses

    from .. import cover

    extra = (
        {"mip_max_nodes": options.mip_max_nodes, "mip_rel_gap": options.mip_rel_gap}
        if strategy == "ilp"
        else {}
    )
    fields = {f.name for f in dataclasses.fields(cover.strategy_options(strategy))}
    if quick and "bound" in fields:
        extra["bound"] = "disjoint"
    usable = problem.usable
    matrix = problem.matrix.tocsr()[usable]
    first = cover.solve(matrix, strategy=strategy, time_limit=time_limit, seed=seed, **extra)
    views = usable[first.chosen]
    serve = problem.reach.tocsr()[views]
    used = np.flatnonzero(np.diff(serve.tocsc().indptr) > 0)
    second = cover.solve(
        serve[:, used].T.tocsr(), strategy=strategy, time_limit=time_limit, seed=seed, **extra
    )
    bases = used[second.chosen]
    # any answer needs at least the first stage's bound in views and one base
    bound = problem.view_cost * first.lower_bound + problem.base_cost * (1.0 if len(views) else 0.0)
    info = {"views": first.info, "bases": second.info, "views_bound": first.lower_bound}
    status = TIME_LIMIT if TIME_LIMIT in (first.status, second.status) else FEASIBLE
    return views, bases, bound, status, f"{first.solver}; then {second.solver}", info


#: The least node limit ``JointOptions.mip_work`` sets.
MIN_MIP_NODES = 100


def mip_node_limit(joint_options, nonzeros: int) -> int:
    """The joint MIP's node limit for a model of ``nonzeros``: ``mip_max_nodes``, or less by
    ``mip_work`` (see :class:`~optcover.config.options.JointOptions`)."""
    limit = int(joint_options.mip_max_nodes)
    work = int(joint_options.mip_work)
    if work > 0:
        limit = min(limit, max(MIN_MIP_NODES, work // max(int(nonzeros), 1)))
    return limit


def _solve_mip(problem: JointProblem, time_limit, warm, joint_options, start):
    import highspy

    usable, coverable = problem.usable, problem.coverable
    a = problem.matrix.tocsr()[usable][:, coverable].astype(np.float64)  # (u, c)
    r_all = problem.reach.tocsr()[usable]
    used = np.flatnonzero(np.diff(r_all.tocsc().indptr) > 0)  # bases serving some usable view
    r = r_all[:, used].astype(np.float64)  # (u, q)
    u, c, q = len(usable), len(coverable), len(used)
    blocks = [[a.T, None], [sparse.identity(u, format="csr"), -r]]
    lower = [np.ones(c), np.full(u, -np.inf)]
    upper = [np.full(c, np.inf), np.zeros(u)]
    point_base = (a.T @ r).tocsr()
    point_rows = point_base.nnz <= joint_options.point_base_nnz
    if point_rows:
        point_base.data[:] = 1.0
        blocks.append([None, point_base])
        lower.append(np.ones(c))
        upper.append(np.full(c, np.inf))
    m = sparse.bmat(blocks, format="csc")
    m.sort_indices()
    costs = np.r_[np.full(u, problem.view_cost), np.full(q, problem.base_cost)]
    options = {
        "mip_rel_gap": float(joint_options.mip_rel_gap),
        "mip_max_nodes": mip_node_limit(joint_options, m.nnz),
    }
    if time_limit is not None:
        left = time_limit - (time.perf_counter() - start)
        options["time_limit"] = float(max(1e-3, left))
    h = _highs.new_highs(**options)
    _highs.pass_model(
        h, costs, m.indptr, m.indices, m.data, np.concatenate(lower), np.concatenate(upper),
        integer=True, what="joint model",
    )  # fmt: skip
    # a feasible start, so HiGHS has an answer to return at its time limit: the previous answer's
    # part that is still feasible, completed greedily (from nothing on a first solve)
    start_views, start_bases = greedy_completion(problem, *(warm if warm is not None else ((), ())))
    values = np.zeros(u + q)
    values[np.searchsorted(usable, start_views)] = 1.0
    values[u + np.searchsorted(used, start_bases)] = 1.0
    solution = highspy.HighsSolution()
    solution.col_value = values
    if h.setSolution(solution) == highspy.HighsStatus.kError:
        log.info("HiGHS rejected the warm start")
    name = _highs.run(h)
    status = h.getModelStatus()
    info = h.getInfo()
    sol = h.getSolution()
    if sol.value_valid:
        values = np.asarray(sol.col_value, dtype=float)
        views = usable[np.flatnonzero(values[:u] > 0.5)]
        bases = used[np.flatnonzero(values[u:] > 0.5)]
    else:  # no incumbent of its own in time: the feasible start stands (re-checked by the caller)
        log.info("HiGHS found no joint solution in time (%s); keeping the feasible start", name)
        views, bases = np.asarray(start_views, dtype=int), np.asarray(start_bases, dtype=int)
    bound = float(info.mip_dual_bound)
    bound = bound if math.isfinite(bound) else 0.0
    details = {
        "highs_status": name,
        "highs_objective": float(info.objective_function_value),
        "highs_mip_gap": float(info.mip_gap),
        "highs_nodes": int(info.mip_node_count),
        "highs_node_limit": int(options["mip_max_nodes"]),
        "n_columns": u + q,
        "n_rows": int(m.shape[0]),
        "n_nonzeros": int(m.nnz),
        "point_base_rows": point_rows,
    }
    if status == highspy.HighsModelStatus.kTimeLimit:
        label = TIME_LIMIT
    else:
        label = OPTIMAL if status == highspy.HighsModelStatus.kOptimal else FEASIBLE
    return views, bases, bound, label, f"highs-{_highs.version()} mip", details
