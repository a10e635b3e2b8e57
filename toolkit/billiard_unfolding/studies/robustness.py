"""Robustness to measurement noise: the copy-index estimator's errors, their bound, the report.

* :func:`copy_index_error` - the controller's copy index minus the ball's, per sample;
* :func:`replay_estimator` - the estimator (:func:`billiard_unfolding.sampled.copy_estimate_function`)
  re-run in Python on a recorded run, with its prediction and the prediction's standard
  deviation ``sigma_k`` at every sample;
* :func:`wrong_pick_bound` - the expected number of wrong picks the estimator's exactness
  condition allows, from ``sigma_k`` and the ball's true distance to the edges;
* :func:`robustness_summary` - the settled tracking error per noise level, saturation and
  controller (the table ``billiard-unfolding compare`` prints for a spec that varies the noise);
* :func:`copy_error_runs` - one noisy run with the rule before the filter and with the filter.

The exactness condition (see :func:`~billiard_unfolding.sampled.copy_estimate_function`):
with noise, the pick at sample ``k`` is, in effect, the copy of the filter's prediction ``pred_k``
(kept when it lies less than ``kappa sigma_k`` beyond an edge line of the current copy,
``kappa`` = :func:`pick_kappa`), so it is right whenever the prediction error
``|pred_k - q_inf(t_k)|`` is smaller than the ball's distance ``d_k`` to the nearest edge
line minus ``kappa sigma_k`` (and ``|dq_j| h < L_j``: at most one crossing per period).  For
a Gaussian prediction error of standard deviation ``sigma_k`` the probability of a wrong pick
is at most ``Phi(kappa - d_k / sigma_k)``, whose sum over the samples is
:func:`wrong_pick_bound`; for a ball spread over the table it is about
``(sqrt(2 / pi) + kappa) sigma / L`` per sample and axis.
"""

from __future__ import annotations

import math

import numpy as np

from .. import sampled as S
from ..result import SimulationResult
from ..scenario import Scenario

__all__ = ["copy_error_runs", "copy_index_error", "pick_kappa", "replay_estimator", "robustness_summary",
           "wrong_pick_bound"]


def true_copy(result: SimulationResult, scenario: Scenario) -> np.ndarray:
    """The ball's copy index per sample and axis, ``floor(q_inf / L)`` (``(n, 2)`` integers)."""
    return np.floor(result.q_inf / scenario.table.lengths).astype(int)


def copy_index_error(result: SimulationResult, scenario: Scenario) -> np.ndarray:
    """The controller's copy index minus the ball's, per sample and axis, relative to the start (``(n, 2)``).

    The mirror controller counts its copies from ``(0, 0)``, the ball from ``copy0``: the
    offset at the first sample is taken off (it is 0 for the unfolding controller).
    """
    err = np.asarray(result.info["copy_controller"], dtype=float).astype(int) - true_copy(result, scenario)
    return err - err[0]


def replay_estimator(result: SimulationResult, scenario: Scenario, noise_std: float,
                     restitution: float | None = None) -> dict[str, np.ndarray]:
    """Re-run the copy-index estimator (its filter rule, ``p[estimator] = 0``) in Python on a recorded noisy run.

    The inputs are what the controller saw and did (``info["q_meas"]``, ``u``, the first
    ``vhat``); returns ``copy`` (must equal ``info["copy_controller"]``: the compiled C and
    the CasADi Function are the same rule), ``pred`` (the filter's prediction of ``q_inf``),
    ``sigma`` (its standard deviation) and ``noise`` (the noise std the filter uses after the
    sample: ``noise_std``, or more if the residuals say so), each ``(n, 2)``.  The unfolding and mirror
    controllers store the unfolded force ``sigma(c) u`` for the estimator, so both replay.
    ``noise_std`` and ``restitution`` (``None``: the scenario's) are what the controller was told.
    """
    f = S.copy_estimate_function()
    e = scenario.restitution if restitution is None else restitution
    L = scenario.table.lengths
    qm = result.info["q_meas"]
    h = result.info["h"]
    n = len(result.t)
    copy = np.zeros((n, 2))
    pred = np.full((n, 2), np.nan)
    sigma = np.full((n, 2), np.nan)
    noise = np.full((n, 2), np.nan)
    c0 = np.asarray(result.info["copy_controller"][0], dtype=float)
    for j in range(2):
        c = c0[j]
        kq = kv = p11 = p12 = p22 = kr = 0.0
        acc = 0.0
        for k in range(n):
            dt = 0.0 if k == 0 else h
            out = f(qm[k, j], c, 0.0, 0.0, acc, 0.0, dt, 0.0 if k < 2 else h, min(k, 2),
                    result.vhat[0, j], noise_std, L[j], e, kq, kv, p11, p12, p22, kr, 0.0)
            c, _, pr, kq, kv, p11, p12, p22, kr, sd, _ = (float(v) for v in out)
            copy[k, j] = c
            noise[k, j] = math.sqrt(max(noise_std * noise_std, kr))
            if k > 0:
                pred[k, j], sigma[k, j] = pr, sd
            acc = (1 - 2 * (c % 2)) * result.u[k, j]
    return {"copy": copy, "pred": pred, "sigma": sigma, "noise": noise}


