"""Property-based tests (Hypothesis): the solvers agree with each other and with the free ball.

Over random tables, gains, references, initial states (inside P, on edges and corners,
fast), copies, grids (uniform and not) and horizons:

* the closed form at any grid equals ``expm(M t) z0`` evaluated point by point (scipy);
* its impacts do not depend on the output grid;
* a free ball (observer and reference on the ball: the controller applies no force) has
  exactly the analytic lattice crossings ``t = (k L - q0) / v`` in ``[0, T)``, with the edge
  rule (an edge start moving out of P is an impact at t = 0), in both solvers;
* the hybrid model and the closed form agree in P_inf and in the impact list, also for a
  start at rest within 1e-5 of an edge that the controller pulls it into (its first impact
  then comes within milliseconds of the start);
* the hybrid model keeps the ball in P.

Budgets are modest (CI); a per-example deadline of a minute is a hang guard, not a speed
test.
"""

from __future__ import annotations

import math
from datetime import timedelta

import numpy as np
import pytest
from billiard_unfolding import (
    FreeBallReference,
    Gains,
    Scenario,
    Table,
    simulate_exact,
    simulate_hybrid,
    simulate_plant,
)
from billiard_unfolding.exact import axis_matrix
from billiard_unfolding.hybrid import EDGE_EPS
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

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
