"""Trajectory planner: the Nios II program's part of seed 003, as pure functions.

Every planner samples its profile at the position-loop rate (``rate_hz``, the IC's
``timer.pos_hz``: one position command per position-loop tick) and returns a
:class:`JointTrajectory`. Joint quantities are encoder counts held as floats; they are
rounded only when written to the IC (:meth:`firmware_model.driver.ICDriver.write_setpoints`).

Profiles
    :func:`trapezoid` -- synchronized point-to-point move with constant acceleration and
    deceleration (seed 003: all joints start and stop together);
    :func:`quintic` -- fifth-order polynomial with zero boundary velocity and acceleration
    (seed 002);
    :func:`square_wave` -- the step test (seed 003: +/-3 deg, 2 s period);
    :func:`hold` -- stand still;
    :func:`cartesian_line`, :func:`cartesian_circle`, :func:`cartesian_path` -- Cartesian
    paths cut into points, each point solved by an IK callable (the IC's IK unit through
    :func:`driver_ik`, or the float reference through :func:`float_ik`), then interpolated
    linearly in joint space at the position-loop rate. All points are solved before the
    trajectory is returned, so an unreachable point stops the plan before any motion.

Sample ``k`` is at ``t = k / rate_hz``; a profile of duration ``T`` has samples
``k = 0 ... ceil(T * rate_hz)``, the last one at or just after ``T``, where every profile has
arrived.
"""

import math
from dataclasses import dataclass

import numpy as np

from description.errors import MotionICError
from reference.kinematics import inverse


__all__ = [
    "PlannerError", "UnreachablePathPoint", "LimitExceeded",
    "JointLimits", "JointTrajectory", "TrapezoidTiming",
    "sample_times", "trapezoid", "quintic", "square_wave", "hold",
    "solve_poses", "ramp_knots", "cartesian_path", "cartesian_line", "cartesian_circle",
    "joint_counts", "float_ik", "driver_ik",
]

#: Relative tolerance on ``duration * rate_hz`` being a whole number of samples, so that
#: a duration that is an exact multiple of the period does not get one spurious sample.
_SAMPLE_SLACK = 1e-9


class PlannerError(MotionICError, ValueError):
    """A planner input is missing, malformed or out of range; the message names it."""


class UnreachablePathPoint(PlannerError):
    """A point of a Cartesian path has no IK solution.

    Attributes
    ----------
    index : int
        Index of the point in the path (0-based).
    point : tuple of float
        Its coordinates, mm.
    """

    def __init__(self, message, index, point):
        super().__init__(message)
        self.index = index
        self.point = point


class LimitExceeded(PlannerError):
    """A profile needs more speed or acceleration than a joint allows."""


# ---------------------------------------------------------------------------- data

@dataclass(frozen=True)
class JointLimits:
    """Per-joint speed and acceleration limits, in counts/s and counts/s^2.

    Attributes
    ----------
    names : tuple of str
        Joint names, for the error messages.
    speed : ndarray, shape (dof,), or None
        Largest joint speed, counts/s.
    accel : ndarray, shape (dof,), or None
        Largest joint acceleration, counts/s^2.
    """

    names: tuple
    speed: np.ndarray | None = None
    accel: np.ndarray | None = None

    @classmethod
    def from_robot(cls, robot, *, accel=None):
        """Speed limits from the robot description: each motor's no-load speed at its
        nominal voltage (``V / Kb``), in encoder counts per second.

        Parameters
        ----------
        robot : description.robot.Robot
        accel : array-like, shape (dof,), optional
            Acceleration limits in counts/s^2 (the description has none).
        """
        speed = np.array([j.motor.nominal_voltage / j.motor.back_emf_constant
                          * j.encoder_counts_per_rev / (2 * math.pi) for j in robot.joints])
        return cls(names=robot.joint_names, speed=speed,
                   accel=None if accel is None else _vector("accel", accel, robot.dof))

    def check(self, peak_speed, peak_accel):
        """Raise :class:`LimitExceeded` naming the first joint over a limit."""
        for what, unit, peaks, limits in (("speed", "counts/s", peak_speed, self.speed),
                                          ("acceleration", "counts/s^2", peak_accel,
                                           self.accel)):
            if limits is None:
                continue
            if len(limits) != len(peaks):
                raise PlannerError(f"limits have {len(limits)} joints, the move has "
                                   f"{len(peaks)}")
            for name, peak, limit in zip(self.names, np.abs(peaks), limits):
                if peak > limit:
                    raise LimitExceeded(f"{name}: peak {what} {peak:.6g} {unit} exceeds its "
                                        f"limit {limit:.6g} {unit}")


