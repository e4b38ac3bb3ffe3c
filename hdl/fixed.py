"""Gateware twins of the fixed-point arithmetic of :mod:`description.fixed`.

The formats and the Python-integer functions live in :mod:`description.fixed`, which the
bit-true models and the firmware read without Amaranth; this module re-exports them and adds
the same operations on Amaranth values. The tests compare the two bit for bit.
"""

from amaranth.hdl import Const, Mux, Value

from description.fixed import QFormat, Q, UQ, Rounding, saturate_int, shift_round


__all__ = [
    "Rounding", "QFormat", "Q", "UQ",
    "shift_round", "saturate_int", "hdl_shift_round", "hdl_saturate",
]


def hdl_shift_round(value, shift, rounding=Rounding.FLOOR):
    """Gateware twin of :func:`shift_round` for a signed Amaranth value."""
    value = Value.cast(value)
    if shift < 0:
        raise ValueError(f"shift must be >= 0, not {shift!r}")
    if shift == 0:
        return value
    if rounding is Rounding.FLOOR:
        return value >> shift
    if rounding is Rounding.NEAREST:
        return (value + (1 << (shift - 1))) >> shift
    if rounding is Rounding.TRUNCATE:
        negative = value < 0
        bias = Mux(negative, (1 << shift) - 1, 0)
        return (value + bias) >> shift
    raise TypeError(f"rounding must be a Rounding, not {rounding!r}")


def hdl_saturate(value, fmt):
    """Gateware twin of :func:`saturate_int`: returns ``(clamped, overflow)``.

    ``clamped`` has ``fmt.shape``; ``overflow`` is a 1-bit value, high in the cycle the
    input is out of range. Callers latch it into a sticky flag.

    A format's range is the whole range of its width, so the tests are on bits, not
    comparisons with the limits: a signed value fits ``w`` signed bits when its bits from
    ``w - 1`` up are all equal to its sign, ``w`` unsigned bits when its bits from ``w`` up
    are all zero (and, if signed, it is not negative). That is a few LUTs where two
    comparators of the input's full width would be carry chains.
    """
    value = Value.cast(value)
    width, signed_in = len(value), value.shape().signed
    sign = value[-1] if signed_in else Const(0, 1)
    keep = fmt.width - 1 if fmt.signed else fmt.width
    if width <= keep:
        # Every input fits (a signed input into an unsigned format can still be negative).
        high = Const(0, 1)
        low = sign if signed_in and not fmt.signed else Const(0, 1)
    else:
        upper = value[keep:]
        if signed_in:
            high = ~sign & upper.any()
            low = sign & ~upper.all() if fmt.signed else sign
        else:
            high, low = upper.any(), Const(0, 1)
    clamped = Mux(high, fmt.max_raw, Mux(low, fmt.min_raw, value))
    clamped = clamped[:fmt.width]
    return (clamped.as_signed() if fmt.signed else clamped), high | low
