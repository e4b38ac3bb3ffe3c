"""Compiled per-axis drive equations shared by the RK4 plant step and the reference model.

The joint-space state of the integrated model (seed 000, eqs. 13-18) is
``x = [i_a (n), q (n), q' (n)]``: armature currents (A), joint positions (rad or m) and
joint speeds. Per axis, with ``n`` the transmission (motor rad per joint unit):

* armature: ``La di/dt = Va - Ra i - Kb n q'``;
* joint torque from the drive: ``tau = eta n Kt i - fm n^2 q' - tau_f(q') + tau_d(t, q')``,
  where ``tau_f = fl(|q'|) q' + Fc tanh(q' / w)`` is the joint friction (viscous
  coefficient ``fl`` from the Lagrange polynomial of the measured table, Coulomb ``Fc``
  smoothed over a speed width ``w``) and ``tau_d = g q' + A sin(omega t + phi) + c`` the
  external disturbance (seed 002: ``0.5 omega`` and ``0.1 sin t``); ``eta`` is the
  gear's efficiency (1 for an ideal gear);
* arm: ``(D(q) + Jm n^2) q'' = tau - H(q, q') - G(q)``, solved by the articulated-body
  algorithm outside these functions (:mod:`plant.articulated`, or Pinocchio's).

Parameters travel as one array ``P`` of shape (rows, n) whose rows are named below, so
the compiled functions take few arguments and the Python side calls them cheaply.
The functions are compiled with numba when it is installed (:data:`NUMBA_VERSION` is then
its version) and run as plain Python otherwise.
"""

import math

try:
    from numba import __version__ as NUMBA_VERSION, njit
except ImportError:     # the same functions then run as plain Python, several times slower
    NUMBA_VERSION = None

    def njit(**options):
        return lambda function: function


__all__ = ["NUMBA_VERSION", "FIRST_COEFFICIENT_ROW", "current_rate", "joint_friction", "rates",
           "rk4_stage", "STAGES", "STAGE_STATE_ROW", "IO_ROW", "WORK_ROWS", "njit"]

# Rows of ``P`` (per-axis parameters, joint side unless stated).
RESISTANCE = 0         # Ra, ohm
INV_INDUCTANCE = 1     # 1 / La, 1/H
EMF = 2                # Kb n: back emf per joint speed
TORQUE = 3             # eta Kt n: joint torque per ampere (eta the gear efficiency)
MOTOR_VISCOUS = 4      # fm n^2
COULOMB = 5            # Fc
INV_COULOMB_WIDTH = 6  # 1 / w
SPEED_MIN = 7          # span of the viscous table
SPEED_MAX = 8
DIST_GAIN = 9          # g of tau_d
DIST_AMPLITUDE = 10    # A
DIST_FREQUENCY = 11    # omega, rad/s
DIST_PHASE = 12        # phi, rad
DIST_OFFSET = 13       # c
#: The viscous polynomial's coefficients, lowest order first, fill the rows from here on.
FIRST_COEFFICIENT_ROW = 14

#: RK4 stages per step.
STAGES = 4
#: Rows of the work array: the state y (row 0), the four stage slopes (rows 1..4), the
#: stage state, and the bridge voltages followed by the stage torques.
STAGE_STATE_ROW = 1 + STAGES
IO_ROW = STAGE_STATE_ROW + 1
WORK_ROWS = IO_ROW + 1


@njit(cache=True)
def current_rate(voltage, current, back_emf, resistance, inv_inductance):
    """``di/dt = (Va - Ra i - e) / La`` for one armature, A/s."""
    return (voltage - resistance * current - back_emf) * inv_inductance


@njit(cache=True)
def joint_friction(speed, P, axis):
    """Joint-side friction torque ``fl(|q'|) q' + Fc tanh(q'/w)`` of one axis."""
    s = min(max(abs(speed), P[SPEED_MIN, axis]), P[SPEED_MAX, axis])
    coefficient = 0.0
    for row in range(P.shape[0] - 1, FIRST_COEFFICIENT_ROW - 1, -1):
        coefficient = coefficient * s + P[row, axis]
    return coefficient * speed + P[COULOMB, axis] * math.tanh(speed * P[INV_COULOMB_WIDTH, axis])


@njit(cache=True)
def rates(t, x, v, P, dx, tau):
    """Fill ``dx[:2n]`` with ``[di/dt, q']`` and ``tau`` with the drive torques at ``x``.

    ``dx[2n:]`` (the accelerations) is left to the caller, who runs the arm dynamics.
    """
    n = v.shape[0]
    for k in range(n):
        current = x[k]
        speed = x[2 * n + k]
        dx[k] = current_rate(v[k], current, P[EMF, k] * speed, P[RESISTANCE, k],
                             P[INV_INDUCTANCE, k])
        dx[n + k] = speed
        tau[k] = (P[TORQUE, k] * current - P[MOTOR_VISCOUS, k] * speed
                  - joint_friction(speed, P, k)
                  + P[DIST_GAIN, k] * speed
                  + P[DIST_AMPLITUDE, k] * math.sin(P[DIST_FREQUENCY, k] * t + P[DIST_PHASE, k])
                  + P[DIST_OFFSET, k])


@njit(cache=True)
def rk4_stage(stage, h, t, qdd, W, P):
    """One RK4 stage around the arm-dynamics call.

    ``W`` rows: 0 the state ``y``, 1..4 the stage slopes, :data:`STAGE_STATE_ROW` the stage
    state, :data:`IO_ROW` the bridge voltages (first n entries) and the stage torques (next
    n). Call with ``stage`` 0..3, each time running the arm dynamics on the stage state's
    ``q, q'`` and the stage torques, and pass the
    resulting accelerations to the next call; ``stage == 4`` stores the last ones and
    advances ``y`` by ``h``.
    """
    n = P.shape[1]
    m = 3 * n
    if stage > 0:
        for k in range(n):
            W[stage, 2 * n + k] = qdd[k]
    if stage == STAGES:
        for j in range(m):
            W[0, j] += h / 6.0 * (W[1, j] + 2.0 * W[2, j] + 2.0 * W[3, j] + W[4, j])
        return
    if stage == 0:
        a = 0.0
    elif stage == STAGES - 1:
        a = h
    else:
        a = 0.5 * h
    for j in range(m):
        W[STAGE_STATE_ROW, j] = W[0, j] + a * W[stage, j] if stage > 0 else W[0, j]
    rates(t + a, W[STAGE_STATE_ROW], W[IO_ROW, :n], P, W[1 + stage], W[IO_ROW, n:2 * n])
