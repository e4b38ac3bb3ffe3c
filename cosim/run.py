"""``motion-ic run``: one scenario in closed loop, the IC's gateware or the float controller
against the plant, with the firmware model writing one setpoint per position-loop tick.

The firmware's timing: the position tick ``k`` of the IC falls at the cycle the loop timer
defines (:class:`hdl.timers.LoopTimer`); the firmware acts at the start of the quantum that
contains the cycle :data:`FIRMWARE_LEAD` cycles before it. It reads every axis (POSITION,
SPEED, DUTY and the sticky faults, which it then clears and counts) and writes the next
sample of the trajectory into POS_CMD, so the tick uses it. That readout is the row of the
trace. Before the motion the arm is held at the trajectory's first sample for ``settle``
seconds, so that gravity is taken up by the integrators as on the real robot.
"""

import contextlib
import math
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from description.errors import ConfigError
from description.plan import DEFAULT_CLOCK_HZ, ClockPlan, ICPlan
from description.regmap import AXIS_FAULTS
from description.robot import load_robot
from firmware_model.driver import ICDriver
from firmware_model.scenarios import AUTO_LEAD, build_trajectory
from plant.inverter import sign_magnitude_voltage
from reference import kinematics
from reference.float_controller import float_cascades
from reference.modulator import switched_voltage

from .coupling import Coupling, CurrentSensor
from .engines.workload import quantum_cycles
from .outputs import Trace


__all__ = ["CONTROLLERS", "RunOptions", "RunResult", "RunHooks", "VCDWindow", "run_scenario", "run_cascades", "run_model",
           "float_plan",
           "FIRMWARE_LEAD", "DEFAULT_QUANTUM", "CALIBRATION_CYCLES", "expected_wall_message"]


