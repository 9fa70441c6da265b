"""IK success rate and time per call for any robot (``--robot TOML``); the reach sphere if it has one.

What it shows: how reliably :func:`optcover.robot.solve_ik` (default ``IKOptions``) finds a
collision-free configuration for camera poses the arm can take, how long it needs, and, for a
robot whose TOML names a ``shoulder_frame`` (the reach-sphere model), how far from the shoulder
it reaches camera targets looking away from the robot.

Part 1 (every robot). Targets are the camera poses of ``--n`` random collision-free
configurations (forward kinematics; no self-collision, nothing below the floor), so every target
is reachable and the rates measure the solver, including robots whose first joint does not turn
all the way round (TIAGo: 0 to 2.75 rad) or that stand on a prismatic torso. ``solve_ik`` from the
base at the origin, first without and then with ``accept = not in_collision``. Columns per bin of
distance from the arm's origin (the shoulder frame, else the first joint of the camera's chain
at home):

* ``ik_ok``: the answer reaches the target (1 mm, 1 degree, within limits; checked by FK);
* ``free_ok``: with ``accept``, the answer is also free of self-collision and of the floor;
* time per call (mean, 95th percentile, with ``accept``) and mean restarts.

Part 2 (robots with a ``shoulder_frame``). For each distance ``r`` on a grid, ``--n-sphere``
targets on the sphere of radius ``r`` about the shoulder, at azimuths where the arm points (drawn
from the azimuths of the part-1 camera positions about the shoulder, so a pan joint limited to a
half turn is not asked to look behind itself), at least ``--min-height`` above the floor, each
looking within ``--cone`` degrees of the shoulder->target direction. ``arm_reach`` is the largest
``r`` at which ``ik_ok >= 95 %`` (linear interpolation at the last crossing, rounded down to
1 cm): the number stored in the robot's TOML; "none" when no distance reaches 95 %.

Prints tables, writes ``experiments/out/bench_ik_<robot>.csv`` (part 1) and
``experiments/out/bench_ik_sphere_<robot>.csv`` (part 2).
Run: ``python experiments/bench_ik.py [--robot data/robots/tiago.toml] [--n 400]``.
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
    camera_pose,
    in_collision,
    kinematic_reach,
    load_robot_spec,
    solve_ik,
)

OUT = Path(__file__).parent / "out"
ORIGIN = ([0.0, 0.0], 0.0)  # base pose of every target


def arm_origin(model) -> np.ndarray:
    """The shoulder, else the origin of the first joint of the camera's chain at home (base frame)."""
    import pinocchio as pin

    if model.shoulder_position is not None:
        return np.array(model.shoulder_position)
    m = model.model
    j = int(m.frames[model.camera_frame_id].parentJoint)
    while int(m.parents[j]) != 0:
        j = int(m.parents[j])
    pin.forwardKinematics(m, model.data, model.home)
    return np.array(model.data.oMi[j].translation)


def fk_targets(model, n, rng):
    """(positions (n, 3), directions (n, 3)) of n random collision-free configurations."""
    positions, directions, drawn = [], [], 0
    while len(positions) < n:
        q = model.random_configuration(rng)
        drawn += 1
        if in_collision(model, q, *ORIGIN).collides:
            continue
        p, d = camera_pose(model, q, *ORIGIN)
        positions.append(p)
        directions.append(d)
    return np.array(positions), np.array(directions), n / drawn


def solve_all(model, positions, directions, rng, options):
    """Per target: ik_ok, free_ok, seconds (with accept), restarts (with accept)."""

    def free(q):
        return not in_collision(model, q, *ORIGIN).collides

    rows = []
    for p, d in zip(positions, directions, strict=True):
        plain = solve_ik(model, *ORIGIN, p, d, rng, options)
        t0 = time.perf_counter()
        res = solve_ik(model, *ORIGIN, p, d, rng, options, accept=free)
        rows.append((plain.ok, res.ok, time.perf_counter() - t0, res.restarts_used))
    return np.array(rows, dtype=float).reshape(-1, 4)


def table(rows, distances, edges):
    """Per-distance-bin statistics (bins without targets are left out)."""
    out = []
    which = np.digitize(distances, edges[1:-1])
    for k in range(len(edges) - 1):
        sel = rows[which == k]
        if len(sel) == 0:
            continue
        out.append(
            {
                "r_lo_m": float(edges[k]),
                "r_hi_m": float(edges[k + 1]),
                "n": len(sel),
                "ik_ok": float(sel[:, 0].mean()),
                "free_ok": float(sel[:, 1].mean()),
                "ms_mean": 1e3 * float(sel[:, 2].mean()),
                "ms_p95": 1e3 * float(np.percentile(sel[:, 2], 95)),
                "restarts_mean": float(sel[:, 3].mean()),
            }
        )
    return out


def print_rows(rows):
    keys = list(rows[0])
    print(" ".join(f"{k:>10}" for k in keys))
    for row in rows:
        cells = [f"{row[k]:10d}" if isinstance(row[k], int) else f"{row[k]:10.3f}" for k in keys]
        print(" ".join(cells))


