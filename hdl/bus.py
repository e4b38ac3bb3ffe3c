"""Avalon-MM style register slave built from a :class:`description.regmap.RegisterMap`.

Timing (all on the rising clock edge):

* write: zero wait states for the master, posted: ``address``, ``writedata`` and ``write``
  are registered at the pins, so the register takes the value one cycle after the cycle
  ``write`` is high (writes issued back to back take effect in order, one per cycle).
* read: one wait state. In the first cycle of ``read`` the slave holds ``waitrequest`` high;
  in the second ``waitrequest`` is low and ``readdata`` is the addressed register as it is
  in that cycle, so a read issued right after a write returns the written value.
  A master must hold ``read`` (and ``address``) until ``waitrequest`` falls, as Avalon says.

The write path is registered so that no register's next state depends on a pin in the same
cycle: the decode and the saturators of every write sit between flip-flops (timing closure
at the pins, and the compiled simulation model evaluates them once per cycle). With
``write_classes`` the class of the address (read-only, writable, the shared saturator's
format, the StoreFile it is a word of) is decoded from the pins and registered with them,
and each register tests its own address in the write's cycle, so that a compiled model
walks the decode only on a write: what depends on the registered address at every cycle
is then one comparison per register under the strobe, not a switch over the whole map.
With ``shared_saturator`` as well the one saturator works on the pins too, its word and
overflow registered with the class (all taken only in a write's cycle), so that a compiled
model does not recompute it from the registered data at every cycle.

Out-of-format writes saturate and report a ``cfg`` error to the register's block; writes to
read-only registers and any access outside the map are reported as faults, never dropped.
With ``shared_saturator`` one saturator serves every storage register with a format: the
write's address selects the format it saturates to (the bits that must equal the sign, or
be 0), where otherwise each format has a saturator of its own; the values and the errors
are the same (:func:`saturate_by_format`).

Storage registers that only the bus writes are *mirrored*: every write also goes, as the
32-bit word a read returns, into a memory (block RAM) addressed by the word address, and a
read of such a register comes from that memory, so the read multiplexer does not carry them.
The memory's read port is addressed by the pins in the read's first cycle and is
transparent for the write port, so the timing above holds. A memory is not cleared by a
reset: one bit per mirrored register says whether it was written since reset, and a read
of one that was not returns its reset value (0).

The other registers are read through a multiplexer whose select the read's first cycle
registers from the pins: the second cycle's data is still the register's value in that
cycle, but no address decoder sits between the pins and ``readdata``. It is an AND-OR on a
one-hot select, or (``read_tree``) a tree of 2:1 multiplexers per bit on the registered word
address over the registers that have that bit, split at the lowest address bit that tells
them apart (the other addresses are don't-cares: the first cycle also registers the class,
width and sign, of the register read, 0 for none, which fills the bits above its width
with 0 or its sign). On a 6-input LUT the tree is smaller (Cyclone V: the servo part 4,498
-> 4,393 ALUTs, flattened, without ABC's ``&mfs``); on ECP5's 4-input LUTs larger (the
100 MHz build's whole IC 14,763 -> 15,504 LUTs, 97.69 MHz), so the 100 MHz build keeps the
AND-OR (:attr:`description.plan.ICPlan.bus_read_tree`). The first cycle registers which
mirrored register is read too, so ``readdata`` follows flip-flops alone (besides the
outputs of a unit read with ``read(..., unit=True)``, picked by a registered index) and is
0 outside a read's second cycle; each multiplexer is split in two halves by a registered
group, so that a compiled model walks the addressed half in that cycle only, not at every
cycle or change of the pins.
"""

from amaranth.hdl import Array, Cat, Const, Mux, Signal, Value
from amaranth.lib import wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .fixed import hdl_saturate
from description.regmap import Access


__all__ = ["avalon_signature", "RegisterBank", "PLAIN_READ", "saturate_by_format"]


