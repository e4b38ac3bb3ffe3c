"""``motion-ic report``: the IC's fixed-point gateware against the float64 controller.

For every scenario three things are run or planned:

1. the gateware in closed loop, its Cartesian points solved by the IC's IK unit;
2. the float cascade in closed loop on the *same* position commands, so the difference
   between 1 and 2 is the controller's arithmetic alone (loop rounding, integer duty,
   duty latched at the carrier bottom against an ideal modulator);
3. the same scenario planned with the float IK reference, whose difference from the IC's
   plan is the IK unit's error (in counts, and in mm through the float FK);
4. the IC's bit-true models in closed loop (``--controller model``, the position and speed
   cascade): the gateware's arithmetic without its gates, on the float controller's
   averaged modulator. Its difference from 2 is the arithmetic alone, which the bound is
   derived from; what 1 adds to it is the switched bridge, the loops' latencies within a
   tick and the coupling's quantum.
"""

import json
import math
import multiprocessing
from pathlib import Path

import numpy as np

from reference import kinematics
from description.robot import load_robot
from description.plan import ICPlan

from .outputs import summarize, write_plots, write_trace
from .run import RunOptions, float_plan, run_model, run_scenario


__all__ = ["compare_runs", "build_report", "controller_bound", "position_bound"]


def controller_bound(plan):
    """What the formats allow the two controllers to differ by in one evaluation.

    Returns a dict: half an LSB of the speed reference (counts per speed period), of the
    duty (PWM counts) and the duty's share of the DC link (V), the position quantum (one
    encoder count, both read the same encoder).
    """
    axis = plan.axis
    ref_lsb = 2.0 ** -axis.pos_loop.out_frac_bits
    return {
        "speed_ref_half_lsb": ref_lsb / 2,
        "duty_half_lsb_counts": 0.5,
        "duty_half_lsb_fraction": 0.5 / axis.pwm.duty_max,
        "encoder_count": 1,
    }


def position_bound(plan, *, feedforward=None):
    """Per joint, how far the two controllers' positions may drift apart, counts.

    Both read the same encoder, so their positions are equal counts until the plants drift
    by a fraction of a count; from then on a count may be seen one tick earlier by one
    controller than by the other, which shifts its loop's response by up to one
    position-loop period. At the commanded peak speed ``v`` that is ``v / rate`` counts, on
    top of the one-count limit cycle of the integer position loop: ``1 + v / rate``.

    With speed feedforward (``feedforward``: one ``(ff_gain, kp_pos)`` pair of register
    values per joint, the position loop's effective gain ``Gp = kp_pos 2**scale_log2``) the
    fixed-point speed reference carries two more roundings: the firmware's speed to the
    Q15.8 ``FF_CMD`` (half an LSB, times the gain) and the term to the speed reference's
    LSB (half of one). That speed offset of at most ``(ff_gain + 1) / 2`` LSB is what the
    position loop must hold against, which it does with an error of that offset over
    ``Gp``: the bound grows by its ceiling.

    With the firmware's friction feedforward (``feedforward["friction"]``: one
    ``(kp_spd, ki_spd)`` pair per joint, ``feedforward["spd_scale"]`` the speed loop's
    ``2**scale_log2``) the IC's ``TRQ_FF`` is the float offset rounded to a whole duty (or
    current) count, so the two speed loops' outputs differ by up to half a count, and the
    error flips with the offset's sign at each reversal: a step of up to one count. The
    speed loop's integrator takes such a step up in ``1 / Ki`` counts of accumulated
    position error (``Ki = ki_spd * spd_scale``: output counts per count), or without an
    integrator the position loop holds it with ``1 / (Kp Gp)``: the bound grows by its
    ceiling.
    """
    speed = np.max(np.abs(np.diff(plan.counts, axis=0)), axis=0) if len(plan.counts) > 1 \
        else np.zeros(plan.dof)
    bound = 1.0 + np.ceil(speed)
    if feedforward is not None:
        lsb, scale = feedforward["lsb"], feedforward["scale"]
        extra = [math.ceil((g + 1) / 2 * lsb / (kp * scale)) if kp > 0 else 0
                 for g, kp in feedforward["gains"]]
        bound = bound + np.array(extra, dtype=float)
        friction = feedforward.get("friction")
        if friction:
            spd_scale = feedforward["spd_scale"]
            steps = []
            for (kp_s, ki_s), (_, kp) in zip(friction, feedforward["gains"]):
                if ki_s > 0:
                    steps.append(math.ceil(1.0 / (ki_s * spd_scale)))
                elif kp_s > 0 and kp > 0:
                    steps.append(math.ceil(1.0 / (kp_s * spd_scale * kp * scale)))
                else:
                    steps.append(0)
            bound = bound + np.array(steps, dtype=float)
    return bound