def write_csv(rows, path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {path}")


def sphere_targets(centre, r, n, rng, cone_deg, min_height, azimuths):
    """n (position, direction) pairs at distance r from ``centre``, looking outwards, at
    azimuths drawn from ``azimuths`` (radians, jittered by 2 degrees)."""
    positions, directions = [], []
    cmin = math.cos(math.radians(cone_deg))
    while len(positions) < n:
        az = rng.choice(azimuths) + rng.normal(scale=math.radians(2.0))
        z = rng.uniform(-1.0, 1.0)  # uniform on the sphere given the azimuth
        s = math.sqrt(1 - z * z)
        u = np.array([s * math.cos(az), s * math.sin(az), z])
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


def derive_reach(radii, rates, threshold=0.95):
    """Largest r with rate >= threshold, interpolated at the last crossing, rounded down to 1 cm;
    None when no rate reaches the threshold."""
    radii, rates = np.asarray(radii), np.asarray(rates)
    good = np.flatnonzero(rates >= threshold)
    if good.size == 0:
        return None
    k = int(good[-1])
    r = radii[k]
    if k + 1 < len(radii):
        r0, r1, s0, s1 = radii[k], radii[k + 1], rates[k], rates[k + 1]
        r = r0 + (s0 - threshold) / (s0 - s1) * (r1 - r0)
    return math.floor(r * 100 + 1e-9) / 100


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default=None, help="robot TOML (default: the bundled robot)")
    ap.add_argument("--n", type=int, default=400, help="targets by FK of random configurations")
    ap.add_argument("--n-sphere", type=int, default=200, help="sphere targets per distance")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bin", type=float, default=0.1, help="distance bin of part 1, metres")
    ap.add_argument("--cone", type=float, default=60.0, help="half-angle of the view cone, degrees")
    ap.add_argument("--min-height", type=float, default=0.1, help="lowest target height, metres")
    ap.add_argument("--rmin", type=float, default=0.3)
    ap.add_argument("--step", type=float, default=0.025)
    ap.add_argument("--no-sphere", action="store_true", help="skip part 2")
    args = ap.parse_args()

    spec = load_robot_spec(args.robot)
    model = RobotModel.from_spec(spec)
    name = spec.source.stem if spec.source else spec.urdf.stem
    options = IKOptions()
    rng = np.random.default_rng(args.seed)
    origin = arm_origin(model)
    print(
        f"robot {name} ({spec.urdf.name}): {model.nv} arm joints, "
        f"{len(spec.locked_joints)} locked; arm origin at {np.round(origin, 4)} m"
    )
    print(f"IKOptions: {options}")

    positions, directions, free_share = fk_targets(model, args.n, rng)
    print(
        f"\npart 1: {args.n} camera poses of random configurations "
        f"({100 * free_share:.1f} % of random configurations are collision-free)"
    )
    rows = solve_all(model, positions, directions, rng, options)
    distances = np.linalg.norm(positions - origin, axis=1)
    top = math.ceil(distances.max() / args.bin) * args.bin
    edges = np.round(np.arange(0.0, top + 1e-9, args.bin), 6)
    fk_rows = table(rows, distances, edges)
    print_rows(fk_rows)
    print(
        f"all: ik_ok {rows[:, 0].mean():.3f}, free_ok {rows[:, 1].mean():.3f}, "
        f"{1e3 * rows[:, 2].mean():.2f} ms per call (p95 {1e3 * np.percentile(rows[:, 2], 95):.2f})"
    )
    write_csv(fk_rows, OUT / f"bench_ik_{name}.csv")

    if model.shoulder_position is None or args.no_sphere:
        print("\npart 2 skipped: no shoulder_frame, so no reach sphere (the capability map is the reach model)")  # fmt: skip
        return
    bound = kinematic_reach(model)
    rel = positions - origin
    azimuths = np.arctan2(rel[:, 1], rel[:, 0])
    radii = np.round(np.arange(args.rmin, bound + 1e-9, args.step), 4)
    print(
        f"\npart 2: {args.n_sphere} targets per distance about the shoulder, at the azimuths of "
        f"part 1, looking within {args.cone:g} deg of shoulder->target, >= {args.min_height} m up"
    )
    sphere_rows = []
    for r in radii:
        p, d = sphere_targets(origin, r, args.n_sphere, rng, args.cone, args.min_height, azimuths)
        res = solve_all(model, p, d, rng, options)
        sphere_rows.append(
            {
                "r_m": float(r),
                "n": len(res),
                "ik_ok": float(res[:, 0].mean()),
                "free_ok": float(res[:, 1].mean()),
                "ms_mean": 1e3 * float(res[:, 2].mean()),
            }
        )
        if res[:, 0].mean() == 0.0 and r > 0.5 * bound:
            break  # nothing reached any more
    print_rows(sphere_rows)
    write_csv(sphere_rows, OUT / f"bench_ik_sphere_{name}.csv")
    reach = derive_reach([r["r_m"] for r in sphere_rows], [r["ik_ok"] for r in sphere_rows])
    reach_free = derive_reach([r["r_m"] for r in sphere_rows], [r["free_ok"] for r in sphere_rows])
    print(f"kinematic bound (sum of link lengths and prismatic travel): {bound:.4f} m")
    print(f"largest shoulder-camera distance in part 1: {distances.max():.4f} m")
    print(f"recommended arm_reach (ik_ok >= 95 %): {'none' if reach is None else f'{reach:.2f} m'}")
    print(f"(collision-free, >= 95 %: {'none' if reach_free is None else f'{reach_free:.2f} m'})")


if __name__ == "__main__":
    main()
