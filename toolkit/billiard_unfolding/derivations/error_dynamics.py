"""Claim of Theorem 2: controller (4) gives an LTI error system that is Hurwitz iff the gains are > 0.

The law (4) is not typed here: :func:`package_law` reads it from the package's CasADi
Function :func:`billiard_unfolding.controller.controller_function` (the one the simulators
call and the FMU compiles), replayed with SymPy operands.  :func:`theorem2_error_dynamics`
takes any law of that shape, so a wrong law flips the verdict.

Run ``python -m billiard_unfolding.derivations.error_dynamics`` to print the verdict.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from functools import lru_cache, partial

import numpy as np
import sympy as sp

from . import forms
from ._casadi import sympy_call
from ._claim import ClaimResult, default_holds, is_zero, on_open_interval

__all__ = ["CLAIMS", "GAINS", "error_matrix", "hurwitz_minors", "package_law", "theorem2_error_dynamics"]

#: per-axis gains l_{j,1}, l_{j,2}, k_{j,1}, k_{j,2}
GAINS = sp.symbols("l1 l2 k1 k2", real=True)
_s = sp.Symbol("s")
#: one axis' signals: position q = q_inf_j, sigma, reference y, dy, ddy, observer qh, vh
_SIG = sp.symbols("q sigma y dy ddy qh vh", real=True)

Law = Callable[..., tuple]


def package_law(q, sigma, y, dy, ddy, qh, vh, gains, axis: int = 0) -> tuple:
    """``(u, dqh, dvh)`` of one axis, read from the package's ``controller_function`` (law (4)).

    The other axis' inputs are set to zero; ``gains = (l_j1, l_j2, k_j1, k_j2)``.
    """
    from ..controller import controller_function

    def vec(v):
        return sp.Matrix([v, 0] if axis == 0 else [0, v])

    g = [0] * 8
    g[2 * axis], g[2 * axis + 1], g[4 + 2 * axis], g[5 + 2 * axis] = gains
    out = sympy_call(controller_function(), q_inf=vec(q), sigma=vec(sigma), y_inf=vec(y), dy_inf=vec(dy),
                     ddy_inf=vec(ddy), qhat=vec(qh), vhat=vec(vh), gains=sp.Matrix(g))
    return out["u"][axis], out["dqhat"][axis], out["dvhat"][axis]


_package_law_axis2 = partial(package_law, axis=1)


@lru_cache(maxsize=8)
def _derive(law: Law = package_law):
    """Closed loop (1c), (2), ``law`` of one axis, rewritten in the errors; returns (A, residual)."""
    q, sig, y, dy, ddy, qh, vh = _SIG
    dq = sp.Symbol("dq", real=True)
    u, dqh, dvh = law(q, sig, y, dy, ddy, qh, vh, GAINS)
    f = {q: dq, dq: sig * u, qh: dqh, vh: dvh, y: dy, dy: ddy}   # (2): ddq_inf = sigma u
    errors = [q - y, dq - dy, q - qh, dq - vh]
    derr = [sp.expand(sum(sp.diff(e, v) * f[v] for v in f)).subs(sig**2, 1) for e in errors]
    e = sp.symbols("e1:5", real=True)
    back = {q: y + e[0], dq: dy + e[1], qh: y + e[0] - e[2], vh: dy + e[1] - e[3]}
    derr_e = sp.Matrix([sp.expand(d.subs(back)) for d in derr])
    A = derr_e.jacobian(e).applyfunc(sp.expand)
    residual = sp.expand(derr_e - A * sp.Matrix(e))
    return A, residual


def error_matrix(law: Law = package_law) -> sp.Matrix:
    """The 4x4 error matrix (state ``q - y, dq - dy, q - qh, dq - vh``) derived from ``law``."""
    return _derive(law)[0]


def hurwitz_minors(coeffs) -> list:
    """Leading principal minors of the Hurwitz matrix of ``s^n + a1 s^(n-1) + ... + an``."""
    a = [sp.Integer(1), *coeffs]
    n = len(coeffs)
    H = sp.Matrix(n, n, lambda i, j: a[2 * j - i + 1] if 0 <= 2 * j - i + 1 <= n else 0)
    return [sp.factor(H[:m, :m].det()) for m in range(1, n + 1)]


def _hurwitz_conditions(charpoly):
    """``(factors, minors, conditions)``: each factor's Hurwitz minors, and the gains they make positive.

    ``conditions`` is the list of expressions that must be > 0, reduced: a minor ``m_k`` whose
    quotient by ``m_{k-1}`` is simpler is replaced by that quotient (``m_{k-1} > 0`` given).
    """
    _, facs = sp.factor_list(sp.nsimplify(sp.expand(charpoly), rational=True), _s)
    factors, minors, conds = [], [], []
    for fac, mult in facs:
        p = sp.Poly(fac, _s)
        lc = p.LC()
        coeffs = [sp.factor(c / lc) for c in p.all_coeffs()[1:]]
        m = hurwitz_minors(coeffs)
        factors.append((sp.factor(fac / lc), mult))
        minors.append(m)
        conds.append(lc)  # the leading coefficient's sign is irrelevant only if it is constant
        prev = sp.Integer(1)
        for mk in m:
            conds.append(sp.factor(mk / prev))
            prev = mk
    conds = [c for c in conds if not (c.is_number and c > 0)]
    return factors, minors, conds


def _nonzero_assignment(expr, symbols, values=(1, 2, -1)):
    """A small integer assignment of ``symbols`` where ``expr`` is nonzero (found by substitution)."""
    symbols = sorted(symbols, key=sp.default_sort_key)
    for vals in itertools.product(values, repeat=len(symbols)):
        sub = dict(zip(symbols, vals, strict=True))
        if sp.simplify(expr.subs(sub)) != 0:
            return sub
    return None  # pragma: no cover - expr would be zero on a grid of 3^n points and nonzero


def theorem2_error_dynamics(law: Law = package_law) -> ClaimResult:
    """Theorem 2 via the error system of ``law`` and Routh-Hurwitz (default: the package's law (4))."""
    A, residual = _derive(law)
    axes_ok = True
    if law is package_law:  # the package's law is per axis: axis 2 must give the same error system
        A2, residual2 = _derive(_package_law_axis2)
        axes_ok = is_zero(A2 - A) and is_zero(residual2 - residual)
    nonzero = [r for r in residual if r != 0]
    lti = not nonzero and not (A.free_symbols - set(GAINS))   # constant in time and state
    charpoly = sp.factor((_s * sp.eye(4) - A).det())
    factors, minors, conds = _hurwitz_conditions(charpoly)
    gains_ok = lti and sorted(conds, key=sp.default_sort_key) == sorted(GAINS, key=sp.default_sort_key)
    # the package's numeric matrix (Gains.eigenvalues, decay rates) is this one
    from ..controller import error_dynamics_matrix

    gains = np.random.default_rng(2).uniform(0.1, 5.0, size=(20, 4))
    num_dev = np.inf
    if lti:
        f = sp.lambdify(GAINS, A, "numpy")
        num_dev = max(float(np.max(np.abs(np.array(f(*g), dtype=float) - error_dynamics_matrix(*g))))
                      for g in gains)
    # fold is 1-Lipschitz: on each half copy it is affine with slope +-1, so |q - y| <= |q_inf - y_inf|
    ka, xa, L = sp.Symbol("k", integer=True), sp.Symbol("a", real=True), forms.L
    slopes = {
        sp.diff(on_open_interval(forms.fold(2 * L * (ka + xa), L), xa, lo, hi), xa) / (2 * L)
        for lo, hi in ((0, sp.Rational(1, 2)), (sp.Rational(1, 2), 1))
    }
    ok = bool(axes_ok and lti and gains_ok and num_dev == 0.0 and slopes == {1, -1})
    fac_text = " ".join(f"({sp.sstr(fa)})" + (f"^{m}" if m > 1 else "") for fa, m in factors)
    if lti:
        e_text = f"with sigma^2 = 1 the errors (q-y, dq-dy, q-qh, dq-vh) obey e' = A e exactly (residual 0, A " \
                 f"constant); det(sI - A) = {fac_text}; Hurwitz minors of the factors {minors}"
        e_text += (", so Hurwitz iff every gain > 0" if gains_ok
                   else f", so Hurwitz iff {' > 0, '.join(map(sp.sstr, conds))} > 0, not iff every gain > 0")
    else:
        extra = sorted(map(str, A.free_symbols - set(GAINS)))
        e_text = ("the errors (q-y, dq-dy, q-qh, dq-vh) do not obey an LTI system: e' - A e = "
                  f"{sp.sstr(list(residual))} with A = d e'/d e"
                  + (f" (A has symbols {extra} besides the gains)" if extra else ""))
    evidence = (
        e_text + f"; fold has slopes {sorted(slopes)}, so |q - y| <= |q_inf - y_inf| carries the limit to P; "
        + ("A equals controller.error_dynamics_matrix" if num_dev == 0.0
           else "A differs from controller.error_dynamics_matrix")
        + ("" if axes_ok else "; axis 2 of controller_function gives another error system")
        + "; note: (4c) is printed 'q_hat_2 = ...' without the dot"
    )
    kw = {}
    if not ok:
        kw = _counterexample(A, residual, lti, gains_ok)
        kw["correction"] = ("the law (4) as printed, as billiard_unfolding.controller.controller_function "
                            "implements it")
        kw["correction_verified"] = bool(law is not package_law and default_holds(theorem2_error_dynamics))
    return ClaimResult(
        id="theorem2_error_dynamics",
        equation="(4), Theorem 2",
        statement=(
            "with controller (4) and l_{j,1}, l_{j,2}, k_{j,1}, k_{j,2} > 0, q - y -> 0 and "
            "dq_inf - dy_inf -> 0"
        ),
        verdict="holds" if ok else "fails",
        evidence=evidence,
        residual=sp.sstr(list(residual)) if nonzero else "0",
        **kw,
    )


def _counterexample(A, residual, lti, gains_ok) -> dict:
    """A numeric case where the error system of a wrong law is not LTI, or not Hurwitz for gains > 0."""
    if not lti:
        r = next(r for r in residual if r != 0)
        sub = _nonzero_assignment(r, r.free_symbols)
        return {"counterexample": {
            "point": {str(k): v for k, v in sub.items()},
            "printed": float(r.subs(sub)), "expected": 0.0,
            "note": f"e' - A e = {sp.sstr(r)} there: the errors depend on more than themselves"}}
    f = sp.lambdify(GAINS, A, "numpy")

    def worst(g):
        return float(np.max(np.linalg.eigvals(np.array(f(*g), dtype=float)).real))

    for g in itertools.product((0.5, 1.0, 2.0), repeat=4):   # gains > 0 that do not stabilise
        if (lam := worst(g)) >= 0:
            return {"counterexample": {
                "point": dict(zip(map(str, GAINS), g, strict=True)), "printed": lam, "expected": "< 0",
                "note": f"all gains > 0 but the largest real part of an eigenvalue of A is {lam:.3g}"}}
    for g in itertools.product((-1.0, 0.5, 2.0), repeat=4):  # a gain <= 0 that stabilises
        if min(g) <= 0 and (lam := worst(g)) < 0:
            return {"counterexample": {
                "point": dict(zip(map(str, GAINS), g, strict=True)), "printed": lam, "expected": ">= 0",
                "note": f"a gain is <= 0 but A is Hurwitz (largest real part {lam:.3g})"}}
    return {"counterexample": {"point": {}, "printed": None, "expected": None,  # pragma: no cover
                               "note": "Hurwitz conditions differ from 'every gain > 0' off the search grid"}}


CLAIMS = (theorem2_error_dynamics,)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
