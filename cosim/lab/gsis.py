"""``motion-ic lab gsis``: seed 000's integrated simulation package on the SCARA.

Seed 000 (Development of a Fully Integrated Simulation Package for Industrial Robot, the
GSIS SCARA) simulates its robot with the actuators in the loop: manipulator dynamics and
DC-motor dynamics together, viscous friction updated by Lagrange interpolation against the
joint speed, a payload, and the drive's own cascade (PI position, PI speed, PI current,
PWM of an H bridge). It runs a PTP move with a 4 kg payload and reports, in its Figures
5-6, the desired against the actual position, velocity and current of the first joint, the
current within the motor's rated current, and an end-effector error below 0.05 mm at the
final position.

Here: :class:`controllers.gsis.GsisCascade` (the IC's current-loop build's rates: position
762.94 Hz, speed 1525.88 Hz, current at the 17,998.56 Hz carrier) drives
:class:`plant.plant.Plant` (the SCARA's maxon RE 30 motors, gears, ball screw, arm
dynamics on Pinocchio, the study file's friction tables), one RK4 step per carrier period,
along a synchronised trapezoid or quintic of :mod:`firmware_model.planner` sampled at the
position-loop rate, for every payload and profile of the study file. Each case gives the
peak armature current per joint against the motor's rated (nominal continuous) current
and the end-effector error at the end of the run.
"""

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from controllers import Reference
from controllers.gsis import CascadeGains, CascadeRates, GsisCascade
from description.robot import RobotConfigError, load_robot
from firmware_model import planner
from plant.arm import ArmModel
from plant.plant import Plant

from . import LabResult, StudyError
from .loop import simulate


__all__ = ["PAPER", "PROFILES", "GsisStudy", "parse", "run", "case_name"]

#: Seed 000's own figures (section V and Figures 5-6).
PAPER = {
    "payload_kg": 4.0,
    "max_speed_m_s": 3.5,
    "final_error_mm": 0.05,           # "less than 0.05 mm" at the final position
    "repeatability_mm": 0.01,         # the GSIS SCARA's, without payload
    "current_within_rated": True,     # "the current do not exceed the maximum limit"
}

#: The velocity profiles a study may run.
PROFILES = ("trapezoid", "quintic")

_ROBOTS = ("scara",)


@dataclass(frozen=True)
class GsisStudy:
    """A validated ``gsis`` study file.

    Attributes
    ----------
    robot : description.robot.Robot
        With the study's friction tables (no payload mass: each case sets its own).
    duration : float
        Run length, s.
    start, end : numpy.ndarray, shape (dof,)
        The move's poses, joint units (rad, m).
    move_time, accel_time : float
        s.
    profiles : tuple of str
    payloads : tuple of float
        kg.
    figure_payload : float
    figure_profile : str
    current_limit : float
        A.
    counted_speed : bool
    bandwidths : dict
        ``current_hz``, ``speed_hz``, ``position_hz``, ``speed_integral``,
        ``position_integral``.
    design_payload : float
        kg.
    """

    robot: object
    duration: float
    start: np.ndarray
    end: np.ndarray
    move_time: float
    accel_time: float
    profiles: tuple
    payloads: tuple
    figure_payload: float
    figure_profile: str
    current_limit: float
    counted_speed: bool
    bandwidths: dict
    design_payload: float


def case_name(payload, profile):
    """The JSON name of a case: ``payload_4kg_trapezoid``."""
    return f"payload_{payload:g}kg_{profile}"


def _poses(move, key, robot):
    values = move.vector(key, robot.dof)
    out = []
    for k, (value, joint) in enumerate(zip(values, robot.joints)):
        scale, unit = (math.pi / 180, "deg") if joint.kind == "revolute" else (1e-3, "mm")
        q = value * scale
        if not joint.position_min <= q <= joint.position_max:
            raise StudyError(f"{move.name(key)}[{k}] must be in {joint.position_min / scale:g}"
                             f" .. {joint.position_max / scale:g} {unit} ({joint.name}'s "
                             f"range), got {value!r}")
        out.append(q)
    return np.array(out)


