"""The arm's reach: an orientation-aware capability map, built once per robot and cached on disk.

The map answers "can the camera of a robot whose base stands at (x, y, yaw) be at this position,
looking along this direction?" without inverse kinematics. It is an occupancy grid over

* ``r``: horizontal distance of the camera from the base centre (bins of ``r_step`` from 0),
* ``z``: height of the camera above the floor (bins of ``z_step`` from 0),
* the optical axis in the *bearing frame* (x horizontal from the base centre towards the camera,
  z up): elevation in [-90, 90] degrees and azimuth in (-180, 180] (bins of at most
  ``angle_step_deg``),
* and, only when the reach depends on the base yaw (:attr:`CapabilityMap.yaw_invariant` False), a
  leading dimension: the camera's bearing ``phi = atan2(y, x)`` in the base frame (bins of at most
  ``yaw_step_deg``).

It is built from forward kinematics (:class:`~optcover.reach.chain_fk.ChainKinematics`) of
``samples`` configurations uniform within the joint limits. A sample is dropped when a moving
joint origin of the camera's chain, or the camera, is under the floor (z < 0) or inside the base
body (the axis-aligned boxes, in the base frame, of the collision shapes fixed to the root), and
(``self_clear``, the default) when the robot's capsules do not prove it clear of itself and the
floor (:class:`~optcover.robot.capsules.SelfScreen`): the arm folded into its base, a wheel or
itself. Measured on the bundled tank with the mission: of the pairs the verifier checked, 38 %
passed on a map without that screen (seed 2), 65 % with it (seeds 1 and 11).

Holes: uniform sampling leaves some cells inside the reachable set empty (about one sample per
cell on average for the bundled robot). Every cell hit by a sample is occupied, then a
morphological closing (dilation, then erosion, by one bin along each axis separately, azimuth and
bearing wrapping round) fills empty cells enclosed by occupied ones; it never removes a cell.
Then the map is *eroded* by ``erode`` bins in ``r`` and ``z``: a cell stays when every cell within
``erode`` bins of it in both is occupied, so a pose the map accepts lies well inside what the arm
reaches rather than on its boundary, where IK fails (measured in ``experiments/bench_capmap.py``).
The map ignores collision with the structure, the parking tolerance and the robot's own links
in the camera's view; the planner's IK + collision check (:mod:`optcover.robot.verifier`) has
the last word.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from ..config.constraints import validate
from ..config.stages import CapabilityMapOptions
from ..errors import ConfigError
from .grid import Grid, erode_rz

logger = logging.getLogger(__name__)

__all__ = ["CapabilityMap", "MAP_FORMAT", "in_boxes", "validate_map_options"]

MAP_FORMAT = 1  # bump when the build changes what a key stands for


def validate_map_options(options: CapabilityMapOptions) -> None:
    if not isinstance(options, CapabilityMapOptions):
        raise ConfigError(f"options must be CapabilityMapOptions, got {type(options).__name__}")
    validate(options, prefix="CapabilityMapOptions.")


def in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """points (..., 3) -> (...) bool: strictly inside any box."""
    inside = np.zeros(points.shape[:-1], dtype=bool)
    for lo, hi in boxes:
        inside |= np.all((points > lo) & (points < hi), axis=-1)
    return inside


# --------------------------------------------------------------------------------------------
# The map
# --------------------------------------------------------------------------------------------


class CapabilityMap:
    """Occupancy grid of the camera poses the arm reaches (see the module docstring).

    Build it with :func:`capability_map`; :meth:`load` reads a saved one.

    Attributes
    ----------
    options : CapabilityMapOptions
    key : str
        sha256 (hex) of what the map was built from (robot, camera, limits, options).
    yaw_invariant : bool
        True: the grid has no bearing dimension (the map holds for every base yaw).
    samples_kept : int
        Samples clear of the floor and the base body.
    auto : dict or None
        For ``samples = "auto"``: ``{"samples", "growth", "converged"}``, the samples chosen and
        the growth of the occupied cells (closed and eroded) over the map of half of them; None
        otherwise.
    """

    auto: dict | None = None

    def __init__(
        self,
        closed: np.ndarray,
        grid: Grid,
        options: CapabilityMapOptions,
        build_key: str,
        boxes: np.ndarray,
        samples_kept: int,
    ):
        validate_map_options(options)
        self._closed = closed
        self._grid = grid
        self.options = options
        self._build_key = build_key
        self._boxes = np.asarray(boxes, dtype=float).reshape(-1, 2, 3)
        # no point this far (horizontally) from the base centre lies in a box, at any yaw
        corner = np.abs(self._boxes[:, :, :2]).max(axis=1)
        self._box_reach = float(np.hypot(corner[:, 0], corner[:, 1]).max(initial=0.0))
        self.samples_kept = int(samples_kept)
        self.yaw_invariant = grid.n_phi == 0
        self.occupancy = erode_rz(closed, grid, options.erode)
        self.occupancy.setflags(write=False)
        self.key = hashlib.sha256(f"{build_key}:erode={options.erode}".encode()).hexdigest()

    @property
    def shape(self) -> tuple[int, ...]:
        """``([n_phi,] n_r, n_z, n_elevation, n_azimuth)``."""
        return self._grid.shape

    @property
    def occupied_fraction(self) -> float:
        """Share of the grid's cells that are occupied."""
        return float(self.occupancy.mean())

    def _occupied_rz(self) -> tuple[np.ndarray, np.ndarray]:
        ax_r = 0 if self.yaw_invariant else 1
        others = tuple(a for a in range(self.occupancy.ndim) if a not in (ax_r, ax_r + 1))
        rz = self.occupancy.any(axis=others)
        return np.flatnonzero(rz.any(axis=1)), np.flatnonzero(rz.any(axis=0))

    @property
    def max_radius(self) -> float:
        """Outer edge (metres) of the farthest occupied cell in ``r``; 0 for an empty map."""
        r, _ = self._occupied_rz()
        return float((r[-1] + 1) * self._grid.r_step) if r.size else 0.0

    @property
    def z_range(self) -> tuple[float, float]:
        """(lowest, highest) edge (metres) of occupied cells in ``z``; (0, 0) for an empty map."""
        _, z = self._occupied_rz()
        if not z.size:
            return (0.0, 0.0)
        return (float(z[0] * self._grid.z_step), float((z[-1] + 1) * self._grid.z_step))

    def eroded(self, erode: int) -> CapabilityMap:
        """The same build eroded by ``erode`` bins instead (cheap: no sampling)."""
        options = dataclasses.replace(self.options, erode=erode)
        return CapabilityMap(
            self._closed, self._grid, options, self._build_key, self._boxes, self.samples_kept
        )

    def reaches(self, base_xy, base_yaw, positions, directions) -> np.ndarray:
        """Whether each camera pose is in the map from its base pose (elementwise pairs).

        Parameters
        ----------
        base_xy : (n, 2) float, metres
        base_yaw : (n,) float, radians
        positions : (n, 3) float, metres, world
        directions : (n, 3) float, world; normalised here, must be non-zero

        Returns
        -------
        (n,) bool
            False also for a camera inside the base body.
        """
        xy, p, d = self._pairs(base_xy, positions, directions)
        yaw = _yaws(base_yaw, len(xy))
        return self._reach_table(xy, yaw[:, None], p, d)[:, 0]

    def reaches_yaws(self, base_xy, yaws, positions, directions) -> np.ndarray:
        """Whether each camera pose is in the map from its base position at each of ``yaws``.

        The same answers as :meth:`reaches` for every (pair, yaw), computed once per pair for
        everything but the bearing (a base grid with several yaws per cell).

        Parameters
        ----------
        base_xy : (n, 2) float, metres
        yaws : (k,) float, radians
        positions : (n, 3) float, metres, world
        directions : (n, 3) float, world; normalised here, must be non-zero

        Returns
        -------
        (n, k) bool
        """
        return self._yaws_table(base_xy, yaws, positions, directions)[0]

    def _yaws_table(self, base_xy, yaws, positions, directions, interior=None):
        """``(reached (n, k), inner (n, k) or None)``: :meth:`reaches_yaws`, the arguments
        validated and the yaws broadcast, and with ``interior`` whether each pose lies in one of
        its cells (as :meth:`_reach_table` sets it)."""
        xy, p, d = self._pairs(base_xy, positions, directions)
        yaws = np.asarray(yaws, dtype=float).reshape(-1)
        if not np.all(np.isfinite(yaws)):
            raise ConfigError("yaws must be finite numbers")
        table = np.broadcast_to(yaws, (len(xy), len(yaws)))
        inner = None if interior is None else np.zeros(table.shape, dtype=bool)
        return self._reach_table(xy, table, p, d, interior, inner), inner

    def cell_index(self, base_xy, base_yaw, positions, directions) -> np.ndarray:
        """The map cell of each camera pose relative to its base pose (elementwise pairs).

        Two pairs in one cell are the same pose for the map, to within a bin: what IK and the
        robot's own links do to one (as measured on the bunny: 56 % of the other poses of a cell
        where one failed fail too, against 3 % of those of a cell where one passed) says much of
        the other.

        Parameters
        ----------
        base_xy : (n, 2) float, metres
        base_yaw : (n,) float, radians
        positions : (n, 3) float, metres, world
        directions : (n, 3) float, world; non-zero

        Returns
        -------
        (n,) int64
            Flat index into :attr:`occupancy`'s cells; -1 for a pose outside the grid.
        """
        xy, p, d = self._pairs(base_xy, positions, directions)
        yaw = _yaws(base_yaw, len(xy))
        _, _, phi, inside, index = self._frame(xy, p, d)
        if not self.yaw_invariant:
            index = (self._grid.bearing_bins(phi[inside] - yaw[inside]),) + index
        out = np.full(len(xy), -1, dtype=np.int64)
        out[inside] = np.ravel_multi_index(index, self.occupancy.shape)
        return out

    def _pairs(self, base_xy, positions, directions):
        """Validated ``(base_xy, positions, unit directions)`` of equal lengths."""
        xy = _array("base_xy", base_xy, 2)
        n = len(xy)
        p = _array("positions", positions, 3)
        d = _array("directions", directions, 3)
        if len(p) != n or len(d) != n:
            raise ConfigError(
                f"base_xy, positions and directions must have the same length, got "
                f"{n}, {len(p)}, {len(d)}"
            )
        norm = np.linalg.norm(d, axis=1)
        if np.any(norm < 1e-12):
            raise ConfigError("directions must be non-zero")
        return xy, p, d / norm[:, None]

    def _frame(self, xy, p, d):
        """Each pair's offset ``rel`` (n, 2), horizontal distance ``r``, world bearing ``phi`` and
        its cell but the bearing's (:meth:`Grid.frame_cells`: ``inside``, ``index``)."""
        rel = p[:, :2] - xy
        r = np.hypot(rel[:, 0], rel[:, 1])
        phi = np.arctan2(rel[:, 1], rel[:, 0])
        inside, index = self._grid.frame_cells(r, p[:, 2], phi, d)
        return rel, r, phi, inside, index

    def interior(self, shift: float) -> np.ndarray | None:
        """The cells of a yaw-invariant map whose every camera pose the map also reaches from
        every base position within ``shift`` metres (horizontally, the yaw unchanged) of the one
        it is asked from: ``(n_r, n_z, n_elevation, n_azimuth)`` bool, None for a map with a
        bearing dimension.

        Moving the base by at most ``shift`` changes neither the camera's height nor its optical
        axis's elevation; it changes the horizontal distance by at most ``shift`` (at most
        ``ceil(shift / r_step)`` bins) and the bearing, so the azimuth in the bearing frame, by at
        most ``asin(shift / r)`` (at most as many azimuth bins, wrapping round). A cell is interior
        when every cell within those bins is occupied (the angle bound taken at the cell's
        nearest ``r``), its farthest ``r`` bin lies in the grid, and its nearest ``r`` is farther
        than ``shift`` beyond the base body (so no moved pose lies in a box of it). A sufficient
        test, not a necessary one: :class:`~optcover.reach.tolerant.TolerantReach` asks the moved
        base poses only about the poses outside these cells. In the two elevation bins at the
        poles the whole azimuth ring must be occupied: a vertical axis has no heading, and its
        azimuth bin jumps by half a turn as the bearing crosses a quadrant."""
        shift = float(shift)
        if not math.isfinite(shift) or shift < 0:
            raise ConfigError(f"the interior's shift must be a finite distance >= 0, got {shift}")
        if not self.yaw_invariant:
            return None
        g, occ = self._grid, self.occupancy
        shift = shift * (1.0 + 1e-9) + 1e-12  # rounding of the moved poses' distances
        k_r = math.ceil(shift / g.r_step)
        width = 2 * math.pi / g.n_az
        out = np.zeros_like(occ)
        for i in range(g.n_r):
            near = i * g.r_step  # metres: the cell's nearest horizontal distance
            if near - shift <= self._box_reach or i + k_r >= g.n_r:
                continue
            band = occ[i - k_r : i + k_r + 1].all(axis=0)  # i >= k_r: near > shift
            k_az = math.ceil(math.asin(shift / near) / width)
            if 2 * k_az + 1 >= g.n_az:
                out[i] = band.all(axis=-1, keepdims=True)
                continue
            cell = band.copy()
            for step in range(1, k_az + 1):
                cell &= np.roll(band, step, axis=-1) & np.roll(band, -step, axis=-1)
            for pole in {0, g.n_el - 1}:
                cell[:, pole] = band[:, pole].all(axis=-1, keepdims=True)
            out[i] = cell
        return out

    def reaches_yaws_within(
        self, base_xy, yaws, positions, directions, interior: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reaches_yaws`, and whether each pose lies in a cell of ``interior`` (of
        :meth:`interior`; a yaw-invariant map only): ``(reached (n, k) bool, inner (n, k)
        bool)``, one computation of the poses' cells for both."""
        if not self.yaw_invariant:
            raise ConfigError("interior cells hold for a yaw-invariant map only")
        if np.shape(interior) != self.occupancy.shape:
            raise ConfigError(
                f"interior must have the map's shape {self.occupancy.shape}, got "
                f"{np.shape(interior)}"
            )
        return self._yaws_table(base_xy, yaws, positions, directions, interior)

    def _reach_table(self, xy, yaws, p, d, interior=None, inner=None) -> np.ndarray:
        """``(n, k)`` bool: pair i reached from yaw ``yaws[i, t]``. The horizontal distance, height
        and optical axis in the bearing frame do not depend on the yaw: only the bearing's bin and
        the base body's test are computed per yaw. With ``interior`` (yaw-invariant maps):
        ``inner (n, k)`` is set to whether each pose lies in one of its cells."""
        n, k = yaws.shape
        rel, r, phi, inside, index = self._frame(xy, p, d)
        out = np.zeros((n, k), dtype=bool)
        if self.yaw_invariant:
            out[inside] = self.occupancy[index][:, None]
            if interior is not None:
                inner[inside] = interior[index][:, None]
        else:
            i_phi = self._grid.bearing_bins(phi[inside][:, None] - yaws[inside])
            out[inside] = self.occupancy[(i_phi,) + tuple(ix[:, None] for ix in index)]
        # the base body: only for poses reached and near enough to lie in one of its boxes
        near = np.flatnonzero(out.any(axis=1) & (r < self._box_reach))
        if len(near):
            c, s = np.cos(yaws[near]), np.sin(yaws[near])
            rx, ry = rel[near, 0, None], rel[near, 1, None]
            z = np.broadcast_to(p[near, 2, None], c.shape)
            p_b = np.stack([c * rx + s * ry, -s * rx + c * ry, z], axis=-1)
            out[near] &= ~in_boxes(p_b, self._boxes)
        return out

    def sample_poses(
        self, rng: np.random.Generator, n: int, within: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Random camera poses in occupied cells, in the base frame (for experiments).

        Each pose picks an occupied cell (and, if given, one where ``within``, a bool array of
        :attr:`shape`, is True) uniformly, then a point uniform in its ``r`` and ``z``
        (and bearing) ranges and a direction uniform over its patch of the sphere. A pose inside
        the base body is drawn again, so every pose is one :meth:`reaches` accepts from the
        base at the origin with yaw 0.

        Returns
        -------
        positions : (n, 3) float, metres
        directions : (n, 3) float, unit
        """
        g = self._grid
        mask = self.occupancy
        if within is not None:
            within = np.asarray(within, dtype=bool)
            if within.shape != self.shape:
                raise ConfigError(f"within must have shape {self.shape}, got {within.shape}")
            mask = mask & within
        cells = np.argwhere(mask)
        if not len(cells):
            raise ConfigError("no occupied cell to sample a pose in")
        out_p, out_d = np.empty((0, 3)), np.empty((0, 3))
        while len(out_p) < n:
            c = cells[rng.integers(len(cells), size=n)]
            if g.n_phi:
                w = 2 * math.pi / g.n_phi
                phi = -math.pi + (c[:, 0] + rng.random(n)) * w
                c = c[:, 1:]
            else:
                phi = rng.uniform(-math.pi, math.pi, n)
            r = (c[:, 0] + rng.random(n)) * g.r_step
            z = (c[:, 1] + rng.random(n)) * g.z_step
            w_el, w_az = math.pi / g.n_el, 2 * math.pi / g.n_az
            lo, hi = (
                np.sin(-math.pi / 2 + c[:, 2] * w_el),
                np.sin(-math.pi / 2 + (c[:, 2] + 1) * w_el),
            )
            sin_el = lo + (hi - lo) * rng.random(n)
            cos_el = np.sqrt(1 - sin_el**2)
            az = phi - math.pi + (c[:, 3] + rng.random(n)) * w_az  # bearing frame -> base frame
            p = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
            d = np.column_stack([cos_el * np.cos(az), cos_el * np.sin(az), sin_el])
            keep = ~in_boxes(p, self._boxes)
            out_p, out_d = np.vstack([out_p, p[keep]]), np.vstack([out_d, d[keep]])
        return out_p[:n], out_d[:n]

    def save(self, path) -> None:
        """Write the map to an ``.npz`` file (atomically: a temporary file, then a rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        g = self._grid
        meta = {
            "format": MAP_FORMAT,
            "build_key": self._build_key,
            "options": dataclasses.asdict(self.options),
            "grid": dataclasses.asdict(g),
            "samples_kept": self.samples_kept,
        }
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(
                f,
                meta=np.array(json.dumps(meta)),
                closed=np.packbits(self._closed.reshape(-1)),
                boxes=self._boxes,
            )
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> CapabilityMap:
        """Read a map written by :meth:`save`.

        Raises
        ------
        ConfigError
            The file is missing or is not a capability map of this format.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["meta"]))
                packed, boxes = f["closed"], f["boxes"]
            if meta.get("format") != MAP_FORMAT:
                raise ValueError(f"format {meta.get('format')!r}, expected {MAP_FORMAT}")
            grid = Grid(**meta["grid"])
            size = math.prod(grid.shape)
            closed = np.unpackbits(packed, count=size).astype(bool).reshape(grid.shape)
            options = CapabilityMapOptions(**meta["options"])
            return cls(closed, grid, options, meta["build_key"], boxes, meta["samples_kept"])
        except ConfigError:
            raise
        except Exception as exc:  # any failure to read means: not a usable map
            raise ConfigError(f"{path}: not a capability map file: {exc}") from None

    def __repr__(self) -> str:
        return (
            f"CapabilityMap(shape={self.shape}, occupied={self.occupied_fraction:.3%}, "
            f"yaw_invariant={self.yaw_invariant}, max_radius={self.max_radius:.2f} m, "
            f"erode={self.options.erode}, key={self.key[:12]})"
        )


def _yaws(base_yaw, n: int) -> np.ndarray:
    """``base_yaw`` as ``n`` finite radians, else :class:`ConfigError`."""
    yaw = np.asarray(base_yaw, dtype=float).reshape(-1)
    if yaw.shape != (n,) or not np.all(np.isfinite(yaw)):
        raise ConfigError(f"base_yaw must be {n} finite numbers, got shape {yaw.shape}")
    return yaw


def _array(name: str, value, cols: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be numbers, got {value!r}") from None
    if a.ndim != 2 or a.shape[1] != cols:
        raise ConfigError(f"{name} must have shape (n, {cols}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be finite")
    return a
