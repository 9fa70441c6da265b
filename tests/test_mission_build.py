"""The mission builder (optcover.mission.build) on a box with the bundled robot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from optcover.config import MissionOptions
from optcover.mission.build import MissionBuilder, StopInput
from optcover.mission.drive import drive_leg
from optcover.mission.record import DRIVE, mission_from_json, mission_to_json
from optcover.robot import RobotModel, camera_pose, in_collision, load_robot_spec, structure_bvh

ROBOT = Path(__file__).resolve().parents[1] / "data" / "robots" / "mm_ur5e.toml"


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_spec(load_robot_spec(ROBOT))


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box(extents=(0.4, 2.0, 1.6))
    mesh.apply_translation((1.6, 0.0, 0.8))
    return mesh


def test_drive_leg_known_answer():
    length, drive_s, turn_s = drive_leg([[0, 0], [1, 0], [1, 1]], 0.0, math.pi / 2, 0.5, 30.0)
    assert length == pytest.approx(2.0)
    assert drive_s == pytest.approx(4.0)
    assert turn_s == pytest.approx(3.0)  # 90 deg at the corner, none into or out of the leg
    # turning back to face -x at the end adds 180 deg
    _, _, turn_s = drive_leg([[0, 0], [1, 0]], math.pi / 2, math.pi, 0.5, 30.0)
    assert turn_s == pytest.approx((90 + 180) / 30.0)


def _views(robot, xy, yaw):
    """Two views the arm reaches from the base (camera poses of two known configurations)."""
    values = [
        robot.joint_values(robot.home),
        np.array([0.4, -1.7, 1.6, 0.1, 1.5708, 0.0]),
    ]
    qs = [robot.configuration(v) for v in values]
    poses = [camera_pose(robot, q, xy, yaw) for q in qs]
    return np.array([p for p, _ in poses]), np.array([d for _, d in poses]), np.array(qs)


def test_a_stop_is_a_timed_collision_free_tour_from_and_back_to_the_drive_pose(robot, box):
    structure = structure_bvh(box)
    xy, yaw = np.array([0.0, 0.0]), 0.0
    positions, directions, qs = _views(robot, xy, yaw)
    options = MissionOptions(capture_s=1.5, settle_s=2.0)
    builder = MissionBuilder(robot, structure, options, seed=0)
    stop = StopInput(7, xy, yaw, (3, 5), positions, directions, qs)
    result = builder.build([stop])
    assert result.failed == {}
    (s,) = result.mission.stops
    assert sorted(s.views) == [3, 5] and s.base == 7
    assert [m.start for m in s.motions][0] == DRIVE and s.motions[-1].end == DRIVE
    drive = robot.joint_values(robot.drive_pose)
    points = [drive, *s.q, drive]
    valid = builder.validity(xy, yaw)
    for m, a, b in zip(s.motions, points[:-1], points[1:]):
        np.testing.assert_allclose(m.path[0], a, atol=1e-12)
        np.testing.assert_allclose(m.path[-1], b, atol=1e-12)
        tr = m.trajectory
        np.testing.assert_allclose(tr.q[0], a, atol=1e-9)
        np.testing.assert_allclose(tr.q[-1], b, atol=1e-9)
        assert np.all(np.diff(tr.t) > 0)
        assert np.all(np.abs(tr.qd) <= robot.velocity_limits * (1 + 1e-6) + 1e-9)
        for q in tr.q[:: max(1, len(tr.q) // 20)]:
            assert valid(q)
    # each view's executed q puts the camera at its pose
    for v, q in zip(s.views, s.q):
        i = (3, 5).index(v)
        p, d = camera_pose(robot, robot.configuration(q), xy, yaw)
        assert np.linalg.norm(p - positions[i]) < 1e-3
    assert s.capture_s == pytest.approx(3.0) and s.settle_s == 2.0
    assert s.arm_s == pytest.approx(sum(m.trajectory.duration for m in s.motions))
    totals = result.mission.totals()
    assert totals["total_s"] == pytest.approx(s.arm_s + 3.0 + 2.0)
    again = mission_from_json(mission_to_json(result.mission))
    assert again.stops[0].views == s.views
    np.testing.assert_array_equal(again.stops[0].motions[1].trajectory.q, s.motions[1].trajectory.q)


def test_a_view_unreachable_without_collision_fails_with_its_reason(robot, box):
    structure = structure_bvh(box)
    xy, yaw = np.array([0.0, 0.0]), 0.0
    positions, directions, qs = _views(robot, xy, yaw)
    # the base 1.2 m nearer the box: its body overlaps it, nothing there is free
    inside = np.array([1.2, 0.0])
    stop = StopInput(2, inside, yaw, (4,), positions[:1] + [1.2, 0, 0], directions[:1], qs[:1])
    assert in_collision(robot, qs[0], inside, yaw, structure).collides
    result = MissionBuilder(robot, structure, MissionOptions(), seed=0).build([stop])
    assert (4, 2) in result.failed
    assert result.mission.stops[0].views == ()


def test_a_branch_that_cannot_reach_the_drive_pose_is_dropped_lazily(robot):
    """The stop is ordered over every branch; only the motions the order executes are planned,
    a branch whose motion and detour through the drive pose both fail is dropped and the stop
    ordered again, and a view left with no branch fails NO_MOTION with the motion's reason."""
    from optcover.mission.motion import MotionResult
    from optcover.plan.reasons import PairFailure, Reason

    builder = MissionBuilder(robot, None, MissionOptions(), seed=0)
    drive = builder.drive_values
    near, far, other, lost = (drive + d for d in (0.1, 0.8, -0.3, 0.5))  # `near` is cheapest
    blocked = Reason(PairFailure.NO_MOTION, "blocked")
    asked = []

    planned = []

    def motion(qa, qb, plan=True):
        bad = any(np.array_equal(q, c) for q in (qa, qb) for c in (near, lost))
        if bad and not np.array_equal(qa, qb):  # only the planner could: it fails
            if not plan:
                return None
            asked.append((qa.tobytes(), qb.tobytes()))
            planned.append((qa, qb))
            return MotionResult(False, None, "planned", blocked, 0)
        asked.append((qa.tobytes(), qb.tobytes()))
        return MotionResult(True, np.stack([qa, qb]), "straight", None, 0)

    stop = StopInput(9, np.zeros(2), 0.0, (4, 6, 8), np.zeros((3, 3)), np.zeros((3, 3)),
                     np.zeros((3, robot.nv)))  # fmt: skip
    branches = {0: np.array([near, far]), 1: np.array([other]), 2: np.array([lost])}
    order, sequence, configs, paths, left, failed = builder._sequence(stop, branches, motion)
    assert [len(b) for b in branches.values()] == [2, 1, 1]  # its argument is not changed
    assert sorted(sequence) == [0, 1]  # view 8 (index 2) has no branch left
    assert failed == {(8, 9): blocked}
    by_view = dict(zip(sequence, configs, strict=True))
    np.testing.assert_array_equal(by_view[0], far)  # the cheaper branch could not be executed
    assert [len(left[i]) for i in (0, 1, 2)] == [1, 1, 0]
    ends = [(a, b) for a, b, _, _ in paths]
    assert ends[0][0] == DRIVE and ends[-1][1] == DRIVE and len(paths) == 3
    for _, _, path, method in paths:
        assert method == "straight" and len(path) == 2
    # only a motion the executed order needs is planned, and only where no branch of the view
    # does without the planner: `near` gives way to `far` (which reaches the drive pose
    # straight) unplanned; `lost`, the only branch of its view, is planned from the drive pose,
    # and its failure drops it (the motion into it from the view before is never planned)
    assert [(qa.tobytes(), qb.tobytes()) for qa, qb in planned] == [
        (drive.tobytes(), lost.tobytes())
    ]


