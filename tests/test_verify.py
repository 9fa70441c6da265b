"""The verifier on known answers: a pose the arm reaches (made by forward kinematics) passes, one out
of reach fails IK, one inside a solid fails collision, whatever the planner would like."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from optcover.plan.reasons import PairFailure
from optcover.robot import camera_pose, in_collision
from optcover.robot.verifier import Verifier

BASE, YAW = np.array([0.0, 0.0]), 0.3


def _box(extents, centre):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(centre)
    return box


@pytest.fixture(scope="module")
def far():
    """The bundled robot beside a structure 8 m away, never in the way."""
    return Verifier(None, _box([1.0, 1.0, 1.0], [8.0, 0.0, 0.5]), seed=0)


@pytest.fixture(scope="module")
def reachable(far):
    """Camera poses of collision-free configurations within the joint limits."""
    model = far.model
    rng = np.random.default_rng(1)
    poses = []
    while len(poses) < 3:
        q = model.lower + rng.uniform(0.2, 0.8, model.nq) * (model.upper - model.lower)
        if not in_collision(model, q, BASE, YAW, far.structure).collides:
            poses.append(camera_pose(model, q, BASE, YAW))
    return poses


def test_a_pose_reached_by_forward_kinematics_is_verified(far, reachable):
    for k, (position, direction) in enumerate(reachable):
        check = far.check(k, BASE, YAW, position, direction)
        assert check.ok and check.collision_free and check.failure is None, check.reason
        # and the answer holds by forward kinematics, not by the verifier's word
        p, d = camera_pose(far.model, check.q, BASE, YAW)
        assert np.linalg.norm(p - position) <= 1e-3
        assert np.degrees(np.arccos(np.clip(d @ direction, -1, 1))) <= 1.0


def test_a_pose_out_of_reach_is_refused(far):
    position = np.array([0.2, 0.0, 3.5])  # 3 m above the shoulder
    check = far.check(10, BASE, YAW, position, np.array([1.0, 0.0, 0.0]))
    assert not check.ok and check.failure.kind is PairFailure.NO_IK
    assert check.reason.startswith("no IK solution (best ")  # the words carry the numbers


def test_a_pose_inside_a_solid_is_refused(reachable):
    position, direction = reachable[0]
    walled = Verifier(None, _box([0.3, 0.3, 0.3], position), seed=0)  # the camera inside a block
    check = walled.check(0, BASE, YAW, position, direction)
    assert not check.ok and not check.collision_free
    assert check.failure.kind is PairFailure.COLLISION
    assert "collides" in check.reason


def test_a_parking_tolerance_is_verified_at_every_corner_on_the_centres_branch(far):
    from optcover.robot.tolerance import tolerance_corners

    tolerant = Verifier(None, _box([1.0, 1.0, 1.0], [8.0, 0.0, 0.5]), seed=0, tolerance=(0.05, 3.0))
    model = tolerant.model
    corners = tolerance_corners(BASE, YAW, 0.05, 3.0)
    rng = np.random.default_rng(2)
    poses = []  # camera poses of configurations free from every pose of the tolerance
    while len(poses) < 6:
        q = model.lower + rng.uniform(0.3, 0.7, model.nq) * (model.upper - model.lower)
        if not any(in_collision(model, q, c[:2], c[2], far.structure).collides for c in corners):
            poses.append(camera_pose(model, q, BASE, YAW))
    verified = 0
    for k, (position, direction) in enumerate(poses):
        check = tolerant.check(k, BASE, YAW, position, direction)
        if not check.ok:  # out of reach from a corner, say (random poses may be at full stretch)
            assert check.failure.kind in (PairFailure.NO_IK, PairFailure.TOLERANCE)
            continue
        verified += 1
        assert check.tolerance_q.shape == (8, tolerant.model.nq)
        for (x, y, a), q in zip(corners[1:], check.tolerance_q):
            # each corner's answer reaches the same camera pose from its own base pose, by FK
            p, d = camera_pose(tolerant.model, q, [x, y], a)
            assert np.linalg.norm(p - position) <= 1e-3
            assert np.degrees(np.arccos(np.clip(d @ direction, -1, 1))) <= 1.0
            # and stays on the centre's branch: a few centimetres of base move a joint little
            assert np.max(np.abs(q - check.q)) < 0.5
    assert verified >= 2


def test_a_base_whose_drive_pose_collides_within_the_tolerance_serves_no_view(far, reachable):
    from optcover.mission.clearance import ToleranceChecker
    from optcover.robot.tolerance import tolerance_corners

    model = far.model
    drive = model.drive_pose

    def hits(wall_x, x_offset):  # a wall across x = wall_x (2 m wide, 2 m tall), base moved in x
        wall = Verifier(None, _box([0.1, 4.0, 4.0], [wall_x + 0.05, 0.0, 1.0]), seed=0).structure
        return in_collision(model, drive, BASE + [x_offset, 0.0], YAW, wall).collides

    # the wall's x where the drive pose, at the centre, just touches it (bisection)
    lo, hi = 0.0, 2.0
    assert hits(lo, 0.0) and not hits(hi, 0.0)
    for _ in range(20):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if hits(mid, 0.0) else (lo, mid)
    wall_x = hi + 0.02  # clear of the centre's drive pose by 2 cm; 5 cm off the base touches
    assert not hits(wall_x, 0.0) and hits(wall_x, 0.05)
    mesh = _box([0.1, 4.0, 4.0], [wall_x + 0.05, 0.0, 1.0])
    position, direction = reachable[0]
    drives = Verifier(None, mesh, seed=0, tolerance=(0.05, 3.0), drive=True)
    check = drives.check(0, BASE, YAW, position, direction)
    assert not check.ok and check.failure.kind is PairFailure.DRIVE_POSE
    assert np.array_equal(check.q, drive)  # failed before IK
    # the mission's own test agrees: the drive pose is not free from every pose
    poses = tolerance_corners(BASE, YAW, 0.05, 3.0)
    checker = ToleranceChecker(model, drives.structure, poses)
    assert not checker.valid(model.joint_values(drive))
    # without the requirement, or without the tolerance, the same pair is not refused for it
    for verifier in (
        Verifier(None, mesh, seed=0, tolerance=(0.05, 3.0)),
        Verifier(None, mesh, seed=0, drive=True),
    ):
        check = verifier.check(0, BASE, YAW, position, direction)
        assert check.ok or check.failure.kind is not PairFailure.DRIVE_POSE


def test_a_corner_that_collides_names_the_links_in_contact(far):
    """A view whose corner answer collides fails with the tolerance, naming the links and the
    corner (a seeded search over configurations free at the centre)."""
    tolerant = Verifier(None, _box([1.0, 1.0, 1.0], [8.0, 0.0, 0.5]), seed=0, tolerance=(0.05, 3.0))
    model = tolerant.model
    rng = np.random.default_rng(5)
    named = []
    for k in range(60):
        q = model.lower + rng.uniform(0.0, 1.0, model.nq) * (model.upper - model.lower)
        if in_collision(model, q, BASE, YAW, far.structure).collides:
            continue
        position, direction = camera_pose(model, q, BASE, YAW)
        check = tolerant.check(k, BASE, YAW, position, direction)
        failure = check.failure
        if failure is not None and failure.kind is PairFailure.TOLERANCE and failure.links:
            named.append(failure)
    assert named
    for failure in named:
        (a, b), *_ = failure.links
        assert f"{a} with {b}" in failure.detail  # each pair once, its names sorted
        assert f"{b} with {a}" not in failure.detail
        assert failure.detail.startswith("collides with the base off by (")  # the corner


def test_a_branch_that_fails_at_a_corner_gives_way_to_one_that_holds(far):
    """IK at the centre looks on past an answer whose branch fails at a corner of the tolerance:
    poses whose first collision-free answer fails at a corner still pass, on another branch that
    reaches the pose from every corner (by FK). A seeded search over free configurations."""
    from optcover.robot import solve_ik
    from optcover.robot.tolerance import tolerance_corners

    tolerant = Verifier(None, _box([1.0, 1.0, 1.0], [8.0, 0.0, 0.5]), seed=0, tolerance=(0.05, 3.0))
    model = tolerant.model
    poses = tolerance_corners(BASE, YAW, 0.05, 3.0)
    rng = np.random.default_rng(5)
    rescued = 0
    for k in range(80):
        q = model.lower + rng.uniform(0.0, 1.0, model.nq) * (model.upper - model.lower)
        if in_collision(model, q, BASE, YAW, far.structure).collides:
            continue
        position, direction = camera_pose(model, q, BASE, YAW)
        # the answer IK gave first, collision-free from every pose but blind to the corners
        first = solve_ik(
            model, BASE, YAW, position, direction, np.random.default_rng([0, k]),
            tolerant.ik_options, accept=lambda qc: tolerant._parked(qc, poses) is None,
        )  # fmt: skip
        if not first.ok:
            continue
        _, at_corner = tolerant.corners.answers(
            tolerant.structure, first.q, poses, position, direction
        )
        if at_corner is None:  # that first branch holds at every corner: nothing to look past
            continue
        check = tolerant.check(k, BASE, YAW, position, direction)
        if not check.ok:
            continue
        rescued += 1
        assert not np.allclose(check.q, first.q)
        for (x, y, a), qc in zip(poses[1:], check.tolerance_q):
            p, d = camera_pose(model, qc, np.array([x, y]), a)
            assert np.linalg.norm(p - position) <= 1e-3
            assert np.degrees(np.arccos(np.clip(d @ direction, -1, 1))) <= 1.0
    assert rescued


def test_known_closed_bodies_are_used_here_and_travel_to_a_worker(monkeypatch):
    import optcover.robot.collision as collision
    from optcover.robot.verifier import verifier_from

    block = _box([0.4, 0.4, 0.4], [3.0, 0.0, 0.2])  # a closed body, the structure itself
    sheet = trimesh.Trimesh(  # an open sheet beside it: no body
        [[5.0, 0.0, 0.0], [6.0, 0.0, 0.0], [5.0, 1.0, 0.0]], [[0, 1, 2]], process=False
    )
    mesh = trimesh.util.concatenate([block, sheet])
    own = collision.closed_bodies(mesh)
    assert len(own) == 1 and own[0] is not mesh

    def search(mesh, parts=None):
        raise AssertionError("the closed bodies were searched for again")

    monkeypatch.setattr(collision, "closed_bodies", search)
    for bodies, payload in (((mesh,), ((),)), (own, None), ((), ())):
        verifier = Verifier(None, mesh, seed=0, closed_bodies=bodies)
        assert verifier.structure.closed_bodies == tuple(bodies)  # the given ones, no search
        travelled = verifier.resource().payload[-1]
        if payload is not None:  # the structure's own mesh travels once, as ()
            assert travelled == payload
        worker = verifier_from(verifier.resource().payload).structure
        assert len(worker.closed_bodies) == len(bodies)
        for a, b in zip(worker.closed_bodies, bodies, strict=True):
            assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    # two verifiers that know different bodies are different resources (a worker keeps one each)
    keys = {
        Verifier(None, mesh, seed=0, closed_bodies=b).resource().key for b in ((), own, (mesh,))
    }
    assert len(keys) == 3
