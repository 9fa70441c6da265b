"""The structure: mesh loading, validation and inspection points.

Inspection points are face centroids with unit face normals, optionally after subdividing the mesh
until no edge is longer than ``max_edge``. Each point remembers the face of the loaded mesh it lies on
and the area it stands for, so coverage can be reported by area.
"""

from __future__ import annotations

import hashlib
import io
import logging
import numbers
import warnings
from dataclasses import dataclass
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


@dataclass(frozen=True)
class Surface:
    """A validated structure mesh and its inspection points.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The structure in metres (after scaling and dropping degenerate faces); rays are cast against it.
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
        The watertight connected components; a camera inside one of them sees nothing.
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


def load_surface(path: str | Path | None = None, *, mesh=None, scale: float = 1.0, max_edge=None):
    """Load, validate and sample a structure.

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

    Returns
    -------
    Surface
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
    parts = _closed_parts(clean)
    _warn_inside_out(parts, name or "mesh")
    points, normals, areas, face_index = inspection_points(clean, max_edge=max_edge)
    log.info("%s: %d faces, %d inspection points", name or "mesh", len(clean.faces), len(points))
    return Surface(
        mesh=clean,
        points=points,
        normals=normals,
        areas=areas,
        face_index=face_index,
        source_face=kept[face_index],
        path=name,
        sha256=sha,
        scale=float(scale),
        closed_bodies=closed_bodies(clean, parts),
        n_source_faces=n_source,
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
