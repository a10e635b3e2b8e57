"""method="heyoka": the contact model in heyoka against the closed form, the CVODES engine and analytic runs."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

hy = pytest.importorskip("heyoka", reason="method='heyoka' needs the optional heyoka package (the peers extra)")

from billiard_unfolding import (  # noqa: E402
    FreeBallReference,
    Gains,
    Scenario,
    Table,
    UnfoldedReference,
    make_shape,
    simulate,
)
from billiard_unfolding.hybrid.contact import (  # noqa: E402
    HybridModel,
    _impacts_from_log,
    _model,
    _params,
    _plant_params,
    _result,
    _state,
    simulate_hybrid,
    state_layout,
)
from billiard_unfolding.hybrid.driver import EventLog  # noqa: E402
from billiard_unfolding.hybrid.taylor import (  # noqa: E402
    HeyokaEngine,
    casadi_to_heyoka,
    event_functions,
    impacts_of_log,
)
from billiard_unfolding.result import Impact  # noqa: E402

TAB = Table(2.0, 1.5)
STATE_LAYOUT = _model("controller", None, 1e-6, 5e-2, 2).state
TWO = Scenario(TAB, FreeBallReference(TAB, [1.5, 1.0], [0.7, -0.9]), Gains((2.5, 2.0, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0)),
               q0=[0.5, 0.4], dq0=[0.8, 0.6], copy0=(0, 0), horizon=60.0, points=601)


def _same_impacts(a, b, atol):
    """The same impacts, edge by edge, at times within atol (simultaneous ones in any order)."""
    assert len(a.impacts) == len(b.impacts)
    ka = sorted((round(i.time, 5), i.edge) for i in a.impacts)
    kb = sorted((round(i.time, 5), i.edge) for i in b.impacts)
    assert [e for _, e in ka] == [e for _, e in kb]
    ta = np.sort([i.time for i in a.impacts])
    tb = np.sort([i.time for i in b.impacts])
    return float(np.max(np.abs(ta - tb))) if len(ta) else 0.0


# ----------------------------------------------------------------------------- the translation
@pytest.fixture(scope="module")
def transition_cfunc():
    """The model's transition translated into one compiled heyoka function of (index, t, x, p)."""
    m = _model("controller", None, 1e-6, 5e-2, 2)
    tr = m.transition
    args = hy.make_vars("index", "t", *[f"x{i}" for i in range(18)], *[f"p{i}" for i in range(18)])
    (post, _) = casadi_to_heyoka(tr, [[args[0]], [args[1]], args[2:20], [], args[20:], []])
    return m, hy.cfunc([hy.expression(v) if isinstance(v, float) else v for v in post], list(args))


def _random_states(rng, n):
    """States at and near the edges (inside, on them, just past their thresholds), every contact flag
    and copy sign, with the index of an indicator that can fire there (an edge the ball is at, or the
    release of an axis in contact)."""
    L = np.array([3.0, 1.0])
    out = []
    for _ in range(n):
        where = rng.choice(["in", "edge0", "edgeL", "past0", "pastL"], size=2)
        q = rng.uniform(0, 1, 2) * L
        q = np.select([where == "edge0", where == "edgeL", where == "past0", where == "pastL"],
                      [0.0, L, -1.5e-9 * L, (1 + 1.5e-9) * L], q)
        dq = rng.normal(size=2) * rng.choice([0.0, 1e-7, 1.0], 2)
        k = np.where(np.isin(where, ["edge0", "edgeL"]), rng.choice([-1.0, 0.0, 1.0], 2), 0.0)
        s = rng.choice([-1.0, 1.0], 2)
        x = np.concatenate([q, dq, rng.normal(size=2), rng.normal(size=2), rng.integers(-3, 3, 2) * L, s, k,
                            -1e-9 * L, (1 + 1e-9) * L])
        p = np.concatenate([L, [rng.choice([1.0, 0.5])], rng.uniform(0.5, 3, 8), rng.normal(size=2),
                            rng.normal(size=2), [0.0], rng.normal(size=2)])
        can = [2 * j + (1 if w.endswith("L") else 0) for j, w in enumerate(where) if w != "in"]
        can += [4 + j for j in range(2) if k[j] != 0]
        out.append((float(rng.choice(can)) if can else -1.0, float(rng.uniform(0, 10)), x, p))  # -1: none fired
    return out


def test_the_translated_transition_is_casadis_on_states_at_every_edge_and_mode(transition_cfunc, rng):
    m, cf = transition_cfunc
    cases = _random_states(rng, 400)
    got = cf(np.array([np.concatenate([[i, t], x, p]) for i, t, x, p in cases]).T.copy()).T
    want = np.array([np.array(m.transition(index=i, t=t, x=x, p=p)["post_x"]).ravel() for i, t, x, p in cases])
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)  # (heyoka may fuse a multiply-add)
    # the cases reach the transition's branches: impacts, resting contact, releases
    assert np.any(got[:, 10:12] != np.array([x[10:12] for _, _, x, _ in cases]))  # s flipped
    assert np.any((got[:, 12:14] != 0) & (np.array([x[12:14] for _, _, x, _ in cases]) == 0))  # rest entered


