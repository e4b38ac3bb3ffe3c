"""Sweep throughput: the same 16-point sweep on a local Dask cluster of one worker and of
two, in one run, and the ratio of the two rates.

The points are the Monte-Carlo study's kind (seed 003's line on the float controller, every
motor's R, L, Kt, J drawn within +/-10 %), each :data:`DURATION_S` of motion after the
usual settling. Each cluster's workers first run one short point (imports, the plant's
compiled kernel loaded from numba's cache), so that the figure is the sweep's steady rate,
from the first submission to the last result. The load average of the machine at the start
is part of the result: other processes on the same cores lower the two-worker figure.
"""

import argparse
import json
import os
import time


__all__ = ["run_benchmark", "main", "POINTS", "DURATION_S", "WORKERS"]

#: Points of the sweep.
POINTS = 16
#: Seconds of motion per point.
DURATION_S = 0.5
#: The cluster sizes compared.
WORKERS = (1, 2)


def _spec(points, duration_s):
    from cosim.sweep import spec_from_table

    tolerance = {"uniform": [-10.0, 10.0], "each_joint": True}
    return spec_from_table({
        "name": "bench_sweep", "scenario": "line", "controller": "float", "design": "random",
        "points": points, "seed": 1, "duration_s": duration_s,
        "parameters": {name: tolerance for name in ("R_pct", "L_pct", "Kt_pct", "J_pct")}})


def _warm():
    from cosim.sweep import run_point
    return run_point({"scenario": "line", "controller": "float", "duration_s": 0.01,
                      "settle_s": 0.01})["status"]


def run_benchmark(*, points=POINTS, duration_s=DURATION_S, workers=WORKERS):
    """Points per second of the sweep on each cluster size of ``workers``.

    Returns
    -------
    dict
        ``points``, ``duration_s``, ``runs`` (per cluster size: ``workers``, ``wall_s``,
        ``points_per_s``, and ``cpu_share``: the points' CPU time over the workers' wall
        time, 1.0 when each worker had a core to itself; ``points_per_cpu_s``, the points
        over that CPU time, which stays put as workers are added when the sweep's own
        overhead is small), ``ratio`` (the last size's rate over the first's), ``cpu_count``,
        ``load_average_at_start`` (1, 5, 15 min), ``cpu_ratio`` (the same ratio of
        ``points_per_cpu_s``).
    """
    from distributed import Client

    from cosim.sweep import _local_cluster, run_sweep

    spec = _spec(points, duration_s)
    load = os.getloadavg()
    runs = []
    for n in workers:
        with _local_cluster(n) as cluster, Client(cluster) as client:
            client.run(_warm)
            result = run_sweep(spec, None, scheduler=cluster.scheduler_address,
                               progress=False, plots=False)
        if result.failed:
            failed = next(r for r in result.rows if r["status"] == "failed")
            raise RuntimeError(f"a benchmark point failed: {failed['error']}")
        cpu = sum(r["point_cpu_s"] for r in result.rows)
        runs.append({"workers": n, "wall_s": round(result.wall_s, 3),
                     "points_per_s": round(result.points_per_s, 4),
                     "cpu_share": round(cpu / (result.wall_s * n), 3),
                     "points_per_cpu_s": round(len(result.rows) / cpu, 4)})
    return {"points": points, "duration_s": duration_s, "runs": runs,
            "ratio": round(runs[-1]["points_per_s"] / runs[0]["points_per_s"], 3),
            "cpu_ratio": round(runs[-1]["points_per_cpu_s"] / runs[0]["points_per_cpu_s"], 3),
            "cpu_count": os.cpu_count(),
            "load_average_at_start": [round(v, 2) for v in load],
            "finished_at": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}


def main(argv=None):
    """``benchmarks/sweep.py``: :func:`run_benchmark` from the command line."""
    parser = argparse.ArgumentParser(
        description="Sweep throughput on a local Dask cluster of 1 and of 2 workers.")
    parser.add_argument("--points", type=int, default=POINTS, help="points of the sweep")
    parser.add_argument("--duration", type=float, default=DURATION_S,
                        help="seconds of motion per point")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.points <= 0 or not args.duration > 0:
        parser.error("--points and --duration must be > 0")
    result = run_benchmark(points=args.points, duration_s=args.duration)
    if args.json:
        print(json.dumps(result))
        return 0
    for run in result["runs"]:
        print(f"{run['workers']} worker(s): {result['points']} points in {run['wall_s']:.1f} s "
              f"= {run['points_per_s']:.3f} points/s, {run['cpu_share']:.0%} of a core "
              f"per worker, {run['points_per_cpu_s']:.3f} points per CPU second")
    print(f"ratio {result['ratio']:.2f}, per CPU second {result['cpu_ratio']:.2f} ({result['cpu_count']} cores, load average at the "
          f"start {result['load_average_at_start']})")
    return 0
