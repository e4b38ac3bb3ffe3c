"""The folded IK unit: bit for bit the pipelined unit's model, with the same handshake."""

import gc
import warnings

import numpy as np
import pytest
from amaranth.hdl import UnusedElaboratable
from amaranth.sim import Simulator

from cosim.ik_run import CLOCK_HZ, random_poses
from description.robot import load_robot
from hdl.cordic import CordicMode
from hdl.ik import IK, IKPlan, LENGTH_FORMAT, ik_signature
from hdl.ik_folded import FoldedCordic, FoldedIK, ik_unit
from hdl.models.cordic import cordic
from hdl.models.ik import encode_pose, solve_raw
from reference import kinematics as kin


ROBOTS = ["rvm1", "scara"]


def test_folded_cordic_equals_its_model():
    plan = IKPlan(load_robot("rvm1")).cordic
    dut = FoldedCordic(plan)
    rng = np.random.default_rng(5)
    lim = 1 << (plan.xy_width - 1)
    zlim = 1 << (plan.angle_bits + plan.z_in_frac_bits - 1)
    cases = [(CordicMode.VECTOR, int(rng.integers(-lim, lim)), int(rng.integers(-lim, lim)),
              int(rng.integers(-zlim, zlim))) for _ in range(60)]
    cases += [(CordicMode.ROTATE, plan.rotate_magnitude, 0, int(rng.integers(-zlim, zlim)))
              for _ in range(40)]
    # The edges: each quadrant's axes, the extreme words.
    cases += [(CordicMode.VECTOR, a, b, 0) for a in (-lim, 0, lim - 1) for b in (-lim, 0, lim - 1)]
    cases += [(CordicMode.ROTATE, plan.rotate_magnitude, 0, zz)
              for zz in (-zlim, -zlim // 2, -zlim // 2 - 1, zlim // 2, zlim // 2 - 1, zlim - 1)]
    got = []

    async def bench(ctx):
        for mode, x, y, z in cases:
            ctx.set(dut.mode, mode)
            ctx.set(dut.x, x)
            ctx.set(dut.y, y)
            ctx.set(dut.z, z)
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            await ctx.tick().repeat(dut.latency - 1)
            got.append((ctx.get(dut.out_x), ctx.get(dut.out_y), ctx.get(dut.out_z)))

    sim = Simulator(dut)
    sim.add_clock(1 / CLOCK_HZ)
    sim.add_testbench(bench)
    sim.run()
    for (mode, x, y, z), g in zip(cases, got):
        e = cordic(plan, mode, x, y, z)
        assert g == (e.x, e.y, e.z), (mode, x, y, z)


def _requests(robot, plan, n, seed):
    """Random reachable poses with both elbows, random targets anywhere in the input
    format, and the edge cases of the pipelined unit's tests."""
    rng = np.random.default_rng(seed)
    requests = [(encode_pose(plan, pose), int(rng.integers(0, 2)))
                for pose in random_poses(robot, n, seed)]
    names = kin.POSE_NAMES[robot.kinematics]
    for _ in range(n // 4):
        raw = [int(rng.integers(-plan.coarse_raw * 2, plan.coarse_raw * 2)) for _ in range(3)]
        raw += [int(rng.integers(-2 ** 31, 2 ** 31)) for _ in names[3:]]
        requests.append((tuple(raw), int(rng.integers(0, 2))))
    reach = sum(plan.links) + (plan.tool_mm if robot.kinematics == "rvm1" else 0)
    for xyz in ([reach * 2, 0, 300], [0, 0, 300], [-reach * 0.5, 1.0, 300], [10, 10, 300],
                [LENGTH_FORMAT.max, LENGTH_FORMAT.min, LENGTH_FORMAT.max], [0.0005, 0, 400]):
        requests.append((encode_pose(plan, xyz + [0.0] * (len(names) - 3)), 0))
    return requests


def _run(dut, requests, gap=0):
    """Run requests back to back (the next ``start`` in the ``done`` cycle, or ``gap``
    idle cycles later); check the handshake on every cycle."""
    names = ["x", "y", "z"] + (["pitch", "roll"] if dut.plan.kinematics == "rvm1" else ["yaw"])
    results = []

    async def bench(ctx):
        held = None
        for raw, elbow in requests:
            for name, value in zip(names, raw):
                ctx.set(getattr(dut, name), value)
            ctx.set(dut.elbow, elbow)
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            for name in names:
                ctx.set(getattr(dut, name), 0)
            cycles = 1
            while not ctx.get(dut.done):
                assert ctx.get(dut.busy)
                # A start while busy is ignored; the outputs hold until done.
                ctx.set(dut.start, cycles % 7 == 3)
                if held is not None:
                    assert _outputs(ctx, dut) == held
                assert cycles < dut.latency
                await ctx.tick()
                cycles += 1
            ctx.set(dut.start, 0)
            assert not ctx.get(dut.busy)
            held = _outputs(ctx, dut)
            results.append((held, cycles))
            await ctx.tick().repeat(gap) if gap else None

    sim = Simulator(dut)
    sim.add_clock(1 / CLOCK_HZ)
    sim.add_testbench(bench)
    sim.run()
    return results


def _outputs(ctx, dut):
    dof = dut.plan.dof
    return (tuple(ctx.get(dut.counts[i]) for i in range(dof)),
            tuple(ctx.get(dut.position[i]) for i in range(dof)),
            bool(ctx.get(dut.out_of_reach)),
            tuple(bool((ctx.get(dut.joint_limit) >> i) & 1) for i in range(dof)))


@pytest.mark.parametrize("name", ROBOTS)
def test_folded_ik_equals_the_bit_true_model(name):
    robot = load_robot(name)
    dut = FoldedIK(robot)
    requests = _requests(robot, dut.plan, 120, seed=7)
    got = _run(dut, requests)
    flags = {"reachable": 0, "out_of_reach": 0, "joint_limit": 0}
    for (raw, elbow), (out, cycles) in zip(requests, got):
        expect = solve_raw(dut.plan, *raw, elbow=elbow)
        assert out == (expect.counts, expect.position, expect.out_of_reach,
                       expect.joint_limit), raw
        assert cycles == dut.latency
        flags["out_of_reach" if expect.out_of_reach else "reachable"] += 1
        flags["joint_limit"] += any(expect.joint_limit)
    # The requests exercised both outcomes and the limit flags.
    assert all(flags.values()), flags


@pytest.mark.slow
@pytest.mark.parametrize("name", ROBOTS)
def test_folded_ik_equals_the_bit_true_model_long(name, slow_level):
    robot = load_robot(name)
    dut = FoldedIK(robot)
    n = 200 if slow_level == "reduced" else 2000
    requests = _requests(robot, dut.plan, n, seed=13)
    for (raw, elbow), (out, _) in zip(requests, _run(dut, requests, gap=1)):
        expect = solve_raw(dut.plan, *raw, elbow=elbow)
        assert out == (expect.counts, expect.position, expect.out_of_reach,
                       expect.joint_limit), raw


@pytest.mark.parametrize("name", ROBOTS)
def test_folded_ik_has_the_pipelined_units_ports(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        folded, pipelined = FoldedIK(name), IK(name)
        assert folded.signature == pipelined.signature == ik_signature(pipelined.plan)
        assert folded.plan.__dict__.keys() == pipelined.plan.__dict__.keys()
        assert folded.latency > pipelined.latency
        del folded, pipelined
        gc.collect()


def test_variant_selection(rejects):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        folded = ik_unit("scara", "folded", angle_bits=24)
        assert isinstance(folded, FoldedIK) and folded.plan.angle_bits == 24
        assert type(ik_unit("scara")) is IK
        del folded
        gc.collect()
    rejects(lambda: ik_unit("scara", "unrolled"), "variant must be one of pipelined, folded")


def test_the_ic_carries_the_variant_its_plan_names(rejects):
    from description.plan import ICPlan
    from hdl.catalogue import block_names, factories
    from hdl.top import MotionIC

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnusedElaboratable)
        plan = ICPlan.build(robot="scara", ik_variant="folded")
        assert plan.parameters["ik_variant"] == "folded"
        assert isinstance(MotionIC(plan=plan).ik, FoldedIK)
        assert type(MotionIC(robot="scara").ik) is IK
        assert "ik_variant" not in ICPlan.build(robot="scara").parameters
        # The folded blocks are sized when named, not by default.
        assert "ik_rvm1_folded" not in block_names("synth")
        named = dict(factories(block_names("synth", on_request=True)))
        assert isinstance(named["ik_scara_folded"](), FoldedIK)
        assert isinstance(named["motion_ic_folded"]().ik, FoldedIK)
        assert type(named["motion_ic"]().ik) is IK
        gc.collect()
    rejects(lambda: ICPlan.build(robot="scara", ik_variant="serial"),
            "ik_variant must be one of pipelined, folded, not 'serial'")
