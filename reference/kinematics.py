"""Float forward and inverse kinematics of the RV-M1 and the SCARA: the reference the IK
gateware is measured against.

It is written apart from the gateware on purpose. The forward kinematics multiplies the
homogeneous transforms of :meth:`description.robot.Robot.joint_frames` (no closed form);
the inverse kinematics is the textbook law-of-cosines solution with ``arccos`` (the
gateware uses no ``arccos``: it vectors ``(C, S)`` pairs through a CORDIC). Everything is
in SI units (m, rad) and vectorised: poses and joint vectors along the last axis, samples
along the rows.

Poses
    RV-M1: ``[x, y, z, pitch, roll]`` -- the tool point (m) and the tool axis's pitch from
    the horizontal (positive up) and roll about it (rad).
    SCARA: ``[x, y, z, yaw]`` -- the tool point (m) and the tool's yaw (rad).

Elbow
    ``elbow=+1`` or ``-1`` picks the sign of the elbow joint (RV-M1 J3, SCARA J2).
"""

from dataclasses import dataclass

import numpy as np

from description.robot import AXIS_CLEARANCE, POSE_NAMES


__all__ = ["AXIS_CLEARANCE", "POSE_NAMES", "IKSolution", "forward", "inverse",
           "tool_position", "wrap"]



@dataclass(frozen=True)
class IKSolution:
    """Result of :func:`inverse`.

    Attributes
    ----------
    q : ndarray, shape (..., dof)
        Joint positions, rad or m; revolute joints wrapped to [-pi, pi). Meaningless
        where ``out_of_reach``.
    out_of_reach : ndarray of bool, shape (...)
        The pose has no solution (beyond the arm's reach, inside its dead zone, or the
        tool point within :data:`AXIS_CLEARANCE` of the J1 axis).
    joint_limit : ndarray of bool, shape (..., dof)
        The solution exists but this joint is outside its range.
    """

    q: np.ndarray
    out_of_reach: np.ndarray
    joint_limit: np.ndarray

    @property
    def ok(self):
        """Reachable and inside every joint range, shape (...)."""
        return ~self.out_of_reach & ~self.joint_limit.any(axis=-1)


