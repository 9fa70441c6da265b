"""Building the capability map (:class:`~optcover.reach.capmap.CapabilityMap`) of a robot: camera
poses sampled by batched forward kinematics, binned, closed and eroded, cached on disk by a key of
the robot and the options."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..config.stages import CapabilityMapOptions
from ..errors import ConfigError
from ..parallel import Resource, runs_elsewhere
from ..robot.capsules import SelfScreen
from .capmap import MAP_FORMAT, CapabilityMap, in_boxes, validate_map_options
from .chain_fk import ChainKinematics
from .grid import Grid, angle_bins, close, erode_rz

logger = logging.getLogger(__name__)

__all__ = [
    "base_boxes",
    "build_auto",
    "build_samples",
    "capability_map",
    "default_cache_dir",
    "sample_camera_poses",
]

_CHUNK = 100_000  # samples per FK batch (part of the build: the random stream depends on it)

#: ``samples = "auto"``: the map of ``AUTO_START`` samples, then of twice as many (the same random
#: stream, extended), and so on, until its occupied cells (closed and eroded: the map the planner
#: uses) grow by less than ``AUTO_GROWTH`` over the map of half the samples, or ``AUTO_MAX``
#: samples are drawn.
#: Measured (the eroded map's growth over half its samples): the bundled robot's yaw-invariant
#: map +23.6 % at 1.5 M (so it stays at 1.5 M, the map it always had); PR2's +23.8 % at 12 M;
#: TIAGo's yaw-dependent map +104, +64, +40, +27, +19.5 % at 1.5, 3, 6, 12, 24 M (5.5 min to
#: build 24 M here, once). ``optcover robot check`` calls a map sparse above the same share.
AUTO_START = 1_500_000
AUTO_GROWTH = 0.25
AUTO_MAX = 24_000_000


def default_cache_dir() -> Path:
    """``$OPTCOVER_CACHE`` if set, else ``~/.cache/optcover/capmap``."""
    env = os.environ.get("OPTCOVER_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "optcover" / "capmap"


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


def base_boxes(robot_model) -> np.ndarray:
    """Axis-aligned boxes, in the base frame, of the collision shapes fixed to the root.

    Returns
    -------
    ndarray, shape (m, 2, 3), metres
        (min corner, max corner) per shape with ``joint == 0``.
    """
    model = robot_model.model
    boxes = []
    for s in robot_model.shapes:
        if s.joint != 0:
            continue
        M = model.frames[s.frame_id].placement  # joint 0: relative to the base frame
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = M.rotation, M.translation
        T = T @ s.origin
        R, c = T[:3, :3], T[:3, 3]
        if s.kind == "box":
            half = np.abs(R) @ (0.5 * np.asarray(s.size))
        elif s.kind == "cylinder":
            a = R[:, 2]
            half = 0.5 * s.size[1] * np.abs(a) + s.size[0] * np.sqrt(np.clip(1 - a * a, 0, 1))
        elif s.kind == "sphere":
            half = np.full(3, s.size[0])
        else:
            v = s.vertices @ R.T + c
            boxes.append((v.min(axis=0), v.max(axis=0)))
            continue
        boxes.append((c - half, c + half))
    return np.array(boxes, dtype=float).reshape(-1, 2, 3)


def sample_camera_poses(
    kin: ChainKinematics,
    boxes: np.ndarray,
    moving: np.ndarray,
    axis_index: int,
    axis_sign: float,
    rng: np.random.Generator,
    n: int,
    screen=None,
):
    """Camera poses of ``n`` random configurations, keeping those clear of floor and base (and
    of themselves, with ``screen``).

    Parameters
    ----------
    kin : ChainKinematics
    boxes : (m, 2, 3) float, metres
        The base body (:func:`base_boxes`).
    moving : (k,) bool
        Chain joint origins to check (those that move with q).
    axis_index, axis_sign
        The optical axis: column and sign of the camera frame's rotation.
    rng : numpy.random.Generator
    n : int
    screen : optcover.robot.capsules.SelfScreen or None
        Keeps only the configurations it clears of self-collision.

    Returns
    -------
    q : (m, nq) float
        The kept configurations.
    positions : (m, 3) float, metres
    directions : (m, 3) float, unit
        Camera poses in the base frame.
    """
    q = kin.sample(rng, n)
    keep, p, d = _camera_poses(kin, boxes, moving, axis_index, axis_sign, q)
    q = q[keep]
    if screen is None:
        return q, p, d
    clear = screen(q)
    return q[clear], p[clear], d[clear]


def _camera_poses(kin, boxes, moving, axis_index, axis_sign, q):
    """``(keep (m,) bool, positions (k, 3), directions (k, 3))``: which of configurations ``q``
    (m, nq) keep every moving joint origin and the camera above the floor and out of the base
    body, and the camera poses of those (base frame)."""
    origins, R, p = kin.forward(q)
    points = np.concatenate([origins[:, moving], p[:, None]], axis=1)
    keep = np.all(points[..., 2] >= 0, axis=1) & ~np.any(in_boxes(points, boxes), axis=1)
    return keep, p[keep], axis_sign * R[keep][:, :, axis_index]


# --------------------------------------------------------------------------------------------
# Building and caching
# --------------------------------------------------------------------------------------------


def _build_key(robot_model, options: CapabilityMapOptions) -> str:
    """sha256 of the URDF's content, camera, optical axis, joints and limits, the kinematics
    actually used (locked joints change placements, not names) and the build options."""
    spec = robot_model.spec
    model = robot_model.model
    h = hashlib.sha256()
    h.update(Path(spec.urdf).read_bytes())
    build = dataclasses.asdict(options)
    del build["erode"]  # applied after loading
    record = {
        "format": MAP_FORMAT,
        "chunk": _CHUNK,
        "camera_frame": spec.camera_frame,
        "optical_axis": spec.optical_axis,
        "joint_names": list(robot_model.joint_names),
        "lower": [float(v) for v in model.lowerPositionLimit],
        "upper": [float(v) for v in model.upperPositionLimit],
        "placements": [
            [round(float(v), 12) for v in np.ravel(M.homogeneous)] for M in model.jointPlacements
        ],
        "camera_placement": [
            round(float(v), 12)
            for v in np.ravel(model.frames[robot_model.camera_frame_id].placement.homogeneous)
        ],
        "base_boxes": np.round(base_boxes(robot_model), 12).tolist(),
        "options": build,
    }
    h.update(json.dumps(record, sort_keys=True).encode())
    return h.hexdigest()


def build_samples(robot_model, options: CapabilityMapOptions):
    """The stream of camera samples a map of ``options`` is built from, chunk by chunk.

    Yields
    ------
    done : int
        Configurations sampled so far (kept or not).
    q : (m, nq) float
        Kept configurations of this chunk.
    positions : (m, 3) float, metres
    directions : (m, 3) float, unit
        Their camera poses in the base frame (see :func:`sample_camera_poses`).
    """
    validate_map_options(options)
    kin = ChainKinematics(robot_model.model, robot_model.camera_frame_id)
    boxes = base_boxes(robot_model)
    rng = np.random.default_rng(options.seed)
    moving = kin.moving_origins(rng)
    screen = SelfScreen(robot_model) if options.self_clear else None
    done = 0
    while done < options.samples:
        m = min(_CHUNK, options.samples - done)
        q, p, d = sample_camera_poses(
            kin, boxes, moving, robot_model.axis_index, robot_model.axis_sign, rng, m, screen
        )
        done += m
        yield done, q, p, d


def _robot_from(spec):
    from ..robot import RobotModel

    return RobotModel.from_spec(spec)


def _bin_chunk(task, robot):
    """A task of the map's build on workers: the flat cells hit by a chunk of configurations,
    and how many of them were kept."""
    q, moving, grid, self_clear = task
    kin = ChainKinematics(robot.model, robot.camera_frame_id)
    screen = SelfScreen(robot) if self_clear else None
    return _chunk_cells(
        kin, base_boxes(robot), moving, robot.axis_index, robot.axis_sign, grid, q, screen
    )


def _chunk_cells(kin, boxes, moving, axis_index, axis_sign, grid, q, screen=None, occ=None):
    """``(flat cells (k,) int, kept)`` of configurations ``q`` (m, nq): the camera poses of those
    clear of floor and base (:func:`_camera_poses`; ``kept`` counts them) and, with ``screen``,
    of themselves, binned.

    The cells are those some configuration ``screen`` clears hits; only as many are screened as
    that needs: none in a cell already occupied (``occ``, the flat grid so far, when given), then
    one in each other cell, then the rest of the cells whose first was refused. The answer is the
    same as screening every one."""
    keep, p, d = _camera_poses(kin, boxes, moving, axis_index, axis_sign, q)
    _, index = grid.cells(p, d)
    flat = np.ravel_multi_index(index, grid.shape)
    kept = int(keep.sum())
    if screen is None:
        return np.unique(flat), kept
    q = q[keep]
    todo = np.arange(len(flat)) if occ is None else np.flatnonzero(~occ.flat[flat])
    cells, first = np.unique(flat[todo], return_index=True)
    clear = screen(q[todo[first]])
    hit = [cells[clear]]
    refused = np.isin(flat[todo], cells[~clear])
    refused[first[~clear]] = False  # screened already
    rest = todo[refused]
    if len(rest):
        hit.append(flat[rest[screen(q[rest])]])
    return np.unique(np.concatenate(hit)), kept


class _Stream:
    """The map's samples, drawn chunk by chunk from one random stream (``options.seed``) and
    binned into the raw occupancy grid (before closing); :meth:`extend` draws more, so the map of
    N samples is the same built at once or by extension, here or on ``executor``'s workers (the
    configurations are drawn here, the workers bin them)."""

    def __init__(self, robot_model, options, grid, executor=None, progress=None):
        self.robot = robot_model
        self.kin = ChainKinematics(robot_model.model, robot_model.camera_frame_id)
        self.boxes = base_boxes(robot_model)
        self.rng = np.random.default_rng(options.seed)
        self.moving = self.kin.moving_origins(self.rng)
        self.grid = grid
        self.screen = SelfScreen(robot_model) if options.self_clear else None
        self.occ = np.zeros(grid.shape, dtype=bool)
        self.done = self.kept = 0
        self.executor = executor if runs_elsewhere(executor) else None
        self.progress = progress

    def extend(self, total: int) -> None:
        """Draw and bin samples until ``total`` have been drawn."""
        if self.executor is not None:
            self._extend_on_workers(total)
            return
        robot = self.robot
        while self.done < total:
            m = min(_CHUNK, total - self.done)
            q = self.kin.sample(self.rng, m)
            cells, kept = _chunk_cells(
                self.kin, self.boxes, self.moving, robot.axis_index, robot.axis_sign, self.grid, q,
                self.screen, self.occ,
            )  # fmt: skip
            self.occ.flat[cells] = True
            self.kept += kept
            self.done += m
            if self.progress is not None:
                self.progress(self.done, total)

    def _extend_on_workers(self, total: int) -> None:
        start, tasks = self.done, []
        screened = self.screen is not None
        while self.done < total:
            m = min(_CHUNK, total - self.done)
            tasks.append((self.kin.sample(self.rng, m), self.moving, self.grid, screened))
            self.done += m
        spec = self.robot.spec
        robot = Resource("robot-model", _robot_from, spec, local=self.robot,
                         parts=(repr(spec), Path(spec.urdf).read_bytes()))  # fmt: skip
        report = None
        if self.progress is not None:
            span, progress = total - start, self.progress
            report = lambda k, n: progress(start + k * span // n, total)  # noqa: E731
        for cells, n in self.executor.map(_bin_chunk, tasks, {"robot": robot}, progress=report):
            self.occ.flat[cells] = True
            self.kept += n

    def cells(self, erode: int) -> int:
        """Occupied cells of the map so far, closed and eroded as the map will be."""
        return int(erode_rz(close(self.occ, self.grid), self.grid, erode).sum())


def _grid(robot_model, options) -> Grid:
    kin = ChainKinematics(robot_model.model, robot_model.camera_frame_id)
    bound = kin.reach_bound()
    n_phi = 0 if kin.yaw_invariant() else angle_bins(360.0, options.yaw_step_deg)
    return Grid(
        r_step=float(options.r_step),
        z_step=float(options.z_step),
        n_r=math.ceil(bound / options.r_step) + 1,
        n_z=math.ceil(bound / options.z_step) + 1,
        n_el=angle_bins(180.0, options.angle_step_deg),
        n_az=angle_bins(360.0, options.angle_step_deg),
        n_phi=n_phi,
    )


def _finish(robot_model, options, stream, build_key) -> CapabilityMap:
    closed = close(stream.occ, stream.grid)
    logger.info(
        "capability map: %d of %d samples kept, %d cells hit, %d after closing (grid %s)",
        stream.kept, stream.done, int(stream.occ.sum()), int(closed.sum()), stream.grid.shape,
    )  # fmt: skip
    return CapabilityMap(
        closed, stream.grid, options, build_key, base_boxes(robot_model), stream.kept
    )


def _build(robot_model, options, build_key, progress, executor=None) -> CapabilityMap:
    stream = _Stream(robot_model, options, _grid(robot_model, options), executor, progress)
    stream.extend(options.samples)
    return _finish(robot_model, options, stream, build_key)


def build_auto(
    robot_model, options, progress=None, executor=None, start=AUTO_START, growth_below=AUTO_GROWTH,
    most=AUTO_MAX,
):  # fmt: skip
    """``(map, record)``: the map of ``samples = "auto"`` (uncached; :func:`capability_map`
    caches it): ``start`` samples, doubled until the occupied cells (closed and eroded) grow by
    less than ``growth_below`` over the map of half the samples, or until doubling would pass
    ``most``.

    Returns
    -------
    CapabilityMap
        Its options hold the samples chosen: it is the map of that many samples.
    record : dict
        ``{"samples", "growth", "converged"}``.
    """
    stream = _Stream(robot_model, options, _grid(robot_model, options), executor, progress)
    n = int(start)
    stream.extend(n // 2)
    half = stream.cells(options.erode)
    while True:
        stream.extend(n)
        cells = stream.cells(options.erode)
        growth = (cells - half) / max(half, 1)
        logger.info(
            "capability map, samples = auto: %d samples, %d cells (+%.1f %% over half of them)",
            n, cells, 100 * growth,
        )  # fmt: skip
        if growth < growth_below or 2 * n > most:
            break
        half, n = cells, 2 * n
    converged = growth < growth_below
    if not converged:
        logger.warning(
            "capability map, samples = auto: %d samples still grew the occupied cells by %.1f %% "
            "(converged: < %g %%); the map is used as it is",
            n, 100 * growth, 100 * growth_below,
        )  # fmt: skip
    chosen = dataclasses.replace(options, samples=n)
    built = _finish(robot_model, chosen, stream, _build_key(robot_model, chosen))
    return built, {"samples": n, "growth": float(growth), "converged": bool(converged)}


def capability_map(
    robot_model,
    options: CapabilityMapOptions | None = None,
    cache_dir=None,
    progress: Callable[[int, int], None] | None = None,
    executor=None,
) -> CapabilityMap:
    """The capability map of a robot, from the disk cache or built (and then cached).

    Parameters
    ----------
    robot_model : optcover.robot.RobotModel
    options : CapabilityMapOptions or None
    cache_dir : str or Path or None
        None: :func:`default_cache_dir`. The file is named by the key, which covers the URDF's
        content, the camera frame and axis, the joints and their limits and placements, and the
        options except ``erode`` (erosion is applied after loading).
    progress : callable or None
        ``progress(done, total)`` in samples while building (not called on a cache hit).
    executor : optcover.parallel.Executor, optional
        Where a build runs the forward kinematics (None: here); the map is the same.

    Returns
    -------
    CapabilityMap
        A corrupt cache file is rebuilt (with a warning).
    """
    options = CapabilityMapOptions() if options is None else options
    validate_map_options(options)
    cache = default_cache_dir() if cache_dir is None else Path(cache_dir)
    if options.samples == "auto":
        return _auto_map(robot_model, options, cache, progress, executor)
    key = _build_key(robot_model, options)
    path = cache / f"capmap-{key}.npz"
    if path.is_file():
        try:
            cached = CapabilityMap.load(path)
        except ConfigError as exc:
            logger.warning("rebuilding the capability map: %s", exc)
        else:
            if cached._build_key == key:
                logger.debug("capability map from %s", path)
                return cached.eroded(options.erode)
            logger.warning("rebuilding the capability map: %s holds another key", path)
    built = _build(robot_model, options, key, progress, executor)
    _save(built, path)
    return built


def _save(built: CapabilityMap, path: Path) -> None:
    try:
        built.save(path)
    except OSError as exc:
        logger.warning("cannot cache the capability map in %s: %s", path, exc)


def _auto_map(robot_model, options, cache: Path, progress, executor) -> CapabilityMap:
    """The map of ``samples = "auto"``: the samples chosen are cached beside the maps
    (``capmap-auto-KEY.json``), the map itself as the map of that many samples."""
    index = cache / f"capmap-auto-{_build_key(robot_model, options)}.json"
    record = None
    if index.is_file():
        try:
            record = json.loads(index.read_text())
            n = int(record["samples"])
        except (OSError, ValueError, KeyError, TypeError):
            logger.warning("rebuilding the capability map: %s is not readable", index)
            record = None
    if record is not None:
        built = capability_map(
            robot_model, dataclasses.replace(options, samples=n), cache, progress, executor
        )
    else:
        built, record = build_auto(robot_model, options, progress, executor)
        _save(built, cache / f"capmap-{_build_key(robot_model, built.options)}.npz")
        try:
            index.write_text(json.dumps(record))
        except OSError as exc:
            logger.warning("cannot cache the capability map's samples in %s: %s", index, exc)
    built.auto = dict(record)
    return built