@dataclass(frozen=True)
class JointTrajectory:
    """Position commands sampled at the position-loop rate.

    Attributes
    ----------
    times : ndarray, shape (T,)
        Sample instants, s, ``k / rate_hz``.
    counts : ndarray, shape (T, dof)
        Joint position commands, encoder counts (floats).
    rate_hz : float
        Sample rate, Hz.
    velocity : ndarray, shape (T, dof), or None
        Commanded joint speed, counts/s, where the profile defines it.
    acceleration : ndarray, shape (T, dof), or None
        Commanded joint acceleration, counts/s^2, where the profile defines it.
    cartesian : ndarray, shape (T, 3), or None
        Commanded tool point, mm (Cartesian paths).
    smooth : bool
        The commands follow a motion with a finite speed (not a step): see
        :meth:`feedforward`.
    """

    times: np.ndarray
    counts: np.ndarray
    rate_hz: float
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    cartesian: np.ndarray | None = None
    smooth: bool = True

    def feedforward(self, accel_s=0.0):
        """The speed feedforward of each sample, counts/s, shape (T, dof).

        Sample ``k``'s is the commanded motion's mean speed over the sample period that
        ends at it, ``v[k] = (counts[k] - counts[k - 1]) * rate_hz`` (0 for the first): the
        IC's own feedforward (``CTRL.ff = ic``) is the same difference of the rounded
        commands. For the trapezoid and quintic profiles it is their speed integrated over
        that period; for the Cartesian paths, whose joints move linearly between IK points,
        the slope of the segment. A step has no finite speed: a trajectory that is not
        :attr:`smooth` gives zeros, and the position loop alone answers it.

        ``accel_s`` (s, >= 0; a number, or one per joint) adds that many seconds of the
        planned acceleration, ``v[k] + accel_s * (v[k] - v[k - 1]) * rate_hz``: the speed
        loop follows a ramp of its reference with a lag, and this lead makes it up
        (acceleration feedforward through the speed reference, which the firmware alone
        can form).
        """
        if not self.smooth:
            return np.zeros_like(self.counts)
        lead = np.asarray(accel_s, dtype=float) if not isinstance(accel_s, str) else None
        if lead is None or lead.ndim > 1 or (lead.ndim == 1 and len(lead) != self.dof) \
                or not np.all(np.isfinite(lead)) or np.any(lead < 0):
            raise PlannerError(f"feedforward accel_s must be a finite number >= 0 s or one "
                               f"per joint ({self.dof}), got {accel_s!r}")
        speed = np.diff(self.counts, axis=0, prepend=self.counts[:1]) * self.rate_hz
        if not np.any(lead):
            return speed
        return speed + lead * np.diff(speed, axis=0, prepend=speed[:1]) * self.rate_hz

    @property
    def dof(self):
        return self.counts.shape[1]

    @property
    def duration(self):
        """Time of the last sample, s."""
        return float(self.times[-1])

    @property
    def final(self):
        """Last position command, counts, shape (dof,)."""
        return self.counts[-1].copy()

    def then(self, other):
        """This trajectory followed by ``other``, one sample period after the last sample.

        Optional arrays are kept only when both parts have them.
        """
        if other.rate_hz != self.rate_hz:
            raise PlannerError(f"cannot join trajectories sampled at {self.rate_hz} Hz and "
                               f"{other.rate_hz} Hz")
        if other.dof != self.dof:
            raise PlannerError(f"cannot join trajectories of {self.dof} and {other.dof} joints")
        n = len(self.times)

        def join(a, b):
            return None if a is None or b is None else np.concatenate([a, b])
        return JointTrajectory(
            times=np.arange(n + len(other.times)) / self.rate_hz,
            counts=np.concatenate([self.counts, other.counts]),
            rate_hz=self.rate_hz,
            velocity=join(self.velocity, other.velocity),
            acceleration=join(self.acceleration, other.acceleration),
            cartesian=join(self.cartesian, other.cartesian),
            smooth=self.smooth and other.smooth)


