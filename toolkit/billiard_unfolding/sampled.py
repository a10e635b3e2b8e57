"""The sampled-data controllers and the zero-order-hold plant, as named CasADi Functions.

This module is the **one source** of the sampled-data rules.  The controller FMU and the
plant FMU compile the C that CasADi generates from these Functions, and the studies run
the same generated C, compiled once into a library and driven by a C loop over scenarios
(:mod:`billiard_unfolding.studies.native`).  No other code restates them.

Controller step
---------------
``controller_step(q, x, t, p, ref, obs) -> (u, x_next, diag)`` runs at a sampling instant
``t_k``: ``q`` is the (possibly noisy) position sample in P, ``x`` the controller's state
(layout :data:`STATE`), ``p`` the parameters (layout :data:`PARAMS`), ``ref`` an external
reference in unfolded form ``(y, dy, ddy)`` used when ``p[external] = 1``, and ``obs`` the
observer discretised for the period ``h`` to the next sample,
``observer_coefficients(p, h)`` (:func:`observer_coefficients_function`; an importer may
change the step size at any communication point: the FMU recomputes it at every step).
It returns the force in P (saturated component-wise at ``u_max``; ``inf`` for none; with
noise, 0 along an axis over a period in which the ball may cross an edge line of that axis,
see *coasting* in :func:`copy_estimate_function`) that the zero-order hold keeps on
``[t_k, t_k + h)``, the state at ``t_{k+1}`` and diagnostics (layout :data:`DIAG`).

Per axis, with the position ``m`` the observer measures and the acceleration ``a`` it is
told (the force applied, in its own frame), the observer is the predictor of the sampled
double integrator ``q+ = q + h v + h^2 a / 2``, ``v+ = v + h a``::

    qh+ = qh + h vh + h^2 a / 2 + K1 (m - qh)
    vh+ = vh + h a + K2 (m - qh)

with ``K`` placing its poles at ``exp(lambda h)`` for the roots ``lambda`` of
``s^2 + l1 s + l2`` (``observer = 0``, the default: exact for the sampled plant, so the
loop converges without an ``O(h)`` offset), or the continuous observer (4a)-(4d)
integrated exactly over the period with ``m`` and ``a`` held (``observer = 1``, "hold":
it lags a moving ball by ``~ |dq| h / 2``).  The law is the PD law of (4)
``a = ddr + k1 (dr - vh) + k2 (r - qh)``.  Three controllers share this form:

* ``controller_step`` (``"unfolding"``): controller (4) of the paper, sampled: ``m = q_inf``
  rebuilt from the sample by the copy-index estimator :func:`copy_estimate_function`,
  ``r = y_inf``, ``u = sigma(q_inf) a``.
* ``naive_controller_step`` (``"naive"``): the same observer and law in P, no unfolding.
* ``mirror_controller_step`` (``"mirror"``): after Forni, Teel and Zaccarian (2013): the
  reference or its mirror image about an edge, chosen per axis by an automaton that
  toggles at the impacts of the ball (detected with the same copy-index estimator) and
  of the reference; the observer in P jumps with the ball.  See
  :mod:`billiard_unfolding.studies.controllers` for what is reconstructed.

Copy-index estimator
--------------------
:func:`copy_estimate_function` is the rule's one place: per axis, among the unfoldings of
the sample ``q`` in the copies ``c - 1, c, c + 1`` of the last copy ``c``, the one nearest
to the prediction of ``q_inf`` from the last two rebuilt samples and the force held since
(exact for the zero-order-hold plant with ``e = 1``; ties keep ``c``).  It is exact when
at every sample the ball crossed at most one edge per axis (``|dq_j| h < L_j``) and the
prediction lies in the ball's true copy.  With noisy samples (``p[noise_std] > 0``) it
runs its own Kalman filter of the unfolded motion instead (the rule above random-walks
there), whose measurement update knows that a sample in P does not tell on which side of an
edge line the ball is; the copy is the side of larger posterior mass, and across a likely
crossing the controller applies no force along that axis, so that the crossing costs the
filter nothing (:func:`coast_through`).  The filter's state is
at the end of :data:`STATE`.  ``controller_step`` (and the mirror controller) is a CasADi
conditional over three variants of the estimator (:data:`ESTIMATOR_MODES`), so the
generated code evaluates, per sample, the rule without noise alone, or away from the edges
the filter without its near-edge terms, or the whole estimator (:func:`far_from_edges`).

Plant step
----------
``billiard_zoh_segment(x, k, c, u, par, rem) -> (x, k, c, tau, hit, v_before)`` advances
the ball under the held force ``u`` up to its next impact or by ``rem``, whichever comes
first: the motion is quadratic in time, the impact time the first positive root of a
quadratic, in closed form.  ``x = (q, dq)``; ``k`` the resting-contact flags (-1 / +1 on
``q_j = 0`` / ``L_j``); ``c`` the copy index of the ball in P_inf; ``par = (L1, L2, e,
v_rest)``.  At an impact the normal velocity becomes ``-e`` times itself; a rebound slower
than ``v_rest`` into a force that still pushes towards the edge becomes resting contact,
which ends when the held force turns away.  ``hit`` flags the impacts at the segment's end
per edge ``(R, T, L, B)``; two within ``1e-12 (1 + rem)`` are one corner hit.  A ball on an
edge moving out (or at rest with the force pushing out) has its impact at once.  The caller
loops until the step is used up (C: ``billiard_zoh_step`` in ``fmu/RectangularBilliard/zoh.c``,
shared by the plant FMU and the studies), with at most :data:`MAX_SEGMENTS` segments per
step: a Zeno sequence of rebounds (``e < 1``) ends in resting contact after
``log(v_rest / |v|) / log(e)`` impacts, far below that bound.

Examples
--------
>>> import numpy as np
>>> f = controller_step_function()
>>> from billiard_unfolding import paper_example
>>> sc = paper_example()
>>> x0, p = initial_state(sc), parameters(sc)
>>> obs = observer_coefficients_function()(p, 0.01)
>>> u, x1, d = f(sc.q0, x0, 0.0, p, np.zeros(6), obs)
>>> np.round(np.array(u).ravel(), 6).tolist(), np.array(d).ravel()[2:4].tolist()
([2.0, 0.2], [0.0, 2.0])
"""

from __future__ import annotations

import math
from functools import cache, lru_cache

import casadi as ca
import numpy as np

from ._validate import nonnegative, positive, positive_or_inf
from ._validate import restitution as _restitution
from .scenario import Scenario

__all__ = [
    "CONTROLLERS",
    "DIAG",
    "ESTIMATOR",
    "ESTIMATORS",
    "ESTIMATOR_MODES",
    "FAR_SIGMAS",
    "MAX_SEGMENTS",
    "OBSERVERS",
    "PARAMS",
    "STATE",
    "closed_loop_matrix",
    "controller_step_function",
    "controller_work_defines",
    "copy_estimate_function",
    "far_from_edges",
    "initial_state",
    "max_stable_period",
    "observer_coefficients_function",
    "observer_step_matrices",
    "parameters",
    "zoh_segment_function",
]

#: The sampled controllers by name -> name of their CasADi Function.
CONTROLLERS = {"unfolding": "controller_step", "naive": "naive_controller_step", "mirror": "mirror_controller_step"}
#: Observer discretisations, by the code of ``p[observer]``.
OBSERVERS = ("discrete", "hold")
#: Copy-index estimators for noisy samples, by the code of ``p[estimator]``
#: (:func:`copy_estimate_function`; both are the exact rule without noise).
ESTIMATORS = ("filter", "two-sample")
#: Bound on the segments of one plant step (each is one impact, or the rest of the step).
MAX_SEGMENTS = 1_000_000


