"""Reference model of the quadrature encoder interface :class:`hdl.qep.QEP`.

Written from the interface's specification, as whole-waveform transformations rather than
registers:

* :func:`decode_x4` is the pure x4 decoder of an already filtered (A, B) waveform: the
  position of each sample along the Gray sequence ``00 -> 10 -> 11 -> 01`` (A leads B = up),
  with the samples where both channels moved marked illegal.
* :func:`glitch_filter` is the filter rule: a level is accepted once it has been seen for
  ``filter_len`` consecutive samples.
* :func:`simulate` chains synchroniser delay, filter and decoder, applies the control inputs
  (load, index clear) and the saturation, and returns every output of the gateware at every
  cycle, as a :class:`QEPTrace`.

Cycle convention (the one of the Amaranth testbenches): element ``k`` of an input array is
the value driven before clock edge ``k``; element ``k`` of an output array is the value read
after that edge.
"""

from dataclasses import dataclass

import numpy as np

from hdl.fixed import Q, saturate_int
from hdl.qep import ILLEGAL_COUNT_WIDTH, SYNC_STAGES


__all__ = ["GRAY_UP", "X4Decode", "QEPTrace", "decode_x4", "glitch_filter", "simulate"]


#: (A, B) states in the order the up direction visits them.
GRAY_UP = ((0, 0), (1, 0), (1, 1), (0, 1))

_PHASE = {state: index for index, state in enumerate(GRAY_UP)}


@dataclass(frozen=True)
class X4Decode:
    """Result of :func:`decode_x4`, one element per sample.

    Attributes
    ----------
    step : ndarray of int
        +1 for an up count, -1 for a down count, 0 for no count (or an illegal sample).
    illegal : ndarray of bool
        Both channels changed between the previous sample and this one.
    position : ndarray of int
        Running sum of ``step`` (unbounded; no saturation).
    """
    step: np.ndarray
    illegal: np.ndarray
    position: np.ndarray


@dataclass(frozen=True)
class QEPTrace:
    """Every output of :class:`hdl.qep.QEP` at every cycle (see the module's convention)."""
    position: np.ndarray
    dir: np.ndarray
    count_en: np.ndarray
    illegal: np.ndarray
    illegal_count: np.ndarray
    index_pos: np.ndarray
    index_seen: np.ndarray
    overflow: np.ndarray


def decode_x4(a, b, *, initial=(0, 0)):
    """x4-decode a filtered (A, B) waveform.

    Parameters
    ----------
    a, b : sequence of {0, 1}
        Filtered channel levels, one per sample.
    initial : (int, int)
        The (A, B) state before the first sample.

    Returns
    -------
    X4Decode
    """
    phases = [_PHASE[tuple(initial)]] + [_PHASE[(int(x), int(y))] for x, y in zip(a, b)]
    phases = np.array(phases)
    # Distance travelled along the Gray cycle: 1 = one step up, 3 = one step down,
    # 2 = both channels moved, so the direction cannot be known.
    moved = (phases[1:] - phases[:-1]) % 4
    step = np.select([moved == 1, moved == 3], [1, -1], 0)
    return X4Decode(step=step, illegal=moved == 2, position=np.cumsum(step))


def glitch_filter(x, filter_len, *, initial=0):
    """Filtered level after each sample of ``x``.

    The output takes a new level at the sample that completes ``filter_len`` consecutive
    samples of that level (the samples before ``x`` count as ``initial``).
    """
    x = [int(v) for v in x]
    history = [initial] * (filter_len - 1) + x
    level = initial
    out = []
    for k in range(len(x)):
        window = history[k:k + filter_len]
        if all(v == window[0] for v in window):
            level = window[0]
        out.append(level)
    return np.array(out, dtype=int)


def _delay(x, cycles, fill=0):
    x = np.asarray(x, dtype=int)
    return np.concatenate([np.full(cycles, fill, dtype=int), x])[:len(x)]


def _as_array(x, n, fill=0):
    return np.full(n, fill, dtype=int) if x is None else np.asarray(x, dtype=int)


def simulate(a, b, z, *, filter_len, width, load=None, load_value=None, index_clear=None):
    """Cycle-level outputs of the QEP for sampled pin waveforms and control inputs.

    Parameters
    ----------
    a, b, z : sequence of {0, 1}
        Raw pin level driven before each clock edge.
    filter_len, width : int
        As for :class:`hdl.qep.QEP`.
    load, load_value, index_clear : sequence of int, optional
        Control inputs per cycle (default all zero).

    Returns
    -------
    QEPTrace
    """
    n = len(a)
    load = _as_array(load, n)
    load_value = _as_array(load_value, n)
    index_clear = _as_array(index_clear, n)
    fmt = Q(width - 1, 0)
    count_max = (1 << ILLEGAL_COUNT_WIDTH) - 1

    # The filter's input is the pin after the synchroniser; the decoder acts one cycle
    # after the filter output changed. Both are pure delays of the filtered waveform.
    def pipeline(pin):
        return _delay(glitch_filter(_delay(pin, SYNC_STAGES), filter_len), 1)

    fa, fb, fz = pipeline(a), pipeline(b), pipeline(z)
    dec = decode_x4(fa, fb)
    z_rise = (fz == 1) & (_delay(fz, 1) == 0)

    trace = {name: np.zeros(n, dtype=np.int64) for name in QEPTrace.__dataclass_fields__}
    position = direction = errors = index_pos = seen = 0
    for k in range(n):
        step = int(dec.step[k])
        overflow = False
        if load[k]:
            position = int(load_value[k])
        elif step:
            position, overflow = saturate_int(position + step, fmt)
        if step:
            direction = 1 if step > 0 else 0
        if dec.illegal[k]:
            errors = min(errors + 1, count_max)
        if z_rise[k]:
            index_pos, seen = position, 1
        elif index_clear[k]:
            seen = 0
        for name, value in (("position", position), ("dir", direction),
                            ("count_en", step != 0), ("illegal", dec.illegal[k]),
                            ("illegal_count", errors), ("index_pos", index_pos),
                            ("index_seen", seen), ("overflow", overflow)):
            trace[name][k] = value
    return QEPTrace(**trace)
