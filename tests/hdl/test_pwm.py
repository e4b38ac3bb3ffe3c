# amaranth: UnusedElaboratable=no

import random
import re

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.hdl import Module, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out
from amaranth.sim import Simulator

from hdl.pwm import PWM, Carrier, Gate, PWMChannel, duty_beyond
from hdl.models.pwm import Gates, PWMModel, PWMTrace, clip_duty, on_cycles, simulate


# Generic properties run on short carriers (50 and 20 cycles at 50 MHz), the second with the
# longest dead band its half period allows; the seed numbers run on the default block.
GENERIC = [
    pytest.param(dict(freq=1e6, dead_time=4), id="P25-dt4"),
    pytest.param(dict(freq=2.5e6, dead_time=9), id="P10-dt9"),
]
SEED = pytest.param(dict(), id="seed")

#: (high side, low side) of each leg.
LEGS = ((Gate.A_HI, Gate.A_LO), (Gate.B_HI, Gate.B_LO))


def run(dut, duty, en, brake):
    """Drive per-cycle input sequences into ``dut``; returns the outputs of every cycle.

    Same cycle convention as the model: element ``n`` of an input is driven during cycle
    ``n``, element ``n`` of an output is the value seen during cycle ``n``.
    """
    rows = []

    async def bench(ctx):
        cycles = aiter(ctx.tick().sample(dut.gates, dut.sync, dut.carrier, dut.duty_clip))
        driven = None
        for inputs in zip(duty, en, brake, strict=True):
            if inputs != driven:
                for port, value in zip((dut.duty, dut.en, dut.brake), inputs):
                    ctx.set(port, value)
                driven = inputs
            _, _, *outputs = await anext(cycles)
            rows.append(outputs)

    sim = Simulator(dut)
    sim.add_clock(1 / dut.clk_freq)
    sim.add_testbench(bench)
    sim.run()
    gates, sync, carrier, duty_clip = (np.array(column) for column in zip(*rows))
    return PWMTrace(gates=gates, sync=sync.astype(bool), carrier=carrier,
                    duty_clip=duty_clip.astype(bool))


def switch(trace, gate):
    """On/off waveform of one switch."""
    return (trace.gates >> gate) & 1


def rises(wave):
    """Cycles in which a 0/1 waveform goes from 0 to 1."""
    return np.flatnonzero((wave[1:] == 1) & (wave[:-1] == 0)) + 1


def held(values, n):
    """Piecewise-constant sequence of length ``n`` from an iterable of (value, cycles) pairs.

    The last value is held when the pairs run out before ``n`` cycles.
    """
    out = []
    for value, cycles in values:
        out += [value] * cycles
        if len(out) >= n:
            break
    return (out + [out[-1]] * n)[:n]


def duty_range(dut):
    width = dut.duty_shape.width
    return -(1 << (width - 1)), (1 << (width - 1)) - 1


def special_duties(dut):
    """Duties at the edges of the mapping: zero, one count, the dead band, full scale, beyond."""
    P, dt = dut.duty_max, dut.dead_time
    lo, hi = duty_range(dut)
    values = {
        0, 1, -1, P // 2, -(P // 3),
        dt // 2, dt // 2 + 1, -(dt // 2), -(dt // 2 + 1),                 # high side swallowed / not
        P - dt // 2, P - dt // 2 - 1, -(P - dt // 2), -(P - dt // 2 - 1),  # low side swallowed / not
        P - 1, -(P - 1), P, -P, P + 1, -(P + 1), lo, hi,
    }
    return sorted(values)


def random_stimulus(rng, dut, n):
    """Random piecewise-constant inputs, changing at any phase of the carrier.

    Duty holds last from one cycle to two carrier periods; ``en`` and ``brake`` segments from
    one cycle to one period, so both shorter and longer than the dead band.
    """
    P = dut.duty_max
    special = special_duties(dut)

    def pick():
        return rng.choice(special) if rng.random() < 0.4 else rng.randint(-P, P)

    duty = held(((pick(), rng.randint(1, 2 * dut.period)) for _ in range(n)), n)
    en = held(((int(rng.random() < 0.8), rng.randint(1, dut.period)) for _ in range(n)), n)
    brake = held(((int(rng.random() < 0.2), rng.randint(1, dut.period)) for _ in range(n)), n)
    return duty, en, brake