def test_the_translated_ode_and_indicators_are_casadis(rng):
    m = _model("controller", None, 1e-6, 5e-2, 2)
    f = ca.Function("f", [m.dae["t"], m.dae["x"], m.dae["p"]], [m.dae["ode"], m.dae["zero"]])
    args = hy.make_vars("t", *[f"x{i}" for i in range(18)], *[f"p{i}" for i in range(18)])
    ode, zero = casadi_to_heyoka(f, [[args[0]], args[1:19], args[19:]])
    cf = hy.cfunc([hy.expression(v) if isinstance(v, float) else v for v in ode + zero], list(args))
    cases = _random_states(rng, 200)
    got = cf(np.array([np.concatenate([[t], x, p]) for _, t, x, p in cases]).T.copy()).T
    want = np.array([np.concatenate([np.array(v).ravel() for v in f(t, x, p)]) for _, t, x, p in cases])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)  # (heyoka may fuse a multiply-add)


_BUILDERS = {
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b, "div": lambda a, b: a / b,
    "neg": lambda a, b: -a, "twice": lambda a, b: 2 * a, "sq": lambda a, b: a**2, "eq": lambda a, b: a == b,
    "ne": lambda a, b: a != b, "lt": lambda a, b: a < b, "le": lambda a, b: a <= b,
    "not": lambda a, b: ca.logic_not(a), "and": lambda a, b: ca.logic_and(a, b),
    "or": lambda a, b: ca.logic_or(a, b), "if_else": lambda a, b: ca.if_else(a, b, 0),
    "fmin": lambda a, b: ca.fmin(a, b), "fmax": lambda a, b: ca.fmax(a, b), "fabs": lambda a, b: ca.fabs(a),
    "sign": lambda a, b: ca.sign(a), "inv": lambda a, b: 1 / a,
}


