"""Seed 000's hardware-oriented cascade in float64: PI position, PI speed and PI current
loops and the PWM of an H bridge, per joint.

Seed 000 (the GSIS integrated simulation package) controls each SCARA axis the way its
servo hardware does: the position error in encoder counts goes through a PI position
controller to a speed command; a PI speed controller, on the speed counted from the
encoder over a fixed interval, gives the current reference ``Id``; a PI current
controller gives the voltage ``Vd``, held over the sample and turned into a pulse width
by comparing it with a triangular carrier that switches an H bridge. Here, per joint:

* position loop, every ``1 / position_hz``: ``e = q_ref - q_enc`` with ``q_enc`` the
  encoder's count (floor) in joint units; ``w_ref = Kp_p e + Ki_p integral(e)``, clipped
  to the motor's no-load speed at its nominal voltage referred to the joint;
* speed loop, every ``1 / speed_hz``: ``w = (q_enc - q_enc,previous) * speed_hz``, the
  count difference over the speed period, as the seed's drive counts it
  (``counted_speed=True``), or the measured joint speed ``q'`` (a tachometer's, the
  default: at 2000 counts per motor revolution one count per speed period is 0.048 rad/s
  on J1, which a speed loop of useful bandwidth turns into amperes of current ripple);
  ``i_ref = Kp_s (w_ref - w) + Ki_s integral``,
  clipped to ``current_limit``;
* current loop, every carrier period ``1 / current_hz`` on the sampled armature current:
  ``Vd = Kp_c (i_ref - i) + Ki_c integral``, clipped to the DC link;
* PWM and H bridge: ``Vd`` becomes a duty of whole carrier counts, ``round(Vd / Vdc
  half)``, and the command is the bridge's average voltage over the carrier period with
  the dead band (:func:`plant.inverter.sign_magnitude_voltage`, the same sign-magnitude
  modulation as the IC's PWM).

The current loop sets the controller's sample: call it once per carrier period. The
speed and position loops run at the first call at or after their own ticks (their timers
are not locked to the carrier, as the IC's 1525.88 Hz speed timer is not to its
17.99856 kHz carrier). Every integrator stops integrating while its output is at its
limit and the error would drive it further (conditional integration); the seed does not
say what its drives do. The ADC of the current is not modelled (the sample is exact).

Layer: imports :mod:`description` and :mod:`plant`; :mod:`cosim.lab.gsis` runs the study.
"""

import math
from dataclasses import dataclass

import numpy as np

from description.plan import AxisPlan, ClockPlan, TimerPlan
from plant.inverter import sign_magnitude_voltage

from . import ControllerConfigError, gains as per_joint


__all__ = ["CascadeGains", "CascadeRates", "GsisCascade", "PILoop"]


@dataclass(frozen=True)
class CascadeRates:
    """Loop rates of the cascade, Hz, and the PWM's counts.

    The default is the IC's current-loop build at 50 MHz (:mod:`description.plan`): position
    loop 762.94 Hz, speed loop 1525.88 Hz, current loop once per carrier period,
    17,998.56 Hz, carrier half period 1389 cycles, dead band 64 cycles (1.28 us).

    Attributes
    ----------
    position_hz, speed_hz, current_hz : float
    half_period : int
        Carrier half period, clock cycles (the duty's full scale).
    dead_time : int
        Dead band, clock cycles.
    """

    position_hz: float
    speed_hz: float
    current_hz: float
    half_period: int
    dead_time: int

    @classmethod
    def ic(cls):
        """The rates of the IC's current-loop build at seed 003's 50 MHz clock."""
        clock = ClockPlan()
        timer = TimerPlan(clock.clk_freq, speed_log2=clock.speed_log2)
        axis = AxisPlan(clock.clk_freq, dead_time=clock.dead_time, current_loop=True)
        return cls(position_hz=timer.clk_freq / (timer.pos_ratio << timer.speed_log2),
                   speed_hz=timer.clk_freq / (1 << timer.speed_log2),
                   current_hz=axis.pwm.freq_actual, half_period=axis.pwm.half_period,
                   dead_time=axis.pwm.dead_time)

    @property
    def sample(self):
        """The controller's sample, s: one carrier period."""
        return 1.0 / self.current_hz


