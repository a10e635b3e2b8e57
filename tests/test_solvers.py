"""Both solvers of the closed loop: the closed form and the hybrid model against each other and
against references written here (expm, quadratic impact times, lattice crossings)."""

from __future__ import annotations

import math
import re
from datetime import timedelta

import numpy as np
import pytest
from analytic import error_states, flights, law4_matrix, theorem2_deviation
from billiard_unfolding import (
    FreeBallReference,
    Gains,
    Scenario,
    Table,
    UnfoldedReference,
    paper_example,
    simulate,
)
from billiard_unfolding.controller import controller_function, error_dynamics_matrix, sigma_function
from billiard_unfolding.exact import axis_matrix, simulate_exact
from billiard_unfolding.hybrid import EDGE_EPS, HeldForcePlant, simulate_hybrid, simulate_plant
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm
from scipy.optimize import brentq

TAB = Table(3.0, 1.0)
GAINS = Gains(observer=(2.0, 1.5, 3.0, 2.0), controller=(1.5, 0.8, 2.5, 1.2))


def _scenario(**kw):
    ref = FreeBallReference(TAB, start=[1.0, 0.3], velocity=[0.9, -0.35])
    base = {"table": TAB, "reference": ref, "gains": GAINS, "q0": [2.2, 0.8], "dq0": [-0.4, 0.6],
            "qhat0": [1.9, 0.5], "vhat0": [0.1, -0.2], "horizon": 12.0, "points": 101}
    return Scenario(**(base | kw))


def _theorem2(sc, t):
    """(q_inf, dq_inf) on ``t`` from the error dynamics of Theorem 2 (one expm per time)."""
    ref = sc.reference
    q, dq = np.empty((t.size, 2)), np.empty((t.size, 2))
    for j in (0, 1):
        E = error_dynamics_matrix(*sc.gains.axis(j))
        y0, v = ref.start[j], ref.velocity[j]
        e0 = np.array([sc.q0_inf[j] - y0, sc.dq0_inf[j] - v, sc.q0_inf[j] - sc.qhat0[j],
                       sc.dq0_inf[j] - sc.vhat0[j]])
        e = np.array([expm(E * tk) @ e0 for tk in t])
        q[:, j] = y0 + v * t + e[:, 0]
        dq[:, j] = v + e[:, 1]
    return q, dq


def _check(sc, r, idx):
    q, dq = _theorem2(sc, r.t[idx])
    assert np.allclose(r.q_inf[idx], q, rtol=0, atol=1e-9)
    assert np.allclose(r.dq_inf[idx], dq, rtol=0, atol=1e-9)


def _error_mp(sc, j, t):
    """``q_inf_j - y_inf_j`` at ``t`` from ``expm(A t) e(0)`` in 40-digit arithmetic (mpmath), A from law (4)."""
    import mpmath as mp

    with mp.workdps(40):
        A = mp.matrix(law4_matrix(*sc.gains.axis(j)).tolist())
        y0, v = sc.reference.start[j], sc.reference.velocity[j]
        q, dq = sc.q0_inf[j], sc.dq0_inf[j]
        e0 = mp.matrix([q - y0, dq - v, q - sc.qhat0[j], dq - sc.vhat0[j]])
        return float((mp.expm(A * mp.mpf(t)) * e0)[0])