DATA_WIDTH = 32
#: Name of the signal that carries the read multiplexer of the live registers (neither
#: mirrored nor a unit's): the compiled model keeps it as a variable of its own.
PLAIN_READ = "read_plain"


def avalon_signature(address_width):
    """Signature of the bus, seen from the master (the Nios II side)."""
    return wiring.Signature({
        "address": Out(address_width),
        "read": Out(1),
        "write": Out(1),
        "writedata": Out(DATA_WIDTH),
        "readdata": In(DATA_WIDTH),
        "waitrequest": In(1),
    })


def _extend(value, fmt):
    """Sign- or zero-extend a register value to the 32-bit bus."""
    value = Value.cast(value)
    if fmt is not None and fmt.signed:
        return value.as_signed()
    return value.as_unsigned()


def _any(terms):
    return Cat(*terms).any() if terms else Const(0, 1)


def _lowest_split(words, width):
    """The lowest of ``width`` address bits that tells two of ``words`` apart (0 if none)."""
    return next((b for b in range(width) if len({word >> b & 1 for word in words}) == 2), 0)


def _index_of(address, words, width):
    """The ``width``-bit index that ``address`` (a word address) names among ``words``
    (``{index: word}``): its bits ``[s:s + width]`` if they spell every index, for the lowest
    such ``s``, else a decode of the words (0 for any other address)."""
    for s in range(len(address) - width + 1):
        if all((word >> s) & ((1 << width) - 1) == index for index, word in words.items()):
            return address[s:s + width]
    index = 0
    for k, word in sorted(words.items()):
        index = Mux(address == word, k, index)
    return index


def _write(m, target, value, file_data, *, enable=False):
    """A store's write of ``value``: into its register, or (``(file, index)``, see
    :meth:`RegisterBank.store_in`) into the word of its :class:`hdl.registers.StoreFile`,
    whose data ``file_data`` collects (driven outside the decode, so that it is the
    saturator's output as it is, not that output under the decode's select; the file's
    write enable is decoded from the pins, see :meth:`RegisterBank.elaborate`, or with
    ``enable`` driven here, in the decode)."""
    if isinstance(target, tuple):
        file, _ = target
        if enable:
            m.d.comb += file.write_en.eq(1)
        file_data.setdefault(file, value)
    else:
        m.d.sync += target.eq(value)


def saturate_by_format(data, select, formats):
    """``data`` (a bus word, as written) saturated to the format ``select`` names, as
    ``(word, overflow)``: one saturator for several formats, where :func:`hdl.fixed.
    hdl_saturate` is one per format.

    ``formats`` is a sequence of ``(width, signed)``; ``select`` is 1 + the index of the
    format, or 0 for none (``data`` as it is, no overflow). A signed format reads ``data``
    as signed, an unsigned one as unsigned, as the bus's stores do. ``word`` is the
    saturated value extended to ``data``'s width as its format says (the word a read
    returns); its low ``width`` bits are the register's value. Every bit of the word is one
    function of its data bit, the two overflow flags and whether the bit is at or above the
    format's first bit that must equal the sign (signed) or be 0 (unsigned): too high, the
    bits below are 1 and the rest 0; too low, the reverse; else the data. It is written on
    whole words, the selected format's mask of those upper bits picked from constants, so
    that a compiled model computes a few word operations, not one multiplexer per bit.
    """
    data = Value.cast(data)
    width = len(data)
    chosen = [select == k + 1 for k in range(len(formats))]
    keeps = [w - 1 if signed else w for w, signed in formats]
    signed_ones = [chosen[k] for k, (_, signed) in enumerate(formats) if signed]
    sign = _any(signed_ones) & data[-1]
    above_any = _any([chosen[k] & data[keep:].any()
                      for k, keep in enumerate(keeps) if keep < width])
    above_all = _any([chosen[k] & data[keeps[k]:].all()
                      for k, (_, signed) in enumerate(formats) if signed])
    high = ~sign & above_any
    low = sign & ~above_all
    # At most one format is chosen: the OR of each chosen format's mask (none: 0), bit by
    # bit the OR of the formats whose upper bits include it, as a multiplexer per bit was.
    full = (1 << width) - 1
    upper = Const(0, width)
    for k, keep in enumerate(keeps):
        upper = upper | Mux(chosen[k], Const(full ^ ((1 << min(keep, width)) - 1), width), 0)
    return Mux(high, ~upper, Mux(low, upper, data)), high | low


