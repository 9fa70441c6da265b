"""Command line: ``optcover plan``, ``compare``, ``check``, ``export`` and ``config``.

Errors in the input give a one-line message on stderr and exit code 2 (a solver that returns no
usable answer: exit code 3; a broken invariant of optcover's own, a bug: exit code 4); a plan in
which no point at all can be covered exits with code 1 and says why. Progress bars (tqdm) go to stderr; stdout carries only
the summary.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from .config import options as cfg
from .errors import ConfigError, InternalError, OptcoverError, SolverError, one_line

log = logging.getLogger("optcover")

EXIT_OK, EXIT_UNCOVERABLE, EXIT_USAGE, EXIT_SOLVER, EXIT_INTERNAL = 0, 1, 2, 3, 4


class _Parser(argparse.ArgumentParser):
    """argparse with our exit code 2 and a one-line message."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"optcover: error: {message}\n")


#: Command-line flags of ``plan``/``compare``: (flag, where in the options, type, help).
FLAGS = [
    ("--scale", "scale", float, "factor applied to the mesh (0.001 for millimetres)"),
    ("--max-edge", "max_edge", float, "subdivide faces to this edge length (m)"),
    (
        "--point-spacing",
        "point_spacing",
        float,
        "one inspection point per surface patch of this side (m)",
    ),
    ("--d-min", "sensor.d_min", float, "closest viewing distance (m)"),
    ("--d-max", "sensor.d_max", float, "farthest viewing distance (m)"),
    ("--incidence-deg", "sensor.incidence_deg", float, "largest incidence angle (deg)"),
    ("--fov-deg", "sensor.fov_deg", float, "full apex angle of the view cone (deg)"),
    ("--robot-radius", "robot.radius", float, "radius of a disc containing the base (m)"),
    ("--arm-reach", "robot.arm_reach", float, "arm reach from the shoulder (m)"),
    ("--arm-base-height", "robot.arm_base_height", float, "shoulder height above the floor (m)"),
    ("--body-height", "robot.body_height", float, "height of the base body (m)"),
    ("--min-height", "min_height", float, "lowest camera height (m)"),
    ("--max-height", "max_height", float, "highest camera height (m)"),
    ("--samples", "samples", int, "mu: samples per view cone"),
    ("--strategy", "strategy", str, "set-cover strategy: greedy_random, greedy, ilp, lp"),
    ("--seed", "seed", int, "random seed"),
    ("--time-limit", "time_limit", float, "time limit of each solve (s)"),
    ("--pipeline", "pipeline", str, "joint (default) or sequential (the report's path)"),
    ("--objective", "objective", str, "time (default), views (fewest, then bases) or bases"),
    ("--candidates-per-patch", "pool.candidates_per_patch", int, "dense pool: poses per patch"),
    ("--patch-size", "pool.patch_size", float, "dense pool: side of a surface patch (m)"),
    ("--base-step", "joint.base_step", float, "spacing of the candidate base grid (m)"),
    ("--stop-s", "time_model.stop_s", float, "time model: seconds per base stop"),
    ("--view-s", "time_model.view_s", float, "time model: seconds per view"),
    ("--drive-speed", "time_model.drive_speed", float, "time model: base speed (m/s)"),
    ("--keep-per-seed", "keep_per_seed", int, "candidates kept per seed point"),
    ("--max-candidates", "max_candidates", int, "cap on the candidate pool"),
    ("--roadmap-samples", "roadmap_samples", int, "free-floor samples of the roadmap"),
    ("--capture-s", "mission.capture_s", float, "mission: dwell at each view (s)"),
    ("--settle-s", "mission.settle_s", float, "mission: settle time per stop (s)"),
    (
        "--base-tolerance-xy",
        "mission.base_tolerance_xy_m",
        float,
        "mission: parking tolerance in x and y (m; 0 with yaw 0: off)",
    ),
    (
        "--base-tolerance-yaw",
        "mission.base_tolerance_yaw_deg",
        float,
        "mission: parking tolerance in yaw (deg)",
    ),
    (
        "--mission-resolution",
        "mission.resolution_m",
        float,
        "mission: largest move of a robot point between collision checks (m)",
    ),
]


