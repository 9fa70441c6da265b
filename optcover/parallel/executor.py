"""Where the heavy stages run: in this process (the default) or on Dask workers.

A stage hands an :class:`Executor` a module-level function and a list of small tasks (arrays,
specs); the executor runs ``fn(task, **resources)`` for each and returns the answers **in the
tasks' order**, whatever order they finished in, so a plan never depends on how many workers ran it
or on their timing.

What a task needs that is heavy to build or to send (the structure's Embree BVH, the robot model
and its fcl BVH) is a :class:`Resource`: a content key, a module-level ``build(payload)`` and the
payload it is built from (mesh arrays, a robot spec). In this process the resource's ``local``
object is used as it is (nothing is rebuilt, nothing imported). On a worker the payload travels
once (scattered to every worker) and :func:`resolve` builds the object once per worker process,
keyed by the content key, and keeps it for the run.

:class:`InProcess` is the default: no Dask import, no start-up cost. ``optcover.parallel.dask_executor``
holds the Dask executor (``dask.distributed``).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Sequence

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["Done", "Executor", "InProcess", "Resource", "content_key", "resolve"]


class Resource:
    """A heavy object tasks use, built once per process from a small picklable recipe.

    Parameters
    ----------
    kind : str
        What it is (``"ray-caster"``): part of its key.
    build : callable
        ``build(payload) -> object``, a module-level function (it is pickled by reference).
    payload : object
        Picklable (arrays, dataclasses of specs): what travels to each worker, once.
    local : object, optional
        The object already built in this process (the in-process executor uses it as it is; it
        never travels).
    parts : tuple, optional
        What the key is computed from (default: the payload's items); computed only when a worker
        needs it (:attr:`key`), never by the in-process executor.
    """

    def __init__(self, kind: str, build: Callable, payload, local=None, parts=None):
        self.kind, self.build, self.payload, self.local = kind, build, payload, local
        self._parts = parts
        self._key = None

    @property
    def key(self) -> str:
        """Content key: two resources with one key build the same object."""
        if self._key is None:
            parts = self._parts
            if parts is None:
                parts = self.payload if isinstance(self.payload, tuple) else (self.payload,)
            self._key = content_key(self.kind, *parts)
        return self._key

    def __repr__(self) -> str:
        return f"Resource({self.kind!r})"

    def __reduce__(self):  # ``local`` (a BVH, a robot model) never travels
        return (Resource, (self.kind, self.build, self.payload, None, self._parts))


#: Objects built by :func:`resolve` in this process, by resource key.
_BUILT: dict[str, object] = {}


def resolve(key: str, build: Callable, payload) -> object:
    """The object of ``key`` in this process: built from ``payload`` on first use, then kept."""
    obj = _BUILT.get(key)
    if obj is None:
        log.debug("building resource %s", key[:12])
        obj = _BUILT[key] = build(payload)
    return obj


def forget(key: str | None = None) -> None:
    """Drop the objects :func:`resolve` built (one key, or all)."""
    if key is None:
        _BUILT.clear()
    else:
        _BUILT.pop(key, None)


def content_key(kind: str, *parts) -> str:
    """sha256 over ``kind`` and the bytes of arrays / the repr of other ``parts``."""
    h = hashlib.sha256(kind.encode())
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.data)
        else:
            h.update(repr(part).encode())
    return h.hexdigest()


class Executor:
    """Runs a stage's tasks; answers in the tasks' order (the interface every stage calls).

    Attributes
    ----------
    kind : str
        ``"in-process"``, ``"local-cluster"`` or ``"scheduler"``.
    n_workers : int
        Worker processes (1 for the in-process executor).
    """

    kind = "abstract"
    n_workers = 1

    @property
    def parallel(self) -> bool:
        """Whether tasks run elsewhere, so that a stage gains by submitting work ahead (speculative
        checks) rather than computing it only when needed."""
        return False

    def map(
        self, fn: Callable, tasks: Sequence, resources: dict | None = None, progress=None
    ) -> list:
        """``[fn(task, **objects) for task in tasks]``, ``objects`` being ``resources`` resolved.

        Parameters
        ----------
        fn : callable
            A module-level function (pickled by reference).
        tasks : sequence
            Small picklable items (arrays, tuples of numbers).
        resources : dict of str -> Resource, optional
            Keyword arguments of ``fn`` built once per process.
        progress : callable, optional
            ``progress(done, total)`` in tasks, as they finish.

        Returns
        -------
        list
            One answer per task, in the order of ``tasks``.
        """
        raise NotImplementedError

    def submit(self, fn: Callable, tasks: Sequence, resources: dict | None = None) -> list:
        """Start ``fn(task, **objects)`` for each task and return at once: one handle per task,
        in the tasks' order, whose ``result()`` waits for that task's answer (the answer
        :meth:`map` gives). Here (not :attr:`parallel`) each task runs now, so a stage submits
        only what it would compute anyway, or only on a parallel executor."""
        return [Done(answer) for answer in self.map(fn, tasks, resources)]

    def warm(self, fn: Callable, resources: dict) -> None:
        """Start ``fn(None, **objects)`` on every worker and return at once: the workers build
        ``resources`` (and what ``fn`` asks of them) while this process goes on with stages that
        do not need them. Nothing in-process, where each object is built when first used.
        Answers never depend on it: ``fn`` only builds what a task would build anyway."""

    def info(self) -> dict:
        """How it runs, for the plan's ``timings_s["execution"]`` (informational, not an option)."""
        return {"kind": self.kind, "workers": int(self.n_workers)}

    def close(self) -> None:
        """Release the workers (nothing for the in-process executor)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def runs_elsewhere(executor) -> bool:
    """Whether ``executor`` (an :class:`Executor` or None, the in-process default) runs tasks
    elsewhere (:attr:`Executor.parallel`): the one test a stage makes before it submits work
    ahead or asks a worker for what it would otherwise build here."""
    return executor is not None and bool(executor.parallel)


class Done:
    """The handle of an answer already computed (:meth:`Executor.submit` in this process)."""

    __slots__ = ("_answer",)

    def __init__(self, answer):
        self._answer = answer

    def result(self):
        return self._answer


class InProcess(Executor):
    """Runs every task here, one after another, with the resources' local objects."""

    kind = "in-process"
    n_workers = 1

    def map(self, fn, tasks, resources=None, progress=None) -> list:
        objects = {
            name: r.local if r.local is not None else resolve(r.key, r.build, r.payload)
            for name, r in (resources or {}).items()
        }
        out = []
        for task in tasks:
            out.append(fn(task, **objects))
            if progress is not None:
                progress(len(out), len(tasks))
        return out


IN_PROCESS = InProcess()
"""The default executor."""


def run_task(fn: Callable, task, names: tuple, recipes: tuple, *payloads):
    """What a worker runs: ``fn(task, **resources)``, each resource resolved in this process.

    ``recipes`` holds ``(key, build)`` per name; ``payloads`` are the scattered payloads (Dask hands
    the worker's copy in place of each future).
    """
    objects = {
        name: resolve(key, build, payload)
        for name, (key, build), payload in zip(names, recipes, payloads)
    }
    return fn(task, **objects)


def blocks(n: int, size: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` covering ``range(n)`` in blocks of ``size`` (fixed, never derived
    from the number of workers: the answer must not depend on it)."""
    size = max(1, int(size))
    return [(s, min(s + size, n)) for s in range(0, int(n), size)]
