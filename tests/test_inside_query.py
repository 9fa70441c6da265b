"""InsideQuery: the answers of inside_closed_bodies, remembered on a grid."""

import numpy as np
import trimesh

from optcover.structure.inside import InsideQuery
from optcover.structure.surface import inside_closed_bodies


def _bodies():
    box = trimesh.creation.box(extents=(1.0, 0.6, 0.8))
    box.apply_translation((0.0, 0.0, 0.4))
    ring = trimesh.creation.annulus(r_min=0.3, r_max=0.5, height=0.4)
    ring.apply_translation((2.0, 0.0, 0.2))
    return (box, ring)


def test_same_answers_as_the_definition_near_and_far_from_the_surface():
    bodies = _bodies()
    rng = np.random.default_rng(0)
    far = rng.uniform((-1, -1, -0.2), (3, 1, 1.2), size=(4000, 3))
    # points within a few millimetres of the box's faces: the grid must not decide those
    near = rng.uniform((-0.5, -0.3, 0.0), (0.5, 0.3, 0.8), size=(2000, 3))
    near[:, 0] = rng.choice([-0.5, 0.5], size=2000) + rng.normal(0, 0.003, size=2000)
    points = np.vstack([far, near])
    query = InsideQuery(bodies, max_cells=20_000)  # a coarse grid: many points are near it
    expected = inside_closed_bodies(bodies, points)
    assert expected.sum() > 500 and (~expected).sum() > 500
    np.testing.assert_array_equal(query(points), expected)
    np.testing.assert_array_equal(query(points[::-1]), expected[::-1])  # remembered answers too


def test_the_hole_of_a_ring_is_outside_and_no_body_is_never_inside():
    bodies = _bodies()
    query = InsideQuery(bodies)
    assert not query([[2.0, 0.0, 0.2]])[0]  # the ring's hole
    assert query([[2.4, 0.0, 0.2], [0.0, 0.0, 0.4]]).all()
    assert not InsideQuery(())(np.zeros((3, 3))).any()
    assert InsideQuery(bodies)(np.zeros((0, 3))).shape == (0,)


def test_points_far_from_the_surface_cast_no_ray_once_the_grid_is_built(monkeypatch):
    import optcover.structure.inside as inside_module

    bodies = _bodies()
    query = InsideQuery(bodies)
    query(np.zeros((1, 3)))  # builds the grids
    calls = []
    definition = inside_module.inside_closed_bodies
    monkeypatch.setattr(
        inside_module, "inside_closed_bodies", lambda b, p: calls.append(len(p)) or definition(b, p)
    )
    rng = np.random.default_rng(3)
    points = rng.uniform((-1, -1, -0.2), (3, 1, 1.2), size=(3000, 3))
    answers = query(points)
    expected = definition(bodies, points)
    np.testing.assert_array_equal(answers, expected)
    assert sum(calls) < 0.05 * len(points)  # only those near a surface are asked directly


def test_grids_built_ahead_answer_as_the_first_query_would_and_are_not_built_again():
    bodies = _bodies()
    points = np.random.default_rng(1).uniform((-1, -1, -0.2), (3, 1, 1.2), size=(3000, 3))
    ahead = InsideQuery(bodies, max_cells=20_000)
    ahead.build()
    grids = ahead._grids
    assert grids is not None and len(grids) == len(bodies)
    ahead.build()  # once only
    assert ahead._grids is grids
    np.testing.assert_array_equal(ahead(points), InsideQuery(bodies, max_cells=20_000)(points))
    assert ahead._grids is grids
