"""The firmware feedforward's terms from the axes' models: the acceleration lead ``"auto"``
(each axis's speed-loop lag plus one position period) and the friction feedforward (each
joint's Coulomb friction in the speed loop's output units), and what they do to the seed's
paths on the IC's arithmetic."""

import numpy as np
import pytest

from cosim.leads import feedforward_leads, friction_offsets, joint_inertia
from cosim.outputs import summarize
from cosim.run import accel_leads, run_model
from dataclasses import replace
from description.plan import ICPlan
from description.robot import load_robot
from firmware_model.scenarios import builtin_scenarios
from plant import kernel
from plant.plant import Plant
from reference import tuning


@pytest.fixture(scope="module")
def rvm1():
    robot = load_robot("rvm1")
    return robot, ICPlan.build(robot=robot), builtin_scenarios()


def _ramp_lag(plant, kp, ki, slope=1.0, n=4000):
    """The speed loop alone, stepped in the time domain on a ramp of its reference: how far
    (s) its speed trails the reference at the end."""
    x = np.zeros(len(plant.A))
    integ = 0.0
    a, b, c = plant.A, plant.B[:, 0], plant.C[0]
    speeds = np.empty(n)
    for k in range(n):
        speed = c @ x
        speeds[k] = speed
        e = slope * k - speed
        integ += ki * e
        x = a @ x + b * (kp * e + integ)
    return (slope * (n - 1) - speeds[-1]) / slope * plant.period


def test_the_loop_lag_is_the_ramp_lag_of_the_time_domain_loop(rvm1):
    robot, plan, builtins = rvm1
    scale = 2.0 ** plan.axis.spd_loop.scale_log2
    plants = tuning.axis_plants(robot, joint_inertia(robot))
    for p, g in zip(plants, builtins["line"].gains):
        splant = tuning.speed_plant(p, plan)
        lag = tuning.loop_lag(splant, g.kp_spd * scale, g.ki_spd * scale)
        assert 1e-3 < lag < 0.05, p.name
        assert lag == pytest.approx(_ramp_lag(splant, g.kp_spd * scale, g.ki_spd * scale),
                                    rel=0.01, abs=2e-5), p.name


def test_auto_leads_are_the_lag_plus_one_position_period(rvm1):
    robot, plan, builtins = rvm1
    gains = builtins["line"].gains
    leads = feedforward_leads(robot, plan, gains)
    scale = 2.0 ** plan.axis.spd_loop.scale_log2
    plants = tuning.axis_plants(robot, joint_inertia(robot))
    expected = [tuning.loop_lag(tuning.speed_plant(p, plan), g.kp_spd * scale,
                                g.ki_spd * scale) + 1 / plan.timer.pos_hz
                for p, g in zip(plants, gains)]
    assert np.allclose(leads, expected)
    # A stiffer speed loop lags less: J2's PI (the seed's largest gains) beside J1's.
    assert leads[1] < leads[0]
    # A number is taken as it is, for every axis.
    fixed = replace(builtins["line"], options=replace(builtins["line"].options,
                                                      feedforward_accel_s=0.004))
    assert np.array_equal(accel_leads(fixed, robot, plan, 10.0), np.full(robot.dof, 0.004))
    assert np.allclose(accel_leads(builtins["line"], robot, plan, 10.0), leads)


def test_the_current_loop_build_takes_its_own_speed_plant(rvm1):
    robot, _, builtins = rvm1
    plan = ICPlan.build(robot=robot, current_loop=True)
    gains = [replace(g, kp_cur=1.0, ki_cur=0.1) for g in builtins["line"].gains]
    leads = feedforward_leads(robot, plan, gains, current_full_scale=10.0)
    assert leads.shape == (robot.dof,) and np.all(np.isfinite(leads))
    assert np.all(leads > 1 / plan.timer.pos_hz)


def test_the_line_with_its_default_ramp_and_leads_tracks_within_a_millimetre():
    """The seed's line on the IC's bit-true models: feedforward off reproduces the lagging
    arm; the default (firmware feedforward, 0.1 s pace ramps, auto leads) tracks within
    1 mm and deviates from the path less."""
    line = builtin_scenarios()["line"]
    off = replace(line, options=replace(line.options, feedforward="off"))
    on_result = run_model(line)
    off_result = run_model(off)
    on, base = summarize(on_result.trace), summarize(off_result.trace)
    assert base["max_cartesian_error_mm"] > 10.0
    assert on["max_cartesian_error_mm"] < 1.0
    assert on["max_path_deviation_mm"] < base["max_path_deviation_mm"]
    assert on_result.accel_leads is not None and len(on_result.accel_leads) == 5
    assert off_result.accel_leads is None


@pytest.mark.parametrize("current_loop", [False, True])
def test_friction_offsets_drive_the_plants_coulomb_friction(rvm1, current_loop):
    """The offset's current (at standstill, through the armature; or read by the current
    ADC) times the plant's drive-torque constant is the plant's Coulomb friction, joint by
    joint, gear efficiency included (one joint's is made 0.8 here)."""
    robot, plan, _ = rvm1
    joints = list(robot.joints)
    joints[2] = replace(joints[2], gear_efficiency=0.8)
    robot = replace(robot, joints=tuple(joints))
    full_scale = 10.0
    offsets = friction_offsets(robot, plan, current_loop=current_loop,
                               current_full_scale=full_scale)
    plant = Plant(robot)
    P = plant.P
    if current_loop:
        current = offsets / 2047 * full_scale
    else:
        vdc = np.array([b.dc_link_voltage for b in plant.bridges])
        current = offsets / plan.axis.pwm.duty_max * vdc / P[kernel.RESISTANCE]
    np.testing.assert_allclose(P[kernel.TORQUE] * current, P[kernel.COULOMB], rtol=1e-12)
    assert np.all(offsets > 0)
    with pytest.raises(ValueError, match="current_full_scale must be > 0 A"):
        friction_offsets(robot, plan, current_loop=True)


def test_the_circle_turns_back_with_the_friction_feedforward():
    """The seed's circle on the IC's bit-true models: J1 turns back halfway, where without
    the friction feedforward Coulomb friction holds it until the speed integrator swings
    through; with it (the default) the path deviation is below both feedforward off's and
    the speed feedforward's alone, and every TRQ_FF is within its format."""
    circle = builtin_scenarios()["circle"]
    no_friction = replace(circle, options=replace(circle.options, friction_feedforward=False))
    off = replace(circle, options=replace(circle.options, feedforward="off"))
    runs = {name: run_model(s) for name, s in
            (("default", circle), ("no_friction", no_friction), ("off", off))}
    dev = {name: summarize(r.trace)["max_path_deviation_mm"] for name, r in runs.items()}
    assert dev["default"] < dev["off"] and dev["default"] < dev["no_friction"] - 0.02, dev
    assert runs["default"].friction_offsets is not None
    assert runs["no_friction"].friction_offsets is None and runs["off"].friction_offsets is None
    for cascade_events in runs["default"].events:
        assert cascade_events["trq_ff_overflow"] == 0
