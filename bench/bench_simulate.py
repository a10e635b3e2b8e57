"""Side-by-side cost of three ways to simulate the paper's example (T = 100 s, 1001 points).

(a) the CasADi hybrid model on its default engine (impacts as events; the compiled event
    loop where a C compiler is found, see ``bench/bench_hybrid_engine.py``);
(b) what a user would write instead: scipy ``solve_ivp`` with terminal events, restarted at
    each impact, at the same tolerances (kept here, not in the package);
(c) the closed-form solver in P_inf.

Prints each method's median time, its max error vs (c) in P_inf, and the ratios b/a, b/c.
Targets: a >= 20x faster than b with error <= 1e-9; c >= 1000x faster than b.
Run: ``.venv/bin/python bench/bench_simulate.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from billiard_unfolding import paper_example, simulate_exact, simulate_hybrid
from scipy.integrate import solve_ivp

TOL = 1e-12


def solve_ivp_baseline(scenario, method="RK45"):
    """Plant (1) + controller (4) in P, walls as terminal events, restarted at each impact."""
    table, ref, g = scenario.table, scenario.reference, scenario.gains
    L = table.lengths
    l1 = np.array([g.observer[0], g.observer[2]])
    l2 = np.array([g.observer[1], g.observer[3]])
    k1 = np.array([g.controller[0], g.controller[2]])
    k2 = np.array([g.controller[1], g.controller[3]])
    c, s = table.copy_transform(scenario.copy0)
    c, s = c.copy(), s.copy()

    def rhs(t, x):
        q, dq, qh, vh = x[0:2], x[2:4], x[4:6], x[6:8]
        q_inf = c + s * q
        y = ref.start + ref.velocity * t
        w = k1 * (ref.velocity - vh) + k2 * (y - qh)
        u = s * w
        return np.concatenate([dq, u, vh + l1 * (q_inf - qh), s * u + l2 * (q_inf - qh)])

    events = []
    for j in (0, 1):
        for side in (0, 1):
            def ev(t, x, j=j, side=side):
                return x[j] if side == 0 else L[j] - x[j]
            ev.terminal, ev.direction = True, -1
            events.append(ev)

    t_grid = scenario.t
    x = np.concatenate([scenario.q0, scenario.dq0, scenario.qhat0, scenario.vhat0])
    t0 = 0.0
    out = []
    while True:
        rest = t_grid[t_grid >= t0]
        sol = solve_ivp(rhs, (t0, t_grid[-1]), x, method=method, t_eval=rest, events=events,
                        rtol=TOL, atol=TOL)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed at t = {t0}: {sol.message}")
        n = len(sol.t)
        out.extend((sol.t[i], c + s * sol.y[:2, i]) for i in range(n))
        if sol.status != 1:
            break
        hit = [i for i, te in enumerate(sol.t_events) if te.size]
        te = sol.t_events[hit[0]][0]
        x = sol.y_events[hit[0]][0].copy()
        for i in hit:
            j, side = divmod(i, 2)
            x[2 + j] = -x[2 + j]
            if side == 1:
                c[j] += 2 * s[j] * L[j]
            s[j] = -s[j]
            x[j] = side * L[j]
        t0 = te
        if te >= t_grid[-1]:
            break
    t_out = np.array([p[0] for p in out])
    q_inf = np.array([p[1] for p in out])
    # keep one sample per grid point (an impact exactly on a grid point appears twice)
    _, first = np.unique(np.round(t_out, 12), return_index=True)
    return q_inf[first]


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), res


def main(repeat: int = 5) -> dict:
    sc = paper_example()
    simulate_hybrid(sc)  # build the CasADi model once (cached), as a user's second call would
    tc, exact = median_time(lambda: simulate_exact(sc, impacts=False), repeat * 4)
    ta, hyb = median_time(lambda: simulate_hybrid(sc), repeat)
    tb, base = median_time(lambda: solve_ivp_baseline(sc), max(1, repeat // 2))
    tb2, base2 = median_time(lambda: solve_ivp_baseline(sc, "DOP853"), max(1, repeat // 2))
    err_a = float(np.abs(hyb.q_inf - exact.q_inf).max())
    err_b = float(np.abs(base - exact.q_inf).max())
    err_b2 = float(np.abs(base2 - exact.q_inf).max())
    rows = [
        ("(a) CasADi hybrid (default engine)", ta, err_a),
        ("(b) solve_ivp RK45 + restarts", tb, err_b),
        ("(b') solve_ivp DOP853 + restarts", tb2, err_b2),
        ("(c) closed form (expm)", tc, 0.0),
    ]
    print(f"paper example, T = {sc.horizon:g} s, {sc.points} points, {len(hyb.impacts)} impacts, tol {TOL:g}")
    print(f"{'method':38s} {'median s':>10s} {'max err P_inf':>14s}")
    for name, t, e in rows:
        print(f"{name:38s} {t:10.4f} {e:14.2e}")
    print(f"ratio b/a  = {tb / ta:8.1f}   (target >= 20, with err(a) <= 1e-9)")
    print(f"ratio b/c  = {tb / tc:8.1f}   (target >= 1000)")
    print(f"ratio b'/a = {tb2 / ta:8.1f}   (DOP853 baseline, for reference)")
    return {"a": ta, "b": tb, "b2": tb2, "c": tc, "err_a": err_a, "err_b": err_b}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    main(ap.parse_args().repeat)
