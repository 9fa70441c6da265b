"""The robot's own links in the camera's way (optcover.robot.occlusion), on known answers."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy import sparse

from optcover.plan.reasons import PairFailure
from optcover.robot import RobotModel, camera_pose, load_robot_spec
from optcover.robot.collision import shape_transforms
from optcover.robot.frames import base_transform
from optcover.robot.occlusion import SightCheck, hidden_points, sight_failure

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


def test_a_configuration_that_hides_a_claimed_point_fails_the_sight_check(robot):
    q = np.array(robot.home)
    camera, direction = camera_pose(robot, q, BASE, YAW)
    points = np.array([camera + 1.5 * direction, _behind(robot, q, "base_link")])
    matrix = sparse.csr_matrix(np.array([[True, False], [True, True]]))
    sight = SightCheck(robot, points, matrix)
    assert sight_failure(robot, q, BASE, YAW, sight.targets(0)) is None  # only the point ahead
    failure = sight_failure(robot, q, BASE, YAW, sight.targets(1))
    assert failure.kind is PairFailure.SELF_OCCLUSION
    assert ("base_link", "view") in failure.links
    assert "1 of its 2 points" in failure.detail


def test_the_verifier_fails_a_pair_whose_answer_hides_its_points(robot):
    import trimesh

    from optcover.robot.verifier import Verifier

    far = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    far.apply_translation((8.0, 0.0, 0.5))
    verifier = Verifier(None, far, seed=0, tolerance=(0.05, 3.0))
    q = np.array(robot.home)
    position, direction = camera_pose(robot, q, BASE, YAW)
    plain = verifier.check(0, BASE, YAW, position, direction, q_init=q)
    assert plain.ok, plain.reason
    behind = _behind(robot, plain.q, "base_link")
    hidden = verifier.check(1, BASE, YAW, position, direction, q_init=q, targets=behind[None])
    assert not hidden.ok and hidden.failure.kind is PairFailure.SELF_OCCLUSION
    assert hidden.tolerance_q is None  # refused before the tolerance's corners
    assert np.allclose(hidden.q, plain.q)  # the same answer, screened after IK
    ahead = position + 1.5 * direction
    seen = verifier.check(2, BASE, YAW, position, direction, q_init=q, targets=ahead[None])
    assert seen.ok and seen.tolerance_q is not None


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
