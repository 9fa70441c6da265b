"""The checker's collision re-check of every recorded configuration (check ``collision``).

Independent of the planner's python-fcl path (:mod:`optcover.robot.collision`): the robot is
rebuilt from the URDF as shipped with Pinocchio (``buildModelFromUrdf``, and
``buildGeomFromUrdf`` with the plan's package dirs: meshes load through assimp, not trimesh, and
each is taken as its convex hull, the robot's collision body as the planner defines it), and for
each viewpoint whose ``ik.ok`` is true, at its recorded ``q`` and base pose:

* self-collision: ``pinocchio.computeCollisions`` (coal) over every pair of collision geometries
  except those the plan's robot says do not count: pairs on one rigid body (links joined by fixed
  or locked joints), pairs on two rigid bodies joined by one free joint, the SRDF's
  ``disable_collisions`` (``pinocchio.removeCollisionPairs``) and ``ignore_collision_pairs``;
* the structure: coal between each geometry and a BVH of the mesh's triangles (zero-area faces
  and slivers dropped, as the planner drops them), and a
  generalised winding number (numpy) for a geometry lying inside a closed body of the
  structure, which no surface test sees;
* the floor: coal between each geometry not on the base's rigid body and the half-space z < 0;
* the locked joints sit at the values ``robot.locked_joints`` records.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .kinematics import pinocchio_configuration
from .parse import resolve_path
from .report import CheckResult, Tally, skip_result

NAME = "collision"
FLOOR_TOL = 1e-6  # m: a geometry may dip this far below z = 0
LOCKED_TOL = 1e-6  # rad or m (cos/sin for continuous joints)
WINDING_INSIDE = 0.5  # |winding number| above this: inside a closed body
SLIVER_RATIO = 1e-5  # a face whose height is below this x its longest edge is no obstacle


def robot_keys(robot: dict, t: Tally, plan_dir):
    """(package dirs, locked {name: value}, srdf path or None, ignored pairs) or None."""
    dirs = robot.get("package_dirs", [])
    locked = robot.get("locked_joints", {})
    srdf = robot.get("srdf")
    pairs = robot.get("ignore_collision_pairs", [])
    if not isinstance(dirs, list) or not all(isinstance(d, str) for d in dirs):
        t.fail(f"robot.package_dirs must be a list of paths, got {dirs!r}")
        return None
    if not isinstance(locked, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in locked.values()
    ):
        t.fail(f"robot.locked_joints must map joint names to numbers, got {locked!r}")
        return None
    if srdf is not None and not isinstance(srdf, str):
        t.fail(f"robot.srdf must be a path or null, got {srdf!r}")
        return None
    if not isinstance(pairs, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) for n in p) for p in pairs
    ):
        t.fail(f"robot.ignore_collision_pairs must be [[link, link], ...], got {pairs!r}")
        return None
    srdf_path = None if srdf is None else resolve_path(srdf, plan_dir)
    if srdf_path is not None and not srdf_path.is_file():
        t.fail(f"robot.srdf not found: {srdf_path}")
        return None
    ignored = {tuple(sorted(p)) for p in pairs}
    return [str(resolve_path(d, plan_dir)) for d in dirs], locked, srdf_path, ignored


def _rigid_bodies(model, locked_ids: set[int]) -> np.ndarray:
    """For each joint, the nearest joint at or above it that is not locked (0: the base)."""
    body = np.zeros(model.njoints, dtype=np.int64)
    for j in range(1, model.njoints):  # parents come before children
        body[j] = body[int(model.parents[j])] if j in locked_ids else j
    return body


def _collision_pairs(model, geom, body: np.ndarray, ignored, srdf: Path | None):
    import pinocchio as pin

    from ..robot.urdf import captured_stderr

    parent_body = [-1] + [int(body[model.parents[j]]) for j in range(1, model.njoints)]
    objects = list(geom.geometryObjects)
    links = [model.frames[o.parentFrame].name for o in objects]
    bodies = [int(body[o.parentJoint]) for o in objects]
    for a in range(len(objects)):
        for b in range(a + 1, len(objects)):
            ba, bb = bodies[a], bodies[b]
            if ba == bb or parent_body[ba] == bb or parent_body[bb] == ba:
                continue
            if tuple(sorted((links[a], links[b]))) in ignored:
                continue
            geom.addCollisionPair(pin.CollisionPair(a, b))
    if srdf is not None:
        with captured_stderr():
            pin.removeCollisionPairs(model, geom, str(srdf))
    return links, bodies


def solid_triangles(tri: np.ndarray) -> np.ndarray:
    """The faces that are obstacles: not of zero area, not slivers (height below
    :data:`SLIVER_RATIO` x the longest edge; the planner drops them from the structure too)."""
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    height = np.divide(area2, edges, out=np.zeros(len(tri)), where=edges > 0)
    diagonal = float(np.linalg.norm(np.ptp(tri.reshape(-1, 3), axis=0))) if len(tri) else 0.0
    return tri[(height > SLIVER_RATIO * edges) & (height > 1e-9 * max(diagonal, 1e-12))]


def _structure_bvh(tri: np.ndarray):
    import coal

    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(tri), 3 * len(tri))
    bvh.addVertices(np.ascontiguousarray(tri.reshape(-1, 3), dtype=float))
    bvh.addTriangles(np.arange(3 * len(tri), dtype=np.int64).reshape(-1, 3))
    bvh.endModel()
    return bvh


def _closed_bodies(tri: np.ndarray) -> list[np.ndarray]:
    """Triangles (k, 3, 3) of each watertight connected component of the mesh."""
    import trimesh

    mesh = trimesh.Trimesh(
        vertices=tri.reshape(-1, 3), faces=np.arange(3 * len(tri)).reshape(-1, 3), process=True
    )
    return [np.asarray(b.triangles) for b in mesh.split(only_watertight=True)]


def winding_numbers(points: np.ndarray, triangles: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """Generalised winding numbers of ``points`` (n, 3) about a closed triangle mesh (f, 3, 3).

    About 1 (or -1 if the faces are wound inwards) inside, 0 outside; the solid angle of each
    triangle by Van Oosterom and Strackee's formula, summed over 4 pi.

    Returns
    -------
    ndarray, shape (n,)
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.zeros(len(points))
    per = max(1, chunk // max(1, len(triangles)))
    for s in range(0, len(points), per):
        p = points[s : s + per]
        a = triangles[None, :, 0] - p[:, None]
        b = triangles[None, :, 1] - p[:, None]
        c = triangles[None, :, 2] - p[:, None]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ijk,ijk->ij", a, b) * lc
            + np.einsum("ijk,ijk->ij", b, c) * la
            + np.einsum("ijk,ijk->ij", c, a) * lb
        )
        out[s : s + per] = np.arctan2(det, den).sum(axis=1) / (2 * math.pi)
    return out


