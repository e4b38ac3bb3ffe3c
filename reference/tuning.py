"""Loop gains from the motor, the gear and the reflected inertia: ``motion-ic tune``.

For every axis the tuner takes a linear model of the motor and its load, motor side:

* armature ``L i' = V - R i - Kb w``, rotor and load ``J w' = Kt i - b w``, with
  ``J = Jm + J_load / n**2`` (``n`` the transmission, motor rad per joint unit, and
  ``J_load`` the joint-side inertia the caller gives: the arm's joint-space inertia
  diagonal, its largest over the workspace) and ``b = fm + fl(0) / n**2`` (the motor's and
  the joint's viscous friction at rest; Coulomb friction and gravity are left out);

and the IC's loops exactly as they sample and scale (:class:`description.plan.AxisPlan`,
:class:`description.plan.TimerPlan`, :mod:`hdl.loops`):

* the speed loop ticks every ``Ts`` (1525.88 Hz); its feedback is the count difference of
  the last period, ``(theta_k - theta_(k-1))`` in counts per period; its output, a duty
  (``V = duty / duty_max * V_dc``), is latched at the next PWM carrier bottom (on average
  half a carrier period later, the delay ``tau`` modelled) and held -- the plant is
  discretised with that zero-order hold and delay, without approximation;
* the PI is ``u_k = Kp e_k + I_k``, ``I_k = I_(k-1) + Ki e_k``: ``C(z) = Kp + Ki z/(z-1)``;
* the position loop ticks every ``pos_ratio`` speed ticks: ``ref = Kpp (cmd - pos)`` in
  counts per speed period, held between its ticks;
* with the current loop the speed loop commands a current (ADC counts) to a PI current loop
  at the PWM rate (``V`` held over a carrier period, the current sampled at its start);
  the speed loop then sees the closed current loop as a first-order lag at the current
  loop's crossover.

A gain register holding ``K`` acts as ``K * 2**scale_log2`` output units per input unit
(:class:`description.plan.LoopPlan`), so the design is done in the IC's units (duty counts,
ADC counts, counts per speed period, counts) and divided by ``2**scale_log2`` at the end.

The speed PI puts the open loop's crossover at the stated bandwidth with the stated phase
margin: at ``w_c``, ``C = exp(j(-pi + PM)) / P``, and since
``z/(z-1) = 1/2 - j cot(w_c Ts / 2) / 2`` on the unit circle, ``Ki = -2 Im C / cot(w_c Ts/2)``
and ``Kp = Re C - Ki / 2``. The position loop's P gives a bandwidth ``position_factor``
times below: ``Kv = Kpp / Ts = 2 pi f_c / position_factor`` (1/s). The gains are rounded to
:data:`~description.formats.GAIN_FORMAT`; the crossover, margin, step rise time and tracking
lag reported are those of the rounded gains, from the same discrete model (the lag is the
steady error of a ramp at the stated speed, ``v / Kv``).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from description.errors import ConfigError
from description.formats import ADC_BITS, GAIN_FORMAT


__all__ = [
    "TuningError", "AxisPlant", "DiscretePlant", "LoopGains", "AxisTuning", "Tuning",
    "DEFAULT_BANDWIDTH_HZ", "DEFAULT_PHASE_MARGIN_DEG", "DEFAULT_POSITION_FACTOR",
    "DEFAULT_CURRENT_BANDWIDTH_HZ", "STEP_SIZE", "TRACKING_SPEED_FRACTION",
    "axis_plants", "speed_plant", "current_plant", "pi_for", "open_loop", "margins",
    "loop_lag",
    "CascadeResponse", "cascade_response", "tune",
]

#: Speed-loop crossover of ``motion-ic tune`` when none is given, Hz.
DEFAULT_BANDWIDTH_HZ = 25.0
#: Phase margin of the speed (and current) loop, deg.
DEFAULT_PHASE_MARGIN_DEG = 60.0
#: Speed-loop crossover over position-loop bandwidth.
DEFAULT_POSITION_FACTOR = 5.0
#: Current-loop crossover, Hz (current-loop builds).
DEFAULT_CURRENT_BANDWIDTH_HZ = 1000.0
#: The step whose 10-90 % rise time is reported: 1 deg (revolute) or 1 mm (prismatic),
#: in joint units (rad, m), made smaller where it would take the speed loop's output past
#: half its limit (:attr:`AxisTuning.step`), so that the loop stays linear.
STEP_SIZE = {"revolute": math.radians(1.0), "prismatic": 1e-3}
#: The tracking lag is reported at this fraction of the joint's no-load speed (the motor's
#: no-load speed at its nominal voltage, through the transmission).
TRACKING_SPEED_FRACTION = 0.5


class TuningError(ConfigError):
    """The requested loops cannot be built: a gain overflows its register format, or a PI
    cannot give the margin at the bandwidth; the message names the axis and the field."""


@dataclass(frozen=True)
class AxisPlant:
    """Linear model of one axis, motor side, SI units.

    Attributes
    ----------
    name : str
    kind : str
        ``"revolute"`` or ``"prismatic"``.
    resistance, inductance : float
        ``R`` (ohm), ``L`` (H).
    torque_constant, back_emf_constant : float
        ``Kt`` (N m/A), ``Kb`` (V s/rad).
    inertia : float
        ``J = Jm + J_load / n**2``, kg m^2.
    damping : float
        ``b = fm + fl(0) / n**2``, N m s/rad.
    transmission : float
        ``n``, motor rad per joint unit.
    counts_per_rev : int
        Encoder counts per motor revolution.
    dc_link_voltage : float
        H-bridge supply, V.
    no_load_speed : float
        Motor no-load speed at ``dc_link_voltage``, rad/s.
    """

    name: str
    kind: str
    resistance: float
    inductance: float
    torque_constant: float
    back_emf_constant: float
    inertia: float
    damping: float
    transmission: float
    counts_per_rev: int
    dc_link_voltage: float
    no_load_speed: float

    @property
    def counts_per_rad(self):
        """Encoder counts per motor rad."""
        return self.counts_per_rev / (2.0 * math.pi)

    @property
    def joint_unit(self):
        return "rad" if self.kind == "revolute" else "m"


def axis_plants(robot, joint_inertia, *, dc_link_voltage=None):
    """The :class:`AxisPlant` of every joint of ``robot``.

    Parameters
    ----------
    robot : description.robot.Robot
    joint_inertia : array_like, shape (dof,)
        Joint-side load inertia of every axis without the rotors, kg m^2 (revolute) or kg
        (prismatic): e.g. the largest diagonal of the arm's joint-space inertia over the
        workspace.
    dc_link_voltage : float, optional
        H-bridge supply, V; each motor's nominal voltage when not given.

    Raises
    ------
    TuningError
        ``joint_inertia`` not one value >= 0 per joint.
    """
    inertia = np.asarray(joint_inertia, dtype=float)
    if inertia.shape != (robot.dof,) or not np.all(np.isfinite(inertia)) or np.any(inertia < 0):
        raise TuningError(f"joint_inertia must hold {robot.dof} finite values >= 0 (one per "
                          f"joint), got {joint_inertia!r}")
    out = []
    for j, load in zip(robot.joints, inertia):
        m, n = j.motor, j.transmission
        vdc = m.nominal_voltage if dc_link_voltage is None else float(dc_link_voltage)
        damping = m.viscous_friction + float(j.viscous_friction.coefficient(0.0)) / n ** 2
        # Steady speed at vdc: (R b + Kt Kb) w = Kt V.
        no_load = m.torque_constant * vdc / (m.armature_resistance * m.viscous_friction
                                             + m.torque_constant * m.back_emf_constant)
        out.append(AxisPlant(
            name=j.name, kind=j.kind, resistance=m.armature_resistance,
            inductance=m.armature_inductance, torque_constant=m.torque_constant,
            back_emf_constant=m.back_emf_constant, inertia=m.rotor_inertia + load / n ** 2,
            damping=damping, transmission=n, counts_per_rev=j.encoder_counts_per_rev,
            dc_link_voltage=vdc, no_load_speed=no_load))
    return tuple(out)


# ---------------------------------------------------------------------------- discrete models

@dataclass(frozen=True)
class DiscretePlant:
    """``X_(k+1) = A X_k + B u_k``, ``y_k = C X_k`` (speed, counts per speed period) and
    ``p_k = Cp X_k`` (position, counts) at the speed-loop rate, in the IC's units.

    Attributes
    ----------
    A, B, C, Cp : numpy.ndarray
    period : float
        Sample period ``Ts``, s.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Cp: np.ndarray
    period: float

    def response(self, z):
        """``P(z) = C (z I - A)^-1 B`` at the complex points ``z`` (array)."""
        z = np.atleast_1d(np.asarray(z, dtype=complex))
        eye = np.eye(len(self.A))
        return np.array([(self.C @ np.linalg.solve(zk * eye - self.A, self.B)).item()
                         for zk in z])


