"""H-bridge inverter: DC link, four switches with freewheeling diodes, per axis.

Each leg (A, B) has a top and a bottom switch. Its voltage, against the DC link's minus
rail, is ``Vdc`` with the top switch on and 0 with the bottom one on. With both off (the
dead band, or a disabled leg) a freewheeling diode carries the motor current: current
flowing out of the leg into the motor comes through the bottom diode (leg at 0 V),
current flowing into the leg goes through the top diode (leg at ``Vdc``). Both switches
on is a shoot-through and is an error. The motor current ``i`` is positive from leg A
through the armature into leg B, so the bridge (armature) voltage is ``V_A - V_B``.

Gate words come from the IC's PWM, one 4-bit word per clock cycle with
``bit 0 = a_hi, bit 1 = a_lo, bit 2 = b_hi, bit 3 = b_lo``.

Two equivalent descriptions of an interval are supported: the gate word of every cycle
(:meth:`HBridge.cycle_voltages`) or, as the co-simulation harness provides, the number of
cycles each leg spent in each state (:meth:`HBridge.average_voltage`), which gives the
exact average voltage for a current that keeps its sign over the interval.

Approximation: the current's sign is the one at the start of the interval (a zero
crossing inside an interval is not resolved), and an exactly zero current is taken as
flowing out of both legs, so a leg with both switches off sits at 0 V; the
discontinuous-conduction state in which the current stays at zero while both diodes block
is not modelled.
"""

import enum
from dataclasses import dataclass

import numpy as np

from description.errors import ConfigError, MotionICError
from description.formats import GATE_ORDER, LEG_STATES

from .kernel import njit


__all__ = ["GATE_BITS", "LegState", "LegCounts", "BridgeCounts", "ShootThroughError",
           "InverterConfigError", "HBridge", "count_states", "state_count_array",
           "bridge_voltages", "sign_magnitude_voltage"]

#: Bit position of each gate in a gate word.
GATE_BITS = {name: bit for bit, name in enumerate(GATE_ORDER)}


class ShootThroughError(MotionICError, ValueError):
    """Both switches of one leg are on: the gate signals (of the IC, in a co-simulation)
    short the DC link."""


class InverterConfigError(ConfigError):
    """An inverter parameter or input is out of range; the message names it."""


class LegState(enum.IntEnum):
    """Switch state of one leg (``hi + 2 * lo`` of its gate bits; the order of
    :data:`description.formats.LEG_STATES`)."""

    OFF = LEG_STATES.index("off")
    TOP = LEG_STATES.index("high")
    BOTTOM = LEG_STATES.index("low")
    SHOOT_THROUGH = LEG_STATES.index("shoot_through")


@dataclass(frozen=True)
class LegCounts:
    """Cycles one leg spent in each state over an interval.

    Attributes
    ----------
    top, bottom, off : int
        Cycles with only the top switch on, only the bottom one on, and both off.
    shoot_through : int
        Cycles with both on; anything but 0 is rejected by :class:`HBridge`.
    """

    top: int
    bottom: int
    off: int
    shoot_through: int = 0

    @property
    def cycles(self):
        return self.top + self.bottom + self.off + self.shoot_through


@dataclass(frozen=True)
class BridgeCounts:
    """Switch-state counts of both legs over the same interval."""

    a: LegCounts
    b: LegCounts


def _leg_states(gates, leg):
    gates = np.asarray(gates)
    hi = (gates >> GATE_BITS[f"{leg}_hi"]) & 1
    lo = (gates >> GATE_BITS[f"{leg}_lo"]) & 1
    return hi + 2 * lo


def _check_no_shoot_through(states, leg):
    bad = np.flatnonzero(states == LegState.SHOOT_THROUGH)
    if bad.size:
        raise ShootThroughError(f"leg {leg.upper()}: both switches on (shoot-through) in "
                                f"{bad.size} cycle(s), first at cycle {int(bad[0])}")


def count_states(gates):
    """Switch-state counts of a gate-word sequence.

    Parameters
    ----------
    gates : array_like of int, shape (cycles,)
        Gate words (see :data:`GATE_BITS`).

    Returns
    -------
    BridgeCounts
        Shoot-through cycles are counted, not rejected here.
    """
    legs = []
    for leg in ("a", "b"):
        tally = np.bincount(_leg_states(gates, leg).ravel(), minlength=len(LegState))
        legs.append(LegCounts(top=int(tally[LegState.TOP]), bottom=int(tally[LegState.BOTTOM]),
                              off=int(tally[LegState.OFF]),
                              shoot_through=int(tally[LegState.SHOOT_THROUGH])))
    return BridgeCounts(*legs)


