"""What the lazy verification settles on (:class:`~optcover.joint.lazy.LazyVerification`): the
answer, every view with the base that verifiably serves it, and what the loop spent on it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .problem import JointProblem, JointSolution

__all__ = ["VerifiedPlan", "failure_kind", "failure_kinds"]


@dataclass(frozen=True)
class VerifiedPlan:
    """What the lazy verification settled on.

    Attributes
    ----------
    solution : JointSolution
        The last solve.
    problem : JointProblem
        The model of the last solve (its reach matrix without the forbidden pairs).
    assignment : dict
        ``view -> base``: every view in the answer with the base that serves it (verified).
    checks : dict
        ``view -> check`` of the assigned pair (what ``check`` returned).
    rounds : int
        Solves run.
    n_forbidden : int
        Pairs forbidden after failing.
    n_set_aside : int
        Pairs never checked but forbidden too, as alike to one that failed (``alike``).
    set_aside : frozenset
        Those pairs, ``(view, base)``.
    n_checks : int
        Pairs checked (each at most once).
    failures : dict
        ``kind -> count`` over the failed checks (the kinds of the checks' ``failure``: an
        :class:`optcover.reasons.PairFailure`, or whatever kind a ``check`` gave; None if it gave
        none).
    stopped : bool
        ``max_rounds`` was reached; views without a verified base were left out.
    failure_pairs : dict
        ``label -> count`` over the failed checks' collision pairs (``Reason.pair_labels``:
        "head_2_link against the structure"), most frequent first; a check that collided on
        several pairs counts once for each.
    """

    solution: JointSolution
    problem: JointProblem
    assignment: dict
    checks: dict
    rounds: int
    n_forbidden: int
    n_checks: int
    n_set_aside: int = 0
    set_aside: frozenset = frozenset()
    failures: dict = field(default_factory=dict)
    stopped: bool = False
    failure_pairs: dict = field(default_factory=dict)

    @property
    def views(self) -> np.ndarray:
        return np.array(sorted(self.assignment), dtype=int)

    @property
    def bases(self) -> np.ndarray:
        return np.array(sorted(set(self.assignment.values())), dtype=int)


def failure_kind(result):
    """The failure kind of a check's answer: its ``failure``'s kind when that is a
    :class:`~optcover.reasons.Reason`, else the ``failure`` itself (None when it gave none)."""
    from ..plan.reasons import Reason

    failure = getattr(result, "failure", None)
    return failure.kind if isinstance(failure, Reason) else failure


def failure_kinds(results, pairs) -> str:
    """``"3 NO_IK, 1 COLLISION"``: the failure kinds of checked ``pairs``."""
    from collections import Counter

    counts = Counter(failure_kind(results[p]) for p in pairs if p in results)
    return ", ".join(f"{n} {getattr(k, 'name', k)}" for k, n in counts.most_common()) or "none"
