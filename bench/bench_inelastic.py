"""The parts of the compensation of the restitution losses, each switched off in turn.

On the study's scenario (``billiard_unfolding.studies.inelastic.issue_scenario``, hybrid model,
median |q - y| over t >= 50 s) at e = 0.95, 0.9, 0.8: controller (4), the observer's velocity
jump alone (the feed-forward's time constant made 1e12 s, so it gives nothing back), the
jump with the feed-forward at several time constants, and ``learned`` (initial guess 1 and
0.6) at several forgetting rates of its least-squares estimate, with the estimate after 20
impacts and at the end.  Also the learned runs from the paper's example and from 8 random
initial states of the scenario (estimate after 20 impacts: the largest deviation from e).

Last, the sampled unfolding controller (h = 0.01) without noise and with noise 0.03 (2 % of the
shorter side), controller (4), ``known`` and ``learned`` (guess 1), on the scenario and on its 8
random initial states (median over them), with the learned estimate's largest deviation from e
after 20 and after 30 impacts, also without the robust weights of its regression; and one run's
learned / known ratio over 30 noise seeds.

Run: ``.venv/bin/python bench/bench_inelastic.py``.
"""

from __future__ import annotations

import numpy as np
from billiard_unfolding import controller as ctl
from billiard_unfolding import paper_example, simulate
from billiard_unfolding.hybrid import contact
from billiard_unfolding.studies.inelastic import estimate_after, issue_scenario, measured_settled_error

E = (0.95, 0.9, 0.8)


def configure(**constants) -> None:
    """Set the compensation's constants and drop the Functions built with the old ones."""
    for name, value in constants.items():
        setattr(ctl, name, value)
    for fn in (ctl.controller_function, ctl.compensation_jump_function, ctl.restitution_estimate_function,
               contact._model):
        fn.cache_clear()


def row(label: str, compensation: str, guess: float = 1.0) -> None:
    cells = []
    for e in E:
        r = simulate(issue_scenario(e, compensation=compensation, restitution_guess=guess))
        cell = f"{measured_settled_error(r):8.4f}"
        if compensation == "learned":
            cell += f" ({estimate_after(r):.4f}, {r.info['restitution_estimate'][-1]:.4f})"
        cells.append(cell)
    print(f"{label:<44s}" + "  ".join(f"{c:>26s}" for c in cells))


def main() -> None:
    defaults = {"RESTORE_TIME": ctl.RESTORE_TIME, "FORGET_RATE": ctl.FORGET_RATE}
    print(f"settled |q - y| at e = {', '.join(map(str, E))}; learned: (estimate after 20 impacts, at 60 s)")
    row("controller (4)", "none")
    configure(RESTORE_TIME=1e12)
    row("observer jump alone (no feed-forward)", "known")
    for tau in (0.3, 0.1, 0.03):
        configure(RESTORE_TIME=tau)
        row(f"jump + feed-forward, time constant {tau:g} s", "known")
    configure(**defaults)
    for rate in (0.0, 0.1, 0.3, 0.5):
        configure(FORGET_RATE=rate)
        for guess in (1.0, 0.6):
            row(f"learned, forgetting {rate:g}/s, guess {guess:g}", "learned", guess)
        dev = []
        for e in E:
            dev.append(abs(estimate_after(simulate(paper_example(restitution=e, compensation="learned"))) - e) / e)
        rng = np.random.default_rng(20261212)
        for _ in range(8):
            s = issue_scenario(0.9, q0=rng.uniform(0, 1, 2) * np.array([2.0, 1.5]), dq0=rng.uniform(-1, 1, 2))
            dev.append(abs(estimate_after(simulate(s.replace(compensation="learned"))) - 0.9) / 0.9)
        print(f"{'':<44s}paper's example and 8 random states: largest |estimate after 20 - e| / e = "
              f"{max(dev):.2%}")
    configure(**defaults)
    sampled()


def sampled() -> None:
    sampled_table()
    seeds()
    from billiard_unfolding import native
    from billiard_unfolding.sampled import controllers

    print("the same without the robust weights of the learned regression (OUTLIER_SPREAD = 1e12)")
    kept = controllers.OUTLIER_SPREAD
    controllers.OUTLIER_SPREAD = 1e12
    controllers.controller_step_function.cache_clear()
    native.library.cache_clear()
    try:
        sampled_table(("learned",))
    finally:
        controllers.OUTLIER_SPREAD = kept
        controllers.controller_step_function.cache_clear()
        native.library.cache_clear()


def seeds(e: float = 0.9, n: int = 30) -> None:
    """One run's learned / known settled error over ``n`` noise seeds of the scenario (noise 0.03)."""
    from billiard_unfolding.studies import simulate_sampled_batch

    runs = {c: simulate_sampled_batch([issue_scenario(e, compensation=c)] * n, "unfolding", 0.01, 0.03,
                                      seeds=list(range(n))) for c in ("known", "learned")}
    ratio = [measured_settled_error(a) / measured_settled_error(b)
             for a, b in zip(runs["learned"], runs["known"], strict=True)]
    print(f"e = {e:g}, {n} noise seeds of the scenario: one run's learned / known from {min(ratio):.2f} to "
          f"{max(ratio):.2f} (median {np.median(ratio):.2f})")


def sampled_table(comps=("none", "known", "learned")) -> None:
    from billiard_unfolding.studies import simulate_sampled_batch

    rng = np.random.default_rng(20261212)
    states = [(rng.uniform(0, 1, 2) * np.array([2.0, 1.5]), rng.uniform(-1, 1, 2)) for _ in range(8)]
    print(f"sampled, h = 0.01: settled |q - y| of {' / '.join(comps)} (the scenario; median of 8 random "
          "states); learned: the largest |e_hat - e| / e over the 9 runs after 20 and after 30 impacts")
    for noise in (0.0, 0.03):
        cells = []
        for e in E:
            vals, dev = [], []
            for comp in comps:
                one = simulate_sampled_batch([issue_scenario(e, compensation=comp)], "unfolding", 0.01, noise,
                                             seeds=[1])[0]
                many = simulate_sampled_batch([issue_scenario(e, q0=q0, dq0=dq0, compensation=comp)
                                               for q0, dq0 in states], "unfolding", 0.01, noise, seeds=list(range(8)))
                vals.append((measured_settled_error(one), np.median([measured_settled_error(r) for r in many])))
                if comp == "learned":
                    dev = [max(abs(estimate_after(r, k) - e) / e for r in [one, *many]) for k in (20, 30)]
            cells.append(" / ".join(f"{v[0]:.4f}" for v in vals) + " (" + " / ".join(f"{v[1]:.4f}" for v in vals)
                         + f") e: {dev[0]:.2%}, {dev[1]:.2%}")
        print(f"noise {noise:<5g}")
        for e, c in zip(E, cells, strict=True):
            print(f"  e = {e:<5g} {c}")


if __name__ == "__main__":
    main()
