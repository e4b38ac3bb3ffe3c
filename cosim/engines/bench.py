"""Throughput of the engines on one workload, measured side by side in one process.

The workload: every axis of the IC in speed mode with unit gains and a speed command, so the
loops and all PWM bridges run, and each encoder stepping up once every ``edge_interval``
cycles. Three figures, in clock cycles per wall-clock second:

``free_run``
    The compiled model alone: one :meth:`~.base.Engine.run` call of many cycles without edges,
    so the C++ loop runs with no Python in it.
``quantum``
    The compiled model as the closed loop drives it: a ``run`` of one coupling quantum
    (500 cycles, 10 us at 50 MHz) with its edge schedule, called from Python.
``amaranth``
    Amaranth's simulator on the same quanta, for a short window.

The compiled figures are taken in alternating rounds, so machine load shared by other jobs
falls on both alike; the ratios are the figures to quote.
"""

import time

import numpy as np

from hdl.models.qep import GRAY_UP
from hdl.loops import GAIN_FORMAT
from description.regmap import AXIS_MODES, SPEED_REF_FORMAT

from .amaranth import AmaranthEngine
from .base import PIN_BITS, edge_schedule
from .verilator import OPT_LEVELS, VerilatorEngine


__all__ = ["run_benchmark", "configure", "free_run_rate", "QUANTUM_S"]


#: Coupling quantum of the closed loop, s.
QUANTUM_S = 10e-6
#: Rounds each compiled figure is split into (alternating free run and quanta).
_ROUNDS = 3
#: Encoder pins (a | b << 1) of the Gray phases, up direction.
_GRAY_PINS = np.array([a << PIN_BITS["a"] | b << PIN_BITS["b"] for a, b in GRAY_UP])


def configure(engine):
    """Put every axis of ``engine`` in speed mode with unit gains and a speed command (the
    workload of this module's figures)."""
    addr, regmap = engine.regmap.address, engine.regmap
    layout = {name: lsb for name, lsb, _, _ in regmap.register("axis0.CTRL").fields}
    unit = GAIN_FORMAT.quantize("gain", 1.0)
    for n in range(engine.n_axes):
        for name in ("KP_POS", "KP_SPD", "KI_SPD"):
            engine.write(addr(f"axis{n}.{name}"), unit)
        engine.write(addr(f"axis{n}.SPD_CMD"), SPEED_REF_FORMAT.quantize("spd", 1.0))
        engine.write(addr(f"axis{n}.CTRL"),
                     1 << layout["enable"] | AXIS_MODES["speed"] << layout["mode"])


def _schedule(n_axes, begin, quantum, edge_interval):
    """Edges of the quantum from cycle ``begin``: axis ``n`` steps up at the cycles that are
    ``n`` modulo ``edge_interval``, so that the axes do not all move together."""
    at = [np.arange(begin + (n - begin) % edge_interval, begin + quantum, edge_interval)
          for n in range(n_axes)]
    cycles = np.concatenate(at)
    axes = np.concatenate([np.full(len(c), n) for n, c in enumerate(at)])
    pins = _GRAY_PINS[(cycles // edge_interval) % len(_GRAY_PINS)]
    order = np.argsort(cycles, kind="stable")
    return edge_schedule(cycles[order], axes[order], pins[order])


def _quanta(engine, quantum, seconds, edge_interval):
    """Cycles per second of ``engine`` run quantum by quantum for about ``seconds``; only
    the ``run`` calls are timed, not the making of their schedules."""
    done, elapsed = 0, 0.0
    while elapsed < seconds:
        edges = _schedule(engine.n_axes, engine.cycle, quantum, edge_interval)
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
    :func:`configure`) free-running for about ``seconds``."""
    cycles, elapsed = _free_run(engine, round(engine.clk_freq * QUANTUM_S) * 100)
    cycles, elapsed = _free_run(engine, max(1, round(cycles / elapsed * seconds)))
    return cycles / elapsed


def run_benchmark(ic=None, seconds=3.0, *, edge_interval=1250, opt=OPT_LEVELS[0],
                  compare_opt=False, amaranth_seconds=None):
    """Measure the engines on ``ic``.

    Parameters
    ----------
    ic : hdl.top.MotionIC or None
        The IC (default: ``MotionIC(robot="rvm1")``, 5 axes and the IK unit).
    seconds : float
        Wall time given to each compiled figure.
    edge_interval : int
        Cycles between encoder steps of one axis (1250: 40,000 counts/s, an RV-M1 motor
        at 3,000 rpm with 800 counts per turn).
    opt : str
        C++ optimisation level of the compiled model (one of ``OPT_LEVELS``).
    compare_opt : bool
        Also build the model at the other levels of ``OPT_LEVELS`` and free-run each in
        the same alternating rounds.
    amaranth_seconds : float or None
        Wall time for the Amaranth figure (default ``seconds``).

    Returns
    -------
    dict
        ``design``, ``n_axes``, ``clk_freq_hz``, ``opt``, ``quantum_cycles``,
        ``edge_interval``, ``verilator_construct_s`` (the first build included when the
        cache was empty), ``library``, ``free_run_cycles_per_s``,
        ``quantum_cycles_per_s``, ``amaranth_cycles_per_s``, ``quantum_vs_free_run``,
        ``amaranth_vs_free_run``, ``free_run_realtime`` (simulated / wall time); with
        ``compare_opt``, ``free_run_cycles_per_s_by_opt``.
    """
    if ic is None:
        from hdl.top import MotionIC
        ic = MotionIC(robot="rvm1")
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, not {seconds!r}")
    quantum = round(ic.clk_freq * QUANTUM_S)
    start = time.perf_counter()
    fast = VerilatorEngine(ic, opt=opt)
    construct = time.perf_counter() - start
    models = {opt: fast}
    if compare_opt:
        models.update({level: VerilatorEngine(ic, opt=level)
                       for level in OPT_LEVELS if level != opt})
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
    rates = {level: done / elapsed for level, (done, elapsed) in free.items()}
    free_rate = rates[opt]
    quantum_rate = len(quanta) / sum(1 / rate for rate in quanta)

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
        "amaranth_cycles_per_s": round(amaranth_rate),
        "quantum_vs_free_run": round(quantum_rate / free_rate, 4),
        "amaranth_vs_free_run": round(amaranth_rate / free_rate, 6),
        "free_run_realtime": round(free_rate / ic.clk_freq, 5),
    }
    if compare_opt:
        result["free_run_cycles_per_s_by_opt"] = {level: round(r) for level, r in rates.items()}
    return result
