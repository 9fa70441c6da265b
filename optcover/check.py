"""Independent re-verification of a plan file (``optcover.plan/2``, or ``/1``).

The checker trusts nothing the planner computed: it reloads the mesh from the file the plan names,
recomputes every claimed ``sees`` pair under the recorded sensor model with its own ray test (a
vectorised Möller–Trumbore segment test behind a numpy bounding-volume hierarchy; it shares no code
with the planner's Embree path in :mod:`optcover.visibility`), recounts the coverage, and re-derives
reach, base clearance and, when the plan records joint angles, the camera pose by Pinocchio forward
kinematics and the robot's collisions with itself, the structure and the floor (coal, in
:mod:`optcover.check_collision`).
kinematics. The floor (z = 0) is opaque: a claimed sight line that passes below it fails, and the
structure's floor faces (when the plan dropped its ground) and what lies below the floor are no
obstacle to a base.

Every check is named and reports how many items it checked, how many failed and the first few
failures (:class:`CheckResult`). A check whose inputs are missing or malformed is *skipped* (never a
failure by itself: the ``format`` or ``mesh`` check that found the problem fails instead).

Tolerances (module constants): range and reach 1e-6 m, angles 1e-3 degrees, unit vectors 1e-6,
occlusion and point-on-face ``1e-4 x`` the mesh's bounding-box diagonal, forward kinematics 1 mm and
1 degree, ``area_fraction`` 1e-6.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import RobotParams, SensorModel, validate_robot, validate_sensor
from .errors import ConfigError, PlanFormatError
from .plan import FORMATS, unpack, unpack_reasons
from .surface import GROUND_TILT_DEG, GROUND_TOL

log = logging.getLogger(__name__)

#: The plan formats this module checks.
PLAN_FORMATS = FORMATS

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
    "reach",
    "base_clearance",
    "ik_claims",
    "ik_fk",
    "collision",
)

MAX_EXAMPLES = 5
RANGE_EPS = 1e-6  # m, on d_min / d_max
ANGLE_EPS_DEG = 1e-3  # degrees, on fov_deg / 2 and incidence_deg
UNIT_EPS = 1e-6  # | |u| - 1 |
REL_LENGTH_TOL = 1e-4  # x bounding-box diagonal: occlusion and point-on-face tolerance
REACH_EPS = 1e-6  # m
CLEARANCE_EPS = 1e-6  # m
AREA_FRACTION_EPS = 1e-6
FK_POSITION_TOL = 1e-3  # m
FK_ANGLE_TOL_DEG = 1.0
JOINT_LIMIT_EPS = 1e-9  # rad or m

_AXES = {
    "x": (0, 1.0),
    "y": (1, 1.0),
    "z": (2, 1.0),
    "-x": (0, -1.0),
    "-y": (1, -1.0),
    "-z": (2, -1.0),
}


# --------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one named check.

    Attributes
    ----------
    name : str
        One of :data:`CHECK_NAMES`.
    ok : bool
        False iff the check ran and found at least one violation (a skipped check is ok).
    n_checked, n_failed : int
        Items examined and items in violation.
    examples : tuple of str
        The first few violations, human readable.
    skipped : bool
        The check did not run (missing inputs, or nothing to check); see ``note``.
    note : str
        Extra information (what was skipped and why, timings, tolerances).
    """

    name: str
    ok: bool
    n_checked: int
    n_failed: int
    examples: tuple[str, ...] = ()
    skipped: bool = False
    note: str = ""

    def line(self) -> str:
        """One line: status, name, counts and the note."""
        if self.skipped:
            return f"SKIP  {self.name:<16} {self.note}".rstrip()
        if self.ok:
            text = f"PASS  {self.name:<16} {self.n_checked} checked"
        else:
            text = f"FAIL  {self.name:<16} {self.n_failed} of {self.n_checked} failed"
        return text + (f"  ({self.note})" if self.note else "")

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-ready)."""
        return {
            "name": self.name,
            "ok": self.ok,
            "n_checked": self.n_checked,
            "n_failed": self.n_failed,
            "examples": list(self.examples),
            "skipped": self.skipped,
            "note": self.note,
        }


@dataclass(frozen=True)
class CheckReport:
    """All checks of one plan.

    Attributes
    ----------
    ok : bool
        Every check passed (skipped checks do not count against it).
    checks : tuple of CheckResult
        In the order of :data:`CHECK_NAMES`.
    plan_path : str or None
        The plan file, when the plan was read from one.
    mesh_path : str or None
        The mesh file the checks used (None if none was found).
    """

    ok: bool
    checks: tuple[CheckResult, ...]
    plan_path: str | None = None
    mesh_path: str | None = None

    def __getitem__(self, name: str) -> CheckResult:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the failed checks."""
        return tuple(c.name for c in self.checks if not c.ok)

    def format_report(self, examples: int = 3) -> str:
        """Short human report: one line per check, then a verdict line.

        Parameters
        ----------
        examples : int
            Up to this many violations are listed, indented, under each failed check (0: none).
        """
        lines = []
        for c in self.checks:
            lines.append(c.line())
            if not c.ok:
                for ex in c.examples[:examples]:
                    lines.append(f"      - {ex}")
                more = c.n_failed - min(len(c.examples), examples)
                if examples and more > 0:
                    lines.append(f"      - ... and {more} more")
        n_skip = sum(c.skipped for c in self.checks)
        n_run = len(self.checks) - n_skip
        skipped = f", {n_skip} skipped" if n_skip else ""
        if self.ok:
            lines.append(f"verdict: OK ({n_run} checks passed{skipped})")
        else:
            bad = self.failed
            lines.append(
                f"verdict: FAILED ({len(bad)} of {n_run} checks failed: {', '.join(bad)}{skipped})"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Plain-dict form (JSON-ready)."""
        return {
            "ok": self.ok,
            "plan_path": self.plan_path,
            "mesh_path": self.mesh_path,
            "checks": [c.to_dict() for c in self.checks],
        }


class _Tally:
    """Mutable accumulator behind one :class:`CheckResult`."""

    def __init__(self, name: str):
        self.name = name
        self.n_checked = 0
        self.n_failed = 0
        self.examples: list[str] = []
        self.notes: list[str] = []

    def check(self, ok: bool, message: str | Callable[[], str] = "") -> bool:
        self.n_checked += 1
        if not ok:
            self.fail(message)
        return ok

    def fail(self, message: str | Callable[[], str]) -> None:
        self.n_failed += 1
        if len(self.examples) < MAX_EXAMPLES:
            self.examples.append(message() if callable(message) else message)

    def bulk(self, n_checked: int, bad: np.ndarray, describe: Callable[[int], str]) -> None:
        """Record ``n_checked`` items of which those at indices ``bad`` failed."""
        bad = np.asarray(bad, dtype=np.int64).ravel()
        self.n_checked += int(n_checked)
        self.n_failed += len(bad)
        room = MAX_EXAMPLES - len(self.examples)
        for i in bad[: max(room, 0)]:
            self.examples.append(describe(int(i)))

    def result(self) -> CheckResult:
        return CheckResult(
            self.name,
            self.n_failed == 0,
            self.n_checked,
            self.n_failed,
            tuple(self.examples),
            False,
            "; ".join(self.notes),
        )


def _skip(name: str, note: str) -> CheckResult:
    return CheckResult(name, True, 0, 0, (), True, note)


# --------------------------------------------------------------------------------------------
# reading and parsing the plan


def load_plan(path: str | Path) -> dict:
    """Read a plan file.

    Raises
    ------
    PlanFormatError
        The file is missing, unreadable, not JSON, or not an optcover plan (:data:`PLAN_FORMATS`).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanFormatError(f"plan file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFormatError(f"cannot read plan file {path}: {exc}") from None
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFormatError(f"{path} is not JSON: {exc}") from None
    _require_plan(plan, str(path))
    return plan


def _require_plan(plan, where: str) -> None:
    if not isinstance(plan, dict):
        raise PlanFormatError(f"{where} is not an optcover plan (a JSON object expected)")
    if "format" not in plan:
        raise PlanFormatError(f"{where} is not an optcover plan (no 'format' key)")
    if plan["format"] not in PLAN_FORMATS:
        raise PlanFormatError(
            f"{where}: unsupported plan format {plan['format']!r}; expected one of "
            f"{', '.join(PLAN_FORMATS)}"
        )


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _vector(x, n: int) -> np.ndarray | None:
    if isinstance(x, (list, tuple)) and len(x) == n and all(_is_num(v) for v in x):
        return np.asarray(x, dtype=float)
    return None


def _packed(x, kind: str):
    """A packed array (format 2) decoded, None if malformed; anything else as it is."""
    if not isinstance(x, dict):
        return x
    try:
        return unpack(x, kind)
    except PlanFormatError:
        return None


def _float_array(x, shape_tail: tuple[int, ...]) -> np.ndarray | None:
    """A finite float array of shape (n, *shape_tail), or None (a list or a packed array)."""
    x = _packed(x, "f")
    if isinstance(x, np.ndarray):
        ok = x.ndim == 1 + len(shape_tail) and x.shape[1:] == shape_tail and np.isfinite(x).all()
        return x.astype(float) if ok else None
    if not isinstance(x, (list, tuple)):
        return None
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return None
    if len(x) == 0:
        a = a.reshape((0, *shape_tail))
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or not np.isfinite(a).all():
        return None
    if any(isinstance(v, bool) for v in _flat_items(x)):
        return None
    return a


def _flat_items(x) -> Iterator:
    for v in x:
        if isinstance(v, (list, tuple)):
            yield from v
        else:
            yield v


def _index_list(x) -> np.ndarray | None:
    """Integer indices (a list or a packed array), or None."""
    x = _packed(x, "i")
    if isinstance(x, np.ndarray):
        return x.astype(np.int64).reshape(-1) if x.ndim == 1 else None
    if isinstance(x, (list, tuple)) and all(_is_int(v) for v in x):
        return np.asarray(x, dtype=np.int64).reshape(-1)
    return None


class _Plan:
    """What the checks need, parsed from the plan; a section is None when it is unusable."""

    mesh_path: str | None = None
    n_faces: int | None = None
    sha256: str | None = None
    scale: float = 1.0
    sensor: SensorModel | None = None
    robot: RobotParams | None = None
    points: dict | None = None  # pos (n,3), nrm (n,3), face (n,), area (n,)
    # pos (v,3), dir (v,3), base (v,) (-1: invalid), sees [arrays], ik [dict | None]
    vps: dict | None = None
    bases: dict | None = None  # pos (b,2), yaw (b,), vps [arrays]
    coverage: dict | None = None
    ground: dict | None = None  # dropped (bool), faces (int), area_m2 (float); None: not recorded


def _parse(plan: dict, t: _Tally) -> _Plan:
    """Validate the schema into ``t`` and return the usable sections."""
    p = _Plan()

    def need(container: Mapping, key: str, where: str, kind=None):
        t.n_checked += 1
        if key not in container:
            t.fail(f"{where}: missing key {key!r}")
            return None
        value = container[key]
        if kind is not None and not isinstance(value, kind):
            t.fail(f"{where}.{key}: expected {_kind_name(kind)}, got {type(value).__name__}")
            return None
        return value

    for key in ("units", "mesh", "sensor", "robot", "strategy", "seed", "cover", "points",
                "viewpoints", "bases", "coverage", "timings_s", "options"):  # fmt: skip
        t.n_checked += 1
        if key not in plan:
            t.fail(f"missing top-level key {key!r}")
    if "units" in plan:
        t.check(plan["units"] == "m", f"units must be 'm', got {plan['units']!r}")
    if "strategy" in plan:
        t.check(isinstance(plan["strategy"], str), "strategy must be a string")
    if "seed" in plan:
        t.check(_is_int(plan["seed"]), f"seed must be an integer, got {plan['seed']!r}")
    for key in ("timings_s", "options"):
        if key in plan:
            t.check(isinstance(plan[key], dict), f"{key} must be an object")
    cover = plan.get("cover")
    if "cover" in plan and t.check(isinstance(cover, dict), "cover must be an object"):
        for key in ("status", "objective", "lower_bound", "gap"):
            need(cover, key, "cover")

    # mesh
    mesh = plan.get("mesh")
    if isinstance(mesh, dict):
        # a plan of an in-memory mesh has no file: path and sha256 are null (give the mesh to check)
        path = (
            mesh.get("path")
            if mesh.get("path") is None and "path" in mesh
            else need(mesh, "path", "mesh", str)
        )
        p.mesh_path = path
        n_faces = need(mesh, "n_faces", "mesh")
        if n_faces is not None and t.check(
            _is_int(n_faces) and n_faces > 0,
            f"mesh.n_faces must be a positive integer, got {n_faces!r}",
        ):
            p.n_faces = n_faces
        sha = (
            None if mesh.get("sha256") is None and "sha256" in mesh
            else need(mesh, "sha256", "mesh", str)
        )  # fmt: skip
        if sha is not None and t.check(
            len(sha) == 64 and all(ch in "0123456789abcdefABCDEF" for ch in sha),
            f"mesh.sha256 is not 64 hex digits: {sha!r}",
        ):
            p.sha256 = sha.lower()
        scale = need(mesh, "scale", "mesh")
        if scale is not None and t.check(
            _is_num(scale) and scale > 0, f"mesh.scale must be a positive number, got {scale!r}"
        ):
            p.scale = float(scale)
        ground = mesh.get("ground")
        if ground is not None and t.check(
            isinstance(ground, dict)
            and isinstance(ground.get("dropped"), bool)
            and _is_int(ground.get("faces"))
            and ground["faces"] >= 0
            and _is_num(ground.get("area_m2")),
            f"mesh.ground must be {{dropped: bool, faces: int >= 0, area_m2: number}}, got {ground!r}",
        ):
            p.ground = ground
    elif "mesh" in plan:
        t.fail("mesh must be an object")

    # sensor
    sensor = plan.get("sensor")
    if isinstance(sensor, dict):
        vals = {}
        for key in ("d_min", "d_max", "incidence_deg", "fov_deg"):
            v = need(sensor, key, "sensor")
            if v is not None and t.check(_is_num(v), f"sensor.{key} must be a number, got {v!r}"):
                vals[key] = float(v)
        if len(vals) == 4:
            p.sensor = SensorModel(**vals)
            try:
                validate_sensor(p.sensor)
            except ConfigError as exc:
                t.fail(f"sensor: {exc}")
    elif "sensor" in plan:
        t.fail("sensor must be an object")

    # robot
    robot = plan.get("robot")
    if isinstance(robot, dict):
        vals = {}
        for key in ("radius", "arm_reach", "arm_base_height", "body_height"):
            v = need(robot, key, "robot")
            if key == "arm_reach" and key in robot and v is None:
                vals[key] = None  # no extra reach limit (the capability map is the reach model)
            elif v is not None and t.check(_is_num(v), f"robot.{key} must be a number, got {v!r}"):
                vals[key] = float(v)
        urdf = need(robot, "urdf", "robot")
        if urdf is not None:
            t.check(isinstance(urdf, str), f"robot.urdf must be a path or null, got {urdf!r}")
        frame = need(robot, "camera_frame", "robot", str)
        axis = need(robot, "optical_axis", "robot", str)
        if len(vals) == 4:
            p.robot = RobotParams(
                **vals,
                urdf=urdf if isinstance(urdf, str) else None,
                camera_frame=frame if frame is not None else "",
                optical_axis=axis if axis is not None else "z",
            )
            try:
                validate_robot(p.robot)
            except ConfigError as exc:
                t.fail(f"robot: {exc}")
    elif "robot" in plan:
        t.fail("robot must be an object")

    # points
    points = plan.get("points")
    if isinstance(points, dict):
        pos = need(points, "positions", "points")
        nrm = need(points, "normals", "points")
        face = need(points, "face", "points")
        area = need(points, "area", "points")
        arrs = {
            "pos": None if pos is None else _float_array(pos, (3,)),
            "nrm": None if nrm is None else _float_array(nrm, (3,)),
            "face": None if face is None else _index_list(face),
            "area": None if area is None else _float_array(area, ()),
        }
        for key, name, what in (
            ("pos", "positions", "[x, y, z] finite numbers (a list or a packed array)"),
            ("nrm", "normals", "[x, y, z] finite numbers (a list or a packed array)"),
            ("face", "face", "integers (a list or a packed array)"),
            ("area", "area", "finite numbers (a list or a packed array)"),
        ):
            if points.get(name) is not None:
                t.check(arrs[key] is not None, f"points.{name} must be {what}")
        if all(a is not None for a in arrs.values()):
            n = len(arrs["pos"])
            lengths = {k: len(a) for k, a in arrs.items()}
            if t.check(
                len(set(lengths.values())) == 1,
                f"points arrays differ in length: positions {lengths['pos']}, normals "
                f"{lengths['nrm']}, face {lengths['face']}, area {lengths['area']}",
            ):
                bad_face = arrs["face"] < 0
                if p.n_faces is not None:
                    bad_face |= arrs["face"] >= p.n_faces
                bad_face = np.flatnonzero(bad_face)
                t.bulk(
                    n,
                    bad_face,
                    lambda i: f"points.face[{i}] = {arrs['face'][i]} out of range [0, {p.n_faces})",
                )
                bad_area = np.flatnonzero(arrs["area"] < 0)
                t.bulk(n, bad_area, lambda i: f"points.area[{i}] = {arrs['area'][i]} < 0")
                p.points = arrs
    elif "points" in plan:
        t.fail("points must be an object")
    n_points = None if p.points is None else len(p.points["pos"])

    # viewpoints
    vps = plan.get("viewpoints")
    if isinstance(vps, list):
        vpos, vdir, vbase, vsees, vik = [], [], [], [], []
        usable = True
        for i, vp in enumerate(vps):
            where = f"viewpoints[{i}]"
            t.n_checked += 1
            if not isinstance(vp, dict):
                t.fail(f"{where} must be an object")
                usable = False
                continue
            a = _vector(vp.get("position"), 3)
            b = _vector(vp.get("direction"), 3)
            if a is None or b is None:
                which = "position" if a is None else "direction"
                t.fail(f"{where}.{which} must be 3 finite numbers, got {vp.get(which)!r}")
                usable = False
                continue
            vpos.append(a)
            vdir.append(b)
            base = vp.get("base")
            if not t.check(_is_int(base), f"{where}.base must be an integer, got {base!r}"):
                base = -1
            vbase.append(base)
            sees = _index_list(vp.get("sees"))
            if sees is None:
                t.fail(f"{where}.sees must be a list of point indices")
                sees = np.zeros(0, dtype=np.int64)
            elif n_points is not None:
                bad = (sees < 0) | (sees >= n_points)
                if bad.any():
                    t.fail(
                        f"{where}.sees has {int(bad.sum())} indices out of range [0, {n_points}), "
                        f"e.g. {int(sees[bad][0])}"
                    )
                    sees = sees[~bad]
            if len(np.unique(sees)) != len(sees):
                t.fail(f"{where}.sees repeats point indices")
                sees = np.unique(sees)
            vsees.append(sees)
            ik = vp.get("ik")
            if ik is not None:
                t.n_checked += 1
                if not isinstance(ik, dict) or not isinstance(ik.get("ok"), bool):
                    t.fail(f"{where}.ik must be an object with a boolean 'ok'")
                    ik = None
                elif ik["ok"] and _float_array(ik.get("q"), ()) is None:
                    t.fail(f"{where}.ik.ok is true but ik.q is not a list of finite numbers")
                    ik = None
            vik.append(ik)
        if usable:
            p.vps = {
                "pos": np.asarray(vpos, dtype=float).reshape(-1, 3),
                "dir": np.asarray(vdir, dtype=float).reshape(-1, 3),
                "base": np.asarray(vbase, dtype=np.int64),
                "sees": vsees,
                "ik": vik,
            }
    elif "viewpoints" in plan:
        t.fail("viewpoints must be a list")
    n_vps = None if p.vps is None else len(p.vps["pos"])

    # bases
    bases = plan.get("bases")
    if isinstance(bases, list):
        bpos, byaw, bvps = [], [], []
        usable = True
        for k, b in enumerate(bases):
            where = f"bases[{k}]"
            t.n_checked += 1
            if not isinstance(b, dict):
                t.fail(f"{where} must be an object")
                usable = False
                continue
            xy = _vector(b.get("position"), 2)
            yaw = b.get("yaw")
            if xy is None or not _is_num(yaw):
                t.fail(f"{where} needs position [x, y] and a numeric yaw")
                usable = False
                continue
            bpos.append(xy)
            byaw.append(float(yaw))
            idx = _index_list(b.get("viewpoints"))
            if idx is None:
                t.fail(f"{where}.viewpoints must be a list of viewpoint indices")
                idx = np.zeros(0, dtype=np.int64)
            elif n_vps is not None:
                bad = (idx < 0) | (idx >= n_vps)
                if bad.any():
                    t.fail(f"{where}.viewpoints has indices out of range [0, {n_vps})")
                    idx = idx[~bad]
            bvps.append(idx)
        if usable:
            p.bases = {
                "pos": np.asarray(bpos, dtype=float).reshape(-1, 2),
                "yaw": np.asarray(byaw, dtype=float),
                "vps": bvps,
            }
    elif "bases" in plan:
        t.fail("bases must be a list")

    # coverage
    cov = plan.get("coverage")
    if isinstance(cov, dict):
        c = {}
        for key in ("n_points", "covered"):
            v = need(cov, key, "coverage")
            if v is not None and t.check(
                _is_int(v), f"coverage.{key} must be an integer, got {v!r}"
            ):
                c[key] = v
        unc = need(cov, "uncoverable", "coverage")
        if unc is not None:
            idx = _index_list(unc)
            if t.check(idx is not None, "coverage.uncoverable must be a list of point indices"):
                c["n_uncoverable"] = len(idx)
                if n_points is not None:
                    bad = (idx < 0) | (idx >= n_points)
                    if not t.check(
                        not bad.any(),
                        f"coverage.uncoverable has indices out of range [0, {n_points})",
                    ):
                        idx = idx[~bad]
                t.check(len(np.unique(idx)) == len(idx), "coverage.uncoverable repeats indices")
                c["uncoverable"] = np.unique(idx)
        reasons = need(cov, "uncoverable_reason", "coverage")
        if reasons is not None:
            n_unc = c.get("n_uncoverable")
            try:
                unpack_reasons(reasons, n_unc if n_unc is not None else len(reasons))
                fine = n_unc is not None or isinstance(reasons, list)
            except PlanFormatError:
                fine = False
            t.check(fine, "coverage.uncoverable_reason must be one string per uncoverable index")
        frac = need(cov, "area_fraction", "coverage")
        if frac is not None and t.check(
            _is_num(frac), f"coverage.area_fraction must be a number, got {frac!r}"
        ):
            c["area_fraction"] = float(frac)
        if {"n_points", "covered", "uncoverable", "area_fraction"} <= set(c):
            p.coverage = c
    elif "coverage" in plan:
        t.fail("coverage must be an object")
    return p


def _kind_name(kind) -> str:
    if isinstance(kind, tuple):
        return " or ".join(k.__name__ for k in kind)
    return kind.__name__


def _resolve(path: str | Path, plan_dir: Path | None) -> Path:
    """A relative path: the plan's folder first, then the current directory."""
    path = Path(path).expanduser()
    if path.is_absolute():
        return path
    candidates = ([plan_dir / path] if plan_dir is not None else []) + [Path.cwd() / path]
    for c in candidates:
        if c.exists():
            return c
    return candidates[0]


# --------------------------------------------------------------------------------------------
# geometry: our own segment test


def _part1by2(x: np.ndarray) -> np.ndarray:
    x = x.astype(np.uint64) & np.uint64(0x3FF)
    for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


class SegmentTester:
    """Segments against a triangle soup: a Morton-ordered implicit BVH and Möller–Trumbore.

    The hierarchy is a complete binary tree over the faces sorted by the Morton code of their
    centroids, ``leaf`` faces per leaf; traversal is breadth-first and vectorised over
    (segment, node) pairs, split into batches so memory stays bounded.

    Parameters
    ----------
    triangles : (f, 3, 3) float, metres
        The faces.
    leaf : int
        Faces per leaf box.
    """

    #: Largest (segment, node) frontier traversed at once; bigger frontiers are split.
    MAX_FRONTIER = 1 << 20

    def __init__(self, triangles: np.ndarray, leaf: int = 2):
        tri = np.asarray(triangles, dtype=float)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3) or len(tri) == 0:
            raise ValueError(f"triangles must have shape (f, 3, 3), got {tri.shape}")
        n = len(tri)
        centroid = tri.mean(axis=1)
        lo, hi = centroid.min(axis=0), centroid.max(axis=0)
        q = ((centroid - lo) / np.maximum(hi - lo, 1e-300) * 1023).astype(np.int64)
        code = _part1by2(q[:, 0]) | (_part1by2(q[:, 1]) << 1) | (_part1by2(q[:, 2]) << 2)
        self.order = np.argsort(code, kind="stable")
        tri = tri[self.order]
        self.v0 = tri[:, 0]
        self.e1 = tri[:, 1] - tri[:, 0]
        self.e2 = tri[:, 2] - tri[:, 0]
        self.area2 = np.linalg.norm(self.e1, axis=1) * np.linalg.norm(self.e2, axis=1)
        self.n_faces = n
        self.leaf = leaf
        n_leaf = -(-n // leaf)
        self.depth = max(0, math.ceil(math.log2(n_leaf))) if n_leaf > 1 else 0
        width = 1 << self.depth
        # padding slots are NaN boxes: fmin / fmax ignore them when merging, and the slab test
        # of a NaN box is false, so empty nodes are never entered
        blo = np.full((width * leaf, 3), np.nan)
        bhi = np.full((width * leaf, 3), np.nan)
        blo[:n] = tri.min(axis=1)
        bhi[:n] = tri.max(axis=1)
        blo = np.fmin.reduce(blo.reshape(width, leaf, 3), axis=1)
        bhi = np.fmax.reduce(bhi.reshape(width, leaf, 3), axis=1)
        levels = [(blo, bhi)]
        while len(blo) > 1:
            blo = np.fmin(blo[0::2], blo[1::2])
            bhi = np.fmax(bhi[0::2], bhi[1::2])
            levels.append((blo, bhi))
        self.levels = levels[::-1]
        self.pad = 1e-9 * max(
            float(np.linalg.norm(tri.max(axis=(0, 1)) - tri.min(axis=(0, 1)))), 1e-12
        )

    def _leaf_pairs(self, o, inv, tmax) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield (segment, leaf) pairs whose leaf box the segment touches."""
        stack = [(0, np.arange(len(o)), np.zeros(len(o), dtype=np.int64))]
        while stack:
            level, r, n = stack.pop()
            while True:
                blo, bhi = self.levels[level]
                oo, ii = o[r], inv[r]
                t1 = (blo[n] - self.pad - oo) * ii
                t2 = (bhi[n] + self.pad - oo) * ii
                t_in = np.minimum(t1, t2).max(axis=1)
                t_out = np.maximum(t1, t2).min(axis=1)
                keep = (t_in <= t_out) & (t_out >= 0) & (t_in <= tmax[r])
                r, n = r[keep], n[keep]
                if level == self.depth or len(r) == 0:
                    break
                if 2 * len(r) > self.MAX_FRONTIER and len(r) > 1:
                    half = len(r) // 2
                    stack.append((level + 1, np.repeat(r[half:], 2), _children(n[half:])))
                    r, n = r[:half], n[:half]
                level += 1
                r, n = np.repeat(r, 2), _children(n)
            if len(r):
                yield r, n

    def first_blocker(
        self, origins: np.ndarray, targets: np.ndarray, tol: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest face crossing each open segment before its target.

        Parameters
        ----------
        origins, targets : (k, 3) float, metres
            Segment ends (camera, surface point).
        tol : float, metres
            A hit counts only at a distance ``t`` with ``0 < t < |target - origin| - tol``.

        Returns
        -------
        face : (k,) int
            Index (into the ``triangles`` given at construction) of the nearest blocking face,
            -1 where the segment is clear.
        t : (k,) float, metres
            Distance from the origin to that hit (inf where clear).
        """
        o = np.asarray(origins, dtype=float).reshape(-1, 3)
        vec = np.asarray(targets, dtype=float).reshape(-1, 3) - o
        dist = np.linalg.norm(vec, axis=1)
        face = np.full(len(o), -1, dtype=np.int64)
        best = np.full(len(o), np.inf)
        live = np.flatnonzero(dist - tol > 0)
        if len(live) == 0:
            return face, best
        o, dist = o[live], dist[live]
        u = vec[live] / dist[:, None]
        tmax = dist - tol
        safe = np.where(np.abs(u) < 1e-30, 1e-30, u)
        inv = 1.0 / safe
        beps = 1e-9  # barycentric slack: a segment through a shared edge hits at least one face
        L = self.leaf
        for r, n in self._leaf_pairs(o, inv, tmax):
            r = np.repeat(r, L)
            f = (n[:, None] * L + np.arange(L)).ravel()
            k = f < self.n_faces
            r, f = r[k], f[k]
            d = u[r]
            e1, e2 = self.e1[f], self.e2[f]
            pvec = np.cross(d, e2)
            det = np.einsum("ij,ij->i", e1, pvec)
            good = np.abs(det) > 1e-12 * self.area2[f]  # segment not parallel to the face
            inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=good)
            tvec = o[r] - self.v0[f]
            bu = np.einsum("ij,ij->i", tvec, pvec) * inv_det
            qvec = np.cross(tvec, e1)
            bv = np.einsum("ij,ij->i", d, qvec) * inv_det
            th = np.einsum("ij,ij->i", e2, qvec) * inv_det
            hit = (
                good
                & (bu >= -beps)
                & (bv >= -beps)
                & (bu + bv <= 1 + beps)
                & (th > 0)
                & (th < tmax[r])
            )
            r, f, th = r[hit], f[hit], th[hit]
            if len(r) == 0:
                continue
            sel = np.lexsort((th, r))
            r, f, th = r[sel], f[sel], th[sel]
            first = np.r_[True, r[1:] != r[:-1]]
            r, f, th = r[first], f[first], th[first]
            better = th < best[live[r]]
            best[live[r[better]]] = th[better]
            face[live[r[better]]] = self.order[f[better]]
        return face, best


def _children(n: np.ndarray) -> np.ndarray:
    c = np.repeat(2 * n, 2)
    c[1::2] += 1
    return c


def _solid(tri: np.ndarray) -> np.ndarray:
    """Faces the planner keeps: neither of zero area nor slivers (height under 1e-5 of the longest
    edge), as it drops them when it loads a mesh."""
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    span = float(np.linalg.norm(np.ptp(tri.reshape(-1, 3), axis=0))) if len(tri) else 0.0
    heights = np.divide(area2, longest, out=np.zeros(len(tri)), where=longest > 0)
    return (heights > 1e-9 * max(span, 1e-12)) & (heights > 1e-5 * longest)


def floor_faces(triangles: np.ndarray) -> np.ndarray:
    """Faces on the floor plane facing up: each vertex within ``GROUND_TOL`` of z = 0, the normal
    within ``GROUND_TILT_DEG`` of +z, and not degenerate (the rule the planner's ground follows).

    Parameters
    ----------
    triangles : (f, 3, 3) float, metres

    Returns
    -------
    (f,) bool
    """
    tri = np.asarray(triangles, dtype=float)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    up = np.divide(cross[:, 2], norm, out=np.zeros(len(tri)), where=norm > 0)
    flat = np.abs(tri[:, :, 2]).max(axis=1) <= GROUND_TOL
    return flat & (up >= math.cos(math.radians(GROUND_TILT_DEG))) & _solid(tri)


def structure_footprint(triangles: np.ndarray, height: float, floor: float = 0.0):
    """The floor shadow of the structure between the floor and ``height``: one convex shapely
    geometry per face.

    Parameters
    ----------
    triangles : (f, 3, 3) float, metres
    height : float, metres
        Each face is clipped to ``floor <= z <= height`` and projected to the floor.
    floor : float, metres
        Below the floor nothing is an obstacle to the base.

    Returns
    -------
    geometries : (m,) object array of shapely geometries (polygons, or lines / points for
        faces seen edge-on), and ``faces`` : (m,) int, the face each comes from; -1 for the
        floor inside closed loops that faces crossing the floor trace on it (a solid's section).
    """
    import shapely

    tri = np.asarray(triangles, dtype=float)
    z = tri[:, :, 2]
    inside = (z >= floor) & (z <= height)
    # the part of a face in the slab is the convex polygon of its vertices inside the slab and its
    # edges' crossings of either plane
    coords, mask = [], []
    for a in range(3):
        b = (a + 1) % 3
        coords.append(tri[:, a, :2])
        mask.append(inside[:, a])
        dz = z[:, b] - z[:, a]
        for level in (floor, height):
            cross = (z[:, a] - level) * (z[:, b] - level) < 0
            s = np.divide(level - z[:, a], dz, out=np.zeros_like(dz), where=cross)
            coords.append(tri[:, a, :2] + s[:, None] * (tri[:, b, :2] - tri[:, a, :2]))
            mask.append(cross)
    coords = np.stack(coords, axis=1)  # (f, 9, 2)
    mask = np.stack(mask, axis=1) & _solid(tri)[:, None]
    faces = np.flatnonzero(mask.any(axis=1))
    section = _floor_section(tri, z, floor)
    if len(faces) == 0 and section is None:
        return np.empty(0, dtype=object), faces
    coords, mask = coords[faces], mask[faces]
    owner = np.repeat(np.arange(len(faces)), mask.sum(axis=1))
    geoms = shapely.convex_hull(shapely.multipoints(coords[mask], indices=owner))
    if section is not None:
        geoms, faces = np.append(geoms, section), np.append(faces, -1)
    return geoms, faces


def _floor_section(tri, z, floor: float):
    """The floor inside the closed loops traced by faces that cross ``z = floor`` (or None)."""
    import shapely

    lo, hi = z.min(axis=1), z.max(axis=1)
    cut = np.flatnonzero((lo < floor) & (hi > floor))
    if len(cut) == 0:
        return None
    points = []
    for a in range(3):
        b = (a + 1) % 3
        za, zb = z[cut, a], z[cut, b]
        crosses = (za < floor) != (zb < floor)
        s = np.divide(floor - za, zb - za, out=np.full(len(cut), np.nan), where=crosses)
        points.append(tri[cut, a, :2] + s[:, None] * (tri[cut, b, :2] - tri[cut, a, :2]))
    points = np.stack(points, axis=1)  # (c, 3, 2), NaN for the edge that does not cross
    # the corners split into those below the floor and the others: exactly two edges cross
    segments = points[~np.isnan(points[:, :, 0])].reshape(-1, 2, 2)
    # ends of neighbouring segments differ by rounding: snap them to a fine grid, then polygonize
    extent = max(float(np.ptp(tri[:, :, :2].reshape(-1, 2), axis=0).max()), 1e-9)
    lines = shapely.set_precision(shapely.linestrings(segments), 1e-9 * extent)
    loops = shapely.polygonize(shapely.get_parts(shapely.union_all(lines)))
    area = shapely.union_all(shapely.get_parts(loops))
    return None if area.is_empty else area


# --------------------------------------------------------------------------------------------
# the checks


def _load_mesh_for_check(path: Path, scale: float):
    import trimesh

    from .surface import open_mesh_file  # the file's bytes (gzip, zip) as the planner reads them

    file_type, source = open_mesh_file(path)
    mesh = trimesh.load(source, file_type=file_type, force="mesh", process=True)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"holds no triangle mesh (got {type(mesh).__name__})")
    vertices = np.asarray(mesh.vertices, dtype=float) * scale
    return vertices, np.asarray(mesh.faces, dtype=np.int64)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _check_mesh(p: _Plan, mesh_path, plan_dir):
    """Returns (result, triangles or None, resolved path or None)."""
    t = _Tally("mesh")
    if mesh_path is not None:
        path = Path(mesh_path).expanduser()
        t.notes.append("mesh given explicitly")
    elif p.mesh_path is not None:
        path = _resolve(p.mesh_path, plan_dir)
    else:
        t.fail("the plan names no mesh file and none was given")
        return t.result(), None, None
    if not t.check(path.is_file(), f"mesh file not found: {path}"):
        return t.result(), None, None
    if p.sha256 is not None:
        sha = _sha256(path)
        t.check(
            sha == p.sha256, f"sha256 of {path.name} is {sha[:12]}..., plan says {p.sha256[:12]}..."
        )
    try:
        vertices, faces = _load_mesh_for_check(path, p.scale)
    except Exception as exc:  # trimesh raises many types for garbage input
        t.fail(f"{path} is not a readable mesh: {exc}")
        return t.result(), None, str(path)
    if p.n_faces is not None:
        t.check(
            len(faces) == p.n_faces,
            f"{path.name} loads with {len(faces)} faces, plan says {p.n_faces}",
        )
    t.notes.append(f"{path.name}: {len(faces)} faces, scale {p.scale:g}")
    return t.result(), vertices[faces], str(path)


