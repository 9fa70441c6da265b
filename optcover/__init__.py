"""optcover: inspection planning for a mobile manipulator with a camera on its arm."""

from .config import PlannerOptions, RobotParams, SensorModel
from .errors import ConfigError, MeshError, OptcoverError, PlanFormatError, RobotError, SolverError

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "MeshError",
    "OptcoverError",
    "PlanFormatError",
    "PlannerOptions",
    "RobotError",
    "RobotParams",
    "SensorModel",
    "SolverError",
]
