"""The compiled articulated-body algorithm against Pinocchio's, and the plant's two ways
of stepping the arm against each other."""

import numpy as np
import pinocchio as pin
import pytest

from description.robot import load_robot
from plant import articulated
from plant.arm import build_model
from plant.articulated import (ChainError, chain_constants, chain_scratch,
                               forward_dynamics)
from plant.plant import Plant, PlantConfigError

ROBOTS = ("rvm1", "scara")

pytestmark = pytest.mark.skipif(not articulated.COMPILED, reason="numba is not installed")


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("payload", [True, False])
def test_forward_dynamics_is_pinocchios_aba(name, payload):
    model = build_model(load_robot(name), payload=payload, armature=True)
    data = model.createData()
    constants, scratch = chain_constants(model), chain_scratch(model.nv)
    qdd = np.zeros(model.nv)
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(-3.0, 3.0, model.nv)
        qd = rng.uniform(-4.0, 4.0, model.nv)
        tau = rng.uniform(-30.0, 30.0, model.nv)
        expected = pin.aba(model, data, q, qd, tau)
        got = forward_dynamics(q, qd, tau, constants, scratch, qdd)
        np.testing.assert_allclose(got, expected, rtol=1e-11, atol=1e-11)
    # The accelerations are not trivially small: the check has something to compare.
    assert np.max(np.abs(expected)) > 1.0


def test_gravity_alone_pulls_the_arm_down():
    """At rest with no torque the shoulder of the RV-M1 accelerates under gravity, with
    the sign Pinocchio gives; without gravity nothing moves."""
    model = build_model(load_robot("rvm1"), armature=True)
    data = model.createData()
    q = np.array([0.0, 0.7, 0.5, 0.2, 0.0])
    zero = np.zeros(model.nv)
    got = forward_dynamics(q, zero, zero, chain_constants(model), chain_scratch(model.nv),
                           np.zeros(model.nv))
    expected = pin.aba(model, data, q, zero, zero)
    assert abs(expected[1]) > 1.0
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    model.gravity.linear[:] = 0.0
    still = forward_dynamics(q, zero, zero, chain_constants(model), chain_scratch(model.nv),
                             np.zeros(model.nv))
    np.testing.assert_array_equal(still, zero)


def test_chain_constants_refuses_what_it_does_not_compute():
    model = pin.Model()
    joint = model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    model.appendBodyToJoint(joint, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(ChainError, match="4 configuration and 3 velocity variables: only one-variable joints"):
        chain_constants(model)

    model = pin.Model()
    turned = pin.SE3(pin.utils.rotate("z", 0.3), np.zeros(3))
    joint = model.addJoint(0, pin.JointModelRX(), turned, "turned")
    model.appendBodyToJoint(joint, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(ChainError, match="joint 'turned': its placement turns the frame"):
        chain_constants(model)

    model = pin.Model()
    first = model.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "first")
    model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "branch")
    model.appendBodyToJoint(first, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(ChainError, match="joint 'branch': its parent is joint 0, not 1"):
        chain_constants(model)


@pytest.mark.parametrize("name", ROBOTS)
def test_the_plant_steps_alike_on_either_arm_dynamics(name):
    """One second of 10 us steps under a varying voltage: the compiled step and the one
    calling Pinocchio between the stages stay together to rounding."""
    robot = load_robot(name)
    compiled = Plant(robot, arm_dynamics="compiled")
    called = Plant(robot, arm_dynamics="pinocchio")
    assert (compiled.arm_dynamics, called.arm_dynamics) == ("compiled", "pinocchio")
    for plant in (compiled, called):
        plant.reset(robot.home, qd=np.full(robot.dof, 0.3))
    for k in range(100_000):
        v = 6.0 * np.sin(2 * np.pi * np.arange(1, robot.dof + 1) * k * 1e-5)
        a, b = compiled.step(1e-5, v), called.step(1e-5, v)
    scale = np.max(np.abs(b.x))
    assert np.max(np.abs(a.x - b.x)) <= 1e-12 * scale
    # The arm did move: a real trajectory was compared.
    assert np.max(np.abs(b.q - robot.home)) > 0.01
    assert a.t == b.t


def test_arm_dynamics_is_checked():
    robot = load_robot("rvm1")
    with pytest.raises(PlantConfigError,
                       match=r"arm_dynamics must be 'compiled' or 'pinocchio', got 'fast'"):
        Plant(robot, arm_dynamics="fast")
    assert Plant(robot).arm_dynamics == "compiled"


def test_without_numba_the_plant_keeps_pinocchio(monkeypatch):
    robot = load_robot("scara")
    monkeypatch.setattr(articulated, "COMPILED", False)
    assert Plant(robot).arm_dynamics == "pinocchio"
    with pytest.raises(PlantConfigError, match=r"arm_dynamics 'compiled' needs numba, which "
                                               r"is not installed; use 'pinocchio'"):
        Plant(robot, arm_dynamics="compiled")