def _layout(*names: str) -> dict[str, int]:
    return {n: i for i, n in enumerate(names)}


#: Controller state ``x`` (the same layout for the three controllers; unused entries stay 0).
STATE = _layout(
    "copy1", "copy2",  # copy index per axis (the estimator's state)
    "qinf1", "qinf2",  # last rebuilt unfolded position (naive: the last sample in P)
    "qhat1", "qhat2", "vhat1", "vhat2",  # observer, predicted for this sample
    "t_prev", "started",  # time of the last sample; 0 before the first one
    "mode1", "mode2", "wall1", "wall2", "refcopy1", "refcopy2", "switches",  # mirror automaton
    "qinfpp1", "qinfpp2", "t_pp",  # the sample before the last one (unfolded)
    "acc1", "acc2", "accpp1", "accpp2",  # unfolded acceleration applied after the last / the one before
    "samples",  # samples seen (0, 1, 2: the estimator's velocity needs two)
    # the estimator's own filter (used when noise_std > 0): unfolded position and velocity
    # after the last sample, and their covariance (see copy_estimate_function)
    "kq1", "kq2", "kv1", "kv2", "kp11_1", "kp11_2", "kp12_1", "kp12_2", "kp22_1", "kp22_2",
    "kr1", "kr2",  # its estimate of the noise variance from the residuals (0 before the first sample)
)
#: Controller parameters ``p``.
PARAMS = _layout(
    "L1", "L2", "l11", "l12", "l21", "l22", "k11", "k12", "k21", "k22",
    "y0_1", "y0_2", "vy1", "vy2",  # free-ball reference y_inf(t) = y0 + vy t
    "u_max",  # saturation |u_j| <= u_max (inf: none)
    "observer",  # 0 discrete (pole-matched), 1 hold
    "external",  # 1: the reference comes from the input ``ref``
    "noise_std",  # standard deviation of the position noise the estimator assumes
    "estimator",  # copy-index estimator with noise: 0 its filter, 1 the rule before it (ESTIMATORS)
    "restitution",  # the coefficient of restitution e the estimator's filter assumes at the edges (0, 1]
)
#: Diagnostics ``diag``.
DIAG = _layout("qinf1", "qinf2", "copy1", "copy2", "yinf1", "yinf2", "err1", "err2", "sigma1", "sigma2",
               "u_raw1", "u_raw2", "overflow")
NX, NP, ND = len(STATE), len(PARAMS), len(DIAG)


# ------------------------------------------------------------------------- helpers (SX)
def _parity_sign(c):
    """+1 for an even copy index, -1 for an odd one (``c`` an integer-valued SX)."""
    return 1 - 2 * (c - 2 * ca.floor(c / 2))


def _unfold(x, c, L):
    """Unfolding of ``x`` in P into the copy ``c``: ``c L + x`` (even), ``(c + 1) L - x`` (odd)."""
    s = _parity_sign(c)
    return ca.if_else(s > 0, c * L + x, (c + 1) * L - x)


def _fold(y, L):
    """``(fold of the unfolded y into [0, L], sigma, copy)`` with the copy ``floor(y / L)``."""
    c = ca.floor(y / L)
    s = _parity_sign(c)
    return ca.if_else(s > 0, y - c * L, (c + 1) * L - y), s, c


def _observer(qh, vh, m, a, l1, l2, h, kind):
    """One period of the observer of one axis (see the module docstring)."""
    # discrete: poles exp(lambda h), lambda the roots of s^2 + l1 s + l2
    d = l1 * l1 / 4 - l2
    w = ca.sqrt(ca.fabs(d)) * h
    ch = ca.if_else(d >= 0, ca.cosh(w), ca.cos(w))
    zsum = 2 * ca.exp(-l1 * h / 2) * ch
    zprod = ca.exp(-l1 * h)
    K1 = 2 - zsum
    K2 = (zprod - 1 + K1) / h
    inn = m - qh
    qd = qh + h * vh + 0.5 * h * h * a + K1 * inn
    vd = vh + h * a + K2 * inn
    # hold: z' = A z + b, A = [[-l1, 1], [-l2, 0]], b = (l1 m, a + l2 m) held; exp(A h) in
    # closed form (A = mu I + B, B^2 = delta I), z(h) = zs + exp(A h) (z - zs)
    mu = -l1 / 2
    B = (-l1 / 2, 1, -l2, l1 / 2)
    delta = l1 * l1 / 4 - l2
    xx = delta * h * h
    small = ca.fabs(xx) < 1e-6
    rt = ca.sqrt(ca.fabs(delta))
    C = ca.if_else(small, 1 + xx / 2 + xx * xx / 24 + xx * xx * xx / 720,
                   ca.if_else(delta > 0, ca.cosh(rt * h), ca.cos(rt * h)))
    S = ca.if_else(small, h * (1 + xx / 6 + xx * xx / 120 + xx * xx * xx / 5040),
                   ca.if_else(delta > 0, ca.sinh(rt * h), ca.sin(rt * h)) / ca.if_else(small, 1, rt))
    em = ca.exp(mu * h)
    E = [em * (C + S * B[0]), em * S * B[1], em * S * B[2], em * (C + S * B[3])]
    zs0, zs1 = m + a / l2, l1 * a / l2
    d0, d1 = qh - zs0, vh - zs1
    qhold = zs0 + E[0] * d0 + E[1] * d1
    vhold = zs1 + E[2] * d0 + E[3] * d1
    hold = kind == 1
    return ca.if_else(hold, qhold, qd), ca.if_else(hold, vhold, vd)


def observer_step_matrices(l1: float, l2: float, h: float,
                           kind: str = "discrete") -> tuple[tuple[float, ...], tuple[float, ...]]:
    """One-period map of the observer of one axis, ``x+ = Phi x + Gamma (m, a)``, ``x = (qh, vh)``.

    The coefficients of :func:`observer_coefficients_function` for one axis (the map is
    affine); both matrices flattened row-major.  ``kind`` is ``"discrete"`` (default) or ``"hold"``.

    Examples
    --------
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 1e-3, kind="hold")
    >>> [round(x, 6) for x in Phi], [round(x, 6) for x in Gam]
    ([0.999, 0.001, -0.001, 1.0], [0.001, 0.0, 0.001, 0.001])
    >>> Phi, Gam = observer_step_matrices(1.0, 1.0, 0.1)
    >>> [round(x, 4) for x in Phi], [round(x, 4) for x in Gam]
    ([0.8953, 0.1, -0.0951, 1.0], [0.1047, 0.005, 0.0951, 0.1])
    """
    if kind not in OBSERVERS:
        raise ValueError(f"observer discretisation must be one of {OBSERVERS}, got {kind!r}")
    l1, l2 = positive("observer gain l1", l1), positive("observer gain l2", l2)
    h = positive("sampling period h", h)
    f = observer_coefficients_function()
    p = np.zeros(NP)
    p[PARAMS["l11"]], p[PARAMS["l12"]] = l1, l2
    p[PARAMS["observer"]] = OBSERVERS.index(kind)
    o = np.array(f(p, h)).ravel()[:8].tolist()  # axis 1: qh+ = o0 qh + o1 vh + o2 m + o3 a, vh+ = o4 ...
    return (o[0], o[1], o[4], o[5]), (o[2], o[3], o[6], o[7])


