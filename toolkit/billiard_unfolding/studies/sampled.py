"""Sampled-data closed loop: zero-order hold on u, noisy position samples, saturation, e <= 1.

The controller runs at the sampling instants ``t_k = k h``.  It receives only the ball
position in the table, ``q(t_k) + n_k`` (``n_k`` Gaussian, standard deviation
``noise_std`` per component), and returns a force that is saturated component-wise,
``|u_j| <= saturation``, and held constant on ``[t_k, t_k + h)``.

Both halves of the loop are the CasADi Functions of :mod:`billiard_unfolding.sampled`
(the controller steps and the plant's zero-order-hold step: impacts at the roots of
quadratics, restitution, corners, resting contact), run as compiled C by
:mod:`billiard_unfolding.native`: the same code the FMUs evaluate, so
:func:`billiard_unfolding.cosim.cosimulate` and :func:`simulate_sampled` agree to
rounding.  :func:`simulate_sampled_batch` advances many scenarios in one call.
"""

from __future__ import annotations

import math

import numpy as np

from .. import sampled as S
from .._limits import check_fold_range, check_memory
from .._validate import nonnegative, positive, positive_or_inf
from ..native import REC, run_sampled
from ..reference import FreeBallReference
from ..result import Impact, SimulationResult
from ..scenario import Scenario
from ..tables import Table

__all__ = ["check_sampled", "sampled_metrics_batch", "simulate_sampled", "simulate_sampled_batch"]

_EDGES = ("R", "T", "L", "B")


def check_sampled(scenario: Scenario, controller: str, h: float, noise_std: float, saturation: float,
                  rest_velocity: float, observer: str) -> tuple[float, float, float]:
    """Validate the options of a sampled run; return ``(h, saturation, rest_velocity)``."""
    if not isinstance(scenario.table, Table):
        raise ValueError(f"the sampled-data controllers and their zero-order-hold plant run on the rectangle "
                         f"only (the FMUs' C code is written for its two axes); {scenario.table!r} runs in "
                         "continuous time: billiard_unfolding.simulate")
    if controller not in S.CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(S.CONTROLLERS)}, got {controller!r}")
    if observer not in S.OBSERVERS:
        raise ValueError(f"observer must be one of {S.OBSERVERS}, got {observer!r}")
    h = positive("sampling period h", h)
    nonnegative("noise_std", noise_std)
    if noise_std > max(scenario.table.lengths):
        raise ValueError(f"noise_std = {noise_std!r} exceeds the table's longer side {max(scenario.table.lengths):g}: "
                         "samples that noisy say nothing about the position "
                         f"(valid: 0 <= noise_std <= {max(scenario.table.lengths):g})")
    sat = positive_or_inf("saturation", saturation)
    rest_v = positive("rest_velocity", rest_velocity)
    ref = scenario.reference
    if not isinstance(ref, FreeBallReference):
        raise ValueError(f"the sampled-data simulation needs a FreeBallReference as scenario.reference, got "
                         f"{type(ref).__name__} (co-simulation takes other references: cosimulate)")
    if h > scenario.horizon:
        raise ValueError(f"sampling period h = {h} must not exceed the horizon T = {scenario.horizon}")
    n = max(1, round(scenario.horizon / h))
    check_memory(f"sampling period h = {h:g} over the horizon T = {scenario.horizon:g} ({n} samples)", n, "sample",
                 "a longer sampling period h or a shorter horizon T")
    check_fold_range(scenario)
    L = scenario.table.lengths
    for j in (0, 1):
        if abs(ref.velocity[j]) * h >= L[j]:
            raise ValueError(f"sampling period h = {h} too long for the reference: |vy{j + 1}| h must be < "
                             f"L{j + 1} = {L[j]} (valid: h < {L[j] / abs(ref.velocity[j]):.6g})")
    return h, sat, rest_v


