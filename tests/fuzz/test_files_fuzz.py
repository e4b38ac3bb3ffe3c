"""Malformed and valid scenario and robot files, through their loaders and ``motion-ic run``.

Each malformed file is a valid one (a scenario of every trajectory kind, the RV-M1
description) with one fault drawn at a random place: a required key removed, a value of the
wrong type, NaN or an infinity, an integer beyond a float's range, a negative value where the
field must be >= 0, an array of the wrong length, an unknown key, a value out of its range,
or text that is not TOML at all. The loader must raise its own error
(:exc:`~firmware_model.scenarios.ScenarioError`, :exc:`~description.robot.RobotConfigError`,
both :exc:`~description.errors.ConfigError`) naming the field by its path in the file, and
``motion-ic run FILE`` must print that one line on stderr and exit with status 2, without a
traceback. Valid files with random values must load with those values.

Budget (``derandomize=True``): 300 malformed scenarios, 300 malformed robot files, 60 files
that are not TOML, 100 valid scenarios and 100 valid robot files through the loaders, and
40 malformed files (scenarios, or scenarios naming a malformed robot file) through the
command line; the file runs in about 25 s on one core.
"""

import contextlib
import copy
import io
import json
import math
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, example, given, settings, strategies as st

from cosim.cli import main
from description.errors import ConfigError
from description.formats import GAIN_FORMAT
from description.robot import ROBOTS_DIR, RobotConfigError, load_robot
from firmware_model.scenarios import ScenarioError, load_scenario


FIXED = dict(deadline=None, derandomize=True, database=None,
             suppress_health_check=[HealthCheck.too_slow])


# ------------------------------------------------------------------ writing TOML

def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"


