"""``motion-ic ik``: solve one pose with the IK gateware (in Amaranth's simulator) or with
the float reference, and report the joints, the counts, the flags and the latency.

:func:`accuracy` and :func:`accuracy_summary` measure the gateware's arithmetic (through its
bit-true model, equal to it bit for bit) against the float reference over random poses,
for the tests and the reports.
"""

import functools
import math

import numpy as np

from description.errors import MotionICError
from description.plan import DEFAULT_CLOCK_HZ
from description.robot import POSE_NAMES, load_robot
from reference import kinematics as kin


__all__ = ["IKInputError", "CLOCK_HZ", "solve", "decode_position", "random_poses",
           "quantised_pose", "accuracy", "accuracy_summary"]

#: System clock of the IC, Hz, at which the latency in ns is given (seed 003's 840 ns IK =
#: 42 cycles of 50 MHz).
CLOCK_HZ = DEFAULT_CLOCK_HZ


class IKInputError(MotionICError, ValueError):
    """The pose is not a number, does not fit the input format, is out of the arm's reach,
    or its solution leaves a joint range. The message names the coordinate or joint."""


@functools.lru_cache(maxsize=None)
def _robot(name):
    return load_robot(name)


@functools.lru_cache(maxsize=None)
def _plan(name, **ik_kwargs):
    from hdl.ik import IKPlan
    return IKPlan(_robot(name), **ik_kwargs)


def decode_position(plan, raw):
    """``position`` port values -> joint positions in rad / m, shape (dof,)."""
    from hdl.ik import ANGLE_IO_BITS, LENGTH_FORMAT
    out = []
    for j, value in zip(plan.joints, raw):
        if j.revolute:
            out.append(value * 2 * math.pi / 2 ** ANGLE_IO_BITS)
        else:
            out.append(value * LENGTH_FORMAT.lsb * 1e-3)
    return np.array(out)


def _full_pose(robot, pose):
    names = kin.POSE_NAMES[robot.kinematics]
    pose = [float(v) for v in pose]
    if len(pose) == 3:
        # The tool angles left out are 0, as in a scenario's poses.
        pose += [0.0] * (len(names) - 3)
    if len(pose) != len(names):
        raise IKInputError(f"a {robot.name} pose is {' '.join(names[:3]).upper()} or "
                           f"{' '.join(names).upper()} (3 or {len(names)} numbers), "
                           f"got {len(pose)}")
    for name, v in zip(names, pose):
        if not math.isfinite(v):
            raise IKInputError(f"{name} must be a finite number, not {v!r}")
    return pose, names


def _reach_message(robot, pose_si):
    """Why the reference finds no solution, with the reach figures."""
    x, y, z = pose_si[:3]
    radius = math.hypot(x, y)
    if robot.kinematics == "rvm1":
        if radius < robot.axis_clearance:
            return (f"(x, y) = ({x * 1e3:g}, {y * 1e3:g}) mm is within "
                    f"{robot.axis_clearance * 1e3:g} mm of the J1 axis, where J1 is undefined")
        a, b = robot.length("upper_arm"), robot.length("forearm")
        rw = radius - robot.tool_length * math.cos(pose_si[3])
        zw = z - robot.length("shoulder_height") - robot.tool_length * math.sin(pose_si[3])
        what = "wrist (J4 axis)"
    else:
        a, b = robot.length("link1"), robot.length("link2")
        rw, zw = x, y
        what = "tool axis"
    d = math.hypot(rw, zw)
    return (f"pose ({', '.join(f'{v * 1e3:g}' for v in pose_si[:3])}) mm is out of reach: "
            f"the {what} is {d * 1e3:.3f} mm from the shoulder, the arm reaches "
            f"{abs(a - b) * 1e3:g} ... {(a + b) * 1e3:g} mm")


def _limit_message(robot, q, mask):
    parts = []
    for j, qi, bad in zip(robot.joints, q, mask):
        if bad:
            if j.kind == "revolute":
                parts.append(f"{j.name} = {math.degrees(qi):.4f} deg is outside its range "
                             f"[{math.degrees(j.position_min):g}, "
                             f"{math.degrees(j.position_max):g}] deg")
            else:
                parts.append(f"{j.name} = {qi * 1e3:.4f} mm is outside its range "
                             f"[{j.position_min * 1e3:g}, {j.position_max * 1e3:g}] mm")
    return "; ".join(parts)


async def _wait_done(ctx, done, bound, what):
    """Tick until ``done`` is high, at most ``bound`` cycles after the start edge.

    Call it right after the clock edge that sampled ``start``; that edge is cycle 1.

    Returns
    -------
    int
        The cycle (counted from that edge) in which ``done`` was seen high.

    Raises
    ------
    TimeoutError
        ``done`` was still low in cycle ``bound``; the message names ``what`` and the bound.
    """
    cycles = 1
    while not ctx.get(done):
        if cycles >= bound:
            raise TimeoutError(f"{what}: done still low {bound} cycles after start")
        await ctx.tick()
        cycles += 1
    return cycles


