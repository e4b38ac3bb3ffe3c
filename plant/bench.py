"""Wall-time cost of the plant, for ``benchmarks/bench_plant.py`` and ``motion-ic bench``.

The figure of merit is one :meth:`plant.plant.Plant.step` of the full 5-axis RV-M1 (motors,
friction, arm dynamics, RK4 with four articulated-body evaluations) at the 10 us quantum;
the target is 20 us of wall time, so that the plant is not the co-simulation's bottleneck.
The best of several repeats is reported (the least disturbed by other load on the
machine) together with the median.
"""

import os
import platform
import statistics
import time

import numpy as np
import pinocchio as pin

from description.robot import load_robot
from . import kernel
from .inverter import BridgeCounts, LegCounts, state_count_array
from .plant import Plant


__all__ = ["TARGET_US_PER_STEP", "QUANTUM_S", "run_benchmark"]

#: Issue target for one full RV-M1 plant step, us.
TARGET_US_PER_STEP = 20.0
#: Co-simulation quantum the step is timed at, s.
QUANTUM_S = 10e-6
_CLOCK_HZ = 50e6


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
    cycles = round(QUANTUM_S * _CLOCK_HZ)
    top = cycles // 2
    return state_count_array(
        [BridgeCounts(LegCounts(top, cycles - top, 0), LegCounts(0, cycles, 0))] * dof)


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
        (inverter and encoders included), the parts (``us_per_aba``, ``us_per_kernel_stage``), the target, whether
        it is met, and the software and machine it ran on.
    """
    description = load_robot(robot)
    plant = Plant(description)
    n = description.dof
    v = np.full(n, 0.5 * description.joints[0].motor.nominal_voltage)
    plant.reset(description.home, qd=np.full(n, 1.0))
    plant.step(QUANTUM_S, v)                 # compiles the kernel on a cold cache

    best, median = _time_per_call(lambda: plant.step(QUANTUM_S, v), steps, repeats)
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
        "us_per_step": round(best, 3),
        "us_per_step_median": round(median, 3),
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
