"""Seed 002's disturbance observer and adaptive Kalman filter.

The observer is checked on a one-joint arm, where its law ``d_hat' = L (d - d_hat)``
has closed-form answers (a step converges as ``1 - exp(-L t)``, a sinusoid comes out
scaled by ``L / sqrt(L^2 + w^2)`` and delayed by ``atan(w / L)``), then on the SCARA in
closed loop; the filter against the steady-state Riccati solution, its noise adaptation
against the true noise, and its covariance for symmetry and positive definiteness.
"""

import math

import numpy as np
import pytest
import scipy.linalg

from controllers import Reference
from controllers.akf import AdaptiveKalmanFilter
from controllers.baseline import PDInverseDynamics
from controllers.dob import DisturbanceObserver, DOBController
from description.robot import load_robot
from firmware_model.planner import quintic
from plant.plant import Disturbance
from plant.torque import TorquePlant


DT = 1e-3


class OneJoint:
    """A rotor of inertia ``J`` on a vertical axis: no Coriolis term, no gravity."""

    dof = 1

    def __init__(self, J):
        self.J = J

    def inertia(self, q):
        return np.array([[self.J]])

    def coriolis_matrix(self, q, qd):
        return np.zeros((1, 1))

    def gravity(self, q):
        return np.zeros(1)


def observe(L, disturbance, disturbance_integral, *, J=0.2, T=0.5):
    """Run the observer on the one-joint arm ``J q'' = tau + d(t)`` under a held torque
    ``tau = 0.5 sin(3 t)`` (it must cancel), the speed integrated exactly.

    Returns the sample times and the estimates, shape (T,)."""
    observer = DisturbanceObserver(OneJoint(J), L)
    qd = 0.0
    observer.reset(0.0, [0.0], [qd])
    times = np.arange(int(round(T / DT)) + 1) * DT
    estimates = np.zeros(times.size)
    for k in range(1, times.size):
        tau = 0.5 * math.sin(3 * times[k - 1])
        qd += (tau * DT + disturbance_integral(times[k - 1], times[k])) / J
        estimates[k] = observer.update(times[k], [0.0], [qd], [tau])[0]
    return times, estimates


@pytest.mark.parametrize("L", [20.0, 80.0])
def test_a_constant_disturbance_is_found_as_one_minus_exp(L):
    d0 = 0.3
    times, estimates = observe(L, lambda t: d0, lambda a, b: d0 * (b - a))
    # The forward-Euler sum is exactly the discrete first-order lag ...
    assert np.allclose(estimates, d0 * (1 - (1 - L * DT) ** np.arange(times.size)),
                       rtol=0, atol=1e-12)
    # ... which is the continuous 1 - exp(-L t) to first order in L dt.
    assert np.abs(estimates - d0 * (1 - np.exp(-L * times))).max() < d0 * L * DT


def test_a_sinusoid_comes_out_with_the_first_order_gain_and_lag():
    L, A, w = 20.0, 0.1, 20.0
    times, estimates = observe(L, None, lambda a, b: A * (math.cos(w * a) - math.cos(w * b)) / w,
                               T=1.0)
    gain, lag = L / math.hypot(L, w), math.atan2(w, L)
    steady = times > 10 / L
    expected = A * gain * np.sin(w * times - lag)
    # The torque's step average and Euler's sum each shift by O(dt) against w and L.
    tolerance = A * (L + w) * DT
    assert np.abs(estimates[steady] - expected[steady]).max() < tolerance
    # The unlagged sinusoid is well outside that band: the test sees the lag.
    assert np.abs(estimates[steady] - A * np.sin(w * times[steady])).max() > 5 * tolerance


def test_the_observer_refuses_a_bad_gain():
    with pytest.raises(ValueError, match=r"^gain must be positive finite values in 1/s, one "
                                         r"per joint or one for all, not -1\.0$"):
        DisturbanceObserver(OneJoint(1.0), -1.0)


@pytest.fixture(scope="module")
def scara():
    return load_robot("scara")


