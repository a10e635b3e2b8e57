"""References: closed-form unfolding, analytic impacts, and the sampled unfolding of Section 3."""

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Table, UnfoldedReference, simulate_plant, unfold_sampled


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
