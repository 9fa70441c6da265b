"""Visibility of inspection points from camera viewpoints: the sparse visibility matrix.

A point ``p`` with unit normal ``n`` is seen from a camera at ``c`` looking along unit ``u`` iff

- ``d = |p - c|`` lies in ``[d_min, d_max]``,
- the angle between ``u`` and ``p - c`` is at most ``fov / 2``,
- the angle between ``n`` and ``c - p`` is at most the incidence angle, and
- the segment ``c -> p`` crosses no face before it reaches ``p``: a ray cast from ``c`` towards ``p``
  (Embree) first hits the mesh at distance ``t >= d - tol``, and
- with ``max_mm_per_px`` set, the camera samples it at least that finely:
  ``d x pitch / cos(incidence) <= max_mm_per_px`` (:class:`optcover.config.options.SensorModel`),
- it does not pass below the floor: the floor (z = 0) is opaque, so both ends lie at z >= 0 (within
  :data:`optcover.floor.FLOOR_EPS`); the segment between them then stays above it.

Distances are compared, never face ids (a ray through an edge hits the neighbour face), and rays start
at the camera, never on the surface (no self-hits). This is the hot path: the geometric tests are
matrix products over chunks of candidates, and only pairs that pass them are ray cast.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

from ..config.options import SensorModel
from ..errors import ConfigError
from ..parallel import Resource, blocks, runs_elsewhere
from ..structure.floor import FLOOR_EPS

log = logging.getLogger(__name__)

#: Pairs (candidate, point) handled at once; bounds the memory of a chunk (~100 bytes a pair).
CHUNK_PAIRS = 4_000_000


@dataclass
class RayCaster:
    """Casts occlusion rays against a mesh with Embree, counting them.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    tol : float, metres
        A hit closer than ``d - tol`` occludes a target at distance ``d``; default
        ``1e-5 x`` the mesh's bounding-box diagonal.
    record : bool
        Keep every ray cast (benchmarks cast them again alone).
    """

    mesh: object
    tol: float | None = None
    record: bool = False
    n_rays: int = 0
    ray_seconds: float = 0.0
    recorded: list = field(default_factory=list, repr=False)
    _intersector: object = field(default=None, repr=False)
    _resource: object = field(default=None, repr=False)

    def __post_init__(self):
        import trimesh

        if self.tol is None:
            self.tol = 1e-5 * float(max(self.mesh.scale, 1e-9))
        if not trimesh.ray.has_embree:
            log.warning(
                "Embree is not available (install embreex): trimesh's pure-Python ray engine is "
                "orders of magnitude slower"
            )
        # trimesh's intersects_first rounds ray origins to float32 in the mesh's own frame (before
        # its Embree wrapper shifts and scales them): far from the origin (site coordinates) that
        # moves a camera by 0.1 mm at 2.5 km, and grazing rays then miss occluders near their
        # edges. Cast in a frame centred on the structure instead.
        centre = np.asarray(self.mesh.bounds, dtype=float).mean(axis=0)
        if np.abs(centre).max() > max(float(self.mesh.scale), 1e-9):
            self._shift = centre
            local = trimesh.Trimesh(self.mesh.vertices - centre, self.mesh.faces, process=False)
            self._intersector = local.ray
        else:
            self._shift = np.zeros(3)
            self._intersector = self.mesh.ray
        tris = np.asarray(self.mesh.triangles, dtype=float)
        self._v0 = tris[:, 0]
        self._fn = np.asarray(self.mesh.face_normals, dtype=float)

    def resource(self):
        """This caster as an :class:`optcover.parallel.Resource`: what a worker builds the same
        caster from (the mesh's vertices, faces and face normals, the tolerance), once."""
        if self._resource is None:
            v = np.asarray(self.mesh.vertices, dtype=float)
            f = np.asarray(self.mesh.faces, dtype=np.int64)
            payload = (v, f, self._fn, float(self.tol))
            self._resource = Resource("ray-caster", caster_from, payload, local=self)
        return self._resource

    @property
    def has_embree(self) -> bool:
        import trimesh

        return bool(trimesh.ray.has_embree)

    def unoccluded(self, origins, targets) -> np.ndarray:
        """Whether each segment ``origins[i] -> targets[i]`` reaches its target unblocked.

        Blocked by a face of the mesh before the target, or by the floor (an end below z = 0).

        Parameters
        ----------
        origins, targets : (k, 3) float, metres

        Returns
        -------
        (k,) bool
        """
        import time

        origins = np.asarray(origins, dtype=float)
        targets = np.asarray(targets, dtype=float)
        if len(origins) == 0:
            return np.zeros(0, dtype=bool)
        delta = targets - origins
        dist = np.linalg.norm(delta, axis=1)
        dirs = delta / dist[:, None]
        t0 = time.perf_counter()
        hit = self._intersector.intersects_first(origins - self._shift, dirs)
        self.ray_seconds += time.perf_counter() - t0
        self.n_rays += len(origins)
        if self.record:  # for benchmarks: the same rays can be cast again alone
            self.recorded.append((origins, dirs))
        hit = np.asarray(hit)
        ok = hit >= 0
        # distance to the hit face's plane, in float64 (Embree works in float32)
        fn = self._fn[hit[ok]]
        denom = np.einsum("ij,ij->i", fn, dirs[ok])
        num = np.einsum("ij,ij->i", fn, self._v0[hit[ok]] - origins[ok])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        t = np.where(np.abs(denom) > 1e-9, t, -np.inf)  # grazing hit: count it as blocking
        visible = np.zeros(len(origins), dtype=bool)
        # a miss cannot happen for a target inside a face it looks at: treat it as not visible
        visible[ok] = t >= dist[ok] - self.tol
        visible &= (origins[:, 2] >= -FLOOR_EPS) & (targets[:, 2] >= -FLOOR_EPS)  # opaque floor
        return visible


def caster_from(payload) -> RayCaster:
    """The :class:`RayCaster` of :meth:`RayCaster.resource`'s payload (on a worker)."""
    import trimesh

    vertices, faces, face_normals, tol = payload
    caster = RayCaster(trimesh.Trimesh(vertices, faces, process=False), tol=tol)
    caster._fn = np.asarray(face_normals, dtype=float)  # exactly the planner's normals
    return caster


def unoccluded_block(task, caster: RayCaster):
    """A task of :func:`unoccluded`: ``(visible (k,) bool, rays, seconds)`` of one block."""
    origins, targets = task
    n0, s0 = caster.n_rays, caster.ray_seconds
    ok = caster.unoccluded(origins, targets)
    return ok, caster.n_rays - n0, caster.ray_seconds - s0


#: Rays per task of :func:`unoccluded` (fixed: the answer never depends on the workers).
RAY_BLOCK = 250_000


def unoccluded(caster: RayCaster, origins, targets, executor=None) -> np.ndarray:
    """:meth:`RayCaster.unoccluded` in blocks of :data:`RAY_BLOCK` rays on ``executor`` (None:
    here); the rays cast are counted on ``caster``. Each ray's answer is its own, so the blocks
    change nothing but the memory of the temporaries (about 200 bytes a ray).

    Parameters
    ----------
    caster : RayCaster
    origins, targets : (k, 3) float, metres
    executor : optcover.parallel.Executor, optional

    Returns
    -------
    (k,) bool
    """
    if len(origins) <= RAY_BLOCK:
        return caster.unoccluded(origins, targets)
    spans = blocks(len(origins), RAY_BLOCK)
    if not runs_elsewhere(executor):  # blocks here too: bounded temporaries
        return np.concatenate([caster.unoccluded(origins[a:b], targets[a:b]) for a, b in spans])
    tasks = [(origins[a:b], targets[a:b]) for a, b in spans]
    answers = executor.map(unoccluded_block, tasks, {"caster": caster.resource()})
    caster.n_rays += sum(n for _, n, _ in answers)
    caster.ray_seconds += sum(s for _, _, s in answers)
    return np.concatenate([ok for ok, _, _ in answers])


#: Elements of one block of the geometric test (fits in cache; big temporaries cost page faults).
BLOCK = 1 << 16


def geometric_mask(positions, directions, points, normals, sensor: SensorModel) -> np.ndarray:
    """The sensor model's distance and angle tests, without occlusion.

    Parameters
    ----------
    positions : (m, 3) float, metres
        Camera positions.
    directions : (m, 3) float
        Unit viewing directions.
    points : (n, 3) float, metres
    normals : (n, 3) float
        Unit point normals.
    sensor : SensorModel

    Returns
    -------
    (m, n) bool
        ``True`` where the point lies in range, in the field of view and faces the camera.
    """
    rows, cols = geometric_pairs(positions, directions, points, normals, sensor)
    mask = np.zeros((len(positions), len(points)), dtype=bool)
    mask[rows, cols] = True
    return mask


def geometric_pairs(
    positions, directions, points, normals, sensor: SensorModel, exact: bool = True
):
    """Index pairs (camera, point) that pass the sensor model's distance and angle tests.

    The tests run in float32 on cache-sized blocks with a small slack, so they find a superset of
    the pairs; with ``exact`` the survivors are then tested again in float64.

    Returns
    -------
    rows, cols : (q,) int
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    directions = np.asarray(directions, dtype=float).reshape(-1, 3)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    m, n = len(positions), len(points)
    if m == 0 or n == 0:
        return np.zeros(0, int), np.zeros(0, int)
    origin = points.mean(axis=0)
    span = float(np.abs(points - origin).max() + np.abs(positions - origin).max() + sensor.d_max)
    slack = np.float32(1e-5 * span)  # float32 rounding of these sums, with a wide margin
    c = (positions - origin).astype(np.float32)
    p = (points - origin).astype(np.float32)
    u = directions.astype(np.float32)
    nr = normals.astype(np.float32)
    pp = np.einsum("ij,ij->i", p, p)
    cc = np.einsum("ij,ij->i", c, c)
    uc = np.einsum("ij,ij->i", u, c)
    npp = np.einsum("ij,ij->i", nr, p)
    cos_fov = np.float32(np.cos(np.radians(sensor.fov_deg) / 2.0))
    cos_inc = np.float32(np.cos(np.radians(sensor.incidence_deg)))
    limit = getattr(sensor, "max_mm_per_px", None)
    if limit is not None:  # d pitch / cos(inc) <= limit  <=>  d^2 pitch <= limit x facing
        pitch = np.float32(sensor.pixel_pitch)
        lim = np.float32(float(limit) / 1000.0)
    lo2 = np.float32(max(sensor.d_min - float(slack), 0.0) ** 2)
    hi2 = np.float32((sensor.d_max + float(slack)) ** 2)
    step = max(1, BLOCK // n)
    out_r, out_c = [], []
    for s in range(0, m, step):
        cb = c[s : s + step]
        d2 = cb @ p.T
        d2 *= -2.0
        d2 += cc[s : s + step, None]
        d2 += pp[None, :]
        ok = (d2 >= lo2) & (d2 <= hi2)
        np.maximum(d2, 0.0, out=d2)
        d = np.sqrt(d2, out=d2)
        along = u[s : s + step] @ p.T
        along -= uc[s : s + step, None]
        ok &= along >= d * cos_fov - slack
        facing = cb @ nr.T
        facing -= npp[None, :]
        ok &= facing >= d * cos_inc - slack
        if limit is not None:
            ok &= d * d * pitch <= lim * facing + slack
        r, k = np.nonzero(ok)
        out_r.append(r + s)
        out_c.append(k)
    rows, cols = np.concatenate(out_r), np.concatenate(out_c)
    if exact and len(rows):
        keep = exact_geometry(
            positions[rows], directions[rows], points[cols], normals[cols], sensor
        )
        rows, cols = rows[keep], cols[keep]
    return rows, cols


def exact_geometry(cameras, directions, points, normals, sensor: SensorModel) -> np.ndarray:
    """The distance and angle tests pair by pair in float64: ``(k, 3)`` arrays in, ``(k,)`` bool out."""
    v = points - cameras
    d = np.sqrt(np.einsum("ij,ij->i", v, v))
    ok = (d >= sensor.d_min) & (d <= sensor.d_max)
    ok &= np.einsum("ij,ij->i", directions, v) >= d * np.cos(np.radians(sensor.fov_deg) / 2.0)
    facing = -np.einsum("ij,ij->i", normals, v)
    ok &= facing >= d * np.cos(np.radians(sensor.incidence_deg))
    limit = getattr(sensor, "max_mm_per_px", None)
    if limit is not None:  # sampling distance d x pitch / cos(incidence), metres per pixel
        ok &= d * d * sensor.pixel_pitch <= float(limit) / 1000.0 * facing
    return ok


def visible_pairs(positions, directions, points, normals, sensor, caster: RayCaster, columns=None):
    """Visibility of ``points[columns]`` from each camera, as (row, point) index pairs.

    Parameters
    ----------
    positions, directions : (m, 3) float
    points, normals : (n, 3) float
    sensor : SensorModel
    caster : RayCaster
    columns : (k,) int, optional
        Restrict the test to these points (default: all).

    Returns
    -------
    rows : (q,) int
        Camera index (into ``positions``).
    cols : (q,) int
        Point index (into ``points``).
    """
    columns = np.arange(len(points)) if columns is None else np.asarray(columns, dtype=int)
    rows_out, cols_out = [], []
    if len(columns) == 0 or len(positions) == 0:
        return np.zeros(0, int), np.zeros(0, int)
    pts, nrm = points[columns], normals[columns]
    step = max(1, CHUNK_PAIRS // max(len(columns), 1))
    for start in range(0, len(positions), step):
        pos = positions[start : start + step]
        r, k = geometric_pairs(pos, directions[start : start + step], pts, nrm, sensor)
        if len(r) == 0:
            continue
        ok = caster.unoccluded(pos[r], pts[k])
        rows_out.append(r[ok] + start)
        cols_out.append(columns[k[ok]])
    if not rows_out:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(rows_out), np.concatenate(cols_out)


def visibility_matrix(positions, directions, points, normals, mesh, sensor, caster=None):
    """Sparse visibility matrix of cameras (rows) and points (columns).

    Parameters
    ----------
    positions : (m, 3) float, metres
        Camera positions.
    directions : (m, 3) float
        Viewing directions (normalised here).
    points : (n, 3) float, metres
    normals : (n, 3) float
        Unit normals.
    mesh : trimesh.Trimesh
        Occluders.
    sensor : SensorModel
    caster : RayCaster, optional
        Reuse one (and its ray count) across calls.

    Returns
    -------
    scipy.sparse.csr_matrix of bool, (m, n)
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    directions = np.asarray(directions, dtype=float).reshape(-1, 3)
    if positions.shape != directions.shape:
        raise ConfigError("positions and directions must have the same shape (m, 3)")
    norms = np.linalg.norm(directions, axis=1)
    if len(norms) and not (norms > 0).all():
        raise ConfigError("viewing directions must be non-zero")
    directions = directions / norms[:, None] if len(norms) else directions
    caster = caster or RayCaster(mesh)
    rows, cols = visible_pairs(positions, directions, points, normals, sensor, caster)
    return to_csr(rows, cols, (len(positions), len(points)))


def to_csr(rows, cols, shape) -> sparse.csr_matrix:
    """Boolean CSR matrix with ones at ``(rows[i], cols[i])``."""
    data = np.ones(len(rows), dtype=bool)
    m = sparse.csr_matrix((data, (rows, cols)), shape=shape, dtype=bool)
    m.sum_duplicates()
    m.sort_indices()
    return m


def sorted_csr(rows, cols, shape) -> sparse.csr_matrix:
    """Boolean CSR matrix of pairs already in row-major order without repeats (what the ray
    casting produces), built without the COO staging and sorting of :func:`to_csr` (whose answer
    it equals); pairs in any other order go through :func:`to_csr`.

    Parameters
    ----------
    rows, cols : (q,) int
    shape : (m, n)
    """
    rows, cols = np.asarray(rows), np.asarray(cols)
    m, n = shape
    q = len(rows)
    in_order = True
    for a in range(0, max(q - 1, 0), 1 << 22):  # in pieces: bounded temporaries
        b = min(a + (1 << 22) + 1, q)
        dr, dc = np.diff(rows[a:b]), np.diff(cols[a:b])
        if not ((dr > 0) | ((dr == 0) & (dc > 0))).all() or (dr < 0).any():
            in_order = False
            break
    if q and (rows[0] < 0 or rows[-1] >= m or cols.min() < 0 or cols.max() >= n):
        in_order = False
    if not in_order:
        return to_csr(rows, cols, shape)
    index = np.int32 if max(m, n, q) < 2**31 - 1 else np.int64
    indptr = np.zeros(m + 1, dtype=index)
    np.cumsum(np.bincount(rows, minlength=m), out=indptr[1:])
    out = sparse.csr_matrix(
        (np.ones(q, dtype=bool), cols.astype(index, copy=False), indptr), shape=shape
    )
    out.has_sorted_indices = True
    return out
