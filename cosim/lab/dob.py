"""``motion-ic lab dob``: seed 002's disturbance observer and adaptive Kalman filter.

The thesis's SCARA moves from the pose ``(0.4, 0, 0.2, 0)`` to ``(0.3, 0.2, -0.1, 0.1)``
(x, y, z in m and the tool's yaw in rad, its ch. 4 and Fig. 3.10) along a quintic in 1 s,
under the PD inverse-dynamics controller (:mod:`controllers.baseline`), with the joint
disturbance ``0.5 q'`` in one run and ``0.1 sin t`` in the other. Each runs three ways on
:class:`plant.torque.TorquePlant`: without the observer, with it
(:class:`controllers.dob.DOBController`), and with the adaptive Kalman filter cleaning the
measured state first (:class:`controllers.akf.AdaptiveKalmanFilter`). All three see the
same sensors: the joint positions and speeds plus white noise drawn from the study's seed
(the thesis states no sensor noise; without any the filter has nothing to clean).

Mapping the thesis's poses onto the SCARA of ``description/robots/scara.toml``: x, y and
the yaw go through our inverse kinematics unchanged (the links are seed 001's Table 1).
The thesis's z falls 0.3 m (0.2 to -0.1 m); our quill strokes 0.24 m and its frame puts
z = 0.6 m - q3, so the thesis's heights would need q3 = 0.4 to 0.7 m. J3 instead runs
the study's ``move.j3_m`` (by default the whole stroke, 0 to 0.24 m, downwards as the
thesis's z), the nearest move that fits.
"""

import math
from dataclasses import dataclass

import numpy as np

from controllers import Reference
from controllers.akf import AdaptiveKalmanFilter
from controllers.baseline import PDInverseDynamics
from controllers.dob import DisturbanceObserver, DOBController
from description.robot import load_robot
from firmware_model.planner import joint_counts, quintic
from plant.plant import Disturbance
from plant.torque import TorquePlant
from reference.kinematics import inverse

from . import LabResult, StudyError


__all__ = ["CASES", "PAPER", "SENSORS", "Study", "parse", "run", "simulate"]

#: The three runs of every disturbance, as the figures JSON names them.
CASES = {"without_dob": "PD inverse dynamics", "with_dob": "+ DOB",
         "akf_dob": "+ AKF + DOB"}

#: What the thesis reports (ch. 4; it gives plots and words, no error figures).
PAPER = {
    "source": "seed 002, ch. 4, Figs. 4.1-4.3",
    "tracking": "the DOB 'overcomes' both disturbances: the arm reaches the target in 1 s "
                "'without errors', no overshoot (no error figures given)",
    "disturbance_peak": {
        "0.5 w": {"values": [0.17, 0.81, 0.24, -0.81], "at_s": 0.5},
        "0.1 sin t": {"values": [1.0, -1.0, 0.05, -0.05], "at_s": 0.5,
                      "note": "as read off Fig. 4.2: J1/J2 swing +-1, ten times the "
                              "0.1 amplitude the text names"},
    },
    "akf_dob": "AKF+DOB: J3's estimate starts at -0.06 with a large oscillation at the "
               "start; the DOB alone is better on the nonlinear arm",
    "joint_move": {"values": [0.1, 0.9, 0.3, -0.9], "source": "Fig. 3.6"},
}


