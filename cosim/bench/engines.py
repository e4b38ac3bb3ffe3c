"""Throughput of the engines on one workload, measured side by side in one process.

The workload is :mod:`cosim.engines.workload`'s: every axis in speed mode, each encoder
stepping up once every ``edge_interval`` cycles. Three figures, in clock cycles per
wall-clock second:

``free_run``
    The compiled model alone: one :meth:`~cosim.engines.base.Engine.run` call of many cycles
    without edges, so the C++ loop runs with no Python in it.
``quantum``
    The compiled model as the closed loop drives it: a ``run`` of one coupling quantum
    (:data:`~cosim.engines.workload.QUANTUM_S`) with its edge schedule, called from Python.
``amaranth_quantum``
    Amaranth's simulator on the same quanta, for a short window: the engine alone. What a
    scenario run gives on it, with the firmware's bus traffic and the coupling's work, is
    the ``amaranth`` figure of ``motion-ic bench`` (:func:`cosim.bench.run_bench`).

The compiled figures are taken in alternating rounds, so machine load shared by other jobs
falls on both alike; the ratios are the figures to quote. ``motion-ic bench`` takes them
from :func:`run_benchmark`; :func:`main` is the command line of
``benchmarks/bench_engines.py``::

    python benchmarks/bench_engines.py [--json] [--robot rvm1|scara|none] [--seconds S]
                                       [--opt O3|Os] [--compare-opt]
"""

import argparse
import time

from cosim.engines.amaranth import AmaranthEngine
from cosim.engines.build import OPT_LEVELS
from cosim.engines.verilator import VerilatorEngine
from cosim.engines.workload import EDGE_INTERVAL, configure, quantum_cycles, stepping_edges
from hdl.top import MotionIC
from cosim.bench.output import print_result


__all__ = ["run_benchmark", "free_run_rate", "main"]


#: Rounds each compiled figure is split into (alternating free run and quanta).
_ROUNDS = 3


def _quanta(engine, quantum, seconds, edge_interval):
    """Cycles per second of ``engine`` run quantum by quantum for about ``seconds``; only
    the ``run`` calls are timed, not the making of their schedules."""
    done, elapsed = 0, 0.0
    while elapsed < seconds:
        edges = stepping_edges(engine.n_axes, engine.cycle, quantum, edge_interval)
        start = time.perf_counter()
        engine.run(quantum, edges)
        elapsed += time.perf_counter() - start
        done += quantum
    return done / elapsed


def _free_run(engine, cycles):
    start = time.perf_counter()
    engine.run(cycles)
    return cycles, time.perf_counter() - start


def free_run_rate(engine, seconds):
    """Cycles per second of ``engine`` (a :class:`VerilatorEngine` set up by
    :func:`~cosim.engines.workload.configure`) free-running for about ``seconds``."""
    cycles, elapsed = _free_run(engine, quantum_cycles(engine.clk_freq) * 100)
    cycles, elapsed = _free_run(engine, max(1, round(cycles / elapsed * seconds)))
    return cycles / elapsed