def test_a_motion_between_views_goes_through_the_drive_pose_rather_than_the_planner(robot):
    """Between two views whose straight segment is blocked, the detour through the drive pose
    is taken when both of its legs need no planner (measured on the bundled tank: the planner's
    direct paths took longer to execute than the detour, 7.5 s against 5.4 s and 13.6 against
    5.8, and 4 of 6 such plans failed); the planner runs only where the detour needs it too."""
    from optcover.mission.motion import MotionResult

    builder = MissionBuilder(robot, None, MissionOptions(), seed=0)
    drive = builder.drive_values
    a, b = drive + 0.2, drive - 0.2
    planned = []

    def motion(qa, qb, plan=True):
        if {qa.tobytes(), qb.tobytes()} == {a.tobytes(), b.tobytes()}:  # blocked straight
            if not plan:
                return None
            planned.append((qa, qb))
            mid = (qa + qb) / 2 + 0.5
            return MotionResult(True, np.stack([qa, mid, qb]), "planned", None, 0)
        return MotionResult(True, np.stack([qa, qb]), "straight", None, 0)

    stop = StopInput(3, np.zeros(2), 0.0, (4, 6), np.zeros((2, 3)), np.zeros((2, 3)),
                     np.zeros((2, robot.nv)))  # fmt: skip
    order, sequence, configs, paths, left, failed = builder._sequence(
        stop, {0: np.array([a]), 1: np.array([b])}, motion
    )
    assert not failed and not planned and len(paths) == 3
    start, end, path, method = paths[1]
    assert (start, end) == tuple(int(stop.views[i]) for i in sequence)
    np.testing.assert_array_equal(path[len(path) // 2], drive)  # through the drive pose
    np.testing.assert_array_equal(path[0], configs[0])
    np.testing.assert_array_equal(path[-1], configs[1])


@pytest.mark.parametrize("found", [True, False])
def test_a_view_losing_its_last_branch_is_planned_once_more_from_the_drive_pose(robot, found):
    """Before a view fails for want of a motion, ``rescue`` (a larger planner budget) plans its
    first branch from the drive pose, once: found, the view stays in the stop (through that
    motion); not found, it fails as before. A view with another branch left is never rescued."""
    from optcover.mission.motion import MotionResult
    from optcover.plan.reasons import PairFailure, Reason

    builder = MissionBuilder(robot, None, MissionOptions(), seed=0)
    drive = builder.drive_values
    near, far, other, lost = (drive + d for d in (0.1, 0.8, -0.3, 0.5))
    blocked = Reason(PairFailure.NO_MOTION, "blocked")
    reachable = set()
    rescued = []

    def motion(qa, qb, plan=True):
        hard = [c for c in (near, lost) if c.tobytes() not in reachable]
        bad = any(np.array_equal(q, c) for q in (qa, qb) for c in hard)
        if bad and not np.array_equal(qa, qb):
            return None if not plan else MotionResult(False, None, "planned", blocked, 0)
        return MotionResult(True, np.stack([qa, qb]), "straight", None, 0)

    def rescue(qa, qb):
        rescued.append((qa, qb))
        if found:
            reachable.add(qb.tobytes())
            return MotionResult(True, np.stack([qa, qb]), "planned", None, 900)
        return MotionResult(False, None, "planned", blocked, 1500)

    stop = StopInput(9, np.zeros(2), 0.0, (4, 6, 8), np.zeros((3, 3)), np.zeros((3, 3)),
                     np.zeros((3, robot.nv)))  # fmt: skip
    branches = {0: np.array([near, far]), 1: np.array([other]), 2: np.array([lost])}
    _, sequence, configs, paths, _, failed = builder._sequence(stop, branches, motion, rescue)
    assert len(rescued) == 1  # once, and only for the view left without a branch
    np.testing.assert_array_equal(rescued[0][0], drive)
    np.testing.assert_array_equal(rescued[0][1], lost)
    if found:
        assert failed == {} and sorted(sequence) == [0, 1, 2]
        np.testing.assert_array_equal(dict(zip(sequence, configs, strict=True))[2], lost)
    else:
        assert failed == {(8, 9): blocked} and sorted(sequence) == [0, 1]
    assert paths[0][0] == DRIVE and paths[-1][1] == DRIVE