def hold(scara, law, disturbance, T=0.3):
    """Hold the SCARA at home under ``disturbance``; the position errors, shape (T, dof)."""
    plant = TorquePlant(scara, disturbance=disturbance)
    home = plant.q.copy()
    reference = Reference(home, np.zeros(4), np.zeros(4))
    law.reset(0.0, plant.q, plant.qd)
    errors = []
    for k in range(int(round(T / DT))):
        tau = law(k * DT, plant.q, plant.qd, reference)
        plant.step(DT, tau)
        errors.append(home - plant.q)
    return np.array(errors)


def test_the_observer_removes_most_of_the_tracking_error_on_the_scara(scara):
    L, T = 50.0, 0.3
    disturbance = Disturbance(offset=0.5, amplitude=0.2, frequency=5.0)
    without = hold(scara, PDInverseDynamics(scara), disturbance, T)
    baseline = PDInverseDynamics(scara)
    law = DOBController(baseline, DisturbanceObserver(baseline.arm, L))
    with_dob = hold(scara, law, disturbance, T)
    # The disturbance the loop feels shrinks from d over T to about d / L (the impulse
    # of d exp(-L t)); allow twice that ratio.
    bound = 2 / (L * T)
    assert (np.abs(with_dob).max(axis=0) < bound * np.abs(without).max(axis=0)).all()
    # The estimate at the last sample lags the sinusoid by about amplitude * w / L.
    t_last = T - DT
    truth = disturbance.offset + disturbance.amplitude * math.sin(disturbance.frequency
                                                                   * t_last)
    lag = disturbance.amplitude * disturbance.frequency / L
    assert np.abs(law.estimate - truth).max() < 1.5 * lag


def double_integrator_run(kalman, sigma, steps, *, process=0.0, seed=0):
    """Feed the filter a measured double integrator under a known input: white
    measurement noise of ``sigma`` and process noise of variance ``process`` per state."""
    rng = np.random.default_rng(seed)
    dof, n = kalman.H.shape
    x = np.zeros(n)
    kalman.reset(x)
    for k in range(steps):
        u = np.full(dof, math.sin(k * DT * 7))
        x = kalman.A @ x + kalman.B @ u + math.sqrt(process) * rng.standard_normal(n)
        kalman.update(x[:dof] + sigma * rng.standard_normal(dof), u)
        yield x


@pytest.mark.parametrize("augmented", [True, False])
def test_the_filter_reaches_the_riccati_covariance_when_the_noise_is_fixed(augmented):
    # Windows of 1e12 samples freeze Q and R; a coarse sample and a process noise this
    # large against R let the covariance settle in a few hundred samples.
    Q0, R0 = 0.1, 0.01
    kalman = AdaptiveKalmanFilter.joints(1, 0.05, augmented=augmented, Q0=Q0, R0=R0,
                                         n_r=1e12, n_q=1e12)
    for _ in double_integrator_run(kalman, 0.0, 400):
        pass
    A, H = kalman.A, kalman.H
    Q, R = Q0 * np.eye(A.shape[0]), R0 * np.eye(1)
    prior = scipy.linalg.solve_discrete_are(A.T, H.T, Q, R)
    posterior = prior - prior @ H.T @ np.linalg.solve(H @ prior @ H.T + R, H @ prior)
    assert np.allclose(kalman.P, posterior, rtol=1e-6)