@dataclass(frozen=True)
class TrapezoidTiming:
    """Normalised timing of a synchronized trapezoid, shared by all joints.

    A joint moving ``D`` counts has speed ``D * peak`` (counts/s) on the plateau,
    acceleration ``D * peak / accel_time`` and deceleration ``D * peak / decel_time``.

    Attributes
    ----------
    accel_time, decel_time, total_time : float
        s.
    """

    accel_time: float
    decel_time: float
    total_time: float

    @property
    def peak(self):
        """Plateau speed per count of distance, 1/s: ``1 / (T - (ta + td) / 2)``."""
        return 1.0 / (self.total_time - 0.5 * (self.accel_time + self.decel_time))

    def fraction(self, t):
        """Distance covered, as a fraction of the move, at times ``t`` (array), and its
        first and second time derivatives."""
        ta, td, T, v = self.accel_time, self.decel_time, self.total_time, self.peak
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        rising = t < ta
        falling = t > T - td
        tail = T - t
        s = np.where(rising, 0.5 * v / ta * t ** 2,
                     np.where(falling, 1.0 - 0.5 * v / td * tail ** 2, v * (t - 0.5 * ta)))
        ds = np.where(rising, v / ta * t, np.where(falling, v / td * tail, v))
        dds = np.where(rising, v / ta, np.where(falling, -v / td, 0.0))
        done = np.asarray(t) >= T
        return s, np.where(done, 0.0, ds), np.where(done, 0.0, dds)


# ---------------------------------------------------------------------------- checks

