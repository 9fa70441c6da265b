"""The structure: mesh loading, validation and inspection points.

Inspection points are face centroids with unit face normals, optionally after subdividing the mesh
until no edge is longer than ``max_edge``. Each point remembers the face of the loaded mesh it lies on
and the area it stands for, so coverage can be reported by area.

The floor (z = 0) is opaque. Faces of a scanned ground (on the floor plane within
:data:`GROUND_TOL`, facing up within :data:`GROUND_TILT_DEG`) are recognised and dropped
(:func:`ground_mask`); what reaches below the floor is clipped there (:func:`clip_to_floor`): every
later stage sees only the structure above the floor.
"""

from __future__ import annotations

import hashlib
import io
import logging
import numbers
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InternalError, MeshError, one_line

log = logging.getLogger(__name__)

#: File types we read (trimesh loaders).
MESH_TYPES = ("stl", "obj", "ply", "glb", "gltf", "off")

#: Largest vertex coordinate accepted, metres (after scaling): beyond it the geometry's float
#: arithmetic (areas, ray distances) loses the precision the planner needs.
MAX_COORDINATE = 1e6

#: Most inspection points that subdividing to ``max_edge`` may make.
MAX_POINTS = 2_000_000

#: A vertex this little below the floor (metres) counts as on it: rounding, not a part underground.
FLOOR_EPS = 1e-6

#: Ground faces: every vertex within this height of the floor, metres ...
GROUND_TOL = 0.02
#: ... and the normal within this angle of straight up, degrees.
GROUND_TILT_DEG = 10.0


