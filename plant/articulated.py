"""The arm's forward dynamics compiled with the drive's: the whole RK4 step in one call.

:meth:`plant.plant.Plant.step` spends most of a co-simulation quantum's plant work in four
calls of Pinocchio's articulated-body algorithm through Python (one per RK4 stage). This
module runs Featherstone's articulated-body algorithm (ABA) itself, compiled with numba,
for the kinematic chains :func:`plant.arm.build_model` builds from a robot description (a
serial chain; each joint revolute or prismatic about a unit axis, its placement a pure
translation in its parent's frame), so that a whole step, the drive's stages
(:func:`plant.kernel.rk4_stage`) and the arm's accelerations, is one call.

The constants come from the Pinocchio model itself (:func:`chain_constants`: the joints'
axes and placements, the bodies' spatial inertias with the payload merged, the armature,
gravity), so the two describe the same arm; the tests hold :func:`forward_dynamics` to
``pinocchio.aba`` to rounding on random states of every robot, and the compiled step to
the generic RK4 on ``pinocchio.aba``
(:meth:`plant.plant.Plant.derivatives`), which stays the independent reference.

Spatial vectors are in Pinocchio's order, linear part first: a motion ``[v; w]``, a force
``[f; n]``, a spatial inertia ``[[A, B], [B^T, C]]`` in 3 x 3 blocks. A body's frame is
its parent's moved by ``r`` (the child's origin in the parent's frame) and turned by
``R``; ``E = R^T`` takes the parent's coordinates to the child's.
"""

import math

import numpy as np

from .inverter import _average_voltages
from .kernel import IO_ROW, NUMBA_VERSION, STAGE_STATE_ROW, STAGES, njit, rk4_stage


__all__ = ["chain_constants", "chain_scratch", "forward_dynamics", "rk4_step", "quantum_step",
           "ChainError", "COMPILED"]

#: Whether the compiled step is there (numba installed): without numba
#: :meth:`plant.plant.Plant.step` keeps Pinocchio's ABA, which is then the faster.
COMPILED = NUMBA_VERSION is not None

# Columns of the constants (one row per body, then one row for gravity).
C_KIND = 0          # 0 revolute, 1 prismatic
C_AXIS = 1          # 3: the joint's unit axis, in its own frame
C_PLACE = 4         # 3: the joint's placement (translation) in its parent's frame
C_ARMATURE = 7      # reflected rotor inertia on the joint's diagonal
C_INERTIA = 8       # 36: the body's spatial inertia, row-major 6 x 6
C_WIDTH = C_INERTIA + 36
# Columns of the per-body scratch.
S_E = 0             # 9: E, row-major
S_R = 9             # 3: r
S_V = 12            # 6: the body's spatial velocity
S_C = 18            # 6: its velocity-product acceleration
S_IA = 24           # 36: its articulated inertia
S_PA = 60           # 6: its articulated bias force
S_U = 66            # 6: IA S
S_D = 72            # S^T IA S + armature
S_UU = 73           # tau - S^T pA
S_A = 74            # 6: its spatial acceleration
# Columns of the last row (temporaries).
T_IA = 0            # 36: the articulated inertia passed to the parent
T_PA = 36           # 6: its bias force
T_AP = 42           # 6: the acceleration before the joint's own
T_ROT = 48          # 36: the rotated blocks A', B', C' and a 3 x 3 temporary
T_QDD = 84          # n: the accelerations of the last call
S_WIDTH = 92


class ChainError(ValueError):
    """A Pinocchio model that is not a chain this module computes."""


