"""SpeedEstimator gateware against a Python integer model, bit for bit."""

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.sim import Simulator

from hdl.fixed import Q, saturate_int
from hdl.speed import SpeedEstimator


# Clock used for the simulations: the IC's system clock (its value only names the time axis).
CLK_FREQ = 50e6

# (pos_width, width): the IC's widths, small ones that saturate often, and the widest
# output, which must never saturate.
WIDTHS = [(32, 16), (8, 4), (12, 6), (16, 17)]


def speed_model(positions, strobes, *, pos_width, width):
    """Integer model: per cycle (speed, valid, overflow) as read after each clock edge."""
    fmt = Q(width - 1, 0)
    previous = speed = 0
    out = []
    for position, strobe in zip(positions, strobes):
        valid = overflow = False
        if strobe:
            speed, overflow = saturate_int(int(position) - previous, fmt)
            previous = int(position)
            valid = True
        out.append((speed, valid, overflow))
    return np.array(out, dtype=np.int64).T


def position_sequence(rng, n, pos_width, width):
    """Random walk of a saturating position, with speeds up to beyond the output range,
    rests at both limits and occasional jumps anywhere (a preset)."""
    fmt = Q(pos_width - 1, 0)
    reach = 1 << width
    steps = rng.integers(-reach, reach + 1, n) // rng.choice([1, 4, 64], n)
    positions = np.empty(n, dtype=np.int64)
    position = 0
    for k in range(n):
        roll = rng.random()
        if roll < 0.01:
            position = int(rng.integers(fmt.min_raw, fmt.max_raw + 1))
        elif roll < 0.02:
            position = int(rng.choice([fmt.min_raw, fmt.max_raw]))
        else:
            position, _ = saturate_int(position + int(steps[k]), fmt)
        positions[k] = position
    return positions


def simulate_hdl(dut, positions, strobes):
    n = len(positions)
    out = np.zeros((3, n), dtype=np.int64)

    async def bench(ctx):
        for k in range(n):
            ctx.set(dut.position, int(positions[k]))
            ctx.set(dut.strobe, int(strobes[k]))
            await ctx.tick()
            out[:, k] = [ctx.get(dut.speed), ctx.get(dut.valid), ctx.get(dut.overflow)]

    sim = Simulator(dut)
    sim.add_clock(1 / CLK_FREQ)
    sim.add_testbench(bench)
    sim.run()
    return out


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("pos_width, width", WIDTHS)
def test_matches_integer_model(pos_width, width, pipelined):
    dut = SpeedEstimator(pos_width=pos_width, width=width, pipelined=pipelined)
    rng = np.random.default_rng(pos_width * 100 + width)
    n = 3000
    positions = position_sequence(rng, n, pos_width, width)
    # Strobes at random intervals, back-to-back ones included.
    strobes = (rng.random(n) < 0.3).astype(int)
    got = simulate_hdl(dut, positions, strobes)
    want = speed_model(positions, strobes, pos_width=pos_width, width=width)
    if pipelined:
        # The same outputs, one cycle later (the reset state for the first cycle).
        want = np.concatenate([np.zeros((3, 1), dtype=np.int64), want[:, :-1]], axis=1)
    for row, name in enumerate(("speed", "valid", "overflow")):
        bad = np.flatnonzero(got[row] != want[row])
        assert bad.size == 0, f"{name} differs at cycle {bad[0]}: {got[row][bad[0]]} != {want[row][bad[0]]}"

    speed, valid, overflow = got
    strobe_at = np.flatnonzero(strobes)
    # valid follows each strobe after the documented latency.
    assert np.array_equal(np.flatnonzero(valid), strobe_at + dut.latency - 1)
    if width <= pos_width:
        # Both signs saturate, and a saturated speed sits exactly at a limit.
        fmt = dut.speed_format
        assert set(speed[overflow == 1]) == {fmt.min_raw, fmt.max_raw}
    else:
        assert not overflow.any()


