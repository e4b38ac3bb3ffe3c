"""``motion-ic lab ctc``: seed 001's computed torque vs PD vs PID on the SCARA.

Seed 001 (Performance estimation of computed torque control for surgical robot
application) steps the four joints of its SCARA from home to a final position and runs
for 50 s: the PD computed-torque law (PD-CTC, :class:`controllers.ctc.ComputedTorque`) in
four gain cases (its Table 3), then the best case against an independent-joint PD and PID
(:mod:`controllers.joint`; gains of its Table 4), scored by the steady-state error of each
joint and one RMS error (its Table 5).

Two plants, two columns of every table:

* ``torque``: the paper's own assumption, ideal joint-torque actuators
  (:class:`plant.torque.TorquePlant`); the computed-torque model is the plant's arm, exact.
* ``motor``: the same torque commands through the SCARA's DC motors and gears
  (:class:`plant.plant.Plant`), by the steady-state armature inverse of
  :class:`controllers.drive.TorqueToVoltage`, clipped to the motors' nominal voltage; the
  computed-torque model then includes the rotor inertia reflected through the gears.

Definitions (the paper states none): the steady-state error is ``|e|`` at the end of the
run; the RMS error is taken over every controller sample of the run and the four joints
together (rad and m mixed, as the paper's one number per controller mixes them). With an
exact model the CTC error obeys ``e'' + Kd e' + Kp e = 0`` exactly, so the ideal-torque
column is also checked against that equation's own solution (:func:`ideal_ctc_error`).
"""

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from controllers import Reference
from controllers.ctc import ComputedTorque
from controllers.drive import TorqueToVoltage
from controllers.joint import PD, PID
from description.robot import load_robot
from plant.arm import ArmModel
from plant.plant import Disturbance, Plant
from plant.torque import TorquePlant

from . import LabResult, StudyError
from .loop import simulate


__all__ = ["PAPER", "CtcStudy", "parse", "run", "ideal_ctc_error", "ideal_ctc_rms"]

#: Seed 001's own figures: Table 3 (the text's four CTC gain cases), Table 4 (the gains
#: as that table lists them) and Table 5 (CTC vs PD vs PID), steady-state errors J1..J4.
PAPER = {
    "table3": {
        "case1": {"kp": 360, "kd": 60, "rms": 0.1003,
                  "ss_error": [1.49e-5, 1.986e-5, 1.49e-5, 2.234e-5]},
        "case2": {"kp": 10, "kd": 2, "rms": 0.1959,
                  "ss_error": [8.326e-6, 1.110e-5, 8.326e-6, 1.249e-5]},
        "case3": {"kp": 10, "kd": 10, "rms": 0.2456,
                  "ss_error": [1.529e-5, 2.039e-5, 1.529e-5, 2.294e-5]},
        "case4": {"kp": 2, "kd": 10, "rms": 0.1704,
                  "ss_error": [1.388e-1, 1.851e-1, 1.851e-1, 1.388e-1]},
    },
    "table4": {
        "ctc": {"kp": [10, 10, 10, 10], "ki": [0, 0, 0, 0], "kd": [2, 2, 2, 2]},
        "pd": {"kp": [360, 360, 360, 360], "ki": [0, 0, 0, 0], "kd": [60, 60, 60, 60]},
        "pid": {"kp": [300, 200, 36, 30], "ki": [0.00561, 0.2206118, 0.058339, 0.05833],
                "kd": [4, 4, 6, 4]},
    },
    "table5": {
        "ctc": {"rms": 0.1003, "ss_error": [1.49e-5, 1.986e-5, 1.49e-5, 2.234e-5]},
        "pd": {"rms": 0.3534, "ss_error": [0.6549, 0.2639, 0.02222, 0.0]},
        "pid": {"rms": 0.2486, "ss_error": [4.971e-1, 2.291e-4, 5.504e-4, 7.090e-1]},
    },
    "rms_reduction": {"vs_pd": 0.7161, "vs_pid": 0.5965},
}

#: The plant columns, in table order, and how the report names them.
COLUMNS = {"torque": "ideal torque", "motor": "DC motors"}

