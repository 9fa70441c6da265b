"""Set-cover strategies on Beasley's OR-Library instances (weighted costs).

Runs every strategy of :func:`optcover.cover.solve` on every ``scp*.txt`` instance of a directory
(default: ``../shared/benchmarks/orlib`` next to the repository) and prints, per instance, the
proven optimum from the directory's README and each strategy's objective, proven lower bound and
wall time, then a per-strategy summary: mean and largest excess over the optimum, instances whose
optimum was proven, total and largest time. Writes one CSV row per (instance, strategy).

    python experiments/orlib.py [DIR] [--time-limit 60] [--only 'scpa*'] [--out FILE]
        [--strategies ilp,greedy] [--option ilp.mip_lp_solver=ipm] [--unit]
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import re
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from optcover.cover import read_orlib, solve, strategies  # noqa: E402

DEFAULT_DIR = REPO.parent / "shared" / "benchmarks" / "orlib"


def known_optima(readme: Path) -> dict[str, float]:
    """Parse the README table rows ``| scp41..scp410 | 429 512 ... |`` into {instance: optimum}."""
    optima: dict[str, float] = {}
    if not readme.exists():
        return optima
    in_weighted = False
    for line in readme.read_text().splitlines():
        if line.startswith("## "):
            in_weighted = "weighted" in line.lower()
            continue
        match = re.match(r"\|\s*(scp\w+?)1\.\.(scp\w+)\s*\|([\d\s]+)\|", line)
        if not (in_weighted and match):
            continue
        prefix, values = match.group(1), match.group(3).split()
        for k, value in enumerate(values, start=1):
            optima[f"{prefix}{k}"] = float(value)
    return optima


def parse_options(items: list[str]) -> dict[str, dict]:
    options: dict[str, dict] = {}
    for item in items:
        key, _, raw = item.partition("=")
        strategy, _, name = key.partition(".")
        if not name or not raw:
            raise SystemExit(f"--option wants STRATEGY.NAME=VALUE, got {item!r}")
        value: object = raw
        for convert in (int, float):
            try:
                value = convert(raw)
                break
            except ValueError:
                pass
        if raw in ("True", "False", "true", "false"):
            value = raw.lower() == "true"
        options.setdefault(strategy, {})[name] = value
    return options


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", nargs="?", default=str(DEFAULT_DIR), help="instance directory")
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds per solve")
    parser.add_argument("--only", default=None, help="glob or substring of instance names")
    parser.add_argument("--out", default=str(REPO / "experiments" / "out" / "orlib.csv"))
    parser.add_argument("--strategies", default=",".join(strategies()))
    parser.add_argument("--option", action="append", default=[], help="STRATEGY.NAME=VALUE")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--unit", action="store_true", help="unit costs (no known optima)")
    args = parser.parse_args(argv)

    directory = Path(args.dir)
    if not directory.is_dir():
        print(f"no instance directory {directory}", file=sys.stderr)
        return 2
    files = sorted(directory.glob("scp*.txt"), key=lambda p: (p.stem[:4], len(p.stem), p.stem))
    if args.only:
        pattern = args.only if any(c in args.only for c in "*?[") else f"*{args.only}*"
        files = [p for p in files if fnmatch.fnmatch(p.stem, pattern)]
    if not files:
        print("no instances selected", file=sys.stderr)
        return 2
    optima = {} if args.unit else known_optima(directory / "README.md")
    names = [s for s in args.strategies.split(",") if s]
    extra = parse_options(args.option)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = []
    header = f"{'instance':9} {'m x n':>10} {'opt':>5} | " + " | ".join(
        f"{s:>13} {'bound':>7} {'time':>6}" for s in names
    )
    print(header)
    print("-" * len(header))
    for path in files:
        matrix, costs = read_orlib(path)
        if args.unit:
            costs = None
        optimum = optima.get(path.stem, float("nan"))
        cells = []
        for strategy in names:
            t0 = time.perf_counter()
            result = solve(
                matrix,
                strategy,
                costs=costs,
                time_limit=args.time_limit,
                seed=args.seed,
                **extra.get(strategy, {}),
            )
            wall = time.perf_counter() - t0
            mark = (
                "*"
                if result.status == "OPTIMAL"
                else ("t" if result.status == "TIME_LIMIT" else " ")
            )
            cells.append(f"{result.objective:>12g}{mark} {result.lower_bound:>7g} {wall:>6.2f}")
            rows.append(
                {
                    "instance": path.stem,
                    "n_points": matrix.shape[1],
                    "n_candidates": matrix.shape[0],
                    "nnz": matrix.nnz,
                    "optimum": optimum,
                    "strategy": strategy,
                    "objective": result.objective,
                    "lower_bound": result.lower_bound,
                    "status": result.status,
                    "n_chosen": result.n_chosen,
                    "time_s": round(wall, 4),
                    "excess": result.objective - optimum,
                    "excess_pct": 100 * (result.objective - optimum) / optimum,
                    "solver": result.solver,
                }
            )
        shape = f"{matrix.shape[1]}x{matrix.shape[0]}"
        print(f"{path.stem:9} {shape:>10} {optimum:>5g} | " + " | ".join(cells), flush=True)

    with out.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    print("\n* OPTIMAL (objective meets the proven bound), t TIME_LIMIT")
    print(
        f"{'strategy':14} {'mean excess %':>13} {'max excess %':>12} {'= optimum':>9} "
        f"{'proved':>6} {'total s':>8} {'max s':>7}"
    )
    for strategy in names:
        mine = [r for r in rows if r["strategy"] == strategy]
        excess = np.array([r["excess_pct"] for r in mine], dtype=float)
        known = ~np.isnan(excess)
        hits = sum(1 for r in mine if r["excess"] == 0)
        proved = sum(1 for r in mine if r["status"] == "OPTIMAL")
        times = np.array([r["time_s"] for r in mine])
        mean = f"{excess[known].mean():.2f}" if known.any() else "-"
        worst = f"{excess[known].max():.2f}" if known.any() else "-"
        print(
            f"{strategy:14} {mean:>13} {worst:>12} {hits:>5}/{len(mine):<3} {proved:>6} "
            f"{times.sum():>8.1f} {times.max():>7.2f}"
        )
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
