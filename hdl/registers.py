"""Typed layouts of the register fields: the gateware decodes and assembles the bit-field
registers (CTRL, STATUS, FAULT, TRIP_MASK, ik.CTRL, ik.STATUS) through layouts built from
the fields that :mod:`description.regmap` declares, so the bits the hardware uses are the
bits the register map, its README table, its JSON and its C header document."""

from amaranth.hdl import unsigned
from amaranth.lib import data


__all__ = ["layout"]


def layout(fields, *, without=()):
    """A :class:`amaranth.lib.data.FlexibleLayout` of ``fields`` (a register, or a sequence
    of :class:`description.regmap.Field`), each field at its ``lsb``.

    Parameters
    ----------
    fields : description.regmap.Register or sequence of Field
    without : iterable of str
        Fields to leave out (a write strobe that is not stored, say). Every other field
        stays at its bit; the layout ends with the highest field kept.

    Raises
    ------
    ValueError
        If a name in ``without`` is not a field.
    """
    fields = tuple(getattr(fields, "fields", fields))
    names = {f.name for f in fields}
    unknown = sorted(set(without) - names)
    if unknown:
        raise ValueError(f"without: {unknown[0]!r} is not one of the fields "
                         f"{', '.join(f.name for f in fields)}")
    kept = [f for f in fields if f.name not in without]
    size = max(f.lsb + f.width for f in kept)
    return data.FlexibleLayout(size, {f.name: data.Field(unsigned(f.width), f.lsb)
                                      for f in kept})
