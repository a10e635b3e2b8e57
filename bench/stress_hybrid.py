"""Stress the hybrid model: random runs that must keep the ball in the table.

200 pushed balls (random table, restitution e in [0.2, 1], constant force, initial state)
and 30 closed loops of the paper's example with random e and initial states; prints the
runs whose raw state left P by more than 1e-6, or that raised, and the count.
Run: ``.venv/bin/python bench/stress_hybrid.py`` (about 20 s).  User guide: docs/guide/hybrid.md.
"""

import time

import numpy as np
from billiard_unfolding import Table, paper_example, simulate, simulate_plant


def main() -> int:
    bad, runs, t0 = 0, 0, time.perf_counter()
    cases = []
    for seed in range(200):
        rng = np.random.default_rng(seed)
        table = Table(*rng.uniform(0.5, 3.0, 2))
        e, g = rng.uniform(0.2, 1.0), rng.uniform(-2, 2, 2)
        q0, dq0 = rng.uniform(0.0, 1.0, 2) * table.lengths, rng.uniform(-3, 3, 2)
        cases.append((f"plant {seed}", lambda table=table, q0=q0, dq0=dq0, g=g, e=e: simulate_plant(
            table, q0, dq0, np.linspace(0, 20, 201), force=lambda t: [g[0], g[1]], restitution=e)))
    for seed in range(30):
        rng = np.random.default_rng(500 + seed)
        s = paper_example(q0=rng.uniform(0, 1, 2) * [3, 1], dq0=rng.uniform(-2, 2, 2), copy0=(0, 0),
                          restitution=rng.uniform(0.3, 1.0), horizon=40, points=401)
        cases.append((f"closed loop {seed}", lambda s=s: simulate(s)))
    for name, run in cases:
        try:
            r = run()
            runs += 1
            if r.info["max_outside"] > 1e-6:
                bad += 1
                print(f"{name}: left P by {r.info['max_outside']:.3g}")
        except Exception as exc:
            bad += 1
            print(f"{name}: {exc}")
    print(f"{len(cases)} runs, {bad} bad, {time.perf_counter() - t0:.1f} s")
    return bad


if __name__ == "__main__":
    raise SystemExit(1 if main() else 0)