_EST_IN = ("q", "copy", "qinf_prev", "qinf_pp", "acc_prev", "acc_pp", "dt", "dtp", "samples", "vhat",
           "noise_std", "L", "e", "kq", "kv", "kp11", "kp12", "kp22", "kr", "rule")
_EST_OUT = ("copy_next", "qinf", "pred", "kq_next", "kv_next", "kp11_next", "kp12_next", "kp22_next", "kr_next",
            "pred_std", "coast")
#: Tuning of the noisy branch of the copy-index estimator (see :func:`copy_estimate_function`).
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


#: Variants of the estimator (:func:`copy_estimate_function`); ``controller_step`` chooses one per sample.
ESTIMATOR_MODES = ("full", "far", "exact")
#: "far from the edges": both the filter's last estimate and its prediction lie more than this
#: many of their standard deviations from every edge line (the neglected masses are below 1e-32)
FAR_SIGMAS = 12.0


def _unscented_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e):
    """The prediction by the unscented transform (sigma points of ``(kq, kv)``, alpha 1, beta 2, kappa 0)."""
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
    qpr, vpr = _filter_predict(kq, kv, u, dt, L, e)
    F = ca.jacobian(ca.vertcat(qpr, vpr), ca.vertcat(kq, kv))  # linearised (the crossing time moves)
    f11, f12, f21, f22 = F[0, 0], F[0, 1], F[1, 0], F[1, 1]
    m11 = f11 * (f11 * p11 + f12 * p12) + f12 * (f11 * p12 + f12 * p22) + qa * dt ** 4 / 4
    m12 = f21 * (f11 * p11 + f12 * p12) + f22 * (f11 * p12 + f12 * p22) + qa * dt ** 3 / 2
    m22 = f21 * (f21 * p11 + f22 * p12) + f22 * (f21 * p12 + f22 * p22) + qa * dt * dt
    return qpr, vpr, m11, m12, m22


def _white_acceleration(u):
    sa = ESTIMATOR["accel_std"] * ca.fabs(u) + ESTIMATOR["accel_floor"]
    return sa * sa


def _edge_distance(y, L):
    """Distance of the unfolded ``y`` to the nearest edge line (a multiple of ``L``)."""
    return ca.fabs(y - L * ca.floor(y / L + 0.5))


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


