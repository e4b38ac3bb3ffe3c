"""The firmware's register access layer, on a Python model of the register semantics and on
the gateware in the Amaranth engine: both buses must give the driver the same answers."""

import re

import numpy as np
import pytest

from cosim.engines.amaranth import AmaranthEngine
from firmware_model.driver import (
    DEFAULT_IK_POLLS, AxisReadout, DriverError, ICDriver, ICMismatch, IKTimeout,
    UnreachablePoint,
)
from reference.kinematics import forward
from hdl.models.ik import encode_pose, solve_raw
from hdl.models.loops import PIModel
from firmware_model.scenarios import builtin_scenarios
from hdl.fixed import saturate_int
from hdl.loops import GAIN_FORMAT
from description.regmap import (
    AXIS_FAULTS, AXIS_MODES, FF_SOURCES, GLOBAL_FAULTS, IC_ID, LENGTH_FORMAT, SPEED_REF_FORMAT,
    Access, RegisterMap,
)
from description.plan import ICPlan
from hdl.ik import IKPlan
from hdl.top import MotionIC


#: Seed 003: step-test start pose and the gains of J1.
START_DEG = (9.0, 40.0, 60.0, 45.0, 10.0)
KP_POS, KP_SPD, KI_SPD = 2.4, 3.17, 0.05

#: A pose far beyond the RV-M1's reach (mm, deg).
FAR_POSE = (2000.0, 0.0, 200.0, 0.0, 0.0)


class FakeBus:
    """The register semantics of :mod:`description.regmap` in Python, for one IC.

    RW registers saturate out-of-format writes and raise their block's ``cfg`` fault; W1C
    clears written ones; RO writes raise ``bus_readonly``; unmapped accesses raise
    ``bus_unmapped``; both record ``BAD_ADDR``. POS_LOAD presets POSITION, and an IK start
    is answered by the bit-true model after ``ik_busy_reads`` STATUS reads.
    """

    def __init__(self, ic, *, ik_busy_reads=1, ident=IC_ID):
        self.ic = ic = ic.plan if isinstance(ic, MotionIC) else ic
        self.ik_plan = IKPlan(ic.robot, **ic.ik_options) if ic.has_ik else None
        self.regmap = ic.regmap
        self.ik_busy_reads = ik_busy_reads
        self.words = {addr: m.register.reset for addr, m in self.regmap.entries.items()}
        self.addr = self.regmap.address
        config = self.regmap.register("global.CONFIG")
        fields = {name: lsb for name, lsb, _, _ in config.fields}
        self.words[self.addr("global.ID")] = ident
        self.words[self.addr("global.CONFIG")] = (
            ic.n_axes << fields["n_axes"] | int(ic.current_loop) << fields["current_loop"]
            | int(ic.has_ik) << fields["has_ik"])
        self.words[self.addr("global.CLK_HZ")] = int(ic.clk_freq)
        self.pending = None

    def _fault(self, block, name):
        flags = GLOBAL_FAULTS if block == "global" else AXIS_FAULTS
        bit = [n for n, _ in flags].index(name)
        self.words[self.addr(f"{block}.FAULT")] |= 1 << bit

    def _bad(self, name, addr):
        self._fault("global", name)
        self.words[self.addr("global.BAD_ADDR")] = addr

    def read(self, addr):
        mapped = self.regmap.entries.get(addr)
        if mapped is None:
            self._bad("bus_unmapped", addr)
            return 0
        if mapped.register.access is Access.WO:
            return 0
        if mapped.name == "ik.STATUS" and self.pending is not None:
            self.pending -= 1
            if self.pending <= 0:
                self.pending = None
                return self._ik_done()
            return 1          # busy
        return self.words[addr] & 0xFFFF_FFFF

    def write(self, addr, value):
        mapped = self.regmap.entries.get(addr)
        if mapped is None:
            self._bad("bus_unmapped", addr)
            return
        reg, block = mapped.register, mapped.block
        cfg_block = block if block.startswith("axis") else "global"
        if reg.access is Access.RO:
            self._bad("bus_readonly", addr)
        elif reg.access is Access.W1C:
            self.words[addr] &= ~value
        elif reg.name == "POS_LOAD":
            self.words[self.addr(f"{block}.POSITION")] = reg.fmt.from_bits(value)
        elif mapped.name == "ik.CTRL":
            if value & 1:
                self.pending = self.ik_busy_reads
            self.words[addr] = value & ~1
        elif reg.name == "CTRL":
            mode = value >> 2 & 3
            ff = value >> 6 & 3
            if mode > max(AXIS_MODES.values()) or ff > max(FF_SOURCES.values()) \
                    or value >> reg.width:
                self._fault(cfg_block, "cfg")
            mode = min(mode, max(AXIS_MODES.values()))
            ff = min(ff, max(FF_SOURCES.values()))
            self.words[addr] = value & 0b10011 | mode << 2 | ff << 6
        elif reg.fmt is not None:
            data = value - (1 << 32) if reg.fmt.signed and value >> 31 else value
            raw, overflow = saturate_int(data, reg.fmt)
            if overflow:
                self._fault(cfg_block, "cfg")
            self.words[addr] = raw
        else:
            if value >> reg.width:
                self._fault(cfg_block, "cfg")
            self.words[addr] = value & ((1 << reg.width) - 1)

    def _ik_done(self):
        raw = [self.words[self.addr(f"ik.{n}")] for n in ("X", "Y", "Z", "PITCH", "ROLL")]
        elbow = self.words[self.addr("ik.CTRL")] >> 1 & 1
        res = solve_raw(self.ik_plan, *raw, elbow=elbow)
        for i, c in enumerate(res.counts):
            self.words[self.addr(f"ik.COUNTS{i}")] = c
        self.words[self.addr("ik.CYCLES")] = self.ik_plan.latency
        limits = sum(int(b) << i for i, b in enumerate(res.joint_limit))
        status = 1 << 1 | int(res.out_of_reach) << 2 | limits << 3
        self.words[self.addr("ik.STATUS")] = status
        return status


