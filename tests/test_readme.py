"""The README's register map is the one the gateware decodes, as ``motion-ic regs`` prints it."""

import re
import shlex
from pathlib import Path

from cosim.cli import main
from description.plan import ICPlan


BEGIN, END = "<!-- register-map:begin -->\n", "\n<!-- register-map:end -->"


def readme():
    return (Path(__file__).parents[1] / "README.md").read_text()


def note_above_table(text):
    """The paragraph right above the register table, its lines joined."""
    above = text[:text.index(BEGIN)].rstrip("\n")
    return " ".join(above[above.rindex("\n\n") + 2:].split())


def test_readme_register_map_is_what_the_named_command_prints(capsys):
    text = readme()
    documented = text[text.index(BEGIN) + len(BEGIN):text.index(END)]
    commands = re.findall(r"`(motion-ic regs [^`]*)`", note_above_table(text))
    assert len(commands) == 1, commands
    argv = shlex.split(commands[0])
    assert argv == ["motion-ic", "regs", "--format", "md"], "the default build: motion-ic verilog's"
    assert main(argv[1:]) == 0
    assert documented + "\n" == capsys.readouterr().out


def test_readme_lists_the_registers_a_current_loop_build_adds():
    default = {m.register.name for m in ICPlan.build(robot="rvm1").regmap.entries.values()
               if m.block == "axis0"}
    added = [m.register for m in ICPlan.build(robot="rvm1", current_loop=True).regmap.entries.values()
             if m.block == "axis0" and m.register.name not in default]
    names = [f"`axisN.{reg.name}` (+0x{reg.offset:02X})" for reg in added]
    sentence = f"Builds with `--current-loop` add {', '.join(names[:-1])} and {names[-1]}."
    assert sentence in note_above_table(readme())
