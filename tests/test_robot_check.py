"""optcover robot check: derived body, named errors, the survey, the map, minimal TOMLs."""

import dataclasses
import importlib.util
import json
from pathlib import Path

import pytest

from optcover.errors import RobotError
from optcover.robot import RobotModel, in_collision, load_robot_spec
from optcover.robot.check import RobotCheckOptions, check
from optcover.robot.derive import derived_drive_pose, spec_toml

# this checkout's robots (an editable install may resolve optcover.data elsewhere)
ROBOTS_DIR = Path(__file__).resolve().parents[1] / "data" / "robots"

ERD = importlib.util.find_spec("example_robot_data") is not None or any(
    (d / "tiago_description").is_dir() for d in __import__("optcover").robot.default_package_dirs()
)
needs_erd = pytest.mark.skipif(not ERD, reason="example-robot-data not installed")
FAST = RobotCheckOptions(fast=True)


def test_bundled_robot_checks_clean_and_its_toml_agrees_with_the_geometry():
    spec = load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml")
    report = check(spec, RobotCheckOptions(survey_samples=40, ik_samples=0, map_growth=10.0))
    assert report.errors == [] and report.warnings == [], report.format()
    assert report.status == 0
    # the wheels reach 0.548 m, the UR5e base on its pedestal 0.4275 m
    assert report.body.widest.endswith("wheel_link") and report.body.radius == pytest.approx(
        0.548, abs=1e-3
    )
    assert report.body.highest == "arm_base_link" and report.body.body_height == pytest.approx(
        0.4275
    )


@needs_erd
@pytest.mark.parametrize("name", ["tiago", "pr2"])
def test_shipped_robots_have_no_errors(name):
    report = check(load_robot_spec(ROBOTS_DIR / f"{name}.toml"), FAST)
    assert report.errors == [] and report.warnings == [], report.format()


def _minimal_bundled(folder: Path) -> Path:
    full = load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml")
    minimal = folder / "mm.toml"
    minimal.write_text(
        f'urdf = "{full.urdf}"\nbase_link = "base_link"\ncamera_frame = "camera_optical_frame"\n'
        'optical_axis = "z"\narm_joints = ["shoulder_pan_joint", "shoulder_lift_joint", '
        '"elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]\n'
        'locked_joints = "auto"\n'
    )
    return minimal


def test_the_plan_command_prints_what_it_derived(tmp_path, capsys):
    from optcover.cli import _robot_refusal
    from optcover.config.options import PlannerOptions

    spec = load_robot_spec(_minimal_bundled(tmp_path))
    assert _robot_refusal(spec.planner_options(PlannerOptions())) is None
    out = capsys.readouterr().out
    assert "robot: radius = 0.6 (derived" in out and "robot: drive_pose = [" in out


def test_minimal_toml_of_the_bundled_robot_derives_its_full_tomls_values(tmp_path):
    from optcover.config.options import PlannerOptions

    full = load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml")
    spec = load_robot_spec(_minimal_bundled(tmp_path))
    assert spec.radius == full.radius == 0.6 and spec.body_height == full.body_height == 0.43
    derived = dict(spec.derived)
    # no home in the minimal TOML: the arm stretched out at zero cannot be the drive pose
    drive = derived.pop("drive_pose")
    assert derived == {"radius": 0.6, "body_height": 0.43, "locked_joints": ()}
    robot = RobotModel.from_spec(spec)  # loads: the derived drive pose passes its check
    q = robot.configuration(drive)
    assert robot.outside_footprint(robot.home) and not robot.outside_footprint(q)
    assert not in_collision(robot, q, [0.0, 0.0], 0.0).collides
    assert "drive_pose = [" in spec_toml(spec)
    recorded = json.loads(json.dumps(spec.to_json()))  # what plan.json records of the robot
    assert recorded["drive_pose"] == list(drive) and recorded["derived"]["drive_pose"] == list(
        drive
    )
    assert load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml").derived == ()  # home folds: no search
    a, b = full.planner_options(PlannerOptions()), spec.planner_options(PlannerOptions())
    assert dataclasses.replace(a.robot, spec=None) == dataclasses.replace(b.robot, spec=None)
    assert a.reach == b.reach


def test_an_arm_that_cannot_fold_inside_the_radius_asks_for_a_drive_pose():
    spec = dataclasses.replace(
        load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml"), home=None, drive_pose=None, radius=0.2
    )
    with pytest.raises(RobotError, match=r"drive_pose = \[\.\.\.\]"):
        derived_drive_pose(spec)


