"""The Verilator build converts the IK unit the plan names, not always the pipelined one."""

from cosim.engines.build import IK_TOP, _build_plan
from description.plan import ICPlan
from hdl.ik_folded import ik_unit
from hdl.verilog import Design, convert_with_header


def test_split_build_takes_the_plans_ik_variant():
    sources = {}
    for variant in ("pipelined", "folded"):
        plan = ICPlan.build(robot="scara", ik_variant=variant)
        built = _build_plan(plan, trace=False, opt="-O3")[0]
        sources[variant] = built[IK_TOP]
        unit = ik_unit(plan.robot, variant, **plan.ik_options)
        want = convert_with_header(Design(IK_TOP, unit, {"robot": plan.robot.name}),
                                   command="x")
        # The header aside, the text is the unit of the plan's variant.
        body = lambda text: text[text.index("module "):]
        assert body(built[IK_TOP]) == body(want)
    assert sources["pipelined"] != sources["folded"]