class HBridge:
    """Averaged and per-cycle model of one H bridge.

    Parameters
    ----------
    dc_link_voltage : float
        ``Vdc``, V, > 0.
    """

    def __init__(self, dc_link_voltage):
        if not dc_link_voltage > 0:
            raise InverterConfigError(f"dc_link_voltage must be > 0 V, got {dc_link_voltage!r}")
        self.dc_link_voltage = float(dc_link_voltage)

    def _leg_high(self, counts, current_out, leg):
        """Cycles the leg sits at ``Vdc``."""
        top, bottom, off, shoot_through = counts.top, counts.bottom, counts.off, \
            counts.shoot_through
        if shoot_through:
            raise ShootThroughError(f"leg {leg.upper()}: both switches on (shoot-through) in "
                                    f"{shoot_through} cycle(s)")
        if top < 0 or bottom < 0 or off < 0:
            raise InverterConfigError(f"counts.{leg} must be >= 0, got {counts!r}")
        return top + off if current_out < 0 else top

    def average_voltage(self, counts, current):
        """Average bridge voltage ``V_A - V_B`` over an interval, V.

        Parameters
        ----------
        counts : BridgeCounts
            Both legs over the same number of cycles (> 0).
        current : float
            Motor current at the start of the interval, A (positive out of leg A).

        Raises
        ------
        ShootThroughError
            A leg had both switches on.
        InverterConfigError
            Negative counts, or legs counted over different intervals.
        """
        a, b = counts.a, counts.b
        cycles = a.cycles
        if cycles != b.cycles or cycles <= 0:
            raise InverterConfigError(f"counts.a and counts.b must cover the same number "
                                      f"(> 0) of cycles, got {cycles} and {b.cycles}")
        high = self._leg_high(a, current, "a") - self._leg_high(b, -current, "b")
        return self.dc_link_voltage * high / cycles

    def cycle_voltages(self, gates, currents):
        """Bridge voltage in every cycle, V.

        Parameters
        ----------
        gates : array_like of int, shape (cycles,)
        currents : float or array_like, shape (cycles,)
            Motor current in each cycle, A, deciding which diode conducts.

        Raises
        ------
        ShootThroughError
            With the first offending cycle.
        """
        currents = np.broadcast_to(np.asarray(currents, dtype=float), np.shape(gates))
        volts = []
        for leg, current_out in (("a", currents), ("b", -currents)):
            states = _leg_states(gates, leg)
            _check_no_shoot_through(states, leg)
            high = (states == LegState.TOP) | ((states == LegState.OFF) & (current_out < 0))
            volts.append(self.dc_link_voltage * high)
        return volts[0] - volts[1]


def state_count_array(counts):
    """Switch-state counts of several bridges as one integer array.

    Parameters
    ----------
    counts : sequence of BridgeCounts

    Returns
    -------
    numpy.ndarray of int, shape (bridges, 2, 4)
        ``[bridge, leg (A, B), state]`` with the states in :class:`LegState` order
        (``hi + 2 * lo``), the layout :func:`bridge_voltages` reads.
    """
    out = np.zeros((len(counts), 2, len(LegState)), dtype=np.int64)
    for k, bridge in enumerate(counts):
        for leg, c in enumerate((bridge.a, bridge.b)):
            out[k, leg] = (c.off, c.top, c.bottom, c.shoot_through)
    return out


# LegState values as plain integers for the compiled code.
_OFF, _TOP, _SHOOT = int(LegState.OFF), int(LegState.TOP), int(LegState.SHOOT_THROUGH)


@njit(cache=True)
def _average_voltages(c, currents, dc_link, out):
    """Fill ``out`` with the bridges' average voltages; the index of the first bridge with
    bad counts (shoot-through, negative, uneven or empty legs), or -1."""
    for k in range(c.shape[0]):
        cycles_a = c[k, 0].sum()
        if c[k, 0, _SHOOT] or c[k, 1, _SHOOT] or cycles_a != c[k, 1].sum() or cycles_a <= 0 \
                or c[k].min() < 0:
            return k
        # a leg with both switches off follows the current's sign
        high_a = c[k, 0, _TOP] + (c[k, 0, _OFF] if currents[k] < 0 else 0)
        high_b = c[k, 1, _TOP] + (c[k, 1, _OFF] if currents[k] > 0 else 0)
        out[k] = dc_link[k] * (high_a - high_b) / cycles_a
    return -1


