"""``motion-ic sweep``: the sweep file's checks, the points, the plant's tolerances, and
sweeps on a local cluster, on a scheduler started as its own process, with a failing point,
a rerun and a worker killed mid-sweep. The runs are short float-controller ones."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cosim.cli import main
from cosim.sweep import (SweepError, design_points, load_spec, plant_robot, point_id,
                         run_sweep, spec_from_table)
from description.robot import load_robot


ROOT = Path(__file__).parents[2]
#: Short runs: a few position ticks of settling and of motion each.
SHORT = {"scenario": "line", "duration_s": 0.05, "settle_s": 0.05}


def grid(**parameters):
    return spec_from_table({"name": "t", "design": "grid", **SHORT,
                            "parameters": {k: {"values": v} for k, v in parameters.items()}})


# ---------------------------------------------------------------------------- the file

@pytest.mark.parametrize("table, message", [
    ({"design": "grid", "parameters": {"kp_pos": {"values": [1]}}},
     "sweep.name is missing"),
    ({"name": "t", "design": "lhs", "parameters": {"kp_pos": {"values": [1]}}},
     "sweep.design must be one of grid, random, got 'lhs'"),
    ({"name": "t", "design": "grid", "parameters": {"R_pct": {"values": [-100]}}},
     "sweep.parameters.R_pct.values[0] must lie in (-100, inf] (% off the nominal value), "
     "got -100.0"),
    ({"name": "t", "design": "random", "points": 4,
      "parameters": {"Kt_pct": {"uniform": [-150, 10]}}},
     "sweep.parameters.Kt_pct.uniform[0] must lie in (-100, inf] (% off the nominal value), "
     "got -150.0"),
    ({"name": "t", "design": "grid", "parameters": {"kp_spd": {"values": [16]}}},
     "sweep.parameters.kp_spd.values[0] must lie in [0, 15.9998] (a gain register in "
     "UQ4.12), got 16.0"),
    ({"name": "t", "design": "grid", "parameters": {"quantum_us": {"linspace": [10, 200, 3]}}},
     "sweep.parameters.quantum_us.linspace value 1 (105) must lie in (0, 100] (us), got 105.0"),
    ({"name": "t", "design": "grid", "parameters": {"J9.R_pct": {"values": [1]}}},
     "sweep.parameters.J9.R_pct: J9 is not a joint of the robot (J1, J2, J3, J4, J5)"),
    ({"name": "t", "design": "grid", "parameters": {"gain": {"values": [1]}}},
     "sweep.parameters.gain is not a sweep parameter"),
    ({"name": "t", "design": "grid", "parameters": {"kp_pos": {"uniform": [1, 2]}}},
     "sweep.parameters.kp_pos.uniform is not a field here; the fields of "
     "sweep.parameters.kp_pos are values, linspace"),
    ({"name": "t", "design": "random", "parameters": {"kp_pos": {"uniform": [1, 2]}}},
     "sweep.points is missing"),
    ({"name": "t", "design": "random", "points": 2,
      "parameters": {"feedforward": {"choice": ["off", "on"]}}},
     "sweep.parameters.feedforward.choice[1] must be one of off, firmware, ic, got 'on'"),
    ({"name": "t", "design": "grid", "parameters": {"scenario": {"values": ["spiral"]}}},
     "sweep.parameters.scenario.values[0] must be one of circle, line, ptp, step or a "
     ".toml/.yaml scenario file, got 'spiral'"),
    ({"name": "t", "design": "grid", "parameters": {"feedforward_accel_s": {"values": [0.2]}}},
     "sweep.parameters.feedforward_accel_s.values[0] must lie in [0, 0.1] (s of the planned "
     "acceleration, firmware feedforward), got 0.2"),
    ({"name": "t", "design": "grid", "points": 3, "parameters": {"kp_pos": {"values": [1]}}},
     "sweep.points is for design = \"random\""),
    ({"name": "t", "design": "grid", "parameters": {"ramp_s": {"values": [-0.1]}}},
     "sweep.parameters.ramp_s.values[0] must lie in [0, 1] (s of the pace's ramps, line or "
     "circle), got -0.1"),
    ({"name": "t", "design": "grid", "scenario": "ptp",
      "parameters": {"ramp_s": {"values": [0.1]}}},
     "sweep.parameters.ramp_s: a pace ramp needs a line or a circle; scenario ptp is a ptp"),
])
def test_a_bad_field_is_named_with_its_allowed_range(table, message):
    table = {"scenario": "line", **table} if "scenario" not in table.get("parameters", {}) \
        else table
    with pytest.raises(SweepError) as info:
        spec_from_table(table)
    assert str(info.value).startswith(message)


def test_the_example_study_validates():
    spec = load_spec(ROOT / "examples" / "sweeps" / "line_tolerance.toml")
    assert spec.design == "random"
    names = {f"{j}.{p}" for j in load_robot("rvm1").joint_names
             for p in ("R_pct", "L_pct", "Kt_pct", "J_pct")}
    assert set(spec.columns) == names


def test_random_points_are_seeded_and_drawn_point_by_point():
    table = {"name": "t", "design": "random", "points": 6, "seed": 3, **SHORT,
             "parameters": {"R_pct": {"uniform": [-10, 10], "each_joint": True},
                            "feedforward": {"choice": ["off", "firmware"]}}}
    points = design_points(spec_from_table(table))
    assert points == design_points(spec_from_table(table))
    # More points from the same seed keep the first ones (a rerun extends the study).
    assert design_points(spec_from_table({**table, "points": 9}))[:6] == points
    assert all(-10 <= p[f"J{n}.R_pct"] <= 10 for p in points for n in range(1, 6))
    assert len({point_id(p) for p in points}) == 6


def test_tolerances_change_the_plant_and_not_the_controller():
    robot = load_robot("rvm1")
    point = {"R_pct": 10.0, "J2.R_pct": -50.0, "Kt_pct": 5.0, "friction_pct": 100.0,
             "payload_kg": 0.0}
    plant = plant_robot(robot, point)
    a, b = robot.joints[1].motor, plant.joints[1].motor
    assert b.armature_resistance == pytest.approx(a.armature_resistance * 1.1 * 0.5)
    assert b.torque_constant == pytest.approx(a.torque_constant * 1.05)
    assert b.back_emf_constant == pytest.approx(a.back_emf_constant * 1.05)
    assert b.armature_inductance == a.armature_inductance
    assert plant.joints[0].coulomb_friction == pytest.approx(2 * robot.joints[0].coulomb_friction)
    assert plant.payload.mass == 0.0
    assert load_robot("rvm1") == robot, "the description the controller loads is untouched"


# ---------------------------------------------------------------------------- sweeps

@pytest.fixture(scope="module")
def cluster():
    """A local cluster of two one-thread worker processes, as the sweep starts by default."""
    from cosim.sweep import _local_cluster

    with _local_cluster(2) as c:
        yield c


def test_a_sweep_on_a_local_cluster_writes_every_point_with_its_parameters(cluster, tmp_path):
    out = tmp_path / "kp.parquet"
    result = run_sweep(grid(kp_pos=[1.6, 3.2]), out, scheduler=cluster.scheduler_address,
                       progress=False)
    assert (result.ran, result.skipped, result.failed) == (2, 0, 0)
    rows = pq.read_table(out).to_pylist()
    assert [r["kp_pos"] for r in rows] == [1.6, 3.2]
    assert all(r["status"] == "ok" and r["max_cartesian_error_mm"] > 0 for r in rows)
    # The stiffer position loop follows the line more closely.
    assert rows[1]["max_cartesian_error_mm"] < rows[0]["max_cartesian_error_mm"]
    assert (tmp_path / "kp_max_cartesian_error_mm_vs_kp_pos.png").stat().st_size > 0


def test_a_failing_point_is_recorded_with_its_error_and_a_rerun_skips_finished_points(
        cluster, tmp_path):
    far = tmp_path / "far.toml"
    far.write_text("""name = "far"
