"""The one block catalogue: what ``motion-ic verilog`` writes and ``motion-ic synth`` sizes."""

import pytest

from hdl.catalogue import CATALOGUE, Build, block_names, factories, made
from description.plan import ICPlan
from hdl.verilog import blocks

#: The files ``motion-ic verilog`` writes for every build: the shared servo's loop datapaths,
#: or with the per-axis servo each axis's loops.
ALWAYS = ["motion_ic", "axis", "qep", "pwm", "speed_estimator", "loop_timer"]
LOOPS = {"shared": ["shared_position", "shared_speed"], "per_axis": ["pi_position", "pi_speed"]}
CURRENT = {"shared": "shared_current", "per_axis": "pi_current"}


@pytest.mark.parametrize("servo", sorted(LOOPS))
@pytest.mark.parametrize("kwargs,extra", [
    (dict(robot="rvm1"), ["ik"]),
    (dict(robot="scara", current_loop=True), ["current", "ik"]),
    (dict(n_axes=2), []),
])
def test_verilog_blocks_are_built_from_the_ics_plan(kwargs, extra, servo):
    plan = ICPlan.build(**kwargs, servo=servo)
    designs = blocks(plan)
    extra = [CURRENT[servo] if name == "current" else name for name in extra]
    assert [d.name for d in designs] == ALWAYS + LOOPS[servo] + extra
    assert by_name_shared(designs) == (servo == "shared")
    by_name = {d.name: d.elaboratable for d in designs}
    assert by_name["motion_ic"].plan is plan and by_name["axis"].plan is plan.axis
    assert by_name["qep"].plan is plan.axis.qep and by_name["loop_timer"].plan is plan.timer
    if "ik" in extra:
        assert by_name["ik"].plan.robot is plan.robot


def by_name_shared(designs):
    """Whether the written axis leaves its loops outside, as the shared servo's does."""
    return {d.name: d.elaboratable for d in designs}["axis"].shared


def test_synth_blocks_are_built_fresh_from_their_build():
    names = block_names("synth")
    assert names == ["cordic", "ik_rvm1", "ik_scara", "motion_ic", "servo", "axis", "qep",
                     "pwm", "carrier", "pwm_channel", "shared_position", "shared_speed"]
    pairs = dict(factories(names, robot="rvm1"))
    assert pairs["qep"]() is not pairs["qep"]()
    assert pairs["ik_scara"]().plan.kinematics == "scara"
    assert repr(pairs["ik_scara"]) == "hdl.top.MotionIC(robot='scara'): the IK unit"
    assert repr(pairs["pwm"]) == "hdl.top.MotionIC(robot='rvm1'): H-bridge PWM of axis 0"
    # The shared carrier and the per-axis channel are the two halves of that PWM.
    pwm, carrier, channel = pairs["pwm"](), pairs["carrier"](), pairs["pwm_channel"]()
    assert carrier.plan == pwm.plan == channel.plan
    assert channel.signature.members["carrier"].signature == carrier.signature.flip()


def test_a_block_the_build_lacks_is_left_out():
    assert made(Build("rvm1"), ["pi_current"]) == []
    (_, factory), = factories(["pi_current"], robot="rvm1")
    with pytest.raises(ValueError, match=r"^hdl\.top\.MotionIC\(robot='rvm1'\) has no block "
                                         r"'pi_current'$"):
        factory()


def test_every_block_is_taken_by_a_tool():
    assert all(block.verilog or block.synth for block in CATALOGUE.values())
    with pytest.raises(ValueError, match=r"^tool must be 'verilog' or 'synth', not 'yosys'$"):
        block_names("yosys")
