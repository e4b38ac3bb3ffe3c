"""RegisterBank's read path on its own: every readable register of a map, driven with
values of every sign and width, reads back extended to the bus's 32 bits, whether it is
multiplexed with the rest or as a unit's output (``read(..., unit=True)``)."""

import random

import pytest

from amaranth.hdl import Module, Signal, unsigned
from amaranth.sim import Simulator

from description.fixed import saturate_int
from description.plan import ICPlan
from description.regmap import Access
from hdl.avalon import AvalonMaster
from hdl.bus import RegisterBank, avalon_signature


def _bank(regmap, unit=lambda name: False, mirror=(), read_tree=False):
    """The bank of ``regmap`` with a Signal per readable register; the registers named in
    ``mirror`` are storage registers read from the bus's memory; ``read_tree`` selects the
    live registers' multiplexer (AND-OR on a one-hot select, or trees on the address)."""
    m = Module()
    bus = avalon_signature(regmap.address_width).flip().create()
    bank = RegisterBank(regmap, read_tree=read_tree)
    values = {}
    for mapped in regmap.entries.values():
        reg = mapped.register
        if mapped.name in mirror:
            values[mapped.name] = Signal(reg.fmt.shape, name=mapped.name.replace(".", "_"))
            bank.store(mapped.name, values[mapped.name], Signal(), mirror=True)
            continue
        if reg.access is not Access.WO:
            shape = reg.fmt.shape if reg.fmt is not None else unsigned(reg.width)
            values[mapped.name] = Signal(shape, name=mapped.name.replace(".", "_"))
            bank.read(mapped.name, values[mapped.name], unit=unit(mapped.name))
        if reg.access is not Access.RO:
            bank.action(mapped.name, lambda m, data: None)
    flags = Signal(), Signal(), Signal(32)
    bank.elaborate(m, bus, unmapped=flags[0], readonly=flags[1], bad_addr=flags[2])
    return m, bus, values


#: Which registers a test reads as a unit's outputs: none, the IK unit's (as the top
#: does), every third one of the map.
_UNITS = {"none": lambda name: False,
          "ik": lambda name: name.startswith("ik."),
          "every_third": lambda name: sum(map(ord, name)) % 3 == 0}


#: The live registers' two multiplexers (RegisterBank ``read_tree``).
_MUXES = [False, True]


@pytest.mark.parametrize("read_tree", _MUXES)
@pytest.mark.parametrize("units", sorted(_UNITS))
def test_every_register_reads_its_live_value_extended(units, read_tree):
    regmap = ICPlan.build(robot="rvm1", current_loop=True).regmap
    m, bus, values = _bank(regmap, _UNITS[units], read_tree=read_tree)
    master = AvalonMaster(bus)
    rng = random.Random(7)
    seen = []

    async def testbench(ctx):
        for _ in range(3):
            for name, signal in values.items():
                shape = signal.shape()
                low, high = ((-(1 << (shape.width - 1)), (1 << (shape.width - 1)) - 1)
                             if shape.signed else (0, (1 << shape.width) - 1))
                ctx.set(signal, rng.choice([low, high, rng.randint(low, high)]))
            for name, signal in values.items():
                expected = ctx.get(signal) & 0xFFFF_FFFF
                got = await master.read(ctx, regmap.address(name))
                seen.append((name, got == expected))
                assert got == expected, name
            assert ctx.get(bus.readdata) == 0      # outside a read
    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert len(seen) == 3 * len(values) and all(ok for _, ok in seen)


@pytest.mark.parametrize("read_tree", _MUXES)
def test_a_value_that_changes_during_the_wait_state_reads_its_new_value(read_tree):
    regmap = ICPlan.build(1).regmap
    m, bus, values = _bank(regmap, read_tree=read_tree)
    signal = values["axis0.POSITION"]
    result = {}

    async def testbench(ctx):
        ctx.set(signal, -5)
        ctx.set(bus.address, regmap.address("axis0.POSITION") >> 2)
        ctx.set(bus.read, 1)
        await ctx.tick()                      # first cycle: waitrequest high
        ctx.set(signal, 1234)                 # changes before the second cycle
        result["wait"] = ctx.get(bus.waitrequest)
        result["data"] = ctx.get(bus.readdata)
    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert result == {"wait": 0, "data": 1234}


