"""Configuration files: every option of ``optcover plan`` in TOML.

The file has top-level keys for the run (``mesh``, ``scale`` and the planning options) and a table each
for ``[sensor]`` and ``[robot]``. Unknown keys are errors that list the valid ones. A ``plan.json`` may
stand in for a TOML file: its recorded ``options`` (and mesh) reproduce the run, once
:func:`reproduce` has checked that the mesh and the robot files are those the plan was made from.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ..errors import ConfigError, unknown_option
from . import options as cfg

#: One line of help per option, written as comments by :func:`dump_toml`.
HELP = {
    "mesh": "structure mesh (STL/OBJ/PLY/GLB/OFF); empty: the bundled tank",
    "scale": "factor applied to the mesh's vertices (0.001 for millimetres)",
    "min_height": "lowest camera height above the floor (m)",
    "max_height": "highest camera height above the floor (m)",
    "samples": "mu: candidate viewpoints sampled in each seed point's view cone",
    "strategy": "set-cover strategy: greedy_random, greedy, ilp, lp",
    "seed": "seed of every random choice (same seed, same plan)",
    "max_edge": "subdivide faces to this edge length before taking inspection points (m)",
    "clearance": "drop candidates closer than this to the surface (m)",
    "roadmap_samples": "free-floor samples of the roadmap",
    "roadmap_neighbors": "neighbours each roadmap sample tries to join",
    "keep_per_seed": "candidates kept in the pool from each seed point",
    "max_candidates": "cap on the candidate pool",
    "time_limit": "wall-clock safety net of each solve (s); a plan stopped by it depends on the machine",
    "verify": "verify every viewpoint by IK and collision checks with the robot model",
    "ground": "drop faces lying on the floor plane facing up (a scanned ground) from the structure",
    "d_min": "closest viewing distance (m)",
    "d_max": "farthest viewing distance (m)",
    "incidence_deg": "largest angle between a surface normal and the view ray (deg)",
    "fov_deg": "full apex angle of the camera's view cone (deg)",
    "image_width": "camera image width (pixels)",
    "image_height": "camera image height (pixels)",
    "max_mm_per_px": "a point is seen only if sampled this finely (mm per pixel); unset: no limit",
    "radius": "radius of a disc containing the base footprint (m)",
    "arm_reach": "reach of the arm from its shoulder (m)",
    "arm_base_height": "height of the arm's shoulder above the floor (m)",
    "body_height": "height of the base body; structure below it blocks the base (m)",
    "urdf": "robot URDF (empty: the bundled robot)",
    "camera_frame": "camera frame in the URDF",
    "optical_axis": "axis of the camera frame it looks along",
    "spec": "robot config TOML (empty: the bundled robot)",
    "pipeline": "joint (bases and views together, default) or sequential (the report's path)",
    "objective": "time (mission time, default), views (fewest views, then bases) or bases",
    "candidates_per_patch": "camera poses kept per surface patch in the dense pool",
    "point_spacing": "one inspection point per surface patch of this side (m); default: one per face",
    "max_points": "above this many faces, one inspection point per patch sized for about this many",
    "patch_size": "side of the cells that cut the surface into patches (m)",
    "oversample": "cone samples drawn per candidate wanted",
    "second_round_below": "points seen by fewer first-round candidates seed a second round of their own",
    "second_oversample": "cone samples per candidate wanted in the second round (within the first round's in all)",
    "dominance_work": "word operations the removal of dominated candidates may spend (a work limit)",
    "corridor": "a base reaches a camera only if its shoulder-camera segment misses the structure",
    "stop_s": "time of one base stop: drive in, settle, localise, unfold (s)",
    "view_s": "time of one view: move the arm, settle, capture (s)",
    "drive_speed": "base speed along the roadmap (m/s)",
    "calibrate": "solve, fit stop_s and view_s to the measured mission, solve again, keep the shorter",
    "base_step": "spacing of the grid of candidate base cells (m)",
    "yaw_bins": "base yaws per cell when the reach depends on the base yaw",
    "max_rounds": "most solves of the lazy verification loop",
    "mip_rel_gap": "relative gap at which HiGHS stops the joint ILP",
    "round_gap": "relative gap of the lazy verification's joint ILPs until one's pairs all verify",
    "mip_max_nodes": "branch-and-bound nodes each joint MIP may explore (a work limit: same plan on any machine)",
    "mip_work": "joint MIP work limit in nodes x nonzeros: fewer nodes on a large model (0: mip_max_nodes alone)",
    "self_clear": "capability map: keep only samples the robot's capsules clear of self-collision",
    "lp_bound_nnz": "view-cover nonzeros up to which its LP relaxation bounds the views",
    "point_base_nnz": "nonzeros up to which the joint MIP gets its point-base rows",
    "alike": "a pair failing on IK or self-collision also sets aside the pairs of its map cell",
    "row_points": "coverable points up to which every point is a row; beyond, row generation",
    "row_cell": "patch side whose hardest point is a representative row (m)",
    "row_rounds": "solves again with the points left unseen as rows, before covering greedily",
    "polish_drops": "bases the polish tries leaving out, one at a time, least loaded first",
    "polish_rounds": "most solves of each polish attempt's lazy verification",
    "exact_pairs": "base-view pairs up to which the whole joint MIP is solved",
    "restricted_pairs": "pairs a restricted joint MIP may hold before its neighbourhood is halved",
    "polish": "with ilp: re-choose the views of the verified bases exactly (and try one base fewer)",
    "repair_checks": "pair checks per failed view a lazy round may spend replacing it before solving again",
    "repair_gap": "a repaired answer is taken within this share over the round's solve (else solve again; time objective)",
    "enabled": "build the executable mission (ordered views, collision-free timed arm motions)",
    "resolution_m": "largest move of any robot point between two collision checks of a motion (m)",
    "capture_s": "dwell at each view: settle the arm and capture (s)",
    "settle_s": "per stop: settle and localise after parking (s)",
    "base_tolerance_xy_m": "parking tolerance in x and y each pair is verified to (m; 0: off)",
    "base_tolerance_yaw_deg": "parking tolerance in yaw each pair is verified to (deg; 0: off)",
    "max_branches": "IK branches considered per view (the verified one first)",
    "branch_seeds": "random IK seeds tried for more branches (a work limit)",
    "planner_iterations": "iterations of one OMPL RRTConnect attempt (a work limit)",
    "planner_attempts": "planner attempts before an arm motion fails",
    "rescue_iterations": "one more planner attempt from the drive pose before a view fails (0: none)",
    "planner_range_rad": "longest tree extension of the motion planner (rad)",
    "order_exact_max": "views up to which a stop is ordered exactly",
    "max_resolves": "most re-solves after pairs fail in the mission (no motion, off the tolerance)",
    "time_step_s": "sample spacing of the recorded trajectories (s)",
    "neighborhood": "large models: restrict the MIP to base poses this near a minimum base cover (m)",
    # [ik]: the IK of each verification
    "ik.max_iterations": "damped least-squares iterations per IK seed",
    "ik.damping": "damping lambda^2 of the least-squares step",
    "ik.step": "fraction of the least-squares step taken per iteration, in (0, 1]",
    "ik.restarts": "random IK seeds tried after the given and home seeds fail",
    "ik.position_tolerance": "largest camera position error of an IK answer (m)",
    "ik.angle_tolerance_deg": "largest optical-axis error of an IK answer (deg)",
    "ik.null_space_gain": "pull towards the previous configuration in the task's null space",
    # [verification]
    "verification.collision_margin": "inflate the robot's collision shapes by this much (m)",
    "verification.screening_restarts": "IK restarts of a quick first look at a new candidate",
    "verification.collision_faces": "above this many faces, collide with a coarser copy (the robot inflated by its deviation); empty: never",
    # [placement]: the sequential path's bases
    "placement.objective": "max_margin (largest reach margin) or standoff (behind the viewpoints)",
    "placement.standoff": "preferred distance behind the viewpoints' centroid (m); empty: half the reach",
    "placement.min_margin": "smallest acceptable horizontal reach margin of a base (m)",
    "placement.min_reach": "smallest distance from the shoulder axis to a viewpoint (m)",
    "placement.tolerance": "slack of every numerical re-check of a placement (m)",
    "placement.max_iterations": "re-linearisations per starting point of a placement",
    "placement.max_starts": "starting points tried when the reach-only optimum is blocked",
    "placement.max_depth": "cluster splits after which failing viewpoints are placed one by one",
    "placement.reuse_problems": "solve cached parametrised cvxpy problems (same answers, faster)",
    # [repair]: the sequential path's repair loop
    "repair.max_rounds": "safety cap on the repair loop's rounds",
    "repair.reseed_checks": "robot checks the repair loop may spend sampling again (a work limit)",
    # [refine]: the joint planner's base refinement (joint.refine turns it on)
    "refine.radius": "how far off its grid cell a refined base may move (m)",
    "refine.probe_step": "spacing of the reach probes around a base (m)",
    "refine.margin_max": "largest margin probed (m)",
    "refine.directions": "probed positions per margin ring",
    "refine.backtracks": "halvings of a failing move before the base stays on its cell",
    "refine.min_gain": "smallest gain of tolerance worth a move (m)",
}


#: Top-level keys of a config file that are not planner options: the run's mesh and its scale.
RUN_KEYS = ("mesh", "scale")


def _fields(cls) -> dict:
    return {f.name: f for f in dataclasses.fields(cls)}


def _build(cls, data: dict, where: str, also_valid=()):
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {type(data).__name__}")
    fields = _fields(cls)
    for key in data:
        if key not in fields:
            raise unknown_option(f"option in {where}", key, [*fields, *also_valid])
    return cls(**data)


def options_from_mapping(data: dict, where: str = "config") -> tuple[cfg.PlannerOptions, dict]:
    """Planner options from a plain mapping (TOML or the ``options`` of a plan).

    Returns
    -------
    options : PlannerOptions
    run : dict
        ``mesh`` and ``scale`` when the mapping gives them.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table of options, got {type(data).__name__}")
    data = dict(data)
    run = {k: data.pop(k) for k in RUN_KEYS if k in data}
    if "mesh" in run and not isinstance(run["mesh"], str):
        raise ConfigError(f"mesh in {where} must be a file path (a string), got {run['mesh']!r}")
    if "scale" in run:
        scale = run["scale"]
        if isinstance(scale, bool) or not isinstance(scale, (int, float)):
            raise ConfigError(f"scale in {where} must be a number, got {scale!r}")
    tables = {
        name: _build(kind, data.pop(name, {}), f"[{name}] of {where}")
        for name, kind in _tables().items()
    }
    options = _build(cfg.PlannerOptions, {**data, **tables}, where, also_valid=RUN_KEYS)
    return options, run


