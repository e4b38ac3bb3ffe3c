"""Centre-aligned PWM with dead band for one DC-motor H-bridge (seed 003: 18 kHz, 1.28 us).

One :class:`PWM` drives the four switches of one H-bridge: leg A (``a_hi``, ``a_lo``) and leg
B (``b_hi``, ``b_lo``), with the motor between the two leg mid-points.

Carrier
    A triangle counting ``0, 1, ..., P, P-1, ..., 1`` and again from 0, so one carrier period
    is ``2*P`` clock cycles with ``P = round(clk_freq / (2*freq))`` (:attr:`PWM.half_period`).
    At 50 MHz and 18 kHz, ``P = 1389``: 2778 cycles, 17.9986 kHz. ``sync`` is high in the
    single cycle in which the carrier is 0, the first cycle of a period.

Duty latching
    ``duty`` is sampled only at the carrier bottom, on the clock edge that brings the carrier
    from 1 to 0, and the sampled value governs the whole period that ``sync`` then starts.
    Since the pulses are centred on the carrier peak (below), a period holds exactly one
    whole pulse of one duty: a mid-period change of ``duty`` is never seen before the next
    bottom, so no pulse is ever cut short or doubled.

    A command beyond ``+/-P`` is saturated to ``+/-P`` (never wrapped) and ``duty_clip`` is
    high together with ``sync`` at the start of the period that uses the clipped value.

Modulation (sign-magnitude, unipolar)
    With ``d`` the latched duty and the phase ``k = 0 .. 2P-1`` counted from the bottom, the
    *active* window is the ``2*|d|`` cycles ``P - |d| <= k < P + |d|``, centred on the peak.
    On the carrier this is: carrier ``>= P - |d|`` while counting up (``k < P``) and carrier
    ``> P - |d|`` while counting down (``k >= P``, the peak itself included).

    * ``d >= 0``: leg A is commanded high during the active window and low otherwise; leg B
      is commanded low all period.
    * ``d < 0``: the same with legs A and B swapped.

    So the commanded on-time of the driving high side is ``2*|d|`` cycles per period, exact to
    the count, and the average bridge voltage before the dead band is ``Vdc * d / P``. With
    ``d = 0`` both low sides are on (the motor terminals are shorted, current freewheels
    through the low sides).

Dead band
    Every switch turns off in the cycle after its command drops, and turns on only once its
    command has been asserted for ``dead_time`` consecutive cycles. The two commands of a
    leg are never asserted together, so on every edge the switch that turns on follows the
    other's turn-off by exactly ``dead_time`` cycles with both off in between, and no cycle
    ever has both switches of a leg on. A command pulse of ``n <= dead_time`` cycles is
    swallowed: that switch never turns on and the other one of its leg stays off for
    ``n + dead_time`` cycles. In steady state with ``0 < |d| < P`` the driving leg's high
    side is on ``max(0, 2|d| - dead_time)`` cycles per period and its low side
    ``max(0, 2P - 2|d| - dead_time)``; ``dead_time < P`` guarantees that one of the two
    conducts in every period.

Enable and brake (priority: ``en = 0`` first, then ``brake``, then modulation)
    * ``en = 0``: all four switches off in the next cycle (the safe state: the motor coasts
      through the free-wheeling diodes). Turning off never waits for a dead band.
    * ``en = 1, brake = 1``: both low sides commanded on, both high sides off (dynamic
      braking). High sides turn off at once; a low side that was off turns on after the dead
      band, one that was already on stays on.
    * ``en = 1, brake = 0``: the modulation above.

    Leaving the safe state goes through the same rule: after ``en`` rises, every switch
    waits ``dead_time`` cycles of asserted command before it turns on. The carrier and the
    duty latching run on regardless of ``en`` and ``brake``, so ``sync`` never stops.

Structure
    :class:`Carrier` is the triangle counter alone and :class:`PWMChannel` everything of one
    bridge (duty latch, compare, dead band, gates, ``duty_clip``), fed by a carrier. All
    carriers start at 0 counting up at reset, so one :class:`Carrier` can feed every
    channel of the IC and each channel behaves exactly as a :class:`PWM`, which is one
    carrier and one channel.

Timing
    The gates are registers: the gates seen in cycle ``n+1`` follow the carrier, latched duty,
    ``en`` and ``brake`` of cycle ``n``. ``carrier``, ``sync`` and ``duty_clip`` are in step
    with each other.
"""


