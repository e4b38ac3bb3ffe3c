"""The IK unit of the 100 MHz build (``pipelined``, one micro-rotation and one root digit
per cycle): the same arithmetic as the 50 MHz unit, bit for bit, only later."""

import pytest

from description.plan import ICPlan
from description.robot import load_robot
from hdl.cordic import Cordic, CordicMode
from hdl.ik import IK, IKPlan
from hdl.models.cordic import cordic as cordic_model
from hdl.models.ik import solve_raw

from test_ik import mixed_requests, run_gateware


ROBOTS = ["rvm1", "scara"]


def _fast_options(name):
    return dict(ICPlan.build(robot=name, clk_freq=100e6).ik_options)


def test_100mhz_build_takes_the_pipelined_unit():
    assert ICPlan.build(robot="rvm1").ik_options == {}
    options = _fast_options("rvm1")
    assert options["pipelined"] is True
    assert options["iterations_per_cycle"] == 1 and options["sqrt_steps_per_cycle"] == 1
    slow, fast = IKPlan(load_robot("rvm1")), IKPlan(load_robot("rvm1"), **options)
    # Only the schedule differs: every constant of the arithmetic is the same.
    for name in ("c_frac_bits", "c_shift", "two_ab", "two_aa", "c_offset", "arm_shift",
                 "xy_width", "square_shift", "joints"):
        assert getattr(slow, name) == getattr(fast, name), name
    assert slow.cordic.atan_table == fast.cordic.atan_table
    assert fast.cordic.pre_register and not slow.cordic.pre_register
    assert fast.cordic.latency == 1 + fast.cordic.iterations
    assert fast.latency > slow.latency


@pytest.mark.parametrize("name", ROBOTS)
def test_pipelined_gateware_equals_bit_true_model(name):
    robot = load_robot(name)
    dut = IK(robot, **_fast_options(name))
    requests = mixed_requests(robot, dut.plan, 40, seed=5)
    got = run_gateware(dut, requests)
    for (raw, elbow), g in zip(requests, got):
        expect = solve_raw(dut.plan, *raw, elbow=elbow)
        assert g[:4] == (expect.counts, expect.position, expect.out_of_reach,
                         expect.joint_limit), raw
        # done comes exactly when the plan says (the engines and the driver read it).
        assert g[4] == dut.plan.latency


def test_pre_registered_cordic_equals_model():
    from amaranth.sim import Simulator
    import numpy as np

    dut = Cordic(xy_width=14, angle_bits=16, iterations_per_cycle=1, compensate_gain=False,
                 pre_register=True)
    p = dut.plan
    assert p.latency == p.stages + 1
    rng = np.random.default_rng(2)
    ops = [(CordicMode.VECTOR if rng.integers(2) else CordicMode.ROTATE,
            int(rng.integers(-2 ** 13, 2 ** 13)), int(rng.integers(-2 ** 13, 2 ** 13)),
            int(rng.integers(-2 ** 15, 2 ** 15))) for _ in range(60)]
    seen = []

    async def bench(ctx):
        for cycle in range(len(ops) + p.latency + 1):
            if cycle < len(ops):
                mode, x, y, z = ops[cycle]
                ctx.set(dut.in_valid, 1)
                ctx.set(dut.mode, mode)
                ctx.set(dut.x, x)
                ctx.set(dut.y, y)
                ctx.set(dut.z, z)
            else:
                ctx.set(dut.in_valid, 0)
            if ctx.get(dut.out_valid):
                seen.append((cycle, ctx.get(dut.out_x), ctx.get(dut.out_y), ctx.get(dut.out_z)))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert [c for c, *_ in seen] == [i + p.latency for i in range(len(ops))]
    for (mode, x, y, z), (_, ox, oy, oz) in zip(ops, seen):
        r = cordic_model(p, mode, x, y, z)
        assert (ox, oy, oz) == (r.x, r.y, r.z)


@pytest.mark.parametrize("width, const", [(26, 300_000), (26, 99_999), (34, 200),
                                          (27, (1 << 36) + 12345), (12, 5)])
def test_pipelined_product_is_exact_and_as_late_as_planned(width, const):
    import numpy as np
    from amaranth.hdl import Module, Signal, signed
    from amaranth.sim import Simulator
    from hdl.ik import _pipelined_product, product_stages

    m = Module()
    v = Signal(signed(width))
    out = _pipelined_product(m, v, const, "t")
    stages = product_stages(width, const)
    rng = np.random.default_rng(width)
    values = [-(1 << (width - 1)), (1 << (width - 1)) - 1, 0, -1] + \
        [int(x) for x in rng.integers(-(1 << (width - 1)), 1 << (width - 1), size=30)]
    got = []

    async def bench(ctx):
        for cycle in range(len(values) + stages):
            if cycle < len(values):
                ctx.set(v, values[cycle])
            await ctx.tick()
            if cycle + 1 >= stages:
                got.append(ctx.get(out))

    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert got[:len(values)] == [x * const for x in values]
