"""The speed feedforward's term, ``clip(round(FF_GAIN * src))`` in the speed-reference format,
of ``n`` axes formed by one datapath: one multiplier (one set of limbs at 100 MHz), one
rounding adder and one clip, which take the axes in the order the position loops' shared
datapath takes them (:class:`hdl.loops.SharedLoops`), so that each axis's term is out in the
cycle its position loop's output is.

The axis forms its source and samples its gain at the position tick
(:meth:`hdl.axis.Axis._feedforward`); this block narrows the source to the product's bits,
multiplies, rounds and clips. The arithmetic is the one :mod:`hdl.models.axis` models.
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, Value, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.formats import GAIN_FORMAT
from description.plan import AxisPlan
from description.regmap import POSITION_FORMAT, SPEED_REF_FORMAT

from .fixed import Rounding, hdl_shift_round
from .plans import Planned


__all__ = ["FeedforwardTerms", "feedforward_signature", "source_width", "clip_symmetric"]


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
    """The ports of one axis's term, as :class:`FeedforwardTerms` offers them (an axis with
    the shared servo drives it flipped): the ``source`` and ``gain`` the axis took at its
    tick, and the ``term`` with ``over``, whether it was clipped (or forced to a limit)."""
    return wiring.Signature({
        "source": In(signed(source_width(plan))),
        "gain": In(GAIN_FORMAT.shape),
        "term": Out(SPEED_REF_FORMAT.shape),
        "over": Out(1),
    })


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


class FeedforwardTerms(Planned, wiring.Component):
    """The feedforward terms of ``n`` axes of one plan, one datapath for all.

    An axis is taken in the cycle ``issue`` is high with its number on ``index`` (the
    position loops' datapath's take, :attr:`hdl.loops.SharedLoops.issue`; a lone axis: its
    position tick). Its ``term`` and ``over`` take their new values :attr:`latency` cycles
    later, so the term is out in the cycle the position loop's output is (the loop's
    latency, :attr:`description.plan.LoopPlan.latency`). The ``source`` and ``gain`` are read
    the cycle after the take, and must hold until the term is out (the axis samples them at
    its tick).

    Stages: the selection, the product (at 100 MHz: the selection registered, three limbs of
    the source each in a multiplier of its own, their sum), the rounding (registered at
    100 MHz), the clip into the axis's term register.

    Parameters
    ----------
    plan : AxisPlan
        The plan of every axis served.
    n : int
        Number of axes, in [1, 64].
    """

    def __init__(self, *, plan, n):
        if not isinstance(plan, AxisPlan):
            raise TypeError(f"plan must be an AxisPlan, not {plan!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._plan = plan
        self._n = n
        super().__init__({
            "ch": Out(feedforward_signature(plan)).array(n),
            "issue": In(1),
            "index": In(range(n)),
        })

    @property
    def n(self):
        return self._n

    @property
    def latency(self):
        """Cycles from a take to the term: 3 (the position loop's), 6 pipelined."""
        return 6 if self._plan.pipelined else 3

    def elaborate(self, platform):
        m = Module()
        plan, n = self._plan, self._n
        ch = self.ch
        piped = plan.pipelined
        gain_frac = GAIN_FORMAT.frac_bits
        fmt = SPEED_REF_FORMAT
        src_bits = PRODUCT_SOURCE_BITS
        # The take and its axis, one register per stage.
        stage_index, stage_live = [self.index], [self.issue]
        for s in range(1, self.latency):
            nxt, live = Signal(range(n), name=f"index{s}"), Signal(name=f"live{s}")
            m.d.sync += [nxt.eq(stage_index[-1]), live.eq(stage_live[-1])]
            stage_index.append(nxt)
            stage_live.append(live)

        def pick(values, sel):
            return Array(values)[sel] if n > 1 else values[0]

        # The cycle after the take: the axis's source and gain.
        wanted = pick([c.source for c in ch], stage_index[1])
        gain_now = pick([c.gain for c in ch], stage_index[1])
        top = wanted[src_bits - 1:]
        src_now = wanted[:src_bits].as_signed()
        # The source does not fit src_bits: the term is forced to its sign's limit unless
        # the gain is 0.
        forced_now = ~(top.all() | ~top.any()) & gain_now.any()
        negative_now = wanted[-1]

        product_bits = src_bits + GAIN_FORMAT.width + 1
        product = Signal(signed(product_bits), name="ff_product")
        forced = Signal(name="ff_forced")
        negative = Signal(name="ff_negative")
        if piped:
            # The selection registered, then three limbs of the source, each in a
            # multiplier of its own, summed a cycle later: two unsigned 17-bit limbs and
            # the signed top one, so that with the gain (16 unsigned bits, 17 signed) each
            # product fits one 18x18 signed multiplier (as the loops' limbs, `hdl.loops`).
            # The low and the top products do not overlap (the low one is below 2**33, the
            # top one starts at bit 34), so the sum is their concatenation plus the middle
            # product: one adder.
            src = Signal(signed(src_bits), name="ff_src")
            gain = Signal(GAIN_FORMAT.shape, name="ff_gain")
            flags = [(forced_now, "forced"), (negative_now, "negative")]
            regs = []
            for value, name in flags:
                r = Signal(name=f"ff_{name}_1")
                m.d.sync += r.eq(value)
                regs.append(r)
            m.d.sync += [src.eq(src_now), gain.eq(gain_now)]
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
            # The flags go along: one register per stage to the rounding's.
            for stage in (2, 3):
                nxt = []
                for (r, (_, name)) in zip(regs, flags):
                    s = Signal(name=f"ff_{name}_{stage}")
                    m.d.sync += s.eq(r)
                    nxt.append(s)
                regs = nxt
            m.d.sync += [forced.eq(regs[0]), negative.eq(regs[1])]
            rounded = Signal(signed(product_bits - gain_frac + 1), name="ff_rounded")
            m.d.sync += rounded.eq(hdl_shift_round(product, gain_frac, Rounding.NEAREST))
        else:
            m.d.sync += [product.eq(src_now * gain_now), forced.eq(forced_now),
                         negative.eq(negative_now)]
            rounded = hdl_shift_round(product, gain_frac, Rounding.NEAREST)
        term, over = clip_symmetric(rounded, fmt.width, force=forced, force_negative=negative)
        last = stage_index[-1]
        for k in range(n):
            with m.If(stage_live[-1] & (last == k)):
                m.d.sync += [ch[k].term.eq(term), ch[k].over.eq(over)]
        return m
