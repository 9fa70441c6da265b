"""The dense candidate pool of the joint planner: many camera poses per surface patch.

The surface is cut into *patches*: points in one cubic cell of side ``patch_size`` whose normals fall
in one of 26 direction bins (so a patch is nearby, similarly facing points, however finely the mesh is
tessellated). Each patch's representative point (the one nearest the patch's centroid) seeds
``candidates_per_patch`` camera poses, drawn uniformly in its clipped view cone and looking at it. A
pose is kept only if

- it lies in the allowed height band,
- the capability map says some candidate base pose reaches it (the pose's row of the reach matrix is
  not empty),
- it is outside every closed body and at least ``clearance`` from the surface, and
- it sees its representative point (a ray cast).

Points that fewer than ``second_round_below`` of these poses see (of any patch; none, or only a
few that one or two bases reach: a point at the edge of its patch, or seen only through a narrow
gap) seed a second, smaller round of their own, with more samples each (``second_oversample``:
such a point's cone is mostly occluded; :func:`second_draws` keeps the round's samples within the
first round's). On ElevatedTank (seed 0, no parking tolerance) the first round's poses alone need
15 bases where the points' own poses need 13; on the bundled tank (seeds 0, 1, 2 and 11) the
plans' objective fell 8 % with this round (1,852 to 1,696 s in all). The visibility matrix is
then built patch by patch (memory-bounded), and dominated candidates (their points and their
bases both subsets of another candidate's) are removed before the solve.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from ..config.options import PlannerOptions
from ..plan.reasons import Uncoverable
from ..structure.clearance import surface_distance_at_least
from ..structure.patches import surface_patches
from ..structure.surface import inside_closed_bodies
from .cone import cone_z_range, sample_cones
from .pool_reach import reach_matrix
from .pool_visibility import pool_visibility
from .visibility import sorted_csr, to_csr, unoccluded

log = logging.getLogger(__name__)

#: Why a point is uncoverable, by the furthest filter any sample of its seed passed (-1: none): the
#: filters in the order a sample meets them are the height band, inside a closed body, seeing its
#: seed, reached by a base on the map, clear of the surface.
REASON_AFTER = {
    -1: Uncoverable.HEIGHT,
    0: Uncoverable.INSIDE,
    1: Uncoverable.OCCLUDED,
    2: Uncoverable.REACH,
    3: Uncoverable.INSIDE,
    4: Uncoverable.OCCLUDED,
}


@dataclass(frozen=True)
class DensePool:
    """Candidate viewpoints with what each sees and which base poses reach it.

    Attributes
    ----------
    positions : (m, 3) float, metres
    directions : (m, 3) float
        Unit viewing directions (towards each candidate's representative point).
    seed_points : (m,) int
        The representative point each candidate looks at.
    matrix : scipy.sparse.csr_matrix of bool, (m, n_points)
        Visibility: ``matrix[j, i]`` iff candidate j sees point i.
    reach : scipy.sparse.csr_matrix of bool, (m, n_bases)
        ``reach[j, b]`` iff base pose b reaches candidate j on the capability map.
    uncoverable : (u,) int
        Points no candidate sees.
    reasons : tuple of optcover.reasons.Uncoverable
        Why, for each of ``uncoverable``.
    n_patches : int
    n_sampled : int
        Cone samples drawn.
    n_before_dominance : int
        Candidates before dominated ones were removed.
    """

    positions: np.ndarray
    directions: np.ndarray
    seed_points: np.ndarray
    matrix: object
    reach: object
    uncoverable: np.ndarray
    reasons: tuple
    n_patches: int
    n_sampled: int
    n_before_dominance: int

    @property
    def n_candidates(self) -> int:
        return int(self.matrix.shape[0])


def build_dense_pool(
    surface,
    grid,
    capmap,
    options: PlannerOptions,
    rng,
    caster,
    limit=None,
    progress=None,
    executor=None,
) -> DensePool:
    """Sample, filter and ray cast the dense pool (see the module docstring).

    Parameters
    ----------
    surface : optcover.surface.Surface
    grid : optcover.bases.grid.BaseGrid
    capmap : optcover.reach.CapabilityMap
    options : PlannerOptions
        ``options.pool`` sets the patch size and candidates per patch; the sensor, height band and
        clearance come from the planner options.
    rng : numpy.random.Generator
    caster : optcover.visibility.RayCaster
    limit : callable, optional
        Extra limit on base-camera pairs (see :func:`reach_matrix`).
    progress : callable, optional
        ``progress(done, total)`` over the patches ray cast.
    executor : optcover.parallel.Executor, optional
        Where the ray casting runs (None: here); the pool is the same on any.

    Returns
    -------
    DensePool
    """
    popts = options.pool
    points, normals = surface.points, surface.normals
    n = len(points)
    labels, reps = surface_patches(points, normals, popts.patch_size)
    stage = np.full(n, -1)  # per point: the furthest filter a sample of its patch got past
    found = _sample(surface, grid, capmap, options, rng, caster, reps, popts.candidates_per_patch,
                    limit, executor)  # fmt: skip
    n_sampled = found.n_drawn
    np.maximum.at(stage, np.arange(n), found.stage[labels])
    positions, directions, seeds, reach = (
        [found.positions],
        [found.directions],
        [found.seeds],
        [found.reach],
    )
    # the visibility of the first round, patch by patch
    rows, cols = pool_visibility(surface, found, caster, options, progress, 0, len(reps), executor)
    seen_by = np.bincount(cols, minlength=n)  # first-round candidates seeing each point
    # second round: points few of the first round's candidates see seed candidates of their own
    low, high = cone_z_range(points, normals, options.sensor)
    in_band = (high >= options.min_height) & (low <= options.max_height)
    second = np.flatnonzero((seen_by < popts.second_round_below) & in_band)
    n_second = 0
    if len(second):
        k = max(4, popts.candidates_per_patch // 4)
        extra = _sample(surface, grid, capmap, options, rng, caster, second, k, limit, executor,
                        draws=second_draws(popts, k, len(second), found.n_drawn))  # fmt: skip
        n_sampled += extra.n_drawn
        # each point's own cone says best why a point none sees stays unseen
        unseen = seen_by[second] == 0
        stage[second[unseen]] = extra.stage[unseen]
        r2, c2 = pool_visibility(surface, extra, caster, options, None, 0, len(second), executor)
        rows = np.concatenate([rows, (r2 + len(found.positions)).astype(np.int32)])
        cols = np.concatenate([cols, c2])
        positions.append(extra.positions)
        directions.append(extra.directions)
        seeds.append(extra.seeds)
        reach.append(extra.reach)
        n_second = len(extra.positions)
    positions = np.vstack(positions)
    directions = np.vstack(directions)
    seeds = np.concatenate(seeds)
    reach = sparse.vstack(reach, format="csr") if reach else sparse.csr_matrix((0, len(grid)))
    matrix = sorted_csr(rows, cols, (len(positions), n))
    del rows, cols
    before = len(positions)
    keep = undominated(matrix, reach, options.pool.dominance_work)
    matrix, reach = matrix[keep], reach[keep]
    positions, directions, seeds = positions[keep], directions[keep], seeds[keep]
    covered = np.zeros(n, dtype=bool)
    covered[matrix.indices] = True
    uncoverable = np.flatnonzero(~covered)
    reasons = tuple(REASON_AFTER[int(stage[i])] for i in uncoverable)
    log.info(
        "dense pool: %d patches, %d candidates (%d from a second round for %d points), %d after "
        "removing dominated ones; %d of %d points uncoverable",
        len(reps), before, n_second, len(second), len(positions), len(uncoverable), n,
    )  # fmt: skip
    return DensePool(
        positions=positions,
        directions=directions,
        seed_points=seeds,
        matrix=matrix,
        reach=reach.tocsr(),
        uncoverable=uncoverable,
        reasons=reasons,
        n_patches=int(len(reps)),
        n_sampled=int(n_sampled),
        n_before_dominance=int(before),
    )


def second_draws(popts, k: int, n_points: int, first_draws: int) -> int:
    """Cone samples each of the second round's ``n_points`` points draws for its ``k``
    candidates: ``second_oversample * k``, but no more than the first round's samples
    (``first_draws``) shared among them (at scale most of its points are hopeless: the bunny's
    underside), and never fewer than the first round's ``oversample * k``, the floor that can take
    the round past the first round's samples (more than ``first_draws / (oversample * k)``
    points: four a patch with the defaults; the 16k bunny's round has 1,790 points, its 1,087
    patches allow 4,348)."""
    share = first_draws // max(n_points, 1)
    return max(popts.oversample * k, min(popts.second_oversample * k, share))


@dataclass(frozen=True)
class _Sampled:
    positions: np.ndarray  # (m, 3)
    directions: np.ndarray  # (m, 3)
    seeds: np.ndarray  # (m,) point each looks at
    reach: object  # (m, b) csr
    stage: np.ndarray  # (len(seed points),) furthest filter passed by any sample, -1: none
    n_drawn: int


def _sample(
    surface, grid, capmap, options, rng, caster, seeds, k, limit, executor=None, draws=None
) -> _Sampled:
    """Up to ``k`` feasible candidates looking at each of ``seeds`` (point indices), from
    ``draws`` cone samples each (default ``options.pool.oversample * k``).

    The cheap filters (height band, inside a closed body, sees its seed) run on every sample; the
    costly ones (some base reaches it on the map, clearance from the surface) only on as many
    samples per seed, in their random order, as it takes to find ``k``.
    """
    points, normals = surface.points, surface.normals
    seeds = np.asarray(seeds, dtype=int)
    draws = options.pool.oversample * k if draws is None else int(draws)
    samples = sample_cones(points[seeds], normals[seeds], draws, options.sensor, rng)
    owner = np.repeat(np.arange(len(seeds)), draws)
    flat = samples.reshape(-1, 3)
    passed = np.full(len(seeds), -1)
    z = flat[:, 2]
    idx = np.flatnonzero((z >= options.min_height) & (z <= options.max_height))
    np.maximum.at(passed, owner[idx], 0)
    idx = idx[~inside_closed_bodies(surface.closed_bodies, flat[idx])]
    np.maximum.at(passed, owner[idx], 1)
    if len(idx):
        idx = idx[unoccluded(caster, flat[idx], points[seeds[owner[idx]]], executor)]
    np.maximum.at(passed, owner[idx], 2)
    direction = points[seeds[owner]] - flat
    direction /= np.linalg.norm(direction, axis=1)[:, None]

    found = {}  # sample -> its reach row, for the samples kept

    def feasible(cand):
        rows = reach_matrix(grid, capmap, flat[cand], direction[cand], limit, executor)
        ok = np.diff(rows.indptr) > 0
        for local in np.flatnonzero(ok):
            found[int(cand[local])] = rows.indices[rows.indptr[local] : rows.indptr[local + 1]]
        np.maximum.at(passed, owner[cand[ok]], 3)
        if options.clearance > 0 and ok.any():
            ok[ok] = surface_distance_at_least(surface.mesh, flat[cand[ok]], options.clearance)
        np.maximum.at(passed, owner[cand[ok]], 4)
        return ok

    idx = _first_per_group(idx, owner, k, feasible)
    idx = idx[np.argsort(owner[idx], kind="stable")]
    return _Sampled(
        positions=flat[idx],
        directions=direction[idx],
        seeds=seeds[owner[idx]],
        reach=_rows([found[int(i)] for i in idx], len(grid)),
        stage=passed,
        n_drawn=int(len(flat)),
    )


def _rows(rows, width: int) -> sparse.csr_matrix:
    """A boolean CSR matrix from per-row column arrays."""
    counts = np.array([len(r) for r in rows], dtype=np.int64)
    cols = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    return to_csr(np.repeat(np.arange(len(rows)), counts), cols, (len(rows), width))


def _first_per_group(idx, owner, n: int, predicate, chunk: int | None = None) -> np.ndarray:
    """The first ``n`` of ``idx`` per group ``owner[idx]`` (in order) for which ``predicate``
    holds, evaluating it on chunks of ``chunk`` per group (default ``n``) while groups are short."""
    idx = np.asarray(idx, dtype=int)
    if len(idx) == 0:
        return idx
    chunk = n if chunk is None else chunk
    groups = owner[idx]
    rank = _rank_within(groups)
    count = np.zeros(int(owner.max()) + 1, dtype=int)
    chosen = []
    start = 0
    while start <= rank.max():
        window = np.flatnonzero((rank >= start) & (rank < start + chunk) & (count[groups] < n))
        start += chunk
        if len(window) == 0:
            continue
        ok = window[predicate(idx[window])]
        take = ok[_rank_within(groups[ok]) + count[groups[ok]] < n]
        np.add.at(count, groups[take], 1)
        chosen.append(take)
    if not chosen:
        return idx[:0]
    return idx[np.sort(np.concatenate(chosen))]


def _rank_within(groups) -> np.ndarray:
    """Rank of each element within its group, in order of appearance."""
    groups = np.asarray(groups)
    if len(groups) == 0:
        return np.zeros(0, dtype=int)
    order = np.argsort(groups, kind="stable")
    g = groups[order]
    starts = np.r_[0, np.flatnonzero(np.diff(g)) + 1]
    rank_sorted = np.arange(len(g)) - np.repeat(starts, np.diff(np.r_[starts, len(g)]))
    rank = np.empty(len(g), dtype=int)
    rank[order] = rank_sorted
    return rank


def undominated(matrix, reach, work: int, max_checks: int = 256) -> np.ndarray:
    """Mask of candidates no other candidate dominates.

    Candidate ``j`` is dominated by ``k`` when ``k`` sees every point ``j`` sees and is reached by
    every base pose that reaches ``j`` (ties: the lower index stays). Supersets of ``j`` must contain
    ``j``'s rarest point, so only candidates seeing it are tested (at most ``max_checks`` of them,
    largest first): what is removed is always dominated; on huge pools some dominated candidates may
    stay.

    Parameters
    ----------
    matrix : (m, n) csr bool
    reach : (m, b) csr bool
    work : int
        Word operations the test may spend in all (``PoolOptions.dominance_work``).

    Returns
    -------
    (m,) bool
    """
    m = matrix.shape[0]
    if m == 0:
        return np.zeros(0, dtype=bool)
    matrix, reach = _sorted_bool(matrix), _sorted_bool(reach)
    words_p, words_r = (matrix.shape[1] + 63) // 64, (reach.shape[1] + 63) // 64
    # at most ``work`` word operations in all: fewer supersets tried on huge pools
    max_checks = int(np.clip(int(work) // max(1, m * (words_p + words_r)), 8, max_checks))
    if m * (words_p + words_r) * 8 > 2_000_000_000:  # bitsets too large to hold: keep them all
        log.info(
            "dominance test skipped: %d candidates x %d columns",
            m,
            matrix.shape[1] + reach.shape[1],
        )
        return np.ones(m, dtype=bool)
    # points first (few words), then the bases of the candidates left (often many more words)
    points, bases = _bitsets(matrix, words_p), _bitsets(reach, words_r)
    size = np.diff(matrix.indptr) + np.diff(reach.indptr)
    csc = matrix.tocsc()
    col_count = np.diff(csc.indptr)
    keep = np.ones(m, dtype=bool)
    for j in range(m):
        cols = matrix.indices[matrix.indptr[j] : matrix.indptr[j + 1]]
        if len(cols) == 0:
            keep[j] = False
            continue
        rare = cols[np.argmin(col_count[cols])]
        others = csc.indices[csc.indptr[rare] : csc.indptr[rare + 1]]
        others = others[(others != j) & keep[others]]
        others = others[(size[others] > size[j]) | ((size[others] == size[j]) & (others < j))]
        if len(others) == 0:
            continue
        if len(others) > max_checks:
            others = others[np.argsort(-size[others], kind="stable")[:max_checks]]
        others = others[~(points[j][None, :] & ~points[others]).any(axis=1)]
        if len(others) and (~(bases[j][None, :] & ~bases[others]).any(axis=1)).any():
            keep[j] = False
    return keep


def _sorted_bool(m):
    """A boolean CSR matrix with sorted indices: ``m`` itself when it is one (no copy), else a
    copy (the argument is never changed)."""
    m = m.tocsr().astype(bool, copy=False)
    if not m.has_sorted_indices:
        m = m.copy()
        m.sort_indices()
    return m


def _bitsets(csr, words: int) -> np.ndarray:
    """Rows of a boolean CSR matrix as bitsets, ``(m, words)`` uint64."""
    m = csr.shape[0]
    bits = np.zeros((m, words), dtype=np.uint64)
    rows = np.repeat(np.arange(m), np.diff(csr.indptr))
    cols = csr.indices.astype(np.int64)
    np.bitwise_or.at(
        bits, (rows, cols // 64), np.left_shift(np.uint64(1), (cols % 64).astype(np.uint64))
    )
    return bits
