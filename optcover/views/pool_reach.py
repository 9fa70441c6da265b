"""The dense pool's reach rows (which base poses reach which candidates on the capability map), in
tasks of a fixed number of candidates on an executor.

Each task asks the map about :data:`REACH_BLOCK` consecutive candidates against every base pose
(:func:`reach_block`, the same :func:`~optcover.views.dense_pool.reach_matrix` as in-process: a
candidate's row depends on nothing else); the rows are stacked in candidate order, so the matrix is
the same on any executor. A worker receives the base grid and the reach model once
(:class:`optcover.parallel.Resource`). Measured on the 1M-face bunny: these queries take 10 to 15 s
of the pool's 31 to 49 s in-process; on 2 workers 6.9 s against 12.7 s (blocks of 20,000
candidates left one worker idle half the time: 12.0 s).
"""

from __future__ import annotations

import hashlib

from scipy import sparse

#: Candidates per reach task (fixed: the answer never depends on the workers).
REACH_BLOCK = 4_000


def reach_key(reach) -> str | None:
    """A content key of a reach model (a capability map, or one asked over a parking tolerance),
    or None when it has none (then its queries run in-process)."""
    key = getattr(reach, "key", None)
    return None if key is None else str(key)


def reach_on(executor, grid, reach, positions, directions) -> sparse.csr_matrix:
    """:func:`~optcover.views.dense_pool.reach_matrix` (without an extra limit) in blocks of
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
    from ..parallel import Resource, blocks

    h = hashlib.sha256(reach_key(reach).encode())
    for a in (grid.xy, grid.yaw, grid.cell):
        h.update(a.tobytes())
    model = Resource(
        "pool-reach", _model_from, (grid, reach), local=(grid, reach), parts=(h.hexdigest(),)
    )
    tasks = [(positions[a:b], directions[a:b]) for a, b in blocks(len(positions), REACH_BLOCK)]
    answers = executor.map(reach_block, tasks, {"model": model})
    return sparse.vstack(answers, format="csr").astype(bool)


def _model_from(payload):
    """The ``(grid, reach)`` payload as it is (both pickle by value)."""
    return payload


def reach_block(task, model) -> sparse.csr_matrix:
    """One reach task: the rows of a block of candidates ``(positions, directions)``."""
    from .dense_pool import reach_matrix

    grid, reach = model
    positions, directions = task
    return reach_matrix(grid, reach, positions, directions)
