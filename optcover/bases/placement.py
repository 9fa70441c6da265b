"""Base placement: where the mobile base stands so that its arm reaches a group of viewpoints.

One base at floor position ``b = (x, y)`` carries the arm's shoulder at ``(x, y, h)`` with
``h = robot.arm_base_height``. A camera viewpoint ``v`` is within reach iff
``|v - (x, y, h)| <= R`` (``R = robot.arm_reach``), i.e. iff the *horizontal* distance
``|b - v_xy|`` is at most ``r(v) = sqrt(R**2 - (v_z - h)**2)`` (no base reaches ``v`` if
``|v_z - h| > R``). The base body is a disc of radius ``robot.radius`` that must keep clear of the
structure's floor footprint.

:func:`place_base` solves, with cvxpy and Clarabel, the second-order-cone program

.. math::

    \\max_{b, t}\\; t \\quad \\text{s.t.}\\quad |b - v_{i,xy}| \\le r_i - t \\;\\forall i,
    \\qquad n_j^\\top b \\ge c_j + \\rho \\;\\forall j

where the second family are half-planes that separate the base disc (radius ``rho``) from each
nearby convex piece of the footprint. They are built from a linearisation point (the separating
line through the piece's nearest point, normal towards the point) and re-built around each new
solution: a sequential convex programme whose iterates, once feasible, stay feasible and never get
worse. The footprint is not convex, so the answer is a local optimum; every answer is rechecked
numerically (reach with numpy, clearance exactly with shapely) before it is reported feasible.

:func:`place_bases` places one base per cluster and splits clusters that no base can serve.
"""

from __future__ import annotations

import functools
import logging
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..config import RobotParams, validate_robot
from ..errors import ConfigError, MeshError, unknown_option

logger = logging.getLogger(__name__)

__all__ = [
    "BLOCKED",
    "FAILED",
    "FEASIBLE_STATUSES",
    "INFEASIBLE",
    "OBJECTIVES",
    "OPTIMAL",
    "OPTIMAL_INACCURATE",
    "TOO_CLOSE",
    "BaseAssignment",
    "Footprint",
    "Placement",
    "PlacementOptions",
    "PlacementResult",
    "Unreachable",
    "as_footprint",
    "horizontal_reach",
    "place_base",
    "place_bases",
    "reach_margins",
    "split_in_two",
    "validate_placement_options",
]

# Status vocabulary of a placement (one vocabulary, mapped from cvxpy's statuses).
OPTIMAL = "OPTIMAL"
"""Every constraint holds when rechecked; the solver reported ``optimal``."""
OPTIMAL_INACCURATE = "OPTIMAL_INACCURATE"
"""Every constraint holds when rechecked; the solver reported ``optimal_inaccurate``."""
INFEASIBLE = "INFEASIBLE"
"""No base position reaches every viewpoint (proven by the convex reach-only programme)."""
BLOCKED = "BLOCKED"
"""Positions that reach every viewpoint exist, but none found keeps clear of the structure."""
TOO_CLOSE = "TOO_CLOSE"
"""No position found keeps every viewpoint at least ``min_reach`` from the shoulder axis."""
FAILED = "FAILED"
"""The solver failed, or its answer did not pass the numerical recheck."""

FEASIBLE_STATUSES = frozenset({OPTIMAL, OPTIMAL_INACCURATE})
OBJECTIVES = ("max_margin", "standoff")


# --------------------------------------------------------------------------------------------
# Inputs and results
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Footprint:
    """The structure's obstacle footprint on the floor.

    Attributes
    ----------
    geometry : shapely geometry or None
        The footprint as a shapely (Multi)Polygon in the xy-plane: the union of the structure's
        triangles below the base body height, projected to the floor. Clearance is verified
        exactly against it. ``None`` (or an empty geometry) means no obstacles.
    triangles : (m, 3, 2) float array, metres
        Convex pieces of the same footprint (projected triangles; any triangulation of
        ``geometry`` will do, pieces may overlap). The half-plane constraints are built from them.

    Use :meth:`from_triangles` when only triangles are at hand, :meth:`from_geometry` when only
    the polygon is, and :meth:`empty` for open floor.
    """

    geometry: object = None
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))

    def __post_init__(self):
        tris = np.asarray(self.triangles, dtype=float)
        if tris.size == 0:
            tris = np.zeros((0, 3, 2))
        if tris.ndim != 3 or tris.shape[1:] != (3, 2):
            raise MeshError(f"footprint triangles must have shape (m, 3, 2), got {tris.shape}")
        if not np.all(np.isfinite(tris)):
            raise MeshError("footprint triangles contain NaN or infinite coordinates")
        geometry = self.geometry
        if geometry is not None:
            import shapely

            if not isinstance(geometry, shapely.Geometry):
                raise MeshError(
                    f"footprint geometry must be a shapely geometry, got {type(geometry).__name__}"
                )
            if geometry.is_empty:
                geometry = None
        if geometry is None and len(tris):
            raise MeshError(
                "footprint has triangles but no geometry; build it with Footprint.from_triangles"
            )
        tris = tris.copy()
        tris.setflags(write=False)
        object.__setattr__(self, "geometry", geometry)
        object.__setattr__(self, "triangles", tris)
        object.__setattr__(self, "_lo", tris.min(axis=1) if len(tris) else np.zeros((0, 2)))
        object.__setattr__(self, "_hi", tris.max(axis=1) if len(tris) else np.zeros((0, 2)))

    @classmethod
    def empty(cls) -> Footprint:
        """Open floor: no obstacles."""
        return cls(None, np.zeros((0, 3, 2)))

    @classmethod
    def from_triangles(cls, triangles) -> Footprint:
        """Footprint of projected triangles ``(m, 3, 2)``; the geometry is their union."""
        import shapely

        tris = np.asarray(triangles, dtype=float)
        if tris.size == 0:
            return cls.empty()
        if tris.ndim != 3 or tris.shape[1:] != (3, 2):
            raise MeshError(f"footprint triangles must have shape (m, 3, 2), got {tris.shape}")
        if not np.all(np.isfinite(tris)):
            raise MeshError("footprint triangles contain NaN or infinite coordinates")
        polygons = shapely.polygons(tris)
        # Zero-area (edge-on) triangles still block the base: keep them as segments.
        areas = shapely.area(polygons)
        pieces = [
            p if a > 0 else shapely.LineString(t)
            for p, a, t in zip(polygons, areas, tris, strict=True)
        ]
        geometry = shapely.union_all(pieces)
        return cls(geometry, tris)

    @classmethod
    def from_geometry(cls, geometry) -> Footprint:
        """Footprint of a shapely (Multi)Polygon; the convex pieces are a constrained Delaunay
        triangulation of it."""
        import shapely

        if geometry is None or geometry.is_empty:
            return cls.empty()
        if not isinstance(geometry, shapely.Geometry):
            raise MeshError(
                f"footprint geometry must be a shapely geometry, got {type(geometry).__name__}"
            )
        polys = shapely.get_parts(
            shapely.constrained_delaunay_triangles(shapely.make_valid(geometry))
        )
        coords = [np.asarray(p.exterior.coords)[:3, :2] for p in polys if p.geom_type == "Polygon"]
        tris = np.array(coords, dtype=float).reshape(-1, 3, 2)
        return cls(geometry, tris)

    def clearance(self, position) -> float:
        """Exact 2-D distance (m) from ``position (2,)`` to the footprint (inf if none)."""
        if self.geometry is None:
            return math.inf
        import shapely

        return float(shapely.distance(self.geometry, shapely.Point(position)))


