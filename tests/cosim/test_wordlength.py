"""``motion-ic wordlength``: the width arithmetic, the models' probes (they see what the
models compute and change nothing), the closed loop on the models, the proposals and their
measured accuracy, and the refusals. Runs are short; synthesis is left to the README's
command."""

import itertools
import json
import random

import numpy as np
import pytest

from cosim.cli import main
from cosim.run import RunOptions, run_cascades, run_scenario
from cosim.wordlength import (QUANTITIES, ModelCascade, Range, WordlengthError, ik_errors,
                              signed_bits, wordlength)
from dataclasses import replace
from description.plan import AxisPlan, ICPlan
from description.formats import GAIN_FORMAT
from description.regmap import AXIS_MODES
from firmware_model.scenarios import builtin_scenarios
from hdl.ik import IKPlan
from hdl.models.axis import AxisModel, expected, random_program
from hdl.models.ik import encode_pose, solve_raw
from description.robot import load_robot


SHORT = RunOptions(progress=False, duration=0.25, settle=0.05)


def brute_bits(lo, hi):
    return next(w for w in itertools.count(1) if -(1 << (w - 1)) <= lo and hi < 1 << (w - 1))


def test_signed_bits_is_the_narrowest_twos_complement_word():
    for lo, hi in itertools.combinations_with_replacement(range(-70, 70), 2):
        assert signed_bits(lo, hi) == brute_bits(lo, hi), (lo, hi)
    assert signed_bits(-(1 << 40), (1 << 40) - 1) == 41
    with pytest.raises(ValueError, match="lo"):
        signed_bits(2, 1)


def test_formats_name_width_and_fraction():
    from cosim.wordlength import format_name, fraction_bits
    plan = ICPlan.build(robot=load_robot("rvm1"))
    # The speed loop's error is in the speed reference's format, its products 12 bits finer.
    assert format_name(25, fraction_bits("spd.error", plan)) == "Q16.8"
    assert fraction_bits("spd.proportional", plan) == 20
    assert format_name(24, 8) == "Q15.8" and format_name(16, 12, signed=False) == "UQ4.12"
    assert fraction_bits("ik.c", plan) is None and format_name(36, None) == "36 bits"


def test_range_merge_keeps_extremes_and_count():
    a, b = Range(), Range()
    for v in (3, -2, 7):
        a.add(v)
    for v in (-9, 1):
        b.add(v)
    a.merge(b)
    assert (a.lo, a.hi, a.n) == (-9, 7, 5)
    assert a.bits == 5
    assert Range().bits == 0


def test_axis_probe_sees_the_models_values_and_changes_nothing():
    axis = AxisPlan()
    program = random_program(11, 300, gain_format=GAIN_FORMAT, duty_max=axis.pwm.duty_max,
                             feedforward=True)
    plain = expected(axis, program)
    seen = {}

    def record(prefix):
        def probe(**values):
            for k, v in values.items():
                seen.setdefault(prefix + k, []).append(v)
        return probe
    model = AxisModel(axis)
    model.probe, model.pos_loop.probe, model.spd_loop.probe = (record(""), record("pos."),
                                                               record("spd."))
    probed = []
    errors = []
    for step in program:
        if step["enable"] and step["mode"] == AXIS_MODES["position"]:
            errors.append(step["pos_cmd"] - step["position"])
        model.pos_tick(position=step["position"], pos_cmd=step["pos_cmd"],
                       kp_pos=step["kp_pos"], closed=step["enable"], mode=step["mode"],
                       ff_source=step["ff_source"], ff_cmd=step["ff_cmd"],
                       ff_gain=step["ff_gain"])
        probed.append(model.speed_tick(position=step["position"], kp_spd=step["kp_spd"],
                                       ki_spd=step["ki_spd"], mode=step["mode"],
                                       spd_cmd=step["spd_cmd"], duty_cmd=step["duty_cmd"],
                                       closed=step["enable"], trq_ff=step["trq_ff"]))
    assert probed == plain
    # The position loop's error is what the program commands minus where it is.
    assert seen["pos.error"] == errors
    # Every speed tick reports the raw difference of successive positions.
    positions = [0] + [s["position"] for s in program]
    assert seen["speed_raw"] == list(np.diff(positions))
    # The speed loop's sum is its proportional part plus the integrator kept.
    assert all(isinstance(v, int) for v in seen["spd.sum"])


