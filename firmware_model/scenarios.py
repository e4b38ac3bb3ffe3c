"""Experiment scenarios: what ``motion-ic run SCENARIO`` runs.

A scenario names the robot, the simulated time, the trajectory, the loop gains of every
axis and a few options. The built-in ones are seed 003's experiments (:func:`builtin_scenarios`);
others are read from TOML (or YAML, when PyYAML is installed) with :func:`load_scenario`.

File layout (TOML; YAML has the same keys)::

    name = "ptp"
    robot = "rvm1"                 # a built-in robot or a robot .toml path
    duration_s = 3.0
    description = "..."

    [trajectory]
    kind = "ptp"                   # step | ptp | line | circle
    points = [{ x = 94.3, y = 303.5, z = 403.9, pitch = -45.0, roll = 0.0 },
              { x = 299.8, y = 0.0, z = 199.6, pitch = -45.0, roll = -71.18 }]
    profile = "trapezoid"          # or "quintic"
    accel_time_s = 0.256
    decel_time_s = 0.256
    move_time_s = 1.0
    dwell_s = 0.5
    back = true

    [[gains]]                      # one table per axis, J1 first; left out: the
    kp_pos = 2.4                   # robot file's default gains
    kp_spd = 3.17
    ki_spd = 0.05

    [options]
    elbow = 1                      # sign of the elbow joint
    ik = "hdl"                     # path points solved by the IC's IK unit, or "float"
    current_loop = false
    feedforward = "firmware"       # off | firmware | ic (default off for a step)
    feedforward_gain = 1.0         # FF_GAIN
    feedforward_accel_s = "auto"   # firmware only: s of planned acceleration added, or
                                   # "auto": each axis's speed-loop lag (the default)
    friction_feedforward = true    # firmware only: TRQ_FF holds the planned direction's
                                   # Coulomb friction

Trajectory kinds and their keys:

``step``    ``start_deg`` (one per joint), ``amplitude_deg`` (number or one per joint),
            ``period_s``, ``delay_s`` (hold at the start pose first).
``ptp``     ``points`` (two poses), ``profile``, ``accel_time_s``, ``decel_time_s``
            (trapezoid), ``move_time_s``, ``dwell_s``, ``back``.
``line``    ``points`` (start and end poses; both carry the tool orientation),
            ``ik_points``, ``move_time_s``, ``dwell_s``, ``back``, ``ramp_s``.
``circle``  ``centre`` (a pose: centre and tool orientation), ``radius_mm``, ``ik_points``,
            ``move_time_s``, ``ramp_s``; the circle lies in the horizontal plane through
            the centre.

``ramp_s`` (line and circle, within 0 and half of ``move_time_s``): the pace along the path
ramps up from rest over that time and down to rest over the same at the end of each move
(the points stay where they are). Left out it is :data:`DEFAULT_RAMP_S` with the speed
feedforward on and 0 with it off: the position loop's lag alone rounds a sudden start or
stop, but an arm that follows its command closely must be commanded a finite acceleration.

A pose is a table ``{x, y, z}`` in mm plus the tool angles in degrees (``pitch``, ``roll``
for the RV-M1, ``yaw`` for a SCARA), each 0 when left out.

The tool orientations of the built-in Cartesian scenarios are not in the seed: they are
chosen so that every point of each path lies inside the RV-M1's joint ranges (with elbow
+1); the PTP roll of point 2 reproduces the seed's J5 rotation (-71.18 deg).
"""

import importlib.util
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from description.errors import ConfigError
from description.formats import GAIN_FORMAT
from description.robot import POSE_NAMES, load_robot
from description.tables import Table

from . import planner


__all__ = [
    "ScenarioError", "AxisGains", "Pose", "StepSpec", "PTPSpec", "LineSpec", "CircleSpec",
    "ScenarioOptions", "Scenario", "TRAJECTORY_KINDS", "IK_ENGINES", "FEEDFORWARD_MODES",
    "FEEDFORWARD_ACCEL_MAX_S", "DEFAULT_RAMP_S",
    "SEED_KP_POS", "SEED_SPEED_PI",
    "scenario_from_table", "load_scenario", "builtin_scenarios", "build_trajectory",
    "path_ramp", "AUTO_LEAD",
]

