"""The IC's watchdog: every axis off when the firmware stops writing commands.

LinuxCNC's hostmot2 turns its outputs off when the host stops talking within a programmed
time; so does this IC. The time ``T`` is the global ``WDOG_TIME`` register, in clock cycles
(0 turns the watchdog off, its reset value). A write to ``WDOG_TIME`` or to any axis
``CTRL``, ``POS_CMD``, ``SPD_CMD`` or ``DUTY_CMD`` restarts it (``restart``, in the cycle
of the write's strobe), and so does clearing the ``watchdog`` fault.

Timing: after a restart in cycle ``c`` with no other, ``expired`` rises in cycle
``c + T``; the IC's sticky ``watchdog`` fault is set in ``c + T + 1`` and disables every
axis from then on (the gates are off in ``c + T + 2``: the safe state, all switches off,
the motors coast), until the fault is cleared and the count starts again.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.formats import WATCHDOG_FORMAT


__all__ = ["Watchdog"]


class Watchdog(wiring.Component):
    """Counts the cycles since the last restart and expires after ``time`` of them.

    Members
    -------
    time : In(WATCHDOG_FORMAT.shape), cycles
        ``T``; 0 turns the watchdog off.
    restart : In(1)
        Start the count again (a command write, a write of ``time``, a clear of the fault).
    expired : Out(1)
        High from ``T`` cycles after the last restart until the next one.
    """

    time: In(WATCHDOG_FORMAT.shape)
    restart: In(1)
    expired: Out(1)

    def __init__(self):
        super().__init__()
        # Cycles since the restart, counted from 1 in the cycle after it; it stops at
        # `time` (never wraps). 0: not started since reset. Made here so that a property
        # wrapper (:mod:`formal.properties`) can state its invariant.
        self._elapsed = Signal(WATCHDOG_FORMAT.shape, name="elapsed")

    def elaborate(self, platform):
        m = Module()
        elapsed = self._elapsed
        on = self.time != 0
        done = elapsed == self.time
        m.d.comb += self.expired.eq(on & done)
        with m.If(self.restart):
            m.d.sync += elapsed.eq(1)
        with m.Elif(on & ~done & (elapsed != 0)):
            m.d.sync += elapsed.eq(elapsed + 1)
        return m
