"""Inverse kinematics unit: Cartesian target -> joint targets in encoder counts.

One fully pipelined :class:`hdl.cordic.Cordic` is shared by four vectoring operations and
one rotation, issued on a static schedule; a digit-recurrence :class:`hdl.cordic.Sqrt` and
a few exact multiplications do the rest. No division and no ``arccos``: the elbow triangle
is solved as two angles of the same ``(C, S)`` pair,

    C = D**2 - a**2 - b**2 = 2ab cos(elbow),    S = sqrt((2ab)**2 - C**2) = 2ab |sin(elbow)|,
    elbow    = atan2(e S, C),
    shoulder = phi - atan2(-e S, C + 2 a**2),     phi = atan2(v, u) of the wrist point,

with ``e = +/-1`` the elbow configuration. ``S**2 = (2ab - C)(2ab + C) = (2ab)**2 - C**2``
is formed exactly, so the out-of-reach test (a negative factor, ``|C| > 2ab``) is exact for
the rounded ``C``.

RV-M1 (x, y, z, pitch, roll -> J1..J5), joint conventions of :mod:`description.robot`::

    J1 = atan2(y, x),  K r = |CORDIC(x, y)|
    K (Lt cos p, Lt sin p) = CORDIC-rotate((Lt, 0), p)          (Lt: wrist axis to tool)
    u = K r - K Lt cos p,  v = K (z - h) - K Lt sin p           (h: shoulder height)
    a, b = upper arm, forearm;  J3 = atan2(e S, C),  J2 = phi + atan2(e S, C + 2a**2)
    J4 = J2 - J3 - pitch,  J5 = roll

Everything after the first CORDIC pass is in lengths scaled by the CORDIC gain ``K``
(``z - h`` is multiplied by a constant ``K``); the angles do not depend on the scale and
the constants are scaled by ``K**2`` at elaboration, so the gain is never removed.

SCARA (x, y, z, yaw -> J1..J4): the same elbow triangle on ``(x, y)`` with ``K = 1``,
``J2 = atan2(e S, C)``, ``J1 = phi + atan2(-e S, C + 2a**2)``, ``J3 = base - tool - z``
(prismatic, positive down), ``J4 = J1 + J2 - yaw``.

Formats (the register interface carries them unchanged):

* lengths: :data:`LENGTH_FORMAT` = Q15.16 mm, 32-bit signed (1/65536 mm);
* angles: 32-bit binary angle, :data:`ANGLE_IO_BITS`: one turn = ``2**32``, so
  ``deg = raw * 360 / 2**32``; the unit computes with ``angle_bits`` of them (rounded to
  nearest on the way in; the RV-M1 pitch rotates the tool vector at the CORDIC's finer
  internal resolution) and pads the outputs back to 32 bits;
* joint outputs: ``counts`` (signed 32, encoder counts of each axis: joint angle x gear
  ratio x counts per motor revolution, rounded to nearest) and ``position`` (signed 32:
  revolute joints in 32-bit BAM, prismatic joints in Q15.16 mm).

Flags (valid with ``done``): ``out_of_reach`` -- the target is beyond the arm's reach, inside
its dead zone, or (RV-M1) within :attr:`description.robot.Robot.axis_clearance` of the J1
axis; ``joint_limit`` -- one bit per joint outside its range. When ``out_of_reach`` is set
the joint outputs are meaningless (the square root is fed zero), never a silent answer.

Timing: ``done`` comes :attr:`IK.latency` cycles after ``start`` (41 for the RV-M1, 29
for the SCARA with the defaults: 820 ns / 580 ns at 50 MHz); ``busy`` falls with ``done``,
so the next ``start`` is accepted in the ``done`` cycle. Predicted accuracy: :meth:`IKPlan.joint_error_bound`.

The arithmetic is modelled bit for bit by :mod:`hdl.models.ik`, which reads the
constants from :class:`IKPlan`.
"""

import math
from dataclasses import dataclass

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from description.formats import ANGLE_IO_BITS, COUNTS_WIDTH, LENGTH_FORMAT
from description.robot import POSE_NAMES, load_robot

from .cordic import Cordic, CordicMode, CordicPlan, Sqrt, SqrtPlan, _add_carry


__all__ = ["LENGTH_FORMAT", "ANGLE_IO_BITS", "DEFAULT_ANGLE_BITS", "DEFAULT_ITERATIONS_PER_CYCLE",
           "DEFAULT_SQRT_STEPS_PER_CYCLE", "IKPlan", "IK", "ik_signature"]

#: Internal angle precision (BAM bits) of the IK unit. Near the RV-M1's stretched arm the
#: elbow's error grows as 1/sin(elbow) times the wrist point's rounding, which the tool
#: vector's rotation by the pitch sets: 26 bits keep the joints within 0.001 deg on all but
#: a few poses in 10**5 (elbow < 0.015 deg) in 41 cycles; 24 bits take 38 cycles and about
#: 450 ALUTs less, with ten times as many such poses (elbow up to 0.13 deg).
DEFAULT_ANGLE_BITS = 26

#: CORDIC micro-rotations and square-root digits per clock of the 50 MHz build (seed
#: 003's clock: 41 cycles for the RV-M1). The 100 MHz build
#: (:meth:`description.plan.ClockPlan.ik_defaults`) takes fewer and ``pipelined``.
DEFAULT_ITERATIONS_PER_CYCLE = 3
DEFAULT_SQRT_STEPS_PER_CYCLE = 3