@pytest.mark.parametrize("read_tree", _MUXES)
@pytest.mark.parametrize("name", ["axis2.POSITION", "ik.JOINT1", "axis1.KP_POS"])
def test_the_pins_do_not_reach_readdata_in_the_second_cycle(name, read_tree):
    """The first cycle registers what is read, mirrored or not; the second's data follows
    no pin (a compiled model evaluates the multiplexer once per cycle, not at every pin
    change)."""
    regmap = ICPlan.build(robot="rvm1").regmap
    mirrored = ("axis1.KP_POS", "axis3.KP_POS")
    m, bus, values = _bank(regmap, _UNITS["ik"], mirror=mirrored, read_tree=read_tree)
    master = AvalonMaster(bus)
    seen = []

    async def testbench(ctx):
        for other in mirrored:
            await master.write(ctx, regmap.address(other), 1000)
        await master.write(ctx, regmap.address("axis1.KP_POS"), 77)
        if name not in mirrored:
            ctx.set(values[name], 77)
        ctx.set(values["axis0.SPEED"], 99)
        ctx.set(bus.address, regmap.address(name) >> 2)
        ctx.set(bus.read, 1)
        await ctx.tick()
        seen.append(ctx.get(bus.readdata))
        for other, read in (("axis0.SPEED", 1), ("axis3.KP_POS", 1), ("global.ID", 0)):
            ctx.set(bus.address, regmap.address(other) >> 2)
            ctx.set(bus.read, read)
            seen.append(ctx.get(bus.readdata))
    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert seen == [77] * 4


def _store_bank(regmap, shared_saturator, write_classes=False):
    """A bank of ``regmap`` whose every RW register is a store (every other one mirrored),
    with a count of the ``cfg`` errors of each."""
    m = Module()
    bus = avalon_signature(regmap.address_width).flip().create()
    bank = RegisterBank(regmap, shared_saturator=shared_saturator,
                        write_classes=write_classes)
    stores, errors = {}, {}
    for k, mapped in enumerate(regmap.entries.values()):
        reg, name = mapped.register, mapped.name
        label = name.replace(".", "_")
        if reg.access is Access.RW:
            shape = reg.fmt.shape if reg.fmt is not None else unsigned(reg.width)
            stores[name] = Signal(shape, name=label)
            cfg = Signal(name=f"{label}_cfg")
            errors[name] = Signal(8, name=f"{label}_errors")
            m.d.sync += errors[name].eq(errors[name] + cfg)
            bank.store(name, stores[name], cfg, mirror=k % 2 == 0)
            continue
        if reg.access is not Access.WO:
            shape = reg.fmt.shape if reg.fmt is not None else unsigned(reg.width)
            bank.read(name, Signal(shape, name=label))
        if reg.access is not Access.RO:
            bank.action(name, lambda m, data: None)
    flags = Signal(), Signal(), Signal(32)
    bank.elaborate(m, bus, unmapped=flags[0], readonly=flags[1], bad_addr=flags[2])
    return m, bus, stores, errors


def _written(reg, word):
    """What a store of ``word`` holds and whether it is a cfg error: saturated to its
    format (read as signed for a signed one), or cut to its width."""
    if reg.fmt is None:
        return word & ((1 << reg.width) - 1), word >> reg.width != 0
    value = word - (1 << 32) if reg.fmt.signed and word >> 31 else word
    return saturate_int(value, reg.fmt)


@pytest.mark.parametrize("write_classes", [False, True])
@pytest.mark.parametrize("shared_saturator", [False, True])
def test_every_store_saturates_and_flags_as_the_model_says(shared_saturator, write_classes):
    """Every storage register of the largest map (current loop, IK) takes a write of every
    kind of word at and around its format's limits: it holds the saturated value, its
    ``cfg`` error counts once if the word was out of range, and a read returns the value
    extended, from the bus's memory or through the multiplexer. With one saturator for
    every format as with one per format, and with the write's class decoded from the pins
    as from the registered address."""
    regmap = ICPlan.build(robot="rvm1", current_loop=True).regmap
    m, bus, stores, errors = _store_bank(regmap, shared_saturator, write_classes)
    formats = {(r.fmt.width, r.fmt.signed) for r in map(regmap.register, stores) if r.fmt}
    assert len(formats) >= 4         # the shared saturator does select among formats
    master = AvalonMaster(bus)
    rng = random.Random(11)
    checked = []

    async def testbench(ctx):
        for name, target in stores.items():
            reg = regmap.register(name)
            width = reg.fmt.width if reg.fmt is not None else reg.width
            words = {0, 0xFFFF_FFFF, 0x7FFF_FFFF, 0x8000_0000, rng.getrandbits(32)}
            for edge in (width - 1, width):
                for value in ((1 << edge) - 1, 1 << edge, -(1 << edge), -(1 << edge) - 1):
                    words.add(value & 0xFFFF_FFFF)
            for word in sorted(words):
                before = ctx.get(errors[name])
                await master.write(ctx, regmap.address(name), word)
                await ctx.tick()                  # the posted write lands
                value, over = _written(reg, word)
                assert ctx.get(target) == value, (name, hex(word))
                assert ctx.get(errors[name]) - before == int(over), (name, hex(word))
                got = await master.read(ctx, regmap.address(name))
                assert got == value & 0xFFFF_FFFF, (name, hex(word))
                checked.append((name, over))
    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert len({name for name, _ in checked}) == len(stores)
    assert any(over for _, over in checked) and not all(over for _, over in checked)