@pytest.fixture(scope="module")
def ic():
    # A short speed period keeps the simulation quick; the registers are the same.
    return MotionIC(robot="rvm1", speed_log2=8)


@pytest.fixture(params=["fake", "gateware"])
def bus(request, ic):
    if request.param == "fake":
        yield FakeBus(ic)
    else:
        with AmaranthEngine(ic) as engine:
            yield engine


@pytest.fixture
def driver(bus, ic):
    return ICDriver(bus, ic.regmap)


def start_pose(ic):
    pose = forward(ic.robot, np.radians(START_DEG))
    return (*(pose[:3] * 1e3), *np.degrees(pose[3:]))


def test_identify(driver, ic):
    info = driver.identify()
    assert (info.n_axes, info.current_loop, info.has_ik) == (ic.n_axes, False, True)
    assert info.clk_hz == ic.clk_freq


def test_identify_rejects_another_configuration(bus, ic):
    other = RegisterMap(n_axes=ic.n_axes - 1, current_loop=False,
                        duty_format=ic.regmap.duty_format,
                        ik_registers=ic.regmap.ik_registers)
    with pytest.raises(ICMismatch, match=rf"global.CONFIG.n_axes reads {ic.n_axes}, the "
                                         rf"register map expects {ic.n_axes - 1}"):
        ICDriver(bus, other).identify()


def test_identify_rejects_another_device(ic):
    with pytest.raises(ICMismatch, match=r"global.ID reads 0x00000000, .* answers 0x4d4f4943"):
        ICDriver(FakeBus(ic, ident=0), ic.regmap).identify()


def test_configure_writes_quantized_gains(driver):
    driver.configure_axis(2, KP_POS, KP_SPD, KI_SPD, trip_mask=["qep_illegal", "spd_overflow"])
    for reg, value in (("KP_POS", KP_POS), ("KP_SPD", KP_SPD), ("KI_SPD", KI_SPD)):
        assert driver.read(f"axis2.{reg}") == GAIN_FORMAT.quantize(reg, value)
    names = [name for name, _ in AXIS_FAULTS]
    assert driver.read("axis2.TRIP_MASK") == \
        1 << names.index("qep_illegal") | 1 << names.index("spd_overflow")
    assert driver.faults().axes[2] == ()


