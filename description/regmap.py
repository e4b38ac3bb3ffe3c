"""The IC's register map: one table that the gateware, the firmware model, the tests and the
README all read.

The bus is Avalon-MM style with 32-bit data. Offsets here are byte addresses, as the Nios II
sees them; the slave's ``address`` port carries the word address (byte address / 4).

Access kinds:

``RW``   read/write storage. A written value outside the register's format is saturated to
         the nearest end and raises the block's ``cfg`` fault: nothing wraps silently.
``RO``   read only. A write is not ignored: it raises the global ``bus_readonly`` fault.
``W1C``  sticky fault bits; a write clears the bits written as 1. A fault raised in the same
         cycle as its clear stays set, so no event is lost.
``WO``   write strobe (an action such as presetting a position); reads return 0.

Any access to an address that is not in the map raises ``bus_unmapped`` and records the
address in ``BAD_ADDR``; reads of unmapped addresses return 0.
"""

import enum
from dataclasses import dataclass, field
from typing import NamedTuple

from .fixed import Q, QFormat
from .poses import POSE_NAMES
from .formats import (ANGLE_FORMAT, CURRENT_FORMAT, FERR_LIMIT_FORMAT, GAIN_FORMAT,
                      LENGTH_FORMAT, OC_LIMIT_FORMAT, POSITION_FORMAT, SPEED_FORMAT,
                      SPEED_REF_FORMAT, TRIP_TIME_FORMAT, WATCHDOG_FORMAT)


__all__ = [
    "Access", "Register", "Field", "RegisterMap", "AXIS_FAULT_FIELDS", "GLOBAL_FAULT_FIELDS", "AXIS_FAULTS", "GLOBAL_FAULTS", "AXIS_MODES",
    "FF_SOURCES", "IC_ID", "GLOBAL_BASE", "IK_BASE", "AXIS_BASE", "AXIS_STRIDE",
    "POSITION_FORMAT", "SPEED_REF_FORMAT", "CURRENT_FORMAT", "ANGLE_FORMAT", "LENGTH_FORMAT",
    "ik_registers",
]


class Access(enum.Enum):
    RW = "rw"
    RO = "ro"
    W1C = "w1c"
    WO = "wo"


#: Read from ``ID``: ASCII "MOIC".
IC_ID = 0x4D4F4943

GLOBAL_BASE = 0x000
IK_BASE = 0x100
AXIS_BASE = 0x400
AXIS_STRIDE = 0x80


#: Axis operating modes (CTRL.mode).
AXIS_MODES = {"position": 0, "speed": 1, "duty": 2}

#: Sources of an axis's speed feedforward (CTRL.ff): none; FF_CMD, written by the firmware
#: before each POS_CMD and taken with it; or the IC's own difference of successive position
#: commands at the position ticks.
FF_SOURCES = {"off": 0, "firmware": 1, "ic": 2}

#: Sticky per-axis fault bits (axis FAULT and TRIP_MASK), in bit order.
AXIS_FAULTS = (
    ("pos_sat", "position-loop output (speed reference) clipped"),
    ("spd_sat", "speed-loop output clipped"),
    ("spd_windup", "speed-loop integrator clamped or held"),
    ("cur_sat", "current-loop output clipped"),
    ("cur_windup", "current-loop integrator clamped or held"),
    ("duty_clip", "PWM duty command clipped to +/- duty_max"),
    ("qep_illegal", "illegal encoder transition (A and B changed together)"),
    ("qep_overflow", "position counter reached its limit (saturated, not wrapped)"),
    ("spd_overflow", "speed estimate saturated"),
    ("cfg", "a value written to this axis did not fit its format and was saturated"),
    ("following", "|POS_CMD - POSITION| over FERR_LIMIT for FERR_TIME position ticks"),
    ("stall", "duty at +/- duty_max with |SPEED| <= 1 for STALL_TIME position ticks"),
    ("overcurrent", "|current sample| over OC_LIMIT (current-loop ICs only)"),
    ("ff_sat", "speed feedforward term, or the speed reference with it, clipped; or the "
               "speed loop's output with the torque feedforward (TRQ_FF) clipped"),
    ("tripped", "a fault in TRIP_MASK disabled the axis (clear FAULT to re-arm)"),
)

