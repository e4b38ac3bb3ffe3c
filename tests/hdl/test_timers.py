"""LoopTimer: strobe periods and phase measured in simulation against its properties."""

import math

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.sim import Simulator

from hdl.timers import LoopTimer


# Seed 003's loop rates, as quoted there (rounded down to whole hertz), and the 50 MHz
# clock they are derived from (DESIGN.md: 50e6 / 2**15 and 50e6 / 2**16).
SEED_CLK_FREQ = 50e6
SEED_SPEED_HZ = 1525
SEED_POS_HZ = 762
SEED_RATE_TOLERANCE = 1e-3


def measure_ticks(dut, pos_ticks):
    """Cycle indices (reset = cycle 0) of the strobes, until ``pos_ticks`` position ticks
    and the speed tick following the last one have been seen."""
    speed_at, pos_at = [], []

    async def bench(ctx):
        cycle = 0
        async for _clk, _rst, speed, pos in ctx.tick().sample(dut.speed_tick, dut.pos_tick):
            if speed:
                speed_at.append(cycle)
            if pos:
                pos_at.append(cycle)
            if len(pos_at) >= pos_ticks and speed_at[-1] >= pos_at[-1]:
                return
            cycle += 1

    sim = Simulator(dut)
    sim.add_clock(1 / dut.clk_freq)
    sim.add_testbench(bench)
    sim.run()
    return np.array(speed_at), np.array(pos_at)


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])   # 100 MHz: registered strobes
@pytest.mark.parametrize("kwargs", [
    {},
    {"speed_log2": 4, "pos_ratio": 1, "pos_lead": 0},
    {"speed_log2": 4, "pos_ratio": 1, "pos_lead": 15},    # a position tick in cycle 0
    {"speed_log2": 4, "pos_ratio": 3, "pos_lead": 5},
    {"speed_log2": 5, "pos_ratio": 4, "pos_lead": 31},
    {"speed_log2": 6, "pos_ratio": 7, "pos_lead": 1},
])
def test_periods_and_phase(kwargs, clk_freq):
    dut = LoopTimer(clk_freq, **kwargs)
    speed_at, pos_at = measure_ticks(dut, pos_ticks=3)
    assert np.all(np.diff(speed_at) == dut.speed_period)
    assert np.all(np.diff(pos_at) == dut.pos_period)
    # The documented phase after reset.
    assert speed_at[0] == dut.speed_period - 1
    assert pos_at[0] == dut.pos_period - 1 - dut.pos_lead
    # Each position tick leads a speed tick by pos_lead cycles, and that speed tick is the
    # pos_ratio-th one: the position loop feeds every pos_ratio-th speed evaluation.
    fed = np.searchsorted(speed_at, pos_at)
    assert np.array_equal(speed_at[fed] - pos_at, np.full(len(pos_at), dut.pos_lead))
    assert np.all((fed + 1) % dut.pos_ratio == 0)
    # Measured rates are the properties.
    assert dut.clk_freq / np.diff(speed_at)[0] == dut.speed_hz
    assert dut.clk_freq / np.diff(pos_at)[0] == dut.pos_hz


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")  # properties only
def test_seed_rates():
    dut = LoopTimer(SEED_CLK_FREQ)
    # The seed's figures are the exact rates rounded down to whole hertz ...
    assert math.floor(dut.speed_hz) == SEED_SPEED_HZ
    assert math.floor(dut.pos_hz) == SEED_POS_HZ
    # ... and the speed rate is within 0.1 % of the quoted figure. The position rate,
    # 762.94 Hz, is 0.12 % above its quoted 762 Hz; within 0.1 % it is half the speed rate.
    assert abs(dut.speed_hz / SEED_SPEED_HZ - 1) < SEED_RATE_TOLERANCE
    assert abs(dut.pos_hz / (SEED_SPEED_HZ / 2) - 1) < SEED_RATE_TOLERANCE


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")  # properties only
def test_clock_frequency_only_scales_rates():
    slow, fast = LoopTimer(25e6), LoopTimer(50e6)
    assert slow.speed_period == fast.speed_period
    assert slow.speed_hz * 2 == fast.speed_hz


@pytest.mark.parametrize("args, kwargs, match", [
    ((0,), {}, r"clk_freq .*> 0"),
    ((-50e6,), {}, r"clk_freq .*> 0"),
    ((float("nan"),), {}, r"clk_freq .*> 0"),
    (("50e6",), {}, r"clk_freq .*> 0"),
    ((), {"speed_log2": 3}, r"speed_log2 .*\[4, 32\]"),
    ((), {"speed_log2": 33}, r"speed_log2 .*\[4, 32\]"),
    ((), {"speed_log2": 15.0}, r"speed_log2 .*\[4, 32\]"),
    ((), {"pos_ratio": 0}, r"pos_ratio .*\[1, 1024\]"),
    ((), {"pos_ratio": 1025}, r"pos_ratio .*\[1, 1024\]"),
    ((), {"speed_log2": 4, "pos_lead": 16}, r"pos_lead .*\[0, 15\]"),
    ((), {"pos_lead": -1}, r"pos_lead .*\[0, 32767\]"),
])
def test_bad_parameters(rejects, args, kwargs, match):
    rejects(lambda: LoopTimer(*args, **kwargs), match)


def test_converts_to_verilog():
    text = verilog.convert(LoopTimer(), name="loop_timer")
    assert "module loop_timer" in text
