import math
import random

import pytest
from amaranth.hdl import Signal, signed
from amaranth.sim import Simulator

from hdl.fixed import (Q, UQ, Rounding, hdl_saturate, hdl_shift_round, saturate_int,
                       shift_round)


@pytest.mark.parametrize("rounding", list(Rounding))
def test_shift_round_matches_float_definition(rounding):
    rng = random.Random(rounding.value)
    for _ in range(2000):
        value, shift = rng.randint(-1 << 40, 1 << 40), rng.randint(0, 20)
        exact = value / (1 << shift)
        want = {Rounding.FLOOR: math.floor(exact), Rounding.NEAREST: math.floor(exact + 0.5),
                Rounding.TRUNCATE: math.trunc(exact)}[rounding]
        assert shift_round(value, shift, rounding) == want


@pytest.mark.parametrize("rounding", list(Rounding))
@pytest.mark.parametrize("shift", [0, 1, 5])
def test_gateware_twins_bit_exact(rounding, shift):
    fmt = Q(3, 4)
    x = Signal(signed(14))
    rounded = Signal(signed(14))
    clamped = Signal(fmt.shape)
    overflow = Signal()
    sat, ovf = hdl_saturate(x, fmt)
    from amaranth.hdl import Module
    m = Module()
    m.d.comb += [rounded.eq(hdl_shift_round(x, shift, rounding)), clamped.eq(sat),
                 overflow.eq(ovf)]

    async def bench(ctx):
        for value in range(-(1 << 13), 1 << 13, 7):
            ctx.set(x, value)
            assert ctx.get(rounded) == shift_round(value, shift, rounding)
            assert (ctx.get(clamped), bool(ctx.get(overflow))) == saturate_int(value, fmt)

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()


@pytest.mark.parametrize("in_signed", [True, False])
@pytest.mark.parametrize("fmt", [Q(3, 4), UQ(3, 4), Q(0, 1), UQ(1, 0), Q(7, 0), UQ(9, 0)],
                         ids=str)
@pytest.mark.parametrize("width", [1, 2, 6, 8, 9, 11])
def test_saturate_twin_on_every_input(in_signed, fmt, width):
    """Every value of inputs narrower, as wide as and wider than the format, of both
    signednesses, against :func:`saturate_int`."""
    from amaranth.hdl import Module, unsigned

    x = Signal(signed(width) if in_signed else unsigned(width))
    clamped = Signal(fmt.shape)
    overflow = Signal()
    sat, ovf = hdl_saturate(x, fmt)
    m = Module()
    m.d.comb += [clamped.eq(sat), overflow.eq(ovf)]
    lo, hi = (-(1 << (width - 1)), 1 << (width - 1)) if in_signed else (0, 1 << width)

    async def bench(ctx):
        for value in range(lo, hi):
            ctx.set(x, value)
            assert (ctx.get(clamped), bool(ctx.get(overflow))) == saturate_int(value, fmt), \
                value

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()


def test_format_facts():
    fmt = Q(1, 14)
    assert (fmt.width, fmt.min, fmt.max, fmt.lsb) == (16, -2.0, 2 - 2 ** -14, 2 ** -14)
    assert UQ(4, 12).max_raw == 0xFFFF and str(UQ(4, 12)) == "UQ4.12"
    assert fmt.to_raw(1.5) == (1.5 * 2 ** 14, False)
    assert fmt.to_raw(5.0) == (fmt.max_raw, True)
    assert fmt.from_bits(0xFFFF) == -1
    assert fmt.from_raw(fmt.min_raw) == -2.0


def test_bad_values_named():
    with pytest.raises(ValueError, match=r"gain = nan must be finite|gain must be finite"):
        UQ(4, 12).quantize("gain", float("nan"))
    with pytest.raises(ValueError, match=r"does not fit Q1\.14: allowed range is \[-2\.0, "):
        Q(1, 14).to_raw(3.0, saturate=False)
    with pytest.raises(ValueError, match=r"NaN cannot be converted to Q1\.14"):
        Q(1, 14).to_raw(float("nan"))
    with pytest.raises(ValueError, match=r"raw value 40000 is outside Q1\.14"):
        Q(1, 14).from_raw(40000)
