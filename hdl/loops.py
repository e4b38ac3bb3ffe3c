"""The control loops of one axis: P position loop, PI speed loop, optional PI current loop.

All three are instances of one fixed-point :class:`PI` block (the position loop has its
integral path elaborated away). The arithmetic, in raw integers, is::

    e      = setpoint - feedback                         (exact, one bit wider than the input)
    p      = kp * e                                      (exact product)
    I'     = clamp(I + ki * e, +/- I_lim)                (I_lim = out_limit << shift)
    u      = p + I'
    y      = clamp(round(u / 2**shift), +/- out_limit)   (round = Rounding.NEAREST)

with ``shift = in_format.frac_bits + gain_format.frac_bits - out_frac_bits - scale_log2``.
``scale_log2`` is the loop's fixed gain scaling: a gain register holding ``K`` acts as
``K * 2**scale_log2`` output units per input unit. It lets the seed's gains (2.4 for the
position loop, [3.17, 0.05] ... for the speed loops) be written as they are in the paper
while the loop gain fits the motor and the sample rate; the scaling chosen is documented
in the README.

Anti-windup is clamping plus conditional integration: the integrator never leaves
``+/- I_lim``, and it is not updated in a sample where the output saturates in the direction
the integration would push it. Both events raise the ``windup`` pulse, an output clip raises
``sat``; the top latches them into sticky fault bits.

The same arithmetic is modelled bit for bit in :mod:`hdl.models.loops`.
"""

from amaranth.hdl import Array, Cat, Module, Signal, Mux, signed
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from description.formats import GAIN_FORMAT

from .fixed import Rounding, hdl_shift_round
from .plans import LoopPlan, Planned, plan_of


__all__ = ["PI", "SerialPI", "SharedLoops", "loop_signature", "GAIN_FORMAT"]




