"""The whole axis cascade against its bit-true model, and the axis's fault handling."""

import pytest
from amaranth.sim import Simulator

from hdl.axis import Axis, FAULT_BIT
from hdl.loops import GAIN_FORMAT
from description.regmap import AXIS_MODES, FF_SOURCES, SPEED_REF_FORMAT
from hdl.models.axis import expected, random_program
from hdl.models.qep import GRAY_UP


def settle_cycles(axis):
    return axis.qep.latency + 2


async def move(ctx, axis, count, delta):
    """Walk the encoder by ``delta`` counts from ``count``; returns the new count."""
    dwell = axis.qep.filter_len + 2
    step = 1 if delta > 0 else -1
    for _ in range(abs(delta)):
        count += step
        a, b = GRAY_UP[count % 4]
        ctx.set(axis.a, a)
        ctx.set(axis.b, b)
        await ctx.tick().repeat(dwell)
    return count


async def write_words(ctx, words, k):
    """Word ``k`` of each :class:`hdl.registers.StoreFile` of ``words`` (``{file: value}``)
    written as the bus writes it, which takes a cycle, and marked written since the reset
    (the bus's bit)."""
    for file, value in words.items():
        ctx.set(file.write_en, 1)
        ctx.set(file.write_index, k)
        ctx.set(file.write_data, value)
    await ctx.tick()
    for file in words:
        ctx.set(file.write_en, 0)
        ctx.set(file.written, ctx.get(file.written) | 1 << k)


async def set_stores(ctx, group, k, values):
    """Axis ``k`` of ``group`` (an :class:`hdl.axis.AxisGroup`) given the storage registers
    ``values`` (``{port name: value}``): on the axis's ports, or, those the group keeps in
    memories of every axis's (:attr:`hdl.axis.AxisGroup.files`, the serial build), written
    into axis ``k``'s words (:func:`write_words`)."""
    for name, value in values.items():
        if name not in group.files:
            ctx.set(getattr(group.axes[k], name), value)
    filed = {group.files[name]: value for name, value in values.items() if name in group.files}
    if filed:
        await write_words(ctx, filed, k)


async def pulse(ctx, signal, wait):
    ctx.set(signal, 1)
    await ctx.tick()
    ctx.set(signal, 0)
    await ctx.tick().repeat(wait)


def run_program(axis, program):
    got = []

    async def bench(ctx):
        await ctx.tick().repeat(4)
        count = 0
        for step in program:
            for name in ("mode", "pos_cmd", "spd_cmd", "duty_cmd", "kp_pos", "kp_spd", "ki_spd",
                         "ff_source", "ff_cmd", "ff_gain", "trq_ff"):
                if name in step:
                    ctx.set(getattr(axis, name), step[name])
            ctx.set(axis.enable, step["enable"])
            count = await move(ctx, axis, count, step["delta"])
            await ctx.tick().repeat(settle_cycles(axis))
            assert ctx.get(axis.position) == step["position"]
            await pulse(ctx, axis.pos_tick, axis.plan.speed_ref_latency + 1)
            await pulse(ctx, axis.speed_tick, 1 + axis.plan.spd_out_latency + 1)
            got.append((ctx.get(axis.speed), ctx.get(axis.speed_ref), ctx.get(axis.duty)))

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    return got


