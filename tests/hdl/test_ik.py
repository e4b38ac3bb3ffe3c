import math

import numpy as np
import pytest
from amaranth.hdl import Const, Module, Signal, signed
from amaranth.sim import Simulator

from cosim.ik_run import (CLOCK_HZ, IKInputError, accuracy, accuracy_summary,
                          random_poses, solve)
from reference import kinematics as kin
from hdl.models.ik import encode_pose, solve_raw
from description.robot import load_robot
from hdl.ik import (DEFAULT_ANGLE_BITS, IK, IKPlan, LENGTH_FORMAT, _below,
                    _minus_round_shift, _round_shift, _square, _times_const)


ROBOTS = ["rvm1", "scara"]
#: Seed 003: the FPGA IK took 840 ns.
SEED_IK_NS = 840
#: Accuracy goals of issue 3.
JOINT_GOAL_DEG = 1e-3
POSITION_GOAL_M = 10e-6
ACCURACY_POSES = 10_000


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return load_robot(request.param)


def run_gateware(dut, requests):
    """Run ``(raw, elbow)`` requests one after the other; return outputs and cycle counts."""
    names = ["x", "y", "z"] + (["pitch", "roll"] if dut.plan.kinematics == "rvm1" else ["yaw"])
    results = []

    async def bench(ctx):
        for raw, elbow in requests:
            for name, value in zip(names, raw):
                ctx.set(getattr(dut, name), value)
            ctx.set(dut.elbow, elbow)
            ctx.set(dut.start, 1)
            await ctx.tick()
            ctx.set(dut.start, 0)
            # Inputs are sampled at start: changing them now must not matter.
            for name in names:
                ctx.set(getattr(dut, name), 0)
            cycles = 1
            while not ctx.get(dut.done):
                assert ctx.get(dut.busy)
                assert cycles < dut.latency, \
                    f"IK done still low {dut.latency} cycles (its latency) after start, {raw}"
                await ctx.tick()
                cycles += 1
            results.append((
                tuple(ctx.get(dut.counts[i]) for i in range(dut.plan.dof)),
                tuple(ctx.get(dut.position[i]) for i in range(dut.plan.dof)),
                bool(ctx.get(dut.out_of_reach)),
                tuple(bool((ctx.get(dut.joint_limit) >> i) & 1) for i in range(dut.plan.dof)),
                cycles))

    sim = Simulator(dut)
    sim.add_clock(1 / CLOCK_HZ)
    sim.add_testbench(bench)
    sim.run()
    return results


def mixed_requests(robot, plan, n, seed):
    """Reachable poses, both elbows, plus unreachable and limit-violating ones."""
    rng = np.random.default_rng(seed)
    requests = []
    for pose in random_poses(robot, n, seed):
        requests.append((encode_pose(plan, pose), int(rng.integers(0, 2))))
    reach = sum(plan.links) + (plan.tool_mm if robot.kinematics == "rvm1" else 0)
    extra = [
        [reach * 2, 0, 300], [0, 0, 300], [-reach * 0.5, 1.0, 300], [10, 10, 300],
        [LENGTH_FORMAT.max, LENGTH_FORMAT.min, LENGTH_FORMAT.max], [0.0005, 0, 400],
    ]
    for xyz in extra:
        pose = xyz + [0.0] * (len(kin.POSE_NAMES[robot.kinematics]) - 3)
        requests.append((encode_pose(plan, pose), 0))
    return requests


@pytest.mark.parametrize("name", ROBOTS)
def test_gateware_equals_bit_true_model(name):
    robot = load_robot(name)
    dut = IK(robot)
    requests = mixed_requests(robot, dut.plan, 150, seed=3)
    got = run_gateware(dut, requests)
    for (raw, elbow), g in zip(requests, got):
        expect = solve_raw(dut.plan, *raw, elbow=elbow)
        assert g[:4] == (expect.counts, expect.position, expect.out_of_reach,
                         expect.joint_limit), raw
        assert g[4] == dut.latency


@pytest.mark.slow
@pytest.mark.parametrize("name", ROBOTS)
def test_gateware_equals_bit_true_model_long(name, slow_level):
    robot = load_robot(name)
    dut = IK(robot)
    n = 250 if slow_level == "reduced" else 5000
    requests = mixed_requests(robot, dut.plan, n, seed=11)
    got = run_gateware(dut, requests)
    for (raw, elbow), g in zip(requests, got):
        expect = solve_raw(dut.plan, *raw, elbow=elbow)
        assert g[:4] == (expect.counts, expect.position, expect.out_of_reach,
                         expect.joint_limit), raw


def test_rvm1_latency_beats_seed():
    dut = IK("rvm1")
    plan = dut.plan
    pose = encode_pose(plan, [94.3, 303.5, 403.9, -30.0, 0.0])
    (*_, cycles), = run_gateware(dut, [(pose, 0)])
    assert cycles == dut.latency
    assert cycles / CLOCK_HZ * 1e9 <= SEED_IK_NS