def _point_in(geometry, M) -> np.ndarray:
    """A point of a coal geometry placed at the SE3 ``M``: a mesh's or a hull's first vertex,
    else the shape's centre."""
    vertices = getattr(geometry, "vertices", None) or getattr(geometry, "points", None)
    if callable(vertices):
        v = np.asarray(vertices(), dtype=float)
        if len(v):
            return M.rotation @ v[0] + M.translation
    return np.array(M.translation, dtype=float)


def _as_hulls(geom) -> None:
    """Replace each mesh of the freshly built geometry model by its convex hull (coal, qhull):
    the robot's collision body of a mesh link is its hull, as the planner takes it
    (:func:`optcover.robot.urdf.convex_hull`); a flat mesh, which has no hull, stays."""
    import coal

    for obj in geom.geometryObjects:
        mesh = obj.geometry
        if not isinstance(mesh, coal.BVHModelBase):
            continue
        try:  # qhull ("Qt": triangulated facets); buildConvexRepresentation would take the
            # mesh's points as they are, whose neighbour graph misleads GJK on a concave mesh
            mesh.buildConvexHull(True, "Qt")
        except Exception:  # qhull refuses a flat point set
            continue
        if mesh.convex is not None and mesh.convex.num_points >= 4:
            obj.geometry = mesh.convex


