"""What the joint planner knows of a (base pose, camera pose) pair beyond the capability map.

- :func:`pair_limit`: the limits on a pair besides the map (the user's ``arm_reach`` sphere, the
  shoulder-camera corridor), the one definition the dense pool and the base refinement use
  (:func:`reach_model`);
- :func:`alike_pairs`: after a pair fails verification, the pairs likely to fail alike (set aside
  unchecked by :class:`~optcover.joint.lazy.LazyVerification`);
- :func:`pair_prefetcher` and :func:`handed_ahead`: pairs checked ahead on an executor's
  workers, in batches or one at a time ahead of a loop that checks them in turn.
"""

from __future__ import annotations

import numpy as np

from ..config import options as cfg
from ..floorspace.grid import BaseGrid
from ..reach.sphere import ReachSphere


def arm_reach_limit(robot: cfg.RobotParams):
    """The user's optional extra limit on reach: a sphere of ``arm_reach`` about the shoulder
    (``arm_base_height`` above the base centre), or None when ``arm_reach`` is not set."""
    if robot.arm_reach is None:
        return None
    sphere = ReachSphere.of(robot)
    return lambda base_xy, positions: sphere.reaches(base_xy, 0.0, positions)


def pair_limit(options: cfg.PlannerOptions, caster):
    """The limits on a (base, camera) pair beyond the capability map, as one
    ``limit(base_xy, positions) -> bool mask``, or None: the user's ``arm_reach`` sphere, and with
    ``pool.corridor`` a clear segment from the shoulder to the camera."""
    sphere = arm_reach_limit(options.robot)
    if not options.pool.corridor:
        return sphere
    height = float(options.robot.arm_base_height)

    def limit(base_xy, positions):
        shoulder = np.column_stack([base_xy, np.full(len(base_xy), height)])
        ok = caster.unoccluded(shoulder, positions)
        if sphere is not None:
            ok &= sphere(base_xy, positions)
        return ok

    return limit


def reach_model(problem):
    """The reach model the dense pool chose pairs on, as one callable:
    ``reach(base_xy (n, 2), base_yaw (n,), positions (n, 3), directions (n, 3)) -> (n,) bool``.

    The capability map is asked as :func:`optcover.views.pool_reach.reach_matrix` asks it: at the
    base pose's yaw where the map depends on it, else at yaw 0 (the plan's yaw then only turns the
    base towards the work); and the pool's other limits on a pair (:func:`pair_limit`: the
    user's ``arm_reach``, the shoulder-camera corridor) apply too.
    """
    from ..views.visibility import RayCaster

    capmap, dependent = problem.capmap, problem.grid.yaw_dependent
    caster = RayCaster(problem.surface.mesh) if problem.options.pool.corridor else None
    limit = pair_limit(problem.options, caster)

    def reach(base_xy, base_yaw, positions, directions):
        yaw = np.asarray(base_yaw, dtype=float) if dependent else np.zeros(len(base_xy))
        ok = capmap.reaches(base_xy, yaw, positions, directions)
        if limit is not None:
            ok &= limit(np.asarray(base_xy, dtype=float), np.asarray(positions, dtype=float))
        return ok

    return reach


def alike_pairs(capmap, pool, grid: BaseGrid, yaws):
    """``alike(view, base, result)``: pairs likely to fail as a failed one did.

    - A failure relative to the base (:attr:`optcover.reasons.PairFailure.relative`: IK, the
      robot's own links, the floor): the pool's pairs in the same capability-map cell.
    - A collision with the structure (it depends on where the pair stands): the same view from
      the base poses within one grid step of the failed one, at the same yaw (the arm takes
      nearly the same configuration there).
    - The drive pose colliding at the base (:attr:`~optcover.reasons.PairFailure.DRIVE_POSE`,
      whatever the view): every pair of that base pose (they fail alike, for certain).

    Parameters
    ----------
    capmap : optcover.reach.CapabilityMap
    pool : optcover.dense.DensePool
    grid : BaseGrid
    yaws : (len(grid),) float, radians
        The yaw each base pose is planned with.
    """
    from ..plan.reasons import PairFailure, Reason

    reach = pool.reach.tocsr().astype(bool)
    reach.sort_indices()
    indptr, bases = reach.indptr, reach.indices.astype(np.int64)  # (view, base) pairs, row-major
    views = np.repeat(np.arange(reach.shape[0]), np.diff(indptr))
    cells = capmap.cell_index(
        grid.xy[bases], np.asarray(yaws)[bases], pool.positions[views], pool.directions[views]
    )
    order = np.argsort(cells, kind="stable")
    by_cell = cells[order]
    near = 1.01 * float(grid.step)
    columns = reach.tocsc()

    def alike(view, base, result):
        failure = getattr(result, "failure", None)
        if not isinstance(failure, Reason):
            return ()
        lo, hi = indptr[view], indptr[view + 1]
        if failure.kind is PairFailure.DRIVE_POSE:
            served = columns.indices[columns.indptr[base] : columns.indptr[base + 1]]
            return [(int(v), int(base)) for v in served if v != view]
        if failure.kind is PairFailure.COLLISION:
            row = bases[lo:hi]
            close = np.linalg.norm(grid.xy[row] - grid.xy[base], axis=1) <= near
            if grid.yaw_dependent:  # another yaw of a yaw-dependent robot turns the arm elsewhere
                close &= grid.yaw[row] == grid.yaw[base]
            return [(view, int(b)) for b in row[close] if b != base]
        if not getattr(failure.kind, "relative", False):
            return ()
        k = lo + np.searchsorted(bases[lo:hi], base)  # the pair, in its view's sorted row
        if k >= hi or bases[k] != base or cells[k] < 0:
            return ()
        first, last = (
            np.searchsorted(by_cell, cells[k], "left"),
            np.searchsorted(by_cell, cells[k], "right"),
        )
        members = order[first:last]
        return zip(views[members].tolist(), bases[members].tolist())

    return alike


def pair_prefetcher(verifier, executor, pool, sight=None, wait: bool = True):
    """``prefetch(requests)`` of ``(view, base_xy (2,), yaw, q_init)``: the verifier's checks of
    pool views computed ahead on ``executor`` (:meth:`optcover.robot.verifier.Verifier.prefetch`;
    ``wait`` False: started, and it returns at once), with the points each view claims when
    ``sight`` (a :class:`~optcover.robot.occlusion.SightCheck`) is given."""

    def prefetch(requests):
        verifier.prefetch(
            [(v, xy, yaw, pool.positions[v], pool.directions[v], q, False,
              None if sight is None else sight.targets(v)) for v, xy, yaw, q in requests],
            executor, wait=wait,
        )  # fmt: skip

    return prefetch


def handed_ahead(stream, depth: int, known, hand):
    """The items of ``stream`` in order, the next ``depth`` of them handed ahead as it goes:
    each item not ``known(item)`` when it enters the window of ``depth`` items ahead of the one
    yielded goes to ``hand(items)`` (a batch per step; the lazy verification's repair hands its
    next pairs to be checked on workers while it checks one). ``depth`` <= 0: nothing is handed.
    """
    from collections import deque

    if depth <= 0:
        yield from stream
        return
    window: deque = deque()
    while True:
        fresh = []
        while len(window) < depth:
            item = next(stream, None)
            if item is None:
                break
            window.append(item)
            if not known(item):
                fresh.append(item)
        if fresh:
            hand(fresh)
        if not window:
            return
        yield window.popleft()
