"""The repair loop: viewpoints the robot cannot reach never stay in a plan."""

import types

import numpy as np
import pytest
import trimesh
from conftest import reach_all_options

from optcover import planner
from optcover.check.checker import check_plan
from optcover.config.options import PlannerOptions, replace
from optcover.plan.reasons import PairFailure, Reason
from optcover.robot.viewpoint_check import ViewpointCheck


class FakeVerifier:
    """Passes every viewpoint except the candidates in ``bad`` (as if IK failed for them)."""

    def __init__(self, robot, bad):
        self.params = robot
        self.bad = set(bad)
        self.footprint = None
        self.spec = types.SimpleNamespace(
            urdf="fake.urdf", camera_frame="cam", optical_axis="z", source=None
        )
        self.spec.to_json = lambda: {"urdf": "fake.urdf", "camera_frame": "cam"}
        self.n_checks = 0

    def check(self, key, base_xy, yaw, position, direction, q_init=None, quick=False):
        self.n_checks += 1
        ok = int(key) not in self.bad
        failure = None if ok else Reason(PairFailure.NO_IK, "scripted")
        return ViewpointCheck(ok, np.zeros(6), 0.0 if ok else 1.0, 0.0, True, failure)

    def find_base(self, roadmap, position, direction, tries=2):
        return None


@pytest.fixture
def cube():
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    box.apply_translation([0, 0, 1.5])
    return box


def replace_verify(problem, verify):
    import dataclasses

    return dataclasses.replace(problem, options=replace(problem.options, verify=verify))


def test_bundled_robot_plan_is_ik_verified_and_rechecks(tmp_path):
    box = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    box.apply_translation([0, 0, 0.9])
    path = tmp_path / "box.stl"
    box.export(path)
    options = PlannerOptions(samples=60, roadmap_samples=500, seed=2)
    plan = planner.plan(path, options)
    assert plan.n_viewpoints > 0 and plan.coverage["covered"] > 0
    for v in plan.viewpoints:
        ik = v.extra["ik"]
        assert ik["ok"] and ik["collision_free"]
        assert ik["position_error_m"] <= 1e-3 and ik["angle_error_deg"] <= 1.0
    assert plan.extra["verification"]["ik"] is True
    assert plan.robot["urdf"].endswith("mm_ur5e.urdf")
    route = plan.extra["route"]
    assert sorted(route["order"]) == list(range(plan.n_bases))
    assert route["length_m"] >= 0
    plan.save(tmp_path / "plan.json")
    report = check_plan(tmp_path / "plan.json")
    assert report.ok, report.format_report()


def test_unverified_plan_says_so(cube):
    plan = planner.plan(cube, reach_all_options())
    assert plan.extra["verification"] == {"ik": False, "collision": False}
    assert all("ik" not in v.extra for v in plan.viewpoints)