@dataclass(frozen=True)
class PlacementOptions:
    """Options of :func:`place_base` and :func:`place_bases`.

    Attributes
    ----------
    objective : {"max_margin", "standoff"}
        ``"max_margin"`` (default) maximises the smallest horizontal reach margin
        ``min_i r_i - |b - v_i,xy|``: the distance the base may end up off its planned spot and
        still reach every viewpoint. Base localisation error is the dominant error of a mobile
        manipulator, the criterion has no tuning parameter, and it certifies feasibility at the
        same time (optimum >= 0 iff a base exists). ``"standoff"`` first does the same to decide
        feasibility, then minimises ``|b - p|**2`` for the preferred point ``p`` = the viewpoints'
        centroid moved ``standoff`` metres away from the structure (the base "behind" the
        viewpoints, as in the reference report), keeping a margin >= ``min_margin``.
    standoff : float or None, metres
        Preferred distance of the base behind the viewpoints' centroid (``"standoff"`` only;
        None: half the arm reach).
    min_margin : float, metres
        Smallest acceptable horizontal reach margin; a base with less counts as infeasible.
    min_reach : float, metres
        Smallest horizontal distance from the shoulder axis to a viewpoint (``r_min``; 0 turns the
        check off). Non-convex: handled outside the convex programme by checking the answer and,
        if needed, re-solving with keep-out half-planes linearised around it.
    tolerance : float, metres
        Slack of every numerical recheck, and the step below which re-linearisation stops.
    max_iterations : int
        Re-linearisations (solves) per starting point.
    max_starts : int
        Starting points tried when the reach-only optimum is blocked by the structure.
    max_depth : int or None
        Splits deep into one cluster after which :func:`place_bases` places the remaining
        viewpoints of a failing cluster one by one (None: no limit; splitting terminates anyway).
    reuse_problems : bool
        Solve cached parametrised (DPP) problems instead of building each one anew.

    Only the footprint pieces a reaching base could touch are turned into constraints (those
    within ``r_i + radius`` of the viewpoint with the smallest reach ``r_i``), so no neighbourhood
    radius needs tuning.
    """

    objective: str = "max_margin"
    standoff: float | None = None
    min_margin: float = 0.0
    min_reach: float = 0.0
    tolerance: float = 1e-6
    max_iterations: int = 6
    max_starts: int = 3
    max_depth: int | None = 16
    reuse_problems: bool = True


@dataclass(frozen=True, eq=False)
class Placement:
    """A base placed for one group of viewpoints.

    Attributes
    ----------
    position : (2,) float array, metres
        Base position on the floor (for infeasible groups: the best reach-only spot).
    yaw : float, radians
        Heading facing the viewpoints: angle of the mean unit direction from the base to them.
    status : str
        One of :data:`OPTIMAL`, :data:`OPTIMAL_INACCURATE`, :data:`INFEASIBLE`, :data:`BLOCKED`,
        :data:`TOO_CLOSE`, :data:`FAILED`.
    min_reach_margin : float, metres
        ``min_i r_i - |position - v_i,xy|``, recomputed (negative: some viewpoint out of reach;
        ``-inf`` if one is out of reach vertically).
    clearance : float, metres
        Exact distance from ``position`` to the footprint (shapely; inf without obstacles).
    min_axis_distance : float, metres
        Smallest horizontal distance from the shoulder axis to a viewpoint.
    solve_time : float, seconds
        Total time Clarabel reported over all solves.
    solves : int
        Number of convex programmes solved.
    message : str
        Why the status is what it is.
    """

    position: np.ndarray
    yaw: float
    status: str
    min_reach_margin: float
    clearance: float
    min_axis_distance: float
    solve_time: float
    solves: int
    message: str = ""

    @property
    def feasible(self) -> bool:
        """True iff the placement passed every recheck."""
        return self.status in FEASIBLE_STATUSES


