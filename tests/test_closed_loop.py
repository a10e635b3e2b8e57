"""Closed loop: the CasADi hybrid model against the closed-form solution in P_inf."""

import numpy as np
import pytest
from analytic import first_hit
from billiard_unfolding import (
    FreeBallReference,
    Gains,
    Scenario,
    Table,
    controller_function,
    paper_example,
    simulate,
    simulate_hybrid,
    simulate_plant,
)
from billiard_unfolding.controller import error_dynamics_matrix


def _match_impacts(exact, hybrid, horizon, tol):
    """Every impact of the closed form (before T) is in the hybrid list, same wall, within tol."""
    hyb = [(i.time, i.edge) for i in hybrid.impacts]
    worst = 0.0
    for i in exact.impacts:
        if i.time > horizon - 1e-6:
            continue
        d = min((abs(t - i.time) for t, w in hyb if w == i.edge), default=np.inf)
        worst = max(worst, d)
    assert worst <= tol
    assert abs(len(hyb) - len([i for i in exact.impacts if i.time <= horizon - 1e-6])) == 0
    return worst


def test_paper_example_hybrid_vs_exact(paper):
    ex = simulate(paper, method="exact")
    hy = simulate(paper, method="hybrid")
    assert len(ex.impacts) > 40
    np.testing.assert_allclose(hy.q_inf, ex.q_inf, atol=1e-8)
    np.testing.assert_allclose(hy.dq_inf, ex.dq_inf, atol=1e-8)
    np.testing.assert_allclose(hy.qhat, ex.qhat, atol=1e-8)
    np.testing.assert_allclose(hy.vhat, ex.vhat, atol=1e-8)
    np.testing.assert_allclose(hy.u, ex.u, atol=1e-7)
    np.testing.assert_allclose(hy.q, ex.q, atol=1e-8)
    _match_impacts(ex, hy, paper.horizon, 1e-7)
    assert hy.info["max_outside"] < 1e-6
    assert hy.tracking_error[-1] < 1e-10


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_scenarios_hybrid_vs_exact(seed):
    rng = np.random.default_rng(seed)
    table = Table(*rng.uniform(0.5, 3.0, 2))
    ref = FreeBallReference(table, rng.uniform(0, 1, 2) * table.lengths, rng.uniform(-1.5, 1.5, 2))
    s = Scenario(
        table=table,
        reference=ref,
        gains=Gains(tuple(rng.uniform(0.5, 3, 4)), tuple(rng.uniform(0.5, 3, 4))),
        q0=rng.uniform(0, 1, 2) * table.lengths,
        dq0=rng.uniform(-2, 2, 2),
        copy0=tuple(rng.integers(-2, 3, 2)),
        qhat0=rng.normal(size=2),
        vhat0=rng.normal(size=2),
        horizon=100.0,
        points=1001,
    )
    ex = simulate(s, method="exact")
    hy = simulate(s, method="hybrid")
    assert len(ex.impacts) >= 24
    np.testing.assert_allclose(hy.q_inf, ex.q_inf, atol=1e-8)
    np.testing.assert_allclose(hy.qhat, ex.qhat, atol=1e-8)
    _match_impacts(ex, hy, s.horizon, 1e-7)


def test_error_decays_at_eigenvalue_rate():
    """Theorem 2: |q_inf - y_inf| decays like exp(-rate t), rate from the closed-loop eigenvalues."""
    table = Table(3, 1)
    gains = Gains((3.0, 2.0, 3.0, 2.0), (5.0, 6.0, 5.0, 6.0))  # (s+1)(s+2) and (s+2)(s+3)
    rate = gains.decay_rate()
    assert rate == pytest.approx(1.0)
    s = Scenario(table, FreeBallReference(table, [1, 0], [1, 0.2]), gains, q0=[2.0, 0.5], dq0=[-1, 1],
                 horizon=25.0, points=251)
    r = simulate(s, method="hybrid")
    win = (r.t > 8) & (r.t < 22)
    slope = np.polyfit(r.t[win], np.log(r.tracking_error_inf[win]), 1)[0]
    assert -slope == pytest.approx(rate, rel=0.05)


