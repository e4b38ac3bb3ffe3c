import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args],
                          capture_output=True, text=True)


def test_ik_json_reports_joints_counts_and_latency():
    result = run("ik", "--robot", "rvm1", "--pose", "345.0085", "54.644", "271.4359", "-65", "10",
                 "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    angles = [j["value"] for j in report["joints"]]
    assert angles == pytest.approx([9, 40, 60, 45, 10], abs=1e-3)
    assert report["latency_cycles"] <= 42
    assert report["latency_ns"] == report["latency_cycles"] * 20


@pytest.mark.parametrize("args, message", [
    (("--robot", "rvm1", "--pose", "2000", "0", "0"), "out of reach"),
    (("--robot", "scara", "--pose", "300", "100", "50", "nan"), "yaw must be a finite number"),
])
def test_ik_bad_pose_is_a_clear_error(args, message):
    result = run("ik", *args, "--json")
    assert result.returncode == 2
    assert message in result.stderr
    assert result.stdout == ""


def test_ik_pose_takes_a_negative_number_in_exponent_form():
    result = run("ik", "--robot", "rvm1", "--pose", "300", "0", "300", "-1e-3", "0", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["pose"]["pitch"] == -1e-3


def test_ik_infinite_coordinate_is_rejected_by_the_input_check():
    result = run("ik", "--robot", "rvm1", "--pose", "300", "0", "300", "-inf", "0", "--json")
    assert result.returncode == 2
    assert "motion-ic ik: error: pitch must be a finite number, not -inf" in result.stderr
    assert "unrecognized arguments" not in result.stderr
    assert result.stdout == ""
