"""The dense pool's reach rows: which base poses reach which candidates on the capability map
(:func:`reach_matrix`), here or in tasks of a fixed number of candidates on an executor.

Each task asks the map about :data:`REACH_BLOCK` consecutive candidates against every base pose
(:func:`reach_block`, the same :func:`reach_matrix` as in-process: a candidate's row depends on
nothing else); the rows are stacked in candidate order, so the matrix is the same on any
executor. A worker receives the base grid and the reach model once
(:class:`optcover.parallel.Resource`). Measured on the 1M-face bunny: these queries take 10 to 15 s
of the pool's 31 to 49 s in-process; on 2 workers 6.9 s against 12.7 s (blocks of 20,000
candidates left one worker idle half the time: 12.0 s).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from ..parallel import Resource, blocks, runs_elsewhere
from .visibility import to_csr

#: Candidates per reach task (fixed: the answer never depends on the workers).
REACH_BLOCK = 4_000

#: Reach-matrix pairs evaluated at once (bounds memory).
PAIR_BLOCK = 2_000_000


def reach_matrix(
    grid, capmap, positions, directions, limit=None, executor=None
) -> sparse.csr_matrix:
    """Which base poses reach which camera poses on the capability map.

    Parameters
    ----------
    grid : optcover.floorspace.grid.BaseGrid
    capmap : optcover.reach.CapabilityMap
    positions, directions : (m, 3) float
        Camera poses (metres, unit directions).
    limit : callable, optional
        ``limit(base_xy, positions) -> bool mask``: an extra limit on each pair (the user's
        ``arm_reach``).
    executor : optcover.parallel.Executor, optional
        Where the map's queries run (:func:`reach_on`, in blocks of candidates; None: here).
        With a ``limit`` (a callable that may hold the ray caster), or a map without a content
        key, they run here. The matrix is the same on any.

    Returns
    -------
    scipy.sparse.csr_matrix of bool, (m, len(grid))
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    directions = np.asarray(directions, dtype=float).reshape(-1, 3)
    m, b = len(positions), len(grid)
    if m == 0 or b == 0:
        return sparse.csr_matrix((m, b), dtype=bool)
    parallel = runs_elsewhere(executor) and m > REACH_BLOCK
    if parallel and limit is None and reach_key(capmap) is not None:
        return reach_on(executor, grid, capmap, positions, directions)
    # poses of a cell differ only in yaw: pair cameras with cells, then try each yaw
    layout = grid.cell_yaws()
    xy, yaws = (grid.xy, None) if layout is None else layout
    k = 1 if yaws is None else len(yaws)
    tree = cKDTree(xy)
    rows_out, cols_out = [], []
    radius = float(capmap.max_radius)
    step = max(1, PAIR_BLOCK // max(1, k * _expected_pairs(tree, radius, len(xy))))
    for start in range(0, m, step):
        pos = positions[start : start + step]
        pairs = cKDTree(pos[:, :2]).sparse_distance_matrix(tree, radius, output_type="ndarray")
        if len(pairs) == 0:
            continue
        rows, cols = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        dirs = directions[start + rows]
        if yaws is None:
            ok = capmap.reaches(xy[cols], grid.yaw[cols], pos[rows], dirs)
        else:
            table = capmap.reaches_yaws(xy[cols], yaws, pos[rows], dirs)
            pair, t = np.nonzero(table)
            rows, cols = rows[pair], cols[pair] * k + t
            ok = np.ones(len(rows), dtype=bool)
        if limit is not None:
            ok &= limit(grid.xy[cols], pos[rows])
        rows_out.append(rows[ok] + start)
        cols_out.append(cols[ok])
    if not rows_out:
        return sparse.csr_matrix((m, b), dtype=bool)
    return to_csr(np.concatenate(rows_out), np.concatenate(cols_out), (m, b))


def _expected_pairs(tree, radius, n) -> int:
    """Rough base poses within ``radius`` of a camera (to size the blocks)."""
    area = np.ptp(tree.data, axis=0).prod() if n > 1 else 1.0
    return int(min(n, max(1.0, n * np.pi * radius**2 / max(area, 1e-9))))


def reach_key(reach) -> str | None:
    """A content key of a reach model (a capability map, or one asked over a parking tolerance),
    or None when it has none (then its queries run in-process)."""
    key = getattr(reach, "key", None)
    return None if key is None else str(key)


def reach_on(executor, grid, reach, positions, directions) -> sparse.csr_matrix:
    """:func:`reach_matrix` (without an extra limit) in blocks of
    :data:`REACH_BLOCK` candidates on ``executor``, stacked in candidate order.

    Parameters
    ----------
    executor : optcover.parallel.Executor
    grid : optcover.floorspace.grid.BaseGrid
    reach : capability map or tolerant reach model with a ``key``
    positions, directions : (m, 3) float
        Camera poses (metres, unit directions).

    Returns
    -------
    scipy.sparse.csr_matrix of bool, (m, len(grid))
    """
    parts = (reach_key(reach), grid.xy, grid.yaw, grid.cell)  # what the rows depend on
    model = Resource("pool-reach", _model_from, (grid, reach), local=(grid, reach), parts=parts)
    tasks = [(positions[a:b], directions[a:b]) for a, b in blocks(len(positions), REACH_BLOCK)]
    answers = executor.map(reach_block, tasks, {"model": model})
    return sparse.vstack(answers, format="csr")  # each block boolean, rows sorted


def _model_from(payload):
    """The ``(grid, reach)`` payload as it is (both pickle by value)."""
    return payload


def reach_block(task, model) -> sparse.csr_matrix:
    """One reach task: the rows of a block of candidates ``(positions, directions)``."""
    grid, reach = model
    positions, directions = task
    return reach_matrix(grid, reach, positions, directions)
