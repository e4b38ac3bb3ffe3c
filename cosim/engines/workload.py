"""The workload the engines are measured and trained on, and the coupling quantum it runs in.

Every axis of the IC is in speed mode with unit gains and a speed command, so the loops and
all PWM bridges run, and each encoder steps up once every :data:`EDGE_INTERVAL` cycles. The
benchmarks (:mod:`cosim.bench`) time it; a profile-guided Verilator build
(:func:`cosim.engines.build.build`) is trained on it (:func:`train`), so the model is laid
out for the work the benchmarks and the closed loop give it.

:data:`QUANTUM_S` is the closed loop's coupling quantum: the default of ``motion-ic run``,
the benchmarks and the training run all take their quanta from it.
"""

import numpy as np

from description.regmap import AXIS_MODES, SPEED_REF_FORMAT
from hdl.loops import GAIN_FORMAT
from hdl.models.qep import GRAY_UP

from .base import PIN_BITS, edge_schedule


__all__ = ["QUANTUM_S", "EDGE_INTERVAL", "TRAINING", "quantum_cycles", "configure",
           "stepping_edges", "train"]


#: Coupling quantum of the closed loop, s.
QUANTUM_S = 10e-6
#: Cycles between encoder steps of one axis (40,000 counts/s at 50 MHz: an RV-M1 motor at
#: 3,000 rpm with 800 counts per turn).
EDGE_INTERVAL = 1250
#: What :func:`train` runs. A profile-guided build puts it in its cache key, so it must
#: change whenever the training run does.
TRAINING = ("bench workload (every axis in speed mode, encoder steps every 1250 cycles), "
            "10 us quanta, 1.5 M cycles; 8 IK solutions; register reads every 131 quanta")

#: Encoder pins (a | b << 1) of the Gray phases, up direction.
_GRAY_PINS = np.array([a << PIN_BITS["a"] | b << PIN_BITS["b"] for a, b in GRAY_UP])
#: Quanta of the training run, and every how many of them it reads the axes' registers and
#: starts an IK solution.
_TRAINING_QUANTA, _TRAINING_READS, _TRAINING_IK = 3000, 131, 375


def quantum_cycles(clk_freq):
    """Clock cycles in one :data:`QUANTUM_S` at ``clk_freq`` Hz."""
    return round(clk_freq * QUANTUM_S)


def configure(engine):
    """Put every axis of ``engine`` in speed mode with unit gains and a speed command."""
    addr, regmap = engine.regmap.address, engine.regmap
    layout = {name: lsb for name, lsb, _, _ in regmap.register("axis0.CTRL").fields}
    unit = GAIN_FORMAT.quantize("gain", 1.0)
    for n in range(engine.n_axes):
        for name in ("KP_POS", "KP_SPD", "KI_SPD"):
            engine.write(addr(f"axis{n}.{name}"), unit)
        engine.write(addr(f"axis{n}.SPD_CMD"), SPEED_REF_FORMAT.quantize("spd", 1.0))
        engine.write(addr(f"axis{n}.CTRL"),
                     1 << layout["enable"] | AXIS_MODES["speed"] << layout["mode"])


def stepping_edges(n_axes, begin, quantum, edge_interval=EDGE_INTERVAL):
    """Encoder edges of the quantum of ``quantum`` cycles from cycle ``begin``.

    Axis ``n`` steps up at the cycles that are ``n`` modulo ``edge_interval``, so that the
    axes do not all move together.

    Returns
    -------
    numpy.ndarray of cosim.engines.base.EDGE_DTYPE
        Sorted by cycle.
    """
    at = [np.arange(begin + (n - begin) % edge_interval, begin + quantum, edge_interval)
          for n in range(n_axes)]
    cycles = np.concatenate(at)
    axes = np.concatenate([np.full(len(c), n) for n, c in enumerate(at)])
    pins = _GRAY_PINS[(cycles // edge_interval) % len(_GRAY_PINS)]
    order = np.argsort(cycles, kind="stable")
    return edge_schedule(cycles[order], axes[order], pins[order])


def train(engine):
    """Run the training workload (:data:`TRAINING`) on ``engine``.

    The stepping workload in quanta, with the register reads the firmware makes and, on an
    IC with an IK unit, a solution started every few quanta, so that the profile covers
    the bus and the unit as well as the free-running axes.
    """
    configure(engine)
    regmap = engine.regmap
    quantum = quantum_cycles(engine.clk_freq)
    reads = [regmap.address(f"axis{n}.{name}") for n in range(engine.n_axes)
             for name in ("POSITION", "SPEED", "DUTY", "FAULT")]
    ik_start = 0
    if regmap.ik_registers:
        fields = {name: lsb for name, lsb, _, _ in regmap.register("ik.CTRL").fields}
        ik_start = 1 << fields["start"]
    for q in range(_TRAINING_QUANTA):
        engine.run(quantum, stepping_edges(engine.n_axes, engine.cycle, quantum))
        if q % _TRAINING_READS == 0:
            for address in reads:
                engine.read(address)
        if ik_start and q % _TRAINING_IK == 0:
            engine.write(regmap.address("ik.X"), (200 + q // _TRAINING_IK) << 16)
            engine.write(regmap.address("ik.CTRL"), ik_start)
