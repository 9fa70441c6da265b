"""Execution of the heavy stages: in this process (default) or on Dask workers.

Every stage that parallelises calls one interface, :class:`Executor`:
``executor.map(fn, tasks, resources) -> answers in the tasks' order``, with heavy objects passed as
:class:`Resource` (built once per worker process from a small payload that travels once).
:func:`make_executor` turns ``--workers`` / ``--scheduler`` into one. The executor never changes a
plan: tasks come in blocks of fixed size, answers are merged by task index.
"""

from __future__ import annotations

import os

from ..errors import ConfigError
from .executor import (
    IN_PROCESS,
    Executor,
    InProcess,
    Resource,
    blocks,
    content_key,
    resolve,
    runs_elsewhere,
)

__all__ = [
    "IN_PROCESS",
    "Executor",
    "InProcess",
    "Resource",
    "blocks",
    "content_key",
    "make_executor",
    "parse_workers",
    "resolve",
    "runs_elsewhere",
    "timings_record",
]


def parse_workers(text) -> int:
    """``--workers`` as a count: a positive integer, or ``auto`` (the cores this process may use).

    Raises
    ------
    ConfigError
        Zero, negative or not a number.
    """
    if isinstance(text, str) and text.strip().lower() == "auto":
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise ConfigError(f"--workers must be a positive integer or auto, got {text!r}") from None
    if isinstance(text, float) and n != text:
        raise ConfigError(f"--workers must be a positive integer or auto, got {text!r}")
    if n < 1:
        raise ConfigError(f"--workers must be at least 1 (or auto), got {n}")
    return n


def make_executor(workers=None, scheduler: str | None = None, timeout: float | None = None):
    """The executor of ``--workers N|auto`` or ``--scheduler ADDRESS`` (neither: in-process).

    Returns
    -------
    Executor
        Close it when done (``with make_executor(...) as ex:``).

    Raises
    ------
    ConfigError
        Both given, a bad worker count, an unreachable scheduler, workers without this optcover.
    """
    if workers is not None and scheduler is not None:
        raise ConfigError("give --workers or --scheduler, not both")
    if scheduler is not None:
        from . import dask_executor

        kwargs = {} if timeout is None else {"timeout": float(timeout)}
        return dask_executor.connect(scheduler, **kwargs)
    if workers is None:
        return IN_PROCESS
    n = parse_workers(workers)
    from . import dask_executor

    return dask_executor.local_cluster(n)


def timings_record(timings: dict, executor) -> dict:
    """A plan's ``timings_s``: seconds per stage (rounded) and how it ran, ``"execution"``: the
    executor's kind and workers (informational: it is not an option and never changes the plan)."""
    out = {k: round(v, 4) for k, v in timings.items()}
    out["execution"] = (IN_PROCESS if executor is None else executor).info()
    return out