@cache
def copy_estimate_function(mode: str = "full") -> ca.Function:
    """``copy_estimate(q, copy, qinf_prev, qinf_pp, acc_prev, acc_pp, dt, dtp, samples, vhat, noise_std, L,
    kq, kv, kp11, kp12, kp22, rule)``.

    One axis: returns ``(copy_next, qinf, pred, kq_next, kv_next, kp11_next, kp12_next,
    kp22_next, pred_std)``.  The first sample (``samples = 0``) keeps the copy.

    **Without noise** (``noise_std = 0``, the rule of issue 9, unchanged) the prediction of
    the unfolded position at this sample is ``pred = qinf_prev + v dt + acc_prev dt^2 / 2``
    with ``v`` the velocity at the last sample from the last two rebuilt samples under the
    force held between them, ``(qinf_prev - qinf_pp) / dtp + acc_pp dtp / 2`` (exact for the
    zero-order-hold plant with ``e = 1``, whose unfolding is C^1 through impacts), or the
    observer's ``vhat`` while fewer than two samples are known; the copy is the one among
    ``c - 1, c, c + 1`` whose unfolding of ``q`` is nearest to ``pred`` (ties keep ``c``).
    Exact when at every sample the ball crossed at most one edge per axis
    (``|dq_j| h < L_j``).  The filter's outputs are computed but not used.

    **With noise** (``noise_std > 0``, ``rule = 0``) that rule random-walks: a difference of
    two noisy samples amplifies the noise by ``sqrt(2) / dt``, and a wrong pick anchors the
    next prediction (``rule = 1`` keeps it, with the observer's ``vhat`` as velocity, for
    comparison).  Instead the estimator runs its own Kalman filter of the unfolded motion,
    state ``(kq, kv)`` after the last sample with covariance ``kp``: the sampled double
    integrator under the force held in P, whose unfolded acceleration ``sigma(q_inf) u``
    flips where the motion crosses an edge line (the crossing time is the root
    of a quadratic) and whose speed there is scaled by the restitution ``e`` it is told
    (``p[restitution]``, the scenario's in the studies: with ``e = 0.95`` and the filter
    assuming ``e = 1`` the noisy loop tracks worse, settled error up to 0.31 against 0.053
    without noise, and up to 1.3 if it kept coasting, ``bench/bench_noise.py --misspecified``
    and ``--no-trust``), with a small white acceleration (``ESTIMATOR["accel_std"] |u| +
    ESTIMATOR["accel_floor"]``) for what the model misses.  Near an edge line the mean and
    covariance are predicted by the unscented transform (five sigma points of ``(kq, kv)``
    through that map, ``ESTIMATOR["unscented"]``): the crossing time, hence the velocity
    change, depends on where in the prior the ball is, and linearising at the mean (an EKF,
    used away from the edges, where the map is linear) put the whole coupling into the one
    step where the mean crosses, which makes the filter overconfident on slow crossings
    (``bench/bench_noise.py --ekf``).  ``ESTIMATOR["flip"]`` (0 by default) adds the
    variance of the acceleration's sign instead, ``4 u^2 pw (1 - pw)`` with ``pw`` the
    filter's mass beyond the nearest edge line: what kept the EKF in its frame, at the price
    of its memory.  Measured with variance ``r = max(noise_std^2, kr)``: ``kr`` (input ``kr``,
    output ``kr_next``) is the running mean, over about ``ESTIMATOR["noise_memory"]`` samples,
    of the squared residual in P, ``(q - fold(pred))^2`` (clipped at the gate), minus the
    prediction's variance; ``noise_std`` is a floor.  A user who tells the estimator too small a
    noise (a sensor noisier than its data sheet) thus gets the residuals' level instead: told
    half of it and keeping it, the filter lets the copy index go wrong for good in 2 of 4 seeds
    of the paper's example (``bench/bench_noise.py --misspecified --no-adapt``; none of 4 with
    the residuals' level).  Too large a level costs nothing measurable.

    *Settled* (``pred_std^2 <= noise_std^2 / ESTIMATOR["settle"]``), the update is
    two-sided (``ESTIMATOR["two_sided"]``): a sample in P is the fold of the unfolded
    position, so its likelihood is the same for the ball at distance ``delta`` before the
    edge line ``E`` nearest to the prediction as for the ball ``delta`` beyond it.  The
    posterior is the prior times the likelihood of the sample unfolded into the prediction's
    copy ``cp`` on that side of ``E`` and times the likelihood of its reflection ``2E - z``
    beyond it: two truncated Gaussians, whose masses ``w1, w2`` and moments are closed-form
    (``log Phi`` and the inverse Mills ratio, series in the far tail), merged into one
    Gaussian by their first two moments.  The copy is kept unless the other side's mass is
    at least ``ESTIMATOR["switch"]``, and the sample is unfolded into it.  A one-sided update
    (the sample unfolded into the copy picked, as if that side were known) pulls the filter
    the wrong way whenever the pick is wrong, and builds a velocity bias at slow crossings
    under a force, which then leaves the estimate in the mirrored frame.

    *Unsettled*, the copy is the copy of the prediction ``pred``, kept while ``pred`` lies
    less than ``ESTIMATOR["hysteresis"]`` prediction standard deviations ``pred_std`` beyond
    an edge of the current copy, and within one of it; the sample is folded into ``[0, L]``
    and unfolded into that copy (with the hysteresis this keeps the known initial copy when
    the ball starts on an edge line) and the update is one-sided.  Innovations are clipped at
    ``ESTIMATOR["gate"]`` standard deviations.  The first sample initialises the filter at
    ``(unfold(fold(q), c), vhat)`` with covariance ``diag(noise_std^2, L^2)``.

    *Coasting* (output ``coast``, :func:`coast_through`): once settled, when the filter gives
    the ball a probability of at least ``ESTIMATOR["coast"]`` of being beyond the nearest edge
    line now or at the next sample, and knows the crossing time to ``ESTIMATOR["coast_window"]``
    periods, and the noise level it uses is at most ``ESTIMATOR["coast_trust"]`` times
    ``noise_std`` (larger residuals mean a wrong model or noise_std, and a filter made confident
    by coasting would then diverge), the controller applies no force along the axis over the
    next period.  A force
    held in P flips its unfolded sign at the crossing, so the velocity after it depends on the
    crossing time, known only to ``pred_std / |v|``; that coupling turns position uncertainty
    into velocity uncertainty at every crossing, and the small noise-driven force kept
    ``pred_std`` at 1.8e-3 on the short side of the paper's example (``--no-coast``).  With no force the
    unfolded motion is the same on both sides of the line, the prediction is exact, and the
    filter's memory carries across crossings: ``pred_std`` keeps falling like
    ``2 noise_std / sqrt(k)`` (6.4e-4 and 6.5e-4 on the two sides at 200-300 s, ``bench/bench_noise.py``),
    which cuts the wrong picks, whose count per crossing is about ``0.8 pred_std / (|v| h)``.
    A coasted period is a few samples per crossing once settled (the ball moves freely for
    ``~6 pred_std / |v|``); the window keeps a ball that hovers at a line under control.

    The pick is exact while the prediction error is below the ball's distance to the nearest
    edge line (minus ``pred_std Phi^-1(switch)``); the rate of wrong picks beyond that condition
    is bounded in :mod:`billiard_unfolding.studies.robustness`.

    ``mode`` (:data:`ESTIMATOR_MODES`) builds the whole estimator (``"full"``) or one of the
    two cheaper variants ``controller_step`` uses where they give the same result:
    ``"exact"``, the rule without noise alone (the filter's outputs are its inputs), valid
    when ``noise_std = 0`` or ``rule = 1``; ``"far"``, without the two-sided update and the
    sign variance, valid where :func:`far_from_edges` holds (there both are below 1e-32).
    """
    if mode not in ESTIMATOR_MODES:
        raise ValueError(f"mode must be one of {ESTIMATOR_MODES}, got {mode!r}")
    q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L, e, kq, kv, p11, p12, p22, kr, rule = (ca.SX.sym(n)
                                                                                         for n in _EST_IN)
    # ---- the exact rule (noise_std = 0)
    v_fd = (qp - qpp) / ca.if_else(dtp > 0, dtp, 1) + 0.5 * app * dtp
    v = ca.if_else(ca.logic_and(ca.logic_and(n >= 2, dtp > 0), sn0 == 0), v_fd, vh)
    pred0 = qp + v * dt + 0.5 * ap * dt * dt
    d0 = ca.fabs(_unfold(q, c, L) - pred0)
    dm = ca.fabs(_unfold(q, c - 1, L) - pred0)
    dp = ca.fabs(_unfold(q, c + 1, L) - pred0)
    best0 = ca.if_else(dm < d0, c - 1, c)
    best0 = ca.if_else(dp < ca.fmin(dm, d0), c + 1, best0)
    if mode == "exact":
        best = ca.if_else(n > 0, best0, c)
        return ca.Function("copy_estimate_exact", [q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L, e, kq, kv, p11,
                                                   p12, p22, kr, rule],
                           [best, _unfold(q, best, L), pred0, kq, kv, p11, p12, p22, kr, 0, 0], list(_EST_IN),
                           list(_EST_OUT))
    near = mode == "full"  # build the near-edge terms
    # ---- the filter (noise_std > 0)
    u = _parity_sign(c) * ap  # the force held in P since the last sample
    qa = _white_acceleration(u)
    if near:
        # near an edge line the sign of the unfolded acceleration is uncertain: with probability
        # pw the ball is on the other side of it than the filter's mean, so the acceleration is
        # +-u with variance 4 u^2 pw (1 - pw)
        pw = 0.5 * (1 - ca.erf(_edge_distance(kq, L) / ca.sqrt(2 * ca.fmax(p11, 1e-300))))
        qa = qa + ESTIMATOR["flip"] * 4 * u * u * pw * (1 - pw)
    qpr, vpr, m11, m12, m22 = _filter_prior(kq, kv, p11, p12, p22, u, dt, L, qa, e,
                                            unscented=near and bool(ESTIMATOR["unscented"]))
    # the noise level: the given one, or more if the residuals in P say so (a sensor noisier
    # than the user thought); kr from the samples before this one
    r = ca.fmax(sn0 * sn0, kr)
    sn = ca.sqrt(r)
    young = m11 * ESTIMATOR["settle"] > sn * sn  # the filter has not settled yet
    band = ESTIMATOR["hysteresis"] * ca.sqrt(m11)  # leave the copy c only this far beyond its edges
    cell = ca.if_else(qpr < c * L - band, c - 1, ca.if_else(qpr > (c + 1) * L + band, c + 1, c))
    qf, _, _ = _fold(q, L)
    S_ = ca.fmax(m11 + r, 1e-300)
    g = ESTIMATOR["gate"] * ca.sqrt(S_)
    k1, k2 = m11 / S_, m12 / S_
    s11 = m11 - k1 * m11
    s12 = m12 - k1 * m12
    s22 = m22 - k2 * m12
    if near:
        # settled: the sample's likelihood is two-sided about the edge line E nearest to the
        # prediction (the ball in the prediction's copy cp, sample z1, or beyond E in cn, sample
        # z2 = 2E - z1): the posterior is the prior times either side, each a truncated Gaussian,
        # moment-matched; the copy is the side of larger posterior mass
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
        pthr = ESTIMATOR["switch"]
        stay = ca.if_else(cp == c, w2 < pthr, ca.if_else(cn == c, w1 < pthr, w1 >= w2))  # keep c unless beaten
        pick = ca.if_else(stay, ca.if_else(cp == c, cp, ca.if_else(cn == c, cn, cp)),
                          ca.if_else(cp == c, cn, ca.if_else(cn == c, cp, cn)))
        two = ca.logic_and(ESTIMATOR["two_sided"] > 0, ca.logic_not(young))
        best1 = ca.if_else(two, pick, cell)
    else:
        two, mq_, mv_, pq, pqv, pv = 0, 0, 0, 0, 0, 0
        best1 = cell
    best1 = ca.if_else(dt > 0, best1, c)  # the same instant again: keep the copy
    z = _unfold(ca.if_else(young, qf, q), best1, L)
    nu = ca.fmin(ca.fmax(z - qpr, -g), g)
    first = n <= 0
    kq_n = ca.if_else(first, _unfold(qf, c, L), ca.if_else(two, mq_, qpr + k1 * nu))
    kv_n = ca.if_else(first, vh, ca.if_else(two, mv_, vpr + k2 * nu))
    p11_n = ca.if_else(first, r, ca.if_else(two, pq, s11))
    p12_n = ca.if_else(first, 0, ca.if_else(two, pqv, s12))
    p22_n = ca.if_else(first, L * L, ca.if_else(two, pv, s22))
    noisy = ca.logic_and(sn0 > 0, rule == 0)
    # the residual in P (the fold is 1-Lipschitz: its error is at most the prediction's), clipped
    res = q - _fold(qpr, L)[0]
    res2 = ca.fmin(res * res, ESTIMATOR["gate"] ** 2 * S_)
    kr_n = ca.if_else(first, sn0 * sn0,
                      ca.if_else(dt > 0, kr + (res2 - m11 - kr) / ESTIMATOR["noise_memory"], kr))
    best = ca.if_else(noisy, best1, best0)
    best = ca.if_else(n > 0, best, c)
    qinf = ca.if_else(ca.logic_and(noisy, n > 0), z, _unfold(q, best, L))
    pred = ca.if_else(noisy, qpr, pred0)
    settled = ca.logic_and(ca.logic_not(first), p11_n * ESTIMATOR["settle"] <= sn * sn)
    trusted = kr_n <= ESTIMATOR["coast_trust"] ** 2 * sn0 * sn0  # the residuals agree with the model
    coast = ca.logic_and(ca.logic_and(ca.logic_and(noisy, settled), trusted),
                         coast_through(kq_n, kv_n, p11_n, p12_n, p22_n, ca.if_else(dt > 0, dt, dtp), L))
    return ca.Function("copy_estimate" if near else "copy_estimate_far",
                       [q, c, qp, qpp, ap, app, dt, dtp, n, vh, sn0, L, e, kq, kv, p11, p12, p22, kr, rule],
                       [best, qinf, pred, kq_n, kv_n, p11_n, p12_n, p22_n, kr_n, ca.sqrt(m11), coast], list(_EST_IN),
                       list(_EST_OUT))


