"""The IC's blocks by name: the one list that ``motion-ic verilog`` (the files it writes),
``motion-ic synth`` (the blocks it sizes) and the CLI's block names read.

A :class:`Block` builds its elaboratable, with the parameters that name it in a Verilog
header, for one :class:`Build` of the IC (robot and current loop). Every block is built
from its part of the build's :class:`~description.plan.ICPlan`, the part the IC builds its
own instance from, so a block's Verilog is the block as the IC instantiates it, and nothing
is built that is not then converted.
"""

from dataclasses import dataclass

from description.plan import DEFAULT_CLOCK_HZ, ICPlan

from .axis import Axis
from .cordic import Cordic
from .ik import IKPlan
from .ik_folded import ik_unit
from .loops import PI, SharedLoops
from .pwm import PWM, Carrier, PWMChannel
from .qep import QEP
from .speed import SpeedEstimates, SpeedEstimator
from .timers import LoopTimer
from .top import MotionIC


__all__ = ["Build", "Block", "CATALOGUE", "block_names", "made", "factories"]


class Build:
    """One configuration of the IC; its plan is made on first use.

    Parameters
    ----------
    robot : str or None
        Robot whose joints size the IC and whose IK unit it carries; None: no IK unit.
    current_loop : bool
        Every axis has the inner PI current loop.
    ik_variant : {"pipelined", "folded"}
        The IK unit the IC carries (:attr:`description.plan.ICPlan.ik_variant`).
    clk_freq : float
        System clock, Hz (:data:`description.plan.CLOCKS_HZ`).
    """

    def __init__(self, robot="rvm1", *, current_loop=False, ik_variant="pipelined",
                 clk_freq=DEFAULT_CLOCK_HZ):
        self.robot = robot
        self.current_loop = bool(current_loop)
        self.ik_variant = ik_variant
        self.clk_freq = clk_freq
        self._plan = None

    @classmethod
    def of(cls, plan):
        """The build of an existing :class:`~description.plan.ICPlan` (or of the plan of an
        IC)."""
        plan = getattr(plan, "plan", plan)
        if not isinstance(plan, ICPlan):
            raise TypeError(f"plan must be an ICPlan or a MotionIC, not {plan!r}")
        build = cls(plan.robot.name if plan.robot is not None else None,
                    current_loop=plan.current_loop, ik_variant=plan.ik_variant,
                    clk_freq=plan.clk_freq)
        build._plan = plan
        return build

    @property
    def plan(self):
        """The :class:`~description.plan.ICPlan` of this build (built once)."""
        if self._plan is None:
            self._plan = ICPlan.build(robot=self.robot, current_loop=self.current_loop,
                                      ik_variant=self.ik_variant, clk_freq=self.clk_freq)
        return self._plan

    def __repr__(self):
        loop = ", current_loop=True" if self.current_loop else ""
        if self.ik_variant != "pipelined":
            loop += f", ik_variant={self.ik_variant!r}"
        clock = f", clk_freq={self.clk_freq:g}" if self.clk_freq != DEFAULT_CLOCK_HZ else ""
        return f"hdl.top.MotionIC(robot={self.robot!r}{loop}{clock})"


@dataclass(frozen=True)
class Block:
    """A block of the IC.

    Attributes
    ----------
    name : str
        Module and file name (``qep`` -> ``qep.v``).
    doc : str
        What the block is, in the build's terms.
    make : callable
        ``make(build)`` -> ``(elaboratable, parameters)``, or None when the build has no
        such block (no current loop, no IK unit).
    verilog : bool
        ``motion-ic verilog`` writes it.
    synth : bool
        ``motion-ic synth`` sizes it by default and accepts it in ``--blocks``.
    on_request : bool
        With ``synth``: ``motion-ic synth`` sizes it only when ``--blocks`` names it (a
        variant of a block that it sizes by default).
    robot : str or None
        The block is taken from an IC for this robot whatever the build asked for
        (``ik_scara`` beside an RV-M1 IC).
    ik_variant : str or None
        The block is taken from an IC with this IK unit whatever the build asked for
        (``ik_rvm1_folded`` beside a pipelined IC).
    """

    name: str
    doc: str
    make: object
    verilog: bool = False
    synth: bool = False
    on_request: bool = False
    robot: str | None = None
    ik_variant: str | None = None

    def build_for(self, build):
        """The build this block is taken from when ``build`` is asked for."""
        robot = build.robot if self.robot is None else self.robot
        variant = build.ik_variant if self.ik_variant is None else self.ik_variant
        if (robot, variant) == (build.robot, build.ik_variant):
            return build
        return Build(robot, current_loop=build.current_loop, ik_variant=variant,
                     clk_freq=build.clk_freq)


