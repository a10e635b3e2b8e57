"""Beyond the paper: the error dynamics of controller (4) with the compensation of the restitution losses.

The rules are not typed here: :func:`package_flow` and :func:`package_jump` read the
package's CasADi Functions :func:`billiard_unfolding.controller.controller_function` (with a
compensation) and :func:`billiard_unfolding.controller.compensation_jump_function` (the
ones the hybrid model integrates), replayed with SymPy operands on one axis.  The claim
:func:`compensation_error_dynamics` derives from them, with the plant's impact
``dq_inf -> e dq_inf``:

* the flow of the errors ``(q - y, dq - dy, q - qhat, dq - vhat, m)`` (and the regressors of
  ``learned``) is LTI with ``det(sI - A) = (s^2 + l1 s + l2)(s^2 + k1 s + k2)(s + 1 / tau)``
  (times ``(s^2 + l1 s + l2)^2`` for the regressors): Hurwitz iff every gain is > 0;
* at an impact the velocity estimation error ``w = dq - vhat`` jumps to ``e w`` (e known) or
  ``e w + (e - e_hat) vhat`` (learned), and the regression's model ``e psi - chi`` jumps by
  ``(e - e_hat) vhat`` in its derivative: their difference obeys the observer's error
  dynamics with the jump ``(e - 1) w`` only, which vanishes as the observer follows the ball;
* ``V = l2 eps^2 + w^2`` (``eps = q - qhat``) has ``dV/dt = -2 l1 l2 eps^2`` along the flow
  and ``V+ - V- = (e^2 - 1) w^2`` at an impact: with e known the estimation error never grows,
  whatever the impact times, for ``l1, l2 > 0`` and ``0 < e <= 1``;
* averaged over the impacts of a free-ball reference (one every ``L / |v|``), controller
  (4) settles behind the reference by ``D (1/l2 + 1/k2 + k1 l1 / (k2 l2))`` with
  ``D = (1 - e) v |v| / L``, the compensated loop by 0.

Run ``python -m billiard_unfolding.derivations.compensation`` to print the verdict.
"""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from ._casadi import sympy_call
from ._claim import ClaimResult, is_zero
from .error_dynamics import GAINS, _hurwitz_conditions

__all__ = ["CLAIMS", "EXTENSION_CLAIM_IDS", "E", "compensation_error_dynamics", "lag_expression", "package_flow",
           "package_jump"]

_s = sp.Symbol("s")
#: one axis' signals: position, velocity, reference, observer, the feed-forward and the regressors
_SIG = sp.symbols("q dq sigma y dy ddy qh vh m psi dpsi chi dchi", real=True)
E, TAU = sp.Symbol("e", positive=True), sp.Symbol("tau", positive=True)
#: the estimate of e written as ``1 / (1 + r)``, r > 0: a value in (0, 1) for the clip of the Function
_R = sp.Symbol("r", positive=True)


def _tau() -> sp.Rational:
    from ..controller import RESTORE_TIME

    return sp.nsimplify(RESTORE_TIME, rational=True)


def package_flow(kind: str):
    """``(u, dqhat, dvhat, dcomp)`` of one axis from the package's ``controller_function(1, "sigma", kind)``."""
    from ..controller import controller_function

    q, _, sig, y, dy, ddy, qh, vh, m, psi, dpsi, chi, dchi = _SIG
    comp = [m] if kind == "known" else [m, psi, dpsi, chi, dchi, sp.Symbol("S"), sp.Symbol("C")]
    out = sympy_call(controller_function(1, "sigma", kind), q_inf=q, sigma=sig, y_inf=y, dy_inf=dy, ddy_inf=ddy,
                     qhat=qh, vhat=vh, gains=sp.Matrix(GAINS), comp=sp.Matrix(comp), restitution=E)
    return out["u"][0], out["dqhat"][0], out["dvhat"][0], list(out["dcomp"])


def package_jump(kind: str, vh, comp, restitution):
    """``(vhat_post, comp_post)`` of one axis hit by an impact, from ``compensation_jump_function(1, kind)``."""
    from ..controller import compensation_jump_function

    out = sympy_call(compensation_jump_function(1, kind), vhat=vh, comp=sp.Matrix(comp), restitution=restitution,
                     hit=sp.Integer(1), stop=sp.Integer(0))
    return out["vhat_post"][0], list(out["comp_post"])


