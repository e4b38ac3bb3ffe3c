"""``motion-ic wordlength``: the range every internal quantity of the loops and the IK takes
along closed-loop runs, the word each has now, a proposed word with a margin, and what the
proposals the gateware can be built with cost in accuracy and save in size.

How the ranges are taken
------------------------
Each scenario runs in closed loop on the plant with the IC's arithmetic in its bit-true
models (:class:`hdl.models.axis.AxisModel`, :func:`hdl.models.ik.solve_raw`, equal to the
gateware bit for bit per loop period and per IK request, see the tests under
``tests/hdl``), at the IC's tick instants and with the averaged modulator of
``motion-ic run --controller float`` (:func:`cosim.run.run_cascades`). The models report
every intermediate value through their probes; the loops' quantities are gathered over all
axes (and per axis in the JSON), the IK's over every point of the scenarios' paths.

What is proposed
----------------
For a quantity whose range was seen, the *bits seen* is the narrowest two's-complement word
that holds it; the proposal is that plus ``margin_bits``, never wider than today's word.
Two of the IC's words are plan parameters that the gateware and the models honour, and
their proposals are measured, not only stated:

* ``speed_width`` (:class:`description.plan.AxisPlan`), the speed estimate: proposed from
  the range of the position difference per speed period;
* ``angle_bits`` (:class:`hdl.ik.IKPlan`), the IK unit's internal angle precision, a
  precision, not a range: proposed as the fewest bits whose answers stay within
  ``ik_tolerance_counts`` encoder counts of the float IK (:mod:`reference.kinematics`) on
  every point of the scenarios.

Each measured proposal re-runs every scenario with the proposed word (loops and IK models
built from the proposed plan) and compares it with the float controller
(:func:`cosim.report.compare_runs`: joint and Cartesian difference, IK difference) beside
the same comparison at today's word; with ``synth`` the block the word sits in is
synthesised at both (``motion-ic synth --target intel``'s flow) and the ALUTs set side by
side. The other words are fixed by the loops' datapath (:mod:`hdl.loops`) or derived from
the IK's coarse reach test for every input it accepts, so their proposals are a report of
headroom: what a narrower word would have to hold on these runs.
"""

import time
from dataclasses import dataclass, replace

import numpy as np

from description.errors import MotionICError
from description.formats import COUNTS_WIDTH, GAIN_FORMAT, LENGTH_FORMAT, POSITION_FORMAT, \
    SPEED_REF_FORMAT
from description.plan import ICPlan
from description.robot import load_robot

from .model import ModelCascade, ik_plan as _ik_plan, model_trajectory
from .run import run_model


__all__ = ["WordlengthError", "Range", "signed_bits", "QUANTITIES", "ModelCascade",
           "measure_ranges", "ik_errors", "wordlength", "MARGIN_BITS", "IK_TOLERANCE_COUNTS"]

#: Default bits added to the bits seen.
MARGIN_BITS = 2
#: Default largest difference, in encoder counts, of an IK answer from the float IK that a
#: proposed ``angle_bits`` may give.
IK_TOLERANCE_COUNTS = 1.0
#: ``margin_bits`` accepted.
MARGIN_RANGE = range(0, 17)


class WordlengthError(MotionICError, ValueError):
    """A bad argument of :func:`wordlength`; the message names it and its range."""


def signed_bits(lo, hi):
    """The narrowest two's-complement width that holds every integer in ``[lo, hi]``."""
    lo, hi = int(lo), int(hi)
    if lo > hi:
        raise ValueError(f"lo ({lo}) must be <= hi ({hi})")
    need = 1
    if hi > 0:
        need = max(need, hi.bit_length() + 1)
    if lo < 0:
        need = max(need, (-lo - 1).bit_length() + 1)
    return need


class Range:
    """Smallest and largest value seen, and how many."""

    __slots__ = ("lo", "hi", "n")

    def __init__(self):
        self.lo, self.hi, self.n = None, None, 0

    def add(self, value):
        if self.n == 0:
            self.lo = self.hi = value
        elif value < self.lo:
            self.lo = value
        elif value > self.hi:
            self.hi = value
        self.n += 1

    def merge(self, other):
        if other.n:
            self.add(other.lo)
            self.add(other.hi)
            self.n += other.n - 2

    @property
    def bits(self):
        return signed_bits(self.lo, self.hi) if self.n else 0


