"""Plans: the frozen, validated configuration of the IC and of each of its blocks.

A plan holds what a block is built from (clock, rates, widths, formats) and what follows from
it (periods, limits, shifts, latencies) as read-only properties. The gateware
(:mod:`hdl`) takes a plan and builds exactly that; the bit-true models, the float cascade,
the firmware model, the reports, the Verilog headers and the command line read the same plan
and never a half-built Elaboratable. Nothing here imports Amaranth.

The plans nest as the IC does::

    ICPlan
      timer: TimerPlan              one loop timer for every axis
      axis: AxisPlan                every axis is built from the same plan
        pwm: PWMPlan
        qep: QEPPlan
        speed_estimator: SpeedPlan
        pos_loop, spd_loop, cur_loop: LoopPlan
      regmap: RegisterMap

Validation errors are ``ValueError`` naming the parameter and its allowed range, worded as
the blocks have always worded them.
"""

import math
import numbers
from dataclasses import dataclass, field
from types import MappingProxyType

from .fixed import Q, QFormat
from .formats import (ADC_BITS, CURRENT_FORMAT, GAIN_FORMAT, ILLEGAL_COUNT_WIDTH,
                      POSITION_FORMAT, SPEED_REF_FORMAT)
from .regmap import RegisterMap, ik_registers


__all__ = [
    "DEFAULT_CLOCK_HZ", "CLOCKS_HZ", "MAX_AXES", "SYNC_STAGES", "IK_VARIANTS",
    "ClockPlan", "PWMPlan", "LoopPlan", "QEPPlan", "SpeedPlan", "TimerPlan", "AxisPlan", "ICPlan",
]

#: System clock of seed 003's IC, Hz: every rate of the seed divides it exactly.
DEFAULT_CLOCK_HZ = 50e6

#: System clocks the IC builds for, Hz: seed 003's 50 MHz and twice it. At each, every
#: period of the seed (loop ticks, PWM carrier, dead band, glitch filter) is a whole number
#: of cycles of the same length in time (:class:`ClockPlan`).
CLOCKS_HZ = (50e6, 100e6)

#: Most axes one IC carries (the register map's axis blocks).
MAX_AXES = 8

#: Number of flip-flops in each encoder pin synchroniser.
SYNC_STAGES = 2


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _frozen_set(obj, **values):
    for name, value in values.items():
        object.__setattr__(obj, name, value)


# --- the clock ------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClockPlan:
    """Everything that is counted in clock cycles, derived from the system clock in one
    place so that the IC behaves the same in time at every clock of :data:`CLOCKS_HZ`.

    Seed 003's figures are those at :data:`DEFAULT_CLOCK_HZ`; at ``clk_freq = 2**k *
    DEFAULT_CLOCK_HZ`` (:attr:`ratio_log2` ``= k``):

    * the speed loop ticks every ``2**(15 + k)`` cycles (1525.88 Hz) and the position loop
      every two of them (762.94 Hz);
    * the PWM carrier's half period is ``1389 * 2**k`` cycles (17,998.56 Hz) and the dead
      band ``64 * 2**k`` cycles (1.28 us);
    * the encoder glitch filter takes ``4 * 2**k`` samples (80 ns): it rejects the same
      glitches and passes the same edge rate, so the count does not depend on the clock
      (the decoder's latency in time is then shorter only by its synchroniser and decode
      flops);
    * the loops' gains: the speed estimate is counts per speed period, the same in time, so
      the position loop's gain (count of error -> speed reference) does not change; a duty
      count is ``2**-k`` times the on-time it is at 50 MHz, so a loop whose output is a
      duty (the speed loop without the current loop, the current loop) takes ``k`` more
      in its ``scale_log2``. The integrators are stepped once per tick, and the ticks keep
      their rate, so the same gain registers give the same loop in time.

    Cycle counts that only order events within a tick (the position tick's 8-cycle lead,
    the pipelines' latencies) stay counts.

    Parameters
    ----------
    clk_freq : float
        System clock, Hz: one of :data:`CLOCKS_HZ`.
    """

    clk_freq: float = DEFAULT_CLOCK_HZ

    #: The figures at :data:`DEFAULT_CLOCK_HZ`, in cycles (seed 003).
    BASE_SPEED_LOG2 = 15
    BASE_DEAD_TIME = 64
    BASE_QEP_FILTER = 4
    BASE_SPD_SCALE_LOG2 = 5
    BASE_CUR_SCALE_LOG2 = 0
    PWM_FREQ = 18e3

    def __post_init__(self):
        clk_freq = self.clk_freq
        allowed = ", ".join(f"{c / 1e6:g}e6" for c in CLOCKS_HZ)
        if (isinstance(clk_freq, bool) or not isinstance(clk_freq, numbers.Real)
                or not math.isfinite(clk_freq) or float(clk_freq) not in CLOCKS_HZ):
            raise ValueError(
                f"clk_freq must be one of {allowed} Hz (seed 003's 50 MHz times a power of "
                f"two, at which the loop ticks, the PWM carrier, the dead band and the "
                f"glitch filter are whole cycles of the same length in time), "
                f"not {clk_freq!r}")
        _frozen_set(self, clk_freq=float(clk_freq))
        # Every derived period must be the 50 MHz one scaled exactly.
        base = round(DEFAULT_CLOCK_HZ / (2 * self.PWM_FREQ))
        if round(self.clk_freq / (2 * self.PWM_FREQ)) != base << self.ratio_log2:
            raise ValueError(f"clk_freq {clk_freq!r} Hz does not give the PWM half period "
                             f"{base} * {self.ratio} cycles; it must be one of {allowed} Hz")

    @property
    def ratio_log2(self):
        """``k``: the clock is ``2**k`` times :data:`DEFAULT_CLOCK_HZ`."""
        return round(math.log2(self.clk_freq / DEFAULT_CLOCK_HZ))

    @property
    def ratio(self):
        return 1 << self.ratio_log2

    @property
    def speed_log2(self):
        """The speed loop's period, ``2**speed_log2`` cycles."""
        return self.BASE_SPEED_LOG2 + self.ratio_log2

    @property
    def dead_time(self):
        """Dead band, cycles (1.28 us)."""
        return self.BASE_DEAD_TIME * self.ratio

    @property
    def qep_filter(self):
        """Glitch-filter length, samples of the clock (80 ns)."""
        return self.BASE_QEP_FILTER * self.ratio

    def spd_scale_log2(self, current_loop):
        """The speed loop's gain scaling: its output is a duty, in cycles, unless it
        commands the current loop (ADC counts)."""
        return self.BASE_SPD_SCALE_LOG2 + (0 if current_loop else self.ratio_log2)

    @property
    def cur_scale_log2(self):
        """The current loop's gain scaling (its output is a duty)."""
        return self.BASE_CUR_SCALE_LOG2 + self.ratio_log2

    def ik_defaults(self):
        """The IK unit's pipelining for this clock (:class:`hdl.ik.IKPlan` parameters):
        the seed's three micro-rotations and root digits per cycle at 50 MHz; above it
        one of each and the ``pipelined`` registers, so that every stage is one carry
        chain and its decision (the arithmetic is the same, the latency in cycles
        longer)."""
        if self.ratio_log2 == 0:
            return {}
        return {"iterations_per_cycle": 1, "sqrt_steps_per_cycle": 1, "pipelined": True}

    @property
    def loop_pipelined(self):
        """Whether the loops' datapaths are cut for this clock (:attr:`LoopPlan.pipelined`):
        above 50 MHz, where a multiplier behind its operand selection, or a wide sum and
        the comparison that follows it, no longer fit in one cycle."""
        return self.ratio_log2 > 0

    def axis_defaults(self, current_loop):
        """The :class:`AxisPlan` parameters that follow from the clock."""
        return {"dead_time": self.dead_time, "qep_filter": self.qep_filter,
                "spd_scale_log2": self.spd_scale_log2(current_loop),
                "cur_scale_log2": self.cur_scale_log2}

    @property
    def parameters(self):
        return {"clk_freq": self.clk_freq, "speed_log2": self.speed_log2,
                "dead_time": self.dead_time, "qep_filter": self.qep_filter}