@dataclass(frozen=True)
class Surface:
    """A validated structure mesh and its inspection points.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The structure in metres (after scaling and dropping degenerate faces and its ground), clipped
        at the floor; rays are cast against it. Where a closed part crossed the floor, its section
        (:func:`floor_cap`) follows the structure's faces: an obstacle without inspection points.
    points : (n, 3) float, metres
        Inspection points (face centroids).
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


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


#: Largest size, bytes, of a mesh unpacked from a gzip file or a zip archive.
MAX_UNPACKED = 2 << 30

_GZIP_MAGIC, _ZIP_MAGIC = b"\x1f\x8b", (b"PK\x03\x04", b"PK\x05\x06")


def open_mesh_file(path: str | Path) -> tuple[str, str | io.BytesIO]:
    """What to hand to ``trimesh.load`` for a mesh file: ``(file_type, source)``.

    ``source`` is the path itself for a plain mesh file. A gzip file (``tank.stl.gz``, or a ``.stl``
    that is gzip inside) and a zip archive holding exactly one mesh file (``tank.zip``, or a ``.stl``
    that is a zip) are unpacked here with the standard library into a ``BytesIO``; the type comes
    from the name inside (or the file's own suffix).

    Raises
    ------
    MeshError
        Missing, unreadable or empty file, unsupported type, a broken or ambiguous archive.
    """
    path = Path(path)
    if not path.exists():
        raise MeshError(f"mesh file not found: {path}")
    if not path.is_file():
        raise MeshError(f"mesh path is not a file: {path}")
    ext = path.suffix.lower().lstrip(".")
    if ext not in (*MESH_TYPES, "gz", "zip"):
        raise MeshError(
            f"{path}: unsupported mesh type {path.suffix!r}; supported: {', '.join(MESH_TYPES)} "
            "(also gzip-compressed, or alone in a zip archive)"
        )
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise MeshError(f"cannot read mesh file {path}: {exc.strerror or exc}") from None
    if not head:
        raise MeshError(f"{path} is an empty file")
    if ext == "gz" or head.startswith(_GZIP_MAGIC):
        inner = ext if ext in MESH_TYPES else Path(path.stem).suffix.lower().lstrip(".")
        if inner not in MESH_TYPES:
            raise MeshError(
                f"{path}: a gzip file must be named after the mesh inside (e.g. tank.stl.gz); "
                f"supported: {', '.join(MESH_TYPES)}"
            )
        return inner, io.BytesIO(_gunzip(path))
    if ext == "zip" or head in _ZIP_MAGIC:
        return _unzip(path)
    return ext, str(path)


def _gunzip(path: Path) -> bytes:
    import gzip
    import zlib

    try:
        with gzip.open(path, "rb") as f:
            data = f.read(MAX_UNPACKED + 1)
    except (OSError, EOFError, zlib.error) as exc:
        raise MeshError(f"{path} is not a readable gzip file ({one_line(exc, 200)})") from None
    if len(data) > MAX_UNPACKED:
        raise MeshError(f"{path} unpacks to more than {MAX_UNPACKED >> 30} GiB")
    if not data:
        raise MeshError(f"{path} unpacks to an empty file")
    return data


def _unzip(path: Path) -> tuple[str, io.BytesIO]:
    import zipfile
    import zlib

    broken = (zipfile.BadZipFile, zlib.error, OSError, EOFError, RuntimeError, NotImplementedError)
    try:
        archive = zipfile.ZipFile(path)
    except broken as exc:
        raise MeshError(f"{path} is not a readable zip archive ({one_line(exc, 200)})") from None
    with archive:
        files = [m for m in archive.infolist() if not m.is_dir()]
        members = [
            m
            for m in files
            if not m.filename.startswith("__MACOSX/")
            and Path(m.filename).suffix.lower().lstrip(".") in MESH_TYPES
        ]
        if len(members) != 1:
            names = [m.filename for m in files[:5]] + (["..."] if len(files) > 5 else [])
            raise MeshError(
                f"{path}: a zip archive must hold exactly one mesh file ({', '.join(MESH_TYPES)}); "
                f"it holds {len(members)} among {len(files)} files: {', '.join(names) or 'none'}"
            )
        member = members[0]
        if member.file_size > MAX_UNPACKED:
            raise MeshError(
                f"{path}: {member.filename} unpacks to more than {MAX_UNPACKED >> 30} GiB"
            )
        try:
            data = archive.read(member)
        except broken as exc:
            raise MeshError(
                f"{path}: cannot unpack {member.filename} ({one_line(exc, 200)})"
            ) from None
    if not data:
        raise MeshError(f"{path}: {member.filename} is an empty file")
    return Path(member.filename).suffix.lower().lstrip("."), io.BytesIO(data)


def load_mesh(path: str | Path, scale: float = 1.0):
    """Read a triangle mesh from STL, OBJ, PLY, GLB/glTF or OFF (plain, gzip or zip: see
    :func:`open_mesh_file`) and validate it.

    Parameters
    ----------
    path : str or Path
        Mesh file.
    scale : float
        Factor applied to the vertices (e.g. 0.001 for a file in millimetres).

    Returns
    -------
    mesh : trimesh.Trimesh
        Validated mesh, degenerate faces dropped.
    kept : (m,) int
        For each face of ``mesh``, its index in the file as trimesh loads it.
    n_faces : int
        Faces in the file as trimesh loads it.

    Raises
    ------
    MeshError
        Missing or unreadable file, not a mesh, no faces, non-finite vertices, non-triangle faces or
        only degenerate faces.
    InternalError
        Reading the file needs a Python module that is not installed (an undeclared dependency).
    """
    import trimesh

    file_type, source = open_mesh_file(path)
    path = Path(path)
    if file_type == "gltf":  # trimesh reads garbage glTF as a reference to a missing file: say so
        import json

        try:
            json.loads(source.getvalue() if isinstance(source, io.BytesIO) else path.read_bytes())
        except (ValueError, UnicodeDecodeError) as exc:
            raise MeshError(
                f"{path} is not a readable GLTF mesh (not JSON: {one_line(exc, 200)})"
            ) from None
    try:
        # process=False first: trimesh would silently drop non-finite vertices; its face normals of
        # NaN/inf vertices warn on stderr, which validate_mesh reports as one error instead
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            loaded = trimesh.load(source, file_type=file_type, force="mesh", process=False)
    except ImportError as exc:  # not the file's fault: a dependency we failed to declare
        raise InternalError(
            f"reading {path} needs the Python module {exc.name!r}, which is not installed"
        ) from exc
    except Exception as exc:  # trimesh raises many types for garbage input
        raise MeshError(
            f"{path} is not a readable {file_type.upper()} mesh "
            f"({type(exc).__name__}: {one_line(exc, 200)})"
        ) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{path} holds no triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) == 0:
        raise MeshError(
            f"{path}: the mesh is empty: no triangles could be read "
            f"(not a valid {file_type.upper()} file, or one without faces)"
        )
    return validate_mesh(loaded, scale=scale, name=str(path))


def validate_mesh(mesh, scale: float = 1.0, name: str = "mesh"):
    """Check a trimesh mesh and return a cleaned copy (see :func:`load_mesh`)."""
    import trimesh

    if isinstance(scale, (bool, str)) or not isinstance(scale, numbers.Real):
        raise MeshError(f"scale must be a positive finite number, got {scale!r}")
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise MeshError(f"scale must be a positive finite number, got {scale}")
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(
            f"{name} must be a trimesh.Trimesh or a mesh file, got {type(mesh).__name__}"
        )
    try:
        vertices = np.asarray(mesh.vertices, dtype=float)
        faces = np.asarray(mesh.faces)
    except (TypeError, ValueError) as exc:
        raise MeshError(f"{name}: vertices and faces must be numeric arrays ({exc})") from None
    if vertices.ndim != 2 or (len(vertices) and vertices.shape[1] != 3):
        raise MeshError(f"{name}: vertices must be 3D points, got shape {vertices.shape}")
    if faces.ndim != 2 or (len(faces) and faces.shape[1] != 3):
        raise MeshError(f"{name}: faces must be triangles, got shape {faces.shape}")
    if len(faces) == 0 or len(vertices) == 0:
        raise MeshError(f"{name}: the mesh is empty (no faces)")
    if not np.issubdtype(faces.dtype, np.integer):
        raise MeshError(f"{name}: faces must hold integer vertex indices, got {faces.dtype}")
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshError(f"{name}: {bad} vertices are NaN or infinite")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{name}: faces index vertices that do not exist")
    with np.errstate(over="ignore", invalid="ignore"):
        scaled = vertices * scale
    if not np.isfinite(scaled).all() or np.abs(scaled).max() > MAX_COORDINATE:
        raise MeshError(
            f"{name}: vertex coordinates reach {np.abs(vertices).max():.3g} x scale {scale:g}, "
            f"beyond {MAX_COORDINATE:g} m from the origin: check the mesh's units (--scale) "
            "or move it near the origin"
        )
    clean = trimesh.Trimesh(scaled, faces, process=True, validate=False)
    if len(clean.faces) != len(faces):  # pragma: no cover - process=True keeps faces
        raise MeshError(f"{name}: faces changed while merging vertices")
    kept = np.flatnonzero(nondegenerate(clean))
    if len(kept) == 0:
        raise MeshError(f"{name}: all {len(faces)} faces are degenerate (zero area or slivers)")
    if len(kept) < len(faces):
        log.warning(
            "%s: dropped %d degenerate faces (zero area or slivers) of %d",
            name, len(faces) - len(kept), len(faces),
        )  # fmt: skip
        clean.update_faces(kept)
        clean.remove_unreferenced_vertices()
    if not clean.is_watertight:
        log.info("%s: the mesh is open (not watertight); planning its surface as it is", name)
    return clean, kept, len(faces)


#: A face whose height (twice its area over its longest edge) is below this fraction of its longest
#: edge is a sliver: its normal is rounding noise, and closest-point tests on it are unstable.
SLIVER_RATIO = 1e-5


def nondegenerate(mesh) -> np.ndarray:
    """Mask of the faces that are neither of zero area nor slivers (see :data:`SLIVER_RATIO`)."""
    tris = np.asarray(mesh.triangles, dtype=float)
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(axis=1)
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    height = np.divide(
        np.linalg.norm(cross, axis=1), longest, out=np.zeros(len(tris)), where=longest > 0
    )
    floor = 1e-9 * max(float(mesh.scale), 1e-12)
    return (height > floor) & (height > SLIVER_RATIO * longest)


def ground_mask(mesh) -> np.ndarray:
    """Faces lying on the floor plane and facing up: a scanned ground, not structure.

    A face is ground when each of its vertices is within :data:`GROUND_TOL` of z = 0 and its unit
    normal is within :data:`GROUND_TILT_DEG` of +z.

    Parameters
    ----------
    mesh : trimesh.Trimesh, metres

    Returns
    -------
    (f,) bool
    """
    z = np.asarray(mesh.triangles, dtype=float)[:, :, 2]
    up = np.asarray(mesh.face_normals, dtype=float)[:, 2]
    return (np.abs(z).max(axis=1) <= GROUND_TOL) & (up >= np.cos(np.radians(GROUND_TILT_DEG)))


def clip_to_floor(mesh):
    """The part of ``mesh`` above the floor (z >= 0), without a cap (the floor closes it).

    Faces wholly above are kept as they are; faces wholly below are dropped; a face crossing the
    floor is cut along z = 0 into one or two triangles with the same winding. Each cut edge is
    computed once, from its ends in index order, so neighbouring faces share the new vertex.

    Parameters
    ----------
    mesh : trimesh.Trimesh, metres

    Returns
    -------
    clipped : trimesh.Trimesh or None
        None when nothing lies above the floor.
    parent : (m,) int
        For each face of ``clipped``, the face of ``mesh`` it is (part of).
    section : (k, 2, 3) float, metres
        Where the cut faces cross the floor: one segment each (at z = 0).
    """
    import trimesh

    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    below = vertices[:, 2] < -FLOOR_EPS
    n_below = below[faces].sum(axis=1)
    whole = np.flatnonzero(n_below == 0)
    cut = np.flatnonzero((n_below > 0) & (n_below < 3))
    if len(whole) == 0 and len(cut) == 0:
        return None, np.zeros(0, dtype=np.int64), np.zeros((0, 2, 3))
    # rotate each cut face so that its odd vertex (the one alone on its side) comes first
    tri = faces[cut]
    odd_below = n_below[cut] == 1
    lone = np.where(odd_below[:, None], below[tri], ~below[tri])
    shift = np.argmax(lone, axis=1)
    rows = np.arange(len(cut))[:, None]
    a, b, c = (tri[rows, (shift[:, None] + k) % 3][:, 0] for k in range(3))
    # the floor crossing of each edge a-b and a-c, from the lower vertex index to the higher
    edges = np.concatenate([np.sort(np.column_stack([a, b]), axis=1),
                            np.sort(np.column_stack([a, c]), axis=1)])  # fmt: skip
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    p, q = vertices[unique[:, 0]], vertices[unique[:, 1]]
    t = p[:, 2] / (p[:, 2] - q[:, 2])
    crossing = p + t[:, None] * (q - p)
    crossing[:, 2] = 0.0
    new = len(vertices) + inverse.reshape(2, -1)
    ab, ac = new[0], new[1]
    one = np.flatnonzero(odd_below)  # a below: the quad ab, b, c, ac stays
    two = np.flatnonzero(~odd_below)  # a above: the triangle a, ab, ac stays
    pieces = np.concatenate(
        [
            np.column_stack([ab[one], b[one], c[one]]),
            np.column_stack([ab[one], c[one], ac[one]]),
            np.column_stack([a[two], ab[two], ac[two]]),
        ]
    )
    parent = np.concatenate([whole, cut[one], cut[one], cut[two]])
    out_faces = np.concatenate([faces[whole], pieces])
    order = np.argsort(parent, kind="stable")  # keep the faces in the order of their parents
    clipped = trimesh.Trimesh(
        np.vstack([vertices, crossing]), out_faces[order], process=False, validate=False
    )
    section = np.stack([crossing[inverse[: len(cut)]], crossing[inverse[len(cut) :]]], axis=1)
    clipped.remove_unreferenced_vertices()
    return clipped, parent[order], section


def floor_cap(section) -> np.ndarray:
    """Triangles of the floor inside the closed loops that cut faces trace on it, facing down.

    Where a solid crosses the floor its cut faces trace closed loops on z = 0; the floor inside
    them is the solid's section, which the clipped surface lacks (no inspection point belongs
    there: it lies on the opaque floor) but which blocks the base as any part of the structure does.
    Nested loops are filled whole (the inside of a pipe sunk into the floor is out of reach anyway).

    Parameters
    ----------
    section : (k, 2, 3) float, metres
        Segments on the floor (:func:`clip_to_floor`).

    Returns
    -------
    (m, 3, 3) float, metres
        Triangles at z = 0 with normals pointing down (out of the solid); none for open loops.
    """
    import shapely

    section = np.asarray(section, dtype=float)
    if len(section) == 0:
        return np.zeros((0, 3, 3))
    lines = shapely.union_all(shapely.linestrings(section[:, :, :2]))  # noded where loops cross
    area = shapely.union_all(shapely.get_parts(shapely.polygonize(shapely.get_parts(lines))))
    if area.is_empty:
        return np.zeros((0, 3, 3))
    parts = shapely.get_parts(shapely.constrained_delaunay_triangles(area))
    tri2 = shapely.get_coordinates(parts).reshape(-1, 4, 2)[:, :3]
    e1, e2 = tri2[:, 1] - tri2[:, 0], tri2[:, 2] - tri2[:, 0]
    up = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0
    tri2[up] = tri2[up][:, ::-1]  # clockwise seen from above: the normal points down
    return np.concatenate([tri2, np.zeros((len(tri2), 3, 1))], axis=2)


def _drop_ground(mesh, kept, name):
    """``mesh`` without its ground faces, their file indices, and the ground's report."""
    mask = ground_mask(mesh)
    area = float(np.asarray(mesh.area_faces)[mask].sum())
    report = {"dropped": True, "faces": int(mask.sum()), "area_m2": area}
    if not mask.any():
        return mesh, kept, report
    if mask.all():
        raise MeshError(
            f"{name}: all {len(mask)} faces lie on the floor (z = 0) facing up: they are taken as "
            "ground, and no structure is left (plan with --keep-ground to inspect them)"
        )
    log.info(
        "%s: %d faces (%.3g m^2) on the floor plane taken as ground and dropped", name,
        report["faces"], area,
    )  # fmt: skip
    mesh = mesh.copy()
    mesh.update_faces(~mask)
    mesh.remove_unreferenced_vertices()
    return mesh, kept[~mask], report


