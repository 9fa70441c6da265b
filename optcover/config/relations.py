"""Relations between fields of :class:`optcover.config.options.PlannerOptions` that no single
field's constraint can state (see ``_relations`` there)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError


@dataclass(frozen=True)
class Calibration:
    """A relation of PlannerOptions: ``time_model.calibrate`` fits the time model to the measured
    mission of the joint pipeline's ``time`` objective, so it needs all four."""

    def check(self, obj, prefix: str = "") -> None:
        if not obj.time_model.calibrate:
            return
        needs = [
            (obj.pipeline == "joint", f"the joint pipeline (not --pipeline {obj.pipeline})"),
            (obj.objective == "time", f"--objective time (not {obj.objective})"),
            (obj.verify, "the robot model (not --no-verify)"),
            (obj.mission.enabled, "the executable mission (not --no-mission)"),
        ]
        missing = [what for ok, what in needs if not ok]
        if missing:
            raise ConfigError(
                "--calibrate (time_model.calibrate) fits the time model to the measured mission: "
                f"it needs {' and '.join(missing)}"
            )