@pytest.mark.parametrize("gains", ["repeated", "distinct"])
@pytest.mark.parametrize("horizon", [100.0, 1000.0, 1e4])
@pytest.mark.parametrize("grid", ["uniform", "given"])
def test_closed_form_is_exact_to_rounding_at_long_horizons(gains, horizon, grid):
    # the paper's gains (all 1) give the error dynamics the repeated eigenvalues of
    # (s^2 + s + 1)^2; once the transient has died |q_inf - y_inf| must be at rounding level
    sc = paper_example(horizon=horizon, points=1001)
    if gains == "distinct":
        sc = Scenario(**(sc.__dict__ | {"gains": Gains((2.5, 2.0, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0))}))
    t = None if grid == "uniform" else np.unique(np.concatenate([np.linspace(0, horizon, 777), [horizon / 3]]))
    r = simulate_exact(sc, t=t, impacts=False)
    for k in sorted({1, 2, 5, r.t.size // 3, r.t.size // 2, r.t.size - 1}):
        for j in (0, 1):
            want = _error_mp(sc, j, r.t[k])
            got = r.q_inf[k, j] - r.y_inf[k, j]
            assert abs(got - want) / (1.0 + abs(r.y_inf[k, j])) <= 1e-12, (r.t[k], j, got, want)


def test_long_uniform_grid_is_theorem_2():
    # more than 4096 points: the uniform grid is evaluated in blocks, each block from its own start
    sc = _scenario(points=9001)
    r = simulate_exact(sc, impacts=False)
    _check(sc, r, np.array([0, 1, 4095, 4096, 4097, 8191, 8192, 8193, 9000]))


def test_given_grid_longer_than_one_chunk_is_theorem_2():
    # a given grid is evaluated from the anchors' series in chunks of 8192 points
    sc = _scenario()
    t = np.sort(np.random.default_rng(7).uniform(0.0, 12.0, 9000))
    r = simulate_exact(sc, t=t, impacts=False)
    _check(sc, r, np.array([0, 8190, 8191, 8192, 8193, 8999]))


@pytest.mark.parametrize("grid", [[0.7, 1.3, 2.9, 6.1, 11.5], [4.0], [0.0, 0.25, 5.5, 12.0]])
def test_given_grids_are_theorem_2(grid):
    # a grid that starts after 0, a single time, an uneven grid from 0
    sc = _scenario()
    r = simulate_exact(sc, t=grid, impacts=False)
    _check(sc, r, np.arange(len(grid)))


@pytest.mark.parametrize("grid", [None, [0.0, 0.5, 3.0]])
def test_the_first_grid_point_is_the_initial_state_itself(grid):
    # the state is the reference plus the error, and y0 + (q0 - y0) is not q0 in floating point
    # for these numbers (nor is v + (dq0 - v) dq0): at t = 0 the result holds the scenario's state
    ref = FreeBallReference(TAB, start=[1.0, 0.3], velocity=[0.9, 1.1])
    sc = Scenario(table=TAB, reference=ref, gains=GAINS, q0=[0.3, 0.8], dq0=[0.3, 0.2], qhat0=[1.3, 0.5],
                  vhat0=[0.1, -0.2], horizon=3.0, points=7)
    assert 1.0 + (0.3 - 1.0) != 0.3 and 0.9 + (0.3 - 0.9) != 0.3 and 1.1 + (0.2 - 1.1) != 0.2
    r = simulate_exact(sc, t=grid)
    assert r.t[0] == 0.0
    assert r.q_inf[0].tolist() == sc.q0_inf.tolist() and r.dq_inf[0].tolist() == sc.dq0_inf.tolist()
    assert r.qhat[0].tolist() == sc.qhat0.tolist() and r.vhat[0].tolist() == sc.vhat0.tolist()


def _on_reference(start, velocity, horizon, points=201):
    ref = FreeBallReference(TAB, start=start, velocity=velocity)
    return Scenario(table=TAB, reference=ref, gains=GAINS, q0=start, dq0=velocity, qhat0=start, vhat0=velocity,
                    horizon=horizon, points=points)


@pytest.mark.usefixtures("exact_search")
def test_impact_count_is_the_analytic_count():
    # axis 0: (3 k - 1) / 0.9 <= 20 for k = 1..6; axis 1: (k - 0.3) / -0.35 <= 20 for k = 0..-6: 13 impacts
    sc = _on_reference([1.0, 0.3], [0.9, -0.35], 20.0)
    analytic = sc.reference.impacts(20.0)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == [w for _, w in analytic]
    assert np.allclose([i.time for i in r.impacts], [t for t, _ in analytic], atol=1e-9)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(analytic) == 13


@pytest.mark.usefixtures("exact_search")
def test_two_walls_close_in_time_are_not_a_corner():
    # fast ball: the right edge at t = 0.01 + 1e-10, the top edge at t = 0.01; 1e-10 apart in time
    # is 1e-8 apart in space (> 1e-9 L): two impacts, each reflecting only its own axis
    sc = _on_reference([2.0 - 1e-8, 0.0], [100.0, 100.0], 0.015, points=16)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["T", "R"]
    assert r.impacts[0].time == pytest.approx(0.01, abs=1e-13)
    assert r.impacts[1].time == pytest.approx(0.01 + 1e-10, abs=1e-13)
    assert np.allclose(r.impacts[0].v_before, [100.0, 100.0]) and np.allclose(r.impacts[0].v_after, [100.0, -100.0])
    assert np.allclose(r.impacts[1].v_before, [100.0, -100.0]) and np.allclose(r.impacts[1].v_after, [-100.0, -100.0])


def test_too_long_horizon_names_a_positive_bound():
    sc = _scenario(horizon=1e12)
    with pytest.raises(ValueError, match="too long for the closed form") as err:
        simulate_exact(sc, t=[1.0, 1e12])
    bound = float(re.search(r"\(T <= ([^)]+)\)", str(err.value)).group(1))
    assert 1.0 < bound < 1e12


def test_grid_from_t_equal_one_is_theorem_2():
    sc = _scenario()
    r = simulate_exact(sc, t=[1.0, 2.0, 3.5], impacts=False)
    _check(sc, r, np.arange(3))


def test_too_long_uniform_horizon_is_refused_without_impacts():
    with pytest.raises(ValueError, match="too long for the closed form"):
        simulate_exact(_scenario(horizon=1e12, points=2), impacts=False)


@pytest.mark.usefixtures("exact_search")
@pytest.mark.parametrize(("speed", "horizon"), [(0.005, 600.0), (0.0004, 6000.0)])
def test_impacts_after_a_first_block_without_any(speed, horizon):
    # one crossing, at t = (3 - 1) / speed = 400 s or 5000 s, after thousands of anchors without
    # crossings (H = 1 / (2 |A|_inf) = 1 / 15.4 s for these gains): at 5000 s after more than the
    # 65536 anchors searched as one block, the search goes on through a first block without any
    sc = _on_reference([1.0, 0.5], [speed, 0.0], horizon, points=61)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["R"]
    assert r.impacts[0].time == pytest.approx(2.0 / speed, rel=1e-12)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == 1


@pytest.mark.parametrize(("start", "velocity", "first"), [
    ([0.0, 0.4], [-0.8, 0.3], [(0.0, "L")]),        # on the left edge moving out: an impact at t = 0
    ([3.0, 0.4], [0.8, 0.3], [(0.0, "R")]),         # right edge moving out
    ([0.0, 0.4], [0.8, 0.3], []),                   # left edge moving in: none at t = 0
    ([3.0, 1.0], [0.8, 0.3], [(0.0, "R"), (0.0, "T")]),   # top right corner moving out of both
])
@pytest.mark.usefixtures("exact_search")
def test_edge_starts_on_the_reference(start, velocity, first):
    # the ball on its reference: the impacts at t = 0 from the start rule, then the analytic ones
    sc = _on_reference(start, velocity, 8.0)
    r = simulate_exact(sc)
    want = first + sc.reference.impacts(8.0)
    assert [i.edge for i in r.impacts] == [w for _, w in want]
    assert np.allclose([i.time for i in r.impacts], [t for t, _ in want], atol=1e-9)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(want)
    for imp in r.impacts[:len(first)]:
        assert imp.v_before == tuple(velocity)
        flipped = {a for a in (0, 1) if (start[a] == 0.0 and velocity[a] < 0) or
                   (start[a] == TAB.lengths[a] and velocity[a] > 0)}
        assert imp.v_after == tuple(-v if a in flipped else v for a, v in enumerate(velocity))


@pytest.mark.usefixtures("exact_search")
@pytest.mark.parametrize("copy", [(2, 0), (3, 0), (-2, 1), (4, 3)])
@pytest.mark.parametrize(("q0", "dq0"), [([0.0, 0.4], [-0.8, 0.3]), ([3.0, 0.4], [0.8, 0.3]),
                                         ([0.0, 0.4], [0.8, 0.3]), ([3.0, 0.4], [-0.8, 0.3])])
def test_edge_start_in_any_copy_is_one_impact_at_most(copy, q0, dq0):
    # a ball that starts on an edge (of any copy of P_inf) hits it at t = 0 if it moves out of P,
    # and never again in the next instants: no second impact on the same edge near t = 0
    ref = FreeBallReference(TAB, start=[1.0, 0.5], velocity=[0.3, 0.2])
    sc = Scenario(table=TAB, reference=ref, gains=GAINS, q0=q0, dq0=dq0, copy0=copy, horizon=2.0, points=21)
    r = simulate_exact(sc)
    early = [(i.time, i.edge) for i in r.impacts if i.time < 0.1]
    moving_out = (q0[0] == 0.0 and dq0[0] < 0) or (q0[0] == 3.0 and dq0[0] > 0)
    assert early == ([(0.0, "L" if q0[0] == 0.0 else "R")] if moving_out else [])
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(r.impacts)


@pytest.mark.usefixtures("exact_search")
@pytest.mark.parametrize("copy", [(0, 2), (0, 5)])
def test_edge_start_on_a_line_that_rounds_up(copy):
    # L2 = 0.1: the top edge of copy 2 is the line 3 L2 = 0.30000000000000004, and 0.30000000000000004 / 0.1
    # rounds above 3 (copy 5: the line 5 L2, which the snap makes 0.5, exact); the ball starts there moving into P: no
    # impact at t = 0
    tab = Table(3.0, 0.1)
    ref = FreeBallReference(tab, start=[1.0, 0.05], velocity=[0.3, 0.02])
    sc = Scenario(table=tab, reference=ref, gains=GAINS, q0=[1.0, 0.1], dq0=[0.3, -0.5], copy0=copy,
                  qhat0=tab.unfold([1.0, 0.1], copy), vhat0=tab.unfold_velocity([0.3, -0.5], copy),
                  horizon=0.1, points=11)
    r = simulate_exact(sc)
    assert [i for i in r.impacts if i.time < 0.05] == []
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(r.impacts)


@pytest.mark.parametrize(("q0", "dq0", "want"), [
    ([0.0, 0.4], [-0.8, 0.3], [(0, 0)]),               # the left edge (side 0), moving out
    ([3.0, 0.4], [0.8, 0.3], [(0, 1)]),                # the right edge (side 1), moving out
    ([1.0, 0.0], [0.2, -0.5], [(1, 0)]),               # the bottom edge
    ([1.0, 1.0], [0.2, 0.5], [(1, 1)]),                # the top edge
    ([3.0, 0.0], [0.8, -0.5], [(0, 1), (1, 0)]),       # a corner, out of both
    ([0.0, 1.0], [0.8, 0.5], [(1, 1)]),                # a corner, in along axis 0, out along axis 1
    ([1.0, 0.0], [0.2, 0.0], []),                      # along the edge
    ([1.0, 1e-15], [0.2, -0.5], []),                   # off the edge, with no tolerance given
])
def test_start_impacts_is_the_edge_rule(q0, dq0, want):
    # on the edge q_j = 0 (side 0) or q_j = L_j (side 1) of P and moving out of P along axis j
    from billiard_unfolding.exact import start_impacts

    assert start_impacts(q0, dq0, TAB.lengths) == want
    # within the tolerance of an edge counts as on it, per axis
    assert start_impacts([1.0, 1e-15], [0.2, -0.5], TAB.lengths, tol=(0.0, 2e-15)) == [(1, 0)]
    assert start_impacts([3.0 - 1e-15, 0.5], [0.2, -0.5], TAB.lengths, tol=(2e-15, 0.0)) == [(0, 1)]


@pytest.mark.parametrize("t", [[0.0], [2.5]])
def test_a_one_point_grid_has_no_impacts_counted_or_listed(t):
    # impacts lie in [t_0, t_end): on a grid of one time there are none, not even the t = 0 impact
    # of a start on an edge moving out (which a grid [0, T] lists)
    sc = _on_reference([0.0, 0.4], [-0.8, 0.3], 4.0)
    assert [(i.time, i.edge) for i in simulate_exact(sc, t=[0.0, 4.0]).impacts][:1] == [(0.0, "L")]
    assert simulate_exact(sc, t=t).impacts == ()
    assert simulate_exact(sc, t=t, impacts="count").info["impact_count"] == 0


@pytest.mark.parametrize(("copy", "dq1", "first"), [
    ((0, 5), 0.5, []),            # moving in: q_inf2 falls from the line 6 L2, 6 L2 / L2 rounds above 6
    ((0, 5), -0.5, ["B"]),        # moving out: q_inf2 rises from the line 6 L2
    ((0, -7), -0.5, ["B"]),       # moving out: q_inf2 rises from the line -6 L2, -6 L2 / L2 rounds below -6
    ((0, -7), 0.5, []),           # moving in: q_inf2 falls from the line -6 L2
])
def test_a_start_on_the_lower_edge_of_an_odd_copy_is_on_the_line_above_it(copy, dq1, first):
    # in an odd copy c the unfolding is q_inf = (c + 1) L - q: the edge q = 0 is the line (c + 1) L
    # (not (c - 1) L, which has the same parity and so the same edge name).  With L2 = 0.1 the lines
    # 6 L2 = 0.6000000000000001 and -6 L2 divide by L2 to just above 6 and just below -6: the start's
    # own line is then counted once more unless it is excluded, at t = 0, as a second impact
    tab = Table(3.0, 0.1)
    ref = FreeBallReference(tab, start=[1.0, 0.05], velocity=[0.3, 0.02])
    assert abs(tab.unfold([1.0, 0.0], copy)[1]) / 0.1 != 6.0
    sc = Scenario(table=tab, reference=ref, gains=GAINS, q0=[1.0, 0.0], dq0=[0.3, dq1], copy0=copy,
                  qhat0=tab.unfold([1.0, 0.0], copy), vhat0=tab.unfold_velocity([0.3, dq1], copy),
                  horizon=0.1, points=11)
    r = simulate_exact(sc)
    assert [(i.time, i.edge) for i in r.impacts if i.time < 0.05] == [(0.0, e) for e in first]
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(r.impacts)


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


HANG_GUARD = timedelta(seconds=60)
FAST = settings(max_examples=40, deadline=HANG_GUARD, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=12, deadline=HANG_GUARD, suppress_health_check=[HealthCheck.too_slow])

lengths = st.floats(0.5, 4.0)
gain = st.floats(0.3, 3.0)
speed = st.floats(-3.0, 3.0)


@st.composite
def ball(draw, table: Table, fast: bool = False):
    """A start in P (inside, on an edge or on a corner) and a velocity."""
    L = table.lengths
    q = []
    for j in (0, 1):
        kind = draw(st.sampled_from(["inside", "inside", "low", "high"]))
        q.append({"inside": draw(st.floats(0.0, 1.0)) * L[j], "low": 0.0, "high": L[j]}[kind])
    v = st.one_of(st.floats(-300.0, 300.0), speed) if fast else speed
    return np.array(q), np.array([draw(v), draw(v)])


@st.composite
def free_ball(draw, fast: bool = False):
    table = Table(draw(lengths), draw(lengths))
    q0, v0 = draw(ball(table, fast))
    horizon = draw(st.floats(0.3, 4.0))
    return table, q0, v0, horizon


def free_scenario(table, q0, v0, horizon, points=11):
    """A closed loop that is a free ball: reference and observer start on the ball, copy P_00."""
    return Scenario(table=table, reference=FreeBallReference(table, q0, v0), gains=Gains(),
                    q0=q0, dq0=v0, copy0=(0, 0), qhat0=q0, vhat0=v0, horizon=horizon, points=points)


def analytic_impacts(table, q0, v0, horizon):
    """``(time, wall)`` of a free ball from ``q0`` with velocity ``v0`` in ``[0, T)``, edge rule included."""
    out = []
    for j in (0, 1):
        L, q, v = table.lengths[j], q0[j], v0[j]
        if v == 0.0:
            continue
        end = q + v * horizon
        if v > 0:
            ks = range(math.floor(q / L) + 1, math.ceil(end / L))
        else:
            ks = range(math.floor(end / L) + 1, math.ceil(q / L))
        for k in ks:
            out.append(((k * L - q) / v, "LRBT"[2 * j + k % 2]))
        if (q == 0.0 and v < 0) or (q == L and v > 0):  # starts on an edge moving out
            out.append((0.0, "LRBT"[2 * j + (0 if q == 0.0 else 1)]))
    return sorted(out)


def not_at_horizon(table, q0, v0, horizon, margin=1e-6):
    """No lattice crossing within ``margin`` of the horizon (the [0, T) boundary is a convention)."""
    for j in (0, 1):
        L, v = table.lengths[j], v0[j]
        if v != 0.0:
            r = (q0[j] + v * horizon) / L
            if abs(r - round(r)) * L < margin * max(1.0, abs(v)):
                return False
    return True


# ------------------------------------------------------------------ closed form vs expm
@FAST
@given(data=st.data())
def test_exact_states_equal_expm_on_any_grid(data):
    table = Table(data.draw(lengths), data.draw(lengths))
    g = [data.draw(gain) for _ in range(8)]
    ref = FreeBallReference(table, [data.draw(st.floats(0, 1)) * table.L1, data.draw(st.floats(0, 1)) * table.L2],
                            [data.draw(speed), data.draw(speed)])
    q0, v0 = data.draw(ball(table))
    horizon = data.draw(st.floats(0.5, 30.0))
    sc = Scenario(table=table, reference=ref, gains=Gains(tuple(g[:4]), tuple(g[4:])), q0=q0, dq0=v0,
                  copy0=(data.draw(st.integers(-3, 3)), data.draw(st.integers(-3, 3))), horizon=horizon,
                  points=data.draw(st.integers(2, 300)))
    uniform = data.draw(st.booleans())
    if uniform:
        t = sc.t
    else:
        inner = data.draw(st.lists(st.floats(0.0, horizon), min_size=1, max_size=200))
        t = np.unique(np.concatenate([[0.0], inner, [horizon]]))
    r = simulate_exact(sc, t=None if uniform else t, impacts=False)
    for j in (0, 1):
        M = axis_matrix(g[2 * j], g[2 * j + 1], g[4 + 2 * j], g[5 + 2 * j], ref.start[j], ref.velocity[j])
        z0 = np.array([sc.q0_inf[j], sc.dq0_inf[j], 0.0, 0.0, 0.0, 1.0])
        pick = np.unique(np.linspace(0, len(t) - 1, 12).astype(int))
        want = np.array([expm(M * t[i]) @ z0 for i in pick])
        scale = 1.0 + np.abs(want[:, 0]).max()
        assert np.allclose(r.q_inf[pick, j], want[:, 0], rtol=0, atol=1e-9 * scale)
        assert np.allclose(r.vhat[pick, j], want[:, 3], rtol=0, atol=1e-9 * (1.0 + np.abs(want[:, 3]).max()))


@pytest.mark.usefixtures("exact_search")
@FAST
@given(data=st.data())
def test_exact_impacts_do_not_depend_on_the_grid(data):
    table = Table(data.draw(lengths), data.draw(lengths))
    q0, v0 = data.draw(ball(table, fast=True))
    ref = FreeBallReference(table, [0.3 * table.L1, 0.6 * table.L2], [data.draw(speed), data.draw(speed)])
    sc = Scenario(table=table, reference=ref, q0=q0, dq0=v0, horizon=data.draw(st.floats(0.5, 10.0)),
                  points=data.draw(st.integers(2, 50)))
    a = simulate_exact(sc)
    inner = data.draw(st.lists(st.floats(0.0, sc.horizon), min_size=1, max_size=100))
    t = np.unique(np.concatenate([[0.0], inner, [sc.horizon]]))
    b = simulate_exact(sc, t=t)
    assert [i.edge for i in a.impacts] == [i.edge for i in b.impacts]
    assert np.allclose([i.time for i in a.impacts], [i.time for i in b.impacts], rtol=0, atol=1e-9)


# ------------------------------------------------------------------------- free ball
@pytest.mark.usefixtures("exact_search")
@FAST
@given(free_ball(fast=True))
def test_exact_free_ball_impacts_are_the_lattice_crossings(case):
    table, q0, v0, horizon = case
    assume(not_at_horizon(table, q0, v0, horizon))
    r = simulate_exact(free_scenario(table, q0, v0, horizon, points=2))
    want = analytic_impacts(table, q0, v0, horizon)
    assert len(r.impacts) == len(want)
    got = sorted((round(i.time, 9), i.edge) for i in r.impacts)
    want = sorted((round(t, 9), w) for t, w in want)
    assert [w for _, w in got] == [w for _, w in want]
    assert np.allclose([t for t, _ in got], [t for t, _ in want], rtol=1e-12, atol=2e-9)
    # each impact reverses the normal velocity in P and keeps the tangential one
    for i in r.impacts:
        j = 0 if i.edge in "LR" else 1
        assert i.v_after[j] == pytest.approx(-i.v_before[j])
        assert np.sign(i.v_before[j]) == (1 if i.edge in "RT" else -1)


@SLOW
@given(free_ball())
def test_hybrid_plant_free_ball_impacts_are_the_lattice_crossings(case):
    table, q0, v0, horizon = case
    assume(not_at_horizon(table, q0, v0, horizon))
    r = simulate_plant(table, q0, v0, np.linspace(0.0, horizon, 5))
    want = analytic_impacts(table, q0, v0, horizon)
    assert len(r.impacts) == len(want)
    got = sorted((i.time, i.edge) for i in r.impacts)
    assert np.allclose([t for t, _ in got], [t for t, _ in want], rtol=0, atol=1e-7)
    assert sorted(w for _, w in got) == sorted(w for _, w in want)


# ------------------------------------------------------------------- hybrid vs exact
@st.composite
def closed_loop(draw):
    table = Table(draw(lengths), draw(lengths))
    g = tuple(draw(st.floats(0.5, 2.0)) for _ in range(8))
    ref = FreeBallReference(table, [draw(st.floats(0, 1)) * table.L1, draw(st.floats(0, 1)) * table.L2],
                            [draw(st.floats(-1.5, 1.5)), draw(st.floats(-1.5, 1.5))])
    q0, v0 = draw(ball(table))
    copy0 = (draw(st.integers(-1, 1)), draw(st.integers(-1, 1)))
    return Scenario(table=table, reference=ref, gains=Gains(g[:4], g[4:]), q0=q0, dq0=v0, copy0=copy0,
                    horizon=draw(st.floats(0.5, 6.0)), points=draw(st.integers(2, 40)))


def well_posed(sc, exact) -> bool:
    """Away from the measure-zero cases where the two models may legitimately differ."""
    L = sc.table.lengths
    for i in exact.impacts:
        j = 0 if i.edge in "LR" else 1
        if abs(i.v_before[j]) < 1e-3:  # grazing: the hybrid model may call it resting contact
            return False
        if sc.horizon - i.time < 1e-5:  # at the horizon: [0, T) is a convention
            return False
    same_wall = {}
    for i in exact.impacts:  # a shallow excursion past an edge (two crossings of one line
        # within 0.2 s): CasADi 3.8 locates such near-grazing events less precisely on a
        # coarse output grid (measured: 4e-4 in the velocity at 2 points, 1e-9 at 3001)
        if i.time - same_wall.get(i.edge, -1.0) < 0.2:
            return False
        same_wall[i.edge] = i.time
    # starts on (or within 1e-9 L of) an edge with no normal velocity, sliding along it: the
    # hybrid model may rest there, the closed form mirrors
    on_edge = (sc.q0 <= 1e-9 * L) | (sc.q0 >= L * (1 - 1e-9))
    return not np.any(on_edge & (np.abs(sc.dq0) < 1e-3))


@SLOW
@given(closed_loop())
def test_hybrid_and_exact_agree_in_p_inf_and_impacts(sc):
    ex = simulate_exact(sc)
    assume(well_posed(sc, ex))
    hy = simulate_hybrid(sc)
    scale = 1.0 + np.abs(ex.q_inf).max()
    assert np.abs(hy.q_inf - ex.q_inf).max() < 1e-6 * scale
    assert len(hy.impacts) == len(ex.impacts)
    for a, b in zip(sorted(hy.impacts, key=lambda i: (i.time, i.edge)),
                    sorted(ex.impacts, key=lambda i: (i.time, i.edge)), strict=True):
        assert abs(a.time - b.time) < 1e-6
    assert sorted(i.edge for i in hy.impacts) == sorted(i.edge for i in ex.impacts)
    # both record a corner's velocities before and after both reflections; the hybrid model's
    # impact is located ~1e-9 L past the edge, where a force |u| has changed a normal speed |v| by
    # up to |u| 1e-9 L / |v| (measured: 1.6e-5 for |v| = 1e-3 under |u| = 4)
    umax = float(np.nanmax(np.abs(ex.u))) if ex.u.size else 0.0
    for a, b in zip(sorted(hy.impacts, key=lambda i: (i.time, i.edge)),
                    sorted(ex.impacts, key=lambda i: (i.time, i.edge)), strict=True):
        vn = min(abs(v) for v in b.v_before if abs(v) > 0) if any(b.v_before) else 1.0
        tol = 1e-5 + 2 * 1e-9 * sc.table.lengths.max() * umax / vn
        assert np.allclose(a.v_after, b.v_after, atol=tol), (a, b, tol)
    # the hybrid model keeps the ball in P
    L = sc.table.lengths
    assert np.all(hy.q >= 0.0) and np.all(hy.q <= L)
    assert hy.info["max_outside"] < 1e-6 * L.max()


@st.composite
def start_just_off_an_edge(draw):
    """A closed loop whose ball starts at rest within (0, 1e-5] of an edge (any of the four).

    The other axis starts inside P: on an edge too, at rest or moving out, an event at t = 0
    would find the ball on the first edge with no normal velocity, and the hybrid model rests it
    there (grazing contact) where the closed form mirrors (see ``well_posed``)."""
    sc = draw(closed_loop())
    j, side = draw(st.integers(0, 1)), draw(st.integers(0, 1))
    d = draw(st.one_of(st.floats(1e-9, 1e-7), st.floats(0.0, 1e-5)))
    L = sc.table.lengths
    q0, dq0 = sc.q0.copy(), sc.dq0.copy()
    q0[j], dq0[j] = (d if side == 0 else L[j] - d), 0.0
    q0[1 - j] = draw(st.floats(0.01, 0.99)) * L[1 - j]
    return sc.replace(q0=q0, dq0=dq0, horizon=draw(st.floats(0.5, 2.0))), j, side, d


def _line_crossings(sc, j: int, t: np.ndarray) -> np.ndarray:
    """Where q_inf_j crosses a lattice line between the points of the fine grid ``t`` (the states alone)."""
    x = simulate_exact(sc, t=t, impacts=False).q_inf[:, j] / sc.table.lengths[j]
    k = np.floor(x)
    return t[1:][k[1:] != k[:-1]]


@pytest.mark.usefixtures("exact_search")
@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(start_just_off_an_edge(), st.integers(-3, 3))
def test_closed_form_sees_a_turn_right_after_a_start_at_rest(case, copy):
    """A ball at rest just off an edge, in an even or odd copy: every crossing of the edge's line in
    the first 0.02 s, however close to the start and however small the excursion, is an impact."""
    sc, j, _, d = case
    c = list(sc.copy0)
    c[j] = copy
    sc = sc.replace(copy0=tuple(c), horizon=0.02, points=2)
    assume(d > 1e-12)
    t = np.linspace(0.0, 0.02, 100_001)   # 2e-7 s apart
    want = _line_crossings(sc, j, t)
    assume(np.all(np.diff(want) > 1e-6))   # crossings the fine grid separates
    got = np.array([i.time for i in simulate_exact(sc).impacts if (i.edge in "LR") == (j == 0)])
    assert got.size == want.size
    assert np.all(np.abs(got - want) <= 2e-7 + 1e-12)


@pytest.mark.usefixtures("exact_search")
def test_closed_form_sees_the_turn_of_a_ball_at_rest_at_the_start_of_an_odd_copy():
    """The case that found it: 4.6e-9 off the left edge in copy 1, pulled in, turned back by the
    controller 2 ms later: two crossings of the line 2 L, both inside the first 1/32 of an anchor interval."""
    tab = Table(3.40625, 1.0)
    sc = Scenario(tab, FreeBallReference(tab, [2.02246094, 0.0], [-1.4375, 0.0]),
                  Gains((1.0, 1.0, 1.0, 1.0), (0.96875, 0.6953125, 1.0, 1.0)), q0=[4.61226412e-09, 0.5],
                  dq0=[0.0, 0.0], copy0=(1, 0), horizon=1.0, points=2)
    want = _line_crossings(sc.replace(horizon=0.01), 0, np.linspace(0.0, 0.01, 100_001))
    got = [i.time for i in simulate_exact(sc).impacts if i.edge == "L"]
    assert want.size == 2 and len(got) == 2
    assert np.allclose(got, want, atol=1e-7)


@settings(max_examples=25, deadline=HANG_GUARD, suppress_health_check=[HealthCheck.too_slow])
@given(start_just_off_an_edge())
def test_hybrid_sees_the_first_impacts_of_a_start_just_off_an_edge(case):
    # CVODES restarts with tiny steps, and CasADi 3.8 locates a crossing only inside the last step of
    # its output interval: the first impact, milliseconds after the start, was never located (and the
    # ball was put at rest there) until the retries graded their grid towards the start
    sc, j, side, d = case
    L = sc.table.lengths[j]
    # within EDGE_EPS L the ball is on the edge for the hybrid model: at rest and pushed, it rests there
    # (grazing contact), where the closed form mirrors (see ``well_posed``)
    assume(d > EDGE_EPS * L)
    ex = simulate_exact(sc)
    assume(ex.u[0, j] < 0 if side == 0 else ex.u[0, j] > 0)  # pulled into that edge
    wall = "LRBT"[2 * j + side]
    first = next((i for i in ex.impacts if i.edge == wall), None)  # the start's impact, however slow
    # the other impacts well posed as in ``well_posed``: not grazing, not at the horizon, no two
    # crossings of one line within 0.2 s (the start's edge counted as crossed at t = 0)
    last = {wall: 0.0}
    for i in ex.impacts:
        if i is not first:
            assume(abs(i.v_before[0 if i.edge in "LR" else 1]) >= 1e-3 and sc.horizon - i.time >= 1e-5)
            assume(i.time - last.get(i.edge, -1.0) >= 0.2)
        last[i.edge] = i.time
    hy = simulate_hybrid(sc)
    assert np.abs(hy.q_inf - ex.q_inf).max() < 1e-8 * (1.0 + np.abs(ex.q_inf).max())
    for w in "LRBT":
        got = [i.time for i in hy.impacts if i.edge == w]
        want = [i.time for i in ex.impacts if i.edge == w]
        assert len(got) == len(want), w
        # the hybrid model reports a crossing where its event fired (past the edge by EDGE_EPS L or
        # more), moved back to first order in the speed there: for a ball from rest at distance d
        # from the edge, that is late by up to ~t EDGE_EPS L / d
        tol = [1e-6 + (t * EDGE_EPS * L / d if w == wall and k == 0 else 0.0) for k, t in enumerate(want)]
        assert np.all(np.abs(np.subtract(got, want)) <= tol), w


T31 = Table(3.0, 1.0)


#: admissible references with ddy != 0 (unfolded form): crossing edges, inside P, accelerating
REFERENCES = {
    "sine": (lambda t: [1 + 0.8 * t, 0.5 + 0.3 * np.sin(t) + 0.2 * t],
             lambda t: [0.8 + 0 * t, 0.3 * np.cos(t) + 0.2],
             lambda t: [0 * t, -0.3 * np.sin(t)]),
    "inside": (lambda t: [1.5 + 0.8 * np.cos(0.7 * t), 0.5 + 0.3 * np.sin(1.1 * t)],
               lambda t: [-0.56 * np.sin(0.7 * t), 0.33 * np.cos(1.1 * t)],
               lambda t: [-0.392 * np.cos(0.7 * t), -0.363 * np.sin(1.1 * t)]),
    "accelerating": (lambda t: [0.5 + 0.1 * t + 0.02 * t**2, 0.3 - 0.4 * t + 0.5 * np.sin(0.5 * t)],
                     lambda t: [0.1 + 0.04 * t, -0.4 + 0.25 * np.cos(0.5 * t)],
                     lambda t: [0.04 + 0 * t, -0.125 * np.sin(0.5 * t)]),
}
MIXED_GAINS = Gains((2.0, 1.5, 1.2, 2.0), (1.5, 2.0, 2.5, 1.2))


def reference_scenario(name, horizon=15.0, points=151):
    ref = UnfoldedReference(T31, *REFERENCES[name])
    return paper_example(reference=ref, copy0=(0, 0), q0=np.array([1.2, 0.4]), dq0=np.array([0.5, -0.3]),
                         qhat0=np.array([0.9, 0.6]), vhat0=np.array([0.2, 0.1]), horizon=horizon,
                         points=points).replace(gains=MIXED_GAINS)


# ------------------------------------------------------------------ Theorem 2: the errors
@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_hybrid_tracks_non_free_references_as_theorem2_predicts(name):
    s = reference_scenario(name)
    r = simulate(s)
    assert np.abs(s.reference.ddy_inf(s.t)).max() > 0.03  # the feed-forward term matters
    assert theorem2_deviation(r, MIXED_GAINS) < 1e-8
    assert r.tracking_error_inf[0] > 0.1 and r.tracking_error_inf[-1] < 1e-4
    # tracked through impacts, except the reference inside P (the ball then stays off the edges)
    assert len(r.impacts) >= 5 if name != "inside" else len(r.impacts) == 0


def test_exact_solver_errors_follow_theorem2(rng):
    from billiard_unfolding import FreeBallReference, Scenario

    for _ in range(3):
        tab = Table(*rng.uniform(0.8, 3.0, 2))
        g = Gains(tuple(rng.uniform(0.5, 3, 4)), tuple(rng.uniform(0.5, 3, 4)))
        s = Scenario(tab, FreeBallReference(tab, rng.uniform(0, 1, 2) * tab.lengths, rng.uniform(-1.5, 1.5, 2)), g,
                     q0=rng.uniform(0, 1, 2) * tab.lengths, dq0=rng.uniform(-2, 2, 2),
                     copy0=tuple(rng.integers(-2, 3, 2)), qhat0=rng.normal(size=2), vhat0=rng.normal(size=2),
                     horizon=20.0, points=201)
        r = simulate(s, method="exact")
        assert len(r.impacts) > 3
        assert theorem2_deviation(r, g) < 1e-9


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_cosim_tracks_non_free_references_at_order_one(fmu_dir, name):
    """The sampled loop (controller FMU + plant FMU, the reference through yext, dyext,
    ddyext) tends to Theorem 2's prediction at order 1 in the step h."""
    from billiard_unfolding.cosim import cosimulate

    s = reference_scenario(name)
    dev = []
    for step in (0.01, 0.005):
        r = cosimulate(s, step=step, plant="fmu", fmu_dir=fmu_dir)
        dev.append(theorem2_deviation(r, MIXED_GAINS, columns=2))  # q - y, dq - dy
        assert r.tracking_error_inf[r.t >= 10].max() < 3e-3
    assert dev[0] < 1.5e-2 and 0.4 < dev[1] / dev[0] < 0.6, dev


# ------------------------------------------------------------------------ impacts
#: (table, q0, v0, constant force, e): free and forced flights, elastic and not
FLIGHTS = [
    ((3.0, 1.0), (1.3, 0.35), (1.1, -0.73), (0.0, 0.0), 1.0),
    ((3.0, 1.0), (1.3, 0.35), (1.1, -0.73), (0.0, 0.0), 0.7),
    ((2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 1.0),
    ((2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 0.8),
]
HORIZON = 12.0


def assert_impacts_match(got, expected, tol):
    """``got``: (time, wall, v_before, v_after) rows, the same impacts as ``expected``."""
    assert len(expected) >= 6
    assert [w for _, w, _, _ in got] == [w for _, w, _, _ in expected]
    for (t, _, vb, va), (te, _, vbe, vae) in zip(got, expected, strict=True):
        assert abs(t - te) <= tol
        np.testing.assert_allclose(vb, vbe, atol=tol)
        np.testing.assert_allclose(va, vae, atol=tol)


@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS)
def test_hybrid_plant_impacts_are_analytic_reflections(L, q0, v0, a, e):
    expected = flights(L, q0, v0, a, e, HORIZON)
    r = simulate_plant(Table(*L), q0, v0, np.linspace(0, HORIZON, 25), force=lambda t: [a[0] + 0 * t, a[1] + 0 * t],
                       restitution=e)
    # velocities: the state at the located event, up to ~1e-6 s past the crossing (|a| <= 0.37)
    assert_impacts_match([(i.time, i.edge, i.v_before, i.v_after) for i in r.impacts], expected, 1e-6)
    # the same plant stepped under the force held over steps of 0.25 s (co-simulation's casadi plant)
    pl = HeldForcePlant(Table(*L), q0, v0, restitution=e)
    for k in range(round(HORIZON / 0.25)):
        pl.step(0.25 * k, 0.25, a)
    assert_impacts_match([(i.time, i.edge, i.v_before, i.v_after) for i in pl.impacts], expected, 1e-6)


@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS)
def test_zoh_plant_impacts_are_analytic_reflections(L, q0, v0, a, e):
    """The zero-order-hold plant, compiled (native.zoh_step, the plant FMU's C loop) and as
    the CasADi segment Function driven segment by segment from Python."""
    from billiard_unfolding.native import zoh_step
    from billiard_unfolding.sampled import zoh_segment_function

    expected = flights(L, q0, v0, a, e, HORIZON)
    walls = ("R", "T", "L", "B")
    # compiled, in steps of 0.37 s (several impacts per step for some)
    q, dq, k, c, got = np.array(q0, float), np.array(v0, float), (0, 0), (0, 0), []
    for n in range(round(HORIZON / 0.375)):
        q, dq, k, c, ev = zoh_step(q, dq, a, L, e=e, h=0.375, contact=k, copy=c, t0=n * 0.375)
        got += [(r[0], walls[int(r[1])], tuple(r[2:4]), tuple(r[4:6])) for r in ev]
    assert_impacts_match(got, expected, 1e-12)
    # the CasADi Function, one segment (impact) at a time
    f = zoh_segment_function()
    x, k, c, t, got = np.r_[q0, v0], np.zeros(2), np.zeros(2), 0.0, []
    while t < HORIZON:
        x, k, c, tau, hit, vb = (np.array(o).ravel() for o in f(x, k, c, a, [*L, e, 1e-6], HORIZON - t))
        t += float(tau[0])
        got += [(t, walls[i], tuple(vb), tuple(x[2:])) for i in range(4) if hit[i]]
    assert_impacts_match(got, expected, 1e-12)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS[1::2])
def test_plant_fmu_impacts_are_analytic_reflections(fmu_dir, version, L, q0, v0, a, e):
    """Co-Simulation steps of 0.01 s: ``t_impact_*`` and the velocity ``dq`` after each step
    with one impact equal the reflection computed here."""
    from billiard_unfolding.cosim.loop import _Slave

    expected = flights(L, q0, v0, a, e, HORIZON)
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1]}
    p = _Slave(fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu", start, "reflections")
    walls = ("R", "T", "L", "B")
    try:
        tv = [p.vr[f"t_impact_{w}"] for w in walls]
        cv = [p.vr[f"impacts_{w}"] for w in walls]
        dv = [p.vr["dq1"], p.vr["dq2"]]
        h, counts, got = 0.01, [0, 0, 0, 0], []
        for n in range(round(HORIZON / h)):
            t_end = (n + 1) * h
            p.step(n * h, h)
            times, c, dq = p.get_reals(tv), p.get_ints(cv), np.array(p.get_reals(dv))
            for w in range(4):
                if c[w] > counts[w]:
                    assert c[w] == counts[w] + 1
                    ti = times[w]
                    # free flight since the impact: back to the velocity just after it
                    va = dq - np.asarray(a) * (t_end - ti)
                    got.append((ti, walls[w], None, tuple(va)))
                counts[w] = c[w]
    finally:
        p.close()
    got.sort(key=lambda g: g[0])
    assert [w for _, w, _, _ in got] == [w for _, w, _, _ in expected]
    for (t, _, _, va), (te, _, _, vae) in zip(got, expected, strict=True):
        assert abs(t - te) <= 1e-9
        np.testing.assert_allclose(va, vae, atol=1e-9)


def _normal(wall):
    return {"R": (0, 1.0), "L": (0, -1.0), "T": (1, 1.0), "B": (1, -1.0)}[wall]


def assert_reflection(impact, e, tol):
    """The edge's normal velocity points out of P before, reversed and scaled by e after; the tangential kept."""
    j, out = _normal(impact.edge)
    vb, va = np.array(impact.v_before), np.array(impact.v_after)
    assert vb[j] * out > 0, impact
    assert va[j] == pytest.approx(-e * vb[j], abs=tol), impact
    assert va[1 - j] == pytest.approx(vb[1 - j], abs=tol), impact


@pytest.mark.usefixtures("exact_search")
def test_closed_loop_impacts_exact_and_hybrid_reflect_and_agree():
    s = paper_example(horizon=30.0, points=301)
    ex, hy = simulate(s, method="exact"), simulate(s, method="hybrid")
    assert len(ex.impacts) == len(hy.impacts) > 10
    # the speed of each axis at an impact from Theorem 2: |dq_inf| = |dy + (expm(A t) e(0))_2|
    e0 = [error_states(ex, j)[0] for j in (0, 1)]
    A = [law4_matrix(*s.gains.axis(j)) for j in (0, 1)]
    for a, b in zip(ex.impacts, hy.impacts, strict=True):
        assert_reflection(a, 1.0, 1e-12)
        assert_reflection(b, 1.0, 1e-9)
        assert a.edge == b.edge and abs(a.time - b.time) < 1e-7
        np.testing.assert_allclose(a.v_before, b.v_before, atol=1e-5)  # the hybrid's event is ~1e-6 s late
        speed = [abs(s.reference.velocity[j] + (expm(A[j] * a.time) @ e0[j])[1]) for j in (0, 1)]
        np.testing.assert_allclose(np.abs(a.v_before), speed, atol=1e-9)


@pytest.mark.parametrize("e", [0.9, 0.6])
def test_closed_loop_impacts_with_restitution_reflect(e):
    """Hybrid and sampled closed loops with e < 1: every impact obeys v_n -> -e v_n (Remark 3)."""
    from billiard_unfolding.studies import simulate_sampled

    s = paper_example(horizon=20.0, points=201, restitution=e)
    for r, tol in ((simulate(s), 1e-5), (simulate_sampled(s, h=0.01), 1e-12)):
        impacts = [i for i in r.impacts if np.any(i.v_after)]  # an entry into resting contact has v_after 0
        assert len(impacts) >= 5
        for i in impacts:
            assert_reflection(i, e, tol)


@pytest.mark.usefixtures("exact_search")
@pytest.mark.parametrize(("y0", "v"), [(2.5, 0.0), (2.5, -0.01), (2.5, -0.2), (2.9998, -0.5)])
def test_a_ball_that_crosses_a_line_and_turns_back_within_one_anchor_interval_has_both_impacts(y0, v):
    # reference from x = y0 at speed v, observer started on the ball (its error stays 0), all
    # gains 1: e = x - y obeys e'' = -e - e', a damped oscillator.  From x = 2.9998 at speed
    # 0.02 the ball passes x = 3 by about 2e-4 and turns back within 0.07 s, inside the first
    # anchor interval (0.125 s): two crossings of x = 3 that the interval's end values do not show.
    # In the last case the error is (0, 0.52, 0, 0.52) and |v| = 0.5: more than 0.65 times the
    # largest error, less than the growth bound 1.65 times it, so only the series shows the turn
    sc = Scenario(table=TAB, reference=FreeBallReference(TAB, start=[y0, 0.5], velocity=[v, 0.0]),
                  gains=Gains((1, 1, 1, 1), (1, 1, 1, 1)), q0=[2.9998, 0.5], dq0=[0.02, 0.0],
                  qhat0=[2.9998, 0.5], vhat0=[0.02, 0.0], horizon=1.0, points=11)
    w = math.sqrt(3) / 2
    e0, de0 = 2.9998 - y0, 0.02 - v  # e and e' at t = 0

    def x(t):  # x(t) - 3
        e = math.exp(-t / 2) * (e0 * math.cos(w * t) + (de0 + e0 / 2) / w * math.sin(w * t))
        return y0 + v * t + e - 3.0

    t_peak = max((k * 1e-4 for k in range(1, 2000)), key=x)
    assert x(t_peak) > 0 and t_peak < 0.1
    t1 = brentq(x, 0.0, t_peak, xtol=1e-15)
    t2 = brentq(x, t_peak, 0.5, xtol=1e-15)
    assert t2 < 0.125
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["R", "R"]
    assert np.allclose([i.time for i in r.impacts], [t1, t2], rtol=0, atol=1e-12)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == 2
    # a run that ends before the turn, inside that anchor interval, has the first crossing only
    assert t1 < 0.025 < t_peak
    short = simulate_exact(sc.replace(horizon=0.025, points=4))
    assert [i.edge for i in short.impacts] == ["R"]
    assert short.impacts[0].time == pytest.approx(t1, abs=1e-12)


def test_a_ball_braked_by_a_far_observer_crosses_a_line_and_turns_back():
    # the observer starts 5 ahead of the ball: law (4) brakes the ball (u ~ -4.5), which crosses
    # x = 3 at t = 0.0011, stops 2.4e-5 past it at 0.0045 and crosses back at 0.0078, all within the
    # first anchor interval.  The largest error is 5, ten times the reference's speed 0.5: the interval
    # is not monotone by the growth bound, its series shows the turn.  Times from expm(A t) e(0)
    A = law4_matrix(1.0, 1.0, 1.0, 1.0)
    q0, dq0, y0, v = 2.99998, 0.02, 2.99998, 0.5
    sc = Scenario(table=TAB, reference=FreeBallReference(TAB, start=[y0, 0.5], velocity=[v, 0.0]),
                  gains=Gains((1, 1, 1, 1), (1, 1, 1, 1)), q0=[q0, 0.5], dq0=[dq0, 0.0],
                  qhat0=[q0 + 5.0, 0.5], vhat0=[dq0, 0.0], horizon=0.1, points=11)
    e0 = np.array([q0 - y0, dq0 - v, -5.0, 0.0])  # (q - y, dq - dy, q - qh, dq - vh)

    def x(t):  # x(t) - 3
        return y0 + v * t + (expm(A * t) @ e0)[0] - 3.0

    t_peak = max((k * 1e-5 for k in range(1, 2000)), key=x)
    t1 = brentq(x, 0.0, t_peak, xtol=1e-15)
    t2 = brentq(x, t_peak, 0.05, xtol=1e-15)
    assert x(0.1) < 0 and t2 < 0.02
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["R", "R"]
    assert np.allclose([i.time for i in r.impacts], [t1, t2], rtol=0, atol=1e-12)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == 2


def test_a_ball_that_stops_twice_in_one_anchor_interval_has_the_three_crossings_between():
    # all gains 1, observer on the ball: e = x - y obeys e'' = -e - e'.  The error is chosen so
    # that at t* = 0.06 it is (D, -D) with D = v + 1e-4: the speed v + e' has its minimum -1e-4
    # there, so the ball stops at r1 ~ 0.040 s, moves back 2.7e-6 and stops again at r2 ~ 0.080 s,
    # both inside the first anchor interval (0.125 s) and 1/3 of it apart.  The line x = 3 is put
    # halfway between x(r1) and x(r2): the ball crosses it up, down and up again, and the end
    # values of the interval show only one crossing.  Times from expm(A t) e(0) and brentq
    A = law4_matrix(1.0, 1.0, 1.0, 1.0)
    v, ts = 0.5, 0.06
    e0 = expm(-A * ts) @ np.array([v + 1e-4, -(v + 1e-4), 0.0, 0.0])

    def dq(t):
        return v + (expm(A * t) @ e0)[1]

    def rel(t):  # x - y0
        return v * t + (expm(A * t) @ e0)[0]

    r1, r2 = brentq(dq, 0.0, ts, xtol=1e-16), brentq(dq, ts, 0.125, xtol=1e-16)
    assert 0.03 < r1 < r2 - 0.03 and r2 < 0.1
    y0 = 3.0 - 0.5 * (rel(r1) + rel(r2))

    def x(t):  # x(t) - 3
        return y0 + rel(t) - 3.0

    want = [brentq(x, a, b, xtol=1e-16) for a, b in ((0.0, r1), (r1, r2), (r2, 0.125))]
    q0, dq0 = y0 + e0[0], v + e0[1]
    sc = Scenario(table=TAB, reference=FreeBallReference(TAB, start=[y0, 0.5], velocity=[v, 0.0]),
                  gains=Gains((1, 1, 1, 1), (1, 1, 1, 1)), q0=[q0, 0.5], dq0=[dq0, 0.0], qhat0=[q0, 0.5],
                  vhat0=[dq0, 0.0], horizon=0.2, points=11)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["R", "R", "R"]
    # the slope at the middle crossing is only ~1e-4: its time is good to ~1e-12
    np.testing.assert_allclose([i.time for i in r.impacts], want, rtol=0, atol=1e-10)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == 3


@pytest.mark.usefixtures("exact_search")
def test_impacts_over_many_blocks_of_anchors_are_the_references():
    # a ball started on the reference stays on it: its impacts are the line's crossings
    # (k L - y0) / v; 1e4 s are 80000 anchors, more than one block of the search
    sc = _on_reference([1.0, 0.3], [0.9, -0.35], 1e4, points=101)
    analytic = sc.reference.impacts(1e4)
    r = simulate_exact(sc)
    assert len(r.impacts) == len(analytic) > 6000
    assert [i.edge for i in r.impacts] == [w for _, w in analytic]
    assert np.allclose([i.time for i in r.impacts], [t for t, _ in analytic], rtol=1e-13, atol=1e-9)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(analytic)


def test_reflection_tables_closed_form_holds_the_observer_of_theorem_2():
    # the triangles' closed form: every unfolded axis z = (q, dq, qh, vh, t, 1) of expm(M t) z0
    from billiard_unfolding import shape_example

    sc = shape_example("equilateral", horizon=8.0, points=81)
    sc = Scenario(**(sc.__dict__ | {"qhat0": np.array([0.3, -0.2]), "vhat0": np.array([0.5, 0.1])}))
    r = simulate_exact(sc, impacts=False)
    ref = sc.reference
    for j in (0, 1):
        M = axis_matrix(*sc.gains.axis(j), ref.start[j], ref.velocity[j])
        z0 = np.array([sc.q0_inf[j], sc.dq0_inf[j], sc.qhat0[j], sc.vhat0[j], 0.0, 1.0])
        want = np.array([expm(M * tk) @ z0 for tk in r.t])
        got = np.column_stack([r.q_inf[:, j], r.dq_inf[:, j], r.qhat[:, j], r.vhat[:, j]])
        assert np.allclose(got, want[:, :4], rtol=0, atol=1e-12 * (1 + np.abs(want[:, :4]).max()))


@pytest.mark.usefixtures("exact_search")
@pytest.mark.parametrize(("horizon", "want"), [(2.0, 0), (2.5, 1), (8.0, 2)])
def test_an_impact_exactly_at_the_horizon_belongs_to_the_next_run_in_both_lists(horizon, want):
    # on the reference from (1, 0.5) at (1, 0): the ball reaches x = 3 at t = 2 and x = 6 at t = 5,
    # exactly (binary fractions); impacts lie in [0, T), counted or located
    sc = _on_reference([1.0, 0.5], [1.0, 0.0], horizon, points=11)
    assert len(simulate_exact(sc).impacts) == want
    assert simulate_exact(sc, impacts="count").info["impact_count"] == want
    assert len(simulate(sc, method="hybrid").impacts) == want


@pytest.mark.usefixtures("exact_search")
def test_a_corner_hit_reflects_both_axes_in_both_records():
    # on the reference from (1.5, 0.5) at (1.5, 0.5) the ball reaches the corner (3, 1) at t = 1
    # exactly: two records at t = 1, each with the velocity before and after both reflections
    sc = _on_reference([1.5, 0.5], [1.5, 0.5], 1.5, points=16)
    r = simulate_exact(sc)
    at_one = [i for i in r.impacts if abs(i.time - 1.0) < 1e-12]
    assert sorted(i.edge for i in at_one) == ["R", "T"]
    for imp in at_one:
        assert imp.v_before == pytest.approx((1.5, 0.5), abs=1e-12)
        assert imp.v_after == pytest.approx((-1.5, -0.5), abs=1e-12)
    hy = simulate(sc, method="hybrid")
    def keyed(imps):
        return sorted((round(i.time, 9), i.edge) for i in imps)

    assert keyed(hy.impacts) == keyed(r.impacts)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 30), st.sampled_from([1, 2, 3]))
