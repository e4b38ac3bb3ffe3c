import math
import random

import pytest
from amaranth.sim import Simulator

from hdl.cordic import Cordic, CordicMode, CordicPlan, Sqrt
from hdl.models.cordic import cordic, isqrt


#: (xy_width, angle_bits, iterations_per_cycle, compensate_gain) under test.
CONFIGS = [
    (12, 16, 1, True),
    (16, 20, 3, False),
    (26, 22, 3, False),
]
#: Configurations whose y word is complemented for only part of the micro-rotations (a
#: large min_magnitude needs fewer guard bits): the switch inside a stage and between two.
SPLIT_CONFIGS = [
    (16, 20, 3, True, 1 << 12),
    (12, 16, 2, False, 1 << 8),
]


def wrap_angle(rad):
    return (rad + math.pi) % (2 * math.pi) - math.pi


def grid(width):
    """Axes, quadrant edges, the smallest and the largest magnitudes, and a polar grid."""
    hi, lo = (1 << (width - 1)) - 1, -(1 << (width - 1))
    points = set()
    for v in (1, 2, 3, hi // 3, hi, lo):
        points |= {(v, 0), (0, v), (-v, 0) if -v <= hi else (lo, 0), (v, v), (v, -v),
                   (-v, v) if -v <= hi else (lo, v)}
    for a in (lo, hi):
        for b in (lo, hi, 0, 1, -1):
            points |= {(a, b), (b, a)}
    for dx in range(-3, 4):
        for dy in range(-3, 4):
            points.add((dx, dy))
    for k in range(7):
        r = hi * 2.0 ** -(3 * k)
        for t in range(256):
            phi = 2 * math.pi * t / 256
            points.add((round(r * math.cos(phi)), round(r * math.sin(phi))))
    points.discard((0, 0))
    return sorted(points)


@pytest.mark.parametrize("xy_width,angle_bits,per_cycle,compensate", CONFIGS)
def test_vectoring_within_predicted_bound(xy_width, angle_bits, per_cycle, compensate):
    plan = CordicPlan(xy_width=xy_width, angle_bits=angle_bits,
                      iterations_per_cycle=per_cycle, compensate_gain=compensate)
    scale = 2 ** plan.out_frac_bits
    for x, y in grid(xy_width):
        r = cordic(plan, CordicMode.VECTOR, x, y)
        mag = math.hypot(x, y)
        err = abs(wrap_angle(r.z * plan.angle_lsb - math.atan2(y, x)))
        assert err <= plan.angle_error_bound(mag), (x, y, err / plan.angle_lsb)
        merr = abs(r.x / plan.out_gain - mag * scale)
        assert merr <= plan.magnitude_error_bound, (x, y, merr)


@pytest.mark.parametrize("xy_width,angle_bits,per_cycle,compensate", CONFIGS)
def test_rotation_within_predicted_bound(xy_width, angle_bits, per_cycle, compensate):
    plan = CordicPlan(xy_width=xy_width, angle_bits=angle_bits,
                      iterations_per_cycle=per_cycle, compensate_gain=compensate)
    amp = (1 << (xy_width - 1)) - 1
    scale = 2 ** plan.out_frac_bits
    turn = 1 << angle_bits
    angles = sorted({*range(-turn // 2, turn // 2, max(1, turn // 4096)),
                     *(q * turn // 8 + d for q in range(-4, 4) for d in (-1, 0, 1))})
    for z in angles:
        for x, y in ((amp, 0), (0, amp), (amp // 2, -amp // 3)):
            r = cordic(plan, CordicMode.ROTATE, x, y, z)
            phi = z * plan.angle_lsb
            ex = (x * math.cos(phi) - y * math.sin(phi)) * scale
            ey = (x * math.sin(phi) + y * math.cos(phi)) * scale
            bound = plan.rotation_error_bound(math.hypot(x, y))
            assert abs(r.x / plan.out_gain - ex) <= bound, (x, y, z)
            assert abs(r.y / plan.out_gain - ey) <= bound, (x, y, z)


def test_precision_sets_iterations_and_guards():
    coarse = CordicPlan(xy_width=16, angle_bits=16)
    fine = CordicPlan(xy_width=16, angle_bits=24)
    assert fine.iterations == coarse.iterations + 8
    assert fine.xy_guard >= coarse.xy_guard + 8        # a finer angle needs finer x, y
    for plan in (coarse, fine):
        assert plan.angle_error_bound() <= 1.25 * plan.angle_lsb
        assert 2.0 ** -(plan.iterations - 2) > plan.angle_lsb / 4   # no iteration wasted
    near = CordicPlan(xy_width=16, angle_bits=16, min_magnitude=1 << 10)
    assert near.xy_guard == coarse.xy_guard - 10


@pytest.mark.parametrize("name,kwargs,message", [
    ("xy_width", dict(xy_width=1, angle_bits=16), r"xy_width must be an integer in \[2, 64\]"),
    ("angle_bits", dict(xy_width=16, angle_bits=4), r"angle_bits must be an integer in \[8, 40\]"),
    ("per_cycle", dict(xy_width=16, angle_bits=16, iterations_per_cycle=0),
     r"iterations_per_cycle must be an integer in \[1, 8\]"),
    ("min_magnitude", dict(xy_width=8, angle_bits=16, min_magnitude=1000),
     r"min_magnitude must be an integer in \[1, 128\]"),
    ("z_in_frac_bits", dict(xy_width=16, angle_bits=16, z_in_frac_bits=9),
     r"z_in_frac_bits must be an integer in \[0, 6\]"),
    ("rotate_magnitude", dict(xy_width=8, angle_bits=16, rotate_magnitude=-1),
     r"rotate_magnitude must be an integer in \[0, 256\]"),
])
def test_bad_configuration(name, kwargs, message):
    with pytest.raises(ValueError, match=message):
        CordicPlan(**kwargs)


def run_cordic(dut, ops):
    """Issue ``ops`` back to back, one per cycle; return the results in order."""
    results = []

    # The last operation's result comes dut.latency cycles after it went in.
    bound = len(ops) + dut.latency

    async def bench(ctx):
        pending = list(ops)
        cycles = 0
        while len(results) < len(ops):
            assert cycles < bound, (f"CORDIC out_valid: {len(results)} of {len(ops)} results "
                                    f"in {bound} cycles (operations + latency)")
            if pending:
                mode, x, y, z = pending.pop(0)
                ctx.set(dut.in_valid, 1)
                ctx.set(dut.mode, mode)
                ctx.set(dut.x, x)
                ctx.set(dut.y, y)
                ctx.set(dut.z, z)
            else:
                ctx.set(dut.in_valid, 0)
            if ctx.get(dut.out_valid):
                results.append((ctx.get(dut.out_x), ctx.get(dut.out_y), ctx.get(dut.out_z)))
            await ctx.tick()
            cycles += 1

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return results


def random_ops(plan, seed, n=150):
    """Corners of the input square and random operations; rotations within
    ``plan.rotate_magnitude`` when it is set."""
    rng = random.Random(seed)
    lo, hi = -(1 << (plan.xy_width - 1)), (1 << (plan.xy_width - 1)) - 1
    zlo, zhi = -(1 << (plan.angle_bits - 1)), (1 << (plan.angle_bits - 1)) - 1
    ops = [(m, x, y, z) for m in CordicMode for x in (lo, hi, 0) for y in (lo, hi, 0)
           for z in (zlo, zhi, 0)]
    ops += [(rng.choice(list(CordicMode)), rng.randint(lo, hi), rng.randint(lo, hi),
             rng.randint(zlo, zhi)) for _ in range(n)]
    r = plan.rotate_magnitude
    if r is None:
        return ops
    ops = [op for op in ops if op[0] is CordicMode.VECTOR]
    edge = [(r, 0), (-r, 0), (0, r), (0, -r), (0, 0)]
    for _ in range(n):
        t, f = rng.uniform(-math.pi, math.pi), rng.choice([1.0, rng.random()])
        edge.append((math.trunc(r * f * math.cos(t)), math.trunc(r * f * math.sin(t))))
    return ops + [(CordicMode.ROTATE, x, y, rng.randint(zlo, zhi)) for x, y in edge]


def check_gateware_equals_model(dut, seed):
    ops = random_ops(dut.plan, seed)
    got = run_cordic(dut, ops)
    for op, g in zip(ops, got):
        r = cordic(dut.plan, *op)
        assert g == (r.x, r.y, r.z), op


@pytest.mark.parametrize("xy_width,angle_bits,per_cycle,compensate", CONFIGS)
def test_gateware_equals_model(xy_width, angle_bits, per_cycle, compensate):
    dut = Cordic(xy_width=xy_width, angle_bits=angle_bits, iterations_per_cycle=per_cycle,
                 compensate_gain=compensate)
    check_gateware_equals_model(dut, seed=xy_width * angle_bits)


@pytest.mark.parametrize("xy_width,angle_bits,per_cycle,compensate,min_magnitude",
                         SPLIT_CONFIGS)
def test_gateware_equals_model_with_both_forms_of_y(xy_width, angle_bits, per_cycle,
                                                    compensate, min_magnitude):
    dut = Cordic(xy_width=xy_width, angle_bits=angle_bits, iterations_per_cycle=per_cycle,
                 compensate_gain=compensate, min_magnitude=min_magnitude)
    assert dut.plan.complemented_iterations < dut.iterations
    check_gateware_equals_model(dut, seed=min_magnitude)


#: (xy_width, angle_bits, min_magnitude, rotate_magnitude): rotations of short vectors
#: only (the IK's tool vector), and a unit that only vectors.
ROTATE_CONFIGS = [(16, 20, 1 << 10, 3000), (12, 16, 1, 0), (26, 26, 1 << 20, 4718592)]


@pytest.mark.parametrize("xy_width,angle_bits,min_magnitude,rotate_magnitude", ROTATE_CONFIGS)
def test_y_word_holds_every_value(xy_width, angle_bits, min_magnitude, rotate_magnitude):
    """The narrowed y words hold y before every micro-rotation and at the output."""
    plan = CordicPlan(xy_width=xy_width, angle_bits=angle_bits, min_magnitude=min_magnitude,
                      compensate_gain=False, rotate_magnitude=rotate_magnitude)
    assert plan.y_widths[-1] < plan.internal_width
    for mode, x, y, z in random_ops(plan, seed=xy_width, n=400):
        trace = []
        r = cordic(plan, mode, x, y, z, trace=trace)
        ys = [yi for _, yi, _ in trace] + [r.y]
        for width, yi in zip(plan.y_widths, ys):
            assert -(1 << (width - 1)) <= yi < (1 << (width - 1)), (mode, x, y, z)


@pytest.mark.parametrize("xy_width,angle_bits,min_magnitude,rotate_magnitude",
                         ROTATE_CONFIGS[:2])
def test_gateware_equals_model_with_short_rotations(xy_width, angle_bits, min_magnitude,
                                                    rotate_magnitude):
    dut = Cordic(xy_width=xy_width, angle_bits=angle_bits, min_magnitude=min_magnitude,
                 iterations_per_cycle=3, compensate_gain=False,
                 rotate_magnitude=rotate_magnitude)
    check_gateware_equals_model(dut, seed=rotate_magnitude)


def test_latency_is_as_declared():
    dut = Cordic(xy_width=12, angle_bits=16, iterations_per_cycle=4)
    seen = []

    async def bench(ctx):
        ctx.set(dut.in_valid, 1)
        ctx.set(dut.x, 100)
        await ctx.tick()
        ctx.set(dut.in_valid, 0)
        for cycle in range(1, dut.latency + 3):
            if ctx.get(dut.out_valid):
                seen.append(cycle)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    assert seen == [dut.latency]


@pytest.mark.parametrize("width,per_cycle", [(8, 1), (13, 4), (27, 4)])
def test_sqrt_equals_isqrt(width, per_cycle):
    dut = Sqrt(width=width, steps_per_cycle=per_cycle)
    rng = random.Random(width)
    top = (1 << (2 * width)) - 1
    values = [0, 1, 2, 3, 4, top, top - 1, (1 << (2 * width - 1))]
    values += [rng.randint(0, top) for _ in range(40)]
    values += [k * k for k in (rng.randint(0, (1 << width) - 1) for _ in range(10))]
    got = []

    async def bench(ctx):
        for v in values:
            ctx.set(dut.radicand, v)
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            cycles = 1
            while not ctx.get(dut.done):
                assert cycles < dut.latency, \
                    f"Sqrt done still low {dut.latency} cycles (its latency) after start, {v}"
                await ctx.tick()
                cycles += 1
            assert cycles == dut.latency
            got.append(ctx.get(dut.root))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    for v, r in zip(values, got):
        assert r == isqrt(v), v
        assert 0 <= math.sqrt(v) - r < dut.error_bound + 1e-9


def test_fine_rotation_input():
    """A z input finer than the output LSB rotates by the fine angle (IK tool vector)."""
    coarse = CordicPlan(xy_width=16, angle_bits=16, compensate_gain=False)
    dut = Cordic(xy_width=16, angle_bits=16, compensate_gain=False,
                 z_in_frac_bits=coarse.z_guard, iterations_per_cycle=4)
    plan = dut.plan
    amp = (1 << 15) - 1
    turn = 1 << (16 + plan.z_in_frac_bits)
    rng = random.Random(5)
    ops = [(CordicMode.ROTATE, amp, 0, rng.randrange(-turn // 2, turn // 2)) for _ in range(60)]
    got = run_cordic(dut, ops)
    for op, g in zip(ops, got):
        r = cordic(plan, *op)
        assert g == (r.x, r.y, r.z), op
        phi = op[3] * 2 * math.pi / turn
        scale = 2 ** plan.out_frac_bits * plan.out_gain
        bound = plan.rotation_error_bound(amp)
        assert abs(r.x - amp * math.cos(phi) * scale) <= bound * plan.out_gain
        assert abs(r.y - amp * math.sin(phi) * scale) <= bound * plan.out_gain


@pytest.mark.parametrize("xy_width,angle_bits,per_cycle,compensate", CONFIGS)
def test_sign_taps_hold_the_sign(xy_width, angle_bits, per_cycle, compensate):
    """The gateware reads each decision from a lower bit: the word must fit below it."""
    plan = CordicPlan(xy_width=xy_width, angle_bits=angle_bits,
                      iterations_per_cycle=per_cycle, compensate_gain=compensate)
    rng = random.Random(angle_bits)
    lo, hi = -(1 << (xy_width - 1)), (1 << (xy_width - 1)) - 1
    for _ in range(500):
        mode = rng.choice(list(CordicMode))
        x = rng.choice([lo, hi, 0, rng.randint(lo, hi)])
        y = rng.choice([lo, hi, 0, rng.randint(lo, hi)])
        z = rng.randint(-(1 << (angle_bits - 1)), (1 << (angle_bits - 1)) - 1)
        trace = []
        cordic(plan, mode, x, y, z, trace=trace)
        for done, (_, yi, zi) in enumerate(trace):
            ybit, zbit = plan.sign_bits(done)
            value, bit = (yi, ybit) if mode is CordicMode.VECTOR else (zi, zbit)
            # both taps the gateware reads (bit and bit + 1) hold the sign
            assert -(1 << bit) <= value < (1 << bit), (mode, x, y, z, done)
