"""Running a testbench against the IC's register bus, shared by the bus tests."""

from amaranth.sim import Simulator

from hdl.avalon import AvalonMaster


def run(ic, bench):
    """Simulate ``ic`` with ``bench(ctx, bus, address)``: ``bus`` an Avalon-MM master on the
    IC's bus, ``address`` the register map's name-to-byte-address function."""
    sim = Simulator(ic)
    sim.add_clock(1 / ic.clk_freq)

    async def testbench(ctx):
        await bench(ctx, AvalonMaster(ic.bus), ic.regmap.address)
    sim.add_testbench(testbench)
    sim.run()
