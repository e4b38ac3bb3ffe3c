"""``motion-ic sweep``: a design of experiments over closed-loop runs, on Dask.

A sweep file (TOML) names the runs' fixed settings and the parameters that vary, on a grid
(every combination) or at random (``points`` draws from a seeded generator)::

    name = "line_tolerance"
    scenario = "line"              # built-in, or a scenario .toml/.yaml path (from the cwd)
    controller = "float"           # float (default: fast), model (the IC's arithmetic in its
                                   # bit-true models) or hdl (the IC's gateware)
    engine = "verilator"           # hdl only; default: the fastest available
    duration_s = 1.5               # seconds of motion per run (default: the scenario's)
    settle_s = 0.3                 # holding before the motion (default 0.3)
    design = "random"              # grid | random
    points = 100                   # random only: how many draws
    seed = 1                       # random only (default 0)
    metric = "max_cartesian_error_mm"   # the column the plots and the statistics show
    traces = false                 # true: each point's traces.csv beside the table too

    [parameters]
    R_pct = { uniform = [-10, 10], each_joint = true }

and on a grid (``design = "grid"``; every combination, 3 x 4 points here)::

    [parameters]
    kp_pos = { values = [1.6, 2.4, 3.2] }
    payload_kg = { linspace = [0.0, 1.2, 4] }      # 4 values from 0 to 1.2 kg

Parameters (name: meaning, allowed range):

``scenario``          the scenario (names, as the fixed field takes them)
``controller``        ``float``, ``model`` or ``hdl``
``feedforward``       speed feedforward mode (:data:`FEEDFORWARD_MODES`)
``feedforward_gain``  ``FF_GAIN`` of every axis, within :data:`GAIN_FORMAT`
``feedforward_accel_s``  s of planned acceleration in the firmware's feedforward, [0, 0.1]
``friction_feedforward``  ``on`` or ``off``: the firmware's friction feedforward (TRQ_FF)
``ramp_s``            s of a line's or a circle's pace ramps, [0, 1] and at most half of its
                      ``move_time_s`` (``trajectory.ramp_s``)
``quantum_us``        co-simulation quantum, us, (0, 100]
``kp_pos``, ``kp_spd``, ``ki_spd``   the loop gain of every axis (register value, within
                      :data:`GAIN_FORMAT`); ``J2.kp_spd``: of one axis
``payload_kg``        the payload's mass, kg, [0, 100] (its inertia scales with it)
``friction_pct``      joint friction (viscous table and Coulomb), % off nominal, > -100
``speed_width``       bits of every axis's speed estimate, integer in [2, 16] (controller
                      ``model``: the IC's plan parameter, :class:`description.plan.AxisPlan`)
``angle_bits``        the IK unit's internal angle bits, integer in [16, 30] (controller
                      ``model``, :class:`hdl.ik.IKPlan`); with ``speed_width`` the word
                      lengths a ``motion-ic wordlength`` proposal changes
``R_pct``, ``L_pct``, ``Kt_pct``, ``J_pct``   armature resistance, inductance, torque
                      constant (and with it the back-EMF constant, the same constant in SI)
                      and rotor inertia of every motor, % off nominal, > -100

``friction_pct`` and the motor tolerances take a joint prefix (``J3.R_pct``: that joint's
motor only; with the unprefixed one as well, the two factors multiply), and at random
``each_joint = true`` draws one value per joint (columns ``J1.R_pct`` ... ``J5.R_pct``).
A grid parameter gives ``values`` (a list) or ``linspace = [first, last, count]``; a random
one ``uniform = [low, high]``, ``normal = [mean, sd]`` or ``choice = [...]``.

The plant's parameters change the plant only: the IC (or the float cascade) keeps the
nominal description and gains it was built and tuned for (``run_scenario``'s
``plant_robot``), which is what a tolerance study asks.

Each point is one run (:func:`run_point`, a Dask task); its :func:`cosim.summary.run_summary`
figures, flattened (``J1.max_error_counts``, ...), land in a row beside the point's
parameters, its ``point_id`` (a hash of them and of the fixed settings) and its
``status`` (``ok`` or ``failed`` with the ``error`` text). With an output table every finished
point is written at once to ``OUTPUT.parts/<point_id>.parquet`` (written aside and renamed,
so a crash loses no finished point), and the table (Parquet, or CSV when the name ends in
``.csv``) is made from the parts when the sweep ends; a rerun with the same output skips
the points it finds there (failed ones too, unless ``retry_failed``). Random draws are made
point by point, so a larger ``points`` with the same seed keeps the first points and runs
only the new ones.
"""

import hashlib
import itertools
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from description.errors import ConfigError
from description.formats import GAIN_FORMAT
from description.tables import Table
from firmware_model.scenarios import AUTO_LEAD, FEEDFORWARD_ACCEL_MAX_S, FEEDFORWARD_MODES


