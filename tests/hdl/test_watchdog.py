"""The watchdog alone: expired exactly ``time`` cycles after the last restart, never
wrapping, off at 0."""

import random

import pytest
from amaranth.sim import Simulator

from hdl.watchdog import Watchdog


def _trace(time_values, restarts, cycles):
    """``expired`` in each cycle, with ``time`` and ``restart`` given per cycle."""
    dog = Watchdog()
    seen = []

    async def bench(ctx):
        for c in range(cycles):
            ctx.set(dog.time, time_values(c))
            ctx.set(dog.restart, c in restarts)
            seen.append(ctx.get(dog.expired))
            await ctx.tick()

    sim = Simulator(dog)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return seen


def _reference(time_values, restarts, cycles):
    """The documented rule: expired from T cycles after the last restart (T = time then)."""
    seen, last = [], None
    for c in range(cycles):
        t = time_values(c)
        seen.append(int(t != 0 and last is not None and c - last >= t))
        if c in restarts:
            last = c
    return seen


@pytest.mark.parametrize("time", [1, 2, 7, 100])
def test_expires_time_cycles_after_the_last_restart(time):
    restarts = {3, 3 + time - 1, 3 + 3 * time}
    cycles = 3 + 5 * time + 5
    got = _trace(lambda c: time, restarts, cycles)
    assert got == _reference(lambda c: time, restarts, cycles)
    # The first cycle it is high: exactly `time` cycles after the last restart.
    assert got.index(1) == 3 + time - 1 + time


def test_random_restarts_and_times_follow_the_rule():
    rng = random.Random(5)
    cycles = 600
    restarts = {c for c in range(cycles) if rng.random() < 0.02}
    # The time changes only with a restart, as a write of WDOG_TIME restarts the IC's.
    times, t = {}, 0
    for c in range(cycles):
        if c in restarts and rng.random() < 0.5:
            t = rng.choice([0, 1, 3, 20, 40])
        times[c + 1] = t
    value = lambda c: times.get(c, 0)  # noqa: E731
    got = _trace(value, restarts, cycles)
    assert got == _reference(value, restarts, cycles)
    assert 0 < sum(got) < cycles


def test_off_at_zero_and_before_any_restart():
    assert _trace(lambda c: 0, {2}, 50) == [0] * 50
    # After reset the count has not started: a time set without a restart never expires.
    assert _trace(lambda c: 5, set(), 50) == [0] * 50
