"""Tests that kill the mutants of the hybrid driver and contact model the other tests let live (docs/guide/mutation.md).

Oracles the hybrid model does not compute: the error dynamics of Theorem 2 (``expm(E t) e0``
with ``E = controller.error_dynamics_matrix``, for any admissible reference, free or not);
the analytic impacts of a ball started on its free-ball reference; the bounces of a free
or pushed ball with restitution e, by hand (times, speeds, the Zeno limit).
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Gains, HeldForcePlant, Scenario, Table, UnfoldedReference
from billiard_unfolding.controller import error_dynamics_matrix
from billiard_unfolding.hybrid import EDGE_EPS, HybridModel, simulate_hybrid, simulate_plant
from billiard_unfolding.hybrid.contact import PARAMS, STATE
from scipy.linalg import expm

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


def test_plant_result_has_no_reference():
    r = simulate_plant(TAB, [1.0, 0.5], [1.0, 0.0], [0.0, 1.0, 2.0])
    assert r.info["max_outside"] == 0.0          # never at an edge: never outside P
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