def _hold(a, b, t):
    """``(e^{A t}, integral_0^t e^{A s} ds B)`` by one matrix exponential."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = expm(block * t)
    return e[:n, :n], e[:n, n:]


def _delayed_hold(a, b, period, delay):
    """Discretise ``x' = a x + b u`` over ``period`` for an input held from ``delay`` on
    (the previous input before it): the state ``[x, u_prev]``."""
    n = len(a)
    phi, gamma_late = _hold(a, b, period - delay)
    phi_d, gamma_d = _hold(a, b, delay)
    ad = np.zeros((n + 1, n + 1))
    ad[:n, :n] = phi @ phi_d
    ad[:n, n:] = phi @ gamma_d
    bd = np.zeros((n + 1, 1))
    bd[:n] = gamma_late
    bd[n] = 1.0
    return ad, bd


def speed_plant(axis_plant, plan, *, current_loop_hz=None, current_full_scale=None):
    """The plant the speed loop sees, sampled as the IC samples it.

    Parameters
    ----------
    axis_plant : AxisPlant
    plan : description.plan.ICPlan
        Loop rates, PWM carrier, output scalings.
    current_loop_hz : float, optional
        With the current loop: its crossover, Hz; the speed loop's output is then a
        current reference in ADC counts (needs ``current_full_scale``).
    current_full_scale : float, optional
        Current at the ADC's full scale, A.

    Returns
    -------
    DiscretePlant
        Input duty counts (or ADC counts of current reference), outputs the speed estimate
        (counts per speed period) and the position (counts).
    """
    p = axis_plant
    ts = 1.0 / plan.timer.speed_hz
    scale = p.counts_per_rad
    if current_loop_hz is None:
        # x = [i, w, theta], u = duty counts; the duty waits for the next carrier bottom.
        a = np.array([[-p.resistance / p.inductance, -p.back_emf_constant / p.inductance, 0],
                      [p.torque_constant / p.inertia, -p.damping / p.inertia, 0],
                      [0, 1, 0]])
        b = np.array([[p.dc_link_voltage / plan.axis.pwm.duty_max / p.inductance], [0], [0]])
        delay = 0.5 / plan.axis.pwm.freq_actual
    else:
        if current_full_scale is None:
            raise TuningError("current_full_scale is required with the current loop")
        w_i = 2.0 * math.pi * current_loop_hz
        amps = current_full_scale / (2 ** (ADC_BITS - 1) - 1)
        a = np.array([[-w_i, 0, 0],
                      [p.torque_constant / p.inertia, -p.damping / p.inertia, 0],
                      [0, 1, 0]])
        b = np.array([[w_i * amps], [0], [0]])
        delay = 0.0
    ad, bd = _delayed_hold(a, b, ts, delay)
    # Append theta_(k-1): X = [i, w, theta, u_prev, theta_prev].
    n = len(ad)
    big_a = np.zeros((n + 1, n + 1))
    big_a[:n, :n] = ad
    big_a[n, 2] = 1.0
    big_b = np.vstack([bd, [[0.0]]])
    c = np.zeros((1, n + 1))
    c[0, 2], c[0, n] = scale, -scale
    cp = np.zeros((1, n + 1))
    cp[0, 2] = scale
    return DiscretePlant(big_a, big_b, c, cp, ts)


def current_plant(axis_plant, plan, *, current_full_scale):
    """The plant the current loop sees at the PWM rate: ADC counts per duty count,
    ``i_(k+1) = a i_k + (1 - a) / R V_k`` (back-EMF a disturbance), as a
    :class:`DiscretePlant` with ``C`` the current (``Cp`` the same)."""
    p = axis_plant
    tc = 1.0 / plan.axis.pwm.freq_actual
    alpha = math.exp(-p.resistance * tc / p.inductance)
    counts_per_amp = (2 ** (ADC_BITS - 1) - 1) / current_full_scale
    volts = p.dc_link_voltage / plan.axis.pwm.duty_max
    a = np.array([[alpha]])
    b = np.array([[(1 - alpha) / p.resistance * volts * counts_per_amp]])
    c = np.array([[1.0]])
    return DiscretePlant(a, b, c, c, tc)


def pi_for(plant, crossover_hz, phase_margin_deg):
    """The PI ``Kp + Ki z/(z-1)`` that puts the open loop's crossover at ``crossover_hz``
    with ``phase_margin_deg``, effective gains (output units per input unit).

    Returns
    -------
    (kp, ki) : tuple of float
        May be negative: the caller says which margin cannot be reached.
    """
    theta = 2.0 * math.pi * crossover_hz * plant.period
    p = plant.response(np.exp(1j * theta))[0]
    c = np.exp(1j * (math.radians(phase_margin_deg) - math.pi)) / p
    ki = -2.0 * c.imag * math.tan(theta / 2.0)
    kp = c.real - ki / 2.0
    return float(kp), float(ki)


def open_loop(plant, kp, ki, frequencies_hz):
    """``L = C(z) P(z)`` at ``z = exp(j 2 pi f Ts)``."""
    z = np.exp(2j * math.pi * np.asarray(frequencies_hz, dtype=float) * plant.period)
    return (kp + ki * z / (z - 1)) * plant.response(z)


def margins(plant, kp, ki):
    """Crossover (Hz) and phase margin (deg) of ``C P``: the first frequency, up to the
    Nyquist frequency, where ``|L|`` falls through 1, refined by bisection.

    Returns
    -------
    (crossover_hz, phase_margin_deg) : tuple of float
        ``(nan, nan)`` when ``|L|`` does not cross 1.
    """
    nyquist = 0.5 / plant.period
    f = np.geomspace(nyquist * 1e-5, nyquist * 0.999, 4000)
    mag = np.abs(open_loop(plant, kp, ki, f))
    down = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if not down.size:
        return float("nan"), float("nan")
    lo, hi = f[down[0]], f[down[0] + 1]
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if abs(open_loop(plant, kp, ki, [mid])[0]) >= 1.0:
            lo = mid
        else:
            hi = mid
    fc = math.sqrt(lo * hi)
    phase = math.degrees(np.angle(open_loop(plant, kp, ki, [fc])[0]))
    return fc, (phase + 180.0) % 360.0


def loop_lag(plant, kp, ki, frequency_hz=None):
    """How far, s, the closed loop ``C P / (1 + C P)`` lags a slow change of its
    reference: its group delay near 0 Hz, ``-arg T / (2 pi f)`` at ``frequency_hz``
    (default 1e-5 of the sample rate). A loop with an integrator follows a ramp of
    its reference with this lag and no other error.
    """
    f = 1e-5 / plant.period if frequency_hz is None else float(frequency_hz)
    z = np.exp(2j * math.pi * f * plant.period)
    loop = (kp + ki * z / (z - 1)) * plant.response(z)[0]
    return float(-np.angle(loop / (1 + loop)) / (2 * math.pi * f))


def cascade_response(plant, kp_spd, ki_spd, kp_pos, pos_ratio, command):
    """The linear cascade (no limits), one speed tick per sample of ``command``.

    Parameters
    ----------
    plant : DiscretePlant
    kp_spd, ki_spd, kp_pos : float
        Effective gains (``K * 2**scale_log2``).
    pos_ratio : int
        Speed ticks per position tick.
    command : array_like, shape (T,)
        Position command at every speed tick, counts (read at the position ticks).

    Returns
    -------
    CascadeResponse
    """
    x = np.zeros(len(plant.A))
    integrator = ref = 0.0
    position, output = np.empty(len(command)), np.empty(len(command))
    a, b, c, cp = plant.A, plant.B[:, 0], plant.C[0], plant.Cp[0]
    for k, cmd in enumerate(command):
        pos = cp @ x
        position[k] = pos
        if k % pos_ratio == 0:
            ref = kp_pos * (cmd - pos)
        e = ref - c @ x
        integrator += ki_spd * e
        output[k] = kp_spd * e + integrator
        x = a @ x + b * output[k]
    return CascadeResponse(position, output)


@dataclass(frozen=True)
class CascadeResponse:
    """What :func:`cascade_response` returns, one row per speed tick.

    Attributes
    ----------
    position : numpy.ndarray
        counts.
    output : numpy.ndarray
        Speed-loop output: duty counts (ADC counts of current reference with the current
        loop).
    """

    position: np.ndarray
    output: np.ndarray


def _rise_time(t, y, final):
    """10-90 % rise time of ``y`` towards ``final`` from 0, linearly interpolated, s."""
    def first(level):
        k = int(np.flatnonzero(y >= level * final)[0])
        if k == 0:
            return t[0]
        return t[k - 1] + (level * final - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1])
    return first(0.9) - first(0.1)


# ---------------------------------------------------------------------------- the tuner

@dataclass(frozen=True)
class LoopGains:
    """Gains of one loop: register values, raw register words and physical values.

    Attributes
    ----------
    kp, ki : float
        Register values ``K`` (what a scenario's ``gains`` or a robot file holds); ``ki``
        is None for the position loop.
    kp_raw, ki_raw : int
        Register words in :data:`~description.formats.GAIN_FORMAT`.
    kp_si, ki_si : float
        Physical gains: position loop ``Kv`` in 1/s; speed loop V/(rad/s) and V/rad (with
        the current loop A/(rad/s) and A/rad), motor side; current loop V/A and V/(A s).
    crossover_hz, phase_margin_deg : float
        Of the rounded gains (position loop: ``Kv / 2 pi`` and nan).
    """

    kp: float
    ki: float | None
    kp_raw: int
    ki_raw: int | None
    kp_si: float
    ki_si: float | None
    crossover_hz: float
    phase_margin_deg: float


@dataclass(frozen=True)
class AxisTuning:
    """The tuned loops of one axis and what they predict.

    Attributes
    ----------
    name : str
    kind : str
    plant : AxisPlant
    position, speed : LoopGains
    current : LoopGains or None
    rise_time_s : float
        10-90 % rise time of a step small enough for the loops to stay linear, from the
        discrete cascade model.
    step : float
        Such a step, joint units (rad or m): :data:`STEP_SIZE` or, where that would take
        the speed loop's output past half its limit, less.
    tracking_speed : float
        Joint speed of the reported lag, joint units/s.
    tracking_lag : float
        Steady lag of a ramp at ``tracking_speed``, joint units, from the discrete model.
    kv : float
        Velocity error constant, 1/s (``tracking_speed / kv`` is the lag it predicts).
    """

    name: str
    kind: str
    plant: AxisPlant
    position: LoopGains
    speed: LoopGains
    current: LoopGains | None
    rise_time_s: float
    step: float
    tracking_speed: float
    tracking_lag: float
    kv: float

    @property
    def gains(self):
        """Register values as a scenario's ``[[gains]]`` table holds them."""
        out = {"kp_pos": self.position.kp, "kp_spd": self.speed.kp, "ki_spd": self.speed.ki}
        if self.current is not None:
            out.update(kp_cur=self.current.kp, ki_cur=self.current.ki)
        return out


@dataclass(frozen=True)
class Tuning:
    """What :func:`tune` derived for a robot.

    Attributes
    ----------
    robot : str
    bandwidth_hz, phase_margin_deg, position_factor : float
        The request.
    current_loop : bool
    current_bandwidth_hz : float or None
    axes : tuple of AxisTuning
    speed_hz, position_hz : float
        Loop rates, Hz.
    """

    robot: str
    bandwidth_hz: float
    phase_margin_deg: float
    position_factor: float
    current_loop: bool
    current_bandwidth_hz: float | None
    speed_hz: float
    position_hz: float
    axes: tuple = field(default_factory=tuple)

    @property
    def gains(self):
        """One register-value table per axis, J1 first."""
        return tuple(a.gains for a in self.axes)


def _check(name, value, lo, hi, unit):
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or not lo < value < hi):
        raise TuningError(f"{name} must be a number in ({lo:g}, {hi:g}) {unit}, got {value!r}")
    return float(value)


