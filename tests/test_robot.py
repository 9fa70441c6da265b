"""Tests of optcover.robot: the bundled robot, FK/IK and collision checks."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from optcover.errors import ConfigError, MeshError, RobotError
from optcover.robot import (
    DEFAULT_ROBOT,
    IKOptions,
    RobotModel,
    base_in_collision,
    base_transform,
    camera_pose,
    in_collision,
    kinematic_reach,
    load_robot_spec,
    robot_meshes,
    robot_params,
    solve_ik,
    structure_bvh,
)

ARM_JOINTS = [
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
]


@pytest.fixture(scope="module")
def spec():
    return load_robot_spec()


@pytest.fixture(scope="module")
def robot(spec):
    return RobotModel.from_spec(spec)


def angle_deg(a, b):
    a = np.asarray(a) / np.linalg.norm(a)
    b = np.asarray(b) / np.linalg.norm(b)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))


def write_toml(path: Path, **overrides) -> Path:
    """A config for the bundled URDF with some keys changed (value None: key removed)."""
    keys = {
        "urdf": f'"{DEFAULT_ROBOT.parent / "mm_ur5e.urdf"}"',
        "camera_frame": '"camera_optical_frame"',
        "optical_axis": '"z"',
        "arm_joints": "[" + ", ".join(f'"{j}"' for j in ARM_JOINTS) + "]",
        "shoulder_frame": '"shoulder_lift_joint"',
        "base_link": '"base_link"',
        "radius": "0.75",
        "body_height": "0.43",
        "arm_reach": "0.8",
    }
    keys.update(overrides)
    path.write_text("".join(f"{k} = {v}\n" for k, v in keys.items() if v is not None))
    return path


# ---------------------------------------------------------------------------- the description


def test_bundled_urdf_builds_a_six_joint_model(spec):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(spec.urdf))
    assert model.nq == model.nv == 6
    assert list(model.names[1:]) == ARM_JOINTS
    assert spec.urdf.is_absolute() and spec.urdf.is_file()
    assert spec.camera_frame == "camera_optical_frame" and spec.optical_axis == "z"


def test_root_frame_on_the_floor_and_shoulder_above_the_base_centre(robot):
    np.testing.assert_allclose(robot.shoulder_position, [0.0, 0.0, 0.5], atol=1e-6)
    # every link has collision geometry except pure frames
    links = {s.link for s in robot.shapes}
    assert {"base_link", "upper_arm_link", "forearm_link", "camera_link"} <= links
    assert sum(s.link.endswith("wheel_link") for s in robot.shapes) == 4


def test_robot_params_derives_shoulder_height_and_checks_reach(spec, robot):
    params = robot_params(spec)
    assert params.arm_base_height == pytest.approx(0.5, abs=1e-3)
    bound = kinematic_reach(robot)
    assert 0 < params.arm_reach < bound
    assert params.radius == spec.radius and params.body_height == spec.body_height
    assert params.urdf == str(spec.urdf)
    assert params.camera_frame == spec.camera_frame and params.optical_axis == "z"


def test_kinematic_bound_is_never_exceeded(robot):
    rng = np.random.default_rng(0)
    bound = kinematic_reach(robot)
    for _ in range(200):
        q = rng.uniform(robot.lower, robot.upper)
        p, _ = camera_pose(robot, q, [0.0, 0.0], 0.0)
        assert np.linalg.norm(p - robot.shoulder_position) <= bound + 1e-9


def test_home_camera_looks_out_of_the_flange(robot):
    # the optical frame lies beyond the flange along the optical axis
    import pinocchio as pin

    pin.framesForwardKinematics(robot.model, robot.data, robot.home)
    tool0 = robot.data.oMf[robot.model.getFrameId("tool0")]
    p, d = camera_pose(robot, robot.home, [0.0, 0.0], 0.0)
    offset = p - tool0.translation
    assert 0.01 < np.linalg.norm(offset) < 0.1
    assert angle_deg(offset, d) < 1e-6
    np.testing.assert_allclose(d, tool0.rotation[:, 2], atol=1e-9)


# ---------------------------------------------------------------------------- config errors


def test_missing_config_file(tmp_path):
    with pytest.raises(RobotError, match="not found"):
        load_robot_spec(tmp_path / "nope.toml")


def test_bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("urdf = [unclosed\n")
    with pytest.raises(RobotError, match="not valid TOML"):
        load_robot_spec(path)


@pytest.mark.parametrize("key", ["urdf", "camera_frame", "arm_joints"])
def test_missing_key(tmp_path, key):
    with pytest.raises(RobotError, match=f"missing key '{key}'"):
        load_robot_spec(write_toml(tmp_path / "c.toml", **{key: None}))


def test_a_missing_radius_is_derived_from_the_geometry(tmp_path):
    spec = load_robot_spec(write_toml(tmp_path / "c.toml", radius=None))
    assert dict(spec.derived)["radius"] == spec.radius > 0


def test_unknown_key(tmp_path):
    with pytest.raises(RobotError, match="unknown key 'camera'"):
        load_robot_spec(write_toml(tmp_path / "c.toml", camera='"x"'))


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("camera_frame", '"lens"', "camera_frame 'lens'"),
        ("shoulder_frame", '"shoulder"', "shoulder_frame 'shoulder'"),
        ("base_link", '"chassis"', "base_link 'chassis'"),
        ("arm_joints", '["shoulder_pan_joint", "elbow"]', "arm joint 'elbow'"),
        ("arm_joints", '["shoulder_pan_joint"]', "neither arm joints nor locked: elbow_joint"),
        ("urdf", '"missing.urdf"', "URDF not found"),
        ("optical_axis", '"w"', "optical_axis"),
        ("radius", "-1", "radius must be positive"),
    ],
)
def test_inconsistent_config(tmp_path, key, value, message):
    with pytest.raises(RobotError, match=message):
        load_robot_spec(write_toml(tmp_path / "c.toml", **{key: value}))


def test_relative_urdf_path_is_resolved_against_the_toml(tmp_path):
    (tmp_path / "robots").mkdir()
    urdf = tmp_path / "robots" / "r.urdf"
    urdf.write_text((DEFAULT_ROBOT.parent / "mm_ur5e.urdf").read_text())
    spec = load_robot_spec(write_toml(tmp_path / "robots" / "c.toml", urdf='"r.urdf"'))
    assert spec.urdf == urdf.resolve()


def test_arm_reach_above_the_kinematic_bound(tmp_path):
    folded = "[0.0, -1.9, 1.9, 0.0, 1.5708, 0.0]"  # the drive pose (home) within the radius
    spec = load_robot_spec(write_toml(tmp_path / "c.toml", arm_reach="1.5", home=folded))
    with pytest.raises(RobotError, match="exceeds the kinematic bound"):
        robot_params(spec)


def test_arm_reach_not_measured(tmp_path):
    folded = "[0.0, -1.9, 1.9, 0.0, 1.5708, 0.0]"  # the drive pose (home) within the radius
    spec = load_robot_spec(write_toml(tmp_path / "c.toml", arm_reach=None, home=folded))
    with pytest.raises(RobotError, match="arm_reach is not set"):
        robot_params(spec)


def test_movable_base_joint_is_refused(tmp_path):
    text = (DEFAULT_ROBOT.parent / "mm_ur5e.urdf").read_text()
    text = text.replace(
        '<joint name="front_left_wheel_joint" type="fixed">',
        '<joint name="front_left_wheel_joint" type="continuous"><axis xyz="0 1 0"/>',
    )
    urdf = tmp_path / "wheels.urdf"
    urdf.write_text(text)
    with pytest.raises(RobotError, match="front_left_wheel_joint"):
        load_robot_spec(write_toml(tmp_path / "c.toml", urdf=f'"{urdf}"'))


# ---------------------------------------------------------------------------- base pose convention


def test_base_pose_moves_the_camera_rigidly(robot):
    q = np.array([0.3, -1.4, 1.2, -0.5, 1.2, 0.4])
    p0, d0 = camera_pose(robot, q, [0.0, 0.0], 0.0)
    dx, dy, yaw = 2.0, -1.5, 0.7
    p1, d1 = camera_pose(robot, q, [dx, dy], yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(p1, R @ p0 + [dx, dy, 0.0], atol=1e-12)
    np.testing.assert_allclose(d1, R @ d0, atol=1e-12)
    assert p1[2] == pytest.approx(p0[2])
    np.testing.assert_allclose(base_transform([dx, dy], yaw)[:3, :3], R, atol=1e-15)


def test_yaw_quarter_turn_turns_forward_into_left(robot):
    _, d = camera_pose(robot, robot.home, [0.0, 0.0], 0.0)
    np.testing.assert_allclose(d, [1.0, 0.0, 0.0], atol=1e-4)  # home looks forward
    _, d = camera_pose(robot, robot.home, [0.0, 0.0], math.pi / 2)
    np.testing.assert_allclose(d, [0.0, 1.0, 0.0], atol=1e-4)


# ---------------------------------------------------------------------------- IK


def test_ik_recovers_a_known_configuration(robot):
    q_known = np.array([0.5, -1.2, 1.4, -0.8, 1.3, 0.2])
    base, yaw = [1.0, 2.0], -0.4
    p, d = camera_pose(robot, q_known, base, yaw)
    res = solve_ik(robot, base, yaw, p, d, np.random.default_rng(1))
    assert res.ok
    assert res.position_error_m < 1e-3 and res.angle_error_deg < 1.0
    p2, d2 = camera_pose(robot, res.q, base, yaw)  # trust no solver
    assert np.linalg.norm(p2 - p) < 1e-3
    assert angle_deg(d2, d) < 1.0
    assert np.all(res.q >= robot.lower) and np.all(res.q <= robot.upper)
    assert not res.q.flags.writeable


def test_ik_reaches_forward_kinematics_of_random_configurations(robot):
    rng = np.random.default_rng(7)
    solved = 0
    for _ in range(10):
        q = rng.uniform(-math.pi, math.pi, size=6)
        q[2] = rng.uniform(-2.8, 2.8)  # keep away from the straight elbow
        p, d = camera_pose(robot, q, [0.0, 0.0], 0.0)
        res = solve_ik(robot, [0.0, 0.0], 0.0, p, d, rng)
        if res.ok:
            p2, d2 = camera_pose(robot, res.q, [0.0, 0.0], 0.0)
            assert np.linalg.norm(p2 - p) < 1e-3 and angle_deg(d2, d) < 1.0
            solved += 1
    assert solved >= 9


def test_ik_roll_is_free_and_direction_need_not_be_unit(robot):
    target = np.array([0.6, -0.2, 0.9])
    res = solve_ik(robot, [0.0, 0.0], 0.0, target, [0.0, 0.0, 5.0], 0)
    assert res.ok
    p, d = camera_pose(robot, res.q, [0.0, 0.0], 0.0)
    np.testing.assert_allclose(d, [0.0, 0.0, 1.0], atol=0.02)


def test_ik_prefers_q_init(robot):
    q_a = np.array([0.2, -1.5, 1.6, -0.3, 1.4, 0.1])
    p, d = camera_pose(robot, q_a, [0.0, 0.0], 0.0)
    # a slightly different target from the previous viewpoint's configuration
    p_next = p + np.array([0.02, -0.01, 0.015])
    res = solve_ik(robot, [0.0, 0.0], 0.0, p_next, d, np.random.default_rng(0), q_init=q_a)
    assert res.ok and res.restarts_used == 0
    assert np.max(np.abs(res.q - q_a)) < 0.2


def test_unreachable_target_fails_without_exception(robot):
    res = solve_ik(
        robot, [0.0, 0.0], 0.0, [3.0, 0.0, 0.5], [1.0, 0.0, 0.0], np.random.default_rng(0)
    )
    assert not res.ok
    assert res.position_error_m > 1.5
    assert res.restarts_used == IKOptions().restarts + 0  # home seed + all restarts
    p, _ = camera_pose(robot, res.q, [0.0, 0.0], 0.0)
    assert np.linalg.norm(p - [3.0, 0.0, 0.5]) == pytest.approx(res.position_error_m)


def test_ik_accept_callback_can_refuse_every_answer(robot):
    p, d = camera_pose(robot, robot.home, [0.0, 0.0], 0.0)
    options = IKOptions(restarts=2)
    res = solve_ik(robot, [0.0, 0.0], 0.0, p, d, 0, options, accept=lambda q: False)
    assert not res.ok and res.rejected >= 1
    assert res.position_error_m < 1e-3  # the answer is still the accurate one


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"target_position": [1.0, 2.0]}, "target_position must have shape"),
        ({"target_position": [1.0, np.nan, 0.0]}, "target_position must be finite"),
        ({"target_direction": [0.0, 0.0, 0.0]}, "target_direction must be non-zero"),
        ({"base_xy": [0.0, 0.0, 0.0]}, "base_xy must have shape"),
        ({"yaw": float("inf")}, "yaw must be finite"),
        ({"rng": None}, "rng must be"),
        ({"q_init": [0.0] * 5}, "q_init must have shape"),
        ({"q_init": [0.0, 0.0, 4.0, 0.0, 0.0, 0.0]}, "elbow_joint"),
    ],
)
def test_ik_bad_input(robot, kwargs, message):
    args = {
        "base_xy": [0.0, 0.0],
        "yaw": 0.0,
        "target_position": [0.6, 0.0, 0.8],
        "target_direction": [1.0, 0.0, 0.0],
        "rng": 0,
    }
    args.update(kwargs)
    with pytest.raises(RobotError, match=message):
        solve_ik(robot, **args)


def test_bad_ik_options(robot):
    with pytest.raises(ConfigError, match="max_iterations"):
        solve_ik(robot, [0, 0], 0, [0.6, 0, 0.8], [1, 0, 0], 0, IKOptions(max_iterations=0))


# ---------------------------------------------------------------------------- collision


def link_centre(robot, q, link, base=(0.0, 0.0), yaw=0.0):
    meshes = [m for name, m in robot_meshes(robot, q, base, yaw) if name == link]
    return meshes[0].bounds.mean(axis=0)


def test_home_is_collision_free(robot):
    report = in_collision(robot, robot.home, [0.0, 0.0], 0.0)
    assert not report.collides and report.links == () and report.contacts == ()


def test_box_across_the_forearm_collides_and_far_away_does_not(robot):
    q = robot.home
    centre = link_centre(robot, q, "forearm_link")
    box = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    box.apply_translation(centre)
    report = in_collision(robot, q, [0.0, 0.0], 0.0, structure_bvh(box))
    assert report.collides and "forearm_link" in report.links
    assert ("forearm_link", "structure") in report.contacts

    box.apply_translation([5.0, 0.0, 0.0])
    report = in_collision(robot, q, [0.0, 0.0], 0.0, structure_bvh(box), distance=True)
    assert not report.collides
    assert 4.0 < report.min_distance < 5.0


def test_link_inside_a_closed_body_collides(robot):
    q = robot.home
    centre = link_centre(robot, q, "camera_link")
    box = trimesh.creation.box(extents=(0.3, 0.3, 0.3))  # contains the 0.1 x 0.04 x 0.03 camera
    box.apply_translation(centre)
    report = in_collision(robot, q, [0.0, 0.0], 0.0, structure_bvh(box))
    assert ("camera_link", "inside structure") in report.contacts
    assert ("camera_link", "structure") not in report.contacts  # no surface touches it

    # an open box (two adjacent sides removed: trimesh would fill a single quad hole) encloses
    # nothing
    open_box = box.copy()
    normals = open_box.face_normals
    open_box.update_faces((normals[:, 0] < 0.5) & (normals[:, 1] < 0.5))
    assert not open_box.is_watertight and len(open_box.faces) == 8
    report = in_collision(robot, q, [0.0, 0.0], 0.0, structure_bvh(open_box))
    assert ("camera_link", "inside structure") not in report.contacts


def test_robot_inside_a_huge_closed_body(robot):
    box = trimesh.creation.box(extents=(20.0, 20.0, 20.0))
    report = in_collision(robot, robot.home, [1.0, 1.0], 0.3, structure_bvh(box))
    assert report.collides
    assert set(report.links) == {s.link for s in robot.shapes}
    assert all(what == "inside structure" for _, what in report.contacts)


def test_margin_inflates_the_robot(robot):
    q = robot.home
    centre = link_centre(robot, q, "camera_link")
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    box.apply_translation(centre + [0.0, 0.0, 0.3])  # 0.3 m above the camera
    structure = structure_bvh(box)
    assert not in_collision(robot, q, [0.0, 0.0], 0.0, structure).collides
    assert in_collision(robot, q, [0.0, 0.0], 0.0, structure, margin=0.3).collides


def test_arm_below_the_floor_and_through_the_base(robot):
    # shoulder lift tilts the straight arm down: it passes through the base body to the floor
    q = np.zeros(6)
    for lift in (0.9, -0.9):
        q[1] = lift
        if camera_pose(robot, q, [0.0, 0.0], 0.0)[0][2] < 0:
            break
    report = in_collision(robot, q, [0.0, 0.0], 0.0)
    assert report.collides
    assert any(what == "floor" for _, what in report.contacts)
    assert not any(
        link.endswith("wheel_link") and what == "floor" for link, what in report.contacts
    )


def test_folded_arm_hits_the_base_body(robot):
    # the forearm folded down over the base body
    q = np.array([0.0, 0.3, 2.0, 0.0, 1.57, 0.0])
    report = in_collision(robot, q, [0.0, 0.0], 0.0)
    assert report.collides
    assert any(what == "base_link" for _, what in report.contacts)
    assert not in_collision(robot, q, [0.0, 0.0], 0.0, self_collision=False).collides


def test_base_in_collision(robot):
    wall = trimesh.creation.box(extents=(0.2, 4.0, 2.0))
    wall.apply_translation([0.495, 0.0, 1.0])  # its face at x = 0.395, the body's front at 0.4
    structure = structure_bvh(wall)
    report = base_in_collision(robot, [0.0, 0.0], 0.0, structure)
    assert report.collides and ("base_link", "structure") in report.contacts
    assert not base_in_collision(robot, [-0.2, 0.0], 0.0, structure).collides
    # turned by 90 degrees the wheels (y up to 0.39) face the wall
    assert not base_in_collision(robot, [0.0, 0.0], math.pi / 2, structure).collides
    assert base_in_collision(robot, [0.03, 0.0], math.pi / 2, structure).collides
    # a base standing inside a closed body collides although no surface touches it
    block = trimesh.creation.box(extents=(5.0, 5.0, 5.0))
    report = base_in_collision(robot, [0.0, 0.0], 0.0, structure_bvh(block))
    assert report.collides and ("base_link", "inside structure") in report.contacts
    assert "upper_arm_link" not in report.links  # the arm is not part of the base


def test_collision_bad_input(robot):
    with pytest.raises(MeshError):
        structure_bvh("not a mesh")
    with pytest.raises(RobotError, match="structure must be a Structure"):
        in_collision(robot, robot.home, [0, 0], 0, structure=trimesh.creation.box())
    with pytest.raises(RobotError, match="q must have shape"):
        in_collision(robot, np.zeros(5), [0, 0], 0)
    with pytest.raises(RobotError, match="margin must be >= 0"):
        in_collision(robot, robot.home, [0, 0], 0, margin=-0.1)
    with pytest.raises(RobotError, match="model must be a RobotModel"):
        camera_pose("robot", robot.home, [0, 0], 0)


# ---------------------------------------------------------------------------- URDF loading

_TINY = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base_link"/>
  <link name="arm_link">
    <collision><origin xyz="0 0 0.2"/><geometry>{geometry}</geometry></collision>
  </link>
  <link name="camera"/>
  <joint name="pan" type="revolute">
    <parent link="base_link"/><child link="arm_link"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/>{limit}
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="arm_link"/><child link="camera"/><origin xyz="0.3 0 0.2"/>
  </joint>
</robot>
"""


