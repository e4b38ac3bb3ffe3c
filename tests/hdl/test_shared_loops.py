"""The shared servo: one loop datapath serving every axis (:class:`hdl.loops.SharedLoops`),
against a lone :class:`hdl.loops.PI` cycle for cycle and against the loop and axis models."""

import gc
import random
import warnings

import pytest
from amaranth.hdl import Elaboratable, Module
from amaranth.hdl import UnusedElaboratable
from amaranth.sim import Simulator

from description.fixed import Q
from description.plan import AxisPlan, ClockPlan, LoopPlan
from description.regmap import AXIS_MODES, FF_SOURCES
from hdl.axis import AxisGroup
from hdl.loops import GAIN_FORMAT, PI, SharedLoops
from hdl.registers import StoreFile
from hdl.models.axis import expected, random_program
from hdl.models.loops import PIModel

from test_axis import move, set_stores, settle_cycles, write_words


PLANS = {
    "pi": LoopPlan(in_format=Q(15, 8), out_limit=1389, scale_log2=5),
    "p": LoopPlan(in_format=Q(31, 0), out_limit=(1 << 23) - 1, out_frac_bits=8,
                  scale_log2=-7, integral=False),
}
# The same loops as the 100 MHz build cuts them (LoopPlan.pipelined).
PLANS.update({f"{name}_pipelined": LoopPlan(**{**plan.parameters, "in_format": plan.in_format,
                                               "gain_format": plan.gain_format,
                                               "pipelined": True})
              for name, plan in list(PLANS.items())})
# And as the shared servo takes them at 50 MHz: one adder each (LoopPlan.serial).
PLANS.update({f"{name}_serial": LoopPlan(**{**PLANS[name].parameters,
                                            "in_format": PLANS[name].in_format,
                                            "gain_format": PLANS[name].gain_format,
                                            "serial": True})
              for name in ("pi", "p")})


class _WithGains(Elaboratable):
    """A :class:`SharedLoops` with, for a serial plan, its loops' gains in
    :class:`hdl.registers.StoreFile` s read at its ``index``, as :class:`hdl.axis.AxisGroup`
    builds it (the other plans take the gains on the loops' ports)."""

    def __init__(self, plan, n):
        self.dut = SharedLoops(plan=plan, n=n)
        names = ("kp", "ki") if plan.integral else ("kp",)
        self.files = ({name: StoreFile(plan.gain_format.shape, n) for name in names}
                      if plan.serial else {})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = self.dut
        for name, file in self.files.items():
            m.submodules[f"{name}_file"] = file
            m.d.comb += [file.read_index.eq(self.dut.index), file.read_en.eq(self.dut.take),
                         getattr(self.dut, name).eq(file.data)]
        return m

    async def set_gains(self, ctx, k, **gains):
        """Loop ``k``'s gains: on its ports, or (serial) written into the files' words, which
        takes a cycle."""
        if not self.files:
            for name, value in gains.items():
                ctx.set(getattr(self.dut.ch[k], name), value)
            return
        await write_words(ctx, {self.files[name]: value for name, value in gains.items()}, k)


class _Pair(Elaboratable):
    def __init__(self, plan):
        self.pi = PI(plan=plan)
        self.shared = SharedLoops(plan=plan, n=1)

    def elaborate(self, platform):
        m = Module()
        m.submodules.pi, m.submodules.shared = self.pi, self.shared
        return m


