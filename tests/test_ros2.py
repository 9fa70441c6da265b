"""The ROS 2 export: the bag read back by two independent readers (rosbags, and mcap with
mcap_ros2) and compared with plan.json; the Nav2 waypoint file; determinism; bad input; the CLI.

The plan is a real one (the floating cube, sequential pipeline, no mission: 2 s) to which a
synthetic mission is added with the record's dataclasses (the mission builder is not what is
tested here); expected values are computed here from plan.json's keys, not by the exporter's code.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
import math

import numpy as np
import pytest
import trimesh
from conftest import reach_all_options
from trajectories import smooth

from optcover import planner
from optcover.cli import main
from optcover.config.constraints import constraints
from optcover.errors import ConfigError, PlanFormatError
from optcover.mission.record import DRIVE, Mission, Motion, Stop, mission_to_json
from optcover.mission.ros2 import Ros2Options, write_nav2_waypoints, write_ros2_bag

NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")


# ---------------------------------------------------------------------------------------------
# the plan and its synthetic mission


def _mission(view: dict, seed: int = 0) -> Mission:
    """A mission over the plan's bases (route order) and their views, views reversed (the
    execution order need not be the plan's), times of every kind non-zero."""
    rng = np.random.default_rng(seed)
    drive = np.array([0.0, -1.2, 2.0])
    legs = view["route"]["legs"]
    stops = []
    for i, b in enumerate(view["bases"]):
        views = tuple(reversed(b["viewpoints"]))
        qs = [rng.uniform(-2, 2, len(NAMES)) for _ in views]
        ends, confs = [DRIVE, *views, DRIVE], [drive, *qs, drive]
        motions = tuple(
            Motion(a, c, np.array([qa, qc]), "straight", smooth(qa, qc, 0.8 + 0.3 * j, 5 + j))
            for j, (a, c, qa, qc) in enumerate(zip(ends, ends[1:], confs, confs[1:]))
        )
        leg = legs[i - 1]["length_m"] if i else 0.0
        stops.append(
            Stop(
                base=i,
                pose=np.array([*b["position"], b["yaw"]]),
                views=views,
                q=np.array(qs),
                motions=motions,
                leg_m=leg,
                drive_s=leg / 0.5,
                turn_s=0.4 + i,
                arm_s=sum(m.trajectory.duration for m in motions),
                capture_s=1.5 * len(views),
                settle_s=2.0,
            )
        )
    return Mission(NAMES, drive, 0.01, (0.05, 3.0), tuple(stops))


@pytest.fixture(scope="module")
def bare_plan() -> dict:
    """plan.json of a real plan without a mission (the sequential pipeline builds none)."""
    cube = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    cube.apply_translation([0.0, 0.0, 1.5])
    plan = planner.plan(cube, reach_all_options(samples=60))
    assert plan.n_bases >= 2 and "mission" not in plan.extra
    return json.loads(plan.to_json())


@pytest.fixture(scope="module")
def mission_plan(bare_plan) -> dict:
    """The same plan with a mission section as plan.json holds it, an estimate key beside."""
    plan = json.loads(json.dumps(bare_plan))
    plan["mission"] = {"time_s": 123.0, **mission_to_json(_mission(plan))}
    return json.loads(json.dumps(plan))


def _array(packed) -> np.ndarray:
    """A packed array of plan.json, decoded here (not by optcover)."""
    raw = base64.b64decode(packed["base64"])
    return np.frombuffer(raw, dtype=packed["dtype"]).reshape(packed["shape"])


def _expected(plan: dict, start_ns: int = 0) -> dict:
    """What the bag must hold, from plan.json's keys: per stop the arrival, the arm's start,
    each capture's start (seconds) and the trajectory's points (t, q, qd, qdd)."""
    out, t = [], 0.0
    for s in plan["mission"]["stops"]:
        arrive = t + s["drive_s"] + s["turn_s"]
        arm = arrive + s["settle_s"]
        dwell = s["capture_s"] / len(s["views"])
        points, captures, clock = [], [], 0.0
        for j, m in enumerate(s["motions"]):
            tr = {k: _array(m["trajectory"][k]) for k in ("t", "q", "qd", "qdd")}
            for i in range(len(tr["t"])):
                if j and i == 0:
                    continue  # the point before it stands there
                points.append((clock + tr["t"][i], tr["q"][i], tr["qd"][i], tr["qdd"][i]))
            clock += m["trajectory"]["duration_s"]
            if j < len(s["views"]):
                captures.append(arm + clock)
                clock += dwell
                zero = np.zeros(len(NAMES))
                points.append((clock, tr["q"][-1], zero, zero))
        out.append({"arrive": arrive, "arm": arm, "captures": captures, "points": points})
        t += s["total_s"]
    return out


