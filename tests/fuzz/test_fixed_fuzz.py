"""Property checks of the fixed-point core against exact rational arithmetic.

The reference below is written from the documented rules alone (:class:`Rounding`'s
docstrings, the PI rule in the docstring of :mod:`hdl.loops`), in :class:`fractions.Fraction`
and Python integers, and checked on hand-computed cases first. It is compared with the
Python twins (:mod:`description.fixed`, :mod:`hdl.models.loops`) over many examples and with
the gateware (:mod:`hdl.fixed`, :class:`hdl.loops.PI`) in Amaranth's simulator over a few.

Budget (``derandomize=True``, so every run draws the same examples): 400 examples for each
integer rule, 300 for each float conversion, 150 PI sequences of up to 12 steps against the
model; in simulation 40 combinational blocks of up to 24 values and 20 PI sequences (plain
and pipelined) of up to 6 strobes. The file runs in about 10 s on one core.
"""

import math
import re
from fractions import Fraction

import pytest
from amaranth.hdl import Module, Signal, signed, unsigned
from amaranth.sim import Simulator
from hypothesis import HealthCheck, example, given, settings, strategies as st

from description.fixed import Q, UQ, QFormat, Rounding, saturate_int, shift_round
from description.plan import LoopPlan
from hdl.fixed import hdl_saturate, hdl_shift_round
from hdl.loops import GAIN_FORMAT, PI
from hdl.models.loops import PIModel