def test_speed_held_between_strobes():
    dut = SpeedEstimator(pos_width=16, width=16)
    period = 5
    positions = np.repeat(np.arange(0, 100, 7), period)
    strobes = (np.arange(len(positions)) % period == 0).astype(int)
    speed, valid, _ = simulate_hdl(dut, positions, strobes)
    step = positions[period] - positions[0]
    # The first strobe measures from the reset reference 0 (here also the start).
    updates = speed[valid == 1]
    assert updates[0] == positions[0] and np.all(updates[1:] == step)
    # Between updates the output holds.
    changes = np.flatnonzero(np.diff(speed)) + 1
    assert set(changes) <= set(np.flatnonzero(valid))


@pytest.mark.parametrize("kwargs, match", [
    ({"pos_width": 1}, r"pos_width .*\[2, 64\]"),
    ({"pos_width": 65}, r"pos_width .*\[2, 64\]"),
    ({"pos_width": 8, "width": 10}, r"width .*\[2, 9\]"),
    ({"width": 1}, r"width .*\[2, 33\]"),
    ({"width": "16"}, r"width .*\[2, 33\]"),
])
def test_bad_parameters(rejects, kwargs, match):
    rejects(lambda: SpeedEstimator(**kwargs), match)


def test_converts_to_verilog():
    text = verilog.convert(SpeedEstimator(), name="speed")
    assert "module speed" in text


@pytest.mark.parametrize("pos_width, width", [(32, 16), (8, 4)])
def test_shared_estimates_are_each_axis_model_sampled_in_turn(pos_width, width):
    """One subtractor for ``n`` axes (the shared servo at 50 MHz): axis ``k`` samples its
    position ``k`` cycles after the strobe and shows the lone estimator's count difference
    (0 as the first reference after reset, saturated with ``overflow``) ``latency`` cycles
    after that sample, bit for bit, each axis on its own position sequence."""
    from description.plan import SpeedPlan
    from hdl.speed import SpeedEstimates

    n = 4
    plan = SpeedPlan(pos_width=pos_width, width=width, shared=True)
    assert plan.latency == 2
    dut = SpeedEstimates(plan=plan, n=n)
    rng = np.random.default_rng(7 + width)
    cycles = 3000
    positions = [position_sequence(rng, cycles, pos_width, width) for _ in range(n)]
    # Strobes at random intervals, at least the n cycles of sampling apart.
    strobes, last = np.zeros(cycles, dtype=int), -n
    for t in range(cycles - n - 2):
        if t - last >= n and rng.random() < 0.2:
            strobes[t], last = 1, t
    got = np.zeros((n, 3, cycles), dtype=np.int64)

    async def bench(ctx):
        for t in range(cycles):
            for k in range(n):
                ctx.set(dut.ch[k].position, int(positions[k][t]))
            ctx.set(dut.strobe, int(strobes[t]))
            await ctx.tick()
            for k in range(n):
                c = dut.ch[k]
                got[k, :, t] = [ctx.get(c.speed), ctx.get(c.valid), ctx.get(c.overflow)]

    sim = Simulator(dut)
    sim.add_clock(1 / CLK_FREQ)
    sim.add_testbench(bench)
    sim.run()
    seen_overflow = 0
    for k in range(n):
        # Axis k's samples are the strobes moved k cycles on; the model's outputs of a
        # lone estimator strobed then, one cycle later (latency 2 against 1).
        sampled = np.roll(strobes, k)
        want = speed_model(positions[k], sampled, pos_width=pos_width, width=width)
        want = np.concatenate([np.zeros((3, 1), dtype=np.int64), want[:, :-1]], axis=1)
        for row, name in enumerate(("speed", "valid", "overflow")):
            bad = np.flatnonzero(got[k, row] != want[row])
            assert bad.size == 0, (f"axis {k} {name} differs at cycle {bad[0]}: "
                                   f"{got[k, row][bad[0]]} != {want[row][bad[0]]}")
        assert np.array_equal(np.flatnonzero(got[k, 1]),
                              np.flatnonzero(strobes) + k + plan.latency - 1)
        seen_overflow += got[k, 2].sum()
    assert strobes.sum() > 100 and seen_overflow > 10
