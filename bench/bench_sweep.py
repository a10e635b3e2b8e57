"""Scenarios per second of a sweep: Dask LocalCluster (2 workers) against the same code in one process.

10,000 scenarios of the paper's Section 5 example (T = 100 s, 1001 points) from random
initial ball states (position uniform in P, velocity in [-1, 1]^2), all on the closed-form
path (e = 1, continuous time, no noise, no saturation), or with ``--restitution E`` (E < 1)
all on the hybrid model's path (the studies' use of the hybrid model):

(a) ``run_sweep`` on a ``LocalCluster`` of 2 worker processes with 1 thread each (cluster
    start-up and a warm-up sweep of a few scenarios timed separately, not in the rate);
(b) ``run_sweep(..., in_process=True)``: the same batches, the same part files, one process.

Prints both rates, the ratio a/b (target >= 1.7 on 2 cores), the CPU seconds each run
used and per scenario, the machine load before and after (the ratio means little when
other processes compete for the cores), and checks that both runs produced the same table.
Run: ``.venv/bin/python bench/bench_sweep.py [--scenarios N] [--batch-size B] [--restitution E]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import pandas as pd
from billiard_unfolding.studies import SweepSpec, run_sweep
from billiard_unfolding.studies.engine import local_cluster


def spec(n: int, batch_size: int, restitution: float = 1.0) -> SweepSpec:
    return SweepSpec.from_dict({
        "sweep": {"seed": 20260, "samples": n, "batch_size": batch_size, "name": "bench"},
        # the paper's example otherwise: T = 100, 1001 points
        "base": {"copy": [0, 0], "restitution": restitution},
        "random": {"ball": [[0.0, 3.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]},
    })


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} CPUs"


def main(n: int = 10_000, batch_size: int = 250, workers: int = 2, restitution: float = 1.0) -> dict:
    from dask.distributed import Client

    s = spec(n, batch_size, restitution)
    method = "exact" if restitution == 1.0 else "hybrid"
    print(f"{n} scenarios (restitution {restitution:g}: the {method} path) in {len(s.batches())} batches of "
          f"{batch_size}; {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cluster = local_cluster(workers)  # the cluster the sweep command starts
        client = Client(cluster)
        startup = time.perf_counter() - t0
        # warm-up outside the timing: imports (pyarrow, scipy, ...) in workers and client
        run_sweep(spec(4 * workers, 2, restitution), os.path.join(tmp, "warm-dask"), client=client, progress=False)
        run_sweep(spec(4, 2, restitution), os.path.join(tmp, "warm-one"), in_process=True, progress=False)
        cpu0 = sum(client.run(time.process_time).values()) + time.process_time()
        t0 = time.perf_counter()
        a = run_sweep(s, os.path.join(tmp, "dask"), client=client, progress=False)
        t_a = time.perf_counter() - t0
        cpu_a = sum(client.run(time.process_time).values()) + time.process_time() - cpu0
        client.close()
        cluster.close()
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        b = run_sweep(s, os.path.join(tmp, "one"), in_process=True, progress=False)
        t_b = time.perf_counter() - t0
        cpu_b = time.process_time() - cpu0
    pd.testing.assert_frame_equal(a.table, b.table)
    assert a.table["method"].eq(method).all()
    rate_a, rate_b = n / t_a, n / t_b
    print(f"(a) Dask LocalCluster, {workers} workers x 1 thread: {rate_a:8.1f} scenarios/s "
          f"({t_a:.1f} s wall, {cpu_a:.1f} s CPU in workers + client; start-up {startup:.1f} s not included)")
    print(f"(b) same code, one process:                {rate_b:8.1f} scenarios/s ({t_b:.1f} s wall, {cpu_b:.1f} s CPU)")
    print(f"ratio a/b = {rate_a / rate_b:.2f}  (target >= 1.7 on 2 cores); tables identical; "
          f"{a.table['converged'].mean():.1%} converged")
    print(f"cost per scenario: (a) {1e3 * cpu_a / n:.2f} ms CPU, (b) {1e3 * cpu_b / n:.2f} ms CPU "
          f"({1e3 * t_b / n:.2f} ms wall)")
    print(f"after: {load()}")
    return {"rate_dask": rate_a, "rate_one": rate_b, "ratio": rate_a / rate_b, "startup": startup,
            "cpu_dask": cpu_a, "cpu_one": cpu_b, "cpu_per_scenario": cpu_b / n}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=10_000)
    ap.add_argument("--batch-size", type=int, default=250)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--restitution", type=float, default=1.0,
                    help="e of every scenario; e < 1 runs the hybrid model (default 1: the closed form)")
    args = ap.parse_args()
    main(args.scenarios, args.batch_size, args.workers, args.restitution)