class _Recorder:
    """Ranges by name; :meth:`probe` gives a model the callable it reports to."""

    def __init__(self):
        self.ranges = {}

    def probe(self, prefix):
        ranges = self.ranges

        def record(**values):
            for name, value in values.items():
                key = prefix + name
                r = ranges.get(key)
                if r is None:
                    r = ranges[key] = Range()
                r.add(value)
        return record


@dataclass(frozen=True)
class Quantity:
    """One internal word: its key (block ``.`` name), what it is, its width now from the
    plans, and the plan parameter that sets it (None: fixed by the datapath)."""

    key: str
    what: str
    width: object          # width(ic_plan, ik_plan) -> int
    knob: str | None = None

    @property
    def block(self):
        return self.key.split(".", 1)[0]


def _pos(attr):
    return lambda plan, ik: getattr(plan.axis.pos_loop, attr)


def _spd(attr):
    return lambda plan, ik: getattr(plan.axis.spd_loop, attr)


def _rounded(loop, total):
    return lambda plan, ik: total(plan, ik) - getattr(plan.axis, loop).shift + 1


def _acc(plan, ik):
    loop = plan.axis.spd_loop
    return max(loop.product_width, loop.integrator_limit.bit_length() + 1) + 2


def _spd_sum(plan, ik):
    return max(plan.axis.spd_loop.product_width, _acc(plan, ik)) + 1


_SRC_BITS = SPEED_REF_FORMAT.width + GAIN_FORMAT.frac_bits + 1

#: Every word measured, in the order of the table.
QUANTITIES = (
    Quantity("pos.error", "position error, command - position (counts)", _pos("error_width")),
    Quantity("pos.proportional", "Kp x error (product units)", _pos("product_width")),
    Quantity("pos.rounded", "P output rounded, before its clip (speed-reference LSB)",
             _rounded("pos_loop", _pos("product_width"))),
    Quantity("ff.src", "feedforward source, firmware FF_CMD or command difference",
             lambda plan, ik: _SRC_BITS),
    Quantity("ff.term", "feedforward term FF_GAIN x src, rounded, before its clip",
             lambda plan, ik: _SRC_BITS + GAIN_FORMAT.width + 1 - GAIN_FORMAT.frac_bits + 1),
    Quantity("ff.total", "P output + feedforward term, before the sum's clip",
             lambda plan, ik: SPEED_REF_FORMAT.width + 1),
    Quantity("pos.speed_ref", "speed reference (Q15.8, counts per speed period)",
             lambda plan, ik: SPEED_REF_FORMAT.width),
    Quantity("spd.speed_raw", "position difference per speed period, before saturation",
             lambda plan, ik: POSITION_FORMAT.width + 1),
    Quantity("spd.speed", "speed estimate (counts per speed period)",
             lambda plan, ik: plan.axis.speed_width, knob="speed_width"),
    Quantity("spd.error", "speed error, reference - speed (Q15.8)", _spd("error_width")),
    Quantity("spd.proportional", "Kp x error (product units)", _spd("product_width")),
    Quantity("spd.increment", "Ki x error (product units)", _spd("product_width")),
    Quantity("spd.integrator", "integrator after its clamp (product units)", _acc),
    Quantity("spd.sum", "proportional + integrator, before rounding", _spd_sum),
    Quantity("spd.rounded", "PI output rounded, before its clip (PWM counts)",
             _rounded("spd_loop", _spd_sum)),
    Quantity("spd.duty", "duty (PWM counts)", lambda plan, ik: plan.axis.duty_format.width),
    Quantity("ik.x", "target x, length format (mm, 16 fraction bits)",
             lambda plan, ik: ik.xy_width),
    Quantity("ik.y", "target y, length format", lambda plan, ik: ik.xy_width),
    Quantity("ik.rk", "K r, the base CORDIC's magnitude (RV-M1)",
             lambda plan, ik: getattr(ik, "rk_width", None)),
    Quantity("ik.zk", "K (z - h) (RV-M1)", lambda plan, ik: getattr(ik, "zk_width", None)),
    Quantity("ik.u", "wrist point u (RV-M1)", lambda plan, ik: getattr(ik, "u_width", None)),
    Quantity("ik.v", "wrist point v (RV-M1)", lambda plan, ik: getattr(ik, "v_width", None)),
    Quantity("ik.c", "C of the elbow triangle", lambda plan, ik: ik.c_width),
    Quantity("ik.radicand", "(2ab - C)(2ab + C), the square root's input (unsigned)",
             lambda plan, ik: 2 * ik.sqrt.width + 1),
    Quantity("ik.s_arm", "S, the root shifted to the arm CORDIC", lambda plan, ik: ik.xy_width),
    Quantity("ik.c_arm", "C shifted to the arm CORDIC", lambda plan, ik: ik.xy_width),
    Quantity("ik.b_arm", "C + 2a^2 shifted to the arm CORDIC", lambda plan, ik: ik.xy_width),
    Quantity("ik.cordic_x", "CORDIC x word, every micro-rotation",
             lambda plan, ik: ik.cordic.internal_width),
    Quantity("ik.cordic_y", "CORDIC y word, every micro-rotation",
             lambda plan, ik: ik.cordic.internal_width),
    Quantity("ik.cordic_z", "CORDIC angle accumulator", lambda plan, ik: ik.cordic.z_width),
    Quantity("ik.angle", "joint angle (binary angle, angle_bits)",
             lambda plan, ik: ik.angle_bits, knob="angle_bits"),
    Quantity("ik.counts", "joint target in encoder counts", lambda plan, ik: COUNTS_WIDTH),
)


