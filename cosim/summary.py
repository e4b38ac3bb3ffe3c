"""The figures of one closed-loop run, as ``motion-ic run --json`` prints them and as
``motion-ic sweep`` tabulates them for every point."""

__all__ = ["run_summary"]


def run_summary(result):
    """The figures of a run, as printed by ``motion-ic run --json``."""
    from cosim.outputs import rise_times, summarize
    from firmware_model.scenarios import path_ramp

    trace = result.trace
    summary = {
        "scenario": result.scenario.name,
        "robot": result.scenario.robot,
        "controller": result.options.controller,
        "feedforward": result.scenario.options.feedforward,
        "feedforward_gain": result.scenario.options.feedforward_gain,
        "feedforward_accel_s": result.scenario.options.feedforward_accel_s,
        "feedforward_accel_s_by_joint": (None if result.accel_leads is None else
                                         [round(v, 6) for v in result.accel_leads]),
        "friction_feedforward": result.scenario.options.friction_feedforward,
        "friction_offsets_by_joint": (None if result.friction_offsets is None else
                                      [round(v, 4) for v in result.friction_offsets]),
        "ramp_s": path_ramp(result.scenario),
        "engine": result.engine,
        "clk_freq_hz": result.clk_freq,
        "quantum_cycles": result.options.quantum,
        "simulated_s": round(result.cycles / result.clk_freq, 6),
        "cycles": result.cycles,
        "wall_s": round(result.wall_s, 3),
        "cycles_per_s": round(result.cycles_per_s),
        "interrupted": result.interrupted,
        "faults_seen": dict(sorted(result.faults.items())),
        **summarize(trace),
    }
    if not result.scenario.options.current_loop and len(trace):
        # Without the current loop the speed loop's output is the duty: a clipped duty is
        # its spd_sat, counted at every position tick of the motion.
        from cosim.tune import saturated_ticks
        from description.plan import PWMPlan

        summary["speed_loop_saturated_ticks"] = saturated_ticks(
            trace, result.trajectory, PWMPlan(result.clk_freq).duty_max)
    if result.scenario.trajectory.kind == "step" and len(trace):
        a = trace.arrays()
        keep = a["t"] >= 0
        summary["rise_time_ms"] = {
            j.name: [round(r * 1e3, 1) for r in rise_times(a["t"][keep], a["cmd"][keep, i],
                                                          a["pos"][keep, i])]
            for i, j in enumerate(trace.robot.joints)}
    return summary