def test_ik_probe_reports_the_answer_and_changes_nothing():
    robot = load_robot("rvm1")
    plan = IKPlan(robot)
    rng = random.Random(3)
    for _ in range(20):
        pose = (rng.uniform(150, 350), rng.uniform(-150, 150), rng.uniform(150, 400),
                rng.uniform(-90, 0), rng.uniform(-90, 90))
        raw = encode_pose(plan, pose)
        seen = {}

        def probe(**values):
            for k, v in values.items():
                seen.setdefault(k, []).append(v)
        assert solve_raw(plan, *raw, elbow=0, probe=probe) == solve_raw(plan, *raw, elbow=0)
        answer = solve_raw(plan, *raw, elbow=0)
        assert tuple(v & 0xFFFFFFFF for v in seen["counts"]) == \
            tuple(v & 0xFFFFFFFF for v in answer.counts)
        # Five CORDIC operations on the RV-M1, each micro-rotation reported.
        assert len(seen["cordic_x"]) == 5 * len(plan.cordic.atan_table)


def test_model_cascades_run_the_closed_loop_near_the_float_controller():
    scenario = builtin_scenarios()["ptp"]
    plan = ICPlan.build(robot=load_robot(scenario.robot))
    flt = run_scenario(scenario, replace(SHORT, controller="float"))
    cascades = [ModelCascade(plan.axis, g, feedforward=scenario.options.feedforward,
                             ff_gain=scenario.options.feedforward_gain)
                for g in scenario.gains]
    model = run_cascades(scenario, cascades, flt.trajectory, plan=plan, options=SHORT)
    a, b = model.trace.arrays(), flt.trace.arrays()
    assert len(a["t"]) == len(b["t"]) > 100
    keep = a["t"] >= 0
    diff = np.abs(a["pos"][keep] - b["pos"][keep]).max(axis=0)
    # The same commands: the two arithmetics stay within a few counts (the report's bound
    # for the gateware is 1 + the peak speed per tick, tens of counts here).
    assert diff.max() <= 3, diff
    assert np.abs(a["cmd"][keep] - a["pos"][keep]).max() > 10     # it did move


def test_model_cascade_counts_each_saturated_evaluation():
    cascade = ModelCascade(AxisPlan(speed_width=3), builtin_scenarios()["ptp"].gains[0])
    for position in (2, 10, 11, 30, 26):
        cascade.speed_tick(position)
    # Differences 2, 8, 1, 19, -4: a 3-bit estimate holds -4 ... 3.
    assert cascade.events["spd_overflow"] == 2
    assert cascade.speed == -4


def test_run_cascades_refuses_a_wrong_number_of_cascades():
    scenario = builtin_scenarios()["ptp"]
    with pytest.raises(ValueError, match="one per joint"):
        run_cascades(scenario, [], None)


@pytest.fixture(scope="module")
def result():
    scenarios = builtin_scenarios()
    return wordlength([scenarios["ptp"], scenarios["line"]], synth=False, options=SHORT)


def test_every_word_is_in_the_table_and_holds_what_it_saw(result):
    rows = {row["quantity"]: row for row in result["quantities"]}
    assert set(rows) == {q.key for q in QUANTITIES}        # the RV-M1 has every word
    for row in result["quantities"]:
        assert row["samples"] > 0, row["quantity"]
        assert row["lo"] <= row["hi"]
        assert row["bits_seen"] == signed_bits(row["lo"], row["hi"])
        # Today's words held every value of these runs (the models would have wrapped or
        # clipped otherwise), and a proposal is never wider than today's.
        assert row["bits_seen"] <= row["width_now"], row
        assert row["headroom_bits"] == row["width_now"] - row["bits_seen"]
        assert min(row["bits_seen"] + 2, row["width_now"]) == row["proposed_width"]
        if row["frac_bits"] is not None:      # the proposal keeps the fraction bits
            assert row["format_proposed"].endswith(f".{row['frac_bits']}")
    # The loops' words, per axis, combine into the total.
    err = rows["pos.error"]
    assert min(a["lo"] for a in err["per_axis"]) == err["lo"]
    assert max(a["hi"] for a in err["per_axis"]) == err["hi"]
    assert len(err["per_axis"]) == 5
    # An axis whose duty reached the limit has its speed loop's saturations counted, and
    # only such an axis.
    duty_max = AxisPlan().pwm.duty_max
    for n, a in enumerate(rows["spd.duty"]["per_axis"]):
        clipped = sum(sat.get(f"J{n + 1}.spd_sat", 0) for sat in result["saturations"].values())
        assert (clipped > 0) == (max(-a["lo"], a["hi"]) >= duty_max), n


def test_speed_width_proposal_holds_the_speeds_and_keeps_the_results(result):
    knob = next(k for k in result["proposals"] if k["knob"] == "speed_width")
    rows = {row["quantity"]: row for row in result["quantities"]}
    assert knob["now"] == 16
    assert knob["proposed"] == rows["spd.speed_raw"]["bits_seen"] + 2 < 16
    for name, acc in knob["accuracy"].items():
        # No speed saturates at the proposed width on these runs: the same run exactly.
        assert acc["proposed"] == acc["now"], name


