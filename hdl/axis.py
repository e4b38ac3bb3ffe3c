"""One servo axis: QEP decoder -> speed estimator -> P position loop -> PI speed loop
(-> PI current loop) -> PWM with dead band, with the axis's sticky fault register.

The cascade follows seed 003 (P position loop at 762 Hz, PI speed loop at 1525 Hz, speed as
count difference per speed period, 18 kHz PWM with 1.28 us dead band); the optional inner PI
current loop follows seed 000 and runs once per PWM period on a current sample taken at the
carrier bottom, where the ripple of a centred PWM crosses its mean.

Units and formats (see :mod:`description.regmap`): positions in encoder counts (Q31.0); the speed
reference in counts per speed period with 8 fraction bits (Q15.8); the speed estimate in
whole counts per speed period; the duty in PWM carrier counts (+/- ``duty_max``); currents in
ADC counts (Q11.0). Loop gains are UQ4.12 registers with a fixed per-loop power-of-two scaling
(``*_scale_log2``; see :class:`hdl.loops.PI`).
"""

from amaranth.hdl import Cat, Const, Elaboratable, Module, Mux, Signal, Value, signed
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from description.plan import DEFAULT_CLOCK_HZ

from .loops import PI, GAIN_FORMAT, SharedLoops, loop_signature, pick
from .feedforward import (FeedforwardTerms, TorqueSums, feedforward_signature, source_value,
                          torque_signature)
from .pwm import PWM, Carrier, CarrierSignature, PWMChannel, _above, duty_beyond
from .qep import QEP, qep_signature
from description.formats import FERR_LIMIT_FORMAT, OC_LIMIT_FORMAT, TRIP_TIME_FORMAT
from description.regmap import (AXIS_FAULT_FIELDS, AXIS_FAULTS, AXIS_MODES, CURRENT_FORMAT,
                                FF_SOURCES, POSITION_FORMAT, SPEED_REF_FORMAT)
from .plans import AxisPlan, Planned, plan_of
from .registers import StoreFile, layout
from .speed import SpeedEstimates, SpeedEstimator, speed_signature


__all__ = ["Axis", "AxisGroup", "ServoEngine", "ServoUnit", "StickyFaults", "SharedTrips",
           "FAULT_BIT", "pwm_io_signature", "servo_engine_signature", "servo_unit_signature",
           "trip_signature"]


#: Bit index of each axis fault, by name.
FAULT_BIT = {name: bit for bit, (name, _) in enumerate(AXIS_FAULTS)}


def filed_ports(plan):
    """The storage registers an axis of the shared servo's serial build does not hold, as
    ``{port name: shape}`` (the port the axis would have; the register is its name upper
    case): only the bus writes them and only a serial datapath reads them, one axis at a
    time, so :class:`AxisGroup` keeps each in a :class:`hdl.registers.StoreFile` of every
    axis's beside that datapath. Empty for the other builds."""
    if not plan.pos_loop.serial:
        return {}
    gains = ("kp_pos", "kp_spd", "ki_spd", "ff_gain") + (
        ("kp_cur", "ki_cur") if plan.current_loop else ())
    return {**{name: GAIN_FORMAT.shape for name in gains},
            "ferr_limit": FERR_LIMIT_FORMAT.shape, "ferr_time": TRIP_TIME_FORMAT.shape,
            "stall_time": TRIP_TIME_FORMAT.shape}


