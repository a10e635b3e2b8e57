"""The copy-index estimator: the unfolded position ``q_inf`` rebuilt from a sample ``q`` in P.

:func:`copy_estimate_function` is the rule's one place, for one axis; the controllers call it
per axis at every sample.  It is composed of small steps, each building one CasADi piece.
The first sample (``samples = 0``) keeps the copy.

Without noise: the two-sample rule
----------------------------------
With ``noise_std = 0`` the prediction of the unfolded position at this sample is
``pred = qinf_prev + v dt + acc_prev dt^2 / 2`` with ``v`` the velocity at the last sample
from the last two rebuilt samples under the force held between them,
``(qinf_prev - qinf_pp) / dtp + acc_pp dtp / 2`` (exact for the zero-order-hold plant with
``e = 1``, whose unfolding is C^1 through impacts), or the observer's ``vhat`` while fewer
than two samples are known; the copy is the one among ``c - 1, c, c + 1`` whose unfolding
of ``q`` is nearest to ``pred`` (ties keep ``c``).  Exact when at every sample the ball
crossed at most one edge per axis (``|dq_j| h < L_j``) and the prediction lies in the ball's
true copy (:func:`_two_sample_rule`).  The filter's outputs are computed but not used.

With noise: a Kalman filter of the unfolded motion
--------------------------------------------------
With ``noise_std > 0`` (and ``rule = 0``) that rule random-walks: a difference of two noisy
samples amplifies the noise by ``sqrt(2) / dt``, and a wrong pick anchors the next
prediction (``rule = 1`` keeps it, with the observer's ``vhat`` as velocity, for
comparison).  Instead the estimator runs its own Kalman filter of the unfolded motion,
state ``(kq, kv)`` after the last sample with covariance ``kp`` (stored at the end of the
controller's state): the sampled double integrator under the force held in P, whose
unfolded acceleration ``sigma(q_inf) u`` flips where the motion crosses an edge line (the
crossing time is the root of a quadratic) and whose speed there is scaled by the
restitution ``e`` it is told (``p[restitution]``, the scenario's in the studies: with
``e = 0.95`` and the filter assuming ``e = 1`` the noisy loop tracks worse, settled error up
to 0.31 against 0.053 without noise, and up to 1.3 if it kept coasting,
``bench/bench_noise.py --misspecified`` and ``--no-trust``), with a small white
acceleration (``ESTIMATOR["accel_std"] |u| + ESTIMATOR["accel_floor"]``) for what the model
misses (:func:`_process_noise`).

*Prediction.*  Away from the edge lines the map is linear and the covariance is propagated
through its Jacobian (:func:`_linearised_prior`, an EKF).  Near an edge line the mean and
covariance are predicted by the unscented transform (five sigma points of ``(kq, kv)``
through the crossing map, ``ESTIMATOR["unscented"]``, :func:`_unscented_prior`): the
crossing time, hence the velocity change, depends on where in the prior the ball is, and
linearising at the mean put the whole coupling into the one step where the mean crosses,
which makes the filter overconfident on slow crossings (``bench/bench_noise.py --ekf``).
``ESTIMATOR["flip"]`` (0 by default) adds the variance of the acceleration's sign instead,
``4 u^2 pw (1 - pw)`` with ``pw`` the filter's mass beyond the nearest edge line: what kept
the EKF in its frame, at the price of its memory.

*Noise level.*  The sample is weighed with variance ``r = max(noise_std^2, kr)``: ``kr``
(input ``kr``, output ``kr_next``) is the running mean, over about
``ESTIMATOR["noise_memory"]`` samples, of the squared residual in P, ``(q - fold(pred))^2``
(clipped at the gate), minus the prediction's variance; ``noise_std`` is a floor
(:func:`_residual_level`).  A user who tells the estimator too small a noise (a sensor
noisier than its data sheet) thus gets the residuals' level instead: told half of it and
keeping it, the filter lets the copy index go wrong for good in 2 of 4 seeds of the paper's
example (``bench/bench_noise.py --misspecified --no-adapt``; none of 4 with the residuals'
level).  Too large a level costs nothing measurable.

*Settled* (``pred_std^2 <= noise_std^2 / ESTIMATOR["settle"]``), the update is two-sided
(``ESTIMATOR["two_sided"]``, :func:`_two_sided_update`): a sample in P is the fold of the
unfolded position, so its likelihood is the same for the ball at distance ``delta`` before
the edge line ``E`` nearest to the prediction as for the ball ``delta`` beyond it.  The
posterior is the prior times the likelihood of the sample unfolded into the prediction's
copy ``cp`` on that side of ``E`` and times the likelihood of its reflection ``2E - z``
beyond it: two truncated Gaussians, whose masses ``w1, w2`` and moments are closed-form
(``log Phi`` and the inverse Mills ratio, series in the far tail), merged into one Gaussian
by their first two moments.  The copy is kept unless the other side's mass is at least
``ESTIMATOR["switch"]``, and the sample is unfolded into it (:func:`_settled_copy`).  A
one-sided update (the sample unfolded into the copy picked, as if that side were known)
pulls the filter the wrong way whenever the pick is wrong, and builds a velocity bias at
slow crossings under a force, which then leaves the estimate in the mirrored frame.

*Unsettled*, the copy is the copy of the prediction ``pred``, kept while ``pred`` lies less
than ``ESTIMATOR["hysteresis"]`` prediction standard deviations ``pred_std`` beyond an edge
of the current copy, and within one of it (:func:`_unsettled_copy`); the sample is folded
into ``[0, L]`` and unfolded into that copy (with the hysteresis this keeps the known
initial copy when the ball starts on an edge line) and the update is one-sided
(:func:`_kalman_gain`).  Innovations are clipped at ``ESTIMATOR["gate"]`` standard
deviations.  The first sample initialises the filter at ``(unfold(fold(q), c), vhat)`` with
covariance ``diag(noise_std^2, L^2)`` (:func:`_filter_update`).

*Coasting* (output ``coast``, :func:`_coasting`, :func:`coast_through`): once settled, when
the filter gives the ball a probability of at least ``ESTIMATOR["coast"]`` of being beyond
the nearest edge line now or at the next sample, and knows the crossing time to
``ESTIMATOR["coast_window"]`` periods, and the noise level it uses is at most
``ESTIMATOR["coast_trust"]`` times ``noise_std`` (larger residuals mean a wrong model or
noise_std, and a filter made confident by coasting would then diverge), the controller
applies no force along the axis over the next period.  A force held in P flips its
unfolded sign at the crossing, so the velocity after it depends on the crossing time, known
only to ``pred_std / |v|``; that coupling turns position uncertainty into velocity
uncertainty at every crossing, and the small noise-driven force kept ``pred_std`` at 1.8e-3
on the short side of the paper's example (``--no-coast``).  With no force the unfolded
motion is the same on both sides of the line, the prediction is exact, and the filter's
memory carries across crossings: ``pred_std`` keeps falling like ``2 noise_std / sqrt(k)``
(6.4e-4 and 6.5e-4 on the two sides at 200-300 s, ``bench/bench_noise.py``), which cuts the
wrong picks, whose count per crossing is about ``0.8 pred_std / (|v| h)``.  A coasted period
is a few samples per crossing once settled (the ball moves freely for ``~6 pred_std /
|v|``); the window keeps a ball that hovers at a line under control.

*Exactness.*  The pick is exact while the prediction error is below the ball's distance to
the nearest edge line (minus ``pred_std Phi^-1(switch)``); the rate of wrong picks beyond
that condition is bounded in :mod:`billiard_unfolding.studies.robustness`.

Variants
--------
``controller_step`` (and the mirror controller) is a CasADi conditional over three variants
of the estimator (:data:`ESTIMATOR_MODES`), so that the generated code evaluates, per
sample, only the one it needs: ``"exact"``, the rule without noise alone (the filter's
outputs are its inputs), valid when ``noise_std = 0`` or ``rule = 1``; ``"far"``, without
the two-sided update and the sign variance, valid where :func:`far_from_edges` holds (there
both are below 1e-32); ``"full"``, the whole estimator.
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca

from .axis import _first_root, _fold, _parity_sign, _unfold

__all__ = ["ESTIMATOR", "ESTIMATOR_MODES", "FAR_SIGMAS", "coast_through", "copy_estimate_function",
           "far_from_edges"]

_EST_IN = ("q", "copy", "qinf_prev", "qinf_pp", "acc_prev", "acc_pp", "dt", "dtp", "samples", "vhat",
           "noise_std", "L", "e", "kq", "kv", "kp11", "kp12", "kp22", "kr", "rule")
_EST_OUT = ("copy_next", "qinf", "pred", "kq_next", "kv_next", "kp11_next", "kp12_next", "kp22_next", "kr_next",
            "pred_std", "coast")
#: Tuning of the noisy branch of the copy-index estimator (:mod:`billiard_unfolding.sampled.estimator`).
#: Read when the Functions are built: change it before the first call of :func:`copy_estimate_function`.
ESTIMATOR = {
    "accel_std": 1e-6,  # white acceleration the filter allows for (model error), per unit force
    "accel_floor": 1e-6,  # and without force
    "gate": 5.0,  # innovations are clipped at gate * sqrt(S)
    "hysteresis": 1.0,  # one-sided rule / unsettled: a copy change needs the prediction this many std beyond
    "switch": 0.5,  # settled: leave the current copy when the other side of the edge has this posterior mass
    "two_sided": 1.0,  # the two-sided measurement update (0: one-sided, the first filter's rule)
    "unscented": 1.0,  # near an edge line, predict by the unscented transform (0: linearised, EKF)
    "flip": 0.0,  # weight of the variance of the acceleration's sign near an edge line (what the EKF needs)
    "settle": 4.0,  # samples are folded into P while the prediction's variance exceeds noise^2 / settle
    # coast through a crossing: no force along the axis over the next period while the filter gives
    # the ball at least this probability of being beyond the nearest edge line now or then (0: never)
    "coast": 1e-3,
    "coast_window": 30.0,  # ... and only while it knows the crossing time to this many periods
    # ... and only while the noise std the filter uses (raised from its residuals) is at most this
    # many noise_std: larger residuals mean a noisier sensor or a wrong model (restitution), and a
    # filter made confident by coasting then diverges (the controller FMU warns at the same level)
    "coast_trust": 3.0,
    # the noise variance the filter uses is max(noise_std^2, kr), kr the running mean (over about
    # this many samples) of the squared residual in P minus the prediction's variance
    "noise_memory": 500.0,
}
#: Variants of the estimator (:func:`copy_estimate_function`); ``controller_step`` chooses one per sample.
ESTIMATOR_MODES = ("full", "far", "exact")
#: "far from the edges": both the filter's last estimate and its prediction lie more than this
#: many of their standard deviations from every edge line (the neglected masses are below 1e-32)
FAR_SIGMAS = 12.0


# --------------------------------------------------------------------- without noise
def _two_sample_rule(q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L):
    """The rule without noise: ``(copy, pred)``, the copy among ``c - 1, c, c + 1`` nearest to ``pred``.

    ``pred`` is the last rebuilt sample ``qp`` moved on over ``dt`` with the velocity from the
    last two rebuilt samples (the observer's ``vh`` while fewer than two are known, or with
    noise) under the force held since; ties keep ``c``.
    """
    v_fd = (qp - qpp) / ca.if_else(dtp > 0, dtp, 1) + 0.5 * app * dtp
    v = ca.if_else(ca.logic_and(ca.logic_and(n >= 2, dtp > 0), sn0 == 0), v_fd, vh)
    pred0 = qp + v * dt + 0.5 * ap * dt * dt
    d0 = ca.fabs(_unfold(q, c, L) - pred0)
    dm = ca.fabs(_unfold(q, c - 1, L) - pred0)
    dp = ca.fabs(_unfold(q, c + 1, L) - pred0)
    best0 = ca.if_else(dm < d0, c - 1, c)
    best0 = ca.if_else(dp < ca.fmin(dm, d0), c + 1, best0)
    return best0, pred0


# ------------------------------------------------------------------- the prediction
def _filter_predict(kq, kv, u, dt, L, e):
    """The ball's unfolded motion over ``dt`` from ``(kq, kv)`` under the force ``u`` held in P.

    In P_inf the acceleration is ``sigma(q_inf) u``: it flips where the motion crosses an
    edge line, at the first root of the quadratic, and the velocity there is scaled by the
    restitution ``e`` (the impact in P: the normal velocity reverses, ``e`` times as fast).
    """
    c0 = ca.floor(kq / L)
    a0 = _parity_sign(c0) * u
    qf = kq + kv * dt + 0.5 * a0 * dt * dt
    vf = kv + a0 * dt
    lo, hi = c0 * L, (c0 + 1) * L
    E = ca.if_else(qf < lo, lo, hi)
    tau = _first_root(0.5 * a0, kv, kq - E)
    cross = ca.logic_and(ca.logic_or(qf < lo, qf >= hi), tau <= dt)
    tau = ca.if_else(cross, tau, 0)
    vt = e * (kv + a0 * tau)
    rest = dt - tau
    qx = E + vt * rest - 0.5 * a0 * rest * rest
    vx = vt - a0 * rest
    return ca.if_else(cross, qx, qf), ca.if_else(cross, vx, vf)


def _white_acceleration(u):
    """Variance of the white acceleration the filter allows for under the force ``u`` (model error)."""
    sa = ESTIMATOR["accel_std"] * ca.fabs(u) + ESTIMATOR["accel_floor"]
    return sa * sa


def _edge_distance(y, L):
    """Distance of the unfolded ``y`` to the nearest edge line (a multiple of ``L``)."""
    return ca.fabs(y - L * ca.floor(y / L + 0.5))


def _process_noise(u, kq, p11, L, near):
    """Variance ``qa`` of the acceleration the prediction adds: the white acceleration, and with
    ``near`` the weighted variance of the acceleration's sign (``ESTIMATOR["flip"]``)."""
    qa = _white_acceleration(u)
    if near:
        # near an edge line the sign of the unfolded acceleration is uncertain: with probability
        # pw the ball is on the other side of it than the filter's mean, so the acceleration is
        # +-u with variance 4 u^2 pw (1 - pw)
        pw = 0.5 * (1 - ca.erf(_edge_distance(kq, L) / ca.sqrt(2 * ca.fmax(p11, 1e-300))))
        qa = qa + ESTIMATOR["flip"] * 4 * u * u * pw * (1 - pw)
    return qa