def test_angle_bits_proposal_is_the_fewest_bits_within_the_tolerance(result):
    knob = next(k for k in result["proposals"] if k["knob"] == "angle_bits")
    curve = {int(b): e for b, e in knob["ik_max_diff_counts_by_bits"].items()}
    assert knob["now"] == 26 and knob["ik_points"] > 100
    assert curve[knob["proposed"]] <= knob["ik_tolerance_counts"]
    assert all(curve[b] <= 1.0 for b in range(knob["proposed"], 27))
    if knob["proposed"] > 16:
        assert curve[knob["proposed"] - 1] > 1.0
    # The closed loop's IK differs from the float IK by what the curve says.
    line = knob["accuracy"]["line"]["proposed"]
    assert line["ik_max_diff_counts"] == pytest.approx(curve[knob["proposed"]], abs=1e-3) \
        or line["ik_max_diff_counts"] <= curve[knob["proposed"]]


def test_ik_errors_shrink_with_more_angle_bits():
    plan = ICPlan.build(robot=load_robot("rvm1"))
    from firmware_model.planner import float_ik
    reference = float_ik(plan.robot, 1)
    poses = [(94.3, 303.5, 403.9, -45.0, 0.0), (299.8, 0.0, 199.6, -45.0, -71.18)]
    points = [(p, reference(p), 0) for p in poses]
    coarse, fine = ik_errors(plan, points, 16), ik_errors(plan, points, 26)
    assert fine.max() < 0.5 < coarse.max()


@pytest.mark.parametrize("kwargs, message", [
    ({"margin_bits": 17}, r"margin_bits must be an integer in \[0, 16\], not 17"),
    ({"margin_bits": -1}, r"margin_bits must be an integer in \[0, 16\], not -1"),
    ({"ik_tolerance_counts": 0}, r"ik_tolerance_counts must be .* \(0, 1000\], not 0"),
])
def test_bad_arguments_are_refused_by_name(kwargs, message):
    with pytest.raises(WordlengthError, match=message):
        wordlength([builtin_scenarios()["ptp"]], synth=False, **kwargs)


def test_no_scenario_and_the_current_loop_are_refused():
    with pytest.raises(WordlengthError, match="at least one scenario"):
        wordlength([], synth=False)
    ptp = builtin_scenarios()["ptp"]
    cur = replace(ptp, options=replace(ptp.options, current_loop=True))
    with pytest.raises(WordlengthError, match="current_loop"):
        wordlength([cur], synth=False)


def test_cli_json_and_errors(capsys, tmp_path):
    out = tmp_path / "wl.json"
    assert main(["wordlength", "ptp", "--no-synth", "--duration", "0.05", "--settle", "0.05",
                 "--json", "-o", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["scenarios"] == ["ptp"] and json.loads(out.read_text()) == printed
    assert main(["wordlength", "ptp", "--no-synth", "--margin-bits", "40"]) == 2
    assert "margin_bits must be an integer in [0, 16], not 40" in capsys.readouterr().err
    assert main(["wordlength", "nosuch"]) == 2
    assert "scenario must be one of" in capsys.readouterr().err


def test_pareto_sets_angle_bits_side_by_side_and_plots(tmp_path):
    plot = tmp_path / "pareto.png"
    r = wordlength([builtin_scenarios()["line"]], synth=False, options=SHORT,
                   pareto_bits=[26, 17, 20], plot=plot)
    rows = r["pareto"]
    assert [row["angle_bits"] for row in rows] == [17, 20, 26]
    knob = next(k for k in r["proposals"] if k["knob"] == "angle_bits")
    curve = knob["ik_max_diff_counts_by_bits"]
    for row in rows:
        if str(row["angle_bits"]) in curve:     # the same IK over the same points
            assert row["ik_max_diff_counts"] == pytest.approx(curve[str(row["angle_bits"])],
                                                              abs=1e-4)
    # 17 bits is coarser than an encoder count, 26 bits is not.
    assert rows[0]["ik_max_diff_counts"] > 1.0 > rows[2]["ik_max_diff_counts"]
    assert plot.stat().st_size > 10_000 and r["plot"] == str(plot)


def test_pareto_arguments_are_checked():
    ptp = builtin_scenarios()["ptp"]
    with pytest.raises(WordlengthError, match=r"angle_bits must be integers in \[16, 30\], not 12"):
        wordlength([ptp], synth=False, pareto_bits=[12])
    with pytest.raises(WordlengthError, match="plot needs pareto_bits"):
        wordlength([ptp], synth=False, plot="x.png")


def test_run_takes_the_model_controller(capsys):
    assert main(["run", "ptp", "--controller", "model", "--duration", "0.05", "--settle",
                 "0.05", "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["controller"] == "model" and summary["engine"] == "model"
    assert main(["run", "ptp", "--controller", "model", "--vcd", "x.vcd", "--window",
                 "0:0.01"]) == 2
    assert "the model controller has no gateware" in capsys.readouterr().err