#: Trajectory kinds a scenario may hold.
TRAJECTORY_KINDS = ("step", "ptp", "line", "circle")
#: Who solves the Cartesian points of a scenario.
IK_ENGINES = ("hdl", "float")
#: Largest acceleration lead of the firmware's feedforward, s (``options.feedforward_accel_s``):
#: ten position periods, far beyond any speed loop's lag worth making up.
FEEDFORWARD_ACCEL_MAX_S = 0.1
#: The lead ``options.feedforward_accel_s`` takes by default: each axis's own, derived from
#: its speed loop (``cosim.tune.feedforward_leads``).
AUTO_LEAD = "auto"
#: s of a line's or a circle's pace ramps with the speed feedforward on, when the trajectory
#: leaves ``ramp_s`` out (0 with it off).
DEFAULT_RAMP_S = 0.1
#: Speed feedforward modes of a scenario (``options.feedforward``).
FEEDFORWARD_MODES = ("off", "firmware", "ic")
#: Point-to-point profiles.
PTP_PROFILES = ("trapezoid", "quintic")


class ScenarioError(ConfigError):
    """A scenario field is missing or out of range; the message names it
    (``scenario.trajectory.points[3].x must be a number, got 'a'``)."""


# ---------------------------------------------------------------------------- data

@dataclass(frozen=True)
class AxisGains:
    """Loop gains of one axis, register values (each acts as ``K * 2**scale_log2``)."""

    kp_pos: float
    kp_spd: float
    ki_spd: float
    kp_cur: float | None = None
    ki_cur: float | None = None


@dataclass(frozen=True)
class Pose:
    """A tool pose: point in mm, tool angles in degrees (``pitch, roll`` or ``yaw``)."""

    x: float
    y: float
    z: float
    angles: tuple = ()

    @property
    def point(self):
        """``(x, y, z)``, mm."""
        return (self.x, self.y, self.z)

    @property
    def values(self):
        """The pose as the IK takes it: ``x, y, z, angles...``."""
        return (self.x, self.y, self.z, *self.angles)


@dataclass(frozen=True)
class StepSpec:
    """Square-wave step test around a joint pose."""

    start_deg: tuple
    amplitude_deg: tuple
    period_s: float
    delay_s: float = 0.0
    kind: str = field(default="step", init=False)


@dataclass(frozen=True)
class PTPSpec:
    """Point-to-point move between two poses, optionally back."""

    points: tuple
    move_time_s: float
    profile: str = "trapezoid"
    accel_time_s: float | None = None
    decel_time_s: float | None = None
    dwell_s: float = 0.0
    back: bool = False
    kind: str = field(default="ptp", init=False)


@dataclass(frozen=True)
class LineSpec:
    """Straight line cut into ``ik_points`` points, optionally back."""

    points: tuple
    ik_points: int
    move_time_s: float
    dwell_s: float = 0.0
    back: bool = False
    ramp_s: float | None = None
    kind: str = field(default="line", init=False)


@dataclass(frozen=True)
class CircleSpec:
    """Horizontal circle cut into ``ik_points`` points, one revolution."""

    centre: Pose
    radius_mm: float
    ik_points: int
    move_time_s: float
    ramp_s: float | None = None
    kind: str = field(default="circle", init=False)


