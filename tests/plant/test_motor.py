"""Must-show 1: the DC motor's steady state and time constants against the analytic model."""

import dataclasses
import math

import numpy as np
import pytest

from description.robot import load_robot
from plant import motor as dc
from plant.integrate import rk4

#: Steady state reached to this relative accuracy (issue: 1e-6).
STEADY_RTOL = 1e-6
#: RK4 steps per fastest time constant: RK4's error per step is ~(h/tau)^5 / 120.
STEPS_PER_TAU = 50
#: Settling time in slow time constants: exp(-30) ~ 1e-13 of the initial error remains
#: (the no-load current starts from ~500 times its final value at stall).
SETTLE_TAUS = 30

MOTORS = {j.motor.name: j.motor for name in ("rvm1", "scara")
          for j in load_robot(name).joints}


def _simulate(motor, voltage, load, duration, h, x0=(0.0, 0.0, 0.0)):
    steps = math.ceil(duration / h)
    t = np.arange(steps + 1) * h
    return rk4(lambda tt, x, u: dc.derivatives(tt, x, u, motor), np.array(x0, dtype=float),
               t, [(voltage, load)] * steps)


@pytest.mark.parametrize("motor", MOTORS.values(), ids=MOTORS.keys())
@pytest.mark.parametrize("load_fraction", [0.0, 0.5])
def test_steady_speed_and_current_match_analytic(motor, load_fraction):
    voltage = motor.nominal_voltage
    Ra, Kb, Kt, fm = (motor.armature_resistance, motor.back_emf_constant,
                      motor.torque_constant, motor.viscous_friction)
    # A load of a fraction of the torque at the nominal current.
    load = load_fraction * Kt * motor.nominal_current
    # Closed form of Ra i + Kb w = V, Kt i - fm w = load.
    det = Ra * fm + Kt * Kb
    speed = (Kt * voltage - Ra * load) / det
    current = (fm * voltage + Kb * load) / det

    expected = dc.steady_state(motor, voltage, load)
    assert expected.speed == pytest.approx(speed, rel=1e-12)
    assert expected.current == pytest.approx(current, rel=1e-12)

    taus = dc.time_constants(motor)
    traj = _simulate(motor, voltage, load, SETTLE_TAUS * taus.slow, taus.fast / STEPS_PER_TAU)
    i_end, _, w_end = traj.x[-1]
    assert w_end == pytest.approx(speed, rel=STEADY_RTOL)
    assert i_end == pytest.approx(current, rel=STEADY_RTOL)


@pytest.mark.parametrize("motor", MOTORS.values(), ids=MOTORS.keys())
def test_time_constants_are_la_over_ra_and_jm_over_fm(motor):
    # Without the electromechanical coupling the two modes separate exactly.
    uncoupled = dataclasses.replace(motor, torque_constant=0.0, back_emf_constant=0.0)
    taus = dc.time_constants(uncoupled)
    assert taus.fast == pytest.approx(motor.armature_inductance / motor.armature_resistance,
                                      rel=1e-12)
    assert taus.slow == pytest.approx(motor.rotor_inertia / motor.viscous_friction, rel=1e-12)
    assert taus.fast == pytest.approx(motor.electrical_time_constant, rel=1e-12)
    assert taus.slow == pytest.approx(motor.mechanical_time_constant, rel=1e-12)

    # Current step: i(tau_e) = V / Ra (1 - 1/e).
    tau_e = motor.electrical_time_constant
    traj = _simulate(uncoupled, motor.nominal_voltage, 0.0, tau_e, tau_e / STEPS_PER_TAU)
    final_current = motor.nominal_voltage / motor.armature_resistance
    assert traj.x[-1, 0] == pytest.approx(final_current * (1 - math.exp(-1)), rel=STEADY_RTOL)

    # Coast-down: w(tau_m) = w0 / e.
    tau_m = motor.mechanical_time_constant
    w0 = motor.nominal_voltage / motor.back_emf_constant
    traj = _simulate(uncoupled, 0.0, 0.0, tau_m, tau_m / STEPS_PER_TAU, x0=(0.0, 0.0, w0))
    assert traj.x[-1, 2] == pytest.approx(w0 * math.exp(-1), rel=STEADY_RTOL)


@pytest.mark.parametrize("motor", MOTORS.values(), ids=MOTORS.keys())
def test_coupled_time_constants_solve_the_characteristic_polynomial(motor):
    Ra, La, Kb, Kt, Jm, fm = (motor.armature_resistance, motor.armature_inductance,
                              motor.back_emf_constant, motor.torque_constant,
                              motor.rotor_inertia, motor.viscous_friction)
    # La Jm s^2 + (Ra Jm + La fm) s + (Ra fm + Kt Kb) = 0
    roots = np.roots([La * Jm, Ra * Jm + La * fm, Ra * fm + Kt * Kb])
    expected = np.sort(-1.0 / roots.real)
    taus = dc.time_constants(motor)
    assert taus.fast == pytest.approx(expected[0], rel=1e-9)
    assert taus.slow == pytest.approx(expected[1], rel=1e-9)
    # The slow mode is the datasheet's mechanical time constant Ra Jm / (Kt Kb) when the
    # electrical one is much shorter.
    assert taus.slow == pytest.approx(motor.electromechanical_time_constant,
                                      rel=4 * taus.fast / taus.slow)
