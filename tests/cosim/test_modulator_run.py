"""The float and model controllers on the switched bridge (``--modulator switched``)."""

import subprocess
import sys

import numpy as np
import pytest

from cosim.report import position_bound
from cosim.run import RunOptions, run_scenario
from description.errors import ConfigError
from firmware_model.scenarios import builtin_scenarios


def _run(modulator, quantum=None, controller="float"):
    options = RunOptions(controller=controller, progress=False, settle=0.05, duration=0.3,
                         modulator=modulator, quantum=quantum)
    return run_scenario(builtin_scenarios()["ptp"], options)


def test_an_unknown_modulator_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"modulator must be one of averaged, switched, "
                                          r"not 'pwm'"):
        RunOptions(modulator="pwm")
    result = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "ptp", "--controller",
                             "float", "--modulator", "pwm"], capture_output=True, text=True)
    assert result.returncode == 2 and "--modulator: invalid choice: 'pwm'" in result.stderr


@pytest.mark.parametrize("controller", ["float", "model"])
def test_the_pulses_move_the_arm_as_their_average_does_within_the_report_bound(controller):
    """Two runs apart only in where the voltage sits within each carrier period differ by
    no more than the report allows two controllers to (``1 + v / rate`` per joint)."""
    run = _run("averaged", controller=controller)
    averaged = run.trace.arrays()
    switched = _run("switched", controller=controller).trace.arrays()
    n = min(len(averaged["t"]), len(switched["t"]))
    moved = np.abs(averaged["pos"][n - 1] - averaged["pos"][0])
    diff = np.abs(averaged["pos"][:n] - switched["pos"][:n]).max(axis=0)
    assert moved.max() > 500          # the arm moved
    assert diff.max() > 0             # not the same run
    assert np.all(diff <= position_bound(run.trajectory)), diff


def test_a_quantum_over_the_carrier_period_takes_every_bottom():
    """5000 cycles hold a bottom or two: each part of the quantum on its own duty."""
    coarse = _run("switched", quantum=5000).trace.arrays()
    fine = _run("switched").trace.arrays()
    n = min(len(coarse["t"]), len(fine["t"]))
    assert np.abs(coarse["pos"][:n] - fine["pos"][:n]).max() <= 6
