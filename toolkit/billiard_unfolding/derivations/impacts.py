"""Claims on the impacts: the reflection law (1a)/(1b) and the unfolded dynamics (2).

Run ``python -m billiard_unfolding.derivations.impacts`` to print the verdicts.
"""

from __future__ import annotations

import sympy as sp

from . import forms
from ._claim import ClaimResult, failed_checks, is_zero, on_open_interval, refutation, residual_text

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


def sigma_dynamics() -> ClaimResult:
    """(2): ddq_inf = sigma(q_inf) u with q_inf = unfold(q, copy), and dq_inf has no jumps."""
    t = sp.Symbol("t", real=True)
    q = sp.Function("q")(t)
    u = sp.Function("u")(t)
    checks = {}
    for name, j in (("even", 2 * _k), ("odd", 2 * _k + 1)):
        # inside copy j the unfolded position is unfold(q(t), j); (1c) gives q'' = u
        qinf = forms.unfold(q, j, _L)
        acc = sp.diff(qinf, t, 2).subs(sp.Derivative(q, (t, 2)), u)
        sig = on_open_interval(forms.sigma(forms.unfold(_L * _a, j, _L), _L), _a, 0, 1)
        checks[f"(2) in {name} copies"] = is_zero(acc - sig * u)
    # no jumps: crossing the shared edge of copies j and j +- 1, with p = (-1)^j, p^2 = 1
    p, v, j = sp.Symbol("p"), sp.Symbol("v", real=True), forms.J

    def unf(qq, jj, sign):  # unfold written with p for (-1)^j, sign = (-1)^(jj - j)
        return (jj + (1 - sign * p) / 2) * _L + sign * p * qq

    def red(e):
        return sp.expand(sp.rem(sp.Poly(sp.expand(e), p), sp.Poly(p**2 - 1, p)).as_expr())

    right_edge = (1 + p) / 2 * _L   # q at the edge x = (j+1)L: L for even j, 0 for odd j
    left_edge = (1 - p) / 2 * _L    # q at the edge x = jL
    checks["position continuous j -> j+1"] = red(unf(right_edge, j, 1) - unf(right_edge, j + 1, -1)) == 0
    checks["position continuous j -> j-1"] = red(unf(left_edge, j, 1) - unf(left_edge, j - 1, -1)) == 0
    checks["edge reached at x = (j+1)L"] = red(unf(right_edge, j, 1) - (j + 1) * _L) == 0
    # velocity: in copy j, dq_inf = (-1)^j dq; the impact flips dq and the copy parity together
    checks["dq_inf continuous"] = red((-p) * (-v) - p * v) == 0
    ok = all(checks.values())
    return ClaimResult(
        id="sigma_dynamics",
        equation="(2)",
        statement="ddq_inf_j = sigma_j(q_inf_j) u_j for almost all t, and dq_inf has no jumps at impacts",
        verdict="holds" if ok else "fails",
        evidence=(
            "in copy j = 2k / 2k+1, d2/dt2 unfold(q, j) - sigma(unfold(q, j)) u = 0 (sigma = +1 / -1 "
            "proved on "
            "the open copy); at a shared edge unfold(q_edge, j) = unfold(q_edge, j+-1) and "
            "(-1)^(j+1) (-v) - (-1)^j v = 0 (the copy flips exactly when the normal velocity does)"
        ),
        **failed_checks(checks),
    )


CLAIMS = (impact_law, sigma_dynamics)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