_FILTER_STATE = ("kq1", "kv1", "kp11_1", "kp12_1", "kp22_1", "kr1")


def _estimate(q, x, t, p, j, vh_unfolded, xn=None, mode="full"):
    """The estimator of axis ``j`` on the controller state ``x``: ``(copy, qinf, coast)``.

    With ``xn`` (the next state), its filter's state is stored there (kept on a repeated
    instant, and by the ``exact`` mode, which has no filter).
    """
    X = STATE
    c, qinf, _, *filt, _, coast = copy_estimate_function(mode)(
        q, x[X["copy1"] + j], x[X["qinf1"] + j], x[X["qinfpp1"] + j], x[X["acc1"] + j], x[X["accpp1"] + j],
        t - x[X["t_prev"]], x[X["t_prev"]] - x[X["t_pp"]], x[X["samples"]], vh_unfolded, p[PARAMS["noise_std"]],
        p[PARAMS["L1"] + j], p[PARAMS["restitution"]], *(x[X[k] + j] for k in _FILTER_STATE),
        p[PARAMS["estimator"]])
    if xn is not None and mode != "exact":
        rep = _repeat(x, t)
        for key, val in zip(_FILTER_STATE, filt, strict=True):
            xn[X[key] + j] = ca.if_else(rep, x[X[key] + j], val)
    return c, qinf, coast


def _repeat(x, t):
    """The same instant sampled again (an FMU event after a completed step): keep the history."""
    return ca.logic_and(x[STATE["samples"]] > 0, t <= x[STATE["t_prev"]])


def _advance_estimator(x, xn, t, j, qinf, acc):
    """Store this sample's ``qinf`` and the unfolded acceleration applied from it (axis ``j``)."""
    X = STATE
    rep = _repeat(x, t)
    xn[X["qinfpp1"] + j] = ca.if_else(rep, x[X["qinfpp1"] + j], x[X["qinf1"] + j])
    xn[X["accpp1"] + j] = ca.if_else(rep, x[X["accpp1"] + j], x[X["acc1"] + j])
    xn[X["qinf1"] + j] = qinf
    xn[X["acc1"] + j] = acc


def _advance_time(x, xn, t):
    X = STATE
    rep = _repeat(x, t)
    xn[X["t_pp"]] = ca.if_else(rep, x[X["t_pp"]], x[X["t_prev"]])
    xn[X["t_prev"]] = t
    xn[X["samples"]] = ca.if_else(rep, x[X["samples"]], ca.fmin(x[X["samples"]] + 1, 2))
    xn[X["started"]] = 1


@lru_cache(maxsize=1)
def observer_coefficients_function() -> ca.Function:
    """``observer_coefficients(p, h) -> obs``: the observer of both axes discretised for the period ``h``.

    ``obs[8 j : 8 j + 8]`` are the coefficients of axis ``j``'s affine one-period map
    ``qh+ = o0 qh + o1 vh + o2 m + o3 a``, ``vh+ = o4 qh + o5 vh + o6 m + o7 a`` (the
    Jacobian of the one-period observer map, exact since the map is affine), for the
    discretisation ``p[observer]``.  Computed once per period (the studies: once per run;
    the FMU: at every step, so any step size an importer asks for is handled).
    """
    p = ca.SX.sym("p", NP)
    h = ca.SX.sym("h")
    z = ca.SX.sym("z", 4)
    out = []
    for j in (0, 1):
        l1, l2, _, _ = _gains(p, j)
        qn, vn = _observer(z[0], z[1], z[2], z[3], l1, l2, h, p[PARAMS["observer"]])
        J = ca.jacobian(ca.vertcat(qn, vn), z)
        out += [J[0, i] for i in range(4)] + [J[1, i] for i in range(4)]
    return ca.Function("observer_coefficients", [p, h], [ca.vertcat(*out)], ["p", "h"], ["obs"])


def _apply_observer(obs, j, qh, vh, m, a):
    o = [obs[8 * j + i] for i in range(8)]
    return o[0] * qh + o[1] * vh + o[2] * m + o[3] * a, o[4] * qh + o[5] * vh + o[6] * m + o[7] * a


def _symbols():
    q = ca.SX.sym("q", 2)
    x = ca.SX.sym("x", NX)
    t = ca.SX.sym("t")
    p = ca.SX.sym("p", NP)
    ref = ca.SX.sym("ref", 6)
    obs = ca.SX.sym("obs", 16)
    return q, x, t, p, ref, obs


def _reference(p, ref, t, j):
    """Unfolded reference ``(y, dy, ddy)`` of axis ``j``: the free ball or the external input."""
    ext = p[PARAMS["external"]] > 0
    y0, vy = p[PARAMS["y0_1"] + j], p[PARAMS["vy1"] + j]
    return (ca.if_else(ext, ref[j], y0 + vy * t), ca.if_else(ext, ref[2 + j], vy), ca.if_else(ext, ref[4 + j], 0))


def _gains(p, j):
    g = [p[PARAMS["l11"] + i] for i in range(8)]
    return g[2 * j], g[2 * j + 1], g[4 + 2 * j], g[4 + 2 * j + 1]


def _saturate(u, umax):
    return ca.fmin(ca.fmax(u, -umax), umax)


def _function(name, ins, u, xn, diag):
    outs = ca.cse([ca.vertcat(*u), xn, ca.vertcat(*diag)])  # common subexpressions once
    return ca.Function(name, list(ins), outs, ["q", "x", "t", "p", "ref", "obs"], ["u", "x_next", "diag"])


