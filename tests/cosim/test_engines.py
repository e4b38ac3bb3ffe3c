"""The co-simulation engines: Verilator and Amaranth bit-identical, PWM leg counts against the
PWM model, encoder edges at exact cycles against the QEP model, the build cache, waveforms
and the error paths.
"""

import re
import time

import numpy as np
import pytest

from cosim import toolchain
from cosim.engines import (ADC_BITS, ENGINES, LEG_STATES, PIN_BITS, READ_CYCLES,
                           WRITE_CYCLES, EngineError, EngineUnavailable, choose_engine,
                           edge_schedule)
from cosim.engines.amaranth import AmaranthEngine
from cosim.engines.verilator import VerilatorEngine
from cosim.engines.workload import quantum_cycles
from cosim.ik_run import random_poses
from hdl.models import qep as qep_model
from hdl.models.ik import encode_pose
from hdl.models.pwm import on_cycles
from hdl.loops import GAIN_FORMAT
from hdl.qep import SYNC_STAGES
from description.regmap import (AXIS_FAULTS, AXIS_MODES, GLOBAL_FAULTS, POSITION_FORMAT,
                                SPEED_REF_FORMAT)
from hdl.top import MotionIC


#: Registers compared after every quantum.
STATUS_REGISTERS = ("POSITION", "SPEED", "DUTY", "FAULT", "STATUS")
#: Speed-loop period of the small test IC, log2 cycles: short, so loops tick in a short run.
SMALL_SPEED_LOG2 = 10
HIGH, LOW, SHOOT_THROUGH = (LEG_STATES.index(s) for s in ("high", "low", "shoot_through"))
#: Pins (a | b << 1) of the Gray phases, in the up direction.
GRAY_PINS = np.array([a << PIN_BITS["a"] | b << PIN_BITS["b"] for a, b in qep_model.GRAY_UP])


def verilator_or_skip(ic, **options):
    try:
        return VerilatorEngine(ic, **options)
    except EngineUnavailable as error:
        pytest.skip(str(error))


@pytest.fixture(scope="session")
def small_ic():
    return MotionIC(2, speed_log2=SMALL_SPEED_LOG2)


@pytest.fixture(scope="session")
def verilator_engine(small_ic):
    with verilator_or_skip(small_ic) as engine:
        yield engine


@pytest.fixture(scope="session")
def amaranth_engine(small_ic):
    with AmaranthEngine(small_ic) as engine:
        yield engine


@pytest.fixture
def engines(verilator_engine, amaranth_engine):
    return {"verilator": verilator_engine, "amaranth": amaranth_engine}


@pytest.fixture(params=ENGINES)
def engine(request):
    """Each engine in turn, freshly reset."""
    engine = request.getfixturevalue(f"{request.param}_engine")
    engine.reset()
    return engine


def ctrl_word(regmap, **fields):
    """An axis CTRL value from field values, placed by the register's own field table."""
    layout = {name: lsb for name, lsb, _, _ in regmap.register("axis0.CTRL").fields}
    return sum(value << layout[name] for name, value in fields.items())


def quadrature_pins(phase, index_period):
    """Pins (a | b << 1 | z << 2) at Gray phases ``phase``; z high once per index_period."""
    z = (np.asarray(phase) % index_period == 0).astype(int) << PIN_BITS["z"]
    return GRAY_PINS[np.asarray(phase) % len(GRAY_PINS)] | z


# --- bit identity ------------------------------------------------------------------------
def op_cycles(op):
    return {"write": WRITE_CYCLES, "read": READ_CYCLES}.get(op[0]) or op[1]


