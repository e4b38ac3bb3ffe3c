"""Must-show 3: the H bridge's average voltage from switch-state counts equals the per-cycle
simulation of the same gate pattern, dead band and diode conduction included."""

import math

import numpy as np
import pytest

from description.robot import load_robot
from plant.inverter import (GATE_BITS, BridgeCounts, HBridge, InverterConfigError, LegCounts,
                            ShootThroughError, bridge_voltages, count_states,
                            sign_magnitude_voltage, state_count_array)

# The IC's PWM (DESIGN.md, seed 003): 50 MHz clock, 18 kHz triangle carrier, 1.28 us dead band.
CLOCK_HZ = 50e6
PWM_HZ = 18e3
DEAD_BAND_S = 1.28e-6
HALF_PERIOD = round(CLOCK_HZ / PWM_HZ / 2)         # 1389 counts up, 1389 down
DEAD_BAND = round(DEAD_BAND_S * CLOCK_HZ)          # 64 cycles
QUANTUM = round(10e-6 * CLOCK_HZ)                  # the co-simulation's 10 us quantum
MOTOR = load_robot("rvm1").joints[0].motor
VDC = MOTOR.nominal_voltage


def _carrier(periods):
    up = np.arange(HALF_PERIOD)
    return np.tile(np.concatenate([up, HALF_PERIOD - up]), periods)


def _with_dead_band(command, dead_band):
    """High and low gates of a leg: each switch turns on ``dead_band`` cycles after the
    command asks for it, so the other switch is always off first."""
    delayed = np.concatenate([np.full(dead_band, command[0]), command[:-dead_band]]) \
        if dead_band else command
    return command & delayed, ~command & ~delayed


def pwm_gates(duty, periods=3, dead_band=DEAD_BAND, unipolar=False):
    """Gate words of a triangle-carrier PWM for a duty in [-1, 1]."""
    carrier = _carrier(periods)
    compare_a = (1 + duty) / 2 * HALF_PERIOD if not unipolar else max(duty, 0) * HALF_PERIOD
    compare_b = (1 - duty) / 2 * HALF_PERIOD if not unipolar else max(-duty, 0) * HALF_PERIOD
    a_hi, a_lo = _with_dead_band(carrier < compare_a, dead_band)
    b_hi, b_lo = _with_dead_band(carrier < compare_b, dead_band)
    return (a_hi.astype(int) << GATE_BITS["a_hi"] | a_lo.astype(int) << GATE_BITS["a_lo"]
            | b_hi.astype(int) << GATE_BITS["b_hi"] | b_lo.astype(int) << GATE_BITS["b_lo"])


def test_gate_bit_order():
    bridge = HBridge(VDC)
    a_hi, a_lo, b_hi, b_lo = (1 << GATE_BITS[k] for k in ("a_hi", "a_lo", "b_hi", "b_lo"))
    assert (a_hi, a_lo, b_hi, b_lo) == (1, 2, 4, 8)
    assert bridge.cycle_voltages([a_hi | b_lo], 1.0)[0] == VDC
    assert bridge.cycle_voltages([a_lo | b_hi], 1.0)[0] == -VDC
    assert bridge.cycle_voltages([a_lo | b_lo], 1.0)[0] == 0.0
    # Both legs off: the diodes put the DC link against the current.
    assert bridge.cycle_voltages([0], 1.0)[0] == -VDC
    assert bridge.cycle_voltages([0], -1.0)[0] == VDC


@pytest.mark.parametrize("unipolar", [False, True], ids=["bipolar", "unipolar"])
@pytest.mark.parametrize("duty", [-0.93, -0.4, 0.0, 0.17, 0.5, 0.999])
@pytest.mark.parametrize("current", [-2.5, 0.8])
def test_counts_average_equals_per_cycle_voltage(duty, current, unipolar):
    bridge = HBridge(VDC)
    gates = pwm_gates(duty, unipolar=unipolar)
    rng = np.random.default_rng(7)
    windows = [slice(0, 2 * HALF_PERIOD)]                      # one full PWM period
    windows += [slice(s, s + QUANTUM) for s in rng.integers(0, gates.size - QUANTUM, 20)]
    for w in windows:
        per_cycle = bridge.cycle_voltages(gates[w], current).mean()
        assert bridge.average_voltage(count_states(gates[w]), current) == \
            pytest.approx(per_cycle, abs=1e-12 * VDC)


@pytest.mark.parametrize("duty", [-0.6, 0.3])
@pytest.mark.parametrize("current", [-3.0, 3.0])
def test_dead_band_shifts_the_average_against_the_current(duty, current):
    bridge = HBridge(VDC)
    period = slice(0, 2 * HALF_PERIOD)
    with_db = count_states(pwm_gates(duty)[period])
    ideal = count_states(pwm_gates(duty, dead_band=0)[period])
    assert ideal.a.off == ideal.b.off == 0
    shift = bridge.average_voltage(with_db, current) - bridge.average_voltage(ideal, current)
    assert with_db.a.off == with_db.b.off == 2 * DEAD_BAND     # two dead bands per leg
    # In one of each leg's two dead bands the diode holds the level the leg was leaving
    # anyway; in the other it clamps the leg against the current: a loss of one dead band
    # of Vdc per leg and period, against the current's sign.
    lost = 2 * DEAD_BAND
    assert shift == pytest.approx(-math.copysign(VDC * lost / with_db.a.cycles, current),
                                  rel=1e-12)