@dataclass(frozen=True, eq=False)
class BaseAssignment:
    """A feasible base and the viewpoints it serves.

    Attributes
    ----------
    position : (2,) float array, metres
    yaw : float, radians
    viewpoints : (k,) int array
        Indices into the ``viewpoints`` given to :func:`place_bases`.
    status : str
        :data:`OPTIMAL` or :data:`OPTIMAL_INACCURATE`.
    margin : float, metres
        Smallest horizontal reach margin over its viewpoints.
    clearance : float, metres
        Distance to the footprint.
    label : int
        Cluster label the viewpoints came from.
    depth : int
        Number of splits between the original cluster and this group.
    """

    position: np.ndarray
    yaw: float
    viewpoints: np.ndarray
    status: str
    margin: float
    clearance: float
    label: int
    depth: int


@dataclass(frozen=True)
class Unreachable:
    """A viewpoint no base can serve."""

    index: int
    label: int
    status: str
    reason: str


@dataclass(frozen=True, eq=False)
class PlacementResult:
    """Result of :func:`place_bases`.

    Attributes
    ----------
    bases : tuple of BaseAssignment
        Feasible bases; every reachable viewpoint belongs to exactly one.
    unreachable : tuple of Unreachable
        Viewpoints no base reaches, each with a reason.
    splits : int
        Number of clusters split because no base could serve them.
    """

    bases: tuple
    unreachable: tuple
    splits: int

    @property
    def labels(self) -> np.ndarray:
        """``(n,)`` base index of every viewpoint (-1 for unreachable ones)."""
        n = sum(len(b.viewpoints) for b in self.bases) + len(self.unreachable)
        out = np.full(n, -1, dtype=int)
        for i, base in enumerate(self.bases):
            out[base.viewpoints] = i
        return out


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def validate_placement_options(options: PlacementOptions) -> None:
    """Raise :class:`ConfigError` naming the first out-of-range field of ``options``."""
    if not isinstance(options, PlacementOptions):
        raise ConfigError(f"options must be PlacementOptions, got {type(options).__name__}")
    if options.objective not in OBJECTIVES:
        raise unknown_option("placement objective", options.objective, OBJECTIVES)
    for name in ("min_margin", "min_reach", "tolerance"):
        value = getattr(options, name)
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"placement {name} must be a finite number >= 0, got {value!r}")
    if options.tolerance <= 0:
        raise ConfigError(f"placement tolerance must be positive, got {options.tolerance}")
    if options.standoff is not None and (
        not isinstance(options.standoff, (int, float))
        or not math.isfinite(options.standoff)
        or options.standoff < 0
    ):
        raise ConfigError(
            f"standoff must be a finite number >= 0 or None, got {options.standoff!r}"
        )
    for name in ("max_iterations", "max_starts"):
        value = getattr(options, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"placement {name} must be a positive integer, got {value!r}")
    depth = options.max_depth
    if depth is not None and (isinstance(depth, bool) or not isinstance(depth, int) or depth < 0):
        raise ConfigError(f"max_depth must be a non-negative integer or None, got {depth!r}")


def _as_viewpoints(viewpoints) -> np.ndarray:
    try:
        pts = np.asarray(viewpoints, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError("viewpoints must be a numeric (k, 3) array") from None
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConfigError(f"viewpoints must have shape (k, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ConfigError("viewpoints contain NaN or infinite coordinates")
    return pts


def as_footprint(obstacles) -> Footprint:
    """The obstacles as a :class:`Footprint`.

    Accepts a :class:`Footprint`, None (open floor), a ``(geometry, triangles)`` pair, or any
    object with ``geometry`` and ``triangles`` attributes (e.g. ``optcover.workspace.Footprint``).
    Converting costs a copy of the triangles: convert once when placing many bases.
    """
    if obstacles is None:
        return Footprint.empty()
    if isinstance(obstacles, Footprint):
        return obstacles
    if isinstance(obstacles, tuple) and len(obstacles) == 2:
        return Footprint(*obstacles)
    if hasattr(obstacles, "geometry") and hasattr(obstacles, "triangles"):
        return Footprint(obstacles.geometry, obstacles.triangles)
    raise MeshError(
        "obstacles must be a Footprint, a (geometry, triangles) pair or None, "
        f"got {type(obstacles).__name__}"
    )


_as_footprint = as_footprint


# --------------------------------------------------------------------------------------------
# Geometry helpers (numpy)
# --------------------------------------------------------------------------------------------


def horizontal_reach(viewpoints, robot: RobotParams) -> np.ndarray:
    """Horizontal reach ``sqrt(R**2 - (v_z - h)**2)`` at each viewpoint's height.

    Parameters
    ----------
    viewpoints : (k, 3) float array, metres
    robot : RobotParams

    Returns
    -------
    (k,) float array, metres
        NaN where ``|v_z - h| > R``: no base reaches that viewpoint.
    """
    pts = _as_viewpoints(viewpoints)
    dz = pts[:, 2] - robot.arm_base_height
    sq = robot.arm_reach**2 - dz**2
    out = np.sqrt(np.maximum(sq, 0.0))
    out[np.abs(dz) > robot.arm_reach] = np.nan
    return out


def reach_margins(position, viewpoints, robot: RobotParams) -> np.ndarray:
    """Horizontal reach margin ``r_i - |b - v_i,xy|`` of each viewpoint from base ``position``.

    Returns ``(k,)`` metres; ``-inf`` for viewpoints out of reach vertically.
    """
    pts = _as_viewpoints(viewpoints)
    r = horizontal_reach(pts, robot)
    d = np.linalg.norm(pts[:, :2] - np.asarray(position, dtype=float)[None, :], axis=1)
    out = r - d
    out[np.isnan(r)] = -np.inf
    return out


def _closest_on_triangles(point: np.ndarray, tris: np.ndarray):
    """Closest points of 2-D triangles ``(m, 3, 2)`` to ``point (2,)``.

    Returns ``(closest (m, 2), distance (m,), inside (m,) bool)``.
    """
    m = len(tris)
    best_q = np.empty((m, 2))
    best_d2 = np.full(m, np.inf)
    for e0, e1 in ((0, 1), (1, 2), (2, 0)):
        p0, p1 = tris[:, e0], tris[:, e1]
        e = p1 - p0
        len2 = np.einsum("ij,ij->i", e, e)
        safe = np.where(len2 > 0, len2, 1.0)
        s = np.clip(np.einsum("ij,ij->i", point - p0, e) / safe, 0.0, 1.0)
        s = np.where(len2 > 0, s, 0.0)
        q = p0 + s[:, None] * e
        d2 = np.einsum("ij,ij->i", point - q, point - q)
        better = d2 < best_d2
        best_d2 = np.where(better, d2, best_d2)
        best_q[better] = q[better]
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]

    def cross(u, w):
        return u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]

    area2 = cross(b - a, c - a)
    c1 = cross(b - a, point - a)
    c2 = cross(c - b, point - b)
    c3 = cross(a - c, point - c)
    inside = (area2 != 0) & (
        ((c1 >= 0) & (c2 >= 0) & (c3 >= 0)) | ((c1 <= 0) & (c2 <= 0) & (c3 <= 0))
    )
    best_q[inside] = point
    best_d2[inside] = 0.0
    return best_q, np.sqrt(best_d2), inside


