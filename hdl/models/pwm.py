"""Cycle model of the H-bridge PWM :class:`hdl.pwm.PWM`, written from its specification.

The model counts the carrier *phase* ``k = 0 .. 2P-1`` from the period start rather than an
up/down carrier, states the active window as the interval ``P - |d| <= k < P + |d|``, and
states the dead band as a run-length rule: a switch is on in cycle ``n+1`` when its command
has been asserted in each of the ``dead_time + 1`` cycles ``n - dead_time .. n``. The rules:

* carrier ``= min(k, 2P - k)``; ``sync`` in the cycle with ``k = 0``;
* the duty driven in the last cycle of a period (``k = 2P - 1``) is saturated to ``+/-P``
  and governs the next period; ``duty_clip`` is high in that period's ``k = 0`` cycle when
  it was saturated; after reset the latched duty is 0;
* command of each leg, in priority order: ``en = 0`` -> both switches off; ``brake`` -> low
  side; the driving leg (A for ``d >= 0``, B for ``d < 0``) -> high side inside the active
  window, low side outside it; the other leg -> low side;
* the gates are registered: commands of cycle ``n`` show in cycle ``n+1``; all off after
  reset.

Cycle convention: element ``n`` of every sequence belongs to clock cycle ``n``. Inputs are
driven during it (and sampled at its closing edge); outputs are the values seen during it,
element 0 being the state just after reset.
"""

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


__all__ = ["Gates", "PWMOutputs", "PWMTrace", "PWMModel", "clip_duty", "on_cycles",
           "simulate"]


class Gates(NamedTuple):
    """One value per switch, in the bit order of the ``gates`` vector (bit 0 first)."""

    a_hi: int
    a_lo: int
    b_hi: int
    b_lo: int

    @classmethod
    def from_bits(cls, bits):
        """Unpack a ``gates`` vector into its four switches (0 or 1 each)."""
        return cls(*((int(bits) >> position) & 1 for position in range(len(cls._fields))))

    @property
    def bits(self):
        """Pack four on/off values into a ``gates`` vector."""
        return sum((1 << position) for position, on in enumerate(self) if on)


class PWMOutputs(NamedTuple):
    """Outputs of the PWM in one cycle."""

    gates: int       #: gates vector, see :class:`Gates`
    sync: bool       #: first cycle of a carrier period
    carrier: int     #: triangle carrier, counts, 0 .. P
    duty_clip: bool  #: the duty of the period starting now was saturated


@dataclass(frozen=True)
class PWMTrace:
    """Every output at every cycle (see the module's cycle convention)."""

    gates: np.ndarray
    sync: np.ndarray
    carrier: np.ndarray
    duty_clip: np.ndarray


def clip_duty(duty, half_period):
    """Saturate a duty command to ``+/-half_period``; returns ``(duty, clipped)``."""
    duty = int(duty)
    if duty > half_period:
        return half_period, True
    if duty < -half_period:
        return -half_period, True
    return duty, False


def on_cycles(duty, *, half_period, dead_time):
    """Steady-state on-time of each switch per carrier period for a constant duty.

    Valid with ``en = 1``, ``brake = 0`` and the duty held for long enough that the previous
    period had the same duty. The driving leg's high side is commanded for ``2*|d|`` cycles
    and its low side for the other ``2*P - 2*|d|``; each loses one dead band at its turn-on,
    and a command no longer than the dead band is swallowed. At ``|d| = 0`` and ``|d| = P``
    one switch is commanded all period and never switches, so it loses nothing.

    Returns
    -------
    Gates
        Cycles per period of ``a_hi``, ``a_lo``, ``b_hi``, ``b_lo``.
    """
    duty, _ = clip_duty(duty, half_period)
    period = 2 * half_period
    high = 2 * abs(duty)
    low = period - high
    if high == 0 or low == 0:
        driving = (high, low)
    else:
        driving = (max(0, high - dead_time), max(0, low - dead_time))
    idle = (0, period)
    return Gates(*driving, *idle) if duty >= 0 else Gates(*idle, *driving)


class PWMModel:
    """Cycle model of one PWM block.

    Parameters
    ----------
    half_period : int
        Carrier peak ``P`` in counts (``PWM.half_period``), >= 2.
    dead_time : int
        Dead band in cycles, in ``[1, half_period - 1]``.
    """

    def __init__(self, *, half_period, dead_time):
        if not isinstance(half_period, int) or half_period < 2:
            raise ValueError(f"half_period must be an integer >= 2, not {half_period!r}")
        if not isinstance(dead_time, int) or not 1 <= dead_time <= half_period - 1:
            raise ValueError(f"dead_time must be an integer in [1, {half_period - 1}], "
                             f"not {dead_time!r}")
        self.half_period = half_period
        self.dead_time = dead_time
        self.reset()

    @classmethod
    def like(cls, pwm):
        """A model with the configuration of a :class:`description.plan.PWMPlan` (or of the
        :class:`hdl.pwm.PWM` built from one)."""
        return cls(half_period=pwm.half_period, dead_time=pwm.dead_time)

    @property
    def period(self):
        """Carrier period in cycles, ``2 * half_period``."""
        return 2 * self.half_period

    def reset(self):
        """Return to the state after reset."""
        self._phase = 0
        self._duty = 0
        self._clipped = False
        self._gates = Gates(0, 0, 0, 0)
        # Cycles each switch's command has been asserted in a row, current cycle included.
        self._run = [0] * len(Gates._fields)

    @property
    def outputs(self):
        """Outputs seen in the current cycle."""
        k, P = self._phase, self.half_period
        return PWMOutputs(gates=self._gates.bits, sync=k == 0, carrier=min(k, 2 * P - k),
                          duty_clip=self._clipped)

    def _commands(self, en, brake):
        if not en:
            return Gates(0, 0, 0, 0)
        if brake:
            return Gates(0, 1, 0, 1)
        P, d = self.half_period, self._duty
        active = P - abs(d) <= self._phase < P + abs(d)
        driving = (1, 0) if active else (0, 1)
        idle = (0, 1)
        return Gates(*driving, *idle) if d >= 0 else Gates(*idle, *driving)

    def step(self, duty, en=True, brake=False):
        """Apply the inputs driven during the current cycle and advance one clock."""
        commands = self._commands(en, brake)
        self._run = [run + 1 if command else 0 for run, command in zip(self._run, commands)]
        self._gates = Gates(*(int(run > self.dead_time) for run in self._run))
        if self._phase == self.period - 1:
            self._duty, self._clipped = clip_duty(duty, self.half_period)
        else:
            self._clipped = False
        self._phase = (self._phase + 1) % self.period


def simulate(model, duty, en, brake):
    """Run ``model`` over input sequences of equal length; returns a :class:`PWMTrace`."""
    rows = []
    for d, e, b in zip(duty, en, brake, strict=True):
        rows.append(model.outputs)
        model.step(d, e, b)
    gates, sync, carrier, duty_clip = (np.array(column) for column in zip(*rows))
    return PWMTrace(gates=gates, sync=sync, carrier=carrier, duty_clip=duty_clip)