class RegisterBank:
    """Collects, per register, what a read returns and what a write does.

    The top registers every mapped register with :meth:`read` and, if writable, one of
    :meth:`store` or :meth:`action`; :meth:`elaborate` then builds the decoder and checks
    that nothing in the map was left without hardware. ``shared_saturator``, ``read_tree``
    and ``write_classes`` choose between equivalent forms of the saturators, the read
    multiplexer and the write decode (see the module docstring).
    """

    def __init__(self, regmap, *, shared_saturator=False, read_tree=False,
                 write_classes=False):
        self.regmap = regmap
        self.shared_saturator = bool(shared_saturator)
        self.read_tree = bool(read_tree)
        self.write_classes = bool(write_classes)
        self._reads = {}
        self._unit_reads = set()
        self._writes = {}
        self._mirrored = []
        self._strobes = {}
        self._files = {}

    def read(self, name, value, *, unit=False):
        """What a read of ``name`` returns: ``value``, live.

        With ``unit`` the value is an output of a unit that a co-simulation may run as a
        model of its own (the IK unit's results and status): such values, the IC's input
        ports in that build, are multiplexed apart from the rest and ORed in last, so that
        the rest of the read multiplexer never depends on a port (same logic, same
        timing)."""
        reg = self.regmap.register(name)
        self._reads[name] = _extend(value, reg.fmt)
        if unit:
            self._unit_reads.add(name)

    def store(self, name, signal, cfg_error, *, mirror=False):
        """A RW register backed by ``signal``; an out-of-format write saturates and pulses
        ``cfg_error`` (a Signal the caller turns into a sticky fault).

        With ``mirror`` the register is read from the bus's memory (see the module
        docstring); only for a register that nothing but the bus writes, whose reset value
        is 0."""
        reg = self.regmap.register(name)
        if reg.access is not Access.RW:
            raise ValueError(f"{name} is {reg.access.value}, not rw")
        if mirror and getattr(signal, "init", 0):
            raise ValueError(f"{name} has reset value {signal.init}; a mirrored register "
                             f"must reset to 0")
        self._writes[name] = ("store", signal, cfg_error)
        self.read(name, signal)
        if mirror:
            self._mirrored.append(name)

    def store_in(self, name, file, index, cfg_error):
        """A RW register kept as word ``index`` of ``file`` (an
        :class:`hdl.registers.StoreFile`) instead of a register of its own: as
        :meth:`store` with ``mirror``, the write saturated into the word (``file``'s write
        port, which nothing else drives) and the read from the bus's memory."""
        reg = self.regmap.register(name)
        if reg.access is not Access.RW:
            raise ValueError(f"{name} is {reg.access.value}, not rw")
        width = reg.fmt.width if reg.fmt is not None else reg.width
        if len(file.write_data) != width:
            raise ValueError(f"{name} is {width} bits wide, its file's words "
                             f"{len(file.write_data)}")
        if not 0 <= index < file.n:
            raise ValueError(f"index must be in [0, {file.n - 1}], not {index!r}")
        words = self._files.setdefault(file, {})
        if index in words:
            raise ValueError(f"{name}: word {index} of its file is {words[index]}'s already")
        words[index] = name
        self._writes[name] = ("store", (file, index), cfg_error)
        # Read from the memory alone: no live value.
        self._reads[name] = None
        self._mirrored.append(name)

    def action(self, name, handler):
        """A writable register whose write does more than store: ``handler(m, data)`` adds
        the statements of one write (W1C clears, WO strobes, RW fields with rules)."""
        reg = self.regmap.register(name)
        if reg.access is Access.RO:
            raise ValueError(f"{name} is read-only")
        self._writes[name] = ("action", handler, None)

    def on_write(self, name, strobe):
        """Pulse the 1-bit ``strobe`` (comb) in the cycle of every write to ``name``, beside
        what the write does (a watchdog restarted by command writes)."""
        reg = self.regmap.register(name)
        if reg.access is Access.RO:
            raise ValueError(f"{name} is read-only")
        self._strobes.setdefault(name, []).append(strobe)

    def _plain_one_hot(self, m, bus, first_read, leaves):
        """The live registers' AND-OR multiplexer on a one-hot select (the module
        docstring); returns the Signal it drives in a read's second cycle."""
        # The read's first cycle registers a one-hot select of the
        # addressed one (the master holds the address through the wait state; anything
        # else, mirrored, write-only, unmapped or no read at all, selects none), and the
        # second cycle ORs the selected live value onto the bus, bit by bit, over the
        # registers that have that bit (a narrow signed one: its sign).
        leaves = sorted(leaves, key=lambda leaf: (-len(leaf[1]), leaf[1].shape().signed,
                                                  leaf[0]))
        # The select is decoded as a product: the word address split into a high and a low
        # part, each decoded once, at the split that needs the fewest decoders.
        words = [word for word, _ in leaves]
        split = min(range(len(bus.address) + 1),
                    key=lambda s: len({w >> s for w in words}) + len({w % (1 << s) for w in words}))
        high = {h: Signal(name=f"read_high_{h}") for h in sorted({w >> split for w in words})}
        low = {l: Signal(name=f"read_low_{l}") for l in sorted({w % (1 << split) for w in words})}
        for h, signal in high.items():
            m.d.comb += signal.eq(first_read & (bus.address[split:] == h))
        for l, signal in low.items():
            m.d.comb += signal.eq(bus.address[:split] == l)
        select = Signal(len(leaves), name="read_select")
        m.d.sync += select.eq(Cat(high[w >> split] & low[w % (1 << split)] for w in words))
        # The second cycle ORs within one of two groups of registers (split at a high part
        # of the address), picked by the group's number that the first cycle registers
        # (0: none). The same OR to a synthesiser, but a simulator walks half the
        # multiplexer in a read's second cycle and none of it in any other cycle.
        highs = sorted(high)
        count = {h: sum(1 for w in words if w >> split == h) for h in highs}
        half = min(range(1, len(highs) + 1), default=1,
                   key=lambda n: abs(2 * sum(count[h] for h in highs[:n]) - len(words)))
        group_of = {h: 1 if n < half else 2 for n, h in enumerate(highs)}
        group = Signal(range(3), name="read_group")
        m.d.sync += group.eq(0)
        with m.If(first_read), m.Switch(bus.address[split:]):
            for h in highs:
                with m.Case(h):
                    m.d.sync += group.eq(group_of[h])
        plain = Signal(DATA_WIDTH, name=PLAIN_READ)
        with m.Switch(group):
            for k in (1, 2):
                bits = []
                for b in range(DATA_WIDTH):
                    terms = [select[index] & (value[b] if len(value) > b else value[-1])
                             for index, (word, value) in enumerate(leaves)
                             if group_of[word >> split] == k
                             and (len(value) > b or (value.shape().signed and len(value)))]
                    # One reduction, not a chain of ORs as deep as the map is long.
                    bits.append(_any(terms))
                with m.Case(k):
                    m.d.comb += plain.eq(Cat(*bits))
        return plain

    def _plain_tree(self, m, bus, first_read, leaves):
        """The live registers' multiplexer as trees on the registered address (the module
        docstring, ``read_tree``); returns the Signal it drives in a read's second cycle."""
        # The read's first cycle registers the word address
        # and the class (width, sign) of the register it names, 0 for none (mirrored,
        # write-only, unmapped, a unit's, or no read at all). The second cycle takes each bit
        # from a tree of 2:1 multiplexers on the registered address over the registers that
        # have that bit, split at the lowest address bit that tells the rest apart: any
        # other address is a don't-care, since the class says whether a register is read
        # and how many of the tree's bits are its own; above them the class fills with 0
        # or the register's sign.
        shapes = sorted({(len(value), value.shape().signed) for _, value in leaves})
        class_of = {shape: k + 1 for k, shape in enumerate(shapes)}
        # The trees' first split, at the lowest bit that tells the registers apart, is a
        # branch on a group that the first cycle registers too (0 for none): see below.
        split = _lowest_split([word for word, _ in leaves], len(bus.address))
        read_word = Signal.like(bus.address, name="read_word")
        read_class = Signal(range(len(shapes) + 1), name="read_class")
        read_group = Signal(range(3), name="read_group")
        m.d.sync += [read_class.eq(0), read_group.eq(0)]
        with m.If(first_read):
            m.d.sync += read_word.eq(bus.address)
            with m.Switch(bus.address):
                for word, value in leaves:
                    with m.Case(word):
                        m.d.sync += [
                            read_class.eq(class_of[(len(value), value.shape().signed)]),
                            read_group.eq(1 + (word >> split & 1))]

        def tree(entries):
            """The bit of the entry ``(word, bit)`` that ``read_word`` names, for any
            ``read_word`` that is one of the words."""
            if not entries:
                return Const(0, 1)
            if len(entries) == 1:
                return entries[0][1]
            b = _lowest_split([word for word, _ in entries], len(read_word))
            return Mux(read_word[b], tree([e for e in entries if e[0] >> b & 1]),
                       tree([e for e in entries if not e[0] >> b & 1]))

        # The trees are assigned in a read's second cycle only, so that a compiled model walks
        # them then and in no other cycle: their first split is a branch on the group, two
        # alternatives, which Verilator keeps as a branch (one alternative against 0 it
        # evaluates at every cycle, ANDed with its condition).
        raw = Signal(DATA_WIDTH, name="read_raw")
        with m.Switch(read_group):
            for group in (1, 2):
                mine = [(word, value) for word, value in leaves
                        if word >> split & 1 == group - 1]
                with m.Case(group):
                    m.d.comb += raw.eq(Cat(*(tree([(word, value[b]) for word, value in mine
                                                   if len(value) > b])
                                             for b in range(DATA_WIDTH))))
        plain = Signal(DATA_WIDTH, name=PLAIN_READ)
        # Outside a read's second cycle the group is 0, and so is `raw`: only the classes
        # narrower than the bus fill (the others, and class 0, pass `raw` on, so that no
        # bit below every register's width depends on the class).
        with m.Switch(read_class):
            for (width, signed), k in class_of.items():
                if width < DATA_WIDTH:
                    with m.Case(k):
                        fill = raw[width - 1] if signed else Const(0, 1)
                        m.d.comb += plain.eq(Cat(raw[:width],
                                                 *([fill] * (DATA_WIDTH - width))))
            with m.Default():
                m.d.comb += plain.eq(raw)
        return plain

    def elaborate(self, m, bus, *, unmapped, readonly, bad_addr):
        """Build the decoder into module ``m``.

        ``unmapped`` and ``readonly`` are 1-bit Signals pulsed (comb) on a bad access;
        ``bad_addr`` is a Signal that takes the byte address of the last bad access.
        """
        missing = [mapped.name for mapped in self.regmap.entries.values()
                   if mapped.name not in self._reads and mapped.register.access is not Access.WO]
        missing += [mapped.name for mapped in self.regmap.entries.values()
                    if mapped.register.access is not Access.RO and mapped.name not in self._writes]
        if missing:
            raise ValueError(f"registers without hardware: {', '.join(sorted(set(missing)))}")

        # Read: comb data in the second cycle, from what the first registered.
        pending = Signal()
        first_read = bus.read & ~pending
        m.d.comb += bus.waitrequest.eq(first_read)
        m.d.sync += pending.eq(first_read)
        hit_read = Signal()
        mirrored = {name: k for k, name in enumerate(self._mirrored)}
        if mirrored:
            m.submodules.mirror = memory = Memory(shape=DATA_WIDTH,
                                                  depth=1 << len(bus.address), init=[])
            mirror_write = memory.write_port()
            mirror_read = memory.read_port(transparent_for=(mirror_write,))
            written = Signal(len(mirrored))
            # The read's first cycle registers which mirrored register it addresses, as it
            # registers the select below, so that nothing from the pins reaches `readdata`.
            mirror_hit = Signal()
            mirror_index = Signal(range(len(mirrored)))
            from_mirror = Signal()
            m.d.comb += [mirror_read.addr.eq(bus.address), mirror_read.en.eq(1)]
            m.d.sync += mirror_hit.eq(0)
            with m.If(first_read), m.Switch(bus.address):
                for address, mapped in self.regmap.entries.items():
                    if mapped.name in mirrored:
                        with m.Case(address >> 2):
                            m.d.sync += [mirror_hit.eq(1),
                                         mirror_index.eq(mirrored[mapped.name])]
            m.d.comb += from_mirror.eq(mirror_hit & written.bit_select(mirror_index, 1))
        # The other registers ("plain", neither mirrored nor a unit's), as (word, value).
        leaves = [(address >> 2, self._reads[mapped.name]) for address, mapped
                  in self.regmap.entries.items()
                  if mapped.name in self._reads and mapped.name not in mirrored
                  and mapped.name not in self._unit_reads]
        plain = (self._plain_tree if self.read_tree else self._plain_one_hot)(
            m, bus, first_read, leaves)
        # A unit's outputs (see read()): the first cycle registers which one is read, the
        # second picks it by that index, so a simulator reads one of them, not all.
        if self._unit_reads:
            unit_leaves = [(address >> 2, self._reads[mapped.name])
                           for address, mapped in self.regmap.entries.items()
                           if mapped.name in self._unit_reads]
            # Index 0 is no unit's register (what the second cycle of any other read, and
            # every cycle outside a read, picks): 0.
            unit_index = Signal(range(len(unit_leaves) + 1))
            m.d.sync += unit_index.eq(0)
            with m.If(first_read), m.Switch(bus.address):
                for k, (word, _) in enumerate(unit_leaves, start=1):
                    with m.Case(word):
                        m.d.sync += unit_index.eq(k)
            unit_words = [Const(0, DATA_WIDTH)]
            for _, value in unit_leaves:
                word = Signal(DATA_WIDTH)
                m.d.comb += word.eq(value)       # extended as the value's shape says
                unit_words.append(word)
            plain = plain | Array(unit_words)[unit_index]
        # Outside a read's second cycle nothing is selected or picked: `readdata` is 0.
        if mirrored:
            m.d.comb += bus.readdata.eq(Mux(from_mirror, mirror_read.data, plain))
        else:
            m.d.comb += bus.readdata.eq(plain)
        with m.Switch(bus.address):
            for address in self.regmap.entries:
                with m.Case(address >> 2):
                    m.d.comb += hit_read.eq(1)

        # Write: decoded from the registered pins.
        address = Signal.like(bus.address, name="write_address")
        writedata = Signal.like(bus.writedata, name="write_data")
        write = Signal(name="write_strobe")
        m.d.sync += [address.eq(bus.address), writedata.eq(bus.writedata), write.eq(bus.write)]
        if mirrored:
            m.d.comb += mirror_write.addr.eq(address)
        data_signed = writedata.as_signed()
        if not self.write_classes:
            hit_write = Signal()
            ro_write = Signal()
        formats = []
        if self.shared_saturator:
            formats = sorted({(reg.fmt.width, reg.fmt.signed)
                              for name, (kind, _, _) in self._writes.items()
                              if kind == "store"
                              and (reg := self.regmap.register(name)).fmt is not None})
            write_format = Signal(range(len(formats) + 1), name="write_format")
            saturated = Signal(DATA_WIDTH, name="write_saturated")
            saturated_over = Signal(name="write_saturated_over")
        file_data = {}
        if self.write_classes:
            # What kind of register the address is (read-only, writable, and the shared
            # saturator's format), decoded from the pins and registered with them: a decode
            # of the registered address would be evaluated by a compiled model at every cycle.
            hit_class, ro_class = Signal(name="write_hit_class"), Signal(name="write_ro_class")
            pin_hit, pin_ro = Signal(), Signal()
            pin_format = Signal.like(write_format) if formats else None
            with m.Switch(bus.address):
                for address_value, mapped in self.regmap.entries.items():
                    reg = mapped.register
                    with m.Case(address_value >> 2):
                        if reg.access is Access.RO:
                            m.d.comb += pin_ro.eq(1)
                            continue
                        m.d.comb += pin_hit.eq(1)
                        kind = self._writes[mapped.name][0]
                        if kind == "store" and reg.fmt is not None and formats:
                            m.d.comb += pin_format.eq(
                                formats.index((reg.fmt.width, reg.fmt.signed)) + 1)
            # Taken in a write's cycle only: they are read only with the registered strobe, and
            # a compiled model then decodes the pins in the cycles of a write alone.
            with m.If(bus.write):
                m.d.sync += [hit_class.eq(pin_hit), ro_class.eq(pin_ro)]
                if formats:
                    # The shared saturator on the pins, its word and overflow registered.
                    word, overflow = saturate_by_format(bus.writedata, pin_format, formats)
                    m.d.sync += [saturated.eq(word), saturated_over.eq(overflow)]
            hit_write, ro_write = write & hit_class, write & ro_class
            # Likewise whether the address is a word of each StoreFile (its write enable).
            for k, (file, words) in enumerate(self._files.items()):
                in_file = Signal(name=f"write_file_class{k}")
                with m.If(bus.write):
                    m.d.sync += in_file.eq(_any([bus.address == self.regmap.address(name) >> 2
                                                 for name in words.values()]))
                m.d.comb += file.write_en.eq(write & in_file)
            # The decode sits under the strobe, so a simulator walks it only on a write: each
            # register's own next state under a test of its own address (not a case of a switch
            # over every address, whose cases before its own a compiled model would test at
            # every cycle), and what several registers drive (the cfg errors, the mirror's
            # write) in a switch, a parallel select in the netlist.
            shared = {}
            with m.If(write):
                for address_value, mapped in self.regmap.entries.items():
                    reg = mapped.register
                    if reg.access is Access.RO:
                        continue
                    with m.If(address == (address_value >> 2)):
                        m.d.comb += [strobe.eq(1) for strobe in self._strobes.get(mapped.name, ())]
                        kind, target, cfg_error = self._writes[mapped.name]
                        if kind == "action":
                            target(m, writedata)
                            continue
                        if reg.fmt is not None and formats:
                            clamped, overflow = saturated[:reg.fmt.width], saturated_over
                        elif reg.fmt is not None:
                            data = data_signed if reg.fmt.signed else writedata
                            clamped, overflow = hdl_saturate(data, reg.fmt)
                        else:
                            clamped, overflow = writedata[:reg.width], writedata[reg.width:].any()
                        _write(m, target, clamped, file_data)
                        word = None
                        if kind == "store" and mapped.name in mirrored:
                            # The shared saturator's word is the value extended already.
                            word = (saturated if formats and reg.fmt is not None
                                    else _extend(clamped, reg.fmt))
                            m.d.sync += written[mirrored[mapped.name]].eq(1)
                        shared[address_value >> 2] = (cfg_error, overflow, word)
            with m.If(write), m.Switch(address):
                for word_address, (cfg_error, overflow, word) in shared.items():
                    with m.Case(word_address):
                        m.d.comb += cfg_error.eq(overflow)
                        if word is not None:
                            m.d.comb += [mirror_write.data.eq(word), mirror_write.en.eq(1)]
        else:
            # The decode sits under the strobe, so a simulator walks it only on a write.
            with m.If(write), m.Switch(address):
                for address_value, mapped in self.regmap.entries.items():
                    reg = mapped.register
                    with m.Case(address_value >> 2):
                        if reg.access is Access.RO:
                            m.d.comb += ro_write.eq(1)
                            continue
                        m.d.comb += hit_write.eq(1)
                        m.d.comb += [strobe.eq(1)
                                     for strobe in self._strobes.get(mapped.name, ())]
                        kind, target, cfg_error = self._writes[mapped.name]
                        if kind == "action":
                            target(m, writedata)
                        elif reg.fmt is not None and formats:
                            m.d.comb += write_format.eq(
                                formats.index((reg.fmt.width, reg.fmt.signed)) + 1)
                            clamped = saturated[:reg.fmt.width]
                            _write(m, target, clamped, file_data, enable=True)
                            m.d.comb += cfg_error.eq(saturated_over)
                        elif reg.fmt is not None:
                            data = data_signed if reg.fmt.signed else writedata
                            clamped, overflow = hdl_saturate(data, reg.fmt)
                            _write(m, target, clamped, file_data, enable=True)
                            m.d.comb += cfg_error.eq(overflow)
                        else:
                            clamped = writedata[:reg.width]
                            _write(m, target, clamped, file_data, enable=True)
                            m.d.comb += cfg_error.eq(writedata[reg.width:].any())
                        if kind == "store" and mapped.name in mirrored:
                            # The shared saturator's word is the value extended already.
                            word = (saturated if formats and reg.fmt is not None
                                    else _extend(clamped, reg.fmt))
                            m.d.comb += [mirror_write.data.eq(word), mirror_write.en.eq(1)]
                            m.d.sync += written[mirrored[mapped.name]].eq(1)
        if formats and not self.write_classes:
            with m.If(write):
                word, overflow = saturate_by_format(writedata, write_format, formats)
                m.d.comb += [saturated.eq(word), saturated_over.eq(overflow)]
        # Each file's data, index and written bits, outside the decode: the data is the
        # saturator's output, the index the address bits that spell it if some do (the
        # axes' blocks at a power-of-two stride), the written bits the mirror's.
        for file, words in self._files.items():
            if sorted(words) != list(range(file.n)):
                raise ValueError(f"a file of {file.n} words has registers for words "
                                 f"{sorted(words)} only: {', '.join(words.values())}")
            addresses = {k: self.regmap.address(name) >> 2 for k, name in words.items()}
            with m.If(write):
                m.d.comb += [
                    file.write_data.eq(file_data[file]),
                    file.write_index.eq(_index_of(address, addresses, len(file.write_index))),
                ]
            m.d.comb += file.written.eq(Cat(written[mirrored[words[k]]] for k in range(file.n)))
        bad_read = first_read & ~hit_read
        bad_write = write & ~hit_write & ~ro_write
        m.d.comb += [unmapped.eq(bad_read | bad_write), readonly.eq(ro_write)]
        # A bad write (registered) and a bad read (at the pins) in one cycle: the write
        # came first on the bus, so the read's address is the last one.
        with m.If(bad_read):
            m.d.sync += bad_addr.eq(bus.address << 2)
        with m.Elif(bad_write | ro_write):
            m.d.sync += bad_addr.eq(address << 2)