@pytest.mark.parametrize("kind", sorted(k for k in PLANS if not PLANS[k].serial))
def test_one_loop_is_a_pi_cycle_for_cycle(kind):
    """Random strobes (at least a latency apart: the contract), resets (also in the middle
    of an evaluation), inputs and gains."""
    plan = PLANS[kind]
    dut = _Pair(plan)
    ch = dut.shared.ch[0]
    rng = random.Random(5)
    fmt = plan.in_format
    inputs = ["setpoint", "feedback", "strobe", "kp", "reset"] + (["ki"] if plan.integral else [])
    outputs = ["out", "valid", "sat", "windup"]
    seen = {"valid": 0, "sat": 0, "windup": 0}

    async def bench(ctx):
        last_strobe = -plan.latency
        for cycle in range(3000):
            values = {
                "setpoint": rng.randint(fmt.min_raw, fmt.max_raw) if rng.random() < 0.3
                else rng.randint(-3000, 3000),
                "feedback": rng.randint(-3000, 3000),
                "strobe": int(rng.random() < 0.15 and cycle - last_strobe >= plan.latency),
                "kp": rng.choice([0, GAIN_FORMAT.max_raw, rng.randint(0, GAIN_FORMAT.max_raw)]),
                "ki": rng.randint(0, GAIN_FORMAT.max_raw),
                "reset": int(rng.random() < 0.03),
            }
            if values["strobe"]:
                last_strobe = cycle
            for name in inputs:
                ctx.set(getattr(dut.pi, name), values[name])
                ctx.set(getattr(ch, name), values[name])
            await ctx.tick()
            for name in outputs:
                assert ctx.get(getattr(ch, name)) == ctx.get(getattr(dut.pi, name)), \
                    f"{name} differs in cycle {cycle}"
            for name in seen:
                seen[name] += ctx.get(getattr(dut.pi, name))

    sim = Simulator(dut)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert seen["valid"] > 100 and seen["sat"] > 5
    if plan.integral:
        assert seen["windup"] > 5


@pytest.mark.parametrize("kind", ["pi_serial", "p_serial"])
def test_serial_loop_is_the_model_cycle_for_cycle(kind):
    """One loop on the serial datapath, every cycle against the model: random strobes (at
    least a latency apart), resets (also in the middle of an evaluation, which they kill),
    inputs and gains changing every cycle (the gains on the datapath's ``kp`` and ``ki``,
    read in the cycle after the strobe, as a PI reads them). ``valid`` comes exactly
    ``latency`` cycles after a strobe no reset met,
    with the model's output and flags; ``out`` holds it, and a reset clears it."""
    plan = PLANS[kind]
    latency = plan.latency
    assert latency == (12 if plan.integral else 5) and plan.interval == latency
    dut = SharedLoops(plan=plan, n=1)
    ch = dut.ch[0]
    rng = random.Random(6)
    fmt = plan.in_format
    model = PIModel.like(plan)
    seen = {"valid": 0, "sat": 0, "windup": 0, "killed": 0}

    async def bench(ctx):
        last_strobe = -latency
        flight = None        # (strobe cycle, setpoint, feedback) of the evaluation under way
        due = {}             # cycle -> the PIStep the loop shows in it
        out = 0
        for cycle in range(4000):
            values = {
                "setpoint": rng.randint(fmt.min_raw, fmt.max_raw) if rng.random() < 0.3
                else rng.randint(-3000, 3000),
                "feedback": rng.randint(-3000, 3000),
                "strobe": int(rng.random() < 0.1 and cycle - last_strobe >= latency),
                "kp": rng.choice([0, GAIN_FORMAT.max_raw, rng.randint(0, GAIN_FORMAT.max_raw)]),
                "ki": rng.randint(0, GAIN_FORMAT.max_raw),
                "reset": int(rng.random() < 0.01),
            }
            for name in ("setpoint", "feedback", "strobe", "reset"):
                ctx.set(getattr(ch, name), values[name])
            for name in ("kp", "ki") if plan.integral else ("kp",):
                ctx.set(getattr(dut, name), values[name])
            if flight is not None and cycle == flight[0] + 1:
                # The gains of the cycle after the strobe.
                start, sp, fb = flight
                step = model.step(sp, fb, values["kp"], values["ki"] if plan.integral else 0)
                due[start + latency] = step
            if values["strobe"]:
                last_strobe = cycle     # (taken, and killed if in reset: the datapath is busy)
            if values["reset"]:
                if flight is not None and cycle < flight[0] + latency:
                    seen["killed"] += 1
                    due.pop(flight[0] + latency, None)
                flight = None
                model.reset()
            elif values["strobe"]:
                flight = (cycle, values["setpoint"], values["feedback"])
            await ctx.tick()
            now = cycle + 1
            step = due.pop(now, None)
            if values["reset"]:
                out = 0
            elif step is not None:
                out = step.out
            assert ctx.get(ch.valid) == (step is not None), f"valid in cycle {now}"
            assert ctx.get(ch.out) == out, f"out in cycle {now}"
            assert ctx.get(ch.sat) == (step is not None and step.sat), f"sat in cycle {now}"
            assert ctx.get(ch.windup) == (step is not None and step.windup), \
                f"windup in cycle {now}"
            if step is not None:
                seen["valid"] += 1
                seen["sat"] += step.sat
                seen["windup"] += step.windup
                flight = None

    sim = Simulator(dut)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert seen["valid"] > 100 and seen["sat"] > 5 and seen["killed"] > 3
    if plan.integral:
        assert seen["windup"] > 5


