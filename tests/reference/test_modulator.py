"""The float reference of the IC's PWM, pulse by pulse (:mod:`reference.modulator`)."""

import numpy as np
import pytest

from hdl.models.pwm import PWMModel, simulate
from plant.inverter import bridge_voltages, count_states, sign_magnitude_voltage, \
    state_count_array
from reference.modulator import leg_intervals, switched_voltage

P, DEAD, DC = 1389, 64, 24.0


def _corner_duties():
    return np.array([0.0, 1.0, 31.5, 32.0, 33.0, 100.0, 694.5, P - 33, P - 32, P - 31.5,
                     P - 1, P, -1.0, -32.0, -33.0, -700.0, -(P - 20), -P])


def test_a_whole_period_is_the_averaged_modulator():
    rng = np.random.default_rng(3)
    duty = np.concatenate([rng.uniform(-P, P, 500), _corner_duties()])
    for current in (rng.normal(0.0, 1.0, len(duty)), np.zeros(len(duty))):
        assert np.allclose(switched_voltage(duty, current, 0, 2 * P, P, DEAD, DC),
                           sign_magnitude_voltage(duty, current, P, DEAD, DC), atol=1e-12)


def test_the_parts_of_a_period_add_up_to_it():
    rng = np.random.default_rng(4)
    duty, current = rng.uniform(-P, P, 50), rng.normal(0.0, 1.0, 50)
    cuts = np.concatenate([[0], np.sort(rng.uniform(0, 2 * P, 6)), [2 * P]])
    total = sum(switched_voltage(duty, current, a, b - a, P, DEAD, DC) * (b - a)
                for a, b in zip(cuts[:-1], cuts[1:]))
    assert np.allclose(total / (2 * P), switched_voltage(duty, current, 0, 2 * P, P, DEAD, DC))


def test_the_pulse_sits_on_the_carrier_peak():
    duty, current = np.array([P / 2, -P / 2]), np.array([0.0, 0.0])
    at_peak = switched_voltage(duty, current, P - 100, 200, P, DEAD, DC)
    at_bottom = switched_voltage(duty, current, 0, 200, P, DEAD, DC)
    assert np.allclose(at_peak, [DC, -DC]) and np.allclose(at_bottom, 0.0)
    high, off = leg_intervals(P / 2, P, DEAD)
    assert high == [(P / 2 + DEAD, 3 * P / 2)] and off[0] == (P / 2, P / 2 + DEAD)


@pytest.mark.parametrize("duty", [500, -500, 20, -20, 40, P - 20, P - 40, P, -P, 0])
@pytest.mark.parametrize("current", [1.0, -1.0])
def test_windows_of_a_period_are_the_bit_true_pwm_gates(duty, current):
    """Windows of 500 cycles (the run's quantum) of the third period at one duty: the
    voltage of the bit-true PWM model's gates through the plant's bridge equals the float
    reference's, to the cycle."""
    model = PWMModel(half_period=P, dead_time=DEAD)
    n = 3 * 2 * P + 2
    trace = simulate(model, [duty] * n, [1] * n, [0] * n)
    bottoms = np.flatnonzero(trace.sync)
    start = bottoms[2]
    for a in range(0, 2 * P, 500):
        b = min(a + 500, 2 * P)
        counts = state_count_array([count_states(trace.gates[start + a:start + b])])
        gates_v = bridge_voltages(counts, np.array([current]), DC)
        ref_v = switched_voltage([duty], [current], a, b - a, P, DEAD, DC)
        assert gates_v == pytest.approx(ref_v, abs=1e-12), (a, b)


def test_an_interval_outside_one_period_is_refused():
    with pytest.raises(ValueError, match=r"must lie within one carrier period \[0, 2778\)"):
        switched_voltage([0.0], [0.0], 2700, 100, P, DEAD, DC)