import collections
import enum

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.formats import GATE_ORDER
from description.plan import DEFAULT_CLOCK_HZ

from .plans import PWMPlan, Planned, plan_of


__all__ = ["Gate", "CarrierSignature", "Carrier", "PWMChannel", "PWM", "duty_beyond"]


#: Bit positions of the switches in :attr:`PWM.gates`, in the order of
#: :data:`description.formats.GATE_ORDER`: ``A_HI`` leg A high side, ``A_LO`` leg A low side,
#: ``B_HI``, ``B_LO`` the same for leg B.
Gate = enum.IntEnum("Gate", [(name.upper(), bit) for bit, name in enumerate(GATE_ORDER)],
                    module=__name__)
Gate.__doc__ = "Bit positions of the switches in :attr:`PWM.gates`."

#: (high side, low side) of each leg.
_LEGS = ((Gate.A_HI, Gate.A_LO), (Gate.B_HI, Gate.B_LO))

#: Dead-band state of one leg of a :class:`PWMChannel`: the leg's command pair (high, low)
#: of the cycle before, the carrier ``time`` at which the dead band runs out, and whether it
#: ran out in an earlier cycle since the pair last changed.
_LegState = collections.namedtuple("_LegState", ["before", "due", "was_out"])


def _above(v, c):
    """``v > c`` for an unsigned value and an integer constant, as a chain of gates.

    Compared from the lowest bit up, a 6-input LUT advances the chain by five bits; the
    comparison operator would be a carry chain as long as ``v``.
    """
    if c < 0:
        return Const(1)
    if c >= (1 << len(v)) - 1:
        return Const(0)
    greater = Const(0)
    for i in range(len(v)):
        greater = (v[i] & greater) if (c >> i) & 1 else (v[i] | greater)
    return greater


def duty_beyond(duty, plan):
    """Whether the signed ``duty`` is beyond ``+/-P`` (``P`` the half period of ``plan``,
    a PWMPlan), as :class:`PWMChannel` tests it: ``2*m + s > 2P`` on the ones' complement
    magnitude ``m`` and the sign ``s``, a chain of gates."""
    sign = duty[-1]
    return _beyond(sign, duty[:-1] ^ sign.replicate(len(duty) - 1), plan.half_period)


def _beyond(sign, magnitude, half_period):
    """:func:`duty_beyond` on the duty's sign and ones' complement magnitude."""
    return _above(Cat(sign, magnitude), 2 * half_period)


class CarrierSignature(wiring.Signature):
    """What a :class:`Carrier` gives its channels (members seen from the carrier).

    Parameters
    ----------
    plan : PWMPlan
        The PWM the carrier is for.

    Members
    -------
    count : Out(carrier_width), counts
        The triangle carrier, 0 .. P.
    down : Out(1)
        The carrier counts down (the half period P, P-1, ..., 1, the peak included).
    sync : Out(1)
        First cycle of a period (``count == 0``).
    last : Out(1)
        Last cycle of a period (``count == 1`` counting down): a channel latches its duty on
        the clock edge that closes it.
    level : Out(carrier_width), counts
        ``P - 1 - count + down``, 0 .. P-1: a duty of magnitude ``|d|`` is in its active window
        when ``|d| > level``, which is the window ``P - |d| <= k < P + |d|`` of the phase ``k``.
    time : Out(time_width), cycles
        Free-running cycle count modulo ``2**time_width``, the dead band's time base.
    due : Out(time_width), cycles
        ``time + dead_time`` modulo ``2**time_width``: ``time`` shows this value again first
        exactly ``dead_time`` cycles later, since ``2**time_width >= dead_time``.
    """

    def __init__(self, plan):
        self._plan = plan
        super().__init__({
            "count": Out(unsigned(plan.carrier_width)),
            "down": Out(1),
            "sync": Out(1),
            "last": Out(1),
            "level": Out(unsigned(plan.carrier_width)),
            "time": Out(unsigned(self.time_width)),
            "due": Out(unsigned(self.time_width)),
        })

    @property
    def plan(self):
        """The :class:`~description.plan.PWMPlan` of the carrier."""
        return self._plan

    @property
    def time_width(self):
        """Width of ``time`` and ``due``: the fewest bits with ``2**width >= dead_time``."""
        return (self._plan.dead_time - 1).bit_length()

    def __eq__(self, other):
        return isinstance(other, CarrierSignature) and other.plan == self.plan

    def __hash__(self):
        return hash((CarrierSignature, self._plan))

    def __repr__(self):
        return f"CarrierSignature({self._plan!r})"


