"""QEP gateware against the reference model of ``hdl.models.qep``.

Stimuli are sampled waveforms, one sample per clock cycle, driven before each edge; the
outputs read after each edge are compared with :func:`hdl.models.qep.simulate`
at every cycle, and with the ideal count of the clean encoder walk delayed by
:attr:`hdl.qep.QEP.latency`.
"""

import numpy as np
import pytest
from amaranth.back import verilog
from amaranth.sim import Simulator

from hdl.models import qep as model
from hdl.qep import QEP, GlitchFilter


FILTER_LENS = [1, 3, 8]
OUTPUTS = ("position", "dir", "count_en", "illegal", "illegal_count",
           "index_pos", "index_seen", "overflow")
INPUTS = ("a", "b", "z", "load", "load_value", "index_clear")

# Clock used for the simulations: the IC's system clock (its value only names the time axis).
CLK_FREQ = 50e6


def simulate_hdl(dut, stimulus, outputs=OUTPUTS):
    """Drive ``stimulus`` (name -> per-cycle array) and record ``outputs`` after each edge."""
    n = len(stimulus["a"])
    trace = {name: np.zeros(n, dtype=np.int64) for name in outputs}

    async def bench(ctx):
        driven = {}
        for k in range(n):
            for name, values in stimulus.items():
                value = int(values[k])
                if driven.get(name) != value:
                    ctx.set(getattr(dut, name), value)
                    driven[name] = value
            await ctx.tick()
            for name in outputs:
                trace[name][k] = ctx.get(getattr(dut, name))

    sim = Simulator(dut)
    sim.add_clock(1 / CLK_FREQ)
    sim.add_testbench(bench)
    sim.run()
    return trace


def reference(dut, stimulus):
    return model.simulate(stimulus["a"], stimulus["b"], stimulus["z"],
                          filter_len=dut.filter_len, width=dut.width,
                          load=stimulus.get("load"), load_value=stimulus.get("load_value"),
                          index_clear=stimulus.get("index_clear"))


def assert_matches_reference(dut, stimulus, trace):
    expected = reference(dut, stimulus)
    for name in OUTPUTS:
        got, want = trace[name], getattr(expected, name)
        bad = np.flatnonzero(got != want)
        assert bad.size == 0, (f"{name} differs from the reference at cycle {bad[0]}: "
                               f"{got[bad[0]]} != {want[bad[0]]}")
    return expected


def encoder_walk(rng, *, n_edges, min_dwell, max_dwell, counts_per_index, start=0):
    """A clean encoder waveform: random dwell per state, random direction reversals.

    Z is high while the walk is on a multiple of ``counts_per_index``. Returns the per-cycle
    arrays ``a``, ``b``, ``z`` (the walk starts and ends with ``min_dwell`` samples of rest).
    """
    a, b, z = [], [], []
    position, direction = start, 1

    def hold(cycles):
        state = model.GRAY_UP[position % len(model.GRAY_UP)]
        a.extend([state[0]] * cycles)
        b.extend([state[1]] * cycles)
        z.extend([int(position % counts_per_index == 0)] * cycles)

    hold(min_dwell)
    for _ in range(n_edges):
        if rng.random() < 0.2:
            direction = -direction
        position += direction
        hold(int(rng.integers(min_dwell, max_dwell + 1)))
    hold(min_dwell)
    return {"a": np.array(a), "b": np.array(b), "z": np.array(z)}


def add_glitches(rng, waveform, *, filter_len, tries):
    """Insert pulses shorter than the filter into the pins of ``waveform`` (in place).

    A pulse is only placed where its pin has been steady for ``filter_len`` samples (so the
    filter has settled on that level) and returns to the same level afterwards; it then
    must leave no trace at all. Returns the number of pulses placed.
    """
    placed = 0
    n = len(waveform["a"])
    for _ in range(tries):
        pin = waveform[("a", "b", "z")[rng.integers(3)]]
        length = int(rng.integers(1, filter_len))
        start = int(rng.integers(filter_len, n - length - 1))
        level = pin[start - 1]
        steady = pin[start - filter_len:start + length + 1]
        if np.all(steady == level):
            pin[start:start + length] = 1 - level
            placed += 1
    return placed