class PI(Planned, wiring.Component):
    """Fixed-point PI (or P) controller, evaluated once per ``strobe``.

    Parameters
    ----------
    in_format : QFormat
        Format of ``setpoint`` and ``feedback`` (signed).
    out_limit : int
        Symmetric output limit in raw output units (e.g. the PWM's ``duty_max``).
    out_frac_bits : int
        Fraction bits of the output (0 for a duty in PWM counts).
    scale_log2 : int
        Fixed gain scaling, see the module docstring.
    gain_format : QFormat
        Unsigned format of ``kp`` and ``ki``.
    integral : bool
        Elaborate the integral path (PI) or not (P).
    plan : LoopPlan or None
        The whole configuration at once; the parameters above are then not used.

    Members
    -------
    setpoint : In(in_format.shape)
    feedback : In(in_format.shape)
    strobe : In(1)
        Sample the inputs and start one evaluation.
    kp, ki : In(gain_format.shape)
        Gains, read one cycle after ``strobe``. ``ki`` exists only with ``integral``.
    reset : In(1)
        Clears the integrator and the output (axis disabled).
    out : Out(signed(out_width))
        Controller output, updated :attr:`latency` cycles after ``strobe``.
    valid : Out(1)
        Pulse in the cycle ``out`` takes a new value.
    sat : Out(1)
        Pulse with ``valid`` when the output was clipped to ``+/- out_limit``.
    windup : Out(1)
        Pulse with ``valid`` when the integrator was clamped or held.
    """

    def __init__(self, *, in_format=None, out_limit=None, out_frac_bits=0, scale_log2=0,
                 gain_format=GAIN_FORMAT, integral=True, plan=None, external_state=False):
        self._plan = plan = plan_of(LoopPlan, plan, in_format=in_format, out_limit=out_limit,
                                    out_frac_bits=out_frac_bits, scale_log2=scale_log2,
                                    gain_format=gain_format, integral=integral)
        if plan.serial:
            raise ValueError("a serial LoopPlan is SerialPI's (the datapath SharedLoops "
                             "builds for it), not PI's: its latency is the serial one")
        self._external = bool(external_state)
        # The loop's ports as a user sees them, the same as a SharedLoops channel's.
        ports = dict(loop_signature(plan).members)
        if self._external:
            # The state lives outside (one datapath serving many loops, see
            # :class:`SharedLoops`): the integrator comes in, and the stage-5 values are shown
            # before their register so the owner can register them per loop.
            ports.update({
                "next_valid": Out(1), "next_out": Out(signed(plan.out_width)),
                "next_sat": Out(1), "next_windup": Out(1),
            })
            if plan.integral:
                ports.update({"acc_in": In(signed(self.accumulator_width)),
                              "next_acc": Out(signed(self.accumulator_width))})
            if plan.pipelined:
                # The error itself, ``setpoint - feedback`` of the loop taken, so that the
                # owner subtracts before its selection, not after it.
                ports["error"] = In(signed(plan.error_width))
        super().__init__(ports)

    @property
    def accumulator_width(self):
        """Width of the integrator register: two guard bits over the clamp, so that
        ``I + ki*e`` and ``p + I`` never overflow."""
        return max(self.product_width, self.integrator_limit.bit_length() + 1) + 2


    @property
    def acc_stage(self):
        """Cycle after ``strobe`` in which ``acc_in`` is added to the integral increment
        (``external_state``): an owner keeping the integrators in a memory addresses it one
        cycle earlier."""
        return 4 if self._plan.pipelined else 2

    def elaborate(self, platform):
        m = Module()
        plan = self._plan
        ew, pw = self.error_width, self.product_width
        aw = self.accumulator_width
        external = self._external
        piped = plan.pipelined

        def cut(value, name, shape=None):
            """``value`` one cycle later in the pipelined datapath, as it is otherwise."""
            if not piped:
                return value
            r = Signal(shape if shape is not None else value.shape(), name=name)
            m.d.sync += r.eq(value)
            return r

        # Stage 1: error, sampled at the strobe so a setpoint write mid-evaluation is harmless.
        err = Signal(signed(ew))
        s1 = Signal()
        with m.If(self.strobe):
            m.d.sync += err.eq(self.error if external and piped
                               else self.setpoint - self.feedback)
        m.d.sync += s1.eq(self.strobe & ~self.reset)

        # Stage 2: products. Pipelined: the operands are registered first (the gains come
        # through the owner's selection), then each 17-bit limb of the error is multiplied
        # by the gain in a multiplier of its own and the partial products summed a cycle
        # later.
        def product(gain, name):
            if not piped:
                return err * gain
            e2 = Signal.like(err, name=f"{name}_err")
            g2 = Signal.like(gain, name=f"{name}_gain")
            m.d.sync += [e2.eq(err), g2.eq(gain)]
            limbs = []
            for lo in range(0, ew, 17):
                hi = min(lo + 17, ew)
                part = e2[lo:hi].as_signed() if hi == ew else e2[lo:hi]
                r = Signal(signed(hi - lo + len(gain) + 1), name=f"{name}_p{lo}")
                m.d.sync += r.eq(part * g2)
                limbs.append((lo, r))
            total = limbs[0][1]
            for lo, r in limbs[1:]:
                total = total + (r << lo)
            return total

        valid = s1
        if piped:
            s_op, s_part = Signal(), Signal()
            m.d.sync += [s_op.eq(s1 & ~self.reset), s_part.eq(s_op & ~self.reset)]
            valid = s_part
        prop = Signal(signed(pw))
        inc = Signal(signed(pw))
        s2 = Signal()
        m.d.sync += [prop.eq(product(self.kp, "prop")), s2.eq(valid & ~self.reset)]
        if plan.integral:
            m.d.sync += inc.eq(product(self.ki, "inc"))

        out_limit, shift = plan.out_limit, plan.shift
        half = (1 << shift) >> 1
        # round(u / 2**shift) > out_limit and < -out_limit, as comparisons of u itself, so
        # that no rounding adder sits before them.
        over = ((out_limit + 1) << shift) - half
        under = -(out_limit << shift) - half

        def clip_out(u):
            y = hdl_shift_round(u, shift, Rounding.NEAREST)
            if piped:
                # The rounded value and both comparisons registered, the selection after
                # the register (it then fans out alone).
                y_r = Signal(y.shape(), name="rounded")
                hi_r, lo_r = Signal(name="over_limit"), Signal(name="under_limit")
                m.d.sync += [y_r.eq(y), hi_r.eq(u >= over), lo_r.eq(u < under)]
                y, hi, lo = y_r, hi_r, lo_r
            else:
                hi, lo = y > out_limit, y < -out_limit
            return Mux(hi, out_limit, Mux(lo, -out_limit, y)), hi, lo

        def settle(s_last, wind, acc_last=None):
            """Pipelined: the stage of :func:`clip_out`'s registers; the flags (and the
            integrator kept) go along."""
            if not piped:
                return s_last, wind, acc_last
            s_r = Signal(name="s_settle")
            wind_r = Signal(name="windup_settle")
            m.d.sync += [s_r.eq(s_last & ~self.reset), wind_r.eq(wind)]
            acc_r = None
            if acc_last is not None:
                acc_r = Signal.like(acc_last, name="acc_settle")
                m.d.sync += acc_r.eq(acc_last)
            return s_r, wind_r, acc_r

        s_out = Signal()
        if plan.integral:
            acc = Signal(signed(aw))
            ilim = self.integrator_limit
            # Stage 3: the clamped integration candidate (pipelined: the trial sum is
            # registered before its clamp).
            candidate = Signal(signed(aw))
            clamp_hit = Signal()
            inc_up, inc_down = Signal(), Signal()
            prop3 = Signal(signed(pw))
            s3 = Signal()
            acc3 = Signal(signed(aw))
            acc_now = self.acc_in if external else acc
            trial = cut(acc_now + inc, "trial", signed(aw + 1))
            s_trial = s2
            prop_t, acc_t = prop, acc_now
            inc_up_t, inc_down_t = inc > 0, inc < 0
            if piped:
                s_trial = Signal()
                prop_t = Signal(signed(pw), name="prop_trial")
                acc_t = Signal(signed(aw), name="acc_trial")
                inc_up_t, inc_down_t = Signal(name="inc_up_trial"), Signal(name="inc_down_trial")
                m.d.sync += [s_trial.eq(s2 & ~self.reset), prop_t.eq(prop),
                             inc_up_t.eq(inc > 0), inc_down_t.eq(inc < 0)]
                if external:
                    m.d.sync += acc_t.eq(self.acc_in)
            if external:
                with m.If(s_trial):
                    m.d.sync += acc3.eq(acc_t)
            with m.If(s_trial):
                m.d.sync += [
                    candidate.eq(Mux(trial > ilim, ilim, Mux(trial < -ilim, -ilim, trial))),
                    clamp_hit.eq((trial > ilim) | (trial < -ilim)),
                    inc_up.eq(inc_up_t), inc_down.eq(inc_down_t),
                    prop3.eq(prop_t),
                ]
            m.d.sync += s3.eq(s_trial & ~self.reset)
            # Stage 4: keep the candidate unless the output it gives is pinned and the
            # integration would push it further. The saturation test compares the unrounded
            # sum with the thresholds of round(u / 2**shift) > +/-out_limit, so no rounding
            # adder sits on this path. Pipelined: the trial output is registered before
            # the comparisons.
            trial_out = cut(prop3 + candidate, "trial_out", signed(max(pw, aw) + 1))
            s_hold = s3
            prop_h, cand_h, acc3_h, clamp_h = prop3, candidate, acc3, clamp_hit
            up_h, down_h = inc_up, inc_down
            if piped:
                s_hold = Signal()
                prop_h = Signal.like(prop3, name="prop_hold")
                cand_h = Signal.like(candidate, name="candidate_hold")
                acc3_h = Signal.like(acc3, name="acc_hold")
                clamp_h, up_h, down_h = Signal(), Signal(), Signal()
                m.d.sync += [s_hold.eq(s3 & ~self.reset), prop_h.eq(prop3),
                             cand_h.eq(candidate), clamp_h.eq(clamp_hit),
                             up_h.eq(inc_up), down_h.eq(inc_down)]
                if external:
                    m.d.sync += acc3_h.eq(acc3)
            hold = Signal()
            m.d.comb += hold.eq(((trial_out >= over) & up_h) | ((trial_out < under) & down_h))
            if piped:
                # The decision registered before it selects the integrator's word.
                hold_r = Signal(name="hold_decided")
                s_dec = Signal()
                prop_d = Signal.like(prop3, name="prop_decided")
                cand_d = Signal.like(candidate, name="candidate_decided")
                acc3_d = Signal.like(acc3, name="acc_decided")
                clamp_d = Signal()
                m.d.sync += [hold_r.eq(hold), s_dec.eq(s_hold & ~self.reset),
                             prop_d.eq(prop_h), cand_d.eq(cand_h), clamp_d.eq(clamp_h)]
                if external:
                    m.d.sync += acc3_d.eq(acc3_h)
                hold, s_hold, prop_h, cand_h, acc3_h, clamp_h = (
                    hold_r, s_dec, prop_d, cand_d, acc3_d, clamp_d)
            prop4 = Signal(signed(pw))
            s4 = Signal()
            wind4 = Signal()
            with m.If(s_hold):
                m.d.sync += [
                    acc.eq(Mux(hold, acc3_h if external else acc, cand_h)),
                    prop4.eq(prop_h),
                    wind4.eq(hold | clamp_h),
                ]
            m.d.sync += s4.eq(s_hold & ~self.reset)
            # Stage 5: output from the integrator actually kept (pipelined: the sum
            # registered first).
            u = cut(prop4 + acc, "u", signed(max(pw, aw) + 1))
            s_last, wind_last, acc_last = s4, wind4, acc
            if piped:
                s_last, wind_last = Signal(), Signal()
                acc_last = Signal.like(acc, name="acc_last")
                m.d.sync += [s_last.eq(s4 & ~self.reset), wind_last.eq(wind4),
                             acc_last.eq(acc)]
            y, hi, lo = clip_out(u)
            sat = hi | lo
            s_last, wind_last, acc_last = settle(s_last, wind_last, acc_last)
            if external:
                m.d.comb += [self.next_valid.eq(s_last), self.next_out.eq(y),
                             self.next_sat.eq(sat), self.next_windup.eq(wind_last),
                             self.next_acc.eq(acc_last)]
            with m.If(s_last):
                m.d.sync += [self.out.eq(y), self.sat.eq(sat), self.windup.eq(wind_last)]
            m.d.sync += s_out.eq(s_last & ~self.reset)
            with m.If(self.reset):
                m.d.sync += acc.eq(0)
        else:
            y, hi, lo = clip_out(prop)
            sat = hi | lo
            s_last, _, _ = settle(s2, 0)
            if external:
                m.d.comb += [self.next_valid.eq(s_last), self.next_out.eq(y),
                             self.next_sat.eq(sat), self.next_windup.eq(0)]
            with m.If(s_last):
                m.d.sync += [self.out.eq(y), self.sat.eq(sat), self.windup.eq(0)]
            m.d.sync += s_out.eq(s_last & ~self.reset)

        m.d.comb += self.valid.eq(s_out)
        # sat/windup are pulses that accompany valid.
        with m.If(~s_last):
            m.d.sync += [self.sat.eq(0), self.windup.eq(0)]
        with m.If(self.reset):
            m.d.sync += [self.out.eq(0), self.sat.eq(0), self.windup.eq(0)]
        return m