def _poses(scenario, plan):
    """The Cartesian points the scenario's IK solves (none for a step), with the float
    IK's counts of each."""
    from firmware_model.planner import float_ik

    if scenario.trajectory.kind == "step":
        return [], []
    reference = float_ik(plan.robot, scenario.options.elbow)
    poses, counts = [], []

    def ik(pose):
        c = reference(pose)
        poses.append(tuple(float(v) for v in pose))
        counts.append(np.asarray(c, dtype=float))
        return c
    model_trajectory(scenario, plan, ik=ik)
    return poses, counts


def _model_run(scenario, plan, options, probe=None, angle_bits=None, recorder_ik=None):
    return run_model(scenario, options, plan=plan, angle_bits=angle_bits, probe=probe,
                     ik_probe=recorder_ik.probe("ik.") if recorder_ik is not None else None)


def _plan_of(scenario, **axis_kwargs):
    robot = load_robot(scenario.robot)
    return ICPlan.build(robot=robot, **axis_kwargs)


def measure_ranges(scenarios, options):
    """Run each scenario on the models with every probe; returns ``(ranges, per_axis,
    per_scenario, runs)``: the ranges over everything, the loops' ranges per axis, per
    scenario the saturation counts, and the model and float runs (for the comparisons)."""
    from cosim.run import run_scenario

    total = _Recorder()
    axes = {}
    per_scenario = {}
    runs = {}
    for scenario in scenarios:
        plan = _plan_of(scenario)
        loops = {}

        def probe(n, loops=loops):
            rec = loops.setdefault(n, _Recorder())
            return rec.probe
        ik_rec = _Recorder()
        model = _model_run(scenario, plan, options, probe=probe, recorder_ik=ik_rec)
        flt = run_scenario(scenario, replace(options, controller="float"))
        runs[scenario.name] = (plan, model, flt)
        for n, rec in loops.items():
            dest = axes.setdefault(n, _Recorder()).ranges
            for key, r in rec.ranges.items():
                dest.setdefault(key, Range()).merge(r)
                total.ranges.setdefault(key, Range()).merge(r)
        for key, r in ik_rec.ranges.items():
            total.ranges.setdefault(key, Range()).merge(r)
        per_scenario[scenario.name] = _saturations(plan, model)
    return total.ranges, {n: rec.ranges for n, rec in sorted(axes.items())}, per_scenario, runs