class Carrier(Planned, wiring.Component):
    """The triangle carrier alone: one counter that can feed any number of
    :class:`PWMChannel`.

    It counts ``0, 1, ..., P, P-1, ..., 1`` and again from 0 (:class:`CarrierSignature` names
    its outputs); after reset it is at 0 counting up, as every carrier is, so channels fed
    from one carrier behave exactly as channels with carriers of their own.

    Parameters
    ----------
    clk_freq, freq, dead_time, plan
        As :class:`PWM`.
    """

    def __init__(self, clk_freq=DEFAULT_CLOCK_HZ, *, freq=18e3, dead_time=64, plan=None):
        self._plan = plan_of(PWMPlan, plan, clk_freq, freq=freq, dead_time=dead_time)
        super().__init__(CarrierSignature(self._plan))

    def elaborate(self, platform):
        m = Module()
        P = self._plan.half_period
        w = self._plan.carrier_width
        level = Signal.like(self.level, init=P - 1)

        # The direction turns after count P-1 going up and after count 1 going down, so
        # each direction lasts exactly P cycles.
        turn = Signal()
        m.d.comb += [
            turn.eq(Mux(self.down, self.count == 1, self.count == P - 1)),
            self.sync.eq(self.count == 0),
            self.last.eq(self.down & (self.count == 1)),
            self.level.eq(level),
            self.due.eq(self.time + self._plan.dead_time),
        ]
        # +1 going up, -1 going down: one adder whose addend is a function of `down`.
        m.d.sync += [
            self.count.eq(self.count + Cat(Const(1, 1), self.down.replicate(w - 1))),
            self.time.eq(self.time + 1),
        ]
        with m.If(turn):
            m.d.sync += self.down.eq(~self.down)
        with m.Else():
            # `level` moves against `count` and holds where the direction turns.
            m.d.sync += level.eq(level + Cat(Const(1, 1), (~self.down).replicate(w - 1)))
        return m