def _ff_bound_inputs(scenario, ic_plan):
    """:func:`position_bound`'s ``feedforward`` argument for a scenario (None without)."""
    if scenario.options.feedforward == "off":
        return None
    axis = ic_plan.axis
    o = scenario.options
    friction = (o.feedforward == "firmware" and o.friction_feedforward)
    return {"lsb": 2.0 ** -axis.pos_loop.out_frac_bits, "scale": 2.0 ** axis.pos_scale_log2,
            "gains": [(o.feedforward_gain, g.kp_pos) for g in scenario.gains],
            "spd_scale": 2.0 ** axis.spd_scale_log2,
            "friction": ([(g.kp_spd, g.ki_spd) for g in scenario.gains] if friction
                         else None)}


def compare_runs(hdl, flt, *, hdl_plan, float_ik_plan, ic_plan=None):
    """Figures of one scenario: gateware vs float controller, and IC IK vs float IK."""
    robot = hdl.trace.robot
    a, b = hdl.trace.arrays(), flt.trace.arrays()
    n = min(len(a["t"]), len(b["t"]))
    keep = a["t"][:n] >= 0
    dpos = a["pos"][:n][keep] - b["pos"][:n][keep]
    dcart = np.linalg.norm(a["xyz"][:n][keep] - b["xyz"][:n][keep], axis=1)
    m = min(len(hdl_plan.counts), len(float_ik_plan.counts))
    dik = hdl_plan.counts[:m] - float_ik_plan.counts[:m]
    cpu = np.array([j.counts_per_joint_unit for j in robot.joints])
    ik_mm = np.linalg.norm(kinematics.tool_position(robot, hdl_plan.counts[:m] / cpu)
                           - kinematics.tool_position(robot, float_ik_plan.counts[:m] / cpu),
                           axis=1) * 1e3
    bounds = position_bound(hdl_plan, feedforward=None if ic_plan is None
                            else _ff_bound_inputs(hdl.scenario, ic_plan))
    joints = []
    for i, joint in enumerate(robot.joints):
        d = dpos[:, i]
        joints.append({
            "name": joint.name,
            "max_diff_counts": float(np.max(np.abs(d))) if d.size else 0.0,
            "rms_diff_counts": float(np.sqrt(np.mean(d ** 2))) if d.size else 0.0,
            "bound_counts": float(bounds[i]),
            "ik_max_diff_counts": float(np.max(np.abs(dik[:, i]))) if m else 0.0,
        })
    return {
        "scenario": hdl.scenario.name,
        "feedforward": hdl.scenario.options.feedforward,
        "joints": joints,
        "max_joint_diff_counts": max(j["max_diff_counts"] for j in joints),
        "within_bound": all(j["max_diff_counts"] <= j["bound_counts"] for j in joints),
        "max_cartesian_diff_mm": float(dcart.max()) if dcart.size else 0.0,
        "rms_cartesian_diff_mm": float(np.sqrt(np.mean(dcart ** 2))) if dcart.size else 0.0,
        "ik_max_diff_counts": max(j["ik_max_diff_counts"] for j in joints),
        "ik_max_diff_mm": float(ik_mm.max()) if m else 0.0,
        "hdl": summarize(hdl.trace),
        "float": summarize(flt.trace),
        "hdl_faults_seen": dict(sorted(hdl.faults.items())),
        "hdl_wall_s": round(hdl.wall_s, 2),
        "hdl_cycles_per_s": round(hdl.cycles_per_s),
    }


