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

from amaranth.hdl import Array, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .fixed import hdl_saturate
from .plans import SpeedPlan, Planned, plan_of


__all__ = ["SpeedEstimator", "SpeedEstimates", "speed_signature"]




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
        if plan.shared:
            raise ValueError("a shared SpeedPlan is SpeedEstimates' (every axis's speed on "
                             "one subtractor), not SpeedEstimator's: its latency is the "
                             "shared one")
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


def speed_signature(plan):
    """The ports of one axis's speed estimate, as :class:`SpeedEstimates` offers them (the
    axis of the shared servo's serial build drives it flipped): the axis's ``position`` in;
    ``speed``, ``valid`` and ``overflow`` out, as a :class:`SpeedEstimator`'s."""
    return wiring.Signature({
        "position": In(signed(plan.pos_width)),
        "speed": Out(signed(plan.width)),
        "valid": Out(1),
        "overflow": Out(1),
    })


class SpeedEstimates(Planned, wiring.Component):
    """The speed estimates of ``n`` axes on one subtractor: at a ``strobe`` common to all,
    axis ``k``'s position is sampled ``k`` cycles later, the position it had at the sample
    of the strobe before (kept in a memory, 0 after reset) is subtracted from it and the
    difference saturated as a :class:`SpeedEstimator` does; ``speed`` takes it, with a
    ``valid`` pulse (and ``overflow`` if saturated), :attr:`~description.plan.SpeedPlan.latency`
    (2) cycles after that sample. Each axis's samples are one strobe period apart, as a
    lone estimator's are, so the estimate is the same count difference, taken ``k``
    cycles later.

    Parameters
    ----------
    plan : SpeedPlan
        A :attr:`~description.plan.SpeedPlan.shared` plan.
    n : int
        Number of axes, in [1, 64].

    Members
    -------
    strobe : In(1)
        The speed-loop tick of every axis.
    ch : array of ``n`` :func:`speed_signature` ports
    """

    def __init__(self, *, plan, n):
        if not isinstance(plan, SpeedPlan) or not plan.shared:
            raise ValueError(f"plan must be a shared SpeedPlan, not {plan!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._plan = plan
        self._n = n
        super().__init__({"strobe": In(1), "ch": Out(speed_signature(plan)).array(n)})

    @property
    def n(self):
        return self._n

    def elaborate(self, platform):
        m = Module()
        plan, n = self._plan, self._n
        ch = self.ch
        # The axis sampled in this cycle (``turn``, while ``sampling``), and the one whose
        # difference is formed (a cycle behind).
        sampling = Signal(name="sampling")
        turn = Signal(range(n), name="turn")
        with m.If(self.strobe):
            # Axis 0 is sampled at the strobe, the others in the cycles after it.
            m.d.sync += [sampling.eq(n > 1), turn.eq(1 % n)]
        with m.Elif(sampling):
            m.d.sync += turn.eq(turn + 1)
            with m.If(turn == n - 1):
                m.d.sync += sampling.eq(0)
        now = Signal(name="sampled")
        now_turn = Signal(range(n), name="sampled_turn")
        sample = Signal(signed(plan.pos_width), name="sample")
        taking = self.strobe | sampling
        first = Mux(self.strobe, 0, turn)
        positions = [c.position for c in ch]
        m.d.sync += [now.eq(taking), now_turn.eq(first),
                     sample.eq(Array(positions)[first] if n > 1 else positions[0])]
        # The previous samples in a memory, read a cycle ahead; a word not written since
        # reset is 0 (the QEP's reset position), as a lone estimator's first reference.
        m.submodules.previous = memory = Memory(shape=signed(plan.pos_width), depth=n, init=[])
        read, write = memory.read_port(), memory.write_port()
        written = Signal(n, name="written")
        was_written = Signal()
        m.d.comb += [read.addr.eq(first), read.en.eq(1)]
        m.d.sync += was_written.eq(written.bit_select(first, 1))
        previous = Signal(signed(plan.pos_width), name="previous")
        m.d.comb += previous.eq(Mux(was_written, read.data, 0))
        difference = Signal(signed(plan.pos_width + 1))
        m.d.comb += difference.eq(sample - previous)
        speed, overflow = hdl_saturate(difference, plan.speed_format)
        m.d.comb += [write.addr.eq(now_turn), write.data.eq(sample), write.en.eq(now)]
        for k, c in enumerate(ch):
            done = now & (now_turn == k)
            m.d.sync += [c.valid.eq(done), c.overflow.eq(done & overflow)]
            with m.If(done):
                m.d.sync += [c.speed.eq(speed), written[k].eq(1)]
        return m
