"""Claims of Section 4 on the torus: the map (5), Lemma 1, Lemma 2, Proposition 1, the geodesic remark.

Trigonometric identities are proved by writing ``c_j = cos(pi q_j / L_j)``,
``s_j = sin(pi q_j / L_j)`` and reducing polynomials modulo ``c_j^2 + s_j^2 - 1``
(:func:`reduce_cos_sin`), which is exact and fast.

Run ``python -m billiard_unfolding.derivations.torus`` to print the verdicts.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
import sympy as sp

from . import forms
from ._claim import ClaimResult, default_holds, is_zero, on_open_interval, reduce_cos_sin, refutation, residual_text

__all__ = [
    "CLAIMS",
    "geodesic_curvature_numerator",
    "lemma1_implicit",
    "lemma2_local_bijection",
    "prop1_global_bijection",
    "prop1_inverse",
    "torus_geodesic",
    "torus_map",
]

Q1, Q2, L1, L2 = forms.Q1, forms.Q2, forms.L1, forms.L2
c1, s1, c2, s2 = sp.symbols("c1 s1 c2 s2", real=True)
_PAIRS = ((c1, s1), (c2, s2))
_Rs, _rs = sp.symbols("R r", positive=True)
_x, _y, _z = sp.symbols("x y z", real=True)


def _to_cs(expr):
    """Replace ``cos/sin(pi q_j / L_j)`` by ``c_j, s_j``."""
    return expr.xreplace({
        sp.cos(sp.pi * Q1 / L1): c1, sp.sin(sp.pi * Q1 / L1): s1,
        sp.cos(sp.pi * Q2 / L2): c2, sp.sin(sp.pi * Q2 / L2): s2,
    })


def _torus_cs(R=_Rs, r=_rs) -> sp.Matrix:
    """(5) in terms of ``c_j, s_j`` and the radii."""
    rho = R + r * c2
    return sp.Matrix([rho * c1, rho * s1, r * s2])


def _numeric_point(q, L=(3.0, 1.0)):
    f = sp.lambdify((Q1, Q2, L1, L2), forms.torus(), "numpy")
    return np.array(f(q[0], q[1], *L), dtype=float).ravel()


# ---------------------------------------------------------------- torus map (5)
def _least_period(X, q, L):
    """The least period of ``X`` in ``q``: ``2 pi / k`` when every cos/sin argument is ``k q + ...``."""
    ks = {sp.simplify(sp.diff(f.args[0], q)) for f in X.atoms(sp.cos, sp.sin) if f.args[0].has(q)}
    ks.discard(0)
    return sp.simplify(2 * sp.pi / ks.pop()) if len(ks) == 1 else None


def torus_map(torus=forms.torus) -> ClaimResult:
    """(5) with r = L2 / 2pi, R = L1 / 2pi is periodic with the P4 lattice; R > r iff L1 > L2."""
    X = torus()
    diffs = [*(torus(Q1 + 2 * L1, Q2) - X).applyfunc(sp.expand), *(torus(Q1, Q2 + 2 * L2) - X).applyfunc(sp.expand)]
    per = is_zero(sp.Matrix(diffs))
    periods = (_least_period(X, Q1, L1), _least_period(X, Q2, L2))
    least = periods == (2 * L1, 2 * L2)
    R, r = forms.radii()
    d = sp.Symbol("d", positive=True)
    radii_ok = bool(sp.factor((R - r).subs(L1, L2 + d)).is_positive and sp.factor((R - r).subs(L2, L1 + d)).is_negative)
    # scale factors of (5): |dX/dq2|^2 (a note: (5) is not an isometry)
    Jq = X.jacobian([Q1, Q2])
    e22 = sp.simplify(reduce_cos_sin(_to_cs((Jq[:, 1].T * Jq[:, 1])[0]), _PAIRS))
    ok = bool(per and least and radii_ok)
    kw = {} if ok else refutation(next((e for e in diffs if not is_zero(e)), sp.Integer(1)),
                                  "X(q + period) - X(q)", torus_map, "map (5)")
    return ClaimResult(
        id="torus_map",
        equation="(5)",
        statement="x, y, z of (5) with r = L2/(2 pi), R = L1/(2 pi) parametrize a torus from P4 (or P_inf); "
                  "R > r when L1 > L2",
        verdict="holds" if ok else "fails",
        evidence=(
            f"X(q1 + 2L1, q2) - X and X(q1, q2 + 2L2) - X = {residual_text(diffs)}, least periods "
            f"{sp.sstr(periods[0])}, {sp.sstr(periods[1])} (the P4 lattice: {least}); "
            f"R - r = {sp.factor(R - r)}, so R > r iff L1 > L2 ({radii_ok}); note: (5) is not an isometry "
            f"(|dX/dq2|^2 = {e22})"
        ),
        residual=residual_text(diffs),
        **kw,
    )


def _implicit_converse(g):
    """``(ok, text)``: every zero of ``g`` is a point X(theta) of (5) when R > r > 0.

    Computed from ``g``: with ``rho^2 = x^2 + y^2`` it must depend on x, y through rho only;
    each factor of ``g(rho, z)`` is either > 0 for R > r (``R = r + d``) or a circle of the
    (rho, z) plane (Hessian a multiple of I, negative at its centre) that contains the image
    circle ``(R + r c2, r s2)`` of (5), hence equals it; then ``rho >= R - r > 0`` gives
    ``(x, y) = rho (cos theta1, sin theta1)``.
    """
    rho = sp.Symbol("rho", nonnegative=True)
    g_rho = sp.expand(sp.expand(g).subs(_y**2, rho**2 - _x**2))
    if g_rho.has(_x):
        return False, "g is not a function of x^2 + y^2 (not a surface of revolution about the z axis)"
    d = sp.Symbol("d", positive=True)  # R = r + d > r
    _, facs = sp.factor_list(g_rho)
    circles, positive, other = [], [], []
    for f, _m in facs:
        if not f.has(rho) and not f.has(_z):
            continue
        if sp.expand(f.subs(_Rs, _rs + d)).is_positive:
            positive.append(f)
            continue
        H = sp.hessian(f, (rho, _z))
        centre = sp.solve([sp.diff(f, rho), sp.diff(f, _z)], [rho, _z], dict=True)
        on_image = reduce_cos_sin(sp.expand(f.subs({rho: _Rs + _rs * c2, _z: _rs * s2})), _PAIRS) == 0
        circle = (H.is_diagonal() and H[0, 0] == H[1, 1] and H[0, 0].is_positive and len(centre) == 1
                  and sp.expand(f.subs(centre[0]).subs(_Rs, _rs + d)).is_negative)
        (circles if circle and on_image else other).append(f)
    rho_pos = bool(sp.expand((_rs + d) - _rs).is_positive)  # rho >= R - r = d > 0 on the circle
    ok = bool(circles and not other and rho_pos)
    text = (f"g(rho, z) = {sp.sstr(sp.factor(g_rho))}: factors > 0 for R > r: {len(positive)}, circles "
            f"through the image of (5): {len(circles)}, other factors: {len(other)}")
    return ok, text


def _torus_cs_of_L():
    R, r = forms.radii()
    return _torus_cs(R, r)


# ---------------------------------------------------------------------- Lemma 1
def lemma1_implicit(g=forms.torus_implicit_printed) -> ClaimResult:
    """Lemma 1: the polynomial ``g`` (default: as printed) vanishes exactly on the image of (5)."""
    g_given = g(_x, _y, _z, _Rs, _rs)
    g_true = forms.torus_implicit(_x, _y, _z, _Rs, _rs)
    diff = sp.factor(sp.expand(g_given - g_true))
    on_image = sp.factor(reduce_cos_sin(g(*_torus_cs(), _Rs, _rs), _PAIRS))
    converse, conv_text = _implicit_converse(g_given)
    holds = on_image == 0 and converse
    # which coefficients differ from the corrected g (computed, monomial by monomial)
    P_given = sp.Poly(sp.expand(g_given), _x, _y, _z)
    P_true = sp.Poly(sp.expand(g_true), _x, _y, _z)
    mono = sorted(set(P_given.monoms()) | set(P_true.monoms()), reverse=True)
    wrong = [(m, P_given.coeff_monomial(m), P_true.coeff_monomial(m)) for m in mono
             if sp.expand(P_given.coeff_monomial(m) - P_true.coeff_monomial(m)) != 0]

    def mname(m):
        return " ".join(f"{v}^{k}" if k > 1 else str(v) for v, k in zip("xyz", m, strict=True) if k) or "1"

    if on_image == 0:
        img_text = "g = 0 on the whole image of (5) (mod c^2 + s^2 = 1)"
    else:
        coeffs = sp.Poly(sp.expand(on_image), c1, c2, s1, s2).coeffs()
        sols = sp.solve(coeffs, [_Rs, _rs], dict=True)
        sols = [so for so in sols if all(v.is_positive is not False for v in so.values())]
        img_text = (f"on the image of (5) g = {on_image} != 0"
                    + (f" (zero on the whole image only if {', '.join(sp.sstr(so) for so in sols)})" if sols
                       else " for every R, r > 0"))
    evidence = (
        (f"g - g_corrected = {diff}: " + "; ".join(f"the {mname(m)} coefficient is {sp.sstr(a)}, must be "
                                                   f"{sp.sstr(b)}" for m, a, b in wrong) + "; ")
        if wrong else "g - g_corrected = 0; "
    ) + img_text + f"; {conv_text}"
    kw = {}
    if not holds:
        L = (3.0, 1.0)
        Rn, rn = L[0] / (2 * np.pi), L[1] / (2 * np.pi)
        fg = sp.lambdify((_x, _y, _z, _Rs, _rs), g_given)
        ft = sp.lambdify((_x, _y, _z, _Rs, _rs), g_true)
        grid = [(i * L[0] / 4, j * L[1] / 4) for i in range(8) for j in range(8)]
        # first point of the image where g is not zero (by substitution); if g vanishes on the image,
        # a zero of g off the image: a point of the z axis scaled until g changes sign
        q = next((q for q in grid if abs(fg(*_numeric_point(q, L), Rn, rn)) > 1e-9), None)
        if q is not None:
            p = _numeric_point(q, L)
            kw["counterexample"] = {
                "point": {"L1": L[0], "L2": L[1], "q": list(q), "xyz": p.tolist()},
                "printed": float(fg(*p, Rn, rn)), "expected": 0.0, "corrected": float(ft(*p, Rn, rn)),
                "note": f"X(q) is on the torus (the corrected g is {float(ft(*p, Rn, rn)):.1e} there) but "
                        f"g is {float(fg(*p, Rn, rn)):.4f}"}
        else:
            kw["counterexample"] = {"point": {"L1": L[0], "L2": L[1]}, "printed": conv_text,
                                    "expected": "zeros of g only on the image of (5)",
                                    "note": "g vanishes on the image of (5) but also elsewhere"}
        # the correction: the same two checks on the corrected g, and the package's torus_implicit is it
        image_ok = reduce_cos_sin(forms.torus_implicit(*_torus_cs(), _Rs, _rs), _PAIRS) == 0
        kw["correction"] = (
            "g = (x^2+y^2+z^2+R^2-r^2)^2 - 4R^2(x^2+y^2), i.e. the printed g with (-2R^2-2r^2) y^2; "
            "g(X(q)) = 0 identically, and for R > r > 0 g = ((rho-R)^2+z^2-r^2)((rho+R)^2+z^2-r^2), "
            "rho = sqrt(x^2+y^2), whose second factor is > 0, so g = 0 exactly on the image of (5)")
        kw["correction_verified"] = bool(image_ok and _implicit_converse(g_true)[0]
                                         and _package_matches_implicit() < 1e-9)
    return ClaimResult(
        id="lemma1_implicit",
        equation="Lemma 1",
        statement="T = {g = 0} with g = x^4 + 2x^2y^2 + 2x^2z^2 + (-2R^2-2r^2)x^2 + y^4 + r^4 + 2y^2z^2 "
                  "+ (R^2-2r^2-2)y^2 + z^4 + (2R^2-2r^2)z^2 + R^4 - 2R^2r^2",
        verdict="holds" if holds else "fails",
        evidence=evidence,
        residual=str(on_image),
        **kw,
    )


def _package_matches_implicit() -> float:
    """Largest relative deviation of the package's ``torus_implicit`` from the corrected SymPy g."""
    from ..tables import Table
    from ..torus import torus_implicit

    f = sp.lambdify((_x, _y, _z, _Rs, _rs), forms.torus_implicit(_x, _y, _z, _Rs, _rs), "numpy")
    rng = np.random.default_rng(11)
    dev = 0.0
    for L in rng.uniform(0.5, 4.0, size=(20, 2)):
        tab = Table(*L)
        p = rng.uniform(-2.0, 2.0, size=(50, 3))
        want = f(*p.T, *(L / (2 * np.pi)))
        dev = max(dev, float(np.max(np.abs(torus_implicit(tab, p) - want) / (1.0 + np.abs(want)))))
    return dev