def _flow_matrix(kind: str, flow: Callable):
    """The error system ``x' = A x`` of one axis and its residual (0 when it is LTI)."""
    q, dq, sig, y, dy, ddy, qh, vh, m, psi, dpsi, chi, dchi = _SIG
    u, dqh, dvh, dcomp = flow(kind)
    f = {q: dq, dq: sig * u, qh: dqh, vh: dvh, y: dy, dy: ddy, m: dcomp[0]}
    errors = [q - y, dq - dy, q - qh, dq - vh, m]
    if kind == "learned":
        f.update({psi: dcomp[1], dpsi: dcomp[2], chi: dcomp[3], dchi: dcomp[4]})
        errors += [psi, dpsi, chi, dchi]
    derr = [sp.expand(sum(sp.diff(e, v) * f[v] for v in f)).subs(sig**2, 1) for e in errors]
    x = sp.symbols(f"x1:{len(errors) + 1}", real=True)
    back = {q: y + x[0], dq: dy + x[1], qh: y + x[0] - x[2], vh: dy + x[1] - x[3], m: x[4]}
    if kind == "learned":
        back.update({psi: x[5], dpsi: x[6], chi: x[7], dchi: x[8]})
    d = sp.Matrix([sp.expand(v.subs(back)) for v in derr])
    A = d.jacobian(x).applyfunc(sp.expand)
    return A, sp.expand(d - A * sp.Matrix(x))


def lag_expression(A: sp.Matrix | None = None):
    """Controller (4)'s averaged settled ``y_inf - q_inf`` on one axis, ``(expression, v, L)``.

    The equilibrium of the averaged errors ``(q - y, dq - dy, q - qhat, dq - vhat)`` (flow
    matrix ``A``, default: derived from the package's controller (4)) under the impacts' mean
    input: one every ``L / |v|`` seconds, each taking ``(1 - e) v`` from the ball's unfolded
    velocity and not from the observer's (first order in ``1 - e``).
    """
    if A is None:
        A = _flow_matrix("known", package_flow)[0][:4, :4]
    v, L = sp.Symbol("v", real=True), sp.Symbol("L", positive=True)
    kick = sp.Matrix([0, -(1 - E) * v, 0, -(1 - E) * v])
    xbar = A.LUsolve(-sp.Abs(v) / L * kick)
    return sp.simplify(-xbar[0]), v, L


