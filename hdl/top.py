"""The motion-control IC: N axes sharing one loop timer, the register bus, and the IK unit.

The Nios II (here: :mod:`firmware_model`) reaches everything through the Avalon-MM slave
``bus``; the map is :class:`description.regmap.RegisterMap`, printed in the README.
"""

from amaranth.hdl import Module, Signal, Const, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.plan import DEFAULT_CLOCK_HZ, MAX_AXES
from description.robot import POSE_NAMES

from .axis import AxisGroup, servo_engine_signature, servo_unit_signature
from .bus import RegisterBank, avalon_signature
from .ik import IKPlan, ik_signature
from .ik_folded import ik_unit
from .qep import qep_bank_signature
from .registers import layout
from description.regmap import (AXIS_FAULTS, AXIS_MODES, FF_SOURCES, GLOBAL_FAULT_FIELDS,
                                GLOBAL_FAULTS, IC_ID)

#: Bit index of each global fault, by name.
GLOBAL_FAULT_BIT = {name: bit for bit, (name, _) in enumerate(GLOBAL_FAULTS)}
from .plans import ICPlan, Planned
from .timers import LoopTimer
from .watchdog import Watchdog


__all__ = ["MotionIC", "MotionICWithoutIK", "MAX_AXES"]


def _ports(plan):
    """The IC's ports for ``plan`` (the IK unit's, when outside, come on top)."""
    n = plan.n_axes
    ports = {
        "bus": In(avalon_signature(plan.regmap.address_width)),
        "enc_a": In(n), "enc_b": In(n), "enc_z": In(n),
        "gates": Out(4 * n),
        "speed_tick": Out(1), "pos_tick": Out(1),
        "irq": Out(1),
    }
    if plan.current_loop:
        ports["current"] = In(plan.axis.adc_bits * n)
    return ports


