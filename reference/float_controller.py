"""The axis cascade of :mod:`hdl.axis` in float64: the reference the fixed-point IC is
compared against (``motion-ic run --controller float``).

Same structure, same sample instants, same gains, same limits, same anti-windup rule as
the gateware, and no quantization:

* P position loop at every position tick: ``speed_ref = clip(Gp * (command - position))``
  in counts per speed period, ``|speed_ref| <=`` the largest Q15.8 speed reference; with
  speed feedforward ``speed_ref = clip(clip(Gp * e) + clip(Gf * v))``, ``v`` the firmware's
  planned speed or the difference of successive commands over ``pos_ratio`` speed periods;
* PI speed loop at every speed tick on ``speed = position - previous position`` (counts per
  speed period, saturated like the gateware's estimator): output the duty in PWM counts,
  ``|duty| <= duty_max`` (or, with the current loop, a current reference in ADC counts);
* optional PI current loop at every PWM period on the sampled current: output the duty.

A loop's effective gain is ``K * 2**scale_log2`` (see :class:`hdl.loops.PI`), read from the
:class:`description.plan.AxisPlan` that the gateware axis is built from. By default ``K`` is first rounded to its register format,
as :meth:`firmware_model.driver.ICDriver.configure_axis` writes it, so that the float and the
fixed-point controllers differ only by their arithmetic.

Anti-windup (as the gateware): the integrator is clamped to ``+/- out_limit`` and is not
updated in a sample where the output, with the updated integrator, would be past the limit
in the direction the update pushes it.

Deviation from the fixed-point cascade
--------------------------------------
Feed both cascades the same measured positions (and currents). The fixed-point loops form
errors, products and the integrator exactly; they round only the output, to the nearest
output LSB. Hence, while both take the same integrator-hold decisions:

* position loop: ``|d speed_ref| <= q_r / 2`` with ``q_r`` the speed-reference LSB;
* a PI stage whose input differs by at most ``b_j`` at its ``j``-th sample deviates at its
  ``k``-th sample by at most ``q / 2 + Kp b_k + Ki sum_{j<=k} b_j`` (clamp and clip are
  1-Lipschitz, so they do not widen the bound);
* so the duty after ``k`` speed ticks: ``1/2 + (Kp + k Ki) q_r / 2`` PWM counts, and with the
  current loop after ``m`` current samples ``1/2 + (Kpc + m Kic) B_ref``, ``B_ref`` the
  current-reference bound of the speed stage.

:meth:`FloatCascade.speed_ref_bound` and :meth:`FloatCascade.duty_bound` return these. When
the gains are exact binary fractions and no error needs rounding the two cascades are equal
sample for sample.
"""

from dataclasses import dataclass

from description.formats import GAIN_FORMAT
from description.regmap import FF_SOURCES


__all__ = ["FloatLoopStep", "FloatPI", "FloatCascade", "float_cascades"]


@dataclass(frozen=True)
class FloatLoopStep:
    """One evaluation of a :class:`FloatPI`.

    Attributes
    ----------
    out : float
        Output in output units (counts per speed period, PWM counts or ADC counts).
    sat : bool
        The output was clipped to ``+/- out_limit``.
    windup : bool
        The integrator was clamped or held.
    """

    out: float
    sat: bool
    windup: bool


def _clip(value, limit):
    if value > limit:
        return limit, True
    if value < -limit:
        return -limit, True
    return value, False


class FloatPI:
    """Float twin of one :class:`hdl.loops.PI`.

    Parameters
    ----------
    pi : hdl.loops.PI
        The gateware loop mirrored: scaling, output LSB, limit and integral path.
    kp, ki : float
        Gain register values ``K`` (``ki`` ignored without an integral path).
    register_gains : bool
        Round ``K`` to the loop's gain format first (the value the IC holds).

    Attributes
    ----------
    kp, ki : float
        Effective gains, output units per input unit (``K * 2**scale_log2``).
    out_limit : float
        Output limit, output units.
    out_lsb : float
        LSB of the gateware's output, output units.
    integrator : float
        Integral state, output units.
    """

    def __init__(self, pi, kp, ki=0.0, *, name="loop", register_gains=True):
        def effective(what, value):
            if register_gains:
                fmt = pi.gain_format
                value = fmt.from_raw(fmt.quantize(f"{name} {what}", value))
            else:
                value = float(value)
            return value * 2.0 ** pi.scale_log2
        self.integral = pi.integral
        self.kp = effective("kp", kp)
        self.ki = effective("ki", ki) if pi.integral else 0.0
        self.out_lsb = 2.0 ** -pi.out_frac_bits
        self.out_limit = pi.out_limit * self.out_lsb
        self.integrator = 0.0

    def reset(self):
        self.integrator = 0.0

    def step(self, setpoint, feedback):
        """Evaluate once; returns :class:`FloatLoopStep`."""
        error = float(setpoint) - float(feedback)
        proportional = self.kp * error
        if not self.integral:
            out, sat = _clip(proportional, self.out_limit)
            return FloatLoopStep(out, sat, False)
        increment = self.ki * error
        candidate, clamped = _clip(self.integrator + increment, self.out_limit)
        trial = proportional + candidate
        pushes_further = (trial > self.out_limit and increment > 0) or \
                         (trial < -self.out_limit and increment < 0)
        if not pushes_further:
            self.integrator = candidate
        out, sat = _clip(proportional + self.integrator, self.out_limit)
        return FloatLoopStep(out, sat, clamped or pushes_further)

    def bound(self, input_bounds):
        """Output deviation bound from the fixed-point loop after ``len(input_bounds)``
        samples, whose inputs differed by at most ``input_bounds[j]`` (module docstring)."""
        input_bounds = list(input_bounds)
        last = input_bounds[-1] if input_bounds else 0.0
        return 0.5 * self.out_lsb + abs(self.kp) * last + abs(self.ki) * sum(input_bounds)


