"""The robot in scene.html: the mission sampled in time, each frame's shapes where forward
kinematics puts them, the drive legs on the route, and the player in the page.

The plan is the hand-made box plan of test_scene with the bundled robot and a synthetic mission
(the record's dataclasses; the mission builder is not what is tested here). Expected poses come
from the robot model's own functions (:func:`optcover.robot.collision.shape_transforms`) at each
view's executed configuration, compared with what the page draws: a body's pose in the frame
composed with the shape's pose in its body.
"""

from __future__ import annotations

import base64
import json
import logging
import re

import numpy as np
import pytest
from test_scene import box_mesh, hand_plan
from trajectories import smooth

from optcover.mission.playback import mission_playback, sample_times
from optcover.mission.record import DRIVE, Mission, Motion, Stop, mission_to_json
from optcover.outputs import scene_export as sx
from optcover.outputs import scene_robot as sr
from optcover.plan.packed import unpack
from optcover.robot import RobotModel
from optcover.robot.collision import shape_transforms
from optcover.robot.frames import base_transform
from optcover.robot.refs import robot_files

LEG = [[-1.6, 0.0], [-1.6, -1.4], [1.6, -1.4], [1.6, 0.0]]


def mission_plan(robot: RobotModel) -> dict:
    """The hand plan with the bundled robot's files and a mission over its two bases: a leg along
    the route, arm motions to configurations drawn within the limits, captures of 1 s."""
    plan = hand_plan(box_mesh())
    plan["route"]["legs"] = [{"from": 0, "to": 1, "length_m": 6.0, "path": LEG}]
    plan["robot"].update(spec=str(robot.spec.source), files=robot_files(robot.spec))
    rng = np.random.default_rng(1)
    drive = robot.joint_values(robot.drive_pose)
    stops = []
    for i, b in enumerate(plan["bases"]):
        views = tuple(b["viewpoints"])
        qs = [robot.joint_values(robot.random_configuration(rng)) for _ in views]
        ends, confs = [DRIVE, *views, DRIVE], [drive, *qs, drive]
        motions = tuple(
            Motion(a, c, np.array([qa, qc]), "straight", smooth(qa, qc, 1.2 + 0.3 * j, 9 + j))
            for j, (a, c, qa, qc) in enumerate(zip(ends, ends[1:], confs, confs[1:]))
        )
        stops.append(
            Stop(
                base=i, pose=np.array([*b["position"], b["yaw"]]), views=views, q=np.array(qs),
                motions=motions, leg_m=6.0 if i else 0.0, drive_s=12.0 if i else 0.0,
                turn_s=3.0 if i else 0.0, arm_s=sum(m.trajectory.duration for m in motions),
                capture_s=1.0 * len(views), settle_s=2.0,
            )
        )  # fmt: skip
    mission = Mission(robot.joint_names, drive, 0.01, (0.05, 3.0), tuple(stops))
    plan["mission"] = {"time_s": 40.0, **mission_to_json(mission)}
    return json.loads(json.dumps(plan))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.from_spec()


@pytest.fixture(scope="module")
def plan(robot) -> dict:
    return mission_plan(robot)


@pytest.fixture(scope="module")
def frames(plan, robot) -> sr.RobotFrames:
    return sr.robot_frames(plan, robot)


def _drawn(frames: sr.RobotFrames, i: int) -> dict:
    """World transform of every shape the page draws at frame ``i``, by link (in body order)."""
    from scipy.spatial.transform import Rotation

    out = {}
    for k, shapes in enumerate(frames.bodies):
        p = frames.poses[i, k].astype(float)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(p[3:]).as_matrix()
        T[:3, 3] = p[:3]
        for s in shapes:
            out.setdefault(s["link"], []).append(T @ np.array(s["origin"]).reshape(4, 4).T)
    return out


