"""The dependency-free engine: Amaranth's own simulator, stepped from outside.

Amaranth 0.5 takes its stimulus from testbenches inside the simulation, and a testbench can
only be added before the simulation starts. So the engine adds one testbench that executes
commands (a bus access, a run, a reset) handed over by the engine's methods: each method
stores its command and calls :meth:`amaranth.sim.Simulator.advance` until the testbench
reports it done. Every command ends on a rising clock edge; the testbench then parks a
quarter clock period later, between two edges, where the next command starts. Values driven
there belong to the cycle that the next rising edge closes, which is the convention of
:mod:`cosim.engines.base`.

The simulator runs on the order of 10^4 cycles per second for this IC: use it for short
windows and waveforms, and :class:`~cosim.engines.verilator.VerilatorEngine` for long runs.
"""

import numpy as np
from amaranth.hdl import Module
from amaranth.sim import Simulator

from hdl.avalon import WORD_BYTES, AvalonMaster, BusTimeout
from hdl.top import MotionIC
from hdl.verilog import sync_domain

from .base import LEG_STATES, LEGS, PIN_BITS, RESET_CYCLES, Engine


__all__ = ["AmaranthEngine"]


#: Fraction of a clock period after a rising edge at which the testbench waits for the next
#: command: clear of both clock edges.
_PARK = 1 / 4
#: The IC's encoder ports, in the order of PIN_BITS.
_PIN_PORTS = tuple(f"enc_{pin}" for pin in PIN_BITS)


class AmaranthEngine(Engine):
    """The IC in :class:`amaranth.sim.Simulator` (see :class:`~.base.Engine`).

    Parameters
    ----------
    ic, vcd, cache_dir
        As for :class:`~cosim.engines.base.Engine`; ``cache_dir`` is unused (nothing is
        compiled). :meth:`vcd` windows need no preparation, so ``vcd=True`` and None are
        the same here.
    """

    name = "amaranth"

    def __init__(self, ic, *, vcd=None, cache_dir=None):
        super().__init__(ic, vcd=vcd, cache_dir=cache_dir)
        if self._ic is None:
            self._ic = MotionIC(plan=self._plan)
        ic = self._ic
        m = Module()
        m.domains.sync = self._domain = sync_domain()
        m.submodules.ic = ic
        self._sim = Simulator(m)
        period = 1 / ic.clk_freq
        self._sim.add_clock(period)
        self._park = period * _PARK
        self._sim.add_testbench(self._testbench)
        # Every bus cycle goes through _step, so the gate states of bus cycles are counted;
        # a read takes exactly the one wait state of hdl.bus, as every engine's does.
        self._bus = AvalonMaster(ic.bus, max_wait=1, tick=self._step)
        self._command = None
        self._result = None
        self._vcd_writer = None
        self._cycle = 0
        self._since = 0
        self._gates = 0
        self._pins = [0] * len(PIN_BITS)
        # Inputs changed between commands (port name: value), driven when the next one
        # starts: only a clock edge can see them anyway.
        self._pending = {}
        self._counts = np.zeros((LEGS * ic.n_axes, len(LEG_STATES)), dtype=np.int64)
        self._start(vcd)

    @property
    def cycle(self):
        return self._cycle

    # --- the testbench and its commands ------------------------------------------------
    async def _testbench(self, ctx):
        while True:
            for name, value in self._pending.items():
                ctx.set(getattr(self._ic, name), value)
            self._pending.clear()
            self._result = await self._command(ctx)
            self._command = None
            await ctx.delay(self._park)

    def _execute(self, command):
        self._command = command
        try:
            while self._command is not None:
                self._sim.advance()
        except BaseException:
            # The exception went through the testbench, which is gone: nothing can run now.
            self.close()
            raise
        return self._result

    def _flush(self):
        held = self._cycle - self._since
        if held:
            for leg in range(len(self._counts)):
                self._counts[leg, (self._gates >> (2 * leg)) & (len(LEG_STATES) - 1)] += held
        self._since = self._cycle

    async def _step(self, ctx):
        """One cycle: the gates of this cycle counted, then the edge that closes it."""
        gates = ctx.get(self._ic.gates)
        if gates != self._gates:
            self._flush()
            self._gates = gates
        await ctx.tick()
        self._cycle += 1

    def _set_pins(self, ctx):
        for name, value in zip(_PIN_PORTS, self._pins):
            ctx.set(getattr(self._ic, name), value)

    def _apply(self, at, axes, levels, e):
        """Apply the edges from index ``e`` that are due by the present cycle; returns the
        index of the first edge not applied."""
        while e < len(at) and at[e] <= self._cycle:
            bit = 1 << axes[e]
            for pin, shift in enumerate(PIN_BITS.values()):
                if (levels[e] >> shift) & 1:
                    self._pins[pin] |= bit
                else:
                    self._pins[pin] &= ~bit
            e += 1
        return e

    # --- Engine primitives -------------------------------------------------------------
    def _reset(self):
        ic = self._ic

        async def reset(ctx):
            self._pins = [0] * len(PIN_BITS)
            self._set_pins(ctx)
            self._bus.idle(ctx)
            if ic.current_loop:
                ctx.set(ic.current, 0)
            ctx.set(self._domain.rst, 1)
            for _ in range(RESET_CYCLES):
                await ctx.tick()
            ctx.set(self._domain.rst, 0)
            self._gates = ctx.get(ic.gates)

        self._pending.clear()
        self._execute(reset)
        self._cycle = self._since = 0
        self._counts[:] = 0

    def _write(self, word, data):
        async def write(ctx):
            await self._bus.write(ctx, word * WORD_BYTES, data)

        self._execute(write)

    def _read(self, word):
        async def read(ctx):
            try:
                return await self._bus.read(ctx, word * WORD_BYTES)
            except BusTimeout:
                return None         # Engine.read reports it; the bus is idle again

        return self._execute(read)

    def _run(self, cycles, edges):
        at, axes, levels = (edges[name].tolist() for name in ("cycle", "axis", "pins"))
        end = self._cycle + cycles

        async def run(ctx):
            e = 0
            while self._cycle < end:
                if e < len(at) and at[e] <= self._cycle:
                    e = self._apply(at, axes, levels, e)
                    self._set_pins(ctx)
                await self._step(ctx)

        if cycles:
            self._execute(run)
        elif at:
            self._apply(at, axes, levels, 0)
            self._pending.update(zip(_PIN_PORTS, self._pins))
        self._flush()
        counts = self._counts.ravel().copy()
        self._counts[:] = 0
        return counts

    def _set_currents(self, packed):
        self._pending["current"] = packed

    def _vcd_open(self, path):
        # Simulator.write_vcd only starts at time 0; the engine's own writer (which it
        # wraps) starts from the present values at any time, as a window needs.
        self._vcd_writer = self._sim._engine.write_vcd(vcd_file=str(path), gtkw_file=None,
                                                       traces=(), fs_per_delta=0)
        self._vcd_writer.__enter__()

    def _vcd_close(self):
        writer, self._vcd_writer = self._vcd_writer, None
        writer.__exit__(None, None, None)

    def _close(self):
        self._sim = None
