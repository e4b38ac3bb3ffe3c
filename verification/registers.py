"""The IC's registers by name, for a testbench: addresses, access kinds, number formats and
bit fields, from :mod:`description.regmap` (or from the JSON that ``motion-ic regs --format
json`` prints), so a bench never keeps its own copy of the map.

Nothing here touches a simulator: :class:`Registers` turns ``"axis0.CTRL"`` and
``enable=1, mode="duty"`` into a byte address and a 32-bit word, and a word read back into a
signed value or a dict of fields. :class:`verification.avalon.AvalonMaster` puts it on the
bus.
"""

import json
from dataclasses import dataclass
from pathlib import Path

from description.regmap import AXIS_MODES, RegisterMap


__all__ = ["Registers", "RegisterInfo", "DATA_WIDTH"]

#: Width of the bus data and of every register word, bits.
DATA_WIDTH = 32
_MASK = (1 << DATA_WIDTH) - 1

#: Named values a field accepts besides integers (CTRL.mode takes "position", "speed",
#: "duty").
_FIELD_VALUES = {"mode": AXIS_MODES}


@dataclass(frozen=True)
class RegisterInfo:
    """One mapped register as a testbench needs it.

    Attributes
    ----------
    name : str
        ``"<block>.<register>"``, e.g. ``"axis0.CTRL"``.
    address : int
        Byte address (the bus's word ``address`` is this / 4).
    access : str
        ``"rw"``, ``"ro"``, ``"w1c"`` or ``"wo"``.
    signed : bool
        Reads are sign-extended from the register's width.
    width : int
        Bits the register holds.
    fields : dict
        ``{field name: (lsb, width)}``; empty for a numeric register.
    """

    name: str
    address: int
    access: str
    signed: bool
    width: int
    fields: dict

    @property
    def word(self):
        """The word address, as the IC's ``bus__address`` port takes it."""
        return self.address // (DATA_WIDTH // 8)


class Registers:
    """Register lookup and encoding for one build of the IC.

    Parameters
    ----------
    regmap : description.regmap.RegisterMap, description.plan.ICPlan, dict, str or Path, optional
        The map: a :class:`RegisterMap`, a plan (its ``regmap``), the dict of
        :func:`description.regexport.to_json` or the path of a file holding that JSON
        (``motion-ic regs --format json > regs.json``). When not given, the map of the
        default build (``motion-ic verilog``: RV-M1, 5 axes, no current loop).
    """

    def __init__(self, regmap=None):
        if regmap is None:
            from description.plan import ICPlan
            regmap = ICPlan.build(robot="rvm1").regmap
        elif hasattr(regmap, "regmap") and not isinstance(regmap, RegisterMap):
            regmap = regmap.regmap
        if isinstance(regmap, (str, Path)):
            regmap = json.loads(Path(regmap).read_text())
        if isinstance(regmap, RegisterMap):
            entries = [RegisterInfo(
                name=m.name, address=address, access=m.register.access.value,
                signed=bool(m.register.fmt is not None and m.register.fmt.signed),
                width=m.register.bits,
                fields={f.name: (f.lsb, f.width) for f in m.register.fields})
                for address, m in regmap.entries.items()]
        elif isinstance(regmap, dict) and "registers" in regmap:
            entries = [RegisterInfo(
                name=f"{r['block']}.{r['name']}", address=r["address"], access=r["access"],
                signed=bool(r.get("signed", False)), width=r["width"],
                fields={f["name"]: (f["lsb"], f["width"]) for f in r["fields"]})
                for r in regmap["registers"]]
        else:
            raise TypeError("regmap must be a RegisterMap, an ICPlan, the dict of "
                            "motion-ic regs --format json or the path of that JSON, "
                            f"not {type(regmap).__name__}")
        self._by_name = {info.name: info for info in entries}

    def __contains__(self, name):
        return name in self._by_name

    def __iter__(self):
        return iter(self._by_name.values())

    def __getitem__(self, name):
        """The :class:`RegisterInfo` of ``"axis0.CTRL"``, ``"global.ID"``, ``"ik.X"``..."""
        try:
            return self._by_name[name]
        except KeyError:
            block = name.partition(".")[0]
            known = sorted(n.partition(".")[2] for n in self._by_name
                           if n.partition(".")[0] == block)
            hint = (f"; {block} has {', '.join(known)}" if known else
                    f"; the blocks are {', '.join(sorted({n.partition('.')[0] for n in self._by_name}))}")
            raise KeyError(f"no register {name!r} in this map{hint}") from None

    def encode(self, name, value=None, **fields):
        """The 32-bit word that writes ``value`` (an int; negative as two's complement) or,
        for a bit-field register, the fields given by name (the rest 0).

        Raises
        ------
        ValueError
            If both or neither of ``value`` and fields are given, a field value does not
            fit its bits, or ``value`` does not fit 32 bits.
        KeyError
            For an unknown register or field.
        """
        reg = self[name]
        if fields and value is not None:
            raise ValueError(f"{name}: give a value or fields, not both")
        if fields:
            word = 0
            for field, v in fields.items():
                if field not in reg.fields:
                    raise KeyError(f"{name} has no field {field!r}; it has "
                                   f"{', '.join(reg.fields) or 'none'}")
                if isinstance(v, str):
                    named = _FIELD_VALUES.get(field, {})
                    if v not in named:
                        raise ValueError(f"{name}.{field} must be an integer or one of "
                                         f"{', '.join(named) or '(no names)'}, not {v!r}")
                    v = named[v]
                lsb, width = reg.fields[field]
                v = int(v)
                if not 0 <= v < 1 << width:
                    raise ValueError(f"{name}.{field} must be in [0, {(1 << width) - 1}] "
                                     f"({width} bits), not {v}")
                word |= v << lsb
            return word
        if value is None:
            raise ValueError(f"{name}: give a value or fields")
        value = int(value)
        if not -(1 << (DATA_WIDTH - 1)) <= value <= _MASK:
            raise ValueError(f"{name}: value must fit {DATA_WIDTH} bits, in "
                             f"[{-(1 << (DATA_WIDTH - 1))}, {_MASK}], not {value}")
        return value & _MASK

    def decode(self, name, word):
        """A word read from ``name``: the signed value of a signed numeric register, else the
        unsigned word."""
        reg = self[name]
        word &= _MASK
        if reg.signed and word >> (DATA_WIDTH - 1):
            return word - (1 << DATA_WIDTH)
        return word

    def fields(self, name, word):
        """``{field: value}`` of a word read from a bit-field register."""
        reg = self[name]
        return {field: word >> lsb & ((1 << width) - 1)
                for field, (lsb, width) in reg.fields.items()}
