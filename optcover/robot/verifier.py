"""Verification of viewpoints by the robot model: inverse kinematics and collision checks.

For a viewpoint served from a base, Pinocchio's damped least squares looks for arm joints that put
the camera frame at the viewpoint looking along its direction, within joint limits, accepting only
configurations in which python-fcl finds the robot clear of the structure (and of itself and the floor).
A viewpoint is verified when the forward kinematics of the answer is within 1 mm and 1 degree of the
pose and the configuration is collision-free. Pinocchio and fcl are imported only here (through
:mod:`optcover.robot`).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from ..config.stages import IKOptions, VerifyOptions
from ..parallel import Resource, blocks, runs_elsewhere
from ..plan.reasons import PairFailure, Reason, contact_pairs, contact_words
from .corners import CornerIK
from .frames import pose_key
from .occlusion import sight_failure
from .tolerance import tolerance_corners
from .verifier_tasks import bodies_from, bodies_payload, check_block, collision_body_of
from .viewpoint_check import ViewpointCheck

log = logging.getLogger(__name__)


class Verifier:
    """Checks viewpoints from bases with one loaded robot model and structure BVH (built once).

    Parameters
    ----------
    spec : optcover.robot.RobotSpec or None
        The robot (None: the bundled one).
    mesh : trimesh.Trimesh
        The structure.
    options : VerifyOptions
        Collision margin and screening restarts (``PlannerOptions.verification``).
    ik_options : IKOptions or None
        The IK of a full check (``PlannerOptions.ik``; None: 8 restarts, the rest default).
    tolerance : (float, float)
        The parking tolerance ``(xy_m, yaw_deg)``: a pair passes only if IK (seeded with the
        centre's answer) and collision also hold from the base pose moved to each of the 8
        corners of the tolerance (:func:`tolerance_corners`); IK at the centre accepts only an
        answer whose branch holds at every corner (else it tries its next seed). (0, 0): the
        centre only
        (:func:`~optcover.robot.tolerance.parking_tolerance` of the planner's options).
    seed : int
        Seed of the IK restarts (each check derives its own stream from it).
    drive : bool
        A pair passes only if the arm's drive pose (``RobotModel.drive_pose``: the mission's
        motions start and end there) is collision-free from every pose of the tolerance at its
        base, else it fails with :attr:`~optcover.plan.reasons.PairFailure.DRIVE_POSE` before
        IK (full checks only; once per base pose): the mission's requirement, tested where it
        is cheap.
    closed_bodies : tuple of trimesh.Trimesh, optional
        The structure's closed bodies when already known (the planner passes
        :attr:`optcover.structure.surface.Surface.closed_bodies`, which the load found: the same
        search again cost 17 s on the 4 M-face bunny, in this process and on each worker);
        None: found from ``mesh`` when the structure is built
        (:func:`~optcover.robot.collision.structure_bvh`).
    """

    def __init__(
        self,
        spec,
        mesh,
        options: VerifyOptions | None = None,
        seed: int = 0,
        ik_options: IKOptions | None = None,
        tolerance: tuple = (0.0, 0.0),
        drive: bool = False,
        closed_bodies: tuple | None = None,
    ):
        from .. import robot

        self.robot = robot
        self.options = options or VerifyOptions()
        self.model = robot.RobotModel.from_spec(spec)
        self._structure = None  # the fcl BVH, built on the first check made here
        self.ik_options = IKOptions(restarts=8) if ik_options is None else ik_options
        # screening new candidates, and corners seeded from a nearby answer: fewer restarts
        self.quick_options = replace(self.ik_options, restarts=self.options.screening_restarts)
        self.tolerance = (float(tolerance[0]), float(tolerance[1]))
        self.seed = int(seed)
        self.corners = CornerIK(
            robot, self.model, self.options.collision_margin, self.seed, self.ik_options,
            replace(self.ik_options, restarts=self.options.screening_restarts),
        )  # fmt: skip
        self.drive = bool(drive)
        self._drive: dict = {}  # base pose -> Reason (the drive pose collides) or None
        self._cache: dict = {}
        self._ahead: dict = {}  # answers computed ahead (prefetch), taken by check()
        self._mesh = mesh
        self._bodies = None if closed_bodies is None else tuple(closed_bodies)
        self._resource = None
        self._params = None
        self.n_checks = 0
        self.seconds = 0.0

    @property
    def structure(self):
        """The structure's fcl BVH (:func:`optcover.robot.structure_bvh`), built on first use: a
        run whose checks all run on workers never builds it here."""
        if self._structure is None:
            self._structure = self.robot.structure_bvh(
                self._mesh, self.options.collision_faces, bodies=self._bodies
            )
        return self._structure

    def collision_body(self, executor=None) -> dict:
        """What the structure's collision checks test against (``plan.verification``'s
        ``collision_body``; :attr:`~optcover.robot.collision.Structure.deviation`).

        With an ``executor`` that runs tasks elsewhere, a structure not built here is asked of a
        worker (which holds the same one) rather than built here for this record alone."""
        if self._structure is None and runs_elsewhere(executor):
            (body,) = executor.map(collision_body_of, [None], {"verifier": self.resource()})
            return body
        copy, n = self.structure.copy, len(self._mesh.faces)
        return {"faces": len(copy.faces), "mesh_faces": n, "deviation_m": float(copy.deviation)}

    @property
    def spec(self):
        return self.model.spec

    @property
    def params(self):
        """Reach and shoulder height used for geometry (the model's, unless :meth:`use_params`)."""
        if self._params is None:
            from . import robot_params

            self._params = robot_params(self.spec, self.model)
        return self._params

    def use_params(self, params) -> None:
        """Use these reach and shoulder numbers (``RobotParams``) for geometric pre-checks."""
        self._params = params

    def check(
        self, key: int, base_xy, yaw, position, direction, q_init=None, quick: bool = False,
        targets=None,
    ) -> ViewpointCheck:  # fmt: skip
        """IK and collision for viewpoint ``key`` (a stable id, e.g. its candidate index).

        ``quick`` tries fewer IK restarts (screening). Answers are cached per pose; a quick failure
        is not taken as the answer of a full check. ``targets`` ``(k, 3)`` (metres, world): the
        points the view claims; a full check whose answer hides one of them fails
        (:func:`~optcover.robot.occlusion.sight_failure`, tested on IK's answer, whose acceptance
        test holds the tolerance's corners).
        A key always comes with the same targets (or always without).
        """
        import time

        base_xy = np.asarray(base_xy, dtype=float)
        pose = (int(key), *pose_key(base_xy, yaw))
        full = self._cache.get((*pose, False))
        if full is not None:
            return full
        hit = self._cache.get((*pose, True))
        if hit is not None and (quick or hit.ok):
            return hit
        cache_key = (*pose, quick)
        ahead = self._ahead.pop(_ahead_key(pose, quick, q_init), None)
        if isinstance(ahead, _Started):
            ahead = ahead.answer()  # None if the task failed: computed here
        if ahead is not None:  # computed ahead on a worker: the same answer, counted here
            result, seconds = ahead
            self._cache[cache_key] = result
            self.n_checks += 1
            self.seconds += seconds
            return result
        t0 = time.perf_counter()
        result = self._compute(key, base_xy, yaw, position, direction, q_init, quick, targets)
        self._cache[cache_key] = result
        self.n_checks += 1
        self.seconds += time.perf_counter() - t0
        return result

    def _compute(
        self, key, base_xy, yaw, position, direction, q_init, quick, targets=None
    ) -> ViewpointCheck:
        """The check itself, uncached: a pure function of its arguments (and the model)."""
        base_xy = np.asarray(base_xy, dtype=float)
        robot, margin = self.robot, self.options.collision_margin
        tol = self.tolerance
        held = not quick and (tol[0] > 0 or tol[1] > 0)
        poses = tolerance_corners(base_xy, yaw, *tol)
        blocked = None if quick or not self.drive else self._drive_blocked(base_xy, yaw, poses)
        if blocked is not None:
            q = np.array(self.model.drive_pose, dtype=float)
            return ViewpointCheck(
                ok=False, q=q, position_error_m=float("inf"), angle_error_deg=float("inf"),
                collision_free=False, failure=blocked, q_full=self.model.full_configuration(q),
            )  # fmt: skip

        # IK's acceptance test and the failure's report ask the same joint values: once each
        parked_at = _per_configuration(lambda q: self._parked(q, poses))
        corners_of = _per_configuration(
            lambda q: self.corners.answers(self.structure, q, poses, position, direction)
        )

        def clear(q) -> bool:
            # with a tolerance: the same joint values free from every pose, and IK's answer on
            # the same branch from every corner; a branch failing at a corner gives way to the
            # next seed's (measured on the bundled tank with the mission, seeds 0, 1, 2, 11:
            # objective 444, 500, 468, 488 -> 448, 488, 464, 484; TIAGo on the tank 83 s -> 48 s)
            if held:
                return parked_at(q) is None and corners_of(q)[1] is None
            return not robot.in_collision(
                self.model, q, base_xy, yaw, self.structure, margin=margin
            ).collides

        rng = np.random.default_rng([self.seed, int(key)])
        ik = robot.solve_ik(
            self.model, base_xy, yaw, position, direction, rng,
            self.quick_options if quick else self.ik_options, q_init=q_init, accept=clear,
        )  # fmt: skip
        report = robot.in_collision(self.model, ik.q, base_xy, yaw, self.structure, margin=margin)
        reached = ik.reaches(self.ik_options)
        if not reached:
            failure = Reason(
                PairFailure.NO_IK,
                f"best {1000 * ik.position_error_m:.1f} mm, {ik.angle_error_deg:.1f} deg off",
                residual=(float(ik.position_error_m), float(ik.angle_error_deg)),
            )
        elif report.collides:
            structure = any(b in ("structure", "inside structure") for _, b in report.contacts)
            kind = PairFailure.COLLISION if structure else PairFailure.SELF_COLLISION
            failure = Reason(
                kind, contact_words(report.contacts), links=contact_pairs(report.contacts)
            )
        elif held and (off := parked_at(ik.q)) is not None:
            failure = off  # the answer IK returned (the first it rejected) collides off centre
        elif held and (off := corners_of(ik.q)[1]) is not None:
            failure = off  # the answer IK returned (the first it rejected) fails at a corner
        elif not ik.ok:
            failure = Reason(PairFailure.JOINT_LIMITS)
        elif targets is not None and not quick:
            failure = sight_failure(self.model, ik.q, base_xy, yaw, targets)
        else:
            failure = None
        corner_q = corners_of(ik.q)[0] if failure is None and held else None
        result = ViewpointCheck(
            ok=bool(ik.ok and reached and not report.collides and failure is None),
            q=np.array(ik.q, dtype=float),
            position_error_m=float(ik.position_error_m),
            angle_error_deg=float(ik.angle_error_deg),
            collision_free=not report.collides,
            failure=failure,
            contacts=tuple(report.contacts),
            q_full=self.model.full_configuration(ik.q),
            tolerance_q=corner_q,
        )
        return result

    def _parked(self, q, poses) -> Reason | None:
        """Whether the joint values ``q`` collide from one of ``poses`` (the tolerance's; the
        mission runs them wherever the base parks within it): the failure, or None."""
        return self._at_poses(
            q, poses, PairFailure.TOLERANCE,
            "the view's joint values collide with the base parked off its goal: ",
        )  # fmt: skip

    def _drive_blocked(self, base_xy, yaw, poses) -> Reason | None:
        """Whether the drive pose collides from one of ``poses`` (those of the base pose
        ``base_xy, yaw``): the :attr:`PairFailure.DRIVE_POSE` failure, or None; remembered per
        base pose."""
        key = pose_key(base_xy, yaw)
        if key not in self._drive:
            self._drive[key] = self._at_poses(self.model.drive_pose, poses, PairFailure.DRIVE_POSE)
        return self._drive[key]

    def _at_poses(self, q, poses, kind: PairFailure, prefix: str = "") -> Reason | None:
        """The ``kind`` failure naming (up to 3 of) the contacts of ``q`` from one of ``poses``,
        or None when it is free from every one."""
        from .collision import in_collision_at_poses

        margin = self.options.collision_margin
        report = in_collision_at_poses(self.model, q, poses, self.structure, margin)
        if not report.collides:
            return None
        words = contact_words(report.contacts)
        return Reason(kind, prefix + words, links=contact_pairs(report.contacts))

    def resource(self):
        """This verifier as an :class:`optcover.parallel.Resource`: a worker builds the same one
        (robot model from the spec, the structure's BVH from the mesh arrays) once."""
        if self._resource is None:
            import hashlib
            from pathlib import Path

            v = np.asarray(self._mesh.vertices, dtype=float)
            f = np.asarray(self._mesh.faces, dtype=np.int64)
            bodies = bodies_payload(self._bodies, self._mesh)
            payload = (
                self.spec, v, f, self.options, self.seed, self.ik_options, self.tolerance,
                self.drive, bodies,
            )  # fmt: skip
            urdf = hashlib.sha256(Path(self.spec.urdf).read_bytes()).hexdigest()
            parts = (
                repr(self.spec), urdf, v, f, repr(self.options), self.seed,
                repr(self.ik_options), self.tolerance, self.drive,
                repr(None if bodies is None else [len(body) for body in bodies]),
                *(() if bodies is None else [x for body in bodies for x in body]),
            )  # fmt: skip
            self._resource = Resource("verifier", verifier_from, payload, local=self, parts=parts)
        return self._resource

    def prefetch(self, requests, executor, wait: bool = True) -> int:
        """Compute checks ahead on ``executor``'s workers; :meth:`check` then takes each answer
        (and counts it) instead of computing it, only if and when it is asked for.

        The answers are those :meth:`check` would compute (a check is a pure function of its
        arguments), so what a plan holds does not depend on what was prefetched.

        ``wait``: return once every answer is here (tasks of :data:`CHECK_BLOCK` checks), or at
        once (``False``: a task per check, started in the requests' order): :meth:`check` then
        waits for the answer it is asked for, while the workers go on with the others (the
        lookahead of a loop that asks one check at a time, :class:`optcover.joint.lazy.
        LazyVerification`'s repair).

        Parameters
        ----------
        requests : iterable of tuple
            ``(key, base_xy, yaw, position, direction, q_init, quick, targets)``, the arguments
            of :meth:`check`.
        executor : optcover.parallel.Executor
            Nothing is done unless it runs tasks elsewhere (``executor.parallel``).

        Returns
        -------
        int
            Checks computed ahead.
        """
        if not runs_elsewhere(executor):
            return 0
        todo, seen = [], set()
        for key, base_xy, yaw, position, direction, q_init, quick, targets in requests:
            base_xy = np.asarray(base_xy, dtype=float)
            pose = (int(key), *pose_key(base_xy, yaw))
            ahead = _ahead_key(pose, quick, q_init)
            full, hit = self._cache.get((*pose, False)), self._cache.get((*pose, True))
            if full is not None or (hit is not None and (quick or hit.ok)):
                continue  # check() answers it from its cache
            if ahead in self._ahead or ahead in seen:
                continue
            seen.add(ahead)
            q0 = None if q_init is None else np.asarray(q_init, dtype=float)
            todo.append((ahead, (int(key), base_xy, float(yaw), np.asarray(position, dtype=float),
                                 np.asarray(direction, dtype=float), q0, bool(quick),
                                 targets)))  # fmt: skip
        if not todo:
            return 0
        resources = {"verifier": self.resource()}
        if not wait:
            handles = executor.submit(check_block, [[args] for _, args in todo], resources)
            for (ahead, _), handle in zip(todo, handles, strict=True):
                self._ahead[ahead] = _Started(handle)
            return len(todo)
        tasks = [[args for _, args in todo[a:b]] for a, b in blocks(len(todo), CHECK_BLOCK)]
        answers = executor.map(check_block, tasks, resources)
        flat = [answer for block in answers for answer in block]
        for (ahead, _), answer in zip(todo, flat):
            self._ahead[ahead] = answer
        return len(todo)

    def find_base(self, roadmap, position, direction, tries: int = 2):
        """A free floor pose from which the arm verifiably reaches a camera pose, or None.

        Roadmap nodes within reach are ranked by reach margin, preferring nodes behind the camera
        (the camera looks away from the base); the best ``tries`` are checked by IK and collision.

        Returns
        -------
        (xy (2,), yaw) or None
        """
        import hashlib

        from ..reach.sphere import ReachSphere
        from ..sequential.clustering import heading

        position = np.asarray(position, dtype=float)
        direction = np.asarray(direction, dtype=float)
        reach, height = self.params.arm_reach, self.params.arm_base_height
        nodes = roadmap.nodes
        if len(nodes) == 0:
            return None
        d = ReachSphere(reach, height).distances(nodes, position[None])[:, 0]
        near = np.flatnonzero(d <= reach)
        if len(near) == 0:
            return None
        offset = position[:2] - nodes[near]
        behind = offset @ direction[:2]
        horizontal = np.linalg.norm(offset, axis=1)
        score = (reach - d[near]) + 0.5 * np.clip(behind, 0, None) + 0.3 * (horizontal > 0.45)
        if position[2] < self.params.body_height + 0.1:  # low cameras: keep clear of the body
            score = np.where(horizontal > 0.65, score, -np.inf)
            if not np.isfinite(score).any():
                return None
        key = int.from_bytes(hashlib.sha256(position.tobytes()).digest()[:6], "little")
        order = np.argsort(-score)
        ranked = near[order][np.isfinite(score[order])]
        for n in ranked[:tries]:
            xy = nodes[n]
            yaw = heading(xy, position[None])
            if self.check(key, xy, yaw, position, direction, quick=True).ok:
                return np.array(xy, dtype=float), float(yaw)
        return None

    def camera_pose(self, q, base_xy, yaw):
        """World camera position and optical axis of ``q`` (forward kinematics)."""
        return self.robot.camera_pose(self.model, q, base_xy, yaw)


class _Started:
    """A check started on a worker and not yet taken (:meth:`Verifier.prefetch` with ``wait``
    False): its task's handle, a block of one check."""

    __slots__ = ("handle",)

    def __init__(self, handle):
        self.handle = handle

    def answer(self) -> tuple | None:
        """``(result, seconds)``, waiting for the worker if need be; None if its task did not
        answer (its workers died past Dask's retries, or its executor was closed): the check is
        then computed where it is asked for, with the same answer (a check is pure)."""
        try:
            (answer,) = self.handle.result()
        except Exception as exc:  # the task's own error (a bug) is raised again by _compute
            log.warning("a check started on a worker gave no answer (%s): computed here", exc)
            return None
        return answer


def _per_configuration(fn):
    """``fn(q)`` remembered per joint values ``q`` (their bytes)."""
    answers: dict = {}

    def memo(q):
        key = np.asarray(q, dtype=float).tobytes()
        if key not in answers:
            answers[key] = fn(q)
        return answers[key]

    return memo


#: Checks per prefetch task (fixed: what a plan holds never depends on the workers).
CHECK_BLOCK = 8


def _ahead_key(pose: tuple, quick: bool, q_init) -> tuple:
    q = None if q_init is None else np.asarray(q_init, dtype=float).tobytes()
    return (*pose, bool(quick), q)


def verifier_from(payload) -> Verifier:
    """The :class:`Verifier` of :meth:`Verifier.resource`'s payload (on a worker)."""
    import trimesh

    spec, vertices, faces, options, seed, ik_options, tolerance, drive, bodies = payload
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return Verifier(
        spec, mesh, options, seed, ik_options=ik_options, tolerance=tolerance, drive=drive,
        closed_bodies=bodies_from(bodies, mesh),
    )  # fmt: skip
