"""Speed estimate as the count difference over one speed-loop period (seed 003, M-method).

At every speed-loop strobe the estimator subtracts the position it saw at the previous
strobe from the present one. The result is in encoder counts per speed period, the unit
the PI speed loop works in, so no division is needed.

Overflow policy: the difference is formed exactly, in ``pos_width + 1`` bits, and then
saturated to ``width`` bits with an ``overflow`` pulse. It is deliberately not taken modulo
``2**pos_width``: the QEP saturates instead of wrapping, so the exact difference is the true
motion, and the only large jumps come from a position ``load`` (homing). A wrapped
difference would turn such a jump into a plausible-looking small speed; the saturated one
is flagged.
"""

from amaranth.hdl import Module, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .fixed import hdl_saturate
from .plans import SpeedPlan, Planned, plan_of


__all__ = ["SpeedEstimator"]




class SpeedEstimator(Planned, wiring.Component):
    """Count difference between consecutive speed-loop strobes.

    Parameters
    ----------
    pos_width : int
        Width of the signed position input, in [2, 64].
    width : int
        Width of the signed speed output, in [2, ``pos_width + 1``] (``pos_width + 1``
        bits hold every possible difference, so nothing saturates).
    pipelined : bool
        Register the difference before saturating it (:attr:`SpeedPlan.pipelined`).

    Attributes
    ----------
    position : In(signed(pos_width)), counts
        Position to differentiate, sampled in the cycle ``strobe`` is high.
    strobe : In(1)
        Speed-loop tick.
    speed : Out(signed(width)), counts per speed period
        ``position`` at this strobe minus ``position`` at the previous one (0 before the
        first strobe after reset, whose reference is 0 like the QEP's reset position),
        saturated to ``width``. Updated :attr:`latency` cycles after the strobe, held
        until the next update.
    valid : Out(1)
        Pulse in the cycle ``speed`` takes a new value.
    overflow : Out(1)
        Pulse with ``valid`` when the difference did not fit ``width`` and was saturated.

    Raises
    ------
    ValueError
        If ``pos_width`` or ``width`` is out of range.
    """

    def __init__(self, *, pos_width=32, width=16, pipelined=False, plan=None):
        self._plan = plan = plan_of(SpeedPlan, plan, pos_width=pos_width, width=width,
                                    pipelined=pipelined)
        super().__init__({
            "position": In(signed(plan.pos_width)),
            "strobe": In(1),
            "speed": Out(signed(plan.width)),
            "valid": Out(1),
            "overflow": Out(1),
        })


    def elaborate(self, platform):
        m = Module()
        previous = Signal(signed(self._plan.pos_width))
        # pos_width + 1 bits: the exact difference of any two positions.
        difference = Signal(signed(self._plan.pos_width + 1))
        m.d.comb += difference.eq(self.position - previous)

        m.d.sync += [self.valid.eq(0), self.overflow.eq(0)]
        taken = self.strobe
        if self._plan.pipelined:
            # The difference is registered at the strobe and saturated in the next cycle.
            held = Signal.like(difference)
            taken = Signal()
            m.d.sync += taken.eq(self.strobe)
            with m.If(self.strobe):
                m.d.sync += held.eq(difference)
            difference = held
        speed, overflow = hdl_saturate(difference, self.speed_format)
        with m.If(self.strobe):
            m.d.sync += previous.eq(self.position)
        with m.If(taken):
            m.d.sync += [
                self.speed.eq(speed),
                self.valid.eq(1),
                self.overflow.eq(overflow),
            ]
        return m