def _saturations(plan, model):
    """Per scenario and joint: the evaluations whose result saturated (the gateware's events:
    ``pos_sat``, ``ff_sat``, ``ff_cmd_overflow`` per position tick; ``spd_sat``,
    ``spd_windup``, ``spd_overflow`` per speed tick), those that happened."""
    names = plan.robot.joint_names
    return {f"{names[n]}.{event}": count for n, events in enumerate(model.events)
            for event, count in sorted(events.items()) if count}


def ik_errors(plan, points, angle_bits):
    """Largest ``|IK model - float IK|`` per joint (counts) at ``angle_bits`` over
    ``points``: ``(pose, float IK counts, elbow port)`` triples."""
    from hdl.models.ik import encode_pose, solve_raw

    ik_plan = _ik_plan(plan, angle_bits)
    worst = np.zeros(plan.n_axes)
    for pose, want, elbow in points:
        answer = solve_raw(ik_plan, *encode_pose(ik_plan, pose), elbow=elbow)
        worst = np.maximum(worst, np.abs(np.asarray(answer.counts, float) - want))
    return worst


def _check(scenarios, margin_bits, ik_tolerance_counts):
    scenarios = list(scenarios)
    if not scenarios:
        raise WordlengthError("scenarios must name at least one scenario")
    if isinstance(margin_bits, bool) or not isinstance(margin_bits, int) \
            or margin_bits not in MARGIN_RANGE:
        raise WordlengthError(f"margin_bits must be an integer in [{MARGIN_RANGE.start}, "
                              f"{MARGIN_RANGE.stop - 1}], not {margin_bits!r}")
    if isinstance(ik_tolerance_counts, bool) or not isinstance(ik_tolerance_counts, (int, float)) \
            or not 0 < ik_tolerance_counts <= 1000:
        raise WordlengthError(f"ik_tolerance_counts must be a number of encoder counts in "
                              f"(0, 1000], not {ik_tolerance_counts!r}")
    robots = {s.robot for s in scenarios}
    if len(robots) > 1:
        raise WordlengthError(f"scenarios must share one robot (their words are one IC's), "
                              f"not {', '.join(sorted(map(str, robots)))}")
    for s in scenarios:
        if s.options.current_loop:
            raise WordlengthError(f"scenario {s.name!r}: current_loop scenarios are not "
                                  f"measured (the axis model covers the position and speed "
                                  f"cascade)")
    return scenarios


def fraction_bits(key, plan):
    """Fraction bits of a loop word (its raw value times ``2**-frac`` is the value in the
    loop's units), or None for the IK's words, which are scaled raw words."""
    pos, spd = plan.axis.pos_loop, plan.axis.spd_loop
    gain = GAIN_FORMAT.frac_bits
    ref = SPEED_REF_FORMAT.frac_bits
    table = {
        "pos.error": pos.in_format.frac_bits, "pos.proportional": pos.in_format.frac_bits + gain,
        "pos.rounded": pos.out_frac_bits, "ff.src": ref, "ff.term": ref, "ff.total": ref,
        "pos.speed_ref": ref, "spd.speed_raw": 0, "spd.speed": 0,
        "spd.error": spd.in_format.frac_bits, "spd.proportional": spd.in_format.frac_bits + gain,
        "spd.increment": spd.in_format.frac_bits + gain,
        "spd.integrator": spd.in_format.frac_bits + gain,
        "spd.sum": spd.in_format.frac_bits + gain, "spd.rounded": spd.out_frac_bits,
        "spd.duty": spd.out_frac_bits, "ik.x": LENGTH_FORMAT.frac_bits,
        "ik.y": LENGTH_FORMAT.frac_bits,
    }
    return table.get(key)


def format_name(width, frac, *, signed=True):
    """``Qm.n`` (``UQm.n``) of a ``width``-bit word with ``frac`` fraction bits; ``N bits``
    for a raw word (``frac`` None)."""
    if frac is None:
        return f"{width} bits" + ("" if signed else " unsigned")
    return f"{'' if signed else 'U'}Q{width - frac - (1 if signed else 0)}.{frac}"