class Axis(Planned, wiring.Component):
    """One axis of the motion-control IC.

    Parameters
    ----------
    clk_freq, pwm_freq, dead_time, qep_filter, speed_width, pos_scale_log2, spd_scale_log2, \
cur_scale_log2, current_loop, current_limit
        As for :class:`description.plan.AxisPlan`, which they build.
    plan : AxisPlan or None
        The whole configuration at once (what :class:`hdl.top.MotionIC` passes); the
        parameters above are then not used. Every sub-block is built from its part of it.
    shared : bool
        Leave out what the IC's axes share: the loops' datapaths, the feedforward's
        datapaths and the PWM carrier. The axis then drives one port per loop (``pos_link``,
        ``spd_link``, ``cur_link``, each :func:`hdl.loops.loop_signature` flipped) that the
        IC connects to the :class:`hdl.loops.SharedLoops` serving all its axes, one for its
        speed feedforward (``ff_link``, :func:`hdl.feedforward.feedforward_signature`
        flipped) to the :class:`hdl.feedforward.FeedforwardTerms` of all its axes and one
        for its torque feedforward (``trq_link``, :func:`hdl.feedforward.torque_signature`
        flipped) to their :class:`hdl.feedforward.TorqueSums`; with serial loops
        (:attr:`description.plan.LoopPlan.serial`) one for its trips (``trip_link``,
        :func:`trip_signature` flipped) to the axes' :class:`SharedTrips`; it takes its
        carrier on the
        port ``carrier`` (:class:`hdl.pwm.CarrierSignature` flipped) from the one
        :class:`hdl.pwm.Carrier`; its PWM is a :class:`hdl.pwm.PWMChannel`. False (the
        default) gives the axis a :class:`hdl.loops.PI` per loop, a
        :class:`hdl.feedforward.FeedforwardTerms` and a :class:`hdl.feedforward.TorqueSums`
        of its own and a whole :class:`hdl.pwm.PWM`.

    Members
    -------
    a, b, z : In(1)
        Encoder inputs (asynchronous).
    gates : Out(4)
        H-bridge gates, [0] a_hi, [1] a_lo, [2] b_hi, [3] b_lo.
    current : In(signed(12))
        Motor current in ADC counts (current loop only; sampled at the carrier bottom).
    pos_tick, speed_tick : In(1)
        Loop strobes from the IC's :class:`hdl.timers.LoopTimer`.
    enable, brake, hold : In(1)
    mode : In(2)
        :data:`description.regmap.AXIS_MODES`.
    pos_cmd, spd_cmd, duty_cmd : In
        Commands for the position, speed and duty modes.
    ff_source : In(2)
        :data:`description.regmap.FF_SOURCES`: the speed feedforward added to the position
        loop's output (position mode).
    ff_cmd : In(SPEED_REF_FORMAT)
        The firmware's feedforward, counts per speed period (``ff_source`` firmware).
    ff_gain : In(UQ4.12)
        Feedforward gain; 1.0 adds the whole feedforward.
    trq_ff : In(duty format, or CURRENT_FORMAT with the current loop)
        Torque feedforward (position mode): an offset added to the speed loop's output, in
        its units (duty counts; the current reference in ADC counts with the current loop),
        the sum clipped to the loop's output limit (see :meth:`_torque_feedforward`).
    kp_pos, kp_spd, ki_spd, kp_cur, ki_cur : In(UQ4.12)
        Not in the shared servo's serial build, nor ``ff_gain``, ``ferr_limit``,
        ``ferr_time`` and ``stall_time`` (:func:`filed_ports`): there they are words of
        memories beside the datapaths that read them (:class:`AxisGroup` ``files``).
    load, load_value, index_clear : In
        Encoder preset and index-latch clear.
    trip_mask : In(len(AXIS_FAULTS) - 1)
        Faults that disable the axis.
    fault_clear : In(len(AXIS_FAULTS))
        One-cycle write-1-to-clear strobe of the sticky faults.
    cfg_error : In(1)
        A write to this axis was saturated (raised by the bus).
    fault : Out(len(AXIS_FAULTS))
        Sticky faults.
    running : Out(1)
        Enabled and not tripped.
    position, speed, speed_ref, duty, index_pos, index_seen, illegal_count, dir : Out
        Status.
    cur_sample, cur_ref : Out(signed(12))
        Current-loop status (current loop only).
    """

    def __init__(self, clk_freq=DEFAULT_CLOCK_HZ, *, pwm_freq=18e3, dead_time=64, qep_filter=4,
                 speed_width=16, pos_scale_log2=-7, spd_scale_log2=5, cur_scale_log2=0,
                 current_loop=False, current_limit=1800, plan=None, shared=False):
        self._plan = plan = plan_of(
            AxisPlan, plan, clk_freq, pwm_freq=pwm_freq, dead_time=dead_time,
            qep_filter=qep_filter, speed_width=speed_width, pos_scale_log2=pos_scale_log2,
            spd_scale_log2=spd_scale_log2, cur_scale_log2=cur_scale_log2,
            current_loop=current_loop, current_limit=current_limit)
        speed_width, current_loop = plan.speed_width, plan.current_loop
        if plan.serial_loops and not shared:
            raise ValueError("an AxisPlan with serial_loops is for an axis of the shared "
                             "servo (shared=True): its loops' latencies are the serial "
                             "datapaths' (hdl.loops.SharedLoops)")
        self._pwm = PWMChannel(plan=plan.pwm) if shared else PWM(plan=plan.pwm)
        self._qep = QEP(plan=plan.qep)
        self._shared = shared = bool(shared)
        # The speed estimate: the axis's own, or (the shared servo's serial build) one
        # subtractor for all axes outside (SpeedEstimates).
        if plan.speed_estimator.shared and not shared:
            raise ValueError("an AxisPlan with a shared speed estimate is for an axis of the "
                             "shared servo (shared=True)")
        self._speed = None if shared and plan.speed_estimator.shared else \
            SpeedEstimator(plan=plan.speed_estimator)
        # The feedforward's datapaths: the axis's own, or (shared) outside.
        self._ff = None if shared else FeedforwardTerms(plan=plan, n=1)
        self._trq = None if shared else TorqueSums(plan=plan, n=1)
        if shared:
            # The loops' facts (shift, limits, latency) still read as the axis's own.
            self._pos_loop, self._spd_loop = plan.pos_loop, plan.spd_loop
            self._cur_loop = plan.cur_loop if current_loop else None
        else:
            self._pos_loop = PI(plan=plan.pos_loop)
            self._spd_loop = PI(plan=plan.spd_loop)
            self._cur_loop = PI(plan=plan.cur_loop) if current_loop else None
        nf = len(AXIS_FAULTS)
        ports = {
            "a": In(1), "b": In(1), "z": In(1),
            "gates": Out(4),
            "pos_tick": In(1), "speed_tick": In(1),
            "enable": In(1), "brake": In(1), "hold": In(1), "mode": In(2),
            "pos_cmd": In(POSITION_FORMAT.shape),
            "spd_cmd": In(SPEED_REF_FORMAT.shape),
            "duty_cmd": In(self.duty_format.shape),
            "ff_source": In(2), "ff_cmd": In(SPEED_REF_FORMAT.shape),
            "ff_gain": In(GAIN_FORMAT.shape),
            "trq_ff": In(CURRENT_FORMAT.shape if current_loop else self.duty_format.shape),
            "kp_pos": In(GAIN_FORMAT.shape), "kp_spd": In(GAIN_FORMAT.shape),
            "ki_spd": In(GAIN_FORMAT.shape),
            "load": In(1), "load_value": In(POSITION_FORMAT.shape), "index_clear": In(1),
            "trip_mask": In(nf - 1), "fault_clear": In(nf), "cfg_error": In(1),
            "ferr_limit": In(FERR_LIMIT_FORMAT.shape), "ferr_time": In(TRIP_TIME_FORMAT.shape),
            "stall_time": In(TRIP_TIME_FORMAT.shape),
            "fault": Out(nf), "running": Out(1),
            "position": Out(POSITION_FORMAT.shape),
            "speed": Out(signed(speed_width)),
            "speed_ref": Out(SPEED_REF_FORMAT.shape),
            "duty": Out(self.duty_format.shape),
            "index_pos": Out(POSITION_FORMAT.shape), "index_seen": Out(1),
            "illegal_count": Out(16), "dir": Out(1),
        }
        if current_loop:
            ports.update({
                "current": In(CURRENT_FORMAT.shape),
                "kp_cur": In(GAIN_FORMAT.shape), "ki_cur": In(GAIN_FORMAT.shape),
                "oc_limit": In(OC_LIMIT_FORMAT.shape),
                "cur_sample": Out(CURRENT_FORMAT.shape), "cur_ref": Out(CURRENT_FORMAT.shape),
            })
        #: Whether the registers of :func:`filed_ports` are kept outside the axis.
        filed = filed_ports(plan)
        self._filed = bool(filed)
        for name in filed:
            del ports[name]
        if shared:
            ports["carrier"] = In(CarrierSignature(plan.pwm))
            ports["pos_link"] = In(loop_signature(plan.pos_loop))
            ports["spd_link"] = In(loop_signature(plan.spd_loop))
            ports["ff_link"] = In(feedforward_signature(plan))
            ports["trq_link"] = In(torque_signature(plan))
            if plan.pos_loop.serial:
                ports["trip_link"] = In(trip_signature())
            if plan.speed_estimator.shared:
                ports["speed_link"] = In(speed_signature(plan.speed_estimator))
            if current_loop:
                ports["cur_link"] = In(loop_signature(plan.cur_loop))
        super().__init__(ports)
        self._qep_io = None
        self._pwm_io = None

    @property
    def qep_io(self):
        """None (the QEP is inside the axis), or the ports of a QEP outside as the axis
        meets them: an interface of :func:`hdl.qep.qep_signature`, flipped (``a`` out,
        ``position`` in...), which the owner sets before elaboration
        (``MotionICWithoutIK(plan, qep_outside=True)``, whose QEPs a
        :class:`hdl.qep.QEPBank` outside runs)."""
        return self._qep_io

    @qep_io.setter
    def qep_io(self, io):
        self._qep_io = io
        self._qep._MustUse__silence = io is not None    # then never elaborated

    @property
    def pwm_io(self):
        """None (the PWM channel is inside the axis), or the ports of a channel outside as
        the axis meets them: an interface of :func:`pwm_io_signature`, flipped (``duty``,
        ``en`` and ``brake`` out, ``duty_clip`` in), which the owner sets before elaboration
        (:class:`ServoUnit`, whose axes' channels the IC outside it runs). Only for an axis
        of the shared servo; of its ``carrier`` the axis then reads only ``sync``, and its
        ``gates`` stay 0."""
        return self._pwm_io

    @pwm_io.setter
    def pwm_io(self, io):
        if not self._shared:
            raise ValueError("pwm_io is for an axis of the shared servo (shared=True)")
        self._pwm_io = io
        self._pwm._MustUse__silence = io is not None    # then never elaborated here

    @property
    def shared(self):
        """Whether the loops' datapaths and the carrier are outside the axis (see
        ``shared``)."""
        return self._shared

    # Derived facts, read by the bus, the firmware model and the tests.
    @property
    def pwm(self):
        return self._pwm

    @property
    def qep(self):
        return self._qep

    @property
    def speed_estimator(self):
        """The axis's :class:`hdl.speed.SpeedEstimator`, or (the speed estimated outside,
        :class:`hdl.speed.SpeedEstimates`) its plan, which reads the same
        (``speed_format``, ``latency``)."""
        return self._speed if self._speed is not None else self._plan.speed_estimator


    @property
    def pos_loop(self):
        return self._pos_loop

    @property
    def spd_loop(self):
        return self._spd_loop

    @property
    def cur_loop(self):
        return self._cur_loop

    def elaborate(self, platform):
        m = Module()
        if self._qep_io is None:
            m.submodules.qep = qep = self._qep
        else:
            qep = self._qep_io
        if self._speed is None:
            speed = self.speed_link
        else:
            m.submodules.speed = speed = self._speed
        if self._shared:
            pos_loop, spd_loop = self.pos_link, self.spd_link
        else:
            m.submodules.pos_loop = pos_loop = self._pos_loop
            m.submodules.spd_loop = spd_loop = self._spd_loop
        if self._pwm_io is not None:
            pwm = self._pwm_io
            carrier_sync = self.carrier.sync
        elif self._shared:
            m.submodules.pwm = pwm = self._pwm
            wiring.connect(m, wiring.flipped(self.carrier), pwm.carrier)
            carrier_sync = self.carrier.sync
        else:
            m.submodules.pwm = pwm = self._pwm
            carrier_sync = pwm.sync

        fault = Signal(len(AXIS_FAULTS))
        tripped = Signal()
        running = Signal()
        m.d.comb += [
            running.eq(self.enable & ~tripped),
            self.running.eq(running),
            self.fault.eq(fault),
        ]

        # Encoder and speed estimate.
        m.d.comb += [
            qep.a.eq(self.a), qep.b.eq(self.b), qep.z.eq(self.z),
            qep.load.eq(self.load), qep.load_value.eq(self.load_value),
            qep.index_clear.eq(self.index_clear),
            speed.position.eq(qep.position),
            *([] if self._speed is None else [speed.strobe.eq(self.speed_tick)]),
            self.position.eq(qep.position), self.index_pos.eq(qep.index_pos),
            self.index_seen.eq(qep.index_seen), self.illegal_count.eq(qep.illegal_count),
            self.dir.eq(qep.dir), self.speed.eq(speed.speed),
        ]

        mode = self.mode
        closed = running & ~self.brake
        loops_reset = ~closed | self.hold
        in_position = mode == AXIS_MODES["position"]
        in_speed = mode == AXIS_MODES["speed"]
        in_duty = mode == AXIS_MODES["duty"]

        # Position loop (+ speed feedforward) -> speed reference.
        speed_ref = Signal(SPEED_REF_FORMAT.shape)
        pos_reset = loops_reset | ~in_position
        m.d.comb += [
            pos_loop.setpoint.eq(self.pos_cmd), pos_loop.feedback.eq(qep.position),
            *([] if self._filed else [pos_loop.kp.eq(self.kp_pos)]),
            pos_loop.strobe.eq(self.pos_tick), pos_loop.reset.eq(pos_reset),
        ]
        position_ref, ff_event = self._feedforward(m, pos_loop, pos_reset)
        with m.If(in_speed):
            m.d.comb += speed_ref.eq(self.spd_cmd)
        with m.Else():
            m.d.comb += speed_ref.eq(position_ref)
        m.d.comb += self.speed_ref.eq(speed_ref)

        # Speed loop, evaluated when a fresh speed estimate is out.
        m.d.comb += [
            spd_loop.setpoint.eq(speed_ref),
            spd_loop.feedback.eq(speed.speed << SPEED_REF_FORMAT.frac_bits),
            *([] if self._filed else [spd_loop.kp.eq(self.kp_spd), spd_loop.ki.eq(self.ki_spd)]),
            spd_loop.strobe.eq(speed.valid),
            spd_loop.reset.eq(loops_reset | in_duty),
        ]

        events = Signal(layout(AXIS_FAULT_FIELDS))
        spd_out, trq_event = self._torque_feedforward(
            m, spd_loop, in_position=in_position, reset=loops_reset | in_duty)
        duty_loop = spd_out
        if self._plan.current_loop:
            if self._shared:
                cur_loop = self.cur_link
            else:
                m.submodules.cur_loop = cur_loop = self._cur_loop
            cur_sample = Signal(CURRENT_FORMAT.shape)
            take = Signal()
            m.d.sync += take.eq(carrier_sync)
            with m.If(carrier_sync):
                m.d.sync += cur_sample.eq(self.current)
            m.d.comb += [
                cur_loop.setpoint.eq(spd_out), cur_loop.feedback.eq(cur_sample),
                *([] if self._filed else [cur_loop.kp.eq(self.kp_cur),
                                          cur_loop.ki.eq(self.ki_cur)]),
                cur_loop.strobe.eq(take), cur_loop.reset.eq(loops_reset | in_duty),
                self.cur_sample.eq(cur_sample), self.cur_ref.eq(spd_out),
            ]
            duty_loop = cur_loop.out
            m.d.comb += [events.cur_sat.eq(cur_loop.valid & cur_loop.sat),
                         events.cur_windup.eq(cur_loop.valid & cur_loop.windup)]
            # Overcurrent: the sample's magnitude over the limit, checked once per sample
            # and registered like the other trips' decisions.
            overcurrent = Signal(name="overcurrent_event")
            m.d.sync += overcurrent.eq(
                take & (self.oc_limit != 0) & _over(cur_sample, self.oc_limit))
            m.d.comb += events.overcurrent.eq(overcurrent)

        duty = Signal(self.duty_format.shape)
        pwm_duty = duty
        if self._plan.pipelined:
            # A register between the mode's selection and the PWM's saturation and
            # comparators (the 100 MHz build): the PWM latches, at the carrier's last cycle,
            # the duty of the cycle before it, which moves nothing but a duty that changes
            # in that very cycle into the next period (the loops answer once per tick).
            pwm_duty = Signal(self.duty_format.shape, name="pwm_duty")
            m.d.sync += pwm_duty.eq(duty)
        m.d.comb += [
            duty.eq(Mux(in_duty, self.duty_cmd, duty_loop)),
            pwm.duty.eq(pwm_duty), pwm.en.eq(running), pwm.brake.eq(self.brake),
            self.gates.eq(pwm.gates), self.duty.eq(Mux(closed, duty, 0)),
        ]

        # Sticky faults: set wins over a clear in the same cycle, so no event is lost.
        # (``tripped`` is no event: it is set below from the trip mask.)
        m.d.comb += [
            events.pos_sat.eq(pos_loop.valid & pos_loop.sat),
            events.spd_sat.eq(spd_loop.valid & spd_loop.sat),
            events.spd_windup.eq(spd_loop.valid & spd_loop.windup),
            events.duty_clip.eq(pwm.duty_clip & running),
            events.qep_illegal.eq(qep.illegal),
            events.qep_overflow.eq(qep.overflow),
            events.spd_overflow.eq(speed.overflow),
            events.cfg.eq(self.cfg_error),
            events.ff_sat.eq(ff_event | trq_event),
        ]
        self._trips(m, events, closed=closed, in_position=in_position, qep=qep, duty=duty,
                    speed=speed.speed)

        m.submodules.faults = faults = StickyFaults()
        m.d.comb += [
            faults.events.eq(events.as_value()[:-1]),
            faults.clear.eq(self.fault_clear),
            faults.trip_mask.eq(self.trip_mask),
            fault.eq(faults.fault),
            tripped.eq(faults.fault[FAULT_BIT["tripped"]]),
        ]
        return m

    def _torque_feedforward(self, m, spd_loop, *, in_position, reset):
        """The speed loop's output with the torque feedforward: ``clip(out + offset)`` to the
        loop's output limit, where ``offset`` is ``trq_ff`` in position mode (0 in the other
        modes), taken in the cycle the loop's output takes a new value, the sum registered:
        it changes once per evaluation, a cycle after the output does (a reset clears it
        with the output); in the :attr:`~AxisPlan.pipelined` build three cycles after (the
        sum, its clip and the axis's register): :attr:`~AxisPlan.spd_out_latency`. The adder and
        the clip are the :class:`hdl.feedforward.TorqueSums` the axes share (or the axis's
        own). A clipped sum raises the ``ff_sat`` event with the result. Returns the sum and
        the event.
        """
        link = self.trq_link if self._shared else self._trq.ch[0]
        m.d.comb += link.offset.eq(Mux(in_position, self.trq_ff, 0))
        if not self._shared:
            m.submodules.trq = self._trq
            m.d.comb += [self._trq.index.eq(0), self._trq.loop_out.eq(spd_loop.out)]
        out = Signal(signed(len(spd_loop.out)), name="spd_out")
        event = Signal(name="trq_ff_sat_event")
        ready = spd_loop.valid & ~reset
        # The sum is out of its datapath this many cycles after the loop's output.
        delays = []
        for k in range(self._plan.spd_out_latency - self._plan.spd_loop.latency - 1):
            delayed = Signal(name=f"trq_ff_total_valid_{k}")
            m.d.sync += delayed.eq(ready)
            delays.append(delayed)
            ready = delayed
        m.d.sync += event.eq(ready & link.over)
        with m.If(ready):
            m.d.sync += out.eq(link.total)
        with m.If(reset):
            m.d.sync += [out.eq(0), event.eq(0), *(d.eq(0) for d in delays)]
        return out, event

    def _feedforward(self, m, pos_loop, pos_reset):
        """The speed reference of position mode: ``clip(out + term)``, registered one cycle
        after the position loop's output, with ``term = clip(round(FF_GAIN * src))`` formed
        from the source sampled at the position tick (:data:`FF_SOURCES`; with the serial
        loops of the shared servo, at the axis's take, as the loop samples its setpoint:
        only the kind of source is the tick's):

        * ``firmware``: ``src = ff_cmd`` (counts per speed period, Q15.8);
        * ``ic``: ``src = (pos_cmd - previous pos_cmd) << ff_delta_shift``, the command's
          difference since the last tick of a closed position loop as a speed (0 at the
          first tick after the loop closes, so that no stale command makes a jump);
        * ``off``: ``src = 0``, and the speed reference is the loop's output.

        Both clips are to the speed-reference format; either raises the ``ff_sat`` event
        with the result. Returns the speed reference and the event.
        """
        plan = self._plan
        fmt = SPEED_REF_FORMAT
        tick = self.pos_tick
        source = self.ff_source
        live = Signal(name="ff_live")           # the last tick's loop was closed
        on = Signal(name="ff_on")
        # What the source is formed from, as it is at the tick, held until the next: the
        # feedforward's datapath (:class:`hdl.feedforward.FeedforwardTerms`, shared by the
        # axes or the axis's own) takes it when it takes the axis, forms the source and the
        # term, and has their sum with the position loop's output when that output is out.
        # Its ``command`` is the command of the last tick, ``before`` the one of the tick
        # before; the difference counts only if the loop was closed at that tick.
        link = self.ff_link if self._shared else self._ff.ch[0]
        kind = Mux((source == FF_SOURCES["ic"]) & ~live, FF_SOURCES["off"], source)
        with m.If(tick):
            m.d.sync += [
                on.eq(source != FF_SOURCES["off"]),
                live.eq(~pos_reset),
            ]
            if not plan.pos_loop.serial:
                m.d.sync += link.gain.eq(self.ff_gain)
        if plan.pipelined:
            # The 100 MHz build forms the source here, at the tick, from the command of the
            # tick before (``feedforward_signature``).
            previous = Signal(POSITION_FORMAT.shape, name="ff_previous_cmd")
            with m.If(tick):
                m.d.sync += [previous.eq(self.pos_cmd),
                             link.source.eq(source_value(plan, self.pos_cmd, previous,
                                                         self.ff_cmd, kind))]
        elif plan.pos_loop.serial:
            # The serial build: the shared datapath samples the command (the loop's
            # setpoint), ff_cmd and the gain (a memory's) at the axis's take; only the kind
            # is the tick's.
            m.d.comb += link.ff_cmd.eq(self.ff_cmd)
            with m.If(tick):
                m.d.sync += link.kind.eq(kind)
        else:
            with m.If(tick):
                m.d.sync += [link.command.eq(self.pos_cmd), link.before.eq(link.command),
                             link.ff_cmd.eq(self.ff_cmd), link.kind.eq(kind)]
        with m.If(pos_reset):
            m.d.sync += live.eq(0)
        if not self._shared:
            m.submodules.ff = self._ff
            m.d.comb += [self._ff.index.eq(0), self._ff.loop_out.eq(pos_loop.out)]

        # The sum with the loop's new output, out of the term's datapath in the cycle that
        # output appears (pipelined: a cycle later, the sum registered there), registered.
        ref = Signal(fmt.shape, name="position_speed_ref")
        event = Signal(name="ff_sat_event")
        m.d.sync += event.eq(0)
        if plan.pipelined:
            ready = Signal(name="ff_total_valid")
            m.d.sync += ready.eq(pos_loop.valid & ~pos_reset)
        else:
            ready = pos_loop.valid
        with m.If(ready):
            m.d.sync += [ref.eq(link.total),
                         event.eq((on & link.term_over) | link.total_over)]
        with m.If(pos_reset):
            m.d.sync += [ref.eq(0), event.eq(0)]
        return ref, event

    def _trips(self, m, events, *, closed, in_position, qep, duty, speed):
        """Following-error and stall trips, judged on the position-loop tick (the event one
        cycle after it).

        Following error: in position mode with the loops closed, ``|POS_CMD - POSITION|``
        (as it was two cycles before the tick: registered twice) over ``ferr_limit`` on
        ``max(ferr_time, 1)`` ticks in a row raises ``following``. Stall: with the loops
        closed (running, no brake), a duty at ``+/-duty_max`` while the speed estimate is at
        most one count per speed period, on ``stall_time`` ticks in a row, raises ``stall``
        (a locked rotor; or an encoder that lost a channel or its signal while the loop
        drives the motor flat out: the edges of one channel alone count up and down in
        turn). A limit or time of 0 turns its trip off. The counts hold at 255 and restart
        at 0 whenever the condition is gone at a tick.

        On the shared servo's serial datapaths (the 50 MHz build) both are judged once for
        all axes (:class:`SharedTrips`), in the cycle two after the position loops' datapath
        takes the axis, ``5 k`` cycles after the tick on axis ``k``
        (:meth:`description.plan.ICPlan.loop_offset`): the following error on the difference
        that datapath forms at the take, the stall on the condition as it was at the tick
        (registered here); the times are those of the judging cycle. The events follow a
        cycle later.
        """
        tick = self.pos_tick
        width = TRIP_TIME_FORMAT.shape.width
        # Stall: the duty at a limit and the measured speed at most one count per speed
        # period, which a locked rotor gives and so does an encoder with one channel lost
        # (the other's edges alone count up and down in turn).
        # Both as one comparison of a ones' complement magnitude with a constant, a chain of
        # gates (`hdl.pwm._above`): |d| >= duty_max is |d| > duty_max - 1, and |v| <= 1 is
        # not |v| > 1.
        flat_out = _above(_ones_magnitude(duty), 2 * (self._plan.pwm.duty_max - 1))
        still = ~_above(_ones_magnitude(speed), 2)
        if self._filed:
            # The shared servo at 50 MHz: one unit judges both trips of every axis, in turn
            # (SharedTrips), with the limit and the times from memories of every axis's;
            # the stall's condition is the tick's.
            link = self.trip_link
            stalled_at_tick = Signal(name="stalled_at_tick")
            with m.If(tick):
                m.d.sync += stalled_at_tick.eq(closed & flat_out & still)
            m.d.comb += [link.armed.eq(closed & in_position), link.stalled.eq(stalled_at_tick),
                         events.following.eq(link.following), events.stall.eq(link.stall)]
            return
        stalled = closed & (self.stall_time != 0) & flat_out & still
        # Following error, the difference and its comparison each registered so that
        # neither lengthens a path: the tick judges the difference of two cycles before.
        error = Signal(signed(POSITION_FORMAT.shape.width + 1), name="following_error")
        error_over = Signal(name="following_error_over")
        m.d.sync += [error.eq(self.pos_cmd - qep.position),
                     error_over.eq((self.ferr_limit != 0) & _over(error, self.ferr_limit))]
        ferr_run = Signal(width, name="ferr_run")
        ferr_over = closed & in_position & error_over
        ferr_next = Mux(ferr_run.all(), ferr_run, ferr_run + 1)
        with m.If(tick):
            m.d.sync += ferr_run.eq(Mux(ferr_over, ferr_next, 0))
        # The decision is registered: the fault follows one cycle after the judgement, and
        # neither the count's comparison nor the trip's OR lengthens the other's path.
        following = Signal(name="following_event")
        m.d.sync += following.eq(tick & ferr_over
                                 & self._reached(m, ferr_next, self.ferr_time, "ferr"))
        m.d.comb += events.following.eq(following)

        stall_run = Signal(width, name="stall_run")
        stall_next = Mux(stall_run.all(), stall_run, stall_run + 1)
        with m.If(tick):
            m.d.sync += stall_run.eq(Mux(stalled, stall_next, 0))
        stall = Signal(name="stall_event")
        m.d.sync += stall.eq(tick & stalled & self._reached(m, stall_next, self.stall_time,
                                                            "stall"))
        m.d.comb += events.stall.eq(stall)

    def _reached(self, m, count_next, time, name):
        """``count_next >= time``, a trip count's next value against its time. In the
        :attr:`~AxisPlan.pipelined` build the comparison is registered, so that the count's
        increment and the comparison are not one path into the event: the count changes
        only on a tick, so the cycle before a tick compares the same count (and a time
        written in the very cycle before a tick counts from the next tick on)."""
        reached = count_next >= time
        if not self._plan.pipelined:
            return reached
        registered = Signal(name=f"{name}_reached")
        m.d.sync += registered.eq(reached)
        return registered


