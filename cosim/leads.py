"""The firmware's feedforward terms that come from each axis's model: the acceleration lead
of its speed feedforward and its friction feedforward.

``options.feedforward_accel_s = "auto"`` (the scenarios' default) takes, per axis, the speed
loop's lag behind a ramp of its reference plus one position period
(:func:`feedforward_leads`); the speed loop is the tuner's model of the axis
(:mod:`reference.tuning`) on the arm's largest inertia over the workspace
(:func:`joint_inertia`, from the rigid-body model of :mod:`plant.arm`).

``options.friction_feedforward`` (on by default with the firmware's feedforward) writes each
axis's ``TRQ_FF`` with the planned direction's Coulomb friction in the speed loop's output
units (:func:`friction_offsets`): without it, a joint that turns back stands still until the
speed loop's integrator has swung through twice that friction.
"""

import itertools

import numpy as np

from reference import tuning


__all__ = ["GRID_POINTS", "joint_inertia", "feedforward_leads", "friction_offsets"]

#: Poses per joint of the grid over the workspace on which the inertia is taken.
GRID_POINTS = 5


def joint_inertia(robot, *, points=GRID_POINTS):
    """Largest diagonal of the arm's joint-space inertia (payload on, rotors off) over a
    grid of ``points`` positions per joint spanning its range, and at home.

    Returns
    -------
    numpy.ndarray, shape (dof,)
        kg m^2 (revolute) or kg (prismatic).
    """
    from plant.arm import ArmModel

    arm = ArmModel(robot, payload=True, armature=False)
    grids = [np.linspace(j.position_min, j.position_max, points) for j in robot.joints]
    diag = np.diag(arm.inertia(robot.home))
    for q in itertools.product(*grids):
        diag = np.maximum(diag, np.diag(arm.inertia(q)))
    return diag


_INERTIA = {}


def feedforward_leads(robot, plan, gains, *, current_full_scale=None):
    """Per axis, the acceleration lead (s) of the firmware's speed feedforward that
    ``options.feedforward_accel_s = "auto"`` takes.

    It is the speed loop's lag behind a ramp of its reference
    (:func:`reference.tuning.loop_lag` on the tuner's model of the axis, with the arm's
    largest inertia over the workspace, :func:`joint_inertia`, and the axis's gains) plus
    one position period: a sample's feedforward is the speed over the period that ends at
    it (half a period old) and the speed reference holds it over the period after it (half
    a period more).

    Parameters
    ----------
    robot : description.robot.Robot
    plan : description.plan.ICPlan
    gains : sequence of firmware_model.scenarios.AxisGains
        Register values, one per axis (``kp_cur``, ``ki_cur`` with the current loop).
    current_full_scale : float, optional
        Current at the ADC's full scale, A; needed with the current loop.

    Returns
    -------
    numpy.ndarray, shape (dof,)
    """
    key = repr(robot)       # the whole description: links, payload and joint ranges
    if key not in _INERTIA:
        _INERTIA[key] = joint_inertia(robot)
    axis = plan.axis
    leads = []
    for p, g in zip(tuning.axis_plants(robot, _INERTIA[key]), gains):
        if plan.current_loop:
            cplant = tuning.current_plant(p, plan, current_full_scale=current_full_scale)
            scale = 2.0 ** axis.cur_loop.scale_log2
            fc, _ = tuning.margins(cplant, g.kp_cur * scale, g.ki_cur * scale)
            splant = tuning.speed_plant(p, plan, current_loop_hz=fc,
                                        current_full_scale=current_full_scale)
        else:
            splant = tuning.speed_plant(p, plan)
        scale = 2.0 ** axis.spd_loop.scale_log2
        lag = tuning.loop_lag(splant, g.kp_spd * scale, g.ki_spd * scale)
        leads.append(max(0.0, lag) + 1.0 / plan.timer.pos_hz)
    return np.array(leads)


def friction_offsets(robot, plan, *, current_loop=False, current_full_scale=None,
                     dc_link_voltage=None):
    """Per axis, the speed loop's output that holds the joint's Coulomb friction: the
    magnitude of the firmware's friction feedforward (``TRQ_FF`` is this times the sign of
    the planned speed), as a float in the register's units.

    The joint's friction ``Fc`` (the robot file's ``coulomb_friction``) is
    ``Fc / (n eta)`` at the motor (``n`` the transmission, ``eta`` the gear efficiency), a
    current ``i = Fc / (n eta Kt)``: with the current loop, ``i / full_scale * 2047`` ADC
    counts; without it, the duty whose average voltage drives that current through the
    armature at standstill, ``R i / V_dc * duty_max`` (the back EMF at speed is the
    loop's to answer, as without feedforward).

    Parameters
    ----------
    robot : description.robot.Robot
    plan : description.plan.ICPlan
    current_loop : bool
    current_full_scale : float
        The current ADC's full scale, A (required with the current loop).
    dc_link_voltage : float, optional
        H-bridge supply, V; each motor's nominal voltage when not given (as the plant's).

    Returns
    -------
    numpy.ndarray, shape (dof,)
    """
    if current_loop and not (current_full_scale and current_full_scale > 0):
        raise ValueError(f"current_full_scale must be > 0 A with the current loop, got "
                         f"{current_full_scale!r}")
    duty_max = plan.axis.pwm.duty_max
    out = []
    for j in robot.joints:
        m = j.motor
        current = j.coulomb_friction / (j.transmission * j.gear_efficiency * m.torque_constant)
        if current_loop:
            out.append(current / current_full_scale * 2047)
        else:
            vdc = m.nominal_voltage if dc_link_voltage is None else float(dc_link_voltage)
            out.append(m.armature_resistance * current / vdc * duty_max)
    return np.array(out)
