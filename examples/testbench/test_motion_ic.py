"""A cocotb testbench of ``motion_ic.v`` as ``motion-ic verilog`` writes it (the default
build: RV-M1, 5 axes, 50 MHz), made of the :mod:`verification` components.

It resets the IC, writes gains and commands over the bus and reads them back, spins axis
0's encoder and checks the position it reads, shows the glitch filter and the illegal
transition counter at work, then runs the axis in duty mode and checks the gates of both
legs with the GateMonitor: dead band, carrier period, on-time, no shoot-through.

The expected numbers are the documented ones (README, "For a testbench of your own"), not
read from the Verilog, so a build that differs from them fails here.

Run it with ``python examples/testbench/run.py --sim icarus`` (or ``--sim verilator``).
"""

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge

from verification import AvalonMaster, GateMonitor, QuadratureEncoder


CLOCK_NS = 20                 # 50 MHz
IC_ID = 0x4D4F4943            # global.ID, "MOIC"
DEAD_TIME = 64                # dead band, cycles
PERIOD = 2778                 # carrier period, cycles (18 kHz)
QEP_LATENCY = 7               # cycles from an encoder pin to POSITION
DUTY = 400                    # duty command, counts: a_hi on 2 * 400 - 64 cycles a period


async def reset(dut, bus, encoder):
    """Inputs idle, ``rst`` high for three cycles, released just after a falling edge."""
    Clock(dut.clk, CLOCK_NS, unit="ns", impl="gpi").start(start_high=False)
    bus.idle()
    encoder.reset()
    dut.rst.value = 1
    await ClockCycles(dut.clk, 3)
    await FallingEdge(dut.clk)
    dut.rst.value = 0


@cocotb.test()
async def bus_encoder_and_gates(dut):
    bus = AvalonMaster(dut)
    encoder = QuadratureEncoder(dut.clk, dut.enc_a, dut.enc_b, dut.enc_z, axis=0,
                                clock_hz=1e9 / CLOCK_NS)
    await reset(dut, bus, encoder)

    assert await bus.read_reg("global.ID") == IC_ID
    config = await bus.read_fields("global.CONFIG")
    assert config["n_axes"] == 5, config

    # Gains and commands: every value written reads back (all in range: no cfg fault).
    written = {"axis0.KP_POS": 0x1800, "axis0.KP_SPD": 0x0400, "axis0.KI_SPD": 0x0020,
               "axis0.POS_CMD": -1234, "axis0.SPD_CMD": 56, "axis0.DUTY_CMD": DUTY}
    for name, value in written.items():
        await bus.write_reg(name, value)
    for name, value in written.items():
        got = await bus.read_reg(name)
        assert got == value, f"{name} reads {got}, {value} written"
    assert (await bus.read_fields("axis0.FAULT"))["cfg"] == 0

    # The encoder: 150 counts up at 2 Mcount/s, 40 back down; POSITION follows.
    await encoder.step(150, rate=2e6)
    await encoder.move_to(110)
    await ClockCycles(dut.clk, QEP_LATENCY + 1)
    position = await bus.read_reg("axis0.POSITION")
    assert position == encoder.count == 110, f"POSITION {position}, encoder at {encoder.count}"
    assert (await bus.read_fields("axis0.STATUS"))["dir"] == 0, "last count was down"

    # Glitches shorter than the 4-sample filter do not count; an illegal transition
    # counts once in ILLEGAL_COUNT and raises qep_illegal, and does not move POSITION.
    for channel in ("a", "b", "a"):
        await encoder.glitch(channel, cycles=3)
    await encoder.illegal_transition()
    await encoder.step(5)
    await ClockCycles(dut.clk, QEP_LATENCY + 1)
    assert await bus.read_reg("axis0.POSITION") == encoder.count == 115
    assert await bus.read_reg("axis0.ILLEGAL_COUNT") == encoder.illegal == 1
    assert (await bus.read_fields("axis0.FAULT"))["qep_illegal"] == 1
    await bus.write_reg("axis0.FAULT", qep_illegal=1)            # W1C
    assert (await bus.read_fields("axis0.FAULT"))["qep_illegal"] == 0

    # Duty mode: leg A modulates, leg B's low side stays on. Run four carrier periods.
    monitor = GateMonitor(dut.gates, period_ns=CLOCK_NS, axis=0).start()
    others = GateMonitor(dut.gates, period_ns=CLOCK_NS, axis=1).start()
    await bus.write_reg("axis0.CTRL", enable=1, mode="duty")
    assert await bus.read_reg("axis0.DUTY") == DUTY
    await ClockCycles(dut.clk, 4 * PERIOD)
    summary = monitor.check(dead_time=DEAD_TIME, period=PERIOD, on_time=2 * DUTY - DEAD_TIME)
    dut._log.info("axis 0 gates: %s", summary)
    leg_b = monitor.legs[1]
    assert not leg_b.dead_bands and int(dut.gates.value) >> 3 & 1, "b_lo must stay on"
    # Axis 1, never enabled, keeps every gate off.
    assert int(dut.gates.value) >> 4 & 0xF == 0 and not others.legs[0].dead_bands
