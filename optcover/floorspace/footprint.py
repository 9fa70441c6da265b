"""The structure's obstacle footprint on the floor, and the 2-D geometry a base placement needs
against it.

A :class:`Footprint` holds the footprint as a shapely geometry (clearance is measured exactly
against it) and as convex pieces, projected triangles ``(m, 3, 2)`` in metres (the placement's
half-plane constraints are built from them); :func:`as_footprint` accepts the forms callers have.
The helpers work on those triangles: closest points to a point, the separating half-planes that keep
a base disc off each piece, the pieces near a point, and the direction away from the structure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import MeshError

__all__ = ["Footprint", "as_footprint", "footprint", "separating_halfplanes"]


@dataclass(frozen=True, eq=False)
class Footprint:
    """The structure's obstacle footprint on the floor: the one definition every stage uses.

    Attributes
    ----------
    geometry : shapely geometry or None
        The footprint as a shapely (Multi)Polygon in the xy-plane (vertical walls as hairline
        polygons): the union of the structure's triangles below the base body height, projected
        to the floor. Clearance is measured exactly against it. ``None`` (or an empty geometry)
        means open floor.
    triangles : (m, 3, 2) float array, metres
        Convex pieces of the same footprint (projected triangles, degenerate ones for walls seen
        edge-on; any triangulation of ``geometry`` will do, pieces may overlap). The placement's
        half-plane constraints are built from them.
    height : float, metres
        The body height the structure was cut at (:func:`footprint`); NaN when the footprint was
        built from triangles or a geometry.

    Build it with :func:`footprint` from a mesh, :meth:`from_triangles` when only triangles are at
    hand, :meth:`from_geometry` when only the polygon is, and :meth:`open_floor` for no obstacles.
    """

    geometry: object = None
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))
    height: float = math.nan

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
        object.__setattr__(self, "height", float(self.height))
        object.__setattr__(self, "_lo", tris.min(axis=1) if len(tris) else np.zeros((0, 2)))
        object.__setattr__(self, "_hi", tris.max(axis=1) if len(tris) else np.zeros((0, 2)))

    @property
    def is_empty(self) -> bool:
        """Open floor: nothing to keep clear of."""
        return self.geometry is None

    @classmethod
    def open_floor(cls) -> Footprint:
        """No obstacles."""
        return cls(None, np.zeros((0, 3, 2)))

    @classmethod
    def from_triangles(cls, triangles) -> Footprint:
        """Footprint of projected triangles ``(m, 3, 2)``; the geometry is their union."""
        import shapely

        tris = np.asarray(triangles, dtype=float)
        if tris.size == 0:
            return cls.open_floor()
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
            return cls.open_floor()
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

    def clearance(self, xy):
        """Exact distance from floor points to the footprint.

        Parameters
        ----------
        xy : (..., 2) float, metres
            One point (2,) or many (n, 2).

        Returns
        -------
        float for one point, else (...,) float array; metres (0 inside the footprint, inf on
        open floor)
        """
        import shapely

        xy = np.asarray(xy, dtype=float)
        flat = xy.reshape(-1, 2)
        if self.geometry is None:
            d = np.full(len(flat), np.inf)
        else:
            d = shapely.distance(self.geometry, shapely.points(flat))
        return float(d[0]) if xy.ndim == 1 else d.reshape(xy.shape[:-1])

    def segment_clearance(self, starts, ends) -> np.ndarray:
        """Distance (m) from floor segments ``starts[i] -> ends[i]`` (each (n, 2)) to the
        footprint, (n,) (inf on open floor)."""
        import shapely

        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        ends = np.asarray(ends, dtype=float).reshape(-1, 2)
        if self.geometry is None:
            return np.full(len(starts), np.inf)
        lines = shapely.linestrings(np.stack([starts, ends], axis=1))
        return shapely.distance(self.geometry, lines)


#: Projected triangles above which (and above 4 per corner of the outline) :func:`footprint`
#: keeps a triangulation of the outline as its convex pieces instead.
TRIANGULATE_ABOVE = 20_000

#: Half-width given to walls seen edge-on (segments) and to faces that touch the cut plane at a point,
#: as a fraction of the structure's extent.
WALL_WIDTH = 1e-7


def footprint(mesh, height: float) -> Footprint:
    """The part of ``mesh`` below ``height`` projected to the floor.

    Every face with a vertex at ``z <= height`` is clipped to that half-space and projected; a face
    that only touches the plane (a wall standing on the floor when ``height`` is 0, say) leaves a
    segment or a point. Faces lying in the plane count in full.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    height : float, metres

    Returns
    -------
    Footprint
    """
    import shapely

    tri = np.asarray(mesh.triangles, dtype=float)
    z = tri[:, :, 2] if len(tri) else np.zeros((0, 3))
    below = z <= height
    low = below.any(axis=1)
    if not low.any():
        return Footprint(None, np.zeros((0, 3, 2)), float(height))
    tris = _clip_below(tri[low], z[low], below[low], float(height))
    # flush specks (a cut at a height of 1e-200, say): GEOS divides by their underflowing squares
    extent = max(float(np.abs(tri).max()), 1e-6)
    tris[np.abs(tris) < 1e-12 * extent] = 0.0
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    scale = max(float(np.ptp(tris.reshape(-1, 2), axis=0).max()), 1e-9)
    flat = area > 1e-10 * scale**2
    geometry = shapely.union_all(shapely.polygons(tris[flat]), grid_size=None)
    if (~flat).any():
        # vertical walls project to segments: keep each as its longest edge (a point if none)
        walls = tris[~flat]
        ends = np.stack([walls, np.roll(walls, -1, axis=1)], axis=2)  # (w, 3, 2, 2)
        lengths = np.linalg.norm(ends[:, :, 1] - ends[:, :, 0], axis=2)
        longest = ends[np.arange(len(walls)), lengths.argmax(axis=1)]
        line = lengths.max(axis=1) > 1e-12 * scale
        thin = np.concatenate(
            [shapely.linestrings(longest[line]), shapely.points(longest[~line, 0])]
        )
        thin = thin[~shapely.covers(geometry, thin)]
        if len(thin):
            # a hair's width makes them polygons: the footprint stays a (Multi)Polygon, whose
            # boundary placement needs (a mixed GeometryCollection has none); clearances shrink
            # by the width
            extent = max(float(np.ptp(tri.reshape(-1, 3), axis=0).max()), 1e-6)
            wide = shapely.buffer(thin, WALL_WIDTH * extent, quad_segs=2)
            geometry = _fill_slits(shapely.union_all([geometry, *wide]), extent)
    shapely.prepare(geometry)
    if len(tris) > TRIANGULATE_ABOVE and len(tris) > 4 * shapely.get_num_coordinates(geometry):
        # a fine mesh projects to far more triangles than its footprint's outline has corners:
        # the placement's half-planes come from a triangulation of the outline instead (the
        # same footprint; the 4 M-face bunny: 1.5 M triangles for 5,620 corners)
        return Footprint(geometry, Footprint.from_geometry(geometry).triangles, float(height))
    return Footprint(geometry, tris, float(height))


def _fill_slits(geometry, scale: float):
    """``geometry`` without the hairline holes that unions of buffered walls leave."""
    import shapely

    def fill(poly):
        keep = [r for r in poly.interiors if shapely.Polygon(r).area > 1e-5 * scale**2]
        return shapely.Polygon(poly.exterior, keep)

    parts = [fill(p) for p in shapely.get_parts(geometry) if isinstance(p, shapely.Polygon)]
    return shapely.union_all(parts)


def _clip_below(tri, z, below, height: float) -> np.ndarray:
    """Faces clipped to ``z <= height``, projected to the floor and fanned into triangles.

    ``tri`` (f, 3, 3) with at least one vertex below. A clipped triangle has 1 to 4 corners (1 or 2
    when it only touches the plane: repeated corners make a degenerate triangle); returns (k, 2)
    triangles (k, 3, 2).
    """
    coords, mask = [], []
    for a in range(3):  # Sutherland-Hodgman against one plane: corners in order around the face
        b = (a + 1) % 3
        coords.append(tri[:, a, :2])
        mask.append(below[:, a])
        cross = below[:, a] != below[:, b]
        dz = z[:, b] - z[:, a]
        s = np.divide(height - z[:, a], dz, out=np.zeros_like(dz), where=cross)
        coords.append(tri[:, a, :2] + s[:, None] * (tri[:, b, :2] - tri[:, a, :2]))
        mask.append(cross)
    coords = np.stack(coords, axis=1)  # (f, 6, 2)
    mask = np.stack(mask, axis=1)
    m = mask.sum(axis=1)  # 1..4 corners
    order = np.argsort(~mask, axis=1, kind="stable")  # kept corners first, in order
    poly = np.take_along_axis(coords, order[:, :, None], axis=1)[:, :4]
    last = poly[np.arange(len(poly)), m - 1]
    pad = np.arange(4)[None, :] >= m[:, None]
    poly[pad] = np.repeat(last, (pad).sum(axis=1), axis=0)  # repeat the last corner
    first = poly[:, [0, 1, 2]]
    second = poly[m == 4][:, [0, 2, 3]]
    return np.concatenate([first, second], axis=0)


def as_footprint(obstacles) -> Footprint:
    """The obstacles as a :class:`Footprint`.

    Accepts a :class:`Footprint`, None (open floor) or a ``(geometry, triangles)`` pair.
    """
    if obstacles is None:
        return Footprint.open_floor()
    if isinstance(obstacles, Footprint):
        return obstacles
    if isinstance(obstacles, tuple) and len(obstacles) == 2:
        return Footprint(*obstacles)
    raise MeshError(
        "obstacles must be a Footprint, a (geometry, triangles) pair or None, "
        f"got {type(obstacles).__name__}"
    )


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


def separating_halfplanes(point: np.ndarray, tris: np.ndarray, eps: float):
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


def relevant_triangles(footprint: Footprint, center: np.ndarray, radius: float) -> np.ndarray:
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


def unit_vector(vector: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(vector))
    return vector / n if n > 1e-12 else None


def away_from_structure(footprint: Footprint, point: np.ndarray) -> np.ndarray | None:
    """Unit direction from the structure towards ``point`` (outwards if ``point`` is inside)."""
    if footprint.geometry is None:
        return None
    import shapely
    from shapely.ops import nearest_points

    p = shapely.Point(point)
    if shapely.distance(footprint.geometry, p) > 0:
        q = nearest_points(footprint.geometry, p)[0]
        return unit_vector(point - np.array([q.x, q.y]))
    # the nearest edge of the polygonal parts (a GeometryCollection has no boundary)
    polygons = [g for g in shapely.get_parts(footprint.geometry) if g.geom_type == "Polygon"]
    edges = shapely.boundary(shapely.multipolygons(polygons)) if polygons else footprint.geometry
    q = nearest_points(edges, p)[0]
    return unit_vector(np.array([q.x, q.y]) - point)
