"""Independent-joint PD and PID controllers with torque output (seed 001's baselines).

Each joint is its own loop: ``tau_k = Kp_k e_k + Ki_k integral(e_k) + Kd_k e'_k`` with
``e = q_ref - q`` and ``e' = q'_ref - q'`` from the measured joint speed, so a step in the
reference (whose speed is zero) gives no derivative kick. Nothing of the arm's dynamics
enters: gravity on the vertical axis J3 is fought by the loop gains alone, which is what
separates PD (a steady-state sag ``G / Kp``) from PID (the integral removes it, at the
integrator's pace).

Seed 001 does not mention an anti-windup, a derivative filter or an output limit for its
PID, so this one has none: the integral runs free. Its ``Ki`` values (Table 4) are so small
that the integral's contribution over the paper's 50 s stays far from any actuator limit.
"""

import numpy as np

from . import gains


__all__ = ["PD", "PID"]


class PD:
    """Independent-joint PD: ``tau = Kp e + Kd e'``.

    Parameters
    ----------
    kp : float or array_like
        Position gains, one for every joint or one per joint, >= 0 (N m/rad, N/m).
    kd : float or array_like
        Speed gains, >= 0 (N m s/rad, N s/m).
    dof : int
        Joint count.

    Attributes
    ----------
    output : str
        ``"torque"``.
    kp, kd : numpy.ndarray, shape (dof,)
    """

    output = "torque"

    def __init__(self, kp, kd, *, dof):
        self.dof = dof
        self.kp = gains("kp", kp, dof)
        self.kd = gains("kd", kd, dof)

    def reset(self, t, q, qd):
        """Nothing to clear: a PD has no state."""

    def __call__(self, t, q, qd, reference):
        """Joint torques, shape (dof,)."""
        return self.kp * (reference.q - q) + self.kd * (reference.qd - qd)


class PID(PD):
    """Independent-joint PID: ``tau = Kp e + Ki integral(e) dt + Kd e'``.

    The integral is a rectangle sum over the controller's own call times: each call adds
    ``e (t - t_previous)``, the error measured at that call. No anti-windup (see the module
    notes).

    Parameters
    ----------
    kp, kd : float or array_like
        As :class:`PD`.
    ki : float or array_like
        Integral gains, >= 0 (N m/(rad s), N/(m s)).
    dof : int

    Attributes
    ----------
    ki : numpy.ndarray, shape (dof,)
    integral : numpy.ndarray, shape (dof,)
        The error's integral so far, rad s or m s.
    """

    def __init__(self, kp, ki, kd, *, dof):
        super().__init__(kp, kd, dof=dof)
        self.ki = gains("ki", ki, dof)
        self.integral = np.zeros(dof)
        self._t = 0.0

    def reset(self, t, q, qd):
        """Clear the integral and start its clock at ``t``."""
        self.integral = np.zeros(self.dof)
        self._t = float(t)

    def __call__(self, t, q, qd, reference):
        """Joint torques, shape (dof,); advances the integral to ``t``."""
        error = reference.q - q
        self.integral = self.integral + error * (t - self._t)
        self._t = float(t)
        return self.kp * error + self.ki * self.integral + self.kd * (reference.qd - qd)
