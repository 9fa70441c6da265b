"""Set cover: choose candidate viewpoints that cover every coverable surface point.

The problem is a scipy sparse boolean matrix ``matrix`` of shape ``(n_candidates, n_points)``,
``matrix[j, i]`` true iff candidate ``j`` covers point ``i``. One entry point, :func:`solve`,
runs one of the registered strategies (:func:`strategies`) and returns a :class:`CoverResult`
with the cover, its cost, a proven lower bound and a status.

>>> import numpy as np
>>> from optcover.cover import solve
>>> result = solve(np.array([[1, 1, 0], [0, 1, 1], [0, 0, 1]], dtype=bool), "greedy")
>>> result.chosen.tolist(), result.status
([0, 1], 'OPTIMAL')
"""

from .greedy import GreedyOptions, GreedyRandomOptions
from .ilp import IlpOptions
from .lp import LpOptions
from .orlib import read_orlib
from .problem import FEASIBLE, OPTIMAL, STATUSES, TIME_LIMIT, CoverResult, check_cover
from .registry import solve, strategies, strategy_options

__all__ = [
    "FEASIBLE",
    "OPTIMAL",
    "STATUSES",
    "TIME_LIMIT",
    "CoverResult",
    "GreedyOptions",
    "GreedyRandomOptions",
    "IlpOptions",
    "LpOptions",
    "check_cover",
    "read_orlib",
    "solve",
    "strategies",
    "strategy_options",
]
