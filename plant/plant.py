"""The integrated plant: DC motors, gears, friction and arm dynamics of every axis.

Seed 000's integrated model: each axis's armature circuit and motor are coupled to the
manipulator dynamics through the gear (ideal, or scaled by the joint's
``gear_efficiency``; no backlash), the rotor inertia reflected as ``Jm n^2`` onto the
joint-space inertia, the joint friction (speed-dependent viscous table, Lagrange
interpolated, plus Coulomb) and an external disturbance torque. The state is joint side,
``x = [i_a (n), q (n), q' (n)]`` (see :mod:`plant.kernel`); motor angles are ``n q``.

:meth:`Plant.step` advances it by one fixed RK4 step with the bridge voltages held
constant over the step (the co-simulation quantum); :meth:`Plant.derivatives` is the same
model as ``dx = f(t, x, u)`` for the adaptive reference integrator.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from description.errors import ConfigError

from . import articulated, kernel
from .arm import build_model
from .encoder import Encoder
from .inverter import HBridge, _bad_bridge, bridge_voltages, state_count_array


__all__ = ["Disturbance", "PlantState", "QuantumResult", "Plant", "PlantConfigError"]


class PlantConfigError(ConfigError):
    """A plant option is out of range; the message names it."""


def _per_axis(name, value, dof):
    array = np.broadcast_to(np.asarray(value, dtype=float), (dof,)) \
        if np.ndim(value) == 0 else np.asarray(value, dtype=float)
    if array.shape != (dof,):
        raise PlantConfigError(f"{name} must be a scalar or have {dof} elements, "
                               f"got shape {np.shape(value)}")
    if not np.all(np.isfinite(array)):
        raise PlantConfigError(f"{name} must be finite, got {value!r}")
    return array.copy()


@dataclass(frozen=True)
class Disturbance:
    """External joint torque ``tau_d = gain q' + amplitude sin(frequency t + phase) + offset``.

    Seed 002's two experiments are ``Disturbance(gain=0.5)`` and
    ``Disturbance(amplitude=0.1, frequency=1.0)``. Each field is a scalar (all joints) or
    one value per joint, joint units (N m or N; N m s/rad or N s/m for ``gain``).

    Attributes
    ----------
    gain, amplitude, frequency, phase, offset : float or array_like
        ``frequency`` in rad/s, ``phase`` in rad.
    """

    gain: object = 0.0
    amplitude: object = 0.0
    frequency: object = 0.0
    phase: object = 0.0
    offset: object = 0.0


class PlantState(NamedTuple):
    """Plant state at time ``t`` (a named tuple: cheap to make once per quantum).

    Attributes
    ----------
    t : float
        s.
    x : numpy.ndarray, shape (3 n,)
        ``[i_a, q, q']``.
    transmissions : numpy.ndarray, shape (n,)
        Motor rad per joint unit, to express :attr:`theta_m` and :attr:`omega_m`.
    """

    t: float
    x: np.ndarray
    transmissions: np.ndarray

    @property
    def current(self):
        """Armature currents, A, shape (n,)."""
        return self.x[:self.transmissions.size]

    @property
    def q(self):
        """Joint positions, rad or m."""
        n = self.transmissions.size
        return self.x[n:2 * n]

    @property
    def qd(self):
        """Joint speeds, rad/s or m/s."""
        return self.x[2 * self.transmissions.size:]

    @property
    def theta_m(self):
        """Motor shaft angles, rad."""
        return self.q * self.transmissions

    @property
    def omega_m(self):
        """Motor shaft speeds, rad/s."""
        return self.qd * self.transmissions


@dataclass(frozen=True)
class QuantumResult:
    """What the co-simulation reads back after one quantum.

    Attributes
    ----------
    state : PlantState
        At the end of the quantum.
    v_bridge : numpy.ndarray, shape (n,)
        Average bridge voltage applied over the quantum, V.
    edges : tuple of plant.encoder.EncoderEdges
        Encoder edges of every axis inside the quantum.
    """

    state: PlantState
    v_bridge: np.ndarray
    edges: tuple


class Plant:
    """Motors, gears, friction and arm of a robot, stepped with fixed-step RK4.

    Parameters
    ----------
    robot : description.robot.Robot
    payload : bool
        Attach the description's payload at the tool point.
    friction : bool
        Model the joint friction (viscous table and Coulomb) and the motors' viscous
        friction; off gives the frictionless model used for energy checks.
    disturbance : Disturbance, optional
        External joint torque; none by default.
    coulomb_width : float
        Speed over which the Coulomb friction changes sign, joint units/s:
        ``Fc tanh(q' / coulomb_width)`` keeps the model smooth for RK4 and the
        adaptive reference. Must be > 0.
    dc_link_voltage : float, optional
        DC-link voltage of every axis's H bridge, V; the motors' nominal voltage when
        not given. Used by :meth:`step_counts`.
    arm_dynamics : {"compiled", "pinocchio"}, optional
        What gives the arm's accelerations in :meth:`step`: ``"compiled"``, the
        articulated-body algorithm of :mod:`plant.articulated` in the same compiled call
        as the drive's RK4 stages (one call a step; the default where numba is
        installed), or ``"pinocchio"``, ``pinocchio.aba`` called between the stages (the
        default without numba). The two agree to rounding; :meth:`derivatives` always uses
        Pinocchio.

    Attributes
    ----------
    robot : Robot
    dof : int
    model : pinocchio.Model
        Arm with reflected rotor inertia as armature.
    encoders : tuple of plant.encoder.Encoder
    bridges : tuple of plant.inverter.HBridge
    dc_link : numpy.ndarray, shape (dof,)
        The DC-link voltage of every axis's bridge, V, as :meth:`step_counts` and
        :meth:`step_quantum` apply it (the bridges' at construction; scale it in place for
        a sag of the supply).
    quantum_voltages : numpy.ndarray, shape (dof,)
        The bridge voltages of the last :meth:`step_quantum`, V (filled in place).
    quantum_theta : numpy.ndarray, shape (2, dof)
        The motor angles at the start and at the end of the last :meth:`step_quantum`,
        rad (filled in place).
    """

    def __init__(self, robot, *, payload=True, friction=True, disturbance=None,
                 coulomb_width=1e-3, dc_link_voltage=None, arm_dynamics=None):
        if not coulomb_width > 0:
            raise PlantConfigError(f"coulomb_width must be > 0, got {coulomb_width!r}")
        if arm_dynamics is None:
            arm_dynamics = "compiled" if articulated.COMPILED else "pinocchio"
        if arm_dynamics not in ("compiled", "pinocchio"):
            raise PlantConfigError(f"arm_dynamics must be 'compiled' or 'pinocchio', "
                                   f"got {arm_dynamics!r}")
        if arm_dynamics == "compiled" and not articulated.COMPILED:
            raise PlantConfigError("arm_dynamics 'compiled' needs numba, which is not "
                                   "installed; use 'pinocchio'")
        self.robot = robot
        self.dof = n = robot.dof
        self.model = build_model(robot, payload=payload, armature=True)
        self.data = self.model.createData()
        self.arm_dynamics = arm_dynamics
        self._chain = ((articulated.chain_constants(self.model),
                        articulated.chain_scratch(n)) if arm_dynamics == "compiled" else None)
        self.transmissions = robot.transmissions
        self.encoders = tuple(Encoder(j.encoder_counts_per_rev) for j in robot.joints)
        self.bridges = tuple(
            HBridge(dc_link_voltage if dc_link_voltage is not None else j.motor.nominal_voltage)
            for j in robot.joints)
        # The constants of step_quantum (DC links, transmissions, encoder scales) and what it
        # fills in place at every call (voltages, motor angles at the start and the end).
        self._quantum_constants = np.array([
            [b.dc_link_voltage for b in self.bridges],
            np.asarray(self.transmissions, dtype=float),
            [e.counts_per_rev / (2 * np.pi) for e in self.encoders]])
        self.dc_link = self._quantum_constants[0]
        self._quantum = np.zeros((3, n))
        self.quantum_voltages = self._quantum[0]
        self.quantum_theta = self._quantum[1:]
        self.P = self._parameters(robot, friction, disturbance or Disturbance(), coulomb_width)

        self._work = np.zeros((kernel.WORK_ROWS, 3 * n))
        self._x = self._work[0].view()
        self._x.flags.writeable = False
        self._stage_q = self._work[kernel.STAGE_STATE_ROW, n:2 * n]
        self._stage_qd = self._work[kernel.STAGE_STATE_ROW, 2 * n:]
        self._voltage = self._work[kernel.IO_ROW, :n]
        self._tau = self._work[kernel.IO_ROW, n:2 * n]
        self._no_qdd = np.zeros(n)
        self._dx_tau = np.zeros(n)
        self.reset(robot.home)

    @staticmethod
    def _parameters(robot, friction, disturbance, coulomb_width):
        n = robot.dof
        joints = robot.joints
        tr = robot.transmissions
        order = max(len(j.viscous_friction.speeds) for j in joints)
        P = np.zeros((kernel.FIRST_COEFFICIENT_ROW + order, n))
        P[kernel.RESISTANCE] = [j.motor.armature_resistance for j in joints]
        P[kernel.INV_INDUCTANCE] = [1.0 / j.motor.armature_inductance for j in joints]
        P[kernel.EMF] = [j.motor.back_emf_constant for j in joints] * tr
        # The gear's efficiency scales the torque it passes on (1 = ideal).
        P[kernel.TORQUE] = [j.motor.torque_constant * j.gear_efficiency for j in joints] * tr
        P[kernel.INV_COULOMB_WIDTH] = 1.0 / coulomb_width
        P[kernel.SPEED_MIN] = [j.viscous_friction.speeds[0] for j in joints]
        P[kernel.SPEED_MAX] = [j.viscous_friction.speeds[-1] for j in joints]
        if friction:
            P[kernel.MOTOR_VISCOUS] = [j.motor.viscous_friction for j in joints] * tr ** 2
            P[kernel.COULOMB] = [j.coulomb_friction for j in joints]
            for k, joint in enumerate(joints):
                coefficients = joint.viscous_friction.polynomial
                P[kernel.FIRST_COEFFICIENT_ROW:
                  kernel.FIRST_COEFFICIENT_ROW + len(coefficients), k] = coefficients
        P[kernel.DIST_GAIN] = _per_axis("disturbance.gain", disturbance.gain, n)
        P[kernel.DIST_AMPLITUDE] = _per_axis("disturbance.amplitude", disturbance.amplitude, n)
        P[kernel.DIST_FREQUENCY] = _per_axis("disturbance.frequency", disturbance.frequency, n)
        P[kernel.DIST_PHASE] = _per_axis("disturbance.phase", disturbance.phase, n)
        P[kernel.DIST_OFFSET] = _per_axis("disturbance.offset", disturbance.offset, n)
        return P

    # ------------------------------------------------------------------ state

    def reset(self, q, qd=None, current=None, t=0.0):
        """Set the state: joint positions ``q`` (and speeds, currents; zero by default)."""
        n = self.dof
        self._work[0, n:2 * n] = _per_axis("q", q, n)
        self._work[0, 2 * n:] = 0.0 if qd is None else _per_axis("qd", qd, n)
        self._work[0, :n] = 0.0 if current is None else _per_axis("current", current, n)
        self.t = float(t)

    def warm_up(self):
        """Load the compiled RK4 kernels now: numba loads them at their first call (~0.2 s
        here), which would otherwise fall in the first quantum of a run. One step from a
        copy of the state, which is then put back."""
        saved, t = self._work.copy(), self.t
        self.step(1e-9, np.zeros(self.dof))
        counts = np.zeros((self.dof, 2, 4), dtype=np.int64)
        counts[:, :, 0] = 1
        self.step_quantum(1e-9, counts)
        self._work[...] = saved
        self.t = t
        self._quantum[...] = 0.0

    @property
    def state(self):
        """The current :class:`PlantState` (a copy)."""
        return PlantState(self.t, self._work[0].copy(), self.transmissions)

    @property
    def x(self):
        """The state vector ``[i_a, q, q']`` itself: a read-only view that follows every
        :meth:`step` and :meth:`reset` (no copy per call, unlike :attr:`state`)."""
        return self._x

    # ------------------------------------------------------------------ dynamics

    def derivatives(self, t, x, u):
        """``dx/dt`` of the integrated model.

        Parameters
        ----------
        t : float
            s (enters the disturbance).
        x : array_like, shape (3 n,)
            ``[i_a, q, q']``.
        u : array_like, shape (n,)
            Armature (bridge) voltages, V.

        Returns
        -------
        numpy.ndarray, shape (3 n,)
        """
        n = self.dof
        x = np.ascontiguousarray(x, dtype=float)
        dx = np.empty(3 * n)
        kernel.rates(float(t), x, np.ascontiguousarray(u, dtype=float), self.P, dx,
                     self._dx_tau)
        dx[2 * n:] = pin.aba(self.model, self.data, x[n:2 * n], x[2 * n:], self._dx_tau)
        return dx

    def step(self, dt, v_bridge, substeps=1):
        """Advance by ``dt`` seconds with the bridge voltages held constant.

        Parameters
        ----------
        dt : float
            Interval, s (e.g. the 10 us co-simulation quantum).
        v_bridge : array_like, shape (n,)
            Average armature voltage of every axis over the interval, V.
        substeps : int
            RK4 steps of ``dt / substeps`` each (for quanta longer than the armature time
            constants allow in one step).

        Returns
        -------
        PlantState
            At ``t + dt``.
        """
        if substeps < 1:
            raise PlantConfigError(f"substeps must be >= 1, got {substeps!r}")
        self._voltage[:] = v_bridge
        model, data, work, P = self.model, self.data, self._work, self.P
        t0 = self.t
        h = dt / substeps
        if self._chain is not None:
            articulated.rk4_step(float(h), float(t0), int(substeps), work, P, *self._chain)
            self.t = t0 + dt
            return PlantState(self.t, work[0].copy(), self.transmissions)
        stage_q, stage_qd, tau = self._stage_q, self._stage_qd, self._tau
        stage, aba = kernel.rk4_stage, pin.aba
        for k in range(substeps):
            t = t0 + k * h
            qdd = self._no_qdd
            for s in range(kernel.STAGES):
                stage(s, h, t, qdd, work, P)
                qdd = aba(model, data, stage_q, stage_qd, tau)
            stage(kernel.STAGES, h, t, qdd, work, P)
        self.t = t0 + dt
        return PlantState(self.t, work[0].copy(), self.transmissions)

    def step_counts(self, dt, counts):
        """One co-simulation quantum driven by the inverters' switch-state counts.

        Parameters
        ----------
        dt : float
            Quantum, s.
        counts : sequence of plant.inverter.BridgeCounts, or numpy.ndarray
            Per axis, the cycles each leg spent in each switch state during the quantum;
            as an array, shape (n, 2, 4) in the layout of
            :func:`plant.inverter.bridge_voltages`.

        Returns
        -------
        QuantumResult
            The state at the end, the applied average voltages, and the encoder edges of
            every axis inside ``[t, t + dt]`` (motor angle linear inside the quantum).
        """
        n = self.dof
        if len(counts) != n:
            raise PlantConfigError(f"counts must have one entry per axis ({n}), "
                                   f"got {len(counts)}")
        if not isinstance(counts, np.ndarray):
            counts = state_count_array(counts)
        before = self._work[0]
        v = bridge_voltages(counts, before[:n], self.dc_link)
        theta0 = before[n:2 * n] * self.transmissions
        t0 = self.t
        state = self.step(dt, v)
        theta1 = state.theta_m
        edges = tuple(enc.edges(a, b, t0, state.t)
                      for enc, a, b in zip(self.encoders, theta0, theta1))
        return QuantumResult(state=state, v_bridge=v, edges=edges)

    def step_quantum(self, dt, counts):
        """:meth:`step_counts` without the edges, for a co-simulation quantum: where the
        arm's dynamics are compiled, the voltages, the step and the encoders' counts are one
        compiled call (:func:`plant.articulated.quantum_step`).

        Parameters
        ----------
        dt : float
            Quantum, s.
        counts : numpy.ndarray of int64, shape (n, 2, 4), or sequence of BridgeCounts
            The switch-state counts, in the layout of :func:`plant.inverter.bridge_voltages`
            (as the engines return them; anything else is converted first).

        Returns
        -------
        int
            The bit mask of the axes whose encoder count changed (bit ``k`` for axis ``k``;
            a NaN angle counts as a change): the edges of those axes are
            :meth:`plant.encoder.Encoder.edge_lists` between :attr:`quantum_theta`
            ``[0]`` and ``[1]``. The bridge voltages applied are in :attr:`quantum_voltages`.

        Raises
        ------
        ShootThroughError, InverterConfigError
            As :func:`plant.inverter.bridge_voltages`; the state is then left as it was.
        PlantConfigError
            If ``counts`` does not have one row per axis.
        """
        n = self.dof
        if (type(counts) is not np.ndarray or counts.dtype != np.int64
                or counts.shape != (n, 2, 4) or not counts.flags.c_contiguous):
            counts = np.ascontiguousarray(counts if isinstance(counts, np.ndarray)
                                          else state_count_array(counts), dtype=np.int64)
            if counts.shape != (n, 2, 4):
                raise PlantConfigError(f"counts must have shape {(n, 2, 4)} (axis, leg, "
                                       f"switch state), got {counts.shape}")
        t0 = self.t
        if self._chain is not None:
            C, S = self._chain
            moved = articulated.quantum_step(float(dt), float(t0), counts,
                                             self._quantum_constants, self._quantum,
                                             self._work, self.P, C, S)
            if moved < 0:
                raise _bad_bridge(counts, -1 - moved)
            self.t = t0 + dt
            return moved
        dc_link, transmissions, scales = self._quantum_constants
        v, theta0, theta1 = self._quantum
        bridge_voltages(counts, self._work[0, :n], dc_link, out=v)
        np.multiply(self._work[0, n:2 * n], transmissions, out=theta0)
        self.step(dt, v)
        np.multiply(self._work[0, n:2 * n], transmissions, out=theta1)
        # floats, not integers: a NaN angle counts as a move, and the encoder reports it
        changed = np.floor(theta0 * scales) != np.floor(theta1 * scales)
        return sum(1 << k for k in range(n) if changed[k])
