"""cocotb workload for ``motion-ic bench``: the IC on Icarus (or Verilator) doing per cycle
what the compiled harness does in C++ (count every leg's switch state, step the encoders),
so that its cycles per second can be set beside the compiled model's on the same design.

Run by :func:`cosim.bench.cocotb_rate` through ``cocotb_tools.runner``; the environment gives
``BENCH_CYCLES``, ``BENCH_CLOCK_PS`` (the IC's clock period), ``BENCH_EDGE_INTERVAL`` and
``BENCH_RESULT`` (a JSON file to write).
"""

import json
import os
import time

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, RisingEdge

from hdl.models.qep import GRAY_UP


@cocotb.test()
async def free_run_with_harness_work(dut):
    cycles = int(os.environ["BENCH_CYCLES"])
    interval = int(os.environ["BENCH_EDGE_INTERVAL"])
    period_ps = int(os.environ["BENCH_CLOCK_PS"])
    n_axes = len(dut.enc_a)
    Clock(dut.clk, period_ps, unit="ps").start(start_high=False)
    dut.rst.value = 1
    for name in ("bus__read", "bus__write", "bus__address", "bus__writedata",
                 "enc_a", "enc_b", "enc_z"):
        getattr(dut, name).value = 0
    for _ in range(4):
        await RisingEdge(dut.clk)
    await FallingEdge(dut.clk)
    dut.rst.value = 0
    counts = [[0] * 4 for _ in range(2 * n_axes)]
    phase = 0
    start = time.perf_counter()
    for cycle in range(cycles):
        if cycle % interval == 0:
            phase = (phase + 1) % len(GRAY_UP)
            a, b = GRAY_UP[phase]
            dut.enc_a.value = (1 << n_axes) - 1 if a else 0
            dut.enc_b.value = (1 << n_axes) - 1 if b else 0
        await RisingEdge(dut.clk)
        gates = int(dut.gates.value)
        for leg in range(2 * n_axes):
            counts[leg][gates >> (2 * leg) & 3] += 1
    elapsed = time.perf_counter() - start
    with open(os.environ["BENCH_RESULT"], "w") as f:
        json.dump({"cycles": cycles, "seconds": elapsed}, f)