def _unfolding_step(mode="full"):
    q, x, t, p, ref, obs = ins = _symbols()
    xn = ca.SX(x)
    u, diag_q, diag_c, diag_y, diag_e, diag_s, raw = ([None, None] for _ in range(7))
    for j in (0, 1):
        _, _, k1, k2 = _gains(p, j)
        qh, vh = x[STATE["qhat1"] + j], x[STATE["vhat1"] + j]
        c, qinf, coast = _estimate(q[j], x, t, p, j, vh, xn, mode)
        s = _parity_sign(c)
        y, dy, ddy = _reference(p, ref, t, j)
        a = ddy + k1 * (dy - vh) + k2 * (y - qh)
        raw[j] = s * a
        u[j] = ca.if_else(coast, 0, _saturate(raw[j], p[PARAMS["u_max"]]))
        qn, vn = _apply_observer(obs, j, qh, vh, qinf, s * u[j])
        xn[STATE["copy1"] + j] = c
        _advance_estimator(x, xn, t, j, qinf, s * u[j])
        xn[STATE["qhat1"] + j] = qn
        xn[STATE["vhat1"] + j] = vn
        diag_q[j], diag_c[j], diag_y[j], diag_e[j], diag_s[j] = qinf, c, y, qinf - y, s
    _advance_time(x, xn, t)
    return _function(_variant("controller_step", mode), ins, u, xn,
                     [*diag_q, *diag_c, *diag_y, *diag_e, *diag_s, *raw, 0])


def _naive_step():
    q, x, t, p, ref, obs = ins = _symbols()
    xn = ca.SX(x)
    u, dq_, dy_, de_, ds_, raw = ([None, None] for _ in range(6))
    for j in (0, 1):
        L = p[PARAMS["L1"] + j]
        _, _, k1, k2 = _gains(p, j)
        qh, vh = x[STATE["qhat1"] + j], x[STATE["vhat1"] + j]
        yinf, dyinf, ddyinf = _reference(p, ref, t, j)
        y, s, _ = _fold(yinf, L)
        a = s * ddyinf + k1 * (s * dyinf - vh) + k2 * (y - qh)
        raw[j] = a
        u[j] = _saturate(a, p[PARAMS["u_max"]])
        qn, vn = _apply_observer(obs, j, qh, vh, q[j], u[j])
        _advance_estimator(x, xn, t, j, q[j], u[j])
        xn[STATE["qhat1"] + j] = qn
        xn[STATE["vhat1"] + j] = vn
        dq_[j], dy_[j], de_[j], ds_[j] = q[j], yinf, q[j] - y, 1
    _advance_time(x, xn, t)
    return _function("naive_controller_step", ins, u, xn, [*dq_, 0, 0, *dy_, *de_, *ds_, *raw, 0])


def _mirror_step(est_mode="full"):
    q, x, t, p, ref, obs = ins = _symbols()
    xn = ca.SX(x)
    switches = x[STATE["switches"]]
    overflow = 0
    u, dq_, dc_, dy_, de_, ds_, raw = ([None, None] for _ in range(7))
    for j in (0, 1):
        L = p[PARAMS["L1"] + j]
        _, _, k1, k2 = _gains(p, j)
        qh, vh = x[STATE["qhat1"] + j], x[STATE["vhat1"] + j]
        mode, wall, rc0 = x[STATE["mode1"] + j], x[STATE["wall1"] + j], x[STATE["refcopy1"] + j]
        old = x[STATE["copy1"] + j]
        new, qinf, coast = _estimate(q[j], x, t, p, j, _parity_sign(old) * vh, xn, est_mode)
        # an impact of the ball between the copies old and new: the observer jumps with it
        hit = new != old
        w_hit = ca.if_else(_parity_sign(ca.fmax(old, new)) < 0, L, 0)
        qh = ca.if_else(hit, 2 * w_hit - qh, qh)
        vh = ca.if_else(hit, -vh, vh)
        wall = ca.if_else(hit, ca.if_else(mode > 0, w_hit, wall), wall)
        mode = ca.if_else(hit, -mode, mode)
        switches += hit
        # an impact of the reference since the last sample (at most one: |vy| h < L)
        yinf, dyinf, ddyinf = _reference(p, ref, t, j)
        y, s, rc = _fold(yinf, L)
        moved = rc != rc0
        up = rc > rc0
        w_ref = ca.if_else(_parity_sign(ca.if_else(up, rc0 + 1, rc0)) < 0, L, 0)
        wall = ca.if_else(moved, ca.if_else(mode > 0, w_ref, wall), wall)
        mode = ca.if_else(moved, -mode, mode)
        switches += moved
        overflow = overflow + (ca.fabs(rc - rc0) > 1)
        r = ca.if_else(mode > 0, y, 2 * wall - y)
        dr = mode * s * dyinf
        a = mode * s * ddyinf + k1 * (dr - vh) + k2 * (r - qh)
        raw[j] = a
        u[j] = ca.if_else(coast, 0, _saturate(a, p[PARAMS["u_max"]]))
        qn, vn = _apply_observer(obs, j, qh, vh, q[j], u[j])
        for key, val in (("copy1", new), ("qhat1", qn), ("vhat1", vn), ("mode1", mode),
                         ("wall1", wall), ("refcopy1", rc)):
            xn[STATE[key] + j] = val
        _advance_estimator(x, xn, t, j, qinf, _parity_sign(new) * u[j])
        dq_[j], dc_[j], dy_[j], de_[j], ds_[j] = qinf, new, yinf, q[j] - r, mode
    xn[STATE["switches"]] = switches
    _advance_time(x, xn, t)
    return _function(_variant("mirror_controller_step", est_mode), ins, u, xn,
                     [*dq_, *dc_, *dy_, *de_, *ds_, *raw, overflow])


def _variant(name, mode):
    return name if mode == "full" else f"{name}_{mode}"


def _estimator_branch_function(name):
    """``(q, x, t, p, ref, obs) -> i``: the estimator variant this sample needs (0 exact, 1 far, 2 full)."""
    _, x, t, p, _, _ = ins = _symbols()
    X = STATE
    dt = t - x[X["t_prev"]]
    far = 1
    for j in (0, 1):
        u = _parity_sign(x[X["copy1"] + j]) * x[X["acc1"] + j]
        far = ca.logic_and(far, far_from_edges(*(x[X[k] + j] for k in _FILTER_STATE[:5]), u, dt, p[PARAMS["L1"] + j]))
    noisy = ca.logic_and(p[PARAMS["noise_std"]] > 0, p[PARAMS["estimator"]] == 0)
    i = ca.if_else(noisy, ca.if_else(far, 1, 2), 0)
    return ca.Function(f"{name}_estimator", list(ins), [i], ["q", "x", "t", "p", "ref", "obs"], ["i"])


def _with_estimator_branches(builder):
    """The controller ``builder`` builds, as a conditional over the estimator's variants.

    Only the variant a sample needs is evaluated in the generated code (CasADi's conditional
    Function): without noise the exact rule alone, with noise away from the edges the filter
    without its near-edge terms (which are below 1e-32 there), else the whole estimator.
    """
    exact, far, full = (builder(mode) for mode in ("exact", "far", "full"))
    name = full.name()
    branch = ca.Function.conditional(f"{name}_branch", [exact, far], full)
    index = _estimator_branch_function(name)
    mx = [ca.MX.sym(full.name_in(i), full.sparsity_in(i)) for i in range(full.n_in())]
    outs = branch(index(*mx), *mx)
    return ca.Function(name, mx, outs, full.name_in(), full.name_out())


_BUILDERS = {"unfolding": _unfolding_step, "naive": _naive_step, "mirror": _mirror_step}