@pytest.mark.parametrize("name", list(_BUILDERS))
def test_numbers_fold_as_casadi_evaluates_them_and_symbols_compile_to_the_same(name):
    """Every operation, on numbers (folded while translating, as the contact flags are) and on heyoka
    variables (compiled), gives CasADi's own value; the pairs include ties, zeros and signs."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = ca.Function("f", [a, b], [_BUILDERS[name](a, b)])
    va, vb = hy.make_vars("va", "vb")
    (compiled,) = casadi_to_heyoka(f, [[va], [vb]])
    cf = hy.cfunc([hy.expression(e) if isinstance(e, float) else e for e in compiled], [va, vb])
    pairs = [(0.0, 1.0), (1.0, 1.0), (2.0, -3.0), (-1.0, 0.0), (0.0, 0.0), (-2.5, -2.5), (3.0, 0.5), (0.5, -1.0),
             (-0.5, 0.0), (-1.0, 1.0)]
    # one operand a number, the other a variable: the simplifications of the translation (x + 0, 0 * x, ...)
    mixed = [hy.cfunc([hy.expression(e) if isinstance(e, float) else e for e in casadi_to_heyoka(f, args)[0]],
                      [va, vb]) for args in ([[va], [y]] for y in (0.0, 1.0, -1.0))]
    for x, y in pairs:
        want = float(f(x, y))
        (folded,) = casadi_to_heyoka(f, [[x], [y]])[0]
        assert isinstance(folded, float)
        assert folded == want or (np.isnan(folded) and np.isnan(want)), (name, x, y)
        got = float(cf(np.array([x, y]))[0])
        assert got == want or (np.isnan(got) and np.isnan(want)), (name, x, y)
        if y in (0.0, 1.0, -1.0):
            got = float(mixed[(0.0, 1.0, -1.0).index(y)](np.array([x, 0.0]))[0])
            assert got == want or (np.isnan(got) and np.isnan(want)), (name, x, y, "mixed")


def test_a_structural_zero_is_zero():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [ca.vertcat(x, ca.SX(1, 1), 2 * x)])
    assert not f.sparsity_out(0).is_dense()
    out = casadi_to_heyoka(f, [[hy.make_vars("a")]])[0]
    assert out[1] == 0.0 and isinstance(out[1], float)


def test_the_engine_runs_the_default_engines_model_by_default():
    import inspect

    from billiard_unfolding.hybrid.taylor import simulate_heyoka

    mine, theirs = inspect.signature(simulate_heyoka).parameters, inspect.signature(simulate_hybrid).parameters
    for name in ("rest_velocity", "rest_time", "max_events"):
        assert mine[name].default == theirs[name].default


def test_a_force_that_overflows_is_refused_at_its_first_time():
    # the reference is finite, the force 10 (y - qhat) is not from t = 17 on (10 * 1e306 * 18 > 1.8e308)
    ref = UnfoldedReference(TAB, lambda t: [1e306 * (1 + t), 0.75], lambda t: [1e306, 0.0], lambda t: [0.0, 0.0])
    sc = TWO.replace(reference=ref, gains=Gains((1, 1, 1, 1), (1, 10, 1, 1)), horizon=20.0, points=21)
    with pytest.raises(ValueError, match=r"force \(from the reference\) is not finite at t = 17 "):
        simulate(sc, method="heyoka")


def test_translation_refuses_what_heyoka_cannot_express():
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="OP_FLOOR"):
        casadi_to_heyoka(ca.Function("f", [x], [ca.floor(x) + x]), [[hy.make_vars("a")]])
    with pytest.raises(ValueError, match="one entry per input"):
        casadi_to_heyoka(ca.Function("f", [x], [x]), [])
    with pytest.raises(ValueError, match="has 1 entries, got 2"):
        casadi_to_heyoka(ca.Function("f", [x], [x]), [[1.0, 2.0]])
    with pytest.raises(ValueError, match="SX Function"):
        casadi_to_heyoka(ca.Function("f", [ca.MX.sym("y")], [ca.MX.sym("y") * 0]), [[1.0]])


# ----------------------------------------------------------------------------- closed loop
def test_paper_example_agrees_with_the_closed_form_to_1e_11(paper):
    ex = simulate(paper, method="exact")
    hk = simulate(paper, method="heyoka")
    assert hk.method == "heyoka" and len(ex.impacts) > 40
    assert np.max(np.abs(hk.q_inf - ex.q_inf)) <= 1e-11
    assert np.max(np.abs(hk.dq_inf - ex.dq_inf)) <= 1e-11
    assert np.max(np.abs(hk.qhat - ex.qhat)) <= 1e-11
    np.testing.assert_allclose(hk.q, ex.q, atol=1e-11)
    # u in P flips with the copy at an impact: at t = 50, an impact of the reference on the grid,
    # the force is ~1e-9 and either side of the impact is within 2 |u|
    np.testing.assert_allclose(hk.u, ex.u, atol=3e-9)
    assert _same_impacts(hk, ex, 1e-9) <= 1e-9


def test_impacts_are_the_default_engines(paper):
    hk = simulate(paper, method="heyoka")
    cv = simulate(paper, method="hybrid")
    assert _same_impacts(hk, cv, 1e-7) <= 1e-7  # CVODES locates events to ~1e-7 s here
    for a, b in zip(hk.impacts, cv.impacts, strict=True):
        np.testing.assert_allclose(a.v_before, b.v_before, atol=1e-7)
        np.testing.assert_allclose(a.v_after, b.v_after, atol=1e-7)


def test_a_second_table_with_distinct_gains_agrees_with_the_closed_form():
    ex = simulate(TWO, method="exact")
    hk = simulate(TWO, method="heyoka")
    assert len(ex.impacts) == 57
    assert np.max(np.abs(hk.q_inf - ex.q_inf)) <= 1e-11
    assert _same_impacts(hk, ex, 1e-9) <= 1e-9


def _before(result, horizon):
    """The impacts of a run before the last microsecond of its horizon (one on T may be on either side)."""
    return [(i.time, i.edge) for i in result.impacts if i.time < horizon - 1e-6]


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_any_elastic_box_run_agrees_with_the_closed_form(seed):
    """Random tables, gains, references, copies and observer starts: the engine is the closed form
    to 1e-10 in P_inf, with the same impacts (one compiled model serves them all: they are parameters)."""
    rng = np.random.default_rng(seed)
    table = Table(*rng.uniform(0.5, 3.0, 2))
    ref = FreeBallReference(table, rng.uniform(0, 1, 2) * table.lengths, rng.uniform(-1.5, 1.5, 2))
    sc = Scenario(table, ref, Gains(tuple(rng.uniform(0.5, 3, 4)), tuple(rng.uniform(0.5, 3, 4))),
                  q0=rng.uniform(0, 1, 2) * table.lengths, dq0=rng.uniform(-2, 2, 2),
                  copy0=tuple(rng.integers(-2, 3, 2)), qhat0=rng.normal(size=2), vhat0=rng.normal(size=2),
                  horizon=30.0, points=301)
    ex = simulate(sc, method="exact")
    hk = simulate(sc, method="heyoka")
    assert np.max(np.abs(hk.q_inf - ex.q_inf)) <= 1e-10
    a, b = _before(hk, sc.horizon), _before(ex, sc.horizon)
    assert len(a) == len(b)
    assert sorted(e for _, e in a) == sorted(e for _, e in b)
    assert np.max(np.abs(np.sort([t for t, _ in a]) - np.sort([t for t, _ in b])), initial=0.0) <= 1e-9


def test_restitution_below_one_agrees_with_the_default_engine():
    sc = TWO.replace(restitution=0.8)
    hk = simulate(sc, method="heyoka")
    cv = simulate(sc, method="hybrid")
    assert len(hk.impacts) > 20
    np.testing.assert_allclose(hk.q_inf, cv.q_inf, atol=1e-7)
    np.testing.assert_allclose(hk.dq, cv.dq, atol=1e-7)
    assert _same_impacts(hk, cv, 1e-6) <= 1e-6
    # e < 1: the rebound is e times the speed into the edge
    for imp in hk.impacts:
        j = 0 if imp.edge in "LR" else 1
        assert imp.v_after[j] == pytest.approx(-0.8 * imp.v_before[j], rel=1e-9)


@pytest.mark.parametrize("compensation", ["known", "learned"])
def test_compensated_controller_agrees_with_the_default_engine(compensation):
    # the compensation's states and jump come with the model: the same run on both engines
    # (to the default engine's event location: its jump of the observer is not replayed)
    sc = TWO.replace(restitution=0.9, compensation=compensation)
    hk = simulate(sc, method="heyoka")
    cv = simulate(sc, method="hybrid")
    assert len(hk.impacts) > 20
    np.testing.assert_allclose(hk.q_inf, cv.q_inf, atol=2e-6)
    np.testing.assert_allclose(hk.vhat, cv.vhat, atol=2e-6)
    assert _same_impacts(hk, cv, 1e-6) <= 1e-6
    np.testing.assert_allclose(hk.info["restitution_estimate"], cv.info["restitution_estimate"], atol=1e-6)


def test_a_reference_that_is_not_a_free_ball_agrees_with_the_default_engine():
    wave = UnfoldedReference.from_position(TAB, lambda t: [1.0 + 0.7 * t + 0.3 * ca.sin(t), 0.75 - 0.9 * ca.cos(t)])
    sc = TWO.replace(reference=wave, horizon=30.0, points=301)
    hk = simulate(sc, method="heyoka")
    cv = simulate(sc, method="hybrid")
    assert len(hk.impacts) > 10
    np.testing.assert_allclose(hk.q_inf, cv.q_inf, atol=1e-8)
    assert _same_impacts(hk, cv, 1e-7) <= 1e-7


def test_on_its_reference_the_ball_hits_the_corner_as_the_free_ball_does():
    # reference and ball from (1.5, 0.5) with velocity (1.5, 0.5) on 3 x 1: the corner (3, 1) at t = 1,
    # back to (0, 0) at t = 3; the observer starts exact, so u = 0 and the ball is the free ball
    table = Table(3.0, 1.0)
    ref = FreeBallReference(table, [1.5, 0.5], [1.5, 0.5])
    sc = Scenario(table, ref, Gains(), q0=[1.5, 0.5], dq0=[1.5, 0.5], qhat0=[1.5, 0.5], vhat0=[1.5, 0.5],
                  horizon=5.0, points=51)
    r = simulate(sc, method="heyoka")
    want = [(t, w) for t, w in ref.impacts(5.0) if t < 5.0 - 1e-9]  # (those at T = 5 are past the run)
    assert sorted((round(i.time, 9), i.edge) for i in r.impacts) == sorted((round(t, 9), w) for t, w in want)
    assert {w for t, w in want if abs(t - 1.0) < 1e-12} == {"R", "T"}
    np.testing.assert_allclose(r.q_inf, ref.y_inf(r.t), atol=1e-12)
    np.testing.assert_allclose(r.q, ref.y(r.t), atol=1e-12)


def _plant(force, e, q0, dq0, t):
    """The plant alone under an open-loop force, integrated by the engine (the model of simulate_plant)."""
    model = HybridModel(force, None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(model)
    p = _plant_params(Table(3.0, 1.0), e)
    xs, log = engine.integrate(_state(Table(3.0, 1.0), q0, dq0), p, t)
    return _result(Table(3.0, 1.0), model, None, t, xs, p, log, "heyoka", u=engine.force(t, xs, p)), engine


def test_pushed_ball_comes_to_rest_at_the_zeno_time():
    # force -1 towards B from rest at height 0.5, e = 0.5: impacts at 3 - 2 * 0.5^(n-1) (n >= 1), the
    # Zeno limit t = 3, then resting contact on B (the model's rest_time rule ends the sequence)
    t = np.linspace(0.0, 4.0, 41)
    r, engine = _plant(lambda tt: [0.0, -1.0], 0.5, [1.0, 0.5], [0.0, 0.0], t)
    # integrated: q and dq2; dq1 (no force along axis 1) and the observer (none in the plant) are held
    assert engine.continuous.tolist() == [0, 1, 3]
    times = [i.time for i in r.impacts]
    assert all(i.edge == "B" for i in r.impacts)
    np.testing.assert_allclose(times[:6], [1.0, 2.0, 2.5, 2.75, 2.875, 2.9375], atol=1e-12)
    # the velocities at the event, which triggers EDGE_EPS L past the face (~1e-9 s after the impact)
    np.testing.assert_allclose([i.v_after[1] for i in r.impacts[:3]], [0.5, 0.25, 0.125], rtol=1e-7)
    assert 3.0 - 5e-2 <= times[-1] <= 3.0
    late = r.t >= 3.0
    assert np.all(r.contact[late, 1] == -1) and np.all(r.contact[:, 0] == 0)
    assert np.all(r.contact[r.t < 2.9, 1] == 0)
    np.testing.assert_allclose(r.q[late, 1], 0.0, atol=1e-15)
    np.testing.assert_allclose(r.dq[late, 1], 0.0, atol=1e-15)


def test_a_resting_ball_is_released_when_the_force_turns():
    # u2 = t - 2 pushes the ball onto B until t = 2 and pulls it up after: it comes to rest on B (its
    # Zeno sequence ends before t = 2), is released at t = 2 and then rises as q2 = (t - 2)^3 / 6
    t = np.linspace(0.0, 3.0, 31)
    r, _ = _plant(lambda tt: [0.0, tt - 2.0], 0.5, [1.0, 0.08], [0.0, 0.0], t)
    assert len(r.impacts) >= 3 and all(i.edge == "B" for i in r.impacts)
    resting = (r.t > 1.5) & (r.t < 2.0)
    assert np.all(r.contact[resting, 1] == -1)
    np.testing.assert_allclose(r.q[resting, 1], 0.0, atol=1e-15)
    free = r.t > 2.0
    assert np.all(r.contact[free, 1] == 0)
    np.testing.assert_allclose(r.q[free, 1], (r.t[free] - 2.0) ** 3 / 6, atol=1e-12)


def test_a_ball_grazing_along_an_edge_has_no_impact_on_it():
    # along B at q2 = 0 with dq2 = 0 and no force: the impacts are R (t = 2) and L (t = 5) only
    t = np.linspace(0.0, 6.0, 61)
    r, _ = _plant(lambda tt: [0.0, 0.0], 1.0, [1.0, 0.0], [1.0, 0.0], t)
    assert [(round(i.time, 12), i.edge) for i in r.impacts] == [(2.0, "R"), (5.0, "L")]
    np.testing.assert_allclose(r.q[:, 1], 0.0, atol=0.0)
    np.testing.assert_allclose(r.q[:, 0], np.where(t <= 2, 1 + t, np.where(t <= 5, 5 - t, t - 5)), atol=1e-12)


@pytest.mark.parametrize("seed", [0, 5, 9])
def test_pushed_balls_come_to_rest_in_a_corner_as_with_cvodes(seed):
    """A constant force on a random table with random e: Zeno sequences on both axes, ending at rest
    on two faces (a corner); the impacts and the final contacts are the CVODES engine's."""
    from billiard_unfolding import simulate_plant

    rng = np.random.default_rng(seed)
    table = Table(*rng.uniform(0.5, 3.0, 2))
    e, g = rng.uniform(0.2, 1.0), rng.uniform(-2, 2, 2)
    q0, dq0 = rng.uniform(0.0, 1.0, 2) * table.lengths, rng.uniform(-3, 3, 2)
    t = np.linspace(0, 20, 201)
    model = HybridModel(lambda tt: [g[0], g[1]], None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(model)
    p = _plant_params(table, e)
    xs, log = engine.integrate(_state(table, q0, dq0), p, t)
    r = _result(table, model, None, t, xs, p, log, "heyoka", u=engine.force(t, xs, p))
    c = simulate_plant(table, q0, dq0, t, force=lambda tt: [g[0], g[1]], restitution=e)
    assert np.all(r.contact[-1] != 0) and r.contact[-1].tolist() == c.contact[-1].tolist()
    assert _same_impacts(r, c, 1e-6) <= 1e-6
    np.testing.assert_allclose(r.q, c.q, atol=1e-8)
    assert r.info["max_outside"] == 0.0


def _impacts_one_by_one(table, log):
    """The contact model's rule for the impacts of a log, event by event and axis by axis in plain
    Python, with the checked constructor of the records: what the array builder must give."""
    n, L, names = table.dim, table.lengths, table.edge_names
    out = []
    for t, pre, post in log:
        for j in range(n):
            s_pre, s_post, k_pre, k_post = pre[5 * n + j], post[5 * n + j], pre[6 * n + j], post[6 * n + j]
            if s_pre != s_post or (k_pre == 0 and k_post != 0):
                side = 1 if post[j] >= 0.5 * L[j] else 0
                overshoot = pre[j] - L[j] if side else -pre[j]
                v = pre[n + j]
                when = max(0.0, t - overshoot / abs(v)) if v != 0 else t
                out.append(Impact(when, names[2 * j + side], pre[n : 2 * n], post[n : 2 * n]))
    return tuple(sorted(out, key=lambda i: i.time))  # (stable: a corner's axes stay in order)


def _random_log(rng, table, m):
    """m events of the contact model's state layout: the ball at, near or past the faces, copy signs
    that flip or not, contact flags that start, end or stay, velocities of any sign (0 included)."""
    n, L = table.dim, table.lengths
    X = state_layout(n)
    t = np.sort(rng.uniform(0, 50, m))
    log = []
    for i in range(m):
        pre = rng.normal(size=X.size)
        where = rng.choice(["in", "at0", "atL", "past0", "pastL"], size=n)
        q = rng.uniform(0, 1, n) * L
        pre[X["q"]] = np.select([where == "at0", where == "atL", where == "past0", where == "pastL"],
                                [0.0, L, -rng.uniform(0, 1e-8, n) * L, L * (1 + rng.uniform(0, 1e-8, n))], q)
        pre[X["dq"]] = rng.normal(size=n) * rng.choice([0.0, 1e-9, 1.0], n)
        pre[X["s"]] = rng.choice([-1.0, 1.0], n)
        pre[X["k"]] = rng.choice([-1.0, 0.0, 0.0, 1.0], n)
        post = pre.copy()
        post[X["s"]] = np.where(rng.random(n) < 0.5, -pre[X["s"]], pre[X["s"]])
        post[X["k"]] = rng.choice([-1.0, 0.0, 0.0, 1.0], n)
        post[X["q"]] = np.clip(pre[X["q"]], 0, L)
        post[X["dq"]] = -pre[X["dq"]]
        log.append((float(t[i] if rng.random() < 0.9 else t[i - 1] if i else t[i]), pre, post))
    return log


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 40), st.sampled_from([1, 2, 3]))
def test_impacts_from_arrays_are_the_rule_event_by_event(seed, m, n):
    """The array builder (one pass over the log's arrays, records without their conversions) gives
    the records of the per-event rule: the same times to the bit, faces, velocities and order."""
    from billiard_unfolding import Box

    rng = np.random.default_rng(seed)
    table = Box(*rng.uniform(0.5, 3.0, n)) if n != 2 else Table(*rng.uniform(0.5, 3.0, 2))
    log = _random_log(rng, table, m)
    want = _impacts_one_by_one(table, log)
    got = _impacts_from_log(table, log)
    assert got == want
    assert impacts_of_log(table, EventLog.of(log, state_layout(n).size)) == want
    for a in got:
        assert type(a.time) is float and all(type(v) is float for v in a.v_before + a.v_after)


