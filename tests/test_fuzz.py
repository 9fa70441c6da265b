"""Fuzzing: random small meshes and random valid options either plan (and the plan passes the
independent checker) or are refused for a defect the generator put in on purpose (a MeshError
naming it); any other error fails, an InternalError above all. Each test asserts that a minimum
share of its examples gave a checked plan. Also damaged files to the mesh loader. (Random option
values to the validator: tests/test_options.py.)

Set ``OPTCOVER_FUZZ_EXAMPLES`` to run more examples than the default (for a long hunt).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from optcover import planner
from optcover.check.checker import check_plan
from optcover.config.options import (
    PlannerOptions,
    PoolOptions,
    RobotParams,
    SensorModel,
    replace,
    validate_options,
)
from optcover.config.stages import MissionOptions
from optcover.errors import MeshError
from optcover.structure.surface import load_surface

N_PLAN = int(os.environ.get("OPTCOVER_FUZZ_EXAMPLES", "30"))
N_FAST = max(N_PLAN, 60)
HUNT = "OPTCOVER_FUZZ_EXAMPLES" in os.environ
FUZZ = settings(
    deadline=None,
    derandomize=not HUNT,  # the same examples on every run: a failure in CI is a failure here too
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# ---------------------------------------------------------------------------------------------
# meshes


def _box(extents, center):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(center)
    return np.asarray(box.vertices), np.asarray(box.faces)


_coord = st.floats(-3.0, 3.0, allow_nan=False)
_height = st.floats(0.0, 4.0, allow_nan=False)

_boxes = st.builds(
    lambda ext, x, y, z: _box(ext, (x, y, z + ext[2] / 2)),
    st.tuples(*[st.floats(0.05, 2.5)] * 3),
    _coord,
    _coord,
    st.floats(0.0, 3.0),
)

_triangles = st.builds(
    lambda pts: (np.asarray(pts, float).reshape(-1, 3), np.arange(len(pts)).reshape(-1, 3)),
    st.integers(1, 6).flatmap(
        lambda n: st.lists(st.tuples(_coord, _coord, _height), min_size=3 * n, max_size=3 * n)
    ),
)

_walls = st.builds(  # a thin vertical quad (two triangles): projects to a segment on the floor
    lambda x0, y0, x1, y1, z0, h: (
        np.array([[x0, y0, z0], [x1, y1, z0], [x1, y1, z0 + h], [x0, y0, z0 + h]], float),
        np.array([[0, 1, 2], [0, 2, 3]]),
    ),
    _coord,
    _coord,
    _coord,
    _coord,
    st.floats(0.0, 2.0),
    st.floats(0.1, 2.5),
)


@st.composite
def meshes(draw):
    """A small triangle soup: boxes, walls and random triangles, with defects mixed in."""
    parts = draw(st.lists(st.one_of(_boxes, _triangles, _walls), min_size=1, max_size=3))
    vertices, faces = [], []
    offset = 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    vertices = np.vstack(vertices)
    faces = np.vstack(faces)
    n = len(faces)
    rows = st.integers(0, n - 1)
    flip = draw(st.lists(rows, max_size=n, unique=True))
    faces[flip] = faces[flip][:, ::-1]  # flipped normals
    dup = draw(st.lists(rows, max_size=3))
    faces = np.vstack([faces, faces[dup]])  # duplicated faces
    n_zero = draw(st.integers(0, 2))  # zero-area faces: a repeated vertex, or three on a line
    for k in range(n_zero):
        a, b = faces[k % n][:2]
        if k % 2:
            vertices = np.vstack([vertices, 0.5 * (vertices[a] + vertices[b])])
            faces = np.vstack([faces, [a, b, len(vertices) - 1]])
        else:
            faces = np.vstack([faces, [a, a, b]])
    # far from the origin now and then (site coordinates): float32 files lose precision there
    vertices[:, :2] += draw(st.sampled_from([0.0, 0.0, 0.0, 0.0, 150.0, -2500.0]))
    # snap to float32: the STL file stores float32, so the planner and the checker see the same mesh
    return vertices.astype(np.float32).astype(float), faces


# ---------------------------------------------------------------------------------------------
# options


@st.composite
def options(draw, verify=False):
    d_min = draw(st.floats(0.0, 1.5))
    sensor = SensorModel(
        d_min=d_min,
        d_max=d_min + draw(st.floats(0.2, 2.5)),
        incidence_deg=draw(st.floats(5.0, 85.0)),
        fov_deg=draw(st.floats(20.0, 170.0)),
    )
    if verify:  # the bundled robot: its model decides reach and shoulder height
        robot = RobotParams()
    else:
        robot = RobotParams(
            radius=draw(st.floats(0.2, 1.0)),
            arm_reach=draw(st.floats(0.4, 2.5)),
            arm_base_height=draw(st.floats(0.1, 1.5)),
            body_height=draw(st.floats(0.0, 1.0)),
        )
    lo = draw(st.floats(0.0, 1.0))
    strategy = draw(st.sampled_from(["greedy_random", "greedy", "ilp", "lp"]))
    return PlannerOptions(
        sensor=sensor,
        robot=robot,
        min_height=lo,
        max_height=lo + draw(st.floats(0.3, 3.5)),
        samples=draw(st.integers(20, 60)),
        roadmap_samples=draw(st.integers(200, 400)),
        roadmap_neighbors=draw(st.integers(1, 12)),
        keep_per_seed=draw(st.integers(1, 10)),
        strategy=strategy,
        # the set-cover strategies solve the joint "views" order only
        objective="views"
        if strategy != "ilp"
        else draw(st.sampled_from(["time", "views", "bases"])),
        pipeline=draw(st.sampled_from(["joint", "sequential"])),
        pool=PoolOptions(candidates_per_patch=draw(st.integers(2, 16))),
        seed=draw(st.integers(0, 2**32)),
        max_edge=draw(st.one_of(st.none(), st.floats(0.4, 2.0))),
        clearance=draw(st.floats(0.0, 0.3)),
        max_candidates=draw(st.one_of(st.none(), st.integers(1, 200))),
        time_limit=5.0,
        verify=verify,
        # the mission (on with the robot): small work limits, the tolerance on or off
        mission=MissionOptions(
            enabled=verify and draw(st.booleans()),
            planner_iterations=draw(st.integers(10, 60)),
            max_resolves=draw(st.integers(0, 1)),
            base_tolerance_xy_m=draw(st.sampled_from([0.0, 0.05])),
            base_tolerance_yaw_deg=draw(st.sampled_from([0.0, 3.0])),
        ),
    )


#: What a generated mesh may be refused for (the generator mixes in defects on purpose): nothing
#: else. Any other OptcoverError, and every InternalError, fails the test.
MESH_REFUSALS = ("degenerate", "would subdivide the mesh")


def _plan_and_check(mesh, opts, suffix=".stl"):
    """Plan ``mesh`` with ``opts`` and check the plan independently.

    Returns the plan, or None if the mesh was refused for a defect the generator puts in on purpose
    (all faces degenerate, too many points after subdivision). Options are valid by construction.
    """
    validate_options(opts)
    vertices, faces = mesh
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"fuzz{suffix}"
        trimesh.Trimesh(vertices, faces, process=False).export(path)
        try:
            plan = planner.plan(path, opts)
        except MeshError as exc:
            assert any(word in str(exc) for word in MESH_REFUSALS), str(exc)
            return None
        out = plan.save(Path(tmp) / "plan.json")  # strict JSON: no NaN may slip through
        report = check_plan(out, path)
        assert report.ok, report.format_report()
        cov = plan.coverage
        assert 0 <= cov["covered"] <= cov["n_points"]
        assert len(cov["uncoverable"]) == cov["n_points"] - cov["covered"]
        assert len(cov["uncoverable_reason"]) == len(cov["uncoverable"])
        return plan


def _assert_share(outcomes, planned: float, covering: float = 0.0):
    """At least ``planned`` of the examples gave a checked plan, ``covering`` one covering a point:
    a generator that only makes refused meshes tests nothing."""
    plans = [p for p in outcomes if p is not None]
    seen = [p for p in plans if p.coverage["covered"] > 0]
    n = len(outcomes)
    assert n > 0
    assert len(plans) >= planned * n, f"{len(plans)} of {n} examples planned"
    assert len(seen) >= covering * n, f"{len(seen)} of {n} examples covered a point"


# a floating box that every option set can see part of, and one far above the robot
_CUBE = _box((1.0, 1.0, 1.0), (0.0, 0.0, 1.5))
_HIGH = _box((1.0, 1.0, 1.0), (0.0, 0.0, 30.0))


def _join(*parts):
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(np.asarray(v, float))
        faces.append(np.asarray(f) + offset)
        offset += len(v)
    return np.vstack(vertices).astype(np.float32).astype(float), np.vstack(faces)


# what the fuzzer found (each failed before its fix)
_SMALL = PlannerOptions(
    sensor=SensorModel(d_min=0.0, d_max=1.0, incidence_deg=5.0, fov_deg=20.0),
    robot=RobotParams(radius=1.0, arm_reach=1.0, arm_base_height=1.0, body_height=0.0),
    min_height=0.0,
    max_height=1.0,
    samples=20,
    roadmap_samples=200,
    roadmap_neighbors=1,
    keep_per_seed=1,
    clearance=0.0,
    verify=False,
)
_WALL = (
    np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]], float),
    np.array([[0, 1, 2], [0, 2, 3]]),
)
FOUND = {
    # a box standing on the floor with body_height 0: its footprint was empty, bases stood in it
    "box on the floor": (_box((1.0, 1.0, 1.0), (0.0, 0.0, 0.5)), _SMALL),
    # a sliver (a face through the midpoint of an edge, rounded to float32) subdivided by max_edge:
    # its points lay off the face as the checker measures it
    "sliver": (
        _join(
            _box((1.0, 1.0, 2.0), (0.0, 0.0, 1.62235653)),
            _box((1.0, 1.0, 1.0), (0.0, 0.0, 0.5)),
            (
                [[0.5, -0.5, 0.62235653], [-0.5, -0.5, 2.62235653], [0.0, -0.5, 1.62235653]],
                [[0, 1, 2]],
            ),
        ),
        replace(_SMALL, max_edge=1.0),
    ),
    # a wall on the floor beside a box, body_height 0: bases stood in the box's footprint; and a
    # footprint of polygons and a segment (a shapely GeometryCollection, which has no boundary)
    # crashes base placement
    "wall beside a box": (
        _join(_box((1.0, 0.5, 0.25), (0.0, 0.0, 0.125)), _WALL),
        replace(
            _SMALL,
            robot=RobotParams(radius=0.25, arm_reach=0.5, arm_base_height=1.0, body_height=0.0),
        ),
    ),
    # a face touching the floor at one vertex: its footprint is a point, which must still be an
    # obstacle with a geometry
    "face touching the floor": (
        (np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0]]), np.array([[0, 1, 2]])),
        _SMALL,
    ),
}


@pytest.mark.parametrize("name", sorted(FOUND))
def test_found_by_fuzzing(name):
    mesh, opts = FOUND[name]
    plan = _plan_and_check(mesh, opts)
    assert plan is not None and plan.coverage["covered"] > 0


def test_found_by_fuzzing_degenerate_face_on_the_floor_with_robot():
    """A zero-area face low down (a duplicated vertex): the checker counts it, the planner not."""
    v = np.array(
        [[-3.0, 0.53127378, 0.0], [1.05, 0.0, 0.20406458], [-3.0, 0.53127378, 0.0],
         [1.0640496, 2.43903637, 0.0], [0.92, 0.0, 0.0], [0.92, 0.0, 1.99873149],
         [1.0640496, 2.43903637, 1.99873149]]
    )  # fmt: skip
    f = np.array([[2, 1, 0], [3, 4, 5], [3, 5, 6], [2, 1, 0]])
    opts = PlannerOptions(
        sensor=SensorModel(d_min=0.0, d_max=0.5, incidence_deg=67.4, fov_deg=20.0),
        min_height=0.59,
        max_height=3.34,
        samples=26,
        strategy="ilp",
        seed=23970,
        max_edge=1.43,
        roadmap_samples=281,
        roadmap_neighbors=1,
        keep_per_seed=1,
        max_candidates=9,
        time_limit=5.0,
        verify=True,
    )
    plan = _plan_and_check((v.astype(np.float32).astype(float), f), opts)
    assert plan is not None and plan.extra["verification"]["ik"]


def test_random_meshes_plan_or_raise():
    outcomes = []

    @settings(FUZZ, max_examples=N_PLAN)
    @given(mesh=meshes(), opts=options(), suffix=st.sampled_from([".stl", ".ply", ".obj"]))
    @example(
        mesh=_CUBE,
        opts=PlannerOptions(samples=30, roadmap_samples=200, verify=False),
        suffix=".stl",
    )
    @example(
        mesh=_HIGH,
        opts=PlannerOptions(samples=30, roadmap_samples=200, verify=False),
        suffix=".stl",
    )
    def run(mesh, opts, suffix):
        outcomes.append(_plan_and_check(mesh, opts, suffix))

    run()
    _assert_share(outcomes, planned=0.5, covering=0.25)


def test_random_meshes_with_robot_verification():
    outcomes = []

    @settings(FUZZ, max_examples=max(2, N_PLAN // 10))
    @given(mesh=meshes(), opts=options(verify=True))
    @example(mesh=_CUBE, opts=PlannerOptions(samples=30, roadmap_samples=200, verify=True))
    def run(mesh, opts):
        plan = _plan_and_check(mesh, opts)
        assert plan is None or plan.extra["verification"]["ik"]
        outcomes.append(plan)

    run()
    _assert_share(outcomes, planned=0.5, covering=0.25)


# ---------------------------------------------------------------------------------------------
# the loader and the validator alone (fast: many examples)

_GOOD = {}


def _good_file(suffix: str) -> bytes:
    if suffix not in _GOOD:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"box{suffix}"
            trimesh.creation.box().export(path)
            _GOOD[suffix] = path.read_bytes()
    return _GOOD[suffix]


def test_corrupted_files_load_or_raise_mesh_error():
    """Cut, overwritten or random bytes (plain or gzip-compressed) either load as a valid surface or
    are refused with a MeshError: no other error. A fair share of the damaged files must still load
    (another digit in a number, mostly), or the loader would be tested on refusals alone."""
    import gzip

    outcomes = []

    @settings(FUZZ, max_examples=N_FAST)
    @given(
        suffix=st.sampled_from([".stl", ".ply", ".obj", ".off", ".glb", ".stl.gz"]),
        damage=st.sampled_from(["digits", "cut", "noise", "cut and noise", "garbage"]),
        cut=st.floats(0.0, 1.0),
        noise=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=1, max_size=8),
        raw=st.binary(max_size=300),
    )
    def run(suffix, damage, cut, noise, raw):
        inner = suffix.removesuffix(".gz")
        data = bytearray(raw if damage == "garbage" else _good_file(inner))
        if "cut" in damage:
            data = data[: max(1, int(len(data) * cut))]
        if "noise" in damage:
            for where, value in noise:
                data[int(where * (len(data) - 1))] = value
        if damage == "digits":  # another digit in a number: must still load (or be degenerate)
            digits = [i for i, b in enumerate(data) if 48 <= b <= 57]
            for where, value in noise if digits else ():
                data[digits[int(where * (len(digits) - 1))]] = 48 + value % 10
        if suffix.endswith(".gz"):
            data = gzip.compress(bytes(data))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"f{suffix}"
            path.write_bytes(bytes(data))
            try:
                surface = load_surface(path)
            except MeshError:
                outcomes.append(False)
                return
        assert surface.n_points > 0
        assert np.isfinite(surface.points).all() and np.isfinite(surface.normals).all()
        assert (surface.areas > 0).all()
        assert np.allclose(np.linalg.norm(surface.normals, axis=1), 1.0)
        outcomes.append(True)

    run()
    assert sum(outcomes) >= 0.1 * len(outcomes), f"{sum(outcomes)} of {len(outcomes)} loaded"
    assert not all(outcomes)


def test_found_by_fuzzing_rays_far_from_the_origin_hit_occluders_near_their_edges():
    """At 2.5 km from the origin, trimesh rounded camera positions to float32 (0.1 mm) before
    casting: rays passing within a few mm of an occluder's edge went through it."""
    from optcover.views.visibility import RayCaster

    occluder = np.array(
        [[-2500.0, -2500.0, 1.0], [-2500.0, -2500.0, 0.75], [-2502.3965, -2498.4316, 2.78125]]
    )
    target = np.array(
        [
            [-2498.0, -2500.0, 1.7305],
            [-2502.7734, -2500.0, 3.2807],
            [-2501.7273, -2498.7568, 3.3705],
        ]
    )
    mesh = trimesh.Trimesh(np.vstack([occluder, target]), [[0, 1, 2], [3, 4, 5]], process=False)
    rng = np.random.default_rng(0)
    n = 400_000
    origins = np.array([-2501.99255, -2498.4117, 0.706899]) + rng.uniform(-0.05, 0.05, (n, 3))
    targets = rng.dirichlet([1, 1, 1], n) @ target
    # where each segment crosses the occluder's plane, in float64; keep those clearly inside it
    normal = np.cross(occluder[1] - occluder[0], occluder[2] - occluder[0])
    delta = targets - origins
    s = ((occluder[0] - origins) @ normal) / (delta @ normal)
    cross = origins + s[:, None] * delta
    bary = trimesh.triangles.points_to_barycentric(np.repeat(occluder[None], n, 0), cross)
    edge = np.linalg.norm(occluder - np.roll(occluder, -1, axis=0), axis=1)
    # distance to each edge from the barycentric coordinate opposite it: b_k * 2 area / |edge|
    area2 = np.linalg.norm(normal)
    margin = (bary * (area2 / np.roll(edge, -1))[None, :]).min(axis=1)
    blocked = (s > 0.01) & (s < 0.99) & (bary.min(axis=1) > 0) & (margin > 3e-4)
    assert blocked.sum() > 1000
    caster = RayCaster(mesh)
    assert not caster.unoccluded(origins[blocked], targets[blocked]).any()
