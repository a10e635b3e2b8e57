"""Tracking on inelastic boxes: the settled error against e and the gains, measured and in closed form.

Each impact with restitution e on axis j multiplies the ball's unfolded velocity by e
(``sigma_j`` flips, ``dq_j -> -e dq_j``).  With a free-ball reference ``y_inf = y0 + v t``
the ball, tracking it, crosses a lattice line ``q_inf,j = k L_j`` every ``T_j = L_j / |v_j|``
seconds, and each crossing takes :func:`loss_per_impact` ``= (1 - e) |v_j|`` of its unfolded
speed (and ``(1 - e^2) v_j^2 / 2`` of its kinetic energy per unit mass).  On average that is
a drag :func:`mean_drag` ``D_j = (1 - e) v_j |v_j| / L_j`` on the unfolded motion, which
controller (4) leaves uncorrected: its observer, not told of the impacts, carries a mean
estimation error ``D_j / l_j2`` (and ``D_j l_j1 / l_j2`` in velocity), and the ball settles
behind the reference by :func:`settled_lag`
``D_j (1 / l_j2 + 1 / k_j2 + k_j1 l_j1 / (k_j2 l_j2))``, to first order in ``1 - e`` (the
mean of the exact periodic orbit below is larger by about ``(1 - e) / 2`` of it; claim
``compensation_error_dynamics`` of ``billiard-unfolding verify`` derives the lag and the
stability of the compensated loop).

Per axis the closed loop is linear between impacts and its impacts are affine jumps, so
the settled motion is a periodic orbit of period ``T_j`` written in closed form by
:func:`periodic_orbit` (matrix exponentials, one per axis), for controller (4) and for the
compensation (:func:`~billiard_unfolding.controller.compensation_jump_function`), which
makes the observer's velocity jump with the ball and gives the lost velocity back with the
time constant :data:`~billiard_unfolding.controller.RESTORE_TIME`: the mean lag is then 0
and what is left is a ripple of order ``(1 - e) |v_j| RESTORE_TIME``.
:func:`predicted_settled_error` is the median of ``|q - y|`` on that orbit, which
:func:`study` sets beside the hybrid model's runs (``python -m
billiard_unfolding.studies.inelastic --out DIR``: the table and ``inelastic.png``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from .. import controller as ctl
from ..reference import FreeBallReference
from ..scenario import Scenario

__all__ = ["estimate_after", "issue_scenario", "loss_per_impact", "main", "mean_drag", "measured_settled_error",
           "periodic_orbit", "predicted_settled_error", "settled_lag", "study"]


def loss_per_impact(v: float, e: float) -> float:
    """The unfolded speed an impact takes from a ball moving at ``v`` along the axis: ``(1 - e) |v|``.

    >>> loss_per_impact(-0.9, 0.8)
    0.18
    """
    return round((1.0 - e) * abs(v), 15)


def mean_drag(v: float, L: float, e: float) -> float:
    """The mean unfolded deceleration of the impacts on an axis of length ``L``: ``(1 - e) v |v| / L``.

    One impact every ``L / |v|`` seconds, each taking :func:`loss_per_impact`.

    >>> round(mean_drag(0.9, 1.5, 0.9), 12)
    0.054
    """
    return (1.0 - e) * v * abs(v) / L


def settled_lag(v: float, L: float, e: float, l1: float, l2: float, k1: float, k2: float) -> float:
    """Controller (4)'s mean settled ``y_inf,j - q_inf,j`` on an axis (the averaged loop's equilibrium).

    ``D (1 / l2 + 1 / k2 + k1 l1 / (k2 l2))`` with ``D`` = :func:`mean_drag`; the sign of
    ``v``: the ball lags behind the reference along its motion.  First order in ``1 - e``:
    :func:`periodic_orbit` is exact.

    >>> round(settled_lag(0.9, 1.5, 0.9, 1.8, 1.2, 1.6, 1.0), 6)
    0.2286
    """
    return mean_drag(v, L, e) * (1.0 / l2 + 1.0 / k2 + k1 * l1 / (k2 * l2))


def _flow(l1, l2, k1, k2, restore_time):
    """The flow matrix of one axis, state ``(z, z', eps, w, m)``: ``z = q_inf - y``, ``eps = q_inf - qhat``,
    ``w = dq_inf - vhat``, ``m`` the feed-forward (0 and unused for controller (4))."""
    A = np.zeros((5, 5))
    A[:4, :4] = ctl.error_dynamics_matrix(l1, l2, k1, k2)
    A[1, 4] = 1.0
    A[4, 4] = -1.0 / restore_time
    return A


def _jump(v: float, e: float, compensation: str, restore_time: float) -> tuple[np.ndarray, np.ndarray]:
    """The impact as an affine map ``X+ = J X- + b`` (the ball's velocity before it is ``v + z'``)."""
    J, b = np.eye(5), np.zeros(5)
    J[1, 1], b[1] = e, -(1 - e) * v                               # z'+ = e (v + z') - v
    if compensation == "none":
        J[3, 1], b[3] = -(1 - e), -(1 - e) * v                    # w+ = w - (1 - e)(v + z'): vhat unchanged
    else:
        J[3, 3] = e                                               # vhat -> e vhat: w+ = e w
        J[4, 1], J[4, 3], b[4] = ((1 - e) / restore_time, -(1 - e) / restore_time,
                                  (1 - e) * v / restore_time)     # m += (1 - e) vhat / tau, vhat = v + z' - w
    return J, b


def periodic_orbit(v: float, L: float, e: float, gains_row, compensation: str = "none",
                   restore_time: float | None = None, phases: np.ndarray | None = None) -> np.ndarray:
    """The settled periodic orbit of one axis: ``(z, z', eps, w, m)`` at ``phases`` after an impact.

    ``gains_row`` is ``(l1, l2, k1, k2)``; period ``T = L / |v|``; ``X(0+) = (I - J e^{A T})^{-1} b``
    with the impact's affine map ``J, b`` and the flow matrix ``A``; returns ``(len(phases), 5)``.
    ``compensation="learned"`` once its estimate has converged is ``"known"``.

    >>> X = periodic_orbit(0.9, 1.5, 0.9, (1.8, 1.2, 1.6, 1.0), "none", phases=np.linspace(0, 1.5 / 0.9, 2001))
    >>> round(float(-X[:, 0].mean()), 3), round(settled_lag(0.9, 1.5, 0.9, 1.8, 1.2, 1.6, 1.0), 3)
    (0.241, 0.229)
    """
    tau = ctl.RESTORE_TIME if restore_time is None else restore_time
    kind = "none" if compensation == "none" else "known"
    T = L / abs(v)
    A = _flow(*gains_row, tau)
    J, b = _jump(v, e, kind, tau)
    x0 = np.linalg.solve(np.eye(5) - J @ expm(A * T), b)
    phases = np.linspace(0.0, T, 201)[:-1] if phases is None else np.asarray(phases, dtype=float)
    # e^{A phi} x0 on every phase: the eigen-decomposition of A (distinct eigenvalues for the gains here)
    w, V = np.linalg.eig(A)
    if np.min(np.abs(np.subtract.outer(w, w))[~np.eye(5, dtype=bool)]) > 1e-6:
        c = np.linalg.solve(V, x0)
        return np.real((V[None, :, :] * np.exp(np.outer(phases, w))[:, None, :]) @ c)
    return np.array([expm(A * p) @ x0 for p in phases])


def predicted_settled_error(scenario: Scenario, compensation: str = "none", span: float = 2000.0,
                            samples: int = 200_001) -> float:
    """The median of ``|q_inf - y_inf|`` on the axes' periodic orbits, over ``span`` seconds of their phases.

    Needs a box and a :class:`~billiard_unfolding.FreeBallReference` moving along every axis.
    """
    ref = scenario.reference
    if not isinstance(ref, FreeBallReference) or np.any(ref.velocity == 0):
        raise ValueError("the prediction needs a free-ball reference moving along every axis")
    t = np.linspace(0.0, span, samples)
    z = np.zeros((samples, scenario.dim))
    for j in range(scenario.dim):
        L, v = scenario.table.lengths[j], ref.velocity[j]
        z[:, j] = periodic_orbit(v, L, scenario.restitution, scenario.gains.axis(j), compensation,
                                 phases=np.mod(t, L / abs(v)))[:, 0]
    return float(np.median(np.linalg.norm(z, axis=1)))


def measured_settled_error(result, t0: float = 50.0) -> float:
    """The median ``|q - y|`` (in P) of a run over ``t >= t0``."""
    return float(np.median(np.linalg.norm(result.q - result.y, axis=1)[result.t >= t0]))


def estimate_after(result, impacts: int = 20) -> float:
    """The estimate of e of a ``learned`` run just after its ``impacts``-th impact (NaN if fewer)."""
    if len(result.impacts) < impacts:
        return float("nan")
    t = result.impacts[impacts - 1].time
    return float(result.info["restitution_estimate"][min(np.searchsorted(result.t, t + 1e-9), len(result.t) - 1)])


def issue_scenario(e: float = 1.0, **changes) -> Scenario:
    """The study's scenario: table 2 x 1.5, ball (0.5, 0.4) at (0.8, 0.6), free-ball reference from
    (1.5, 1.0) at (0.7, -0.9), observer gains (2.5, 2, 1.8, 1.2), controller gains (1.9, 1.3, 1.6, 1.0), T = 60 s.

    >>> s = issue_scenario(0.9)
    >>> s.table.lengths.tolist(), s.restitution
    ([2.0, 1.5], 0.9)
    """
    from ..controller import Gains
    from ..tables import Table

    tab = Table(2.0, 1.5)
    base = {"table": tab, "reference": FreeBallReference(tab, (1.5, 1.0), (0.7, -0.9)),
            "gains": Gains((2.5, 2.0, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0)), "q0": (0.5, 0.4), "dq0": (0.8, 0.6),
            "horizon": 60.0, "points": 601, "restitution": e}
    base.update(changes)
    return Scenario(**base)


def _scaled(scenario: Scenario, g: float) -> Scenario:
    """The scenario with every pole of the error dynamics times ``g`` (``l1, k1`` times g, ``l2, k2`` times g^2)."""
    from ..controller import Gains

    rows = scenario.gains.rows * np.array([g, g * g, g, g * g])
    return scenario.replace(gains=Gains.per_axis(rows, scenario.dim))


def study(restitutions=(1.0, 0.95, 0.9, 0.8), gain_scales=(0.6, 0.8, 1.0, 1.4, 2.0), e_gains: float = 0.9,
          base: Scenario | None = None) -> dict:
    """The settled error (hybrid model, median ``|q - y|`` over t >= 50 s) for none / known / learned.

    Returns ``{"e": rows, "gains": rows}``: per restitution (at the base gains) and per gain
    scale (at ``e_gains``) the measured and predicted settled errors of each compensation, and
    for ``learned`` (told nothing: initial guess 1) its estimate of e after 20 impacts.
    """
    from .. import simulate

    base = issue_scenario() if base is None else base

    def row(s: Scenario, **key) -> dict:
        out = dict(key)
        for comp in ctl.COMPENSATIONS:
            r = simulate(s.replace(compensation=comp))
            out[comp] = measured_settled_error(r)
            out[f"{comp}_predicted"] = predicted_settled_error(s, comp) if s.restitution < 1 else 0.0
            if comp == "learned":
                out["estimate_20"] = estimate_after(r)
        return out

    return {"e": [row(base.replace(restitution=e), e=e) for e in restitutions],
            "gains": [row(_scaled(base.replace(restitution=e_gains), g), scale=g, e=e_gains)
                      for g in gain_scales]}


def sampled_study(restitutions=(0.95, 0.9, 0.8), h: float = 0.01, noise_std: float = 0.03, states: int = 8,
                  seed: int = 20261212, base: Scenario | None = None) -> list[dict]:
    """The sampled unfolding controller on the study's scenario and ``states`` random initial states of it.

    Per restitution, sampled at ``h`` with position noise ``noise_std`` (one noise seed per
    run): the median over the runs of the settled error of each compensation (``learned``
    told nothing: initial guess 1), the ratio of the medians ``learned / known`` and the largest
    ratio of one run's, and the largest ``|e_hat - e| / e`` after 20 impacts.
    """
    from .sampled import simulate_sampled_batch

    base = issue_scenario() if base is None else base
    rng = np.random.default_rng(seed)
    L = base.table.lengths
    starts = [(base.q0, base.dq0)] + [(rng.uniform(0, 1, 2) * L, rng.uniform(-1, 1, 2)) for _ in range(states)]
    rows = []
    for e in restitutions:
        out = {"e": e, "runs": len(starts)}
        runs = {}
        for comp in ctl.COMPENSATIONS:
            scs = [base.replace(restitution=e, q0=q0, dq0=dq0, compensation=comp) for q0, dq0 in starts]
            runs[comp] = simulate_sampled_batch(scs, "unfolding", h, noise_std, seeds=list(range(len(scs))))
            out[comp] = float(np.median([measured_settled_error(r) for r in runs[comp]]))
        out["learned_over_known"] = out["learned"] / out["known"]
        out["worst_learned_over_known"] = max(measured_settled_error(a) / measured_settled_error(b)
                                              for a, b in zip(runs["learned"], runs["known"], strict=True))
        out["estimate_20_deviation"] = max(abs(estimate_after(r) - e) / e for r in runs["learned"])
        rows.append(out)
    return rows


def main(out_dir: str | Path = "out/inelastic", show: bool = False) -> Path:
    """Run :func:`study` and :func:`sampled_study`, print their tables, write ``inelastic.csv``,
    ``inelastic_sampled.csv`` and ``inelastic.png`` to ``out_dir``."""
    from .plots import plot_inelastic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = study()
    print("settled |q - y| (median over t >= 50 s; hybrid model; predicted: the periodic orbit in closed form)")
    print(f"{'e':>5s} {'none':>8s} {'pred.':>8s} {'known':>8s} {'pred.':>8s} {'learned':>8s} {'e after 20':>10s}")
    for r in res["e"]:
        print(f"{r['e']:5.2f} {r['none']:8.4f} {r['none_predicted']:8.4f} {r['known']:8.4f} "
              f"{r['known_predicted']:8.4f} {r['learned']:8.4f} {r['estimate_20']:10.4f}")
    print("against the gains (all poles times the scale), e = 0.9")
    print(f"{'scale':>5s} {'none':>8s} {'pred.':>8s} {'known':>8s} {'pred.':>8s} {'learned':>8s} {'e after 20':>10s}")
    for r in res["gains"]:
        print(f"{r['scale']:5.2f} {r['none']:8.4f} {r['none_predicted']:8.4f} {r['known']:8.4f} "
              f"{r['known_predicted']:8.4f} {r['learned']:8.4f} {r['estimate_20']:10.4f}")
    samp = sampled_study()
    print("sampled unfolding controller, h = 0.01, noise 0.03: median over the scenario and 8 random initial "
          "states; learned / known (of the medians, and the largest of one run's); the largest |e_hat - e| / e "
          "after 20 impacts")
    print(f"{'e':>5s} {'none':>8s} {'known':>8s} {'learned':>8s} {'l / k':>8s} {'largest':>8s} {'e dev.':>8s}")
    for r in samp:
        print(f"{r['e']:5.2f} {r['none']:8.4f} {r['known']:8.4f} {r['learned']:8.4f} "
              f"{r['learned_over_known']:8.3f} {r['worst_learned_over_known']:8.3f} "
              f"{r['estimate_20_deviation']:8.2%}")
    with (out / "inelastic_sampled.csv").open("w", encoding="utf-8") as fh:
        keys = ["e", "runs", "none", "known", "learned", "learned_over_known", "worst_learned_over_known",
                "estimate_20_deviation"]
        fh.write(",".join(keys) + "\n")
        for r in samp:
            fh.write(",".join(repr(r[k]) for k in keys) + "\n")
    print(f"wrote {out / 'inelastic_sampled.csv'}")
    with (out / "inelastic.csv").open("w", encoding="utf-8") as fh:
        keys = ["none", "none_predicted", "known", "known_predicted", "learned", "learned_predicted", "estimate_20"]
        fh.write(",".join(["sweep", "value", *keys]) + "\n")
        for sweep, col in (("e", "e"), ("gains", "scale")):
            for r in res[sweep]:
                fh.write(",".join([sweep, repr(r[col]), *(repr(r[k]) for k in keys)]) + "\n")
    print(f"wrote {out / 'inelastic.csv'}")
    path = plot_inelastic(res, out / "inelastic.png", show=show)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":  # pragma: no cover - the command line of the study
    ap = argparse.ArgumentParser(description="The settled tracking error on inelastic boxes, with and without "
                                             "the compensation of the restitution losses.")
    ap.add_argument("--out", default="out/inelastic", help="output folder (inelastic.csv, inelastic.png)")
    main(ap.parse_args().out)
