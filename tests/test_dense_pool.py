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


def _options(below: int) -> PlannerOptions:
    # patches of 1 m: one a face of the cube, its candidates all looking at its central point
    options = PlannerOptions(seed=0, samples=60)
    pool = replace(options.pool, patch_size=1.0, candidates_per_patch=16, second_round_below=below)
    return replace(options, pool=pool)


def _pool(cube, below: int):
    return planner.build_problem(cube, _options(below)).pool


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


@pytest.mark.parametrize("below", [14, 16])  # the cube's points are seen by 0 to 16
def test_the_second_round_takes_exactly_the_thinly_seen_points(cube, monkeypatch, below):
    from optcover.views import dense_pool
    from optcover.views.cone import cone_z_range

    calls, seen = [], []
    sample, visibility = dense_pool._sample, dense_pool.pool_visibility

    def spy_sample(surface, grid, capmap, options, rng, caster, seeds, k, limit, *a, **kw):
        calls.append((np.array(seeds), k, kw.get("draws")))
        return sample(surface, grid, capmap, options, rng, caster, seeds, k, limit, *a, **kw)

    def spy_visibility(*args, **kwargs):
        out = visibility(*args, **kwargs)
        seen.append(out[1])
        return out

    monkeypatch.setattr(dense_pool, "_sample", spy_sample)
    monkeypatch.setattr(dense_pool, "pool_visibility", spy_visibility)
    options = _options(below)
    pool = options.pool
    problem = planner.build_problem(cube, options)
    points, normals = problem.surface.points, problem.surface.normals
    low, high = cone_z_range(points, normals, options.sensor)
    in_band = (high >= options.min_height) & (low <= options.max_height)
    seen_by = np.bincount(seen[0], minlength=len(points))  # the first round's candidates
    expected = np.flatnonzero((seen_by < below) & in_band)
    assert len(expected) and np.any(seen_by[expected] > 0)  # some seen ones among them
    (first, k1, _), (second, k, draws) = calls
    assert np.array_equal(second, expected)
    assert k == 4 and draws == dense_pool.second_draws(pool, 4, len(expected), len(first) * 64)
    # what the pool reports drawing: the first round's samples and the second's
    assert problem.pool.n_sampled == len(first) * 16 * 4 + len(expected) * draws
