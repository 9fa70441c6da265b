"""Real robots from their stock URDFs (example-robot-data): TIAGo and PR2 with data/robots/*.toml.

Loading (package:// URIs, DAE meshes, locked joints, continuous joints), every robot config error
as one RobotError line (and exit 2 on the command line), IK through continuous joints checked by
FK, the full URDF configuration against ``pinocchio.buildModelFromUrdf``, SRDF and ignored pairs,
and the checker's independent collision re-check against ours.
"""

from __future__ import annotations

import importlib.metadata
import math
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from optcover.errors import RobotError
from optcover.robot import (
    ROBOTS_DIR,
    RobotModel,
    camera_pose,
    in_collision,
    load_robot_spec,
    solve_ik,
    structure_bvh,
)

try:
    importlib.metadata.distribution("example-robot-data")
except importlib.metadata.PackageNotFoundError:  # pragma: no cover - it is in the test extra
    pytest.skip("example-robot-data is not installed", allow_module_level=True)

TIAGO = ROBOTS_DIR / "tiago.toml"
PR2 = ROBOTS_DIR / "pr2.toml"


@pytest.fixture(scope="module")
def tiago():
    return RobotModel.from_spec(load_robot_spec(TIAGO))


@pytest.fixture(scope="module")
def pr2():
    return RobotModel.from_spec(load_robot_spec(PR2))


def angle_deg(a, b):
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), float(np.dot(a, b))))


def edited(src: Path, dst: Path, *changes: tuple[str, str]) -> Path:
    """A copy of the config ``src`` with regex substitutions (each must match)."""
    text = src.read_text()
    for pattern, repl in changes:
        text, n = re.subn(pattern, repl, text, flags=re.M)
        assert n, pattern
    dst.write_text(text)
    return dst


# ---------------------------------------------------------------------------- loading


def test_tiago_loads_from_the_stock_urdf(tiago):
    spec = tiago.spec
    assert spec.urdf.name == "tiago_no_hand.urdf" and "example-robot-data" in str(spec.urdf)
    assert tiago.joint_names == spec.arm_joints  # torso lift + 7 arm joints, in tree order
    assert tiago.nq == tiago.nv == 8
    assert tiago.full_model.nq == 14  # two continuous wheels, locked
    kinds = {s.link: s.kind for s in tiago.shapes}
    assert kinds["arm_1_link"] == "mesh" and kinds["base_link"] == "mesh"  # .dae and .stl
    assert kinds["wheel_left_link"] == "cylinder"
    # locked links move with their parent: head on the torso lift, wheels on the base
    by_link = {s.link: s.joint for s in tiago.shapes}
    torso = tiago.model.getJointId("torso_lift_joint")
    assert by_link["head_2_link"] == torso and by_link["wheel_left_link"] == 0
    assert not in_collision(tiago, tiago.home, [0.0, 0.0], 0.0).collides
    p, d = camera_pose(tiago, tiago.home, [0.0, 0.0], 0.0)
    assert p[0] > 0.5 and 0.8 < p[2] < 1.3 and d[0] > 0.9  # ahead, looking forward


def test_tiago_optical_axis_points_out_of_the_flange(tiago):
    import pinocchio as pin

    rng = np.random.default_rng(0)
    for _ in range(5):
        q = tiago.random_configuration(rng)
        pin.framesForwardKinematics(tiago.model, tiago.data, q)
        flange = tiago.data.oMf[tiago.model.getFrameId("arm_7_link")].translation
        p, d = camera_pose(tiago, q, [0.0, 0.0], 0.0)
        assert angle_deg(p - flange, d) < 1e-6


def test_pr2_loads_with_continuous_joints(pr2):
    assert pr2.nv == 7 and pr2.nq == 9  # forearm and wrist roll: cos, sin
    assert [pr2.coordinate_joint[iq] for iq, _ in pr2.continuous] == [
        "r_forearm_roll_joint",
        "r_wrist_roll_joint",
    ]
    assert pr2.full_model.nq == 34
    assert not in_collision(pr2, pr2.home, [0.0, 0.0], 0.0).collides
    np.testing.assert_allclose(pr2.joint_values(pr2.home), load_robot_spec(PR2).home, atol=1e-12)


