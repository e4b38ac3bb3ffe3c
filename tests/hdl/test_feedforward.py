"""The speed feedforward's shared datapath (:class:`hdl.feedforward.FeedforwardTerms`): each
axis's speed reference is the model's ``clip(loop output + clip(round(FF_GAIN * src)))``, out
exactly ``out_latency`` cycles after the axis is taken, whatever the order of the takes."""

import gc
import random
import warnings

import pytest
from amaranth.hdl import UnusedElaboratable
from amaranth.sim import Simulator

from description.fixed import Rounding, shift_round
from description.plan import AxisPlan
from description.regmap import FF_SOURCES, SPEED_REF_FORMAT
from hdl.feedforward import FeedforwardTerms, TorqueSums, torque_width
from hdl.loops import GAIN_FORMAT


def model(src, gain, loop_out):
    """The speed reference and its two clip flags as :mod:`hdl.models.axis` forms them."""
    limit = SPEED_REF_FORMAT.max_raw
    raw = shift_round(gain * src, GAIN_FORMAT.frac_bits, Rounding.NEAREST)
    term = max(-limit, min(limit, raw))
    total = loop_out + term
    return max(-limit, min(limit, total)), abs(raw) > limit, abs(total) > limit


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_sums_of_axes_taken_in_any_order_are_the_models_on_time(clk_freq):
    """Takes one per cycle (with gaps) of axes in a random order, each with a new source
    (every kind, differences of every length) and gain set at its take and held while it is
    in flight: in the cycle ``out_latency`` after
    each take the channels show that axis's sum with the loop output given ``latency``
    cycles after the take, and its flags, as the model's."""
    plan = AxisPlan(clk_freq)
    n = 3
    dut = FeedforwardTerms(plan=plan, n=n)
    assert dut.latency == plan.pos_loop.latency
    assert dut.out_latency == dut.latency + (1 if plan.pipelined else 0)
    out_limit = plan.pos_loop.out_limit
    rng = random.Random(5)
    counts = dict(checked=0, term_over=0, total_over=0, forced=0)

    shift = plan.ff_delta_shift
    position_max = (1 << 31) - 1

    def inputs():
        """A kind of source and what it is formed from; the model's source."""
        kind = rng.choice([FF_SOURCES["ic"], FF_SOURCES["ic"], FF_SOURCES["firmware"],
                           FF_SOURCES["off"], 3])
        # Differences of every length, and often around the product's 37 bits (2**29
        # counts and more after the shift) and the widest.
        bits = rng.choice([rng.randint(1, 32), 36 - shift, 37 - shift, 38 - shift, 32])
        delta = rng.choice([-1, 1]) * rng.randint(0, (1 << bits) - 1)
        before = rng.randint(max(-position_max - 1, -position_max - 1 - delta),
                             min(position_max, position_max - delta))
        command = before + delta
        ff_cmd = rng.randint(SPEED_REF_FORMAT.min_raw, SPEED_REF_FORMAT.max_raw)
        src = {FF_SOURCES["ic"]: delta << shift, FF_SOURCES["firmware"]: ff_cmd}.get(kind, 0)
        return dict(command=command, before=before, ff_cmd=ff_cmd, kind=kind), src

    async def bench(ctx):
        await ctx.tick().repeat(2)
        schedule = {}           # cycle -> (axis, source, gain, loop output)
        busy = {}               # axis -> last cycle its sources must hold
        horizon = 800
        for cycle in range(horizon + dut.out_latency + 1):
            take = None
            if cycle < horizon and rng.random() < 0.7:
                k = rng.randrange(n)
                if busy.get(k, -1) < cycle:
                    given, src = inputs()
                    gain = rng.choice([0, 1, rng.randint(0, GAIN_FORMAT.max_raw),
                                       GAIN_FORMAT.max_raw])
                    out = rng.choice([rng.randint(-out_limit, out_limit), out_limit,
                                      -out_limit, 0])
                    take = (k, src, gain, out)
                    schedule[cycle] = take
                    busy[k] = cycle + dut.out_latency
                    # (The 100 MHz build takes the source the axis formed.)
                    for name, value in ({"source": src} if plan.pipelined else given).items():
                        ctx.set(getattr(dut.ch[k], name), value)
                    ctx.set(dut.ch[k].gain, gain)
            # Any index when no axis is taken: the datapath's result is then not used.
            ctx.set(dut.index, take[0] if take else rng.randrange(n))
            fed = schedule.get(cycle - dut.latency)
            ctx.set(dut.loop_out, fed[3] if fed else rng.randint(-out_limit, out_limit))
            shown = schedule.get(cycle - dut.out_latency)
            if shown is not None:
                k, src, gain, out = shown
                want = model(src, gain, out)
                for c in dut.ch:
                    got = (ctx.get(c.total), ctx.get(c.term_over), ctx.get(c.total_over))
                    assert got == want, f"cycle {cycle}: axis {k} {shown}"
                counts["checked"] += 1
                counts["term_over"] += want[1]
                counts["total_over"] += want[2] and not want[1]
                counts["forced"] += abs(src) >= 1 << 36 and gain != 0
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1 / clk_freq)
    sim.add_testbench(bench)
    sim.run()
    assert counts["checked"] > 150, counts
    assert counts["term_over"] > 10 and counts["total_over"] > 5 and counts["forced"] > 3, counts


