"""The acceleration lead of the firmware's speed feedforward, from each axis's model.

``options.feedforward_accel_s = "auto"`` (the scenarios' default) takes, per axis, the speed
loop's lag behind a ramp of its reference plus one position period
(:func:`feedforward_leads`); the speed loop is the tuner's model of the axis
(:mod:`reference.tuning`) on the arm's largest inertia over the workspace
(:func:`joint_inertia`, from the rigid-body model of :mod:`plant.arm`).
"""

import itertools

import numpy as np

from reference import tuning


__all__ = ["GRID_POINTS", "joint_inertia", "feedforward_leads"]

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
    key = (robot.name, tuple((j.name, j.position_min, j.position_max) for j in robot.joints),
           repr(robot))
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