def to_toml(table):
    """A table as TOML: one ``key = value`` line per top-level key, inline below."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in table.items())


def test_toml_writer_round_trips():
    table = {"a": 1.5, "b": [1, -2.0, "x\x7f\"\n"], "c": {"d": True, "e": {"f": []}},
             "g": [{"h": math.inf}], "i": 10 ** 30}
    assert tomllib.loads(to_toml(table)) == table
    assert math.isnan(tomllib.loads(to_toml({"n": math.nan}))["n"])


# ------------------------------------------------------------------ valid files

GAINS = [{"kp_pos": 2.4, "kp_spd": kp, "ki_spd": ki}
         for kp, ki in ((3.17, 0.05), (3.05, 0.12), (2.68, 0.07), (2.68, 0.12), (2.44, 0.06))]
POINTS = [{"x": 94.3, "y": 303.5, "z": 403.9, "pitch": -45.0, "roll": 0.0},
          {"x": 299.8, "y": 0.0, "z": 199.6, "pitch": -45.0, "roll": -71.18}]
SCENARIOS = {
    "step": {"name": "step", "robot": "rvm1", "duration_s": 4.5, "description": "steps",
             "trajectory": {"kind": "step", "start_deg": [9.0, 40.0, 60.0, 45.0, 10.0],
                            "amplitude_deg": [3.0, 3.0, 3.0, 3.0, 3.0], "period_s": 2.0,
                            "delay_s": 0.5},
             "gains": GAINS, "options": {"elbow": 1, "ik": "float", "current_loop": False}},
    "ptp": {"name": "ptp", "robot": "rvm1", "duration_s": 3.5,
            "trajectory": {"kind": "ptp", "profile": "trapezoid", "points": POINTS,
                           "accel_time_s": 0.256, "decel_time_s": 0.256, "move_time_s": 1.0,
                           "dwell_s": 0.5, "back": True},
            "gains": GAINS, "options": {"ik": "float"}},
    "line": {"name": "line", "robot": "rvm1", "duration_s": 1.5,
             "trajectory": {"kind": "line",
                            "points": [{"x": 200.0, "y": 100.0, "z": 400.0, "pitch": -60.0},
                                       {"x": 300.0, "y": 0.0, "z": 300.0, "pitch": -60.0}],
                            "ik_points": 100, "move_time_s": 0.5, "back": True},
             "gains": GAINS},
    "circle": {"name": "circle", "robot": "rvm1", "duration_s": 3.5,
               "trajectory": {"kind": "circle",
                              "centre": {"x": 220.0, "y": 200.0, "z": 300.0, "pitch": -60.0},
                              "radius_mm": 50.0, "ik_points": 300, "move_time_s": 3.0},
               "gains": GAINS},
}
with open(ROBOTS_DIR / "rvm1.toml", "rb") as _f:
    ROBOT = tomllib.load(_f)

#: Keys a file may leave out (they have defaults).
OPTIONAL = {"description", "options", "elbow", "ik", "current_loop", "delay_s", "profile",
            "dwell_s", "back", "pitch", "roll", "yaw", "notes", "axis_clearance_mm",
            "assumed", "gains"}
#: Number fields that must be >= 0 (or > 0), and the arrays whose elements must be.
NOT_NEGATIVE = {"duration_s", "period_s", "delay_s", "move_time_s", "accel_time_s",
                "decel_time_s", "dwell_s", "radius_mm", "kp_pos", "kp_spd", "ki_spd",
                "mass_kg", "base_mass_kg", "total_mass_kg", "gravity_m_s2", "mm",
                "gear_ratio", "coulomb_friction", "axis_clearance_mm", "nominal_voltage_V",
                "no_load_speed_rpm", "no_load_current_mA", "nominal_current_A",
                "armature_resistance_ohm", "armature_inductance_mH",
                "torque_constant_mNm_per_A", "speed_constant_rpm_per_V", "rotor_inertia_gcm2",
                "speeds", "coefficients"}
#: Tables whose keys are names the file chooses (a motor's, a joint's), not fields.
NAMED_ENTRIES = {("motors",), ("joints",)}


def _nodes(value, path=()):
    """Every ``(path, value)`` below ``value``, parents before children."""
    yield path, value
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _nodes(item, (*path, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _nodes(item, (*path, index))


def field_name(kind, table, path):
    """The name the loaders give the field at ``path``: ``scenario.gains[2].kp_spd``,
    ``joints[1].link.mass_kg`` (a joint is named by its place in ``[joints]``)."""
    text = "scenario" if kind == "scenario" else ""
    node = table
    for depth, key in enumerate(path):
        if isinstance(key, int):
            text += f"[{key}]"
        elif kind == "robot" and path[:depth] == ("joints",):
            text += f"[{list(node).index(key)}]"
        else:
            text += f".{key}" if text else key
        node = node[key]
    return text


def test_field_names_on_hand_written_paths():
    step = SCENARIOS["step"]
    assert field_name("scenario", step, ("gains", 2, "kp_spd")) == "scenario.gains[2].kp_spd"
    assert field_name("scenario", step, ("trajectory", "start_deg", 0)) == \
        "scenario.trajectory.start_deg[0]"
    assert field_name("robot", ROBOT, ("joints", "J2", "link", "mass_kg")) == \
        "joints[1].link.mass_kg"
    assert field_name("robot", ROBOT, ("geometry", "forearm", "mm")) == "geometry.forearm.mm"


# ------------------------------------------------------------------ faults

def _wrong_type(value):
    """Values of every TOML type but ``value``'s (a number array may also be a number)."""
    if isinstance(value, bool):
        return [1, "yes"]
    if isinstance(value, (int, float)):
        return ["1", True, {}, ["1"]]
    if isinstance(value, str):
        return [1.0, False, ["a"]]
    if isinstance(value, list):
        return ["a", True, {}]
    return [1.0, "a", [1.0]]


identifiers = st.from_regex(r"\A[a-z][a-z0-9_]{0,10}\Z")