def chain_constants(model):
    """The constants of ``model`` (a ``pinocchio.Model`` from :func:`plant.arm.build_model`)
    for :func:`forward_dynamics`, shape ``(n + 1, C_WIDTH)``.

    Raises
    ------
    ChainError
        If a joint is not revolute or prismatic about one axis, a joint's parent is not the
        joint before it, or a placement turns the frame.
    """
    n = model.nv
    if model.nq != n:
        raise ChainError(f"the model has {model.nq} configuration and {n} velocity "
                         f"variables: only one-variable joints are computed")
    if not 1 <= n <= S_WIDTH - T_QDD:
        raise ChainError(f"the model has {n} joints: 1 to {S_WIDTH - T_QDD} are computed")
    C = np.zeros((n + 1, C_WIDTH))
    unit = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
    for k in range(n):
        i = k + 1
        joint = model.joints[i]
        kind = joint.shortname()
        if model.parents[i] != k:
            raise ChainError(f"joint {model.names[i]!r}: its parent is joint "
                             f"{model.parents[i]}, not {k}: only serial chains are computed")
        placement = model.jointPlacements[i]
        if not np.array_equal(placement.rotation, np.eye(3)):
            raise ChainError(f"joint {model.names[i]!r}: its placement turns the frame; "
                             f"only translations are computed")
        if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            C[k, C_KIND], axis = 0.0, unit[kind[-1]]
        elif kind in ("JointModelPX", "JointModelPY", "JointModelPZ"):
            C[k, C_KIND], axis = 1.0, unit[kind[-1]]
        elif kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            C[k, C_KIND] = 0.0 if "Revolute" in kind else 1.0
            axis = np.asarray(joint.extract().axis, dtype=float)
        else:
            raise ChainError(f"joint {model.names[i]!r} is a {kind}: only revolute and "
                             f"prismatic joints about one axis are computed")
        C[k, C_AXIS:C_AXIS + 3] = axis
        C[k, C_PLACE:C_PLACE + 3] = placement.translation
        C[k, C_ARMATURE] = model.armature[k]
        C[k, C_INERTIA:C_INERTIA + 36] = np.asarray(model.inertias[i].matrix()).reshape(36)
    C[n, 0:3] = model.gravity.linear
    return C


def chain_scratch(n):
    """Work space of :func:`forward_dynamics` and :func:`rk4_step` for ``n`` joints."""
    return np.zeros((n + 1, S_WIDTH))


@njit(cache=True)
def _joint_frame(C, S, k, q):
    """``E`` and ``r`` of body ``k`` at joint position ``q``, into its scratch row."""
    a0, a1, a2 = C[k, C_AXIS], C[k, C_AXIS + 1], C[k, C_AXIS + 2]
    if C[k, C_KIND] == 0.0:
        s, c = math.sin(q), math.cos(q)
        t = 1.0 - c
        # E = R^T, R = c I + t a a^T + s [a]x.
        S[k, S_E + 0] = c + a0 * a0 * t
        S[k, S_E + 1] = a1 * a0 * t + a2 * s
        S[k, S_E + 2] = a2 * a0 * t - a1 * s
        S[k, S_E + 3] = a0 * a1 * t - a2 * s
        S[k, S_E + 4] = c + a1 * a1 * t
        S[k, S_E + 5] = a2 * a1 * t + a0 * s
        S[k, S_E + 6] = a0 * a2 * t + a1 * s
        S[k, S_E + 7] = a1 * a2 * t - a0 * s
        S[k, S_E + 8] = c + a2 * a2 * t
        for j in range(3):
            S[k, S_R + j] = C[k, C_PLACE + j]
    else:
        for j in range(9):
            S[k, S_E + j] = 0.0
        S[k, S_E + 0] = S[k, S_E + 4] = S[k, S_E + 8] = 1.0
        for j in range(3):
            S[k, S_R + j] = C[k, C_PLACE + j] + q * C[k, C_AXIS + j]


@njit(cache=True)
def _motion_to_child(S, k, src, row, col, dst, dcol):
    """``dst[k, dcol:dcol+6] = X_k src[row, col:col+6]``: a motion from the parent's frame
    to body ``k``'s: ``[E (v - r x w); E w]``."""
    v0, v1, v2 = src[row, col], src[row, col + 1], src[row, col + 2]
    w0, w1, w2 = src[row, col + 3], src[row, col + 4], src[row, col + 5]
    r0, r1, r2 = S[k, S_R], S[k, S_R + 1], S[k, S_R + 2]
    l0 = v0 - (r1 * w2 - r2 * w1)
    l1 = v1 - (r2 * w0 - r0 * w2)
    l2 = v2 - (r0 * w1 - r1 * w0)
    for j in range(3):
        e0, e1, e2 = S[k, S_E + 3 * j], S[k, S_E + 3 * j + 1], S[k, S_E + 3 * j + 2]
        dst[k, dcol + j] = e0 * l0 + e1 * l1 + e2 * l2
        dst[k, dcol + 3 + j] = e0 * w0 + e1 * w1 + e2 * w2