def _ones_magnitude(value):
    """``2x + sign`` of a signed ``value``, with ``x`` its ones' complement magnitude
    (``|v|`` for ``v >= 0``, ``|v| - 1`` below): ``|v| > c`` is ``2x + sign > 2c``."""
    sign = value[-1]
    return Cat(sign, value[:-1] ^ sign.replicate(len(value) - 1))


def _over(value, limit):
    """``|value| > limit`` for a signed ``value`` and an unsigned ``limit``, as one
    comparator (:func:`_ones_magnitude`) as wide as the limit, and for a value wider than
    the limit whether any of the magnitude's bits above the limit's is set."""
    magnitude, limit = _ones_magnitude(value), Value.cast(limit)
    width = len(limit) + 1
    low = magnitude[:width] > Cat(Const(0, 1), limit)
    if len(magnitude) <= width:
        return low
    return magnitude[width:].any() | low


def trip_signature():
    """The ports of one axis's trips, as :class:`SharedTrips` offers them (the axis of the
    shared servo's serial build drives it flipped). In: ``armed``, the axis's loops closed
    in position mode (read when the axis is judged); ``stalled``, the stall's condition as
    it was at the last position tick (``STALL_TIME`` aside). Out: the ``following`` and
    ``stall`` events, a pulse each, three cycles after the position loops' datapath took
    the axis. The limit and the times are :class:`SharedTrips`'s own inputs."""
    return wiring.Signature({"armed": In(1), "stalled": In(1),
                             "following": Out(1), "stall": Out(1)})