def test_impact_records_from_arrays_are_the_checked_records(seed, m, n):
    """impact_tuple (the solvers' builder, without the checked constructor's conversions) gives the
    records Impact(...) gives, with Python floats in every field."""
    from billiard_unfolding.result import Impact, impact_tuple

    rng = np.random.default_rng(seed)
    times, vb, va = rng.uniform(0, 100, m), rng.normal(size=(m, n)), rng.normal(size=(m, n))
    edges = rng.choice(["L", "R", "x3=0"], size=m)
    got = impact_tuple(times, edges, vb, va)
    want = tuple(Impact(t, str(e), b, a) for t, e, b, a in zip(times, edges, vb, va, strict=True))
    assert got == want
    for imp in got:
        assert type(imp.time) is float and type(imp.edge) is str
        assert all(type(v) is float for v in imp.v_before + imp.v_after)
        assert len(imp.v_before) == len(imp.v_after) == n


def _slow_corner():
    tab = Table(0.5, 1.0)
    # 1e-9 from the left edge, leaving it at 8e-10 m/s when the bottom edge's impact fires (t = 1.73):
    # it reaches the left edge 0.3 s later, past the horizon, not at that corner
    return Scenario(tab, FreeBallReference(tab, [0.0, 0.0], [-6.3e-208, 1.5]), Gains((1.0,) * 4, (1.0,) * 4),
                    q0=[1e-9, 0.5], dq0=[0.0, 0.0], horizon=2.0, points=2)


@pytest.mark.parametrize("engine", ["compiled", "cvodes"])
def test_an_axis_near_its_edge_at_another_impact_is_hit_only_if_it_gets_there(engine):
    """The corner rule of the hybrid model: the closed form's impacts, none after the horizon."""
    sc = _slow_corner()
    ex, hy = simulate_exact(sc), simulate_hybrid(sc, engine=engine)
    assert [i.edge for i in hy.impacts] == [i.edge for i in ex.impacts]
    assert np.allclose([i.time for i in hy.impacts], [i.time for i in ex.impacts], atol=1e-6)
    assert all(i.time < sc.horizon for i in hy.impacts)