def random_script(ic, rng, quanta):
    """Operations ("write", address, value) / ("run", cycles, edges) / ("read", address) of
    a random session: axes configured in random modes with random gains, commands changed
    now and then, encoders on a random quadrature walk (with glitches and illegal jumps)."""
    addr = ic.regmap.address
    quantum = quantum_cycles(ic.clk_freq)
    filter_len = ic.axes[0].qep.filter_len
    duty_fmt = ic.regmap.register("axis0.DUTY_CMD").fmt
    phase = np.zeros(ic.n_axes, dtype=int)
    # An index pulse once per mechanical turn of a toy encoder of a few Gray cycles.
    index_period = 4 * len(qep_model.GRAY_UP)
    ops = []

    def configure(n):
        mode = int(rng.choice(list(AXIS_MODES.values())))
        ops.extend([
            ("write", addr(f"axis{n}.KP_POS"), int(rng.integers(0, GAIN_FORMAT.max_raw + 1))),
            ("write", addr(f"axis{n}.KP_SPD"), int(rng.integers(0, GAIN_FORMAT.max_raw + 1))),
            ("write", addr(f"axis{n}.KI_SPD"), int(rng.integers(0, GAIN_FORMAT.max_raw + 1))),
            # Some duties beyond +/-duty_max, to be clipped.
            ("write", addr(f"axis{n}.DUTY_CMD"),
             int(rng.integers(duty_fmt.min_raw, duty_fmt.max_raw + 1))),
            ("write", addr(f"axis{n}.SPD_CMD"),
             int(rng.integers(SPEED_REF_FORMAT.min_raw, SPEED_REF_FORMAT.max_raw + 1))),
            ("write", addr(f"axis{n}.POS_CMD"), int(rng.integers(-quantum, quantum))),
            ("write", addr(f"axis{n}.TRIP_MASK"),
             int(rng.integers(0, 1 << (len(AXIS_FAULTS) - 1))) if rng.random() < 0.3 else 0),
            ("write", addr(f"axis{n}.CTRL"),
             ctrl_word(ic.regmap, enable=int(rng.random() < 0.9), mode=mode,
                       brake=int(rng.random() < 0.1))),
        ])

    for n in range(ic.n_axes):
        configure(n)
    for q in range(quanta):
        if rng.random() < 0.2:
            n = int(rng.integers(ic.n_axes))
            configure(n)
            ops.append(("write", addr(f"axis{n}.FAULT"), (1 << len(AXIS_FAULTS)) - 1))
        # Start and end of this quantum as the engine will count them: the script knows
        # the cycles every operation takes.
        start = sum(op_cycles(op) for op in ops)
        cycles, axes, pins = [], [], []
        for n in range(ic.n_axes):
            steps = int(rng.integers(0, quantum // filter_len))
            at = np.sort(rng.integers(start, start + quantum, size=steps))
            # Mostly single steps with a drift; now and then a jump of two (illegal).
            moves = rng.choice([-1, 1, 2], size=steps, p=[0.35, 0.6, 0.05])
            walk = phase[n] + np.cumsum(moves)
            if steps:
                phase[n] = walk[-1]
            cycles.append(at)
            axes.append(np.full(steps, n))
            pins.append(quadrature_pins(walk, index_period))
        order = np.argsort(np.concatenate(cycles), kind="stable")
        edges = edge_schedule(*(np.concatenate(x)[order] for x in (cycles, axes, pins)))
        ops.append(("run", quantum, edges))
        for n in range(ic.n_axes):
            ops.extend(("read", addr(f"axis{n}.{name}")) for name in STATUS_REGISTERS)
    ops.append(("read", addr("global.FAULT")))
    return ops


def play(engine, ops):
    """Results of every operation (None for writes), and the cycle at the end."""
    results = []
    for op in ops:
        if op[0] == "write":
            engine.write(op[1], op[2])
            results.append(None)
        elif op[0] == "read":
            results.append(engine.read(op[1]))
        else:
            results.append(engine.run(op[1], op[2]).tolist())
    return results, engine.cycle


def assert_same_results(ops, results):
    (first, a), (second, b) = results.items()
    for op, x, y in zip(ops, a, b):
        assert x == y, f"{op[:2]}: {first} gave {x}, {second} gave {y}"


@pytest.mark.parametrize("seed", [1, 2])
def test_engines_are_bit_identical(engines, small_ic, seed):
    ops = random_script(small_ic, np.random.default_rng(seed), quanta=24)
    results = {}
    for name, engine in engines.items():
        engine.reset()
        results[name], cycles = play(engine, ops)
        assert cycles == sum(op_cycles(op) for op in ops)
    # The Verilator engine keeps its cycle count in Python: the harness's agrees.
    fast = engines["verilator"]
    assert fast._lib.mic_cycle(fast._handle) == fast.cycle
    assert_same_results(ops, results)
    # The stimulus did exercise the IC: the encoders moved and the bridges switched.
    positions = [r for op, r in zip(ops, results["verilator"])
                 if op[0] == "read" and op[1] == small_ic.regmap.address("axis0.POSITION")]
    assert len(set(positions)) > 1
    counts = np.array([r for op, r in zip(ops, results["verilator"]) if op[0] == "run"])
    assert counts[..., HIGH].sum() > 0


def ik_session(ic, rng, requests):
    """Operations of a session with the IK unit: ``requests`` solutions of random poses and
    elbows, some applied to the axes, at random gaps (back to back, inside the latency, long
    after), a start while busy now and then, inputs rewritten while the unit is at rest,
    and reads of its registers while it works and after."""
    addr, regmap = ic.regmap.address, ic.regmap
    ik_bits = {name: lsb for name, lsb, _, _ in regmap.register("ik.CTRL").fields}
    names = ["X", "Y", "Z", "PITCH", "ROLL"]
    status = ["ik.STATUS", "ik.CYCLES", *(f"ik.COUNTS{i}" for i in range(ic.n_axes)),
              *(f"ik.JOINT{i}" for i in range(ic.n_axes)),
              *(f"axis{i}.POS_CMD" for i in range(ic.n_axes)), "global.FAULT"]
    ops = []
    for pose in random_poses(ic.robot, requests, seed=int(rng.integers(1 << 30))):
        ops += [("write", addr(f"ik.{name}"), raw)
                for name, raw in zip(names, encode_pose(ic.ik.plan, pose))]
        ctrl = (1 << ik_bits["start"] | int(rng.random() < 0.5) << ik_bits["elbow"]
                | int(rng.random() < 0.5) << ik_bits["apply"])
        ops.append(("write", addr("ik.CTRL"), ctrl))
        if rng.random() < 0.3:
            ops.append(("run", int(rng.integers(0, ic.ik.latency)), None))
            ops.append(("write", addr("ik.CTRL"), ctrl))      # while busy: a config error
        ops.append(("read", addr("ik.STATUS")))
        ops.append(("run", int(rng.choice([0, 5, ic.ik.latency, 3 * ic.ik.latency])), None))
        if rng.random() < 0.5:      # new inputs without a start
            ops.append(("write", addr("ik.X"), int(rng.integers(-1 << 20, 1 << 20))))
        ops += [("read", addr(name)) for name in status]
    return ops


def test_rvm1_engines_are_bit_identical():
    """The 5-axis RV-M1 IC with its IK unit: a session of IK solutions, some applied to the
    axes, then a short random session. The Verilator engine runs the unit as a model of its
    own that sleeps at rest; the Amaranth engine simulates the IC whole."""
    ic = MotionIC(robot="rvm1")
    rng = np.random.default_rng(3)
    ops = ik_session(ic, rng, requests=8)
    ops += random_script(ic, np.random.default_rng(4), quanta=4)
    with verilator_or_skip(ic) as fast, AmaranthEngine(ic) as slow:
        results = {"verilator": play(fast, ops)[0], "amaranth": play(slow, ops)[0]}
        ik_edges = fast.ik_edges
    assert_same_results(ops, results)
    addr = ic.regmap.address
    fields = [name for name, *_ in ic.regmap.register("ik.STATUS").fields]
    reads = [r for op, r in zip(ops, results["verilator"]) if op == ("read", addr("ik.STATUS"))]
    assert any(r & 1 << fields.index("busy") for r in reads)      # read while working
    assert any(r & 1 << fields.index("valid") for r in reads)     # and with a result
    # The unit slept through most of the session, and was woken for every request.
    cycles = sum(op_cycles(op) for op in ops)
    assert 8 * ic.ik.latency < ik_edges < cycles / 2


def test_sleeping_ik_unit_equals_the_whole_ic():
    """The IK unit as a model of its own against the IC compiled whole, both by Verilator:
    a long session of IK requests between random quanta of axis work."""
    ic = MotionIC(robot="rvm1")
    rng = np.random.default_rng(11)
    ops = []
    for _ in range(6):
        ops += ik_session(ic, rng, requests=25)
        ops += random_script(ic, rng, quanta=3)
    with verilator_or_skip(ic) as split, verilator_or_skip(ic, split_ik=False) as whole:
        results = {"split": play(split, ops)[0], "whole": play(whole, ops)[0]}
        assert whole.ik_edges is None and split.ik_edges < split.cycle / 2
    assert_same_results(ops, results)


@pytest.mark.parametrize("current_loop,split_controls,clk_freq",
                         [(False, True, 50e6), (True, True, 50e6), (False, False, 50e6),
                          (False, True, 100e6)])
def test_sleeping_servo_engine_equals_the_whole_ic(current_loop, split_controls, clk_freq):
    """The shared servo's datapaths as a model of their own (with the IK unit's), with the
    axes' logic around them (``split_controls``, the default) or alone, against the IC with
    them inside, both by Verilator: random sessions with fast loop ticks, in every mode,
    with IK requests between them; at 50 MHz (serial loops) and 100 MHz (pipelined), the
    current loop with the default split. The engine slept through most of the cycles and
    was woken at every tick."""
    ic = MotionIC(robot="rvm1", speed_log2=SMALL_SPEED_LOG2, current_loop=current_loop,
                  clk_freq=clk_freq)
    rng = np.random.default_rng(13 + current_loop)
    ops = []
    for _ in range(3):
        ops += random_script(ic, rng, quanta=12)
        ops += ik_session(ic, rng, requests=2)
    with verilator_or_skip(ic, split_controls=split_controls) as split, \
            verilator_or_skip(ic, split_engine=False) as whole:
        results = {"split": play(split, ops)[0], "whole": play(whole, ops)[0]}
        assert whole.engine_edges is None
        edges, cycles = split.engine_edges, split.cycle
    assert_same_results(ops, results)
    ticks = cycles >> SMALL_SPEED_LOG2
    assert ticks > 10
    assert ticks * ic.loop_engines["spd"].worst_latency < edges < cycles / 2


def test_sleeping_qeps_equal_the_whole_ic():
    """The axes' QEPs as a model of their own (with the IK unit's and the servo engine's)
    against the IC with them inside, both by Verilator: random sessions of encoder walks
    with glitches and illegal jumps, position presets and index clears between quanta, and
    IK requests. The QEPs slept through most of the cycles and were woken at every edge."""
    ic = MotionIC(robot="rvm1", speed_log2=SMALL_SPEED_LOG2)
    rng = np.random.default_rng(17)
    addr = ic.regmap.address
    qep_reads = [addr(f"axis{n}.{name}") for n in range(ic.n_axes)
                 for name in ("INDEX_POS", "ILLEGAL_COUNT", "STATUS")]
    ops = []
    for _ in range(3):
        # The script's edges are timed from its own start: moved to where it starts here.
        offset = sum(op_cycles(op) for op in ops)
        for op in random_script(ic, rng, quanta=12):
            if op[0] == "run" and op[2] is not None:
                edges = op[2].copy()
                edges["cycle"] += offset
                op = ("run", op[1], edges)
            ops.append(op)
            if op[0] == "run":
                n = int(rng.integers(ic.n_axes))
                if rng.random() < 0.3:
                    ops.append(("write", addr(f"axis{n}.POS_LOAD"),
                                int(rng.integers(-(1 << 31), 1 << 31))))
                if rng.random() < 0.3:
                    ops.append(("write", addr(f"axis{n}.CTRL"),
                                ctrl_word(ic.regmap, enable=1, mode=AXIS_MODES["duty"],
                                          index_clear=1)))
                ops.extend(("read", address) for address in qep_reads)
        ops += ik_session(ic, rng, requests=2)
    with verilator_or_skip(ic) as split, verilator_or_skip(ic, split_qep=False) as whole:
        results = {"split": play(split, ops)[0], "whole": play(whole, ops)[0]}
        assert whole.qep_edges is None
        edges, cycles = split.qep_edges, split.cycle
    assert_same_results(ops, results)
    # A closed engine's counts are an error, not a read through the freed model.
    for name in ("qep_edges", "engine_edges", "ik_edges"):
        with pytest.raises(EngineError, match="closed"):
            getattr(split, name)
    # Every cycle an edge comes in wakes the QEPs (for the synchronisers' and the filters'
    # cycles after it too), and they slept through the IK sessions and the quiet quanta.
    edge_cycles = {int(c) for op in ops if op[0] == "run" and op[2] is not None
                   for c in op[2]["cycle"]}
    assert len(edge_cycles) > 1000
    assert len(edge_cycles) < edges < 0.9 * cycles
    # The presets and the index clears took effect: positions far from the walks were read.
    positions = {addr(f"axis{n}.POSITION") for n in range(ic.n_axes)}
    assert any(abs(signed_word(r)) > 1 << 20 for op, r in zip(ops, results["split"])
               if op[0] == "read" and op[1] in positions)


def signed_word(word):
    """A 32-bit register word as a signed integer."""
    return word - (1 << 32) if word >> 31 else word


def current_loop_session(ic, rng):
    """Reads and counts of a session in which every axis runs the current loop on random
    current samples, one sample per quantum, on both engines."""
    addr = ic.regmap.address
    quantum = quantum_cycles(ic.clk_freq)
    period = ic.axes[0].pwm.period
    gain = GAIN_FORMAT.quantize("gain", 1.0)
    limit = 1 << (ADC_BITS - 1)
    setup = [("KP_SPD", gain), ("KI_SPD", gain), ("KP_CUR", gain), ("KI_CUR", gain),
             ("SPD_CMD", SPEED_REF_FORMAT.max_raw // 4),
             ("CTRL", ctrl_word(ic.regmap, enable=1, mode=AXIS_MODES["speed"]))]
    currents = rng.integers(-limit, limit, size=(2 * period // quantum, ic.n_axes))
    results = {}
    with verilator_or_skip(ic) as fast, AmaranthEngine(ic) as slow:
        for engine in (fast, slow):
            for n in range(ic.n_axes):
                for name, value in setup:
                    engine.write(addr(f"axis{n}.{name}"), value)
            out = []
            for sample in currents:
                engine.set_currents(sample)
                out.append(engine.run(quantum).tolist())
                out.append([[engine.read_signed(addr(f"axis{n}.{name}"))
                             for name in ("CURRENT", "CUR_REF", "DUTY")]
                            for n in range(ic.n_axes)])
            results[engine.name] = out
    return results, currents


def test_current_loop_engines_are_bit_identical():
    """set_currents reaches the current loop the same way in both engines."""
    ic = MotionIC(1, current_loop=True, speed_log2=SMALL_SPEED_LOG2)
    results, currents = current_loop_session(ic, np.random.default_rng(5))
    assert results["verilator"] == results["amaranth"]
    sampled = {reads[0][0] for reads in results["verilator"][1::2]}
    assert sampled <= {0, *currents[:, 0].tolist()}
    assert len(sampled) > 1


@pytest.mark.slow
def test_wide_current_port_engines_are_bit_identical():
    """Six axes: the current port is wider than 64 bits (an array of words in the model)."""
    ic = MotionIC(6, current_loop=True, speed_log2=SMALL_SPEED_LOG2)
    assert len(ic.current) > 64
    results, currents = current_loop_session(ic, np.random.default_rng(6))
    assert results["verilator"] == results["amaranth"]
    # All axes sample at one carrier bottom: the CURRENT of every axis is that axis's value
    # of one and the same set_currents call, so no bits of the packing crossed axes.
    last = [reads[0] for reads in results["verilator"][-1]]
    assert last in currents.tolist()


# --- PWM counts against the model ----------------------------------------------------------
def pwm_duties(pwm):
    """Duties of every kind, per axis pair: zero, swallowed by the dead band, ordinary of
    both signs, full scale, clipped."""
    P, dead = pwm.half_period, pwm.dead_time
    return [(0, dead // 2), (P // 3, -P // 2), (P, -(P + dead))]


@pytest.mark.parametrize("case", range(3))
def test_pwm_leg_counts_follow_the_model(engine, small_ic, case):
    pwm = small_ic.axes[0].pwm
    duties = pwm_duties(pwm)[case]
    addr = small_ic.regmap.address
    for n, duty in enumerate(duties):
        engine.write(addr(f"axis{n}.DUTY_CMD"), duty)
        engine.write(addr(f"axis{n}.CTRL"),
                     ctrl_word(small_ic.regmap, enable=1, mode=AXIS_MODES["duty"]))
    # The duty is latched at the next carrier bottom and steady from the period after.
    engine.run(2 * pwm.latency)
    periods = 2
    counts = engine.run(periods * pwm.period)
    for n, duty in enumerate(duties):
        on = on_cycles(duty, half_period=pwm.half_period, dead_time=pwm.dead_time)
        for leg, (high, low) in enumerate([(on.a_hi, on.a_lo), (on.b_hi, on.b_lo)]):
            assert counts[n, leg, HIGH] == periods * high, (n, leg, duty)
            assert counts[n, leg, LOW] == periods * low, (n, leg, duty)
            assert counts[n, leg, SHOOT_THROUGH] == 0
    assert (counts.sum(axis=-1) == periods * pwm.period).all()


def test_counts_include_bus_cycles(engine, small_ic):
    addr = small_ic.regmap.address
    engine.run(1)
    engine.write(addr("axis0.DUTY_CMD"), 0)
    engine.read(addr("axis0.DUTY"))
    counts = engine.run(0)
    assert (counts.sum(axis=-1) == WRITE_CYCLES + READ_CYCLES).all()


# --- encoder edges at exact cycles ----------------------------------------------------------
def model_positions(changes, cycles, qep):
    """The QEP model's position after each edge, for pins set to ``pins`` from ``cycle`` on
    for each ``(cycle, pins)`` of ``changes``, over ``cycles`` cycles from reset."""
    pins = np.zeros(cycles, dtype=int)
    for cycle, level in changes:
        pins[cycle:] = level
    return qep_model.simulate(*(pins >> PIN_BITS[pin] & 1 for pin in "abz"),
                              filter_len=qep.filter_len, width=POSITION_FORMAT.width).position


def test_edges_move_position_at_the_cycle_the_qep_model_says(engine, small_ic):
    """Steps up on axis 0 and down on axis 1 at the same cycles (one of them scheduled in
    the past, so applied at once); POSITION is read every other cycle around each edge and
    must equal the QEP model's value for that cycle, and end at exactly +/- the steps."""
    qep = small_ic.axes[0].qep
    addr = small_ic.regmap.address
    # An edge shows SYNC_STAGES + filter_len + 1 cycles later; as many reads of each axis
    # (two cycles each, alternating) span four times that.
    reads = SYNC_STAGES + qep.filter_len + 1
    steps = 2 * len(GRAY_PINS)
    # Offsets of each edge from the cycle at which its run starts; -1 is in the past.
    offsets = [0, 1, 2, 3, -1, 5, 0, 2]
    waveform = {0: [], 1: []}
    seen = {0: [], 1: []}
    direction = {0: +1, 1: -1}
    for k in range(steps):
        start = engine.cycle
        at = start + offsets[k % len(offsets)]
        applied = max(at, start)
        pins = [int(GRAY_PINS[(direction[n] * (k + 1)) % len(GRAY_PINS)]) for n in (0, 1)]
        engine.run(applied - start + 1, edge_schedule([at, at], [0, 1], pins))
        for n in (0, 1):
            waveform[n].append((applied, pins[n]))
        for _ in range(reads):
            for n in (0, 1):
                cycle = engine.cycle
                seen[n].append((cycle, engine.read_signed(addr(f"axis{n}.POSITION"))))
    for n in (0, 1):
        model = model_positions(waveform[n], engine.cycle, qep)
        # A read issued in cycle c returns the value during c+1: the model's after edge c.
        expected = [(c, int(model[c])) for c, _ in seen[n]]
        assert seen[n] == expected
        assert seen[n][-1][1] == direction[n] * steps
    status = engine.read(addr("axis0.STATUS")), engine.read(addr("axis1.STATUS"))
    dir_bit = [name for name, *_ in small_ic.regmap.register("axis0.STATUS").fields].index("dir")
    assert [(s >> dir_bit) & 1 for s in status] == [1, 0]


def test_past_edges_of_an_empty_run_hold_from_the_next_cycle(engine, small_ic):
    qep = small_ic.axes[0].qep
    address = small_ic.regmap.address("axis0.POSITION")
    engine.run(qep.filter_len)
    now = engine.cycle
    engine.run(0, edge_schedule([now - 1], [0], [GRAY_PINS[1]]))
    seen = []
    for _ in range(SYNC_STAGES + qep.filter_len + 1):
        cycle = engine.cycle
        seen.append((cycle, engine.read_signed(address)))
    model = model_positions([(now, GRAY_PINS[1])], engine.cycle, qep)
    assert seen == [(c, int(model[c])) for c, _ in seen]
    assert seen[-1][1] == 1


#: Models of one IC in one process: the first closed after the second, a third after both.
_THREE_MODELS = """
import sys
from cosim.engines.verilator import VerilatorEngine
from hdl.top import MotionIC
ic = MotionIC(2, speed_log2=int(sys.argv[1]))
first = VerilatorEngine(ic); first.run(100)
second = VerilatorEngine(ic); second.run(100)
second.close()
first.close()
third = VerilatorEngine(ic); third.run(100)
third.close()
print("closed")
"""


def test_models_in_one_process_close_in_any_order(small_ic):
    """A closed loop builds its own model beside a benchmark's: each model's scopes are
    erased from its own context when it is destroyed (a destroyed context once left the
    next close waiting on its mutex for ever)."""
    import subprocess
    import sys

    verilator_or_skip(small_ic).close()        # built (or from the cache) before the timeout
    result = subprocess.run([sys.executable, "-c", _THREE_MODELS, str(SMALL_SPEED_LOG2)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "closed"



# --- cache and waveforms --------------------------------------------------------------------
def test_second_construction_loads_the_cached_build(small_ic, tmp_path, capfd):
    start = time.perf_counter()
    first = verilator_or_skip(small_ic, cache_dir=tmp_path)
    build_time = time.perf_counter() - start
    assert "building Verilator model" in capfd.readouterr().err
    start = time.perf_counter()
    second = VerilatorEngine(small_ic, cache_dir=tmp_path)
    load_time = time.perf_counter() - start
    assert "building" not in capfd.readouterr().err
    assert second.library == first.library
    assert [p.name for p in (tmp_path / "verilator").iterdir()] == [first.library.parent.name]
    assert load_time < build_time / 4
    first.close()
    second.close()


def vcd_changes(path, signal, width):
    """Value changes of ``signal`` (a ``width``-bit var) after the VCD's definitions."""
    text = path.read_text()
    header, _, body = text.partition("$enddefinitions")
    ids = {m.group(2) for m in re.finditer(rf"\$var\s+\S+\s+(\d+)\s+(\S+)\s+{signal}\b",
                                           header) if int(m.group(1)) == width}
    return [line.split()[0] for line in body.splitlines()
            if line.startswith("b") and line.split()[-1] in ids]


@pytest.mark.parametrize("name", ENGINES)
def test_vcd_window_holds_the_gates(small_ic, tmp_path, name):
    engine = (AmaranthEngine(small_ic, vcd=True) if name == "amaranth"
              else verilator_or_skip(small_ic, vcd=True))
    pwm = small_ic.axes[0].pwm
    addr = small_ic.regmap.address
    engine.write(addr("axis0.DUTY_CMD"), pwm.duty_max // 2)
    engine.write(addr("axis0.CTRL"), ctrl_word(small_ic.regmap, enable=1,
                                               mode=AXIS_MODES["duty"]))
    engine.run(pwm.period)
    path = tmp_path / f"{name}.vcd"
    with engine.vcd(path):
        engine.run(pwm.period)
    engine.close()
    changes = vcd_changes(path, "gates", len(small_ic.gates))
    assert len(set(changes)) > 1


def test_vcd_window_is_stamped_in_the_shared_time_base(small_ic, tmp_path):
    """A window's file starts when it was opened and ends when it was closed, at the times
    :meth:`~cosim.engines.base.Engine.waveform_time` gives (the initial values included)."""
    from vcdvcd import VCDVCD

    path = tmp_path / "window.vcd"
    with AmaranthEngine(small_ic) as engine:
        engine.run(100)
        engine.reset()
        engine.run(30)
        start = engine.cycle
        with engine.vcd(path):
            engine.run(50)
        stop = engine.cycle
    vcd = VCDVCD(str(path))
    scale, period = float(vcd.timescale["factor"]), 1 / small_ic.clk_freq
    assert engine.waveform_time(start) <= vcd.begintime * scale < engine.waveform_time(start) + period
    assert engine.waveform_time(stop) - period < vcd.endtime * scale <= engine.waveform_time(stop) + period


def test_vcd_of_the_whole_run(small_ic, tmp_path):
    path = tmp_path / "whole.vcd"
    with AmaranthEngine(small_ic, vcd=path) as engine:
        engine.run(small_ic.axes[0].pwm.dead_time)
        with pytest.raises(EngineError, match="still open"):
            with engine.vcd(tmp_path / "window.vcd"):
                pass
    assert "gates" in path.read_text()


# --- engine choice and errors ----------------------------------------------------------------
def test_choose_engine(monkeypatch):
    assert choose_engine("amaranth") is AmaranthEngine
    with pytest.raises(ValueError, match="engine must be one of .* not 'icarus'"):
        choose_engine("icarus")
    monkeypatch.setattr(toolchain, "cxx", lambda: toolchain.Tool("c++", None, "no compiler"))
    with pytest.warns(RuntimeWarning, match="no compiler.*Amaranth"):
        assert choose_engine() is AmaranthEngine
    with pytest.raises(EngineUnavailable, match="needs c\\+\\+: no compiler"):
        choose_engine("verilator")


def test_errors_name_the_input(engine, small_ic):
    """Both engines refuse bad input with the same words, before simulating anything (the
    Verilator harness checks an edge schedule in C, the Amaranth engine in Python)."""
    size = small_ic.regmap.size
    with pytest.raises(ValueError, match="address must be a word-aligned .* not 2"):
        engine.read(2)
    with pytest.raises(ValueError, match=f"address must be .* not {size}"):
        engine.write(size, 0)
    with pytest.raises(ValueError, match="value must be an integer in .* not 4294967296"):
        engine.write(0, 1 << 32)
    with pytest.raises(ValueError, match="cycles must be an integer >= 0, not -1"):
        engine.run(-1)
    with pytest.raises(ValueError, match="sorted by cycle: edge 1 \\(cycle 3\\) follows cycle 5"):
        engine.run(10, edge_schedule([5, 3], [0, 0], [1, 3]))
    with pytest.raises(ValueError, match="cycle 10 is not before the end of this run"):
        engine.run(10, edge_schedule([10], [0], [1]))
    with pytest.raises(ValueError, match="axis must be in \\[0, 2\\), not 2"):
        engine.run(10, edge_schedule([1], [2], [1]))
    with pytest.raises(ValueError, match="pins must be in \\[0, 8\\) .*not 8"):
        engine.run(10, edge_schedule([1], [0], [8]))
    with pytest.raises(EngineError, match="without the current loop"):
        engine.set_currents([0, 0])
    assert engine.cycle == 0


def test_vcd_needs_the_traced_build(verilator_engine, tmp_path):
    with pytest.raises(EngineError, match="built without waveforms; construct it with vcd"):
        with verilator_engine.vcd(tmp_path / "never.vcd"):
            pass


def test_set_currents_checks_its_input():
    with AmaranthEngine(MotionIC(1, current_loop=True)) as engine:
        limit = 1 << (ADC_BITS - 1)
        with pytest.raises(ValueError, match=f"1 integers in \\[-{limit}, {limit - 1}\\]"):
            engine.set_currents([limit])
    with pytest.raises(EngineError, match="closed"):
        engine.run(1)


OFF = LEG_STATES.index("off")
WATCHDOG = 1 << [name for name, _ in GLOBAL_FAULTS].index("watchdog")


def _braking(engine, ic):
    """Both axes enabled and braking: every leg's low side on, steadily."""
    for n in range(ic.n_axes):
        engine.write(ic.regmap.address(f"axis{n}.CTRL"), ctrl_word(ic.regmap, enable=1, brake=1))
    engine.run(2 * ic.axes[0].pwm.dead_time)


def _cycles_to_off(engine, ic, limit):
    """Cycles run, one at a time, until every leg is off (the cycle that shows it counted),
    from the end of the last bus access."""
    engine.run(0)                       # the bus cycles before count in no step below
    for k in range(1, limit + 1):
        counts = engine.run(1)
        if (counts[..., OFF] == 1).all():
            return k
        assert (counts[..., LOW] == 1).all(), k
    raise AssertionError(f"the bridges stayed on for {limit} cycles")


@pytest.mark.parametrize("time", [1, 2, 37, 3000])
def test_watchdog_turns_every_bridge_off_its_time_after_the_last_command(engines, small_ic,
                                                                         time):
    addr = small_ic.regmap.address
    off = {}
    for name, engine in engines.items():
        engine.reset()
        _braking(engine, small_ic)
        engine.write(addr("global.WDOG_TIME"), time)        # arms and restarts it
        # A command write restarts it: the count runs from the last one.
        engine.run(time // 2)
        engine.write(addr("axis1.POS_CMD"), 5)
        off[name] = _cycles_to_off(engine, small_ic, time + 10)
        assert engine.read(addr("global.FAULT")) & WATCHDOG
        status = [engine.read(addr(f"axis{n}.STATUS")) & 1 for n in range(small_ic.n_axes)]
        assert status == [0] * small_ic.n_axes               # not running
    # Bit-identical, and the time it documents. Counted from the write's bus cycle: the
    # strobe is the first cycle after it, the fault is set T + 1 cycles after the strobe and
    # the gates are off one cycle later, T + 2 after the strobe.
    assert off["verilator"] == off["amaranth"] == 1 + time + 2, off


def test_watchdog_fed_by_commands_never_bites_and_a_clear_re_arms_it(engines, small_ic):
    addr = small_ic.regmap.address
    time = 200
    for name, engine in engines.items():
        engine.reset()
        _braking(engine, small_ic)
        engine.write(addr("global.WDOG_TIME"), time)
        for k in range(20):                                  # commands every 150 cycles
            counts = engine.run(150)
            # Every cycle since the last run (the bus cycles too) with the low sides on.
            assert (counts[..., LOW] == counts.sum(axis=-1)).all(), (name, k)
            assert (counts.sum(axis=-1) >= 150).all()
            engine.write(addr(f"axis{k % 2}.{('CTRL', 'POS_CMD', 'SPD_CMD', 'DUTY_CMD')[k % 4]}"),
                         ctrl_word(small_ic.regmap, enable=1, brake=1) if k % 4 == 0 else 0)
        assert engine.read(addr("global.FAULT")) & WATCHDOG == 0
        # Starved: it bites, and the axes stay off, CTRL enabled or not, until cleared.
        engine.run(time + 5)
        assert engine.read(addr("global.FAULT")) & WATCHDOG
        counts = engine.run(1000)
        assert (counts[..., OFF] == counts.sum(axis=-1)).all()
        # Clearing the fault restarts it: the bridges come back (after their dead band)
        # and it bites again a full time later.
        engine.write(addr("global.FAULT"), WATCHDOG)
        counts = engine.run(time - 20)
        assert (counts[..., LOW] > 0).all()
        assert engine.read(addr("global.FAULT")) & WATCHDOG == 0
        engine.run(30)
        assert engine.read(addr("global.FAULT")) & WATCHDOG


def test_watchdog_time_beyond_its_format_saturates_and_flags(engines, small_ic):
    addr = small_ic.regmap.address
    cfg = 1 << [name for name, _ in GLOBAL_FAULTS].index("cfg")
    for engine in engines.values():
        engine.reset()
        engine.write(addr("global.WDOG_TIME"), 1 << 24)
        assert engine.read(addr("global.WDOG_TIME")) == (1 << 24) - 1
        assert engine.read(addr("global.FAULT")) & cfg
