"""The execution layer (optcover.parallel): the same plan in this process and on Dask workers,
a worker killed mid-run changes nothing, bad ``--workers`` / ``--scheduler`` are refused fast."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
import pytest
import trimesh

from optcover import planner
from optcover.config.options import PlannerOptions, PoolOptions
from optcover.config.stages import CapabilityMapOptions
from optcover.errors import ConfigError
from optcover.parallel import (
    IN_PROCESS,
    Executor,
    Resource,
    blocks,
    make_executor,
    parse_workers,
    resolve,
    runs_elsewhere,
)


def _box_options() -> PlannerOptions:
    """The bundled robot around a small box, verified and refined, with a coarse map and pool."""
    return PlannerOptions(
        seed=0,
        roadmap_samples=300,
        pool=PoolOptions(candidates_per_patch=12),
        reach=CapabilityMapOptions(samples=150_000),
    )


def _box():
    box = trimesh.creation.box(extents=(1.0, 0.6, 0.8))
    box.apply_translation((0.0, 0.0, 0.4))
    return box


def canonical(plan) -> str:
    """plan.json without what measures the run: ``timings_s`` and the seconds a solve took
    (``time_s`` everywhere but the planned mission's and objective's)."""

    def strip(x, section=""):
        if isinstance(x, dict):
            return {
                k: strip(v, k)
                for k, v in x.items()
                if k != "timings_s" and (k != "time_s" or section in ("mission", "objective"))
            }
        if isinstance(x, list):
            return [strip(v, section) for v in x]
        return x

    return json.dumps(strip(plan.to_dict()), sort_keys=True)


@pytest.fixture(scope="module")
def in_process_plan():
    return planner.plan(_box(), _box_options())


def _square(task, table):
    return float(table[task] ** 2)


def test_in_process_map_keeps_task_order_and_uses_the_local_object():
    built = []
    r = Resource("table", lambda p: built.append(1) or np.asarray(p), (1, 2), local=np.arange(5))
    assert IN_PROCESS.map(_square, [4, 0, 2], {"table": r}) == [16.0, 0.0, 4.0]
    assert built == []  # the local object is used, nothing built
    assert blocks(5, 2) == [(0, 2), (2, 4), (4, 5)]
    assert resolve("k-test", lambda p: [p], 3) is resolve("k-test", lambda p: [p], 4)  # kept


def test_only_an_executor_with_workers_runs_tasks_elsewhere():
    class Elsewhere(Executor):
        parallel = True

    assert not runs_elsewhere(None)  # the stages' default: this process
    assert not runs_elsewhere(IN_PROCESS)
    assert runs_elsewhere(Elsewhere())


@pytest.mark.parametrize("bad", ["0", "-2", "two", 0, -1, "1.5"])
def test_bad_worker_counts_are_refused(bad):
    with pytest.raises(ConfigError, match="--workers"):
        parse_workers(bad)
    assert parse_workers("auto") >= 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_refused_within_seconds_naming_it():
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=address.replace(".", r"\.")):
        make_executor(scheduler=address)
    assert time.perf_counter() - t0 < 10


@pytest.fixture(scope="module")
def two_workers():
    ex = make_executor(workers=2)
    yield ex
    ex.close()


def test_two_workers_plan_the_same_as_one_process(in_process_plan, two_workers):
    plan = planner.plan(_box(), _box_options(), executor=two_workers)
    assert canonical(plan) == canonical(in_process_plan)
    assert plan.options == in_process_plan.options
    assert plan.timings_s["execution"]["kind"] == "local-cluster"
    assert plan.timings_s["execution"]["workers"] == 2
    assert plan.timings_s["execution"]["tasks"] > 0  # the workers did run the stages' tasks
    assert in_process_plan.timings_s["execution"] == {"kind": "in-process", "workers": 1}
    assert (
        plan.extra["verification"]["ik_checks"]
        == in_process_plan.extra["verification"]["ik_checks"]
    )


class _KillFirstTask:
    """A worker plugin: the first task any worker starts kills that worker's process (once, by a
    marker file), as a crashed or pre-empted worker would die mid-run."""

    def __init__(self, marker: str):
        self.marker = marker

    def setup(self, worker):
        pass

    def teardown(self, worker):
        pass

    def transition(self, key, start, finish, **kwargs):
        if finish != "executing" or "run_task" not in str(key):
            return
        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.close(fd)
        os._exit(1)


def test_a_map_on_workers_reports_its_progress_and_keeps_task_order(two_workers):
    r = Resource("table", np.asarray, (1, 2, 3, 4, 5))
    seen = []
    answers = two_workers.map(
        _square, [4, 0, 2], {"table": r}, progress=lambda d, n: seen.append((d, n))
    )
    assert answers == [25.0, 1.0, 9.0]
    assert seen == [(1, 3), (2, 3), (3, 3)]


def _malloc_environ():
    import os

    from optcover.parallel.dask_executor import WORKER_MALLOC

    return {k: os.environ.get(k) for k in WORKER_MALLOC}


def test_local_workers_keep_glibcs_sliding_mmap_threshold(two_workers):
    """Dask's own MALLOC_TRIM_THRESHOLD_ (64 KiB) on its own turns off glibc's sliding mmap
    threshold, which made the pool's visibility tasks 2.7 times as slow on a worker as here;
    the local cluster's workers get both thresholds (measured in the constant's note)."""
    from optcover.parallel.dask_executor import WORKER_MALLOC

    want = {k: str(v) for k, v in WORKER_MALLOC.items()}
    seen = two_workers.client.run(_malloc_environ)
    assert len(seen) == 2 and all(env == want for env in seen.values()), seen


def _warm_thing(payload):
    return {"payload": payload, "warmed": False}


def _warm(task, thing):
    thing["warmed"] = True


def _warmed(task, thing):
    return bool(thing["warmed"])


def test_warm_builds_a_resource_on_every_worker_ahead_and_not_in_process(two_workers):
    """Workers build a resource (and what the warm-up asks of it) before a task needs it; the
    in-process executor builds nothing ahead."""
    from optcover.parallel.executor import _BUILT

    resource = Resource("warm-test", _warm_thing, ("warm", np.arange(4)))
    IN_PROCESS.warm(_warm, {"thing": resource})
    assert resource.key not in _BUILT
    two_workers.warm(_warm, {"thing": resource})
    two_workers.client.gather(two_workers._warming)  # what warm() leaves running
    seen = two_workers.client.run(lambda: __import__("optcover").parallel.executor._BUILT.get(
        resource.key, {}).get("warmed"))  # fmt: skip
    assert len(seen) == 2 and all(seen.values()), seen
    # the tasks that follow find the object warmed, on whichever worker they run
    assert two_workers.map(_warmed, list(range(6)), {"thing": resource}) == [True] * 6


def test_on_workers_this_process_never_builds_the_structures_collision_bvh(
    in_process_plan, two_workers, monkeypatch
):
    """The workers check every pair, build the stops and report the collision body: this
    process has no use for the structure's BVH (about 8 s at a million faces) and builds none;
    the plan is the one made in-process (its collision body included)."""
    import optcover.robot as robot

    built = []
    real = robot.structure_bvh

    def spy(*args, **kwargs):
        built.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(robot, "structure_bvh", spy)
    plan = planner.plan(_box(), _box_options(), executor=two_workers)
    assert built == []
    assert canonical(plan) == canonical(in_process_plan)
    assert plan.extra["verification"]["collision_body"]["faces"] > 0


def test_the_planner_has_the_workers_build_their_verifier_ahead(two_workers, monkeypatch):
    calls = []
    real = two_workers.warm

    def spy(fn, resources):
        calls.append((fn.__name__, {name: r.kind for name, r in resources.items()}))
        return real(fn, resources)

    monkeypatch.setattr(two_workers, "warm", spy)
    planner.plan(_box(), _box_options(), executor=two_workers)
    assert calls == [("warm_verifier", {"verifier": "verifier"})]


def _profiling():
    import dask

    return (
        dask.config.get("distributed.worker.profile.enabled"),
        dask.config.get("distributed.admin.tick.interval"),
    )


def test_local_workers_do_not_profile_for_a_dashboard_they_do_not_have(two_workers):
    """Dask's 10 ms stack sampling slowed the verifier's checks on a worker (measured in
    LOCAL_CONFIG's note); the local cluster's workers run without it."""
    seen = two_workers.client.run(_profiling)
    assert len(seen) == 2 and all(v == (False, "1s") for v in seen.values()), seen


class _KeyedDisc:
    """A reach model with a content key: a camera within ``radius`` of the base in the plane,
    within 60 degrees of its heading (a known answer at every pose, yaw-dependent)."""

    key = "keyed-disc"
    yaw_invariant = False
    max_radius = 1.0
    z_range = (0.0, 2.0)

    def reaches(self, base_xy, base_yaw, positions, directions):
        rel = np.asarray(positions)[:, :2] - np.asarray(base_xy)
        bearing = np.arctan2(rel[:, 1], rel[:, 0]) - np.asarray(base_yaw)
        ahead = np.abs(np.angle(np.exp(1j * bearing))) < np.radians(60)
        return (np.linalg.norm(rel, axis=1) < self.max_radius) & ahead

    def reaches_yaws(self, base_xy, yaws, positions, directions):
        return np.stack(
            [self.reaches(base_xy, np.full(len(base_xy), y), positions, directions) for y in yaws],
            axis=1,
        )


def test_the_pools_reach_rows_on_workers_are_the_ones_made_here(two_workers, monkeypatch):
    """The dense pool's map queries in blocks of candidates on workers (pool_reach.reach_on):
    the same matrix as in-process, over a parking tolerance too; with an extra limit (a callable
    that may hold the ray caster) or a map without a content key they stay here."""
    from optcover.floorspace.grid import BaseGrid
    from optcover.reach.tolerant import TolerantReach
    from optcover.views import pool_reach
    from optcover.views.pool_reach import reach_matrix

    monkeypatch.setattr(pool_reach, "REACH_BLOCK", 40)  # several blocks of a small case
    rng = np.random.default_rng(3)
    cells = rng.uniform(-2, 2, size=(30, 2))
    yaws = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    grid = BaseGrid(
        xy=np.repeat(cells, 4, axis=0), yaw=np.tile(yaws, 30), cell=np.repeat(np.arange(30), 4),
        clearance=np.ones(120), step=0.15, yaw_dependent=True,
    )  # fmt: skip
    positions = np.column_stack([rng.uniform(-2.5, 2.5, size=(150, 2)), np.ones(150)])
    directions = np.tile([1.0, 0.0, 0.0], (150, 1))
    asked = []
    monkeypatch.setattr(pool_reach, "reach_on", _spy(pool_reach.reach_on, asked))
    for model in (_KeyedDisc(), TolerantReach(_KeyedDisc(), 0.05, 3.0)):
        here = reach_matrix(grid, model, positions, directions)
        there = reach_matrix(grid, model, positions, directions, executor=two_workers)
        assert here.nnz > 100 and (here != there).nnz == 0
        assert np.array_equal(here.indptr, there.indptr)
        assert np.array_equal(here.indices, there.indices)
    assert len(asked) == 2  # both ran on the workers
    reach_matrix(grid, _KeyedDisc(), positions, directions, lambda b, p: np.ones(len(b), bool),
                 executor=two_workers)  # fmt: skip
    assert len(asked) == 2  # a limit: here


def _spy(fn, calls):
    def spy(*args, **kwargs):
        calls.append(args)
        return fn(*args, **kwargs)

    return spy


def test_cli_plans_on_two_workers(tmp_path):
    """``optcover plan --workers 2``: the command line passes its progress bars to the stages,
    which then follow the workers' tasks as they end."""
    mesh, config = tmp_path / "box.stl", tmp_path / "small.toml"
    _box().export(mesh)
    config.write_text(
        "seed = 0\nroadmap_samples = 300\n[pool]\ncandidates_per_patch = 12\n"
        "[reach]\nsamples = 150000\n"
    )
    run, _ = _cli(
        "plan", str(mesh), "--config", str(config), "--workers", "2", "--out",
        str(tmp_path / "out"), "--no-pictures", timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    plan = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert plan["timings_s"]["execution"]["kind"] == "local-cluster"
    assert plan["timings_s"]["execution"]["workers"] == 2


def test_a_worker_killed_mid_run_changes_nothing(in_process_plan, tmp_path):
    import cloudpickle
    from distributed.diagnostics.plugin import WorkerPlugin

    marker = tmp_path / "killed"
    plugin = type("KillFirstTask", (_KillFirstTask, WorkerPlugin), {})(str(marker))
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ex = make_executor(workers=2)
    try:
        ex.client.register_plugin(plugin, name="kill-first-task")
        plan = planner.plan(_box(), _box_options(), executor=ex)
    finally:
        ex.close()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert marker.exists()  # a worker did die running a task of the plan
    assert canonical(plan) == canonical(in_process_plan)


def _cli(*args, timeout=60):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    t0 = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "optcover", *args], capture_output=True, text=True, env=env,
        timeout=timeout,
    )  # fmt: skip
    return run, time.perf_counter() - t0


