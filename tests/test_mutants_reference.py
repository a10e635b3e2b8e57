"""Tests that kill the mutants of reference.py the other tests let live (docs/guide/mutation.md).

Expected values: the straight line y0 + v t and its crossing times (k L - y0) / v computed by
hand, and the symbolic forms evaluated by CasADi at t = 0 (where 0 / t is NaN) and t = 2.5.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Table, UnfoldedReference
from billiard_unfolding.reference import unfold_sampled

TAB = Table(3.0, 1.0)


def _symbolic_values(ref, t):
    ts = ca.SX.sym("t")
    f = ca.Function("f", [ts], list(ref.symbolic(ts)))
    return [np.array(v).ravel() for v in f(t)]


@pytest.mark.parametrize("t", [0.0, 2.5])
def test_free_ball_symbolic_is_the_line(t):
    ref = FreeBallReference(TAB, start=[1.0, 0.25], velocity=[0.7, -0.4])
    y, dy, ddy = _symbolic_values(ref, t)
    assert np.allclose(y, [1.0 + 0.7 * t, 0.25 - 0.4 * t], rtol=0, atol=1e-15)
    assert np.array_equal(dy, [0.7, -0.4])
    assert np.array_equal(ddy, [0.0, 0.0])


@pytest.mark.parametrize("t", [0.0, 2.5])
def test_unfolded_symbolic_keeps_the_components(t):
    ref = UnfoldedReference(TAB, lambda s: [1.0 + s, 0.5 - 2 * s], lambda s: [1.0, -2.0], lambda s: [0.0, 3.0])
    y, dy, ddy = _symbolic_values(ref, t)
    assert np.allclose(y, [1.0 + t, 0.5 - 2 * t], rtol=0, atol=1e-15)
    assert np.array_equal(dy, [1.0, -2.0])
    assert np.array_equal(ddy, [0.0, 3.0])


def test_free_ball_derivatives_broadcast_over_times():
    ref = FreeBallReference(TAB, start=[1.0, 0.25], velocity=[0.7, -0.4])
    t = np.array([0.0, 1.0, 2.0])
    assert ref.dy_inf(t).shape == (3, 2) and ref.ddy_inf(t).shape == (3, 2)
    assert np.array_equal(ref.ddy_inf(t), np.zeros((3, 2)))


def test_free_ball_impacts_by_hand():
    # start on the left edge at rest along axis 0 (no impacts there, no 0/0); axis 1: v = -1
    ref = FreeBallReference(TAB, start=[0.0, 0.5], velocity=[0.0, -1.0])
    assert ref.impacts(3.0) == [(0.5, "B"), (1.5, "T"), (2.5, "B")]
    # an impact exactly at t_end is in (0, t_end]
    ref = FreeBallReference(TAB, start=[1.0, 0.0], velocity=[1.0, 0.2])
    assert ref.impacts(2.0) == [(2.0, "R")]
    ref = FreeBallReference(TAB, start=[1.5, 0.5], velocity=[-1.0, 0.0])
    assert ref.impacts(5.0) == [(1.5, "L"), (4.5, "R")]


def test_unfold_sampled_needs_matching_samples():
    y = [[0.5, 0.5], [0.6, 0.5], [0.7, 0.5]]
    with pytest.raises(ValueError, match="same number"):
        unfold_sampled(TAB, [0.0, 0.1], y)
    u = unfold_sampled(TAB, [0.0, 0.1], y[:2])          # two samples are enough
    assert np.allclose(u.y_inf, y[:2])


def test_unfold_sampled_extrapolates_from_the_third_sample():
    # a ball at 4 per unit time on an axis of length 1: y_inf = 0.5, 0.9, 1.3 (folded 0.7);
    # without the linear prediction at the third sample, 0.7 (copy 0) would be nearer to 0.9
    tab = Table(1.0, 1.0)
    t = np.array([0.0, 0.1, 0.2])
    y = np.array([[0.5, 0.5], [0.9, 0.5], [0.7, 0.5]])
    u = unfold_sampled(tab, t, y)
    assert np.allclose(u.y_inf[:, 0], [0.5, 0.9, 1.3])
    assert u.impact_walls == ("R",)
    assert np.allclose(u.impact_times, [0.125])      # 0.9 -> 1.3 reaches 1.0 a quarter of the way
