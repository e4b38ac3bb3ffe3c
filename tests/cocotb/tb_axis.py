"""cocotb testbench of one whole axis (QEP, speed estimator, P and PI loops with the speed
feedforward, PWM): the cascade's outputs after every loop period equal the bit-true model,
and the gates never shoot through."""

import os

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge

from hdl.models.axis import expected, random_program
from hdl.models.qep import GRAY_UP
from hdl.axis import Axis
from hdl.loops import GAIN_FORMAT
from verification import GateMonitor


CLOCK_NS = 20


class Shape:
    """The parameters of the DUT, rebuilt from the same constructor the launcher used."""

    def __init__(self):
        self.axis = Axis(qep_filter=int(os.environ["AXIS_QEP_FILTER"]))


async def cycles(dut, n):
    for _ in range(n):
        await FallingEdge(dut.clk)


@cocotb.test()
async def cascade_matches_model(dut):
    axis = Shape().axis
    program = random_program(int(os.environ.get("AXIS_SEED", "11")),
                             int(os.environ.get("AXIS_PERIODS", "60")),
                             gain_format=GAIN_FORMAT, duty_max=axis.pwm.duty_max,
                             feedforward=True)
    want = expected(axis, program)
    Clock(dut.clk, CLOCK_NS, unit="ns").start(start_high=False)
    for name in ("a", "b", "z", "pos_tick", "speed_tick", "enable", "brake", "hold", "mode",
                 "pos_cmd", "spd_cmd", "duty_cmd", "kp_pos", "kp_spd", "ki_spd", "load",
                 "load_value", "index_clear", "trip_mask", "fault_clear", "cfg_error",
                 "ff_source", "ff_cmd", "ff_gain", "trq_ff"):
        getattr(dut, name).value = 0
    dut.rst.value = 1
    await cycles(dut, 3)
    dut.rst.value = 0
    gates = GateMonitor(dut.gates, period_ns=CLOCK_NS).start()

    count = 0
    dwell = axis.qep.filter_len + 2
    for k, step in enumerate(program):
        for name in ("mode", "pos_cmd", "spd_cmd", "duty_cmd", "kp_pos", "kp_spd", "ki_spd",
                     "ff_source", "ff_cmd", "ff_gain", "trq_ff"):
            getattr(dut, name).value = step[name]
        dut.enable.value = int(step["enable"])
        direction = 1 if step["delta"] > 0 else -1
        for _ in range(abs(step["delta"])):
            count += direction
            dut.a.value, dut.b.value = GRAY_UP[count % 4]
            await cycles(dut, dwell)
        await cycles(dut, axis.qep.latency + 2)
        assert dut.position.value.to_signed() == step["position"]
        dut.pos_tick.value = 1
        await cycles(dut, 1)
        dut.pos_tick.value = 0
        await cycles(dut, axis.plan.speed_ref_latency + 1)
        dut.speed_tick.value = 1
        await cycles(dut, 1)
        dut.speed_tick.value = 0
        await cycles(dut, 1 + axis.plan.spd_out_latency + 1)
        got = (dut.speed.value.to_signed(), dut.speed_ref.value.to_signed(),
               dut.duty.value.to_signed())
        w = want[k]
        assert got == (w.speed, w.speed_ref, w.duty), f"period {k}: {got} != {w}, {step}"
    assert gates.shoot_through == 0, \
        f"shoot-through seen at cycles {[leg.shoot_through[:4] for leg in gates.legs]}"
