"""Independent re-verification of a plan file (``optcover.plan/2``, or ``/1``).

The checker trusts nothing the planner computed: it reloads the mesh from the file the plan names,
recomputes every claimed ``sees`` pair under the recorded sensor model with its own ray test (a
vectorised Möller–Trumbore segment test behind a numpy bounding-volume hierarchy; it shares no code
with the planner's Embree path in :mod:`optcover.visibility`), recounts the coverage, and re-derives
reach, base clearance and, when the plan records joint angles, the camera pose by Pinocchio forward
kinematics (:mod:`optcover.check_kinematics`) and the robot's collisions with itself, the structure
and the floor (coal, in :mod:`optcover.check_collision`). The floor (z = 0) is opaque: a claimed
sight line that passes below it fails, and the structure's floor faces (when the plan dropped its
ground) and what lies below the floor are no obstacle to a base.

Every check is named and reports how many items it checked, how many failed and the first few
failures (:class:`CheckResult`). A check whose inputs are missing or malformed is *skipped* (never a
failure by itself: the ``format`` or ``mesh`` check that found the problem fails instead).
The plan is parsed by :mod:`optcover.check_parse`; the results are those of
:mod:`optcover.check_report`; the segment test, the floor faces and the structure's footprint are in
:mod:`optcover.check_geometry`.

Tolerances (module constants): range and reach 1e-6 m, angles 1e-3 degrees, unit vectors 1e-6,
occlusion and point-on-face ``1e-4 x`` the mesh's bounding-box diagonal, forward kinematics 1 mm and
1 degree, ``area_fraction`` 1e-6, a base's recorded ``clearance_m`` 1 mm, a sequential base's
``margin`` 1e-6 m, recorded IK errors 1e-5 m and 1e-3 degrees.

What plan.json states about the world, and where it is checked:

- re-checked: ``mesh`` (``sha256``, ``n_faces``, ``ground``: checks ``mesh``, ``ground``);
  ``points`` (on their faces, unit normals); every ``sees`` pair (range, field of view, incidence,
  occlusion, floor); ``coverage`` (counts, ``area_fraction``); ``bases[i].clearance_m`` (measured
  again against the structure's footprint, ``base_clearance``) and the base's distance to it
  (``>= robot.radius``); reach (``robot.arm_reach``) and a sequential base's ``margin``
  (``arm_reach`` less its farthest viewpoint from the shoulder, ``reach``); ``ik``: ``q`` by
  forward kinematics and joint limits, its recorded ``position_error_m`` and ``angle_error_deg``
  (``ik_fk``), ``ok`` against ``sees`` and ``collision_free`` (``ik_claims``), collisions at ``q``
  (``collision``); the robot's files by content (``robot_files``); ``cover``, ``objective``,
  ``mission`` and ``route`` numbers (``claims``); ``sensor``, ``robot``, ``seed``, ``strategy``,
  ``objective`` settings against ``options`` (``options``, :mod:`optcover.check.consistency`).
- informational (statements about the run, or re-derivable only by planning again): the joint
  pipeline's ``bases[i].margin`` (a capability-map probe) and ``refine`` figures; ``objective``'s
  ``lower_bound`` beyond ``0 <= bound <= value`` (it holds for the candidate pool, which the plan
  does not hold); ``uncoverable_reason``; ``mesh.watertight``, ``mesh.below_floor``,
  ``mesh.point_spacing_m``; ``verification`` counts and its ``collision_body`` (the planner's
  collision model; ``collision`` re-checks against every face); ``stats`` counts;
  ``timings_s``; ``route.complete`` and the legs' clearance from the structure (the roadmap's,
  not re-measured); the machine paths ``mesh.path``, ``robot.urdf``, ``robot.spec``,
  ``robot.package_dirs``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from .claims import check_claims
from .collision import check_collision
from .consistency import check_options
from .geometry import SegmentTester, angle_deg, floor_faces, structure_footprint
from .inputs import check_mesh, check_robot_files, mesh_file_for
from .kinematics import check_ik_claims, check_ik_fk
from .mission import check_mission
from .parse import ParsedPlan, load_plan, parse_plan, require_plan
from .report import MAX_EXAMPLES, CheckReport, CheckResult, Tally, skip_result

log = logging.getLogger(__name__)

#: Names of the checks, in the order they are run and reported.
CHECK_NAMES = (
    "format",
    "mesh",
    "ground",
    "unit_vectors",
    "points_on_faces",
    "sees_range",
    "sees_fov",
    "sees_incidence",
    "sees_occlusion",
    "sees_floor",
    "coverage",
    "base_refs",
    "robot_files",
    "reach",
    "base_clearance",
    "ik_claims",
    "ik_fk",
    "collision",
    "mission_continuity",
    "mission_limits",
    "mission_collision",
    "mission_tolerance",
    "mission_times",
    "claims",
    "options",
)

RANGE_EPS = 1e-6  # m, on d_min / d_max
ANGLE_EPS_DEG = 1e-3  # degrees, on fov_deg / 2 and incidence_deg
UNIT_EPS = 1e-6  # | |u| - 1 |
REL_LENGTH_TOL = 1e-4  # x bounding-box diagonal: occlusion and point-on-face tolerance
REACH_EPS = 1e-6  # m
CLEARANCE_EPS = 1e-6  # m
CLEARANCE_CLAIM_TOL = 1e-3  # m: a base's recorded clearance_m against the distance measured
MARGIN_EPS = 1e-6  # m: a sequential base's recorded reach margin against the one recomputed
#: Base statuses of the joint pipeline, whose ``margin`` is a capability-map probe (informational).
JOINT_BASE_STATUSES = ("GRID_CELL", "REFINED")
AREA_FRACTION_EPS = 1e-6


# --------------------------------------------------------------------------------------------
# the checks


def _check_ground(p: ParsedPlan, tri) -> tuple[CheckResult, np.ndarray | None]:
    """The plan's ground claim recounted (:func:`floor_faces`); no point on a floor face it dropped.

    Returns the result and the mask of faces that are ground (None when none were dropped).
    """
    if p.ground is None:
        return skip_result("ground", "the plan records no ground handling (mesh.ground)"), None
    if tri is None:
        return skip_result("ground", "needs the mesh (see mesh)"), None
    t = Tally("ground")
    claim = p.ground
    if not claim["dropped"]:
        t.check(claim["faces"] == 0, f"ground handling was off, yet {claim['faces']} faces dropped")
        t.notes.append("ground handling off: every face is structure")
        return t.result(), None
    mask = floor_faces(tri)
    area = (
        0.5
        * np.linalg.norm(
            np.cross(tri[mask, 1] - tri[mask, 0], tri[mask, 2] - tri[mask, 0]), axis=1
        ).sum()
    )
    t.check(
        int(mask.sum()) == claim["faces"],
        f"{int(mask.sum())} faces lie on the floor facing up, the plan says {claim['faces']}",
    )
    t.check(
        abs(area - claim["area_m2"]) <= 1e-6 * max(area, 1.0),
        f"the floor faces cover {area:.6g} m^2, the plan says {claim['area_m2']:.6g}",
    )
    if p.points is not None:
        face = p.points["face"]
        valid = (face >= 0) & (face < len(tri))
        on = np.flatnonzero(valid & mask[np.where(valid, face, 0)])
        t.bulk(len(face), on, lambda i: f"point {i} lies on face {face[i]}, a floor face (ground)")
    t.notes.append(f"{int(mask.sum())} floor faces, {area:.4g} m^2")
    return t.result(), mask


def _check_floor(p: ParsedPlan, tol: float) -> CheckResult:
    """No claimed sight line passes below the floor (z = 0): both its ends lie above it."""
    if p.vps is None or p.points is None:
        return skip_result("sees_floor", "needs valid viewpoints and points (see format)")
    t = Tally("sees_floor")
    tol = max(tol, 1e-6)
    vp, pt = _sees_pairs(p)
    cam_z = p.vps["pos"][vp, 2]
    pt_z = p.points["pos"][pt, 2]
    bad = np.flatnonzero((cam_z < -tol) | (pt_z < -tol))

    def describe(i: int) -> str:
        where = f"viewpoint {vp[i]} -> point {pt[i]}"
        if pt_z[i] < -tol:
            return f"{where}: the point lies {-pt_z[i]:.4g} m below the floor (z = 0)"
        return f"{where}: the camera stands {-cam_z[i]:.4g} m below the floor (z = 0)"

    t.bulk(len(vp), bad, describe)
    t.notes.append(f"tolerance {tol:.2g} m")
    return t.result()


def _check_unit_vectors(p: ParsedPlan) -> CheckResult:
    if p.vps is None and p.points is None:
        return skip_result("unit_vectors", "needs valid viewpoints or points (see format)")
    t = Tally("unit_vectors")
    if p.vps is not None:
        norm = np.linalg.norm(p.vps["dir"], axis=1)
        bad = np.flatnonzero(np.abs(norm - 1) > UNIT_EPS)
        t.bulk(len(norm), bad, lambda i: f"viewpoint {i}: |direction| = {norm[i]:.9g}")
    if p.points is not None:
        norm_n = np.linalg.norm(p.points["nrm"], axis=1)
        bad = np.flatnonzero(np.abs(norm_n - 1) > UNIT_EPS)
        t.bulk(len(norm_n), bad, lambda i: f"point {i}: |normal| = {norm_n[i]:.9g}")
    return t.result()


def _check_points_on_faces(p: ParsedPlan, tri, tol) -> CheckResult:
    if p.points is None:
        return skip_result("points_on_faces", "needs valid points (see format)")
    if tri is None:
        return skip_result("points_on_faces", "needs the mesh (see mesh)")
    import trimesh

    t = Tally("points_on_faces")
    pos, face = p.points["pos"], p.points["face"]
    inside = (face >= 0) & (face < len(tri))
    for i in np.flatnonzero(~inside)[:MAX_EXAMPLES]:
        t.examples.append(f"point {i}: face {face[i]} does not exist ({len(tri)} faces)")
    dist = np.full(len(pos), np.inf)
    if inside.any():
        closest = trimesh.triangles.closest_point(tri[face[inside]], pos[inside])
        dist[inside] = np.linalg.norm(closest - pos[inside], axis=1)
    bad = np.flatnonzero(inside & ~(dist <= tol))  # NaN (degenerate face) fails
    t.n_failed += int((~inside).sum())
    t.bulk(len(pos), bad, lambda i: f"point {i}: {dist[i]:.3g} m from its face {face[i]}")
    t.notes.append(f"tolerance {tol:.2g} m")
    return t.result()


def _sees_pairs(p: ParsedPlan) -> tuple[np.ndarray, np.ndarray]:
    counts = [len(s) for s in p.vps["sees"]]
    vp = np.repeat(np.arange(len(counts)), counts)
    pt = np.concatenate(p.vps["sees"]) if counts else np.zeros(0, dtype=np.int64)
    return vp.astype(np.int64), pt.astype(np.int64)


def _check_visibility(p: ParsedPlan, tri, tol) -> list[CheckResult]:
    names = ("sees_range", "sees_fov", "sees_incidence", "sees_occlusion")
    if p.vps is None or p.points is None or p.sensor is None:
        return [
            skip_result(n, "needs valid viewpoints, points and sensor (see format)") for n in names
        ]
    s = p.sensor
    vp, pt = _sees_pairs(p)
    k = len(vp)
    cam = p.vps["pos"][vp]
    target = p.points["pos"][pt]
    vec = target - cam
    d = np.linalg.norm(vec, axis=1)

    def pair(i: int) -> str:
        return f"viewpoint {vp[i]} -> point {pt[i]}"

    out = []
    t = Tally("sees_range")
    bad = np.flatnonzero((d < s.d_min - RANGE_EPS) | (d > s.d_max + RANGE_EPS))
    t.bulk(k, bad, lambda i: f"{pair(i)}: d = {d[i]:.6g} m outside [{s.d_min:g}, {s.d_max:g}]")
    out.append(t.result())

    t = Tally("sees_fov")
    fov = angle_deg(p.vps["dir"][vp], vec)
    bad = np.flatnonzero(fov > s.fov_deg / 2 + ANGLE_EPS_DEG)
    t.bulk(k, bad, lambda i: f"{pair(i)}: {fov[i]:.4g} deg off axis > {s.fov_deg / 2:g}")
    out.append(t.result())

    t = Tally("sees_incidence")
    inc = angle_deg(p.points["nrm"][pt], -vec)
    bad = np.flatnonzero(inc > s.incidence_deg + ANGLE_EPS_DEG)
    t.bulk(k, bad, lambda i: f"{pair(i)}: incidence {inc[i]:.4g} deg > {s.incidence_deg:g}")
    out.append(t.result())

    if tri is None:
        out.append(skip_result("sees_occlusion", "needs the mesh (see mesh)"))
        return out
    t = Tally("sees_occlusion")
    start = time.perf_counter()
    tester = SegmentTester(tri)
    face = np.full(k, -1, dtype=np.int64)
    hit_t = np.full(k, np.inf)
    chunk = 20_000
    for a in range(0, k, chunk):
        f, h = tester.first_blocker(cam[a : a + chunk], target[a : a + chunk], tol)
        face[a : a + chunk] = f
        hit_t[a : a + chunk] = h
    elapsed = time.perf_counter() - start
    log.info("occlusion: %d segments against %d faces in %.2f s", k, len(tri), elapsed)
    bad = np.flatnonzero(face >= 0)
    t.bulk(
        k,
        bad,
        lambda i: f"{pair(i)}: blocked by face {face[i]} at {hit_t[i]:.4g} m of {d[i]:.4g} m",
    )
    t.notes.append(f"tolerance {tol:.2g} m, {elapsed:.2f} s")
    out.append(t.result())
    return out


def _check_coverage(p: ParsedPlan) -> CheckResult:
    if p.coverage is None or p.points is None or p.vps is None:
        return skip_result("coverage", "needs valid coverage, points and viewpoints (see format)")
    t = Tally("coverage")
    c = p.coverage
    n = len(p.points["pos"])
    _, pt = _sees_pairs(p)
    seen = np.unique(pt)
    unc = c["uncoverable"]
    t.check(c["n_points"] == n, f"coverage.n_points = {c['n_points']}, the plan has {n} points")
    t.check(
        c["covered"] == len(seen),
        f"coverage.covered = {c['covered']}, the viewpoints see {len(seen)} distinct points",
    )
    t.check(
        c["covered"] + c["n_uncoverable"] == c["n_points"],
        f"covered {c['covered']} + uncoverable {c['n_uncoverable']} != n_points {c['n_points']}",
    )
    both = np.intersect1d(seen, unc)
    t.check(
        len(both) == 0,
        lambda: f"{len(both)} points are both seen and uncoverable, e.g. {both[:5].tolist()}",
    )
    area = p.points["area"]
    total = float(area.sum())
    if t.check(total > 0, "the points' total area is 0: area_fraction is undefined"):
        frac = float(area[seen].sum()) / total
        t.check(
            abs(frac - c["area_fraction"]) <= AREA_FRACTION_EPS,
            f"coverage.area_fraction = {c['area_fraction']:.9g}, recomputed {frac:.9g}",
        )
    return t.result()


def _check_base_refs(p: ParsedPlan) -> CheckResult:
    if p.vps is None or p.bases is None:
        return skip_result("base_refs", "needs valid viewpoints and bases (see format)")
    t = Tally("base_refs")
    nb = len(p.bases["pos"])
    members = [set(v.tolist()) for v in p.bases["vps"]]
    for i, b in enumerate(p.vps["base"].tolist()):
        if not 0 <= b < nb:
            t.check(False, f"viewpoint {i}: base {b} does not exist ({nb} bases)")
        else:
            t.check(i in members[b], f"viewpoint {i}: base {b}, but bases[{b}] does not list it")
    for k, idx in enumerate(p.bases["vps"]):
        for i in idx.tolist():
            t.check(
                p.vps["base"][i] == k,
                f"bases[{k}] lists viewpoint {i}, whose base is {p.vps['base'][i]}",
            )
    return t.result()


def _check_reach(p: ParsedPlan) -> CheckResult:
    if p.vps is None or p.bases is None or p.robot is None:
        return skip_result("reach", "needs valid viewpoints, bases and robot (see format)")
    r = p.robot
    if r.arm_reach is None:
        return skip_result(
            "reach", "no arm_reach limit: the arm's reach is its capability map, proven by FK of q"
        )
    t = Tally("reach")
    base = p.vps["base"]
    nb = len(p.bases["pos"])
    valid = (base >= 0) & (base < nb)
    shoulder = np.zeros((len(base), 3))
    shoulder[valid, :2] = p.bases["pos"][base[valid]]
    shoulder[:, 2] = r.arm_base_height
    dist = np.linalg.norm(p.vps["pos"] - shoulder, axis=1)
    dist[~valid] = np.inf
    bad = np.flatnonzero(dist > r.arm_reach + REACH_EPS)

    def describe(i: int) -> str:
        if not valid[i]:
            return f"viewpoint {i}: no valid base ({base[i]})"
        return f"viewpoint {i}: {dist[i]:.4g} m from the shoulder of base {base[i]} > reach {r.arm_reach:g}"

    t.bulk(len(base), bad, describe)
    # a reach-sphere base's margin: arm_reach - the farthest of its viewpoints from its shoulder
    margin = p.bases["margin"]
    status = p.bases["status"]
    for k, idx in enumerate(p.bases["vps"]):
        if status[k] in JOINT_BASE_STATUSES or not np.isfinite(margin[k]) or len(idx) == 0:
            continue  # the joint pipeline's margin is a capability-map probe: informational
        want = r.arm_reach - float(dist[idx].max())
        t.check(
            abs(margin[k] - want) <= MARGIN_EPS,
            lambda k=k, w=want: f"base {k}: margin {margin[k]:.6g} m, recomputed {w:.6g} m",
        )
    return t.result()


def _check_base_clearance(p: ParsedPlan, tri, ground=None) -> CheckResult:
    if p.bases is None or p.robot is None:
        return skip_result("base_clearance", "needs valid bases and robot (see format)")
    if tri is None:
        return skip_result("base_clearance", "needs the mesh (see mesh)")
    import shapely

    t = Tally("base_clearance")
    r = p.robot
    xy = p.bases["pos"]
    keep = np.arange(len(tri)) if ground is None else np.flatnonzero(~ground)
    geoms, faces = structure_footprint(tri[keep], r.body_height)
    faces = np.where(faces >= 0, keep[np.maximum(faces, 0)], -1)
    if ground is not None and ground.any():
        t.notes.append(f"{int(ground.sum())} floor faces (ground) are no obstacle")
    claimed = p.bases["clearance"]
    if len(geoms) == 0:
        t.n_checked += len(xy)
        t.notes.append(f"no part of the structure lies below body_height {r.body_height:g} m")
        bad = np.flatnonzero(np.isfinite(claimed))
        t.bulk(0, bad, lambda k: f"base {k}: clearance_m {claimed[k]:.4g} m, yet no footprint")
        return t.result()
    tree = shapely.STRtree(geoms)
    (src, hit), dist = tree.query_nearest(
        shapely.points(xy), return_distance=True, all_matches=False
    )
    best = np.full(len(xy), np.inf)
    near = np.full(len(xy), -1)
    best[src] = dist
    near[src] = faces[hit]
    bad = np.flatnonzero(best < r.radius - CLEARANCE_EPS)
    t.bulk(
        len(xy),
        bad,
        lambda k: (
            f"base {k} at ({xy[k, 0]:.4g}, {xy[k, 1]:.4g}): {best[k]:.4g} m from the "
            f"footprint ({f'face {near[k]}' if near[k] >= 0 else 'a section at the floor'}) "
            f"< radius {r.radius:g}"
        ),
    )
    # the recorded clearance_m is a fact about the world: it must be the distance measured here
    stated = np.flatnonzero(np.isfinite(claimed))
    off = stated[~(np.abs(claimed[stated] - best[stated]) <= CLEARANCE_CLAIM_TOL)]
    t.bulk(
        len(stated),
        off,
        lambda k: f"base {k}: clearance_m {claimed[k]:.6g} m, measured {best[k]:.6g} m",
    )
    return t.result()


# --------------------------------------------------------------------------------------------
# entry point


def check_plan(
    plan: dict | str | Path,
    mesh_path: str | Path | None = None,
    *,
    plan_path: str | Path | None = None,
) -> CheckReport:
    """Re-verify a plan from scratch.

    Parameters
    ----------
    plan : dict, str or Path
        The plan, or the path of its JSON file.
    mesh_path : str, Path or None
        Mesh file to use instead of ``plan["mesh"]["path"]`` (relative to the current directory).
    plan_path : str, Path or None
        Where the plan came from, when ``plan`` is a dict: relative mesh and URDF paths are looked
        up in its folder first, then in the current directory. Defaults to ``plan`` itself when
        that is a path.

    Returns
    -------
    CheckReport
        One :class:`CheckResult` per name in :data:`CHECK_NAMES`.

    Raises
    ------
    PlanFormatError
        The file is unreadable or not JSON, or the document is not an optcover plan
        (not an object, no ``format`` key, another format).
    MeshError
        There is no mesh file to check against: ``mesh_path`` or the plan's mesh is missing (or
        not a regular file), or the plan was made from a mesh in memory and none is given.
        Everything else is a failed check.
    """
    if isinstance(plan, (str, Path)):
        plan_path = plan if plan_path is None else plan_path
        plan = load_plan(plan)
    else:
        require_plan(plan, str(plan_path) if plan_path is not None else "the plan")
    plan_dir = Path(plan_path).expanduser().resolve().parent if plan_path is not None else None

    fmt = Tally("format")
    parsed = parse_plan(plan, fmt)
    results = {"format": fmt.result()}
    mesh_file = mesh_file_for(parsed, mesh_path, plan_dir)
    results["mesh"], tri, used_mesh = check_mesh(parsed, mesh_file, mesh_path is not None)
    tol = 0.0
    if tri is not None:
        extent = tri.reshape(-1, 3)
        tol = REL_LENGTH_TOL * float(np.linalg.norm(extent.max(axis=0) - extent.min(axis=0)))
    results["ground"], ground = _check_ground(parsed, tri)
    results["unit_vectors"] = _check_unit_vectors(parsed)
    results["points_on_faces"] = _check_points_on_faces(parsed, tri, tol)
    for r in _check_visibility(parsed, tri, tol):
        results[r.name] = r
    results["sees_floor"] = _check_floor(parsed, tol)
    results["coverage"] = _check_coverage(parsed)
    results["base_refs"] = _check_base_refs(parsed)
    results["reach"] = _check_reach(parsed)
    results["base_clearance"] = _check_base_clearance(parsed, tri, ground)
    results["ik_claims"] = check_ik_claims(parsed)
    results["robot_files"], files = check_robot_files(plan.get("robot"), plan_dir)
    results["ik_fk"] = check_ik_fk(parsed, plan_dir, files)
    results["collision"] = check_collision(parsed, plan.get("robot"), tri, plan_dir, files)
    for r in check_mission(plan, tri, plan_dir):
        results[r.name] = r
    results["claims"] = check_claims(plan)
    results["options"] = check_options(plan)
    checks = tuple(results[n] for n in CHECK_NAMES)
    return CheckReport(
        ok=all(c.ok for c in checks),
        checks=checks,
        plan_path=None if plan_path is None else str(plan_path),
        mesh_path=used_mesh,
    )
