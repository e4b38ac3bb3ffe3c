"""The IK unit reached through the register bus: request, latency, results, flags, apply."""

import numpy as np
import pytest

from reference.kinematics import forward
from hdl.models.ik import encode_pose, solve_raw
from hdl.top import MotionIC

from bus_bench import run


@pytest.fixture(scope="module")
def rvm1_ic():
    return MotionIC(robot="rvm1", speed_log2=8)


def status_fields(status, dof):
    return dict(busy=status & 1, valid=status >> 1 & 1, out_of_reach=status >> 2 & 1,
                joint_limit=status >> 3 & ((1 << dof) - 1))


async def request(ctx, bus, addr, raw, *, latency, elbow=0, apply=False):
    for name, value in zip(("X", "Y", "Z", "PITCH", "ROLL"), raw):
        await bus.write(ctx, addr(f"ik.{name}"), value)
    await bus.write(ctx, addr("ik.CTRL"), 1 | elbow << 1 | int(apply) << 2)
    # A read takes two cycles, so ``latency`` reads outlast the unit and the bus's delays.
    for _ in range(latency):
        status = await bus.read(ctx, addr("ik.STATUS"))
        if status & 2:
            return status
    raise AssertionError(f"ik.STATUS valid still low after {latency} reads, one per cycle "
                         f"of the IK latency")


def step_start_request(ic):
    """The pose of seed 003's step-test start [9, 40, 60, 45, 10] deg through the float FK,
    as raw IK inputs, and the bit-true model's solution (elbow 0, reachable, in limits)."""
    plan = ic.ik.plan
    pose = forward(ic.robot, np.radians([9.0, 40.0, 60.0, 45.0, 10.0]))
    raw = encode_pose(plan, (*(pose[:3] * 1e3), *np.degrees(pose[3:])))
    want = solve_raw(plan, *raw, elbow=0)
    assert not want.out_of_reach and not any(want.joint_limit)
    return raw, want


def test_ik_request_through_bus(rvm1_ic):
    ic = rvm1_ic
    plan = ic.ik.plan
    dof = ic.robot.dof
    raw, want = step_start_request(ic)

    async def bench(ctx, bus, addr):
        for n in range(dof):
            await bus.write(ctx, addr(f"axis{n}.POS_CMD"), 0)
        # The elbow bit of the starting write is the one used, whatever CTRL held before.
        await bus.write(ctx, addr("ik.CTRL"), 1 << 1)
        status = status_fields(await request(ctx, bus, addr, raw, latency=plan.latency, elbow=0,
                                             apply=True), dof)
        assert status == dict(busy=0, valid=1, out_of_reach=0, joint_limit=0)
        assert await bus.read(ctx, addr("ik.CYCLES")) == ic.ik.latency
        counts = [await bus.read(ctx, addr(f"ik.COUNTS{i}"), signed=True) for i in range(dof)]
        assert tuple(counts) == tuple(want.counts)
        # "apply" loaded every axis's position command with the solution.
        assert [await bus.read(ctx, addr(f"axis{i}.POS_CMD"), signed=True)
                for i in range(dof)] == counts

        # Out of reach: the flag is raised and the position commands are left alone.
        far = encode_pose(plan, (2000.0, 0.0, 200.0, 0.0, 0.0))
        status = status_fields(await request(ctx, bus, addr, far, latency=plan.latency,
                                             apply=True), dof)
        assert status["out_of_reach"] and status["valid"]
        assert [await bus.read(ctx, addr(f"axis{i}.POS_CMD"), signed=True)
                for i in range(dof)] == counts
    run(ic, bench)


def test_ik_start_while_busy_is_flagged(rvm1_ic):
    ic = rvm1_ic

    async def bench(ctx, bus, addr):
        await bus.write(ctx, addr("ik.CTRL"), 1)
        await bus.write(ctx, addr("ik.CTRL"), 1)      # the unit is still busy
        assert await bus.read(ctx, addr("global.FAULT")) & 0b100
    run(ic, bench)


def test_robot_and_axis_count_must_agree(rejects):
    rejects(lambda: MotionIC(4, robot="rvm1"),
            r"n_axes must be the robot's 5 joints or None, not 4")


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_ik_latency_through_the_bus_at_each_clock(clk_freq):
    # Above 50 MHz the IC registers the unit's start once after the bus write: busy shows
    # from the read right after the write, and CYCLES counts the added cycle.
    ic = MotionIC(robot="rvm1", clk_freq=clk_freq)
    assert ic.plan.ik_launch_cycles == (1 if clk_freq > 50e6 else 0)
    plan, dof = ic.ik.plan, ic.robot.dof
    raw, want = step_start_request(ic)

    async def bench(ctx, bus, addr):
        for name, value in zip(("X", "Y", "Z", "PITCH", "ROLL"), raw):
            await bus.write(ctx, addr(f"ik.{name}"), value)
        await bus.write(ctx, addr("ik.CTRL"), 1)
        assert status_fields(await bus.read(ctx, addr("ik.STATUS")), dof)["busy"] == 1
        # A second start before the unit took the first is flagged, not lost or taken.
        await bus.write(ctx, addr("ik.CTRL"), 1)
        assert await bus.read(ctx, addr("global.FAULT")) & 0b100
        for _ in range(plan.latency):
            status = status_fields(await bus.read(ctx, addr("ik.STATUS")), dof)
            if status["valid"]:
                break
        assert status == dict(busy=0, valid=1, out_of_reach=0, joint_limit=0)
        assert await bus.read(ctx, addr("ik.CYCLES")) == plan.latency + ic.plan.ik_launch_cycles
        counts = [await bus.read(ctx, addr(f"ik.COUNTS{i}"), signed=True) for i in range(dof)]
        assert tuple(counts) == tuple(want.counts)
    run(ic, bench)