# ---------------------------------------------------------------------- Lemma 2
def lemma2_local_bijection(torus=forms.torus) -> ClaimResult:
    """Lemma 2: the Jacobian of (5) has rank 2 everywhere (R > r > 0)."""
    X = torus()
    Jq = X.jacobian([Q1, Q2])
    G = (Jq.T * Jq).applyfunc(lambda e: reduce_cos_sin(_to_cs(sp.expand(e)), _PAIRS))
    norm2 = sp.factor(G.det())  # Gram determinant = |dX/dq1 x dX/dq2|^2 in R^3
    d = sp.Symbol("d", positive=True)
    roots = sp.solve(norm2, c2) if norm2.has(c2) else []
    only_c2 = not (norm2.free_symbols & {c1, s1, s2, Q1, Q2})
    outside = all(sp.factor((rt**2 - 1).subs(L1, L2 + d)).is_positive for rt in roots)
    at0 = norm2.subs(c2, 0).subs(L1, L2 + d)
    inside_for_short = bool(roots) and all(sp.factor((rt**2 - 1).subs(L2, L1 + d)).is_nonpositive for rt in roots)
    ok = bool(norm2 != 0 and only_c2 and outside and sp.factor(at0).is_positive)
    kw = {}
    if not ok:
        # a table with L1 > L2 and a q2 where the Gram determinant vanishes (a root c2 in [-1, 1])
        hit = None
        for Ln in ((3, 1), (3, 2), (sp.Rational(6, 5), 1), (sp.Rational(21, 20), 1)):
            sub = {L1: Ln[0], L2: Ln[1]}
            for rt in roots:
                val = sp.nsimplify(rt.subs(sub))
                if val.is_real and abs(val) <= 1:
                    hit = (Ln, val)
                    break
            if hit:
                break
        if hit is None and norm2 != 0:
            hit = ((3, 1), None)
        Ln, val = hit if hit else ((3, 1), None)
        q2 = float(Ln[1] / sp.pi * sp.acos(val)) if val is not None else None
        kw = {
            "counterexample": {
                "point": {"L1": float(Ln[0]), "L2": float(Ln[1]), "q2": q2},
                "printed": 0.0 if val is not None else float(norm2.subs({L1: Ln[0], L2: Ln[1], c2: 0})),
                "expected": "> 0",
                "note": (f"the Gram determinant of dX/dq vanishes at q2 = {q2:.4g} (cos(pi q2/L2) = {sp.sstr(val)}): "
                         "rank < 2" if val is not None else "the Gram determinant is not > 0 for L1 > L2")},
            "correction": "the map (5) as printed",
            "correction_verified": default_holds(lemma2_local_bijection),
        }
    return ClaimResult(
        id="lemma2_local_bijection",
        equation="Lemma 2",
        statement="the map (5) is a local bijection from P_inf to T in a neighbourhood of each q",
        verdict="holds" if ok else "fails",
        evidence=(
            f"|dX/dq1 x dX/dq2|^2 = det(J^T J) = {sp.sstr(norm2)}; its zeros in c2 = cos(pi q2/L2) are "
            f"{sp.sstr(roots)}, " + ("outside [-1, 1] for L1 > L2" if outside else "not all outside [-1, 1]")
            + " (R > r, the paper's L1 > L2), and it is > 0 at c2 = 0: rank 2 everywhere, an immersion, hence "
            "a local bijection onto T"
            + (" (for L1 <= L2 the root lies in [-1, 1]: the rank drops there)" if inside_for_short else "")
        ),
        residual="0" if ok else sp.sstr(norm2),
        **kw,
    )


