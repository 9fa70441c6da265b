"""Measure `optcover robot check` and bringing tiago_dual's right arm from a minimal TOML.

1. The bundled robot's check time (first run may build its two maps; then cached).
2. tiago_dual right arm: `optcover plan --robot tiago_dual_minimal.toml` (locked_joints = "auto")
   and the hand-tuned `tiago_dual_tuned.toml` on the bundled tank, each re-checked with
   `optcover check`; coverage and mission (the model's estimate and the mission measured from its trajectories) compared. Writes experiments/out/robot_check.csv.

Run: PYTHONPATH=$PWD python experiments/robot_check.py   (needs example-robot-data; ~20 min)
"""

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"


def run(args):
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "optcover", *args], capture_output=True, text=True)
    return p.returncode, time.perf_counter() - t0, p.stdout


def main():
    OUT.mkdir(exist_ok=True)
    rows = []
    bundled = str(HERE.parent / "data" / "robots" / "mm_ur5e.toml")
    for attempt in ("first", "cached"):
        rc, s, _ = run(["robot", "check", bundled])
        print(f"robot check mm_ur5e ({attempt}): exit {rc}, {s:.1f} s")
        rows.append({"what": f"check mm_ur5e {attempt}", "exit": rc, "seconds": round(s, 1)})
    for name in ("tiago_dual_minimal", "tiago_dual_tuned"):
        out = OUT / f"plan_{name}"
        rc, s, _ = run(["plan", "--robot", str(HERE / "robots" / f"{name}.toml"), "--out", str(out),
                        "--no-pictures", "--no-progress"])  # fmt: skip
        crc, _, _ = run(["check", str(out / "plan.json")])
        plan = json.loads((out / "plan.json").read_text())
        cov, mission = (
            plan["coverage"],
            plan["mission"] if "mission" in plan else plan["extra"]["mission"],
        )
        row = {
            "what": f"plan {name}", "exit": rc, "seconds": round(s, 1), "check_exit": crc,
            "views": len(plan["viewpoints"]), "bases": len(plan["bases"]),
            "covered": cov["covered"], "area_fraction": round(cov["area_fraction"], 4),
            "mission_model_s": round(mission["time_s"], 1),
            "mission_measured_s": (
                round(mission["measured"]["total_s"], 1) if "measured" in mission else None
            ),
            "verified": plan["verification"].get("verified"),
        }  # fmt: skip
        print(row)
        rows.append(row)
    keys = sorted({k for r in rows for k in r})
    with open(OUT / "robot_check.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
