"""What a worker does with a :class:`~optcover.robot.verifier.Verifier` (built once a worker
from its :meth:`~optcover.robot.verifier.Verifier.resource`, whose payload carries the known
closed bodies as :func:`bodies_payload` makes them and :func:`bodies_from` reads them): warms
it, and runs its checks and its record of the collision body, as tasks of an
:class:`optcover.parallel.Executor`."""

from __future__ import annotations

import numpy as np

__all__ = ["bodies_from", "bodies_payload", "check_block", "collision_body_of", "warm_verifier"]


def bodies_payload(bodies, mesh):
    """A verifier's known closed bodies as they travel to a worker: None (not known), else per
    body its ``(vertices, faces)``, or ``()`` for the structure's mesh itself (a closed scan
    does not travel twice)."""
    if bodies is None:
        return None
    return tuple(
        () if body is mesh else
        (np.asarray(body.vertices, dtype=float), np.asarray(body.faces, dtype=np.int64))
        for body in bodies
    )  # fmt: skip


def bodies_from(payload, mesh):
    """The closed bodies of :func:`bodies_payload`'s ``payload`` (None: not known, so the worker
    searches ``mesh`` for them), a body ``()`` being ``mesh`` itself."""
    import trimesh

    if payload is None:
        return None
    return tuple(
        mesh if len(body) == 0 else trimesh.Trimesh(*body, process=False) for body in payload
    )


def warm_verifier(task, verifier) -> None:
    """A warm-up task (:meth:`optcover.parallel.Executor.warm`): the verifier built on a worker
    with its structure's BVH and inside grids, before its first check asks for them (the
    1M-face bunny: about 12 s a worker, which the first checks on workers waited for)."""
    verifier.structure.inside.build()


def collision_body_of(task, verifier) -> dict:
    """A worker's task: its verifier's
    :meth:`~optcover.robot.verifier.Verifier.collision_body` (``task`` unused)."""
    return verifier.collision_body()


def check_block(task, verifier) -> list:
    """A prefetch task: ``[(ViewpointCheck, seconds), ...]`` for each of ``task``'s requests."""
    import time

    out = []
    for args in task:
        t0 = time.perf_counter()
        result = verifier._compute(*args)
        out.append((result, time.perf_counter() - t0))
    return out
