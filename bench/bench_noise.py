"""The copy-index estimator's targets measured side by side: its filter against the two-sample rule.

For noise 1, 2, 5 and 10 % of the shorter side, on the paper's example and ``--scenarios``
random tables, gains and initial states (T = 60, h = 0.01), prints the median settled
tracking error (|q - y| over the last 10 s) of the unfolding controller with the filter, with
the rule before it (``estimator="two-sample"``) and of the mirror controller (filter), the
ratio unfolding / mirror (target <= 1) and the share of runs whose copy index ends right.
Then the drift target: the paper's example over 1000 s at noise 0.05, per seed, the share of
samples with a wrong copy index (target < 0.1 %) and whether it is right at the end, and for the
filter the count of wrong samples (in the first 100 s).

Then what a user may get wrong: the noise level the estimator is told (half to four times the
true one; below it, the filter raises the level from its residuals) and inelastic edges
(``e < 1``, the estimator told ``e``, or 1).

Last, the filter's consistency on one 300 s run of the paper's example at noise 0.05 (seed 1,
replayed by :func:`~billiard_unfolding.studies.robustness.replay_estimator`): per axis, over
t >= 200 s, the median prediction std ``sigma``, the rms of (prediction error / sigma) (1 for a
consistent filter) and the wrong picks per 100 s.

``--no-coast`` keeps the controller's force on through crossings (``ESTIMATOR["coast"] = 0``,
the filter before coasting): run both to see what coasting buys.  ``--ekf`` linearises the
prediction near the edges too (no unscented transform, no sign variance, no coasting), to see
what the unscented prediction fixes.  ``--one-sided`` runs the filter's first version instead
(one-sided measurement update, linearised prediction, white acceleration 1e-4, no coasting).

``--no-adapt`` keeps the noise level the estimator is told (no raising from the residuals);
``--no-trust`` coasts whatever the residuals say (``ESTIMATOR["coast_trust"] = inf``).
``--misspecified`` runs that section alone.

Run: ``.venv/bin/python bench/bench_noise.py [--scenarios N] [--seeds N] [--no-coast] [--no-adapt]
[--no-trust] [--one-sided | --ekf] [--misspecified]``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example
from billiard_unfolding.studies import simulate_sampled_batch
from billiard_unfolding.studies.robustness import copy_index_error, replay_estimator


def random_scenario(rng, horizon=60.0):
    L = rng.uniform(1.0, 3.0, 2)
    tab = Table(*L)
    ref = FreeBallReference(tab, rng.uniform(0.1, 0.9) * L, rng.uniform(-0.8, 0.8, 2))
    return Scenario(tab, ref, Gains(tuple(rng.uniform(0.8, 2.5, 4)), tuple(rng.uniform(0.8, 2.5, 4))),
                    q0=rng.uniform(0.05, 0.95, 2) * L, dq0=rng.uniform(-1, 1, 2), copy0=(0, 0), horizon=horizon,
                    points=int(horizon / 0.1) + 1)


def tails(results):
    return np.array([np.median(r.tracking_error[-1000:]) for r in results])


def main(n: int = 15, n_seeds: int = 4) -> dict:
    rng = np.random.default_rng(11)
    scs = [paper_example(horizon=60.0)] + [random_scenario(rng) for _ in range(n)]
    seeds = list(range(200, 200 + len(scs)))
    out = {}
    print(f"{len(scs)} scenarios (paper's example + {n} random), T = 60, h = 0.01")
    print(f"{'noise/L_min':>11s} {'filter':>9s} {'before':>9s} {'mirror':>9s} {'filter/mirror':>13s} "
          f"{'copy right at end':>18s}")
    for frac in (0.01, 0.02, 0.05, 0.1):
        sds = [frac * min(sc.table.lengths) for sc in scs]
        new = simulate_sampled_batch(scs, "unfolding", 0.01, sds, seeds=seeds, errors="keep")
        old = simulate_sampled_batch(scs, "unfolding", 0.01, sds, seeds=seeds, errors="keep", estimator="two-sample")
        mir = simulate_sampled_batch(scs, "mirror", 0.01, sds, seeds=seeds, errors="keep")
        tn, to, tm = np.median(tails(new)), np.median(tails(old)), np.median(tails(mir))
        right = np.mean([not copy_index_error(r, sc)[-1].any() for r, sc in zip(new, scs, strict=True)])
        out[frac] = {"filter": tn, "before": to, "mirror": tm, "right_at_end": right}
        print(f"{frac:11.0%} {tn:9.2g} {to:9.2g} {tm:9.2g} {tn / tm:13.3f} {right:18.0%}")
    sc = paper_example(horizon=1000.0)
    print("\npaper's example, 1000 s, noise 0.05: share of samples with a wrong copy index, right at the end")
    for est in ("filter", "two-sample"):
        rs = simulate_sampled_batch([sc] * n_seeds, "unfolding", 0.01, 0.05, seeds=list(range(1, n_seeds + 1)),
                                    estimator=est, errors="keep")
        errs = [copy_index_error(r, sc) for r in rs]
        share = [float(np.mean(np.any(e != 0, axis=1))) for e in errs]
        end = [not e[-1].any() for e in errs]
        out[est] = share
        print(f"  {est:10s} " + "  ".join(f"{s:7.2%} {'right' if ok else 'wrong'}" for s, ok in zip(share, end,
                                                                                                   strict=True)))
        if est == "filter":  # where the wrong samples are: the filter's std falls like 1 / sqrt(t)
            wrong = [np.any(e != 0, axis=1) for e in errs]
            print(f"  {'':10s} wrong samples (in the first 100 s): " + "  ".join(
                f"{int(w.sum())} ({int(w[rs[0].t < 100].sum())})" for w in wrong))
    misspecified()
    consistency()
    return out


def misspecified(seeds=(1, 2, 3, 4)) -> None:
    """What a user may get wrong: the noise level the estimator is told, and the restitution."""
    sc = paper_example(horizon=1000.0)
    print("\npaper's example, 1000 s, noise 0.05, the estimator told another noise level (seeds "
          f"{', '.join(map(str, seeds))}): wrong samples, right at the end, settled error")
    for told in (0.0125, 0.025, 0.05, 0.1, 0.2):
        rs = simulate_sampled_batch([sc] * len(seeds), "unfolding", 0.01, 0.05, seeds=list(seeds), errors="keep",
                                    assumed_noise_std=told)
        errs = [copy_index_error(r, sc) for r in rs]
        print(f"  told {told:6.4f}: " + "  ".join(
            f"{np.mean(np.any(e != 0, axis=1)):6.2%} {'right' if not e[-1].any() else 'wrong'} "
            f"{np.median(r.tracking_error[-1000:]):.2g}" for e, r in zip(errs, rs, strict=True)))
    print("\npaper's example, 300 s, inelastic edges: settled error without noise | with noise 0.05 (seeds 1-3),"
          " the estimator told e (share of wrong samples) | told e = 1 (the FMU's default)")
    for e in (0.95, 0.9, 0.8):
        s = paper_example(horizon=300.0, restitution=e)
        clean = np.median(simulate_sampled_batch([s], "unfolding", 0.01, 0.0)[0].tracking_error[-1000:])
        rs = simulate_sampled_batch([s] * 3, "unfolding", 0.01, 0.05, seeds=[1, 2, 3], errors="keep")
        told1 = simulate_sampled_batch([s] * 3, "unfolding", 0.01, 0.05, seeds=[1, 2, 3], errors="keep",
                                       assumed_restitution=1.0)
        print(f"  e = {e:4.2f}: {clean:.3g} | told e: " + "  ".join(
            f"{np.median(r.tracking_error[-1000:]):.3g} ({np.mean(np.any(copy_index_error(r, s) != 0, axis=1)):.2%})"
            for r in rs) + " | told 1: " + "  ".join(f"{np.median(r.tracking_error[-1000:]):.3g}" for r in told1))


def consistency(horizon: float = 300.0, since: float = 200.0) -> None:
    sc = paper_example(horizon=horizon)
    r = simulate_sampled_batch([sc], "unfolding", 0.01, 0.05, seeds=[1], errors="keep")[0]
    rp = replay_estimator(r, sc, 0.05)
    late = r.t >= since
    wrong = copy_index_error(r, sc)[late] != 0
    z = (rp["pred"] - r.q_inf)[late] / rp["sigma"][late]
    print(f"\nfilter consistency, paper's example, noise 0.05, seed 1, t in [{since:g}, {horizon:g}] s:")
    for j in (0, 1):
        print(f"  axis {j + 1} (L = {sc.table.lengths[j]:g}): median sigma {np.median(rp['sigma'][late, j]):.2g}, "
              f"rms(error / sigma) {np.sqrt(np.mean(z[:, j] ** 2)):.2f}, "
              f"wrong picks per 100 s {100 * wrong[:, j].sum() / (horizon - since):.0f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=15)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--one-sided", action="store_true", help="the filter's first version (one-sided update, EKF)")
    ap.add_argument("--ekf", action="store_true", help="the prediction linearised near the edges too")
    ap.add_argument("--no-coast", action="store_true", help="no coasting through crossings (the filter before it)")
    ap.add_argument("--no-adapt", action="store_true", help="the noise level told, not raised from the residuals")
    ap.add_argument("--no-trust", action="store_true", help="coast whatever the filter's residuals say")
    ap.add_argument("--misspecified", action="store_true", help="only the section on a wrong noise level / restitution")
    a = ap.parse_args()
    from billiard_unfolding import sampled  # ESTIMATOR is read once, when the Functions are built

    if a.one_sided:
        sampled.ESTIMATOR.update(two_sided=0.0, unscented=0.0, accel_std=1e-4, accel_floor=1e-4, coast=0.0)
    if a.no_coast:
        sampled.ESTIMATOR.update(coast=0.0)
    if a.ekf:
        sampled.ESTIMATOR.update(unscented=0.0, coast=0.0)
    if a.no_adapt or a.one_sided or a.ekf:
        sampled.ESTIMATOR.update(noise_memory=math.inf)
    if a.no_trust:
        sampled.ESTIMATOR.update(coast_trust=math.inf)
    if a.misspecified:
        misspecified()
    else:
        main(a.scenarios, a.seeds)
