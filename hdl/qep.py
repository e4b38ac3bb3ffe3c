"""Quadrature encoder pulse (QEP) interface: synchroniser, glitch filter and x4 decoder.

Each axis of the arm has an incremental optical encoder with two quadrature channels A and B
and an index channel Z. The pins are asynchronous to the 50 MHz system clock and pick up
switching noise from the H-bridge next to them, so every pin goes through three stages:

1. a two-flop synchroniser (:class:`amaranth.lib.cdc.FFSynchronizer`);
2. a :class:`GlitchFilter`: a change is accepted only after ``filter_len`` consecutive
   identical synchronised samples, so a pulse shorter than that never reaches the decoder;
3. the x4 decoder, which counts on every accepted edge of A and of B.

Direction convention: **A leads B = up**. Reading the filtered pins as the pair (A, B), the
up direction walks the Gray sequence ``00 -> 10 -> 11 -> 01 -> 00``; the reverse walk counts
down. A filtered sample in which both A and B changed cannot be ordered: it is flagged as
illegal and the position is left alone.
"""

from amaranth.hdl import Cat, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from description.formats import ILLEGAL_COUNT_WIDTH
from description.plan import SYNC_STAGES, check_filter_len

from .plans import QEPPlan, Planned, plan_of


__all__ = ["GlitchFilter", "QEP", "QEPBank", "qep_signature", "qep_bank_signature"]

#: Longest glitch filter built as a shift register of its samples: up to this length the
#: samples and the output fit one 6-input LUT; longer filters count the samples instead.
SHIFT_FILTER_MAX = 5



class GlitchFilter(wiring.Component):
    """Digital glitch filter for one synchronised pin.

    The output follows the input only once the input has held a new value for ``length``
    consecutive samples; a pulse of fewer samples is dropped. The output is registered, so
    a clean edge at the input appears at the output :attr:`latency` cycles later.

    Parameters
    ----------
    length : int
        Consecutive identical samples needed to accept a change, in [1, 255]. With 1 the
        filter is a plain register.

    Attributes
    ----------
    i : In(1)
        Synchronised input sample.
    o : Out(1)
        Filtered level; resets to 0.
    o_next : Out(1)
        The level ``o`` takes at the next clock edge (combinational), for a decoder that
        registers what it derives from the level one cycle ahead.

    Raises
    ------
    ValueError
        If ``length`` is out of range.
    """

    i: In(1)
    o: Out(1)
    o_next: Out(1)

    def __init__(self, *, length):
        check_filter_len(length)
        self._length = length
        super().__init__()

    @property
    def length(self):
        """Consecutive identical samples needed to accept a change."""
        return self._length

    @property
    def latency(self):
        """Cycles from a clean edge at ``i`` to the same edge at ``o``."""
        return self._length

    def elaborate(self, platform):
        m = Module()
        if self._length <= SHIFT_FILTER_MAX:
            # The last `length` samples, the current one included: the output takes the
            # input when all of them differ from it, which one LUT decides.
            history = Signal(self._length - 1)
            samples = Cat(self.i, history)
            m.d.sync += history.eq(samples[:-1])
            m.d.comb += self.o_next.eq(Mux(Mux(self.o, ~samples.any(), samples.all()),
                                           self.i, self.o))
            m.d.sync += self.o.eq(self.o_next)
            return m
        # Counts consecutive samples that disagree with the output; any agreeing sample
        # starts the count again, which is what drops a short pulse.
        run = Signal(range(self._length))
        m.d.comb += self.o_next.eq(self.o)
        with m.If(self.i == self.o):
            m.d.sync += run.eq(0)
        with m.Elif(run == self._length - 1):
            m.d.comb += self.o_next.eq(self.i)
            m.d.sync += run.eq(0)
        with m.Else():
            m.d.sync += run.eq(run + 1)
        m.d.sync += self.o.eq(self.o_next)
        return m


def qep_signature(plan):
    """The ports of the :class:`QEP` of ``plan`` (a :class:`~hdl.plans.QEPPlan`)."""
    width = plan.width
    return wiring.Signature({
        "a": In(1),
        "b": In(1),
        "z": In(1),
        "position": Out(signed(width)),
        "dir": Out(1),
        "count_en": Out(1),
        "illegal": Out(1),
        "illegal_count": Out(ILLEGAL_COUNT_WIDTH),
        "index_pos": Out(signed(width)),
        "index_seen": Out(1),
        "index_clear": In(1),
        "load": In(1),
        "load_value": In(signed(width)),
        "overflow": Out(1),
    })


