"""The Amaranth engine's cost per cycle does not grow with the cycles simulated, its gateware
counters count every cycle, and a slow engine's run announces its expected wall time."""

import pytest

from cosim import run as run_module
from cosim.engines import LEG_STATES, READ_CYCLES, WRITE_CYCLES
from cosim.engines.amaranth import AmaranthEngine
from cosim.engines.workload import configure, quantum_cycles, stepping_edges
from cosim.run import RunOptions, expected_wall_message, run_scenario
from firmware_model.scenarios import builtin_scenarios
from hdl.top import MotionIC


def _wakers(engine, signal):
    state = engine._sim._engine.state
    return len(state.slots[state.get_signal(signal)].wakers)


def test_wakers_do_not_pile_up_over_a_long_session():
    """A waker left on ``rst`` per cycle made every cycle slower than the one before (each
    new waker is checked against the whole list)."""
    ic = MotionIC(1)
    with AmaranthEngine(ic) as engine:
        configure(engine)
        quantum = quantum_cycles(ic.clk_freq)
        address = engine.regmap.address("axis0.POSITION")
        rst, clk = engine._domain.rst, engine._domain.clk
        after_first = None
        for q in range(40):
            engine.run(quantum, stepping_edges(1, engine.cycle, quantum, edge_interval=97))
            engine.read(address)
            engine.write(engine.regmap.address("axis0.FAULT"), 0)
            if q == 0:
                after_first = _wakers(engine, rst), _wakers(engine, clk)
        assert engine.cycle > 40 * quantum
        assert (_wakers(engine, rst), _wakers(engine, clk)) == after_first


def test_counters_cover_every_cycle_bus_cycles_included():
    ic = MotionIC(2)
    with AmaranthEngine(ic) as engine:
        configure(engine)       # 5 writes per axis since reset
        writes = 5 * ic.n_axes
        counts = engine.run(700)
        assert counts.shape == (ic.n_axes, 2, len(LEG_STATES))
        assert (counts.sum(axis=-1) == 700 + writes * WRITE_CYCLES).all()
        engine.read(engine.regmap.address("axis0.POSITION"))
        assert (engine.run(0).sum(axis=-1) == READ_CYCLES).all()
        assert (engine.run(1).sum(axis=-1) == 1).all()
        # The axes are in speed mode: their bridges switch.
        assert (engine.run(6000)[..., LEG_STATES.index("low")] > 0).any()
        engine.reset()
        assert (engine.run(3).sum(axis=-1) == 3).all()


def test_expected_wall_message():
    assert expected_wall_message("amaranth", 10_000, 1_000, 0.5, 50e6) is None
    line = expected_wall_message("amaranth", 650_000, 16_384, 4.0, 50e6)
    # 650,000 cycles at 4,096 cycles/s: 158.7 s.
    assert line.startswith("amaranth engine: 13.0 ms simulated (650,000 cycles) at 4,096 "
                           "cycles/s")
    assert line.endswith("expected wall time 2 min 39 s")
    # 10^5 s: 27 h 46 min 40 s.
    line = expected_wall_message("amaranth", 10 ** 8, 1000, 1.0, 50e6)
    assert line.startswith("amaranth engine: 2.000 s simulated") and line.endswith("27 h 46 min")


def test_slow_engine_run_prints_its_expected_wall_time(monkeypatch, capsys):
    """On stderr, once the first cycles of the loop are timed (the compiled engine stands in
    for a slow one here, so that the run is short)."""
    from cosim.engines.verilator import VerilatorEngine
    from cosim.engines import EngineUnavailable
    try:
        VerilatorEngine(MotionIC(robot="rvm1")).close()
    except EngineUnavailable as error:
        pytest.skip(str(error))
    monkeypatch.setattr(run_module, "SLOW_ENGINES", ("verilator",))
    monkeypatch.setattr(run_module, "ANNOUNCE_AFTER_S", 0.0)
    result = run_scenario(builtin_scenarios()["ptp"],
                          RunOptions(engine="verilator", settle=0.0, duration=0.0005,
                                     progress=False))
    out, err = capsys.readouterr()
    assert "expected wall time" not in out
    lines = [line for line in err.splitlines() if "expected wall time" in line]
    assert len(lines) == 1 and lines[0].startswith("verilator engine: ")
    assert not result.interrupted and result.cycles > run_module.CALIBRATION_CYCLES
