"""The time model fitted to measured missions: ``stop_s`` and ``view_s`` from the stops' seconds.

The planner's objective prices a plan as ``stop_s * bases + view_s * views + route / drive_speed``
(:class:`optcover.config.options.TimeModel`). A measured mission (:class:`~optcover.mission.record.
Mission`, toppra-timed arm motions) says what each stop really took. Its seconds split into

- the drive along the leg (``drive_s``): the model's ``route / drive_speed`` term, left out here;
- a part per stop: ``settle_s``, the turns in place of the leg (``turn_s``: the model has no term
  for them) and the arm's motions out of and back into the drive pose (the first and last motion);
- a part per view: the arm's motions between consecutive views and the dwell at each (``capture_s``).

The fit is one linear least-squares problem over the stops of every mission given, with
non-negative unknowns (:func:`scipy.optimize.nnls`)::

    stop time_i = settle_i + turn_i + arm_i + capture_i  ~  stop_s + view_s * n_views_i

When every stop holds the same number of views the two unknowns cannot be told apart from the
stops' totals (any point of a line fits them equally well): the fit is then the ``components``
one, still a least-squares answer with the same residual.

``method="components"`` reads the split instead of regressing the totals: ``stop_s`` is the mean
per-stop part, ``view_s`` the per-view parts' seconds per view. Its estimate of a mission's total
is exact (the sums agree), and a stop's turns and its motions out and back count per stop whatever
views the stops hold; least squares attributes to ``view_s`` whatever grows with a stop's views
(stops with more views tend to lie farther round the structure: longer turns and reaches), the
per-stop seconds then look cheaper than a new stop costs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .record import Mission

__all__ = ["StopTime", "TimeFit", "fit_stop_times", "fit_time_model", "stop_times"]

#: Smallest cost :meth:`TimeFit.costs` gives (seconds): ``TimeModel`` costs must be positive.
MIN_COST_S = 0.01


@dataclass(frozen=True)
class StopTime:
    """The measured seconds of one stop, split as the time model sees them.

    Attributes
    ----------
    n_views : int
    fixed_s : float, seconds
        The per-stop part: settling, the leg's turns, the motions out of and back into the
        drive pose.
    views_s : float, seconds
        The per-view part: the motions between consecutive views and the captures.
    drive_s : float, seconds
        The leg's drive (not fitted: the model's ``route / drive_speed``).
    leg_m : float, metres
    """

    n_views: int
    fixed_s: float
    views_s: float
    drive_s: float = 0.0
    leg_m: float = 0.0

    @property
    def total_s(self) -> float:
        """The stop's seconds the fit explains: ``fixed_s + views_s`` (the drive left out)."""
        return self.fixed_s + self.views_s


@dataclass(frozen=True)
class TimeFit:
    """``stop_s`` and ``view_s`` fitted to measured stops.

    Attributes
    ----------
    stop_s, view_s : float, seconds
        The fit (non-negative; a cost of the planner's time model must be positive, see
        :meth:`costs`).
    residual_s : float, seconds
        Root mean square over the stops of ``stop time - (stop_s + view_s * n_views)``.
    max_residual_s : float, seconds
        The largest such difference, in absolute value.
    n_stops, n_views : int
        Stops fitted and the views they hold.
    method : {"least_squares", "components"}
        ``least_squares``: the non-negative least-squares fit of both; ``components``: the mean
        per-stop part and the per-view parts per view (asked for, or the stops all hold the same
        number of views; see the module docstring).
    drive_speed : float or None, m/s
        The drive's measured speed (legs' metres over their drive seconds; None without a leg):
        informational, the fit keeps the options' ``drive_speed``.
    """

    stop_s: float
    view_s: float
    residual_s: float
    max_residual_s: float
    n_stops: int
    n_views: int
    method: str
    drive_speed: float | None = None

    def costs(self, floor: float = MIN_COST_S) -> tuple[float, float]:
        """``(stop_s, view_s)`` as time-model costs: rounded to the millisecond and each at least
        ``floor`` seconds (the options refuse a cost of 0)."""
        return tuple(max(round(float(x), 3), floor) for x in (self.stop_s, self.view_s))

    def to_json(self) -> dict:
        return {
            "stop_s": float(self.stop_s),
            "view_s": float(self.view_s),
            "residual_s": float(self.residual_s),
            "max_residual_s": float(self.max_residual_s),
            "n_stops": int(self.n_stops),
            "n_views": int(self.n_views),
            "method": self.method,
            "drive_speed": None if self.drive_speed is None else float(self.drive_speed),
        }


