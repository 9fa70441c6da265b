"""Reading a URDF: Pinocchio's model (its C-level messages turned into one error line) and the
collision shapes of the links (boxes, cylinders, spheres, meshes in STL, OBJ or DAE through
pycollada, ``package://`` URIs resolved through the package directories).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RobotError
from .spec import read_xml, resolve_uri

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Pinocchio's messages


class _Captured:
    text = ""


@contextmanager
def captured_stderr():
    """Redirect file descriptor 2 (where C++ libraries such as urdfdom print) into a buffer.

    Yields an object whose ``text`` holds what was written, once the block is left. The
    redirection is process-wide: do not use it around long computations in threaded code.
    """
    captured = _Captured()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as buffer:
        saved = os.dup(2)
        os.dup2(buffer.fileno(), 2)
        try:
            yield captured
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            buffer.seek(0)
            captured.text = buffer.read().decode("utf-8", errors="replace")


def error_lines(text: str) -> list[str]:
    """The ``Error: ...`` messages of urdfdom's output, one string each (no source lines)."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.lower().startswith("error:"):
            out.append(" ".join(line[6:].split()))
    return out


def build_model(urdf: Path):
    """``pinocchio.buildModelFromUrdf(urdf)`` with its messages turned into one RobotError line.

    Raises
    ------
    RobotError
        Pinocchio (urdfdom) cannot build the model; the message carries urdfdom's errors.
    """
    import pinocchio as pin

    failure = None
    with captured_stderr() as err:
        try:
            model = pin.buildModelFromUrdf(str(urdf))
        except (RuntimeError, ValueError) as exc:
            failure = " ".join(str(exc).split())
    messages = error_lines(err.text)
    if failure is not None:
        raise RobotError(f"pinocchio cannot build {urdf}: {'; '.join(messages) or failure}")
    if err.text.strip():
        logger.debug("pinocchio on %s: %s", urdf, " ".join(err.text.split()))
    return model


# --------------------------------------------------------------------------------------------
# Collision shapes of the URDF


@dataclass(frozen=True, eq=False)
class LinkShape:
    """One collision primitive of a link, from the URDF.

    Attributes
    ----------
    link : str
        Name of the link.
    kind : str
        ``"box"``, ``"cylinder"`` (axis along the local z), ``"sphere"`` or ``"mesh"``.
    size : tuple of float, metres
        box: (x, y, z) edge lengths; cylinder: (radius, length); sphere: (radius,); mesh: ().
    origin : ndarray, shape (4, 4)
        Pose of the primitive in the link frame.
    frame_id : int
        Pinocchio frame of the link (in the reduced model).
    joint : int
        Joint of the reduced model the link moves with (0: fixed to the base, which includes
        links behind locked joints only).
    vertices, faces : ndarray or None
        The convex hull (:func:`convex_hull`) of a ``"mesh"`` shape's mesh, in the primitive's
        frame, scaled, else None.
    """

    link: str
    kind: str
    size: tuple[float, ...]
    origin: np.ndarray
    frame_id: int
    joint: int
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the primitive's origin that contains it (metres)."""
        if self.kind == "box":
            return 0.5 * float(np.linalg.norm(self.size))
        if self.kind == "cylinder":
            return float(math.hypot(self.size[0], 0.5 * self.size[1]))
        if self.kind == "sphere":
            return float(self.size[0])
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(text: str | None, n: int, what: str, urdf: Path) -> list[float]:
    if text is None:
        return [0.0] * n
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise RobotError(f"{urdf.name}: {what} must be {n} numbers, got {text!r}")
    return values


def parse_collisions(urdf: Path, package_dirs=()) -> list[tuple]:
    """(link, kind, size, origin (4, 4), vertices, faces) of every <collision> of the URDF.

    Raises
    ------
    RobotError
        A geometry is missing, unsupported or malformed, or a mesh cannot be found or loaded.
    """
    root = read_xml(urdf, "robot", "URDF")
    shapes = []
    for link in root.findall("link"):
        name = link.get("name")
        for col in link.findall("collision"):
            origin = np.eye(4)
            o = col.find("origin")
            if o is not None:
                xyz = _floats(o.get("xyz"), 3, f"collision origin xyz of link {name!r}", urdf)
                rpy = _floats(o.get("rpy"), 3, f"collision origin rpy of link {name!r}", urdf)
                origin[:3, :3] = _rpy_matrix(*rpy)
                origin[:3, 3] = xyz
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                raise RobotError(f"{urdf.name}: collision of link {name!r} has no geometry")
            g = geom[0]
            verts = faces = None
            if g.tag == "box":
                size = tuple(_floats(g.get("size"), 3, f"box size of link {name!r}", urdf))
            elif g.tag == "cylinder":
                size = (
                    _floats(g.get("radius"), 1, f"cylinder radius of link {name!r}", urdf)[0],
                    _floats(g.get("length"), 1, f"cylinder length of link {name!r}", urdf)[0],
                )
            elif g.tag == "sphere":
                size = (_floats(g.get("radius"), 1, f"sphere radius of link {name!r}", urdf)[0],)
            elif g.tag == "mesh":
                verts, faces = _load_collision_mesh(urdf, name, g, package_dirs)
                size = ()
            else:
                raise RobotError(
                    f"{urdf.name}: collision geometry <{g.tag}> of link {name!r} is not supported"
                )
            if any(s <= 0 for s in size):
                raise RobotError(
                    f"{urdf.name}: collision {g.tag} of link {name!r} has a non-positive size {size}"
                )
            shapes.append((name, g.tag, size, origin, verts, faces))
    return shapes


def _load_collision_mesh(urdf: Path, link: str, g: ET.Element, package_dirs):
    import trimesh

    filename = g.get("filename") or ""
    what = f"{urdf.name}: collision mesh of link {link!r}"
    mesh_path = resolve_uri(filename, package_dirs, urdf.parent, what)
    if not mesh_path.is_file():
        raise RobotError(f"{what} not found: {filename} ({mesh_path})")
    if mesh_path.suffix.lower() == ".dae":
        try:
            import collada  # noqa: F401 - trimesh reads COLLADA through pycollada
        except ImportError:
            raise RobotError(
                f"{what} {mesh_path.name} is COLLADA (.dae), which needs pycollada: "
                "pip install pycollada"
            ) from None
    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as exc:  # trimesh raises many types
        raise RobotError(f"{what}: cannot load {mesh_path}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise RobotError(f"{what}: {mesh_path} holds no triangles")
    scale = _floats(g.get("scale") or "1 1 1", 3, f"mesh scale of link {link!r}", urdf)
    verts = np.asarray(mesh.vertices, dtype=float) * np.asarray(scale)
    return convex_hull(verts, np.asarray(mesh.faces, dtype=np.int64))


def convex_hull(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of a link's collision mesh: the robot's collision model of that link.

    A link mesh is taken as its hull, as Bullet and most collision engines take a moving mesh
    (so the simulation's independent check and the planner agree on the body they test), and the
    hull contains the mesh, so a configuration free for the hull is free for the mesh. A flat or
    degenerate mesh, which has no hull volume, is kept as it is.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (m, 3) int

    Returns
    -------
    vertices : (k, 3) float, metres
    faces : (l, 3) int64
        The hull's triangles, outward.
    """
    import trimesh

    try:
        hull = trimesh.Trimesh(vertices, faces, process=False).convex_hull
    except Exception:  # qhull refuses a flat point set
        return vertices, faces
    if len(hull.faces) < 4 or not hull.is_volume:
        return vertices, faces
    return np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int64)