def test_package_dirs_found_and_recorded(tiago):
    record = tiago.spec.to_json()
    assert any(Path(d, "example-robot-data").is_dir() for d in record["package_dirs"])
    assert record["locked_joints"] == {
        "wheel_left_joint": 0.0,
        "wheel_right_joint": 0.0,
        "head_1_joint": 0.0,
        "head_2_joint": 0.0,
    }
    assert record["ignore_collision_pairs"] == [["arm_1_link", "torso_fixed_column_link"]]
    assert record["srdf"] is None and record["urdf"] == str(tiago.spec.urdf)
    assert load_robot_spec(PR2).to_json()["srdf"].endswith("pr2.srdf")


def test_explicit_package_dir_relative_to_the_toml(tmp_path, tiago):
    share = next(d for d in tiago.spec.package_dirs if (d / "example-robot-data").is_dir())
    link = tmp_path / "share"
    link.symlink_to(share)
    toml = edited(TIAGO, tmp_path / "t.toml", (r"^urdf = .*$", 'urdf = "package://example-robot-data/robots/tiago_description/robots/tiago_no_hand.urdf"\npackage_dirs = ["share"]'))  # fmt: skip
    spec = load_robot_spec(toml)
    assert spec.package_dirs[0] == share.resolve()
    assert spec.urdf == tiago.spec.urdf


# ---------------------------------------------------------------------------- config errors


def _bad_config(tmp_path: Path, case: str) -> tuple[Path, str]:
    """A broken robot config and the words its error must contain."""
    toml = tmp_path / f"{case}.toml"
    if case == "camera frame":
        return edited(TIAGO, toml, (r'^camera_frame = .*$', 'camera_frame = "lens"')), "camera_frame 'lens'"  # fmt: skip
    if case == "joint":
        return (
            edited(TIAGO, toml, (r'"arm_7_joint",', '"arm_7_joint", "arm_8_joint",'),
                   (r"^home = .*$", ""), (r"^drive_pose = .*$", ""),
                   (r"^max_acceleration = .*$", "")),
            "arm joint 'arm_8_joint' is not a joint",
        )  # fmt: skip
    if case == "package":
        return (
            edited(TIAGO, toml, (r"^urdf = .*$", 'urdf = "package://no_such_description/robots/x.urdf"')),
            "package 'no_such_description' not found",
        )  # fmt: skip
    if case in ("mesh", "mesh package"):
        urdf = tmp_path / "tiago.urdf"
        text = load_robot_spec(TIAGO).urdf.read_text()
        old = "package://example-robot-data/robots/tiago_description/meshes/arm/arm_2_collision.dae"
        assert old in text
        new = (
            old.replace("arm_2_collision", "missing")
            if case == "mesh"
            else old.replace("example-robot-data", "nowhere")
        )
        urdf.write_text(text.replace(old, new))
        toml = edited(TIAGO, toml, (r"^urdf = .*$", f'urdf = "{urdf}"'))
        if case == "mesh":
            return toml, "collision mesh of link 'arm_2_link' not found"
        return toml, "package 'nowhere' not found"
    if case == "home in collision":
        return (
            edited(PR2, toml, (r"^srdf = .*$", "")),
            "home pose collides: torso_lift_link with r_shoulder_lift_link",
        )
    if case == "unlocked joint":
        return (
            edited(TIAGO, toml, (r"^locked_joints = .*$", "")),
            "neither arm joints nor locked: head_1_joint, head_2_joint, wheel_left_joint, "
            "wheel_right_joint",
        )
    if case == "reach key":
        return (
            edited(TIAGO, toml, (r"^samples = .*$", "samples = 4_000_000\nerosion = 2")),
            "unknown key 'erosion' in [reach]; valid: samples, ",
        )
    if case == "reach value":
        return edited(TIAGO, toml, (r"^samples = .*$", "samples = 0")), "reach.samples must "
    raise AssertionError(case)


BAD_CASES = [
    "camera frame",
    "joint",
    "package",
    "mesh",
    "mesh package",
    "home in collision",
    "unlocked joint",
    "reach key",
    "reach value",
]