def stop_times(mission: Mission) -> list[StopTime]:
    """Each stop of ``mission`` as the fit reads it (see the module docstring)."""
    out = []
    for stop in mission.stops:
        durations = [m.trajectory.duration for m in stop.motions]
        out_and_back = durations[0] + durations[-1] if len(durations) >= 2 else sum(durations)
        # arm_s is the motions' sum: what is not out and back is between views
        between = max(float(stop.arm_s) - out_and_back, 0.0)
        out.append(
            StopTime(
                n_views=len(stop.views),
                fixed_s=float(stop.settle_s) + float(stop.turn_s) + out_and_back,
                views_s=between + float(stop.capture_s),
                drive_s=float(stop.drive_s),
                leg_m=float(stop.leg_m),
            )
        )
    return out


#: The fits :func:`fit_stop_times` knows (see the module docstring).
METHODS = ("least_squares", "components")


def fit_stop_times(stops: Sequence[StopTime], method: str = "least_squares") -> TimeFit:
    """Fit ``stop_s`` and ``view_s`` to measured stops (see the module docstring).

    Parameters
    ----------
    stops : sequence of StopTime
    method : {"least_squares", "components"}

    Raises
    ------
    ConfigError
        No stop to fit, a stop's seconds are not finite and non-negative, or an unknown method.
    """
    if method not in METHODS:
        raise ConfigError(f"calibration: unknown method {method!r}; valid: {', '.join(METHODS)}")
    stops = list(stops)
    if not stops:
        raise ConfigError("calibration: no measured stop to fit the time model to")
    n = np.array([s.n_views for s in stops], dtype=float)
    total = np.array([s.total_s for s in stops], dtype=float)
    parts = np.array([(s.fixed_s, s.views_s) for s in stops], dtype=float)
    if not (np.all(np.isfinite(parts)) and np.all(parts >= 0) and np.all(n >= 0)):
        raise ConfigError("calibration: a stop's measured seconds are not finite and non-negative")
    if method == "least_squares" and len(np.unique(n)) >= 2:
        from scipy.optimize import nnls

        (stop_s, view_s), _ = nnls(np.column_stack([np.ones_like(n), n]), total)
        method = "least_squares"
    else:  # the split read directly (with one view count, also the least-squares answer)
        views = float(n.sum())
        view_s = float(parts[:, 1].sum() / views) if views else 0.0
        stop_s = float(parts[:, 0].mean())
        method = "components"
    residual = total - (stop_s + view_s * n)
    legs = sum(s.leg_m for s in stops)
    drive = sum(s.drive_s for s in stops)
    return TimeFit(
        stop_s=float(stop_s),
        view_s=float(view_s),
        residual_s=float(np.sqrt(np.mean(residual**2))),
        max_residual_s=float(np.max(np.abs(residual))),
        n_stops=len(stops),
        n_views=int(n.sum()),
        method=method,
        drive_speed=float(legs / drive) if drive > 0 else None,
    )


def fit_time_model(missions: Mission | Sequence[Mission], method: str = "least_squares") -> TimeFit:
    """Fit ``stop_s`` and ``view_s`` to the stops of one or more measured missions.

    Parameters
    ----------
    missions : Mission or sequence of Mission
        E.g. :func:`optcover.mission.record.mission_from_json` of a plan's ``mission`` section.
    method : {"least_squares", "components"}
        See the module docstring.

    Returns
    -------
    TimeFit

    Raises
    ------
    ConfigError
        No mission, or missions without a stop.
    """
    if isinstance(missions, Mission):
        missions = [missions]
    return fit_stop_times([s for m in missions for s in stop_times(m)], method)
