"""Seed 000's cascade: its rates are the IC's current-loop build's, its PIs stop
integrating at their limits, and on the SCARA it settles a joint to its target."""

import math

import numpy as np
import pytest

from controllers import ControllerConfigError, Reference
from controllers.gsis import CascadeGains, CascadeRates, GsisCascade, PILoop
from description.plan import AxisPlan, TimerPlan
from description.robot import load_robot
from plant.arm import ArmModel
from plant.plant import Plant


@pytest.fixture(scope="module")
def scara():
    return load_robot("scara")


def test_the_rates_are_the_ic_current_loop_builds():
    rates = CascadeRates.ic()
    timer = TimerPlan()
    pwm = AxisPlan(current_loop=True).pwm
    assert rates.speed_hz == pytest.approx(timer.clk_freq / 2 ** timer.speed_log2)
    assert rates.position_hz == pytest.approx(rates.speed_hz / timer.pos_ratio)
    assert rates.current_hz == pytest.approx(pwm.freq_actual)
    assert (rates.half_period, rates.dead_time) == (pwm.half_period, pwm.dead_time)
    assert rates.sample == pytest.approx(1 / pwm.freq_actual)


def test_a_pi_stops_integrating_at_its_limit():
    loop = PILoop([1.0], [10.0], [2.0], 0.1)
    assert loop(np.array([5.0])) == pytest.approx(2.0)     # clipped: no integration
    assert loop.integral == pytest.approx(0.0)
    loop(np.array([-1.0]))                                  # back inside: integrates
    assert loop.integral == pytest.approx(-1.0)


def test_the_current_loop_zero_cancels_the_armature_pole(scara):
    g = CascadeGains.from_bandwidths(scara, [1.0] * 4, current_hz=1000.0, speed_hz=40.0,
                                     position_hz=8.0)
    motor = scara.joints[0].motor
    assert g.ki_cur[0] / g.kp_cur[0] == pytest.approx(1 / motor.electrical_time_constant)
    assert g.kp_cur[0] == pytest.approx(motor.armature_inductance * 2 * math.pi * 1000.0)
    kt_n = motor.torque_constant * scara.joints[0].transmission
    assert g.kp_spd[0] * kt_n / 1.0 == pytest.approx(2 * math.pi * 40.0)


def test_a_bandwidth_must_be_positive(scara):
    with pytest.raises(ControllerConfigError, match=r"^speed_hz must be a frequency > 0 Hz, "
                                                    r"got 0\.0$"):
        CascadeGains.from_bandwidths(scara, [1.0] * 4, current_hz=1e3, speed_hz=0.0,
                                     position_hz=8.0)


def test_the_cascade_needs_the_current(scara):
    g = CascadeGains.from_bandwidths(scara, [1.0] * 4, current_hz=1e3, speed_hz=40.0,
                                     position_hz=8.0)
    cascade = GsisCascade(scara, g, current_limit=10.0)
    zero = np.zeros(4)
    with pytest.raises(ControllerConfigError, match=r"^current is required"):
        cascade(0.0, scara.home, zero, Reference(scara.home, zero, zero))


def test_the_cascade_settles_a_joint_to_its_target(scara):
    """J1 steps by 0.01 rad, the others hold: after 0.4 s J1 is within two encoder counts
    of the target and the others within two counts of home."""
    rates = CascadeRates.ic()
    arm = ArmModel(scara, payload=False, armature=True)
    g = CascadeGains.from_bandwidths(scara, np.diag(arm.inertia(scara.home)),
                                     current_hz=1000.0, speed_hz=40.0, position_hz=8.0)
    holding = ArmModel(scara, payload=False).gravity(scara.home) / (
        np.array([j.motor.torque_constant for j in scara.joints]) * scara.transmissions)
    plant = Plant(scara, payload=False, friction=True)
    plant.reset(scara.home, current=holding)
    cascade = GsisCascade(scara, g, rates=rates, current_limit=10.0, initial_current=holding)
    target = scara.home + np.array([0.01, 0.0, 0.0, 0.0])
    zero = np.zeros(4)
    reference = Reference(target, zero, zero)
    cascade.reset(0.0, scara.home, zero)
    ticks = round(0.4 * rates.current_hz)
    for k in range(ticks):
        x = plant.x
        v = cascade(k * rates.sample, x[4:8], x[8:], reference, current=x[:4])
        assert np.all(np.abs(v) <= 24.0 + 1e-9)
        plant.step(rates.sample, v)
    count = 1 / cascade.counts_per_unit
    assert np.all(np.abs(plant.x[4:8] - target) <= 2 * count)
    assert np.abs(plant.x[8:]).max() < 0.05
