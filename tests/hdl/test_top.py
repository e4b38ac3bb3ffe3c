"""The IC through its register bus only, as the firmware sees it."""

import pytest

from hdl.axis import FAULT_BIT
from hdl.loops import GAIN_FORMAT
from description.regmap import AXIS_MODES, GLOBAL_FAULTS, IC_ID, RegisterMap
from hdl.top import MotionIC, MAX_AXES

from bus_bench import run


GLOBAL_BIT = {name: bit for bit, (name, _) in enumerate(GLOBAL_FAULTS)}


@pytest.fixture(params=[50e6, 100e6], ids=["50MHz", "100MHz"])
def small_ic(request):
    # A short speed period keeps the Amaranth simulation quick; the bus is the same. Both
    # clocks: the bus decodes a write's class from the pins at 50 MHz, from the registered
    # address above (ICPlan.bus_write_classes), and saturates with one saturator or one
    # per format.
    return MotionIC(2, speed_log2=8, clk_freq=request.param)


def test_identity_and_config(small_ic):
    async def bench(ctx, bus, addr):
        assert await bus.read(ctx, addr("global.ID")) == IC_ID
        config = await bus.read(ctx, addr("global.CONFIG"))
        assert config & 0xFF == small_ic.n_axes
        assert await bus.read(ctx, addr("global.CLK_HZ")) == small_ic.clk_freq
    run(small_ic, bench)


def test_read_back_and_sign_extension(small_ic):
    async def bench(ctx, bus, addr):
        await bus.write(ctx, addr("axis1.POS_CMD"), -123456)
        assert await bus.read(ctx, addr("axis1.POS_CMD"), signed=True) == -123456
        kp = GAIN_FORMAT.quantize("kp_pos", 2.4)
        await bus.write(ctx, addr("axis0.KP_POS"), kp)
        assert await bus.read(ctx, addr("axis0.KP_POS")) == kp
        assert await bus.read(ctx, addr("axis0.FAULT")) == 0
        assert await bus.read(ctx, addr("global.FAULT")) == 0
    run(small_ic, bench)


def test_writes_are_posted_one_cycle(small_ic):
    # The bus pins are registered: the register takes a write at the edge after the one
    # that closed the write cycle, and back-to-back writes land in order.
    port = small_ic.axes[0].spd_cmd
    first, second = 3 << 7, 3 << 8

    async def bench(ctx, bus, addr):
        before = ctx.get(port)
        await bus.write(ctx, addr("axis0.SPD_CMD"), first)
        assert ctx.get(port) == before
        await bus.write(ctx, addr("axis0.SPD_CMD"), second)
        assert ctx.get(port) == first
        await ctx.tick()
        assert ctx.get(port) == second
    run(small_ic, bench)


def test_out_of_format_write_saturates_and_flags(small_ic):
    cfg = 1 << FAULT_BIT["cfg"]

    async def bench(ctx, bus, addr):
        await bus.write(ctx, addr("axis0.KP_SPD"), 0x1_0000)   # 16.0 does not fit UQ4.12
        assert await bus.read(ctx, addr("axis0.KP_SPD")) == GAIN_FORMAT.max_raw
        await bus.write(ctx, addr("axis1.SPD_CMD"), -(1 << 30))
        assert await bus.read(ctx, addr("axis1.SPD_CMD"), signed=True) == \
            small_ic.regmap.register("axis1.SPD_CMD").fmt.min_raw
        assert await bus.read(ctx, addr("axis0.FAULT")) & cfg
        assert await bus.read(ctx, addr("axis1.FAULT")) & cfg
        assert ctx.get(small_ic.irq)
        # Sticky until written 1; writing 0 leaves it.
        await bus.write(ctx, addr("axis0.FAULT"), 0)
        assert await bus.read(ctx, addr("axis0.FAULT")) & cfg
        await bus.write(ctx, addr("axis0.FAULT"), cfg)
        assert await bus.read(ctx, addr("axis0.FAULT")) == 0
        # Mode 3 does not exist: saturated to the last mode, flagged.
        await bus.write(ctx, addr("axis0.CTRL"), 3 << 2)
        assert (await bus.read(ctx, addr("axis0.CTRL")) >> 2) & 3 == max(AXIS_MODES.values())
        assert await bus.read(ctx, addr("axis0.FAULT")) & cfg
    run(small_ic, bench)


def test_unmapped_and_read_only_accesses_are_flagged(small_ic):
    regmap = small_ic.regmap
    hole = RegisterMap.axis_base(0) + 0x7C          # inside the axis block, no register
    beyond = RegisterMap.axis_base(small_ic.n_axes)  # the axis that does not exist

    async def bench(ctx, bus, addr):
        await bus.write(ctx, hole, 0x55)
        fault = await bus.read(ctx, addr("global.FAULT"))
        assert fault == 1 << GLOBAL_BIT["bus_unmapped"]
        assert await bus.read(ctx, addr("global.BAD_ADDR")) == hole
        await bus.write(ctx, addr("global.FAULT"), fault)
        assert await bus.read(ctx, addr("global.FAULT")) == 0
        if beyond < regmap.size:
            assert await bus.read(ctx, beyond) == 0
            assert await bus.read(ctx, addr("global.FAULT")) == 1 << GLOBAL_BIT["bus_unmapped"]
            assert await bus.read(ctx, addr("global.BAD_ADDR")) == beyond
            await bus.write(ctx, addr("global.FAULT"), 0xFF)
        await bus.write(ctx, addr("axis0.POSITION"), 99)
        assert await bus.read(ctx, addr("global.FAULT")) == 1 << GLOBAL_BIT["bus_readonly"]
        assert await bus.read(ctx, addr("global.BAD_ADDR")) == addr("axis0.POSITION")
        assert await bus.read(ctx, addr("axis0.POSITION")) == 0
    run(small_ic, bench)