# --- PWM ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PWMPlan:
    """Triangle-carrier PWM with dead band (:class:`hdl.pwm.PWM`).

    Parameters
    ----------
    clk_freq : float
        System clock in Hz, in (0, inf).
    freq : float
        Requested carrier frequency in Hz, in ``(0, clk_freq / 4]``; the carrier runs at
        :attr:`freq_actual`.
    dead_time : int
        Dead band in clock cycles, in ``[1, half_period - 1]``.
    """

    clk_freq: float = DEFAULT_CLOCK_HZ
    freq: float = 18e3
    dead_time: int = 64

    def __post_init__(self):
        clk_freq = self.clk_freq
        if isinstance(clk_freq, bool) or not isinstance(clk_freq, numbers.Real) \
                or not math.isfinite(clk_freq) or clk_freq <= 0:
            raise ValueError(f"clk_freq must be a positive finite frequency in Hz, in (0, inf), "
                             f"not {clk_freq!r}")
        clk_freq = float(clk_freq)
        freq, freq_max = self.freq, clk_freq / 4
        if (isinstance(freq, bool) or not isinstance(freq, numbers.Real)
                or not math.isfinite(freq) or not 0 < freq <= freq_max):
            raise ValueError(f"freq must be in (0, {freq_max!r}] Hz (at most clk_freq / 4, two "
                             f"counts per half period), not {freq!r}")
        freq = float(freq)
        half_period = round(clk_freq / (2 * freq))
        dead_time = self.dead_time
        if not _is_int(dead_time) or not 1 <= dead_time <= half_period - 1:
            raise ValueError(f"dead_time must be an integer number of cycles in "
                             f"[1, {half_period - 1}] (below half_period = "
                             f"{half_period} at freq = {freq!r} Hz), "
                             f"not {dead_time!r}")
        _frozen_set(self, clk_freq=clk_freq, freq=freq)

    @property
    def half_period(self):
        """Carrier peak ``P`` in counts: ``round(clk_freq / (2*freq))``."""
        return round(self.clk_freq / (2 * self.freq))

    @property
    def period(self):
        """Carrier period in clock cycles, ``2*P``."""
        return 2 * self.half_period

    @property
    def freq_actual(self):
        """Carrier frequency in Hz that the block produces, ``clk_freq / period``."""
        return self.clk_freq / self.period

    @property
    def duty_max(self):
        """Largest duty magnitude, ``P``: full on-time."""
        return self.half_period

    @property
    def duty_width(self):
        """Width of the signed duty input: ``+/-P`` plus one guard bit, so a command up to
        about twice full scale reaches the saturation logic and raises ``duty_clip``."""
        return self.half_period.bit_length() + 2

    @property
    def duty_format(self):
        """:class:`QFormat` of the duty input (whole carrier counts)."""
        return Q(self.duty_width - 1, 0)

    @property
    def carrier_width(self):
        """Width of the unsigned carrier, 0 .. P."""
        return self.half_period.bit_length()

    @property
    def latency(self):
        """Worst-case cycles from a duty change to the start of the period it governs."""
        return self.period

    @property
    def parameters(self):
        return {"clk_freq": self.clk_freq, "freq": self.freq, "dead_time": self.dead_time}


