"""The three sampled controllers, as named CasADi Functions with one signature.

``controller_step(q, x, t, p, ref, obs) -> (u, x_next, diag)`` runs at a sampling instant
``t_k``: ``q`` is the (possibly noisy) position sample in P, ``x`` the controller's state
(layout :data:`~billiard_unfolding.sampled.STATE`), ``p`` the parameters (layout
:data:`~billiard_unfolding.sampled.PARAMS`), ``ref`` an external reference in unfolded form
``(y, dy, ddy)`` used when ``p[external] = 1``, and ``obs`` the observer discretised for the
period ``h`` to the next sample, ``observer_coefficients(p, h)``
(:func:`~billiard_unfolding.sampled.observer_coefficients_function`; an importer may change
the step size at any communication point: the FMU recomputes it at every step).  It returns
the force in P (saturated component-wise at ``u_max``; ``inf`` for none; with noise, 0 along
an axis over a period in which the ball may cross an edge line of that axis, see *coasting*
in :mod:`billiard_unfolding.sampled.estimator`) that the zero-order hold keeps on
``[t_k, t_k + h)``, the state at ``t_{k+1}`` and diagnostics (layout
:data:`~billiard_unfolding.sampled.DIAG`).

Each controller feeds the observer (:mod:`billiard_unfolding.sampled.observer`) the position
``m`` it measures and the acceleration it applies, in its own frame, and applies the PD law
of (4) ``a = ddr + k1 (dr - vh) + k2 (r - qh)``:

* ``controller_step`` (``"unfolding"``): controller (4) of the paper, sampled: ``m = q_inf``
  rebuilt from the sample by the copy-index estimator
  (:func:`~billiard_unfolding.sampled.copy_estimate_function`), ``r = y_inf``,
  ``u = sigma(q_inf) a``.
* ``naive_controller_step`` (``"naive"``): the same observer and law in P, no unfolding.
* ``mirror_controller_step`` (``"mirror"``): after Forni, Teel and Zaccarian (2013): the
  reference or its mirror image about an edge, chosen per axis by an automaton that
  toggles at the impacts of the ball (detected with the same copy-index estimator) and
  of the reference; the observer in P jumps with the ball.  See
  :mod:`billiard_unfolding.studies.controllers` for what is reconstructed.

The unfolding and mirror controllers are CasADi conditionals over the estimator's variants
(:data:`~billiard_unfolding.sampled.ESTIMATOR_MODES`), so that the generated code evaluates,
per sample, only the variant that sample needs.
"""

from __future__ import annotations

from functools import cache

import casadi as ca

from .axis import _fold, _parity_sign
from .estimator import ESTIMATOR_MODES, copy_estimate_function, far_from_edges
from .layout import _FILTER_STATE, CONTROLLERS, NP, NX, PARAMS, STATE, _gains
from .observer import _apply_observer

__all__ = ["controller_step_function", "controller_work_defines"]


