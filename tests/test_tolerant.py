"""The reach model asked from every pose of a parking tolerance (optcover.reach.tolerant): its
shortcut over the map's interior cells gives the answer of asking every offset."""

from __future__ import annotations

import numpy as np
import pytest

from optcover.config.stages import CapabilityMapOptions
from optcover.errors import ConfigError
from optcover.reach.build import capability_map
from optcover.reach.tolerant import TolerantReach, within_tolerance
from optcover.robot import RobotModel

SMALL = CapabilityMapOptions(samples=100_000, erode=0, seed=3)


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    return capability_map(RobotModel.from_spec(), SMALL, cache_dir=tmp_path_factory.mktemp("cm"))


def _poses(cmap, n, seed):
    """Camera poses (world) near the map's boundary and inside it, and bases at random."""
    rng = np.random.default_rng(seed)
    p, d = cmap.sample_poses(rng, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    c, s = np.cos(yaw), np.sin(yaw)
    base = rng.uniform(-3, 3, (n, 2))
    world = np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]])
    wd = np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]])
    # jitter: some poses leave the map
    world += rng.normal(0, 0.03, world.shape)
    return base, world + np.c_[base, np.zeros(n)], wd


def test_every_offset_asked_gives_the_same_answer_as_the_shortcut(small_map):
    tolerant = TolerantReach(small_map, 0.05, 3.0)
    base, p, d = _poses(small_map, 4000, 0)
    yaws = np.linspace(-np.pi, np.pi, 5, endpoint=False)
    brute = np.ones((len(base), len(yaws)), dtype=bool)
    for dx, dy, _ in tolerant.offsets:
        brute &= small_map.reaches_yaws(base + (dx, dy), yaws, p, d)
    assert np.array_equal(tolerant.reaches_yaws(base, yaws, p, d), brute)
    reached, inner = small_map.reaches_yaws_within(base, yaws, p, d, tolerant._inner())
    assert inner.any() and (reached & ~inner).any()  # both paths taken
    assert not (inner & ~reached).any()  # an interior cell is occupied
    single = tolerant.reaches(base, yaws[0], p, d)
    assert np.array_equal(single, brute[:, 0])


def test_a_pose_in_an_interior_cell_is_reached_from_anywhere_within_the_shift(small_map):
    """Sufficiency, beyond the corners: every base position within the shift (a disc)."""
    shift = 0.04
    interior = small_map.interior(shift)
    base, p, d = _poses(small_map, 3000, 1)
    _, inner = small_map.reaches_yaws_within(base, [0.0], p, d, interior)
    rng = np.random.default_rng(2)
    idx = np.flatnonzero(inner[:, 0])
    assert len(idx) > 20
    for _ in range(20):
        angle, radius = rng.uniform(0, 2 * np.pi), shift * np.sqrt(rng.uniform())
        moved = base[idx] + radius * np.array([np.cos(angle), np.sin(angle)])
        assert small_map.reaches_yaws(moved, [0.0], p[idx], d[idx]).all()


def test_no_tolerance_asks_the_map_itself_and_a_bearing_map_has_no_interior(small_map):
    from optcover.reach.capmap import CapabilityMap
    from optcover.reach.grid import Grid

    assert within_tolerance(small_map, (0.0, 0.0)) is small_map
    assert not (small_map.interior(0.05) & ~small_map.occupancy).any()
    grid = Grid(0.1, 0.1, 4, 4, 3, 4, 6)  # with a bearing dimension
    bearing = CapabilityMap(
        np.ones(grid.shape, dtype=bool), grid, SMALL, "k", np.zeros((0, 2, 3)), 1
    )
    assert bearing.interior(0.05) is None
    tolerant = TolerantReach(bearing, 0.05, 3.0)  # asks each of the 9 poses
    assert len(tolerant.offsets) == 9
    ok = tolerant.reaches_yaws([[0.0, 0.0]], [0.0], [[0.25, 0.0, 0.15]], [[1.0, 0.0, 0.0]])
    assert ok.shape == (1, 1) and ok[0, 0]


def test_a_vertical_optical_axis_gets_the_answer_of_every_offset():
    """A vertical axis has no heading: its azimuth bin jumps by half a turn as the bearing
    crosses a quadrant, so the interior holds at the poles only for a whole occupied ring."""
    from optcover.reach.capmap import CapabilityMap
    from optcover.reach.grid import Grid

    grid = Grid(0.05, 0.1, 30, 20, 15, 30, 0)
    occupancy = np.ones(grid.shape, dtype=bool)
    occupancy[:, :, 0, 0] = occupancy[:, :, -1, 0] = False  # one azimuth bin at each pole
    cmap = CapabilityMap(occupancy, grid, SMALL, "k", np.zeros((0, 2, 3)), 1)
    tolerant = TolerantReach(cmap, 0.05, 3.0)
    angles = np.linspace(-np.pi, np.pi, 73)
    p = np.column_stack([0.8 * np.cos(angles), 0.8 * np.sin(angles), np.full(len(angles), 1.0)])
    for axis in ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]):
        d = np.tile(axis, (len(p), 1))
        base = np.zeros((len(p), 2))
        brute = np.ones((len(p), 1), dtype=bool)
        for dx, dy, _ in tolerant.offsets:
            brute &= cmap.reaches_yaws(base + (dx, dy), [0.0], p, d)
        assert not brute.all() and brute.any()  # some bearings land in the empty bin
        np.testing.assert_array_equal(tolerant.reaches_yaws(base, [0.0], p, d), brute)
    with pytest.raises(ConfigError, match="shift"):
        cmap.interior(-0.1)