# ---------------------------------------------------------------------------------------------
# readers


def _read_rosbags(bag) -> list:
    """``[(topic, log time ns, message)]`` by rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def _read_mcap(bag) -> list:
    """``[(topic, log time ns, message)]`` by the mcap reader and mcap_ros2's decoder (a second
    implementation: its own CDR decoder, from the schemas stored in the file)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = bag.glob("*.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        return [
            (ch.topic, msg.log_time, dec)
            for _, ch, msg, dec in reader.iter_decoded_messages(log_time_order=True)
        ]


def _metadata(bag) -> dict:
    """The bag's metadata.yaml (rosbag2's ``rosbag2_bagfile_information``)."""
    from ruamel.yaml import YAML

    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _by_topic(messages) -> dict:
    out = {}
    for topic, t, m in messages:
        out.setdefault(topic, []).append((t, m))
    return out


def _stamp(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def _quat(q) -> np.ndarray:
    """Rotation matrix of a geometry_msgs Quaternion."""
    x, y, z, w = q.x, q.y, q.z, q.w
    assert x * x + y * y + z * z + w * w == pytest.approx(1.0, abs=1e-9)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _yaw(q) -> float:
    r = _quat(q)
    assert r[2, 2] == pytest.approx(1.0, abs=1e-9)  # a rotation about z only
    return math.atan2(r[1, 0], r[0, 0])


def _same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) < 1e-9


# ---------------------------------------------------------------------------------------------
# the bag against plan.json


@pytest.fixture(scope="module")
def bag(mission_plan, tmp_path_factory):
    return write_ros2_bag(mission_plan, tmp_path_factory.mktemp("bag") / "mission")


@pytest.mark.parametrize("read", [_read_rosbags, _read_mcap], ids=["rosbags", "mcap"])
def test_every_message_matches_plan_json(bag, mission_plan, read):
    plan = mission_plan
    stops = plan["mission"]["stops"]
    expected = _expected(plan)
    topics = _by_topic(read(bag))
    n_views = sum(len(s["views"]) for s in stops)
    assert {k: len(v) for k, v in topics.items()} == {
        "/optcover/route": 1,
        "/optcover/camera_poses": 1,
        "/optcover/base_goals": len(stops),
        "/optcover/arm_trajectory": len(stops),
        "/optcover/views": n_views,
    }
    for messages in topics.values():
        for t, m in messages:
            assert m.header.frame_id == "map"
            if not hasattr(m, "joint_names"):
                assert _stamp(m.header) == t  # header stamps are the log times

    # the route: the floor polyline, z = 0, each pose heading along its segment
    ((t, route),) = topics["/optcover/route"]
    path = np.array(plan["route"]["path"])
    assert t == 0 and len(route.poses) == len(path)
    for i, p in enumerate(route.poses):
        assert (p.pose.position.x, p.pose.position.y) == pytest.approx(tuple(path[i]), abs=1e-12)
        assert p.pose.position.z == 0.0
        a, b = (path[i], path[i + 1]) if i + 1 < len(path) else (path[i - 1], path[i])
        if np.linalg.norm(b - a) > 1e-9:
            assert _same_angle(_yaw(p.pose.orientation), math.atan2(*(b - a)[::-1]))

    # base goals: the stop's pose at the time the base arrives
    for (t, goal), s, e in zip(topics["/optcover/base_goals"], stops, expected):
        assert t == round(e["arrive"] * 1e9)
        x, y, yaw = s["pose"]
        assert (goal.pose.position.x, goal.pose.position.y, goal.pose.position.z) == (x, y, 0.0)
        assert _same_angle(_yaw(goal.pose.orientation), yaw)
        base = plan["bases"][s["base"]]
        assert [x, y] == base["position"] and yaw == base["yaw"]

    # arm trajectories: joint names, every sample, the holds at the views, times from the arm's start
    for (t, traj), e in zip(topics["/optcover/arm_trajectory"], expected):
        assert t == round(e["arm"] * 1e9) == _stamp(traj.header)
        assert list(traj.joint_names) == list(plan["mission"]["joint_names"]) == list(NAMES)
        assert len(traj.points) == len(e["points"])
        times = []
        for point, (te, q, qd, qdd) in zip(traj.points, e["points"]):
            tp = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
            times.append(tp)
            assert tp == pytest.approx(te, abs=1e-9)
            np.testing.assert_allclose(point.positions, q, atol=1e-12)
            np.testing.assert_allclose(point.velocities, qd, atol=1e-12)
            np.testing.assert_allclose(point.accelerations, qdd, atol=1e-12)
            assert len(point.effort) == 0
        assert np.all(np.diff(times) > 0)
        drive = plan["mission"]["drive_pose"]
        np.testing.assert_allclose(traj.points[0].positions, drive, atol=1e-12)
        np.testing.assert_allclose(traj.points[-1].positions, drive, atol=1e-12)

    # camera poses: every viewpoint in plan order, the optical frame's z along its direction
    ((t, cams),) = topics["/optcover/camera_poses"]
    assert t == 0 and len(cams.poses) == len(plan["viewpoints"])
    for p, v in zip(cams.poses, plan["viewpoints"]):
        pos = p.position
        assert (pos.x, pos.y, pos.z) == pytest.approx(tuple(v["position"]), abs=1e-12)
        r = _quat(p.orientation)
        np.testing.assert_allclose(r[:, 2], v["direction"], atol=1e-6)
        assert abs(r[2, 0]) < 1e-9  # x: horizontal (the image upright) ...
        assert r[2, 1] <= 1e-9  # ... and y pointing down

    # views: in execution order, at the start of each capture
    order = [v for s in stops for v in s["views"]]
    captures = [c for e in expected for c in e["captures"]]
    for (t, view), v, c in zip(topics["/optcover/views"], order, captures):
        assert t == round(c * 1e9)
        pos = view.pose.position
        assert (pos.x, pos.y, pos.z) == pytest.approx(tuple(plan["viewpoints"][v]["position"]))
        np.testing.assert_allclose(
            _quat(view.pose.orientation)[:, 2], plan["viewpoints"][v]["direction"], atol=1e-6
        )


