"""The mission of a plan, stop by stop: views ordered, an IK branch chosen for each, collision-free
arm motions timed under the robot's limits, the drive leg before each stop, all verified to the
parking tolerance.

Per stop (a base, in route order), :class:`MissionBuilder`:

1. collects each view's IK branches (:func:`optcover.mission.branches.ik_branches`; the verified
   configuration first), each free of collision from every pose of the parking tolerance (the
   centre and its 8 corners, :func:`optcover.robot.tolerance.tolerance_corners`);
2. orders the views and picks a branch each over all their branches
   (:func:`optcover.mission.order.order_stop`, edge cost the straight segment's time under the
   velocity and acceleration limits);
3. plans every motion drive pose -> view 1 -> ... -> drive pose: the straight segment when
   every configuration of it (:func:`optcover.mission.sweep.segment_samples`, at most
   ``resolution_m`` of robot motion apart) is free from all 9 base poses
   (:class:`optcover.mission.clearance.ToleranceChecker`: a conservative capsule test against
   the structure's distance field, vectorised over the segment, the exact check where it
   fails); otherwise two segments through a configuration that moves the shoulder joints or
   the wrist joints first; otherwise :class:`optcover.mission.motion.MotionPlanner` (OMPL) with the same
   validity, its path re-checked densely (so a motion is free wherever the base parks within
   the tolerance);
4. times each motion (:func:`optcover.mission.timing.time_path`);
5. times the drive leg that brings the base there: the route's floor path at ``drive_speed``,
   turning in place at ``turn_rate`` into the leg's first segment, between its segments and to the
   stop's yaw.

Only the motions the order executes are planned (:meth:`MissionBuilder._sequence`). One that
cannot be planned goes through the drive pose instead; a branch that cannot reach the drive pose
either is dropped and the stop ordered again, and a view left without branches fails with
:attr:`~optcover.plan.reasons.PairFailure.NO_MOTION`.
Failed pairs are returned (``MissionResult.failed``) for the planner to forbid, then repair or
solve again: a mission never holds a missing or unverified motion.

Work limits only (IK seeds, planner iterations): the same inputs and options give the same mission.
A stop's arm part (steps 1-4) is a pure function of the stop, built with a checker of its own, so
:meth:`MissionBuilder.build` may build the stops on an executor's workers (one task a stop,
:func:`arm_task`) and merge them in route order: the same mission.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..config.constraints import validate
from ..config.stages import MissionOptions
from ..errors import ConfigError
from ..parallel import content_key, resolve, runs_elsewhere
from ..plan.reasons import PairFailure, Reason
from ..robot.frames import pose_key
from ..robot.tolerance import tolerance_corners
from .drive import drive_leg
from .record import Mission, Motion, Stop, Trajectory

log = logging.getLogger(__name__)

__all__ = ["MOTION_TIMEOUT_S", "MissionBuilder", "MissionResult", "StopInput"]

#: Safety net of one planner attempt (CPU seconds); the work limit (``planner_iterations``)
#: stops it long before (measured: 150 iterations in about 5 CPU s on the bundled tank, where each
#: edge is checked at 9 base poses); a warning is logged if the net fires.
MOTION_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class StopInput:
    """One stop to build.

    Attributes
    ----------
    base : int
        The base's key (the joint planner's base pose index): failed pairs name it.
    xy : (2,) float, metres
    yaw : float, radians
    views : tuple of int
        Keys of the views served there (the joint planner's candidate indices).
    positions, directions : (k, 3) float
        Camera positions (m) and viewing directions of the views.
    q : (k, nq) float
        The verified configuration of each view (Pinocchio's reduced model).
    leg : (m, 2) float or None
        The route's floor path that brings the base here from the previous stop (first point the
        previous base, last this one); None for the first stop.
    targets : tuple of (k_i, 3) float arrays, or None
        The points each view claims: an IK branch that puts a robot link between the camera and
        one of them is not taken (:func:`optcover.robot.occlusion.hidden_points`); None: not
        tested.
    """

    base: int
    xy: np.ndarray
    yaw: float
    views: tuple
    positions: np.ndarray
    directions: np.ndarray
    q: np.ndarray
    leg: np.ndarray | None = None
    targets: tuple | None = None


@dataclass(frozen=True)
class MissionResult:
    """Answer of :meth:`MissionBuilder.build`.

    Attributes
    ----------
    mission : Mission
        Every stop, views in execution order (view keys as given), without the failed views.
    failed : dict
        ``(view, base) -> Reason`` of the pairs that failed (no motion).
    seconds : float
        Wall time of the build (for the record only).
    stats : dict
        ``motions``, ``straight``, ``planned``, ``checks`` (collision checks of the motions),
        ``branches`` (mean per view), ``order_exact`` (stops ordered exactly), ``order_gap_max``.
    """

    mission: Mission
    failed: dict = field(default_factory=dict)
    seconds: float = 0.0
    stats: dict = field(default_factory=dict)


class MissionBuilder:
    """Builds missions with one robot model and structure (see the module docstring).

    Parameters
    ----------
    model : optcover.robot.RobotModel
    structure : optcover.robot.Structure or callable
        :func:`optcover.robot.structure_bvh` of the structure, or a function of no argument
        giving it when a stop is first built here (the planner: on workers, none may be).
    options : MissionOptions
    seed : int
        Seed of the IK branch search and the motion planner.
    margin : float, metres
        Collision margin (as the verification's).
    verifier_resource : optcover.parallel.Resource, optional
        How a worker builds the same builder: the
        :meth:`~optcover.robot.verifier.Verifier.resource` whose robot model and structure it
        uses (they travel once, shared with the verification's tasks); :meth:`build` then builds
        the stops' arm parts on an executor's workers (:func:`arm_task`). None: here only.
    """

    def __init__(
        self,
        model,
        structure,
        options: MissionOptions,
        seed: int = 0,
        margin=0.0,
        verifier_resource=None,
    ):
        if not isinstance(options, MissionOptions):
            raise ConfigError(f"options must be MissionOptions, got {type(options).__name__}")
        validate(options, prefix="mission.")
        from .branches import BranchOptions
        from .motion import MotionOptions
        from .order import OrderOptions
        from .timing import TimingOptions

        self.model = model
        self._structure = structure
        self.options = options
        self.seed = int(seed)
        self.margin = float(margin)
        self.verifier_resource = verifier_resource
        self.motion_options = MotionOptions(
            resolution_m=options.resolution_m, max_iterations=options.planner_iterations,
            attempts=options.planner_attempts, seed=self.seed, range_rad=options.planner_range_rad,
            timeout_s=MOTION_TIMEOUT_S,
        )  # fmt: skip
        self.branch_options = BranchOptions(
            max_branches=options.max_branches, random_seeds=options.branch_seeds
        )
        self.order_options = OrderOptions(exact_max=options.order_exact_max)
        self.timing_options = _timing_options(TimingOptions, options)
        self.drive_values = model.joint_values(model.drive_pose)
        self._distance = None
        self._checkers: dict = {}  # pose_key -> ToleranceChecker (its answers kept)
        self._stops: dict = {}  # a stop's arm part, kept across re-solves (see build_stop)
        self.vmax = np.asarray(model.velocity_limits, dtype=float)
        self.amax = np.asarray(model.acceleration_limits, dtype=float)

    @property
    def structure(self):
        """The structure's :class:`~optcover.robot.Structure` (given, or built on first use)."""
        if callable(self._structure):
            self._structure = self._structure()
        return self._structure

    # ------------------------------------------------------------------ one stop

    def poses(self, xy, yaw) -> np.ndarray:
        """The 9 base poses of the tolerance (centre first; only the centre when it is off)."""
        return tolerance_corners(xy, yaw, *self.options.tolerance)

    def checker(self, xy, yaw):
        """The :class:`~optcover.mission.clearance.ToleranceChecker` of a stop: collision-free
        from every pose of :meth:`poses` (the structure's distance field is built once), kept
        per base pose."""
        key = pose_key(xy, yaw)
        if key not in self._checkers:
            self._checkers[key] = self._new_checker(xy, yaw)
        return self._checkers[key]

    def _new_checker(self, xy, yaw):
        from .clearance import ToleranceChecker
        from .distance import StructureDistance

        if self._distance is None and self.structure is not None:
            self._distance = StructureDistance(self.structure)
        return ToleranceChecker(
            self.model, self.structure, self.poses(xy, yaw), self.margin, self._distance
        )

    def validity(self, xy, yaw):
        """``valid(values (nv,)) -> bool``: collision-free from every pose of :meth:`poses`."""
        return self.checker(xy, yaw).valid

    def _branches(self, stop: StopInput, i: int, valid) -> np.ndarray:
        from ..robot.occlusion import hidden_points
        from .branches import ik_branches

        verified = self.model.joint_values(stop.q[i])
        rng = np.random.default_rng([self.seed, 104729, int(stop.base), int(stop.views[i])])
        targets = None if stop.targets is None else stop.targets[i]

        def accept(q) -> bool:
            if not valid(self.model.joint_values(q)):
                return False
            if targets is None:
                return True
            return not hidden_points(self.model, q, stop.xy, stop.yaw, targets)[0].any()

        found = ik_branches(
            self.model, stop.xy, stop.yaw, stop.positions[i], stop.directions[i],
            accept=accept, rng=rng, options=self.branch_options, seeds=(verified,),
        )  # fmt: skip
        return found

    def _cost(self, qa, qb) -> np.ndarray:
        from .order import straight_times

        return straight_times(qa, qb, self.vmax, self.amax)

    def build_stop(self, stop: StopInput, previous_yaw: float | None):
        """One stop: ``(Stop, failed {(view, base): Reason}, stats)``; views keep their keys.

        The arm part (branches, order, motions, their times) depends only on the base pose and
        the views with their verified configurations and claimed points (:func:`_arm_key`): a
        stop the planner keeps when it solves again is taken as built, only its drive leg
        computed anew."""
        key = _arm_key(stop)
        if key not in self._stops:  # its stats: the checks that built it, once
            self._stops[key] = self._build_arm(stop)
        result, failed, stats = self._stops[key]
        if previous_yaw is None or stop.leg is None:
            leg_m = drive_s = turn_s = 0.0
        else:
            speed, rate = self.model.spec.drive_speed, self.model.spec.turn_rate
            leg_m, drive_s, turn_s = drive_leg(stop.leg, previous_yaw, stop.yaw, speed, rate)
        result = dataclasses.replace(
            result, leg_m=float(leg_m), drive_s=float(drive_s), turn_s=float(turn_s)
        )
        return result, dict(failed), dict(stats)

    def _build_arm(self, stop: StopInput):
        """:meth:`build_stop` without the drive leg (zero in the ``Stop``): a pure function of
        ``stop`` and the options, its checks counted from nothing (a checker of its own, not
        the one :meth:`checker` keeps), wherever it is built."""
        from .motion import MotionPlanner, MotionResult

        checker = self._new_checker(stop.xy, stop.yaw)
        valid = checker.valid
        planner = MotionPlanner(
            self.model, self.structure, stop.xy, stop.yaw, self.motion_options, self.margin,
            valid=valid, batch=checker.all_free,
        )  # fmt: skip
        failed: dict = {}
        branches: dict = {}
        for i, view in enumerate(stop.views):
            found = self._branches(stop, i, valid)
            if len(found) == 0:
                failed[(int(view), int(stop.base))] = Reason(
                    PairFailure.TOLERANCE,
                    "no IK branch collision-free from every pose of the parking tolerance",
                )
            else:
                branches[i] = found
        cache: dict = {}
        rescuer = []  # the planner of rescue(), made once asked

        def rescue(qa, qb):
            """``qa -> qb`` planned once more with ``rescue_iterations`` (the drive pose to a
            view's last branch, before the view fails); an answer is kept both ways (over a
            failure ``motion`` may have kept for the way back)."""
            if not rescuer:
                options = dataclasses.replace(
                    self.motion_options, max_iterations=self.options.rescue_iterations
                )
                rescuer.append(MotionPlanner(
                    self.model, self.structure, stop.xy, stop.yaw, options, self.margin,
                    valid=valid, batch=checker.all_free,
                ))  # fmt: skip
            res = rescuer[0].plan(qa, qb)
            if res.ok:
                cache[(qa.tobytes(), qb.tobytes())] = res
                cache[(qb.tobytes(), qa.tobytes())] = dataclasses.replace(
                    res, path=np.array(res.path[::-1])
                )
            return res

        def motion(qa, qb, plan: bool = True):  # plan False: None where only planning could
            key = (qa.tobytes(), qb.tobytes())
            if key not in cache:
                back = cache.get((qb.tobytes(), qa.tobytes()))
                if back is not None:  # free both ways; and a failed one is not planned again
                    cache[key] = (
                        dataclasses.replace(back, path=np.array(back.path[::-1]))
                        if back.ok
                        else back
                    )
                elif straight(qa, qb):  # most motions are straight
                    cache[key] = MotionResult(True, np.stack([qa, qb]), "straight", None, 0)
                elif (via := _joint_ordered(qa, qb, straight)) is not None:
                    cache[key] = MotionResult(True, via, "via", None, 0)
                elif not plan:
                    return None
                else:
                    cache[key] = planner.plan(qa, qb)
            return cache[key]

        segments: dict = {}  # the segment's two ends, unordered -> free (free both ways)

        def straight(qa, qb) -> bool:
            key = tuple(
                sorted(
                    (np.asarray(qa, dtype=float).tobytes(), np.asarray(qb, dtype=float).tobytes())
                )
            )
            if key not in segments:
                segments[key] = bool(checker.all_free(planner.samples(qa, qb)))
            return segments[key]

        rescue_ = rescue if self.options.rescue_iterations > 0 else None
        order, sequence, configs, paths, branches, lost = self._sequence(
            stop, branches, motion, rescue_
        )
        failed.update(lost)
        motions = [Motion(a, b, path, method, self._time(path)) for a, b, path, method in paths]
        k = len(sequence)
        result = Stop(
            base=int(stop.base),
            pose=np.array([*stop.xy, stop.yaw], dtype=float),
            views=tuple(int(stop.views[i]) for i in sequence),
            q=np.array(configs, dtype=float).reshape(k, self.model.nv),
            motions=tuple(motions) if k else (),
            leg_m=0.0,
            drive_s=0.0,
            turn_s=0.0,
            arm_s=float(sum(m.trajectory.duration for m in motions)) if k else 0.0,
            capture_s=float(self.options.capture_s * k),
            settle_s=float(self.options.settle_s),
        )
        stats = {
            "motions": len(motions) if k else 0,
            "straight": sum(m.method == "straight" for m in motions) if k else 0,
            "planned": sum(m.method == "planned" for m in motions) if k else 0,
            "via": sum(m.method == "via" for m in motions) if k else 0,
            "detour": sum(m.method == "detour" for m in motions) if k else 0,
            "checks": int(planner.checks + sum(checker.counts.values())),
            "checks_exact": int(checker.counts["exact"]),
            "branches": sum(len(b) for b in branches.values()),
            "order_exact": bool(order.exact),
            "order_gap": float(order.gap),
            "order_cost_s": float(order.cost_s),
        }
        return result, failed, stats

    def _sequence(self, stop: StopInput, branches: dict, motion, rescue=None):
        """:func:`optcover.mission.walk.walk_stop` from this builder's drive pose, with its edge
        cost and order options."""
        from .walk import walk_stop

        return walk_stop(
            stop, branches, motion, self.drive_values, self._cost, self.order_options, rescue
        )

    def _time(self, path) -> Trajectory:
        from .timing import time_path

        return time_path(path, self.vmax, self.amax, self.timing_options)

    # ------------------------------------------------------------------ the mission

    def build(self, stops, executor=None) -> MissionResult:
        """The mission of ``stops`` (a sequence of :class:`StopInput` in route order).

        With an ``executor`` whose tasks run elsewhere (and a :attr:`verifier_resource`), the
        stops' arm parts not built yet are built on its workers, one task a stop, and merged in
        route order: the same mission as built here (each is a pure function of its stop)."""
        t0 = time.perf_counter()
        stops = list(stops)
        if runs_elsewhere(executor) and self.verifier_resource is not None:
            todo = {}  # arm key -> its stop, in route order
            for stop in stops:
                todo.setdefault(_arm_key(stop), stop)
            todo = {k: v for k, v in todo.items() if k not in self._stops}
            if todo:
                key = self.verifier_resource.key
                settings = (self.options, self.seed, self.margin, key)
                tasks = [(stop, settings) for stop in todo.values()]
                answers = executor.map(arm_task, tasks, {"verifier": self.verifier_resource})
                self._stops.update(zip(todo, answers))
        built, failed = [], {}
        totals = {
            "motions": 0, "straight": 0, "planned": 0, "via": 0, "detour": 0, "checks": 0,
            "checks_exact": 0, "branches": 0,
        }  # fmt: skip
        exact, gap, views = 0, 0.0, 0
        previous = None
        for stop in stops:
            s, f, st = self.build_stop(stop, previous)
            previous = float(stop.yaw)
            built.append(s)
            failed.update(f)
            for key in totals:
                totals[key] += st[key]
            exact += int(st["order_exact"])
            gap = max(gap, st["order_gap"])
            views += len(stop.views)
        mission = Mission(
            joint_names=tuple(self.model.joint_names),
            drive_pose=np.array(self.drive_values, dtype=float),
            resolution_m=float(self.options.resolution_m),
            tolerance=self.options.tolerance,
            stops=tuple(built),
        )
        stats = {
            **totals,
            "branches": totals["branches"] / max(views, 1),
            "order_exact": exact,
            "order_gap_max": gap,
            "failed": len(failed),
        }
        return MissionResult(mission, failed, time.perf_counter() - t0, stats)


def _arm_key(stop: StopInput) -> tuple:
    """What a stop's arm part depends on (:meth:`MissionBuilder.build_stop`)."""
    targets = None
    if stop.targets is not None:
        targets = tuple(np.asarray(t, dtype=float).tobytes() for t in stop.targets)
    return (
        int(stop.base), float(stop.xy[0]), float(stop.xy[1]), float(stop.yaw),
        tuple(int(v) for v in stop.views), np.asarray(stop.q, dtype=float).tobytes(),
        np.asarray(stop.positions, dtype=float).tobytes(),
        np.asarray(stop.directions, dtype=float).tobytes(), targets,
    )  # fmt: skip


def arm_task(task, verifier):
    """A worker's task ``(stop, settings)``: the arm part of the stop
    (:meth:`MissionBuilder.build_stop`'s), by a builder made once per worker from its verifier's
    robot model and structure and the settings ``(options, seed, margin, the verifier's
    resource key)``."""
    stop, settings = task
    options, seed, margin, _ = settings
    key = content_key("mission-builder", repr(settings))
    builder = resolve(
        key, lambda _: MissionBuilder(verifier.model, verifier.structure, options, seed, margin),
        None,
    )  # fmt: skip
    return builder._build_arm(stop)


def _joint_ordered(qa, qb, straight):
    """A two-segment path ``qa -> via -> qb`` whose ``via`` moves the first ``k`` joints
    (shoulder first) or the last ``k`` joints (wrist first) alone, tried in a fixed order
    (cheap, and often free where the straight segment is not: fold, turn, unfold); None if no
    such path is free. ``straight(qa, qb) -> bool`` is the dense segment check."""
    n = len(qa)
    for k in range(1, n):
        for via in (np.concatenate([qb[:k], qa[k:]]), np.concatenate([qa[: n - k], qb[n - k :]])):
            if straight(qa, via) and straight(via, qb):
                return np.stack([qa, via, qb])
    return None


def _timing_options(cls, options: MissionOptions):
    """The timing options the mission's fields set (those the timing module has)."""
    names = {f.name for f in dataclasses.fields(cls)}
    given = {"dt": options.time_step_s}
    return cls(**{k: v for k, v in given.items() if k in names})
