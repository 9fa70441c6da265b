"""What a minimal robot TOML leaves out, derived from the URDF: locked joints, radius, body height,
and a drive pose when home does not serve.

A minimal TOML names the URDF, ``base_link``, ``camera_frame``, ``optical_axis`` and
``arm_joints``; with ``locked_joints = "auto"`` every other movable joint is locked at a value
chosen here, and ``radius`` and ``body_height``, when left out, come from the collision geometry
at the locked configuration (:func:`optcover.robot.body.body_geometry`).

Choosing the locked values (:func:`auto_locks`), deterministically:

1. every locked joint starts at its *preferred* value: 0 clipped into its limits (an angle of 0
   for continuous joints);
2. the locked joints fall into *groups*, each the subtree of a locked joint whose parent joint is
   not locked (the head, the other arm, each wheel); a group is scored at the arm's home pose by
   ``(contacts, excess, moved)``: the collision contacts of its links (with anything: the base,
   the arm, the floor), how far (mm) its links reach past the target radius (the TOML's
   ``radius``, else the reach of the links fixed to the base), and how far its joints are from
   their preferred values;
3. a group already at (0, 0, ...) keeps its preferred values; else coordinate descent (each joint
   over 9 values across its limits, three sweeps root to leaf) and then ``_SAMPLES`` random
   configurations of the group (seed 0) look for a lower score; the best found is kept.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from ..errors import RobotError
from .body import body_geometry, link_extents
from .spec import RobotSpec, read_robot_spec

logger = logging.getLogger(__name__)

__all__ = ["auto_locks", "complete_spec", "derived_drive_pose", "derived_notes", "robot_spec"]

_SAMPLES = 150
_FOLD_SAMPLES = 1000
_FOLD_CHECKED = 100
_SWEEPS = 3
_GRID = 9


def complete_spec(spec: RobotSpec) -> RobotSpec:
    """``spec`` with its automatic locks chosen and its radius and body height derived.

    Keys the TOML gave are kept as given (``optcover robot check`` compares them with the
    geometry); those derived are listed in ``spec.derived``.

    Raises
    ------
    RobotError
        The robot cannot be loaded (see :meth:`RobotModel.from_spec`), or its home pose collides
        at the chosen locks.
    """
    from .model import RobotModel

    derived = list(spec.derived)
    if spec.auto_lock and not spec.locked_joints:
        locks = auto_locks(spec)
        spec = dataclasses.replace(spec, locked_joints=locks)
        derived.append(("locked_joints", locks))
    if spec.radius is None or spec.body_height is None:
        body = body_geometry(RobotModel.from_spec(spec, check_home=False))  # poses: checked on use
        changes = {}
        if spec.radius is None:
            changes["radius"] = derived_radius(body.radius)
        if spec.body_height is None:
            changes["body_height"] = derived_body_height(body.body_height)
        spec = dataclasses.replace(spec, **changes)
        derived = [*[(k, changes[k]) for k in ("radius", "body_height") if k in changes], *derived]
    if spec.drive_pose is None:
        drive = derived_drive_pose(spec)
        if drive is not None:
            spec = dataclasses.replace(spec, drive_pose=drive)
            derived.append(("drive_pose", drive))
    return dataclasses.replace(spec, derived=tuple(derived))


def derived_notes(spec: RobotSpec) -> list[str]:
    """One line per value ``spec`` derived (what ``optcover plan`` prints and ``optcover robot
    check`` notes)."""
    out = []
    for key, value in spec.derived:
        if key == "locked_joints":
            out.append("locked_joints = auto chose: " + ", ".join(f"{n} = {v:g}" for n, v in value))
        elif key == "drive_pose":
            values = ", ".join(f"{v:g}" for v in value)
            out.append(
                f"drive_pose = [{values}] (derived: the TOML leaves it out and home does not fold "
                "the arm inside the radius)"
            )
        else:
            out.append(f"{key} = {value:g} (derived from the collision geometry: the TOML leaves "
                       "it out)")  # fmt: skip
    return out


def _fold_score(robot, q, home) -> tuple[int, int, float]:
    """``(contacts, excess, moved)`` of arm configuration ``q`` as a drive pose: its collision
    contacts (itself, the floor), how far (mm) its links reach past ``spec.radius``, and how far
    its joint values are from home's."""
    from .collision import in_collision

    contacts = len(in_collision(robot, q, [0.0, 0.0], 0.0).contacts)
    out = robot.outside_footprint(q)
    excess = out[0][1] - robot.spec.radius if out else 0.0
    moved = float(np.abs(robot.joint_values(q) - robot.joint_values(home)).sum())
    return (contacts, max(0, math.ceil(1000 * excess - 1e-6)), round(moved, 9))