# --- loops ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class LoopPlan:
    """One fixed-point PI (or P) loop (:class:`hdl.loops.PI`); the arithmetic is in the
    docstring of :mod:`hdl.loops`.

    Parameters
    ----------
    in_format : QFormat
        Format of setpoint and feedback (signed).
    out_limit : int
        Symmetric output limit in raw output units.
    out_frac_bits : int
        Fraction bits of the output.
    scale_log2 : int
        Fixed gain scaling: a gain register holding ``K`` acts as ``K * 2**scale_log2``
        output units per input unit.
    gain_format : QFormat
        Unsigned format of the gains.
    integral : bool
        PI (True) or P (False).
    pipelined : bool
        Cut the datapath so that every stage is one multiplier or one carry chain and its
        decision (the 100 MHz build, :meth:`ClockPlan.loop_pipelined`): a register on the
        operands after their selection, the products split into 17-bit limbs of the error
        and summed one stage later, and a register after each of the three wide sums (the
        integration trial, the anti-windup trial output, the output sum), the anti-windup
        decision registered before it selects the integrator, and the rounded output and
        its limit comparisons registered before the clip selects. The arithmetic is the
        same; :attr:`latency` is longer.
    serial : bool
        One adder for all the sums and comparisons, a step per cycle
        (:class:`hdl.loops.SerialPI`: the datapath of the loops the axes share at seed 003's
        clock, :class:`hdl.loops.SharedLoops`). The arithmetic is the same; :attr:`latency`
        is longer and the datapath takes one loop per :attr:`interval`. Not with
        ``pipelined``.
    """

    in_format: QFormat
    out_limit: int
    out_frac_bits: int = 0
    scale_log2: int = 0
    gain_format: QFormat = GAIN_FORMAT
    integral: bool = True
    pipelined: bool = False
    serial: bool = False

    def __post_init__(self):
        in_format, gain_format, out_limit = self.in_format, self.gain_format, self.out_limit
        if not isinstance(in_format, QFormat) or not in_format.signed:
            raise ValueError(f"in_format must be a signed QFormat, not {in_format!r}")
        if not isinstance(gain_format, QFormat) or gain_format.signed:
            raise ValueError(f"gain_format must be an unsigned QFormat, not {gain_format!r}")
        if not isinstance(out_limit, int) or not 1 <= out_limit < 2 ** 40:
            raise ValueError(f"out_limit must be an integer in [1, 2**40), not {out_limit!r}")
        finest = in_format.frac_bits + gain_format.frac_bits - self.out_frac_bits
        if finest - self.scale_log2 < 0:
            raise ValueError(
                f"scale_log2 must be <= {finest} "
                f"for these formats (the output cannot be finer than the product), "
                f"not {self.scale_log2!r}")
        if self.serial and self.pipelined:
            raise ValueError("a loop is serial or pipelined, not both")
        _frozen_set(self, integral=bool(self.integral), pipelined=bool(self.pipelined),
                    serial=bool(self.serial))

    @property
    def shift(self):
        """Right shift from product units to output units."""
        return (self.in_format.frac_bits + self.gain_format.frac_bits - self.out_frac_bits
                - self.scale_log2)

    @property
    def out_width(self):
        """Width of the output: the smallest signed width holding ``+/- out_limit``."""
        return self.out_limit.bit_length() + 1

    @property
    def error_width(self):
        return self.in_format.width + 1

    @property
    def product_width(self):
        return self.error_width + self.gain_format.width + 1

    @property
    def integrator_limit(self):
        """Integrator clamp in product units."""
        return self.out_limit << self.shift

    @property
    def latency(self):
        """Cycles from ``strobe`` to ``valid``: error, products, (integration candidate,
        anti-windup decision,) output register -- the pipeline :class:`hdl.loops.PI`
        builds. With :attr:`pipelined`: error, operands, partial products, products,
        (integration trial, candidate, trial output, anti-windup decision, kept
        integrator, output sum,) rounded output and its limit comparisons, output
        register. With :attr:`serial` (:class:`hdl.loops.SerialPI`): the error, the
        products, a cycle per pass through the adder (nine for a PI, three for a P loop)
        and the output register."""
        if self.serial:
            return 12 if self.integral else 5
        if self.pipelined:
            return 12 if self.integral else 6
        return 5 if self.integral else 3

    @property
    def parameters(self):
        return {"in_format": str(self.in_format), "out_limit": self.out_limit,
                "out_frac_bits": self.out_frac_bits, "scale_log2": self.scale_log2,
                "gain_format": str(self.gain_format), "integral": self.integral,
                **({"pipelined": True} if self.pipelined else {}),
                **({"serial": True} if self.serial else {})}

    @property
    def interval(self):
        """Cycles between two loops' takes of a datapath that several loops share: the
        :attr:`latency` when :attr:`serial` (one evaluation at a time), else 1."""
        return self.latency if self.serial else 1