def _linearised_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e):
    """The prediction away from the edge lines: mean through the crossing map, covariance
    ``F P F^T + Q`` with ``F`` its Jacobian at the mean (exact where the map is linear; near
    the edges too with ``ESTIMATOR["unscented"] = 0``, the EKF)."""
    qpr, vpr = _filter_predict(kq, kv, u, dt, L, e)
    F = ca.jacobian(ca.vertcat(qpr, vpr), ca.vertcat(kq, kv))  # linearised (the crossing time moves)
    f11, f12, f21, f22 = F[0, 0], F[0, 1], F[1, 0], F[1, 1]
    m11 = f11 * (f11 * p11 + f12 * p12) + f12 * (f11 * p12 + f12 * p22) + qa * dt ** 4 / 4
    m12 = f21 * (f11 * p11 + f12 * p12) + f22 * (f11 * p12 + f12 * p22) + qa * dt ** 3 / 2
    m22 = f21 * (f21 * p11 + f22 * p12) + f22 * (f21 * p12 + f22 * p22) + qa * dt * dt
    return qpr, vpr, m11, m12, m22


def _unscented_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e):
    """The prediction through a crossing by the unscented transform: five sigma points of
    ``(kq, kv)`` (alpha 1, beta 2, kappa 0) through the crossing map, plus ``Q``."""
    l11 = ca.sqrt(ca.fmax(p11, 0))
    l21 = ca.if_else(l11 > 0, p12 / ca.fmax(l11, 1e-300), 0)
    l22 = ca.sqrt(ca.fmax(p22 - l21 * l21, 0))
    sq2 = math.sqrt(2)
    pts = [(kq, kv), (kq + sq2 * l11, kv + sq2 * l21), (kq, kv + sq2 * l22),
           (kq - sq2 * l11, kv - sq2 * l21), (kq, kv - sq2 * l22)]
    ys = [_filter_predict(a, b, u, dt, L, e) for a, b in pts]
    wm = [0.0, 0.25, 0.25, 0.25, 0.25]
    wc = [2.0, 0.25, 0.25, 0.25, 0.25]
    qm = sum(w * y[0] for w, y in zip(wm, ys, strict=True))
    vm = sum(w * y[1] for w, y in zip(wm, ys, strict=True))
    m11 = sum(w * (y[0] - qm) ** 2 for w, y in zip(wc, ys, strict=True)) + qa * dt ** 4 / 4
    m12 = sum(w * (y[0] - qm) * (y[1] - vm) for w, y in zip(wc, ys, strict=True)) + qa * dt ** 3 / 2
    m22 = sum(w * (y[1] - vm) ** 2 for w, y in zip(wc, ys, strict=True)) + qa * dt * dt
    return qm, vm, m11, m12, m22