@dataclass(frozen=True)
class Study:
    """The parsed study file (``cosim/lab/studies/dob.toml`` comments every field).

    Attributes
    ----------
    robot : description.robot.Robot
    step, duration, settle : float
        Plant step and controller sample, run length, start of the estimate's error
        window, s.
    poses : list of tuple
        The thesis's start and end poses (x, y, z m, yaw rad).
    start, end : numpy.ndarray, shape (dof,)
        The joint positions they map to, rad or m (J3 from ``move.j3_m``).
    move_time : float
        s.
    elbow : int
    kp, kd, gain : numpy.ndarray, shape (dof,)
        Controller gains (1/s^2, 1/s) and the observer's L (1/s).
    augmented : bool
    p0, q0, r0, n_r, n_q : float
        The filter's initial covariances (times I) and windows.
    seed : int
    position_std, speed_std : numpy.ndarray, shape (dof,)
        Sensor noise, 1 sigma, joint units and joint units/s.
    disturbances : list of (str, plant.plant.Disturbance)
    """

    robot: object
    step: float
    duration: float
    settle: float
    poses: list
    start: np.ndarray
    end: np.ndarray
    move_time: float
    elbow: int
    kp: np.ndarray
    kd: np.ndarray
    gain: np.ndarray
    augmented: bool
    p0: float
    q0: float
    r0: float
    n_r: float
    n_q: float
    seed: int
    position_std: np.ndarray
    speed_std: np.ndarray
    disturbances: list


def _range(table, key, low, high, *, low_open=False, default=...):
    """A number in [low, high] (or (low, high]), the error naming the range."""
    value = table.number(key, default)
    below = value <= low if low_open else value < low
    if below or value > high:
        bracket = "(" if low_open else "["
        raise StudyError(f"{table.name(key)} must be in {bracket}{low:g}, {high:g}], "
                         f"got {table.raw(key, default)!r}")
    return value


def _per_joint(table, key, dof, low, high, *, low_open=True, default=...):
    """One number for all joints or an array of ``dof``, each in the range."""
    value = table.raw(key, default)
    name = table.name(key)
    values = value if isinstance(value, list) else [value]
    if len(values) not in (1, dof):
        raise StudyError(f"{name} must be a number or an array of {dof}, got {value!r}")
    out = []
    for i, written in enumerate(values):
        item = f"{name}[{i}]" if isinstance(value, list) else name
        v = table.check_number(written, item)
        if (v <= low if low_open else v < low) or v > high:
            raise StudyError(f"{item} must be in {'(' if low_open else '['}{low:g}, "
                             f"{high:g}], got {written!r}")
        out.append(v)
    return np.broadcast_to(np.array(out), (dof,)).copy()