def test_the_measurement_noise_adapts_to_the_true_noise():
    # The process noise is the filter's own Q (frozen): then E[e e^T] = H P- H^T + R and
    # the adaptive R is unbiased.
    n_r, sigma, steps = 200.0, 0.1, 6000
    kalman = AdaptiveKalmanFilter.joints(2, DT, n_r=n_r, n_q=1e12)
    estimates = [np.diag(kalman.R).copy() for k, _ in enumerate(
        double_integrator_run(kalman, sigma, steps, process=kalman.Q[0, 0]))]
    # R starts at 1 and forgets it as a_R^k; past 10 N_R its running estimate scatters by
    # sqrt(2 / N_R), and the mean of the last half by that over sqrt(half / N_R).
    settled = np.array(estimates[steps // 2:])
    scatter = math.sqrt(2 / n_r) / math.sqrt(settled.shape[0] / n_r)
    assert np.allclose(settled.mean(axis=0), sigma ** 2, rtol=3 * scatter)


@pytest.mark.parametrize("augmented", [True, False])
def test_the_covariance_stays_symmetric_positive_definite(augmented):
    kalman = AdaptiveKalmanFilter.joints(4, DT, augmented=augmented, n_r=50.0, n_q=50.0)
    errors = []
    for x in double_integrator_run(kalman, 1e-3, 1500):
        P = kalman.P
        assert np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max()
        assert np.linalg.eigvalsh(P).min() > 0
        assert (np.diag(kalman.R) > 0).all() and (np.diag(kalman.Q) > 0).all()
        errors.append(kalman.x[:4] - x[:4])
    # And it cleans the positions: its error is below the measurement noise.
    assert math.sqrt(np.mean(np.square(errors[500:]))) < 1e-3


def test_the_filter_refuses_a_window_of_one_sample():
    with pytest.raises(ValueError, match=r"^n_q must be a finite number > 1 of samples, "
                                         r"not 1\.0$"):
        AdaptiveKalmanFilter.joints(4, DT, n_q=1.0)


def test_with_no_disturbance_the_filtered_loop_tracks_about_as_the_plain_one(scara):
    # Under computed torque with an exact model the arm's acceleration is the commanded
    # one, so the filter's prediction is right to the double integrator's error within a
    # step: its innovations stay far below the measurement noise it assumes, and the loop
    # tracks about as the unfiltered one does.
    start = np.array(scara.home)
    move = quintic(start, start + [0.3, -0.2, 0.05, 0.4], duration=0.3, rate_hz=1 / DT)

    def track(law):
        plant = TorquePlant(scara)
        plant.reset(start)
        law.reset(0.0, plant.q, plant.qd)
        errors = []
        for k, t in enumerate(move.times):
            reference = Reference(move.counts[k], move.velocity[k], move.acceleration[k])
            errors.append(reference.q - plant.q)
            plant.step(DT, law(t, plant.q, plant.qd, reference))
        return np.array(errors)

    plain = track(PDInverseDynamics(scara))
    baseline = PDInverseDynamics(scara)
    kalman = AdaptiveKalmanFilter.joints(4, DT)
    filtered = track(DOBController(baseline, DisturbanceObserver(baseline.arm, 50.0), kalman))
    # The plain loop's error is the held torque's, O(dt); the observer's sums add errors of
    # the same order, not the millimetres a misaligned input or a wrong gain would.
    assert np.abs(filtered).max() < 3 * np.abs(plain).max()
    assert np.abs(kalman.innovation).max() < 1e-4 * np.sqrt(kalman.R.max())


def spinning_estimate_error(scara, dt, T=0.2):
    """A constant disturbance on the SCARA spinning under a held torque pattern: the
    largest miss of the estimate against the discrete lag ``d (1 - (1 - L dt)^k)``."""
    L = 30.0
    d = np.array([0.4, -0.3, 0.5, 0.2])
    plant = TorquePlant(scara, disturbance=Disturbance(offset=d))
    plant.reset(scara.home, qd=[2.0, -3.0, 0.0, 4.0])
    observer = DisturbanceObserver(plant.arm, L)
    observer.reset(0.0, plant.q, plant.qd)
    hold = plant.arm.gravity(plant.q)
    miss = 0.0
    for k in range(1, int(round(T / dt)) + 1):
        tau = hold + np.array([1.0, -0.5, 0.0, 0.3]) * math.sin(20 * k * dt)
        plant.step(dt, tau)
        estimate = observer.update(k * dt, plant.q, plant.qd, tau)
        miss = max(miss, np.abs(estimate - d * (1 - (1 - L * dt) ** k)).max())
    return miss


def test_on_a_spinning_arm_the_estimate_is_the_lag_to_second_order_in_the_step(scara):
    # The speeds make C^T q' large; the trapezoidal sum of the drift is second order, so
    # halving the step quarters the miss (a wrong Coriolis term would leave a miss that
    # does not shrink).
    coarse, fine = spinning_estimate_error(scara, 2e-3), spinning_estimate_error(scara, 1e-3)
    assert fine < coarse / 3
    assert fine < 0.01 * 0.2            # 1 % of the smallest disturbance