def _filter_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e, unscented=False):
    """The filter's prediction over ``dt``: mean ``(qpr, vpr)`` and covariance ``(m11, m12, m22)``."""
    if unscented:
        return _unscented_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e)
    return _linearised_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e)


# ---------------------------------------------------------------------- the update
def _kalman_gain(m11, m12, m22, r):
    """The one-sided update of a position sample with variance ``r``: ``(S, gate, k1, k2, s11, s12, s22)``,
    the innovation's variance, its clip ``gate sqrt(S)``, the gain and the posterior covariance."""
    S_ = ca.fmax(m11 + r, 1e-300)
    g = ESTIMATOR["gate"] * ca.sqrt(S_)
    k1, k2 = m11 / S_, m12 / S_
    s11 = m11 - k1 * m11
    s12 = m12 - k1 * m12
    s22 = m22 - k2 * m12
    return S_, g, k1, k2, s11, s12, s22


def _tail_series(a):
    """``Phi(a) (-a) / phi(a)`` for ``a <= -5`` (the asymptotic series, relative error < 1e-4)."""
    b = 1 / (a * a)
    return 1 - b + 3 * b * b - 15 * b ** 3 + 105 * b ** 4


def _log_cdf(a):
    """``log Phi(a)`` of the standard normal, accurate in the far left tail (the series below -5)."""
    safe = ca.fmin(a, -5)  # keeps the unused branch finite
    tail = -0.5 * safe * safe - ca.log(-safe) - 0.5 * math.log(2 * math.pi) + ca.log(_tail_series(safe))
    return ca.if_else(a < -5, tail, ca.log(0.5 * (1 + ca.erf(ca.fmax(a, -5) / math.sqrt(2)))))


