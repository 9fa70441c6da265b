import json
import subprocess
import sys

import pytest

from optcover.cli import main
from optcover.plan.record import plan_view


def test_plan_on_bundled_tank_writes_plan_and_pictures(tmp_path, capsys):
    # the planner and its outputs on the bundled tank; the mission stage (minutes here) is tested
    # on small structures (test_mission_*.py, test_scene_robot.py). A smaller pool and base grid
    # and a 10 s limit on each solve keep it under a minute (the default options: 2-3 minutes,
    # measured in the README's Quickstart); nothing below depends on how far the solves got, so
    # the lazy verification takes any repair rather than solving on (joint.repair_gap)
    out = tmp_path / "out"
    fast = tmp_path / "fast.toml"
    fast.write_text("[joint]\nrepair_gap = 1000.0\n")
    code = main([
        "plan", "--out", str(out), "--samples", "150", "--no-progress", "--no-mission",
        "--candidates-per-patch", "32", "--base-step", "0.3", "--time-limit", "10",
        "--config", str(fast),
    ])  # fmt: skip
    assert code == 0
    for name in ("plan.json", "plan_3d.png", "plan_top.png", "scene.html"):
        assert (out / name).stat().st_size > 0
    raw = json.loads((out / "plan.json").read_text())
    assert raw["format"] == "optcover.plan/2"
    assert raw["points"]["positions"]["dtype"] == "<f8"  # per-point data packed
    plan = plan_view(raw)
    assert not (out / "dendrogram.png").exists()  # no clustering in the joint pipeline
    mission = plan["mission"]
    assert mission["time_s"] == pytest.approx(
        mission["stops_s"] + mission["views_s"] + mission["drive_s"]
    )
    assert mission["stops_s"] == pytest.approx(20.0 * len(plan["bases"]))
    assert mission["views_s"] == pytest.approx(4.0 * len(plan["viewpoints"]))
    assert plan["objective"]["scope"] == "candidate pool"
    objective = plan["objective"]
    assert objective["lower_bound"] <= objective["value"] + 1e-9
    # value, gap and status describe the plan returned, not a solve before verification changed it
    assert objective["value"] == pytest.approx(
        objective["model_view_cost"] * len(plan["viewpoints"])
        + objective["model_base_cost"] * len(plan["bases"])
    )
    assert objective["gap"] == pytest.approx(
        (objective["value"] - objective["lower_bound"]) / objective["value"]
    )
    assert (objective["status"] == "OPTIMAL") == (objective["gap"] <= 1e-6)
    assert plan["cover"]["objective"] == objective["value"]
    assert plan["cover"]["gap"] == objective["gap"]
    assert all(v["ik"]["ok"] for v in plan["viewpoints"])
    # refined bases: within the trust region of their cell, clear of the structure, said so
    assert plan["refine"]["bases"] == len(plan["bases"])
    for b in plan["bases"]:
        assert b["status"] in ("GRID_CELL", "REFINED")
        assert b["refine"]["moved_m"] <= 0.15 + 1e-9 and b["clearance_m"] >= 0.6
        assert (b["refine"]["moved_m"] > 0) == (b["status"] == "REFINED")
    assert plan["mesh"]["path"].endswith("tank.stl")
    assert plan["coverage"]["covered"] > 0
    # the tank's top is out of the arm's reach: reported, not hidden
    assert len(plan["coverage"]["uncoverable"]) > 0
    assert len(plan["coverage"]["uncoverable_reason"]) == len(plan["coverage"]["uncoverable"])
    assert plan["mesh"]["ground"] == {"dropped": True, "faces": 0, "area_m2": 0.0}
    stdout = capsys.readouterr().out
    assert "uncoverable" in stdout and "viewpoints" in stdout
    assert "lower bound" in stdout and "over the candidate pool" in stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["plan", "missing.stl"], "not found"),
        (["plan", "--d-min", "3", "--d-max", "2"], "d_min"),
        (["plan", "--incidence-deg", "95"], "incidence"),
        (["plan", "--arm-reach", "-1"], "arm_reach"),
        (["plan", "--samples", "0"], "samples"),
        (["plan", "--strategy", "magic"], "valid:"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, args, message):
    code = main(args + ["--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o" / "plan.json").exists()


def test_console_script_runs_as_module():
    r = subprocess.run([sys.executable, "-m", "optcover", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "plan" in r.stdout


def test_config_from_plan_reproduces_the_plan(tmp_path, capsys):
    import trimesh

    box = trimesh.creation.box(extents=[0.8, 0.8, 0.8])
    box.apply_translation([0, 0, 1.0])
    mesh = tmp_path / "box.stl"
    box.export(mesh)
    flags = [
        "--samples",
        "40",
        "--roadmap-samples",
        "300",
        "--seed",
        "4",
        "--no-progress",
        "--no-pictures",
    ]
    assert main(["plan", str(mesh), "--out", str(tmp_path / "a"), *flags]) == 0
    first = tmp_path / "a" / "plan.json"
    assert (
        main(["plan", "--config", str(first), "--out", str(tmp_path / "b"), "--no-pictures"]) == 0
    )
    a, b = (json.loads(p.read_text()) for p in (first, tmp_path / "b" / "plan.json"))
    for d in (a, b):
        d.pop("timings_s")
        d["cover"].pop("time_s")
        d["refine"].pop("time_s")
    assert a == b and a["seed"] == 4 and a["options"]["samples"] == 40


def test_print_defaults_is_a_complete_config(tmp_path, capsys):
    from optcover.config.file import load_config
    from optcover.config.options import PlannerOptions

    assert main(["config", "--print-defaults"]) == 0
    path = tmp_path / "defaults.toml"
    path.write_text(capsys.readouterr().out)
    options, run = load_config(path)
    assert options == PlannerOptions() and run == {"scale": 1.0}


@pytest.mark.parametrize(
    "error, code, line",
    [
        # not the user's input: a solver gave no usable answer
        ("SolverError", 3, "optcover: solver failure: HiGHS returned no solution"),
        # a bug of ours: one line, and say so
        (
            "InternalError",
            4,
            "optcover: internal error: strategy 'ilp' returned a non-cover: 3 points uncovered "
            "(please report)",
        ),
    ],
)
def test_failures_that_are_not_bad_input_have_their_own_exit_code(
    error, code, line, tmp_path, capsys, monkeypatch
):
    from optcover import errors, planner

    message = {
        "SolverError": "HiGHS returned no solution",
        "InternalError": "strategy 'ilp' returned a non-cover:\n 3 points uncovered",
    }[error]

    def broken(*args, **kwargs):
        raise getattr(errors, error)(message)

    import trimesh

    monkeypatch.setattr(planner, "solve_problem", broken)
    block = trimesh.creation.box(extents=(0.6, 0.6, 0.5))
    block.apply_translation([0.0, 0.0, 0.9])  # small: the problem is built before the solve
    block.export(tmp_path / "block.stl")
    args = [str(tmp_path / "block.stl"), "--out", str(tmp_path / "o"), "--samples", "20"]
    assert main(["plan", *args, "--no-progress"]) == code
    assert capsys.readouterr().err.strip() == line
    assert not (tmp_path / "o").exists()


def test_a_sound_one_base_plan_writes_no_warning_and_nothing_third_party(tmp_path):
    """A wall one viewpoint covers: one base, no route to draw (nothing wrong, so no warning), and
    neither HiGHS's banner nor any library's message on the terminal: stdout is our summary alone."""
    import numpy as np
    import trimesh

    wall = tmp_path / "wall.stl"
    v = np.array([[0, -0.2, 0.7], [0, 0.2, 0.7], [0, 0.2, 1.1], [0, -0.2, 1.1]], float)
    trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]]).export(wall)
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "optcover", "plan", str(wall), "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert lines[0].startswith("plan: 1 viewpoints, 1 bases; covered 2/2 points")
    assert all(
        line.startswith(("plan: ", "  mission ", "  verified: ", "wrote ")) for line in lines
    ), lines
    assert (out / "scene.html").is_file()
    assert 'id="optcover-player"' in (out / "scene.html").read_text()  # the mission played


