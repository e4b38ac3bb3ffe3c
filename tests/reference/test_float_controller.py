"""The float cascade against the bit-true model of the gateware loops: equal where no
rounding is needed, within the derived bound otherwise."""

import math

import numpy as np
import pytest

from reference.float_controller import FloatCascade, float_cascades
from hdl.models.loops import PIModel
from firmware_model.scenarios import builtin_scenarios
from description.fixed import saturate_int
from description.formats import GAIN_FORMAT
from description.plan import AxisPlan, ICPlan, TimerPlan


#: Seed 003 gains of J1: P 2.4, PI [3.17, 0.05].
SEED_GAINS = (2.4, 3.17, 0.05)
#: Position-loop ticks per test sequence.
TICKS = 400


class FixedCascade:
    """The gateware cascade in raw integers: estimator and PIModel loops of one Axis."""

    def __init__(self, axis, kp_pos, kp_spd, ki_spd, kp_cur=None, ki_cur=None):
        raw = lambda k: GAIN_FORMAT.quantize("gain", k)
        self.axis = axis
        self.gains = (raw(kp_pos), raw(kp_spd), raw(ki_spd))
        self.cur_gains = None if kp_cur is None else (raw(kp_cur), raw(ki_cur))
        self.pos = PIModel.like(axis.pos_loop)
        self.spd = PIModel.like(axis.spd_loop)
        self.cur = PIModel.like(axis.cur_loop) if axis.cur_loop is not None else None
        self.previous = 0
        self.ref = 0
        self.spd_out = 0

    def pos_tick(self, position, command):
        self.ref = self.pos.step(command, position, self.gains[0]).out
        return self.ref * 2.0 ** -self.axis.pos_loop.out_frac_bits

    def speed_tick(self, position):
        speed, _ = saturate_int(position - self.previous, self.axis.speed_estimator.speed_format)
        self.previous = position
        frac = self.axis.spd_loop.in_format.frac_bits
        self.spd_out = self.spd.step(self.ref, speed << frac, *self.gains[1:]).out
        return self.spd_out

    def current_tick(self, current):
        return self.cur.step(self.spd_out, current, *self.cur_gains).out


def exact_multiple(raw_gain, shift, multiple=1):
    """Smallest error step e with raw_gain * e a multiple of 2**shift * multiple."""
    unit = (1 << shift) * multiple
    return unit // math.gcd(raw_gain, unit)


def run_both(axis, gains, positions, commands, *, currents=None):
    """Drive both cascades through the same samples; returns (float, fixed) duty arrays."""
    ratio = TimerPlan().pos_ratio
    flt, fix = FloatCascade(axis, *gains), FixedCascade(axis, *gains)
    out_f, out_x = [], []
    for k, (pos, cmd) in enumerate(zip(positions, commands)):
        assert flt.pos_tick(pos[0], cmd) == pytest.approx(fix.pos_tick(pos[0], cmd),
                                                          abs=flt.speed_ref_bound())
        for r in range(ratio):
            a, b = flt.speed_tick(pos[r]), fix.speed_tick(pos[r])
            if currents is not None:
                a, b = flt.current_tick(currents[k][r]), fix.current_tick(currents[k][r])
            out_f.append(a)
            out_x.append(b)
    return np.array(out_f), np.array(out_x)


def random_motion(rng, ticks, step_scale):
    """Integer encoder positions at the speed ticks of each position tick: a random walk."""
    ratio = TimerPlan().pos_ratio
    steps = rng.integers(-step_scale, step_scale + 1, size=(ticks, ratio))
    return np.cumsum(steps.ravel()).reshape(ticks, ratio)


def test_exact_gains_and_errors_give_equal_outputs():
    axis = AxisPlan()
    kp_pos, kp_spd, ki_spd = 2.0, 3.0, 0.125
    pos_raw, spd_raw, ki_raw = (GAIN_FORMAT.quantize("k", k) for k in (kp_pos, kp_spd, ki_spd))
    assert GAIN_FORMAT.from_raw(pos_raw) == kp_pos       # exact binary fractions
    # Speed errors on a grid that the speed loop's products divide exactly, and position
    # errors whose speed reference lands on that grid.
    s_spd = axis.spd_loop.shift
    grid = max(exact_multiple(spd_raw, s_spd), exact_multiple(ki_raw, s_spd))
    assert (1 << axis.spd_loop.in_format.frac_bits) % grid == 0   # whole speeds are on it
    step = exact_multiple(pos_raw, axis.pos_loop.shift, grid)
    rng = np.random.default_rng(3)
    positions = random_motion(rng, TICKS, 40)
    # Errors large enough to saturate the speed loop now and then, so clip and hold agree too.
    commands = positions[:, 0] + step * rng.integers(-40, 41, size=TICKS)
    flt, fix = run_both(axis, (kp_pos, kp_spd, ki_spd), positions, commands)
    np.testing.assert_array_equal(flt, fix)
    assert np.abs(fix).max() == axis.spd_loop.out_limit


