"""Float controllers of the SCARA seeds: the papers' algorithms, not the IC's.

Seed 001's computed-torque, PD and PID controllers and seed 002's disturbance observer and
adaptive Kalman filter run in float64 on the plant of :mod:`plant`, beside the IC's
fixed-point cascade (whose float twin is :mod:`reference.float_controller`). Every
controller here has one interface, :class:`Controller`: joint state and reference in, an
actuator command out (joint torques for the ideal torque actuator of
:class:`plant.torque.TorquePlant`, or armature voltages for the DC-motor plant).

Layer: imports :mod:`description`, :mod:`reference` and :mod:`plant` (a computed-torque law
carries its own model of the arm); :mod:`cosim.lab` runs the studies.
"""

from typing import NamedTuple, Protocol

import numpy as np


__all__ = ["Controller", "Reference", "OUTPUTS"]

#: What a controller's command is: joint torques (N m, N) or armature voltages (V).
OUTPUTS = ("torque", "voltage")


class Reference(NamedTuple):
    """The desired joint trajectory at one instant: position, speed and acceleration, each
    shape (dof,), joint units (rad or m, per s, per s^2)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class Controller(Protocol):
    """A float controller.

    Attributes
    ----------
    output : str
        One of :data:`OUTPUTS`.
    """

    output: str

    def reset(self, t, q, qd):
        """Start at time ``t`` (s) from the joint state ``q, qd``: clear integrators and
        observer states."""

    def __call__(self, t, q, qd, reference):
        """The command at time ``t`` from the measured ``q, qd`` and a :class:`Reference`:
        a numpy array of shape (dof,)."""