class SharedTrips(wiring.Component):
    """The following-error and stall trips of ``n`` axes, judged by one unit: the
    comparison ``|error| > limit`` of the axis the position loops' serial datapath takes
    (:class:`hdl.loops.SharedLoops` ``error``, ``error_valid`` and ``index``), registered;
    then, in the next cycle (the axis's judgement, once per position tick), both trips'
    counts of that axis, each with one incrementer and one comparison with its time for
    all axes, and the events, registered. The rules are :meth:`Axis._trips`'s.

    Members
    -------
    ch : array of ``n`` :func:`trip_signature` ports
    error, error_valid, index : In
        From the position loops' :class:`hdl.loops.SharedLoops` (serial plan).
    limit, ferr_time, stall_time : In
        ``FERR_LIMIT``, ``FERR_TIME`` and ``STALL_TIME`` of the axis ``index`` named in the
        cycle before, as they were then (each a :class:`hdl.registers.StoreFile` read at
        ``index``): the limit is read in the cycle after the take, with the error, as it
        was in the take's cycle; the times in the judging cycle, as they were in the cycle
        before it. A ``STALL_TIME`` of 0 turns the axis's stall trip off there.
    """

    def __init__(self, n, error_width):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ValueError(f"n must be an integer in [1, 64], not {n!r}")
        self._n = n
        super().__init__({"ch": Out(trip_signature()).array(n),
                          "error": In(signed(error_width)), "error_valid": In(1),
                          "index": In(range(n)), "limit": In(FERR_LIMIT_FORMAT.shape),
                          "ferr_time": In(TRIP_TIME_FORMAT.shape),
                          "stall_time": In(TRIP_TIME_FORMAT.shape)})

    def elaborate(self, platform):
        m = Module()
        n = self._n
        ch = self.ch

        limit = self.limit
        over = Signal(name="ferr_over")
        judged = Signal(range(n), name="trip_index")
        judge = Signal(name="trip_judge")
        m.d.sync += [over.eq((limit != 0) & _over(self.error, limit)),
                     judged.eq(self.index), judge.eq(self.error_valid)]

        # The judgement of axis `judged`: each trip's count, held at its maximum, counts on
        # while its condition holds and restarts at 0 when it is gone.
        width = TRIP_TIME_FORMAT.shape.width
        event_index = Signal(range(n), name="trip_event_index")
        m.d.sync += event_index.eq(judged)
        events = {}
        for name, condition, time in (
                ("following", pick([c.armed for c in ch], judged) & over, self.ferr_time),
                ("stall", pick([c.stalled for c in ch], judged) & (self.stall_time != 0),
                 self.stall_time)):
            runs = [Signal(width, name=f"{name}_run{k}") for k in range(n)]
            run = pick(runs, judged)
            run_next = Mux(run.all(), run, run + 1)
            for k, r in enumerate(runs):
                with m.If(judge & (judged == k)):
                    m.d.sync += r.eq(Mux(condition, run_next, 0))
            events[name] = Signal(name=f"{name}_event")
            m.d.sync += events[name].eq(judge & condition & (run_next >= time))
        for k, c in enumerate(ch):
            mine = event_index == k
            m.d.comb += [c.following.eq(events["following"] & mine),
                         c.stall.eq(events["stall"] & mine)]
        return m