def test_configure_axes_takes_a_scenario_gain_set(driver):
    gains = builtin_scenarios()["step"].gains
    driver.configure_axes(gains)
    for n, g in enumerate(gains):
        assert driver.read(f"axis{n}.KI_SPD") == GAIN_FORMAT.quantize("ki", g.ki_spd)
    with pytest.raises(DriverError, match=r"gains must hold one set per axis \(5\), got 4"):
        driver.configure_axes(gains[:4])


@pytest.mark.parametrize("gain", [GAIN_FORMAT.max + GAIN_FORMAT.lsb, -GAIN_FORMAT.lsb])
def test_gain_outside_format_names_axis_and_gain(driver, gain):
    with pytest.raises(DriverError, match=rf"axis 2 kp_spd = {gain!r} does not fit its format "
                                          rf"UQ4.12: allowed range is \[0.0, "):
        driver.configure_axis(2, KP_POS, gain, KI_SPD)


def test_configure_rejects_unknown_trip_and_current_gains(driver):
    with pytest.raises(DriverError, match=r"axis 1 trip_mask: 'tripped' is not one of pos_sat"):
        driver.configure_axis(1, KP_POS, KP_SPD, KI_SPD, trip_mask=["tripped"])
    with pytest.raises(DriverError, match=r"axis 1 kp_cur must be None: this IC has no "
                                          r"current loop"):
        driver.configure_axis(1, KP_POS, KP_SPD, KI_SPD, kp_cur=1.0)


def test_current_loop_gains_are_required():
    ic = ICPlan.build(2, current_loop=True, speed_log2=8)
    drv = ICDriver(FakeBus(ic), ic.regmap)
    with pytest.raises(DriverError, match=r"axis 0 kp_cur is required"):
        drv.configure_axis(0, KP_POS, KP_SPD, KI_SPD)
    drv.configure_axis(0, KP_POS, KP_SPD, KI_SPD, kp_cur=1.5, ki_cur=0.25)
    assert drv.read("axis0.KI_CUR") == GAIN_FORMAT.quantize("ki_cur", 0.25)
    assert drv.read_axis(0).current == 0


def test_setpoints_round_and_check_range(driver, ic):
    fmt = ic.regmap.register("axis0.POS_CMD").fmt
    driver.write_setpoints([-1.4, 2.5, fmt.min_raw, fmt.max_raw, -123456.6])
    assert [driver.read(f"axis{n}.POS_CMD") for n in range(ic.n_axes)] == \
        [-1, 3, fmt.min_raw, fmt.max_raw, -123457]
    with pytest.raises(DriverError, match=rf"axis 3 position command = {fmt.max_raw + 1} "
                                          rf"counts is outside Q31.0: allowed range is "
                                          rf"\[{fmt.min_raw}, {fmt.max_raw}\]"):
        driver.write_setpoints([0, 0, 0, fmt.max_raw + 1, 0])
    # A bad sample moves no axis.
    assert driver.read("axis0.POS_CMD") == -1
    with pytest.raises(DriverError, match=r"needs 5 values \(one per axis\), got 4"):
        driver.write_setpoints([0] * 4)
    with pytest.raises(DriverError, match=r"axis must be an integer in \[0, 4\], not 5"):
        driver.set_position(5, 0)
    with pytest.raises(DriverError, match=r"axis 0 position command must be a finite"):
        driver.set_position(0, float("nan"))


