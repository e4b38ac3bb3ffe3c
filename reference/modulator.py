"""The IC's sign-magnitude PWM as a float reference, pulse by pulse.

:func:`plant.inverter.sign_magnitude_voltage` gives a bridge's voltage averaged over a whole
carrier period; the float controller's default modulator applies that average at once.
:func:`switched_voltage` gives the voltage averaged over any part of a period instead, from
where the pulses of the seed's modulation sit in it (the rule written in :mod:`hdl.pwm`'s
docstring, implemented here on real-valued instants, apart from the gateware): with the
latched duty ``d`` and the phase ``k`` counted in cycles from the carrier bottom, the driving
leg (A for ``d >= 0``, B otherwise) is commanded high for ``P - |d| <= k < P + |d|``,
centred on the carrier peak, and low for the rest of the period; the other leg is low all
period. Every switch turns on ``dead`` cycles after its command rises, so each edge of the
pulse leaves the leg with both switches off for ``dead`` cycles (a pulse no longer than
``dead`` is swallowed, its leg off for ``2|d| + dead``), and a leg with both switches off sits
at the rail its current's diode connects it to. The switches follow the compare one cycle
later (:data:`GATE_LATENCY`: the gate outputs are registered).

Over a whole period the mean of :func:`switched_voltage` is the averaged modulator's
voltage; what the pulses add is where in the period the voltage is, which a co-simulation
quantum shorter than the carrier period (10 us against 55.6 us) resolves.
"""

import numpy as np


__all__ = ["GATE_LATENCY", "leg_intervals", "switched_voltage"]

#: Cycles from the carrier's compare to the switches (the gate outputs are registered).
GATE_LATENCY = 1


def leg_intervals(magnitude, half, dead):
    """Where the driving leg is high and where both its switches are off in a period.

    Parameters
    ----------
    magnitude : float
        ``|d|``, carrier counts, within ``[0, half]``.
    half, dead : int
        Carrier half period ``P`` and dead band, cycles.

    Returns
    -------
    (high, off) : tuple of list of (float, float)
        Phase intervals ``[start, end)`` in cycles from the carrier bottom; the leg is low
        for the rest of the period ``[0, 2 half)``.
    """
    m = float(magnitude)
    period = 2.0 * half
    if m >= half:
        return [(0.0, period)], []
    if m <= 0:
        return [], []
    rise, fall = half - m, half + m
    # The dead band after the pulse's fall may run past the bottom: in the periodic steady
    # state of one duty it ends as far into the period's start.
    spill = [(0.0, fall + dead - period)] if fall + dead > period else []
    if 2 * m <= dead:
        return [], [(rise, min(fall + dead, period))] + spill
    if 2 * (half - m) <= dead:
        # The low side's window around the bottom is swallowed: off from the pulse's fall
        # to its next rise's dead band.
        return [(rise + dead, fall)], [(0.0, rise + dead), (fall, period)]
    return [(rise + dead, fall)], [(rise, rise + dead), (fall, min(fall + dead, period))] \
        + spill


def _overlap(intervals, start, end, period):
    """Cycles of ``[start, end)`` inside the periodic repetition of ``intervals``."""
    return sum(max(0.0, min(end, b + shift) - max(start, a + shift))
               for a, b in intervals for shift in (-period, 0.0, period))


def switched_voltage(duty, current, start, cycles, half, dead, dc):
    """Bridge voltages averaged over the phase interval ``[start, start + cycles)`` of one
    carrier period whose latched duty is ``duty``.

    Parameters
    ----------
    duty : array_like, shape (n,)
        Latched duty of every bridge, carrier counts (real-valued), clipped to ``+/-half``.
    current : array_like, shape (n,)
        Motor currents, A, positive out of leg A (which diode conducts in a dead band).
    start, cycles : float
        Phase in cycles from the carrier bottom, and the length; within one period,
        ``0 <= start`` and ``start + cycles <= 2 half``, ``cycles > 0``.
    half, dead : int
        Carrier half period and dead band, cycles.
    dc : float or array_like, shape (n,)
        DC-link voltage, V.

    Returns
    -------
    numpy.ndarray, shape (n,)
        V.

    Raises
    ------
    ValueError
        An interval outside one period, or not positive.
    """
    if not (cycles > 0 and start >= 0 and start + cycles <= 2 * half + 1e-9):
        raise ValueError(f"[start, start + cycles) = [{start!r}, {start + cycles!r}) must lie "
                         f"within one carrier period [0, {2 * half}) and not be empty")
    duty = np.asarray(duty, dtype=float)
    current = np.asarray(current, dtype=float)
    dc = np.broadcast_to(np.asarray(dc, dtype=float), duty.shape)
    out = np.empty(duty.shape)
    end = start + cycles
    for n, (d, i) in enumerate(zip(duty, current)):
        high, off = leg_intervals(min(abs(d), half), half, dead)
        driving_a = d >= 0
        # Current into the driving leg lifts it to the rail in a dead band: for leg A that
        # is a negative motor current, for leg B a positive one.
        into = i < 0 if driving_a else i > 0
        # The gates are registered: every edge reaches the switches one cycle after the
        # carrier's compare.
        lo, hi = start - GATE_LATENCY, end - GATE_LATENCY
        on = _overlap(high, lo, hi, 2.0 * half) + \
            (_overlap(off, lo, hi, 2.0 * half) if into else 0.0)
        out[n] = (1.0 if driving_a else -1.0) * dc[n] * on / cycles
    return out