def _mills(a):
    """``phi(a) / Phi(a)`` of the standard normal (the series below -5)."""
    safe = ca.fmin(a, -5)
    tail = -safe / _tail_series(safe)
    d = ca.fmax(a, -5)
    direct = ca.exp(-0.5 * d * d) / math.sqrt(2 * math.pi) / (0.5 * (1 + ca.erf(d / math.sqrt(2))))
    return ca.if_else(a < -5, tail, direct)


def _two_sided_update(q, qpr, vpr, S_, g, k1, k2, s11, s12, s22, L):
    """The settled update, two-sided about the edge line ``E`` nearest to the prediction.

    Returns ``(cp, cn, w1, w2, mq, mv, pq, pqv, pv)``: the prediction's copy ``cp`` and the
    copy ``cn`` beyond ``E``, the posterior masses on either side, and the posterior mean and
    covariance merged from the two truncated Gaussians by their first two moments.
    """
    # the ball in the prediction's copy cp, sample z1, or beyond E in cn, sample z2 = 2E - z1:
    # the posterior is the prior times either side, each a truncated Gaussian, moment-matched
    cp = ca.floor(qpr / L)
    upper = qpr - cp * L > 0.5 * L  # E is the upper edge of cp
    E = ca.if_else(upper, (cp + 1) * L, cp * L)
    cn = ca.if_else(upper, cp + 1, cp - 1)
    sg = ca.if_else(upper, 1, -1)  # side cp: sg (E - q) > 0
    z1 = _unfold(q, cp, L)
    z2 = 2 * E - z1
    n1 = ca.fmin(ca.fmax(z1 - qpr, -g), g)
    n2 = ca.fmin(ca.fmax(z2 - qpr, -g), g)
    sd = ca.sqrt(ca.fmax(s11, 1e-300))
    beta = s12 / ca.fmax(s11, 1e-300)
    comps = []
    for nu_i, side in ((n1, sg), (n2, -sg)):
        mu = qpr + k1 * nu_i
        al = side * (E - mu) / sd  # standardised distance inside its side
        lam = _mills(al)
        lmass = -0.5 * nu_i * nu_i / S_ + _log_cdf(al)
        mq = mu - side * sd * lam  # the truncated mean (away from E, into its side)
        vq = s11 * ca.fmax(1 - al * lam - lam * lam, 0)
        mv = vpr + k2 * nu_i + beta * (mq - mu)
        comps.append((lmass, mq, vq, mv))
    (l1, mq1, vq1, mv1), (l2, mq2, vq2, mv2) = comps
    w2 = 1 / (1 + ca.exp(ca.fmin(l1 - l2, 700)))  # posterior mass beyond E
    w1 = 1 - w2
    mq_ = w1 * mq1 + w2 * mq2
    mv_ = w1 * mv1 + w2 * mv2
    pq = w1 * (vq1 + (mq1 - mq_) ** 2) + w2 * (vq2 + (mq2 - mq_) ** 2)
    pqv = w1 * (beta * vq1 + (mq1 - mq_) * (mv1 - mv_)) + w2 * (beta * vq2 + (mq2 - mq_) * (mv2 - mv_))
    rv = s22 - beta * beta * s11
    pv = w1 * (rv + beta * beta * vq1 + (mv1 - mv_) ** 2) + w2 * (rv + beta * beta * vq2 + (mv2 - mv_) ** 2)
    return cp, cn, w1, w2, mq_, mv_, pq, pqv, pv