#: Resolution of the elbow-triangle quantities C and S relative to ``2ab``, in bits beyond
#: ``angle_bits``: C's rounding then moves the elbow angle by at most
#: ``2**-(angle_bits + C_MARGIN_BITS) / sin(elbow)`` rad.
C_MARGIN_BITS = 4
#: Fraction bits (of mm) kept of the wrist point before it is squared: the truncation
#: moves D by < 2**-SQUARE_FRAC_BITS mm.
SQUARE_FRAC_BITS = 24
#: RV-M1: the CORDIC keeps its full angle precision for vectors at least this long (mm);
#: closer to the J1 axis the J1 error grows as this radius over the tool point's, to
#: 16 times the full-precision term at the 1 mm axis clearance. It sets the CORDIC's
#: guard bits, and with them the wrist point's resolution (2**-(16 + guard) mm).
FULL_PRECISION_RADIUS = 16.0


#: Widest signed multiplier input of a DSP block (Cyclone V: 27 x 27). Wider products are
#: built from parts that fit it (:func:`_square`, :func:`_times_const`).
DSP_WIDTH = 27


def _round_shift(value, shift):
    """``value / 2**shift`` rounded to nearest, ties up (:attr:`hdl.fixed.Rounding.NEAREST`).

    Computed as ``((value >> (shift - 1)) + 1) >> 1``, the same number as adding half an
    LSB first, with an adder only as wide as the result.
    """
    if shift == 0:
        return value
    return ((value >> (shift - 1)) + 1) >> 1


def _minus_round_shift(a, value, shift, width):
    """``a - _round_shift(value, shift)`` in ``width`` bits (wrapping) as one carry chain.

    The rounded value is ``(value >> shift) + value[shift - 1]``; that bit rides in on an
    extra low bit of the subtrahend, so the rounding needs no adder of its own.
    """
    if shift == 0:
        return (a - value)[:width]
    return (Cat(Const(0, 1), a) - Cat(value[shift - 1], value[shift:]))[1:width + 1]


def _bits(maxabs):
    """Signed width holding every integer of magnitude <= ``maxabs``."""
    return int(math.ceil(maxabs)).bit_length() + 1


def _below(v, c):
    """``v < c`` for a signed value and an integer constant, as a chain of gates.

    Compared from the lowest bit up (``v < c`` so far, unless this bit decides), the test
    is a chain that a 6-input LUT advances by five bits; the comparison operator would
    be a carry chain as long as ``v``.
    """
    n = len(v)
    c += 1 << (n - 1)                   # compare v + 2**(n-1) unsigned: flip the sign bit
    if c <= 0:
        return Const(0)
    if c >= 1 << n:
        return Const(1)
    u = Cat(v[:n - 1], ~v[n - 1])
    less = Const(0)
    for i in range(n):
        less = (~u[i] | less) if (c >> i) & 1 else (~u[i] & less)
    return less


#: Bits of an unsigned limb of a pipelined product: it takes an 18-bit signed multiplier
#: input (ECP5 MULT18X18D) as it is.
LIMB_BITS = 17


