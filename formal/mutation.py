"""Deliberately broken copies of a block's module, to show that a proof catches a bug.

:func:`mutant` takes a module of the project (``hdl.pwm``), replaces one exact piece of its
source, and executes the result as a new module beside it (``hdl.pwm`` stays untouched).
The property wrappers take such a module as ``source``; a proof of the wrapper over the
mutant must fail, on an assertion of the property the mutation breaks.
"""

import importlib.util
import sys
import types


__all__ = ["mutant"]


def mutant(module, old, new, *, tag="mutant"):
    """A copy of ``module`` with the one occurrence of ``old`` in its source replaced by
    ``new``.

    Parameters
    ----------
    module : module
        A module of the project, loaded from its source file.
    old, new : str
        Exact source text and its replacement.
    tag : str
        Suffix of the copy's name (``hdl.pwm`` becomes ``hdl.pwm_<tag>``).

    Raises
    ------
    ValueError
        ``old`` does not occur exactly once in the source (the mutation would be stale or
        ambiguous); the message names the module and the count.
    """
    source = importlib.util.find_spec(module.__name__).loader.get_source(module.__name__)
    count = source.count(old)
    if count != 1:
        raise ValueError(f"the mutation's text occurs {count} times in {module.__name__}, "
                         f"not once: {old!r}")
    name = f"{module.__name__}_{tag}"
    copy = types.ModuleType(name)
    copy.__package__ = module.__package__
    copy.__file__ = module.__file__
    # Registered while it runs, as an imported module is (dataclasses and enums look it up).
    sys.modules[name] = copy
    try:
        exec(compile(source.replace(old, new), f"{module.__file__} ({tag})", "exec"),
             copy.__dict__)
    finally:
        del sys.modules[name]
    return copy
