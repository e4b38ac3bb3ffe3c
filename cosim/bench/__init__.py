"""``motion-ic bench``: simulation throughput of every engine on the same design, side by side
in one run, and the ratios between them.

Figures (clock cycles per wall-clock second, the RV-M1 IC with its IK unit):

* ``free_run``: the compiled Verilator model alone, no Python in its loop;
* ``quantum``: the compiled model driven quantum by quantum from Python with edge schedules;
* ``closed_loop``: the whole co-simulation (plant, coupling, firmware) on a window of ``ptp``,
  in rounds alternating with free runs of the compiled model
  (``free_run_beside_closed_loop``); ``closed_loop_vs_free_run`` is the ratio of the two;
* ``cocotb_icarus``: cocotb on Icarus doing the harness's per-cycle work;
* ``amaranth``: the same whole co-simulation on Amaranth's simulator (``motion-ic run
  --engine amaranth``), on the first :data:`AMARANTH_WINDOW_S` of ``ptp``: two position
  ticks of the firmware, ~10^5 cycles; ``amaranth_quantum``: the engine alone on the
  quanta of the ``quantum`` figure, for comparison;
* ``plant_us_per_step``: one step of the plant (:mod:`cosim.bench.plant`);
* with ``instructions``, ``eval_instructions_per_cycle`` and ``run_instructions_per_cycle``:
  the compiled IC model's and the harness's whole clock loop's instructions per cycle,
  counted by valgrind (:mod:`cosim.bench.instructions`): unlike the rates, figures the
  machine's load and clock do not move.

Every benchmark lives in this package: :mod:`cosim.bench.engines` (the engines on the
stepping workload of :mod:`cosim.engines.workload`), :mod:`cosim.bench.plant` (the plant's
wall time), :mod:`cosim.bench.cocotb` (the workload cocotb runs); ``benchmarks/*.py`` call
their ``main``.
"""

import json
import tempfile
import time
from pathlib import Path

from cosim import toolchain
from cosim.engines.workload import EDGE_INTERVAL

from .output import print_result


__all__ = ["run_bench", "cocotb_rate", "closed_loop_rate", "print_result", "CLOSED_LOOP_ROUNDS",
           "AMARANTH_WINDOW_S"]

#: Windows of the closed loop, each between two free runs of the compiled model.
CLOSED_LOOP_ROUNDS = 3
#: Motion of the closed loop on the Amaranth engine, s (the run covers the position ticks
#: this takes: 2, some 10^5 cycles).
AMARANTH_WINDOW_S = 0.0005


def cocotb_rate(ic, *, cycles=20000, edge_interval=EDGE_INTERVAL, sim="icarus"):
    """Cycles/s of cocotb on ``sim`` for the IC, or None with the reason when unavailable."""
    from cocotb_tools.runner import get_runner

    from hdl.verilog import Design, convert_with_header

    tool = toolchain.iverilog() if sim == "icarus" else toolchain.verilator()
    if not tool.found:
        return None, tool.reason
    with tempfile.TemporaryDirectory(prefix="motion-ic-bench-") as tmp:
        tmp = Path(tmp)
        source = tmp / "motion_ic.v"
        source.write_text(convert_with_header(Design("motion_ic", ic, ic.parameters),
                                              command="motion-ic bench"))
        runner = get_runner(sim)
        build_args = list(toolchain.VERILATOR_WARNINGS) if sim == "verilator" else []
        # The simulator's own output goes to log files: stdout belongs to --json.
        runner.build(sources=[source], hdl_toplevel="motion_ic", build_dir=tmp / "build",
                     build_args=build_args, timescale=("1ns", "1ps"), always=True,
                     log_file=tmp / "build.log")
        result = tmp / "result.json"
        runner.test(hdl_toplevel="motion_ic", test_module="cosim.bench.cocotb",
                    build_dir=tmp / "build", timescale=("1ns", "1ps"),
                    results_xml=str(tmp / "results.xml"), log_file=tmp / "sim.log",
                    extra_env={"BENCH_CYCLES": str(cycles),
                               "BENCH_CLOCK_PS": str(round(1e12 / ic.clk_freq)),
                               "BENCH_EDGE_INTERVAL": str(edge_interval),
                               "BENCH_RESULT": str(result)})
        figures = json.loads(result.read_text())
    return figures["cycles"] / figures["seconds"], ""


def closed_loop_rate(*, window_s=0.05, engine="verilator", clk_freq=None):
    """Cycles/s of the whole co-simulation on the first ``window_s`` of ``ptp``, the IC
    built for the system clock ``clk_freq`` (Hz; default 50 MHz)."""
    from firmware_model.scenarios import builtin_scenarios

    from cosim.run import RunOptions, run_scenario

    clock = {} if clk_freq is None else {"clk_freq": clk_freq}
    result = run_scenario(builtin_scenarios()["ptp"],
                          RunOptions(engine=engine, settle=0.0, duration=window_s,
                                     progress=False, **clock))
    return result.cycles_per_s, result


