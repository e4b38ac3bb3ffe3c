"""Avalon-MM master for Amaranth testbenches: the Nios II side of the bus, cycle by cycle.

Used by the gateware tests and by the Amaranth engine of the co-simulation; it follows the
slave's timing in :mod:`hdl.bus` (posted writes without wait states, reads with one).
"""

__all__ = ["AvalonMaster"]


class AvalonMaster:
    """Byte-addressed register access over a :func:`hdl.bus.avalon_signature` port.

    Parameters
    ----------
    ctx : amaranth.sim testbench context
    bus : the slave's ``bus`` port
    timeout : int
        Cycles a read may wait before it is reported as a hung bus.
    """

    def __init__(self, ctx, bus, *, timeout=16):
        self.ctx = ctx
        self.bus = bus
        self.timeout = timeout

    async def write(self, address, value):
        ctx, bus = self.ctx, self.bus
        if address % 4:
            raise ValueError(f"address must be word aligned, not {address:#x}")
        ctx.set(bus.address, address >> 2)
        ctx.set(bus.writedata, value & 0xFFFF_FFFF)
        ctx.set(bus.write, 1)
        await ctx.tick()
        ctx.set(bus.write, 0)

    async def read(self, address, *, signed=False):
        ctx, bus = self.ctx, self.bus
        if address % 4:
            raise ValueError(f"address must be word aligned, not {address:#x}")
        ctx.set(bus.address, address >> 2)
        ctx.set(bus.read, 1)
        for _ in range(self.timeout):
            await ctx.tick()
            if not ctx.get(bus.waitrequest):
                break
        else:
            raise TimeoutError(f"read of {address:#x}: waitrequest held for {self.timeout} cycles")
        value = ctx.get(bus.readdata)
        # The transfer completes on the edge where read is high and waitrequest low.
        await ctx.tick()
        ctx.set(bus.read, 0)
        if signed and value >> 31:
            value -= 1 << 32
        return value