#: Sticky global fault bits (global FAULT), in bit order.
GLOBAL_FAULTS = (
    ("bus_unmapped", "access to an address that is not in the map (see BAD_ADDR)"),
    ("bus_readonly", "write to a read-only register (see BAD_ADDR)"),
    ("cfg", "a value written to a global register did not fit its format"),
    ("watchdog", "no command written for WDOG_TIME cycles: every axis off until cleared"),
)


@dataclass(frozen=True)
class Register:
    """One 32-bit bus register.

    Attributes
    ----------
    name : str
    offset : int
        Byte offset inside its block.
    access : Access
    fmt : QFormat or None
        Number format of the value, for numeric registers (sign-extended on read).
    width : int
        Bits used, for bit-field registers.
    fields : tuple of Field
        Bit fields, for bit-field registers (given as ``(name, lsb, width, doc)`` tuples or
        :class:`Field`; stored as :class:`Field`). The gateware builds its typed layouts
        from them (:func:`hdl.registers.layout`), so the bits it decodes are the ones
        documented here.
    doc : str
    """

    name: str
    offset: int
    access: Access
    doc: str
    fmt: QFormat | None = None
    width: int = 32
    fields: tuple = ()
    reset: int = 0

    def __post_init__(self):
        fields = tuple(Field(*f) for f in self.fields)
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: field names must be unique, not {names}")
        for f in fields:
            if f.lsb < 0 or f.width < 1 or f.lsb + f.width > self.width:
                raise ValueError(f"{self.name}.{f.name}: bits [{f.lsb + f.width - 1}:{f.lsb}] "
                                 f"outside the register's {self.width} bits")
        object.__setattr__(self, "fields", fields)

    @property
    def bits(self):
        return self.fmt.width if self.fmt is not None else self.width

    def field(self, name):
        """The :class:`Field` called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}; it has "
                       f"{', '.join(f.name for f in self.fields) or 'none'}")


class Field(NamedTuple):
    """One bit field of a register: bits ``[lsb + width - 1 : lsb]``."""

    name: str
    lsb: int
    width: int
    doc: str

    @property
    def mask(self):
        """The field's bits in the register word."""
        return ((1 << self.width) - 1) << self.lsb


def _flag_fields(flags):
    return tuple(Field(name, bit, 1, doc) for bit, (name, doc) in enumerate(flags))


#: The bit fields of an axis's FAULT register (and, all but ``tripped``, of TRIP_MASK).
AXIS_FAULT_FIELDS = _flag_fields(AXIS_FAULTS)
#: The bit fields of the global FAULT register.
GLOBAL_FAULT_FIELDS = _flag_fields(GLOBAL_FAULTS)


GLOBAL_REGISTERS = (
    Register("ID", 0x00, Access.RO, 'IC identifier, ASCII "MOIC"'),
    Register("CONFIG", 0x04, Access.RO, "build configuration", fields=(
        ("n_axes", 0, 8, "number of axes"),
        ("current_loop", 8, 1, "axes have the inner PI current loop"),
        ("has_ik", 9, 1, "IK unit present"),
    )),
    Register("CLK_HZ", 0x08, Access.RO, "system clock frequency in Hz"),
    Register("TICKS", 0x0C, Access.RO, "position-loop ticks since reset (wraps: a free-running counter)"),
    Register("FAULT", 0x10, Access.W1C, "sticky global faults", width=len(GLOBAL_FAULTS),
             fields=GLOBAL_FAULT_FIELDS),
    Register("BAD_ADDR", 0x14, Access.RO, "byte address of the last unmapped or read-only access"),
    Register("WDOG_TIME", 0x18, Access.RW, "watchdog time, clock cycles (0: off); a write to "
             "it or to any axis CTRL, POS_CMD, SPD_CMD or DUTY_CMD restarts it",
             fmt=WATCHDOG_FORMAT),
)