def _register(axis, field_name, effective, scale_log2):
    """Round ``effective / 2**scale_log2`` to its register; refuse an overflow, naming the
    axis and the field."""
    value = effective / 2.0 ** scale_log2
    try:
        raw = GAIN_FORMAT.quantize(f"{axis}.{field_name}", value)
    except ValueError as exc:
        raise TuningError(f"{exc} (scale 2**{scale_log2}): lower the bandwidth, or give "
                          f"the IC's plan a larger scale_log2 for this loop") from None
    return GAIN_FORMAT.from_raw(raw), raw


def _pi(axis, names, plant, bandwidth_hz, phase_margin_deg, scale_log2):
    kp, ki = pi_for(plant, bandwidth_hz, phase_margin_deg)
    if ki < 0 or kp <= 0:
        raise TuningError(f"{axis}: a PI cannot give {phase_margin_deg:g} deg of phase "
                          f"margin at {bandwidth_hz:g} Hz: it would take {names[0]} = "
                          f"{kp / 2.0 ** scale_log2:.4g} and {names[1]} = "
                          f"{ki / 2.0 ** scale_log2:.4g}, both must be >= 0; change the "
                          f"bandwidth or the margin")
    kp_reg, kp_raw = _register(axis, names[0], kp, scale_log2)
    ki_reg, ki_raw = _register(axis, names[1], ki, scale_log2)
    kp_eff, ki_eff = kp_reg * 2.0 ** scale_log2, ki_reg * 2.0 ** scale_log2
    fc, pm = margins(plant, kp_eff, ki_eff)
    return (kp_reg, kp_raw, ki_reg, ki_raw, kp_eff, ki_eff, fc, pm)


