"""Gate-drive checks of one axis: carrier period, dead band, on-time and shoot-through,
measured on the IC's ``gates`` outputs.

Each axis drives an H-bridge of two legs, four gates (README): ``[4n]`` a_hi, ``[4n+1]``
a_lo, ``[4n+2]`` b_hi, ``[4n+3]`` b_lo; 1 = switch on. Per leg, in clock cycles:

* **shoot-through**: both switches of the leg on in the same cycle; never allowed.
* **dead band**: at every off-to-on edge of a switch, the cycles since its partner turned
  off (both off in between). The IC's is 64 cycles in the default build.
* **on-time**: length of each complete on pulse of a switch.
* **period**: cycles between successive commutations (off-to-on edges after the partner
  turned off) of the same switch; the carrier period (2,778 cycles in the default build)
  when the duty holds still.

:class:`GateTrace` does the measuring on samples ``(cycle, bits)``, with no simulator;
:class:`GateMonitor` feeds it from a running cocotb simulation and :meth:`GateMonitor.check`
raises :exc:`AssertionError` naming the axis, leg, switch and cycle of the first violation.
"""

from dataclasses import dataclass, field

import cocotb
from cocotb.simtime import convert, get_sim_time
from cocotb.triggers import ReadOnly


__all__ = ["GateMonitor", "GateTrace", "LegTrace", "SWITCHES"]

#: Gate names of one axis, in bit order.
SWITCHES = ("a_hi", "a_lo", "b_hi", "b_lo")


@dataclass
class LegTrace:
    """What one leg did (cycles counted from the trace's first sample).

    Attributes
    ----------
    name : str
        ``"A"`` or ``"B"``.
    switches : tuple of str
        The high and low side's names (``("a_hi", "a_lo")``).
    dead_bands : list of (cycle, cycles, switch)
        At each off-to-on edge whose partner's last turn-off was seen: the cycle of the
        edge, the cycles since the partner turned off, the switch turning on.
    on_times : dict
        ``{switch: [(cycle it turned on, cycles on), ...]}``, complete pulses only.
    periods : dict
        ``{switch: [(cycle, cycles since its previous turn-on), ...]}``, between two
        turn-ons that both followed the partner's turn-off (commutations), so the first
        turn-on after enable, from all gates off, starts no period.
    shoot_through : list of int
        Cycles at which both switches turned on together (one per event).
    shoot_through_cycles : int
        Cycles spent with both switches on.
    """

    name: str
    switches: tuple
    dead_bands: list = field(default_factory=list)
    on_times: dict = field(default_factory=dict)
    periods: dict = field(default_factory=dict)
    shoot_through: list = field(default_factory=list)
    shoot_through_cycles: int = 0
    _level: list = field(default=None, repr=False)
    _last_on: list = field(default_factory=lambda: [None, None], repr=False)
    _last_off: list = field(default_factory=lambda: [None, None], repr=False)
    _commutated: list = field(default_factory=lambda: [False, False], repr=False)
    _both_since: int = field(default=None, repr=False)

    def __post_init__(self):
        self.on_times = {sw: [] for sw in self.switches}
        self.periods = {sw: [] for sw in self.switches}

    def _forget(self, cycle):
        if self._both_since is not None:
            self.shoot_through_cycles += cycle - self._both_since
        self._level, self._both_since = None, None
        self._last_on, self._last_off = [None, None], [None, None]
        self._commutated = [False, False]

    def _sample(self, cycle, levels):
        prev = self._level
        self._level = list(levels)
        if prev is None:
            if all(levels):
                self.shoot_through.append(cycle)
                self._both_since = cycle
            return
        for sw in (0, 1):                    # turn-offs first: an off and an on in one
            if prev[sw] and not levels[sw]:  # cycle is a dead band of 0
                self._last_off[sw] = cycle
                if self._last_on[sw] is not None:
                    self.on_times[self.switches[sw]].append(
                        (self._last_on[sw], cycle - self._last_on[sw]))
        for sw in (0, 1):
            if levels[sw] and not prev[sw]:
                partner = self._last_off[1 - sw]
                commutation = partner is not None
                if commutation:
                    self.dead_bands.append((cycle, cycle - partner, self.switches[sw]))
                    if self._last_on[sw] is not None and self._commutated[sw]:
                        self.periods[self.switches[sw]].append(
                            (cycle, cycle - self._last_on[sw]))
                self._last_on[sw] = cycle
                self._commutated[sw] = commutation
        if all(levels) and not all(prev):
            self.shoot_through.append(cycle)
            self._both_since = cycle
        elif all(prev) and not all(levels):
            self.shoot_through_cycles += cycle - self._both_since
            self._both_since = None

    @property
    def min_dead_band(self):
        """The shortest dead band seen, or None."""
        return min((band for _, band, _ in self.dead_bands), default=None)


