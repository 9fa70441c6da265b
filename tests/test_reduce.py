"""Tests of optcover.structure.reduce: the coarser collision copy of a large mesh, and the
robot's inflation against it (conservative: never free where the mesh itself collides)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from optcover.config.options import PlannerOptions
from optcover.config.stages import VerifyOptions
from optcover.robot import RobotModel, in_collision, load_robot_spec, structure_bvh
from optcover.robot.model import _cube_sum
from optcover.structure.reduce import cluster_vertices, covering_copy


def _distance_to_surface(points, vertices, faces) -> np.ndarray:
    """Brute force: each point's distance to the nearest of the triangles ``vertices[faces]``."""
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    out = np.empty(len(points))
    for i, p in enumerate(points):
        near = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        out[i] = np.linalg.norm(near - p, axis=1).min()
    return out


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=4, radius=0.5)  # 5120 faces


def test_every_point_of_the_mesh_lies_within_the_deviation(sphere):
    copy = cluster_vertices(sphere.vertices, sphere.faces, 0.08)
    assert 0 < len(copy.faces) < len(sphere.faces) / 4
    assert 0 < copy.deviation <= np.sqrt(3) * 0.08
    points, _ = trimesh.sample.sample_surface(sphere, 400, seed=3)
    points = np.vstack([points, sphere.vertices[::7]])
    d = _distance_to_surface(points, copy.vertices, copy.faces)
    assert d.max() <= copy.deviation + 1e-12
    # and the copy stays near the mesh too (a sphere: its vertices' radii)
    radii = np.linalg.norm(copy.vertices, axis=1)
    assert np.all(np.abs(radii - 0.5) <= copy.deviation + 1e-12)


def test_a_collapsed_small_part_keeps_its_own_face():
    # a large quad and, far from it, a triangle smaller than a cell: its image is one point that
    # no proper face of the copy has, so the copy keeps the triangle as it is
    vertices = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [3.0, 3.0, 3.0], [3.01, 3.0, 3.0],
         [3.0, 3.01, 3.0]]
    )  # fmt: skip
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    copy = cluster_vertices(vertices, faces, 0.25)
    assert len(copy.faces) == 3
    small = copy.vertices[copy.faces[-1]]
    assert np.allclose(np.sort(small, axis=0), np.sort(vertices[4:], axis=0))


def test_the_mesh_itself_below_max_faces(sphere):
    copy = covering_copy(sphere.vertices, sphere.faces, len(sphere.faces))
    assert copy.deviation == 0.0 and copy.cell == 0.0
    assert np.array_equal(copy.faces, sphere.faces)
    assert covering_copy(sphere.vertices, sphere.faces, None).deviation == 0.0


def test_the_copy_fits_max_faces():
    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.2)  # 20480 faces
    copy = covering_copy(ball.vertices, ball.faces, 3000)
    assert len(copy.faces) <= 3000 and 0 < copy.deviation <= 0.02
    assert structure_bvh(ball, 3000).deviation == copy.deviation
    assert structure_bvh(ball).deviation == 0.0


def test_a_bad_cell_is_refused(sphere):
    with pytest.raises(ValueError, match="cell must be positive"):
        cluster_vertices(sphere.vertices, sphere.faces, 0.0)


