"""Joint choice of bases and views: the model, its solvers and the lazy verification loop."""

from .lazy import LazyVerification
from .problem import OBJECTIVES, JointProblem, JointSolution, costs_for, solve_joint
from .verified import VerifiedPlan

__all__ = [
    "OBJECTIVES",
    "JointProblem",
    "JointSolution",
    "LazyVerification",
    "VerifiedPlan",
    "costs_for",
    "solve_joint",
]
