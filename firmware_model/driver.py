"""The Nios-II-side access layer of the motion-control IC.

:class:`ICDriver` is what the firmware program calls to identify the IC, load gains, enable
axes, stream position setpoints, read the axis state and faults, and request inverse
kinematics from the IK unit. It reaches the IC only through a bus object with two methods::

    bus.read(byte_address) -> int      # the 32-bit word, as an unsigned or signed int
    bus.write(byte_address, value)     # value is sent as its low 32 bits

(an engine of :mod:`cosim`, or a fake in the tests), and it knows the IC only through its
:class:`description.regmap.RegisterMap`: addresses, formats and bit fields all come from there.

Values are checked before they are written: a gain outside its format or a position outside
Q31.0 raises a :class:`DriverError` naming the axis and the quantity, instead of being
saturated (and flagged) by the IC.
"""

import math
import numbers
from dataclasses import dataclass

from description.errors import MotionICError
from description.fixed import Rounding
from description.regmap import (
    ANGLE_FORMAT, AXIS_FAULTS, AXIS_MODES, FF_SOURCES, GLOBAL_FAULTS, IC_ID, Access,
    RegisterMap,
)


__all__ = [
    "DriverError", "ICMismatch", "UnreachablePoint", "IKTimeout",
    "ICInfo", "AxisReadout", "FaultReport", "IKResult", "ICDriver",
    "DEFAULT_IK_POLLS",
]

#: STATUS reads :meth:`ICDriver.ik_request` makes before it gives up on a solution. The IK
#: unit of seed 003 answers in well under a microsecond (tens of cycles), and every read
#: takes at least two bus cycles, so this is a generous bound, not a tuning value.
DEFAULT_IK_POLLS = 64


class DriverError(MotionICError, ValueError):
    """A value the driver was asked to write does not fit, or the IC answered wrongly."""


class ICMismatch(DriverError):
    """The IC's ID or CONFIG registers do not match the register map the driver was given."""


class UnreachablePoint(DriverError):
    """The IK unit flagged the pose out of reach or a joint out of its range.

    Attributes
    ----------
    result : IKResult
        The flagged answer.
    """

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


class IKTimeout(DriverError):
    """The IK unit did not report a valid result within the allowed STATUS reads."""


def _field_values(register, word):
    """``{field name: value}`` of a bit-field register word."""
    return {name: (word >> lsb) & ((1 << width) - 1)
            for name, lsb, width, _ in register.fields}


def _flag_names(flags, word):
    """Names of the set bits of a fault word, in bit order."""
    return tuple(name for bit, (name, _) in enumerate(flags) if (word >> bit) & 1)


def _flag_mask(flags, names, what):
    """Bit mask of the named flags of ``flags``; unknown names raise naming ``what``."""
    known = [name for name, _ in flags]
    mask = 0
    for name in names:
        if name not in known:
            raise DriverError(f"{what}: {name!r} is not one of {', '.join(known)}")
        mask |= 1 << known.index(name)
    return mask


@dataclass(frozen=True)
class ICInfo:
    """What ``ID`` and ``CONFIG`` report.

    Attributes
    ----------
    n_axes : int
    current_loop : bool
    has_ik : bool
    clk_hz : int
        System clock frequency, Hz (``CLK_HZ``).
    """

    n_axes: int
    current_loop: bool
    has_ik: bool
    clk_hz: int


@dataclass(frozen=True)
class AxisReadout:
    """One snapshot of an axis, read register by register.

    Attributes
    ----------
    axis : int
    position : int
        Encoder position, counts.
    speed : int
        Measured speed, counts per speed-loop period.
    speed_ref : float
        Speed reference in use, counts per speed-loop period.
    duty : int
        Duty applied to the PWM, carrier counts.
    faults : tuple of str
        Sticky faults set, names of :data:`description.regmap.AXIS_FAULTS`.
    status : tuple of str
        STATUS bits set: ``running``, ``dir``, ``index_seen``, ``braking``.
    current, current_ref : int or None
        Last current sample and current reference, ADC counts (current loop only).
    """

    axis: int
    position: int
    speed: int
    speed_ref: float
    duty: int
    faults: tuple
    status: tuple
    current: int | None = None
    current_ref: int | None = None

    @property
    def running(self):
        """Enabled and not tripped."""
        return "running" in self.status


