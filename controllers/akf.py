"""Seed 002's adaptive Kalman filter (AKF), thesis sec. 3.8.2, eqs. 3.90-3.104.

A linear Kalman filter whose measurement-noise covariance ``R`` and process-noise
covariance ``Q`` follow the filter's own residuals (a Sage-Husa/Myers-Tapley estimator
with the fading factors ``a_R = (N_R - 1) / N_R`` and ``a_Q = (N_Q - 1) / N_Q``)::

    x-  = A x + B u                                   (3.90)
    P-  = A P A^T + Q                                 (3.91)
    e   = z - H x-                                    (3.92)
    e_m = a_R e_m + e / N_R                           (3.93-3.94)
    dR  = (e - e_m)(e - e_m)^T / (N_R - 1) - H P- H^T / N_R          (3.95)
    R   = |diag(a_R R + dR)|                          (3.96)
    K   = P- H^T (H P- H^T + R)^-1                    (3.97)
    x   = x- + K e                                    (3.98)
    P   = (I - K H) P-                                (3.99)
    w   = x - x-,  w_m = a_Q w_m + w / N_Q            (3.100-3.101)
    dQ  = (P - A P_prev A^T) / N_Q + (w - w_m)(w - w_m)^T / (N_Q - 1)  (3.102-3.103)
    Q   = |diag(a_Q Q + dQ)|                          (3.104)

The equation numbers follow the thesis's order; its text is a scan, and two readings are
ours: the state error ``w`` is the correction ``x - x-`` (the thesis calls it the state
error without a formula), and Table 3.2's ``N_R``, ``N_Q`` read "106" as 10^6.
``|diag(.)|`` keeps the diagonal's magnitudes only, so ``R`` and ``Q`` stay diagonal and
non-negative. ``P`` is updated in the Joseph form ``(I - K H) P- (I - K H)^T + K R K^T``,
equal to eq. 3.99 for this gain and symmetric positive definite in floating point too.
:meth:`AdaptiveKalmanFilter.joints` builds the filter the thesis's AKF+DOB runs: the state
``x = [q, q', w]`` of every joint (``w`` the acceleration the input misses: Table 3.2's
state of 8, disturbance of 4 and state error of 12 on the 4-joint SCARA), the input ``u``
the commanded joint acceleration, the measurement ``z = q``, with Table 3.2's initial
covariances.
"""

import numpy as np
import scipy.linalg


__all__ = ["AdaptiveKalmanFilter", "TABLE_3_2"]

#: Thesis Table 3.2: initial covariances (times the identity) and window lengths.
TABLE_3_2 = {"P0": 1e-3, "Q0": 1e-3, "R0": 1.0, "N_R": 1e6, "N_Q": 1e6}


def _matrix(name, value, shape):
    value = np.asarray(value, dtype=float)
    if value.shape != shape or not np.isfinite(value).all():
        raise ValueError(f"{name} must be a finite matrix of shape {shape}, not shape "
                         f"{value.shape}")
    return value


def _window(name, value):
    if not (np.isfinite(value) and value > 1):
        raise ValueError(f"{name} must be a finite number > 1 of samples, not {value!r}")
    return float(value)