def derived_drive_pose(spec: RobotSpec) -> tuple[float, ...] | None:
    """A drive pose for a TOML that gives none and whose home does not serve (home collides, or
    reaches outside ``radius``); None when home serves (the drive pose is then home).

    Deterministic search over the arm joints: home and the ``_FOLD_CHECKED`` most folded of
    ``_FOLD_SAMPLES`` configurations drawn within the limits (seed 0), the best by ``(contacts,
    mm outside the radius, distance from home)``, then coordinate descent (each joint over 9 values across its limits, three sweeps)
    and, while the best still collides or reaches out, a pattern search (each joint by
    +-0.2 rad, the step halved when nothing improves, down to 0.0125 rad).

    Raises
    ------
    RobotError
        No configuration found free of collision and inside the radius: the TOML must give
        ``drive_pose``.
    """
    from .model import RobotModel

    robot = RobotModel.from_spec(spec, check_home=False)
    home = np.array(robot.home)
    best_q, best = home, _fold_score(robot, home, home)
    if best[:2] == (0, 0):
        return None
    rng = np.random.default_rng(0)
    drawn = [robot.random_configuration(rng) for _ in range(_FOLD_SAMPLES)]
    # the reach outside the radius first (forward kinematics only), the collision check of the
    # most folded ones
    outside = [robot.outside_footprint(q) for q in drawn]
    ranked = sorted(range(len(drawn)), key=lambda i: (outside[i][0][1] if outside[i] else 0.0, i))
    for i in ranked[:_FOLD_CHECKED]:
        score = _fold_score(robot, drawn[i], home)
        if score < best:
            best_q, best = drawn[i], score
    lo, hi = robot.lower, robot.upper
    for _ in range(_SWEEPS):
        improved = False
        for iq in np.flatnonzero(robot.bounded):
            for v in np.linspace(max(lo[iq], -math.pi), min(hi[iq], math.pi), _GRID):
                q = np.array(best_q)
                q[iq] = v
                score = _fold_score(robot, q, home)
                if score < best:
                    best_q, best, improved = q, score, True
        if not improved:
            break
    step = 0.2  # then a pattern search, each joint by +-step, the step halving to 0.0125 rad
    while step > 0.01 and best[:2] != (0, 0):
        improved = False
        for iq in np.flatnonzero(robot.bounded):
            for v in (best_q[iq] - step, best_q[iq] + step):
                q = np.array(best_q)
                q[iq] = np.clip(v, lo[iq], hi[iq])
                score = _fold_score(robot, q, home)
                if score < best:
                    best_q, best, improved = q, score, True
        if not improved:
            step /= 2
    if best[:2] != (0, 0):
        raise RobotError(
            f"{spec.source or spec.urdf}: home does not serve as the drive pose (it collides or "
            f"reaches outside radius {spec.radius:g} m) and no arm configuration found is free "
            f"of collision and inside it (best: {best[0]} contacts, {best[1]} mm outside); give "
            "drive_pose = [...], one value per arm joint, folding the arm over the base"
        )
    lo_v, hi_v = robot.joint_values(robot.lower), robot.joint_values(robot.upper)
    values = tuple(
        float(np.clip(round(float(v), 6), a, b))
        for v, a, b in zip(robot.joint_values(best_q), lo_v, hi_v, strict=True)
    )
    logger.info("drive_pose derived (home does not fold inside the radius): %s", values)
    return values


def derived_radius(extent: float) -> float:
    """The radius a minimal TOML gets: the body's horizontal extent rounded up to the next
    0.1 m (0 to 10 cm of clearance for the base's position error). The shipped robots' TOML
    radii are these values (mm_ur5e 0.548 -> 0.6, TIAGo 0.280 -> 0.3, PR2 0.478 -> 0.5); the
    bundled robot's plan of the bundled tank at the bare 0.548 m was worse (49 views and 430 s
    against 46 views and 420 s)."""
    return round(math.ceil(round(extent, 6) / 0.1) * 0.1, 6)


