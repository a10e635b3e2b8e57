"""Claim on the data of Section 5 (the example of application).

Run ``python -m billiard_unfolding.derivations.example`` to print the verdict.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from . import forms
from ._claim import ClaimResult, is_zero, residual_text
from .error_dynamics import GAINS, error_matrix

__all__ = ["CLAIMS", "PRINTED", "example_data"]

#: Section 5 as printed (the gains line is garbled: "l11 = l12 = l = 2, 1 = l22 = 1", same for k)
PRINTED = {
    "L": (3, 1),
    "reference_start": (1, 0),
    "reference_velocity": (1, sp.Rational(1, 5)),
    "y_inf": lambda t: (t + 1, sp.Rational(1, 5) * t),
    "q0": (1, 2),
    "dq0": (-1, 1),
}


def example_data(data=None) -> ClaimResult:
    """Sec. 5: the initial states lie in P and y_inf(t) = [t + 1, 0.2 t] is the stated reference.

    ``data`` defaults to :data:`PRINTED` (the same keys).
    """
    printed_data = data is None
    data = PRINTED if data is None else data
    t = sp.Symbol("t", real=True)
    L1, L2 = data["L"]
    y0, v = sp.Matrix(data["reference_start"]), sp.Matrix(data["reference_velocity"])
    # the reference: an unforced ball from y0 with velocity v unfolds to the line y0 + v t
    y_inf = sp.Matrix(data["y_inf"](t))
    ref_res = (y_inf - (y0 + v * t)).applyfunc(sp.expand)
    ref_ok = is_zero(y_inf - (y0 + v * t)) and is_zero(sp.diff(y_inf, t, 2))
    start_in_P = 0 <= y0[0] <= L1 and 0 <= y0[1] <= L2
    q0 = data["q0"]
    q0_in_P = 0 <= q0[0] <= L1 and 0 <= q0[1] <= L2
    outside = [(j, q0[j], (L1, L2)[j]) for j in (0, 1) if not 0 <= q0[j] <= (L1, L2)[j]]
    # correction (the scenario 'paper' of the user guide): q_inf(0) = (1, 2) in P_{0,2}, so q(0) = fold(1, 2) = (1, 0)
    qinf0 = sp.Matrix(PRINTED["q0"])
    fold0 = forms.per_axis(forms.fold, qinf0, (L1, L2))
    copy0 = forms.per_axis(forms.copy_index, qinf0, (L1, L2))
    back = forms.per_axis(forms.unfold, fold0, copy0, (L1, L2))
    corr_ok = list(fold0) == [1, 0] and list(copy0) == [0, 2] and is_zero(back - qinf0)
    # all gains 1: the error system is Hurwitz (Theorem 2): double roots -1/2 +- i sqrt(3)/2
    A1 = error_matrix().subs(dict.fromkeys(GAINS, 1))
    eig = sp.roots(sp.factor(A1.charpoly().as_expr()))
    corr_ok = corr_ok and all(sp.re(e) < 0 for e in eig)
    # and the package's canonical scenario is this reading
    from ..scenario import paper_example

    s = paper_example()
    tt = np.linspace(0.0, 100.0, 11)
    f = sp.lambdify(t, y_inf, "numpy")
    sym_ref = np.array([np.ravel(f(x)) for x in tt], dtype=float)
    ref_dev = float(np.max(np.abs(sym_ref - s.reference.y_inf(tt))))
    corr_ok = bool(
        corr_ok
        and np.allclose(s.q0, [float(c) for c in fold0])
        and np.allclose(s.q0_inf, [float(c) for c in qinf0])
        and tuple(s.copy0) == tuple(int(c) for c in copy0)
        and np.allclose(s.gains.vector(), 1.0)
        and ref_dev == 0.0
    )
    ok = bool(ref_ok and start_in_P and q0_in_P)
    evidence = (
        f"y_inf(t) - (y0 + v t) = {residual_text(list(ref_res))}"
        + (" (reference part holds)" if ref_ok else " (the reference is not the free ball's line)")
        + (f"; y0 = {tuple(y0)} is in P" if start_in_P else f"; y0 = {tuple(y0)} is outside P")
        + (f"; q(0) = {tuple(q0)} is in P = [0, {L1}] x [0, {L2}]" if q0_in_P else
           f"; but q(0) = {tuple(q0)} is outside P = [0, {L1}] x [0, {L2}]")
        + ("; the gain list is not a well-formed assignment; the observer initial state is printed with dots "
           "instead of hats" if printed_data else "")
    )
    kw = {}
    if not ok:
        j, val, side = outside[0] if outside else (0, q0[0], L1)
        kw = {
            "counterexample": {
                "point": {"L1": float(L1), "L2": float(L2), "q0": [float(c) for c in q0]},
                "printed": {"q0_in_P": bool(q0_in_P)},
                "expected": {"q0_in_P": True},
                "note": f"q{j + 1}(0) = {val} " + (f"> L{j + 1} = {side}" if val > side else "< 0"),
            },
            "correction": (
                "read q(0) = (1, 2) as the unfolded q_inf(0) in copy P_{0,2}: the ball starts in P at "
                "fold(1, 2) = (1, 0) with dq_inf(0) = (-1, 1), all eight gains 1 (the scenario 'paper', "
                "paper_example()); then all data are consistent and the error system is Hurwitz"),
            "correction_verified": corr_ok,
        }
    return ClaimResult(
        id="example_data",
        equation="Sec. 5",
        statement=(
            "L1 = 3, L2 = 1, reference from (1, 0) with velocity (1, 0.2), y_inf(t) = [t + 1, 0.2 t]; "
            "gains 'l11 = l12 = l = 2, 1 = l22 = 1' (same for k); q1(0) = 1, q2(0) = 2, dq(0) = (-1, 1)"
        ),
        verdict="holds" if ok else "fails",
        evidence=evidence,
        residual="0" if ok else "; ".join(f"q{j + 1}(0) - L{j + 1} = {val - side}" if val > side
                                          else f"q{j + 1}(0) = {val} < 0" for j, val, side in outside)
        if outside else residual_text(list(ref_res)),
        **kw,
    )


CLAIMS = (example_data,)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
