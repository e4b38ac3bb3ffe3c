"""Robot description: one data file per arm feeds the plant, the IK/FK reference and the IK
hardware constants.

A description is a TOML file (``description/robots/rvm1.toml``, ``scara.toml``) holding
the joints (range, gear, encoder, motor, friction, default loop gains), the link inertias,
the payload and a named geometry section. Values in the files are in the units engineers read from drawings
and datasheets (deg, mm, g cm^2 where stated by the key name); the dataclasses returned by
:func:`load_robot` are in SI units (rad, m, kg, s, A, V, ohm, H).

Joint-angle conventions (both robots; the IK reference and the hardware follow them):

RV-M1 (``kinematics = "rvm1"``), base frame z up, x forward:
    J1 waist about the vertical z axis, 0 = arm along +x, positive counter-clockwise seen
    from above. J2 shoulder: angle of the upper arm from the horizontal, positive up.
    J3 elbow: angle of the forearm relative to the upper arm, positive folding down.
    J4 wrist pitch relative to the forearm, positive folding down (so the tool pitch from the
    horizontal, positive up, is ``q2 - q3 - q4``). J5 roll about the tool axis.
SCARA (``kinematics = "scara"``), seed 001/002 D-H convention:
    J1 and J2 about vertical axes, J3 a prismatic quill moving down (positive = down),
    J4 tool roll about the downward quill axis (so its angle enters the tool yaw with a
    minus sign: ``yaw = q1 + q2 - q4``).

Importing this module is cheap: it needs only the standard library and numpy.
"""

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .poses import POSE_NAMES

from .errors import ConfigError
from .formats import GAIN_FORMAT
from .tables import Table


__all__ = [
    "RobotConfigError", "Motor", "FrictionTable", "JointGains", "GAIN_KEYS", "Inertial",
    "Joint", "GeometryValue", "JointFrame", "Robot", "load_robot", "robot_from_table",
    "ROBOTS_DIR", "KINEMATICS", "AXIS_CLEARANCE", "POSE_NAMES",
]

#: Default clearance of the tool point from the J1 axis, m (:attr:`Robot.axis_clearance`).
AXIS_CLEARANCE = 1e-3


#: Folder of the built-in descriptions.
ROBOTS_DIR = Path(__file__).with_name("robots")

#: Supported kinematic structures and the geometry lengths each one needs.
KINEMATICS = MappingProxyType({
    "rvm1": ("shoulder_height", "upper_arm", "forearm", "wrist_to_flange", "hand_length"),
    "scara": ("base_height", "link1", "link2", "tool_offset"),
})
_JOINT_COUNT = MappingProxyType({"rvm1": 5, "scara": 4})
_JOINT_TYPES = MappingProxyType({
    "rvm1": ("revolute",) * 5,
    "scara": ("revolute", "revolute", "prismatic", "revolute"),
})

_MM = 1e-3
_GCM2 = 1e-7          # g cm^2 -> kg m^2
_MH = 1e-3            # mH -> H
_MNM_PER_A = 1e-3     # mN m / A -> N m / A
_RPM_PER_V = 2.0 * math.pi / 60.0  # speed constant rpm/V -> rad/s per V


class RobotConfigError(ConfigError):
    """A robot or motor description is missing a field or holds a value out of range.

    The message names the field with its path in the description, e.g.
    ``joints[2].gear_ratio must be > 0, got -3``.
    """


@dataclass(frozen=True)
class Motor:
    """Permanent-magnet DC servo motor, datasheet values in SI units.

    Attributes
    ----------
    name : str
        Product name and order number.
    source : str
        Where the values come from.
    nominal_voltage : float
        Rated terminal voltage, V.
    armature_resistance : float
        Terminal resistance ``Ra``, ohm.
    armature_inductance : float
        Terminal inductance ``La``, H.
    torque_constant : float
        ``Kt``, N m / A.
    back_emf_constant : float
        ``Kb``, V s / rad (equal to ``Kt`` in SI for an ideal machine).
    rotor_inertia : float
        ``Jm``, kg m^2.
    viscous_friction : float
        ``fm``, N m s / rad, motor side.
    nominal_current : float
        Maximum continuous current, A.
    """

    name: str
    source: str
    nominal_voltage: float
    armature_resistance: float
    armature_inductance: float
    torque_constant: float
    back_emf_constant: float
    rotor_inertia: float
    viscous_friction: float
    nominal_current: float

    @property
    def electrical_time_constant(self):
        """``La / Ra``, s."""
        return self.armature_inductance / self.armature_resistance

    @property
    def mechanical_time_constant(self):
        """``Jm / fm``, s: the coast-down time constant of the bare rotor."""
        return self.rotor_inertia / self.viscous_friction

    @property
    def electromechanical_time_constant(self):
        """``Ra Jm / (Kt Kb)``, s: the datasheet's "mechanical time constant"."""
        return (self.armature_resistance * self.rotor_inertia
                / (self.torque_constant * self.back_emf_constant))