class FloatCascade:
    """Position, speed (and current) loops of one axis in float64.

    Parameters
    ----------
    axis : description.plan.AxisPlan
        The plan of the gateware axis mirrored (its ``pos_loop``, ``spd_loop``, ``cur_loop``
        and ``speed_estimator``).
    kp_pos, kp_spd, ki_spd : float
        Gain register values.
    kp_cur, ki_cur : float or None
        Current-loop gains; required exactly when the axis has the current loop.
    register_gains : bool
        See :class:`FloatPI`.
    turn : int
        The axis's place in the order in which the shared servo's datapaths take the axes
        (:meth:`description.plan.ICPlan.loop_turn`; 0 for a lone axis): each loop answers
        that many of its datapath's :attr:`~description.plan.LoopPlan.interval` later than
        a lone axis's (:meth:`description.plan.ICPlan.loop_offset`), which adds to the
        latencies below.
    feedforward : str
        The speed feedforward source (a key of :data:`description.regmap.FF_SOURCES`):
        ``"off"``, ``"firmware"`` (the speed :meth:`pos_tick` is given) or ``"ic"`` (the
        difference of successive commands at closed ticks, as the IC forms it).
    ff_gain : float
        Feedforward gain register value, rounded to its format with ``register_gains``.

    Attributes
    ----------
    speed_ref : float
        Last speed reference, counts per speed period.
    speed : float
        Last speed estimate, counts per speed period.
    current_ref : float or None
        Last current reference, ADC counts (current loop only).
    duty : float
        Last duty, PWM counts.

    Raises
    ------
    ValueError
        A gain does not fit its register format, or current gains missing / not wanted.
    """

    def __init__(self, axis, kp_pos, kp_spd, ki_spd, kp_cur=None, ki_cur=None, *,
                 register_gains=True, turn=0, feedforward="off", ff_gain=1.0):
        has_cur = axis.cur_loop is not None
        if has_cur and (kp_cur is None or ki_cur is None):
            raise ValueError("kp_cur and ki_cur are required: the axis has the current loop")
        if not has_cur and (kp_cur is not None or ki_cur is not None):
            raise ValueError("kp_cur and ki_cur must be None: the axis has no current loop")
        if isinstance(turn, bool) or not isinstance(turn, int) or turn < 0:
            raise ValueError(f"turn must be an integer >= 0, not {turn!r}")
        self._axis = axis
        self._turn = turn
        self.pos_loop = FloatPI(axis.pos_loop, kp_pos, name="position loop",
                                register_gains=register_gains)
        self.spd_loop = FloatPI(axis.spd_loop, kp_spd, ki_spd, name="speed loop",
                                register_gains=register_gains)
        self.cur_loop = (FloatPI(axis.cur_loop, kp_cur, ki_cur, name="current loop",
                                 register_gains=register_gains) if has_cur else None)
        if feedforward not in FF_SOURCES:
            raise ValueError(f"feedforward must be one of {', '.join(FF_SOURCES)}, "
                             f"not {feedforward!r}")
        self.feedforward = feedforward
        if register_gains:
            ff_gain = GAIN_FORMAT.from_raw(GAIN_FORMAT.quantize("feedforward gain", ff_gain))
        self.ff_gain = float(ff_gain)
        self._pos_ratio = axis.pos_ratio
        fmt = axis.speed_estimator.speed_format
        self._speed_min, self._speed_max = fmt.min, fmt.max
        self.reset()

    @property
    def speed_latency(self):
        """Cycles from a speed tick to the gateware's new speed-loop output."""
        axis = self._axis
        return (axis.speed_estimator.latency + axis.spd_out_latency
                + self._turn * axis.spd_loop.interval)

    @property
    def position_latency(self):
        """Cycles from a position tick to the gateware's new speed reference."""
        return self._axis.speed_ref_latency + self._turn * self._axis.pos_loop.interval

    @property
    def current_latency(self):
        """Cycles from the PWM period's current sample to the gateware's new duty (the
        sample is registered one cycle before the loop is strobed)."""
        if self.cur_loop is None:
            raise ValueError("the axis has no current loop")
        return 1 + self._axis.cur_loop.latency + self._turn * self._axis.cur_loop.interval

    def reset(self, position=0.0):
        """Clear the loops; ``position`` is the speed estimator's previous sample (0 after
        the IC's reset)."""
        for loop in (self.pos_loop, self.spd_loop, self.cur_loop):
            if loop is not None:
                loop.reset()
        self._previous = float(position)
        self.speed_ref = 0.0
        self.speed = 0.0
        self.current_ref = 0.0 if self.cur_loop is not None else None
        self.duty = 0.0
        self.events = {}
        self._last_command = None
        self._torque = 0.0

    def pos_tick(self, position, command, feedforward=0.0, torque=0.0):
        """Position loop on the position sample of this tick, plus the speed feedforward;
        returns the speed reference, counts per speed period.

        ``feedforward`` is the firmware's speed, counts per speed period (used with
        ``feedforward="firmware"``); ``torque`` the torque feedforward taken with the
        command (``TRQ_FF``, unrounded), added to the speed loop's output from the next
        speed tick on, the sum clipped to the loop's limit."""
        self._torque = float(torque)
        step = self.pos_loop.step(command, position)
        if self.feedforward == "ic":
            last = self._last_command
            v = 0.0 if last is None else (float(command) - last) / self._pos_ratio
        elif self.feedforward == "firmware":
            v = float(feedforward)
        else:
            v = 0.0
        self._last_command = float(command)
        limit = self.pos_loop.out_limit
        term, term_sat = _clip(self.ff_gain * v, limit)
        self.speed_ref, sum_sat = _clip(step.out + term, limit)
        self.events = {"pos_sat": step.sat, "ff_sat": term_sat or sum_sat}
        return self.speed_ref

    def speed_tick(self, position, speed_ref=None):
        """Speed estimate and speed loop; returns the duty in PWM counts (with the current
        loop: the current reference in ADC counts).

        Parameters
        ----------
        position : float
            Encoder position at the speed tick, counts.
        speed_ref : float, optional
            Speed command (speed mode); by default the position loop's output.
        """
        position = float(position)
        raw = position - self._previous
        self._previous = position
        self.speed = min(max(raw, self._speed_min), self._speed_max)
        ref = self.speed_ref if speed_ref is None else float(speed_ref)
        step = self.spd_loop.step(ref, self.speed)
        out, trq_sat = _clip(step.out + self._torque, self.spd_loop.out_limit)
        self.events = {"spd_sat": step.sat, "spd_windup": step.windup,
                       "spd_overflow": self.speed != raw, "ff_sat": trq_sat}
        if self.cur_loop is None:
            self.duty = out
        else:
            self.current_ref = out
        return out

    def current_tick(self, current):
        """Current loop on this PWM period's current sample (ADC counts); returns the duty."""
        if self.cur_loop is None:
            raise ValueError("the axis has no current loop")
        step = self.cur_loop.step(self.current_ref, current)
        self.events = {"cur_sat": step.sat, "cur_windup": step.windup}
        self.duty = step.out
        return self.duty

    # ------------------------------------------------------------------ deviation bounds
    def speed_ref_bound(self):
        """Largest ``|speed_ref - fixed-point speed_ref|``, counts per speed period."""
        return self.pos_loop.bound([0.0])

    def duty_bound(self, speed_ticks, current_ticks=None):
        """Largest ``|duty - fixed-point duty|`` (PWM counts) after ``speed_ticks`` speed
        ticks (and ``current_ticks`` current samples with the current loop) from a common
        reset, for the same measured inputs and the same hold decisions."""
        speed_out = self.spd_loop.bound([self.speed_ref_bound()] * int(speed_ticks))
        if self.cur_loop is None:
            return speed_out
        if current_ticks is None:
            raise ValueError("current_ticks is required: the axis has the current loop")
        return self.cur_loop.bound([speed_out] * int(current_ticks))


