"""The tuner against its loop model evaluated independently, its register units, its
refusals, and the robot files' default gains."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from description.formats import GAIN_FORMAT
from description.plan import ICPlan
from description.robot import RobotConfigError, load_robot
from firmware_model.scenarios import (SEED_KP_POS, SEED_SPEED_PI, ScenarioError,
                                      builtin_scenarios, scenario_from_table)
from reference import tuning


#: Joint-side inertias of the SCARA, kg m^2 / kg: the largest diagonal of its joint-space
#: inertia over the workspace (what ``cosim.tune.joint_inertia`` computes; the test of the
#: command checks that the two agree).
SCARA_INERTIA = (3.88455, 2.4605, 0.8, 0.567)


@pytest.fixture(scope="module")
def scara():
    robot = load_robot("scara")
    plan = ICPlan.build(robot=robot)
    return robot, plan, tuning.tune(robot, plan, SCARA_INERTIA)


def pulse_response(p, plan, ticks):
    """Speed estimate (counts per period) at ticks 0..ticks-1 after one duty count held
    over the first period, from the motor's ODE integrated numerically: the duty starts
    half a carrier period after the tick, as the tuner models the PWM's latch."""
    ts = 1.0 / plan.timer.speed_hz
    tau = 0.5 / plan.axis.pwm.freq_actual
    volts = p.dc_link_voltage / plan.axis.pwm.duty_max

    def f(v):
        return lambda t, x: [(v - p.resistance * x[0] - p.back_emf_constant * x[1])
                             / p.inductance,
                             (p.torque_constant * x[0] - p.damping * x[1]) / p.inertia, x[1]]
    on = solve_ivp(f(volts), (tau, ts + tau), [0, 0, 0], method="Radau", rtol=1e-10,
                   atol=1e-16, dense_output=True)
    off = solve_ivp(f(0.0), (ts + tau, ticks * ts), on.y[:, -1], method="Radau",
                    rtol=1e-10, atol=1e-16, dense_output=True)
    t = np.arange(ticks + 1) * ts
    theta = np.array([0.0 if tk <= tau else (on.sol(tk)[2] if tk <= ts + tau
                                             else off.sol(tk)[2]) for tk in t])
    counts = theta * p.counts_per_rad
    return np.diff(counts)   # y_k = theta_k - theta_(k-1), k = 1..ticks


@pytest.mark.parametrize("index", [2, 3])
def test_crossover_and_margin_from_the_pulse_response(scara, index):
    robot, plan, tuned = scara
    axis = tuned.axes[index]
    ts = 1.0 / plan.timer.speed_hz
    # The pulse response decays with the electromechanical time constant.
    p = axis.plant
    tm = p.inertia * p.resistance / (p.torque_constant * p.back_emf_constant)
    ticks = int(12 * tm / ts) + 50
    h = pulse_response(p, plan, ticks)
    k = np.arange(1, ticks + 1)
    scale = 2.0 ** plan.axis.spd_loop.scale_log2
    kp, ki = axis.speed.kp * scale, axis.speed.ki * scale

    def loop(f):
        z = np.exp(2j * math.pi * f * ts)
        return (kp + ki * z / (z - 1)) * np.sum(h * z ** -k)
    fc = axis.speed.crossover_hz
    assert abs(loop(fc)) == pytest.approx(1.0, abs=2e-3)
    assert math.degrees(np.angle(loop(fc))) + 180 == pytest.approx(
        axis.speed.phase_margin_deg, abs=0.1)
    # ... and the rounded gains keep the request within the rounding's reach.
    assert fc == pytest.approx(tuned.bandwidth_hz, rel=0.01)
    assert axis.speed.phase_margin_deg == pytest.approx(tuned.phase_margin_deg, abs=0.5)