@dataclass(frozen=True)
class FrictionTable:
    """Measured viscous-friction coefficient against joint speed (seed 000).

    The coefficient at a speed is the Lagrange polynomial through all table points,
    evaluated at ``|speed|`` clamped to the table's span (a polynomial is not extrapolated).

    Attributes
    ----------
    speeds : tuple of float
        Strictly increasing joint speeds >= 0, rad/s (revolute) or m/s (prismatic).
    coefficients : tuple of float
        Coefficients >= 0 at those speeds, N m s/rad or N s/m, joint side.
    """

    speeds: tuple
    coefficients: tuple

    @property
    def polynomial(self):
        """Power-series coefficients (lowest order first) of the interpolating polynomial."""
        if len(self.speeds) == 1:
            return (float(self.coefficients[0]),)
        poly = np.polynomial.Polynomial.fit(self.speeds, self.coefficients,
                                            deg=len(self.speeds) - 1)
        return tuple(float(c) for c in poly.convert().coef)

    def coefficient(self, speed):
        """Viscous coefficient at ``speed`` (array-like, joint units)."""
        s = np.clip(np.abs(np.asarray(speed, dtype=float)), self.speeds[0], self.speeds[-1])
        return np.polynomial.polynomial.polyval(s, self.polynomial)


@dataclass(frozen=True)
class Inertial:
    """Rigid-body inertia of a link or of the payload.

    Attributes
    ----------
    mass : float
        kg.
    com : tuple of float, shape (3,)
        Centre of mass in the body's joint frame (payload: in the tool frame), m.
    inertia : tuple of tuple of float, shape (3, 3)
        Inertia tensor about the centre of mass, in the same frame, kg m^2.
    assumed : bool
        True when the values are estimates, not measurements.
    """

    mass: float
    com: tuple
    inertia: tuple
    assumed: bool


#: The loop gains a joint's ``gains`` table holds: the position P, the speed PI and, for
#: current-loop builds, the current PI.
GAIN_KEYS = ("kp_pos", "kp_spd", "ki_spd", "kp_cur", "ki_cur")


@dataclass(frozen=True)
class JointGains:
    """Default loop gains of one axis, register values (each acts as ``K * 2**scale_log2``,
    see :class:`description.plan.LoopPlan`), in :data:`~description.formats.GAIN_FORMAT`.

    Attributes
    ----------
    kp_pos, kp_spd, ki_spd : float
    kp_cur, ki_cur : float or None
        Current-loop gains; None when the file gives none.
    """

    kp_pos: float
    kp_spd: float
    ki_spd: float
    kp_cur: float | None = None
    ki_cur: float | None = None


@dataclass(frozen=True)
class Joint:
    """One axis: joint, gear, motor, encoder, friction and the link it moves.

    Positions and speeds are in joint units: rad for a revolute joint, m for a prismatic one.

    Attributes
    ----------
    name : str
    kind : str
        ``"revolute"`` or ``"prismatic"``.
    position_min, position_max, home : float
        Joint range and home position, rad or m.
    gear_ratio : float or None
        Revolute joints: motor revolutions per joint revolution (``n`` of seed 000).
    screw_lead : float or None
        Prismatic joints: ball-screw lead, m of travel per motor revolution.
    encoder_counts_per_rev : int
        Encoder counts per motor revolution after x4 decoding.
    motor : Motor
    viscous_friction : FrictionTable
        Joint-side load friction ``fl`` against speed.
    coulomb_friction : float
        Joint-side Coulomb friction, N m or N.
    link : Inertial
        The body moved by this joint.
    gains : JointGains or None
        Default loop gains (the file's ``gains = {...}``), taken by a scenario that gives
        none.
    gear_efficiency : float
        Share of the motor's torque that reaches the joint through the gear (or ball
        screw), in (0, 1]; 1 (the default) is an ideal transmission. The file's optional
        ``gear_efficiency``. The plant applies it to the drive torque in either direction
        of power flow (no separate back-driving efficiency) and leaves the back EMF alone.
    """

    name: str
    kind: str
    position_min: float
    position_max: float
    home: float
    gear_ratio: float | None
    screw_lead: float | None
    encoder_counts_per_rev: int
    motor: Motor
    viscous_friction: FrictionTable
    coulomb_friction: float
    link: Inertial
    gains: JointGains | None = None
    gear_efficiency: float = 1.0

    @property
    def unit(self):
        """``"rad"`` or ``"m"``: the SI unit of this joint's position."""
        return "rad" if self.kind == "revolute" else "m"

    @property
    def transmission(self):
        """Motor angle per joint unit: rad/rad (``n``) or rad/m (``2 pi / lead``)."""
        if self.kind == "revolute":
            return self.gear_ratio
        return 2.0 * math.pi / self.screw_lead

    @property
    def counts_per_joint_unit(self):
        """Encoder counts per rad (revolute) or per m (prismatic) of joint motion."""
        return self.encoder_counts_per_rev * self.transmission / (2.0 * math.pi)


