"""IK success rate and time per call against distance from the shoulder; derives ``arm_reach``.

What it shows: how far from the shoulder the bundled robot (or ``--robot``) can put its camera
when the camera looks *away from the robot*, as an inspection camera looking at a structure
beyond or above the robot does, and what :func:`optcover.robot.solve_ik` costs.

Method. For each distance ``r`` on a grid, ``--n`` targets uniform on the sphere of radius ``r``
about the shoulder (targets lower than ``--min-height`` above the floor are redrawn), each with a
viewing direction uniform in the cone of half-angle ``--cone`` degrees about the
shoulder->target direction. ``solve_ik`` (default ``IKOptions``) from the base at the origin.
Columns:

* ``ik_ok``: the IK answer reaches the target (1 mm, 1 degree, within limits; checked by FK);
* ``free``: ... and that answer is free of self-collision and of the floor;
* ``free_retry``: ``solve_ik`` with ``accept = not in_collision`` (it keeps trying seeds until an
  answer is collision-free);
* ``free_above``: ``free_retry`` among the targets above the base body (``body_height`` + 5 cm):
  below it, most failures are the arm passing through the base body, which no reach fixes;
* time per call (mean, 95th percentile) and mean restarts for ``ik_ok``.

``arm_reach`` is the largest ``r`` at which ``ik_ok >= 95 %`` (linear interpolation between the
grid points around the crossing, rounded down to 1 cm): the number stored in the robot's TOML.
The kinematic bound (sum of link lengths) and the largest shoulder-camera distance over random
configurations are printed beside it.

Prints a table, writes ``experiments/out/bench_ik.csv``.
Run: ``python experiments/bench_ik.py [--robot path.toml] [--n 400]``.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

from optcover.robot import (
    IKOptions,
    RobotModel,
    in_collision,
    kinematic_reach,
    load_robot_spec,
    solve_ik,
)


def sample_targets(model, r, n, rng, cone_deg, min_height):
    """n (position, direction) pairs at distance r from the shoulder, looking outwards."""
    centre = model.shoulder_position
    positions, directions = [], []
    cmin = math.cos(math.radians(cone_deg))
    while len(positions) < n:
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        p = centre + r * u
        if p[2] < min_height:
            continue
        helper = np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0])
        a = np.cross(u, helper)
        a /= np.linalg.norm(a)
        b = np.cross(u, a)
        c = rng.uniform(cmin, 1.0)  # uniform on the spherical cap
        phi = rng.uniform(0, 2 * math.pi)
        d = c * u + math.sqrt(1 - c * c) * (math.cos(phi) * a + math.sin(phi) * b)
        positions.append(p)
        directions.append(d)
    return np.array(positions), np.array(directions)


def max_sampled_distance(model, rng, n=20000):
    """Largest shoulder-camera distance over n random configurations."""
    import pinocchio as pin

    best = 0.0
    for _ in range(n):
        q = rng.uniform(model.lower, model.upper)
        pin.framesForwardKinematics(model.model, model.data, q)
        p = model.data.oMf[model.camera_frame_id].translation
        best = max(best, float(np.linalg.norm(p - model.shoulder_position)))
    return best


def derive_reach(radii, rates, threshold=0.95):
    """Largest r with rate >= threshold, interpolated at the last crossing, rounded down to 1 cm."""
    radii, rates = np.asarray(radii), np.asarray(rates)
    good = np.flatnonzero(rates >= threshold)
    if good.size == 0:
        return float("nan")
    k = int(good[-1])
    r = radii[k]
    if k + 1 < len(radii):
        r0, r1, s0, s1 = radii[k], radii[k + 1], rates[k], rates[k + 1]
        r = r0 + (s0 - threshold) / (s0 - s1) * (r1 - r0)
    return math.floor(r * 100 + 1e-9) / 100


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default=None, help="robot TOML (default: the bundled robot)")
    ap.add_argument("--n", type=int, default=400, help="targets per distance")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cone", type=float, default=60.0, help="half-angle of the view cone, degrees")
    ap.add_argument("--min-height", type=float, default=0.1, help="lowest target height, metres")
    ap.add_argument("--rmin", type=float, default=0.3)
    ap.add_argument("--rmax", type=float, default=1.0)
    ap.add_argument("--step", type=float, default=0.025)
    ap.add_argument("--out", default=str(Path(__file__).parent / "out" / "bench_ik.csv"))
    args = ap.parse_args()

    spec = load_robot_spec(args.robot)
    model = RobotModel.from_spec(spec)
    options = IKOptions()
    rng = np.random.default_rng(args.seed)
    radii = np.round(np.arange(args.rmin, args.rmax + 1e-9, args.step), 4)

    def collision_free(q):
        return not in_collision(model, q, [0.0, 0.0], 0.0).collides

    print(f"robot {spec.urdf.name}: shoulder at {np.round(model.shoulder_position, 4)} m")
    print(f"IKOptions: {options}")
    print(
        f"{args.n} targets per distance, direction within {args.cone:g} deg of shoulder->target, "
        f"targets >= {args.min_height} m above the floor"
    )
    header = (
        f"{'r_m':>6} {'ik_ok':>6} {'free':>6} {'free_retry':>10} {'free_above':>10} "
        f"{'ms_mean':>8} {'ms_p95':>7} {'restarts':>8}"
    )
    print(header)
    rows = []
    for r in radii:
        positions, directions = sample_targets(model, r, args.n, rng, args.cone, args.min_height)
        times, ok, free, free_retry, restarts = [], 0, 0, 0, []
        above = positions[:, 2] >= spec.body_height + 0.05
        good_above = 0
        for p, d, up in zip(positions, directions, above, strict=True):
            t0 = time.perf_counter()
            res = solve_ik(model, [0.0, 0.0], 0.0, p, d, rng, options)
            times.append(time.perf_counter() - t0)
            restarts.append(res.restarts_used)
            if res.ok:
                ok += 1
                if collision_free(res.q):
                    free += 1
                    good = True
                else:
                    again = solve_ik(
                        model, [0.0, 0.0], 0.0, p, d, rng, options, accept=collision_free
                    )
                    good = again.ok
                free_retry += good
                good_above += good and up
        n = len(positions)
        row = {
            "r_m": float(r),
            "ik_ok": ok / n,
            "free": free / n,
            "free_retry": free_retry / n,
            "free_above": good_above / max(1, int(above.sum())),
            "n_above": int(above.sum()),
            "ms_mean": 1e3 * float(np.mean(times)),
            "ms_p95": 1e3 * float(np.percentile(times, 95)),
            "restarts_mean": float(np.mean(restarts)),
            "n": n,
        }
        rows.append(row)
        print(
            f"{r:6.3f} {row['ik_ok']:6.3f} {row['free']:6.3f} {row['free_retry']:10.3f} "
            f"{row['free_above']:10.3f} "
            f"{row['ms_mean']:8.2f} {row['ms_p95']:7.2f} {row['restarts_mean']:8.2f}"
        )

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    rates = [row["ik_ok"] for row in rows]
    reach = derive_reach(radii, rates)
    reach_free = derive_reach(radii, [row["free_above"] for row in rows])
    print(f"kinematic bound (sum of link lengths): {kinematic_reach(model):.4f} m")
    print(
        f"largest shoulder-camera distance over 20000 random q: {max_sampled_distance(model, rng):.4f} m"
    )
    print(f"recommended arm_reach (ik_ok >= 95 %): {reach:.2f} m")
    print(f"(collision-free, targets above the body, >= 95 %: {reach_free:.2f} m)")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
