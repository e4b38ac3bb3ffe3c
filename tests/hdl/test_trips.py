"""The axis's following-error, stall and overcurrent trips, on the position-loop tick,
against the rules of :meth:`hdl.axis.Axis._trips` (counted here from the stimulus)."""

import pytest
from amaranth.sim import Simulator

from description.regmap import AXIS_MODES
from hdl.axis import Axis, FAULT_BIT
from hdl.models.qep import GRAY_UP

from test_axis import set_stores


FOLLOWING, STALL, OVERCURRENT, TRIPPED = (1 << FAULT_BIT[name] for name in
                                          ("following", "stall", "overcurrent", "tripped"))


def _sim(axis, bench):
    sim = Simulator(axis)
    sim.add_clock(20e-9)
    sim.add_testbench(bench)
    sim.run()


async def _group_tick(ctx, axes, bit, after=None):
    """One position tick on every axis of a group (``after(ctx)`` right after it); the
    axes' ``bit`` of FAULT in each of the 20 cycles after it."""
    for axis in axes:
        ctx.set(axis.pos_tick, 1)
    await ctx.tick()
    for axis in axes:
        ctx.set(axis.pos_tick, 0)
    if after is not None:
        after(ctx)
    trace = []
    for _ in range(20):
        trace.append([bool(ctx.get(axis.fault) & bit) for axis in axes])
        await ctx.tick()
    return trace


async def _tick(ctx, axis):
    """One position-loop tick; returns the axis faults one cycle after it."""
    ctx.set(axis.pos_tick, 1)
    await ctx.tick()
    ctx.set(axis.pos_tick, 0)
    await ctx.tick().repeat(3)
    return ctx.get(axis.fault)


async def _command(ctx, axis, value):
    """Set POS_CMD; the trip judges the difference registered twice, so wait for it."""
    ctx.set(axis.pos_cmd, value)
    await ctx.tick().repeat(2)


async def _step_encoder(ctx, axis, count, step=1):
    count += step
    a, b = GRAY_UP[count % 4]
    ctx.set(axis.a, a)
    ctx.set(axis.b, b)
    await ctx.tick().repeat(axis.qep.latency + 2)
    return count


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
@pytest.mark.parametrize("ferr_time", [0, 1, 3])
def test_following_error_trips_after_its_time_over_the_limit(ferr_time, clk_freq):
    axis = Axis(clk_freq, qep_filter=1)
    limit = 100
    seen = {}

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        ctx.set(axis.mode, AXIS_MODES["position"])
        ctx.set(axis.trip_mask, FOLLOWING)
        ctx.set(axis.ferr_limit, limit)
        ctx.set(axis.ferr_time, ferr_time)
        # |error| = limit is not over it, on any number of ticks; neither sign.
        for cmd in (limit, -limit):
            await _command(ctx, axis, cmd)
            for _ in range(5):
                assert await _tick(ctx, axis) & FOLLOWING == 0
        # One count over, below zero: trips on the max(ferr_time, 1)-th tick in a row.
        await _command(ctx, axis, -limit - 1)
        ticks = 0
        while not ctx.get(axis.fault) & FOLLOWING:
            await _tick(ctx, axis)
            ticks += 1
            assert ticks <= 10
        seen["ticks"] = ticks
        seen["tripped"] = bool(ctx.get(axis.fault) & TRIPPED)
        seen["gates"] = ctx.get(axis.gates)
        seen["running"] = ctx.get(axis.running)

    _sim(axis, bench)
    assert seen["ticks"] == max(ferr_time, 1)
    assert seen["tripped"] and not seen["running"] and seen["gates"] == 0


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
def test_following_error_count_restarts_when_the_error_is_back_in(clk_freq):
    axis = Axis(clk_freq, qep_filter=1)
    seen = []

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        ctx.set(axis.ferr_limit, 10)
        ctx.set(axis.ferr_time, 3)
        for cmd in (11, 11, 0, 11, 11, 0, 11, 11, 11):
            await _command(ctx, axis, cmd)
            seen.append(bool(await _tick(ctx, axis) & FOLLOWING))

    _sim(axis, bench)
    assert seen == [False] * 8 + [True]


