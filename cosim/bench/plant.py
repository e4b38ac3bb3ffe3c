"""Wall-time cost of the plant, one co-simulation quantum at a time.

The figure of merit is one :meth:`plant.plant.Plant.step` of the full 5-axis RV-M1 (motors,
friction, arm dynamics, RK4 with four articulated-body evaluations) at the closed loop's
quantum (:data:`cosim.engines.workload.QUANTUM_S`); the target is 20 us of wall time, so
that the plant is not the co-simulation's bottleneck. The best of several repeats is
reported (the least disturbed by other load on the machine) together with the median.

``motion-ic bench`` takes the step's figure from :func:`run_benchmark`; :func:`main` is the
command line of ``benchmarks/bench_plant.py``::

    python benchmarks/bench_plant.py [--json] [--robot rvm1] [--steps N] [--repeats R]
"""

import argparse
import os
import platform
import statistics
import time

import numpy as np
import pinocchio as pin

from cosim.engines.workload import QUANTUM_S
from cosim.run import DEFAULT_QUANTUM
from description.robot import load_robot
from plant import kernel
from plant.inverter import BridgeCounts, LegCounts, state_count_array
from plant.plant import Plant
from cosim.bench.output import print_result


__all__ = ["TARGET_US_PER_STEP", "run_benchmark", "main"]

#: Issue target for one full RV-M1 plant step, us.
TARGET_US_PER_STEP = 20.0


def _time_per_call(call, calls, repeats):
    """Best and median time of ``call()`` over ``repeats`` runs of ``calls`` calls, us."""
    per_call = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            call()
        per_call.append((time.perf_counter() - start) / calls * 1e6)
    return min(per_call), statistics.median(per_call)


def _counts(dof):
    """Switch-state counts of one closed-loop quantum as the harness hands them over: leg A
    on its top switch for half of the quantum and its bottom one for the rest, leg B on its
    bottom switch throughout."""
    top = DEFAULT_QUANTUM // 2
    return state_count_array([BridgeCounts(LegCounts(top, DEFAULT_QUANTUM - top, 0),
                                           LegCounts(0, DEFAULT_QUANTUM, 0))] * dof)


def run_benchmark(robot="rvm1", *, steps=20000, repeats=7):
    """Time the plant step and its parts.

    Parameters
    ----------
    robot : str
        Robot name or description file.
    steps : int
        Calls per repeat.
    repeats : int

    Returns
    -------
    dict
        ``us_per_step`` (best) and ``us_per_step_median`` for :meth:`Plant.step`,
        ``us_per_quantum`` for :meth:`Plant.step_counts` with the harness's count array
        (inverter and encoders included), the parts (``us_per_aba``: one ``pinocchio.aba``
        called from Python; ``us_per_kernel_stage``), the target, whether it is met, and
        the software and machine it ran on. ``arm_dynamics`` says how the measured plant
        steps its arm (:class:`~plant.plant.Plant`); with the compiled one,
        ``us_per_step_pinocchio`` is the step calling ``pinocchio.aba`` between its
        stages, timed in the same repeats, one after the other.
    """
    description = load_robot(robot)
    plant = Plant(description)
    n = description.dof
    v = np.full(n, 0.5 * description.joints[0].motor.nominal_voltage)
    plant.reset(description.home, qd=np.full(n, 1.0))
    plant.step(QUANTUM_S, v)                 # compiles the kernel on a cold cache
    other = None
    if plant.arm_dynamics != "pinocchio":
        other = Plant(description, arm_dynamics="pinocchio")
        other.reset(description.home, qd=np.full(n, 1.0))

    if other is None:
        best, median = _time_per_call(lambda: plant.step(QUANTUM_S, v), steps, repeats)
    else:
        # Alternating repeats, so that the machine's load falls on both alike.
        ours, theirs = [], []
        for _ in range(repeats):
            ours.append(_time_per_call(lambda: plant.step(QUANTUM_S, v), steps, 1)[0])
            theirs.append(_time_per_call(lambda: other.step(QUANTUM_S, v), steps, 1)[0])
        best, median = min(ours), statistics.median(ours)
    counts = _counts(n)
    quantum_best, quantum_median = _time_per_call(
        lambda: plant.step_counts(QUANTUM_S, counts), steps, repeats)
    q, qd, tau = (np.ascontiguousarray(a) for a in (description.home, np.ones(n), np.ones(n)))
    aba_best, _ = _time_per_call(lambda: pin.aba(plant.model, plant.data, q, qd, tau),
                                 steps, repeats)
    work, P, qdd = plant._work.copy(), plant.P, np.zeros(n)
    stage_best, _ = _time_per_call(lambda: kernel.rk4_stage(1, QUANTUM_S, 0.0, qdd, work, P),
                                   steps, repeats)
    return {
        "benchmark": "plant_step",
        "robot": description.name,
        "axes": n,
        "quantum_s": QUANTUM_S,
        "integrator": "RK4, 4 articulated-body evaluations per step",
        "arm_dynamics": plant.arm_dynamics,
        "us_per_step": round(best, 3),
        "us_per_step_median": round(median, 3),
        **({} if other is None else {"us_per_step_pinocchio": round(min(theirs), 3),
                                     "us_per_step_pinocchio_median":
                                         round(statistics.median(theirs), 3)}),
        "target_us_per_step": TARGET_US_PER_STEP,
        "meets_target": best <= TARGET_US_PER_STEP,
        "us_per_quantum": round(quantum_best, 3),
        "us_per_quantum_median": round(quantum_median, 3),
        "us_per_aba": round(aba_best, 3),
        "us_per_kernel_stage": round(stage_best, 3),
        "steps_per_repeat": steps,
        "repeats": repeats,
        "python": platform.python_version(),
        "pinocchio": pin.__version__,
        "numba": kernel.NUMBA_VERSION,
        "numpy": np.__version__,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }


def main(argv=None):
    """``benchmarks/bench_plant.py``: :func:`run_benchmark` from the command line.

    With ``--json`` one JSON object is printed on stdout and nothing else; otherwise a short
    table.
    """
    parser = argparse.ArgumentParser(
        description="Plant speed benchmark: wall time of one full RV-M1 plant step "
                    "(RK4 included).")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--robot", default="rvm1", help="robot name or description file")
    parser.add_argument("--steps", type=int, default=20000, help="calls per repeat")
    parser.add_argument("--repeats", type=int, default=7, help="repeats (best is reported)")
    args = parser.parse_args(argv)
    if args.steps <= 0 or args.repeats <= 0:
        parser.error("--steps and --repeats must be > 0")
    result = run_benchmark(args.robot, steps=args.steps, repeats=args.repeats)
    print_result(result, as_json=args.json)
    return 0
