"""Side-by-side cost of the hybrid model's two engines, and their error against the closed form.

On the scenarios below, in one process, the least CPU time of N runs (models built and
compiled first, as a user's second call would find them):

(a) ``engine="cvodes"`` at tol 1e-12: CasADi's CVODES integrator with events, in chunks of
    250 output intervals with the driver's retries (the tolerance it had as the only engine);
(a') the same at its default tolerance, :data:`billiard_unfolding.hybrid.driver.TOL` (1e-14);
(b) ``engine="compiled"`` (the default where a C compiler is found): the model's CasADi
    functions generated as C in the compiled event loop (DOP853, events bracketed to rounding),
    at its default tolerance (1e-13);
(c) the closed form (``method="exact"``), where e = 1.

Prints each one's time, the ratios a/b and a'/b, the max |q_inf - closed form| of (a), (a'),
(b) (for e < 1, where there is no closed form: of (a) and (b) against (a')), and the number of
impacts of each.  Targets: (b) within 10x heyoka's time on the first two scenarios
(``bench/bench_peers.py``), error <= 1e-11 on the paper's example over 100 s, the same impacts.
Run: ``.venv/bin/python bench/bench_hybrid_engine.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example, simulate


def scenarios() -> dict[str, Scenario]:
    t = Table(2.0, 1.5)
    first = Scenario(t, FreeBallReference(t, [1.5, 1.0], [0.7, -0.9]),
                     gains=Gains((2.5, 2, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0)), q0=[0.5, 0.4], dq0=[0.8, 0.6],
                     copy0=(0, 0), horizon=60.0, points=601)
    return {
        "table 2 x 1.5, T = 60, 601 points": first,
        "table 3 x 1 (paper), T = 2000, 2001 points": paper_example(horizon=2000.0, points=2001),
        "paper's example, T = 100, 1001 points": paper_example(),
        "paper's example, e = 0.9": paper_example(restitution=0.9),
        "paper's example, e = 0.5, T = 30": paper_example(restitution=0.5, horizon=30.0, points=301),
    }


def best(fn, repeat: int):
    """The least CPU time of ``repeat`` calls (CPU, not wall, time: the machine may be shared)."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        times.append(time.process_time() - t0)
    return min(times), out


def main(repeat: int = 5) -> dict:
    methods = {
        "a": ("(a)  cvodes, tol 1e-12", {"engine": "cvodes", "tol": 1e-12}),
        "a2": ("(a') cvodes, default tol", {"engine": "cvodes"}),
        "b": ("(b)  compiled (default)", {"engine": "compiled"}),
    }
    out = {}
    for name, sc in scenarios().items():
        print(f"\n{name}, restitution {sc.restitution:g}")
        elastic = sc.restitution == 1.0
        runs = {}
        for key, (_, opts) in methods.items():
            simulate(sc, **opts)  # build (and compile) once
            reps = repeat if key == "b" else max(1, repeat // 2)
            runs[key] = best(lambda sc=sc, opts=opts: simulate(sc, **opts), reps)
        if elastic:
            runs["c"] = best(lambda sc=sc: simulate(sc, method="exact"), repeat)
        ref = runs["c"][1] if elastic else runs["a2"][1]
        against = "max |q_inf - closed form|" if elastic else "max |q_inf - (a')|"
        print(f"{'method':26s} {'CPU ms':>10s} {'impacts':>8s} {against:>26s}")
        for key, (label, _) in [*methods.items(), *((("c", ("(c)  closed form", None)),) if elastic else ())]:
            t, r = runs[key]
            err = float(np.abs(r.q_inf - ref.q_inf).max())
            print(f"{label:26s} {t * 1e3:10.2f} {len(r.impacts):8d} {err:26.2e}")
        ta, ta2, tb = runs["a"][0], runs["a2"][0], runs["b"][0]
        line = f"ratio a/b = {ta / tb:.1f}, a'/b = {ta2 / tb:.1f}"
        if elastic:
            line += f", b/c = {tb / runs['c'][0]:.2f}"
        print(line)
        out[name] = {k: v[0] for k, v in runs.items()}
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    main(ap.parse_args().repeat)