class GateTrace:
    """Measures the legs of one axis from its gate states.

    Parameters
    ----------
    axis : int
        Which axis's four bits of the samples to read (``[4*axis + 3 : 4*axis]``).
    """

    def __init__(self, axis=0):
        if isinstance(axis, bool) or not isinstance(axis, int) or axis < 0:
            raise ValueError(f"axis must be an integer >= 0, not {axis!r}")
        self.axis = axis
        self.legs = (LegTrace("A", SWITCHES[0:2]), LegTrace("B", SWITCHES[2:4]))
        self.cycles = 0
        self.samples = 0
        self.unknown = 0

    @classmethod
    def of(cls, samples, axis=0):
        """The trace of one sample per cycle (ints: the gates port's value)."""
        trace = cls(axis)
        for cycle, bits in enumerate(samples):
            trace.sample(cycle, bits)
        return trace

    def sample(self, cycle, bits):
        """The gates read ``bits`` (the whole port's value, or None for X/Z) from ``cycle``
        on. Samples come in cycle order; repeating a state is allowed."""
        self.cycles = max(self.cycles, cycle)
        self.samples += 1
        if bits is None:
            self.unknown += 1
            for leg in self.legs:
                leg._forget(cycle)
            return
        four = bits >> (4 * self.axis) & 0xF
        for k, leg in enumerate(self.legs):
            leg._sample(cycle, (four >> (2 * k) & 1, four >> (2 * k + 1) & 1))

    def summary(self):
        """``{leg: {"min_dead_band", "periods", "on_times", "shoot_through"}}``: the
        distinct values seen (sets), for a log line."""
        return {leg.name: {
            "min_dead_band": leg.min_dead_band,
            "periods": {sw: sorted({p for _, p in v}) for sw, v in leg.periods.items() if v},
            "on_times": {sw: sorted({t for _, t in v}) for sw, v in leg.on_times.items() if v},
            "shoot_through": len(leg.shoot_through)} for leg in self.legs}

    def check(self, *, dead_time=None, period=None, on_time=None, tolerance=0):
        """Raise :exc:`AssertionError` on shoot-through, or a measurement off its expected
        value.

        Parameters
        ----------
        dead_time : int, optional
            Least dead band, cycles: every measured dead band must be at least this; at
            least one must have been measured.
        period : int, optional
            Carrier period, cycles: every turn-on interval of every switch that switched
            twice must be within ``tolerance`` of it; at least one must have been measured.
        on_time : int, optional
            Every complete on pulse of a high side (a_hi, b_hi) must be within
            ``tolerance`` of it; at least one must have been seen.
        tolerance : int
            Cycles that ``period`` and ``on_time`` may be off.

        Returns
        -------
        dict
            :meth:`summary`.
        """
        where = f"axis {self.axis}"
        if self.samples == self.unknown:
            raise AssertionError(f"{where}: no defined gate state recorded (was the monitor started, the IC reset?)")
        for leg in self.legs:
            if leg.shoot_through:
                raise AssertionError(
                    f"{where} leg {leg.name}: shoot-through, {leg.switches[0]} and "
                    f"{leg.switches[1]} both on, {len(leg.shoot_through)} time(s), first at "
                    f"cycle {leg.shoot_through[0]}")
        if dead_time is not None:
            bands = [(leg, b) for leg in self.legs for b in leg.dead_bands]
            if not bands:
                raise AssertionError(f"{where}: no dead band measured (no switch turned on "
                                     f"after its partner turned off)")
            short = [(leg, b) for leg, b in bands if b[1] < dead_time]
            if short:
                leg, (cycle, band, switch) = short[0]
                partner = leg.switches[1 - leg.switches.index(switch)]
                raise AssertionError(
                    f"{where} leg {leg.name}: dead band {band} cycles < {dead_time} expected: "
                    f"{partner} off at cycle {cycle - band}, {switch} on at cycle {cycle} "
                    f"({len(short)} of {len(bands)} edges short)")
        if period is not None:
            measured = [(leg, sw, p) for leg in self.legs for sw, v in leg.periods.items()
                        for p in v]
            if not measured:
                raise AssertionError(f"{where}: no carrier period measured (no switch turned "
                                     f"on twice)")
            off = [(leg, sw, p) for leg, sw, p in measured if abs(p[1] - period) > tolerance]
            if off:
                leg, sw, (cycle, p) = off[0]
                raise AssertionError(
                    f"{where} leg {leg.name}: {sw} period {p} cycles, expected {period} "
                    f"+/- {tolerance}, at cycle {cycle} ({len(off)} of {len(measured)} off)")
        if on_time is not None:
            pulses = [(sw, t) for leg in self.legs for sw in leg.switches[:1]
                      for t in leg.on_times[sw]]
            if not pulses:
                raise AssertionError(f"{where}: no complete high-side on pulse seen")
            off = [(sw, t) for sw, t in pulses if abs(t[1] - on_time) > tolerance]
            if off:
                sw, (cycle, t) = off[0]
                raise AssertionError(
                    f"{where}: {sw} on for {t} cycles from cycle {cycle}, expected {on_time} "
                    f"+/- {tolerance} ({len(off)} of {len(pulses)} pulses off)")
        return self.summary()


