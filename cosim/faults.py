"""``motion-ic faults``: a fault-injection campaign in the closed loop.

Each case runs the point-to-point scenario on the IC (gateware engine) against the plant
with the IC's safety features armed as :data:`ARMING` states, and injects one fault at
``t_fault`` seconds into the motion on one axis (the one that moves farthest; every axis for
the DC link and the firmware). The faults:

``none``
    Nothing: the armed limits must not trip a healthy run.
``encoder_break``
    Channel A of the axis's encoder stuck low (a broken line pulled down): the decoder sees
    B alone and the count dithers while the motor runs away.
``glitch_burst``
    A burst of 20 transitions on A and B together, each held past the glitch filter: illegal
    transitions.
``stall``
    Locked rotor: the joint stops dead and stays.
``dc_sag``
    The DC link of every bridge drops to 50 %.
``firmware_stop``
    The firmware stops: no register access at all from then on (the IC's watchdog is the
    only thing left).
``write_lost``
    One position command write of the axis lost on the bus.
``command_jump``
    The axis's position command jumps by :data:`JUMP_COUNTS` and stays there (a firmware
    bug).

The firmware's reaction (:class:`_Campaign`): at every tick it reads the IC's faults and, on
a trip of any axis or the watchdog, disables every axis (``CTRL = 0``); it never clears a
fault. The safe state is the faulted axis's bridge with all four switches off for the
rest of the run (every bridge, for the watchdog); a fault the loops ride through (the DC
link sag, a lost write) is safe when no trip is needed: the arm stays within the
following-error limit of its trajectory. For each case the campaign reports the fault flags
the IC raised, whether the safe state was reached, the time from the fault to it (to one
co-simulation quantum), the largest excursion of the true joint (the plant's, in encoder
counts) from the trajectory after the fault, and the largest current of the faulted axis.
"""

import dataclasses
import math
import sys

import numpy as np

from description.regmap import AXIS_FAULTS, GLOBAL_FAULTS
from description.formats import LEG_STATES

from .engines.base import EDGE_DTYPE, PIN_BITS
from .run import RunHooks, RunOptions, run_scenario


__all__ = ["FAULTS", "ARMING", "JUMP_COUNTS", "FaultOutcome", "run_fault", "campaign"]


#: The cases, in the order the campaign runs them, with what they inject.
FAULTS = {
    "none": "no fault (the armed limits must not trip a healthy move)",
    "encoder_break": "encoder channel A stuck low",
    "glitch_burst": "20 illegal transitions (A and B together), each past the filter",
    "stall": "locked rotor",
    "dc_sag": "DC link of every bridge at 50 %",
    "firmware_stop": "firmware stops all register access",
    "write_lost": "one position command write lost",
    "command_jump": "position command jumps by JUMP_COUNTS",
}

#: What the campaign arms before enabling the axes: the watchdog time, every axis's
#: following-error limit (counts) and time (ticks), stall time (ticks), and the faults that
#: trip an axis.
ARMING = {
    "watchdog_s": 5e-3,
    "following_counts": 6000,
    "following_ticks": 3,
    "stall_ticks": 10,
    "trip_mask": ("following", "stall", "qep_illegal", "qep_overflow", "spd_overflow"),
}
#: Size of the command jump of ``command_jump``, counts.
JUMP_COUNTS = 40000
#: Transitions in a glitch burst, and how long each is held, cycles (past any glitch filter).
BURST_EDGES, BURST_HOLD = 20, 40

_OFF = LEG_STATES.index("off")
_TRIPPED = 1 << [name for name, _ in AXIS_FAULTS].index("tripped")
_WATCHDOG = 1 << [name for name, _ in GLOBAL_FAULTS].index("watchdog")