@pytest.mark.parametrize("case", BAD_CASES)
def test_robot_config_error_is_one_robot_error_line(tmp_path, case):
    toml, words = _bad_config(tmp_path, case)
    with pytest.raises(RobotError) as info:
        RobotModel.from_spec(load_robot_spec(toml))
    message = str(info.value)
    assert words in message
    assert "\n" not in message


@pytest.mark.parametrize("case", BAD_CASES)
def test_robot_config_error_on_the_command_line(tmp_path, capfd, case):
    from optcover.cli import main

    toml, words = _bad_config(tmp_path, case)
    out = tmp_path / "out"
    capfd.readouterr()
    code = main(["plan", "--robot", str(toml), "--out", str(out), "--no-progress"])
    err = capfd.readouterr().err.strip()
    assert code == 2
    assert words in err and len(err.splitlines()) == 1, err
    assert not out.exists() or not any(out.iterdir())


def test_locked_value_outside_its_limits(tmp_path):
    toml = edited(TIAGO, tmp_path / "t.toml", (r"head_2_joint = 0.0", "head_2_joint = 2.0"))
    with pytest.raises(RobotError, match="locked joint 'head_2_joint' = 2.0 is outside"):
        load_robot_spec(toml)


def test_joint_both_arm_and_locked(tmp_path):
    toml = edited(TIAGO, tmp_path / "t.toml", (r"head_2_joint = 0.0", "arm_7_joint = 0.0"))
    with pytest.raises(RobotError, match="'arm_7_joint' is both an arm joint and locked"):
        load_robot_spec(toml)


# ---------------------------------------------------------------------------- SRDF and pairs


def test_srdf_and_ignored_pairs_are_honoured(tmp_path, pr2):
    names = [(pr2.shapes[i].link, pr2.shapes[j].link) for i, j in pr2.self_collision_pairs]
    # the pairs whose hulls touch at PR2's home and drive pose, all disabled by its SRDF
    pairs = [
        ("torso_lift_link", "r_shoulder_lift_link"),
        ("r_shoulder_pan_link", "r_upper_arm_roll_link"),
        ("r_shoulder_pan_link", "r_upper_arm_link"),
        ("r_upper_arm_link", "r_forearm_roll_link"),
        ("r_forearm_link", "r_gripper_palm_link"),
        ("r_upper_arm_link", "r_forearm_link"),  # and at its drive pose
    ]
    assert len(pr2.spec.srdf_pairs) > 1000
    for pair in pairs:
        assert pair in pr2.spec.srdf_pairs or pair[::-1] in pr2.spec.srdf_pairs
        assert pair not in names and pair[::-1] not in names
    # without the SRDF those pairs collide at home; naming just them is enough
    listed = ", ".join(f'["{a}", "{b}"]' for a, b in pairs)
    toml = edited(
        PR2, tmp_path / "pairs.toml", (r"^srdf = .*$", f"ignore_collision_pairs = [{listed}]")
    )
    spec = load_robot_spec(toml)
    assert spec.srdf is None and len(spec.ignored_pairs) == len(pairs)
    model = RobotModel.from_spec(spec)
    assert not in_collision(model, model.home, [0.0, 0.0], 0.0).collides
    assert len(model.self_collision_pairs) > len(pr2.self_collision_pairs)


def test_unknown_link_in_ignored_pairs(tmp_path):
    toml = edited(TIAGO, tmp_path / "t.toml", (r'"torso_fixed_column_link"', '"column"'))
    with pytest.raises(RobotError, match="ignore_collision_pairs names 'column'"):
        load_robot_spec(toml)


# ---------------------------------------------------------------------------- configurations