def _pi(pick):
    def make(build):
        loop = pick(build.plan.axis)
        if loop is None or build.plan.servo == "shared":
            return None
        return PI(plan=loop), loop.parameters
    return make


def _servo_plan(plan, servo):
    """``plan`` without its IK unit, with the servo architecture ``servo``."""
    return ICPlan.build(plan.n_axes, clk_freq=plan.clk_freq, current_loop=plan.current_loop,
                        speed_log2=plan.timer.speed_log2, pos_ratio=plan.timer.pos_ratio,
                        servo=servo, **plan.axis_options)


def _servo(servo):
    def make(build):
        part = _servo_plan(build.plan, servo)
        return MotionIC(plan=part), part.parameters
    return make


def _shared(pick):
    def make(build):
        loop = pick(build.plan.axis)
        if loop is None or build.plan.servo != "shared":
            return None
        n = build.plan.n_axes
        return SharedLoops(plan=loop, n=n), {**loop.parameters, "n": n}
    return make


def _speed_estimator(build):
    plan = build.plan
    part = plan.axis.speed_estimator
    if part.shared:
        return SpeedEstimates(plan=part, n=plan.n_axes), {**part.parameters, "n": plan.n_axes}
    return SpeedEstimator(plan=part), part.parameters


def _ik_plan(build):
    plan = build.plan
    return IKPlan(plan.robot, **plan.ik_options) if plan.has_ik else None


def _ik(build):
    ik_plan = _ik_plan(build)
    if ik_plan is None:
        return None
    plan = build.plan
    unit = ik_unit(plan.robot, plan.ik_variant, **plan.ik_options)
    parameters = {"robot": plan.robot.name, "angle_bits": ik_plan.angle_bits,
                  **({"pipelined": True} if ik_plan.pipelined else {}),
                  "latency": unit.latency}
    if plan.ik_variant != "pipelined":
        parameters["ik_variant"] = plan.ik_variant
    return unit, parameters


def _cordic(build):
    ik_plan = _ik_plan(build)
    if ik_plan is None:
        return None
    p = ik_plan.cordic
    parameters = dict(xy_width=p.xy_width, angle_bits=p.angle_bits,
                      min_magnitude=p.min_magnitude,
                      iterations_per_cycle=p.iterations_per_cycle, compensate_gain=False,
                      z_in_frac_bits=p.z_in_frac_bits, rotate_magnitude=p.rotate_magnitude,
                      **({"pre_register": True} if p.pre_register else {}))
    return Cordic(**parameters), parameters


def _from_plan(cls, pick):
    """A block ``cls`` built from the plan ``pick(build.plan)``."""
    def make(build):
        part = pick(build.plan)
        return cls(plan=part), part.parameters
    return make