def _clip_below_floor(mesh, kept, name):
    """``mesh`` clipped at the floor (see :func:`clip_to_floor`), file indices, a report and the
    floor cap (:func:`floor_cap`)."""
    if float(mesh.bounds[0, 2]) >= -FLOOR_EPS:
        return mesh, kept, {"faces": 0, "area_m2": 0.0, "cap_faces": 0}, np.zeros((0, 3, 3))
    clipped, parent, section = clip_to_floor(mesh)
    total = float(mesh.area)
    if clipped is not None:
        good = nondegenerate(clipped)  # cuts close to a vertex leave slivers
        clipped.update_faces(good)
        clipped.remove_unreferenced_vertices()
        parent = parent[good]
    if clipped is None or len(clipped.faces) == 0:
        raise MeshError(
            f"{name}: the whole mesh lies below the floor (z from {mesh.bounds[0, 2]:.3g} to "
            f"{mesh.bounds[1, 2]:.3g} m); nothing below the floor is seen: move it up (z = 0 is "
            "the floor) or check its up axis"
        )
    below = np.asarray(mesh.vertices)[:, 2] < -FLOOR_EPS
    n_faces = int(below[np.asarray(mesh.faces)].any(axis=1).sum())
    removed = total - float(clipped.area)
    log.warning(
        "%s: %d of %d faces reach below the floor (z down to %.3g m): clipped at z = 0, "
        "%.3g of %.3g m^2 removed (nothing below the floor is seen)",
        name, n_faces, len(mesh.faces), float(mesh.bounds[0, 2]), removed, total,
    )  # fmt: skip
    cap = floor_cap(section)
    report = {"faces": n_faces, "area_m2": removed, "cap_faces": len(cap)}
    return clipped, kept[parent], report, cap


