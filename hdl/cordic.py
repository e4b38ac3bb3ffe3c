"""Pipelined circular CORDIC (vectoring and rotation) and a digit-recurrence square root.

The CORDIC works on signed integer vectors ``(x, y)`` and binary angles ``z`` (BAM: one full
turn is ``2**angle_bits``, so angle arithmetic wraps exactly like the turn does). Its word
lengths are derived at elaboration from what the user asks for:

* ``angle_bits`` is the requested precision: the angle error is at most about one LSB
  (``2*pi / 2**angle_bits`` rad) for vectors of magnitude ``>= min_magnitude``;
* the iteration count ``n`` is the smallest for which the residual angle after the last
  micro-rotation, ``< 2**-(n-1)`` rad, is below a quarter LSB;
* ``z_guard`` bits are added to the angle path so that the ``n`` rounded arctangent table
  entries (half an internal LSB each) add up to at most a quarter LSB;
* ``xy_guard`` bits are added below the input LSB so that the floor-shift rounding of the
  ``n`` iterations (at most ``sqrt(2)`` internal LSB each, amplified by the remaining
  micro-rotation gains) turns the final vector by at most a quarter LSB at ``min_magnitude``;
* the ``(x, y)`` path has two bits of headroom over ``xy_width + xy_guard``: one for the
  ``sqrt(2)`` of a corner input, one for the CORDIC gain ``K ~ 1.647``.

Nothing in the datapath can overflow for any input, so no saturation logic is needed; the
angle wraps by design (it is a turn). The gain ``K`` is either left in the outputs (the
IK works in ``K``-scaled lengths and never needs to remove it) or removed by one constant
multiplication in an extra pipeline stage (``compensate_gain=True``).

Each micro-rotation is one carry chain per word (a subtraction is the addition of the
complement with a carry in). Its direction is read from the lowest bit that still holds
the sign of the converging word (:meth:`CordicPlan.sign_bits`), so a stage of
``iterations_per_cycle`` micro-rotations is that many carry chains and LUT levels deep.
The direction has to select what each adder adds, one LUT per bit where the adder cannot
absorb it; for the first half of the micro-rotations y is held complemented by its next
direction, so one LUT per bit of y serves both adders. Until the guard bits below the
input fill, the known low bits of x and y are left out of the adders. The words are only
as wide as what they can hold: the angle accumulator narrows as the table entries still
to come shrink (:attr:`CordicPlan.z_splits`), and y as the vectoring residue does, down
to what a rotation of the largest vector asked for needs (:attr:`CordicPlan.y_widths`).

The square root is the restoring digit recurrence (one result bit per step, ``root =
floor(sqrt(radicand))``, exact), iterated ``steps_per_cycle`` steps per clock.

The arithmetic is modelled bit for bit by :mod:`hdl.models.cordic`; the
constants below (iteration count, table, gain constant) are computed once, in
:class:`CordicPlan`, and read by the gateware, the model and the tests.
"""

import math
from dataclasses import dataclass, field
from itertools import combinations

from amaranth.hdl import Module, Signal, Mux, signed, unsigned, Cat, Const
from amaranth.lib import enum, wiring
from amaranth.lib.wiring import In, Out


__all__ = ["CordicMode", "CordicPlan", "Cordic", "SqrtPlan", "Sqrt", "FIRST_STAGE_ITERATIONS"]

#: Micro-rotations in the first pipeline stage, behind the input multiplexer and the
#: pre-rotation (two carry chains already): more puts that stage on the critical path
#: (ECP5: 25.8 ns against 17.3 ns for three iterations alone). With
#: :attr:`CordicPlan.pre_register` the pre-rotation has a stage of its own and the first
#: stage takes ``iterations_per_cycle`` like the others.
FIRST_STAGE_ITERATIONS = 1


class CordicMode(enum.Enum, shape=1):
    """What drives the micro-rotation directions."""

    #: Drive ``z`` to zero: rotate ``(x, y)`` by ``z`` (sin/cos when ``(x, y) = (r, 0)``).
    ROTATE = 0
    #: Drive ``y`` to zero: ``z_out = z + atan2(y, x)``, ``x_out = K * hypot(x, y)``.
    VECTOR = 1


def _check_int(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], not {value!r}")