class QEP(Planned, wiring.Component):
    """Quadrature encoder interface with glitch filter, x4 decoder and index latch.

    Parameters
    ----------
    filter_len : int
        Consecutive identical synchronised samples needed before a change of A, B or Z is
        accepted, in [1, 255]. At 50 MHz the default 4 rejects pulses shorter than 80 ns
        and bounds the edge rate to one per ``filter_len`` cycles per pin.
    width : int
        Width of the position counter in bits (signed), in [2, 64].
    pipelined : bool
        Keep the at-limit test in flags beside the counter (:attr:`QEPPlan.pipelined`).

    Attributes
    ----------
    a, b, z : In(1)
        Raw encoder pins (channel A, channel B, index), asynchronous to the clock.
    position : Out(signed(width)), counts
        Position after x4 decoding. Saturates at the limits of ``width``, never wraps.
    dir : Out(1)
        Direction of the last count: 1 = up (A leads B), 0 = down. Resets to 0.
    count_en : Out(1)
        Pulse, high in the cycle ``position`` shows a decoded legal edge. It is high even
        when the count was lost to saturation or overridden by ``load``.
    illegal : Out(1)
        Pulse: A and B both changed in one filtered sample; the position was not changed.
    illegal_count : Out(16)
        Number of illegal transitions since reset, saturating at ``2**16 - 1``.
    index_pos : Out(signed(width)), counts
        Position latched on the rising edge of the filtered Z pin. It includes a count
        decoded from the same filtered sample, so in the cycle ``index_seen`` rises
        ``index_pos == position``. Every index edge updates it.
    index_seen : Out(1)
        Sticky: an index edge was seen since the last ``index_clear``.
    index_clear : In(1)
        Clears ``index_seen``. An index edge in the same cycle wins, so none is lost.
    load : In(1)
        Preset the position (homing): the next ``position`` is ``load_value``. A count
        decoded in the same cycle is discarded; the load defines the position at that
        instant.
    load_value : In(signed(width)), counts
        Value taken by ``position`` on ``load``.
    overflow : Out(1)
        Pulse: a count would have taken the position outside ``width``; the position held
        its limit instead.

    Raises
    ------
    ValueError
        If ``filter_len`` or ``width`` is out of range.
    """

    def __init__(self, *, filter_len=4, width=32, pipelined=False, plan=None):
        self._plan = plan = plan_of(QEPPlan, plan, filter_len=filter_len, width=width,
                                    pipelined=pipelined)
        super().__init__(qep_signature(plan))
        # The at-limit flags of the pipelined counter, made here so that a property wrapper
        # (:mod:`formal.properties`) can state their invariant.
        self._at_max = Signal(name="at_max")
        self._at_min = Signal(name="at_min")


    def elaborate(self, platform):
        m = Module()
        fmt = self.position_format

        # The synchroniser flops are reset with everything else, so a reset leaves the
        # QEP exactly as it powers up.
        filtered, filters = {}, {}
        for name in ("a", "b", "z"):
            sync = Signal(name=f"{name}_sync")
            m.submodules[f"{name}_cdc"] = FFSynchronizer(
                getattr(self, name), sync, stages=SYNC_STAGES, reset_less=False)
            m.submodules[f"{name}_filter"] = filt = GlitchFilter(length=self._plan.filter_len)
            m.d.comb += filt.i.eq(sync)
            filtered[name], filters[name] = filt.o, filt

        a, b, z = filtered["a"], filtered["b"], filtered["z"]
        # The decoder compares each filtered sample with the previous one.
        a_prev = Signal()
        b_prev = Signal()
        z_prev = Signal()
        m.d.sync += [a_prev.eq(a), b_prev.eq(b), z_prev.eq(z)]

        # Exactly one channel moved: a legal count. In the up sequence 00 -> 10 -> 11 -> 01
        # an A edge leaves A != B and a B edge leaves A == B; the opposite outcome is the
        # down sequence.
        step = Signal()
        up = Signal()
        if self._plan.pipelined:
            # The edges, the count and its direction registered from the filters' next
            # levels (the same values in the same cycles), so that the counter's adder
            # starts from flip-flops: no filter output routed through the decode into it.
            a_next, b_next = filters["a"].o_next, filters["b"].o_next
            a_edge, b_edge = Signal(name="a_edge"), Signal(name="b_edge")
            edge_a_next, edge_b_next = a_next ^ a, b_next ^ b
            step_next = edge_a_next ^ edge_b_next
            up_next = Mux(edge_a_next, a_next != b_next, a_next == b_next)
            down = Signal(name="down")
            m.d.sync += [
                a_edge.eq(edge_a_next), b_edge.eq(edge_b_next),
                step.eq(step_next), up.eq(up_next), down.eq(step_next & ~up_next),
            ]
        else:
            a_edge = a ^ a_prev
            b_edge = b ^ b_prev
            m.d.comb += [
                step.eq(a_edge ^ b_edge),
                up.eq(Mux(a_edge, a != b, a == b)),
            ]
            down = step & ~up

        # One adder for +1 and -1 on a legal count, 0 otherwise: the addend is a function of
        # `step` and `up` alone. A count past a limit is dropped: the position saturates, it
        # never wraps.
        width = fmt.shape.width
        total = Signal(width)
        m.d.comb += total.eq(self.position + Cat(step, down.replicate(width - 1)))
        at_limit = Signal()
        position_next = Signal(fmt.shape)
        if self._plan.pipelined:
            # Whether the position sits on a limit is kept in two flags beside it, updated
            # from the position's own next value (a count moves it by one, so a limit is
            # reached from its neighbour), so that the limit test does not wait for the
            # adder's carry: the adder feeds the position register through one multiplexer.
            at_max, at_min = self._at_max, self._at_min
            m.d.comb += at_limit.eq(step & Mux(up, at_max, at_min))
            with m.If(self.load):
                m.d.sync += [at_max.eq(self.load_value == fmt.max_raw),
                             at_min.eq(self.load_value == fmt.min_raw)]
            with m.Elif(step & ~at_limit):
                m.d.sync += [at_max.eq(up & (self.position == fmt.max_raw - 1)),
                             at_min.eq(~up & (self.position == fmt.min_raw + 1))]
        else:
            # Only a count away from zero can pass a limit, and it has passed one when the
            # sum's sign is not the position's (max + 1 -> min, min - 1 -> max).
            sign, total_sign = self.position[width - 1], total[width - 1]
            m.d.comb += at_limit.eq(Mux(down, sign & ~total_sign, ~sign & total_sign))

        with m.If(self.load):
            m.d.comb += position_next.eq(self.load_value)
        with m.Elif(at_limit):
            m.d.comb += position_next.eq(self.position)
        with m.Else():
            m.d.comb += position_next.eq(total)

        illegal_next = a_edge & b_edge
        m.d.sync += [
            self.position.eq(position_next),
            self.count_en.eq(step),
            self.illegal.eq(illegal_next),
            self.overflow.eq(at_limit & ~self.load),
        ]
        with m.If(step):
            m.d.sync += self.dir.eq(up)
        # Saturating: the increment is dropped when it carries out of the counter.
        illegal_total = Signal(ILLEGAL_COUNT_WIDTH + 1)
        m.d.comb += illegal_total.eq(self.illegal_count + 1)
        with m.If(illegal_next & ~illegal_total[-1]):
            m.d.sync += self.illegal_count.eq(illegal_total)

        with m.If(z & ~z_prev):
            m.d.sync += [self.index_pos.eq(position_next), self.index_seen.eq(1)]
        with m.Elif(self.index_clear):
            m.d.sync += self.index_seen.eq(0)

        return m


