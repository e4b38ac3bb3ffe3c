"""The SCARA seeds' studies, each run end to end beside the paper's own figures.

``motion-ic lab NAME`` runs one study: its module ``cosim.lab.NAME`` reads its inputs
(robot, gains, trajectory, disturbance) from a study file, validated like the scenario
files (:func:`load_study`; the built-in ones sit in ``cosim/lab/studies/NAME.toml``), runs
the float controllers of :mod:`controllers` on the plant, and returns a :class:`LabResult`:
its tables as Markdown, the figures as JSON (each controller or case under its own name,
the paper's figures under ``"paper"``) and the plots it wrote.

A study module provides ``run(study, output=None) -> LabResult``, where ``study`` is the
parsed study file (a :class:`StudyTable`) and ``output`` a folder for plots or ``None``.
"""

import importlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from description.errors import ConfigError
from description.tables import Table


__all__ = ["LABS", "LabResult", "StudyError", "StudyTable", "load_study", "run_lab",
           "write_result"]

#: The studies ``motion-ic lab`` runs, by the seed they reproduce.
LABS = {
    "gsis": "seed 000: the integrated package's PI cascade and PWM drive, payloads 0-4 kg",
    "ctc": "seed 001: computed-torque vs PD vs PID on the SCARA",
    "dob": "seed 002: nonlinear disturbance observer and adaptive Kalman filter on the SCARA",
}

_STUDIES = Path(__file__).with_name("studies")


class StudyError(ConfigError):
    """A study file is malformed; the message names the field and the allowed range."""


class StudyTable(Table):
    """A table of a study file; errors are :exc:`StudyError`."""

    error = StudyError


@dataclass
class LabResult:
    """What one study found.

    Attributes
    ----------
    name : str
        The study (a key of :data:`LABS`).
    markdown : str
        Its tables, ours beside the paper's, with the notes a reader needs.
    figures : dict
        JSON-ready figures: each controller or case under its own name, the paper's under
        ``"paper"``.
    plots : list of pathlib.Path
        Plot files written (none without an output folder).
    """

    name: str
    markdown: str
    figures: dict
    plots: list = field(default_factory=list)

    def as_json(self):
        return {"lab": self.name, **self.figures, "plots": [str(p) for p in self.plots]}


def load_study(name, path=None):
    """The study file of lab ``name``: ``path`` if given, else the built-in one.

    Raises
    ------
    StudyError
        If the file is missing or is not valid TOML (the message names the file).
    """
    path = Path(path) if path is not None else _STUDIES / f"{name}.toml"
    try:
        text = path.read_text()
    except OSError as error:
        raise StudyError(f"study file {path}: {error.strerror}") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"study file {path}: {error}") from None
    return StudyTable(table, "")


def run_lab(name, study=None, output=None):
    """Run study ``name`` from the study file ``study`` (default: the built-in one),
    writing plots and tables under ``output`` when given."""
    if name not in LABS:
        raise StudyError(f"lab must be one of {', '.join(LABS)}, got {name!r}")
    table = load_study(name, study)
    module = importlib.import_module(f"{__name__}.{name}")
    if output is not None:
        Path(output).mkdir(parents=True, exist_ok=True)
    result = module.run(table, None if output is None else Path(output))
    if output is not None:
        write_result(result, output)
    return result


def write_result(result, output):
    """Write ``result`` as ``table.md`` and ``result.json`` in the folder ``output``."""
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    (output / "table.md").write_text(result.markdown)
    (output / "result.json").write_text(json.dumps(result.as_json(), indent=2) + "\n")