def _check_ground(p: _Plan, tri) -> tuple[CheckResult, np.ndarray | None]:
    """The plan's ground claim recounted (:func:`floor_faces`); no point on a floor face it dropped.

    Returns the result and the mask of faces that are ground (None when none were dropped).
    """
    if p.ground is None:
        return _skip("ground", "the plan records no ground handling (mesh.ground)"), None
    if tri is None:
        return _skip("ground", "needs the mesh (see mesh)"), None
    t = _Tally("ground")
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


def _check_floor(p: _Plan, tol: float) -> CheckResult:
    """No claimed sight line passes below the floor (z = 0): both its ends lie above it."""
    if p.vps is None or p.points is None:
        return _skip("sees_floor", "needs valid viewpoints and points (see format)")
    t = _Tally("sees_floor")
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


def _check_unit_vectors(p: _Plan) -> CheckResult:
    if p.vps is None and p.points is None:
        return _skip("unit_vectors", "needs valid viewpoints or points (see format)")
    t = _Tally("unit_vectors")
    if p.vps is not None:
        norm = np.linalg.norm(p.vps["dir"], axis=1)
        bad = np.flatnonzero(np.abs(norm - 1) > UNIT_EPS)
        t.bulk(len(norm), bad, lambda i: f"viewpoint {i}: |direction| = {norm[i]:.9g}")
    if p.points is not None:
        norm_n = np.linalg.norm(p.points["nrm"], axis=1)
        bad = np.flatnonzero(np.abs(norm_n - 1) > UNIT_EPS)
        t.bulk(len(norm_n), bad, lambda i: f"point {i}: |normal| = {norm_n[i]:.9g}")
    return t.result()