class SerialPI(Planned, wiring.Component):
    """The :class:`PI`'s arithmetic on one adder, a step per cycle: the loops' core in the
    :attr:`~description.plan.LoopPlan.serial` plan (:class:`SharedLoops` at seed 003's
    clock), where an evaluation every few hundred cycles leaves the datapath idle most of
    the time.

    The error has a subtractor of its own and the two products a multiplier each; every
    other sum and every comparison of the :class:`PI` (integration, its clamp, the
    anti-windup trial output and its two thresholds, the output sum, its limits and its
    rounding) is one pass through the one adder, in this order (cycle after ``strobe``)::

        0  e = setpoint - feedback
        1  p = kp * e, i = ki * e
        2  t = acc_in + i                     (PI only, from here to 8)
        3  t > I_lim          (t - (I_lim + 1) >= 0)
        4  t < -I_lim         (t + I_lim < 0)  -> t = clamp(t)
        5  v = p + t
        6  v >= over                          (the thresholds of :class:`PI`)
        7  v < under          -> hold; t = acc_in if hold
        8  u = p + t
        9  u >= over, 10 u < under, 11 round(u)  (P: 2, 3, 4 on u = p)

    so it gives, :attr:`~description.plan.LoopPlan.latency` cycles after ``strobe``
    (12; 5 for a P loop), what a :class:`PI` gives, bit for bit (:mod:`hdl.models.loops`).
    A new evaluation may start in the cycle ``busy`` is low. The state lives outside, as
    for a :class:`PI` with ``external_state``: the ``next_*`` outputs are the result in the
    cycle before its register (``next_valid`` high), ``acc_in`` is read from cycle 2 on and
    must hold until then (with ``acc_zero`` it counts as 0: a cleared integrator, without a
    multiplexer on the word). A held integration (the anti-windup's hold) leaves the
    integrator as it was: ``next_keep`` says so, and ``next_acc`` is then not the integrator
    (the owner keeps its word as it is).

    Members
    -------
    setpoint, feedback, strobe : In
        Sampled at ``strobe`` (while ``busy`` is low).
    kp, ki : In
        Read in the cycle after ``strobe``.
    acc_in, acc_zero : In
        The loop's integrator, and whether it is 0 whatever ``acc_in`` (PI only).
    busy : Out(1)
        An evaluation is under way and ends after this cycle or later.
    error : Out(signed(error_width))
        ``setpoint - feedback`` of the evaluation, from the cycle after ``strobe`` until the
        next ``strobe``'s (what the shared servo's following-error check reads).
    next_valid, next_out, next_sat, next_windup, next_acc : Out
        As for :class:`PI`.
    next_keep : Out(1)
        With ``next_valid``: the integrator is the one the evaluation started from.
    """

    def __init__(self, *, plan):
        if not isinstance(plan, LoopPlan):
            raise TypeError(f"plan must be a LoopPlan, not {plan!r}")
        if not plan.serial:
            raise ValueError("SerialPI needs a serial LoopPlan (LoopPlan(serial=True))")
        self._plan = plan
        ports = {
            "setpoint": In(plan.in_format.shape), "feedback": In(plan.in_format.shape),
            "strobe": In(1), "kp": In(plan.gain_format.shape), "busy": Out(1),
            "error": Out(signed(plan.error_width)), "next_valid": Out(1), "next_out": Out(signed(plan.out_width)),
            "next_sat": Out(1), "next_windup": Out(1),
        }
        if plan.integral:
            ports.update({"ki": In(plan.gain_format.shape),
                          "acc_in": In(signed(self.accumulator_width)), "acc_zero": In(1),
                          "next_acc": Out(signed(self.accumulator_width)),
                          "next_keep": Out(1)})
        super().__init__(ports)

    @property
    def accumulator_width(self):
        """As :attr:`PI.accumulator_width`."""
        return max(self.product_width, self.integrator_limit.bit_length() + 1) + 2

    @property
    def adder_width(self):
        """Width of the one adder: every sum and every comparison's difference fits it."""
        return max(self.product_width, self.accumulator_width) + 3

    def elaborate(self, platform):
        m = Module()
        plan = self._plan
        ew, pw, aw, w = self.error_width, self.product_width, self.accumulator_width, \
            self.adder_width
        shift, out_limit = plan.shift, plan.out_limit
        half = (1 << shift) >> 1
        over = ((out_limit + 1) << shift) - half
        under = -(out_limit << shift) - half
        last = plan.latency - 1

        step = Signal(range(last + 1), name="step")
        m.d.comb += self.busy.eq(step != 0)
        at = {k: Signal(name=f"at_{k}") for k in range(1, last + 1)}
        for k, signal in at.items():
            m.d.comb += signal.eq(step == k)
        with m.If(step == last):
            m.d.sync += step.eq(0)
        with m.Elif((step != 0) | self.strobe):
            m.d.sync += step.eq(step + 1)

        err = Signal(signed(ew), name="error")
        with m.If(self.strobe & (step == 0)):
            m.d.sync += err.eq(self.setpoint - self.feedback)
        m.d.comb += self.error.eq(err)
        prop = Signal(signed(pw), name="prop")
        with m.If(at[1]):
            m.d.sync += prop.eq(err * self.kp)

        # The one adder: a = one of the registers below, b = a product or a constant.
        a, b = Signal(signed(w), name="adder_a"), Signal(signed(w), name="adder_b")
        total = Signal(signed(w), name="adder_sum")
        m.d.comb += total.eq(a + b)
        negative = total[-1]

        def clip(y, hi, lo):
            return Mux(hi, out_limit, Mux(lo, -out_limit, y))

        hi_out, lo_out = Signal(name="over_limit"), Signal(name="under_limit")
        rounded = (total >> shift) if shift else total
        if not plan.integral:
            # 2: p >= over, 3: p < under, 4: round(p).
            m.d.comb += a.eq(prop)
            with m.If(at[2]):
                m.d.comb += b.eq(-over)
                m.d.sync += hi_out.eq(~negative)
            with m.If(at[3]):
                m.d.comb += b.eq(-under)
                m.d.sync += lo_out.eq(negative)
            with m.If(at[4]):
                m.d.comb += b.eq(half)
            m.d.comb += [self.next_valid.eq(at[last]),
                         self.next_out.eq(clip(rounded, hi_out, lo_out)),
                         self.next_sat.eq(hi_out | lo_out), self.next_windup.eq(0)]
            return m

        ilim = self.integrator_limit
        inc = Signal(signed(pw), name="inc")
        with m.If(at[1]):
            m.d.sync += inc.eq(err * self.ki)
        trial = Signal(signed(aw), name="trial")      # t: the trial, then the candidate
        acc_sum = Signal(signed(w), name="sum")       # v, then u
        clamp_hi, clamped, ge_over, windup, keep = (
            Signal(name=n) for n in ("clamp_high", "clamped", "ge_over", "windup", "keep"))
        # The signs of the increment, as bits (no comparator).
        down = inc[-1]
        up = ~down & inc.any()
        # The integrator as an operand, 0 when cleared (a select, not a word's multiplexer).
        def integrator(m):
            with m.If(~self.acc_zero):
                m.d.comb += a.eq(self.acc_in)
        with m.Switch(step):
            with m.Case(2):
                integrator(m)
                m.d.comb += b.eq(inc)
                m.d.sync += trial.eq(total)
            with m.Case(3):
                m.d.comb += [a.eq(trial), b.eq(-(ilim + 1))]
                m.d.sync += clamp_hi.eq(~negative)
            with m.Case(4):
                m.d.comb += [a.eq(trial), b.eq(ilim)]
                m.d.sync += [trial.eq(Mux(clamp_hi, ilim, Mux(negative, -ilim, trial))),
                             clamped.eq(clamp_hi | negative)]
            with m.Case(5):
                m.d.comb += [a.eq(trial), b.eq(prop)]
                m.d.sync += acc_sum.eq(total)
            with m.Case(8):
                # The integrator kept: the candidate, or (held) the one the loop had.
                with m.If(keep):
                    integrator(m)
                with m.Else():
                    m.d.comb += a.eq(trial)
                m.d.comb += b.eq(prop)
                m.d.sync += acc_sum.eq(total)
            with m.Case(6):
                m.d.comb += [a.eq(acc_sum), b.eq(-over)]
                m.d.sync += ge_over.eq(~negative)
            with m.Case(7):
                m.d.comb += [a.eq(acc_sum), b.eq(-under)]
                hold = (ge_over & up) | (negative & down)
                m.d.sync += [windup.eq(hold | clamped), keep.eq(hold)]
            with m.Case(9):
                m.d.comb += [a.eq(acc_sum), b.eq(-over)]
                m.d.sync += hi_out.eq(~negative)
            with m.Case(10):
                m.d.comb += [a.eq(acc_sum), b.eq(-under)]
                m.d.sync += lo_out.eq(negative)
            with m.Case(11):
                m.d.comb += [a.eq(acc_sum), b.eq(half)]
        m.d.comb += [self.next_valid.eq(at[last]),
                     self.next_out.eq(clip(rounded, hi_out, lo_out)),
                     self.next_sat.eq(hi_out | lo_out), self.next_windup.eq(windup),
                     self.next_acc.eq(trial), self.next_keep.eq(keep)]
        return m