def _bad_bridge(c, bridge):
    for leg in range(2):
        if c[bridge, leg, LegState.SHOOT_THROUGH]:
            return ShootThroughError(f"bridge {bridge} leg {'AB'[leg]}: both switches on "
                                     f"(shoot-through) in "
                                     f"{c[bridge, leg, LegState.SHOOT_THROUGH]} cycle(s)")
    for leg in range(2):
        if (c[bridge, leg] < 0).any():
            return InverterConfigError(f"state_counts[{bridge}, {leg}] must be >= 0, "
                                       f"got {c[bridge, leg].tolist()}")
    return InverterConfigError(f"state_counts[{bridge}]: legs A and B must cover the same "
                               f"number (> 0) of cycles, got {c[bridge].sum(axis=1).tolist()}")


def bridge_voltages(state_counts, currents, dc_link_voltage, out=None):
    """Average bridge voltages of several bridges at once (vectorised
    :meth:`HBridge.average_voltage`, same conventions and approximation).

    Parameters
    ----------
    state_counts : array_like of int, shape (bridges, 2, 4)
        Cycles of leg A and B in each :class:`LegState` over the interval.
    currents : array_like, shape (bridges,)
        Motor currents at the start of the interval, A, positive out of leg A.
    dc_link_voltage : float or array_like, shape (bridges,)
        V. A float array of shape (bridges,) is used as it is; anything else is broadcast
        at every call, so a caller stepping once per quantum passes the array.
    out : numpy.ndarray of float, shape (bridges,), optional
        Filled in place and returned (no new array per call).

    Returns
    -------
    numpy.ndarray, shape (bridges,)
        V.

    Raises
    ------
    ShootThroughError
        Naming the first bridge and leg with both switches on.
    InverterConfigError
        Negative counts, legs counted over different intervals, or arrays of the wrong
        shape.
    """
    c = np.ascontiguousarray(state_counts, dtype=np.int64)
    if c.ndim != 3 or c.shape[1:] != (2, len(LegState)):
        raise InverterConfigError(f"state_counts must have shape (bridges, 2, "
                                  f"{len(LegState)}), got {c.shape}")
    shape = c.shape[:1]
    currents = np.ascontiguousarray(currents, dtype=float)
    if currents.shape != shape:
        raise InverterConfigError(f"currents must have shape {shape}, got {currents.shape}")
    dc_link = np.ascontiguousarray(dc_link_voltage, dtype=float)
    if dc_link.shape != shape:
        dc_link = np.ascontiguousarray(np.broadcast_to(dc_link, shape))
    if out is None:
        out = np.empty(shape)
    elif out.shape != shape or out.dtype != float or not out.flags.c_contiguous:
        raise InverterConfigError(f"out must be a contiguous float array of shape {shape}, "
                                  f"got {out.dtype} {out.shape}")
    bad = _average_voltages(c, currents, dc_link, out)
    if bad >= 0:
        raise _bad_bridge(c, bad)
    return out


def sign_magnitude_voltage(duty, current, half, dead, dc):
    """Average bridge voltage over one carrier period of the IC's sign-magnitude PWM.

    The driving leg (A for ``duty >= 0``, B otherwise) has its high side on for
    ``2|d| - dead`` cycles of the period ``2 half`` and its low side for
    ``2 half - 2|d| - dead``; in the two dead bands it follows the current (top diode if
    the current flows into the leg). The other leg stays low.

    Parameters
    ----------
    duty : array_like, shape (n,)
        Duty of every bridge, carrier counts (real-valued), clipped to ``+/-half``.
    current : array_like, shape (n,)
        Motor currents at the start of the period, A, positive out of leg A.
    half : int
        Carrier half period, cycles.
    dead : int
        Dead band, cycles.
    dc : float or array_like, shape (n,)
        DC-link voltage, V.

    Returns
    -------
    numpy.ndarray, shape (n,)
        V.
    """
    mag = np.minimum(np.abs(duty), half)
    high = np.where(mag >= half, 2 * half, np.maximum(0.0, 2 * mag - dead))
    low = np.where(mag <= 0, 2 * half, np.maximum(0.0, 2 * half - 2 * mag - dead))
    off = 2 * half - high - low
    sign = np.where(duty >= 0, 1.0, -1.0)
    # Current into the driving leg: for leg A (duty >= 0) that is a negative motor current.
    into = np.where(duty >= 0, current < 0, current > 0)
    return sign * dc * (high + np.where(into, off, 0.0)) / (2 * half)