@pytest.mark.parametrize("kind", ["pi", "pi_pipelined", "pi_serial"])
def test_loops_taken_in_turn_match_the_model(kind):
    """Four loops strobed together: loop k answers k of the datapath's intervals (a cycle,
    or a serial datapath's evaluation) after loop 0, each with the model's output, and the
    integrators stay apart."""
    plan, n = PLANS[kind], 4
    top = _WithGains(plan, n)
    dut = top.dut
    models = [PIModel.like(plan) for _ in range(n)]
    rng = random.Random(8)
    outs = []

    async def bench(ctx):
        for period in range(60):
            wanted = []
            for k, ch in enumerate(dut.ch):
                sp, fb = rng.randint(-(6 << 8), 6 << 8), rng.randint(-(6 << 8), 6 << 8)
                kp = GAIN_FORMAT.max_raw if rng.random() < 0.15 else rng.randint(0, GAIN_FORMAT.max_raw >> 2)
                ki = rng.randint(0, 400)
                for name, value in (("setpoint", sp), ("feedback", fb)):
                    ctx.set(getattr(ch, name), value)
                await top.set_gains(ctx, k, kp=kp, ki=ki)
                wanted.append(models[k].step(sp, fb, kp, ki))
            for ch in dut.ch:
                ctx.set(ch.strobe, 1)
            await ctx.tick()
            for ch in dut.ch:
                ctx.set(ch.strobe, 0)
            valid_at = {}
            for cycle in range(1, plan.latency + (n - 1) * plan.interval + 3):
                for k, ch in enumerate(dut.ch):
                    if ctx.get(ch.valid):
                        valid_at[k] = cycle
                        assert ctx.get(ch.out) == wanted[k].out, f"period {period} loop {k}"
                        assert ctx.get(ch.sat) == wanted[k].sat
                        assert ctx.get(ch.windup) == wanted[k].windup
                await ctx.tick()
            assert valid_at == {k: plan.latency + k * plan.interval for k in range(n)}, valid_at
            outs.extend(w.out for w in wanted)

    sim = Simulator(top)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert len(set(outs)) > 100 and max(outs) == plan.out_limit == -min(outs)


def test_shared_loops_checked(rejects):
    rejects(lambda: SharedLoops(plan=PLANS["pi"], n=0), r"n must be an integer in \[1, 64\]")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        with pytest.raises(TypeError, match=r"plan must be a LoopPlan, not 'pi'"):
            SharedLoops(plan="pi", n=2)
        gc.collect()