@dataclass(frozen=True)
class GeometryValue:
    """A named kinematic length.

    Attributes
    ----------
    value : float
        m.
    assumed : bool
        True when not taken from a seed document.
    source : str
    """

    value: float
    assumed: bool
    source: str


@dataclass(frozen=True)
class JointFrame:
    """Placement of a joint in its parent's frame (parent: previous joint or the base).

    Attributes
    ----------
    origin : tuple of float, shape (3,)
        Joint origin in the parent frame at zero parent position, m.
    axis : str
        Joint axis in the joint frame: ``"x"``, ``"y"``, ``"z"`` with an optional ``"-"``.
    """

    origin: tuple
    axis: str


@dataclass(frozen=True)
class Robot:
    """A manipulator description in SI units.

    Attributes
    ----------
    name : str
    kinematics : str
        One of :data:`KINEMATICS`; fixes the joint frames built from :attr:`geometry`.
    joints : tuple of Joint
    geometry : Mapping[str, GeometryValue]
    payload : Inertial
        Load at the tool point (hand included), in the tool frame.
    base_mass : float
        Mass of the fixed base, kg (only for the mass budget).
    total_mass : float
        Documented robot mass without payload, kg.
    gravity : float
        Gravitational acceleration, m/s^2 (acting along base -z).
    notes : str
    axis_clearance : float
        The tool point must be this far from the J1 axis, m (``axis_clearance_mm`` in the
        file, default :data:`AXIS_CLEARANCE`): on the axis J1 is undefined, and near it J1
        is ill-conditioned. Both the float reference and the IK gateware flag it out of
        reach.
    """

    name: str
    kinematics: str
    joints: tuple
    geometry: Mapping
    payload: Inertial
    base_mass: float
    total_mass: float
    gravity: float
    notes: str
    axis_clearance: float = 1e-3

    @property
    def dof(self):
        """Number of joints."""
        return len(self.joints)

    @property
    def joint_names(self):
        return tuple(j.name for j in self.joints)

    @property
    def home(self):
        """Home joint positions, shape (dof,), rad or m."""
        return np.array([j.home for j in self.joints])

    @property
    def position_min(self):
        return np.array([j.position_min for j in self.joints])

    @property
    def position_max(self):
        return np.array([j.position_max for j in self.joints])

    @property
    def transmissions(self):
        """Motor rad per joint unit for every joint, shape (dof,)."""
        return np.array([j.transmission for j in self.joints])

    @property
    def default_gains(self):
        """Every joint's :class:`JointGains`, J1 first, or None when a joint has none."""
        gains = tuple(j.gains for j in self.joints)
        return None if any(g is None for g in gains) else gains

    @property
    def moving_mass(self):
        """Sum of the link masses, kg (payload excluded)."""
        return sum(j.link.mass for j in self.joints)

    def length(self, name):
        """A geometry length in m."""
        return self.geometry[name].value

    @property
    def tool_length(self):
        """Last joint origin to the tool point along the tool axis, m."""
        if self.kinematics == "rvm1":
            return self.length("wrist_to_flange") + self.length("hand_length")
        return self.length("tool_offset")

    def joint_frames(self):
        """Placements of the joints and of the tool point.

        Returns
        -------
        frames : tuple of JointFrame
            One per joint, origin in the previous joint's frame.
        tool : tuple of float, shape (3,)
            Tool point in the last joint's frame, m.
        """
        if self.kinematics == "rvm1":
            frames = (
                JointFrame((0.0, 0.0, 0.0), "z"),
                JointFrame((0.0, 0.0, self.length("shoulder_height")), "-y"),
                JointFrame((self.length("upper_arm"), 0.0, 0.0), "y"),
                JointFrame((self.length("forearm"), 0.0, 0.0), "y"),
                JointFrame((0.0, 0.0, 0.0), "x"),
            )
            return frames, (self.tool_length, 0.0, 0.0)
        frames = (
            JointFrame((0.0, 0.0, self.length("base_height")), "z"),
            JointFrame((self.length("link1"), 0.0, 0.0), "z"),
            JointFrame((self.length("link2"), 0.0, 0.0), "-z"),
            JointFrame((0.0, 0.0, 0.0), "-z"),
        )
        return frames, (0.0, 0.0, -self.tool_length)