__all__ = ["SweepError", "Parameter", "SweepSpec", "SweepResult", "spec_from_table",
           "load_spec", "design_points", "point_id", "run_point", "plant_robot", "run_sweep",
           "ResultStore", "write_plots", "metric_stats", "DESIGNS", "MOTOR_TOLERANCES",
           "PARAMETERS", "JOINT_PARAMETERS", "DEFAULT_METRIC"]


#: How points are chosen.
DESIGNS = ("grid", "random")
#: Motor tolerance parameters and the :class:`description.robot.Motor` fields each scales.
MOTOR_TOLERANCES = {
    "R_pct": ("armature_resistance",),
    "L_pct": ("armature_inductance",),
    "Kt_pct": ("torque_constant", "back_emf_constant"),
    "J_pct": ("rotor_inertia",),
}
_GAINS = ("kp_pos", "kp_spd", "ki_spd")
#: Parameters that take a joint prefix (``J2.R_pct``).
JOINT_PARAMETERS = (*_GAINS, "friction_pct", *MOTOR_TOLERANCES)
_CONTROLLERS = ("float", "hdl", "model")
#: Word lengths of the IC's plan that only the model controller builds per point.
_FORMATS = ("speed_width", "angle_bits")
_ENGINES = ("verilator", "amaranth")
#: The column plotted and summarized unless the file names another.
DEFAULT_METRIC = "max_cartesian_error_mm"
#: The most points a grid may hold.
MAX_GRID_POINTS = 100_000
#: Fixed settings every point carries (and its hash covers).
_FIXED = ("scenario", "controller", "engine", "duration_s", "settle_s")


class SweepError(ConfigError):
    """A sweep file's field is missing or out of range; the message names it
    (``sweep.parameters.R_pct.uniform[0] must be > -100 ...``)."""


class _Table(Table):
    error = SweepError
    number_text = "a number"


# ---------------------------------------------------------------------------- ranges

@dataclass(frozen=True)
class _Range:
    """The allowed values of a numeric parameter: ``low < x`` (or ``<=``) and ``x <= high``."""

    low: float
    high: float
    low_open: bool = False
    what: str = ""
    integer: bool = False

    def check(self, value, name):
        low_ok = value > self.low if self.low_open else value >= self.low
        if not (low_ok and value <= self.high) or (self.integer and value != int(value)):
            bracket = "(" if self.low_open else "["
            kind = "be an integer in " if self.integer else "lie in "
            raise SweepError(f"{name} must {kind}{bracket}{self.low:g}, {self.high:g}]"
                             + (f" ({self.what})" if self.what else "") + f", got {value!r}")
        return int(value) if self.integer else value


_PERCENT = _Range(-100.0, math.inf, low_open=True, what="% off the nominal value")
_GAIN = _Range(GAIN_FORMAT.min, GAIN_FORMAT.max, what=f"a gain register in {GAIN_FORMAT}")

#: Numeric parameters and their ranges; the others take one of a list of names.
PARAMETERS = {
    "scenario": None,
    "controller": _CONTROLLERS,
    "feedforward": FEEDFORWARD_MODES,
    "feedforward_gain": _GAIN,
    "feedforward_accel_s": _Range(0.0, FEEDFORWARD_ACCEL_MAX_S,
                                  what="s of the planned acceleration, firmware feedforward"),
    "friction_feedforward": ("on", "off"),
    "ramp_s": _Range(0.0, 1.0, what="s of the pace's ramps, line or circle"),
    "quantum_us": _Range(0.0, 100.0, low_open=True, what="us"),
    "payload_kg": _Range(0.0, 100.0, what="kg"),
    **{gain: _GAIN for gain in _GAINS},
    "friction_pct": _PERCENT,
    **{name: _PERCENT for name in MOTOR_TOLERANCES},
    "speed_width": _Range(2, 16, what="bits of the speed estimate", integer=True),
    "angle_bits": _Range(16, 30, what="bits of the IK unit's angles", integer=True),
}


# ---------------------------------------------------------------------------- the spec