def test_gains_are_register_values_and_their_units(scara):
    robot, plan, tuned = scara
    ts = 1.0 / plan.timer.speed_hz
    for joint, axis in zip(robot.joints, tuned.axes):
        for value, raw in ((axis.position.kp, axis.position.kp_raw),
                           (axis.speed.kp, axis.speed.kp_raw), (axis.speed.ki, axis.speed.ki_raw)):
            assert GAIN_FORMAT.quantize("k", value) == raw
            assert value == raw / 2 ** GAIN_FORMAT.frac_bits
        # Position: (counts per speed period) per count of error, per speed period.
        assert axis.kv == pytest.approx(axis.position.kp * 2.0 ** -7 / ts, rel=1e-12)
        assert axis.kv == pytest.approx(2 * math.pi * tuned.bandwidth_hz
                                        / tuned.position_factor, rel=2e-3)
        # Speed: duty counts per count per period -> V per motor rad/s.
        volts = joint.motor.nominal_voltage / plan.axis.pwm.duty_max
        rad_s = 2 * math.pi / joint.encoder_counts_per_rev / ts
        assert axis.speed.kp_si == pytest.approx(axis.speed.kp * 32 * volts / rad_s, rel=1e-12)
        assert axis.speed.ki_si == pytest.approx(axis.speed.ki * 32 * volts / rad_s / ts,
                                                 rel=1e-12)
    assert tuned.gains[0] == {"kp_pos": tuned.axes[0].position.kp,
                              "kp_spd": tuned.axes[0].speed.kp, "ki_spd": tuned.axes[0].speed.ki}


def test_tracking_lag_is_speed_over_kv(scara):
    for axis in scara[2].axes:
        assert axis.tracking_lag == pytest.approx(axis.tracking_speed / axis.kv, rel=0.03)


def test_overflow_is_refused_naming_axis_and_field(scara):
    robot, plan, _ = scara
    with pytest.raises(tuning.TuningError,
                       match=r"^J1\.kp_spd = [0-9.]+ does not fit its format UQ4\.12: allowed "
                             r"range is \[0\.0, 15\.999755859375\] \(scale 2\*\*5\): lower the "
                             r"bandwidth, or give the IC's plan a larger scale_log2 for this "
                             r"loop$"):
        tuning.tune(robot, plan, SCARA_INERTIA, bandwidth_hz=40.0)


def test_unreachable_margin_and_bad_request_are_refused(scara):
    robot, plan, _ = scara
    with pytest.raises(tuning.TuningError, match=r"^J3: a PI cannot give 60 deg of phase "
                                                 r"margin at 5 Hz: it would take kp_spd = "):
        tuning.tune(robot, plan, SCARA_INERTIA, bandwidth_hz=5.0)
    with pytest.raises(tuning.TuningError, match=r"^bandwidth_hz must be a number in "
                                                 r"\(0, 762\.939\) Hz, got 800\.0$"):
        tuning.tune(robot, plan, SCARA_INERTIA, bandwidth_hz=800.0)
    with pytest.raises(tuning.TuningError, match=r"^joint_inertia must hold 4 finite values"):
        tuning.tune(robot, plan, SCARA_INERTIA[:3])


def test_current_loop_gains_put_the_current_loop_at_its_crossover():
    # (At 25 Hz the SCARA's and the RV-M1's J1 need more than the current-loop plan's
    # speed scaling allows.)
    robot = load_robot("rvm1")
    plan = ICPlan.build(robot=robot, current_loop=True)
    tuned = tuning.tune(robot, plan, (0.549, 0.530, 0.104, 0.0076, 0.0003),
                        bandwidth_hz=15.0, current_full_scale=10.0)
    for axis in tuned.axes:
        assert set(axis.gains) == {"kp_pos", "kp_spd", "ki_spd", "kp_cur", "ki_cur"}
        assert axis.current.crossover_hz == pytest.approx(tuning.DEFAULT_CURRENT_BANDWIDTH_HZ,
                                                          rel=0.02)
        assert axis.speed.crossover_hz == pytest.approx(tuned.bandwidth_hz, rel=0.02)
    # The current plant, independently: i' = (V - R i) / L sampled at the carrier.
    p = tuned.axes[0].plant
    tc = 1.0 / plan.axis.pwm.freq_actual
    a = math.exp(-p.resistance * tc / p.inductance)
    gain = (1 - a) / p.resistance * p.dc_link_voltage / plan.axis.pwm.duty_max * 2047 / 10.0
    c = tuned.axes[0].current
    z = np.exp(2j * math.pi * c.crossover_hz * tc)
    loop = (c.kp + c.ki * z / (z - 1)) * gain / (z - a)
    assert abs(loop) == pytest.approx(1.0, abs=1e-6)
    assert math.degrees(np.angle(loop)) + 180 == pytest.approx(c.phase_margin_deg, abs=1e-3)