def parse(table):
    """Validate a study table (:class:`cosim.lab.StudyTable`) into a :class:`Study`.

    Raises
    ------
    StudyError
        A field is missing, unknown or out of range; the message names it and the range.
    """
    table.only(("robot", "step_s", "duration_s", "settle_s", "move", "controller",
                "observer", "akf", "noise", "disturbance"))
    robot = load_robot(table.text("robot", choices=("scara",)))
    dof = robot.dof
    step = _range(table, "step_s", 0.0, 0.01, low_open=True)

    move = table.sub("move")
    move.only(("start", "end", "duration_s", "elbow", "j3_m"))
    j3_low, j3_high = robot.position_min[2], robot.position_max[2]
    j3 = move.vector("j3_m", 2)
    for i, v in enumerate(j3):
        if not j3_low <= v <= j3_high:
            raise StudyError(f"move.j3_m[{i}] must be in [{j3_low:g}, {j3_high:g}] m "
                             f"(J3's range), got {v!r}")
    elbow = move.raw("elbow", 1)
    if elbow not in (1, -1) or isinstance(elbow, bool):
        raise StudyError(f"move.elbow must be 1 or -1, got {elbow!r}")
    move_time = _range(move, "duration_s", 0.0, 10.0, low_open=True)
    poses = [move.vector(key, 4) for key in ("start", "end")]
    joints = []
    for key, pose in zip(("start", "end"), poses):
        solution = inverse(robot, pose, elbow=elbow)
        if solution.out_of_reach:
            raise StudyError(f"move.{key} {list(pose)} is out of the SCARA's reach")
        q = solution.q.copy()
        q[2] = j3[0 if key == "start" else 1]
        if solution.joint_limit[[0, 1, 3]].any():
            raise StudyError(f"move.{key} {list(pose)} puts a joint outside its range")
        joints.append(q)
    duration = _range(table, "duration_s", move_time, 20.0)
    settle = _range(table, "settle_s", 0.0, duration, low_open=False)

    ctl = table.sub("controller")
    ctl.only(("kp", "kd"))
    obs = table.sub("observer")
    obs.only(("gain",))
    akf = table.sub("akf")
    akf.only(("augmented", "p0", "q0", "r0", "n_r", "n_q"))
    noise = table.sub("noise")
    noise.only(("seed", "position_std", "speed_std"))

    disturbances = []
    for path, item in table.items("disturbance"):
        d = type(table)(item, path)
        d.only(("name", "gain", "amplitude", "frequency", "phase", "offset"))
        disturbances.append((d.text("name"), Disturbance(
            gain=_range(d, "gain", -10.0, 10.0, default=0.0),
            amplitude=_range(d, "amplitude", 0.0, 100.0, default=0.0),
            frequency=_range(d, "frequency", 0.0, 1e3, default=0.0),
            phase=_range(d, "phase", -math.pi, math.pi, default=0.0),
            offset=_range(d, "offset", -100.0, 100.0, default=0.0))))
    if not disturbances:
        raise StudyError("disturbance must list at least one disturbance, got none")
    names = [name for name, _ in disturbances]
    if len(set(names)) != len(names):
        raise StudyError(f"disturbance names must differ, got {names}")

    return Study(
        robot=robot, step=step, duration=duration, settle=settle,
        poses=poses, start=joints[0], end=joints[1], move_time=move_time, elbow=elbow,
        kp=_per_joint(ctl, "kp", dof, 0.0, 1e6), kd=_per_joint(ctl, "kd", dof, 0.0, 1e6),
        gain=_per_joint(obs, "gain", dof, 0.0, 0.5 / step),
        augmented=akf.flag("augmented", True),
        p0=_range(akf, "p0", 0.0, 1e6, low_open=True),
        q0=_range(akf, "q0", 0.0, 1e6, low_open=True),
        r0=_range(akf, "r0", 0.0, 1e6, low_open=True),
        n_r=_range(akf, "n_r", 1.0, 1e12, low_open=True),
        n_q=_range(akf, "n_q", 1.0, 1e12, low_open=True),
        seed=noise.integer("seed", 0),
        position_std=_per_joint(noise, "position_std", dof, 0.0, 0.1, low_open=False),
        speed_std=_per_joint(noise, "speed_std", dof, 0.0, 10.0, low_open=False),
        disturbances=disturbances)


def references(study):
    """The quintic move and the hold after it at every sample: times (T,) and a
    :class:`controllers.Reference` of (T, dof) arrays."""
    robot = study.robot
    scale = joint_counts(robot, np.ones(robot.dof))
    move = quintic(joint_counts(robot, study.start), joint_counts(robot, study.end),
                   duration=study.move_time, rate_hz=1.0 / study.step)
    samples = int(round(study.duration / study.step)) + 1
    times = np.arange(samples) * study.step
    q = np.tile(study.end, (samples, 1))
    qd = np.zeros((samples, robot.dof))
    qdd = np.zeros((samples, robot.dof))
    n = min(samples, len(move.times))
    q[:n] = move.counts[:n] / scale
    qd[:n] = move.velocity[:n] / scale
    qdd[:n] = move.acceleration[:n] / scale
    return times, Reference(q, qd, qdd)


def controller(study, case):
    """The controller of one case (a key of :data:`CASES`)."""
    baseline = PDInverseDynamics(study.robot, kp=study.kp, kd=study.kd)
    if case == "without_dob":
        return baseline
    observer = DisturbanceObserver(baseline.arm, study.gain)
    kalman = None
    if case == "akf_dob":
        kalman = AdaptiveKalmanFilter.joints(study.robot.dof, study.step,
                                             augmented=study.augmented, P0=study.p0,
                                             Q0=study.q0, R0=study.r0, n_r=study.n_r,
                                             n_q=study.n_q)
    return DOBController(baseline, observer, kalman)


