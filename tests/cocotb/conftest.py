"""Launch cocotb testbenches on Icarus and Verilator from pytest.

Each DUT has one launcher test, parametrised over the two simulators. The Verilog comes from
:mod:`hdl.verilog` exactly as ``motion-ic verilog`` writes it. Icarus tests skip, with the
reason, only where ``iverilog`` is not installed; CI installs it so they run there.
"""

import os
from pathlib import Path

import pytest

from cosim import toolchain
from hdl.verilog import Design, convert_with_header


SIMULATORS = ("icarus", "verilator")
HERE = Path(__file__).parent


def _require(sim):
    tool = toolchain.iverilog() if sim == "icarus" else toolchain.verilator()
    if not tool.found:
        pytest.skip(tool.reason)
    if sim == "verilator" and not toolchain.cxx().found:
        pytest.skip(toolchain.cxx().reason)


@pytest.fixture(params=SIMULATORS)
def cocotb_sim(request):
    """The simulator name, after checking it is installed."""
    _require(request.param)
    return request.param


@pytest.fixture
def run_cocotb(cocotb_sim, tmp_path, monkeypatch):
    """``run_cocotb(name, elaboratable, parameters, test_module, env={})``: write the Verilog,
    build it on the simulator and run the cocotb module; fails the pytest test on any
    failing cocotb test."""
    from cocotb_tools.check_results import get_results
    from cocotb_tools.runner import get_runner

    def run(name, elaboratable, parameters, test_module, env=None):
        source = tmp_path / f"{name}.v"
        source.write_text(convert_with_header(Design(name, elaboratable, parameters),
                                              command=f"pytest {test_module}"))
        if cocotb_sim == "verilator":
            # The runner calls make itself: a variable in MAKEFLAGS acts as one on make's
            # command line, where the wheel's verilated.mk needs the precompiled-header
            # include flag (toolchain.VERILATOR_MAKEFLAGS) once a design is split in
            # several files.
            flag = toolchain.VERILATOR_MAKEFLAGS[1]
            monkeypatch.setenv("MAKEFLAGS", " ".join(filter(None, (os.environ.get("MAKEFLAGS"),
                                                                   flag))))
        runner = get_runner(cocotb_sim)
        build_args = list(toolchain.VERILATOR_WARNINGS) if cocotb_sim == "verilator" else []
        build_dir = tmp_path / f"build_{cocotb_sim}"
        runner.build(sources=[source], hdl_toplevel=name, build_args=build_args,
                     build_dir=build_dir, timescale=("1ns", "1ps"), always=True)
        try:
            results = runner.test(hdl_toplevel=name, test_module=test_module, test_dir=HERE,
                                  build_dir=build_dir, timescale=("1ns", "1ps"),
                                  results_xml=str(tmp_path / f"results_{cocotb_sim}.xml"),
                                  extra_env={k: str(v) for k, v in (env or {}).items()})
        except SystemExit:
            # The runner exits on failing tests; the results file says which.
            results = tmp_path / f"results_{cocotb_sim}.xml"
        total, failed = get_results(results)
        assert total > 0, f"no cocotb test ran in {test_module}"
        assert failed == 0, f"{failed} of {total} cocotb tests failed in {test_module} " \
                            f"on {cocotb_sim}: see {results}"
        return total
    return run
