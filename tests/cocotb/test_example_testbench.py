"""The example testbench (``examples/testbench``) runs with its one command against the
Verilog ``motion-ic verilog`` writes and passes on Icarus and Verilator; its GateMonitor
fails on an IC built with a dead band one cycle short of the documented 64."""

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cosim import toolchain
from description.plan import ICPlan
from hdl.top import MotionIC
from hdl.verilog import Design, convert_with_header


pytestmark = pytest.mark.cocotb

ROOT = Path(__file__).resolve().parents[2]
RUN = ROOT / "examples" / "testbench" / "run.py"
#: Seconds a run may take: the Verilator build of the whole IC is most of it.
TIMEOUT = 900


@pytest.fixture(scope="module")
def ic_verilog(tmp_path_factory):
    """``motion_ic.v`` of the default build, written by the command the README gives."""
    out = tmp_path_factory.mktemp("build")
    subprocess.run([sys.executable, "-m", "cosim.cli", "verilog", "-o", str(out)], check=True,
                   capture_output=True, cwd=ROOT)
    return out / "motion_ic.v"


def _run(sim, verilog, build_dir):
    ran = subprocess.run([sys.executable, str(RUN), "--sim", sim, "--verilog", str(verilog),
                          "--build-dir", str(build_dir)],
                         capture_output=True, text=True, timeout=TIMEOUT, cwd=build_dir.parent)
    failures = [f.get("message", "") + (f.text or "") for f in
                ET.parse(build_dir / "results.xml").iter("failure")] \
        if (build_dir / "results.xml").exists() else []
    return ran, failures


def test_example_passes(cocotb_sim, ic_verilog, tmp_path):
    ran, failures = _run(cocotb_sim, ic_verilog, tmp_path / "sim")
    tail = ran.stdout[-3000:] + ran.stderr[-2000:]
    assert ran.returncode == 0 and not failures, tail
    assert f"1 of 1 cocotb tests passed on {cocotb_sim}" in ran.stdout, tail
    # The monitor measured the documented figures (it logs what it saw).
    assert "'min_dead_band': 64, 'periods': {'a_hi': [2778], 'a_lo': [2778]}" in ran.stdout
    assert "'on_times': {'a_hi': [736]" in ran.stdout


def test_gate_monitor_fails_on_a_short_dead_band(tmp_path):
    """The same testbench, unchanged, on an IC built with ``dead_time=63``: the GateMonitor's
    dead-band check is what fails, naming the leg, the 63 cycles and the switches."""
    tool = toolchain.iverilog()
    if not tool.found:
        pytest.skip(tool.reason)
    plan = ICPlan.build(robot="rvm1", dead_time=63)
    dut = MotionIC(plan=plan)
    short = tmp_path / "motion_ic_dead63.v"
    short.write_text(convert_with_header(Design("motion_ic", dut, dut.parameters),
                                         command="pytest tests/cocotb/test_example_testbench.py"))
    ran, failures = _run("icarus", short, tmp_path / "sim")
    log = ran.stdout + ran.stderr
    assert ran.returncode == 1, log[-3000:]
    assert "0 of 1 cocotb tests passed on icarus" in ran.stdout, log[-3000:]
    assert "AssertionError: axis 0 leg A: dead band 63 cycles < 64 expected: a_lo off at " \
           "cycle" in log, log[-3000:]
    assert "in check" in log and "verification/gates.py" in log
    assert failures, "results.xml records no failure"
