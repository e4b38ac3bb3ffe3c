"""The generated Verilog of the whole IC compiles in Icarus and in Verilator."""

import subprocess

import pytest

from cosim import toolchain
from description.plan import ICPlan
from hdl.verilog import blocks, write_all


pytestmark = pytest.mark.cocotb


@pytest.fixture(scope="module")
def ic_verilog(tmp_path_factory):
    out = tmp_path_factory.mktemp("verilog")
    write_all(out, blocks(ICPlan.build(5)), command="pytest tests/cocotb/test_compile.py")
    return out


def test_icarus_compiles_ic(ic_verilog):
    tool = toolchain.iverilog()
    if not tool.found:
        pytest.skip(tool.reason)
    for source in sorted(ic_verilog.glob("*.v")):
        result = subprocess.run([tool.path, "-o", str(source.with_suffix(".vvp")), str(source)],
                                capture_output=True, text=True)
        assert result.returncode == 0, f"{source.name}: {result.stderr}"
        assert "error" not in result.stderr.lower()


def test_verilator_builds_ic(ic_verilog):
    tool = toolchain.verilator()
    if not tool.found or not toolchain.cxx().found:
        pytest.skip(tool.reason or toolchain.cxx().reason)
    source = ic_verilog / "motion_ic.v"
    obj = ic_verilog / "obj_motion_ic"
    result = subprocess.run(
        [tool.path, "--cc", "--build", "-j", "2", *toolchain.VERILATOR_MAKEFLAGS,
         *toolchain.VERILATOR_WARNINGS, "--top-module", "motion_ic", str(source),
         "-Mdir", str(obj)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert (obj / "Vmotion_ic__ALL.a").exists()