# ---------------------------------------------------------------- the copy decision
def _unsettled_copy(qpr, m11, c, L):
    """The copy while the filter is unsettled: that of the prediction ``qpr``, one step at a time,
    leaving ``c`` only for a prediction ``ESTIMATOR["hysteresis"]`` std beyond its edges."""
    band = ESTIMATOR["hysteresis"] * ca.sqrt(m11)  # leave the copy c only this far beyond its edges
    return ca.if_else(qpr < c * L - band, c - 1, ca.if_else(qpr > (c + 1) * L + band, c + 1, c))


def _settled_copy(c, cp, cn, w1, w2):
    """The copy once settled: ``c`` is kept unless the other side of ``E`` has posterior mass at
    least ``ESTIMATOR["switch"]``; from a copy that is neither side, the side of larger mass."""
    pthr = ESTIMATOR["switch"]
    stay = ca.if_else(cp == c, w2 < pthr, ca.if_else(cn == c, w1 < pthr, w1 >= w2))  # keep c unless beaten
    return ca.if_else(stay, ca.if_else(cp == c, cp, ca.if_else(cn == c, cn, cp)),
                      ca.if_else(cp == c, cn, ca.if_else(cn == c, cp, cn)))


# ------------------------------------------------------------- the filter's new state
def _filter_update(first, two, z, qpr, vpr, g, k1, k2, s11, s12, s22, two_sided, qf, c, vh, r, L):
    """The filter's state after this sample ``(kq, kv, p11, p12, p22)``.

    At the first sample the filter starts at ``(unfold(qf, c), vh)`` with covariance
    ``diag(r, L^2)``; then it is the two-sided posterior ``two_sided`` where ``two`` holds,
    else the one-sided update of the sample ``z`` unfolded into the copy picked, its
    innovation clipped at the gate ``g``.
    """
    mq_, mv_, pq, pqv, pv = two_sided
    nu = ca.fmin(ca.fmax(z - qpr, -g), g)
    kq_n = ca.if_else(first, _unfold(qf, c, L), ca.if_else(two, mq_, qpr + k1 * nu))
    kv_n = ca.if_else(first, vh, ca.if_else(two, mv_, vpr + k2 * nu))
    p11_n = ca.if_else(first, r, ca.if_else(two, pq, s11))
    p12_n = ca.if_else(first, 0, ca.if_else(two, pqv, s12))
    p22_n = ca.if_else(first, L * L, ca.if_else(two, pv, s22))
    return kq_n, kv_n, p11_n, p12_n, p22_n