#: Common settings: reproducible draws, no example database, no per-example deadline.
FIXED = dict(deadline=None, derandomize=True, database=None)
#: The simulated cases build a simulator per example, which the health check calls slow.
SLOW = dict(FIXED, suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------ the exact reference

def exact_round(q, rounding):
    """The integer that rational ``q`` rounds to, by the rule :class:`Rounding` documents."""
    q = Fraction(q)
    down = q.numerator // q.denominator              # floor, exact
    if rounding is Rounding.FLOOR:
        return down
    if rounding is Rounding.TRUNCATE:                # towards zero
        return down if q >= 0 or down == q else down + 1
    if rounding is Rounding.NEAREST:                 # nearest, ties towards plus infinity
        return down + 1 if q - down >= Fraction(1, 2) else down
    raise AssertionError(rounding)


def raw_range(int_bits, frac_bits, signed_):
    """``(lowest, highest)`` raw integer of a format, from its bit counts alone."""
    magnitude_bits = int_bits + frac_bits
    if signed_:
        return -(2 ** magnitude_bits), 2 ** magnitude_bits - 1
    return 0, 2 ** magnitude_bits - 1


def exact_saturate(n, int_bits, frac_bits, signed_):
    """``(clamped, outside)``: ``n`` clamped into the format, and whether it was outside."""
    lo, hi = raw_range(int_bits, frac_bits, signed_)
    if n > hi:
        return hi, True
    if n < lo:
        return lo, True
    return n, False


def exact_to_raw(x, fmt, rounding):
    """What :meth:`QFormat.to_raw` must return for a finite ``x``, in exact arithmetic."""
    scaled = Fraction(x) * Fraction(2) ** fmt.frac_bits
    return exact_saturate(exact_round(scaled, rounding), fmt.int_bits, fmt.frac_bits,
                          fmt.signed)


def exact_pi(steps, *, shift, out_limit, integral):
    """The PI rule of :mod:`hdl.loops` in rationals: ``[(out, sat, windup), ...]`` for
    ``steps = [(setpoint, feedback, kp, ki), ...]`` (raw integers)."""
    scale = Fraction(2) ** shift
    i_lim = out_limit * 2 ** shift
    integrator = 0
    results = []

    def rounded(u):
        return exact_round(Fraction(u) / scale, Rounding.NEAREST)

    def clip(value, limit):
        return max(-limit, min(limit, value)), abs(value) > limit

    for sp, fb, kp, ki in steps:
        e = sp - fb
        p = kp * e
        if not integral:
            out, sat = clip(rounded(p), out_limit)
            results.append((out, sat, False))
            continue
        increment = ki * e
        candidate, clamped = clip(integrator + increment, i_lim)
        trial = rounded(p + candidate)
        held = (trial > out_limit and increment > 0) or (trial < -out_limit and increment < 0)
        if not held:
            integrator = candidate
        out, sat = clip(rounded(p + integrator), out_limit)
        results.append((out, sat, clamped or held))
    return results


def test_reference_on_hand_computed_cases():
    half, third = Fraction(1, 2), Fraction(1, 3)
    assert [exact_round(q, Rounding.FLOOR) for q in (Fraction(5, 2), Fraction(-5, 2), -third)] \
        == [2, -3, -1]
    assert [exact_round(q, Rounding.TRUNCATE) for q in (Fraction(5, 2), Fraction(-5, 2), -third)] \
        == [2, -2, 0]
    # Ties go up, towards plus infinity, on both sides of zero.
    assert [exact_round(q, Rounding.NEAREST) for q in (half, -half, Fraction(5, 2),
                                                       Fraction(-5, 2), Fraction(-7, 4))] \
        == [1, 0, 3, -2, -2]
    assert exact_round(Fraction(7), Rounding.TRUNCATE) == 7
    assert raw_range(3, 4, True) == (-128, 127) and raw_range(4, 12, False) == (0, 65535)
    assert exact_saturate(128, 3, 4, True) == (127, True)
    assert exact_saturate(-129, 3, 4, True) == (-128, True)
    assert exact_saturate(-128, 3, 4, True) == (-128, False)
    assert exact_saturate(-1, 4, 12, False) == (0, True)
    # 2.4 in UQ4.12: 9830.4 -> 9830; 1/32 in Q3.4 is half an LSB -> 1 (tie up).
    assert exact_to_raw(2.4, UQ(4, 12), Rounding.NEAREST) == (9830, False)
    assert exact_to_raw(Fraction(1, 32), Q(3, 4), Rounding.NEAREST) == (1, False)
    assert exact_to_raw(Fraction(-1, 32), Q(3, 4), Rounding.NEAREST) == (0, False)
    # PI, shift 2, limit 10: e = 6, p = 12, I = 6 -> u = 18 -> 4.5 -> 5.
    assert exact_pi([(6, 0, 2, 1)], shift=2, out_limit=10, integral=True) == [(5, False, False)]
    # e = 100: p = 100, I' = clamp(100, 40) = 40 -> 35 -> clipped to 10; the trial output
    # is pinned high and the increment positive, so the integrator is held at 0.
    assert exact_pi([(100, 0, 1, 1), (0, 0, 0, 0)], shift=2, out_limit=10, integral=True) == \
        [(10, True, True), (0, False, False)]
    assert exact_pi([(-9, 0, 1, 0)], shift=1, out_limit=3, integral=False) == [(-3, True, False)]


# ------------------------------------------------------------------ strategies

roundings = st.sampled_from(list(Rounding))


@st.composite
def formats(draw, *, max_width=48):
    signed_ = draw(st.booleans())
    int_bits = draw(st.integers(-4, 40))
    frac_bits = draw(st.integers(-4, 24))
    width = int_bits + frac_bits + signed_
    if not 1 <= width <= max_width:
        frac_bits += 1 - width if width < 1 else max_width - width
    return QFormat(int_bits, frac_bits, signed=signed_)


@st.composite
def near_bounds(draw, fmt):
    """A raw integer anywhere, or within a few units of either end of ``fmt``."""
    lo, hi = raw_range(fmt.int_bits, fmt.frac_bits, fmt.signed)
    return draw(st.one_of(st.integers(lo - 4, lo + 4), st.integers(hi - 4, hi + 4),
                          st.integers(lo, hi), st.integers(-(1 << 60), 1 << 60)))


# ------------------------------------------------------------------ Python twins

@settings(max_examples=400, **FIXED)
@given(value=st.integers(-(1 << 70), 1 << 70), shift=st.integers(0, 72), rounding=roundings)
@example(value=-5, shift=1, rounding=Rounding.NEAREST)         # -2.5 -> -2
@example(value=-5, shift=1, rounding=Rounding.TRUNCATE)        # -2.5 -> -2
@example(value=-1, shift=72, rounding=Rounding.TRUNCATE)       # tiny negative -> 0
def test_shift_round_is_the_exact_rounding(value, shift, rounding):
    assert shift_round(value, shift, rounding) == exact_round(Fraction(value, 2 ** shift),
                                                              rounding)


@settings(max_examples=400, **FIXED)
@given(data=st.data(), fmt=formats())
def test_saturate_int_clamps_and_flags_exactly_outside(data, fmt):
    value = data.draw(near_bounds(fmt))
    got = saturate_int(value, fmt)
    assert got == exact_saturate(value, fmt.int_bits, fmt.frac_bits, fmt.signed)
    assert fmt.min_raw <= got[0] <= fmt.max_raw


@settings(max_examples=300, **FIXED)
@given(fmt=formats(max_width=40), rounding=roundings,
       x=st.floats(allow_nan=False, allow_infinity=False))
# The float sum 0.49999999999999994 + 0.5 is 1.0: a rounding of the scaled float plus half
# an LSB took these for ties and rounded them up.
@example(fmt=Q(3, 4), rounding=Rounding.NEAREST, x=0.49999999999999994 / 16)
@example(fmt=Q(0, 0), rounding=Rounding.NEAREST, x=0.49999999999999994)
@example(fmt=Q(3, 4), rounding=Rounding.NEAREST, x=1 / 32)
@example(fmt=Q(3, 4), rounding=Rounding.NEAREST, x=-1 / 32)
@example(fmt=Q(3, 4), rounding=Rounding.TRUNCATE, x=-8.0625)
def test_to_raw_is_exact_rounding_then_saturation(fmt, rounding, x):
    want = exact_to_raw(x, fmt, rounding)
    assert fmt.to_raw(x, rounding) == want
    if want[1]:
        with pytest.raises(ValueError, match=rf"does not fit {re.escape(str(fmt))}: allowed "
                                             rf"range is"):
            fmt.to_raw(x, rounding, saturate=False)
    else:
        assert fmt.to_raw(x, rounding, saturate=False) == want


@settings(max_examples=100, **FIXED)
@given(fmt=formats(), rounding=roundings,
       x=st.fractions(min_value=-(1 << 45), max_value=1 << 45, max_denominator=1 << 30))
def test_to_raw_of_rationals_is_exact(fmt, rounding, x):
    assert fmt.to_raw(x, rounding) == exact_to_raw(x, fmt, rounding)


@pytest.mark.parametrize("fmt", [Q(3, 4), UQ(4, 12), Q(31, 0)], ids=str)
def test_to_raw_of_infinities_saturates_and_nan_raises(fmt):
    # An infinity is out of range at its end (it raised OverflowError from math.floor).
    assert fmt.to_raw(math.inf) == (fmt.max_raw, True)
    assert fmt.to_raw(-math.inf) == (fmt.min_raw, True)
    with pytest.raises(ValueError, match=rf"inf does not fit {re.escape(str(fmt))}"):
        fmt.to_raw(math.inf, saturate=False)
    with pytest.raises(ValueError, match=rf"NaN cannot be converted to {re.escape(str(fmt))}"):
        fmt.to_raw(math.nan)


@settings(max_examples=300, **FIXED)
@given(fmt=formats(max_width=40),
       x=st.one_of(st.floats(), st.integers(-(1 << 42), 1 << 42)))
@example(fmt=UQ(4, 12), x=16.0)
@example(fmt=UQ(4, 12), x=15.99990)          # rounds up to 2**16: does not fit
@example(fmt=UQ(4, 12), x=-0.0001)           # rounds to 0: fits
def test_quantize_accepts_exactly_what_fits_and_names_the_rest(fmt, x):
    finite = not (isinstance(x, float) and not math.isfinite(x))
    if not finite:
        with pytest.raises(ValueError, match=r"^gain_k must be finite, not "):
            fmt.quantize("gain_k", x)
        return
    raw, outside = exact_to_raw(x, fmt, Rounding.NEAREST)
    if outside:
        with pytest.raises(ValueError, match=rf"^gain_k = .* does not fit its format "
                                             rf"{re.escape(str(fmt))}: allowed range is"):
            fmt.quantize("gain_k", x)
    else:
        assert fmt.quantize("gain_k", x) == raw


@settings(max_examples=300, **FIXED)
@given(data=st.data(), fmt=formats())
def test_bits_round_trip_and_raw_values(data, fmt):
    lo, hi = raw_range(fmt.int_bits, fmt.frac_bits, fmt.signed)
    raw = data.draw(st.integers(lo, hi))
    assert fmt.from_bits(raw % (1 << fmt.width)) == raw
    assert Fraction(fmt.from_raw(raw)) == Fraction(raw) * Fraction(2) ** -fmt.frac_bits
    with pytest.raises(ValueError, match=rf"raw value {hi + 1} is outside"):
        fmt.from_raw(hi + 1)


# ------------------------------------------------------------------ the PI model

@st.composite
def pi_cases(draw, *, max_steps=12):
    in_format = draw(st.sampled_from([Q(15, 8), Q(31, 0), Q(11, 0), Q(7, 4)]))
    out_limit = draw(st.sampled_from([1, 127, 1389, 2047, (1 << 23) - 1]))
    integral = draw(st.booleans())
    finest = in_format.frac_bits + GAIN_FORMAT.frac_bits
    scale_log2 = draw(st.integers(finest - 24, finest))
    plan = LoopPlan(in_format=in_format, out_limit=out_limit, scale_log2=scale_log2,
                    integral=integral, pipelined=draw(st.booleans()))
    lo, hi = in_format.min_raw, in_format.max_raw
    small = 1 << min(in_format.width - 1, 12)
    values = st.one_of(st.integers(lo, hi), st.integers(-small, small), st.sampled_from([lo, hi]))
    gains = st.one_of(st.integers(0, GAIN_FORMAT.max_raw), st.sampled_from([0, 1,
                                                                           GAIN_FORMAT.max_raw]))
    steps = draw(st.lists(st.tuples(values, values, gains, gains), min_size=1,
                          max_size=max_steps))
    return plan, steps


@settings(max_examples=150, **FIXED)
@given(case=pi_cases())
def test_pi_model_is_the_documented_rule(case):
    plan, steps = case
    model = PIModel.like(plan)
    got = []
    for sp, fb, kp, ki in steps:
        r = model.step(sp, fb, kp, ki if plan.integral else 0)
        got.append((r.out, r.sat, r.windup))
        assert abs(model.integrator) <= plan.integrator_limit
    steps = [(sp, fb, kp, ki if plan.integral else 0) for sp, fb, kp, ki in steps]
    assert got == exact_pi(steps, shift=plan.shift, out_limit=plan.out_limit,
                           integral=plan.integral)


# ------------------------------------------------------------------ the gateware

@st.composite
def comb_cases(draw):
    fmt = draw(formats(max_width=20))
    in_signed = draw(st.booleans())
    width = draw(st.integers(1, 24))
    shift = draw(st.integers(0, 8))
    rounding = draw(roundings)
    lo, hi = (-(1 << (width - 1)), (1 << (width - 1)) - 1) if in_signed else (0, (1 << width) - 1)
    values = draw(st.lists(st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi])),
                           min_size=1, max_size=24))
    return fmt, in_signed, width, shift, rounding, values


