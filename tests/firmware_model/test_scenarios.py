"""Scenarios: seed 003's experiments as built-ins, files with named field errors, and the
trajectories they plan."""

import importlib.util

import numpy as np
import pytest

from cosim.engines.amaranth import AmaranthEngine
from firmware_model import planner
from firmware_model.driver import ICDriver
from reference.kinematics import forward
from description.robot import load_robot
from firmware_model.scenarios import (
    ScenarioError, build_trajectory, builtin_scenarios, load_scenario, scenario_from_table,
)
from hdl.timers import LoopTimer
from hdl.top import MotionIC


RATE = LoopTimer().pos_hz

#: Seed 003, section 5.
SEED_PI = [(3.17, 0.05), (3.05, 0.12), (2.68, 0.07), (2.68, 0.12), (2.44, 0.06)]
SEED_KP_POS = 2.4
STEP_START_DEG, STEP_AMPLITUDE_DEG, STEP_PERIOD = (9, 40, 60, 45, 10), 3.0, 2.0
PTP_POINTS = ((94.3, 303.5, 403.9), (299.8, 0.0, 199.6))
PTP_RAMP, PTP_TIME = 0.256, 1.0
#: Joint rotations of the seed's PTP move, deg (its J1 and J5 follow from the geometry and
#: the roll alone; J2..J4 depend on the RV-M1 link lengths and angle conventions).
PTP_J1_DEG, PTP_J5_DEG = -72.74, -71.18
# Seed 003: the line there and back takes 1 s overall, so each way takes 0.5 s.
LINE_POINTS, LINE_IK_POINTS, LINE_TIME = ((200.0, 100.0, 400.0), (300.0, 0.0, 300.0)), 100, 0.5
CIRCLE_CENTRE, CIRCLE_RADIUS, CIRCLE_IK_POINTS, CIRCLE_TIME = (220.0, 200.0, 300.0), 50.0, 300, 3.0


@pytest.fixture(scope="module")
def robot():
    return load_robot("rvm1")


@pytest.fixture(scope="module")
def builtins():
    return builtin_scenarios()


def test_builtins_carry_the_seed_values(builtins):
    assert set(builtins) == {"step", "ptp", "line", "circle"}
    for sc in builtins.values():
        assert sc.robot == "rvm1"
        assert [(g.kp_spd, g.ki_spd) for g in sc.gains] == SEED_PI
        assert all(g.kp_pos == SEED_KP_POS for g in sc.gains)
    step = builtins["step"].trajectory
    assert step.start_deg == STEP_START_DEG and step.period_s == STEP_PERIOD
    assert step.amplitude_deg == (STEP_AMPLITUDE_DEG,) * len(STEP_START_DEG)
    ptp = builtins["ptp"].trajectory
    assert tuple(p.point for p in ptp.points) == PTP_POINTS and ptp.back
    assert (ptp.profile, ptp.accel_time_s, ptp.decel_time_s, ptp.move_time_s) == \
        ("trapezoid", PTP_RAMP, PTP_RAMP, PTP_TIME)
    line = builtins["line"].trajectory
    assert tuple(p.point for p in line.points) == LINE_POINTS and line.back
    assert (line.ik_points, line.move_time_s) == (LINE_IK_POINTS, LINE_TIME)
    circle = builtins["circle"].trajectory
    assert (circle.centre.point, circle.radius_mm, circle.ik_points, circle.move_time_s) == \
        (CIRCLE_CENTRE, CIRCLE_RADIUS, CIRCLE_IK_POINTS, CIRCLE_TIME)


@pytest.mark.parametrize("name", ["step", "ptp", "line", "circle"])
def test_builtins_plan_at_the_position_loop_rate(builtins, robot, name):
    sc = builtins[name]
    traj = build_trajectory(sc, rate_hz=RATE, ik=planner.float_ik(robot), robot=robot)
    np.testing.assert_allclose(np.diff(traj.times), 1 / RATE, rtol=1e-9)
    assert sc.duration <= traj.duration < sc.duration + 1 / RATE
    assert traj.dof == robot.dof
    q = traj.counts / planner.joint_counts(robot, np.ones(robot.dof))
    assert np.all((q >= robot.position_min) & (q <= robot.position_max))


def test_ptp_moves_all_joints_together_and_back(builtins, robot):
    sc = builtins["ptp"]
    traj = build_trajectory(sc, rate_hz=RATE, ik=planner.float_ik(robot), robot=robot)
    out = traj.times < sc.trajectory.move_time_s + 1 / RATE      # the outbound move
    steps = np.diff(traj.counts[out], axis=0) != 0
    first = steps.argmax(axis=0)
    last = len(steps) - 1 - steps[::-1].argmax(axis=0)
    assert np.all(first == 0) and np.all(last == len(steps) - 1)  # start and stop together
    start, there = traj.counts[0], traj.counts[out][-1]
    np.testing.assert_allclose(traj.final, start)                  # and back
    per_count = planner.joint_counts(robot, np.ones(robot.dof))
    rotation = np.degrees((there - start) / per_count)
    assert rotation[0] == pytest.approx(PTP_J1_DEG, abs=0.01)
    assert rotation[4] == pytest.approx(PTP_J5_DEG, abs=1e-9)
    # The end points are where the seed puts the tool.
    for counts, point in ((start, PTP_POINTS[0]), (there, PTP_POINTS[1])):
        np.testing.assert_allclose(forward(robot, counts / per_count)[:3] * 1e3, point,
                                   atol=1e-6)