def _run_gateware(robot_name, raw, elbow_bit, *, bound=None):
    """Run one request through :class:`hdl.ik.IK` in Amaranth's simulator.

    ``bound`` is the most cycles waited for ``done`` (default: the plan's latency, the
    cycle in which the unit raises it).
    """
    from amaranth.sim import Simulator
    from hdl.ik import IK
    robot = _robot(robot_name)
    dut = IK(robot)
    if bound is None:
        bound = dut.plan.latency
    what = f"IK unit of {robot.name} (plan latency {dut.plan.latency} cycles)"
    result = {}

    async def bench(ctx):
        names = POSE_NAMES[dut.plan.kinematics]
        for name, value in zip(names, raw):
            ctx.set(getattr(dut, name), value)
        ctx.set(dut.elbow, elbow_bit)
        ctx.set(dut.start, 1)
        await ctx.tick()
        ctx.set(dut.start, 0)
        cycles = await _wait_done(ctx, dut.done, bound, what)
        result.update(
            cycles=cycles,
            counts=[ctx.get(dut.counts[i]) for i in range(dut.plan.dof)],
            position=[ctx.get(dut.position[i]) for i in range(dut.plan.dof)],
            out_of_reach=bool(ctx.get(dut.out_of_reach)),
            joint_limit=[bool((ctx.get(dut.joint_limit) >> i) & 1)
                         for i in range(dut.plan.dof)])

    sim = Simulator(dut)
    sim.add_clock(1 / CLOCK_HZ)
    sim.add_testbench(bench)
    sim.run()
    return result


def solve(robot_name, pose, engine="hdl", elbow=1, *, strict=True):
    """Solve one pose.

    Parameters
    ----------
    robot_name : str
        ``"rvm1"`` or ``"scara"`` (or a robot .toml path).
    pose : sequence of float
        RV-M1: ``x, y, z[, pitch, roll]``, SCARA: ``x, y, z[, yaw]`` (mm, deg); the angles
        left out are 0.
    engine : {"hdl", "float"}
        ``"hdl"`` runs :class:`hdl.ik.IK` in Amaranth's simulator and measures the cycles
        from ``start`` to ``done``; ``"float"`` is :func:`reference.kinematics.inverse`.
    elbow : {1, -1}
        Sign of the elbow joint (RV-M1 J3, SCARA J2).
    strict : bool
        Raise :class:`IKInputError` when a flag is set (default), else return the flags.

    Returns
    -------
    dict
        ``robot``, ``engine``, ``pose`` (as given, completed), ``joints`` (list of
        ``{"name", "unit", "value", "counts"}``: deg for revolute, mm for prismatic),
        ``out_of_reach``, ``joint_limit`` (list of joint names), and for ``"hdl"``
        ``latency_cycles`` and ``latency_ns``.

    Raises
    ------
    IKInputError
        A pose of neither 3 numbers nor the robot's full pose, a NaN or infinite
        coordinate, a length outside the input format, an unreachable pose or a joint
        outside its range (with ``strict``).
    TimeoutError
        The gateware did not raise ``done`` within its plan's latency (a gateware bug).
    """
    if engine not in ("hdl", "float"):
        raise IKInputError(f"engine must be 'hdl' or 'float', not {engine!r}")
    if elbow not in (1, -1):
        raise IKInputError(f"elbow must be +1 or -1, not {elbow!r}")
    robot = _robot(robot_name)
    pose, names = _full_pose(robot, pose)
    pose_si = np.array([v * 1e-3 if n in "xyz" else math.radians(v)
                        for n, v in zip(names, pose)])
    out = {"robot": robot.name, "engine": engine, "pose": dict(zip(names, pose))}

    if engine == "float":
        sol = kin.inverse(robot, pose_si, elbow=elbow)
        q = sol.q
        counts = [int(round(qi * j.counts_per_joint_unit)) for qi, j in zip(q, robot.joints)]
        oor, limits = bool(sol.out_of_reach), [bool(b) for b in sol.joint_limit]
    else:
        from hdl.models.ik import encode_pose
        plan = _plan(robot_name)
        try:
            raw = encode_pose(plan, pose)
        except ValueError as exc:
            raise IKInputError(str(exc)) from None
        res = _run_gateware(robot_name, raw, 0 if elbow == 1 else 1)
        q = decode_position(plan, res["position"])
        counts, oor, limits = res["counts"], res["out_of_reach"], res["joint_limit"]
        out["latency_cycles"] = res["cycles"]
        out["latency_ns"] = res["cycles"] / CLOCK_HZ * 1e9
        out["clock_hz"] = CLOCK_HZ

    if strict and oor:
        raise IKInputError(_reach_message(robot, pose_si))
    if strict and any(limits):
        raise IKInputError(_limit_message(robot, q, limits))
    out["out_of_reach"] = oor
    out["joint_limit"] = [j.name for j, b in zip(robot.joints, limits) if b]
    out["joints"] = [
        {"name": j.name, "unit": "deg" if j.kind == "revolute" else "mm",
         "value": (math.degrees(qi) if j.kind == "revolute" else qi * 1e3) if not oor else None,
         "counts": int(c) if not oor else None}
        for j, qi, c in zip(robot.joints, q, counts)]
    return out


