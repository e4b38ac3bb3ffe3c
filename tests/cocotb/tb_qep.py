"""cocotb testbench of the QEP decoder, checked cycle by cycle against the Python model."""

import os

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge

from hdl.models.qep import simulate
from verification import encoder_walk


CLOCK_NS = 20


async def reset(dut):
    dut.rst.value = 1
    for pin in (dut.a, dut.b, dut.z, dut.load, dut.index_clear):
        pin.value = 0
    dut.load_value.value = 0
    await RisingEdge(dut.clk)
    await RisingEdge(dut.clk)
    await FallingEdge(dut.clk)
    dut.rst.value = 0


@cocotb.test()
async def walk_with_glitches_matches_model(dut):
    filter_len = int(os.environ["QEP_FILTER_LEN"])
    width = int(os.environ["QEP_WIDTH"])
    n = int(os.environ.get("QEP_SAMPLES", "4000"))
    Clock(dut.clk, CLOCK_NS, unit="ns").start(start_high=False)
    await reset(dut)
    a, b, z = encoder_walk(n, seed=filter_len, filter_len=filter_len)
    ref = simulate(a, b, z, filter_len=filter_len, width=width)
    mismatches = []
    for k in range(n):
        dut.a.value, dut.b.value, dut.z.value = a[k], b[k], z[k]
        await RisingEdge(dut.clk)
        await ReadOnly()
        got = (dut.position.value.to_signed(), int(dut.illegal_count.value),
               dut.index_pos.value.to_signed(), int(dut.index_seen.value))
        want = (int(ref.position[k]), int(ref.illegal_count[k]), int(ref.index_pos[k]),
                int(ref.index_seen[k]))
        if got != want:
            mismatches.append((k, got, want))
        await FallingEdge(dut.clk)
    assert not mismatches, f"{len(mismatches)} mismatching cycles, first: {mismatches[:3]}"
    # The walk must have moved and latched an index, or the comparison proved little.
    assert len(set(ref.position.tolist())) > 20
    assert ref.index_seen.any()
