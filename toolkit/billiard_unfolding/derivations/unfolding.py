"""Claim on the unfolding recursion of Section 3: the matrices A_R, A_T, A_L, A_B and Remark 2.

Run ``python -m billiard_unfolding.derivations.unfolding`` to print the verdict.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from . import forms
from ._claim import ClaimResult, is_zero

__all__ = ["CLAIMS", "reflection_matrices", "unfold_recursion"]

_WALL_AXIS = {"R": 0, "L": 0, "T": 1, "B": 1}


def _edge_point(wall: str, s) -> sp.Matrix:
    """A generic point of the edge ``wall`` of P (homogeneous), ``s`` along the edge."""
    L1, L2 = forms.L1, forms.L2
    return {"R": sp.Matrix([L1, s, 1]), "L": sp.Matrix([0, s, 1]),
            "T": sp.Matrix([s, L2, 1]), "B": sp.Matrix([s, 0, 1])}[wall]


def unfold_recursion(times, y, impacts, matrices, order: str = "right"):
    """The Section 3 construction applied to samples ``y`` (in P) at ``times``.

    ``impacts`` is a list of ``(tau_k, wall)``; ``matrices(wall)`` a numeric 3x3 array.
    ``order="right"`` is the corrected recursion ``M_k = M_{k-1} A_{w_k}``; ``"left"`` the
    printed one ``y^(k,h) = A_{w_k} y^(k-1,h)`` (``M_k = A_{w_k} M_{k-1}``). Returns ``y_inf``.
    """
    mats = {w: np.asarray(matrices(w), dtype=float) for w in "RTLB"}
    Ms = [np.eye(3)]
    for _, w in impacts:
        Ms.append(Ms[-1] @ mats[w] if order == "right" else mats[w] @ Ms[-1])
    k = np.searchsorted([tau for tau, _ in impacts], np.asarray(times, dtype=float), side="left")
    yh = np.concatenate([np.asarray(y, dtype=float), np.ones((len(k), 1))], axis=1)
    out = np.einsum("nij,nj->ni", np.stack(Ms)[k], yh)[:, :2]
    return out


def _recursion_check(A, order):
    """Edge jumps of ``A`` (symbolic), its fixed lines, and the recursion's deviation on the paper's reference."""
    s = sp.Symbol("s", real=True)
    x, yv = sp.symbols("x y", real=True)
    fixed, jump = {}, {}
    for w in "RTLB":
        M = A(w)
        axis = _WALL_AXIS[w]
        sol = sp.solve(sp.Eq((M * sp.Matrix([x, yv, 1]))[axis], (x, yv)[axis]), (x, yv)[axis])
        fixed[w] = sol[0] if sol else None
        jump[w] = [sp.simplify(c) for c in list(M * _edge_point(w, s) - _edge_point(w, s))[:2]]
    from ..reference import FreeBallReference
    from ..tables import Table

    tab = Table(3.0, 1.0)
    ref = FreeBallReference(tab, [1.0, 0.0], [1.0, 0.2])
    t = np.linspace(0.0, 20.0, 4001)
    imp = ref.impacts(20.0)
    got = unfold_recursion(t, ref.y(t), imp, lambda w: np.array(A(w, tab.L1, tab.L2), dtype=float), order)
    # the line y0 + v t that a free ball unfolds to (Section 3), independent of the package's y_inf
    line = np.array([1.0, 0.0]) + np.outer(t, [1.0, 0.2])
    dev = float(np.max(np.abs(got - line)))
    k = int(np.argmax(np.max(np.abs(got - line), axis=1) > 1e-9)) if dev > 1e-9 else None
    return fixed, jump, dev, (t, got, line, imp, ref, k)


def reflection_matrices(A=forms.A_printed, order: str = "left") -> ClaimResult:
    """A_R, A_T, A_L, A_B reflect about the edges and the recursion gives a C^1 y_inf.

    ``A(wall, L1, L2)`` defaults to the printed matrices, ``order`` to the printed left
    multiplication ``y^(k,h) = A_{w_k} y^(k-1,h)``.
    """
    fixed, jump, dev, (t, _got, _line, imp, ref, k) = _recursion_check(A, order)
    jumps_ok = all(all(c == 0 for c in jump[w]) for w in "RTLB")
    holds = jumps_ok and dev < 1e-9
    evidence = (
        "the matrices fix the lines "
        + ", ".join(f"{'x' if _WALL_AXIS[w] == 0 else 'y'} = {fixed[w]} ({w})" for w in "RTLB")
        + ("" if jumps_ok else ", not the edges")
        + "; an edge point moves by "
        + ", ".join(f"{jump[w][_WALL_AXIS[w]]} ({w})" for w in "RTLB")
        + f"; on the paper's reference (a free ball, y_inf = (1 + t, 0.2 t)) the {order} recursion is off "
        f"by up to {dev:.2f}"
        + ("; note: the cases test y(t_1) instead of y(tau_1) (and a velocity at the impact instant)"
           if A is forms.A_printed else "")
    )
    kw = {}
    if not holds:
        # first impact after which the recursion leaves the line
        n = int(np.searchsorted([tau for tau, _ in imp], t[k], side="left")) if k is not None else 1
        tau, w1 = imp[max(n - 1, 0)]
        y_tau = ref.y(np.array(tau))
        before = np.array([1.0, 0.0]) + tau * np.array([1.0, 0.2])
        # the recursion's matrix just after the impact, applied to y(tau): continuity needs y_inf(tau)
        after = unfold_recursion(np.array([tau + 1e-12]), y_tau.reshape(1, 2), imp,
                                 lambda w: np.array(A(w, 3.0, 1.0), dtype=float), order)[0]
        kw["counterexample"] = {
            "point": {"L1": 3.0, "L2": 1.0, "tau_1": tau, "wall": w1, "y(tau_1)": y_tau.tolist()},
            "printed": after.tolist(),
            "expected": before.tolist(),
            "note": f"paper's reference: y_inf jumps from ({before[0]:g}, {before[1]:g}) to "
                    f"({after[0]:g}, {after[1]:g}) at the impact on {w1} at t = {tau:g}, so it is not even "
                    "continuous",
        }
        kw["correction"] = (
            "A_R, A_T, A_L, A_B with offsets 2L1, 2L2, 0, 0 (x -> 2L1 - x, y -> 2L2 - y, x -> -x, y -> -y), "
            "and y_inf = M_k y with M_k = M_{k-1} A_{w_k}, w_k the wall of P hit at tau_k (right "
            "multiplication; equivalently left multiplication by the reflection about the current copy's "
            "edge); then y_inf and dy_inf are continuous at every tau_k (Remark 2)")
        kw["correction_verified"] = _correction_ok()
    return ClaimResult(
        id="reflection_matrices",
        equation="Sec. 3, A_R, A_T, A_L, A_B; Remark 2",
        statement=(
            "A_R = [[-1,0,L1],[0,1,0],[0,0,1]], A_T = [[1,0,0],[0,-1,L2],[0,0,1]], A_L = [[-1,0,-L1],...], "
            "A_B = [[1,0,0],[0,-1,-L2],...] reflect about the edges R, T, L, B, and y^(k,h) = A_{w_k} "
            "y^(k-1,h) "
            "gives a continuously differentiable y_inf"
        ),
        verdict="holds" if holds else "fails",
        evidence=evidence,
        residual="0" if holds else str({w: jump[w] for w in "RTLB"}) + f", recursion off by {dev:.3g}",
        **kw,
    )


def _correction_ok() -> bool:
    """The corrected matrices and right multiplication: edges fixed, involutions, C^1 for any affine M,
    the paper's reference unfolded onto its line, and the package's y_inf equal to it."""
    s = sp.Symbol("s", real=True)
    m = sp.Matrix(3, 3, lambda i, j: sp.Symbol(f"m{i}{j}", real=True) if i < 2 else (1 if j == 2 else 0))
    v = sp.Matrix(sp.symbols("v1 v2", real=True))
    ok = True
    for w in "RTLB":
        A = forms.A_reflection(w)
        p = _edge_point(w, s)
        Jw = A[:2, :2]
        ok = ok and is_zero(A * p - p) and is_zero(Jw * Jw - sp.eye(2))
        ok = ok and is_zero(m * A * p - m * p)                         # position continuous
        ok = ok and is_zero(m[:2, :2] * Jw * (Jw * v) - m[:2, :2] * v)  # velocity continuous
        ok = ok and is_zero(A * A - sp.eye(3))                         # reflection (involution)
    _, _, dev, (t, got, _line, _imp, ref, _) = _recursion_check(forms.A_reflection, "right")
    return bool(ok and dev < 1e-9 and np.max(np.abs(ref.y_inf(t) - got)) < 1e-9)


CLAIMS = (reflection_matrices,)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
