"""Fixed-point formats shared by the gateware, the bit-true Python models and the reports.

A :class:`QFormat` names a two's-complement (or unsigned) number with ``int_bits`` integer
bits and ``frac_bits`` fraction bits; the sign bit, when there is one, is counted apart, so
``Q(1, 14)`` is a 16-bit signed word covering [-2, 2). Every conversion names its rounding,
and every narrowing names its overflow policy: here it is always saturation, reported as an
overflow flag so the gateware can latch it into a sticky status bit.

The same functions exist twice on purpose: here for Python integers (the bit-true models,
the firmware and the reports, none of which needs Amaranth), and in :mod:`hdl.fixed` for
Amaranth values (the gateware); the tests compare the two bit for bit.
"""

import enum
import math
import numbers
from dataclasses import dataclass
from fractions import Fraction



__all__ = [
    "Rounding", "QFormat", "Q", "UQ",
    "shift_round", "saturate_int",
]


class Rounding(enum.Enum):
    """How a value that falls between two representable numbers is resolved."""

    #: Towards minus infinity: an arithmetic right shift, free in hardware.
    FLOOR = "floor"
    #: To the nearest, ties towards plus infinity: add half an LSB, then shift.
    NEAREST = "nearest"
    #: Towards zero: floor for positive values, ceil for negative ones (no DC bias on a
    #: symmetric signal, one extra adder in hardware).
    TRUNCATE = "truncate"


def shift_round(value, shift, rounding=Rounding.FLOOR):
    """Divide a Python integer by ``2**shift`` with the named rounding (bit-true model)."""
    if shift < 0:
        raise ValueError(f"shift must be >= 0, not {shift!r}")
    if shift == 0:
        return int(value)
    value = int(value)
    if rounding is Rounding.FLOOR:
        return value >> shift
    if rounding is Rounding.NEAREST:
        return (value + (1 << (shift - 1))) >> shift
    if rounding is Rounding.TRUNCATE:
        return -((-value) >> shift) if value < 0 else value >> shift
    raise TypeError(f"rounding must be a Rounding, not {rounding!r}")


def saturate_int(value, fmt):
    """Clamp a raw integer into ``fmt``; returns ``(raw, overflowed)`` (bit-true model)."""
    if value > fmt.max_raw:
        return fmt.max_raw, True
    if value < fmt.min_raw:
        return fmt.min_raw, True
    return int(value), False


@dataclass(frozen=True)
class QFormat:
    """A fixed-point number format.

    Parameters
    ----------
    int_bits : int
        Integer bits, not counting the sign bit. May be negative for formats whose range is
        below one (e.g. ``Q(-2, 17)`` covers [-0.25, 0.25)).
    frac_bits : int
        Fraction bits; may be negative for formats that count in steps of ``2**-frac_bits``.
    signed : bool
        Two's complement when true.
    """

    int_bits: int
    frac_bits: int
    signed: bool = True

    def __post_init__(self):
        if self.width < 1:
            raise ValueError(f"a Q format needs at least one bit, not {self!r}")

    @property
    def width(self):
        """Width of the word in bits, sign included."""
        return self.int_bits + self.frac_bits + (1 if self.signed else 0)

    @property
    def shape(self):
        """The Amaranth shape of the raw word (Amaranth is imported only here)."""
        from amaranth.hdl import signed, unsigned
        return signed(self.width) if self.signed else unsigned(self.width)

    @property
    def lsb(self):
        """Value of one least-significant bit."""
        return math.ldexp(1.0, -self.frac_bits)

    @property
    def min_raw(self):
        return -(1 << (self.width - 1)) if self.signed else 0

    @property
    def max_raw(self):
        return (1 << (self.width - 1)) - 1 if self.signed else (1 << self.width) - 1

    @property
    def min(self):
        """Smallest representable value."""
        return self.min_raw * self.lsb

    @property
    def max(self):
        """Largest representable value."""
        return self.max_raw * self.lsb

    def __str__(self):
        return f"{'' if self.signed else 'U'}Q{self.int_bits}.{self.frac_bits}"

    def to_raw(self, x, rounding=Rounding.NEAREST, *, saturate=True):
        """Float -> raw integer. Returns ``(raw, overflowed)``.

        ``x`` is a float or a rational (int, Fraction); the rounding is exact. An infinity
        is out of range at its end. With ``saturate=False`` an out-of-range value raises
        ``ValueError`` instead. NaN always raises: it has no fixed-point meaning.
        """
        if not isinstance(rounding, Rounding):
            raise TypeError(f"rounding must be a Rounding, not {rounding!r}")
        if not isinstance(x, numbers.Rational):
            x = float(x)
            if math.isnan(x):
                raise ValueError(f"NaN cannot be converted to {self}")
        if isinstance(x, float) and math.isinf(x):
            # Past either end: saturated (or refused) below like any value out of range.
            raw = self.max_raw + 1 if x > 0 else self.min_raw - 1
        else:
            # Scaled as an exact rational, so that the rounding is the named one even where
            # the float sum ``x * 2**frac_bits + 0.5`` would itself round.
            scaled = Fraction(x) * Fraction(2) ** self.frac_bits
            if rounding is Rounding.FLOOR:
                raw = math.floor(scaled)
            elif rounding is Rounding.NEAREST:
                raw = math.floor(scaled + Fraction(1, 2))
            else:
                raw = math.trunc(scaled)
        raw, overflow = saturate_int(raw, self)
        if overflow and not saturate:
            raise ValueError(f"{x!r} does not fit {self}: allowed range is "
                             f"[{self.min!r}, {self.max!r}]")
        return raw, overflow

    def from_raw(self, raw):
        """Raw integer -> float (exact)."""
        raw = int(raw)
        if not self.min_raw <= raw <= self.max_raw:
            raise ValueError(f"raw value {raw} is outside {self} "
                             f"[{self.min_raw}, {self.max_raw}]")
        return raw * self.lsb

    def from_bits(self, bits):
        """Reinterpret an unsigned bit pattern of :attr:`width` bits (e.g. a bus read)."""
        bits = int(bits) & ((1 << self.width) - 1)
        if self.signed and bits >> (self.width - 1):
            bits -= 1 << self.width
        return bits

    def quantize(self, name, x, rounding=Rounding.NEAREST):
        """Convert a user parameter, raising ``ValueError`` naming it if it does not fit.

        Used for gains and other configuration: a gain that overflows its format is a
        configuration error, not something to saturate quietly.
        """
        try:
            x = float(x)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number, not {x!r}") from None
        if math.isnan(x) or math.isinf(x):
            raise ValueError(f"{name} must be finite, not {x!r}")
        raw, overflow = self.to_raw(x, rounding)
        if overflow:
            raise ValueError(f"{name} = {x!r} does not fit its format {self}: allowed range is "
                             f"[{self.min!r}, {self.max!r}]")
        return raw


def Q(int_bits, frac_bits):
    """Signed format with ``int_bits`` integer and ``frac_bits`` fraction bits plus a sign."""
    return QFormat(int_bits, frac_bits, signed=True)


def UQ(int_bits, frac_bits):
    """Unsigned format."""
    return QFormat(int_bits, frac_bits, signed=False)