@dataclass(frozen=True)
class FaultReport:
    """Sticky faults of the whole IC.

    Attributes
    ----------
    global_faults : tuple of str
        Names of :data:`description.regmap.GLOBAL_FAULTS` that are set.
    axes : tuple of tuple of str
        Per axis, names of :data:`description.regmap.AXIS_FAULTS` that are set.
    bad_addr : int or None
        ``BAD_ADDR`` when a bus fault is set, else None.
    """

    global_faults: tuple
    axes: tuple
    bad_addr: int | None

    @property
    def any(self):
        return bool(self.global_faults) or any(self.axes)


@dataclass(frozen=True)
class IKResult:
    """One answer of the IK unit.

    Attributes
    ----------
    pose : tuple of float
        The pose requested, mm and degrees (``x, y, z, pitch, roll`` or ``x, y, z, yaw``).
    elbow : int
        +1 or -1, the sign of the elbow joint asked for.
    counts : tuple of int
        Joint targets in encoder counts (meaningless when ``out_of_reach``).
    out_of_reach : bool
    joint_limit : tuple of bool
        Per joint: the solution is outside the joint's range.
    cycles : int
        Clock cycles the IK unit took (``CYCLES``).
    """

    pose: tuple
    elbow: int
    counts: tuple
    out_of_reach: bool
    joint_limit: tuple
    cycles: int

    @property
    def ok(self):
        return not self.out_of_reach and not any(self.joint_limit)

    def describe(self):
        """Why the result is flagged, in words (empty when :attr:`ok`)."""
        if self.out_of_reach:
            return "out of reach"
        bad = [f"J{i + 1}" for i, flag in enumerate(self.joint_limit) if flag]
        return f"joint limit on {', '.join(bad)}" if bad else ""


