"""Launcher: the IK unit's Verilog (from ``amaranth.back.verilog``) under cocotb on
Icarus and Verilator, checked against the bit-true model."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import toolchain
from cosim.ik_run import CLOCK_HZ
from reference import kinematics as kin
from hdl.models.ik import encode_pose, solve_raw
from description.robot import load_robot
from hdl.ik import COUNTS_WIDTH, IK
from hdl.verilog import to_verilog


HERE = Path(__file__).resolve().parent
#: Requests per robot and simulator: reachable poses plus the flag cases.
CASES = 40


def _cases(robot, plan):
    rng = np.random.default_rng(7)
    q = rng.uniform(robot.position_min, robot.position_max, size=(CASES, robot.dof))
    poses = kin.forward(robot, q)
    poses[:, :3] *= 1e3
    poses[:, 3:] = np.degrees(poses[:, 3:])
    extra = len(kin.POSE_NAMES[robot.kinematics]) - 3
    poses = list(poses) + [[5000.0, 0, 0] + [0.0] * extra, [0.0, 0.0, 300.0] + [0.0] * extra,
                           [-300.0, -10.0, 300.0] + [0.0] * extra]
    out = []
    for i, pose in enumerate(poses):
        raw = encode_pose(plan, pose)
        elbow = i % 2
        r = solve_raw(plan, *raw, elbow=elbow)
        out.append({"raw": list(raw), "elbow": elbow,
                    "expect": {"counts": list(r.counts), "position": list(r.position),
                               "out_of_reach": r.out_of_reach,
                               "joint_limit": list(r.joint_limit)}})
    return out


@pytest.mark.cocotb
@pytest.mark.parametrize("robot_name", ["rvm1", "scara"])
@pytest.mark.parametrize("sim", ["icarus", "verilator"])
def test_ik_on_simulator(sim, robot_name, tmp_path, monkeypatch):
    tool = toolchain.iverilog() if sim == "icarus" else toolchain.verilator()
    if not tool.found:
        pytest.skip(tool.reason)
    if sim == "verilator":
        if not toolchain.cxx().found:
            pytest.skip(toolchain.cxx().reason)
        # The wheel's verilated.mk lacks the precompiled-header flag; this design is big
        # enough for Verilator to use a PCH, so make must be given it.
        monkeypatch.setenv("MAKEFLAGS", toolchain.VERILATOR_MAKEFLAGS[1])
    from cocotb_tools.runner import get_runner

    robot = load_robot(robot_name)
    dut = IK(robot)
    top = f"ik_{robot_name}"
    src = tmp_path / f"{top}.v"
    src.write_text(f"// motion-ic: hdl.ik.IK(load_robot({robot_name!r})) for cocotb\n"
                   + to_verilog(dut, top))
    inputs = ["x", "y", "z"] + (["pitch", "roll"] if robot.kinematics == "rvm1" else ["yaw"])
    spec = {"dof": robot.dof, "counts_width": COUNTS_WIDTH, "latency": dut.latency,
            "clock_ns": 1e9 / CLOCK_HZ, "inputs": inputs, "cases": _cases(robot, dut.plan)}
    cases = tmp_path / "cases.json"
    cases.write_text(json.dumps(spec))

    runner = get_runner(sim)
    runner.build(sources=[src], hdl_toplevel=top, build_dir=tmp_path / "build",
                 build_args=list(toolchain.VERILATOR_WARNINGS) if sim == "verilator" else [],
                 timescale=("1ns", "1ps"), always=True)
    xml = tmp_path / "results.xml"
    try:
        runner.test(hdl_toplevel=top, test_module="ik_tb", build_dir=tmp_path / "build",
                    test_dir=tmp_path, results_xml=str(xml),
                    extra_env={"IK_CASES": str(cases),
                               "PYTHONPATH": os.pathsep.join([str(HERE), *sys.path])})
    except SystemExit:
        pass       # the runner exits on a failing test; the results file says which
    from cocotb_tools.check_results import get_results
    total, failed = get_results(xml)
    assert total == 1 and failed == 0, f"cocotb IK bench failed on {sim}: see {xml}"
