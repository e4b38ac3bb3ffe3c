"""Loop timing of the IC: one free-running counter strobes the speed and position loops.

Seed 003 samples the speed loop at 1525 Hz and the position loop at 762 Hz; at the 50 MHz
system clock those are ``50e6 / 2**15`` and ``50e6 / 2**16`` (1525.88 Hz and 762.94 Hz,
quoted rounded down in the seed).

Phase: every ``pos_ratio``-th speed tick is fed by a position tick that fires ``pos_lead``
cycles before it, so the position loop's new speed command is out before the speed loop
samples it. With a pipelined position loop of latency ``L`` strobing a speed loop that is
itself strobed ``D`` cycles after the speed tick (the speed estimator's latency), the
command is ready in time when ``pos_lead >= L - D``.

Counting cycles from reset as cycle 0 (the cycle before the first clock edge),
``speed_tick`` is high in the cycles ``k`` with ``k % speed_period == speed_period - 1``
and ``pos_tick`` in those with ``k % pos_period == pos_period - 1 - pos_lead``.
"""

from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import Out

from description.plan import DEFAULT_CLOCK_HZ

from .plans import TimerPlan, Planned, plan_of


__all__ = ["LoopTimer"]





class LoopTimer(Planned, wiring.Component):
    """Speed- and position-loop strobes from one free-running counter.

    Parameters
    ----------
    clk_freq : float
        System clock frequency in Hz, > 0. Only used for the frequency properties.
    speed_log2 : int
        The speed loop runs every ``2**speed_log2`` cycles; ``speed_log2`` in [4, 32].
    pos_ratio : int
        The position loop runs once every ``pos_ratio`` speed ticks, in [1, 1024].
    pos_lead : int
        Cycles by which ``pos_tick`` precedes the speed tick it feeds, in
        [0, ``2**speed_log2 - 1``]. The default of 8 covers the pipelined loops of
        :mod:`hdl.loops` while keeping the position sample only 160 ns older at 50 MHz.

    Attributes
    ----------
    speed_tick : Out(1)
        One-cycle strobe every :attr:`speed_period` cycles.
    pos_tick : Out(1)
        One-cycle strobe every :attr:`pos_period` cycles, :attr:`pos_lead` cycles before a
        speed tick.

    Raises
    ------
    ValueError
        If a parameter is out of range.
    """

    speed_tick: Out(1)
    pos_tick: Out(1)

    def __init__(self, clk_freq=DEFAULT_CLOCK_HZ, *, speed_log2=15, pos_ratio=2, pos_lead=8,
                 plan=None):
        self._plan = plan_of(TimerPlan, plan, clk_freq, speed_log2=speed_log2,
                             pos_ratio=pos_ratio, pos_lead=pos_lead)
        super().__init__()


    def elaborate(self, platform):
        m = Module()
        # One counter over a whole position period keeps the two strobes locked together.
        phase = Signal(range(self.pos_period))
        with m.If(phase == self.pos_period - 1):
            m.d.sync += phase.eq(0)
        with m.Else():
            m.d.sync += phase.eq(phase + 1)
        log2, lead = self._plan.speed_log2, self._plan.pos_lead
        pos_at = self.pos_period - 1 - lead
        if self._plan.clk_freq > DEFAULT_CLOCK_HZ:
            # Above seed 003's clock the strobes come from registers, decoded from the phase
            # a cycle ahead: they fan out to every axis and into the shared loops' selection,
            # which a counter's comparison in front of them kept from 100 MHz. The same
            # cycles as the comparisons below (a strobe due in the reset cycle starts high).
            speed = Signal(name="speed_strobe")
            pos = Signal(name="pos_strobe", init=int(pos_at == 0))
            m.d.sync += [
                speed.eq(phase[:log2] == (self.speed_period - 2) % self.speed_period),
                pos.eq(phase == (pos_at - 1) % self.pos_period),
            ]
            m.d.comb += [self.speed_tick.eq(speed), self.pos_tick.eq(pos)]
        else:
            m.d.comb += [
                self.speed_tick.eq(phase[:log2] == self.speed_period - 1),
                self.pos_tick.eq(phase == pos_at),
            ]
        return m
