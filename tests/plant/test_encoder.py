"""Must-show 4: encoder edges of a random motor-angle trajectory decode, with a Python x4
decoder, to floor(angle * counts / 2 pi) at every edge time."""

import math

import numpy as np
import pytest

from description.robot import load_robot
from plant.encoder import (CHANNEL_A, CHANNEL_B, CHANNEL_Z, Encoder, EncoderConfigError,
                           EncoderNoise)

RESOLUTIONS = sorted({j.encoder_counts_per_rev for j in load_robot("rvm1").joints})
QUANTUM_S = 10e-6
DURATION_S = 0.02


class X4Decoder:
    """Quadrature decoder: +1 / -1 per valid A/B transition (Gray code), Z latched."""

    _STEP = {(0, 1): +1, (1, 3): +1, (3, 2): +1, (2, 0): +1,
             (1, 0): -1, (3, 1): -1, (2, 3): -1, (0, 2): -1}

    def __init__(self, count, a, b, z):
        self.count, self.a, self.b, self.z = count, a, b, z

    def apply(self, channel, level):
        if channel == CHANNEL_Z:
            self.z = level
            return
        old = self.a | self.b << 1
        if channel == CHANNEL_A:
            self.a = level
        else:
            self.b = level
        self.count += self._STEP[(old, self.a | self.b << 1)]


