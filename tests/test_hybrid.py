"""The hybrid models against independent references: the closed form, Theorem 2, analytic impacts."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from analytic import first_hit
from billiard_unfolding import (
    FreeBallReference,
    Gains,
    Scenario,
    Table,
    UnfoldedReference,
    controller_function,
    paper_example,
    simulate,
)
from billiard_unfolding.controller import error_dynamics_matrix
from billiard_unfolding.hybrid import (
    EDGE_EPS,
    EventModel,
    HeldForcePlant,
    HybridModel,
    Layout,
    simulate_hybrid,
    simulate_plant,
)
from billiard_unfolding.hybrid.contact import PARAMS, STATE
from billiard_unfolding.hybrid.driver import integrate
from scipy.linalg import expm

from conftest import refuse_compiled_loop


@pytest.fixture(autouse=True, params=["compiled", "cvodes"])
def engine(request, monkeypatch):
    """Every test runs on both engines of the driver: the compiled event loop, and CVODES, which
    the default engine falls back to where no C compiler is found (here: its library refused)."""
    if request.param == "cvodes":
        refuse_compiled_loop(monkeypatch)
    return request.param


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


def test_paper_example_hybrid_vs_exact(paper, engine):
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
    assert hy.info["engine"] == engine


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


TAB = Table(3.0, 1.0)
GAINS = Gains(observer=(2.0, 1.5, 3.0, 2.0), controller=(1.5, 0.8, 2.5, 1.2))


def _theorem2_q_inf(sc, t):
    ref = sc.reference
    y, dy = ref.y_inf(t), ref.dy_inf(t)
    y0, dy0 = ref.y_inf(0.0), ref.dy_inf(0.0)
    q = np.empty((t.size, 2))
    for j in (0, 1):
        E = error_dynamics_matrix(*sc.gains.axis(j))
        e0 = np.array([sc.q0_inf[j] - y0[j], sc.dq0_inf[j] - dy0[j], sc.q0_inf[j] - sc.qhat0[j],
                       sc.dq0_inf[j] - sc.vhat0[j]])
        q[:, j] = y[:, j] + np.array([(expm(E * tk) @ e0)[0] for tk in t])
    del dy
    return q


def _wavy():
    # a non-free reference with ddy != 0 on both axes, inside P_inf's first copies
    return UnfoldedReference(TAB, lambda t: [1.5 + 0.8 * np.sin(0.7 * t) + 0.3 * t, 0.5 + 0.4 * np.cos(1.3 * t)],
                             lambda t: [0.56 * np.cos(0.7 * t) + 0.3, -0.52 * np.sin(1.3 * t)],
                             lambda t: [-0.392 * np.sin(0.7 * t), -0.676 * np.cos(1.3 * t)])


@pytest.mark.parametrize("ref", ["free", "wavy"])
def test_hybrid_tracks_as_theorem_2_predicts(ref):
    r0 = FreeBallReference(TAB, start=[1.0, 0.3], velocity=[0.9, -0.35]) if ref == "free" else _wavy()
    sc = Scenario(table=TAB, reference=r0, gains=GAINS, q0=[2.2, 0.8], dq0=[-0.4, 0.6], qhat0=[1.9, 0.5],
                  vhat0=[0.1, -0.2], horizon=12.0, points=49)
    r = simulate_hybrid(sc)
    assert len(r.impacts) >= 3
    assert np.allclose(r.q_inf, _theorem2_q_inf(sc, r.t), rtol=0, atol=1e-7)
    assert np.allclose(r.q, TAB.fold(r.q_inf), atol=1e-9)


def _compensated(compensation, e, observer=([1.9, 0.5], [0.1, -0.2])):
    return Scenario(table=TAB, reference=FreeBallReference(TAB, start=[1.0, 0.3], velocity=[0.9, -0.35]),
                    gains=GAINS, q0=[2.2, 0.8], dq0=[-0.4, 0.6], qhat0=observer[0], vhat0=observer[1],
                    horizon=12.0, points=49, restitution=e, compensation=compensation)


@pytest.mark.parametrize(("compensation", "observer"), [("known", ([1.9, 0.5], [0.1, -0.2])),
                                                        ("learned", ([2.2, 0.8], [-0.4, 0.6]))])
def test_an_elastic_table_leaves_the_compensation_nothing_to_do(compensation, observer):
    # e = 1: no impact takes velocity, so the feed-forward stays 0, and with the observer started on the
    # ball (no observer error for the regression to read) the estimate of e stays at its guess 1; the loop
    # is controller (4)'s and tracks as Theorem 2 predicts
    sc = _compensated(compensation, 1.0, observer)
    r = simulate_hybrid(sc)
    assert len(r.impacts) >= 3
    assert np.allclose(r.q_inf, _theorem2_q_inf(sc, r.t), rtol=0, atol=1e-7)
    assert np.allclose(r.info["restitution_estimate"], 1.0, rtol=0, atol=1e-12)


def test_the_observer_follows_the_ball_at_each_impact_with_the_known_compensation():
    # e = 0.8: at each impact on axis j (sigma_j flips) the transition applies the jump rule of
    # compensation_jump_function, vhat_j -> e vhat_j and m_j -> m_j + (1 - e) vhat_j / RESTORE_TIME;
    # the other axis keeps both
    from billiard_unfolding.controller import RESTORE_TIME
    from billiard_unfolding.hybrid.contact import _model, _params, _state
    from billiard_unfolding.hybrid.driver import EventLog

    e = 0.8
    sc = _compensated("known", e)
    model = _model("controller", None, 1e-6, 5e-2, 2, "known")
    X = model.state
    x0 = _state(TAB, sc.q0, sc.dq0, sc.qhat0, sc.vhat0, sc.copy0, "known")
    _, log = integrate(model, x0, _params(sc), sc.t, None, 0.1)
    ev = EventLog.of(log, X.size)
    hit = ev.pre[:, X["s"]] != ev.post[:, X["s"]]
    assert len(ev) >= 3 and np.all(hit.sum(axis=1) >= 1) and np.all(ev.post[:, X["k"]] == 0)
    vh = ev.pre[:, X["vh"]]
    np.testing.assert_allclose(ev.post[:, X["vh"]], np.where(hit, e * vh, vh), rtol=1e-15, atol=0)
    np.testing.assert_allclose(ev.post[:, X["comp"]], ev.pre[:, X["comp"]] + np.where(hit, (1 - e) * vh, 0.0)
                               / RESTORE_TIME, rtol=1e-14, atol=1e-15)


def test_hybrid_on_the_reference_has_its_analytic_impacts():
    ref = FreeBallReference(TAB, start=[1.0, 0.3], velocity=[0.9, -0.35])
    sc = Scenario(table=TAB, reference=ref, gains=GAINS, q0=[1.0, 0.3], dq0=[0.9, -0.35], qhat0=[1.0, 0.3],
                  vhat0=[0.9, -0.35], horizon=10.0, points=101)
    r = simulate_hybrid(sc)
    want = ref.impacts(10.0)
    assert [i.edge for i in r.impacts] == [w for _, w in want]
    assert np.allclose([i.time for i in r.impacts], [t for t, _ in want], atol=1e-8)
    for imp in r.impacts:
        axis = 0 if imp.edge in "LR" else 1
        assert np.isclose(abs(imp.v_before[axis]), [0.9, 0.35][axis], rtol=1e-8)
        assert np.isclose(imp.v_after[axis], -imp.v_before[axis], rtol=1e-8)
        assert np.isclose(imp.v_after[1 - axis], imp.v_before[1 - axis], rtol=1e-8)


def test_free_ball_with_restitution_by_hand():
    # speed 1 from q1 = 1 towards R (L1 = 3): t = 2 (R, speed 1 -> e = 0.5), t = 2 + 3/0.5 = 8 (L), 8 + 3/0.25 = 20 (R)
    r = simulate_plant(TAB, [1.0, 0.5], [1.0, 0.0], np.linspace(0.0, 25.0, 51), restitution=0.5)
    assert [i.edge for i in r.impacts] == ["R", "L", "R"]
    assert np.allclose([i.time for i in r.impacts], [2.0, 8.0, 20.0], atol=1e-8)
    assert np.allclose([i.v_before[0] for i in r.impacts], [1.0, -0.5, 0.25], rtol=1e-8)
    assert np.allclose([i.v_after[0] for i in r.impacts], [-0.5, 0.25, -0.125], rtol=1e-8)
    assert np.allclose(r.q[-1], [3.0 - 0.125 * 5.0, 0.5], atol=1e-8)


def test_pushed_ball_comes_to_rest_at_the_zeno_time():
    # force -1 towards B from rest at height 0.5: first impact at t = 1 with speed 1, then flights
    # 2 e^n: impacts at 3 - 2 * 0.5^(n-1), the Zeno limit t = 3; then resting contact on B
    r = simulate_plant(TAB, [1.0, 0.5], [0.0, 0.0], np.linspace(0.0, 4.0, 41), force=lambda t: [0.0, -1.0],
                       restitution=0.5)
    times = [i.time for i in r.impacts]
    assert all(i.edge == "B" for i in r.impacts)
    assert np.allclose(times[:4], [1.0, 2.0, 2.5, 2.75], atol=1e-8)
    assert np.allclose([i.v_before[1] for i in r.impacts[:3]], [-1.0, -0.5, -0.25], rtol=1e-7)
    assert np.allclose([i.v_after[1] for i in r.impacts[:3]], [0.5, 0.25, 0.125], rtol=1e-7)
    assert 2.9 < times[-1] <= 3.0 + 1e-9
    late = r.t >= 3.0
    assert np.all(r.contact[late, 1] == -1) and np.all(r.contact[:, 0] == 0)
    assert np.allclose(r.q[late, 1], 0.0, atol=1e-12) and np.allclose(r.dq[late, 1], 0.0, atol=1e-12)
    assert np.all(r.contact[r.t < 2.9, 1] == 0)


def test_held_force_plant_by_hand():
    # force 0.5 held from rest at q1 = 1: q1 = 1 + t^2 / 4 reaches L1 = 3 at t = 2 sqrt 2, speed sqrt 2
    pl = HeldForcePlant(TAB, [1.0, 0.5], [0.0, 0.0])
    for k in range(30):
        pl.step(0.1 * k, 0.1, [0.5, 0.0])
    (imp,) = pl.impacts
    assert imp.edge == "R" and imp.time == pytest.approx(2 * np.sqrt(2), abs=1e-9)
    # velocities at the located event, 1e-9 L past the edge (EDGE_EPS)
    assert imp.v_before[0] == pytest.approx(np.sqrt(2), rel=1e-7)
    assert imp.v_after[0] == pytest.approx(-np.sqrt(2), rel=1e-7)
    tt = 3.0 - 2 * np.sqrt(2)   # after the impact: 3 - sqrt 2 tt + tt^2 / 4
    assert pl.q[0] == pytest.approx(3.0 - np.sqrt(2) * tt + tt**2 / 4, abs=1e-9)
    assert pl.dq[0] == pytest.approx(-np.sqrt(2) + 0.5 * tt, abs=1e-9)
    assert pl.k == [0, 0]


@pytest.mark.parametrize(("call", "match"), [
    (lambda pl: pl.step(-0.1, 0.1, [0.0, 0.0]), "step start t must be >= 0"),
    (lambda pl: pl.step(0.0, 0.0, [0.0, 0.0]), "step h must be a finite number > 0"),
    (lambda pl: pl.step(1e16, 1e-3, [0.0, 0.0]), "below the time resolution"),
    (lambda pl: pl.step(0.0, 0.1, [np.nan, 0.0]), "force u"),
])
def test_held_force_plant_bad_steps(call, match):
    with pytest.raises(ValueError, match=match):
        call(HeldForcePlant(TAB, [1.0, 0.5], [0.0, 0.0]))


def test_hybrid_bad_arguments():
    sc = Scenario(table=TAB, reference=FreeBallReference(TAB, [1.0, 0.3], [0.9, -0.35]), horizon=1.0, points=3)
    with pytest.raises(ValueError, match="max_events must be an integer >= 1"):
        simulate_hybrid(sc, max_events=0)
    with pytest.raises(ValueError, match="tol must be a finite number > 0"):
        simulate_hybrid(sc, tol=0.0)
    with pytest.raises(ValueError, match="h_max must be a finite number > 0"):
        simulate_hybrid(sc, h_max=-1.0)
    bad = UnfoldedReference(TAB, lambda t: [1.0 + t, 0.5 if t < 0.5 else np.nan], lambda t: [1.0, 0.0],
                            lambda t: [0.0, 0.0])
    with pytest.raises(ValueError, match=r"the reference's y_inf is not finite at t = 0\.5"):
        simulate_hybrid(Scenario(table=TAB, reference=bad, q0=[1.0, 0.5], horizon=1.0, points=3))


@pytest.mark.parametrize("n", [0, 2.5, True])
def test_hybrid_model_refuses_a_dimension_that_is_not_a_whole_number(n):
    with pytest.raises(ValueError, match=r"n \(the box's dimension\) must be an integer >= 1"):
        HybridModel("input", n=n)


def test_a_force_not_finite_is_refused_at_its_first_bad_time():
    # sqrt(0.5 - t) is NaN from t = 0.75 on the grid 0, 0.25, ..., 1.5
    with pytest.raises(ValueError, match=r"force\(t\) is not finite at t = 0\.75 "):
        simulate_plant(TAB, [1.0, 0.5], [0.0, 0.0], np.linspace(0.0, 1.5, 7), force=lambda s: [ca.sqrt(0.5 - s), 0.0])


def test_forces_on_the_compiled_engine_raise_where_it_cannot_be_built(monkeypatch):
    # asked for the compiled loop where it is not built, forces raises (as integrate does) instead of
    # evaluating CasADi's Function; with "auto" it evaluates CasADi's: u = t / 2 here
    from billiard_unfolding.hybrid import compiled
    from billiard_unfolding.hybrid.driver import forces

    refuse_compiled_loop(monkeypatch)
    model = HybridModel(lambda s: [s / 2, 0.0])
    p = PARAMS.pack(lengths=TAB.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=0.0)
    t = np.array([0.0, 1.0, 3.0])
    assert forces(model, t, _plant_state([1.0, 0.5], [0.0, 0.0]), p).tolist() == [[0.0, 0.0], [0.5, 0.0],
                                                                                  [1.5, 0.0]]
    with pytest.raises(compiled.CompiledLoopError):
        forces(model, t, _plant_state([1.0, 0.5], [0.0, 0.0]), p, engine="compiled")


def test_pushed_ball_is_released_when_the_force_turns():
    # held force -1 towards B from rest at height 0.5, e = 0.5: at rest on B from t ~ 3 (the Zeno limit);
    # the force held from t = 3.5 on is +0.5: released at once (the force turns at a step's start, where no
    # event fires), q2 = (t - 3.5)^2 / 4
    pl = HeldForcePlant(TAB, [1.0, 0.5], [0.0, 0.0], restitution=0.5)
    for k in range(35):
        pl.step(0.1 * k, 0.1, [0.0, -1.0])
    assert pl.k == [0, -1] and pl.q[1] == 0.0 and pl.dq[1] == 0.0
    for k in range(35, 45):
        pl.step(0.1 * k, 0.1, [0.0, 0.5])
        assert pl.k == [0, 0]
    assert pl.q[1] == pytest.approx(0.25, abs=1e-9) and pl.dq[1] == pytest.approx(0.5, abs=1e-9)
    # the force back to -1 from t = 4.5: the ball decelerates, q2 = 0.25 + s / 2 - s^2 / 2 (a contact flag left
    # at -1 clipped the acceleration to >= 0 and the ball flew on at constant speed, through the top edge)
    for k in range(45, 50):
        pl.step(0.1 * k, 0.1, [0.0, -1.0])
    assert pl.q[1] == pytest.approx(0.375, abs=1e-9) and pl.dq[1] == pytest.approx(0.0, abs=1e-9)


def test_a_held_force_of_zero_releases_a_resting_contact():
    # pushed onto B from q2 = 0 with e = 0.5: the Zeno sequence is cut at once, at rest on B (k2 = -1); a
    # held force of exactly 0 no longer pushes (k u <= 0): released, the ball staying where it is
    pl = HeldForcePlant(TAB, [1.0, 0.0], [0.0, 0.0], restitution=0.5)
    pl.step(0.0, 0.1, [0.0, -1.0])
    assert pl.k == [0, -1] and pl.q[1] == 0.0
    pl.step(0.1, 0.1, [0.0, 0.0])
    assert pl.k == [0, 0] and pl.q[1] == 0.0 and pl.dq[1] == 0.0


def test_refine_splits_each_interval():
    from billiard_unfolding.hybrid.driver import _refine

    assert _refine(np.array([0.0, 1.0, 3.0]), 4).tolist() == [0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert _refine(np.array([0.0, 1.0, 3.0]), 1).tolist() == [0.0, 1.0, 3.0]
    assert _refine(np.array([0.0, 1.0, 3.0]), 2).tolist() == [0.0, 0.5, 1.0, 2.0, 3.0]


def test_internal_grid_and_its_limits():
    from billiard_unfolding.hybrid.driver import internal_grid as _internal_grid

    tin, idx = _internal_grid(np.array([0.0, 1.0, 1.25]), 0.3)
    assert np.allclose(tin, [0.0, 0.25, 0.5, 0.75, 1.0, 1.25]) and idx.tolist() == [0, 4, 5]
    # 1e12 s at h_max = 1e-5 s: 1e17 internal steps, far beyond MAX_INTERVALS
    with pytest.raises(ValueError, match=r"horizon T = 1e\+12 needs 1e\+17 internal steps"):
        _internal_grid(np.array([0.0, 1.0, 1e12]), 1e-5)
    # 5e7 steps of 1e-5 s from the grid's start t = 100 reach T = 600
    with pytest.raises(ValueError, match=r"at most 5e\+07 are supported \(T <= 600 at this h_max\)"):
        _internal_grid(np.array([100.0, 1e12]), 1e-5)
    # 5e7 steps of 2 s end at t = 1e17, where t + 2 == t
    with pytest.raises(ValueError, match=r"times up to t = 1e\+17 do not resolve h_max = 2 s"):
        _internal_grid(np.array([1e17 - 1e8, 1e17]), 2.0)


def _states(rows):
    x = np.zeros((len(rows), STATE.size))
    for i, (q, k) in enumerate(rows):
        x[i, STATE["q"]] = q
        x[i, STATE["k"]] = k
        x[i, STATE["b0"]] = [-3e-9, -1e-9]      # armed just past the edges of Table(3, 1)
        x[i, STATE["bL"]] = [3.0 + 3e-9, 1.0 + 1e-9]
    return x


def test_first_miss_names_the_first_row_and_edge():
    from billiard_unfolding.hybrid.contact import _first_miss

    inside = ([1.0, 0.5], [0, 0])
    assert _first_miss(_states([inside, inside])) is None
    # row 1: axis 1 past its top edge (indicator 3); row 2: axis 0 past 0 (indicator 0)
    x = _states([inside, ([1.0, 1.1], [0, 0]), ([-0.1, 0.5], [0, 0])])
    assert _first_miss(x) == (1, 3)
    assert _first_miss(_states([inside, ([-0.1, 0.5], [0, 0])])) == (1, 0)
    assert _first_miss(_states([([1.0, -0.1], [0, 0])])) == (0, 2)
    assert _first_miss(_states([([3.2, 0.5], [0, 0])])) == (0, 1)
    # an axis in resting contact is not a miss
    assert _first_miss(_states([([-0.1, 0.5], [-1, 0])])) is None


def test_event_note_is_shown_once_per_process(monkeypatch, capsys):
    import billiard_unfolding.hybrid.driver as hy

    monkeypatch.setattr(hy, "_event_note_shown", False)
    m = HybridModel(lambda t: [0.0, 0.0])
    for name in ("a", "b"):
        hy._integrator(name, "cvodes", m.dae, 0.0, [0.5, 1.0], {"transition": m.transition})
    assert capsys.readouterr().err.count(hy.EVENT_NOTE) == 1


def test_casadi_output_other_than_the_event_note_is_passed_on(monkeypatch, capsys):
    # the note is dropped after its first showing; what else the build prints after it still reaches stderr
    import sys

    import billiard_unfolding.hybrid.driver as hy

    def integrator(*args):
        sys.stderr.write(f"{hy.EVENT_NOTE}\nsomething else\n")

    monkeypatch.setattr(hy, "_event_note_shown", True)
    monkeypatch.setattr(ca, "integrator", integrator)
    hy._integrator("a", "cvodes", {}, 0.0, [1.0], {})
    assert capsys.readouterr().err == "something else\n"


def test_initial_thresholds_are_armed_edge_eps_times_each_side_past_the_edges():
    from billiard_unfolding.hybrid.contact import _state

    x = _state(Table(3.0, 0.5), [1.0, 0.25], [0.0, 0.0])
    np.testing.assert_allclose(x[STATE["b0"]], [-3e-9, -5e-10], rtol=1e-15, atol=0)
    np.testing.assert_allclose(x[STATE["bL"]], [3.0 + 3e-9, 0.5 + 5e-10], rtol=1e-15, atol=0)


def _plant_state(q, dq, k=(0, 0)):
    from billiard_unfolding.hybrid.contact import _arm

    return STATE.pack(q=q, dq=dq, qh=0.0, vh=0.0, c=0.0, s=1.0, k=k, **_arm(TAB))


@pytest.mark.parametrize(("u", "q", "want_q", "want_k"), [
    ([-1.0, 0.0], [1e-4, 0.5], [0.0, 0.5], [-1, 0]),      # pushed into L from 1e-4 away: rests on L
    ([1.0, 0.0], [3.0 - 1e-4, 0.5], [3.0, 0.5], [1, 0]),  # pushed into R
    ([0.0, 1.0], [1.0, 1.0 - 5e-4], [1.0, 1.0], [0, 1]),  # pushed into T
])
def test_rest_near_edges(u, q, want_q, want_k):
    from billiard_unfolding.hybrid.contact import _rest_near_edges

    model = HybridModel("input")
    p = PARAMS.pack(lengths=TAB.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=u)
    x = _rest_near_edges(model, _plant_state(q, [0.3, -0.2]), p)
    assert x[STATE["q"]].tolist() == want_q and x[STATE["k"]].tolist() == want_k
    assert x[STATE["dq"]].tolist() == [0.0 if want_k[j] else [0.3, -0.2][j] for j in (0, 1)]
    j = want_k.index(next(k for k in want_k if k))
    assert x[STATE["b0"]][j] == -EDGE_EPS * TAB.lengths[j] and x[STATE["bL"]][j] == (1 + EDGE_EPS) * TAB.lengths[j]
    assert x[STATE["b0"]][1 - j] == _plant_state(q, [0.3, -0.2])[STATE["b0"]][1 - j]
    # pulled away from the edge, or too far from it: nothing to do
    assert _rest_near_edges(model, _plant_state([0.5, 0.5], [0.3, -0.2]), p) is None


def test_rest_near_edges_needs_a_push_and_a_free_axis():
    from billiard_unfolding.hybrid.contact import _rest_near_edges

    model = HybridModel("input")

    def params(u):
        return PARAMS.pack(lengths=TAB.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=u)

    # no force pushes: nothing rests, however near the edges
    for q in ([1e-4, 1e-4], [3.0 - 1e-4, 1.0 - 1e-4]):
        assert _rest_near_edges(model, _plant_state(q, [0.3, -0.2]), params([0.0, 0.0])) is None
    # axis 1 already at rest on L is left as it is, axis 2 pushed into T still comes to rest
    x = _rest_near_edges(model, _plant_state([0.0, 1.0 - 5e-4], [0.0, 0.3], k=(-1, 0)), params([-1.0, 1.0]))
    assert x[STATE["k"]].tolist() == [-1, 1] and x[STATE["q"]].tolist() == [0.0, 1.0]
    assert x[STATE["dq"]].tolist() == [0.0, 0.0]


@pytest.mark.parametrize(("face", "q2", "u2", "k2"), [(2, 0.0, -0.5, -1), (2, 0.0, 0.5, 0), (3, 1.0, 0.5, 1),
                                                      (3, 1.0, -0.5, 0)])
def test_a_graze_rests_only_where_the_force_pushes(face, q2, u2, k2):
    # the ball on B (face 2) or T (face 3) with dq2 = 0, a graze, under a held force of 0.5 into the face or
    # away from it: no impact (s and the tangential motion unchanged), resting contact only where it pushes
    model = HybridModel("input")
    p = PARAMS.pack(lengths=TAB.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=[0.0, u2])
    post = np.array(model.transition(index=face, t=0.0, x=_plant_state([1.0, q2], [0.3, 0.0]), p=p)["post_x"])
    post = post.ravel()
    assert post[STATE["k"]].tolist() == [0, k2] and post[STATE["s"]].tolist() == [1.0, 1.0]
    assert post[STATE["q"]].tolist() == [1.0, q2] and post[STATE["dq"]].tolist() == [0.3, 0.0]


def test_plant_result_has_no_reference():
    r = simulate_plant(TAB, [1.0, 0.5], [1.0, 0.0], [0.0, 1.0, 2.0])
    # never past an edge (it reaches q1 = L1 = 3 at the last time, t = 2): never outside P, to rounding
    assert r.info["max_outside"] <= 1e-15
    assert r.y_inf.shape == r.dy_inf.shape == r.y.shape == (3, 2)
    assert np.all(np.isnan(r.y_inf)) and np.all(np.isnan(r.dy_inf))


@pytest.mark.parametrize(("gap", "far"), [(999.5, False), (1000.5, True)])
def test_cause_names_a_far_observer_beyond_1000_lengths(gap, far):
    from billiard_unfolding.hybrid.contact import _cause

    model = HybridModel("input")
    p = PARAMS.pack(lengths=TAB.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=0.0)
    x = _plant_state([1.0, 0.5], [0.0, 0.0])
    x[STATE["qh"]] = [1.0 + gap * 3.0, 0.5]
    assert ("the observer state" in _cause(model, x, p, np.array([0.0, 1.0]))) == far


@pytest.mark.parametrize(("speed", "fast"), [(0.5, True), (0.05, False)])
def test_cause_names_impacts_too_fast_from_the_speed_alone(speed, fast):
    # no force: the time between impacts is L / |dq|, on a table of side 1e-5 at speed 0.5 2e-5 s, below the
    # 1e-4 s the diagnosis names (at 0.05: 2e-4 s, no cause seen)
    from billiard_unfolding.hybrid.contact import _arm, _cause

    tab = Table(1e-5, 1e-5)
    p = PARAMS.pack(lengths=tab.lengths, restitution=1.0, gains=1.0, y0=0.0, v=0.0, t0=0.0, u=0.0)
    x = STATE.pack(q=5e-6, dq=[speed, 0.0], qh=5e-6, vh=0.0, c=0.0, s=1.0, k=0.0, **_arm(tab))
    assert ("give an impact every 2e-05 s" in _cause(HybridModel("input"), x, p, np.array([0.0, 1.0]))) == fast


def test_hybrid_sees_the_impacts_of_a_start_just_off_an_edge():
    tab = Table(1.0, 2.0)
    sc = Scenario(table=tab, reference=FreeBallReference(tab, [0.0, 0.0], [0.0, 1.0]), q0=[0.5, 2e-6],
                  dq0=[0.0, 0.0], copy0=(0, 1), horizon=1.0, points=11)
    r = simulate_hybrid(sc)
    assert np.allclose(r.q_inf, _theorem2_q_inf(sc, r.t), rtol=0, atol=1e-6)


def test_a_slow_free_ball_rebounds_instead_of_resting():
    # no force: an impact slower than rest_velocity = 1e-6 is still an impact (resting needs a push)
    r = simulate_plant(TAB, [1e-6, 0.5], [-5e-7, 0.0], [0.0, 2.0, 4.0])
    assert [i.edge for i in r.impacts] == ["L"] and r.impacts[0].time == pytest.approx(2.0, abs=1e-6)
    assert np.all(r.contact == 0)
    assert r.q[-1, 0] == pytest.approx(1e-6, abs=1e-12) and r.dq[-1, 0] == pytest.approx(5e-7, rel=1e-6)


def test_a_smoothly_turning_force_releases_the_contact():
    # starts on B, force t / 3.5 - 1 on axis 1: pushes until t = 3.5, then pulls: q2 = (t - 3.5)^3 / 21.
    # The force is exactly 0 at the output time t = 3.5, where CasADi 3.8 reported no crossing of a
    # release indicator k u that was exactly 0 there (hence RELEASE_EPS)
    t = np.linspace(0.0, 5.0, 51)
    r = simulate_plant(TAB, [1.0, 0.0], [0.0, 0.0], t, force=lambda s: [0.0, s / 3.5 - 1.0], restitution=0.5)
    late = t >= 3.6
    assert np.allclose(r.q[late, 1], (t[late] - 3.5) ** 3 / 21, atol=1e-6)
    assert np.all(r.contact[late, 1] == 0)
    # the result's force is the force at the grid's times (before the contact's clipping)
    assert np.allclose(r.u, np.column_stack([0 * t, t / 3.5 - 1.0]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("w", [1.0, 2.0])
def test_a_contact_is_released_where_its_indicator_fired(w):
    # starts on B, force 1 - 2 exp(-w t) on axis 1: pushes until t* = ln 2 / w, then pulls; after t*, with
    # s = t - t*: q2 = s^2 / 2 + (2 / w) ((1/2 - exp(-w t)) / w - s / 2).  CasADi locates the release a hair
    # before t*, where k u is still > 0, and does not report it again: the transition releases on the fired
    # index (a flag left at -1 would clip the acceleration to >= 0 once the force pushed again)
    import casadi as ca

    t = np.linspace(0.0, 2.0, 21)
    r = simulate_plant(TAB, [1.0, 0.0], [0.0, 0.0], t, force=lambda s: [0.0, 1.0 - 2.0 * ca.exp(-w * s)],
                       restitution=0.5)
    t_star = np.log(2.0) / w
    late, s = t > t_star, t - t_star
    q2 = s**2 / 2 + (2 / w) * ((0.5 - np.exp(-w * t)) / w - s / 2)
    assert np.allclose(r.q[late, 1], q2[late], rtol=0, atol=1e-9)
    assert np.all(r.q[~late, 1] == 0.0)
    assert np.all(r.contact[late, 1] == 0) and np.all(r.contact[1:][~late[1:], 1] == -1)


def test_layout_names_the_blocks_in_order():
    P = Layout(("lengths", 2), ("restitution", 1), ("gains", 8), ("t0", 1))
    assert P.size == 12 and P.names == ("lengths", "restitution", "gains", "t0")
    assert (P["lengths"], P["restitution"], P["gains"], P["t0"]) == (slice(0, 2), slice(2, 3), slice(3, 11),
                                                                      slice(11, 12))
    v = P.pack(lengths=[3.0, 1.0], restitution=0.5, gains=np.arange(8), t0=7.0)
    assert v.tolist() == [3.0, 1.0, 0.5, 0, 1, 2, 3, 4, 5, 6, 7, 7.0]
    assert v[P["gains"]].tolist() == list(range(8)) and "gains" in P and "u" not in P
    x = ca.SX.sym("x", P.size)
    assert str(x[P["restitution"]]) == "x_2"  # the same slices index CasADi expressions


@pytest.mark.parametrize(("call", "words"), [
    (lambda: Layout(("q", 2), ("q", 1)), ["'q'", "twice"]),
    (lambda: Layout(("q", 0)), ["'q'", "integer >= 1", "0"]),
    (lambda: Layout(("q", 2.0)), ["'q'", "integer >= 1"]),
    (lambda: Layout(("q", 2))["dq"], ["'dq'", "q"]),
    (lambda: Layout(("q", 2), ("k", 1)).pack(q=[1, 2]), ["missing ['k']"]),
    (lambda: Layout(("q", 2)).pack(q=[1, 2], u=0), ["unknown ['u']"]),
    (lambda: Layout(("q", 2)).pack(q=[1, 2, 3]), ["'q'", "2 entries", "got 3"]),
    (lambda: Layout(("q", 2), ("dq", 3)).pack(q=0, dq=[1, 2]), ["'dq'", "has 3 entries", "got 2"]),
])
def test_layout_refuses_bad_blocks_by_name(call, words):
    with pytest.raises((ValueError, KeyError)) as info:
        call()
    assert all(w in str(info.value) for w in words), str(info.value)


class _Corridor:
    """A free ball in [0, 1] (one axis) with elastic walls: a minimal :class:`EventModel`."""

    name = "corridor"
    state = Layout(("q", 1), ("dq", 1))
    params = Layout(("t0", 1))

    def __init__(self):
        tau, x, p = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("p", 1)
        q, dq = x[0], x[1]
        eps = 1e-9  # the indicators trigger just past the walls
        self.dae = {"t": tau, "x": x, "p": p, "ode": ca.vertcat(dq, 0), "zero": ca.vertcat(q + eps, 1 + eps - q)}
        index = ca.SX.sym("index")
        # mirror about the wall the ball is past (exact for free motion wherever it is applied)
        q_new = ca.if_else(q < 0, -q, ca.if_else(q > 1, 2 - q, q))
        post = ca.vertcat(q_new, ca.if_else(ca.logic_or(q < 0, q > 1), -dq, dq))
        self.transition = ca.Function("transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post},
                                      ca.event_in(), ca.event_out())
        self.force_fn = ca.Function("force", [tau, x, p], [ca.SX(0) + 0 * tau], ["t", "x", "p"], ["u"])

    def first_miss(self, xs, slack=True):
        tol = 2e-9 if slack else 1e-9
        past = np.column_stack([xs[:, 0] < -tol, xs[:, 0] > 1 + tol])
        rows = np.nonzero(past.any(axis=1))[0]
        return None if rows.size == 0 else (int(rows[0]), int(np.argmax(past[rows[0]])))

    def rest_near_edges(self, x, p):
        return None

    def cause(self, x, p):
        return None


def test_the_driver_runs_any_model_of_its_interface():
    model: EventModel = _Corridor()
    q0, v = 0.3, 0.73  # no wall reached exactly on an output time (where the velocity has two values)
    t = np.linspace(0.0, 20.0, 201)  # 2.5 chunks of 250 internal intervals of 0.04 s
    xs, log = integrate(model, [q0, v], np.zeros(1), t, 1e-12, 0.04)
    # closed form: the unfolded motion q0 + v t folded into [0, 1] (a triangle wave)
    s = np.mod(q0 + v * t, 2.0)
    assert np.abs(xs[:, 0] - np.where(s <= 1.0, s, 2.0 - s)).max() < 1e-9
    assert np.allclose(xs[:, 1], np.where(s <= 1.0, v, -v), rtol=0, atol=1e-12)
    hits = (np.arange(1, 16) - q0) / v  # q0 + v t = 1, 2, ... (the walls 1, 0, 1, ...)
    assert len(log) == int(np.sum(hits <= t[-1])) == 14
    # each event fires 1e-9 past its wall, 1e-9 / v = 1.4e-9 s after the hit
    assert np.allclose([e[0] for e in log], hits[:14], rtol=0, atol=1e-8)


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"x0": [0.3]}, ["x0 (initial state)", "2 entries", "q=1, dq=1", "got 1"]),
    ({"p": [0.0, 0.0]}, ["p (parameters)", "1 entries", "got 2"]),
    ({"t": [0.0, 1.0, 1.0]}, ["t (time grid)", "strictly increasing"]),
    ({"tol": 0.0}, ["tol", "> 0"]),
    ({"h_max": -1.0}, ["h_max", "> 0"]),
    ({"max_events": 0}, ["max_events", "integer >= 1"]),
    ({"max_events": 2.5}, ["max_events", "integer >= 1"]),
])
def test_integrate_refuses_bad_input_by_name(kwargs, words):
    args = {"x0": [0.3, 0.73], "p": [0.0], "t": [0.0, 1.0], "tol": 1e-12, "h_max": 0.1, "max_events": 10} | kwargs
    with pytest.raises(ValueError) as info:
        integrate(_Corridor(), **args)
    assert all(w in str(info.value) for w in words), str(info.value)


@pytest.mark.parametrize(("bound", "when"), [(5, "7.80822"), (12, "17.3973"), (13, "18.7671")])
def test_integrate_stops_at_the_first_event_beyond_max_events(bound, when):
    # 14 impacts in 20 s, the k-th at (k - 0.3) / 0.73 s (see above), in three chunks of 250
    # internal intervals: a bound of n stops the run at the impact n + 1, in any chunk
    t = np.linspace(0.0, 20.0, 201)
    _, log = integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-12, 0.04, max_events=14)
    assert len(log) == 14
    with pytest.raises(RuntimeError, match=rf"more than max_events = {bound} impacts by t = {when} "
                                           r"\(ball speed 0\.73 there\)"):
        integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-12, 0.04, max_events=bound)


def _event_location_lost(monkeypatch, how):
    """CVODES's event location lost at every crossing of an armed edge: ``"fails"``, CVODES stops with an
    error before any transition (as CasADi 3.8's "tout too far back"); ``"silent"``, no crossing is reported
    (the states are the motion without events).  Where no edge is crossed the chunk runs as it would."""
    import types

    import billiard_unfolding.hybrid.driver as hy

    def chunk_integrator(model, rel, tol):
        plain = hy._plain_integrator(model, rel, tol)
        rec = types.SimpleNamespace(log=[], limit=None, overflow=None)  # no transition is ever called

        def run(**kwargs):
            out = plain(**kwargs)
            if how == "fails" and model.first_miss(np.array(out["xf"]).T, slack=False) is not None:
                raise RuntimeError("CVODES failed in the event location (by the test)")
            return out

        return run, rec

    monkeypatch.setattr(hy, "_chunk_integrator", chunk_integrator)


def _corridor_wave(q0, v, t):
    s = np.mod(q0 + v * t, 2.0)  # the unfolded motion folded into [0, 1]
    return np.where(s <= 1.0, s, 2.0 - s)


def test_the_scans_find_every_impact_where_cvodes_fails_at_each(monkeypatch):
    # every crossing makes CVODES fail: each chunk is split down to its output interval of 0.1 s, which
    # the scan searches; the indicators trigger 1e-9 past the walls, at (k - q0 + 1e-9) / v, and the scan
    # returns the first of its output times past that, at most (0.1 s) / 64^3 later
    from billiard_unfolding.hybrid.driver import SCAN_LEVELS, SCAN_POINTS

    _event_location_lost(monkeypatch, "fails")
    q0, v = 0.3, 0.73
    t = np.linspace(0.0, 5.0, 51)
    xs, log = integrate(_Corridor(), [q0, v], [0.0], t, 1e-12, 0.1, engine="cvodes")
    assert np.abs(xs[:, 0] - _corridor_wave(q0, v, t)).max() < 1e-9
    hits = (np.arange(1, 4) - q0 + 1e-9) / v
    late = np.array([e[0] for e in log]) - hits
    assert len(log) == 3 and np.all((late > -1e-11) & (late <= 0.1 / SCAN_POINTS**SCAN_LEVELS + 1e-11))
    # a bound on the events stops the run at the scanned impact beyond it, at t = 3.6986
    with pytest.raises(RuntimeError, match=r"more than max_events = 2 impacts by t = 3\.6986"):
        integrate(_Corridor(), [q0, v], [0.0], t, 1e-12, 0.1, max_events=2, engine="cvodes")


def test_a_scan_brackets_a_crossing_at_the_end_of_its_interval():
    from billiard_unfolding.hybrid.driver import SCAN_LEVELS, SCAN_POINTS, _scan

    # from q = 0.5 at t = 2 at speed 1: the armed wall q = 1 + 1e-9 is crossed at t = 2.5 + 1e-9, 98 % into
    # [2, 2.51]; the scan's bracket after its levels is 0.51 / 64^3 s
    t_past, x, index = _scan(_Corridor(), [0.5, 1.0], [0.0], 2.0, 2.51, 1e-12)
    assert index == 1 and 2.5 + 1e-9 <= t_past <= 2.5 + 1e-9 + 0.51 / SCAN_POINTS**SCAN_LEVELS + 1e-12
    assert x.tolist() == pytest.approx([t_past - 1.5, 1.0], abs=1e-12)
    assert _scan(_Corridor(), [0.5, 1.0], [0.0], 2.0, 2.49, 1e-12) is None


def test_the_scans_stop_after_max_scans_impacts_in_one_output_interval(monkeypatch):
    # at speed 1000 a wall is crossed every 1 ms, at (k - 0.3) / 1000 s: 99 crossings in the one output
    # interval [0, 0.1], where CVODES fails at each; after MAX_SCANS scanned impacts in a row the run stops,
    # from the last one scanned
    from billiard_unfolding.hybrid.driver import MAX_SCANS

    _event_location_lost(monkeypatch, "fails")
    last = f"{(MAX_SCANS - 0.3) / 1000:.4f}".replace(".", r"\.")
    with pytest.raises(RuntimeError, match=rf"failed between t = {last}\d* and 0\.1 "):
        integrate(_Corridor(), [0.3, 1000.0], [0.0], [0.0, 0.1], 1e-12, 0.1, engine="cvodes")


def test_a_crossing_cvodes_does_not_report_is_applied_at_the_next_output_time(monkeypatch):
    # no crossing is reported on any grid: the transition (here the mirror, exact wherever it is applied)
    # is applied at the first output time past each crossing, 1.0, 2.4 and 3.7 for crossings at (k - q0) / v
    _event_location_lost(monkeypatch, "silent")
    q0, v = 0.3, 0.73
    t = np.linspace(0.0, 5.0, 51)
    xs, log = integrate(_Corridor(), [q0, v], [0.0], t, 1e-12, 0.1, engine="cvodes")
    assert np.abs(xs[:, 0] - _corridor_wave(q0, v, t)).max() < 1e-9
    assert [e[0] for e in log] == pytest.approx([1.0, 2.4, 3.7], abs=1e-12)


@pytest.mark.parametrize("copy", [(0, 1), (0, -1)])
def test_reflection_model_starts_at_rest_just_off_an_edge_it_is_pulled_into(copy):
    # the ball at rest 2e-6 from x2 = 0 (seen from the copy of the word), pulled into it by the
    # controller: CasADi 3.8 projects the crossing past the real one and CVODES stops inside the
    # first output interval on every grid; the driver's scan finds the crossing (closed form:
    # the ball moves as Theorem 2 says in P_inf, impacts where it crosses the copies' edges)
    # (the copies across the edges x2 = L2 and x2 = 0 of the box 1 x 2, which is the rectangle)
    from billiard_unfolding import Box, FreeBallReference, Scenario, impacts_agree, simulate
    from billiard_unfolding.hybrid import simulate_reflection

    box = Box(1.0, 2.0)
    sc = Scenario(box, FreeBallReference(box, [0.0, 0.0], [0.0, 1.0]), q0=[0.5, 2e-6], dq0=[0.0, 0.0], copy0=copy,
                  horizon=1.0, points=11)
    hy, ex = simulate_reflection(sc), simulate(sc, method="exact")
    assert np.abs(hy.q_inf - ex.q_inf).max() < 1e-9
    assert len(ex.impacts) >= 1 and impacts_agree(hy.impacts, ex.impacts, atol=1e-5)


@pytest.mark.parametrize(("gap", "far"), [(999.0, False), (1001.0, True)])
def test_reflection_model_names_a_far_observer_beyond_1000_sizes(gap, far):
    # the observer's distance to the ball in P_inf against 1000 times the table's size (the
    # diameter of the box 1 x 2, sqrt 5); at rest with gains 1 the force is the observer's pull
    from billiard_unfolding import Box
    from billiard_unfolding.hybrid.reflection import ReflectionModel, _x0

    box = Box(1.0, 2.0)
    model = ReflectionModel(box)
    x = _x0(model, np.array([0.5, 1.0]), np.zeros(2), np.array([0.5 + gap * np.sqrt(5.0), 1.0]), np.zeros(2),
            box.identity())
    p = model.params.pack(gains=1.0, y0=[0.5, 1.0], v=0.0, t0=0.0)
    cause = model.cause(x, p)
    assert (cause is not None and "the observer state" in cause) == far
    x[model.state["dq"]] = np.nan
    assert model.cause(x, p) == "the state is not finite (NaN or inf)"
