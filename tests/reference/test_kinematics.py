import math

import numpy as np
import pytest

from reference import kinematics as kin
from description.robot import load_robot


ROBOTS = ["rvm1", "scara"]
#: Seed 003's point-to-point move: J1 turns by -72.74 deg between these two points (mm).
SEED_PTP = ((94.3, 303.5, 403.9), (299.8, 0.0, 199.6))
SEED_PTP_J1_DEG = -72.74
SEED_PTP_DIGITS = 2


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return load_robot(request.param)


def test_inverse_undoes_forward(robot):
    rng = np.random.default_rng(5)
    q = rng.uniform(robot.position_min, robot.position_max, size=(4000, robot.dof))
    pose = kin.forward(robot, q)
    for elbow in (1, -1):
        sol = kin.inverse(robot, pose, elbow=elbow)
        ok = ~sol.out_of_reach
        assert ok.mean() > 0.9
        back = kin.forward(robot, sol.q[ok])
        assert np.allclose(back[:, :3], pose[ok, :3], atol=1e-12)
        assert np.allclose(kin.wrap(back[:, 3:] - pose[ok, 3:]), 0, atol=1e-9)


def test_inverse_finds_the_sampled_joints_on_its_branch(robot):
    rng = np.random.default_rng(6)
    q = rng.uniform(robot.position_min, robot.position_max, size=(4000, robot.dof))
    elbow_index = 2 if robot.kinematics == "rvm1" else 1
    sol = kin.inverse(robot, kin.forward(robot, q), elbow=1)
    rev = np.array([j.kind == "revolute" for j in robot.joints])
    err = np.where(rev, kin.wrap(sol.q - q), sol.q - q)
    # Same elbow sign and (RV-M1) the tool point in front of the J1 axis: same solution.
    same = (np.abs(err) < 1e-9).all(axis=1)
    assert same[q[:, elbow_index] > 0].mean() > 0.9


def test_seed_ptp_waist_turn():
    robot = load_robot("rvm1")
    start, end = (kin.inverse(robot, [*(np.array(p) * 1e-3), 0.0, 0.0]) for p in SEED_PTP)
    assert round(math.degrees(end.q[0] - start.q[0]), SEED_PTP_DIGITS) == SEED_PTP_J1_DEG


def test_flags(robot):
    reach = (robot.length("upper_arm") + robot.length("forearm") + robot.tool_length
             if robot.kinematics == "rvm1" else robot.length("link1") + robot.length("link2"))
    n = len(kin.POSE_NAMES[robot.kinematics])
    far = kin.inverse(robot, [2 * reach, 0.0, 0.3] + [0.0] * (n - 3))
    axis = kin.inverse(robot, [kin.AXIS_CLEARANCE / 2, 0.0, 0.3] + [0.0] * (n - 3))
    nan = kin.inverse(robot, [math.nan, 0.0, 0.3] + [0.0] * (n - 3))
    assert far.out_of_reach and axis.out_of_reach and nan.out_of_reach
    assert not far.joint_limit.any()


def test_joint_limit_flag():
    robot = load_robot("rvm1")
    behind = kin.inverse(robot, [-0.3, -0.01, 0.3, 0.0, 0.0])      # J1 near -178 deg
    assert not behind.out_of_reach
    assert behind.joint_limit.tolist() == [True, False, False, False, False]


def test_bad_arguments():
    robot = load_robot("rvm1")
    with pytest.raises(ValueError, match=r"elbow must be \+1 or -1, not 0"):
        kin.inverse(robot, [0.3, 0, 0.3, 0, 0], elbow=0)
    with pytest.raises(ValueError, match=r"a rvm1 pose has 5 coordinates \(x, y, z, pitch, roll\), not 4"):
        kin.inverse(robot, [0.3, 0, 0.3, 0])
