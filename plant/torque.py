"""The arm driven by ideal joint-torque actuators (seeds 001 and 002's assumption).

``D(q) q'' + H(q, q') + G(q) = tau + tau_d(t, q') - tau_f(q')``: the controller's torque
reaches the joint exactly, with no motor, gear or amplifier between. The joint friction
``tau_f`` (the robot file's viscous table and Coulomb term, as in :mod:`plant.kernel`) and
the external disturbance ``tau_d`` (:class:`plant.plant.Disturbance`) are optional, and so
are the payload and the motors' reflected rotor inertia. One fixed RK4 step per
:meth:`TorquePlant.step`, the torque held over the step.
"""

import numpy as np

from . import kernel
from .arm import ArmModel
from .plant import Disturbance, Plant, PlantConfigError, _per_axis


__all__ = ["TorquePlant"]


class TorquePlant:
    """Rigid-body arm of a robot with torque inputs.

    Parameters
    ----------
    robot : description.robot.Robot
    payload : bool
        Attach the description's payload at the tool point.
    friction : bool
        Joint friction from the robot file (off by default: seed 001's model has none).
    disturbance : Disturbance, optional
        External joint torque ``tau_d``; none by default.
    armature : bool
        Add the motors' reflected rotor inertia ``Jm n^2`` to ``D``.
    coulomb_width : float
        Speed over which the Coulomb friction changes sign, joint units/s, > 0.

    Attributes
    ----------
    robot, dof, arm : the robot, its joint count and its :class:`plant.arm.ArmModel`.
    t : float
        Time of the state, s.
    """

    def __init__(self, robot, *, payload=True, friction=False, disturbance=None,
                 armature=False, coulomb_width=1e-3):
        if not coulomb_width > 0:
            raise PlantConfigError(f"coulomb_width must be > 0, got {coulomb_width!r}")
        self.robot = robot
        self.dof = robot.dof
        self.arm = ArmModel(robot, payload=payload, armature=armature)
        # The drive plant's parameter rows hold the friction and disturbance terms; the
        # electrical rows are not used here.
        P = Plant._parameters(robot, friction, disturbance or Disturbance(), coulomb_width)
        P[kernel.MOTOR_VISCOUS] = 0.0           # no motor between torque and joint
        self._P = P
        # Terms that are identically zero are skipped in the RK4 stages: the friction
        # table costs more than the arm dynamics themselves.
        self._frictional = bool(friction)
        self._disturbed = disturbance is not None
        self.reset(robot.home)

    def reset(self, q, qd=None, t=0.0):
        """Set the state: joint positions ``q`` and speeds ``qd`` (zero by default)."""
        self.q = _per_axis("q", q, self.dof)
        self.qd = np.zeros(self.dof) if qd is None else _per_axis("qd", qd, self.dof)
        self.t = float(t)

    def disturbance(self, t, qd):
        """The external torque ``tau_d(t, q')`` of every joint, shape (dof,)."""
        P = self._P
        return (P[kernel.DIST_GAIN] * qd
                + P[kernel.DIST_AMPLITUDE] * np.sin(P[kernel.DIST_FREQUENCY] * t
                                                    + P[kernel.DIST_PHASE])
                + P[kernel.DIST_OFFSET])

    def friction(self, qd):
        """The joint friction torque ``tau_f(q')`` of every joint, shape (dof,)."""
        return np.array([kernel.joint_friction(float(qd[k]), self._P, k)
                         for k in range(self.dof)])

    def accelerations(self, t, q, qd, tau):
        """``q''`` at a state under the torque ``tau``."""
        if self._disturbed:
            tau = tau + self.disturbance(t, qd)
        if self._frictional:
            tau = tau - self.friction(qd)
        return self.arm.forward_dynamics(q, qd, tau)

    def step(self, dt, tau):
        """Advance by ``dt`` s (> 0) with the joint torques ``tau`` held; returns ``q, qd``."""
        if not dt > 0:
            raise PlantConfigError(f"dt must be > 0, got {dt!r}")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.dof,) or not np.isfinite(tau).all():
            tau = _per_axis("tau", tau, self.dof)
        n, t = self.dof, self.t
        y = np.concatenate((self.q, self.qd))

        def f(t, y):
            return np.concatenate((y[n:], self.accelerations(t, y[:n], y[n:], tau)))

        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * (k2 + k3) + k4)
        self.q, self.qd = y[:n], y[n:]
        self.t = t + dt
        return self.q, self.qd
