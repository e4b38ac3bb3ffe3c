"""``motion-ic report``: both controllers on each scenario and feedforward mode, one
section each, the same report whether the runs go one after the other or at once."""

import json
import subprocess
import sys

from types import SimpleNamespace

import numpy as np
import pytest

from cosim.report import build_report
from cosim.run import RunOptions
from firmware_model.scenarios import builtin_scenarios


SHORT = RunOptions(settle=0.02, duration=0.04, progress=False)


def _simulated(section):
    """A section without its wall-clock figures."""
    return {k: v for k, v in section.items() if "wall" not in k and "per_s" not in k}


def test_report_has_a_section_per_scenario_and_mode_and_jobs_do_not_change_it(tmp_path):
    scenarios = [builtin_scenarios()["ptp"]]
    one = build_report(scenarios, tmp_path / "one", options=SHORT, feedforward=["off", "firmware"])
    two = build_report(scenarios, tmp_path / "two", options=SHORT, feedforward=["off", "firmware"],
                       jobs=2)
    labels = [s["label"] for s in one["scenarios"]]
    assert labels == ["ptp", "ptp-ff-firmware"]
    assert [s["feedforward"] for s in one["scenarios"]] == ["off", "firmware"]
    # The same simulation either way, to the last figure (but the wall clock's).
    assert [_simulated(s) for s in one["scenarios"]] == [_simulated(s) for s in two["scenarios"]]
    assert one["bound"] == two["bound"]
    for section in one["scenarios"]:
        assert section["within_bound"], section
        assert (tmp_path / "one" / section["label"] / "traces_hdl.csv").is_file()
        # The bit-true models plan the IC's own commands (the IK model is the IK unit) and
        # their arithmetic stays within the bound of the float controller.
        models = section["models"]
        assert models["same_commands_as_the_ic"] and models["within_bound"], models
    written = json.loads((tmp_path / "two" / "report.json").read_text())
    assert [s["label"] for s in written["scenarios"]] == labels
    md = (tmp_path / "two" / "report.md").read_text()
    assert "## ptp\n" in md and "## ptp-ff-firmware\n" in md
    assert "(within the bound) |" in md


def test_jobs_below_one_are_refused(tmp_path):
    with pytest.raises(ValueError, match="jobs must be an integer >= 1"):
        build_report([builtin_scenarios()["step"]], tmp_path, options=SHORT, jobs=0)
    result = subprocess.run([sys.executable, "-m", "cosim.cli", "report", "--jobs", "0",
                             "-o", str(tmp_path)], capture_output=True, text=True)
    assert result.returncode == 2 and "--jobs must be >= 1" in result.stderr


def test_the_bound_grows_by_the_friction_feedforwards_rounding_step():
    """With the friction feedforward each joint's bound takes ``ceil(1 / Ki)`` more counts
    (a one-count step of the rounded TRQ_FF taken up by the speed integrator), or
    ``ceil(1 / (Kp Gp))`` without an integrator; nothing with the feedforward off."""
    from dataclasses import replace

    from cosim.report import _ff_bound_inputs, position_bound
    from description.plan import ICPlan
    from description.robot import load_robot
    from firmware_model.scenarios import AxisGains

    plan = ICPlan.build(robot=load_robot("rvm1"))
    circle = builtin_scenarios()["circle"]
    trajectory = SimpleNamespace(counts=np.zeros((3, 5)), dof=5)   # a hold
    gains = (AxisGains(kp_pos=2.4, kp_spd=3.17, ki_spd=0.05),
             AxisGains(kp_pos=2.4, kp_spd=3.17, ki_spd=0.01),
             AxisGains(kp_pos=2.4, kp_spd=3.17, ki_spd=0.0),
             AxisGains(kp_pos=1.0, kp_spd=0.5, ki_spd=0.0),
             AxisGains(kp_pos=2.4, kp_spd=3.17, ki_spd=0.05))
    on = replace(circle, gains=gains)
    no_friction = replace(on, options=replace(on.options, friction_feedforward=False))
    with_it = position_bound(trajectory, feedforward=_ff_bound_inputs(on, plan))
    without = position_bound(trajectory, feedforward=_ff_bound_inputs(no_friction, plan))
    # Ki = ki * 2**5 output counts per count; Kp Gp = kp_spd * 2**5 * kp_pos * 2**-7.
    assert list(with_it - without) == [1, 4, 1, 8, 1]
    off = replace(on, options=replace(on.options, feedforward="off"))
    assert _ff_bound_inputs(off, plan) is None
