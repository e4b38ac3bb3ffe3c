# amaranth: UnusedElaboratable=no
# (an IC or an axis is also built only to read its parameters: register map, float models)
"""The motion-control IC: N axes sharing one loop timer, the register bus, and the IK unit.

The Nios II (here: :mod:`firmware_model`) reaches everything through the Avalon-MM slave
``bus``; the map is :class:`description.regmap.RegisterMap`, printed in the README.
"""

from amaranth.hdl import Module, Signal, Cat, Const, Mux
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .axis import Axis
from .bus import RegisterBank, avalon_signature
from .ik import IK
from description.regmap import AXIS_FAULTS, AXIS_MODES, GLOBAL_FAULTS, IC_ID, RegisterMap, ik_registers
from .timers import LoopTimer


__all__ = ["MotionIC", "MAX_AXES"]

MAX_AXES = 8


class MotionIC(wiring.Component):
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
    clk_freq : float
        System clock in Hz (50 MHz in seed 003).
    speed_log2 : int
        Speed-loop period is ``2**speed_log2`` cycles (15: 1525.9 Hz at 50 MHz, seed 003).
    pos_ratio : int
        Speed-loop periods per position-loop period (2: 762.9 Hz).
    current_loop : bool
        Give every axis the inner PI current loop (seed 000's cascade).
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
    current : In(12 * n_axes)
        Sampled motor currents, ADC counts, 12 bits per axis (current loop only).
    speed_tick, pos_tick : Out(1)
        The loop strobes, for test equipment and the co-simulation.
    irq : Out(1)
        High while any sticky fault (global or axis) is set.
    """

    def __init__(self, n_axes=None, *, robot=None, clk_freq=50e6, current_loop=False,
                 speed_log2=15, pos_ratio=2, ik_kwargs=None, **axis_kwargs):
        if isinstance(robot, str):
            from description.robot import load_robot
            robot = load_robot(robot)
        if robot is not None:
            if n_axes is not None and n_axes != robot.dof:
                raise ValueError(f"n_axes must be the robot's {robot.dof} joints or None, "
                                 f"not {n_axes!r}")
            n_axes = robot.dof
        elif n_axes is None:
            n_axes = 5
        if not isinstance(n_axes, int) or isinstance(n_axes, bool) or not 1 <= n_axes <= MAX_AXES:
            raise ValueError(f"n_axes must be an integer in [1, {MAX_AXES}], not {n_axes!r}")
        if not clk_freq > 0:
            raise ValueError(f"clk_freq must be > 0 Hz, not {clk_freq!r}")
        self._n_axes = n_axes
        self._clk_freq = clk_freq
        self._current_loop = bool(current_loop)
        self._axis_kwargs = dict(axis_kwargs)
        self._axes = [Axis(clk_freq, current_loop=current_loop, **axis_kwargs)
                      for _ in range(n_axes)]
        self._timer = LoopTimer(clk_freq, speed_log2=speed_log2, pos_ratio=pos_ratio)
        # The position loop's new speed reference must be out before the speed loop samples
        # it, one cycle after the speed tick.
        if self._timer.pos_lead < self._axes[0].pos_loop.latency:
            raise ValueError(f"the loop timer's pos_lead ({self._timer.pos_lead} cycles) must be "
                             f">= the position loop latency ({self._axes[0].pos_loop.latency})")
        self._timing = dict(speed_log2=speed_log2, pos_ratio=pos_ratio)
        self._robot = robot
        self._ik = None
        ik_regs = ()
        if robot is not None:
            self._ik = IK(robot, **(ik_kwargs or {}))
            ik_regs = ik_registers(dof=robot.dof, kinematics=self._ik.plan.kinematics)
        self._regmap = RegisterMap(n_axes=n_axes, current_loop=self._current_loop,
                                   duty_format=self._axes[0].duty_format,
                                   ik_registers=ik_regs)
        ports = {
            "bus": In(avalon_signature(self._regmap.address_width)),
            "enc_a": In(n_axes), "enc_b": In(n_axes), "enc_z": In(n_axes),
            "gates": Out(4 * n_axes),
            "speed_tick": Out(1), "pos_tick": Out(1),
            "irq": Out(1),
        }
        if current_loop:
            ports["current"] = In(12 * n_axes)
        super().__init__(ports)

    @property
    def n_axes(self):
        return self._n_axes

    @property
    def clk_freq(self):
        return self._clk_freq

    @property
    def current_loop(self):
        return self._current_loop

    @property
    def regmap(self):
        """The register map of this configuration."""
        return self._regmap

    @property
    def axes(self):
        return tuple(self._axes)

    @property
    def timer(self):
        return self._timer

    @property
    def parameters(self):
        """What made this IC, for the header of generated Verilog."""
        robot = {"robot": self._robot.name} if self._robot is not None else {}
        return {**robot, "n_axes": self._n_axes, "clk_freq": self._clk_freq,
                "current_loop": self._current_loop, **self._timing, **self._axis_kwargs}

    @property
    def robot(self):
        return self._robot

    @property
    def ik(self):
        """The IK unit, or None for an IC built without a robot."""
        return self._ik

    def without_ik(self):
        """This IC with its IK unit left out, for a co-simulation that runs the unit as a
        model of its own: an elaboratable with the IC's ports and, as port ``ik``, the IK
        unit's ports flipped (``ik__start`` out, ``ik__busy`` in, ...). Connected to
        :attr:`ik` port for port, it is this IC. None for an IC without an IK unit."""
        if self._ik is None:
            return None
        # Elaborating the shell elaborates this IC's parts: the IC itself counts as used.
        self._MustUse__silence = True
        return _WithoutIK(self)

    def elaborate(self, platform):
        return self._elaborate(self, self._ik)

    def _elaborate(self, io, ik):
        """The IC with its ports on ``io`` and ``ik`` as the IK unit: the unit itself (then a
        submodule), or the ports of one outside."""
        m = Module()
        m.submodules.timer = timer = self._timer
        m.d.comb += [io.speed_tick.eq(timer.speed_tick), io.pos_tick.eq(timer.pos_tick)]
        bank = RegisterBank(self._regmap)

        # Global registers.
        g_fault = Signal(len(GLOBAL_FAULTS))
        g_clear = Signal(len(GLOBAL_FAULTS))
        g_unmapped, g_readonly, g_cfg = Signal(), Signal(), Signal()
        bad_addr = Signal(32)
        ticks = Signal(32)
        with m.If(timer.pos_tick):
            m.d.sync += ticks.eq(ticks + 1)
        config = Cat(Const(self._n_axes, 8), Const(int(self._current_loop), 1),
                     Const(int(self._ik is not None), 1))
        bank.read("global.ID", Const(IC_ID, 32))
        bank.read("global.CONFIG", config)
        bank.read("global.CLK_HZ", Const(int(round(self._clk_freq)), 32))
        bank.read("global.TICKS", ticks)
        bank.read("global.FAULT", g_fault)
        bank.read("global.BAD_ADDR", bad_addr)

        def clear_global(m, data):
            m.d.comb += g_clear.eq(data[:len(g_fault)])
        bank.action("global.FAULT", clear_global)
        ik_error = Signal()
        m.d.sync += g_fault.eq((g_fault & ~g_clear) | Cat(g_unmapped, g_readonly, g_cfg | ik_error))

        any_fault = g_fault.any()
        pos_cmds = []
        for n, axis in enumerate(self._axes):
            m.submodules[f"axis{n}"] = axis
            any_fault = any_fault | axis.fault.any()
            pos_cmds.append(self._wire_axis(m, io, bank, n, axis, timer))
        if ik is not None:
            if ik is self._ik:
                m.submodules.ik = ik
            self._wire_ik(m, ik, bank, g_cfg, ik_error, pos_cmds)

        bank.elaborate(m, io.bus, unmapped=g_unmapped, readonly=g_readonly, bad_addr=bad_addr)
        m.d.comb += io.irq.eq(any_fault)
        return m

    def _wire_axis(self, m, io, bank, n, axis, timer):
        p = f"axis{n}."
        cfg = Signal(name=f"axis{n}_cfg_error")
        m.d.comb += [
            axis.a.eq(io.enc_a[n]), axis.b.eq(io.enc_b[n]), axis.z.eq(io.enc_z[n]),
            io.gates[4 * n:4 * n + 4].eq(axis.gates),
            axis.pos_tick.eq(timer.pos_tick), axis.speed_tick.eq(timer.speed_tick),
            axis.cfg_error.eq(cfg),
        ]
        if self._current_loop:
            m.d.comb += axis.current.eq(io.current[12 * n:12 * n + 12])

        # CTRL: stored fields plus the index_clear strobe; mode 3 saturates to duty.
        ctrl = Signal(5, name=f"axis{n}_ctrl")
        mode_max = max(AXIS_MODES.values())

        def write_ctrl(m, data):
            mode = data[2:4]
            too_big = mode > mode_max
            m.d.sync += ctrl.eq(Cat(data[0:2], Mux(too_big, mode_max, mode), data[4]))
            m.d.comb += [axis.index_clear.eq(data[5]), cfg.eq(too_big | data[6:].any())]
        bank.action(p + "CTRL", write_ctrl)
        bank.read(p + "CTRL", ctrl)
        m.d.comb += [axis.enable.eq(ctrl[0]), axis.brake.eq(ctrl[1]), axis.mode.eq(ctrl[2:4]),
                     axis.hold.eq(ctrl[4])]

        stored = {"POS_CMD": axis.pos_cmd, "SPD_CMD": axis.spd_cmd, "DUTY_CMD": axis.duty_cmd,
                  "KP_POS": axis.kp_pos, "KP_SPD": axis.kp_spd, "KI_SPD": axis.ki_spd,
                  "TRIP_MASK": axis.trip_mask}
        if self._current_loop:
            stored.update({"KP_CUR": axis.kp_cur, "KI_CUR": axis.ki_cur})
        storage = {}
        for name, port in stored.items():
            reg = Signal.like(port, name=f"axis{n}_{name.lower()}")
            m.d.comb += port.eq(reg)
            bank.store(p + name, reg, cfg)
            storage[name] = reg

        def clear_faults(m, data):
            m.d.comb += axis.fault_clear.eq(data[:len(AXIS_FAULTS)])
        bank.action(p + "FAULT", clear_faults)
        bank.read(p + "FAULT", axis.fault)

        def load_position(m, data):
            m.d.comb += [axis.load.eq(1), axis.load_value.eq(data.as_signed())]
        bank.action(p + "POS_LOAD", load_position)

        bank.read(p + "STATUS", Cat(axis.running, axis.dir, axis.index_seen, axis.brake))
        for name, value in {"POSITION": axis.position, "SPEED": axis.speed,
                            "SPEED_REF": axis.speed_ref, "DUTY": axis.duty,
                            "INDEX_POS": axis.index_pos,
                            "ILLEGAL_COUNT": axis.illegal_count}.items():
            bank.read(p + name, value)
        if self._current_loop:
            bank.read(p + "CURRENT", axis.cur_sample)
            bank.read(p + "CUR_REF", axis.cur_ref)
        return storage["POS_CMD"]

    def _wire_ik(self, m, ik, bank, cfg, busy_error, pos_cmds):
        dof = self._robot.dof
        ctrl = Signal(2, name="ik_ctrl")          # [0] elbow, [1] apply
        valid = Signal()
        apply_pending = Signal()
        cycles = Signal(32)
        start = Signal()
        request = Signal(2)      # elbow and apply of the write that starts a solution

        def write_ctrl(m, data):
            m.d.sync += ctrl.eq(data[1:3])
            m.d.comb += [start.eq(data[0]), request.eq(data[1:3]), cfg.eq(data[3:].any())]
        bank.action("ik.CTRL", write_ctrl)
        bank.read("ik.CTRL", Cat(Const(0, 1), ctrl))

        inputs = ["X", "Y", "Z"] + (["PITCH", "ROLL"] if hasattr(ik, "pitch") else ["YAW"])
        for name in inputs:
            port = getattr(ik, name.lower())
            reg = Signal.like(port, name=f"ik_{name.lower()}")
            m.d.comb += port.eq(reg)
            bank.store("ik." + name, reg, cfg)
        # The IK samples elbow with start, in the cycle of the write: take it from the data.
        m.d.comb += [ik.start.eq(start & ~ik.busy), ik.elbow.eq(request[0])]

        # A start while busy is not dropped silently: it is a configuration error.
        m.d.comb += busy_error.eq(start & ik.busy)
        with m.If(start & ~ik.busy):
            m.d.sync += [valid.eq(0), cycles.eq(0), apply_pending.eq(request[1])]
        with m.Elif(ik.busy):
            m.d.sync += cycles.eq(cycles + 1)
        with m.If(ik.done):
            m.d.sync += [valid.eq(1), cycles.eq(cycles + 1), apply_pending.eq(0)]
            flagged = ik.out_of_reach | ik.joint_limit.any()
            with m.If(apply_pending & ~flagged):
                m.d.sync += [cmd.eq(ik.counts[i]) for i, cmd in enumerate(pos_cmds)]
        bank.read("ik.STATUS", Cat(ik.busy, valid, ik.out_of_reach, ik.joint_limit))
        bank.read("ik.CYCLES", cycles)
        for i in range(dof):
            bank.read(f"ik.COUNTS{i}", ik.counts[i])
            bank.read(f"ik.JOINT{i}", ik.position[i])


class _WithoutIK(wiring.Component):
    """:meth:`MotionIC.without_ik`: the IC's ports plus ``ik``, the IK unit's flipped."""

    def __init__(self, ic):
        self._ic = ic
        super().__init__({**ic.signature.members, "ik": In(ic.ik.signature)})

    def elaborate(self, platform):
        return self._ic._elaborate(self, self.ik)
