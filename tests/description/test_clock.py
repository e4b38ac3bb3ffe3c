"""The IC built for 100 MHz behaves as the 50 MHz one in time: loop rates, PWM carrier,
dead band, glitch filter and loop gains are derived from the clock in one place."""

import pytest

from description.plan import CLOCKS_HZ, ClockPlan, ICPlan


def plans(**kwargs):
    return ICPlan.build(robot="rvm1", clk_freq=50e6, **kwargs), \
        ICPlan.build(robot="rvm1", clk_freq=100e6, **kwargs)


def test_clocks_are_seed_clock_times_power_of_two():
    assert CLOCKS_HZ == (50e6, 100e6)
    assert [ClockPlan(c).ratio for c in CLOCKS_HZ] == [1, 2]


@pytest.mark.parametrize("current_loop", [False, True])
def test_100mhz_plan_is_the_50mhz_one_in_time(current_loop):
    slow, fast = plans(current_loop=current_loop)
    assert fast.clk_freq == 2 * slow.clk_freq
    # Loop rates: 1525.88 Hz and 762.94 Hz at both clocks.
    assert fast.timer.speed_log2 == 16 and slow.timer.speed_log2 == 15
    assert fast.timer.speed_hz == slow.timer.speed_hz == 50e6 / 2 ** 15
    assert fast.timer.pos_hz == slow.timer.pos_hz
    # PWM carrier and dead band: the same frequency and length in time, in whole cycles.
    assert fast.axis.pwm.half_period == 2 * slow.axis.pwm.half_period == 2778
    assert fast.axis.pwm.freq_actual == slow.axis.pwm.freq_actual
    assert abs(fast.axis.pwm.freq_actual - 18e3) / 18e3 < 1e-4
    assert (fast.axis.pwm.dead_time, slow.axis.pwm.dead_time) == (128, 64)
    assert fast.axis.pwm.dead_time / fast.clk_freq == slow.axis.pwm.dead_time / slow.clk_freq \
        == pytest.approx(1.28e-6)
    # Glitch filter: the same 80 ns of samples.
    assert (fast.axis.qep.filter_len / fast.clk_freq
            == slow.axis.qep.filter_len / slow.clk_freq == pytest.approx(80e-9))
    # Speed is counts per speed period (the same in time), so the position loop's gain is
    # the same; a duty count halves in time, so a duty-output loop scales one bit more.
    assert fast.axis.pos_loop.scale_log2 == slow.axis.pos_loop.scale_log2
    duty_loops = [("cur_loop" if current_loop else "spd_loop")]
    for name in duty_loops:
        f, s = getattr(fast.axis, name), getattr(slow.axis, name)
        # Effective gain in fractions of full duty per input unit: equal.
        assert 2.0 ** f.scale_log2 / f.out_limit == 2.0 ** s.scale_log2 / s.out_limit
    if current_loop:
        # The speed loop commands a current in ADC counts: no change.
        assert fast.axis.spd_loop.scale_log2 == slow.axis.spd_loop.scale_log2
        assert fast.axis.spd_loop.out_limit == slow.axis.spd_loop.out_limit


def test_50mhz_plan_is_unchanged():
    slow = ICPlan.build(robot="rvm1")
    assert (slow.timer.speed_log2, slow.axis.pwm.dead_time, slow.axis.qep.filter_len,
            slow.axis.spd_loop.scale_log2, slow.axis.pwm.half_period) == (15, 64, 4, 5, 1389)
    assert slow.ik_options == {}


def test_given_parameters_are_taken_as_they_are():
    fast = ICPlan.build(robot="rvm1", clk_freq=100e6, dead_time=100, speed_log2=15)
    assert fast.axis.pwm.dead_time == 100 and fast.timer.speed_log2 == 15
    # ... and the rest still follow the clock.
    assert fast.axis.qep.filter_len == 8


@pytest.mark.parametrize("clk", [75e6, 25e6, 200e6, 0, -50e6, float("nan"), "100e6", True])
def test_other_clocks_are_refused_naming_field_and_values(clk):
    with pytest.raises(ValueError, match=r"^clk_freq must be one of 50e6, 100e6 Hz .* not "):
        ICPlan.build(robot="rvm1", clk_freq=clk)


@pytest.mark.parametrize("clk_freq", CLOCKS_HZ)
def test_loops_are_pipelined_above_the_seed_clock(clk_freq):
    """The 100 MHz build cuts the loops into shorter stages; its latencies, which every
    user reads from the plans, are then longer, and the position tick's lead still covers
    the position loop."""
    piped = clk_freq > 50e6
    # (Against the 50 MHz build's one-cycle-per-stage PI: the shared servo's at 50 MHz is
    # the serial datapath, LoopPlan.serial, longer too.)
    base = ICPlan.build(clk_freq=50e6, current_loop=True, servo="per_axis").axis
    for servo in ("shared", "per_axis"):
        plan = ICPlan.build(clk_freq=clk_freq, current_loop=True, servo=servo)
        assert ClockPlan(clk_freq).loop_pipelined == plan.axis.pipelined == piped
        loops = (plan.axis.pos_loop, plan.axis.spd_loop, plan.axis.cur_loop)
        assert all(loop.pipelined == piped for loop in loops)
        serial = servo == "shared" and not piped
        assert all(loop.serial == serial for loop in loops)
        for loop, lone in zip(loops, (base.pos_loop, base.spd_loop, base.cur_loop)):
            assert (loop.latency > lone.latency) == (piped or serial)
            assert ("pipelined" in loop.parameters) == piped
        assert plan.timer.pos_lead >= plan.axis.speed_ref_latency
    assert plan.timer.pos_lead >= plan.axis.pos_loop.latency