def axis_registers(*, current_loop, duty_format, gain_format=GAIN_FORMAT):
    regs = [
        Register("CTRL", 0x00, Access.RW, "axis control", width=8, fields=(
            ("enable", 0, 1, "1: PWM runs and loops close; 0: all gates off, loops reset"),
            ("brake", 1, 1, "1: both low sides on (dynamic brake), loops reset"),
            ("mode", 2, 2, "0 position, 1 speed, 2 duty (3 is saturated to 2 with a cfg fault)"),
            ("hold", 4, 1, "hold the loop integrators at zero"),
            ("index_clear", 5, 1, "write 1: clear the index latch (reads 0)"),
            ("ff", 6, 2, "speed feedforward: 0 off, 1 FF_CMD, 2 the IC's difference of "
             "successive POS_CMD (3 is saturated to 2 with a cfg fault)"),
        )),
        Register("POS_CMD", 0x04, Access.RW, "position command (position mode), counts",
                 fmt=POSITION_FORMAT),
        Register("SPD_CMD", 0x08, Access.RW, "speed command (speed mode), counts/speed period",
                 fmt=SPEED_REF_FORMAT),
        Register("DUTY_CMD", 0x0C, Access.RW, "duty command (duty mode), PWM counts",
                 fmt=duty_format),
        Register("KP_POS", 0x10, Access.RW, "position-loop P gain", fmt=gain_format),
        Register("KP_SPD", 0x14, Access.RW, "speed-loop P gain", fmt=gain_format),
        Register("KI_SPD", 0x18, Access.RW, "speed-loop I gain", fmt=gain_format),
    ]
    if current_loop:
        regs += [
            Register("KP_CUR", 0x1C, Access.RW, "current-loop P gain (current-loop ICs only)", fmt=gain_format),
            Register("KI_CUR", 0x20, Access.RW, "current-loop I gain (current-loop ICs only)", fmt=gain_format),
        ]
    regs += [
        Register("TRIP_MASK", 0x24, Access.RW, "faults that disable the axis",
                 width=len(AXIS_FAULTS) - 1, fields=AXIS_FAULT_FIELDS[:-1]),
        Register("FAULT", 0x28, Access.W1C, "sticky axis faults", width=len(AXIS_FAULTS),
                 fields=AXIS_FAULT_FIELDS),
        Register("STATUS", 0x2C, Access.RO, "axis status", width=4, fields=(
            ("running", 0, 1, "enabled and not tripped"),
            ("dir", 1, 1, "direction of the last encoder count (1 = up)"),
            ("index_seen", 2, 1, "an index pulse was latched since the last index_clear"),
            ("braking", 3, 1, "brake requested"),
        )),
        Register("POSITION", 0x30, Access.RO, "encoder position, counts", fmt=POSITION_FORMAT),
        Register("SPEED", 0x34, Access.RO, "measured speed, counts/speed period", fmt=SPEED_FORMAT),
        Register("SPEED_REF", 0x38, Access.RO, "speed reference in use, counts/speed period",
                 fmt=SPEED_REF_FORMAT),
        Register("DUTY", 0x3C, Access.RO, "duty applied to the PWM, counts", fmt=duty_format),
        Register("INDEX_POS", 0x40, Access.RO, "position latched at the last index pulse",
                 fmt=POSITION_FORMAT),
        Register("ILLEGAL_COUNT", 0x44, Access.RO, "illegal encoder transitions (saturating)",
                 width=16),
        Register("POS_LOAD", 0x48, Access.WO, "write: preset the encoder position to this value",
                 fmt=POSITION_FORMAT),
    ]
    if current_loop:
        regs += [
            Register("CURRENT", 0x4C, Access.RO, "last current sample, ADC counts (current-loop ICs only)",
                     fmt=CURRENT_FORMAT),
            Register("CUR_REF", 0x50, Access.RO, "current reference, ADC counts (current-loop ICs only)",
                     fmt=CURRENT_FORMAT),
        ]
    regs += [
        Register("FERR_LIMIT", 0x54, Access.RW, "following-error limit, counts (0: trip off)",
                 fmt=FERR_LIMIT_FORMAT),
        Register("FERR_TIME", 0x58, Access.RW, "position ticks over FERR_LIMIT before the "
                 "following fault (0 and 1: the first)", fmt=TRIP_TIME_FORMAT),
        Register("STALL_TIME", 0x5C, Access.RW, "position ticks of saturated duty with |SPEED| "
                 "<= 1 before the stall fault (0: trip off)", fmt=TRIP_TIME_FORMAT),
    ]
    if current_loop:
        regs.append(Register("OC_LIMIT", 0x60, Access.RW, "overcurrent limit on |CURRENT|, "
                             "ADC counts (0: trip off; current-loop ICs only)",
                             fmt=OC_LIMIT_FORMAT))
    regs += [
        Register("FF_CMD", 0x64, Access.RW, "speed feedforward (CTRL.ff = 1), counts/speed "
                 "period; taken by the next POS_CMD write", fmt=SPEED_REF_FORMAT),
        Register("FF_GAIN", 0x68, Access.RW, "speed feedforward gain (1.0: full feedforward)",
                 fmt=gain_format),
        Register("TRQ_FF", 0x6C, Access.RW, "torque feedforward (position mode): added to the "
                 "speed loop's output, " + ("current reference, ADC counts" if current_loop
                                            else "duty counts")
                 + ", the sum clipped to the loop's limit (ff_sat); taken by the next POS_CMD "
                 "write and applied from the next speed-loop output",
                 fmt=CURRENT_FORMAT if current_loop else duty_format),
    ]
    return tuple(regs)


