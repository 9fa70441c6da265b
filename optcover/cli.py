"""Command line: ``optcover plan``, ``optcover compare``, ``optcover check``.

Errors in the input give a one-line message on stderr and exit code 2; a plan in which no point at all
can be covered exits with code 1 and says why. Progress bars (tqdm) go to stderr; stdout carries only
the summary.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from . import config as cfg
from .errors import OptcoverError

log = logging.getLogger("optcover")

EXIT_OK, EXIT_UNCOVERABLE, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with our exit code 2 and a one-line message."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"optcover: error: {message}\n")


def _add_plan_options(p: argparse.ArgumentParser) -> None:
    d = cfg.PlannerOptions()
    s, r = d.sensor, d.robot
    p.add_argument(
        "mesh", nargs="?", help="structure mesh (STL/OBJ/PLY/GLB/OFF); default: the bundled tank"
    )
    p.add_argument(
        "--scale", type=float, default=1.0, help="factor applied to the mesh (0.001 for mm)"
    )
    p.add_argument(
        "--max-edge", type=float, default=None, help="subdivide faces to this edge length (m)"
    )
    g = p.add_argument_group("sensor")
    g.add_argument("--d-min", type=float, default=s.d_min, help="closest viewing distance (m)")
    g.add_argument("--d-max", type=float, default=s.d_max, help="farthest viewing distance (m)")
    g.add_argument(
        "--incidence-deg", type=float, default=s.incidence_deg, help="max incidence angle"
    )
    g.add_argument(
        "--fov-deg", type=float, default=s.fov_deg, help="full apex angle of the view cone"
    )
    g = p.add_argument_group("robot")
    g.add_argument(
        "--robot-radius", type=float, default=None, help=f"base radius (m), default {r.radius}"
    )
    g.add_argument("--arm-reach", type=float, default=None, help="arm reach from the shoulder (m)")
    g.add_argument("--arm-base-height", type=float, default=None, help="shoulder height (m)")
    g.add_argument("--body-height", type=float, default=None, help="height of the base body (m)")
    g = p.add_argument_group("planning")
    g.add_argument(
        "--min-height", type=float, default=d.min_height, help="lowest camera height (m)"
    )
    g.add_argument(
        "--max-height", type=float, default=d.max_height, help="highest camera height (m)"
    )
    g.add_argument("--samples", type=int, default=d.samples, help="mu: samples per view cone")
    g.add_argument(
        "--strategy", default=d.strategy, help="set-cover strategy (see 'optcover compare')"
    )
    g.add_argument("--seed", type=int, default=d.seed, help="random seed")
    g.add_argument("--time-limit", type=float, default=None, help="set-cover time limit (s)")
    g.add_argument(
        "--keep-per-seed", type=int, default=d.keep_per_seed, help="candidates kept per seed"
    )
    g.add_argument("--max-candidates", type=int, default=None, help="cap on the candidate pool")
    g.add_argument(
        "--roadmap-samples", type=int, default=d.roadmap_samples, help="free-floor samples"
    )
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _options(args) -> cfg.PlannerOptions:
    d = cfg.PlannerOptions()
    robot = d.robot
    changes = {
        "radius": args.robot_radius,
        "arm_reach": args.arm_reach,
        "arm_base_height": args.arm_base_height,
        "body_height": args.body_height,
    }
    robot = cfg.replace(robot, **{k: v for k, v in changes.items() if v is not None})
    sensor = cfg.SensorModel(args.d_min, args.d_max, args.incidence_deg, args.fov_deg)
    return cfg.replace(
        d,
        sensor=sensor,
        robot=robot,
        min_height=args.min_height,
        max_height=args.max_height,
        samples=args.samples,
        strategy=args.strategy,
        seed=args.seed,
        max_edge=args.max_edge,
        time_limit=args.time_limit,
        keep_per_seed=args.keep_per_seed,
        max_candidates=args.max_candidates,
        roadmap_samples=args.roadmap_samples,
    )


class _Progress:
    """tqdm bars per stage, on stderr."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty() or enabled == "force"
        self.bars = {}

    def __call__(self, stage, done, total):
        if not self.enabled:
            return
        from tqdm import tqdm

        bar = self.bars.get(stage)
        if bar is None:
            bar = self.bars[stage] = tqdm(total=total, desc=stage, unit="pt", leave=False)
        bar.update(done - bar.n)

    def close(self):
        for bar in self.bars.values():
            bar.close()


