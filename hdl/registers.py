"""Typed layouts of the register fields: the gateware decodes and assembles the bit-field
registers (CTRL, STATUS, FAULT, TRIP_MASK, ik.CTRL, ik.STATUS) through layouts built from
the fields that :mod:`description.regmap` declares, so the bits the hardware uses are the
bits the register map, its README table, its JSON and its C header document."""

from amaranth.hdl import Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out


__all__ = ["layout", "StoreFile"]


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


class StoreFile(wiring.Component):
    """One storage register of ``n`` axes in a memory, word ``k`` for axis ``k``, where it
    would otherwise be a register per axis: for a register that only the bus writes and
    that a datapath shared by the axes reads for one axis at a time (the gains and the trip
    limits of the shared servo's serial build), so that no multiplexer over ``n`` registers
    sits in front of that datapath. On Cyclone V the memory is LUT RAM (MLAB), read
    asynchronously, and the read registered; a word's reset value is that register's
    synchronous clear (a reset cannot clear the memory).

    The bus writes a word with ``write_en`` (:meth:`hdl.bus.RegisterBank.store_in`); it is
    there from the next cycle, as a register written in the same cycle would be. ``data``
    is, in the cycle after one with ``read_en``, what word ``read_index`` held in that
    cycle: the value the register of that axis had then (0 after a reset in that cycle: the
    IC's reset is asynchronous, :func:`hdl.verilog.sync_domain`). It holds until the cycle
    after the next ``read_en``, so that a compiled model reads the memory only when a
    datapath takes a word, not at every cycle. A word not written since the IC's reset
    reads 0, the register's reset value: bit ``k`` of ``written`` says whether word ``k``
    was (the bus's own bits for the registers it reads back from its memory).

    Parameters
    ----------
    shape : ShapeLike
        The register's shape.
    n : int
        Number of axes (words), in [1, 64].

    Members
    -------
    write_en, write_index, write_data : In
        A write of word ``write_index``.
    written : In(n)
        Bit ``k``: word ``k`` was written since the IC's reset.
    read_en, read_index : In
        A read of word ``read_index``, out on ``data`` in the next cycle.
    data : Out(shape)
    """

    def __init__(self, shape, n):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._n = n
        super().__init__({"write_en": In(1), "write_index": In(range(n)),
                          "write_data": In(shape), "written": In(n),
                          "read_en": In(1), "read_index": In(range(n)), "data": Out(shape)})

    @property
    def n(self):
        return self._n

    def elaborate(self, platform):
        m = Module()
        m.submodules.words = memory = Memory(shape=self.write_data.shape(), depth=self._n,
                                             init=[])
        write, read = memory.write_port(), memory.read_port(domain="comb")
        written = self.written
        m.d.comb += [write.addr.eq(self.write_index), write.data.eq(self.write_data),
                     write.en.eq(self.write_en), read.addr.eq(self.read_index)]
        # Not reset itself (the IC's reset is asynchronous, and a flip-flop with an
        # asynchronous clear takes no synchronous one besides it on Cyclone V's mapping, so
        # the select would cost a LUT per bit): a reset clears `written` at once, so the
        # register still reads 0 in the cycle after it.
        data = Signal.like(self.data, reset_less=True, name="data_read")
        with m.If(self.read_en):
            m.d.sync += data.eq(Mux(written.bit_select(self.read_index, 1), read.data, 0))
        m.d.comb += self.data.eq(data)
        return m