def test_a_radius_below_the_wheels_is_an_error_naming_them():
    spec = dataclasses.replace(load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml"), radius=0.5)
    errors = check(spec, FAST).errors
    assert any("front_left_wheel_link" in e and "0.548" in e for e in errors), errors


def test_an_optical_axis_into_the_flange_is_reported():
    spec = dataclasses.replace(load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml"), optical_axis="-z")
    report = check(spec, FAST)
    assert report.axis["outward"] is False
    assert any(
        "points into the flange" in w and "camera_optical_frame" in w for w in report.warnings
    )


def test_a_sparse_map_is_reported(tmp_path):
    spec = dataclasses.replace(
        load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml"), reach=(("samples", 20_000),)
    )
    report = check(spec, RobotCheckOptions(survey_samples=1, ik_samples=10), capmap_cache=tmp_path)
    assert report.capmap["growth"] > 0.25
    assert any("capability map sparse" in w and "40000" in w for w in report.warnings)


@needs_erd
def test_a_body_height_below_the_locked_head_is_an_error_naming_it():
    spec = dataclasses.replace(load_robot_spec(ROBOTS_DIR / "tiago.toml"), body_height=0.3)
    errors = check(spec, FAST).errors
    assert any("head_2_link" in e and "1.46" in e for e in errors), errors


@needs_erd
def test_a_locked_arm_outside_the_radius_is_an_error_naming_its_links():
    spec = load_robot_spec(ROBOTS_DIR / "pr2.toml")
    stretched = {
        "l_shoulder_pan_joint": 0.0,
        "l_shoulder_lift_joint": 0.0,
        "l_elbow_flex_joint": -0.15,
    }
    locked = tuple((n, stretched.get(n, v)) for n, v in spec.locked_joints)
    report = check(dataclasses.replace(spec, locked_joints=locked), FAST)
    assert any("locked link l_" in e and "outside radius 0.5" in e for e in report.errors), (
        report.errors
    )


@needs_erd
def test_the_survey_finds_tiagos_column_pair():
    spec = load_robot_spec(ROBOTS_DIR / "tiago.toml")
    report = check(spec, RobotCheckOptions(survey_samples=100, ik_samples=0, capability_map=False))
    assert report.capmap == {}  # not built
    pairs = {tuple(p["links"]): p for p in report.survey["pairs"]}
    column = pairs[("arm_1_link", "torso_fixed_column_link")]
    assert 0.15 < column["share"] < 0.5 and column["ignored"]


def test_failures_carry_their_link_pairs():
    from optcover.plan.reasons import PairFailure, Reason, contact_pairs

    pairs = contact_pairs(
        [("head_2_link", "inside structure"), ("a", "b"), ("b", "a"), ("w", "floor")]
    )
    assert pairs == (("a", "b"), ("head_2_link", "structure"), ("w", "floor"))
    r = Reason(PairFailure.COLLISION, "x", links=pairs)
    assert r.pair_labels == (
        "a against b",
        "head_2_link against the structure",
        "w against the floor",
    )


def test_robot_check_cli_exit_codes(tmp_path, capsys):
    from optcover.cli import main

    assert main(["robot", "check", str(ROBOTS_DIR / "mm_ur5e.toml"), "--fast"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (ROBOTS_DIR / "mm_ur5e.toml")
        .read_text()
        .replace("radius = 0.6", "radius = 0.3")
        .replace('urdf = "mm_ur5e.urdf"', f'urdf = "{ROBOTS_DIR / "mm_ur5e.urdf"}"')
    )
    assert (
        main(["robot", "check", str(bad), "--fast", "--write-toml", str(tmp_path / "o.toml")]) == 2
    )
    assert "front_left_wheel_link" in capsys.readouterr().out
    assert load_robot_spec(tmp_path / "o.toml").radius == 0.3
    # plan refuses the same robot before any work
    assert main(["plan", "--robot", str(bad), "--out", str(tmp_path / "p"), "--no-pictures"]) == 2
    assert not (tmp_path / "p").exists()


def test_derived_values_for_a_model_without_body_shapes_still_load():
    model = RobotModel.from_spec(load_robot_spec(ROBOTS_DIR / "mm_ur5e.toml"))
    assert model.spec.derived == ()


def test_a_minimal_toml_with_a_derived_drive_pose_plans_and_checks(tmp_path):
    # the whole path a new robot takes: derived locks, radius, body height and drive pose, a plan
    # with its mission (every stop starts and ends in the derived pose), plan.json, optcover check
    import trimesh

    from optcover.check.checker import check_plan
    from optcover.cli import main

    block = trimesh.creation.box(extents=(0.6, 0.6, 0.5))
    block.apply_translation([0.0, 0.0, 0.9])
    block.export(tmp_path / "block.stl")
    minimal = _minimal_bundled(tmp_path)
    args = [str(tmp_path / "block.stl"), "--robot", str(minimal), "--out", str(tmp_path / "o")]
    assert main(["plan", *args, "--no-pictures", "--no-progress", "--samples", "40"]) == 0
    plan = json.loads((tmp_path / "o" / "plan.json").read_text())
    drive = plan["robot"]["derived"]["drive_pose"]
    assert plan["mission"]["drive_pose"] == pytest.approx(drive)  # every stop starts in it
    report = check_plan(tmp_path / "o" / "plan.json")
    assert report.ok, report.format_report()
