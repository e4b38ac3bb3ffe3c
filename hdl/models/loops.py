"""Bit-true integer model of :class:`hdl.loops.PI` (see its module docstring for the maths).

One call of :meth:`PIModel.step` is one strobe of the gateware; it returns what the gateware
shows on ``out``/``sat``/``windup`` :attr:`hdl.loops.PI.latency` cycles later.

A model's :attr:`PIModel.probe`, when set, is called at every step with the step's
intermediate values by name (what :mod:`cosim.wordlength` measures the ranges of):
``error``, ``proportional``, and for a PI ``increment``, ``integrator`` (the clamped
candidate, before the anti-windup decision), ``sum`` (proportional plus integrator, before
rounding) and ``rounded`` (the output before its clip).
"""

from dataclasses import dataclass

from hdl.fixed import Rounding, shift_round


__all__ = ["PIStep", "PIModel"]


@dataclass(frozen=True)
class PIStep:
    """One evaluation: output in raw output units and the two event flags."""
    out: int
    sat: bool
    windup: bool


def _clip(value, limit):
    if value > limit:
        return limit, True
    if value < -limit:
        return -limit, True
    return value, False


class PIModel:
    """Integer PI/P controller with clamping and conditional-integration anti-windup.

    Parameters mirror :class:`hdl.loops.PI`: ``shift`` (product -> output), ``out_limit``
    (raw output units) and ``integral``.
    """

    def __init__(self, *, shift, out_limit, integral=True):
        self.shift = shift
        self.out_limit = out_limit
        self.integral = integral
        self.integrator = 0
        #: None, or ``probe(**values)`` called at every step (see the module docstring).
        self.probe = None

    @classmethod
    def like(cls, pi):
        """A model with the parameters of a :class:`description.plan.LoopPlan` (or of the
        :class:`hdl.loops.PI` built from one)."""
        return cls(shift=pi.shift, out_limit=pi.out_limit, integral=pi.integral)

    @property
    def integrator_limit(self):
        return self.out_limit << self.shift

    def reset(self):
        self.integrator = 0

    def _output(self, u):
        return _clip(shift_round(u, self.shift, Rounding.NEAREST), self.out_limit)

    def step(self, setpoint, feedback, kp, ki=0):
        error = setpoint - feedback
        proportional = kp * error
        probe = self.probe
        if not self.integral:
            if probe is not None:
                probe(error=error, proportional=proportional,
                      rounded=shift_round(proportional, self.shift, Rounding.NEAREST))
            out, sat = self._output(proportional)
            return PIStep(out, sat, False)
        increment = ki * error
        limit = self.integrator_limit
        candidate, clamped = _clip(self.integrator + increment, limit)
        # Hold the integrator when the output is pinned and integrating would push it further.
        trial = shift_round(proportional + candidate, self.shift, Rounding.NEAREST)
        pushes_further = (trial > self.out_limit and increment > 0) or \
                         (trial < -self.out_limit and increment < 0)
        if not pushes_further:
            self.integrator = candidate
        total = proportional + self.integrator
        if probe is not None:
            probe(error=error, proportional=proportional, increment=increment,
                  integrator=candidate, sum=total,
                  rounded=shift_round(total, self.shift, Rounding.NEAREST))
        out, sat = self._output(total)
        return PIStep(out, sat, clamped or pushes_further)