def _with_cap(mesh, cap):
    """``mesh`` with the floor-cap triangles appended as faces after its own."""
    import trimesh

    if len(cap) == 0:
        return mesh
    n = len(mesh.vertices)
    vertices = np.vstack([mesh.vertices, cap.reshape(-1, 3)])
    faces = np.vstack([mesh.faces, n + np.arange(3 * len(cap)).reshape(-1, 3)])
    out = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    out.merge_vertices()  # the cap's rim joins the cut faces: the solid is closed again
    return out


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
    """``(part, signed volume)`` of each watertight connected component of ``mesh`` (0 if flat)."""
    parts = [mesh] if mesh.is_watertight else mesh.split(only_watertight=False)
    out = []
    with np.errstate(all="ignore"):  # a flat closed part (two faces back to back) has no volume
        for p in parts:
            if not p.is_watertight:
                continue
            volume = float(p.volume)
            size = float(p.area) * float(np.linalg.norm(np.ptp(p.vertices, axis=0)))
            out.append((p, 0.0 if not abs(volume) > FLAT_VOLUME * size else volume))
    return out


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


def load_surface(
    path: str | Path | None = None, *, mesh=None, scale: float = 1.0, max_edge=None,
    ground: bool = True,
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
        Drop faces lying on the floor facing up (:func:`ground_mask`); False keeps them as structure.

    Returns
    -------
    Surface

    Raises
    ------
    MeshError
        Bad mesh (see :func:`load_mesh`), or nothing left above the floor once clipped.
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
        clean, kept, ground_report = _drop_ground(clean, kept, label)
    else:
        ground_report = {"dropped": False, "faces": 0, "area_m2": 0.0}
    parts = _closed_parts(clean)  # closed bodies as they are: clipping would open them
    _warn_inside_out(parts, label)
    bodies = closed_bodies(clean, parts)
    clean, kept, below_report, cap = _clip_below_floor(clean, kept, label)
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
    points, normals, areas, face_index = inspection_points(clean, max_edge=max_edge)
    log.info("%s: %d faces, %d inspection points", name or "mesh", len(clean.faces), len(points))
    return Surface(
        mesh=_with_cap(clean, cap),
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
    )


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