def compensation_error_dynamics(flow: Callable = package_flow, jump: Callable = package_jump) -> ClaimResult:
    """The compensated loop's error dynamics, their stability condition, its estimator's regression and the lag."""
    l1, l2, k1, k2 = GAINS
    dq, vh, m, psi, dpsi, chi, dchi = (_SIG[i] for i in (1, 7, 8, 9, 10, 11, 12))
    tau = _tau()
    checks, texts = {}, []
    for kind in ("known", "learned"):
        A, residual = _flow_matrix(kind, flow)
        lti = is_zero(residual) and not (A.free_symbols - set(GAINS))
        charpoly = sp.factor((_s * sp.eye(A.rows) - A).det())
        want = (_s**2 + l1 * _s + l2) ** (1 if kind == "known" else 3) * (_s**2 + k1 * _s + k2) * (_s + 1 / tau)
        checks[f"{kind} flow LTI"] = lti
        checks[f"{kind} det(sI - A)"] = lti and is_zero(sp.expand(charpoly - want))
        conds = _hurwitz_conditions(charpoly)[2] if lti else []
        checks[f"{kind} Hurwitz iff gains > 0"] = sorted(conds, key=sp.default_sort_key) == sorted(
            GAINS, key=sp.default_sort_key)
        if kind == "known":
            A_known = A
            texts.append(f"flow LTI, det(sI - A) = {sp.sstr(sp.factor(charpoly))}")
    # the jumps: plant dq -> e dq (unfolded), observer by the package's rule
    vh_k, comp_k = jump("known", vh, [m], E)
    w_post = sp.expand(E * dq - vh_k)
    checks["known: w+ = e w"] = is_zero(w_post - E * (dq - vh))
    eh = 1 / (1 + _R)
    S = 1 + sp.Symbol("S", positive=True)   # S > 1e-300, the floor of the division in the Function
    vh_l, comp_l = jump("learned", vh, [m, psi, dpsi, chi, dchi, S, eh * S], 1)
    wl_post = sp.expand(E * dq - vh_l)
    checks["learned: w+ = e w + (e - e_hat) vhat"] = is_zero(wl_post - (E * (dq - vh) + (E - eh) * vh))
    model_jump = sp.expand((E * comp_l[2] - comp_l[4]) - (E * dpsi - dchi))
    checks["learned: (e psi - chi)' jumps by (e - e_hat) vhat"] = is_zero(model_jump - (E - eh) * vh)
    checks["feed-forward: m+ = m + (1 - e) vhat / tau"] = is_zero(comp_k[0] - (m + (1 - E) * vh / tau))
    # V = l2 eps^2 + w^2 along the flow (the (eps, w) block of A) and across an impact
    eps, w = sp.symbols("eps w", real=True)
    blk = A_known[2:4, 2:4]
    dV = sp.expand(2 * l2 * eps * (blk[0, 0] * eps + blk[0, 1] * w) + 2 * w * (blk[1, 0] * eps + blk[1, 1] * w))
    checks["dV/dt = -2 l1 l2 eps^2"] = is_zero(dV + 2 * l1 * l2 * eps**2)
    checks["V+ - V- = (e^2 - 1) w^2"] = is_zero(sp.expand(l2 * eps**2 + (E * w) ** 2 - l2 * eps**2 - w**2)
                                                - (E**2 - 1) * w**2) and checks["known: w+ = e w"]
    # averaged settled lag: controller (4) against the formula; the compensated loop's is 0
    lag, v, L = lag_expression(A_known[:4, :4])
    D = (1 - E) * v * sp.Abs(v) / L
    checks["lag of (4) = D (1/l2 + 1/k2 + k1 l1/(k2 l2))"] = is_zero(sp.simplify(lag - D * (1 / l2 + 1 / k2 + k1 * l1
                                                                                               / (k2 * l2))))
    rate = sp.Abs(v) / L
    kick = sp.Matrix([0, -(1 - E) * v, 0, 0, (1 - E) * v / tau])     # z' loses (1 - e) v, m takes it
    xbar = A_known.LUsolve(-rate * kick) if checks["known flow LTI"] else sp.Matrix([sp.nan])
    checks["compensated mean lag = 0"] = is_zero(sp.simplify(xbar[0]))
    ok = all(checks.values())
    texts.append("Hurwitz iff l1, l2, k1, k2 > 0 (tau = RESTORE_TIME > 0), with the regressors of 'learned' too")
    texts.append("impact: w+ = e w (known), e w + (e - e_hat) vhat (learned), the regression's model jumps by "
                 "(e - e_hat) vhat; V = l2 eps^2 + w^2: dV/dt = -2 l1 l2 eps^2, V+ - V- = (e^2 - 1) w^2 <= 0")
    texts.append(f"averaged lag of (4): {sp.sstr(sp.factor(lag))}, compensated: 0")
    failed = [k for k, v in checks.items() if not v]
    evidence = "; ".join(texts) + ("" if ok else f"; FAILED: {', '.join(failed)}")
    kw = {}
    if not ok:
        kw = {"counterexample": {"point": {}, "printed": None, "expected": None,
                                 "note": f"these checks fail for the rules given: {', '.join(failed)}"},
              "correction": "the rules of billiard_unfolding.controller (compensation_jump_function, "
                            "controller_function with a compensation)",
              "correction_verified": bool(flow is not package_flow or jump is not package_jump)
              and compensation_error_dynamics().verdict == "holds"}
    return ClaimResult(
        id="compensation_error_dynamics",
        equation="beyond the paper (Remark 3)",
        statement=("with the compensation of the restitution losses (e known, or learned), the errors obey an LTI "
                   "flow that is Hurwitz iff l_{j,1}, l_{j,2}, k_{j,1}, k_{j,2} > 0 and jumps at impacts under which "
                   "the estimation error never grows; controller (4)'s settled lag is removed"),
        verdict="holds" if ok else "fails",
        evidence=evidence,
        residual="0" if ok else ", ".join(failed),
        **kw,
    )


CLAIMS = (compensation_error_dynamics,)
#: the ids of the claims beyond the paper that ``billiard-unfolding verify`` checks beside the paper's
EXTENSION_CLAIM_IDS: tuple[str, ...] = tuple(c.__name__ for c in CLAIMS)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
