"""Quadrature encoder stimulus: a cocotb driver of one axis's A, B (and Z) pins, and a
random walk with glitches for cycle-by-cycle comparisons.

Direction as the IC counts it (README): A leading B counts up; read as (A, B) the up
direction walks 00 -> 10 -> 11 -> 01 -> 00. A sample in which A and B both changed is an
illegal transition: it does not count and it increments ``ILLEGAL_COUNT``. The IC's pins
go through a two-flop synchronizer and a glitch filter of ``filter_len`` samples (4 in the
default build): a level must be held that many clock cycles to count, and a pulse shorter
than that is a glitch the filter removes.
"""

import random

from cocotb.triggers import ClockCycles, FallingEdge


__all__ = ["QuadratureEncoder", "GRAY_UP", "encoder_walk"]

#: (A, B) for phases 0..3 of the up direction.
GRAY_UP = ((0, 0), (1, 0), (1, 1), (0, 1))

#: The glitch filter of the default build, samples.
DEFAULT_FILTER_LEN = 4


class _Pin:
    """One bit of a (possibly shared, multi-bit) input port, written without disturbing the
    other bits: every driver of a port shares the port's last written value."""

    _ports = {}

    def __init__(self, handle, bit):
        width = len(handle)
        if not isinstance(bit, int) or not 0 <= bit < width:
            raise ValueError(f"bit must be in [0, {width - 1}] for {handle._name}, "
                             f"not {bit!r}")
        self.handle, self.bit = handle, bit
        self._ports.setdefault(id(handle), [handle, 0])

    def set(self, level):
        port = self._ports[id(self.handle)]
        port[1] = (port[1] & ~(1 << self.bit)) | (int(bool(level)) << self.bit)
        self.handle.value = port[1]

    def get(self):
        return self._ports[id(self.handle)][1] >> self.bit & 1


