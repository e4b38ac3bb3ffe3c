"""``motion-ic tune``: the loop gains of a robot from its motors, gears and arm, checked in
closed loop on the float plant.

:func:`reference.tuning.tune` derives the gains from a linear model; it takes the arm's
inertia from here (:func:`joint_inertia`, from the rigid-body model of :mod:`plant.arm`).
:func:`verify` runs the rounded gains on the whole plant (friction, gravity, coupling, the
PWM's dead band) with the float cascade, a small step and then a ramp on every axis at
once, and measures what the tuner predicted: the 10-90 % rise time and the ramp's lag.
"""

from dataclasses import dataclass

import numpy as np

from description.plan import ICPlan
from description.robot import load_robot
from firmware_model import planner
from firmware_model.scenarios import AxisGains, Scenario, ScenarioOptions, StepSpec
from reference import tuning

from .leads import GRID_POINTS, feedforward_leads, joint_inertia


__all__ = ["GRID_POINTS", "joint_inertia", "feedforward_leads", "tune_robot", "AxisCheck",
           "verify", "single_axis_step", "saturated_ticks"]

def tune_robot(robot, *, current_loop=False, clk_freq=None, **kwargs):
    """:func:`reference.tuning.tune` for a robot (a name or a Robot) and its IC.

    ``kwargs`` go to :func:`reference.tuning.tune` (``bandwidth_hz``, ``phase_margin_deg``,
    ``position_factor``, ``current_bandwidth_hz``); the current's full scale is that of
    ``motion-ic run`` (:class:`cosim.run.RunOptions`).
    """
    from cosim.run import RunOptions

    robot = load_robot(robot) if isinstance(robot, str) else robot
    options = RunOptions() if clk_freq is None else RunOptions(clk_freq=clk_freq)
    plan = ICPlan.build(robot=robot, current_loop=current_loop, clk_freq=options.clk_freq)
    return tuning.tune(robot, plan, joint_inertia(robot),
                       current_full_scale=options.current_full_scale, **kwargs)


@dataclass(frozen=True)
class AxisCheck:
    """Prediction against the float closed loop for one axis.

    Attributes
    ----------
    name : str
    rise_time_s, simulated_rise_time_s : float
        10-90 % rise time of the :data:`reference.tuning.STEP_SIZE` step.
    ramp_speed : float
        Speed of the ramp, joint units/s.
    lag, simulated_lag : float
        Lag at the end of the ramp, joint units: predicted (the discrete model) and
        simulated.
    """

    name: str
    rise_time_s: float
    simulated_rise_time_s: float
    ramp_speed: float
    lag: float
    simulated_lag: float


def verify(tuned, *, settle=0.3, step_s=0.25, ramp_s=0.3, ramp_fraction=0.1):
    """Run ``tuned`` (a :class:`reference.tuning.Tuning`) with the float cascade on the
    robot's plant: hold ``settle`` s (and 20 ms more) at home, a step of :data:`reference.tuning.STEP_SIZE`
    on every axis, ``step_s`` s later a ramp at ``ramp_fraction`` of each joint's no-load
    speed for ``ramp_s`` s.

    Returns
    -------
    tuple of AxisCheck
    """
    from cosim.outputs import rise_times
    from cosim.run import RunOptions, run_scenario

    robot = load_robot(tuned.robot)
    rate = tuned.position_hz
    cpu = np.array([j.counts_per_joint_unit for j in robot.joints])
    home = planner.joint_counts(robot, robot.home)
    step = np.array([a.step for a in tuned.axes]) * cpu
    speed = np.array([ramp_fraction * a.plant.no_load_speed / a.plant.transmission
                      for a in tuned.axes])
    ticks = int(round(ramp_s * rate))
    # The settling holds the first command: the step comes after a short hold at home.
    before = planner.hold(home, duration=0.02, rate_hz=rate)
    held = planner.hold(home + step, duration=step_s, rate_hz=rate)
    ramp = home + step + np.outer(np.arange(1, ticks + 1) / rate, speed * cpu)
    trajectory = before.then(held).then(planner.JointTrajectory(
        times=np.arange(ticks) / rate, counts=ramp, rate_hz=rate))
    gains = tuple(AxisGains(**a.gains) for a in tuned.axes)
    scenario = Scenario(
        name="tune-check", robot=tuned.robot, duration=trajectory.duration,
        trajectory=StepSpec(start_deg=(0.0,) * robot.dof, amplitude_deg=(0.0,) * robot.dof,
                            period_s=1.0),
        gains=gains, options=ScenarioOptions(current_loop=tuned.current_loop))
    result = run_scenario(scenario, RunOptions(controller="float", settle=settle,
                                               progress=False),
                          trajectory=trajectory)
    a = result.trace.arrays()
    t, cmd, pos = a["t"], a["cmd"], a["pos"]
    # The step is the first change of the command; the ramp starts after step_s.
    first = int(np.flatnonzero(t >= 0)[0]) + len(before.counts)
    stop = first + len(held.counts)
    out = []
    for n, axis in enumerate(tuned.axes):
        rise = rise_times(t[first - 1:stop], cmd[first - 1:stop, n], pos[first - 1:stop, n])
        # The error the position loop saw: a row holds the position of its tick beside the
        # command of the tick before, and the loop took the next one.
        k = np.clip(np.rint(t[-8:] * rate).astype(int) + 1, 0, len(trajectory.counts) - 1)
        lag_counts = float(np.mean(np.rint(trajectory.counts[k, n]) - pos[-8:, n]))
        predicted_lag = axis.tracking_lag * speed[n] / axis.tracking_speed
        out.append(AxisCheck(name=axis.name, rise_time_s=axis.rise_time_s,
                             simulated_rise_time_s=rise[0] if rise else float("nan"),
                             ramp_speed=float(speed[n]), lag=predicted_lag,
                             simulated_lag=lag_counts / cpu[n]))
    return tuple(out)