@pytest.mark.parametrize("write_classes", [False, True])
def test_store_in_words_read_as_the_registers_they_replace(write_classes):
    """The serial build's registers kept in memories of every axis's
    (:meth:`RegisterBank.store_in` into :class:`hdl.registers.StoreFile` s) beside the same
    registers as stores: on the same random writes (in and out of format, to every axis,
    back to back) and IC resets (asynchronous, as the IC's), a file's ``data`` is, in the
    cycle after one with ``read_en``, the value the register of the axis at ``read_index``
    had in that cycle (0 after a reset, until written), and holds in the others,
    the ``cfg`` errors are the same, and reads return the same words."""
    from hdl.axis import filed_ports
    from hdl.registers import StoreFile
    from hdl.verilog import sync_domain

    plan = ICPlan.build(robot="rvm1")
    regmap, n = plan.regmap, plan.n_axes
    ports = filed_ports(plan.axis)
    assert set(ports) == {"kp_pos", "kp_spd", "ki_spd", "ff_gain", "ferr_limit", "ferr_time",
                          "stall_time"}
    m = Module()
    m.domains.sync = sync = sync_domain()         # the IC's: an asynchronous reset
    buses, errors = [], []
    regs = {(port, k): Signal(shape, name=f"{port}{k}") for port, shape in ports.items()
            for k in range(n)}
    files = {port: StoreFile(shape, n) for port, shape in ports.items()}
    for port, file in files.items():
        m.submodules[f"{port}_file"] = file
    for filed in (False, True):
        bus = avalon_signature(regmap.address_width).flip().create()
        bank = RegisterBank(regmap, shared_saturator=True, write_classes=write_classes)
        cfg = Signal(name=f"cfg_{int(filed)}")
        for mapped in regmap.entries.values():
            reg, name = mapped.register, mapped.name
            port = name.split(".")[1].lower()
            k = int(name[4]) if name.startswith("axis") else None
            if port in ports and k is not None:
                if filed:
                    bank.store_in(name, files[port], k, cfg)
                else:
                    bank.store(name, regs[port, k], cfg, mirror=True)
                continue
            if reg.access is not Access.WO:
                shape = reg.fmt.shape if reg.fmt is not None else unsigned(reg.width)
                bank.read(name, Signal(shape))
            if reg.access is not Access.RO:
                bank.action(name, lambda m, data: None)
        flags = Signal(), Signal(), Signal(32)
        m.submodules[f"bank{int(filed)}"] = side = Module()
        bank.elaborate(side, bus, unmapped=flags[0], readonly=flags[1], bad_addr=flags[2])
        buses.append(bus)
        errors.append(cfg)
    names = [(port, k, f"axis{k}.{port.upper()}") for port in ports for k in range(n)]
    rng = random.Random(5)
    seen = {"compared": 0, "nonzero": 0, "cfg": 0, "resets": 0}

    def word():
        return rng.choice([0, 1, 0xFFFF_FFFF, 0x7FFF, 0x8000, 0xFFFF, 0x1_0000, 0xFF_FFFF,
                           0x100_0000, 0xFF, 0x100, rng.getrandbits(rng.choice([8, 16, 24, 32]))])

    async def testbench(ctx):
        for cycle in range(3000):
            write = rng.random() < 0.6
            _, _, name = rng.choice(names)
            data = word()
            for bus in buses:
                ctx.set(bus.write, write)
                ctx.set(bus.address, regmap.address(name) >> 2)
                ctx.set(bus.writedata, data)
            reset = rng.random() < 0.005
            ctx.set(sync.rst, reset)
            seen["resets"] += reset
            indices = {port: rng.randrange(n) for port in ports}
            enables = {port: rng.random() < 0.7 for port in ports}
            for port, file in files.items():
                ctx.set(file.read_index, indices[port])
                ctx.set(file.read_en, enables[port])
            held = {port: ctx.get(regs[port, indices[port]]) if enables[port]
                    else ctx.get(files[port].data) for port in ports}
            assert ctx.get(errors[0]) == ctx.get(errors[1]), cycle
            seen["cfg"] += ctx.get(errors[0])
            await ctx.tick()
            for port, file in files.items():
                want = 0 if reset and enables[port] else held[port]
                assert ctx.get(file.data) == want, (cycle, port, indices[port])
                seen["compared"] += 1
                seen["nonzero"] += held[port] != 0
        ctx.set(sync.rst, 0)
        for bus in buses:
            ctx.set(bus.write, 0)
        await ctx.tick().repeat(2)
        masters = [AvalonMaster(bus) for bus in buses]
        for _, _, name in names:
            flop, filed = [await master.read(ctx, regmap.address(name)) for master in masters]
            assert flop == filed, name

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert seen["resets"] >= 5 and seen["cfg"] > 100, seen
    assert seen["nonzero"] > seen["compared"] // 2, seen


