"""The Dask executor: a stage's tasks on ``dask.distributed`` workers.

:func:`local_cluster` starts ``n`` worker processes on this machine (one thread each: the heavy
stages hold the GIL in Python loops); :func:`connect` joins a running scheduler (``dask scheduler``,
a dask-jobqueue cluster) with a short timeout, and refuses one whose workers have no optcover or
another one than this process (:func:`optcover.parallel.probe.code_fingerprint`).

Each resource's payload travels once: it is the input of one task (:func:`hold`) whose result
every worker fetches the first time it needs it, then keeps while the run lasts; a task carries
only its own arrays. Answers are gathered in the tasks' order. A worker that dies mid-run: the scheduler
runs its tasks again elsewhere (Dask's ``allowed-failures``), and the answers are the same, since a
task is a pure function of its inputs.
"""

from __future__ import annotations

import logging
import time

from ..errors import ConfigError
from .executor import Executor, Resource, run_task

log = logging.getLogger(__name__)

#: Seconds to wait for a scheduler before refusing its address.
CONNECT_TIMEOUT = 3.0
#: Seconds to wait for a scheduler's first worker.
WORKER_TIMEOUT = 10.0

#: glibc ``malloc`` settings of the local cluster's worker processes (bytes). Dask sets
#: ``MALLOC_TRIM_THRESHOLD_`` to 64 KiB on its workers, and any fixed trim threshold turns off
#: glibc's sliding ``mmap`` threshold: every array above 128 KiB is then mapped and zero-filled
#: afresh, and the pool's visibility tasks (numpy temporaries of a few MB) ran 2.7 times as long
#: in CPU on a worker as in this process (the 260k-face bunny: 49.7 s against 18.4 s, summed
#: over its tasks). These are glibc's own steady state (its mmap threshold grows to 32 MiB, the
#: trim threshold to twice that): 19.2-22.5 s against 17.6-18.4 s, the rest the resources each
#: worker builds once.
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": 32 * 2**20, "MALLOC_TRIM_THRESHOLD_": 64 * 2**20}

#: Dask settings of the local cluster (its scheduler and nannies run in this process). Dask's
#: worker profiler samples the task thread's stack every 10 ms, for a dashboard the local
#: cluster does not start, and each server's event loop ticks every 20 ms: idle, the cluster
#: kept 5 % of this machine's two cores busy (819 context switches a second, this process 7 % of
#: a core); with these, 1.1 % (112). The verifier's checks took 1.23 times as long on a worker as
#: here with the profiler (median over the bundled tank's 340 checks), 1.15 without it.
LOCAL_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
}