@pytest.mark.parametrize("name", ["tiago", "pr2"])
def test_full_configuration_against_build_model_from_urdf(request, name):
    import pinocchio as pin

    robot = request.getfixturevalue(name)
    full = pin.buildModelFromUrdf(str(robot.spec.urdf))  # the URDF as shipped
    data = full.createData()
    frame = full.getFrameId(robot.spec.camera_frame)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = robot.random_configuration(rng)
        q_full = robot.full_configuration(q)
        assert q_full.shape == (full.nq,)
        pin.framesForwardKinematics(full, data, q_full)
        M = data.oMf[frame]
        p, d = camera_pose(robot, q, [0.0, 0.0], 0.0)
        np.testing.assert_allclose(M.translation, p, atol=1e-12)
        np.testing.assert_allclose(robot.axis_sign * M.rotation[:, robot.axis_index], d, atol=1e-12)
        np.testing.assert_array_equal(robot.reduced_configuration(q_full), q)
    for joint, value in robot.spec.locked_joints:
        j = full.joints[full.getJointId(joint)]
        want = [math.cos(value), math.sin(value)] if j.nq == 2 else [value]
        np.testing.assert_allclose(q_full[j.idx_q : j.idx_q + j.nq], want, atol=1e-15)


def test_reduced_configuration_refuses_a_moved_locked_joint(tiago):
    q_full = tiago.full_configuration(tiago.home)
    head = tiago.full_model.joints[tiago.full_model.getJointId("head_1_joint")].idx_q
    q_full[head] += 0.1
    with pytest.raises(RobotError, match="locked joints"):
        tiago.reduced_configuration(q_full)


def test_configuration_refuses_cos_sin_off_the_circle(pr2):
    q = np.array(pr2.home)
    iq = pr2.continuous[0][0]
    q[iq : iq + 2] = (0.5, 0.5)
    with pytest.raises(RobotError, match="r_forearm_roll_joint, continuous"):
        camera_pose(pr2, q, [0.0, 0.0], 0.0)


# ---------------------------------------------------------------------------- IK


def test_ik_through_continuous_joints_verified_by_fk(pr2):
    values = pr2.joint_values(pr2.home)
    forearm = pr2.model.joints[pr2.model.getJointId("r_forearm_roll_joint")].idx_v
    wrist = pr2.model.joints[pr2.model.getJointId("r_wrist_roll_joint")].idx_v
    rng = np.random.default_rng(4)
    for roll, wrist_roll in [(2.8, -2.5), (-3.1, 3.0), (1.7, 0.4)]:
        target = values.copy()
        target[forearm], target[wrist] = roll, wrist_roll  # beyond the +-1.01 "limits" of cos/sin
        target[1] = 0.3  # shoulder lift: a pose away from home
        q_t = pr2.configuration(target)
        p, d = camera_pose(pr2, q_t, [0.5, -0.2], 0.4)
        res = solve_ik(pr2, [0.5, -0.2], 0.4, p, d, rng)
        assert res.ok, (roll, res)
        p2, d2 = camera_pose(pr2, res.q, [0.5, -0.2], 0.4)  # trust no solver
        assert np.linalg.norm(p2 - p) < 1e-3 and angle_deg(d2, d) < 1.0
        for iq, _ in pr2.continuous:
            assert abs(math.hypot(res.q[iq], res.q[iq + 1]) - 1.0) < 1e-9


@pytest.mark.parametrize("name", ["tiago", "pr2"])
def test_ik_reaches_fk_of_random_configurations(request, name):
    robot = request.getfixturevalue(name)
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(20):
        q = robot.random_configuration(rng)
        p, d = camera_pose(robot, q, [0.0, 0.0], 0.0)
        res = solve_ik(robot, [0.0, 0.0], 0.0, p, d, rng)
        if res.ok:
            p2, d2 = camera_pose(robot, res.q, [0.0, 0.0], 0.0)
            assert np.linalg.norm(p2 - p) < 1e-3 and angle_deg(d2, d) < 1.0
            b = robot.bounded
            assert np.all(res.q[b] >= robot.lower[b]) and np.all(res.q[b] <= robot.upper[b])
            solved += 1
    assert solved >= 19


# ---------------------------------------------------------------------------- the checker