def _check_strategy(name: str) -> None:
    from . import cover

    if name not in cover.strategies():
        from .errors import unknown_option

        raise unknown_option("strategy", name, cover.strategies())


def cmd_plan(args) -> int:
    from . import planner, viz

    options = _options(args)
    _check_strategy(options.strategy)
    out = Path(args.out)
    progress = _Progress(not args.no_progress)
    t0 = time.perf_counter()
    try:
        problem = planner.build_problem(args.mesh, options, scale=args.scale, progress=progress)
    finally:
        progress.close()
    plan = planner.solve_problem(problem)
    out.mkdir(parents=True, exist_ok=True)
    plan.save(out / "plan.json")
    pictures = []
    if not args.no_pictures:
        surface = problem.surface
        pictures.append(viz.plot_3d(plan, surface.mesh, out / "plan_3d.png", surface.face_index))
        pictures.append(
            viz.plot_top(
                plan, surface.mesh, out / "plan_top.png", problem.roadmap, problem.footprint
            )
        )
        pictures.append(
            viz.plot_dendrogram(
                plan.extra.get("linkage"), 2 * options.robot.arm_reach, out / "dendrogram.png"
            )
        )
    cov = plan.coverage
    c = plan.cover
    print(
        f"plan: {plan.n_viewpoints} viewpoints, {plan.n_bases} bases; "
        f"covered {cov['covered']}/{cov['n_points']} points ({100 * cov['area_fraction']:.1f} % of area); "
        f"{options.strategy}: {c['status']}, lower bound {c['lower_bound']:g}, gap {100 * c['gap']:.1f} %; "
        f"{time.perf_counter() - t0:.1f} s"
    )
    if len(cov["uncoverable"]):
        from collections import Counter

        for reason, n in Counter(cov["uncoverable_reason"]).most_common():
            print(f"  uncoverable: {n} points: {reason}")
    print(f"wrote {out / 'plan.json'}" + "".join(f", {p.name}" for p in pictures))
    if cov["covered"] == 0 and cov["n_points"] > 0:
        print("optcover: no point of the structure can be covered by this robot", file=sys.stderr)
        return EXIT_UNCOVERABLE
    return EXIT_OK


def cmd_compare(args) -> int:
    from . import cover, planner

    options = _options(args)
    progress = _Progress(not args.no_progress)
    try:
        problem = planner.build_problem(args.mesh, options, scale=args.scale, progress=progress)
    finally:
        progress.close()
    m = problem.pool.matrix
    print(
        f"visibility matrix: {m.shape[0]} candidates x {m.shape[1]} points, {m.nnz} pairs; "
        f"{len(problem.pool.uncoverable)} points uncoverable"
    )
    print(
        f"{'strategy':<14} {'viewpoints':>10} {'lower bound':>12} {'gap %':>7} {'status':>10} {'time s':>8}"
    )
    for name in cover.strategies():
        r = cover.solve(m, strategy=name, time_limit=args.time_limit, seed=options.seed)
        print(
            f"{name:<14} {r.objective:>10g} {r.lower_bound:>12g} {100 * r.gap:>7.1f} "
            f"{r.status:>10} {r.time_s:>8.2f}"
        )
    return EXIT_OK


def cmd_check(args) -> int:
    import json

    from .check import check_plan

    report = check_plan(args.plan, args.mesh)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
    else:
        print(report.format_report())
    return EXIT_OK if report.ok else EXIT_UNCOVERABLE


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="optcover", description="Inspection planning for a mobile manipulator.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("plan", help="plan viewpoints and bases for a structure")
    _add_plan_options(p)
    p.add_argument("--out", default="optcover-out", help="output folder (plan.json and pictures)")
    p.add_argument("--no-pictures", action="store_true", help="write plan.json only")
    p.set_defaults(func=cmd_plan)
    p = sub.add_parser("compare", help="solve one visibility matrix with every set-cover strategy")
    _add_plan_options(p)
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("check", help="re-verify a plan.json independently of the planner")
    p.add_argument("plan", help="plan.json to check")
    p.add_argument("mesh", nargs="?", help="mesh to use instead of the one the plan names")
    p.add_argument("--json", action="store_true", help="machine-readable report")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    p.set_defaults(func=cmd_check)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = (
        logging.WARNING - 10 * min(args.verbose, 2) if hasattr(args, "verbose") else logging.WARNING
    )
    logging.basicConfig(
        level=level, format="optcover: %(levelname)s: %(message)s", stream=sys.stderr
    )
    try:
        return args.func(args)
    except OptcoverError as exc:
        print(f"optcover: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("optcover: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