@pytest.mark.parametrize("seed", range(3))
def test_general_gains_stay_within_the_rounding_bound(seed):
    axis = AxisPlan()
    rng = np.random.default_rng(seed)
    # Random register values; small errors keep both loops away from their limits, where the
    # bound holds (it assumes the same hold decisions).
    gains = (GAIN_FORMAT.from_raw(int(rng.integers(1, GAIN_FORMAT.max_raw))),
             *SEED_GAINS[1:])
    positions = random_motion(rng, TICKS, 3)
    commands = positions[:, 0] + rng.normal(0, 3, size=TICKS).round()
    flt, fix = run_both(axis, gains, positions, commands)
    cascade = FloatCascade(axis, *gains)
    assert np.abs(fix).max() < axis.spd_loop.out_limit
    bounds = np.array([cascade.duty_bound(k + 1) for k in range(len(flt))])
    assert np.all(np.abs(flt - fix) <= bounds)
    assert np.abs(flt - fix).max() > 0              # the rounding is really there


def test_current_loop_exact_gains_equal_the_bit_true_cascade():
    axis = AxisPlan(current_loop=True)
    # Whole ADC-count errors times this gain are whole output counts.
    k_cur = 2.0 ** (axis.cur_loop.shift - GAIN_FORMAT.frac_bits)
    gains = (2.0, 3.0, 0.125, k_cur, k_cur)
    spd_raw, ki_raw = (GAIN_FORMAT.quantize("k", k) for k in gains[1:3])
    s_spd = axis.spd_loop.shift
    grid = max(exact_multiple(spd_raw, s_spd), exact_multiple(ki_raw, s_spd))
    step = exact_multiple(GAIN_FORMAT.quantize("k", gains[0]), axis.pos_loop.shift, grid)
    rng = np.random.default_rng(5)
    positions = random_motion(rng, TICKS, 5)
    commands = positions[:, 0] + step * rng.integers(-3, 4, size=TICKS)
    currents = rng.integers(-200, 201, size=positions.shape)
    flt, fix = run_both(axis, gains, positions, commands, currents=currents)
    np.testing.assert_array_equal(flt, fix)


def test_limits_and_gains_come_from_the_axis():
    axis = AxisPlan()
    cascade = FloatCascade(axis, *SEED_GAINS)
    kp_pos = GAIN_FORMAT.from_raw(GAIN_FORMAT.quantize("kp", SEED_GAINS[0]))
    assert cascade.pos_loop.kp == kp_pos * 2.0 ** axis.pos_loop.scale_log2
    assert cascade.spd_loop.out_limit == axis.spd_loop.out_limit
    # The torque feedforward's sum is registered: one cycle more than the loop's; the
    # 100 MHz build registers the sum, its clip and the axis's copy: three more.
    assert cascade.speed_latency == axis.speed_estimator.latency + axis.spd_loop.latency + 1
    fast = AxisPlan(100e6)
    assert FloatCascade(fast, *SEED_GAINS).speed_latency == \
        fast.speed_estimator.latency + fast.spd_loop.latency + 3
    fmt = axis.pos_loop
    far = 1e12
    assert cascade.pos_tick(0.0, far) == fmt.out_limit * 2.0 ** -fmt.out_frac_bits
    assert cascade.speed_tick(0.0) == axis.spd_loop.out_limit
    # Pinned output: the integrator is held, and it never leaves the clamp.
    for _ in range(10):
        cascade.speed_tick(0.0)
    assert abs(cascade.spd_loop.integrator) <= cascade.spd_loop.out_limit
    assert cascade.events["spd_windup"] and cascade.events["spd_sat"]
    unrounded = FloatCascade(axis, *SEED_GAINS, register_gains=False)
    assert unrounded.pos_loop.kp == SEED_GAINS[0] * 2.0 ** axis.pos_loop.scale_log2


