"""``python -m cosim.bench [--json]``: the figures of ``motion-ic bench`` with its defaults."""

import sys

from . import print_result, run_bench


if __name__ == "__main__":
    print_result(run_bench(), as_json="--json" in sys.argv[1:])
