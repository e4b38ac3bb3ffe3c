"""The register map in the forms its readers want: a Markdown table (the README), one JSON
object (tools, scripts) and a C header (the Nios II firmware).

Every function takes a :class:`description.regmap.RegisterMap` and reads only its public
API, so all three forms come from the one description of the map and cannot drift apart.
``motion-ic regs --format md|json|c`` prints them for a build.
"""

import re

from .regmap import Access, AXIS_BASE, AXIS_MODES, AXIS_STRIDE, GLOBAL_BASE, IC_ID, IK_BASE


__all__ = ["to_markdown", "to_json", "to_c_header", "DATA_WIDTH"]

#: Width of every register and of the bus data, bits.
DATA_WIDTH = 32


def to_markdown(regmap):
    """The map as the README's Markdown table (axis registers once, as ``axisN``)."""
    return regmap.markdown()


def _axis_number(block):
    match = re.fullmatch(r"axis(\d+)", block)
    return int(match.group(1)) if match else None


def _format(reg):
    """Format of a register's value: the fixed-point format of a numeric register, or its
    width in bits for a bit-field or plain word register."""
    if reg.fmt is None:
        return {"format": None, "width": reg.bits}
    return {"format": str(reg.fmt), "width": reg.fmt.width, "signed": reg.fmt.signed,
            "frac_bits": reg.fmt.frac_bits}


def to_json(regmap, *, build=None):
    """The map as one JSON-serialisable dict.

    Parameters
    ----------
    regmap : RegisterMap
    build : dict, optional
        Further facts about the build (``{"robot": "rvm1"}``), put first in ``"build"``.

    Returns
    -------
    dict
        ``{"build": {..., "n_axes", "current_loop", "has_ik", "duty_format"},
        "id", "data_width", "size", "address_width", "blocks": {"global": {"base"},
        "ik": {"base"}, "axis": {"base", "stride", "count"}}, "registers": [...]}``; each
        register is ``{"block", "name", "address", "offset", "access", "format", "width",
        ["signed", "frac_bits",] "reset", "doc", "fields": [{"name", "lsb", "width",
        "doc"}], ["axis", "axis_base", "axis_stride"]}`` in address order, every axis's
        registers listed. Addresses are bytes; ``format`` is None for a bit-field register.
    """
    registers = []
    for address, mapped in regmap.entries.items():
        reg = mapped.register
        entry = {"block": mapped.block, "name": reg.name, "address": address,
                 "offset": reg.offset, "access": reg.access.value, **_format(reg),
                 "reset": reg.reset, "doc": reg.doc,
                 "fields": [{"name": name, "lsb": lsb, "width": width, "doc": doc}
                            for name, lsb, width, doc in reg.fields]}
        n = _axis_number(mapped.block)
        if n is not None:
            entry.update(axis=n, axis_base=regmap.axis_base(n), axis_stride=AXIS_STRIDE)
        registers.append(entry)
    return {
        "build": {**(build or {}), "n_axes": regmap.n_axes, "current_loop": regmap.current_loop,
                  "has_ik": bool(regmap.ik_registers), "duty_format": str(regmap.duty_format)},
        "id": IC_ID,
        "data_width": DATA_WIDTH,
        "size": regmap.size,
        "address_width": regmap.address_width,
        "blocks": {"global": {"base": GLOBAL_BASE}, "ik": {"base": IK_BASE},
                   "axis": {"base": AXIS_BASE, "stride": AXIS_STRIDE, "count": regmap.n_axes}},
        "registers": registers,
    }


def _c_name(*parts):
    return "_".join(re.sub(r"\W", "_", part).upper() for part in parts)


def _c_comment(text):
    return text.replace("*/", "* /")


def _mask(lsb, width):
    return ((1 << width) - 1) << lsb