def single_axis_step(axis, plan, *, duration=0.25, substeps=4):
    """Step response of one axis alone (no friction but the viscous, no gravity, no
    coupling, no dead band): its :class:`reference.tuning.AxisPlant` integrated with RK4
    in SI units, driven by :class:`reference.float_controller.FloatCascade` at the IC's
    speed and position ticks, the duty taken at every PWM carrier bottom. An independent
    check of the tuner's discrete model (voltage-mode axes).

    Parameters
    ----------
    axis : reference.tuning.AxisTuning
    plan : description.plan.ICPlan
    duration : float
        s of simulation.
    substeps : int
        RK4 steps per PWM period.

    Returns
    -------
    (times, positions) : tuple of numpy.ndarray
        At every speed tick: s, and the position in counts.
    """
    from reference.float_controller import FloatCascade

    p = axis.plant
    g = axis.gains
    cascade = FloatCascade(plan.axis, g["kp_pos"], g["kp_spd"], g["ki_spd"])
    ts, tpwm = 1.0 / plan.timer.speed_hz, 1.0 / plan.axis.pwm.freq_actual
    volts = p.dc_link_voltage / plan.axis.pwm.duty_max
    scale = p.counts_per_rad
    target = axis.step * p.counts_per_rad * p.transmission

    def rates(x, v):
        i, w = x[0], x[1]
        return np.array([(v - p.resistance * i - p.back_emf_constant * w) / p.inductance,
                         (p.torque_constant * i - p.damping * w) / p.inertia, w])

    def advance(x, v, dt):
        h = dt / substeps
        for _ in range(substeps):
            k1 = rates(x, v)
            k2 = rates(x + h / 2 * k1, v)
            k3 = rates(x + h / 2 * k2, v)
            k4 = rates(x + h * k3, v)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    x = np.zeros(3)
    t, duty, applied = 0.0, 0.0, 0.0
    ticks = int(duration / ts)
    next_pwm = 0.0
    times, positions = [], []
    for k in range(ticks):
        tick = k * ts
        while next_pwm <= tick:     # carrier bottoms before this tick
            x = advance(x, applied * volts, next_pwm - t)
            t, applied = next_pwm, duty
            next_pwm += tpwm
        x = advance(x, applied * volts, tick - t)
        t = tick
        position = x[2] * scale
        times.append(tick)
        positions.append(position)
        if k % plan.timer.pos_ratio == 0:
            cascade.pos_tick(position, target)
        duty = cascade.speed_tick(position)
    return np.array(times), np.array(positions)


def saturated_ticks(trace, trajectory, duty_max):
    """Position ticks of a run whose duty was clipped (the speed loop's output at
    ``+/- duty_max``: its ``spd_sat``), per joint, in all and outside the command's
    accelerations.

    Parameters
    ----------
    trace : cosim.outputs.Trace
    trajectory : firmware_model.planner.JointTrajectory
        The commands of the run; where it has no acceleration (a Cartesian path) every
        moving tick counts as outside.
    duty_max : int
        The PWM's largest duty, counts.

    Returns
    -------
    dict of str to dict
        ``{joint: {"ticks", "outside_accelerations"}}``, over the motion (``t >= 0``).
    """
    a = trace.arrays()
    keep = a["t"] >= 0
    k = np.clip(np.rint(a["t"][keep] * trajectory.rate_hz).astype(int), 0,
                len(trajectory.counts) - 1)
    if trajectory.acceleration is not None:
        accelerating = trajectory.acceleration[k] != 0
    else:
        accelerating = np.zeros((len(k), trajectory.dof), bool)
    sat = np.abs(a["duty"][keep]) >= duty_max
    return {j.name: {"ticks": int(sat[:, n].sum()),
                     "outside_accelerations": int((sat[:, n] & ~accelerating[:, n]).sum())}
            for n, j in enumerate(trace.robot.joints)}