def test_line_goes_and_comes_back_on_the_line(builtins, robot):
    traj = build_trajectory(builtins["line"], rate_hz=RATE, ik=planner.float_ik(robot),
                            robot=robot)
    start, end = np.array(LINE_POINTS)
    np.testing.assert_allclose(traj.cartesian[0], start)
    np.testing.assert_allclose(traj.cartesian[-1], start)
    assert np.min(np.linalg.norm(traj.cartesian - end, axis=1)) == pytest.approx(0, abs=1e-9)


def test_line_through_the_ic_ik_unit_matches_the_float_plan(builtins, robot):
    sc = builtins["line"]
    ic = MotionIC(robot=robot)
    assert sc.options.ik == "hdl"
    with AmaranthEngine(ic) as engine:
        hw = build_trajectory(sc, rate_hz=RATE, driver=ICDriver(engine, ic.regmap), robot=robot)
    ref = build_trajectory(sc, rate_hz=RATE, ik=planner.float_ik(robot, sc.options.elbow),
                           robot=robot)
    # The IK unit rounds its own joint angles to counts: half a count, plus the counts its
    # predicted angle error spans (largest along the path; interpolation mixes neighbours).
    per_unit = planner.joint_counts(robot, np.ones(robot.dof))
    elbow = ref.counts[:, 2] / per_unit[2]
    bound = 0.5 + ic.ik.plan.joint_error_bound(elbow).max() * per_unit
    assert np.all(np.abs(hw.counts - ref.counts) <= bound)
    np.testing.assert_array_equal(hw.cartesian, ref.cartesian)


def write(tmp_path, text, name="custom.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


GAINS_TOML = "\n".join("[[gains]]\nkp_pos = 2.4\nkp_spd = 3.0\nki_spd = 0.1\n" for _ in range(5))

CUSTOM = f"""
name = "quintic-ptp"
robot = "rvm1"
duration_s = 1.5

[trajectory]
kind = "ptp"
profile = "quintic"
points = [{{ x = 94.3, y = 303.5, z = 403.9, pitch = -45.0 }},
          {{ x = 299.8, y = 0.0, z = 199.6, pitch = -45.0 }}]
move_time_s = 1.0

[options]
ik = "float"

{GAINS_TOML}
"""


def test_toml_file_loads_and_plans(tmp_path, robot):
    sc = load_scenario(write(tmp_path, CUSTOM))
    assert sc.name == "quintic-ptp" and sc.options.ik == "float" and sc.options.elbow == 1
    assert sc.trajectory.points[1].angles == (-45.0, 0.0)
    traj = build_trajectory(sc, rate_hz=RATE, robot=robot)
    # Quintic: no jump in speed at either end of the move.
    np.testing.assert_allclose(traj.velocity[[0, -1]], 0.0, atol=1e-6)


@pytest.mark.parametrize("change, match", [
    (("x = 299.8", 'x = "a"'),
     r"scenario.trajectory.points\[1\].x must be a number, got 'a'"),
    (('kind = "ptp"', 'kind = "spiral"'),
     r"scenario.trajectory.kind must be one of step, ptp, line, circle, got 'spiral'"),
    (("duration_s = 1.5", "duration_s = -1"), r"scenario.duration_s must be > 0, got -1"),
    (('ik = "float"', "elbow = 2"), r"scenario.options.elbow must be 1 or -1, got 2"),
    (("pitch = -45.0 },\n", "pitch = -45.0, tilt = 3 },\n"),
     r"scenario.trajectory.points\[0\].tilt is not a pose coordinate"),
    (('profile = "quintic"', 'profile = "trapezoid"'),
     r"scenario.trajectory.accel_time_s is missing"),
    (("kp_spd = 3.0\nki_spd = 0.1\n", "kp_spd = 3.0\n"),
     r"scenario.gains\[4\].ki_spd is missing"),
    (('ik = "float"', 'ik = "float"\nfeedforward = "on"'),
     r"scenario.options.feedforward must be one of off, firmware, ic, got 'on'"),
    (('ik = "float"', 'ik = "float"\nfeedforward_gain = 16'),
     r"scenario.options.feedforward_gain = 16.0 does not fit its format UQ4.12"),
    (('ik = "float"', 'ik = "float"\nfeedforward_accel_s = 0.2'),
     r"scenario.options.feedforward_accel_s must be within 0 to 0.1 s, got 0.2"),
    (('ik = "float"', 'ik = "float"\nfeedforward_accel_s = -0.01'),
     r"scenario.options.feedforward_accel_s must be >= 0"),
    (('ik = "float"', 'ik = "float"\nfeedforward = "ic"\nfeedforward_accel_s = 0.01'),
     r"scenario.options.feedforward_accel_s = 0.01 needs scenario.options.feedforward = "
     r"\"firmware\""),
    (('ik = "float"', 'ik = "float"\nfriction_feedforward = "yes"'),
     r"scenario.options.friction_feedforward must be"),
])
def test_field_errors_are_named(tmp_path, change, match):
    old, new = change
    # The last occurrence: for the gains, the fifth axis.
    head, found, tail = CUSTOM.rpartition(old)
    assert found
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, head + new + tail))