class PWMChannel(Planned, wiring.Component):
    """One H-bridge of the PWM fed by a :class:`Carrier`: duty latch, compare, dead band, gates.

    The module docstring states the latching, modulation, dead-band and safe-state rules;
    with ``carrier`` connected to a :class:`Carrier` of the same plan the channel's
    ``gates`` and ``duty_clip`` are those of a :class:`PWM` of that plan.

    Parameters
    ----------
    clk_freq, freq, dead_time, plan
        As :class:`PWM`.
    beyond_in : bool
        Take whether ``duty`` is beyond ``+/-P`` on the port ``duty_beyond`` instead of
        testing it here: what gives the duty gives that too (:func:`duty_beyond` of it), so
        that the test runs only when the duty changes (the co-simulation's
        :class:`hdl.axis.ServoUnit`). The same logic, split at another place.

    Members
    -------
    carrier : In(CarrierSignature)
        The carrier, from :class:`Carrier` (``wiring.connect(m, carrier, channel.carrier)``).
    duty, en, brake, gates, duty_clip
        As :class:`PWM`.
    duty_beyond : In(1)
        With ``beyond_in``: :func:`duty_beyond` of ``duty``.
    """

    def __init__(self, clk_freq=DEFAULT_CLOCK_HZ, *, freq=18e3, dead_time=64, plan=None,
                 beyond_in=False):
        self._plan = plan_of(PWMPlan, plan, clk_freq, freq=freq, dead_time=dead_time)
        self._beyond_in = bool(beyond_in)
        super().__init__({
            "carrier": In(CarrierSignature(self._plan)),
            "duty": In(signed(self._plan.duty_width)),
            "en": In(1),
            "brake": In(1),
            "gates": Out(len(Gate)),
            "duty_clip": Out(1),
            **({"duty_beyond": In(1)} if self._beyond_in else {}),
        })
        # The channel's state, made here rather than in `elaborate` so that a property
        # wrapper (:mod:`formal.properties`) can state invariants over it.
        time_width = CarrierSignature(self._plan).time_width
        self._negative = Signal(name="negative")
        self._latched = Signal(self._plan.duty_width - 1, name="latched_magnitude")
        self._legs = {
            hi.name[0].lower(): _LegState(
                before=Signal(2, name=f"command_{hi.name[0].lower()}_before"),
                due=Signal(time_width, name=f"due_{hi.name[0].lower()}"),
                was_out=Signal(name=f"run_out_{hi.name[0].lower()}"))
            for hi, _ in _LEGS}

    @property
    def duty_shape(self):
        """Shape of ``duty`` (see :attr:`PWM.duty_shape`)."""
        return signed(self._plan.duty_width)

    def elaborate(self, platform):
        m = Module()
        P = self._plan.half_period
        carrier = self.carrier

        # Ones' complement magnitude: |d| for d >= 0, |d| - 1 for d < 0, so no adder.
        sign = self.duty[-1]
        magnitude = self.duty[:-1] ^ sign.replicate(len(self.duty) - 1)
        # |d| > P, as 2*magnitude + sign > 2P for either sign: saturate, never wrap. The
        # active window of a clipped duty is the whole period as it is for |d| = P, since
        # `level` never exceeds P - 1.
        clip = self.duty_beyond if self._beyond_in else _beyond(sign, magnitude, P)

        # Latched command of the period in progress; reset: duty 0, no active window.
        negative, latched = self._negative, self._latched
        m.d.sync += self.duty_clip.eq(carrier.last & clip)
        with m.If(carrier.last):
            # Duty is latched at the carrier bottom, the point farthest from any pulse, so
            # a pulse is never cut short or doubled.
            m.d.sync += [negative.eq(sign), latched.eq(magnitude)]

        # |d| > level (d >= 0) or |d| - 1 >= level (d < 0): one comparator of 2*latched + sign
        # with 2*level, the window P - |d| <= k < P + |d| centred on the peak.
        active = Cat(negative, latched) > Cat(Const(0, 1), carrier.level)

        command = Signal(len(Gate))
        with m.If(~self.en):
            m.d.comb += command.eq(0)
        with m.Elif(self.brake):
            m.d.comb += [
                command[Gate.A_LO].eq(1),
                command[Gate.B_LO].eq(1),
            ]
        with m.Else():
            drive_a = active & ~negative
            drive_b = active & negative
            m.d.comb += [
                command[Gate.A_HI].eq(drive_a),
                command[Gate.A_LO].eq(~drive_a),
                command[Gate.B_HI].eq(drive_b),
                command[Gate.B_LO].eq(~drive_b),
            ]

        # Dead band: a switch turns off on the first cycle its command is gone, and turns on
        # only after its command has been held for dead_time cycles. The two commands of a
        # leg exclude each other, so one timer per leg serves both: when the leg's command
        # pair changes, the timer takes the carrier's `due` and runs out when the carrier's
        # `time` reaches it, dead_time cycles later; a switch is on when its command was
        # also asserted in the cycle before and the timer has run out. The gate of one
        # switch can thus only rise once the other's has been low for dead_time cycles, and
        # a shorter pulse is swallowed.
        for hi, lo in _LEGS:
            pair = Cat(command[hi], command[lo])
            # `was_out`: ran out in an earlier cycle since the last change of the pair.
            before, due, was_out = self._legs[hi.name[0].lower()]
            out = was_out | (carrier.time == due)
            changed = pair != before
            m.d.sync += [
                before.eq(pair),
                was_out.eq(~changed & out),
                self.gates[hi].eq(command[hi] & before[0] & out),
                self.gates[lo].eq(command[lo] & before[1] & out),
            ]
            with m.If(changed):
                m.d.sync += due.eq(carrier.due)

        return m