def tiny_robot(
    tmp_path: Path,
    geometry: str,
    limit: str = '<limit lower="-3" upper="3" effort="1" velocity="1"/>',
):
    urdf = tmp_path / "tiny.urdf"
    urdf.write_text(_TINY.format(geometry=geometry, limit=limit))
    return write_toml(
        tmp_path / "tiny.toml",
        urdf=f'"{urdf}"',
        camera_frame='"camera"',
        optical_axis='"x"',
        arm_joints='["pan"]',
        shoulder_frame=None,
        arm_reach=None,
    )


@pytest.mark.parametrize("suffix", ["stl", "obj"])
def test_collision_mesh_formats_relative_to_the_urdf(tmp_path, suffix):
    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.2, 0.3)).export(tmp_path / "meshes" / f"box.{suffix}")
    toml = tiny_robot(tmp_path, f'<mesh filename="meshes/box.{suffix}" scale="2 1 1"/>')
    model = RobotModel.from_spec(load_robot_spec(toml))
    (shape,) = model.shapes
    assert shape.kind == "mesh" and shape.link == "arm_link"
    np.testing.assert_allclose(np.ptp(shape.vertices, axis=0), [0.2, 0.2, 0.3], atol=1e-6)
    assert model.shoulder_position is None


def test_a_collision_mesh_is_its_convex_hull(tmp_path):
    """An L-shaped (concave) link mesh is taken as its hull: the body Bullet tests, containing
    the mesh."""
    (tmp_path / "meshes").mkdir()
    a = trimesh.creation.box(extents=(0.3, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.1, 0.3, 0.1))
    a.apply_translation((0.1, 0.0, 0.0))
    b.apply_translation((0.0, 0.1, 0.0))
    ell = trimesh.util.concatenate([a, b])
    ell.export(tmp_path / "meshes" / "ell.stl")
    toml = tiny_robot(tmp_path, '<mesh filename="meshes/ell.stl"/>')
    (shape,) = RobotModel.from_spec(load_robot_spec(toml)).shapes
    body = trimesh.Trimesh(shape.vertices, shape.faces)
    assert body.is_convex and body.is_volume
    assert body.volume == pytest.approx(ell.convex_hull.volume, rel=1e-6)  # STL: float32
    # the L (two 0.003 m^3 boxes overlapping by 0.001) holds 0.005 m^3; its hull, 0.1 m thick
    # over 0.3 x 0.3 m less a 0.2 x 0.2 m half-square corner, 0.007 m^3
    assert body.volume == pytest.approx(0.007, rel=1e-6)
    assert body.contains(ell.vertices * 0.999).all()