# --- QEP and speed --------------------------------------------------------------------------

#: Accepted range of the QEP's ``filter_len`` (the counter is at most 8 bits wide).
FILTER_LEN_RANGE = range(1, 256)
#: Accepted range of a position width.
WIDTH_RANGE = range(2, 65)


def _check_width(name, width):
    if not isinstance(width, int) or width not in WIDTH_RANGE:
        raise ValueError(f"{name} must be an integer number of bits in "
                         f"[{WIDTH_RANGE.start}, {WIDTH_RANGE.stop - 1}], not {width!r}")


def check_filter_len(filter_len):
    """The glitch filter's length check, shared by :class:`QEPPlan` and the filter block."""
    if not isinstance(filter_len, int) or filter_len not in FILTER_LEN_RANGE:
        raise ValueError(f"filter_len must be an integer number of samples in "
                         f"[{FILTER_LEN_RANGE.start}, {FILTER_LEN_RANGE.stop - 1}], "
                         f"not {filter_len!r}")


@dataclass(frozen=True)
class QEPPlan:
    """Quadrature encoder interface (:class:`hdl.qep.QEP`).

    Parameters
    ----------
    filter_len : int
        Consecutive identical synchronised samples needed to accept a pin change, [1, 255].
    width : int
        Width of the signed position counter, [2, 64].
    pipelined : bool
        Keep "the position sits on a limit" in two flags beside the counter (the 100 MHz
        build), so that the saturation test does not wait for the +/-1 adder's carry; the
        outputs are the same cycle for cycle. Without it the test is the sum's sign, which
        is smaller.
    """

    filter_len: int = 4
    width: int = POSITION_FORMAT.width
    pipelined: bool = False

    def __post_init__(self):
        check_filter_len(self.filter_len)
        _check_width("width", self.width)
        _frozen_set(self, pipelined=bool(self.pipelined))

    @property
    def position_format(self):
        """:class:`QFormat` of the position: whole counts, ``width`` bits signed."""
        return Q(self.width - 1, 0)

    @property
    def latency(self):
        """Cycles from a raw pin change to the position change: ``SYNC_STAGES`` synchroniser
        flops, ``filter_len`` filter samples and one decode register."""
        return SYNC_STAGES + self.filter_len + 1

    @property
    def illegal_count_max(self):
        """Value at which the illegal-transition counter saturates."""
        return (1 << ILLEGAL_COUNT_WIDTH) - 1

    @property
    def parameters(self):
        return {"filter_len": self.filter_len, "width": self.width,
                **({"pipelined": True} if self.pipelined else {})}


@dataclass(frozen=True)
class SpeedPlan:
    """Count difference between speed-loop strobes (:class:`hdl.speed.SpeedEstimator`).

    Parameters
    ----------
    pos_width : int
        Width of the signed position input, [2, 64].
    width : int
        Width of the signed speed output, [2, ``pos_width + 1``].
    pipelined : bool
        Register the exact difference before it is saturated (the 100 MHz build: the
        subtraction's carry and the saturation are then one clock period each). The speed
        appears one cycle later; what it holds is the same.
    shared : bool
        One subtractor estimates every axis's speed in turn, one axis a cycle
        (:class:`hdl.speed.SpeedEstimates`, the shared servo at seed 003's clock): axis
        ``k`` samples its position ``k`` cycles after the strobe, and its speed is out
        :attr:`latency` cycles after that sample. Not with ``pipelined``.
    """

    pos_width: int = POSITION_FORMAT.width
    width: int = 16
    pipelined: bool = False
    shared: bool = False

    def __post_init__(self):
        _check_width("pos_width", self.pos_width)
        if not isinstance(self.width, int) or not 2 <= self.width <= self.pos_width + 1:
            raise ValueError(f"width must be an integer number of bits in "
                             f"[2, {self.pos_width + 1}] (pos_width + 1), not {self.width!r}")
        if self.shared and self.pipelined:
            raise ValueError("a speed estimate is shared or pipelined, not both")
        _frozen_set(self, pipelined=bool(self.pipelined), shared=bool(self.shared))

    @property
    def speed_format(self):
        """:class:`QFormat` of the speed: whole counts per speed period."""
        return Q(self.width - 1, 0)

    @property
    def latency(self):
        """Cycles from the strobe to ``valid``: the speed register, and with
        :attr:`pipelined` the difference register before it; :attr:`shared`: from axis
        ``k``'s sample (``k`` cycles after the strobe), the sample's register and the speed
        register."""
        return 2 if self.pipelined or self.shared else 1

    @property
    def parameters(self):
        return {"pos_width": self.pos_width, "width": self.width,
                **({"pipelined": True} if self.pipelined else {}),
                **({"shared": True} if self.shared else {})}


# --- loop timer -----------------------------------------------------------------------------

#: Accepted range of ``speed_log2``.
SPEED_LOG2_RANGE = range(4, 33)
#: Accepted range of ``pos_ratio``.
POS_RATIO_RANGE = range(1, 1025)