@pytest.mark.parametrize("verbose", [False, True])
def test_other_libraries_messages_stay_off_the_terminal(verbose):
    """A library's Python warning or log record is no message of ours: hidden, or with -v one line
    marked with where it came from (a library's information, not its warnings: only with -vv)."""
    code = (
        "import logging, sys, warnings\n"
        "from optcover import cli\n"
        "def noisy(args):\n"
        "    warnings.warn('divide by zero\\nencountered', RuntimeWarning)\n"
        "    logging.getLogger('trimesh').warning('face_normals did not match triangles')\n"
        "    logging.getLogger('toppra').info('Successfully parametrize path')\n"
        "    logging.getLogger('optcover.planner').warning('a warning of ours')\n"
        "    return 0\n"
        "cli.cmd_check = noisy\n"
        f"sys.exit(cli.main(['check', 'plan.json'] + {['-v'] if verbose else []}))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout == ""
    lines = done.stderr.splitlines()
    ours = "optcover: WARNING: a warning of ours"
    if not verbose:
        assert lines == [ours]
    else:
        assert lines[1:] == [
            "optcover: WARNING: [trimesh] face_normals did not match triangles",
            ours,
        ]
        assert lines[0].startswith("optcover: INFO: [py.warnings] RuntimeWarning: divide by zero "
                                   "encountered (")  # fmt: skip


def test_joint_planner_flags_reach_the_options_and_bad_pairs_are_one_line(tmp_path, capsys):
    from optcover.cli import _options, build_parser

    args = build_parser().parse_args(
        ["plan", "--objective", "views", "--candidates-per-patch", "12", "--stop-s", "30",
         "--base-step", "0.3", "--pipeline", "joint"]
    )  # fmt: skip
    options, _, _ = _options(args)
    assert options.objective == "views"
    assert options.pool.candidates_per_patch == 12
    assert options.time_model.stop_s == 30.0
    assert options.joint.base_step == 0.3
    assert options.sensor.d_min == 0.6  # untouched tables keep their values
    # a greedy strategy solves the views order only: --objective time with it is refused
    code = main(["plan", "--strategy", "greedy", "--objective", "time", "--no-progress",
                 "--out", str(tmp_path / "o")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "needs --strategy ilp" in err, err
    assert not (tmp_path / "o").exists()
    code = main(["plan", "--objective", "speed", "--no-progress", "--out", str(tmp_path / "p")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "objective" in err and len(err.splitlines()) == 1, err
