"""``motion-ic lab dob`` on a shortened study: its figures, tables and plots, and the
errors a malformed study file gets."""

import contextlib
import io
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cosim import cli
from cosim.lab import StudyError, StudyTable, dob, load_study
from reference.kinematics import forward


BUILT_IN = Path(dob.__file__).with_name("studies") / "dob.toml"


def built_in():
    return tomllib.loads(BUILT_IN.read_text())


MOVE_S = 0.3


def short(table):
    """The built-in study cut to a 0.3 s move and a 0.1 s hold at a 2 ms step."""
    table["step_s"] = 0.002
    table["duration_s"] = MOVE_S + 0.1
    table["settle_s"] = 0.1
    table["move"]["duration_s"] = MOVE_S
    return table


def write(path, table):
    lines = []

    def emit(prefix, t):
        scalars = {k: v for k, v in t.items() if not isinstance(v, (dict, list))
                   or (isinstance(v, list) and not any(isinstance(i, dict) for i in v))}
        if prefix:
            lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {json.dumps(v)}" for k, v in scalars.items())
        for k, v in t.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}" if prefix else k, v)
            elif isinstance(v, list) and any(isinstance(i, dict) for i in v):
                for item in v:
                    lines.append(f"[[{k}]]")
                    lines.extend(f"{a} = {json.dumps(b)}" for a, b in item.items())

    emit("", table)
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dob")
    study = write(folder / "short.toml", short(built_in()))
    out = folder / "out"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert cli.main(["lab", "dob", "--study", str(study), "-o", str(out), "--json"]) == 0
    return json.loads(buffer.getvalue()), out


def test_the_json_holds_every_case_per_disturbance_and_the_paper(lab):
    figures, _ = lab
    assert figures["lab"] == "dob"
    names = ["0.5 w", "0.1 sin t"]
    for case in dob.CASES:
        assert list(figures[case]) == names
        for name in names:
            assert list(figures[case][name]) == list(dob.SENSORS)
    assert figures["paper"]["disturbance_peak"]["0.5 w"]["values"] == [0.17, 0.81, 0.24, -0.81]


def test_the_observer_shrinks_the_error_and_the_improvement_is_the_ratio(lab):
    figures, _ = lab
    for name in figures["with_dob"]:
        without = figures["without_dob"][name]["exact_sensors"]
        with_dob = figures["with_dob"][name]["exact_sensors"]
        assert (np.array(with_dob["error_rms"]) < np.array(without["error_rms"])).all()
        assert np.allclose(with_dob["improvement_rms"],
                           np.array(without["error_rms"]) / with_dob["error_rms"])
        # On exact sensors the settled estimate lags by about max|d'| / L: for 0.5 q'
        # along a quintic of T s, 0.5 max|q''| = max|d| (10 / sqrt 3) / (15 / 8) / T;
        # for 0.1 sin t, amplitude times frequency.
        peak = np.abs(figures["truth_peak"][name])
        sine = built_in()["disturbance"][1]
        rate = {"0.5 w": peak * (10 / np.sqrt(3)) / (15 / 8) / MOVE_S,
                "0.1 sin t": sine["amplitude"] * sine["frequency"]}[name]
        L = built_in()["observer"]["gain"]
        assert (np.array(with_dob["estimate_error_max"]) < 1.5 * rate / L).all()


def test_the_tables_and_plots_are_written(lab):
    _, out = lab
    table = (out / "table.md").read_text()
    assert table.startswith("# Seed 002: disturbance observer and adaptive Kalman filter")
    for name in ("0.5 w", "0.1 sin t"):
        assert f"## Disturbance {name}\n" in table
    assert "| exact | + DOB |" in table and "| noisy | + AKF + DOB |" in table
    plots = sorted(p.name for p in out.glob("*.png"))
    assert plots == ["dob_0_1_sin_t.png", "dob_0_5_w.png"]
    assert (out / plots[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_built_in_study_maps_the_thesis_poses_into_the_joint_ranges():
    study = dob.parse(load_study("dob"))
    robot = study.robot
    for q in (study.start, study.end):
        assert (q >= robot.position_min).all() and (q <= robot.position_max).all()
    assert (study.start[2], study.end[2]) == (0.0, 0.24)
    # x, y and the yaw are the thesis's, through the forward kinematics.
    for q, pose in zip((study.start, study.end), study.poses):
        reached = np.asarray(forward(robot, q))
        assert np.allclose(reached[[0, 1]], pose[:2], atol=1e-12)
        assert np.isclose(reached[3], pose[3], atol=1e-12)


def mutate(path, value):
    table = built_in()
    *parents, key = path
    node = table
    for p in parents:
        node = node[p]
    if value is KeyError:
        del node[key]
    else:
        node[key] = value
    return table


@pytest.mark.parametrize("path, value, message", [
    (("colour",), "red", "colour is not a field here; the fields of the top level are "
                         "robot, step_s, duration_s, settle_s, move, controller, observer, "
                         "akf, noise, disturbance"),
    (("robot",), "rvm1", "robot must be one of scara, got 'rvm1'"),
    (("step_s",), 0.5, "step_s must be in (0, 0.01], got 0.5"),
    (("step_s",), KeyError, "step_s is missing"),
    (("duration_s",), 0.5, "duration_s must be in [1, 20], got 0.5"),
    (("move", "j3_m"), [0.0, 0.3], "move.j3_m[1] must be in [0, 0.24] m (J3's range), got 0.3"),
    (("move", "elbow"), 0, "move.elbow must be 1 or -1, got 0"),
    (("move", "end"), [0.9, 0.2, -0.1, 0.1],
     "move.end [0.9, 0.2, -0.1, 0.1] is out of the SCARA's reach"),
    (("observer", "gain"), [50, 50, -1, 50], "observer.gain[2] must be in (0, 500], got -1"),
    (("controller", "kd"), 0, "controller.kd must be in (0, 1e+06], got 0"),
    (("observer", "gain"), [50, 50], "observer.gain must be a number or an array of 4, "
                                     "got [50, 50]"),
    (("akf", "n_r"), 1, "akf.n_r must be in (1, 1e+12], got 1"),
    (("akf", "speed"), 1, "akf.speed is not a field here; the fields of akf are augmented, p0, "
                          "q0, r0, n_r, n_q"),
    (("akf", "augmented"), 1, "akf.augmented must be true or false, got 1"),
    (("noise", "seed"), -1, "noise.seed must be an integer >= 0, got -1"),
    (("noise", "speed_std"), "high", "noise.speed_std must be a finite number, got 'high'"),
    (("disturbance",), [], "disturbance must list at least one disturbance, got none"),
    (("disturbance",), [{"name": "a", "gain": "x"}],
     "disturbance[0].gain must be a finite number, got 'x'"),
    (("disturbance",), [{"name": "a", "gian": 0.5}],
     "disturbance[0].gian is not a field here; the fields of disturbance[0] are name, gain, "
     "amplitude, frequency, phase, offset"),
])
def test_a_malformed_study_names_the_field_and_its_range(path, value, message):
    with pytest.raises(StudyError) as error:
        dob.parse(StudyTable(mutate(path, value), ""))
    assert str(error.value) == message


def test_the_command_reports_a_bad_study_in_one_line(tmp_path, capsys):
    study = write(tmp_path / "bad.toml", mutate(("settle_s",), 5.0))
    assert cli.main(["lab", "dob", "--study", str(study)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == "motion-ic lab: error: settle_s must be in [0, 2], got 5.0\n"
