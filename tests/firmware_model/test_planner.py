"""Trajectory planner: sample rate, synchronized trapezoids, quintic boundary conditions,
square waves and Cartesian paths solved point by point."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_model import planner
from reference.kinematics import forward, inverse
from firmware_model.planner import (
    JointLimits, LimitExceeded, PlannerError, UnreachablePathPoint,
)
from description.robot import load_robot
from hdl.timers import LoopTimer


#: Seed 003's position-loop rate, from the IC's own timer.
RATE = LoopTimer().pos_hz
DT = 1.0 / RATE

#: Seed 003 step test and PTP move.
START_DEG = np.array([9.0, 40.0, 60.0, 45.0, 10.0])
RAMP, MOVE = 0.256, 1.0
LINE = ((200.0, 100.0, 400.0), (300.0, 0.0, 300.0))
CIRCLE_CENTRE, CIRCLE_RADIUS = (220.0, 200.0, 300.0), 50.0
#: Tool orientation of the Cartesian tests (deg): one at which the whole path is reachable.
ORIENTATION = (-60.0, 0.0)


@pytest.fixture(scope="module")
def robot():
    return load_robot("rvm1")


@pytest.fixture(scope="module")
def ptp(robot):
    start = planner.joint_counts(robot, np.radians(START_DEG))
    end = start + planner.joint_counts(robot, np.radians([-72.74, 23.5, 32.16, -56.72, -71.18]))
    return start, end


def check_sampling(traj, duration):
    np.testing.assert_allclose(np.diff(traj.times), DT, rtol=1e-12)
    assert traj.times[0] == 0.0 and traj.rate_hz == RATE
    assert duration <= traj.duration < duration + DT
    assert traj.counts.shape == (len(traj.times), traj.dof)


def test_trapezoid_is_synchronized_monotone_and_peaks_at_the_formula(ptp):
    start, end = ptp
    traj = planner.trapezoid(start, end, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                             rate_hz=RATE)
    check_sampling(traj, MOVE)
    distance = end - start
    steps = np.diff(traj.counts, axis=0) * np.sign(distance)
    assert np.all(steps >= 0)                                         # monotone
    # Every joint leaves at the first sample and arrives at the same sample.
    moving = np.abs(traj.counts - start) > 0
    assert np.all(moving[1]) and not np.any(moving[0])
    arrived = np.all(traj.counts == end, axis=1)
    first = np.argmax(arrived)
    assert np.all(arrived[first:]) and traj.times[first] >= MOVE > traj.times[first - 1]
    # Plateau speed: the distance over the move less half of both ramps.
    peak = distance / (MOVE - RAMP)
    cruise = (traj.times[1:] > RAMP + DT) & (traj.times[1:] < MOVE - RAMP - DT)
    np.testing.assert_allclose(steps[cruise] / DT, np.broadcast_to(np.abs(peak),
                                                                   steps[cruise].shape))
    np.testing.assert_allclose(np.abs(traj.velocity).max(axis=0), np.abs(peak))
    np.testing.assert_allclose(traj.velocity[[0, -1]], 0.0)
    np.testing.assert_allclose(np.abs(traj.acceleration).max(axis=0), np.abs(peak) / RAMP)


@pytest.mark.parametrize("kwargs, match", [
    (dict(accel_time=0.6, decel_time=0.5, total_time=1.0),
     r"accel_time \+ decel_time = 1.1 s must be <= total_time = 1 s"),
    (dict(accel_time=0.0, decel_time=0.5, total_time=1.0),
     r"accel_time must be a finite number > 0, not 0.0"),
    (dict(accel_time=0.2, decel_time=0.2, total_time=float("inf")),
     r"total_time must be a finite number > 0, not inf"),
])
def test_trapezoid_rejects_bad_timing(ptp, kwargs, match):
    with pytest.raises(PlannerError, match=match):
        planner.trapezoid(*ptp, rate_hz=RATE, **kwargs)


def test_endpoint_errors_name_the_value(ptp):
    start, end = ptp
    with pytest.raises(PlannerError, match=r"end must have 5 values \(one per joint\), got 4"):
        planner.quintic(start, end[:4], duration=MOVE, rate_hz=RATE)
    with pytest.raises(PlannerError, match=r"start\[2\] must be a finite number, not nan"):
        planner.quintic([0, 0, math.nan, 0, 0], end, duration=MOVE, rate_hz=RATE)


def test_limits_name_the_joint(robot, ptp):
    start, end = ptp
    limits = JointLimits.from_robot(robot)
    planner.trapezoid(start, end, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                      rate_hz=RATE, limits=limits)
    # Twice the seed move in a tenth of the time needs more than J1's motor gives.
    fast = start + 20 * (end - start)
    with pytest.raises(LimitExceeded, match=r"J1: peak speed .* counts/s exceeds its limit "):
        planner.trapezoid(start, fast, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                          rate_hz=RATE, limits=limits)
    tight = JointLimits(names=robot.joint_names, accel=np.abs(end - start))
    with pytest.raises(LimitExceeded, match=r"J1: peak acceleration .* counts/s\^2 exceeds"):
        planner.quintic(start, end, duration=MOVE, rate_hz=RATE, limits=tight)


def test_quintic_boundary_velocity_and_acceleration_are_zero(ptp):
    start, end = ptp
    traj = planner.quintic(start, end, duration=MOVE, rate_hz=RATE)
    check_sampling(traj, MOVE)
    distance = end - start
    np.testing.assert_array_equal(traj.counts[0], start)
    np.testing.assert_allclose(traj.counts[-1], end)
    for arr in (traj.velocity, traj.acceleration):
        np.testing.assert_allclose(arr[[0, -1]], 0.0, atol=1e-9 * np.abs(distance).max())
    assert np.all(np.diff(traj.counts, axis=0) * np.sign(distance) >= 0)
    # The analytic speed matches the sampled positions within the central-difference
    # error dt^2/6 * max|q'''|, and q''' of the quintic peaks at 60 D / T^3.
    numeric = np.gradient(traj.counts, DT, axis=0)[1:-1]
    bound = DT ** 2 / 6 * 60 * np.abs(distance) / MOVE ** 3
    assert np.all(np.abs(numeric - traj.velocity[1:-1]) <= bound)
    # Peak speed at mid-move: 15/8 of the mean speed.
    np.testing.assert_allclose(np.abs(traj.velocity).max(axis=0),
                               15 / 8 * np.abs(distance) / MOVE, rtol=1e-5)


def test_square_wave_alternates_every_half_period(robot):
    start = planner.joint_counts(robot, np.radians(START_DEG))
    amplitude = planner.joint_counts(robot, np.radians(np.full(robot.dof, 3.0)))
    period, delay, duration = 2.0, 0.5, 4.0
    traj = planner.square_wave(start, amplitude, period=period, duration=duration,
                               rate_hz=RATE, delay=delay)
    check_sampling(traj, duration)
    before = traj.times < delay
    high = ~before & (((traj.times - delay) // (period / 2)) % 2 == 0)
    low = ~before & ~high
    assert np.all(traj.counts[before] == start)
    assert np.all(traj.counts[high] == start + amplitude)
    assert np.all(traj.counts[low] == start - amplitude)
    assert high.any() and low.any()


def test_joined_trajectories_keep_the_sample_rate(ptp):
    start, end = ptp
    out = planner.trapezoid(start, end, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                            rate_hz=RATE)
    back = planner.trapezoid(end, start, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                             rate_hz=RATE)
    both = out.then(planner.hold(end, duration=MOVE, rate_hz=RATE)).then(back)
    np.testing.assert_allclose(np.diff(both.times), DT, rtol=1e-9)
    np.testing.assert_allclose(both.final, start)
    assert both.velocity is not None and both.cartesian is None


def counting(ik):
    calls = []

    def wrapped(pose):
        calls.append(tuple(pose))
        return ik(pose)
    return wrapped, calls


def test_line_is_solved_point_by_point_and_stays_on_the_line(robot):
    ik, calls = counting(planner.float_ik(robot))
    points = 100
    traj = planner.cartesian_line(*LINE, points=points, duration=MOVE, ik=ik, rate_hz=RATE,
                                  orientation=ORIENTATION)
    check_sampling(traj, MOVE)
    assert len(calls) == points and calls[0][3:] == ORIENTATION
    start, end = np.array(LINE)
    np.testing.assert_allclose(traj.cartesian[[0, -1]], [start, end])
    direction = (end - start) / np.linalg.norm(end - start)
    rel = traj.cartesian - start
    off_line = rel - np.outer(rel @ direction, direction)
    np.testing.assert_allclose(off_line, 0.0, atol=1e-9)
    # The joint commands at the ends are the IK solutions of the ends.
    for sample, point in ((0, start), (-1, end)):
        q = traj.counts[sample] / planner.joint_counts(robot, np.ones(robot.dof))
        np.testing.assert_allclose(forward(robot, q)[:3] * 1e3, point, atol=1e-6)


def test_circle_closes_on_its_first_point(robot):
    ik, calls = counting(planner.float_ik(robot))
    points, duration = 300, 3.0
    traj = planner.cartesian_circle(CIRCLE_CENTRE, CIRCLE_RADIUS, points=points,
                                    duration=duration, ik=ik, rate_hz=RATE,
                                    orientation=ORIENTATION)
    check_sampling(traj, duration)
    assert len(calls) == points
    np.testing.assert_allclose(traj.counts[-1], traj.counts[0])
    knots = np.array(calls)[:, :3]
    np.testing.assert_allclose(np.linalg.norm(knots - CIRCLE_CENTRE, axis=1), CIRCLE_RADIUS)
    # Between knots the command is a chord: never outside the circle, never further in
    # than the sagitta of one segment.
    radius = np.linalg.norm(traj.cartesian - CIRCLE_CENTRE, axis=1)
    sagitta = CIRCLE_RADIUS * (1 - math.cos(math.pi / points))
    assert np.all(radius <= CIRCLE_RADIUS + 1e-9)
    assert np.all(radius >= CIRCLE_RADIUS - sagitta - 1e-9)


def test_unreachable_point_is_named_before_any_motion(robot):
    far = (600.0, 0.0, 300.0)
    ik = planner.float_ik(robot)
    points = 10
    with pytest.raises(UnreachablePathPoint, match=r"point (\d) of 10 at \(x, y, z\) = "
                                                   r"\(.*\) mm has no IK solution: out of reach"
                       ) as info:
        planner.cartesian_line(LINE[0], far, points=points, duration=MOVE, ik=ik,
                               rate_hz=RATE, orientation=ORIENTATION)
    # It is the first point of the line that the reference cannot solve.
    line = np.linspace(LINE[0], far, points)
    pose = np.column_stack([line * 1e-3, np.tile(np.radians(ORIENTATION), (points, 1))])
    assert info.value.index == int(np.argmin(inverse(robot, pose).ok))
    np.testing.assert_allclose(info.value.point, line[info.value.index])


def test_driver_ik_passes_counts_and_elbow():
    seen = []

    def ik_request(pose, elbow):
        seen.append((pose, elbow))
        return SimpleNamespace(counts=(1, -2, 3))
    ik = planner.driver_ik(SimpleNamespace(ik_request=ik_request), elbow=-1)
    np.testing.assert_array_equal(ik(np.array([1.0, 2.0, 3.0])), [1.0, -2.0, 3.0])
    assert seen == [((1.0, 2.0, 3.0), -1)]


def test_path_input_errors(robot):
    ik = planner.float_ik(robot)
    with pytest.raises(PlannerError, match=r"points must be an integer >= 2, not 1"):
        planner.cartesian_line(*LINE, points=1, duration=MOVE, ik=ik, rate_hz=RATE)
    with pytest.raises(PlannerError, match=r"points_mm\[1\]\[2\] must be a finite number"):
        planner.cartesian_path([[0, 0, 0], [0, 0, math.nan]], duration=MOVE, ik=ik,
                               rate_hz=RATE)
    with pytest.raises(PlannerError, match=r"rate_hz must be a finite number > 0, not -1"):
        planner.hold([0.0], duration=MOVE, rate_hz=-1)


def test_feedforward_is_the_mean_speed_of_the_sample_period(robot, ptp):
    start, end = ptp
    traj = planner.trapezoid(start, end, accel_time=RAMP, decel_time=RAMP, total_time=MOVE,
                             rate_hz=RATE)
    ff = traj.feedforward()
    assert ff.shape == traj.counts.shape and np.all(ff[0] == 0)
    # Summed over the move the speeds give back the displacement, sample by sample.
    np.testing.assert_allclose(start + np.cumsum(ff, axis=0) / RATE, traj.counts, atol=1e-6)
    # Within a sample period of the profile's own speed (counts/s).
    dv = np.max(np.abs(np.diff(traj.velocity, axis=0)), axis=0)
    assert np.all(np.abs(ff[1:] - traj.velocity[1:]) <= dv + 1e-9)
    # The acceleration lead: the speeds' own backward difference, times the lead.
    lead = 0.008
    ff_lead = traj.feedforward(lead)
    np.testing.assert_allclose(ff_lead[1:] - ff[1:], lead * np.diff(ff, axis=0) * RATE,
                               atol=1e-6)
    # Where the speed held over the last two periods (the trapezoid's cruise) the lead
    # adds nothing.
    steady = np.all(np.abs(np.diff(traj.velocity, axis=0)) < 1e-9, axis=1)
    cruise = steady[1:] & steady[:-1]
    assert cruise.sum() > len(cruise) // 3
    np.testing.assert_allclose(ff_lead[2:][cruise], ff[2:][cruise], atol=1e-6)
    with pytest.raises(planner.PlannerError, match="accel_s must be a finite number >= 0"):
        traj.feedforward(-0.001)
    # A step has no finite speed: no feedforward, and joined trajectories keep that.
    step = planner.square_wave(start, 100.0, period=1.0, duration=2.0, rate_hz=RATE)
    assert not step.smooth and not np.any(step.feedforward())
    joined = step.then(planner.hold(step.final, duration=0.1, rate_hz=RATE))
    assert not joined.smooth and not np.any(joined.feedforward())