#: Offset of the first IK result registers (one word per joint).
IK_COUNTS_OFFSET = 0x20
IK_POSITION_OFFSET = 0x40


def ik_registers(*, dof, kinematics):
    """Registers of the IK unit at ``IK_BASE`` for a robot with ``dof`` joints."""
    regs = [
        Register("CTRL", 0x00, Access.RW, "IK control", width=3, fields=(
            ("start", 0, 1, "write 1: solve for the target in X..ROLL (reads 0)"),
            ("elbow", 1, 1, "elbow configuration: 0 elbow joint positive, 1 negative"),
            ("apply", 2, 1, "on a solution without flags, load every axis POS_CMD with it"),
        )),
        Register("STATUS", 0x04, Access.RO, "IK status", width=3 + dof, fields=(
            ("busy", 0, 1, "solving"),
            ("valid", 1, 1, "results below belong to the last start"),
            ("out_of_reach", 2, 1, "target outside the workspace: results are not a solution"),
            ("joint_limit", 3, dof, "bit per joint: solution outside the joint range"),
        )),
        Register("X", 0x08, Access.RW, "target x, mm", fmt=LENGTH_FORMAT),
        Register("Y", 0x0C, Access.RW, "target y, mm", fmt=LENGTH_FORMAT),
        Register("Z", 0x10, Access.RW, "target z, mm", fmt=LENGTH_FORMAT),
    ]
    for k, name in enumerate(POSE_NAMES[kinematics][3:]):
        regs.append(Register(name.upper(), 0x14 + 4 * k, Access.RW, f"tool {name}, binary angle",
                             fmt=ANGLE_FORMAT))
    regs.append(Register("CYCLES", 0x1C, Access.RO, "clock cycles from the last start to valid"))
    for i in range(dof):
        regs.append(Register(f"COUNTS{i}", IK_COUNTS_OFFSET + 4 * i, Access.RO,
                             f"joint {i + 1} target, encoder counts", fmt=POSITION_FORMAT))
    for i in range(dof):
        regs.append(Register(f"JOINT{i}", IK_POSITION_OFFSET + 4 * i, Access.RO,
                             f"joint {i + 1} position: binary angle, or mm Q15.16 if prismatic",
                             fmt=Q(31, 0)))
    return tuple(regs)


