"""How the planner scales with the mesh, in this process and on Dask workers.

The bunny (2 m, 16k faces) subdivided 0-5 times (16k, 65k, 260k, 1M, 4.2M, 16.7M faces), planned
verified with the default options, seed 0, in-process and with ``--workers 2`` (a LocalCluster);
each run in a fresh Python process, so that its peak memory is its own. Per run: seconds per
stage (the plan's ``timings_s``), peak RSS of the planning process per stage (sampled every
50 ms and attributed to the stage running then) and the workers' peak, and the digest of the
canonical plan.json (``plan_identity.canonical``): the two modes must plan the same.

    python experiments/bench_scale.py                      # 16k .. 1M, both modes
    python experiments/bench_scale.py --levels 3 --modes 0 2
    python experiments/bench_scale.py --levels 4 5 --modes 2

Prints a table and the fitted growth exponents (time and memory ~ faces^k), writes
``experiments/out/bench_scale.csv``, and the load average of the machine at each run (shared
machine: read the times against it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from common import OUT, benchmark_mesh, write_csv

HERE = Path(__file__).resolve().parent
#: The plan's stages in the order they run (``timings_s`` keys).
STAGES = ("load", "capability_map", "roadmap", "candidates", "solve_verify", "polish", "refine",
          "route", "mission")  # fmt: skip


def bunny(level: int):
    import trimesh

    mesh = trimesh.load(benchmark_mesh("bunny.ply"), force="mesh")
    for _ in range(level):
        mesh = mesh.subdivide()
    return mesh


class Sampler:
    """RSS of this process and of its children (the Dask workers), every ``dt`` seconds; the list
    of children is found again every ``refresh`` seconds only (psutil finds it by a scan of every
    process in /proc: every 50 ms, it kept this thread busy for 54 of a 4 M run's 345 sampled
    seconds, beside the run it measures)."""

    def __init__(self, dt: float = 0.05, refresh: float = 1.0):
        import psutil

        self.proc = psutil.Process()
        self.dt, self.refresh = dt, refresh
        self.samples: list[tuple[float, int, int]] = []  # (time, own rss, workers' rss)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        import psutil

        children, found = [], -float("inf")
        while not self._stop.is_set():
            own = self.proc.memory_info().rss
            if time.perf_counter() - found >= self.refresh:
                children, found = self.proc.children(recursive=True), time.perf_counter()
            kids = 0
            for child in children:
                try:
                    kids += child.memory_info().rss
                except psutil.Error:
                    pass
            self.samples.append((time.perf_counter(), own, kids))
            self._stop.wait(self.dt)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def one(level: int, workers: int) -> dict:
    """Plan the bunny at ``level`` with ``workers`` (0: in-process); the run's record."""
    import resource

    sys.path.insert(0, str(HERE))
    from plan_identity import canonical

    from optcover import planner
    from optcover.config.options import PlannerOptions

    mesh = bunny(level)
    faces = len(mesh.faces)
    t_start = time.perf_counter()
    executor = None
    if workers:
        from optcover.parallel import make_executor

        executor = make_executor(workers=workers)
    t_cluster = time.perf_counter() - t_start
    with Sampler() as sampler:
        t0 = time.perf_counter()
        extra = {} if executor is None else {"executor": executor}  # (older optcover: none)
        plan = planner.plan(mesh, PlannerOptions(seed=0), **extra)
        wall = time.perf_counter() - t0
    if executor is not None:
        executor.close()
    digest = hashlib.sha256(
        json.dumps(canonical(json.loads(plan.to_json())), sort_keys=True).encode()
    ).hexdigest()
    timings = {k: v for k, v in plan.timings_s.items() if isinstance(v, (int, float))}
    row = {
        "faces": faces,
        "mode": f"workers={workers}" if workers else "in-process",
        "wall_s": round(wall, 2),
        "cluster_start_s": round(t_cluster, 2),
        **{f"{k}_s": round(timings.get(k, 0.0), 2) for k in (*STAGES, "verify")},
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
    }
    # peak RSS per stage: the stages run one after another from t0, for their timings
    edges, t = {}, t0
    for stage in STAGES:
        edges[stage] = (t, t + timings.get(stage, 0.0))
        t += timings.get(stage, 0.0)
    for stage, (a, b) in edges.items():
        own = [s[1] for s in sampler.samples if a <= s[0] <= b]
        row[f"rss_{stage}_mb"] = round(max(own) / 2**20) if own else ""
    row["workers_peak_rss_mb"] = round(max((s[2] for s in sampler.samples), default=0) / 2**20)
    row["views"], row["bases"] = plan.n_viewpoints, plan.n_bases
    row["points"] = int(len(plan.points["positions"]))
    row["area_fraction"] = round(float(plan.coverage["area_fraction"]), 4)
    body = plan.extra.get("verification", {}).get("collision_body", {})
    row["collision_faces"], row["deviation_mm"] = (
        body.get("faces", ""),
        round(1000 * body.get("deviation_m", 0.0), 1),
    )
    row["mission_duration_s"] = round(
        plan.extra["mission"]["time_s"], 1
    )  # the plan's, not the stage
    row["digest"] = digest[:16]
    row["load_avg"] = round(os.getloadavg()[0], 1)
    row["cores"] = len(os.sched_getaffinity(0))
    return row