def tune(robot, plan, joint_inertia, *, bandwidth_hz=DEFAULT_BANDWIDTH_HZ,
         phase_margin_deg=DEFAULT_PHASE_MARGIN_DEG, position_factor=DEFAULT_POSITION_FACTOR,
         current_bandwidth_hz=DEFAULT_CURRENT_BANDWIDTH_HZ, current_full_scale=None,
         dc_link_voltage=None):
    """Speed PI, position P (and current PI) of every axis of ``robot``.

    Parameters
    ----------
    robot : description.robot.Robot
    plan : description.plan.ICPlan
        The IC the gains are for (its rates, carrier, scalings, current loop).
    joint_inertia : array_like, shape (dof,)
        Joint-side load inertia per axis (:func:`axis_plants`).
    bandwidth_hz : float
        Speed-loop crossover, Hz, below the speed loop's Nyquist frequency.
    phase_margin_deg : float
        Phase margin of the speed and current loops, deg, in (0, 90).
    position_factor : float
        Speed-loop crossover over position-loop bandwidth, > 1.
    current_bandwidth_hz : float
        Current-loop crossover (current-loop plans), Hz, below the PWM's Nyquist frequency.
    current_full_scale : float, optional
        Current at the ADC's full scale, A; required with the current loop.
    dc_link_voltage : float, optional
        H-bridge supply, V (the motors' nominal voltage by default).

    Returns
    -------
    Tuning

    Raises
    ------
    TuningError
        An argument out of range, a margin a PI cannot give, or a gain that overflows its
        register (the message names the axis and the field, e.g. ``J1.kp_spd``).
    """
    speed_hz = plan.timer.speed_hz
    bandwidth_hz = _check("bandwidth_hz", bandwidth_hz, 0, speed_hz / 2, "Hz")
    phase_margin_deg = _check("phase_margin_deg", phase_margin_deg, 0, 90, "deg")
    position_factor = _check("position_factor", position_factor, 1, math.inf, "")
    plants = axis_plants(robot, joint_inertia, dc_link_voltage=dc_link_voltage)
    axis = plan.axis
    current_loop = plan.current_loop
    if current_loop:
        current_bandwidth_hz = _check("current_bandwidth_hz", current_bandwidth_hz, 0,
                                      axis.pwm.freq_actual / 2, "Hz")
        if current_full_scale is None:
            raise TuningError("current_full_scale is required with the current loop")
    ts = 1.0 / speed_hz
    pos_ratio = plan.timer.pos_ratio
    out = []
    for p in plants:
        volts_per_duty = p.dc_link_voltage / axis.pwm.duty_max
        rad_s_per_speed = 1.0 / p.counts_per_rad / ts
        current = None
        if current_loop:
            cplant = current_plant(p, plan, current_full_scale=current_full_scale)
            kp, kp_raw, ki, ki_raw, kp_e, ki_e, fc, pm = _pi(
                p.name, ("kp_cur", "ki_cur"), cplant, current_bandwidth_hz,
                phase_margin_deg, axis.cur_loop.scale_log2)
            amps_per_count = current_full_scale / (2 ** (ADC_BITS - 1) - 1)
            v_per_a = volts_per_duty / amps_per_count
            current = LoopGains(kp, ki, kp_raw, ki_raw, kp_e * v_per_a,
                                ki_e * v_per_a / cplant.period, fc, pm)
            splant = speed_plant(p, plan, current_loop_hz=fc,
                                 current_full_scale=current_full_scale)
            out_per_unit = amps_per_count
        else:
            splant = speed_plant(p, plan)
            out_per_unit = volts_per_duty
        kp, kp_raw, ki, ki_raw, kps, kis, fc, pm = _pi(
            p.name, ("kp_spd", "ki_spd"), splant, bandwidth_hz, phase_margin_deg,
            axis.spd_loop.scale_log2)
        speed = LoopGains(kp, ki, kp_raw, ki_raw, kps * out_per_unit / rad_s_per_speed,
                          kis * out_per_unit / rad_s_per_speed / ts, fc, pm)
        kv_wanted = 2.0 * math.pi * bandwidth_hz / position_factor
        kpp_reg, kpp_raw = _register(p.name, "kp_pos", kv_wanted * ts,
                                     axis.pos_loop.scale_log2)
        kpp = kpp_reg * 2.0 ** axis.pos_loop.scale_log2
        kv = kpp / ts
        position = LoopGains(kpp_reg, None, kpp_raw, None, kv, None, kv / (2 * math.pi),
                             float("nan"))
        counts_per_unit = p.counts_per_rad * p.transmission
        # Step: long enough for the position loop to settle (ten of its time constants).
        n = max(64, int(10.0 / kv / ts))
        unit = cascade_response(splant, kps, kis, kpp, pos_ratio, np.full(n, counts_per_unit))
        limit = (axis.spd_loop.out_limit * 2.0 ** -axis.spd_loop.out_frac_bits)
        step = min(STEP_SIZE[p.kind], 0.5 * limit / np.max(np.abs(unit.output)))
        # A step of whole counts, as the IC is commanded.
        step = max(1.0, round(step * counts_per_unit)) / counts_per_unit
        rise = _rise_time(np.arange(n) * ts, unit.position, counts_per_unit)
        v = TRACKING_SPEED_FRACTION * p.no_load_speed / p.transmission
        ramp = np.arange(2 * n) * ts * v * counts_per_unit
        # The error the position loop sees at its last tick.
        last = (len(ramp) - 1) // pos_ratio * pos_ratio
        lag = (ramp - cascade_response(splant, kps, kis, kpp, pos_ratio, ramp).position)[last]
        out.append(AxisTuning(name=p.name, kind=p.kind, plant=p, position=position,
                              speed=speed, current=current, rise_time_s=float(rise),
                              step=step, tracking_speed=v,
                              tracking_lag=float(lag / counts_per_unit), kv=kv))
    return Tuning(robot=robot.name, bandwidth_hz=bandwidth_hz,
                  phase_margin_deg=phase_margin_deg, position_factor=position_factor,
                  current_loop=current_loop,
                  current_bandwidth_hz=current_bandwidth_hz if current_loop else None,
                  speed_hz=speed_hz, position_hz=plan.timer.pos_hz, axes=tuple(out))
