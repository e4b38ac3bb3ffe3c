"""Sweep throughput benchmark: a 16-point sweep of the float controller on a local Dask
cluster of 1 worker and of 2, in the same run, and the ratio of the two rates.

    python benchmarks/sweep.py [--json] [--points N] [--duration S]

The benchmark is :mod:`cosim.bench.sweep`; run with the project importable (installed, or
``PYTHONPATH`` at the checkout).
"""

import sys

from cosim.bench.sweep import main


if __name__ == "__main__":
    sys.exit(main())
