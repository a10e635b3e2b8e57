"""Tests that kill the mutants of derivations/forms.py the other tests let live (docs/guide/mutation.md).

The SymPy forms are checked against a second implementation (the numeric package: Table,
torus), against the geometry of a reflection, against the paper's printed matrices and
polynomial (transcribed from Section 3 and Lemma 1), and against the erratum of Lemma 1
derived from the torus map itself.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from billiard_unfolding import Table
from billiard_unfolding import torus as ntorus
from billiard_unfolding.derivations import forms

TAB = Table(2.5, 1.7)
LV = {forms.L1: 2.5, forms.L2: 1.7}
XS = [0.0, 0.3, 1.7, 2.5, 3.1, 5.0, 6.2, -0.4, -2.5, -3.3, 11.9]


def _num(expr):
    return float(sp.N(expr.subs(LV) if hasattr(expr, "subs") else expr, 30))


@pytest.mark.parametrize("x", XS)
def test_one_axis_forms_equal_the_table(x):
    L = TAB.L1
    xs = sp.nsimplify(x)
    Ls = sp.nsimplify(L)
    q_inf = np.array([x, 0.5])
    assert _num(forms.fold(xs, Ls)) == pytest.approx(TAB.fold(q_inf)[0], abs=1e-12)
    assert _num(forms.sigma(xs, Ls)) == TAB.sigma(q_inf)[0]
    assert _num(forms.copy_index(xs, Ls)) == TAB.copy_index(q_inf)[0]
    assert _num(forms.mod2L(xs, Ls)) == pytest.approx(TAB.to_four(q_inf)[0], abs=1e-12)
    x4 = TAB.to_four(q_inf)[0]
    assert _num(forms.four_to_table(sp.nsimplify(x4), Ls)) == pytest.approx(TAB.four_to_table([x4, 0.5])[0],
                                                                            abs=1e-12)


@pytest.mark.parametrize("j", [-3, -2, -1, 0, 1, 2, 5])
def test_unfold_equals_the_table(j):
    for q in (0.0, 0.7, 2.5):
        want = TAB.unfold([q, 0.5], [j, 0])[0]
        assert _num(forms.unfold(sp.nsimplify(q), j, sp.nsimplify(TAB.L1))) == pytest.approx(want, abs=1e-12)


def test_per_axis_applies_each_axis():
    m = forms.per_axis(forms.fold, (sp.Rational(3), sp.Rational(1, 2)), (sp.Rational(2), sp.Rational(1)))
    assert list(m) == [1, sp.Rational(1, 2)]


@pytest.mark.parametrize(("wall", "image"), [("R", (2 * 2.5 - 0.4, 0.9)), ("T", (0.4, 2 * 1.7 - 0.9)),
                                             ("L", (-0.4, 0.9)), ("B", (0.4, -0.9))])
def test_reflections_mirror_about_the_edge(wall, image):
    A = forms.A_reflection(wall).subs(LV)
    p = A * sp.Matrix([sp.Rational(2, 5), sp.Rational(9, 10), 1])
    assert [float(v) for v in p] == pytest.approx([*image, 1.0])


def test_printed_matrices_are_the_papers():
    # Section 3: A_R, A_L have -1 on the first diagonal entry and +-L1 in the last column, A_T, A_B on the second
    L1, L2 = forms.L1, forms.L2
    want = {"R": [[-1, 0, L1], [0, 1, 0], [0, 0, 1]], "T": [[1, 0, 0], [0, -1, L2], [0, 0, 1]],
            "L": [[-1, 0, -L1], [0, 1, 0], [0, 0, 1]], "B": [[1, 0, 0], [0, -1, -L2], [0, 0, 1]]}
    for wall, m in want.items():
        assert forms.A_printed(wall) == sp.Matrix(m), wall


def test_printed_four_to_table_conditions():
    conds = [c for _, c in forms.four_to_table_printed(2.5, 1.7)]
    # P00 closed; the second piece: P10 but not P00; the third: P11 outside P00 and P10; the fourth is empty
    assert [c((0.0, 0.0)) for c in conds] == [True, False, False, False]
    assert [c((2.5, 1.7)) for c in conds] == [True, False, False, False]
    assert [c((3.0, 1.0)) for c in conds] == [False, True, False, False]
    assert [c((3.0, 1.7)) for c in conds] == [False, True, False, False]
    assert [c((3.0, 2.0)) for c in conds] == [False, False, True, False]
    assert [c((5.0, 3.4)) for c in conds] == [False, False, True, False]
    assert [c((1.0, 2.0)) for c in conds] == [False, False, False, False]
    mats = [m for m, _ in forms.four_to_table_printed(2.5, 1.7)]
    AR, AT, AL = (forms.A_printed(w, 2.5, 1.7) for w in "RTL")
    assert mats[0] == sp.eye(3) and mats[1] == AR.inv()
    assert mats[2] == AR.inv() * AT.inv() and mats[3] == AR.inv() * AT.inv() * AL.inv()


@pytest.mark.parametrize("q", [(0.0, 0.0), (1.1, 0.4), (3.7, 2.9), (4.9, 1.2), (0.3, 3.3)])
def test_torus_forms_equal_the_numeric_torus(q):
    q1, q2 = (sp.nsimplify(v) for v in q)
    xyz = forms.torus(q1, q2, sp.nsimplify(2.5), sp.nsimplify(1.7))
    num = ntorus.torus_map(TAB, q)
    assert [float(v) for v in xyz] == pytest.approx(num.tolist(), abs=1e-12)
    R, r = ntorus.radii(TAB)
    assert [float(v) for v in forms.radii(2.5, 1.7)] == pytest.approx([R, r])
    assert float(forms.torus_implicit(*num, R, r)) == pytest.approx(0.0, abs=1e-12)
    inv = forms.torus_inverse(*(sp.Float(v, 30) for v in num), sp.Float(2.5, 30), sp.Float(1.7, 30))
    assert [float(v) for v in inv] == pytest.approx(ntorus.torus_inverse(TAB, num).tolist(), abs=1e-9)
    printed = forms.torus_inverse_printed(*(sp.Float(v, 30) for v in num), sp.Float(2.5, 30), sp.Float(1.7, 30))
    # the printed inverse: atan2 in (-pi, pi], so q_j in (-L_j, L_j]: q - 2 L on the far half of P4
    want = [v - 2 * L if v > L else v for v, L in zip(q, TAB.lengths, strict=True)]
    assert [float(v) for v in printed] == pytest.approx(want, abs=1e-9)


def test_torus_implicit_vanishes_on_the_torus_map():
    R, r = forms.radii()
    expr = forms.torus_implicit(*forms.torus(), R, r)
    assert sp.simplify(sp.expand_trig(expr)) == 0


def test_printed_lemma_1_differs_by_its_erratum_only():
    # Lemma 1 as printed differs from the torus' implicit equation only in the y^2 coefficient:
    # printed R^2 - 2 r^2 - 2, true -2 R^2 - 2 r^2 (the corrected form, checked above against the map)
    x, y, z = sp.symbols("x y z", real=True)
    R, r = sp.symbols("R r", positive=True)
    diff = sp.expand(forms.torus_implicit_printed(x, y, z, R, r) - forms.torus_implicit(x, y, z, R, r))
    assert sp.simplify(diff - (3 * R**2 - 2) * y**2) == 0


def test_copy_index_symbol_is_an_integer():
    # unfold's p = (-1)^j needs p^2 = 1, which holds for an integer j only
    assert sp.simplify((-1) ** (2 * forms.J)) == 1
    assert sp.simplify(forms.unfold(forms.unfold(sp.Rational(1, 3), 2 * forms.J + 1, forms.L), 0, forms.L)
                       - (2 * forms.J + 2) * forms.L + sp.Rational(1, 3)) == 0