class StickyFaults(wiring.Component):
    """The sticky fault register of an axis (``FAULT``, write 1 to clear) and its trip.

    Every bit but ``tripped`` (the last) is set by its event and stays set until a clear
    strobe of its bit; an event wins over a clear in the same cycle, so no event is lost.
    ``tripped`` is set when a bit of ``TRIP_MASK`` is set or being set, and stays set (the
    axis disabled) until it is cleared with the bits that tripped it.

    Members
    -------
    events : In(len(AXIS_FAULTS) - 1)
        Fault events of this cycle, in the bit order of ``AXIS_FAULTS`` (``tripped`` aside).
    clear : In(len(AXIS_FAULTS))
        One-cycle write-1-to-clear strobe.
    trip_mask : In(len(AXIS_FAULTS) - 1)
        Faults that trip the axis.
    fault : Out(len(AXIS_FAULTS))
        The sticky bits; each follows its event or clear by one cycle.
    """

    events: In(len(AXIS_FAULTS) - 1)
    clear: In(len(AXIS_FAULTS))
    trip_mask: In(len(AXIS_FAULTS) - 1)
    fault: Out(len(AXIS_FAULTS))

    def elaborate(self, platform):
        m = Module()
        kept = Signal(len(AXIS_FAULTS))
        m.d.comb += kept.eq((self.fault & ~self.clear) | self.events)
        trip_now = (kept[:-1] & self.trip_mask).any()
        m.d.sync += self.fault.eq(kept | (trip_now << FAULT_BIT["tripped"]))
        return m


def _shared_loops(plan):
    """The shared servo's loop datapaths' plans, by name (``pos``, ``spd``, ``cur``)."""
    loops = {"pos": plan.pos_loop, "spd": plan.spd_loop}
    if plan.current_loop:
        loops["cur"] = plan.cur_loop
    return loops