def loop_signature(plan):
    """The ports of one loop as its user sees them on :class:`PI` (``setpoint``...
    ``windup``); a :class:`SharedLoops` offers one such port per loop it serves, and an
    :class:`hdl.axis.Axis` built with shared loops drives one (flipped) per loop. With a
    serial plan the gains are not among them: the serial datapath reads them from a memory
    of every loop's (:class:`SharedLoops`)."""
    members = {
        "setpoint": In(plan.in_format.shape),
        "feedback": In(plan.in_format.shape),
        "strobe": In(1),
        "reset": In(1),
        "out": Out(signed(plan.out_width)),
        "valid": Out(1),
        "sat": Out(1),
        "windup": Out(1),
    }
    if not plan.serial:
        members["kp"] = In(plan.gain_format.shape)
        if plan.integral:
            members["ki"] = In(plan.gain_format.shape)
    return wiring.Signature(members)


class SharedLoops(Planned, wiring.Component):
    """One :class:`PI` datapath (a :class:`SerialPI` with a serial plan) evaluating ``n``
    loops of the same plan (the same loop of ``n`` axes), with the per-loop state
    (integrator, output, flags) beside it.

    Each port ``ch[k]`` behaves as a :class:`PI` of its own, with one difference of timing
    (for the serial datapath see the end): loops strobed in the same cycle are taken one
    per cycle in index order, so loop ``k``
    samples its ``setpoint`` and ``feedback`` ``k`` cycles after a common strobe (in general:
    in the first cycle no lower-numbered loop is waiting) and shows its result that many
    cycles later than a :class:`PI` would. With ``n = 1`` it is a :class:`PI` cycle for cycle
    (for strobes at least :attr:`latency` cycles apart: the integrator is not forwarded
    between evaluations in flight together).
    The arithmetic is the :class:`PI`'s, so :mod:`hdl.models.loops` holds per evaluation.

    A loop strobed again while it still waits to be taken is taken once; the loop timer's
    periods are tens of thousands of cycles, the wait at most ``n - 1``.

    With a pipelined plan (:attr:`description.plan.LoopPlan.pipelined`, the 100 MHz build) a
    loop strobed while in reset still takes its cycle (its evaluation is killed in the next
    stage), so the loops of a common strobe are taken exactly in index order whatever their
    resets, and every loop's ``setpoint - feedback`` is formed before the selection.

    Parameters
    ----------
    plan : LoopPlan
        The loops' configuration.
    n : int
        Number of loops served, in [1, 64].

    Members
    -------
    ch : array of ``n`` :func:`loop_signature` ports
        One per loop.
    index : Out(range(n))
        The loop taken in this cycle, if one is (what a datapath working beside this one,
        :class:`hdl.feedforward.FeedforwardTerms`, follows).
    result : Out(signed(out_width))
        The datapath's output of the cycle before: in the cycle a loop's ``valid`` is high
        it is that loop's new ``out`` (in the other cycles, whatever the datapath holds).
    result_index : Out(range(n))
        The loop ``result`` belongs to, in that cycle.
    error, error_valid : Out
        Serial plan only: ``setpoint - feedback`` of the loop ``index`` names, in the cycle
        ``error_valid`` is high (the cycle after its take, for every loop taken).
    take, setpoint : Out
        Serial plan only: ``take`` is high in the cycle a loop is taken (the one ``index``
        names), and ``setpoint`` is then the setpoint it samples (what the speed
        feedforward's datapath, :class:`hdl.feedforward.FeedforwardTerms`, takes as the
        position command, so that it needs no multiplexer of its own).
    kp, ki : In
        Serial plan only, in place of the ports' gains: in the cycle after a take, the gains
        of the loop taken (``ki``: a PI plan only), as they were in the take's cycle. They
        come from a memory of every loop's gains read at ``index``
        (:class:`hdl.registers.StoreFile`), not through a multiplexer of ``n`` registers.

    With a serial plan (:attr:`description.plan.LoopPlan.serial`, the 50 MHz build) one
    loop is evaluated at a time, and every loop strobed is taken, in reset or not (its
    evaluation is then killed): loop ``k`` of a common strobe is taken exactly
    ``k * interval`` cycles after it, and its ``error`` is formed whatever its reset (the
    shared servo's following-error check reads it).
    """

    def __init__(self, *, plan, n):
        if not isinstance(plan, LoopPlan):
            raise TypeError(f"plan must be a LoopPlan, not {plan!r}")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._plan = plan
        self._n = n
        ports = {"ch": Out(loop_signature(plan)).array(n),
                 "index": Out(range(n)),
                 "result": Out(signed(plan.out_width)),
                 "result_index": Out(range(n))}
        if plan.serial:
            ports.update({"error": Out(signed(plan.error_width)), "error_valid": Out(1),
                          "take": Out(1), "setpoint": Out(plan.in_format.shape),
                          "kp": In(plan.gain_format.shape)})
            if plan.integral:
                ports["ki"] = In(plan.gain_format.shape)
        super().__init__(ports)

    @property
    def n(self):
        return self._n

    @property
    def worst_latency(self):
        """Cycles from a common strobe to the last loop's ``valid``."""
        return self._plan.latency + (self._n - 1) * self._plan.interval

    def elaborate(self, platform):
        if self._plan.serial:
            return self._elaborate_serial()
        m = Module()
        plan, n = self._plan, self._n
        m.submodules.core = core = PI(plan=plan, external_state=True)
        ch = self.ch
        latency = plan.latency
        # Per-loop state: the shown output and flags in registers, the integrators (PI only)
        # in a memory (block RAM: no multiplexer). A reset cannot clear a memory word, so a
        # loop's ``cleared`` bit stands for a zero integrator until its next result is
        # written; all are set by the IC's reset.
        outs = [Signal(signed(plan.out_width), name=f"out{k}") for k in range(n)]
        pending = Signal(n)    # strobed, not taken yet

        # Take the lowest-numbered loop that is strobed now or waiting. Pipelined (the
        # 100 MHz build), a loop held in reset is taken too, and its evaluation killed in
        # the next stage like any other of a loop in reset, so that the loops' resets do not
        # sit before the selection of the operands: loop k is then always taken k cycles
        # after a strobe common to all.
        want = Signal(n)
        m.d.comb += want.eq(Cat(*[(ch[k].strobe | pending[k])
                                  if plan.pipelined else
                                  (ch[k].strobe | pending[k]) & ~ch[k].reset
                                  for k in range(n)]))
        issue = Signal()
        index = Signal(range(n))
        m.d.comb += [issue.eq(want.any()), self.index.eq(index)]
        for k in reversed(range(n)):
            with m.If(want[k]):
                m.d.comb += index.eq(k)

        # The index travels with its evaluation, and so does its liveness: a reset of the
        # loop an evaluation belongs to kills it in whichever stage it is, as in a lone PI.
        resets = Cat(*[c.reset for c in ch])
        stage_index, stage_live = [index], [issue]
        for s in range(1, latency):
            nxt, live = Signal(range(n), name=f"index{s}"), Signal(name=f"live{s}")
            m.d.sync += [nxt.eq(stage_index[-1]),
                         live.eq(stage_live[-1] & ~resets.bit_select(stage_index[-1], 1))]
            stage_index.append(nxt)
            stage_live.append(live)

        if plan.pipelined:
            # Every loop's error is formed beside the selection, and the one taken picked.
            m.d.comb += core.error.eq(pick([c.setpoint - c.feedback for c in ch], index))
        m.d.comb += [
            core.setpoint.eq(pick([c.setpoint for c in ch], index)),
            core.feedback.eq(pick([c.feedback for c in ch], index)),
            core.strobe.eq(issue),
            core.reset.eq(0),
            core.kp.eq(pick([c.kp for c in ch], stage_index[1])),
        ]
        if plan.integral:
            read, write, cleared, read_cleared = _integrators(m, core, n)
            # Addressed one cycle before the core adds the integral increment to the word
            # (the cycle after the take, when the gains are read, unless pipelined).
            before = stage_index[core.acc_stage - 1]
            m.d.comb += [read.addr.eq(before), read.en.eq(1)]
            m.d.sync += read_cleared.eq(cleared.bit_select(before, 1))
            m.d.comb += [
                core.ki.eq(pick([c.ki for c in ch], stage_index[1])),
                core.acc_in.eq(Mux(read_cleared, 0, read.data)),
            ]

        done = stage_index[latency - 1]
        m.d.sync += [self.result.eq(core.next_out), self.result_index.eq(done)]
        if plan.integral:
            m.d.comb += [write.addr.eq(done), write.data.eq(core.next_acc)]
        _loop_states(m, plan, ch, core, outs, pending, cleared if plan.integral else None,
                     write if plan.integral else None,
                     taken=lambda k: issue & (index == k),
                     result=lambda k: stage_live[-1] & (done == k) & ~ch[k].reset)
        return m

    def _elaborate_serial(self):
        """The :class:`SerialPI` datapath: one evaluation at a time, so the loop taken is
        held in a register (``current``) for the whole evaluation, and so is its liveness;
        the next waiting loop is taken in the cycle the datapath is free."""
        m = Module()
        plan, n = self._plan, self._n
        m.submodules.core = core = SerialPI(plan=plan)
        ch = self.ch
        outs = [Signal(signed(plan.out_width), name=f"out{k}") for k in range(n)]
        pending = Signal(n)
        # Every loop strobed is taken, in index order, in reset or not (a reset kills the
        # evaluation), so that loop k of a common strobe is taken k evaluations after it.
        want = Signal(n)
        m.d.comb += want.eq(Cat(*[c.strobe | pending[k] for k, c in enumerate(ch)]))
        issue = Signal()
        index = Signal(range(n))
        current = Signal(range(n), name="current")
        live = Signal(name="live")
        m.d.comb += issue.eq(want.any() & ~core.busy)
        for k in reversed(range(n)):
            with m.If(want[k]):
                m.d.comb += index.eq(k)
        resets = Cat(*[c.reset for c in ch])
        current_reset = resets.bit_select(current, 1)
        with m.If(issue):
            m.d.sync += [current.eq(index), live.eq(~resets.bit_select(index, 1))]
        with m.Elif(current_reset):
            m.d.sync += live.eq(0)
        m.d.sync += self.error_valid.eq(issue)
        m.d.comb += self.error.eq(core.error)
        # The loop taken, from its take to its result (what FeedforwardTerms follows).
        m.d.comb += self.index.eq(Mux(issue, index, current))

        m.d.comb += [
            core.setpoint.eq(pick([c.setpoint for c in ch], index)),
            core.feedback.eq(pick([c.feedback for c in ch], index)),
            core.strobe.eq(issue),
            core.kp.eq(self.kp),
            self.take.eq(issue), self.setpoint.eq(core.setpoint),
        ]
        if plan.integral:
            read, write, cleared, read_cleared = _integrators(m, core, n)
            m.d.comb += [read.addr.eq(current), read.en.eq(1)]
            m.d.sync += read_cleared.eq(cleared.bit_select(current, 1))
            m.d.comb += [
                core.ki.eq(self.ki),
                core.acc_in.eq(read.data), core.acc_zero.eq(read_cleared),
                write.addr.eq(current), write.data.eq(core.next_acc),
            ]
        m.d.sync += [self.result.eq(core.next_out), self.result_index.eq(current)]
        done = core.next_valid & live & ~current_reset
        # A held integration keeps the word (and a cleared one stays cleared); a reset does
        # not drop a loop waiting to be taken (it is taken, and its evaluation killed).
        _loop_states(m, plan, ch, core, outs, pending, cleared if plan.integral else None,
                     write if plan.integral else None,
                     taken=lambda k: issue & (index == k),
                     result=lambda k: done & (current == k),
                     keep=core.next_keep if plan.integral else None, reset_drops=False)
        return m