def _random_trajectory(seed, peak_speed):
    """Motor angle at the quantum boundaries: random sines, with reversals."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(DURATION_S / QUANTUM_S) + 1) * QUANTUM_S
    theta = rng.uniform(-10, 10)
    for _ in range(4):
        freq = rng.uniform(20, 300)
        theta = theta + peak_speed / (2 * math.pi * freq) * rng.uniform(-1, 1) \
            * np.sin(2 * math.pi * freq * t + rng.uniform(0, 2 * math.pi))
    return t, theta


@pytest.mark.parametrize("counts_per_rev", RESOLUTIONS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_edges_decode_to_the_floor_of_the_angle(counts_per_rev, seed):
    encoder = Encoder(counts_per_rev)
    motor = load_robot("rvm1").joints[0].motor
    peak_speed = motor.nominal_voltage / motor.back_emf_constant     # no-load speed, rad/s
    t, theta = _random_trajectory(seed, peak_speed)
    scale = counts_per_rev / (2 * math.pi)

    first = encoder.count(theta[0])
    decoder = X4Decoder(first, *encoder.signals(first))
    checked = 0
    for k in range(t.size - 1):
        edges = encoder.edges(theta[k], theta[k + 1], t[k], t[k + 1])
        assert edges.start[:2] == (decoder.a, decoder.b)
        assert np.all(np.diff(edges.times) >= 0)
        assert np.all((edges.times >= t[k]) & (edges.times <= t[k + 1]))
        bounds = np.append(edges.times, t[k + 1])
        for j, (channel, level) in enumerate(zip(edges.channels, edges.levels)):
            decoder.apply(channel, level)
            if bounds[j + 1] == bounds[j]:
                continue                       # a Z edge at the same time as A or B
            # Between this edge and the next the count is constant: check at the middle.
            mid = 0.5 * (bounds[j] + bounds[j + 1])
            angle = np.interp(mid, t[k:k + 2], theta[k:k + 2])
            assert decoder.count == math.floor(angle * scale)
            assert decoder.z == int(decoder.count % counts_per_rev == 0)
            checked += 1
        assert decoder.count == encoder.count(theta[k + 1])
    assert checked > 100        # the trajectory really moved through many counts


def test_index_marks_one_count_per_revolution():
    encoder = Encoder(RESOLUTIONS[0])
    step = 2 * math.pi / encoder.counts_per_rev
    edges = encoder.edges(-1.5 * step, 2 * math.pi + 1.5 * step, 0.0, 1.0)
    z_times = edges.times[edges.channels == CHANNEL_Z]
    z_levels = edges.levels[edges.channels == CHANNEL_Z]
    # high entering count 0, low entering count 1, high again entering count cpr
    assert list(z_levels) == [1, 0, 1, 0]
    expected_angles = np.array([0, step, 2 * math.pi, 2 * math.pi + step])
    span = 2 * math.pi + 3 * step
    np.testing.assert_allclose(z_times, (expected_angles + 1.5 * step) / span, rtol=1e-12)


def test_glitches_come_in_pairs_on_a_standing_shaft():
    """A glitch toggles A or B and toggles it back; the number of glitches is Poisson."""
    glitch_rate, width = 2e5, 0.2e-6
    noisy = Encoder(RESOLUTIONS[-1], noise=EncoderNoise(glitch_rate=glitch_rate,
                                                        glitch_width=width, seed=5))
    theta = 1.234
    total = 0
    for k in range(round(DURATION_S / QUANTUM_S)):
        edges = noisy.edges(theta, theta, k * QUANTUM_S, (k + 1) * QUANTUM_S)
        assert set(edges.channels) <= {CHANNEL_A, CHANNEL_B}
        for channel in (CHANNEL_A, CHANNEL_B):
            levels = edges.levels[edges.channels == channel]
            assert levels.size % 2 == 0
            assert levels.size == 0 or levels[-1] == edges.start[channel]
        total += edges.size // 2
    expected = glitch_rate * DURATION_S
    assert abs(total - expected) < 5 * math.sqrt(expected)    # Poisson, 5 sigma


def test_an_isolated_glitch_counts_one_step_and_back():
    encoder = Encoder(RESOLUTIONS[0], noise=EncoderNoise(glitch_rate=1.0, glitch_width=1e-3,
                                                         seed=0))
    count = encoder.count(0.5)
    for k in range(1000):                       # until the one-per-second glitch shows up
        edges = encoder.edges(0.5, 0.5, k * 0.01, (k + 1) * 0.01)
        if edges.size:
            break
    assert edges.size == 2 and edges.channels[0] == edges.channels[1]
    assert edges.times[1] - edges.times[0] == pytest.approx(1e-3, rel=1e-9)
    decoder = X4Decoder(count, *edges.start)
    decoder.apply(edges.channels[0], edges.levels[0])
    assert abs(decoder.count - count) == 1
    decoder.apply(edges.channels[1], edges.levels[1])
    assert decoder.count == count


def test_jitter_moves_edges_within_the_interval():
    jitter = 50e-9
    noisy = Encoder(RESOLUTIONS[0], noise=EncoderNoise(edge_jitter=jitter, seed=1))
    clean = Encoder(RESOLUTIONS[0])
    a, b = noisy.edges(0.0, 1.0, 0.0, 1e-3), clean.edges(0.0, 1.0, 0.0, 1e-3)
    shift = a.times - b.times
    assert a.size == b.size
    assert 0 < np.std(shift) < 3 * jitter
    assert np.all((a.times >= 0) & (a.times <= 1e-3))


@pytest.mark.parametrize("noise", [None, EncoderNoise(edge_jitter=50e-9, glitch_rate=2e3,
                                                    glitch_width=1e-6, seed=3)])
def test_edge_lists_are_the_edges(noise):
    t, theta = _random_trajectory(4, peak_speed=2e3)
    arrays, lists = Encoder(RESOLUTIONS[0], noise=noise), Encoder(RESOLUTIONS[0], noise=noise)
    for k in range(len(t) - 1):
        edges = arrays.edges(theta[k], theta[k + 1], t[k], t[k + 1])
        times, channels, levels, start = lists.edge_lists(theta[k], theta[k + 1], t[k],
                                                          t[k + 1])
        assert edges.times.tolist() == times and edges.channels.tolist() == channels
        assert edges.levels.tolist() == levels and edges.start == start


def test_bad_encoder_parameters_are_rejected():
    with pytest.raises(EncoderConfigError, match=r"counts_per_rev must be a positive multiple "
                                                 r"of 4, got 801"):
        Encoder(801)
    with pytest.raises(EncoderConfigError, match=r"noise.edge_jitter must be >= 0, got -1"):
        EncoderNoise(edge_jitter=-1)
    with pytest.raises(EncoderConfigError, match=r"noise.glitch_width must be > 0"):
        EncoderNoise(glitch_rate=10.0)
    with pytest.raises(EncoderConfigError, match=r"t1 must be > t0"):
        Encoder(800).edges(0.0, 1.0, 1.0, 1.0)