def derived_body_height(top: float) -> float:
    """The body height a minimal TOML gets: the body's top rounded up to the next 0.01 m."""
    return round(math.ceil(round(top, 6) / 0.01) * 0.01, 6)


def _free_spec(spec: RobotSpec) -> tuple[RobotSpec, list[str]]:
    """A spec with every movable joint free (the arm joints first), and the joints to lock."""
    from .urdf import build_model

    full = build_model(spec.urdf)
    names = list(full.names[1:])
    to_lock = [n for n in names if n not in spec.arm_joints and n not in spec.locked]
    free = dataclasses.replace(
        spec,
        arm_joints=tuple(names),
        locked_joints=(),
        home=None,
        auto_lock=False,
        radius=spec.radius or 1.0,
        body_height=spec.body_height or 0.0,
    )
    return free, to_lock


class _Search:
    """The free robot, its joints' coordinates, and the score of a group of locked joints."""

    def __init__(self, spec: RobotSpec, free_spec: RobotSpec, to_lock: list[str]):
        from .model import RobotModel

        self.robot = RobotModel.from_spec(free_spec, check_home=False)
        model = self.robot.model
        self.joint_id = {n: int(model.getJointId(n)) for n in self.robot.joint_names}
        self.to_lock = to_lock
        locked = set(to_lock) | set(spec.locked)
        self.q = self._start(spec, locked)
        # links behind each joint (in the free model every movable joint is a joint of q)
        self.links_behind: dict[str, set[str]] = {n: set() for n in self.robot.joint_names}
        for s in self.robot.shapes:
            j = s.joint
            while j > 0:
                self.links_behind[model.names[j]].add(s.link)
                j = int(model.parents[j])
        self.groups = self._groups(locked)
        # groups riding the arm (a hand on the flange) move with it: only collisions count
        arm_links = set().union(
            *(self.links_behind[n] for n in spec.arm_joints if not self._prismatic(n))
        )
        self.on_arm = [bool(self.group_links(g) & arm_links) for g in self.groups]
        if spec.radius is not None:
            self.target = float(spec.radius)
        else:  # the base: links fixed to it, and wheels, casters, suspensions (no revolute root)
            base = {s.link for s in self.robot.shapes if s.joint == 0}
            for g, arm in zip(self.groups, self.on_arm, strict=True):
                if not arm and (self.limits(g[0]) is None or self._prismatic(g[0])):
                    base |= self.group_links(g)
            ext = link_extents(self.robot, self.q, base)
            self.target = max((r for r, _ in ext.values()), default=0.0)

    def group_links(self, group: list[str]) -> set[str]:
        return set().union(*(self.links_behind[n] for n in group))

    def _prismatic(self, name: str) -> bool:
        iq = self.robot.model.joints[self.joint_id[name]].idx_q
        return bool(self.robot.prismatic[iq])

    def _start(self, spec: RobotSpec, locked: set[str]) -> np.ndarray:
        robot = self.robot
        model = robot.model
        q = np.array(robot.home, dtype=float)
        values = dict(spec.locked_joints)
        if spec.home is not None:
            values.update(zip(spec.arm_joints, spec.home, strict=True))
        for name in robot.joint_names:
            if name in locked and name not in values:
                values[name] = self.preferred(name)
        for name, v in values.items():
            self.set(q, name, v)
        del model
        return q

    def _groups(self, locked: set[str]) -> list[list[str]]:
        model = self.robot.model
        groups: dict[str, list[str]] = {}
        for name in self.robot.joint_names:  # tree order: parents first
            if name not in self.to_lock:
                continue
            j = self.joint_id[name]
            root = name
            p = int(model.parents[j])
            while p > 0 and model.names[p] in locked:
                if model.names[p] in self.to_lock:
                    root = model.names[p]
                p = int(model.parents[p])
            groups.setdefault(root, []).append(name)
        return list(groups.values())

    def limits(self, name: str) -> tuple[float, float] | None:
        j = self.joint_id[name]
        joint = self.robot.model.joints[j]
        if joint.nq == 2:
            return None
        return float(self.robot.lower[joint.idx_q]), float(self.robot.upper[joint.idx_q])

    def preferred(self, name: str) -> float:
        lim = self.limits(name)
        return 0.0 if lim is None else float(np.clip(0.0, *lim))

    def set(self, q: np.ndarray, name: str, value: float) -> None:
        joint = self.robot.model.joints[self.joint_id[name]]
        if joint.nq == 2:
            q[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
        else:
            q[joint.idx_q] = value

    def get(self, q: np.ndarray, name: str) -> float:
        joint = self.robot.model.joints[self.joint_id[name]]
        iq = joint.idx_q
        return math.atan2(q[iq + 1], q[iq]) if joint.nq == 2 else float(q[iq])

    def candidates(self, name: str) -> list[float]:
        lim = self.limits(name)
        if lim is None:
            return [2 * math.pi * k / _GRID - math.pi for k in range(_GRID)]
        return [float(v) for v in np.linspace(lim[0], lim[1], _GRID)]

    def score(self, q: np.ndarray, group: list[str], on_arm: bool) -> tuple[int, int, float]:
        from .collision import in_collision

        links = self.group_links(group)
        if not links:
            return (0, 0, 0.0)
        report = in_collision(self.robot, q, [0.0, 0.0], 0.0, links=links)
        # contacts inside the group (fingers touching the palm) are its own construction
        contacts = sum(1 for a, b in report.contacts if a in links and b not in links)
        excess = 0.0
        if not on_arm:
            ext = link_extents(self.robot, q, links)
            excess = max((r for r, _ in ext.values()), default=0.0) - self.target
        moved = sum(abs(self.get(q, n) - self.preferred(n)) for n in group)
        return (contacts, max(0, math.ceil(1000 * excess - 1e-6)), round(moved, 9))

    def solve(self, group: list[str], on_arm: bool, rng: np.random.Generator) -> None:
        best = self.score(self.q, group, on_arm)
        if best[:2] == (0, 0):
            return
        for _ in range(_SWEEPS):
            improved = False
            for name in group:
                for v in self.candidates(name):
                    q = np.array(self.q)
                    self.set(q, name, v)
                    s = self.score(q, group, on_arm)
                    if s < best:
                        best, self.q, improved = s, q, True
            if not improved or best[:2] == (0, 0):
                break
        for _ in range(_SAMPLES if best[:2] != (0, 0) and len(group) > 2 else 0):
            q = np.array(self.q)
            for name in group:
                lim = self.limits(name)
                self.set(q, name, rng.uniform(*(lim or (-math.pi, math.pi))))
            s = self.score(q, group, on_arm)
            if s[:2] < best[:2]:
                best, self.q = s, q
        if best[:2] != (0, 0):
            logger.info(
                "locked joints %s: no values found free of collision and inside radius %.3f m "
                "(best: %d contacts, %d mm outside)",
                ", ".join(group), self.target, best[0], best[1],
            )  # fmt: skip


def auto_locks(spec: RobotSpec) -> tuple[tuple[str, float], ...]:
    """Values for every movable joint that is neither an arm joint nor locked by the TOML.

    See the module docstring for how they are chosen. Deterministic: the same URDF and TOML
    give the same values.

    Returns
    -------
    tuple of (str, float)
        ``(joint, value)`` for the TOML's locked joints and the chosen ones, in the URDF's tree
        order (radians or metres; continuous joints as angles), rounded to 1e-6.
    """
    free_spec, to_lock = _free_spec(spec)
    if not to_lock:
        return tuple(spec.locked_joints)
    search = _Search(spec, free_spec, to_lock)
    rng = np.random.default_rng(0)
    for group, on_arm in zip(search.groups, search.on_arm, strict=True):
        search.solve(group, on_arm, rng)
    out = []
    given = spec.locked
    for name in search.robot.joint_names:
        if name in given:
            out.append((name, float(given[name])))
        elif name in to_lock:
            out.append((name, round(search.get(search.q, name), 6)))
    chosen = ", ".join(f"{n} = {v:g}" for n, v in out if n in to_lock)
    logger.info("locked_joints = auto: %s", chosen)
    if not out:
        raise RobotError(f"{spec.source}: no joint to lock")  # pragma: no cover - guarded above
    return tuple(out)


def spec_toml(spec: RobotSpec) -> str:
    """The full TOML of a (completed) spec, commented: what ``optcover robot check --write-toml``
    writes for the user to keep (derived values marked as such)."""
    import json

    derived = dict(spec.derived)

    def q(v) -> str:
        return json.dumps(str(v))

    lines = [
        "# optcover robot config, written by `optcover robot check --write-toml` from "
        f"{spec.source.name if spec.source else 'a spec'}",
        f"urdf = {q(spec.urdf)}",
        f"base_link = {q(spec.base_link)}",
        f"camera_frame = {q(spec.camera_frame)}",
        f"optical_axis = {q(spec.optical_axis)}",
        "arm_joints = [" + ", ".join(q(n) for n in spec.arm_joints) + "]",
    ]
    if spec.home is not None:
        lines.append("home = [" + ", ".join(repr(float(v)) for v in spec.home) + "]")
    if spec.drive_pose is not None:
        note = " derived: home does not fold inside the radius" if "drive_pose" in derived else ""
        lines.append(f"# the arm's pose while the base drives (rad or m, per arm joint);{note}")
        lines.append("drive_pose = [" + ", ".join(repr(float(v)) for v in spec.drive_pose) + "]")
    for key, what in (
        ("radius", "a disc about the base centre containing the body (m)"),
        ("body_height", "the body's top (m): structure below it blocks the base"),
    ):
        note = " derived from the collision geometry" if key in derived else ""
        lines.append(f"# {what};{note}")
        lines.append(f"{key} = {float(getattr(spec, key))!r}")
    if spec.srdf is not None:
        lines.append(f"srdf = {q(spec.srdf)}")
    if spec.ignore_collision_pairs:
        pairs = ", ".join(f"[{q(a)}, {q(b)}]" for a, b in spec.ignore_collision_pairs)
        lines.append(f"ignore_collision_pairs = [{pairs}]")
    if spec.shoulder_frame is not None:
        lines.append(f"shoulder_frame = {q(spec.shoulder_frame)}")
    if spec.arm_reach is not None:
        lines.append(f"arm_reach = {spec.arm_reach:.6g}")
    if spec.locked_joints:
        note = ' chosen by locked_joints = "auto"' if "locked_joints" in derived else ""
        lines.append("")
        lines.append(
            f"# every movable joint that is not an arm joint, held still (rad or m);{note}"
        )
        lines.append("[locked_joints]")
        lines += [f"{n} = {float(v)!r}" for n, v in spec.locked_joints]
    if spec.reach:
        lines.append("")
        lines.append("[reach]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in spec.reach]
    return "\n".join(lines) + "\n"


def load_robot_spec(path=None) -> RobotSpec:
    """Read a robot's TOML config (:func:`~optcover.robot.spec.read_robot_spec`: checked against
    its URDF) and derive what it leaves out from the robot's geometry (:func:`complete_spec`).

    Parameters
    ----------
    path : str or Path or None
        The TOML (None: the bundled robot).
    """
    spec = read_robot_spec(path)
    given = spec.radius is not None and spec.body_height is not None and not spec.auto_lock
    if given and spec.drive_pose is not None:
        return spec
    return complete_spec(spec)


def robot_spec(robot):
    """The robot config named by planner options (``RobotParams``), checked against them.

    Raises
    ------
    ConfigError
        The options name a URDF, camera frame or optical axis other than the config's.
    """
    from pathlib import Path

    from ..errors import ConfigError

    spec = load_robot_spec(robot.spec)
    for name, given, model in (
        ("urdf", robot.urdf and str(Path(robot.urdf).resolve()), str(spec.urdf)),
        ("camera_frame", robot.camera_frame, spec.camera_frame),
        ("optical_axis", robot.optical_axis, spec.optical_axis),
    ):
        if given and given != model:
            raise ConfigError(
                f"robot {name} {given!r} differs from the robot config's {model!r}: choose the robot "
                "with --robot TOML (robot.spec), which names its URDF, camera frame and optical axis"
            )
    return spec
