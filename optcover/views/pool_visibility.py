"""The dense pool's visibility rows, in tasks of a fixed number of patches on an executor.

Each task ray casts the candidates of :data:`PATCH_BLOCK` consecutive seed patches against the
points within ``2 d_max`` of the seed (:func:`visibility_block`); the answers are merged in seed
order, so the matrix is the same on any executor. A worker builds the ray caster and the points'
KD-tree once (:class:`optcover.parallel.Resource`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..parallel import IN_PROCESS, blocks, runs_elsewhere
from .visibility import visible_pairs

#: Patches (seed groups) per visibility task (fixed: the answer never depends on the workers).
PATCH_BLOCK = 48


def pool_visibility(surface, sampled, caster, options, progress, lo, hi, executor=None):
    """Visibility rows of the sampled candidates, seed by seed: ``(rows, cols)`` pairs, in blocks
    of :data:`PATCH_BLOCK` seeds on ``executor`` (merged in seed order)."""
    executor = IN_PROCESS if executor is None else executor
    seeds = sampled.seeds
    if len(seeds) == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int32)
    starts = np.r_[0, np.flatnonzero(np.diff(seeds)) + 1, len(seeds)]
    total = len(starts) - 1
    radius = 2.0 * options.sensor.d_max + 1e-9
    tasks = []
    for g0, g1 in blocks(total, PATCH_BLOCK):
        a, b = starts[g0], starts[g1]
        tasks.append(
            (seeds[starts[g0:g1]], starts[g0 : g1 + 1] - a, sampled.positions[a:b],
             sampled.directions[a:b], options.sensor, radius)
        )  # fmt: skip
    answers = executor.map(
        visibility_block, tasks,
        {"caster": caster.resource(), "points": points_resource(surface)},
        progress=None if progress is None else (lambda done, n: progress(done * total // n, total)),
    )  # fmt: skip
    rows_out, cols_out = [np.zeros(0, np.int32)], [np.zeros(0, np.int32)]
    for (g0, _), (r, c, n_rays, seconds) in zip(blocks(total, PATCH_BLOCK), answers):
        rows_out.append((r + starts[g0]).astype(np.int32))  # 4 bytes a pair, not 8
        cols_out.append(c.astype(np.int32))
        if runs_elsewhere(executor):  # the caster counted them here when it ran here
            caster.n_rays += n_rays
            caster.ray_seconds += seconds
    return np.concatenate(rows_out), np.concatenate(cols_out)


def points_resource(surface):
    """The surface's points and normals with a KD-tree over the points, as a resource."""
    from ..parallel import Resource

    payload = (surface.points, surface.normals)
    return Resource("points", points_from, payload, local=points_from(payload))


def points_from(payload):
    """``(points, normals, cKDTree(points))`` of a ``(points, normals)`` payload."""
    points, normals = payload
    return points, normals, cKDTree(points)


def visibility_block(task, caster, points):
    """One visibility task: the pairs (row in the block, point) of a block of seeds.

    ``task``: seed point per group ``(g,)``, group starts ``(g + 1,)`` into the block's rows,
    positions and directions ``(m, 3)``, the sensor, the search radius (metres).
    Returns ``(rows, cols, rays cast, ray seconds)``.
    """
    group_seeds, starts, positions, directions, sensor, radius = task
    pts, nrm, tree = points
    n0, s0 = caster.n_rays, caster.ray_seconds
    rows_out, cols_out = [np.zeros(0, int)], [np.zeros(0, int)]
    for g, seed in enumerate(group_seeds):
        a, b = starts[g], starts[g + 1]
        local = np.asarray(tree.query_ball_point(pts[seed], radius), dtype=int)
        local.sort()
        r, c = visible_pairs(
            positions[a:b], directions[a:b], pts, nrm, sensor, caster, columns=local
        )
        rows_out.append(r + a)
        cols_out.append(c)
    rows, cols = np.concatenate(rows_out), np.concatenate(cols_out)
    return rows.astype(np.int32), cols.astype(np.int32), caster.n_rays - n0, caster.ray_seconds - s0