@dataclass(frozen=True)
class ScenarioOptions:
    """How a scenario is run.

    Attributes
    ----------
    elbow : int
        +1 or -1, sign of the elbow joint of every IK solution.
    ik : str
        ``"hdl"``: Cartesian points solved by the IC's IK unit; ``"float"``: by the float
        reference.
    current_loop : bool
        Build the IC with the inner PI current loop.
    feedforward : str
        The speed feedforward of every axis (:data:`FEEDFORWARD_MODES`): ``"off"``;
        ``"firmware"``, the planned speed written with each position command; ``"ic"``,
        the IC's own difference of successive commands. A scenario file's default is
        ``"firmware"``, but ``"off"`` for a step (a step has no finite derivative).
    feedforward_gain : float
        ``FF_GAIN`` of every axis, in :data:`GAIN_FORMAT` (1.0: the whole feedforward).
    feedforward_accel_s : float or str
        Seconds of the planned acceleration the firmware adds to the speed it writes
        (``feedforward = "firmware"`` only; 0: speed feedforward alone), up to
        :data:`FEEDFORWARD_ACCEL_MAX_S`; or :data:`AUTO_LEAD` (the default): each axis's
        speed-loop lag behind a ramp of its reference plus one position period, from the
        axis's model and gains when the scenario runs (nothing without the firmware's
        feedforward).
    friction_feedforward : bool
        With ``feedforward = "firmware"``: the firmware also writes each axis's ``TRQ_FF``
        with the joint's Coulomb friction in the direction of the planned speed (with its
        lead), :func:`cosim.leads.friction_offsets` (default True). Nothing in the other
        modes: the IC has no friction model of its own.
    """

    elbow: int = 1
    ik: str = "hdl"
    current_loop: bool = False
    feedforward: str = "off"
    feedforward_gain: float = 1.0
    feedforward_accel_s: float | str = AUTO_LEAD
    friction_feedforward: bool = True


@dataclass(frozen=True)
class Scenario:
    """One experiment.

    Attributes
    ----------
    name : str
    robot : str
        Built-in robot name or robot file path.
    duration : float
        Simulated time, s (the trajectory is held at its end until then).
    trajectory : StepSpec or PTPSpec or LineSpec or CircleSpec
    gains : tuple of AxisGains
        One per axis, J1 first: the file's, or the robot's default gains when it gives none.
    options : ScenarioOptions
    description : str
    """

    name: str
    robot: str
    duration: float
    trajectory: object
    gains: tuple
    options: ScenarioOptions = ScenarioOptions()
    description: str = ""


# ---------------------------------------------------------------------------- parsing

class _Table(Table):
    """A table of a scenario: its errors are :exc:`ScenarioError`."""

    error = ScenarioError
    number_text = "a number"


def _pose(table, path, angle_names):
    t = _Table(table, path)
    unknown = [key for key in t.table if key not in ("x", "y", "z", *angle_names)]
    if unknown:
        raise ScenarioError(f"{t.name(unknown[0])} is not a pose coordinate "
                            f"(x, y, z, {', '.join(angle_names)})")
    return Pose(t.number("x"), t.number("y"), t.number("z"),
                tuple(t.number(a, 0.0) for a in angle_names))


def _points(t, angle_names, count):
    items = t.items("points")
    if len(items) != count:
        raise ScenarioError(f"{t.name('points')} must hold {count} poses, got {len(items)}")
    return tuple(_pose(item, path, angle_names) for path, item in items)


def _joint_values(t, key, dof, *, scalar_ok=False):
    value = t.raw(key)
    if scalar_ok and not isinstance(value, list):
        return (t.check_number(value, t.name(key)),) * dof
    if not isinstance(value, list) or len(value) != dof:
        raise ScenarioError(f"{t.name(key)} must be a list of {dof} numbers (one per joint), "
                            f"got {value!r}")
    return tuple(t.check_number(v, f"{t.name(key)}[{i}]") for i, v in enumerate(value))