def _masses(payload, key):
    values = payload.vector(key)
    if not values:
        raise StudyError(f"{payload.name(key)} must list at least one payload")
    for k, m in enumerate(values):
        if not m >= 0:
            raise StudyError(f"{payload.name(key)}[{k}] must be >= 0 kg, got {m!r}")
    return values


def parse(study):
    """Read and check every field of a ``gsis`` study file.

    Parameters
    ----------
    study : cosim.lab.StudyTable

    Returns
    -------
    GsisStudy

    Raises
    ------
    StudyError
        For a missing, unknown or out-of-range field; the message names it and its range.
    """
    study.only(("robot", "duration_s", "move", "payload", "drive", "gains", "friction"))
    name = study.text("robot", choices=_ROBOTS)
    base = load_robot(name)

    friction = study.sub("friction")
    friction.only(base.joint_names)
    overrides = {}
    for joint in base.joint_names:
        f = friction.sub(joint)
        f.only(("speeds", "coefficients", "coulomb"))
        overrides[joint] = {
            "viscous_friction": {"speeds": list(f.vector("speeds")),
                                 "coefficients": list(f.vector("coefficients"))},
            "coulomb_friction": f.number("coulomb", nonnegative=True)}
        try:                    # the robot description's own checks of a friction table
            load_robot(name, {"joints": {joint: overrides[joint]}})
        except RobotConfigError as error:
            raise StudyError(f"{f.path}: {error}") from None
    robot = load_robot(name, {"joints": overrides})

    duration = study.number("duration_s", positive=True)
    move = study.sub("move")
    move.only(("start", "end", "time_s", "accel_s", "profiles"))
    start, end = _poses(move, "start", robot), _poses(move, "end", robot)
    move_time = move.number("time_s", positive=True)
    if not move_time < duration:
        raise StudyError(f"move.time_s must be < duration_s ({duration:g} s), leaving time to "
                         f"settle, got {move_time!r}")
    accel = move.number("accel_s", positive=True)
    if not 2 * accel <= move_time:
        raise StudyError(f"move.accel_s must be in (0, {move_time / 2:g}] s (the ramps fit in "
                         f"time_s), got {accel!r}")
    profiles = move.raw("profiles")
    if not isinstance(profiles, list) or not profiles \
            or any(p not in PROFILES for p in profiles) or len(set(profiles)) != len(profiles):
        raise StudyError(f"move.profiles must list distinct profiles of {', '.join(PROFILES)}, "
                         f"got {profiles!r}")

    payload = study.sub("payload")
    payload.only(("masses_kg", "figure_kg", "figure_profile"))
    masses = _masses(payload, "masses_kg")
    figure_kg = payload.number("figure_kg", nonnegative=True)
    if figure_kg not in masses:
        raise StudyError(f"payload.figure_kg must be one of payload.masses_kg "
                         f"({', '.join(f'{m:g}' for m in masses)}), got {figure_kg!r}")
    figure_profile = payload.text("figure_profile", choices=profiles)

    drive = study.sub("drive")
    drive.only(("current_limit_A", "counted_speed"))
    current_limit = drive.number("current_limit_A", positive=True)

    g = study.sub("gains")
    keys = ("current_hz", "speed_hz", "position_hz", "speed_integral", "position_integral")
    g.only(keys + ("design_payload_kg",))
    bandwidths = {key: g.number(key, positive=key.endswith("_hz"), nonnegative=True)
                  for key in keys}
    rates = CascadeRates.ic()
    for key, rate in (("current_hz", rates.current_hz), ("speed_hz", rates.speed_hz),
                      ("position_hz", rates.position_hz)):
        # A sampled loop's crossover must stay well below its sampling rate.
        if not bandwidths[key] <= rate / 10:
            raise StudyError(f"gains.{key} must be in (0, {rate / 10:.6g}] Hz (a tenth of "
                             f"its loop's {rate:.6g} Hz rate), got {bandwidths[key]!r}")
    return GsisStudy(
        robot=robot, duration=duration, start=start, end=end, move_time=move_time,
        accel_time=accel, profiles=tuple(profiles), payloads=masses,
        figure_payload=figure_kg, figure_profile=figure_profile,
        current_limit=current_limit, counted_speed=drive.flag("counted_speed", False),
        bandwidths=bandwidths,
        design_payload=g.number("design_payload_kg", nonnegative=True))


