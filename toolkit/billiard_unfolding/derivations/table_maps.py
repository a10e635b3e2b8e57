"""Claims on the table and its maps: edges (Section 2), Theorem 1, P_inf -> P4 -> P (Section 4).

Every map acts axis by axis, so each one-axis identity is proved for a symbolic side
``L > 0``, a symbolic copy index ``j = 2k`` or ``2k + 1`` (``k`` any integer) and a point
``q = L a`` of the copy: on the open interval ``0 < a < 1`` by :func:`on_open_interval`
(each ``Mod``/``floor``/``Abs`` branch proved constant there) and at ``a = 0, 1`` by
substitution.

Run ``python -m billiard_unfolding.derivations.table_maps`` to print the verdicts.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from ..tables import EDGES, Table
from . import forms
from ._claim import ClaimResult, failed_checks, is_zero, on_open_interval, residual_text

__all__ = ["CLAIMS", "edges", "four_table_map", "four_to_table_map", "theorem1_bijection"]

_k = sp.Symbol("k", integer=True)
_a = sp.Symbol("a", real=True)
_L = forms.L
_PARITIES = {"even": 2 * _k, "odd": 2 * _k + 1}


def _identity_on_copy(make) -> bool:
    """``make(a)`` equals zero for all ``a`` in ``[0, 1]`` (interior plus both ends)."""
    expr = make(_a)
    inner = on_open_interval(expr, _a, 0, 1)
    ends = [sp.simplify(expr.subs(_a, e)) for e in (0, 1)]
    return is_zero(inner) and all(e == 0 for e in ends)


# ------------------------------------------------------------------------ edges
def _sides():
    """The four sides of P = [0, L1] x [0, L2] (its definition): ``(axis, at L or 0, expression)``."""
    q, L = (forms.Q1, forms.Q2), (forms.L1, forms.L2)
    return [(axis, side, q[axis] - side * L[axis]) for axis in (0, 1) for side in (0, 1)]


def _same_line(e, f) -> bool:
    ratio = sp.simplify(e / f)
    return bool(ratio.is_number and ratio != 0)


def _edges_check(given: dict):
    """``(missing sides, groups of names with one equation, residual)`` of an edge dict."""
    sides = _sides()
    missing = [(axis, side, e) for axis, side, e in sides if not any(_same_line(g, e) for g in given.values())]
    groups: list[list[str]] = []
    for name, e in given.items():
        for grp in groups:
            if _same_line(given[grp[0]], e):
                grp.append(name)
                break
        else:
            groups.append([name])
    residual = sp.factor(sp.expand(sp.Mul(*given.values()) - sp.Mul(*(e for *_, e in sides))))
    return missing, groups, residual


def edges(given=None) -> ClaimResult:
    """The four edges R, T, L, B of P (Section 2); ``given`` defaults to the printed ones."""
    given = forms.edges_printed() if given is None else given
    missing, groups, residual = _edges_check(given)
    holds = not missing and len(groups) == 4
    dup = [g for g in groups if len(g) > 1]
    evidence = (
        "; ".join(f"{' and '.join(g)} have the same equation {given[g[0]]} = 0" for g in dup)
        + (f" ({len(groups)} distinct edges); " if dup else f"{len(groups)} distinct edges; ")
        + f"prod(edges) - q1 (q1 - L1) q2 (q2 - L2) = {residual}"
        + ("; the side(s) " + ", ".join(f"{e} = 0" for *_, e in missing) + " of P are no edge" if missing
           else "; every side of P is an edge")
    )
    kw = {}
    if not holds:
        Ln = {forms.L1: 3.0, forms.L2: 1.0}
        axis, side, e = missing[0] if missing else _sides()[0]
        pt = [0.5 * Ln[forms.L1], 0.5 * Ln[forms.L2]]
        pt[axis] = side * (Ln[forms.L1], Ln[forms.L2])[axis]
        at = {forms.Q1: pt[0], forms.Q2: pt[1], **Ln}
        on = {n: bool(sp.simplify(g.subs(at)) == 0) for n, g in given.items()}
        kw["counterexample"] = {
            "point": {"L1": 3.0, "L2": 1.0, "q": pt},
            "printed": {"on_edge": on, "in_any_printed_edge": any(on.values())},
            "expected": {"on_boundary": True},
            "note": f"q = ({pt[0]:g}, {pt[1]:g}) lies on the side {e} = 0 of P but on "
                    + ("none of the edges" if not any(on.values()) else "an edge named twice"),
        }
        corr = forms.edges()
        c_missing, c_groups, c_res = _edges_check(corr)
        ok = not c_missing and len(c_groups) == 4 and c_res == 0
        # the package's edge table must agree with the corrected definition
        q1, q2, L1, L2 = forms.Q1, forms.Q2, forms.L1, forms.L2
        for name, (ax, sd) in EDGES.items():
            ok = ok and sp.expand(corr[name] - ((q1, q2)[ax] - sd * (L1, L2)[ax])) == 0
        kw["correction"] = "B := {q in P : q2 = 0} (as used by (1a), which hits the bottom edge at q2 = 0)"
        kw["correction_verified"] = bool(ok)
    return ClaimResult(
        id="edges",
        equation="Sec. 2 (edge definitions)",
        statement="R := {q1 = L1}, T := {q2 = L2}, L := {q1 = 0}, B := {q1 = 0} are the four edges of P",
        verdict="holds" if holds else "fails",
        evidence=evidence,
        residual=str(residual),
        **kw,
    )


# ------------------------------------------------------------------ Theorem 1
def _on_copy(expr):
    """``expr(a)`` on the open interval ``0 < a < 1`` (branches decided), as a residual expression."""
    return sp.simplify(on_open_interval(expr, _a, 0, 1))


def theorem1_bijection(fold=forms.fold, unfold=forms.unfold, copy_index=forms.copy_index) -> ClaimResult:
    """Theorem 1 through the maps: fold o unfold = id on P and unfold o fold = id on P_inf.

    The one-axis maps default to :mod:`.forms` (the ones the package is tested against).
    """
    checks = {}
    for name, j in _PARITIES.items():
        # fold(unfold(q, j)) = q for q = L a in P: the open copy and both ends
        e = fold(unfold(_L * _a, j, _L), _L) - _L * _a
        checks[f"fold(unfold(q, {name} j)) - q"] = _on_copy(e)
        for end in (0, 1):
            checks[f"fold(unfold(q, {name} j)) - q at q = {end} L"] = sp.simplify(e.subs(_a, end))
        # unfold(fold(x), copy_index(x)) = x for x = (j + a) L in P_{j}; a = 1 belongs to copy j+1
        x = (j + _a) * _L
        e = unfold(fold(x, _L), copy_index(x, _L), _L) - x
        checks[f"unfold(fold(x), copy(x)) - x, {name} j"] = _on_copy(e)
        checks[f"unfold(fold(x), copy(x)) - x at x = jL, {name} j"] = sp.simplify(e.subs(_a, 0))
    # numeric cross-check of the correspondence with the package: a free ball started in P_00, folded by
    # hand (the triangle wave of its straight line) and unfolded by the package
    from ..reference import unfold_sampled

    tab = Table(3.0, 1.0)
    t = np.linspace(0.0, 12.0, 2401)
    line = np.array([0.3, 0.1]) + np.outer(t, [1.1, 0.7])
    folded = tab.lengths - np.abs(np.mod(line, 2 * tab.lengths) - tab.lengths)
    err = float(np.max(np.abs(unfold_sampled(tab, t, folded).y_inf - line)))
    checks["package unfold_sampled of a folded free ball"] = bool(err < 1e-9)
    ok = all(v is True or (not isinstance(v, bool) and v == 0) for v in checks.values())
    sym = [v for v in checks.values() if not isinstance(v, bool)]
    return ClaimResult(
        id="theorem1_bijection",
        equation="Theorem 1",
        statement=(
            "there is a one-to-one correspondence between trajectories q(t) in P and trajectories "
            "q_inf(t) in P_inf with q_inf(0) in P_00"
        ),
        verdict="holds" if ok else "fails",
        evidence=(
            f"per axis, j = 2k and 2k+1, on each open copy and at its ends: fold(unfold(q, j)) - q and "
            f"unfold(fold(x), floor(x/L)) - x = {residual_text(sym)} "
            "(shared edges: either copy gives the same point); q_inf(0) in P_00 fixes the copy, "
            "so the maps are mutually inverse; package unfold_sampled of a folded free ball: max error "
            f"{err:.1e}"
        ),
        **failed_checks(checks),
    )


# ----------------------------------------------------------------- P_inf -> P4
def four_table_map(mod2L=forms.mod2L, fold=forms.fold, sigma=forms.sigma, unfold=forms.unfold) -> ClaimResult:
    """``q4 = mod(q_inf, 2L)`` maps P_inf onto P4 and commutes with the fold (forms default to :mod:`.forms`)."""
    checks = {}
    # copy P_{2k+c} goes onto copy P_c by a translation, interior and left end, for every integer k: so
    # mod is 2L-periodic and the image of P_inf is P_0 u P_1 = [0, 2L) (a trajectory leaving at 2L
    # reappears at 0)
    for j, c in ((2 * _k, 0), (2 * _k + 1, 1)):
        e = mod2L(unfold(_L * _a, j, _L), _L) - unfold(_L * _a, c, _L)
        checks[f"mod(P_{{{sp.sstr(j)}}}) - P_{c}"] = _on_copy(e)
        checks[f"mod(jL) - cL, j = {sp.sstr(j)}"] = sp.simplify(mod2L(j * _L, _L) - c * _L)
    # commutes with the fold and with sigma on every copy
    for j in (2 * _k, 2 * _k + 1):
        xj = (j + _a) * _L
        checks[f"fold(mod(x)) - fold(x), j = {sp.sstr(j)}"] = _on_copy(fold(mod2L(xj, _L), _L) - fold(xj, _L))
        checks[f"sigma(mod(x)) - sigma(x), j = {sp.sstr(j)}"] = _on_copy(sigma(mod2L(xj, _L), _L) - sigma(xj, _L))
    ok = all(v == 0 for v in checks.values())
    return ClaimResult(
        id="four_table_map",
        equation="Sec. 4, q4 = mod(q_inf, 2L)",
        statement="q4_j = mod(q_inf_j, 2 L_j) maps P_inf onto the four-billiards table P4",
        verdict="holds" if ok else "fails",
        evidence=(
            "copies P_{2k+c} -> P_c by translation (interior and left end, any integer k), so mod is "
            "2L-periodic with image [0, 2L); fold(mod(x)) - fold(x) and sigma(mod(x)) - sigma(x) on every copy: "
            f"{residual_text(list(checks.values()))} "
            "(P4 is half-open: q_j = 2L_j is never reached, cf. Prop. 1)"
        ),
        **failed_checks(checks),
    )


# ------------------------------------------------------------------- P4 -> P
_COPIES = ((0, 0), (1, 0), (1, 1), (0, 1))


def _cases_check(cases, Ln=(3.0, 1.0)):
    """For each copy of P4: the first case whose condition holds inside it, and ``M q4^h - fold(q4)^h``.

    Conditions are read at the copy's centre (numeric ``Ln``); the matrices are the symbolic ones
    ``cases(L1, L2)`` applied to the copy's symbolic point ``unfold(q, copy)``, so the residual
    is an identity in q and L.  Also counts how often each case fires on random points of P4.
    """
    sym = cases(forms.L1, forms.L2)
    num = cases(*Ln)
    q = sp.Matrix([forms.Q1, forms.Q2, 1])
    res = {}
    for c1, c2 in _COPIES:
        centre = ((c1 + 0.5) * Ln[0], (c2 + 0.5) * Ln[1])
        k = next((i for i, (_, cond) in enumerate(num) if cond(centre)), None)
        if k is None:
            res[(c1, c2)] = (None, None)
            continue
        q4h = sp.Matrix([forms.unfold(forms.Q1, c1, forms.L1), forms.unfold(forms.Q2, c2, forms.L2), 1])
        res[(c1, c2)] = (k, sp.simplify(sym[k][0] * q4h - q))
    samples = np.random.default_rng(0).uniform([0, 0], [2 * Ln[0], 2 * Ln[1]], size=(400, 2))
    hits = [sum(bool(cond(p)) for p in samples) for _, cond in num]
    uncovered = sum(not any(cond(p) for _, cond in num) for p in samples)
    return res, hits, uncovered


def four_to_table_map(cases=forms.four_to_table_printed) -> ClaimResult:
    """The homogeneous-coordinate map P4 -> P of Section 4; ``cases`` defaults to the printed one."""
    Ln = (3.0, 1.0)
    res, hits, uncovered = _cases_check(cases, Ln)
    bad = [c for c, (k, r) in res.items() if k is None or not is_zero(r)]
    holds = not bad and uncovered == 0
    empty = [i + 1 for i, h in enumerate(hits) if h == 0]

    def describe(c):
        k, r = res[c]
        return f"P{c[0]}{c[1]}: " + ("no case" if k is None else f"case {k + 1}, M q4 - fold(q4) = "
                                                                   f"({sp.sstr(r[0])}, {sp.sstr(r[1])})")

    evidence = (
        "; ".join(describe(c) for c in _COPIES)
        + f"; on 400 random points of P4 the cases fire {hits} times"
        + (f" (case(s) {empty} never: an empty set)" if empty else "")
        + f", {uncovered} points get no case"
        + ("; the text also names P01 'table B' although B, across the right edge, is P10"
           if cases is forms.four_to_table_printed else "")
    )
    kw = {}
    if not holds:
        c = bad[0] if bad else _COPIES[0]
        q4 = ((c[0] + 1 / 3) * Ln[0], (c[1] + 1 / 2) * Ln[1])
        k, _ = res[c]
        num = cases(*Ln)
        fold = sp.lambdify((forms.X, forms.L), forms.fold(forms.X, forms.L), "numpy")
        expected = [float(fold(q4[0], Ln[0])), float(fold(q4[1], Ln[1]))]
        printed = None if k is None else [float(v) for v in (num[k][0] * sp.Matrix([*q4, 1]))[:2]]
        kw["counterexample"] = {
            "point": {"L1": Ln[0], "L2": Ln[1], "q4": list(q4)},
            "printed": printed,
            "expected": expected,
            "note": f"q4 = ({q4[0]:g}, {q4[1]:g}) in P{c[0]}{c[1]} "
                    + ("matches no case" if printed is None else
                       f"maps to ({printed[0]:g}, {printed[1]:g}), not fold(q4) = ({expected[0]:g}, {expected[1]:g})"),
        }
        # correction: the corrected case list passes the same check, its per-axis form equals the fold on
        # [0, 2L), and the package's Table.four_to_table is that form (lambdified, at random points)
        c_res, _, c_unc = _cases_check(forms.four_to_table_cases, Ln)
        ok = c_unc == 0 and all(k is not None and is_zero(r) for k, r in c_res.values())
        for lo, hi in ((0, sp.Rational(1, 2)), (sp.Rational(1, 2), 1)):
            ok = ok and is_zero(on_open_interval(forms.four_to_table(2 * _L * _a, _L) - forms.fold(2 * _L * _a, _L),
                                                 _a, lo, hi))
        kw["correction"] = (
            "q = q4 on P00; q = (2L1 - q4_1, q4_2) on P10; (2L1 - q4_1, 2L2 - q4_2) on P11; (q4_1, 2L2 - "
            "q4_2) on P01, i.e. q_j -> 2L_j - q_j on odd copies = A_R^-1, A_R^-1 A_T^-1, A_T^-1 with A_R, A_T "
            "the reflections about the edges (offsets 2L1, 2L2); equals fold restricted to P4")
        kw["correction_verified"] = bool(ok and _package_four_to_table_dev() < 1e-12)
    return ClaimResult(
        id="four_to_table_map",
        equation="Sec. 4, P4 -> P",
        statement=(
            "q^h = q4^h on P00; A_R^-1 q4^h on P10 \\ P00; A_R^-1 A_T^-1 q4^h on P11 \\ (P00 u P10); "
            "A_R^-1 A_T^-1 A_L^-1 q4^h on P10 \\ (P00 u P10 u P11)"
        ),
        verdict="holds" if holds else "fails",
        evidence=evidence,
        residual="0" if holds else "; ".join(describe(c) for c in bad),
        **kw,
    )


def _package_four_to_table_dev() -> float:
    """Largest deviation of ``Table.four_to_table`` from the lambdified corrected form."""
    f = sp.lambdify((forms.X, forms.L), forms.four_to_table(forms.X, forms.L), "numpy")
    rng = np.random.default_rng(14)
    dev = 0.0
    for L in rng.uniform(0.5, 4.0, size=(20, 2)):
        q4 = rng.uniform(0.0, 2.0, size=(30, 2)) * L
        want = np.column_stack([np.vectorize(f)(q4[:, j], L[j]) for j in (0, 1)])
        dev = max(dev, float(np.max(np.abs(Table(*L).four_to_table(q4) - want))))
    return dev


CLAIMS = (edges, theorem1_bijection, four_table_map, four_to_table_map)


if __name__ == "__main__":  # pragma: no cover
    from . import print_results

    print_results([c() for c in CLAIMS])
