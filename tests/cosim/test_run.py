"""Closed-loop runs: short windows of the seed scenarios, bad input, interruption."""

import json
import signal
import subprocess
import sys
import time

import numpy as np

from cosim.run import RunOptions, run_scenario
from cosim.outputs import summarize
from firmware_model.scenarios import builtin_scenarios
from description.plan import ICPlan


SCENARIOS = builtin_scenarios()


def cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], capture_output=True,
                          text=True, **kwargs)


def test_float_run_short_window():
    options = RunOptions(controller="float", settle=0.02, duration=0.03, progress=False)
    result = run_scenario(SCENARIOS["step"], options)
    ic = ICPlan.build(robot="rvm1")
    ticks = len(result.trace)
    # One row per position tick over settle + motion.
    assert abs(ticks - (0.05 * ic.timer.pos_hz)) <= 2
    a = result.trace.arrays()
    assert np.all(np.diff(a["t"]) > 0)
    assert np.allclose(np.diff(a["t"]), 1 / ic.timer.pos_hz)
    summary = summarize(result.trace)
    assert all(np.isfinite(j["max_error_counts"]) for j in summary["joints"])
    # Holding the start pose: the error stays within a few counts once the loops took the load.
    assert max(j["max_error_counts"] for j in summary["joints"]) < 50


def test_hdl_run_short_window_holds_pose():
    options = RunOptions(engine="verilator", settle=0.02, duration=0.02, progress=False)
    result = run_scenario(SCENARIOS["ptp"], options)
    assert result.engine == "verilator" and not result.interrupted
    a = result.trace.arrays()
    # The IC's position register follows the plant's encoder count.
    cpu = np.array([j.counts_per_joint_unit for j in result.trace.robot.joints])
    assert np.max(np.abs(a["pos"] - np.floor(a["q"] * cpu))) <= 1
    assert np.all(np.abs(a["duty"]) <= ICPlan.build(robot="rvm1").axis.pwm.duty_max)


def test_unreachable_line_point_stops_before_moving(tmp_path):
    scenario = tmp_path / "far.toml"
    scenario.write_text("""
name = "far"
robot = "rvm1"
duration_s = 1.0
[trajectory]
kind = "line"
ik_points = 10
move_time_s = 0.5
points = [{x = 200.0, y = 100.0, z = 400.0, pitch = -60.0},
          {x = 900.0, y = 0.0, z = 300.0, pitch = -60.0}]
[[gains]]
kp_pos = 2.4
kp_spd = 3.17
ki_spd = 0.05
""".replace("[[gains]]\nkp_pos = 2.4\nkp_spd = 3.17\nki_spd = 0.05\n",
            "[[gains]]\nkp_pos = 2.4\nkp_spd = 3.17\nki_spd = 0.05\n" * 5))
    out = tmp_path / "out"
    result = cli("run", str(scenario), "--controller", "float", "-o", str(out), "--json")
    assert result.returncode == 2
    # The first point past the reach is named, with its coordinates.
    assert "point 3 of 10 at (x, y, z) = (433.333, 66.6667, 366.667) mm" in result.stderr
    assert "out of reach" in result.stderr
    assert result.stdout == ""
    assert not out.exists(), "nothing may be written for a run that never started"


def test_malformed_scenario_names_the_field(tmp_path):
    scenario = tmp_path / "bad.toml"
    scenario.write_text('name = "bad"\nrobot = "rvm1"\nduration_s = "long"\n')
    result = cli("run", str(scenario), "--json")
    assert result.returncode == 2
    assert "duration_s" in result.stderr


def test_feedforward_accel_is_refused_out_of_range_or_without_the_firmware_feedforward():
    result = cli("run", "ptp", "--controller", "float", "--feedforward-accel", "0.5")
    assert result.returncode == 2
    assert "--feedforward-accel must be within 0 to 0.1 s, not 0.5" in result.stderr
    result = cli("run", "ptp", "--controller", "float", "--feedforward", "ic",
                 "--feedforward-accel", "0.008")
    assert result.returncode == 2
    assert "--feedforward-accel 0.008 needs the firmware's feedforward" in result.stderr
    result = cli("run", "ptp", "--controller", "float", "--feedforward-accel", "fast")
    assert result.returncode == 2
    assert "--feedforward-accel must be auto or a number of s within 0 to 0.1, not 'fast'" \
        in result.stderr


def test_friction_feedforward_flag_reaches_the_run():
    """``--friction-feedforward off`` leaves TRQ_FF alone; the default writes each joint's
    Coulomb friction (in duty counts: a few tenths of a percent of full scale)."""
    import json

    runs = {}
    for flag in ("on", "off"):
        result = cli("run", "ptp", "--controller", "model", "--duration", "0.05",
                     "--settle", "0", "--friction-feedforward", flag, "--json")
        assert result.returncode == 0, result.stderr
        runs[flag] = json.loads(result.stdout)
    assert runs["off"]["friction_feedforward"] is False
    assert runs["off"]["friction_offsets_by_joint"] is None
    offsets = runs["on"]["friction_offsets_by_joint"]
    assert runs["on"]["friction_feedforward"] is True and len(offsets) == 5
    assert all(0 < v < 50 for v in offsets)
    result = cli("run", "ptp", "--friction-feedforward", "maybe")
    assert result.returncode == 2 and "--friction-feedforward" in result.stderr


def test_unknown_scenario_is_an_error():
    result = cli("run", "zigzag")
    assert result.returncode == 2
    assert "scenario must be one of" in result.stderr and "zigzag" in result.stderr


def test_ctrl_c_leaves_a_valid_partial_result(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", "step", "--controller",
                             "float", "--duration", "30", "--no-progress", "-o", str(out),
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(8)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["interrupted"] and 0 < summary["simulated_s"] < 30
    rows = (out / "traces.csv").read_text().splitlines()
    assert len(rows) > 10
    assert json.loads((out / "summary.json").read_text())["interrupted"]


def test_the_compiled_quantum_loop_gives_the_run_of_step_by_step(monkeypatch):
    """A run of the IC with its quanta in the compiled loop (Coupling.run_until, the
    default on Verilator) against the same run one Coupling.step at a time: the same trace
    to the bit."""
    from cosim.coupling import Coupling

    options = RunOptions(engine="verilator", settle=0.0, duration=0.02, progress=False)
    native_calls = []
    run_until = Coupling.run_until

    def counted(self, limit):
        native_calls.append(self._native_loop() is not None)
        return run_until(self, limit)

    monkeypatch.setattr(Coupling, "run_until", counted)
    native = run_scenario(SCENARIOS["ptp"], options)
    assert native_calls and all(native_calls)
    monkeypatch.setattr(Coupling, "_native_loop", lambda self: None)
    stepped = run_scenario(SCENARIOS["ptp"], options)
    a, b = native.trace.arrays(), stepped.trace.arrays()
    assert a.keys() == b.keys() and len(a["t"]) > 10
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert np.ptp(a["pos"], axis=0).max() > 0      # the arm moved: edges were sent
    assert native.faults == stepped.faults
