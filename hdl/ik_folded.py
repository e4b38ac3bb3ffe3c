"""Folded inverse kinematics unit: the arithmetic of :class:`hdl.ik.IK` on one iterated
CORDIC micro-rotation, for a fraction of its area.

:class:`FoldedIK` computes exactly what :class:`hdl.ik.IK` computes -- the same
:class:`hdl.ik.IKPlan`, the same words, the same outputs bit for bit, so
:func:`hdl.models.ik.solve_raw` models both -- with one micro-rotation datapath instead of
the pipelined CORDIC's ``n`` unrolled ones:

* :class:`FoldedCordic` holds ``x``, ``y``, ``z`` in three registers and applies one
  micro-rotation per cycle through two barrel shifters; the pre-rotation by +/-90 degrees
  that brings an operation into the convergence range (:class:`hdl.cordic.Cordic`) is the
  same micro-rotation with a shift of 0, the angle constant a quarter turn and the words'
  own terms taken as zero, so it needs no adder of its own. A pass takes
  :attr:`FoldedCordic.latency` cycles (``iterations + 2``), one at a time;
* one square unit (the partial products of :func:`hdl.ik._square`) forms ``u**2``,
  ``v**2`` and ``C**2`` in turn;
* the square root is :class:`hdl.cordic.Sqrt` with one result bit per cycle.

The five CORDIC passes (the SCARA's three) run one after the other on the schedule
:attr:`FoldedIKPlan.schedule`; the squares and the root overlap the pass that precedes the
elbow triangle. The unit takes the parameters of :class:`hdl.ik.IK` so that one set of
``ik_kwargs`` builds either variant: ``angle_bits`` sets the arithmetic, while
``iterations_per_cycle`` and ``sqrt_steps_per_cycle`` (the pipelined unit's unrolling) do
not change this one.

Handshake: the ports and their meaning are :func:`hdl.ik.ik_signature`'s, with the same
register semantics as the pipelined unit: ``start`` samples every input and is ignored while
``busy``; ``busy`` rises the cycle after ``start`` and falls with the one-cycle ``done``
pulse, :attr:`FoldedIK.latency` cycles after ``start`` (157 for the RV-M1, 98 for the SCARA
with the defaults: 3.14 us / 1.96 us at 50 MHz); the next ``start`` is accepted in the
``done`` cycle; outputs and flags change only with ``done`` and are held until the next one.
The pipelined unit is not pipelined across requests either (one request at a time), so the
two differ in latency alone.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.plan import IK_VARIANTS
from description.formats import ANGLE_IO_BITS, LENGTH_FORMAT
from description.robot import load_robot

from .cordic import CordicMode, CordicPlan, Sqrt, SqrtPlan, _add_carry
from .ik import (DEFAULT_ANGLE_BITS, IK, IKPlan, _below, _minus_round_shift, _round_shift,
                 _square, _times_const, ik_signature)


__all__ = ["FoldedCordic", "FoldedIKPlan", "FoldedIK", "IK_VARIANTS", "ik_unit"]



class FoldedCordic(wiring.Component):
    """Iterative circular CORDIC: one micro-rotation per cycle, one operation at a time.

    Bit for bit :func:`hdl.models.cordic.cordic` of ``plan`` (a :class:`hdl.cordic.CordicPlan`
    without gain compensation): the words are the full ``internal_width`` (x, y) and
    ``z_width`` (z), which no input can overflow.

    Members
    -------
    start : In(1)
        Sample ``mode``, ``x``, ``y``, ``z`` and begin; an operation in progress is abandoned.
    mode, x, y, z
        As :class:`hdl.cordic.Cordic`'s inputs.
    out_x, out_y, out_z
        As :class:`hdl.cordic.Cordic`'s outputs, valid :attr:`latency` cycles after
        ``start`` and held until the next ``start``.
    """

    def __init__(self, plan):
        if not isinstance(plan, CordicPlan):
            raise TypeError(f"plan must be a CordicPlan, not {plan!r}")
        if plan.compensate_gain:
            raise ValueError("the folded CORDIC leaves the gain in (compensate_gain=False)")
        self._plan = plan
        super().__init__({
            "start": In(1),
            "mode": In(CordicMode),
            "x": In(signed(plan.xy_width)),
            "y": In(signed(plan.xy_width)),
            "z": In(signed(plan.angle_bits + plan.z_in_frac_bits)),
            "out_x": Out(signed(plan.internal_width)),
            "out_y": Out(signed(plan.internal_width)),
            "out_z": Out(signed(plan.angle_bits)),
        })

    @property
    def plan(self):
        return self._plan

    @property
    def latency(self):
        """Cycles from ``start`` to valid outputs: the load, the first step (the inputs,
        pre-rotated if need be) and one cycle per micro-rotation."""
        return self._plan.iterations + 2

    def elaborate(self, platform):
        m = Module()
        p = self._plan
        n, iw, zw, g = p.iterations, p.internal_width, p.z_width, p.xy_guard
        x = Signal(signed(iw))
        y = Signal(signed(iw))
        z = Signal(signed(zw))
        vector = Signal()
        first = Signal()                 # the step that enters the (pre-rotated) inputs
        run = Signal()                   # micro-rotations under way
        i = Signal(range(max(n, 2)))     # the next micro-rotation

        # The inputs are held for the first step; the pre-rotation is needed when vectoring
        # a vector with x < 0, or rotating by an angle beyond +/-90 degrees (top two bits 01
        # or 10), and turns the way the direction rule says.
        x_in = Signal(signed(p.xy_width))
        y_in = Signal(signed(p.xy_width))
        need = Signal()
        d_in = Signal()
        zi = Signal(signed(zw))
        m.d.comb += zi.eq(self.z << (p.z_guard - p.z_in_frac_bits))
        v_in = self.mode == CordicMode.VECTOR
        xi = Signal(signed(iw))
        yi = Signal(signed(iw))
        m.d.comb += [xi.eq(x_in << g), yi.eq(y_in << g)]

        # Direction: ccw (d = +1) when vectoring drives a negative y up, or rotation a
        # non-negative z down.
        d = Signal()
        m.d.comb += d.eq(Mux(first, d_in, Mux(vector, y[-1], ~z[-1])))
        # Micro-rotation: x - d (y >> i), y + d (x >> i), z - d atan(2**-i); the direction
        # selects what each adder adds (a subtraction is the complement plus a carry in).
        # The first step is the same adders on the cleared words (a synchronous clear costs
        # no logic): the inputs, or pre-rotated, (x, y, z) -> (-d y, d x, z - d quarter).
        ty = Signal(signed(iw))
        tx = Signal(signed(iw))
        m.d.comb += [ty.eq(y >> i), tx.eq(x >> i)]
        turn = ~first | need
        sub_x, sub_y = d & turn, ~d & turn
        op_x = Mux(first, Mux(need, yi, xi), ty) ^ sub_x.replicate(iw)
        op_y = Mux(first, Mux(need, xi, yi), tx) ^ sub_y.replicate(iw)
        xn = _add_carry(x, op_x, sub_x, iw)
        yn = _add_carry(y, op_y, sub_y, iw)

        # The angle constant: the step's table entry (the output rounding's half LSB folded
        # into the last one), or the pre-rotation's quarter turn.
        half = 1 << (p.z_guard - 1) if p.z_guard else 0
        mask = (1 << zw) - 1
        step = Signal(zw)
        with m.Switch(Cat(d, i)):
            for k in range(n):
                h = half if k == n - 1 else 0
                a = p.atan_table[k]
                with m.Case((k << 1) | 0):
                    m.d.comb += step.eq((h + a) & mask)
                with m.Case((k << 1) | 1):
                    m.d.comb += step.eq((h - a) & mask)
        quarter = 1 << (zw - 2)
        delta = Mux(first, Mux(need, Mux(d, -quarter & mask, quarter), 0), step)
        zn = _add_carry(z, delta, Const(0), zw)

        with m.If(self.start):
            # (x and y are cleared: the first step adds the inputs to zero.)
            m.d.sync += [x.eq(0), y.eq(0), z.eq(zi), x_in.eq(self.x), y_in.eq(self.y),
                         need.eq(Mux(v_in, self.x[-1], zi[-1] ^ zi[-2])),
                         d_in.eq(Mux(v_in, self.y[-1], ~zi[-1])),
                         vector.eq(v_in), first.eq(1), run.eq(0), i.eq(0)]
        with m.Elif(first):
            m.d.sync += [x.eq(xn), y.eq(yn), z.eq(zn), first.eq(0), run.eq(1)]
        with m.Elif(run):
            m.d.sync += [x.eq(xn), y.eq(yn), z.eq(zn), i.eq(i + 1)]
            with m.If(i == n - 1):
                m.d.sync += run.eq(0)

        m.d.comb += [self.out_x.eq(x), self.out_y.eq(y), self.out_z.eq(z[p.z_guard:])]
        return m


class FoldedIKPlan:
    """The schedule of :class:`FoldedIK` over the constants of an :class:`hdl.ik.IKPlan`.

    Parameters
    ----------
    ik : IKPlan
        The arithmetic (shared with :class:`hdl.ik.IK` and :mod:`hdl.models.ik`).
    """

    def __init__(self, ik):
        if not isinstance(ik, IKPlan):
            raise TypeError(f"ik must be an IKPlan, not {ik!r}")
        self.ik = ik
        self.sqrt = SqrtPlan(width=ik.sqrt.width, steps_per_cycle=1)
        self.cordic_latency = ik.cordic.iterations + 2
        lc, ls = self.cordic_latency, self.sqrt.latency
        s = {}
        s["v_base"] = 1                       # (x, y) -> J1, K r (RV-M1) or phi (SCARA)
        if ik.kinematics == "rvm1":
            s["r_tool"] = s["v_base"] + lc    # (Lt, 0) rotated by pitch
            s["wrist"] = s["r_tool"] + lc     # u, v
            s["v_wrist"] = s["wrist"] + 1     # (u, v) -> phi
            s["square"] = s["wrist"] + 1
            s["phi"] = s["v_wrist"] + lc
        else:
            s["square"] = 1
            s["phi"] = s["v_base"] + lc
        s["c"] = s["square"] + 2              # u**2 and v**2 in turn, then C
        s["factors"] = s["c"] + 1             # C**2, C + 2a**2
        s["sqrt"] = s["factors"] + 1
        s["v_elbow"] = max(s["sqrt"] + ls, s["phi"])
        s["v_shoulder"] = s["v_elbow"] + lc
        s["shoulder"] = s["v_shoulder"] + lc
        s["counts"] = s["shoulder"] + 1
        self.schedule = s

    @property
    def latency(self):
        """Cycles from the ``start`` cycle to the ``done`` cycle."""
        return self.schedule["counts"] + 1


class FoldedIK(wiring.Component):
    """Inverse kinematics unit on one iterated CORDIC micro-rotation (see the module).

    Parameters and members are those of :class:`hdl.ik.IK`; :attr:`latency` is longer.
    """

    def __init__(self, robot, *, angle_bits=DEFAULT_ANGLE_BITS, iterations_per_cycle=3,
                 sqrt_steps_per_cycle=3):
        if isinstance(robot, str):
            robot = load_robot(robot)
        self._plan = IKPlan(robot, angle_bits=angle_bits,
                            iterations_per_cycle=iterations_per_cycle,
                            sqrt_steps_per_cycle=sqrt_steps_per_cycle)
        self._folded = FoldedIKPlan(self._plan)
        super().__init__(ik_signature(self._plan))

    @property
    def plan(self):
        """The :class:`hdl.ik.IKPlan` with every constant (the same as the pipelined unit's)."""
        return self._plan

    @property
    def folded_plan(self):
        """The :class:`FoldedIKPlan`: the schedule."""
        return self._folded

    @property
    def latency(self):
        return self._folded.latency

    @property
    def angle_error_bound(self):
        return self._plan.angle_error_bound

    def elaborate(self, platform):
        m = Module()
        p = self._plan
        s = self._folded.schedule
        ab = p.angle_bits
        cp = p.cordic
        xw = p.xy_width
        zf = cp.z_in_frac_bits
        m.submodules.cordic = cordic = FoldedCordic(cp)
        m.submodules.sqrt = sqrt = Sqrt(width=p.sqrt.width, steps_per_cycle=1)

        t = Signal(range(self.latency + 1))
        x = Signal(signed(xw))
        y = Signal(signed(xw))
        z = Signal(signed(xw) if p.kinematics == "rvm1" else LENGTH_FORMAT.shape)
        ang = Signal(signed(ANGLE_IO_BITS))
        pitch_fine = Signal(signed(ab + zf))
        roll = Signal(signed(ab))
        elbow = Signal()
        far = Signal()

        def to_internal(v, extra=0):
            return _round_shift(v, ANGLE_IO_BITS - ab - extra)[:ab + extra].as_signed()

        def fits(v):
            top = v[xw - 1:]
            return (top == 0) | (top == (1 << len(top)) - 1)

        with m.If(self.busy):
            m.d.sync += t.eq(t + 1)
        with m.Elif(self.start):
            if p.kinematics == "rvm1":
                z_in = Signal(signed(LENGTH_FORMAT.width + 1))
                m.d.comb += z_in.eq(self.z - p.height_raw)
                beyond = ~fits(self.x) | ~fits(self.y) | ~fits(z_in)
                m.d.sync += [ang.eq(self.pitch), roll.eq(to_internal(self.roll)),
                             pitch_fine.eq(to_internal(self.pitch, zf))]
            else:
                z_in = self.z
                beyond = ~fits(self.x) | ~fits(self.y)
                m.d.sync += ang.eq(self.yaw)
            m.d.sync += [x.eq(Mux(beyond, 0, self.x)), y.eq(Mux(beyond, 0, self.y)),
                         z.eq(Mux(beyond, 0, z_in) if p.kinematics == "rvm1" else z_in),
                         far.eq(beyond), elbow.eq(self.elbow), t.eq(1), self.busy.eq(1)]
        m.d.sync += self.done.eq(0)

        def at(name):
            return self.busy & (t == s[name])

        def issue(name, mode, cx, cy, cz=0, fine=False):
            with m.If(at(name)):
                m.d.comb += [cordic.start.eq(1), cordic.mode.eq(mode), cordic.x.eq(cx),
                             cordic.y.eq(cy), cordic.z.eq(cz if fine else cz << zf)]

        def wrap_xy(v):
            return v[:xw].as_signed()

        c_reg = Signal(signed(p.c_width))
        root = sqrt.root
        s_arm = Signal(signed(xw))
        m.d.comb += s_arm.eq(Mux(elbow, -(root >> p.arm_shift), root >> p.arm_shift))
        c_arm = wrap_xy(c_reg >> p.arm_shift)
        cb_reg = Signal(signed(p.c_width + 1))
        b_arm = wrap_xy(cb_reg >> p.arm_shift)
        phi = Signal(signed(ab))

        q = [Signal(signed(ab), name=f"q{i + 1}") for i in range(p.dof)]
        prism = Signal(signed(LENGTH_FORMAT.width + 2))

        issue("v_base", CordicMode.VECTOR, x, y)
        if p.kinematics == "rvm1":
            issue("r_tool", CordicMode.ROTATE, p.tool_raw, 0, pitch_fine, fine=True)
        issue("v_elbow", CordicMode.VECTOR, c_arm, s_arm)
        issue("v_shoulder", CordicMode.VECTOR, b_arm,
              s_arm if p.kinematics == "rvm1" else -s_arm, phi)

        if p.kinematics == "rvm1":
            g = cp.xy_guard
            zk = Signal(signed(p.zk_width))
            zk_next = _times_const(m, z, p.k_const, p.k_shift - g, "zk")
            with m.If(at("v_base")):
                m.d.sync += zk.eq(zk_next)
            rk = Signal(signed(p.rk_width))
            with m.If(at("r_tool")):
                m.d.sync += [rk.eq(cordic.out_x), q[0].eq(cordic.out_z)]
            u = Signal(signed(p.u_width))
            v = Signal(signed(p.v_width))
            near_axis = Signal()
            with m.If(at("wrist")):
                m.d.sync += [u.eq(rk - cordic.out_x), v.eq(zk - cordic.out_y),
                             near_axis.eq(_below(rk, p.axis_raw))]
            issue("v_wrist", CordicMode.VECTOR, wrap_xy(u >> p.wrist_cordic_shift),
                  wrap_xy(v >> p.wrist_cordic_shift))
            su, sv = u[p.square_shift:].as_signed(), v[p.square_shift:].as_signed()
        else:
            near_axis = Const(0)
            su, sv = x, y
            with m.If(at("v_base")):
                m.d.sync += prism.eq(p.z_offset_raw - z)

        # One square unit, its operand chosen by the step: u**2, v**2, then C**2.
        aw = p.sqrt.width
        sq_w = max(len(su), len(sv), aw)
        sq_in = Signal(signed(sq_w))
        with m.If(t == s["square"] + 1):
            m.d.comb += sq_in.eq(sv)
        with m.Elif(t == s["factors"]):
            m.d.comb += sq_in.eq(c_reg[:aw].as_signed())
        with m.Else():
            m.d.comb += sq_in.eq(su)
        sq = Signal(2 * sq_w)
        m.d.sync += sq.eq(_square(m, sq_in, "sq"))
        sq_u = Signal(unsigned(p.sum_width))
        with m.If(t == s["square"] + 1):
            m.d.sync += sq_u.eq(sq[p.c_shift:])
        sq_v = Signal(unsigned(p.sum_width))
        m.d.comb += sq_v.eq(sq[p.c_shift:])
        with m.If(t == s["c"]):
            m.d.sync += c_reg.eq(sq_u + sq_v - p.c_offset)
        c_fits = Signal()
        top = c_reg[aw - 1:]
        with m.If(t == s["factors"]):
            m.d.sync += [cb_reg.eq(c_reg + p.two_aa),
                         c_fits.eq((top == 0) | (top == (1 << len(top)) - 1))]
        s_sq = Signal(signed(2 * aw))
        m.d.comb += s_sq.eq(p.two_ab * p.two_ab - sq[:2 * aw])
        arm_ok = Signal()
        with m.If(at("sqrt")):
            m.d.sync += arm_ok.eq(c_fits & ~s_sq[-1])
            m.d.comb += [sqrt.start.eq(1),
                         sqrt.radicand.eq(Mux(c_fits & ~s_sq[-1], s_sq, 0))]
        with m.If(at("phi")):
            m.d.sync += phi.eq(cordic.out_z)

        elbow_q = q[2] if p.kinematics == "rvm1" else q[1]
        with m.If(at("v_shoulder")):
            m.d.sync += elbow_q.eq(cordic.out_z)
        with m.If(at("shoulder")):
            if p.kinematics == "rvm1":
                m.d.sync += [q[1].eq(cordic.out_z),
                             q[3].eq(_minus_round_shift(cordic.out_z - q[2], ang,
                                                        ANGLE_IO_BITS - ab, ab)),
                             q[4].eq(roll)]
            else:
                m.d.sync += [q[0].eq(cordic.out_z),
                             q[3].eq(_minus_round_shift(cordic.out_z + q[1], ang,
                                                        ANGLE_IO_BITS - ab, ab))]

        with m.If(at("counts")):
            m.d.sync += [self.busy.eq(0), self.done.eq(1),
                         self.out_of_reach.eq(far | near_axis | ~arm_ok)]
            limits = []
            for i, (j, qi) in enumerate(zip(p.joints, q)):
                pos = qi if j.revolute else prism
                counts = _round_shift(pos * j.counts_mul, j.counts_shift)
                out_pos = (qi << (ANGLE_IO_BITS - ab)) if j.revolute else pos
                limits.append(_below(pos, j.lo) | ~_below(pos, j.hi + 1))
                m.d.sync += [self.counts[i].eq(counts), self.position[i].eq(out_pos)]
            m.d.sync += self.joint_limit.eq(Mux(far | near_axis | ~arm_ok, 0, Cat(*limits)))
        return m


def ik_unit(robot, variant="pipelined", **ik_kwargs):
    """The IK unit of ``variant`` (:data:`IK_VARIANTS`) for ``robot``, built with
    ``ik_kwargs`` (the parameters of :class:`hdl.ik.IK`)."""
    if variant == "pipelined":
        return IK(robot, **ik_kwargs)
    if variant == "folded":
        return FoldedIK(robot, **ik_kwargs)
    raise ValueError(f"variant must be one of {', '.join(IK_VARIANTS)}, not {variant!r}")
