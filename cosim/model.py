"""The IC's arithmetic in closed loop without its gateware: its bit-true models
(:class:`hdl.models.axis.AxisModel` per axis, :func:`hdl.models.ik.solve_raw` for the path's
points) on the plant, at the IC's tick instants, with the averaged modulator of the float
controller (``motion-ic run --controller model`` through :func:`cosim.run.run_model`, the sweeps'
``controller = "model"`` and :mod:`cosim.wordlength`).

The models equal the gateware per loop period and per IK request (the tests under
``tests/hdl``), so a model run is the IC's fixed-point arithmetic without the PWM's
switching and the bus: against ``--controller float`` it isolates the arithmetic, and it
runs in seconds where the gateware takes minutes. What it leaves out: the gates (the
modulator is averaged, dead band and diode conduction kept), the loops' latencies of a few
cycles within a tick, and the estimator's first difference after reset (a model starts
from the position it is reset to). Plan parameters that the models honour
(``speed_width``, ``angle_bits``) can differ from the built-in IC's.
"""

from collections import Counter

import numpy as np

from description.formats import GAIN_FORMAT, SPEED_REF_FORMAT
from description.regmap import AXIS_MODES, FF_SOURCES


__all__ = ["ModelCascade", "model_ik", "model_trajectory", "ik_plan"]


class ModelCascade:
    """The bit-true axis model (:class:`hdl.models.axis.AxisModel`) behind the interface of
    :class:`reference.float_controller.FloatCascade`, for :func:`cosim.run.run_cascades`:
    integer positions in, the IC's duty out, the gains and the feedforward written as the
    firmware writes them (rounded to their register formats)."""

    def __init__(self, axis, gains, *, feedforward="off", ff_gain=1.0, probe=None):
        from hdl.models.axis import AxisModel

        if feedforward not in FF_SOURCES:
            raise ValueError(f"feedforward must be one of {', '.join(FF_SOURCES)}, "
                             f"not {feedforward!r}")
        self.model = AxisModel(axis)
        self.kp_pos = GAIN_FORMAT.quantize("kp_pos", gains.kp_pos)
        self.kp_spd = GAIN_FORMAT.quantize("kp_spd", gains.kp_spd)
        self.ki_spd = GAIN_FORMAT.quantize("ki_spd", gains.ki_spd)
        self.ff_gain = GAIN_FORMAT.quantize("feedforward_gain", ff_gain)
        self.ff_source = FF_SOURCES[feedforward]
        #: Evaluations that saturated, by the gateware's event name (position ticks for
        #: ``pos_sat``/``ff_sat``/``ff_cmd_overflow``/``trq_ff_overflow``, speed ticks for
        #: the rest, ``ff_sat`` also when the torque feedforward's sum clipped).
        self.events = Counter()
        self._speed_fmt = axis.speed_estimator.speed_format
        self._trq_format = axis.pwm.duty_format
        if probe is not None:
            record = probe("")
            names = {"ff_src": "ff.src", "ff_term": "ff.term", "ff_total": "ff.total",
                     "speed_raw": "spd.speed_raw"}
            self.model.probe = lambda **values: record(
                **{names[k]: v for k, v in values.items()})
            self.model.pos_loop.probe = probe("pos.")
            self.model.spd_loop.probe = probe("spd.")
            self._ref_probe = probe("pos.")
            self._spd_probe = probe("spd.")
        else:
            self._ref_probe = self._spd_probe = None
        self.speed = 0
        self.reset()

    def reset(self, position=0):
        self.model.reset()
        self.model.previous = int(position)
        self.speed = 0
        self.trq_ff = 0

    def pos_tick(self, position, command, feedforward=0.0, torque=0.0):
        # TRQ_FF as the driver writes it, applied from the next speed tick.
        self.trq_ff, trq_over = self._trq_format.to_raw(float(torque))
        self.events["trq_ff_overflow"] += bool(trq_over)
        raw, over = SPEED_REF_FORMAT.to_raw(float(feedforward))
        m = self.model
        m.pos_tick(position=int(position), pos_cmd=int(command), kp_pos=self.kp_pos,
                   ff_source=self.ff_source, ff_cmd=raw, ff_gain=self.ff_gain)
        events = self.events
        events["ff_cmd_overflow"] += bool(over) and self.ff_source == FF_SOURCES["firmware"]
        events["pos_sat"] += m.flags["pos_sat"]
        events["ff_sat"] += m.flags["ff_sat"]
        if self._ref_probe is not None:
            self._ref_probe(speed_ref=m.p_out)
        return m.p_out

    def speed_tick(self, position):
        position = int(position)
        difference = position - self.model.previous
        state = self.model.speed_tick(position=position, kp_spd=self.kp_spd,
                                      ki_spd=self.ki_spd, mode=AXIS_MODES["position"],
                                      spd_cmd=0, duty_cmd=0, trq_ff=self.trq_ff)
        self.speed = state.speed
        events = self.events
        events["ff_sat"] += state.trq_sat
        events["spd_sat"] += state.spd_sat
        events["spd_windup"] += state.spd_windup
        events["spd_overflow"] += difference != state.speed
        if self._spd_probe is not None:
            self._spd_probe(speed=state.speed, duty=state.duty)
        return state.duty


def model_ik(ik_plan, elbow, probe=None):
    """``ik(pose) -> counts`` on the IK unit's bit-true model (the IC's IK unit's answers)."""
    from firmware_model.planner import PlannerError
    from hdl.models.ik import encode_pose, solve_raw

    def ik(pose):
        raw = encode_pose(ik_plan, tuple(float(v) for v in pose))
        answer = solve_raw(ik_plan, *raw, elbow=0 if elbow == 1 else 1, probe=probe)
        if answer.out_of_reach:
            raise PlannerError("out of reach")
        if any(answer.joint_limit):
            bad = [j.name for j, b in zip(ik_plan.robot.joints, answer.joint_limit) if b]
            raise PlannerError(f"joint limit on {', '.join(bad)}")
        return np.asarray(answer.counts, dtype=float)
    return ik


def model_trajectory(scenario, plan, *, angle_bits=None, ik=None, probe=None):
    """The scenario planned at ``plan``'s position rate, its Cartesian points solved by the
    IK unit's bit-true model (at ``angle_bits``, default the plan's) or by ``ik``."""
    from firmware_model.scenarios import build_trajectory

    if ik is None:
        ik = model_ik(ik_plan(plan, angle_bits), scenario.options.elbow, probe)
    return build_trajectory(scenario, rate_hz=plan.timer.pos_hz,
                            ik=ik if scenario.trajectory.kind != "step" else None,
                            robot=plan.robot)


def ik_plan(plan, angle_bits=None):
    """The :class:`hdl.ik.IKPlan` of ``plan``'s IK unit, at ``angle_bits`` if given."""
    from hdl.ik import IKPlan

    options = dict(plan.ik_options)
    if angle_bits is not None:
        options["angle_bits"] = angle_bits
    return IKPlan(plan.robot, **options)
