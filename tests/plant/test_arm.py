"""Must-show 2: arm dynamics — energy conservation, gravity holding torques, and the SCARA
inertia matrix against the closed form of seeds 001/002."""

import numpy as np
import pytest

from description.robot import load_robot
from plant.arm import ArmModel
from plant.integrate import rk4_step
from plant.plant import Plant

ROBOTS = ("rvm1", "scara")
#: Free-motion check (issue: 2 s, energy within 1e-6 relative).
FREE_MOTION_S = 2.0
ENERGY_RTOL = 1e-6
#: RK4 step for the free motion; the fastest arm mode (J5 with its rotor) is ~10 ms.
FREE_MOTION_STEP_S = 1e-4
#: Central-difference step for the potential-energy gradient, rad or m.
GRADIENT_STEP = 1e-6


def _random_configurations(robot, count, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.position_min, robot.position_max, (count, robot.dof))


@pytest.mark.parametrize("armature", [False, True], ids=["links", "links+rotors"])
@pytest.mark.parametrize("name", ROBOTS)
def test_free_motion_conserves_energy(name, armature):
    robot = load_robot(name)
    arm = ArmModel(robot, armature=armature)
    n = robot.dof
    no_torque = np.zeros(n)

    def f(t, x, u):
        return np.concatenate([x[n:], arm.forward_dynamics(x[:n], x[n:], no_torque)])

    x = np.concatenate([robot.home, np.linspace(0.5, -0.5, n)])
    start = arm.energy(x[:n], x[n:]).total
    drift, peak_kinetic = 0.0, 0.0
    steps = round(FREE_MOTION_S / FREE_MOTION_STEP_S)
    for k in range(steps):
        x = rk4_step(f, k * FREE_MOTION_STEP_S, x, None, FREE_MOTION_STEP_S)
        energy = arm.energy(x[:n], x[n:])
        drift = max(drift, abs(energy.total - start))
        peak_kinetic = max(peak_kinetic, energy.kinetic)
    # Relative to the largest kinetic energy reached: the potential energy's zero is a
    # choice of datum and must not make the check easier.
    assert drift / peak_kinetic < ENERGY_RTOL


def _forward_kinematics(robot, q):
    """Independent homogeneous-transform chain from the description's joint frames."""
    frames, tool = robot.joint_frames()
    pose = np.eye(4)
    poses = []
    for joint, frame, value in zip(robot.joints, frames, q):
        translate = np.eye(4)
        translate[:3, 3] = frame.origin
        axis = np.zeros(3)
        axis["xyz".index(frame.axis[-1])] = -1.0 if frame.axis.startswith("-") else 1.0
        move = np.eye(4)
        if joint.kind == "revolute":
            k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                          [-axis[1], axis[0], 0]])
            move[:3, :3] = np.eye(3) + np.sin(value) * k + (1 - np.cos(value)) * k @ k
        else:
            move[:3, 3] = axis * value
        pose = pose @ translate @ move
        poses.append(pose)
    return poses, poses[-1] @ np.append(tool, 1.0)


def _potential(robot, q):
    poses, _ = _forward_kinematics(robot, q)
    energy = 0.0
    for joint, pose in zip(robot.joints, poses):
        com = pose @ np.append(joint.link.com, 1.0)
        energy += joint.link.mass * robot.gravity * com[2]
    tool_pose = poses[-1].copy()
    _, tool = robot.joint_frames()
    tool_pose[:3, 3] = (poses[-1] @ np.append(tool, 1.0))[:3]
    payload = tool_pose @ np.append(robot.payload.com, 1.0)
    return energy + robot.payload.mass * robot.gravity * payload[2]


@pytest.mark.parametrize("name", ROBOTS)
def test_holding_torques_are_the_gravity_terms(name):
    robot = load_robot(name)
    arm = ArmModel(robot)
    zero = np.zeros(robot.dof)
    for q in _random_configurations(robot, 5, seed=1):
        gravity = arm.gravity(q)
        # Static: the torque that holds the arm still is G(q).
        np.testing.assert_allclose(arm.inverse_dynamics(q, zero, zero), gravity,
                                   rtol=1e-12, atol=1e-12)
        # G = dV/dq from an independent kinematic chain.
        gradient = np.array([
            (_potential(robot, q + GRADIENT_STEP * e) - _potential(robot, q - GRADIENT_STEP * e))
            / (2 * GRADIENT_STEP) for e in np.eye(robot.dof)])
        np.testing.assert_allclose(gravity, gradient, rtol=1e-7, atol=1e-7)
        # The whole plant at rest with the holding currents stays at rest.
        plant = Plant(robot)
        joints = robot.joints
        current = gravity / np.array([j.motor.torque_constant * j.transmission for j in joints])
        voltage = current * np.array([j.motor.armature_resistance for j in joints])
        dx = plant.derivatives(0.0, np.concatenate([current, q, zero]), voltage)
        np.testing.assert_allclose(dx, 0.0, atol=1e-9)


