"""Test-suite options shared by every package.

Slow end-to-end cases carry ``@pytest.mark.slow``. They are skipped by default, run in a
reduced form with ``--slow=reduced`` (what CI does) and in full with ``--slow=full``; the
environment variable ``MOTION_IC_SLOW`` sets the same. A slow test reads the level through
the ``slow_level`` fixture and sizes its stimulus from it.
"""

import os

import pytest


# The suite's Verilator models are built without a profile (two thirds of the build time);
# tests/cosim/test_build_variants.py builds one profile-guided. MOTION_IC_PGO=1 overrides.
os.environ.setdefault("MOTION_IC_PGO", "0")


LEVELS = ("off", "reduced", "full")


def pytest_addoption(parser):
    parser.addoption("--slow", choices=LEVELS, default=os.environ.get("MOTION_IC_SLOW", "off"),
                     help="run slow end-to-end tests: off (default), reduced (CI) or full")


def pytest_configure(config):
    level = config.getoption("--slow")
    if level not in LEVELS:
        raise pytest.UsageError(f"MOTION_IC_SLOW must be one of {LEVELS}, not {level!r}")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow") != "off":
        return
    skip = pytest.mark.skip(reason="slow: run with --slow=reduced or --slow=full")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def slow_level(request):
    """"off", "reduced" or "full"."""
    return request.config.getoption("--slow")
