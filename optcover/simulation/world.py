"""The Bullet world of a simulation: the robot's stock URDF, the structure and the floor.

PyBullet runs headless (``DIRECT``); its C-level console output (the build banner, ``b3Warning``
lines of ``loadURDF``) is captured from file descriptor 1 and logged at debug level, never printed.
PyBullet does not resolve ``package://`` URIs: the URDF is copied to a temporary folder with every
``<mesh filename>`` made absolute (packages through the plan's ``robot.package_dirs``, relative paths
against the URDF's folder).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RobotError
from ..robot.spec import AXES, resolve_uri

log = logging.getLogger(__name__)

_FILENAME = re.compile(r'(<mesh\b[^>]*?\bfilename=")([^"]*)"')

#: Image "up" for each optical axis: the frame axis drawn upwards (ROS optical frames: z forward,
#: y down, so up is -y); the image roll does not change what a circular view cone sees.
UP_AXIS = {"z": "-y", "-z": "-y", "x": "z", "-x": "z", "y": "z", "-y": "z"}


def _flush_c_stdout() -> None:
    """Flush C's stdio buffers (text printed by C code lands on fd 1 when flushed, not when
    written: flushed after the fd is restored, it would reach the terminal)."""
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def quiet_stdout(what: str):
    """Capture file descriptors 1 and 2 (C-level stdout, stderr) for the block; log what was
    written (debug level)."""
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            _flush_c_stdout()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            text = tmp.read().decode("utf-8", "replace")
            for line in text.splitlines():
                if line.strip():
                    log.debug("pybullet (%s): %s", what, line.strip())


def resolved_urdf(urdf: Path, package_dirs, out_dir: Path) -> Path:
    """A copy of ``urdf`` in ``out_dir`` with every ``filename`` absolute.

    Raises
    ------
    RobotError
        The URDF is missing, or names a package or file that cannot be found.
    """
    urdf = Path(urdf)
    if not urdf.is_file():
        raise RobotError(f"robot URDF not found: {urdf}")
    text = urdf.read_text()
    dirs = [Path(d) for d in package_dirs]

    def absolute(match):
        path = resolve_uri(match.group(2), dirs, urdf.parent, f"{urdf.name}: mesh")
        if not path.is_file():
            raise RobotError(f"{urdf.name}: mesh {match.group(2)!r} not found ({path})")
        return f'{match.group(1)}{path}"'

    out = Path(out_dir) / urdf.name
    out.write_text(_FILENAME.sub(absolute, text))
    return out


#: The collision margin pybullet's URDF importer gives a mesh (its convex hull), which its
#: distances include: two hulls 2 mm apart read as touching (measured on TIAGo, 35 arm_4 / torso
#: lift configurations: Bullet's distance 1.96 to 1.99 mm below python-fcl's and coal's).
#: ``changeDynamics(collisionMargin=...)`` does not change it, so contacts add it back.
BULLET_HULL_MARGIN_M = 0.001


@dataclass(frozen=True)
class UrdfTree:
    """The URDF's kinematic tree: ``parent[link]`` and ``joint_type[child link]``, ``root``."""

    parent: dict
    joint_type: dict
    joint_of: dict
    root: str


