"""The structure: a validated mesh above the floor and its inspection points.

Inspection points are face centroids with unit face normals, optionally after subdividing the mesh
until no edge is longer than ``max_edge``. Each point remembers the face of the loaded mesh it lies on
and the area it stands for, so coverage can be reported by area.

On a large mesh, points per face would make every later stage grow with the face count (a scan of
a million faces: a million points, a visibility matrix of billions of pairs) where the camera's
footprint is thousands of times larger than a face. With ``point_spacing`` (or automatically when
the mesh has more than ``max_points`` faces) there is one point per surface patch instead
(:func:`optcover.patches.surface_patches`: cells of ``point_spacing`` crossed with 26 normal bins):
the centroid of the patch face nearest the patch's centroid, with that face's normal, standing for
the patch's whole area.

:func:`load_surface` reads and validates the mesh (:mod:`optcover.mesh_file`), drops its scanned
ground and clips it at the opaque floor (:mod:`optcover.floor`): every later stage sees only the
structure above the floor. :func:`inside_closed_bodies` is the one test of "inside the structure".
"""

from __future__ import annotations

import logging
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .floor import clip_below_floor, drop_ground, with_cap
from .mesh_file import file_sha256, load_mesh, validate_mesh

log = logging.getLogger(__name__)

#: Most inspection points that subdividing to ``max_edge`` may make.
MAX_POINTS = 2_000_000


@dataclass(frozen=True)
class Surface:
    """A validated structure mesh and its inspection points.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The structure in metres (after scaling and dropping degenerate faces and its ground), clipped
        at the floor; rays are cast against it. Where a closed part crossed the floor, its section
        (:func:`optcover.floor.floor_cap`) follows the structure's faces: an obstacle without
        inspection points.
    points : (n, 3) float, metres
        Inspection points (face centroids; with ``point_spacing``, of one face per patch).
    normals : (n, 3) float
        Unit outward normals of the points' faces.
    areas : (n,) float, m^2
        Area each point stands for.
    face_index : (n,) int
        Index of the face of ``mesh`` each point lies on.
    source_face : (n,) int
        The same face as numbered in the file as trimesh loads it (``trimesh.load(path,
        force="mesh", process=True)``), before degenerate faces were dropped.
    path : str or None
        File the mesh came from.
    sha256 : str or None
        SHA-256 of the file's bytes.
    scale : float
        Factor applied to the file's vertices.
    closed_bodies : tuple of trimesh.Trimesh
        The watertight connected components (before clipping at the floor); a camera inside one of
        them sees nothing.
    n_source_faces : int
        Faces in the file as trimesh loads it.
    ground : dict
        The floor faces dropped: ``dropped`` (whether ground handling was on), ``faces`` (count),
        ``area_m2``.
    below_floor : dict
        What reached below the floor: ``faces`` (faces cut or removed), ``area_m2`` (area removed),
        ``cap_faces`` (floor-cap triangles appended to ``mesh``).
    point_spacing : float or None, metres
        The patch side of one inspection point per patch (None: one per face).
    """

    mesh: object
    points: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    face_index: np.ndarray
    source_face: np.ndarray
    path: str | None
    sha256: str | None
    scale: float
    closed_bodies: tuple
    n_source_faces: int = 0
    ground: dict = field(default_factory=lambda: {"dropped": False, "faces": 0, "area_m2": 0.0})
    below_floor: dict = field(default_factory=lambda: {"faces": 0, "area_m2": 0.0, "cap_faces": 0})
    point_spacing: float | None = None

    @property
    def n_faces_loaded(self) -> int:
        """Faces of the mesh as trimesh loads the file (before degenerate faces were dropped)."""
        return int(self.n_source_faces)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def size(self) -> float:
        """Diagonal of the bounding box, metres."""
        return float(np.linalg.norm(np.ptp(self.mesh.vertices, axis=0)))


def closed_bodies(mesh, parts=None) -> tuple:
    """The watertight connected components of ``mesh`` (possibly overlapping bodies)."""
    if mesh.is_watertight:
        return (mesh,)
    parts = _closed_parts(mesh) if parts is None else parts
    return tuple(p for p, volume in parts if volume > 0)


#: A closed part whose volume is within this fraction of its area x its bounding-box diagonal is
#: flat (two faces back to back: rounding gives it a volume of either sign, ~1e-19 of that product,
#: where a 1 um film over 1 m has 3.5e-7): neither a solid nor inside out.
FLAT_VOLUME = 1e-9


