"""Must-show 5 and the co-simulation interface: the compiled RK4 plant step against the
generic RK4 and against an adaptive reference over a PTP-like voltage profile."""

import dataclasses
import math

import numpy as np
import pytest

from description.robot import load_robot
from plant.arm import ArmModel
from plant.integrate import reference, rk4_step
from plant.inverter import BridgeCounts, LegCounts, state_count_array
from plant.plant import Disturbance, Plant, PlantConfigError

ROBOTS = ("rvm1", "scara")
#: Co-simulation quantum (DESIGN.md: 1-20 us; default 10 us).
QUANTUM_S = 10e-6
#: Seed 003's PTP motion: 1 s, trapezoid with 256 ms acceleration and deceleration.
PTP_S = 1.0
PTP_RAMP_S = 0.256
#: Voltage added to the holding voltage while accelerating (minus while decelerating),
#: and the fraction of it kept while cruising to overcome friction.
PTP_DRIVE_V = 2.0
PTP_CRUISE_FRACTION = 0.3
#: The IC's speed loop period (2^15 cycles of 50 MHz): a speed error is judged by the
#: position error it builds over one period.
SPEED_LOOP_S = 2 ** 15 / 50e6
#: Position agreement demanded, in encoder counts (the IC sees nothing finer).
COUNT_TOLERANCE = 1e-3
#: Power-balance run and its closure, relative to the energy dissipated (the trapezoidal
#: quadrature of the copper loss over 10 us steps limits it).
POWER_BALANCE_S = 0.2
ENERGY_BALANCE_RTOL = 1e-6


def _holding(robot, q):
    gravity = ArmModel(robot).gravity(q)
    current = gravity / np.array([j.motor.torque_constant * j.transmission
                                  for j in robot.joints])
    return current, current * np.array([j.motor.armature_resistance for j in robot.joints])


def _ptp_voltages(robot, steps):
    current, hold = _holding(robot, robot.home)
    ramp = round(PTP_RAMP_S / QUANTUM_S)
    v = np.tile(hold, (steps, 1))
    v[:ramp] += PTP_DRIVE_V
    v[ramp:steps - ramp] += PTP_CRUISE_FRACTION * PTP_DRIVE_V
    v[steps - ramp:] -= PTP_DRIVE_V
    return current, v


@pytest.mark.parametrize("name", ROBOTS)
def test_compiled_step_is_the_generic_rk4(name):
    robot = load_robot(name)
    plant = Plant(robot, disturbance=Disturbance(gain=0.5, amplitude=0.1, frequency=1.0))
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 2, robot.dof), robot.home, rng.normal(0, 1, robot.dof)])
    v = rng.uniform(-24, 24, robot.dof)
    plant.reset(x[robot.dof:2 * robot.dof], x[2 * robot.dof:], x[:robot.dof], t=0.3)
    stepped = plant.step(QUANTUM_S, v)
    expected = rk4_step(plant.derivatives, 0.3, x, v, QUANTUM_S)
    np.testing.assert_allclose(stepped.x, expected, rtol=1e-13, atol=1e-15)
    assert stepped.t == pytest.approx(0.3 + QUANTUM_S)


def test_substeps_equal_repeated_steps():
    robot = load_robot("rvm1")
    v = np.linspace(-3, 3, robot.dof)
    one, many = Plant(robot), Plant(robot)
    one.reset(robot.home, qd=np.full(robot.dof, 0.5))
    many.reset(robot.home, qd=np.full(robot.dof, 0.5))
    for _ in range(4):
        expected = one.step(QUANTUM_S / 4, v)
    got = many.step(QUANTUM_S, v, substeps=4)
    np.testing.assert_allclose(got.x, expected.x, rtol=1e-14, atol=1e-15)
    assert got.t == pytest.approx(expected.t)
    with pytest.raises(PlantConfigError, match=r"substeps must be >= 1, got 0"):
        many.step(QUANTUM_S, v, substeps=0)