def test_position_preset_and_loop_flags_through_bus(small_ic):
    ic = small_ic
    duty_max = ic.axes[0].pwm.duty_max
    clip = 1 << FAULT_BIT["duty_clip"]
    spd_sat = 1 << FAULT_BIT["spd_sat"]

    async def bench(ctx, bus, addr):
        await bus.write(ctx, addr("axis0.POS_LOAD"), -777)
        assert await bus.read(ctx, addr("axis0.POSITION"), signed=True) == -777
        # Duty mode past duty_max: the PWM clips and says so.
        await bus.write(ctx, addr("axis0.DUTY_CMD"), duty_max + 100)
        await bus.write(ctx, addr("axis0.CTRL"), 1 | AXIS_MODES["duty"] << 2)
        await ctx.tick().repeat(2 * ic.axes[0].pwm.period)
        assert await bus.read(ctx, addr("axis0.FAULT")) & clip
        assert await bus.read(ctx, addr("axis0.STATUS")) & 1
        # Speed mode with a large command and the largest gain: the speed loop saturates.
        await bus.write(ctx, addr("axis1.KP_SPD"), GAIN_FORMAT.max_raw)
        await bus.write(ctx, addr("axis1.SPD_CMD"), 100 << 8)
        await bus.write(ctx, addr("axis1.CTRL"), 1 | AXIS_MODES["speed"] << 2)
        await ctx.tick().repeat(3 << ic.timer.speed_log2)
        assert await bus.read(ctx, addr("axis1.FAULT")) & spd_sat
        assert await bus.read(ctx, addr("axis1.DUTY"), signed=True) == duty_max
        await bus.write(ctx, addr("axis1.FAULT"), spd_sat)
        # The cause persists, so the next evaluation raises it again.
        await ctx.tick().repeat(2 << ic.timer.speed_log2)
        assert await bus.read(ctx, addr("axis1.FAULT")) & spd_sat
        ticks = await bus.read(ctx, addr("global.TICKS"))
        assert ticks >= 2
    run(ic, bench)


@pytest.mark.parametrize("n_axes", [0, MAX_AXES + 1, 2.5, True])
def test_axis_count_checked(rejects, n_axes):
    rejects(lambda: MotionIC(n_axes), r"n_axes must be an integer in \[1, 8\], not ")


def test_mirrored_registers_read_back_and_reset_to_zero():
    """Storage registers that only the bus writes are read from the bus's memory: a read
    right after a write returns it (back to back, all registers of every axis), a
    saturated write reads back saturated, and after the IC's reset, which cannot clear a
    memory, every one reads 0 again until written."""
    from amaranth.hdl import ClockDomain, Elaboratable, Module
    from amaranth.sim import Simulator
    from hdl.avalon import AvalonMaster

    ic = MotionIC(2, speed_log2=8)
    sync = ClockDomain("sync")

    class Top(Elaboratable):
        def elaborate(self, platform):
            m = Module()
            m.domains.sync = sync
            m.submodules.ic = ic
            return m

    names = [f"axis{n}.{reg}" for n in range(2)
             for reg in ("SPD_CMD", "DUTY_CMD", "KP_POS", "KP_SPD", "KI_SPD", "TRIP_MASK")]
    values = {name: (k * 977 + 3) % 900 - 300 if "CMD" in name else (k * 977 + 3) % 1000
              for k, name in enumerate(names)}
    addr = ic.regmap.address

    async def bench(ctx):
        bus = AvalonMaster(ic.bus)
        for name in names:
            await bus.write(ctx, addr(name), values[name])
            assert await bus.read(ctx, addr(name), signed=True) == values[name], name
        for name in names:
            assert await bus.read(ctx, addr(name), signed=True) == values[name], name
        await bus.write(ctx, addr("axis1.DUTY_CMD"), 1 << 20)
        duty_max = ic.regmap.register("axis1.DUTY_CMD").fmt.max_raw
        assert await bus.read(ctx, addr("axis1.DUTY_CMD")) == duty_max
        ctx.set(sync.rst, 1)
        await ctx.tick()
        ctx.set(sync.rst, 0)
        await ctx.tick()
        for name in names:
            assert await bus.read(ctx, addr(name)) == 0, name
        await bus.write(ctx, addr("axis0.KP_SPD"), 1234)
        assert await bus.read(ctx, addr("axis0.KP_SPD")) == 1234
        assert await bus.read(ctx, addr("axis1.KP_SPD")) == 0

    sim = Simulator(Top())
    sim.add_clock(1 / ic.clk_freq)
    sim.add_testbench(bench)
    sim.run()
