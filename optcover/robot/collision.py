"""Collision checks of the robot with python-fcl: against the structure, itself and the floor.

Robot links are fcl primitives or BVH meshes (the convex hulls of the URDF's link meshes,
:func:`optcover.robot.urdf.convex_hull`); the structure is one fcl BVH. fcl compares surfaces
only, so a link inside a closed body of the structure is found by a point-in-mesh test; a piece of
structure wholly inside a robot link's mesh (no surfaces crossing) is not found.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MeshError, RobotError
from ..structure.inside import InsideQuery
from ..structure.reduce import covering_copy
from ..structure.surface import closed_bodies
from .checks import as_configuration, as_scalar, check_model
from .frames import base_transform
from .urdf import LinkShape

if TYPE_CHECKING:  # annotations only: the model checks its home pose with this module
    from .model import RobotModel

logger = logging.getLogger(__name__)

#: A mesh shape grows by a cube of half-side ``margin`` (:meth:`RobotModel.fcl_objects`): its
#: corners reach ``sqrt(3) margin`` out.
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True, eq=False)
class Structure:
    """A structure mesh prepared for collision checks (see :func:`structure_bvh`).

    Attributes
    ----------
    mesh : trimesh.Trimesh
    bvh : fcl.BVHModel
    object : fcl.CollisionObject
        The BVH at the identity pose.
    closed_bodies : tuple of trimesh.Trimesh
        The closed bodies of the mesh (:func:`optcover.structure.surface.closed_bodies`: watertight
        components enclosing a volume): a robot part inside one of them collides, although its
        surface touches none.
    bounds : ndarray, shape (2, 3)
        Axis-aligned bounding box of the mesh (min, max corners).
    inside : InsideQuery
        Whether points lie inside one of :attr:`closed_bodies` (the answers remembered).
    copy : CoveringCopy
        What the BVH holds (:func:`~optcover.structure.reduce.covering_copy`): the mesh itself
        (``copy.deviation`` 0), or above ``max_faces`` a coarser copy within ``copy.deviation``
        of every point of it. Every test against the BVH inflates the robot by the deviation (a
        shape farther than it from the copy misses the mesh), every distance from the BVH is
        lowered by it: the answers err towards collision.
    """

    mesh: Any
    bvh: Any
    object: Any
    closed_bodies: tuple = field(default_factory=tuple)
    bounds: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    inside: InsideQuery = field(default_factory=lambda: InsideQuery(()))
    copy: Any = None

    def __post_init__(self):
        if tuple(self.inside.bodies) != tuple(self.closed_bodies):  # one query per body set
            object.__setattr__(self, "inside", InsideQuery(self.closed_bodies))

    @property
    def deviation(self) -> float:
        """Metres by which every test against the BVH inflates the robot (:attr:`copy`)."""
        return float(self.copy.deviation)


def structure_bvh(mesh, max_faces: int | None = None, bodies=None) -> Structure:
    """Build the fcl BVH of a structure mesh once, for :func:`in_collision`.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The structure, in world coordinates (metres).
    max_faces : int or None
        Above this many faces, the BVH holds a coarser copy of the mesh within a measured
        distance of it (:attr:`Structure.deviation`; python-fcl takes about 490 bytes a face);
        None: always the mesh itself. The closed bodies are always the mesh's own, never the
        copy's.
    bodies : tuple of trimesh.Trimesh, optional
        The mesh's closed bodies when already known
        (:attr:`optcover.structure.surface.Surface.closed_bodies` of the surface ``mesh`` is made
        from): finding them again costs as much as the load's own search (17 s on the 4 M-face
        bunny, which has none). None: :func:`~optcover.structure.surface.closed_bodies` of ``mesh``.

    Raises
    ------
    MeshError
        Not a mesh, no faces, or non-finite vertices.
    """
    import fcl
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"structure must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise MeshError("structure mesh has no faces")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if not np.all(np.isfinite(vertices)):
        raise MeshError("structure mesh has non-finite vertices")
    copy = covering_copy(vertices, mesh.faces, max_faces)
    bvh = fcl.BVHModel()
    bvh.beginModel(len(copy.vertices), len(copy.faces))
    bvh.addSubModel(copy.vertices, copy.faces)
    bvh.endModel()
    obj = fcl.CollisionObject(bvh, fcl.Transform())
    # the one definition of a closed body (structure/surface.py)
    bodies = closed_bodies(mesh) if bodies is None else tuple(bodies)
    logger.debug("structure: %d faces, %d closed bodies", len(mesh.faces), len(bodies))
    return Structure(
        mesh=mesh,
        bvh=bvh,
        object=obj,
        closed_bodies=bodies,
        bounds=np.array(mesh.bounds, dtype=float),
        inside=InsideQuery(bodies),
        copy=copy,
    )


@dataclass(frozen=True)
class CollisionReport:
    """Answer of :func:`in_collision` and :func:`base_in_collision`.

    Attributes
    ----------
    collides : bool
    links : tuple of str
        Links in contact with anything (sorted, unique).
    contacts : tuple of (str, str)
        ``(link, what)`` with ``what`` one of ``"structure"`` (surfaces touch),
        ``"inside structure"`` (the link lies in a closed body), ``"floor"`` or another link's
        name (self-collision; such a pair is listed in both orders).
    min_distance : float or None, metres
        Smallest distance between the robot, its shapes inflated by the margin, and the
        structure (a lower bound of it when the structure's BVH is a coarser copy,
        :attr:`Structure.deviation`), if asked for and nothing collides; None otherwise.
    """

    collides: bool
    links: tuple[str, ...]
    contacts: tuple[tuple[str, str], ...]
    min_distance: float | None = None


def shape_transforms(model: RobotModel, q: np.ndarray, T_base: np.ndarray) -> list[np.ndarray]:
    import pinocchio as pin

    pin.framesForwardKinematics(model.model, model.data, q)
    out = []
    for s in model.shapes:
        M = model.data.oMf[s.frame_id]
        T = np.eye(4)
        T[:3, :3] = M.rotation
        T[:3, 3] = M.translation
        out.append(T_base @ T @ s.origin)
    return out


def _min_z(s: LinkShape, T: np.ndarray, margin: float) -> float:
    R, c = T[:3, :3], T[:3, 3]
    if s.kind == "box":
        return float(c[2] - 0.5 * np.abs(R[2]) @ (np.asarray(s.size) + 2 * margin))
    if s.kind == "cylinder":
        r, h = s.size[0] + margin, s.size[1] + 2 * margin
        az = abs(R[2, 2])
        return float(c[2] - 0.5 * h * az - r * math.sqrt(max(0.0, 1 - az * az)))
    if s.kind == "sphere":
        return float(c[2] - s.size[0] - margin)
    # a mesh inflated by the margin is its sum with a cube (RobotModel.fcl_objects): its lowest
    # corner is margin * (|R[2, 0]| + |R[2, 1]| + |R[2, 2]|) below its lowest vertex
    return float(np.min(s.vertices @ R[2] + c[2]) - margin * np.abs(R[2]).sum())


def _check(
    model: RobotModel,
    transforms: list[np.ndarray],
    indices: list[int],
    structure: Structure | None,
    margin: float,
    floor: bool,
    self_collision: bool,
    distance: bool,
    links=None,
    deferred: list | None = None,
) -> CollisionReport:
    """The checks of :func:`in_collision` at given shape transforms. With ``deferred`` (a
    list), the closed-body containment is not tested here: ``(link, point)`` of each part it
    would test is appended to it (the caller tests them all at once)."""
    import fcl

    contacts: list[tuple[str, str]] = []
    # against the structure's BVH, the shapes grow by its copy's deviation too
    deviation = structure.deviation if structure is not None else 0.0
    objs = model.fcl_objects(margin + deviation)
    for i in indices:
        T = transforms[i]
        objs[i].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
    request = fcl.CollisionRequest()

    if floor:
        for i in indices:
            s = model.shapes[i]
            if s.joint != 0 and _min_z(s, transforms[i], margin) < -1e-9:
                contacts.append((s.link, "floor"))

    if structure is not None:
        centres = np.array([transforms[i][:3, 3] for i in indices]).reshape(-1, 3)
        reach = model._radii[indices] + SQRT3 * (margin + deviation)  # a mesh grows by a cube
        lo, hi = structure.bounds
        # bounding spheres that miss the structure's box cannot touch it
        near = np.all((centres + reach[:, None] >= lo) & (centres - reach[:, None] <= hi), axis=1)
        free = []
        for k, i in enumerate(indices):
            if near[k] and fcl.collide(objs[i], structure.object, request, fcl.CollisionResult()):
                contacts.append((model.shapes[i].link, "structure"))
            else:
                free.append(i)
        # a convex part that crosses no surface is wholly inside or wholly outside each closed
        # body: one point of it decides
        if free and structure.closed_bodies:
            points = np.array(
                [
                    transforms[i][:3, 3]
                    if model.shapes[i].kind != "mesh"
                    else transforms[i][:3, :3] @ model.shapes[i].vertices[0] + transforms[i][:3, 3]
                    for i in free
                ]
            )
            if deferred is not None:
                deferred.extend((model.shapes[i].link, p) for i, p in zip(free, points))
            else:
                inside = structure.inside(points)
                for i in np.asarray(free)[inside]:
                    contacts.append((model.shapes[int(i)].link, "inside structure"))

    if self_collision and len(model._pair_index):
        exact = model.fcl_solids()  # a link inside another's hull collides
        if exact is not objs:  # else placed above (primitives only, no margin)
            for i in indices:
                T = transforms[i]
                exact[i].setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        chosen = np.zeros(len(model.shapes), dtype=bool)
        chosen[indices] = True
        a, b = model._pair_index[:, 0], model._pair_index[:, 1]
        all_centres = np.array([T[:3, 3] for T in transforms])
        gap = (
            np.linalg.norm(all_centres[a] - all_centres[b], axis=1)
            - model._radii[a]
            - model._radii[b]
        )
        wanted = chosen[a] & chosen[b] & (gap <= 0)
        if links is not None:  # only pairs with at least one of these links
            mine = np.array([sh.link in links for sh in model.shapes], dtype=bool)
            wanted &= mine[a] | mine[b]
        for k in np.flatnonzero(wanted):
            i, j = int(a[k]), int(b[k])
            if fcl.collide(exact[i], exact[j], request, fcl.CollisionResult()) > 0:
                contacts.append((model.shapes[i].link, model.shapes[j].link))
                contacts.append((model.shapes[j].link, model.shapes[i].link))

    unique = tuple(dict.fromkeys(contacts))
    links = tuple(sorted({c[0] for c in unique}))
    min_distance = None
    if distance and structure is not None and not unique:
        min_distance = min(
            float(
                fcl.distance(objs[i], structure.object, fcl.DistanceRequest(), fcl.DistanceResult())
            )
            for i in indices
        )
    return CollisionReport(
        collides=bool(unique), links=links, contacts=unique, min_distance=min_distance
    )


def _structure_arg(structure) -> Structure | None:
    if structure is None or isinstance(structure, Structure):
        return structure
    raise RobotError(
        f"structure must be a Structure (structure_bvh(mesh)) or None, got {type(structure).__name__}"
    )


def _margin(margin) -> float:
    margin = as_scalar("margin", margin)
    if margin < 0:
        raise RobotError(f"margin must be >= 0, got {margin}")
    return margin


def in_collision(
    model: RobotModel,
    q,
    base_xy,
    yaw,
    structure: Structure | None = None,
    margin: float = 0.0,
    self_collision: bool = True,
    distance: bool = False,
    links=None,
) -> CollisionReport:
    """Check the whole robot at a configuration and base pose.

    Checks, in order: links below the floor (z < 0; links fixed to the base are exempt), link
    primitives against the structure's surfaces (fcl), link primitives lying inside a closed
    body of the structure (fcl sees surfaces only), and the arm against itself and the base
    (pairs :attr:`RobotModel.self_collision_pairs`: links at a joint, links fixed together and
    the spec's ignored pairs are skipped). A mesh link is its convex hull: against the structure
    its surface (and its containment in a closed body apart), against other links a solid.

    Parameters
    ----------
    model : RobotModel
    q : array_like, shape (nq,)
    base_xy : array_like, shape (2,), metres
    yaw : float, radians
    structure : Structure or None
        From :func:`structure_bvh`; None checks the floor and self-collision only.
    margin : float, metres
        Clearance demanded from the structure and the floor (primitives are inflated by it);
        self-collision uses the exact primitives.
    self_collision : bool
    distance : bool
        Also compute the smallest robot-structure distance when nothing collides (about
        1 ms per link on large meshes).
    links : collection of str or None
        Check only these links (against the structure, the floor and every other link); None:
        all.

    Returns
    -------
    CollisionReport
    """
    check_model(model)
    q = as_configuration(model, q)
    T = base_transform(base_xy, yaw)
    structure = _structure_arg(structure)
    margin = _margin(margin)
    transforms = shape_transforms(model, q, T)
    indices = list(range(len(model.shapes)))
    if links is not None:
        links = frozenset(links)
        # every shape takes part in self-collision pairs; only the links' face the rest
        report = _check(
            model, transforms, indices, None, margin, floor=False,
            self_collision=bool(self_collision), distance=False, links=links,
        )  # fmt: skip
        own = [i for i in indices if model.shapes[i].link in links]
        rest = _check(
            model, transforms, own, structure, margin, floor=True, self_collision=False,
            distance=bool(distance),
        )  # fmt: skip
        contacts = tuple(dict.fromkeys(report.contacts + rest.contacts))
        return CollisionReport(
            collides=bool(contacts), links=tuple(sorted({c[0] for c in contacts})),
            contacts=contacts, min_distance=rest.min_distance if not contacts else None,
        )  # fmt: skip
    return _check(
        model,
        transforms,
        indices,
        structure,
        margin,
        floor=True,
        self_collision=bool(self_collision),
        distance=bool(distance),
    )


def base_in_collision(
    model: RobotModel,
    base_xy,
    yaw,
    structure: Structure,
    margin: float = 0.0,
    distance: bool = False,
) -> CollisionReport:
    """Check the base alone (the links fixed to the root: body, wheels, arm pedestal, and
    links behind locked joints only).

    Parameters are as for :func:`in_collision`; the arm's configuration does not matter.
    """
    check_model(model)
    T = base_transform(base_xy, yaw)
    structure = _structure_arg(structure)
    margin = _margin(margin)
    transforms = shape_transforms(model, model.home, T)
    indices = [i for i, s in enumerate(model.shapes) if s.joint == 0]
    return _check(
        model,
        transforms,
        indices,
        structure,
        margin,
        floor=False,
        self_collision=False,
        distance=bool(distance),
    )


def in_collision_at_poses(
    model: RobotModel,
    q,
    poses,
    structure: Structure | None = None,
    margin: float = 0.0,
) -> CollisionReport:
    """Check one configuration from several base poses at once (a parking tolerance's corners).

    The floor and the robot's own links do not depend on the base's planar pose: they are checked
    once (at ``poses[0]``, with the structure as :func:`in_collision` does); the structure is
    then checked from every other pose, with forward kinematics computed once. Collides when it
    collides from any pose.

    Parameters
    ----------
    model : RobotModel
    q : array_like, shape (nq,)
    poses : array_like, shape (p, 3)
        ``x, y`` (m) and ``yaw`` (rad) of each base pose; ``poses[0]`` first.
    structure, margin :
        As for :func:`in_collision`.

    Returns
    -------
    CollisionReport
        Of a pose that collides: the first whose surfaces, floor or own links touch, else the
        first with a part inside a closed body (all of them free: of ``poses[0]``).
    """
    check_model(model)
    q = as_configuration(model, q)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    structure = _structure_arg(structure)
    margin = _margin(margin)
    local = shape_transforms(model, q, np.eye(4))
    everything = list(range(len(model.shapes)))
    first = None
    deferred: list = []  # the closed-body containment of every pose, tested at once
    owner: list = []
    for k, (x, y, yaw) in enumerate(poses):
        T = base_transform([x, y], yaw)
        transforms = [T @ L for L in local]
        n = len(deferred)
        report = _check(
            model, transforms, everything, structure, margin,
            floor=k == 0, self_collision=k == 0, distance=False, deferred=deferred,
        )  # fmt: skip
        owner.extend([k] * (len(deferred) - n))
        if report.collides:
            return report
        if first is None:
            first = report
        if structure is None:
            break
    if deferred:
        inside = structure.inside(np.array([p for _, p in deferred]))
        if inside.any():
            k = owner[int(np.flatnonzero(inside)[0])]
            contacts = tuple(
                dict.fromkeys(
                    (link, "inside structure")
                    for (link, _), o, i in zip(deferred, owner, inside)
                    if i and o == k
                )
            )
            return CollisionReport(
                collides=True, links=tuple(sorted({c[0] for c in contacts})), contacts=contacts,
                min_distance=None,
            )  # fmt: skip
    return first
