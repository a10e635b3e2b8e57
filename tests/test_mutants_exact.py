"""Tests that kill the mutants of exact.py the other tests let live (docs/guide/mutation.md).

Oracles independent of the closed form's own 6x6 matrices and Taylor anchors:

* Theorem 2: the errors ``e = (q - y, dq - dy, q - qh, dq - vh)`` of each axis obey
  ``de/dt = E e`` with ``E = controller.error_dynamics_matrix`` (whose characteristic
  polynomial tests/test_mutants_controller.py checks), so ``q_inf = y_inf + expm(E t) e0``;
* a ball that starts on its free-ball reference with the observer exact stays on it, so
  its impacts are the reference's analytic impacts ``(k L - y0) / v`` and each reflects
  the velocity component normal to its edge.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, simulate_exact
from billiard_unfolding.controller import error_dynamics_matrix
from scipy.linalg import expm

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


def test_long_uniform_grid_is_theorem_2():
    # more than 4096 points: the uniform grid is evaluated in blocks, each block from its own start
    sc = _scenario(points=9001)
    r = simulate_exact(sc, impacts=False)
    _check(sc, r, np.array([0, 1, 4095, 4096, 4097, 8191, 8192, 8193, 9000]))


@pytest.mark.parametrize("grid", [[0.7, 1.3, 2.9, 6.1, 11.5], [4.0], [0.0, 0.25, 5.5, 12.0]])
def test_given_grids_are_theorem_2(grid):
    # a grid that starts after 0, a single time, an uneven grid from 0
    sc = _scenario()
    r = simulate_exact(sc, t=grid, impacts=False)
    _check(sc, r, np.arange(len(grid)))


def _on_reference(start, velocity, horizon, points=201):
    ref = FreeBallReference(TAB, start=start, velocity=velocity)
    return Scenario(table=TAB, reference=ref, gains=GAINS, q0=start, dq0=velocity, qhat0=start, vhat0=velocity,
                    horizon=horizon, points=points)


def test_impact_count_is_the_analytic_count():
    # axis 0: (3 k - 1) / 0.9 <= 20 for k = 1..6; axis 1: (k - 0.3) / -0.35 <= 20 for k = 0..-6: 13 impacts
    sc = _on_reference([1.0, 0.3], [0.9, -0.35], 20.0)
    analytic = sc.reference.impacts(20.0)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == [w for _, w in analytic]
    assert np.allclose([i.time for i in r.impacts], [t for t, _ in analytic], atol=1e-9)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(analytic) == 13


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


def test_impacts_after_a_first_block_without_any():
    # one crossing, at t = (3 - 1) / 0.005 = 400 s, after thousands of anchors without crossings
    sc = _on_reference([1.0, 0.5], [0.005, 0.0], 600.0, points=61)
    r = simulate_exact(sc)
    assert [i.edge for i in r.impacts] == ["R"]
    assert r.impacts[0].time == pytest.approx(400.0, abs=1e-8)
    assert simulate_exact(sc, impacts="count").info["impact_count"] == 1


@pytest.mark.parametrize(("start", "velocity", "first"), [
    ([0.0, 0.4], [-0.8, 0.3], [(0.0, "L")]),        # on the left edge moving out: an impact at t = 0
    ([3.0, 0.4], [0.8, 0.3], [(0.0, "R")]),         # right edge moving out
    ([0.0, 0.4], [0.8, 0.3], []),                   # left edge moving in: none at t = 0
    ([3.0, 1.0], [0.8, 0.3], [(0.0, "R"), (0.0, "T")]),   # top right corner moving out of both
])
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


@pytest.mark.parametrize("copy", [(0, 2), (0, 5)])
def test_edge_start_on_a_line_that_rounds_up(copy):
    # L2 = 0.1: the top edge of copy 2 is the line 3 L2 = 0.30000000000000004, and 0.30000000000000004 / 0.1
    # rounds above 3 (copy 5: the line 6 L2, likewise); the ball starts there moving into P: no impact at t = 0
    tab = Table(3.0, 0.1)
    ref = FreeBallReference(tab, start=[1.0, 0.05], velocity=[0.3, 0.02])
    sc = Scenario(table=tab, reference=ref, gains=GAINS, q0=[1.0, 0.1], dq0=[0.3, -0.5], copy0=copy,
                  qhat0=tab.unfold([1.0, 0.1], copy), vhat0=tab.unfold_velocity([0.3, -0.5], copy),
                  horizon=0.1, points=11)
    r = simulate_exact(sc)
    assert [i for i in r.impacts if i.time < 0.05] == []
    assert simulate_exact(sc, impacts="count").info["impact_count"] == len(r.impacts)
