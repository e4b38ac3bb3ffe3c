"""Lock-step coupling of the IC's gateware (an engine) and the float plant, one quantum at a
time.

Time is counted in clock cycles of the IC; quantum ``k`` covers cycles
``[k*N, (k+1)*N)`` and plant time ``[k*N/f, (k+1)*N/f)``. In each quantum:

1. the plant advances over the quantum with the average bridge voltage of the *previous*
   quantum (the switch-state counts of its PWM; dead band and diode conduction included),
   which gives the motor angles at the end and the exact times of the encoder edges inside;
2. the edges are scheduled at their cycles (the cycle in which each edge time falls) and the
   gateware runs the quantum natively with them, counting its gate states per leg.

So the encoder the IC sees is exact in time and the voltage the motor sees lags the PWM by
one quantum (10 us by default, against the speed loop's 655 us period and the carrier's
55.6 us); halving the quantum bounds the effect, and a test does that.
"""

import math
import operator
from dataclasses import dataclass

import numpy as np

from plant.articulated import quantum_step
from plant.inverter import _bad_bridge
from plant.kernel import njit

from .engines.base import EDGE_DTYPE, EngineError


__all__ = ["EDGE_DTYPE", "Coupling", "CurrentSensor", "schedule_edges"]


def schedule_edges(edges_per_axis, t0, first_cycle, cycles, clk_freq):
    """Encoder edges of one quantum as an :data:`EDGE_DTYPE` array sorted by cycle.

    An edge at time ``t`` changes the pins from the cycle in which ``t`` falls.
    """
    rows = []
    for axis, edges in enumerate(edges_per_axis):
        if edges.size:
            _append_rows(rows, axis, edges.times.tolist(), edges.channels.tolist(),
                         edges.levels.tolist(), edges.start, t0, first_cycle, cycles, clk_freq)
    return _edge_array(rows)


# A quantum holds a handful of edges: plain Python on lists beats numpy's per-call cost.
def _append_rows(rows, axis, times, channels, levels, start, t0, first_cycle, cycles,
                 clk_freq):
    """``(cycle, axis, pins)`` of one axis's edges (the fields of an EncoderEdges)."""
    level = list(start)
    last = cycles - 1
    for t, channel, value in zip(times, channels, levels):
        level[channel] = value
        offset = min(max(math.floor((t - t0) * clk_freq), 0), last)
        rows.append((first_cycle + offset, axis, level[0] | level[1] << 1 | level[2] << 2))


def _edge_array(rows):
    if not rows:
        return None
    rows.sort(key=_cycle)                       # stable: edges of one cycle keep their order
    return np.array(rows, dtype=EDGE_DTYPE)


_cycle = operator.itemgetter(0)


@njit(cache=True)
def _moved_edges(moved, theta, t0, t1, first_cycle, cycles, clk_freq, scales, counts_per_rev,
                 out):
    """:meth:`plant.encoder.Encoder.edge_lists` of the axes in the bit mask ``moved`` (their
    motor angles ``theta[0]`` at ``t0`` and ``theta[1]`` at ``t1``) scheduled as
    :func:`_append_rows` and :func:`_edge_array` do, into ``out`` (an :data:`EDGE_DTYPE`
    array), for encoders without noise. Returns the number of edges, or -1 - the number
    needed if ``out`` is too short, or ``-1`` with nothing written if an angle is not
    finite (the encoder then raises its own error)."""
    n = theta.shape[1]
    needed = 0
    for k in range(n):
        if moved >> k & 1:
            if not (np.isfinite(theta[0, k]) and np.isfinite(theta[1, k])):
                return -1
            # one A or B edge a count, and a Z edge at most every other count
            needed += 2 * abs(math.floor(theta[1, k] * scales[k])
                              - math.floor(theta[0, k] * scales[k]))
    if needed > out.shape[0]:
        return -1 - needed
    m = 0
    last = cycles - 1
    for k in range(n):
        if not moved >> k & 1:
            continue
        scale, cpr = scales[k], counts_per_rev[k]
        theta0, theta1 = theta[0, k], theta[1, k]
        c0, c1 = math.floor(theta0 * scale), math.floor(theta1 * scale)
        if c1 == c0:
            continue
        # the pins during count c0: A, B in Gray code, Z on the index count
        g = c0 % 4
        a, b, z = int(g == 1 or g == 2), int(g >= 2), int(c0 % cpr == 0)
        span = (t1 - t0) / (theta1 - theta0)
        step = 1 if c1 > c0 else -1
        old = c0
        while old != c1:
            new = old + step
            boundary = new if step > 0 else old     # entering new from below, or leaving old
            t = t0 + (boundary / scale - theta0) * span
            offset = min(max(math.floor((t - t0) * clk_freq), 0), last)
            go, gn = old % 4, new % 4
            if int(go == 1 or go == 2) != int(gn == 1 or gn == 2):
                a ^= 1
            else:
                b ^= 1
            out[m]["cycle"] = first_cycle + offset
            out[m]["axis"] = k
            out[m]["pins"] = a | b << 1 | z << 2
            m += 1
            if (old % cpr == 0) != (new % cpr == 0):
                z ^= 1
                out[m]["cycle"] = first_cycle + offset
                out[m]["axis"] = k
                out[m]["pins"] = a | b << 1 | z << 2
                m += 1
            old = new
    # stable insertion sort by cycle: edges of one cycle keep their order
    for i in range(1, m):
        cycle, axis, pins = out[i]["cycle"], out[i]["axis"], out[i]["pins"]
        j = i - 1
        while j >= 0 and out[j]["cycle"] > cycle:
            out[j + 1]["cycle"] = out[j]["cycle"]
            out[j + 1]["axis"] = out[j]["axis"]
            out[j + 1]["pins"] = out[j]["pins"]
            j -= 1
        out[j + 1]["cycle"] = cycle
        out[j + 1]["axis"] = axis
        out[j + 1]["pins"] = pins
    return m


