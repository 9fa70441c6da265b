"""`optcover check` re-checks a plan's mission: a real small plan passes; each tampering is caught
by the check that names it."""

from __future__ import annotations

import copy
import itertools
import json

import numpy as np
import pytest
import trimesh

from optcover.check import check_plan
from optcover.cli import main
from optcover.plan.packed import pack, unpack


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    """A plan of a 0.6 m box with the bundled robot and its mission (planned once; views within
    0.7 m keep its bases within the arm's reach of the box, so a waypoint can be moved into it)."""
    tmp = tmp_path_factory.mktemp("mission_check")
    mesh = trimesh.creation.box(extents=(0.6, 0.6, 0.8))
    mesh.apply_translation((0, 0, 0.4))
    path = tmp / "box.stl"
    mesh.export(path)
    out = tmp / "out"
    code = main(
        ["plan", str(path), "--out", str(out), "--no-pictures", "--point-spacing", "0.15",
         "--d-max", "0.7", "--no-progress"]
    )  # fmt: skip
    assert code == 0
    return out / "plan.json"


@pytest.fixture
def plan(plan_file):
    return json.loads(plan_file.read_text())


def _failed(plan, plan_file) -> dict:
    report = check_plan(plan, plan_path=plan_file)
    return {c.name: c for c in report.checks if not c.ok}


def _motion(plan):
    """A stop with views and its first motion (drive pose -> first view)."""
    stop = next(s for s in plan["mission"]["stops"] if s["views"])
    return stop, stop["motions"][0]


def test_the_planned_mission_passes_every_check(plan, plan_file):
    report = check_plan(plan, plan_path=plan_file)
    assert report.ok, report.format_report()
    for name in ("mission_continuity", "mission_limits", "mission_collision",
                 "mission_tolerance", "mission_times"):  # fmt: skip
        assert report[name].n_checked > 0 and not report[name].skipped


def test_a_waypoint_moved_into_the_structure_is_caught(plan, plan_file):
    # the stop nearest the box (at the origin)
    stops = [s for s in plan["mission"]["stops"] if s["views"]]
    stop = min(stops, key=lambda s: np.hypot(*plan["bases"][s["base"]]["position"]))
    motion = stop["motions"][0]
    k = stop["base"]
    path = unpack(motion["path"], "f").reshape(-1, 6)
    # a configuration reaching into the box (0.6 m cube at the origin): the arm stretched
    # towards it from the base, found by the checker's own collision model
    from optcover.check.mission import _Robot

    tmp = copy.deepcopy(plan)
    rb = _Robot(tmp, _triangles(plan_file, plan), plan_file.parent, _Dummy())
    base = plan["bases"][k]
    # the arm stretched out horizontally, swept round the base: some pan angle hits the box
    grid = itertools.product(np.linspace(-np.pi, np.pi, 37), (0.0, -0.5, -1.0, 0.5), (0.0, 0.5))
    for pan, lift, elbow in grid:
        q = np.array([pan, lift, elbow, 0.0, 0.0, 0.0])
        contacts = rb.checker.contacts(rb.full(q), base["position"], base["yaw"])
        if any("structure" in c for c in contacts):
            break
    else:
        raise AssertionError("no stretched configuration reaches the box")
    bad = np.vstack([path[:1], q[None], path[-1:]])
    motion["path"] = pack(bad, "<f8")
    # keep the trajectory on the tampered path so only the collision is wrong
    tr = motion["trajectory"]
    n = len(unpack(tr["t"], "f"))
    s = np.linspace(0, 2, n)
    qs = np.where(s[:, None] <= 1, bad[0] + s[:, None] * (bad[1] - bad[0]),
                  bad[1] + (s[:, None] - 1) * (bad[2] - bad[1]))  # fmt: skip
    tr["q"] = pack(qs, "<f8")
    failed = _failed(plan, plan_file)
    assert "mission_collision" in failed
    assert "structure" in " ".join(failed["mission_collision"].examples)


def test_a_velocity_over_its_limit_is_caught(plan, plan_file):
    _, motion = _motion(plan)
    qd = unpack(motion["trajectory"]["qd"], "f").reshape(-1, 6).copy()
    qd[len(qd) // 2, 0] = 10.0  # rad/s; the URDF allows pi
    motion["trajectory"]["qd"] = pack(qd, "<f8")
    failed = _failed(plan, plan_file)
    assert set(failed) == {"mission_limits"}
    assert "velocity" in failed["mission_limits"].examples[0]


def test_a_views_q_swapped_is_caught(plan, plan_file):
    stop = next(s for s in plan["mission"]["stops"] if len(s["views"]) >= 1)
    q = unpack(stop["q"], "f").reshape(-1, 6).copy()
    q[0] = q[0] + np.array([0.3, 0, 0, 0, 0, 0])  # another configuration for the first view
    stop["q"] = pack(q, "<f8")
    failed = _failed(plan, plan_file)
    assert "mission_continuity" in failed
    text = " ".join(failed["mission_continuity"].examples)
    assert "executed q" in text or "puts the camera" in text


def test_a_stops_time_shortened_is_caught(plan, plan_file):
    stop = next(s for s in plan["mission"]["stops"] if s["views"])
    stop["arm_s"] -= 2.0
    stop["total_s"] -= 2.0
    failed = _failed(plan, plan_file)
    assert set(failed) == {"mission_times"}
    assert "arm_s" in failed["mission_times"].examples[0]


class _Dummy:
    def fail(self, message):  # pragma: no cover - only on malformed robot keys
        raise AssertionError(message)


def _triangles(plan_file, plan):
    from optcover.check.parse import resolve_path

    mesh = trimesh.load(resolve_path(plan["mesh"]["path"], plan_file.parent))
    return np.asarray(mesh.triangles)