def test_impacts_of_runs_are_the_rule_event_by_event(paper):
    """On the logs of real runs: the paper's example (impacts, corners of the reference) and a
    ball pushed into rest (impacts that start a rest)."""
    m = _model("controller", None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(m)
    x0 = _state(paper.table, paper.q0, paper.dq0, paper.qhat0, paper.vhat0, paper.copy0)
    _, log = engine.integrate(x0, _params(paper), paper.t)
    assert len(log) > 40
    assert impacts_of_log(paper.table, log) == _impacts_one_by_one(paper.table, log)
    r, _ = _plant(lambda tt: [0.0, -1.0], 0.5, [1.0, 0.5], [0.0, 0.0], np.linspace(0.0, 4.0, 41))
    assert r.contact[-1, 1] == -1
    assert impacts_of_log(Table(3.0, 1.0), []) == ()


def test_a_run_may_use_exactly_max_events():
    m = _model("controller", None, 1e-6, 5e-2, 2)
    x0 = _state(TWO.table, TWO.q0, TWO.dq0, TWO.qhat0, TWO.vhat0, TWO.copy0)
    _, log = HeyokaEngine(m).integrate(x0, _params(TWO), TWO.t)
    assert len(simulate(TWO, method="heyoka", max_events=len(log)).impacts) == 57
    with pytest.raises(RuntimeError, match=f"max_events = {len(log) - 1}"):
        simulate(TWO, method="heyoka", max_events=len(log) - 1)


def test_an_event_that_only_starts_a_rest_is_an_impact():
    """A graze pushed onto a face starts resting contact without flipping the copy: still an impact
    (the rule of the contact model's own log reader), on the face the ball is at."""
    X = STATE_LAYOUT
    pre = X.pack(q=[1.0, 0.0], dq=[0.5, 0.0], qh=0, vh=0, c=0, s=1, k=0, b0=-1e-9, bL=[3.0, 1.0])
    post = X.pack(q=[1.0, 0.0], dq=[0.5, 0.0], qh=0, vh=0, c=0, s=1, k=[0, -1], b0=-1e-9, bL=[3.0, 1.0])
    log = [(2.0, pre, post)]
    want = _impacts_from_log(Table(3.0, 1.0), log)
    assert [(i.time, i.edge) for i in want] == [(2.0, "B")]
    assert impacts_of_log(Table(3.0, 1.0), log) == want


def test_bad_input_is_refused_by_name(paper):
    with pytest.raises(ValueError, match="not a box"):
        simulate(Scenario(make_shape("equilateral", 1.0), FreeBallReference(make_shape("equilateral", 1.0),
                                                                          [0.4, 0.2], [1.0, 0.3])),
                 method="heyoka")
    with pytest.raises(ValueError, match="max_events"):
        simulate(paper, method="heyoka", max_events=0)
    with pytest.raises(ValueError, match="tol"):
        simulate(paper, method="heyoka", tol=-1.0)
    with pytest.raises(RuntimeError, match="max_events = 5"):
        simulate(paper, method="heyoka", max_events=5)


def test_no_indicator_is_negative_after_a_transition(rng):
    """What the engine relies on at a corner: the transition leaves every indicator positive (no second
    transition is due), on states at and past every edge, in every contact mode."""
    m = _model("controller", None, 1e-6, 5e-2, 2)
    zero = ca.Function("zero", [m.dae["t"], m.dae["x"], m.dae["p"]], [m.dae["zero"]])
    for index, t, x, p in _random_states(rng, 300):
        post = np.array(m.transition(index=index, t=t, x=x, p=p)["post_x"]).ravel()
        assert np.all(np.array(zero(t, post, p)).ravel() > 0)



def test_the_command_line_runs_the_engine(tmp_path):
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    out = tmp_path / "run.csv"
    res = CliRunner().invoke(main, ["simulate", "--method", "heyoka", "--restitution", "0.9", "--horizon", "10",
                                    "--points", "101", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "heyoka" in res.output
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    from billiard_unfolding import paper_example

    ref = simulate(paper_example(restitution=0.9, horizon=10.0, points=101), method="hybrid")
    np.testing.assert_allclose(data[:, 5:7], ref.q_inf, atol=1e-7)  # qinf1, qinf2


def test_a_box_in_three_dimensions_agrees_with_the_closed_form():
    from billiard_unfolding import shape_example

    sc = shape_example("box", horizon=30.0, points=301)
    assert sc.dim == 3
    ex = simulate(sc, method="exact")
    hk = simulate(sc, method="heyoka")
    assert len(ex.impacts) > 20
    assert np.max(np.abs(hk.q_inf - ex.q_inf)) <= 1e-11
    assert _same_impacts(hk, ex, 1e-9) <= 1e-9


# ----------------------------------------------------------------------------- the event functions
@pytest.fixture(scope="module")
def engines():
    """One model's engine with its event functions compiled (generated C) and one with CasADi's own."""
    m = _model("controller", None, 1e-6, 5e-2, 2)
    compiled = HeyokaEngine(m)
    if not compiled.native:
        pytest.skip("no C compiler: the event functions run as CasADi's own only")
    return m, compiled, HeyokaEngine(m, native=False)


def _event_outputs(engine, index, t, x, p):
    """The engine's event and write functions on one state, through their buffers (as in a run)."""
    from billiard_unfolding.hybrid.taylor import _Buffered

    xc, xd = x[engine.continuous].copy(), x[engine.discrete].copy()
    row, sw = np.zeros(2 + 2 * x.size), np.zeros(1)
    ev = _Buffered(engine._fns["event"], {"index": np.array([index]), "t": np.array([t]), "xc": xc, "xd": xd,
                                          "p": p.copy()}, {"row": row, "switch": sw})
    ev.eval()
    wc, wd = np.zeros_like(xc), np.zeros_like(xd)
    wr = _Buffered(engine._fns["write"], {"row": row}, {"xc": wc, "xd": wd})
    wr.eval()
    return row, sw[0], wc, wd


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_event_functions_are_the_models_transition(engines, seed):
    """On states at and past every edge, in every contact mode: the event's row is (t, index, x, the
    model's transition of x), its switch says whether a contact flag changed, and the write puts the
    row's post state back into heyoka's state and held entries; the generated C and CasADi's own
    evaluation agree to the bit."""
    m, compiled, own = engines
    X = m.state
    for index, t, x, p in _random_states(np.random.default_rng(seed), 20):
        want = np.array(m.transition(index=index, t=t, x=x, p=p)["post_x"]).ravel()
        outs = [_event_outputs(e, index, t, x, p) for e in (compiled, own)]
        for row, sw, wc, wd in outs:
            np.testing.assert_array_equal(row[:2], [t, index])
            np.testing.assert_array_equal(row[2 : 2 + X.size], x)
            np.testing.assert_array_equal(row[2 + X.size :], want)
            assert sw == float(np.any(want[X["k"]] != x[X["k"]]))
            np.testing.assert_array_equal(wc, want[compiled.continuous])
            np.testing.assert_array_equal(wd, want[compiled.discrete])
        for a, b in zip(outs[0], outs[1], strict=True):
            np.testing.assert_array_equal(a, b)


def test_the_event_functions_place_every_state_entry():
    """The plant's model holds some entries of q, dq (no force along axis 1): the event function
    reassembles x from heyoka's state and held entries by index, whatever the split."""
    model = HybridModel(lambda tt: [0.0, -1.0], None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(model)
    assert engine.continuous.tolist() == [0, 1, 3]
    x = np.arange(model.state.size, dtype=float) + 0.5
    fns = event_functions(model, engine.continuous, engine.discrete)
    row, _ = fns["event"](index=-1, t=0.25, xc=x[engine.continuous], xd=x[engine.discrete],
                          p=_plant_params(Table(3.0, 1.0), 1.0)).values()
    np.testing.assert_array_equal(np.array(row).ravel()[2 : 2 + x.size], x)


@pytest.mark.parametrize("case", ["paper", "restitution", "rest"])
def test_a_run_is_the_same_with_the_event_functions_compiled_or_not(engines, paper, case):
    """States and event logs to the bit: the generated C is the same arithmetic as CasADi's own."""
    _, compiled, own = engines
    if case == "rest":
        model = HybridModel(lambda tt: [0.0, tt - 2.0], None, 1e-6, 5e-2, 2)
        a, b = HeyokaEngine(model), HeyokaEngine(model, native=False)
        args = (_state(Table(3.0, 1.0), [1.0, 0.08], [0.0, 0.0]), _plant_params(Table(3.0, 1.0), 0.5),
                np.linspace(0.0, 3.0, 31))
    else:
        sc = paper if case == "paper" else TWO.replace(restitution=0.8)
        a, b = compiled, own
        args = (_state(sc.table, sc.q0, sc.dq0, sc.qhat0, sc.vhat0, sc.copy0), _params(sc), sc.t)
    xa, la = a.integrate(*args)
    xb, lb = b.integrate(*args)
    assert len(la) >= 5 and (case != "rest" or np.any(la.post[:, 12:14] != la.pre[:, 12:14]))  # (rests start)
    np.testing.assert_array_equal(xa, xb)
    for u, v in ((la.t, lb.t), (la.pre, lb.pre), (la.post, lb.post)):
        np.testing.assert_array_equal(u, v)


def test_the_log_grows_past_its_first_room(monkeypatch):
    """A run with more events than the log's first room (four-fold growth, several times) is the run
    with room for all of them from the start; max_events still counts every event."""
    from billiard_unfolding.hybrid import taylor

    m = _model("controller", None, 1e-6, 5e-2, 2)
    x0, p = _state(TWO.table, TWO.q0, TWO.dq0, TWO.qhat0, TWO.vhat0, TWO.copy0), _params(TWO)
    xs, log = HeyokaEngine(m).integrate(x0, p, TWO.t)
    monkeypatch.setattr(taylor, "FIRST_CAP", 2)
    engine = HeyokaEngine(m)
    xs2, log2 = engine.integrate(x0, p, TWO.t)
    assert len(log2) == len(log) == 57 and engine._cap >= 57
    np.testing.assert_array_equal(xs2, xs)
    np.testing.assert_array_equal(log2.post, log.post)
    with pytest.raises(RuntimeError, match="max_events = 56"):
        engine.integrate(x0, p, TWO.t, max_events=56)
    assert len(engine.integrate(x0, p, TWO.t, max_events=57)[1]) == 57


def test_the_force_on_a_grid_is_the_models_at_each_point(rng):
    m = _model("controller", None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(m)
    t = np.linspace(0.0, 9.0, 7)
    cases = _random_states(rng, len(t))
    xs, p = np.array([x for _, _, x, _ in cases]), cases[0][3]
    want = np.array([np.array(m.force_fn(tk, x, p)).ravel() for tk, x in zip(t, xs, strict=True)])
    np.testing.assert_allclose(engine.force(t, xs, p), want, rtol=1e-13, atol=1e-15)
    # one state for every time is that state on every row
    np.testing.assert_array_equal(engine.force(t, xs[2], p), engine.force(t, np.tile(xs[2], (len(t), 1)), p))


def test_a_result_neither_copies_the_runs_arrays_nor_freezes_the_callers_grid():
    t = np.linspace(0.0, 4.0, 41)
    r, _ = _plant(lambda tt: [0.0, 0.0], 1.0, [1.0, 0.5], [1.0, 0.0], t)  # (the grid given to _result as it is)
    assert t.flags.writeable and not r.t.flags.writeable
    np.testing.assert_array_equal(r.t, t)
    t[:] = 0.0  # (the result holds its own grid)
    assert r.t[-1] == 4.0
    hk = simulate(TWO, method="heyoka")
    assert hk.t is TWO.t  # (read-only already: shared)
    assert not hk.qhat.flags.writeable and not hk.q.flags.writeable


def test_without_a_c_compiler_the_event_functions_run_as_casadis_own(monkeypatch, tmp_path):
    from billiard_unfolding.fmu.build import BuildError
    from billiard_unfolding.hybrid import taylor

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path))  # (an empty cache: a build is needed)
    monkeypatch.setattr(taylor, "_natives", {})
    m = _model("controller", None, 1e-6, 5e-2, 2)
    engine = HeyokaEngine(m)
    assert engine.native is False
    x0 = _state(TWO.table, TWO.q0, TWO.dq0, TWO.qhat0, TWO.vhat0, TWO.copy0)
    assert len(engine.integrate(x0, _params(TWO), TWO.t)[1]) == 57
    with pytest.raises(BuildError, match="no C compiler"):
        HeyokaEngine(m, native=True)
    with pytest.raises(ValueError, match="native must be None, True or False"):
        HeyokaEngine(m, native="yes")


def test_a_result_says_how_its_event_functions_ran(engines):
    r = simulate(TWO, method="heyoka")
    assert r.info["engine"] == "heyoka" and r.info["native"] is True


def _free_ball_1d(q0, v, t):
    """A box of one side 2 and no force, integrated by the engine: only q moves."""
    from billiard_unfolding import Box

    box = Box(2.0)
    engine = HeyokaEngine(HybridModel(lambda tt: [0.0], None, 1e-6, 5e-2, 1))
    xs, log = engine.integrate(_state(box, [q0], [v]), _plant_params(box, 1.0), t)
    return box, engine, xs, log


def test_a_free_ball_in_one_dimension_integrates_its_position_alone():
    # one continuous component, q (heyoka's make_vars of one name is not a list); closed form: 0.5 + t
    # folded into [0, 2], events at 1.5 and 3.5 plus 2e-9 s (the indicators trigger EDGE_EPS L past the faces)
    t = np.linspace(0.0, 5.0, 11)
    _, engine, xs, log = _free_ball_1d(0.5, 1.0, t)
    assert engine.continuous.tolist() == [0]
    s = np.mod(0.5 + t, 4.0)
    np.testing.assert_allclose(xs[:, 0], np.where(s <= 2.0, s, 4.0 - s), rtol=0, atol=1e-12)
    assert [e[0] for e in log] == pytest.approx([1.5 + 2e-9, 3.5 + 2e-9], abs=1e-15)


@pytest.mark.parametrize(("q0", "v", "edge"), [(0.0, -1.0, "x1=0"), (2.0, 0.7, "x1=L1"), (0.0, -0.3, "x1=0")])
def test_a_start_on_a_face_moving_into_it_is_an_impact_at_t_0(q0, v, edge):
    # the event fires EDGE_EPS L past the face; the impact is moved back to the crossing, the start, and
    # never before it (from x1 = L1 at 0.7 the event's time less the overshoot's is -4e-25: clipped to 0)
    box, _, _, log = _free_ball_1d(q0, v, np.linspace(0.0, 5.0, 11))
    first = impacts_of_log(box, log)[0]
    assert (first.time, first.edge) == (0.0, edge)
