"""Plans of a fixed set of cases, reduced to a digest: do two versions of optcover plan the same?

Each case is planned and its ``plan.json`` reduced to a canonical form without what measures the run
rather than the plan (``timings_s``, the seconds of a stage or a solve, the absolute paths of the mesh
and robot files on this machine). ``record`` writes each digest (SHA-256 of the canonical JSON) and a
summary (views, bases, covered points, objective) to ``experiments/identity_baseline.json``;
``compare`` plans again and prints, per case, whether the digest is the same, and where it is not
the first keys that differ (from the canonical plans kept in ``experiments/out/identity/``).
The baseline also records the versions of the dependencies that compute a plan
(:data:`DEPENDENCIES`): a plan can change with them (a fresh environment's newer cvxpy, trimesh or
HiGHS) with optcover unchanged, and ``compare`` names those that differ from the recording.

    python experiments/plan_identity.py record            # before a change
    python experiments/plan_identity.py compare           # after it: exit 1 on any difference
    python experiments/plan_identity.py compare --cases tank-0 elevated-11

The set: the bundled tank (defaults), ElevatedTank (the report's parameters), the bunny (2 m, 16k
faces), TIAGo (``data/robots/tiago.toml``, example-robot-data) on a 1.2 x 0.8 x 1 m box, seeds 0 and
11, and the sequential path on the tank and ElevatedTank, seed 0.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

from common import OUT, REPO, REPORT, benchmark_mesh

from optcover import planner
from optcover.config.options import PlannerOptions, replace

BASELINE = REPO / "experiments" / "identity_baseline.json"
KEEP = OUT / "identity"

#: Keys that measure the run, not the plan: dropped wherever they stand.
RUN_KEYS = {"timings_s", "time_s"}
#: Sections where ``time_s`` is a planned mission time, kept.
PLANNED_TIME = {"mission", "objective"}
#: The distributions whose versions can change a plan with optcover unchanged.
DEPENDENCIES = (
    "numpy", "scipy", "trimesh", "embreex", "shapely", "cvxpy", "clarabel", "highspy",
    "python-fcl", "pin", "ompl", "toppra",
)  # fmt: skip
#: The baseline's key for them (not a case).
ENVIRONMENT = "_environment"


def environment() -> dict:
    """``{distribution: version}`` of :data:`DEPENDENCIES` here (None: not installed)."""
    from importlib import metadata

    out = {}
    for name in DEPENDENCIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


#: Keys holding this machine's absolute paths.
PATH_KEYS = {"path", "urdf", "spec", "srdf", "package_dirs"}


def _box(path: Path) -> Path:
    import trimesh

    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        box = trimesh.creation.box(extents=(1.2, 0.8, 1.0))
        box.apply_translation((0.0, 0.0, 0.5))
        box.export(path)
    return path


def _tiago(options: PlannerOptions) -> PlannerOptions:
    from optcover.robot import load_robot_spec

    return load_robot_spec(REPO / "data" / "robots" / "tiago.toml").planner_options(options)


def cases() -> dict:
    """name -> (mesh source thunk, options thunk)."""
    out = {}
    for seed in (0, 11):
        out[f"tank-{seed}"] = (lambda: None, lambda s=seed: PlannerOptions(seed=s))
        out[f"elevated-{seed}"] = (
            lambda: benchmark_mesh("ElevatedTank.stl"),
            lambda s=seed: replace(REPORT, seed=s),
        )
        out[f"bunny-{seed}"] = (
            lambda: benchmark_mesh("bunny.ply"),
            lambda s=seed: PlannerOptions(seed=s),
        )
        out[f"tiago-box-{seed}"] = (
            lambda: _box(OUT / "meshes" / "box_1.2x0.8x1.stl"),
            lambda s=seed: _tiago(PlannerOptions(seed=s)),
        )
    out["tank-sequential-0"] = (lambda: None, lambda: PlannerOptions(pipeline="sequential"))
    out["elevated-sequential-0"] = (
        lambda: benchmark_mesh("ElevatedTank.stl"),
        lambda: replace(REPORT, pipeline="sequential"),
    )
    return out


def canonical(data, section: str | None = None):
    """The plan's JSON without run measurements and machine paths (a new object)."""
    if isinstance(data, dict):
        out = {}
        for key, value in data.items():
            if key in RUN_KEYS and not (key == "time_s" and section in PLANNED_TIME):
                continue
            if key in PATH_KEYS and isinstance(value, (str, list)):
                value = _names(value)
            out[key] = canonical(value, section if section is not None else key)
        return out
    if isinstance(data, list):
        return [canonical(v, section) for v in data]
    return data


def _names(value):
    """A path (or list of paths) reduced to its file name: the same on every machine."""
    if isinstance(value, list):
        return [_names(v) for v in value]
    if isinstance(value, str) and ("/" in value or "\\" in value):
        return Path(value).name
    return value


