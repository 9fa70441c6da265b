"""The checker's re-check of a plan's executable mission (``plan["mission"]["stops"]``).

Five checks, each independent of the planner's code (the robot is rebuilt from the URDF with
Pinocchio; collisions with coal through :class:`optcover.check.collision.RobotCollisionChecker`):

``mission_continuity``
    Stop ``k`` is base ``k`` at its pose and serves exactly that base's viewpoints; each view's
    executed ``q`` equals the viewpoint's ``ik.q`` and puts the camera frame at the viewpoint by
    forward kinematics (1 mm, 1 degree); the motions run drive pose -> views in order -> drive
    pose, each path starting and ending at the configurations it names; each trajectory starts
    at 0 s, increases strictly, starts and ends at its path's ends and stays on the path (every
    sample within :data:`ON_PATH_TOL` of the path's polyline, in joint space).
``mission_limits``
    At every trajectory sample: joint positions within the URDF limits, velocities within the
    URDF's velocity limits, accelerations within the robot's ``max_acceleration``; and the mean
    velocity between consecutive samples within the velocity limits.
``mission_collision``
    Every segment of every path sampled so that no point of the robot's collision geometry moves
    more than the mission's ``resolution_m`` between samples (the checker's own bound from the
    URDF: per joint, the farthest any geometry it moves lies from its axis, through the chain's
    offsets), each sample checked at the base's pose.
``mission_tolerance``
    The tolerance the mission claims is the one each base records, and each view's executed
    ``q`` is collision-free from the centre and the 8 corners of the tolerance.
``mission_times``
    Each trajectory's ``duration_s`` is its last time; each stop's ``arm_s`` the sum of its
    motions, ``capture_s`` the options' ``capture_s`` per view, ``settle_s`` the options' value,
    ``drive_s`` its ``leg_m`` at the robot's ``drive_speed``, ``total_s`` the sum; the
    ``measured`` totals the sums over stops and ``difference_s`` the measured total less the
    estimate's ``time_s``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..plan.packed import unpack
from .collision import RobotCollisionChecker, robot_keys
from .kinematics import FK_ANGLE_TOL_DEG, FK_POSITION_TOL
from .parse import resolve_path
from .report import CheckResult, Tally, skip_result

NAMES = (
    "mission_continuity",
    "mission_limits",
    "mission_collision",
    "mission_tolerance",
    "mission_times",
)
Q_TOL = 1e-9  # rad or m: configurations that must be equal
ON_PATH_TOL = 1e-6  # rad or m: trajectory samples off the path's polyline
LIMIT_REL = 1e-6  # relative slack on velocity and acceleration limits
MEAN_VELOCITY_REL = 1e-3  # relative slack on the mean velocity between samples
TIME_TOL = 1e-6  # s


def _arr(x, shape_tail=None):
    a = np.asarray(unpack(x, "f"), dtype=float)
    if shape_tail is not None:
        a = a.reshape(-1, *shape_tail)
    return a


class _Robot:
    """The robot rebuilt from the URDF: FK, limits, sweep bound, collision checker."""

    def __init__(self, plan: dict, tri, plan_dir, t: Tally):
        import pinocchio as pin

        robot = plan["robot"]
        self.names = list(plan["mission"]["joint_names"])
        urdf = resolve_path(robot["urdf"], plan_dir)
        keys = robot_keys(robot, t, plan_dir)
        if keys is None:
            raise ValueError("robot keys malformed")
        self.checker = RobotCollisionChecker(urdf, *keys, triangles=tri)
        model = self.model = self.checker.model
        self.data = model.createData()
        for n in self.names:
            if not model.existJointName(n):
                raise ValueError(f"mission joint {n!r} is not a joint of {urdf.name}")
        self.joints = [model.joints[model.getJointId(n)] for n in self.names]
        self.ids = [int(model.getJointId(n)) for n in self.names]
        self.lower = np.array(
            [model.lowerPositionLimit[j.idx_q] if j.nq == 1 else -np.inf for j in self.joints]
        )
        self.upper = np.array(
            [model.upperPositionLimit[j.idx_q] if j.nq == 1 else np.inf for j in self.joints]
        )
        self.vmax = np.array([model.velocityLimit[j.idx_v] for j in self.joints])
        acc = robot.get("max_acceleration")
        self.amax = None if acc is None else np.asarray(acc, dtype=float).reshape(-1)
        self.q_locked = pin.neutral(model)
        for name, value in self.checker.locked.items():
            j = model.joints[model.getJointId(name)]
            if j.nq == 2:
                self.q_locked[j.idx_q : j.idx_q + 2] = (math.cos(value), math.sin(value))
            else:
                self.q_locked[j.idx_q] = value
        self.frame = model.getFrameId(robot["camera_frame"])
        from ..robot.spec import AXES

        self.axis, self.sign = AXES.get(robot.get("optical_axis", "z"), (2, 1.0))
        self.radii = self._sweep_radii()

    def full(self, values) -> np.ndarray:
        """The URDF model's configuration for one value per mission joint."""
        q = np.array(self.q_locked)
        for j, v in zip(self.joints, values):
            if j.nq == 2:
                q[j.idx_q : j.idx_q + 2] = (math.cos(v), math.sin(v))
            else:
                q[j.idx_q] = v
        return q

    def camera(self, values, xy, yaw):
        import pinocchio as pin

        pin.framesForwardKinematics(self.model, self.data, self.full(values))
        M = self.data.oMf[self.frame]
        c, s = math.cos(yaw), math.sin(yaw)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pos = rz @ np.asarray(M.translation) + np.array([xy[0], xy[1], 0.0])
        return pos, self.sign * (rz @ np.asarray(M.rotation)[:, self.axis])

    def _sweep_radii(self) -> np.ndarray:
        """Per mission joint: the farthest (m) any collision geometry it moves can lie from its
        axis (1 for a prismatic joint): offsets along the chain plus the geometry's radius."""
        model, geom = self.model, self.checker.geom
        step = np.array([np.linalg.norm(model.jointPlacements[j].translation)
                         for j in range(model.njoints)])  # fmt: skip
        travel = np.zeros(model.njoints)
        prismatic = np.zeros(model.njoints, dtype=bool)
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if "P" in jm.shortname().replace("JointModel", "")[:1] and jm.nq == 1:
                prismatic[j] = True
                lo, hi = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
                travel[j] = max(abs(lo), abs(hi))
        reach = np.zeros(model.njoints)
        for o in geom.geometryObjects:
            g = o.geometry
            g.computeLocalAABB()
            along = float(
                np.linalg.norm(o.placement.translation + o.placement.rotation @ g.aabb_center)
            )
            along += float(g.aabb_radius)
            j = int(o.parentJoint)
            while j != 0:
                reach[j] = max(reach[j], along)
                along += step[j] + travel[j]
                j = int(model.parents[j])
        return np.array([1.0 if prismatic[i] else reach[i] for i in self.ids])


