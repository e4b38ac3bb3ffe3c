"""The TOML table validator shared by the robot and scenario loaders."""

import pytest

from description.errors import ConfigError, MotionICError
from description.tables import Table


class _Custom(Table):
    error = type("CustomError", (ConfigError,), {})


def test_paths_name_nested_fields():
    top = Table({"a": {"b": [1, {"c": "x"}]}}, "")
    a = top.sub("a")
    assert a.name("b") == "a.b"
    (first, _), (second, item) = a.items("b")
    assert (first, second) == ("a.b[0]", "a.b[1]")
    assert Table(item, second).text("c") == "x"
    with pytest.raises(ConfigError, match=r"^a\.b\[1\]\.d is missing$"):
        Table(item, second).number("d")


def test_defaults_are_checked_like_values():
    t = Table({}, "opts")
    assert t.number("n", 0.5, positive=True) == 0.5
    assert t.flag("f", False) is False
    assert t.sub("s", {}).path == "opts.s"
    with pytest.raises(ConfigError, match=r"^opts\.n must be > 0, got 0$"):
        t.number("n", 0, positive=True)


@pytest.mark.parametrize("call, message", [
    (lambda t: t.number("s"), r"^t\.s must be a finite number, got 'text'$"),
    (lambda t: t.number("nan"), r"^t\.nan must be a finite number, got nan$"),
    (lambda t: t.number("yes"), r"^t\.yes must be a finite number, got True$"),
    (lambda t: t.number("neg", nonnegative=True), r"^t\.neg must be >= 0, got -1$"),
    (lambda t: t.text("s", choices=("a", "b")), r"^t\.s must be one of a, b, got 'text'$"),
    (lambda t: t.text("neg"), r"^t\.neg must be a string, got -1$"),
    (lambda t: t.flag("s", False), r"^t\.s must be true or false, got 'text'$"),
    (lambda t: t.integer("neg", 0), r"^t\.neg must be an integer >= 0, got -1$"),
    (lambda t: t.vector("v", 3), r"^t\.v must have 3 elements, got 2$"),
    (lambda t: t.vector("s"), r"^t\.s must be an array of finite numbers, got 'text'$"),
    (lambda t: t.items("s"), r"^t\.s must be a list, got 'text'$"),
    (lambda t: t.sub("s"), r"^t\.s must be a table, got 'text'$"),
])
def test_bad_fields_are_named(call, message):
    t = Table({"s": "text", "nan": float("nan"), "yes": True, "neg": -1, "v": [1, 2]}, "t")
    with pytest.raises(ConfigError, match=message):
        call(t)


def test_a_loader_raises_its_own_error():
    t = _Custom({"x": "a"}, "")
    with pytest.raises(_Custom.error, match=r"^x must be a finite number, got 'a'$") as info:
        t.number("x")
    assert isinstance(info.value, MotionICError) and isinstance(info.value, ValueError)
    with pytest.raises(_Custom.error, match=r"^y must be a table, got 1$"):
        _Custom({"y": 1}, "").sub("y")