def _table(ranges, per_axis, plan, ik_plan, margin_bits):
    rows = []
    for q in QUANTITIES:
        now = q.width(plan, ik_plan)
        if now is None:
            continue
        r = ranges.get(q.key)
        frac = fraction_bits(q.key, plan)
        row = {"quantity": q.key, "block": q.block, "what": q.what, "width_now": now,
               "frac_bits": frac, "format_now": format_name(now, frac), "knob": q.knob}
        if r is None or r.n == 0:
            row.update(lo=None, hi=None, samples=0, bits_seen=None, headroom_bits=None,
                       proposed_width=now)
        else:
            bits = r.bits
            row.update(lo=int(r.lo), hi=int(r.hi), samples=r.n, bits_seen=bits,
                       headroom_bits=now - bits, proposed_width=min(now, bits + margin_bits))
            if q.block != "ik":
                row["per_axis"] = [
                    {"lo": int(a[q.key].lo), "hi": int(a[q.key].hi), "bits_seen": a[q.key].bits}
                    if q.key in a else None for a in per_axis.values()]
        row["format_proposed"] = format_name(row["proposed_width"], frac)
        rows.append(row)
    return rows


def _compare(model, flt):
    from cosim.report import compare_runs

    c = compare_runs(model, flt, hdl_plan=model.trajectory, float_ik_plan=flt.trajectory)
    return {k: c[k] for k in ("max_joint_diff_counts", "max_cartesian_diff_mm",
                              "rms_cartesian_diff_mm", "ik_max_diff_counts", "ik_max_diff_mm")} \
        | {"max_cartesian_error_mm": c["hdl"]["max_cartesian_error_mm"],
           "max_path_deviation_mm": c["hdl"]["max_path_deviation_mm"],
           "joints_diff_counts": [j["max_diff_counts"] for j in c["joints"]]}


def _size(blocks):
    from cosim.synth import synth

    result = synth("intel", blocks=blocks)
    return {name: {"aluts": b["aluts"], "dsps": b["dsps"], "ffs": b["ffs"]}
            for name, b in result["blocks"].items()}


def _servo_factory(n_axes, speed_width):
    def make():
        from hdl.top import MotionIC
        return MotionIC(plan=ICPlan.build(n_axes, speed_width=speed_width))
    return make


def _ik_factory(plan, angle_bits):
    def make():
        from hdl.ik_folded import ik_unit
        return ik_unit(plan.robot, plan.ik_variant,
                       **{**plan.ik_options, "angle_bits": angle_bits})
    return make