def test_feedforward_configuration_and_speeds(driver, ic):
    driver.configure_feedforward(2, "firmware", 0.75)
    assert driver.read("axis2.FF_GAIN") == GAIN_FORMAT.quantize("g", 0.75)
    driver.enable(2)
    ctrl = ic.regmap.register("axis2.CTRL")
    fields = {name: (lsb, width) for name, lsb, width, _ in ctrl.fields}
    lsb, width = fields["ff"]
    assert driver.read("axis2.CTRL") >> lsb & (1 << width) - 1 == FF_SOURCES["firmware"]
    driver.write_setpoints([0, 0, 100, 0, 0], feedforward=[0, 0, -12.5, 0, 1 / 512])
    assert driver.read("axis2.FF_CMD") == -12.5 * 256       # raw Q15.8
    assert driver.read("axis4.FF_CMD") == 1                 # half an LSB rounds up
    with pytest.raises(DriverError, match=r"axis 1 feedforward source must be one of off, "
                                          r"firmware, ic, not 'on'"):
        driver.configure_feedforward(1, "on")
    with pytest.raises(DriverError, match=r"axis 1 ff_gain = 16.0 does not fit its format "
                                          r"UQ4.12"):
        driver.configure_feedforward(1, "ic", 16.0)
    too_fast = SPEED_REF_FORMAT.max + 1
    with pytest.raises(DriverError, match=r"axis 0 feedforward \(counts/speed period\) = "
                                          r".* does not fit its format Q15.8"):
        driver.write_setpoints([0] * 5, feedforward=[too_fast, 0, 0, 0, 0])
    with pytest.raises(DriverError, match=r"feedforward needs 5 values \(one per axis\), got 2"):
        driver.write_setpoints([0] * 5, feedforward=[0, 0])
    # A refused sample moved no axis.
    assert driver.read("axis2.POS_CMD") == 100


def test_firmware_feedforward_is_taken_with_the_position_command(ic):
    """FF_CMD alone changes nothing; the POS_CMD write after it hands it to the axis, and
    the speed reference is the loop's output plus gain times it."""
    axis = ic.axes[0]
    error = 200
    kp = GAIN_FORMAT.quantize("kp", KP_POS)
    p_out = PIModel.like(axis.pos_loop).step(error, 0, kp).out
    ff_raw = 5 << SPEED_REF_FORMAT.frac_bits
    with AmaranthEngine(ic) as bus:
        drv = ICDriver(bus, ic.regmap)
        drv.configure_axis(0, KP_POS, KP_SPD, KI_SPD)
        drv.configure_feedforward(0, "firmware", 2.0)
        drv.set_position(0, error)
        drv.enable(0)
        drv.write("axis0.FF_CMD", ff_raw)           # not taken: no position command yet
        bus.run(ic.timer.pos_period)
        assert drv.read_axis(0).speed_ref == p_out * 2.0 ** -SPEED_REF_FORMAT.frac_bits
        drv.write_setpoints([error, 0, 0, 0, 0], feedforward=[5.0, 0, 0, 0, 0])
        bus.run(ic.timer.pos_period)
        state = drv.read_axis(0)
    assert state.speed_ref == (p_out + 2 * ff_raw) * 2.0 ** -SPEED_REF_FORMAT.frac_bits


def test_torque_feedforward_is_written_rounded_and_checked(driver, ic):
    fmt = ic.regmap.register("axis0.TRQ_FF").fmt
    driver.write_setpoints([0, 0, 100, 0, 0], torque=[6.83, -6.5, 0, 0, fmt.max_raw])
    # To the nearest, halves up (Rounding.NEAREST, as everywhere on the IC).
    assert [driver.read(f"axis{n}.TRQ_FF") for n in range(5)] == [7, -6, 0, 0, fmt.max_raw]
    with pytest.raises(DriverError, match=rf"axis 3 torque feedforward = {fmt.max_raw + 1}"
                                          rf".* does not fit its format {fmt}"):
        driver.write_setpoints([0] * 5, torque=[0, 0, 0, fmt.max_raw + 1, 0])
    with pytest.raises(DriverError, match=r"torque needs 5 values \(one per axis\), got 1"):
        driver.write_setpoints([0] * 5, torque=[0])
    # A refused sample moved no axis; a write past the format saturates with a cfg fault.
    assert driver.read("axis2.POS_CMD") == 100
    driver.clear_faults()
    driver.write("axis1.TRQ_FF", fmt.max_raw + 5)
    assert driver.read("axis1.TRQ_FF") == fmt.max_raw
    assert driver.faults().axes[1] == ("cfg",)