@dataclass(frozen=True)
class CordicPlan:
    """Word lengths, iteration count and constants of one CORDIC, derived from its request.

    Parameters
    ----------
    xy_width : int
        Width of the signed ``x``/``y`` inputs, 2 ... 64 bits.
    angle_bits : int
        Width of the BAM angle input and output (one turn = ``2**angle_bits``), 8 ... 40.
        It is the requested precision.
    min_magnitude : int
        Smallest input magnitude (in input LSBs) at which the angle error must stay within
        the precision; the bound grows as ``1 / magnitude`` below it.
    iterations_per_cycle : int
        Micro-rotations unrolled between two pipeline registers, 1 ... 8.
    compensate_gain : bool
        Multiply ``x_out``/``y_out`` by ``1/K`` in an extra pipeline stage.
    z_in_frac_bits : int
        Extra bits of the ``z`` input below the output's LSB, 0 ... :attr:`z_guard`: a
        rotation by an angle finer than the output resolution (the internal angle has
        :attr:`z_guard` such bits anyway).
    rotate_magnitude : int, optional
        Largest ``hypot(x, y)`` of a rotation's input vector, in input LSBs, 0 ...
        ``2**xy_width`` (0: the unit only vectors). The y word then needs no more bits
        than that and the vectoring residue (:attr:`y_widths`); a larger rotation input
        would wrap. Default: any input.
    pre_register : bool
        Register the pre-rotated operation before the first micro-rotation (one cycle more
        latency): the first stage then starts from flip-flops, not behind the caller's
        input multiplexer and the pre-rotation's negation (the 100 MHz build).
    """

    xy_width: int
    angle_bits: int
    min_magnitude: int = 1
    iterations_per_cycle: int = 1
    compensate_gain: bool = True
    z_in_frac_bits: int = 0
    rotate_magnitude: int = None
    pre_register: bool = False
    iterations: int = field(init=False)
    z_guard: int = field(init=False)
    xy_guard: int = field(init=False)
    atan_table: tuple = field(init=False)
    gain: float = field(init=False)
    gain_constant: int = field(init=False)
    gain_shift: int = field(init=False)

    def __post_init__(self):
        _check_int("xy_width", self.xy_width, 2, 64)
        _check_int("angle_bits", self.angle_bits, 8, 40)
        _check_int("min_magnitude", self.min_magnitude, 1, 1 << (self.xy_width - 1))
        _check_int("iterations_per_cycle", self.iterations_per_cycle, 1, 8)
        lsb = self.angle_lsb
        n = 1
        while 2.0 ** -(n - 1) > lsb / 4:
            n += 1
        z_guard = max(0, math.ceil(math.log2(2 * n)))
        growth = self._error_growth(n)
        xy_guard = max(0, math.ceil(math.log2(4 * growth / (self.min_magnitude * lsb))))
        zw = self.angle_bits + z_guard
        table = tuple(round(math.atan(2.0 ** -i) / (2 * math.pi) * 2 ** zw) for i in range(n))
        gain = math.prod(math.sqrt(1 + 2.0 ** (-2 * i)) for i in range(n))
        shift = self.xy_width + xy_guard + 4
        set_ = object.__setattr__
        set_(self, "pre_register", bool(self.pre_register))
        set_(self, "iterations", n)
        set_(self, "z_guard", z_guard)
        set_(self, "xy_guard", xy_guard)
        set_(self, "atan_table", table)
        set_(self, "gain", gain)
        set_(self, "gain_shift", shift)
        set_(self, "gain_constant", round(2 ** shift / gain))
        _check_int("z_in_frac_bits", self.z_in_frac_bits, 0, z_guard)
        if self.rotate_magnitude is not None:
            _check_int("rotate_magnitude", self.rotate_magnitude, 0, 1 << self.xy_width)

    @staticmethod
    def _error_growth(n):
        """Bound on the rounding-error vector after ``n`` iterations, in internal LSBs.

        Iteration ``i`` adds at most ``sqrt(2)`` (a floor in each of x and y); the later
        micro-rotations scale it by ``sqrt(1 + 2**-2j)`` each. The total is divided by
        the overall gain, as the signal is scaled by the same gain.
        """
        total = 0.0
        for i in range(n):
            total += math.sqrt(2) * math.prod(math.sqrt(1 + 2.0 ** (-2 * j))
                                              for j in range(i + 1, n))
        return total / math.prod(math.sqrt(1 + 2.0 ** (-2 * i)) for i in range(n))

    # -- formats -------------------------------------------------------------------------

    @property
    def angle_lsb(self):
        """One LSB of the angle input/output, rad."""
        return 2 * math.pi / 2 ** self.angle_bits

    @property
    def z_width(self):
        """Width of the internal angle accumulator (wraps at one turn)."""
        return self.angle_bits + self.z_guard

    @property
    def internal_width(self):
        """Width of the internal ``x``/``y`` words: input, guard bits and two headroom bits."""
        return self.xy_width + self.xy_guard + 2

    @property
    def out_frac_bits(self):
        """``x_out``/``y_out`` are in units of ``2**-out_frac_bits`` input LSBs."""
        return self.xy_guard

    @property
    def y_widths(self):
        """Width of the y word before each micro-rotation and at the output (``n + 1``).

        Vectoring drives y to zero: after ``i`` micro-rotations it holds its sign below
        bit ``sign_bits(i)[0]``, which needs that bit and the one above it. A rotation
        keeps the vector's length, times the gain so far plus the rounding: at most
        :attr:`rotate_magnitude`, scaled. The word needs the larger of the two.
        """
        iw, n = self.internal_width, self.iterations
        if self.rotate_magnitude is None:
            return (iw,) * (n + 1)
        widths = [iw]
        for i in range(1, n + 1):
            gain = math.prod(math.sqrt(1 + 2.0 ** (-2 * j)) for j in range(i))
            err = sum(math.sqrt(2) * math.prod(math.sqrt(1 + 2.0 ** (-2 * j))
                                               for j in range(k + 1, i)) for k in range(i))
            turn = math.ceil(gain * self.rotate_magnitude * 2 ** self.xy_guard + err) + 2
            widths.append(min(iw, max(self.sign_bits(i)[0] + 2, turn.bit_length() + 1)))
        return tuple(widths)

    @property
    def complemented_iterations(self):
        """Micro-rotations (the first ones) that hold y complemented by their direction.

        That costs one select LUT per bit of the y word; selecting both shifted operands
        costs ``2 * (internal_width - i)`` at iteration ``i``, less from the middle on.
        """
        return min(self.iterations, self.internal_width // 2)

    @property
    def z_splits(self):
        """Where the angle accumulator narrows: ``((iteration, low_bits, width), ...)``.

        From iteration ``k`` on, the rotation decisions read only the low ``low_bits`` of
        ``z`` (:meth:`sign_bits`), and what is still added to it is bounded by the table.
        So ``z`` is held as ``high * 2**low_bits + acc``: ``high`` is frozen, ``acc``
        starts as the low bits and takes the remaining micro-rotations in ``width``
        bits, enough for their sum and the output rounding (exact in both modes). A
        later narrowing moves the accumulator's carry into ``high`` (an adder as wide as
        ``high``), and so does the output. The points are those, at most two, that need
        the fewest adder bits.
        """
        n, zw = self.iterations, self.z_width
        half = 1 << (self.z_guard - 1) if self.z_guard else 0

        def segment(k):
            low = min(self.sign_bits(k)[1] + 2, zw)
            rest = sum(self.atan_table[k:])
            top = max(((1 << low) - 1 + rest + half).bit_length(), (rest - 1).bit_length())
            return low, top + 1

        def cost(ks):
            bits, width, low = 0, zw, zw
            for j, k in enumerate((0, *ks)):
                end = ks[j] if j < len(ks) else n
                if j:
                    bits += zw - low if j > 1 else 0     # the previous carry into high
                    low, width = segment(k)
                bits += width * (end - k)
            return bits + (zw - low if ks else 0)

        options = [()] + [(k,) for k in range(1, n)] + list(combinations(range(1, n), 2))
        best = min(options, key=lambda ks: (cost(ks), len(ks)))
        return tuple((k, *segment(k)) for k in best)

    @property
    def stages(self):
        """Pipeline stages of micro-rotations (see :attr:`stage_iterations`)."""
        return len(self.stage_iterations)

    def sign_bits(self, done):
        """Bits of ``y`` (vectoring) and ``z`` (rotation) that hold their signs after
        ``done`` micro-rotations.

        Both words shrink as the CORDIC converges: the angle left is at most
        ``A = sum(atan(2**-j), j >= done)``, so ``|y| <= |v| K sin(A)`` plus the rounding
        error, and ``|z| <= A`` plus the table's rounding. The sign is read from the lowest
        bit above those bounds, which the adder's carry reaches sooner than the top one
        (the bits above it are plain sign copies). This shortens every decision after the
        first without changing any.
        """
        if done == 0:
            return self.internal_width - 1, self.z_width - 1
        rest = sum(math.atan(2.0 ** -j) for j in range(done, done + 64))
        vector = (math.prod(math.sqrt(1 + 2.0 ** (-2 * j)) for j in range(done))
                  * math.sqrt(2) * 2 ** (self.xy_width - 1 + self.xy_guard))
        y_bound = vector * math.sin(min(rest, math.pi / 2)) + 2 * self.xy_error * self.gain + 2
        z_bound = rest / (2 * math.pi) * 2 ** self.z_width + done + 2
        return (min(self.internal_width - 1, math.ceil(math.log2(y_bound)) + 1),
                min(self.z_width - 1, math.ceil(math.log2(z_bound)) + 1))

    @property
    def stage_iterations(self):
        """Micro-rotations of each pipeline stage. Without :attr:`pre_register` the first
        stage also holds the input multiplexing and the pre-rotation, so it takes at most
        :data:`FIRST_STAGE_ITERATIONS` of them; the others take ``iterations_per_cycle``
        each, the last the remainder."""
        n, k = self.iterations, self.iterations_per_cycle
        first = min(n, k) if self.pre_register else min(n, FIRST_STAGE_ITERATIONS, k)
        rest = [range(i, min(i + k, n)) for i in range(first, n, k)]
        return (range(first), *rest)

    @property
    def latency(self):
        """Cycles from ``in_valid`` to ``out_valid``: the pre-rotation's register (with
        :attr:`pre_register`), the micro-rotation stages and the gain compensation's."""
        return (int(self.pre_register) + self.stages
                + (1 if self.compensate_gain else 0))

    @property
    def out_gain(self):
        """Gain left in ``x_out``/``y_out``: ``K`` or 1 (up to the constant's rounding)."""
        if self.compensate_gain:
            return self.gain * self.gain_constant / 2 ** self.gain_shift
        return self.gain

    # -- predicted error -------------------------------------------------------------------

    @property
    def residual_angle(self):
        """Angle left after the last micro-rotation, rad (both modes)."""
        return 2.0 ** -(self.iterations - 1)

    @property
    def table_error(self):
        """Sum of the arctangent table's rounding errors, rad."""
        return self.iterations * 0.5 * 2 * math.pi / 2 ** self.z_width

    @property
    def xy_error(self):
        """Bound on the rounding-error vector of ``(x, y)``, internal LSBs, gain removed."""
        return self._error_growth(self.iterations)

    def angle_error_bound(self, magnitude=None):
        """Bound on ``|z_out - z - atan2(y, x)|`` in vectoring mode, rad.

        Parameters
        ----------
        magnitude : float, optional
            ``hypot(x, y)`` in input LSBs; defaults to :attr:`min_magnitude`.
        """
        m = self.min_magnitude if magnitude is None else magnitude
        ratio = self.xy_error / (m * 2 ** self.xy_guard)
        turn = math.asin(ratio) if ratio < 1 else math.pi
        return self.residual_angle + self.table_error + self.angle_lsb / 2 + turn

    @property
    def magnitude_error_bound(self):
        """Bound on ``|x_out / out_gain - hypot(x, y) * 2**out_frac_bits|``, internal LSBs.

        For the largest input magnitude (a corner of the input square).
        """
        m = math.sqrt(2) * 2 ** (self.xy_width - 1) * 2 ** self.xy_guard
        err = m * (1 - math.cos(self.residual_angle)) + self.xy_error
        if self.compensate_gain:
            err += m * self.gain * 2 ** -(self.gain_shift + 1) + 0.5 + 1
        return err

    def rotation_error_bound(self, magnitude):
        """Bound on the error of each of ``x_out``, ``y_out`` in rotation mode, internal LSBs.

        Parameters
        ----------
        magnitude : float
            ``hypot(x, y)`` of the input, input LSBs.
        """
        m = magnitude * 2 ** self.xy_guard
        angle = self.residual_angle + self.table_error
        err = m * angle + self.xy_error
        if self.compensate_gain:
            err += m * self.gain * 2 ** -(self.gain_shift + 1) + 0.5 + 1
        return err


def _add_carry(a, b, carry, width):
    """``a + b + carry`` in ``width`` bits as one carry chain.

    The carry rides in on an extra low bit (``2a+1 + 2b+carry``), which synthesis maps onto
    the adder itself instead of a second incrementer chain.
    """
    total = Cat(Const(1, 1), a[:width]) + Cat(carry, b[:width])
    return total[1:width + 1].as_signed()


def _select_bits(ccw, cw, when_ccw, when_cw, width):
    """``when_ccw if ccw else when_cw`` for two constants, built from both decision
    polarities so that no bit needs an inverter (``cw`` is ``~ccw``)."""
    bits = []
    for k in range(width):
        a, b = (when_ccw >> k) & 1, (when_cw >> k) & 1
        bits.append(Const(a, 1) if a == b else (ccw if a else cw))
    return Cat(*bits).as_signed()


class Cordic(wiring.Component):
    """Fully pipelined circular CORDIC: one operation accepted per cycle, any mix of modes.

    Parameters
    ----------
    xy_width, angle_bits, min_magnitude, iterations_per_cycle, compensate_gain, z_in_frac_bits,
    rotate_magnitude, pre_register
        See :class:`CordicPlan`.

    Members
    -------
    in_valid : In(1)
        An operation is presented on ``mode``, ``x``, ``y``, ``z`` this cycle.
    mode : In(CordicMode)
    x, y : In(signed(xy_width))
        Input vector, integer LSBs.
    z : In(signed(angle_bits + z_in_frac_bits))
        Input angle, BAM (one turn = ``2**(angle_bits + z_in_frac_bits)``). Vectoring adds
        it to the measured angle.
    out_valid : Out(1)
        The operation presented :attr:`latency` cycles ago is on the outputs.
    out_x, out_y : Out(signed(internal_width))
        Result vector in units of ``2**-out_frac_bits`` input LSBs, scaled by
        :attr:`out_gain`. Vectoring: ``out_x`` is the magnitude, ``out_y`` is the residue.
    out_z : Out(signed(angle_bits))
        Result angle, BAM, rounded to nearest; wraps at one turn. Rotation: the residue.
    """

    def __init__(self, *, xy_width, angle_bits, min_magnitude=1, iterations_per_cycle=1,
                 compensate_gain=True, z_in_frac_bits=0, rotate_magnitude=None,
                 pre_register=False):
        self._plan = CordicPlan(xy_width=xy_width, angle_bits=angle_bits,
                                min_magnitude=min_magnitude,
                                iterations_per_cycle=iterations_per_cycle,
                                compensate_gain=bool(compensate_gain),
                                z_in_frac_bits=z_in_frac_bits,
                                rotate_magnitude=rotate_magnitude,
                                pre_register=pre_register)
        p = self._plan
        super().__init__({
            "in_valid": In(1),
            "mode": In(CordicMode),
            "x": In(signed(xy_width)),
            "y": In(signed(xy_width)),
            "z": In(signed(angle_bits + p.z_in_frac_bits)),
            "out_valid": Out(1),
            "out_x": Out(signed(p.internal_width)),
            "out_y": Out(signed(p.internal_width)),
            "out_z": Out(signed(angle_bits)),
        })

    @property
    def plan(self):
        """The :class:`CordicPlan` with every derived constant."""
        return self._plan

    @property
    def latency(self):
        return self._plan.latency

    @property
    def iterations(self):
        return self._plan.iterations

    @property
    def gain(self):
        return self._plan.gain

    @property
    def out_gain(self):
        return self._plan.out_gain

    @property
    def out_frac_bits(self):
        return self._plan.out_frac_bits

    def angle_error_bound(self, magnitude=None):
        """See :meth:`CordicPlan.angle_error_bound`."""
        return self._plan.angle_error_bound(magnitude)

    @property
    def magnitude_error_bound(self):
        return self._plan.magnitude_error_bound

    def rotation_error_bound(self, magnitude):
        """See :meth:`CordicPlan.rotation_error_bound`."""
        return self._plan.rotation_error_bound(magnitude)

    def elaborate(self, platform):
        m = Module()
        p = self._plan
        iw, zw = p.internal_width, p.z_width
        quarter = 1 << (zw - 2)

        # While the guard bits shifted in below the inputs are still zero, x and y are
        # held without them: ``lx``, ``ly`` low bits are known (zero in x and y, ``c`` in
        # the complemented y below), so no adder carries them.
        g = p.xy_guard

        def part(word, low, fill, lo, width):
            # A word whose lowest ``low`` bits all equal ``fill`` and whose others are
            # ``word``, shifted right by ``lo`` and sign-extended to ``width``.
            if lo >= low:
                v = word >> (lo - low)
            else:
                v = Cat(fill.replicate(low - lo), word).as_signed()
            s = Signal(signed(width))
            m.d.comb += s.eq(v)
            return s

        # Pre-rotation by +/-90 degrees brings the operation into the CORDIC's convergence
        # range (vectoring: x >= 0; rotation: |z| <= 90 degrees). It is exact.
        x0 = Signal(signed(iw - g))
        y0 = Signal(signed(iw - g))
        z0 = Signal(signed(zw))
        zs = Signal(signed(zw))
        m.d.comb += zs.eq(self.z << (p.z_guard - p.z_in_frac_bits))
        xi, yi = self.x, self.y
        vector = self.mode == CordicMode.VECTOR
        in_valid = self.in_valid
        top = zs[zw - 2:]
        # Signs are read from the sign bits: a comparison with zero would cost a carry chain.
        with m.If(vector & xi[-1] & ~yi[-1]):
            m.d.comb += [x0.eq(yi), y0.eq(-xi), z0.eq(zs + quarter)]
        with m.Elif(vector & xi[-1]):
            m.d.comb += [x0.eq(-yi), y0.eq(xi), z0.eq(zs - quarter)]
        with m.Elif(~vector & (top == 0b01)):
            m.d.comb += [x0.eq(-yi), y0.eq(xi), z0.eq(zs - quarter)]
        with m.Elif(~vector & (top == 0b10)):
            m.d.comb += [x0.eq(yi), y0.eq(-xi), z0.eq(zs + quarter)]
        with m.Else():
            m.d.comb += [x0.eq(xi), y0.eq(yi), z0.eq(zs)]
        # With pre_register the pre-rotated operation is registered: the first
        # micro-rotation's decision and carry chains then start from flip-flops, not
        # behind the pre-rotation's negation and the caller's input multiplexer.
        if p.pre_register:
            x0r = Signal(signed(iw - g), name="x0_r")
            y0r = Signal(signed(iw - g), name="y0_r")
            z0r = Signal(signed(zw), name="z0_r")
            vr = Signal(name="vec_in")
            valr = Signal(name="valid_in")
            m.d.sync += [x0r.eq(x0), y0r.eq(y0), z0r.eq(z0), vr.eq(vector),
                         valr.eq(in_valid)]
            x0, y0, z0, vector, in_valid = x0r, y0r, z0r, vr, valr

        # The first micro-rotations hold y as ``y ^ C``, complemented when the rotation it
        # is about to take is counter-clockwise (``c``): x's update then adds it as it is,
        # and y's update is always a subtraction; its result is complemented once (``e``),
        # one LUT per bit instead of one per bit of both shifted operands. The later ones
        # select both operands, which by then are shorter than y.
        split = p.complemented_iterations
        # Both polarities of each decision feed carry chains directly, where an inverter
        # would cost a LUT level. Each is read from its own copy of the sign (the bits
        # above a sign tap are all sign copies), so synthesis keeps two parallel LUTs
        # instead of a LUT and an inverter in series.
        ybit, zbit = p.sign_bits(0)
        yb2, zb2 = min(ybit + 1, iw - 1), min(zbit + 1, zw - 1)
        c, cw = Signal(name="ccw0"), Signal(name="cw0")
        m.d.comb += [c.eq(Mux(vector, y0[ybit - g], ~z0[zbit])),
                     cw.eq(Mux(vector, ~y0[yb2 - g], z0[zb2]))]
        yh = Signal(signed(iw - g), name="yh0")
        m.d.comb += yh.eq(y0 ^ c.replicate(iw - g))
        x, yw, z, vec, valid = x0, yh, z0, vector, in_valid
        lx = ly = g
        yws = p.y_widths
        # z = zh * 2**lz + z, zh frozen (:attr:`CordicPlan.z_splits`); the output's
        # rounding is added with the last micro-rotation's constant.
        zh, lz = None, zw
        splits = {k: (low, width) for k, low, width in p.z_splits}
        half = 1 << (p.z_guard - 1) if p.z_guard else 0

        def carry_into(zh, z, lz):
            # zh + (z >> lz): the accumulator's carry (-1, 0 or 1) into the frozen bits
            if zh is None:
                return Const(0, 0)
            s = Signal(len(zh))
            m.d.comb += s.eq(zh + z[lz:].as_signed())
            return s

        def angle(i, z, ccw, cw):
            a = p.atan_table[i]
            h = half if i == p.iterations - 1 else 0
            zn = Signal(signed(len(z)), name=f"z{i + 1}")
            m.d.comb += zn.eq(z + _select_bits(ccw, cw, h - a, h + a, len(z)))
            return zn

        def settle(i, w, low, c, cw, z, vec):
            # y before micro-rotation i from w = (y ^ C) of the one before, c its decision:
            # y ^ (next C) and the next decision (e = c ^ next c), or y if i == split.
            if i == split:
                y = Signal(signed(len(w)), name=f"y{i}")
                m.d.comb += y.eq(w ^ c.replicate(len(w)))
                return y, None, None
            yb, zb = p.sign_bits(i)
            yb2, zb2 = min(yb + 1, yws[i] - 1), min(zb + 1, zw - 1)
            cn, cwn = Signal(name=f"ccw{i}"), Signal(name=f"cw{i}")
            e = Signal(name=f"e{i}")
            yh = Signal(signed(len(w)), name=f"yh{i}")
            wb = w[yb - low] if yb >= low else c
            wb2 = w[yb2 - low] if yb2 >= low else c
            m.d.comb += [cn.eq(Mux(vec, wb ^ c, ~z[zb])),
                         cwn.eq(Mux(vec, wb2 ^ cw, z[zb2])),
                         e.eq(Mux(vec, wb, cw ^ z[zb])),
                         yh.eq(w ^ e.replicate(len(w)))]
            return yh, cn, cwn

        pending = None
        for stage in range(p.stages):
            for i in p.stage_iterations[stage]:
                if i in splits:
                    low, width = splits[i]
                    zhn = Signal(zw - low, name=f"zh{i}")
                    zl = Signal(signed(width), name=f"zl{i}")
                    m.d.comb += [zhn.eq(Cat(z[low:lz], carry_into(zh, z, lz))),
                                 zl.eq(z[:low])]
                    zh, z, lz = zhn, zl, low
                if i < split:
                    # x - d (y >> i) = x + ((y ^ C) >> i) + c; bits below ``mx`` are zero.
                    mx = min(lx, max(ly - i, 0))
                    xn = Signal(signed(iw - mx), name=f"x{i + 1}")
                    m.d.comb += xn.eq(_add_carry(part(x, lx, Const(0), mx, iw - mx),
                                                 part(yw, ly, c, i + mx, iw - mx),
                                                 c, iw - mx))
                    # y + d (x >> i) = (y ^ C - (x >> i)) ^ C; bits below ``my`` are c.
                    my = min(ly, max(lx - i, 0))
                    wy = yws[i + 1] - my
                    w = Signal(signed(wy), name=f"w{i + 1}")
                    m.d.comb += w.eq(part(yw, ly, c, my, wy) - part(x, lx, Const(0), i + my, wy))
                    zn = angle(i, z, c, cw)
                    lx, ly = mx, my
                    # The next form of y: complemented by the next decision, or y itself.
                    # After a stage's last micro-rotation this happens behind its register,
                    # so that no LUT follows the last carry chain.
                    pending = (i + 1, w, my, c, cw, zn)
                    yw = w
                    if i != p.stage_iterations[stage][-1]:
                        yw, c, cw = settle(*pending, vec)
                        pending = None
                else:
                    if lx or ly:
                        x = part(x, lx, Const(0), 0, iw)
                        yw = part(yw, ly, Const(0), 0, yws[i])
                        lx = ly = 0
                    ybit, zbit = p.sign_bits(i)
                    ccw = Signal(name=f"ccw{i}")
                    cw = Signal(name=f"cw{i}")
                    yb2, zb2 = min(ybit + 1, yws[i] - 1), min(zbit + 1, zw - 1)
                    m.d.comb += [ccw.eq(Mux(vec, yw[ybit], ~z[zbit])),
                                 cw.eq(Mux(vec, ~yw[yb2], z[zb2]))]
                    wy = yws[i + 1]
                    xn = Signal(signed(iw), name=f"x{i + 1}")
                    yn = Signal(signed(wy), name=f"y{i + 1}")
                    # One adder per word: a subtraction is the addition of the complement
                    # plus a carry in, so the direction only selects what feeds the adder.
                    ty, tx = part(yw, 0, None, i, iw), part(x, 0, None, i, wy)
                    m.d.comb += [
                        xn.eq(_add_carry(x, Mux(ccw, ~ty, ty), ccw, iw)),
                        yn.eq(_add_carry(part(yw, 0, None, 0, wy), Mux(ccw, tx, ~tx), cw, wy)),
                    ]
                    zn = angle(i, z, ccw, cw)
                    yw = yn
                x, z = xn, zn
            xr = Signal(signed(iw - lx), name=f"xr{stage}")
            yr = Signal(signed(len(yw)), name=f"yr{stage}")
            zr = Signal(signed(len(z)), name=f"zr{stage}")
            vr = Signal(name=f"vec{stage}")
            valr = Signal(name=f"valid{stage}")
            m.d.sync += [xr.eq(x), yr.eq(yw), zr.eq(z), vr.eq(vec), valr.eq(valid)]
            if c is not None:
                cr, cwr = Signal(name=f"ccw_r{stage}"), Signal(name=f"cw_r{stage}")
                m.d.sync += [cr.eq(c), cwr.eq(cw)]
                c, cw = cr, cwr
            if zh is not None:
                zhr = Signal(len(zh), name=f"zhr{stage}")
                m.d.sync += zhr.eq(zh)
                zh = zhr
            x, yw, z, vec, valid = xr, yr, zr, vr, valr
            if pending is not None:
                yw, c, cw = settle(pending[0], yw, ly, c, cw, z, vec)
                pending = None
        x = part(x, lx, Const(0), 0, iw)
        y = part(yw, ly, Const(0), 0, iw)

        # Angle out: rounded to nearest (half an output LSB is in), wraps at one turn.
        zo = Signal(signed(p.angle_bits))
        m.d.comb += zo.eq(Cat(z[:lz], carry_into(zh, z, lz))[p.z_guard:])

        if p.compensate_gain:
            half = 1 << (p.gain_shift - 1)
            m.d.sync += [
                self.out_x.eq((x * p.gain_constant + half) >> p.gain_shift),
                self.out_y.eq((y * p.gain_constant + half) >> p.gain_shift),
                self.out_z.eq(zo),
                self.out_valid.eq(valid),
            ]
        else:
            m.d.comb += [
                self.out_x.eq(x), self.out_y.eq(y), self.out_z.eq(zo),
                self.out_valid.eq(valid),
            ]
        return m


@dataclass(frozen=True)
class SqrtPlan:
    """Sizes of the digit-recurrence square root.

    Parameters
    ----------
    width : int
        Width of the root, 1 ... 64 bits; the radicand has ``2 * width`` bits.
    steps_per_cycle : int
        Result bits computed per clock, 1 ... ``width``.
    """

    width: int
    steps_per_cycle: int = 1

    def __post_init__(self):
        _check_int("width", self.width, 1, 64)
        _check_int("steps_per_cycle", self.steps_per_cycle, 1, self.width)

    @property
    def cycles(self):
        """Clock cycles of recurrence."""
        return -(-self.width // self.steps_per_cycle)

    @property
    def latency(self):
        """Cycles from ``start`` to ``done``."""
        return self.cycles + 1

    @property
    def error_bound(self):
        """``0 <= sqrt(radicand) - root < error_bound`` (root LSBs)."""
        return 1


class Sqrt(wiring.Component):
    """Iterative restoring square root: ``root = floor(sqrt(radicand))``, exact.

    Parameters
    ----------
    width, steps_per_cycle
        See :class:`SqrtPlan`.

    Members
    -------
    start : In(1)
        Sample ``radicand`` and begin. Ignored while ``busy``.
    radicand : In(unsigned(2 * width))
    busy : Out(1)
    done : Out(1)
        Pulse :attr:`latency` cycles after ``start``; ``root`` is then valid and held.
    root : Out(unsigned(width))
    """

    def __init__(self, *, width, steps_per_cycle=1):
        self._plan = SqrtPlan(width=width, steps_per_cycle=steps_per_cycle)
        super().__init__({
            "start": In(1),
            "radicand": In(unsigned(2 * width)),
            "busy": Out(1),
            "done": Out(1),
            "root": Out(unsigned(width)),
        })

    @property
    def plan(self):
        return self._plan

    @property
    def latency(self):
        return self._plan.latency

    @property
    def error_bound(self):
        return self._plan.error_bound

    def elaborate(self, platform):
        m = Module()
        p = self._plan
        w, k = p.width, p.steps_per_cycle
        pad = p.cycles * k - w           # leading zero digit pairs so every cycle does k steps
        total = 2 * (w + pad)
        bits = Signal(total)             # radicand digits still to bring down, MSB first
        rem = Signal(w + 3)
        root = Signal(w + pad)
        count = Signal(range(p.cycles + 1))

        m.d.sync += self.done.eq(0)
        with m.If(self.busy):
            r, q, b = rem, root, bits
            for step in range(k):
                cur = Signal(w + 3, name=f"cur{step}")
                trial = Signal(w + 3, name=f"trial{step}")
                diff = Signal(signed(w + 4), name=f"diff{step}")
                fits = Signal(name=f"fits{step}")
                rn = Signal(w + 3, name=f"rem{step}")
                qn = Signal(w + pad, name=f"root{step}")
                # One subtraction decides and restores: the trial fits when the difference
                # is non-negative (its sign bit), no separate comparator chain.
                m.d.comb += [
                    cur.eq(Cat(b[total - 2:total], r)),
                    trial.eq(Cat(Const(1, 2), q)),
                    diff.eq(cur - trial),
                    fits.eq(~diff[-1]),
                    rn.eq(Mux(fits, diff, cur)),
                    qn.eq(Cat(fits, q)),
                ]
                r, q, b = rn, qn, (b << 2)[:total]
            m.d.sync += [rem.eq(r), root.eq(q), bits.eq(b), count.eq(count - 1)]
            with m.If(count == 1):
                m.d.sync += [self.busy.eq(0), self.done.eq(1), self.root.eq(q[:w])]
        with m.Elif(self.start):
            m.d.sync += [bits.eq(self.radicand), rem.eq(0), root.eq(0),
                         count.eq(p.cycles), self.busy.eq(1)]
        return m