@dataclass(frozen=True)
class TimerPlan:
    """Speed- and position-loop strobes from one counter (:class:`hdl.timers.LoopTimer`).

    Parameters
    ----------
    clk_freq : float
        System clock in Hz, > 0.
    speed_log2 : int
        The speed loop runs every ``2**speed_log2`` cycles, [4, 32].
    pos_ratio : int
        Speed ticks per position tick, [1, 1024].
    pos_lead : int
        Cycles by which the position tick precedes the speed tick it feeds,
        [0, ``2**speed_log2 - 1``].
    """

    clk_freq: float = DEFAULT_CLOCK_HZ
    speed_log2: int = 15
    pos_ratio: int = 2
    pos_lead: int = 8

    def __post_init__(self):
        clk_freq = self.clk_freq
        if (not isinstance(clk_freq, numbers.Real) or isinstance(clk_freq, bool)
                or not math.isfinite(clk_freq) or clk_freq <= 0):
            raise ValueError(f"clk_freq must be a finite frequency in Hz > 0, not {clk_freq!r}")
        if not isinstance(self.speed_log2, int) or self.speed_log2 not in SPEED_LOG2_RANGE:
            raise ValueError(f"speed_log2 must be an integer in "
                             f"[{SPEED_LOG2_RANGE.start}, {SPEED_LOG2_RANGE.stop - 1}], "
                             f"not {self.speed_log2!r}")
        if not isinstance(self.pos_ratio, int) or self.pos_ratio not in POS_RATIO_RANGE:
            raise ValueError(f"pos_ratio must be an integer number of speed ticks in "
                             f"[{POS_RATIO_RANGE.start}, {POS_RATIO_RANGE.stop - 1}], "
                             f"not {self.pos_ratio!r}")
        speed_period = 1 << self.speed_log2
        if not isinstance(self.pos_lead, int) or not 0 <= self.pos_lead < speed_period:
            raise ValueError(f"pos_lead must be an integer number of cycles in "
                             f"[0, {speed_period - 1}] (one speed period), not {self.pos_lead!r}")
        _frozen_set(self, clk_freq=float(clk_freq))

    @property
    def speed_period(self):
        """Cycles between speed ticks."""
        return 1 << self.speed_log2

    @property
    def pos_period(self):
        """Cycles between position ticks."""
        return self.speed_period * self.pos_ratio

    @property
    def speed_hz(self):
        """Speed-loop rate in Hz."""
        return self.clk_freq / self.speed_period

    @property
    def pos_hz(self):
        """Position-loop rate in Hz."""
        return self.clk_freq / self.pos_period

    @property
    def parameters(self):
        return {"clk_freq": self.clk_freq, "speed_log2": self.speed_log2,
                "pos_ratio": self.pos_ratio}