def run_bench(*, seconds=3.0, window_s=0.05, cocotb_cycles=20000,
              amaranth_window_s=AMARANTH_WINDOW_S, clk_freq=None, compare_servo=False,
              instructions=False):
    """All figures and their ratios (see the module docstring), of the IC built for the
    system clock ``clk_freq`` (Hz; default 50 MHz). A cycle is then shorter, so the
    wall time per simulated second grows with the clock. With ``compare_servo`` the IC with
    one servo datapath per axis free-runs in the same rounds as the compiled figures
    (``per_axis_servo_free_run_cycles_per_s``, ``free_run_vs_per_axis_servo``). With
    ``instructions``, ``eval_instructions_per_cycle`` and ``run_instructions_per_cycle``:
    valgrind's count of the instructions the compiled IC model, and the harness's whole
    clock loop, execute per cycle on the free-running workload
    (:mod:`cosim.bench.instructions`), which the machine's load does not move."""
    # cocotb imports cosim.bench.cocotb inside the simulator, which imports this package
    # first: the engines and the plant (Pinocchio, numba) are loaded only here, where the
    # figures are taken.
    from cosim.engines.verilator import VerilatorEngine
    from cosim.engines.workload import configure
    from hdl.top import MotionIC

    from .engines import free_run_rate, run_benchmark as engine_benchmark
    from .plant import run_benchmark as plant_benchmark

    from description.plan import DEFAULT_CLOCK_HZ, ICPlan

    if instructions:
        from .instructions import check_tools
        check_tools()       # before the figures, not after ten minutes of them

    # Built from the plan, which derives the loop timer from the clock.
    ic = MotionIC(plan=ICPlan.build(robot="rvm1", clk_freq=clk_freq or DEFAULT_CLOCK_HZ))
    engines = engine_benchmark(ic, seconds=seconds, amaranth_seconds=min(seconds, 5.0),
                               compare_servo=compare_servo)
    # The closed loop against the free-running model in alternating rounds, so that the
    # machine's load falls on both alike: free, closed, free, closed, ..., free.
    closed_rates, beside = [], []
    with VerilatorEngine(ic) as model:
        configure(model)
        beside.append(free_run_rate(model, seconds / CLOSED_LOOP_ROUNDS))
        start = time.perf_counter()
        for _ in range(CLOSED_LOOP_ROUNDS):
            closed_rates.append(closed_loop_rate(window_s=window_s,
                                                 clk_freq=ic.clk_freq)[0])
            beside.append(free_run_rate(model, seconds / CLOSED_LOOP_ROUNDS))
        closed_wall = (time.perf_counter() - start) / CLOSED_LOOP_ROUNDS
    closed = len(closed_rates) / sum(1 / rate for rate in closed_rates)
    free_beside = len(beside) / sum(1 / rate for rate in beside)
    amaranth, amaranth_run = closed_loop_rate(window_s=amaranth_window_s, engine="amaranth")
    icarus, icarus_reason = cocotb_rate(ic, cycles=cocotb_cycles)
    plant = plant_benchmark()
    free = engines["free_run_cycles_per_s"]
    out = {
        "design": engines["design"],
        "clk_freq_hz": ic.clk_freq,
        "free_run_cycles_per_s": free,
        "quantum_cycles_per_s": engines["quantum_cycles_per_s"],
        "closed_loop_cycles_per_s": round(closed),
        "free_run_beside_closed_loop_cycles_per_s": round(free_beside),
        "closed_loop_rounds": CLOSED_LOOP_ROUNDS,
        "closed_loop_window_s": window_s,
        "closed_loop_wall_s": round(closed_wall, 2),
        "amaranth_cycles_per_s": round(amaranth),
        "amaranth_cycles": amaranth_run.cycles,
        "amaranth_wall_s": round(amaranth_run.wall_s, 1),
        "amaranth_quantum_cycles_per_s": engines["amaranth_quantum_cycles_per_s"],
        "cocotb_icarus_cycles_per_s": round(icarus) if icarus else None,
        "plant_us_per_step": plant.get("us_per_step"),
        "closed_loop_vs_free_run": round(closed / free_beside, 4),
        "closed_loop_vs_amaranth": round(closed / amaranth, 1),
        "closed_loop_vs_cocotb_icarus": round(closed / icarus, 1) if icarus else None,
        "wall_s_per_simulated_s": round(ic.clk_freq / closed, 2),
    }
    for key in ("per_axis_servo_free_run_cycles_per_s", "free_run_vs_per_axis_servo"):
        if key in engines:
            out[key] = engines[key]
    if icarus is None:
        out["cocotb_icarus_unavailable"] = icarus_reason
    if instructions:
        from .instructions import eval_instructions_per_cycle
        counted = eval_instructions_per_cycle(robot="rvm1", clk_freq=ic.clk_freq)
        out["eval_instructions_per_cycle"] = counted["eval_instructions_per_cycle"]
        out["run_instructions_per_cycle"] = counted["run_instructions_per_cycle"]
    return out
