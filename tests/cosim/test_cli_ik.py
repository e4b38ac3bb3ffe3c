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
    (("--robot", "rvm1", "--pose", "300", "0", "300", "-20"),
     "error: a rvm1 pose is X Y Z or X Y Z PITCH ROLL (3 or 5 numbers), got 4\n"),
    (("--robot", "scara", "--pose", "300", "100"),
     "error: a scara pose is X Y Z or X Y Z YAW (3 or 4 numbers), got 2\n"),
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


@pytest.mark.parametrize("robot, pose, angles", [
    ("rvm1", ("300", "0", "300"), {"pitch": 0.0, "roll": 0.0}),
    ("scara", ("400", "100", "450"), {"yaw": 0.0}),
])
def test_ik_pose_angles_left_out_are_zero(robot, pose, angles):
    result = run("ik", "--robot", robot, "--pose", *pose, "--engine", "float", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)["pose"]
    assert report == {"x": float(pose[0]), "y": float(pose[1]), "z": float(pose[2]), **angles}