# --- axis -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class AxisPlan:
    """One servo axis (:class:`hdl.axis.Axis`): QEP, speed estimator, P position loop, PI
    speed loop, optional PI current loop, PWM.

    Parameters
    ----------
    clk_freq : float
        System clock in Hz.
    pwm_freq : float
        PWM carrier frequency in Hz.
    dead_time : int
        Inverter dead band in clock cycles.
    qep_filter : int
        Encoder glitch-filter length in cycles.
    speed_width : int
        Width of the speed estimate (counts per speed period).
    pos_scale_log2, spd_scale_log2, cur_scale_log2 : int
        Fixed gain scaling of the position, speed and current loops.
    current_loop : bool
        Give the axis the inner PI current loop; the speed loop then commands a current.
    current_limit : int
        Current reference limit in ADC counts (current loop only).
    pos_ratio : int
        Speed ticks per position tick (the loop timer's, :attr:`TimerPlan.pos_ratio`): the
        feedforward the IC computes, a position command's difference per position tick, is
        a speed in counts per ``pos_ratio`` speed periods. A power of two in [1, 256].
    serial_loops : bool
        The loops are served by the datapaths the IC's axes share
        (:class:`hdl.loops.SharedLoops`), each a :class:`hdl.loops.SerialPI`
        (:attr:`LoopPlan.serial`) unless the loops are :attr:`pipelined` (then each the
        pipelined :class:`hdl.loops.PI`). :meth:`ICPlan.build` sets it for the shared servo.

    Attributes
    ----------
    pwm : PWMPlan
    qep : QEPPlan
    speed_estimator : SpeedPlan
    pos_loop, spd_loop : LoopPlan
    cur_loop : LoopPlan or None
    """

    clk_freq: float = DEFAULT_CLOCK_HZ
    pwm_freq: float = 18e3
    dead_time: int = 64
    qep_filter: int = 4
    speed_width: int = 16
    pos_scale_log2: int = -7
    spd_scale_log2: int = 5
    cur_scale_log2: int = 0
    current_loop: bool = False
    current_limit: int = 1800
    pos_ratio: int = 2
    serial_loops: bool = False
    pwm: PWMPlan = field(init=False, repr=False, compare=False)
    qep: QEPPlan = field(init=False, repr=False, compare=False)
    speed_estimator: SpeedPlan = field(init=False, repr=False, compare=False)
    pos_loop: LoopPlan = field(init=False, repr=False, compare=False)
    spd_loop: LoopPlan = field(init=False, repr=False, compare=False)
    cur_loop: LoopPlan | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # The loops are cut into shorter stages above seed 003's clock; at seed 003's clock
        # what the axes share (the loops, the speed estimate) runs on one adder each.
        piped = self.pipelined
        serial = bool(self.serial_loops) and not piped
        pwm = PWMPlan(self.clk_freq, freq=self.pwm_freq, dead_time=self.dead_time)
        qep = QEPPlan(filter_len=self.qep_filter, width=POSITION_FORMAT.width,
                      pipelined=piped)
        speed = SpeedPlan(pos_width=POSITION_FORMAT.width, width=self.speed_width,
                          pipelined=piped, shared=serial)
        if not 1 <= self.speed_width <= SPEED_REF_FORMAT.int_bits + 1:
            raise ValueError(f"speed_width must be in [1, {SPEED_REF_FORMAT.int_bits + 1}], "
                             f"not {self.speed_width!r}")
        ratio = self.pos_ratio
        if (isinstance(ratio, bool) or not isinstance(ratio, int) or not 1 <= ratio <= 256
                or ratio & (ratio - 1)):
            raise ValueError(f"pos_ratio must be a power of two in [1, 256] speed ticks per "
                             f"position tick (the IC's feedforward divides by it with a "
                             f"shift), not {ratio!r}")
        current_loop = bool(self.current_loop)
        if current_loop and not (isinstance(self.current_limit, int)
                                 and 1 <= self.current_limit <= CURRENT_FORMAT.max_raw):
            raise ValueError(f"current_limit must be an integer in [1, {CURRENT_FORMAT.max_raw}] "
                             f"ADC counts, not {self.current_limit!r}")
        duty_max = pwm.duty_max
        pos_loop = LoopPlan(in_format=POSITION_FORMAT, out_limit=SPEED_REF_FORMAT.max_raw,
                            out_frac_bits=SPEED_REF_FORMAT.frac_bits,
                            scale_log2=self.pos_scale_log2, integral=False, pipelined=piped,
                            serial=serial)
        spd_loop = LoopPlan(in_format=SPEED_REF_FORMAT,
                            out_limit=self.current_limit if current_loop else duty_max,
                            scale_log2=self.spd_scale_log2, pipelined=piped, serial=serial)
        cur_loop = (LoopPlan(in_format=CURRENT_FORMAT, out_limit=duty_max,
                             scale_log2=self.cur_scale_log2, pipelined=piped, serial=serial)
                    if current_loop else None)
        _frozen_set(self, clk_freq=pwm.clk_freq, current_loop=current_loop,
                    serial_loops=bool(self.serial_loops), pwm=pwm, qep=qep,
                    speed_estimator=speed, pos_loop=pos_loop, spd_loop=spd_loop,
                    cur_loop=cur_loop)

    @property
    def pipelined(self):
        """Whether the axis's loops are pipelined (:meth:`ClockPlan.loop_pipelined`: above
        :data:`DEFAULT_CLOCK_HZ`) and the duty is registered once more before the PWM."""
        return self.clk_freq > DEFAULT_CLOCK_HZ

    @property
    def speed_ref_latency(self):
        """Cycles from a position tick to the new speed reference of a lone axis: the
        position loop's latency and one for the feedforward sum's register (two when
        :attr:`pipelined`: the sum, then its clip)."""
        return self.pos_loop.latency + (2 if self.pipelined else 1)

    @property
    def spd_out_latency(self):
        """Cycles from the speed loop's strobe to its output with the torque feedforward
        (``TRQ_FF``): the loop's latency and one for the sum's register (three when
        :attr:`pipelined`: the sum, its clip, and the axis's register after the datapath
        the axes share)."""
        return self.spd_loop.latency + (3 if self.pipelined else 1)

    @property
    def ff_delta_shift(self):
        """Left shift that turns a position command's difference per position tick (counts)
        into the speed-reference format (counts per speed period, ``SPEED_REF_FORMAT``'s
        fraction bits): ``frac_bits - log2(pos_ratio)``."""
        return SPEED_REF_FORMAT.frac_bits - (self.pos_ratio.bit_length() - 1)

    @property
    def duty_format(self):
        """Format of the duty command and readout (the PWM's duty input)."""
        return self.pwm.duty_format

    @property
    def adc_bits(self):
        """Width of one current sample (current loop)."""
        return ADC_BITS

    @property
    def parameters(self):
        """The construction parameters (Verilog headers, reports)."""
        params = dict(clk_freq=self.clk_freq, pwm_freq=self.pwm_freq, dead_time=self.dead_time,
                      qep_filter=self.qep_filter, speed_width=self.speed_width,
                      pos_scale_log2=self.pos_scale_log2, spd_scale_log2=self.spd_scale_log2,
                      current_loop=self.current_loop)
        if self.current_loop:
            params.update(cur_scale_log2=self.cur_scale_log2, current_limit=self.current_limit)
        if self.serial_loops:
            params.update(serial_loops=True)
        return params


# --- the IC ---------------------------------------------------------------------------------

#: The servo part's architectures: one loop datapath per loop type serving every axis
#: (:class:`hdl.loops.SharedLoops`, the default), or a datapath per axis and loop.
SERVO_ARCHITECTURES = ("shared", "per_axis")
#: The IK unit variants an IC can carry (:attr:`ICPlan.ik_variant`).
IK_VARIANTS = ("pipelined", "folded")

_AXIS_FIELDS = ("pwm_freq", "dead_time", "qep_filter", "speed_width", "pos_scale_log2",
                "spd_scale_log2", "cur_scale_log2", "current_limit")


