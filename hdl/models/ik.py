"""Bit-true integer model of :class:`hdl.ik.IK` (see its module docstring for the maths).

:func:`solve_raw` does in Python integers what the gateware does between ``start`` and
``done``, with the constants of the same :class:`hdl.ik.IKPlan`; :func:`encode_pose`
converts a pose in mm and degrees to the raw port values.
"""

import math
from dataclasses import dataclass

from hdl.cordic import CordicMode
from hdl.fixed import Rounding, shift_round
from hdl.ik import ANGLE_IO_BITS, LENGTH_FORMAT, IKPlan
from .cordic import cordic, isqrt


__all__ = ["IKRaw", "encode_pose", "solve_raw"]


@dataclass(frozen=True)
class IKRaw:
    """What the gateware shows with ``done`` (raw integers)."""
    counts: tuple
    position: tuple
    out_of_reach: bool
    joint_limit: tuple


def _wrap(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


def encode_pose(plan, pose):
    """Raw port values ``(x, y, z, angle...)`` of a pose in mm and degrees.

    Lengths are rounded to :data:`hdl.ik.LENGTH_FORMAT`, angles to the 32-bit binary angle
    (wrapped to one turn). Raises ``ValueError`` naming the coordinate for NaN or a length
    outside the format.
    """
    from description.robot import POSE_NAMES
    names = POSE_NAMES[plan.kinematics]
    if len(pose) != len(names):
        raise ValueError(f"a {plan.kinematics} pose has {len(names)} coordinates "
                         f"({', '.join(names)}), not {len(pose)}")
    raw = []
    for name, value in zip(names, pose):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, not {value!r}")
        if name in ("x", "y", "z"):
            r, overflow = LENGTH_FORMAT.to_raw(value)
            if overflow:
                raise ValueError(f"{name} = {value!r} mm does not fit the input format "
                                 f"{LENGTH_FORMAT}: allowed range is "
                                 f"[{LENGTH_FORMAT.min}, {LENGTH_FORMAT.max}] mm")
            raw.append(r)
        else:
            turn = 1 << ANGLE_IO_BITS
            raw.append(_wrap(math.floor(value / 360.0 * turn + 0.5), ANGLE_IO_BITS))
    return tuple(raw)


def solve_raw(plan, x, y, z, *angles, elbow=0, probe=None):
    """One IK request.

    Parameters
    ----------
    plan : IKPlan
    x, y, z : int
        Raw :data:`hdl.ik.LENGTH_FORMAT` inputs.
    *angles : int
        Raw 32-bit BAM inputs: ``pitch, roll`` (RV-M1) or ``yaw`` (SCARA).
    elbow : {0, 1}
        The ``elbow`` port.
    probe : callable, optional
        ``probe(**values)`` receives the intermediate words by name (what
        :mod:`cosim.wordlength` measures the ranges of), before any wrap to their widths:
        ``x``, ``y`` (the CORDIC inputs), on the RV-M1 ``rk``, ``zk``, ``u``, ``v`` (the
        wrist point), then ``c``, ``radicand``, ``s_arm``, ``c_arm``,
        ``b_arm``, each joint's ``angle`` and ``counts``, and every CORDIC's internal
        ``cordic_x``, ``cordic_y`` and ``cordic_z`` words (each micro-rotation's).

    Returns
    -------
    IKRaw
    """
    if not isinstance(plan, IKPlan):
        raise TypeError(f"plan must be an IKPlan, not {plan!r}")
    ab, xw, cp = plan.angle_bits, plan.xy_width, plan.cordic
    to_internal = lambda a, extra=0: _wrap(
        shift_round(a, ANGLE_IO_BITS - ab - extra, Rounding.NEAREST), ab + extra)
    zf = cp.z_in_frac_bits
    wrap_xy = lambda v: _wrap(v, xw)
    limit = plan.coarse_raw
    fits = lambda v: -limit <= v < limit
    if plan.kinematics == "rvm1":
        z = z - plan.height_raw                  # height above the shoulder
        far = not (fits(x) and fits(y) and fits(z))
        if far:                      # replaced by a harmless target, as in the gateware
            x, y, z = 0, 0, 0
    else:
        far = not (fits(x) and fits(y))
        if far:
            x, y = 0, 0
    if probe is not None:
        probe(x=x, y=y)
        words = []

        def cordic_(*args):
            result = cordic(*args, trace=words)
            for xs, ys, zs in words:
                probe(cordic_x=xs, cordic_y=ys, cordic_z=zs)
            words.clear()
            return result
    else:
        cordic_ = cordic
    xc, yc = wrap_xy(x), wrap_xy(y)
    q = [0] * plan.dof
    prism = 0
    if plan.kinematics == "rvm1":
        pitch, roll = (to_internal(a) for a in angles)
        pitch_fine = to_internal(angles[0], zf)
        ang = pitch
        g = cp.xy_guard
        base = cordic_(cp, CordicMode.VECTOR, xc, yc)
        rk, q[0] = base.x, base.z
        tool = cordic_(cp, CordicMode.ROTATE, plan.tool_raw, 0, pitch_fine)
        zk = (z * plan.k_const) >> (plan.k_shift - g)
        u, v = rk - tool.x, zk - tool.y
        near_axis = rk < plan.axis_raw
        phi = cordic_(cp, CordicMode.VECTOR, wrap_xy(u >> plan.wrist_cordic_shift),
                     wrap_xy(v >> plan.wrist_cordic_shift)).z
        su, sv = u >> plan.square_shift, v >> plan.square_shift
        if probe is not None:
            probe(rk=rk, zk=zk, u=u, v=v)
    else:
        (ang,) = (to_internal(a) for a in angles)
        near_axis = False
        phi = cordic_(cp, CordicMode.VECTOR, xc, yc).z
        prism = plan.z_offset_raw - z
        su, sv = xc, yc
    c = ((su * su) >> plan.c_shift) + ((sv * sv) >> plan.c_shift) - plan.c_offset
    fa, fb = plan.two_ab - c, plan.two_ab + c
    arm_ok = fa >= 0 and fb >= 0
    root = isqrt(fa * fb if arm_ok else 0)
    s_arm = root >> plan.arm_shift
    if elbow:
        s_arm = -s_arm
    if probe is not None:
        probe(c=c, radicand=fa * fb if arm_ok else 0, s_arm=s_arm,
              c_arm=c >> plan.arm_shift, b_arm=(c + plan.two_aa) >> plan.arm_shift)
    c_arm = wrap_xy(c >> plan.arm_shift)
    b_arm = wrap_xy((c + plan.two_aa) >> plan.arm_shift)
    bend = cordic_(cp, CordicMode.VECTOR, c_arm, s_arm).z
    if plan.kinematics == "rvm1":
        q[2] = bend
        q[1] = cordic_(cp, CordicMode.VECTOR, b_arm, s_arm, phi << zf).z
        q[3] = _wrap(q[1] - q[2] - ang, ab)
        q[4] = roll
    else:
        q[1] = bend
        q[0] = cordic_(cp, CordicMode.VECTOR, b_arm, -s_arm, phi << zf).z
        q[3] = _wrap(q[0] + q[1] - ang, ab)
    out_of_reach = far or near_axis or not arm_ok
    counts, position, limits = [], [], []
    for j, qi in zip(plan.joints, q):
        pos = qi if j.revolute else prism
        count = shift_round(pos * j.counts_mul, j.counts_shift, Rounding.NEAREST)
        if probe is not None:
            probe(counts=count, **({"angle": qi} if j.revolute else {}))
        counts.append(_wrap(count, 32))
        position.append(_wrap(qi << (ANGLE_IO_BITS - ab), 32) if j.revolute
                        else _wrap(pos, 32))
        limits.append(not out_of_reach and not j.lo <= pos <= j.hi)
    return IKRaw(counts=tuple(counts), position=tuple(position),
                 out_of_reach=bool(out_of_reach), joint_limit=tuple(limits))