def servo_engine_signature(plan, n):
    """The ports of the :class:`ServoEngine` of ``n`` axes of ``plan`` (an AxisPlan), as the
    engine has them: axis ``k``'s channel of each datapath, as the datapath's ``ch[k]``
    (``pos_ch<k>``, ``spd_ch<k>``, ``cur_ch<k>``, ``ff_ch<k>``, ``trq_ch<k>``, and in the
    serial build ``trip_ch<k>`` and ``speed_ch<k>``), the speed estimates' ``speed_strobe``, and for each
    register of :func:`filed_ports` the read of its file: ``<name>_read_en`` and
    ``<name>_read_index`` out, the word read, ``<name>``, in."""
    channels = {f"{name}_ch": loop_signature(loop)
                for name, loop in _shared_loops(plan).items()}
    channels["ff_ch"] = feedforward_signature(plan)
    channels["trq_ch"] = torque_signature(plan)
    if plan.pos_loop.serial:
        channels["trip_ch"] = trip_signature()
    if plan.speed_estimator.shared:
        channels["speed_ch"] = speed_signature(plan.speed_estimator)
    # One member per axis (`pos_ch0`...), not an array: a flipped interface (the IC's port
    # for an engine outside) does not reach into arrays.
    ports = {f"{name}{k}": Out(signature) for name, signature in channels.items()
             for k in range(n)}
    if plan.speed_estimator.shared:
        ports["speed_strobe"] = In(1)
    ports.update(_file_read_ports(plan, n))
    return wiring.Signature(ports)


def _file_read_ports(plan, n):
    """For each register of :func:`filed_ports`, the read of its file: ``<name>_read_en``
    and ``<name>_read_index`` out, the word read, ``<name>``, in."""
    ports = {}
    for name, shape in filed_ports(plan).items():
        ports.update({f"{name}_read_en": Out(1), f"{name}_read_index": Out(range(n)),
                      name: In(shape)})
    return ports


def _servo_units(plan, n):
    """The shared servo's datapaths for ``n`` axes of ``plan``: ``engines`` (the loops',
    by name), ``feedforward``, ``torque``, ``trips`` and ``speeds`` (None when the build
    has none)."""
    return {
        "engines": {name: SharedLoops(plan=loop, n=n)
                    for name, loop in _shared_loops(plan).items()},
        "feedforward": FeedforwardTerms(plan=plan, n=n),
        "torque": TorqueSums(plan=plan, n=n),
        "trips": SharedTrips(n, plan.pos_loop.error_width) if plan.pos_loop.serial else None,
        "speeds": (SpeedEstimates(plan=plan.speed_estimator, n=n)
                   if plan.speed_estimator.shared else None),
    }


def _wire_servo_units(m, plan, units, channel, speed_strobe, files):
    """Add the shared servo's ``units`` (:func:`_servo_units`) to ``m`` and wire them:
    among themselves, every unit's channel ``k`` to ``channel(kind, k)`` (kind ``pos``,
    ``spd``, ``cur``, ``ff``, ``trq``, ``trip`` or ``speed``), the speed estimates' strobe
    to ``speed_strobe``, and the reads of the registers of :func:`filed_ports`:
    ``files[name]`` is (the :class:`hdl.registers.StoreFile`, to add too, or None; the
    read index; the read enable; the word read)."""
    engines = units["engines"]
    for name, engine in engines.items():
        m.submodules[f"{name}_loops"] = engine
        for k, ch in enumerate(engine.ch):
            wiring.connect(m, channel(name, k), ch)
    pos, spd = engines["pos"], engines["spd"]
    m.submodules.ff_terms = ff = units["feedforward"]
    m.d.comb += [ff.index.eq(pos.index), ff.loop_out.eq(pos.result)]
    if plan.pos_loop.serial:
        m.d.comb += [ff.take.eq(pos.take), ff.command.eq(pos.setpoint)]
    for k, ch in enumerate(ff.ch):
        wiring.connect(m, channel("ff", k), ch)
    m.submodules.trq_sums = trq = units["torque"]
    m.d.comb += [trq.index.eq(spd.result_index), trq.loop_out.eq(spd.result)]
    for k, ch in enumerate(trq.ch):
        wiring.connect(m, channel("trq", k), ch)
    trips = units["trips"]
    if files:
        # Each read at the index its datapath takes, in the cycle it takes the axis: the
        # gains and the trip limit there to be used in the cycle after (with the error),
        # the trips' times in that cycle, for the judgement in the next (SharedTrips).
        readers = {"kp_pos": (pos, pos.take, pos.kp), "kp_spd": (spd, spd.take, spd.kp),
                   "ki_spd": (spd, spd.take, spd.ki),
                   "ff_gain": (pos, pos.take, ff.gain),
                   "ferr_limit": (pos, pos.take, trips.limit),
                   "ferr_time": (pos, pos.error_valid, trips.ferr_time),
                   "stall_time": (pos, pos.error_valid, trips.stall_time)}
        if "cur" in engines:
            cur = engines["cur"]
            readers.update(kp_cur=(cur, cur.take, cur.kp), ki_cur=(cur, cur.take, cur.ki))
        for name, (file, read_index, read_en, data) in files.items():
            engine, when, port = readers[name]
            if file is not None:
                m.submodules[f"{name}_file"] = file
            m.d.comb += [read_index.eq(engine.index), read_en.eq(when), port.eq(data)]
    if trips is not None:
        m.submodules.trips = trips
        m.d.comb += [trips.error.eq(pos.error), trips.error_valid.eq(pos.error_valid),
                     trips.index.eq(pos.index)]
        for k, ch in enumerate(trips.ch):
            wiring.connect(m, channel("trip", k), ch)
    speeds = units["speeds"]
    if speeds is not None:
        m.submodules.speeds = speeds
        m.d.comb += speeds.strobe.eq(speed_strobe)
        for k, ch in enumerate(speeds.ch):
            wiring.connect(m, channel("speed", k), ch)


#: The ports of an axis that pass straight to or from its QEP and its PWM channel: the IC
#: outside a :class:`ServoUnit` joins its QEPs and channels to them itself.
_PASSED_PORTS = ("a", "b", "z", "gates", "load", "load_value", "index_clear", "position",
                 "index_pos", "index_seen", "illegal_count", "dir")
#: The ports of an axis of the shared servo that meet the carrier and the shared datapaths.
_LINK_PORTS = ("carrier", "pos_link", "spd_link", "cur_link", "ff_link", "trq_link",
               "trip_link", "speed_link")


def pwm_io_signature(plan):
    """The ports of a :class:`hdl.pwm.PWMChannel` of ``plan`` (a PWMPlan) but its carrier:
    what an axis meets at :attr:`Axis.pwm_io` (flipped)."""
    return wiring.Signature({"duty": In(signed(plan.duty_width)), "en": In(1), "brake": In(1),
                             "gates": Out(4), "duty_clip": Out(1)})


def _axis_members(plan):
    """The members of an :class:`Axis` of the shared servo of ``plan``, by name."""
    axis = Axis(plan=plan, shared=True)
    axis._MustUse__silence = True
    axis.pwm._MustUse__silence = True
    axis.qep._MustUse__silence = True
    return dict(axis.signature.members.items())


def servo_unit_signature(plan, n):
    """The ports of the :class:`ServoUnit` of ``n`` axes of ``plan`` (an AxisPlan): for axis
    ``k``, ``axis<k>``, the axis's own ports but those of its QEP, its PWM channel, the
    carrier and the datapaths (with the axis's flows: ``enable`` in, ``duty`` out...);
    ``qep<k>``, what the axis reads of its QEP (``position`` in...); ``pwm<k>``, what it
    gives its channel and reads of it (``duty`` out, ``duty_clip`` in), and
    :func:`hdl.pwm.duty_beyond` of that duty (``duty_beyond`` out, for a channel of
    ``beyond_in``); with the current loop, ``carrier_sync`` in; and the reads of the files
    as for :func:`servo_engine_signature`."""
    members = _axis_members(plan)
    own = wiring.Signature({name: member for name, member in members.items()
                            if name not in _PASSED_PORTS + _LINK_PORTS})
    qep_out = wiring.Signature({name: member for name, member in
                                qep_signature(plan.qep).members.items() if member.flow == Out})
    pwm = pwm_io_signature(plan.pwm)
    pwm_in = wiring.Signature({**{name: member for name, member in pwm.members.items()
                                  if name != "gates"}, "duty_beyond": In(1)})
    ports = {}
    for k in range(n):
        ports.update({f"axis{k}": Out(own), f"qep{k}": In(qep_out), f"pwm{k}": In(pwm_in)})
    if plan.current_loop:
        ports["carrier_sync"] = In(1)
    ports.update(_file_read_ports(plan, n))
    return wiring.Signature(ports)


