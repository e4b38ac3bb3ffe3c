"""The safety invariants proven by k-induction (formal.properties), each proof rejecting a
deliberately broken copy of its block (a mutation per property).

Every proof runs at the IC's own plans, 50 and 100 MHz (dead band 64 and 128 cycles, 32-bit
position), not a shrunken copy: the wrappers' invariants make them inductive at depth 2
whatever the plan, so each takes about a second. The mutants are run from reset, at small
PWM plans where their counterexamples are short, and each must give a real trace.
"""

from pathlib import Path

import pytest

import hdl.axis
import hdl.pwm
import hdl.qep
import hdl.watchdog
from description.plan import AxisPlan, ICPlan, PWMPlan
from formal import (FaultProperties, PWMProperties, QEPProperties, TripProperties,
                    WatchdogProperties, mutant, proofs, prove)


CLOCKS = (50e6, 100e6)


def _prove(wrapper, tmp_path=None):
    return prove(wrapper, name=wrapper.name, ports=wrapper.ports, depth=wrapper.depth,
                 workdir=None if tmp_path is None else tmp_path / wrapper.name)


@pytest.mark.parametrize("clk_freq", CLOCKS, ids=["50MHz", "100MHz"])
def test_the_ic_proofs_hold_for_all_time(clk_freq):
    plan = ICPlan.build(clk_freq=clk_freq)
    wrappers = proofs(plan)
    assert {type(w) for w in wrappers} == {PWMProperties, QEPProperties, FaultProperties,
                                           TripProperties, WatchdogProperties}
    for wrapper in wrappers:
        result = _prove(wrapper)
        assert result.base, (wrapper.name, result.failed, result.log[-2000:])
        assert result.induction is True, (wrapper.name, result.failed, result.log[-2000:])
        assert result.proven and result.depth == wrapper.depth and result.failed == ()


def test_the_proofs_cover_both_forms_of_the_qep_limit_test():
    forms = {ICPlan.build(clk_freq=clk).axis.qep.pipelined for clk in CLOCKS}
    assert forms == {False, True}


#: Plans small enough that a mutant's counterexample from reset is a few carrier periods
#: deep: P = 4 counts, dead band 2 cycles.
SMALL_PWM = PWMPlan(clk_freq=1e6, freq=125e3, dead_time=2)
SMALL_AXIS = AxisPlan(clk_freq=1e6, pwm_freq=125e3, dead_time=2)


def _pwm(source):
    return PWMProperties(SMALL_PWM, source=source)


# (property, module, text of the block, its broken replacement, wrapper over the mutant,
#  depth of the bounded run from reset that must find the counterexample)
MUTATIONS = [
    ("exclusive", hdl.pwm,
     "command[Gate.A_LO].eq(~drive_a),", "command[Gate.A_LO].eq(1),", _pwm, 16),
    ("dead_band", hdl.pwm, "was_out.eq(~changed & out),", "was_out.eq(out),", _pwm, 16),
    ("enable_off", hdl.pwm,
     "with m.If(~self.en):\n            m.d.comb += command.eq(0)",
     "with m.If(Const(0)):\n            m.d.comb += command.eq(0)", _pwm, 16),
    ("brake_high_off", hdl.pwm,
     "command[Gate.A_LO].eq(1),\n                command[Gate.B_LO].eq(1),",
     "command[Gate.A_HI].eq(1),\n                command[Gate.B_LO].eq(1),", _pwm, 16),
    ("duty_at_bottom", hdl.pwm, "with m.If(carrier.last):", "with m.If(carrier.sync):",
     _pwm, 16),
    ("carrier", hdl.pwm,
     "self.count == 1, self.count == P - 1)", "self.count == 1, self.count == P)", _pwm, 16),
    ("no_wrap", hdl.qep,
     "m.d.comb += at_limit.eq(Mux(down, sign & ~total_sign, ~sign & total_sign))",
     "m.d.comb += at_limit.eq(0)",
     lambda src: QEPProperties(ICPlan.build(clk_freq=50e6).axis.qep, source=src), 24),
    ("no_wrap", hdl.qep,
     "at_max.eq(up & (self.position == fmt.max_raw - 1))",
     "at_max.eq(up & (self.position == fmt.max_raw - 2))",
     lambda src: QEPProperties(ICPlan.build(clk_freq=100e6).axis.qep, source=src), 24),
    ("sticky", hdl.axis,
     "kept.eq((self.fault & ~self.clear) | self.events)",
     "kept.eq((self.fault | self.events) & ~self.clear)",
     lambda src: FaultProperties(source=src), 4),
    ("trip", hdl.axis,
     "trip_now = (kept[:-1] & self.trip_mask).any()",
     "trip_now = (self.fault[:-1] & self.trip_mask).any()",
     lambda src: FaultProperties(source=src), 4),
    ("trip_off", hdl.axis,
     "running.eq(self.enable & ~tripped),", "running.eq(self.enable),",
     lambda src: TripProperties(SMALL_AXIS, source=src), 12),
    ("watchdog", hdl.watchdog,
     "m.d.sync += elapsed.eq(1)", "m.d.sync += elapsed.eq(2)",
     lambda src: WatchdogProperties(source=src), 6),
]


def test_the_small_plans_are_proven_too():
    # The mutants are run at the small plans: the unbroken blocks hold there as well.
    for wrapper in (PWMProperties(SMALL_PWM), TripProperties(SMALL_AXIS)):
        assert _prove(wrapper).proven, wrapper.name


@pytest.mark.parametrize("prop, module, old, new, make, depth", MUTATIONS,
                         ids=[f"{m[0]}-{i}" for i, m in enumerate(MUTATIONS)])
def test_each_property_rejects_its_mutant(prop, module, old, new, make, depth, tmp_path):
    wrapper = make(mutant(module, old, new))
    assert prop in wrapper.properties
    result = prove(wrapper, name=wrapper.name, ports=wrapper.ports, depth=depth,
                   induction=False, workdir=tmp_path / wrapper.name)
    # A real counterexample: a trace from reset, kept as a VCD.
    assert not result.base and not result.proven
    assert result.witness is not None and Path(result.witness).is_file()
    # The assertion that fails is one of the broken property's (its invariants included).
    assert any(name.startswith(prop) for name in result.failed), result.failed


def test_every_property_has_a_mutant():
    named = {prop for prop, *_ in MUTATIONS}
    listed = set()
    for wrapper in proofs(ICPlan.build()):
        listed.update(wrapper.properties)
        wrapper._MustUse__silence = True  # listed, not elaborated
    assert listed == named


def test_a_stale_mutation_is_an_error():
    with pytest.raises(ValueError, match="occurs 0 times in hdl.pwm"):
        mutant(hdl.pwm, "no such text in the source", "x")


def test_depth_out_of_range_is_an_error():
    wrapper = FaultProperties()
    with pytest.raises(ValueError, match=r"depth must be an integer in \[1, 10000\]"):
        prove(wrapper, name="faults", ports=wrapper.ports, depth=0)