def _limb_ranges(width, signed_top):
    """``(lo, hi)`` bit ranges of the limbs of a ``width``-bit word: unsigned
    :data:`LIMB_BITS`-bit limbs, and, for a signed word, a top limb of up to 18 bits."""
    top = LIMB_BITS + 1 if signed_top else LIMB_BITS
    n = 1 if width <= top else 1 + -(-(width - top) // LIMB_BITS)
    return [(LIMB_BITS * i, width if i == n - 1 else LIMB_BITS * (i + 1)) for i in range(n)]


def product_stages(width, const):
    """Registers of :func:`_pipelined_product` of a ``width``-bit signed word and a positive
    constant: the partial products, then one per level of the adder tree."""
    n = len(_limb_ranges(width, True)) * len(_const_limbs(const))
    return 1 + (n - 1).bit_length()


def _const_limbs(const):
    """``(lo, value)`` of the non-zero :data:`LIMB_BITS`-bit limbs of a positive constant."""
    limbs = []
    for lo, hi in _limb_ranges(const.bit_length(), False):
        c = (const >> lo) & ((1 << (hi - lo)) - 1)
        if c:
            limbs.append((lo, c))
    return limbs


def _pipelined_product(m, v, const, name):
    """``v * const`` (``v`` signed, ``const`` a positive integer), exact, from one multiplier
    per pair of limbs; every partial product is registered, then summed pairwise, one
    register per level, so that each stage is one multiplier or one carry chain. The
    result is :func:`product_stages` cycles late and is computed every cycle."""
    terms = []
    for i, (lo, hi) in enumerate(_limb_ranges(len(v), True)):
        part = v[lo:hi].as_signed() if hi == len(v) else v[lo:hi]
        for j, (clo, c) in enumerate(_const_limbs(const)):
            expr = part * c
            r = Signal(expr.shape(), name=f"{name}_p{i}{j}")
            m.d.sync += r.eq(expr)
            terms.append((lo + clo, r))
    return _tree_sum(m, terms, name)


def square_stages(width):
    """Registers of the pipelined :func:`_square` of a ``width``-bit signed word."""
    n = len(_limb_ranges(width, True))
    return 1 + (n * (n + 1) // 2 - 1).bit_length()


def _pipelined_square(m, v, name):
    """``v * v``, exact, from the products of pairs of limbs (each cross product once, doubled
    by its shift), registered and summed pairwise like :func:`_pipelined_product`;
    :func:`square_stages` cycles late."""
    limbs = []
    for lo, hi in _limb_ranges(len(v), True):
        limbs.append((lo, v[lo:hi].as_signed() if hi == len(v) else v[lo:hi]))
    terms = []
    for i, (lo_i, a) in enumerate(limbs):
        for j, (lo_j, b) in enumerate(limbs[i:], start=i):
            expr = a * b
            r = Signal(expr.shape(), name=f"{name}_p{i}{j}")
            m.d.sync += r.eq(expr)
            terms.append((lo_i + lo_j + (i != j), r))
    return _tree_sum(m, terms, name)


def _tree_sum(m, terms, name):
    """The sum of ``(shift, signal)`` terms, ``signal * 2**shift``, added pairwise with one
    register per level."""
    level = 0
    while len(terms) > 1:
        terms.sort(key=lambda t: t[0])
        paired = []
        for k in range(0, len(terms) - 1, 2):
            (sa, a), (sb, b) = terms[k], terms[k + 1]
            expr = a + (b << (sb - sa))
            r = Signal(expr.shape(), name=f"{name}_s{level}_{k // 2}")
            m.d.sync += r.eq(expr)
            paired.append((sa, r))
        if len(terms) % 2:
            sa, a = terms[-1]
            r = Signal(a.shape(), name=f"{name}_s{level}_{len(terms) // 2}")
            m.d.sync += r.eq(a)
            paired.append((sa, r))
        terms, level = paired, level + 1
    shift, value = terms[0]
    return value << shift


def _times_const(m, v, const, shift, name, domain="comb"):
    """``(v * const) >> shift`` for a positive constant wider than a DSP input. With
    ``domain="sync"`` it is :func:`product_stages` cycles late
    (:func:`_pipelined_product`).

    The constant's trailing zeros (up to ``shift``) are dropped and the rest split as
    ``ch 2**s + cl`` with ``cl`` filling an unsigned DSP input: two products, and the
    adder that joins them starts at bit ``s``.
    """
    zeros = min((const & -const).bit_length() - 1, shift)
    const, shift = const >> zeros, shift - zeros
    if domain == "sync":
        return _pipelined_product(m, v, const, name) >> shift
    split = DSP_WIDTH - 1
    if const >> split == 0:
        return (v * const) >> shift
    low = Signal(signed(len(v) + split + 1), name=f"{name}_lo")
    high = Signal(signed(len(v) + const.bit_length() - split + 1), name=f"{name}_hi")
    m.d.comb += [low.eq(v * (const & ((1 << split) - 1))), high.eq(v * (const >> split))]
    return (Cat(low[:split], (low >> split) + high).as_signed()) >> shift


def _square(m, v, name, domain="comb"):
    """``v * v`` (unsigned) from three partial products of the halves of ``v``. With
    ``domain="sync"`` it is :func:`square_stages` cycles late (:func:`_pipelined_square`).

    With ``v = h 2**k + l`` (``l`` the unsigned low half, one bit shorter so that it
    takes an 18-bit signed multiplier input as it is), ``v**2 = h**2 2**2k +
    h l 2**(k+1) + l**2``: one multiplier fewer than a general product of two words. The
    low product meets only the low bits of the cross product, and the adders start where
    their operands do: the sum's carry into the high half is the one bit that the high
    sum takes in.
    """
    if domain == "sync":
        return _pipelined_square(m, v, name)
    n = len(v)
    if n <= DSP_WIDTH:
        return v * v
    k = (n - 1) // 2
    h, l = v[k:].as_signed(), v[:k]
    hh = Signal(2 * (n - k), name=f"{name}_hh")
    hl = Signal(signed(n + 1), name=f"{name}_hl")
    ll = Signal(2 * k, name=f"{name}_ll")
    low = Signal(k, name=f"{name}_lo")        # bits k+1 ... 2k of the square, and a carry
    cross = Signal(signed(2 * (n - k)), name=f"{name}_cross")
    m.d.comb += [
        hh.eq(h * h),
        hl.eq(h * l),
        ll.eq(l * l),
        low.eq(ll[k + 1:] + hl[:k - 1]),
        cross.eq(hl >> (k - 1)),
    ]
    high = _add_carry(hh.as_signed(), cross, low[k - 1], 2 * (n - k))
    return Cat(ll[:k + 1], low[:k - 1], high)


@dataclass(frozen=True)
class IKJoint:
    """Constants of one joint's output stage (raw integers)."""

    revolute: bool
    #: Limits in the joint's internal unit (``angle_bits`` BAM, or LENGTH_FORMAT raw).
    lo: int
    hi: int
    #: counts = round(position * counts_mul / 2**counts_shift)
    counts_mul: int
    counts_shift: int


class IKPlan:
    """Every constant and format of the IK unit, computed from the robot description.

    Parameters
    ----------
    robot : description.robot.Robot
    angle_bits : int
        Internal angle precision (BAM bits), 16 ... 30.
    iterations_per_cycle : int
        CORDIC micro-rotations per pipeline stage, 1 ... 8.
    sqrt_steps_per_cycle : int
        Square-root digits per clock, 1 ... 8.
    pipelined : bool
        Register stages for a faster clock (the 100 MHz build), each a cycle more of
        latency where it is on the schedule's path: the CORDIC's pre-rotation
        (:attr:`hdl.cordic.CordicPlan.pre_register`), the DSP partial products of the
        squares, of ``K (z - h)`` and of the counts (:func:`product_stages`), and the root
        signed by the elbow. The arithmetic is the same.
    """

    def __init__(self, robot, *, angle_bits=DEFAULT_ANGLE_BITS,
                 iterations_per_cycle=DEFAULT_ITERATIONS_PER_CYCLE,
                 sqrt_steps_per_cycle=DEFAULT_SQRT_STEPS_PER_CYCLE, pipelined=False):
        if getattr(robot, "kinematics", None) not in ("rvm1", "scara"):
            raise ValueError(f"robot must be a Robot with rvm1 or scara kinematics, "
                             f"not {robot!r}")
        if isinstance(angle_bits, bool) or not isinstance(angle_bits, int) \
                or not 16 <= angle_bits <= 30:
            raise ValueError(f"angle_bits must be an integer in [16, 30], not {angle_bits!r}")
        for name, v in (("iterations_per_cycle", iterations_per_cycle),
                        ("sqrt_steps_per_cycle", sqrt_steps_per_cycle)):
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 8:
                raise ValueError(f"{name} must be an integer in [1, 8], not {v!r}")
        self.robot = robot
        self.pipelined = bool(pipelined)
        self.kinematics = robot.kinematics
        self.angle_bits = angle_bits
        self.dof = robot.dof
        f = LENGTH_FORMAT.frac_bits
        mm = lambda metres: metres * 1e3
        raw = lambda metres: round(mm(metres) * 2 ** f)

        if self.kinematics == "rvm1":
            a, b = mm(robot.length("upper_arm")), mm(robot.length("forearm"))
            self.tool_mm = mm(robot.tool_length)
            self.tool_raw = raw(robot.tool_length)
            self.height_raw = raw(robot.length("shoulder_height"))
            reach = a + b + mm(robot.tool_length)
            min_magnitude = math.floor(FULL_PRECISION_RADIUS * 2 ** f)
        else:
            a, b = mm(robot.length("link1")), mm(robot.length("link2"))
            self.z_offset_raw = raw(robot.length("base_height") - robot.tool_length)
            reach = a + b
            min_magnitude = math.floor(abs(a - b) * 2 ** f)
        self.links = (a, b)
        self.reach_raw = math.ceil(reach * 2 ** f)
        int_bits = math.ceil(math.log2(reach + 1))
        self.xy_width = int_bits + f + 1
        request = dict(xy_width=self.xy_width, angle_bits=angle_bits,
                       min_magnitude=min_magnitude, iterations_per_cycle=iterations_per_cycle,
                       compensate_gain=False, pre_register=self.pipelined)
        # The tool vector is rotated by the pitch at the CORDIC's full internal angle
        # resolution: rounding the pitch to angle_bits would move the wrist point by
        # Lt * LSB / 2, which the elbow triangle amplifies near the stretched arm.
        # The only rotation is the RV-M1's tool vector (Lt, 0); the SCARA only vectors.
        self.cordic = CordicPlan(**request,
                                 z_in_frac_bits=CordicPlan(**request).z_guard,
                                 rotate_magnitude=self.tool_raw if robot.kinematics == "rvm1"
                                 else 0)
        g = self.cordic.xy_guard
        k = self.cordic.gain if self.kinematics == "rvm1" else 1.0
        self.scale = k
        # Wrist-point frac bits: CORDIC outputs carry f + g; the squares use at most
        # SQUARE_FRAC_BITS of them.
        self.wrist_frac = f + g if self.kinematics == "rvm1" else f
        self.square_shift = max(0, self.wrist_frac - SQUARE_FRAC_BITS)
        sq_frac = self.wrist_frac - self.square_shift
        # Fraction bits of C and S (mm**2, K**2-scaled), from the requested precision.
        self.c_frac_bits = max(0, math.ceil(angle_bits + C_MARGIN_BITS
                                            - math.log2(k * k * 2 * a * b)))
        self.c_shift = 2 * sq_frac - self.c_frac_bits
        if self.c_shift < 0:
            raise ValueError("the wrist point has fewer fraction bits than C needs")
        cscale = 2 ** self.c_frac_bits
        self.c_offset = round(k * k * (a * a + b * b) * cscale)
        self.two_ab = round(k * k * 2 * a * b * cscale)
        self.two_aa = round(k * k * 2 * a * a * cscale)
        # The arm CORDIC inputs (C, S) and (C + 2a^2, S) are shifted to fit xy_width.
        largest = k * k * 2 * a * (a + b) * cscale
        self.arm_shift = max(0, math.ceil(math.log2(largest + 1)) - (self.xy_width - 1))
        self.sqrt = SqrtPlan(width=self.two_ab.bit_length() + 1,
                             steps_per_cycle=sqrt_steps_per_cycle)
        if self.kinematics == "rvm1":
            # K (z - h) to within half an LSB for every |z - h| < 2**(xy_width - 1).
            self.k_shift = self.xy_width + g
            self.k_const = round(k * 2 ** self.k_shift)
            # K r below K * AXIS_CLEARANCE (in CORDIC output units) is too near the J1 axis.
            self.axis_raw = math.ceil(k * mm(robot.axis_clearance) * 2 ** (f + g))
            # u, v of the wrist reach at most K (a + b) when reachable: fit them in xy_width.
            self.wrist_cordic_shift = max(
                0, math.ceil(math.log2(k * (a + b) * 2 ** (f + g) + 1)) - (self.xy_width - 1))

        # Widths of the intermediate words. Inputs beyond the coarse reach are replaced by
        # a harmless pose when they are sampled (and flagged), so these bounds always hold.
        # The coarse reach test passes what the CORDIC's input words can hold.
        self.coarse_raw = 1 << (self.xy_width - 1)
        r = self.coarse_raw
        slack = math.ceil(self.cordic.xy_error) + 2
        if self.kinematics == "rvm1":
            rk = k * math.sqrt(2) * r * 2 ** g + slack
            tool = k * self.tool_raw * 2 ** g + slack
            zk = k * r * 2 ** g + 2
            self.rk_width = _bits(rk)
            self.zk_width = _bits(zk)
            self.u_width = _bits(rk + tool)
            self.v_width = _bits(zk + tool)
            su, sv = (rk + tool) / 2 ** self.square_shift, (zk + tool) / 2 ** self.square_shift
        else:
            su = sv = r
        total = math.ceil(su) ** 2 + math.ceil(sv) ** 2
        self.sum_width = _bits(max(su, sv) ** 2 / 2 ** self.c_shift) - 1   # unsigned
        c_max = max(total >> self.c_shift, self.c_offset)
        self.c_width = _bits(c_max)

        joints = []
        turn = 2 ** angle_bits
        for j in robot.joints:
            if j.kind == "revolute":
                lo = math.ceil(j.position_min / (2 * math.pi) * turn)
                hi = math.floor(j.position_max / (2 * math.pi) * turn)
                lo, hi = max(lo, -turn // 2), min(hi, turn // 2 - 1)
                per_unit = j.encoder_counts_per_rev * j.gear_ratio    # counts per turn
                base_shift = angle_bits
            else:
                lo = math.ceil(mm(j.position_min) * 2 ** f)
                hi = math.floor(mm(j.position_max) * 2 ** f)
                per_unit = j.encoder_counts_per_rev / mm(j.screw_lead)   # counts per mm
                base_shift = f
            extra = 0 if float(per_unit).is_integer() else 24
            joints.append(IKJoint(revolute=j.kind == "revolute", lo=lo, hi=hi,
                                  counts_mul=round(per_unit * 2 ** extra),
                                  counts_shift=base_shift + extra))
        self.joints = tuple(joints)
        self._schedule()

    def _schedule(self):
        """Cycle (after ``start``) of every step; the first busy cycle is 1."""
        lc, ls = self.cordic.latency, self.sqrt.latency
        s = {}
        if self.kinematics == "rvm1":
            s["v_base"] = 1            # (x, y) -> J1, K r
            s["r_tool"] = 2            # (Lt, 0) rotated by pitch
            s["wrist"] = s["r_tool"] + lc
            s["v_wrist"] = s["wrist"] + 1
            s["square"] = s["wrist"] + 1
            s["phi"] = s["v_wrist"] + lc
        else:
            s["v_base"] = 1            # (x, y) -> phi
            s["square"] = 1
            s["phi"] = s["v_base"] + lc
        # A square is registered square_stages + 1 cycles after its operand.
        s["c"] = s["square"] + max(self.square_stages) + 1
        s["factors"] = s["c"] + 1
        s["sqrt"] = s["c"] + 1 + self.c_square_stages + 1     # C**2, from C set at "c"
        # Pipelined, the root is registered (signed by the elbow) after the recurrence.
        s["v_elbow"] = s["sqrt"] + ls + int(self.pipelined)
        s["v_shoulder"] = max(s["v_elbow"] + 1, s["phi"] + 1)
        s["elbow"] = s["v_elbow"] + lc
        s["shoulder"] = s["v_shoulder"] + lc
        # The counts are registered behind their products, from the joint angles final
        # the cycle after "shoulder".
        s["counts"] = s["shoulder"] + 1 + self.counts_stages
        self.schedule = s

    @property
    def zk_stages(self):
        """Cycles of ``K (z - h)``'s product (RV-M1; 0 unless :attr:`pipelined`)."""
        if not self.pipelined or self.kinematics != "rvm1":
            return 0
        g = self.cordic.xy_guard
        zeros = min((self.k_const & -self.k_const).bit_length() - 1, self.k_shift - g)
        return product_stages(self.xy_width, self.k_const >> zeros)

    @property
    def counts_stages(self):
        """Cycles of the counts' products (0 unless :attr:`pipelined`)."""
        if not self.pipelined:
            return 0
        return max(product_stages(self.angle_bits if j.revolute else LENGTH_FORMAT.width + 2,
                                  j.counts_mul) for j in self.joints)

    @property
    def square_widths(self):
        """Widths of the wrist point's words that are squared (u, v; SCARA x, y)."""
        if self.kinematics == "rvm1":
            return (self.u_width - self.square_shift, self.v_width - self.square_shift)
        return (self.xy_width, self.xy_width)

    @property
    def square_stages(self):
        """Cycles of the wrist point's squares (0 unless :attr:`pipelined`)."""
        return tuple(square_stages(w) if self.pipelined else 0 for w in self.square_widths)

    @property
    def c_square_stages(self):
        """Cycles of C's square (0 unless :attr:`pipelined`)."""
        return square_stages(self.sqrt.width) if self.pipelined else 0

    @property
    def parameters(self):
        """The construction parameters (Verilog headers, reports)."""
        return {"robot": self.robot.name, "angle_bits": self.angle_bits,
                "iterations_per_cycle": self.cordic.iterations_per_cycle,
                "sqrt_steps_per_cycle": self.sqrt.steps_per_cycle,
                "pipelined": self.pipelined}

    @property
    def latency(self):
        """Cycles from the ``start`` cycle to the ``done`` cycle."""
        return self.schedule["counts"] + 1

    @property
    def cordic_error(self):
        """Angle error bound of one CORDIC pass at its smallest magnitude, rad."""
        return self.cordic.angle_error_bound()

    @property
    def angle_error_bound(self):
        """Predicted bound on a joint angle's error from the angle arithmetic, rad.

        The worst joint sums three CORDIC passes (RV-M1 J4 = J2 - J3 - pitch, J2 carrying
        the wrist angle): three pass errors plus the input angle's rounding. It excludes
        the error propagated from the wrist point's rounding, which grows near the
        stretched-arm singularity as ``1 / sin(elbow)``.
        """
        return 3 * self.cordic_error + self.cordic.angle_lsb / 2

    @property
    def wrist_error(self):
        """Predicted bound on the error of the wrist distance ``D`` the triangle sees, mm.

        RV-M1: the pitch's rounding to the CORDIC's z input and the rotation's angle
        error turn the tool vector (``Lt`` long), plus the CORDIC ``(x, y)`` rounding of ``K r``
        and of the tool vector, the truncation before squaring and the rounding of ``C``.
        SCARA: only the rounding of ``C`` (the wrist point is the input).
        """
        a, b = self.links
        cp = self.cordic
        err = 2.0 * 2.0 ** -self.c_frac_bits / (2 * abs(a - b) * self.scale ** 2)
        if self.kinematics == "rvm1":
            unit = 2.0 ** -(LENGTH_FORMAT.frac_bits + cp.xy_guard)
            turn = (cp.angle_lsb / 2 ** cp.z_in_frac_bits / 2 + cp.residual_angle
                    + cp.table_error)
            err += self.tool_mm * turn + 2 * cp.xy_error * unit + unit
            err += math.sqrt(2) * 2.0 ** -(self.wrist_frac - self.square_shift) / self.scale
        return err

    def joint_error_bound(self, elbow_angle):
        """Predicted bound on every joint's angle error for a solution, rad.

        Parameters
        ----------
        elbow_angle : float or ndarray
            The solution's elbow joint (RV-M1 J3, SCARA J2), rad.

        The angle arithmetic's bound plus the wrist error propagated through the elbow
        triangle, ``d(elbow)/dD = D / (a b sin(elbow))``, counted twice (the shoulder sees
        the same triangle and RV-M1 J4 sums both).
        """
        import numpy as np
        a, b = self.links
        return self.angle_error_bound + 2 * (a + b) * self.wrist_error / (
            a * b * np.abs(np.sin(elbow_angle)))


def ik_signature(plan):
    """The ports of an IK unit built from ``plan`` (an :class:`IKPlan`), as a signature: the
    IC's shell for a split co-simulation flips it without building the unit."""
    p = plan
    ports = {
        "start": In(1),
        "x": In(LENGTH_FORMAT.shape),
        "y": In(LENGTH_FORMAT.shape),
        "z": In(LENGTH_FORMAT.shape),
        "elbow": In(1),
        "busy": Out(1),
        "done": Out(1),
        "counts": Out(data.ArrayLayout(signed(COUNTS_WIDTH), p.dof)),
        "position": Out(data.ArrayLayout(signed(32), p.dof)),
        "out_of_reach": Out(1),
        "joint_limit": Out(p.dof),
    }
    # The tool angles of the pose, after x, y, z.
    for name in POSE_NAMES[p.kinematics][3:]:
        ports[name] = In(signed(ANGLE_IO_BITS))
    return wiring.Signature(ports)


class IK(wiring.Component):
    """Inverse kinematics unit with a start/busy/done handshake.

    Parameters
    ----------
    robot : description.robot.Robot or str
        The robot description, or the name of a built-in one (``"rvm1"``, ``"scara"``).
    angle_bits, iterations_per_cycle, sqrt_steps_per_cycle
        See :class:`IKPlan`.

    Members
    -------
    start : In(1)
        Sample the inputs and begin (ignored while ``busy``).
    x, y, z : In(signed(32))
        Tool point, mm in :data:`LENGTH_FORMAT` (Q15.16).
    pitch, roll : In(signed(32))
        RV-M1 only: tool pitch from the horizontal (positive up) and tool roll, 32-bit BAM.
    yaw : In(signed(32))
        SCARA only: tool yaw, 32-bit BAM.
    elbow : In(1)
        0: elbow joint (RV-M1 J3, SCARA J2) positive; 1: negative.
    busy : Out(1)
    done : Out(1)
        One-cycle pulse :attr:`latency` cycles after ``start``; the outputs and flags change
        only then and are held until the next ``done``.
    counts : Out(ArrayLayout(signed(32), dof))
        Joint targets in encoder counts.
    position : Out(ArrayLayout(signed(32), dof))
        Joint positions: 32-bit BAM (revolute) or Q15.16 mm (prismatic).
    out_of_reach : Out(1)
    joint_limit : Out(dof)
        Bit ``i``: joint ``i`` is outside its range.
    """

    def __init__(self, robot, *, angle_bits=DEFAULT_ANGLE_BITS,
                 iterations_per_cycle=DEFAULT_ITERATIONS_PER_CYCLE,
                 sqrt_steps_per_cycle=DEFAULT_SQRT_STEPS_PER_CYCLE, pipelined=False):
        if isinstance(robot, str):
            robot = load_robot(robot)
        self._plan = IKPlan(robot, angle_bits=angle_bits,
                            iterations_per_cycle=iterations_per_cycle,
                            sqrt_steps_per_cycle=sqrt_steps_per_cycle, pipelined=pipelined)
        super().__init__(ik_signature(self._plan))

    @property
    def plan(self):
        """The :class:`IKPlan` with every constant."""
        return self._plan

    @property
    def latency(self):
        return self._plan.latency

    @property
    def angle_error_bound(self):
        return self._plan.angle_error_bound

    def elaborate(self, platform):
        m = Module()
        p = self._plan
        s = p.schedule
        dom = "sync" if p.pipelined else "comb"    # where the products' partials are held
        ab = p.angle_bits
        cp = p.cordic
        xw = p.xy_width
        m.submodules.cordic = cordic = Cordic(
            xy_width=xw, angle_bits=ab, min_magnitude=cp.min_magnitude,
            iterations_per_cycle=cp.iterations_per_cycle, compensate_gain=False,
            z_in_frac_bits=cp.z_in_frac_bits, rotate_magnitude=cp.rotate_magnitude,
            pre_register=cp.pre_register)
        zf = cp.z_in_frac_bits
        m.submodules.sqrt = sqrt = Sqrt(width=p.sqrt.width,
                                        steps_per_cycle=p.sqrt.steps_per_cycle)

        t = Signal(range(p.latency + 1))
        x = Signal(signed(xw))
        y = Signal(signed(xw))
        z = Signal(signed(xw) if p.kinematics == "rvm1" else LENGTH_FORMAT.shape)
        ang = Signal(signed(ANGLE_IO_BITS))   # pitch (RV-M1) or yaw (SCARA), rounded at J4
        pitch_fine = Signal(signed(ab + zf))   # RV-M1: the pitch at the CORDIC's z input
        roll = Signal(signed(ab))
        elbow = Signal()
        far = Signal()

        def to_internal(v, extra=0):
            # 32-bit BAM -> (ab + extra)-bit BAM, nearest; wraps at one turn like the angle.
            return _round_shift(v, ANGLE_IO_BITS - ab - extra)[:ab + extra].as_signed()

        def fits(v):
            # v is representable in xw signed bits: its top bits are all sign copies.
            top = v[xw - 1:]
            return (top == 0) | (top == (1 << len(top)) - 1)

        with m.If(self.busy):
            m.d.sync += t.eq(t + 1)
        with m.Elif(self.start):
            if p.kinematics == "rvm1":
                z_in = Signal(signed(LENGTH_FORMAT.width + 1))
                m.d.comb += z_in.eq(self.z - p.height_raw)    # height above the shoulder
                beyond = ~fits(self.x) | ~fits(self.y) | ~fits(z_in)
                m.d.sync += [ang.eq(self.pitch), roll.eq(to_internal(self.roll)),
                             pitch_fine.eq(to_internal(self.pitch, zf))]
            else:
                z_in = self.z
                beyond = ~fits(self.x) | ~fits(self.y)
                m.d.sync += ang.eq(self.yaw)
            # A target beyond the coarse reach is flagged and replaced by a harmless one, so
            # no intermediate word ever needs more bits than the CORDIC's inputs give it.
            m.d.sync += [x.eq(Mux(beyond, 0, self.x)), y.eq(Mux(beyond, 0, self.y)),
                         z.eq(Mux(beyond, 0, z_in) if p.kinematics == "rvm1" else z_in),
                         far.eq(beyond), elbow.eq(self.elbow), t.eq(1), self.busy.eq(1)]
        m.d.sync += self.done.eq(0)

        xc, yc = x, y

        # -- CORDIC issue slots --------------------------------------------------------------
        def issue(mode, cx, cy, cz=0, fine=False):
            # z is an ab-bit angle unless ``fine`` (then already at the z input's resolution)
            m.d.comb += [cordic.in_valid.eq(1), cordic.mode.eq(mode), cordic.x.eq(cx),
                         cordic.y.eq(cy), cordic.z.eq(cz if fine else cz << zf)]

        def wrap_xy(v):
            return v[:xw].as_signed()

        c_reg = Signal(signed(p.c_width))
        two_ab, two_aa = p.two_ab, p.two_aa
        root = sqrt.root
        s_arm = Signal(signed(xw))
        m.d["sync" if p.pipelined else "comb"] += s_arm.eq(Mux(elbow, -(root >> p.arm_shift), root >> p.arm_shift))
        c_arm = wrap_xy(c_reg >> p.arm_shift)
        cb_reg = Signal(signed(p.c_width + 1))      # C + 2a^2, registered with the factors
        b_arm = wrap_xy(cb_reg >> p.arm_shift)
        phi = Signal(signed(ab))

        q = [Signal(signed(ab), name=f"q{i + 1}") for i in range(p.dof)]
        prism = Signal(signed(LENGTH_FORMAT.width + 2))   # SCARA J3, Q.16 mm

        def slot(name):
            # The issue slot's cycle; pipelined, a flag registered the cycle before (t's
            # next value is that step's), so no comparator is in front of the CORDIC's input
            # multiplexer.
            if not p.pipelined:
                return t == s[name]
            flag = Signal(name=f"at_{name}")
            m.d.sync += flag.eq(Mux(self.busy, t == s[name] - 1,
                                    self.start & (s[name] == 1)))
            return flag

        if p.pipelined and p.kinematics == "scara":
            # -e S, registered beside e S.
            s_arm_neg = Signal(signed(xw))
            m.d.sync += s_arm_neg.eq(Mux(elbow, root >> p.arm_shift, -(root >> p.arm_shift)))
        else:
            s_arm_neg = -s_arm

        with m.If(slot("v_base")):
            issue(CordicMode.VECTOR, xc, yc)
        if p.kinematics == "rvm1":
            with m.If(slot("r_tool")):
                issue(CordicMode.ROTATE, p.tool_raw, 0, pitch_fine, fine=True)
        # RV-M1: elbow = atan2(e S, C), shoulder = phi + atan2(e S, C + 2a^2);
        # SCARA: elbow = atan2(e S, C), shoulder = phi + atan2(-e S, C + 2a^2).
        with m.If(slot("v_elbow")):
            issue(CordicMode.VECTOR, c_arm, s_arm)
        with m.If(slot("v_shoulder")):
            issue(CordicMode.VECTOR, b_arm, s_arm if p.kinematics == "rvm1" else s_arm_neg, phi)

        # -- wrist point and its square ------------------------------------------------------
        if p.kinematics == "rvm1":
            g = cp.xy_guard
            zk = Signal(signed(p.zk_width))
            zk_next = _times_const(m, z, p.k_const, p.k_shift - g, "zk", domain=dom)
            with m.If(t == s["v_base"] + p.zk_stages):
                m.d.sync += zk.eq(zk_next)
            rk = Signal(signed(p.rk_width))
            with m.If(t == s["v_base"] + cp.latency):
                m.d.sync += [rk.eq(cordic.out_x), q[0].eq(cordic.out_z)]
            u = Signal(signed(p.u_width))
            v = Signal(signed(p.v_width))
            near_axis = Signal()
            with m.If(t == s["wrist"]):
                m.d.sync += [u.eq(rk - cordic.out_x), v.eq(zk - cordic.out_y),
                             near_axis.eq(_below(rk, p.axis_raw))]
            with m.If(slot("v_wrist")):
                issue(CordicMode.VECTOR, wrap_xy(u >> p.wrist_cordic_shift),
                      wrap_xy(v >> p.wrist_cordic_shift))
            su, sv = u[p.square_shift:].as_signed(), v[p.square_shift:].as_signed()
        else:
            near_axis = Const(0)
            su, sv = xc, yc
            with m.If(t == s["v_base"]):
                m.d.sync += prism.eq(p.z_offset_raw - z)

        # C = D**2 - a**2 - b**2 with each square floored to C's resolution first: the
        # adders are then as wide as C, not as the exact squares.
        # The squares (and C**2 below) are registered every cycle, read one step after
        # their operands settle: with no step of their own, synthesis does not share a
        # multiplier between them behind input multiplexers.
        sq_u = Signal(unsigned(p.sum_width))
        sq_v = Signal(unsigned(p.sum_width))
        m.d.sync += [sq_u.eq(_square(m, su, "su", dom)[p.c_shift:]),
                     sq_v.eq(_square(m, sv, "sv", dom)[p.c_shift:])]
        with m.If(t == s["c"]):
            m.d.sync += c_reg.eq(sq_u + sq_v - p.c_offset)
        # S**2 = (2ab - C)(2ab + C) = (2ab)**2 - C**2: one square instead of a product.
        # Both factors are non-negative (the arm reaches) exactly when |C| <= 2ab, that is
        # when C fits the square root's width and C**2 <= (2ab)**2.
        aw = p.sqrt.width
        c_fits = Signal()
        c_sq = Signal(2 * aw)
        top = c_reg[aw - 1:]
        m.d.sync += [c_fits.eq((top == 0) | (top == (1 << len(top)) - 1)),
                     c_sq.eq(_square(m, c_reg[:aw].as_signed(), "c", dom))]
        with m.If(t == s["factors"]):
            m.d.sync += cb_reg.eq(c_reg + two_aa)
        s_sq = Signal(signed(2 * aw))
        m.d.comb += s_sq.eq(two_ab * two_ab - c_sq)
        arm_ok = Signal()
        with m.If(t == s["sqrt"]):
            m.d.sync += arm_ok.eq(c_fits & ~s_sq[-1])
            m.d.comb += [sqrt.start.eq(1),
                         sqrt.radicand.eq(Mux(c_fits & ~s_sq[-1], s_sq, 0))]
        with m.If(t == s["phi"]):
            m.d.sync += phi.eq(cordic.out_z)

        # -- joint angles --------------------------------------------------------------------
        elbow_q = q[2] if p.kinematics == "rvm1" else q[1]
        with m.If(t == s["elbow"]):
            m.d.sync += elbow_q.eq(cordic.out_z)
        with m.If(t == s["shoulder"]):
            if p.kinematics == "rvm1":
                m.d.sync += [q[1].eq(cordic.out_z),
                             q[3].eq(_minus_round_shift(cordic.out_z - q[2], ang,
                                                        ANGLE_IO_BITS - ab, ab)),
                             q[4].eq(roll)]
            else:
                m.d.sync += [q[0].eq(cordic.out_z),
                             q[3].eq(_minus_round_shift(cordic.out_z + q[1], ang,
                                                        ANGLE_IO_BITS - ab, ab))]

        # -- counts, limits, flags -------------------------------------------------------------
        # Pipelined, each joint's counts product is computed every cycle in counts_stages
        # registers; the joint is final from the cycle after "shoulder" on.
        prods = []
        for i, (j, qi) in enumerate(zip(p.joints, q)):
            pos = qi if j.revolute else prism
            prods.append(_pipelined_product(m, pos, j.counts_mul, f"counts{i}")
                         if p.pipelined else pos * j.counts_mul)
        with m.If(t == s["counts"]):
            m.d.sync += [self.busy.eq(0), self.done.eq(1),
                         self.out_of_reach.eq(far | near_axis | ~arm_ok)]
            limits = []
            for i, (j, qi) in enumerate(zip(p.joints, q)):
                pos = qi if j.revolute else prism
                counts = _round_shift(prods[i], j.counts_shift)
                out_pos = (qi << (ANGLE_IO_BITS - ab)) if j.revolute else pos
                # (A range covering the whole turn compares with constants out of range: no
                # logic at all.)
                limits.append(_below(pos, j.lo) | ~_below(pos, j.hi + 1))
                m.d.sync += [self.counts[i].eq(counts), self.position[i].eq(out_pos)]
            m.d.sync += self.joint_limit.eq(Mux(far | near_axis | ~arm_ok, 0, Cat(*limits)))
        return m