@pytest.mark.parametrize("bad", ["0", "-1", "many"])
def test_cli_refuses_a_bad_worker_count_in_one_line(tmp_path, bad):
    run, _ = _cli("plan", "--workers", bad, "--out", str(tmp_path / "out"), "--no-pictures")
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and "--workers" in run.stderr
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_unreachable_scheduler_fast_naming_it(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    run, seconds = _cli("plan", "--scheduler", address, "--out", str(tmp_path / "out"))
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0 and address in run.stderr
    assert seconds < 20  # the connect timeout is 3 s (start-up of Python and Dask aside)
    assert not (tmp_path / "out").exists()


def test_workers_with_other_code_are_named(two_workers):
    from optcover.parallel import dask_executor, probe

    dask_executor.check_workers(two_workers.client, "the test cluster")  # the same code: fine
    other = {**probe.code_fingerprint(), "fingerprint": "another checkout"}
    with pytest.raises(ConfigError, match="2 of 2 workers cannot run this optcover.*tcp://"):
        dask_executor.check_workers(two_workers.client, "the test cluster", expected=other)


def test_capability_map_built_on_workers_is_the_same(two_workers, tmp_path):
    from optcover.reach.build import capability_map
    from optcover.robot import RobotModel

    model = RobotModel.from_spec(None)
    opts = CapabilityMapOptions(samples=230_000)  # three chunks, the last one short
    here = capability_map(model, opts, cache_dir=tmp_path / "here")
    there = capability_map(model, opts, cache_dir=tmp_path / "there", executor=two_workers)
    assert here.samples_kept == there.samples_kept > 0
    assert np.array_equal(here.occupancy, there.occupancy) and here.occupancy.any()
    assert here.key == there.key


@dataclass(frozen=True)
class _Answer:
    ok: bool
    failure: object = None


def _scripted(seed, views, points, bases, p_bad, record):
    """A random joint model and a ``check`` failing a scripted set of its pairs (with a
    COLLISION reason), each call recorded as ``record((view, base))``."""
    from scipy import sparse

    from optcover.joint import JointProblem
    from optcover.plan.reasons import PairFailure, Reason

    rng = np.random.default_rng(seed)
    matrix = sparse.csr_matrix(rng.random((views, points)) < 0.3)
    reach = sparse.csr_matrix(rng.random((views, bases)) < 0.6)
    bad = {(v, b) for v in range(views) for b in range(bases) if rng.random() < p_bad}

    def check(view, base):
        record((view, base))
        ok = (view, base) not in bad
        return _Answer(ok, None if ok else Reason(PairFailure.COLLISION, "scripted"))

    return JointProblem(matrix, reach, 4.0, 20.0), check


def test_lazy_verification_with_prefetch_answers_the_same_and_asks_ahead():
    from optcover.joint import LazyVerification, solve_joint

    def run(seed, prefetch):
        calls = []
        problem, check = _scripted(seed, 12, 8, 4, 0.3, calls.append)
        lazy = LazyVerification(
            problem, check, lambda p, w: solve_joint(p, "ilp"), max_rounds=20, repair_checks=0,
            prefetch=prefetch,
        )  # fmt: skip
        plan = lazy.run()
        return (plan.assignment, plan.rounds, plan.n_checks, plan.n_forbidden), calls

    for seed in range(6):
        asked = []
        with_ahead, calls = run(seed, asked.extend)
        without, calls_plain = run(seed, None)
        assert with_ahead == without and calls == calls_plain  # the same loop, the same checks
        assert set(calls) <= set(asked)  # each pair it checked was handed to prefetch first


def test_the_repair_hands_its_next_pairs_to_lookahead_before_it_checks_them():
    """With ``prefetch`` (the rounds' checks) and ``lookahead`` (the repair's), every pair the
    loop checks was handed to one of them first, never after it was checked; without the
    lookahead some of the repair's were not; the loop (answers, checks, their order) is the same
    either way."""
    from optcover.joint import LazyVerification, solve_joint

    def run(seed, ahead):
        events = []
        problem, check = _scripted(seed, 30, 12, 5, 0.4, lambda p: events.append(("check", p)))

        def hand(pairs):
            events.extend(("hand", p) for p in pairs)

        lazy = LazyVerification(
            problem, check, lambda p, w: solve_joint(p, "ilp"), max_rounds=20, repair_checks=6,
            repair_gap=1.0, prefetch=hand, lookahead=hand if ahead else None, lookahead_depth=4,
        )  # fmt: skip
        plan = lazy.run()
        return (plan.assignment, plan.rounds, plan.n_checks, plan.n_forbidden), events

    def unhanded(events) -> int:
        handed, checked, missed = set(), set(), 0
        for kind, pair in events:
            if kind == "hand":
                assert pair not in checked  # never handed once checked
                handed.add(pair)
            else:
                checked.add(pair)
                missed += pair not in handed
        return missed

    missed_without = 0
    for seed in range(8):
        with_ahead, events = run(seed, True)
        without, plain = run(seed, False)
        assert with_ahead == without
        checks = [e for e in events if e[0] == "check"]
        assert checks == [e for e in plain if e[0] == "check"]  # the same checks, in order
        assert unhanded(events) == 0
        missed_without += unhanded(plain)
    assert missed_without > 0  # the repair ran, and only the lookahead hands its pairs


def _double(task):
    return 2 * task


def test_submit_starts_tasks_and_hands_their_answers_in_order(two_workers):
    from optcover.parallel.executor import Done

    here = IN_PROCESS.submit(_double, [3, 1, 2])
    assert all(isinstance(h, Done) for h in here)
    there = two_workers.submit(_double, [3, 1, 2])
    assert [h.result() for h in reversed(there)][::-1] == [h.result() for h in here] == [6, 2, 4]


def test_checks_started_ahead_give_the_answers_computed_here(two_workers):
    """Verifier.prefetch(wait=False): each check's answer, taken when asked for, is the one this
    process computes (IK answer, failure), and counts as a check."""
    from optcover.robot.verifier import Verifier, _Started

    mesh = _box()
    pairs = [
        (k, np.array([x, -0.9]), 1.5708, np.array([x, y, 0.5]), np.array([0.0, 1.0, 0.0]))
        for k, (x, y) in enumerate(((-0.3, -0.55), (0.0, -0.55), (0.3, -0.55), (2.0, 2.0)))
    ]  # the last one 2.9 m from its base: no IK
    here = Verifier(None, mesh)
    expected = [here.check(k, xy, yaw, p, d) for k, xy, yaw, p, d in pairs]
    there = Verifier(None, mesh)
    started = there.prefetch(
        [(k, xy, yaw, p, d, None, False, None) for k, xy, yaw, p, d in pairs], two_workers,
        wait=False,
    )  # fmt: skip
    assert started == len(pairs)
    assert all(isinstance(a, _Started) for a in there._ahead.values())
    got = [there.check(k, xy, yaw, p, d) for k, xy, yaw, p, d in pairs]
    assert there._ahead == {} and there.n_checks == len(pairs)
    for a, b in zip(got, expected, strict=True):
        assert a.ok == b.ok and np.array_equal(a.q, b.q)
        assert getattr(a.failure, "kind", None) == getattr(b.failure, "kind", None)
    assert any(a.ok for a in got) and not all(a.ok for a in got)


def test_a_check_whose_task_gave_no_answer_is_computed_here():
    """A check started on a worker whose task failed (its workers gone, its executor closed)
    is computed where it is asked for: the same answer, counted once, nothing left ahead."""
    from optcover.robot.frames import pose_key
    from optcover.robot.verifier import Verifier, _ahead_key, _Started

    class Gone:
        def result(self):
            raise RuntimeError("scheduler closed")

    k, xy, yaw = 0, np.array([0.0, -0.9]), 1.5708
    p, d = np.array([0.0, -0.55, 0.5]), np.array([0.0, 1.0, 0.0])
    verifier = Verifier(None, _box())
    verifier._ahead[_ahead_key((k, *pose_key(xy, yaw)), False, None)] = _Started(Gone())
    got = verifier.check(k, xy, yaw, p, d)
    expected = Verifier(None, _box()).check(k, xy, yaw, p, d)
    assert got.ok and got.ok == expected.ok and np.array_equal(got.q, expected.q)
    assert verifier.n_checks == 1 and verifier._ahead == {}


@pytest.mark.parametrize("address", ["nonsense", "inproc://x", "udp://127.0.0.1:1", ""])
def test_malformed_scheduler_addresses_are_refused(address):
    with pytest.raises(ConfigError, match="--scheduler"):
        make_executor(scheduler=address)
    with pytest.raises(ConfigError, match="not both"):
        make_executor(workers=2, scheduler="tcp://127.0.0.1:1")


def test_a_mission_built_on_workers_is_the_one_built_here(two_workers):
    """The stops' arm parts on two workers (one task a stop, merged in route order): the same
    mission, stats included, as built in this process."""
    from optcover.config import MissionOptions
    from optcover.mission.build import MissionBuilder, StopInput
    from optcover.mission.record import mission_to_json
    from optcover.robot import camera_pose
    from optcover.robot.verifier import Verifier

    mesh = trimesh.creation.box(extents=(0.4, 2.0, 1.6))
    mesh.apply_translation((1.6, 0.0, 0.8))
    verifier = Verifier(None, mesh, seed=0, tolerance=(0.05, 3.0))
    robot = verifier.model
    configurations = [robot.home, robot.configuration([0.4, -1.7, 1.6, 0.1, 1.5708, 0.0])]
    stops = []
    for i, (xy, yaw) in enumerate((((0.0, 0.0), 0.0), ((0.0, 0.6), 0.2), ((0.1, -0.6), -0.2))):
        xy = np.array(xy)
        poses = [camera_pose(robot, q, xy, yaw) for q in configurations]
        stops.append(StopInput(
            i, xy, yaw, (2 * i, 2 * i + 1), np.array([p for p, _ in poses]),
            np.array([d for _, d in poses]), np.array(configurations),
            leg=None if i == 0 else np.array([[0.0, 0.0], xy]),
        ))  # fmt: skip
    options = MissionOptions()
    here = MissionBuilder(robot, verifier.structure, options, seed=0).build(stops)
    tasks = two_workers.n_tasks
    there = MissionBuilder(
        robot, verifier.structure, options, seed=0, verifier_resource=verifier.resource()
    ).build(stops, executor=two_workers)
    assert two_workers.n_tasks == tasks + 3  # one task a stop, on the workers
    assert json.dumps(mission_to_json(here.mission)) == json.dumps(mission_to_json(there.mission))
    assert here.stats == there.stats and here.failed == there.failed
    assert len(here.mission.stops) == 3