def _trajectory(t, robot):
    kind = t.text("kind", choices=TRAJECTORY_KINDS)
    angles = POSE_NAMES[robot.kinematics][3:]
    keys = {"step": ("start_deg", "amplitude_deg", "period_s", "delay_s"),
            "ptp": ("points", "profile", "move_time_s", "dwell_s", "back"),
            "line": ("points", "ik_points", "move_time_s", "dwell_s", "back", "ramp_s"),
            "circle": ("centre", "radius_mm", "ik_points", "move_time_s", "ramp_s")}[kind]
    # The profile is checked first: the keys allowed beside it depend on it.
    if kind == "ptp" and t.text("profile", "trapezoid", choices=PTP_PROFILES) == "trapezoid":
        keys += ("accel_time_s", "decel_time_s")
    t.only(("kind", *keys))
    if kind == "step":
        return StepSpec(start_deg=_joint_values(t, "start_deg", robot.dof),
                        amplitude_deg=_joint_values(t, "amplitude_deg", robot.dof,
                                                    scalar_ok=True),
                        period_s=t.number("period_s", positive=True),
                        delay_s=t.number("delay_s", 0.0, nonnegative=True))
    if kind == "ptp":
        profile = t.text("profile", "trapezoid", choices=PTP_PROFILES)
        ramps = {}
        if profile == "trapezoid":
            ramps = {key: t.number(key, positive=True) for key in ("accel_time_s",
                                                                    "decel_time_s")}
        return PTPSpec(points=_points(t, angles, 2), profile=profile,
                       move_time_s=t.number("move_time_s", positive=True),
                       dwell_s=t.number("dwell_s", 0.0, nonnegative=True),
                       back=t.flag("back", False), **ramps)
    if kind == "line":
        points = _points(t, angles, 2)
        if points[0].angles != points[1].angles:
            raise ScenarioError(f"{t.name('points')}[1] must have the tool angles of "
                                f"{t.name('points')}[0] {points[0].angles}: a line keeps the "
                                f"tool orientation, got {points[1].angles}")
        move_time = t.number("move_time_s", positive=True)
        return LineSpec(points=points, ik_points=t.integer("ik_points", 2),
                        move_time_s=move_time,
                        dwell_s=t.number("dwell_s", 0.0, nonnegative=True),
                        back=t.flag("back", False), ramp_s=_ramp(t, move_time))
    move_time = t.number("move_time_s", positive=True)
    return CircleSpec(centre=_pose(t.raw("centre"), t.name("centre"), angles),
                      radius_mm=t.number("radius_mm", positive=True),
                      ik_points=t.integer("ik_points", 3),
                      move_time_s=move_time, ramp_s=_ramp(t, move_time))


def _ramp(t, move_time):
    """``ramp_s`` of a line or a circle (None: left out, see :data:`DEFAULT_RAMP_S`)."""
    if not t.has("ramp_s"):
        return None
    ramp = t.number("ramp_s", nonnegative=True)
    if ramp > move_time / 2:
        raise ScenarioError(f"{t.name('ramp_s')} must be within 0 to {move_time / 2:g} s "
                            f"(half of move_time_s = {move_time:g}), got {ramp:g}")
    return ramp


def _gains(t, robot, current_loop):
    """The scenario's ``[[gains]]``, or the robot file's defaults when it gives none."""
    dof = robot.dof
    if not t.has("gains"):
        defaults = robot.default_gains
        if defaults is None:
            raise ScenarioError(f"{t.name('gains')} is missing and robot {robot.name!r} has "
                                f"no default gains (a gains table on every joint); give one "
                                f"[[gains]] table per axis, e.g. from motion-ic tune --robot "
                                f"{robot.name}")
        if current_loop and any(g.kp_cur is None for g in defaults):
            raise ScenarioError(f"{t.name('gains')} is missing and robot {robot.name!r} has "
                                f"no default current-loop gains (kp_cur, ki_cur) for "
                                f"options.current_loop = true; give one [[gains]] table per "
                                f"axis, e.g. from motion-ic tune --robot {robot.name} "
                                f"--current-loop")
        return tuple(AxisGains(kp_pos=g.kp_pos, kp_spd=g.kp_spd, ki_spd=g.ki_spd,
                               **({"kp_cur": g.kp_cur, "ki_cur": g.ki_cur}
                                  if current_loop else {}))
                     for g in defaults)
    items = t.items("gains")
    if len(items) != dof:
        raise ScenarioError(f"{t.name('gains')} must hold {dof} tables (one per axis), "
                            f"got {len(items)}")
    out = []
    for path, item in items:
        g = _Table(item, path)
        keys = ("kp_pos", "kp_spd", "ki_spd")
        if current_loop:
            keys += ("kp_cur", "ki_cur")
        elif g.has("kp_cur") or g.has("ki_cur"):
            raise ScenarioError(f"{path}: kp_cur/ki_cur need options.current_loop = true")
        g.only(keys)
        out.append(AxisGains(**{key: _gain(g, key) for key in keys}))
    return tuple(out)