def test_accuracy_against_float_reference(robot):
    a = accuracy(robot.name, ACCURACY_POSES, seed=1)
    assert a["poses"] > ACCURACY_POSES // 2
    assert a["model_out_of_reach"] == 0
    rev = np.array([j.kind == "revolute" for j in robot.joints])
    err = np.abs(a["joint_error"])
    bound = a["bound"]
    # Every joint inside the design's predicted bound, every tool point inside the goal.
    assert (err[:, rev] <= bound[:, None]).all()
    assert a["position_error"].max() <= POSITION_GOAL_M
    # The goal holds wherever the prediction says it can: away from the stretched arm.
    inside = bound <= math.radians(JOINT_GOAL_DEG)
    assert np.degrees(err[inside][:, rev].max()) <= JOINT_GOAL_DEG
    # Counts: the gateware rounds its own angle, so it can differ from the rounded
    # reference only by the counts its angle error spans, plus one at a rounding boundary.
    per_unit = np.array([j.counts_per_joint_unit for j in robot.joints])
    assert (np.abs(a["count_error"]) <= 1 + np.floor(err * per_unit)).all()


def test_finer_angles_shrink_the_error_near_the_stretched_arm():
    # The RV-M1's worst joints are those with the arm nearly straight, where the wrist
    # point's rounding is amplified as 1/sin(elbow); the default's two more angle bits than
    # 24 refine the tool vector's rotation and the CORDIC, for a few cycles more (a longer
    # square root and one more CORDIC stage per pass), still inside seed 003's 42.
    coarse = accuracy_summary("rvm1", ACCURACY_POSES, seed=4, angle_bits=DEFAULT_ANGLE_BITS - 2)
    fine = accuracy_summary("rvm1", ACCURACY_POSES, seed=4)
    assert coarse["latency_cycles"] < fine["latency_cycles"] <= 42
    assert fine["within_predicted_bound"] and coarse["within_predicted_bound"]
    assert max(fine["max_joint_error_deg"].values()) \
        < max(coarse["max_joint_error_deg"].values()) / 2
    assert fine["max_position_error_um"] <= coarse["max_position_error_um"]


@pytest.mark.parametrize("name,pose,message", [
    ("rvm1", [1000, 0, 300, 0, 0], r"out of reach: the wrist \(J4 axis\) is 929\.\d+ mm"),
    ("rvm1", [0, 0, 500, 0, 0], r"within 1 mm of the J1 axis"),
    ("rvm1", [-300, -10, 300, 0, 0], r"J1 = -178\.\d+ deg is outside its range \[-150, 150\]"),
    ("rvm1", [float("nan"), 0, 300, 0, 0], r"x must be a finite number"),
    ("rvm1", [0, 1e6, 300, 0, 0], r"y = 1000000\.0 mm does not fit the input format Q15\.16"),
    ("scara", [100, 0, 500, 0], r"tool axis is 100\.000 mm from the shoulder, the arm reaches 300 \.\.\. 700"),
    ("scara", [400, 300, 900, 0], r"J3 = -300\.0000 mm is outside its range \[0, 240\] mm"),
    ("scara", [400, 300, float("inf"), 0], r"z must be a finite number"),
])
@pytest.mark.parametrize("engine", ["hdl", "float"])
def test_bad_pose_is_an_error(name, pose, message, engine):
    if engine == "float" and "format" in message:
        pytest.skip("the float engine has no input format")
    with pytest.raises(IKInputError, match=message):
        solve(name, pose, engine=engine)


def test_flags_in_hardware():
    dut = IK("rvm1")
    plan = dut.plan
    reach = sum(plan.links) + plan.tool_mm
    requests = [
        (encode_pose(plan, [reach + 1, 0, 250, 0, 0]), 0),    # beyond the coarse reach
        (encode_pose(plan, [300, 0, 600, 0, 0]), 0),          # beyond the arm's reach
        (encode_pose(plan, [-300, -10, 300, 0, 0]), 0),       # J1 beyond -150 deg
        (encode_pose(plan, [300, 0, 300, 0, 0]), 1),          # elbow down: J3 < 0
    ]
    got = run_gateware(dut, requests)
    assert [g[2] for g in got] == [True, True, False, False]
    assert got[0][3] == got[1][3] == (False,) * plan.dof
    assert got[2][3] == (True, False, False, False, False)
    assert got[3][3][2]


def test_gateware_run_gives_up_at_its_bound():
    """``motion-ic ik`` waits for ``done`` no longer than the plan's latency; a unit that
    has not finished by the bound is an error naming what was awaited and the bound."""
    from cosim.ik_run import _run_gateware
    plan = IKPlan(load_robot("rvm1"))
    raw = encode_pose(plan, [220.0, 200.0, 300.0, -20.0, 15.0])
    assert _run_gateware("rvm1", raw, 0)["cycles"] == plan.latency
    bound = plan.latency - 1
    with pytest.raises(TimeoutError, match=rf"^IK unit of rvm1 \(plan latency {plan.latency} "
                                           rf"cycles\): done still low {bound} cycles after "
                                           rf"start$"):
        _run_gateware("rvm1", raw, 0, bound=bound)


