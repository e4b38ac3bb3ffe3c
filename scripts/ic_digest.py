"""A digest of what the IC does under a fixed random stimulus, for checking that two source
trees build the same IC (a refactor that changes the form of the Verilog, not what it does).

Run it under each tree and compare the digests::

    PYTHONPATH=TREE python scripts/ic_digest.py --robot rvm1 --steps 20000

Every step writes a random register (axis CTRL words with valid and invalid modes among
them), reads one register into the digest, or runs up to 3000 cycles with random encoder
edges (index pulses included) and adds the leg-state counts of every axis; with the current
loop it also drives new current samples. The seed fixes the stimulus, so two trees see the
same one. The IC runs with a 256-cycle speed period so that the loops act often.
"""

import argparse
import hashlib
import json
import random

import numpy as np

from cosim.engines.base import edge_schedule
from hdl.top import MotionIC

#: Quadrature states in count order.
GRAY = (0, 1, 3, 2)
#: Axis CTRL words: enable with each mode (3 is out of range), brake, hold, index_clear and
#: a bit past the register.
CTRL_WORDS = (1, 1 | 1 << 2, 1 | 2 << 2, 1 | 3 << 2, 2, 1 | 16, 1 | 32, 1 | 64)
#: Values that sit on format edges.
EDGES = (0, 1, 2, 3, 4, 5, 7, 8, 12, 0x3F, 0x7F, 0xFFFFFFFF, 1 << 31)


def _write(rng, engine, address, mapped):
    if mapped.block.startswith("axis") and mapped.register.name == "CTRL" \
            and rng.random() < 0.6:
        value = rng.choice(CTRL_WORDS)
    elif rng.random() < 0.5:
        value = rng.getrandbits(32)
    else:
        value = rng.choice(EDGES + (rng.randint(-3000, 3000) & 0xFFFFFFFF,))
    engine.write(address, value)


def _run(rng, engine, phase, n_axes, current_loop):
    cycles = rng.randint(1, 3000)
    at, axes, pins = [], [], []
    for _ in range(rng.randint(0, 6)):
        axis = rng.randrange(n_axes)
        phase[axis] = (phase[axis] + rng.choice([1, -1, 2])) % 4
        at.append(engine.cycle + rng.randint(0, cycles - 1))
        axes.append(axis)
        pins.append(GRAY[phase[axis]] | (rng.random() < 0.05) << 2)
    edges = None
    if at:
        order = np.argsort(at, kind="stable")
        edges = edge_schedule(*(np.array(x)[order] for x in (at, axes, pins)))
    counts = engine.run(cycles, edges)
    if current_loop:
        engine.set_currents([rng.randint(-2048, 2047) for _ in range(n_axes)])
    return np.asarray(counts).tobytes()


def digest(*, robot="rvm1", current_loop=False, steps=20000, engine="verilator", seed=1234):
    """``{"digest": hex, "cycles": int}`` of the IC of this tree under the seeded stimulus."""
    if engine == "amaranth":
        from cosim.engines.amaranth import AmaranthEngine as Engine
    else:
        from cosim.engines.verilator import VerilatorEngine as Engine
    ic = MotionIC(robot=robot, current_loop=current_loop, speed_log2=8)
    rng = random.Random(seed)
    registers = list(ic.regmap.entries.items())
    phase = [0] * ic.n_axes
    h = hashlib.sha256()
    with Engine(ic) as sim:
        sim.reset()
        for _ in range(steps):
            r = rng.random()
            address, mapped = rng.choice(registers)
            if r < 0.45:
                _write(rng, sim, address, mapped)
            elif r < 0.8:
                h.update(f"{address}:{sim.read(address)};".encode())
            else:
                h.update(_run(rng, sim, phase, ic.n_axes, current_loop))
        return {"digest": h.hexdigest(), "cycles": sim.cycle}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=("rvm1", "scara"), default="rvm1")
    parser.add_argument("--current-loop", action="store_true")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--engine", choices=("verilator", "amaranth"), default="verilator")
    parser.add_argument("--seed", type=int, default=1234)
    args = parser.parse_args(argv)
    print(json.dumps(digest(robot=args.robot, current_loop=args.current_loop,
                            steps=args.steps, engine=args.engine, seed=args.seed)))


if __name__ == "__main__":
    main()