def _on_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (m, nv) to the polyline ``path`` (k, nv)."""
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        L = float(d @ d)
        s = np.clip(((points - a) @ d) / L, 0, 1) if L > 0 else np.zeros(len(points))
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * d), axis=1))
    return best


def _stops(plan: dict):
    m = plan["mission"]
    nv = len(m["joint_names"])
    out = []
    for s in m["stops"]:
        motions = []
        for mo in s["motions"]:
            tr = mo["trajectory"]
            motions.append({
                "start": mo["start"], "end": mo["end"], "path": _arr(mo["path"], (nv,)),
                "t": _arr(tr["t"]).reshape(-1), "q": _arr(tr["q"], (nv,)),
                "qd": _arr(tr["qd"], (nv,)), "qdd": _arr(tr["qdd"], (nv,)),
                "duration_s": float(tr["duration_s"]),
            })  # fmt: skip
        out.append({**s, "q": _arr(s["q"], (nv,)), "motions": motions})
    return out


def check_mission(plan: dict, tri, plan_dir) -> list[CheckResult]:
    """The five mission checks (see the module docstring), in :data:`NAMES` order."""
    mission = plan.get("mission")
    if not isinstance(mission, dict) or "stops" not in mission:
        return [skip_result(n, "the plan has no executable mission") for n in NAMES]
    tallies = {n: Tally(n) for n in NAMES}
    try:
        stops = _stops(plan)
        drive = np.asarray(mission["drive_pose"], dtype=float)
        bases, vps = plan["bases"], plan["viewpoints"]
        robot = plan["robot"]
    except (KeyError, TypeError, ValueError) as exc:
        tallies["mission_continuity"].fail(f"malformed mission section: {exc}")
        return [tallies[NAMES[0]].result()] + [
            skip_result(n, "malformed mission") for n in NAMES[1:]
        ]
    try:
        rb = _Robot(plan, tri, plan_dir, tallies["mission_continuity"])
    except (ValueError, KeyError, TypeError) as exc:
        tallies["mission_continuity"].fail(f"cannot rebuild the robot: {exc}")
        return [tallies[NAMES[0]].result()] + [skip_result(n, "no robot model") for n in NAMES[1:]]
    _continuity(tallies["mission_continuity"], stops, drive, bases, vps, rb, robot)
    _limits(tallies["mission_limits"], stops, rb)
    _collision(tallies["mission_collision"], stops, bases, rb, float(mission["resolution_m"]))
    _tolerance(tallies["mission_tolerance"], stops, mission, bases, rb)
    _times(tallies["mission_times"], stops, plan)
    return [tallies[n].result() for n in NAMES]


def _config(label, stop, drive):
    if label == "drive":
        return drive
    views = list(stop["views"])
    return stop["q"][views.index(label)] if label in views else None


def _continuity(t, stops, drive, bases, vps, rb, robot):
    t.check(list(robot.get("arm_joints", rb.names)) == rb.names,
            f"mission.joint_names {rb.names} differ from robot.arm_joints")  # fmt: skip
    t.check(len(stops) == len(bases), f"{len(stops)} stops for {len(bases)} bases")
    for k, s in enumerate(stops):
        w = f"stop {k}"
        if not t.check(s["base"] == k and k < len(bases), f"{w}: base {s['base']}, expected {k}"):
            continue
        b = bases[k]
        pose = np.array([*b["position"], b["yaw"]], dtype=float)
        t.check(
            np.allclose(s["pose"], pose, atol=Q_TOL), f"{w}: pose {s['pose']} is not base {k}'s"
        )
        t.check(sorted(s["views"]) == sorted(b["viewpoints"]),
                f"{w}: views {s['views']} are not base {k}'s {b['viewpoints']}")  # fmt: skip
        for v, q in zip(s["views"], s["q"]):
            vp = vps[v]
            ik_q = np.asarray(vp.get("ik", {}).get("q", []), dtype=float)
            full = rb.full(q)
            t.check(ik_q.shape == full.shape and np.allclose(ik_q, full, atol=1e-8),
                    f"{w}: view {v}'s executed q is not its ik.q")  # fmt: skip
            pos, axis = rb.camera(q, pose[:2], pose[2])
            err = float(np.linalg.norm(pos - np.asarray(vp["position"])))
            cosang = float(np.clip(axis @ np.asarray(vp["direction"]), -1, 1))
            ang = math.degrees(math.acos(cosang))
            t.check(err <= FK_POSITION_TOL and ang <= FK_ANGLE_TOL_DEG,
                    f"{w}: view {v}'s q puts the camera {1000 * err:.3g} mm, {ang:.3g} deg off")  # fmt: skip
        labels = ["drive", *s["views"], "drive"] if s["views"] else []
        motions = s["motions"]
        if not t.check(len(motions) == max(len(labels) - 1, 0),
                       f"{w}: {len(motions)} motions for {len(s['views'])} views"):  # fmt: skip
            continue
        for j, mo in enumerate(motions):
            wm = f"{w} motion {j}"
            t.check(mo["start"] == labels[j] and mo["end"] == labels[j + 1],
                    f"{wm}: {mo['start']} -> {mo['end']}, expected {labels[j]} -> {labels[j + 1]}")  # fmt: skip
            a, b_ = _config(labels[j], s, drive), _config(labels[j + 1], s, drive)
            path, q, tt = mo["path"], mo["q"], mo["t"]
            if not t.check(len(path) >= 2 and len(q) >= 1, f"{wm}: empty path or trajectory"):
                continue
            t.check(np.allclose(path[0], a, atol=Q_TOL) and np.allclose(path[-1], b_, atol=Q_TOL),
                    f"{wm}: the path does not run from {labels[j]} to {labels[j + 1]}")  # fmt: skip
            t.check(np.allclose(q[0], path[0], atol=1e-8) and np.allclose(q[-1], path[-1], atol=1e-8),
                    f"{wm}: the trajectory does not start and end at the path's ends")  # fmt: skip
            t.check(len(tt) == len(q) and abs(tt[0]) <= TIME_TOL and np.all(np.diff(tt) > 0),
                    f"{wm}: times do not start at 0 and increase")  # fmt: skip
            off = _on_polyline(q, path)
            i = int(np.argmax(off))
            t.check(
                off[i] <= ON_PATH_TOL, f"{wm}: trajectory sample {i} is {off[i]:.3g} off the path"
            )


def _limits(t, stops, rb):
    for k, s in enumerate(stops):
        for j, mo in enumerate(s["motions"]):
            w = f"stop {k} motion {j}"
            q, qd, qdd, tt = mo["q"], mo["qd"], mo["qdd"], mo["t"]
            out = (q < rb.lower - 1e-9) | (q > rb.upper + 1e-9)
            t.check(not out.any(), lambda w=w, out=out: f"{w}: joint {rb.names[np.argwhere(out)[0][1]]} "
                    "outside its position limits")  # fmt: skip
            over = np.abs(qd) > rb.vmax * (1 + LIMIT_REL) + 1e-9
            t.check(not over.any(), lambda w=w, over=over, qd=qd: (
                f"{w}: {rb.names[np.argwhere(over)[0][1]]} velocity "
                f"{np.abs(qd)[tuple(np.argwhere(over)[0])]:.4g} over its limit "
                f"{rb.vmax[np.argwhere(over)[0][1]]:.4g}"))  # fmt: skip
            if rb.amax is not None and rb.amax.shape == (len(rb.names),):
                over = np.abs(qdd) > rb.amax * (1 + LIMIT_REL) + 1e-9
                t.check(not over.any(), lambda w=w, over=over: (
                    f"{w}: {rb.names[np.argwhere(over)[0][1]]} acceleration over its limit"))  # fmt: skip
            if len(tt) > 1 and np.all(np.diff(tt) > 0):
                mean = np.abs(np.diff(q, axis=0)) / np.diff(tt)[:, None]
                over = mean > rb.vmax * (1 + MEAN_VELOCITY_REL) + 1e-9
                t.check(not over.any(), lambda w=w, over=over: (
                    f"{w}: {rb.names[np.argwhere(over)[0][1]]} moves faster between samples "
                    "than its velocity limit"))  # fmt: skip


def _collision(t, stops, bases, rb, resolution):
    n = 0
    for k, s in enumerate(stops):
        if k >= len(bases):
            continue
        xy, yaw = bases[k]["position"], float(bases[k]["yaw"])
        for j, mo in enumerate(s["motions"]):
            path = mo["path"]
            hit = None
            for a, b in zip(path[:-1], path[1:]):
                m = math.ceil(float(rb.radii @ np.abs(b - a)) / resolution) + 1
                for f in np.linspace(0.0, 1.0, max(m, 2)):
                    n += 1
                    c = rb.checker.contacts(rb.full(a + f * (b - a)), xy, yaw)
                    if c:
                        hit = (f, c)
                        break
                if hit:
                    break
            t.check(hit is None, lambda k=k, j=j, hit=hit: (
                f"stop {k} motion {j}: {', '.join(sorted(set(hit[1]))[:3])} at "
                f"{100 * hit[0]:.0f} % of a segment"))  # fmt: skip
    t.notes.append(f"{n} configurations at {resolution:g} m")


def _tolerance(t, stops, mission, bases, rb):
    tol = mission.get("tolerance", {})
    xy_t, yaw_t = float(tol.get("xy_m", 0.0)), float(tol.get("yaw_deg", 0.0))
    for k, s in enumerate(stops):
        if k >= len(bases):
            continue
        b = bases[k]
        rec = b.get("tolerance")
        t.check(isinstance(rec, dict) and abs(rec.get("xy_m", -1) - xy_t) <= 1e-12
                and abs(rec.get("yaw_deg", -1) - yaw_t) <= 1e-12,
                f"base {k} records tolerance {rec}, the mission claims {tol}")  # fmt: skip
        x, y = b["position"]
        yaw = float(b["yaw"])
        corners = [(x, y, yaw)]
        if xy_t > 0 or yaw_t > 0:
            a = math.radians(yaw_t)
            corners += [(x + sx * xy_t, y + sy * xy_t, yaw + sa * a)
                        for sx, sy, sa in itertools.product((-1, 1), repeat=3)]  # fmt: skip
        for v, q in zip(s["views"], s["q"]):
            full = rb.full(q)
            for cx, cy, ca in corners:
                c = rb.checker.contacts(full, (cx, cy), ca)
                if c:
                    t.check(False, f"stop {k} view {v}: {', '.join(sorted(set(c))[:2])} with the "
                            f"base at ({cx - x:+.3f}, {cy - y:+.3f}) m, {math.degrees(ca - yaw):+.1f} deg")  # fmt: skip
                    break
            else:
                t.check(True)
    t.notes.append(f"tolerance {xy_t:g} m, {yaw_t:g} deg")


def _times(t, stops, plan):
    mission, robot = plan["mission"], plan["robot"]
    options = plan.get("options", {}).get("mission", {})
    speed = robot.get("drive_speed")
    close = lambda a, b: abs(float(a) - float(b)) <= TIME_TOL * max(1.0, abs(float(b)))  # noqa: E731
    sums = dict.fromkeys(("drive_s", "turn_s", "arm_s", "capture_s", "settle_s"), 0.0)
    for k, s in enumerate(stops):
        w = f"stop {k}"
        arm = 0.0
        for j, mo in enumerate(s["motions"]):
            t.check(close(mo["duration_s"], mo["t"][-1]),
                    f"{w} motion {j}: duration_s {mo['duration_s']:.6g} but its last time is {mo['t'][-1]:.6g}")  # fmt: skip
            arm += float(mo["t"][-1])
        t.check(
            close(s["arm_s"], arm), f"{w}: arm_s {s['arm_s']:.6g}, its motions take {arm:.6g} s"
        )
        if "capture_s" in options:
            want = options["capture_s"] * len(s["views"])
            t.check(
                close(s["capture_s"], want),
                f"{w}: capture_s {s['capture_s']:.6g}, expected {want:.6g}",
            )
        if "settle_s" in options:
            t.check(close(s["settle_s"], options["settle_s"]),
                    f"{w}: settle_s {s['settle_s']:.6g}, the options say {options['settle_s']:.6g}")  # fmt: skip
        if speed:
            t.check(close(s["drive_s"], s["leg_m"] / speed),
                    f"{w}: drive_s {s['drive_s']:.6g} for {s['leg_m']:.6g} m at {speed} m/s")  # fmt: skip
        t.check(s["turn_s"] >= 0, f"{w}: negative turn_s")
        total = sum(float(s[key]) for key in sums)
        t.check(
            close(s["total_s"], total),
            f"{w}: total_s {s['total_s']:.6g}, its parts sum to {total:.6g}",
        )
        for key in sums:
            sums[key] += float(s[key])
    measured = mission.get("measured", {})
    for key, v in sums.items():
        t.check(
            close(measured.get(key, math.nan), v),
            f"measured.{key} {measured.get(key)} != sum over stops {v:.6g}",
        )
    total = sum(sums.values())
    t.check(close(measured.get("total_s", math.nan), total), f"measured.total_s != {total:.6g}")
    if "time_s" in mission and "difference_s" in mission:
        estimate, difference = mission["time_s"], mission["difference_s"]
        if estimate is None:  # the estimate is not finite (a base the route cannot reach)
            t.check(difference is None, "difference_s given where the estimate's time_s is null")
        else:
            t.check(difference is not None and close(difference, total - estimate),
                    "difference_s is not the measured total less the estimate's time_s")  # fmt: skip
