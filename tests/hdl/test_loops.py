import random

import pytest
from amaranth.sim import Simulator

from description.plan import LoopPlan
from hdl.fixed import Q
from hdl.loops import PI, GAIN_FORMAT
from hdl.models.loops import PIModel


SPEED_IN = Q(15, 8)     # speed command / estimate: counts per speed period, 8 fraction bits
POSITION_IN = Q(31, 0)  # position in counts


def run_against_model(dut, stimulus, *, gains_change=True):
    """Drive random strobes into ``dut`` and compare every evaluation with the model."""
    model = PIModel.like(dut)
    seen = []

    async def bench(ctx):
        for sp, fb, kp, ki, reset in stimulus:
            ctx.set(dut.kp, kp)
            if dut.integral:
                ctx.set(dut.ki, ki)
            if reset:
                ctx.set(dut.reset, 1)
                await ctx.tick()
                ctx.set(dut.reset, 0)
                model.reset()
                assert ctx.get(dut.out) == 0
            ctx.set(dut.setpoint, sp)
            ctx.set(dut.feedback, fb)
            ctx.set(dut.strobe, 1)
            await ctx.tick()
            ctx.set(dut.strobe, 0)
            # The setpoint may change while the evaluation runs: it was sampled at the strobe.
            ctx.set(dut.setpoint, 0)
            for cycle in range(1, dut.latency + 2):
                if ctx.get(dut.valid):
                    break
                await ctx.tick()
            assert cycle == dut.latency
            expect = model.step(sp, fb, kp, ki)
            got = (ctx.get(dut.out), bool(ctx.get(dut.sat)), bool(ctx.get(dut.windup)))
            assert got == (expect.out, expect.sat, expect.windup), (sp, fb, kp, ki)
            seen.append(expect)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return seen


def random_stimulus(rng, n, fmt, span, *, reset_every=0):
    out = []
    for k in range(n):
        sp = rng.randint(max(fmt.min_raw, -span), min(fmt.max_raw, span))
        fb = rng.randint(max(fmt.min_raw, -span), min(fmt.max_raw, span))
        kp = rng.choice([0, 1, GAIN_FORMAT.max_raw, rng.randint(0, GAIN_FORMAT.max_raw)])
        ki = rng.choice([0, 1, GAIN_FORMAT.max_raw, rng.randint(0, GAIN_FORMAT.max_raw >> 4)])
        out.append((sp, fb, kp, ki, bool(reset_every and k % reset_every == reset_every - 1)))
    return out


def _pi(pipelined, **kwargs):
    """A :class:`PI` of these parameters, as the 50 MHz build makes it or pipelined."""
    if not pipelined:
        return PI(**kwargs)
    dut = PI(plan=LoopPlan(**kwargs, pipelined=True))
    assert dut.latency > LoopPlan(**kwargs).latency
    return dut


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("scale_log2", [-8, 0, 5])
def test_speed_pi_bit_exact(scale_log2, pipelined):
    rng = random.Random(scale_log2)
    dut = _pi(pipelined, in_format=SPEED_IN, out_limit=1389, scale_log2=scale_log2)
    span = SPEED_IN.max_raw if scale_log2 < 0 else 1 << 14
    steps = run_against_model(dut, random_stimulus(rng, 250, SPEED_IN, span, reset_every=60))
    # The stimulus must have exercised both limits and the anti-windup, or it proved little.
    assert any(s.sat and s.out == dut.out_limit for s in steps)
    assert any(s.sat and s.out == -dut.out_limit for s in steps)
    assert any(s.windup for s in steps)
    assert any(not s.sat for s in steps)


@pytest.mark.parametrize("pipelined", [False, True])
def test_speed_pi_small_errors_bit_exact(pipelined):
    # Small errors around zero, where rounding and the integrator's slow build-up matter.
    rng = random.Random(7)
    dut = _pi(pipelined, in_format=SPEED_IN, out_limit=1389, scale_log2=5)
    kp, ki = GAIN_FORMAT.quantize("kp", 3.17), GAIN_FORMAT.quantize("ki", 0.05)
    stim = [(rng.randint(-300, 300), rng.randint(-300, 300), kp, ki, False) for _ in range(300)]
    steps = run_against_model(dut, stim)
    assert len({s.out for s in steps}) > 20


@pytest.mark.parametrize("pipelined", [False, True])
def test_position_p_bit_exact(pipelined):
    rng = random.Random(1)
    dut = _pi(pipelined, in_format=POSITION_IN, out_limit=Q(15, 8).max_raw, out_frac_bits=8,
              scale_log2=-8, integral=False)
    assert not hasattr(dut, "ki")
    stim = random_stimulus(rng, 200, POSITION_IN, 1 << 31)
    stim += random_stimulus(rng, 100, POSITION_IN, 1 << 12)
    steps = run_against_model(dut, stim)
    assert any(s.sat for s in steps) and any(not s.sat for s in steps)
    assert not any(s.windup for s in steps)


def test_integrator_anti_windup_recovers_quickly():
    """After a long saturation the output leaves the limit as soon as the error reverses."""
    dut = PI(in_format=SPEED_IN, out_limit=1389, scale_log2=5)
    kp, ki = GAIN_FORMAT.quantize("kp", 3.17), GAIN_FORMAT.quantize("ki", 0.05)
    big = 100 << 8
    stim = [(big, 0, kp, ki, False)] * 200 + [(-(1 << 8), 0, kp, ki, False)] * 3
    steps = run_against_model(dut, stim)
    assert steps[199].out == dut.out_limit and steps[199].windup
    # With clamping alone the integrator would sit at its limit; conditional integration
    # keeps it where the output first saturated, so a small reversed error unsaturates it.
    assert steps[-1].out < dut.out_limit


@pytest.mark.parametrize("kwargs, match", [
    (dict(in_format=SPEED_IN, out_limit=0), r"out_limit must be an integer in \[1, 2\*\*40\)"),
    (dict(in_format=SPEED_IN, out_limit=1389, scale_log2=21), r"scale_log2 must be <= 20"),
    (dict(in_format=Q(15, 8), out_limit=1389, gain_format=Q(3, 12)), r"gain_format must be an unsigned"),
])
def test_bad_parameters(rejects, kwargs, match):
    rejects(lambda: PI(**kwargs), match)


def test_gain_that_does_not_fit_is_rejected():
    with pytest.raises(ValueError, match=r"kp = 16\.5 does not fit its format UQ4\.12: allowed range is \[0\.0, 15\.99"):
        GAIN_FORMAT.quantize("kp", 16.5)
    with pytest.raises(ValueError, match=r"ki = -0\.1 does not fit"):
        GAIN_FORMAT.quantize("ki", -0.1)