def test_torque_feedforward_is_taken_with_the_position_command(ic):
    """TRQ_FF alone changes nothing; the POS_CMD write after it hands it to the axis, whose
    duty is then the speed loop's output (0 here: no speed gains) plus it."""
    with AmaranthEngine(ic) as bus:
        drv = ICDriver(bus, ic.regmap)
        drv.configure_axis(0, KP_POS, 0.0, 0.0)
        drv.set_position(0, 0)
        drv.enable(0)
        drv.write("axis0.TRQ_FF", 40)               # not taken: no position command yet
        bus.run(ic.timer.pos_period)
        assert drv.read_axis(0).duty == 0
        drv.write_setpoints([0] * 5, torque=[40, 0, 0, 0, 0])
        bus.run(ic.timer.pos_period)
        assert drv.read_axis(0).duty == 40
        assert drv.read_axis(1).duty == 0
        drv.write_setpoints([0] * 5, torque=[-ic.axis.pwm.duty_max - 100, 0, 0, 0, 0])
        bus.run(ic.timer.pos_period)
        state = drv.read_axis(0)
    assert state.duty == -ic.axis.pwm.duty_max and "ff_sat" in state.faults


def test_preset_and_readout(driver):
    driver.preset_position(1, -4321)
    driver.disable(1)
    state = driver.read_axis(1)
    assert isinstance(state, AxisReadout)
    assert (state.position, state.duty, state.faults, state.running) == (-4321, 0, (), False)


def test_closed_position_loop_matches_the_bit_true_model(ic):
    axis = ic.axes[0]
    error = 1000
    with AmaranthEngine(ic) as bus:
        drv = ICDriver(bus, ic.regmap)
        drv.configure_axis(0, KP_POS, KP_SPD, KI_SPD)
        drv.set_position(0, error)
        drv.enable(0)
        # A position period, and the speed loop's answer to the speed tick that follows
        # the position tick (the speed estimate's and the speed loop's latencies).
        bus.run(ic.timer.pos_period + ic.plan.timer.pos_lead
                + axis.speed_estimator.latency + axis.plan.spd_out_latency)
        state = drv.read_axis(0)
    want = PIModel.like(axis.pos_loop).step(error, 0, GAIN_FORMAT.quantize("kp", KP_POS)).out
    assert state.speed_ref == want * 2.0 ** -axis.pos_loop.out_frac_bits
    assert state.running and state.duty > 0
    assert state.status == ("running",)


def test_faults_decode_and_clear(driver, ic):
    rom = ic.regmap.address("global.ID")
    driver.write("global.ID", 0)
    driver.write("axis4.SPD_CMD", 1 << 30)            # beyond Q15.8: saturated, flagged
    report = driver.faults()
    assert report.global_faults == ("bus_readonly",) and report.bad_addr == rom
    assert report.axes[4] == ("cfg",) and report.any
    driver.clear_faults(4, names=["cfg"])
    assert driver.faults().axes[4] == ()
    driver.clear_faults()
    assert not driver.faults().any
    with pytest.raises(DriverError, match=r"clear_faults: 'bus_readonly' is not one of"):
        driver.clear_faults(0, names=["bus_readonly"])


def test_ik_request_equals_the_bit_true_model(driver, ic):
    pose = start_pose(ic)
    result = driver.ik_request(pose)
    want = solve_raw(ic.ik.plan, *encode_pose(ic.ik.plan, pose), elbow=0)
    assert result.counts == want.counts and result.ok
    assert result.cycles == ic.ik.latency
    counts = np.asarray(result.counts) / [j.counts_per_joint_unit for j in ic.robot.joints]
    np.testing.assert_allclose(np.degrees(counts), START_DEG, atol=0.05)


