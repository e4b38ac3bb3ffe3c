# amaranth: UnusedElaboratable=no
# (a block is also built only to size it, or is absent from the build it was asked of)
"""The IC's blocks by name: the one list that ``motion-ic verilog`` (the files it writes),
``motion-ic synth`` (the blocks it sizes) and the CLI's block names read.

A :class:`Block` builds its elaboratable, with the parameters that name it in a Verilog
header, for one :class:`Build` of the IC (robot and current loop). The blocks of an IC are
taken from inside that IC, so a block's Verilog is the block as the IC instantiates it.
"""

from dataclasses import dataclass


__all__ = ["Build", "Block", "CATALOGUE", "block_names", "made", "factories"]


class Build:
    """One configuration of the IC; its :class:`hdl.top.MotionIC` is built on first use.

    Parameters
    ----------
    robot : str or None
        Robot whose joints size the IC and whose IK unit it carries; None: no IK unit.
    current_loop : bool
        Every axis has the inner PI current loop.
    """

    def __init__(self, robot="rvm1", *, current_loop=False):
        self.robot = robot
        self.current_loop = bool(current_loop)
        self._ic = None

    @classmethod
    def of(cls, ic):
        """The build of an existing IC, whose blocks are then the ones inside it."""
        build = cls(ic.robot.name if ic.robot is not None else None,
                    current_loop=ic.current_loop)
        build._ic = ic
        return build

    @property
    def ic(self):
        """The :class:`hdl.top.MotionIC` of this build (built once)."""
        if self._ic is None:
            from .top import MotionIC
            self._ic = MotionIC(robot=self.robot, current_loop=self.current_loop)
        return self._ic

    def __repr__(self):
        loop = ", current_loop=True" if self.current_loop else ""
        return f"hdl.top.MotionIC(robot={self.robot!r}{loop})"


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
        return Build(self.robot, current_loop=build.current_loop)


def _describe(value):
    return str(value) if hasattr(value, "frac_bits") else value


def _pi(pick):
    def make(build):
        pi = pick(build.ic.axes[0])
        if pi is None:
            return None
        return pi, {key: _describe(getattr(pi, key)) for key in (
            "in_format", "out_limit", "out_frac_bits", "scale_log2", "gain_format", "integral")}
    return make


def _ik(build):
    ik = build.ic.ik
    if ik is None:
        return None
    return ik, {"robot": build.ic.robot.name, "angle_bits": ik.plan.angle_bits,
                "latency": ik.latency}


def _cordic(build):
    from .cordic import Cordic
    if build.ic.ik is None:
        return None
    p = build.ic.ik.plan.cordic
    parameters = dict(xy_width=p.xy_width, angle_bits=p.angle_bits,
                      min_magnitude=p.min_magnitude,
                      iterations_per_cycle=p.iterations_per_cycle, compensate_gain=False,
                      z_in_frac_bits=p.z_in_frac_bits, rotate_magnitude=p.rotate_magnitude)
    return Cordic(**parameters), parameters


def _axis_part(attr, parameters):
    def make(build):
        block = getattr(build.ic.axes[0], attr)
        return block, parameters(block)
    return make


#: Every block, by name, in the order the tools list them.
CATALOGUE = {block.name: block for block in (
    Block("cordic", "hdl.cordic.Cordic as configured inside the IK unit", _cordic,
          synth=True),
    Block("ik_rvm1", "the IK unit", _ik, synth=True, robot="rvm1"),
    Block("ik_scara", "the IK unit", _ik, synth=True, robot="scara"),
    Block("motion_ic", "the whole IC",
          lambda build: (build.ic, build.ic.parameters), verilog=True, synth=True),
    Block("axis", "axis 0", lambda build: (build.ic.axes[0], build.ic.axes[0].parameters),
          verilog=True, synth=True),
    Block("qep", "quadrature decoder of axis 0",
          _axis_part("qep", lambda qep: {"filter_len": qep.filter_len, "width": qep.width}),
          verilog=True, synth=True),
    Block("pwm", "H-bridge PWM of axis 0",
          _axis_part("pwm", lambda pwm: {"clk_freq": pwm.clk_freq, "freq": pwm.freq,
                                         "dead_time": pwm.dead_time}),
          verilog=True, synth=True),
    Block("speed_estimator", "speed estimator of axis 0",
          _axis_part("speed_estimator", lambda est: {"pos_width": est.pos_width,
                                                     "width": est.width}),
          verilog=True),
    Block("loop_timer", "the loop timer",
          lambda build: (build.ic.timer, {"clk_freq": build.ic.clk_freq,
                                          "speed_log2": build.ic.timer.speed_log2,
                                          "pos_ratio": build.ic.timer.pos_ratio}),
          verilog=True),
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

    def __init__(self, block, robot, current_loop):
        self._block, self._robot, self._current_loop = block, robot, current_loop

    def _build(self):
        return self._block.build_for(Build(self._robot, current_loop=self._current_loop))

    def __call__(self):
        build = self._build()
        result = self._block.make(build)
        if result is None:
            raise ValueError(f"{build!r} has no block {self._block.name!r}")
        return result[0]

    def __repr__(self):
        return f"{self._build()!r}: {self._block.doc}"


def factories(names, *, robot="rvm1", current_loop=False):
    """``(name, factory)`` pairs; each factory returns the block, freshly built, of the build
    ``robot``/``current_loop`` (what :func:`cosim.synth.synth` takes)."""
    return [(name, _Factory(CATALOGUE[name], robot, current_loop)) for name in names]