class QuadratureEncoder:
    """Drives one axis's encoder pins from a count.

    Parameters
    ----------
    clock : cocotb handle
        The IC's clock: pins change just after its falling edges, and times are in its
        cycles.
    a, b : cocotb handle
        The A and B ports (``dut.enc_a``, ``dut.enc_b``: bit ``n`` for axis ``n``).
    z : cocotb handle, optional
        The index port.
    axis : int
        The bit of ``a``, ``b`` and ``z`` this encoder drives.
    dwell : int
        Clock cycles each state is held by :meth:`step` and :meth:`move_to` unless told
        otherwise; at least the filter length plus one so that every edge counts.
    clock_hz : float, optional
        The clock frequency, for rates in counts per second (``rate=``).

    Attributes
    ----------
    count : int
        Counts the IC should have seen: up and down steps, not illegal transitions.
    illegal : int
        Illegal transitions driven.

    Examples
    --------
    ::

        enc = QuadratureEncoder(dut.clk, dut.enc_a, dut.enc_b, dut.enc_z, axis=0)
        enc.reset()                       # pins low, before the IC's reset
        await enc.move_to(200)            # 200 counts up, 8 cycles a count
        await enc.step(-50, rate=1e6)     # 50 counts down at 1 Mcount/s
        await enc.glitch("a", cycles=3)   # shorter than the filter: not counted
        await enc.illegal_transition()    # A and B together: ILLEGAL_COUNT + 1
    """

    def __init__(self, clock, a, b, z=None, *, axis=0, dwell=2 * DEFAULT_FILTER_LEN,
                 clock_hz=None):
        self.clock = clock
        self._a, self._b = _Pin(a, axis), _Pin(b, axis)
        self._z = _Pin(z, axis) if z is not None else None
        self.dwell = self._check_cycles("dwell", dwell)
        if clock_hz is not None and not clock_hz > 0:
            raise ValueError(f"clock_hz must be > 0, not {clock_hz!r}")
        self.clock_hz = clock_hz
        self.phase = 0
        self.count = 0
        self.illegal = 0

    @staticmethod
    def _check_cycles(name, cycles):
        if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
            raise ValueError(f"{name} must be an integer number of clock cycles >= 1, "
                             f"not {cycles!r}")
        return cycles

    def _dwell(self, dwell, rate):
        if rate is not None:
            if dwell is not None:
                raise ValueError("give dwell (cycles per count) or rate (counts/s), not both")
            if self.clock_hz is None:
                raise ValueError("rate needs the encoder's clock_hz")
            if not rate > 0:
                raise ValueError(f"rate must be > 0 counts/s, not {rate!r}")
            return max(1, round(self.clock_hz / rate))
        return self.dwell if dwell is None else self._check_cycles("dwell", dwell)

    def _drive(self):
        a, b = GRAY_UP[self.phase]
        self._a.set(a)
        self._b.set(b)

    def reset(self):
        """Phase 0 (A = B = 0) and Z low, count 0, at once (before the IC's reset)."""
        self.phase = self.count = self.illegal = 0
        self._drive()
        if self._z is not None:
            self._z.set(0)

    async def _edge(self):
        if self.clock.value != 0:
            await FallingEdge(self.clock)

    async def step(self, counts, *, dwell=None, rate=None):
        """Move ``counts`` counts (negative: down), each state held ``dwell`` cycles (or
        at ``rate`` counts per second)."""
        cycles = self._dwell(dwell, rate)
        direction = 1 if counts > 0 else -1
        await self._edge()
        for _ in range(abs(int(counts))):
            self.phase = (self.phase + direction) % 4
            self.count += direction
            self._drive()
            await ClockCycles(self.clock, cycles, rising=False)

    async def move_to(self, target, *, dwell=None, rate=None):
        """Step until :attr:`count` is ``target``."""
        await self.step(int(target) - self.count, dwell=dwell, rate=rate)

    async def glitch(self, channel, *, cycles=DEFAULT_FILTER_LEN - 1, settle=None):
        """Invert ``channel`` ("a", "b" or "z") for ``cycles`` clock cycles and restore it,
        then wait ``settle`` cycles (default :attr:`dwell`). A glitch shorter than the
        IC's filter must change nothing."""
        pins = {"a": self._a, "b": self._b, "z": self._z}
        if channel not in pins or pins[channel] is None:
            raise ValueError(f"channel must be one of "
                             f"{', '.join(k for k, p in pins.items() if p is not None)}, "
                             f"not {channel!r}")
        self._check_cycles("cycles", cycles)
        pin = pins[channel]
        await self._edge()
        level = pin.get()
        pin.set(1 - level)
        await ClockCycles(self.clock, cycles, rising=False)
        pin.set(level)
        await ClockCycles(self.clock, self.dwell if settle is None else settle, rising=False)

    async def illegal_transition(self, *, dwell=None):
        """Change A and B in the same cycle (the phase moves by two) and hold the new state
        ``dwell`` cycles: one illegal transition, no count."""
        cycles = self._dwell(dwell, None)
        await self._edge()
        self.phase = (self.phase + 2) % 4
        self.illegal += 1
        self._drive()
        await ClockCycles(self.clock, cycles, rising=False)

    async def index(self, *, cycles=None):
        """A pulse on Z of ``cycles`` clock cycles (default :attr:`dwell`)."""
        if self._z is None:
            raise ValueError("this encoder has no Z pin")
        cycles = self.dwell if cycles is None else self._check_cycles("cycles", cycles)
        await self._edge()
        self._z.set(1)
        await ClockCycles(self.clock, cycles, rising=False)
        self._z.set(0)


def encoder_walk(n, *, seed, filter_len, glitch_every=37):
    """Random quadrature walk (A, B, Z) of ``n`` samples with glitches mixed in.

    Dwell times exceed the glitch filter, so every real edge is counted; glitches are
    one sample shorter than the filter, so none is.
    """
    rng = random.Random(seed)
    phase, a, b, z = 0, [], [], []
    direction = 1
    while len(a) < n:
        if rng.random() < 0.1:
            direction = -direction
        phase = (phase + direction) % 4
        dwell = rng.randint(filter_len + 1, 3 * filter_len + 4)
        index = 1 if rng.random() < 0.05 else 0
        for _ in range(dwell):
            a.append(GRAY_UP[phase][0])
            b.append(GRAY_UP[phase][1])
            z.append(index)
    a, b, z = a[:n], b[:n], z[:n]
    if filter_len > 1:
        for k in range(glitch_every, n - filter_len, glitch_every):
            pin = rng.choice((a, b, z))
            for j in range(k, k + filter_len - 1):
                pin[j] ^= 1
    return a, b, z
