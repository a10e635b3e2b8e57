"""Tests that kill the mutants of controller.py the other tests let live (docs/guide/mutation.md).

The expected values come from the law (4) as printed in the paper, evaluated here with numpy on
random non-symmetric inputs (every gain and every axis different), from the characteristic
polynomial of Theorem 2 and from Table.sigma (numpy, not the CasADi Function).
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import Gains, Table
from billiard_unfolding.controller import controller_function, error_dynamics_matrix, sigma_function


def _law4(q, s, y, dy, ddy, qh, vh, g):
    l1, l2, k1, k2 = g[[0, 2]], g[[1, 3]], g[[4, 6]], g[[5, 7]]
    u = s * (ddy + k1 * (dy - vh) + k2 * (y - qh))              # (4e), (4f)
    return u, vh + l1 * (q - qh), s * u + l2 * (q - qh)         # (4a)-(4d)


@pytest.mark.parametrize("seed", range(5))
def test_controller_function_is_law_4(seed):
    rng = np.random.default_rng(seed)
    q, y, dy, ddy, qh, vh = (rng.normal(size=2) * 3 for _ in range(6))
    s = rng.choice([-1.0, 1.0], size=2)
    g = rng.uniform(0.3, 4.0, size=8)
    out = controller_function()(q_inf=q, sigma=s, y_inf=y, dy_inf=dy, ddy_inf=ddy, qhat=qh, vhat=vh, gains=g)
    for name, want in zip(("u", "dqhat", "dvhat"), _law4(q, s, y, dy, ddy, qh, vh, g), strict=True):
        assert np.allclose(np.array(out[name]).ravel(), want, rtol=1e-13, atol=1e-13), name


def test_sigma_function_equals_table_sigma():
    tab = Table(2.5, 1.7)
    q = np.array([[0.0, 0.0], [2.5, 1.7], [2.6, -0.1], [5.0, 3.4], [-2.5, -1.7], [7.4, 5.2], [-0.01, 3.3],
                  [12.6, -6.9]])
    f = sigma_function()
    got = np.array([np.array(f(qq, tab.lengths)).ravel() for qq in q])
    assert np.array_equal(got, tab.sigma(q))


@pytest.mark.parametrize("seed", range(3))
def test_error_matrix_has_the_theorem_2_polynomial(seed):
    l1, l2, k1, k2 = np.random.default_rng(seed).uniform(0.2, 5.0, size=4)
    want = np.polymul([1.0, l1, l2], [1.0, k1, k2])            # (s^2 + l1 s + l2)(s^2 + k1 s + k2)
    assert np.allclose(np.poly(error_dynamics_matrix(l1, l2, k1, k2)), want, rtol=1e-10)


def test_gains_axis_vector_and_decay_rate():
    g = Gains(observer=(1.0, 2.0, 3.0, 4.0), controller=(5.0, 6.0, 7.0, 8.0))
    assert g.axis(0) == (1.0, 2.0, 5.0, 6.0)
    assert g.axis(1) == (3.0, 4.0, 7.0, 8.0)
    assert g.vector().tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    # roots of s^2 + a s + b, taken by hand: the slowest of the four quadratics sets the rate
    rates = []
    for a, b in ((1.0, 2.0), (5.0, 6.0), (3.0, 4.0), (7.0, 8.0)):
        disc = a * a - 4 * b
        rates.append(a / 2 if disc < 0 else (a - np.sqrt(disc)) / 2)
    assert np.isclose(g.decay_rate(), min(rates), rtol=1e-10)
    assert np.allclose(np.sort_complex(g.eigenvalues()),
                       np.sort_complex(np.concatenate([np.roots([1, a, b]) for a, b in
                                                       ((1, 2), (5, 6), (3, 4), (7, 8))])))


@pytest.mark.parametrize(("kw", "match"), [
    ({"observer": (1.0, 1.0, 1.0)}, r"observer gains must be 4 numbers \('l11', 'l12', 'l21', 'l22'\), got 3"),
    ({"controller": (1.0,) * 5}, r"controller gains must be 4 numbers \('k11', 'k12', 'k21', 'k22'\), got 5"),
    ({"observer": (1.0, 1.0, 0.0, 1.0)}, "gain l21 must be a finite number > 0"),
    ({"controller": (1.0, 1.0, 1.0, -2.0)}, "gain k22 must be a finite number > 0"),
])
def test_bad_gains_name_the_gain(kw, match):
    with pytest.raises(ValueError, match=match):
        Gains(**kw)


def test_default_gains_are_all_one():
    # the documented default (the paper's "ones" gains): every l and k equal to 1
    assert Gains().vector().tolist() == [1.0] * 8


def test_gains_are_frozen():
    import dataclasses

    with pytest.raises(dataclasses.FrozenInstanceError):
        Gains().observer = (2.0, 2.0, 2.0, 2.0)