class _ICLogic(Planned):
    """The IC's logic around its parts, shared by :class:`MotionIC` and
    :class:`MotionICWithoutIK`; the plan's facts (``n_axes``, ``clk_freq``, ``regmap``...)
    read as the IC's own."""

    def _build_parts(self, plan, *, engine_outside=False, controls_outside=False):
        self._plan = plan
        self._servo = AxisGroup(plan.axis, plan.n_axes, shared=plan.servo == "shared",
                                engine_outside=engine_outside,
                                controls_outside=controls_outside)
        self._axes = self._servo.axes
        self._engines = self._servo.engines
        self._timer = LoopTimer(plan=plan.timer)
        self._regmap = plan.regmap

    def _elaborate(self, io, ik):
        """The IC with its ports on ``io`` and ``ik`` as the IK unit: the unit itself (then a
        submodule), or the ports of one outside."""
        m = Module()
        m.submodules.timer = timer = self._timer
        m.d.comb += [io.speed_tick.eq(timer.speed_tick), io.pos_tick.eq(timer.pos_tick)]
        bank = RegisterBank(self._regmap, shared_saturator=self._plan.bus_shared_saturator,
                            read_tree=self._plan.bus_read_tree,
                            write_classes=self._plan.bus_write_classes)

        # Global registers.
        g_fault = Signal(len(GLOBAL_FAULTS))
        g_clear = Signal(len(GLOBAL_FAULTS))
        g_events = Signal(layout(GLOBAL_FAULT_FIELDS))
        g_unmapped, g_readonly, g_cfg = Signal(), Signal(), Signal()
        bad_addr = Signal(32)
        ticks = Signal(32)
        with m.If(timer.pos_tick):
            m.d.sync += ticks.eq(ticks + 1)
        config = layout(self._regmap.register("global.CONFIG")).const({
            "n_axes": self._plan.n_axes, "current_loop": int(self._plan.current_loop),
            "has_ik": int(self._plan.has_ik)})
        bank.read("global.ID", Const(IC_ID, 32))
        bank.read("global.CONFIG", config.as_value())
        bank.read("global.CLK_HZ", Const(int(round(self._plan.clk_freq)), 32))
        bank.read("global.TICKS", ticks)
        bank.read("global.FAULT", g_fault)
        bank.read("global.BAD_ADDR", bad_addr)

        # Watchdog: restarted by command writes (every axis's, below) and by a clear of its
        # fault; expired, it sets the fault, which holds every axis off until cleared.
        m.submodules.watchdog = watchdog = Watchdog()
        wdog_time = Signal(watchdog.time.shape(), name="wdog_time")
        bank.store("global.WDOG_TIME", wdog_time, g_cfg, mirror=True)
        pets = [Signal(name="wdog_time_written")]
        bank.on_write("global.WDOG_TIME", pets[0])
        bit = GLOBAL_FAULT_BIT["watchdog"]
        # The restart that clears the fault is not met by the expiry it ends (a set would
        # win over the clear in that cycle).
        m.d.comb += [watchdog.time.eq(wdog_time),
                     g_events.watchdog.eq(watchdog.expired & ~watchdog.restart)]

        def clear_global(m, data):
            m.d.comb += g_clear.eq(data[:len(g_fault)])
        bank.action("global.FAULT", clear_global)
        ik_error = Signal()
        m.d.comb += [g_events.bus_unmapped.eq(g_unmapped), g_events.bus_readonly.eq(g_readonly),
                     g_events.cfg.eq(g_cfg | ik_error)]
        m.d.sync += g_fault.eq((g_fault & ~g_clear) | g_events.as_value())

        any_fault = g_fault.any()
        pos_cmds = []
        m.submodules.servo = self._servo
        for n, axis in enumerate(self._axes):
            any_fault = any_fault | axis.fault.any()
            pos_cmds.append(self._wire_axis(m, io, bank, n, axis, timer, pets,
                                            watchdog_off=g_fault[bit]))
        restart = g_clear[bit]
        for pet in pets:
            restart = restart | pet
        m.d.comb += watchdog.restart.eq(restart)
        if ik is not None:
            if ik is self._ik:
                m.submodules.ik = ik
            self._wire_ik(m, ik, bank, g_cfg, ik_error, pos_cmds)

        bank.elaborate(m, io.bus, unmapped=g_unmapped, readonly=g_readonly, bad_addr=bad_addr)
        m.d.comb += io.irq.eq(any_fault)
        return m

    def _wire_axis(self, m, io, bank, n, axis, timer, pets, *, watchdog_off):
        p = f"axis{n}."
        cfg = Signal(name=f"axis{n}_cfg_error")
        m.d.comb += [
            axis.a.eq(io.enc_a[n]), axis.b.eq(io.enc_b[n]), axis.z.eq(io.enc_z[n]),
            io.gates[4 * n:4 * n + 4].eq(axis.gates),
            axis.pos_tick.eq(timer.pos_tick), axis.speed_tick.eq(timer.speed_tick),
            axis.cfg_error.eq(cfg),
        ]
        if self._plan.current_loop:
            w = self._plan.axis.adc_bits
            m.d.comb += axis.current.eq(io.current[w * n:w * (n + 1)])

        # CTRL: stored fields plus the index_clear strobe; mode 3 saturates to duty.
        ctrl_reg = self._regmap.register(p + "CTRL")
        written = layout(ctrl_reg)
        ctrl = Signal(layout(ctrl_reg, without=["index_clear"]), name=f"axis{n}_ctrl")
        mode_max = max(AXIS_MODES.values())

        ff_max = max(FF_SOURCES.values())

        def write_ctrl(m, data):
            w = written(data[:written.size])
            too_big = w.mode > mode_max
            ff_too_big = w.ff > ff_max
            m.d.sync += [ctrl.enable.eq(w.enable), ctrl.brake.eq(w.brake),
                         ctrl.mode.eq(Mux(too_big, mode_max, w.mode)), ctrl.hold.eq(w.hold),
                         ctrl.ff.eq(Mux(ff_too_big, ff_max, w.ff))]
            m.d.comb += [axis.index_clear.eq(w.index_clear),
                         cfg.eq(too_big | ff_too_big | data[written.size:].any())]
        bank.action(p + "CTRL", write_ctrl)
        bank.read(p + "CTRL", ctrl.as_value())
        m.d.comb += [axis.enable.eq(ctrl.enable & ~watchdog_off),
                     axis.brake.eq(ctrl.brake),
                     axis.mode.eq(ctrl.mode), axis.hold.eq(ctrl.hold),
                     axis.ff_source.eq(ctrl.ff)]

        # The registers the servo keeps in memories of every axis's (the serial build's
        # gains and trip limits): only the bus writes them, so they read from its memory.
        files = self._servo.files
        for port, file in files.items():
            bank.store_in(p + port.upper(), file, n, cfg)
        ports = ("pos_cmd", "spd_cmd", "duty_cmd", "kp_pos", "kp_spd", "ki_spd", "trip_mask") + (
            ("kp_cur", "ki_cur") if self._plan.current_loop else ())
        stored = {name.upper(): getattr(axis, name) for name in ports if name not in files}
        storage = {}
        for name, port in stored.items():
            reg = Signal.like(port, name=f"axis{n}_{name.lower()}")
            m.d.comb += port.eq(reg)
            # With an IK unit POS_CMD is also written by its apply, so it is read from its
            # register; the others (and POS_CMD without IK) only the bus writes, so they
            # read from its memory.
            bank.store(p + name, reg, cfg, mirror=name != "POS_CMD" or not self._plan.has_ik)
            storage[name] = reg

        # Speed feedforward: FF_CMD is taken by the axis with the next POS_CMD write, so
        # the pair the firmware writes is consistent at the tick (an IK apply of POS_CMD
        # leaves it as it is).
        ff_shape = axis.ff_cmd.shape()
        ff_written = Signal(ff_shape, name=f"axis{n}_ff_cmd")
        bank.store(p + "FF_CMD", ff_written, cfg, mirror=True)
        ff_taken = Signal(ff_shape, name=f"axis{n}_ff_cmd_taken")
        pos_written = Signal(name=f"axis{n}_pos_cmd_taken")
        bank.on_write(p + "POS_CMD", pos_written)
        with m.If(pos_written):
            m.d.sync += ff_taken.eq(ff_written)
        m.d.comb += axis.ff_cmd.eq(ff_taken)
        # Torque feedforward: taken with the same POS_CMD write.
        trq_shape = axis.trq_ff.shape()
        trq_written = Signal(trq_shape, name=f"axis{n}_trq_ff")
        bank.store(p + "TRQ_FF", trq_written, cfg, mirror=True)
        trq_taken = Signal(trq_shape, name=f"axis{n}_trq_ff_taken")
        with m.If(pos_written):
            m.d.sync += trq_taken.eq(trq_written)
        m.d.comb += axis.trq_ff.eq(trq_taken)

        # Trip limits and the feedforward gain: only the bus writes them, so they read from
        # its memory.
        limits = {name.upper(): getattr(axis, name)
                  for name in ("ferr_limit", "ferr_time", "stall_time", "ff_gain")
                  if name not in files}
        if self._plan.current_loop:
            limits["OC_LIMIT"] = axis.oc_limit
        for name, port in limits.items():
            reg = Signal.like(port, name=f"axis{n}_{name.lower()}")
            m.d.comb += port.eq(reg)
            bank.store(p + name, reg, cfg, mirror=True)
        # Command writes restart the watchdog.
        for name in ("CTRL", "POS_CMD", "SPD_CMD", "DUTY_CMD"):
            pet = Signal(name=f"axis{n}_{name.lower()}_written")
            bank.on_write(p + name, pet)
            pets.append(pet)

        def clear_faults(m, data):
            m.d.comb += axis.fault_clear.eq(data[:len(AXIS_FAULTS)])
        bank.action(p + "FAULT", clear_faults)
        bank.read(p + "FAULT", axis.fault)

        def load_position(m, data):
            m.d.comb += [axis.load.eq(1), axis.load_value.eq(data.as_signed())]
        bank.action(p + "POS_LOAD", load_position)

        status = Signal(layout(self._regmap.register(p + "STATUS")), name=f"axis{n}_status")
        m.d.comb += [status.running.eq(axis.running), status.dir.eq(axis.dir),
                     status.index_seen.eq(axis.index_seen), status.braking.eq(axis.brake)]
        bank.read(p + "STATUS", status.as_value())
        for name, value in {"POSITION": axis.position, "SPEED": axis.speed,
                            "SPEED_REF": axis.speed_ref, "DUTY": axis.duty,
                            "INDEX_POS": axis.index_pos,
                            "ILLEGAL_COUNT": axis.illegal_count}.items():
            bank.read(p + name, value)
        if self._plan.current_loop:
            bank.read(p + "CURRENT", axis.cur_sample)
            bank.read(p + "CUR_REF", axis.cur_ref)
        return storage["POS_CMD"]

    def _wire_ik(self, m, ik, bank, cfg, busy_error, pos_cmds):
        dof = self._plan.robot.dof
        ctrl_reg = self._regmap.register("ik.CTRL")
        written = layout(ctrl_reg)
        kept = layout(ctrl_reg, without=["start"])      # start is a strobe: reads 0
        ctrl = Signal(kept, name="ik_ctrl")
        valid = Signal()
        apply_pending = Signal()
        cycles = Signal(32)
        start = Signal()
        request = Signal(kept)   # elbow and apply of the write that starts a solution

        def write_ctrl(m, data):
            w = written(data[:written.size])
            m.d.sync += [ctrl.elbow.eq(w.elbow), ctrl.apply.eq(w.apply)]
            m.d.comb += [start.eq(w.start), request.elbow.eq(w.elbow),
                         request.apply.eq(w.apply), cfg.eq(data[written.size:].any())]
        bank.action("ik.CTRL", write_ctrl)
        bank.read("ik.CTRL", ctrl.as_value())

        inputs = [name.upper() for name in POSE_NAMES[self._plan.robot.kinematics]]
        for name in inputs:
            port = getattr(ik, name.lower())
            reg = Signal.like(port, name=f"ik_{name.lower()}")
            m.d.comb += port.eq(reg)
            bank.store("ik." + name, reg, cfg, mirror=True)
        # The IK samples elbow with start, in the cycle of the write: take it from the data.
        # Above 50 MHz both are registered once more beside the unit (the plan's
        # ik_start_register), and the IC reads busy from that register on.
        busy = Signal()
        accept = Signal()
        m.d.comb += accept.eq(start & ~busy)
        if self._plan.ik_start_register:
            launch = Signal()
            launch_elbow = Signal()
            m.d.sync += [launch.eq(accept), launch_elbow.eq(request.elbow)]
            m.d.comb += [busy.eq(ik.busy | launch), ik.start.eq(launch),
                         ik.elbow.eq(launch_elbow)]
        else:
            m.d.comb += [busy.eq(ik.busy), ik.start.eq(accept), ik.elbow.eq(request.elbow)]

        # A start while busy is not dropped silently: it is a configuration error.
        m.d.comb += busy_error.eq(start & busy)
        with m.If(accept):
            m.d.sync += [valid.eq(0), cycles.eq(0), apply_pending.eq(request.apply)]
        with m.Elif(busy):
            m.d.sync += cycles.eq(cycles + 1)
        with m.If(ik.done):
            m.d.sync += [valid.eq(1), cycles.eq(cycles + 1), apply_pending.eq(0)]
            flagged = ik.out_of_reach | ik.joint_limit.any()
            with m.If(apply_pending & ~flagged):
                m.d.sync += [cmd.eq(ik.counts[i]) for i, cmd in enumerate(pos_cmds)]
        status = Signal(layout(self._regmap.register("ik.STATUS")), name="ik_status")
        m.d.comb += [status.busy.eq(busy), status.valid.eq(valid),
                     status.out_of_reach.eq(ik.out_of_reach), status.joint_limit.eq(ik.joint_limit)]
        bank.read("ik.STATUS", status.as_value(), unit=True)
        bank.read("ik.CYCLES", cycles)
        for i in range(dof):
            bank.read(f"ik.COUNTS{i}", ik.counts[i], unit=True)
            bank.read(f"ik.JOINT{i}", ik.position[i], unit=True)