def test_a_mesh_shape_inflated_by_a_cube_holds_every_point_within_the_margin():
    hull = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    margin = 0.02
    vertices, faces = _cube_sum(np.asarray(hull.vertices), margin)
    grown = trimesh.Trimesh(vertices, faces)
    assert grown.is_convex
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(500, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    base = hull.vertices[rng.integers(len(hull.vertices), size=500)]
    points = base + 0.999 * margin * directions  # within the margin of the hull
    assert grown.contains(points).all()
    # and no point of it is farther than sqrt(3) margin from the hull
    assert np.linalg.norm(vertices, axis=1).max() <= 0.1 + np.sqrt(3) * margin + 1e-9


def test_the_copy_never_calls_free_what_the_mesh_collides_with():
    robot = RobotModel.from_spec(load_robot_spec())
    wall = trimesh.creation.box(extents=(0.05, 2.0, 2.0)).subdivide().subdivide().subdivide()
    wall.apply_translation([0.45, 0.0, 1.0])
    exact = structure_bvh(wall)
    coarse = structure_bvh(wall, 100)
    assert coarse.deviation > 0 and exact.deviation == 0
    rng = np.random.default_rng(1)
    both = exact_only = coarse_only = 0
    for _ in range(150):
        q = robot.random_configuration(rng)
        a = any(w == "structure" for _, w in in_collision(robot, q, [0, 0], 0, exact).contacts)
        b = any(w == "structure" for _, w in in_collision(robot, q, [0, 0], 0, coarse).contacts)
        both += a and b
        exact_only += a and not b
        coarse_only += b and not a
    assert exact_only == 0  # conservative
    assert both > 10 and coarse_only > 0  # the wall is within reach; the copy is coarser


def test_collision_faces_is_a_verification_option():
    assert VerifyOptions().collision_faces == 300_000
    assert PlannerOptions().verification.collision_faces == 300_000


def test_many_small_parts_never_make_a_copy_far_from_the_mesh():
    # 400 tiny spheres scattered far apart and a plate: no cell makes few faces without merging
    # the spheres across metres; the copy stays within MAX_DEVIATION, or is the mesh itself
    from optcover.structure.reduce import MAX_DEVIATION

    rng = np.random.default_rng(0)
    parts = [trimesh.creation.box(extents=(10.0, 10.0, 0.01))]
    for centre in rng.uniform(-5, 5, size=(400, 3)):
        ball = trimesh.creation.icosphere(subdivisions=1, radius=0.004)
        ball.apply_translation(centre)
        parts.append(ball)
    mesh = trimesh.util.concatenate(parts)
    copy = covering_copy(mesh.vertices, mesh.faces, 1000)
    assert copy.deviation <= MAX_DEVIATION
    points = np.vstack([mesh.vertices[::5]])
    assert _distance_to_surface(points, copy.vertices, copy.faces).max() <= copy.deviation + 1e-12


def test_a_mesh_of_one_point_is_its_own_copy():
    vertices = np.zeros((3, 3))
    faces = np.tile([0, 1, 2], (2000, 1))
    copy = covering_copy(vertices, faces, 1000)
    assert copy.deviation == 0.0 and len(copy.faces) == 2000


def test_the_deviation_counts_only_the_vertices_of_faces_the_copy_moved():
    # a grid of vertices 0.25 m apart, one a cell of 0.1 m: each its cell's mean, nothing moves;
    # far from it a 1 mm triangle in one cell collapses to a point no proper face has, so the
    # copy keeps it as it is, and its vertices (each about 0.5 mm from their mean) do not count
    n = 6
    xy = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), axis=-1).reshape(-1, 2)
    grid = np.column_stack([0.25 * xy, np.zeros(len(xy))])
    quads = [(i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1)
             for i in range(n - 1) for j in range(n - 1)]  # fmt: skip
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    tiny = np.array([[3.03, 3.03, 0.03], [3.031, 3.03, 0.03], [3.03, 3.031, 0.03]])
    vertices = np.vstack([grid, tiny])
    faces = np.array([*faces, (len(grid), len(grid) + 1, len(grid) + 2)])
    copy = cluster_vertices(vertices, faces, 0.1)
    assert len(copy.faces) == len(faces)
    assert np.allclose(copy.vertices[copy.faces[-1]], tiny)  # kept as it is, last
    assert copy.deviation == 0.0


def test_membership_by_binary_search_is_isin():
    from optcover.structure.reduce import _sorted_member

    rng = np.random.default_rng(5)
    keys = np.unique(rng.integers(0, 1000, 300))
    values = rng.integers(-50, 1100, 2000)  # below, among and above the keys
    assert np.array_equal(_sorted_member(values, keys), np.isin(values, keys))
    assert not _sorted_member(values, keys[:0]).any()
    assert _sorted_member(values[:0], keys).shape == (0,)