def _run_group(group, programs):
    """Every axis of ``group`` through its own program, the loop ticks common to all."""
    axes = group.axes
    n = len(axes)
    first = axes[0]
    got = [[] for _ in axes]

    async def bench(ctx):
        await ctx.tick().repeat(4)
        counts = [0] * n
        for period in range(len(programs[0])):
            for k, axis in enumerate(axes):
                step = programs[k][period]
                await set_stores(ctx, group, k, {
                    name: step[name] for name in ("mode", "pos_cmd", "spd_cmd", "duty_cmd",
                                                  "kp_pos", "kp_spd", "ki_spd", "ff_source",
                                                  "ff_cmd", "ff_gain", "trq_ff")
                    if name in step})
                ctx.set(axis.enable, step["enable"])
                counts[k] = await move(ctx, axis, counts[k], step["delta"])
            await ctx.tick().repeat(settle_cycles(first))
            for k, axis in enumerate(axes):
                assert ctx.get(axis.position) == programs[k][period]["position"]
            for signal in ("pos_tick", "speed_tick"):
                for axis in axes:
                    ctx.set(getattr(axis, signal), 1)
                await ctx.tick()
                for axis in axes:
                    ctx.set(getattr(axis, signal), 0)
                latency = (first.pos_loop.latency + n * first.pos_loop.interval
                           if signal == "pos_tick" else
                           1 + first.plan.spd_out_latency + n * first.spd_loop.interval)
                await ctx.tick().repeat(latency)
            for k, axis in enumerate(axes):
                got[k].append((ctx.get(axis.speed), ctx.get(axis.speed_ref),
                               ctx.get(axis.duty)))

    sim = Simulator(group)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    return got


#: (clock, serial_loops): the IC's builds (serial at 50 MHz, pipelined at 100 MHz) and the
#: shared datapaths of one cycle per take at 50 MHz.
GROUP_BUILDS = [(50e6, True), (50e6, False), (100e6, True)]


@pytest.mark.parametrize("clk_freq,serial", GROUP_BUILDS)
def test_shared_servo_cascade_bit_exact_on_every_axis(clk_freq, serial):
    plan = AxisPlan(clk_freq, qep_filter=1, serial_loops=serial)
    # The 100 MHz build cuts the loops into shorter stages; the arithmetic stays the model's.
    assert plan.spd_loop.pipelined == plan.pos_loop.pipelined == (clk_freq > 50e6)
    assert plan.spd_loop.serial == plan.pos_loop.serial == (serial and clk_freq == 50e6)
    group = AxisGroup(plan, 3)
    programs = [random_program(seed, 60, gain_format=GAIN_FORMAT, duty_max=plan.pwm.duty_max,
                               max_step=25) for seed in (3, 11, 17)]
    got = _run_group(group, programs)
    for k, axis in enumerate(group.axes):
        want = expected(axis, programs[k])
        for period, (g, w) in enumerate(zip(got[k], want)):
            assert g == (w.speed, w.speed_ref, w.duty), f"axis {k} period {period}"
        assert {p["mode"] for p in programs[k]} == set(AXIS_MODES.values())
        assert len({w.duty for w in want}) > 5


@pytest.mark.parametrize("clk_freq,serial", GROUP_BUILDS)
def test_shared_servo_feedforward_bit_exact_on_every_axis(clk_freq, serial):
    """The speed feedforward of every source, on axes taking the shared position datapath
    in turn: the speed reference (loop output + feedforward, clipped) as the model's. The
    programs (their seeds) are ones where the IC's own difference (``ic``) moves the speed
    reference on every axis: a closed position loop over two ticks in a row with that
    source."""
    plan = AxisPlan(clk_freq, qep_filter=1, serial_loops=serial)
    group = AxisGroup(plan, 3)
    programs = [random_program(seed, 60, gain_format=GAIN_FORMAT, duty_max=plan.pwm.duty_max,
                               max_step=25, feedforward=True) for seed in (131, 43, 28)]
    got = _run_group(group, programs)
    ff_sat, moved = False, 0
    ic = FF_SOURCES["ic"]
    for k, axis in enumerate(group.axes):
        want = expected(axis, programs[k])
        for period, (g, w) in enumerate(zip(got[k], want)):
            assert g == (w.speed, w.speed_ref, w.duty), f"axis {k} period {period}"
        assert {p["ff_source"] for p in programs[k]} == set(FF_SOURCES.values())
        ff_sat |= any(w.ff_sat for w in want)
        bare = expected(axis, [{**p, "ff_source": FF_SOURCES["off"]} for p in programs[k]])
        moved += sum(a.speed_ref != b.speed_ref for a, b in zip(want, bare))
        no_ic = expected(axis, [{**p, "ff_source": FF_SOURCES["off"]}
                                if p["ff_source"] == ic else p for p in programs[k]])
        assert sum(a.speed_ref != b.speed_ref for a, b in zip(want, no_ic)) >= 5, k
    # The feedforward moved the speed reference off the bare loop's, and clipped.
    assert moved > 10 and ff_sat