@dataclass(frozen=True)
class CascadeGains:
    """Gains of the three loops, each shape (dof,), SI joint units.

    Attributes
    ----------
    kp_pos : numpy.ndarray
        1/s (joint speed per position error).
    ki_pos : numpy.ndarray
        1/s^2.
    kp_spd : numpy.ndarray
        A s/rad (A s/m for a screw).
    ki_spd : numpy.ndarray
        A/rad (A/m).
    kp_cur : numpy.ndarray
        V/A.
    ki_cur : numpy.ndarray
        V/(A s).
    """

    kp_pos: np.ndarray
    ki_pos: np.ndarray
    kp_spd: np.ndarray
    ki_spd: np.ndarray
    kp_cur: np.ndarray
    ki_cur: np.ndarray

    @classmethod
    def from_bandwidths(cls, robot, inertia, *, current_hz, speed_hz, position_hz,
                        speed_integral=0.25, position_integral=0.25):
        """Gains that put each loop's crossover at the given frequency.

        Each loop is designed on the one it commands taken as ideal: the current loop on
        the armature ``1 / (La s + Ra)`` (the back EMF a disturbance), its zero on the
        armature's pole (``Ki_c / Kp_c = Ra / La``) so that the closed loop is a lag of
        ``1 / (2 pi current_hz)``; the speed loop on the axis's inertia,
        ``Kt n / (J s)``; the position loop on an integrator. A PI's zero sits at
        ``speed_integral`` (``position_integral``) times its loop's crossover.

        Parameters
        ----------
        robot : description.robot.Robot
        inertia : array_like, shape (dof,)
            Joint-side inertia each speed loop moves (the arm's ``D_kk`` plus ``Jm n^2``),
            kg m^2 or kg.
        current_hz, speed_hz, position_hz : float
            Crossovers, Hz, > 0.
        speed_integral, position_integral : float
            The PI zeros as a fraction of their crossover, >= 0.

        Raises
        ------
        ControllerConfigError
            A bandwidth is not > 0, or the inertia has the wrong size.
        """
        dof = robot.dof
        for name, value in (("current_hz", current_hz), ("speed_hz", speed_hz),
                            ("position_hz", position_hz)):
            if not (math.isfinite(value) and value > 0):
                raise ControllerConfigError(f"{name} must be a frequency > 0 Hz, got {value!r}")
        inertia = per_joint("inertia", inertia, dof, positive=True)
        motors = [j.motor for j in robot.joints]
        ra = np.array([m.armature_resistance for m in motors])
        la = np.array([m.armature_inductance for m in motors])
        kt = np.array([m.torque_constant * j.gear_efficiency
                       for m, j in zip(motors, robot.joints)]) * robot.transmissions
        wc, ws, wp = (2 * math.pi * f for f in (current_hz, speed_hz, position_hz))
        kp_spd = inertia * ws / kt
        return cls(kp_pos=np.full(dof, wp), ki_pos=np.full(dof, wp * wp * position_integral),
                   kp_spd=kp_spd, ki_spd=kp_spd * ws * speed_integral,
                   kp_cur=la * wc, ki_cur=ra * wc)


class PILoop:
    """A sampled PI per joint with an output limit and conditional integration.

    ``u = Kp e + I``, clipped to ``+/-limit``; then ``I += Ki T e`` unless ``u`` is at its
    limit and ``e`` has the sign that would push it further.

    Parameters
    ----------
    kp, ki : array_like, shape (dof,)
    limit : array_like, shape (dof,)
        Output bound, > 0.
    period : float
        Sample ``T``, s.
    """

    def __init__(self, kp, ki, limit, period):
        self.kp = np.asarray(kp, dtype=float)
        self.ki = np.asarray(ki, dtype=float)
        self.limit = np.asarray(limit, dtype=float)
        self.period = float(period)
        self.integral = np.zeros_like(self.kp)

    def reset(self):
        self.integral = np.zeros_like(self.kp)

    def __call__(self, error):
        raw = self.kp * error + self.integral
        out = np.clip(raw, -self.limit, self.limit)
        winding = ((raw >= self.limit) & (error > 0)) | ((raw <= -self.limit) & (error < 0))
        self.integral = np.where(winding, self.integral,
                                 self.integral + self.ki * self.period * error)
        return out