def run_benchmark(ic=None, seconds=3.0, *, edge_interval=EDGE_INTERVAL, opt=OPT_LEVELS[0],
                  compare_opt=False, compare_servo=False, amaranth_seconds=None):
    """Measure the engines on ``ic``.

    Parameters
    ----------
    ic : hdl.top.MotionIC or None
        The IC (default: ``MotionIC(robot="rvm1")``, 5 axes and the IK unit).
    seconds : float
        Wall time given to each compiled figure.
    edge_interval : int
        Cycles between encoder steps of one axis (default
        :data:`~cosim.engines.workload.EDGE_INTERVAL`).
    opt : str
        C++ optimisation level of the compiled model (one of ``OPT_LEVELS``).
    compare_opt : bool
        Also build the model at the other levels of ``OPT_LEVELS`` and free-run each in
        the same alternating rounds.
    compare_servo : bool
        Also build the same IC with one servo datapath per axis (``ICPlan.build(servo=
        "per_axis")``, the architecture before the shared servo engine) and free-run it in
        the same alternating rounds.
    amaranth_seconds : float or None
        Wall time for the Amaranth figure (default ``seconds``); 0 leaves it out.

    Returns
    -------
    dict
        ``design``, ``n_axes``, ``clk_freq_hz``, ``opt``, ``quantum_cycles``,
        ``edge_interval``, ``verilator_construct_s`` (the first build included when the
        cache was empty), ``library``, ``free_run_cycles_per_s``,
        ``quantum_cycles_per_s``, ``amaranth_quantum_cycles_per_s``, ``quantum_vs_free_run``,
        ``amaranth_quantum_vs_free_run``, ``free_run_realtime`` (simulated / wall time); with
        ``compare_opt``, ``free_run_cycles_per_s_by_opt``; with ``compare_servo``,
        ``per_axis_servo_free_run_cycles_per_s`` and ``free_run_vs_per_axis_servo``.
    """
    if ic is None:
        ic = MotionIC(robot="rvm1")
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, not {seconds!r}")
    quantum = quantum_cycles(ic.clk_freq)
    start = time.perf_counter()
    fast = VerilatorEngine(ic, opt=opt)
    construct = time.perf_counter() - start
    models = {opt: fast}
    if compare_opt:
        models.update({level: VerilatorEngine(ic, opt=level)
                       for level in OPT_LEVELS if level != opt})
    if compare_servo:
        models["per_axis"] = VerilatorEngine(_per_axis_twin(ic), opt=opt)
    for model in models.values():
        configure(model)

    # Size the free-run calls from a short calibration, then alternate the figures.
    cycles, elapsed = _free_run(fast, quantum * 100)
    per_round = max(quantum, round(cycles / elapsed * seconds / _ROUNDS))
    free = {level: [0, 0.0] for level in models}
    quanta = []
    for _ in range(_ROUNDS):
        for level, model in models.items():
            cycles, elapsed = _free_run(model, per_round)
            free[level][0] += cycles
            free[level][1] += elapsed
        quanta.append(_quanta(fast, quantum, seconds / _ROUNDS, edge_interval))
    for model in models.values():
        model.close()
    rates = {label: done / elapsed for label, (done, elapsed) in free.items()}
    per_axis_rate = rates.pop("per_axis", None)
    free_rate = rates[opt]
    quantum_rate = len(quanta) / sum(1 / rate for rate in quanta)

    amaranth_rate = None
    if amaranth_seconds != 0:
        with AmaranthEngine(ic) as slow:
            configure(slow)
            amaranth_rate = _quanta(slow, quantum, amaranth_seconds or seconds, edge_interval)

    design = ic.robot.name if ic.robot is not None else f"{ic.n_axes} axes"
    result = {
        "design": design, "n_axes": ic.n_axes, "clk_freq_hz": ic.clk_freq, "opt": opt,
        "quantum_cycles": quantum, "edge_interval": edge_interval,
        "verilator_construct_s": round(construct, 3), "library": str(fast.library),
        "free_run_cycles_per_s": round(free_rate),
        "quantum_cycles_per_s": round(quantum_rate),
        "quantum_vs_free_run": round(quantum_rate / free_rate, 4),
        "free_run_realtime": round(free_rate / ic.clk_freq, 5),
    }
    if amaranth_rate is not None:
        result["amaranth_quantum_cycles_per_s"] = round(amaranth_rate)
        result["amaranth_quantum_vs_free_run"] = round(amaranth_rate / free_rate, 6)
    if compare_opt:
        result["free_run_cycles_per_s_by_opt"] = {level: round(r) for level, r in rates.items()}
    if per_axis_rate is not None:
        result["per_axis_servo_free_run_cycles_per_s"] = round(per_axis_rate)
        result["free_run_vs_per_axis_servo"] = round(free_rate / per_axis_rate, 3)
    return result


def _per_axis_twin(ic):
    """The plan of the IC ``ic`` with one servo datapath per axis instead of the shared
    engine (a plan: the engine builds the gateware from it)."""
    from description.plan import ICPlan

    plan = ic.plan
    if plan.servo == "per_axis":
        raise ValueError("compare_servo needs an IC with the shared servo engine")
    return ICPlan.build(**{**plan.parameters, "servo": "per_axis"},
                        ik_kwargs=dict(plan.ik_options))


def main(argv=None):
    """``benchmarks/bench_engines.py``: :func:`run_benchmark` from the command line.

    With ``--json`` one JSON object is printed on stdout and nothing else (a first build's
    progress goes to stderr); otherwise a short table.
    """
    parser = argparse.ArgumentParser(
        description="Engine speed benchmark: cycles per second of the compiled Verilator "
                    "model (free-running, and driven from Python every quantum with encoder "
                    "edges) and of Amaranth's simulator.")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--robot", default="rvm1", choices=("rvm1", "scara", "none"),
                        help="robot whose IC is measured (default rvm1: 5 axes and IK; "
                             "none: 5 axes without an IK unit)")
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="wall time per figure (default 3)")
    levels = [level.lstrip("-") for level in OPT_LEVELS]
    parser.add_argument("--opt", default=levels[0], choices=levels,
                        help=f"C++ optimisation of the model (default {levels[0]})")
    parser.add_argument("--compare-opt", action="store_true",
                        help="also build and free-run the model at the other levels")
    parser.add_argument("--compare-servo", action="store_true",
                        help="also build and free-run the IC with one servo datapath per axis")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be > 0, not {args.seconds}")
    ic = MotionIC(5) if args.robot == "none" else MotionIC(robot=args.robot)
    result = run_benchmark(ic, seconds=args.seconds,
                           opt="-" + args.opt, compare_opt=args.compare_opt,
                           compare_servo=args.compare_servo)
    print_result(result, as_json=args.json)
    return 0