def _difference_plot(hdl, flt, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = hdl.trace.arrays(), flt.trace.arrays()
    n = min(len(a["t"]), len(b["t"]))
    names = [j.name for j in hdl.trace.robot.joints]
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.7 * len(names) + 0.6), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(a["t"][:n], a["pos"][:n, i] - b["pos"][:n, i], lw=1)
        ax.set_ylabel(f"{names[i]}, counts")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{title}: gateware minus float controller, joint position")
    axes[-1].set_xlabel("time, s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_report(scenarios, out_dir, *, options=RunOptions(progress=False, modulator="switched"),
                 feedforward=None,
                 jobs=1):
    """Run every scenario both ways; write ``report.md``, ``report.json`` and the figures.

    ``feedforward``: the feedforward modes to run each scenario with (default: the
    scenario's own); each gives a section of its own, named ``scenario`` for the first
    mode and ``scenario-ff-MODE`` after it. ``jobs``: how many of those runs go at once,
    each in a process of its own (the compiled model is built once, then loaded from the
    cache by each); the report is the same for any ``jobs``.

    Returns the report as a dict.
    """
    from concurrent.futures import ProcessPoolExecutor
    from dataclasses import replace

    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1, not {jobs!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = []
    for scenario in scenarios:
        for mode in feedforward or (scenario.options.feedforward,):
            runs.append(replace(scenario, options=replace(scenario.options, feedforward=mode)))
    if jobs == 1 or len(runs) == 1:
        done = [_report_run(scenario, options, out_dir) for scenario in runs]
    else:
        # Build (or load) the model here first, so that the workers only load it.
        from .engines import choose_engine
        if options.engine != "amaranth":
            for current_loop in sorted({s.options.current_loop for s in runs}):
                robot = load_robot(runs[0].robot)
                choose_engine(options.engine)(ICPlan.build(
                    robot=robot, current_loop=current_loop, clk_freq=options.clk_freq)).close()
        # Fresh interpreters, not forks of this one with its engine's threads and handles.
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(runs)), mp_context=context) as pool:
            futures = [pool.submit(_report_run, scenario, options, out_dir)
                       for scenario in runs]
            done = [f.result() for f in futures]
    sections = [section for section, _, _ in done]
    figures = {label: files for _, label, files in done}
    bound = _first_bound(runs, options)
    report = {"bound": bound, "modulator": options.modulator, "scenarios": sections,
              "figures": figures}
    (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out_dir / "report.md").write_text(_markdown(report))
    return report


def _first_bound(runs, options):
    """:func:`controller_bound` of the first run's IC (the report's header)."""
    robot = load_robot(runs[0].robot)
    return controller_bound(ICPlan.build(robot=robot,
                                         current_loop=runs[0].options.current_loop,
                                         clk_freq=options.clk_freq))


def _report_run(scenario, options, out_dir):
    """One section of the report: the gateware and the float cascade on ``scenario``, their
    traces and figures written under ``out_dir``. Returns ``(section, label, figures)``."""
    from dataclasses import replace

    robot = load_robot(scenario.robot)
    ic_plan = ICPlan.build(robot=robot, current_loop=scenario.options.current_loop,
                           clk_freq=options.clk_freq)
    hdl = run_scenario(scenario, replace(options, controller="hdl"))
    flt = run_scenario(scenario, replace(options, controller="float"),
                       trajectory=hdl.trajectory)
    float_ik_plan = float_plan(scenario, robot, ic_plan)
    label = _label(scenario)
    figures_dir = out_dir / label
    figures_dir.mkdir(exist_ok=True)
    write_trace(hdl.trace, figures_dir / "traces_hdl.csv")
    write_trace(flt.trace, figures_dir / "traces_float.csv")
    files = write_plots(hdl.trace, figures_dir, title=f"{scenario.name} (gateware)")
    files.append(_difference_plot(hdl, flt, figures_dir / "difference.png", label))
    section = compare_runs(hdl, flt, hdl_plan=hdl.trajectory, float_ik_plan=float_ik_plan,
                           ic_plan=ic_plan)
    section["label"] = label
    section["modulator"] = options.modulator
    section["models"] = (None if scenario.options.current_loop
                         else _models_section(scenario, options, hdl, flt, ic_plan))
    return section, label, [str(p.relative_to(out_dir)) for p in files]


def _models_section(scenario, options, hdl, flt, ic_plan):
    """The bit-true models in closed loop against the float run (which follows the IC's
    commands, and so the models' own: the IK unit's model answers as the IK unit does)."""
    from dataclasses import replace

    model = run_model(scenario, replace(options, controller="model"))
    same_plan = bool(np.array_equal(model.trajectory.counts, hdl.trajectory.counts))
    c = compare_runs(model, flt, hdl_plan=model.trajectory, float_ik_plan=flt.trajectory,
                     ic_plan=ic_plan)
    return {"same_commands_as_the_ic": same_plan,
            "max_joint_diff_counts": c["max_joint_diff_counts"],
            "joints_max_diff_counts": [j["max_diff_counts"] for j in c["joints"]],
            "within_bound": c["within_bound"],
            "max_cartesian_diff_mm": c["max_cartesian_diff_mm"],
            "max_tracking_error_mm": c["hdl"]["max_cartesian_error_mm"]}