# ---------------------------------------------------------------------------- runs

def _with_payload(robot, mass):
    """``robot`` carrying a point mass ``mass`` kg at the end effector."""
    return replace(robot, payload=replace(robot.payload, mass=float(mass),
                                          com=(0.0, 0.0, 0.0),
                                          inertia=((0.0,) * 3,) * 3))


def design_gains(s):
    """The cascade's gains: from the study's bandwidths, the joint inertia at the start
    pose with the design payload (the arm's ``D_kk`` plus ``Jm n^2``)."""
    arm = ArmModel(_with_payload(s.robot, s.design_payload), payload=True, armature=True)
    b = s.bandwidths
    return CascadeGains.from_bandwidths(
        s.robot, np.diag(arm.inertia(s.start)), current_hz=b["current_hz"],
        speed_hz=b["speed_hz"], position_hz=b["position_hz"],
        speed_integral=b["speed_integral"], position_integral=b["position_integral"])


def trajectory(s, profile, rate_hz):
    """The planner's move in joint units: ``(q, qd)`` sampled at ``rate_hz``."""
    cpu = np.array([j.counts_per_joint_unit for j in s.robot.joints])
    if profile == "trapezoid":
        traj = planner.trapezoid(s.start * cpu, s.end * cpu, accel_time=s.accel_time,
                                 decel_time=s.accel_time, total_time=s.move_time,
                                 rate_hz=rate_hz)
    else:
        traj = planner.quintic(s.start * cpu, s.end * cpu, duration=s.move_time,
                               rate_hz=rate_hz)
    return traj.counts / cpu, traj.velocity / cpu


def simulate_case(s, gains, payload, profile, *, duration=None):
    """One case: the cascade on the plant carrying ``payload`` kg along ``profile``.

    Returns
    -------
    cosim.lab.loop.Trace
        With ``recorded`` ``speed_reference`` and ``current_reference``; its ``reference``
        is the planner's position at each tick, and ``reference_speed`` rides in
        ``recorded`` too.
    """
    rates = CascadeRates.ic()
    robot = _with_payload(s.robot, payload)
    q_plan, v_plan = trajectory(s, profile, rates.position_hz)
    zero = np.zeros(robot.dof)

    def reference(t):
        # The planner's sample at or before t, held (the position loop reads one per tick).
        k = min(int(math.floor(t * rates.position_hz + 1e-9)), len(q_plan) - 1)
        return Reference(q_plan[k], v_plan[k], zero)

    # Start at rest holding the load: the armature current that carries the weight.
    holding = ArmModel(robot, payload=True).gravity(s.start) / np.array(
        [j.motor.torque_constant * j.gear_efficiency * j.transmission for j in robot.joints])
    plant = Plant(robot, payload=True, friction=True)
    plant.warm_up()
    plant.reset(s.start, current=holding)
    cascade = GsisCascade(robot, gains, rates=rates, current_limit=s.current_limit,
                          counted_speed=s.counted_speed, initial_current=holding)
    trace = simulate(plant, cascade, reference, duration=duration or s.duration,
                     sample=rates.sample, record=("speed_reference", "current_reference"))
    ticks = np.minimum(np.floor(trace.t * rates.position_hz + 1e-9).astype(int),
                       len(q_plan) - 1)
    trace.recorded["reference_speed"] = v_plan[ticks]
    return trace