def test_cascade_bit_exact():
    axis = Axis(qep_filter=2)
    program = random_program(3, 120, gain_format=GAIN_FORMAT, duty_max=axis.pwm.duty_max)
    want = expected(axis, program)
    got = run_program(axis, program)
    for k, (g, w) in enumerate(zip(got, want)):
        assert g == (w.speed, w.speed_ref, w.duty), f"period {k}: {program[k]}"
    # The program must have driven the loops into both limits and through every mode.
    duties = [w.duty for w in want]
    assert max(duties) == axis.pwm.duty_max and min(duties) == -axis.pwm.duty_max
    assert any(w.spd_windup for w in want)
    assert {p["mode"] for p in program} == set(AXIS_MODES.values())
    assert len(set(duties)) > 20


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_feedforward_bit_exact(clk_freq):
    """The speed reference with every feedforward source, a random command stream and gains
    up to the format's largest, against the model; at 100 MHz the product is formed from
    limbs of the source."""
    axis = Axis(clk_freq, qep_filter=2)
    assert axis.plan.pipelined == (clk_freq > 50e6)
    program = random_program(17, 80, gain_format=GAIN_FORMAT, duty_max=axis.pwm.duty_max,
                             feedforward=True)
    want = expected(axis, program)
    got = run_program(axis, program)
    for k, (g, w) in enumerate(zip(got, want)):
        assert g == (w.speed, w.speed_ref, w.duty), f"period {k}: {program[k]}"
    assert {p["ff_source"] for p in program} == set(FF_SOURCES.values())
    assert any(w.ff_sat for w in want)
    # The torque feedforward moved duties and clipped some sums (ff_sat in the gateware).
    assert any(w.trq_sat for w in want)
    assert any(p["trq_ff"] and p["mode"] == AXIS_MODES["position"] and p["enable"]
               for p in program)