# The compiled loop's state (int64): the engine's cycle, the coupling's cycle0, the status,
# its detail, and the quantum the loop left to Python; and why it stopped.
_CYCLE, _CYCLE0, _STATUS, _DETAIL, _C0, _CYCLES, _MOVED = range(7)
_REACHED, _BAD_BRIDGE, _EDGES_IN_PYTHON, _BAD_EDGE = range(4)


@njit(cache=True)
def _run_quanta(run, handle, first, limit, quantum, clk_freq, ints, times, counts, edges, K, Q,
                W, P, C, S, scales, counts_per_rev):
    """:meth:`Coupling.step` over and over, compiled: at least one quantum, then every one
    that starts before cycle ``limit``; the engine's ``run`` (a C function,
    :meth:`cosim.engines.verilator.VerilatorEngine.native_run`) writes the leg-state counts
    into ``counts``, which the next quantum's bridges read (with ``first`` false, none is
    run unless one starts before ``limit``). ``times[0]`` is the plant's
    time. Returns the status (also in ``ints``): reached, a bad bridge (nothing stepped),
    edges for Python (the plant stepped, the engine not: the quantum is in ``ints`` and its
    start in ``times[1]``), or an edge the engine refused."""
    cycle, cycle0 = ints[_CYCLE], ints[_CYCLE0]
    t = times[0]
    status = _REACHED
    while first or cycle < limit:
        first = False
        t0 = t
        c0 = cycle0 + np.int64(np.rint(t0 * clk_freq))
        cycles = max(quantum, cycle + 1 - c0)
        dt = cycles / clk_freq
        moved = quantum_step(dt, t0, counts, K, Q, W, P, C, S)
        if moved < 0:
            status = _BAD_BRIDGE
            ints[_DETAIL] = -1 - moved
            break
        t = t0 + dt
        m = 0
        if moved:
            m = _moved_edges(moved, Q[1:], t0, t, c0, cycles, clk_freq, scales,
                             counts_per_rev, edges)
            if m < 0:
                status = _EDGES_IN_PYTHON
                ints[_C0], ints[_CYCLES], ints[_MOVED] = c0, cycles, moved
                times[1] = t0
                break
        ran = c0 + cycles - cycle
        bad = run(handle, ran, m, edges.ctypes.data if m else 0, counts.ctypes.data)
        if bad:
            status = _BAD_EDGE
            ints[_DETAIL] = bad - 1
            break
        cycle += ran
    ints[_CYCLE] = cycle
    ints[_STATUS] = status
    times[0] = t
    return status


@dataclass(frozen=True)
class CurrentSensor:
    """The ADC of the current loop: ``full_scale`` amperes read as +/-2047 counts."""

    full_scale: float

    def counts(self, currents):
        return np.clip(np.rint(currents / self.full_scale * 2047), -2048, 2047).astype(np.int64)


