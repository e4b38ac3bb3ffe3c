"""cocotb testbench of the PWM at the seed's 50 MHz / 18 kHz / 64-cycle dead band, measured
on the gate outputs and compared cycle by cycle with the Python model."""

import os
import random

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, RisingEdge

from hdl.models.pwm import PWMModel, on_cycles, simulate
from verification import GateTrace


CLOCK_NS = 20


@cocotb.test()
async def gates_match_model_and_rules(dut):
    half, dead = int(os.environ["PWM_HALF"]), int(os.environ["PWM_DEAD"])
    periods = int(os.environ.get("PWM_PERIODS", "8"))
    model = PWMModel(half_period=half, dead_time=dead)
    period = model.period
    rng = random.Random(5)
    n = periods * period
    duty, en, brake = [], [], []
    d, e, b = half // 3, 1, 0
    for k in range(n):
        if rng.random() < 3 / period:      # a few changes per period, at random phases
            d = rng.choice([0, 1, -1, half, -half, half + 50, rng.randint(-half, half)])
        if k > 2 * period and rng.random() < 0.3 / period:
            e ^= 1
        if k > 2 * period and rng.random() < 0.2 / period:
            b ^= 1
        duty.append(d)
        en.append(e)
        brake.append(b)
    # Quiet periods at the end with a constant duty, for the on-time measurement.
    steady = half // 2 + 7
    quiet = 4 * period
    duty[-quiet:] = [steady] * quiet
    en[-quiet:] = [1] * quiet
    brake[-quiet:] = [0] * quiet
    want = simulate(model, duty, en, brake)

    Clock(dut.clk, CLOCK_NS, unit="ns").start(start_high=False)
    dut.rst.value = 1
    dut.duty.value, dut.en.value, dut.brake.value = 0, 0, 0
    await RisingEdge(dut.clk)
    await RisingEdge(dut.clk)
    await FallingEdge(dut.clk)
    dut.rst.value = 0
    gates, syncs = [], []
    for k in range(n):
        gates.append(int(dut.gates.value))
        syncs.append(int(dut.sync.value))
        dut.duty.value, dut.en.value, dut.brake.value = duty[k], en[k], brake[k]
        await RisingEdge(dut.clk)
        await FallingEdge(dut.clk)

    bad = [k for k in range(n) if gates[k] != want.gates[k] or syncs[k] != want.sync[k]]
    assert not bad, f"{len(bad)} cycles differ from the model, first at {bad[:5]}"

    trace = GateTrace.of(gates)
    # No shoot-through, ever.
    for leg in trace.legs:
        assert not leg.shoot_through, \
            f"both switches of leg {leg.name} on in cycle {leg.shoot_through[0]}"
    # Dead band on every edge of both legs: from one switch off to the other on.
    for leg in trace.legs:
        for k, band, switch in leg.dead_bands:
            assert band >= dead, f"dead band {band} < {dead} on leg {leg.name} at cycle {k}"
    # Carrier frequency from the sync pulses.
    starts = [k for k, s in enumerate(syncs) if s]
    assert {b - a for a, b in zip(starts, starts[1:])} == {period}
    freq = 1e9 / (CLOCK_NS * period)
    assert abs(freq - float(os.environ["PWM_FREQ"])) / float(os.environ["PWM_FREQ"]) < 1e-3
    # Duty mapping exact to the count, on the gates, over a period whose predecessor had
    # the same duty (so no edge of the window carries a dead band from an older state).
    first = next(s for s in starts if s >= n - quiet + period)
    window = gates[first + 1:first + 1 + period]   # gates are registered: one cycle late
    measured = tuple(sum(bits >> i & 1 for bits in window) for i in range(4))
    assert measured == tuple(on_cycles(steady, half_period=half, dead_time=dead))
    assert measured[0] + dead == 2 * steady