def _check_axes(plan, n):
    """Refuse what a group of ``n`` axes of ``plan`` cannot be built from."""
    if not isinstance(plan, AxisPlan):
        raise TypeError(f"plan must be an AxisPlan, not {plan!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, not {n!r}")


def _file_reads(component):
    """The reads of the files of :func:`filed_ports` on the ports of ``component`` (a
    :class:`ServoEngine` or :class:`ServoUnit`), as :func:`_wire_servo_units` takes them:
    no file of its own, the read index, the read enable, the word read."""
    return {name: (None, getattr(component, f"{name}_read_index"),
                   getattr(component, f"{name}_read_en"), getattr(component, name))
            for name in filed_ports(component.plan)}


class _SharedDatapaths(wiring.Component):
    """What :class:`ServoEngine` and :class:`ServoUnit` share: the plan, the datapaths
    (:func:`_servo_units`) and their wiring to the channels and the files' read ports."""

    def __init__(self, plan, n, signature_of):
        _check_axes(plan, n)
        self.plan = plan
        self.units = _servo_units(plan, n)
        super().__init__(signature_of(plan, n))

    def _wire_datapaths(self, m, channel, speed_strobe):
        """The datapaths in ``m``, each axis's channel of a kind ``channel(kind, k)``."""
        _wire_servo_units(m, self.plan, self.units, channel, speed_strobe,
                          _file_reads(self))


class ServoEngine(_SharedDatapaths):
    """The datapaths the shared servo's axes take in turn (the loops'
    :class:`hdl.loops.SharedLoops`, one per loop type; the speed and the torque
    feedforward's :class:`hdl.feedforward.FeedforwardTerms` and
    :class:`hdl.feedforward.TorqueSums`; in the serial build the trips'
    :class:`SharedTrips` and the speed estimates' :class:`hdl.speed.SpeedEstimates`) as a
    component of their own, with the ports of :func:`servo_engine_signature`: what the
    co-simulation runs as a model of its own beside the IC without them
    (``AxisGroup(engine_outside=True)``), which sleeps while its state no longer changes.
    Joined port for port, the two are the :class:`AxisGroup` with its datapaths inside.

    Parameters
    ----------
    plan : AxisPlan
        The plan of every axis.
    n : int
        Number of axes, >= 1.
    """

    def __init__(self, plan, n):
        _SharedDatapaths.__init__(self, plan, n, servo_engine_signature)

    def elaborate(self, platform):
        m = Module()
        self._wire_datapaths(
            m, lambda kind, k: wiring.flipped(getattr(self, f"{kind}_ch{k}")),
            self.speed_strobe if self.units["speeds"] is not None else None)
        return m


class ServoUnit(_SharedDatapaths):
    """The shared servo's datapaths (:class:`ServoEngine`'s) with the axes' logic around
    them, all of each :class:`Axis` but its QEP and its PWM channel, as a component of its
    own with the ports of :func:`servo_unit_signature`: what the co-simulation runs as a
    model of its own beside the IC without it (``AxisGroup(controls_outside=True)``). The
    axes' modes, feedforward, trips and sticky faults change only at a loop tick, an encoder
    edge, a bus write or a PWM period's clipped duty, so this model sleeps as the engine
    alone does, and the IC outside keeps only what runs at every cycle (the carrier, the
    channels, the bus, the timers). Joined port for port, the two are the
    :class:`AxisGroup` with everything inside.

    Parameters
    ----------
    plan : AxisPlan
        The plan of every axis.
    n : int
        Number of axes, >= 1.
    """

    def __init__(self, plan, n):
        _SharedDatapaths.__init__(self, plan, n, servo_unit_signature)
        self.axes = [Axis(plan=plan, shared=True) for _ in range(n)]
        for k, axis in enumerate(self.axes):
            axis.qep_io = qep_signature(plan.qep).create(path=(f"axis{k}_qep",))
            axis.pwm_io = pwm_io_signature(plan.pwm).create(path=(f"axis{k}_pwm",))

    def elaborate(self, platform):
        m = Module()
        for k, axis in enumerate(self.axes):
            own, qep, pwm = (getattr(self, f"{part}{k}") for part in ("axis", "qep", "pwm"))
            _join(m, own.signature, axis, own)
            for name in qep.signature.members:
                m.d.comb += getattr(axis.qep_io, name).eq(getattr(qep, name))
            m.d.comb += [pwm.duty.eq(axis.pwm_io.duty), pwm.en.eq(axis.pwm_io.en),
                         pwm.brake.eq(axis.pwm_io.brake),
                         pwm.duty_beyond.eq(duty_beyond(axis.pwm_io.duty, self.plan.pwm)),
                         axis.pwm_io.duty_clip.eq(pwm.duty_clip)]
            if self.plan.current_loop:
                m.d.comb += axis.carrier.sync.eq(self.carrier_sync)
        self._wire_datapaths(
            m, lambda kind, k: getattr(self.axes[k], AxisGroup._LINKS[kind]),
            self.axes[0].speed_tick)
        for k, axis in enumerate(self.axes):
            m.submodules[f"axis{k}"] = axis
        return m


def _join(m, signature, inside, outside):
    """Join the members of ``signature`` (flows as the unit sees them) between ``inside``
    and ``outside``: an input drives ``inside`` from ``outside``, an output the reverse."""
    for name, member in signature.members.items():
        if member.flow == In:
            m.d.comb += getattr(inside, name).eq(getattr(outside, name))
        else:
            m.d.comb += getattr(outside, name).eq(getattr(inside, name))


class _AxisShell:
    """An axis whose logic runs in a :class:`ServoUnit` outside the IC, as the IC meets it:
    a signal for each of the axis's ports but the carrier's and the datapaths', the QEP's
    ports it is joined to (``qep_io``, set by the owner like :attr:`Axis.qep_io`; None: the
    group runs the axis's own QEP), and the axis's facts (``pwm``, ``speed_estimator``...)
    read from the axis itself, which is never elaborated."""

    def __init__(self, axis, k):
        axis._MustUse__silence = True
        self._axis = axis
        self._io = wiring.Signature({
            name: member for name, member in axis.signature.members.items()
            if name not in _LINK_PORTS}).create(path=(f"axis{k}",))
        self._qep_io = None

    @property
    def qep_io(self):
        return self._qep_io

    @qep_io.setter
    def qep_io(self, io):
        self._qep_io = io
        self._axis.qep._MustUse__silence = io is not None    # then never elaborated

    def __getattr__(self, name):
        io = self.__dict__["_io"]
        if name in io.signature.members:
            return getattr(io, name)
        return getattr(self.__dict__["_axis"], name)


