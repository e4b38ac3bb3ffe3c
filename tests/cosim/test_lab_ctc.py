"""``motion-ic lab ctc``: the study file is checked field by field, and a short study gives
the JSON figures, the tables and the plots (the built-in 50 s study is the command's, not
the tests')."""

import copy
import json
import tomllib
from pathlib import Path

import pytest

from cosim import cli
from cosim.lab import StudyError, StudyTable
from cosim.lab.ctc import ideal_ctc_rms, parse


BUILT_IN = Path(__file__).parents[2] / "cosim" / "lab" / "studies" / "ctc.toml"

SHORT = """\
robot = "scara"
[trajectory]
duration_s = 0.4
step_time_s = 0.1
step = [0.12, 0.16, 0.12, 0.18]
[simulation]
sample_s = 0.002
motor_substeps = 11
[ctc]
table5_case = 1
table4_case = 2
[[ctc.case]]
kp = 360.0
kd = 60.0
[[ctc.case]]
kp = 10.0
kd = 2.0
[pd]
kp = 360.0
kd = 60.0
[pid]
kp = [300.0, 200.0, 36.0, 30.0]
ki = [0.00561, 0.2206118, 0.058339, 0.05833]
kd = [4.0, 4.0, 6.0, 4.0]
"""


@pytest.fixture(scope="module")
def built_in():
    return tomllib.loads(BUILT_IN.read_text())


def test_the_built_in_study_is_the_papers(built_in):
    study = parse(StudyTable(built_in, ""))
    assert study.duration == 50.0
    assert [(c.kp[0], c.kd[0]) for c in study.cases] == [(360, 60), (10, 2), (10, 10),
                                                         (2, 10)]
    assert (study.table5_case, study.table4_case) == (1, 2)
    assert list(study.pid.kp) == [300, 200, 36, 30]
    assert study.columns == ("torque", "motor")
    assert study.disturbance is None


def test_a_disturbance_is_read_per_joint_or_for_all(built_in):
    table = edit(built_in, "plant.disturbance", {"gain": 0.5, "amplitude": [0.1, 0, 0, 0]})
    disturbance = parse(StudyTable(table, "")).disturbance
    assert (disturbance.gain, disturbance.amplitude, disturbance.offset) == (
        0.5, (0.1, 0.0, 0.0, 0.0), 0.0)


def edit(table, path, value):
    """A copy of ``table`` with the field at ``path`` (dot-separated, list indices as
    numbers) set to ``value``, or removed when ``value`` is ``...``."""
    table = copy.deepcopy(table)
    *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
    node = table
    for key in parents:
        node = node[key]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return table


@pytest.mark.parametrize("path, value, message", [
    ("colour", "red", r"^colour is not a field here; the fields of the top level are robot, "),
    ("ctc.case.1.ki", 1.0, r"^ctc\.case\[1\]\.ki is not a field here; the fields of "
                           r"ctc\.case\[1\] are kp, kd$"),
    ("ctc.case.0.kp", -3.0, r"^ctc\.case\[0\]\.kp must be > 0, got -3\.0$"),
    ("ctc.case.2.kd", 0, r"^ctc\.case\[2\]\.kd must be > 0, got 0\.0$"),
    ("pid.ki", [0.1, 0.2, 0.3], r"^pid\.ki must have 4 elements, got 3$"),
    ("pd.kd", [60.0, 60.0, -1.0, 60.0], r"^pd\.kd\[2\] must be >= 0, got -1\.0$"),
    ("trajectory.step", [0.1, 0.1, 0.2, 0.1],
     r"^trajectory\.step\[2\] takes J3 from its home 0\.1 to 0\.3 m, outside its range "
     r"0 \.\. 0\.24 m$"),
    ("trajectory.step_time_s", 60.0,
     r"^trajectory\.step_time_s must be in 0 \.\. duration_s \(50 s\), got 60\.0$"),
    ("trajectory.duration_s", ..., r"^trajectory\.duration_s is missing$"),
    ("simulation.sample_s", 0.05, r"^simulation\.sample_s must be in \(0, 0\.01\] s, "
                                  r"got 0\.05$"),
    ("simulation.motor_substeps", 2,
     r"^simulation\.motor_substeps must be an integer >= 6, so that the DC-motor plant's "
     r"RK4 step sample_s / motor_substeps is at most the armature time constant L/R = "
     r"0\.195 ms, got 2$"),
    ("ctc.table5_case", 5, r"^ctc\.table5_case must be a case number 1 \.\. 4, got 5$"),
    ("robot", "rvm1", r"^robot must be one of scara, got 'rvm1'$"),
    ("plant.friction", "yes", r"^plant\.friction must be true or false, got 'yes'$"),
    ("plant.disturbance", {"gain": 0.5, "offst": 1.0},
     r"^plant\.disturbance\.offst is not a field here"),
])
def test_a_bad_field_is_named_with_its_range(built_in, path, value, message):
    with pytest.raises(StudyError, match=message):
        parse(StudyTable(edit(built_in, path, value), ""))


def test_a_bad_study_file_is_a_one_line_error(tmp_path, capsys):
    study = tmp_path / "bad.toml"
    study.write_text(SHORT.replace("kd = 2.0", "kd = -2.0"))
    assert cli.main(["lab", "ctc", "--study", str(study), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == "motion-ic lab: error: ctc.case[1].kd must be > 0, got -2.0\n"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lab_ctc")
    study = folder / "short.toml"
    study.write_text(SHORT)
    out = folder / "out"
    return study, out


def test_the_json_has_every_controller_and_the_papers_figures(short_run, capsys):
    study, out = short_run
    assert cli.main(["lab", "ctc", "--study", str(study), "--json", "-o", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"lab", "ctc", "ctc_case1", "ctc_case2", "pd", "pid", "ranking", "study", "paper",
            "plots"} <= set(result)
    assert result["lab"] == "ctc"
    for name in ("ctc", "ctc_case1", "ctc_case2", "pd", "pid"):
        for column in ("torque", "motor"):
            figures = result[name][column]
            assert len(figures["ss_error"]) == 4 and figures["rms"] > 0
        assert len(result[name]["motor"]["peak_current_A"]) == 4
    assert result["ctc"]["case"] == 1
    assert result["ctc"]["torque"] == result["ctc_case1"]["torque"]
    assert result["paper"]["table5"]["ctc"]["rms"] == 0.1003
    assert result["paper"]["table5"]["pd"]["rms"] == 0.3534
    assert result["paper"]["table5"]["pid"]["rms"] == 0.2486
    # The exact CTC on the ideal torque plant is the error equation's solution.
    step = [0.12, 0.16, 0.12, 0.18]
    for name, kp, kd in (("ctc_case1", 360.0, 60.0), ("ctc_case2", 10.0, 2.0)):
        assert result[name]["error_equation"]["rms"] == pytest.approx(
            ideal_ctc_rms(kp, kd, step, 0.3, 0.4))
        assert result[name]["torque"]["rms"] == pytest.approx(
            result[name]["error_equation"]["rms"], rel=0.03)
    plots = [Path(p) for p in result["plots"]]
    assert sorted(p.name for p in plots) == sorted(
        f"{group}_{column}.png" for group in ("ctc_pd_pid", "ctc_cases")
        for column in ("torque", "motor"))
    assert all(p.stat().st_size > 0 for p in plots)
    assert json.loads((out / "result.json").read_text())["ctc"]["case"] == 1
    table = (out / "table.md").read_text()
    assert "### Table 3: CTC gain cases" in table and "### Table 5: CTC vs PD vs PID" in table
    assert "| CTC (case 1, the text's) | paper | 1.49e-05 |" in table
