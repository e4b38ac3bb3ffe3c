"""The ideal-torque arm: gravity compensation holds it, and with no friction or input it
conserves its mechanical energy to RK4's error."""

import numpy as np
import pytest

from description.robot import load_robot
from plant.plant import Disturbance, PlantConfigError
from plant.torque import TorquePlant


@pytest.fixture(scope="module")
def scara():
    return load_robot("scara")


def test_the_holding_torque_holds_the_arm(scara):
    plant = TorquePlant(scara)
    hold = plant.arm.gravity(plant.q)
    assert hold[2] == pytest.approx(-scara.gravity * sum(
        j.link.mass for j in scara.joints[2:]))
    for _ in range(200):
        plant.step(1e-3, hold)
    assert np.allclose(plant.q, scara.home, atol=1e-12)
    assert np.allclose(plant.qd, 0.0, atol=1e-12)


def test_a_free_arm_keeps_its_energy(scara):
    plant = TorquePlant(scara)
    plant.reset(scara.home, qd=[1.0, -2.0, 0.0, 3.0])
    before = plant.arm.energy(plant.q, plant.qd).total
    for _ in range(500):
        plant.step(1e-3, np.zeros(4))
    # J3 (its axis points down) falls under gravity with no holding force.
    after = plant.arm.energy(plant.q, plant.qd).total
    assert after == pytest.approx(before, rel=1e-8, abs=1e-9)
    assert plant.qd[2] == pytest.approx(scara.gravity * 0.5, rel=1e-9)


def test_the_disturbance_is_the_documented_torque(scara):
    plant = TorquePlant(scara, disturbance=Disturbance(gain=0.5, amplitude=0.1,
                                                       frequency=1.0))
    qd = np.array([1.0, 2.0, 0.0, -1.0])
    assert np.allclose(plant.disturbance(2.0, qd), 0.5 * qd + 0.1 * np.sin(2.0))


def test_friction_opposes_motion_and_bad_steps_are_refused(scara):
    plant = TorquePlant(scara, friction=True)
    assert np.all(plant.friction(np.array([0.5, 0.5, 0.1, 1.0])) > 0)
    assert np.all(plant.friction(np.array([-0.5, -0.5, -0.1, -1.0])) < 0)
    with pytest.raises(PlantConfigError, match="dt must be > 0"):
        plant.step(0.0, np.zeros(4))
    with pytest.raises(PlantConfigError, match="tau must be"):
        plant.step(1e-3, np.zeros(3))