def _check_captures(plan, frames, robot) -> int:
    """Every shape drawn at frames in each view's capture is where FK of the view's q puts it;
    returns the frames checked."""
    mission = plan["mission"]
    checked = 0
    for stop, span in zip(mission["stops"], frames.stops):
        q = unpack(stop["q"]).reshape(len(stop["views"]), -1)
        T_base = base_transform(stop["pose"][:2], stop["pose"][2])
        for j, view in enumerate(stop["views"]):
            start = span.captures[j]
            at = np.flatnonzero((frames.times >= start) & (frames.times <= start + span.dwell))
            assert len(at) >= 10, f"view {view}: {len(at)} frames in its 1 s capture"
            expected = {}
            for s, T in zip(
                robot.shapes, shape_transforms(robot, robot.configuration(q[j]), T_base)
            ):
                expected.setdefault(s.link, []).append(T)
            for i in at[[0, len(at) // 2, -1]]:
                assert np.allclose(frames.base[i], stop["pose"], atol=1e-9)
                drawn = _drawn(frames, int(i))
                assert drawn.keys() == expected.keys()
                for link, Ts in expected.items():
                    for got, want in zip(drawn[link], Ts):
                        assert np.abs(got[:3, 3] - want[:3, 3]).max() < 1e-3, (view, link)
                        assert np.abs(got[:3, :3] - want[:3, :3]).max() < 1e-3, (view, link)
                checked += 1
    return checked


def test_each_capture_frame_is_forward_kinematics_of_the_views_q(plan, frames, robot):
    assert _check_captures(plan, frames, robot) == 3 * len(plan["viewpoints"])
    # the camera link is drawn, on the arm's last body
    assert "camera_link" in {s["link"] for s in frames.bodies[-1]}


def test_frames_are_evenly_spaced_over_the_mission_and_bounded(plan, frames, robot):
    total = plan["mission"]["measured"]["total_s"]
    t = frames.times
    assert t[0] == 0.0 and t[-1] == pytest.approx(total, abs=1e-9)
    assert np.all(np.diff(t) > 0) and np.allclose(np.diff(t), frames.dt)
    assert frames.dt <= 1 / sr.FRAME_RATE + 1e-12
    assert len(t) == int(np.ceil(total * sr.FRAME_RATE)) + 1 <= sr.MAX_FRAMES
    assert frames.poses.shape == (len(t), len(frames.bodies), 7)
    assert frames.poses.dtype == np.float32
    few = sr.robot_frames(plan, robot, max_frames=50)
    assert len(few.times) == 50 and few.times[-1] == pytest.approx(total)
    assert len(sample_times(1e6, sr.FRAME_RATE, sr.MAX_FRAMES)) == sr.MAX_FRAMES
    # the stops follow each other on the recorded timeline
    spans = frames.stops
    assert spans[0].start == 0.0 and spans[-1].end == pytest.approx(total)
    for a, b in zip(spans, spans[1:]):
        assert b.start == pytest.approx(a.end)
        assert b.start <= b.arrive <= b.arm_start <= b.end


def test_the_base_drives_the_leg_on_the_route_and_the_arm_rests(plan, frames):
    span = frames.stops[1]
    during = (frames.times >= span.start) & (frames.times <= span.arrive)
    xy, yaw = frames.base[during, :2], frames.base[during, 2]
    leg = np.asarray(LEG)

    def off_route(p):
        a, b = leg[:-1], leg[1:]
        s = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
        return np.min(np.linalg.norm(a + s[:, None] * (b - a) - p, axis=1))

    assert max(off_route(p) for p in xy) < 1e-6
    assert np.allclose(xy[0], plan["bases"][0]["position"]) and np.allclose(
        xy[-1], LEG[-1], atol=0.1
    )
    # four quarter turns in place in its 3 s of turning: never faster
    assert np.abs(np.diff(yaw)).max() <= 2 * np.pi / 3.0 * frames.dt + 1e-9
    assert np.cos(yaw[-1] - plan["bases"][1]["yaw"]) > 0.99
    drive = np.asarray(plan["mission"]["drive_pose"])
    assert np.allclose(frames.values[during], drive, atol=1e-9)
    # the playback is the same function the frames sample
    base, values = mission_playback(plan).at(frames.times)
    assert np.allclose(base, frames.base) and np.allclose(values, frames.values)


def test_scene_html_with_a_mission_holds_the_player_and_its_frames(plan, tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="optcover"):
        _, html_path = sx.write_scene(plan, box_mesh(), tmp_path)  # the robot from plan.robot.files
    html = html_path.read_text()
    for element in ("optcover-player", "optcover-play", "optcover-time", "optcover-clock"):
        assert f'id="{element}"' in html
    data = re.search(r'id="optcover-mission-data">(.*?)</script>', html).group(1)
    payload = json.loads(data)
    assert payload["frames"] == len(sample_times(payload["duration"], sr.FRAME_RATE, sr.MAX_FRAMES))
    assert len(base64.b64decode(payload["poses"]["base64"])) == 4 * 7 * payload["frames"] * len(
        payload["bodies"]
    )
    assert sx.remote_references(html) == []
    assert "the robot in" in caplog.text


def test_without_a_mission_or_robot_the_scene_has_no_player(plan, tmp_path, caplog):
    _, html_path = sx.write_scene(hand_plan(box_mesh()), box_mesh(), tmp_path / "bare")
    assert "optcover-player" not in html_path.read_text()
    broken = json.loads(json.dumps(plan))
    broken["robot"]["files"]["spec"]["sha256"] = "0" * 64
    with caplog.at_level(logging.WARNING, logger="optcover"):
        _, html_path = sx.write_scene(broken, box_mesh(), tmp_path / "broken")
    assert "optcover-player" not in html_path.read_text()
    assert "the robot cannot play the mission" in caplog.text and "changed" in caplog.text


def test_a_robot_with_collision_meshes_draws_them_as_small_hulls():
    import importlib.metadata

    from optcover.robot import ROBOTS_DIR, load_robot_spec

    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - it is in the test extra
        pytest.skip("example-robot-data is not installed")
    tiago = RobotModel.from_spec(load_robot_spec(ROBOTS_DIR / "tiago.toml"))
    plan = mission_plan(tiago)
    frames = sr.robot_frames(plan, tiago)
    assert _check_captures(plan, frames, tiago) == 3 * len(plan["viewpoints"])
    meshes = [s for b in frames.bodies for s in b if s["kind"] == "mesh"]
    assert len(meshes) == sum(s.kind == "mesh" for s in tiago.shapes) > 5
    for s in meshes:
        faces = unpack(s["faces"])
        vertices = unpack(s["vertices"])
        assert 4 <= len(faces) <= sr.MAX_HULL_FACES and faces.max() < len(vertices)


def test_a_plan_in_memory_with_array_leg_paths_plays_as_its_json_does(plan, frames):
    import copy

    held = copy.deepcopy(plan)
    for leg in held["route"]["legs"]:  # as the planner holds them before plan.json
        leg["path"] = np.asarray(leg["path"], dtype=float)
    base, values = mission_playback(held).at(frames.times)
    assert np.allclose(base, frames.base) and np.allclose(values, frames.values)