# ---------------------------------------------------------------------------- loading

def _merge(base, override):
    """Deep merge of two TOML tables; ``override`` wins, tables merge key by key."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _read_table(name_or_path, _extended=()):
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = ROBOTS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            known = sorted(p.stem for p in ROBOTS_DIR.glob("*.toml"))
            raise RobotConfigError(f"robot {name_or_path!r} is not a built-in robot "
                                   f"({', '.join(known)}) nor a .toml file")
    try:
        with open(path, "rb") as f:
            table = tomllib.load(f)
    except OSError as exc:
        raise RobotConfigError(f"cannot read robot file {str(path)!r}: {exc}") from exc
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise RobotConfigError(f"robot file {str(path)!r} is not valid TOML: {exc}") from exc
    if "extends" in table:
        base = table["extends"]
        if not isinstance(base, str):
            raise RobotConfigError(f"extends in {str(path)!r} must be a robot name or a .toml "
                                   f"path, got {base!r}")
        chain = (*_extended, path.resolve())
        if Path(base).suffix == ".toml" and Path(base).resolve() in chain:
            raise RobotConfigError(f"extends in {str(path)!r}: {base!r} extends itself")
        base = _read_table(base, chain)
        table = _merge(base, {k: v for k, v in table.items() if k != "extends"})
    return table


class _Fields(Table):
    """A table of a robot description: its errors are :exc:`RobotConfigError`."""

    error = RobotConfigError


_MOTOR_KEYS = ("name", "source", "nominal_voltage_V", "no_load_speed_rpm", "no_load_current_mA",
               "nominal_current_A", "armature_resistance_ohm", "armature_inductance_mH",
               "torque_constant_mNm_per_A", "speed_constant_rpm_per_V", "rotor_inertia_gcm2")


def _motor(f):
    f.only(_MOTOR_KEYS)
    resistance = f.number("armature_resistance_ohm", positive=True)
    torque_constant = f.number("torque_constant_mNm_per_A", positive=True) * _MNM_PER_A
    speed_constant = f.number("speed_constant_rpm_per_V", positive=True) * _RPM_PER_V
    no_load_speed = f.number("no_load_speed_rpm", positive=True) * _RPM_PER_V
    no_load_current = f.number("no_load_current_mA", nonnegative=True) * 1e-3
    # The datasheet gives friction as the no-load current; it is taken as viscous at the
    # no-load speed (the plant's Coulomb friction lives on the joint side).
    viscous = torque_constant * no_load_current / no_load_speed
    if viscous <= 0:
        raise RobotConfigError(f"{f.name('no_load_current_mA')} must be > 0 so that the "
                               f"motor's viscous friction is > 0, got {no_load_current * 1e3}")
    return Motor(
        name=f.text("name"),
        source=f.text("source"),
        nominal_voltage=f.number("nominal_voltage_V", positive=True),
        armature_resistance=resistance,
        armature_inductance=f.number("armature_inductance_mH", positive=True) * _MH,
        torque_constant=torque_constant,
        back_emf_constant=1.0 / speed_constant,
        rotor_inertia=f.number("rotor_inertia_gcm2", positive=True) * _GCM2,
        viscous_friction=viscous,
        nominal_current=f.number("nominal_current_A", positive=True),
    )


def _inertial(f):
    f.only(("mass_kg", "com_mm", "inertia_kgm2", "assumed"))
    mass = f.number("mass_kg", nonnegative=True)
    com = tuple(v * _MM for v in f.vector("com_mm", 3))
    ixx, iyy, izz, ixy, ixz, iyz = f.vector("inertia_kgm2", 6)
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if np.linalg.eigvalsh(tensor).min() < 0:
        raise RobotConfigError(f"{f.name('inertia_kgm2')} must be positive semi-definite, "
                               f"got {list(f.raw('inertia_kgm2'))!r}")
    return Inertial(mass=mass, com=com, inertia=tuple(map(tuple, tensor)),
                    assumed=f.flag("assumed", False))


def _friction(f):
    f.only(("speeds", "coefficients"))
    speeds = f.vector("speeds")
    coefficients = f.vector("coefficients")
    if not speeds:
        raise RobotConfigError(f"{f.name('speeds')} must not be empty")
    if len(speeds) != len(coefficients):
        raise RobotConfigError(f"{f.name('coefficients')} must have as many elements as "
                               f"{f.name('speeds')} ({len(speeds)}), got {len(coefficients)}")
    if speeds[0] < 0 or any(b <= a for a, b in zip(speeds, speeds[1:])):
        raise RobotConfigError(f"{f.name('speeds')} must be >= 0 and strictly increasing, "
                               f"got {list(speeds)!r}")
    if min(coefficients) < 0:
        raise RobotConfigError(f"{f.name('coefficients')} must be >= 0, "
                               f"got {list(coefficients)!r}")
    table = FrictionTable(speeds=speeds, coefficients=coefficients)
    span = np.linspace(speeds[0], speeds[-1], 64)
    if table.coefficient(span).min() < 0:
        raise RobotConfigError(f"{f.path}: the Lagrange polynomial through the table goes "
                               f"negative between the points; add points or smooth them")
    return table


def _gains(f):
    f.only(GAIN_KEYS)
    values = {}
    for key in GAIN_KEYS:
        if not f.has(key):
            continue
        value = f.number(key, nonnegative=True)
        try:
            GAIN_FORMAT.quantize(f.name(key), value)
        except ValueError as exc:
            raise RobotConfigError(str(exc)) from None
        values[key] = value
    for key in GAIN_KEYS[:3]:
        if key not in values:
            raise RobotConfigError(f"{f.name(key)} is missing")
    if ("kp_cur" in values) != ("ki_cur" in values):
        missing = "ki_cur" if "kp_cur" in values else "kp_cur"
        raise RobotConfigError(f"{f.name(missing)} is missing: the current-loop gains come "
                               f"as a pair")
    return JointGains(**values)


def _joint(f, kind_expected, motors):
    kind = f.text("type")
    if kind not in ("revolute", "prismatic"):
        raise RobotConfigError(f"{f.name('type')} must be 'revolute' or 'prismatic', "
                               f"got {kind!r}")
    if kind != kind_expected:
        raise RobotConfigError(f"{f.name('type')} must be {kind_expected!r} for this "
                               f"robot's kinematics, got {kind!r}")
    unit, transmission = ("deg", "gear_ratio") if kind == "revolute" else ("mm", "screw_lead_mm")
    f.only(("name", "type", transmission, f"min_{unit}", f"max_{unit}", f"home_{unit}",
            "encoder_counts_per_rev", "motor", "coulomb_friction", "viscous_friction", "link",
            "gains", "gear_efficiency"))
    if kind == "revolute":
        scale = math.pi / 180.0
        gear_ratio, screw_lead = f.number("gear_ratio", positive=True), None
    else:
        scale = _MM
        gear_ratio, screw_lead = None, f.number("screw_lead_mm", positive=True) * _MM
    lo, hi, home = (f.number(f"{key}_{unit}") for key in ("min", "max", "home"))
    if not lo < hi:
        raise RobotConfigError(f"{f.name(f'min_{unit}')} must be < {f.name(f'max_{unit}')}, "
                               f"got {lo} and {hi}")
    if not lo <= home <= hi:
        raise RobotConfigError(f"{f.name(f'home_{unit}')} must lie in [{lo}, {hi}], "
                               f"got {home}")
    counts = f.raw("encoder_counts_per_rev")
    if isinstance(counts, bool) or not isinstance(counts, int) or counts <= 0 or counts % 4:
        raise RobotConfigError(f"{f.name('encoder_counts_per_rev')} must be a positive "
                               f"multiple of 4 (counts after x4 decoding), got {counts!r}")
    efficiency = f.number("gear_efficiency", default=1.0)
    if not 0 < efficiency <= 1:
        raise RobotConfigError(f"{f.name('gear_efficiency')} must be in (0, 1] (1 = an "
                               f"ideal transmission), got {efficiency!r}")
    motor_name = f.text("motor")
    if motor_name not in motors:
        raise RobotConfigError(f"{f.name('motor')} names no entry of [motors] "
                               f"({', '.join(sorted(motors))}), got {motor_name!r}")
    return Joint(
        name=f.text("name"),
        kind=kind,
        position_min=lo * scale, position_max=hi * scale, home=home * scale,
        gear_ratio=gear_ratio, screw_lead=screw_lead,
        encoder_counts_per_rev=counts,
        motor=motors[motor_name],
        viscous_friction=_friction(f.sub("viscous_friction")),
        coulomb_friction=f.number("coulomb_friction", nonnegative=True),
        link=_inertial(f.sub("link")),
        gains=_gains(f.sub("gains")) if f.has("gains") else None,
        gear_efficiency=efficiency,
    )


def robot_from_table(table):
    """Build and validate a :class:`Robot` from a parsed TOML table.

    Raises
    ------
    RobotConfigError
        A field is missing or out of range; the message names the field.
    """
    top = _Fields(table, "")
    top.only(("name", "kinematics", "geometry", "motors", "joints", "payload", "base_mass_kg",
              "total_mass_kg", "gravity_m_s2", "notes", "axis_clearance_mm"))
    kinematics = top.text("kinematics", choices=KINEMATICS)

    geo = top.sub("geometry")
    geo.only(KINEMATICS[kinematics])
    geometry = {}
    for key in KINEMATICS[kinematics]:
        g = geo.sub(key)
        g.only(("mm", "assumed", "source"))
        geometry[key] = GeometryValue(value=g.number("mm", nonnegative=True) * _MM,
                                      assumed=g.flag("assumed", False),
                                      source=g.text("source"))

    motors_table = top.sub("motors")
    motors = {key: _motor(motors_table.sub(key)) for key in motors_table.table}

    joints_table = top.raw("joints")
    if not isinstance(joints_table, Mapping):
        raise RobotConfigError(f"joints must be a table of joint tables, got {joints_table!r}")
    count = _JOINT_COUNT[kinematics]
    if len(joints_table) != count:
        raise RobotConfigError(f"joints must have {count} entries for kinematics "
                               f"{kinematics!r}, got {len(joints_table)}")
    joints = []
    for index, (key, jt) in enumerate(joints_table.items()):
        if not isinstance(jt, Mapping):
            raise RobotConfigError(f"joints[{index}] ({key}) must be a table, got {jt!r}")
        jf = _Fields({"name": key, **jt}, f"joints[{index}]")
        joints.append(_joint(jf, _JOINT_TYPES[kinematics][index], motors))

    robot = Robot(
        name=top.text("name"),
        kinematics=kinematics,
        joints=tuple(joints),
        geometry=MappingProxyType(geometry),
        payload=_inertial(top.sub("payload")),
        base_mass=top.number("base_mass_kg", nonnegative=True),
        total_mass=top.number("total_mass_kg", positive=True),
        gravity=top.number("gravity_m_s2", nonnegative=True),
        notes=top.text("notes", default=""),
        axis_clearance=(top.number("axis_clearance_mm", positive=True) * _MM
                        if top.has("axis_clearance_mm") else AXIS_CLEARANCE),
    )
    budget = robot.moving_mass + robot.base_mass
    if not math.isclose(budget, robot.total_mass, rel_tol=1e-9):
        raise RobotConfigError(f"total_mass_kg must equal base_mass_kg plus the link masses "
                               f"({budget:g}), got {robot.total_mass:g}")
    return robot


def load_robot(name_or_path, overrides=None):
    """Load a robot description.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A built-in robot name (``"rvm1"``, ``"scara"``) or a path to a ``.toml`` file.
        A file may start with ``extends = "rvm1"`` (or a path) and then holds only the
        values it changes.
    overrides : str, os.PathLike or Mapping, optional
        A further TOML file (or an already parsed table) merged over the description,
        table by table, e.g. ``{"joints": {"J2": {"gear_ratio": 160}}}``.

    Returns
    -------
    Robot

    Raises
    ------
    RobotConfigError
        Unknown robot, unreadable file, or a field missing or out of range.
    """
    table = _read_table(name_or_path)
    if overrides is not None:
        if not isinstance(overrides, Mapping):
            overrides = _read_table(overrides)
        table = _merge(table, overrides)
    return robot_from_table(table)