def urdf_tree(urdf: Path) -> UrdfTree:
    """The link tree of a URDF file."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotError(f"cannot read URDF {urdf}: {exc}") from None
    parent, kind, joint_of = {}, {}, {}
    for j in root.iter("joint"):
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            continue
        parent[c.get("link")] = p.get("link")
        kind[c.get("link")] = j.get("type")
        joint_of[c.get("link")] = j.get("name")
    links = [e.get("name") for e in root.iter("link")]
    roots = [n for n in links if n not in parent]
    return UrdfTree(parent, kind, joint_of, roots[0] if roots else links[0])


def rigid_groups(tree: UrdfTree, locked) -> dict:
    """Each link's rigid body: the nearest link at or above it whose joint moves (an arm joint);
    links joined by fixed or locked joints share one. ``locked``: names of the locked joints."""
    group = {}

    def find(link):
        if link in group:
            return group[link]
        if link not in tree.parent:
            g = link
        elif tree.joint_type[link] == "fixed" or tree.joint_of[link] in locked:
            g = find(tree.parent[link])
        else:
            g = link
        group[link] = g
        return g

    for link in list(tree.parent) + [tree.root]:
        find(link)
    return group


def checked_pairs(tree: UrdfTree, locked, ignored) -> set:
    """Link pairs (sorted names) whose contacts count: not on one rigid body, not on two rigid
    bodies joined by one moving joint (adjacent), not in ``ignored`` (SRDF and config pairs)."""
    group = rigid_groups(tree, locked)
    links = sorted(group)
    parent_group = {g: group.get(tree.parent.get(g), None) for g in set(group.values())}
    out = set()
    for i, a in enumerate(links):
        for b in links[i + 1 :]:
            ga, gb = group[a], group[b]
            if ga == gb or parent_group[ga] == gb or parent_group[gb] == ga:
                continue
            if (a, b) in ignored:
                continue
            out.add((a, b))
    return out


def yaw_quaternion(yaw: float):
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


class BulletWorld:
    """A PyBullet ``DIRECT`` world holding one robot, the structure and the floor.

    Parameters
    ----------
    urdf : Path
        The robot's URDF as shipped.
    package_dirs : sequence of str
        Where ``package://`` URIs resolve.
    vertices : (n, 3) float, metres; faces : (m, 3) int
        The structure, as the planner prepared it (a static concave triangle mesh).
    """

    def __init__(self, urdf: Path, package_dirs, vertices, faces):
        with quiet_stdout("import"):  # its build banner is printed on import
            import pybullet as p

        self.p = p
        self._tmp = tempfile.TemporaryDirectory(prefix="optcover-sim-")
        local = resolved_urdf(Path(urdf), package_dirs, Path(self._tmp.name))
        with quiet_stdout("connect"):
            self.client = p.connect(p.DIRECT)
        try:
            with quiet_stdout("loadURDF"):
                self.robot = p.loadURDF(
                    str(local), useFixedBase=True,
                    flags=p.URDF_USE_SELF_COLLISION | p.URDF_USE_INERTIA_FROM_FILE,
                    physicsClientId=self.client,
                )  # fmt: skip
        except p.error as exc:
            p.disconnect(self.client)
            raise RobotError(f"pybullet cannot load {urdf}: {exc}") from None
        self.structure = self._static_mesh(vertices, faces)
        self.floor = self._floor()
        self.joints, self.links = {}, {}
        info = p.getBodyInfo(self.robot, physicsClientId=self.client)
        self.links[info[0].decode()] = -1
        for j in range(p.getNumJoints(self.robot, physicsClientId=self.client)):
            ji = p.getJointInfo(self.robot, j, physicsClientId=self.client)
            self.joints[ji[1].decode()] = (j, ji[2])
            self.links[ji[12].decode()] = j
        self.link_names = {i: n for n, i in self.links.items()}
        self.link_radius = self._link_radii()
        self.hull_margin = self._hull_margins()

    # ---------------------------------------------------------------- scene
    def _static_mesh(self, vertices, faces) -> int:
        p = self.p
        v = np.ascontiguousarray(vertices, dtype=float).tolist()
        f = np.ascontiguousarray(faces, dtype=np.int32)
        idx = f.reshape(-1).tolist()
        # the renderer culls back faces: draw each face both ways, opaque from either side as
        # the planner's rays take it
        both = np.concatenate([f, f[:, ::-1]]).reshape(-1).tolist()
        with quiet_stdout("structure"):
            col = p.createCollisionShape(
                p.GEOM_MESH, vertices=v, indices=idx, flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=self.client,
            )  # fmt: skip
            vis = p.createVisualShape(
                p.GEOM_MESH, vertices=v, indices=both, rgbaColor=[0.75, 0.75, 0.7, 1],
                physicsClientId=self.client,
            )  # fmt: skip
            return p.createMultiBody(0, col, vis, physicsClientId=self.client)

    def _floor(self) -> int:
        p = self.p
        col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[200, 200, 0.001], rgbaColor=[0.35, 0.35, 0.4, 1],
            visualFramePosition=[0, 0, -0.001], physicsClientId=self.client,
        )  # fmt: skip
        return p.createMultiBody(0, col, vis, physicsClientId=self.client)

    def _link_radii(self) -> dict:
        """Per link index: the largest distance from its frame to its collision AABB's corners
        (bounds every point of the link, in any pose)."""
        p = self.p
        out = {}
        for i in self.links.values():
            lo, hi = p.getAABB(self.robot, i, physicsClientId=self.client)
            pos = self.link_frame(i)[0]
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])  # fmt: skip
            out[i] = float(np.linalg.norm(corners - pos, axis=1).max())
        return out

    def _hull_margins(self) -> dict:
        """Per link index: :data:`BULLET_HULL_MARGIN_M` where every collision shape of the link
        is a mesh (Bullet's convex hull, padded by it), else 0."""
        p = self.p
        out = {}
        for i in self.links.values():
            kinds = [
                d[2] for d in p.getCollisionShapeData(self.robot, i, physicsClientId=self.client)
            ]
            out[i] = BULLET_HULL_MARGIN_M if kinds and all(k == p.GEOM_MESH for k in kinds) else 0.0
        return out

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.p.disconnect(self.client)
        self._tmp.cleanup()

    # ---------------------------------------------------------------- state
    def set_base(self, x: float, y: float, yaw: float) -> None:
        self.p.resetBasePositionAndOrientation(
            self.robot, [x, y, 0.0], yaw_quaternion(yaw), physicsClientId=self.client
        )

    def set_joints(self, values: dict) -> None:
        """``values``: joint name -> value (rad or m)."""
        for name, v in values.items():
            j = self.joints.get(name)
            if j is None:
                raise RobotError(f"joint {name!r} is not in the robot's URDF")
            self.p.resetJointState(self.robot, j[0], float(v), physicsClientId=self.client)

    def link_frame(self, index: int):
        """World position (3,) and rotation (3, 3) of a link's URDF frame (Bullet's FK)."""
        p = self.p
        if index < 0:
            pos, orn = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        else:
            st = p.getLinkState(
                self.robot, index, computeForwardKinematics=True, physicsClientId=self.client
            )
            pos, orn = st[4], st[5]
        rot = np.array(p.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        return np.array(pos, dtype=float), rot

    def describe(self, object_id: int) -> str:
        """What a segmentation-mask value shows: ``robot link NAME``, ``structure``, ``floor``,
        ``nothing``."""
        if object_id < 0:
            return "nothing"
        body, link = object_id & ((1 << 24) - 1), (object_id >> 24) - 1
        if body == self.robot:
            return f"robot link {self.link_names.get(link, link)}"
        return {self.structure: "structure", self.floor: "floor"}.get(body, f"body {body}")

    def link_frames(self) -> dict:
        return {i: self.link_frame(i) for i in self.links.values()}

    def camera(self, frame: str, optical_axis: str):
        """The camera's centre (3,), unit optical axis (3,) and image up (3,) in the world."""
        if frame not in self.links:
            raise RobotError(f"camera frame {frame!r} is not a link of the robot's URDF")
        pos, rot = self.link_frame(self.links[frame])
        col, sign = AXES[optical_axis]
        ucol, usign = AXES[UP_AXIS[optical_axis]]
        return pos, sign * rot[:, col], usign * rot[:, ucol]

    # ---------------------------------------------------------------- contacts
    def contacts(self, pairs: set, floor_exempt: set, margin: float) -> list:
        """Contacts at the current state: ``(kind, link_a, link_b, distance_m)`` with kind
        ``structure``, ``floor`` or ``self``, the distance between the URDF's bodies (Bullet's
        with its padding of hulls, :data:`BULLET_HULL_MARGIN_M`, added back). ``pairs``: link
        pairs whose self-contacts count; ``floor_exempt``: links that may touch the floor (the
        base's rigid body)."""
        p, c = self.p, self.client
        p.performCollisionDetection(physicsClientId=c)
        out = []
        # the broad phase's contact points of the moving links (within Bullet's contact
        # threshold, a few cm); the fixed base link is static, so it is queried apart
        points = list(p.getContactPoints(bodyA=self.robot, physicsClientId=c))
        for other in (self.structure, self.floor):
            points += p.getClosestPoints(self.robot, other, margin, linkIndexA=-1,
                                         physicsClientId=c)  # fmt: skip
        pad = self.hull_margin
        for pt in points:
            # the distance between the URDF's bodies: Bullet's, without its padding of hulls
            d = (
                float(pt[8])
                + pad.get(pt[3], 0.0)
                + (pad.get(pt[4], 0.0) if pt[2] == self.robot else 0.0)
            )
            if d > margin:
                continue
            a = self.link_names.get(pt[3])
            if pt[2] == self.structure or pt[2] == self.floor:
                kind = "structure" if pt[2] == self.structure else "floor"
                if kind == "floor" and a in floor_exempt:
                    continue
                out.append((kind, a, kind, d))
            elif pt[2] == self.robot:
                b = self.link_names.get(pt[4])
                if a is None or b is None or a == b:
                    continue
                key = tuple(sorted((a, b)))
                if key in pairs:
                    out.append(("self", key[0], key[1], d))
        best = {}
        for kind, a, b, d in out:  # one record per link pair, the deepest
            k = (kind, a, b)
            best[k] = min(best.get(k, d), d)
        return [(k[0], k[1], k[2], d) for k, d in sorted(best.items())]