@njit(cache=True)
def forward_dynamics(q, qd, tau, C, S, qdd):
    """``qdd = (D(q) + armature)^-1 (tau - H(q, qd) - G(q))`` by the articulated-body
    algorithm, for the chain of constants ``C`` (:func:`chain_constants`), with ``S`` its
    scratch (:func:`chain_scratch`). Returns ``qdd``."""
    n = q.shape[0]
    # Outward: the bodies' frames, velocities and bias terms.
    for k in range(n):
        _joint_frame(C, S, k, q[k])
        if k > 0:
            _motion_to_child(S, k, S, k - 1, S_V, S, S_V)
        else:
            for j in range(6):
                S[k, S_V + j] = 0.0
        a0, a1, a2 = C[k, C_AXIS] * qd[k], C[k, C_AXIS + 1] * qd[k], C[k, C_AXIS + 2] * qd[k]
        if C[k, C_KIND] == 0.0:
            m0, m1, m2, n0, n1, n2 = 0.0, 0.0, 0.0, a0, a1, a2
        else:
            m0, m1, m2, n0, n1, n2 = a0, a1, a2, 0.0, 0.0, 0.0
        S[k, S_V] += m0
        S[k, S_V + 1] += m1
        S[k, S_V + 2] += m2
        S[k, S_V + 3] += n0
        S[k, S_V + 4] += n1
        S[k, S_V + 5] += n2
        v0, v1, v2 = S[k, S_V], S[k, S_V + 1], S[k, S_V + 2]
        w0, w1, w2 = S[k, S_V + 3], S[k, S_V + 4], S[k, S_V + 5]
        # c = v x_m (S qd) = [w x m + v x n; w x n].
        S[k, S_C] = w1 * m2 - w2 * m1 + v1 * n2 - v2 * n1
        S[k, S_C + 1] = w2 * m0 - w0 * m2 + v2 * n0 - v0 * n2
        S[k, S_C + 2] = w0 * m1 - w1 * m0 + v0 * n1 - v1 * n0
        S[k, S_C + 3] = w1 * n2 - w2 * n1
        S[k, S_C + 4] = w2 * n0 - w0 * n2
        S[k, S_C + 5] = w0 * n1 - w1 * n0
        # h = I v, pA = v x_f h = [w x hf; w x hn + v x hf].
        for j in range(36):
            S[k, S_IA + j] = C[k, C_INERTIA + j]
        h = S[n, T_AP:T_AP + 6]
        for r in range(6):
            acc = 0.0
            for j in range(6):
                acc += C[k, C_INERTIA + 6 * r + j] * S[k, S_V + j]
            h[r] = acc
        f0, f1, f2, g0, g1, g2 = h[0], h[1], h[2], h[3], h[4], h[5]
        S[k, S_PA] = w1 * f2 - w2 * f1
        S[k, S_PA + 1] = w2 * f0 - w0 * f2
        S[k, S_PA + 2] = w0 * f1 - w1 * f0
        S[k, S_PA + 3] = w1 * g2 - w2 * g1 + v1 * f2 - v2 * f1
        S[k, S_PA + 4] = w2 * g0 - w0 * g2 + v2 * f0 - v0 * f2
        S[k, S_PA + 5] = w0 * g1 - w1 * g0 + v0 * f1 - v1 * f0
    # Inward: each body's articulated inertia and bias force, passed to its parent.
    for k in range(n - 1, -1, -1):
        off = 3 if C[k, C_KIND] == 0.0 else 0
        x0, x1, x2 = C[k, C_AXIS], C[k, C_AXIS + 1], C[k, C_AXIS + 2]
        for r in range(6):
            base = S_IA + 6 * r + off
            S[k, S_U + r] = S[k, base] * x0 + S[k, base + 1] * x1 + S[k, base + 2] * x2
        D = (S[k, S_U + off] * x0 + S[k, S_U + off + 1] * x1 + S[k, S_U + off + 2] * x2
             + C[k, C_ARMATURE])
        u = tau[k] - (S[k, S_PA + off] * x0 + S[k, S_PA + off + 1] * x1
                      + S[k, S_PA + off + 2] * x2)
        S[k, S_D] = D
        S[k, S_UU] = u
        if k == 0:
            continue
        p = k - 1
        # Ia = IA - U U^T / D; pa = pA + Ia c + U u / D.
        inv_d = 1.0 / D
        for r in range(6):
            ur = S[k, S_U + r] * inv_d
            for j in range(6):
                S[n, T_IA + 6 * r + j] = S[k, S_IA + 6 * r + j] - ur * S[k, S_U + j]
        for r in range(6):
            acc = S[k, S_PA + r] + S[k, S_U + r] * u * inv_d
            for j in range(6):
                acc += S[n, T_IA + 6 * r + j] * S[k, S_C + j]
            S[n, T_PA + r] = acc
        # To the parent's frame: the blocks turned, A' = E^T A E (and B', C'), then moved by
        # r: A_p = A', B_p = B' - A' [r]x, C_p = C' + [r]x B' - B'^T [r]x - [r]x A' [r]x.
        T = S[n, T_ROT + 27:T_ROT + 36]
        for blk in range(3):
            ro, co = (0, 0) if blk == 0 else ((0, 3) if blk == 1 else (3, 3))
            # T = M E, then E^T T.
            for a in range(3):
                m0 = S[n, T_IA + 6 * (ro + a) + co]
                m1 = S[n, T_IA + 6 * (ro + a) + co + 1]
                m2 = S[n, T_IA + 6 * (ro + a) + co + 2]
                for j in range(3):
                    T[3 * a + j] = (m0 * S[k, S_E + j] + m1 * S[k, S_E + 3 + j]
                                    + m2 * S[k, S_E + 6 + j])
            for i in range(3):
                e0, e1, e2 = S[k, S_E + i], S[k, S_E + 3 + i], S[k, S_E + 6 + i]
                for j in range(3):
                    S[n, T_ROT + 9 * blk + 3 * i + j] = e0 * T[j] + e1 * T[3 + j] + e2 * T[6 + j]
        r0, r1, r2 = S[k, S_R], S[k, S_R + 1], S[k, S_R + 2]
        # With [r]x = [[0, -r2, r1], [r2, 0, -r0], [-r1, r0, 0]], (M [r]x)_ij and
        # ([r]x M)_ij written out: column j of [r]x is (0, r2, -r1), (-r2, 0, r0), (r1, -r0, 0).
        A_ = S[n, T_ROT:T_ROT + 9]
        B_ = S[n, T_ROT + 9:T_ROT + 18]
        C_ = S[n, T_ROT + 18:T_ROT + 27]
        for i in range(3):
            for j in range(3):
                # A' [r]x and B'^T [r]x: row i of A' (of B'^T) times column j of [r]x.
                if j == 0:
                    Arx = A_[3 * i + 1] * r2 - A_[3 * i + 2] * r1
                    Btrx = B_[3 + i] * r2 - B_[6 + i] * r1
                elif j == 1:
                    Arx = A_[3 * i + 2] * r0 - A_[3 * i] * r2
                    Btrx = B_[6 + i] * r0 - B_[i] * r2
                else:
                    Arx = A_[3 * i] * r1 - A_[3 * i + 1] * r0
                    Btrx = B_[i] * r1 - B_[3 + i] * r0
                T[3 * i + j] = Arx
                S[p, S_IA + 6 * i + j] += A_[3 * i + j]
                S[p, S_IA + 6 * i + 3 + j] += B_[3 * i + j] - Arx
                S[p, S_IA + 6 * (3 + j) + i] += B_[3 * i + j] - Arx
                S[p, S_IA + 6 * (3 + i) + 3 + j] += C_[3 * i + j] - Btrx
        # + [r]x B' - [r]x (A' [r]x): row i of [r]x times column j.
        for j in range(3):
            b0, b1, b2 = B_[j] - T[j], B_[3 + j] - T[3 + j], B_[6 + j] - T[6 + j]
            S[p, S_IA + 6 * 3 + 3 + j] += r1 * b2 - r2 * b1
            S[p, S_IA + 6 * 4 + 3 + j] += r2 * b0 - r0 * b2
            S[p, S_IA + 6 * 5 + 3 + j] += r0 * b1 - r1 * b0
        # pA_p += X^T pa: f_p = E^T f, n_p = E^T n + r x f_p.
        fp0 = fp1 = fp2 = np0 = np1 = np2 = 0.0
        for a in range(3):
            fa, na = S[n, T_PA + a], S[n, T_PA + 3 + a]
            fp0 += S[k, S_E + 3 * a] * fa
            fp1 += S[k, S_E + 3 * a + 1] * fa
            fp2 += S[k, S_E + 3 * a + 2] * fa
            np0 += S[k, S_E + 3 * a] * na
            np1 += S[k, S_E + 3 * a + 1] * na
            np2 += S[k, S_E + 3 * a + 2] * na
        S[p, S_PA] += fp0
        S[p, S_PA + 1] += fp1
        S[p, S_PA + 2] += fp2
        S[p, S_PA + 3] += np0 + r1 * fp2 - r2 * fp1
        S[p, S_PA + 4] += np1 + r2 * fp0 - r0 * fp2
        S[p, S_PA + 5] += np2 + r0 * fp1 - r1 * fp0
    # Outward: the accelerations, from the base's -gravity.
    for k in range(n):
        if k > 0:
            _motion_to_child(S, k, S, k - 1, S_A, S, S_A)
        else:
            G = S[n, T_ROT:T_ROT + 6]
            for j in range(3):
                G[j] = -C[n, j]
                G[3 + j] = 0.0
            _motion_to_child(S, 0, S[n:n + 1], 0, T_ROT, S, S_A)
        acc = 0.0
        for j in range(6):
            S[k, S_A + j] += S[k, S_C + j]
            acc += S[k, S_U + j] * S[k, S_A + j]
        qdd[k] = (S[k, S_UU] - acc) / S[k, S_D]
        off = 3 if C[k, C_KIND] == 0.0 else 0
        for j in range(3):
            S[k, S_A + off + j] += C[k, C_AXIS + j] * qdd[k]
    return qdd