def test_error_dynamics_matrix_from_controller_function(rng):
    """The LTI error matrix matches finite differences of the CasADi controller in closed loop."""
    f = controller_function()
    l1, l2, k1, k2 = rng.uniform(0.5, 3, 4)
    A = error_dynamics_matrix(l1, l2, k1, k2)
    y, dy = 0.3, 0.7
    e = rng.normal(size=4)
    q, dq = y + e[0], dy + e[1]
    qh, vh = q - e[2], dq - e[3]
    for sigma in (1.0, -1.0):
        out = f(q_inf=[q, 0], sigma=[sigma, 1], y_inf=[y, 0], dy_inf=[dy, 0], ddy_inf=[0, 0],
                qhat=[qh, 0], vhat=[vh, 0], gains=[l1, l2, 1, 1, k1, k2, 1, 1])
        u = float(out["u"][0])
        ddq = sigma * u  # eq. (2)
        de = [dq - dy, ddq, dq - float(out["dqhat"][0]), ddq - float(out["dvhat"][0])]
        np.testing.assert_allclose(de, A @ e, atol=1e-12)


def test_corner_hit_reverses_velocity():
    table = Table(3, 1)
    q0, dq0 = np.array([1.5, 0.5]), np.array([1.5, 0.5])  # aimed at the corner (3, 1), hit at t = 1
    r = simulate_plant(table, q0, dq0, [0.0, 0.5, 1.5, 2.0])
    assert sorted(i.edge for i in r.impacts) == ["R", "T"]
    assert all(abs(i.time - 1.0) < 1e-12 for i in r.impacts)
    np.testing.assert_allclose(r.q[-1], q0, atol=1e-12)
    np.testing.assert_allclose(r.dq[-1], -dq0, atol=1e-12)


def test_pushed_ball_with_restitution_comes_to_rest():
    """e < 1 and a constant push into B: a Zeno sequence that must end in resting contact."""
    table = Table(3, 1)
    e = 0.5
    r = simulate_plant(table, [1.0, 0.5], [0.25, 0.0], np.linspace(0, 10, 101),
                       force=lambda t: [0.0, -1.0], restitution=e)
    # analytic: first hit at t = 1 with speed 1, then flights 2 e^n -> rest at 1 + 2e/(1-e) = 3
    bottom = [i.time for i in r.impacts if i.edge == "B"]
    assert bottom[0] == pytest.approx(1.0, abs=1e-8)
    assert bottom[1] == pytest.approx(2.0, abs=1e-8)
    assert bottom[2] == pytest.approx(2.5, abs=1e-8)
    # resting contact starts at most rest_time (5e-2 s) before the accumulation point
    assert 3.0 - 5e-2 <= bottom[-1] <= 3.0
    assert len(bottom) >= 5
    assert r.resting and r.contact[-1, 1] == -1
    assert np.all(r.contact[r.t > 3.0, 1] == -1)
    np.testing.assert_allclose(r.q[r.t > 3.0, 1], 0.0, atol=1e-12)
    assert r.info["max_outside"] < 1e-6
    # tangential motion: free until R at t = 8, then back at e * 0.25
    expected = np.where(r.t <= 8.0, 1.0 + 0.25 * r.t, 3.0 - e * 0.25 * (r.t - 8.0))
    np.testing.assert_allclose(r.q[:, 0], expected, atol=1e-8)


def test_contact_releases_when_force_turns_away():
    table = Table(3, 1)
    r = simulate_plant(table, [1.0, 0.0], [0.0, 0.0], np.linspace(0, 4, 41),
                       force=lambda t: [0.0, 1.0 - t], restitution=0.5)  # pushes up, then down
    # free flight up until t=2 brings it back: q2(t) = t^2/2 - t^3/6 for t <= ..., hits B at t = 3
    np.testing.assert_allclose(r.q[r.t <= 2.9, 1], (r.t**2 / 2 - r.t**3 / 6)[r.t <= 2.9], atol=1e-9)
    assert r.impacts[0].edge == "B" and r.impacts[0].time == pytest.approx(3.0, abs=1e-8)