def test_hdl_and_float_engines_agree():
    pose = [220.0, 200.0, 300.0, -20.0, 15.0]
    hdl = solve("rvm1", pose, engine="hdl")
    ref = solve("rvm1", pose, engine="float")
    assert hdl["latency_cycles"] == IKPlan(load_robot("rvm1")).latency
    for a, b in zip(hdl["joints"], ref["joints"]):
        assert abs(a["value"] - b["value"]) <= JOINT_GOAL_DEG
        assert abs(a["counts"] - b["counts"]) <= 1


@pytest.mark.parametrize("kwargs,message", [
    (dict(angle_bits=12), r"angle_bits must be an integer in \[16, 30\]"),
    (dict(iterations_per_cycle=9), r"iterations_per_cycle must be an integer in \[1, 8\]"),
    (dict(sqrt_steps_per_cycle=0), r"sqrt_steps_per_cycle must be an integer in \[1, 8\]"),
])
def test_bad_configuration(kwargs, message):
    with pytest.raises(ValueError, match=message):
        IKPlan(load_robot("rvm1"), **kwargs)


def test_synth_rejects_bad_arguments():
    from cosim.synth import synth
    with pytest.raises(ValueError, match=r"target must be one of intel, ecp5, not 'ice40'"):
        synth("ice40")
    with pytest.raises(ValueError, match=r"blocks must be \(name, factory\) pairs"):
        synth("intel", blocks=["ik"])


@pytest.mark.slow
def test_ik_places_and_routes_at_the_system_clock(tmp_path):
    """The RV-M1 IK unit on an ECP5 after nextpnr: Fmax at or above the 50 MHz clock."""
    from cosim.synth import DEFAULT_BLOCKS, SynthToolMissing, synth
    blocks = [b for b in DEFAULT_BLOCKS if b[0] == "ik_rvm1"]
    try:
        result = synth("ecp5", pnr=True, blocks=blocks, workdir=tmp_path)
    except SynthToolMissing as exc:
        # Only a tool that is not installed skips; one that fails fails the test.
        pytest.skip(str(exc))
    entry = result["blocks"]["ik_rvm1"]
    assert entry["fmax_mhz"] >= CLOCK_HZ / 1e6, entry["critical_path"]


def comb_values(build, width, values, out_width):
    """Values of the combinational function ``build(m, a)`` of a signed ``width``-bit input."""
    a = Signal(signed(width))
    o = Signal(out_width)
    m = Module()
    m.d.comb += o.eq(build(m, a))
    got = []

    async def bench(ctx):
        for v in values:
            ctx.set(a, v)
            got.append(ctx.get(o))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    return got


@pytest.mark.parametrize("width", [28, 32, 35, 36])
def test_square_from_halves_is_exact(width):
    rng = np.random.default_rng(width)
    lo, hi = -(1 << (width - 1)), (1 << (width - 1)) - 1
    values = [lo, hi, 0, -1, 1, lo + 1] + [int(v) for v in rng.integers(lo, hi, 200)]
    got = comb_values(lambda m, a: _square(m, a, "t"), width, values, 2 * width)
    assert got == [v * v for v in values]


@pytest.mark.parametrize("const,shift", [(113164503248, 26), ((1 << 40) - 1, 30),
                                         ((5 << 35) + 12345, 3)])
def test_product_by_a_wide_constant_is_exact(const, shift):
    rng = np.random.default_rng(shift)
    width = 26
    lo, hi = -(1 << (width - 1)), (1 << (width - 1)) - 1
    values = [lo, hi, 0, -1, 1] + [int(v) for v in rng.integers(lo, hi, 200)]
    out = width + const.bit_length() - shift + 1
    got = comb_values(lambda m, a: _times_const(m, a, const, shift, "t"), width, values, out)
    assert got == [((v * const) >> shift) % (1 << out) for v in values]


@pytest.mark.parametrize("const", [-129, -128, -100, -1, 0, 1, 37, 127, 128])
def test_comparison_with_a_constant(const):
    values = list(range(-128, 128))
    got = comb_values(lambda m, a: _below(a, const), 8, values, 1)
    assert got == [int(v < const) for v in values]


@pytest.mark.parametrize("a", [0, 5, -7, 511, -512])
def test_rounding_rides_in_the_subtraction(a):
    values = list(range(-(1 << 10), 1 << 10, 3)) + [-(1 << 15), (1 << 15) - 1, 31, 32, -33]
    got = comb_values(lambda m, v: _minus_round_shift(Const(a, signed(10)), v, 6, 10),
                      16, values, 10)
    assert got == [(a - _round_shift(v, 6)) % (1 << 10) for v in values]
