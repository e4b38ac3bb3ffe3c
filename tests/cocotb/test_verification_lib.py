"""The simulator-free parts of the verification library: the gate measurements on known
waveforms and the register view of the map."""

import json

import pytest

from description.plan import ICPlan
from description.regexport import to_json
from verification import GateTrace, Registers


def _pwm(periods, *, period=40, on=10, dead=4, leg="A"):
    """Samples of one axis's gates: leg ``leg`` modulates (hi on ``on`` cycles a period,
    dead band ``dead`` on both edges), the other leg's low side stays on."""
    hi, lo = (0, 1) if leg == "A" else (2, 3)
    still_lo = 3 if leg == "A" else 1
    samples = []
    for _ in range(periods):
        for k in range(period):
            bits = 1 << still_lo
            if k < on:
                bits |= 1 << hi
            elif dead <= k - on < period - on - dead:
                bits |= 1 << lo
            samples.append(bits)
    return samples


def test_trace_measures_period_on_time_and_dead_band():
    trace = GateTrace.of([0] * 5 + _pwm(4, period=40, on=10, dead=4))
    leg_a, leg_b = trace.legs
    assert {p for _, p in leg_a.periods["a_hi"]} == {40}
    assert {t for _, t in leg_a.on_times["a_hi"]} == {10}
    assert {band for _, band, _ in leg_a.dead_bands} == {4}
    assert leg_a.min_dead_band == 4 and not leg_b.dead_bands
    summary = trace.check(dead_time=4, period=40, on_time=10)
    assert summary["A"]["min_dead_band"] == 4


def test_trace_check_names_a_short_dead_band():
    samples = _pwm(3, period=40, on=10, dead=4)
    samples[13] |= 1 << 1            # a_lo on at cycle 13, 3 cycles after a_hi turned off
    trace = GateTrace.of(samples)
    assert trace.legs[0].min_dead_band == 3
    assert trace.check(dead_time=3)
    with pytest.raises(AssertionError, match=r"axis 0 leg A: dead band 3 cycles < 4 "
                                             r"expected: a_hi off at cycle 10, a_lo on at "
                                             r"cycle 13 \(1 of 5 edges short\)"):
        trace.check(dead_time=4)


def test_trace_check_reports_shoot_through_period_and_on_time():
    samples = _pwm(3, leg="B")
    samples[60] |= 1 << 3 | 1 << 2   # b_hi and b_lo together
    with pytest.raises(AssertionError, match=r"leg B: shoot-through, b_hi and b_lo both on, "
                                             r"1 time\(s\), first at cycle 60"):
        GateTrace.of(samples).check()
    good = GateTrace.of(_pwm(3, leg="B"))
    with pytest.raises(AssertionError, match=r"leg B: b_hi period 40 cycles, expected 41"):
        good.check(period=41)
    with pytest.raises(AssertionError, match=r"b_hi on for 10 cycles from cycle 40, "
                                             r"expected 9 \+/- 0 \(2 of 2 pulses off\)"):
        good.check(on_time=9)
    assert good.check(period=41, on_time=9, tolerance=1)["B"]["shoot_through"] == 0


def test_trace_check_fails_when_nothing_switched():
    idle = GateTrace.of([0b1010] * 100)
    with pytest.raises(AssertionError, match="no dead band measured"):
        idle.check(dead_time=4)
    with pytest.raises(AssertionError, match="no carrier period measured"):
        idle.check(period=40)
    with pytest.raises(AssertionError, match="no defined gate state"):
        GateTrace.of([None, None]).check()


def test_trace_reads_its_axis_bits_and_forgets_across_x():
    samples = [bits << 8 for bits in _pwm(3)]
    assert GateTrace.of(samples, axis=2).check(dead_time=4, period=40)
    assert not GateTrace.of(samples, axis=0).legs[0].dead_bands
    # An unknown sample in the middle: no measurement spans it.
    samples = _pwm(3)
    samples[45] = None
    trace = GateTrace.of(samples)
    assert all(cycle < 45 or cycle - band > 45 for cycle, band, _ in trace.legs[0].dead_bands)
    assert trace.unknown == 1


def test_registers_match_the_map_and_its_json(tmp_path):
    plan = ICPlan.build(robot="rvm1")
    path = tmp_path / "regs.json"
    path.write_text(json.dumps(to_json(plan.regmap)))
    by_map, by_json = Registers(plan.regmap), Registers(path)
    assert list(by_map) == list(by_json) == list(Registers())
    assert len(list(by_map)) == len(plan.regmap.entries)
    ctrl = by_map["axis1.CTRL"]
    assert ctrl.address == plan.regmap.address("axis1.CTRL") and ctrl.word == ctrl.address // 4
    assert by_map.encode("axis0.CTRL", enable=1, mode="duty") == 0b1001
    assert by_map.encode("axis0.CTRL", mode="speed", hold=1) == 0b10100
    assert by_map.encode("axis0.POS_CMD", -2) == 0xFFFFFFFE
    assert by_map.decode("axis0.POS_CMD", 0xFFFFFFFE) == -2
    assert by_map.decode("axis0.ILLEGAL_COUNT", 0xFFFF) == 0xFFFF
    assert by_map.fields("axis0.FAULT", 1 << 6)["qep_illegal"] == 1


def test_registers_reject_bad_names_and_values():
    regs = Registers()
    with pytest.raises(KeyError, match="no register 'axis0.CTL' in this map; axis0 has CTRL"):
        regs["axis0.CTL"]
    with pytest.raises(KeyError, match="axis0.CTRL has no field 'enabled'"):
        regs.encode("axis0.CTRL", enabled=1)
    with pytest.raises(ValueError, match=r"axis0.CTRL.mode must be in \[0, 3\] \(2 bits\), not 4"):
        regs.encode("axis0.CTRL", mode=4)
    with pytest.raises(ValueError, match="axis0.CTRL.mode must be an integer or one of "
                                         "position, speed, duty, not 'fast'"):
        regs.encode("axis0.CTRL", mode="fast")
    with pytest.raises(ValueError, match=r"axis0.POS_CMD: value must fit 32 bits"):
        regs.encode("axis0.POS_CMD", 1 << 32)
    with pytest.raises(TypeError, match="regmap must be a RegisterMap"):
        Registers(42)