@st.composite
def malformed(draw, kind, base):
    """``(table, path)``: ``base`` with one fault, and the path of the field at fault."""
    table = copy.deepcopy(base)
    nodes = list(_nodes(table))[1:]
    fault = draw(st.sampled_from(["missing", "type", "nonfinite", "huge", "negative",
                                  "length", "unknown", "range"]))

    def parent(path):
        node = table
        for key in path[:-1]:
            node = node[key]
        return node

    if fault == "missing":
        paths = [p for p, _ in nodes if isinstance(p[-1], str) and p[-1] not in OPTIONAL
                 and p[:-1] not in NAMED_ENTRIES]
        path = draw(st.sampled_from(paths))
        del parent(path)[path[-1]]
        return table, path
    if fault == "type":
        path = draw(st.sampled_from([p for p, _ in nodes]))
        old = parent(path)[path[-1]]
        parent(path)[path[-1]] = draw(st.sampled_from(_wrong_type(old)))
        return table, path
    if fault in ("nonfinite", "huge"):
        numbers = [p for p, v in nodes if isinstance(v, (int, float)) and not isinstance(v, bool)
                   and (fault == "nonfinite" or isinstance(v, float))]
        path = draw(st.sampled_from(numbers))
        parent(path)[path[-1]] = (draw(st.sampled_from([math.nan, math.inf, -math.inf]))
                                  if fault == "nonfinite" else
                                  draw(st.sampled_from([1, -1])) * 10 ** draw(st.integers(309, 400)))
        return table, path
    if fault == "negative":
        paths = [p for p, v in nodes if isinstance(v, float)
                 and (p[-1] in NOT_NEGATIVE or (isinstance(p[-1], int) and p[-2] in NOT_NEGATIVE))]
        path = draw(st.sampled_from(paths))
        parent(path)[path[-1]] = -draw(st.floats(1e-300, 1e300))
        return table, path
    if fault == "length":
        sized = [p for p, v in nodes if isinstance(v, list) and v and
                 p[-1] in ("com_mm", "inertia_kgm2", "start_deg", "amplitude_deg", "points",
                           "gains", "speeds", "coefficients")]
        if kind == "robot":
            sized.append(("joints",))
        path = draw(st.sampled_from(sized))
        value = parent(path)[path[-1]] if path != ("joints",) else table["joints"]
        if isinstance(value, dict):
            del value[list(value)[-1]]
        elif draw(st.booleans()):
            value.pop()
        else:
            last = value[-1]
            value.append(last + 1.0 if path[-1] == "speeds" else copy.deepcopy(last))
        return table, path
    if fault == "unknown":
        tables = [p for p, v in [((), table), *nodes] if isinstance(v, dict)
                  and p not in NAMED_ENTRIES]
        path = draw(st.sampled_from(tables))
        node = table
        for key in path:
            node = node[key]
        known = {k for p, _ in _nodes(base) for k in p if isinstance(k, str)}
        key = draw(identifiers.filter(lambda k: k not in known | OPTIONAL | {
            "extends", "kp_cur", "ki_cur", "yaw", "x", "y", "z"}))
        node[key] = draw(st.one_of(st.floats(allow_nan=False), st.text(max_size=5),
                                   st.booleans()))
        return table, (*path, key)
    # Out of range: a value of the right type that the field does not take.
    if kind == "scenario":
        table.setdefault("options", {})
        cases = [(("options", "elbow"), v) for v in (0, 2, 1.0, -1.0)] + [
            (("trajectory", "kind"), "spiral"), (("robot",), "no_such_robot"),
            (("duration_s",), 0.0), (("gains", 1, "ki_spd"), GAIN_FORMAT.max + 1),
            (("gains", 4, "kp_pos"), 1e6), (("options", "ik"), "verilog")]
        if "ik_points" in table["trajectory"]:
            cases += [(("trajectory", "ik_points"), 1), (("trajectory", "move_time_s"), 0.0)]
        if table["trajectory"]["kind"] == "ptp":
            cases += [(("trajectory", "profile"), "cubic")]
    else:
        speeds = table["joints"]["J2"]["viscous_friction"]["speeds"]
        cases = [(("kinematics",), "delta"), (("total_mass_kg",), 30.0),
                 (("joints", "J1", "encoder_counts_per_rev"), 2001),
                 (("joints", "J1", "encoder_counts_per_rev"), 0),
                 (("joints", "J2", "home_deg"), 1e3), (("joints", "J3", "min_deg"), 1e3),
                 (("joints", "J4", "type"), "prismatic"), (("joints", "J5", "motor"), "re99"),
                 (("joints", "J1", "link", "inertia_kgm2"), [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
                 (("joints", "J2", "viscous_friction", "speeds"), speeds[::-1])]
    path, value = draw(st.sampled_from(cases))
    parent(path)[path[-1]] = value
    return table, path


def _name_for(kind, mutated, base, path):
    """The field name for ``path`` in the file as written (``mutated``), falling back to
    ``base`` (the path of a removed key)."""
    for table in (mutated, base):
        try:
            return field_name(kind, table, path)
        except (KeyError, IndexError, ValueError):
            pass
    parent_name = field_name(kind, base, path[:-1]) if len(path) > 1 else ""
    key = path[-1]
    if isinstance(key, int):
        return f"{parent_name}[{key}]"
    return f"{parent_name}.{key}" if parent_name else (f"scenario.{key}" if kind == "scenario"
                                                        else key)


def assert_names(message, kind, mutated, base, path):
    """``message`` names the field at ``path``, or the array or the table holding it when
    the fault is an element or an entry of it."""
    candidates = [_name_for(kind, mutated, base, path[:depth])
                  for depth in range(len(path), 0, -1)]
    # An element is named by itself or by its array; a field by itself only.
    last_named = next(i for i, key in enumerate(reversed(path)) if isinstance(key, str)) \
        if any(isinstance(k, str) for k in path) else len(path) - 1
    assert any(name in message for name in candidates[:last_named + 1]), (message, candidates)


# ------------------------------------------------------------------ loaders

def _write(folder, name, text):
    path = Path(folder) / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


scenario_bases = st.sampled_from(sorted(SCENARIOS))


@settings(max_examples=300, **FIXED)
@given(data=st.data(), which=scenario_bases)
def test_malformed_scenarios_are_refused_by_name(data, which):
    base = SCENARIOS[which]
    table, path = data.draw(malformed("scenario", base))
    with tempfile.TemporaryDirectory() as folder:
        file = _write(folder, "bad.toml", to_toml(table))
        with pytest.raises(ScenarioError) as caught:
            load_scenario(file)
    assert_names(str(caught.value), "scenario", table, base, path)


@settings(max_examples=300, **FIXED)
@given(case=malformed("robot", ROBOT))
# A whole number beyond a float's range raised OverflowError from math.isfinite.
@example(case=({**ROBOT, "gravity_m_s2": 10 ** 400}, ("gravity_m_s2",)))
# Unknown keys were ignored, a misspelt optional one silently taking its default.
@example(case=({**ROBOT, "axis_clearance": 5.0}, ("axis_clearance",)))
def test_malformed_robot_files_are_refused_by_name(case):
    table, path = case
    with tempfile.TemporaryDirectory() as folder:
        file = _write(folder, "bad.toml", to_toml(table))
        with pytest.raises(RobotConfigError) as caught:
            load_robot(file)
    assert_names(str(caught.value), "robot", table, ROBOT, path)


def test_scenario_regressions():
    """Faults the loaders let through before, each refused by name."""
    step = SCENARIOS["step"]
    cases = [
        # elbow 1.0 passed for 1 and failed later in an integer format ("{elbow:+d}").
        ({**step, "options": {"elbow": 1.0}}, r"scenario\.options\.elbow must be 1 or -1"),
        # A gain beyond its register was refused only once an IC was built and written.
        ({**step, "gains": [*GAINS[:4], {**GAINS[4], "kp_spd": 16.0}]},
         r"scenario\.gains\[4\]\.kp_spd = 16\.0 does not fit its format UQ4\.12"),
        # Misspelt optional keys were ignored.
        ({**step, "trajectory": {**step["trajectory"], "dealy_s": 1.0}},
         r"scenario\.trajectory\.dealy_s is not a field here"),
        ({**step, "option": {"ik": "float"}}, r"scenario\.option is not a field here"),
        ({**step, "duration_s": 10 ** 400}, r"scenario\.duration_s must be a number"),
    ]
    with tempfile.TemporaryDirectory() as folder:
        for table, match in cases:
            with pytest.raises(ScenarioError, match=match):
                load_scenario(_write(folder, "bad.toml", to_toml(table)))


def test_robot_file_regressions(tmp_path):
    """``extends`` of another type, a file extending itself, and bytes that are not UTF-8
    raised TypeError, RecursionError and UnicodeDecodeError instead of the loader's error."""
    path = tmp_path / "arm.toml"
    path.write_text("extends = 5\n")
    with pytest.raises(RobotConfigError, match=r"extends in .* must be a robot name or a "
                                               r"\.toml path, got 5"):
        load_robot(path)
    path.write_text(f"extends = {json.dumps(str(path))}\n")
    with pytest.raises(RobotConfigError, match=r"extends itself"):
        load_robot(path)
    path.write_bytes(b'extends = "rvm1"\nnotes = "\xff"\n')
    with pytest.raises(RobotConfigError, match=r"is not valid TOML"):
        load_robot(path)


#: Things that break a TOML text when put somewhere in it.
BREAKERS = ["=", "[", "]", "{", "}", '"', "'", "\\", "\n=", "\x00", "= =", "\n[[", ",,",
            "\"\"\"", "#\n]", b"\xff", b"\xc3"]


@settings(max_examples=60, **FIXED)
@given(data=st.data(), which=st.sampled_from(["robot", *sorted(SCENARIOS)]))
def test_text_that_is_not_toml_is_refused(data, which):
    text = to_toml(ROBOT if which == "robot" else SCENARIOS[which]).encode()
    at = data.draw(st.integers(0, len(text)))
    breaker = data.draw(st.sampled_from(BREAKERS))
    broken = (text[:at] + (breaker if isinstance(breaker, bytes) else breaker.encode())
              + text[at:]) if data.draw(st.booleans()) else text[:at]
    try:
        tomllib.loads(broken.decode())
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        pass
    else:
        assume(False)
    with tempfile.TemporaryDirectory() as folder:
        file = _write(folder, "broken.toml", broken)
        load = load_robot if which == "robot" else load_scenario
        error = RobotConfigError if which == "robot" else ScenarioError
        with pytest.raises(error, match=r"file .*broken\.toml' is not valid TOML"):
            load(file)


# ------------------------------------------------------------------ valid files

gains = st.floats(0.0, GAIN_FORMAT.max, allow_subnormal=False)


@st.composite
def valid_scenarios(draw):
    which = draw(scenario_bases)
    table = copy.deepcopy(SCENARIOS[which])
    table["name"] = draw(st.text(max_size=12))
    table["duration_s"] = draw(st.floats(1e-3, 1e4))
    table["gains"] = [{k: draw(gains) for k in ("kp_pos", "kp_spd", "ki_spd")}
                      for _ in range(5)]
    options = {}
    if draw(st.booleans()):
        options["elbow"] = draw(st.sampled_from([1, -1]))
    if draw(st.booleans()):
        options["ik"] = draw(st.sampled_from(["hdl", "float"]))
    table["options"] = options
    trajectory = table["trajectory"]
    if which == "step":
        trajectory["amplitude_deg"] = draw(st.one_of(
            st.floats(-90, 90), st.lists(st.floats(-90, 90), min_size=5, max_size=5)))
        trajectory["period_s"] = draw(st.floats(1e-3, 10.0))
    elif which == "circle":
        trajectory["radius_mm"] = draw(st.floats(1e-3, 200.0))
        trajectory["ik_points"] = draw(st.integers(3, 1000))
    else:
        for point in trajectory["points"]:
            point["x"] = draw(st.floats(-500, 500))
        if draw(st.booleans()):
            trajectory.pop("dwell_s", None)
    return table


@settings(max_examples=100, **FIXED)
@given(table=valid_scenarios())
def test_valid_scenarios_load_with_their_values(table):
    with tempfile.TemporaryDirectory() as folder:
        scenario = load_scenario(_write(folder, "good.toml", to_toml(table)))
    assert scenario.name == table["name"] and scenario.duration == table["duration_s"]
    assert [(g.kp_pos, g.kp_spd, g.ki_spd) for g in scenario.gains] == \
        [(g["kp_pos"], g["kp_spd"], g["ki_spd"]) for g in table["gains"]]
    assert scenario.options.elbow == table["options"].get("elbow", 1)
    assert scenario.options.ik == table["options"].get("ik", "hdl")
    assert scenario.trajectory.kind == table["trajectory"]["kind"]


@st.composite
def valid_robots(draw):
    table = copy.deepcopy(ROBOT)
    scale = st.floats(0.25, 4.0)
    for joint in table["joints"].values():
        joint["link"]["mass_kg"] = draw(st.floats(0.0, 20.0))
        joint["gear_ratio"] = joint["gear_ratio"] * draw(scale)
        joint["coulomb_friction"] = draw(st.floats(0.0, 5.0))
        factor = draw(scale)
        friction = joint["viscous_friction"]
        friction["coefficients"] = [c * factor for c in friction["coefficients"]]
    for entry in table["geometry"].values():
        entry["mm"] = entry["mm"] * draw(scale)
    table["payload"]["mass_kg"] = draw(st.floats(0.0, 5.0))
    table["base_mass_kg"] = draw(st.floats(0.0, 50.0))
    table["gravity_m_s2"] = draw(st.floats(0.0, 20.0))
    if draw(st.booleans()):
        table["axis_clearance_mm"] = draw(st.floats(1e-3, 10.0))
    if draw(st.booleans()):
        table.pop("notes", None)
    moving = sum(j["link"]["mass_kg"] for j in table["joints"].values())
    table["total_mass_kg"] = table["base_mass_kg"] + moving
    assume(table["total_mass_kg"] > 0)
    return table


@settings(max_examples=100, **FIXED)
@given(table=valid_robots())
def test_valid_robot_files_load_with_their_values(table):
    with tempfile.TemporaryDirectory() as folder:
        robot = load_robot(_write(folder, "good.toml", to_toml(table)))
    joints = list(table["joints"].values())
    assert [j.gear_ratio for j in robot.joints] == [j["gear_ratio"] for j in joints]
    assert [j.link.mass for j in robot.joints] == [j["link"]["mass_kg"] for j in joints]
    assert robot.gravity == table["gravity_m_s2"] and robot.payload.mass == \
        table["payload"]["mass_kg"]
    assert math.isclose(robot.length("forearm"), table["geometry"]["forearm"]["mm"] * 1e-3)


# ------------------------------------------------------------------ the command line

def run_cli(*argv):
    """``motion-ic ARGV`` in this process: ``(status, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(argv))
    return status, out.getvalue(), err.getvalue()


@settings(max_examples=40, **FIXED)
@given(data=st.data(), which=st.sampled_from(["robot", *sorted(SCENARIOS)]))
def test_command_line_refuses_a_malformed_file_in_one_line(data, which):
    with tempfile.TemporaryDirectory() as folder:
        if which == "robot":
            table, path = data.draw(malformed("robot", ROBOT))
            robot_file = _write(folder, "arm.toml", to_toml(table))
            scenario = {**SCENARIOS["step"], "robot": str(robot_file)}
            names = (table, ROBOT, path, "robot")
        else:
            table, path = data.draw(malformed("scenario", SCENARIOS[which]))
            scenario = table
            names = (table, SCENARIOS[which], path, "scenario")
        file = _write(folder, "run.toml", to_toml(scenario))
        # The loader refuses it first: the command never gets to build an IC.
        with pytest.raises(ConfigError):
            load_scenario(file)
        status, out, err = run_cli("run", str(file), "--no-progress")
    mutated, base, path, kind = names
    assert status == 2 and out == ""
    assert err.startswith("motion-ic run: error: ") and err.endswith("\n")
    assert err.count("\n") == 1 and "Traceback" not in err
    assert_names(err, kind, mutated, base, path)


def test_command_line_names_an_unknown_scenario_file():
    status, out, err = run_cli("run", "/no/such/dir/scenario.toml")
    assert status == 2 and out == ""
    assert err == ("motion-ic run: error: cannot read scenario file "
                   "'/no/such/dir/scenario.toml': [Errno 2] No such file or directory: "
                   "'/no/such/dir/scenario.toml'\n")
