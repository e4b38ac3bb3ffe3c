"""``motion-ic lab gsis``: the study file is checked field by field, the friction is the
Lagrange polynomial of its table, and a reduced study gives the JSON figures, the table
and the plots (the built-in six cases are the command's, not the tests')."""

import copy
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim import cli
from cosim.lab import StudyError, StudyTable
from cosim.lab.gsis import PAPER, case_name, parse
from plant import kernel
from plant.plant import Plant


BUILT_IN = Path(__file__).parents[2] / "cosim" / "lab" / "studies" / "gsis.toml"


@pytest.fixture(scope="module")
def built_in():
    return tomllib.loads(BUILT_IN.read_text())


def edit(table, path, value):
    """A copy of ``table`` with the field at ``path`` (dot-separated) set to ``value``, or
    removed when ``value`` is ``...``."""
    table = copy.deepcopy(table)
    *parents, last = path.split(".")
    node = table
    for key in parents:
        node = node[key]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return table


def test_the_built_in_study_is_the_papers(built_in):
    s = parse(StudyTable(built_in, ""))
    assert s.payloads == (0.0, 2.0, 4.0)
    assert s.figure_payload == PAPER["payload_kg"] == 4.0
    assert s.profiles == ("trapezoid", "quintic")
    # seed 000 models viscous friction only
    assert all(j.coulomb_friction == 0 for j in s.robot.joints)


@pytest.mark.parametrize("path, value, message", [
    ("colour", "red", r"^colour is not a field here; the fields of the top level are robot, "),
    ("robot", "rvm1", r"^robot must be one of scara, got 'rvm1'$"),
    ("duration_s", ..., r"^duration_s is missing$"),
    ("move.time_s", 3.0, r"^move\.time_s must be < duration_s \(2 s\), leaving time to "
                         r"settle, got 3\.0$"),
    ("move.accel_s", 0.9, r"^move\.accel_s must be in \(0, 0\.75\] s \(the ramps fit in "
                          r"time_s\), got 0\.9$"),
    ("move.end", [30.0, 60.0, 300.0, 90.0],
     r"^move\.end\[2\] must be in 0 \.\. 240 mm \(J3's range\), got 300\.0$"),
    ("move.profiles", ["trapezoid", "cubic"],
     r"^move\.profiles must list distinct profiles of trapezoid, quintic, got "),
    ("payload.masses_kg", [0.0, -2.0], r"^payload\.masses_kg\[1\] must be >= 0 kg, got -2\.0$"),
    ("payload.figure_kg", 3.0, r"^payload\.figure_kg must be one of payload\.masses_kg "
                               r"\(0, 2, 4\), got 3\.0$"),
    ("payload.figure_profile", "cubic",
     r"^payload\.figure_profile must be one of trapezoid, quintic, got 'cubic'$"),
    ("drive.current_limit_A", 0, r"^drive\.current_limit_A must be > 0, got 0$"),
    ("drive.counted_speed", "yes", r"^drive\.counted_speed must be true or false, got 'yes'$"),
    ("gains.speed_hz", 500.0, r"^gains\.speed_hz must be in \(0, 152\.588\] Hz \(a tenth of "
                              r"its loop's 1525\.88 Hz rate\), got 500\.0$"),
    ("gains.position_integral", -1.0, r"^gains\.position_integral must be >= 0, got -1\.0$"),
    ("friction.J5", {}, r"^friction\.J5 is not a field here; the fields of friction are "
                        r"J1, J2, J3, J4$"),
    ("friction.J2.coulomb", -0.1, r"^friction\.J2\.coulomb must be >= 0, got -0\.1$"),
    ("friction.J3.speeds", [0.0, 0.2, 0.1, 0.4],
     r"^friction\.J3: joints\[2\]\.viscous_friction\.speeds must be >= 0 and strictly "
     r"increasing"),
])
def test_a_bad_field_is_named_with_its_range(built_in, path, value, message):
    with pytest.raises(StudyError, match=message):
        parse(StudyTable(edit(built_in, path, value), ""))


def test_the_friction_is_the_lagrange_polynomial_of_the_table(built_in):
    """Through (0, 1), (1, 2), (2, 5) the Lagrange polynomial is 1 + s^2: by hand 1.25 at
    0.5, 3.25 at 1.5, held at 5 beyond the table; the plant's friction torque is that
    coefficient times the speed, either sign."""
    table = edit(built_in, "friction.J1", {"speeds": [0.0, 1.0, 2.0],
                                          "coefficients": [1.0, 2.0, 5.0], "coulomb": 0.0})
    robot = parse(StudyTable(table, "")).robot
    friction = robot.joints[0].viscous_friction
    assert friction.coefficient([0.5, 1.5, -1.5, 3.0]) == pytest.approx([1.25, 3.25, 3.25, 5.0])
    plant = Plant(robot, payload=False, friction=True)
    for speed, coefficient in ((0.5, 1.25), (-1.5, 3.25), (3.0, 5.0)):
        torque = kernel.joint_friction(speed, plant.P, 0)
        assert torque == pytest.approx(coefficient * speed
                                       + plant.P[kernel.COULOMB, 0] * np.tanh(speed * 1e3))
    assert plant.P[kernel.COULOMB, 0] == 0.0


#: The built-in study cut to one payload and a short, small move.
REDUCED = (("duration_s = 2.0", "duration_s = 0.5"), ("time_s = 1.5", "time_s = 0.3"),
           ("accel_s = 0.3", "accel_s = 0.1"),
           ("end = [30.0, 60.0, 150.0, 90.0]", "end = [3.0, 87.0, 105.0, 9.0]"),
           ("masses_kg = [0.0, 2.0, 4.0]", "masses_kg = [4.0]"))


def test_a_reduced_study_gives_the_cases_the_table_and_the_plots(tmp_path, capsys):
    text = BUILT_IN.read_text()
    for old, new in REDUCED:
        assert old in text
        text = text.replace(old, new)
    study = tmp_path / "reduced.toml"
    study.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["lab", "gsis", "--study", str(study), "--json", "-o", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    names = [case_name(4.0, p) for p in ("trapezoid", "quintic")]
    assert {"lab", "gains", "study", "paper", "plots", *names} <= set(result)
    assert result["paper"]["final_error_mm"] == 0.05
    for name in names:
        case = result[name]
        assert case["payload_kg"] == 4.0
        ratio = np.array(case["peak_current_A"]) / np.array(case["rated_current_A"])
        assert case["peak_over_rated"] == pytest.approx(ratio.tolist())
        e = case["final_error_mm"]
        assert e["xy"] == pytest.approx(np.hypot(e["x"], e["y"]))
    assert sorted(Path(p).name for p in result["plots"]) == ["end_effector_error.png",
                                                            "joints.png"]
    markdown = (out / "table.md").read_text()
    assert "| 4 kg | trapezoid |" in markdown and "< 0.05 mm" in markdown
