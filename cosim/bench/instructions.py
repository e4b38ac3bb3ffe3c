"""Instructions the compiled model executes per clock cycle, counted by valgrind's callgrind:
a figure of the model's own work that, unlike cycles per second, does not move with the
machine's load or clock.

The model free-runs the benchmarks' workload (:func:`cosim.engines.workload.configure`) for
two run lengths in two processes under ``valgrind --tool=callgrind``; the difference of the
instructions counted inside the IC model's evals (inclusive of what they call: its
``___eval``, and ``eval_edge`` of ``cosim/engines/harness.cpp``, the rising edge's), divided
by the difference of the cycles, is the count per cycle: construction, reset, configuration
and the interpreter's start cancel out. A build with the IK unit and the servo engine as
models of their own counts the IC's model alone there (they sleep while idle:
:mod:`cosim.engines.verilator`); ``run_instructions_per_cycle`` counts, the same way, the
harness's whole clock loop (``run_cycles`` in ``cosim/engines/harness.cpp``): every
model's evals, their joins and the leg-state counts.

    python -m cosim.bench.instructions [--robot rvm1] [--clock-mhz 50]

runs the count (``motion-ic bench --instructions`` adds it to the other figures).
"""

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from cosim.engines.base import EngineUnavailable


__all__ = ["eval_instructions_per_cycle", "check_tools", "CYCLES"]

#: The two run lengths, cycles.
CYCLES = (100_000, 300_000)
#: The counted process (started by path, so that it imports nothing of the project).
_COUNTED = Path(__file__).with_name("_counted_run.py")
#: The IC model's eval as callgrind_annotate names it (``V<top>___024root___eval``).
_EVAL = re.compile(r"^\s*([\d,]+)\s.*\bVmotion_ic___024root___eval\(Vmotion_ic___024root\*\)")
#: The IC model's rising-edge eval in the harness (``eval_edge<Vmotion_ic___024root, ...>``).
_EDGE = re.compile(r"^\s*([\d,]+)\s.*\beval_edge<Vmotion_ic___024root\b")
#: The harness's clock loop, a function of its own (``Harness::run_cycles``).
_RUN = re.compile(r"^\s*([\d,]+)\s.*\bHarness::run_cycles\(")


def check_tools():
    """valgrind and callgrind_annotate; raises :class:`EngineUnavailable` naming what is
    missing and how to install it."""
    found = {name: shutil.which(name) for name in ("valgrind", "callgrind_annotate")}
    missing = [name for name, path in found.items() if path is None]
    if missing:
        raise EngineUnavailable(f"the instruction count needs {' and '.join(missing)}: install "
                                f"Debian's valgrind (apt-get install -y valgrind)")
    return found["valgrind"], found["callgrind_annotate"]


def _plan(robot, n_axes, clk_freq):
    from description.plan import DEFAULT_CLOCK_HZ, ICPlan
    clock = DEFAULT_CLOCK_HZ if clk_freq is None else clk_freq
    if robot is not None:
        return ICPlan.build(robot=robot, clk_freq=clock)
    return ICPlan.build(n_axes, clk_freq=clock)


def _inclusive(annotated, pattern, what):
    """The largest inclusive count of the function ``pattern`` matches in
    callgrind_annotate's output."""
    counts = [int(m.group(1).replace(",", ""))
              for m in map(pattern.match, annotated.splitlines()) if m]
    if not counts:
        raise EngineUnavailable(f"callgrind_annotate listed no {what}")
    return max(counts)


def eval_instructions_per_cycle(*, robot="rvm1", n_axes=None, clk_freq=None, cycles=CYCLES):
    """Instructions in the compiled IC model's eval per clock cycle (module docstring).

    Parameters
    ----------
    robot : str or None
        The IC of this robot (with its IK unit), or None for ``n_axes`` axes without one.
    n_axes : int or None
        Axes of an IC without a robot.
    clk_freq : float or None
        System clock, Hz (default the plan's).
    cycles : (int, int)
        The two run lengths, the second longer.

    Returns
    -------
    dict
        ``eval_instructions_per_cycle`` and the ``instructions`` counted in each run
        (``{cycles: count}``); ``run_instructions_per_cycle`` and ``run_instructions``,
        the same for the harness's whole clock loop.

    Raises
    ------
    EngineUnavailable
        valgrind is missing, or the model cannot be built.
    ValueError
        The run lengths are not two increasing positive integers.
    """
    short, long = cycles
    if not (isinstance(short, int) and isinstance(long, int) and 0 < short < long):
        raise ValueError(f"cycles must be two increasing positive integers, not {cycles!r}")
    valgrind, annotate = check_tools()
    from cosim.engines.base import RESET_CYCLES
    from cosim.engines.build import TIME_PER_SECOND
    from cosim.engines.verilator import VerilatorEngine
    from cosim.engines.workload import configure
    from hdl.top import MotionIC

    # The model is built (or loaded) here, outside valgrind, and the workload's bus writes
    # recorded as it is configured; the counted processes replay them on the same library.
    plan = _plan(robot, n_axes, clk_freq)
    writes = []
    with VerilatorEngine(MotionIC(plan=plan)) as engine:
        write = engine._write

        def recorded(word, data):
            writes.append((word, data))
            write(word, data)
        engine._write = recorded
        configure(engine)
        library = str(engine.library)
    spec = {"library": library, "half_period": round(TIME_PER_SECOND / (2 * plan.clk_freq)),
            "reset_cycles": RESET_CYCLES, "writes": writes}
    counts, runs = {}, {}
    with tempfile.TemporaryDirectory(prefix="motion-ic-callgrind-") as tmp:
        for n in cycles:
            out = Path(tmp) / f"callgrind.{n}"
            result = subprocess.run(
                [valgrind, "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable,
                 "-I", "-S", str(_COUNTED), json.dumps({**spec, "cycles": n})],
                capture_output=True, text=True)
            if result.returncode:
                raise EngineUnavailable(f"the counted run of {n} cycles failed (exit "
                                        f"{result.returncode}):\n{result.stderr[-2000:]}")
            annotated = subprocess.run([annotate, "--inclusive=yes", "--threshold=100", str(out)],
                                       capture_output=True, text=True, check=True).stdout
            counts[n] = (_inclusive(annotated, _EVAL, "eval of the IC's model")
                         + _inclusive(annotated, _EDGE, "rising-edge eval of the IC's model"))
            runs[n] = _inclusive(annotated, _RUN, "clock loop of the harness")
    per_cycle = (counts[long] - counts[short]) / (long - short)
    run_per_cycle = (runs[long] - runs[short]) / (long - short)
    return {"eval_instructions_per_cycle": round(per_cycle, 1), "instructions": counts,
            "run_instructions_per_cycle": round(run_per_cycle, 1), "run_instructions": runs}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m cosim.bench.instructions",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", default="rvm1", help="robot of the IC (default rvm1)")
    parser.add_argument("--n-axes", type=int, default=0,
                        help="axes of an IC without a robot (instead of --robot)")
    parser.add_argument("--clock-hz", type=float, default=None, help="system clock, Hz")
    args = parser.parse_args(argv)
    robot = None if args.n_axes else args.robot
    print(json.dumps(eval_instructions_per_cycle(robot=robot, n_axes=args.n_axes or None,
                                                 clk_freq=args.clock_hz)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