@njit(cache=True)
def rk4_step(h, t0, substeps, W, P, C, S):
    """``substeps`` RK4 steps of ``h`` from ``t0`` on the work array ``W`` (the layout of
    :mod:`plant.kernel`), the arm's accelerations from :func:`forward_dynamics`: what
    :meth:`plant.plant.Plant.step` does with ``pinocchio.aba`` between the stages."""
    n = P.shape[1]
    qdd = S[n, T_QDD:T_QDD + n]
    for k in range(substeps):
        t = t0 + k * h
        for j in range(n):
            qdd[j] = 0.0
        for s in range(STAGES):
            rk4_stage(s, h, t, qdd, W, P)
            forward_dynamics(W[STAGE_STATE_ROW, n:2 * n], W[STAGE_STATE_ROW, 2 * n:3 * n],
                             W[IO_ROW, n:2 * n], C, S, qdd)
        rk4_stage(STAGES, h, t, qdd, W, P)


@njit(cache=True)
def quantum_step(dt, t0, counts, K, Q, W, P, C, S):
    """One co-simulation quantum in one call: the bridges' average voltages from their
    switch-state ``counts`` (:func:`plant.inverter.bridge_voltages` at the currents of
    ``W``), one RK4 step of ``dt`` from ``t0`` with them (:func:`rk4_step`), and the motor
    angles before and after.

    ``K`` holds the axes' constants, a row each: the DC-link voltages, the transmissions
    (motor rad per joint unit) and the encoder scales (counts per motor rad). ``Q`` is
    filled: row 0 the voltages, rows 1 and 2 the motor angles at the start and at the end.

    Returns the bit mask of the axes whose encoder count (``floor(theta * scale)``)
    changed, a NaN angle counting as a change; or, for bad counts (shoot-through, negative,
    uneven or empty legs), ``-1 - k`` with ``k`` the first bad bridge, and nothing is
    stepped."""
    n = P.shape[1]
    bad = _average_voltages(counts, W[0, :n], K[0], Q[0])
    if bad >= 0:
        return -1 - bad
    for k in range(n):
        W[IO_ROW, k] = Q[0, k]
        Q[1, k] = W[0, n + k] * K[1, k]
    rk4_step(dt, t0, 1, W, P, C, S)
    moved = 0
    for k in range(n):
        Q[2, k] = W[0, n + k] * K[1, k]
        # floats, not integers: a NaN angle counts as a move, and the encoder reports it
        if np.floor(Q[1, k] * K[2, k]) != np.floor(Q[2, k] * K[2, k]):
            moved |= 1 << k
    return moved