class RobotCollisionChecker:
    """The robot of a plan rebuilt with Pinocchio and coal, to re-check configurations.

    Parameters
    ----------
    urdf : Path
        The URDF as shipped.
    package_dirs : list of str
    locked : dict
        Locked joint name -> value (radians or metres; continuous joints as angles).
    srdf : Path or None
    ignored : set of (str, str)
        Link pairs (sorted names) whose collisions do not count.
    triangles : (f, 3, 3) float or None, metres
        The structure (None: self-collision and the floor only); zero-area faces and slivers
        are dropped (:func:`solid_triangles`).

    Raises
    ------
    ValueError
        Pinocchio cannot load the robot, or a locked joint is not in it (one-line message).
    """

    def __init__(self, urdf: Path, package_dirs, locked: dict, srdf, ignored, triangles=None):
        import coal
        import pinocchio as pin

        from ..robot.urdf import captured_stderr, error_lines

        with captured_stderr() as err:
            try:
                model = pin.buildModelFromUrdf(str(urdf))
                geom = pin.buildGeomFromUrdf(
                    model, str(urdf), pin.COLLISION, package_dirs=list(package_dirs)
                )
            except Exception as exc:  # pinocchio raises ValueError / RuntimeError
                failure = " ".join(str(exc).split())
            else:
                failure = None
        if failure is not None:
            messages = "; ".join(error_lines(err.text)) or failure
            raise ValueError(f"pinocchio cannot load {urdf.name}: {messages}")
        unknown = sorted(n for n in locked if not model.existJointName(n))
        if unknown:
            raise ValueError(
                f"robot.locked_joints names {unknown[0]!r}, not a joint of {urdf.name}"
            )
        _as_hulls(geom)
        self.model, self.geom, self.locked = model, geom, dict(locked)
        body = _rigid_bodies(model, {int(model.getJointId(n)) for n in locked})
        self.links, self.bodies = _collision_pairs(model, geom, body, ignored, srdf)
        self.data, self.gdata = model.createData(), pin.GeometryData(geom)
        if triangles is not None:
            triangles = solid_triangles(np.asarray(triangles, dtype=float))
        self.structure = None if triangles is None else _structure_bvh(triangles)
        self.closed = [] if triangles is None else _closed_bodies(triangles)
        self._floor = coal.Halfspace(np.array([0.0, 0.0, 1.0]), -FLOOR_TOL)

    @property
    def n_pairs(self) -> int:
        return len(self.geom.collisionPairs)

    def contacts(self, q: np.ndarray, base_xy, yaw: float) -> list[str]:
        """What the robot at configuration ``q`` (of the full model) and base pose touches.

        Returns
        -------
        list of str
            ``"a with b"`` (self-collision), ``"a below the floor"``, ``"a with the structure"``,
            ``"a inside the structure"``, or a locked joint off its value; empty when clear.
        """
        import coal
        import pinocchio as pin

        off = _locked_off(self.model, q, self.locked)
        if off:
            return [off]
        model, geom, gdata, links = self.model, self.geom, self.gdata, self.links
        c, s = math.cos(yaw), math.sin(yaw)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        base = pin.SE3(rz, np.array([base_xy[0], base_xy[1], 0.0]))
        pin.updateGeometryPlacements(model, self.data, geom, gdata, q)
        pin.computeCollisions(geom, gdata, False)
        contacts = []
        for k in range(self.n_pairs):
            if gdata.collisionResults[k].isCollision():
                pair = geom.collisionPairs[k]
                contacts.append(f"{links[pair.first]} with {links[pair.second]}")
        identity, request = coal.Transform3s(), coal.CollisionRequest()
        points = []
        for k, o in enumerate(geom.geometryObjects):
            M = base * gdata.oMg[k]
            T = coal.Transform3s(M.rotation, M.translation)
            if self.bodies[k] != 0 and coal.collide(
                o.geometry, T, self._floor, identity, request, coal.CollisionResult()
            ):
                contacts.append(f"{links[k]} below the floor")
            if self.structure is not None and coal.collide(
                o.geometry, T, self.structure, identity, request, coal.CollisionResult()
            ):
                contacts.append(f"{links[k]} with the structure")
            points.append(_point_in(o.geometry, M))
        pts = np.array(points).reshape(-1, 3)
        for body_tri in self.closed:
            flat = body_tri.reshape(-1, 3)
            near = np.flatnonzero(np.all((pts >= flat.min(axis=0)) & (pts <= flat.max(axis=0)), 1))
            if near.size:
                w = winding_numbers(pts[near], body_tri)
                contacts.extend(
                    f"{links[int(k)]} inside the structure"
                    for k in near[np.abs(w) > WINDING_INSIDE]
                )
        return contacts