def _estimate(q, x, t, p, j, vh_unfolded, xn=None, mode="full", e=None):
    """The estimator of axis ``j`` on the controller state ``x``: ``(copy, qinf, coast)``.

    With ``xn`` (the next state), its filter's state is stored there (kept on a repeated
    instant, and by the ``exact`` mode, which has no filter).  ``e`` is the restitution its
    filter assumes at the edges (``None``: ``p[restitution]``).
    """
    X = STATE
    e = p[PARAMS["restitution"]] if e is None else e
    c, qinf, _, *filt, _, coast = copy_estimate_function(mode)(
        q, x[X["copy1"] + j], x[X["qinf1"] + j], x[X["qinfpp1"] + j], x[X["acc1"] + j], x[X["accpp1"] + j],
        t - x[X["t_prev"]], x[X["t_prev"]] - x[X["t_pp"]], x[X["samples"]], vh_unfolded, p[PARAMS["noise_std"]],
        p[PARAMS["L1"] + j], e, *(x[X[k] + j] for k in _FILTER_STATE),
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
    """Store this sample's time and count it (a repeated instant keeps the history)."""
    X = STATE
    rep = _repeat(x, t)
    xn[X["t_pp"]] = ca.if_else(rep, x[X["t_pp"]], x[X["t_prev"]])
    xn[X["t_prev"]] = t
    xn[X["samples"]] = ca.if_else(rep, x[X["samples"]], ca.fmin(x[X["samples"]] + 1, 2))
    xn[X["started"]] = 1


def _symbols():
    """The inputs ``(q, x, t, p, ref, obs)`` shared by the three controllers."""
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


def _saturate(u, umax):
    """``u`` clipped to ``[-umax, umax]``."""
    return ca.fmin(ca.fmax(u, -umax), umax)


def _function(name, ins, u, xn, diag):
    """A controller step as a named Function ``(q, x, t, p, ref, obs) -> (u, x_next, diag)``."""
    outs = ca.cse([ca.vertcat(*u), xn, ca.vertcat(*diag)])  # common subexpressions once
    return ca.Function(name, list(ins), outs, ["q", "x", "t", "p", "ref", "obs"], ["u", "x_next", "diag"])


def _unfolding_step(mode="full"):
    """Controller (4) sampled: the observer and the law in P_inf on ``q_inf`` from the estimator ``mode``."""
    q, x, t, p, ref, obs = ins = _symbols()
    xn = ca.SX(x)
    u, diag_q, diag_c, diag_y, diag_e, diag_s, raw = ([None, None] for _ in range(7))
    learn = _Learning(x, t, p)
    for j in (0, 1):
        _, _, k1, k2 = _gains(p, j)
        qh, vh = x[STATE["qhat1"] + j], x[STATE["vhat1"] + j]
        c, qinf, coast = _estimate(q[j], x, t, p, j, vh, xn, mode, learn.e_hat)
        s = _parity_sign(c)
        hit = ca.logic_and(_fresh(x, t), c != x[STATE["copy1"] + j])  # an impact on axis j since the last sample
        vh_pre = vh
        vh, m = _compensate(x, t, p, j, hit, vh, learn.e_hat)
        xn[STATE["ffwd1"] + j] = m
        learn.axis(xn, obs, j, hit, vh_pre, qinf - qh)
        y, dy, ddy = _reference(p, ref, t, j)
        a = ddy + k1 * (dy - vh) + k2 * (y - qh) + m
        raw[j] = s * a
        u[j] = ca.if_else(coast, 0, _saturate(raw[j], p[PARAMS["u_max"]]))
        qn, vn = _apply_observer(obs, j, qh, vh, qinf, s * u[j])
        xn[STATE["copy1"] + j] = c
        _advance_estimator(x, xn, t, j, qinf, s * u[j])
        xn[STATE["qhat1"] + j] = qn
        xn[STATE["vhat1"] + j] = vn
        diag_q[j], diag_c[j], diag_y[j], diag_e[j], diag_s[j] = qinf, c, y, qinf - y, s
    learn.store(xn)
    _advance_time(x, xn, t)
    return _function(_variant("controller_step", mode), ins, u, xn,
                     [*diag_q, *diag_c, *diag_y, *diag_e, *diag_s, *raw, learn.e_hat, 0])


def _naive_step():
    """The observer and the law in P on the sample itself, the reference folded into P."""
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
    return _function("naive_controller_step", ins, u, xn,
                     [*dq_, 0, 0, *dy_, *de_, *ds_, *raw, p[PARAMS["restitution"]], 0])


def _mirror_step(est_mode="full"):
    """The mirror controller: the reference or its image about an edge, toggled at impacts."""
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
                     [*dq_, *dc_, *dy_, *de_, *ds_, *raw, p[PARAMS["restitution"]], overflow])


def _fresh(x, t):
    """A new sample after an earlier one (neither the first sample nor a repeated instant)."""
    return ca.logic_and(x[STATE["samples"]] > 0, ca.logic_not(_repeat(x, t)))


def _compensate(x, t, p, j, hit, vh, e_hat):
    """The compensation of the restitution losses on axis ``j`` at this sample: ``(vhat, m)``.

    ``p[compensation]`` 1 (e known, ``e_hat = p[restitution]``) or 2 (e learned, ``e_hat`` the
    estimate, :class:`_Learning`): the feed-forward ``m`` decays as ``exp(-dt / RESTORE_TIME)``
    since the last sample, and where ``hit`` (the copy index changed since then: the ball hit an
    edge of the axis in between) the jump of the continuous controller,
    :func:`~billiard_unfolding.controller.compensation_jump_function`, acts on the observer's
    prediction: ``vhat -> e_hat vhat``, ``m += (1 - e_hat) vhat / RESTORE_TIME``.  With 0,
    ``(vhat, 0)``.
    """
    from ..controller import RESTORE_TIME, compensation_jump_function

    on = p[PARAMS["compensation"]] > 0
    fresh = _fresh(x, t)
    m = x[STATE["ffwd1"] + j] * ca.if_else(fresh, ca.exp(-(t - x[STATE["t_prev"]]) / RESTORE_TIME), 1)
    vh_post, m_post = compensation_jump_function(1, "known")(vh, m, e_hat, hit, 0)
    return ca.if_else(on, vh_post, vh), ca.if_else(on, m_post, 0)


#: The spread of e (about the estimate) beyond which a sample of the learned compensation weighs
#: less (:class:`_Learning`): with noise, the copy-index estimator can misplace the first impacts
#: while the estimate is still far from e, and their samples are outliers of the regression.
OUTLIER_SPREAD = 0.2