def simulate(study, disturbance, case, noise):
    """One run: the arm under ``disturbance`` with the controller of ``case``.

    Parameters
    ----------
    noise : tuple of numpy.ndarray, each shape (T, dof)
        The position and speed noise added to the measurements at every sample.

    Returns
    -------
    dict of numpy.ndarray
        ``t`` (T,), ``error`` (reference minus true position), ``truth`` (the plant's
        disturbance torque) and ``estimate`` (the observer's; zeros without one), each
        (T, dof); with the filter also its final ``R`` (dof,) and ``Q`` (2 dof,)
        diagonals.
    """
    times, ref = references(study)
    plant = TorquePlant(study.robot, disturbance=disturbance)
    plant.reset(study.start)
    law = controller(study, case)
    n_q, n_qd = noise
    law.reset(0.0, plant.q + n_q[0], plant.qd + n_qd[0])
    error = np.empty_like(ref.q)
    truth = np.empty_like(ref.q)
    estimate = np.zeros_like(ref.q)
    for k, t in enumerate(times):
        tau = law(t, plant.q + n_q[k], plant.qd + n_qd[k],
                  Reference(ref.q[k], ref.qd[k], ref.qdd[k]))
        error[k] = ref.q[k] - plant.q
        truth[k] = plant.disturbance(t, plant.qd)
        if case != "without_dob":
            estimate[k] = law.estimate
        plant.step(study.step, tau)
    run = {"t": times, "error": error, "truth": truth, "estimate": estimate}
    if case == "akf_dob":
        run["R"] = np.diag(law.kalman.R).copy()
        run["Q"] = np.diag(law.kalman.Q).copy()
    return run


def _noise(study, samples):
    rng = np.random.default_rng(study.seed)
    dof = study.robot.dof
    return (rng.standard_normal((samples, dof)) * study.position_std,
            rng.standard_normal((samples, dof)) * study.speed_std)


def _rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def _figures(runs, settle):
    """Error and estimate figures of one disturbance's three runs on one set of sensors."""
    out = {}
    for case, run in runs.items():
        figures = {"error_max": np.abs(run["error"]).max(axis=0).tolist(),
                   "error_rms": _rms(run["error"]).tolist()}
        if case != "without_dob":
            after = run["t"] >= settle
            miss = run["estimate"][after] - run["truth"][after]
            figures["estimate_error_max"] = np.abs(miss).max(axis=0).tolist()
            figures["estimate_error_rms"] = _rms(miss).tolist()
        if "R" in run:
            figures["final_R"] = run["R"].tolist()
            figures["final_Q"] = run["Q"].tolist()
        out[case] = figures
    base = out["without_dob"]
    for case in ("with_dob", "akf_dob"):
        out[case]["improvement_max"] = (np.array(base["error_max"])
                                        / np.array(out[case]["error_max"])).tolist()
        out[case]["improvement_rms"] = (np.array(base["error_rms"])
                                        / np.array(out[case]["error_rms"])).tolist()
    return out


def _peak(truth):
    """The signed value of largest magnitude of every column."""
    return truth[np.abs(truth).argmax(axis=0), np.arange(truth.shape[1])].tolist()


def _fmt(values, scale=1.0):
    return " / ".join(f"{v * scale:.3g}" for v in values)


#: The two sensor sets every case runs on: the noisy ones of the study, and exact ones
#: (the thesis's simulations, which state no noise).
SENSORS = {"sensor_noise": "noisy", "exact_sensors": "exact"}