def _inputs(scenarios, controller, h, noise_std, saturation, seeds, rest_velocity, observer, estimator="filter",
            assumed=None, assumed_e=None):
    n = max(1, round(scenarios[0].horizon / h))
    ns = len(scenarios)
    cpar = np.empty((ns, S.NP))
    cx0 = np.empty((ns, S.NX))
    plant0 = np.zeros((ns, 8))
    ppar = np.empty((ns, 4))
    noise = np.zeros((ns, n + 1, 2))
    for i, sc in enumerate(scenarios):
        cpar[i] = S.parameters(sc, saturation, observer, noise_std[i] if assumed is None else assumed[i],
                               estimator=estimator, restitution=assumed_e)
        cx0[i] = S.initial_state(sc, controller)
        plant0[i, 0:2], plant0[i, 2:4], plant0[i, 6:8] = sc.q0, sc.dq0, sc.copy0
        ppar[i] = (*sc.table.lengths, sc.restitution, rest_velocity)
        if noise_std[i] > 0.0:
            noise[i] = np.random.default_rng(seeds[i]).normal(0.0, noise_std[i], size=(n + 1, 2))
    return n, cpar, cx0, plant0, ppar, noise


def _result(sc: Scenario, controller, h, observer, t, rec, events, noise, error) -> SimulationResult:
    table = sc.table
    q, dq = rec[:, 0:2], rec[:, 2:4]
    copies = rec[:, 4:6]
    odd = (np.nan_to_num(copies) % 2) == 1
    Ls = table.lengths
    q_inf = np.where(odd, (copies + 1) * Ls - q, copies * Ls + q)
    dq_inf = np.where(odd, -dq, dq)
    ref = sc.reference
    y_inf = ref.y_inf(t)
    impacts = tuple(Impact(float(e[0]), _EDGES[int(e[1])], (float(e[2]), float(e[3])), (float(e[4]), float(e[5])))
                    for e in events)
    info = {"h": h, "observer": observer, "q_meas": q + noise, "impact_count": len(impacts),
            "restitution": float(sc.restitution),
            "q_inf_controller": rec[:, 14:16].copy(), "copy_controller": rec[:, 16:18].copy()}
    if error:
        info["error"] = error
    return SimulationResult(
        t=t, q=q, dq=dq, q_inf=q_inf, dq_inf=dq_inf, y=table.fold(y_inf), y_inf=y_inf, dy_inf=ref.dy_inf(t),
        u=rec[:, 8:10], qhat=rec[:, 10:12], vhat=rec[:, 12:14], impacts=impacts,
        contact=np.nan_to_num(rec[:, 6:8]).astype(int), method=f"sampled-{controller}", info=info, table=table,
    )


def _batch(scenarios, controller, h, noise_std, saturation, seeds, rest_velocity, observer, light=False,
           estimator="filter", assumed_noise_std=None, assumed_restitution=None):
    scenarios = list(scenarios)
    ns = len(scenarios)
    noise_std = list(noise_std) if np.ndim(noise_std) else [noise_std] * ns
    seeds = list(seeds) if isinstance(seeds, (list, tuple, np.ndarray)) else [seeds] * ns
    if len(noise_std) != ns or len(seeds) != ns:
        raise ValueError("noise_std and seeds must be one value or one per scenario")
    assumed = None
    if assumed_noise_std is not None:
        assumed = list(assumed_noise_std) if np.ndim(assumed_noise_std) else [assumed_noise_std] * ns
        if len(assumed) != ns:
            raise ValueError("assumed_noise_std must be None, one value or one per scenario")
        assumed = [nonnegative("assumed_noise_std", a) for a in assumed]
    for sc, sd in zip(scenarios, noise_std, strict=True):
        h, saturation, rest_velocity = check_sampled(sc, controller, h, sd, saturation, rest_velocity, observer)
    n = max(1, round(scenarios[0].horizon / h))
    if not light:  # the full record of every scenario (a sweep's light record keeps far less)
        check_memory(f"{ns} scenarios x {n} samples (h = {h:g})", ns * n, "sample", "fewer scenarios per batch")
    if any(max(1, round(sc.horizon / h)) != n for sc in scenarios):
        raise ValueError("the scenarios of a batch must have horizons of the same number of sampling periods")
    n, cpar, cx0, plant0, ppar, noise = _inputs(scenarios, controller, h, noise_std, saturation, seeds,
                                                 rest_velocity, observer, estimator, assumed, assumed_restitution)
    return scenarios, h, run_sampled(controller, h, n, cpar, cx0, plant0, ppar, noise, light=light), noise