def float_cascades(plan, gains, *, register_gains=True, feedforward="off", ff_gain=1.0):
    """One :class:`FloatCascade` per axis of the IC of ``plan``.

    Parameters
    ----------
    plan : description.plan.ICPlan
        The IC's plan: ``n_axes`` axes, each built from ``plan.axis``.
    gains : sequence of firmware_model.scenarios.AxisGains
        One per axis (objects with ``kp_pos``, ``kp_spd``, ``ki_spd``, ``kp_cur``,
        ``ki_cur``).
    register_gains : bool
        See :class:`FloatPI`.
    feedforward, ff_gain
        Every axis's speed feedforward, see :class:`FloatCascade`.

    Returns
    -------
    tuple of FloatCascade

    Raises
    ------
    ValueError
        Not one gain set per axis, or a gain the cascade rejects.
    """
    gains = tuple(gains)
    if len(gains) != plan.n_axes:
        raise ValueError(f"gains must hold one set per axis ({plan.n_axes}), got {len(gains)}")
    return tuple(FloatCascade(plan.axis, g.kp_pos, g.kp_spd, g.ki_spd, g.kp_cur, g.ki_cur,
                              register_gains=register_gains, turn=plan.loop_turn(n),
                              feedforward=feedforward, ff_gain=ff_gain)
                 for n, g in enumerate(gains))