@pytest.mark.parametrize("name", ROBOTS)
def test_rk4_at_the_quantum_agrees_with_the_adaptive_reference(name):
    robot = load_robot(name)
    n = robot.dof
    plant = Plant(robot)
    steps = round(PTP_S / QUANTUM_S)
    current, voltages = _ptp_voltages(robot, steps)
    plant.reset(robot.home, current=current)
    x = np.empty((steps + 1, 3 * n))
    x[0] = plant.state.x
    for k in range(steps):
        x[k + 1] = plant.step(QUANTUM_S, voltages[k]).x
    t = np.arange(steps + 1) * QUANTUM_S
    ref = reference(plant.derivatives, x[0], t, list(voltages))
    error = np.abs(x - ref.x).max(axis=0)

    # Current: after a voltage jump dV the armature mode (tau_e = La/Ra) leaves a global
    # RK4 error of about (h / tau_e)^4 / 120 of the current jump dV / Ra.
    jump = np.abs(np.diff(voltages, axis=0)).max(axis=0)
    jump = np.maximum(jump, np.abs(voltages[0] - current * [j.motor.armature_resistance
                                                             for j in robot.joints]))
    tau_e = np.array([j.motor.electrical_time_constant for j in robot.joints])
    resistance = np.array([j.motor.armature_resistance for j in robot.joints])
    current_bound = (QUANTUM_S / tau_e) ** 4 / 120 * jump / resistance
    assert np.all(error[:n] <= current_bound), (error[:n], current_bound)

    # Position and speed: far below one encoder count.
    count = 1.0 / np.array([j.counts_per_joint_unit for j in robot.joints])
    assert np.all(error[n:2 * n] <= COUNT_TOLERANCE * count), error[n:2 * n] / count
    assert np.all(error[2 * n:] * SPEED_LOOP_S <= COUNT_TOLERANCE * count)
    # The profile really moved every axis by many counts.
    assert np.all(np.abs(x[-1, n:2 * n] - x[0, n:2 * n]) > 100 * count)


def test_rk4_error_falls_with_the_fourth_power_of_the_step():
    """Halving the step divides the error against the reference by ~2^4 = 16."""
    robot = load_robot("rvm1")
    n = robot.dof
    duration = 20 * max(j.motor.electrical_time_constant for j in robot.joints)
    current, hold = _holding(robot, robot.home)
    v = hold + PTP_DRIVE_V
    errors = []
    for h in (QUANTUM_S, QUANTUM_S / 2):
        steps = round(duration / h)
        plant = Plant(robot)
        plant.reset(robot.home, current=current)
        x0 = plant.state.x
        for _ in range(steps):
            end = plant.step(h, v).x
        ref = reference(plant.derivatives, x0, [0.0, steps * h], [v])
        errors.append(np.abs(end - ref.x[-1])[:n].max())
    assert 16 / 1.5 < errors[0] / errors[1] < 16 * 1.5, errors


def test_drive_power_balance_closes():
    """Motors and arm with friction off and the bridges shorted (0 V): the mechanical and
    magnetic energy lost equals the armature copper loss integrated over the run."""
    robot = load_robot("rvm1")
    # Power is conserved between the electrical and the mechanical side only if Kt = Kb
    # (SI); the catalogue's rounded constants differ by 0.1 %, so equate them here.
    joints = tuple(dataclasses.replace(j, motor=dataclasses.replace(
        j.motor, torque_constant=j.motor.back_emf_constant)) for j in robot.joints)
    robot = dataclasses.replace(robot, joints=joints)
    n = robot.dof
    plant = Plant(robot, friction=False)
    arm = ArmModel(robot, armature=True)
    inductance = np.array([j.motor.armature_inductance for j in joints])
    resistance = np.array([j.motor.armature_resistance for j in joints])

    def stored(x):
        return arm.energy(x[n:2 * n], x[2 * n:]).total + 0.5 * inductance @ x[:n] ** 2

    plant.reset(robot.home, qd=np.linspace(0.5, -0.5, n))
    x = plant.state.x
    start, loss, worst = stored(x), 0.0, 0.0
    power = resistance @ x[:n] ** 2
    for _ in range(round(POWER_BALANCE_S / QUANTUM_S)):
        x = plant.step(QUANTUM_S, np.zeros(n)).x
        new_power = resistance @ x[:n] ** 2
        loss += 0.5 * QUANTUM_S * (power + new_power)          # trapezoidal rule
        power = new_power
        worst = max(worst, abs(stored(x) + loss - start))
    # a real exchange took place: more than the initial kinetic energy was dissipated
    assert loss > arm.energy(robot.home, np.linspace(0.5, -0.5, n)).kinetic
    assert worst < ENERGY_BALANCE_RTOL * loss