class DaskExecutor(Executor):
    """Runs tasks on the workers of a ``distributed.Client``.

    Parameters
    ----------
    client : distributed.Client
    kind : str
        ``"local-cluster"`` or ``"scheduler"`` (what :meth:`info` records).
    cluster : distributed.LocalCluster, optional
        Closed with the executor (a cluster this executor started).
    """

    def __init__(self, client, kind: str, cluster=None):
        self.client = client
        self.kind = kind
        self.cluster = cluster
        self._scattered: dict[str, object] = {}
        self._warming: list = []  # the futures of warm(), held until the executor closes
        self.n_tasks = 0
        self.seconds = 0.0

    @property
    def n_workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    @property
    def parallel(self) -> bool:
        return True

    def _payload(self, resource: Resource):
        future = self._scattered.get(resource.key)
        if future is None:  # once per run; workers fetch it from each other, and keep it
            # a task, not scattered data: if every worker holding it dies, the scheduler makes
            # it again from the task (scattered data would be lost)
            future = self.client.submit(
                hold, resource.payload, key=f"optcover-{resource.kind}-{resource.key[:32]}"
            )
            self._scattered[resource.key] = future
        return future

    def _start(self, fn, tasks, resources) -> list:
        """The futures of ``fn`` over ``tasks`` (with ``resources``), started in their order
        (none, and nothing scattered, for no task)."""
        if not tasks:
            return []
        names, recipes, payloads = self._resources(resources or {})
        self.n_tasks += len(tasks)
        return [
            self.client.submit(run_task, fn, task, names, recipes, *payloads, pure=False)
            for task in tasks
        ]

    def map(self, fn, tasks, resources=None, progress=None) -> list:
        tasks = list(tasks)
        if not tasks:
            return []
        t0 = time.perf_counter()
        futures = self._start(fn, tasks, resources)
        try:
            if progress is not None:
                from distributed import as_completed

                # this executor's client, not a default one (it is made with set_as_default
                # False: a default client is what as_completed looks for otherwise)
                done_in_turn = as_completed(futures, loop=self.client.loop)
                for done, _ in enumerate(done_in_turn, start=1):
                    progress(done, len(futures))
            answers = self.client.gather(futures)  # in the order submitted
        finally:
            del futures
        self.seconds += time.perf_counter() - t0
        return list(answers)

    def submit(self, fn, tasks, resources=None) -> list:
        return [_Pending(self, future) for future in self._start(fn, list(tasks), resources)]

    def _resources(self, resources: dict) -> tuple:
        """``(names, recipes, payloads)`` of a task's resources, as :func:`run_task` takes
        them: each name, its ``(key, build)``, and the future of its payload."""
        names = tuple(resources)
        recipes = tuple((r.key, r.build) for r in resources.values())
        return names, recipes, [self._payload(r) for r in resources.values()]

    def warm(self, fn, resources) -> None:
        names, recipes, payloads = self._resources(resources)
        for address in self.client.scheduler_info(n_workers=-1).get("workers", {}):
            # a preference, not a restriction: a worker that dies hands it on
            self._warming.append(self.client.submit(
                run_task, fn, None, names, recipes, *payloads, workers=[address],
                allow_other_workers=True, pure=False,
            ))  # fmt: skip

    def info(self) -> dict:
        out = {"kind": self.kind, "workers": int(self.n_workers), "tasks": int(self.n_tasks)}
        if self.kind == "scheduler":
            out["scheduler"] = str(self.client.scheduler.address)
        return out

    def close(self) -> None:
        self._scattered.clear()
        self._warming.clear()
        for thing in (self.client, self.cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception as exc:  # closing a cluster a worker of which died
                    log.debug("closing %s: %s", type(thing).__name__, exc)
        self.client = self.cluster = None


class _Pending:
    """The handle of a task :meth:`DaskExecutor.submit` started: ``result()`` waits for its
    answer (the wait counts in the executor's seconds)."""

    __slots__ = ("_executor", "_future")

    def __init__(self, executor: DaskExecutor, future):
        self._executor, self._future = executor, future

    def result(self):
        t0 = time.perf_counter()
        try:
            return self._future.result()
        finally:
            self._executor.seconds += time.perf_counter() - t0


def hold(payload):
    """The task that makes a resource's payload a Dask result (it is its own input)."""
    return payload


def local_cluster(n_workers: int) -> DaskExecutor:
    """Start ``n_workers`` worker processes here (one thread each, no dashboard, glibc's
    ``malloc`` as :data:`WORKER_MALLOC` says)."""
    import dask
    from distributed import Client, LocalCluster

    n = int(n_workers)
    if n < 1:
        raise ConfigError(f"--workers must be at least 1 (or auto), got {n}")
    environ = {f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in WORKER_MALLOC.items()}
    # read when each nanny starts (and restarts) its worker
    with dask.config.set({**environ, **LOCAL_CONFIG}):
        cluster = LocalCluster(
            n_workers=n, processes=True, threads_per_worker=1, dashboard_address=None,
            silence_logs=logging.ERROR,
        )  # fmt: skip
    client = Client(cluster, set_as_default=False)
    executor = DaskExecutor(client, "local-cluster", cluster)
    check_workers(executor.client, "the local cluster")
    return executor


def connect(address: str, timeout: float = CONNECT_TIMEOUT) -> DaskExecutor:
    """Join the scheduler at ``address`` (``tcp://host:8786``); refuse it within ``timeout``
    seconds when unreachable, and when its workers lack optcover or run another one."""
    from distributed import Client

    address = str(address).strip()
    _reachable(address, timeout)  # before a Client exists: a failed one hangs on its way out
    client = Client.__new__(Client)
    try:
        client.__init__(address, timeout=timeout, set_as_default=False)
    except Exception as exc:  # noqa: BLE001 - a TLS or protocol error: one line naming it
        _discard(client)
        raise ConfigError(
            f"cannot connect to the Dask scheduler at {address} ({type(exc).__name__}: is a Dask "
            "scheduler listening there, with this security configuration?)"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=WORKER_TIMEOUT)
        except (TimeoutError, OSError):
            raise ConfigError(
                f"the Dask scheduler at {address} has no workers (none joined within "
                f"{WORKER_TIMEOUT:g} s)"
            ) from None
        check_workers(client, f"the Dask scheduler at {address}")
    except BaseException:
        client.close()
        raise
    return DaskExecutor(client, "scheduler")


def _discard(client) -> None:
    """Close a Client whose constructor failed, quickly and quietly (its ``__del__`` would
    otherwise wait on a dead connection and print a traceback at exit)."""
    try:
        client.close(timeout=1)
    except Exception as exc:  # noqa: BLE001 - it is being thrown away
        log.debug("closing a failed client: %s", exc)
    client._Client__loop = None  # nothing left for __del__ to close


def _reachable(address: str, timeout: float) -> None:
    """Refuse an address that is malformed, of another protocol than tcp/tls, or where nothing
    accepts a connection within ``timeout`` seconds."""
    import socket

    from distributed.comm import parse_address, parse_host_port

    if not address:
        raise ConfigError("--scheduler needs an address, e.g. tcp://host:8786")
    try:
        scheme, rest = parse_address(address if "://" in address else f"tcp://{address}")
        host, port = parse_host_port(rest)
    except (ValueError, TypeError):
        raise ConfigError(
            f"--scheduler {address!r} is not a scheduler address (tcp://host:8786)"
        ) from None
    if scheme not in ("tcp", "tls"):
        raise ConfigError(f"--scheduler {address}: only tcp:// and tls:// schedulers are supported")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s "
            f"({exc.strerror or type(exc).__name__})"
        ) from None


def check_workers(client, where: str, expected: dict | None = None) -> None:
    """Refuse workers without optcover or with another optcover than this process's (or than
    ``expected``, a :func:`~optcover.parallel.probe.code_fingerprint`).

    Raises
    ------
    ConfigError
        Naming the workers and what they have.
    """
    import cloudpickle

    from . import probe

    cloudpickle.register_pickle_by_value(probe)  # runs where optcover is missing, and says so
    try:
        mine = probe.code_fingerprint() if expected is None else expected
        theirs = client.run(probe.code_fingerprint, on_error="return")
    finally:
        cloudpickle.unregister_pickle_by_value(probe)
    bad = []
    for worker, got in sorted(theirs.items()):
        if isinstance(got, BaseException):
            bad.append(f"{worker}: {type(got).__name__}: {got}")
        elif got.get("version") is None:
            bad.append(f"{worker}: no optcover installed")
        elif got.get("fingerprint") != mine["fingerprint"]:
            bad.append(
                f"{worker}: optcover {got['version']} with other code (this process: "
                f"{mine['version']})"
            )
    if bad:
        raise ConfigError(
            f"{where}: {len(bad)} of {len(theirs)} workers cannot run this optcover: "
            + "; ".join(bad[:3])
        )