def test_serial_terms_sample_at_the_take_and_difference_the_axis_last_command():
    """The serial build's datapath (the shared servo at 50 MHz): axes taken one evaluation at
    a time in a random order, ``index`` held from the take to the result as the position
    loops' datapath holds it. The command (``command``) and ``ff_cmd`` count as they are in
    the take's cycle, the gain (``gain``, read from a memory at the take) as it is in the
    cycle after (every axis's change in every other cycle, and the command's and the gain's
    ports', must not matter), and ``ic``'s difference is from the command of the axis's last
    take (0 before its first: the memory's words start at 0); in the cycle ``out_latency``
    after each take the channels show the model's sum."""
    plan = AxisPlan(50e6, serial_loops=True)
    assert plan.pos_loop.serial
    n = 3
    dut = FeedforwardTerms(plan=plan, n=n)
    latency = dut.out_latency
    assert latency == dut.latency == plan.pos_loop.latency
    out_limit = plan.pos_loop.out_limit
    shift = plan.ff_delta_shift
    position_max = (1 << 31) - 1
    rng = random.Random(9)
    counts = dict(checked=0, ic=0, term_over=0, total_over=0, forced=0)
    last = [0] * n               # the command of each axis's last take

    def any_gain():
        return rng.choice([0, 1, rng.randint(0, GAIN_FORMAT.max_raw), GAIN_FORMAT.max_raw])

    def any_ff():
        return rng.randint(SPEED_REF_FORMAT.min_raw, SPEED_REF_FORMAT.max_raw)

    async def bench(ctx):
        await ctx.tick().repeat(2)
        index = 0
        for _ in range(250):
            k = rng.randrange(n)
            kind = rng.choice([FF_SOURCES["ic"], FF_SOURCES["ic"], FF_SOURCES["firmware"],
                               FF_SOURCES["off"], 3])
            bits = rng.choice([rng.randint(1, 32), 36 - shift, 37 - shift, 38 - shift, 32])
            delta = rng.choice([-1, 1]) * rng.randint(0, (1 << bits) - 1)
            command = max(-position_max - 1, min(position_max, last[k] + delta))
            ff_cmd, gain = any_ff(), any_gain()
            out = rng.choice([rng.randint(-out_limit, out_limit), out_limit, -out_limit, 0])
            src = {FF_SOURCES["ic"]: (command - last[k]) << shift,
                   FF_SOURCES["firmware"]: ff_cmd}.get(kind, 0)
            want = model(src, gain, out)
            # The take.
            index = k
            ctx.set(dut.take, 1)
            ctx.set(dut.index, k)
            ctx.set(dut.command, command)
            ctx.set(dut.ch[k].kind, kind)
            ctx.set(dut.gain, any_gain())
            for j, c in enumerate(dut.ch):
                ctx.set(c.ff_cmd, ff_cmd if j == k else any_ff())
            last[k] = command
            for cycle in range(1, latency + 1 + rng.randrange(3)):
                await ctx.tick()
                ctx.set(dut.take, 0)
                ctx.set(dut.command, rng.randint(-position_max - 1, position_max))
                ctx.set(dut.gain, gain if cycle == 1 else any_gain())
                for c in dut.ch:
                    ctx.set(c.ff_cmd, any_ff())
                ctx.set(dut.loop_out, out if cycle == dut.latency
                        else rng.randint(-out_limit, out_limit))
                if cycle == latency:
                    for c in dut.ch:
                        got = (ctx.get(c.total), ctx.get(c.term_over), ctx.get(c.total_over))
                        assert got == want, f"axis {k}: {kind} {command} {src} {gain} {out}"
                    counts["checked"] += 1
                    counts["ic"] += kind == FF_SOURCES["ic"] and src != 0
                    counts["term_over"] += want[1]
                    counts["total_over"] += want[2] and not want[1]
                    counts["forced"] += abs(src) >= 1 << 36 and gain != 0
            ctx.set(dut.index, rng.randrange(n) if rng.random() < 0.3 else index)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1 / 50e6)
    sim.add_testbench(bench)
    sim.run()
    assert counts["checked"] == 250, counts
    assert counts["ic"] > 50 and counts["term_over"] > 10 and counts["total_over"] > 5, counts
    assert counts["forced"] > 3, counts