def wrap(angle):
    """Wrap radians into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _rotation(axis, angle):
    """Rotation matrices about a signed principal axis, shape (..., 3, 3)."""
    sign = -1.0 if axis.startswith("-") else 1.0
    k = "xyz".index(axis[-1])
    c, s = np.cos(sign * angle), np.sin(sign * angle)
    i, j = [(1, 2), (2, 0), (0, 1)][k]
    r = np.zeros(np.shape(angle) + (3, 3))
    r[..., k, k] = 1.0
    r[..., i, i] = c
    r[..., j, j] = c
    r[..., i, j] = -s
    r[..., j, i] = s
    return r


def _chain(robot, q):
    """Tool rotation (..., 3, 3) and tool point (..., 3) from the joint frames."""
    q = np.asarray(q, dtype=float)
    frames, tool = robot.joint_frames()
    rot = np.broadcast_to(np.eye(3), q.shape[:-1] + (3, 3)).copy()
    pos = np.zeros(q.shape[:-1] + (3,))
    for joint, frame, qi in zip(robot.joints, frames, np.moveaxis(q, -1, 0)):
        pos = pos + rot @ np.asarray(frame.origin)
        if joint.kind == "revolute":
            rot = rot @ _rotation(frame.axis, qi)
        else:
            unit = np.zeros(3)
            unit["xyz".index(frame.axis[-1])] = -1.0 if frame.axis.startswith("-") else 1.0
            pos = pos + (rot @ unit) * qi[..., None]
    pos = pos + rot @ np.asarray(tool)
    return rot, pos


def tool_position(robot, q):
    """Tool point (m), shape (..., 3), for joint positions ``q`` (..., dof)."""
    return _chain(robot, q)[1]


def forward(robot, q):
    """Pose (see the module docstring) for joint positions ``q``, shape (..., dof)."""
    rot, pos = _chain(robot, q)
    if robot.kinematics == "rvm1":
        # Pitch and roll are read in the vertical plane through the tool point (the plane
        # the IK puts the arm in): undo that plane's azimuth, then the tool rotation is
        # Ry(-pitch) Rx(roll), pitch over the full turn.
        azimuth = np.arctan2(pos[..., 1], pos[..., 0])
        local = np.swapaxes(_rotation("z", azimuth), -1, -2) @ rot
        pitch = np.arctan2(local[..., 2, 0], local[..., 0, 0])
        roll = np.arctan2(-local[..., 1, 2], local[..., 1, 1])
        return np.concatenate([pos, pitch[..., None], roll[..., None]], axis=-1)
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    return np.concatenate([pos, yaw[..., None]], axis=-1)


def _two_link(a, b, u, v, elbow):
    """Planar arm with links ``a``, ``b`` reaching ``(u, v)``: (shoulder, elbow, reachable).

    The elbow angle is the second link relative to the first, counter-clockwise positive.
    """
    d2 = u * u + v * v
    c = (d2 - a * a - b * b) / (2 * a * b)
    reachable = np.abs(c) <= 1.0
    elbow_angle = elbow * np.arccos(np.clip(c, -1.0, 1.0))
    shoulder = np.arctan2(v, u) - np.arctan2(b * np.sin(elbow_angle), a + b * np.cos(elbow_angle))
    return shoulder, elbow_angle, reachable


def inverse(robot, pose, elbow=1):
    """Joint positions reaching ``pose``.

    Parameters
    ----------
    robot : Robot
    pose : array-like, shape (..., 5) for the RV-M1, (..., 4) for the SCARA
        See the module docstring; m and rad.
    elbow : {1, -1}
        Sign of the elbow joint (RV-M1 J3, SCARA J2).

    Returns
    -------
    IKSolution
    """
    if elbow not in (1, -1):
        raise ValueError(f"elbow must be +1 or -1, not {elbow!r}")
    pose = np.asarray(pose, dtype=float)
    names = POSE_NAMES[robot.kinematics]
    if pose.shape[-1] != len(names):
        raise ValueError(f"a {robot.kinematics} pose has {len(names)} coordinates "
                         f"({', '.join(names)}), not {pose.shape[-1]}")
    x, y, z = pose[..., 0], pose[..., 1], pose[..., 2]
    radius = np.hypot(x, y)
    with np.errstate(invalid="ignore"):
        if robot.kinematics == "rvm1":
            pitch, roll = pose[..., 3], pose[..., 4]
            l2, l3 = robot.length("upper_arm"), robot.length("forearm")
            tool = robot.tool_length
            q1 = np.arctan2(y, x)
            rw = radius - tool * np.cos(pitch)
            zw = z - robot.length("shoulder_height") - tool * np.sin(pitch)
            # The forearm folds down for positive J3: the planar elbow angle is -J3.
            shoulder, bend, reachable = _two_link(l2, l3, rw, zw, -elbow)
            q2, q3 = shoulder, -bend
            q4 = q2 - q3 - pitch
            q = np.stack([q1, q2, q3, q4, roll], axis=-1)
        else:
            yaw = pose[..., 3]
            l1, l2 = robot.length("link1"), robot.length("link2")
            q1, q2, reachable = _two_link(l1, l2, x, y, elbow)
            q3 = robot.length("base_height") - robot.tool_length - z
            q4 = q1 + q2 - yaw
            q = np.stack([q1, q2, q3, q4], axis=-1)
    revolute = np.array([j.kind == "revolute" for j in robot.joints])
    q = np.where(revolute, wrap(q), q)
    out_of_reach = ~reachable | (radius < robot.axis_clearance) | np.isnan(pose).any(axis=-1)
    with np.errstate(invalid="ignore"):
        joint_limit = ~out_of_reach[..., None] & ((q < robot.position_min)
                                                  | (q > robot.position_max))
    return IKSolution(q=q, out_of_reach=out_of_reach, joint_limit=joint_limit)