class MotionIC(_ICLogic, wiring.Component):
    """The whole IC.

    Parameters
    ----------
    n_axes : int or None
        Number of axes, 1 to 8; with a ``robot``, its joint count (5 for the RV-M1, 4 for a
        SCARA). Without either, 5.
    robot : description.robot.Robot or str or None
        The robot whose IK unit the IC carries (its constants come from the description).
        None builds the servo axes alone.
    ik_kwargs : dict
        Precision and unrolling parameters of :class:`hdl.ik.IK`.
    ik_variant : {"pipelined", "folded"}
        The IK unit: :class:`hdl.ik.IK` or :class:`hdl.ik_folded.FoldedIK` (same ports and
        outputs, longer latency, less area).
    clk_freq : float
        System clock in Hz (50 MHz in seed 003).
    speed_log2 : int or None
        Speed-loop period is ``2**speed_log2`` cycles; None: the clock's (15 at 50 MHz,
        16 at 100 MHz: 1525.9 Hz, seed 003).
    pos_ratio : int
        Speed-loop periods per position-loop period (2: 762.9 Hz).
    current_loop : bool
        Give every axis the inner PI current loop (seed 000's cascade).
    servo : str
        ``"shared"`` (default: one loop datapath per loop type for all axes) or
        ``"per_axis"``; see :meth:`description.plan.ICPlan.build`.
    axis_kwargs
        Further parameters of every :class:`hdl.axis.Axis` (``pwm_freq``, ``dead_time``,
        ``qep_filter``, ``*_scale_log2``, ``current_limit``...).

    Members
    -------
    bus : In(avalon_signature(address_width))
        Register interface, Avalon-MM slave.
    enc_a, enc_b, enc_z : In(n_axes)
        Encoder inputs, one bit per axis.
    gates : Out(4 * n_axes)
        H-bridge gates, four per axis ([4n] a_hi, [4n+1] a_lo, [4n+2] b_hi, [4n+3] b_lo).
    current : In(ADC_BITS * n_axes)
        Sampled motor currents, ADC counts, :data:`description.formats.ADC_BITS` (12) bits
        per axis (current loop only).
    speed_tick, pos_tick : Out(1)
        The loop strobes, for test equipment and the co-simulation.
    irq : Out(1)
        High while any sticky fault (global or axis) is set.
    """

    def __init__(self, n_axes=None, *, robot=None, clk_freq=DEFAULT_CLOCK_HZ, current_loop=False,
                 speed_log2=None, pos_ratio=2, ik_kwargs=None, servo="shared",
                 ik_variant="pipelined", plan=None,
                 **axis_kwargs):
        if plan is None:
            plan = ICPlan.build(n_axes, robot=robot, clk_freq=clk_freq,
                                current_loop=current_loop, speed_log2=speed_log2,
                                pos_ratio=pos_ratio, ik_kwargs=ik_kwargs, servo=servo,
                                ik_variant=ik_variant, **axis_kwargs)
        elif not isinstance(plan, ICPlan):
            raise TypeError(f"plan must be an ICPlan, not {plan!r}")
        self._build_parts(plan)
        self._ik = (ik_unit(plan.robot, plan.ik_variant, **plan.ik_options) if plan.has_ik
                    else None)
        super().__init__(_ports(plan))


    @property
    def axes(self):
        return tuple(self._axes)

    @property
    def timer(self):
        return self._timer

    @property
    def loop_engines(self):
        """The shared loop datapaths by loop (``pos``, ``spd``, ``cur``); empty for the
        per-axis servo."""
        return dict(self._engines)

    @property
    def ik(self):
        """The IK unit, or None for an IC built without a robot."""
        return self._ik

    def elaborate(self, platform):
        return self._elaborate(self, self._ik)