@pytest.mark.parametrize("name", ["tiago", "pr2"])
def test_checker_collisions_agree_with_ours(request, name):
    """Pinocchio + coal (the checker) and trimesh + fcl (the planner) give the same verdict on
    random configurations and base poses around a structure with a closed body."""
    from optcover.check.collision import RobotCollisionChecker

    robot = request.getfixturevalue(name)
    block = trimesh.creation.box(extents=(1.0, 0.6, 1.2))
    block.apply_translation([0.9, 0.0, 0.9])
    record = robot.spec.to_json()
    checker = RobotCollisionChecker(
        robot.spec.urdf,
        record["package_dirs"],
        record["locked_joints"],
        robot.spec.srdf,
        set(robot.spec.ignore_collision_pairs),
        triangles=np.asarray(block.triangles),
    )
    structure = structure_bvh(block)
    rng = np.random.default_rng(6)
    verdicts = []
    for _ in range(60):
        q = robot.random_configuration(rng)
        xy, yaw = rng.uniform([-0.6, -0.8], [0.2, 0.8]), rng.uniform(-math.pi, math.pi)
        ours = in_collision(robot, q, xy, yaw, structure)
        theirs = checker.contacts(robot.full_configuration(q), xy, yaw)
        assert ours.collides == bool(theirs), (ours.contacts, theirs)
        verdicts.append(ours.collides)
    assert 5 <= sum(verdicts) <= 55  # both kinds of answer were compared
    # a link wholly inside the block: only the winding-number test sees it
    p, _ = camera_pose(robot, robot.home, [0.0, 0.0], 0.0)
    small = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    small.apply_translation(p)
    inside = RobotCollisionChecker(
        robot.spec.urdf, record["package_dirs"], record["locked_joints"], robot.spec.srdf,
        set(robot.spec.ignore_collision_pairs), triangles=np.asarray(small.triangles),
    )  # fmt: skip
    found = inside.contacts(robot.full_configuration(robot.home), [0.0, 0.0], 0.0)
    assert any(c.endswith("inside the structure") for c in found)


def test_checker_refuses_a_moved_locked_joint(pr2):
    from optcover.check.collision import RobotCollisionChecker

    record = pr2.spec.to_json()
    checker = RobotCollisionChecker(
        pr2.spec.urdf, record["package_dirs"], record["locked_joints"], pr2.spec.srdf, set()
    )
    q_full = pr2.full_configuration(pr2.home)
    assert checker.contacts(q_full, [0.0, 0.0], 0.0) == []
    q_full[pr2.full_model.joints[pr2.full_model.getJointId("torso_lift_joint")].idx_q] = 0.1
    assert "locked joint 'torso_lift_joint'" in checker.contacts(q_full, [0.0, 0.0], 0.0)[0]


def test_verifier_records_the_configuration_of_the_urdf_as_shipped(tiago):
    import pinocchio as pin

    from optcover.robot.verifier import Verifier

    far = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    far.apply_translation([6.0, 0.0, 1.0])
    verifier = Verifier(tiago.spec, far, seed=1)
    q = tiago.configuration([0.1, 1.0, 0.2, -1.5, 1.0, -0.5, 0.3, 0.2])
    p, d = camera_pose(tiago, q, [1.0, 2.0], 0.5)
    check = verifier.check(0, [1.0, 2.0], 0.5, p, d)
    assert check.ok, check.reason
    record = check.to_json()
    full = pin.buildModelFromUrdf(str(tiago.spec.urdf))
    assert len(record["q"]) == full.nq == 14
    np.testing.assert_allclose(tiago.reduced_configuration(record["q"]), check.q, atol=0)
    data = full.createData()
    pin.framesForwardKinematics(full, data, np.array(record["q"]))
    c, s = math.cos(0.5), math.sin(0.5)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    camera = rz @ data.oMf[full.getFrameId("arm_tool_link")].translation + [1.0, 2.0, 0.0]
    assert np.linalg.norm(camera - p) < 1e-3


