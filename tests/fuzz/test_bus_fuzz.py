"""Random bus programs against a model of the register map, on the IC in simulation.

The model is written from the register map's description (:mod:`description.regmap`: the
access kinds, formats and fields) and the timing the README and :mod:`hdl.bus` document:
``rw`` storage saturates an out-of-format write to its format and raises the block's
``cfg`` fault (a bit-field register keeps its bits and flags the rest), ``ro`` writes raise
``bus_readonly``, ``w1c`` clears the bits written 1 (an event in the same cycle wins),
``wo`` reads 0, and any access outside the map raises ``bus_unmapped``; both record their
byte address in ``BAD_ADDR``, and unmapped reads return 0. Every read is compared with
the model, so a lost, misrouted, mis-extended or unflagged access fails the test.

The IC is ``MotionIC(2)`` without IK unit and with the shortest loop period (16 cycles,
so ``TICKS`` moves within a program). Its axes stay disabled: a program never sets
``CTRL.enable`` and presets positions within +/-16383 counts, so that no loop or speed
fault appears that the bus did not cause; the model then knows every register but
``SPEED``, whose 16-bit sign extension alone is checked. Each program ends with a read of
every register.

Budget (``derandomize=True``): 25 programs of 20 to 40 accesses with 0 to 3 idle cycles
between them, about 1.2 s each in Amaranth's simulator; the file runs in about 35 s on one
core.
"""

from amaranth.sim import Simulator
from hypothesis import HealthCheck, given, settings, strategies as st

from description.regmap import AXIS_FAULTS, GLOBAL_FAULTS, IC_ID, Access
from hdl.avalon import WORD_BYTES, AvalonMaster
from hdl.top import MotionIC


N_AXES = 2
SPEED_LOG2 = 4
IC = MotionIC(N_AXES, speed_log2=SPEED_LOG2)
REGMAP = IC.regmap
WORD = (1 << 32) - 1
#: Position presets stay within this, so that no speed estimate saturates.
LOAD_SPAN = (1 << (REGMAP.register("axis0.SPEED").fmt.width - 2)) - 1

GLOBAL_BIT = {name: bit for bit, (name, _) in enumerate(GLOBAL_FAULTS)}
AXIS_BIT = {name: bit for bit, (name, _) in enumerate(AXIS_FAULTS)}
TRIPPED = AXIS_BIT["tripped"]
BY_NAME = {mapped.name: address for address, mapped in REGMAP.entries.items()}
UNMAPPED = [word * WORD_BYTES for word in range(1 << REGMAP.address_width)
            if word * WORD_BYTES not in REGMAP.entries]
#: Cycles a program can take at most: its accesses (a read is two cycles), the gaps, and
#: the final sweep of two cycles a register.
MAX_ACCESSES, MAX_GAP = 40, 3
MAX_PROGRAM_CYCLES = MAX_ACCESSES * (2 + MAX_GAP) + 2 * len(REGMAP.entries) + 2
#: Timeouts in cycles (0: off): written 0 or longer than a program, so none expires.
TIMEOUTS = [name for name in BY_NAME if name == "global.WDOG_TIME"]
#: Addresses a program draws from, by kind; the fault registers, TRIP_MASK and BAD_ADDR
#: also as a kind of their own, drawn as often as the rest of the map.
ADDRESSES = {
    **{access.value: [a for a, m in REGMAP.entries.items() if m.register.access is access]
       for access in (Access.RW, Access.RO, Access.WO)},
    "faults": [a for a, m in REGMAP.entries.items()
               if m.register.access is Access.W1C or m.register.name in ("BAD_ADDR",
                                                                         "TRIP_MASK")],
    "unmapped": UNMAPPED,
}