class MotionICWithoutIK(_ICLogic, wiring.Component):
    """The IC of ``plan`` with its IK unit left out, for a co-simulation that runs the unit as
    a model of its own: the IC's ports and, as port ``ik``, the IK unit's ports flipped
    (``ik__start`` out, ``ik__busy`` in, ...). Connected port for port to
    ``IK(plan.robot, **plan.ik_options)``, it is ``MotionIC(plan=plan)``.

    With ``engine_outside`` the shared servo's datapaths are left out as well, and port
    ``engine`` has the ports of their :class:`hdl.axis.ServoEngine` flipped: connected port
    for port to ``ServoEngine(plan.axis, plan.n_axes)`` too, it is ``MotionIC(plan=plan)``.
    With ``qep_outside`` the axes' QEPs are left out likewise, and port ``qep`` has the ports
    of their :class:`hdl.qep.QEPBank` flipped (``qep__ch0__a`` out, ``qep__ch0__position``
    in...): connected to ``QEPBank(plan.axis.qep, plan.n_axes)``. With ``controls_outside``
    (and ``engine_outside``) port ``engine`` has instead the ports of a
    :class:`hdl.axis.ServoUnit` flipped, the datapaths with all of the axes' logic but
    their QEPs and PWM channels: connected to ``ServoUnit(plan.axis, plan.n_axes)``.

    Parameters
    ----------
    plan : ICPlan
        A plan with a robot (an IK unit), and with the shared servo for ``engine_outside``.
    engine_outside : bool
        Leave the servo engine out too.
    qep_outside : bool
        Leave the QEPs out too.
    controls_outside : bool
        With ``engine_outside``: leave the axes' logic out with the engine.
    """

    def __init__(self, plan, *, engine_outside=False, qep_outside=False,
                 controls_outside=False):
        if not isinstance(plan, ICPlan) or not plan.has_ik:
            raise ValueError(f"plan must be an ICPlan with an IK unit, not {plan!r}")
        if engine_outside and plan.servo != "shared":
            raise ValueError(f"engine_outside needs the shared servo, not servo="
                             f"{plan.servo!r}")
        if controls_outside and not engine_outside:
            raise ValueError("controls_outside needs engine_outside")
        self._build_parts(plan, engine_outside=engine_outside,
                          controls_outside=controls_outside)
        self._ik = None
        ik_plan = IKPlan(plan.robot, **plan.ik_options)
        ports = {**_ports(plan), "ik": In(ik_signature(ik_plan))}
        if controls_outside:
            ports["engine"] = In(servo_unit_signature(plan.axis, plan.n_axes))
        elif engine_outside:
            ports["engine"] = In(servo_engine_signature(plan.axis, plan.n_axes))
        if qep_outside:
            ports["qep"] = In(qep_bank_signature(plan.axis.qep, plan.n_axes))
        super().__init__(ports)
        if engine_outside:
            self._servo.engine_io = wiring.flipped(self.engine)
        if qep_outside:
            for k, axis in enumerate(self._axes):
                axis.qep_io = getattr(self.qep, f"ch{k}")

    def elaborate(self, platform):
        return self._elaborate(self, self.ik)