# ------------------------------------------------------------- Proposition 1
def _principal_angle(theta):
    """``atan2(sin theta, cos theta)`` for every real theta: the representative in (-pi, pi]."""
    return theta + 2 * sp.pi * sp.floor((sp.pi - theta) / (2 * sp.pi))


_PIECES = {"[0]": (0, None), "(0, L)": (0, "open"), "[L]": (1, None), "(L, 2L)": (1, "open")}


@lru_cache(maxsize=4)
def _inverse_on_cell(inverse):
    """``inverse(X(q)) - q`` decided symbolically on every piece of P4, per axis.

    Each ``atan2(S, C)`` of the inverse must have ``(S, C)`` equal to ``(sin, cos)(pi q_j/L_j)``
    on the image of (5) (reduced mod c^2 + s^2 = 1); it is then replaced by the principal
    angle of ``pi q_j / L_j``, and ``q_j = L_j (c + a)`` is decided on the open interval
    ``0 < a < 1`` and at ``a = 0`` for ``c = 0, 1``.  Returns ``(cs_ok, {(j, piece): residual})``.
    """
    inv = sp.Matrix(inverse(_x, _y, _z, L1, L2))
    Xc = _torus_cs_of_L()
    theta = (sp.pi * Q1 / L1, sp.pi * Q2 / L2)
    repl, cs_ok = {}, True
    for at in inv.atoms(sp.atan2):
        S, C = (e.subs({_x: Xc[0], _y: Xc[1], _z: Xc[2]}) for e in at.args)
        for j, (cj, sj) in enumerate(_PAIRS):
            if all(reduce_cos_sin(sp.fraction(sp.together(e - w))[0], _PAIRS) == 0 for e, w in ((S, sj), (C, cj))):
                repl[at] = _principal_angle(theta[j])
                break
        else:
            cs_ok = False
    expr = inv.xreplace(repl)
    Xt = forms.torus()
    expr = expr.subs({_x: Xt[0], _y: Xt[1], _z: Xt[2]})  # anything left outside atan2
    a1, a2 = sp.symbols("a1 a2", real=True)
    res: dict[tuple[int, str], set] = {}
    for (n1, (k1, o1)), (n2, (k2, o2)) in itertools.product(_PIECES.items(), repeat=2):
        e = (expr - sp.Matrix([Q1, Q2])).subs({Q1: L1 * (k1 + a1), Q2: L2 * (k2 + a2)})
        for a, o in ((a1, o1), (a2, o2)):
            e = e.applyfunc(lambda v, a=a, o=o: on_open_interval(v, a, 0, 1) if o else v.subs(a, 0))
        for j, name in ((0, n1), (1, n2)):
            res.setdefault((j, name), set()).add(sp.simplify(e[j]))
    return cs_ok, {k: frozenset(v) for k, v in res.items()}