# 1. Carrier frequency -----------------------------------------------------------------------

def test_carrier_frequency_seed():
    dut = PWM()
    assert abs(dut.freq_actual - dut.freq) <= 1e-3 * dut.freq
    n = 4 * dut.period + 1
    trace = run(dut, [dut.duty_max // 2] * n, [1] * n, [0] * n)

    syncs = np.flatnonzero(trace.sync)
    assert list(np.diff(syncs)) == [dut.period] * (len(syncs) - 1)
    assert dut.clk_freq / np.diff(syncs)[0] == dut.freq_actual
    # The same period on the gates: one pulse per period once the duty is latched.
    pulses = rises(switch(trace, Gate.A_HI))
    assert len(pulses) >= 2 and set(np.diff(pulses)) == {dut.period}
    # A triangle of unit steps between 0 and P, bottom at sync.
    assert set(np.abs(np.diff(trace.carrier))) == {1}
    assert trace.carrier.min() == 0 and trace.carrier.max() == dut.half_period
    assert (trace.carrier[trace.sync] == 0).all()


# 2. Dead band -------------------------------------------------------------------------------

def dead_bands(trace):
    """For every switch turn-on: cycles since the other switch of its leg last turned off.

    Returns a dict from the switch to the list of its dead bands; a turn-on with the other
    switch never on before (after reset) has none.
    """
    bands = {}
    for hi, lo in LEGS:
        for on, other in ((hi, lo), (lo, hi)):
            other_wave = switch(trace, other)
            bands[on] = []
            for n in rises(switch(trace, on)):
                before = np.flatnonzero(other_wave[:n])
                if len(before):
                    bands[on].append(int(n - (before[-1] + 1)))
    return bands


def test_dead_band_seed_exact():
    dut = PWM()
    P, dt = dut.duty_max, dut.dead_time
    # Duties whose pulse and gap are both longer than the dead band, of both signs, so each
    # switch of each leg turns on after the other turned off.
    duties = [P // 2, -(P // 3), P // 5, -(P - 2 * dt)]
    n = 2 * dut.period * len(duties)
    trace = run(dut, held([(d, 2 * dut.period) for d in duties], n), [1] * n, [0] * n)
    bands = dead_bands(trace)
    assert all(bands[gate] for gate in Gate)
    assert {band for gate in Gate for band in bands[gate]} == {dt}


@pytest.mark.parametrize("config", GENERIC)
def test_dead_band_random(config):
    dut = PWM(**config)
    n = 15_000
    trace = run(dut, *random_stimulus(random.Random(2), dut, n))
    bands = dead_bands(trace)
    assert all(bands[gate] for gate in Gate)
    assert min(band for gate in Gate for band in bands[gate]) >= dut.dead_time
    # A switch that was never on before also waits for the dead band after reset.
    first_on = min(rises(switch(trace, gate))[0] for gate in Gate)
    assert first_on > dut.dead_time


# 3. Duty mapping ----------------------------------------------------------------------------

@pytest.mark.parametrize("config", [*GENERIC, SEED])
def test_duty_mapping(config):
    dut = PWM(**config)
    P, dt, period = dut.duty_max, dut.dead_time, dut.period
    duties = special_duties(dut)
    # Three periods per duty: sampled at the end of the first, steady in the third.
    n = 3 * period * len(duties) + period + 1
    duty = held([(d, 3 * period) for d in duties], n)
    trace = run(dut, duty, [1] * n, [0] * n)

    checked = set()
    for s in np.flatnonzero(trace.sync)[2:]:
        if s + period + 1 > n or duty[s - 1] != duty[s - 1 - period]:
            continue
        latched, clipped = clip_duty(duty[s - 1], P)
        assert trace.duty_clip[s] == clipped, duty[s - 1]
        # Gates are registered: the period's commands show from s + 1 on.
        window = trace.gates[s + 1:s + 1 + period]
        measured = Gates(*(int(((window >> gate) & 1).sum()) for gate in Gate))
        assert measured == on_cycles(duty[s - 1], half_period=P, dead_time=dt), duty[s - 1]
        # The spec, directly: the driving high side is commanded 2*|d| cycles, of which it
        # loses one dead band at turn-on, when neither pulse nor gap is swallowed.
        high = 2 * abs(latched)
        if dt < high < period - dt:
            assert measured.a_hi + measured.b_hi + dt == high
            assert measured.a_lo + measured.b_lo + dt == 2 * period - high
        checked.add(duty[s - 1])
    assert checked == set(duties)
    assert trace.duty_clip[~trace.sync].sum() == 0


@pytest.mark.parametrize("config", GENERIC)
def test_mid_period_changes_never_cut_or_double_a_pulse(config):
    dut = PWM(**config)
    P, dt, period = dut.duty_max, dut.dead_time, dut.period
    n = 20_000
    # Below full scale, so every period has a gap at the bottom and a pulse of its own duty.
    duties = [d for d in range(-(P - 1), P)]
    rng = random.Random(5)
    duty = held(((rng.choice(duties), rng.randint(1, period // 2)) for _ in range(n)), n)
    trace = run(dut, duty, [1] * n, [0] * n)

    for s in np.flatnonzero(trace.sync)[1:]:
        if s + period + 1 > n:
            break
        d = duty[s - 1]
        for leg, (hi, _) in zip("AB", LEGS):
            on = np.flatnonzero(switch(trace, hi)[s + 1:s + 1 + period])
            driving = (leg == "A") == (d >= 0)
            if not driving or 2 * abs(d) <= dt:
                assert len(on) == 0, (s, d, leg)
                continue
            # One contiguous pulse: commanded on phases P-|d| .. P+|d|-1, delayed by the
            # output register, its turn-on by the dead band as well.
            assert list(on) == list(range(P - abs(d) + dt, P + abs(d))), (s, d, leg)


def test_latency():
    dut = PWM(**GENERIC[0].values[0])
    P, dt, period = dut.duty_max, dut.dead_time, dut.period
    d = P // 2
    expected = on_cycles(d, half_period=P, dead_time=dt)
    s0 = 2 * period   # a sync cycle: carrier bottom
    for change, governs in ((s0, s0 + dut.latency), (s0 - 1, s0)):
        n = governs + 2 * period
        trace = run(dut, [0] * change + [d] * (n - change), [1] * n, [0] * n)
        assert trace.sync[governs]

        def high_side(s):
            return int(switch(trace, Gate.A_HI)[s + 1:s + 1 + period].sum())
        assert high_side(governs) == expected.a_hi
        assert high_side(governs - period) == 0


# 4. Safety: no shoot-through, enable and brake ----------------------------------------------

@pytest.mark.parametrize("config", GENERIC)
def test_no_shoot_through_and_safe_state(config):
    dut = PWM(**config)
    dt = dut.dead_time
    n = 30_000
    duty, en, brake = random_stimulus(random.Random(7), dut, n)
    trace = run(dut, duty, en, brake)
    en, brake = np.array(en), np.array(brake)

    for hi, lo in LEGS:
        assert not (switch(trace, hi) & switch(trace, lo)).any()
    # en = 0 turns every switch off in the next cycle, brake or not.
    assert (trace.gates[1:][en[:-1] == 0] == 0).all()
    # Braking: high sides off in the next cycle; low sides on once held for a dead band.
    braking = (en == 1) & (brake == 1)
    highs = (1 << Gate.A_HI) | (1 << Gate.B_HI)
    lows = (1 << Gate.A_LO) | (1 << Gate.B_LO)
    assert (trace.gates[1:][braking[:-1]] & highs == 0).all()
    settled = np.convolve(braking.astype(int), np.ones(dt + 1, dtype=int))[:n] == dt + 1
    assert settled.any()
    assert (trace.gates[1:][settled[:-1]] == lows).all()
    # Out of the safe state only through a dead band: a switch turning on in cycle m had en
    # high in each of the dead_time + 1 cycles before.
    for gate in Gate:
        for m in rises(switch(trace, gate)):
            assert m >= dt + 1 and en[m - 1 - dt:m].all(), (gate, m)
    # The stimulus really went through all states.
    assert (en == 0).any() and braking.any() and ((en == 1) & (brake == 0)).any()


# 5. HDL against the model -------------------------------------------------------------------

@pytest.mark.parametrize("config, n", [
    *[pytest.param(p.values[0], 20_000, id=p.id) for p in GENERIC],
    pytest.param(SEED.values[0], 12 * PWM().period, id="seed"),
])
def test_matches_model(config, n):
    dut = PWM(**config)
    stimulus = random_stimulus(random.Random(11), dut, n)
    hdl = run(dut, *stimulus)
    model = simulate(PWMModel.like(dut), *stimulus)
    for field in ("gates", "sync", "carrier", "duty_clip"):
        got, want = getattr(hdl, field), getattr(model, field)
        mismatch = np.flatnonzero(got != want)
        assert len(mismatch) == 0, (field, mismatch[:1], got[mismatch[:1]], want[mismatch[:1]])


# 6. Configuration errors --------------------------------------------------------------------

SEED_P = PWM().half_period
CLK = PWM().clk_freq


@pytest.mark.parametrize("kwargs, message", [
    (dict(clk_freq=0), r"clk_freq must be a positive finite frequency in Hz, in (0, inf), not 0"),
    (dict(clk_freq=-50e6), r"clk_freq must be a positive finite frequency in Hz"),
    (dict(clk_freq=float("inf")), r"clk_freq must be a positive finite frequency in Hz"),
    (dict(clk_freq="50e6"), r"clk_freq must be a positive finite frequency in Hz"),
    (dict(freq=0), rf"freq must be in (0, {CLK / 4!r}] Hz (at most clk_freq / 4, two counts "
                   rf"per half period), not 0"),
    (dict(freq=-18e3), rf"freq must be in (0, {CLK / 4!r}] Hz"),
    (dict(freq=CLK / 3), rf"freq must be in (0, {CLK / 4!r}] Hz"),
    (dict(freq=float("nan")), rf"freq must be in (0, {CLK / 4!r}] Hz"),
    (dict(dead_time=0), rf"dead_time must be an integer number of cycles in [1, {SEED_P - 1}] "
                        rf"(below half_period = {SEED_P} at freq = 18000.0 Hz), not 0"),
    (dict(dead_time=SEED_P), rf"dead_time must be an integer number of cycles in "
                             rf"[1, {SEED_P - 1}]"),
    (dict(dead_time=2 * SEED_P), rf"dead_time must be an integer number of cycles in "
                                 rf"[1, {SEED_P - 1}]"),
    (dict(dead_time=64.0), r"dead_time must be an integer number of cycles"),
    (dict(freq=CLK / 4, dead_time=2), r"dead_time must be an integer number of cycles in "
                                      r"[1, 1] (below half_period = 2"),
])
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        PWM(**kwargs)


def test_parameter_bounds_accepted():
    assert PWM(dead_time=SEED_P - 1).dead_time == SEED_P - 1
    fastest = PWM(freq=CLK / 4, dead_time=1)
    assert fastest.half_period == 2 and fastest.period == 4


def test_properties_seed():
    dut = PWM()
    P = dut.half_period
    assert dut.period == 2 * P and dut.duty_max == P
    assert dut.latency == dut.period
    lo, hi = duty_range(dut)
    assert lo < -P and hi > P                 # out-of-range commands are visible, then clipped
    assert dut.carrier_shape.width == P.bit_length()
    assert len(dut.gates) == len(Gate)


# 7. Verilog ---------------------------------------------------------------------------------

def test_verilog():
    text = verilog.convert(PWM())
    for port in ("duty", "en", "brake", "gates", "sync", "carrier", "duty_clip"):
        assert re.search(rf"\b(input|output)\b[^;]*\b{port}\b", text), port


# 8. One carrier for several bridges ---------------------------------------------------------

class SharedCarrier(wiring.Component):
    """One :class:`Carrier` feeding ``n`` :class:`PWMChannel` of the same plan (with
    ``beyond_in``, channels told whether the duty is beyond the carrier's range, as the
    co-simulation's servo unit tells them)."""

    def __init__(self, plan, n, beyond_in=False):
        self.plan, self.n, self.beyond_in = plan, n, beyond_in
        super().__init__({
            **{f"duty{i}": In(signed(plan.duty_width)) for i in range(n)},
            **{f"en{i}": In(1) for i in range(n)},
            **{f"brake{i}": In(1) for i in range(n)},
            **{f"gates{i}": Out(len(Gate)) for i in range(n)},
            **{f"duty_clip{i}": Out(1) for i in range(n)},
            "sync": Out(1),
            "carrier": Out(plan.carrier_width),
        })

    def elaborate(self, platform):
        m = Module()
        m.submodules.carrier = carrier = Carrier(plan=self.plan)
        m.d.comb += [self.sync.eq(carrier.sync), self.carrier.eq(carrier.count)]
        for i in range(self.n):
            m.submodules[f"channel{i}"] = channel = PWMChannel(plan=self.plan,
                                                               beyond_in=self.beyond_in)
            wiring.connect(m, carrier, channel.carrier)
            if self.beyond_in:
                m.d.comb += channel.duty_beyond.eq(
                    duty_beyond(getattr(self, f"duty{i}"), self.plan))
            m.d.comb += [
                channel.duty.eq(getattr(self, f"duty{i}")),
                channel.en.eq(getattr(self, f"en{i}")),
                channel.brake.eq(getattr(self, f"brake{i}")),
                getattr(self, f"gates{i}").eq(channel.gates),
                getattr(self, f"duty_clip{i}").eq(channel.duty_clip),
            ]
        return m


@pytest.mark.parametrize("config", [
    pytest.param(dict(freq=1e6, dead_time=4), id="P25-dt4"),
    pytest.param(dict(freq=1e6, dead_time=1), id="P25-dt1"),
    pytest.param(dict(freq=2.5e6, dead_time=8), id="P10-dt8"),
])
@pytest.mark.parametrize("beyond_in", [False, True])
def test_one_carrier_feeds_many_channels_each_as_its_own_pwm(config, beyond_in):
    single = PWM(**config)
    n_channels, n = 3, 6_000
    dut = SharedCarrier(single.plan, n_channels, beyond_in)
    stimuli = [random_stimulus(random.Random(30 + i), single, n) for i in range(n_channels)]
    ports = [(getattr(dut, f"gates{i}"), getattr(dut, f"duty_clip{i}"))
             for i in range(n_channels)]
    rows = []

    async def bench(ctx):
        cycles = aiter(ctx.tick().sample(dut.sync, dut.carrier, *(p for pair in ports
                                                                    for p in pair)))
        for k in range(n):
            for i, (duty, en, brake) in enumerate(stimuli):
                ctx.set(getattr(dut, f"duty{i}"), duty[k])
                ctx.set(getattr(dut, f"en{i}"), en[k])
                ctx.set(getattr(dut, f"brake{i}"), brake[k])
            _, _, *outputs = await anext(cycles)
            rows.append(outputs)

    sim = Simulator(dut)
    sim.add_clock(1 / single.clk_freq)
    sim.add_testbench(bench)
    sim.run()
    columns = [np.array(column) for column in zip(*rows)]
    for i, stimulus in enumerate(stimuli):
        model = simulate(PWMModel.like(single), *stimulus)
        assert np.array_equal(columns[0].astype(bool), model.sync)
        assert np.array_equal(columns[1], model.carrier)
        gates, clip = columns[2 + 2 * i], columns[3 + 2 * i].astype(bool)
        mismatch = np.flatnonzero(gates != model.gates)
        assert len(mismatch) == 0, (i, mismatch[:1])
        assert np.array_equal(clip, model.duty_clip), i
        # The stimulus reaches the dead band and the clipping on every channel.
        assert clip.any() and (gates != 0).any()


def test_channel_takes_only_a_carrier_of_its_plan():
    carrier = Carrier(freq=1e6, dead_time=4)
    assert PWMChannel(freq=1e6, dead_time=4).signature.members["carrier"].signature \
        == carrier.signature.flip()
    assert PWMChannel(freq=1e6, dead_time=5).signature.members["carrier"].signature \
        != carrier.signature.flip()
    # The dead band's time base is just wide enough to tell dead_time cycles apart.
    assert carrier.signature.time_width == 2
    assert Carrier().signature.time_width == 6 and Carrier(dead_time=65).signature.time_width == 7
