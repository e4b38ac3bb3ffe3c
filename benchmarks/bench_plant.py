"""Plant speed benchmark: wall time of one full RV-M1 plant step (RK4 included).

    python benchmarks/bench_plant.py [--json] [--robot rvm1] [--steps N] [--repeats R]

The benchmark is :mod:`cosim.bench.plant`; run with the project importable (installed, or
``PYTHONPATH`` at the checkout).
"""

import sys

from cosim.bench.plant import main


if __name__ == "__main__":
    sys.exit(main())
