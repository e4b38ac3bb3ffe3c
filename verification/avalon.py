"""cocotb Avalon-MM master for the IC's register bus (``bus__*`` ports of ``motion_ic.v``).

The IC's slave (README, "For a testbench of your own"): the word address on
``bus__address``; a write takes one cycle and is posted (the register holds the value one
cycle after the edge that took it); a read has one wait state: ``bus__waitrequest`` is high
in the first cycle of ``bus__read``, and ``bus__readdata`` is valid in the cycle it falls.

The master drives the bus just after a falling edge of the clock and samples
``bus__waitrequest`` and ``bus__readdata`` once they have settled in that half cycle
(:class:`~cocotb.triggers.ReadOnly`), so the rising edge always sees stable inputs, on
Icarus as on Verilator. Every transfer ends just after a falling edge with the strobes low,
so transfers may follow one another with no idle cycle.
"""

from cocotb.triggers import FallingEdge, ReadOnly

from .registers import DATA_WIDTH, Registers


__all__ = ["AvalonMaster", "BusTimeout"]


class BusTimeout(TimeoutError):
    """A read saw ``waitrequest`` high for more cycles than the master allows."""


class AvalonMaster:
    """Reads and writes of the IC's registers, by address or by name.

    Parameters
    ----------
    dut : cocotb handle
        The IC's top level (``motion_ic``), or any object with the bus ports.
    clock : cocotb handle, optional
        The bus clock; ``dut.clk`` when not given.
    prefix : str
        Prefix of the bus ports (``"bus__"``: ``bus__address``, ``bus__read``...).
    regmap : optional
        The register map, as :class:`verification.registers.Registers` takes it (default:
        the ``motion-ic verilog`` build's).
    max_wait : int
        Wait states a read accepts before :exc:`BusTimeout` (the IC inserts one).

    Examples
    --------
    ::

        bus = AvalonMaster(dut)
        bus.idle()
        await bus.write_reg("axis0.DUTY_CMD", 400)
        await bus.write_reg("axis0.CTRL", enable=1, mode="duty")
        position = await bus.read_reg("axis0.POSITION")      # signed
        fault = await bus.read_fields("axis0.FAULT")         # {"pos_sat": 0, ...}
    """

    def __init__(self, dut, *, clock=None, prefix="bus__", regmap=None, max_wait=8):
        if isinstance(max_wait, bool) or not isinstance(max_wait, int) or max_wait < 1:
            raise ValueError(f"max_wait must be an integer number of cycles >= 1, "
                             f"not {max_wait!r}")
        self.clock = dut.clk if clock is None else clock
        port = {name: getattr(dut, prefix + name) for name in
                ("address", "read", "write", "writedata", "readdata", "waitrequest")}
        self._address, self._read, self._write = port["address"], port["read"], port["write"]
        self._writedata, self._readdata = port["writedata"], port["readdata"]
        self._waitrequest = port["waitrequest"]
        self._address_words = 1 << len(self._address)
        self.regs = regmap if isinstance(regmap, Registers) else Registers(regmap)
        self.max_wait = max_wait

    def idle(self):
        """Drive every master output low (call once before reset, so nothing is X)."""
        for port in (self._address, self._read, self._write, self._writedata):
            port.value = 0

    def _word(self, address):
        if isinstance(address, bool) or not isinstance(address, int):
            raise TypeError(f"address must be an integer byte address, not {address!r}")
        if address % (DATA_WIDTH // 8) or not 0 <= address < 4 * self._address_words:
            raise ValueError(f"address must be a word-aligned byte address in "
                             f"[0, {4 * self._address_words - 4:#x}], not {address:#x}")
        return address // (DATA_WIDTH // 8)

    async def _low_phase(self):
        # Drive only while the clock is low, so the next rising edge samples settled inputs.
        if self.clock.value != 0:
            await FallingEdge(self.clock)

    async def write(self, address, data):
        """Write the low 32 bits of ``data`` to the byte ``address``: one cycle, posted."""
        word = self._word(address)
        await self._low_phase()
        self._address.value = word
        self._writedata.value = data & ((1 << DATA_WIDTH) - 1)
        self._read.value = 0
        self._write.value = 1
        await FallingEdge(self.clock)
        self._write.value = 0

    async def read(self, address, *, signed=False):
        """The word at the byte ``address`` (unsigned, or signed 32-bit with ``signed``)."""
        word = self._word(address)
        await self._low_phase()
        self._address.value = word
        self._write.value = 0
        self._read.value = 1
        for _ in range(self.max_wait + 1):
            await ReadOnly()
            if self._waitrequest.value == 0:
                break
            await FallingEdge(self.clock)
        else:
            await FallingEdge(self.clock)
            self._read.value = 0
            raise BusTimeout(f"read of {address:#x}: waitrequest still high after "
                             f"{self.max_wait} wait states")
        value = self._readdata.value.to_unsigned()
        # The rising edge with read high and waitrequest low completes the transfer.
        await FallingEdge(self.clock)
        self._read.value = 0
        if signed and value >> (DATA_WIDTH - 1):
            value -= 1 << DATA_WIDTH
        return value

    async def write_reg(self, name, value=None, **fields):
        """Write register ``name`` (``"axis0.CTRL"``) with ``value`` or with its fields by
        name (``enable=1, mode="duty"``; fields not given are written 0)."""
        await self.write(self.regs[name].address, self.regs.encode(name, value, **fields))

    async def read_reg(self, name):
        """Read register ``name``: a signed int for a signed numeric register."""
        return self.regs.decode(name, await self.read(self.regs[name].address))

    async def read_fields(self, name):
        """Read a bit-field register: ``{field: value}``."""
        return self.regs.fields(name, await self.read(self.regs[name].address))