@pytest.mark.parametrize("clk_freq,serial", GROUP_BUILDS)
def test_shared_current_loops_bit_exact_on_every_axis(clk_freq, serial):
    """Speed PI -> current reference -> current PI at every PWM period -> duty, on two axes
    sharing all three datapaths; each axis's current differs, the encoders stand still."""
    # A duty count is half the time at 100 MHz: the gain scaling takes one more bit.
    # The serial datapaths take the axes a whole evaluation apart: a PWM period twice as
    # long keeps the speed tick's wait and the current loops' inside one period (and, as
    # at 100 MHz, the gain scaling takes one more bit for the duty's finer count).
    pwm_freq = 5e5 if serial and clk_freq == 50e6 else 1e6
    plan = AxisPlan(clk_freq, qep_filter=1, pwm_freq=pwm_freq, dead_time=4, current_loop=True,
                    current_limit=1500,
                    cur_scale_log2=-5 + ClockPlan(clk_freq).ratio_log2 + int(pwm_freq < 1e6),
                    serial_loops=serial)
    assert plan.cur_loop.pipelined == (clk_freq > 50e6)
    group = AxisGroup(plan, 2)
    axes = group.axes
    assert set(group.engines) == {"pos", "spd", "cur"}
    rng = random.Random(4)
    spd = [PIModel.like(plan.spd_loop) for _ in axes]
    cur = [PIModel.like(plan.cur_loop) for _ in axes]
    gains = [(GAIN_FORMAT.quantize("kp", 3.17), GAIN_FORMAT.quantize("ki", 0.05),
              GAIN_FORMAT.quantize("kp", 1.5), GAIN_FORMAT.quantize("ki", 0.2)),
             (GAIN_FORMAT.quantize("kp", 2.0), GAIN_FORMAT.quantize("ki", 0.1),
              GAIN_FORMAT.quantize("kp", 0.8), GAIN_FORMAT.quantize("ki", 0.4))]
    seen = []

    async def bench(ctx):
        for k, (kp_s, ki_s, kp_c, ki_c) in enumerate(gains):
            await set_stores(ctx, group, k, {"kp_spd": kp_s, "ki_spd": ki_s, "kp_cur": kp_c,
                                             "ki_cur": ki_c, "mode": AXIS_MODES["speed"],
                                             "enable": 1})
        cur_ref = [0] * len(axes)
        for period in range(60):
            if period % 8 == 0:
                for k, axis in enumerate(axes):
                    spd_cmd = rng.randint(-(30 << 8), 30 << 8)
                    ctx.set(axis.spd_cmd, spd_cmd)
                    kp_s, ki_s, _, _ = gains[k]
                    cur_ref[k] = spd[k].step(spd_cmd, 0, kp_s, ki_s).out
                for axis in axes:
                    ctx.set(axis.speed_tick, 1)
                await ctx.tick()
                for axis in axes:
                    ctx.set(axis.speed_tick, 0)
                await ctx.tick().repeat(1 + plan.spd_out_latency
                                        + len(axes) * plan.spd_loop.interval)
                for k, axis in enumerate(axes):
                    assert ctx.get(axis.cur_ref) == cur_ref[k], f"axis {k} period {period}"
            currents = [max(-2048, min(2047, cur_ref[k] + rng.randint(-600, 600)))
                        for k in range(len(axes))]
            for axis, current in zip(axes, currents):
                ctx.set(axis.current, current)
            for _ in range(plan.pwm.period):
                if ctx.get(group.carrier.sync):
                    break
                await ctx.tick()
            else:
                raise AssertionError(f"PWM sync not seen in one carrier period, period {period}")
            await ctx.tick().repeat(1 + 1 + plan.cur_loop.latency
                                    + len(axes) * plan.cur_loop.interval)
            for k, axis in enumerate(axes):
                _, _, kp_c, ki_c = gains[k]
                want = cur[k].step(cur_ref[k], currents[k], kp_c, ki_c)
                assert ctx.get(axis.cur_sample) == currents[k]
                assert ctx.get(axis.duty) == want.out, f"axis {k} period {period}"
                seen.append(want)

    sim = Simulator(group)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()
    assert any(s.sat for s in seen) and any(not s.sat for s in seen)
    assert len({s.out for s in seen}) > 20