def _inverse_text(res) -> str:
    parts = []
    order = list(_PIECES)
    for (j, piece), vals in sorted(res.items(), key=lambda kv: (kv[0][0], order.index(kv[0][1]))):
        L = f"L{j + 1}"
        where = piece.replace("L", L)
        txt = sp.sstr(next(iter(vals))) if len(vals) == 1 else sp.sstr(sorted(vals, key=sp.default_sort_key))
        parts.append(f"q{j + 1} in {where}: {txt}")
    return "; ".join(parts)


def _inverse_ok(inverse) -> bool:
    cs_ok, res = _inverse_on_cell(inverse)
    return cs_ok and all(v == {0} for v in res.values())


def _numeric_inverse_error():
    from ..tables import Table
    from ..torus import torus_inverse, torus_map

    tab = Table(3.0, 1.0)
    q = np.random.default_rng(4).uniform([0, 0], [6.0, 2.0], size=(2000, 2))
    return float(np.max(np.abs(torus_inverse(tab, torus_map(tab, q)) - q)))


def _package_matches_inverse() -> float:
    """Largest deviation of the package's ``torus_inverse`` from the lambdified corrected form."""
    from ..tables import Table
    from ..torus import torus_inverse, torus_map

    f = sp.lambdify((_x, _y, _z, L1, L2), forms.torus_inverse(_x, _y, _z), "numpy")
    rng = np.random.default_rng(12)
    dev = 0.0
    for L in rng.uniform(0.5, 4.0, size=(20, 2)):
        L = np.sort(L)[::-1] + np.array([0.1, 0.0])
        tab = Table(*L)
        p = torus_map(tab, rng.uniform(0.0, 2.0, size=(50, 2)) * L)
        want = np.array(f(*p.T, *L), dtype=float).reshape(2, -1).T
        dev = max(dev, float(np.max(np.abs(torus_inverse(tab, p) - want))))
    return dev


