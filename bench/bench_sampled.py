"""Cost per scenario of a noisy sampled-data sweep, three ways, side by side in one process.

The scenarios: the paper's table and gains, random initial ball states (copy (0, 0)),
position noise 0.02, saturation 1.0, h = 0.01, T = 60 s (6000 samples), unfolding controller.

(a) batched compiled: :func:`billiard_unfolding.studies.engine.run_batch` (the scenarios of a
    batch advanced together by the C loop over the CasADi-generated steps), metrics included;
(b) closed form: the same rows without noise, saturation and sampling (``h = 0``), which
    :func:`run_batch` sends to :func:`billiard_unfolding.simulate_exact` (the fast path of
    the sweeps), metrics included;
(c) Python loop: the same CasADi Functions (``controller_step``, ``billiard_zoh_segment``)
    called from Python sample by sample, as a user without the compiled loop would (on a
    few scenarios: it is slow).

Prints the per-scenario CPU time of each (process time, the best of ``--repeats`` alternated
runs: other load on the machine only adds to it) and the ratios a/b (target <= 3) and c/a (target >= 30).
Run: ``.venv/bin/python bench/bench_sampled.py [--scenarios N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from billiard_unfolding import sampled as S
from billiard_unfolding.studies import SweepSpec
from billiard_unfolding.studies.engine import run_batch
from billiard_unfolding.studies.spec import build_scenario


def rows(n: int, sampled: bool) -> list[dict]:
    base = {"copy": [0, 0], "horizon": 60.0, "points": 601}
    if sampled:
        base.update(h=0.01, noise_std=0.02, saturation=1.0)
    return SweepSpec.from_dict({
        "sweep": {"seed": 7, "samples": n},
        "base": base,
        "random": {"ball": [[0.0, 3.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]},
    }).scenarios()


def python_loop(row: dict) -> float:
    """One scenario by a Python loop over the CasADi Functions (VM-evaluated); final error."""
    sc = build_scenario(row)
    f, z = S.controller_step_function("unfolding"), S.zoh_segment_function()
    h = row["h"]
    n = round(sc.horizon / h)
    noise = np.random.default_rng(row["noise_seed"]).normal(0.0, row["noise_std"], size=(n + 1, 2))
    x, p = S.initial_state(sc), S.parameters(sc, row["saturation"], "discrete", row["noise_std"])
    obs = S.observer_coefficients_function()(p, h)
    px, k, c = np.r_[sc.q0, sc.dq0], np.zeros(2), np.array(sc.copy0, float)
    par = np.r_[sc.table.lengths, sc.restitution, 1e-6]
    ref = np.zeros(6)
    for i in range(n + 1):
        u, x, _ = f(px[:2] + noise[i], x, i * h, p, ref, obs)
        if i == n:
            break
        rem = h
        while True:
            px, k, c, tau, _, _ = z(px, k, c, u, par, rem)
            tau = float(tau)
            if not tau < rem:
                break
            rem -= tau
    return float(np.linalg.norm(np.array(px).ravel()[:2] - sc.table.fold(sc.reference.y_inf(sc.horizon))))


def main(n: int = 200, n_python: int = 3, repeats: int = 3) -> dict:
    rs, rc = rows(n, True), rows(n, False)
    run_batch(rs[:2])  # warm-up: builds/loads the compiled library, imports
    run_batch(rc[:2])
    t_a = t_b = float("inf")
    for _ in range(repeats):  # alternated, the best of each: other load on the machine only adds
        t0 = time.process_time()
        a = run_batch(rs)
        t_a = min(t_a, (time.process_time() - t0) / n)
        t0 = time.process_time()
        b = run_batch(rc)
        t_b = min(t_b, (time.process_time() - t0) / n)
    t0 = time.process_time()
    finals = [python_loop(r) for r in rs[:n_python]]
    t_c = (time.process_time() - t0) / n_python
    assert (a["error"] == "").all() and (b["error"] == "").all()
    # the Python loop runs the same rules: the same final positions as the compiled loop
    assert np.allclose(finals, a["final_error"].to_numpy()[:n_python], atol=1e-9)
    print(f"(a) batched compiled sampled (h = 0.01, T = 60, noise): {1e3 * t_a:8.2f} ms per scenario  ({n} runs)")
    print(f"(b) closed form (h = 0, same states):                    {1e3 * t_b:8.2f} ms per scenario  ({n} runs)")
    print(f"(c) Python loop over the same CasADi Functions:          {1e3 * t_c:8.2f} ms per scenario  "
          f"({n_python} runs)")
    print(f"a / b = {t_a / t_b:.2f}  (target <= 3)")
    print(f"c / a = {t_c / t_a:.0f}  (target >= 30)")
    return {"batched": t_a, "closed_form": t_b, "python": t_c}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=200)
    ap.add_argument("--python-runs", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    main(args.scenarios, args.python_runs, args.repeats)
