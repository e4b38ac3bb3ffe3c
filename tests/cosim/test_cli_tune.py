"""``motion-ic tune``: its JSON, its refusals, the inertia it takes, and its prediction
against the float cascade on one axis."""

import json

import numpy as np
import pytest

from cosim.cli import main
from cosim.outputs import Trace
from cosim.tune import joint_inertia, saturated_ticks, single_axis_step
from description.plan import ICPlan
from description.robot import load_robot
from firmware_model.planner import JointTrajectory
from reference.tuning import _rise_time


@pytest.fixture(scope="module")
def scara_json():
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["tune", "--robot", "scara", "--json"]) == 0
    return json.loads(out.getvalue())


def test_json_keys_and_the_robot_files_defaults(scara_json):
    d = scara_json
    assert set(d) == {"robot", "bandwidth_hz", "phase_margin_deg", "position_factor",
                      "current_loop", "current_bandwidth_hz", "speed_hz", "position_hz", "axes"}
    assert [a["name"] for a in d["axes"]] == ["J1", "J2", "J3", "J4"]
    for axis, joint in zip(d["axes"], load_robot("scara").joints):
        assert set(axis) == {"name", "unit", "gains", "position", "speed", "current",
                             "inertia_kgm2", "rise_time_ms", "step", "kv_per_s",
                             "tracking_speed", "tracking_lag"}
        assert set(axis["speed"]) == {"kp", "kp_raw", "kp_si", "crossover_hz", "ki", "ki_raw",
                                      "ki_si", "phase_margin_deg"}
        assert axis["current"] is None
        g = joint.gains
        assert axis["gains"] == {"kp_pos": g.kp_pos, "kp_spd": g.kp_spd, "ki_spd": g.ki_spd}


def test_inertia_is_the_largest_diagonal_over_the_workspace():
    from tests.reference.test_tuning import SCARA_INERTIA
    assert joint_inertia(load_robot("scara")) == pytest.approx(SCARA_INERTIA, rel=1e-5)


def test_overflow_exits_2_naming_the_field(capsys):
    assert main(["tune", "--robot", "scara", "--bandwidth", "40"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("motion-ic tune: error: J1.kp_spd = ")
    assert "does not fit its format UQ4.12: allowed range is [0.0, 15.999755859375]" in err


def test_table_names_every_joint(capsys):
    assert main(["tune", "--robot", "rvm1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("rvm1: speed loop 25 Hz crossover, 60 deg phase margin")
    for name in ("J1", "J2", "J3", "J4", "J5"):
        assert f"\n{name} " in out


@pytest.mark.parametrize("index", [2, 3])
def test_rise_time_matches_the_float_cascade_on_one_axis(scara_json, index):
    from cosim.tune import tune_robot
    tuned = tune_robot("scara")
    axis = tuned.axes[index]
    t, y = single_axis_step(axis, ICPlan.build(robot="scara"), duration=0.2)
    target = axis.step * axis.plant.counts_per_rad * axis.plant.transmission
    assert _rise_time(t, y, target) == pytest.approx(axis.rise_time_s, rel=0.01)


def test_saturated_ticks_splits_by_the_commands_acceleration():
    robot = load_robot("scara")
    trace = Trace(robot)
    duties = [[1389, 0, 0, 0], [1389, -1389, 0, 0], [0, -1389, 0, 0]]
    for k, duty in enumerate(duties):
        trace.append(t=(k - 1) / 100.0, t_read=(k - 1) / 100.0, cmd=np.zeros(4),
                     pos=np.zeros(4), speed=np.zeros(4), duty=duty, q=robot.home,
                     current=np.zeros(4), xyz_cmd=np.zeros(3))
    acceleration = np.zeros((3, 4))
    acceleration[0, 1] = 1.0
    traj = JointTrajectory(times=np.arange(3) / 100.0, counts=np.zeros((3, 4)), rate_hz=100.0,
                           acceleration=acceleration)
    got = saturated_ticks(trace, traj, 1389)
    # The first row is settling (t < 0); J2's first saturated tick falls in an acceleration.
    assert got["J1"] == {"ticks": 1, "outside_accelerations": 1}
    assert got["J2"] == {"ticks": 2, "outside_accelerations": 1}
    assert got["J3"] == {"ticks": 0, "outside_accelerations": 0}


def test_ramp_lag_matches_the_float_closed_loop_on_the_plant():
    from cosim.tune import tune_robot, verify
    # A quarter second of ramp is eight position-loop time constants (1 / Kv = 32 ms); the
    # step before it is too short to rise, and is not checked here.
    checks = verify(tune_robot("scara"), settle=0.05, step_s=0.05, ramp_s=0.25)
    for check in checks:
        assert check.simulated_lag == pytest.approx(check.lag, rel=0.01)