@dataclasses.dataclass(frozen=True)
class FaultOutcome:
    """One case of the campaign (module docstring).

    Attributes
    ----------
    name : str
    axis : int
        The faulted axis (the one moved farthest).
    flag : str
        The safety faults raised (trips and the watchdog: ``"J1.following"``,
        ``"watchdog"``; several joined by ``","``), or ``"none"``.
    flags : tuple of str
        Every sticky fault set at the end of the run, the loops' saturation flags
        included (nothing is cleared during a case).
    safe : bool
    time_to_safe_ms : float or None
        From the fault to the safe state (None when not reached, or not needed).
    max_excursion_counts : int
        Largest ``|true joint - trajectory|`` of the faulted axis after the fault, counts.
    peak_current_a : float
        Largest ``|current|`` of the faulted axis after the fault, A.
    rows : int
        Rows of the run's trace; ``rows_expected``: one per position tick of the run.
    """

    name: str
    axis: int
    flag: str
    flags: tuple
    safe: bool
    time_to_safe_ms: "float | None"
    max_excursion_counts: int
    peak_current_a: float
    rows: int
    rows_expected: int

    def as_dict(self):
        return dataclasses.asdict(self) | {"flags": list(self.flags)}


class _Campaign(RunHooks):
    """The hooks of one case: arms the IC, injects the fault, plays the firmware's
    reaction, and watches the plant and the bridges after the fault."""

    clear_faults = False

    def __init__(self, name, t_fault):
        if name not in FAULTS:
            raise ValueError(f"fault must be one of {', '.join(FAULTS)}, not {name!r}")
        self.name, self.t_fault = name, t_fault
        self.injector = self
        self.fault_cycle = None      # the firmware's first tick at or after t_fault
        self.fault_time = None       # the plant's time then, s
        self.fault_tick = None
        self.stopped = False         # the firmware disabled the axes
        self.planned = None          # the trajectory's sample of the last tick
        self._lock = None
        self._injected_edges = False
        self._pending = []
        self._burst_end = None
        # Per quantum after the fault: plant time at its end, faulted bridge off, all off.
        self.quanta = []
        self.max_excursion = 0.0
        self.peak_current = 0.0
        self.flags = ()

    def attach(self, coupling):
        self.coupling = coupling

    def start(self, plan, plant, trajectory):
        self.plan, self.plant = plan, plant
        self.axis = _moving_axis(trajectory)
        self._scale = plant.encoders[self.axis].counts_per_rev / (2 * np.pi)

    # -------------------------------------------------------------- firmware
    def arm(self, driver, plan):
        driver.set_watchdog(ARMING["watchdog_s"])
        for n in range(plan.n_axes):
            driver.configure_trips(n, following_counts=ARMING["following_counts"],
                                   following_ticks=ARMING["following_ticks"],
                                   stall_ticks=ARMING["stall_ticks"])
            driver.write(f"axis{n}.TRIP_MASK", _mask(ARMING["trip_mask"]))

    def tick(self, k, driver, engine, setpoints):
        t = k / self.plan.timer.pos_hz
        self.planned = np.asarray(setpoints, dtype=float)
        if self.fault_cycle is None and k >= 0 and t >= self.t_fault:
            self.fault_cycle, self.fault_time, self.fault_tick = engine.cycle, self.plant.t, k
            if self.name == "dc_sag":
                # The bridges' DC link as the co-simulation applies it.
                self.coupling.dc_link *= 0.5
        faulted = self.fault_cycle is not None
        if faulted and self.name == "firmware_stop":
            return None
        # The firmware's reaction to a trip or the watchdog: every axis off.
        if not self.stopped:
            words = [driver.read(f"axis{n}.FAULT") for n in range(self.plan.n_axes)]
            if any(w & _TRIPPED for w in words) or driver.read("global.FAULT") & _WATCHDOG:
                for n in range(self.plan.n_axes):
                    driver.disable(n)
                self.stopped = True
        if faulted and self.name == "write_lost" and k == self.fault_tick:
            # Every axis's command but the faulted one's: that write never arrives.
            for n, value in enumerate(setpoints):
                if n != self.axis:
                    driver.set_position(n, value)
            return None
        if faulted and self.name == "command_jump":
            setpoints = list(setpoints)
            setpoints[self.axis] += JUMP_COUNTS
        return setpoints

    def finish(self, driver):
        # Nothing is ever cleared: the words at the end hold every fault of the run.
        flags = [name for name in _names(GLOBAL_FAULTS, driver.read("global.FAULT"))]
        for n in range(self.plan.n_axes):
            joint = self.plan.robot.joints[n].name
            flags += [f"{joint}.{name}"
                      for name in _names(AXIS_FAULTS, driver.read(f"axis{n}.FAULT"))]
        self.flags = tuple(flags)

    # -------------------------------------------------------------- plant and pins
    def _pins(self):
        """The axis's true pins at the plant's present angle."""
        count = int(np.floor(self.plant.state.theta_m[self.axis] * self._scale))
        a, b, z = self.plant.encoders[self.axis].signals(count)
        return a << PIN_BITS["a"] | b << PIN_BITS["b"] | z << PIN_BITS["z"]

    def edges(self, edges, first_cycle, cycles):
        if self.fault_cycle is None or self.name not in ("encoder_break", "glitch_burst"):
            return edges
        axis, a_bit, b_bit = self.axis, 1 << PIN_BITS["a"], 1 << PIN_BITS["b"]
        end = first_cycle + cycles
        if not self._injected_edges:
            # The injected edges, from the quantum the fault falls in on; each quantum
            # applies those that fall inside it.
            self._injected_edges = True
            start = max(first_cycle, self.fault_cycle)
            pins = self._pins()
            if self.name == "encoder_break":
                self._pending = [(start, pins & ~a_bit)]
            else:
                self._pending = []
                for i in range(BURST_EDGES):
                    pins ^= a_bit | b_bit
                    self._pending.append((start + i * BURST_HOLD, pins))
                self._burst_end = start + BURST_EDGES * BURST_HOLD
        extra = [(c, axis, p) for c, p in self._pending if c < end]
        self._pending = [(c, p) for c, p in self._pending if c >= end]
        if edges is not None:
            edges = edges.copy()
            mine = edges["axis"] == axis
            if self.name == "encoder_break":
                # The broken line reads low whatever the disc does.
                edges["pins"][mine] &= np.uint8(0xFF ^ a_bit)
            else:
                # The burst holds the pins: the disc's own edges during it are lost.
                edges = edges[~(mine & (edges["cycle"] < self._burst_end))]
        if self.name == "glitch_burst" and first_cycle <= self._burst_end < end:
            # After the burst the pins are the disc's again.
            extra.append((self._burst_end, axis, self._pins()))
        if not extra:
            return edges
        added = np.array(extra, dtype=EDGE_DTYPE)
        merged = added if edges is None or not len(edges) else np.concatenate([edges, added])
        return np.sort(merged, order="cycle", kind="stable")

    def stepped(self, plant, state, counts):
        if self.fault_cycle is None:
            return
        n, axis = plant.dof, self.axis
        if self.name == "stall":
            # The joint held where the fault found it, at rest; the rest of the state runs on.
            if self._lock is None:
                self._lock = float(plant.x[n + axis])
            x = plant.x.copy()
            x[n + axis], x[2 * n + axis] = self._lock, 0.0
            plant.reset(x[n:2 * n], qd=x[2 * n:], current=x[:n], t=plant.t)
        true = plant.x[n + axis] * plant.transmissions[axis] * self._scale
        self.max_excursion = max(self.max_excursion, abs(true - self.planned[axis]))
        self.peak_current = max(self.peak_current, abs(float(plant.x[axis])))
        off = counts[..., _OFF] == counts.sum(axis=-1)
        self.quanta.append((self.plant.t, bool(off[axis].all()), bool(off.all())))


