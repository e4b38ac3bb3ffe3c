"""The speed feedforward of ``n`` axes formed by one datapath: the term
``clip(round(FF_GAIN * src))`` in the speed-reference format (one multiplier, one set of limbs
at 100 MHz, one rounding adder, one clip), and its sum with the position loop's output,
clipped again. The datapath takes the axes in the order the position loops' shared datapath
takes them (:class:`hdl.loops.SharedLoops`), so that each axis's term meets its loop's output
in the cycle that output is out, and the sum is out for the axis to register when its loop's
``valid`` says.

The torque feedforward's sum with the speed loop's output, clipped to the loop's limit, is
one adder and one clip for all axes too (:class:`TorqueSums`), fed with the speed loops'
shared datapath's result and the axis it belongs to.

The axis samples at its position tick what the source is formed from (the position command,
the command of the tick before, the firmware's feedforward and which of them the source is)
and the gain (:meth:`hdl.axis.Axis._feedforward`); this block forms the source, narrows it to
the product's bits, multiplies, rounds, clips and adds. The arithmetic is the one
:mod:`hdl.models.axis` models.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, Value, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from description.formats import GAIN_FORMAT
from description.plan import AxisPlan
from description.regmap import CURRENT_FORMAT, FF_SOURCES, POSITION_FORMAT, SPEED_REF_FORMAT

from .fixed import Rounding, hdl_shift_round
from .loops import pick
from .plans import Planned


__all__ = ["FeedforwardTerms", "TorqueSums", "feedforward_signature", "torque_signature",
           "source_width", "clip_symmetric"]


#: Bits of the source the product takes. With the smallest non-zero gain (one LSB, 2**-12)
#: the term is src / 2**12, past the reference's limit (2**23 - 1) from |src| = 2**35: any
#: |src| >= 2**35 saturates the term whatever the non-zero gain. So the product takes the
#: source's low 37 bits (signed, one to spare), and a source that does not fit them forces
#: the term's clip to its sign's limit unless the gain is 0 (then the term is 0, the product
#: of any source): the results of the source clamped to 37 bits, without a 37-bit
#: multiplexer.
PRODUCT_SOURCE_BITS = SPEED_REF_FORMAT.width + GAIN_FORMAT.frac_bits + 1


def source_width(plan):
    """Width of an axis's source: the position command's difference (one bit over the
    position's) shifted into the speed-reference format, :attr:`AxisPlan.ff_delta_shift`."""
    return POSITION_FORMAT.width + 1 + plan.ff_delta_shift


def feedforward_signature(plan):
    """The ports of one axis's feedforward, as :class:`FeedforwardTerms` offers them (an axis
    with the shared servo drives it flipped). In, as the axis took them at its tick: the
    position ``command``, the command of the tick ``before``, the firmware's ``ff_cmd``, the
    ``kind`` of source (:data:`description.regmap.FF_SOURCES`; ``ic`` only if the loop was
    closed at the tick before, else ``off``) and the ``gain``; in the
    :attr:`~AxisPlan.pipelined` build the ``source`` the axis formed from them instead of the
    four. In the build with serial loops (:attr:`description.plan.LoopPlan.serial`) only
    ``kind`` is taken at the tick; ``ff_cmd`` is the axis's live value, which the datapath
    samples at the axis's take, with the command (:attr:`FeedforwardTerms.command`) and the
    gain (:attr:`FeedforwardTerms.gain`, from a memory of every axis's), and the command
    before is the datapath's. Out: the
    speed reference ``total`` (the loop's output plus the term, clipped), with
    ``term_over`` (the term was clipped, or forced to a limit) and ``total_over`` (the sum
    was clipped), shown in the cycle :attr:`FeedforwardTerms.out_latency` after the axis's
    take. Every axis's outputs are the datapath's one result: they are the axis's own only
    in that cycle."""
    if plan.pipelined:
        # The 100 MHz build: the axis forms the source itself (a subtraction after the
        # axes' selection does not fit the datapath's first stage at 100 MHz).
        inputs = {"source": In(signed(source_width(plan)))}
    elif plan.pos_loop.serial:
        # The serial build: the command is the position loops' (FeedforwardTerms.command),
        # the command before it the datapath's own, the gain a memory's
        # (FeedforwardTerms.gain); ff_cmd live.
        inputs = {"ff_cmd": In(SPEED_REF_FORMAT.shape), "kind": In(2)}
    else:
        inputs = {"command": In(POSITION_FORMAT.shape), "before": In(POSITION_FORMAT.shape),
                  "ff_cmd": In(SPEED_REF_FORMAT.shape), "kind": In(2)}
    if not plan.pos_loop.serial or plan.pipelined:
        inputs["gain"] = In(GAIN_FORMAT.shape)
    return wiring.Signature({
        **inputs,
        "total": Out(SPEED_REF_FORMAT.shape),
        "term_over": Out(1),
        "total_over": Out(1),
    })


def source_value(plan, command, before, ff_cmd, kind):
    """The feedforward's source (:data:`description.regmap.FF_SOURCES`): ``(command -
    before) << ff_delta_shift`` for ``ic``, ``ff_cmd`` for ``firmware``, else 0; as wide as
    :func:`source_width`."""
    delta = ((command - before) << plan.ff_delta_shift).as_signed()
    assert len(delta) == source_width(plan)
    return Mux(kind == FF_SOURCES["ic"], delta,
               Mux(kind == FF_SOURCES["firmware"], ff_cmd, 0))


def clip_symmetric(value, width, *, force=None, force_negative=None):
    """``clip(value, -L, L)`` with ``L = 2**(width - 1) - 1`` for a signed ``value`` wider
    than ``width`` bits, and whether it clipped: ``(clipped, over)``, ``clipped`` of
    ``width`` signed bits. Tested on bits, not with two comparators of the input's width:
    above ``L`` when non-negative with a bit from ``width - 1`` up set; below ``-L`` when
    negative with one of them clear, or exactly ``-2**(width - 1)``. With ``force`` set the
    result is ``-L`` if ``force_negative`` else ``L``, clipped, whatever ``value`` is (the
    same two selections, their select signals widened)."""
    value = Value.cast(value)
    assert value.shape().signed and len(value) > width
    keep = width - 1
    sign, upper = value[-1], value[keep:]
    high = ~sign & upper.any()
    low = sign & (~upper.all() | ~value[:keep].any())
    if force is not None:
        high = Mux(force, ~force_negative, high)
        low = low | (force & force_negative)
    limit = (1 << keep) - 1
    clipped = Mux(high, limit, Mux(low, -limit, value[:width].as_signed()))
    return clipped, high | low


class _AxesDatapath(Planned, wiring.Component):
    """A datapath serving ``n`` axes of one plan: a port ``ch[k]`` per axis (of the class's
    ``_signature``), the axis taken on ``index`` and the loop's output ``loop_out`` (of the
    plan's loop named ``_loop``)."""

    def __init__(self, *, plan, n):
        if not isinstance(plan, AxisPlan):
            raise TypeError(f"plan must be an AxisPlan, not {plan!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._plan = plan
        self._n = n
        super().__init__({
            "ch": Out(self._signature(plan)).array(n),
            "index": In(range(n)),
            "loop_out": In(signed(getattr(plan, self._loop).out_width)),
            **self._ports(plan),
        })

    @staticmethod
    def _ports(plan):
        """Ports of the datapath besides the channels, ``index`` and ``loop_out``."""
        return {}

    @property
    def n(self):
        return self._n


class FeedforwardTerms(_AxesDatapath):
    """The speed feedforward of ``n`` axes of one plan, one datapath for all.

    An axis is taken in the cycle its number is on ``index`` (the position loops'
    datapath's take, :attr:`hdl.loops.SharedLoops.index`; a lone axis: 0). The datapath
    evaluates whatever axis ``index`` names in every cycle; an axis uses the result of the
    cycles its loop is taken in. The axis's inputs are read the cycle after the take and
    must hold until the sum is out (the axis samples them at its tick; with serial loops
    the datapath samples ``command``, ``ff_cmd`` and ``gain`` at the take, high on
    ``take``, and the axis holds only ``kind``); ``loop_out``, the
    position loop's output, is read :attr:`latency` cycles after the take, in the cycle the
    loop's ``valid`` is high (:attr:`hdl.loops.SharedLoops.result`; a lone axis: its loop's
    ``out``). The sum is out on every channel :attr:`out_latency` cycles after the take.

    The source (:data:`description.regmap.FF_SOURCES`): ``(command - before) <<
    ff_delta_shift`` (``ic``), ``ff_cmd`` (``firmware``) or 0.

    Stages: the selection and the source, the product (at 100 MHz: the source registered,
    three limbs of it each in a multiplier of its own, their sum), the rounding (registered at
    100 MHz) and the term's clip into the term's register, then the sum with the loop's
    output (registered at 100 MHz) and its clip.

    Takes ``plan`` (the :class:`AxisPlan` of every axis served) and ``n`` (the number of
    axes, in [1, 64]).
    """

    _signature, _loop = staticmethod(feedforward_signature), "pos_loop"

    @staticmethod
    def _ports(plan):
        # The serial build's position command: the position loops' (SharedLoops ``take``
        # and ``setpoint``), sampled at the take; and the gain of the axis taken, in the
        # cycle after the take as it was in the take's (a StoreFile read at ``index``).
        if plan.pos_loop.serial and not plan.pipelined:
            return {"take": In(1), "command": In(POSITION_FORMAT.shape),
                    "gain": In(GAIN_FORMAT.shape)}
        return {}

    @property
    def latency(self):
        """Cycles from a take to the loop's output the term is added to: the position
        loop's latency (3; 6 pipelined; 5 serial). The term is out 3 cycles after the take
        (6 pipelined, 4 serial) and holds while ``index`` holds (the serial datapath holds it
        until the loop's result)."""
        return self._plan.pos_loop.latency

    @property
    def out_latency(self):
        """Cycles from a take to the sum on the channels: :attr:`latency`, and one more
        pipelined (the sum registered before its clip)."""
        return self.latency + (1 if self._plan.pipelined else 0)

    def elaborate(self, platform):
        m = Module()
        plan, n = self._plan, self._n
        ch = self.ch
        piped = plan.pipelined
        gain_frac = GAIN_FORMAT.frac_bits
        fmt = SPEED_REF_FORMAT
        src_bits = PRODUCT_SOURCE_BITS
        # The term's stages fit the loop's latency exactly, or within it (serial).
        assert self.latency == 6 if piped else self.latency >= 3

        # The cycle after the take: the axis's source and gain.
        taken = Signal(range(n), name="taken")
        m.d.sync += taken.eq(self.index)
        if piped:
            gain_now = pick([c.gain for c in ch], taken)
            wanted_now = pick([c.source for c in ch], taken)
        elif plan.pos_loop.serial:
            # The serial build samples the command (the position loops' setpoint), the
            # firmware's feedforward and the gain at the take, as the loop samples its
            # setpoint; the command before is the one of the axis's last take, in a memory
            # of its own (LUT RAM, read asynchronously at the take), rewritten with the new
            # command in the cycle after (an axis is taken again an evaluation later at the
            # earliest). All four are held until the next take. After the IC's reset the
            # memory holds the commands from before it; the axis's first tick then makes
            # the source `off` (the loop was not closed at the tick before), and its take
            # writes the word.
            command = Signal(POSITION_FORMAT.shape, name="ff_command")
            before = Signal(POSITION_FORMAT.shape, name="ff_before")
            ff_cmd = Signal(SPEED_REF_FORMAT.shape, name="ff_cmd_taken")
            gain_now = Signal(GAIN_FORMAT.shape, name="ff_gain_taken")
            m.submodules.commands = commands = Memory(shape=POSITION_FORMAT.shape, depth=n,
                                                      init=[])
            last = commands.read_port(domain="comb")
            update = commands.write_port()
            wrote = Signal(name="ff_taken")
            m.d.sync += wrote.eq(self.take)
            m.d.comb += [last.addr.eq(self.index), update.addr.eq(taken),
                         update.data.eq(command), update.en.eq(wrote)]
            with m.If(self.take):
                m.d.sync += [command.eq(self.command), before.eq(last.data),
                             ff_cmd.eq(pick([c.ff_cmd for c in ch], self.index))]
            with m.If(wrote):
                m.d.sync += gain_now.eq(self.gain)
            kind = pick([c.kind for c in ch], taken)
            # The source registered in the cycle after the take, before the product: the
            # kind's selection and the difference, then the multiplier, are each a cycle's
            # path (together they left the 50 MHz build 2 % of slack on ECP5). The term is
            # then out 4 cycles after the take, within the serial loop's 5.
            assert self.latency >= 4
            wanted_now = Signal(signed(source_width(plan)), name="ff_source")
            m.d.sync += wanted_now.eq(source_value(plan, command, before, ff_cmd, kind))
        else:
            gain_now = pick([c.gain for c in ch], taken)
            command = pick([c.command for c in ch], taken)
            before = pick([c.before for c in ch], taken)
            ff_cmd = pick([c.ff_cmd for c in ch], taken)
            kind = pick([c.kind for c in ch], taken)
            wanted_now = source_value(plan, command, before, ff_cmd, kind)

        def narrowed(wanted, gain):
            """The product's source, and whether the term is forced: the source does not
            fit src_bits (then the term is its sign's limit unless the gain is 0)."""
            top = wanted[src_bits - 1:]
            return (wanted[:src_bits].as_signed(), ~(top.all() | ~top.any()) & gain.any(),
                    wanted[-1])

        product_bits = src_bits + GAIN_FORMAT.width + 1
        product = Signal(signed(product_bits), name="ff_product")
        if piped:
            # The axis's source registered, then three limbs of it, each in a multiplier of its
            # own, summed a cycle later: two unsigned 17-bit limbs and the signed top one,
            # so that with the gain (16 unsigned bits, 17 signed) each product fits one
            # 18x18 signed multiplier (as the loops' limbs, `hdl.loops`). The low and the
            # top products do not overlap (the low one is below 2**33, the top one starts
            # at bit 34), so the sum is their concatenation plus the middle product: one
            # adder. The flags are formed beside the limbs, and go along.
            wanted = Signal(signed(source_width(plan)), name="ff_wanted")
            gain = Signal(GAIN_FORMAT.shape, name="ff_gain")
            m.d.sync += [wanted.eq(wanted_now), gain.eq(gain_now)]
            src, forced_2, negative_2 = narrowed(wanted, gain)
            regs = []
            for value, name in ((forced_2, "forced"), (negative_2, "negative")):
                chain = value
                for stage in (2, 3, 4):
                    r = Signal(name=f"ff_{name}_{stage}")
                    m.d.sync += r.eq(chain)
                    chain = r
                regs.append(chain)
            limb = 17
            assert GAIN_FORMAT.width < limb and 2 * limb < src_bits <= 2 * limb + 17
            lo = Signal(limb + GAIN_FORMAT.width, name="ff_product_lo")
            mid = Signal(limb + GAIN_FORMAT.width, name="ff_product_mid")
            hi = Signal(signed(src_bits - 2 * limb + GAIN_FORMAT.width + 1),
                        name="ff_product_hi")
            m.d.sync += [lo.eq(src[:limb] * gain), mid.eq(src[limb:2 * limb] * gain),
                         hi.eq(src[2 * limb:].as_signed() * gain)]
            # (lo + (hi << 2 * limb)) >> limb: lo's upper bits, a 0 (lo < 2**33), hi.
            outer = Cat(lo[limb:], Const(0, 2 * limb - len(lo)), hi).as_signed()
            m.d.sync += product.eq(Cat(lo[:limb], outer + mid))
            forced, negative = regs
            rounded = Signal(signed(product_bits - gain_frac + 1), name="ff_rounded")
            m.d.sync += rounded.eq(hdl_shift_round(product, gain_frac, Rounding.NEAREST))
        else:
            src_now, forced_now, negative_now = narrowed(wanted_now, gain_now)
            forced = Signal(name="ff_forced")
            negative = Signal(name="ff_negative")
            m.d.sync += [product.eq(src_now * gain_now), forced.eq(forced_now),
                         negative.eq(negative_now)]
            rounded = hdl_shift_round(product, gain_frac, Rounding.NEAREST)
        term_value, term_clip = clip_symmetric(rounded, fmt.width, force=forced,
                                               force_negative=negative)
        term = Signal(fmt.shape, name="ff_term")
        term_over = Signal(name="ff_term_over")
        m.d.sync += [term.eq(term_value), term_over.eq(term_clip)]

        # The sum with the loop's output, in the cycle that output is out (pipelined: the
        # sum registered there and clipped a cycle later, so that the loop's output, the
        # adder and the clip's selection are not one path at 100 MHz).
        total = Signal(signed(fmt.width + 1), name="ff_total")
        over = term_over
        if piped:
            over = Signal(name="ff_term_over_summed")
            m.d.sync += [total.eq(self.loop_out + term), over.eq(term_over)]
        else:
            m.d.comb += total.eq(self.loop_out + term)
        total_value, total_clip = clip_symmetric(total, fmt.width)
        for c in ch:
            m.d.comb += [c.total.eq(total_value), c.term_over.eq(over),
                         c.total_over.eq(total_clip)]
        return m


def torque_signature(plan):
    """The ports of one axis's torque feedforward, as :class:`TorqueSums` offers them (an
    axis with the shared servo drives it flipped): the ``offset`` (``TRQ_FF`` in position
    mode, else 0) in; the speed loop's output plus the offset, clipped to the loop's output
    limit, ``total``, and ``over`` (it was clipped), shown in the cycle the axis's speed loop
    shows its new output (a cycle later at 100 MHz). Every axis's outputs are the datapath's
    one result: they are the axis's own only in that cycle."""
    loop = plan.spd_loop
    return wiring.Signature({
        "offset": In(signed(torque_width(plan))),
        "total": Out(signed(loop.out_width)),
        "over": Out(1),
    })


def torque_width(plan):
    """Width of ``TRQ_FF``: the duty's, or with the current loop the current's."""
    return CURRENT_FORMAT.width if plan.current_loop else plan.duty_format.width


class TorqueSums(_AxesDatapath):
    """The speed loops' outputs plus the torque feedforward, ``clip(out + offset)`` to the
    loop's output limit, of ``n`` axes of one plan: one adder and one clip for all.

    ``loop_out`` is the speed loop's output and ``index`` the axis whose output it is, in
    the cycle that axis's loop shows it (:attr:`hdl.loops.SharedLoops.result` and
    :attr:`~hdl.loops.SharedLoops.result_index`; a lone axis: its loop's ``out`` and 0). The
    sum and its flag are on every channel in that cycle, and (:attr:`AxisPlan.pipelined`)
    two cycles later: the sum registered before its clip, and the clip before the channels,
    which reach across the chip to every axis. The axis registers them.

    Takes ``plan`` (the :class:`AxisPlan` of every axis served) and ``n`` (the number of
    axes, in [1, 64]).
    """

    _signature, _loop = staticmethod(torque_signature), "spd_loop"

    @property
    def latency(self):
        """Cycles from ``loop_out`` to the sum on the channels: 0, 2 pipelined (what
        :attr:`AxisPlan.spd_out_latency` counts besides the loop and the axis's register)."""
        return self._plan.spd_out_latency - self._plan.spd_loop.latency - 1

    def elaborate(self, platform):
        m = Module()
        plan, n = self._plan, self._n
        limit = plan.spd_loop.out_limit
        offsets = [c.offset for c in self.ch]
        offset = pick(offsets, self.index)
        total = Signal(signed(max(torque_width(plan), plan.spd_loop.out_width) + 1),
                       name="trq_ff_total")
        if plan.pipelined:
            # The sum registered before its clip, so that the offset's selection, the adder
            # and the clip's comparisons are not one path at 100 MHz.
            m.d.sync += total.eq(self.loop_out + offset)
        else:
            m.d.comb += total.eq(self.loop_out + offset)
        high, low = total > limit, total < -limit
        clipped = Signal.like(self.ch[0].total, name="trq_ff_clipped")
        over = Signal(name="trq_ff_over")
        domain = m.d.sync if plan.pipelined else m.d.comb
        domain += [clipped.eq(Mux(high, limit, Mux(low, -limit, total))), over.eq(high | low)]
        for c in self.ch:
            m.d.comb += [c.total.eq(clipped), c.over.eq(over)]
        return m
