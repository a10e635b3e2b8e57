"""Claims on the impacts: the reflection law (1a)/(1b) and the unfolded dynamics (2).

Run ``python -m billiard_unfolding.derivations.impacts`` to print the verdicts.
"""

from __future__ import annotations

import sympy as sp

from . import forms
from ._claim import ClaimResult, failed_checks, on_open_interval, refutation, residual_text

__all__ = ["CLAIMS", "impact_law", "impact_laws_printed", "sigma_dynamics"]

_k = sp.Symbol("k", integer=True)
_a = sp.Symbol("a", real=True)
_L = forms.L


def impact_laws_printed(v1, v2) -> dict:
    """(1a), (1b) as printed: ``{name: (velocity after, normal of the wall)}``."""
    return {"(1a) T/B": (sp.Matrix([v1, -v2]), sp.Matrix([0, 1])),
            "(1b) R/L": (sp.Matrix([-v1, v2]), sp.Matrix([1, 0]))}


def impact_law(laws=impact_laws_printed) -> ClaimResult:
    """(1a)/(1b): the speed is kept, the normal component flips, the tangential one is kept."""
    v1, v2 = sp.symbols("v1 v2", real=True)
    v = sp.Matrix([v1, v2])
    laws = laws(v1, v2)
    residuals = []
    for vp, n in laws.values():
        t = sp.Matrix([-n[1], n[0]])
        residuals += [
            sp.expand(vp.dot(vp) - v.dot(v)),          # speed kept
            sp.expand(vp.dot(n) + v.dot(n)),            # normal component flips
            sp.expand(vp.dot(t) - v.dot(t)),            # tangential component kept
            *(vp - (sp.eye(2) - 2 * n * n.T) * v),      # = mirror reflection about the edge
        ]
    ok = all(r == 0 for r in residuals)
    kw = {"residual": "0"} if ok else refutation(next(r for r in residuals if r != 0), "the law's residual",
                                                  impact_law, "impact law (1a), (1b)")
    if not ok:
        kw["residual"] = residual_text(residuals)
    return ClaimResult(
        id="impact_law",
        equation="(1a), (1b)",
        statement="at an impact the normal velocity component changes sign and the tangential one is kept, "
                  "so the speed is kept",
        verdict="holds" if ok else "fails",
        evidence=f"for both walls: |v+|^2 - |v-|^2, v+.n + v-.n, v+.t - v-.t, v+ - (I - 2 n n^T) v- = "
                 f"{residual_text(residuals)}",
        **kw,
    )


def sigma_dynamics(sigma=forms.sigma, unfold=forms.unfold) -> ClaimResult:
    """(2): ddq_inf = sigma(q_inf) u with q_inf = unfold(q, copy), and dq_inf has no jumps.

    ``sigma`` and ``unfold`` (one axis) default to :mod:`.forms`.
    """
    t = sp.Symbol("t", real=True)
    q = sp.Function("q")(t)
    u = sp.Function("u")(t)
    qq, v = sp.Symbol("qq", real=True), sp.Symbol("v", real=True)
    checks = {}
    for name, j in (("even", 2 * _k), ("odd", 2 * _k + 1)):
        # inside copy j the unfolded position is unfold(q(t), j); (1c) gives q'' = u
        qinf = unfold(q, j, _L)
        acc = sp.diff(qinf, t, 2).subs(sp.Derivative(q, (t, 2)), u)
        sig = on_open_interval(sigma(unfold(_L * _a, j, _L), _L), _a, 0, 1)
        checks[f"(2) in {name} copies"] = sp.simplify(acc - sig * u).subs(u, sp.Symbol("u", real=True))
        # the shared edge x = (j+1)L of copies j and j+1: the point q_e of P that copy j puts there
        q_e = sp.solve(unfold(qq, j, _L) - (j + 1) * _L, qq)
        if len(q_e) != 1:
            checks[f"one point of P on the edge (j+1)L, {name} j"] = False
            continue
        q_e = sp.simplify(q_e[0])
        checks[f"q_e(q_e - L) (q_e is a wall of P), {name} j"] = sp.expand(q_e * (q_e - _L))
        checks[f"unfold(q_e, j+1) - (j+1)L (no jump), {name} j"] = sp.simplify(unfold(q_e, j + 1, _L) - (j + 1) * _L)
        # velocity: dq_inf = (d unfold/dq) dq; at the impact dq -> -dq as the copy goes j -> j+1
        slope = [sp.simplify(sp.diff(unfold(qq, jj, _L), qq)) for jj in (j, j + 1)]
        checks[f"dq_inf after - before, {name} j"] = sp.simplify(slope[1] * (-v) - slope[0] * v)
    res = [c for c in checks.values() if not isinstance(c, bool)]
    ok = all(v is True or (not isinstance(v, bool) and v == 0) for v in checks.values())
    return ClaimResult(
        id="sigma_dynamics",
        equation="(2)",
        statement="ddq_inf_j = sigma_j(q_inf_j) u_j for almost all t, and dq_inf has no jumps at impacts",
        verdict="holds" if ok else "fails",
        evidence=(
            "in copy j = 2k / 2k+1: d2/dt2 unfold(q, j) - sigma(unfold(q, j)) u (sigma decided on the open "
            "copy); at the shared edge x = (j+1)L: the point q_e of P there is a wall, unfold(q_e, j+1) - "
            "(j+1)L, and (d unfold_{j+1}/dq) (-v) - (d unfold_j/dq) v (the copy flips exactly when the "
            f"normal velocity does): {residual_text(res)}"
        ),
        **failed_checks(checks),
    )


CLAIMS = (impact_law, sigma_dynamics)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
