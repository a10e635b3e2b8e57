"""Admissible references, their analytic impacts and the unfolding of sampled trajectories."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Table, UnfoldedReference, simulate_plant, unfold_sampled
from hypothesis import given, settings
from hypothesis import strategies as st


def test_paper_reference_is_the_printed_line():
    ref = FreeBallReference(Table(3, 1), [1, 0], [1, 0.2])
    t = np.linspace(0, 50, 11)
    np.testing.assert_allclose(ref.y_inf(t), np.column_stack([t + 1, 0.2 * t]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_ball_impacts_hybrid_vs_analytic(seed):
    """The CasADi event model of a free ball hits the edges at the analytic times (1e-10)."""
    rng = np.random.default_rng(seed)
    table = Table(*rng.uniform(0.5, 4.0, 2))
    y0 = rng.uniform(0.05, 0.95, 2) * table.lengths
    v = rng.uniform(-2, 2, 2)
    ref = FreeBallReference(table, y0, v)
    T = 40.0
    res = simulate_plant(table, y0, v, np.linspace(0, T, 401))
    expected = [p for p in ref.impacts(T) if p[0] < T - 1e-6]
    assert len(expected) > 10
    got = sorted((i.time, i.edge) for i in res.impacts)
    assert len(got) == len(expected)
    for (te, we), (tg, wg) in zip(sorted(expected), got, strict=False):
        assert abs(te - tg) <= 1e-10
        if abs(te - tg) > 1e-12 or we == wg:  # equal times at a corner may come in either order
            assert we == wg
    np.testing.assert_allclose(res.q, ref.y(res.t), atol=1e-10)


def test_unfold_sampled_recovers_free_ball():
    table = Table(3, 1)
    ref = FreeBallReference(table, [1, 0.3], [1.1, -0.7])
    t = np.linspace(0, 30, 3001)
    u = unfold_sampled(table, t, ref.y(t))
    np.testing.assert_allclose(u.y_inf, ref.y_inf(t), atol=1e-12)
    exp = list(ref.impacts(30.0))
    np.testing.assert_allclose(u.impact_times, [p[0] for p in exp], atol=1e-9)
    assert list(u.impact_edges) == [p[1] for p in exp]


def test_unfold_sampled_recovers_controlled_trajectory(paper):
    """Section 3's construction applied to the hybrid model's folded q gives its q_inf."""
    from billiard_unfolding import simulate

    s = paper.replace(copy0=(0, 0), horizon=30.0, points=3001)
    r = simulate(s, method="hybrid")
    u = unfold_sampled(s.table, r.t, r.q, r.dq)
    np.testing.assert_allclose(u.y_inf, r.q_inf, atol=1e-9)
    hyb = [i.time for i in r.impacts]
    np.testing.assert_allclose(u.impact_times, hyb, atol=2e-3)  # linear interpolation on a 0.01 s grid


def test_unfolded_reference_folds():
    table = Table(2, 1)
    ref = UnfoldedReference(table, lambda t: [np.cos(t) + 1, 3 * t], lambda t: [-np.sin(t), 3],
                            lambda t: [-np.cos(t), 0])
    t = np.linspace(0, 3, 7)
    np.testing.assert_allclose(ref.y(t), table.fold(np.column_stack([np.cos(t) + 1, 3 * t])))


def test_bad_reference_start():
    with pytest.raises(ValueError, match="reference start"):
        FreeBallReference(Table(3, 1), [4, 0], [1, 0])
    with pytest.raises(ValueError, match="reference velocity"):
        FreeBallReference(Table(3, 1), [1, 0], [np.nan, 0])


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
    assert u.impact_edges == ("R",)
    assert np.allclose(u.impact_times, [0.125])      # 0.9 -> 1.3 reaches 1.0 a quarter of the way


@pytest.mark.parametrize("ref", [
    FreeBallReference(TAB, start=[1.0, 0.25], velocity=[0.7, -0.4]),
    UnfoldedReference(TAB, lambda s: [1.0 + s, 0.5], lambda s: [1.0, 0.0], lambda s: [0.0, 0.0]),
])
def test_references_are_frozen(ref):
    with pytest.raises(dataclasses.FrozenInstanceError):
        ref.table = Table(1.0, 1.0)


def test_sampled_unfolding_is_frozen_and_unfolded_repr_hides_callables():
    u = unfold_sampled(TAB, [0.0, 0.1], [[0.5, 0.5], [0.6, 0.5]])
    with pytest.raises(dataclasses.FrozenInstanceError):
        u.t = None
    ref = UnfoldedReference(TAB, lambda s: [1.0, 0.5], lambda s: [0.0, 0.0], lambda s: [0.0, 0.0])
    assert "lambda" not in repr(ref) and "y_inf_fn" not in repr(ref)


def test_free_ball_on_a_grid_of_times():
    ref = FreeBallReference(TAB, start=[1.0, 0.25], velocity=[0.7, -0.4])
    t = np.arange(6.0).reshape(2, 3)
    assert ref.dy_inf(t).shape == ref.ddy_inf(t).shape == ref.y_inf(t).shape == (2, 3, 2)
    assert np.array_equal(ref.dy_inf(t)[1, 2], [0.7, -0.4])


def test_free_ball_impacts_on_a_short_axis():
    # L2 = 0.5 < 1: crossings of q2 = k / 2 at t = (k / 2 - 0.25) / 1, k = 1..4
    tab = Table(3.0, 0.5)
    ref = FreeBallReference(tab, start=[1.0, 0.25], velocity=[0.0, 1.0])
    assert ref.impacts(2.0) == [(0.25, "T"), (0.75, "B"), (1.25, "T"), (1.75, "B")]


def test_unfold_sampled_rejects_bad_samples():
    with pytest.raises(ValueError, match="same number"):
        unfold_sampled(TAB, [0.0], [[0.5, 0.5]])
    with pytest.raises(ValueError, match="strictly increasing"):
        unfold_sampled(TAB, [0.0, 0.1, 0.1], [[0.5, 0.5]] * 3)
    with pytest.raises(ValueError, match="outside the table"):
        unfold_sampled(TAB, [0.0, 0.1], [[0.5, 0.5], [3.001, 0.5]])


def test_unfold_sampled_predicts_with_the_first_velocity():
    # y_inf = 0.9 + 4 t on an axis of length 1: at t = 0.1 the sample is 0.7 in P (1.3 unfolded) and its
    # velocity in P is already reflected (-4); the prediction must use the first velocity (+4)
    tab = Table(1.0, 1.0)
    u = unfold_sampled(tab, [0.0, 0.1], [[0.9, 0.5], [0.7, 0.5]], dy=[[4.0, 0.0], [-4.0, 0.0]])
    assert np.allclose(u.y_inf[:, 0], [0.9, 1.3])
    assert u.impact_edges == ("R",) and np.allclose(u.impact_times, [0.025])


def test_unfold_sampled_names_the_wall_on_a_long_axis():
    # L1 = 2.5: y_inf = 2.0 + 2 t crosses q1 = 2.5 (edge R) at t = 0.25, then 5.0 (edge L) at t = 1.5
    tab = Table(2.5, 1.7)
    ref = FreeBallReference(tab, start=[2.0, 0.5], velocity=[2.0, 0.0])
    ts = np.linspace(0.0, 2.0, 81)
    u = unfold_sampled(tab, ts, ref.y(ts))
    assert u.impact_edges == ("R", "L")
    assert np.allclose(u.impact_times, [0.25, 1.5])


def test_unfold_sampled_impact_times_stay_in_their_sample_interval():
    # samples within check_in_table's 1e-9 outside P: the interpolated crossing is clipped to [t0, t1]
    tab = Table(1.0, 1.0)
    u = unfold_sampled(tab, [0.0, 1.0], [[1.0 + 5e-10, 0.5], [0.9, 0.5]])
    assert u.impact_edges == ("R",) and u.impact_times[0] == 0.0
    u = unfold_sampled(tab, [0.0, 1.0], [[0.9, 0.5], [1.0 + 5e-10, 0.5]])
    assert u.impact_edges == ("R",) and u.impact_times[0] == 1.0
    # the previous sample and the new one (in the next copy) at the same unfolded value: the crossing is at t0
    u = unfold_sampled(tab, [0.0, 1.0], [[1.0 - 1e-10, 0.5], [1.0 + 1e-10, 0.5]])
    assert u.impact_edges == ("R",) and u.impact_times[0] == 0.0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1, 2, 3]), st.integers(0, 50))
def test_a_free_ball_on_a_grid_is_the_free_ball_at_each_time(seed, n, points):
    """On a grid (a 1-D t, computed axis by axis) the values are those at each time, to the bit."""
    from billiard_unfolding import Box

    rng = np.random.default_rng(seed)
    table = Box(*rng.uniform(0.5, 3, n)) if n != 2 else Table(*rng.uniform(0.5, 3, 2))
    ref = FreeBallReference(table, rng.uniform(0, 1, n) * table.lengths, rng.normal(size=n) * 3)
    t = np.sort(rng.uniform(0, 1e4, points))
    y, dy = ref.y_inf(t), ref.dy_inf(t)
    assert y.shape == dy.shape == (points, n)
    for k, tk in enumerate(t):
        np.testing.assert_array_equal(y[k], ref.y_inf(tk))
        np.testing.assert_array_equal(dy[k], ref.dy_inf(tk))
    np.testing.assert_array_equal(y, ref.y_inf(t[:, None])[:, 0])  # (the general path of any shape)
    np.testing.assert_array_equal(dy, ref.dy_inf(t[:, None])[:, 0])