def _tables() -> dict:
    """The option tables: fields of PlannerOptions that are option dataclasses themselves."""
    out = {}
    for f in dataclasses.fields(cfg.PlannerOptions):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        if dataclasses.is_dataclass(default):
            out[f.name] = type(default)
    return out


def load_config(path: str | Path) -> tuple[cfg.PlannerOptions, dict]:
    """Read options from a TOML file or from the recorded options of a ``plan.json``.

    The file is refused before it is read when it is not a regular file (a FIFO, a device, a
    folder) or above :data:`optcover.files.MAX_CONFIG_BYTES` (TOML) or
    :data:`optcover.files.MAX_PLAN_BYTES` (a plan).

    Returns
    -------
    options : PlannerOptions
    run : dict
        ``mesh`` and ``scale`` when the file gives them; for a plan also ``from_plan``: what
        :func:`reproduce` checks (``plan``, its path; ``in_memory``, the plan's mesh was not a
        file; ``sha256``, the mesh file's recorded digest or None; ``robot``, the plan's robot
        section).
    """
    import tomllib

    from ..files import MAX_CONFIG_BYTES, MAX_PLAN_BYTES, read_capped

    path = Path(path)
    is_plan = path.suffix.lower() == ".json"
    cap = MAX_PLAN_BYTES if is_plan else MAX_CONFIG_BYTES
    data = read_capped(path, "plan" if is_plan else "config", ConfigError, cap)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not a text file (TOML or plan.json)") from None
    if is_plan:
        try:
            plan = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path} is not JSON: {exc}") from None
        if not isinstance(plan, dict) or "options" not in plan:
            raise ConfigError(f"{path} is not a plan with recorded options")
        options, run = options_from_mapping(plan["options"], where=str(path))
        mesh = plan.get("mesh") or {}
        if not isinstance(mesh, dict):
            raise ConfigError(f"{path}: 'mesh' must be an object, got {type(mesh).__name__}")
        if mesh.get("path"):
            run.setdefault("mesh", mesh["path"])
        if mesh.get("scale") is not None:
            run.setdefault("scale", mesh["scale"])
        run["from_plan"] = {
            "plan": str(path),
            "in_memory": mesh.get("path") is None,
            "sha256": mesh.get("sha256") if isinstance(mesh.get("sha256"), str) else None,
            "robot": plan.get("robot") if isinstance(plan.get("robot"), dict) else {},
        }
        return options, run
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    options, run = options_from_mapping(data, where=str(path))
    if run.get("mesh") == "":
        run.pop("mesh")
    if "mesh" in run and not Path(run["mesh"]).is_absolute():
        run["mesh"] = str((path.parent / run["mesh"]).resolve())
    return options, run