class Coupling:
    """Engine + plant in lock step.

    Parameters
    ----------
    engine : cosim.engines.base.Engine
    plant : plant.plant.Plant
    quantum : int
        Cycles per quantum.
    current_sensor : CurrentSensor, optional
        Feeds the IC's current inputs at every quantum (current-loop ICs).
    record : bool
        Keep every quantum's leg-state counts in :attr:`history` (engine comparisons).
    native : bool
        Let :meth:`run_until` run quanta in one compiled loop where it can: an engine with
        a native run (Verilator), the plant's compiled arm dynamics, noiseless encoders,
        and no current sensor, recording or injector. The quanta are the same either way.
    injector : object, optional
        Changes a quantum (the fault campaign, :mod:`cosim.faults`):
        ``injector.attach(coupling)`` is called once with this coupling,
        ``injector.edges(edges, first_cycle, cycles)`` returns the encoder edges to apply
        (an EDGE_DTYPE array or None) in place of the plant's, and
        ``injector.stepped(plant, state, counts)`` sees the plant after each step and the
        quantum's leg-state counts, and may change the plant's state in place.

    Attributes
    ----------
    v_bridge : numpy.ndarray, shape (n,)
        Average bridge voltages applied over the last quantum, V; the same array, filled
        in place at every :meth:`step` (copy it to keep a quantum's values).
    """

    def __init__(self, engine, plant, *, quantum, current_sensor=None, record=False,
                 injector=None, native=True):
        if not isinstance(quantum, int) or quantum < 1:
            raise ValueError(f"quantum must be a positive number of cycles, not {quantum!r}")
        if engine.n_axes != plant.dof:
            raise ValueError(f"the IC has {engine.n_axes} axes but the robot {plant.dof} joints")
        self.engine = engine
        self.plant = plant
        self.quantum = quantum
        self.clk_freq = engine.clk_freq
        self.dt = quantum / engine.clk_freq
        self.current_sensor = current_sensor
        # The plant's own array: scaling it in place (a sag of the supply) scales the bridges.
        self.dc_link = plant.dc_link
        self._scales = np.array([e.counts_per_rev for e in plant.encoders]) / (2 * np.pi)
        self._counts = None
        # The plant fills these at every quantum (Plant.step_quantum).
        self.v_bridge = plant.quantum_voltages
        self._theta = plant.quantum_theta
        # Noiseless encoders' edges are scheduled by one compiled call into this buffer
        # (grown when a quantum needs more); noisy ones draw theirs in Python.
        self._counts_per_rev = np.array([e.counts_per_rev for e in plant.encoders],
                                        dtype=np.int64)
        self._edge_buffer = np.zeros(64, dtype=EDGE_DTYPE)
        # The compiled loop's buffers (run_until).
        self.native = native
        self._native_counts = np.zeros((plant.dof, 2, 4), dtype=np.int64)
        self._native_ints = np.zeros(7, dtype=np.int64)
        self._native_times = np.zeros(2)
        self.cycle0 = 0
        self.history = [] if record else None
        self.injector = injector
        if injector is not None:
            injector.attach(self)
        self._warm_up()

    def _warm_up(self):
        """Load every compiled kernel of a quantum before the first (numba loads them at
        their first call, ~0.4 s in all), on scratch arrays; the plant's state is kept."""
        plant = self.plant
        plant.warm_up()
        _moved_edges(0, self._theta, 0.0, 1e-9, 0, 1, self.clk_freq, self._scales,
                     self._counts_per_rev, self._edge_buffer)
        native = self._native_loop()
        if native is not None:
            # No quantum: the limit is already behind.
            self._run_quanta(native, False, -1, np.zeros(7, dtype=np.int64), np.zeros(2))

    def _edges(self, moved, t0, t1, c0, cycles):
        """The encoder edges of the axes in the bit mask ``moved`` over the quantum
        ``[t0, t1]`` of cycles ``c0`` on, sorted by cycle (None if there are none)."""
        encoders = self.plant.encoders
        if all(e.noise is None for e in encoders):
            m = _moved_edges(moved, self._theta, t0, t1, c0, cycles, self.clk_freq,
                             self._scales, self._counts_per_rev, self._edge_buffer)
            if m < -1:
                self._edge_buffer = np.zeros(max(-1 - m, 2 * len(self._edge_buffer)),
                                             dtype=EDGE_DTYPE)
                m = _moved_edges(moved, self._theta, t0, t1, c0, cycles, self.clk_freq,
                                 self._scales, self._counts_per_rev, self._edge_buffer)
            if m >= 0:
                # a copy: an engine or an injector may keep what it is given
                return self._edge_buffer[:m].copy() if m else None
        rows = []
        theta0, theta1 = self._theta
        for axis, encoder in enumerate(encoders):
            if moved >> axis & 1:
                events = encoder.edge_lists(theta0[axis], theta1[axis], t0, t1)
                _append_rows(rows, axis, *events, t0, c0, cycles, self.clk_freq)
        return _edge_array(rows)

    def encoder_counts(self, state=None):
        """The counts the encoders read at the plant's state (floor of the motor angle)."""
        state = state or self.plant.state
        return np.floor(state.theta_m * self._scales).astype(np.int64)

    def attach(self):
        """Put the encoder pins at the plant's present counts; call after ``engine.reset()``.

        The pins jump from their reset levels, which the QEP may read as a count or an
        illegal transition: the caller presets the position and clears the faults after.
        """
        counts = self.encoder_counts()
        edges = np.zeros(len(counts), dtype=EDGE_DTYPE)
        for axis, (count, encoder) in enumerate(zip(counts, self.plant.encoders)):
            a, b, z = encoder.signals(int(count))
            edges[axis] = (self.engine.cycle, axis, a | b << 1 | z << 2)
        self._counts = self.engine.run(self.quantum, edges)
        self.cycle0 = self.engine.cycle
        self.plant.t = 0.0
        return counts

    def _native_loop(self):
        """The engine's native run and the plant's compiled chain, if :meth:`run_until`
        can run its quanta compiled; else None."""
        if not self.native or self.injector is not None or self.current_sensor is not None \
                or self.history is not None or self.plant.arm_dynamics != "compiled" \
                or any(e.noise is not None for e in self.plant.encoders):
            return None
        native_run = getattr(self.engine, "native_run", None)    # an Engine's, or a stand-in's
        return None if native_run is None else native_run()

    def _run_quanta(self, native, first, limit, ints, times):
        """:func:`_run_quanta` with the engine's ``native`` run, on this coupling's and its
        plant's arrays."""
        plant = self.plant
        return _run_quanta(*native, first, limit, self.quantum, self.clk_freq, ints, times,
                           self._native_counts, self._edge_buffer, plant._quantum_constants,
                           plant._quantum, plant._work, plant.P, *plant._chain, self._scales,
                           self._counts_per_rev)

    def run_until(self, limit):
        """Quanta up to cycle ``limit``: at least one (:meth:`step`), and, where they can
        run compiled (see ``native``), every further one that starts before ``limit``, in
        one call. The quanta, and so the plant, the engine and the edges, are those of as
        many :meth:`step` calls; the bus must be left alone in between, as a compiled loop
        has no place for a transaction."""
        native = self._native_loop()
        if native is None:
            self.step()
            return
        plant, engine = self.plant, self.engine
        counts, ints, times = self._native_counts, self._native_ints, self._native_times
        while True:
            if self._counts is not counts:       # a step() in between: its counts
                counts[...] = self._counts
                self._counts = counts
            start = ints[_CYCLE] = engine.cycle
            ints[_CYCLE0] = self.cycle0
            times[0] = plant.t
            status = self._run_quanta(native, True, limit, ints, times)
            engine.native_advanced(int(ints[_CYCLE]) - start)
            plant.t = float(times[0])
            if status == _REACHED:
                return
            if status == _BAD_BRIDGE:
                raise _bad_bridge(counts, int(ints[_DETAIL]))
            if status == _BAD_EDGE:
                raise EngineError(f"edges: the model refused edge {int(ints[_DETAIL])} of "
                                  f"a quantum from cycle {engine.cycle}")
            # A quantum whose edges the buffer cannot hold, or whose angle is not finite:
            # the plant has stepped; its edges come from Python and the engine runs it here.
            c0, cycles = int(ints[_C0]), int(ints[_CYCLES])
            edges = self._edges(int(ints[_MOVED]), float(times[1]), plant.t, c0, cycles)
            self._counts = engine.run(c0 + cycles - engine.cycle, edges)
            if engine.cycle >= limit:
                return

    def step(self):
        """One quantum. The engine ends a whole number of quanta after :meth:`attach`;
        bus transactions made between steps count inside the next quantum, and should they
        overrun it, the plant covers the longer interval (up to the cycle after them)."""
        plant, engine = self.plant, self.engine
        t0 = plant.t
        c0 = self.cycle0 + round(t0 * self.clk_freq)
        cycles = max(self.quantum, engine.cycle + 1 - c0)
        moved = plant.step_quantum(cycles / self.clk_freq, self._counts)
        state = plant.state
        edges = None
        if moved:
            edges = self._edges(moved, t0, state.t, c0, cycles)
        injector = self.injector
        if injector is not None:
            edges = injector.edges(edges, c0, cycles)
        if self.current_sensor is not None:
            engine.set_currents(self.current_sensor.counts(state.current))
        self._counts = engine.run(c0 + cycles - engine.cycle, edges)
        if self.history is not None:
            self.history.append(self._counts.copy())
        if injector is not None:
            injector.stepped(plant, state, self._counts)
        return state
