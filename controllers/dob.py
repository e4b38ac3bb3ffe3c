"""Seed 002's nonlinear disturbance observer (DOB) and the controller it compensates.

The thesis (sec. 3.8.1) writes the arm as ``D(q) q'' + H(q, q') + G(q) = tau + tau_d``
(its eq. 3.87, the disturbance moved to the input side as :mod:`plant.torque` has it),
estimates ``tau_d`` through the observer gain ``L`` (eq. 3.88) and applies
``tau = u - tau_d_hat`` (eq. 3.89). Eq. 3.88 read as a first-order observer is

    tau_d_hat' = L (D(q) q'' + H + G - tau - tau_d_hat) = L (tau_d - tau_d_hat),

so a constant disturbance is followed as ``1 - exp(-L t)`` and a sinusoid of ``w`` rad/s
with the gain ``L / sqrt(L^2 + w^2)`` and the lag ``atan(w / L)``. The thesis measures
``q''`` (an accelerometer); this observer needs none: the same law follows from the
generalised momentum ``p = D q'``, whose derivative is ``p' = tau + tau_d + C^T q' - G``
(``D' = C + C^T``), as

    tau_d_hat = L (p - p(0) - integral(tau + C^T q' - G + tau_d_hat) dt),

which differentiates to the line above. The integral is summed over the controller's
samples: the torque exactly (it is held between them), the drift ``C^T q' - G`` by the
trapezoidal rule and the estimate by forward Euler (so a constant disturbance is found as
the discrete lag ``1 - (1 - L dt)^k``).
"""

import numpy as np


__all__ = ["DisturbanceObserver", "DOBController"]


class DisturbanceObserver:
    """First-order nonlinear disturbance observer on the model of an arm.

    Parameters
    ----------
    arm : plant.arm.ArmModel or like
        The observer's model: ``inertia(q)``, ``coriolis_matrix(q, qd)``, ``gravity(q)``
        (any object with these, e.g. a one-joint model in a test).
    gain : float or array_like, shape (dof,)
        ``L``, 1/s, > 0: the bandwidth of the estimate, per joint.

    Attributes
    ----------
    estimate : numpy.ndarray, shape (dof,)
        ``tau_d_hat`` at the last update, N m or N.
    """

    def __init__(self, arm, gain):
        self.arm = arm
        dof = _dof(arm)
        self.gain = np.broadcast_to(np.asarray(gain, dtype=float), (dof,)).copy()
        if not (np.isfinite(self.gain).all() and (self.gain > 0).all()):
            raise ValueError(f"gain must be positive finite values in 1/s, one per joint or "
                             f"one for all, not {gain!r}")
        self.dof = dof
        self.reset(0.0, np.zeros(dof), np.zeros(dof))

    def _momentum(self, q, qd):
        return self.arm.inertia(q) @ qd

    def _drift(self, q, qd):
        """``C^T q' - G``: the momentum's rate apart from the torques."""
        return self.arm.coriolis_matrix(q, qd).T @ qd - self.arm.gravity(q)

    def reset(self, t, q, qd):
        """Start at time ``t`` from the state ``q, qd`` with a zero estimate."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        self.t = float(t)
        self._p0 = self._momentum(q, qd)
        self._integral = np.zeros(self.dof)
        self._drift_last = self._drift(q, qd)
        self.estimate = np.zeros(self.dof)

    def update(self, t, q, qd, tau):
        """The estimate at time ``t`` from the state ``q, qd`` measured then and the torque
        ``tau`` applied since the last update; returns :attr:`estimate`."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        dt = float(t) - self.t
        if dt < 0:
            raise ValueError(f"t must not go back: {t!r} after {self.t!r}")
        drift = self._drift(q, qd)
        self._integral += dt * (np.asarray(tau, dtype=float) + (self._drift_last + drift) / 2
                                + self.estimate)
        self.estimate = self.gain * (self._momentum(q, qd) - self._p0 - self._integral)
        self._drift_last = drift
        self.t = float(t)
        return self.estimate


def _dof(arm):
    dof = getattr(arm, "dof", None)
    if dof is None:
        raise TypeError(f"the observer's model must have a dof attribute, not {arm!r}")
    return dof


class DOBController:
    """A controller whose torque is compensated by a disturbance observer, optionally on a
    state cleaned by a Kalman filter (the thesis's AKF+DOB).

    ``tau = u(q, q', ref) - tau_d_hat`` (thesis eq. 3.89), with ``u`` the baseline's
    command. With ``kalman``, the measured positions go through the filter first and the
    baseline and the observer both use its estimate of ``q, q'``; the filter's input is the
    baseline's outer-loop acceleration of the previous sample (under computed torque the
    arm's acceleration).

    Parameters
    ----------
    baseline : controllers.baseline.PDInverseDynamics
        Gives ``acceleration(q, qd, reference)`` and ``torque(q, qd, acceleration)``.
    observer : DisturbanceObserver
    kalman : controllers.akf.AdaptiveKalmanFilter, optional
        A filter of the state ``[q, q']`` measuring ``q``.

    Attributes
    ----------
    output : str
        ``"torque"``.
    state : tuple of numpy.ndarray
        The ``q, q'`` the last command was computed from (measured, or the filter's).
    """

    output = "torque"

    def __init__(self, baseline, observer, kalman=None):
        self.baseline = baseline
        self.observer = observer
        self.kalman = kalman

    @property
    def estimate(self):
        """The observer's ``tau_d_hat`` used by the last command, shape (dof,)."""
        return self.observer.estimate

    def reset(self, t, q, qd):
        dof = self.observer.dof
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if self.kalman is not None:
            x0 = np.zeros(self.kalman.A.shape[0])
            x0[:2 * dof] = np.concatenate([q, qd])
            self.kalman.reset(x0)
        self.observer.reset(t, q, qd)
        self.state = (q, qd)
        self._tau = None
        self._acceleration = np.zeros(dof)

    def __call__(self, t, q, qd, reference):
        dof = self.observer.dof
        if self.kalman is not None:
            # The first sample is the reset state's: no time has passed to predict over.
            x = (self.kalman.x if self._tau is None
                 else self.kalman.update(np.asarray(q, dtype=float), self._acceleration))
            q, qd = x[:dof], x[dof:2 * dof]
        if self._tau is not None:           # the first sample has no torque applied yet
            self.observer.update(t, q, qd, self._tau)
        acceleration = self.baseline.acceleration(q, qd, reference)
        tau = self.baseline.torque(q, qd, acceleration) - self.observer.estimate
        self.state = (q, qd)
        self._acceleration = acceleration
        self._tau = tau
        return tau
