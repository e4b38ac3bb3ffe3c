"""Property wrappers of the IC's safety-relevant blocks, for :func:`formal.prover.prove`.

Each wrapper instantiates one block as the IC builds it (from the same plan), leaves its
inputs to the solver, and asserts the block's contract in every cycle. A wrapper's
assertions are of two kinds:

* **properties**, the contract itself (named in :attr:`Wrapper.properties`), and
* **invariants** over the block's state that make the properties inductive at a small depth
  whatever the plan (a dead band of 64 or 128 cycles, a 32-bit counter); they are proven
  with the properties, so they are facts about the block too.

``Past(x)`` below is the value of ``x`` in the cycle before, held by a register of the
wrapper; a wrapper's registers reset with the block, and its first cycle after reset asserts
nothing about the past (``past_valid``).

The properties (the gates ``g``, with both switches of a leg named ``hi``, ``lo``):

PWM (:class:`PWMProperties`, a :class:`~hdl.pwm.Carrier` feeding a :class:`~hdl.pwm.PWMChannel`)
    * ``exclusive``: never ``hi & lo`` on one leg.
    * ``dead_band``: a switch that turns on has had both switches of its leg off in each of
      the ``dead_time`` cycles before.
    * ``enable_off``: ``en`` low in a cycle turns all four switches off in the next one.
    * ``brake_high_off``: with ``en`` and ``brake`` high, both high sides are off in the
      next cycle.
    * ``duty_at_bottom``: the duty the channel holds changes only on the clock edge that
      closes the carrier's last cycle (``count == 1`` counting down), and then to the duty
      input of that cycle; nothing else reaches the modulation.
    * ``carrier``: the carrier stays in ``0 .. P``, counts up from 0 to ``P`` and down to 1.
QEP (:class:`QEPProperties`)
    * ``no_wrap``: from one cycle to the next the position moves by at most one count unless
      loaded; a count at a limit leaves it at the limit and raises ``overflow``; ``overflow``
      is raised for nothing else.
Sticky faults (:class:`FaultProperties`, the fault register of an axis)
    * ``sticky``: a fault event sets its bit in the next cycle whatever the clear strobe
      does in the event's cycle; a set bit stays set until cleared; a bit is never set
      without its event.
    * ``trip``: an unmasked fault (or a set fault bit still not cleared) sets ``tripped``.
Axis (:class:`TripProperties`, a whole axis of the shared build)
    * ``trip_off``: a trip event turns all four switches off within two cycles, and they
      stay off while the axis is tripped; enable low turns them off in the next cycle.
Watchdog (:class:`WatchdogProperties`)
    * ``watchdog``: ``expired`` is high exactly when the time is not 0, the watchdog was
      restarted since reset, and at least ``time`` cycles have passed since the last
      restart; so it rises exactly ``time`` cycles after it. The time is assumed to change
      only in the cycle after a restart, as the IC's does (a write of ``WDOG_TIME``
      restarts the watchdog in the cycle its value is stored).
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.hdl import Assert, Assume, Elaboratable, ResetSignal
from amaranth.lib import wiring

import hdl.axis
import hdl.pwm
import hdl.qep
import hdl.watchdog
from description.plan import AxisPlan, PWMPlan, QEPPlan
from hdl.pwm import Gate, _LEGS


__all__ = ["Wrapper", "PWMProperties", "QEPProperties", "FaultProperties", "TripProperties",
           "WatchdogProperties"]


class Wrapper(Elaboratable):
    """Base of a property wrapper: its free inputs, its properties, a ``Past`` helper.

    Every wrapper takes ``source``, the module its block classes come from (``hdl.pwm`` for
    the PWM, and so on); a mutation test passes a deliberately broken copy of it.

    Attributes
    ----------
    name : str
        Names the proof and its files.
    ports : list of Signal
        Free inputs (the solver chooses them in every cycle).
    properties : tuple of str
        Names of the properties asserted (module docstring).
    depth : int
        Depth of the k-induction that proves them.
    """

    properties = ()
    depth = 2

    def __init__(self, name):
        self.name = name
        self.ports = []

    def _free(self, signal):
        self.ports.append(signal)
        return signal

    @staticmethod
    def _past(m, value, name):
        """A register holding ``value`` of the cycle before (made outside any ``m.If``,
        which would make its update conditional)."""
        reg = Signal.like(value, name=f"past_{name}", init=0)
        m.d.sync += reg.eq(value)
        return reg

    @staticmethod
    def _past_valid(m):
        """High from the second cycle after reset: ``Past`` values are real."""
        valid = Signal(name="past_valid")
        m.d.sync += valid.eq(1)
        return valid


class PWMProperties(Wrapper):
    """The PWM's gate invariants over a :class:`~hdl.pwm.Carrier` and a
    :class:`~hdl.pwm.PWMChannel` of ``plan`` (module docstring).

    Parameters
    ----------
    plan : PWMPlan
        The PWM proven (the IC's own: :attr:`description.plan.ICPlan` ``.axis.pwm``).
    """

    properties = ("exclusive", "dead_band", "enable_off", "brake_high_off", "duty_at_bottom",
                  "carrier")

    def __init__(self, plan=None, *, name=None, source=None):
        self.plan = plan if plan is not None else PWMPlan()
        super().__init__(name or f"pwm_{self.plan.half_period}_{self.plan.dead_time}")
        source = source or hdl.pwm
        self.carrier = source.Carrier(plan=self.plan)
        self.channel = source.PWMChannel(plan=self.plan)
        self.duty = self._free(Signal.like(self.channel.duty, name="duty"))
        self.en = self._free(Signal(name="en"))
        self.brake = self._free(Signal(name="brake"))

    def elaborate(self, platform):
        m = Module()
        m.submodules.carrier = carrier = self.carrier
        m.submodules.channel = channel = self.channel
        wiring.connect(m, carrier, channel.carrier)
        m.d.comb += [channel.duty.eq(self.duty), channel.en.eq(self.en),
                     channel.brake.eq(self.brake)]
        plan = self.plan
        P, dt = plan.half_period, plan.dead_time
        gates = channel.gates
        valid = self._past_valid(m)
        past = lambda value, name: self._past(m, value, name)  # noqa: E731

        # carrier: 0 .. P, up from 0 to P-1 then down from P to 1; `level` as documented.
        count, down = carrier.count, carrier.down
        m.d.comb += [
            Assert(count <= P, "carrier: count <= P"),
            Assert(Mux(down, count >= 1, count <= P - 1), "carrier: direction"),
            Assert(carrier.level == P - 1 - count + down, "carrier: level"),
            Assert(carrier.due == (carrier.time + dt)[:len(carrier.due)], "carrier: due"),
        ]
        past_count, past_down = past(count, "count"), past(down, "down")
        with m.If(valid & ~past(ResetSignal(), "rst")):
            m.d.comb += Assert(
                count == Mux(past_down,
                             Mux(past_count == 1, 0, past_count - 1),
                             past_count + 1)[:len(count)], "carrier: step")

        # enable_off, brake_high_off: one cycle to the safe state.
        past_en, past_brake = past(self.en, "en"), past(self.brake, "brake")
        with m.If(valid & ~past_en):
            m.d.comb += Assert(gates == 0, "enable_off")
        with m.If(valid & past_en & past_brake):
            m.d.comb += Assert(~gates[Gate.A_HI] & ~gates[Gate.B_HI], "brake_high_off")

        # duty_at_bottom: the held duty (sign and ones' complement magnitude) changes only
        # after the carrier's last cycle, and then to that cycle's duty input.
        duty = self.duty
        negative = duty < 0
        magnitude = Mux(negative, -1 - duty, duty)[:len(channel._latched)]
        past_last = past(carrier.last, "last")
        past_negative, past_magnitude = past(negative, "negative"), past(magnitude, "magnitude")
        past_held = past(Cat(channel._negative, channel._latched), "held")
        with m.If(valid & past_last):
            m.d.comb += Assert(Cat(channel._negative, channel._latched)
                               == Cat(past_negative, past_magnitude), "duty_at_bottom: take")
        with m.Elif(valid):
            m.d.comb += Assert(Cat(channel._negative, channel._latched) == past_held,
                               "duty_at_bottom: hold")

        # Per leg: exclusive, dead_band, and the dead band's invariants.
        time_mod = 1 << len(carrier.time)
        for hi, lo in _LEGS:
            leg = hi.name[0].lower()
            before, due, was_out = channel._legs[leg]
            on_hi, on_lo = gates[hi], gates[lo]
            m.d.comb += Assert(~(on_hi & on_lo), f"exclusive {leg}")
            # Cycles in a row, up to the one before, with both switches of the leg off
            # (saturating at dead_time).
            off = Signal(range(dt + 1), name=f"off_{leg}")
            with m.If(on_hi | on_lo):
                m.d.sync += off.eq(0)
            with m.Elif(off != dt):
                m.d.sync += off.eq(off + 1)
            for bit, gate in ((0, hi), (1, lo)):
                rise = gates[gate] & ~past(gates[gate], f"gate_{gate.name.lower()}")
                with m.If(valid & rise):
                    m.d.comb += Assert(off == dt, f"dead_band {gate.name.lower()}")
            # Invariants. `j`, 1 .. 2**time_width: cycles since the pair last changed while
            # the dead band runs, dead_time when it runs out in this cycle.
            j = Signal(range(time_mod + 1), name=f"elapsed_{leg}")
            m.d.comb += j.eq(((carrier.time - due + dt - 1) % time_mod)[:len(carrier.time)]
                             + 1)
            m.d.comb += [
                Assert(off <= dt, f"dead_band {leg}: off saturates"),
                Assert(~(before[0] & before[1]), f"exclusive {leg}: commands"),
            ]
            with m.If(was_out):
                m.d.comb += Assert(Cat(on_hi, on_lo) == before, f"dead_band {leg}: ran out")
            with m.Else():
                m.d.comb += [
                    Assert(~on_hi & ~on_lo, f"dead_band {leg}: off while running"),
                    Assert(j <= dt, f"dead_band {leg}: elapsed <= dead_time"),
                    Assert((before == 0) | (off >= j - 1), f"dead_band {leg}: off counted"),
                ]
        return m


class QEPProperties(Wrapper):
    """The QEP's counter never wraps (module docstring), for either form of its limit test.

    Parameters
    ----------
    plan : QEPPlan
        The QEP proven (the IC's: 32 bits, filter 4; ``pipelined`` at 100 MHz).
    """

    properties = ("no_wrap",)

    def __init__(self, plan=None, *, name=None, source=None):
        self.plan = plan if plan is not None else QEPPlan()
        suffix = "_pipelined" if self.plan.pipelined else ""
        super().__init__(name or f"qep_{self.plan.width}{suffix}")
        self.qep = (source or hdl.qep).QEP(plan=self.plan)
        for port in ("a", "b", "z", "index_clear", "load"):
            setattr(self, port, self._free(Signal(name=port)))
        self.load_value = self._free(Signal.like(self.qep.load_value, name="load_value"))

    def elaborate(self, platform):
        m = Module()
        m.submodules.qep = qep = self.qep
        m.d.comb += [getattr(qep, port).eq(getattr(self, port))
                     for port in ("a", "b", "z", "index_clear", "load", "load_value")]
        fmt = qep.position_format
        hi, lo = fmt.max_raw, fmt.min_raw
        valid = self._past_valid(m)
        past = lambda value, name: self._past(m, value, name)  # noqa: E731
        position = qep.position
        was = past(position, "position")
        loaded, loaded_value = past(self.load, "load"), past(self.load_value, "load_value")
        reset = past(ResetSignal(), "rst")
        limit = Mux(qep.dir, hi, lo)
        with m.If(valid & ~reset):
            with m.If(loaded):
                m.d.comb += [Assert(position == loaded_value, "no_wrap: load"),
                             Assert(~qep.overflow, "no_wrap: no overflow on load")]
            with m.Elif(~qep.count_en):
                m.d.comb += [Assert(position == was, "no_wrap: hold"),
                             Assert(~qep.overflow, "no_wrap: no overflow without a count")]
            with m.Elif(was == limit):
                m.d.comb += [Assert(position == was, "no_wrap: saturate"),
                             Assert(qep.overflow, "no_wrap: overflow flagged")]
            with m.Else():
                m.d.comb += [
                    Assert(position.as_unsigned() == Mux(qep.dir, was + 1, was - 1)[:len(position)],
                           "no_wrap: count by one"),
                    Assert(~qep.overflow, "no_wrap: no overflow inside the range"),
                ]
        if self.plan.pipelined:
            m.d.comb += [Assert(qep._at_max == (position == hi), "no_wrap: at_max flag"),
                         Assert(qep._at_min == (position == lo), "no_wrap: at_min flag")]
        return m


class FaultProperties(Wrapper):
    """The axis's sticky fault register and its trip (module docstring)."""

    properties = ("sticky", "trip")

    def __init__(self, *, name="faults", source=None):
        super().__init__(name)
        self.faults = (source or hdl.axis).StickyFaults()
        self.events = self._free(Signal.like(self.faults.events, name="events"))
        self.clear = self._free(Signal.like(self.faults.clear, name="clear"))
        self.trip_mask = self._free(Signal.like(self.faults.trip_mask, name="trip_mask"))

    def elaborate(self, platform):
        m = Module()
        m.submodules.faults = faults = self.faults
        m.d.comb += [faults.events.eq(self.events), faults.clear.eq(self.clear),
                     faults.trip_mask.eq(self.trip_mask)]
        valid = self._past_valid(m)
        past = lambda value, name: self._past(m, value, name)  # noqa: E731
        events, clear = past(self.events, "events"), past(self.clear, "clear")
        mask, fault = past(self.trip_mask, "trip_mask"), past(faults.fault, "fault")
        reset = past(ResetSignal(), "rst")
        n = len(self.events)
        with m.If(valid & ~reset):
            for bit in range(n):
                m.d.comb += [
                    Assert(faults.fault[bit] == (events[bit] | (fault[bit] & ~clear[bit])),
                           f"sticky: bit {bit}"),
                ]
            kept = events | (fault[:n] & ~clear[:n])
            tripped = (kept & mask).any() | (fault[n] & ~clear[n])
            m.d.comb += Assert(faults.fault[n] == tripped, "trip: tripped bit")
        return m



class TripProperties(Wrapper):
    """A whole axis of the shared build (its loops' datapaths outside, their links free) fed
    by a :class:`~hdl.pwm.Carrier`: a trip or enable low turns the gates off (module
    docstring).

    With :class:`FaultProperties`' ``trip`` (an unmasked event sets ``tripped`` in the next
    cycle) this bounds the time from a trip event to all gates off to two cycles.

    Parameters
    ----------
    plan : AxisPlan
        The axis proven (the IC's: ``ICPlan.build(...).axis``).
    """

    properties = ("trip_off",)

    def __init__(self, plan=None, *, name=None, source=None):
        self.plan = plan if plan is not None else AxisPlan()
        super().__init__(name or f"axis_trip_{self.plan.pwm.dead_time}")
        source = source or hdl.axis
        self.axis = source.Axis(plan=self.plan, shared=True)
        self.carrier = hdl.pwm.Carrier(plan=self.plan.pwm)
        self._inputs = []
        for path, member, value in self.axis.signature.flatten(self.axis):
            if path[0] == "carrier" or member.flow != wiring.In:
                continue
            name = "_".join(str(part) for part in path)
            self._inputs.append((value, self._free(Signal.like(value, name=f"free_{name}"))))

    def elaborate(self, platform):
        m = Module()
        m.submodules.axis = axis = self.axis
        m.submodules.carrier = carrier = self.carrier
        wiring.connect(m, carrier, axis.carrier)
        m.d.comb += [value.eq(free) for value, free in self._inputs]
        valid = self._past_valid(m)
        past = lambda value, name: self._past(m, value, name)  # noqa: E731
        tripped = past(axis.fault[hdl.axis.FAULT_BIT["tripped"]], "tripped")
        enabled = past(axis.enable, "enable")
        with m.If(valid & tripped):
            m.d.comb += Assert(axis.gates == 0, "trip_off: tripped")
        with m.If(valid & ~enabled):
            m.d.comb += Assert(axis.gates == 0, "trip_off: enable low")
        return m


class WatchdogProperties(Wrapper):
    """The watchdog expires exactly its time after the last restart (module docstring)."""

    properties = ("watchdog",)

    def __init__(self, *, name="watchdog", source=None):
        super().__init__(name)
        self.dog = (source or hdl.watchdog).Watchdog()
        self.time = self._free(Signal.like(self.dog.time, name="time"))
        self.restart = self._free(Signal(name="restart"))

    def elaborate(self, platform):
        m = Module()
        m.submodules.dog = dog = self.dog
        m.d.comb += [dog.time.eq(self.time), dog.restart.eq(self.restart)]
        valid = self._past_valid(m)
        past = lambda value, name: self._past(m, value, name)  # noqa: E731
        restarted, reset = past(self.restart, "restart"), past(ResetSignal(), "rst")
        past_time = past(self.time, "time")
        with m.If(valid & ~restarted & ~reset):
            m.d.comb += Assume(self.time == past_time)
        # Cycles since the last restart (1 in the cycle after it), saturating one above the
        # longest time; 0 before any restart.
        limit = (1 << len(self.time))
        since = Signal(range(limit + 1), name="since")
        with m.If(self.restart):
            m.d.sync += since.eq(1)
        with m.Elif((since != 0) & (since != limit)):
            m.d.sync += since.eq(since + 1)
        on = self.time != 0
        m.d.comb += Assert(dog.expired == (on & (since != 0) & (since >= self.time)),
                           "watchdog: expired")
        # Invariants: the count is the time since the restart, held at the time (and where
        # it was while the watchdog is off).
        elapsed = dog._elapsed
        m.d.comb += [Assert(since <= limit, "watchdog: since saturates"),
                     Assert((elapsed == 0) == (since == 0), "watchdog: started")]
        with m.If(on & (since != 0)):
            m.d.comb += Assert(elapsed == Mux(since < self.time, since, self.time),
                               "watchdog: elapsed")
        with m.If(~on):
            m.d.comb += Assert(elapsed <= 1, "watchdog: off")
        return m