def prop1_global_bijection(torus=forms.torus, implicit=forms.torus_implicit,
                           inverse=forms.torus_inverse) -> ClaimResult:
    """Prop. 1: (5) is a bijection from [0, 2L1) x [0, 2L2) onto the torus for R > r > 0."""
    err = _numeric_inverse_error()
    g = implicit(_x, _y, _z, _Rs, _rs)
    on_image = reduce_cos_sin(implicit(*_torus_cs(), _Rs, _rs), _PAIRS)
    converse, conv_text = _implicit_converse(g)
    cs_ok, res = _inverse_on_cell(inverse)
    left_inverse = cs_ok and all(v == {0} for v in res.values())
    torus_ok = is_zero((torus() - forms.torus()).applyfunc(sp.expand))
    ok = bool(left_inverse and on_image == 0 and converse and torus_ok and err < 1e-12)
    kw = {}
    if not ok:
        failing = [name for name, good in (("left inverse (6)", left_inverse),
                                           ("Lemma 1's g", on_image == 0 and converse),
                                           ("the map (5)", torus_ok)) if not good]
        counter = {"point": {}, "printed": failing, "expected": [],
                   "note": f"the proof fails for the forms given at: {', '.join(failing)}"}
        if not left_inverse:  # a point of P4 the inverse does not return (found as in claim prop1_inverse)
            cx = prop1_inverse(inverse).counterexample
            counter = {**cx, "note": f"{cx['note']}: the inverse is no left inverse, so injectivity is not shown"}
        kw = {"counterexample": counter,
              "correction": "the map (5), the corrected inverse (6) (mod 2L) and Lemma 1's corrected g",
              "correction_verified": default_holds(prop1_global_bijection)}
    return ClaimResult(
        id="prop1_global_bijection",
        equation="Proposition 1",
        statement="if R > r > 0, (5) is a global bijection from P4 \\ {q1 = 2L1 or q2 = 2L2} to T",
        verdict="holds" if ok else "fails",
        evidence=(
            f"injective: the corrected inverse (6) has a left inverse on P4: inverse(X(q)) - q = {_inverse_text(res)} "
            f"((6a),(6b) return cos, sin of both angles: {cs_ok}); surjective: g = 0 on the image "
            f"({on_image == 0}) and {conv_text} (every zero of g is X(theta), reduced mod 2 pi); "
            f"numeric round trip of the package's torus_inverse on 2000 points: {err:.1e}"
        ),
        residual="0" if ok else _inverse_text(res),
        **kw,
    )


