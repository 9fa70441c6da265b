"""The capability map (optcover.reach) and its batched forward kinematics."""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import pinocchio as pin
import pytest

from optcover.config.stages import CapabilityMapOptions
from optcover.errors import ConfigError, RobotError
from optcover.reach.build import base_boxes, build_auto, build_samples, capability_map
from optcover.reach.capmap import CapabilityMap
from optcover.reach.chain_fk import ChainKinematics
from optcover.robot import RobotModel, camera_pose, load_robot_spec

SMALL = CapabilityMapOptions(samples=100_000, erode=0, seed=3)

# A chain with every supported joint type: continuous about an unaligned axis and about y
# (nq > nv), prismatic along x and along an unaligned axis, revolute about x and unaligned.
ALL_JOINTS_URDF = """<robot name="all_joints">
  <link name="l0"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>
  <link name="l5"/><link name="l6"/><link name="cam"/>
  <joint name="c_unaligned" type="continuous"><parent link="l0"/><child link="l1"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 0.2 0.1"/><axis xyz="0.6 0.8 0"/></joint>
  <joint name="p_unaligned" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.1"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.2" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="c_y" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.2 0.1" rpy="0 0.2 0"/><axis xyz="0 1 0"/></joint>
  <joint name="r_unaligned" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0.2 0 0.1" rpy="1 0 0"/><axis xyz="0 0.6 -0.8"/>
    <limit lower="-1" upper="2" effort="1" velocity="1"/></joint>
  <joint name="p_x" type="prismatic"><parent link="l4"/><child link="l5"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.3" effort="1" velocity="1"/></joint>
  <joint name="r_x" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0.2"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="cam_joint" type="fixed"><parent link="l6"/><child link="cam"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.1 0.2 0.3"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_spec()


@pytest.fixture(scope="module")
def small_map(robot, tmp_path_factory):
    return capability_map(robot, SMALL, cache_dir=tmp_path_factory.mktemp("capmap"))


def _robot_variant(tmp_path, old: str, new: str) -> RobotModel:
    """The bundled robot with the first occurrence of ``old`` in its URDF replaced."""
    spec = load_robot_spec()
    text = spec.urdf.read_text()
    assert old in text
    urdf = tmp_path / "variant.urdf"
    urdf.write_text(text.replace(old, new, 1))
    return RobotModel.from_spec(dataclasses.replace(spec, urdf=urdf))


# --------------------------------------------------------------------------------------------
# Batched forward kinematics
# --------------------------------------------------------------------------------------------


def _check_fk_against_pinocchio(model, frame_id, n=40, seed=0):
    kin = ChainKinematics(model, frame_id)
    q = kin.sample(np.random.default_rng(seed), n)
    origins, R, p = kin.forward(q)
    data = model.createData()
    for i in range(n):
        pin.framesForwardKinematics(model, data, q[i])
        M = data.oMf[frame_id]
        np.testing.assert_allclose(p[i], M.translation, atol=1e-12)
        np.testing.assert_allclose(R[i], M.rotation, atol=1e-12)
        for k, j in enumerate(kin.joints):
            np.testing.assert_allclose(origins[i, k], data.oMi[j].translation, atol=1e-12)
    return kin, q


def test_batched_fk_matches_pinocchio_on_the_bundled_robot(robot):
    kin, q = _check_fk_against_pinocchio(robot.model, robot.camera_frame_id)
    assert kin.names == robot.joint_names
    assert np.all((q >= robot.lower) & (q <= robot.upper))


def test_batched_fk_matches_pinocchio_on_every_supported_joint_type():
    model = pin.buildModelFromXML(ALL_JOINTS_URDF)
    assert model.nq == model.nv + 2  # two continuous joints: (cos, sin) each
    kin, q = _check_fk_against_pinocchio(model, model.getFrameId("cam"))
    assert kin.kinds == (
        "continuous",
        "prismatic",
        "continuous",
        "revolute",
        "prismatic",
        "revolute",
    )
    # continuous joints are sampled as unit (cos, sin) pairs
    np.testing.assert_allclose(np.hypot(q[:, 0], q[:, 1]), 1.0)
    assert kin.yaw_invariant() is False  # its first revolute joint is not vertical


def test_unsupported_joint_is_refused_by_name():
    urdf = """<robot name="p"><link name="a"/><link name="b"/>
      <joint name="slider_plane" type="planar"><parent link="a"/><child link="b"/>
        <axis xyz="0 0 1"/></joint></robot>"""
    model = pin.buildModelFromXML(urdf)
    with pytest.raises(RobotError, match="slider_plane"):
        ChainKinematics(model, model.getFrameId("b"))


def test_base_boxes_of_the_bundled_robot(robot):
    boxes = base_boxes(robot)
    assert boxes.shape == (7, 2, 3)  # body, pedestal, four wheels, arm base
    body = [[-0.4, -0.28, 0.05], [0.4, 0.28, 0.25]]
    wheel = [[0.135, 0.29, 0.0], [0.385, 0.39, 0.25]]  # r 0.125, width 0.1 at (0.26, 0.34)
    for expected in (body, wheel):
        assert np.min(np.abs(boxes - np.array(expected)).max(axis=(1, 2))) < 1e-12


# --------------------------------------------------------------------------------------------
# Yaw dependence
# --------------------------------------------------------------------------------------------


def test_bundled_robot_is_yaw_invariant_and_its_kinematics_agree(robot, small_map):
    assert small_map.yaw_invariant
    assert len(small_map.shape) == 4
    # the premise, numerically: turning the pan joint turns the camera about the base's z axis
    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    q = kin.sample(np.random.default_rng(1), 200)
    alpha = np.random.default_rng(2).uniform(-1.0, 1.0, 200)
    turned = q.copy()
    turned[:, 0] = q[:, 0] + alpha  # pan limits are +-2 pi, q[:, 0] lies in them
    turned[:, 0] = np.where(np.abs(turned[:, 0]) > 2 * math.pi, q[:, 0] - alpha, turned[:, 0])
    alpha = turned[:, 0] - q[:, 0]
    _, R0, p0 = kin.forward(q)
    _, R1, p1 = kin.forward(turned)
    c, s = np.cos(alpha), np.sin(alpha)
    Rz = np.zeros((200, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1
    np.testing.assert_allclose(p1, np.einsum("nij,nj->ni", Rz, p0), atol=1e-12)
    np.testing.assert_allclose(R1, Rz @ R0, atol=1e-12)


def test_samples_rotated_about_z_land_in_occupied_cells(robot, small_map):
    _, _, p, d = next(build_samples(robot, SMALL))
    p, d = p[:3000], d[:3000]
    n = len(p)
    rng = np.random.default_rng(5)
    yaw = rng.uniform(-math.pi, math.pi, n)
    xy = rng.uniform(-5, 5, (n, 2))
    c, s = np.cos(yaw), np.sin(yaw)
    pw = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]])
    pw[:, :2] += xy
    dw = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]])
    # each sample from a base at its own random (x, y, yaw): all in the map ...
    assert small_map.reaches(xy, yaw, pw, dw).all()
    # ... and from the base turned by another random angle too (the map ignores the bearing),
    # except where the turned camera would be inside the (rectangular) base body
    turn = rng.uniform(-math.pi, math.pi, n)
    ok = small_map.reaches(xy, yaw + turn, pw, dw)
    ct, st = np.cos(-turn), np.sin(-turn)
    q_b = np.column_stack([ct * p[:, 0] - st * p[:, 1], st * p[:, 0] + ct * p[:, 1], p[:, 2]])
    in_body = np.zeros(n, dtype=bool)
    for lo, hi in base_boxes(robot):
        in_body |= np.all((q_b > lo) & (q_b < hi), axis=1)
    assert ok[~in_body].all()
    assert not ok[in_body].any()


def test_off_centre_arm_or_limited_pan_makes_the_map_yaw_dependent(tmp_path):
    mount = '<origin xyz="0 0 0.3375" rpy="0 0 0"/>'
    off = _robot_variant(tmp_path, mount, '<origin xyz="0.094 0 0.3375" rpy="0 0 0"/>')
    assert ChainKinematics(off.model, off.camera_frame_id).yaw_invariant() is False
    pan = 'lower="-6.283185307179586" upper="6.283185307179586" effort="150.0"'
    limited = _robot_variant(tmp_path, pan, 'lower="0" upper="2.75" effort="150.0"')
    assert ChainKinematics(limited.model, limited.camera_frame_id).yaw_invariant() is False
    full = _robot_variant(tmp_path, pan, 'lower="-3.15" upper="3.15" effort="150.0"')
    assert ChainKinematics(full.model, full.camera_frame_id).yaw_invariant() is True


def test_yaw_dependent_map_knows_the_bearing(tmp_path):
    pan = 'lower="-6.283185307179586" upper="6.283185307179586" effort="150.0"'
    robot = _robot_variant(tmp_path, pan, 'lower="0" upper="0.2" effort="150.0"')
    options = dataclasses.replace(SMALL, samples=50_000)
    cmap = capability_map(robot, options, cache_dir=tmp_path / "cache")
    assert not cmap.yaw_invariant and len(cmap.shape) == 5
    _, _, p, d = next(build_samples(robot, options))
    n = len(p)
    assert cmap.reaches(np.zeros((n, 2)), np.zeros(n), p, d).all()
    # far cameras lie at bearings within about 40 degrees of 0 or of 180 (the pan turns 0..0.2
    # rad; the shoulder lift can flip the arm over): turned by 90 degrees, none is in reach
    far = np.hypot(p[:, 0], p[:, 1]) > 0.7
    assert far.sum() > 1000
    zeros = np.zeros((far.sum(), 2))
    for turn in (math.pi / 2, -math.pi / 2):
        yaw = np.full(far.sum(), turn)
        assert not cmap.reaches(zeros, yaw, p[far], d[far]).any()


# --------------------------------------------------------------------------------------------
# reaches(): known answers
# --------------------------------------------------------------------------------------------


def test_fk_poses_of_valid_configurations_are_reached(robot, small_map):
    _, q, _, _ = next(build_samples(robot, SMALL))
    rng = np.random.default_rng(11)
    picks = rng.choice(len(q), 300, replace=False)
    xy = rng.uniform(-3, 3, (300, 2))
    yaw = rng.uniform(-4, 4, 300)
    poses = [camera_pose(robot, q[i], xy[k], yaw[k]) for k, i in enumerate(picks)]
    p = np.array([a for a, _ in poses])
    d = np.array([b for _, b in poses])
    assert small_map.reaches(xy, yaw, p, d).all()
    # the home pose (well inside the workspace) survives erosion
    p0, d0 = camera_pose(robot, robot.home, (1.0, 2.0), 0.7)
    assert small_map.eroded(1).reaches([[1.0, 2.0]], [0.7], [p0], [d0]).all()


def test_far_low_and_in_body_cameras_are_not_reached(small_map):
    xy = np.zeros((4, 2))
    yaw = np.zeros(4)
    p = np.array(
        [
            [3.0, 0.0, 0.5],  # 3 m away
            [0.0, 3.0, 0.5],
            [0.6, 0.0, -0.1],  # under the floor
            [0.3, 0.0, 0.15],  # inside the base body
        ]
    )
    d = np.tile([0.0, 0.0, -1.0], (4, 1))
    assert not small_map.reaches(xy, yaw, p, d).any()
    assert small_map.max_radius < 1.1
    lo, hi = small_map.z_range
    assert 0 <= lo < 0.2 and 1.3 < hi < 1.7


def test_erosion_shrinks_the_map(small_map):
    e1, e2 = small_map.eroded(1), small_map.eroded(2)
    assert np.all(e2.occupancy <= e1.occupancy) and np.all(e1.occupancy <= small_map.occupancy)
    assert e2.occupied_fraction < e1.occupied_fraction < small_map.occupied_fraction
    assert e1.max_radius <= small_map.max_radius - small_map.options.r_step + 1e-12
    assert e1.key != small_map.key


def test_reaches_refuses_bad_input(small_map):
    with pytest.raises(ConfigError, match="positions"):
        small_map.reaches([[0, 0]], [0], [[0, 0]], [[0, 0, 1]])
    with pytest.raises(ConfigError, match="non-zero"):
        small_map.reaches([[0, 0]], [0], [[0.5, 0, 0.5]], [[0, 0, 0]])
    with pytest.raises(ConfigError, match="same length"):
        small_map.reaches([[0, 0]], [0], [[0.5, 0, 0.5]] * 2, [[0, 0, 1]] * 2)


# --------------------------------------------------------------------------------------------
# Files and cache
# --------------------------------------------------------------------------------------------


def test_save_load_round_trip(small_map, tmp_path):
    path = tmp_path / "m.npz"
    small_map.save(path)
    back = CapabilityMap.load(path)
    assert back.key == small_map.key and back.shape == small_map.shape
    assert back.options == small_map.options and back.yaw_invariant == small_map.yaw_invariant
    np.testing.assert_array_equal(back.occupancy, small_map.occupancy)
    assert back.max_radius == small_map.max_radius and back.z_range == small_map.z_range
    assert "CapabilityMap(" in repr(back)


def test_load_refuses_a_file_that_is_not_a_map(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="not a capability map"):
        CapabilityMap.load(bad)


def test_cache_hit_does_not_rebuild_and_key_follows_the_urdf(robot, tmp_path):
    calls = []
    options = dataclasses.replace(SMALL, samples=30_000)
    first = capability_map(robot, options, tmp_path, progress=lambda d, t: calls.append((d, t)))
    assert calls and calls[-1] == (30_000, 30_000)
    calls.clear()
    second = capability_map(robot, options, tmp_path, progress=lambda d, t: calls.append((d, t)))
    assert not calls and second.key == first.key
    np.testing.assert_array_equal(second.occupancy, first.occupancy)
    # another erosion reuses the cached build
    assert capability_map(robot, dataclasses.replace(options, erode=1), tmp_path).key != first.key
    assert len(list(tmp_path.glob("*.npz"))) == 1
    # the same kinematics from a URDF whose content differs (a comment): a new key
    variant = _robot_variant(tmp_path, "<robot name", "<!-- changed -->\n<robot name")
    third = capability_map(variant, options, tmp_path, progress=lambda d, t: calls.append(d))
    assert calls and third.key != first.key
    assert len(list(tmp_path.glob("*.npz"))) == 2


def test_corrupt_cache_file_is_rebuilt_with_a_warning(robot, tmp_path, caplog):
    options = dataclasses.replace(SMALL, samples=20_000)
    first = capability_map(robot, options, tmp_path)
    (path,) = tmp_path.glob("*.npz")
    path.write_bytes(b"garbage")
    calls = []
    with caplog.at_level(logging.WARNING, logger="optcover.reach"):
        again = capability_map(robot, options, tmp_path, progress=lambda d, t: calls.append(d))
    assert calls and "rebuilding" in caplog.text
    np.testing.assert_array_equal(again.occupancy, first.occupancy)
    CapabilityMap.load(path)  # rewritten


@pytest.mark.parametrize(
    "field, value",
    [
        ("samples", 0),
        ("samples", 1.5),
        ("r_step", 0.0),
        ("z_step", -0.04),
        ("angle_step_deg", float("nan")),
        ("angle_step_deg", 120.0),
        ("yaw_step_deg", 0),
        ("erode", -1),
        ("erode", True),
        ("seed", -3),
    ],
)
def test_invalid_options_are_refused_naming_the_field(robot, tmp_path, field, value):
    options = dataclasses.replace(CapabilityMapOptions(), **{field: value})
    with pytest.raises(ConfigError, match=field):
        capability_map(robot, options, tmp_path)


def test_sampled_poses_are_reached_and_far_ones_fail_after_erosion(small_map):
    rng = np.random.default_rng(4)
    for cmap in (small_map, small_map.eroded(1)):
        p, d = cmap.sample_poses(rng, 2000)
        assert p.shape == d.shape == (2000, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
        assert cmap.reaches(np.zeros((2000, 2)), np.zeros(2000), p, d).all()
    # poses of the outermost shell of the un-eroded map are outside the eroded one
    p, d = small_map.sample_poses(rng, 4000)
    shell = np.hypot(p[:, 0], p[:, 1]) > small_map.max_radius - small_map.options.r_step
    assert shell.any()
    eroded = small_map.eroded(1)
    assert not eroded.reaches(
        np.zeros((shell.sum(), 2)), np.zeros(shell.sum()), p[shell], d[shell]
    ).any()


def test_sample_poses_within_a_mask(small_map):
    shape = small_map.shape
    mask = np.zeros(shape, dtype=bool)
    mask[: shape[0] // 2] = True  # the inner half in r
    p, _ = small_map.sample_poses(np.random.default_rng(0), 500, within=mask)
    assert np.hypot(p[:, 0], p[:, 1]).max() <= shape[0] // 2 * small_map.options.r_step
    with pytest.raises(ConfigError, match="within"):
        small_map.sample_poses(np.random.default_rng(0), 5, within=np.ones(3, dtype=bool))
    with pytest.raises(ConfigError, match="no occupied cell"):
        small_map.sample_poses(np.random.default_rng(0), 5, within=np.zeros(shape, dtype=bool))


def test_reach_bound_contains_every_sample(robot):
    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    _, _, p = kin.forward(kin.sample(np.random.default_rng(0), 20_000))
    assert np.linalg.norm(p, axis=1).max() <= kin.reach_bound()
    # UR5e links plus the 0.5 m shoulder height and the camera offset
    assert kin.reach_bound() == pytest.approx(
        0.5 + 0.425 + math.hypot(0.3922, 0.1333) + 0.0997 + 0.0996 + 0.035, abs=1e-6
    )


def test_reach_matrix_of_a_multi_yaw_grid_agrees_with_reaches_pair_by_pair(tmp_path):
    from optcover.floorspace.grid import BaseGrid
    from optcover.views.pool_reach import reach_matrix

    pan = 'lower="-6.283185307179586" upper="6.283185307179586" effort="150.0"'
    robot = _robot_variant(tmp_path, pan, 'lower="0" upper="2.75" effort="150.0"')
    options = dataclasses.replace(SMALL, samples=50_000)
    cmap = capability_map(robot, options, cache_dir=tmp_path / "cache")
    assert not cmap.yaw_invariant
    rng = np.random.default_rng(11)
    cells, k = rng.uniform(-1, 1, (30, 2)), 6
    yaws = 2 * np.pi * np.arange(k) / k
    grid = BaseGrid(
        xy=np.repeat(cells, k, axis=0), yaw=np.tile(yaws, 30), cell=np.repeat(np.arange(30), k),
        clearance=np.ones(30 * k), step=0.1, yaw_dependent=True,
    )  # fmt: skip
    # camera poses the arm reaches from cells at random yaws, and random ones
    p, d = cmap.sample_poses(rng, 200)
    base = rng.integers(30, size=200)
    turn = rng.uniform(-np.pi, np.pi, 200)
    c, s = np.cos(turn), np.sin(turn)
    pw = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]])
    pw[:, :2] += cells[base]
    dw = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]])
    pw = np.vstack([pw, rng.uniform([-1.5, -1.5, 0], [1.5, 1.5, 1.5], (200, 3))])
    dw = np.vstack([dw, rng.normal(size=(200, 3))])
    got = reach_matrix(grid, cmap, pw, dw).toarray()
    rows, cols = np.divmod(np.arange(len(pw) * len(grid)), len(grid))
    # each pair in its base's frame (turned here), from a base at the origin with yaw 0
    c, s = np.cos(grid.yaw[cols]), np.sin(grid.yaw[cols])
    rel = pw[rows, :2] - grid.xy[cols]
    p_b = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])
    d = dw[rows]
    d_b = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    p_b = np.column_stack([p_b, pw[rows, 2]])
    want = cmap.reaches(np.zeros((len(rows), 2)), np.zeros(len(rows)), p_b, d_b)
    np.testing.assert_array_equal(got, want.reshape(len(pw), len(grid)))
    assert 0 < got.sum() < got.size  # some pairs reached, not all
    # the same answers from a grid whose layout is not cell-major
    order = rng.permutation(len(grid))
    shuffled = BaseGrid(
        grid.xy[order], grid.yaw[order], grid.cell[order], grid.clearance[order], 0.1, True
    )
    assert shuffled.cell_yaws() is None
    np.testing.assert_array_equal(reach_matrix(shuffled, cmap, pw, dw).toarray(), got[:, order])


def test_cell_index_groups_poses_the_map_cannot_tell_apart(small_map):
    # a pose, the same pose 1 mm off, and the same pose relative to a base moved and turned:
    # one cell; a pose 0.3 m further out: another; a pose beyond the grid: -1
    p = np.array([[0.5, 0.1, 1.0]])
    d = np.array([[1.0, 0.0, 0.0]])
    here = small_map.cell_index(np.zeros((1, 2)), np.zeros(1), p, d)
    near = small_map.cell_index(np.zeros((1, 2)), np.zeros(1), p + 1e-3, d)
    yaw = 0.7
    turn = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    )
    base = np.array([[2.0, -1.0]])
    moved = small_map.cell_index(base, np.array([yaw]), p @ turn.T + [2.0, -1.0, 0.0], d @ turn.T)
    far = small_map.cell_index(np.zeros((1, 2)), np.zeros(1), p + [0.3, 0.0, 0.0], d)
    out = small_map.cell_index(np.zeros((1, 2)), np.zeros(1), np.array([[50.0, 0, 1.0]]), d)
    assert here[0] >= 0 and here[0] == near[0] == moved[0]
    assert far[0] != here[0] and out[0] == -1
    # the index is the cell whose occupancy reaches() reads
    assert (
        small_map.occupancy.reshape(-1)[here[0]]
        == small_map.reaches(np.zeros((1, 2)), np.zeros(1), p, d)[0]
    )


@pytest.mark.parametrize("toml", [None, "tiago.toml", "pr2.toml"])
def test_chain_joint_frames_are_pinocchios(toml):
    """The batch FK of every chain joint's frame equals Pinocchio's oMi (revolute, prismatic
    and continuous joints; the bundled arm, TIAGo's torso lift, PR2's continuous wrist)."""
    from pathlib import Path

    robots = Path(__file__).resolve().parent.parent / "data" / "robots"
    spec = None if toml is None else load_robot_spec(robots / toml)
    robot = RobotModel.from_spec(spec, check_home=False)
    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    q = kin.sample(np.random.default_rng(3), 20)
    frames = kin.joint_frames(q)
    data = robot.model.createData()
    for s in range(len(q)):
        pin.forwardKinematics(robot.model, data, q[s])
        for k, j in enumerate(kin.joints):
            assert np.allclose(frames[s, k], data.oMi[j].homogeneous, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# samples = "auto"

# a coarse grid: it converges within a few doublings
AUTO = dataclasses.replace(SMALL, samples="auto", angle_step_deg=30.0, r_step=0.08, z_step=0.08)


def test_auto_samples_give_the_map_of_the_count_they_choose(robot, tmp_path):
    # doubling from 20k until the occupied cells grow by < 30 %: the map is the one a build of that
    # many samples gives at once (the same random stream), its growth the one of those two maps
    built, record = build_auto(robot, AUTO, start=20_000, growth_below=0.3, most=10**7)
    n = record["samples"]
    assert built.options.samples == n and n >= 20_000 and (n // 20_000) & (n // 20_000 - 1) == 0
    direct = capability_map(robot, dataclasses.replace(AUTO, samples=n), cache_dir=tmp_path)
    assert built.key == direct.key and np.array_equal(built.occupancy, direct.occupancy)
    half = build_auto(robot, AUTO, start=n // 2, growth_below=10.0)[0]  # stops at once
    cells, half_cells = built.occupancy.sum(), half.occupancy.sum()
    assert record["growth"] == pytest.approx((cells - half_cells) / half_cells)
    assert record["converged"] and record["growth"] < 0.3
    if n > 20_000:  # the count before it had not converged
        before = build_auto(robot, AUTO, start=n // 2, growth_below=10.0)[1]
        assert before["growth"] >= 0.3


def test_auto_samples_stop_at_their_cap_and_say_so(robot, caplog):
    with caplog.at_level(logging.WARNING, logger="optcover.reach.build"):
        built, record = build_auto(robot, AUTO, start=10_000, growth_below=0.0, most=40_000)
    assert record["samples"] == 40_000 and not record["converged"]
    assert "still grew" in caplog.text


def test_auto_samples_are_cached_with_the_map(robot, tmp_path):
    first = capability_map(robot, AUTO, cache_dir=tmp_path)
    assert first.auto["samples"] == first.options.samples
    assert len(list(tmp_path.glob("capmap-auto-*.json"))) == 1
    again = capability_map(robot, AUTO, cache_dir=tmp_path)  # the index, then the map's file
    assert again.key == first.key and again.auto == first.auto
    explicit = capability_map(
        robot, dataclasses.replace(AUTO, samples=first.options.samples), cache_dir=tmp_path
    )
    assert explicit.key == first.key and len(list(tmp_path.glob("capmap-*.npz"))) == 1


# --------------------------------------------------------------------------------------------
# The self-collision screen
# --------------------------------------------------------------------------------------------


def test_the_self_screen_never_clears_a_colliding_configuration(robot):
    """Against the exact check (python-fcl on the shapes, the floor and the robot itself): a
    configuration the screen clears is free; most free ones are cleared; and it refuses the arm
    folded into the base (found by the exact check, its contacts naming the base)."""
    from optcover.robot import in_collision
    from optcover.robot.capsules import SelfScreen

    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    q = kin.sample(np.random.default_rng(4), 3000)
    clear = SelfScreen(robot)(q)
    free = np.array([not in_collision(robot, v, (0.0, 0.0), 0.0).collides for v in q])
    assert not (clear & ~free).any()
    assert clear.sum() >= 0.85 * free.sum() and clear.any() and not free.all()
    base = {s.link for s in robot.shapes if s.joint == 0}
    folded = [
        k
        for k, v in enumerate(q)
        if any(b in base for _, b in in_collision(robot, v, (0.0, 0.0), 0.0).contacts)
    ]
    assert folded and not clear[folded].any()


def test_the_screened_map_is_the_map_of_the_samples_the_screen_clears(robot, tmp_path):
    """Screening skips the samples of cells already hit (and all but one sample per cell first):
    the cells are those of every cleared sample all the same; and the screened map lies inside
    the unscreened one."""
    from optcover.reach.build import _camera_poses, _chunk_cells, _grid
    from optcover.robot.capsules import SelfScreen

    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    grid, boxes = _grid(robot, SMALL), base_boxes(robot)
    rng = np.random.default_rng(9)
    moving = kin.moving_origins(rng)
    q = kin.sample(rng, 40_000)
    screen = SelfScreen(robot)
    args = (kin, boxes, moving, robot.axis_index, robot.axis_sign, grid)
    every, kept = _chunk_cells(*args, q)
    screened, kept2 = _chunk_cells(*args, q, screen)
    assert kept == kept2 and len(screened) < len(every)
    # brute force: every kept sample screened, its cell binned
    keep, p, d = _camera_poses(kin, boxes, moving, robot.axis_index, robot.axis_sign, q)
    ok = screen(q[keep])
    _, index = grid.cells(p[ok], d[ok])
    assert np.array_equal(screened, np.unique(np.ravel_multi_index(index, grid.shape)))
    # with cells already occupied: the union is the same
    occ = np.zeros(grid.shape, dtype=bool)
    occ.flat[screened[::3]] = True
    again, _ = _chunk_cells(*args, q, screen, occ)
    assert np.array_equal(np.union1d(again, screened[::3]), screened)
    # the screened map inside the unscreened one
    on = capability_map(robot, SMALL, cache_dir=tmp_path)
    off = capability_map(robot, dataclasses.replace(SMALL, self_clear=False), cache_dir=tmp_path)
    assert on.key != off.key
    assert not (on.occupancy & ~off.occupancy).any() and on.occupancy.sum() < off.occupancy.sum()