def fit(xs, ys) -> float | None:
    """Exponent k of ys ~ xs^k (least squares in log-log)."""
    import numpy as np

    pairs = [(x, y) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
    if len(pairs) < 2:
        return None
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(x, y, 1)[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument(
        "--modes", type=int, nargs="+", default=[0, 2], help="0: in-process; N: workers"
    )
    ap.add_argument(
        "--one", nargs=2, type=int, metavar=("LEVEL", "WORKERS"), help=argparse.SUPPRESS
    )
    ap.add_argument("--csv", default=str(OUT / "bench_scale.csv"))
    args = ap.parse_args(argv)
    if args.one:
        print("ROW " + json.dumps(one(*args.one)), flush=True)
        return 0
    rows = []
    for level in args.levels:
        for workers in args.modes:
            root = os.environ.get("OPTCOVER_ROOT", str(HERE.parent))  # another checkout's code
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, str(HERE)]))
            run = subprocess.run(
                [sys.executable, __file__, "--one", str(level), str(workers)],
                capture_output=True, text=True, env=env,
            )  # fmt: skip
            line = [x for x in run.stdout.splitlines() if x.startswith("ROW ")]
            if run.returncode != 0 or not line:
                print(f"level {level} workers {workers} failed:\n{run.stderr[-2000:]}")
                continue
            row = json.loads(line[0][4:])
            rows.append(row)
            print(
                f"{row['faces']:>9} {row['mode']:<10} wall {row['wall_s']:7.1f} s  cand "
                f"{row['candidates_s']:6.1f}  solve+verify {row['solve_verify_s']:6.1f}  refine "
                f"{row['refine_s']:5.1f}  peak {row['peak_rss_mb']:5d} MB (workers "
                f"{row['workers_peak_rss_mb']} MB)  {row['digest']}  load {row['load_avg']}",
                flush=True,
            )
    if not rows:
        return 1
    path = write_csv(rows, args.csv)
    print(f"\nwrote {path}")
    keys = ["faces", "mode", "wall_s", *[f"{s}_s" for s in STAGES], "verify_s", "peak_rss_mb",
            "workers_peak_rss_mb", "digest", "load_avg"]  # fmt: skip
    print(" | ".join(keys))
    for r in rows:
        print(" | ".join(str(r.get(k, "")) for k in keys))
    by_faces: dict = {}
    for r in rows:
        by_faces.setdefault(r["faces"], {})[r["mode"]] = r
    for faces, modes in sorted(by_faces.items()):
        if "in-process" in modes and len(modes) > 1:
            a = modes["in-process"]
            for mode, b in modes.items():
                if mode == "in-process":
                    continue
                par_a = a["candidates_s"] + a["verify_s"]
                par_b = b["candidates_s"] + b["verify_s"]
                print(
                    f"{faces} faces, {mode}: same plan {a['digest'] == b['digest']}; whole run "
                    f"{a['wall_s'] / b['wall_s']:.2f}x; pool {a['candidates_s'] / max(b['candidates_s'], 1e-9):.2f}x; "
                    f"refine {a['refine_s'] / max(b['refine_s'], 1e-9):.2f}x; solve+verify "
                    f"{a['solve_verify_s'] / max(b['solve_verify_s'], 1e-9):.2f}x "
                    f"(pool + checks' own seconds {par_a:.1f} vs {par_b:.1f})"
                )
    for mode in sorted({r["mode"] for r in rows}):
        sel = [r for r in rows if r["mode"] == mode]
        kt = fit([r["faces"] for r in sel], [r["wall_s"] for r in sel])
        km = fit([r["faces"] for r in sel], [r["peak_rss_mb"] for r in sel])
        if kt is not None:
            print(f"{mode}: time ~ faces^{kt:.2f}, peak memory ~ faces^{km:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