def check_collision(
    p, robot: dict | None, tri: np.ndarray | None, plan_dir, files=None
) -> CheckResult:
    """The ``collision`` check of :func:`optcover.check.check_plan` (see the module docstring).

    Parameters
    ----------
    p : optcover.check_parse._Plan
        The parsed plan.
    robot : dict or None
        ``plan["robot"]`` as read (for ``package_dirs``, ``locked_joints``, ``srdf``,
        ``ignore_collision_pairs``; all optional).
    tri : (f, 3, 3) float or None
        The structure's triangles as the checker loaded them (None: no structure test).
    plan_dir : Path or None
        Folder of relative paths.
    files : optcover.robot.refs.ResolvedRobot or None
        The plan's robot files found here: when the plan records them, the URDF, SRDF and package
        dirs are those found and verified here, else the recorded paths.
    """
    if p.vps is None:
        return skip_result(NAME, "needs valid viewpoints (see format)")
    solved = [i for i, e in enumerate(p.vps["ik"]) if e is not None and e["ok"]]
    if not solved:
        return skip_result(NAME, "no viewpoint carries ik with ok true")
    if p.robot is None or p.bases is None or not isinstance(robot, dict):
        return skip_result(NAME, "needs valid robot and bases (see format)")
    if p.robot.urdf is None:
        return skip_result(NAME, "robot.urdf is null (see ik_fk)")
    portable = files is not None and files.recorded
    if portable and (
        files.paths.get("urdf") is None
        or (robot.get("files", {}).get("srdf") is not None and files.paths.get("srdf") is None)
    ):
        return skip_result(NAME, "the plan's URDF or SRDF is missing or changed (see robot_files)")
    t = Tally(NAME)
    if portable:  # the files found here, not this machine's reading of recorded paths
        srdf = files.paths.get("srdf")
        robot = dict(robot, package_dirs=[str(d) for d in files.package_dirs])
        robot["srdf"] = None if srdf is None else str(srdf)
    keys = robot_keys(robot, t, plan_dir)
    urdf = files.paths["urdf"] if portable else resolve_path(p.robot.urdf, plan_dir)
    if keys is None or not t.check(urdf.is_file(), f"robot.urdf not found: {urdf}"):
        return t.result()
    try:
        checker = RobotCollisionChecker(urdf, *keys, triangles=tri)
    except ValueError as exc:
        t.fail(str(exc))
        return t.result()
    nb = len(p.bases["pos"])
    for i in solved:
        b = int(p.vps["base"][i])
        q = pinocchio_configuration(checker.model, np.asarray(p.vps["ik"][i]["q"], dtype=float))
        if not 0 <= b < nb or q is None:
            t.check(False, f"viewpoint {i}: no valid base or q (see ik_fk)")
            continue
        contacts = checker.contacts(q, p.bases["pos"][b], float(p.bases["yaw"][b]))
        t.check(
            not contacts,
            lambda i=i, c=contacts: f"viewpoint {i}: {', '.join(sorted(set(c))[:3])}",
        )
    t.notes.append(
        f"{len(checker.links)} geometries, {checker.n_pairs} self-collision pairs"
        + (f", {len(checker.closed)} closed bodies" if tri is not None else ", no structure mesh")
    )
    return t.result()


def _locked_off(model, q: np.ndarray, locked: dict) -> str:
    """'' if every locked joint of ``q`` is at its value, else what is off."""
    for name, value in locked.items():
        joint = model.joints[model.getJointId(name)]
        iq = joint.idx_q
        if joint.nq == 2:
            want = np.array([math.cos(value), math.sin(value)])
        elif joint.nq == 1:
            want = np.array([value])
        else:
            return f"locked joint {name!r} has {joint.nq} coordinates"
        got = q[iq : iq + joint.nq]
        if np.max(np.abs(got - want)) > LOCKED_TOL:
            return f"locked joint {name!r} at {np.round(got, 6).tolist()}, robot.locked_joints says {value}"
    return ""
