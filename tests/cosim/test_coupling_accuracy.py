# amaranth: UnusedElaboratable=no
"""How exact the co-simulation is: quantum coupling against a per-cycle plant, the two
engines against each other, and the effect of halving the quantum."""

from dataclasses import replace

import numpy as np
import pytest

from cosim.coupling import Coupling
from cosim.engines.verilator import VerilatorEngine
from cosim.outputs import summarize
from cosim.run import RunOptions, run_scenario
from firmware_model.driver import ICDriver
from description.robot import load_robot
from firmware_model.scenarios import builtin_scenarios
from hdl.top import MotionIC
from plant.plant import Plant


ROBOT = load_robot("rvm1")
DUTIES = (700, -500, 300, -900, 1000)


@pytest.fixture(scope="module")
def ic():
    return MotionIC(robot=ROBOT)


def open_loop(ic, quantum, cycles):
    """Every axis in duty mode from the step-test pose for ``cycles``; the state at the end."""
    with VerilatorEngine(ic) as engine:
        engine.reset()
        driver = ICDriver(engine, ic.regmap)
        plant = Plant(ROBOT)
        plant.reset(np.radians([9.0, 40.0, 60.0, 45.0, 10.0]))
        coupling = Coupling(engine, plant, quantum=quantum)
        counts = coupling.attach()
        for n, duty in enumerate(DUTIES):
            driver.preset_position(n, int(counts[n]))
            driver.write(f"axis{n}.DUTY_CMD", duty)
            driver.enable(n, "duty")
        while engine.cycle < coupling.cycle0 + cycles:
            coupling.step()
        positions = [driver.read(f"axis{n}.POSITION") for n in range(ROBOT.dof)]
        return plant.state, np.array(positions)


def test_quantum_coupling_matches_per_cycle_plant(ic):
    """The 10 us quantum (PWM averaged from switch-state counts, edges at their cycles)
    against a quantum of one cycle, which is the plant switched cycle by cycle."""
    cycles = 50_000                       # 1 ms: 18 carrier periods, every motor spinning up
    coarse, pos_coarse = open_loop(ic, 500, cycles)
    fine, pos_fine = open_loop(ic, 1, cycles)
    counts_per_rad = np.array([e.counts_per_rev for e in Plant(ROBOT).encoders]) / (2 * np.pi)
    # The voltage the plant sees lags the gates by one quantum: after 1 ms that moves the
    # motors by less than a tenth of an encoder count and the currents by < 0.5 %.
    assert np.max(np.abs(coarse.theta_m - fine.theta_m) * counts_per_rad) < 0.1
    assert np.all(np.abs(coarse.current - fine.current) < 5e-3 * np.abs(fine.current) + 1e-3)
    assert np.max(np.abs(pos_coarse - pos_fine)) <= 1
    assert np.all(np.abs(fine.omega_m) > 1.0), "every motor must have moved"


@pytest.mark.slow
def test_engines_bit_identical_on_ptp(slow_level):
    """Verilator and Amaranth give the same gateware outputs over the start of ptp."""
    # Reduced: some 40,000 cycles, two of the firmware's position commands.
    duration = 0.02 if slow_level == "full" else 0.0008
    scenario = builtin_scenarios()["ptp"]
    runs = {engine: run_scenario(scenario, RunOptions(engine=engine, settle=0.0,
                                                      duration=duration, progress=False,
                                                      record_counts=True))
            for engine in ("verilator", "amaranth")}
    v, a = runs["verilator"], runs["amaranth"]
    assert v.cycles == a.cycles
    assert len(v.counts) == len(a.counts) > 0
    for k, (cv, ca) in enumerate(zip(v.counts, a.counts)):
        assert np.array_equal(cv, ca), f"gate-state counts differ in quantum {k}"
    tv, ta = v.trace.arrays(), a.trace.arrays()
    for key in ("pos", "speed", "duty"):
        assert np.array_equal(tv[key], ta[key]), key
    assert v.faults == a.faults


def _line_errors(scenario, duration, settle):
    errors = []
    for quantum in (500, 250):
        result = run_scenario(scenario, RunOptions(engine="verilator", quantum=quantum,
                                                   duration=duration, settle=settle,
                                                   progress=False))
        errors.append(summarize(result.trace)["max_cartesian_error_mm"])
    return errors


@pytest.mark.slow
def test_halving_the_quantum_changes_line_error_little(slow_level):
    """The line's tracking error with a 10 us and a 5 us quantum: without feedforward, where
    the position loop's lag makes it (about 10 mm), within 1 % of it; with the feedforward
    (the default, a few tenths of a mm), within 0.02 mm, less than one count of J1 at the
    tool (0.0045 deg at about 300 mm)."""
    duration, settle = (None, 0.3) if slow_level == "full" else (0.15, 0.1)
    line = builtin_scenarios()["line"]
    off = replace(line, options=replace(line.options, feedforward="off"))
    errors = _line_errors(off, duration, settle)
    assert abs(errors[0] - errors[1]) < 0.01 * errors[1], errors
    errors = _line_errors(line, duration, settle)
    assert abs(errors[0] - errors[1]) < 0.02, errors


@pytest.mark.slow
def test_gateware_stays_within_bound_of_float_controller_on_ptp(slow_level):
    """Along ptp, on the same commands, the gateware's joint positions stay within the bound
    of cosim.report.position_bound of the float controller's."""
    from cosim.report import compare_runs
    from cosim.run import float_plan

    duration, settle = (None, 0.3) if slow_level == "full" else (0.45, 0.1)
    scenario = builtin_scenarios()["ptp"]
    options = RunOptions(engine="verilator", duration=duration, settle=settle, progress=False)
    hdl = run_scenario(scenario, options)
    flt = run_scenario(scenario, RunOptions(controller="float", duration=duration,
                                            settle=settle, progress=False),
                       trajectory=hdl.trajectory)
    ic = MotionIC(robot=ROBOT)
    report = compare_runs(hdl, flt, hdl_plan=hdl.trajectory,
                          float_ik_plan=float_plan(scenario, ROBOT, ic))
    for joint in report["joints"]:
        assert joint["max_diff_counts"] <= joint["bound_counts"], joint
    # The motion must have been fast enough for the bound to mean something.
    assert max(j["bound_counts"] for j in report["joints"]) > 5
    assert report["ik_max_diff_counts"] < 1
