"""The dependency-free engine: Amaranth's own simulator, stepped from outside.

Amaranth 0.5 takes its stimulus from testbenches inside the simulation, and a testbench can
only be added before the simulation starts. So the engine adds one testbench that executes
commands (a bus access, a run, a reset) handed over by the engine's methods: each method
stores its command and calls :meth:`amaranth.sim.Simulator.advance` until the testbench
reports it done. Every command starts and ends at a *park point*, a quarter clock period
after a rising edge, between two edges. Values driven there belong to the cycle that the
next rising edge closes, which is the convention of :mod:`cosim.engines.base`.

No Python runs in a simulated cycle that has nothing to apply. The IC is wrapped in
simulation-only gateware (:class:`_Harness`, the equivalent of the Verilator engine's
C++ harness) whose counters count, at every rising edge after reset, the cycle just closed
into the state of each H-bridge leg; a run reads them once at its end. The testbench waits
from one encoder edge of a run's schedule to the next with a single delay (not a
:meth:`~amaranth.sim.SimulatorContext.tick` per cycle: on a domain with an asynchronous
reset every ``tick`` leaves a waker on ``rst`` that is only dropped at the next reset, so a
long run slowed down with every cycle), and bus accesses are timed the same way.

The simulator runs on the order of 10^4 cycles per second for this IC: use it for short
windows and waveforms, and :class:`~cosim.engines.verilator.VerilatorEngine` for long runs.
"""

import numpy as np
from amaranth.hdl import Elaboratable, Module, Signal
from amaranth.sim import Simulator

from hdl.top import MotionIC
from hdl.verilog import sync_domain

from .base import LEG_STATES, LEGS, PIN_BITS, RESET_CYCLES, Engine


__all__ = ["AmaranthEngine"]


#: Fraction of a clock period after a rising edge at which commands start and end: clear of
#: both clock edges.
_PARK = 1 / 4
#: The IC's encoder ports, in the order of PIN_BITS.
_PIN_PORTS = tuple(f"enc_{pin}" for pin in PIN_BITS)
#: Width of a leg-state counter: 2**48 cycles are 65 days at 50 MHz.
_COUNTER_BITS = 48
#: Femtoseconds per second (the simulator's time unit).
_FS = 10 ** 15


