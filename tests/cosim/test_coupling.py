"""The coupling's edge scheduling against the plant's encoder."""

import ctypes

import numpy as np
import pytest

from cosim.coupling import EDGE_DTYPE, Coupling, _moved_edges, schedule_edges
from cosim.engines.base import NATIVE_RUN
from description.robot import load_robot
from plant.encoder import Encoder, EncoderEdges
from plant.inverter import BridgeCounts, LegCounts, ShootThroughError, state_count_array
from plant.plant import Plant

CLOCK_HZ = 50e6
QUANTUM = 500


class CountsEngine:
    """Stands in for the gateware: the same leg-state counts every run; keeps the edges."""

    clk_freq = CLOCK_HZ

    def __init__(self, counts):
        self.n_axes = len(counts)
        self.counts = counts
        self.cycle = 0
        self.edges = []

    def run(self, cycles, edges=None):
        self.cycle += cycles
        self.edges.append(edges)
        return self.counts.copy()


def _counts(dof, top=QUANTUM // 2):
    """Leg A high for ``top`` cycles of the quantum, leg B low throughout."""
    return state_count_array([BridgeCounts(LegCounts(top, QUANTUM - top, 0),
                                           LegCounts(0, QUANTUM, 0))] * dof)


def test_edges_land_in_the_cycle_of_their_time():
    clk = 50e6
    encoder = Encoder(800)
    t0, t1, first = 1e-3, 1e-3 + 10e-6, 50_000
    theta0, theta1 = 0.01, 0.01 + 2 * np.pi * 5 / 800       # five counts in the quantum
    edges = encoder.edges(theta0, theta1, t0, t1)
    out = schedule_edges([edges], t0, first, 500, clk)
    assert out.dtype == EDGE_DTYPE and len(out) == edges.size == 5
    assert np.all(np.diff(out["cycle"]) >= 0)
    assert np.all(out["cycle"] == first + np.floor((edges.times - t0) * clk))
    # The pins after the last edge are those of the final count.
    a, b, z = encoder.signals(encoder.count(theta1))
    assert out["pins"][-1] == a | b << 1 | z << 2


def test_edges_of_several_axes_merge_by_cycle_in_axis_order():
    t0, first = 2e-3, 100_000

    def at(*cycles):
        return t0 + (np.array(cycles) + 0.5) / CLOCK_HZ

    # axis 0: A rises at cycle 10, B at 300; axis 1: B rises at 10, A falls at 20, and Z
    # changes before the quantum and after it, which is held to its first and last cycle
    axis0 = EncoderEdges(at(10, 300), np.array([0, 1]), np.array([1, 1]), (0, 0, 0))
    axis1 = EncoderEdges(at(-3, 10, 20, 900), np.array([2, 1, 0, 2]), np.array([0, 1, 0, 1]),
                         (1, 0, 1))
    out = schedule_edges([axis0, axis1], t0, first, QUANTUM, CLOCK_HZ)
    assert out.tolist() == [(first, 1, 0b001), (first + 10, 0, 0b001), (first + 10, 1, 0b011),
                            (first + 20, 1, 0b010), (first + 300, 0, 0b011),
                            (first + QUANTUM - 1, 1, 0b110)]


def test_step_sends_the_edges_of_the_axes_that_moved():
    robot = load_robot("rvm1")
    plant = Plant(robot)
    qd = np.zeros(robot.dof)
    qd[1] = 2.0                                    # one joint turning, the others at rest
    plant.reset(robot.home, qd=qd)
    engine = CountsEngine(_counts(robot.dof))
    coupling = Coupling(engine, plant, quantum=QUANTUM)
    coupling.attach()
    sent = 0
    for _ in range(20):
        c0 = engine.cycle
        before = coupling.encoder_counts()
        state = coupling.step()
        after = coupling.encoder_counts(state)
        edges = engine.edges[-1]
        moved = np.flatnonzero(before != after)
        if edges is None:
            assert not moved.size
            continue
        sent += 1
        assert set(edges["axis"]) == set(moved)
        assert np.all((edges["cycle"] >= c0) & (edges["cycle"] < engine.cycle))
        for axis in moved:
            encoder = plant.encoders[axis]
            a, b, z = encoder.signals(int(after[axis]))
            assert edges["pins"][edges["axis"] == axis][-1] == a | b << 1 | z << 2
    assert sent > 0
    np.testing.assert_allclose(coupling.v_bridge, robot.joints[0].motor.nominal_voltage / 2)


def test_step_names_the_bridge_with_bad_counts():
    robot = load_robot("rvm1")
    counts = _counts(robot.dof)
    counts[2, 0, 3] = 4                            # bridge 2, leg A: both switches on
    coupling = Coupling(CountsEngine(counts), Plant(robot), quantum=QUANTUM)
    coupling.attach()
    with pytest.raises(ShootThroughError, match=r"bridge 2 leg A: both switches on "
                                                r"\(shoot-through\) in 4 cycle"):
        coupling.step()


def test_path_deviation_is_distance_to_the_polyline():
    from cosim.outputs import path_deviation

    path = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    points = np.array([[5.0, 3.0, 0.0], [12.0, 5.0, 0.0], [-4.0, 0.0, 3.0], [10.0, 0.0, 0.0]])
    assert np.allclose(path_deviation(points, path), [3.0, 2.0, 5.0, 0.0])


def _python_edges(coupling, moved, t0, t1, c0, cycles):
    """The quantum's edges the long way: each encoder's edge lists, then schedule_edges."""
    theta0, theta1 = coupling._theta
    per_axis = []
    for axis, encoder in enumerate(coupling.plant.encoders):
        if moved >> axis & 1:
            per_axis.append(encoder.edges(theta0[axis], theta1[axis], t0, t1))
        else:
            per_axis.append(EncoderEdges(np.empty(0), np.empty(0, int), np.empty(0, int),
                                         (0, 0, 0)))
    return schedule_edges(per_axis, t0, c0, cycles, CLOCK_HZ)


def test_compiled_edges_are_the_encoders_scheduled():
    robot = load_robot("rvm1")
    plant = Plant(robot)
    coupling = Coupling(CountsEngine(_counts(robot.dof)), plant, quantum=QUANTUM)
    scales = np.array([e.counts_per_rev for e in plant.encoders]) / (2 * np.pi)
    rng = np.random.default_rng(11)
    t0, c0 = 0.25, 12_500_000
    t1 = t0 + QUANTUM / CLOCK_HZ
    compared = zs = 0
    for trial in range(400):
        theta = coupling._theta
        # Around the index (count 0) and far from it, forward and back, up to ~40 counts.
        base = rng.choice([0.0, 123.4, -77.7]) + rng.uniform(-3, 3, robot.dof) / scales
        theta[0] = base
        theta[1] = base + rng.integers(-40, 41, robot.dof) / scales * rng.uniform(0.2, 1.0)
        moved = sum(1 << k for k in range(robot.dof)
                    if np.floor(theta[0, k] * scales[k]) != np.floor(theta[1, k] * scales[k]))
        if trial % 7 == 0:
            coupling._edge_buffer = np.zeros(1, dtype=EDGE_DTYPE)     # it must grow
        got = coupling._edges(moved, t0, t1, c0, QUANTUM)
        want = _python_edges(coupling, moved, t0, t1, c0, QUANTUM)
        if want is None:
            assert got is None
            continue
        assert got.dtype == EDGE_DTYPE
        np.testing.assert_array_equal(got, want)
        # ... and they came from the compiled call, not from the encoders' fallback.
        out = np.zeros(len(want) * 2 + 2, dtype=EDGE_DTYPE)
        assert _moved_edges(moved, theta, t0, t1, c0, QUANTUM, CLOCK_HZ, scales,
                            coupling._counts_per_rev, out) == len(want)
        compared += 1
        zs += int(np.any(np.diff(want["pins"] >> 2) != 0) or np.any(want["pins"] >> 2))
    assert compared > 300 and zs > 10     # edges compared, index pulses among them


def test_noisy_encoders_keep_the_python_edges():
    from plant.encoder import EncoderNoise

    robot = load_robot("rvm1")
    plant = Plant(robot)
    plant.encoders = tuple(Encoder(e.counts_per_rev, EncoderNoise(glitch_rate=1e6,
                                                                  glitch_width=1e-6, seed=k))
                           for k, e in enumerate(plant.encoders))
    coupling = Coupling(CountsEngine(_counts(robot.dof)), plant, quantum=QUANTUM)
    theta = coupling._theta
    theta[0] = 0.0
    theta[1] = 0.0
    # No count changes, yet glitches: only the encoders' own lists have them.
    edges = coupling._edges(1, 0.0, QUANTUM / CLOCK_HZ, 0, QUANTUM)
    assert edges is not None and np.all(edges["axis"] == 0)


@pytest.mark.parametrize("arm_dynamics", ["compiled", "pinocchio"])
def test_a_sag_of_the_coupling_dc_link_reaches_the_bridges(arm_dynamics):
    """The fault campaign's DC-link sag scales ``coupling.dc_link`` in place: the next
    quantum's voltages, the plant's own included, follow it."""
    robot = load_robot("rvm1")
    plant = Plant(robot, arm_dynamics=arm_dynamics)
    coupling = Coupling(CountsEngine(_counts(robot.dof)), plant, quantum=QUANTUM)
    coupling.attach()
    coupling.step()
    full = robot.joints[0].motor.nominal_voltage / 2
    np.testing.assert_allclose(coupling.v_bridge, full)
    coupling.dc_link *= 0.5
    coupling.step()
    np.testing.assert_allclose(coupling.v_bridge, full / 2)
    result = plant.step_counts(QUANTUM / CLOCK_HZ, _counts(robot.dof))
    np.testing.assert_allclose(result.v_bridge, full / 2)


class NativeCountsEngine(CountsEngine):
    """CountsEngine with a native run: a ctypes callback that the compiled loop calls, which
    writes the same counts and keeps the edges, as :meth:`CountsEngine.run` does."""

    def __init__(self, counts):
        super().__init__(counts)
        self._run_fn = NATIVE_RUN(self._native)        # kept alive with the engine

    def _native(self, handle, cycles, n_edges, edges, counts_out):
        kept = None
        if n_edges:
            raw = (ctypes.c_char * (n_edges * EDGE_DTYPE.itemsize)).from_address(edges)
            kept = np.frombuffer(raw, dtype=EDGE_DTYPE).copy()
        self.edges.append(kept)
        ctypes.memmove(counts_out, self.counts.ctypes.data, self.counts.nbytes)
        return 0

    def native_run(self):
        return self._run_fn, 0

    def native_advanced(self, cycles):
        self.cycle += cycles


def _coupled(engine_type, counts, qd, **options):
    robot = load_robot("rvm1")
    plant = Plant(robot)
    plant.reset(robot.home, qd=qd)
    engine = engine_type(counts)
    coupling = Coupling(engine, plant, quantum=QUANTUM, **options)
    coupling.attach()
    return coupling, engine, plant


@pytest.mark.parametrize("buffer", [None, 1])
def test_the_compiled_loop_runs_the_quanta_of_step(buffer):
    """run_until in one compiled call against step() quantum by quantum: the same plant
    state, cycles and edges; with a one-edge buffer the overflowing quanta take their
    edges from Python and the buffer grows."""
    robot = load_robot("rvm1")
    qd = np.array([2.0, -1.5, 3.0, 0.5, -4.0])
    counts = _counts(robot.dof, top=300)
    native, native_engine, native_plant = _coupled(NativeCountsEngine, counts, qd)
    stepped, stepped_engine, stepped_plant = _coupled(CountsEngine, counts, qd)
    assert native._native_loop() is not None and stepped._native_loop() is None
    if buffer is not None:
        native._edge_buffer = np.zeros(buffer, dtype=EDGE_DTYPE)
    limits = [QUANTUM * 7 + 3, QUANTUM * 40, QUANTUM * 41 - 1, QUANTUM * 200]
    for limit in limits:
        native.run_until(limit)
        while stepped_engine.cycle < limit:
            stepped.step()
        assert native_engine.cycle == stepped_engine.cycle
        np.testing.assert_array_equal(native_plant.x, stepped_plant.x)
        assert native_plant.t == stepped_plant.t
    assert len(native_engine.edges) == len(stepped_engine.edges)
    sent = 0
    for a, b in zip(native_engine.edges, stepped_engine.edges):
        if b is None:
            assert a is None
            continue
        np.testing.assert_array_equal(a, b)
        sent += len(b)
    assert sent > 100
    if buffer is not None:
        assert len(native._edge_buffer) > buffer


def test_the_compiled_loop_runs_one_quantum_when_the_limit_is_behind():
    robot = load_robot("rvm1")
    coupling, engine, _ = _coupled(NativeCountsEngine, _counts(robot.dof), np.zeros(5))
    start = engine.cycle
    coupling.run_until(0)
    assert engine.cycle == start + QUANTUM


def test_the_compiled_loop_names_the_bridge_with_bad_counts():
    robot = load_robot("rvm1")
    counts = _counts(robot.dof)
    counts[2, 0, 3] = 4                            # bridge 2, leg A: both switches on
    coupling, engine, plant = _coupled(NativeCountsEngine, counts, np.zeros(5))
    before, cycle = plant.state, engine.cycle
    with pytest.raises(ShootThroughError, match=r"bridge 2 leg A: both switches on"):
        coupling.run_until(QUANTUM * 10)
    np.testing.assert_array_equal(plant.state.x, before.x)
    assert engine.cycle == cycle


@pytest.mark.parametrize("what", ["injector", "current_sensor", "record", "native"])
def test_the_compiled_loop_steps_in_python_where_it_cannot_run(what):
    from cosim.coupling import CurrentSensor

    class Injector:
        def attach(self, coupling):
            pass

        def edges(self, edges, first_cycle, cycles):
            return edges

        def stepped(self, plant, state, counts):
            pass

    robot = load_robot("rvm1")
    options = {"injector": dict(injector=Injector()),
               "current_sensor": dict(current_sensor=CurrentSensor(10.0)),
               "record": dict(record=True), "native": dict(native=False)}[what]
    engine_type = NativeCountsEngine
    if what == "current_sensor":
        class engine_type(NativeCountsEngine):
            def set_currents(self, counts):
                self.currents = counts
    coupling, engine, _ = _coupled(engine_type, _counts(robot.dof), np.zeros(5), **options)
    assert coupling._native_loop() is None
    start = engine.cycle
    coupling.run_until(QUANTUM * 50)
    assert engine.cycle == start + QUANTUM      # one step() at a time