def prop1_inverse(inverse=forms.torus_inverse_printed) -> ClaimResult:
    """(6): the closed-form ``inverse`` (default: as printed) returns the point of P4 that was mapped."""
    cs_ok, res = _inverse_on_cell(inverse)
    bad = sorted(((j, piece) for (j, piece), v in res.items() if v != {0}),
                 key=lambda jp: (jp[0], list(_PIECES).index(jp[1])))
    holds = cs_ok and not bad
    evidence = (
        ("(6a),(6b) return cos, sin of pi q_j/L_j exactly" if cs_ok else
         "the atan2 arguments are not (sin, cos) of pi q_j/L_j on the image of (5)")
        + f"; with atan2 in (-pi, pi]: inverse(X(q)) - q = {_inverse_text(res)}"
    )
    kw = {}
    if not holds:
        L = (3.0, 1.0)
        j, piece = bad[0] if bad else (0, "(0, L)")
        k, o = _PIECES[piece]
        q = [L[0] / 2, L[1] / 2]
        q[j] = L[j] * (k + (0.5 if o else 0.0))
        other = 1 - j
        if any(res[(other, pc)] != {0} for pc in _PIECES):
            kk, oo = _PIECES[next(pc for pc in _PIECES if res[(other, pc)] != {0})]
            q[other] = L[other] * (kk + (0.5 if oo else 0.0))
        p = _numeric_point(q, L)
        f = sp.lambdify((_x, _y, _z, L1, L2), sp.Matrix(inverse(_x, _y, _z, L1, L2)), "numpy")
        got = np.array(f(*p, *L), dtype=float).ravel()
        kw["counterexample"] = {
            "point": {"L1": L[0], "L2": L[1], "q": q, "xyz": p.tolist()},
            "printed": got.tolist(), "expected": q,
            "note": f"q = ({q[0]:g}, {q[1]:g}) in P4 comes back as ({got[0]:g}, {got[1]:g})"}
        kw["correction"] = ("q_j = mod((L_j/pi) atan2(s_j, c_j), 2 L_j): the unique q_j in [0, 2L_j) with "
                            "cos/sin(pi q_j/L_j) = (c_j, s_j)")
        kw["correction_verified"] = bool(_inverse_ok(forms.torus_inverse) and _package_matches_inverse() < 1e-9)
    return ClaimResult(
        id="prop1_inverse",
        equation="(6a)-(6c)",
        statement="c2, s2 (6a), c1, s1 (6b) and q_j = (L_j/pi) atan2(s_j, c_j) (6c) invert (5) on P4",
        verdict="holds" if holds else "fails",
        evidence=evidence,
        residual="0" if holds else "; ".join(f"q{j + 1} in {pc.replace('L', f'L{j + 1}')}: "
                                             f"{sp.sstr(next(iter(res[(j, pc)])))}" for j, pc in bad),
        **kw,
    )