def test_disturbance_enters_as_joint_torque():
    robot = load_robot("scara")
    q, qd = robot.home, np.array([0.4, -0.3, 0.05, 1.0])
    x = np.concatenate([np.zeros(robot.dof), q, qd])
    v = np.zeros(robot.dof)
    t = 0.7
    seed_cases = {          # seed 002's two experiments
        "0.5 omega": (Disturbance(gain=0.5), 0.5 * qd),
        "0.1 sin t": (Disturbance(amplitude=0.1, frequency=1.0), 0.1 * math.sin(t) * np.ones(4)),
    }
    plain = Plant(robot).derivatives(t, x, v)
    inertia = ArmModel(robot, armature=True).inertia(q)
    for disturbance, torque in seed_cases.values():
        disturbed = Plant(robot, disturbance=disturbance).derivatives(t, x, v)
        np.testing.assert_allclose(disturbed[:2 * robot.dof], plain[:2 * robot.dof])
        np.testing.assert_allclose(inertia @ (disturbed - plain)[2 * robot.dof:], torque,
                                   rtol=1e-9, atol=1e-12)


def test_friction_follows_the_table_and_opposes_motion():
    robot = load_robot("rvm1")
    n = robot.dof
    q = robot.home
    inertia = ArmModel(robot, armature=True).inertia(q)
    frictionless = Plant(robot, friction=False)
    plant = Plant(robot)
    coulomb_width = 1e-3
    for speed in (0.1, 0.75, 1.9, 5.0):
        qd = np.full(n, speed)
        x = np.concatenate([np.zeros(n), q, qd])
        loss = inertia @ (frictionless.derivatives(0, x, np.zeros(n))
                          - plant.derivatives(0, x, np.zeros(n)))[2 * n:]
        expected = [(j.viscous_friction.coefficient(speed) + j.motor.viscous_friction
                     * j.transmission ** 2) * speed
                    + j.coulomb_friction * math.tanh(speed / coulomb_width)
                    for j in robot.joints]
        np.testing.assert_allclose(loss, expected, rtol=1e-9)


def test_step_counts_applies_the_bridges_and_reports_encoder_edges():
    robot = load_robot("rvm1")
    plant = Plant(robot)
    plant.reset(robot.home, qd=np.full(robot.dof, 2.0), current=np.full(robot.dof, 1.0))
    cycles = round(QUANTUM_S * 50e6)
    # Leg A top for 60% of the quantum, B bottom throughout, no dead band in this window.
    top = round(0.6 * cycles)
    counts = [BridgeCounts(LegCounts(top, cycles - top, 0), LegCounts(0, cycles, 0))] \
        * robot.dof
    before = plant.state
    result = plant.step_counts(QUANTUM_S, counts)
    vdc = robot.joints[0].motor.nominal_voltage
    np.testing.assert_allclose(result.v_bridge, vdc * top / cycles)
    assert result.state.t == pytest.approx(QUANTUM_S)
    for encoder, edges, a, b in zip(plant.encoders, result.edges, before.theta_m,
                                    result.state.theta_m):
        assert edges.size == abs(encoder.count(b) - encoder.count(a)) \
            + np.count_nonzero(edges.channels == 2)
        assert np.all((edges.times >= 0) & (edges.times <= QUANTUM_S))
    with pytest.raises(PlantConfigError, match=r"counts must have one entry per axis \(5\)"):
        plant.step_counts(QUANTUM_S, counts[:2])
    # The harness's array layout gives the same quantum.
    again = Plant(robot)
    again.reset(robot.home, qd=np.full(robot.dof, 2.0), current=np.full(robot.dof, 1.0))
    as_array = again.step_counts(QUANTUM_S, state_count_array(counts))
    np.testing.assert_array_equal(as_array.state.x, result.state.x)


def test_x_is_a_read_only_view_that_follows_the_plant():
    robot = load_robot("rvm1")
    plant = Plant(robot)
    x = plant.x
    state = plant.step(QUANTUM_S, np.ones(robot.dof))
    np.testing.assert_array_equal(x, state.x)
    plant.reset(robot.home, qd=np.full(robot.dof, 2.0))
    np.testing.assert_array_equal(x, plant.state.x)
    with pytest.raises(ValueError, match="read-only"):
        x[0] = 1.0


def test_plant_options_are_checked():
    robot = load_robot("rvm1")
    with pytest.raises(PlantConfigError, match=r"coulomb_width must be > 0, got 0"):
        Plant(robot, coulomb_width=0)
    with pytest.raises(PlantConfigError, match=r"disturbance.gain must be a scalar or have 5 "
                                                r"elements, got shape \(3,\)"):
        Plant(robot, disturbance=Disturbance(gain=[1, 2, 3]))
    with pytest.raises(PlantConfigError, match=r"^q must be a scalar or have 5 elements"):
        Plant(robot).reset([0.0, 1.0])