@dataclass(frozen=True)
class ICPlan:
    """The whole IC: N identical axes, one loop timer, the register bus and, with a robot,
    the IK unit. Build it with :meth:`build`.

    Attributes
    ----------
    n_axes : int
    clk_freq : float
        System clock, Hz.
    current_loop : bool
    robot : description.robot.Robot or None
        The robot whose IK unit the IC carries; None for the servo axes alone.
    timer : TimerPlan
    axis : AxisPlan
        The plan of every axis.
    ik_options : Mapping
        Precision and unrolling parameters of the IK unit (:class:`hdl.ik.IKPlan`).
    ik_variant : str
        Which IK unit the IC carries: ``"pipelined"`` (:class:`hdl.ik.IK`) or ``"folded"``
        (:class:`hdl.ik_folded.FoldedIK`: the same outputs in less area, more cycles).
    axis_options : Mapping
        The axis parameters given to :meth:`build` (the rest are the defaults), as the
        Verilog header records them.
    regmap : RegisterMap
        The address space of this configuration.
    servo : str
        One of :data:`SERVO_ARCHITECTURES`.
    """

    n_axes: int
    clk_freq: float
    current_loop: bool
    robot: object
    timer: TimerPlan
    axis: AxisPlan
    ik_options: MappingProxyType
    axis_options: MappingProxyType
    regmap: RegisterMap = field(repr=False, compare=False)
    servo: str = "shared"
    ik_variant: str = "pipelined"

    @classmethod
    def build(cls, n_axes=None, *, robot=None, clk_freq=DEFAULT_CLOCK_HZ, current_loop=False,
              speed_log2=None, pos_ratio=2, ik_kwargs=None, servo="shared",
              ik_variant="pipelined", **axis_kwargs):
        """Validate a configuration and derive every block's plan.

        Parameters
        ----------
        n_axes : int or None
            Number of axes, 1 to 8; with a ``robot``, its joint count. Without either, 5.
        robot : description.robot.Robot or str or None
            The robot whose IK unit the IC carries (a name loads the built-in description).
        clk_freq : float
            System clock in Hz, one of :data:`CLOCKS_HZ` (50 MHz in seed 003).
        current_loop : bool
            Give every axis the inner PI current loop (seed 000's cascade).
        speed_log2, pos_ratio : int
            Loop timing, see :class:`TimerPlan`; ``speed_log2`` defaults to the clock's
            (:attr:`ClockPlan.speed_log2`: 1525.88 Hz at every clock).
        ik_kwargs : dict or None
            Precision and unrolling parameters of the IK unit; those not given follow
            from the clock (:meth:`ClockPlan.ik_defaults`).
        servo : str
            ``"shared"`` (one datapath per loop type for all axes; axis ``k``'s loops
            sample and answer ``k`` cycles after the common tick) or ``"per_axis"``.
        ik_variant : {"pipelined", "folded"}
            The IK unit: pipelined (a few dozen cycles) or folded (one CORDIC
            micro-rotation per cycle, about four times the latency, a fraction of the area).
        axis_kwargs
            Further :class:`AxisPlan` parameters (``pwm_freq``, ``dead_time``, ...). Those
            counted in cycles that are not given (``dead_time``, ``qep_filter``,
            ``spd_scale_log2``, ``cur_scale_log2``) follow from the clock
            (:meth:`ClockPlan.axis_defaults`); those given are taken as they are.
        """
        if isinstance(robot, str):
            from .robot import load_robot
            robot = load_robot(robot)
        if robot is not None:
            if n_axes is not None and n_axes != robot.dof:
                raise ValueError(f"n_axes must be the robot's {robot.dof} joints or None, "
                                 f"not {n_axes!r}")
            n_axes = robot.dof
        elif n_axes is None:
            n_axes = 5
        if not _is_int(n_axes) or not 1 <= n_axes <= MAX_AXES:
            raise ValueError(f"n_axes must be an integer in [1, {MAX_AXES}], not {n_axes!r}")
        clock = ClockPlan(clk_freq)
        clk_freq = clock.clk_freq
        if servo not in SERVO_ARCHITECTURES:
            raise ValueError(f"servo must be one of {', '.join(SERVO_ARCHITECTURES)}, "
                             f"not {servo!r}")
        if ik_variant not in IK_VARIANTS:
            raise ValueError(f"ik_variant must be one of {', '.join(IK_VARIANTS)}, "
                             f"not {ik_variant!r}")
        unknown = sorted(set(axis_kwargs) - set(_AXIS_FIELDS))
        if unknown:
            raise TypeError(f"unknown axis parameter {unknown[0]!r}; the axis takes "
                            f"{', '.join(_AXIS_FIELDS)}")
        if speed_log2 is None:
            speed_log2 = clock.speed_log2
        timer = TimerPlan(clk_freq, speed_log2=speed_log2, pos_ratio=pos_ratio)
        axis = AxisPlan(clk_freq, current_loop=current_loop, pos_ratio=timer.pos_ratio,
                        serial_loops=servo == "shared",
                        **{**clock.axis_defaults(bool(current_loop)), **axis_kwargs})
        # The position loop's new speed reference (its output plus the feedforward,
        # registered one cycle later) must be out before the speed loop samples it, one
        # cycle after the speed tick.
        if timer.pos_lead < axis.speed_ref_latency:
            raise ValueError(f"the loop timer's pos_lead ({timer.pos_lead} cycles) must be "
                             f">= the speed reference's latency ({axis.speed_ref_latency}: "
                             f"the position loop's and one cycle for the feedforward sum)")
        ik_regs = ()
        if robot is not None:
            ik_regs = ik_registers(dof=robot.dof, kinematics=robot.kinematics)
        regmap = RegisterMap(n_axes=n_axes, current_loop=bool(current_loop),
                             duty_format=axis.duty_format, ik_registers=ik_regs)
        return cls(n_axes=n_axes, clk_freq=clk_freq, current_loop=bool(current_loop),
                   robot=robot, timer=timer, axis=axis,
                   ik_options=MappingProxyType({**clock.ik_defaults(), **(ik_kwargs or {})}),
                   axis_options=MappingProxyType(dict(axis_kwargs)), regmap=regmap,
                   servo=servo, ik_variant=ik_variant)

    @property
    def has_ik(self):
        return self.robot is not None

    @property
    def clock(self):
        """The :class:`ClockPlan` of :attr:`clk_freq`: what is counted in cycles."""
        return ClockPlan(self.clk_freq)

    @property
    def cycle_s(self):
        """One clock period, s."""
        return 1.0 / self.clk_freq

    def cycles(self, seconds):
        """Whole clock cycles in ``seconds`` (rounded to the nearest)."""
        return round(seconds * self.clk_freq)

    def loop_turn(self, axis):
        """Place of axis ``axis`` in the order in which the shared servo's datapaths take
        the axes (0 for every axis of the per-axis servo): its loops sample and answer
        that many of the datapath's :attr:`LoopPlan.interval` later than a lone axis's."""
        if not _is_int(axis) or not 0 <= axis < self.n_axes:
            raise ValueError(f"axis must be an integer in [0, {self.n_axes - 1}], "
                             f"not {axis!r}")
        return axis if self.servo == "shared" else 0

    def loop_offset(self, axis, loop="spd"):
        """Cycles by which axis ``axis``'s loop ``loop`` (``"pos"``, ``"spd"`` or ``"cur"``)
        samples and answers later than a lone axis's: with the shared servo the axes take
        the loop's one datapath in turn, one per :attr:`LoopPlan.interval` (a cycle, or the
        serial datapath's whole evaluation)."""
        plans = {"pos": self.axis.pos_loop, "spd": self.axis.spd_loop,
                 "cur": self.axis.cur_loop}
        if loop not in plans or plans[loop] is None:
            raise ValueError(f"loop must be one of "
                             f"{', '.join(k for k, v in plans.items() if v is not None)}, "
                             f"not {loop!r}")
        return self.loop_turn(axis) * plans[loop].interval

    @property
    def ik_start_register(self):
        """Whether the IC registers the IK unit's start and elbow once after the bus write
        that gives them (above :data:`DEFAULT_CLOCK_HZ`): the start then fans out into the
        unit's input stage from a register, not from the bus's address decode. The IC's IK
        latency (write to valid, ``ik.CYCLES``) is :attr:`ik_launch_cycles` more than the
        unit's."""
        return self.clk_freq > DEFAULT_CLOCK_HZ

    @property
    def bus_shared_saturator(self):
        """Whether the bus saturates every storage register's write with one saturator
        whose format the write's address selects (at :data:`DEFAULT_CLOCK_HZ`), rather than
        with one saturator per format (above it, where the format's decode from the
        registered address, the saturation and the register's enable are no longer one
        cycle's path): :class:`hdl.bus.RegisterBank` ``shared_saturator``. The values
        written and the ``cfg`` errors are the same."""
        return self.clk_freq <= DEFAULT_CLOCK_HZ

    @property
    def bus_read_tree(self):
        """Whether the bus reads its live registers through trees of 2:1 multiplexers on the
        registered address (at :data:`DEFAULT_CLOCK_HZ`, sized for 6-input LUTs) rather than
        an AND-OR on a one-hot select (above it: on ECP5 the trees took more LUTs and the
        100 MHz IC below 100 MHz): :class:`hdl.bus.RegisterBank` ``read_tree``. The data read
        is the same in every cycle."""
        return self.clk_freq <= DEFAULT_CLOCK_HZ

    @property
    def bus_write_classes(self):
        """Whether the bus decodes a write's class (read-only, writable, its saturator's
        format, its StoreFile) from the pins and registers it with them, and tests each
        register's own address in the write's cycle (at :data:`DEFAULT_CLOCK_HZ`; a
        compiled model then walks the decode only on a write), rather than decoding all of
        it from the registered address in one switch (above it: nextpnr placed the 100 MHz
        IC built so at 98.79 MHz): :class:`hdl.bus.RegisterBank` ``write_classes``. The
        registers written, the errors and the faults are the same in every cycle."""
        return self.clk_freq <= DEFAULT_CLOCK_HZ

    @property
    def ik_launch_cycles(self):
        """Cycles the IC adds to the IK unit's latency between the starting write and
        ``valid``: 1 with :attr:`ik_start_register`, else 0."""
        return int(self.ik_start_register)

    @property
    def parameters(self):
        """What made this IC, for the header of generated Verilog."""
        robot = {"robot": self.robot.name} if self.robot is not None else {}
        return {**robot, "n_axes": self.n_axes, "clk_freq": self.clk_freq,
                "current_loop": self.current_loop, "speed_log2": self.timer.speed_log2,
                "pos_ratio": self.timer.pos_ratio, **self.axis_options,
                **({"servo": self.servo} if self.servo != "shared" else {}),
                **({"ik_variant": self.ik_variant} if self.ik_variant != "pipelined" else {})}