# ----------------------------------------------------------------- geodesics
@lru_cache(maxsize=4)
def geodesic_curvature_numerator(torus=forms.torus):
    """``(K, v, g)``: along ``q(t) = q0 + v t`` the geodesic curvature of X(q(t)) is
    ``sqrt(det g) K / |X'|^3`` with ``K = v1 G^2(v, v) - v2 G^1(v, v)``, ``G^k`` the Christoffel
    symbols of the metric ``g`` that ``torus`` (default (5)) induces. ``K`` is in terms of ``c2, s2``."""
    v = sp.Matrix(sp.symbols("v1 v2", real=True))
    Jq = torus().jacobian([Q1, Q2])
    g = sp.Matrix(2, 2, lambda i, j: sp.trigsimp(sp.expand((Jq[:, i].T * Jq[:, j])[0])))
    ginv = g.inv()
    q = (Q1, Q2)
    gam = [[[sp.simplify(sum(ginv[k, m] * (sp.diff(g[j, m], q[i]) + sp.diff(g[i, m], q[j])
                                           - sp.diff(g[i, j], q[m])) for m in range(2)) / 2)
             for j in range(2)] for i in range(2)] for k in range(2)]
    quad = [sum(gam[k][i][j] * v[i] * v[j] for i in range(2) for j in range(2)) for k in range(2)]
    K = sp.factor(_to_cs(sp.simplify(v[0] * quad[1] - v[1] * quad[0])))
    return K, v, g


