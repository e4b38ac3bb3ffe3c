"""``motion-ic run --vcd FILE --window T0:T1``: the waveforms of a window of a run, the
windows refused before anything is simulated, and the instant of each row's reading on the
same short run."""

import numpy as np
import pytest
from vcdvcd import VCDVCD

from cosim.cli import main
from cosim.engines import EngineUnavailable
from cosim.run import FIRMWARE_LEAD, RunOptions, VCDWindow, run_scenario
from description.errors import ConfigError
from description.plan import ICPlan
from firmware_model.scenarios import builtin_scenarios


SCENARIOS = builtin_scenarios()
#: A short run of the line: no settling, three position ticks of motion.
OPTIONS = RunOptions(engine="verilator", settle=0.0, duration=0.002, progress=False)
WINDOW = (0.0006, 0.0009)


def signal(vcd, name):
    """The outermost variable called ``name`` (Verilator appends the bit range to it):
    the IC's port."""
    found = [s for s in vcd.signals if s.split(".")[-1].split("[")[0] == name]
    assert found, name
    return vcd[min(found, key=lambda s: s.count("."))]


@pytest.fixture(scope="module")
def line_run(tmp_path_factory):
    """The short run with its window, and the file."""
    path = tmp_path_factory.mktemp("vcd") / "line.vcd"
    try:
        return run_scenario(SCENARIOS["line"], OPTIONS, vcd=VCDWindow(path, *WINDOW)), path
    except EngineUnavailable as error:
        pytest.skip(str(error))


def test_rows_are_read_just_before_the_next_tick(line_run):
    """Each row's reading falls in the quantum that ends FIRMWARE_LEAD cycles before the
    tick after the row's (one position period after ``t_s``)."""
    result, _ = line_run
    a = result.trace.arrays()
    plan = ICPlan.build(robot="rvm1")
    lead = (a["t"] + 1 / plan.timer.pos_hz - a["t_read"]) * plan.clk_freq
    assert len(lead) >= 2
    assert np.all(lead > FIRMWARE_LEAD - 1e-6)
    assert np.all(lead <= FIRMWARE_LEAD + OPTIONS.quantum + 1e-6)


def test_vcd_holds_the_gates_and_encoder_pins_of_the_window(line_run):
    result, path = line_run
    waves = result.waveforms
    clk = result.clk_freq
    quantum = OPTIONS.quantum / clk
    start, stop = waves["written_s"]
    # The window is covered, from the quantum boundary at or before it to the one after;
    # a quantum with the firmware's bus cycles in it runs a little longer.
    assert start <= WINDOW[0] < start + quantum
    assert WINDOW[1] <= stop < WINDOW[1] + 2 * quantum
    vcd = VCDVCD(str(path))
    scale = float(vcd.timescale["factor"])
    offset = waves["vcd_time_of_t0_s"]
    first, last = (t * scale - offset for t in (vcd.begintime, vcd.endtime))
    assert start - 1 / clk <= first <= last <= stop + 1 / clk
    n = len(result.trace.robot.joints)
    gates = signal(vcd, "gates")
    assert int(gates.size) == 4 * n
    for name in ("gates", "enc_a", "enc_b"):
        changes = [t * scale - offset for t, _ in signal(vcd, name).tv]
        # Changes inside the window, not only the values dumped at its start.
        assert sum(WINDOW[0] < t < WINDOW[1] for t in changes) > 2, name


def test_a_window_outside_the_run_writes_nothing(tmp_path, capsys):
    path = tmp_path / "never.vcd"
    assert main(["run", "line", "--vcd", str(path), "--window", "2.0:2.1"]) == 2
    assert ("--window 2:2.1 is outside the run (-0.3 to 1.5 s, the t_s of traces.csv: "
            "negative while settling)") in capsys.readouterr().err
    assert main(["run", "line", "--settle", "0.1", "--duration", "0.5", "--vcd", str(path),
                 "--window=-0.2:0.1"]) == 2
    assert "--window -0.2:0.1 is outside the run (-0.1 to 0.5 s" in capsys.readouterr().err
    assert not path.exists()
    with pytest.raises(ConfigError, match="window 0.1:0.05 must be T0:T1 with finite T0 < T1"):
        VCDWindow(path, 0.1, 0.05)
    with pytest.raises(ConfigError, match="the float controller has no gateware"):
        run_scenario(SCENARIOS["line"], RunOptions(controller="float", duration=0.01),
                     vcd=VCDWindow(path, 0.0, 0.001))
    assert not path.exists()


@pytest.mark.parametrize("argv, message", [
    (["--window", "0:0.1"], "--window 0:0.1: give the file to write it to with --vcd"),
    (["--vcd", "x.vcd"], "--vcd x.vcd: give the window to write with --window T0:T1"),
    (["--vcd", "x.vcd", "--window", "0.1"], "--window must be T0:T1 in seconds (e.g. "
                                            "0.5:0.51), not '0.1'"),
])
def test_vcd_and_window_come_together(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "line", *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.vcd").exists()
