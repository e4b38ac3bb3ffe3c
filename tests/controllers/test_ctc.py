"""Seed 001's controllers on the SCARA: the computed-torque law with an exact model gives the
linear error equation ``e'' + Kd e' + Kp e = 0``; PD leaves the weight on J3 as a sag
``G / Kp`` that the PID's integral removes; the torque-to-voltage adaptor is the armature
circuit's steady-state inverse."""

import numpy as np
import pytest

from controllers import ControllerConfigError, Reference, gains
from controllers.ctc import ComputedTorque
from controllers.drive import TorqueToVoltage
from controllers.joint import PD, PID
from cosim.lab.ctc import ideal_ctc_error, ideal_ctc_rms
from cosim.lab.loop import simulate
from description.robot import load_robot
from plant.arm import ArmModel
from plant.plant import Plant
from plant.torque import TorquePlant


KP, KD = 100.0, 10.0        # zeta = 0.5: an underdamped error with a closed form
E0 = np.array([0.1, -0.2, 0.05, 0.3])
V0 = np.array([0.5, 0.0, -0.2, 1.0])


@pytest.fixture(scope="module")
def scara():
    return load_robot("scara")


def hold(q):
    zero = np.zeros(len(q))
    return lambda t: Reference(np.asarray(q, dtype=float), zero, zero)


def underdamped(t, e0, ed0):
    """``e'' + KD e' + KP e = 0`` in closed form (KD^2 < 4 KP), e of shape (len(t), dof)."""
    w = np.sqrt(KP)
    zeta = KD / (2 * w)
    wd = w * np.sqrt(1 - zeta ** 2)
    t = np.asarray(t)[:, None]
    return np.exp(-zeta * w * t) * (e0 * np.cos(wd * t)
                                    + (ed0 + zeta * w * e0) / wd * np.sin(wd * t))


def zoh(e0, ed0, h, steps):
    """The same error equation with the commanded acceleration held over each sample h."""
    e, ed, out = e0.copy(), ed0.copy(), [e0.copy()]
    for _ in range(steps):
        a = -(KP * e + KD * ed)
        e, ed = e + h * ed + h * h / 2 * a, ed + h * a
        out.append(e)
    return np.array(out)


def ctc_run(robot, sample, duration=1.0):
    plant = TorquePlant(robot, payload=False)
    plant.reset(robot.home, qd=V0)
    controller = ComputedTorque(ArmModel(robot, payload=False), KP, KD)
    return simulate(plant, controller, hold(robot.home + E0), duration=duration,
                    sample=sample)


def test_the_error_equation_solution_is_the_closed_form():
    t = np.linspace(0.0, 1.0, 11)
    for e0, ed0 in ((1.0, 0.0), (-0.3, 2.0)):
        assert np.allclose(ideal_ctc_error(KP, KD, e0, ed0, t),
                           underdamped(t, np.array([e0]), np.array([ed0]))[:, 0],
                           rtol=0, atol=1e-12)


def test_the_rms_formula_is_the_integral_of_the_closed_form():
    """ideal_ctc_rms's finite-horizon Gramian against a quadrature of the closed form."""
    horizon, duration, step = 0.7, 1.0, 0.3
    t = np.linspace(0.0, horizon, 70001)
    e = step * underdamped(t, np.array([1.0]), np.array([0.0]))[:, 0]
    assert ideal_ctc_rms(KP, KD, [step], horizon, duration) == pytest.approx(
        np.sqrt(np.trapezoid(e ** 2, t) / duration), rel=1e-8)


def test_exact_ctc_decays_like_the_error_equation(scara):
    """From a nonzero error and speed on every joint, the sampled CTC follows the error
    equation's solution to within the half-sample delay of its zero-order hold, and that
    delay is the whole difference: the error is first order in the sample, and the same
    equation with the acceleration held over each sample is followed 100 times closer."""
    deviations = []
    for h in (2e-3, 1e-3):
        trace = ctc_run(scara, h)
        exact = underdamped(trace.t, E0, -V0)
        speed = np.abs(np.gradient(exact, trace.t, axis=0)).max()
        continuous = np.abs(trace.error - exact).max()
        sampled = np.abs(trace.error - zoh(E0, -V0, h, len(trace.t) - 1)).max()
        assert continuous <= h / 2 * speed
        assert sampled <= continuous / 100
        deviations.append(continuous)
    assert deviations[0] / deviations[1] == pytest.approx(2.0, rel=0.1)
    assert np.abs(trace.error[-1]).max() <= np.abs(E0).max() * np.exp(-KD / 2 * 1.0) * 2


def test_the_law_is_d_v_plus_h_plus_g(scara):
    arm = ArmModel(scara, payload=False, armature=True)
    controller = ComputedTorque(arm, [360.0, 200.0, 100.0, 50.0], [60.0, 30.0, 20.0, 10.0])
    rng = np.random.default_rng(1)
    q = scara.home + rng.uniform(-0.1, 0.1, 4)
    qd = rng.uniform(-1.0, 1.0, 4)
    ref = Reference(q + rng.uniform(-0.1, 0.1, 4), rng.uniform(-1, 1, 4),
                    rng.uniform(-1, 1, 4))
    v = ref.qdd + controller.kd * (ref.qd - qd) + controller.kp * (ref.q - q)
    expected = arm.inertia(q) @ v + arm.coriolis_centrifugal(q, qd) + arm.gravity(q)
    assert np.allclose(controller(0.0, q, qd, ref), expected, rtol=1e-12, atol=1e-9)


