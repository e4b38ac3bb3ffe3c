"""Lines and circles whose pace ramps up from rest and down to rest (``ramp_s``)."""

import numpy as np
import pytest

from description.robot import load_robot
from firmware_model import planner
from firmware_model.scenarios import (DEFAULT_RAMP_S, ScenarioError, builtin_scenarios,
                                      build_trajectory, path_ramp, scenario_from_table)
from firmware_model.scenarios import _BUILTIN_TABLES

RATE = 762.939453125


def test_knots_without_a_ramp_are_the_constant_pace():
    assert np.array_equal(planner.ramp_knots(11, 0.5), np.linspace(0.0, 0.5, 11))


@pytest.mark.parametrize("ramp", [0.05, 0.1, 0.2, 0.25])
def test_knots_follow_a_trapezoid_of_the_distance(ramp):
    n, duration = 101, 0.5
    knots = planner.ramp_knots(n, duration, ramp)
    assert knots[0] == 0.0 and knots[-1] == duration
    assert np.all(np.diff(knots) > 0)
    # Distance covered at each knot, from the trapezoid's own formula.
    timing = planner.TrapezoidTiming(ramp, ramp, duration)
    s, _, _ = timing.fraction(knots)
    assert np.allclose(s, np.linspace(0.0, 1.0, n), atol=1e-12)
    # The pace: slow at the ends, the plateau speed in the middle, mirrored.
    pace = 1.0 / np.diff(knots) / (n - 1)
    assert pace[0] < 0.25 * pace[n // 2]
    if ramp < duration / 2:      # a plateau
        assert pace[n // 2] == pytest.approx(timing.peak, rel=1e-9)
    assert np.allclose(pace, pace[::-1], rtol=1e-9)


@pytest.mark.parametrize("ramp", [-0.01, 0.26, float("nan"), True])
def test_a_ramp_beyond_half_the_move_is_refused(ramp):
    with pytest.raises(planner.PlannerError, match=r"ramp_s must be within 0 to 0.25 s"):
        planner.ramp_knots(10, 0.5, ramp)


def _identity_ik(pose):
    return np.array(pose[:3]) * 10.0


def test_a_ramped_line_keeps_its_points_and_starts_and_stops_at_rest():
    flat = planner.cartesian_line((0, 0, 0), (100, 0, 0), points=50, duration=0.5,
                                  ik=_identity_ik, rate_hz=RATE)
    ramped = planner.cartesian_line((0, 0, 0), (100, 0, 0), points=50, duration=0.5,
                                    ik=_identity_ik, rate_hz=RATE, ramp_s=0.1)
    assert np.array_equal(flat.times, ramped.times)
    assert np.allclose(ramped.cartesian[[0, -1]], flat.cartesian[[0, -1]])
    # Every commanded point lies on the line, the same geometry.
    assert np.allclose(ramped.cartesian[:, 1:], 0.0)
    v_flat = np.diff(flat.cartesian[:, 0]) * RATE
    v_ramp = np.diff(ramped.cartesian[:, 0]) * RATE
    assert v_flat[0] == pytest.approx(200.0, rel=0.02)      # at full speed at once
    # Joints move linearly between IK points: the first segment is crossed at its mean
    # speed, a fraction of the plateau's.
    assert v_ramp[0] < 0.25 * v_ramp.max()
    assert v_ramp[-1] < 0.25 * v_ramp.max()
    # The same distance in the same time: the plateau is faster, 0.5 / (0.5 - 0.1).
    assert v_ramp.max() == pytest.approx(200.0 * 0.5 / 0.4, rel=0.03)
    # The largest step of speed per period, from rest and back to it (the command's
    # acceleration): the whole speed at once without the ramp, a fraction with it.
    def steps(v):
        return np.max(np.abs(np.diff(v, prepend=0.0, append=0.0)))
    assert steps(v_flat) == pytest.approx(200.0, rel=0.02)
    assert steps(v_ramp) < 0.3 * steps(v_flat)


def _line_table(**trajectory):
    table = {k: v for k, v in _BUILTIN_TABLES["line"].items()}
    table["trajectory"] = {**_BUILTIN_TABLES["line"]["trajectory"], **trajectory}
    return table


def test_the_ramp_left_out_follows_the_feedforward():
    builtins = builtin_scenarios()
    for name in ("line", "circle"):
        assert builtins[name].trajectory.ramp_s is None
        assert path_ramp(builtins[name]) == DEFAULT_RAMP_S
    off = scenario_from_table({**_line_table(), "options": {"feedforward": "off"}})
    assert path_ramp(off) == 0.0
    given = scenario_from_table({**_line_table(ramp_s=0.05), "options": {"feedforward": "off"}})
    assert path_ramp(given) == 0.05
    assert path_ramp(builtins["ptp"]) == 0.0


def test_a_ramp_over_half_the_move_is_refused_by_field():
    with pytest.raises(ScenarioError, match=r"trajectory.ramp_s must be within 0 to 0.25 s "
                                            r"\(half of move_time_s = 0.5\), got 0.3"):
        scenario_from_table(_line_table(ramp_s=0.3))
    with pytest.raises(ScenarioError, match=r"trajectory.ramp_s must be >= 0"):
        scenario_from_table(_line_table(ramp_s=-1.0))


def test_feedforward_off_plans_the_seed_line_unchanged():
    robot = load_robot("rvm1")
    base = builtin_scenarios()["line"]
    ik = planner.float_ik(robot, 1)
    off = scenario_from_table({**_line_table(), "options": {"feedforward": "off"}})
    unramped = scenario_from_table(_line_table(ramp_s=0.0))
    a = build_trajectory(off, rate_hz=RATE, ik=ik, robot=robot)
    b = build_trajectory(unramped, rate_hz=RATE, ik=ik, robot=robot)
    c = build_trajectory(base, rate_hz=RATE, ik=ik, robot=robot)
    assert np.array_equal(a.counts, b.counts)
    assert not np.allclose(a.counts, c.counts)
    assert np.allclose(a.counts[[0, -1]], c.counts[[0, -1]])


def test_the_lead_is_auto_or_a_number():
    table = _line_table()
    sc = scenario_from_table({**table, "options": {"feedforward_accel_s": "auto"}})
    assert sc.options.feedforward_accel_s == "auto"
    with pytest.raises(ScenarioError, match=r'options.feedforward_accel_s must be "auto" or a '
                                            r"number of s within 0 to 0.1, got 'fast'"):
        scenario_from_table({**table, "options": {"feedforward_accel_s": "fast"}})
