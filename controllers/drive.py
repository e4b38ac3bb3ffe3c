"""Torque commands on the DC-motor plant: a float torque-to-voltage adaptor.

Seed 001's controllers command joint torque. On the DC-motor plant of :mod:`plant.plant`
a torque is a motor current, ``i = tau / (Kt n)`` (torque constant ``Kt``, transmission
``n``: the gear ratio, or ``2 pi / lead`` rad/m for the ball screw). The adaptor here
turns that current reference into an armature voltage with the armature circuit's
steady-state inverse,

    ``V = R i + Kb n q'``,

resistance drop plus back EMF, clipped to the motor's nominal voltage (the bridge cannot
give more). It neglects the inductance: the current reaches its reference with the
armature time constant ``L / R`` (0.19 ms for the SCARA's motors, a fifth of a 1 ms
controller sample) and not at once. Chosen over a PI current loop because it adds no
state and no gains of its own, so what the DC-motor column shows is the motors (their
voltage limit, back EMF and reflected rotor inertia), not a current-loop design. The
plant's motor and joint friction is not compensated.
"""

import numpy as np

from . import ControllerConfigError


__all__ = ["TorqueToVoltage"]


class TorqueToVoltage:
    """A torque controller driving armature voltages.

    Parameters
    ----------
    controller : controllers.Controller
        A controller whose ``output`` is ``"torque"``.
    robot : description.robot.Robot
        Its joints' motors (``R``, ``Kt``, ``Kb``, nominal voltage) and transmissions.

    Attributes
    ----------
    output : str
        ``"voltage"``.
    controller : controllers.Controller
    torque_per_ampere : numpy.ndarray, shape (dof,)
        ``Kt n``, N m/A (N/A for a screw).
    emf_per_speed : numpy.ndarray, shape (dof,)
        ``Kb n``, V s/rad (V s/m).
    resistance : numpy.ndarray, shape (dof,)
        Armature resistances, ohm.
    limit : numpy.ndarray, shape (dof,)
        Voltage limits (the motors' nominal voltages), V.
    torque : numpy.ndarray, shape (dof,)
        The torque of the last command, before the voltage limit.

    Raises
    ------
    ControllerConfigError
        If ``controller`` does not command torque.
    """

    output = "voltage"

    def __init__(self, controller, robot):
        if controller.output != "torque":
            raise ControllerConfigError(f"controller must command torque, not "
                                        f"{controller.output!r}")
        self.controller = controller
        motors = [joint.motor for joint in robot.joints]
        n = robot.transmissions
        self.torque_per_ampere = np.array([m.torque_constant for m in motors]) * n
        self.emf_per_speed = np.array([m.back_emf_constant for m in motors]) * n
        self.resistance = np.array([m.armature_resistance for m in motors])
        self.limit = np.array([m.nominal_voltage for m in motors])
        self.torque = np.zeros(robot.dof)

    def reset(self, t, q, qd):
        """Reset the torque controller."""
        self.controller.reset(t, q, qd)

    def voltage(self, tau, qd):
        """Armature voltages for the joint torques ``tau`` at the joint speeds ``qd``."""
        current = tau / self.torque_per_ampere
        return np.clip(self.resistance * current + self.emf_per_speed * qd,
                       -self.limit, self.limit)

    def __call__(self, t, q, qd, reference):
        """Armature voltages, shape (dof,)."""
        self.torque = self.controller(t, q, qd, reference)
        return self.voltage(self.torque, qd)