def test_bag_metadata_types_and_qos(bag):
    from rosbags.highlevel import AnyReader
    from ruamel.yaml import YAML

    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    meta = _metadata(bag)
    assert types == {
        "/optcover/route": "nav_msgs/msg/Path",
        "/optcover/base_goals": "geometry_msgs/msg/PoseStamped",
        "/optcover/arm_trajectory": "trajectory_msgs/msg/JointTrajectory",
        "/optcover/camera_poses": "geometry_msgs/msg/PoseArray",
        "/optcover/views": "geometry_msgs/msg/PoseStamped",
    }
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 8
    assert meta["custom_data"]["optcover.timeline"] == "measured"
    # what Humble's rosbag2 reads: offered_qos_profiles a YAML string, its policies integers
    qos = {}
    for t in meta["topics_with_message_count"]:
        text = t["topic_metadata"]["offered_qos_profiles"]
        assert isinstance(text, str)
        (profile,) = YAML(typ="safe").load(text)
        assert all(isinstance(profile[k], int) for k in ("history", "reliability", "durability"))
        qos[t["topic_metadata"]["name"]] = profile["durability"]
    transient_local, volatile = 1, 2  # rmw_qos_durability_policy_t
    assert qos["/optcover/route"] == qos["/optcover/camera_poses"] == transient_local
    assert qos["/optcover/base_goals"] == qos["/optcover/arm_trajectory"] == volatile


def test_same_plan_gives_byte_identical_bags(mission_plan, tmp_path):
    a = write_ros2_bag(mission_plan, tmp_path / "a" / "bag")
    b = write_ros2_bag(json.loads(json.dumps(mission_plan)), tmp_path / "b" / "bag")
    names = sorted(p.name for p in a.iterdir())
    assert names == ["bag.mcap", "metadata.yaml"] == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes()
    other = json.loads(json.dumps(mission_plan))
    other["mission"]["stops"][0]["settle_s"] += 0.5  # a stop longer: the rest of the bag moves
    other["mission"]["stops"][0]["total_s"] += 0.5
    c = write_ros2_bag(other, tmp_path / "c" / "bag")
    assert (c / "bag.mcap").read_bytes() != (a / "bag.mcap").read_bytes()


