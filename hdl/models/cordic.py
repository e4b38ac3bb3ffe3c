"""Bit-true integer models of :class:`hdl.cordic.Cordic` and :class:`hdl.cordic.Sqrt`.

Each function does, in Python integers, exactly what the gateware does in one pass; the
constants come from the same :class:`hdl.cordic.CordicPlan`.
"""

import math
from dataclasses import dataclass

from hdl.cordic import CordicMode, CordicPlan


__all__ = ["CordicResult", "cordic", "isqrt"]


@dataclass(frozen=True)
class CordicResult:
    """What the gateware shows on ``out_x``, ``out_y``, ``out_z`` (raw integers)."""
    x: int
    y: int
    z: int


def _wrap(value, width):
    """Two's-complement wrap of ``value`` into ``width`` bits (the angle is a turn)."""
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


def cordic(plan, mode, x, y, z=0, trace=None):
    """One CORDIC operation.

    Parameters
    ----------
    plan : CordicPlan
    mode : CordicMode
    x, y : int
        Raw inputs (``plan.xy_width`` signed bits).
    z : int
        Raw BAM angle (``plan.angle_bits + plan.z_in_frac_bits`` signed bits).
    trace : list, optional
        Receives the internal ``(x, y, z)`` words before each micro-rotation.

    Returns
    -------
    CordicResult
    """
    if not isinstance(plan, CordicPlan):
        raise TypeError(f"plan must be a CordicPlan, not {plan!r}")
    zw = plan.z_width
    quarter = 1 << (zw - 2)
    xs, ys = x << plan.xy_guard, y << plan.xy_guard
    zs = z << (plan.z_guard - plan.z_in_frac_bits)
    vector = mode is CordicMode.VECTOR
    top = (zs >> (zw - 2)) & 3
    if vector and xs < 0 and ys >= 0:
        xs, ys, zs = ys, -xs, zs + quarter
    elif vector and xs < 0:
        xs, ys, zs = -ys, xs, zs - quarter
    elif not vector and top == 0b01:
        xs, ys, zs = -ys, xs, zs - quarter
    elif not vector and top == 0b10:
        xs, ys, zs = ys, -xs, zs + quarter
    zs = _wrap(zs, zw)
    for i, a in enumerate(plan.atan_table):
        if trace is not None:
            trace.append((xs, ys, zs))
        ccw = ys < 0 if vector else zs >= 0
        if ccw:
            xs, ys, zs = xs - (ys >> i), ys + (xs >> i), zs - a
        else:
            xs, ys, zs = xs + (ys >> i), ys - (xs >> i), zs + a
        zs = _wrap(zs, zw)
    if plan.z_guard:
        zo = (zs + (1 << (plan.z_guard - 1))) >> plan.z_guard
    else:
        zo = zs
    zo = _wrap(zo, plan.angle_bits)
    if plan.compensate_gain:
        half = 1 << (plan.gain_shift - 1)
        xs = (xs * plan.gain_constant + half) >> plan.gain_shift
        ys = (ys * plan.gain_constant + half) >> plan.gain_shift
    return CordicResult(xs, ys, zo)


def isqrt(radicand):
    """What :class:`hdl.cordic.Sqrt` computes: ``floor(sqrt(radicand))``."""
    return math.isqrt(radicand)
