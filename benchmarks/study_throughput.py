"""Throughput of parameter studies (valve_tools.studies.execution): cases per second in
this process and on local Dask clusters of 1 and 2 single-threaded worker processes, side
by side in one run.

    python benchmarks/study_throughput.py --fmu valve.fmu [--cases 24] [--workers 1,2]

The same cases (the paper's Table 3 reductions, repeated to ``--cases``) run serially in
this process, then on each cluster. A cluster is started before its study and timed
apart (its start-up is not throughput); each worker's first case includes loading the
FMU. Printed: wall time, cases/s, speed-up over serial, and the sum of the per-case times
(the work itself) against wall time x workers (how busy the workers were). On shared
cores the figures move with the neighbours' load, so the load average is printed, and a
probe times a pure-Python loop in one process and in two at once: the ratio is the
parallelism the machine offered at that moment, the ceiling of the 2-worker speed-up.
``--repeat N`` runs the configurations N times, interleaved, and keeps each one's best.

This script does not import valve_model (the serial run loads the FMU in this process).
"""

import argparse
import os
import sys
import time

from valve_tools.studies.cases import Variation, one_at_a_time
from valve_tools.studies.execution import DEFAULT_CSV, STUDY_INTERVAL, local_cluster, run_study


def table3_cases(fmu, count):
    variations = [Variation(name, fractions=(-0.1, -0.3, -0.5))
                  for name in ("x_air", "rho_oil", "k", "p_upstream")]
    cases = one_at_a_time(fmu, variations)
    return [cases[i % len(cases)] for i in range(count)]


def _spin(n=3_000_000):
    started = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - started


def parallelism_probe():
    """Speed-up of two processes over one on a pure-Python loop, right now."""
    import multiprocessing
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [10_000, 10_000])  # start-up out of the way
        one = min(pool.map(_spin, [3_000_000]) for _ in range(2))[0]
        started = time.perf_counter()
        pool.map(_spin, [3_000_000, 3_000_000], chunksize=1)
        both = time.perf_counter() - started
    return 2.0 * one / both


def measure(label, fmu, cases, workers, **options):
    from distributed import Client
    load = os.getloadavg()[0]
    cluster = client = None
    startup = 0.0
    try:
        if workers:
            started = time.perf_counter()
            cluster = local_cluster(workers)  # as run_study starts it
            client = Client(cluster)
            startup = time.perf_counter() - started
        result = run_study(fmu, cases, scheduler=client or "serial", progress=False, **options)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    wall = result.settings["wall_time"]
    busy = sum(r.wall_time or 0.0 for r in result.results)
    failed = len(result.failures)
    return {"label": label, "workers": workers or 1, "wall": wall, "startup": startup,
            "rate": len(cases) / wall, "busy": busy, "load": load, "failed": failed}


def main(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--fmu", default="valve.fmu", help="FMU to run (default ./valve.fmu)")
    parser.add_argument("--input", default=str(DEFAULT_CSV),
                        help="command-pressure CSV (columns time,p_command; Pa absolute)")
    parser.add_argument("--cases", type=int, default=24, help="cases per run (default 24)")
    parser.add_argument("--step", type=float, default=STUDY_INTERVAL,
                        help="communication step, s (default %(default)g)")
    parser.add_argument("--workers", default="1,2", help="cluster sizes (default 1,2)")
    parser.add_argument("--repeat", type=int, default=1, help="rounds; best of each kept")
    args = parser.parse_args(argv)
    cases = table3_cases(args.fmu, args.cases)
    options = {"command_csv": args.input, "output_interval": args.step}
    configs = [("serial, in process", 0)] + [(f"LocalCluster, {n} worker(s)", n)
                                             for n in (int(w) for w in args.workers.split(","))]
    best, probes = {}, []
    for _ in range(args.repeat):
        probes.append(parallelism_probe())
        for label, n in configs:
            row = measure(label, args.fmu, cases, n, **options)
            if label not in best or row["rate"] > best[label]["rate"]:
                best[label] = row
    probes.append(parallelism_probe())
    rows = [best[label] for label, _ in configs]

    print(f"{len(cases)} cases (Table 3 reductions), step {args.step:g} s, runs end at full "
          f"stroke; {os.cpu_count()} CPUs; best of {args.repeat} round(s)")
    print("parallelism offered by the machine (2-process probe): "
          + ", ".join(f"{p:.2f}" for p in probes))
    header = (f"{'configuration':<26} {'cases/s':>8} {'speed-up':>8} {'wall s':>7} "
              f"{'start s':>7} {'busy %':>7} {'load':>5} {'failed':>6}")
    print(header)
    print("-" * len(header))
    serial = rows[0]["rate"]
    for row in rows:
        busy = 100.0 * row["busy"] / (row["wall"] * row["workers"])
        print(f"{row['label']:<26} {row['rate']:8.2f} {row['rate'] / serial:8.2f} "
              f"{row['wall']:7.2f} {row['startup']:7.2f} {busy:7.0f} {row['load']:5.2f} "
              f"{row['failed']:6d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