def _check_points_on_faces(p: _Plan, tri, tol) -> CheckResult:
    if p.points is None:
        return _skip("points_on_faces", "needs valid points (see format)")
    if tri is None:
        return _skip("points_on_faces", "needs the mesh (see mesh)")
    import trimesh

    t = _Tally("points_on_faces")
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


def _sees_pairs(p: _Plan) -> tuple[np.ndarray, np.ndarray]:
    counts = [len(s) for s in p.vps["sees"]]
    vp = np.repeat(np.arange(len(counts)), counts)
    pt = np.concatenate(p.vps["sees"]) if counts else np.zeros(0, dtype=np.int64)
    return vp.astype(np.int64), pt.astype(np.int64)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between rows of a and b in degrees (180 where either is zero)."""
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    den = na * nb
    cos = np.divide(np.einsum("ij,ij->i", a, b), den, out=np.full(len(a), -1.0), where=den > 0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _check_visibility(p: _Plan, tri, tol) -> list[CheckResult]:
    names = ("sees_range", "sees_fov", "sees_incidence", "sees_occlusion")
    if p.vps is None or p.points is None or p.sensor is None:
        return [_skip(n, "needs valid viewpoints, points and sensor (see format)") for n in names]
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
    t = _Tally("sees_range")
    bad = np.flatnonzero((d < s.d_min - RANGE_EPS) | (d > s.d_max + RANGE_EPS))
    t.bulk(k, bad, lambda i: f"{pair(i)}: d = {d[i]:.6g} m outside [{s.d_min:g}, {s.d_max:g}]")
    out.append(t.result())

    t = _Tally("sees_fov")
    fov = _angle_deg(p.vps["dir"][vp], vec)
    bad = np.flatnonzero(fov > s.fov_deg / 2 + ANGLE_EPS_DEG)
    t.bulk(k, bad, lambda i: f"{pair(i)}: {fov[i]:.4g} deg off axis > {s.fov_deg / 2:g}")
    out.append(t.result())

    t = _Tally("sees_incidence")
    inc = _angle_deg(p.points["nrm"][pt], -vec)
    bad = np.flatnonzero(inc > s.incidence_deg + ANGLE_EPS_DEG)
    t.bulk(k, bad, lambda i: f"{pair(i)}: incidence {inc[i]:.4g} deg > {s.incidence_deg:g}")
    out.append(t.result())

    if tri is None:
        out.append(_skip("sees_occlusion", "needs the mesh (see mesh)"))
        return out
    t = _Tally("sees_occlusion")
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


def _check_coverage(p: _Plan) -> CheckResult:
    if p.coverage is None or p.points is None or p.vps is None:
        return _skip("coverage", "needs valid coverage, points and viewpoints (see format)")
    t = _Tally("coverage")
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


def _check_base_refs(p: _Plan) -> CheckResult:
    if p.vps is None or p.bases is None:
        return _skip("base_refs", "needs valid viewpoints and bases (see format)")
    t = _Tally("base_refs")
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


def _check_reach(p: _Plan) -> CheckResult:
    if p.vps is None or p.bases is None or p.robot is None:
        return _skip("reach", "needs valid viewpoints, bases and robot (see format)")
    r = p.robot
    if r.arm_reach is None:
        return _skip(
            "reach", "no arm_reach limit: the arm's reach is its capability map, proven by FK of q"
        )
    t = _Tally("reach")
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
    return t.result()


def _check_base_clearance(p: _Plan, tri, ground=None) -> CheckResult:
    if p.bases is None or p.robot is None:
        return _skip("base_clearance", "needs valid bases and robot (see format)")
    if tri is None:
        return _skip("base_clearance", "needs the mesh (see mesh)")
    import shapely

    t = _Tally("base_clearance")
    r = p.robot
    xy = p.bases["pos"]
    keep = np.arange(len(tri)) if ground is None else np.flatnonzero(~ground)
    geoms, faces = structure_footprint(tri[keep], r.body_height)
    faces = np.where(faces >= 0, keep[np.maximum(faces, 0)], -1)
    if ground is not None and ground.any():
        t.notes.append(f"{int(ground.sum())} floor faces (ground) are no obstacle")
    if len(geoms) == 0:
        t.n_checked += len(xy)
        t.notes.append(f"no part of the structure lies below body_height {r.body_height:g} m")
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
    return t.result()


def _check_ik_claims(p: _Plan) -> CheckResult:
    if p.vps is None:
        return _skip("ik_claims", "needs valid viewpoints (see format)")
    ik = p.vps["ik"]
    carrying = [i for i, e in enumerate(ik) if e is not None]
    if not carrying:
        return _skip("ik_claims", "no viewpoint carries ik")
    t = _Tally("ik_claims")
    for i in carrying:
        n_sees = len(p.vps["sees"][i])
        t.check(
            ik[i]["ok"] or n_sees == 0,
            f"viewpoint {i}: ik.ok is false but it claims to see {n_sees} points",
        )
    return t.result()


def _check_ik_fk(p: _Plan, plan_dir) -> CheckResult:
    name = "ik_fk"
    if p.vps is None:
        return _skip(name, "needs valid viewpoints (see format)")
    solved = [i for i, e in enumerate(p.vps["ik"]) if e is not None and e["ok"]]
    if not solved:
        return _skip(name, "no viewpoint carries ik with ok true")
    if p.robot is None or p.bases is None:
        return _skip(name, "needs valid robot and bases (see format)")
    t = _Tally(name)
    r = p.robot
    if r.urdf is None:
        t.n_checked += len(solved)
        t.n_failed += len(solved)
        t.examples.append(f"{len(solved)} viewpoints carry joint angles but robot.urdf is null")
        return t.result()
    urdf = _resolve(r.urdf, plan_dir)
    if not urdf.is_file():
        t.check(False, f"robot.urdf not found: {urdf}")
        return t.result()
    import pinocchio as pin

    try:
        model = pin.buildModelFromUrdf(str(urdf))
    except Exception as exc:  # pinocchio raises ValueError / RuntimeError on bad URDF
        t.check(False, f"cannot build a model from {urdf}: {exc}")
        return t.result()
    if not model.existFrame(r.camera_frame):
        t.check(False, f"{urdf.name} has no frame {r.camera_frame!r}")
        return t.result()
    frame = model.getFrameId(r.camera_frame)
    data = model.createData()
    axis, sign = _AXES.get(r.optical_axis, (2, 1.0))
    lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    bounded = np.zeros(model.nq, dtype=bool)  # joints whose q coordinate is an angle / length
    for j in model.joints[1:]:
        if j.nq == j.nv:
            bounded[j.idx_q : j.idx_q + j.nq] = True
    nb = len(p.bases["pos"])
    worst_pos = worst_ang = 0.0
    for i in solved:
        q_rec = np.asarray(p.vps["ik"][i]["q"], dtype=float)
        b = int(p.vps["base"][i])
        if not 0 <= b < nb:
            t.check(False, f"viewpoint {i}: no valid base ({b})")
            continue
        q = _configuration(model, q_rec)
        if q is None:
            t.check(
                False,
                f"viewpoint {i}: ik.q has {len(q_rec)} values, the URDF has {model.nv} joints",
            )
            continue
        out = bounded & ((q < lower - JOINT_LIMIT_EPS) | (q > upper + JOINT_LIMIT_EPS))
        if out.any():
            j = int(np.flatnonzero(out)[0])
            t.check(
                False,
                f"viewpoint {i}: q[{j}] = {q[j]:.6g} outside [{lower[j]:.6g}, {upper[j]:.6g}]",
            )
            continue
        pin.framesForwardKinematics(model, data, q)
        pose = data.oMf[frame]
        yaw = float(p.bases["yaw"][b])
        c, s = math.cos(yaw), math.sin(yaw)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        position = rz @ np.asarray(pose.translation) + np.array([*p.bases["pos"][b], 0.0])
        optical = sign * (rz @ np.asarray(pose.rotation)[:, axis])
        err = float(np.linalg.norm(position - p.vps["pos"][i]))
        ang = float(_angle_deg(optical[None], p.vps["dir"][i][None])[0])
        worst_pos, worst_ang = max(worst_pos, err), max(worst_ang, ang)
        t.check(
            err <= FK_POSITION_TOL and ang <= FK_ANGLE_TOL_DEG,
            f"viewpoint {i}: FK puts {r.camera_frame} {err * 1000:.3g} mm and {ang:.3g} deg off",
        )
    t.notes.append(f"worst {worst_pos * 1000:.3g} mm, {worst_ang:.3g} deg")
    return t.result()


def _configuration(model, q: np.ndarray) -> np.ndarray | None:
    """Pinocchio configuration from one value per joint (continuous joints take cos / sin)."""
    if len(q) == model.nq:
        return q
    if len(q) != model.nv:
        return None
    out = np.zeros(model.nq)
    for j in model.joints[1:]:
        v = q[j.idx_v : j.idx_v + j.nv]
        if j.nq == j.nv:
            out[j.idx_q : j.idx_q + j.nq] = v
        elif j.nq == 2 and j.nv == 1:  # unbounded revolute
            out[j.idx_q : j.idx_q + 2] = (math.cos(v[0]), math.sin(v[0]))
        else:
            return None
    return out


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
        (not an object, no ``format`` key, another format). Everything else is a failed check.
    """
    if isinstance(plan, (str, Path)):
        plan_path = plan if plan_path is None else plan_path
        plan = load_plan(plan)
    else:
        _require_plan(plan, str(plan_path) if plan_path is not None else "the plan")
    plan_dir = Path(plan_path).expanduser().resolve().parent if plan_path is not None else None

    fmt = _Tally("format")
    parsed = _parse(plan, fmt)
    results = {"format": fmt.result()}
    results["mesh"], tri, used_mesh = _check_mesh(parsed, mesh_path, plan_dir)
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
    results["ik_claims"] = _check_ik_claims(parsed)
    results["ik_fk"] = _check_ik_fk(parsed, plan_dir)
    from .check_collision import check_collision

    results["collision"] = check_collision(parsed, plan.get("robot"), tri, plan_dir)
    checks = tuple(results[n] for n in CHECK_NAMES)
    return CheckReport(
        ok=all(c.ok for c in checks),
        checks=checks,
        plan_path=None if plan_path is None else str(plan_path),
        mesh_path=used_mesh,
    )