class GsisCascade:
    """Seed 000's cascade on every joint; armature voltages out.

    Parameters
    ----------
    robot : description.robot.Robot
        Encoders, transmissions, motors (nominal voltage = DC link, no-load speed).
    gains : CascadeGains
    rates : CascadeRates, optional
        Default :meth:`CascadeRates.ic`.
    current_limit : float or array_like, shape (dof,)
        Bound of the current reference, A, > 0.
    dc_link_voltage : float, optional
        V; the motors' nominal voltage by default.
    counted_speed : bool
        Count the speed from the encoder over the speed period (the seed's drive) instead
        of taking the measured ``q'``.
    initial_current : float or array_like, shape (dof,), optional
        Current at which :meth:`reset` starts the speed loop's integrator (and the current
        loop's, at the armature's ``Ra i``): an axis holding its load at the start, as
        after a hold. Zero by default.

    Attributes
    ----------
    output : str
        ``"voltage"``.
    measures_current : bool
        True: call with ``current=`` the armature currents sampled at the call.
    speed_reference, current_reference, voltage_demand, duty : numpy.ndarray, shape (dof,)
        The loops' last outputs: joint speed (rad/s, m/s), A, V (``Vd``) and carrier
        counts.
    speed_estimate : numpy.ndarray, shape (dof,)
        The last counted speed, joint units/s.
    torque : numpy.ndarray, shape (dof,)
        The joint torque the current reference asks for, ``eta Kt n i_ref``.
    """

    output = "voltage"
    measures_current = True

    def __init__(self, robot, gains, *, rates=None, current_limit, dc_link_voltage=None,
                 counted_speed=False, initial_current=None):
        self.robot = robot
        self.initial_current = np.zeros(robot.dof) if initial_current is None else \
            np.broadcast_to(np.asarray(initial_current, dtype=float), (robot.dof,)).copy()
        self.counted_speed = bool(counted_speed)
        dof = robot.dof
        self.rates = rates if rates is not None else CascadeRates.ic()
        self.gains = gains
        joints = robot.joints
        self.counts_per_unit = np.array([j.counts_per_joint_unit for j in joints])
        self.current_limit = per_joint("current_limit", current_limit, dof, positive=True)
        dc = (np.array([j.motor.nominal_voltage for j in joints]) if dc_link_voltage is None
              else np.full(dof, float(dc_link_voltage)))
        if not np.all(dc > 0):
            raise ControllerConfigError(f"dc_link_voltage must be > 0 V, got {dc_link_voltage!r}")
        self.dc_link = dc
        self.speed_limit = np.array([j.motor.nominal_voltage / j.motor.back_emf_constant
                                     for j in joints]) / robot.transmissions
        self.torque_per_ampere = np.array([j.motor.torque_constant * j.gear_efficiency
                                           for j in joints]) * robot.transmissions
        r = self.rates
        self.position_loop = PILoop(gains.kp_pos, gains.ki_pos, self.speed_limit,
                                    1.0 / r.position_hz)
        self.speed_loop = PILoop(gains.kp_spd, gains.ki_spd, self.current_limit,
                                 1.0 / r.speed_hz)
        self.current_loop = PILoop(gains.kp_cur, gains.ki_cur, self.dc_link, 1.0 / r.current_hz)
        self.reset(0.0, robot.home, np.zeros(dof))

    def encoder(self, q):
        """The encoders' reading of ``q`` in joint units: whole counts (floor)."""
        return np.floor(np.asarray(q, dtype=float) * self.counts_per_unit) / self.counts_per_unit

    def reset(self, t, q, qd):
        """Start at ``t`` from ``q`` (speeds are counted from here on): loops cleared."""
        dof = self.robot.dof
        for loop in (self.position_loop, self.speed_loop, self.current_loop):
            loop.reset()
        resistance = np.array([j.motor.armature_resistance for j in self.robot.joints])
        self.speed_loop.integral = self.initial_current.copy()
        self.current_loop.integral = resistance * self.initial_current
        self._t0 = float(t)
        self._last_count = self.encoder(q)
        self._speed_ticks = 0
        self._position_ticks = 0
        self.speed_reference = np.zeros(dof)
        self.current_reference = self.initial_current.copy()
        self.speed_estimate = np.zeros(dof)
        self.voltage_demand = np.zeros(dof)
        self.duty = np.zeros(dof)
        self.torque = np.zeros(dof)

    def _due(self, t, ticks, hz):
        # A tick is due at the first call at or after it (a tolerance for float times).
        return t - self._t0 >= ticks / hz - 1e-9 / hz

    def __call__(self, t, q, qd, reference, current=None):
        """Armature voltages for the next carrier period, shape (dof,).

        ``qd`` is the speed loop's measurement unless the speed is counted.
        ``current`` (A, shape (dof,)) is required.
        """
        if current is None:
            raise ControllerConfigError("current is required: the cascade closes a current "
                                        "loop on the sampled armature current")
        r = self.rates
        position = None
        if self._due(t, self._position_ticks, r.position_hz):
            position = self.encoder(q)
            self.speed_reference = self.position_loop(reference.q - position)
            self._position_ticks += 1
        if self._due(t, self._speed_ticks, r.speed_hz):
            count = self.encoder(q) if position is None else position
            self.speed_estimate = ((count - self._last_count) * r.speed_hz
                                   if self.counted_speed else np.asarray(qd, dtype=float))
            self._last_count = count
            self.current_reference = self.speed_loop(self.speed_reference - self.speed_estimate)
            self.torque = self.torque_per_ampere * self.current_reference
            self._speed_ticks += 1
        current = np.asarray(current, dtype=float)
        self.voltage_demand = self.current_loop(self.current_reference - current)
        half = r.half_period
        self.duty = np.clip(np.round(self.voltage_demand / self.dc_link * half), -half, half)
        return sign_magnitude_voltage(self.duty, current, half, r.dead_time, self.dc_link)