def random_poses(robot, n, seed):
    """Poses (mm, deg), shape (n, pose size), of uniform random joints inside the ranges."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.position_min, robot.position_max, size=(n, robot.dof))
    pose = kin.forward(robot, q)
    pose[:, :3] *= 1e3
    pose[:, 3:] = np.degrees(pose[:, 3:])
    return pose


def quantised_pose(raw):
    """Raw port values -> the pose the gateware sees, in m and rad."""
    from hdl.ik import ANGLE_IO_BITS, LENGTH_FORMAT
    lengths = np.array(raw[:3]) * LENGTH_FORMAT.lsb * 1e-3
    angles = np.array(raw[3:]) * 2 * math.pi / 2 ** ANGLE_IO_BITS
    return np.concatenate([lengths, angles])


def accuracy(robot_name, poses=10_000, seed=1, **ik_kwargs):
    """The bit-true model of the IK gateware against the float reference.

    Random joint vectors inside the ranges give the poses; each pose is rounded to the
    input format and both solve that same rounded pose. Poses the reference finds out of
    reach or beyond a joint range are skipped (they belong to the flag tests).

    Returns
    -------
    dict
        ``poses`` (solved), ``joint_error`` (rad, shape (poses, dof), signed),
        ``position_error`` (m, tool point through the float FK), ``count_error``
        (counts, gateware minus rounded reference), ``elbow`` (reference elbow joint,
        rad), ``bound`` (the plan's predicted joint error bound per pose, rad),
        ``model_out_of_reach`` (poses the gateware flagged although the reference solved
        them).

    ``ik_kwargs`` are parameters of :class:`hdl.ik.IKPlan` (``angle_bits``...) other than
    the defaults the IC is built with.
    """
    from hdl.models.ik import encode_pose, solve_raw
    robot, plan = _robot(robot_name), _plan(robot_name, **ik_kwargs)
    rev = np.array([j.kind == "revolute" for j in robot.joints])
    per_unit = np.array([j.counts_per_joint_unit for j in robot.joints])
    elbow_index = 2 if robot.kinematics == "rvm1" else 1
    err, pos, cnt, elbow, flagged = [], [], [], [], 0
    for pose in random_poses(robot, poses, seed):
        raw = encode_pose(plan, pose)
        ref = kin.inverse(robot, quantised_pose(raw))
        if not ref.ok:
            continue
        got = solve_raw(plan, *raw)
        if got.out_of_reach:
            flagged += 1
            continue
        q = decode_position(plan, got.position)
        err.append(np.where(rev, kin.wrap(q - ref.q), q - ref.q))
        pos.append(np.linalg.norm(kin.tool_position(robot, q) - kin.tool_position(robot, ref.q)))
        cnt.append(np.array(got.counts) - np.round(ref.q * per_unit))
        elbow.append(ref.q[elbow_index])
    elbow = np.array(elbow)
    return {"poses": len(err), "joint_error": np.array(err), "position_error": np.array(pos),
            "count_error": np.array(cnt), "elbow": elbow,
            "bound": plan.joint_error_bound(elbow), "model_out_of_reach": flagged}


def accuracy_summary(robot_name, poses=10_000, seed=1, goal_deg=1e-3, **ik_kwargs):
    """Figures of :func:`accuracy` for a report (JSON-ready)."""
    a = accuracy(robot_name, poses, seed, **ik_kwargs)
    robot = _robot(robot_name)
    rev = np.array([j.kind == "revolute" for j in robot.joints])
    err_deg = np.degrees(np.abs(a["joint_error"][:, rev]))
    worst = err_deg.max(axis=1)
    over = worst > goal_deg
    return {
        "robot": robot.name, "poses_sampled": poses, "poses_solved": a["poses"],
        "max_joint_error_deg": dict(zip([j.name for j, r in zip(robot.joints, rev) if r],
                                        err_deg.max(axis=0).round(7).tolist())),
        "max_position_error_um": float(a["position_error"].max() * 1e6),
        "poses_over_goal": int(over.sum()), "goal_deg": goal_deg,
        "largest_elbow_deg_over_goal": (float(np.degrees(np.abs(a["elbow"][over])).max())
                                        if over.any() else None),
        "max_joint_error_deg_elbow_over_1deg": float(
            worst[np.abs(a["elbow"]) > math.radians(1)].max()),
        "within_predicted_bound": bool((np.abs(a["joint_error"][:, rev])
                                        <= a["bound"][:, None]).all()),
        "counts_equal_fraction": float((a["count_error"] == 0).all(axis=1).mean()),
        "max_count_difference": int(np.abs(a["count_error"]).max()),
        "flagged_by_gateware_only": a["model_out_of_reach"],
        "latency_cycles": _plan(robot_name, **ik_kwargs).latency,
    }
