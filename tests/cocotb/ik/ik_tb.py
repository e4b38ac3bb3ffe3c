"""cocotb testbench of the IK unit's generated Verilog (run by test_ik_cocotb.py).

The launcher writes the requests and the bit-true model's answers to the JSON file named
by ``IK_CASES``; this bench drives each request through the start/busy/done handshake and
compares every output bit and the latency.
"""

import json
import os

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import ReadOnly, RisingEdge


def _unsigned(value, width):
    return value & ((1 << width) - 1)


def _signed(value, width):
    return value - (1 << width) if value >> (width - 1) else value


@cocotb.test()
async def ik_matches_model(dut):
    spec = json.loads(open(os.environ["IK_CASES"]).read())
    dof, counts_width, period = spec["dof"], spec["counts_width"], spec["clock_ns"]
    Clock(dut.clk, period, unit="ns", impl="gpi").start(start_high=False)
    dut.rst.value = 1
    dut.start.value = 0
    for _ in range(2):
        await RisingEdge(dut.clk)
    dut.rst.value = 0
    for case in spec["cases"]:
        for name, value in zip(spec["inputs"], case["raw"]):
            getattr(dut, name).value = _unsigned(value, 32)
        dut.elbow.value = case["elbow"]
        dut.start.value = 1
        await RisingEdge(dut.clk)
        dut.start.value = 0
        cycles = 1
        while True:
            await ReadOnly()
            if int(dut.done.value):
                break
            assert cycles < spec["latency"], \
                f"done still low {spec['latency']} cycles (the IK latency) after start, {case}"
            await RisingEdge(dut.clk)
            cycles += 1
        assert cycles == spec["latency"], (case, cycles)
        counts = dut.counts.value.to_unsigned()
        position = dut.position.value.to_unsigned()
        got_counts = [_signed((counts >> (counts_width * i)) & ((1 << counts_width) - 1),
                              counts_width) for i in range(dof)]
        got_position = [_signed((position >> (32 * i)) & ((1 << 32) - 1), 32)
                        for i in range(dof)]
        limits = dut.joint_limit.value.to_unsigned()
        expect = case["expect"]
        assert bool(int(dut.out_of_reach.value)) == expect["out_of_reach"], case
        assert [bool((limits >> i) & 1) for i in range(dof)] == expect["joint_limit"], case
        assert got_counts == expect["counts"], case
        assert got_position == expect["position"], case
        await RisingEdge(dut.clk)
