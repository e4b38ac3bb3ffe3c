"""The project's exception base: every error a user can cause sits under :exc:`MotionICError`.

Each project exception also subclasses the built-in that says what went wrong (ValueError
for a wrong value, TypeError for a wrong type, RuntimeError for a tool or simulation that
cannot go on), so ``except ValueError`` keeps working. The ``motion-ic`` command turns only
:exc:`MotionICError` into ``error: ...`` with exit status 2; anything else is a bug and
shows its traceback.
"""

__all__ = ["MotionICError", "ConfigError"]


class MotionICError(Exception):
    """Base of the errors a user can cause: bad input, a bad file, a missing tool."""


class ConfigError(MotionICError, ValueError):
    """A description, scenario or option holds a missing or out-of-range value; the message
    names it."""