def wordlength(scenarios, *, margin_bits=MARGIN_BITS, ik_tolerance_counts=IK_TOLERANCE_COUNTS,
               synth=True, options=None, log=None, pareto_bits=None, plot=None):
    """Measure the ranges over ``scenarios``, propose words, and measure the proposals the
    plans can build (see the module docstring).

    Parameters
    ----------
    scenarios : sequence of firmware_model.scenarios.Scenario
        One robot's, without the current loop.
    margin_bits : int
        Bits added to the bits seen, 0 ... 16.
    ik_tolerance_counts : float
        Largest IK difference from the float IK (counts) a proposed ``angle_bits`` may give.
    synth : bool
        Synthesise the servo part and the IK unit at today's and the proposed words (a few
        minutes each with yosys).
    options : cosim.run.RunOptions, optional
        Duration, settle, quantum of the runs.
    log : callable, optional
        ``log(message)`` for progress.
    pareto_bits : sequence of int, optional
        ``angle_bits`` values (16 ... 30) to set side by side: the IK's error, the closed
        loop's difference from the float controller and (with ``synth``) the IK unit's
        ALUTs at each, the word-length sweep's Pareto front.
    plot : path, optional
        With ``pareto_bits``: write the Pareto plot (ALUTs against the IK's error) there.

    Returns
    -------
    dict
        ``scenarios``, ``margin_bits``, ``quantities`` (one row per word: range seen, bits
        seen, width now, headroom, proposed width, knob; per axis for the loops'),
        ``saturations`` per scenario, ``proposals`` (per knob: now, proposed, the accuracy
        of both per scenario against the float controller, the IK error per angle_bits,
        and with ``synth`` the ALUTs of both), ``wall_s``.
    """
    from cosim.run import RunOptions

    scenarios = _check(scenarios, margin_bits, ik_tolerance_counts)
    pareto_bits = _check_bits(pareto_bits)
    if plot is not None and not pareto_bits:
        raise WordlengthError("plot needs pareto_bits (the angle_bits to set side by side)")
    options = options or RunOptions(progress=False)
    log = log or (lambda message: None)
    t0 = time.perf_counter()
    log(f"ranges: {', '.join(s.name for s in scenarios)} on the bit-true models")
    ranges, per_axis, saturations, runs = measure_ranges(scenarios, options)
    plan = next(iter(runs.values()))[0]
    ik_plan = _ik_plan(plan)
    rows = _table(ranges, per_axis, plan, ik_plan, margin_bits)
    proposals = []

    # speed_width: the estimate must hold the position difference per speed period.
    raw = ranges.get("spd.speed_raw")
    now_w = plan.axis.speed_width
    want_w = min(now_w, max(2, (raw.bits if raw is not None else 2) + margin_bits))
    proposals.append(_measure_knob("speed_width", now_w, want_w, scenarios, runs, options, log,
                                   lambda s, w: (_plan_of(s, speed_width=w), None)))

    # angle_bits: the fewest bits whose IK stays within the tolerance on every point.
    now_b = ik_plan.angle_bits
    points = []
    for scenario in scenarios:
        poses, counts = _poses(scenario, plan)
        port = 0 if scenario.options.elbow == 1 else 1
        points += [(p, c, port) for p, c in zip(poses, counts)]
    curve = {}
    want_b = now_b
    if points:
        log(f"angle_bits: IK of {len(points)} points at {now_b} bits and fewer")
        for bits in range(now_b, 15, -1):
            worst = float(np.max(ik_errors(plan, points, bits)))
            curve[bits] = worst
            if worst > ik_tolerance_counts:
                break
            want_b = bits
    knob = _measure_knob("angle_bits", now_b, want_b, scenarios, runs, options, log,
                         lambda s, b: (runs[s.name][0], b))
    knob["ik_points"] = len(points)
    knob["ik_tolerance_counts"] = ik_tolerance_counts
    knob["ik_max_diff_counts_by_bits"] = {str(b): round(e, 4) for b, e in sorted(curve.items())}
    proposals.append(knob)

    pareto = None
    if pareto_bits:
        pareto = _pareto(pareto_bits, scenarios, runs, plan, points, options, synth, log)
        if plot is not None:
            _pareto_plot(pareto, plot, plan.robot.name, now_b, want_b)

    if synth:
        log("synthesis: servo part and IK unit at today's and the proposed words")
        blocks = [(f"servo_speed_width_{w}", _servo_factory(plan.n_axes, w))
                  for w in sorted({now_w, want_w}, reverse=True)]
        blocks += [(f"ik_angle_bits_{b}", _ik_factory(plan, b))
                   for b in sorted({now_b, want_b}, reverse=True)]
        size = _size(blocks)
        for knob, block, now, want in ((proposals[0], "servo_speed_width_", now_w, want_w),
                                       (proposals[1], "ik_angle_bits_", now_b, want_b)):
            a, b = size[f"{block}{now}"], size[f"{block}{want}"]
            knob["size"] = {"block": "servo" if block.startswith("servo") else "ik_" +
                            plan.robot.name, "now": a, "proposed": b,
                            "aluts_saved": a["aluts"] - b["aluts"],
                            "dsps_saved": a["dsps"] - b["dsps"]}
    out = {"scenarios": [s.name for s in scenarios], "robot": plan.robot.name,
           "margin_bits": margin_bits, "quantities": rows, "saturations": saturations,
           "proposals": proposals}
    if pareto is not None:
        out["pareto"] = pareto
        if plot is not None:
            out["plot"] = str(plot)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def _check_bits(bits):
    if bits is None:
        return []
    try:
        bits = sorted({b for b in bits})
    except TypeError:
        raise WordlengthError(f"pareto_bits must be a list of integers, not {bits!r}") from None
    for b in bits:
        if isinstance(b, bool) or not isinstance(b, int) or not 16 <= b <= 30:
            raise WordlengthError(f"pareto_bits: angle_bits must be integers in [16, 30], "
                                  f"not {b!r}")
    return bits