def pick(values, index):
    """``values[index]``, one value per loop or axis that a shared datapath serves: a
    multiplexer, or the one value when there is one."""
    return Array(values)[index] if len(values) > 1 else values[0]


def _integrators(m, core, n):
    """The integrators of ``n`` loops in a memory beside ``core`` (block RAM: no
    multiplexer), and a ``cleared`` bit per loop: a reset cannot clear a memory word, so the
    bit stands for a zero integrator until the loop's next result is written (all set by the
    IC's reset). Returns the read and write ports, ``cleared`` and the register that holds
    the ``cleared`` bit of the word read."""
    m.submodules.integrators = memory = Memory(
        shape=signed(core.accumulator_width), depth=n, init=[])
    read, write = memory.read_port(), memory.write_port()
    cleared = Signal(n, init=(1 << n) - 1)
    read_cleared = Signal()
    return read, write, cleared, read_cleared


def _loop_states(m, plan, ch, core, outs, pending, cleared, write, *, taken, result,
                 keep=None, reset_drops=True):
    """Each loop's own state beside a shared datapath: its waiting bit (cleared by its take
    ``taken(k)``, set by its strobe), its shown output and flags (taken from the datapath's
    ``next_*`` in its result cycle ``result(k)``), its integrator's word and ``cleared``
    bit (written with the result unless ``keep``), and what a reset clears (the waiting
    bit too with ``reset_drops``)."""
    for k, c in enumerate(ch):
        done = result(k)
        with m.If(taken(k)):
            m.d.sync += pending[k].eq(0)
        with m.Elif(c.strobe):
            m.d.sync += pending[k].eq(1)
        m.d.sync += [c.valid.eq(done), c.sat.eq(done & core.next_sat),
                     c.windup.eq(done & core.next_windup)]
        with m.If(done):
            m.d.sync += outs[k].eq(core.next_out)
            if plan.integral:
                written = [write.en.eq(1)], [cleared[k].eq(0)]
                if keep is None:
                    m.d.comb += written[0]
                    m.d.sync += written[1]
                else:
                    with m.If(~keep):
                        m.d.comb += written[0]
                        m.d.sync += written[1]
        with m.If(c.reset):
            m.d.sync += [outs[k].eq(0)] + ([pending[k].eq(0)] if reset_drops else [])
            if plan.integral:
                m.d.sync += cleared[k].eq(1)
        m.d.comb += c.out.eq(outs[k])