class GateMonitor:
    """Watches one axis's gates in a running cocotb simulation.

    The monitor wakes on every change of the ``gates`` port, reads its settled value and
    counts time in clock cycles from the time of the change (gates are registered, so
    they change on clock edges).

    Parameters
    ----------
    gates : cocotb handle
        The gates port (``dut.gates``: four bits per axis).
    period_ns : float
        The clock period, ns (a whole number of simulator steps).
    axis : int
        The axis to watch.

    Examples
    --------
    ::

        monitor = GateMonitor(dut.gates, period_ns=20, axis=0).start()
        ...                                    # enable the axis, let it run
        monitor.check(dead_time=64, period=2778, on_time=2 * 400 - 64)
    """

    def __init__(self, gates, *, period_ns, axis=0):
        if not period_ns > 0:
            raise ValueError(f"period_ns must be > 0, not {period_ns!r}")
        if 4 * axis + 4 > len(gates):
            raise ValueError(f"axis must be in [0, {len(gates) // 4 - 1}] for a "
                             f"{len(gates)}-bit gates port, not {axis!r}")
        self.gates, self.period_ns, self.axis = gates, period_ns, axis
        self.trace = GateTrace(axis)
        self._task = None
        self._t0 = None
        self._period_steps = None

    def start(self):
        """Start watching (a background task); returns the monitor."""
        if self._task is None:
            self._task = cocotb.start_soon(self._run())
        return self

    def stop(self):
        """Stop watching; the measurements stay."""
        if self._task is not None:
            self._task.cancel()
            self._task = None

    def clear(self):
        """Forget the measurements: measure from now (e.g. once a new duty holds)."""
        self.trace = GateTrace(self.axis)
        self._t0 = None
        self.trace.sample(self._now(), self._read())

    def _now(self):
        # Whole cycles since the first sample, in integer simulator steps: gates change on
        # rising edges only, so every change lands in the cycle of its edge whatever the
        # phase of the first sample (a rounded float time would tie at half cycles).
        if self._period_steps is None:
            self._period_steps = int(convert(self.period_ns, "ns", to="step"))
        t = int(get_sim_time(unit="step"))
        if self._t0 is None:
            self._t0 = t
        return (t - self._t0) // self._period_steps

    def _read(self):
        value = self.gates.value
        return value.to_unsigned() if value.is_resolvable else None

    async def _run(self):
        await ReadOnly()
        self.trace.sample(self._now(), self._read())
        while True:
            await self.gates.value_change
            await ReadOnly()
            self.trace.sample(self._now(), self._read())

    @property
    def legs(self):
        return self.trace.legs

    @property
    def shoot_through(self):
        """Shoot-through events seen on either leg."""
        return sum(len(leg.shoot_through) for leg in self.trace.legs)

    def summary(self):
        return self.trace.summary()

    def check(self, *, dead_time=None, period=None, on_time=None, tolerance=0):
        """:meth:`GateTrace.check` on what was seen so far (call at a quiet moment: a pulse
        still on is not counted)."""
        self.trace.sample(self._now(), self._read())
        return self.trace.check(dead_time=dead_time, period=period, on_time=on_time,
                                tolerance=tolerance)
