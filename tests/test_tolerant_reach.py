"""A reach model asked from every pose of the parking tolerance (optcover.reach.tolerant)."""

from __future__ import annotations

import numpy as np
import pytest

from optcover.reach.tolerant import TolerantReach, within_tolerance


class _Disc:
    """Reaches a camera within ``radius`` of the base in the plane, in front of it when the
    yaw matters (a known answer at every pose)."""

    def __init__(self, yaw_invariant: bool, radius: float = 1.0):
        self.yaw_invariant, self.radius = yaw_invariant, radius
        self.max_radius, self.z_range = radius, (0.0, 2.0)
        self.asked = 0

    def reaches(self, base_xy, base_yaw, positions, directions):
        self.asked += 1
        rel = np.asarray(positions)[:, :2] - np.asarray(base_xy)
        ok = np.linalg.norm(rel, axis=1) < self.radius
        if not self.yaw_invariant:  # within 10 degrees of straight ahead
            bearing = np.arctan2(rel[:, 1], rel[:, 0]) - np.asarray(base_yaw)
            ok &= np.abs(np.angle(np.exp(1j * bearing))) < np.radians(10)
        return ok

    def reaches_yaws(self, base_xy, yaws, positions, directions):
        return np.stack(
            [self.reaches(base_xy, np.full(len(base_xy), y), positions, directions) for y in yaws],
            axis=1,
        )


def _camera(distance):
    return np.array([[distance, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]])


@pytest.mark.parametrize("invariant", [True, False])
def test_a_camera_near_the_edge_of_reach_is_reached_only_with_room_for_the_tolerance(invariant):
    disc = _Disc(invariant)
    reach = TolerantReach(disc, 0.05, 3.0)
    base, yaw = np.zeros((1, 2)), np.zeros(1)
    # a corner 5 cm back and 5 cm aside puts a camera at 0.97 m 1.02 m away: out of reach there
    near_edge, inside = _camera(0.97), _camera(0.9)
    assert disc.reaches(base, yaw, *near_edge)[0]
    assert not reach.reaches(base, yaw, *near_edge)[0]
    assert reach.reaches(base, yaw, *inside)[0]
    table = reach.reaches_yaws(base, np.array([0.0, np.pi]), *inside)
    assert table.tolist() == [[True, invariant]]


def test_the_poses_asked_are_the_verifiers_and_a_yaw_free_map_is_asked_less():
    assert len(TolerantReach(_Disc(False), 0.05, 3.0).offsets) == 9  # the centre, 8 corners
    assert len(TolerantReach(_Disc(True), 0.05, 3.0).offsets) == 5  # the centre, 4 in the plane
    disc = _Disc(True)
    assert within_tolerance(disc, (0.0, 0.0)) is disc
    assert isinstance(within_tolerance(disc, (0.05, 0.0)), TolerantReach)