def wrong_pick_bound(result: SimulationResult, scenario: Scenario, sigma: np.ndarray) -> float:
    """Upper bound on the expected number of wrong picks: ``sum_k Phi(kappa - d_k / sigma_k)`` over samples and axes.

    ``d_k`` is the ball's true distance (unfolded) to the nearest edge line, ``sigma`` the
    prediction's standard deviation (:func:`replay_estimator`); the first sample (which keeps
    the copy) is left out.
    """
    from scipy.stats import norm

    L = scenario.table.lengths
    q = result.q_inf
    d = np.abs(q - np.round(q / L) * L)
    kappa = pick_kappa()
    with np.errstate(divide="ignore", invalid="ignore"):
        p = norm.cdf(kappa - d[1:] / sigma[1:])
    return float(np.nansum(p))


def pick_kappa() -> float:
    """How many prediction standard deviations beyond an edge line the pick needs to leave a copy.

    The two-sided update (``ESTIMATOR["two_sided"]``) leaves the copy when the other side
    has posterior mass ``ESTIMATOR["switch"]``, about ``Phi^-1(switch)`` standard deviations
    beyond the line; the one-sided rule needs ``ESTIMATOR["hysteresis"]``.
    """
    from scipy.stats import norm

    if S.ESTIMATOR["two_sided"]:
        return float(norm.ppf(S.ESTIMATOR["switch"]))
    return float(S.ESTIMATOR["hysteresis"])


def robustness_summary(table):
    """Per noise level, saturation and controller: runs, the settled error's median and 95th percentile.

    ``tail_median`` is the median over the runs of each run's median ``|q - y|`` over the
    last :data:`~billiard_unfolding.studies.metrics.TAIL` seconds; ``tail_p95`` the 95th
    percentile over the runs of each run's 95th percentile (NaN for a run that failed
    counts as infinite).  ``noise_frac`` is the noise over the table's shorter side
    (median over the runs).  ``table`` is a sweep table; returns a DataFrame.
    """
    import pandas as pd

    t = table.copy()
    t["noise_frac"] = t["noise_std"] / np.minimum(t["L1"], t["L2"])
    rows = []
    for (noise, sat, ctl), g in t.groupby(["noise_std", "saturation", "controller"], sort=True):
        med = np.nan_to_num(g["tail_median"].to_numpy(float), nan=np.inf)
        p95 = np.nan_to_num(g["tail_p95"].to_numpy(float), nan=np.inf)
        rows.append({"noise_std": noise, "noise_frac": float(np.median(g["noise_frac"])), "saturation": sat,
                     "controller": ctl, "runs": len(g),
                     "tail_median": float(np.quantile(med, 0.5, method="inverted_cdf")),
                     "tail_p95": float(np.quantile(p95, 0.95, method="inverted_cdf"))})
    return pd.DataFrame(rows)


def copy_error_runs(scenario: Scenario, noise_std: float, h: float = 0.01, seed=1,
                    controller: str = "unfolding") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """One noisy run per estimator (same noise): ``{estimator: (t, copy_index_error)}``."""
    from .sampled import simulate_sampled_batch

    out = {}
    for est in S.ESTIMATORS:
        r = simulate_sampled_batch([scenario], controller, h, noise_std, seeds=[seed], estimator=est,
                                   errors="keep")[0]
        out[est] = (r.t, copy_index_error(r, scenario))
    return out