def _figures(s, trace, payload):
    rated = np.array([j.motor.nominal_current for j in s.robot.joints])
    arm = ArmModel(_with_payload(s.robot, payload), payload=True)
    tool_error = (arm.tool_position(trace.q[-1]) - arm.tool_position(s.end)) * 1e3
    peak = np.abs(trace.current).max(axis=0)
    return {
        "payload_kg": payload,
        "peak_current_A": peak.tolist(),
        "rated_current_A": rated.tolist(),
        "peak_over_rated": (peak / rated).tolist(),
        "rms_current_A": np.sqrt(np.mean(trace.current ** 2, axis=0)).tolist(),
        "current_limited_fraction": (np.abs(trace.recorded["current_reference"])
                                     >= s.current_limit * (1 - 1e-12)).mean(axis=0).tolist(),
        "final_error_mm": {"x": float(tool_error[0]), "y": float(tool_error[1]),
                           "z": float(tool_error[2]),
                           "xy": float(math.hypot(tool_error[0], tool_error[1]))},
        "final_joint_error": (s.end - trace.q[-1]).tolist(),
        "max_tracking_error": np.abs(trace.error).max(axis=0).tolist(),
    }


# ---------------------------------------------------------------------------- report

def _g(x):
    return f"{x:.3g}"


def _markdown(s, figures, gains, plots):
    names = s.robot.joint_names
    rates = CascadeRates.ic()
    lines = [
        "# Seed 000: integrated simulation package (GSIS SCARA)",
        "",
        f"PTP {' / '.join(_g(v) for v in s.start)} -> {' / '.join(_g(v) for v in s.end)} "
        f"(rad/rad/m/rad) in {s.move_time:g} s (trapezoid ramps {s.accel_time:g} s), held to "
        f"{s.duration:g} s. Cascade PI position {rates.position_hz:.2f} Hz, PI speed "
        f"{rates.speed_hz:.2f} Hz, PI current {rates.current_hz:.2f} Hz, sign-magnitude PWM "
        f"({rates.half_period} counts, dead band {rates.dead_time} cycles at 50 MHz) on "
        f"{s.robot.joints[0].motor.nominal_voltage:g} V; crossovers "
        f"{s.bandwidths['current_hz']:g} / {s.bandwidths['speed_hz']:g} / "
        f"{s.bandwidths['position_hz']:g} Hz designed at {s.design_payload:g} kg; current "
        f"reference limit {s.current_limit:g} A; speed "
        f"{'counted from the encoder' if s.counted_speed else 'measured (tachometer)'}; "
        "viscous friction by Lagrange interpolation of the study's tables. Rated current: "
        f"{s.robot.joints[0].motor.nominal_current:g} A ({s.robot.joints[0].motor.name}).",
        "",
        "| payload | profile | peak I / I rated " + " / ".join(names)
        + " | final error x / y / z (mm) | final error xy (mm) | paper |",
        "|---|---|---|---|---|---|",
    ]
    for payload in s.payloads:
        for profile in s.profiles:
            f = figures[case_name(payload, profile)]
            e = f["final_error_mm"]
            paper = (f"< {PAPER['final_error_mm']:g} mm, I within rated"
                     if payload == PAPER["payload_kg"] else "-")
            lines.append(
                f"| {payload:g} kg | {profile} | "
                + " / ".join(f"{v:.2f}" for v in f["peak_over_rated"])
                + f" | {e['x']:.4f} / {e['y']:.4f} / {e['z']:.4f} | {e['xy']:.4f} | {paper} |")
    worst = max(max(figures[case_name(m, p)]["peak_over_rated"])
                for m in s.payloads for p in s.profiles)
    worst_xy = max(figures[case_name(m, p)]["final_error_mm"]["xy"]
                   for m in s.payloads for p in s.profiles)
    lines += [
        "",
        f"- Largest peak current / rated over the cases: {worst:.2f}; largest final xy error "
        f"{worst_xy:.4f} mm (paper: < {PAPER['final_error_mm']:g} mm with "
        f"{PAPER['payload_kg']:g} kg).",
        "- Gains (SI, joint side) " + "; ".join(
            f"{n} Kp_pos {_g(gains.kp_pos[k])} 1/s, Ki_pos {_g(gains.ki_pos[k])} 1/s^2, "
            f"Kp_spd {_g(gains.kp_spd[k])}, Ki_spd {_g(gains.ki_spd[k])}, "
            f"Kp_cur {_g(gains.kp_cur[k])} V/A, Ki_cur {_g(gains.ki_cur[k])} V/(A s)"
            for k, n in enumerate(names)) + ".",
        f"- Run time {figures['study']['wall_s']:.1f} s for {len(s.payloads) * len(s.profiles)}"
        " cases.",
    ] + [f"- {note}" for note in _notes(s, figures)]
    if plots:
        lines += ["", "Plots: " + ", ".join(p.name for p in plots)]
    return "\n".join(lines) + "\n"