@cache
def controller_step_function(controller: str = "unfolding", mode: str | None = None) -> ca.Function:
    """The sampled controller ``controller`` (one of :data:`CONTROLLERS`) as a CasADi Function.

    Signature ``(q, x, t, p, ref, obs) -> (u, x_next, diag)`` for all three; see the module
    docstring.  ``controller_step`` is the unfolding controller.  The unfolding and mirror
    controllers are conditionals over the variants of the copy-index estimator
    (:data:`ESTIMATOR_MODES`), so a sample evaluates only the one it needs; their C callers
    size the work arrays with :func:`controller_work_defines`.  ``mode`` (one of
    :data:`ESTIMATOR_MODES`) returns that variant alone instead (for checks: ``"full"`` is
    the reference the conditional must equal).
    """
    if controller not in _BUILDERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    if mode is not None and mode not in ESTIMATOR_MODES:
        raise ValueError(f"mode must be None or one of {ESTIMATOR_MODES}, got {mode!r}")
    builder = _BUILDERS[controller]
    if controller == "naive":  # no copy-index estimator
        return builder()
    return builder(mode) if mode is not None else _with_estimator_branches(builder)


def controller_work_defines(prefix: str, sep: str) -> list[str]:
    """The largest work sizes of the sampled controllers as C defines (``CONTROLLER_SZ_ARG`` ...)."""
    fs = [controller_step_function(c) for c in CONTROLLERS]
    sizes = {"ARG": max(f.sz_arg() for f in fs), "RES": max(f.sz_res() for f in fs),
             "IW": max(f.sz_iw() for f in fs), "W": max(f.sz_w() for f in fs)}
    return [f"{prefix}CONTROLLER_SZ_{k}{sep}{v}" for k, v in sizes.items()]


# ---------------------------------------------------------------------------------- plant
def _first_root(a2, b, c):
    """Smallest ``t > 0`` with ``a2 t^2 + b t + c = 0`` (``inf`` if none), cancellation-free."""
    inf = ca.inf
    lin = ca.if_else(b != 0, -c / ca.if_else(b != 0, b, 1), inf)
    lin = ca.if_else(lin > 0, lin, inf)
    disc = b * b - 4 * a2 * c
    sq = ca.sqrt(ca.fmax(disc, 0))
    qq = -0.5 * (b + ca.if_else(b >= 0, sq, -sq))
    safe_a = ca.if_else(a2 != 0, a2, 1)
    safe_q = ca.if_else(qq != 0, qq, 1)
    r1 = ca.if_else(qq != 0, qq / safe_a, inf)
    r2 = ca.if_else(qq != 0, c / safe_q, inf)
    r1 = ca.if_else(r1 > 0, r1, inf)
    r2 = ca.if_else(r2 > 0, r2, inf)
    quad = ca.if_else(disc < 0, inf, ca.fmin(r1, r2))
    return ca.if_else(a2 == 0, lin, quad)


_ZOH_IN = ["x", "k", "c", "u", "par", "rem"]
_ZOH_OUT = ["x_next", "k_next", "c_next", "tau", "hit", "v_before"]


@lru_cache(maxsize=1)
def zoh_segment_function() -> ca.Function:
    """``billiard_zoh_segment(x, k, c, u, par, rem) -> (x, k, c, tau, hit, v_before)`` (module docstring).

    Two branches, chosen in the generated code (CasADi's conditional Function, so only one
    is evaluated): a free flight when neither axis can reach an edge within ``rem``
    (``|v| rem + |a| rem^2 / 2`` less than the distance to both edges, not resting) and the
    full segment (:func:`zoh_impact_function`) otherwise.  The free branch computes the
    full segment's no-impact expressions, so the two agree to the bit there (tested).
    """
    full = zoh_impact_function()
    x, k, c, u, par, rem = (ca.SX.sym(n, full.size1_in(i)) for i, n in enumerate(_ZOH_IN))
    free_out, ok = [None] * 4, 1
    for j in (0, 1):
        q, v, a, L = x[j], x[2 + j], u[j], par[j]
        reach = ca.fabs(v) * rem + 0.5 * ca.fabs(a) * rem * rem
        ok = ca.logic_and(ok, ca.logic_and(k[j] == 0, ca.logic_and(q - reach > 0, q + reach < L)))
        free_out[j] = ca.fmin(ca.fmax(q + v * rem + 0.5 * a * rem * rem, 0), L)
        free_out[2 + j] = v + a * rem
    vfree = ca.vertcat(free_out[2], free_out[3])
    free = ca.Function("billiard_zoh_free", [x, k, c, u, par, rem],
                       [ca.vertcat(*free_out), k, c, rem, ca.SX.zeros(4), vfree], _ZOH_IN, _ZOH_OUT)
    cond = ca.Function("billiard_zoh_is_free", [x, k, c, u, par, rem], [ok], _ZOH_IN, ["free"])
    branch = ca.Function.if_else("billiard_zoh_branch", free, full)
    mx = [ca.MX.sym(n, full.size1_in(i)) for i, n in enumerate(_ZOH_IN)]
    outs = branch(cond(*mx), *mx)
    return ca.Function("billiard_zoh_segment", mx, outs, _ZOH_IN, _ZOH_OUT)


def zoh_work_defines(prefix: str, sep: str) -> list[str]:
    """The work sizes of ``billiard_zoh_segment`` as C defines (``ZOH_SZ_ARG`` ...), for its callers."""
    f = zoh_segment_function()
    sizes = {"ARG": f.sz_arg(), "RES": f.sz_res(), "IW": f.sz_iw(), "W": f.sz_w()}
    return [f"{prefix}ZOH_SZ_{k}{sep}{v}" for k, v in sizes.items()]


