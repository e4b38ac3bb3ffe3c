"""A single permanent-magnet DC motor with its shaft load (seed 000, eqs. 9-12).

State ``x = [i_a, theta_m, omega_m]`` (A, rad, rad/s), input ``u = [Va, tau_load]``
(V, and N m on the motor shaft)::

    La di/dt      = Va - Ra i - Kb omega_m
    d theta_m/dt  = omega_m
    Jm d omega/dt = Kt i - fm omega_m - tau_load

The armature equation is the one the integrated plant uses (:func:`plant.kernel.current_rate`);
there the shaft side is coupled to the arm through the gear instead.
"""

from dataclasses import dataclass

import numpy as np

from .kernel import current_rate


__all__ = ["MotorSteadyState", "MotorTimeConstants", "derivatives", "steady_state",
           "time_constants"]


@dataclass(frozen=True)
class MotorSteadyState:
    """Equilibrium of a motor at constant voltage and load.

    Attributes
    ----------
    current : float
        A.
    speed : float
        rad/s.
    """

    current: float
    speed: float


@dataclass(frozen=True)
class MotorTimeConstants:
    """Time constants of the coupled motor, s.

    Attributes
    ----------
    fast, slow : float
        ``-1 / lambda`` of the two eigenvalues of the (linear) motor model; they tend to
        ``La / Ra`` and ``Jm / fm`` when the electromechanical coupling ``Kt Kb`` vanishes.
    """

    fast: float
    slow: float


def derivatives(t, x, u, motor):
    """``dx/dt`` of one motor.

    Parameters
    ----------
    t : float
        s (unused: the motor is time invariant).
    x : array_like, shape (3,)
        ``[i_a, theta_m, omega_m]``.
    u : array_like, shape (2,)
        ``[Va, tau_load]``.
    motor : description.robot.Motor

    Returns
    -------
    numpy.ndarray, shape (3,)
    """
    current, _, speed = x
    voltage, load = u
    di = current_rate(float(voltage), float(current), motor.back_emf_constant * speed,
                      motor.armature_resistance, 1.0 / motor.armature_inductance)
    domega = (motor.torque_constant * current - motor.viscous_friction * speed - load) \
        / motor.rotor_inertia
    return np.array([di, speed, domega])


def steady_state(motor, voltage, load=0.0):
    """Current and speed where ``di/dt = d omega/dt = 0``.

    Parameters
    ----------
    motor : description.robot.Motor
    voltage : float
        V.
    load : float
        Shaft load torque, N m.
    """
    Ra, Kb, Kt, fm = (motor.armature_resistance, motor.back_emf_constant,
                      motor.torque_constant, motor.viscous_friction)
    current, speed = np.linalg.solve([[Ra, Kb], [Kt, -fm]], [voltage, load])
    return MotorSteadyState(current=float(current), speed=float(speed))


def time_constants(motor):
    """Time constants of the linear electrical-mechanical system, :class:`MotorTimeConstants`."""
    a = np.array([[-motor.armature_resistance / motor.armature_inductance,
                   -motor.back_emf_constant / motor.armature_inductance],
                  [motor.torque_constant / motor.rotor_inertia,
                   -motor.viscous_friction / motor.rotor_inertia]])
    lam = np.linalg.eigvals(a)
    tau = np.sort(-1.0 / lam.real)
    return MotorTimeConstants(fast=float(tau[0]), slow=float(tau[1]))
