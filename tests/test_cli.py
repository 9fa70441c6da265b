import json
import subprocess
import sys

import pytest

from optcover.cli import main
from optcover.plan import plan_view


def test_plan_on_bundled_tank_writes_plan_and_pictures(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["plan", "--out", str(out), "--samples", "150", "--no-progress"])
    assert code == 0
    for name in ("plan.json", "plan_3d.png", "plan_top.png", "dendrogram.png"):
        assert (out / name).stat().st_size > 0
    raw = json.loads((out / "plan.json").read_text())
    assert raw["format"] == "optcover.plan/2"
    assert raw["points"]["positions"]["dtype"] == "<f8"  # per-point data packed
    plan = plan_view(raw)
    assert plan["mesh"]["path"].endswith("tank.stl")
    assert plan["coverage"]["covered"] > 0
    # the tank's top is out of the arm's reach: reported, not hidden
    assert len(plan["coverage"]["uncoverable"]) > 0
    assert len(plan["coverage"]["uncoverable_reason"]) == len(plan["coverage"]["uncoverable"])
    assert plan["mesh"]["ground"] == {"dropped": True, "faces": 0, "area_m2": 0.0}
    stdout = capsys.readouterr().out
    assert "uncoverable" in stdout and "viewpoints" in stdout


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
    assert a == b and a["seed"] == 4 and a["options"]["samples"] == 40


def test_print_defaults_is_a_complete_config(tmp_path, capsys):
    from optcover.config import PlannerOptions
    from optcover.configfile import load_config

    assert main(["config", "--print-defaults"]) == 0
    path = tmp_path / "defaults.toml"
    path.write_text(capsys.readouterr().out)
    options, run = load_config(path)
    assert options == PlannerOptions() and run == {"scale": 1.0}


def test_solver_failure_is_not_reported_as_bad_input(tmp_path, capsys, monkeypatch):
    from optcover import planner
    from optcover.errors import SolverError

    def broken(*args, **kwargs):
        raise SolverError("HiGHS returned no solution")

    monkeypatch.setattr(planner, "solve_problem", broken)
    code = main(["plan", "--out", str(tmp_path / "o"), "--samples", "20", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 3 and err == "optcover: solver failure: HiGHS returned no solution"