@settings(max_examples=40, **SLOW)
@given(case=comb_cases())
def test_gateware_rounding_and_saturation_are_exact(case):
    fmt, in_signed, width, shift, rounding, values = case
    x = Signal(signed(width) if in_signed else unsigned(width))
    rounded = Signal(signed(width + 2))
    clamped = Signal(fmt.shape)
    overflow = Signal()
    sat, ovf = hdl_saturate(x, fmt)
    m = Module()
    m.d.comb += [rounded.eq(hdl_shift_round(x, shift, rounding)), clamped.eq(sat),
                 overflow.eq(ovf)]
    seen = []

    async def bench(ctx):
        for value in values:
            ctx.set(x, value)
            seen.append((ctx.get(rounded), ctx.get(clamped), bool(ctx.get(overflow))))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    want = [(exact_round(Fraction(v, 2 ** shift), rounding),
             *exact_saturate(v, fmt.int_bits, fmt.frac_bits, fmt.signed)) for v in values]
    assert seen == want


@settings(max_examples=20, **SLOW)
@given(case=pi_cases(max_steps=6))
def test_pi_gateware_is_the_documented_rule(case):
    plan, steps = case
    dut = PI(plan=plan)
    seen = []

    async def bench(ctx):
        for sp, fb, kp, ki in steps:
            ctx.set(dut.kp, kp)
            if plan.integral:
                ctx.set(dut.ki, ki)
            ctx.set(dut.setpoint, sp)
            ctx.set(dut.feedback, fb)
            ctx.set(dut.strobe, 1)
            await ctx.tick()
            ctx.set(dut.strobe, 0)
            for _ in range(plan.latency + 1):
                if ctx.get(dut.valid):
                    break
                await ctx.tick()
            else:
                raise AssertionError(f"no valid within {plan.latency + 1} cycles")
            seen.append((ctx.get(dut.out), bool(ctx.get(dut.sat)), bool(ctx.get(dut.windup))))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    steps = [(sp, fb, kp, ki if plan.integral else 0) for sp, fb, kp, ki in steps]
    assert seen == exact_pi(steps, shift=plan.shift, out_limit=plan.out_limit,
                            integral=plan.integral)