def _closed_parts(mesh) -> list:
    """``(part, signed volume)`` of each watertight connected component of ``mesh`` (0 if flat),
    after trimesh's repair of triangle and quad holes (``mesh.split``'s). Components that no
    repair can close (:func:`_unclosable`) are not copied out first: a million-face scan's split
    copies the whole mesh to find it open."""
    import trimesh

    if mesh.is_watertight:
        parts = [mesh]
    else:
        components = trimesh.graph.connected_components(
            edges=mesh.face_adjacency, nodes=np.arange(len(mesh.faces)), min_len=1
        )
        hopeless = _unclosable(mesh, components)
        components = [c for c in components if not hopeless[c].any()]
        parts = mesh.submesh(components, only_watertight=False, repair=True) if components else []
    out = []
    with np.errstate(all="ignore"):  # a flat closed part (two faces back to back) has no volume
        for p in parts:
            if not p.is_watertight:
                continue
            volume = float(p.volume)
            size = float(p.area) * float(np.linalg.norm(np.ptp(p.vertices, axis=0)))
            out.append((p, 0.0 if not abs(volume) > FLAT_VOLUME * size else volume))
    return out


def _unclosable(mesh, components) -> np.ndarray:
    """``(m,) bool``: faces of ``mesh`` on a hole that trimesh's repair cannot fill, so that their
    connected component (``components``: face index arrays, as ``mesh.split`` makes them) stays
    open: a hole whose boundary, within its component, is a simple loop of more than four edges
    (``fill_holes`` fills the component's loops of three and four edges; the faces it adds lie
    on such loops, which share no edge with a simple one). Counted per component: an edge of
    four faces is a boundary edge of a component holding one of them."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m, n = len(mesh.faces), len(mesh.vertices)
    label = np.empty(m, dtype=np.int64)
    for k, c in enumerate(components):
        label[np.asarray(c, dtype=np.int64)] = k
    edges = np.asarray(mesh.edges_sorted, dtype=np.int64)  # (3m, 2): edge k of face k // 3
    key = edges[:, 0] * n + edges[:, 1]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    counts = counts[inverse.ravel()]
    boundary = np.flatnonzero(counts == 1)  # of one face in the whole mesh
    shared = np.flatnonzero(counts > 2)  # of several: count them within each component
    if len(shared):
        rows = np.column_stack([label[shared // 3], key[shared]])
        _, inv, per = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
        boundary = np.concatenate([boundary, shared[per[inv.ravel()] == 1]])
    bad = np.zeros(m, dtype=bool)
    if len(boundary) == 0:
        return bad
    comp = label[boundary // 3]
    # the boundary graph's nodes are (component, vertex): loops of two components never merge
    nodes, ends = np.unique(
        np.concatenate([comp * n + edges[boundary, 0], comp * n + edges[boundary, 1]]),
        return_inverse=True,
    )
    a, b = ends[: len(boundary)], ends[len(boundary) :]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(nodes), len(nodes)))
    _, loop_of = connected_components(graph, directed=False)
    loop = loop_of[a]  # the boundary loop of each boundary edge
    size = np.bincount(loop)
    degree = np.bincount(np.concatenate([a, b]), minlength=len(nodes))
    odd = np.zeros(len(size), dtype=bool)  # a loop with a node of another degree than 2
    odd[loop[(degree[a] != 2) | (degree[b] != 2)]] = True
    long_simple = (size > 4) & ~odd
    bad[boundary[long_simple[loop]] // 3] = True
    return bad


def _warn_inside_out(parts, name) -> None:
    """Log closed parts whose faces point inwards: their points face into the solid, unseen."""
    inverted = [p for p, volume in parts if volume < 0]
    if inverted:
        log.warning(
            "%s: %d closed part(s) with %d faces are inside out (normals point inwards): no camera "
            "outside can see them; fix the mesh's face winding",
            name, len(inverted), sum(len(p.faces) for p in inverted),
        )  # fmt: skip


def subdivided_faces(mesh, max_edge: float) -> float:
    """How many faces subdividing ``mesh`` until no edge exceeds ``max_edge`` makes (an estimate).

    Each split quarters a face and halves its edges, so a face whose longest edge is ``e`` becomes
    ``4 ** ceil(log2(e / max_edge))`` faces (trimesh splits a little less: neighbours are not forced).
    """
    tris = np.asarray(mesh.triangles, dtype=float)
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(axis=1)
    splits = np.ceil(np.log2(np.maximum(longest / float(max_edge), 1.0)))
    return float(np.sum(4.0 ** np.minimum(splits, 60)))


def surface_samples(vertices, faces, spacing: float) -> np.ndarray:
    """Points on a triangle mesh such that every point of its surface lies within ``spacing``
    of one: each face's barycentric grid of ``n = ceil(longest edge / spacing)`` steps a side
    (its vertices included), whose small triangles have no edge longer than ``spacing`` (a
    point of a triangle is no farther from a corner than its longest edge). The grids of
    neighbouring faces repeat their shared edges' points.

    Parameters
    ----------
    vertices : (v, 3) float, metres
    faces : (f, 3) int
    spacing : float, metres

    Returns
    -------
    (m, 3) float, metres
    """
    tris = np.asarray(vertices, dtype=float)[np.asarray(faces, dtype=np.int64)]  # (f, 3, 3)
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(axis=1, initial=0.0)
    steps = np.maximum(np.ceil(longest / float(spacing)), 1).astype(np.int64)
    out = [tris.reshape(-1, 3)]
    for n in np.unique(steps[steps > 1]):
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, v = i[keep] / n, j[keep] / n  # (g,): barycentric weights of corners 1 and 2
        t = tris[steps == n]
        out.append((t[:, None, 0] + u[None, :, None] * (t[:, None, 1] - t[:, None, 0])
                    + v[None, :, None] * (t[:, None, 2] - t[:, None, 0])).reshape(-1, 3))  # fmt: skip
    return np.concatenate(out)


def inspection_points(mesh, max_edge: float | None = None):
    """Face centroids, unit normals and areas, optionally on a subdivided copy of ``mesh``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    max_edge : float or None, metres
        Subdivide until no edge is longer than this.

    Returns
    -------
    points : (n, 3) float, metres
    normals : (n, 3) float, unit
    areas : (n,) float, m^2
    face_index : (n,) int
        Face of ``mesh`` each point lies on.
    """
    import trimesh

    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces)
    face_index = np.arange(len(faces))
    if max_edge is not None:
        vertices, faces, face_index = trimesh.remesh.subdivide_to_size(
            vertices, faces, max_edge=float(max_edge), max_iter=30, return_index=True
        )
    triangles = vertices[faces]
    points = triangles.mean(axis=1)
    cross = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    norms = np.linalg.norm(cross, axis=1)
    areas = 0.5 * norms
    keep = norms > 0
    normals = np.zeros_like(points)
    normals[keep] = cross[keep] / norms[keep, None]
    # subdivided pieces of a face share its normal; use the parent's for robustness
    parent_normals = np.asarray(mesh.face_normals)[face_index]
    return points, parent_normals if max_edge is not None else normals, areas, face_index


def patch_points(points, normals, areas, face_index, spacing: float):
    """One inspection point per surface patch (see the module docstring).

    Parameters
    ----------
    points, normals : (n, 3) float
        Per-face points (metres) and unit normals.
    areas : (n,) float, m^2
    face_index : (n,) int
    spacing : float, metres
        Side of the patches' cells.

    Returns
    -------
    The same four arrays, one row per patch (areas summed over the patch).
    """
    from .patches import surface_patches

    labels, representative = surface_patches(points, normals, spacing)
    patch_area = np.bincount(labels, weights=areas, minlength=len(representative))
    return (points[representative], normals[representative], patch_area, face_index[representative])


#: Patch sides :func:`auto_spacing` tries, and how near ``max_points`` it stops.
SPACING_STEPS = 6
SPACING_TOLERANCE = 0.05


def auto_spacing(points, normals, areas, max_points: int) -> float:
    """The patch side, metres, at which the surface makes about ``max_points`` patches
    (:func:`~optcover.structure.patches.surface_patches`).

    The search starts where the area splits into ``max_points`` squares (a patch spans several
    normal bins where the surface bends, so that side makes more: 2.3 times as many on the 1 M-face
    bunny) and scales the side by the square root of the count's excess, up to
    :data:`SPACING_STEPS` sides, stopping within :data:`SPACING_TOLERANCE` of ``max_points``; the
    side whose count is nearest ``max_points`` (by ratio) is returned.

    Parameters
    ----------
    points, normals : (n, 3) float
        Per-face points (metres) and unit normals.
    areas : (n,) float, m^2
    max_points : int
    """
    from .patches import patch_counter

    target = max(1, int(max_points))
    side = float(np.sqrt(float(np.sum(areas)) / target))
    counter = patch_counter(points, normals)
    best = None
    for _ in range(SPACING_STEPS):
        count = max(counter(side), 1)
        miss = abs(math.log(count / target))
        if best is None or miss < best[1]:
            best = (side, miss)
        if abs(count / target - 1) <= SPACING_TOLERANCE:
            break
        side *= math.sqrt(count / target)
    return best[0]


def load_surface(
    path: str | Path | None = None, *, mesh=None, scale: float = 1.0, max_edge=None,
    ground: bool = True, point_spacing: float | None = None, max_points: int | None = None,
):  # fmt: skip
    """Load, validate and sample a structure: its part above the floor, without its ground.

    Parameters
    ----------
    path : str or Path, optional
        Mesh file (STL, OBJ, PLY, GLB, OFF).
    mesh : trimesh.Trimesh, optional
        An in-memory mesh instead of a file.
    scale : float
        Factor applied to the vertices.
    max_edge : float or None, metres
        Subdivide before taking inspection points.
    ground : bool
        Drop faces lying on the floor facing up (:func:`optcover.floor.ground_mask`); False keeps
        them as structure.
    point_spacing : float or None, metres
        One inspection point per surface patch of this side (None: one per face).
    max_points : int or None
        Without ``point_spacing``: above this many per-face points, one per patch of
        :func:`auto_spacing` instead (None: never).

    Returns
    -------
    Surface

    Raises
    ------
    MeshError
        Bad mesh (see :func:`optcover.mesh_file.load_mesh`), or nothing left above the floor once
        clipped.
    """
    if (path is None) == (mesh is None):
        raise MeshError("give exactly one of a mesh path or a mesh")
    if path is not None:
        clean, kept, n_source = load_mesh(path, scale=scale)
        sha = file_sha256(path)
        name = str(Path(path).resolve())  # absolute: a plan must point at its mesh from anywhere
    else:
        clean, kept, n_source = validate_mesh(mesh, scale=scale)
        sha, name = None, None
    label = name or "mesh"
    if ground:
        clean, kept, ground_report = drop_ground(clean, kept, label)
    else:
        ground_report = {"dropped": False, "faces": 0, "area_m2": 0.0}
    parts = _closed_parts(clean)  # closed bodies as they are: clipping would open them
    _warn_inside_out(parts, label)
    bodies = closed_bodies(clean, parts)
    clean, kept, below_report, cap = clip_below_floor(clean, kept, label)
    if max_edge is not None:
        if isinstance(max_edge, (bool, str)) or not isinstance(max_edge, numbers.Real):
            raise MeshError(f"max_edge must be a positive number of metres, got {max_edge!r}")
        if not np.isfinite(max_edge) or max_edge <= 0:
            raise MeshError(f"max_edge must be a positive number of metres, got {max_edge}")
        n = subdivided_faces(clean, max_edge)
        if n > MAX_POINTS:
            raise MeshError(
                f"max_edge {max_edge:g} m would subdivide the mesh into about {n:.3g} inspection "
                f"points (at most {MAX_POINTS} allowed): pass a larger max_edge, or check the "
                "mesh's units (--scale)"
            )
    _check_positive("point_spacing", point_spacing, numbers.Real)
    _check_positive("max_points", max_points, numbers.Integral)
    points, normals, areas, face_index = inspection_points(clean, max_edge=max_edge)
    spacing = point_spacing
    if spacing is None and max_points is not None and len(points) > max_points:
        spacing = auto_spacing(points, normals, areas, max_points)
        log.info(
            "%s: %d faces, more than max_points %d: one inspection point per %.3g m patch",
            label, len(points), max_points, spacing,
        )  # fmt: skip
    if spacing is not None:
        points, normals, areas, face_index = patch_points(
            points, normals, areas, face_index, float(spacing)
        )
    log.info("%s: %d faces, %d inspection points", name or "mesh", len(clean.faces), len(points))
    return Surface(
        mesh=with_cap(clean, cap),
        points=points,
        normals=normals,
        areas=areas,
        face_index=face_index,
        source_face=kept[face_index],
        path=name,
        sha256=sha,
        scale=float(scale),
        closed_bodies=bodies,
        n_source_faces=n_source,
        ground=ground_report,
        below_floor=below_report,
        point_spacing=None if spacing is None else float(spacing),
    )


def _check_positive(name: str, value, kind) -> None:
    """``value`` is None or a positive finite number of ``kind``, else :class:`MeshError`."""
    if value is None:
        return
    if isinstance(value, (bool, str)) or not isinstance(value, kind) or not np.isfinite(value):
        raise MeshError(f"{name} must be a positive number, got {value!r}")
    if value <= 0:
        raise MeshError(f"{name} must be a positive number, got {value!r}")


def inside_closed_bodies(bodies, positions) -> np.ndarray:
    """Whether each position lies inside one of the closed bodies of a structure.

    The one definition of "inside the structure" used by every stage.

    Parameters
    ----------
    bodies : sequence of trimesh.Trimesh
        Watertight bodies (:attr:`Surface.closed_bodies`).
    positions : (k, 3) float, metres

    Returns
    -------
    (k,) bool
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    inside = np.zeros(len(positions), dtype=bool)
    for body in bodies:
        lo, hi = body.bounds
        box = ((positions >= lo) & (positions <= hi)).all(axis=1) & ~inside
        if box.any():
            idx = np.flatnonzero(box)
            inside[idx[body.contains(positions[idx])]] = True
    return inside