class AxisGroup(Elaboratable):
    """``n`` axes of one plan and, for the shared servo, the loop datapaths they take in turn
    (:class:`hdl.loops.SharedLoops`, one per loop type) and the one PWM carrier
    (:class:`hdl.pwm.Carrier`) they all compare with: the servo part of the IC, whose
    ports are the axes' own. Axis ``k``'s loops sample and answer ``k`` of their datapath's
    :attr:`~description.plan.LoopPlan.interval` after a tick common to all axes (one cycle
    pipelined, a whole evaluation serial: :meth:`description.plan.ICPlan.loop_offset`); with
    serial loops one :class:`SharedTrips` judges every axis's following-error and stall
    trips. The shared servo's
    speed feedforward comes from one :class:`hdl.feedforward.FeedforwardTerms`, which takes
    the axes in the order the position loops' datapath does, and its torque feedforward from
    one :class:`hdl.feedforward.TorqueSums` on the speed loops' datapath's result.

    Parameters
    ----------
    plan : AxisPlan
        The plan of every axis.
    n : int
        Number of axes, >= 1.
    shared : bool
        Shared loop datapaths (True) or a datapath per axis and loop.
    engine_outside : bool
        With ``shared``: leave the shared datapaths out (a :class:`ServoEngine` of the
        same plan outside runs them); the axes then meet them at :attr:`engine_io`, which
        the owner sets before elaboration to an interface of
        :func:`servo_engine_signature`, flipped (the IC's ports, for a co-simulation that
        runs the engine as a model of its own).
    controls_outside : bool
        With ``engine_outside``: leave the axes' logic out too, all but their QEPs and PWM
        channels (a :class:`ServoUnit` of the same plan outside runs it with the
        datapaths); :attr:`engine_io` is then an interface of :func:`servo_unit_signature`,
        flipped, and :attr:`axes` are the axes as the IC meets them (signals joined to the
        unit's ports, the QEPs' and the channels').
    """

    _LINKS = {"pos": "pos_link", "spd": "spd_link", "cur": "cur_link", "ff": "ff_link",
              "trq": "trq_link", "trip": "trip_link", "speed": "speed_link"}

    def __init__(self, plan, n, *, shared=True, engine_outside=False, controls_outside=False):
        _check_axes(plan, n)
        if engine_outside and not shared:
            raise ValueError("engine_outside needs the shared servo (shared=True)")
        if controls_outside and not engine_outside:
            raise ValueError("controls_outside needs the engine outside (engine_outside=True)")
        self.plan = plan
        self.shared = bool(shared)
        self.engine_outside = bool(engine_outside)
        self.controls_outside = bool(controls_outside)
        self.axes = [Axis(plan=plan, shared=self.shared) for _ in range(n)]
        if self.controls_outside:
            # The axes' facts stay readable; their PWM channels run here, told by the unit
            # whether its duty is beyond the carrier's range.
            self._channels = [PWMChannel(plan=plan.pwm, beyond_in=True) for _ in self.axes]
            for axis in self.axes:
                axis.pwm._MustUse__silence = True
            self.axes = [_AxisShell(axis, k) for k, axis in enumerate(self.axes)]
        #: The one PWM carrier of the shared servo (None: every axis has its own).
        self.carrier = Carrier(plan=plan.pwm) if self.shared else None
        units = (_servo_units(plan, n) if self.shared and not self.engine_outside else
                 {"engines": {}, "feedforward": None, "torque": None, "trips": None,
                  "speeds": None})
        self._units = units
        #: The shared loop datapaths by loop name (empty: per axis, or the engine outside).
        self.engines = units["engines"]
        #: The speed feedforward's and the torque feedforward's datapaths of the shared
        #: servo (None: per axis, or the engine outside).
        self.feedforward = units["feedforward"]
        self.torque = units["torque"]
        #: The trips of the serial build's shared servo, judged by one unit (else None:
        #: every axis judges its own, or the engine is outside).
        self.trips = units["trips"]
        #: The speed estimates of the serial build's shared servo, one subtractor for all
        #: axes (else None: every axis has its own estimator, or the engine is outside).
        self.speeds = units["speeds"]
        #: The serial build's registers of :func:`filed_ports`, each a
        #: :class:`hdl.registers.StoreFile` of every axis's, by port name (else empty): the
        #: bus writes them (:meth:`hdl.bus.RegisterBank.store_in`), the datapaths read
        #: them at the index the position or the loop's datapath takes.
        self.files = {name: StoreFile(shape, n) for name, shape in filed_ports(plan).items()}
        #: With ``engine_outside``: the engine's ports as the axes meet them (set by the
        #: owner before elaboration).
        self.engine_io = None

    def elaborate(self, platform):
        m = Module()
        if self.controls_outside:
            return self._elaborate_controls_outside(m)
        if self.carrier is not None:
            m.submodules.carrier = self.carrier
            for axis in self.axes:
                wiring.connect(m, self.carrier, axis.carrier)
        if self.shared and not self.engine_outside:
            _wire_servo_units(
                m, self.plan, self._units,
                lambda kind, k: getattr(self.axes[k], self._LINKS[kind]),
                # Strobed by the axes' common speed tick (axis 0's port: the IC drives
                # every axis's from its one loop timer).
                self.axes[0].speed_tick,
                {name: (file, file.read_index, file.read_en, file.data)
                 for name, file in self.files.items()})
        elif self.shared:
            io = self.engine_io
            if io is None:
                raise ValueError("AxisGroup(engine_outside=True) needs its engine_io set "
                                 "before elaboration")
            for kind, link in self._LINKS.items():
                for k, axis in enumerate(self.axes):
                    if f"{kind}_ch{k}" in io.signature.members:
                        wiring.connect(m, getattr(axis, link), getattr(io, f"{kind}_ch{k}"))
            if "speed_strobe" in io.signature.members:
                m.d.comb += io.speed_strobe.eq(self.axes[0].speed_tick)
            for name, file in self.files.items():
                m.submodules[f"{name}_file"] = file
                m.d.comb += [file.read_index.eq(getattr(io, f"{name}_read_index")),
                             file.read_en.eq(getattr(io, f"{name}_read_en")),
                             getattr(io, name).eq(file.data)]
        for k, axis in enumerate(self.axes):
            m.submodules[f"axis{k}"] = axis
        return m

    def _elaborate_controls_outside(self, m):
        """The carrier, the PWM channels, the QEPs' joins and the files, with the axes'
        logic in the :class:`ServoUnit` at :attr:`engine_io`: each axis's signals go to the
        unit's ports, its QEP's and its channel's, as :meth:`Axis.elaborate` joins them."""
        io = self.engine_io
        if io is None:
            raise ValueError("AxisGroup(controls_outside=True) needs its engine_io set "
                             "before elaboration")
        m.submodules.carrier = self.carrier
        qep_outputs = [name for name, member in qep_signature(self.plan.qep).members.items()
                       if member.flow == Out]
        for k, (axis, channel) in enumerate(zip(self.axes, self._channels)):
            own, qep_in, pwm = (getattr(io, f"{part}{k}") for part in ("axis", "qep", "pwm"))
            _join(m, own.signature, own, axis)
            qep = axis.qep_io
            if qep is None:
                m.submodules[f"qep{k}"] = qep = axis.qep
            m.d.comb += [
                qep.a.eq(axis.a), qep.b.eq(axis.b), qep.z.eq(axis.z),
                qep.load.eq(axis.load), qep.load_value.eq(axis.load_value),
                qep.index_clear.eq(axis.index_clear),
                axis.position.eq(qep.position), axis.index_pos.eq(qep.index_pos),
                axis.index_seen.eq(qep.index_seen), axis.illegal_count.eq(qep.illegal_count),
                axis.dir.eq(qep.dir),
                *(getattr(qep_in, name).eq(getattr(qep, name)) for name in qep_outputs),
            ]
            m.submodules[f"pwm{k}"] = channel
            wiring.connect(m, self.carrier, channel.carrier)
            m.d.comb += [channel.duty.eq(pwm.duty), channel.en.eq(pwm.en),
                         channel.brake.eq(pwm.brake), channel.duty_beyond.eq(pwm.duty_beyond),
                         pwm.duty_clip.eq(channel.duty_clip), axis.gates.eq(channel.gates)]
        if self.plan.current_loop:
            m.d.comb += io.carrier_sync.eq(self.carrier.sync)
        for name, file in self.files.items():
            m.submodules[f"{name}_file"] = file
            m.d.comb += [file.read_index.eq(getattr(io, f"{name}_read_index")),
                         file.read_en.eq(getattr(io, f"{name}_read_en")),
                         getattr(io, name).eq(file.data)]
        return m