_ROBOTS = ("scara",)
_MAX_SAMPLE_S = 0.01


@dataclass(frozen=True)
class Gains:
    """One controller's gains, each shape (dof,); ``ki`` is zero but for the PID."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray


@dataclass(frozen=True)
class CtcStudy:
    """A validated ``ctc`` study file.

    Attributes
    ----------
    robot : description.robot.Robot
    duration, step_time, sample : float
        Run length, time of the step, controller sample, s.
    start, final : numpy.ndarray, shape (dof,)
        The reference before and after the step (home, and home plus ``trajectory.step``),
        joint units.
    motor_substeps : int
        RK4 steps of the DC-motor plant per sample.
    payload, friction, motors : bool
        Plant options; ``motors`` adds the DC-motor column.
    disturbance : plant.plant.Disturbance or None
    cases : tuple of Gains
        The CTC gain cases (Table 3), case ``k`` at index ``k - 1``.
    table5_case, table4_case : int
        The case compared in Table 5 (the text's best), and the case with the gains that
        Table 4 lists for CTC.
    pd, pid : Gains
    """

    robot: object
    duration: float
    step_time: float
    sample: float
    start: np.ndarray
    final: np.ndarray
    motor_substeps: int
    payload: bool
    friction: bool
    motors: bool
    disturbance: object
    cases: tuple
    table5_case: int
    table4_case: int
    pd: Gains
    pid: Gains

    @property
    def columns(self):
        """The plant columns this study runs."""
        return ("torque", "motor") if self.motors else ("torque",)

    def reference(self, t):
        """The step reference at time ``t``: zero speed and acceleration throughout."""
        zero = np.zeros(self.robot.dof)
        return Reference(self.final if t >= self.step_time else self.start, zero, zero)


def _gain(table, key, dof, *, positive=False, default=...):
    """A gain: one number for every joint or an array of one per joint."""
    value = table.raw(key, default)
    name = table.name(key)
    if isinstance(value, list):
        values = table.vector(key, dof)
        names = [f"{name}[{i}]" for i in range(dof)]
    else:
        values = (table.check_number(value, name),) * dof
        names = [name] * dof
    for v, n in zip(values, names):
        if positive and not v > 0:
            raise StudyError(f"{n} must be > 0, got {v!r}")
        if not v >= 0:
            raise StudyError(f"{n} must be >= 0, got {v!r}")
    return np.array(values)


def _per_joint(table, key, dof):
    """A disturbance term: one number for every joint or one per joint, any sign."""
    value = table.raw(key, 0.0)
    if isinstance(value, list):
        return table.vector(key, dof)
    return table.check_number(value, table.name(key))


def _case(ctc, key, count):
    """1-based index of one of the ``count`` CTC cases."""
    value = ctc.raw(key)
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= count:
        raise StudyError(f"{ctc.name(key)} must be a case number 1 .. {count}, got {value!r}")
    return value


def parse(study):
    """Read and check every field of a ``ctc`` study file.

    Parameters
    ----------
    study : cosim.lab.StudyTable

    Returns
    -------
    CtcStudy

    Raises
    ------
    StudyError
        For a missing, unknown or out-of-range field; the message names it and its range.
    """
    study.only(("robot", "trajectory", "simulation", "plant", "ctc", "pd", "pid"))
    robot = load_robot(study.text("robot", choices=_ROBOTS))
    dof = robot.dof

    trajectory = study.sub("trajectory")
    trajectory.only(("duration_s", "step_time_s", "step"))
    duration = trajectory.number("duration_s", positive=True)
    step_time = trajectory.number("step_time_s", nonnegative=True)
    if not step_time < duration:
        raise StudyError(f"trajectory.step_time_s must be in 0 .. duration_s "
                         f"({duration:g} s), got {step_time!r}")
    start = robot.home
    final = start + np.array(trajectory.vector("step", dof))
    for k, joint in enumerate(robot.joints):
        if not joint.position_min <= final[k] <= joint.position_max:
            unit = "rad" if joint.kind == "revolute" else "m"
            raise StudyError(
                f"trajectory.step[{k}] takes {joint.name} from its home {start[k]:g} to "
                f"{final[k]:g} {unit}, outside its range {joint.position_min:g} .. "
                f"{joint.position_max:g} {unit}")

    simulation = study.sub("simulation")
    simulation.only(("sample_s", "motor_substeps"))
    sample = simulation.number("sample_s", positive=True)
    if not sample <= min(_MAX_SAMPLE_S, duration):
        raise StudyError(f"simulation.sample_s must be in (0, {min(_MAX_SAMPLE_S, duration):g}]"
                         f" s, got {sample!r}")
    substeps = simulation.raw("motor_substeps", 1)
    armature = min(j.motor.electrical_time_constant for j in robot.joints)
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1 \
            or sample / substeps > armature:
        raise StudyError(
            f"simulation.motor_substeps must be an integer >= "
            f"{math.ceil(sample / armature)}, so that the DC-motor plant's RK4 step "
            f"sample_s / motor_substeps is at most the armature time constant L/R = "
            f"{armature * 1e3:.3g} ms, got {substeps!r}")

    plant = study.sub("plant", {})
    plant.only(("payload", "friction", "motors", "disturbance"))
    disturbance = None
    if plant.has("disturbance"):
        d = plant.sub("disturbance")
        fields = ("gain", "amplitude", "frequency", "phase", "offset")
        d.only(fields)
        disturbance = Disturbance(**{f: _per_joint(d, f, dof) for f in fields})

    ctc = study.sub("ctc")
    ctc.only(("case", "table5_case", "table4_case"))
    cases = []
    for path, item in ctc.items("case"):
        case = type(study)(item, path)
        case.only(("kp", "kd"))
        cases.append(Gains(kp=_gain(case, "kp", dof, positive=True),
                           kd=_gain(case, "kd", dof, positive=True), ki=np.zeros(dof)))
    if not cases:
        raise StudyError("ctc.case must list at least one gain case")

    pd = study.sub("pd")
    pd.only(("kp", "kd"))
    pid = study.sub("pid")
    pid.only(("kp", "ki", "kd"))
    return CtcStudy(
        robot=robot, duration=duration, step_time=step_time, sample=sample,
        start=start, final=final, motor_substeps=substeps,
        payload=plant.flag("payload", False), friction=plant.flag("friction", False),
        motors=plant.flag("motors", True), disturbance=disturbance, cases=tuple(cases),
        table5_case=_case(ctc, "table5_case", len(cases)),
        table4_case=_case(ctc, "table4_case", len(cases)),
        pd=Gains(kp=_gain(pd, "kp", dof), kd=_gain(pd, "kd", dof), ki=np.zeros(dof)),
        pid=Gains(kp=_gain(pid, "kp", dof), kd=_gain(pid, "kd", dof),
                  ki=_gain(pid, "ki", dof)))


# ---------------------------------------------------------------------------- theory

def ideal_ctc_error(kp, kd, e0, ed0, t):
    """The solution of ``e'' + kd e' + kp e = 0`` from ``e(0) = e0, e'(0) = ed0``.

    Parameters
    ----------
    kp, kd : float
    e0, ed0 : float
    t : array_like
        Times, s, >= 0.

    Returns
    -------
    numpy.ndarray
        ``e(t)``, the shape of ``t``.
    """
    a = np.array([[0.0, 1.0], [-kp, -kd]])
    z0 = np.array([e0, ed0])
    return np.array([(expm(a * s) @ z0)[0] for s in np.ravel(t)]).reshape(np.shape(t))


def ideal_ctc_rms(kp, kd, steps, horizon, duration):
    """The RMS error of an exact CTC after a step, from the error equation alone.

    ``sqrt(sum_k steps_k^2 W_k / (dof duration))``, with ``W_k = integral_0^horizon x^2``
    of joint k's unit solution ``x(0) = 1, x'(0) = 0``: the (1, 1) entry of the
    finite-horizon Gramian ``P - e^(A s) P e^(A' s)``, where ``P`` solves
    ``A P + P A' = -z0 z0'``, ``P_11 = (kp + kd^2) / (2 kd kp)``, ``P_12 = -1/2``,
    ``P_22 = kp / (2 kd)``. The mean over a run's samples tends to this integral mean as
    the sample shrinks.

    Parameters
    ----------
    kp, kd : float or array_like
        Gains, one for every joint or one per joint (kp > 0, kd > 0).
    steps : array_like, shape (dof,)
        Step of every joint, joint units.
    horizon : float
        Time from the step to the end of the run, s.
    duration : float
        The whole run, s (the RMS is over all of it; before the step the error is zero).
    """
    steps = np.asarray(steps, dtype=float)
    kp = np.broadcast_to(np.asarray(kp, dtype=float), steps.shape)
    kd = np.broadcast_to(np.asarray(kd, dtype=float), steps.shape)
    total = 0.0
    for step, p_gain, d_gain in zip(steps, kp, kd):
        a = np.array([[0.0, 1.0], [-p_gain, -d_gain]])
        p = np.array([[(p_gain + d_gain ** 2) / (2 * d_gain * p_gain), -0.5],
                      [-0.5, p_gain / (2 * d_gain)]])
        phi = expm(a * horizon)
        total += step ** 2 * (p - phi @ p @ phi.T)[0, 0]
    return float(math.sqrt(total / (steps.size * duration)))


# ---------------------------------------------------------------------------- runs

def _controller(s, name, column):
    """A fresh controller ``name`` (``ctc_caseK``, ``pd``, ``pid``) for a plant column."""
    if name.startswith("ctc_case"):
        gains = s.cases[int(name[len("ctc_case"):]) - 1]
        model = ArmModel(s.robot, payload=s.payload, armature=column == "motor")
        controller = ComputedTorque(model, gains.kp, gains.kd)
    elif name == "pd":
        controller = PD(s.pd.kp, s.pd.kd, dof=s.robot.dof)
    else:
        controller = PID(s.pid.kp, s.pid.ki, s.pid.kd, dof=s.robot.dof)
    return controller if column == "torque" else TorqueToVoltage(controller, s.robot)


def _simulate(s, name, column):
    controller = _controller(s, name, column)
    if column == "torque":
        plant = TorquePlant(s.robot, payload=s.payload, friction=s.friction,
                            disturbance=s.disturbance)
        substeps = 1
    else:
        plant = Plant(s.robot, payload=s.payload, friction=s.friction,
                      disturbance=s.disturbance)
        plant.warm_up()
        substeps = s.motor_substeps
    plant.reset(s.start)
    return simulate(plant, controller, s.reference, duration=s.duration, sample=s.sample,
                    substeps=substeps)


def _figures(trace, column, limit):
    out = {"ss_error": np.abs(trace.final_error).tolist(), "rms": trace.rms,
           "rms_joint": trace.rms_per_joint.tolist(),
           "final_q": trace.q[-1].tolist(),
           "peak_torque": np.abs(trace.torque).max(axis=0).tolist()}
    if column == "motor":
        clipped = np.abs(trace.command) >= limit * (1 - 1e-12)
        out["voltage_limited_fraction"] = clipped.mean(axis=0).tolist()
        out["peak_current_A"] = np.abs(trace.current).max(axis=0).tolist()
    return out


# ---------------------------------------------------------------------------- report

def _g(x):
    return f"{x:.4g}"


def _gain_text(values):
    values = np.asarray(values)
    return _g(values[0]) if np.all(values == values[0]) else " / ".join(_g(v) for v in values)


def _row(label, what, ss, rms):
    return f"| {label} | {what} | " + " | ".join(_g(e) for e in ss) + f" | {_g(rms)} |"


def _table_head(s, first):
    names = " | ".join(f"SS {j.name}" for j in s.robot.joints)
    return [f"| {first} | source | {names} | RMS |",
            "|" + "---|" * (3 + s.robot.dof)]


def _markdown(s, figures, ideal, plots):
    dof = s.robot.dof
    units = ["rad" if j.kind == "revolute" else "m" for j in s.robot.joints]
    step = s.final - s.start
    cols = s.columns
    lines = [
        "## Seed 001: computed torque (PD-CTC) vs PD vs PID on the SCARA",
        "",
        f"Step at t = {s.step_time:g} s from home "
        f"({', '.join(f'{v:g} {u}' for v, u in zip(s.start, units))}) by "
        f"({', '.join(f'{v:+g} {u}' for v, u in zip(step, units))}), run for "
        f"{s.duration:g} s; controller sample {s.sample * 1e3:g} ms (ideal-torque plant: one "
        f"RK4 step per sample; DC motors: {s.motor_substeps} RK4 steps per sample). "
        f"SS = |e| at t = {s.duration:g} s (rad, or m for J3); RMS over every sample and "
        f"the {dof} joints together. Plant: payload {'on' if s.payload else 'off'}, friction "
        f"{'on' if s.friction else 'off'}, disturbance "
        f"{'on' if s.disturbance is not None else 'off'}.",
        "",
        "### Table 3: CTC gain cases",
        "",
    ]
    lines += _table_head(s, "case (Kp, Kd)")
    for k, gains in enumerate(s.cases, start=1):
        name = f"ctc_case{k}"
        label = f"{k} ({_gain_text(gains.kp)}, {_gain_text(gains.kd)})"
        paper = PAPER["table3"].get(f"case{k}")
        if paper is not None and np.all(gains.kp == paper["kp"]) \
                and np.all(gains.kd == paper["kd"]):
            lines.append(_row(label, "paper", paper["ss_error"], paper["rms"]))
        lines.append(_row(label, "error equation", ideal[name]["ss_error"],
                          ideal[name]["rms"]))
        for column in cols:
            f = figures[name][column]
            lines.append(_row(label, COLUMNS[column], f["ss_error"], f["rms"]))
    lines += ["", "### Table 5: CTC vs PD vs PID", ""]
    lines += _table_head(s, "controller")
    rows = [("ctc", f"CTC (case {s.table5_case}, the text's)", "ctc"),
            (f"ctc_case{s.table4_case}", f"CTC at Table 4's gains (case {s.table4_case})",
             None),
            ("pd", "PD", "pd"), ("pid", "PID", "pid")]
    for name, label, paper_key in rows:
        if paper_key is not None:
            paper = PAPER["table5"][paper_key]
            lines.append(_row(label, "paper", paper["ss_error"], paper["rms"]))
        for column in cols:
            f = figures[name][column]
            lines.append(_row(label, COLUMNS[column], f["ss_error"], f["rms"]))
    lines.append("")
    for column in cols:
        r = figures["ranking"][column]
        lines.append(
            f"- {COLUMNS[column]}: CTC's RMS is {100 * r['vs_pd']:.1f} % below PD's and "
            f"{100 * r['vs_pid']:.1f} % below PID's (paper: "
            f"{100 * PAPER['rms_reduction']['vs_pd']:.2f} % and "
            f"{100 * PAPER['rms_reduction']['vs_pid']:.2f} %); order, best first: "
            f"{', '.join(r['order'])}.")
    lines += ["", "### Gains", "",
              "| controller | Kp | Ki | Kd | paper's Table 4 |", "|---|---|---|---|---|"]
    t4 = PAPER["table4"]
    lines.append(f"| CTC (case {s.table5_case}) | {_gain_text(figures['ctc']['kp'])} | 0 | "
                 f"{_gain_text(figures['ctc']['kd'])} | Kp {_gain_text(t4['ctc']['kp'])}, "
                 f"Kd {_gain_text(t4['ctc']['kd'])} |")
    for name, label in (("pd", "PD"), ("pid", "PID")):
        g = getattr(s, name)
        lines.append(f"| {label} | {_gain_text(g.kp)} | {_gain_text(g.ki)} | "
                     f"{_gain_text(g.kd)} | Kp {_gain_text(t4[name]['kp'])}, Ki "
                     f"{_gain_text(t4[name]['ki'])}, Kd {_gain_text(t4[name]['kd'])} |")
    lines += ["", "### Notes", ""] + [f"- {note}" for note in _notes(s, figures)]
    if plots:
        lines += ["", "Plots: " + ", ".join(p.name for p in plots)]
    return "\n".join(lines) + "\n"


def _notes(s, figures):
    robot = s.robot
    weight = -ArmModel(robot, payload=s.payload).gravity(s.final)
    vertical = [k for k, j in enumerate(robot.joints) if abs(weight[k]) > 0]
    notes = [
        "Seed 001's text and Table 3 give CTC case 1 as Kp 360, Kd 60, and Table 5 scores "
        "that case as CTC; its Table 4 lists Kp 10, Kd 2 for CTC (case 2's gains) and Kp "
        "360, Kd 60 for PD. The text is followed; CTC at Table 4's gains is the "
        f"case-{s.table4_case} row.",
        "The paper gives neither its home nor its final position (they are only in its "
        "figures), so its absolute errors are not comparable with ours; its orders and "
        "ratios are. The built-in step sizes are in the ratio 1 : 4/3 : 1 : 3/2 of every "
        "joint's steady-state error in the paper's cases 1-3 (for an exact CTC the error "
        "is linear in the step), scaled to keep J3 inside its 0.24 m stroke.",
        "'error equation' rows: ``e'' + Kd e' + Kp e = 0`` solved for the step, what an "
        "exact CTC must give; "
        + ("the ideal-torque rows match it to the sample's zero-order hold. "
           if not s.friction and s.disturbance is None else
           "the plant's friction and disturbance, which the CTC's model leaves out, "
           "move the ideal-torque rows away from it. ")
        + "Where the equation's residual is below 1e-12 the simulated steady-state "
        "errors are float rounding. The paper's steady-state errors of about 1e-5 for its "
        "cases 1-3 compare with the equation's largest residual per case of " + ", ".join(
            f"case {k} {_g(max(figures[f'ctc_case{k}']['error_equation']['ss_error']))}"
            for k in range(1, min(len(s.cases), 3) + 1)) + ".",
    ]
    for k in vertical:
        j = robot.joints[k]
        for name, label in (("pd", "PD"), ("pid", "PID")):
            g = getattr(s, name)
            sag = abs(weight[k]) / g.kp[k] if g.kp[k] > 0 else math.inf
            text = (f"{label} on {j.name} (vertical) holds the {abs(weight[k]):.3g} N weight "
                    f"only with an error weight/Kp = {sag:.3g} m")
            if g.ki[k] > 0:
                text += (f"; its integral (Ki {g.ki[k]:.3g}) removes that at the pace Ki/Kp "
                         f"= {g.ki[k] / g.kp[k]:.2g} /s, a time constant of "
                         f"{g.kp[k] / g.ki[k]:.3g} s against a {s.duration:g} s run")
                share = [np.asarray(figures[name][c]["rms_joint"]) ** 2 for c in s.columns]
                text += (f"; {j.name} makes up " + " and ".join(
                    f"{100 * sq[k] / sq.sum():.3g} %" for sq in share)
                    + f" of PID's mean square error ({', '.join(map(COLUMNS.get, s.columns))})")
                if all(figures["pid"][c]["rms"] > figures["pd"][c]["rms"] for c in s.columns):
                    text += ", which puts PID behind PD here (the paper has it ahead)"
            elif name == "pd":
                text += f" (paper's PD: {PAPER['table5']['pd']['ss_error'][k]:g} m)"
            for column in s.columns:
                q = figures[name][column]["final_q"][k]
                if not j.position_min <= q <= j.position_max:
                    text += (f"; at the end it stands at {q:.3g} m ({COLUMNS[column]}), "
                             f"outside the {j.position_min:g} .. {j.position_max:g} m stroke "
                             "(the plant has no end stops)")
                    break
            notes.append(text + ".")
    level = [j.name for k, j in enumerate(robot.joints) if k not in vertical]
    if not s.friction and s.disturbance is None:
        table5 = PAPER["table5"]
        notes.append(
            f"{', '.join(level)} carry no weight, and this plant has no friction and no "
            "disturbance: there a PD's or PID's only equilibrium is e = 0 "
            "(the error the SS columns approach). The paper's PD and PID steady-state errors on "
            f"{', '.join(level)} (PD " + ", ".join(
                _g(table5["pd"]["ss_error"][k]) for k in range(robot.dof) if k not in vertical)
            + "; PID " + ", ".join(
                _g(table5["pid"]["ss_error"][k]) for k in range(robot.dof)
                if k not in vertical)
            + ") would need a load on those joints that its model does not have, or runs "
            "that had not settled.")
    slowest, integral = [], []
    for g in s.cases:
        # The slow root of s^2 + Kd s + Kp sets how long a case takes; the integral of the
        # squared unit error sets its RMS (see ideal_ctc_rms).
        slowest.append(max(1 / min(-np.roots([1.0, kd, kp]).real)
                           for kp, kd in zip(g.kp, g.kd)))
        integral.append(max((kp + kd ** 2) / (2 * kd * kp) for kp, kd in zip(g.kp, g.kd)))
    notes.append(
        "CTC cases, slowest error mode (time constant of the slow root of s^2 + Kd s + Kp) "
        "and integral of the squared unit-step error (Kp + Kd^2) / (2 Kd Kp): " + "; ".join(
            f"case {k} {tau:.3g} s, {w:.3g} s" for k, (tau, w)
            in enumerate(zip(slowest, integral), start=1))
        + ". The RMS error of an exact CTC grows with that integral. The paper's case 4 "
        "(Kp 2, Kd 10) 'does not reach its desired trajectory' in 50 s (SS 0.14-0.19) yet "
        "scores a lower RMS than its cases 2 and 3, which the error equation does not allow "
        "for a step response.")
    if "motor" in s.columns:
        limited = {name: max(figures[name]["motor"]["voltage_limited_fraction"])
                   for name in ("ctc", "pd", "pid")}
        peaks = {name: max(figures[name]["motor"]["peak_current_A"])
                 for name in ("ctc", "pd", "pid")}
        nominal = max(j.motor.nominal_current for j in robot.joints)
        names = [f"ctc_case{k}" for k in range(1, len(s.cases) + 1)] + ["pd", "pid"]
        spread = max(abs(figures[n]["motor"]["rms"] / figures[n]["torque"]["rms"] - 1)
                     for n in names)
        notes.append(
            "DC motors: the CTC model there includes the rotor inertia reflected through "
            "the gears (Jm n^2, e.g. " + ", ".join(
                f"{j.name} {j.motor.rotor_inertia * j.transmission ** 2:.3g}"
                for j in robot.joints) + " kg m^2 or kg), which the PD and PID gains "
            "now also have to move. Share of samples with a voltage at its limit "
            "(worst joint): " + ", ".join(f"{n.upper()} {100 * v:.2g} %"
                                           for n, v in limited.items())
            + "; peak armature current: " + ", ".join(f"{n.upper()} {v:.3g} A"
                                                    for n, v in peaks.items())
            + f", against the motors' {nominal:g} A nominal (no current limit is "
            "modelled, only the voltage). The RMS errors on the DC motors differ from the "
            "ideal torque's by at most " + f"{100 * spread:.2g} % over all controllers"
            + (": the drives deliver the torque asked for, but for the few samples at the "
               "voltage limit and the current's lag of L/R = "
               f"{min(j.motor.electrical_time_constant for j in robot.joints) * 1e3:.3g} ms"
               + (" (the plant's friction is not compensated)" if s.friction else "")
               + "." if spread < 0.1 else "."))
    return notes


def _plots(s, traces, output):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    units = ["rad" if j.kind == "revolute" else "m" for j in s.robot.joints]
    groups = {"ctc_pd_pid": ("ctc", "pd", "pid"),
              "ctc_cases": tuple(f"ctc_case{k}" for k in range(1, len(s.cases) + 1))}
    for column in s.columns:
        for group, names in groups.items():
            fig, axes = plt.subplots(s.robot.dof, 1, figsize=(8, 1.9 * s.robot.dof + 0.6),
                                     sharex=True, squeeze=False)
            for name in names:
                trace = traces[name][column]
                for k, ax in enumerate(axes[:, 0]):
                    ax.plot(trace.t, trace.error[:, k], lw=1, label=name)
            for k, ax in enumerate(axes[:, 0]):
                ax.set_ylabel(f"e {s.robot.joints[k].name}, {units[k]}")
                ax.grid(alpha=0.3)
            axes[0, 0].set_title(f"seed 001, {COLUMNS[column]}: joint errors")
            axes[0, 0].legend(loc="upper right", fontsize=8)
            axes[-1, 0].set_xlabel("time, s")
            fig.tight_layout()
            path = output / f"{group}_{column}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)
    return written


def run(study, output=None):
    """Run the study: every CTC case, PD and PID on every plant column.

    Parameters
    ----------
    study : cosim.lab.StudyTable
        The parsed study file (see ``cosim/lab/studies/ctc.toml``).
    output : pathlib.Path or None
        Folder for the plots.

    Returns
    -------
    cosim.lab.LabResult
        Figures: ``ctc_case1`` ... (Table 3), ``ctc`` (the case Table 5 compares), ``pd``,
        ``pid``, each with its gains and, per plant column, the steady-state errors, RMS
        (also per joint), final position and peak torque (and, on the DC motors, the share
        of samples at the voltage limit and the peak current); ``ranking`` per column;
        ``study`` (the inputs as run) and ``paper`` (:data:`PAPER`).
    """
    s = parse(study)
    began = time.perf_counter()
    names = [f"ctc_case{k}" for k in range(1, len(s.cases) + 1)] + ["pd", "pid"]
    traces = {name: {column: _simulate(s, name, column) for column in s.columns}
              for name in names}
    limit = np.array([j.motor.nominal_voltage for j in s.robot.joints])
    figures = {}
    ideal = {}
    step = s.final - s.start
    horizon = s.duration - s.step_time
    for name in names:
        gains = s.cases[int(name[8:]) - 1] if name.startswith("ctc_case") else \
            getattr(s, name)
        figures[name] = {"kp": gains.kp.tolist(), "ki": gains.ki.tolist(),
                         "kd": gains.kd.tolist(),
                         **{c: _figures(traces[name][c], c, limit) for c in s.columns}}
        if name.startswith("ctc_case"):
            ss = [abs(step[k] * float(ideal_ctc_error(gains.kp[k], gains.kd[k], 1.0, 0.0,
                                                      horizon)))
                  for k in range(s.robot.dof)]
            ideal[name] = {"ss_error": ss,
                           "rms": ideal_ctc_rms(gains.kp, gains.kd, step, horizon,
                                                s.duration)}
            figures[name]["error_equation"] = ideal[name]
    best = f"ctc_case{s.table5_case}"
    figures["ctc"] = {"case": s.table5_case, **figures[best]}
    traces["ctc"] = traces[best]
    figures["ranking"] = {}
    for column in s.columns:
        rms = {n: figures[n][column]["rms"] for n in ("ctc", "pd", "pid")}
        figures["ranking"][column] = {
            "vs_pd": 1 - rms["ctc"] / rms["pd"], "vs_pid": 1 - rms["ctc"] / rms["pid"],
            "order": sorted(rms, key=rms.get)}
    figures["study"] = {
        "robot": s.robot.name, "duration_s": s.duration, "step_time_s": s.step_time,
        "sample_s": s.sample, "motor_substeps": s.motor_substeps,
        "start": s.start.tolist(), "final": s.final.tolist(), "columns": list(s.columns),
        "table5_case": s.table5_case, "table4_case": s.table4_case,
        "wall_s": time.perf_counter() - began}
    figures["paper"] = PAPER
    plots = _plots(s, traces, output) if output is not None else []
    return LabResult(name="ctc", markdown=_markdown(s, figures, ideal, plots),
                     figures=figures, plots=plots)
