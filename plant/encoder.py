"""Incremental quadrature encoder on a motor shaft: A/B channels and an index pulse.

The count after x4 decoding is ``floor(theta_m * counts_per_rev / 2 pi)``. The channels
follow the Gray sequence ``(A, B) = (0,0) (1,0) (1,1) (0,1)`` for counts 0, 1, 2, 3
(mod 4), so A leads B for positive rotation; the index Z is high during count 0 of every
revolution (``count mod counts_per_rev == 0``), one count wide.

Inside an interval the motor angle is taken linear between its end values (the plant gives
the angle at both ends of the quantum), which makes the edge times exact for that path.
Optional noise: Gaussian jitter of the edge times and glitches (a channel toggling twice
within a short width), both drawn from a seeded generator.
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from description.errors import ConfigError


__all__ = ["CHANNEL_A", "CHANNEL_B", "CHANNEL_Z", "EncoderNoise", "EncoderEdges",
           "Encoder", "EncoderConfigError"]

CHANNEL_A, CHANNEL_B, CHANNEL_Z = 0, 1, 2
_GRAY = ((0, 0), (1, 0), (1, 1), (0, 1))
_TWO_PI = 2.0 * math.pi


class EncoderConfigError(ConfigError):
    """An encoder parameter is out of range; the message names it."""


@dataclass(frozen=True)
class EncoderNoise:
    """Non-idealities added to the edges.

    Attributes
    ----------
    edge_jitter : float
        Standard deviation of a Gaussian shift of every edge time, s (edges stay inside
        the interval and may swap order, as on a noisy line).
    glitch_rate : float
        Mean number of glitches per second (Poisson); a glitch toggles A or B and toggles
        it back ``glitch_width`` later.
    glitch_width : float
        s.
    seed : int or None
        Seed of the random generator.
    """

    edge_jitter: float = 0.0
    glitch_rate: float = 0.0
    glitch_width: float = 0.0
    seed: int | None = None

    def __post_init__(self):
        for name in ("edge_jitter", "glitch_rate", "glitch_width"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0):
                raise EncoderConfigError(f"noise.{name} must be >= 0, got {value!r}")
        if self.glitch_rate > 0 and self.glitch_width <= 0:
            raise EncoderConfigError(f"noise.glitch_width must be > 0 when glitch_rate > 0, "
                                     f"got {self.glitch_width!r}")


class EncoderEdges(NamedTuple):
    """Edges inside one interval, in time order (a named tuple: one per axis and quantum).

    Attributes
    ----------
    times : numpy.ndarray of float, shape (k,)
        s.
    channels : numpy.ndarray of int, shape (k,)
        :data:`CHANNEL_A`, :data:`CHANNEL_B` or :data:`CHANNEL_Z`.
    levels : numpy.ndarray of int, shape (k,)
        The channel's level after the edge (0 or 1).
    start : tuple of int
        ``(A, B, Z)`` at the start of the interval.
    """

    times: np.ndarray
    channels: np.ndarray
    levels: np.ndarray
    start: tuple

    @property
    def size(self):
        """Number of edges."""
        return self.times.size


def _frozen(array):
    array.flags.writeable = False
    return array


_NO_TIMES = _frozen(np.empty(0, dtype=float))
_NO_EVENTS = _frozen(np.empty(0, dtype=int))


class Encoder:
    """Quadrature encoder of ``counts_per_rev`` counts per motor revolution after x4.

    Parameters
    ----------
    counts_per_rev : int
        Positive multiple of 4.
    noise : EncoderNoise, optional
    """

    def __init__(self, counts_per_rev, noise=None):
        if isinstance(counts_per_rev, bool) or not isinstance(counts_per_rev, int) \
                or counts_per_rev <= 0 or counts_per_rev % 4:
            raise EncoderConfigError(f"counts_per_rev must be a positive multiple of 4, "
                                     f"got {counts_per_rev!r}")
        self.counts_per_rev = counts_per_rev
        self.noise = noise
        self._rng = np.random.default_rng(noise.seed) if noise is not None else None
        self._scale = counts_per_rev / _TWO_PI

    def count(self, theta):
        """Decoded count at motor angle ``theta`` (rad)."""
        return math.floor(theta * self._scale)

    def signals(self, count):
        """``(A, B, Z)`` levels during ``count``."""
        a, b = _GRAY[count % 4]
        return a, b, int(count % self.counts_per_rev == 0)

    def _crossings(self, theta0, theta1, t0, t1):
        c0, c1 = self.count(theta0), self.count(theta1)
        if c1 == c0:
            return [], []
        if c1 > c0:
            boundaries = range(c0 + 1, c1 + 1)      # entering count L from L - 1
            entered = boundaries
        else:
            boundaries = range(c0, c1, -1)          # leaving count L into L - 1
            entered = range(c0 - 1, c1 - 1, -1)
        span = (t1 - t0) / (theta1 - theta0)
        times, channels = [], []
        for boundary, new in zip(boundaries, entered):
            t = t0 + (boundary / self._scale - theta0) * span
            old = new - 1 if c1 > c0 else new + 1
            (a0, b0), (a1, b1) = _GRAY[old % 4], _GRAY[new % 4]
            times.append(t)
            channels.append(CHANNEL_A if a0 != a1 else CHANNEL_B)
            if (old % self.counts_per_rev == 0) != (new % self.counts_per_rev == 0):
                times.append(t)
                channels.append(CHANNEL_Z)
        return times, channels

    def edges(self, theta0, theta1, t0, t1):
        """Edges of A, B and Z while the motor angle goes linearly from ``theta0`` at
        ``t0`` to ``theta1`` at ``t1``.

        Parameters
        ----------
        theta0, theta1 : float
            Motor angle, rad.
        t0, t1 : float
            Interval, s, ``t1 > t0``.

        Returns
        -------
        EncoderEdges
        """
        times, channels, levels, start = self.edge_lists(theta0, theta1, t0, t1)
        if self.noise is None and not times:
            return EncoderEdges(_NO_TIMES, _NO_EVENTS, _NO_EVENTS, start)
        return EncoderEdges(times=np.asarray(times, dtype=float),
                            channels=np.asarray(channels, dtype=int),
                            levels=np.asarray(levels, dtype=int), start=start)

    def edge_lists(self, theta0, theta1, t0, t1):
        """:meth:`edges` as plain lists ``(times, channels, levels, start)``, the fields of
        :class:`EncoderEdges`: cheaper for the few edges of one co-simulation quantum."""
        if not t1 > t0:
            raise EncoderConfigError(f"t1 must be > t0, got t0={t0!r}, t1={t1!r}")
        count0 = self.count(theta0)
        start = self.signals(count0)
        if self.noise is None and self.count(theta1) == count0:
            return [], [], [], start
        times, channels = self._crossings(theta0, theta1, t0, t1)
        if self.noise is not None:
            times, channels = self._add_noise(times, channels, t0, t1)
        levels = list(start)
        out = []
        for channel in channels:
            levels[channel] ^= 1
            out.append(levels[channel])
        return times, channels, out, start

    def _add_noise(self, times, channels, t0, t1):
        rng, noise = self._rng, self.noise
        times = np.asarray(times, dtype=float)
        channels = np.asarray(channels, dtype=int)
        if noise.edge_jitter > 0 and times.size:
            times = np.clip(times + rng.normal(0.0, noise.edge_jitter, times.size), t0, t1)
        if noise.glitch_rate > 0 and t1 - t0 > noise.glitch_width:
            k = rng.poisson(noise.glitch_rate * (t1 - t0))
            starts = rng.uniform(t0, t1 - noise.glitch_width, k)
            which = rng.integers(CHANNEL_A, CHANNEL_B + 1, k)
            times = np.concatenate([times, starts, starts + noise.glitch_width])
            channels = np.concatenate([channels, which, which])
        order = np.argsort(times, kind="stable")
        return times[order].tolist(), channels[order].tolist()
