"""Engine speed benchmark: cycles per second of the compiled Verilator model (free-running,
and driven from Python every quantum with encoder edges) and of Amaranth's simulator.

    python benchmarks/bench_engines.py [--json] [--robot rvm1|scara|none] [--seconds S]
                                       [--opt O3|Os] [--compare-opt]

The benchmark is :mod:`cosim.bench.engines`; run with the project importable (installed, or
``PYTHONPATH`` at the checkout).
"""

import sys

from cosim.bench.engines import main


if __name__ == "__main__":
    sys.exit(main())