def _markdown(study, results):
    robot = study.robot
    units = "/".join("mrad" if j.kind == "revolute" else "mm" for j in robot.joints)
    torque = "/".join("N m" if j.kind == "revolute" else "N" for j in robot.joints)
    lines = [
        "# Seed 002: disturbance observer and adaptive Kalman filter on the SCARA",
        "",
        f"Move (x, y, z m, yaw rad) {list(study.poses[0])} -> {list(study.poses[1])} in "
        f"{study.move_time:g} s (quintic), held to {study.duration:g} s; joints "
        f"{_fmt(study.start)} -> {_fmt(study.end)} (rad/rad/m/rad; J3 mapped to "
        f"{study.start[2]:g} -> {study.end[2]:g} m: the thesis's 0.3 m fall does not fit "
        f"the 0.24 m stroke). PD inverse dynamics Kp {_fmt(study.kp)}, Kd {_fmt(study.kd)};"
        f" observer gain L {_fmt(study.gain)} 1/s; AKF of Table 3.2 (P0 {study.p0:g} I, "
        f"Q0 {study.q0:g} I, R0 {study.r0:g} I, N_R {study.n_r:g}, N_Q {study.n_q:g}) "
        f"measuring q. Step {study.step * 1e3:g} ms. Noisy sensors (seed {study.seed}): "
        f"position {_fmt(study.position_std)}, speed {_fmt(study.speed_std)} (joint units, "
        f"1 sigma; assumed, the thesis states none); exact sensors as in the thesis.",
        "",
    ]
    for name, result in results.items():
        lines += [
            f"## Disturbance {name}",
            "",
            f"Tracking error J1/J2/J3/J4 ({units}); improvement = without DOB / with.",
            "",
            "| sensors | controller | max error | RMS error | improvement max "
            "| improvement RMS |",
            "|---|---|---|---|---|---|",
        ]
        for sensors, label_s in SENSORS.items():
            fig = result[sensors]
            for case, label in CASES.items():
                f = fig[case]
                better = (f"{_fmt(f['improvement_max'])} | {_fmt(f['improvement_rms'])}"
                          if "improvement_max" in f else "- | -")
                lines.append(f"| {label_s} | {label} | {_fmt(f['error_max'], 1e3)} | "
                             f"{_fmt(f['error_rms'], 1e3)} | {better} |")
        peak = PAPER["disturbance_peak"].get(name)
        lines += [
            "",
            f"Estimate minus true disturbance after {study.settle:g} s ({torque}); "
            f"the true disturbance peaks at {_fmt(result['truth_peak'])}"
            + (f" (the thesis's Fig. 4: {_fmt(peak['values'])})." if peak else "."),
            "",
            "| sensors | observer | max estimate error | RMS estimate error |",
            "|---|---|---|---|",
        ]
        for sensors, label_s in SENSORS.items():
            for case in ("with_dob", "akf_dob"):
                f = result[sensors][case]
                lines.append(f"| {label_s} | {CASES[case].lstrip('+ ')} | "
                             f"{_fmt(f['estimate_error_max'])} | "
                             f"{_fmt(f['estimate_error_rms'])} |")
        f = result["sensor_noise"]["akf_dob"]
        lines += ["", f"AKF at the end (noisy sensors): R {min(f['final_R']):.4g} to "
                      f"{max(f['final_R']):.4g}, Q {min(f['final_Q']):.4g} to "
                      f"{max(f['final_Q']):.4g} (from {study.r0:g} and {study.q0:g}).", ""]
    gain = controller(study, "akf_dob").kalman.steady_gain()[0, 0]
    lines += [
        "## Why the AKF does not help here",
        "",
        f"With R0 = {study.r0:g} I against a position noise of "
        f"{max(study.position_std):g} and windows of {study.n_r:g} samples, R and Q hardly "
        f"move in {study.duration:g} s, and the filter settles to the Riccati gain of its "
        f"initial covariances: it moves its position estimate by {gain:.3g} of the "
        f"innovation per sample, following the sensors with a time constant of "
        f"{study.step / gain * 1e3:.3g} ms (the observer's own, 1/L, is "
        f"{1e3 / max(study.gain):.3g} ms). The controller and the observer act on "
        f"a state that trusts the linear model; the disturbance reaches them late through "
        f"the innovations, and the loop oscillates (see the plots).",
        "",
    ]
    move = PAPER["joint_move"]
    lines += ["## Paper", "", f"- {PAPER['tracking']}.", f"- {PAPER['akf_dob']}.",
              f"- Its joints move by {_fmt(move['values'])} ({move['source']}); ours by "
              f"{_fmt(study.end - study.start)}, so its 0.5 w peaks differ from ours.",
              f"- Disturbance peaks read off {PAPER['source']}: "
              + "; ".join(f"{k}: {_fmt(v['values'])} at {v['at_s']:g} s"
                          for k, v in PAPER["disturbance_peak"].items()) + ".", ""]
    return "\n".join(lines)