@pytest.mark.parametrize(
    ("change", "msg"),
    [
        ({"q0": [5.0, 0.5]}, "outside the table"),
        ({"horizon": 0.0}, "horizon T must be"),
        ({"horizon": float("nan")}, "horizon T must be"),
        ({"points": 1}, "points"),
        ({"restitution": 0.0}, r"restitution e must be in \(0, 1\]"),
        ({"restitution": 1.5}, r"restitution e must be in \(0, 1\]"),
        ({"copy0": (0.5, 0)}, "copy0"),
    ],
)
def test_bad_scenarios(paper, change, msg):
    with pytest.raises(ValueError, match=msg):
        paper.replace(**change)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf")])
def test_bad_gains(bad):
    with pytest.raises(ValueError, match=r"gain k21 must be a finite number > 0"):
        Gains((1, 1, 1, 1), (1, 1, bad, 1))


def test_exact_rejects_what_it_cannot_solve(paper):
    with pytest.raises(ValueError, match="restitution e = 1"):
        simulate(paper.replace(restitution=0.9), method="exact")
    with pytest.raises(ValueError, match="method must be"):
        simulate(paper, method="rk4")


@pytest.mark.parametrize("seed", [9, 13, 23, 29, 129])
def test_pushed_ball_never_leaves_the_table(seed):
    """Random table, restitution and constant push (seeds that once made CasADi miss an
    event or fail in a Zeno tail): the ball stays in P and ends at rest where it is pushed."""
    rng = np.random.default_rng(seed)
    table = Table(*rng.uniform(0.5, 3.0, 2))
    e = rng.uniform(0.2, 1.0)
    g = rng.uniform(-2, 2, 2)
    q0, dq0 = rng.uniform(0.0, 1.0, 2) * table.lengths, rng.uniform(-3, 3, 2)
    r = simulate_plant(table, q0, dq0, np.linspace(0, 20, 201), force=lambda t: [g[0], g[1]], restitution=e)
    assert r.info["max_outside"] < 1e-6
    resting = 0
    for j in (0, 1):  # each axis is a 1-D ball: it rests on the pushed edge from its Zeno accumulation point on
        t_acc = accumulation_time(table.lengths[j], q0[j], dq0[j], g[j], e)
        on = np.nonzero(r.contact[:, j])[0]
        if t_acc <= 20.0:  # the rest starts up to rest_time = 5e-2 s before t_acc
            resting += 1
            assert r.contact[-1, j] == np.sign(g[j])
            assert r.q[-1, j] == pytest.approx(table.lengths[j] if g[j] > 0 else 0.0, abs=1e-12)
            assert t_acc - 5e-2 <= r.t[on[0]] <= t_acc + 0.1  # from the first grid point after it
            assert np.all(r.contact[on[0]:, j] == np.sign(g[j]))
        elif t_acc > 20.0 + 5e-2:
            assert on.size == 0
    assert resting >= (1 if seed in (9, 23, 29) else 0)


def accumulation_time(L, q, v, a, e):
    """A 1-D ball in [0, L] under the constant force a != 0, restitution e < 1, written independently:
    flights (roots of quadratics) until it hits the pushed edge with rebounds that stay below
    the other edge; from there the flights 2 e^n |v| / |a| sum to 2 |v_rebound| / (|a| (1 - e))."""
    t, push = 0.0, 1 if a > 0 else 0
    while t < 1e3:
        dt, side = first_hit(q, v, a, L)
        t, q, v = t + dt, side * L, -e * (v + a * dt)
        if side == push and v * v / (2 * abs(a)) < L:
            return t + 2 * abs(v) / (abs(a) * (1 - e))
    return np.inf


def test_a_runaway_loop_is_stopped_with_its_cause():
    """Bounded work: after max_events impacts the run stops and says so (a diverging loop
    would otherwise be followed for ever, impacts coming ever faster)."""
    s = paper_example(horizon=20.0, points=201)
    assert len(simulate_hybrid(s).impacts) > 3
    with pytest.raises(RuntimeError, match=r"more than max_events = 3 impacts by t = .*diverges or chatters"):
        simulate_hybrid(s, max_events=3)
    with pytest.raises(ValueError, match="max_events"):
        simulate_hybrid(s, max_events=0)