def _signed(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


def _extended(reg):
    """A check that a 32-bit word is a value of ``reg``'s bits extended as its format says:
    the bits above are copies of its sign (signed) or zero."""
    width = reg.bits
    if reg.fmt is not None and reg.fmt.signed:
        return lambda word: word >> (width - 1) in (0, (1 << (33 - width)) - 1)
    return lambda word: word >> width == 0


def _field(register, name):
    return REGMAP.register(register).field(name)


class AxisFaults:
    """An axis's sticky ``FAULT`` bits cycle by cycle, with the trip from ``TRIP_MASK``:
    ``fault' = (fault & ~clear) | events``, plus ``tripped`` when a masked bit of that is
    set. Inputs are booked for the cycle the bus decodes the write in."""

    def __init__(self):
        self.fault = 0
        self.mask = 0
        self.cycle = 0
        self.booked = {}

    def book(self, cycle, *, event=0, clear=0, mask=None):
        entry = self.booked.setdefault(cycle, {"event": 0, "clear": 0, "mask": None})
        entry["event"] |= event
        entry["clear"] |= clear
        if mask is not None:
            entry["mask"] = mask

    def at(self, cycle):
        """The register as it reads in ``cycle``."""
        assert cycle >= self.cycle, "the model only moves forward"
        while self.cycle < cycle:
            entry = self.booked.pop(self.cycle, {"event": 0, "clear": 0, "mask": None})
            kept = (self.fault & ~entry["clear"]) | entry["event"]
            trip = bool(kept & ((1 << TRIPPED) - 1) & self.mask)
            self.fault = kept | (trip << TRIPPED)
            if entry["mask"] is not None:     # TRIP_MASK takes the write at this edge
                self.mask = entry["mask"]
            self.cycle += 1
        return self.fault


class BusModel:
    """The IC as its register map describes it, for the accesses of one program."""

    def __init__(self):
        self.stored = {}                         # rw registers: raw value as stored
        self.global_fault = 0
        self.bad_addr = 0
        self.position = [0] * N_AXES
        self.axis_faults = [AxisFaults() for _ in range(N_AXES)]
        self.pos_period, self.pos_lead = IC.timer.pos_period, IC.timer.pos_lead

    # -- writes: ``cycle`` is the cycle the write is on the pins
    def write(self, cycle, address, data):
        mapped = REGMAP.entries.get(address)
        if mapped is None:
            self.global_fault |= 1 << GLOBAL_BIT["bus_unmapped"]
            self.bad_addr = address
            return
        reg, name, block = mapped.register, mapped.name, mapped.block
        if reg.access is Access.RO:
            self.global_fault |= 1 << GLOBAL_BIT["bus_readonly"]
            self.bad_addr = address
            return
        decode = cycle + 1
        axis = int(block[4:]) if block.startswith("axis") else None
        if name == "global.FAULT":
            self.global_fault &= ~data
            return
        if reg.name == "FAULT":
            self.axis_faults[axis].book(decode, clear=data & ((1 << len(AXIS_FAULTS)) - 1))
            return
        if reg.name == "POS_LOAD":
            self.position[axis] = _signed(data, 32)
            return
        if reg.name == "CTRL":
            value = data & ((1 << reg.width) - 1) & ~_field(name, "index_clear").mask
            overflow = bool(data >> reg.width)
            # Two-bit selectors with three meanings: 3 saturates to 2 and raises cfg.
            for selector in ("mode", "ff"):
                field = _field(name, selector)
                if (value & field.mask) >> field.lsb == 3:
                    value = value & ~field.mask | 2 << field.lsb
                    overflow = True
        elif reg.fmt is not None:
            word = _signed(data, 32) if reg.fmt.signed else data
            value = min(max(word, reg.fmt.min_raw), reg.fmt.max_raw)
            overflow = value != word
        else:
            value = data & ((1 << reg.width) - 1)
            overflow = bool(data >> reg.width)
        self.stored[name] = value
        if reg.name == "TRIP_MASK":
            self.axis_faults[axis].book(decode, mask=value)
        if overflow and axis is None:
            self.global_fault |= 1 << GLOBAL_BIT["cfg"]
        elif overflow:
            self.axis_faults[axis].book(decode, event=1 << AXIS_BIT["cfg"])

    # -- reads: ``cycle`` is the cycle ``readdata`` is taken in; returns the 32-bit word,
    # or a predicate for a register the model does not follow
    def read(self, cycle, address):
        mapped = REGMAP.entries.get(address)
        if mapped is None:
            self.global_fault |= 1 << GLOBAL_BIT["bus_unmapped"]
            self.bad_addr = address
            return 0
        reg, name, block = mapped.register, mapped.name, mapped.block
        axis = int(block[4:]) if block.startswith("axis") else None
        if name == "global.ID":
            return IC_ID
        if name == "global.CONFIG":
            config = N_AXES << _field(name, "n_axes").lsb
            return config | int(IC.current_loop) << _field(name, "current_loop").lsb
        if name == "global.CLK_HZ":
            return round(IC.clk_freq)
        if name == "global.TICKS":
            return (cycle + self.pos_lead) // self.pos_period
        if name == "global.FAULT":
            return self.global_fault
        if name == "global.BAD_ADDR":
            return self.bad_addr
        if reg.access is Access.WO:
            return 0
        if reg.name == "FAULT":
            return self.axis_faults[axis].at(cycle)
        if reg.name == "POSITION":
            return self.position[axis] & WORD
        if reg.name == "SPEED":
            return _extended(reg)
        if reg.name == "STATUS":
            braking = self.stored.get(f"axis{axis}.CTRL", 0) & _field(f"axis{axis}.CTRL",
                                                                       "brake").mask
            return bool(braking) << _field(name, "braking").lsb
        if reg.name == "SPEED_REF":
            ctrl = _field(f"axis{axis}.CTRL", "mode")
            mode = (self.stored.get(f"axis{axis}.CTRL", 0) & ctrl.mask) >> ctrl.lsb
            return self.stored.get(f"axis{axis}.SPD_CMD", 0) & WORD if mode == 1 else 0
        if reg.name in ("DUTY", "INDEX_POS", "ILLEGAL_COUNT"):
            return 0                       # disabled axes, still encoders
        if reg.access is Access.RO:
            return _extended(reg)          # a register this model does not follow
        return self.stored.get(name, 0) & WORD

    def irq(self, cycle):
        return bool(self.global_fault) or any(f.at(cycle) for f in self.axis_faults)


# ------------------------------------------------------------------ programs

def _edges(address):
    """Data words at the edges of the register at ``address``: its format's ends and one
    past them, its field width and one past it, and the 32-bit extremes."""
    words = [0, 1, WORD, 1 << 31, (1 << 31) - 1]
    mapped = REGMAP.entries.get(address)
    if mapped is not None:
        reg = mapped.register
        if reg.fmt is not None:
            words += [reg.fmt.min_raw, reg.fmt.min_raw - 1, reg.fmt.max_raw,
                      reg.fmt.max_raw + 1]
        else:
            words += [(1 << reg.width) - 1, 1 << reg.width]
    return [w & WORD for w in words]


@st.composite
def accesses(draw):
    address = draw(st.one_of(*[st.sampled_from(ADDRESSES[kind]) for kind in
                               ("rw", "rw", "ro", "faults", "faults", "wo", "unmapped")]))
    write = draw(st.booleans())
    data = draw(st.one_of(st.integers(0, WORD), st.sampled_from(_edges(address))))
    name = REGMAP.entries[address].name if address in REGMAP.entries else ""
    if name.endswith(".CTRL") and name.startswith("axis"):
        data &= ~_field(name, "enable").mask          # the axes stay disabled
    if name.endswith(".POS_LOAD"):
        data = draw(st.integers(-LOAD_SPAN, LOAD_SPAN)) & WORD
    if name in TIMEOUTS and data:
        data = max(data, MAX_PROGRAM_CYCLES)
    gap = draw(st.integers(0, MAX_GAP))
    return ("write" if write else "read", address, data, gap)


programs = st.lists(accesses(), min_size=20, max_size=MAX_ACCESSES)


class Clock:
    """Counts the clock edges a testbench awaits: ``cycle`` is the cycle it is in."""

    def __init__(self):
        self.cycle = 0

    async def tick(self, ctx):
        await ctx.tick()
        self.cycle += 1


def run_program(program, model=None):
    """Play ``program`` on a fresh IC and on ``model`` (a new :class:`BusModel` when not
    given); returns the mismatches and the addresses of the reads checked."""
    model = BusModel() if model is None else model
    clock = Clock()
    master = AvalonMaster(IC.bus, tick=clock.tick)
    mismatches, checked = [], []

    async def read(ctx, address, what):
        start = clock.cycle
        got = await master.read(ctx, address)
        assert clock.cycle == start + 2, f"read of {address:#x} took {clock.cycle - start} cycles"
        want = model.read(start + 1, address)
        ok = want(got) if callable(want) else got == want
        checked.append(address)
        if not ok:
            mismatches.append((what, f"{address:#05x}", REGMAP.entries[address].name
                               if address in REGMAP.entries else "unmapped", got,
                               None if callable(want) else want))

    async def bench(ctx):
        master.idle(ctx)
        for step, (kind, address, data, gap) in enumerate(program):
            for _ in range(gap):
                await clock.tick(ctx)
            if kind == "write":
                model.write(clock.cycle, address, data)
                await master.write(ctx, address, data)
            else:
                await read(ctx, address, f"step {step}")
        # Let the last write land, then read every register once.
        await clock.tick(ctx)
        for address in sorted(REGMAP.entries):
            await read(ctx, address, "final sweep")
        await clock.tick(ctx)
        assert clock.cycle <= MAX_PROGRAM_CYCLES
        if bool(ctx.get(IC.irq)) != model.irq(clock.cycle):
            mismatches.append(("irq", ctx.get(IC.irq), model.irq(clock.cycle)))

    sim = Simulator(IC)
    sim.add_clock(1 / IC.clk_freq)
    sim.add_testbench(bench)
    sim.run()
    return mismatches, checked


def test_model_on_a_hand_written_program():
    """The model and the bench on a program whose outcome is worked out by hand."""
    kp = BY_NAME["axis1.KP_SPD"]
    gain_max = REGMAP.register("axis1.KP_SPD").fmt.max_raw
    hole = BY_NAME["axis0.POS_LOAD"] + 2 * WORD_BYTES
    position = BY_NAME["axis0.POSITION"]
    cfg, tripped = 1 << AXIS_BIT["cfg"], 1 << TRIPPED
    program = [
        ("write", kp, 1 << 16, 0),                                 # 16.0: saturates
        ("read", kp, 0, 0),
        ("read", BY_NAME["axis1.FAULT"], 0, 0),
        ("write", BY_NAME["axis1.TRIP_MASK"], cfg, 0),
        ("read", BY_NAME["axis1.FAULT"], 0, 0),                    # not tripped yet
        ("read", BY_NAME["axis1.FAULT"], 0, 0),                    # now tripped
        ("write", hole, 7, 1),
        ("write", position, 7, 0),
        ("read", BY_NAME["global.FAULT"], 0, 0),
        ("read", BY_NAME["global.BAD_ADDR"], 0, 0),
        ("write", BY_NAME["axis0.POS_LOAD"], (-5) & WORD, 0),
        ("read", position, 0, 0),
    ] + [("read", BY_NAME["global.ID"], 0, 0)] * 8
    model = BusModel()
    model.write(0, kp, 1 << 16)
    assert model.read(3, kp) == gain_max
    assert model.read(3, BY_NAME["axis1.FAULT"]) == cfg
    model.write(5, BY_NAME["axis1.TRIP_MASK"], cfg)
    assert model.read(7, BY_NAME["axis1.FAULT"]) == cfg
    assert model.read(9, BY_NAME["axis1.FAULT"]) == cfg | tripped
    model.write(11, hole, 7)
    model.write(12, position, 7)
    assert model.read(14, BY_NAME["global.FAULT"]) == 0b11
    assert model.read(16, BY_NAME["global.BAD_ADDR"]) == position
    assert model.read(20, BY_NAME["axis0.POS_LOAD"]) == 0
    assert model.read(40, BY_NAME["global.TICKS"]) == (40 + 8) // 32
    mismatches, checked = run_program(program)
    assert mismatches == []
    assert len(checked) == sum(kind == "read" for kind, *_ in program) + len(REGMAP.entries)


def test_ticks_read_at_every_phase_of_the_position_period():
    """``TICKS`` read at every cycle of a position period and past it (three cycles a
    read, prime to the period), against the model's cycle count."""
    ticks = BY_NAME["global.TICKS"]
    reads = 2 * IC.timer.pos_period
    mismatches, checked = run_program([("read", ticks, 0, 1)] * reads)
    assert mismatches == [] and checked.count(ticks) == reads + 1
    assert BusModel().read(IC.timer.pos_period - IC.timer.pos_lead - 1, ticks) == 0
    assert BusModel().read(IC.timer.pos_period - IC.timer.pos_lead, ticks) == 1


def test_a_broken_register_is_caught():
    """The bench fails when the model expects another value: a read-back of a register
    written with a value the model is told is different."""
    kp = BY_NAME["axis0.KP_POS"]

    class Misled(BusModel):
        def write(self, cycle, address, data):
            super().write(cycle, address, data ^ 1 if address == kp else data)

    mismatches, _ = run_program([("write", kp, 100, 0), ("read", kp, 0, 0)], Misled())
    assert ("step 1", f"{kp:#05x}", "axis0.KP_POS", 100, 101) in mismatches


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(program=programs)
def test_random_programs_match_the_register_map(program):
    mismatches, checked = run_program(program)
    assert mismatches == []
    assert len(checked) == sum(kind == "read" for kind, *_ in program) + len(REGMAP.entries)