def torus_geodesic(torus=forms.torus) -> ClaimResult:
    """Sec. 4: the image on ``torus`` (default (5)) of a straight line of P_inf is a geodesic."""
    K, v, g = geodesic_curvature_numerator(torus)
    # the factors of K that can vanish along a line, and whether the rest keeps one sign
    _, facs = sp.factor_list(sp.fraction(sp.together(K))[0]) if K != 0 else (None, [])
    vanish = [f for f, _m in facs if f.free_symbols <= {v[0], v[1], s2, c2}]
    kw = {}
    if K != 0:
        # numeric counterexample: the paper's reference, q(t) = (1 + t, 0.2 t): the t of a coarse grid
        # where the geodesic curvature is largest
        Ln, q0, vn = (3.0, 1.0), (1.0, 0.0), (1.0, 0.2)

        def kg_at(t0):
            qn = (q0[0] + vn[0] * t0, q0[1] + vn[1] * t0)
            subs = {L1: Ln[0], L2: Ln[1], Q1: qn[0], Q2: qn[1], v[0]: vn[0], v[1]: vn[1],
                    c1: float(np.cos(np.pi * qn[0] / Ln[0])), s1: float(np.sin(np.pi * qn[0] / Ln[0])),
                    c2: float(np.cos(np.pi * qn[1] / Ln[1])), s2: float(np.sin(np.pi * qn[1] / Ln[1]))}
            speed = np.sqrt(float((v.T * g * v)[0].subs(subs)))
            return float((sp.sqrt(g.det()) * K).subs(subs)) / speed**3

        t0 = max((0.5 * k for k in range(11)), key=lambda t: abs(kg_at(t)))
        kg = kg_at(t0)
        # the correction, checked on (5): meridians (v1 = 0) and equators (s2 = 0) have K = 0, every other
        # line has K != 0 (K / (v1 s2) keeps one sign for L1 > L2), and the flat torus has K = 0
        meridian = sp.simplify(K.subs(v[0], 0)) == 0
        equator = sp.simplify(K.subs({s2: 0})) == 0
        rest = sp.factor(K / (v[0] * s2))
        d, u, w1 = sp.Symbol("d", positive=True), sp.Symbol("u", nonnegative=True), sp.Symbol("w1", positive=True)
        num, den = sp.fraction(sp.factor(rest.subs({L1: L2 + d, c2: u - 1, v[0]: w1})))
        positive = bool(sp.expand(num).is_positive and den.is_positive) and not rest.has(s2)
        flat = geodesic_curvature_numerator(forms.clifford_torus)[0] == 0
        kw = {
            "counterexample": {
                "point": {"L1": Ln[0], "L2": Ln[1], "q0": list(q0), "v": list(vn), "t": t0},
                "printed": kg, "expected": 0.0,
                "note": f"geodesic curvature of X(q0 + v t) at t = {t0:g}; a geodesic has 0"},
            "correction": (
                "on the torus of revolution (5) only the meridians (v1 = 0) and the outer/inner equators "
                "(v2 = 0, q2 in {0, L2} mod 2L2) are geodesics; every straight line of P_inf is a geodesic of "
                "the flat torus R^2/(2L1 Z x 2L2 Z), e.g. the Clifford torus (L1/pi)(cos, sin)(pi q1/L1) x "
                "(L2/pi)(cos, sin)(pi q2/L2) in R^4, whose induced metric is the identity"),
            "correction_verified": bool(meridian and equator and positive and flat),
        }
    evidence = (
        f"for the metric induced by the map, along q0 + v t: v1 G^2(v,v) - v2 G^1(v,v) = {K}"
        + (f", zero only where a factor of {sp.sstr(vanish)} vanishes on the whole line; paper's reference at "
           f"t = {kw['counterexample']['point']['t']:g}: geodesic curvature {kw['counterexample']['printed']:.3f}"
           if K != 0 else ": every straight line of P_inf is a geodesic")
    )
    return ClaimResult(
        id="torus_geodesic",
        equation="Sec. 4 (after (5))",
        statement="the image on the torus of an unforced trajectory (a straight line of P_inf) is a geodesic",
        verdict="holds" if K == 0 else "fails",
        evidence=evidence,
        residual=str(K),
        **kw,
    )


CLAIMS = (torus_map, lemma1_implicit, lemma2_local_bijection, prop1_global_bijection, prop1_inverse,
          torus_geodesic)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