def _slug(name):
    return "".join(c if c.isalnum() else "_" for c in name).strip("_")


def _plot(name, runs, output):
    """One figure of a disturbance: estimates against the truth, and tracking errors, per
    joint; ``runs`` holds the runs of every case by sensor set (:data:`SENSORS`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    noisy, exact = runs["sensor_noise"], runs["exact_sensors"]
    t = exact["without_dob"]["t"]
    dof = exact["without_dob"]["error"].shape[1]
    fig, axes = plt.subplots(dof, 2, figsize=(11, 2.2 * dof), sharex=True)
    for j in range(dof):
        ax = axes[j, 0]
        # The noisy DOB estimate is drawn behind and clipped to the other curves' range.
        shown = [exact["with_dob"]["truth"][:, j], exact["with_dob"]["estimate"][:, j],
                 noisy["akf_dob"]["estimate"][:, j]]
        ax.plot(t, noisy["with_dob"]["estimate"][:, j], color="0.8", lw=0.5,
                label="DOB, noisy sensors")
        ax.plot(t, shown[2], "C2", label="AKF + DOB, noisy sensors")
        ax.plot(t, shown[1], "C0", lw=2, label="DOB, exact sensors")
        ax.plot(t, shown[0], "k--", lw=1, label="true")
        low, high = min(c.min() for c in shown), max(c.max() for c in shown)
        margin = 0.1 * (high - low) or 0.1
        ax.set_ylim(low - margin, high + margin)
        ax.set_ylabel(f"J{j + 1} disturbance")
        ax = axes[j, 1]
        for sensors, style in (("exact_sensors", "--"), ("sensor_noise", "-")):
            for case, label in CASES.items():
                ax.plot(t, runs[sensors][case]["error"][:, j] * 1e3, style, lw=1,
                        label=f"{label}, {SENSORS[sensors]}")
        ax.set_ylabel(f"J{j + 1} error (m{'m' if j == 2 else 'rad'})")
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=6, ncol=2)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    fig.suptitle(f"seed 002, disturbance {name}: estimate against truth, tracking error")
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.06, hspace=0.15,
                        wspace=0.25)
    path = output / f"dob_{_slug(name)}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(study, output=None):
    """Run the study file ``study`` (:class:`cosim.lab.StudyTable`); plots into the folder
    ``output`` when given. Returns a :class:`cosim.lab.LabResult`."""
    study = parse(study)
    samples = int(round(study.duration / study.step)) + 1
    noise = {"sensor_noise": _noise(study, samples),
             "exact_sensors": (np.zeros((samples, study.robot.dof)),) * 2}
    results, plots = {}, []
    for name, disturbance in study.disturbances:
        runs = {sensors: {case: simulate(study, disturbance, case, noise[sensors])
                          for case in CASES} for sensors in SENSORS}
        results[name] = {sensors: _figures(runs[sensors], study.settle)
                         for sensors in SENSORS}
        results[name]["truth_peak"] = _peak(runs["exact_sensors"]["without_dob"]["truth"])
        if output is not None:
            plots.append(_plot(name, runs, output))
    figures = {case: {name: {sensors: r[sensors][case] for sensors in SENSORS}
                      for name, r in results.items()} for case in CASES}
    figures["truth_peak"] = {name: r["truth_peak"] for name, r in results.items()}
    figures["paper"] = PAPER
    return LabResult(name="dob", markdown=_markdown(study, results), figures=figures,
                     plots=plots)