@dataclass(frozen=True)
class MappedRegister:
    """A register placed in the address space: ``block`` is "global", "ik" or "axis<N>"."""

    block: str
    register: Register
    address: int

    @property
    def name(self):
        return f"{self.block}.{self.register.name}"


@dataclass
class RegisterMap:
    """The address space of one IC configuration.

    Parameters
    ----------
    n_axes : int
    current_loop : bool
    duty_format : QFormat
        Format of the PWM duty (from the PWM's ``duty_max``).
    ik_registers : tuple of Register
        Registers of the IK unit, at ``IK_BASE``; empty without an IK unit.
    """

    n_axes: int
    current_loop: bool
    duty_format: QFormat
    ik_registers: tuple = ()
    entries: dict = field(init=False, repr=False)
    #: Byte address of every register by name (``address``; the firmware looks registers
    #: up by name at every bus access).
    _addresses: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.n_axes, int) or not 1 <= self.n_axes <= 8:
            raise ValueError(f"n_axes must be an integer in [1, 8], not {self.n_axes!r}")
        entries = {}

        def place(block, base, regs, limit):
            for reg in regs:
                if reg.offset % 4 or not 0 <= reg.offset < limit:
                    raise ValueError(f"{block}.{reg.name}: offset {reg.offset:#x} outside the block")
                mapped = MappedRegister(block, reg, base + reg.offset)
                if mapped.address in entries:
                    raise ValueError(f"{mapped.name} overlaps {entries[mapped.address].name}")
                entries[mapped.address] = mapped

        place("global", GLOBAL_BASE, GLOBAL_REGISTERS, IK_BASE - GLOBAL_BASE)
        place("ik", IK_BASE, self.ik_registers, AXIS_BASE - IK_BASE)
        axis_regs = axis_registers(current_loop=self.current_loop, duty_format=self.duty_format)
        for n in range(self.n_axes):
            place(f"axis{n}", self.axis_base(n), axis_regs, AXIS_STRIDE)
        self.entries = dict(sorted(entries.items()))
        self._addresses = {mapped.name: address for address, mapped in self.entries.items()}

    @staticmethod
    def axis_base(n):
        return AXIS_BASE + n * AXIS_STRIDE

    @property
    def size(self):
        """Bytes of address space decoded (a power of two)."""
        end = max(self.entries) + 4
        return 1 << (end - 1).bit_length()

    @property
    def address_width(self):
        """Width of the slave's word ``address`` port."""
        return (self.size // 4 - 1).bit_length()

    def address(self, name):
        """Byte address of ``"global.FAULT"``, ``"axis2.POS_CMD"``, ``"ik.X"``..."""
        try:
            return self._addresses[name]
        except (KeyError, TypeError):
            raise KeyError(f"no register {name!r} in this map") from None

    def register(self, name):
        return self.entries[self.address(name)].register

    def markdown(self):
        """The map as a Markdown table (README)."""
        lines = ["| address | register | access | format | description |",
                 "|---|---|---|---|---|"]
        for addr, mapped in self.entries.items():
            block = mapped.block
            if block.startswith("axis"):
                if block != "axis0":
                    continue
                block = "axisN"
                addr_s = f"0x{AXIS_BASE:03X} + N*0x{AXIS_STRIDE:02X} + 0x{mapped.register.offset:02X}"
            else:
                addr_s = f"0x{addr:03X}"
            reg = mapped.register
            fmt = str(reg.fmt) if reg.fmt is not None else f"{reg.width} bits"
            doc = reg.doc
            if reg.fields:
                doc += ": " + "; ".join(
                    f"[{lsb + w - 1}:{lsb}] {n}" if w > 1 else f"[{lsb}] {n}"
                    for n, lsb, w, _ in reg.fields)
            lines.append(f"| {addr_s} | {block}.{reg.name} | {reg.access.value} | {fmt} | {doc} |")
        return "\n".join(lines)