class AdaptiveKalmanFilter:
    """Linear Kalman filter with adaptive noise covariances.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State transition over one sample.
    B : array_like, shape (n, m)
        Input matrix.
    H : array_like, shape (r, n)
        Measurement matrix.
    P0, Q0 : array_like, shape (n, n)
        Initial estimation-error and process-noise covariances.
    R0 : array_like, shape (r, r)
        Initial measurement-noise covariance.
    n_r, n_q : float
        ``N_R`` and ``N_Q``, > 1: the windows (in samples) over which ``R`` and ``Q`` adapt.

    Attributes
    ----------
    x : numpy.ndarray, shape (n,)
        The state estimate.
    P, Q, R : numpy.ndarray
        The current covariances.
    innovation : numpy.ndarray, shape (r,)
        ``e`` of the last update.
    """

    def __init__(self, A, B, H, *, P0, Q0, R0, n_r, n_q):
        self.A = _matrix("A", A, np.shape(A)[:1] * 2)
        n = self.A.shape[0]
        self.B = _matrix("B", B, (n, np.shape(B)[1]))
        self.H = _matrix("H", H, (np.shape(H)[0], n))
        r = self.H.shape[0]
        self._init = (_matrix("P0", P0, (n, n)), _matrix("Q0", Q0, (n, n)),
                      _matrix("R0", R0, (r, r)))
        self.n_r = _window("n_r", n_r)
        self.n_q = _window("n_q", n_q)
        self.reset(np.zeros(n))

    @classmethod
    def joints(cls, dof, dt, *, augmented=True, P0=TABLE_3_2["P0"], Q0=TABLE_3_2["Q0"],
               R0=TABLE_3_2["R0"], n_r=TABLE_3_2["N_R"], n_q=TABLE_3_2["N_Q"]):
        """The filter of ``dof`` joints sampled every ``dt`` s, measuring ``z = q``, with
        the input ``u = q''`` (the commanded acceleration) held over the sample.

        ``augmented`` adds to ``x = [q, q']`` the acceleration the input misses, ``w``
        (a random walk), as Table 3.2's sizes have it: ``x(0)`` of 2 dof, the disturbance
        of dof, the state error of 3 dof. ``P0``, ``Q0`` and ``R0`` are multiples of the
        identity (Table 3.2's by default)."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, not {dt!r}")
        eye, zero = np.eye(dof), np.zeros((dof, dof))
        if augmented:
            A = np.block([[eye, dt * eye, dt ** 2 / 2 * eye], [zero, eye, dt * eye],
                          [zero, zero, eye]])
            B = np.vstack([dt ** 2 / 2 * eye, dt * eye, zero])
            H = np.hstack([eye, zero, zero])
        else:
            A = np.block([[eye, dt * eye], [zero, eye]])
            B = np.vstack([dt ** 2 / 2 * eye, dt * eye])
            H = np.hstack([eye, zero])
        n = A.shape[0]
        return cls(A, B, H, P0=P0 * np.eye(n), Q0=Q0 * np.eye(n), R0=R0 * np.eye(dof),
                   n_r=n_r, n_q=n_q)

    def steady_gain(self):
        """The Kalman gain the filter settles to while ``Q`` and ``R`` stay as they are now
        (the discrete algebraic Riccati equation's), shape (n, r): what the filter does
        once its windows are too long for the noise estimates to move."""
        prior = scipy.linalg.solve_discrete_are(self.A.T, self.H.T, self.Q, self.R)
        S = self.H @ prior @ self.H.T + self.R
        return np.linalg.solve(S, self.H @ prior).T

    def reset(self, x0):
        """Start from the state estimate ``x0`` and the initial covariances; the residual
        means start at zero (Table 3.2)."""
        self.x = _matrix("x0", x0, (self.A.shape[0],)).copy()
        self.P, self.Q, self.R = (m.copy() for m in self._init)
        self._e_mean = np.zeros(self.H.shape[0])
        self._w_mean = np.zeros(self.A.shape[0])
        self.innovation = np.zeros(self.H.shape[0])

    def update(self, z, u):
        """One predict-correct step with the measurement ``z`` and the input ``u`` of the
        sample before; returns the new estimate :attr:`x`."""
        A, B, H = self.A, self.B, self.H
        a_r = (self.n_r - 1) / self.n_r
        a_q = (self.n_q - 1) / self.n_q
        x_prior = A @ self.x + B @ np.asarray(u, dtype=float)
        P_prior = A @ self.P @ A.T + self.Q
        e = np.asarray(z, dtype=float) - H @ x_prior
        self._e_mean = a_r * self._e_mean + e / self.n_r
        de = e - self._e_mean
        dR = np.outer(de, de) / (self.n_r - 1) - H @ P_prior @ H.T / self.n_r
        self.R = np.diag(np.abs(np.diag(a_r * self.R + dR)))
        S = H @ P_prior @ H.T + self.R
        K = np.linalg.solve(S, H @ P_prior).T       # P- H^T S^-1, S and P- symmetric
        x = x_prior + K @ e
        I_KH = np.eye(A.shape[0]) - K @ H
        P = I_KH @ P_prior @ I_KH.T + K @ self.R @ K.T
        w = x - x_prior
        self._w_mean = a_q * self._w_mean + w / self.n_q
        dw = w - self._w_mean
        dQ = (P - A @ self.P @ A.T) / self.n_q + np.outer(dw, dw) / (self.n_q - 1)
        self.Q = np.diag(np.abs(np.diag(a_q * self.Q + dQ)))
        self.x, self.P, self.innovation = x, P, e
        return self.x
