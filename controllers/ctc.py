"""The PD computed-torque controller of seed 001 (its eq. 44, "PD-CTC").

``tau = D(q) (q''_ref + Kd e' + Kp e) + H(q, q') + G(q)``, with ``e = q_ref - q``: the
controller's own model of the arm cancels the inertia, Coriolis/centrifugal and gravity
terms, so that with an exact model each joint's error obeys the linear, decoupled
``e'' + Kd e' + Kp e = 0`` (seed 001, eq. 47; critically damped for ``Kd = 2 sqrt(Kp)``,
its eq. 48). The model is a :class:`plant.arm.ArmModel` the caller builds: from the same
robot description as the plant for an exact model, from another one (other masses, no
payload, no rotor inertia) to study a mismatch. Seed 001 writes ``N(q, q')`` for ``H``
and folds ``G`` in with it.
"""

import numpy as np

from . import gains


__all__ = ["ComputedTorque"]


class ComputedTorque:
    """PD computed-torque control on a model of the arm.

    Parameters
    ----------
    model : plant.arm.ArmModel
        The controller's model of the arm (its inertia, Coriolis/centrifugal and gravity
        terms are what the law cancels).
    kp : float or array_like
        Position gains of the error dynamics, one for every joint or one per joint, > 0
        (1/s^2).
    kd : float or array_like
        Speed gains, >= 0 (1/s).

    Attributes
    ----------
    output : str
        ``"torque"``.
    model : plant.arm.ArmModel
    kp, kd : numpy.ndarray, shape (dof,)

    Notes
    -----
    The law is evaluated as one inverse-dynamics pass (Pinocchio's RNEA, plus the model's
    rotor inertia if it has one) at the commanded acceleration ``q''_ref + Kd e' + Kp e``:
    that is ``D v + H + G`` without forming ``D``.
    """

    output = "torque"

    def __init__(self, model, kp, kd):
        self.model = model
        self.dof = model.dof
        self.kp = gains("kp", kp, self.dof, positive=True)
        self.kd = gains("kd", kd, self.dof)

    def reset(self, t, q, qd):
        """Nothing to clear: the law has no state."""

    def acceleration(self, q, qd, reference):
        """The commanded joint acceleration ``q''_ref + Kd e' + Kp e``, shape (dof,)."""
        return (reference.qdd + self.kd * (reference.qd - qd)
                + self.kp * (reference.q - q))

    def __call__(self, t, q, qd, reference):
        """Joint torques, shape (dof,)."""
        return self.model.inverse_dynamics(q, qd, self.acceleration(q, qd, reference))