def test_a_mismatched_mass_leaves_the_error_the_mismatch_predicts(scara):
    """The quill J3 is decoupled and its weight constant: at rest the CTC's J3 torque
    ``m_model Kp e + G_model`` must equal the true holding force ``G``, so
    ``e = (G - G_model) / (m_model Kp)``."""
    extra = 0.5 * scara.joints[2].link.mass
    heavier = load_robot("scara", {
        "total_mass_kg": scara.total_mass + extra,
        "joints": {"J3": {"link": {"mass_kg": scara.joints[2].link.mass + extra}}}})
    model = ArmModel(heavier, payload=False)
    truth = ArmModel(scara, payload=False)
    plant = TorquePlant(scara, payload=False)
    trace = simulate(plant, ComputedTorque(model, 360.0, 60.0), hold(scara.home),
                     duration=3.0, sample=2e-3)
    g, g_model = truth.gravity(scara.home)[2], model.gravity(scara.home)[2]
    predicted = (g - g_model) / (model.inertia(scara.home)[2, 2] * 360.0)
    assert abs(predicted) > 1e-3
    assert trace.final_error[2] == pytest.approx(predicted, rel=1e-4)


def test_pd_sags_by_the_weight_over_kp_and_pid_removes_it(scara):
    arm = ArmModel(scara, payload=False)
    weight = arm.gravity(scara.home)        # the holding torque; only J3's is nonzero
    kp, kd, ki = 360.0, 60.0, 2000.0
    pd = simulate(TorquePlant(scara, payload=False), PD(kp, kd, dof=4), hold(scara.home),
                  duration=4.0, sample=2e-3)
    assert np.allclose(pd.final_error, weight / kp, rtol=1e-6, atol=1e-9)
    pid = PID(kp, ki, kd, dof=4)
    # J3 alone: m e''' + kd e'' + kp e' + ki e = 0 after the weight's step; its slowest
    # root sets how far the integral has come by the end.
    m = arm.inertia(scara.home)[2, 2]
    decay = -max(np.roots([m, kd, kp, ki]).real)
    duration = 8.0 / decay
    trace = simulate(TorquePlant(scara, payload=False), pid, hold(scara.home),
                     duration=duration, sample=2e-3)
    assert abs(trace.final_error[2]) < abs(weight[2] / kp) * 1e-2
    assert ki * pid.integral[2] == pytest.approx(weight[2], rel=1e-2)


def test_the_adaptor_is_the_armature_inverse_and_holds_the_quill(scara):
    adaptor = TorqueToVoltage(PD(0.0, 0.0, dof=4), scara)
    j3 = scara.joints[2]
    force_per_amp = j3.motor.torque_constant * j3.transmission
    qd = np.array([0.0, 0.0, 0.05, 0.0])
    v = adaptor.voltage(np.array([0.0, 0.0, 10.0, 0.0]), qd)
    assert v[2] == pytest.approx(j3.motor.armature_resistance * 10.0 / force_per_amp
                                 + j3.motor.back_emf_constant * j3.transmission * 0.05)
    assert adaptor.voltage(np.full(4, 1e6), np.zeros(4)) == pytest.approx(
        [j.motor.nominal_voltage for j in scara.joints])
    # CTC through the adaptor on the DC motors holds J3 with the current weight / (Kt n).
    plant = Plant(scara, payload=False, friction=False)
    model = ArmModel(scara, payload=False, armature=True)
    trace = simulate(plant, TorqueToVoltage(ComputedTorque(model, 360.0, 60.0), scara),
                     hold(scara.home), duration=0.2, sample=1e-3, substeps=6)
    assert trace.current[-1, 2] == pytest.approx(model.gravity(scara.home)[2]
                                                 / force_per_amp, rel=1e-3)


def test_bad_gains_and_a_voltage_controller_are_refused(scara):
    with pytest.raises(ControllerConfigError, match=r"^kd must be >= 0, got -1.0$"):
        PD(1.0, -1.0, dof=4)
    with pytest.raises(ControllerConfigError,
                       match=r"^ki must be a number or have 4 elements, got shape \(3,\)$"):
        PID(1.0, [1.0, 2.0, 3.0], 1.0, dof=4)
    with pytest.raises(ControllerConfigError, match=r"^kp must be > 0, got 0.0$"):
        ComputedTorque(ArmModel(scara), 0.0, 1.0)
    with pytest.raises(ControllerConfigError, match=r"^kp must be finite"):
        gains("kp", [1.0, np.nan, 1.0, 1.0], 4)
    voltage = TorqueToVoltage(PD(1.0, 1.0, dof=4), scara)
    with pytest.raises(ControllerConfigError,
                       match=r"^controller must command torque, not 'voltage'$"):
        TorqueToVoltage(voltage, scara)
