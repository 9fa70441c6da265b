"""The result of a planning run and its JSON form, ``plan.json`` (format ``optcover.plan/2``).

Keys and what they mean (a contract other tools re-check; units metres, angles in degrees unless a key
says radians):

- ``mesh``: ``path`` (absolute; null for an in-memory mesh: ``--config plan.json`` then needs the
  mesh given as MESH), ``n_faces`` (faces as trimesh loads the file), ``sha256`` of the file's bytes
  (null for an in-memory mesh; ``--config plan.json`` refuses a mesh of another sha256 unless
  ``--allow-changed-mesh``), ``scale`` applied to its
  vertices, ``watertight`` (of the structure planned: above the floor, without its ground),
  ``ground`` (faces on the floor plane facing up, dropped as a scanned ground: ``dropped`` (whether
  ground handling was on, option ``ground``), ``faces``, ``area_m2``) and ``below_floor`` (the mesh
  clipped at the floor z = 0: ``faces`` cut or removed, ``area_m2`` removed; nothing below the floor
  is seen) and ``point_spacing_m`` (null: one inspection point per face; a number: one per surface
  patch of that side, options ``point_spacing`` and ``max_points``).
- ``sensor``: ``d_min``, ``d_max``, ``incidence_deg``, ``fov_deg`` (full apex angle of the view cone),
  and only when set off their defaults ``image_width``, ``image_height`` (pixels) and
  ``max_mm_per_px`` (the resolution a point must be seen at, see ``SensorModel``).
- ``robot``: ``radius``, ``arm_reach``, ``arm_base_height``, ``body_height`` (the geometry every check
  uses), ``urdf``, ``camera_frame``, ``optical_axis``, ``spec`` (robot config TOML), and with a robot
  model (``RobotSpec.to_json``) ``package_dirs``, ``base_link``, ``arm_joints``, ``locked_joints``
  ({name: value}), ``srdf`` (null or a path: its ``disable_collisions`` pairs are not checked),
  ``ignore_collision_pairs`` ([[link, link], ...]), ``drive_pose``, ``max_acceleration`` (one value
  per arm joint, rad/s^2 or m/s^2), ``drive_speed`` (m/s), ``turn_rate`` (degrees/s) and ``files`` (added within format 2; older plans
  lack it and are read as before). ``spec``, ``urdf``, ``srdf`` and ``package_dirs`` are paths on the
  machine that planned (informational elsewhere); ``files`` is what readers resolve:
  ``{"spec", "urdf", "srdf"}``, each null or ``{"ref", "sha256", "portable"}``, ``ref`` being
  ``optcover-data://robots/NAME`` (a file of optcover's bundled data folder),
  ``package://NAME/rest`` (a file in one of the robot's package dirs, e.g.
  ``package://example-robot-data/robots/tiago_description/robots/tiago_no_hand.urdf``) or, with
  ``portable`` false, an absolute path; ``sha256`` is the file's content. ``optcover check`` and
  ``--config plan.json`` find the files through the package dirs found on the machine reading the
  plan and refuse (check: fail ``robot_files``) a file whose content changed
  (:mod:`optcover.robot.refs`).
- ``strategy``, ``seed``; ``cover``: the set cover's ``status`` (``OPTIMAL``, ``FEASIBLE``,
  ``TIME_LIMIT``), ``objective``, ``lower_bound`` (proven, over the candidates allowed in the last
  round), ``gap``, ``solver``, ``time_s``, ``n_candidates`` (the pool, including candidates the repair
  loop added) and ``n_candidates_allowed`` (those not dropped).
- ``points``: ``positions``, ``normals`` (unit), ``face`` (face index as trimesh loads the file),
  ``area`` (m^2 each point stands for); packed arrays (see below).
- ``viewpoints``, in execution order: ``position``, ``direction`` (unit optical axis), ``base`` (index
  into ``bases``), ``sees`` (every point visible from it under the sensor model, not only those it
  newly covers; a packed array), ``seed_point`` (the point whose view cone it was sampled in),
  ``candidate`` (its row in the visibility matrix), and when verified ``ik``: ``ok``, ``q``
  (configuration of the model
  ``pinocchio.buildModelFromUrdf(urdf)`` builds from the URDF as shipped: locked joints at
  their values, continuous joints as cos, sin), ``position_error_m``, ``angle_error_deg`` (by forward
  kinematics), ``collision_free``.
- ``bases``, in route order (``clearance_m`` is re-measured by ``optcover check``, as is the
  sequential pipeline's ``margin``; the joint pipeline's ``margin`` and the ``refine`` figures are
  informational): ``position`` [x, y], ``yaw`` (radians about z; the robot's root frame
  stands at (x, y, 0) turned by yaw), ``viewpoints`` (indices), ``margin`` (sequential pipeline:
  smallest ``arm_reach - distance`` from the shoulder to its viewpoints, m; joint pipeline: how far,
  in m, the base may stand off its position in any direction with the capability map still reaching
  every one of its viewpoints, probed every 1 cm up to 0.3 m, see :mod:`optcover.joint.refine`;
  NaN where the map does not reach them all), ``status`` (how it was placed: a cvxpy status,
  ``ROADMAP_NODE`` or ``VERIFIED_POSE`` in the sequential pipeline; ``GRID_CELL`` or ``REFINED``
  (moved off its cell by ``joint.refine``) in the joint one, with ``pose`` its index in the base
  grid and, when ``joint.refine`` ran, ``refine``: ``cell`` [x, y], ``moved_m``,
  ``clearance_before_m``, ``margin_before_m``, ``solver`` and, for a base kept on its cell,
  ``reason``), ``clearance_m`` (distance to the footprint).
- ``refine`` (joint pipeline): ``enabled``; when it ran, its ``options``, ``bases``, ``moved``,
  ``kept_because`` (counts by reason), ``moved_m``, ``clearance_before_m``, ``clearance_after_m``,
  ``margin_before_m``, ``margin_after_m`` (each ``min`` and ``mean``), ``mean_clearance_gain_m``,
  ``checks`` and ``checks_failed`` (re-verifications at trial positions) and ``time_s``.
- ``objective`` (joint pipeline): ``name`` (``time``, ``views`` or ``bases``), ``time_model``
  (``stop_s``, ``view_s``, ``drive_speed``), ``route`` (how the route enters: a second pass, not in
  the model's objective), ``model_view_cost`` and ``model_base_cost`` (the joint model's costs),
  ``value`` (the model's objective of the plan's views and bases, recomputed), ``solve_objective``
  (the last solve's, before repair and polish), ``time_limited_solves`` (solves the wall-clock
  ``time_limit`` stopped: above 0, the plan depends on the machine), ``lower_bound`` (proven, for
  covering the points the plan covers), ``gap`` (``(value -
  lower_bound) / value``: of the plan's own value), ``status`` (``OPTIMAL`` when ``value`` meets
  the bound, else ``FEASIBLE``, or ``TIME_LIMIT`` when the last solve stopped on its time limit;
  ``cover`` repeats ``value`` as its ``objective`` with the same status, bound and gap), and the bound's scope: ``scope`` ("candidate pool"),
  ``n_candidates``, ``n_candidates_sampled``, ``candidates_per_patch``, ``n_patches``,
  ``n_base_poses``, ``base_step_m``, ``pairs_forbidden``, ``pairs_set_aside``, ``holds_for`` (in
  words: the joint model over this pool and base grid, on the capability map, less the pairs that
  failed verification and those set aside as alike to them).
- ``mission`` (joint pipeline): the model's estimate ``time_s = stops_s + views_s + drive_s``:
  ``stop_s`` per base, ``view_s`` per viewpoint, the route's ``length_m / drive_speed``. With the
  executable mission (option ``mission.enabled``, :mod:`optcover.mission.record`) also:
  ``joint_names`` (the arm joints, the columns of every configuration below: one value per joint,
  radians or metres, continuous joints as angles), ``drive_pose`` (the arm's pose while driving),
  ``resolution_m`` (no point of the robot moves more between two collision checks of a motion),
  ``tolerance`` (``xy_m``, ``yaw_deg``: the parking tolerance every stop was verified to),
  ``stops`` (one per base, in route order), ``measured`` (seconds summed over the stops:
  ``drive_s``, ``turn_s``, ``arm_s``, ``capture_s``, ``settle_s``, ``total_s``),
  ``difference_s`` (``measured.total_s - time_s``), ``stage`` (what building it took:
  ``motions``, ``straight``, ``via``, ``planned``, ``detour``, ``checks``, ``checks_exact``,
  ``branches`` (IK branches per view), ``order_exact`` (stops ordered exactly),
  ``order_gap_max``, ``failed``, ``resolves``) and ``failed_pairs`` (pairs that failed in the
  mission and were solved around, by reason). Each stop: ``base`` (index into ``bases``),
  ``pose`` [x, y, yaw (rad)], ``views`` (viewpoint indices, in execution order), ``q`` (packed
  (k, nv): the executed configuration of each view, the one its ``ik.q`` holds), ``leg_m``,
  ``drive_s``, ``turn_s`` (the drive leg that brings the base here: the route's floor path at
  the robot's ``drive_speed``, turns in place at its ``turn_rate``; 0 for the first stop),
  ``arm_s`` (the motions' durations summed), ``capture_s`` (``mission.capture_s`` per view),
  ``settle_s``, ``total_s`` (their sum) and
  ``motions``: drive pose -> views -> drive pose (none at a stop without views), each ``start``,
  ``end`` (``"drive"`` or a viewpoint index), ``method`` (``straight``, ``via``, ``planned``, or
  ``detour``: two of these joined at the drive pose),
  ``path`` (packed (k, nv): waypoints joined by straight joint-space segments, each checked free
  from every pose of the tolerance at ``resolution_m``) and ``trajectory`` (``t`` (s, from 0),
  ``q``, ``qd`` (rad/s), ``qdd`` (rad/s^2), packed, on the path, within the URDF's velocity limits
  and the robot's ``max_acceleration``; ``duration_s``). Each base then records ``tolerance``.
  With ``time_model.calibrate`` (``--calibrate``, :mod:`optcover.joint.calibrate`) also
  ``calibration``: ``fit`` (``stop_s``, ``view_s`` fitted by non-negative least squares to the
  initial solve's stops, each stop's seconds less its drive against its view count;
  ``residual_s`` (RMS per stop), ``max_residual_s``, ``n_stops``, ``n_views``, ``method``
  (``least_squares``, or ``components`` when every stop holds as many views), ``drive_speed``
  (measured, informational); :mod:`optcover.mission.calibrate`), ``solves`` (``initial``, with the
  options' costs, and ``calibrated``, with the fit's (rounded to 1 ms, at least 0.01 s; absent
  when they equal the options'): each ``stop_s``, ``view_s``, ``measured_s``, ``estimate_s``,
  ``views``, ``bases``, ``covered``, ``solve_s``), ``kept`` (the solve the plan is: the shorter
  measured mission of those covering the most points) and ``saved_s``. ``objective.time_model``
  and the estimate are the kept solve's; ``options`` the options given (``--config plan.json``
  calibrates again); ``timings_s.calibration`` the seconds of the solve not kept.
- ``route``: ``order`` (base indices), ``path`` (floor polyline through the bases), ``length_m``,
  ``legs`` (``from``, ``to``, ``length_m``, ``path`` between consecutive bases), ``complete``.
- ``coverage``: ``n_points``, ``covered`` (points seen by at least one viewpoint), ``uncoverable``
  (indices of the points no viewpoint sees; a packed array), ``uncoverable_reason`` (one reason per
  uncoverable point, as ``{"values": [distinct strings], "codes": packed int32 array}``: point
  ``uncoverable[i]``'s reason is ``values[codes[i]]``), ``area_fraction`` (covered area / total area).
- ``verification``: ``ik`` and ``collision`` (whether viewpoints were verified by the robot model),
  ``collision_body`` (``faces`` in the structure's collision BVH, ``mesh_faces``, and
  ``deviation_m``: above ``verification.collision_faces`` faces the BVH is a coarser copy of
  the mesh within this distance of every point of it, and every collision test inflated the
  robot by it; 0: the mesh itself), ``verified``, ``rounds``, ``ik_checks``; the sequential
  pipeline's ``dropped_candidates``, ``dropped_reasons``; the joint pipeline's ``pairs_checked``, ``pairs_forbidden`` (failed pairs
  the model may no longer use), ``pairs_set_aside`` (pairs never checked but no longer used either:
  in the capability-map cell of a pair that failed on IK or on the robot's own links or the floor,
  or the same view from a neighbouring base pose at the same yaw of a pair that collided with the
  structure; option ``joint.alike``), ``failure_reasons`` (counts by kind, the words of
  ``optcover.reasons.PairFailure``), ``failure_pairs`` (``{"LINK against the structure" |
  "LINK against the floor" | "LINK against OTHER_LINK": count}`` over the failed checks'
  collision pairs, most frequent first; a check that collided on several pairs counts for each),
  ``stopped_after_rounds`` (null unless
  the lazy verification hit ``joint.max_rounds``), ``before_polish`` (views and bases before it).
- ``timings_s``: seconds per stage; ``options``: the full effective configuration; ``stats``: pool
  and base counts; ``linkage``: the complete-linkage matrix (scipy) of the last clustering.

Packed arrays (format 2). Per-point data would make most of a large plan's JSON, so each of
``points.positions``, ``points.normals``, ``points.face``, ``points.area``, ``coverage.uncoverable``
and ``viewpoints[i].sees`` is an object ``{"dtype": "<f8", "shape": [n, 3], "base64": "..."}``: the
array's bytes in C order, little-endian, base64-encoded (``numpy.frombuffer(base64.b64decode(s),
dtype).reshape(shape)`` reads it). Positions and areas are float64 (``<f8``), normals float32
(``<f4``: unit vectors to 1e-7), indices int32 (``<i4``). A reader accepts a plain JSON list in the
place of any packed array, and ``uncoverable_reason`` as a list of strings: that is format
``optcover.plan/1``, which :meth:`Plan.load`, :func:`plan_view` and ``optcover check`` still read.

Reading. Every reader (:meth:`Plan.load`, ``optcover check``, ``--config plan.json``, ``config
--from-plan``) goes through :func:`read_plan_text`: what is not a regular file (a FIFO, a device, a
folder) or is above :data:`optcover.files.MAX_PLAN_BYTES` is refused before it is read. A malformed
packed array is named by its key in the same words everywhere (:func:`unpack_at`).
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import PlanFormatError
from .packed import pack, pack_reasons, unpack_at, unpack_reasons

FORMAT = "optcover.plan/2"
#: Formats :meth:`Plan.load` and ``optcover check`` read.
FORMATS = ("optcover.plan/1", FORMAT)

#: dtype of each packed array, by (section, key); see the module docstring.
PACKED = {
    ("points", "positions"): "<f8",
    ("points", "normals"): "<f4",
    ("points", "face"): "<i4",
    ("points", "area"): "<f8",
    ("coverage", "uncoverable"): "<i4",
    ("viewpoints", "sees"): "<i4",
}
#: Trailing shape of each packed points array (one row per point).
_TAIL = {"positions": (3,), "normals": (3,), "face": (), "area": ()}


def plan_view(plan) -> dict:
    """A plan's dict form for reading: per-point data as numpy arrays (both formats).

    Parameters
    ----------
    plan : Plan or dict
        A plan, or the ``to_dict()`` / JSON form of either format.

    Returns
    -------
    dict
        The keys of the JSON form; ``points`` arrays, ``coverage["uncoverable"]`` and each
        viewpoint's ``sees`` as numpy arrays, ``uncoverable_reason`` as a list of strings. Shares
        what it does not convert with ``plan``: do not modify it.

    Raises
    ------
    PlanFormatError
        ``plan`` is neither a plan nor a dict, or holds a malformed packed array.
    """
    if isinstance(plan, Plan):
        return plan.view()
    if not isinstance(plan, dict):
        raise PlanFormatError(f"expected a Plan or its dict, got {type(plan).__name__}")
    out = dict(plan)
    if isinstance(plan.get("points"), dict):
        kinds = {"face": "i"}
        out["points"] = {
            k: unpack_at(v, kinds.get(k, "f"), f"points.{k}") if k in _TAIL else v
            for k, v in plan["points"].items()
        }
    if isinstance(plan.get("viewpoints"), list):
        out["viewpoints"] = [
            {**v, "sees": unpack_at(v["sees"], "i", f"viewpoints[{i}].sees")}
            if isinstance(v, dict) and "sees" in v
            else v
            for i, v in enumerate(plan["viewpoints"])
        ]
    cov = plan.get("coverage")
    if isinstance(cov, dict) and "uncoverable" in cov:
        out["coverage"] = dict(
            cov, uncoverable=unpack_at(cov["uncoverable"], "i", "coverage.uncoverable")
        )
        if "uncoverable_reason" in cov:
            n = len(out["coverage"]["uncoverable"])
            out["coverage"]["uncoverable_reason"] = unpack_reasons(cov["uncoverable_reason"], n)
    return out


@dataclass(frozen=True)
class Viewpoint:
    """A camera pose of the plan (see the module docstring for the meaning of each field)."""

    position: tuple
    direction: tuple
    base: int
    sees: tuple
    seed_point: int
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Base:
    """A base position of the plan and the viewpoints it serves."""

    position: tuple
    yaw: float
    viewpoints: tuple
    margin: float
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Plan:
    """A complete inspection plan. ``to_dict`` gives the JSON form."""

    mesh: dict
    sensor: dict
    robot: dict
    strategy: str
    seed: int
    cover: dict
    points: dict
    viewpoints: tuple
    bases: tuple
    coverage: dict
    timings_s: dict
    options: dict
    extra: dict = field(default_factory=dict)

    @property
    def n_viewpoints(self) -> int:
        return len(self.viewpoints)

    @property
    def n_bases(self) -> int:
        return len(self.bases)

    def view(self) -> dict:
        """The dict form with arrays as they are (no copies, no packing): for reading only."""
        return {
            "format": FORMAT,
            "units": "m",
            "mesh": self.mesh,
            "sensor": self.sensor,
            "robot": self.robot,
            "strategy": self.strategy,
            "seed": self.seed,
            "cover": self.cover,
            "points": self.points,
            "viewpoints": [
                {
                    "position": list(v.position),
                    "direction": list(v.direction),
                    "base": v.base,
                    "sees": np.asarray(v.sees, dtype=np.int64),
                    "seed_point": v.seed_point,
                    **v.extra,
                }
                for v in self.viewpoints
            ],
            "bases": [
                {
                    "position": list(b.position),
                    "yaw": b.yaw,
                    "viewpoints": list(b.viewpoints),
                    "margin": b.margin,
                    **b.extra,
                }
                for b in self.bases
            ],
            "coverage": self.coverage,
            "timings_s": self.timings_s,
            "options": self.options,
            **self.extra,
        }

    def to_dict(self, compact: bool = False) -> dict:
        """The JSON form (plain Python): with ``compact``, per-point arrays packed as
        :meth:`save` writes them; else plain lists (which format-2 readers accept too)."""
        out = self.view()
        if compact:
            out["points"] = {
                k: pack(v, PACKED[("points", k)]) if ("points", k) in PACKED else v
                for k, v in out["points"].items()
            }
            out["viewpoints"] = [
                {**v, "sees": pack(v["sees"], PACKED[("viewpoints", "sees")])}
                for v in out["viewpoints"]
            ]
            cov = dict(out["coverage"])
            if "uncoverable" in cov:
                cov["uncoverable"] = pack(cov["uncoverable"], PACKED[("coverage", "uncoverable")])
            if "uncoverable_reason" in cov:
                cov["uncoverable_reason"] = pack_reasons(cov["uncoverable_reason"])
            out["coverage"] = cov
        return _plain(out)

    def to_json(self, indent: int | None = 1, compact: bool = True) -> str:
        return json.dumps(self.to_dict(compact=compact), indent=indent, allow_nan=False)

    def save(self, path: str | Path) -> Path:
        """Write ``plan.json`` atomically (temporary file, then rename), per-point data packed."""
        return write_atomic(path, self.to_json())

    @classmethod
    def from_dict(cls, data: dict) -> Plan:
        """A plan from its dict form, of either format (:data:`FORMATS`)."""
        if not isinstance(data, dict) or data.get("format") not in FORMATS:
            raise PlanFormatError(f"not an optcover plan (formats {', '.join(FORMATS)})")
        known = {
            "format", "units", "mesh", "sensor", "robot", "strategy", "seed", "cover", "points",
            "viewpoints", "bases", "coverage", "timings_s", "options",
        }  # fmt: skip
        try:
            data = plan_view(data)
            vkeys = {"position", "direction", "base", "sees", "seed_point"}
            bkeys = {"position", "yaw", "viewpoints", "margin"}
            viewpoints = tuple(
                Viewpoint(
                    tuple(v["position"]), tuple(v["direction"]), int(v["base"]),
                    tuple(np.asarray(v["sees"]).tolist()),
                    int(v.get("seed_point", -1)), {k: x for k, x in v.items() if k not in vkeys},
                )
                for v in data["viewpoints"]
            )  # fmt: skip
            bases = tuple(
                Base(
                    tuple(b["position"]), float(b["yaw"]), tuple(b["viewpoints"]),
                    float(b.get("margin", float("nan"))), {k: x for k, x in b.items() if k not in bkeys},
                )
                for b in data["bases"]
            )  # fmt: skip
            return cls(
                mesh=data["mesh"], sensor=data["sensor"], robot=data["robot"],
                strategy=data["strategy"], seed=data["seed"], cover=data.get("cover", {}),
                points=data["points"], viewpoints=viewpoints, bases=bases,
                coverage=data["coverage"], timings_s=data.get("timings_s", {}),
                options=data.get("options", {}),
                extra={k: x for k, x in data.items() if k not in known},
            )  # fmt: skip
        except PlanFormatError as exc:
            raise PlanFormatError(f"malformed {data.get('format')} plan: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFormatError(f"malformed {data.get('format')} plan: {exc!r}") from None

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        """Read a ``plan.json`` (either format).

        Raises
        ------
        PlanFormatError
            Not found, not a regular file (a FIFO, a device, a folder), above
            :data:`optcover.files.MAX_PLAN_BYTES`, not JSON, or not a plan.
        """
        text = read_plan_text(path)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"{path} is not JSON: {exc}") from None
        return cls.from_dict(data)


def read_plan_text(path: str | Path) -> str:
    """The text of a plan file, refused before reading when it is not a regular file or is above
    :data:`optcover.files.MAX_PLAN_BYTES` (:func:`optcover.files.read_text_capped`); the one
    reader of plan files (:meth:`Plan.load`, ``optcover check``, ``--config plan.json``).

    Raises
    ------
    PlanFormatError
    """
    from ..files import MAX_PLAN_BYTES, read_text_capped

    return read_text_capped(path, "plan", PlanFormatError, MAX_PLAN_BYTES)


def write_atomic(path: str | Path, content: str | bytes) -> Path:
    """Write a file through a temporary name in the same folder, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(content, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            f.write(content)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes files private; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _plain(obj):
    """Numpy scalars and arrays to plain Python for JSON."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