def test_following_error_is_off_with_limit_zero_and_outside_position_mode():
    axis = Axis(qep_filter=1)
    seen = []

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        await _command(ctx, axis, 1 << 30)
        ctx.set(axis.ferr_time, 1)
        for _ in range(3):
            seen.append(await _tick(ctx, axis) & FOLLOWING)
        ctx.set(axis.ferr_limit, 5)
        ctx.set(axis.mode, AXIS_MODES["speed"])
        for _ in range(3):
            seen.append(await _tick(ctx, axis) & FOLLOWING)
        ctx.set(axis.mode, AXIS_MODES["position"])
        ctx.set(axis.enable, 0)
        for _ in range(3):
            seen.append(await _tick(ctx, axis) & FOLLOWING)
        ctx.set(axis.enable, 1)
        seen.append(await _tick(ctx, axis) & FOLLOWING)

    _sim(axis, bench)
    assert seen == [0] * 9 + [FOLLOWING]


async def _speed_tick(ctx, axis):
    ctx.set(axis.speed_tick, 1)
    await ctx.tick()
    ctx.set(axis.speed_tick, 0)
    await ctx.tick().repeat(axis.speed_estimator.latency + 1)


@pytest.mark.parametrize("clk_freq", [50e6, 100e6])
@pytest.mark.parametrize("sign", [1, -1])
def test_stall_trips_on_saturated_duty_with_the_speed_at_most_one_count(sign, clk_freq):
    axis = Axis(clk_freq, qep_filter=1)
    duty_max = axis.pwm.duty_max
    seen = {}

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        ctx.set(axis.mode, AXIS_MODES["duty"])
        ctx.set(axis.stall_time, 2)
        ctx.set(axis.trip_mask, STALL)
        # One count short of full scale: no stall, however long.
        ctx.set(axis.duty_cmd, sign * (duty_max - 1))
        for _ in range(4):
            assert await _tick(ctx, axis) & STALL == 0
        # Full scale while the encoder turns two counts a speed period: no stall.
        ctx.set(axis.duty_cmd, sign * duty_max)
        count = 0
        for _ in range(4):
            for _ in range(2):
                count = await _step_encoder(ctx, axis, count, 1)
            await _speed_tick(ctx, axis)
            assert ctx.get(axis.speed) == 2
            assert await _tick(ctx, axis) & STALL == 0
        # Full scale and the count dithering by one (a lost channel): the second tick in
        # a row trips.
        faults = []
        for step in (-1, 1):
            count = await _step_encoder(ctx, axis, count, step)
            await _speed_tick(ctx, axis)
            assert abs(ctx.get(axis.speed)) == 1
            faults.append(await _tick(ctx, axis))
        seen["faults"] = faults
        seen["gates"] = ctx.get(axis.gates)

    _sim(axis, bench)
    assert seen["faults"][0] & STALL == 0
    assert seen["faults"][1] & (STALL | TRIPPED) == STALL | TRIPPED
    assert seen["gates"] == 0


def test_stall_is_off_with_time_zero_and_while_braking():
    axis = Axis(qep_filter=1)
    seen = []

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        ctx.set(axis.mode, AXIS_MODES["duty"])
        ctx.set(axis.duty_cmd, axis.pwm.duty_max)
        for _ in range(3):
            seen.append(await _tick(ctx, axis) & STALL)
        ctx.set(axis.stall_time, 1)
        ctx.set(axis.brake, 1)
        for _ in range(3):
            seen.append(await _tick(ctx, axis) & STALL)
        ctx.set(axis.brake, 0)
        seen.append(await _tick(ctx, axis) & STALL)

    _sim(axis, bench)
    assert seen == [0] * 6 + [STALL]


