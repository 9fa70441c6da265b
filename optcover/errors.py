"""Exceptions raised by optcover.

Every error caused by bad input is an :class:`OptcoverError`, itself a :class:`ValueError`, so a
caller can catch one type. The command line turns them into a one-line message and exit code 2.
"""

from __future__ import annotations


class OptcoverError(ValueError):
    """Base class of every input error optcover raises."""


class MeshError(OptcoverError):
    """The structure mesh is missing, unreadable, empty or malformed."""


class ConfigError(OptcoverError):
    """A parameter or option is out of range, inconsistent or unknown."""


class RobotError(OptcoverError):
    """The robot description (URDF or its config) is missing or inconsistent."""


class SolverError(OptcoverError):
    """A solver failed in a way that leaves no usable answer."""


class PlanFormatError(OptcoverError):
    """A plan file does not follow the ``optcover.plan`` format (see :mod:`optcover.plan`)."""


def unknown_option(kind: str, name: object, valid) -> ConfigError:
    """Build the error for an unknown option name, listing the valid ones."""
    valid = sorted(valid)
    return ConfigError(f"unknown {kind} {name!r}; valid: {', '.join(map(str, valid))}")