class PWM(Planned, wiring.Component):
    """Triangle-carrier PWM with dead band and sign-magnitude modulation for one H-bridge.

    The module docstring states the carrier, latching, modulation, dead-band and safe-state
    rules in full.

    Parameters
    ----------
    clk_freq : float
        System clock in Hz, in (0, inf).
    freq : float
        Requested carrier (switching) frequency in Hz, in ``(0, clk_freq / 4]`` so that a half
        period has at least two counts. The carrier runs at :attr:`freq_actual`.
    dead_time : int
        Dead band in clock cycles, in ``[1, half_period - 1]``. 64 cycles = 1.28 us at 50 MHz.
    plan : PWMPlan or None
        The whole configuration at once; the parameters above are then not used.

    Members
    -------
    duty : In(duty_shape), carrier counts
        Signed duty command ``d``: ``+P`` is full forward, ``-P`` full reverse; values beyond
        are saturated to ``+/-P``. Sampled at the carrier bottom.
    en : In(1)
        Bridge enable; 0 turns every switch off in the next cycle.
    brake : In(1)
        With ``en = 1``: both low sides on, both high sides off (dynamic braking).
    gates : Out(4)
        Switch commands, 1 = on, bit order :class:`Gate` (``[0] a_hi``, ``[1] a_lo``,
        ``[2] b_hi``, ``[3] b_lo``).
    sync : Out(1)
        High in the first cycle of every carrier period (carrier = 0).
    carrier : Out(carrier_shape), counts
        The triangle carrier, 0 .. P.
    duty_clip : Out(1)
        High together with ``sync`` when the duty latched for the starting period was
        outside ``+/-P`` and had to be saturated.

    Raises
    ------
    ValueError
        When ``clk_freq``, ``freq`` or ``dead_time`` is outside its range; the message names
        the parameter and the range.
    """

    def __init__(self, clk_freq=DEFAULT_CLOCK_HZ, *, freq=18e3, dead_time=64, plan=None):
        self._plan = plan_of(PWMPlan, plan, clk_freq, freq=freq, dead_time=dead_time)

        # Amaranth 0.5 takes the signature either from class annotations or from this
        # argument, never both; two ports depend on the half period, so all are listed here.
        super().__init__({
            "duty": In(self.duty_shape),
            "en": In(1),
            "brake": In(1),
            "gates": Out(len(Gate)),
            "sync": Out(1),
            "carrier": Out(self.carrier_shape),
            "duty_clip": Out(1),
        })


    @property
    def duty_shape(self):
        """Shape of ``duty``: the signed width of ``+/-P`` plus one guard bit.

        The guard bit lets a command up to about twice full scale, of either sign, reach the
        saturation logic and raise ``duty_clip`` instead of being wrapped upstream.
        """
        return signed(self._plan.duty_width)

    @property
    def carrier_shape(self):
        """Shape of ``carrier``, 0 .. P."""
        return unsigned(self._plan.carrier_width)

    @property
    def a_hi(self):
        """View of ``gates[Gate.A_HI]``."""
        return self.gates[Gate.A_HI]

    @property
    def a_lo(self):
        """View of ``gates[Gate.A_LO]``."""
        return self.gates[Gate.A_LO]

    @property
    def b_hi(self):
        """View of ``gates[Gate.B_HI]``."""
        return self.gates[Gate.B_HI]

    @property
    def b_lo(self):
        """View of ``gates[Gate.B_LO]``."""
        return self.gates[Gate.B_LO]

    def elaborate(self, platform):
        m = Module()
        m.submodules.carrier = carrier = Carrier(plan=self._plan)
        m.submodules.channel = channel = PWMChannel(plan=self._plan)
        wiring.connect(m, carrier, channel.carrier)
        m.d.comb += [
            channel.duty.eq(self.duty),
            channel.en.eq(self.en),
            channel.brake.eq(self.brake),
            self.gates.eq(channel.gates),
            self.sync.eq(carrier.sync),
            self.carrier.eq(carrier.count),
            self.duty_clip.eq(channel.duty_clip),
        ]
        return m