def to_c_header(regmap, *, guard="MOTION_IC_REGS_H", prefix="MOTION_IC", command=None):
    """The map as a C99 header for the firmware.

    Global and IK registers get absolute byte addresses, ``<PREFIX>_GLOBAL_FAULT_ADDR``;
    an axis register gets its offset in the axis block, ``<PREFIX>_AXIS_POS_CMD_OFFSET``,
    and ``<PREFIX>_AXIS_ADDR(n, POS_CMD)`` is its byte address on axis ``n``. Every field
    has ``_LSB``, ``_WIDTH`` and ``_MASK`` (in place, unsigned); a numeric register has
    ``_FMT_WIDTH``, ``_FMT_FRAC_BITS`` and ``_FMT_SIGNED`` of its fixed-point format; a
    read/write register has its ``_RESET`` value; the access kind is the comment above each
    register.

    Parameters
    ----------
    regmap : RegisterMap
    guard : str
        Include-guard macro.
    prefix : str
        Prefix of every macro.
    command : str, optional
        The command that made the header, named in its first comment.

    Raises
    ------
    ValueError
        Two macros would get the same name.
    """
    defines = {}
    lines = []

    def define(name, value):
        if name in defines:
            raise ValueError(f"C header: macro {name} would be defined twice")
        defines[name] = value
        lines.append(f"#define {name} {value}")

    def register(macro, label, reg, where):
        fmt = str(reg.fmt) if reg.fmt is not None else f"{reg.bits} bits"
        lines.extend(["", f"/* {label} ({reg.access.value}, {fmt}): {_c_comment(reg.doc)} */"])
        define(f"{macro}_{where[0]}", f"0x{where[1]:04X}u")
        if reg.access is Access.RW:
            define(f"{macro}_RESET", f"0x{reg.reset & 0xFFFFFFFF:08X}u")
        if reg.fmt is not None:
            define(f"{macro}_FMT_WIDTH", f"{reg.fmt.width}u")
            frac = reg.fmt.frac_bits
            define(f"{macro}_FMT_FRAC_BITS", str(frac) if frac >= 0 else f"({frac})")
            define(f"{macro}_FMT_SIGNED", str(int(reg.fmt.signed)))
        for name, lsb, width, doc in reg.fields:
            field = _c_name(macro, name)
            lines.append(f"/* {name}: {_c_comment(doc)} */")
            define(f"{field}_LSB", f"{lsb}u")
            define(f"{field}_WIDTH", f"{width}u")
            define(f"{field}_MASK", f"0x{_mask(lsb, width):08X}u")

    build = (f"{regmap.n_axes} axes, {'an' if regmap.ik_registers else 'no'} IK unit, "
             f"{'with' if regmap.current_loop else 'without'} the current loop")
    head = [f"/* Register map of the motion-ic IC: {build}."]
    if command:
        head.append(f" * Generated by: {_c_comment(command)}")
    head += [
        " *",
        " * Byte addresses as the Nios II sees them; every register is 32 bits wide.",
        f" * Global and IK registers: {prefix}_<BLOCK>_<REG>_ADDR is the address.",
        f" * Axis registers: {prefix}_AXIS_<REG>_OFFSET is the offset in an axis block and",
        f" * {prefix}_AXIS_ADDR(n, <REG>) the address on axis n, e.g.",
        f" * {prefix}_AXIS_ADDR(2, POS_CMD).",
        " * Fields: _LSB, _WIDTH and _MASK (the mask in place). Numeric registers:",
        " * _FMT_WIDTH, _FMT_FRAC_BITS and _FMT_SIGNED of their fixed-point format (the",
        " * value is sign-extended to 32 bits on read). Read/write registers: _RESET.",
        " * Access kinds: rw storage, ro read only, w1c write 1 to clear, wo write strobe.",
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
    ]
    lines.extend(head)
    define(f"{prefix}_ID_VALUE", f"0x{IC_ID:08X}u")
    define(f"{prefix}_N_AXES", f"{regmap.n_axes}u")
    define(f"{prefix}_HAS_CURRENT_LOOP", str(int(regmap.current_loop)))
    define(f"{prefix}_HAS_IK", str(int(bool(regmap.ik_registers))))
    lines.append("")
    define(f"{prefix}_GLOBAL_BASE", f"0x{GLOBAL_BASE:04X}u")
    define(f"{prefix}_IK_BASE", f"0x{IK_BASE:04X}u")
    define(f"{prefix}_AXIS_BASE", f"0x{AXIS_BASE:04X}u")
    define(f"{prefix}_AXIS_STRIDE", f"0x{AXIS_STRIDE:04X}u")
    lines.append("/* Byte address of axis register <REG> on axis n. */")
    define(f"{prefix}_AXIS_ADDR(n, reg)",
           f"({prefix}_AXIS_BASE + (n) * {prefix}_AXIS_STRIDE + {prefix}_AXIS_##reg##_OFFSET)")
    lines.append("")
    lines.append("/* Axis operating modes, values of axis CTRL.mode. */")
    for mode, value in AXIS_MODES.items():
        define(_c_name(prefix, "AXIS_MODE", mode), f"{value}u")

    for address, mapped in regmap.entries.items():
        reg = mapped.register
        n = _axis_number(mapped.block)
        if n is None:
            register(_c_name(prefix, mapped.block, reg.name), mapped.name, reg,
                     ("ADDR", address))
        elif n == 0:
            register(_c_name(prefix, "AXIS", reg.name), f"axisN.{reg.name}", reg,
                     ("OFFSET", reg.offset))
    lines += ["", f"#endif /* {guard} */", ""]
    return "\n".join(lines)
