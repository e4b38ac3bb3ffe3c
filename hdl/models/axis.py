"""Bit-true model of one axis's control arithmetic (:class:`hdl.axis.Axis`), per loop tick.

The gateware runs its loops on strobes; this model is stepped at the same strobes with the
encoder position the gateware sees at that moment, and returns what the gateware shows once
the evaluation has finished: speed estimate, speed reference and duty.
"""

from dataclasses import dataclass

from hdl.fixed import Rounding, saturate_int, shift_round
from description.formats import GAIN_FORMAT
from description.regmap import AXIS_MODES, FF_SOURCES, SPEED_REF_FORMAT

from .loops import PIModel


__all__ = ["AxisState", "AxisModel", "random_program", "expected"]


@dataclass(frozen=True)
class AxisState:
    speed: int
    speed_ref: int
    duty: int
    spd_sat: bool
    spd_windup: bool
    pos_sat: bool
    ff_sat: bool = False
    trq_sat: bool = False


class AxisModel:
    """Integer cascade: speed = count difference, P position loop plus speed feedforward,
    PI speed loop.

    The speed reference of position mode is ``clip(out + term)`` with
    ``term = clip(round(ff_gain * src / 2**12))`` and ``src`` the firmware's ``ff_cmd``, or
    the command's difference since the last closed tick shifted by ``ff_delta_shift`` (see
    :meth:`hdl.axis.Axis._feedforward`); both clips to the speed-reference format. The duty
    of position mode is ``clip(out + trq_ff)``, the speed loop's output plus the torque
    feedforward, clipped to the loop's output limit (``trq_sat``, which the gateware raises
    as ``ff_sat``; see :meth:`hdl.axis.Axis._torque_feedforward`).

    Parameters
    ----------
    axis : description.plan.AxisPlan or hdl.axis.Axis
        The axis's plan (or the gateware built from it), whose loop shifts, limits and widths
        the model takes.

    Attributes
    ----------
    probe : callable or None
        When set, ``probe(**values)`` is called at every closed position tick with the
        feedforward's ``ff_src``, ``ff_term`` (rounded, before its clip) and ``ff_total``
        (the loop's output plus the clipped term, before the sum's clip), and at every speed
        tick with ``speed_raw`` (the position difference before the estimator's saturation).
        The loops' own values go to ``pos_loop.probe`` and ``spd_loop.probe``.
    """

    def __init__(self, axis):
        if axis.current_loop:
            raise ValueError("AxisModel covers the position/speed cascade; "
                             "current_loop must be False")
        self.pos_loop = PIModel.like(axis.pos_loop)
        self.spd_loop = PIModel.like(axis.spd_loop)
        self.speed_format = axis.speed_estimator.speed_format
        self.duty_max = axis.pwm.duty_max
        self.out_limit = self.spd_loop.out_limit
        plan = getattr(axis, "plan", axis)
        self.ff_delta_shift = plan.ff_delta_shift
        self.probe = None
        self.reset()

    def reset(self):
        self.pos_loop.reset()
        self.spd_loop.reset()
        self.previous = 0
        self.speed = 0
        self.p_out = 0
        self.duty_loop = 0
        self.last_cmd = None        # the command of the last closed tick
        self.flags = dict(pos_sat=False, spd_sat=False, spd_windup=False, ff_sat=False,
                          trq_sat=False)

    def pos_tick(self, *, position, pos_cmd, kp_pos, closed=True, mode=AXIS_MODES["position"],
                 ff_source=FF_SOURCES["off"], ff_cmd=0, ff_gain=0):
        """One position-loop strobe."""
        if not closed or mode != AXIS_MODES["position"]:
            self.p_out = 0
            self.last_cmd = None
            self.flags.update(pos_sat=False, ff_sat=False)
            return
        step = self.pos_loop.step(pos_cmd, position, kp_pos)
        if ff_source == FF_SOURCES["ic"]:
            delta = 0 if self.last_cmd is None else pos_cmd - self.last_cmd
            src = delta << self.ff_delta_shift
        elif ff_source == FF_SOURCES["firmware"]:
            src = ff_cmd
        else:
            src = 0
        self.last_cmd = pos_cmd
        limit = SPEED_REF_FORMAT.max_raw
        term_raw = shift_round(ff_gain * src, GAIN_FORMAT.frac_bits, Rounding.NEAREST)
        term_clip = abs(term_raw) > limit
        term = max(-limit, min(limit, term_raw))
        total = step.out + term
        if self.probe is not None:
            self.probe(ff_src=src, ff_term=term_raw, ff_total=total)
        self.p_out = max(-limit, min(limit, total))
        self.flags["pos_sat"] = step.sat
        self.flags["ff_sat"] = term_clip or abs(total) > limit

    def speed_ref(self, *, mode, spd_cmd):
        return spd_cmd if mode == AXIS_MODES["speed"] else self.p_out

    def speed_tick(self, *, position, kp_spd, ki_spd, mode, spd_cmd, duty_cmd, closed=True,
                   trq_ff=0):
        """One speed-loop strobe; returns the :class:`AxisState` after the evaluation.
        ``trq_ff`` is the torque feedforward register's value (used in position mode)."""
        if self.probe is not None:
            self.probe(speed_raw=position - self.previous)
        self.speed, _ = saturate_int(position - self.previous, self.speed_format)
        self.previous = position
        ref = self.speed_ref(mode=mode, spd_cmd=spd_cmd)
        if not closed or mode == AXIS_MODES["duty"]:
            self.spd_loop.reset()
            self.duty_loop = 0
            self.flags.update(spd_sat=False, spd_windup=False, trq_sat=False)
        else:
            step = self.spd_loop.step(ref, self.speed << SPEED_REF_FORMAT.frac_bits,
                                      kp_spd, ki_spd)
            total = step.out + (trq_ff if mode == AXIS_MODES["position"] else 0)
            limit = self.out_limit
            self.duty_loop = max(-limit, min(limit, total))
            self.flags.update(spd_sat=step.sat, spd_windup=step.windup,
                              trq_sat=abs(total) > limit)
        duty = duty_cmd if mode == AXIS_MODES["duty"] else self.duty_loop
        return AxisState(speed=self.speed, speed_ref=ref, duty=duty if closed else 0,
                         spd_sat=self.flags["spd_sat"], spd_windup=self.flags["spd_windup"],
                         pos_sat=self.flags["pos_sat"], ff_sat=self.flags["ff_sat"],
                         trq_sat=self.flags["trq_sat"])


