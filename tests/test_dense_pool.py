"""The dense pool's second round: a point the first round's candidates barely see gets candidates
of its own."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from optcover import planner
from optcover.config.options import PlannerOptions, replace
from optcover.views.dense_pool import second_draws


def test_second_draws_per_point_and_the_rounds_cap():
    pool = PlannerOptions().pool
    assert (pool.oversample, pool.second_oversample) == (4, 80)
    # few points: each draws second_oversample per candidate wanted
    assert second_draws(pool, k=24, n_points=10, first_draws=100_000) == 80 * 24
    # many: the round draws at most the first round's samples in all
    assert second_draws(pool, k=24, n_points=1_000, first_draws=100_000) == 100
    # never fewer a point than the first round's oversample
    assert second_draws(pool, k=24, n_points=10**6, first_draws=100_000) == 4 * 24


@pytest.fixture(scope="module")
def cube():
    box = trimesh.creation.box(extents=[0.6, 0.6, 0.6])
    box.apply_translation([0.0, 0.0, 0.8])
    return box


def _pool(cube, below: int):
    # patches of 1 m: one a face of the cube, its candidates all looking at its central point
    options = PlannerOptions(seed=0, samples=60)
    pool = replace(options.pool, patch_size=1.0, candidates_per_patch=16, second_round_below=below)
    return planner.build_problem(cube, replace(options, pool=pool)).pool


def test_points_few_candidates_see_get_candidates_of_their_own(cube):
    every = _pool(cube, 10**5)  # every point is seen by fewer: each seeds its own
    covered = np.unique(every.matrix.indices)
    assert len(covered) > every.n_patches
    assert set(covered.tolist()) <= set(every.seed_points.tolist())
    # a second round for the unseen points alone leaves covered points no candidate looks at
    unseen_only = _pool(cube, 1)
    covered = np.unique(unseen_only.matrix.indices)
    assert not set(covered.tolist()) <= set(unseen_only.seed_points.tolist())
    assert len(np.unique(unseen_only.seed_points)) <= unseen_only.n_patches
