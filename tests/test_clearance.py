"""The conservative tolerance check (optcover.mission.clearance) never calls a colliding
configuration free, and agrees with the exact 9-pose check."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from optcover.mission.clearance import ToleranceChecker
from optcover.mission.distance import StructureDistance
from optcover.mission.sweep import joint_bounds
from optcover.robot import RobotModel, structure_bvh
from optcover.robot.capsules import segment_distances
from optcover.robot.collision import in_collision_at_poses
from optcover.robot.tolerance import tolerance_corners

#: The base pose the checks are made from (off the origin and turned: the base frame is not the
#: world's)
CENTRE = (-0.15, 0.1, 0.35)


def _draws(model, seed: int, n: int) -> np.ndarray:
    """``n`` joint values drawn uniformly within the limits (revolute ones within +-3.1 rad)."""
    lo, hi, _ = joint_bounds(model)
    rng = np.random.default_rng(seed)
    return rng.uniform(np.maximum(lo, -3.1), np.minimum(hi, 3.1), (n, model.nv))


def _free_at(model, values, poses, structure, margin: float = 0.0) -> np.ndarray:
    """``(n,) bool``: the exact check (every pose) of each of the joint values ``values``."""
    return np.array([
        not in_collision_at_poses(model, model.configuration(v), poses, structure, margin).collides
        for v in values
    ])  # fmt: skip


@pytest.fixture(scope="module")
def setup():
    model = RobotModel.from_spec(None)
    box = trimesh.creation.box(extents=(0.4, 2.0, 1.6))
    box.apply_translation((1.1, 0.0, 0.8))
    structure = structure_bvh(box)
    return model, structure, StructureDistance(structure)


def test_segment_distances_known_answers():
    p0, p1 = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]])
    q0, q1 = np.array([[0.5, 1, -1]]), np.array([[0.5, 1, 1]])
    assert segment_distances(p0, p1, q0, q1)[0] == pytest.approx(1.0)
    # parallel, offset beyond the end; and a point
    assert segment_distances(p0, p1, np.array([[2.0, 1, 0]]), np.array([[3.0, 1, 0]]))[
        0
    ] == pytest.approx(math.sqrt(2))
    assert segment_distances(p0, p0, q0, q1)[0] == pytest.approx(math.hypot(0.5, 1))
    # a segment and a point (the capsule of a mesh or a sphere), in both orders
    point = np.array([[0.7, 0.3, 0.4]])
    assert segment_distances(p0, p1, point, point)[0] == pytest.approx(0.5)
    assert segment_distances(point, point, p0, p1)[0] == pytest.approx(0.5)
    assert segment_distances(p0, p1, np.array([[1.3, 0, 0.4]]), np.array([[1.3, 0, 0.4]]))[
        0
    ] == pytest.approx(0.5)


def test_segment_distances_agree_with_a_dense_search():
    rng = np.random.default_rng(5)
    n = 400
    p0, p1, q0 = (rng.normal(size=(n, 3)) for _ in range(3))
    q1 = np.where(rng.random((n, 1)) < 0.3, q0, rng.normal(size=(n, 3)))  # some points
    p1 = np.where(rng.random((n, 1)) < 0.2, p0, p1)
    s = np.linspace(0, 1, 201)
    P = p0[:, None] + s[None, :, None] * (p1 - p0)[:, None]
    Q = q0[:, None] + s[None, :, None] * (q1 - q0)[:, None]
    dense = np.linalg.norm(P[:, :, None] - Q[:, None], axis=-1).min(axis=(1, 2))
    got = segment_distances(p0, p1, q0, q1)
    assert np.all(got <= dense + 1e-9)  # never more than the true distance
    assert np.all(got >= dense - 0.02)  # the dense search's resolution


def test_the_distance_field_is_a_lower_bound(setup):
    _, structure, field = setup
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.5, -1.5, 0], [2.5, 1.5, 2], (2000, 3))
    closest, true, _ = trimesh.proximity.closest_point_naive(structure.mesh, points)
    assert np.all(field.lower_bound(points) <= true + 1e-9)


def test_no_colliding_configuration_is_called_free(setup):
    model, structure, field = setup
    poses = tolerance_corners(CENTRE[:2], CENTRE[2], 0.05, 3.0)
    checker = ToleranceChecker(model, structure, poses, 0.0, field)
    values = _draws(model, 1, 300)
    exact = _free_at(model, values, poses, structure)
    fast = checker.level1(values)
    assert not np.any(fast & ~exact)
    assert fast.sum() > 0.5 * exact.sum()  # it decides most free configurations itself
    assert [checker.valid(v) for v in values] == exact.tolist()


def test_segments_agree_with_the_exact_check_of_every_sample(setup):
    """all_free's certificates (a sample level 2 proved free vouches for its neighbours) never
    call a segment free that holds a colliding sample, and call free every segment whose samples
    all are."""
    from optcover.mission.sweep import segment_samples, sweep_radii

    model, structure, field = setup
    poses = tolerance_corners(CENTRE[:2], CENTRE[2], 0.05, 3.0)
    checker = ToleranceChecker(model, structure, poses, 0.01, field)
    lo, hi, _ = joint_bounds(model)
    lo, hi = np.maximum(lo, -3.1), np.minimum(hi, 3.1)
    radii = sweep_radii(model)
    rng = np.random.default_rng(7)
    from optcover.robot.collision import in_collision

    # segments that start near the structure (within 15 cm, free at the centre)
    starts = []
    while len(starts) < 24:
        q = rng.uniform(lo, hi)
        report = in_collision(
            model, model.configuration(q), CENTRE[:2], CENTRE[2], structure, 0.01, distance=True
        )
        if not report.collides and report.min_distance < 0.15:
            starts.append(q)
    agreed = {True: 0, False: 0}
    for qa in starts:
        qb = np.clip(qa + rng.normal(0, 0.25, model.nv), lo, hi)
        samples = segment_samples(qa, qb, radii, 0.02)
        exact = all(
            not in_collision_at_poses(
                model, model.configuration(v), poses, structure, 0.01
            ).collides
            for v in samples
        )
        assert checker.all_free(samples) == exact
        agreed[exact] += 1
    assert agreed[True] >= 3 and agreed[False] >= 3  # both kinds of segment were tried
    assert checker.counts["certified"] > 0, (checker.counts, agreed)  # the certificates were used


def test_box_gaps_never_exceed_the_true_gap(setup):
    """The gap of a self-collision pair with a box (the box itself against the other shape's
    capsule) is a lower bound of the exact distance between the two shapes."""
    import fcl

    model, structure, field = setup
    checker = ToleranceChecker(model, structure, tolerance_corners((0, 0), 0, 0.05, 3.0))
    bounds = checker.bounds
    assert len(bounds.boxed)  # the bundled robot's base plate is a box
    values = _draws(model, 3, 200)
    local, frames = bounds.capsules(values)
    gaps = bounds.box_gaps(local, frames)  # (n, b)
    objs, shapes = model.fcl_solids(), model.shapes
    tight = 0
    for n in range(len(values)):
        for b, (_, box, other) in enumerate(bounds.boxed):
            for k in (box, other):
                T = frames[n, k] @ shapes[k].origin
                objs[k].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
            request = fcl.DistanceRequest()
            true = fcl.distance(objs[box], objs[other], request, fcl.DistanceResult())
            if true > 0:  # fcl gives no depth for shapes that overlap
                assert gaps[n, b] <= true + 1e-9
                tight += gaps[n, b] > true - 0.02 - 2 * bounds.radius[other]
    assert tight > 0


def test_a_long_free_segment_is_vouched_for_by_few_samples(setup):
    """Far from everything, the samples level 1 proves free vouch for their neighbours: most of
    a long free segment is not checked on its own, and the answer is the exact one."""
    from optcover.mission.sweep import segment_samples, sweep_radii

    model, structure, field = setup
    poses = tolerance_corners((-3.0, 0.0), math.pi, 0.05, 3.0)  # the structure behind the base
    checker = ToleranceChecker(model, structure, poses, 0.0, field)
    qa = model.joint_values(model.drive_pose)
    qb = qa.copy()
    qb[0] += 1.0  # the arm's first joint turns, folded
    samples = segment_samples(qa, qb, sweep_radii(model), 0.01)
    exact = all(
        not in_collision_at_poses(model, model.configuration(v), poses, structure).collides
        for v in samples
    )
    assert exact and checker.all_free(samples)
    assert checker.counts["certified"] > len(samples) / 2
    assert checker.counts["level1"] + checker.counts["certified"] == len(samples)


def test_a_colliding_segment_is_refused_after_a_few_samples(setup):
    """A segment through the structure is found colliding in its first chunk of samples."""
    from optcover.mission.clearance import CHUNK
    from optcover.mission.sweep import segment_samples, sweep_radii

    model, structure, field = setup
    poses = tolerance_corners(CENTRE[:2], CENTRE[2], 0.05, 3.0)
    checker = ToleranceChecker(model, structure, poses, 0.0, field)
    lo, hi, _ = joint_bounds(model)
    rng = np.random.default_rng(4)
    while True:  # a colliding configuration and a free one
        a, b = rng.uniform(np.maximum(lo, -3.1), np.minimum(hi, 3.1), (2, model.nv))
        if not checker.valid(a) and checker.valid(b):
            break
    checker.counts.update(level1=0, level2=0, certified=0, exact=0)
    checker._memo.clear()
    samples = segment_samples(b, a, sweep_radii(model), 0.01)
    assert len(samples) > 4 * CHUNK
    assert not checker.all_free(samples)
    assert sum(checker.counts.values()) <= CHUNK


def test_surface_samples_leave_no_point_of_the_surface_farther_than_their_spacing():
    from scipy.spatial import cKDTree

    from optcover.structure.surface import surface_samples

    mesh = trimesh.creation.annulus(r_min=0.3, r_max=0.5, height=0.7)  # long thin faces
    mesh.vertices[:, 0] *= 3.0
    for spacing in (0.05, 0.13):
        samples = surface_samples(mesh.vertices, mesh.faces, spacing)
        points, _ = trimesh.sample.sample_surface(mesh, 5000, seed=1)
        gap, _ = cKDTree(samples).query(np.vstack([points, mesh.vertices]))
        assert gap.max() <= spacing + 1e-12
        assert len(samples) < 40 * mesh.area / spacing**2  # not wastefully many


def _bumpy_wall(n: int = 241) -> trimesh.Trimesh:
    """A 1.2 m square wall facing the robot at x = 0.9 m, with bumps of 8 mm every 2 cm: a coarser
    copy smooths them, so the bumps' tips lie outside the copy's surface."""
    ys, zs = np.meshgrid(np.linspace(-0.6, 0.6, n), np.linspace(0.2, 1.4, n))
    xs = 0.9 + 0.008 * np.cos(2 * np.pi * ys / 0.02) * np.cos(2 * np.pi * zs / 0.02)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = (idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(),
                  idx[1:, 1:].ravel())  # fmt: skip
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return trimesh.Trimesh(np.stack([xs, ys, zs], -1).reshape(-1, 3), faces, process=False)


@pytest.fixture(scope="module")
def coarse():
    """The bumpy wall collided as a coarser copy (the large-mesh path): only the copy's deviation
    keeps the checks conservative."""
    model = RobotModel.from_spec(None)
    wall = _bumpy_wall()
    structure = structure_bvh(wall, max_faces=5000)
    assert structure.copy is not None and structure.deviation > 0.01
    return model, structure_bvh(wall), structure, StructureDistance(structure)


def test_the_distance_field_of_a_coarse_copy_is_a_lower_bound(coarse):
    import fcl

    _, exact, structure, field = coarse
    rng = np.random.default_rng(0)
    points = rng.uniform([0.6, -0.7, 0.1], [1.2, 0.7, 1.5], (400, 3))  # near the wall
    dot = fcl.Sphere(1e-9)
    true = np.array([
        fcl.distance(fcl.CollisionObject(dot, fcl.Transform(p)), exact.object,
                     fcl.DistanceRequest(), fcl.DistanceResult())
        for p in points
    ])  # fmt: skip
    assert np.all(field.lower_bound(points) <= true + 1e-9)


def test_no_colliding_configuration_is_called_free_against_a_coarse_copy(coarse):
    model, exact, structure, field = coarse
    poses = tolerance_corners(CENTRE[:2], CENTRE[2], 0.05, 3.0)
    checker = ToleranceChecker(model, structure, poses, 0.0, field)
    values = _draws(model, 1, 1500)
    free = _free_at(model, values, poses, exact)
    valid = np.array([checker.valid(v) for v in values])
    assert not np.any(valid & ~free)  # conservative against the mesh itself
    assert valid.sum() > 0.8 * free.sum()  # and not much more so


def test_no_configuration_colliding_with_a_margin_is_called_free(setup):
    """With a margin, boxes grow by it along each axis (corners sqrt(3) margin out), as the exact
    check inflates them: level 1 and the samples that vouch for others allow for that much."""
    model, structure, field = setup
    poses = tolerance_corners(CENTRE[:2], CENTRE[2], 0.05, 3.0)
    margin = 0.08
    checker = ToleranceChecker(model, structure, poses, margin, field)
    values = _draws(model, 5, 600)
    free = _free_at(model, values, poses, structure, margin)
    assert not np.any(checker.level1(values) & ~free)
    assert [checker.valid(v) for v in values] == free.tolist()


def test_a_link_inside_the_mesh_but_outside_its_copy_collides(coarse):
    """The base driven towards the wall until a link is among the bumps' tips but not yet at the
    copy's surface: only the deviation makes the checker see the contact."""
    model, exact, structure, field = coarse
    values = model.joint_values(model.home)
    bare = structure_bvh(trimesh.Trimesh(structure.copy.vertices, structure.copy.faces))

    def hits(x, s):
        pose = np.array([[x, 0.0, 0.0]])
        return in_collision_at_poses(model, model.configuration(values), pose, s).collides

    def first_contact(s):
        lo, hi = -1.5, 1.0  # free, colliding
        assert not hits(lo, s) and hits(hi, s)
        for _ in range(40):
            mid = (lo + hi) / 2
            lo, hi = (lo, mid) if hits(mid, s) else (mid, hi)
        return hi

    x_mesh, x_copy = first_contact(exact), first_contact(bare)
    assert x_copy > x_mesh + 2e-3  # the bumps' tips stand out of the copy
    x = (x_mesh + x_copy) / 2
    assert hits(x, exact) and not hits(x, bare)
    checker = ToleranceChecker(model, structure, np.array([[x, 0.0, 0.0]]), 0.0, field)
    assert not checker.valid(values)
    assert in_collision_at_poses(
        model, model.configuration(values), np.array([[x, 0.0, 0.0]]), structure
    ).collides