def _pareto(bits_list, scenarios, runs, plan, points, options, synth, log):
    """Per ``angle_bits``: the IK's largest error (counts) over the scenarios' points, the
    closed loop's largest joint and Cartesian difference from the float controller, and with
    ``synth`` the IK unit's ALUTs and DSP blocks."""
    rows = []
    for bits in bits_list:
        log(f"pareto: angle_bits = {bits}")
        row = {"angle_bits": bits,
               "ik_max_diff_counts": float(np.max(ik_errors(plan, points, bits)))
               if points else 0.0}
        joint, cart = 0.0, 0.0
        for scenario in scenarios:
            flt = runs[scenario.name][2]
            c = _compare(_model_run(scenario, plan, options, angle_bits=bits), flt)
            joint = max(joint, c["max_joint_diff_counts"])
            cart = max(cart, c["max_cartesian_diff_mm"])
        row.update(max_joint_diff_counts=joint, max_cartesian_diff_mm=cart)
        rows.append(row)
    if synth:
        size = _size([(f"ik_angle_bits_{b}", _ik_factory(plan, b)) for b in bits_list])
        for row in rows:
            cells = size[f"ik_angle_bits_{row['angle_bits']}"]
            row.update(aluts=cells["aluts"], dsps=cells["dsps"])
    # A point is on the front when no other is as small and as accurate, and better in one.
    for row in rows:
        row["pareto_front"] = "aluts" not in row or not any(
            o["aluts"] <= row["aluts"] and o["ik_max_diff_counts"] <= row["ik_max_diff_counts"]
            and (o["aluts"], o["ik_max_diff_counts"]) != (row["aluts"],
                                                         row["ik_max_diff_counts"])
            for o in rows)
    return rows


def _pareto_plot(rows, path, robot, now, proposed):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sized = "aluts" in rows[0]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    x = [r["aluts"] if sized else r["angle_bits"] for r in rows]
    y = [r["ik_max_diff_counts"] for r in rows]
    ax.plot(x, y, "o-", color="tab:blue", label="IK vs float IK (max, counts)")
    for r, xi, yi in zip(rows, x, y):
        mark = " (now)" if r["angle_bits"] == now else \
            " (proposed)" if r["angle_bits"] == proposed else ""
        ax.annotate(f"{r['angle_bits']}{mark}", (xi, yi), textcoords="offset points",
                    xytext=(4, 4), fontsize=8)
    ax.set_xlabel(f"IK unit ({robot}, pipelined), yosys ALUTs" if sized else "angle_bits")
    ax.set_ylabel("max |IK - float IK|, encoder counts")
    ax2 = ax.twinx()
    ax2.plot(x, [r["max_cartesian_diff_mm"] for r in rows], "s--", color="tab:red",
             label="closed loop vs float (max, mm)")
    ax2.set_ylabel("closed loop vs float controller, max Cartesian diff (mm)")
    ax.set_title("IK angle precision: size against accuracy")
    lines = ax.get_legend_handles_labels(), ax2.get_legend_handles_labels()
    ax.legend(lines[0][0] + lines[1][0], lines[0][1] + lines[1][1], fontsize=8, loc="upper right")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _measure_knob(name, now, want, scenarios, runs, options, log, build):
    """Accuracy against the float controller at today's word and at the proposed one."""
    out = {"knob": name, "now": now, "proposed": want, "accuracy": {}}
    for scenario in scenarios:
        plan, model, flt = runs[scenario.name]
        entry = {"now": _compare(model, flt)}
        if want != now:
            log(f"{name} = {want}: {scenario.name} on the models")
            proposed_plan, bits = build(scenario, want)
            if name == "angle_bits":
                again = _model_run(scenario, proposed_plan, options, angle_bits=bits)
            else:
                again = _model_run(scenario, proposed_plan, options)
            entry["proposed"] = _compare(again, flt)
        else:
            entry["proposed"] = entry["now"]
        out["accuracy"][scenario.name] = entry
    return out
