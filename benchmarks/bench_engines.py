"""Engine speed benchmark: cycles per second of the compiled Verilator model (free-running,
and driven from Python every 10 us quantum with encoder edges) and of Amaranth's simulator.

    python benchmarks/bench_engines.py [--json] [--robot rvm1|scara|none] [--seconds S]
                                       [--opt O3|Os] [--compare-opt]

With ``--json`` one JSON object is printed on stdout and nothing else (a first build's
progress goes to stderr); otherwise a short table. The work is done by
:func:`cosim.engines.bench.run_benchmark`, which ``motion-ic bench`` can call too.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.engines.bench import run_benchmark  # noqa: E402
from cosim.engines.build import OPT_LEVELS  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--robot", default="rvm1", choices=("rvm1", "scara", "none"),
                        help="robot whose IC is measured (default rvm1: 5 axes and IK; "
                             "none: 5 axes without an IK unit)")
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="wall time per figure (default 3)")
    levels = [level.lstrip("-") for level in OPT_LEVELS]
    parser.add_argument("--opt", default=levels[0], choices=levels,
                        help=f"C++ optimisation of the model (default {levels[0]})")
    parser.add_argument("--compare-opt", action="store_true",
                        help="also build and free-run the model at the other levels")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be > 0, not {args.seconds}")
    from hdl.top import MotionIC
    ic = MotionIC(5) if args.robot == "none" else MotionIC(robot=args.robot)
    result = run_benchmark(ic, seconds=args.seconds,
                           opt="-" + args.opt, compare_opt=args.compare_opt)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(map(len, result))
        for key, value in result.items():
            print(f"{key:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