def random_program(seed, periods, *, gain_format, duty_max, max_step=40, feedforward=False):
    """Random stimulus for comparing an axis with :class:`AxisModel`: one dict per loop
    period (encoder move in counts, mode, enable, commands and gains), covering every mode,
    enable toggling, saturating gains and direction changes.

    With ``feedforward`` each period also sets ``ff_source``, ``ff_cmd``, ``ff_gain`` and
    ``trq_ff`` (every source, gains up to the format's largest, commands and command steps
    that clip the term and the sum, torque offsets up to twice the duty's limit), drawn from
    streams of their own: the other fields are the same as without."""
    import random

    rng = random.Random(seed)
    ff_rng = random.Random(seed + 0x5EED)
    trq_rng = random.Random(seed + 0x7A0)      # its own stream: the others' draws unchanged
    ff = dict(ff_source=FF_SOURCES["off"], ff_cmd=0, ff_gain=0, trq_ff=0)
    limit = SPEED_REF_FORMAT.max_raw
    program = []
    position = 0
    mode, enable = AXIS_MODES["position"], True
    kp_pos = gain_format.quantize("kp_pos", 2.4)
    kp_spd = gain_format.quantize("kp_spd", 3.17)
    ki_spd = gain_format.quantize("ki_spd", 0.05)
    pos_cmd = 0
    for k in range(periods):
        if rng.random() < 0.12:
            mode = rng.choice(list(AXIS_MODES.values()))
        if rng.random() < 0.08:
            enable = not enable
        if rng.random() < 0.1:
            kp_spd = rng.choice([0, gain_format.max_raw, rng.randint(0, gain_format.max_raw)])
            ki_spd = rng.choice([0, gain_format.max_raw, rng.randint(0, gain_format.max_raw >> 3)])
            kp_pos = rng.choice([gain_format.max_raw, rng.randint(0, gain_format.max_raw)])
        if rng.random() < 0.2:
            pos_cmd = rng.choice([rng.randint(-5000, 5000), rng.randint(-(1 << 30), 1 << 30)])
        if feedforward:
            if ff_rng.random() < 0.15:
                ff["ff_source"] = ff_rng.choice(list(FF_SOURCES.values()))
            if ff_rng.random() < 0.15:
                ff["ff_gain"] = ff_rng.choice([0, gain_format.max_raw,
                                               gain_format.quantize("ff_gain", 1.0),
                                               ff_rng.randint(0, gain_format.max_raw)])
            ff["ff_cmd"] = ff_rng.choice([ff_rng.randint(-(40 << 8), 40 << 8),
                                          ff_rng.randint(-limit, limit), limit, -limit])
            ff["trq_ff"] = trq_rng.choice([0, trq_rng.randint(-40, 40),
                                           trq_rng.randint(-2 * duty_max, 2 * duty_max)])
            if ff_rng.random() < 0.7:
                # A command near the position: the loop's output stays inside its limit and
                # the IC's difference is a moderate feedforward.
                pos_cmd = position + ff_rng.randint(-300, 300)
        delta = rng.randint(-max_step, max_step)
        position += delta
        program.append(dict(
            delta=delta, position=position, mode=mode, enable=enable, pos_cmd=pos_cmd,
            spd_cmd=rng.randint(-(40 << SPEED_REF_FORMAT.frac_bits), 40 << SPEED_REF_FORMAT.frac_bits),
            duty_cmd=rng.randint(-duty_max, duty_max),
            kp_pos=kp_pos, kp_spd=kp_spd, ki_spd=ki_spd, **ff))
    return program


def expected(axis, program):
    """The :class:`AxisState` after each period of ``program``."""
    model = AxisModel(axis)
    states = []
    for step in program:
        closed = step["enable"]
        model.pos_tick(position=step["position"], pos_cmd=step["pos_cmd"],
                       kp_pos=step["kp_pos"], closed=closed, mode=step["mode"],
                       ff_source=step.get("ff_source", FF_SOURCES["off"]),
                       ff_cmd=step.get("ff_cmd", 0), ff_gain=step.get("ff_gain", 0))
        states.append(model.speed_tick(position=step["position"], kp_spd=step["kp_spd"],
                                       ki_spd=step["ki_spd"], mode=step["mode"],
                                       spd_cmd=step["spd_cmd"], duty_cmd=step["duty_cmd"],
                                       closed=closed, trq_ff=step.get("trq_ff", 0)))
    return states