@dataclass(frozen=True)
class Parameter:
    """One varied parameter.

    Attributes
    ----------
    name : str
        As written in the file (``R_pct``, ``J2.kp_spd``).
    columns : tuple of str
        Its columns in the table: ``(name,)``, or one per joint with ``each_joint``.
    values : tuple or None
        Grid: the values, in order.
    distribution : str or None
        Random: ``uniform``, ``normal`` or ``choice``.
    arguments : tuple
        Random: ``(low, high)``, ``(mean, sd)`` or the choices.
    """

    name: str
    columns: tuple
    values: tuple | None = None
    distribution: str | None = None
    arguments: tuple = ()


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (see the module docstring).

    Attributes
    ----------
    name : str
    design : {"grid", "random"}
    fixed : dict
        The settings every point shares: ``scenario``, ``controller``, ``engine``,
        ``duration_s``, ``settle_s`` (None where the run's default applies).
    parameters : tuple of Parameter
    points : int or None
        Random: the number of draws.
    seed : int
    metric : str
    description : str
    traces : bool
        Keep each point's traces (``OUTPUT.traces/<point_id>.csv``, the columns of
        ``motion-ic run -o``'s ``traces.csv``).
    """

    name: str
    design: str
    fixed: dict
    parameters: tuple
    points: int | None = None
    seed: int = 0
    metric: str = DEFAULT_METRIC
    description: str = ""
    traces: bool = False

    @property
    def columns(self):
        """The varied columns, in the file's order."""
        return tuple(c for p in self.parameters for c in p.columns)


def _load_scenario(name, field_name):
    """The scenario ``name`` (built-in or file), its errors naming ``field_name``."""
    from firmware_model.scenarios import builtin_scenarios, load_scenario

    builtin = builtin_scenarios()
    if name in builtin:
        return builtin[name]
    if Path(name).suffix.lower() in (".toml", ".yaml", ".yml"):
        try:
            return load_scenario(name)
        except ConfigError as error:
            raise SweepError(f"{field_name}: {error}") from None
    raise SweepError(f"{field_name} must be one of {', '.join(sorted(builtin))} or a "
                     f".toml/.yaml scenario file, got {name!r}")


def _split(name):
    """``("J2", "kp_spd")`` for ``J2.kp_spd``, ``(None, "R_pct")`` for ``R_pct``."""
    joint, _, base = name.rpartition(".")
    return (joint or None), base


def _check_value(name, value, field_name, joints):
    """``value`` of parameter ``name`` checked against its range or choices."""
    joint, base = _split(name)
    allowed = PARAMETERS[base]
    if base == "scenario":
        if not isinstance(value, str):
            raise SweepError(f"{field_name} must be a scenario name or file, got {value!r}")
        _load_scenario(value, field_name)
        return value
    if isinstance(allowed, tuple):
        if value not in allowed:
            raise SweepError(f"{field_name} must be one of {', '.join(allowed)}, got {value!r}")
        return value
    t = _Table({}, "")
    return allowed.check(t.check_number(value, field_name), field_name)


def _parameter(t, name, design, joints):
    """The parameter ``name`` of table ``t`` (``sweep.parameters``)."""
    joint, base = _split(name)
    if base not in PARAMETERS:
        raise SweepError(f"{t.name(name)} is not a sweep parameter; the parameters are "
                         f"{', '.join(PARAMETERS)} (and J<n>.<name> for "
                         f"{', '.join(JOINT_PARAMETERS)})")
    if joint is not None:
        if base not in JOINT_PARAMETERS:
            raise SweepError(f"{t.name(name)}: {base} takes no joint prefix (only "
                             f"{', '.join(JOINT_PARAMETERS)} do)")
        if joint not in joints:
            raise SweepError(f"{t.name(name)}: {joint} is not a joint of the robot "
                             f"({', '.join(joints)})")
    p = t.sub(name)
    field_name = p.path
    if design == "grid":
        p.only(("values", "linspace"))
        if p.has("values") == p.has("linspace"):
            raise SweepError(f"{field_name} must give either values = [...] or "
                             f"linspace = [first, last, count] (a grid parameter)")
        if p.has("values"):
            items = p.items("values")
            if not items:
                raise SweepError(f"{p.name('values')} must hold at least one value")
            values = tuple(_check_value(name, v, path, joints) for path, v in items)
        else:
            if PARAMETERS[base] is None or isinstance(PARAMETERS[base], tuple):
                raise SweepError(f"{p.name('linspace')}: {base} takes names; give values")
            first, last, count = p.vector("linspace", 3)
            if count < 1 or count != int(count):
                raise SweepError(f"{p.name('linspace')}[2] must be an integer count >= 1, "
                                 f"got {count:g}")
            values = tuple(float(v) for v in np.linspace(first, last, int(count)))
            for i, v in enumerate(values):
                _check_value(name, v, f"{p.name('linspace')} value {i} ({v:g})", joints)
        return Parameter(name, (name,), values=values)
    p.only(("uniform", "normal", "choice", "each_joint"))
    given = [d for d in ("uniform", "normal", "choice") if p.has(d)]
    if len(given) != 1:
        raise SweepError(f"{field_name} must give one of uniform = [low, high], "
                         f"normal = [mean, sd] or choice = [...] (a random parameter)")
    distribution = given[0]
    each = p.flag("each_joint", False)
    if each and (joint is not None or base not in JOINT_PARAMETERS):
        raise SweepError(f"{p.name('each_joint')}: only an unprefixed "
                         f"{', '.join(JOINT_PARAMETERS)} draws per joint")
    columns = tuple(f"{j}.{base}" for j in joints) if each else (name,)
    numeric = not (PARAMETERS[base] is None or isinstance(PARAMETERS[base], tuple))
    if distribution == "choice":
        items = p.items("choice")
        if not items:
            raise SweepError(f"{p.name('choice')} must hold at least one value")
        arguments = tuple(_check_value(name, v, path, joints) for path, v in items)
    elif not numeric:
        raise SweepError(f"{p.name(distribution)}: {base} takes names; give choice = [...]")
    elif distribution == "uniform":
        low, high = p.vector("uniform", 2)
        if not low <= high:
            raise SweepError(f"{p.name('uniform')} must be [low, high] with low <= high, "
                             f"got [{low:g}, {high:g}]")
        _check_value(name, low, f"{p.name('uniform')}[0]", joints)
        _check_value(name, high, f"{p.name('uniform')}[1]", joints)
        arguments = (low, high)
    else:
        mean, sd = p.vector("normal", 2)
        if not sd >= 0:
            raise SweepError(f"{p.name('normal')}[1] must be a standard deviation >= 0, "
                             f"got {sd:g}")
        _check_value(name, mean, f"{p.name('normal')}[0]", joints)
        arguments = (mean, sd)
    return Parameter(name, columns, distribution=distribution, arguments=arguments)


def spec_from_table(table, path="sweep"):
    """Build and validate a :class:`SweepSpec` from a parsed table.

    Raises
    ------
    SweepError
        A field is missing, of the wrong type or out of range; the message names it and
        its allowed values.
    """
    t = _Table(table, path)
    t.only(("name", "description", "design", "points", "seed", "metric", "parameters",
            "traces", *_FIXED))
    design = t.text("design", choices=DESIGNS)
    params = t.sub("parameters")
    if not params.table:
        raise SweepError(f"{params.path} must name at least one parameter")
    if "scenario" in params.table:
        if t.has("scenario"):
            raise SweepError(f"{t.name('scenario')}: give the scenario either as a fixed "
                             f"field or as a parameter, not both")
        fixed = {"scenario": None}
    else:
        fixed = {"scenario": t.text("scenario")}
    for key in ("controller", "engine"):
        if t.has(key) and key in params.table:
            raise SweepError(f"{t.name(key)}: give {key} either as a fixed field or as a "
                             f"parameter, not both")
    fixed["controller"] = (None if "controller" in params.table
                           else t.text("controller", "float", choices=_CONTROLLERS))
    fixed["engine"] = t.text("engine", None, choices=_ENGINES) if t.has("engine") else None
    fixed["duration_s"] = t.number("duration_s", positive=True) if t.has("duration_s") else None
    fixed["settle_s"] = t.number("settle_s", 0.3, nonnegative=True)
    # The joints the prefixes may name: those of every scenario the sweep runs.
    if fixed["scenario"] is not None:
        scenarios = [_load_scenario(fixed["scenario"], t.name("scenario"))]
    else:
        varied = _parameter(params, "scenario", design, ())
        scenarios = [_load_scenario(name, params.name("scenario"))
                     for name in (varied.values or varied.arguments)]
    from description.robot import load_robot
    joint_sets = {load_robot(s.robot).joint_names for s in scenarios}
    if len(joint_sets) > 1:
        raise SweepError(f"{params.name('scenario')}: the scenarios must be for robots with "
                         f"the same joints, got {sorted(joint_sets)}")
    joints = next(iter(joint_sets))
    parameters = tuple(_parameter(params, name, design, joints) for name in params.table)
    formats = [p.name for p in parameters if p.name in _FORMATS]
    if formats and fixed["controller"] not in (None, "model"):
        raise SweepError(f"{params.name(formats[0])}: a word length is built per point by "
                         f"the model controller only; set controller = \"model\" (the "
                         f"sweep runs {fixed['controller']!r})")
    if any(p.name == "ramp_s" for p in parameters):
        bad = [s for s in scenarios if s.trajectory.kind not in ("line", "circle")]
        if bad:
            raise SweepError(f"{params.name('ramp_s')}: a pace ramp needs a line or a circle; "
                             f"scenario {bad[0].name} is a {bad[0].trajectory.kind}")
    if design == "grid":
        for key in ("points", "seed"):
            if t.has(key):
                raise SweepError(f"{t.name(key)} is for design = \"random\"; a grid runs "
                                 f"every combination of its values")
        count = math.prod(len(p.values) for p in parameters)
        if count > MAX_GRID_POINTS:
            raise SweepError(f"{params.path}: the grid holds {count} points, more than "
                             f"{MAX_GRID_POINTS}; use fewer values or design = \"random\"")
        points, seed = None, 0
    else:
        points = t.integer("points", 1)
        seed = t.raw("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SweepError(f"{t.name('seed')} must be an integer >= 0, got {seed!r}")
    return SweepSpec(name=t.text("name"), design=design, fixed=fixed, parameters=parameters,
                     points=points, seed=seed, metric=t.text("metric", DEFAULT_METRIC),
                     description=t.text("description", ""), traces=t.flag("traces", False))


def load_spec(path):
    """Read and validate a sweep file (TOML).

    Raises
    ------
    SweepError
        Unreadable or malformed file, or an invalid field (named).
    """
    path = Path(path)
    if path.suffix.lower() != ".toml":
        raise SweepError(f"sweep file {str(path)!r} must end in .toml")
    try:
        table = tomllib.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise SweepError(f"cannot read sweep file {str(path)!r}: {exc}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SweepError(f"sweep file {str(path)!r} is not valid TOML: {exc}") from None
    return spec_from_table(table)


# ---------------------------------------------------------------------------- points

def design_points(spec):
    """The points of ``spec``, in a stable order: dicts of the fixed settings and the
    varied columns (numbers as float)."""
    fixed = {k: v for k, v in spec.fixed.items() if v is not None}
    if spec.design == "grid":
        names = [p.name for p in spec.parameters]
        return [{**fixed, **dict(zip(names, combo))}
                for combo in itertools.product(*(p.values for p in spec.parameters))]
    rng = np.random.default_rng(spec.seed)
    points = []
    for _ in range(spec.points):
        point = dict(fixed)
        for p in spec.parameters:
            for column in p.columns:
                if p.distribution == "uniform":
                    value = float(rng.uniform(*p.arguments))
                elif p.distribution == "normal":
                    value = float(rng.normal(*p.arguments))
                else:
                    value = p.arguments[int(rng.integers(len(p.arguments)))]
                point[column] = value
        points.append(point)
    return points


def point_id(point):
    """A stable hash of a point's settings and parameters (16 hex digits)."""
    text = json.dumps(point, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _factor(point, joint, name):
    """The scale factor of a percentage parameter for ``joint``: the unprefixed and the
    joint's own values multiply."""
    return (1 + point.get(name, 0.0) / 100) * (1 + point.get(f"{joint}.{name}", 0.0) / 100)


def plant_robot(robot, point):
    """``robot`` with the plant parameters of ``point`` applied (motor tolerances, friction,
    payload); ``robot`` itself when the point changes none."""
    from description.robot import FrictionTable

    joints = []
    for j in robot.joints:
        motor = j.motor
        changes = {}
        for name, fields in MOTOR_TOLERANCES.items():
            f = _factor(point, j.name, name)
            if f != 1.0:
                changes.update({fld: getattr(motor, fld) * f for fld in fields})
        if changes:
            j = replace(j, motor=replace(motor, **changes))
        f = _factor(point, j.name, "friction_pct")
        if f != 1.0:
            table = j.viscous_friction
            j = replace(j, coulomb_friction=j.coulomb_friction * f,
                        viscous_friction=FrictionTable(
                            table.speeds, tuple(c * f for c in table.coefficients)))
        joints.append(j)
    out = replace(robot, joints=tuple(joints))
    if "payload_kg" in point:
        payload = robot.payload
        mass = point["payload_kg"]
        ratio = mass / payload.mass if payload.mass > 0 else 0.0
        inertia = tuple(tuple(v * ratio for v in row) for row in payload.inertia)
        out = replace(out, payload=replace(payload, mass=mass, inertia=inertia))
    return out


def _scenario_of(point, scenario=None):
    """The point's scenario (``scenario``, or loaded from its name) with its gains and
    feedforward applied."""
    from description.robot import load_robot

    if scenario is None:
        scenario = _load_scenario(point["scenario"], "scenario")
    gains = []
    for joint, g in zip(load_robot(scenario.robot).joint_names, scenario.gains):
        changes = {}
        for key in _GAINS:
            for name in (key, f"{joint}.{key}"):
                if name in point:
                    changes[key] = point[name]
        gains.append(replace(g, **changes))
    options = scenario.options
    if "feedforward" in point:
        options = replace(options, feedforward=point["feedforward"])
    if "feedforward_gain" in point:
        options = replace(options, feedforward_gain=point["feedforward_gain"])
    if "feedforward_accel_s" in point:
        options = replace(options, feedforward_accel_s=point["feedforward_accel_s"])
    if "friction_feedforward" in point:
        options = replace(options, friction_feedforward=point["friction_feedforward"] == "on")
    if options.feedforward_accel_s != AUTO_LEAD and options.feedforward_accel_s \
            and options.feedforward != "firmware":
        raise SweepError(f"feedforward_accel_s = {options.feedforward_accel_s:g} needs "
                         f"feedforward = \"firmware\" (the point runs with "
                         f"{options.feedforward!r})")
    trajectory = scenario.trajectory
    if "ramp_s" in point:
        ramp = point["ramp_s"]
        if trajectory.kind not in ("line", "circle"):
            raise SweepError(f"ramp_s = {ramp:g} needs a line or a circle (the point runs "
                             f"{scenario.name}, a {trajectory.kind})")
        if ramp > trajectory.move_time_s / 2:
            raise SweepError(f"ramp_s = {ramp:g} must be at most half of the scenario's "
                             f"move_time_s ({trajectory.move_time_s:g} s)")
        trajectory = replace(trajectory, ramp_s=ramp)
    return replace(scenario, gains=tuple(gains), options=options, trajectory=trajectory)


def _flatten(summary):
    """A run's summary as one row of scalars."""
    row = {}
    for key, value in summary.items():
        if key == "joints":
            for j in value:
                for k, v in j.items():
                    if k != "name":
                        row[f"{j['name']}.{k}"] = v
        elif key == "faults_seen":
            row["faults_seen"] = sum(value.values())
            row["faults"] = json.dumps(value, sort_keys=True)
        elif key == "speed_loop_saturated_ticks":
            row["speed_loop_saturated_ticks"] = sum(v["ticks"] for v in value.values())
        elif key == "rise_time_ms":
            for joint, times in value.items():
                row[f"{joint}.rise_time_ms"] = (float(np.mean(times)) if times
                                                else float("nan"))
        elif isinstance(value, (str, int, float, bool)) or value is None:
            row[key] = value
    return row


def run_point(point, scenario=None, traces=False):
    """Run one point (the Dask task); returns its row: ``point_id``, ``status``, ``error``,
    the point and, when it ran, its flattened figures. Never raises for a failed run: the
    failure is the row's ``error``. With ``traces`` the row also carries the run's
    ``traces.csv`` text as ``_trace_csv`` (the client writes it: a worker on another
    machine has no access to the output's folder).

    ``scenario`` is the point's scenario as the sweep loaded it (so a worker on another
    machine needs no scenario file); None loads it from the point's name."""
    from cosim.run import RunOptions, run_scenario
    from cosim.summary import run_summary
    from description.plan import DEFAULT_CLOCK_HZ
    from description.robot import load_robot

    row = {"point_id": point_id(point), "status": "ok", "error": None, **point}
    start, cpu = time.perf_counter(), time.process_time()
    try:
        scenario = _scenario_of(point, scenario)
        quantum = (None if "quantum_us" not in point
                   else round(point["quantum_us"] * 1e-6 * DEFAULT_CLOCK_HZ))
        options = RunOptions(engine=point.get("engine"), controller=point["controller"],
                             quantum=quantum, settle=point["settle_s"],
                             duration=point.get("duration_s"), progress=False)
        robot = plant_robot(load_robot(scenario.robot), point)
        formats = {k: int(point[k]) for k in _FORMATS if k in point}
        if point["controller"] == "model":
            from cosim.run import run_model
            result = run_model(scenario, options, plant_robot=robot, **formats)
        elif formats:
            raise SweepError(f"{', '.join(formats)}: a word length is built per point by "
                             f"the model controller only, not {point['controller']!r}")
        else:
            result = run_scenario(scenario, options, plant_robot=robot)
        figures = _flatten(run_summary(result))
        # The point's own columns stay as the sweep named them.
        row.update({k: v for k, v in figures.items() if k not in point})
        row["run_scenario"] = figures.get("scenario")
        if traces:
            import tempfile
            from cosim.outputs import write_trace
            with tempfile.TemporaryDirectory() as folder:
                row["_trace_csv"] = write_trace(result.trace,
                                                Path(folder) / "traces.csv").read_text()
    except Exception as error:   # a failed point is a result of the sweep
        row.update(status="failed", error=f"{type(error).__name__}: {error}")
    row["point_wall_s"] = time.perf_counter() - start
    # Below point_wall_s when other processes share the worker's core.
    row["point_cpu_s"] = time.process_time() - cpu
    row["host"] = os.uname().nodename
    return row


def _failed_row(point, error):
    return {"point_id": point_id(point), "status": "failed",
            "error": f"{type(error).__name__}: {error}", **point}


# ---------------------------------------------------------------------------- results

class ResultStore:
    """Finished points of a sweep: one Parquet file per point in ``OUTPUT.parts/``, and the
    table made from them.

    Parameters
    ----------
    output : path or None
        ``*.parquet`` or ``*.csv``; None keeps the rows in memory only.

    Raises
    ------
    SweepError
        If ``output`` ends in neither.
    """

    SUFFIXES = (".parquet", ".csv")

    def __init__(self, output):
        self.output = None if output is None else Path(output)
        self.rows = {}
        if self.output is None:
            return
        if self.output.suffix.lower() not in self.SUFFIXES:
            raise SweepError(f"-o {str(self.output)!r}: the results table must end in "
                             f".parquet or .csv")
        self.parts = self.output.with_name(self.output.name + ".parts")
        if self.parts.is_dir():
            import pyarrow.parquet as pq
            for part in sorted(self.parts.glob("*.parquet")):
                for row in pq.read_table(part).to_pylist():
                    self.rows[row["point_id"]] = row

    def add_trace(self, point_id, text):
        """Write a point's traces to ``OUTPUT.traces/<point_id>.csv`` (aside, then renamed);
        returns the file's path relative to the table's folder."""
        folder = self.output.with_name(self.output.name + ".traces")
        folder.mkdir(parents=True, exist_ok=True)
        final = folder / f"{point_id}.csv"
        partial = folder / f".{point_id}.csv.partial"
        partial.write_text(text)
        partial.replace(final)
        return str(final.relative_to(self.output.parent))

    def add(self, row):
        """Keep ``row``; with an output, write its part file (aside, then renamed)."""
        self.rows[row["point_id"]] = row
        if self.output is None:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.parts.mkdir(parents=True, exist_ok=True)
        final = self.parts / f"{row['point_id']}.parquet"
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        pq.write_table(pa.Table.from_pylist([row]), tmp)
        os.replace(tmp, final)

    def table(self, order):
        """The rows of the point ids ``order``, in that order, as a :class:`pyarrow.Table`
        (the part files of other points, from an earlier design, stay in ``.parts/``)."""
        import pyarrow as pa
        ids = [i for i in dict.fromkeys(order) if i in self.rows]
        if not ids:
            return pa.table({})
        tables = [pa.Table.from_pylist([self.rows[i]]) for i in ids]
        return pa.concat_tables(tables, promote_options="permissive")

    def write(self, order):
        """Write the table of the points ``order`` (atomically); returns its path, or None
        without an output."""
        if self.output is None:
            return None
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
        table = self.table(order)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.output.with_name(f".{self.output.name}.{os.getpid()}.tmp")
        if self.output.suffix.lower() == ".csv":
            pacsv.write_csv(table, tmp)
        else:
            pq.write_table(table, tmp)
        os.replace(tmp, self.output)
        return self.output


def metric_stats(values):
    """Count, mean, standard deviation, min, 5/50/95th percentiles and max of ``values``
    (the NaNs left out)."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"count": 0}
    p5, p50, p95 = np.percentile(v, [5, 50, 95])
    return {"count": int(v.size), "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if v.size > 1 else 0.0, "min": float(v.min()),
            "p5": float(p5), "p50": float(p50), "p95": float(p95), "max": float(v.max())}


def write_plots(spec, rows, output):
    """The sweep's plot beside the table ``output``: the metric against the parameter of a
    one-parameter grid, or its histogram for a random sweep; returns the files written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok" and r.get(spec.metric) is not None]
    if not ok:
        return []
    output = Path(output)
    stem = output.with_suffix("")
    title = f"{spec.name}: {spec.metric} over {len(ok)} points"
    if spec.design == "random":
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
        values = [r[spec.metric] for r in ok]
        ax.hist(values, bins=max(5, min(30, len(values) // 4)), color="tab:blue",
                edgecolor="white")
        stats = metric_stats(values)
        ax.axvline(stats["p95"], color="tab:red", linestyle="--",
                   label=f"95th percentile {stats['p95']:.3f}")
        ax.set_xlabel(spec.metric)
        ax.set_ylabel("points")
        ax.legend()
        path = Path(f"{stem}_{spec.metric}_hist.png")
    elif len(spec.parameters) == 1:
        name = spec.parameters[0].name
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
        xs = [r[name] for r in ok]
        ys = [r[spec.metric] for r in ok]
        ax.plot(xs, ys, marker="o")
        ax.set_xlabel(name)
        ax.set_ylabel(spec.metric)
        ax.grid(True, alpha=0.3)
        path = Path(f"{stem}_{spec.metric}_vs_{name.replace('.', '_')}.png")
    else:
        return []
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return [path]


# ---------------------------------------------------------------------------- running

@dataclass
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    spec : SweepSpec
    rows : list of dict
        Every point's row, in the design's order (the skipped ones from the earlier run).
    ran, skipped, failed : int
        Points run now, found finished, and failed among all rows.
    wall_s : float
        From the first submission to the last result.
    workers : int
        Workers of the cluster when the points were submitted.
    scheduler : str
        Its address.
    files : list of pathlib.Path
    interrupted : bool
        Stopped by Ctrl-C before every point finished.
    """

    spec: SweepSpec
    rows: list
    ran: int = 0
    skipped: int = 0
    failed: int = 0
    wall_s: float = 0.0
    workers: int = 0
    scheduler: str = ""
    files: list = field(default_factory=list)
    interrupted: bool = False

    @property
    def points_per_s(self):
        return self.ran / self.wall_s if self.wall_s > 0 else 0.0


def _progress(total, enabled):
    from tqdm import tqdm
    return tqdm(total=total, unit="point", file=sys.stderr, disable=not enabled,
                mininterval=0.2 if sys.stderr.isatty() else 5.0, leave=False)


def prepare_models(points, cache_dir=None):
    """Build (or find in the model cache, ``$MOTION_IC_CACHE``) the compiled IC of every
    hdl point once, here, before the workers load it."""
    from description.plan import ICPlan
    from description.robot import load_robot

    builds = set()
    for p in points:
        if p.get("controller") == "hdl" and p.get("engine") in (None, "verilator"):
            scenario = _scenario_of(p)
            builds.add((scenario.robot, scenario.options.current_loop))
    if not builds:
        return
    from .engines import EngineUnavailable
    from .engines.verilator import VerilatorEngine
    for robot, current_loop in sorted(builds):
        plan = ICPlan.build(robot=load_robot(robot), current_loop=current_loop)
        try:
            VerilatorEngine(plan, cache_dir=cache_dir).close()
        except EngineUnavailable:
            return      # the points fall back to Amaranth's simulator, each on its own


def _local_cluster(workers):
    import logging
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, silence_logs=logging.ERROR)


def run_sweep(spec, output=None, *, workers=None, scheduler=None, progress=True,
              retry_failed=False, plots=True):
    """Run the points of ``spec`` not yet in ``output`` on Dask; returns a
    :class:`SweepResult`.

    Parameters
    ----------
    spec : SweepSpec
    output : path or None
        The results table (``.parquet`` or ``.csv``) and its ``.parts/`` folder.
    workers : int or None
        Workers of the local cluster started for the sweep (one process of one thread each;
        default one per core). Not with ``scheduler``.
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://host:port``) whose workers run the
        points; they must import this project.
    progress : bool
        A progress bar over the points, on stderr.
    retry_failed : bool
        Run again the points recorded as failed.
    plots : bool
        Write the plot beside ``output``.

    Raises
    ------
    SweepError
        ``workers`` with ``scheduler``, or ``workers`` < 1, or a bad ``output``.
    """
    from distributed import Client, as_completed

    if scheduler is not None and workers is not None:
        raise SweepError("--workers is for the local cluster; a --scheduler's cluster has "
                         "its own workers")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):
        raise SweepError(f"--workers must be an integer >= 1, got {workers!r}")
    if spec.traces and output is None:
        raise SweepError(f"sweep {spec.name!r}: traces = true needs an output table "
                         f"(-o): the traces are written beside it")
    store = ResultStore(output)
    points = design_points(spec)
    ids = [point_id(p) for p in points]
    done = {i for i, r in store.rows.items()
            if r.get("status") == "ok" or (r.get("status") == "failed" and not retry_failed)}
    todo = [p for p, i in zip(points, ids) if i not in done]
    # Two points alike run once.
    todo = list({point_id(p): p for p in todo}.values())
    result = SweepResult(spec, [], skipped=len(set(ids) & done))
    if todo:
        prepare_models(todo)
        cluster = None
        if scheduler is None:
            cluster = _local_cluster(workers or os.cpu_count() or 1)
        try:
            with Client(scheduler if cluster is None else cluster) as client:
                result.scheduler = client.scheduler.address
                result.workers = len(client.scheduler_info()["workers"])
                start = time.perf_counter()
                # Each scenario is loaded here once and travels with its points.
                scenarios = {name: _load_scenario(name, "scenario")
                             for name in dict.fromkeys(p["scenario"] for p in todo)}
                futures = {client.submit(run_point, p, scenarios[p["scenario"]],
                                         spec.traces, key=f"sweep-point-{point_id(p)}",
                                         pure=False): p
                           for p in todo}
                try:
                    with _progress(len(todo), progress) as bar:
                        for future in as_completed(futures):
                            point = futures[future]
                            if future.status == "error":
                                # The task itself failed: its worker died too often.
                                row = _failed_row(point, future.exception())
                            else:
                                row = future.result()
                            trace = row.pop("_trace_csv", None)
                            if trace is not None:
                                row["trace_file"] = store.add_trace(row["point_id"], trace)
                            store.add(row)
                            future.release()
                            result.ran += 1
                            bar.update()
                except KeyboardInterrupt:
                    # The finished points are in their parts; the table is made of them.
                    result.interrupted = True
                result.wall_s = time.perf_counter() - start
        finally:
            if cluster is not None:
                cluster.close()
    result.rows = [store.rows[i] for i in dict.fromkeys(ids) if i in store.rows]
    result.failed = sum(r.get("status") == "failed" for r in result.rows)
    table = store.write(ids)
    if table is not None:
        result.files.append(table)
        if plots:
            result.files += write_plots(spec, result.rows, table)
    return result


def sweep_summary(result):
    """The figures of a sweep, as ``motion-ic sweep --json`` prints them."""
    spec = result.spec
    values = [r.get(spec.metric) for r in result.rows if r.get("status") == "ok"]
    return {
        "sweep": spec.name,
        "design": spec.design,
        "points": len(design_points(spec)),
        "finished": len(result.rows),
        "interrupted": result.interrupted,
        "ran": result.ran,
        "skipped": result.skipped,
        "failed": result.failed,
        "failures": [{"point_id": r["point_id"], "error": r["error"]}
                     for r in result.rows if r.get("status") == "failed"],
        "workers": result.workers,
        "scheduler": result.scheduler,
        "wall_s": round(result.wall_s, 3),
        "points_per_s": round(result.points_per_s, 4),
        "metric": spec.metric,
        "stats": metric_stats(values),
        "files": [str(f) for f in result.files],
    }