def test_overcurrent_trips_on_the_first_sample_over_the_limit():
    axis = Axis(qep_filter=1, current_loop=True)
    pwm = axis.pwm
    seen = []

    async def bench(ctx):
        ctx.set(axis.enable, 1)
        ctx.set(axis.mode, AXIS_MODES["duty"])
        ctx.set(axis.oc_limit, 500)
        ctx.set(axis.trip_mask, OVERCURRENT)
        for current in (500, -500, 0, -501):
            ctx.set(axis.current, current)
            # One carrier period: one sample, taken at the carrier bottom.
            await ctx.tick().repeat(pwm.period + 2)
            seen.append(ctx.get(axis.fault) & (OVERCURRENT | TRIPPED))
        seen.append(ctx.get(axis.gates))

    _sim(axis, bench)
    assert seen == [0, 0, 0, OVERCURRENT | TRIPPED, 0]


@pytest.mark.parametrize("value_bits,limit_bits", [(6, 3), (4, 4), (3, 5), (7, 2)])
def test_over_is_the_magnitude_above_the_limit_for_every_width(value_bits, limit_bits):
    """The trips' ``|value| > limit``, for values wider, as wide and narrower than the limit,
    every value and limit."""
    from amaranth import Module, Signal, signed
    from hdl.axis import _over

    value, limit, over = Signal(signed(value_bits)), Signal(limit_bits), Signal()
    m = Module()
    m.d.comb += over.eq(_over(value, limit))
    wrong = []

    async def bench(ctx):
        for v in range(-(1 << (value_bits - 1)), 1 << (value_bits - 1)):
            for lim in range(1 << limit_bits):
                ctx.set(value, v)
                ctx.set(limit, lim)
                if ctx.get(over) != (abs(v) > lim):
                    wrong.append((v, lim))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    assert wrong == []


def test_shared_serial_servo_judges_the_error_its_position_datapath_forms():
    """The 50 MHz shared servo compares the error the position loops' serial datapath forms
    when it takes an axis (``5 k`` cycles after the tick on axis ``k``), once for all axes
    (:class:`hdl.axis.SharedTrips`): the fault shows exactly 4 cycles after that take,
    on the axis over its limit alone, after ``ferr_time`` ticks in a row, also with the loop
    held (its evaluation killed, its error still formed); limit 0 and speed mode are off."""
    from description.plan import AxisPlan
    from hdl.axis import AxisGroup

    plan = AxisPlan(qep_filter=1, serial_loops=True)
    assert plan.pos_loop.serial and plan.pos_loop.interval == 5
    group = AxisGroup(plan, 3)
    axes = group.axes
    limit, ferr_time = 100, 2
    seen = {}

    def tick(ctx):
        return _group_tick(ctx, axes, FOLLOWING)

    async def bench(ctx):
        for k, axis in enumerate(axes):
            ctx.set(axis.enable, 1)
            ctx.set(axis.mode, AXIS_MODES["position"])
            await set_stores(ctx, group, k, {"ferr_limit": limit, "ferr_time": ferr_time})
            ctx.set(axis.pos_cmd, limit)          # at the limit: not over it
        ctx.set(axes[1].pos_cmd, -limit - 1)      # one count over, on axis 1 only
        ctx.set(axes[1].hold, 1)                  # its loop held: the error is formed still
        await ctx.tick().repeat(2)
        first = await tick(ctx)
        assert not any(any(row) for row in first), "one tick over is not ferr_time"
        second = await tick(ctx)
        # Axis 1 is taken 5 cycles after the tick: the trace starts a cycle after the tick.
        shown = [row[1] for row in second]
        seen["first_cycle"] = shown.index(True) + 1
        seen["others"] = any(row[0] or row[2] for row in second)
        for axis in axes:
            ctx.set(axis.fault_clear, FOLLOWING)
        await ctx.tick()
        for axis in axes:
            ctx.set(axis.fault_clear, 0)
        # Limit 0, then speed mode: no trip on any number of ticks.
        await set_stores(ctx, group, 1, {"ferr_limit": 0})
        off = [await tick(ctx) for _ in range(3)]
        await set_stores(ctx, group, 1, {"ferr_limit": limit})
        ctx.set(axes[1].mode, AXIS_MODES["speed"])
        off += [await tick(ctx) for _ in range(3)]
        seen["off"] = any(any(row) for trace in off for row in trace)

    _sim(group, bench)
    assert seen == {"first_cycle": 5 * 1 + 4, "others": False, "off": False}