def test_line_keeps_the_tool_orientation(tmp_path):
    text = CUSTOM.replace('kind = "ptp"\nprofile = "quintic"', 'kind = "line"\nik_points = 10'
                          ).replace("pitch = -45.0 }]", "pitch = -30.0 }]")
    with pytest.raises(ScenarioError, match=r"scenario.trajectory.points\[1\] must have the "
                                            r"tool angles of scenario.trajectory.points\[0\]"):
        load_scenario(write(tmp_path, text))


def test_gain_count_must_match_the_robot(tmp_path):
    text = CUSTOM.replace(GAINS_TOML, GAINS_TOML.split("[[gains]]", 2)[1].join(["[[gains]]", ""]))
    with pytest.raises(ScenarioError, match=r"scenario.gains must hold 5 tables \(one per "
                                            r"axis\), got 1"):
        load_scenario(write(tmp_path, text))


def test_file_errors(tmp_path):
    with pytest.raises(ScenarioError, match=r"must end in .toml, .yaml or .yml"):
        load_scenario(write(tmp_path, CUSTOM, "custom.json"))
    with pytest.raises(ScenarioError, match=r"is not valid TOML"):
        load_scenario(write(tmp_path, "name = ", "bad.toml"))
    with pytest.raises(ScenarioError, match=r"cannot read scenario file"):
        load_scenario(tmp_path / "missing.toml")


@pytest.mark.skipif(importlib.util.find_spec("yaml") is not None, reason="PyYAML installed")
def test_yaml_without_pyyaml_says_so(tmp_path):
    with pytest.raises(ScenarioError, match=r"is YAML, which needs PyYAML"):
        load_scenario(write(tmp_path, "name: x\n", "custom.yaml"))


def test_too_short_duration_is_refused(builtins, robot):
    sc = builtins["circle"]
    short = scenario_from_table({
        "name": "short", "robot": "rvm1", "duration_s": CIRCLE_TIME / 2,
        "trajectory": {"kind": "circle", "centre": dict(zip("xyz", CIRCLE_CENTRE),
                                                        pitch=sc.trajectory.centre.angles[0]),
                       "radius_mm": CIRCLE_RADIUS, "ik_points": CIRCLE_IK_POINTS,
                       "move_time_s": CIRCLE_TIME},
        "gains": [{k: v for k, v in vars(g).items() if v is not None} for g in sc.gains]})
    with pytest.raises(ScenarioError, match=r"duration_s = 1.5 s is shorter than its "
                                            r"trajectory \(3.* s\)"):
        build_trajectory(short, rate_hz=RATE, ik=planner.float_ik(robot), robot=robot)


def test_ic_solved_points_need_the_ic(builtins, robot):
    with pytest.raises(ScenarioError, match=r"scenario circle solves its points on the IC's "
                                            r"IK unit \(options.ik = 'hdl'\): pass driver="):
        build_trajectory(builtins["circle"], rate_hz=RATE, robot=robot)
    # The step test has no Cartesian points.
    build_trajectory(builtins["step"], rate_hz=RATE, robot=robot)


def test_feedforward_defaults_to_the_firmware_but_not_for_a_step(tmp_path, builtins):
    assert builtins["step"].options.feedforward == "off"
    for name in ("ptp", "line", "circle"):
        assert builtins[name].options.feedforward == "firmware"
        assert builtins[name].options.feedforward_gain == 1.0
    sc = load_scenario(write(tmp_path, CUSTOM.replace('ik = "float"', 'ik = "float"\n'
                                                      'feedforward = "ic"\n'
                                                      'feedforward_gain = 0.5')))
    assert (sc.options.feedforward, sc.options.feedforward_gain) == ("ic", 0.5)
    # The lead left out is derived per axis when the scenario runs (nothing without the
    # firmware's feedforward).
    assert sc.options.feedforward_accel_s == "auto"
    sc = load_scenario(write(tmp_path, CUSTOM.replace('ik = "float"', 'ik = "float"\n'
                                                      'feedforward_accel_s = 0.008')))
    assert (sc.options.feedforward, sc.options.feedforward_accel_s) == ("firmware", 0.008)
    # The friction feedforward is on unless the file turns it off.
    assert sc.options.friction_feedforward is True
    assert all(builtins[name].options.friction_feedforward for name in builtins)
    sc = load_scenario(write(tmp_path, CUSTOM.replace('ik = "float"', 'ik = "float"\n'
                                                      'friction_feedforward = false')))
    assert sc.options.friction_feedforward is False