class _Harness(Elaboratable):
    """Simulation-only gateware around the IC: per H-bridge leg and leg state a counter of
    the cycles spent in it since reset.

    At every rising edge the counter of each leg's present state (``gates[2l]`` high side,
    ``gates[2l+1]`` low side, as :data:`~.base.LEG_STATES` indexes them) goes up by one: the
    edge closes a cycle, and the gates it sees are those of that cycle. The counters are in
    the IC's domain, so they are held at zero while ``rst`` is high.
    """

    def __init__(self, ic):
        self.ic = ic
        self.counters = [[Signal(_COUNTER_BITS, name=f"leg{leg}_state{state}")
                          for state in range(len(LEG_STATES))]
                         for leg in range(LEGS * ic.n_axes)]

    def elaborate(self, platform):
        m = Module()
        m.submodules.ic = self.ic
        for leg, counters in enumerate(self.counters):
            with m.Switch(self.ic.gates[2 * leg:2 * leg + 2]):
                for state, counter in enumerate(counters):
                    with m.Case(state):
                        m.d.sync += counter.eq(counter + 1)
        return m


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
        self._harness = _Harness(ic)
        m = Module()
        m.domains.sync = self._domain = sync_domain()
        m.submodules.harness = self._harness
        self._sim = Simulator(m)
        self._sim.add_clock(1 / ic.clk_freq)
        # Delays in whole femtoseconds, as the simulator keeps time.
        period_fs = round(_FS / ic.clk_freq)
        self._period = period_fs / _FS
        self._park = round(period_fs * _PARK) / _FS
        self._sim.add_testbench(self._testbench)
        self._bus = ic.bus
        self._command = None
        self._result = None
        self._vcd_writer = None
        self._cycle = 0
        self._pins = [0] * len(PIN_BITS)
        # Inputs changed between commands (port name: value), driven when the next one
        # starts: only a clock edge can see them anyway.
        self._pending = {}
        self._counters = [c for leg in self._harness.counters for c in leg]
        # The counters' values when the previous run returned.
        self._last_counts = np.zeros(len(self._counters), dtype=np.int64)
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
            # Hand back at the park point where the command ended; the next one starts there.
            await ctx.delay(0)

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

    async def _cycles(self, ctx, n):
        """From a park point to the park point ``n`` cycles later."""
        await ctx.delay(n * self._period)
        self._cycle += n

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
        ic, bus = self._ic, self._bus

        async def reset(ctx):
            self._pins = [0] * len(PIN_BITS)
            self._set_pins(ctx)
            for port in (bus.read, bus.write, bus.address, bus.writedata):
                ctx.set(port, 0)
            if ic.current_loop:
                ctx.set(ic.current, 0)
            ctx.set(self._domain.rst, 1)
            # From time 0 or a park point alike: the edges themselves, then the park point.
            for _ in range(RESET_CYCLES):
                await ctx.tick()
            await ctx.delay(self._park)
            ctx.set(self._domain.rst, 0)

        self._pending.clear()
        self._execute(reset)
        self._cycle = 0
        self._last_counts[:] = 0

    def _write(self, word, data):
        bus = self._bus

        async def write(ctx):
            ctx.set(bus.address, word)
            ctx.set(bus.writedata, data)
            ctx.set(bus.write, 1)
            await self._cycles(ctx, 1)
            ctx.set(bus.write, 0)

        self._execute(write)

    def _read(self, word):
        bus = self._bus

        async def read(ctx):
            ctx.set(bus.address, word)
            ctx.set(bus.read, 1)
            await self._cycles(ctx, 1)
            # The second cycle: waitrequest low, readdata valid and taken at its closing edge.
            data = None if ctx.get(bus.waitrequest) else ctx.get(bus.readdata)
            await self._cycles(ctx, 1)
            ctx.set(bus.read, 0)
            return data

        return self._execute(read)

    def _run(self, cycles, edges):
        at, axes, levels = (edges[name].tolist() for name in ("cycle", "axis", "pins"))
        end = self._cycle + cycles
        counters = self._counters

        async def run(ctx):
            e = 0
            while e < len(at):
                if at[e] > self._cycle:
                    await self._cycles(ctx, at[e] - self._cycle)
                e = self._apply(at, axes, levels, e)
                self._set_pins(ctx)
            if end > self._cycle:
                await self._cycles(ctx, end - self._cycle)
            return [ctx.get(counter) for counter in counters]

        if not cycles and at:
            # Nothing is simulated: the edges hold from the next cycle on.
            self._apply(at, axes, levels, 0)
            self._pending.update(zip(_PIN_PORTS, self._pins))
            at = ()
        now = np.array(self._execute(run), dtype=np.int64)
        counts = now - self._last_counts
        self._last_counts = now
        return counts

    def _set_currents(self, packed):
        self._pending["current"] = packed

    def _vcd_open(self, path):
        # Simulator.write_vcd only starts at time 0; the engine's own writer (which it
        # wraps) starts from the present values at any time, as a window needs.
        engine = self._sim._engine
        self._vcd_writer = engine.write_vcd(vcd_file=str(path), gtkw_file=None, traces=(),
                                            fs_per_delta=0)
        self._vcd_writer.__enter__()
        # pyvcd stamps the initial values at its init_timestamp (0), which Amaranth does not
        # set: stamp them at the window's start, so that every time in the file is the
        # window's.
        engine._vcd_writers[-1].vcd_writer._timestamp = engine.now

    def _vcd_close(self):
        writer, self._vcd_writer = self._vcd_writer, None
        writer.__exit__(None, None, None)

    def _close(self):
        self._sim = None
