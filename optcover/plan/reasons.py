"""Why something fails: one vocabulary for the whole package.

Two enums, each member's value the words ``plan.json`` writes:

- :class:`PairFailure`: why the robot does not serve a camera pose from a base pose (IK,
  collision, no collision-free arm motion to or from it, or no base within reach at all).
- :class:`Uncoverable`: why an inspection point is left unseen (the filter that removed the last
  camera position of its view cone, or what the robot checks did to the views that saw it).

A :class:`Reason` is a member with optional details (numbers, the links in contact). Counting and
grouping use the member, never the text: ``str(reason)`` is only for people and ``plan.json``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class PairFailure(enum.Enum):
    """Why the robot does not serve a camera pose from a base pose."""

    NO_IK = "no IK solution"
    JOINT_LIMITS = "no IK solution within the joint limits"
    COLLISION = "every IK solution found collides with the structure"
    SELF_COLLISION = "every IK solution found collides with the robot itself or the floor"
    NO_BASE = "no base position reaches it"
    NO_MOTION = "no collision-free arm motion found"
    DRIVE_POSE = "the arm's drive pose collides where the base parks"
    TOLERANCE = "IK or collision fails when the base parks off its goal within the tolerance"
    SELF_OCCLUSION = "the robot's own links hide the view's points from its camera"

    @property
    def relative(self) -> bool:
        """Whether the failure depends only on the camera pose relative to the base (IK, the
        robot's own links, the floor), not on where the structure is."""
        return self in (PairFailure.NO_IK, PairFailure.JOINT_LIMITS, PairFailure.SELF_COLLISION)


class Uncoverable(enum.Enum):
    """Why an inspection point is left unseen.

    The first three are the filters a sampled camera position meets, in that order
    (:data:`SAMPLE_STAGES`); a point keeps the furthest filter any of its samples got past.
    """

    HEIGHT = "no camera position in its view cone lies in the allowed height band"
    REACH = "no camera position in its view cone is within arm reach of free floor"
    INSIDE = (
        "every camera position sampled in its view cone is inside or too close to the structure"
    )
    OCCLUDED = "occluded from every camera position sampled in its view cone"
    ROBOT = "the robot reaches no camera position sampled in its view cone without collision"
    SET_ASIDE = (
        "every camera position that sees it failed the robot's checks or was set aside, "
        "unchecked, as alike to one that failed"
    )
    ALL_UNREACHABLE = "every camera position that sees it was unreachable"
    ALL_FAILED = "every camera position that sees it failed robot checks"
    REPAIR_STOPPED = "the repair loop stopped before covering it again"
    LAZY_STOPPED = "the lazy verification stopped before covering it again"
    NOT_COVERED = "not covered"


#: Filters in the order a sample meets them (the sampling stages of :class:`Uncoverable`).
SAMPLE_STAGES = (Uncoverable.HEIGHT, Uncoverable.REACH, Uncoverable.INSIDE)


@dataclass(frozen=True)
class Reason:
    """A failure with its details.

    Attributes
    ----------
    kind : PairFailure or Uncoverable
    detail : str
        Numbers or names for people ("best 3.2 mm, 4.0 deg off"); never parsed.
    links : tuple of (str, str)
        For a collision: the pairs in contact, each ``(robot link, other)`` with ``other`` the
        string ``"structure"``, ``"floor"`` or another robot link (each link pair once, sorted
        names); for a self-occlusion ``(robot link, "view")``; () otherwise.
    residual : tuple of (float, float) or None
        For an IK failure: the best answer's (position error m, angle error deg).
    """

    kind: PairFailure | Uncoverable
    detail: str = ""
    links: tuple[tuple[str, str], ...] = ()
    residual: tuple[float, float] | None = None

    @property
    def pair_labels(self) -> tuple[str, ...]:
        """One label per contact pair, what plan.json counts: ``"head_2_link against the
        structure"``, ``"arm_1_link against torso_fixed_column_link"``."""
        return tuple(pair_label(a, b) for a, b in self.links)

    def __str__(self) -> str:
        return f"{self.kind.value} ({self.detail})" if self.detail else self.kind.value


def pair_label(link: str, other: str) -> str:
    """``"LINK against the structure"`` / ``"the floor"`` / ``"OTHER_LINK"``."""
    what = {"structure": "the structure", "floor": "the floor", "view": "the camera's view"}.get(
        other, other
    )
    return f"{link} against {what}"


def contact_pairs(contacts) -> tuple[tuple[str, str], ...]:
    """Collision contacts ``(link, what)`` (a :class:`optcover.robot.CollisionReport`'s) as
    pairs for :attr:`Reason.links`: ``"inside structure"`` counts as ``"structure"``, a
    self-collision pair once with sorted names; sorted."""
    out = set()
    for link, what in contacts:
        if what in ("structure", "inside structure"):
            out.add((link, "structure"))
        elif what == "floor":
            out.add((link, "floor"))
        else:
            out.add(tuple(sorted((link, what))))
    return tuple(sorted(out))


def contact_words(contacts, most: int = 3) -> str:
    """Collision contacts ``(link, what)`` in words for :attr:`Reason.detail`: the first
    ``most`` of ``"link with what"`` (a self-collision pair once, its names sorted), sorted."""
    words = set()
    for link, what in contacts:
        if what not in ("structure", "inside structure", "floor"):
            link, what = sorted((link, what))
        words.add(f"{link} with {what}")
    return ", ".join(sorted(words)[:most])


def text(reason) -> str:
    """The words of a failure kind or :class:`Reason` (what ``plan.json`` writes)."""
    return reason.value if isinstance(reason, enum.Enum) else str(reason)


def counts(kinds) -> dict:
    """``{kind.value: count}`` over failure kinds (members or Reasons), most frequent first."""
    from collections import Counter

    tally = Counter(k.kind if isinstance(k, Reason) else k for k in kinds)
    return {kind.value: n for kind, n in tally.most_common()}
