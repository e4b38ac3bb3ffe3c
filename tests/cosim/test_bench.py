"""The benchmark's building blocks measure what they say (the figures live in benchmarks)."""

import pytest

from cosim.bench.engines import free_run_rate
from cosim.engines.base import LEG_STATES, EngineUnavailable
from cosim.engines.workload import configure
from description.plan import ICPlan


def test_free_run_rate_runs_the_configured_model():
    from cosim.engines.verilator import VerilatorEngine
    try:
        engine = VerilatorEngine(ICPlan.build(1))
    except EngineUnavailable as exc:
        pytest.skip(str(exc))
    with engine:
        configure(engine)
        before = engine.cycle
        rate = free_run_rate(engine, 0.05)
        ran = engine.cycle - before
        # The calibration run (100 quanta) and the timed run both advance the model.
        assert ran > 100 * 500
        assert rate > 0
        # The workload enabled the axis: one leg of its bridge switches (sign-magnitude).
        legs = engine.run(2778 * 2).reshape(-1, len(LEG_STATES))
        high, low = LEG_STATES.index("high"), LEG_STATES.index("low")
        assert ((legs[:, high] > 0) & (legs[:, low] > 0)).any()


def test_servo_comparison_twin_differs_only_in_the_servo():
    from cosim.bench.engines import _per_axis_twin
    from hdl.top import MotionIC

    ic = MotionIC(plan=ICPlan.build(robot="rvm1", clk_freq=100e6))
    twin = _per_axis_twin(ic)
    assert twin.servo == "per_axis" and ic.plan.servo == "shared"
    # The axis plan says which servo its loops are built for (serial_loops), and nothing else
    # differs.
    from dataclasses import replace
    assert ic.plan.axis.serial_loops and not twin.axis.serial_loops
    assert replace(twin.axis, serial_loops=True) == ic.plan.axis and twin.timer == ic.plan.timer
    assert dict(twin.ik_options) == dict(ic.plan.ik_options)
    with pytest.raises(ValueError, match="shared servo"):
        _per_axis_twin(MotionIC(plan=twin))


def test_instruction_count_is_repeatable_and_grows_with_the_design():
    """valgrind's count of the compiled model's instructions per cycle: the same on a second
    count, larger for three axes than for one, and the run lengths checked."""
    import shutil

    from cosim.bench.instructions import eval_instructions_per_cycle

    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        pytest.skip("valgrind is not installed")
    try:
        one = eval_instructions_per_cycle(robot=None, n_axes=1, cycles=(1000, 3000))
    except EngineUnavailable as exc:
        if "valgrind" in str(exc):
            raise
        pytest.skip(str(exc))
    again = eval_instructions_per_cycle(robot=None, n_axes=1, cycles=(1000, 3000))
    three = eval_instructions_per_cycle(robot=None, n_axes=3, cycles=(1000, 3000))
    assert one == again
    assert set(one["instructions"]) == {1000, 3000}
    assert 0 < one["eval_instructions_per_cycle"] < three["eval_instructions_per_cycle"]
    # The clock loop holds the model's evals.
    assert set(one["run_instructions"]) == {1000, 3000}
    for counted in (one, three):
        assert counted["eval_instructions_per_cycle"] < counted["run_instructions_per_cycle"]
    assert one["run_instructions_per_cycle"] < three["run_instructions_per_cycle"]
    with pytest.raises(ValueError, match="two increasing positive integers"):
        eval_instructions_per_cycle(robot=None, n_axes=1, cycles=(3000, 1000))


def test_a_missing_valgrind_is_named_with_how_to_install_it(monkeypatch):
    from cosim.bench import instructions

    monkeypatch.setattr(instructions.shutil, "which", lambda name: None)
    with pytest.raises(EngineUnavailable, match=r"needs valgrind and callgrind_annotate: "
                                                r"install Debian's valgrind"):
        instructions.check_tools()


def test_the_plant_benchmark_times_both_arm_dynamics_side_by_side():
    from cosim.bench.plant import run_benchmark
    from plant import articulated

    result = run_benchmark("scara", steps=20, repeats=2)
    assert result["robot"] == "scara" and result["axes"] == 4
    assert result["us_per_step"] > 0 and result["us_per_quantum"] > 0
    if articulated.COMPILED:
        assert result["arm_dynamics"] == "compiled"
        assert result["us_per_step_pinocchio"] > 0
        assert result["us_per_step_pinocchio_median"] >= result["us_per_step_pinocchio"]
    else:
        assert result["arm_dynamics"] == "pinocchio"
        assert "us_per_step_pinocchio" not in result