def simulate_sampled_batch(scenarios, controller: str = "unfolding", h: float = 0.01, noise_std=0.0,
                           saturation: float = math.inf, seeds=None, rest_velocity: float = 1e-6,
                           observer: str = "discrete", errors: str = "raise",
                           estimator: str = "filter", assumed_noise_std=None,
                           assumed_restitution: float | None = None) -> list[SimulationResult]:
    """:func:`simulate_sampled` of many scenarios at once (one compiled call).

    All scenarios share ``controller``, ``h``, ``saturation``, ``observer`` and the number of
    samples (their horizons must round to the same number of periods); ``noise_std`` and
    ``seeds`` may be one value or one per scenario.  ``errors="raise"`` raises on the first
    scenario that failed; ``"keep"`` returns its result (NaN after the failure) with the
    reason in ``info["error"]``.  ``estimator`` is the copy-index estimator for noisy
    samples (:data:`billiard_unfolding.sampled.ESTIMATORS`; the default ``"filter"``, or
    ``"two-sample"``, the rule before it, for comparison).  ``assumed_noise_std`` is the noise
    level the controller's estimator is told (its ``noise_std`` parameter, as an FMU user sets
    it), when it differs from the samples' true ``noise_std`` (``None``: the true one; one value
    or one per scenario; 0 makes the estimator use the rule without noise).
    ``assumed_restitution`` likewise is the restitution the estimator's filter is told (``None``:
    each scenario's, which the plant uses; in (0, 1]).
    """
    if estimator not in S.ESTIMATORS:
        raise ValueError(f"estimator must be one of {S.ESTIMATORS}, got {estimator!r}")
    if errors not in ("raise", "keep"):
        raise ValueError(f"errors must be 'raise' or 'keep', got {errors!r}")
    if not list(scenarios):
        return []
    for sc in scenarios:
        if isinstance(sc, Scenario) and sc.compensation != "none" and controller != "unfolding":
            raise ValueError(f"compensation {sc.compensation!r} is the unfolding controller's; controller "
                             f"{controller!r} runs without it (compensation='none')")
    scenarios, h, out, noise = _batch(scenarios, controller, h, noise_std, saturation, seeds, rest_velocity,
                                      observer, estimator=estimator, assumed_noise_std=assumed_noise_std,
                                      assumed_restitution=assumed_restitution)
    results = []
    for i, sc in enumerate(scenarios):
        err = out.error(i)
        if err and errors == "raise":
            raise RuntimeError(f"sampled simulation of scenario {i} stopped: {err}")
        r = _result(sc, controller, h, observer, out.t, out.rec[i], out.events[i], noise[i], err)
        if controller == "unfolding" and sc.compensation != "none":
            # the e the compensation uses at each sample: the one it is told (known), or its estimate
            r.info.update(compensation=sc.compensation, restitution_estimate=out.rec[i, :, REC["e_hat"]].copy())
        results.append(r)
    return results


