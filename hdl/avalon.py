"""Avalon-MM master for Amaranth testbenches: the Nios II side of :mod:`hdl.bus`, cycle by cycle.

It is the one master that drives the bus in every Python simulation of the IC: the gateware
tests and the Amaranth engine of the co-simulation (:mod:`cosim.engines.amaranth`). The
Verilator engine's C++ harness is the only other master, with the same timing.

Timing, for a testbench that calls in between two clock edges (as ``sim.add_testbench`` does):

* :meth:`AvalonMaster.write`: ``address``, ``writedata`` and ``write`` are driven, one edge
  closes the cycle, ``write`` falls. One cycle (the slave's writes have no wait state).
* :meth:`AvalonMaster.read`: ``address`` and ``read`` are driven and held while
  ``waitrequest`` is high; in the first cycle with ``waitrequest`` low ``readdata`` is
  taken, and the edge that closes that cycle completes the transfer; ``read`` falls. Two
  cycles against :mod:`hdl.bus`, whose reads have one wait state.
"""

from .bus import DATA_WIDTH


__all__ = ["AvalonMaster", "BusTimeout", "WORD_BYTES"]


#: Bytes per bus word: the master takes byte addresses, the slave's ``address`` is a word's.
WORD_BYTES = DATA_WIDTH // 8
_DATA_MASK = (1 << DATA_WIDTH) - 1


class BusTimeout(TimeoutError):
    """A read saw ``waitrequest`` high for more cycles than the master's bound.

    The slave in :mod:`hdl.bus` never does that: the gateware is broken, so this is not one
    of the project's user errors.
    """


def _tick(ctx):
    return ctx.tick()


class AvalonMaster:
    """Byte-addressed register access over a :func:`hdl.bus.avalon_signature` port.

    Parameters
    ----------
    bus : wiring.PureInterface
        The slave's ``bus`` port (``MotionIC.bus``).
    max_wait : int
        Wait states (cycles with ``waitrequest`` high) a read accepts before it reports a
        hung bus with :exc:`BusTimeout`. :mod:`hdl.bus` inserts one.
    tick : async callable, optional
        ``await tick(ctx)`` closes one cycle of the transfer; ``ctx.tick()`` when not given.
        A testbench that accounts for every cycle (the Amaranth engine counts the gate
        states) passes its own.

    Raises
    ------
    TypeError
        If ``max_wait`` is not an int.
    ValueError
        If ``max_wait`` is below 1.
    """

    def __init__(self, bus, *, max_wait=16, tick=None):
        if isinstance(max_wait, bool) or not isinstance(max_wait, int):
            raise TypeError(f"max_wait must be an integer number of cycles, not {max_wait!r}")
        if max_wait < 1:
            raise ValueError(f"max_wait must be at least 1 cycle, not {max_wait!r}")
        self.bus = bus
        self.max_wait = max_wait
        self._tick = _tick if tick is None else tick

    @staticmethod
    def _word(address):
        if address % WORD_BYTES:
            raise ValueError(f"address must be word aligned, not {address:#x}")
        return address // WORD_BYTES

    def idle(self, ctx):
        """Drive every master output low (no transfer), at once."""
        bus = self.bus
        for port in (bus.read, bus.write, bus.address, bus.writedata):
            ctx.set(port, 0)

    async def write(self, ctx, address, value):
        """One write cycle.

        Parameters
        ----------
        ctx : amaranth.sim testbench context
        address : int
            Byte address, word aligned (``regmap.address(name)``).
        value : int
            Data; its low 32 bits are written (a negative value as two's complement).
        """
        bus = self.bus
        ctx.set(bus.address, self._word(address))
        ctx.set(bus.writedata, value & _DATA_MASK)
        ctx.set(bus.write, 1)
        await self._tick(ctx)
        ctx.set(bus.write, 0)

    async def read(self, ctx, address, *, signed=False):
        """One read transfer, held until ``waitrequest`` falls.

        Parameters
        ----------
        ctx : amaranth.sim testbench context
        address : int
            Byte address, word aligned.
        signed : bool
            Return the data as a signed 32-bit value instead of unsigned.

        Returns
        -------
        int

        Raises
        ------
        BusTimeout
            If ``waitrequest`` is still high after :attr:`max_wait` wait states. The cycle
            that saw it is closed and ``read`` dropped first, so the bus is idle.
        """
        bus = self.bus
        ctx.set(bus.address, self._word(address))
        ctx.set(bus.read, 1)
        for _ in range(self.max_wait):
            await self._tick(ctx)
            if not ctx.get(bus.waitrequest):
                break
        else:
            await self._tick(ctx)
            ctx.set(bus.read, 0)
            raise BusTimeout(f"read of {address:#x}: waitrequest still high after "
                             f"{self.max_wait} wait states")
        value = ctx.get(bus.readdata)
        # The transfer completes on the edge where read is high and waitrequest low.
        await self._tick(ctx)
        ctx.set(bus.read, 0)
        if signed and value >> (DATA_WIDTH - 1):
            value -= 1 << DATA_WIDTH
        return value