class _Learning:
    """The estimate of e of ``p[compensation] = 2`` (learned), sampled, over both axes.

    The continuous rule of :func:`~billiard_unfolding.controller.controller_function` on the
    samples.  Between impacts the observer's error ``eps = q_inf - qhat`` (its innovation)
    follows the homogeneous observer map of one period, and the jump at a detected impact
    sets its velocity part to ``(e - e_hat) vhat``: so ``eps + chi = e psi`` for the
    regressors ``(psi, dpsi)``, ``(chi, dchi)``, which jump by ``(0, vhat)`` and
    ``(0, e_hat vhat)`` at the impact and follow the same map (the observer's coefficients with
    ``m = a = 0``).  The least-squares sums of the samples decay at
    :data:`~billiard_unfolding.controller.FORGET_RATE`: ``S <- lambda S + dt sum_j psi_j^2``,
    ``C <- lambda C + dt sum_j psi_j (eps_j + chi_j)``, ``lambda = exp(-FORGET_RATE dt)``, each
    term weighted by ``w = s^2 / (s^2 + r^2)``, ``s = OUTLIER_SPREAD psi_j``, ``r = eps_j + chi_j -
    e_hat psi_j`` (a robust regression: a sample whose e is far from ``e_hat`` weighs little; the
    weight is even in the noise, so noise does not bias it), and ``e_hat = C / S`` clipped to
    ``[0, 1]``; the first sample starts them at ``S = w``,
    ``C = w p[restitution]`` (the initial guess, weight
    :data:`~billiard_unfolding.controller.PRIOR_WEIGHT`).  ``e_hat`` is the estimate from the
    samples before this one; the copy-index estimator's filter assumes it too.  With
    ``p[compensation]`` 0 or 1, ``e_hat = p[restitution]`` and the sums stay as they are.
    """

    def __init__(self, x, t, p):
        from ..controller import FORGET_RATE, PRIOR_WEIGHT

        X = STATE
        self.x, self.t = x, t
        self.on = p[PARAMS["compensation"]] > 1
        e0 = p[PARAMS["restitution"]]
        first = x[X["samples"]] <= 0
        self.S0 = ca.if_else(first, PRIOR_WEIGHT, x[X["ls_S"]])
        self.C0 = ca.if_else(first, PRIOR_WEIGHT * e0, x[X["ls_C"]])
        learned = ca.fmin(ca.fmax(self.C0 / ca.fmax(self.S0, 1e-300), 0), 1)
        self.e_hat = ca.if_else(self.on, learned, e0)
        fresh = _fresh(x, t)
        self.dt = ca.if_else(fresh, t - x[X["t_prev"]], 0)
        self.decay = ca.exp(-FORGET_RATE * self.dt)
        self.dS, self.dC = 0, 0

    def axis(self, xn, obs, j, hit, vh, eps):
        """Axis ``j``: the regressors' jump at this sample, its terms of the sums, their prediction."""
        X, x = STATE, self.x
        psi, chi = x[X["psi1"] + j], x[X["chi1"] + j]
        dpsi = x[X["dpsi1"] + j] + ca.if_else(hit, vh, 0)
        dchi = x[X["dchi1"] + j] + ca.if_else(hit, self.e_hat * vh, 0)
        # the sample's weight: 1 where it agrees with e_hat, less where the e it implies,
        # (eps + chi) / psi, is further than OUTLIER_SPREAD from e_hat (a Cauchy weight)
        r = eps + chi - self.e_hat * psi
        spread = (OUTLIER_SPREAD * psi) ** 2
        w = spread / (spread + r * r + 1e-300)
        self.dS += self.dt * w * psi * psi
        self.dC += self.dt * w * psi * (eps + chi)
        keep = ca.logic_or(ca.logic_not(self.on), _repeat(x, self.t))
        for name, (a, da) in (("psi", (psi, dpsi)), ("chi", (chi, dchi))):
            an, dan = _apply_observer(obs, j, a, da, 0, 0)
            xn[X[name + "1"] + j] = ca.if_else(keep, x[X[name + "1"] + j], an)
            xn[X["d" + name + "1"] + j] = ca.if_else(keep, x[X["d" + name + "1"] + j], dan)

    def store(self, xn):
        X = STATE
        xn[X["ls_S"]] = ca.if_else(self.on, self.decay * self.S0 + self.dS, self.x[X["ls_S"]])
        xn[X["ls_C"]] = ca.if_else(self.on, self.decay * self.C0 + self.dC, self.x[X["ls_C"]])


def _variant(name, mode):
    """The Function name of an estimator variant (the plain ``name`` for ``"full"``)."""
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

    Signature ``(q, x, t, p, ref, obs) -> (u, x_next, diag)`` for all three; see
    :mod:`billiard_unfolding.sampled.controllers`.  ``controller_step`` is the unfolding
    controller.  The unfolding and mirror controllers are conditionals over the variants of
    the copy-index estimator (:data:`ESTIMATOR_MODES`), so a sample evaluates only the one it
    needs; their C callers size the work arrays with :func:`controller_work_defines`.
    ``mode`` (one of :data:`ESTIMATOR_MODES`) returns that variant alone instead (for checks:
    ``"full"`` is the reference the conditional must equal).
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