def _accel_lead(o, feedforward):
    """``options.feedforward_accel_s``: a lead in s the firmware's feedforward alone takes,
    or ``"auto"`` (the default)."""
    if o.raw("feedforward_accel_s", AUTO_LEAD) == AUTO_LEAD:
        return AUTO_LEAD
    if isinstance(o.raw("feedforward_accel_s"), str):
        raise ScenarioError(f"{o.name('feedforward_accel_s')} must be \"{AUTO_LEAD}\" or a "
                            f"number of s within 0 to {FEEDFORWARD_ACCEL_MAX_S:g}, got "
                            f"{o.raw('feedforward_accel_s')!r}")
    lead = o.number("feedforward_accel_s", nonnegative=True)
    if lead > FEEDFORWARD_ACCEL_MAX_S:
        raise ScenarioError(f"{o.name('feedforward_accel_s')} must be within 0 to "
                            f"{FEEDFORWARD_ACCEL_MAX_S:g} s, got {lead:g}")
    if lead and feedforward != "firmware":
        raise ScenarioError(f"{o.name('feedforward_accel_s')} = {lead:g} needs "
                            f"{o.name('feedforward')} = \"firmware\" (the planned "
                            f"acceleration is the firmware's; got {feedforward!r})")
    return lead


def _gain(g, key, default=...):
    """A gain as its register holds it: a number in :data:`GAIN_FORMAT` (checked here, so
    that the file's field is named before any IC is built)."""
    value = g.number(key, default, nonnegative=True)
    try:
        GAIN_FORMAT.quantize(g.name(key), value)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return value


def scenario_from_table(table, path="scenario"):
    """Build and validate a :class:`Scenario` from a parsed table.

    Raises
    ------
    ScenarioError
        A field is missing, of the wrong type or out of range; the message names it.
    """
    t = _Table(table, path)
    t.only(("name", "robot", "duration_s", "description", "trajectory", "gains", "options"))
    robot_name = t.text("robot")
    try:
        robot = load_robot(robot_name)
    except ValueError as exc:
        raise ScenarioError(f"{t.name('robot')}: {exc}") from None
    # The scalars first, in the file's reading order, then the tables.
    name = t.text("name")
    duration = t.number("duration_s", positive=True)
    trajectory = _trajectory(t.sub("trajectory"), robot)
    o = t.sub("options", {})
    o.only(("elbow", "ik", "current_loop", "feedforward", "feedforward_gain",
            "feedforward_accel_s", "friction_feedforward"))
    elbow = o.raw("elbow", 1)
    if isinstance(elbow, bool) or not isinstance(elbow, int) or elbow not in (1, -1):
        raise ScenarioError(f"{o.name('elbow')} must be 1 or -1, got {elbow!r}")
    feedforward = o.text("feedforward", "off" if trajectory.kind == "step" else "firmware",
                         choices=FEEDFORWARD_MODES)
    options = ScenarioOptions(elbow=elbow, ik=o.text("ik", "hdl", choices=IK_ENGINES),
                              current_loop=o.flag("current_loop", False),
                              feedforward=feedforward,
                              feedforward_gain=_gain(o, "feedforward_gain", 1.0),
                              feedforward_accel_s=_accel_lead(o, feedforward),
                              friction_feedforward=o.flag("friction_feedforward", True))
    return Scenario(
        name=name,
        robot=robot_name,
        duration=duration,
        trajectory=trajectory,
        gains=_gains(t, robot, options.current_loop),
        options=options,
        description=t.text("description", ""))