def test_a_file_index_the_address_bits_do_not_spell_is_decoded():
    """A :class:`hdl.registers.StoreFile` 's write index: the address bits where they spell
    it (the axes' blocks at a power-of-two stride, :func:`test_store_in_words_read_as_the_
    registers_they_replace`), else a decode of the words' addresses."""
    from hdl.bus import _index_of

    address = Signal(9)
    spelled = _index_of(address, {k: 0x104 + 0x20 * k for k in range(5)}, 3)
    decoded = _index_of(address, {0: 0x13, 1: 0x2A, 2: 0x07}, 2)
    m = Module()
    got = Signal(3), Signal(2)
    m.d.comb += [got[0].eq(spelled), got[1].eq(decoded)]
    seen = []

    async def testbench(ctx):
        for k in range(5):
            ctx.set(address, 0x104 + 0x20 * k)
            seen.append(ctx.get(got[0]))
        for k, word in ((0, 0x13), (1, 0x2A), (2, 0x07)):
            ctx.set(address, word)
            seen.append(ctx.get(got[1]))
    sim = Simulator(m)
    sim.add_testbench(testbench)
    sim.run()
    assert len(spelled) == 3
    assert seen == [0, 1, 2, 3, 4, 0, 1, 2]


def test_store_in_rejects_what_does_not_fit_its_file(rejects):
    """``RegisterBank.store_in`` names the register and the bound: a register of another
    width than the file's words, a word outside the file or taken already, a store that is
    not RW; and a file some of whose words have no register is refused when the bank is
    built."""
    from hdl.registers import StoreFile

    regmap = ICPlan.build(robot="rvm1").regmap

    def gains():
        # Made inside each factory, so that `rejects` collects it with the bank.
        return StoreFile(16, 5)

    def bank():
        return RegisterBank(regmap, shared_saturator=True)

    rejects(lambda: StoreFile(16, 0), r"n must be an integer in \[1, 64\], not 0")
    rejects(lambda: bank().store_in("axis0.FERR_LIMIT", gains(), 0, Signal()),
            r"axis0.FERR_LIMIT is 24 bits wide, its file's words 16")
    rejects(lambda: bank().store_in("axis0.KP_POS", gains(), 5, Signal()),
            r"index must be in \[0, 4\], not 5")
    rejects(lambda: bank().store_in("axis0.POSITION", StoreFile(32, 5), 0, Signal()),
            r"axis0.POSITION is ro, not rw")

    def twice():
        b, file = bank(), gains()
        b.store_in("axis0.KP_POS", file, 0, Signal())
        b.store_in("axis1.KP_POS", file, 0, Signal())
    rejects(twice, r"axis1.KP_POS: word 0 of its file is axis0.KP_POS's already")

    def incomplete():
        partial = gains()
        b = RegisterBank(regmap)
        for mapped in regmap.entries.values():
            reg, name = mapped.register, mapped.name
            if name in ("axis0.KP_POS", "axis1.KP_POS"):
                b.store_in(name, partial, int(name[4]), Signal())
                continue
            if reg.access is not Access.WO:
                b.read(name, Signal(reg.fmt.shape if reg.fmt is not None else unsigned(reg.width)))
            if reg.access is not Access.RO:
                b.action(name, lambda m, data: None)
        bus = avalon_signature(regmap.address_width).flip().create()
        b.elaborate(Module(), bus, unmapped=Signal(), readonly=Signal(), bad_addr=Signal(32))
    rejects(incomplete, r"a file of 5 words has registers for words \[0, 1\] only: "
                        r"axis0.KP_POS, axis1.KP_POS")
