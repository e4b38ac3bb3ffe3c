"""The fault-injection campaign (cosim.faults): every case ends in its documented safe
state, with its flag raised, and with the run's files complete.

Slow: each case is a closed-loop run of the ptp move on the RV-M1. ``--slow=reduced`` runs
every case on a short window (the fault 0.12 s into the motion, 0.24 s simulated);
``--slow=full`` runs the campaign's own window (0.3 s into 0.6 s).
"""

import csv
import json

import pytest

from cosim.faults import ARMING, FAULTS, run_fault
from cosim.cli import main


#: Per case: the safety flag it must raise (a joint's trip or the watchdog; None: the
#: loops ride it through and nothing may trip), and whether the safe state is a trip.
EXPECTED = {
    "none": None,
    "encoder_break": ("following", "stall"),
    "glitch_burst": ("qep_illegal",),
    "stall": ("stall", "following"),
    "dc_sag": None,
    "firmware_stop": ("watchdog",),
    "write_lost": None,
    "command_jump": ("following",),
}


def _window(slow_level):
    return (dict(t_fault=0.3, duration=0.6, settle=0.05) if slow_level == "full"
            else dict(t_fault=0.12, duration=0.24, settle=0.02))


def test_every_case_has_an_expectation():
    assert set(EXPECTED) == set(FAULTS)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_ends_in_its_safe_state_with_its_flag(name, slow_level, tmp_path):
    window = _window(slow_level)
    outcome = run_fault(name, output=tmp_path, **window)
    assert outcome.safe, outcome
    wanted = EXPECTED[name]
    raised = [f.rpartition(".")[2] for f in outcome.flag.split(",")] if outcome.flag != "none" \
        else []
    if wanted is None:
        assert raised == [] and outcome.time_to_safe_ms is None, outcome
        assert outcome.max_excursion_counts < ARMING["following_counts"]
    else:
        assert any(flag in wanted for flag in raised), outcome
        # Safe within the motion that was left after the fault.
        remaining_ms = 1e3 * (window["duration"] - window["t_fault"])
        assert 0 <= outcome.time_to_safe_ms < remaining_ms, outcome
    # The run's files are whole: one trace row per position tick of the run, to the end.
    assert outcome.rows == outcome.rows_expected
    with open(tmp_path / "traces.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert len(rows) - 1 == outcome.rows
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary


def test_faults_cli_refuses_unknown_cases_and_windows(capsys):
    assert main(["faults", "--cases", "none,meteor"]) == 2
    assert "--cases: 'meteor' is not one of none, encoder_break" in capsys.readouterr().err
    assert main(["faults", "--t-fault", "0.7", "--duration", "0.6"]) == 2
    assert "--t-fault must be in (0, --duration = 0.6) s, not 0.7" in capsys.readouterr().err


def test_run_fault_refuses_unknown_cases_and_windows():
    with pytest.raises(ValueError, match="fault must be one of none, encoder_break"):
        run_fault("meteor")
    with pytest.raises(ValueError, match=r"t_fault must be in \(0, duration = 0.2\) s"):
        run_fault("none", t_fault=0.3, duration=0.2)