def test_options_start_time_frame_views_and_trajectory_stamps(mission_plan, tmp_path):
    start = 1_700_000_000 * 10**9
    options = Ros2Options(start_ns=start, frame_id="world", views=False, stamp_trajectories=False)
    topics = _by_topic(_read_mcap(write_ros2_bag(mission_plan, tmp_path / "bag", options)))
    assert "/optcover/views" not in topics
    expected = _expected(mission_plan)
    for (t, goal), e in zip(topics["/optcover/base_goals"], expected):
        assert t == start + round(e["arrive"] * 1e9) == _stamp(goal.header)
        assert goal.header.frame_id == "world"
    for (t, traj), e in zip(topics["/optcover/arm_trajectory"], expected):
        assert t == start + round(e["arm"] * 1e9) and _stamp(traj.header) == 0  # on receipt
    assert topics["/optcover/route"][0][0] == start


def test_continuous_joint_unwrapped_across_motions(tmp_path, mission_plan):
    """A motion ending a whole turn away from where the next starts (a continuous joint
    unwrapped along each motion) joins it without a jump; a real gap is refused."""
    plan = json.loads(json.dumps(mission_plan))
    qa, qv = np.array([0.0, 0.0, 0.0]), np.array([3.0, 0.5, -0.5])
    turned = qv + np.array([2 * np.pi, 0.0, 0.0])  # the first motion arrives unwrapped
    m0, m1 = smooth(qa, turned, 1.0, 4), smooth(qv, qa, 1.0, 4)
    stop = Stop(
        base=0, pose=np.array([*plan["bases"][0]["position"], plan["bases"][0]["yaw"]]),
        views=(0,), q=qv[None], leg_m=0.0, drive_s=0.0, turn_s=0.0, arm_s=2.0, capture_s=0.0,
        settle_s=0.0,
        motions=(Motion(DRIVE, 0, m0.q[[0, -1]], "straight", m0),
                 Motion(0, DRIVE, m1.q[[0, -1]], "straight", m1)),
    )  # fmt: skip
    plan["mission"] = mission_to_json(Mission(NAMES, qa, 0.01, (0.0, 0.0), (stop,)))
    topics = _by_topic(_read_rosbags(write_ros2_bag(plan, tmp_path / "bag")))
    ((_, traj),) = topics["/optcover/arm_trajectory"]
    q = np.array([p.positions for p in traj.points])
    assert len(q) == 7  # 4 + 4 samples, the shared one once (no dwell)
    np.testing.assert_allclose(q[:4], m0.q, atol=1e-12)
    np.testing.assert_allclose(q[4:], m1.q[1:] + [2 * np.pi, 0, 0], atol=1e-12)  # no jump
    gap = Stop(**{**stop.__dict__, "motions": (stop.motions[0], Motion(
        0, DRIVE, m1.q[[0, -1]], "straight", dataclasses.replace(m1, q=m1.q + 0.1)))})  # fmt: skip
    plan["mission"] = mission_to_json(Mission(NAMES, qa, 0.01, (0.0, 0.0), (gap,)))
    with pytest.raises(PlanFormatError, match=r"motions\[1\].*does not start where"):
        write_ros2_bag(plan, tmp_path / "gap")
    assert not (tmp_path / "gap").exists()


def test_plan_without_mission_has_route_goals_and_cameras_on_the_estimated_timeline(
    bare_plan, tmp_path, caplog
):
    plan = bare_plan
    with caplog.at_level(logging.WARNING, logger="optcover"):
        out = write_ros2_bag(plan, tmp_path / "bag")
    assert any("no mission" in r.getMessage() for r in caplog.records)
    topics = _by_topic(_read_mcap(out))
    assert "/optcover/arm_trajectory" not in topics
    assert len(topics["/optcover/camera_poses"][0][1].poses) == len(plan["viewpoints"])
    tm = plan["options"]["time_model"]
    arrive, expected = 0.0, []
    for i, b in enumerate(plan["bases"]):
        arrive += plan["route"]["legs"][i - 1]["length_m"] / tm["drive_speed"] if i else 0.0
        expected.append(arrive)
        arrive += tm["stop_s"] + tm["view_s"] * len(b["viewpoints"])
    got = [t for t, _ in topics["/optcover/base_goals"]]
    assert got == [round(a * 1e9) for a in expected]
    assert len(topics["/optcover/views"]) == len(plan["viewpoints"])
    assert _metadata(out)["custom_data"]["optcover.timeline"] == "estimated"


# ---------------------------------------------------------------------------------------------
# the Nav2 waypoints