def qep_bank_signature(plan, n):
    """The ports of the :class:`QEPBank` of ``n`` QEPs of ``plan``: member ``ch<k>`` has
    QEP ``k``'s ports (:func:`qep_signature`)."""
    return wiring.Signature({f"ch{k}": Out(qep_signature(plan)) for k in range(n)})


class QEPBank(wiring.Component):
    """``n`` QEPs of one plan side by side, QEP ``k`` at member ``ch<k>``
    (:func:`qep_bank_signature`): the axes' encoder interfaces as a component of their own,
    which the co-simulation runs as a model of its own beside the IC without them
    (``MotionICWithoutIK(plan, qep_outside=True)``). A QEP's state is a fixed point while its
    pins and its inputs from the bus do not change, so that model sleeps between encoder
    edges. Joined port for port, the two are the IC with its QEPs inside.

    Parameters
    ----------
    plan : QEPPlan
        The plan of every QEP.
    n : int
        Number of QEPs, >= 1.
    """

    def __init__(self, plan, n):
        if not isinstance(plan, QEPPlan):
            raise TypeError(f"plan must be a QEPPlan, not {plan!r}")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be an integer >= 1, not {n!r}")
        self.plan = plan
        self.qeps = [QEP(plan=plan) for _ in range(n)]
        super().__init__(qep_bank_signature(plan, n))

    def elaborate(self, platform):
        m = Module()
        for k, qep in enumerate(self.qeps):
            m.submodules[f"qep{k}"] = qep
            wiring.connect(m, wiring.flipped(getattr(self, f"ch{k}")), qep)
        return m