def test_feedforward_terms_checked(rejects):
    plan = AxisPlan()
    rejects(lambda: FeedforwardTerms(plan=plan, n=0), r"n must be an integer in \[1, 64\]")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        with pytest.raises(TypeError, match=r"plan must be an AxisPlan, not 'axis'"):
            FeedforwardTerms(plan="axis", n=2)
        gc.collect()


@pytest.mark.parametrize("clk_freq,current_loop", [(50e6, False), (100e6, False),
                                                   (50e6, True)])
def test_torque_sums_are_the_clipped_sums_of_the_axis_named(clk_freq, current_loop):
    """Every cycle a loop output and the axis it belongs to: ``latency`` cycles later the
    channels show ``clip(loop output + that axis's offset)`` and whether it clipped."""
    plan = AxisPlan(clk_freq, current_loop=current_loop)
    n = 3
    dut = TorqueSums(plan=plan, n=n)
    assert dut.latency == (2 if plan.pipelined else 0)
    assert plan.spd_out_latency == plan.spd_loop.latency + dut.latency + 1
    limit = plan.spd_loop.out_limit
    half = 1 << (torque_width(plan) - 1)
    rng = random.Random(11)
    fed, clipped = [], 0

    async def bench(ctx):
        nonlocal clipped
        for cycle in range(300):
            offsets = [rng.choice([rng.randint(-half, half - 1), 0, limit, -limit])
                       for _ in range(n)]
            k = rng.randrange(n)
            out = rng.randint(-limit, limit)
            for c, offset in zip(dut.ch, offsets):
                ctx.set(c.offset, offset)
            ctx.set(dut.index, k)
            ctx.set(dut.loop_out, out)
            fed.append(out + offsets[k])
            # Combinational: the sum now; pipelined: `latency` edges later.
            if dut.latency:
                await ctx.tick()
                if len(fed) < dut.latency:
                    continue
                total = fed[-dut.latency]
            else:
                await ctx.delay(1 / clk_freq)
                total = fed[-1]
            want = (max(-limit, min(limit, total)), abs(total) > limit)
            for c in dut.ch:
                assert (ctx.get(c.total), ctx.get(c.over)) == want, (cycle, total)
            clipped += want[1]

    sim = Simulator(dut)
    if dut.latency:
        sim.add_clock(1 / clk_freq)
    sim.add_testbench(bench)
    sim.run()
    assert len(fed) == 300 and 20 < clipped < 280


def test_torque_sums_checked(rejects):
    rejects(lambda: TorqueSums(plan=AxisPlan(), n=65), r"n must be an integer in \[1, 64\]")
