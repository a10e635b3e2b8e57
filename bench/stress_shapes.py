"""Random closed loops on every table beyond the rectangle: hybrid model vs closed form.

``python bench/stress_shapes.py [N]`` runs N random scenarios per table (random size, gains,
initial state and reference; T = 60 s) and prints, per table, the number of impacts and the
largest deviation of the hybrid model from the closed form in P_inf (and of the impact lists).
"""

import sys
import time

import numpy as np
from billiard_unfolding import FreeBallReference, Scenario, impacts_agree, make_shape, simulate


def run(n: int = 20, seed: int = 13) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for name, dims in (("equilateral", 1), ("right-isosceles", 1), ("30-60-90", 1), ("box", 3)):
        devs, imps, bad, secs = [], [], [], 0.0
        for k in range(n):
            table = make_shape(name, *rng.uniform(0.3, 3.0, dims))
            ref = FreeBallReference(table, table.sample(rng, 1)[0], rng.normal(size=table.dim))
            sc = Scenario(table, ref, gains=rng.uniform(0.3, 4.0, (table.dim, 4)), q0=table.sample(rng, 1)[0],
                               dq0=rng.normal(scale=2.0, size=table.dim), qhat0=rng.normal(size=table.dim),
                               horizon=60.0, points=601)
            t0 = time.perf_counter()
            hy = simulate(sc, method="hybrid")
            secs += time.perf_counter() - t0
            ex = simulate(sc, method="exact")
            devs.append(float(np.max(np.abs(hy.q_inf - ex.q_inf))))
            imps.append(len(ex.impacts))
            if not impacts_agree(hy.impacts, ex.impacts):
                bad.append(k)
        out[name] = {"runs": n, "impacts": (min(imps), max(imps)), "max |q_inf hybrid - exact|": max(devs),
                     "runs whose impact lists differ": bad, "hybrid seconds per run": secs / n}
    return out


if __name__ == "__main__":
    for name, row in run(int(sys.argv[1]) if len(sys.argv) > 1 else 20).items():
        print(name, row)