#: What runs the loops (:attr:`RunOptions.controller`).
CONTROLLERS = ("hdl", "float", "model")
#: How the float and model controllers drive the bridges (:attr:`RunOptions.modulator`).
MODULATORS = ("averaged", "switched")
#: Cycles before a position tick by which the firmware has written the tick's setpoint.
FIRMWARE_LEAD = 256
#: Cycles of the closed loop timed before the expected wall time of a run on a slow engine
#: (:data:`SLOW_ENGINES`) is printed, and the least expected time (s) worth printing.
CALIBRATION_CYCLES, ANNOUNCE_AFTER_S = 1 << 14, 10.0
#: Engines whose runs announce their expected wall time.
SLOW_ENGINES = ("amaranth",)
#: Co-simulation quantum, cycles: :data:`~cosim.engines.workload.QUANTUM_S` at the default
#: clock.
DEFAULT_QUANTUM = quantum_cycles(DEFAULT_CLOCK_HZ)


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Attributes
    ----------
    engine : {"verilator", "amaranth"} or None
        Gateware engine (None: the fastest available).
    controller : {"hdl", "float", "model"}
        The IC's fixed-point gateware, the float64 reference cascade, or the IC's
        arithmetic in its bit-true models without the gateware (:mod:`cosim.model`).
    quantum : int or None
        Cycles per co-simulation quantum; None: :data:`~cosim.engines.workload.QUANTUM_S`
        at ``clk_freq`` (the attribute then holds that count).
    settle : float
        Seconds of holding at the first sample before the motion starts.
    duration : float or None
        Seconds of motion; the scenario's duration when None.
    progress : bool
        Show a progress bar (simulated time, cycles/s) on stderr.
    current_full_scale : float
        Current-loop ADC full scale, A (read as +/-2047 counts).
    record_counts : bool
        Keep every quantum's leg-state counts (:attr:`RunResult.counts`; engine comparisons).
    clk_freq : float
        The IC's system clock, Hz, one of :data:`description.plan.CLOCKS_HZ`: the IC is
        built for it (:meth:`description.plan.ICPlan.build`), with the same loop rates,
        PWM carrier and dead band in time at every clock.
    modulator : {"averaged", "switched"}
        How the float and model controllers' duty reaches the bridges: each carrier
        period's average voltage at once (:func:`plant.inverter.sign_magnitude_voltage`),
        or pulse by pulse, each quantum the voltage of the part of the period it covers
        (:func:`reference.modulator.switched_voltage`), as the gateware's gates give it.
        The gateware's runs ignore it.

    Raises
    ------
    description.errors.ConfigError
        An option out of range (the message names it).
    """

    engine: str | None = None
    controller: str = "hdl"
    quantum: int | None = None
    settle: float = 0.3
    duration: float | None = None
    progress: bool = True
    current_full_scale: float = 10.0
    record_counts: bool = False
    clk_freq: float = DEFAULT_CLOCK_HZ
    modulator: str = "averaged"

    def __post_init__(self):
        try:
            clock = ClockPlan(self.clk_freq)
        except ValueError as error:
            raise ConfigError(str(error)) from None
        object.__setattr__(self, "clk_freq", clock.clk_freq)
        if self.quantum is None:
            object.__setattr__(self, "quantum", quantum_cycles(clock.clk_freq))
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller must be one of {', '.join(CONTROLLERS)}, "
                              f"not {self.controller!r}")
        if not isinstance(self.quantum, int) or not 1 <= self.quantum <= 5000:
            raise ConfigError(f"quantum must be an integer number of cycles in [1, 5000], "
                              f"not {self.quantum!r}")
        if not self.settle >= 0:
            raise ConfigError(f"settle must be >= 0 s, not {self.settle!r}")
        if self.duration is not None and not self.duration > 0:
            raise ConfigError(f"duration must be > 0 s, not {self.duration!r}")
        if self.modulator not in MODULATORS:
            raise ConfigError(f"modulator must be one of {', '.join(MODULATORS)}, "
                              f"not {self.modulator!r}")


@dataclass
class RunResult:
    """What a run produced.

    Attributes
    ----------
    trace : cosim.outputs.Trace
    faults : collections.Counter
        Position ticks at which each sticky fault was seen, by ``"J<i>.<fault>"``.
    interrupted : bool
        The run was stopped (Ctrl-C) before its end; the trace holds what was simulated.
    wall_s : float
    cycles : int
        Clock cycles simulated (settling included).
    engine : str
    clk_freq : float
        The IC's system clock, Hz (from its plan).
    waveforms : dict or None
        With a :class:`VCDWindow` that was reached: ``file``, ``window_s`` (asked),
        ``written_s`` (the span written, in the trace's time base) and
        ``vcd_time_of_t0_s`` (the file's time of ``t_s = 0``, s).
    accel_leads : list of float or None
        With the firmware's feedforward: the acceleration lead of every axis, s (the
        scenario's, or what ``"auto"`` derived).
    friction_offsets : list of float or None
        With the firmware's friction feedforward: every axis's ``TRQ_FF`` magnitude in the
        speed loop's output units (:func:`cosim.leads.friction_offsets`).
    """

    scenario: object
    options: RunOptions
    trajectory: object
    trace: Trace
    faults: Counter = field(default_factory=Counter)
    interrupted: bool = False
    wall_s: float = 0.0
    cycles: int = 0
    engine: str = ""
    counts: list | None = None
    clk_freq: float = DEFAULT_CLOCK_HZ
    waveforms: dict | None = None
    accel_leads: list | None = None
    friction_offsets: list | None = None

    @property
    def cycles_per_s(self):
        return self.cycles / self.wall_s if self.wall_s > 0 else 0.0


@dataclass(frozen=True)
class VCDWindow:
    """Waveforms of a window of a run of the IC, written to a VCD file.

    The window is given in the trace's time base (``t_s`` of ``traces.csv``: seconds since
    the motion started, negative while settling), so a run spans ``-settle`` to its
    ``duration``. The engine writes from the co-simulation quantum boundary at or before
    ``start`` to the one at or after ``stop`` (10 us at the default quantum), and only then:
    the rest of the run simulates without waveforms.

    Attributes
    ----------
    path : str or os.PathLike
        The VCD file.
    start, stop : float
        The window, s, ``start < stop``.
    label : str
        How errors name the window (the command line's ``--window``).

    Raises
    ------
    description.errors.ConfigError
        If ``start`` is not before ``stop``, or either is not a finite number.
    """

    path: object
    start: float
    stop: float
    label: str = "window"

    def __post_init__(self):
        if not (math.isfinite(self.start) and math.isfinite(self.stop)
                and self.start < self.stop):
            raise ConfigError(f"{self.label} {self.start:g}:{self.stop:g} must be T0:T1 with "
                              f"finite T0 < T1, s")

    def check(self, settle, duration):
        """Raise :class:`~description.errors.ConfigError` unless the window lies within a
        run of ``settle`` s of holding and ``duration`` s of motion."""
        if not -settle <= self.start < self.stop <= duration:
            raise ConfigError(f"{self.label} {self.start:g}:{self.stop:g} is outside the run "
                              f"({-settle:g} to {duration:g} s, the t_s of traces.csv: "
                              f"negative while settling)")


class _Waveforms:
    """Opens the engine's VCD window of a :class:`VCDWindow` between two quanta of the
    closed loop and closes it after; without a window it never acts (:attr:`due` is never
    reached), so the loop pays one comparison per quantum."""

    NEVER = sys.maxsize

    def __init__(self, engine, window, motion_cycle, quantum):
        self.engine, self.window, self.motion_cycle = engine, window, motion_cycle
        self._stack = contextlib.ExitStack()
        self.opened = self.closed = None
        if window is None:
            self.due = self.NEVER
            return
        f = engine.clk_freq
        self._stop = motion_cycle + math.ceil(window.stop * f)
        # Open before the quantum that reaches the start, so that it is covered.
        self.due = motion_cycle + math.floor(window.start * f) - quantum + 1

    def step(self):
        """At the quantum boundary where :attr:`due` is reached: open, or close."""
        if self.opened is None:
            self._stack.enter_context(self.engine.vcd(self.window.path))
            self.opened, self.due = self.engine.cycle, self._stop
        else:
            self.close()

    def close(self):
        if self.opened is not None and self.closed is None:
            self._stack.close()
            self.closed = self.engine.cycle
        self.due = self.NEVER

    def summary(self):
        """What was written, or None: the file, the window asked and the one written (the
        trace's time base, s), and the time in the file of the trace's time 0."""
        if self.opened is None:
            return None
        f = self.engine.clk_freq
        closed = self.closed if self.closed is not None else self.engine.cycle
        return {"file": str(self.window.path),
                "window_s": [self.window.start, self.window.stop],
                "written_s": [(self.opened - self.motion_cycle) / f,
                              (closed - self.motion_cycle) / f],
                "vcd_time_of_t0_s": self.engine.waveform_time(self.motion_cycle)}


class _Interrupt:
    """Turns the first Ctrl-C into a flag the loop checks, so the run ends cleanly; off the
    main thread (a run in a Dask worker, :mod:`cosim.sweep`), where no signal handler can be
    set, it never fires."""

    def __init__(self):
        self.hit = False
        self._previous = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.hit:
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _start_pose(robot, counts):
    """Joint positions in the middle of the encoder counts ``counts``."""
    cpu = np.array([j.counts_per_joint_unit for j in robot.joints])
    return (np.floor(counts) + 0.5) / cpu


def _cartesian(robot, trajectory, k):
    if trajectory.cartesian is not None:
        return trajectory.cartesian[k]
    cpu = np.array([j.counts_per_joint_unit for j in robot.joints])
    return kinematics.tool_position(robot, trajectory.counts[k] / cpu) * 1e3


def _progress(total_cycles, enabled, clk_freq):
    if not enabled:
        return None
    import sys
    from tqdm import tqdm
    return tqdm(total=round(total_cycles / clk_freq, 3), unit="sim s", unit_scale=False,
                mininterval=0.2 if sys.stderr.isatty() else 5.0,
                bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} sim s [{elapsed}<{remaining}, "
                           "{postfix}]", leave=False)


def expected_wall_message(engine, total_cycles, done_cycles, elapsed_s, clk_freq):
    """The line announcing a run's expected wall time, from the rate of its first
    ``done_cycles`` cycles (``elapsed_s`` of wall time); None when it is short."""
    rate = done_cycles / elapsed_s
    expected = total_cycles / rate
    if expected < ANNOUNCE_AFTER_S:
        return None
    minutes, seconds = divmod(round(expected), 60)
    hours, minutes = divmod(minutes, 60)
    wall = f"{hours} h {minutes:02d} min" if hours else f"{minutes} min {seconds:02d} s"
    simulated = total_cycles / clk_freq
    simulated = f"{simulated * 1e3:.1f} ms" if simulated < 1 else f"{simulated:.3f} s"
    return (f"{engine} engine: {simulated} simulated "
            f"({total_cycles:,} cycles) at {rate:,.0f} cycles/s (measured on the first "
            f"{done_cycles:,}): expected wall time {wall}")


class RunHooks:
    """Points at which a run of the IC can be changed (the fault campaign,
    :mod:`cosim.faults`); this base changes nothing.

    Attributes
    ----------
    clear_faults : bool
        The firmware clears the sticky axis faults it reads at every tick (and so re-arms a
        tripped axis), as a plain run does; False leaves them set.
    injector : object or None
        Given to the :class:`~cosim.coupling.Coupling` (see there): changes the encoder
        edges and the plant between quanta.
    """

    clear_faults = True
    injector = None

    def start(self, plan, plant, trajectory):
        """Once the IC's plan, the plant and the trajectory exist, before the run."""

    def arm(self, driver, plan):
        """After the gains are loaded, before any axis is enabled."""

    def finish(self, driver):
        """At the end of the run (interrupted or not), before the engine closes."""

    def tick(self, k, driver, engine, setpoints):
        """The firmware's tick ``k`` of the motion (negative while settling), just before it
        writes ``setpoints`` (the trajectory's sample); returns what it writes instead, or
        None to write nothing."""
        return setpoints


def run_scenario(scenario, options=RunOptions(), *, trajectory=None, hooks=None, vcd=None,
                 plant_robot=None):
    """Run ``scenario`` in closed loop; returns a :class:`RunResult`.

    ``plant_robot`` (a :class:`description.robot.Robot`) is the arm the plant simulates
    when it differs from the one the controller is built for: the IC's plan, its IK, the
    float cascade and the trajectory keep ``scenario.robot``'s nominal description, so a
    tolerance study (:mod:`cosim.sweep`) changes the motors and the load, not the
    controller. It must have the same joints, gears and encoders.

    ``trajectory`` (float controller only) replaces the planned one, so that the float
    cascade can follow exactly the commands the IC's IK unit planned. ``hooks`` (a
    :class:`RunHooks`, IC only) changes the run at its hook points. ``vcd`` (a
    :class:`VCDWindow`, IC only) writes the waveforms of a window of the run
    (:attr:`RunResult.waveforms` says what was written).

    Raises
    ------
    description.errors.ConfigError
        Before anything is built: a ``vcd`` window outside the run, or for the float
        controller.
    firmware_model.planner.PlannerError, firmware_model.driver.DriverError
        Before anything moves: an unreachable point, a limit, a bad setpoint.
    """
    from plant.plant import Plant

    if vcd is not None:
        if options.controller != "hdl":
            raise ConfigError(f"{vcd.label}: waveforms are the IC's; the {options.controller} "
                              f"controller has no gateware (run controller 'hdl')")
        vcd.check(options.settle, options.duration or scenario.duration)
    if options.controller == "model":
        if trajectory is not None or hooks is not None:
            raise ValueError("trajectory, hooks: the model controller plans with the IK "
                             "unit's model and takes no hooks")
        return run_model(scenario, options, plant_robot=plant_robot)
    robot = load_robot(scenario.robot)
    plan = ICPlan.build(robot=robot, current_loop=scenario.options.current_loop,
                        clk_freq=options.clk_freq)
    if plant_robot is not None:
        _check_plant_robot(robot, plant_robot)
    plant = Plant(robot if plant_robot is None else plant_robot)
    if options.controller == "hdl":
        if trajectory is not None:
            raise ValueError("trajectory: the IC plans its own (its IK unit solves the points)")
        return _run_hdl(scenario, options, robot, plan, plant, hooks or RunHooks(), vcd)
    if hooks is not None:
        raise ValueError("hooks: only a run of the IC (controller 'hdl') takes them")
    return _run_float(scenario, options, robot, plan, plant, trajectory)


def _check_plant_robot(robot, plant_robot):
    """Refuse a plant arm whose joints the controller's encoders would misread."""
    same = (plant_robot.dof == robot.dof and all(
        (a.name, a.transmission, a.encoder_counts_per_rev)
        == (b.name, b.transmission, b.encoder_counts_per_rev)
        for a, b in zip(robot.joints, plant_robot.joints)))
    if not same:
        raise ConfigError(f"plant_robot {plant_robot.name!r} must have the joints, gears and "
                          f"encoders of the controller's robot {robot.name!r}")


def _schedule(plan, start_cycle, settle, duration):
    """Cycles of the position ticks from the first at or after ``start_cycle``, and the index
    of the first tick of the motion."""
    timer = plan.timer
    period = timer.pos_period
    first_phase = period - 1 - timer.pos_lead
    k0 = max(0, math.ceil((start_cycle + FIRMWARE_LEAD - first_phase) / period))
    settle_ticks = round(settle * timer.pos_hz)
    motion_ticks = math.ceil(duration * timer.pos_hz) + 1
    ticks = first_phase + period * np.arange(k0, k0 + settle_ticks + motion_ticks)
    return ticks, settle_ticks


def _run_hdl(scenario, options, robot, plan, plant, hooks, vcd=None):
    from .engines import choose_engine

    # With a window the Verilator engine loads its --trace build (built once, then cached).
    engine = choose_engine(options.engine)(plan, vcd=True if vcd is not None else None)
    try:
        engine.reset()
        driver = ICDriver(engine, plan.regmap)
        driver.identify()
        # Every point is solved (on the IC's IK unit) before anything moves.
        trajectory = build_trajectory(scenario, rate_hz=plan.timer.pos_hz, driver=driver,
                                      robot=robot)
        duration = options.duration or scenario.duration
        plant.reset(_start_pose(robot, trajectory.counts[0]))
        hooks.start(plan, plant, trajectory)
        sensor = (CurrentSensor(options.current_full_scale)
                  if scenario.options.current_loop else None)
        coupling = Coupling(engine, plant, quantum=options.quantum, current_sensor=sensor,
                            record=options.record_counts, injector=hooks.injector)
        counts0 = coupling.attach()
        for n in range(robot.dof):
            driver.preset_position(n, int(counts0[n]))
            driver.set_position(n, trajectory.counts[0][n])
        driver.clear_faults()
        driver.configure_axes(scenario.gains)
        ff_mode = scenario.options.feedforward
        for n in range(robot.dof):
            driver.configure_feedforward(n, ff_mode, scenario.options.feedforward_gain)
        ff = firmware_feedforward(scenario, robot, plan, trajectory,
                                  options.current_full_scale)
        hooks.arm(driver, plan)
        for n in range(robot.dof):
            driver.enable(n, "position")

        ticks, settle_ticks = _schedule(plan, engine.cycle, options.settle, duration)
        # The cycle of the tick that takes the trajectory's first sample: time 0 of the trace.
        motion_cycle = int(ticks[settle_ticks])
        waves = _Waveforms(engine, vcd, motion_cycle, options.quantum)
        result = RunResult(scenario, options, trajectory, Trace(robot), engine=engine.name,
                           clk_freq=plan.clk_freq, **ff.recorded())
        prefix = [f"axis{n}." for n in range(robot.dof)]
        fault_names = [name for name, _ in AXIS_FAULTS]
        start = time.perf_counter()
        cycle_start = engine.cycle
        end_cycle = int(ticks[-1]) + 1
        bar = _progress(end_cycle - cycle_start, options.progress, plan.clk_freq)
        last_bar = cycle_start
        # A slow engine's run says how long it will take once its rate is measured.
        announce = (engine.name in SLOW_ENGINES
                    and end_cycle - cycle_start > 2 * CALIBRATION_CYCLES)
        k = 0
        # The cycle from which each tick's work is done, as plain ints (checked every quantum).
        due = [int(tick) - FIRMWARE_LEAD - options.quantum for tick in ticks] + [end_cycle]
        with _Interrupt() as stop:
            while engine.cycle < end_cycle and not stop.hit:
                if engine.cycle >= due[k]:
                    # The firmware's tick: read back, log, then the next setpoint.
                    # The plant's state is the one at this cycle, the registers' a few bus
                    # cycles later.
                    read_cycle = engine.cycle
                    state = plant.state
                    pos = [engine.read_signed(plan.regmap.address(p + "POSITION")) for p in prefix]
                    spd = [engine.read_signed(plan.regmap.address(p + "SPEED")) for p in prefix]
                    duty = [engine.read_signed(plan.regmap.address(p + "DUTY")) for p in prefix]
                    for n, p in enumerate(prefix):
                        word = engine.read(plan.regmap.address(p + "FAULT"))
                        if word:
                            if hooks.clear_faults:
                                engine.write(plan.regmap.address(p + "FAULT"), word)
                            for bit, name in enumerate(fault_names):
                                if word >> bit & 1:
                                    result.faults[f"{robot.joints[n].name}.{name}"] += 1
                    j = max(0, k - settle_ticks)
                    jprev = max(0, k - 1 - settle_ticks)
                    sample = trajectory.counts[min(jprev, len(trajectory.counts) - 1)]
                    if k > 0:
                        result.trace.append(
                            t=(k - 1 - settle_ticks) / plan.timer.pos_hz,
                            t_read=(read_cycle - motion_cycle) / plan.clk_freq,
                            cmd=np.rint(sample),
                            pos=pos, speed=spd, duty=duty, q=state.q, current=state.current,
                            xyz_cmd=_cartesian(robot, trajectory,
                                               min(jprev, len(trajectory.counts) - 1)))
                    jk = min(j, len(trajectory.counts) - 1)
                    setpoints = hooks.tick(k - settle_ticks, driver, engine,
                                           trajectory.counts[jk])
                    if setpoints is not None:
                        driver.write_setpoints(
                            setpoints, None if ff.speeds is None else ff.speeds[jk],
                            torque=None if ff.torques is None else ff.torques[jk])
                    k += 1
                if engine.cycle >= waves.due:
                    waves.step()
                # Quanta up to the next tick or window edge (one, or all at once compiled).
                coupling.run_until(min(due[k], waves.due, end_cycle))
                if announce and engine.cycle - cycle_start >= CALIBRATION_CYCLES:
                    announce = False
                    message = expected_wall_message(
                        engine.name, end_cycle - cycle_start, engine.cycle - cycle_start,
                        time.perf_counter() - start, plan.clk_freq)
                    if message:
                        print(message, file=sys.stderr, flush=True)
                if bar is not None and engine.cycle - last_bar >= 1 << 16:
                    bar.update(round((engine.cycle - last_bar) / plan.clk_freq, 6))
                    elapsed = time.perf_counter() - start
                    bar.set_postfix_str(f"{(engine.cycle - cycle_start) / elapsed / 1e6:.2f} "
                                        f"M cycles/s")
                    last_bar = engine.cycle
        if bar is not None:
            bar.close()
        hooks.finish(driver)
        waves.close()
        result.waveforms = waves.summary()
        result.interrupted = stop.hit
        result.wall_s = time.perf_counter() - start
        result.cycles = engine.cycle - cycle_start
        result.counts = coupling.history
        return result
    finally:
        engine.close()


@dataclass(frozen=True)
class FirmwareFeedforward:
    """What the firmware writes beside each position command (``feedforward = "firmware"``;
    all None otherwise).

    Attributes
    ----------
    leads : numpy.ndarray or None
        Every axis's acceleration lead, s (:func:`accel_leads`).
    speeds : numpy.ndarray or None
        ``FF_CMD`` of every sample, counts per speed period, shape (T, dof).
    offsets : numpy.ndarray or None
        Every axis's friction feedforward magnitude (``options.friction_feedforward``).
    torques : numpy.ndarray or None
        ``TRQ_FF`` of every sample: the offset times the sign of the sample's speed (0 at
        rest), shape (T, dof).
    """

    leads: np.ndarray | None = None
    speeds: np.ndarray | None = None
    offsets: np.ndarray | None = None
    torques: np.ndarray | None = None

    def recorded(self):
        """The :class:`RunResult` fields that report it."""
        return {"accel_leads": None if self.leads is None else self.leads.tolist(),
                "friction_offsets": None if self.offsets is None else self.offsets.tolist()}


def firmware_feedforward(scenario, robot, plan, trajectory, current_full_scale):
    """The firmware's feedforward of ``trajectory`` (a :class:`FirmwareFeedforward`): each
    sample's planned speed with the lead of its acceleration, and with
    ``options.friction_feedforward`` the friction of the direction it moves in."""
    if scenario.options.feedforward != "firmware":
        return FirmwareFeedforward()
    leads = accel_leads(scenario, robot, plan, current_full_scale)
    speeds = trajectory.feedforward(leads) / plan.timer.speed_hz
    if not scenario.options.friction_feedforward:
        return FirmwareFeedforward(leads=leads, speeds=speeds)
    from .leads import friction_offsets

    offsets = friction_offsets(robot, plan, current_loop=scenario.options.current_loop,
                               current_full_scale=current_full_scale)
    return FirmwareFeedforward(leads=leads, speeds=speeds, offsets=offsets,
                               torques=np.sign(speeds) * offsets)


def accel_leads(scenario, robot, plan, current_full_scale):
    """The acceleration lead of every axis's firmware feedforward, s, shape (dof,): the
    scenario's ``options.feedforward_accel_s``, or for ``"auto"``
    :func:`cosim.tune.feedforward_leads`."""
    lead = scenario.options.feedforward_accel_s
    if lead == AUTO_LEAD:
        from .leads import feedforward_leads

        return feedforward_leads(robot, plan, scenario.gains,
                                 current_full_scale=current_full_scale)
    return np.full(robot.dof, float(lead))


def float_plan(scenario, robot, plan):
    """The scenario planned with the float IK reference."""
    from firmware_model.planner import float_ik

    return build_trajectory(scenario, rate_hz=plan.timer.pos_hz,
                            ik=float_ik(robot, scenario.options.elbow) if
                            scenario.trajectory.kind != "step" else None, robot=robot)


def run_cascades(scenario, cascades, trajectory, *, plan=None,
                 options=RunOptions(progress=False), engine="model", plant_robot=None):
    """``scenario`` with the loop arithmetic of ``cascades`` in place of the IC's gateware:
    the loop of ``motion-ic run --controller float`` (the same tick instants, the averaged
    modulator, the same plant), given other cascades and a planned ``trajectory``.

    Parameters
    ----------
    scenario : firmware_model.scenarios.Scenario
    cascades : sequence
        One per joint, each with the interface of
        :class:`reference.float_controller.FloatCascade` (``reset(position)``,
        ``pos_tick(position, command, feedforward, torque)``, ``speed_tick(position)`` returning the
        duty, ``speed``); the position-and-speed cascade only (no current loop).
    trajectory : firmware_model.planner.JointTrajectory
        The planned commands (solved by whatever IK the caller models).
    plan : description.plan.ICPlan, optional
        The IC whose tick instants and PWM the run takes (default: the robot's at
        ``options.clk_freq``).
    engine : str
        The name the result gives its engine.
    plant_robot : description.robot.Robot, optional
        The arm the plant simulates, as :func:`run_scenario` takes it.
    """
    if scenario.options.current_loop:
        raise ConfigError("current_loop: run_cascades runs the position and speed cascade "
                          "only")
    robot = load_robot(scenario.robot)
    if plan is None:
        plan = ICPlan.build(robot=robot, clk_freq=options.clk_freq)
    cascades = tuple(cascades)
    if len(cascades) != robot.dof:
        raise ValueError(f"cascades must hold one per joint ({robot.dof}), got {len(cascades)}")
    from plant.plant import Plant

    if plant_robot is not None:
        _check_plant_robot(robot, plant_robot)
    plant = Plant(robot if plant_robot is None else plant_robot)
    return _run_float(scenario, options, robot, plan, plant, trajectory,
                      cascades=cascades, engine=engine)


def run_model(scenario, options=None, *, plan=None, angle_bits=None, speed_width=None,
              plant_robot=None, probe=None, ik_probe=None):
    """Run ``scenario`` on the IC's bit-true models (:mod:`cosim.model`); returns a
    :class:`RunResult` (engine ``"model"``) whose ``events`` holds each joint's saturated
    evaluations.

    Parameters
    ----------
    options : RunOptions, optional
    plan : description.plan.ICPlan, optional
        The IC modelled (default: the scenario's robot's, at ``speed_width`` if given).
    angle_bits, speed_width : int, optional
        The IK unit's angle precision and the speed estimate's width, when not the plan's.
    plant_robot : description.robot.Robot, optional
        The arm the plant simulates, as :func:`run_scenario` takes it.
    probe, ik_probe : callable, optional
        ``probe(n)`` gives the probe factory of axis ``n`` (``factory(prefix)`` -> the
        callable the models report to); ``ik_probe`` receives the IK model's words.
    """
    from .model import ModelCascade, model_trajectory

    options = options or RunOptions(progress=False, controller="model")
    if plan is None:
        kwargs = {} if speed_width is None else {"speed_width": speed_width}
        plan = ICPlan.build(robot=load_robot(scenario.robot), clk_freq=options.clk_freq,
                            **kwargs)
    elif speed_width is not None:
        raise ValueError("speed_width: give it or a plan, not both")
    trajectory = model_trajectory(scenario, plan, angle_bits=angle_bits, probe=ik_probe)
    cascades = [ModelCascade(plan.axis, g, feedforward=scenario.options.feedforward,
                             ff_gain=scenario.options.feedforward_gain,
                             probe=None if probe is None else probe(n))
                for n, g in enumerate(scenario.gains)]
    result = run_cascades(scenario, cascades, trajectory, plan=plan, options=options,
                          plant_robot=plant_robot)
    result.events = [c.events for c in cascades]
    return result


def _run_float(scenario, options, robot, plan, plant, trajectory=None, *, cascades=None,
               engine="float"):
    """The float64 cascade (or the given ``cascades``) on the same plant, at the IC's tick
    instants, with an ideal averaged modulator (the PWM's dead band and diode conduction
    kept, nothing rounded)."""
    if trajectory is None:
        trajectory = float_plan(scenario, robot, plan)
    duration = options.duration or scenario.duration
    plant.reset(_start_pose(robot, trajectory.counts[0]))
    ff_mode = scenario.options.feedforward
    if cascades is None:
        cascades = float_cascades(plan, scenario.gains, feedforward=ff_mode,
                                  ff_gain=scenario.options.feedforward_gain)
    ff = firmware_feedforward(scenario, robot, plan, trajectory, options.current_full_scale)
    ff_speeds = np.zeros_like(trajectory.counts) if ff.speeds is None else ff.speeds
    torques = np.zeros_like(trajectory.counts) if ff.torques is None else ff.torques
    scales = np.array([e.counts_per_rev for e in plant.encoders]) / (2 * np.pi)
    counts0 = np.floor(plant.state.theta_m * scales)
    for c, cascade in zip(counts0, cascades):
        cascade.reset(position=c)
    pwm = plan.axis.pwm
    half, dead = pwm.half_period, pwm.dead_time
    dc = np.array([b.dc_link_voltage for b in plant.bridges])
    f = plan.clk_freq
    timer = plan.timer
    quantum = options.quantum
    dt = quantum / f
    ticks, settle_ticks = _schedule(plan, 0, options.settle, duration)
    speed_period = timer.speed_period
    duty = np.zeros(robot.dof)
    applied = np.zeros(robot.dof)
    result = RunResult(scenario, options, trajectory, Trace(robot), engine=engine,
                       clk_freq=plan.clk_freq, **ff.recorded())
    current_loop = scenario.options.current_loop
    full_scale = options.current_full_scale
    switched = options.modulator == "switched"
    start = time.perf_counter()
    cycle = 0
    end_cycle = int(ticks[-1]) + 1
    k = 0
    next_speed = speed_period - 1
    next_pwm = 0
    bar = _progress(end_cycle, options.progress, f)
    last_bar = 0
    with _Interrupt() as stop:
        while cycle < end_cycle and not stop.hit:
            state = plant.state
            counts = np.floor(state.theta_m * scales)
            # The ticks inside this quantum, in the order the IC takes them.
            while k < len(ticks) and ticks[k] < cycle + quantum:
                j = min(max(0, k - settle_ticks), len(trajectory.counts) - 1)
                jprev = min(max(0, k - 1 - settle_ticks), len(trajectory.counts) - 1)
                if k > 0:
                    result.trace.append(
                        t=(k - 1 - settle_ticks) / timer.pos_hz,
                        t_read=(cycle - int(ticks[settle_ticks])) / f,
                        cmd=np.rint(trajectory.counts[jprev]), pos=counts,
                        speed=[c.speed for c in cascades], duty=applied.copy(), q=state.q,
                        current=state.current, xyz_cmd=_cartesian(robot, trajectory, jprev))
                for n, cascade in enumerate(cascades):
                    cascade.pos_tick(counts[n], np.rint(trajectory.counts[j][n]),
                                     ff_speeds[j][n], torques[j][n])
                k += 1
            while next_speed < cycle + quantum:
                for n, cascade in enumerate(cascades):
                    out = cascade.speed_tick(counts[n])
                    if not current_loop:
                        duty[n] = out
                next_speed += speed_period
            # The PWM takes a new duty at every carrier bottom.
            if switched:
                v = np.zeros(robot.dof)
            at = cycle
            while next_pwm < cycle + quantum:
                if switched and next_pwm > at:
                    # The part of the quantum before this bottom, on the duty latched before.
                    v += switched_voltage(applied, state.current, at - (next_pwm - 2 * half),
                                          next_pwm - at, half, dead, dc) * (next_pwm - at)
                    at = next_pwm
                if current_loop:
                    adc = state.current / full_scale * 2047
                    for n, cascade in enumerate(cascades):
                        duty[n] = cascade.current_tick(adc[n])
                applied[:] = duty
                next_pwm += 2 * half
            if switched:
                end = cycle + quantum
                v += switched_voltage(applied, state.current, at - (next_pwm - 2 * half),
                                      end - at, half, dead, dc) * (end - at)
                v /= quantum
            else:
                v = sign_magnitude_voltage(applied, state.current, half, dead, dc)
            plant.step(dt, v)
            cycle += quantum
            if bar is not None and cycle - last_bar >= 1 << 16:
                bar.update(round((cycle - last_bar) / f, 6))
                last_bar = cycle
    if bar is not None:
        bar.close()
    result.interrupted = stop.hit
    result.wall_s = time.perf_counter() - start
    result.cycles = cycle
    return result