def _residual_level(q, qpr, S_, m11, kr, sn0, first, dt, L):
    """``kr_next``: the running mean of the squared residual in P minus the prediction's variance.

    The residual is ``q - fold(qpr)`` (the fold is 1-Lipschitz: its error is at most the
    prediction's), clipped at the gate; the mean starts at ``noise_std^2`` and is kept on a
    repeated instant (``dt = 0``).
    """
    res = q - _fold(qpr, L)[0]
    res2 = ca.fmin(res * res, ESTIMATOR["gate"] ** 2 * S_)
    return ca.if_else(first, sn0 * sn0, ca.if_else(dt > 0, kr + (res2 - m11 - kr) / ESTIMATOR["noise_memory"], kr))


# ------------------------------------------------------------------------ coasting
def far_from_edges(kq, kv, p11, p12, p22, u, dt, L):
    """Whether the ``far`` estimator equals the ``full`` one here (to rounding): see :data:`FAR_SIGMAS`.

    Cheap on purpose (it runs at every noisy sample): the prediction without a crossing
    (``kq + kv dt``, covariance ``F P F^T + Q``), with a margin ``|u| dt^2`` for the force; a
    crossing within ``dt`` puts it near an edge line, which fails the test.
    """
    qf = kq + kv * dt
    m11 = p11 + 2 * dt * p12 + dt * dt * p22 + _white_acceleration(u) * dt ** 4 / 4
    return ca.logic_and(_edge_distance(kq, L) > FAR_SIGMAS * ca.sqrt(ca.fmax(p11, 0)),
                        _edge_distance(qf, L) > FAR_SIGMAS * ca.sqrt(ca.fmax(m11, 0)) + ca.fabs(u) * dt * dt)