_NESTED = """<?xml version="1.0"?>
<robot name="nested">
  <link name="base_link">
    <collision><origin xyz="0 0 0.5"/><geometry><mesh filename="{cube}"/></geometry></collision>
  </link>
  <link name="upper"/>
  <link name="hand">
    <collision><geometry><mesh filename="{small}"/></geometry></collision>
  </link>
  <link name="camera"/>
  <joint name="pan" type="revolute">
    <parent link="base_link"/><child link="upper"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="tilt" type="revolute">
    <parent link="upper"/><child link="hand"/><origin xyz="{x} 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="hand"/><child link="camera"/><origin xyz="0.05 0 0"/>
  </joint>
</robot>
"""


def test_a_link_wholly_inside_another_links_hull_collides(tmp_path):
    """Self-collision takes hulls as solids: a small link inside the base's hull, no surfaces
    crossing, collides (surface-against-surface it would not)."""
    cube, small = tmp_path / "cube.stl", tmp_path / "small.stl"
    trimesh.creation.box(extents=(0.8, 0.8, 0.8)).export(cube)
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(small)

    def robot(x):
        urdf = tmp_path / f"nested{x}.urdf"
        urdf.write_text(_NESTED.format(cube=cube, small=small, x=x))
        return write_toml(
            tmp_path / f"nested{x}.toml", urdf=f'"{urdf}"', camera_frame='"camera"',
            optical_axis='"x"', arm_joints='["pan", "tilt"]', shoulder_frame=None,
            arm_reach=None, home="[0.0, 0.0]", drive_pose="[0.0, 0.0]", radius="1.0",
            body_height="1.0",
        )  # fmt: skip

    with pytest.raises(
        RobotError, match="pose collides: (hand with base_link|base_link with hand)"
    ):
        RobotModel.from_spec(load_robot_spec(robot(0.1)))  # the hand 0.1 m off the axis, inside
    model = RobotModel.from_spec(load_robot_spec(robot(0.1)), check_home=False)
    assert in_collision(model, model.home, [0.0, 0.0], 0.0).collides
    clear = RobotModel.from_spec(load_robot_spec(robot(0.7)))  # the hand outside the cube
    assert not in_collision(clear, clear.home, [0.0, 0.0], 0.0).collides


