"""Typed access to parsed TOML tables, for every loader of the project's files.

A loader (robot descriptions in :mod:`description.robot`, scenarios in
:mod:`firmware_model.scenarios`) reads each field through a :class:`Table`, which checks its
type and range and names it by its path in the file in every error
(``joints[2].gear_ratio must be > 0, got -3``). A loader subclasses :class:`Table` to raise
its own exception.
"""

import math
from typing import Mapping

from .errors import ConfigError


__all__ = ["Table"]


def _is_number(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:           # an integer beyond the range of a float
        return False


class Table:
    """One table of a parsed file, and its path in the file.

    Parameters
    ----------
    table : Mapping
        The parsed table.
    path : str
        Its path, as the errors name it (``"joints[1].link"``); ``""`` for the top level.

    Attributes
    ----------
    table : Mapping
    path : str

    Raises
    ------
    ConfigError
        (:attr:`error`) If ``table`` is not a mapping.

    Notes
    -----
    Every method that takes a ``default`` returns it, checked as a value of the file would
    be, when the key is absent; without a default an absent key is an error
    (``path.key is missing``).
    """

    #: The exception raised for a bad field: :exc:`~description.errors.ConfigError` or a
    #: subclass of it.
    error = ConfigError
    #: What :meth:`number` says a field must be when it is not a finite number.
    number_text = "a finite number"

    def __init__(self, table, path):
        if not isinstance(table, Mapping):
            raise self.error(f"{path} must be a table, got {table!r}")
        self.table = table
        self.path = path

    def name(self, key):
        """The path of field ``key`` of this table."""
        return f"{self.path}.{key}" if self.path else key

    def has(self, key):
        return key in self.table

    def only(self, keys):
        """Refuse a key that is not one of ``keys``: a misspelt optional key would otherwise
        be ignored and its default taken."""
        keys = tuple(keys)
        for key in self.table:
            if key not in keys:
                raise self.error(f"{self.name(key)} is not a field here; the fields of "
                                 f"{self.path or 'the top level'} are {', '.join(keys)}")

    def raw(self, key, default=...):
        """The value of ``key`` as parsed, unchecked."""
        if key not in self.table:
            if default is ...:
                raise self.error(f"{self.name(key)} is missing")
            return default
        return self.table[key]

    def sub(self, key, default=...):
        """The sub-table ``key``, as a table of the same kind."""
        return type(self)(self.raw(key, default), self.name(key))

    def text(self, key, default=..., choices=None):
        """A string, one of ``choices`` when they are given."""
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(f"{self.name(key)} must be a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(f"{self.name(key)} must be one of {', '.join(choices)}, "
                             f"got {value!r}")
        return value

    def flag(self, key, default):
        """A boolean."""
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(f"{self.name(key)} must be true or false, got {value!r}")
        return value

    def number(self, key, default=..., *, positive=False, nonnegative=False):
        """A finite number (int or float, not bool) as a float; > 0 or >= 0 when asked."""
        return self.check_number(self.raw(key, default), self.name(key), positive=positive,
                                 nonnegative=nonnegative)

    def check_number(self, value, name, *, positive=False, nonnegative=False):
        """:meth:`number`'s checks on a value already read (a list element), named ``name``."""
        if not _is_number(value):
            raise self.error(f"{name} must be {self.number_text}, got {value!r}")
        if positive and not value > 0:
            raise self.error(f"{name} must be > 0, got {value!r}")
        if nonnegative and not value >= 0:
            raise self.error(f"{name} must be >= 0, got {value!r}")
        return float(value)

    def integer(self, key, minimum):
        """An int (not bool) >= ``minimum``."""
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise self.error(f"{self.name(key)} must be an integer >= {minimum}, "
                             f"got {value!r}")
        return value

    def vector(self, key, size=None):
        """An array of finite numbers as a tuple of floats, of ``size`` elements if given."""
        value = self.raw(key)
        if not isinstance(value, list) or not all(_is_number(v) for v in value):
            raise self.error(f"{self.name(key)} must be an array of finite numbers, "
                             f"got {value!r}")
        if size is not None and len(value) != size:
            raise self.error(f"{self.name(key)} must have {size} elements, got {len(value)}")
        return tuple(float(v) for v in value)

    def items(self, key):
        """The elements of the array ``key``, each with its path: ``[(path, value), ...]``."""
        value = self.raw(key)
        if not isinstance(value, list):
            raise self.error(f"{self.name(key)} must be a list, got {value!r}")
        return [(f"{self.name(key)}[{i}]", item) for i, item in enumerate(value)]
