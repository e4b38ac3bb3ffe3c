"""The speed feedforward terms' datapath (:class:`hdl.feedforward.FeedforwardTerms`): each
axis's term is the model's ``clip(round(FF_GAIN * src))``, out exactly ``latency`` cycles after
the axis is taken, whatever the order of the takes, and no other axis's term moves."""

import gc
import random
import warnings

import pytest
from amaranth.hdl import UnusedElaboratable
from amaranth.sim import Simulator

from description.fixed import Rounding, shift_round
from description.plan import AxisPlan
from description.regmap import SPEED_REF_FORMAT
from hdl.feedforward import FeedforwardTerms, source_width
from hdl.loops import GAIN_FORMAT


def model_term(src, gain):
    """The term and its clip flag as :mod:`hdl.models.axis` forms them."""
    limit = SPEED_REF_FORMAT.max_raw
    raw = shift_round(gain * src, GAIN_FORMAT.frac_bits, Rounding.NEAREST)
    return max(-limit, min(limit, raw)), abs(raw) > limit


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_terms_of_axes_taken_in_any_order_are_the_models_on_time(clk_freq):
    plan = AxisPlan(clk_freq)
    n = 3
    dut = FeedforwardTerms(plan=plan, n=n)
    assert dut.latency == plan.pos_loop.latency
    width = source_width(plan)
    rng = random.Random(5)
    checked, clipped, forced = 0, 0, 0

    def source():
        # Every length, and often around the product's 37 bits and the widest.
        bits = rng.choice([rng.randint(1, width - 1), 36, 37, 38, width - 1])
        return rng.choice([-1, 1]) * rng.randint(0, (1 << bits) - 1)

    async def bench(ctx):
        nonlocal checked, clipped, forced
        await ctx.tick().repeat(2)
        for burst in range(60):
            # A burst: some axes taken back to back in a random order (with a gap now and
            # then), each with a new source and gain set at its take and held.
            order = rng.sample(range(n), rng.randint(1, n))
            takes = []
            for k in order:
                src, gain = source(), rng.choice([0, 1, rng.randint(0, GAIN_FORMAT.max_raw),
                                                   GAIN_FORMAT.max_raw])
                ctx.set(dut.ch[k].source, src)
                ctx.set(dut.ch[k].gain, gain)
                ctx.set(dut.issue, 1)
                ctx.set(dut.index, k)
                await ctx.tick()
                ctx.set(dut.issue, 0)
                takes.append((k, src, gain))
                if rng.random() < 0.3:
                    await ctx.tick()
            # Every term out latency cycles after the last take (the exact cycle is checked
            # below); the axes not taken keep theirs.
            before = {k: (ctx.get(dut.ch[k].term), ctx.get(dut.ch[k].over)) for k in range(n)}
            await ctx.tick().repeat(dut.latency)
            for k, src, gain in takes:
                want = model_term(src, gain)
                assert (ctx.get(dut.ch[k].term), ctx.get(dut.ch[k].over)) == want, \
                    f"burst {burst}: axis {k} source {src} gain {gain}"
                checked += 1
                clipped += want[1]
                forced += abs(src) >= 1 << 36 and gain != 0
            for k in set(range(n)) - {k for k, _, _ in takes}:
                assert (ctx.get(dut.ch[k].term), ctx.get(dut.ch[k].over)) == before[k]

        # The timing: a take's term is out exactly latency cycles after it, not before.
        for k in range(n):
            src, gain = 12345 * (k + 1), 4096
            ctx.set(dut.ch[k].source, src)
            ctx.set(dut.ch[k].gain, gain)
            ctx.set(dut.issue, 1)
            ctx.set(dut.index, k)
            await ctx.tick()
            ctx.set(dut.issue, 0)
            old = ctx.get(dut.ch[k].term)
            assert old != src
            for _ in range(dut.latency - 1):
                assert ctx.get(dut.ch[k].term) == old
                await ctx.tick()
            assert ctx.get(dut.ch[k].term) == src

    sim = Simulator(dut)
    sim.add_clock(1 / clk_freq)
    sim.add_testbench(bench)
    sim.run()
    assert checked > 100 and clipped > 10 and forced > 3


def test_feedforward_terms_checked(rejects):
    plan = AxisPlan()
    rejects(lambda: FeedforwardTerms(plan=plan, n=0), r"n must be an integer in \[1, 64\]")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        with pytest.raises(TypeError, match=r"plan must be an AxisPlan, not 'axis'"):
            FeedforwardTerms(plan="axis", n=2)
        gc.collect()
