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
from .ik import IK, IKPlan
from .loops import PI
from .pwm import PWM
from .qep import QEP
from .speed import SpeedEstimator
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
    clk_freq : float
        System clock, Hz (:data:`description.plan.CLOCKS_HZ`).
    """

    def __init__(self, robot="rvm1", *, current_loop=False, clk_freq=DEFAULT_CLOCK_HZ):
        self.robot = robot
        self.current_loop = bool(current_loop)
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
                    current_loop=plan.current_loop, clk_freq=plan.clk_freq)
        build._plan = plan
        return build

    @property
    def plan(self):
        """The :class:`~description.plan.ICPlan` of this build (built once)."""
        if self._plan is None:
            self._plan = ICPlan.build(robot=self.robot, current_loop=self.current_loop,
                                      clk_freq=self.clk_freq)
        return self._plan

    def __repr__(self):
        loop = ", current_loop=True" if self.current_loop else ""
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
    robot : str or None
        The block is taken from an IC for this robot whatever the build asked for
        (``ik_scara`` beside an RV-M1 IC).
    """

    name: str
    doc: str
    make: object
    verilog: bool = False
    synth: bool = False
    robot: str | None = None

    def build_for(self, build):
        """The build this block is taken from when ``build`` is asked for."""
        if self.robot is None or self.robot == build.robot:
            return build
        return Build(self.robot, current_loop=build.current_loop, clk_freq=build.clk_freq)


def _pi(pick):
    def make(build):
        loop = pick(build.plan.axis)
        if loop is None:
            return None
        return PI(plan=loop), loop.parameters
    return make


def _ik_plan(build):
    plan = build.plan
    return IKPlan(plan.robot, **plan.ik_options) if plan.has_ik else None


def _ik(build):
    ik_plan = _ik_plan(build)
    if ik_plan is None:
        return None
    plan = build.plan
    return IK(plan.robot, **plan.ik_options), {"robot": plan.robot.name,
                                                "angle_bits": ik_plan.angle_bits,
                                                **({"pipelined": True} if ik_plan.pipelined
                                                   else {}),
                                                "latency": ik_plan.latency}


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
    Block("axis", "axis 0", _from_plan(Axis, lambda plan: plan.axis),
          verilog=True, synth=True),
    Block("qep", "quadrature decoder of axis 0",
          _from_plan(QEP, lambda plan: plan.axis.qep), verilog=True, synth=True),
    Block("pwm", "H-bridge PWM of axis 0",
          _from_plan(PWM, lambda plan: plan.axis.pwm), verilog=True, synth=True),
    Block("speed_estimator", "speed estimator of axis 0",
          _from_plan(SpeedEstimator, lambda plan: plan.axis.speed_estimator),
          verilog=True),
    Block("loop_timer", "the loop timer",
          _from_plan(LoopTimer, lambda plan: plan.timer), verilog=True),
    Block("pi_position", "position loop of axis 0", _pi(lambda axis: axis.pos_loop),
          verilog=True, synth=True),
    Block("pi_speed", "speed loop of axis 0", _pi(lambda axis: axis.spd_loop),
          verilog=True, synth=True),
    Block("pi_current", "current loop of axis 0 (current-loop builds)",
          _pi(lambda axis: axis.cur_loop), verilog=True),
    Block("ik", "the IK unit of the IC (builds with a robot)", _ik, verilog=True),
)}


def block_names(tool):
    """Names of the blocks ``tool`` ("verilog" or "synth") takes, in catalogue order."""
    if tool not in ("verilog", "synth"):
        raise ValueError(f"tool must be 'verilog' or 'synth', not {tool!r}")
    return [name for name, block in CATALOGUE.items() if getattr(block, tool)]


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

    def __init__(self, block, robot, current_loop, clk_freq=DEFAULT_CLOCK_HZ):
        self._block, self._robot, self._current_loop = block, robot, current_loop
        self._clk_freq = clk_freq

    def _build(self):
        return self._block.build_for(Build(self._robot, current_loop=self._current_loop,
                                           clk_freq=self._clk_freq))

    def __call__(self):
        build = self._build()
        result = self._block.make(build)
        if result is None:
            raise ValueError(f"{build!r} has no block {self._block.name!r}")
        return result[0]

    def __repr__(self):
        return f"{self._build()!r}: {self._block.doc}"


def factories(names, *, robot="rvm1", current_loop=False, clk_freq=DEFAULT_CLOCK_HZ):
    """``(name, factory)`` pairs; each factory returns the block, freshly built, of the build
    ``robot``/``current_loop``/``clk_freq`` (what :func:`cosim.synth.synth` takes)."""
    return [(name, _Factory(CATALOGUE[name], robot, current_loop, clk_freq))
            for name in names]