@pytest.mark.parametrize(
    "filename, message",
    [
        ("meshes/missing.stl", "collision mesh of link 'arm_link' not found: meshes/missing.stl"),
        ("package://nowhere_pkg/box.stl", "package 'nowhere_pkg' not found"),
        ("http://example.com/box.stl", "only package://, file:// and plain paths"),
    ],
)
def test_missing_collision_mesh(tmp_path, filename, message):
    toml = tiny_robot(tmp_path, f'<mesh filename="{filename}"/>')
    with pytest.raises(RobotError, match=re.escape(message)):
        RobotModel.from_spec(load_robot_spec(toml))


def test_pinocchio_messages_become_one_error_line(tmp_path, capfd):
    # urdfdom prints multi-line errors on file descriptor 2 itself: they must not reach it
    toml = tiny_robot(tmp_path, '<box size="0.1 0.1 0.1"/>', limit="")
    capfd.readouterr()
    with pytest.raises(RobotError) as info:
        RobotModel.from_spec(load_robot_spec(toml))
    message = str(info.value)
    assert "Joint [pan] is of type REVOLUTE but it does not specify limits" in message
    assert "\n" not in message
    assert capfd.readouterr().err == ""


def test_no_shoulder_frame_means_no_reach_sphere(tmp_path):
    toml = tiny_robot(tmp_path, '<box size="0.1 0.1 0.1"/>')
    spec = load_robot_spec(toml)
    model = RobotModel.from_spec(spec)
    with pytest.raises(RobotError, match="no shoulder_frame"):
        kinematic_reach(model)
    with pytest.raises(RobotError, match="shoulder_frame is not set"):
        robot_params(spec, model)


def test_kinematic_bound_counts_prismatic_travel(tmp_path):
    text = _TINY.format(
        geometry='<box size="0.1 0.1 0.1"/>',
        limit='<limit lower="0" upper="0.4" effort="1" velocity="1"/>',
    )
    urdf = tmp_path / "lift.urdf"
    urdf.write_text(text.replace('type="revolute"', 'type="prismatic"'))
    toml = write_toml(
        tmp_path / "lift.toml", urdf=f'"{urdf}"', camera_frame='"camera"', optical_axis='"x"',
        arm_joints='["pan"]', shoulder_frame='"base_link"', arm_reach=None,
    )  # fmt: skip
    model = RobotModel.from_spec(load_robot_spec(toml))
    # base -> joint origin 0.5, + travel 0.4, + camera offset |(0.3, 0, 0.2)|
    assert kinematic_reach(model) == pytest.approx(0.5 + 0.4 + math.hypot(0.3, 0.2))
    top = model.configuration([0.4])
    p, _ = camera_pose(model, top, [0.0, 0.0], 0.0)
    np.testing.assert_allclose(p, [0.3, 0.0, 1.1], atol=1e-12)
