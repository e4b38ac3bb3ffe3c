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

Timing
    The gates are registers: the gates seen in cycle ``n+1`` follow the carrier, latched duty,
    ``en`` and ``brake`` of cycle ``n``. ``carrier``, ``sync`` and ``duty_clip`` are in step
    with each other.
"""

import enum

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.formats import GATE_ORDER
from description.plan import DEFAULT_CLOCK_HZ

from .plans import PWMPlan, Planned, plan_of


__all__ = ["Gate", "PWM"]


#: Bit positions of the switches in :attr:`PWM.gates`, in the order of
#: :data:`description.formats.GATE_ORDER`: ``A_HI`` leg A high side, ``A_LO`` leg A low side,
#: ``B_HI``, ``B_LO`` the same for leg B.
Gate = enum.IntEnum("Gate", [(name.upper(), bit) for bit, name in enumerate(GATE_ORDER)],
                    module=__name__)
Gate.__doc__ = "Bit positions of the switches in :attr:`PWM.gates`."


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
        P = self._plan.half_period

        # Carrier: `down` is set for the half period P, P-1, ..., 1 (peak included) and clear
        # for 0, 1, ..., P-1, so each direction lasts exactly P cycles.
        down = Signal()
        # Latched command of the period in progress: the active window starts where the
        # carrier reaches `threshold` = P - |d|. Reset: duty 0, no active window.
        threshold = Signal(range(P + 1), init=P)
        negative = Signal()

        magnitude = Signal(unsigned(len(self.duty)))
        m.d.comb += magnitude.eq(Mux(self.duty < 0, -self.duty, self.duty))
        # Saturate, never wrap: anything beyond +/-P is full on-time of its sign.
        clip = magnitude > P

        m.d.comb += self.sync.eq(self.carrier == 0)
        m.d.sync += self.duty_clip.eq(0)
        with m.If(down):
            m.d.sync += self.carrier.eq(self.carrier - 1)
            with m.If(self.carrier == 1):
                m.d.sync += [
                    down.eq(0),
                    # Duty is latched at the carrier bottom, the point farthest from any
                    # pulse, so a pulse is never cut short or doubled.
                    threshold.eq(P - Mux(clip, P, magnitude)),
                    negative.eq(self.duty < 0),
                    self.duty_clip.eq(clip),
                ]
        with m.Else():
            m.d.sync += self.carrier.eq(self.carrier + 1)
            with m.If(self.carrier == P - 1):
                m.d.sync += down.eq(1)

        # 2*|d| cycles centred on the peak: carrier >= P-|d| going up, > P-|d| coming down.
        active = (self.carrier > threshold) | ((self.carrier == threshold) & ~down)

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
        # leg exclude each other, so the gate of one switch can only rise once the other's
        # has been low for dead_time cycles, and a shorter pulse is swallowed.
        for switch in Gate:
            held = Signal(range(self._plan.dead_time + 1), name=f"held_{switch.name.lower()}")
            with m.If(~command[switch]):
                m.d.sync += held.eq(0)
            with m.Elif(held != self._plan.dead_time):
                m.d.sync += held.eq(held + 1)
            m.d.sync += self.gates[switch].eq(command[switch] & (held == self._plan.dead_time))

        return m