def coast_through(kq, kv, p11, p12, p22, dt, L):
    """Whether to apply no force along this axis over the next period ``dt`` (see :data:`ESTIMATOR`).

    From the filter's estimate after this sample: the probability that the ball is beyond
    the edge line ``E`` nearest to ``kq`` now, or will be at ``t + dt`` (moving freely), is
    at least ``ESTIMATOR["coast"]``, and the crossing time is known to ``ESTIMATOR["coast_window"]``
    periods (``sqrt(p11) <= coast_window |kv| dt``: a ball that hovers at a line is not left
    uncontrolled).  Why: a force held in P flips its unfolded sign at the crossing, so its
    velocity change depends on the crossing time, which the filter knows only to ``sqrt(p11) /
    |kv|``.  With no force the unfolded motion is the same on both sides and the prediction
    exact, so the crossing costs the filter nothing.
    """
    E = L * ca.floor(kq / L + 0.5)
    side = ca.if_else(kq >= E, 1, -1)
    s0 = ca.sqrt(ca.fmax(p11, 1e-300))
    sh = ca.sqrt(ca.fmax(p11 + 2 * dt * p12 + dt * dt * p22, 1e-300))
    beyond = 0.5 * (1 - ca.erf(ca.fmin(ca.fabs(kq - E) / s0, side * (kq + kv * dt - E) / sh) / math.sqrt(2)))
    known = s0 <= ESTIMATOR["coast_window"] * ca.fabs(kv) * dt
    return ca.logic_and(ca.logic_and(ESTIMATOR["coast"] > 0, beyond >= ESTIMATOR["coast"]), known)


def _coasting(noisy, first, sn, sn0, kr_n, state, dt, dtp, L):
    """The ``coast`` output: with noise, once settled, while the residuals agree with the model
    (``kr_next <= (coast_trust noise_std)^2``), the filter's new ``state`` passes :func:`coast_through`."""
    kq_n, kv_n, p11_n, p12_n, p22_n = state
    settled = ca.logic_and(ca.logic_not(first), p11_n * ESTIMATOR["settle"] <= sn * sn)
    trusted = kr_n <= ESTIMATOR["coast_trust"] ** 2 * sn0 * sn0  # the residuals agree with the model
    return ca.logic_and(ca.logic_and(ca.logic_and(noisy, settled), trusted),
                        coast_through(kq_n, kv_n, p11_n, p12_n, p22_n, ca.if_else(dt > 0, dt, dtp), L))


# --------------------------------------------------------------------- composition
def _estimate_function(name, ins, outs):
    return ca.Function(name, list(ins), outs, list(_EST_IN), list(_EST_OUT))


