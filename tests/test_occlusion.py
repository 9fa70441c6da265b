"""The robot's own links in the camera's way (optcover.robot.occlusion), on known answers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy import sparse

from optcover.plan.reasons import PairFailure
from optcover.robot import RobotModel, camera_pose, in_collision, load_robot_spec
from optcover.robot.collision import shape_transforms
from optcover.robot.frames import base_transform
from optcover.robot.occlusion import SightLines, hidden_points
from optcover.robot.verifier import Verifier

BASE, YAW = np.array([0.4, -0.2]), 0.5


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_spec(None)


def _behind(robot, q, link):
    """A point 1 m beyond the centre of ``link``'s first shape, seen from the camera."""
    camera, _ = camera_pose(robot, q, BASE, YAW)
    transforms = shape_transforms(robot, q, base_transform(BASE, YAW))
    k = next(i for i, s in enumerate(robot.shapes) if s.link == link)
    centre = transforms[k][:3, 3]
    ray = centre - camera
    return centre + ray / np.linalg.norm(ray) * 1.0


def test_a_point_behind_a_link_is_hidden_and_one_ahead_of_the_camera_is_not(robot):
    q = np.array(robot.home)
    camera, direction = camera_pose(robot, q, BASE, YAW)
    hidden_behind = _behind(robot, q, "base_link")
    ahead = camera + 1.5 * direction
    hidden, links = hidden_points(robot, q, BASE, YAW, np.array([hidden_behind, ahead]))
    assert hidden.tolist() == [True, False]
    assert "base_link" in links
    assert hidden_points(robot, q, BASE, YAW, np.zeros((0, 3)))[0].shape == (0,)


def test_the_camera_housing_does_not_count(robot):
    # a point just past the camera link's own shape, on the optical axis, is not hidden by it
    q = np.array(robot.home)
    camera, direction = camera_pose(robot, q, BASE, YAW)
    hidden, links = hidden_points(robot, q, BASE, YAW, (camera + 0.3 * direction)[None])
    assert robot.spec.camera_frame not in links


def test_sight_lines_are_the_points_each_view_claims():
    points = np.arange(12.0).reshape(4, 3)
    matrix = sparse.csr_matrix(np.array([[True, False, False, True], [False, False, False, False]]))
    sight = SightLines(points, matrix)
    assert np.array_equal(sight.targets(0), points[[0, 3]])
    assert sight.targets(1).shape == (0, 3)


@pytest.fixture(scope="module")
def verifier():
    far = trimesh.creation.box((0.2, 0.2, 0.2))
    far.apply_translation([5.0, 5.0, 1.0])  # the structure out of the way
    return Verifier(None, far)


def _free_configurations(robot, verifier, n):
    rng = np.random.default_rng(3)
    out = []
    while len(out) < n:
        q = robot.random_configuration(rng)
        if not in_collision(verifier.model, q, BASE, YAW, verifier.structure).collides:
            out.append(q)
    return out


def test_a_point_behind_the_base_fails_the_pair_naming_the_base(robot, verifier):
    # the base does not move with the arm: no IK answer can clear a sight line it blocks
    q = _free_configurations(robot, verifier, 1)[0]
    camera, direction = camera_pose(robot, q, BASE, YAW)
    target = _behind(robot, q, "base_link")[None]
    assert verifier.check(100, BASE, YAW, camera, direction).ok  # reached without sight lines
    check = verifier.check(100, BASE, YAW, camera, direction, targets=target)
    assert not check.ok and check.failure.kind is PairFailure.SELF_OCCLUSION
    assert ("base_link", "view") in check.failure.links
    assert "1 of its 1 points" in check.failure.detail
    # ... and a point ahead of the camera is seen
    ahead = (camera + 1.5 * direction)[None]
    assert verifier.check(101, BASE, YAW, camera, direction, targets=ahead).ok


def test_ik_looks_for_an_answer_that_hides_none_of_the_views_points(robot, verifier):
    # points just behind the upper arm of random configurations: where IK's first answer hides
    # them, the sight lines make IK look on; an accepted answer hides nothing and reaches the pose
    found = 0
    for k, q in enumerate(_free_configurations(robot, verifier, 12)):
        camera, direction = camera_pose(robot, q, BASE, YAW)
        transforms = shape_transforms(robot, q, base_transform(BASE, YAW))
        i = next(i for i, s in enumerate(robot.shapes) if s.link == "upper_arm_link")
        centre = transforms[i][:3, 3]
        target = (centre + 0.3 * (centre - camera) / np.linalg.norm(centre - camera))[None]
        plain = verifier.check(200 + k, BASE, YAW, camera, direction)
        sighted = verifier.check(200 + k, BASE, YAW, camera, direction, targets=target)
        if sighted.ok:
            assert not hidden_points(robot, sighted.q, BASE, YAW, target)[0].any()
            p, d = camera_pose(robot, sighted.q, BASE, YAW)
            assert np.linalg.norm(p - camera) < 1e-3 and d @ direction > np.cos(np.radians(1))
        else:
            assert sighted.failure.kind is PairFailure.SELF_OCCLUSION
        found += (
            plain.ok and sighted.ok and hidden_points(robot, plain.q, BASE, YAW, target)[0].any()
        )
    assert found >= 1  # at least one answer that hid the point was replaced by one that does not


ERD = importlib.util.find_spec("example_robot_data") is not None or any(
    (d / "tiago_description").is_dir() for d in __import__("optcover").robot.default_package_dirs()
)


@pytest.mark.skipif(not ERD, reason="example-robot-data not installed")
def test_shapes_rigid_with_the_camera_do_not_hide_what_it_looks_at():
    # tiago_dual's tool frame sits inside hand_right_safety_box (0.12 m from the camera): a shape
    # of the camera's own joint is in every image alike, whatever the arm does
    toml = Path(__file__).resolve().parents[1] / "experiments" / "robots" / "tiago_dual_tuned.toml"
    robot = RobotModel.from_spec(load_robot_spec(toml))
    q = np.array(robot.home)
    camera, direction = camera_pose(robot, q, BASE, YAW)
    hidden, links = hidden_points(robot, q, BASE, YAW, (camera + 1.5 * direction)[None])
    assert "hand_right_safety_box" not in links and not hidden.any()