def _notes(s, figures):
    robot = s.robot
    notes = []
    transmission = np.array([j.motor.torque_constant * j.gear_efficiency * j.transmission
                             for j in robot.joints])
    rated = np.array([j.motor.nominal_current for j in robot.joints])
    for k, joint in enumerate(robot.joints):
        holding = [abs(ArmModel(_with_payload(robot, m), payload=True).gravity(s.end)[k])
                   / transmission[k] / rated[k] for m in s.payloads]
        if max(holding) > 0:
            notes.append(
                f"{joint.name} carries the weight: holding it takes " + ", ".join(
                    f"{h:.2f}" for h in holding) + " of the rated current at "
                + ", ".join(f"{m:g}" for m in s.payloads) + " kg, before any acceleration.")
    arm = ArmModel(robot, payload=False)
    reach = math.hypot(*arm.tool_position(s.end)[:2])
    count = 1 / robot.joints[0].counts_per_joint_unit
    notes.append(
        f"The position loop reads whole encoder counts: one count of {robot.joints[0].name} "
        f"is {count:.3g} rad, {count * reach * 1e3:.3g} mm at the tool's {reach:.3g} m "
        "reach; the loops hunt within a count or two, which sets the final error.")
    notes.append(
        "The IC's gateware has a P position loop (seed 003); the PI position loop of "
        "seed 000 runs here in the float controller only.")
    return notes