@cache
def copy_estimate_function(mode: str = "full") -> ca.Function:
    """The copy-index estimator of one axis as a CasADi Function (:mod:`billiard_unfolding.sampled.estimator`).

    ``copy_estimate(q, copy, qinf_prev, qinf_pp, acc_prev, acc_pp, dt, dtp, samples, vhat,
    noise_std, L, e, kq, kv, kp11, kp12, kp22, kr, rule) -> (copy_next, qinf, pred, kq_next,
    kv_next, kp11_next, kp12_next, kp22_next, kr_next, pred_std, coast)``: the sample ``q`` in
    P, the last copy, the last two rebuilt samples and the unfolded accelerations applied
    after them, the times since the last sample and between the two before, the samples seen
    (0, 1, 2), the observer's unfolded velocity, the noise std told, the axis' length, the
    restitution, the filter's state, and ``rule = 1`` for the two-sample rule with noise.
    It returns the copy and ``q_inf`` of this sample, the prediction and its std, the filter's
    new state and whether to coast over the next period.

    ``mode`` (:data:`ESTIMATOR_MODES`) builds the whole estimator (``"full"``) or one of the
    two cheaper variants ``controller_step`` uses where they give the same result.

    Examples
    --------
    Without noise, a ball at rest at 0.95 (L = 1) under the unfolded force 20 for 0.1 s is
    predicted at 1.05, in copy 1, whose unfolding of the sample 0.95 is 1.05:

    >>> f = copy_estimate_function()
    >>> out = f(0.95, 0, 0.95, 0.95, 20.0, 0.0, 0.1, 0.1, 2, 0.0, 0.0, 1.0, 1.0, 0, 0, 0, 0, 0, 0, 0)
    >>> [round(float(out[i]), 12) for i in range(3)]
    [1.0, 1.05, 1.05]
    """
    if mode not in ESTIMATOR_MODES:
        raise ValueError(f"mode must be one of {ESTIMATOR_MODES}, got {mode!r}")
    ins = q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L, e, kq, kv, p11, p12, p22, kr, rule = tuple(
        ca.SX.sym(s) for s in _EST_IN)
    best0, pred0 = _two_sample_rule(q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L)
    if mode == "exact":
        best = ca.if_else(n > 0, best0, c)
        return _estimate_function("copy_estimate_exact", ins,
                                  [best, _unfold(q, best, L), pred0, kq, kv, p11, p12, p22, kr, 0, 0])
    near = mode == "full"  # build the near-edge terms
    # ---- the filter (noise_std > 0)
    u = _parity_sign(c) * ap  # the force held in P since the last sample
    qa = _process_noise(u, kq, p11, L, near)
    qpr, vpr, m11, m12, m22 = _filter_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e,
                                            unscented=near and bool(ESTIMATOR["unscented"]))
    # the noise level: the given one, or more if the residuals in P say so (a sensor noisier
    # than the user thought); kr from the samples before this one
    r = ca.fmax(sn0 * sn0, kr)
    sn = ca.sqrt(r)
    young = m11 * ESTIMATOR["settle"] > sn * sn  # the filter has not settled yet
    cell = _unsettled_copy(qpr, m11, c, L)
    qf, _, _ = _fold(q, L)
    S_, g, k1, k2, s11, s12, s22 = _kalman_gain(m11, m12, m22, r)
    if near:
        cp, cn, w1, w2, mq_, mv_, pq, pqv, pv = _two_sided_update(q, qpr, vpr, S_, g, k1, k2, s11, s12, s22, L)
        pick = _settled_copy(c, cp, cn, w1, w2)
        two = ca.logic_and(ESTIMATOR["two_sided"] > 0, ca.logic_not(young))
        best1 = ca.if_else(two, pick, cell)
    else:
        two, mq_, mv_, pq, pqv, pv = 0, 0, 0, 0, 0, 0
        best1 = cell
    best1 = ca.if_else(dt > 0, best1, c)  # the same instant again: keep the copy
    z = _unfold(ca.if_else(young, qf, q), best1, L)
    first = n <= 0
    state = _filter_update(first, two, z, qpr, vpr, g, k1, k2, s11, s12, s22, (mq_, mv_, pq, pqv, pv), qf, c, vh,
                           r, L)
    noisy = ca.logic_and(sn0 > 0, rule == 0)
    kr_n = _residual_level(q, qpr, S_, m11, kr, sn0, first, dt, L)
    best = ca.if_else(noisy, best1, best0)
    best = ca.if_else(n > 0, best, c)
    qinf = ca.if_else(ca.logic_and(noisy, n > 0), z, _unfold(q, best, L))
    pred = ca.if_else(noisy, qpr, pred0)
    coast = _coasting(noisy, first, sn, sn0, kr_n, state, dt, dtp, L)
    return _estimate_function("copy_estimate" if near else "copy_estimate_far", ins,
                              [best, qinf, pred, *state, kr_n, ca.sqrt(m11), coast])