def _positive(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
            or not math.isfinite(value) or value <= 0:
        raise PlannerError(f"{name} must be a finite number > 0, not {value!r}")
    return float(value)


def _vector(name, value, dof=None):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PlannerError(f"{name} must be a sequence of numbers, not {value!r}") from None
    if arr.ndim != 1 or len(arr) == 0:
        raise PlannerError(f"{name} must be a 1-D sequence of joint values, not shape "
                           f"{arr.shape}")
    if dof is not None and len(arr) != dof:
        raise PlannerError(f"{name} must have {dof} values (one per joint), got {len(arr)}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if len(bad):
        raise PlannerError(f"{name}[{bad[0]}] must be a finite number, not {float(arr[bad[0]])!r}")
    return arr


def _endpoints(start, end):
    start = _vector("start", start)
    return start, _vector("end", end, len(start))


def sample_times(duration, rate_hz):
    """Sample instants ``k / rate_hz`` covering ``[0, duration]``, s, shape (T,)."""
    duration = _positive("duration", duration)
    rate_hz = _positive("rate_hz", rate_hz)
    last = math.ceil(duration * rate_hz * (1 - _SAMPLE_SLACK))
    return np.arange(last + 1) / rate_hz


# ---------------------------------------------------------------------------- joint profiles

def trapezoid(start, end, *, accel_time, decel_time, total_time, rate_hz, limits=None):
    """Synchronized point-to-point move with a trapezoidal speed profile.

    Every joint accelerates for ``accel_time``, cruises, and decelerates for
    ``decel_time``, so all joints start and stop together at ``total_time``; a joint
    moving ``D`` counts peaks at ``D / (total_time - (accel_time + decel_time) / 2)``.

    Parameters
    ----------
    start, end : array-like, shape (dof,)
        Joint positions, counts.
    accel_time, decel_time, total_time : float
        s; ``accel_time + decel_time <= total_time`` (with equal ramps: each at most half
        the move).
    rate_hz : float
        Position-loop rate, Hz.
    limits : JointLimits, optional

    Returns
    -------
    JointTrajectory

    Raises
    ------
    PlannerError
        A time is not positive, the ramps do not fit in the move, or the endpoints are
        malformed.
    LimitExceeded
        A joint's peak speed or acceleration is over its limit.
    """
    start, end = _endpoints(start, end)
    ta = _positive("accel_time", accel_time)
    td = _positive("decel_time", decel_time)
    total = _positive("total_time", total_time)
    if ta + td > total:
        raise PlannerError(f"accel_time + decel_time = {ta + td:g} s must be <= total_time "
                           f"= {total:g} s (each ramp at most half the move when equal)")
    timing = TrapezoidTiming(ta, td, total)
    distance = end - start
    if limits is not None:
        limits.check(distance * timing.peak, distance * timing.peak / min(ta, td))
    times = sample_times(total, rate_hz)
    s, ds, dds = timing.fraction(times)
    return JointTrajectory(times=times, counts=start + np.outer(s, distance),
                           rate_hz=float(rate_hz), velocity=np.outer(ds, distance),
                           acceleration=np.outer(dds, distance))


def _quintic_fraction(s):
    """``10 s^3 - 15 s^4 + 6 s^5`` and its first two derivatives in ``s``."""
    return (s ** 3 * (10 + s * (-15 + 6 * s)),
            30 * s ** 2 * (1 + s * (-2 + s)),
            60 * s * (1 + s * (-3 + 2 * s)))


def quintic(start, end, *, duration, rate_hz, limits=None):
    """Quintic-polynomial move with zero velocity and acceleration at both ends (seed 002).

    ``q(t) = q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / duration``.

    Parameters
    ----------
    start, end : array-like, shape (dof,)
        Joint positions, counts.
    duration : float
        s.
    rate_hz : float
        Position-loop rate, Hz.
    limits : JointLimits, optional

    Returns
    -------
    JointTrajectory

    Raises
    ------
    PlannerError, LimitExceeded
    """
    start, end = _endpoints(start, end)
    duration = _positive("duration", duration)
    distance = end - start
    if limits is not None:
        # Peak speed at mid-move, peak acceleration where the jerk is zero.
        peak_accel_s = 0.5 - math.sqrt(3.0) / 6.0
        limits.check(distance * _quintic_fraction(0.5)[1] / duration,
                     distance * _quintic_fraction(peak_accel_s)[2] / duration ** 2)
    times = sample_times(duration, rate_hz)
    s = np.clip(times / duration, 0.0, 1.0)
    f, df, ddf = _quintic_fraction(s)
    return JointTrajectory(times=times, counts=start + np.outer(f, distance),
                           rate_hz=float(rate_hz),
                           velocity=np.outer(df / duration, distance),
                           acceleration=np.outer(ddf / duration ** 2, distance))


def square_wave(start, amplitude, *, period, duration, rate_hz, delay=0.0):
    """Square-wave position command around ``start`` (the seed 003 step test).

    The command is ``start`` until ``delay``, then ``start + amplitude`` for half a period
    and ``start - amplitude`` for the next half, and so on.

    Parameters
    ----------
    start : array-like, shape (dof,)
        Centre position, counts.
    amplitude : float or array-like, shape (dof,)
        Step amplitude per joint, counts.
    period, duration : float
        s.
    rate_hz : float
        Position-loop rate, Hz.
    delay : float
        s before the first step, >= 0.

    Returns
    -------
    JointTrajectory
    """
    start = _vector("start", start)
    amplitude = _vector("amplitude", np.broadcast_to(amplitude, start.shape))
    period = _positive("period", period)
    if not (isinstance(delay, (int, float)) and math.isfinite(delay) and delay >= 0):
        raise PlannerError(f"delay must be a finite number >= 0 s, not {delay!r}")
    times = sample_times(duration, rate_hz)
    phase = np.floor((times - delay) / (0.5 * period))
    sign = np.where(times < delay, 0.0, np.where(phase % 2 == 0, 1.0, -1.0))
    return JointTrajectory(times=times, counts=start + np.outer(sign, amplitude),
                           rate_hz=float(rate_hz), smooth=False)


def hold(position, *, duration, rate_hz, cartesian_mm=None):
    """Stand still at ``position`` (counts, shape (dof,)) for ``duration`` s.

    ``cartesian_mm`` (shape (3,)), when given, is repeated as the Cartesian command so that
    a hold can sit between Cartesian paths.
    """
    position = _vector("position", position)
    times = sample_times(duration, rate_hz)
    zeros = np.zeros((len(times), len(position)))
    cart = None
    if cartesian_mm is not None:
        cart = np.tile(_vector("cartesian_mm", cartesian_mm, 3), (len(times), 1))
    return JointTrajectory(times=times, counts=position + zeros, rate_hz=float(rate_hz),
                           velocity=zeros, acceleration=zeros.copy(), cartesian=cart)


# ---------------------------------------------------------------------------- Cartesian

def joint_counts(robot, q):
    """Joint positions (rad or m, shape (..., dof)) -> encoder counts (floats)."""
    return np.asarray(q, dtype=float) * [j.counts_per_joint_unit for j in robot.joints]


def float_ik(robot, elbow=1):
    """IK callable on the float reference :func:`reference.kinematics.inverse`.

    Returns
    -------
    callable
        ``ik(pose_mm_deg) -> counts`` (shape (dof,)); raises :class:`PlannerError` saying
        why a pose has no solution.
    """
    def ik(pose):
        pose = np.asarray(pose, dtype=float)
        si = np.concatenate([pose[:3] * 1e-3, np.radians(pose[3:])])
        sol = inverse(robot, si, elbow=elbow)
        if sol.out_of_reach:
            raise PlannerError("out of reach")
        if sol.joint_limit.any():
            bad = [name for name, b in zip(robot.joint_names, sol.joint_limit) if b]
            raise PlannerError(f"joint limit on {', '.join(bad)}")
        return joint_counts(robot, sol.q)
    return ik


def driver_ik(driver, elbow=1):
    """IK callable on the IC's IK unit through :class:`firmware_model.driver.ICDriver`.

    Returns
    -------
    callable
        ``ik(pose_mm_deg) -> counts`` (floats of the IC's integer counts); raises the
        driver's :class:`~firmware_model.driver.UnreachablePoint` on a flagged answer.
    """
    def ik(pose):
        return np.asarray(driver.ik_request(tuple(float(v) for v in pose), elbow).counts,
                          dtype=float)
    return ik


def solve_poses(poses, ik):
    """Joint counts of every pose, solved in order before anything moves.

    Parameters
    ----------
    poses : sequence of sequence of float
        ``x, y, z`` (mm) and the tool angles (deg) of each point.
    ik : callable
        ``ik(pose_mm_deg) -> counts``; raises ``ValueError`` for a pose without solution.

    Returns
    -------
    ndarray, shape (N, dof)

    Raises
    ------
    UnreachablePathPoint
        Naming the first point without a solution, its index and coordinates.
    """
    solved = []
    for i, pose in enumerate(poses):
        try:
            solved.append(np.asarray(ik(tuple(pose)), dtype=float))
        except ValueError as exc:
            point = tuple(float(v) for v in pose[:3])
            coords = ", ".join(f"{v:g}" for v in point)
            raise UnreachablePathPoint(
                f"point {i} of {len(poses)} at (x, y, z) = ({coords}) mm has no IK "
                f"solution: {exc}", i, point) from exc
    return np.array(solved)


def ramp_knots(n, duration, ramp_s=0.0):
    """The instants, s, at which a path of ``n`` equidistant points reaches each point when
    its pace ramps up over ``ramp_s`` from rest, holds, and ramps down over ``ramp_s`` to
    rest at ``duration`` (a trapezoid in the distance along the path; ``ramp_s = 0``: the
    constant pace ``i * duration / (n - 1)``, starting and stopping at once).

    Raises
    ------
    PlannerError
        ``ramp_s`` outside ``[0, duration / 2]``.
    """
    duration = _positive("duration", duration)
    if isinstance(ramp_s, bool) or not isinstance(ramp_s, (int, float, np.floating)) \
            or not math.isfinite(ramp_s) or not 0 <= ramp_s <= duration / 2:
        raise PlannerError(f"ramp_s must be within 0 to {duration / 2:g} s (half the "
                           f"move), not {ramp_s!r}")
    s = np.linspace(0.0, 1.0, n)
    if ramp_s == 0:
        return s * duration
    # Distance s(t) = 0.5 v t^2 / tr, then v (t - tr / 2), then mirrored; v = 1 / (T - tr).
    v = 1.0 / (duration - ramp_s)
    edge = 0.5 * v * ramp_s
    rising = np.sqrt(2.0 * s * ramp_s / v)
    falling = duration - np.sqrt(np.maximum(2.0 * (1.0 - s) * ramp_s / v, 0.0))
    knots = np.where(s <= edge, rising, np.where(s >= 1.0 - edge, falling,
                                                 s / v + 0.5 * ramp_s))
    knots[0], knots[-1] = 0.0, duration
    return knots


def cartesian_path(points_mm, *, duration, ik, rate_hz, orientation=(), ramp_s=0.0):
    """Tool-point path through ``points_mm``, traversed in ``duration``.

    Point ``i`` of ``N`` is reached at ``i * duration / (N - 1)`` (constant pace), or with
    ``ramp_s`` at the instants of :func:`ramp_knots` (the pace ramps up from rest and down
    to rest); between points the joints move linearly (in counts), and so does the
    Cartesian command. The points, the path's geometry, are the same either way.

    Parameters
    ----------
    points_mm : array-like, shape (N, 3)
        Tool points, mm, N >= 2.
    duration : float
        s.
    ik : callable
        ``ik(pose_mm_deg) -> counts``; raises ``ValueError`` for a pose without solution.
    rate_hz : float
        Position-loop rate, Hz.
    orientation : sequence of float
        Tool angles appended to every point (deg): ``pitch, roll`` (RV-M1), ``yaw`` (SCARA).
    ramp_s : float
        s of the pace's ramps at each end, within ``[0, duration / 2]``.

    Returns
    -------
    JointTrajectory
        With ``cartesian``.

    Raises
    ------
    UnreachablePathPoint
        Naming the first point without a solution, its index and coordinates.
    """
    points = np.asarray(points_mm, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
        raise PlannerError(f"points_mm must have shape (N >= 2, 3), not {points.shape}")
    bad = np.argwhere(~np.isfinite(points))
    if len(bad):
        i, c = bad[0]
        raise PlannerError(f"points_mm[{i}][{c}] must be a finite number, not "
                           f"{float(points[i, c])!r}")
    orientation = tuple(float(a) for a in orientation)
    duration = _positive("duration", duration)
    knots = ramp_knots(len(points), duration, ramp_s)
    solved = solve_poses([(*p, *orientation) for p in points], ik)
    times = sample_times(duration, rate_hz)
    t = np.clip(times, 0.0, duration)
    counts = np.column_stack([np.interp(t, knots, solved[:, j]) for j in range(solved.shape[1])])
    cart = np.column_stack([np.interp(t, knots, points[:, c]) for c in range(3)])
    return JointTrajectory(times=times, counts=counts, rate_hz=float(rate_hz), cartesian=cart)


def cartesian_line(start_mm, end_mm, *, points, duration, ik, rate_hz, orientation=(),
                   ramp_s=0.0):
    """Straight line from ``start_mm`` to ``end_mm`` cut into ``points`` equidistant points
    (both ends included), see :func:`cartesian_path`."""
    start = _vector("start_mm", start_mm, 3)
    end = _vector("end_mm", end_mm, 3)
    n = _count("points", points, 2)
    return cartesian_path(np.linspace(start, end, n), duration=duration, ik=ik,
                          rate_hz=rate_hz, orientation=orientation, ramp_s=ramp_s)


def cartesian_circle(centre_mm, radius_mm, *, points, duration, ik, rate_hz, orientation=(),
                     start_angle_deg=0.0, ramp_s=0.0):
    """Full circle in the horizontal plane through ``centre_mm`` (counter-clockwise seen
    from above), cut into ``points`` equidistant points and closed back on the first one
    (which is not solved twice), see :func:`cartesian_path`."""
    centre = _vector("centre_mm", centre_mm, 3)
    radius = _positive("radius_mm", radius_mm)
    n = _count("points", points, 3)
    angles = math.radians(start_angle_deg) + 2 * math.pi * np.arange(n) / n
    ring = centre + radius * np.column_stack([np.cos(angles), np.sin(angles), np.zeros(n)])
    cache = {}

    def once(pose):
        key = tuple(pose)
        if key not in cache:
            cache[key] = ik(pose)
        return cache[key]
    return cartesian_path(np.vstack([ring, ring[:1]]), duration=duration, ik=once,
                          rate_hz=rate_hz, orientation=orientation, ramp_s=ramp_s)


def _count(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise PlannerError(f"{name} must be an integer >= {minimum}, not {value!r}")
    return int(value)
