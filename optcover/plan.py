"""The result of a planning run and its JSON form, ``plan.json`` (format ``optcover.plan/1``).

Keys and what they mean (a contract other tools re-check; units metres, angles in degrees unless a key
says radians):

- ``mesh``: ``path`` (absolute; null for an in-memory mesh), ``n_faces`` (faces as trimesh loads the
  file), ``sha256`` of the file's bytes (null for an in-memory mesh), ``scale`` applied to its
  vertices, ``watertight``.
- ``sensor``: ``d_min``, ``d_max``, ``incidence_deg``, ``fov_deg`` (full apex angle of the view cone).
- ``robot``: ``radius``, ``arm_reach``, ``arm_base_height``, ``body_height`` (the geometry every check
  uses), ``urdf``, ``camera_frame``, ``optical_axis``, ``spec`` (robot config TOML), and with a robot
  model (``RobotSpec.to_json``) ``package_dirs``, ``base_link``, ``arm_joints``, ``locked_joints``
  ({name: value}), ``srdf`` (null or a path: its ``disable_collisions`` pairs are not checked) and
  ``ignore_collision_pairs`` ([[link, link], ...]).
- ``strategy``, ``seed``; ``cover``: the set cover's ``status`` (``OPTIMAL``, ``FEASIBLE``,
  ``TIME_LIMIT``), ``objective``, ``lower_bound`` (proven, over the candidates allowed in the last
  round), ``gap``, ``solver``, ``time_s``, ``n_candidates`` (the pool, including candidates the repair
  loop added) and ``n_candidates_allowed`` (those not dropped).
- ``points``: ``positions``, ``normals`` (unit), ``face`` (face index as trimesh loads the file),
  ``area`` (m^2 each point stands for).
- ``viewpoints``, in execution order: ``position``, ``direction`` (unit optical axis), ``base`` (index
  into ``bases``), ``sees`` (every point visible from it under the sensor model, not only those it
  newly covers), ``seed_point`` (the point whose view cone it was sampled in), ``candidate`` (its row
  in the visibility matrix), and when verified ``ik``: ``ok``, ``q`` (configuration of the model
  ``pinocchio.buildModelFromUrdf(urdf)`` builds from the URDF as shipped: locked joints at their
  values, continuous joints as cos, sin), ``position_error_m``, ``angle_error_deg`` (by forward
  kinematics), ``collision_free``.
- ``bases``, in route order: ``position`` [x, y], ``yaw`` (radians about z; the robot's root frame
  stands at (x, y, 0) turned by yaw), ``viewpoints`` (indices), ``margin`` (smallest ``arm_reach -
  distance`` from the shoulder to its viewpoints, m), ``status`` (how it was placed: a cvxpy status,
  ``ROADMAP_NODE`` or ``VERIFIED_POSE``), ``clearance_m`` (distance to the footprint).
- ``route``: ``order`` (base indices), ``path`` (floor polyline through the bases), ``length_m``,
  ``legs`` (``from``, ``to``, ``length_m``, ``path`` between consecutive bases), ``complete``.
- ``coverage``: ``n_points``, ``covered`` (points seen by at least one viewpoint), ``uncoverable``
  (indices of the points no viewpoint sees), ``uncoverable_reason`` (one string per uncoverable point),
  ``area_fraction`` (covered area / total area).
- ``verification``: ``ik`` and ``collision`` (whether viewpoints were verified by the robot model),
  ``verified``, ``rounds``, ``dropped_candidates``, ``dropped_reasons``, ``ik_checks``.
- ``timings_s``: seconds per stage; ``options``: the full effective configuration; ``stats``: pool
  and base counts; ``linkage``: the complete-linkage matrix (scipy) of the last clustering.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PlanFormatError

FORMAT = "optcover.plan/1"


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

    @property
    def covered_fraction(self) -> float:
        n = self.coverage["n_points"]
        return self.coverage["covered"] / n if n else 1.0

    def to_dict(self) -> dict:
        out = {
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
                    "sees": list(v.sees),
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
        return _plain(out)

    def to_json(self, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, path: str | Path) -> Path:
        """Write ``plan.json`` atomically (temporary file, then rename)."""
        return write_atomic(path, self.to_json())

    @classmethod
    def from_dict(cls, data: dict) -> Plan:
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise PlanFormatError(f"not an {FORMAT} plan")
        known = {
            "format", "units", "mesh", "sensor", "robot", "strategy", "seed", "cover", "points",
            "viewpoints", "bases", "coverage", "timings_s", "options",
        }  # fmt: skip
        try:
            vkeys = {"position", "direction", "base", "sees", "seed_point"}
            bkeys = {"position", "yaw", "viewpoints", "margin"}
            viewpoints = tuple(
                Viewpoint(
                    tuple(v["position"]), tuple(v["direction"]), int(v["base"]), tuple(v["sees"]),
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
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFormatError(f"malformed {FORMAT} plan: {exc!r}") from None

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise PlanFormatError(f"cannot read plan {path}: {exc.strerror or exc}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PlanFormatError(f"{path} is not JSON: {exc}") from None
        return cls.from_dict(data)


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