class ICDriver:
    """Register-level access to one motion-control IC.

    Parameters
    ----------
    bus
        Object with ``read(byte_address) -> int`` and ``write(byte_address, value)``.
    regmap : description.regmap.RegisterMap
        The map of the IC on the bus (``MotionIC.regmap``).
    ik_polls : int
        STATUS reads an IK request may take before :class:`IKTimeout`.

    Raises
    ------
    DriverError
        If ``regmap`` is not a register map or ``ik_polls`` is not a positive integer.
    """

    def __init__(self, bus, regmap, *, ik_polls=DEFAULT_IK_POLLS):
        if not isinstance(regmap, RegisterMap):
            raise DriverError(f"regmap must be an description.regmap.RegisterMap, not {regmap!r}")
        if not isinstance(ik_polls, int) or isinstance(ik_polls, bool) or ik_polls < 1:
            raise DriverError(f"ik_polls must be a positive integer, not {ik_polls!r}")
        self.bus = bus
        self.regmap = regmap
        self.ik_polls = ik_polls
        self._ik_inputs = tuple(reg.name for reg in regmap.ik_registers
                                if reg.access is Access.RW and reg.fmt is not None)
        self._ik_dof = sum(1 for reg in regmap.ik_registers if reg.name.startswith("COUNTS"))
        #: Each axis's feedforward source (CTRL.ff), written with every CTRL the driver writes.
        self._ff = [FF_SOURCES["off"]] * regmap.n_axes

    # ------------------------------------------------------------------ raw access
    @property
    def n_axes(self):
        return self.regmap.n_axes

    @property
    def has_ik(self):
        return bool(self.regmap.ik_registers)

    @property
    def ik_inputs(self):
        """Names of the IK pose registers, in pose order (``X, Y, Z, PITCH, ROLL``...)."""
        return self._ik_inputs

    def read(self, name):
        """Read a register by name; numeric registers come back sign-extended per format."""
        word = int(self.bus.read(self.regmap.address(name))) & 0xFFFF_FFFF
        fmt = self.regmap.register(name).fmt
        return fmt.from_bits(word) if fmt is not None else word

    def write(self, name, value):
        """Write the raw integer ``value`` (its low 32 bits) to a register by name."""
        self.bus.write(self.regmap.address(name), int(value) & 0xFFFF_FFFF)

    def _axis(self, n):
        if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n < self.n_axes:
            raise DriverError(f"axis must be an integer in [0, {self.n_axes - 1}], not {n!r}")
        return f"axis{n}."

    # ------------------------------------------------------------------ identity
    def identify(self):
        """Check ``ID`` and ``CONFIG`` against the register map.

        Returns
        -------
        ICInfo

        Raises
        ------
        ICMismatch
            The ID is not :data:`description.regmap.IC_ID`, or a CONFIG field differs from the map.
        """
        ident = self.read("global.ID")
        if ident != IC_ID:
            raise ICMismatch(f"global.ID reads {ident:#010x}, a motion-control IC answers "
                             f"{IC_ID:#010x}: wrong device or a dead bus")
        config = _field_values(self.regmap.register("global.CONFIG"), self.read("global.CONFIG"))
        expected = {"n_axes": self.n_axes, "current_loop": int(self.regmap.current_loop),
                    "has_ik": int(self.has_ik)}
        for name, want in expected.items():
            if config[name] != want:
                raise ICMismatch(f"global.CONFIG.{name} reads {config[name]}, the register "
                                 f"map expects {want}")
        return ICInfo(n_axes=config["n_axes"], current_loop=bool(config["current_loop"]),
                      has_ik=bool(config["has_ik"]), clk_hz=self.read("global.CLK_HZ"))

    # ------------------------------------------------------------------ configuration
    def configure_axis(self, n, kp_pos, kp_spd, ki_spd, kp_cur=None, ki_cur=None,
                       trip_mask=()):
        """Load an axis's loop gains and trip mask.

        Parameters
        ----------
        n : int
            Axis index.
        kp_pos, kp_spd, ki_spd : float
            Register values of the gains, in their registers' format
            (:data:`hdl.loops.GAIN_FORMAT`); each acts as
            ``K * 2**scale_log2`` of its loop (see :class:`hdl.loops.PI`).
        kp_cur, ki_cur : float or None
            Current-loop gains; required when the IC has the current loop, refused
            otherwise.
        trip_mask : iterable of str
            Faults (names of :data:`description.regmap.AXIS_FAULTS` but ``tripped``) that disable
            the axis.

        Raises
        ------
        DriverError
            A gain does not fit its format (the message names it, e.g. ``axis 2 kp_spd``),
            a current gain is missing or not wanted, or a fault name is unknown.
        """
        p = self._axis(n)
        gains = {"KP_POS": kp_pos, "KP_SPD": kp_spd, "KI_SPD": ki_spd}
        current = {"KP_CUR": kp_cur, "KI_CUR": ki_cur}
        if self.regmap.current_loop:
            for reg, value in current.items():
                if value is None:
                    raise DriverError(f"axis {n} {reg.lower()} is required: this IC has "
                                      f"the current loop")
            gains.update(current)
        else:
            for reg, value in current.items():
                if value is not None:
                    raise DriverError(f"axis {n} {reg.lower()} must be None: this IC has "
                                      f"no current loop")
        if isinstance(trip_mask, str):
            trip_mask = (trip_mask,)
        mask = _flag_mask(AXIS_FAULTS[:-1], trip_mask, f"axis {n} trip_mask")
        raw = {}
        for reg, value in gains.items():
            try:
                raw[reg] = self.regmap.register(p + reg).fmt.quantize(f"axis {n} {reg.lower()}",
                                                                      value)
            except ValueError as exc:
                raise DriverError(str(exc)) from None
        for reg, value in raw.items():
            self.write(p + reg, value)
        self.write(p + "TRIP_MASK", mask)

    def configure_axes(self, gains, trip_mask=()):
        """:meth:`configure_axis` for every axis.

        Parameters
        ----------
        gains : sequence of firmware_model.scenarios.AxisGains
            One per axis (objects with ``kp_pos``, ``kp_spd``, ``ki_spd``, ``kp_cur``,
            ``ki_cur``).
        trip_mask : iterable of str
            The same trip mask for every axis.

        Raises
        ------
        DriverError
            Not one gain set per axis, or as :meth:`configure_axis`.
        """
        gains = tuple(gains)
        if len(gains) != self.n_axes:
            raise DriverError(f"gains must hold one set per axis ({self.n_axes}), "
                              f"got {len(gains)}")
        trip_mask = (trip_mask,) if isinstance(trip_mask, str) else tuple(trip_mask)
        for n, g in enumerate(gains):
            self.configure_axis(n, g.kp_pos, g.kp_spd, g.ki_spd, g.kp_cur, g.ki_cur,
                                trip_mask=trip_mask)

    def set_watchdog(self, seconds):
        """Arm the IC's watchdog for ``seconds`` (0 turns it off).

        From then on every axis command the driver writes (``CTRL``, ``POS_CMD``,
        ``SPD_CMD``, ``DUTY_CMD``) restarts it; a firmware that writes none for that long
        finds every axis off and the global ``watchdog`` fault set (see
        :mod:`hdl.watchdog`). The time is rounded to whole clock cycles of ``CLK_HZ``.

        Returns
        -------
        int
            The time written, clock cycles.

        Raises
        ------
        DriverError
            ``seconds`` is not a finite number, or is outside 0 ... (2**24 - 1) cycles of
            the IC's clock; the message gives the range in seconds.
        """
        clk_hz = self.read("global.CLK_HZ")
        fmt = self.regmap.register("global.WDOG_TIME").fmt
        longest = fmt.max_raw / clk_hz
        if isinstance(seconds, bool) or not isinstance(seconds, numbers.Real) \
                or not math.isfinite(seconds) or not 0 <= seconds <= longest:
            raise DriverError(f"watchdog time must be in [0, {longest:.6g}] s "
                              f"(2**24 - 1 cycles at {clk_hz} Hz), not {seconds!r}")
        cycles = round(seconds * clk_hz)
        if seconds > 0 and cycles == 0:
            cycles = 1
        self.write("global.WDOG_TIME", cycles)
        return cycles

    def configure_trips(self, n, *, following_counts=0, following_ticks=1, stall_ticks=0,
                        overcurrent_counts=None):
        """Load axis ``n``'s trip limits (0 turns a trip off).

        Parameters
        ----------
        following_counts : int
            Following-error limit ``FERR_LIMIT``, encoder counts.
        following_ticks : int
            Position-loop ticks in a row over it before the ``following`` fault.
        stall_ticks : int
            Position-loop ticks of saturated duty without an encoder count before the
            ``stall`` fault.
        overcurrent_counts : int or None
            ``|current|`` limit ``OC_LIMIT``, ADC counts; current-loop ICs only (None
            elsewhere).

        Raises
        ------
        DriverError
            A value is not an integer in its register's range (the message names it and
            the range), or an overcurrent limit is given to an IC without the current loop.
        """
        p = self._axis(n)
        values = {"FERR_LIMIT": following_counts, "FERR_TIME": following_ticks,
                  "STALL_TIME": stall_ticks}
        if overcurrent_counts is not None:
            if not self.regmap.current_loop:
                raise DriverError(f"axis {n} overcurrent_counts must be None: this IC has no "
                                  f"current loop")
            values["OC_LIMIT"] = overcurrent_counts
        names = {"FERR_LIMIT": "following_counts", "FERR_TIME": "following_ticks",
                 "STALL_TIME": "stall_ticks", "OC_LIMIT": "overcurrent_counts"}
        for reg, value in values.items():
            fmt = self.regmap.register(p + reg).fmt
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) \
                    or not fmt.min_raw <= value <= fmt.max_raw:
                raise DriverError(f"axis {n} {names[reg]} must be an integer in "
                                  f"[{fmt.min_raw}, {fmt.max_raw}], not {value!r}")
        for reg, value in values.items():
            self.write(p + reg, int(value))

    def configure_feedforward(self, n, source="off", gain=1.0):
        """Choose axis ``n``'s speed feedforward and load its gain.

        Parameters
        ----------
        source : str
            A key of :data:`description.regmap.FF_SOURCES`: ``"off"``; ``"firmware"``, the
            speeds :meth:`write_setpoints` writes with each position command; ``"ic"``, the
            IC's own difference of successive position commands.
        gain : float
            ``FF_GAIN``, in its register's format (1.0: the whole feedforward).

        The source takes effect with the next :meth:`enable` of the axis (it is a field of
        ``CTRL``); the gain at once.

        Raises
        ------
        DriverError
            An unknown source, or a gain outside its format (the message names both).
        """
        p = self._axis(n)
        if source not in FF_SOURCES:
            raise DriverError(f"axis {n} feedforward source must be one of "
                              f"{', '.join(FF_SOURCES)}, not {source!r}")
        try:
            raw = self.regmap.register(p + "FF_GAIN").fmt.quantize(f"axis {n} ff_gain", gain)
        except ValueError as exc:
            raise DriverError(str(exc)) from None
        self.write(p + "FF_GAIN", raw)
        self._ff[n] = FF_SOURCES[source]

    def enable(self, n, mode="position", *, hold=False):
        """Close the loops of axis ``n`` in ``mode`` (a key of :data:`description.regmap.AXIS_MODES`).

        ``hold`` keeps the loop integrators at zero.
        """
        p = self._axis(n)
        if mode not in AXIS_MODES:
            raise DriverError(f"axis {n} mode must be one of {', '.join(AXIS_MODES)}, "
                              f"not {mode!r}")
        self.write(p + "CTRL", self._ctrl_word(enable=1, mode=AXIS_MODES[mode],
                                               hold=int(bool(hold)), ff=self._ff[n]))

    def disable(self, n):
        """Open the loops of axis ``n``: all gates off, loops reset."""
        self.write(self._axis(n) + "CTRL", 0)

    def _ctrl_word(self, **values):
        fields = {name: lsb for name, lsb, _, _ in self.regmap.register("axis0.CTRL").fields}
        word = 0
        for name, value in values.items():
            word |= value << fields[name]
        return word

    # ------------------------------------------------------------------ setpoints
    def _counts(self, n, name, counts):
        fmt = self.regmap.register("axis0.POS_CMD").fmt
        if isinstance(counts, bool) or not isinstance(counts, numbers.Real) \
                or not math.isfinite(counts):
            raise DriverError(f"axis {n} {name} must be a finite number of counts, "
                              f"not {counts!r}")
        raw = math.floor(counts + 0.5)     # Rounding.NEAREST, as everywhere on the IC
        if not fmt.min_raw <= raw <= fmt.max_raw:
            raise DriverError(f"axis {n} {name} = {counts!r} counts is outside {fmt}: "
                              f"allowed range is [{fmt.min_raw}, {fmt.max_raw}]")
        return raw

    def set_position(self, n, counts):
        """Write the position command of axis ``n``, counts (rounded to the nearest)."""
        p = self._axis(n)
        self.write(p + "POS_CMD", self._counts(n, "position command", counts))

    def preset_position(self, n, counts):
        """Preset the encoder position of axis ``n`` (``POS_LOAD``), counts."""
        p = self._axis(n)
        self.write(p + "POS_LOAD", self._counts(n, "position preset", counts))

    def write_setpoints(self, counts_per_axis, feedforward=None, *, torque=None):
        """Write one position command per axis (one position-loop sample of a trajectory).

        ``feedforward``, one speed per axis in counts per speed period, is written to
        ``FF_CMD`` before each axis's ``POS_CMD``, which the IC takes it with (an axis whose
        source is ``"firmware"`` adds it, times ``FF_GAIN``, to its position loop's output).
        ``torque``, one value per axis in the speed loop's output units (duty counts, or
        the current reference's ADC counts with the current loop), is written to ``TRQ_FF``
        likewise, rounded to the nearest (the IC adds it to the speed loop's output in
        position mode). Every value is checked before the first write, so a bad sample
        moves no axis.
        """
        values = list(counts_per_axis)
        if len(values) != self.n_axes:
            raise DriverError(f"write_setpoints needs {self.n_axes} values (one per axis), "
                              f"got {len(values)}")
        raws = [self._counts(n, "position command", c) for n, c in enumerate(values)]
        ff_raws = self._per_axis_raws("feedforward", feedforward, "FF_CMD",
                                      "feedforward (counts/speed period)")
        trq_raws = self._per_axis_raws("torque", torque, "TRQ_FF", "torque feedforward")
        for n, raw in enumerate(raws):
            if ff_raws is not None:
                self.write(f"axis{n}.FF_CMD", ff_raws[n])
            if trq_raws is not None:
                self.write(f"axis{n}.TRQ_FF", trq_raws[n])
            self.write(f"axis{n}.POS_CMD", raw)

    def _per_axis_raws(self, name, values, register, what):
        """One value per axis rounded to ``register``'s format (None for None), or a
        :class:`DriverError` naming the axis and the format."""
        if values is None:
            return None
        values = list(values)
        if len(values) != self.n_axes:
            raise DriverError(f"{name} needs {self.n_axes} values (one per axis), "
                              f"got {len(values)}")
        fmt = self.regmap.register(f"axis0.{register}").fmt
        try:
            return [fmt.quantize(f"axis {n} {what}", v) for n, v in enumerate(values)]
        except ValueError as exc:
            raise DriverError(str(exc)) from None

    # ------------------------------------------------------------------ state
    def read_axis(self, n):
        """Read position, speed, speed reference, duty, faults and status of axis ``n``.

        Returns
        -------
        AxisReadout
        """
        p = self._axis(n)
        status = self.regmap.register(p + "STATUS")
        extra = {}
        if self.regmap.current_loop:
            extra = {"current": self.read(p + "CURRENT"), "current_ref": self.read(p + "CUR_REF")}
        return AxisReadout(
            axis=n,
            position=self.read(p + "POSITION"),
            speed=self.read(p + "SPEED"),
            speed_ref=self.regmap.register(p + "SPEED_REF").fmt.from_raw(
                self.read(p + "SPEED_REF")),
            duty=self.read(p + "DUTY"),
            faults=_flag_names(AXIS_FAULTS, self.read(p + "FAULT")),
            status=tuple(name for name, value in
                         _field_values(status, self.read(p + "STATUS")).items() if value),
            **extra)

    def faults(self):
        """Sticky faults of the IC and of every axis.

        Returns
        -------
        FaultReport
        """
        glob = _flag_names(GLOBAL_FAULTS, self.read("global.FAULT"))
        axes = tuple(_flag_names(AXIS_FAULTS, self.read(f"axis{n}.FAULT"))
                     for n in range(self.n_axes))
        bus_faults = {"bus_unmapped", "bus_readonly"}
        bad = self.read("global.BAD_ADDR") if bus_faults & set(glob) else None
        return FaultReport(global_faults=glob, axes=axes, bad_addr=bad)

    def clear_faults(self, n=None, names=None):
        """Clear sticky faults (write 1 to clear).

        Parameters
        ----------
        n : int or None
            Axis whose faults to clear; None clears the global faults and every axis.
        names : iterable of str or None
            Only these faults; None clears all. With ``n=None`` a name may be global or
            per axis.

        Raises
        ------
        DriverError
            An unknown fault name or axis.
        """
        axes = range(self.n_axes) if n is None else [n]
        if n is not None:
            self._axis(n)
        if names is None:
            axis_mask, global_mask = (1 << len(AXIS_FAULTS)) - 1, (1 << len(GLOBAL_FAULTS)) - 1
        else:
            names = (names,) if isinstance(names, str) else tuple(names)
            axis_names = {name for name, _ in AXIS_FAULTS}
            global_names = {name for name, _ in GLOBAL_FAULTS}
            scope = axis_names | (global_names if n is None else set())
            unknown = [name for name in names if name not in scope]
            if unknown:
                raise DriverError(f"clear_faults: {unknown[0]!r} is not one of "
                                  f"{', '.join(sorted(scope))}")
            axis_mask = _flag_mask(AXIS_FAULTS, [m for m in names if m in axis_names],
                                   "clear_faults")
            global_mask = _flag_mask(GLOBAL_FAULTS, [m for m in names if m in global_names],
                                     "clear_faults")
        if n is None and global_mask:
            self.write("global.FAULT", global_mask)
        if axis_mask:
            for axis in axes:
                self.write(f"axis{axis}.FAULT", axis_mask)

    # ------------------------------------------------------------------ IK
    def _encode_pose(self, pose):
        pose = tuple(pose)
        names = [name.lower() for name in self._ik_inputs]
        if len(pose) != len(names):
            raise DriverError(f"an IK pose of this IC is {', '.join(names)} "
                              f"({len(names)} numbers, mm and deg), got {len(pose)}")
        raw = {}
        for reg, value in zip(self._ik_inputs, pose):
            what = f"pose {reg.lower()}"
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not math.isfinite(value):
                raise DriverError(f"{what} must be a finite number, not {value!r}")
            fmt = self.regmap.register("ik." + reg).fmt
            if fmt == ANGLE_FORMAT:
                # Binary angle: one turn is the whole word, so any angle wraps exactly.
                turn = 1 << fmt.width
                raw[reg] = fmt.from_bits(math.floor(value / 360.0 * turn + 0.5))
            else:
                code, overflow = fmt.to_raw(float(value), Rounding.NEAREST)
                if overflow:
                    raise DriverError(f"{what} = {value!r} mm does not fit {fmt}: allowed "
                                      f"range is [{fmt.min}, {fmt.max}] mm")
                raw[reg] = code
        return pose, raw

    def ik_request(self, pose_mm_deg, elbow=1, *, strict=True):
        """Solve one pose with the IC's IK unit.

        Parameters
        ----------
        pose_mm_deg : sequence of float
            RV-M1: ``x, y, z, pitch, roll``; SCARA: ``x, y, z, yaw`` (mm, deg).
        elbow : {1, -1}
            Sign of the elbow joint (RV-M1 J3, SCARA J2).
        strict : bool
            Raise :class:`UnreachablePoint` on a flagged answer (default); else return it.

        Returns
        -------
        IKResult

        Raises
        ------
        DriverError
            No IK unit, a coordinate that is not a finite number or does not fit its format.
        UnreachablePoint
            With ``strict``: out of reach or a joint outside its range; names the pose.
        IKTimeout
            STATUS did not show ``valid`` within :attr:`ik_polls` reads.
        """
        if not self.has_ik:
            raise DriverError("this IC has no IK unit")
        if elbow not in (1, -1):
            raise DriverError(f"elbow must be +1 or -1, not {elbow!r}")
        pose, raw = self._encode_pose(pose_mm_deg)
        for reg, value in raw.items():
            self.write("ik." + reg, value)
        ctrl = {name: lsb for name, lsb, _, _ in self.regmap.register("ik.CTRL").fields}
        self.write("ik.CTRL", 1 << ctrl["start"] | (0 if elbow == 1 else 1) << ctrl["elbow"])
        status_reg = self.regmap.register("ik.STATUS")
        for _ in range(self.ik_polls):
            status = _field_values(status_reg, self.read("ik.STATUS"))
            if status["valid"] and not status["busy"]:
                break
        else:
            raise IKTimeout(f"IK of pose {pose} gave no valid result in {self.ik_polls} "
                            f"STATUS reads")
        result = IKResult(
            pose=pose, elbow=elbow,
            counts=tuple(self.read(f"ik.COUNTS{i}") for i in range(self._ik_dof)),
            out_of_reach=bool(status["out_of_reach"]),
            joint_limit=tuple(bool(status["joint_limit"] >> i & 1) for i in range(self._ik_dof)),
            cycles=self.read("ik.CYCLES"))
        if strict and not result.ok:
            coords = ", ".join(f"{name.lower()}={v:g}" for name, v in zip(self._ik_inputs, pose))
            raise UnreachablePoint(f"pose ({coords}) (mm, deg) with elbow {elbow:+d}: "
                                   f"{result.describe()}", result)
        return result
