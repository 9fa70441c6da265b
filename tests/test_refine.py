"""Base refinement of the joint planner (optcover.joint.refine): known answers on a wall.

The reach model is a fake collaborator: a ring of horizontal distances around the base (an arm that
reaches cameras between ``LOW`` and ``HIGH`` metres away, whatever their height or direction), with
an optional hidden limit the convex programme cannot see. The robot's check is a fake too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import shapely
from scipy import sparse

from optcover.errors import ConfigError
from optcover.floorspace.footprint import Footprint
from optcover.floorspace.roadmap import Roadmap
from optcover.joint.refine import (
    GRID_CELL,
    REFINED,
    BaseViews,
    RefineOptions,
    map_margin,
    refine_bases,
)

LOW, HIGH = 0.2, 1.0
RADIUS = 0.5  # robot radius


def ring_reach(base_xy, base_yaw, positions, directions):
    d = np.linalg.norm(np.asarray(positions)[:, :2] - np.asarray(base_xy), axis=1)
    return (d >= LOW - 1e-9) & (d <= HIGH + 1e-9)


@dataclass(frozen=True)
class Answer:
    ok: bool
    q: np.ndarray
    reason: str = ""


class Checker:
    """``check(view, xy, yaw, q_init)``: ok unless ``fails(view, xy)``; records every call."""

    def __init__(self, fails=lambda view, xy: False):
        self.fails = fails
        self.calls = []

    def __call__(self, view, xy, yaw, q_init):
        self.calls.append((view, np.array(xy), q_init))
        bad = self.fails(view, xy)
        return Answer(not bad, np.full(6, 0.5), "scripted failure" if bad else "")


def wall() -> Footprint:
    """A thick wall: x in [-1, 0], y in [-5, 5]."""
    corners = np.array([[-1.0, -5.0], [0.0, -5.0], [0.0, 5.0], [-1.0, 5.0]])
    triangles = np.array([corners[[0, 1, 2]], corners[[0, 2, 3]]])
    return Footprint(shapely.box(-1.0, -5.0, 0.0, 5.0), triangles, 0.25)


def roadmap(footprint) -> Roadmap:
    nodes = np.array([[1.5, 0.0], [1.5, 1.0], [1.5, -1.0]])
    empty = sparse.csr_matrix((len(nodes), len(nodes)))
    return Roadmap(nodes, np.zeros((0, 2), int), np.zeros(0), empty, footprint, RADIUS)


def base(cell, views) -> BaseViews:
    views = np.asarray(views, dtype=float).reshape(-1, 3)
    k = len(views)
    checks = tuple(Answer(True, np.full(6, float(i))) for i in range(k))
    return BaseViews(
        np.asarray(cell, dtype=float),
        0.0,
        np.arange(k),
        views,
        np.tile([1.0, 0, 0], (k, 1)),
        checks,
    )


def run(bases, reach=ring_reach, checker=None, **options):
    fp = wall()
    checker = checker or Checker()
    result = refine_bases(bases, reach, checker, fp, roadmap(fp), RADIUS, RefineOptions(**options))
    return result, checker


def test_margin_is_the_displacement_the_ring_tolerates():
    opts = RefineOptions(probe_step=0.01, margin_max=0.3)
    view = np.array([[0.95, 0.0, 1.0]])
    direction = np.array([[1.0, 0.0, 0.0]])
    # 0.95 m from the view: 5 cm to the outer edge of the ring
    assert map_margin(ring_reach, [0.0, 0.0], 0.0, view, direction, opts) == pytest.approx(
        0.05, abs=0.011
    )
    # 0.6 m away: 0.4 m to either edge, capped at margin_max
    assert map_margin(ring_reach, [0.35, 0.0], 0.0, view, direction, opts) == pytest.approx(0.3)
    # out of reach from the base itself: undefined
    assert np.isnan(map_margin(ring_reach, [-0.5, 0.0], 0.0, view, direction, opts))


def test_a_base_next_to_a_wall_moves_away_and_gains_clearance():
    # cell 0.55 m from the wall (5 cm more than the radius); the view 0.6 m further out.
    # The tolerance min(margin, clearance - radius) grows as the base backs off the wall until the
    # trust region (0.15 m) stops it: x = 0.70, where the view is 0.45 m away (reach margin 0.25)
    before = base([0.55, 0.0], [[1.15, 0.0, 1.0]])
    cell_copy, views_copy = before.xy.copy(), before.positions.copy()
    result, checker = run([before], radius=0.15)
    (b,) = result.bases
    assert b.status == REFINED
    assert b.xy == pytest.approx([0.70, 0.0], abs=2e-3)
    assert b.clearance_before == pytest.approx(0.55)
    assert b.clearance == pytest.approx(0.70, abs=2e-3)
    assert b.margin == pytest.approx(0.25, abs=0.011)
    assert ring_reach(b.xy[None], [0.0], before.positions, before.directions).all()
    # every view verified again at the new position, warm started from the cell's answer
    assert len(checker.calls) == 1 and checker.calls[0][1] == pytest.approx(b.xy)
    assert checker.calls[0][2] is before.checks[0].q
    assert b.checks[0] is not before.checks[0] and b.checks[0].ok
    # the inputs are untouched
    assert np.array_equal(before.xy, cell_copy) and np.array_equal(before.positions, views_copy)
    summary = result.summary()
    assert summary["moved"] == 1
    assert summary["mean_clearance_gain_m"] == pytest.approx(0.15, abs=2e-3)


def test_a_move_that_loses_a_view_on_the_reach_model_is_refused():
    # a second view the arm reaches only while the base stays at x <= 0.56: a limit off the
    # view's bearing line (vertical through the cell), which the programme does not see
    views = [[1.15, 0.0, 1.0], [0.55, 0.8, 1.0]]

    def reach(base_xy, base_yaw, positions, directions):
        ok = ring_reach(base_xy, base_yaw, positions, directions)
        second = np.isclose(np.asarray(positions)[:, 1], 0.8)
        return ok & ~(second & (np.asarray(base_xy)[:, 0] > 0.56))

    before = base([0.55, 0.0], views)
    result, checker = run([before], reach=reach)
    (b,) = result.bases
    assert b.status == GRID_CELL
    assert np.array_equal(b.xy, before.xy)
    assert b.reason.startswith("reach model")
    assert b.checks == before.checks
    assert checker.calls == []  # nothing verified for a position the reach model refuses


def test_a_move_whose_view_fails_verification_is_refused():
    # the robot serves the view only from within 1 cm of the cell
    checker = Checker(fails=lambda view, xy: np.linalg.norm(np.asarray(xy) - [0.55, 0.0]) > 0.01)
    before = base([0.55, 0.0], [[1.15, 0.0, 1.0]])
    result, _ = run([before], checker=checker)
    (b,) = result.bases
    assert b.status == GRID_CELL and np.array_equal(b.xy, before.xy)
    assert b.reason.startswith("verification")
    assert b.checks == before.checks
    assert b.n_failed == len(checker.calls) == 3  # the move, half and a quarter of it


def test_a_checker_that_fails_everything_changes_nothing():
    bases = [
        base([0.55, 0.0], [[1.15, 0.0, 1.0]]),
        base([0.6, 1.0], [[1.2, 1.3, 1.2], [1.0, 0.5, 0.8]]),
        base([0.9, -1.0], [[1.7, -1.0, 1.0]]),
    ]
    result, checker = run(bases, checker=Checker(fails=lambda view, xy: True))
    assert len(checker.calls) > 0
    for before, after in zip(bases, result.bases, strict=True):
        assert after.status == GRID_CELL
        assert np.array_equal(after.xy, before.xy)
        assert after.checks == before.checks
        assert after.clearance == after.clearance_before
        assert after.margin == after.margin_before or np.isnan(after.margin_before)
    assert result.summary()["moved"] == 0


def test_a_base_that_already_tolerates_the_most_stays():
    # far from the wall and 0.6 m from its view: the margin is capped and the clearance ample
    before = base([2.0, 0.0], [[2.6, 0.0, 1.0]])
    result, checker = run([before])
    (b,) = result.bases
    assert b.status == GRID_CELL and b.reason.startswith("no gain")
    assert checker.calls == []


def test_bad_options_name_the_field():
    with pytest.raises(ConfigError, match="refine.radius"):
        run([base([0.55, 0.0], [[1.15, 0.0, 1.0]])], radius=-0.1)


def test_a_fine_mesh_footprint_keeps_a_triangulation_of_its_outline():
    import shapely
    import trimesh

    from optcover.floorspace.footprint import TRIANGULATE_ABOVE, footprint

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.5)  # 81,920 faces
    sphere.apply_translation([0.0, 0.0, 0.4])
    fp = footprint(sphere, 0.5)
    assert len(fp.triangles) < TRIANGULATE_ABOVE  # not one per projected face
    pieces = shapely.union_all(shapely.polygons(fp.triangles))
    assert shapely.area(shapely.symmetric_difference(pieces, fp.geometry)) < 1e-9
    assert fp.geometry.area == pytest.approx(np.pi * 0.5**2, rel=1e-3)