def test_nav2_waypoints_in_the_panels_form(mission_plan, tmp_path):
    from ruamel.yaml import YAML

    path = write_nav2_waypoints(mission_plan, tmp_path / "wp.yaml")
    text = path.read_text()
    loaded = [YAML(typ="safe").load(text)]
    try:  # a YAML 1.1 reader too (PyYAML, like yaml-cpp's float rules), when installed
        import yaml

        loaded.append(yaml.safe_load(text))
    except ImportError:
        pass
    stops = mission_plan["mission"]["stops"]
    for data in loaded:
        waypoints = data["waypoints"]
        assert list(waypoints) == [f"waypoint{i}" for i in range(len(stops))]  # in file order
        for s, wp in zip(stops, waypoints.values()):
            x, y, yaw = s["pose"]
            assert wp["pose"] == [x, y, 0.0]  # exact: shortest round-trip digits
            w, qx, qy, qz = wp["orientation"]  # the panel's order: w first
            assert all(isinstance(v, float) for v in wp["orientation"])
            assert (qx, qy) == (0.0, 0.0)
            assert _same_angle(2 * math.atan2(qz, w), yaw)
    assert write_nav2_waypoints(mission_plan, tmp_path / "again.yaml").read_text() == text


def test_nav2_waypoints_without_mission_are_the_bases(bare_plan, tmp_path):
    from ruamel.yaml import YAML

    path = write_nav2_waypoints(bare_plan, tmp_path / "wp.yaml")
    waypoints = YAML(typ="safe").load(path.read_text())["waypoints"]
    assert [w["pose"][:2] for w in waypoints.values()] == [
        b["position"] for b in bare_plan["bases"]
    ]


# ---------------------------------------------------------------------------------------------
# bad input


def _broken(plan: dict, change) -> dict:
    plan = json.loads(json.dumps(plan))
    change(plan)
    return plan


def _set(path, value):
    def change(plan):
        obj = plan
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value

    return change


BROKEN = {
    "direction missing": (
        _set(["viewpoints", 0, "direction"], None),
        r"viewpoints\[0\]\.direction",
    ),
    "zero direction": (_set(["viewpoints", 1, "direction"], [0, 0, 0]), "nonzero"),
    "yaw not finite": (_set(["bases", 0, "yaw"], "north"), r"bases\[0\]\.yaw"),
    "bases not a list": (_set(["bases"], {}), "bases and viewpoints"),
    "stop of no base": (_set(["mission", "stops", 1, "base"], 99), r"stops\[1\]\.base 99"),
    "arm_s wrong": (_set(["mission", "stops", 0, "arm_s"], 1.0), r"stops\[0\]\.arm_s"),
    "motion missing": (
        lambda p: p["mission"]["stops"][0]["motions"].pop(),
        r"stops\[0\]: \d+ views need",
    ),
    "negative settle": (_set(["mission", "stops", 0, "settle_s"], -1.0), "non-negative"),
    "no stops key": (lambda p: p["mission"]["stops"][0].pop("motions"), "malformed mission"),
}


@pytest.mark.parametrize("name", list(BROKEN))
def test_malformed_plan_is_refused_and_nothing_written(mission_plan, tmp_path, name):
    change, message = BROKEN[name]
    plan = _broken(mission_plan, change)
    with pytest.raises(PlanFormatError, match=message):
        write_ros2_bag(plan, tmp_path / "bag")
    with pytest.raises(PlanFormatError, match=message):
        write_nav2_waypoints(plan, tmp_path / "wp.yaml")
    assert list(tmp_path.iterdir()) == []  # no bag, no temporary folder, no file