@pytest.mark.parametrize("kind", ["pi", "pi_serial"])
def test_integrators_are_zero_after_the_ics_reset(kind):
    """The integrators live in a memory, which a reset does not clear: a loop must still
    start from a zero integrator after the IC's reset, and after its own loop reset."""
    from amaranth.hdl import ClockDomain

    plan, n = PLANS[kind], 3
    gains = _WithGains(plan, n)
    dut = gains.dut
    sync = ClockDomain("sync")

    class Top(Elaboratable):
        def elaborate(self, platform):
            m = Module()
            m.domains.sync = sync
            m.submodules.gains = gains
            return m

    wait = plan.latency + n * plan.interval + 1

    async def strobe_all(ctx, error):
        for ch in dut.ch:
            ctx.set(ch.setpoint, error)
            ctx.set(ch.feedback, 0)
            ctx.set(ch.strobe, 1)
        await ctx.tick()
        for ch in dut.ch:
            ctx.set(ch.strobe, 0)
        await ctx.tick().repeat(wait)
        return [ctx.get(ch.out) for ch in dut.ch]

    async def set_gains(ctx):
        for k in range(n):
            await gains.set_gains(ctx, k, kp=0, ki=GAIN_FORMAT.max_raw >> 4)

    async def bench(ctx):
        await set_gains(ctx)
        for _ in range(3):
            charged = await strobe_all(ctx, 4 << 8)
        assert all(out > 0 for out in charged), charged
        ctx.set(sync.rst, 1)
        await ctx.tick()
        ctx.set(sync.rst, 0)
        await ctx.tick()
        # (The reset clears the gains' registers too, or their memories' words.)
        await set_gains(ctx)
        assert await strobe_all(ctx, 0) == [0] * n
        charged = await strobe_all(ctx, 4 << 8)
        assert all(out > 0 for out in charged)
        ctx.set(dut.ch[1].reset, 1)
        await ctx.tick()
        ctx.set(dut.ch[1].reset, 0)
        outs = await strobe_all(ctx, 0)
        assert outs[1] == 0 and outs[0] == outs[2] == charged[0]

    sim = Simulator(Top())
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()


def test_servo_unit_and_its_group_checked(rejects):
    """The servo's model of its own with the axes' logic (hdl.axis.ServoUnit) and the group
    that leaves that logic out refuse what they cannot build."""
    from amaranth.hdl import Fragment

    from description.plan import ICPlan
    from hdl.axis import Axis, ServoUnit
    from hdl.top import MotionICWithoutIK

    plan = ICPlan.build(robot="rvm1")
    rejects(lambda: AxisGroup(plan.axis, 2, controls_outside=True),
            r"controls_outside needs the engine outside \(engine_outside=True\)")
    rejects(lambda: MotionICWithoutIK(plan, qep_outside=True, controls_outside=True),
            r"controls_outside needs engine_outside")
    rejects(lambda: ServoUnit(plan.axis, 0), r"n must be an integer >= 1, not 0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        with pytest.raises(TypeError, match=r"plan must be an AxisPlan, not 'axis'"):
            ServoUnit("axis", 2)
        own = Axis(plan=AxisPlan())
        with pytest.raises(ValueError, match=r"pwm_io is for an axis of the shared servo"):
            own.pwm_io = object()
        group = AxisGroup(plan.axis, 2, engine_outside=True, controls_outside=True)
        with pytest.raises(ValueError, match=r"needs its engine_io set before elaboration"):
            Fragment.get(group, None)
        # The group's axes read as the axes they stand for: their signals and their facts.
        assert group.axes[0].pwm.period == Axis(plan=plan.axis, shared=True).pwm.period
        assert len(group.axes[1].position) == 32
        del own, group
        gc.collect()
