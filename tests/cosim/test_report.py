"""``motion-ic report``: both controllers on each scenario and feedforward mode, one
section each, the same report whether the runs go one after the other or at once."""

import json
import subprocess
import sys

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