def reproduce(
    options: cfg.PlannerOptions,
    run: dict,
    mesh: str | None,
    *,
    allow_changed_mesh: bool = False,
    robot_given: bool = False,
) -> cfg.PlannerOptions:
    """Check that re-planning a ``plan.json`` (``--config plan.json``) plans what it planned.

    Parameters
    ----------
    options : PlannerOptions
        The options read from the plan (:func:`load_config`).
    run : dict
        Its ``run``; nothing is checked without ``run["from_plan"]`` (a TOML file).
    mesh : str or None
        The mesh to plan: the MESH given on the command line, else the plan's recorded path.
    allow_changed_mesh : bool
        Plan a mesh whose sha256 differs from the recorded one anyway.
    robot_given : bool
        The robot comes from ``--robot``, not from the plan: its files are not checked.

    Returns
    -------
    PlannerOptions
        ``options`` with the robot config and URDF paths the plan recorded replaced by the files
        its portable references (``robot.files``) name on this machine.

    Raises
    ------
    ConfigError
        The plan's mesh was in memory and no MESH is given; the mesh's sha256 differs from the
        recorded one (without ``allow_changed_mesh``); a robot file is missing here or changed.
    """
    recorded = run.get("from_plan")
    if recorded is None:
        return options
    where = recorded["plan"]
    if mesh is None and recorded["in_memory"]:
        raise ConfigError(
            f"{where} was planned from a mesh in memory (mesh.path is null): give the mesh file "
            "as MESH to plan it again"
        )
    if mesh is not None and recorded["sha256"] is not None:
        from ..errors import MeshError
        from ..files import file_sha256, regular_file

        path = regular_file(mesh, "mesh file", MeshError)
        sha = file_sha256(path)
        if sha != recorded["sha256"].lower() and not allow_changed_mesh:
            raise ConfigError(
                f"the mesh {path} is not the one {where} was planned from (sha256 {sha[:12]}..., "
                f"the plan recorded {recorded['sha256'][:12]}...): give --allow-changed-mesh to "
                "plan it anyway"
            )
    if robot_given:
        return options
    from ..robot.refs import resolve_robot_files

    plan_dir = Path(where).expanduser().resolve().parent
    files = resolve_robot_files(recorded["robot"], plan_dir)
    if not files.recorded:
        return options
    if files.problems:
        problem = next(iter(files.problems.values()))
        raise ConfigError(
            f"{where}: {problem}; give --robot TOML to plan with the robot as it is now"
        )
    robot = options.robot
    if robot.spec is not None and files.paths.get("spec") is not None:
        robot = cfg.replace(robot, spec=str(files.paths["spec"]))
    if robot.urdf is not None and files.paths.get("urdf") is not None:
        robot = cfg.replace(robot, urdf=str(files.paths["urdf"]))
    return cfg.replace(options, robot=robot)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return json.dumps(str(v))


def dump_toml(options: cfg.PlannerOptions, mesh: str | None = None, scale: float = 1.0) -> str:
    """A complete, commented TOML file for ``options`` (unset options are commented out)."""
    lines = ["# optcover plan configuration (optcover plan --config FILE; flags override it)", ""]

    def emit(key, value, table=None):
        lines.append(f"# {HELP.get(f'{table}.{key}', HELP.get(key, key))}")
        if value is None:
            lines.append(f"# {key} =")
        else:
            lines.append(f"{key} = {_value(value)}")

    emit("mesh", mesh)
    emit("scale", scale)
    tables = _tables()
    for name in _fields(cfg.PlannerOptions):
        if name not in tables:
            emit(name, getattr(options, name))
    for table in tables:
        obj = getattr(options, table)
        lines += ["", f"[{table}]"]
        for name in _fields(type(obj)):
            emit(name, getattr(obj, name), table)
    return "\n".join(lines) + "\n"