def _plots(s, trace, payload, profile, output):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = s.robot
    every = max(1, len(trace.t) // 2000)
    t = trace.t[::every]
    rated = [j.motor.nominal_current for j in robot.joints]
    fig, axes = plt.subplots(3, robot.dof, figsize=(3.2 * robot.dof, 6.4), sharex=True)
    for k, joint in enumerate(robot.joints):
        unit = "rad" if joint.kind == "revolute" else "m"
        rows = ((trace.reference[::every, k], trace.q[::every, k], f"{joint.name} q, {unit}"),
                (trace.recorded["reference_speed"][::every, k], trace.qd[::every, k],
                 f"{joint.name} q', {unit}/s"),
                (trace.recorded["current_reference"][::every, k], trace.current[::every, k],
                 f"{joint.name} i, A"))
        for row, (desired, actual, label) in enumerate(rows):
            ax = axes[row, k]
            ax.plot(t, desired, "--", lw=1, label="desired")
            ax.plot(t, actual, lw=1, label="actual")
            ax.set_ylabel(label, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        axes[2, k].axhline(rated[k], color="r", lw=0.8, ls=":", label="rated")
        axes[2, k].axhline(-rated[k], color="r", lw=0.8, ls=":")
        axes[2, k].set_xlabel("time, s", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[2, 0].legend(fontsize=7)
    fig.suptitle(f"seed 000 Fig. 5: desired vs actual, {payload:g} kg, {profile}", fontsize=10)
    fig.tight_layout()
    written = [output / "joints.png"]
    fig.savefig(written[0], dpi=72)
    plt.close(fig)

    arm = ArmModel(_with_payload(robot, payload), payload=True)
    target = arm.tool_position(s.end)
    q_plan = trace.reference
    err = np.array([arm.tool_position(q) - arm.tool_position(r)
                    for q, r in zip(trace.q[::every], q_plan[::every])]) * 1e3
    final = np.array([arm.tool_position(q) - target for q in trace.q[::every]]) * 1e3
    fig, axes = plt.subplots(2, 1, figsize=(7, 4.6))
    axes[0].plot(t, err[:, 0], lw=1, label="x")
    axes[0].plot(t, err[:, 1], lw=1, label="y")
    axes[0].set_ylabel("tool - command, mm", fontsize=8)
    axes[0].legend(fontsize=7)
    settle = t >= s.move_time
    axes[1].semilogy(t[settle], np.hypot(final[settle, 0], final[settle, 1]), lw=1,
                     label="|xy|")
    axes[1].axhline(PAPER["final_error_mm"], color="r", lw=0.8, ls=":",
                    label=f"paper: < {PAPER['final_error_mm']:g} mm")
    axes[1].set_ylabel("tool - final pose, mm", fontsize=8)
    axes[1].set_xlabel("time, s", fontsize=8)
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"seed 000 Fig. 6: end-effector error, {payload:g} kg, {profile}",
                 fontsize=10)
    fig.tight_layout()
    written.append(output / "end_effector_error.png")
    fig.savefig(written[1], dpi=72)
    plt.close(fig)
    return written


def run(study, output=None, *, duration=None):
    """Run the study: every payload with every profile.

    Parameters
    ----------
    study : cosim.lab.StudyTable
        The parsed study file (see ``cosim/lab/studies/gsis.toml``).
    output : pathlib.Path or None
        Folder for the plots (those of the figure case).
    duration : float, optional
        Run length in place of the file's (tests), s.

    Returns
    -------
    cosim.lab.LabResult
        Figures: one entry per case (:func:`case_name`) with peak, rated and RMS currents,
        the share of samples at the current limit, the final end-effector error (mm) and
        joint errors, the largest tracking error; ``gains``, ``study`` (inputs as run) and
        ``paper`` (:data:`PAPER`).
    """
    s = parse(study)
    began = time.perf_counter()
    gains = design_gains(s)
    figures = {}
    figure_trace = None
    for payload in s.payloads:
        for profile in s.profiles:
            trace = simulate_case(s, gains, payload, profile, duration=duration)
            figures[case_name(payload, profile)] = _figures(s, trace, payload)
            if payload == s.figure_payload and profile == s.figure_profile:
                figure_trace = trace
    rates = CascadeRates.ic()
    figures["gains"] = {k: getattr(gains, k).tolist() for k in
                        ("kp_pos", "ki_pos", "kp_spd", "ki_spd", "kp_cur", "ki_cur")}
    figures["study"] = {
        "robot": s.robot.name, "duration_s": duration or s.duration,
        "start": s.start.tolist(), "end": s.end.tolist(), "move_time_s": s.move_time,
        "accel_s": s.accel_time, "profiles": list(s.profiles),
        "payloads_kg": list(s.payloads), "current_limit_A": s.current_limit,
        "counted_speed": s.counted_speed, "bandwidths_hz": s.bandwidths,
        "design_payload_kg": s.design_payload,
        "rates_hz": {"position": rates.position_hz, "speed": rates.speed_hz,
                     "current": rates.current_hz},
        "wall_s": time.perf_counter() - began}
    figures["paper"] = PAPER
    plots = (_plots(s, figure_trace, s.figure_payload, s.figure_profile, output)
             if output is not None else [])
    return LabResult(name="gsis", markdown=_markdown(s, figures, gains, plots),
                     figures=figures, plots=plots)
