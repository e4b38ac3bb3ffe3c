"""The Verilator build converts the IK unit the plan names, not always the pipelined one,
and builds profile-guided when asked."""

import pytest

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


def test_profile_guided_build_when_asked_and_by_default_outside_the_suite(monkeypatch, tmp_path):
    from cosim.engines.base import EngineError, EngineUnavailable
    from cosim.engines.verilator import VerilatorEngine, pgo_default

    # The suite builds without a profile (tests/conftest.py); a user's default is with one.
    assert not pgo_default()
    monkeypatch.delenv("MOTION_IC_PGO")
    assert pgo_default()
    monkeypatch.setenv("MOTION_IC_PGO", "yes")
    with pytest.raises(EngineError, match=r"MOTION_IC_PGO must be 0 .* or 1"):
        pgo_default()
    monkeypatch.setenv("MOTION_IC_PGO", "0")
    logs = {}
    # The default build is the one-axis IC the other tests use from the common cache; the
    # profile-guided one is built here.
    for pgo, cache in ((True, tmp_path), (None, None)):
        try:
            engine = VerilatorEngine(ICPlan.build(1), pgo=pgo, cache_dir=cache)
        except EngineUnavailable as exc:
            pytest.skip(str(exc))
        with engine:
            logs[pgo] = (engine.library.parent / "build.log").read_text()
    assert "-fprofile-use" in logs[True] and "training run" in logs[True]
    assert "-fprofile" not in logs[None]


def test_verilog_of_a_plan_is_cached_by_plan_and_gateware_source(monkeypatch, tmp_path):
    """The IC's Verilog is converted once per plan and gateware source: a second build
    reads the text the first wrote; another plan, or a changed source, converts again; an IC
    given as an elaboratable is converted as it is."""
    from cosim.engines import build as build_module
    from hdl.axis import ServoEngine, ServoUnit
    from hdl.qep import QEPBank
    from hdl.top import MotionIC, MotionICWithoutIK

    plan = ICPlan.build(robot="scara")
    first = _build_plan(plan, trace=False, opt="-O3", cache_dir=tmp_path)[0]
    written = sorted(p.name for p in (tmp_path / "verilog").iterdir())
    # The IC without its IK unit, its servo (the engine with the axes' logic) and its
    # QEPs; the unit, the servo, the QEPs.
    assert len(written) == 4 and not any(name.endswith(".tmp") for name in written)
    fresh = convert_with_header(
        Design("motion_ic", MotionICWithoutIK(plan, engine_outside=True, qep_outside=True,
                                              controls_outside=True),
               plan.parameters),
        command=build_module._COMMAND)
    assert first["motion_ic"] == fresh
    fresh = convert_with_header(
        Design("motion_ic_engine", ServoUnit(plan.axis, plan.n_axes), plan.parameters),
        command=build_module._COMMAND)
    assert first["motion_ic_engine"] == fresh
    # Without the axes' logic the engine is the datapaths alone, cached apart.
    engine_only = _build_plan(plan, trace=False, opt="-O3", split_controls=False,
                              cache_dir=tmp_path)[0]
    assert len(list((tmp_path / "verilog").iterdir())) == 6
    fresh = convert_with_header(
        Design("motion_ic_engine", ServoEngine(plan.axis, plan.n_axes), plan.parameters),
        command=build_module._COMMAND)
    assert engine_only["motion_ic_engine"] == fresh
    fresh = convert_with_header(
        Design("motion_ic", MotionICWithoutIK(plan, engine_outside=True, qep_outside=True),
               plan.parameters),
        command=build_module._COMMAND)
    assert engine_only["motion_ic"] == fresh
    assert engine_only["motion_ic_qep"] == first["motion_ic_qep"]
    fresh = convert_with_header(
        Design("motion_ic_qep", QEPBank(plan.axis.qep, plan.n_axes), plan.parameters),
        command=build_module._COMMAND)
    assert first["motion_ic_qep"] == fresh

    converted = []
    real = build_module.convert_with_header

    def counting(design, **kwargs):
        converted.append(design.name)
        return real(design, **kwargs)

    monkeypatch.setattr(build_module, "convert_with_header", counting)
    again = _build_plan(plan, trace=False, opt="-O3", cache_dir=tmp_path)[0]
    assert again == first and converted == []
    # A trace build keeps the IC whole: a module of its own in the cache.
    _build_plan(plan, trace=True, opt="-O3", cache_dir=tmp_path)
    assert converted == ["motion_ic"]
    other = ICPlan.build(robot="scara", ik_variant="folded")
    _build_plan(other, trace=False, opt="-O3", cache_dir=tmp_path)
    assert converted == ["motion_ic", "motion_ic", "motion_ic_ik", "motion_ic_engine",
                         "motion_ic_qep"]
    monkeypatch.setattr(build_module, "_gateware_digest", lambda: "edited source")
    _build_plan(plan, trace=False, opt="-O3", cache_dir=tmp_path)
    assert converted[5:] == ["motion_ic", "motion_ic_ik", "motion_ic_engine", "motion_ic_qep"]
    _build_plan(MotionIC(plan=plan), trace=True, opt="-O3", cache_dir=tmp_path)
    _build_plan(MotionIC(plan=plan), trace=True, opt="-O3", cache_dir=tmp_path)
    assert converted[9:] == ["motion_ic", "motion_ic"]
    # The digest covers the gateware's source files.
    monkeypatch.undo()
    digest = build_module._gateware_digest()
    assert isinstance(digest, str) and len(digest) == 64
    monkeypatch.setenv("AMARANTH_USE_YOSYS", "system")
    build_module._gateware_digest.cache_clear()
    try:
        assert build_module._gateware_digest() is None
    finally:
        build_module._gateware_digest.cache_clear()


def test_units_built_from_the_cache_leave_no_unused_elaboratable_warnings():
    """A unit whose Verilog comes from the cache is never elaborated; neither it nor the
    axes, loops and QEPs it holds may warn of it (``motion-ic bench`` printed 160 such
    warnings)."""
    import subprocess
    import sys

    from cosim.engines.build import _silence
    from description.plan import ICPlan
    from hdl.axis import ServoUnit

    plan = ICPlan.build(robot="rvm1")
    unit = ServoUnit(plan.axis, plan.n_axes)
    _silence(unit)
    held = [unit, *unit.axes, *(axis.qep for axis in unit.axes)]
    assert all(getattr(obj, "_MustUse__silence", False) for obj in held)
    # The same in a process of its own, where Amaranth's warnings appear at exit.
    # Amaranth warns only once anything has been elaborated (as any build has by then), and
    # of objects in reference cycles only when the collector frees them.
    code = ("import gc\n"
            "from amaranth.hdl import Fragment, Module\n"
            "from description.plan import ICPlan\n"
            "from hdl.axis import ServoUnit\n"
            "from cosim.engines.build import _silence\n"
            "Fragment.get(Module(), None)\n"
            "plan = ICPlan.build(robot='rvm1')\n"
            "_silence(ServoUnit(plan.axis, plan.n_axes))\n"
            "ServoUnit(plan.axis, plan.n_axes)\n"      # not silenced: it must warn
            "gc.collect()\n")
    err = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stderr
    # Only the second unit's objects warn: one ServoUnit, so one SharedTrips etc.
    assert err.count("UnusedElaboratable:") > 0
    assert err.count("hdl.axis.ServoUnit object") == 1
