"""``optcover robot check``: is a robot config right, before it plans anything?

:func:`check` loads the robot of a :class:`RobotSpec` and reports, in one :class:`RobotReport`:

* **body** (fast): the radius and body height the collision geometry gives
  (:func:`optcover.robot.body.body_geometry`); a TOML ``radius`` below the extent of a body link,
  or a ``body_height`` below its top, is an error naming the link and its extent; a locked link
  (behind a locked joint: the head, another arm) outside the radius is an error naming it;
* **optical axis** (fast): where it points relative to the flange (along the last arm joint's
  origin -> camera direction: outward, or back into the robot: a warning), and whether the ray
  from the camera along it meets the robot's own links within ``d_max`` at ``home`` (the arm's
  working pose and the IK's first seed; a folded drive pose may well face the robot, and no
  image is taken in it): a warning naming the link;
* **self-collision survey**: ``survey_samples`` random configurations within limits (seeded),
  the TOML's ``ignore_collision_pairs`` not applied (the SRDF's are): link pairs in contact in
  more than ``survey_share`` of them are listed with the share (TIAGo's arm_1_link against its
  torso column: about 30 %); pairs in contact in at least ``construction_share`` (by
  construction) that the TOML does not ignore are warnings, with a suggested
  ``ignore_collision_pairs`` line. Nothing is applied silently;
* **capability map**: the map of the spec's ``[reach]`` options (built or from the cache), its
  occupancy, its convergence (the occupied cells of a map of half the samples, against this
  one's: growth above ``map_growth`` is a warning, "sparse"), and its IK agreement: the share of
  ``ik_samples`` random map-positive poses that IK reaches without collision;
* **IK**: success and collision-free shares on ``ik_samples`` random reachable targets (camera
  poses of random configurations), as ``experiments/bench_ik.py`` measures.

Exit status of the command: 0 clean, 1 with warnings, 2 with errors (:attr:`RobotReport.status`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ..config.constraints import Boolean, Integer, Number, option, validate
from ..errors import RobotError
from ..reach.build import AUTO_GROWTH
from .body import BodyGeometry, body_geometry

logger = logging.getLogger(__name__)

__all__ = ["RobotCheckOptions", "RobotReport", "check"]

_TOL = 1e-3  # metres: a TOML value within this of the geometry agrees


@dataclass(frozen=True)
class RobotCheckOptions:
    """Options of :func:`check`.

    Attributes
    ----------
    fast : bool
        Body and optical axis only (what ``optcover plan`` runs).
    survey_samples : int
        Random configurations of the self-collision survey.
    survey_share : float
        A pair in contact in more than this share of them is listed.
    construction_share : float
        A pair in contact in at least this share is in contact by construction: an
        ``ignore_collision_pairs`` line is suggested.
    ik_samples : int
        Random targets of the IK measure, and map-positive poses of the map's IK agreement.
    map_growth : float
        Growth of the occupied cells from half the samples to all of them above which the map
        is reported sparse (not converged).
    map_agreement : float
        Share of map-positive poses IK must reach without collision; below it: a warning.
    d_max : float, metres
        Farthest viewing distance: the optical axis' ray is checked this far.
    capability_map : bool
        Build the capability map and report its convergence and IK agreement (the slow part;
        off: body, axis, survey and IK only).
    seed : int
    """

    fast: bool = option(False, Boolean())
    survey_samples: int = option(300, Integer(1, 1_000_000))
    survey_share: float = option(0.2, Number(0, 1))
    construction_share: float = option(0.95, Number(0, 1))
    ik_samples: int = option(100, Integer(0, 100_000))
    map_growth: float = option(AUTO_GROWTH, Number(0))
    map_agreement: float = option(0.9, Number(0, 1))
    d_max: float = option(2.0, Number(0, low_open=True))
    capability_map: bool = option(True, Boolean())
    seed: int = option(0, Integer(0))


@dataclass
class RobotReport:
    """What :func:`check` found.

    Attributes
    ----------
    spec : RobotSpec
        The spec checked (automatic locks chosen, derived values filled in).
    body : BodyGeometry
    errors, warnings, notes : list of str
        One line each.
    axis : dict
        ``outward`` (bool), ``angle_deg`` (between the optical axis and the last joint's
        origin -> camera direction), ``hits`` (link the axis' ray meets within d_max, or None),
        ``hit_distance_m``.
    survey : dict
        ``samples``, ``pairs`` ([{"links": [a, b], "share": s, "ignored": bool}], share above
        ``survey_share``), ``suggest`` (the ``ignore_collision_pairs`` line, or "").
    capmap : dict
        ``samples``, ``occupied_fraction``, ``occupied_cells``, ``half_cells``, ``growth``,
        ``ik_agreement``, ``key``.
    ik : dict
        ``targets``, ``success``, ``collision_free`` (shares).
    """

    spec: object
    body: BodyGeometry
    errors: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    axis: dict = field(default_factory=dict)
    survey: dict = field(default_factory=dict)
    capmap: dict = field(default_factory=dict)
    ik: dict = field(default_factory=dict)

    @property
    def status(self) -> int:
        """0 clean, 1 warnings, 2 errors (the command's exit code)."""
        return 2 if self.errors else 1 if self.warnings else 0

    def format(self) -> str:
        """The report as text, for people."""
        lines = [f"robot {self.spec.source or self.spec.urdf}"]
        lines += [f"  {n}" for n in self.notes]
        lines += [f"  error: {e}" for e in self.errors]
        lines += [f"  warning: {w}" for w in self.warnings]
        verdict = ("clean", "warnings", "errors")[self.status]
        lines.append(f"  => {verdict}")
        return "\n".join(lines)


def check(spec, options: RobotCheckOptions | None = None, capmap_cache=None) -> RobotReport:
    """Check a robot config (see the module docstring).

    Parameters
    ----------
    spec : RobotSpec
        As :func:`optcover.robot.load_robot_spec` returns it.
    options : RobotCheckOptions or None
    capmap_cache : str or Path or None
        The capability maps' cache folder (None: the default).

    Raises
    ------
    RobotError
        The robot cannot be loaded at all.
    """
    from .model import RobotModel

    options = options or RobotCheckOptions()
    validate(options, prefix="RobotCheckOptions.")
    robot = RobotModel.from_spec(spec, check_home=False)  # the poses' faults are reported
    body = body_geometry(robot)
    report = RobotReport(spec=spec, body=body)
    _body(report, spec, body)
    for pose_check in (robot.check_home, robot.check_drive_pose):
        try:
            pose_check(str(spec.source or spec.urdf))
        except RobotError as exc:
            report.errors.append(str(exc))
    _axis(report, robot, options)
    if options.fast:
        return report
    _survey(report, spec, options)
    if options.capability_map:
        _capmap(report, robot, options, capmap_cache)
    _ik(report, robot, options)
    return report


# --------------------------------------------------------------------------------------------
# the body


def _body(report: RobotReport, spec, body: BodyGeometry) -> None:
    from .derive import derived_body_height, derived_notes, derived_radius

    report.notes += derived_notes(spec)
    widest = f" ({body.widest})" if body.widest else ""
    highest = f" ({body.highest})" if body.highest else ""
    report.notes.append(
        f"geometry: body reaches {body.radius:.3f} m from the centre{widest}, top at "
        f"{body.body_height:.3f} m{highest}; derived radius {derived_radius(body.radius):g}, "
        f"body_height {derived_body_height(body.body_height):g}"
    )
    for e in body.links:
        if e.radius <= spec.radius + _TOL:
            continue
        rides = f", on {', '.join(e.rides)} over its range" if e.rides else ""
        if e.locked:
            report.errors.append(
                f"locked link {e.link} reaches {e.radius:.3f} m from the base centre, outside "
                f"radius {spec.radius:g}{rides}: lock its joints at values that fold it in, or "
                'say locked_joints = "auto"'
            )
        else:
            report.errors.append(
                f"radius {spec.radius:g} is below the extent of link {e.link}: {e.radius:.3f} m"
                f"{rides}; set radius >= {derived_radius(e.radius):g} (or leave it out)"
            )
    above = [e for e in body.links if e.top > spec.body_height + _TOL]
    for e in sorted(above, key=lambda e: -e.top)[:5]:
        rides = f" (on {', '.join(e.rides)} at its top)" if e.rides else ""
        report.errors.append(
            f"body_height {spec.body_height:g} is below the top of link {e.link}: "
            f"{e.top:.3f} m{rides}; set body_height >= {derived_body_height(e.top):g} (or leave "
            "it out)"
        )
    if len(above) > 5:
        report.errors.append(f"... and {len(above) - 5} more links above body_height")


# --------------------------------------------------------------------------------------------
# the optical axis


def drive_configuration(robot) -> np.ndarray:
    """The arm's drive pose: the spec's ``drive_pose`` if it has one, else ``home``."""
    values = getattr(robot.spec, "drive_pose", None)
    if values is None:
        return np.array(robot.home)
    by_name = dict(zip(robot.spec.arm_joints, values, strict=True))
    return robot.configuration([by_name[n] for n in robot.joint_names])


def _transforms(robot, q) -> list[np.ndarray]:
    import pinocchio as pin

    pin.framesForwardKinematics(robot.model, robot.data, q)
    out = []
    for s in robot.shapes:
        M = robot.data.oMf[s.frame_id]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = M.rotation, M.translation
        out.append(T @ s.origin)
    return out


def _axis(report: RobotReport, robot, options: RobotCheckOptions) -> None:
    import fcl
    import pinocchio as pin

    from .occlusion import OWN_RADIUS, START, sight_line

    q = np.array(robot.home)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    cam = robot.data.oMf[robot.camera_frame_id]
    p = np.array(cam.translation)
    a = robot.axis_sign * np.array(cam.rotation)[:, robot.axis_index]
    last = robot.model.njoints - 1
    flange = np.array(robot.data.oMi[last].translation)
    out = p - flange
    if np.linalg.norm(out) < 1e-6:  # camera on the last joint's origin: its axis
        out = np.array(robot.data.oMi[last].rotation)[:, 2]
    angle = math.degrees(math.acos(np.clip(a @ out / np.linalg.norm(out), -1, 1)))
    joint = robot.joint_names[-1]
    report.axis = {
        "outward": angle < 90.0,
        "angle_deg": angle,
        "hits": None,
        "hit_distance_m": None,
    }
    report.notes.append(
        f"optical axis {robot.spec.optical_axis} of {robot.spec.camera_frame}: "
        f"{angle:.0f} deg from the {joint} -> camera direction "
        f"({'outward' if angle < 90 else 'into the robot'})"
    )
    if angle >= 90.0:
        report.warnings.append(
            f"optical axis {robot.spec.optical_axis} of {robot.spec.camera_frame} points into the "
            f"flange ({angle:.0f} deg from the {joint} -> camera direction, outward is < 90): "
            "the camera would look back at the arm; check the axis against the URDF"
        )
    # the ray from just ahead of the camera, as a thin cylinder
    ray = sight_line(p + START * a, p + options.d_max * a)
    own = {robot.spec.camera_frame}
    cam_joint = int(robot.model.frames[robot.camera_frame_id].parentJoint)
    objs = robot.fcl_objects(0.0)
    best = None
    for s, T, obj in zip(robot.shapes, _transforms(robot, q), objs, strict=True):
        if s.link in own or s.joint == cam_joint and np.linalg.norm(T[:3, 3] - p) < OWN_RADIUS:
            continue
        obj.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        if fcl.collide(ray, obj, fcl.CollisionRequest(), fcl.CollisionResult()):
            d = float(np.linalg.norm(T[:3, 3] - p))
            if best is None or d < best[1]:
                best = (s.link, d)
    if best is not None:
        report.axis["hits"], report.axis["hit_distance_m"] = best
        report.warnings.append(
            f"the optical axis of {robot.spec.camera_frame} looks into the robot's own link "
            f"{best[0]} (about {best[1]:.2f} m away, within d_max {options.d_max:g} m) at home"
        )


# --------------------------------------------------------------------------------------------
# self-collision survey, capability map, IK


def _survey(report: RobotReport, spec, options: RobotCheckOptions) -> None:
    from collections import Counter

    from .collision import in_collision
    from .model import RobotModel

    bare = RobotModel.from_spec(
        dataclasses.replace(spec, ignore_collision_pairs=()), check_home=False
    )
    rng = np.random.default_rng(options.seed)
    n = options.survey_samples
    tally: Counter = Counter()
    for _ in range(n):
        q = bare.random_configuration(rng)
        contacts = in_collision(bare, q, [0.0, 0.0], 0.0).contacts
        tally.update({tuple(sorted((a, b))) for a, b in contacts if b != "floor"})
    ignored = set(spec.ignore_collision_pairs)
    pairs, suggest = [], []
    for pair, k in sorted(tally.items(), key=lambda kv: (-kv[1], kv[0])):
        share = k / n
        if share <= options.survey_share:
            continue
        pairs.append({"links": list(pair), "share": share, "ignored": pair in ignored})
        if pair in ignored:
            report.notes.append(
                f"self-collision: {pair[0]} / {pair[1]} in {100 * share:.0f} % of {n} random "
                "configurations (ignored by the TOML)"
            )
            continue
        by_construction = share >= options.construction_share
        line = (
            f"self-collision: {pair[0]} / {pair[1]} in contact in {100 * share:.0f} % of {n} "
            "random configurations"
        )
        if by_construction:  # never free: the pair's shapes overlap whatever the joints do
            report.warnings.append(f"{line} (by construction: see the suggested ignore line)")
            suggest.append(pair)
        else:  # an arm folding onto itself or the base: IK and the verifier handle it
            report.notes.append(line)
    line = ""
    if suggest:
        line = (
            "ignore_collision_pairs = ["
            + ", ".join(f'["{a}", "{b}"]' for a, b in sorted(set(suggest) | ignored))
            + "]"
        )
        report.notes.append(f"suggested (not applied): {line}")
    report.survey = {"samples": n, "pairs": pairs, "suggest": line}


def _capmap(report: RobotReport, robot, options: RobotCheckOptions, cache) -> None:
    from ..config.stages import CapabilityMapOptions
    from ..reach.build import capability_map

    map_options = CapabilityMapOptions(**dict(robot.spec.reach))
    cmap = capability_map(robot, map_options, cache_dir=cache)
    samples = cmap.options.samples  # "auto": the count it chose
    cells = int(cmap.occupancy.sum())
    if cmap.auto is not None:  # its build measured the growth (of the eroded map, as here)
        growth, half_cells = cmap.auto["growth"], None
    else:
        half = capability_map(
            robot, dataclasses.replace(map_options, samples=max(1, samples // 2)),
            cache_dir=cache,
        )  # fmt: skip
        half_cells = int(half.occupancy.sum())
        growth = (cells - half_cells) / max(half_cells, 1)
    agreement = _map_agreement(robot, cmap, options) if options.ik_samples else None
    report.capmap = {
        "samples": samples,
        "auto": map_options.samples == "auto",
        "key": cmap.key,
        "occupied_fraction": cmap.occupied_fraction,
        "occupied_cells": cells,
        "half_cells": half_cells,
        "growth": growth,
        "ik_agreement": agreement,
    }
    chosen = " (chosen by samples = auto)" if map_options.samples == "auto" else ""
    report.notes.append(
        f"capability map: {samples} samples{chosen}, {cells} cells occupied "
        f"({100 * cmap.occupied_fraction:.2f} %), +{100 * growth:.1f} % over half the samples"
        + (
            ""
            if agreement is None
            else f"; IK reaches {100 * agreement:.0f} % of map-positive poses"
        )
    )
    if growth > options.map_growth:
        report.warnings.append(
            f"capability map sparse: doubling its samples to {samples} still grew the "
            f"occupied cells by {100 * growth:.1f} % (converged: < {100 * options.map_growth:g} %); "
            f"set [reach] samples = {2 * samples} or more"
        )
    if agreement is not None and agreement < options.map_agreement:
        report.warnings.append(
            f"capability map: IK reaches only {100 * agreement:.0f} % of {options.ik_samples} "
            f"map-positive poses without collision (< {100 * options.map_agreement:.0f} %); raise "
            "[reach] erode"
        )


def _map_agreement(robot, cmap, options: RobotCheckOptions) -> float:
    from .collision import in_collision
    from .ik import IKOptions, solve_ik

    rng = np.random.default_rng(options.seed + 1)
    positions, directions = cmap.sample_poses(rng, options.ik_samples)
    ok = 0
    for p, d in zip(positions, directions, strict=True):
        ik = solve_ik(
            robot, [0.0, 0.0], 0.0, p, d, rng, IKOptions(restarts=8),
            accept=lambda q: not in_collision(robot, q, [0.0, 0.0], 0.0).collides,
        )  # fmt: skip
        ok += bool(ik.ok) and not in_collision(robot, ik.q, [0.0, 0.0], 0.0).collides
    return ok / len(positions)


def _ik(report: RobotReport, robot, options: RobotCheckOptions) -> None:
    from .collision import in_collision
    from .ik import IKOptions, solve_ik
    from .kinematics import camera_pose

    if not options.ik_samples:
        return
    rng = np.random.default_rng(options.seed + 2)
    n, reached, free = options.ik_samples, 0, 0
    for _ in range(n):
        q = robot.random_configuration(rng)
        p, d = camera_pose(robot, q, [0.0, 0.0], 0.0)
        ik = solve_ik(robot, [0.0, 0.0], 0.0, p, d, rng, IKOptions(restarts=8))
        reached += bool(ik.ok)
        free += bool(ik.ok) and not in_collision(robot, ik.q, [0.0, 0.0], 0.0).collides
    report.ik = {"targets": n, "success": reached / n, "collision_free": free / n}
    report.notes.append(
        f"IK on {n} random reachable targets: {100 * reached / n:.0f} % reached, "
        f"{100 * free / n:.0f} % without collision"
    )


# --------------------------------------------------------------------------------------------
# the picture


def plot_robot(report: RobotReport, path) -> None:
    """A PNG of the robot at its drive pose: top and side views of its collision shapes (body
    grey, arm blue), the radius disc, the body height, the camera frame and its optical axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pinocchio as pin

    from .body import shape_points
    from .model import RobotModel

    robot = RobotModel.from_spec(report.spec, check_home=False)
    q = drive_configuration(robot)
    arm = set(report.body.arm_links)
    fig, (top, side) = plt.subplots(1, 2, figsize=(11, 5.5))
    for s, T in zip(robot.shapes, _transforms(robot, q), strict=True):
        pts, _ = shape_points(dataclasses.replace(s, origin=np.eye(4)))
        w = pts @ T[:3, :3].T + T[:3, 3]
        colour = "tab:blue" if s.link in arm else "0.55"
        top.scatter(w[:, 0], w[:, 1], s=1, c=colour)
        side.scatter(w[:, 0], w[:, 2], s=1, c=colour)
    spec = report.spec
    t = np.linspace(0, 2 * math.pi, 200)
    top.plot(
        spec.radius * np.cos(t),
        spec.radius * np.sin(t),
        "k--",
        lw=1,
        label=f"radius {spec.radius:g} m",
    )
    side.axhline(
        spec.body_height,
        color="tab:red",
        ls="--",
        lw=1,
        label=f"body_height {spec.body_height:g} m",
    )
    side.axhline(0.0, color="k", lw=0.8)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    cam = robot.data.oMf[robot.camera_frame_id]
    p, R = np.array(cam.translation), np.array(cam.rotation)
    a = robot.axis_sign * R[:, robot.axis_index]
    for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
        for k, c in enumerate(("r", "g", "b")):
            ax.plot([p[i], p[i] + 0.08 * R[i, k]], [p[j], p[j] + 0.08 * R[j, k]], c, lw=1.5)
        ax.annotate("", (p[i] + 0.5 * a[i], p[j] + 0.5 * a[j]), (p[i], p[j]),
                    arrowprops={"arrowstyle": "->", "color": "m", "lw": 2})  # fmt: skip
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    top.set_title("top (x, y), m")
    side.set_title(f"side (x, z), m; optical axis {spec.optical_axis} (magenta)")
    top.legend(loc="upper right", fontsize=8)
    side.legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{spec.source.name if spec.source else spec.urdf.name}: body grey, arm blue")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