def load_scenario(path):
    """Read a scenario file: ``.toml``, or ``.yaml``/``.yml`` when PyYAML is installed.

    Raises
    ------
    ScenarioError
        Unreadable or malformed file, unsupported suffix, YAML without PyYAML, or an
        invalid field (named).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".yaml", ".yml"):
        raise ScenarioError(f"scenario file {str(path)!r} must end in .toml, .yaml or .yml")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {str(path)!r}: {exc}") from None
    if suffix == ".toml":
        try:
            table = tomllib.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ScenarioError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
    else:
        if importlib.util.find_spec("yaml") is None:
            raise ScenarioError(f"scenario file {str(path)!r} is YAML, which needs PyYAML "
                                f"(pip install pyyaml); or write it as TOML")
        import yaml
        try:
            table = yaml.safe_load(data)
        except yaml.YAMLError as exc:
            raise ScenarioError(f"scenario file {str(path)!r} is not valid YAML: {exc}") from None
    return scenario_from_table(table)


# ---------------------------------------------------------------------------- seed 003

#: Seed 003: P gain of every position loop, [Kp, Ki] of the speed loops J1..J5.
SEED_KP_POS = 2.4
SEED_SPEED_PI = ((3.17, 0.05), (3.05, 0.12), (2.68, 0.07), (2.68, 0.12), (2.44, 0.06))

_SEED_GAINS = [{"kp_pos": SEED_KP_POS, "kp_spd": kp, "ki_spd": ki} for kp, ki in SEED_SPEED_PI]

_BUILTIN_TABLES = MappingProxyType({
    "step": {
        "name": "step", "robot": "rvm1", "duration_s": 4.5,
        "description": "seed 003 step response: +/-3 deg square wave, 2 s period, "
                       "around [9, 40, 60, 45] deg and 10 deg",
        "trajectory": {"kind": "step", "start_deg": [9.0, 40.0, 60.0, 45.0, 10.0],
                       "amplitude_deg": 3.0, "period_s": 2.0, "delay_s": 0.5},
        "gains": _SEED_GAINS,
    },
    "ptp": {
        "name": "ptp", "robot": "rvm1", "duration_s": 3.5,
        "description": "seed 003 point-to-point: (94.3, 303.5, 403.9) -> (299.8, 0, 199.6) mm "
                       "and back, synchronized trapezoid, 256 ms ramps, 1 s",
        "trajectory": {"kind": "ptp", "profile": "trapezoid",
                       "points": [{"x": 94.3, "y": 303.5, "z": 403.9,
                                   "pitch": -45.0, "roll": 0.0},
                                  {"x": 299.8, "y": 0.0, "z": 199.6,
                                   "pitch": -45.0, "roll": -71.18}],
                       "accel_time_s": 0.256, "decel_time_s": 0.256, "move_time_s": 1.0,
                       "dwell_s": 0.5, "back": True},
        "gains": _SEED_GAINS,
    },
    "line": {
        "name": "line", "robot": "rvm1", "duration_s": 1.5,
        "description": "seed 003 straight line: (200, 100, 400) -> (300, 0, 300) mm and "
                       "back, 100 IK points, 1 s overall",
        "trajectory": {"kind": "line",
                       "points": [{"x": 200.0, "y": 100.0, "z": 400.0, "pitch": -60.0},
                                  {"x": 300.0, "y": 0.0, "z": 300.0, "pitch": -60.0}],
                       "ik_points": 100, "move_time_s": 0.5, "dwell_s": 0.0, "back": True},
        "gains": _SEED_GAINS,
    },
    "circle": {
        "name": "circle", "robot": "rvm1", "duration_s": 3.5,
        "description": "seed 003 circle: centre (220, 200, 300) mm, radius 50 mm, "
                       "300 IK points, 3 s",
        "trajectory": {"kind": "circle",
                       "centre": {"x": 220.0, "y": 200.0, "z": 300.0, "pitch": -60.0},
                       "radius_mm": 50.0, "ik_points": 300, "move_time_s": 3.0},
        "gains": _SEED_GAINS,
    },
})


def builtin_scenarios():
    """Seed 003's experiments by name: ``step``, ``ptp``, ``line``, ``circle``.

    Returns
    -------
    dict of str to Scenario
    """
    return {name: scenario_from_table(table, f"builtin {name}")
            for name, table in _BUILTIN_TABLES.items()}


# ---------------------------------------------------------------------------- planning

def build_trajectory(scenario, *, rate_hz, driver=None, ik=None, robot=None):
    """Plan a scenario's position commands.

    Parameters
    ----------
    scenario : Scenario
    rate_hz : float
        Position-loop rate of the IC, Hz (``ic.timer.pos_hz``).
    driver : firmware_model.driver.ICDriver, optional
        The IC whose IK unit solves the Cartesian points when ``options.ik`` is ``"hdl"``.
    ik : callable, optional
        ``ik(pose_mm_deg) -> counts``: solves the points instead of what ``options.ik``
        names.
    robot : description.robot.Robot, optional
        Loaded from ``scenario.robot`` when not given.

    Returns
    -------
    firmware_model.planner.JointTrajectory
        Held at its last sample up to ``scenario.duration``.

    Raises
    ------
    ScenarioError
        The trajectory lasts longer than ``scenario.duration``, or its points are to be
        solved on the IC (``options.ik = "hdl"``) and neither ``driver`` nor ``ik`` is given.
    firmware_model.planner.PlannerError
        A point without IK solution (named), or a profile the planner rejects.
    """
    robot = load_robot(scenario.robot) if robot is None else robot
    elbow = scenario.options.elbow
    if ik is None and scenario.options.ik == "float":
        ik = planner.float_ik(robot, elbow)
    elif ik is None and driver is not None:
        ik = planner.driver_ik(driver, elbow)
    elif ik is None and scenario.trajectory.kind != "step":
        raise ScenarioError(f"scenario {scenario.name} solves its points on the IC's IK unit "
                            f"(options.ik = 'hdl'): pass driver= (or ik=)")
    spec = scenario.trajectory
    if spec.kind == "step":
        traj = planner.square_wave(
            planner.joint_counts(robot, np.radians(spec.start_deg)),
            planner.joint_counts(robot, np.radians(spec.amplitude_deg)),
            period=spec.period_s, duration=scenario.duration, rate_hz=rate_hz,
            delay=spec.delay_s)
    elif spec.kind == "ptp":
        ends = planner.solve_poses([pose.values for pose in spec.points], ik)

        def move(a, b):
            if spec.profile == "quintic":
                return planner.quintic(a, b, duration=spec.move_time_s, rate_hz=rate_hz)
            return planner.trapezoid(a, b, accel_time=spec.accel_time_s,
                                     decel_time=spec.decel_time_s,
                                     total_time=spec.move_time_s, rate_hz=rate_hz)
        traj = _with_dwell(move(*ends), spec.dwell_s, rate_hz)
        if spec.back:
            traj = _with_dwell(traj.then(move(ends[1], ends[0])), spec.dwell_s, rate_hz)
    elif spec.kind == "line":
        a, b = spec.points
        ramp = path_ramp(scenario)

        def line(p, q):
            return planner.cartesian_line(p.point, q.point, points=spec.ik_points,
                                          duration=spec.move_time_s, ik=ik, rate_hz=rate_hz,
                                          orientation=a.angles, ramp_s=ramp)
        traj = _with_dwell(line(a, b), spec.dwell_s, rate_hz)
        if spec.back:
            traj = _with_dwell(traj.then(line(b, a)), spec.dwell_s, rate_hz)
    else:
        traj = planner.cartesian_circle(spec.centre.point, spec.radius_mm,
                                        points=spec.ik_points, duration=spec.move_time_s,
                                        ik=ik, rate_hz=rate_hz, orientation=spec.centre.angles,
                                        ramp_s=path_ramp(scenario))
    # Pad to the scenario's duration: the last sample is one period past the hold's end.
    rest = scenario.duration - traj.duration - 1.0 / rate_hz
    if traj.duration > scenario.duration + 1.0 / rate_hz:
        raise ScenarioError(f"scenario {scenario.name}: duration_s = {scenario.duration:g} s "
                            f"is shorter than its trajectory ({traj.duration:g} s)")
    return _with_dwell(traj, rest, rate_hz) if rest > 0 else traj


def path_ramp(scenario):
    """s of the pace ramps a line or circle scenario is planned with: its ``ramp_s``, or
    when left out :data:`DEFAULT_RAMP_S` with the speed feedforward on and 0 with it off."""
    ramp = getattr(scenario.trajectory, "ramp_s", None)
    if ramp is not None:
        return ramp
    if scenario.trajectory.kind not in ("line", "circle"):
        return 0.0
    return 0.0 if scenario.options.feedforward == "off" else \
        min(DEFAULT_RAMP_S, scenario.trajectory.move_time_s / 2)


def _with_dwell(traj, dwell, rate_hz):
    if dwell <= 0:
        return traj
    cart = None if traj.cartesian is None else traj.cartesian[-1]
    return traj.then(planner.hold(traj.final, duration=dwell, rate_hz=rate_hz,
                                  cartesian_mm=cart))