def _label(scenario):
    """A report section's name: the scenario, with its feedforward mode unless off."""
    mode = scenario.options.feedforward
    return scenario.name if mode == "off" else f"{scenario.name}-ff-{mode}"


_MODULATOR_TEXT = {
    "switched": "the IC's own pulses, from a float model of their timing "
                "(`reference/modulator.py`, `--modulator switched`), so the bridges see the "
                "same voltage within each carrier period",
    "averaged": "an ideal averaged one (`--modulator averaged`), each carrier period's mean "
                "voltage at once",
}


def _markdown(report):
    b = report["bound"]
    lines = [
        "# Fixed-point gateware vs float64 controller",
        "",
        "Both controllers run the same cascade (same gains, limits, anti-windup rule and tick "
        "instants) on the same plant and follow the same position commands (those the IC's IK "
        "unit planned). What separates them, per evaluation: the position loop rounds its speed "
        f"reference to {b['speed_ref_half_lsb']:g} counts/speed period, the speed loop rounds "
        f"the duty to {b['duty_half_lsb_counts']} PWM count ({b['duty_half_lsb_fraction']:.2e} "
        "of the DC link). Both PWMs take the duty at the carrier bottom; the float path's "
        f"modulator is {_MODULATOR_TEXT[report['modulator']]}. Both read the same encoder, "
        "whose count "
        f"({b['encoder_count']}) is the position quantum: a difference of a few counts is the "
        "limit cycles of the integer position loop landing differently. Once the plants have "
        "drifted by a fraction of a count, one controller may see a count a tick before the "
        "other, which shifts its response by up to one position-loop period: the stated bound "
        "per joint is 1 + v/rate counts, v the joint's peak commanded speed and rate the "
        "position-loop rate (762.9 Hz). With speed feedforward the speed reference carries two "
        "more roundings (the firmware's speed to FF_CMD, the term to the speed reference's LSB), "
        "a speed offset of at most (ff_gain + 1)/2 LSB that the position loop holds with an "
        "error of that offset over its gain: the bound grows by its ceiling. The last column "
        "runs the IC's bit-true models in closed loop on the float path's modulator "
        "(`--controller model`): the arithmetic alone, which the bound is derived from; the "
        "gateware's difference adds the loops' latencies of a few cycles, the encoder's edges "
        "at their cycle rather than at a quantum's start"
        + (", and the pulses of the switched bridge against their average"
           if report["modulator"] == "averaged" else "") + ".",
        "",
        "| scenario | max joint diff (counts) | rms (counts, worst joint) | max Cartesian diff (mm) "
        "| IK max diff (counts) | IK max diff (mm) | gateware max tracking error (mm) "
        "| float max tracking error (mm) | bit-true models vs float: max joint diff (counts) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in report["scenarios"]:
        rms = max(j["rms_diff_counts"] for j in s["joints"])
        models = s.get("models")
        m = ("-" if not models else f"{models['max_joint_diff_counts']:.0f} ("
             + ("within" if models["within_bound"] else "outside") + " the bound)")
        lines.append(f"| {s['label']} | {s['max_joint_diff_counts']:.0f} | {rms:.2f} | "
                     f"{s['max_cartesian_diff_mm']:.3f} | {s['ik_max_diff_counts']:.2f} | "
                     f"{s['ik_max_diff_mm']:.4f} | {s['hdl']['max_cartesian_error_mm']:.3f} | "
                     f"{s['float']['max_cartesian_error_mm']:.3f} | {m} |")
    for s in report["scenarios"]:
        lines += ["", f"## {s['label']}", "",
                  "| joint | max diff (counts) | bound (counts) | rms diff (counts) "
                  "| IK max diff (counts) |",
                  "|---|---|---|---|---|"]
        for j in s["joints"]:
            lines.append(f"| {j['name']} | {j['max_diff_counts']:.0f} | {j['bound_counts']:.0f} | "
                         f"{j['rms_diff_counts']:.2f} | {j['ik_max_diff_counts']:.2f} |")
        faults = s["hdl_faults_seen"]
        lines += ["", "Saturations and overflows seen by the gateware (position ticks): "
                  + (", ".join(f"{k} x{v}" for k, v in faults.items()) if faults else "none"),
                  ""]
        for fig in report["figures"][s["label"]]:
            lines.append(f"![{fig}]({fig})")
    return "\n".join(lines) + "\n"