def _mask(names):
    bits = {name: bit for bit, (name, _) in enumerate(AXIS_FAULTS)}
    return sum(1 << bits[name] for name in names)


def _moving_axis(trajectory):
    counts = np.asarray(trajectory.counts, dtype=float)
    return int(np.argmax(np.abs(counts[-1] - counts[0])))


def run_fault(name, *, scenario="ptp", t_fault=0.3, duration=0.6, settle=0.05, engine=None,
              output=None, progress=False):
    """Run one case of the campaign (module docstring); returns a :class:`FaultOutcome`.

    Parameters
    ----------
    name : str
        A key of :data:`FAULTS`.
    scenario : str or Scenario
        A built-in scenario name or a scenario (default: ``ptp``).
    t_fault : float
        Seconds into the motion at which the fault strikes, in ``(0, duration)``.
    duration : float
        Seconds of motion simulated.
    settle : float
        Seconds of holding before the motion.
    engine : str or None
        Gateware engine (None: the fastest available).
    output : path or None
        Folder for the run's ``traces.csv`` and ``summary.json``.

    Raises
    ------
    ValueError
        An unknown fault or a fault time outside the run (the message names it).
    """
    from firmware_model.scenarios import builtin_scenarios

    if name not in FAULTS:
        raise ValueError(f"fault must be one of {', '.join(FAULTS)}, not {name!r}")
    if not 0 < t_fault < duration:
        raise ValueError(f"t_fault must be in (0, duration = {duration!r}) s, not {t_fault!r}")
    if isinstance(scenario, str):
        scenario = builtin_scenarios()[scenario]
    options = RunOptions(engine=engine, settle=settle, duration=duration, progress=progress)
    hooks = _Campaign(name, t_fault)
    result = run_scenario(scenario, options, hooks=hooks)
    flags = hooks.flags
    tripped = any(f.endswith(".tripped") for f in flags) or "watchdog" in flags
    safe, t_safe = False, None
    if hooks.fault_time is not None and tripped:
        # The first quantum from which the bridge (every bridge, for the watchdog) stays
        # off to the end.
        column = 2 if "watchdog" in flags else 1
        last_on = max((i for i, q in enumerate(hooks.quanta) if not q[column]), default=-1)
        if last_on + 1 < len(hooks.quanta):
            safe = True
            start = hooks.quanta[last_on][0] if last_on >= 0 else hooks.fault_time
            t_safe = max(0.0, start - hooks.fault_time)
    elif hooks.fault_time is not None:
        # Ridden through: safe when the arm stayed within the following-error limit.
        safe = hooks.max_excursion < ARMING["following_counts"]
    pos_hz = hooks.plan.timer.pos_hz
    rows_expected = round(settle * pos_hz) + math.ceil(duration * pos_hz)
    if output is not None:
        _write(result, output)
    safety = set(ARMING["trip_mask"]) | {"watchdog"}
    flag = ",".join(f for f in flags if f.rpartition(".")[2] in safety) or "none"
    return FaultOutcome(
        name=name, axis=hooks.axis, flag=flag, flags=flags, safe=bool(safe),
        time_to_safe_ms=None if t_safe is None else round(1e3 * t_safe, 3),
        max_excursion_counts=int(round(hooks.max_excursion)),
        peak_current_a=round(hooks.peak_current, 3), rows=len(result.trace),
        rows_expected=rows_expected)


def campaign(names=None, *, output=None, progress=False, **options):
    """Every case of :data:`FAULTS` (or ``names``), each into ``output/<name>/`` when
    given; returns the list of :class:`FaultOutcome`. With ``progress`` each outcome is
    printed on stderr as its case ends."""
    from pathlib import Path

    names = list(FAULTS) if names is None else list(names)
    outcomes = []
    for name in names:
        outcomes.append(run_fault(name, output=None if output is None else Path(output) / name,
                                  **options))
        if progress:
            print(f"{name}: {outcomes[-1]}", file=sys.stderr, flush=True)
    return outcomes


def _names(flags, word):
    return [name for bit, (name, _) in enumerate(flags) if word >> bit & 1]


def _write(result, output):
    import json
    from pathlib import Path

    from .outputs import summarize, write_trace

    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    write_trace(result.trace, out / "traces.csv")
    summary = {key: (float(value) if isinstance(value, (np.floating, float)) else value)
               for key, value in summarize(result.trace, moving_only=False).items()
               if not isinstance(value, (list, tuple, dict, np.ndarray))}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