def test_gain_errors_name_the_loop():
    axis = AxisPlan()
    with pytest.raises(ValueError, match=r"speed loop ki = -1.0 does not fit its format UQ4.12"):
        FloatCascade(axis, 2.4, 3.17, -1.0)
    with pytest.raises(ValueError, match=r"kp_cur and ki_cur must be None"):
        FloatCascade(axis, *SEED_GAINS, kp_cur=1.0, ki_cur=0.1)
    with pytest.raises(ValueError, match=r"kp_cur and ki_cur are required"):
        FloatCascade(AxisPlan(current_loop=True), *SEED_GAINS)


def test_one_cascade_per_axis_from_scenario_gains():
    plan = ICPlan.build(robot="rvm1")
    gains = builtin_scenarios()["step"].gains
    cascades = float_cascades(plan, gains)
    for axis, cascade, g in zip([plan.axis] * plan.n_axes, cascades, gains):
        ki = GAIN_FORMAT.from_raw(GAIN_FORMAT.quantize("ki", g.ki_spd))
        assert cascade.spd_loop.ki == ki * 2.0 ** axis.spd_loop.scale_log2
    with pytest.raises(ValueError, match=r"gains must hold one set per axis \(5\), got 1"):
        float_cascades(plan, gains[:1])


def test_shared_servo_offsets_reach_the_latencies():
    """With the shared servo, axis k answers k of its loop's datapath intervals later (a
    serial datapath's whole evaluation); the per-axis servo has no such lag."""
    from types import SimpleNamespace
    from description.plan import ICPlan

    gains = [SimpleNamespace(kp_pos=2.4, kp_spd=3.17, ki_spd=0.05, kp_cur=None, ki_cur=None)] * 3
    for servo in ("shared", "per_axis"):
        plan = ICPlan.build(3, servo=servo)
        shared = servo == "shared"
        spd_step = plan.axis.spd_loop.latency if shared else 0
        pos_step = plan.axis.pos_loop.latency if shared else 0
        assert plan.axis.spd_loop.serial == plan.axis.pos_loop.serial == shared
        assert [plan.loop_offset(k, "spd") for k in range(3)] == [spd_step * k for k in range(3)]
        cascades = float_cascades(plan, gains)
        # (The torque feedforward's sum registered: one cycle after the loop's output.)
        base = plan.axis.speed_estimator.latency + plan.axis.spd_loop.latency + 1
        assert [c.speed_latency for c in cascades] == [base + spd_step * k for k in range(3)]
        # The speed reference (loop output plus feedforward) is registered once more.
        assert [c.position_latency for c in cascades] == \
            [plan.axis.pos_loop.latency + 1 + pos_step * k for k in range(3)]
    with pytest.raises(ValueError, match=r"turn must be an integer >= 0, not -1"):
        FloatCascade(AxisPlan(), *SEED_GAINS, turn=-1)


def test_torque_feedforward_equals_the_models_sum_for_whole_offsets():
    """A whole-count torque feedforward gives the float cascade the bit-true model's duty
    (the speed loop's output plus it, clipped to the loop's limit), where the loops
    themselves are exact; the sum's clip is an ff_sat event."""
    from cosim.model import ModelCascade
    from firmware_model.scenarios import AxisGains

    axis = AxisPlan()
    gains = AxisGains(kp_pos=2.0, kp_spd=3.0, ki_spd=0.0)
    flt = FloatCascade(axis, gains.kp_pos, gains.kp_spd, gains.ki_spd)
    fix = ModelCascade(axis, gains)
    limit = axis.spd_loop.out_limit
    seen_clip = False
    for k, (position, command, torque) in enumerate(
            [(0, 0, 9), (4, 10, -9), (8, 40, 0), (20, 300, 500), (30, 300, -limit - 50),
             (31, 31, 17)]):
        a = flt.pos_tick(position, command, torque=torque)
        b = fix.pos_tick(position, command, torque=torque)
        assert a * 256 == b
        assert flt.speed_tick(position) == fix.speed_tick(position), k
        seen_clip |= flt.events["ff_sat"]
    assert seen_clip and fix.events["ff_sat"] >= 1
