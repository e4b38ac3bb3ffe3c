"""The robot description: seed values, SI conversion, derived constants, overrides."""

import math
import subprocess
import sys

import numpy as np
import pytest

from description.robot import KINEMATICS, RobotConfigError, load_robot

DEG = math.pi / 180

#: Seed 003 (RV-M1): gear ratios, encoder counts per motor revolution after x4, range widths.
RVM1_GEARS = (100, 170, 110, 180, 110)
RVM1_COUNTS = (800, 800, 800, 380, 380)
RVM1_RANGE_DEG = (300, 130, 110, 180, 360)
RVM1_STEP_START_DEG = (9, 40, 60, 45, 10)


def test_rvm1_carries_the_seed_values():
    robot = load_robot("rvm1")
    assert robot.dof == 5 and robot.kinematics == "rvm1"
    assert tuple(j.gear_ratio for j in robot.joints) == RVM1_GEARS
    assert tuple(j.encoder_counts_per_rev for j in robot.joints) == RVM1_COUNTS
    widths = (robot.position_max - robot.position_min) / DEG
    np.testing.assert_allclose(widths, RVM1_RANGE_DEG)
    start = np.array(RVM1_STEP_START_DEG) * DEG
    assert np.all((robot.position_min <= start) & (start <= robot.position_max))
    assert robot.payload.mass == 1.2
    assert robot.total_mass == 19.0
    assert all(j.motor.nominal_voltage == 24.0 for j in robot.joints)


def test_geometry_is_in_metres_and_marked_assumed():
    robot = load_robot("rvm1")
    assert set(robot.geometry) == set(KINEMATICS["rvm1"])
    assert robot.length("shoulder_height") == pytest.approx(0.250)
    assert robot.length("upper_arm") == pytest.approx(0.220)
    assert robot.length("forearm") == pytest.approx(0.160)
    assert robot.tool_length == pytest.approx(0.072)
    assert all(g.assumed and g.source for g in robot.geometry.values())
    assert all(j.link.assumed for j in robot.joints)


def test_scara_carries_seed_001_parameters():
    robot = load_robot("scara")
    assert [j.kind for j in robot.joints] == ["revolute", "revolute", "prismatic", "revolute"]
    assert [j.link.mass for j in robot.joints] == [3.1, 0.85, 0.56, 0.24]
    assert [j.link.inertia[2][2] for j in robot.joints] == [0.5728, 0.2130, 1.64, 0.567]
    assert robot.length("link1") == pytest.approx(0.5)
    assert robot.length("link2") == pytest.approx(0.2)
    assert robot.gravity == 9.8


@pytest.mark.parametrize("name", ["rvm1", "scara"])
def test_counts_per_joint_unit_is_one_formula(name):
    robot = load_robot(name)
    for joint in robot.joints:
        if joint.kind == "revolute":
            per_rev = joint.encoder_counts_per_rev * joint.gear_ratio
            assert joint.counts_per_joint_unit == pytest.approx(per_rev / (2 * math.pi))
            assert joint.unit == "rad"
        else:
            assert joint.counts_per_joint_unit == pytest.approx(
                joint.encoder_counts_per_rev / joint.screw_lead)
            assert joint.unit == "m"
        # motor angle per joint unit times counts per motor radian
        assert joint.counts_per_joint_unit == pytest.approx(
            joint.transmission * joint.encoder_counts_per_rev / (2 * math.pi))
        assert joint.position_min <= joint.home <= joint.position_max


def test_friction_table_is_lagrange_interpolated_and_clamped():
    table = load_robot("rvm1").joints[0].viscous_friction
    np.testing.assert_allclose(table.coefficient(table.speeds), table.coefficients, rtol=1e-12)
    # symmetric in the speed's sign, held beyond the table's span
    assert table.coefficient(-0.7) == pytest.approx(table.coefficient(0.7))
    assert table.coefficient(10 * table.speeds[-1]) == pytest.approx(table.coefficients[-1])
    # the unique cubic through four points
    speeds = np.array(table.speeds)
    cubic = np.polyfit(speeds, table.coefficients, len(speeds) - 1)
    assert table.coefficient(0.8) == pytest.approx(np.polyval(cubic, 0.8), rel=1e-12)


def test_motor_constants_are_si():
    motor = load_robot("rvm1").joints[0].motor
    assert motor.torque_constant == pytest.approx(25.9e-3)
    assert motor.back_emf_constant == pytest.approx(60 / (2 * math.pi * 369.0))
    assert motor.armature_inductance == pytest.approx(0.119e-3)
    assert motor.rotor_inertia == pytest.approx(33.5e-7)
    # The no-load point: speed and current of the datasheet are an equilibrium.
    no_load_speed = 8810.0 * 2 * math.pi / 60
    assert motor.viscous_friction * no_load_speed == pytest.approx(
        motor.torque_constant * 88.6e-3)
    assert motor.electrical_time_constant == pytest.approx(0.119e-3 / 0.611)


def test_user_file_extends_a_builtin(tmp_path):
    user = tmp_path / "my_rvm1.toml"
    user.write_text('extends = "rvm1"\n'
                    '[geometry.hand_length]\nmm = 95.0\nassumed = false\n'
                    'source = "our gripper drawing"\n'
                    '[payload]\nmass_kg = 0.5\n'
                    '[joints.J2]\ngear_ratio = 160.0\n')
    robot = load_robot(user)
    assert robot.tool_length == pytest.approx(0.072 + 0.095)
    assert robot.payload.mass == 0.5
    assert robot.joints[1].gear_ratio == 160.0
    assert robot.joints[0].gear_ratio == 100.0           # untouched values stay
    assert load_robot("rvm1", overrides=user).joints[1].gear_ratio == 160.0


def test_import_does_not_pull_in_the_dynamics_library():
    code = ("import sys, description.robot as r; r.load_robot('rvm1'); "
            "print('pinocchio' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.split() == ["False", "False"]


def test_gear_efficiency_is_optional_and_checked():
    assert all(j.gear_efficiency == 1.0 for j in load_robot("scara").joints)
    robot = load_robot("scara", {"joints": {"J1": {"gear_efficiency": 0.8}}})
    assert robot.joints[0].gear_efficiency == 0.8
    with pytest.raises(RobotConfigError, match=r"^joints\[1\]\.gear_efficiency must be in "
                                               r"\(0, 1\] \(1 = an ideal transmission\), "
                                               r"got 1\.2$"):
        load_robot("scara", {"joints": {"J2": {"gear_efficiency": 1.2}}})