def sampled_metrics_batch(scenarios, controller: str = "unfolding", h: float = 0.01, noise_std=0.0,
                          saturation: float = math.inf, seeds=None, rest_velocity: float = 1e-6,
                          observer: str = "discrete", tol: float = 1e-3) -> list[dict | str]:
    """The sweep metrics of :func:`simulate_sampled_batch`'s runs without building the results.

    One entry per scenario: the dict of :func:`~billiard_unfolding.studies.metrics.metrics`
    (the same numbers as on the :class:`SimulationResult`), or the reason it stopped.
    """
    from .metrics import convergence_time, tail_error

    if not list(scenarios):
        return []
    scenarios, h, out, _ = _batch(scenarios, controller, h, noise_std, saturation, seeds, rest_velocity, observer,
                                  light=True)
    # |q - y| in P for the whole batch at once: the elementwise operations of
    # FreeBallReference.y_inf, Table.fold and SimulationResult.tracking_error, broadcast
    t = out.t[None, :, None]
    start = np.array([sc.reference.start for sc in scenarios])[:, None, :]
    vel = np.array([sc.reference.velocity for sc in scenarios])[:, None, :]
    L = np.array([sc.table.lengths for sc in scenarios])[:, None, :]
    y = L - np.abs(np.mod(start + vel * t, 2.0 * L) - L)
    errors = np.linalg.norm(out.rec[:, :, 0:2] - y, axis=-1)
    res: list[dict | str] = []
    for i, _ in enumerate(scenarios):
        err = out.error(i)
        if err:
            res.append(err)
            continue
        e = errors[i]
        tc = convergence_time(out.t, e, tol)
        tm, tp = tail_error(out.t, e)
        res.append({"converged": bool(not math.isnan(tc)), "t_conv": tc, "final_error": float(e[-1]),
                    "peak_u": float(np.max(np.abs(out.rec[i, :, 2:4]))), "impacts": len(out.events[i]),
                    "tail_median": tm, "tail_p95": tp})
    return res


def simulate_sampled(scenario: Scenario, controller: str = "unfolding", h: float = 0.01,
                     noise_std: float = 0.0, saturation: float = math.inf, seed=None,
                     rest_velocity: float = 1e-6, observer: str = "discrete",
                     assumed_noise_std: float | None = None) -> SimulationResult:
    """Closed loop with a sampled-data controller (ZOH on u, position samples only).

    Parameters
    ----------
    scenario : Scenario
        Needs a :class:`~billiard_unfolding.FreeBallReference`; ``scenario.restitution``
        is used.  ``horizon`` is rounded to a whole number of sampling periods.
    controller : ``"unfolding"`` (controller (4)), ``"naive"`` or ``"mirror"``
        (see :mod:`billiard_unfolding.sampled`).
    h : sampling period (> 0, with ``|vy_j| h < L_j``).
    noise_std : standard deviation of the Gaussian noise on each position sample (>= 0).
    saturation : bound on each force component ``|u_j|`` (> 0, ``inf`` for none).
    seed : seed of the noise generator (anything :func:`numpy.random.default_rng` takes).
    rest_velocity : rebound speed under which an impact becomes resting contact.
    observer : ``"discrete"`` (pole-matched, default) or ``"hold"``
        (:func:`~billiard_unfolding.sampled.observer_step_matrices`).
    assumed_noise_std : the noise level the controller's estimator is told, if not
        ``noise_std`` (see :func:`simulate_sampled_batch`).

    Returns
    -------
    SimulationResult
        On the sampling grid; ``u`` is the applied (saturated) force held from each
        sample; ``qhat, vhat`` the controller's observer at each sample, before it is
        updated (unfolded for ``"unfolding"``, in P otherwise); ``method`` is
        ``"sampled-<controller>"``; ``info`` holds ``h``, ``q_meas`` (the samples the
        controller saw), ``impact_count``, and the controller's ``q_inf_controller`` and
        ``copy_controller`` (its copy-index estimate).

    Examples
    --------
    >>> from billiard_unfolding import paper_example
    >>> r = simulate_sampled(paper_example(horizon=40.0), h=0.01)
    >>> bool(r.tracking_error[-1] < 1e-3), r.impacts[0].edge
    (True, 'B')
    """
    return simulate_sampled_batch([scenario], controller, h, noise_std, saturation, [seed], rest_velocity,
                                  observer, assumed_noise_std=assumed_noise_std)[0]