#: Every block, by name, in the order the tools list them.
CATALOGUE = {block.name: block for block in (
    Block("cordic", "hdl.cordic.Cordic as configured inside the IK unit", _cordic,
          synth=True),
    Block("ik_rvm1", "the IK unit", _ik, synth=True, robot="rvm1"),
    Block("ik_scara", "the IK unit", _ik, synth=True, robot="scara"),
    Block("motion_ic", "the whole IC",
          _from_plan(MotionIC, lambda plan: plan), verilog=True, synth=True),
    Block("ik_rvm1_folded", "the folded IK unit", _ik, synth=True, on_request=True,
          robot="rvm1", ik_variant="folded"),
    Block("ik_scara_folded", "the folded IK unit", _ik, synth=True, on_request=True,
          robot="scara", ik_variant="folded"),
    Block("motion_ic_folded", "the whole IC with the folded IK unit",
          _from_plan(MotionIC, lambda plan: plan), synth=True,
          on_request=True, ik_variant="folded"),
    Block("servo", "the IC without its IK unit: axes, shared loop datapaths, timer, bus",
          _servo("shared"), synth=True),
    Block("servo_per_axis", "the IC without its IK unit, a loop datapath per axis",
          _servo("per_axis"), synth=True, on_request=True),
    Block("axis", "axis 0 (with the shared servo, its loops outside)",
          lambda build: (Axis(plan=build.plan.axis, shared=build.plan.servo == "shared"),
                         build.plan.axis.parameters),
          verilog=True, synth=True),
    Block("qep", "quadrature decoder of axis 0",
          _from_plan(QEP, lambda plan: plan.axis.qep), verilog=True, synth=True),
    Block("pwm", "H-bridge PWM of axis 0",
          _from_plan(PWM, lambda plan: plan.axis.pwm), verilog=True, synth=True),
    Block("carrier", "PWM carrier, one for every axis",
          _from_plan(Carrier, lambda plan: plan.axis.pwm), synth=True),
    Block("pwm_channel", "H-bridge PWM of axis 0 without its carrier",
          _from_plan(PWMChannel, lambda plan: plan.axis.pwm), synth=True),
    Block("speed_estimator", "speed estimator of axis 0 (of every axis, one subtractor, "
          "with the shared servo at 50 MHz)", _speed_estimator, verilog=True),
    Block("loop_timer", "the loop timer",
          _from_plan(LoopTimer, lambda plan: plan.timer), verilog=True),
    Block("pi_position", "position loop of axis 0 (per-axis servo)",
          _pi(lambda axis: axis.pos_loop), verilog=True),
    Block("pi_speed", "speed loop of axis 0 (per-axis servo)", _pi(lambda axis: axis.spd_loop),
          verilog=True),
    Block("pi_current", "current loop of axis 0 (per-axis servo, current-loop builds)",
          _pi(lambda axis: axis.cur_loop), verilog=True),
    Block("shared_position", "the position-loop datapath all axes share",
          _shared(lambda axis: axis.pos_loop), verilog=True, synth=True),
    Block("shared_speed", "the speed-loop datapath all axes share",
          _shared(lambda axis: axis.spd_loop), verilog=True, synth=True),
    Block("shared_current", "the current-loop datapath all axes share (current-loop builds)",
          _shared(lambda axis: axis.cur_loop), verilog=True),
    Block("ik", "the IK unit of the IC (builds with a robot)", _ik, verilog=True),
)}


def block_names(tool, *, on_request=False):
    """Names of the blocks ``tool`` ("verilog" or "synth") takes, in catalogue order; with
    ``on_request``, also those ``motion-ic synth`` sizes only when named."""
    if tool not in ("verilog", "synth"):
        raise ValueError(f"tool must be 'verilog' or 'synth', not {tool!r}")
    return [name for name, block in CATALOGUE.items() if getattr(block, tool)
            and (on_request or tool != "synth" or not block.on_request)]


def made(build, names):
    """``(name, elaboratable, parameters)`` of each named block the build has."""
    out = []
    for name in names:
        block = CATALOGUE[name]
        result = block.make(block.build_for(build))
        if result is not None:
            out.append((name, *result))
    return out


class _Factory:
    """Builds one block in a fresh build on each call; its repr says which."""

    def __init__(self, block, robot, current_loop, ik_variant="pipelined",
                 clk_freq=DEFAULT_CLOCK_HZ):
        self._block, self._robot, self._current_loop = block, robot, current_loop
        self._ik_variant = ik_variant
        self._clk_freq = clk_freq

    def _build(self):
        return self._block.build_for(Build(self._robot, current_loop=self._current_loop,
                                           ik_variant=self._ik_variant,
                                           clk_freq=self._clk_freq))

    def __call__(self):
        build = self._build()
        result = self._block.make(build)
        if result is None:
            raise ValueError(f"{build!r} has no block {self._block.name!r}")
        return result[0]

    def __repr__(self):
        return f"{self._build()!r}: {self._block.doc}"


def factories(names, *, robot="rvm1", current_loop=False, ik_variant="pipelined",
              clk_freq=DEFAULT_CLOCK_HZ):
    """``(name, factory)`` pairs; each factory returns the block, freshly built, of the build
    ``robot``/``current_loop``/``ik_variant``/``clk_freq`` (what
    :func:`cosim.synth.synth` takes)."""
    return [(name, _Factory(CATALOGUE[name], robot, current_loop, ik_variant, clk_freq))
            for name in names]
