"""What the command line does with an error: a user's is one line and exit status 2, a bug's
keeps its traceback."""

import subprocess
import sys

import pytest

from cosim import cli


def test_a_bug_propagates_with_its_traceback(monkeypatch, capsys):
    def broken(args):
        raise RuntimeError("internal failure")
    monkeypatch.setattr(cli, "cmd_verilog", broken)
    with pytest.raises(RuntimeError, match=r"^internal failure$"):
        cli.main(["verilog"])
    assert "error:" not in capsys.readouterr().err


def test_a_bug_ends_the_command_with_a_traceback():
    script = ("import sys\nfrom cosim import cli\n"
              "def broken(args):\n    raise ValueError('internal failure')\n"
              "cli.cmd_verilog = broken\nsys.exit(cli.main(['verilog']))\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert result.returncode not in (0, 2)
    assert result.stderr.startswith("Traceback (most recent call last):")
    assert result.stderr.rstrip().endswith("ValueError: internal failure")
    assert "motion-ic verilog: error:" not in result.stderr


def test_a_bad_robot_field_is_a_user_error(tmp_path, capsys):
    robot = tmp_path / "weak.toml"
    robot.write_text('extends = "rvm1"\n[joints.J2]\ngear_ratio = -3\n')
    scenario = tmp_path / "weak_step.toml"
    scenario.write_text(f'name = "weak_step"\nrobot = "{robot.as_posix()}"\n')
    assert cli.main(["run", str(scenario), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == ("motion-ic run: error: scenario.robot: joints[1].gear_ratio must be > 0, "
                   "got -3\n")