def _separating_halfplanes(point: np.ndarray, tris: np.ndarray, eps: float):
    """Supporting half-planes of each triangle facing ``point``.

    Returns ``(normals (m, 2), offsets (m,))`` with every triangle inside
    ``{x : n @ x <= offset}``: a base at ``b`` with ``n @ b >= offset + rho`` is at least ``rho``
    from the triangle. Outside a triangle, ``n`` points from its closest point to ``point``
    (the tightest such line); inside or on it, ``n`` is the outward normal of the nearest edge.
    """
    q, d, _ = _closest_on_triangles(point, tris)
    normals = np.zeros((len(tris), 2))
    far = d > eps
    normals[far] = (point - q[far]) / d[far, None]
    offsets = np.einsum("ij,ij->i", normals, q)
    near = np.flatnonzero(~far)
    if len(near):
        t = tris[near]
        area2 = (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (
            t[:, 1, 1] - t[:, 0, 1]
        ) * (t[:, 2, 0] - t[:, 0, 0])
        orient = np.where(area2 >= 0, 1.0, -1.0)
        best_val = np.full(len(near), -np.inf)
        best_n = np.zeros((len(near), 2))
        best_c = np.zeros(len(near))
        for e0, e1, e2 in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            e = t[:, e1] - t[:, e0]
            length = np.linalg.norm(e, axis=1)
            ok = length > 0
            n = np.zeros_like(e)
            n[ok] = np.stack([e[ok, 1], -e[ok, 0]], axis=1) / length[ok, None]
            n *= orient[:, None]
            # Degenerate triangle: orient the segment's normal away from the third vertex, or
            # towards the point if the vertex lies on the line (both sides support it then).
            side = np.einsum("ij,ij->i", n, t[:, e2] - t[:, e0])
            flip = side > 0
            n[flip] *= -1.0
            on_line = np.abs(side) <= 1e-12
            towards = np.einsum("ij,ij->i", n, point - t[:, e0]) < 0
            n[on_line & towards] *= -1.0
            cst = np.einsum("ij,ij->i", n, t[:, e0])
            val = np.where(ok, n @ point - cst, -np.inf)
            better = val > best_val
            best_val = np.where(better, val, best_val)
            best_n[better] = n[better]
            best_c = np.where(better, cst, best_c)
        normals[near] = best_n
        offsets[near] = best_c
    return normals, offsets


def _relevant_triangles(footprint: Footprint, center: np.ndarray, radius: float) -> np.ndarray:
    """Triangles of ``footprint`` closer than ``radius`` to ``center``."""
    tris = footprint.triangles
    if len(tris) == 0:
        return tris
    lo, hi = footprint._lo, footprint._hi
    box = np.all((lo <= center + radius) & (hi >= center - radius), axis=1)
    tris = tris[box]
    if len(tris) == 0:
        return tris
    _, d, _ = _closest_on_triangles(center, tris)
    return tris[d < radius]


def _unit(vector: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(vector))
    return vector / n if n > 1e-12 else None


def _away_from_structure(footprint: Footprint, point: np.ndarray) -> np.ndarray | None:
    """Unit direction from the structure towards ``point`` (outwards if ``point`` is inside)."""
    if footprint.geometry is None:
        return None
    import shapely
    from shapely.ops import nearest_points

    p = shapely.Point(point)
    if shapely.distance(footprint.geometry, p) > 0:
        q = nearest_points(footprint.geometry, p)[0]
        return _unit(point - np.array([q.x, q.y]))
    # the nearest edge of the polygonal parts (a GeometryCollection has no boundary)
    polygons = [g for g in shapely.get_parts(footprint.geometry) if g.geom_type == "Polygon"]
    edges = shapely.boundary(shapely.multipolygons(polygons)) if polygons else footprint.geometry
    q = nearest_points(edges, p)[0]
    return _unit(np.array([q.x, q.y]) - point)


def _facing_yaw(position: np.ndarray, xy: np.ndarray, footprint: Footprint) -> float:
    d = xy - position[None, :]
    lengths = np.linalg.norm(d, axis=1)
    keep = lengths > 1e-9
    direction = None
    if np.any(keep):
        direction = _unit((d[keep] / lengths[keep, None]).mean(axis=0))
        if direction is None:
            direction = _unit(d.mean(axis=0))
    if direction is None:
        away = _away_from_structure(footprint, position)
        direction = -away if away is not None else np.array([1.0, 0.0])
    return float(math.atan2(direction[1], direction[0]))


# --------------------------------------------------------------------------------------------
# Convex programmes
# --------------------------------------------------------------------------------------------


def _bucket(n: int) -> int:
    """Padded size of a parametrised problem (limits the number of cached shapes)."""
    if n <= 4:
        return n
    size = 4
    while size < n:
        size = size * 3 // 2 if (size & (size - 1)) == 0 else (size // 3) * 4
    return size


@dataclass
class _Programme:
    problem: object
    b: object
    t: object | None
    params: dict


def _build(objective: str, k: int, m: int, values: dict | None) -> _Programme:
    """Build the problem; with ``values`` None its data are Parameters (DPP), else constants."""
    import cvxpy as cp

    params: dict = {}

    def data(name, shape):
        if values is None:
            params[name] = cp.Parameter(shape, name=name)
            return params[name]
        return values[name]

    b = cp.Variable(2, name="b")
    xy = data("xy", (k, 2))
    reach = data("reach", (k,))
    t = None
    if objective == "max_margin":
        t = cp.Variable(name="t")
        constraints = [cp.SOC(reach - t, b[None, :] - xy, axis=1)]
        cost = cp.Maximize(t)
    else:
        margin = data("margin", ())
        target = data("target", (2,))
        constraints = [cp.SOC(reach - margin, b[None, :] - xy, axis=1)]
        cost = cp.Minimize(cp.sum_squares(b - target))
    if m:
        normals = data("normals", (m, 2))
        offsets = data("offsets", (m,))
        constraints.append(normals @ b >= offsets)
    return _Programme(cp.Problem(cost, constraints), b, t, params)


@functools.lru_cache(maxsize=96)
def _parametrised(objective: str, k: int, m: int) -> _Programme:
    return _build(objective, k, m, None)


@dataclass
class _Solve:
    status: str  # OPTIMAL, OPTIMAL_INACCURATE, INFEASIBLE, FAILED
    b: np.ndarray | None
    t: float | None
    time: float
    message: str = ""


def _solve(objective, xy, reach, normals, offsets, options, margin=0.0, target=None) -> _Solve:
    """Solve one programme in local coordinates and map cvxpy's status to our vocabulary."""
    import cvxpy as cp

    k, m = len(xy), len(normals)
    values = {"xy": xy, "reach": reach}
    if objective == "standoff":
        values["margin"] = float(margin)
        values["target"] = np.asarray(target, dtype=float)
    if options.reuse_problems:
        kb, mb = _bucket(k), _bucket(m)
        # Padding: repeated viewpoints and vacuous half-planes (0 @ b >= -1) change nothing.
        pad = np.r_[np.arange(k), np.zeros(kb - k, dtype=int)]
        values["xy"], values["reach"] = xy[pad], reach[pad]
        if mb:
            values["normals"] = np.vstack([normals, np.zeros((mb - m, 2))])
            values["offsets"] = np.r_[offsets, -np.ones(mb - m)]
        prog = _parametrised(objective, kb, mb)
        for name, param in prog.params.items():
            param.value = values[name]
    else:
        if m:
            values["normals"], values["offsets"] = normals, offsets
        prog = _build(objective, k, m, values)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prog.problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as exc:  # Clarabel InsufficientProgress etc. (cvxpy #2506)
        return _Solve(FAILED, None, None, 0.0, f"solver error: {exc}")
    stats = prog.problem.solver_stats
    seconds = float(stats.solve_time or 0.0) if stats is not None else 0.0
    status = prog.problem.status
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return _Solve(INFEASIBLE, None, None, seconds, f"solver status {status}")
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or prog.b.value is None:
        return _Solve(FAILED, None, None, seconds, f"solver status {status}")
    t = float(prog.t.value) if prog.t is not None else None
    ours = OPTIMAL if status == cp.OPTIMAL else OPTIMAL_INACCURATE
    return _Solve(ours, np.array(prog.b.value, dtype=float), t, seconds)


# --------------------------------------------------------------------------------------------
# place_base
# --------------------------------------------------------------------------------------------


@dataclass
class _Context:
    xy: np.ndarray  # local coordinates (k, 2)
    reach: np.ndarray  # (k,)
    origin: np.ndarray  # (2,)
    tris: np.ndarray  # relevant triangles, local coordinates
    footprint: Footprint
    robot: RobotParams
    options: PlacementOptions
    time: float = 0.0
    solves: int = 0
    worst: str = OPTIMAL

    def run(self, objective, normals, offsets, **kw) -> _Solve:
        out = _solve(objective, self.xy, self.reach, normals, offsets, self.options, **kw)
        self.time += out.time
        self.solves += 1
        return out

    def constraints_at(self, point: np.ndarray, keepout: bool):
        """Half-planes linearised at ``point`` (local): obstacles, then min-reach keep-outs."""
        radius = self.robot.radius
        eps = 1e-9 * max(1.0, float(np.abs(point).max()))
        normals, offsets = _separating_halfplanes(point, self.tris, eps)
        # Half the tolerance as a safety margin: solver slack cannot leave clearance < radius.
        offsets = offsets + radius + 0.5 * self.options.tolerance
        if keepout:
            rho = self.options.min_reach
            d = point[None, :] - self.xy
            lengths = np.linalg.norm(d, axis=1)
            n = np.zeros_like(d)
            ok = lengths > eps
            n[ok] = d[ok] / lengths[ok, None]
            if np.any(~ok):
                away = _away_from_structure(self.footprint, point + self.origin)
                if away is None:
                    away = _unit(point - self.xy.mean(axis=0))
                n[~ok] = away if away is not None else np.array([1.0, 0.0])
            normals = np.vstack([normals, n])
            offsets = np.r_[offsets, np.einsum("ij,ij->i", n, self.xy) + rho]
        return normals, offsets

    def check(self, b: np.ndarray) -> tuple[float, float, float]:
        """Recomputed (margin, clearance, axis distance) of local position ``b``."""
        d = np.linalg.norm(self.xy - b[None, :], axis=1)
        margin = float(np.min(self.reach - d))
        clearance = self.footprint.clearance(b + self.origin)
        return margin, clearance, float(d.min())

    def violation(self, b: np.ndarray) -> str:
        """Empty string if ``b`` passes every check, else what fails."""
        tol = self.options.tolerance
        margin, clearance, axis = self.check(b)
        if margin < self.options.min_margin - tol:
            return f"reach margin {margin:.6g} m < {self.options.min_margin:g} m"
        if clearance < self.robot.radius - tol:
            return f"clearance {clearance:.6g} m < robot radius {self.robot.radius:g} m"
        if self.options.min_reach > 0 and axis < self.options.min_reach - tol:
            return f"viewpoint {axis:.6g} m from the shoulder axis < min_reach {self.options.min_reach:g} m"
        return ""

    def scp(self, objective: str, start: np.ndarray, keepout: bool, **kw):
        """Re-linearise around each solution; return the best verified (b, value) or None."""
        best, best_value, point = None, -math.inf, start
        for _ in range(self.options.max_iterations):
            normals, offsets = self.constraints_at(point, keepout)
            out = self.run(objective, normals, offsets, **kw)
            if out.b is None:
                logger.debug("linearised programme: %s", out.message)
                break
            if self.violation(out.b):
                # A half-plane answer that fails the exact check (solver slack, or a piece
                # missing from the triangles): re-linearise from it, but do not keep it.
                point = out.b
                continue
            if out.status == OPTIMAL_INACCURATE:
                self.worst = OPTIMAL_INACCURATE
            value = (
                self.check(out.b)[0]
                if objective == "max_margin"
                else -float(np.sum((out.b - kw["target"]) ** 2))
            )
            step = float(np.linalg.norm(out.b - point))
            if value >= best_value:
                best, best_value = out.b, value
            point = out.b
            if step <= self.options.tolerance:
                break
        return None if best is None else (best, best_value)


def _local_grown_footprint(ctx: _Context, grow: float):
    """The footprint near the reach region (world coordinates), grown by ``grow``.

    Clipped first to the box every reaching base lies in, widened by ``2 * grow`` (growing a
    large footprint whole would cost more than the solves).
    """
    import shapely

    if ctx.footprint.geometry is None:
        return shapely.Polygon()
    pts = ctx.xy + ctx.origin
    lo = (pts - ctx.reach[:, None]).max(axis=0) - 2 * grow - 1e-3
    hi = (pts + ctx.reach[:, None]).min(axis=0) + 2 * grow + 1e-3
    try:
        near = shapely.clip_by_rect(ctx.footprint.geometry, lo[0], lo[1], hi[0], hi[1])
    except shapely.errors.GEOSException:  # GEOS's fast clip trips on near-degenerate rings
        near = shapely.intersection(ctx.footprint.geometry, shapely.box(lo[0], lo[1], hi[0], hi[1]))
    return near.buffer(grow, quad_segs=16)


def _starting_points(ctx: _Context, b0: np.ndarray) -> list[np.ndarray]:
    """Linearisation points (local coordinates) for a blocked reach-only optimum ``b0``.

    First ``b0`` pushed out of the grown footprint, then the poles of inaccessibility of the
    components of the polygonal free region (reach discs minus the grown footprint and the
    min-reach discs), largest first. A ring-shaped component has local optima on both sides of
    the obstacle, so the pole is tried even in the component of the pushed-out point.
    """
    import shapely
    from shapely.ops import nearest_points, polylabel

    pts = shapely.points(ctx.xy + ctx.origin)
    grown = _local_grown_footprint(ctx, ctx.robot.radius * 1.01 + ctx.options.tolerance)
    p0 = shapely.Point(b0 + ctx.origin)
    pushed = b0 + ctx.origin
    if grown.contains(p0):
        q = nearest_points(grown.boundary, p0)[0]
        pushed = np.array([q.x, q.y])
    parts = []
    if np.all(ctx.reach > 0):
        region = shapely.intersection_all(shapely.buffer(pts, ctx.reach, quad_segs=16))
        region = region.difference(grown)
        if ctx.options.min_reach > 0:
            region = region.difference(
                shapely.union_all(shapely.buffer(pts, ctx.options.min_reach))
            )
        parts = [p for p in shapely.get_parts(region) if p.geom_type == "Polygon" and p.area > 0]
        parts.sort(key=lambda p: -p.area)
    starts = [pushed - ctx.origin]
    for part in parts:
        pole = polylabel(part, tolerance=max(math.sqrt(part.area) * 1e-3, 1e-9))
        starts.append(np.array([pole.x, pole.y]) - ctx.origin)
    return starts


def place_base(
    viewpoints,
    robot: RobotParams,
    obstacles: Footprint | None = None,
    initial=None,
    options: PlacementOptions = PlacementOptions(),
) -> Placement:
    """Place one base that reaches every viewpoint and keeps clear of the structure.

    Parameters
    ----------
    viewpoints : (k, 3) float array, metres
        Camera positions the arm must reach from this base, ``k >= 1``.
    robot : RobotParams
        Uses ``radius``, ``arm_reach`` and ``arm_base_height``.
    obstacles : Footprint, workspace footprint, (geometry, triangles) pair, or None
        The structure's floor footprint (None: open floor); see :func:`as_footprint`.
    initial : (2,) float array or None, metres
        A first linearisation point (e.g. a free roadmap node); tried before the automatic ones.
    options : PlacementOptions

    Returns
    -------
    Placement
        ``status`` is feasible (:data:`OPTIMAL` / :data:`OPTIMAL_INACCURATE`) only if the
        recomputed reach margin, clearance and axis distance all pass within
        ``options.tolerance``.

    Raises
    ------
    ConfigError
        Malformed viewpoints, robot or options.
    MeshError
        Malformed obstacles.

    Notes
    -----
    1. The reach-only programme (no obstacles) gives the global maximum margin ``t0`` and its
       spot ``b0``; ``t0 < min_margin`` proves :data:`INFEASIBLE`.
    2. If ``b0`` is clear (and far enough from the shoulder axis), it is the global optimum.
    3. Otherwise the half-plane programme is solved from up to ``max_starts`` starting points
       (``initial``; ``b0`` pushed out of the grown footprint; poles of inaccessibility of the
       polygonal free region) and re-linearised up to ``max_iterations`` times each; the best
       verified answer wins. None verified: :data:`BLOCKED` (or :data:`TOO_CLOSE`).
    """
    validate_placement_options(options)
    validate_robot(robot)
    pts = _as_viewpoints(viewpoints)
    if len(pts) == 0:
        raise ConfigError("place_base needs at least one viewpoint")
    footprint = _as_footprint(obstacles)
    if initial is not None:
        initial = np.asarray(initial, dtype=float)
        if initial.shape != (2,) or not np.all(np.isfinite(initial)):
            raise ConfigError(f"initial must be a finite (2,) position, got {initial!r}")

    reach = horizontal_reach(pts, robot)
    xy_world = pts[:, :2]
    centroid = xy_world.mean(axis=0)
    too_far = np.flatnonzero(np.isnan(reach))
    if len(too_far):
        i = int(too_far[0])
        z = pts[i, 2]
        return Placement(
            position=centroid.copy(),
            yaw=0.0,
            status=INFEASIBLE,
            min_reach_margin=-math.inf,
            clearance=footprint.clearance(centroid),
            min_axis_distance=0.0,
            solve_time=0.0,
            solves=0,
            message=(
                f"{len(too_far)} viewpoint(s) out of reach vertically, e.g. #{i} at height "
                f"{z:.3f} m: |z - {robot.arm_base_height:g}| > arm reach {robot.arm_reach:g} m"
            ),
        )

    origin = centroid
    xy = xy_world - origin
    smallest = int(np.argmin(reach))
    tris = _relevant_triangles(
        footprint, xy_world[smallest], reach[smallest] + robot.radius + options.tolerance
    )
    ctx = _Context(xy, reach, origin, tris - origin, footprint, robot, options)

    def result(b_local, status, message=""):
        margin, clearance, axis = ctx.check(b_local)
        position = b_local + origin
        return Placement(
            position=position,
            yaw=_facing_yaw(position, xy_world, footprint),
            status=status,
            min_reach_margin=margin,
            clearance=clearance,
            min_axis_distance=axis,
            solve_time=ctx.time,
            solves=ctx.solves,
            message=message,
        )

    # 1. Reach only: a convex certificate of (in)feasibility.
    first = ctx.run("max_margin", np.zeros((0, 2)), np.zeros(0))
    if first.b is None:
        if first.status == INFEASIBLE:  # cannot happen for this always-feasible programme
            first.status = FAILED
        return result(np.zeros(2), FAILED, f"reach-only programme failed: {first.message}")
    if first.status == OPTIMAL_INACCURATE:
        ctx.worst = OPTIMAL_INACCURATE
    b0 = first.b
    margin0 = ctx.check(b0)[0]
    if margin0 < first.t - options.tolerance:  # t <= r_i - |b - v_i| must hold at the answer
        return result(
            b0,
            FAILED,
            f"reach-only answer violates its constraints by {first.t - margin0:.3g} m "
            f"(solver status {first.status})",
        )
    if margin0 < options.min_margin - options.tolerance:
        return result(
            b0,
            INFEASIBLE,
            f"no base reaches all {len(pts)} viewpoints: the best misses by "
            f"{options.min_margin - margin0:.4g} m",
        )

    # 2. and 3. Obstacles and minimum reach.
    keepout = options.min_reach > 0
    best = None
    if not ctx.violation(b0):
        best = b0
    else:
        starts = []
        if initial is not None:
            starts.append(initial - origin)
        starts.extend(_starting_points(ctx, b0))
        found = []
        tried = []
        for start in starts:
            if len(tried) >= options.max_starts:
                break
            if any(np.linalg.norm(start - s) <= options.tolerance for s in tried):
                continue
            tried.append(start)
            out = ctx.scp("max_margin", start, keepout)
            if out is not None:
                found.append(out)
        if found:
            best = max(found, key=lambda bv: bv[1])[0]
    if best is None:
        clear0 = ctx.check(b0)[1] >= robot.radius - options.tolerance
        if keepout and clear0:
            return result(
                b0,
                TOO_CLOSE,
                f"no spot found that reaches all {len(pts)} viewpoints with each >= min_reach "
                f"{options.min_reach:g} m from the shoulder axis",
            )
        return result(
            b0,
            BLOCKED,
            f"every spot found that reaches all {len(pts)} viewpoints is closer than the "
            f"robot radius {robot.radius:g} m to the structure",
        )

    if options.objective == "standoff":
        standoff = 0.5 * robot.arm_reach if options.standoff is None else options.standoff
        away = _away_from_structure(footprint, origin)
        target = np.zeros(2) if away is None else standoff * away
        out = ctx.scp("standoff", best, keepout, margin=options.min_margin, target=target)
        if out is not None:
            best = out[0]
    message = ctx.violation(best)
    if message:  # cannot happen: every kept answer was verified
        return result(best, FAILED, f"recheck failed: {message}")
    return result(best, ctx.worst)


# --------------------------------------------------------------------------------------------
# place_bases
# --------------------------------------------------------------------------------------------


def split_in_two(points) -> np.ndarray:
    """Split points into two non-empty groups, deterministically.

    Farthest-pair seeding (the point farthest from the centroid, then the point farthest from
    it) followed by 2-means (Lloyd) iterations. Points that all coincide are split into halves
    of their input order.

    Parameters
    ----------
    points : (n, d) float array, n >= 2

    Returns
    -------
    (n,) bool array
        True for the second group; both groups are non-empty.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or len(pts) < 2:
        raise ConfigError(f"split_in_two needs an (n, d) array with n >= 2, got {pts.shape}")
    n = len(pts)
    a = int(np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
    far = np.linalg.norm(pts - pts[a], axis=1)
    b = int(np.argmax(far))
    scale = float(np.abs(pts).max()) + 1.0
    if far[b] <= 1e-12 * scale:
        mask = np.zeros(n, dtype=bool)
        mask[n // 2 :] = True
        return mask
    centres = pts[[a, b]]
    mask = np.linalg.norm(pts - centres[1], axis=1) < np.linalg.norm(pts - centres[0], axis=1)
    for _ in range(50):
        centres = np.stack([pts[~mask].mean(axis=0), pts[mask].mean(axis=0)])
        new = np.linalg.norm(pts - centres[1], axis=1) < np.linalg.norm(pts - centres[0], axis=1)
        if np.array_equal(new, mask) or new.all() or not new.any():
            break
        mask = new
    return mask


def place_bases(
    viewpoints,
    labels,
    robot: RobotParams,
    obstacles: Footprint | None = None,
    options: PlacementOptions = PlacementOptions(),
) -> PlacementResult:
    """Place one base per cluster, splitting clusters no single base can serve.

    Parameters
    ----------
    viewpoints : (n, 3) float array, metres
    labels : (n,) int array
        Cluster label of each viewpoint (e.g. from complete-linkage clustering).
    robot : RobotParams
    obstacles : Footprint, workspace footprint, (geometry, triangles) pair, or None
        See :func:`as_footprint`; converted once for all clusters.
    options : PlacementOptions

    Returns
    -------
    PlacementResult
        Every base in ``bases`` passed :func:`place_base`'s rechecks; every viewpoint is in
        exactly one base or in ``unreachable``.

    Notes
    -----
    Clusters are processed in ascending label order. A cluster whose placement is not feasible
    is split in two (:func:`split_in_two` on the viewpoints' xy positions) and both halves are
    placed again, depth first; past ``options.max_depth`` splits its viewpoints are placed one
    by one. A single viewpoint that cannot be placed is reported unreachable, so the recursion
    ends after at most ``n - 1`` splits per cluster. Viewpoints out of reach vertically are
    reported before any solve.
    """
    validate_placement_options(options)
    validate_robot(robot)
    pts = _as_viewpoints(viewpoints)
    labs = np.asarray(labels)
    if labs.shape != (len(pts),):
        raise ConfigError(f"labels must have shape ({len(pts)},), got {labs.shape}")
    if len(labs) and not np.issubdtype(labs.dtype, np.integer):
        raise ConfigError(f"labels must be integers, got dtype {labs.dtype}")
    footprint = _as_footprint(obstacles)
    reach = horizontal_reach(pts, robot)

    bases: list[BaseAssignment] = []
    unreachable: list[Unreachable] = []
    splits = 0
    stack = []
    for lab in np.unique(labs)[::-1]:
        idx = np.flatnonzero(labs == lab)
        stack.append((idx, int(lab), 0))
    while stack:
        idx, lab, depth = stack.pop()
        vertical = np.isnan(reach[idx])
        for i in idx[vertical]:
            unreachable.append(
                Unreachable(
                    int(i),
                    lab,
                    INFEASIBLE,
                    f"viewpoint at height {pts[i, 2]:.3f} m: |z - {robot.arm_base_height:g}| "
                    f"> arm reach {robot.arm_reach:g} m",
                )
            )
        idx = idx[~vertical]
        if len(idx) == 0:
            continue
        placement = place_base(pts[idx], robot, footprint, options=options)
        if placement.feasible:
            bases.append(
                BaseAssignment(
                    position=placement.position,
                    yaw=placement.yaw,
                    viewpoints=idx,
                    status=placement.status,
                    margin=placement.min_reach_margin,
                    clearance=placement.clearance,
                    label=lab,
                    depth=depth,
                )
            )
            continue
        if len(idx) == 1:
            unreachable.append(Unreachable(int(idx[0]), lab, placement.status, placement.message))
            continue
        splits += 1
        logger.debug(
            "cluster %d (%d viewpoints, depth %d): %s; splitting",
            lab,
            len(idx),
            depth,
            placement.status,
        )
        if options.max_depth is not None and depth >= options.max_depth:
            children = [idx[j : j + 1] for j in range(len(idx))]
        else:
            xy = pts[idx, :2]
            if np.ptp(xy, axis=0).max() <= 1e-12 * (np.abs(xy).max() + 1.0):
                mask = split_in_two(pts[idx][:, 2:])  # same spot, different heights
            else:
                mask = split_in_two(xy)
            children = [idx[~mask], idx[mask]]
        for child in reversed(children):
            stack.append((child, lab, depth + 1))
    unreachable.sort(key=lambda u: u.index)
    logger.info(
        "placed %d bases for %d clusters (%d splits, %d unreachable viewpoints)",
        len(bases),
        len(np.unique(labs)),
        splits,
        len(unreachable),
    )
    return PlacementResult(tuple(bases), tuple(unreachable), splits)