def test_check_plan_recheck_of_recorded_configurations(tmp_path, pr2):
    from optcover.check.checker import check_plan

    far = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    far.apply_translation([5.0, 5.0, 1.0])
    mesh = tmp_path / "far.stl"
    far.export(mesh)
    rng = np.random.default_rng(8)
    clear = pr2.home
    while True:  # a configuration in self-collision (the arm against the base or the left arm)
        hit = pr2.random_configuration(rng)
        if in_collision(pr2, hit, [0.0, 0.0], 0.0).collides:
            break
    moved = pr2.full_configuration(clear)
    moved[pr2.full_model.joints[pr2.full_model.getJointId("l_elbow_flex_joint")].idx_q] = -1.0
    viewpoints = []
    for q, q_full in ((clear, pr2.full_configuration(clear)), (hit, pr2.full_configuration(hit)),
                      (clear, moved)):  # fmt: skip
        p, d = camera_pose(pr2, q, [0.0, 0.0], 0.0)
        ik = {"ok": True, "q": q_full.tolist(), "position_error_m": 0.0, "angle_error_deg": 0.0,
              "collision_free": True}  # fmt: skip
        viewpoints.append(
            {"position": p.tolist(), "direction": d.tolist(), "base": 0, "sees": [], "ik": ik}
        )
    robot = {"radius": 0.5, "arm_reach": 2.0, "arm_base_height": 1.0, "body_height": 0.35}
    plan = {
        "format": "optcover.plan/1", "units": "m",
        "mesh": {"path": str(mesh), "n_faces": 12, "sha256": None, "scale": 1.0},
        "sensor": {"d_min": 0.1, "d_max": 2.0, "incidence_deg": 30.0, "fov_deg": 90.0},
        "robot": {**robot, **pr2.spec.to_json()}, "strategy": "hand", "seed": 0,
        "cover": {"status": "hand", "objective": 3, "lower_bound": None, "gap": 0},
        "points": {"positions": [], "normals": [], "face": [], "area": []},
        "viewpoints": viewpoints,
        "bases": [{"position": [0.0, 0.0], "yaw": 0.0, "viewpoints": [0, 1, 2]}],
        "coverage": {"n_points": 0, "covered": 0, "uncoverable": [], "uncoverable_reason": [],
                     "area_fraction": 0.0},
        "timings_s": {}, "options": {},
    }  # fmt: skip
    report = check_plan(plan)
    # the camera poses are right (3 poses, and the 2 errors each records)
    assert report["ik_fk"].ok and report["ik_fk"].n_checked == 9
    result = report["collision"]
    assert result.n_failed == 2, result
    assert result.examples[0].startswith("viewpoint 1: ")
    assert "viewpoint 2: locked joint 'l_elbow_flex_joint'" in result.examples[1]


# ---------------------------------------------------------------------------- planning


@pytest.mark.parametrize("toml", [TIAGO, PR2], ids=["tiago", "pr2"])
def test_plans_a_small_structure_every_viewpoint_verified_and_checked(tmp_path, toml):
    """The joint pipeline end to end with the robot's config, as ``optcover plan --robot``
    builds its options (a coarse, small map and a small pool keep it short)."""
    from optcover.check.checker import check_plan
    from optcover.config.options import PlannerOptions, replace
    from optcover.planner import plan

    box = trimesh.creation.box(extents=(0.6, 0.6, 0.5))
    box.apply_translation([0.0, 0.0, 0.9])  # a block 0.65 .. 1.15 m above the floor
    mesh = tmp_path / "box.stl"
    box.export(mesh)
    spec = load_robot_spec(toml)
    options = spec.planner_options(PlannerOptions(roadmap_samples=300, time_limit=5.0))
    assert options.robot.spec == str(toml.resolve()) and options.robot.arm_reach is None
    assert options.reach == replace(options.reach, **dict(spec.reach))
    options = replace(
        options,
        reach=replace(options.reach, samples=200_000, angle_step_deg=20.0, yaw_step_deg=30.0,
                      r_step=0.06, z_step=0.06),
        pool=replace(options.pool, candidates_per_patch=8),
    )  # fmt: skip
    result = plan(mesh, options)
    assert result.extra["stats"]["capability_map"]["yaw_invariant"] is False  # arm off centre
    # the four sides (8 faces) are seen; top and bottom need a camera above 1.75 m or below the
    # height band
    assert result.coverage["covered"] == 8
    assert result.extra["verification"]["verified"] == len(result.viewpoints) > 0
    for v in result.viewpoints:
        ik = v.extra["ik"]
        assert ik["ok"] and ik["collision_free"] and ik["position_error_m"] <= 1e-3
    report = check_plan(result.save(tmp_path / "plan.json"))
    assert report.ok, report.format_report()
    for name in ("ik_claims", "ik_fk", "collision"):
        assert not report[name].skipped and report[name].n_checked >= len(result.viewpoints)