def test_the_gear_efficiency_scales_the_drive_torque():
    ideal = Plant(load_robot("scara"), payload=False, friction=False)
    lossy = Plant(load_robot("scara", {"joints": {"J1": {"gear_efficiency": 0.7}}}),
                  payload=False, friction=False)
    x = np.zeros(12)
    x[0] = 2.0                               # 2 A in J1, at rest
    x[4:8] = ideal.robot.home
    ratio = lossy.derivatives(0.0, x, np.zeros(4))[8] / ideal.derivatives(0.0, x, np.zeros(4))[8]
    assert ratio == pytest.approx(0.7)


def _sign_magnitude_counts(rng, dof, cycles):
    """Random switch-state counts of sign-magnitude quanta: one leg's high side on for part
    of the quantum, low otherwise, the other leg low, a few dead-band cycles off."""
    counts = np.zeros((dof, 2, 4), dtype=np.int64)
    for k in range(dof):
        dead = int(rng.integers(0, 8))
        top = int(rng.integers(0, cycles - dead))
        leg = int(rng.integers(0, 2))
        counts[k, leg] = (dead, top, cycles - dead - top, 0)
        counts[k, 1 - leg] = (0, 0, cycles, 0)
    return counts


@pytest.mark.parametrize("arm_dynamics", ["compiled", "pinocchio"])
def test_step_quantum_is_step_counts_without_the_edges(arm_dynamics):
    robot = load_robot("rvm1")
    fast, slow = (Plant(robot, arm_dynamics=arm_dynamics), Plant(robot))
    for plant in (fast, slow):
        plant.reset(robot.home, qd=np.full(robot.dof, 3.0), current=np.full(robot.dof, 0.5))
    rng = np.random.default_rng(3)
    cycles = round(QUANTUM_S * 50e6)
    scales = np.array([e.counts_per_rev for e in fast.encoders]) / (2 * np.pi)
    moves = 0
    for _ in range(300):
        counts = _sign_magnitude_counts(rng, robot.dof, cycles)
        before = fast.state.theta_m
        moved = fast.step_quantum(QUANTUM_S, counts)
        result = slow.step_counts(QUANTUM_S, counts)
        np.testing.assert_array_equal(fast.quantum_voltages, result.v_bridge)
        np.testing.assert_allclose(fast.state.x, result.state.x, rtol=1e-12, atol=1e-13)
        assert fast.state.t == result.state.t
        np.testing.assert_array_equal(fast.quantum_theta[0], before)
        np.testing.assert_array_equal(fast.quantum_theta[1], fast.state.theta_m)
        changed = np.floor(before * scales) != np.floor(fast.state.theta_m * scales)
        assert moved == sum(1 << k for k in range(robot.dof) if changed[k])
        assert bool(moved) == any(e.size for e in result.edges)
        moves += bin(moved).count("1")
    assert moves > 100         # the encoders counted, so the mask was exercised


@pytest.mark.parametrize("arm_dynamics", ["compiled", "pinocchio"])
def test_step_quantum_refuses_bad_counts_and_leaves_the_state(arm_dynamics):
    from plant.inverter import InverterConfigError, ShootThroughError

    robot = load_robot("rvm1")
    plant = Plant(robot, arm_dynamics=arm_dynamics)
    plant.reset(robot.home, qd=np.full(robot.dof, 1.0))
    counts = _sign_magnitude_counts(np.random.default_rng(1), robot.dof, 500)
    before = plant.state
    shoot = counts.copy()
    shoot[3, 1] = (0, 0, 499, 1)
    with pytest.raises(ShootThroughError, match="bridge 3 leg B"):
        plant.step_quantum(QUANTUM_S, shoot)
    uneven = counts.copy()
    uneven[2, 0, 2] += 1
    with pytest.raises(InverterConfigError, match=r"state_counts\[2\]"):
        plant.step_quantum(QUANTUM_S, uneven)
    with pytest.raises(PlantConfigError, match=r"counts must have shape \(5, 2, 4\)"):
        plant.step_quantum(QUANTUM_S, counts[:2])
    np.testing.assert_array_equal(plant.state.x, before.x)
    assert plant.state.t == before.t
    # A sequence of BridgeCounts is converted: the quantum then steps.
    cycles = 500
    legs = [BridgeCounts(LegCounts(200, cycles - 200, 0), LegCounts(0, cycles, 0))] * robot.dof
    plant.step_quantum(QUANTUM_S, legs)
    np.testing.assert_allclose(plant.quantum_voltages,
                               robot.joints[0].motor.nominal_voltage * 200 / cycles)
    assert plant.state.t == pytest.approx(QUANTUM_S)