def test_bag_folder_must_be_new_or_empty(mission_plan, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not empty"):
        write_ros2_bag(mission_plan, tmp_path / "full")
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        write_ros2_bag(mission_plan, tmp_path / "file")
    with pytest.raises(ConfigError, match="must be named"):
        write_ros2_bag(mission_plan, " ")
    with pytest.raises(ConfigError, match="is a folder"):
        write_nav2_waypoints(mission_plan, tmp_path / "full")
    (tmp_path / "empty").mkdir()  # an empty folder is taken
    out = write_ros2_bag(mission_plan, tmp_path / "empty")
    assert (out / "empty.mcap").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file", "full"]


@pytest.mark.parametrize(
    "field,value",
    [(f, v) for f, c in constraints(Ros2Options).items() for v in c.invalid()]
    + [("frame_id", "map frame"), ("frame_id", "/map"), ("start_ns", 2**63)],
)
def test_bad_options_are_refused(mission_plan, tmp_path, field, value):
    with pytest.raises(ConfigError, match=field):
        write_ros2_bag(mission_plan, tmp_path / "bag", Ros2Options(**{field: value}))
    assert not (tmp_path / "bag").exists()


# ---------------------------------------------------------------------------------------------
# the command line


@pytest.fixture
def plan_file(mission_plan, tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(mission_plan))
    return path


def test_cli_export_start_time_and_zero_trajectory_stamps(plan_file, tmp_path):
    out, start = tmp_path / "bag", 5 * 10**9
    argv = ["export", str(plan_file), "--ros2-bag", str(out), "--start-ns", str(start)]
    assert main([*argv, "--trajectory-stamp", "zero"]) == 0
    topics = _by_topic(_read_rosbags(out))
    assert topics["/optcover/route"][0][0] == start
    assert all(_stamp(m.header) == 0 and t > start for t, m in topics["/optcover/arm_trajectory"])


def test_cli_export_writes_bag_and_waypoints(plan_file, tmp_path, capsys):
    out, wp = tmp_path / "bag", tmp_path / "wp.yaml"
    assert main(["export", str(plan_file), "--ros2-bag", str(out), "--waypoints", str(wp)]) == 0
    stdout = capsys.readouterr().out
    assert f"wrote ROS 2 bag {out}" in stdout and "arm trajectories" in stdout
    assert f"wrote Nav2 waypoints {wp}" in stdout
    n = len(json.loads(plan_file.read_text())["mission"]["stops"])
    topics = _by_topic(_read_rosbags(out))
    assert len(topics["/optcover/arm_trajectory"]) == n
    assert wp.read_text().count("  waypoint") == n


@pytest.mark.parametrize(
    "args,message",
    [
        ([], "needs --ros2-bag"),
        (["--ros2-bag", "{full}"], "not empty"),
        (["--waypoints", "{full}"], "--waypoints must name a file"),
        (["--ros2-bag", "{tmp}/bag", "--start-ns", "-1"], "ros2.start_ns must be"),
        (["--ros2-bag", "{tmp}/bag", "--trajectory-stamp", "now"], "invalid choice"),
        (["--ros2-bag", "{tmp}/bag", "--plan-is", "{plan}"], "unrecognized arguments"),
    ],
)
def test_cli_export_bad_input_exits_2_with_one_line(plan_file, tmp_path, capsys, args, message):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    fill = {"full": tmp_path / "full", "tmp": tmp_path, "plan": plan_file}
    argv = ["export", str(plan_file), *(a.format(**fill) for a in args)]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err
    assert not (tmp_path / "bag").exists()


def test_cli_export_of_a_broken_plan_exits_2(tmp_path, capsys, mission_plan):
    bad = tmp_path / "plan.json"
    for text in ("{not json", json.dumps(_broken(mission_plan, BROKEN["arm_s wrong"][0]))):
        bad.write_text(text)
        assert main(["export", str(bad), "--ros2-bag", str(tmp_path / "bag")]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith("optcover: error:")
    assert main(["export", str(tmp_path / "missing.json"), "--ros2-bag", str(tmp_path / "b")]) == 2
    assert "plan not found" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists() and not (tmp_path / "b").exists()


def test_cli_plan_writes_the_bag_after_the_plan(cube_stl, tmp_path, capsys):
    flags = [
        "--pipeline", "sequential", "--no-verify", "--d-min", "0.6", "--d-max", "2",
        "--incidence-deg", "30", "--fov-deg", "90", "--robot-radius", "0.5", "--arm-reach", "2",
        "--arm-base-height", "1", "--body-height", "0.4", "--min-height", "0.1",
        "--max-height", "4", "--samples", "60", "--roadmap-samples", "800", "--seed", "3",
    ]  # fmt: skip
    out, bag = tmp_path / "out", tmp_path / "bag"

    def run(out, bag):
        return main(["plan", str(cube_stl), *flags, "--out", str(out), "--no-pictures",
                     "--no-progress", "--ros2-bag", str(bag)])  # fmt: skip

    assert run(out, bag) == 0
    captured = capsys.readouterr()
    assert "no arm trajectory: the plan has no mission" in captured.out
    plan = json.loads((out / "plan.json").read_text())
    topics = _by_topic(_read_mcap(bag))
    assert len(topics["/optcover/base_goals"]) == len(plan["bases"])
    # a bag folder that is taken is refused before any planning
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "x").write_text("x")
    assert run(tmp_path / "o2", tmp_path / "taken") == 2
    assert "not empty" in capsys.readouterr().err and not (tmp_path / "o2").exists()