def test_feedforward_beyond_its_format_saturates_and_flags():
    """A feedforward term past the speed-reference format is clipped to its limit and raises
    the sticky ff_sat fault; so is a sum with the loop's output past it. A first tick after
    the loop closes takes no difference from a stale command."""
    axis = Axis(qep_filter=1)
    limit = SPEED_REF_FORMAT.max_raw
    ff_sat = 1 << FAULT_BIT["ff_sat"]
    wait = axis.plan.speed_ref_latency + 1

    async def bench(ctx):
        ctx.set(axis.kp_pos, GAIN_FORMAT.quantize("kp", 2.4))
        ctx.set(axis.ff_gain, GAIN_FORMAT.quantize("ff_gain", 2.0))
        ctx.set(axis.ff_source, FF_SOURCES["firmware"])
        ctx.set(axis.ff_cmd, limit // 2 + 10)
        ctx.set(axis.enable, 1)
        await ctx.tick().repeat(4)
        await pulse(ctx, axis.pos_tick, wait)
        assert ctx.get(axis.speed_ref) == limit
        assert ctx.get(axis.fault) & ff_sat
        ctx.set(axis.fault_clear, ff_sat)
        await ctx.tick()
        ctx.set(axis.fault_clear, 0)
        # Inside the format: the term is gain * ff_cmd, no flag.
        ctx.set(axis.ff_cmd, -1000)
        await pulse(ctx, axis.pos_tick, wait)
        assert ctx.get(axis.speed_ref) == -2000
        assert not ctx.get(axis.fault) & ff_sat
        # The IC's own difference: a jump of 2**30 counts between ticks is far past it.
        ctx.set(axis.ff_source, FF_SOURCES["ic"])
        ctx.set(axis.ff_gain, GAIN_FORMAT.quantize("ff_gain", 1.0))
        await pulse(ctx, axis.pos_tick, wait)
        assert ctx.get(axis.speed_ref) == 0            # no step: no feedforward
        ctx.set(axis.pos_cmd, 1 << 30)
        await pulse(ctx, axis.pos_tick, wait)
        assert ctx.get(axis.speed_ref) == limit
        assert ctx.get(axis.fault) & ff_sat
        # A step of 100 counts per position tick is 50 counts per speed period; the loop's
        # error (1 << 30 + 100 counts) clips its own output first: the sum then clips too.
        ctx.set(axis.enable, 0)
        await ctx.tick().repeat(2)
        ctx.set(axis.pos_cmd, 100)
        ctx.set(axis.kp_pos, 0)
        ctx.set(axis.enable, 1)
        await ctx.tick()
        await pulse(ctx, axis.pos_tick, wait)      # first tick after closing: no difference
        assert ctx.get(axis.speed_ref) == 0
        ctx.set(axis.pos_cmd, 200)
        await pulse(ctx, axis.pos_tick, wait)
        assert ctx.get(axis.speed_ref) == 50 << SPEED_REF_FORMAT.frac_bits

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_feedforward_product_over_the_source_range(clk_freq):
    """The term of the IC's difference alone (no loop gain), for sources of every magnitude
    up to the clamp, each limb of the 100 MHz build's product in use, with gains that keep
    the term just inside the format or push it past: the model's, bit for bit."""
    import random
    from hdl.models.axis import AxisModel

    axis = Axis(clk_freq, qep_filter=1)
    plan = axis.plan
    model = AxisModel(axis)
    limit = SPEED_REF_FORMAT.max_raw
    rng = random.Random(7)
    steps, cmd, top = [], 0, 0
    for _ in range(160):
        # Differences of every length, and often of 28 bits: a source in [2**34, 2**35),
        # the top limb's, that a gain of 1 keeps inside the format. It clamps from 2**36.
        bits = rng.choice([rng.randint(1, 31), 28])
        delta = rng.choice([-1, 1]) * rng.randint(1 << (bits - 1), (1 << bits) - 1)
        if abs(cmd + delta) >= 1 << 31:
            delta = -delta
        cmd += delta
        src = min(abs(delta) << plan.ff_delta_shift, (1 << 36) - 1)
        inside = max(1, min(GAIN_FORMAT.max_raw, (limit << GAIN_FORMAT.frac_bits) // src))
        gain = rng.choice([inside, rng.randint(1, inside), GAIN_FORMAT.max_raw,
                           min(GAIN_FORMAT.max_raw, inside + 1)])
        top += src >= 1 << 34 and gain * src < limit << GAIN_FORMAT.frac_bits
        steps.append((cmd, gain))
    # Sources at the gateware's 37 bits and just past them (a difference of 2**29 counts
    # is 2**36 after the shift), either sign, with a gain of 0, one LSB and the largest.
    edge = 1 << (36 - plan.ff_delta_shift)
    for delta in (edge - 1, -(edge - 1), edge, -edge, 3 * edge, -3 * edge):
        for gain in (0, 1, GAIN_FORMAT.max_raw):
            steps += [(0, 0), (delta, gain)]
    wait = plan.speed_ref_latency + 1
    got, want = [], []

    async def bench(ctx):
        ctx.set(axis.ff_source, FF_SOURCES["ic"])
        ctx.set(axis.enable, 1)
        await ctx.tick().repeat(4)
        await pulse(ctx, axis.pos_tick, wait)         # the first tick takes no difference
        model.pos_tick(position=0, pos_cmd=0, kp_pos=0, ff_source=FF_SOURCES["ic"])
        for cmd, gain in steps:
            ctx.set(axis.pos_cmd, cmd)
            ctx.set(axis.ff_gain, gain)
            await pulse(ctx, axis.pos_tick, wait)
            model.pos_tick(position=0, pos_cmd=cmd, kp_pos=0, ff_source=FF_SOURCES["ic"],
                           ff_gain=gain)
            got.append(ctx.get(axis.speed_ref))
            want.append(model.p_out)

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert got == want
    assert len({abs(w) for w in want if abs(w) < limit}) > 50
    assert limit in want and -limit in want
    assert top > 3          # sources past 2**34 (the top limb) with the term inside


def test_trip_mask_disables_axis_until_cleared():
    axis = Axis(qep_filter=1)
    illegal = 1 << FAULT_BIT["qep_illegal"]

    async def bench(ctx):
        ctx.set(axis.mode, AXIS_MODES["duty"])
        ctx.set(axis.duty_cmd, axis.pwm.duty_max // 2)
        ctx.set(axis.enable, 1)
        ctx.set(axis.trip_mask, illegal)
        await ctx.tick().repeat(axis.pwm.period * 2)
        assert ctx.get(axis.running)
        assert ctx.get(axis.gates) != 0
        # A and B change together: an illegal transition.
        ctx.set(axis.a, 1)
        ctx.set(axis.b, 1)
        await ctx.tick().repeat(axis.qep.latency + 3)
        fault = ctx.get(axis.fault)
        assert fault & illegal and fault & (1 << FAULT_BIT["tripped"])
        assert not ctx.get(axis.running)
        assert ctx.get(axis.gates) == 0, "a tripped axis must turn every gate off"
        # Clearing only "tripped" does not re-arm while the cause is still latched.
        ctx.set(axis.fault_clear, 1 << FAULT_BIT["tripped"])
        await ctx.tick()
        ctx.set(axis.fault_clear, 0)
        await ctx.tick()
        assert not ctx.get(axis.running)
        ctx.set(axis.fault_clear, (1 << len(FAULT_BIT)) - 1)
        await ctx.tick()
        ctx.set(axis.fault_clear, 0)
        await ctx.tick()
        assert ctx.get(axis.running) and ctx.get(axis.fault) == 0

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()


def test_fault_set_wins_over_clear_in_same_cycle():
    axis = Axis(qep_filter=1)
    cfg = 1 << FAULT_BIT["cfg"]

    async def bench(ctx):
        ctx.set(axis.cfg_error, 1)
        ctx.set(axis.fault_clear, cfg)
        await ctx.tick()
        ctx.set(axis.cfg_error, 0)
        ctx.set(axis.fault_clear, 0)
        await ctx.tick()
        assert ctx.get(axis.fault) & cfg

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()


def test_current_limit_checked(rejects):
    rejects(lambda: Axis(current_loop=True, current_limit=5000),
            r"current_limit must be an integer in \[1, 2047\] ADC counts, not 5000")


def test_current_loop_cascade_bit_exact():
    """Speed PI -> current reference -> current PI at every PWM period -> duty, against the
    loop models; the current is sampled at the carrier bottom."""
    import random
    from hdl.models.loops import PIModel

    axis = Axis(qep_filter=1, pwm_freq=1e6, dead_time=4, current_loop=True,
                current_limit=1500, cur_scale_log2=-5)
    rng = random.Random(9)
    spd, cur = PIModel.like(axis.spd_loop), PIModel.like(axis.cur_loop)
    kp_s, ki_s = GAIN_FORMAT.quantize("kp", 3.17), GAIN_FORMAT.quantize("ki", 0.05)
    kp_c, ki_c = GAIN_FORMAT.quantize("kp", 1.5), GAIN_FORMAT.quantize("ki", 0.2)
    seen = []

    async def bench(ctx):
        for name, value in (("kp_spd", kp_s), ("ki_spd", ki_s), ("kp_cur", kp_c),
                            ("ki_cur", ki_c), ("mode", AXIS_MODES["speed"]), ("enable", 1)):
            ctx.set(getattr(axis, name), value)
        cur_ref = 0
        for period in range(80):
            if period % 8 == 0:
                spd_cmd = rng.randint(-(30 << 8), 30 << 8)
                ctx.set(axis.spd_cmd, spd_cmd)
                await pulse(ctx, axis.speed_tick, 1 + axis.plan.spd_out_latency + 1)
                cur_ref = spd.step(spd_cmd, 0, kp_s, ki_s).out   # the encoder stands still
                assert ctx.get(axis.cur_ref) == cur_ref
            current = max(-2048, min(2047, cur_ref + rng.randint(-600, 600)))
            ctx.set(axis.current, current)
            # sync marks the first cycle of every carrier period.
            for _ in range(axis.pwm.period):
                if ctx.get(axis.pwm.sync):
                    break
                await ctx.tick()
            else:
                raise AssertionError(f"PWM sync not seen in one carrier period "
                                     f"({axis.pwm.period} cycles), period {period}")
            await ctx.tick().repeat(1 + 1 + axis.cur_loop.latency)
            want = cur.step(cur_ref, current, kp_c, ki_c)
            assert ctx.get(axis.cur_sample) == current
            assert ctx.get(axis.duty) == want.out, f"period {period}"
            seen.append(want)

    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert any(s.sat for s in seen) and any(not s.sat for s in seen)
    assert len({s.out for s in seen}) > 20


def test_symmetric_clip_on_bits_is_the_two_comparisons():
    """The feedforward's clips, tested on bits: every value of a 7-bit input against
    ``clip(v, -7, 7)`` of a 4-bit result, the asymmetric -8 included."""
    from amaranth.hdl import Module, Signal, signed
    from hdl.feedforward import clip_symmetric as _clip_symmetric

    m = Module()
    value = Signal(signed(7))
    clipped, over = _clip_symmetric(value, 4)
    out, flag = Signal(signed(4)), Signal()
    m.d.comb += [out.eq(clipped), flag.eq(over)]
    seen = []

    async def bench(ctx):
        for v in range(-64, 64):
            ctx.set(value, v)
            seen.append((v, ctx.get(out), ctx.get(flag)))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert seen == [(v, max(-7, min(7, v)), int(not -7 <= v <= 7)) for v in range(-64, 64)]


@pytest.mark.parametrize("clk_freq,current_loop", [(50e6, False), (100e6, False),
                                                   (50e6, True)])
def test_torque_feedforward_adds_to_the_speed_loop_output_and_saturates(clk_freq, current_loop):
    """In position mode TRQ_FF adds to the speed loop's output (the duty, or with the
    current loop the current reference), changing in the cycle after the loop's output does
    (the sum registered; the 100 MHz build: three cycles after, the sum, its clip and the
    axis's copy registered); a sum past the loop's limit is clipped to it and raises the sticky ff_sat;
    the other modes do not take it."""
    axis = Axis(clk_freq, qep_filter=1, current_loop=current_loop)
    limit = axis.plan.spd_loop.out_limit
    out = axis.cur_ref if current_loop else axis.duty
    ff_sat = 1 << FAULT_BIT["ff_sat"]
    kp = GAIN_FORMAT.quantize("kp", 1.0)

    # The cycle after the loop's ``valid`` in which the sum changes.
    lag = axis.plan.spd_out_latency - axis.plan.spd_loop.latency
    assert lag == (3 if clk_freq > 50e6 else 1)

    async def speed_eval(ctx):
        """A speed tick; returns the output each cycle until the loop's result is out and
        the cycle in which the sum changes (``valid``, plus the register's cycle in the
        100 MHz build)."""
        ctx.set(axis.speed_tick, 1)
        await ctx.tick()
        ctx.set(axis.speed_tick, 0)
        seen, valid_at = [], None
        for k in range(axis.speed_estimator.latency + axis.plan.spd_out_latency + 3):
            if ctx.get(axis.spd_loop.valid):
                valid_at = k + lag
            seen.append(ctx.get(out))
            await ctx.tick()
        return seen, valid_at

    async def bench(ctx):
        # Zero gains: the speed loop's output is 0, so the output is the offset alone.
        ctx.set(axis.mode, AXIS_MODES["position"])
        ctx.set(axis.kp_pos, kp)
        ctx.set(axis.enable, 1)
        await ctx.tick().repeat(4)
        ctx.set(axis.trq_ff, 57)
        await ctx.tick().repeat(3)
        assert ctx.get(out) == 0                   # not before the loop's next output
        seen, at = await speed_eval(ctx)
        assert at is not None and seen[at] == 57 and set(seen[:at]) == {0}, (seen, at)
        assert seen[-1] == 57 and not ctx.get(axis.fault) & ff_sat
        # Past the limit, within the port (the bus saturates a write to the format's).
        ctx.set(axis.trq_ff, -min(limit + 300, (1 << (len(axis.trq_ff) - 1)) - 1))
        seen, at = await speed_eval(ctx)
        assert seen[at] == -limit and set(seen[:at]) == {57}
        assert ctx.get(axis.fault) & ff_sat
        ctx.set(axis.fault_clear, ff_sat)
        await ctx.tick()
        ctx.set(axis.fault_clear, 0)
        await ctx.tick()
        assert not ctx.get(axis.fault) & ff_sat
        # With the loop's own output: a speed error of 40 counts per period at kp_spd 1.0.
        ctx.set(axis.kp_spd, kp)
        ctx.set(axis.trq_ff, 5)
        ctx.set(axis.mode, AXIS_MODES["speed"])
        ctx.set(axis.spd_cmd, 40 << SPEED_REF_FORMAT.frac_bits)
        seen, at = await speed_eval(ctx)
        in_speed = seen[-1]
        assert in_speed != 0
        ctx.set(axis.mode, AXIS_MODES["position"])
        ctx.set(axis.pos_cmd, 0)
        seen, at = await speed_eval(ctx)
        loop_alone = seen[-1]
        ctx.set(axis.trq_ff, 0)
        seen, _ = await speed_eval(ctx)
        assert loop_alone - seen[-1] == 5          # speed mode took none; position mode 5
        assert not ctx.get(axis.fault) & ff_sat

    sim = Simulator(axis)
    sim.add_clock(1 / clk_freq)
    sim.add_testbench(bench)
    sim.run()