robot = "rvm1"
duration_s = 1.0
[trajectory]
kind = "line"
points = [{ x = 200.0, y = 100.0, z = 400.0, pitch = -60.0 },
          { x = 900.0, y = 0.0, z = 300.0, pitch = -60.0 }]
ik_points = 10
move_time_s = 0.5
""")
    out = tmp_path / "s.csv"
    spec = spec_from_table({"name": "t", "design": "grid", "duration_s": 0.05,
                            "settle_s": 0.05,
                            "parameters": {"scenario": {"values": ["line", str(far)]}}})
    first = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
    assert (first.ran, first.failed) == (2, 1)
    failed = [r for r in first.rows if r["status"] == "failed"]
    assert failed[0]["scenario"] == str(far)
    assert failed[0]["error"].startswith("UnreachablePathPoint: point 3 of 10 at (x, y, z) = ")
    assert failed[0]["error"].endswith("has no IK solution: out of reach")
    assert len(out.read_text().splitlines()) == 3
    again = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
    assert (again.ran, again.skipped, again.failed) == (0, 2, 1)
    retried = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False,
                        retry_failed=True)
    assert (retried.ran, retried.skipped) == (1, 1)
    # A grown grid runs only its new point.
    grown = spec_from_table({"name": "t", "design": "grid", "duration_s": 0.05,
                             "settle_s": 0.05,
                             "parameters": {"scenario": {"values": ["line", str(far), "step"]}}})
    third = run_sweep(grown, out, scheduler=cluster.scheduler_address, progress=False)
    assert (third.ran, third.skipped) == (1, 2)


def test_a_worker_killed_mid_sweep_loses_no_finished_point(tmp_path):
    from distributed import Client

    from cosim.sweep import _local_cluster

    out = tmp_path / "k.parquet"
    parts = tmp_path / "k.parquet.parts"
    spec = grid(kp_pos=[1.2, 1.6, 2.0, 2.4, 2.8, 3.2])
    killed = []

    def kill_one_busy_worker(address):
        with Client(address) as client:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                busy = [w for w, keys in client.processing().items() if keys]
                if parts.is_dir() and any(parts.glob("*.parquet")) and busy:
                    pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
                    killed.append((pid, len(list(parts.glob("*.parquet")))))
                    os.kill(pid, signal.SIGKILL)
                    return
                time.sleep(0.05)

    with _local_cluster(2) as cluster:
        killer = threading.Thread(target=kill_one_busy_worker,
                                  args=(cluster.scheduler_address,))
        killer.start()
        result = run_sweep(spec, out, scheduler=cluster.scheduler_address, progress=False)
        killer.join()
    assert killed, "no worker was killed while busy"
    assert (result.ran, result.failed) == (6, 0)
    rows = pq.read_table(out).to_pylist()
    assert sorted(r["kp_pos"] for r in rows) == list(spec.parameters[0].values)
    assert all(r["status"] == "ok" for r in rows)


def _wait_for(path, process, what):
    deadline = time.monotonic() + 30
    while not path.exists():
        if process.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"{what} did not start: {process.stderr.read()!r}")
        time.sleep(0.1)
    return json.loads(path.read_text())


def test_a_sweep_on_a_running_scheduler_by_its_address(tmp_path, capsys):
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    started = []
    try:
        info = tmp_path / "scheduler.json"
        scheduler = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(info)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        started.append(scheduler)
        address = _wait_for(info, scheduler, "dask scheduler")["address"]
        started.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
             "--nworkers", "1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        spec = tmp_path / "ff.toml"
        spec.write_text('name = "ff"\nscenario = "line"\ndesign = "grid"\nduration_s = 0.05\n'
                        'settle_s = 0.05\n[parameters]\n'
                        'feedforward = { values = ["off", "firmware"] }\n')
        out = tmp_path / "ff.parquet"
        assert main(["sweep", str(spec), "-o", str(out), "--scheduler", address, "--json",
                     "--no-progress"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["scheduler"] == address
        assert (summary["points"], summary["ran"], summary["failed"]) == (2, 2, 0)
        rows = pq.read_table(out).to_pylist()
        assert [r["feedforward"] for r in rows] == ["off", "firmware"]
        # Feedforward takes out most of the following error.
        assert rows[1]["max_cartesian_error_mm"] < rows[0]["max_cartesian_error_mm"]
    finally:
        for process in reversed(started):
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def test_the_command_refuses_workers_with_a_scheduler(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('name = "s"\nscenario = "line"\ndesign = "grid"\n'
                    '[parameters]\nkp_pos = { values = [2.4] }\n')
    assert main(["sweep", str(spec), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--workers is for the local cluster" in capsys.readouterr().err
    assert main(["sweep", str(spec), "-o", str(tmp_path / "s.xlsx")]) == 2
    assert "the results table must end in .parquet or .csv" in capsys.readouterr().err


@pytest.mark.slow
def test_the_sweep_benchmark_times_both_cluster_sizes_on_the_same_points():
    from cosim.bench.sweep import run_benchmark

    result = run_benchmark(points=2, duration_s=0.01)
    assert [r["workers"] for r in result["runs"]] == [1, 2]
    assert all(r["points_per_s"] > 0 for r in result["runs"])
    assert result["ratio"] == pytest.approx(
        result["runs"][1]["points_per_s"] / result["runs"][0]["points_per_s"], rel=1e-2)


# ---------------------------------------------------------------------------- word lengths

def test_word_lengths_are_swept_on_the_model_controller():
    spec = spec_from_table({"name": "w", "design": "grid", "controller": "model", **SHORT,
                            "parameters": {"angle_bits": {"values": [16, 26]},
                                           "speed_width": {"values": [3, 16]}}})
    result = run_sweep(spec, None, workers=1, progress=False)
    rows = {(r["angle_bits"], r["speed_width"]): r for r in result.rows}
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows.values()), rows
    # A 3-bit speed estimate saturates on the line (it moves more than 3 counts per speed
    # period) and tracks worse than the full width; the angle bits move the tracking less.
    assert rows[(26, 3)]["max_cartesian_error_mm"] > rows[(26, 16)]["max_cartesian_error_mm"]
    assert rows[(26, 16)]["controller"] == "model"


@pytest.mark.parametrize("table, message", [
    ({"name": "w", "design": "grid", "controller": "float",
      "parameters": {"angle_bits": {"values": [18]}}},
     'sweep.parameters.angle_bits: a word length is built per point by the model controller '
     'only; set controller = "model"'),
    ({"name": "w", "design": "grid", "controller": "model",
      "parameters": {"speed_width": {"values": [1]}}},
     "sweep.parameters.speed_width.values[0] must be an integer in [2, 16] (bits of the "
     "speed estimate), got 1"),
    ({"name": "w", "design": "grid", "controller": "model",
      "parameters": {"angle_bits": {"values": [18.5]}}},
     "sweep.parameters.angle_bits.values[0] must be an integer in [16, 30]"),
])
def test_word_length_parameters_are_checked(table, message):
    with pytest.raises(SweepError) as info:
        spec_from_table({"scenario": "line", **table})
    assert message in str(info.value)


def test_traces_go_beside_the_table_one_file_per_point(tmp_path):
    import csv
    spec = spec_from_table({"name": "t", "design": "grid", "controller": "model", **SHORT,
                            "traces": True, "parameters": {"kp_pos": {"values": [1.6, 2.4]}}})
    out = tmp_path / "r.csv"
    result = run_sweep(spec, out, workers=1, progress=False)
    assert all(r["status"] == "ok" for r in result.rows)
    for row in result.rows:
        path = tmp_path / row["trace_file"]
        assert path == tmp_path / "r.csv.traces" / f"{row['point_id']}.csv"
        rows = list(csv.DictReader(path.open()))
        # The settling and the motion, one row per position tick, as `run -o` writes them.
        assert len(rows) > 50 and "pos_J1" in rows[0] and "x_mm" in rows[0]
    with pytest.raises(SweepError, match=r"traces = true needs an output table \(-o\)"):
        run_sweep(spec, None, workers=1, progress=False)
    with pytest.raises(SweepError, match="sweep.traces must be true or false"):
        spec_from_table({"name": "t", "design": "grid", **SHORT, "traces": "yes",
                         "parameters": {"kp_pos": {"values": [1.6]}}})


def test_a_ramp_reaches_the_points_trajectory_and_is_checked_against_its_move():
    from cosim.sweep import _scenario_of

    spec = grid(ramp_s=[0.0, 0.1])
    points = design_points(spec)
    assert [_scenario_of(p).trajectory.ramp_s for p in points] == [0.0, 0.1]
    with pytest.raises(SweepError, match=r"ramp_s = 0.3 must be at most half of the "
                                         r"scenario's move_time_s \(0.5 s\)"):
        _scenario_of({**points[0], "ramp_s": 0.3})


def test_friction_feedforward_is_a_named_choice_that_reaches_the_points_scenario():
    from cosim.sweep import _scenario_of

    points = design_points(grid(friction_feedforward=["on", "off"]))
    assert [_scenario_of(p).options.friction_feedforward for p in points] == [True, False]
    with pytest.raises(SweepError, match=r"friction_feedforward.* must be one of on, off, "
                                         r"got 'yes'"):
        design_points(grid(friction_feedforward=["on", "yes"]))