def test_unreachable_pose_is_named(driver):
    with pytest.raises(UnreachablePoint, match=r"pose \(x=2000, y=0, z=200, pitch=0, roll=0\) "
                                               r"\(mm, deg\) with elbow \+1: out of reach"):
        driver.ik_request(FAR_POSE)
    flagged = driver.ik_request(FAR_POSE, strict=False)
    assert flagged.out_of_reach and not flagged.ok


def test_ik_input_errors(driver):
    with pytest.raises(DriverError, match=r"pose of this IC is x, y, z, pitch, roll \(5 numbers"):
        driver.ik_request((1.0, 2.0, 3.0))
    with pytest.raises(DriverError, match=r"pose y must be a finite number, not nan"):
        driver.ik_request((1.0, float("nan"), 3.0, 0.0, 0.0))
    too_high = 2 * LENGTH_FORMAT.max
    with pytest.raises(DriverError, match=rf"pose z = {re.escape(repr(too_high))} mm does not "
                                          rf"fit {LENGTH_FORMAT}"):
        driver.ik_request((1.0, 2.0, too_high, 0.0, 0.0))
    with pytest.raises(DriverError, match=r"elbow must be \+1 or -1, not 0"):
        driver.ik_request(FAR_POSE, elbow=0)


def test_ik_timeout_is_bounded(ic):
    drv = ICDriver(FakeBus(ic, ik_busy_reads=DEFAULT_IK_POLLS + 1), ic.regmap)
    with pytest.raises(IKTimeout, match=rf"no valid result in {DEFAULT_IK_POLLS} STATUS reads"):
        drv.ik_request(FAR_POSE)


def test_set_watchdog_writes_cycles_and_the_gateware_bites(driver, bus, ic):
    cycles = driver.set_watchdog(20e-6)
    assert cycles == round(20e-6 * ic.clk_freq) == 1000
    assert driver.read("global.WDOG_TIME") == cycles
    assert driver.set_watchdog(1e-12) == 1             # never rounded down to off
    assert driver.set_watchdog(0) == 0
    if isinstance(bus, FakeBus):
        return
    # The 1-cycle time above bit at once: clear it (which restarts the count too).
    assert "watchdog" in driver.faults().global_faults
    driver.set_watchdog(20e-6)
    driver.clear_faults()
    driver.enable(0)
    bus.run(900)
    driver.set_position(0, 10)                          # a command: restarts it
    bus.run(900)
    assert "watchdog" not in driver.faults().global_faults
    bus.run(200)
    assert "watchdog" in driver.faults().global_faults
    assert not driver.read_axis(0).running


@pytest.mark.parametrize("seconds", [-1e-3, 1.0, float("nan"), "1", True])
def test_watchdog_time_outside_its_range_names_it(driver, seconds):
    with pytest.raises(DriverError, match=r"watchdog time must be in \[0, 0\.335544\] s"):
        driver.set_watchdog(seconds)


def test_configure_trips_writes_the_limits(driver):
    driver.configure_trips(3, following_counts=4000, following_ticks=5, stall_ticks=20)
    assert [driver.read(f"axis3.{r}") for r in ("FERR_LIMIT", "FERR_TIME", "STALL_TIME")] \
        == [4000, 5, 20]
    driver.configure_trips(3)
    assert [driver.read(f"axis3.{r}") for r in ("FERR_LIMIT", "FERR_TIME", "STALL_TIME")] \
        == [0, 1, 0]


@pytest.mark.parametrize("field, value, allowed", [
    ("following_counts", 1 << 24, r"\[0, 16777215\]"),
    ("following_ticks", 256, r"\[0, 255\]"),
    ("stall_ticks", -1, r"\[0, 255\]"),
    ("stall_ticks", 2.5, r"\[0, 255\]"),
])
def test_trip_limits_outside_their_format_name_the_field(driver, field, value, allowed):
    with pytest.raises(DriverError, match=rf"axis 1 {field} must be an integer in {allowed}"):
        driver.configure_trips(1, **{field: value})


def test_overcurrent_limit_needs_the_current_loop(driver):
    with pytest.raises(DriverError, match="overcurrent_counts must be None: this IC has no "
                                          "current loop"):
        driver.configure_trips(0, overcurrent_counts=100)
