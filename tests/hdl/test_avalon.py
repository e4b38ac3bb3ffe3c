"""The testbench bus master: its bound on waitrequest and its checks."""

import pytest
from amaranth.hdl import Module
from amaranth.sim import Simulator

from hdl.avalon import AvalonMaster, BusTimeout
from hdl.bus import avalon_signature


def stuck_slave():
    """A slave port that holds waitrequest high for ever."""
    bus = avalon_signature(4).flip().create()
    m = Module()
    m.d.comb += bus.waitrequest.eq(1)
    # A flop, so that the module has the sync domain the clock drives.
    m.d.sync += bus.readdata.eq(bus.readdata + 1)
    return m, bus


@pytest.mark.parametrize("max_wait", [1, 5])
def test_read_of_a_hung_bus_stops_at_the_bound(max_wait):
    m, bus = stuck_slave()
    master = AvalonMaster(bus, max_wait=max_wait)
    sim = Simulator(m)
    sim.add_clock(1e-6)
    seen = {}

    async def testbench(ctx):
        start = ctx.get(bus.readdata)
        with pytest.raises(BusTimeout, match=rf"^read of 0x8: waitrequest still high after "
                                             rf"{max_wait} wait states$"):
            await master.read(ctx, 8)
        # The cycles with read high: the bound's wait states and the one that exceeded it.
        seen["cycles"] = ctx.get(bus.readdata) - start
        seen["read"] = ctx.get(bus.read)
    sim.add_testbench(testbench)
    sim.run()
    assert seen == {"cycles": max_wait + 1, "read": 0}


def test_unaligned_address_is_refused():
    m, bus = stuck_slave()
    master = AvalonMaster(bus)
    sim = Simulator(m)
    sim.add_clock(1e-6)

    async def testbench(ctx):
        with pytest.raises(ValueError, match=r"^address must be word aligned, not 0x6$"):
            await master.write(ctx, 6, 0)
        with pytest.raises(ValueError, match=r"^address must be word aligned, not 0x2$"):
            await master.read(ctx, 2)
    sim.add_testbench(testbench)
    sim.run()


@pytest.mark.parametrize("max_wait, error, match", [
    (0, ValueError, r"^max_wait must be at least 1 cycle, not 0$"),
    (2.0, TypeError, r"^max_wait must be an integer number of cycles, not 2.0$"),
    (True, TypeError, r"^max_wait must be an integer number of cycles, not True$"),
])
def test_max_wait_is_checked(max_wait, error, match):
    with pytest.raises(error, match=match):
        AvalonMaster(avalon_signature(4).flip().create(), max_wait=max_wait)