def ideal_position(dut, waveform):
    """Position the QEP should show after each edge for a glitch-free waveform."""
    decoded = model.decode_x4(waveform["a"], waveform["b"]).position
    delay = dut.latency - 1
    return np.concatenate([np.zeros(delay, dtype=np.int64), decoded])[:len(decoded)]


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_random_walk_with_short_glitches(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rng = np.random.default_rng(filter_len)
    counts_per_index = 4 * len(model.GRAY_UP)
    clean = encoder_walk(rng, n_edges=300, min_dwell=filter_len + 1,
                         max_dwell=filter_len + 8, counts_per_index=counts_per_index)
    noisy = {name: values.copy() for name, values in clean.items()}
    n = len(noisy["a"])
    noisy["index_clear"] = (rng.random(n) < 0.01).astype(int)
    if filter_len > 1:
        assert add_glitches(rng, noisy, filter_len=filter_len, tries=n // 4) > 0

    trace = simulate_hdl(dut, noisy)
    expected = assert_matches_reference(dut, noisy, trace)

    # The glitches were invisible: same outputs as the clean walk, whose count is the plain
    # x4 decode of the raw pins, `latency` cycles late.
    clean["index_clear"] = noisy["index_clear"]
    assert np.array_equal(reference(dut, clean).position, expected.position)
    assert np.array_equal(trace["position"], ideal_position(dut, clean))
    assert not trace["illegal"].any() and not trace["overflow"].any()

    # Z and the A/B edge onto the index state arrive in the same filtered sample, so the
    # latched position is always a multiple of the index spacing.
    assert trace["index_seen"].any()
    assert np.all(trace["index_pos"] % counts_per_index == 0)
    rises = np.flatnonzero(np.diff(trace["index_seen"]) == 1) + 1
    assert np.array_equal(trace["index_pos"][rises], trace["position"][rises])


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_random_walk_with_long_glitches(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rng = np.random.default_rng(50 + filter_len)
    # Rests long enough to hold a pulse of up to twice the filter with margins.
    clean = encoder_walk(rng, n_edges=150, min_dwell=filter_len + 1,
                         max_dwell=4 * filter_len + 8, counts_per_index=4 * len(model.GRAY_UP))
    noisy = {name: values.copy() for name, values in clean.items()}
    n = len(noisy["a"])
    # Pulses of filter_len samples or more are real level changes to the filter. An A or B
    # pulse is only placed while both channels rest, so it is two clean counts (out and
    # back) and never meets an edge of the other channel.
    ab_pulses = 0
    for _ in range(n // 8):
        name = ("a", "b", "z")[rng.integers(3)]
        length = int(rng.integers(filter_len, 2 * filter_len + 1))
        start = int(rng.integers(filter_len, n - length - filter_len))
        window = slice(start - filter_len, start + length + filter_len)
        quiet = ("z",) if name == "z" else ("a", "b")
        if all(np.all(noisy[p][window] == noisy[p][start]) for p in quiet):
            noisy[name][start:start + length] ^= 1
            ab_pulses += name != "z"
    assert ab_pulses > 0
    trace = simulate_hdl(dut, noisy)
    assert_matches_reference(dut, noisy, trace)
    clean_counts = np.count_nonzero(reference(dut, clean).count_en)
    assert np.count_nonzero(trace["count_en"]) == clean_counts + 2 * ab_pulses
    assert not trace["illegal"].any()


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_latency(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rest = dut.latency + 1
    # One up step: A rises while B is low.
    a = np.array([0] * rest + [1] * (2 * dut.latency))
    stimulus = {"a": a, "b": np.zeros_like(a), "z": np.zeros_like(a)}
    trace = simulate_hdl(dut, stimulus)
    # The pin is driven before edge `rest`; the count is read after `latency` edges.
    changed = rest + dut.latency - 1
    assert np.all(trace["position"][:changed] == 0)
    assert np.all(trace["position"][changed:] == 1)
    assert np.flatnonzero(trace["count_en"]).tolist() == [changed]
    assert trace["dir"][changed] == 1


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
@pytest.mark.parametrize("pin", ["a", "b", "z"])
def test_pulse_at_filter_length_is_accepted(filter_len, pin, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rest = dut.latency + 1
    pulses = {filter_len - 1: False, filter_len: True}
    samples = []
    for length in pulses:
        samples += [0] * rest + [1] * length
    samples += [0] * rest
    stimulus = {name: np.zeros(len(samples), dtype=int) for name in ("a", "b", "z")}
    stimulus[pin] = np.array(samples)
    trace = simulate_hdl(dut, stimulus)
    assert_matches_reference(dut, stimulus, trace)

    if pin == "z":
        assert trace["index_seen"][-1] == 1
        assert trace["index_pos"][-1] == 0
    else:
        # The accepted pulse counts one step and back: two counts, net zero.
        assert np.count_nonzero(trace["count_en"]) == 2
        assert set(trace["position"]) == {0, 1 if pin == "a" else -1}
        assert trace["position"][-1] == 0
    # The pulse one sample shorter (when there is one) left nothing.
    first_accepted = rest + (filter_len - 1) + rest
    quiet = trace["count_en"][:first_accepted] | trace["index_seen"][:first_accepted]
    assert not quiet.any()


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_illegal_transitions(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rng = np.random.default_rng(100 + filter_len)
    phases = len(model.GRAY_UP)
    dwell = filter_len + 1
    # A walk that now and then jumps diagonally across the Gray cycle (both channels at
    # once) and back: every jump is two illegal samples.
    path, jumps = [0], 0
    for _ in range(60):
        if rng.random() < 0.3:
            path += [path[-1] + phases // 2, path[-1]]
            jumps += 1
        else:
            path.append(path[-1] + int(rng.choice([-1, 1])))
    path.append(path[-1])
    states = [model.GRAY_UP[position % phases] for position in path for _ in range(dwell)]
    a, b = np.array(states).T
    walk = {"a": a, "b": b, "z": np.zeros_like(a)}
    trace = simulate_hdl(dut, walk)
    assert_matches_reference(dut, walk, trace)
    # Each jump is an illegal sample going out and another coming back.
    assert np.count_nonzero(trace["illegal"]) == 2 * jumps
    assert trace["illegal_count"][-1] == 2 * jumps
    for k in np.flatnonzero(trace["illegal"]):
        assert trace["position"][k] == trace["position"][k - 1]
        assert not trace["count_en"][k]
    assert np.array_equal(trace["position"], ideal_position(dut, walk))


def test_illegal_count_saturates():
    # With a one-sample filter, toggling both pins every cycle is an illegal transition
    # in every cycle.
    dut = QEP(filter_len=1, width=16)
    n = dut.illegal_count_max + 2 * dut.latency
    toggling = np.arange(n) % 2
    stimulus = {"a": toggling, "b": toggling, "z": np.zeros(n, dtype=int)}
    trace = simulate_hdl(dut, stimulus, outputs=("illegal_count", "position"))
    assert trace["illegal_count"][-1] == dut.illegal_count_max
    assert trace["illegal_count"][-dut.latency - 1] == dut.illegal_count_max
    assert not trace["position"].any()


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_load_and_random_controls(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=16, pipelined=pipelined)
    rng = np.random.default_rng(200 + filter_len)
    walk = encoder_walk(rng, n_edges=120, min_dwell=filter_len + 1,
                        max_dwell=filter_len + 6, counts_per_index=7)
    n = len(walk["a"])
    fmt = dut.position_format
    walk["load"] = (rng.random(n) < 0.02).astype(int)
    walk["load_value"] = rng.integers(fmt.min_raw // 2, fmt.max_raw // 2, n)
    walk["index_clear"] = (rng.random(n) < 0.05).astype(int)
    trace = simulate_hdl(dut, walk)
    assert_matches_reference(dut, walk, trace)
    loads = np.flatnonzero(walk["load"])
    assert np.array_equal(trace["position"][loads], walk["load_value"][loads])
    # Between loads the count moves exactly as the decoded waveform does.
    steps = np.diff(ideal_position(dut, walk))
    moved = np.diff(trace["position"])
    free = walk["load"][1:] == 0
    assert np.array_equal(moved[free], steps[free])


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_saturation_at_width_limits(filter_len, pipelined):
    dut = QEP(filter_len=filter_len, width=8, pipelined=pipelined)
    fmt = dut.position_format
    over, back = 3, 4
    dwell = filter_len + 1
    phases = len(model.GRAY_UP)
    # Walk up past the top limit, down past the bottom limit, then back up a little.
    steps = ([1] * (fmt.max_raw + over) + [-1] * (fmt.max_raw - fmt.min_raw + over)
             + [1] * back)
    path = np.concatenate([[0], np.cumsum(steps)])
    a, b = [], []
    for position in path:
        state = model.GRAY_UP[position % phases]
        a += [state[0]] * dwell
        b += [state[1]] * dwell
    a += [a[-1]] * dut.latency
    b += [b[-1]] * dut.latency
    stimulus = {"a": np.array(a), "b": np.array(b), "z": np.zeros(len(a), dtype=int)}
    trace = simulate_hdl(dut, stimulus)
    assert_matches_reference(dut, stimulus, trace)
    position = trace["position"]
    assert position.max() == fmt.max_raw and position.min() == fmt.min_raw
    # No wrap: the count never jumps by more than one.
    assert np.all(np.abs(np.diff(position)) <= 1)
    over_at = np.flatnonzero(trace["overflow"])
    assert len(over_at) == 2 * over
    assert set(position[over_at]) == {fmt.max_raw, fmt.min_raw}
    # After saturating low, coming back up counts from the limit.
    assert position[-1] == fmt.min_raw + back


@pytest.mark.parametrize("pipelined", [False, True])
@pytest.mark.parametrize("width", [2, 4])
def test_loads_at_and_beside_the_limits(width, pipelined):
    # Pipelined, the limit flags are kept apart from the position: a load onto a limit, or
    # onto its neighbour followed by a count, must saturate exactly as the model does.
    dut = QEP(filter_len=1, width=width, pipelined=pipelined)
    fmt = dut.position_format
    rng = np.random.default_rng(31 + width)
    walk = encoder_walk(rng, n_edges=400, min_dwell=2, max_dwell=4, counts_per_index=5)
    n = len(walk["a"])
    targets = [fmt.max_raw, fmt.min_raw, fmt.max_raw - 1, fmt.min_raw + 1, 0]
    walk["load"] = (rng.random(n) < 0.05).astype(int)
    walk["load_value"] = np.array(targets)[rng.integers(len(targets), size=n)]
    walk["index_clear"] = np.zeros(n, dtype=int)
    trace = simulate_hdl(dut, walk)
    expected = assert_matches_reference(dut, walk, trace)
    # The stimulus reaches both limits and overflows at each.
    over = np.flatnonzero(expected.overflow)
    assert {fmt.max_raw, fmt.min_raw} <= set(expected.position[over])


@pytest.mark.parametrize("kwargs, match", [
    ({"filter_len": 0}, r"filter_len .*\[1, 255\]"),
    ({"filter_len": 256}, r"filter_len .*\[1, 255\]"),
    ({"filter_len": 2.5}, r"filter_len .*\[1, 255\]"),
    ({"width": 1}, r"width .*\[2, 64\]"),
    ({"width": 65}, r"width .*\[2, 64\]"),
])
def test_bad_parameters(rejects, kwargs, match):
    rejects(lambda: QEP(**kwargs), match)


def test_glitch_filter_bad_length(rejects):
    rejects(lambda: GlitchFilter(length=0), r"filter_len .*\[1, 255\]")


@pytest.mark.parametrize("filter_len", FILTER_LENS)
def test_converts_to_verilog(filter_len):
    text = verilog.convert(QEP(filter_len=filter_len), name="qep")
    assert "module qep" in text


@pytest.mark.parametrize("length", [1, 2, 4, 5, 6, 7])
def test_glitch_filter_matches_model_either_side_of_the_shift_register_limit(length):
    # Lengths up to SHIFT_FILTER_MAX keep their samples, longer ones count them: both
    # must be the model's filter, on runs just shorter and just longer than the filter.
    from hdl.qep import SHIFT_FILTER_MAX
    assert 2 <= SHIFT_FILTER_MAX < 6
    rng = np.random.default_rng(400 + length)
    runs = rng.integers(1, 2 * length + 2, 400)
    x = np.concatenate([np.full(r, k % 2) for k, r in enumerate(runs)])
    dut = GlitchFilter(length=length)
    out, ahead = [], []

    async def bench(ctx):
        for v in x:
            ctx.set(dut.i, int(v))
            ahead.append(ctx.get(dut.o_next))
            await ctx.tick()
            out.append(ctx.get(dut.o))

    sim = Simulator(dut)
    sim.add_clock(1 / CLK_FREQ)
    sim.add_testbench(bench)
    sim.run()
    want = model.glitch_filter(x, length)
    assert np.array_equal(np.array(out), want)
    # o_next is the level o takes at the edge that follows.
    assert ahead == out
    assert len(set(np.flatnonzero(np.diff(want)))) > 20      # the output really moves