def test_rvm1_joint_conventions():
    robot = load_robot("rvm1")
    arm = ArmModel(robot)
    base, upper, fore = (robot.length(k) for k in ("shoulder_height", "upper_arm", "forearm"))
    tool = robot.tool_length
    deg = np.pi / 180
    cases = {
        # all zero: arm stretched horizontally along +x
        (0, 0, 0, 0, 0): (upper + fore + tool, 0, base),
        # J1 +90: along +y
        (90, 0, 0, 0, 0): (0, upper + fore + tool, base),
        # J2 +90: upper arm (and the rest) straight up
        (0, 90, 0, 0, 0): (0, 0, base + upper + fore + tool),
        # J3 +90: forearm folds down
        (0, 0, 90, 0, 0): (upper, 0, base - fore - tool),
        # J4 +90: hand folds down
        (0, 0, 0, 90, 0): (upper + fore, 0, base - tool),
        # J5 rolls about the tool axis: the tool point does not move
        (0, 0, 0, 0, 90): (upper + fore + tool, 0, base),
    }
    for q_deg, expected in cases.items():
        q = np.array(q_deg) * deg
        np.testing.assert_allclose(arm.tool_position(q), expected, atol=1e-12)
        np.testing.assert_allclose(_forward_kinematics(robot, q)[1][:3], expected, atol=1e-12)
    start_pose = np.array([9, 40, 60, 45, 10]) * deg       # seed 003 step-test start
    assert np.all(robot.position_min <= start_pose) and np.all(start_pose <= robot.position_max)


def _scara_closed_form(robot, q, qd):
    """Seed 001 eqs. 28-37 / seed 002 eqs. 3.49-3.55 with the centres of mass of links 1
    and 2 at half length and links 3, 4 on the quill axis."""
    m1, m2, m3, m4 = (j.link.mass for j in robot.joints)
    i1, i2, i3, i4 = (j.link.inertia[2][2] for j in robot.joints)
    a1, a2 = robot.length("link1"), robot.length("link2")
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    m34 = m3 + m4
    p1 = i1 + i2 + i3 + i4 + (m1 * a1 ** 2 + m2 * (a2 ** 2 + 4 * a1 ** 2)
                              + m34 * (4 * a1 ** 2 + 4 * a2 ** 2)) / 4
    p2 = 2 * (2 * a1 * a2 * m2 + 4 * a1 * a2 * m34) / 4
    p3 = i2 + i3 + i4 + (m2 * a2 ** 2 + 4 * a2 ** 2 * m34) / 4
    p4 = m34
    p5 = i4
    D = np.array([[p1 + p2 * c2, p3 + 0.5 * p2 * c2, 0, -p5],
                  [p3 + 0.5 * p2 * c2, p3, 0, -p5],
                  [0, 0, p4, 0],
                  [-p5, -p5, 0, p5]])
    N = np.array([[-p2 * s2 * qd[1], -0.5 * p2 * s2 * qd[1], 0, 0],
                  [0.5 * p2 * s2 * qd[0], 0, 0, 0],
                  [0, 0, 0, 0],
                  [0, 0, 0, 0]])
    G = np.array([0, 0, -p4 * robot.gravity, 0])
    return D, N @ qd, G


def test_scara_matches_seed_closed_form():
    robot = load_robot("scara")
    assert robot.payload.mass == 0          # the seeds' model has no payload
    arm = ArmModel(robot)
    rng = np.random.default_rng(2)
    for q in _random_configurations(robot, 20, seed=3):
        qd = rng.normal(0.0, 1.0, robot.dof)
        D, H, G = _scara_closed_form(robot, q, qd)
        np.testing.assert_allclose(arm.inertia(q), D, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(arm.coriolis_centrifugal(q, qd), H, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(arm.gravity(q), G, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
def test_rotor_inertia_is_reflected_onto_the_diagonal(name):
    robot = load_robot(name)
    q = robot.home
    reflected = np.array([j.motor.rotor_inertia * j.transmission ** 2 for j in robot.joints])
    with_rotors = ArmModel(robot, armature=True).inertia(q)
    links_only = ArmModel(robot).inertia(q)
    np.testing.assert_allclose(with_rotors - links_only, np.diag(reflected), atol=1e-14)


def test_payload_adds_its_weight_at_the_tool():
    robot = load_robot("rvm1")
    q = np.zeros(robot.dof)          # stretched horizontally: lever = tool x distance
    lever = ArmModel(robot).tool_position(q)[0]
    extra = ArmModel(robot).gravity(q) - ArmModel(robot, payload=False).gravity(q)
    # J2 holds +m g lever (the weight pulls the arm down, J2 positive is up).
    assert extra[1] == pytest.approx(robot.payload.mass * robot.gravity * lever, rel=1e-12)


@pytest.mark.parametrize("armature", (False, True))
@pytest.mark.parametrize("name", ROBOTS)
def test_inverse_dynamics_inverts_the_forward_dynamics(name, armature):
    """With or without the reflected rotor inertia, the torque inverse_dynamics gives for an
    acceleration produces that acceleration (Pinocchio's RNEA counts the armature in some
    releases and not in others)."""
    robot = load_robot(name)
    arm = ArmModel(robot, armature=armature)
    rng = np.random.default_rng(3)
    for q in _random_configurations(robot, 3, seed=2):
        qd, qdd = rng.uniform(-1, 1, robot.dof), rng.uniform(-1, 1, robot.dof)
        tau = arm.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-9,
                                   atol=1e-9)
        np.testing.assert_allclose(tau, arm.inertia(q) @ qdd + arm.coriolis_centrifugal(q, qd)
                                   + arm.gravity(q), rtol=1e-9, atol=1e-9)
