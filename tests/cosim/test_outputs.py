"""The run's summary on synthetic traces whose answer is known: tracking measured at the
instant of the reading, the rows counted, the path deviation against the commanded chain."""

import math

import numpy as np
import pytest

from cosim.outputs import Trace, command_at, summarize, write_trace
from description.robot import load_robot
from reference import kinematics


ROBOT = load_robot("rvm1")
#: Position-loop period of the synthetic trace, s, and the delay of each row's reading
#: after its command's tick, s (the run's: one period less the firmware's lead).
PERIOD, READ_DELAY = 1 / 762.9, 1.3e-3
#: J1's speed, rad/s, and the time the arm lags the command by, s.
OMEGA, LAG = 0.8, 0.5e-3
START = np.radians([9.0, 40.0, 60.0, 45.0, 10.0])


def commanded(t):
    """The commanded joints at ``t`` (s, shape (n,)): J1 turning at OMEGA from START."""
    q = np.tile(START, (len(t), 1))
    q[:, 0] += OMEGA * np.maximum(t, 0.0)
    return q


def synthetic_trace(rows=200, settle_rows=20, settle_error_mm=50.0):
    """The arm exactly LAG behind the command at every reading; while settling its tool
    point is ``settle_error_mm`` off (rows the summary must leave out)."""
    trace = Trace(ROBOT)
    cpu = np.array([j.counts_per_joint_unit for j in ROBOT.joints])
    t = (np.arange(rows) - settle_rows) * PERIOD
    t_read = t + READ_DELAY
    q_cmd, q = commanded(t), commanded(t_read - LAG)
    q[t < 0, 1] += settle_error_mm / 1e3 / 0.3           # J2 off by ~settle_error_mm
    xyz_cmd = kinematics.tool_position(ROBOT, q_cmd) * 1e3
    zeros = np.zeros(ROBOT.dof)
    for k in range(rows):
        trace.append(t=t[k], t_read=t_read[k], cmd=np.rint(q_cmd[k] * cpu),
                     pos=np.floor(q[k] * cpu), speed=zeros, duty=zeros, q=q[k],
                     current=zeros, xyz_cmd=xyz_cmd[k])
    return trace


def radius_mm():
    """Distance of the tool point from J1's (vertical) axis, mm: J1 alone turns it on a
    circle of that radius."""
    x, y, _ = kinematics.tool_position(ROBOT, START) * 1e3
    return math.hypot(x, y)


def chord(angle):
    return 2 * radius_mm() * math.sin(angle / 2)


def test_tracking_is_measured_at_the_instant_of_the_reading():
    summary = summarize(synthetic_trace())
    # Against the command at the reading: the arm's lag alone. Against the row's own command
    # (one reading delay older): the lag less that delay.
    at_reading, at_tick = chord(OMEGA * LAG), chord(OMEGA * (READ_DELAY - LAG))
    # Linear interpolation between ticks cuts the arc by its sagitta, r (w T)^2 / 8.
    sagitta = radius_mm() * (OMEGA * PERIOD) ** 2 / 8
    assert summary["max_cartesian_error_mm"] == pytest.approx(at_reading, abs=2 * sagitta)
    assert summary["rms_cartesian_error_mm"] == pytest.approx(at_reading, abs=2 * sagitta)
    assert summary["max_cartesian_error_vs_tick_command_mm"] == pytest.approx(at_tick, rel=1e-6)
    assert at_tick > 1.5 * at_reading
    # The arm is on the commanded arc: off the chain of commanded points by a sagitta at most.
    assert summary["max_path_deviation_mm"] <= 2 * sagitta


def test_the_settling_is_left_out_and_every_row_can_be_counted():
    assert summarize(synthetic_trace())["max_cartesian_error_mm"] < 1.0
    whole = summarize(synthetic_trace(), moving_only=False)
    assert whole["max_cartesian_error_mm"] > 40.0
    assert whole["max_cartesian_error_vs_tick_command_mm"] > 40.0


def test_the_last_row_is_left_out_of_the_error_at_the_reading():
    """The last reading falls after the last command in the trace: not known there."""
    trace = synthetic_trace()
    trace.q[-1] = trace.q[-1] + 0.1                       # far off, but not counted
    summary = summarize(trace)
    assert summary["max_cartesian_error_mm"] == pytest.approx(chord(OMEGA * LAG), rel=1e-2)
    assert summary["max_cartesian_error_vs_tick_command_mm"] > 10.0


def test_command_at_interpolates_and_refuses_instants_outside():
    t = np.array([0.0, 1.0, 3.0])
    points = np.array([[0.0, 10.0], [2.0, 10.0], [2.0, 30.0]])
    assert np.allclose(command_at([0.5, 2.0, 3.0], t, points),
                       [[1.0, 10.0], [2.0, 20.0], [2.0, 30.0]])
    with pytest.raises(ValueError, match=r"times must lie within the samples \(0 to 3 s\), "
                                         r"not 3.5"):
        command_at([1.0, 3.5], t, points)
    with pytest.raises(ValueError, match="t must be increasing"):
        command_at([0.5], t[::-1], points)


def test_traces_csv_holds_the_reading_instant(tmp_path):
    trace = synthetic_trace(rows=5, settle_rows=1)
    lines = write_trace(trace, tmp_path / "traces.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["t_s", "t_read_s"]
    first = [float(v) for v in lines[1].split(",")[:2]]
    # t_s to the microsecond (as before), t_read_s to 10 ns (the clock is 20 ns).
    assert first[0] == pytest.approx(-PERIOD, abs=5e-7)
    assert first[1] == pytest.approx(-PERIOD + READ_DELAY, abs=5e-9)
