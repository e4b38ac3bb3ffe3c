"""Float controllers of the SCARA seeds: the papers' algorithms, not the IC's.

Seed 000's PI position / speed / current cascade with its PWM drive, seed 001's
computed-torque, PD and PID controllers and seed 002's disturbance observer and adaptive
Kalman filter run in float64 on the plant of :mod:`plant`, beside the IC's
fixed-point cascade (whose float twin is :mod:`reference.float_controller`). Every
controller here has one interface, :class:`Controller`: joint state and reference in, an
actuator command out (joint torques for the ideal torque actuator of
:class:`plant.torque.TorquePlant`, or armature voltages for the DC-motor plant).

Layer: imports :mod:`description`, :mod:`reference` and :mod:`plant` (a computed-torque law
carries its own model of the arm); :mod:`cosim.lab` runs the studies.
"""

from typing import NamedTuple, Protocol

import numpy as np

from description.errors import ConfigError


__all__ = ["Controller", "ControllerConfigError", "Reference", "OUTPUTS", "gains"]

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


class ControllerConfigError(ConfigError):
    """A controller parameter is out of range; the message names it."""


def gains(name, value, dof, *, positive=False):
    """A gain per joint: ``value`` as a float array of shape (dof,).

    Parameters
    ----------
    name : str
        The gain's name, as the errors say it (``"kp"``).
    value : float or array_like
        One gain for every joint, or one per joint.
    dof : int
    positive : bool
        Require every gain > 0 (else >= 0).

    Raises
    ------
    ControllerConfigError
        If ``value`` has the wrong size, is not finite, or is out of range.
    """
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(dof, float(array))
    if array.shape != (dof,):
        raise ControllerConfigError(f"{name} must be a number or have {dof} elements, "
                                    f"got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ControllerConfigError(f"{name} must be finite, got {value!r}")
    if positive and not np.all(array > 0):
        raise ControllerConfigError(f"{name} must be > 0, got {value!r}")
    if not np.all(array >= 0):
        raise ControllerConfigError(f"{name} must be >= 0, got {value!r}")
    return array
