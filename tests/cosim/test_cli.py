"""The ``motion-ic`` argument parser, every subcommand at once."""

import argparse
import math

import pytest

from cosim.cli import build_parser


#: Negative numbers as Python's repr prints them, in each of its forms.
NEGATIVE_REPRS = [repr(v) for v in (-3.0, -0.5, -1e-05, -1.5e+300, -math.inf)]
#: The arguments a subcommand needs besides the option under test.
REQUIRED = {"run": ["step"], "ik": ["--pose", "0", "0", "0"], "tune": ["--robot", "scara"],
            "lab": ["ctc"]}


def numeric_options():
    """(subcommand, option) of every option that takes a float."""
    parser = build_parser()
    # argparse lists a parser's actions only in this attribute.
    sub, = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [(name, action.option_strings[-1])
            for name, p in sub.choices.items() for action in p._actions
            if action.type is float and action.option_strings]


def test_numeric_options_are_found():
    assert {("ik", "--pose"), ("run", "--settle"), ("bench", "--window")} <= set(numeric_options())


@pytest.mark.parametrize("command, option", numeric_options())
@pytest.mark.parametrize("text", NEGATIVE_REPRS)
def test_every_numeric_option_takes_a_negative_repr(command, option, text):
    args = build_parser().parse_args([command, *REQUIRED.get(command, []), option, text])
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert value == ([float(text)] if option == "--pose" else float(text))


def test_pose_takes_negative_reprs_among_its_values():
    args = build_parser().parse_args(["ik", "--pose", "300", "0", "300", "-1e-3", "0",
                                      "--elbow", "-1"])
    assert args.pose == [300.0, 0.0, 300.0, -1e-3, 0.0]
    assert args.elbow == -1
    pose = build_parser().parse_args(["ik", "--pose", "1", "-nan", "-Infinity"]).pose
    assert math.isnan(pose[1]) and pose[2] == -math.inf


def test_an_unknown_option_is_still_an_error(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["ik", "--pose", "1", "2", "3", "-x"])
    assert exc.value.code == 2
    assert "unrecognized arguments: -x" in capsys.readouterr().err
