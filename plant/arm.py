"""Rigid-body dynamics of the arm, on Pinocchio.

``D(q) q'' + H(q, q') + G(q) = tau`` (seed 000, eq. 8), joint side, for any robot of
:mod:`description.robot`: the joint frames come from :meth:`Robot.joint_frames`, the
link inertias and the payload (at the tool point) from the description. The motors'
rotor inertia reflected through the gear, ``Jm n^2``, can be added to the diagonal of
``D`` (Pinocchio's *armature*), which is how the drive model couples motor and arm.
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


__all__ = ["ArmEnergy", "ArmModel", "build_model"]

_REVOLUTE = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}
_PRISMATIC = {"x": pin.JointModelPX, "y": pin.JointModelPY, "z": pin.JointModelPZ}


def _joint_model(kind, axis):
    sign = -1.0 if axis.startswith("-") else 1.0
    name = axis.lstrip("-")
    if sign > 0:
        return (_REVOLUTE if kind == "revolute" else _PRISMATIC)[name]()
    direction = np.zeros(3)
    direction["xyz".index(name)] = sign
    if kind == "revolute":
        return pin.JointModelRevoluteUnaligned(direction)
    return pin.JointModelPrismaticUnaligned(direction)


def _inertia(inertial):
    return pin.Inertia(inertial.mass, np.array(inertial.com), np.array(inertial.inertia))


def build_model(robot, *, payload=True, armature=False):
    """Pinocchio model of a robot description.

    Parameters
    ----------
    robot : description.robot.Robot
    payload : bool
        Attach ``robot.payload`` at the tool point.
    armature : bool
        Add each motor's reflected rotor inertia ``Jm * transmission^2`` to the diagonal of
        the joint-space inertia matrix.

    Returns
    -------
    pinocchio.Model
        With a frame named ``"tool"`` at the tool point and gravity along base -z.
    """
    model = pin.Model()
    model.name = robot.name
    frames, tool = robot.joint_frames()
    parent = 0
    for joint, frame in zip(robot.joints, frames):
        placement = pin.SE3(np.eye(3), np.array(frame.origin))
        parent = model.addJoint(parent, _joint_model(joint.kind, frame.axis), placement,
                                joint.name)
        model.appendBodyToJoint(parent, _inertia(joint.link), pin.SE3.Identity())
    tool_placement = pin.SE3(np.eye(3), np.array(tool))
    if payload:
        model.appendBodyToJoint(parent, _inertia(robot.payload), tool_placement)
    model.addFrame(pin.Frame("tool", parent, tool_placement, pin.FrameType.OP_FRAME))
    model.gravity.linear[:] = (0.0, 0.0, -robot.gravity)
    if armature:
        model.armature[:] = [j.motor.rotor_inertia * j.transmission ** 2
                             for j in robot.joints]
    return model


@dataclass(frozen=True)
class ArmEnergy:
    """Mechanical energy of the arm, J.

    Attributes
    ----------
    kinetic : float
        Links, payload and (when modelled) reflected rotor inertia.
    potential : float
        Gravity, zero with every body at the base origin's height.
    """

    kinetic: float
    potential: float

    @property
    def total(self):
        return self.kinetic + self.potential


class ArmModel:
    """Joint-space dynamics terms of a robot.

    Parameters
    ----------
    robot : description.robot.Robot
    payload : bool
        Include the payload at the tool point.
    armature : bool
        Include the reflected rotor inertia ``Jm n^2`` in :meth:`inertia`,
        :meth:`forward_dynamics` and :meth:`energy`.

    Attributes
    ----------
    model : pinocchio.Model
    data : pinocchio.Data
    dof : int
    """

    def __init__(self, robot, *, payload=True, armature=False):
        self.robot = robot
        self.model = build_model(robot, payload=payload, armature=armature)
        self.data = self.model.createData()
        self.dof = robot.dof
        self._tool = self.model.getFrameId("tool")
        # Pinocchio's RNEA counts the armature in some releases (4.1 does) and not in
        # others; its ABA (the plant's forward dynamics) does. Probe once whether the
        # reflected rotor inertia must be added for inverse_dynamics to invert it.
        q0, zero = pin.neutral(self.model), np.zeros(self.model.nv)
        unit = np.ones(self.model.nv)
        tau = pin.rnea(self.model, self.data, q0, zero, unit).copy()
        inverts = np.allclose(pin.aba(self.model, self.data, q0, zero, tau), unit)
        self._rnea_armature = np.zeros(self.model.nv) if inverts \
            else self.model.armature.copy()

    def inertia(self, q):
        """``D(q)``, shape (dof, dof), kg m^2 / kg, symmetric."""
        upper = pin.crba(self.model, self.data, np.asarray(q, dtype=float))
        return np.triu(upper) + np.triu(upper, 1).T

    def coriolis_centrifugal(self, q, qd):
        """``H(q, q') = C(q, q') q'``, shape (dof,), N m / N."""
        q = np.asarray(q, dtype=float)
        return pin.nonLinearEffects(self.model, self.data, q, np.asarray(qd, dtype=float)) \
            - self.gravity(q)

    def coriolis_matrix(self, q, qd):
        """``C(q, q')`` with ``H = C q'`` and ``D' = C + C^T`` (Christoffel symbols), shape
        (dof, dof): the generalised-momentum derivative ``p' = tau + C^T q' - G`` needs it."""
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, dtype=float),
                                         np.asarray(qd, dtype=float)).copy()

    def gravity(self, q):
        """``G(q)``: the holding torques, shape (dof,), N m / N."""
        return pin.computeGeneralizedGravity(self.model, self.data,
                                             np.asarray(q, dtype=float)).copy()

    def inverse_dynamics(self, q, qd, qdd):
        """``D q'' + H + G``, shape (dof,)."""
        qdd = np.asarray(qdd, dtype=float)
        return pin.rnea(self.model, self.data, np.asarray(q, dtype=float),
                        np.asarray(qd, dtype=float), qdd).copy() + self._rnea_armature * qdd

    def forward_dynamics(self, q, qd, tau):
        """``q'' = D^-1 (tau - H - G)`` (articulated-body algorithm), shape (dof,)."""
        return pin.aba(self.model, self.data, np.asarray(q, dtype=float),
                       np.asarray(qd, dtype=float), np.asarray(tau, dtype=float)).copy()

    def energy(self, q, qd):
        """Kinetic and potential energy, :class:`ArmEnergy`."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        # 1/2 q'^T D q' with the armature in D (crba adds it to the diagonal).
        kinetic = 0.5 * float(qd @ self.inertia(q) @ qd)
        potential = pin.computePotentialEnergy(self.model, self.data, q)
        return ArmEnergy(kinetic=float(kinetic), potential=float(potential))

    def tool_position(self, q):
        """Tool point in the base frame, shape (3,), m."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self._tool].translation.copy()
