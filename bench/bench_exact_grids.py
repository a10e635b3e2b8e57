"""The closed form against the hybrid model on every kind of grid (impacts located by both).

For each grid: median time of ``simulate_exact`` (with its impacts), of ``simulate_hybrid``
on the same scenario, the ratio hybrid / exact (the exact solver must stay the fast path,
ratio > 1 on every grid) and both impact counts.  Grids: the paper's example (uniform,
1001 points over 100 s), a fine uniform grid (200 000 points over 2 s, where the old
uniform-grid test failed by rounding), a random non-uniform grid, a fast free ball (1000
m/s, 11 points: many crossings per output interval).  Then the exact solver alone on
2 000 000 points (uniform and not), per point.

Run: ``.venv/bin/python bench/bench_exact_grids.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from billiard_unfolding import FreeBallReference, Scenario, Table, paper_example, simulate_exact, simulate_hybrid


def median_time(fn, repeat):
    times, res = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), res


def fast_ball():
    tab = Table(3.0, 1.0)
    q, v = np.array([1.5, 0.5]), np.array([1000.0, 0.0])
    return Scenario(table=tab, reference=FreeBallReference(tab, q, v), q0=q, dq0=v, copy0=(0, 0), qhat0=q,
                    vhat0=v, horizon=1.0, points=11)


def cases():
    p = paper_example()
    rng = np.random.default_rng(1)
    t_rand = np.unique(np.concatenate([[0.0], rng.uniform(0, 100, 5000), [100.0]]))
    return [
        ("paper, uniform 1001 pts / 100 s", p, None),
        ("uniform 200000 pts / 2 s", paper_example(horizon=2.0, points=200_000), None),
        ("random 5002 pts / 100 s", p, t_rand),
        ("fast free ball, 11 pts / 1 s", fast_ball(), None),
    ]


def main(repeat: int = 3) -> dict:
    simulate_hybrid(paper_example(horizon=1.0, points=3))  # build the CasADi model once
    out = {}
    print(f"{'grid':34s} {'exact s':>9s} {'hybrid s':>9s} {'hyb/exact':>10s} {'impacts ex/hy':>14s}")
    for name, sc, t in cases():
        te, ex = median_time(lambda sc=sc, t=t: simulate_exact(sc, t=t), repeat)
        if t is None:
            th, hy = median_time(lambda sc=sc: simulate_hybrid(sc), max(1, repeat // 2))
            n_h = len(hy.impacts)
        else:  # the hybrid model runs on the scenario's grid; time it on a grid as long
            longer = sc.replace(points=len(t))
            th, hy = median_time(lambda sc=longer: simulate_hybrid(sc), max(1, repeat // 2))
            n_h = len(hy.impacts)
        out[name] = th / te
        print(f"{name:34s} {te:9.4f} {th:9.4f} {th / te:10.1f} {len(ex.impacts):>6d}/{n_h:<7d}")
    for label, t in (("uniform", None), ("random", np.sort(np.random.default_rng(2).uniform(0, 2, 2_000_000)))):
        sc = paper_example(horizon=2.0, points=2_000_000)
        if t is not None:
            t[0] = 0.0
        te, _ = median_time(lambda sc=sc, t=t: simulate_exact(sc, t=t), 1)
        print(f"exact alone, 2e6 points {label:8s}: {te:.3f} s ({1e9 * te / 2e6:.0f} ns per point)")
    print(f"min ratio hybrid/exact = {min(out.values()):.1f}   (target > 1 on every grid)")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    main(ap.parse_args().repeat)