def test_shared_serial_servo_judges_each_axis_stall_on_its_tick_condition():
    """The 50 MHz shared servo counts every axis's stall in the one unit that judges its
    following error (:class:`hdl.axis.SharedTrips`), on the condition as it was at the
    tick: the fault shows exactly 4 cycles after the position loops' datapath takes the
    axis (``5 k`` cycles after the tick), after ``stall_time`` ticks in a row, on the
    stalled axis alone, also when the duty leaves its limit right after the tick; a time
    of 0 and the brake are off, and a tick without the condition restarts the count."""
    from description.plan import AxisPlan
    from hdl.axis import AxisGroup

    plan = AxisPlan(qep_filter=1, serial_loops=True)
    group = AxisGroup(plan, 3)
    axes = group.axes
    duty_max = axes[0].pwm.duty_max
    seen = {}

    def tick(ctx, after=None):
        return _group_tick(ctx, axes, STALL, after)

    def clear(ctx):
        for axis in axes:
            ctx.set(axis.fault_clear, STALL)

    def unclear(ctx):
        for axis in axes:
            ctx.set(axis.fault_clear, 0)

    async def bench(ctx):
        for k, axis in enumerate(axes):
            ctx.set(axis.enable, 1)
            ctx.set(axis.mode, AXIS_MODES["duty"])
            await set_stores(ctx, group, k, {"stall_time": 2})
            ctx.set(axis.duty_cmd, duty_max - 1)      # one short of the limit: no stall
        ctx.set(axes[1].duty_cmd, -duty_max)          # flat out, the encoder still
        await ctx.tick().repeat(2)
        first = await tick(ctx)
        assert not any(any(row) for row in first), "one tick is not stall_time"
        # The duty leaves its limit right after the tick: the tick's condition counts.
        second = await tick(ctx, lambda ctx: ctx.set(axes[1].duty_cmd, duty_max - 1))
        shown = [row[1] for row in second]
        seen["first_cycle"] = shown.index(True) + 1
        seen["others"] = any(row[0] or row[2] for row in second)
        clear(ctx)
        await ctx.tick()
        unclear(ctx)
        # The condition gone at a tick restarts the count: two more ticks to trip.
        gone = await tick(ctx)
        ctx.set(axes[1].duty_cmd, -duty_max)
        again = [await tick(ctx) for _ in range(2)]
        seen["restart"] = (any(any(row) for row in gone), any(r[1] for r in again[0]),
                           any(r[1] for r in again[1]))
        clear(ctx)
        await ctx.tick()
        unclear(ctx)
        # Time 0, then the brake: no trip on any number of ticks.
        await set_stores(ctx, group, 1, {"stall_time": 0})
        off = [await tick(ctx) for _ in range(3)]
        await set_stores(ctx, group, 1, {"stall_time": 2})
        ctx.set(axes[1].brake, 1)
        off += [await tick(ctx) for _ in range(3)]
        seen["off"] = any(any(row) for trace in off for row in trace)

    _sim(group, bench)
    assert seen == {"first_cycle": 5 * 1 + 4, "others": False,
                    "restart": (False, False, True), "off": False}