@pytest.mark.parametrize("duty", [-0.7, 0.25])
@pytest.mark.parametrize("start_current", [-8.0, 8.0])
def test_per_cycle_circuit_simulation_applies_the_counted_average(duty, start_current):
    """Cycle-by-cycle armature simulation (exact RL update, diodes chosen from the current
    of each cycle) applies on average the voltage the counts predict."""
    bridge = HBridge(VDC)
    gates = pwm_gates(duty, periods=1)
    dt = 1.0 / CLOCK_HZ
    decay = math.exp(-dt / MOTOR.electrical_time_constant)
    current, applied = start_current, np.empty(gates.size)
    # Back emf of the operating point where start_current is the mean current, so the
    # ripple stays around it and keeps its sign.
    back_emf = bridge.average_voltage(count_states(gates), start_current) \
        - MOTOR.armature_resistance * start_current
    for k, word in enumerate(gates):
        applied[k] = bridge.cycle_voltages([word], current)[0]
        final = (applied[k] - back_emf) / MOTOR.armature_resistance
        current = final + (current - final) * decay
        assert math.copysign(1, current) == math.copysign(1, start_current)
    assert applied.mean() == pytest.approx(
        bridge.average_voltage(count_states(gates), start_current), abs=1e-12 * VDC)


def test_shoot_through_is_an_error():
    bridge = HBridge(VDC)
    a_both = (1 << GATE_BITS["a_hi"]) | (1 << GATE_BITS["a_lo"]) | (1 << GATE_BITS["b_lo"])
    gates = pwm_gates(0.2)
    gates[100] = a_both
    with pytest.raises(ShootThroughError, match=r"leg A: both switches on .* first at cycle 100"):
        bridge.cycle_voltages(gates, 1.0)
    counts = count_states(gates)
    assert counts.a.shoot_through == 1
    with pytest.raises(ShootThroughError, match=r"leg A: both switches on \(shoot-through\) "
                                                r"in 1 cycle"):
        bridge.average_voltage(counts, 1.0)


def test_bad_counts_and_link_voltage_are_rejected():
    with pytest.raises(InverterConfigError, match=r"dc_link_voltage must be > 0 V, got -24"):
        HBridge(-24)
    bridge = HBridge(VDC)
    with pytest.raises(InverterConfigError, match=r"counts.a and counts.b must cover the same"):
        bridge.average_voltage(BridgeCounts(LegCounts(10, 0, 0), LegCounts(5, 4, 0)), 1.0)
    with pytest.raises(InverterConfigError, match=r"counts.b must be >= 0"):
        bridge.average_voltage(BridgeCounts(LegCounts(10, 0, 0), LegCounts(12, -2, 0)), 1.0)


def test_vectorised_average_equals_the_per_bridge_one():
    bridge = HBridge(VDC)
    rng = np.random.default_rng(11)
    duties = rng.uniform(-1, 1, 5)
    currents = np.array([-2.0, 0.0, 1.5, -0.3, 4.0])
    start = int(rng.integers(0, 2 * HALF_PERIOD))
    counts = [count_states(pwm_gates(d)[start:start + QUANTUM]) for d in duties]
    expected = [bridge.average_voltage(c, i) for c, i in zip(counts, currents)]
    np.testing.assert_allclose(bridge_voltages(state_count_array(counts), currents, VDC),
                               expected, rtol=1e-15, atol=1e-12)


def test_vectorised_average_rejects_bad_counts():
    good = state_count_array([BridgeCounts(LegCounts(10, 0, 0), LegCounts(0, 10, 0))] * 2)
    shoot = good.copy()
    shoot[1, 1, 3] = 2
    with pytest.raises(ShootThroughError, match=r"bridge 1 leg B: both switches on "
                                                r"\(shoot-through\) in 2 cycle"):
        bridge_voltages(shoot, [1.0, 1.0], VDC)
    uneven = good.copy()
    uneven[0, 0, 1] = 12
    with pytest.raises(InverterConfigError, match=r"state_counts\[0\]: legs A and B must cover "
                                                  r"the same number"):
        bridge_voltages(uneven, [1.0, 1.0], VDC)
    negative = good.copy()
    negative[1, 0, 2] = -1
    with pytest.raises(InverterConfigError, match=r"state_counts\[1, 0\] must be >= 0"):
        bridge_voltages(negative, [1.0, 1.0], VDC)


def test_vectorised_average_fills_out_and_checks_shapes():
    counts = state_count_array([BridgeCounts(LegCounts(7, 3, 0), LegCounts(0, 8, 2))] * 3)
    currents = np.array([1.0, -1.0, 0.5])
    expected = bridge_voltages(counts, currents, VDC)
    out = np.empty(3)
    assert bridge_voltages(counts, currents, np.full(3, VDC), out=out) is out
    np.testing.assert_array_equal(out, expected)
    with pytest.raises(InverterConfigError, match=r"currents must have shape \(3,\), "
                                                  r"got \(2,\)"):
        bridge_voltages(counts, currents[:2], VDC)
    with pytest.raises(InverterConfigError, match=r"out must be a contiguous float array of "
                                                  r"shape \(3,\), got float64 \(4,\)"):
        bridge_voltages(counts, currents, VDC, out=np.empty(4))


def test_sign_magnitude_pwm_averages_with_the_dead_band_following_the_current():
    half, dead, dc = 1389, 64, 24.0
    duty = np.array([half, 0.0, 500.0, 500.0, -500.0])
    current = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
    v = sign_magnitude_voltage(duty, current, half, dead, dc)
    # full on; off; current out of leg A: the dead bands sit low; into leg A: high
    expected = [dc, 0.0, dc * (1000 - dead) / (2 * half), dc * (1000 + dead) / (2 * half),
                -dc * (1000 - dead) / (2 * half)]
    np.testing.assert_allclose(v, expected, rtol=1e-12)