def summary(plan_json: dict) -> dict:
    cover = plan_json.get("cover", {})
    return {
        "views": len(plan_json["viewpoints"]),
        "bases": len(plan_json["bases"]),
        "covered": plan_json["coverage"]["covered"],
        "n_points": plan_json["coverage"]["n_points"],
        "objective": cover.get("objective"),
    }


def run_case(name: str, thunks) -> tuple[str, dict, dict, float]:
    mesh_thunk, options_thunk = thunks
    t0 = time.perf_counter()
    plan = planner.plan(mesh_thunk(), options_thunk())
    seconds = time.perf_counter() - t0
    data = canonical(json.loads(plan.to_json()))
    text = json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest(), data, summary(data), seconds


def _without_options(plan: dict) -> dict:
    """The plan without ``options``: a change of the options' layout (a new table, a key moved)
    with every plan key the same is a plan unchanged."""
    return {k: v for k, v in plan.items() if k != "options"}


def first_differences(a, b, where="", limit=8, tol=0.0) -> list[str]:
    """The first ``limit`` differences between two canonical plans (floats within ``tol``, relative
    or absolute, count as equal)."""
    out: list[str] = []
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if a == b or (tol > 0 and abs(a - b) <= tol * max(1.0, abs(a), abs(b))):
            return []
        return [f"{where}: {a!r} vs {b!r}"]
    if type(a) is not type(b):
        return [f"{where or '/'}: {type(a).__name__} vs {type(b).__name__}"]
    if isinstance(a, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{where}/{key}: only in {'before' if key in a else 'after'}")
            else:
                out += first_differences(a[key], b[key], f"{where}/{key}", limit, tol)
            if len(out) >= limit:
                break
    elif isinstance(a, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} vs {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            out += first_differences(x, y, f"{where}[{i}]", limit, tol)
            if len(out) >= limit:
                break
    elif a != b:
        out.append(f"{where}: {str(a)[:60]} vs {str(b)[:60]}")
    return out[:limit]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("record", "compare"))
    parser.add_argument("--cases", nargs="*", help="case names (default: all)")
    parser.add_argument(
        "--tolerance", type=float, default=1e-9,
        help="a plan that differs only in floats within this (relative) is reported as equal "
        "within it (default 1e-9); digests still decide 'identical'",
    )  # fmt: skip
    args = parser.parse_args(argv)
    all_cases = cases()
    names = args.cases or list(all_cases)
    unknown = sorted(set(names) - set(all_cases))
    if unknown:
        parser.error(f"unknown case(s) {unknown}; known: {sorted(all_cases)}")
    baseline = json.loads(BASELINE.read_text()) if BASELINE.exists() else {}
    here = environment()
    if args.mode == "record":
        baseline[ENVIRONMENT] = here
    else:
        recorded_env = baseline.get(ENVIRONMENT, {})
        changed_env = [
            f"{k} {recorded_env.get(k, '?')} -> {v}"
            for k, v in here.items()
            if recorded_env.get(k, "?") != v
        ]
        if changed_env:
            print("the environment differs from the recording (a plan may differ for it alone): "
                  + "; ".join(changed_env), flush=True)  # fmt: skip
    KEEP.mkdir(parents=True, exist_ok=True)
    differ = 0
    for name in names:
        digest, data, info, seconds = run_case(name, all_cases[name])
        kept = KEEP / f"{name}.{args.mode}.json"
        kept.write_text(json.dumps(data, sort_keys=True, indent=1))
        if args.mode == "record":
            baseline[name] = {"sha256": digest, **info}
            BASELINE.write_text(json.dumps(baseline, indent=1, sort_keys=True) + "\n")
            print(f"{name:24s} recorded {digest[:12]} {info} in {seconds:.1f} s", flush=True)
            continue
        before = baseline.get(name)
        if before is None:
            print(f"{name:24s} no baseline; now {info}")
            differ += 1
        elif before["sha256"] == digest:
            print(
                f"{name:24s} identical ({info['views']} views, {info['bases']} bases) "
                f"in {seconds:.1f} s",
                flush=True,
            )
        else:
            old = KEEP / f"{name}.record.json"
            recorded = json.loads(old.read_text()) if old.exists() else None
            if recorded is not None and not first_differences(
                _without_options(recorded), _without_options(data)
            ):
                changed = first_differences(recorded.get("options"), data.get("options"), limit=4)
                print(
                    f"{name:24s} identical apart from plan.options ({info['views']} views, "
                    f"{info['bases']} bases; options: {'; '.join(changed)})",
                    flush=True,
                )
                continue
            if recorded is not None and not first_differences(
                _without_options(recorded), _without_options(data), limit=1, tol=args.tolerance
            ):
                print(
                    f"{name:24s} equal within {args.tolerance:g} ({info['views']} views, "
                    f"{info['bases']} bases), not bit for bit",
                    flush=True,
                )
                continue
            differ += 1
            print(f"{name:24s} DIFFERS: before {before}, after {info}", flush=True)
            if recorded is not None:
                for line in first_differences(recorded, data, tol=args.tolerance):
                    print(f"    {line}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
