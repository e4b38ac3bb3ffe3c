"""Seed 002's baseline: the PD inverse-dynamics (computed-torque) controller.

The thesis (sec. 3.6, eqs. 3.65-3.68, and Fig. 3.11) drives the SCARA with
``tau = D(q) a + H(q, q') + G(q)``, ``a = q''_ref + Kd (q'_ref - q') + Kp (q_ref - q)``,
``Kp = Kd = 100 I``. With a perfect model and no disturbance the loop is the linear
``e'' + Kd e' + Kp e = 0`` for every joint; a disturbance ``tau_d`` leaves
``e'' + Kd e' + Kp e = -D^-1 tau_d``, which :mod:`controllers.dob` removes.
"""

import numpy as np

from plant.arm import ArmModel


__all__ = ["PDInverseDynamics"]


def _gains(name, value, dof):
    gains = np.broadcast_to(np.asarray(value, dtype=float), (dof,)).copy()
    if not (np.isfinite(gains).all() and (gains > 0).all()):
        raise ValueError(f"{name} must be positive finite gains, one per joint or one for "
                         f"all, not {value!r}")
    return gains


class PDInverseDynamics:
    """PD inverse-dynamics controller with its own model of the arm.

    Parameters
    ----------
    robot : description.robot.Robot
        The arm the controller's model is built from.
    kp, kd : float or array_like, shape (dof,)
        Position (1/s^2) and speed (1/s) gains of the outer loop, > 0.
    payload : bool
        Whether the model carries the description's payload.

    Attributes
    ----------
    output : str
        ``"torque"``.
    arm : plant.arm.ArmModel
        The controller's model: ``D``, ``H``, ``G``.
    kp, kd : numpy.ndarray, shape (dof,)
    """

    output = "torque"

    def __init__(self, robot, *, kp=100.0, kd=100.0, payload=True):
        self.arm = ArmModel(robot, payload=payload)
        self.kp = _gains("kp", kp, robot.dof)
        self.kd = _gains("kd", kd, robot.dof)

    def reset(self, t, q, qd):
        """Nothing to clear: the law has no state."""

    def acceleration(self, q, qd, reference):
        """The outer loop's joint acceleration ``a``, shape (dof,), joint units/s^2."""
        return (reference.qdd + self.kd * (reference.qd - qd)
                + self.kp * (reference.q - q))

    def torque(self, q, qd, acceleration):
        """``D(q) a + H(q, q') + G(q)``, shape (dof,), N m or N."""
        return self.arm.inverse_dynamics(q, qd, acceleration)

    def __call__(self, t, q, qd, reference):
        return self.torque(q, qd, self.acceleration(q, qd, reference))