def _add_plan_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "mesh", nargs="?", help="structure mesh (STL/OBJ/PLY/GLB/OFF); default: the bundled tank"
    )
    p.add_argument("--config", help="TOML file (or a plan.json) with options; flags override it")
    p.add_argument(
        "--robot", help="robot config TOML (default: the bundled data/robots/mm_ur5e.toml)"
    )
    p.add_argument(
        "--no-verify", action="store_true",
        help="skip IK and collision checks (the plan then says its viewpoints are unverified)",
    )  # fmt: skip
    p.add_argument(
        "--allow-changed-mesh", action="store_true",
        help="with --config plan.json: plan a mesh whose sha256 differs from the plan's",
    )  # fmt: skip
    p.add_argument(
        "--keep-ground", action="store_true",
        help="keep faces on the floor plane facing up as structure (default: dropped as ground)",
    )  # fmt: skip
    p.add_argument(
        "--no-mission", action="store_true",
        help="no executable mission (view order, arm motions, measured time)",
    )  # fmt: skip
    g = p.add_argument_group("options (defaults: optcover config --print-defaults)")
    for flag, key, kind, help_text in FLAGS:
        g.add_argument(flag, dest=key.replace(".", "__"), type=kind, default=None, help=help_text)
    _verbose_flag(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    run = p.add_argument_group("where it runs (never changes the plan)")
    run.add_argument(
        "--workers", metavar="N|auto", default=None,
        help="run the heavy stages on a local Dask cluster of N worker processes",
    )  # fmt: skip
    run.add_argument(
        "--scheduler", metavar="ADDRESS", default=None,
        help="run the heavy stages on the Dask cluster at ADDRESS (tcp://host:8786)",
    )  # fmt: skip


def _options(args) -> tuple[cfg.PlannerOptions, str | None, float]:
    """Effective options: defaults, then the config file, then the flags given."""
    from .config.file import load_config, reproduce

    options, run = (cfg.PlannerOptions(), {}) if not args.config else load_config(args.config)
    if args.robot:  # the robot's geometry from its config; its reach is its capability map
        from .robot import load_robot_spec

        options = load_robot_spec(args.robot).planner_options(options)
    if args.no_verify:
        options = cfg.replace(options, verify=False)
    if args.keep_ground:
        options = cfg.replace(options, ground=False)
    if args.no_mission:
        options = cfg.replace(options, mission=cfg.replace(options.mission, enabled=False))
    if getattr(args, "calibrate", False):
        options = cfg.replace(options, time_model=cfg.replace(options.time_model, calibrate=True))
    mesh = args.mesh if args.mesh is not None else run.get("mesh")
    scale = run.get("scale", 1.0)
    top, tables = {}, {}
    for _, key, _, _ in FLAGS:
        value = getattr(args, key.replace(".", "__"))
        if value is None:
            continue
        if key == "scale":
            scale = value
        elif "." in key:  # a field of an option table: sensor.d_min, pool.patch_size, ...
            table, name = key.split(".", 1)
            tables.setdefault(table, {})[name] = value
        else:
            top[key] = value
    nested = {t: cfg.replace(getattr(options, t), **fields) for t, fields in tables.items()}
    options = cfg.replace(options, **nested, **top)
    _refuse_unused_flags(args, options)
    options = reproduce(
        options, run, mesh, allow_changed_mesh=args.allow_changed_mesh, robot_given=bool(args.robot)
    )  # --config plan.json: the same mesh and robot files, or one line saying why not
    return options, mesh, scale


def _refuse_unused_flags(args, options: cfg.PlannerOptions) -> None:
    """A flag given that the run would ignore, yet record in the plan's options: refused.

    ``--arm-base-height`` is the centre of the ``arm_reach`` sphere and of the shoulder-camera
    corridor; the joint pipeline's reach is the capability map, so without ``--arm-reach`` (or
    ``pool.corridor``) it changes nothing there.
    """
    if (
        args.robot__arm_base_height is not None
        and options.pipeline == "joint"
        and options.robot.arm_reach is None
        and not options.pool.corridor
    ):
        raise ConfigError(
            "--arm-base-height (robot.arm_base_height) changes nothing on the joint pipeline "
            "without --arm-reach (its reach is the robot's capability map): give --arm-reach too, "
            "or --pipeline sequential"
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


def _output_folder(text: str) -> Path:
    """The ``--out`` folder, checked before any work and without creating anything: it is made
    only when the outputs are written, so a run refused on the way leaves nothing behind
    (:func:`optcover.outputs.folder.check_output_folder`: new, empty or an earlier output folder,
    and writable)."""
    from .outputs.folder import check_output_folder

    if not text.strip():
        raise ConfigError("--out must name a folder, got an empty string")
    return check_output_folder(text)


def _executor(args):
    """The executor of ``--workers`` / ``--scheduler`` (refused before any work when bad)."""
    from .parallel import IN_PROCESS, make_executor, parse_workers

    workers, scheduler = getattr(args, "workers", None), getattr(args, "scheduler", None)
    if workers is None and scheduler is None:
        return IN_PROCESS
    if workers is not None:
        parse_workers(workers)  # a bad count: refused before Dask is even imported
    return make_executor(workers=workers, scheduler=scheduler)


def cmd_plan(args) -> int:
    from . import planner

    options, mesh, scale = _options(args)
    cfg.validate_options(options)  # before any work, and before the output folder exists
    out = _output_folder(args.out)
    _check_ros2_targets(args)
    if options.verify:
        refusal = _robot_refusal(options)
        if refusal:
            print(f"optcover: error: robot: {refusal}", file=sys.stderr)
            return EXIT_USAGE
    t0 = time.perf_counter()
    with _executor(args) as executor:
        progress = _Progress(not args.no_progress)
        try:
            problem = planner.build_problem(
                mesh, options, scale=scale, progress=progress, executor=executor
            )
        finally:
            progress.close()
        plan = planner.solve_problem(problem)
    pictures = _write_outputs(out, plan, problem, pictures=not args.no_pictures)
    cov = plan.coverage
    c = plan.cover
    ver = plan.extra.get("verification", {})
    route = plan.extra.get("route", {})
    print(
        f"plan: {plan.n_viewpoints} viewpoints, {plan.n_bases} bases; "
        f"covered {cov['covered']}/{cov['n_points']} points ({100 * cov['area_fraction']:.1f} % of area); "
        f"{time.perf_counter() - t0:.1f} s"
    )
    mission = plan.extra.get("mission")
    objective = plan.extra.get("objective")
    if mission and objective:
        print(
            f"  mission {mission['time_s']:.0f} s (stops {mission['stops_s']:.0f} s, views "
            f"{mission['views_s']:.0f} s, drive {mission['drive_s']:.0f} s over "
            f"{route.get('length_m', 0):.1f} m); objective {objective['name']}: "
            f"{objective['value']:.6g}, {objective['status']} with lower bound "
            f"{objective['lower_bound']:.6g} (gap {100 * objective['gap']:.1f} %) over the candidate "
            f"pool ({objective['n_candidates']} candidates, {objective['candidates_per_patch']} per "
            f"patch, {objective['n_base_poses']} base poses), not over every pose"
        )
    else:
        print(
            f"  {options.strategy}: {c['status']}, lower bound {c['lower_bound']:g}, gap "
            f"{100 * c['gap']:.1f} % over the candidate pool ({c['n_candidates']} candidates); "
            f"route {route.get('length_m', 0):.1f} m"
        )
    from .joint.calibrate import calibration_line

    if calibration_line(plan):
        print(calibration_line(plan))
    if ver.get("ik"):
        rounds = ver.get("rounds")
        if "pairs_forbidden" in ver:
            aside = ver.get("pairs_set_aside")
            what = f"{ver['pairs_forbidden']} failed checks" + (
                f", {aside} alike to them set aside unchecked" if aside else ""
            )
        else:
            what = f"{ver.get('dropped_candidates', 0)} dropped candidates"
        print(
            f"  verified: all {ver['verified']} viewpoints reached by IK without collision "
            f"({what}; {rounds} round{'s' if rounds != 1 else ''})"
        )
        _print_failure_pairs(ver)
    else:
        print("  not verified: viewpoints were not checked by IK or collision (--no-verify)")
    ground = plan.mesh.get("ground") or {}
    if ground.get("faces"):
        print(
            f"  ground: {ground['faces']} faces ({ground['area_m2']:.1f} m^2) on the floor plane "
            "dropped from the structure (--keep-ground keeps them)"
        )
    if len(cov["uncoverable"]):
        from collections import Counter

        for reason, n in Counter(cov["uncoverable_reason"]).most_common():
            print(f"  uncoverable: {n} points: {reason}")
    print(f"wrote {out / 'plan.json'}" + "".join(f", {p.name}" for p in pictures))
    _write_ros2(plan, args)
    if cov["covered"] == 0 and cov["n_points"] > 0:
        from collections import Counter

        reason, n = Counter(cov["uncoverable_reason"]).most_common(1)[0]
        print(
            f"optcover: no point of the structure can be covered by this robot "
            f"({n} of {cov['n_points']} points: {reason})",
            file=sys.stderr,
        )
        return EXIT_UNCOVERABLE
    return EXIT_OK


def _write_outputs(out: Path, plan, problem, pictures: bool) -> list[Path]:
    """plan.json and (with ``pictures``) the pictures and scene, written as one set into ``out``
    (:func:`optcover.outputs.folder.output_set`: all of this run's files or, on a failure, the
    previous set untouched). Returns the files besides plan.json, as they stand in ``out``."""
    from .outputs import pictures as viz
    from .outputs.folder import output_set

    written = []
    with output_set(out, kind="plan") as folder:
        plan.save(folder / "plan.json")
        if pictures:
            surface = problem.surface
            written.append(
                viz.plot_3d(plan, surface.mesh, folder / "plan_3d.png", surface.face_index)
            )
            written.append(
                viz.plot_top(
                    plan, surface.mesh, folder / "plan_top.png", problem.roadmap, problem.footprint
                )
            )
            if plan.extra.get("linkage") is not None:  # the sequential pipeline's clustering
                written.append(
                    viz.plot_dendrogram(
                        plan.extra["linkage"],
                        2 * plan.robot["arm_reach"],
                        folder / "dendrogram.png",
                    )
                )
            from .outputs.scene_export import write_scene

            written.extend(write_scene(plan, surface.mesh, folder, face_index=surface.face_index))
    return [out / Path(p).name for p in written]


def cmd_compare(args) -> int:
    from . import cover, planner

    options, mesh, scale = _options(args)
    with _executor(args) as executor:
        progress = _Progress(not args.no_progress)
        try:
            problem = planner.build_problem(
                mesh, options, scale=scale, progress=progress, executor=executor
            )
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
        r = cover.solve(m, strategy=name, time_limit=options.time_limit, seed=options.seed)
        print(
            f"{name:<14} {r.objective:>10g} {r.lower_bound:>12g} {100 * r.gap:>7.1f} "
            f"{r.status:>10} {r.time_s:>8.2f}"
        )
    return EXIT_OK


def cmd_check(args) -> int:
    import json

    from .check.checker import check_plan

    report = check_plan(args.plan, args.mesh)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
    else:
        print(report.format_report())
    return EXIT_OK if report.ok else EXIT_UNCOVERABLE


def cmd_config(args) -> int:
    from .config.file import dump_toml, load_config

    if args.print_defaults:
        print(dump_toml(cfg.PlannerOptions()), end="")
        return EXIT_OK
    if args.from_plan:
        options, run = load_config(args.from_plan)
        print(dump_toml(options, mesh=run.get("mesh"), scale=run.get("scale", 1.0)), end="")
        return EXIT_OK
    print("optcover: error: give --print-defaults or --from-plan PLAN.json", file=sys.stderr)
    return EXIT_USAGE


# --------------------------------------------------------------------------------------------
# optcover robot check


def cmd_robot_check(args) -> int:
    """``optcover robot check ROBOT.toml``: exit 0 clean, 1 with warnings, 2 with errors."""
    from .robot import load_robot_spec
    from .robot.check import RobotCheckOptions, check, plot_robot
    from .robot.derive import spec_toml

    out = _output_folder(args.out) if args.out else None
    spec = load_robot_spec(args.robot)
    options = RobotCheckOptions(
        fast=args.fast, survey_samples=args.survey_samples, ik_samples=args.ik_samples,
        capability_map=not args.no_map, seed=args.seed,
    )  # fmt: skip
    report = check(spec, options)
    print(report.format())
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        plot_robot(report, out / "robot.png")
        print(f"wrote {out / 'robot.png'}")
    if args.write_toml:
        Path(args.write_toml).write_text(spec_toml(report.spec))
        print(f"wrote {args.write_toml}")
    return report.status


def _robot_refusal(options) -> str | None:
    """The fast robot check ``plan`` runs: None when clean enough, else the errors in one line.

    Only with ``--robot`` (``robot.spec``): the options' radius and body height (the TOML's, or
    flags over them) against the geometry. Without, the bundled robot plans with the options'
    own radius and body height (``RobotParams``), checked by ``optcover robot check``."""
    import dataclasses

    from .robot import load_robot_spec
    from .robot.check import RobotCheckOptions, check
    from .robot.derive import derived_notes

    if options.robot.spec is None:
        return None
    spec = load_robot_spec(options.robot.spec)
    spec = dataclasses.replace(
        spec, radius=options.robot.radius, body_height=options.robot.body_height
    )
    report = check(spec, RobotCheckOptions(fast=True))
    for line in report.warnings:
        log.warning("robot check: %s", line)
    for line in derived_notes(spec):
        print(f"robot: {line}")
    if report.errors:
        return "; ".join(report.errors) + " (optcover robot check ROBOT.toml tells more)"
    return None


def _print_failure_pairs(ver: dict) -> None:
    """The three link pairs most failed checks collided on."""
    pairs = list((ver.get("failure_pairs") or {}).items())[:3]
    if pairs:
        print("  failed checks by link pair: " + "; ".join(f"{k}: {n}" for k, n in pairs))


def _add_robot_parser(sub) -> None:
    p = sub.add_parser("robot", help="robot tools: optcover robot check ROBOT.toml")
    rsub = p.add_subparsers(dest="robot_command", required=True, parser_class=_Parser)
    c = rsub.add_parser("check", help="check a robot config (exit 0 clean, 1 warnings, 2 errors)")
    c.add_argument("robot", help="robot config TOML")
    c.add_argument("--out", help="folder for the picture robot.png")
    c.add_argument("--write-toml", metavar="OUT", help="write the full TOML derived from it")
    c.add_argument("--fast", action="store_true", help="body and optical axis only")
    c.add_argument(
        "--no-map", action="store_true", help="no capability map (its convergence is not reported)"
    )
    c.add_argument("--survey-samples", type=int, default=1000, help="self-collision survey size")
    c.add_argument("--ik-samples", type=int, default=200, help="IK targets and map poses")
    c.add_argument("--seed", type=int, default=0)
    _verbose_flag(c)
    c.set_defaults(func=cmd_robot_check)


def _add_ros2_targets(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ros2-bag", metavar="DIR",
        help="write the mission as a ROS 2 bag (MCAP) in this new folder (docs/ros2.md)",
    )  # fmt: skip
    p.add_argument(
        "--waypoints", metavar="FILE", help="write the base goals as a Nav2 waypoint YAML file"
    )


def _check_ros2_targets(args) -> None:
    """Refuse a bag folder that exists and is not empty, or a waypoint path that is a folder,
    before any work."""
    from .mission.ros2 import check_bag_dir

    if getattr(args, "ros2_bag", None) is not None:
        check_bag_dir(args.ros2_bag)
    waypoints = getattr(args, "waypoints", None)
    if waypoints is not None and (not waypoints.strip() or Path(waypoints).is_dir()):
        raise ConfigError(f"--waypoints must name a file, got {waypoints!r}")


def _write_ros2(plan, args) -> None:
    """The ROS 2 bag and the Nav2 waypoints the flags ask for, with a line each on stdout."""
    from .mission.ros2 import Ros2Options, write_nav2_waypoints, write_ros2_bag
    from .mission.ros2_timeline import plan_mission
    from .plan.record import plan_view

    view = plan_view(plan)
    if args.ros2_bag is not None:
        options = Ros2Options(
            start_ns=getattr(args, "start_ns", 0),
            stamp_trajectories=getattr(args, "trajectory_stamp", "mission") == "mission",
        )
        bag = write_ros2_bag(view, args.ros2_bag, options)
        mission = plan_mission(view)
        what = (
            f"{sum(1 for s in mission.stops if s.views)} arm trajectories"
            if mission is not None
            else "no arm trajectory: the plan has no mission"
        )
        print(
            f"wrote ROS 2 bag {bag} (MCAP: route, {len(view['bases'])} base goals, {what}, "
            f"{len(view['viewpoints'])} camera poses)"
        )
    if args.waypoints is not None:
        path = write_nav2_waypoints(view, args.waypoints)
        print(f"wrote Nav2 waypoints {path} ({len(view['bases'])} goals)")


def cmd_export(args) -> int:
    from .plan.record import Plan

    if args.ros2_bag is None and args.waypoints is None:
        raise ConfigError("export needs --ros2-bag DIR or --waypoints FILE")
    _check_ros2_targets(args)
    _write_ros2(Plan.load(args.plan), args)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="optcover", description="Inspection planning for a mobile manipulator.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("plan", help="plan viewpoints and bases for a structure")
    _add_plan_options(p)
    p.add_argument("--out", default="optcover-out", help="output folder (plan.json and pictures)")
    p.add_argument("--no-pictures", action="store_true", help="write plan.json only")
    p.add_argument(
        "--calibrate", action="store_true",
        help="solve, fit --stop-s and --view-s to the measured mission, solve again, keep the "
        "shorter measured mission (time_model.calibrate)",
    )  # fmt: skip
    _add_ros2_targets(p)
    p.set_defaults(func=cmd_plan)
    p = sub.add_parser("compare", help="solve one visibility matrix with every set-cover strategy")
    _add_plan_options(p)
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("check", help="re-verify a plan.json independently of the planner")
    p.add_argument("plan", help="plan.json to check")
    p.add_argument("mesh", nargs="?", help="mesh to use instead of the one the plan names")
    p.add_argument("--json", action="store_true", help="machine-readable report")
    _verbose_flag(p)
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("export", help="write a plan's mission for ROS 2 (bag, Nav2 waypoints)")
    p.add_argument("plan", help="plan.json to export")
    _add_ros2_targets(p)
    p.add_argument(
        "--start-ns", type=int, default=0, help="bag time of the mission start (ns since the epoch)"
    )
    p.add_argument(
        "--trajectory-stamp", choices=("mission", "zero"), default="mission",
        help="arm trajectories stamped at their mission time, or zero (start on receipt)",
    )  # fmt: skip
    _verbose_flag(p)
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("config", help="print a complete commented configuration file")
    p.add_argument("--print-defaults", action="store_true", help="every option with its default")
    p.add_argument("--from-plan", metavar="PLAN", help="the options a plan.json was made with")
    p.set_defaults(func=cmd_config)
    _add_robot_parser(sub)
    _add_simulate(sub)
    return parser


def _add_simulate(sub) -> None:
    """``optcover simulate`` (:mod:`optcover.simulation.command`)."""
    from .simulation.command import add_parser

    add_parser(sub)


def _verbose_flag(parser) -> None:
    """``-v`` / ``-vv`` on a command: more log output, other libraries' information with -vv."""
    parser.add_argument(
        "-v", "--verbose", action="count", default=0,
        help="more log output (-vv: also other libraries' information)",
    )  # fmt: skip


class _OwnRecords(logging.Filter):
    """Log records of other libraries (trimesh's, say) reach the terminal only with ``-v`` (their
    warnings; their information, toppra's line per timed path say, with ``-vv``), marked with
    their logger's name: the terminal carries optcover's messages, not theirs."""

    def __init__(self, verbose: int):
        super().__init__()
        self.verbose = verbose

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name == "optcover" or record.name.startswith("optcover."):
            return True
        if not self.verbose:
            return False
        if self.verbose < 2 and record.levelno < logging.WARNING and record.name != "py.warnings":
            return False
        record.msg, record.args = f"[{record.name}] {one_line(record.getMessage())}", ()
        return True


def _log_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A library's Python warning (numpy's RuntimeWarning, say) as one log line, shown with -v."""
    logging.getLogger("py.warnings").info(
        "%s: %s (%s:%d)", category.__name__, one_line(message), Path(filename).name, lineno
    )


def main(argv=None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    verbose = getattr(args, "verbose", 0)
    level = logging.WARNING - 10 * min(verbose, 2)
    root = logging.getLogger()
    fresh = not root.handlers
    logging.basicConfig(
        level=level, format="optcover: %(levelname)s: %(message)s", stream=sys.stderr
    )
    if fresh:  # the handler basicConfig made (an application or pytest may have its own)
        root.handlers[0].addFilter(_OwnRecords(verbose))
    with warnings.catch_warnings():
        warnings.showwarning = _log_warning
        return _run(args)


def _run(args) -> int:
    try:
        return args.func(args)
    except SolverError as exc:  # not the user's input: a solver gave no usable answer
        print(f"optcover: solver failure: {one_line(exc)}", file=sys.stderr)
        return EXIT_SOLVER
    except OptcoverError as exc:
        print(f"optcover: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:  # writing outputs: a full disk, a read-only folder
        name = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"optcover: error: cannot write{name}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except InternalError as exc:  # a bug of ours: one line, and say so
        print(f"optcover: internal error: {one_line(exc)} (please report)", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("optcover: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