# ---------------------------------------------------------------------------- robot defaults

def test_robot_files_carry_default_gains(scara):
    rvm1 = load_robot("rvm1").default_gains
    assert [(g.kp_pos, g.kp_spd, g.ki_spd) for g in rvm1] == \
        [(SEED_KP_POS, kp, ki) for kp, ki in SEED_SPEED_PI]
    # The SCARA's are the tuner's at its defaults, exactly.
    assert [dict(kp_pos=g.kp_pos, kp_spd=g.kp_spd, ki_spd=g.ki_spd)
            for g in load_robot("scara").default_gains] == list(scara[2].gains)


def test_builtin_scenarios_keep_the_seed_gains():
    for scenario in builtin_scenarios().values():
        assert [(g.kp_pos, g.kp_spd, g.ki_spd) for g in scenario.gains] == \
            [(SEED_KP_POS, kp, ki) for kp, ki in SEED_SPEED_PI]


SCARA_STEP = {"name": "s", "robot": "scara", "duration_s": 1.0,
              "trajectory": {"kind": "step", "start_deg": [0, 90, 5.73, 0],
                             "amplitude_deg": 1.0, "period_s": 0.5}}


def test_a_scenario_without_gains_takes_the_robots():
    scenario = scenario_from_table(SCARA_STEP)
    defaults = load_robot("scara").default_gains
    assert [(g.kp_pos, g.kp_spd, g.ki_spd, g.kp_cur) for g in scenario.gains] == \
        [(g.kp_pos, g.kp_spd, g.ki_spd, None) for g in defaults]
    with pytest.raises(ScenarioError, match=r"^scenario\.gains is missing and robot 'scara' "
                                            r"has no default current-loop gains"):
        scenario_from_table({**SCARA_STEP, "options": {"current_loop": True}})


def test_a_robot_without_default_gains_has_none_and_half_a_table_is_refused():
    from description.robot import _read_table, robot_from_table
    table = _read_table("scara")
    del table["joints"]["J1"]["gains"]
    assert robot_from_table(table).default_gains is None
    table["joints"]["J1"]["gains"] = {"kp_pos": 1.0, "kp_spd": 1.0}
    with pytest.raises(RobotConfigError, match=r"^joints\[0\]\.gains\.ki_spd is missing$"):
        robot_from_table(table)


@pytest.mark.parametrize("gains, message", [
    ({"kp_pos": 1.0, "kp_spd": 16.0, "ki_spd": 0.1},
     r"joints\[0\]\.gains\.kp_spd = 16\.0 does not fit its format UQ4\.12: allowed range "
     r"is \[0\.0, 15\.999755859375\]"),
    ({"kp_pos": 1.0, "kp_spd": 1.0, "ki_spd": 0.1, "kd": 1.0},
     r"joints\[0\]\.gains\.kd is not a field here"),
    ({"kp_pos": 1.0, "kp_spd": 1.0, "ki_spd": 0.1, "kp_cur": 0.5},
     r"joints\[0\]\.gains\.ki_cur is missing: the current-loop gains come as a pair"),
    ({"kp_pos": -1.0, "kp_spd": 1.0, "ki_spd": 0.1}, r"joints\[0\]\.gains\.kp_pos must be >= 0"),
])
def test_bad_default_gains_are_refused_by_field(gains, message):
    with pytest.raises(RobotConfigError, match="^" + message):
        load_robot("scara", {"joints": {"J1": {"gains": gains}}})