@lru_cache(maxsize=1)
def zoh_impact_function() -> ca.Function:
    """The full segment of :func:`zoh_segment_function` (impacts, contact), ``billiard_zoh_impact``."""
    x = ca.SX.sym("x", 4)
    k = ca.SX.sym("k", 2)
    c = ca.SX.sym("c", 2)
    u = ca.SX.sym("u", 2)
    par = ca.SX.sym("par", 4)
    rem = ca.SX.sym("rem")
    e, vrest = par[2], par[3]
    tj, side, aeff, kin = [], [], [], []
    for j in (0, 1):
        q, v, a, L, kj = x[j], x[2 + j], u[j], par[j], k[j]
        resting = ca.logic_and(kj != 0, kj * a >= 0)
        kj = ca.if_else(resting, kj, 0)  # released when the force turns away
        now0 = ca.logic_and(q <= 0, ca.logic_or(v < 0, ca.logic_and(v == 0, a < 0)))
        nowL = ca.logic_and(q >= L, ca.logic_or(v > 0, ca.logic_and(v == 0, a > 0)))
        t0 = _first_root(0.5 * a, v, q)
        tL = _first_root(0.5 * a, v, q - L)
        tt = ca.if_else(ca.logic_or(now0, nowL), 0, ca.fmin(t0, tL))
        tj.append(ca.if_else(resting, ca.inf, tt))
        side.append(ca.if_else(now0, 0, ca.if_else(nowL, 1, ca.if_else(t0 <= tL, 0, 1))))
        aeff.append(ca.if_else(resting, 0, a))
        kin.append(kj)
    tmin = ca.fmin(ca.fmin(tj[0], tj[1]), rem)
    tol = 1e-12 * (1 + rem)
    xn, kn, cn, hits, vb = [None] * 4, [None] * 2, [None] * 2, [0] * 4, [None] * 2
    for j in (0, 1):
        q, v, a, L = x[j], x[2 + j], aeff[j], par[j]
        qe = ca.fmin(ca.fmax(q + v * tmin + 0.5 * a * tmin * tmin, 0), L)
        ve = v + a * tmin
        vb[j] = ve
        hit = ca.logic_and(tj[j] <= tmin + tol, tj[j] <= rem + tol)
        into = ca.if_else(side[j] > 0, 1, -1)  # outward normal of the edge hit
        edge = side[j] * L
        out = ve * into > 0  # moving out: an impact
        graze_rest = ca.logic_and(ve == 0, u[j] * into > 0)
        pushed = u[j] * into > 0
        vout = -e * ve
        rest = ca.logic_and(pushed, ca.fabs(vout) < vrest)
        impact = ca.logic_and(hit, out)
        # the copy index: an impact moves the ball into the neighbouring copy
        up = (side[j] > 0) == (_parity_sign(c[j]) > 0)
        cn[j] = ca.if_else(impact, c[j] + ca.if_else(up, 1, -1), c[j])
        xn[j] = ca.if_else(hit, edge, qe)
        vimp = ca.if_else(rest, 0, vout)
        xn[2 + j] = ca.if_else(impact, vimp, ca.if_else(ca.logic_and(hit, graze_rest), 0, ve))
        kn[j] = ca.if_else(ca.logic_or(ca.logic_and(impact, rest), ca.logic_and(hit, ca.logic_and(
            ca.logic_not(out), graze_rest))), into, kin[j])
        hits[j] = ca.logic_and(impact, side[j] > 0)  # R (j = 0), T (j = 1)
        hits[2 + j] = ca.logic_and(impact, side[j] <= 0)  # L, B
    outs = ca.cse([ca.vertcat(*xn), ca.vertcat(*kn), ca.vertcat(*cn), tmin, ca.vertcat(*hits), ca.vertcat(*vb)])
    return ca.Function("billiard_zoh_impact", [x, k, c, u, par, rem], outs, _ZOH_IN, _ZOH_OUT)


# ------------------------------------------------------------------------ scenario data
def parameters(scenario: Scenario, saturation: float = math.inf, observer: str = "discrete",
               noise_std: float = 0.0, external: bool = False, estimator: str = "filter",
               restitution: float | None = None) -> np.ndarray:
    """The parameter vector ``p`` of the controller steps for a scenario (layout :data:`PARAMS`).

    ``estimator`` is the copy-index estimator for noisy samples (:data:`ESTIMATORS`);
    ``restitution`` the coefficient of restitution its filter assumes (``None``: the
    scenario's, which the plant uses).
    """
    from .reference import FreeBallReference

    if observer not in OBSERVERS:
        raise ValueError(f"observer must be one of {OBSERVERS}, got {observer!r}")
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    noise_std = nonnegative("noise_std", noise_std)
    saturation = positive_or_inf("saturation", saturation)
    ref = scenario.reference
    free = isinstance(ref, FreeBallReference)
    if not free and not external:
        raise ValueError("a reference other than a FreeBallReference must be given as the external input `ref`")
    y0, vy = (ref.start, ref.velocity) if free else (np.zeros(2), np.zeros(2))
    p = np.zeros(NP)
    p[0:2] = scenario.table.lengths
    p[2:10] = scenario.gains.vector()
    p[10:12], p[12:14] = y0, vy
    p[PARAMS["u_max"]] = saturation
    p[PARAMS["observer"]] = OBSERVERS.index(observer)
    p[PARAMS["external"]] = float(external)
    p[PARAMS["noise_std"]] = noise_std
    p[PARAMS["estimator"]] = ESTIMATORS.index(estimator)
    e = scenario.restitution if restitution is None else restitution
    try:
        p[PARAMS["restitution"]] = _restitution(e)  # a number in (0, 1], not a bool
    except ValueError:
        raise ValueError(f"restitution must be in (0, 1], got {e!r}") from None
    return p


def initial_state(scenario: Scenario, controller: str = "unfolding") -> np.ndarray:
    """The controller state ``x`` before the first sample (layout :data:`STATE`).

    The unfolding controller starts in the scenario's ``copy0`` with the observer at
    ``qhat0, vhat0`` (unfolded); the naive and mirror controllers (in P) start in copy
    ``(0, 0)``, the mirror automaton tracking the reference itself.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    x = np.zeros(NX)
    if controller == "unfolding":
        x[0:2] = scenario.copy0
    x[4:6], x[6:8] = scenario.qhat0, scenario.vhat0
    x[STATE["mode1"]:STATE["mode1"] + 2] = 1.0
    y0 = np.asarray(getattr(scenario.reference, "start", np.zeros(2)), dtype=float)
    x[STATE["refcopy1"]:STATE["refcopy1"] + 2] = np.floor(y0 / scenario.table.lengths)
    return x


# -------------------------------------------------------------------- sampled error dynamics
def closed_loop_matrix(l1: float, l2: float, k1: float, k2: float, h: float, observer: str = "discrete") -> np.ndarray:
    """One period of one axis of the sampled loop, state ``(q, v, qh, vh)`` (reference 0).

    The zero-order-hold plant in P_inf ``q+ = q + h v + h^2 a / 2``, ``v+ = v + h a``
    (between impacts, the copy index right), the observer of :func:`observer_step_matrices`
    measuring ``q`` and the PD law ``a = -k2 qh - k1 vh``.  For ``observer="discrete"``
    the observer is exact for the sampled plant, so a free-ball reference (``a = 0``
    motion) leaves the errors ``(q - y, v - dy, q - qh, v - vh)`` with this same matrix:
    its eigenvalues are those of ``A - B (k2, k1)`` and the observer's ``exp(lambda h)``.
    """
    Phi, Gam = (np.array(m).reshape(2, 2) for m in observer_step_matrices(l1, l2, h, observer))
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    K = np.array([k2, k1])
    M = np.zeros((4, 4))
    M[:2, :2] = A
    M[:2, 2:] = -np.outer(B, K)
    M[2:, 0] = Gam[:, 0]
    M[2:, 2:] = Phi - np.outer(Gam[:, 1], K)
    return M


def max_stable_period(k1: float, k2: float) -> float:
    """Largest ``h`` for which the sampled PD loop ``A - B (k2, k1)`` is Schur stable (Jury).

    Characteristic polynomial ``z^2 + a1 z + a0`` with ``a1 = k1 h + k2 h^2 / 2 - 2`` and
    ``a0 = 1 - k1 h + k2 h^2 / 2``; stable iff ``|a0| < 1``, ``1 + a1 + a0 > 0`` (always,
    ``= k2 h^2``) and ``1 - a1 + a0 > 0`` (``h < 2 / k1``).  The observer's poles
    ``exp(lambda h)`` are inside the unit circle for every ``h``.

    Examples
    --------
    >>> max_stable_period(1.0, 1.0)
    2.0
    >>> round(max_stable_period(4.0, 1.0), 12)
    0.5
    """
    k1, k2 = positive("controller gain k1", k1), positive("controller gain k2", k2)
    bounds = [2.0 / k1, 2.0 * k1 / k2]  # 1 - a1 + a0 > 0 ; a0 < 1
    disc = k1 * k1 - 4.0 * k2  # a0 > -1: k2 h^2 / 2 - k1 h + 2 > 0
    if disc > 0:
        bounds.append((k1 - math.sqrt(disc)) / k2)
    return float(min(bounds))
