"""The sampled-data controllers, the copy estimator and the zero-order-hold plant."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example, simulate_exact
from billiard_unfolding import sampled as S
from billiard_unfolding.cosim import cosimulate
from billiard_unfolding.sampled import (
    closed_loop_matrix,
    controller_step_function,
    max_stable_period,
    observer_step_matrices,
    zoh_impact_function,
    zoh_segment_function,
)
from billiard_unfolding.studies import SweepSpec, run_batch, run_scenario, simulate_sampled, simulate_sampled_batch
from billiard_unfolding.studies.robustness import (
    copy_index_error,
    pick_kappa,
    replay_estimator,
    robustness_summary,
    wrong_pick_bound,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm


def random_scenario(rng, horizon=40.0):
    """A table, gains, reference and initial state of a user's own (copy (0, 0))."""
    L = rng.uniform(1.0, 3.0, 2)
    tab = Table(*L)
    obs = tuple(rng.uniform(0.8, 2.5, 4))
    ctl = tuple(rng.uniform(0.8, 2.5, 4))
    ref = FreeBallReference(tab, rng.uniform(0.1, 0.9) * L, rng.uniform(-0.8, 0.8, 2))
    return Scenario(tab, ref, Gains(obs, ctl), q0=rng.uniform(0.05, 0.95, 2) * L, dq0=rng.uniform(-1, 1, 2),
                    copy0=(0, 0), horizon=horizon, points=int(horizon / 0.1) + 1)


# ------------------------------------------------------------------ co-simulation converges
@pytest.mark.parametrize("fmi", [2, 3])
def test_cosim_converges_to_the_continuous_loop_precision(fmu_dir, fmi, rng):
    """h = 0.01, plant FMU + controller FMU: no O(h) offset (the observer is discretised for the ZOH)."""
    cases = [paper_example(horizon=60.0, points=601)] + [random_scenario(rng, 60.0) for _ in range(2)]
    checked = 0
    for s in cases:
        ex = simulate_exact(s, impacts=False)
        r = cosimulate(s, step=0.01, fmi=fmi, plant="fmu", fmu_dir=fmu_dir)
        late = r.t >= 50.0
        if ex.tracking_error[late].max() < 1e-7:  # the continuous loop is at its precision
            checked += 1
            assert r.tracking_error[late].max() <= 1e-6, (s.table, r.tracking_error[late].max())
        assert np.all(np.abs(r.q_inf - ex.q_inf)[late] < 1e-5)
    assert checked >= 2  # the paper's example and at least one random case


def test_cosim_and_studies_run_the_same_code(fmu_dir, rng):
    for s in (paper_example(horizon=30.0, points=301), random_scenario(rng, 30.0)):
        for fmi in (2, 3):
            c = cosimulate(s, step=0.01, fmi=fmi, plant="fmu", fmu_dir=fmu_dir)
            r = simulate_sampled(s, h=0.01)
            idx = np.round(c.t / 0.01).astype(int)
            assert np.abs(c.q - r.q[idx]).max() < 1e-9
            assert np.abs(c.u - r.u[idx]).max() < 1e-9
            assert np.abs(c.q_inf - r.info["q_inf_controller"][idx]).max() < 1e-9
            assert [(round(i.time, 9), i.edge) for i in c.impacts] == [(round(i.time, 9), i.edge)
                                                                        for i in r.impacts]


@pytest.mark.parametrize("fmi", [2, 3])
def test_variable_step_size_rediscretises(fmu_dir, fmi):
    """An importer may change the step at any point: the FMU discretises the observer for
    each h it is given (its forces equal controller_step driven with those steps)."""
    from billiard_unfolding.cosim.loop import _Slave, fmu_parameters
    from billiard_unfolding.sampled import (
        controller_step_function,
        initial_state,
        observer_coefficients_function,
        parameters,
    )

    s = paper_example()
    steps = np.tile([0.01, 0.03, 0.007, 0.05], 40)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    q = s.table.fold(s.reference.y_inf(t) + 0.3 * np.sin(t)[:, None])  # a smooth path in P
    ctrl, _ = fmu_parameters(s)
    fmu = _Slave(fmu_dir / f"fmi{fmi}" / "UnfoldingController.fmu", {**ctrl, "q1": q[0, 0], "q2": q[0, 1]}, "vs")
    vr = [fmu.vr[n] for n in ("q1", "q2")]
    out = [fmu.vr[n] for n in ("u1", "u2")]
    f, obs = controller_step_function("unfolding"), observer_coefficients_function()
    x, p = initial_state(s), parameters(s)
    try:
        for k, h in enumerate(steps):
            fmu.set_reals(vr, q[k])
            u_fmu = fmu.get_reals(out)
            u, x, _ = f(q[k], x, t[k], p, np.zeros(6), obs(p, h))
            assert np.allclose(u_fmu, np.array(u).ravel(), rtol=0, atol=1e-12), k
            fmu.step(t[k], h)
    finally:
        fmu.close()


# -------------------------------------------------------------- the sampled error dynamics
def test_observer_matrices_against_independent_formulas():
    for l1, l2, h in ((1.0, 1.0, 0.1), (3.0, 1.0, 0.05), (2.0, 1.0, 0.2), (0.5, 4.0, 0.01)):
        Phi, Gam = (np.reshape(m, (2, 2)) for m in observer_step_matrices(l1, l2, h))
        z = np.exp(np.roots([1.0, l1, l2]).astype(complex) * h)
        assert np.allclose(np.sort_complex(np.linalg.eigvals(Phi)), np.sort_complex(z), atol=1e-12)
        # exact for the sampled double integrator: Phi + Gam[:, 0] (1, 0) = [[1, h], [0, 1]]
        assert np.allclose(Phi + np.outer(Gam[:, 0], [1, 0]), [[1, h], [0, 1]], atol=1e-12)
        assert np.allclose(Gam[:, 1], [h * h / 2, h], atol=1e-15)
        Ph, Gh = (np.reshape(m, (2, 2)) for m in observer_step_matrices(l1, l2, h, "hold"))
        M = np.zeros((4, 4))
        M[0, :3] = -l1, 1.0, l1
        M[1, 0], M[1, 2], M[1, 3] = -l2, l2, 1.0
        E = expm(M * h)
        assert np.allclose(Ph, E[:2, :2], atol=1e-12) and np.allclose(Gh, E[:2, 2:], atol=1e-12)


def _decay(scenario, h, t0, t1):
    r = simulate_sampled(scenario, h=h)
    e = r.tracking_error_inf
    i0, i1 = round(t0 / h), round(t1 / h)
    return (math.log(e[i1]) - math.log(e[i0])) / (i1 - i0)  # log of the per-period factor


def test_measured_decay_matches_the_sampled_eigenvalues():
    """Large table (no impacts): the tracking error decays at the spectral radius of the closed sampled loop."""
    tab = Table(200.0, 200.0)
    g = Gains((3.0, 2.0, 3.0, 2.0), (2.0, 0.5, 2.0, 0.5))
    s = Scenario(tab, FreeBallReference(tab, [100.0, 100.0], [0.2, 0.1]), g, q0=np.array([101.0, 99.5]),
                 dq0=np.array([0.0, 0.0]), horizon=40.0, points=401)
    for h in (0.05, 0.2):
        rho = max(max(abs(np.linalg.eigvals(closed_loop_matrix(*g.axis(j), h)))) for j in (0, 1))
        assert _decay(s, h, 20.0, 36.0) == pytest.approx(math.log(rho), rel=0.03)


def test_largest_stable_period_is_where_the_loop_turns_unstable():
    k1, k2 = 4.0, 1.0
    hmax = max_stable_period(k1, k2)
    assert hmax == pytest.approx(0.5)
    for h, stable in ((0.95 * hmax, True), (1.05 * hmax, False)):
        rho = max(abs(np.linalg.eigvals(closed_loop_matrix(1.0, 1.0, k1, k2, h))))
        assert (rho < 1.0) == stable
    tab = Table(1e4, 1e4)  # no impacts, |dq| h << L
    s = Scenario(tab, FreeBallReference(tab, [5000.0, 5000.0], [0.0, 0.0]),
                 Gains((1.0, 1.0, 1.0, 1.0), (k1, k2, k1, k2)), q0=np.array([5001.0, 5000.5]),
                 qhat0=np.array([5001.0, 5000.5]), horizon=60.0, points=61)
    below = simulate_sampled(s, h=0.95 * hmax)
    above = simulate_sampled(s, h=1.05 * hmax)
    assert below.tracking_error[-1] < 1e-3 * below.tracking_error[0]
    assert above.tracking_error[-1] > 10 * above.tracking_error[0]


# ------------------------------------------------------------------- batched sweeps
def test_batched_sweep_equals_one_scenario_at_a_time():
    spec = SweepSpec.from_dict({
        "sweep": {"seed": 11, "samples": 3},
        "base": {"h": 0.01, "horizon": 20.0, "points": 201},
        "grid": {"controller": ["unfolding", "mirror", "naive"], "noise_std": [0.0, 0.01], "saturation": [0.5],
                 "e": [1.0, 0.8]},
        "random": {"q1": [0.2, 2.8], "q2": [0.1, 0.9], "dq1": [-1.0, 1.0]},
    })
    rows = spec.scenarios()
    batched = run_batch(rows)
    single = [run_scenario(r) for r in rows]
    for col in ("final_error", "t_conv", "peak_u", "tail_median", "tail_p95"):
        a = batched[col].to_numpy(float)
        b = np.array([o[col] for o in single], float)
        assert np.array_equal(np.isnan(a), np.isnan(b))
        assert np.nanmax(np.abs(a - b)) <= 1e-12
    assert batched["impacts"].tolist() == [o["impacts"] for o in single]
    assert (batched["error"] == "").all()
    assert set(batched["method"]) == {"sampled"}


def test_free_flight_branch_is_the_full_segment_bit_for_bit(rng):
    """The generated segment skips the impact search when no edge is reachable: same bits."""
    from billiard_unfolding.sampled import zoh_impact_function, zoh_segment_function

    seg, full = zoh_segment_function(), zoh_impact_function()
    n_free = 0
    for _ in range(300):
        L = rng.uniform(0.5, 3.0, 2)
        x = np.r_[rng.uniform(0, 1, 2) * L, rng.uniform(-2, 2, 2)]
        args = (x, [0, 0], [0, 0], rng.uniform(-2, 2, 2), [*L, 0.9, 1e-6], rng.uniform(0.001, 0.3))
        a = [np.array(o) for o in seg(*args)]
        b = [np.array(o) for o in full(*args)]
        assert all(np.array_equal(p, q) for p, q in zip(a, b, strict=True))
        reach = np.abs(x[2:]) * args[5] + 0.5 * np.abs(args[3]) * args[5] ** 2
        n_free += bool(np.all((x[:2] - reach > 0) & (x[:2] + reach < L)))
    assert 50 < n_free < 250  # both branches were exercised


@pytest.mark.parametrize("fmi", [2, 3])
def test_controller_fmu_accepts_a_noisy_first_sample(fmu_dir, fmi):
    """Up to 5 noise_std outside P is a noisy sample, beyond it an error (initialization fails)."""
    from billiard_unfolding.cosim.loop import _Slave, fmu_parameters
    from fmpy.fmi1 import FMICallException

    ctrl, _ = fmu_parameters(paper_example(), noise_std=0.02)
    path = fmu_dir / f"fmi{fmi}" / "UnfoldingController.fmu"
    s = _Slave(path, {**ctrl, "q1": -0.05}, "noisy")
    s.close()
    with pytest.raises(FMICallException):
        _Slave(path, {**ctrl, "q1": -0.2}, "too far")
    ctrl0, _ = fmu_parameters(paper_example())  # without noise: P itself
    with pytest.raises(FMICallException):
        _Slave(path, {**ctrl0, "q1": -0.05}, "noise-free")


PAR = [3.0, 1.0, 1.0, 1e-6]     # L1, L2, e, v_rest


def _zoh(f, x, u, rem, k=(0, 0), c=(0, 0), par=PAR):
    out = f(x=x, k=list(k), c=list(c), u=u, par=par, rem=rem)
    return {n: np.array(v).ravel() for n, v in out.items()}


@pytest.mark.parametrize("f", [zoh_segment_function, zoh_impact_function])
def test_zoh_free_flight_is_ballistic(f):
    x, u, rem = [1.0, 0.5, 0.3, -0.1], [0.2, 0.05], 0.5
    o = _zoh(f(), x, u, rem)
    want_q = [x[j] + x[2 + j] * rem + 0.5 * u[j] * rem**2 for j in (0, 1)]
    want_v = [x[2 + j] + u[j] * rem for j in (0, 1)]
    assert np.allclose(o["x_next"], want_q + want_v, rtol=0, atol=1e-15)
    assert o["tau"][0] == rem and not o["hit"].any() and np.array_equal(o["c_next"], [0, 0])
    assert np.allclose(o["v_before"], want_v, atol=1e-15)


@pytest.mark.parametrize(("e", "a"), [(1.0, 0.25), (0.5, 0.25), (1.0, 0.0), (0.7, -0.02)])
def test_zoh_first_impact_by_hand(e, a):
    # axis 0 from q = 1 with v = 0.5 under a: 0.5 a t^2 + 0.5 t - 2 = 0 (edge R at L1 = 3)
    q, v = 1.0, 0.5
    t_hit = 2.0 / v if a == 0 else (-v + math.sqrt(v * v + 4 * 0.5 * a * 2.0)) / a
    o = _zoh(zoh_segment_function(), [q, 0.5, v, 0.0], [a, 0.0], 10.0, par=[3.0, 1.0, e, 1e-6])
    vb = v + a * t_hit
    assert o["tau"][0] == pytest.approx(t_hit, rel=1e-13)
    assert o["x_next"][0] == 3.0 and o["x_next"][2] == pytest.approx(-e * vb, rel=1e-12)
    assert o["v_before"][0] == pytest.approx(vb, rel=1e-12)
    assert o["hit"].tolist() == [1, 0, 0, 0] and o["c_next"].tolist() == [1, 0]
    assert o["x_next"][1] == 0.5 and o["x_next"][3] == 0.0


def test_zoh_impacts_on_the_near_edges_and_copies():
    # axis 1 moving down from 0.2 at speed 1: edge B at t = 0.2; from copy 0 into copy -1, from copy 1 into 2
    o = _zoh(zoh_segment_function(), [1.5, 0.2, 0.0, -1.0], [0.0, 0.0], 1.0)
    assert o["tau"][0] == pytest.approx(0.2, rel=1e-13) and o["hit"].tolist() == [0, 0, 0, 1]
    assert o["c_next"].tolist() == [0, -1]
    o = _zoh(zoh_segment_function(), [1.5, 0.2, 0.0, -1.0], [0.0, 0.0], 1.0, c=(0, 1))
    assert o["c_next"].tolist() == [0, 2]
    # a ball thrown up against gravity-like force that turns before the top edge: no impact
    o = _zoh(zoh_segment_function(), [1.5, 0.2, 0.0, 1.0], [0.0, -2.0], 1.0)
    assert not o["hit"].any() and o["x_next"][1] == pytest.approx(0.2 + 1.0 - 1.0, abs=1e-15)
    # the same force, thrown harder: 0.2 + 2 t - t^2 = 1 at t = (2 - sqrt(4 - 3.2)) / 2, edge T
    o = _zoh(zoh_segment_function(), [1.5, 0.2, 0.0, 2.0], [0.0, -2.0], 1.0)
    t_hit = (2.0 - math.sqrt(4.0 - 4 * 0.8)) / 2.0
    assert o["tau"][0] == pytest.approx(t_hit, rel=1e-12) and o["hit"].tolist() == [0, 1, 0, 0]


def test_zoh_pushed_slow_impact_comes_to_rest():
    # on L moving out at 1e-7, pushed out, e = 0.5: the rebound 5e-8 is below v_rest = 1e-6: resting contact
    o = _zoh(zoh_segment_function(), [0.0, 0.5, -1e-7, 0.0], [-1.0, 0.0], 1.0, par=[3.0, 1.0, 0.5, 1e-6])
    assert o["k_next"].tolist() == [-1, 0] and o["x_next"][0] == 0.0 and o["x_next"][2] == 0.0
    # resting and still pushed: stays, force cancelled; pulled away: released and moves
    o = _zoh(zoh_segment_function(), [0.0, 0.5, 0.0, 0.0], [-1.0, 0.0], 0.5, k=(-1, 0))
    assert o["k_next"].tolist() == [-1, 0] and o["x_next"][0] == 0.0 and o["tau"][0] == 0.5
    o = _zoh(zoh_segment_function(), [0.0, 0.5, 0.0, 0.0], [1.0, 0.0], 0.5, k=(-1, 0))
    assert o["k_next"].tolist() == [0, 0] and o["x_next"][0] == pytest.approx(0.125) and o["x_next"][2] == 0.5


def _spectral_radius(k1, k2, h):
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    return max(abs(np.linalg.eigvals(A - np.outer(B, [k2, k1]))))


@pytest.mark.parametrize(("k1", "k2"), [(1.0, 1.0), (4.0, 1.0), (0.5, 2.0), (3.0, 0.5), (1.0, 0.26)])
def test_max_stable_period_is_where_the_spectral_radius_reaches_one(k1, k2):
    h = max_stable_period(k1, k2)
    assert _spectral_radius(k1, k2, 0.999 * h) < 1.0 < _spectral_radius(k1, k2, 1.001 * h) + 1e-12
    assert _spectral_radius(k1, k2, 1.001 * h) > 1.0 - 1e-9


@pytest.mark.parametrize(("l1", "l2", "k1", "k2", "h"), [(2.0, 1.5, 1.5, 0.8, 0.1), (3.0, 1.0, 2.5, 1.2, 0.05)])
def test_closed_loop_matrix_eigenvalues(l1, l2, k1, k2, h):
    M = closed_loop_matrix(l1, l2, k1, k2, h)
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([0.5 * h * h, h])
    want = np.concatenate([np.linalg.eigvals(A - np.outer(B, [k2, k1])),
                           np.exp(np.roots([1.0, l1, l2]).astype(complex) * h)])
    assert np.allclose(np.sort_complex(np.linalg.eigvals(M)), np.sort_complex(want), atol=1e-10)


def test_unknown_controller_is_refused():
    with pytest.raises(ValueError, match=r"controller must be one of \['mirror', 'naive', 'unfolding'\]"):
        controller_step_function("pid")


def test_zoh_from_an_edge_moving_in_flies_the_whole_segment():
    # on L moving in, no force: the root t = 0 of the edge it leaves is not an impact time
    o = _zoh(zoh_segment_function(), [0.0, 0.5, 0.5, 0.0], [0.0, 0.0], 1.0)
    assert o["tau"][0] == 1.0 and not o["hit"].any()
    assert o["x_next"].tolist() == [0.5, 0.5, 0.5, 0.0]


def _scenarios():
    from billiard_unfolding import FreeBallReference, Scenario, Table, UnfoldedReference

    tab = Table(3.0, 1.0)
    free = Scenario(table=tab, reference=FreeBallReference(tab, [2.5, 0.5], [0.3, 0.2]), q0=[1.0, 0.4],
                    copy0=(2, 1), qhat0=[6.5, 1.2], vhat0=[0.1, -0.3])
    wavy = Scenario(table=tab, reference=UnfoldedReference(tab, lambda t: [1.0 + t, 0.5], lambda t: [1.0, 0.0],
                                                           lambda t: [0.0, 0.0]), q0=[1.0, 0.4])
    return free, wavy


def test_parameters_need_an_external_reference_unless_free():
    from billiard_unfolding.sampled import parameters

    free, wavy = _scenarios()
    with pytest.raises(ValueError, match="must be given as the external input"):
        parameters(wavy)
    p = parameters(wavy, external=True)
    assert p[10:14].tolist() == [0.0, 0.0, 0.0, 0.0]
    p = parameters(free)
    assert p[0:2].tolist() == [3.0, 1.0] and p[10:14].tolist() == [2.5, 0.5, 0.3, 0.2]


def test_initial_state_as_documented():
    from billiard_unfolding.sampled import STATE, initial_state

    free, _ = _scenarios()
    x = initial_state(free)
    assert x[STATE["copy1"]:STATE["copy1"] + 2].tolist() == [2, 1]           # the scenario's copy0
    assert x[STATE["qhat1"]:STATE["qhat1"] + 2].tolist() == [6.5, 1.2]
    assert x[STATE["vhat1"]:STATE["vhat1"] + 2].tolist() == [0.1, -0.3]
    # the mirror automaton starts tracking the reference itself (mode +1), in the reference's copy
    assert x[STATE["mode1"]:STATE["mode1"] + 2].tolist() == [1.0, 1.0]
    assert x[STATE["refcopy1"]:STATE["refcopy1"] + 2].tolist() == [0.0, 0.0]
    assert initial_state(free, "mirror")[STATE["copy1"]:STATE["copy1"] + 2].tolist() == [0, 0]


def test_zoh_first_root_of_a_ball_turned_back_towards_the_far_edge():
    # q2 = 0.2 - t + 2 t^2 (moving down, pushed up by 4): it turns at 0.075 above B, then reaches T = 1
    # at the larger root of 2 t^2 - t - 0.8 = 0, t = (1 + sqrt 7.4) / 4
    o = _zoh(zoh_segment_function(), [1.5, 0.2, 0.0, -1.0], [0.0, 4.0], 2.0)
    assert o["hit"].tolist() == [0, 1, 0, 0]
    assert o["tau"][0] == pytest.approx((1 + math.sqrt(7.4)) / 4, rel=1e-12)


@pytest.mark.parametrize("controller", ["unfolding", "naive", "mirror"])
def test_first_step_is_the_pd_law(controller):
    # at the first sample, ball in P00 (sigma = +1, mode +1): u = ddy + k1 (dy - vh) + k2 (y - qh), ddy = 0
    from billiard_unfolding import FreeBallReference, Gains, Scenario, Table
    from billiard_unfolding.sampled import initial_state, observer_coefficients_function, parameters

    tab = Table(3.0, 1.0)
    y0, v = np.array([1.0, 0.3]), np.array([0.9, -0.35])
    gains = Gains(observer=(2.0, 1.5, 3.0, 2.0), controller=(1.5, 0.8, 2.5, 1.2))
    for dq, dv in (([0.0, 0.0], [0.0, 0.0]), ([0.1, -0.05], [0.2, 0.1])):
        sc = Scenario(table=tab, reference=FreeBallReference(tab, y0, v), gains=gains, q0=y0, dq0=v,
                      qhat0=y0 + dq, vhat0=v + dv)
        p = parameters(sc)
        obs = observer_coefficients_function()(p, 0.1)
        out = controller_step_function(controller)(q=y0, x=initial_state(sc, controller), t=0.0, p=p,
                                                   ref=np.zeros(6), obs=obs)
        k1, k2 = np.array([1.5, 2.5]), np.array([0.8, 1.2])
        want = k1 * (-np.array(dv)) + k2 * (-np.array(dq))
        assert np.allclose(np.array(out["u"]).ravel(), want, rtol=0, atol=1e-12), controller


@pytest.mark.parametrize(("l1", "l2", "h"), [(2.0, 0.99, 0.005), (2.0, 1.01, 0.005), (1.0, 1.0, 1e-4)])
def test_hold_observer_in_its_series_branch_is_expm(l1, l2, h):
    # |delta h^2| < 1e-6 (delta = l1^2 / 4 - l2): the closed form of exp(A h) switches to its series
    from billiard_unfolding.sampled import observer_step_matrices
    from scipy.linalg import expm

    Ph, Gh = (np.reshape(m, (2, 2)) for m in observer_step_matrices(l1, l2, h, "hold"))
    M = np.zeros((4, 4))
    M[0, :3] = -l1, 1.0, l1
    M[1, 0], M[1, 2], M[1, 3] = -l2, l2, 1.0
    E = expm(M * h)
    assert np.allclose(Ph, E[:2, :2], rtol=0, atol=1e-14) and np.allclose(Gh, E[:2, 2:], rtol=0, atol=1e-14)


@pytest.mark.parametrize("a", [-20.0, -2.0])
def test_zoh_strong_force_into_a_near_edge_is_an_impact(a):
    """A ball at rest 0.01 from B under a force |a| >= 1 into it hits B at sqrt(2 d / |a|) within
    the segment (the free-flight branch must not be taken: |a| rem^2 / 2 reaches the edge)."""
    d, rem = 0.01, 0.2
    o = _zoh(zoh_segment_function(), [1.5, d, 0.0, 0.0], [1.0, a], rem)  # axis 1 far from its edges
    t_hit = math.sqrt(2 * d / abs(a))
    assert o["tau"][0] == pytest.approx(t_hit, rel=1e-12)
    assert o["hit"].tolist() == [0, 0, 0, 1] and o["c_next"].tolist() == [0, -1]
    assert o["x_next"][3] == pytest.approx(abs(a) * t_hit, rel=1e-12)  # rebound, e = 1


def test_normal_tail_functions_match_scipy():
    """The two-sided update's log Phi and inverse Mills ratio (CasADi, with a series below -5)
    against scipy's on [-37, 20]: relative error < 1e-4 (log Phi) and < 1e-4 (Mills)."""
    import casadi as ca
    from billiard_unfolding import sampled as S
    from scipy.stats import norm

    a = ca.SX.sym("a")
    f = ca.Function("f", [a], [S._log_cdf(a), S._mills(a)])
    xs = np.linspace(-37.0, 20.0, 2281)
    got = np.array([[float(v) for v in f(x)] for x in xs])
    ref_log = norm.logcdf(xs)
    ref_mills = np.exp(norm.logpdf(xs) - ref_log)
    assert np.all(np.abs(got[:, 0] - ref_log) <= 1e-4 * np.maximum(1.0, np.abs(ref_log)))
    assert np.all(np.abs(got[:, 1] - ref_mills) <= 1e-4 * ref_mills + 1e-300)


def test_zoh_long_segment_force_reaches_the_edge():
    """rem > 1: a ball at rest 0.3 from B under a = -0.1 hits it at sqrt(2 * 0.3 / 0.1) = 2.449 s < 3."""
    o = _zoh(zoh_segment_function(), [1.5, 0.3, 0.0, 0.0], [0.01, -0.1], 3.0)
    assert o["tau"][0] == pytest.approx(math.sqrt(6.0), rel=1e-12)
    assert o["hit"].tolist() == [0, 0, 0, 1]


@pytest.mark.parametrize("controller", ["unfolding", "mirror"])
def test_first_step_with_an_external_reference_is_law_4(controller):
    """External reference (y, dy, ddy) through `ref`: u = ddy + k1 (dy - vh) + k2 (y - qh) at the first
    sample, ball in P00; each slot of `ref` is read (ddy from ref[4:6])."""
    from billiard_unfolding import Gains, Scenario, Table
    from billiard_unfolding.reference import UnfoldedReference
    from billiard_unfolding.sampled import initial_state, observer_coefficients_function, parameters

    tab = Table(3.0, 1.0)
    q0 = np.array([1.0, 0.4])
    gains = Gains(observer=(2.0, 1.5, 3.0, 2.0), controller=(1.5, 0.8, 2.5, 1.2))
    ref_obj = UnfoldedReference(tab, lambda t: [1.0, 0.4], lambda t: [0.0, 0.0], lambda t: [0.0, 0.0])
    sc = Scenario(table=tab, reference=ref_obj, gains=gains, q0=q0, dq0=[0.0, 0.0], qhat0=q0, vhat0=[0.0, 0.0])
    p = parameters(sc, external=True)
    obs = observer_coefficients_function()(p, 0.1)
    ref = np.array([1.2, 0.5, 0.3, -0.2, 0.7, -0.9])  # y, dy, ddy per axis
    out = controller_step_function(controller)(q=q0, x=initial_state(sc, controller), t=0.0, p=p, ref=ref, obs=obs)
    k1, k2 = np.array([1.5, 2.5]), np.array([0.8, 1.2])
    want = ref[4:6] + k1 * ref[2:4] + k2 * (ref[0:2] - q0)
    assert np.allclose(np.array(out["u"]).ravel(), want, rtol=0, atol=1e-12)


def test_first_noisy_sample_outside_p_is_unfolded_as_it_is():
    """The first sample keeps the copy and is unfolded as measured, even outside P (noise)."""
    from billiard_unfolding import paper_example
    from billiard_unfolding.sampled import DIAG, initial_state, observer_coefficients_function, parameters

    sc = paper_example()
    p = parameters(sc, noise_std=0.05)
    obs = observer_coefficients_function()(p, 0.01)
    q = np.array([1.0 + 0.02, -0.03])  # the paper's ball at (1, 0) in P_{0,2}, sampled 0.03 below B
    out = controller_step_function("unfolding")(q=q, x=initial_state(sc), t=0.0, p=p, ref=np.zeros(6), obs=obs)
    d = np.array(out["diag"]).ravel()
    c = np.array(sc.copy0, dtype=float)
    assert d[DIAG["copy1"]] == c[0] and d[DIAG["copy2"]] == c[1]
    assert d[DIAG["qinf1"]] == pytest.approx(sc.table.unfold(q, sc.copy0)[0], abs=1e-15)
    assert d[DIAG["qinf2"]] == pytest.approx(sc.table.unfold(q, sc.copy0)[1], abs=1e-15)


@pytest.mark.parametrize("f", [zoh_segment_function, zoh_impact_function])
def test_zoh_a_ball_at_rest_on_an_edge_pushed_into_it_rests_without_an_impact(f):
    # at rest on L, not yet in contact, pushed into it: it comes to rest there (contact -1), no impact,
    # the copy index unchanged (an impact would move it into the neighbouring copy)
    o = _zoh(f(), [0.0, 0.5, 0.0, 0.0], [-1.0, 0.0], 0.5)
    assert not o["hit"].any() and o["c_next"].tolist() == [0, 0]
    assert o["k_next"].tolist() == [-1, 0] and o["x_next"][0] == 0.0 and o["x_next"][2] == 0.0


def test_the_estimator_initialises_its_filter_at_the_first_sample_only():
    """The second sample (samples = 1) is a Kalman update of the filter's state, not a new start:
    with a prior of std 1e-4 and a sample 0.02 away (noise 0.05), the estimate moves by the gain
    p11 / (p11 + noise^2) of the innovation, not onto the sample."""
    from billiard_unfolding import sampled as S

    f = S.copy_estimate_function()
    L, sn, dt, kq, kv, p11 = 1.0, 0.05, 0.01, 0.5, 0.1, 1e-8
    qpr = kq + kv * dt
    out = dict(zip(S._EST_OUT, (float(x) for x in f(qpr + 0.02, 0, kq, 0, 0, 0, dt, 0, 1, kv, sn, L, 1.0, kq, kv,
                                                    p11, 0.0, 1e-8, 0.0, 0)), strict=True))
    m11 = p11 + dt * dt * 1e-8  # the prediction's variance (the white acceleration is ~1e-16 here)
    assert out["kq_next"] == pytest.approx(qpr + m11 / (m11 + sn * sn) * 0.02, abs=1e-9)
    assert out["kp11_next"] == pytest.approx(m11 - m11 * m11 / (m11 + sn * sn), rel=1e-6)


def test_the_exact_rule_predicts_with_the_force_held():
    """Without noise the copy is the one nearest to q + v dt + a dt^2 / 2: at rest at 0.95 (L = 1) under
    the unfolded force 20 for 0.1, the prediction is 1.05, in copy 1, whose unfolding of the sample
    (0.95 in P, copy 1 odd) is 1.05; with the force's sign flipped it would be 0.85, in copy 0."""
    from billiard_unfolding import sampled as S

    f = S.copy_estimate_function("full")
    out = dict(zip(S._EST_OUT, (float(x) for x in f(0.95, 0, 0.95, 0.95, 20.0, 0.0, 0.1, 0.1, 2, 0.0, 0.0, 1.0, 1.0,
                                                    0, 0, 0, 0, 0, 0, 0)), strict=True))
    assert out["pred"] == pytest.approx(1.05, abs=1e-12)
    assert out["copy_next"] == 1 and out["qinf"] == pytest.approx(1.05, abs=1e-12)


def _estimate_out(**kw):
    """One call of copy_estimate (the full variant) with named inputs; defaults: a settled filter mid-cell."""
    from billiard_unfolding import sampled as S

    args = {"q": 0.5, "copy": 0, "qinf_prev": 0.5, "qinf_pp": 0.5, "acc_prev": 0.0, "acc_pp": 0.0, "dt": 0.01,
            "dtp": 0.01, "samples": 2, "vhat": 0.0, "noise_std": 0.05, "L": 1.0, "e": 1.0, "kq": 0.5, "kv": 0.0,
            "kp11": 1e-6, "kp12": 0.0, "kp22": 1e-8, "kr": 0.0025, "rule": 0}
    args.update(kw)
    f = S.copy_estimate_function()
    return dict(zip(S._EST_OUT, (float(x) for x in f(*(args[n] for n in S._EST_IN))), strict=True))


def test_the_estimator_coasts_only_once_settled():
    # 1e-3 before an edge line at 0.2 per s: settled (std 1e-3) it coasts; unsettled (std 0.04 > noise / 2) not
    near = {"q": 0.999 + 0.002, "kq": 0.999, "kv": 0.2, "qinf_prev": 0.999}
    assert _estimate_out(**near)["coast"] == 1.0
    assert _estimate_out(**near, kp11=0.04**2, kp22=1e-4)["coast"] == 0.0


def test_the_estimator_coasts_not_at_all_with_coast_0(monkeypatch):
    import casadi as ca
    from billiard_unfolding import sampled as S

    sym = [ca.SX.sym(n) for n in ("kq", "kv", "p11", "p12", "p22", "dt", "L")]
    case = (0.999, 0.2, 1e-6, 0.0, 1e-8, 0.01, 1.0)
    assert float(ca.Function("c", sym, [S.coast_through(*sym)])(*case)) == 1.0
    monkeypatch.setitem(S.ESTIMATOR, "coast", 0.0)  # coast_through reads it when it builds the expression
    assert float(ca.Function("c", sym, [S.coast_through(*sym)])(*case)) == 0.0


def test_the_same_instant_again_keeps_the_noise_estimate():
    # dt = 0 (an FMU event after a completed step): the residual is not counted again
    out = _estimate_out(dt=0.0, q=0.9, kr=0.004)
    assert out["kr_next"] == 0.004
    moved = _estimate_out(q=0.9, kr=0.004)  # the same sample a period later is counted
    assert moved["kr_next"] != 0.004


def test_zoh_a_slow_impact_pulled_away_from_the_edge_rebounds():
    # on L moving out at 1e-7, the force 0.5 pulling it back into the table: a rebound (not rest), k = 0
    o = _zoh(zoh_impact_function(), [0.0, 0.5, -1e-7, 0.0], [0.5, 0.0], 1e-9, par=[3.0, 1.0, 0.5, 1e-6])
    assert o["k_next"].tolist() == [0, 0]
    assert o["x_next"][2] == pytest.approx(-0.5 * o["v_before"][0], rel=1e-12) and o["x_next"][2] > 0


def test_the_unfolding_controllers_diagnostic_error_is_qinf_minus_yinf():
    from billiard_unfolding import paper_example
    from billiard_unfolding import sampled as S

    sc = paper_example(horizon=1.0)
    f = S.controller_step_function("unfolding")
    p = S.parameters(sc)
    obs = S.observer_coefficients_function()(p, 0.01)
    x = S.initial_state(sc)
    for k in range(5):
        _, x, d = f(sc.table.fold(sc.reference.y_inf(k * 0.01)) + 0.01, x, k * 0.01, p, np.zeros(6), obs)
        d = np.array(d).ravel()
        D = S.DIAG
        assert d[D["err1"]] == pytest.approx(d[D["qinf1"]] - d[D["yinf1"]], abs=1e-15)
        assert d[D["err2"]] == pytest.approx(d[D["qinf2"]] - d[D["yinf2"]], abs=1e-15)
        assert abs(d[D["err1"]]) > 1e-3  # the sample is off the reference: a real check
        x = np.array(x).ravel()


def test_the_unsettled_filter_moves_one_copy_at_a_time():
    # not settled yet (std 0.01 > noise / 2 = 0.0025): the prediction 2.97, more than one std below the
    # lower edge 3 of copy 3, is in copy 2 (not 1); 2.995, within one std, keeps copy 3 (the hysteresis)
    fast = {"copy": 3, "kq": 3.02, "kv": -5.0, "kp11": 1e-4, "kp22": 1e-2, "noise_std": 0.005, "kr": 0.0,
            "q": 0.03, "qinf_prev": 3.02}
    assert _estimate_out(**fast)["copy_next"] == 2
    assert _estimate_out(**{**fast, "kv": -2.5})["copy_next"] == 3


def test_the_naive_controllers_diagnostics():
    # no unfolding: q_inf is the sample itself, sigma is +1, err is q - y in P
    from billiard_unfolding import paper_example
    from billiard_unfolding import sampled as S

    sc = paper_example(horizon=1.0)
    f = S.controller_step_function("naive")
    p = S.parameters(sc)
    obs = S.observer_coefficients_function()(p, 0.01)
    q = np.array([0.7, 0.4])
    _, _, d = f(q, S.initial_state(sc, "naive"), 0.5, p, np.zeros(6), obs)
    d, D = np.array(d).ravel(), S.DIAG
    y = sc.table.fold(sc.reference.y_inf(0.5))
    assert d[D["sigma1"]] == 1 and d[D["sigma2"]] == 1
    assert np.allclose([d[D["qinf1"]], d[D["qinf2"]]], q, rtol=0, atol=1e-15)
    assert np.allclose([d[D["err1"]], d[D["err2"]]], q - y, rtol=0, atol=1e-15)


REFERENCE = Path(__file__).parent / "reference" / "sampled_noise_free.csv"


def _noise_free_scenarios():
    tab = Table(2.3, 1.4)
    other = Scenario(tab, FreeBallReference(tab, [0.7, 0.4], [-0.45, 0.6]),
                     Gains((1.3, 0.9, 2.1, 1.2), (1.1, 1.7, 0.9, 2.2)),
                     q0=np.array([1.9, 1.1]), dq0=np.array([0.8, -0.5]), horizon=20.0, points=201)
    return {"paper": paper_example(horizon=20.0, points=201), "other": other}


def test_without_noise_nothing_changes():
    """The zero-noise loop equals the one before the filter (recorded at commit 9cce7ad) to 1e-12."""
    with REFERENCE.open() as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))[1:]
    expected: dict[tuple, list] = {}
    for r in rows:
        expected.setdefault((r[0], r[1], float(r[2])), []).append([float(v) for v in r[3:]])
    assert len(expected) == 12
    for name, sc in _noise_free_scenarios().items():
        for ctl in ("unfolding", "mirror", "naive"):
            for sat in (math.inf, 0.3):
                r = simulate_sampled(sc, ctl, h=0.01, saturation=sat)
                k = slice(0, None, 100)
                got = np.column_stack([r.t[k], r.q[k], r.u[k], r.info["q_inf_controller"][k],
                                       r.info["copy_controller"][k]])
                exp = np.array(expected[(name, ctl, sat)])
                assert got.shape == exp.shape
                assert np.abs(got - exp).max() <= 1e-12, (name, ctl, sat)


def test_without_noise_the_filter_state_is_not_used():
    sc = paper_example(horizon=10.0, points=101)
    f = S.controller_step_function("unfolding")
    p = S.parameters(sc)
    obs = S.observer_coefficients_function()(p, 0.01)
    x = S.initial_state(sc)
    rng = np.random.default_rng(0)
    for k in range(300):
        xg = x.copy()
        xg[S.STATE["kq1"]:] = rng.normal(0.0, 10.0, S.NX - S.STATE["kq1"])  # garbage filter state
        q = sc.table.fold(sc.reference.y_inf(k * 0.01))
        u, xn, d = f(q, x, k * 0.01, p, np.zeros(6), obs)
        ug, xng, dg = f(q, xg, k * 0.01, p, np.zeros(6), obs)
        assert np.array_equal(np.array(u), np.array(ug)) and np.array_equal(np.array(d), np.array(dg))
        assert np.array_equal(np.array(xn)[: S.STATE["kq1"]], np.array(xng)[: S.STATE["kq1"]])
        x = np.array(xn).ravel()


@pytest.mark.parametrize("controller", ["unfolding", "mirror"])
def test_compiled_estimator_is_the_casadi_function(controller):
    """Replaying copy_estimate (CasADi, Python) on a recorded noisy run gives the C loop's copies."""
    sc = paper_example(horizon=20.0)
    r = simulate_sampled(sc, controller, h=0.01, noise_std=0.05, seed=3)
    rp = replay_estimator(r, sc, 0.05)
    assert np.array_equal(rp["copy"], r.info["copy_controller"])


def test_wrong_picks_within_the_bound():
    """Settled part (t >= 30 s) of 300 s runs, noise 5 % of the shorter side: the wrong picks
    are at most sum_k Phi(kappa - d_k / sigma_k) (the exactness condition's Gaussian bound)
    plus three of its standard deviations, which is itself far below the rule before the filter."""
    sc = paper_example(horizon=300.0)
    for seed in (1, 3):
        r = simulate_sampled(sc, "unfolding", h=0.01, noise_std=0.05, seed=seed)
        rp = replay_estimator(r, sc, 0.05)
        late = r.t >= 30.0
        sigma = np.where(late[:, None], rp["sigma"], np.nan)
        bound = wrong_pick_bound(r, sc, sigma)
        wrong = int((copy_index_error(r, sc)[late] != 0).sum())
        assert bound > 10  # enough samples near the edges for the comparison to mean something
        assert wrong <= bound + 3 * math.sqrt(bound), (seed, wrong, bound)
        # the rate formula (sqrt(2/pi) + kappa) sigma / L per axis, sigma the median prediction std
        kappa = pick_kappa()
        rate = sum((math.sqrt(2 / math.pi) + kappa) * np.nanmedian(sigma[:, j]) / sc.table.lengths[j]
                   for j in (0, 1))
        assert bound / late.sum() == pytest.approx(rate, rel=0.5)


def test_no_drift_over_1000_s():
    """Paper's example, 1000 s at h = 0.01 (1e5 samples), noise 5 % of the shorter side: the
    copy index is wrong in < 0.1 % of the samples and right at the end, for
    every seed (seed 2 is one whose near-tangent crossing at ~9 s left the one-sided filter in
    the mirrored frame for good); the rule before the filter is off by hundreds of copies."""
    sc = paper_example(horizon=1000.0)
    seeds = [1, 2, 3, 4]
    new = simulate_sampled_batch([sc] * len(seeds), "unfolding", 0.01, 0.05, seeds=seeds)
    old = simulate_sampled_batch([sc] * len(seeds), "unfolding", 0.01, 0.05, seeds=seeds, estimator="two-sample")
    for rn, ro in zip(new, old, strict=True):
        en, eo = copy_index_error(rn, sc), copy_index_error(ro, sc)
        assert (en != 0).any(axis=1).mean() < 0.001
        assert not en[-1].any()
        assert np.abs(eo[-1]).max() > 100
        assert np.median(rn.tracking_error[-1000:]) < 0.02 < np.median(ro.tracking_error[-1000:])


def _tail(results):
    return np.array([np.median(r.tracking_error[-1000:]) for r in results])


@pytest.mark.parametrize("frac", [0.01, 0.02, 0.05])
def test_unfolding_at_least_as_good_as_mirror_under_noise(frac):
    """Paper's example and 7 random tables, gains and initial states, T = 60: the median settled
    error (last 10 s) of the unfolding controller is <= the mirror one's (equal to rounding
    where the two are the same law) and below the noise's standard deviation."""
    rng = np.random.default_rng(0)
    scs = [paper_example(horizon=60.0)] + [random_scenario(rng, 60.0) for _ in range(7)]
    sds = [frac * min(sc.table.lengths) for sc in scs]
    seeds = list(range(100, 108))
    unf = _tail(simulate_sampled_batch(scs, "unfolding", 0.01, sds, seeds=seeds))
    mir = _tail(simulate_sampled_batch(scs, "mirror", 0.01, sds, seeds=seeds))
    assert np.median(unf) <= np.median(mir) * (1 + 1e-6)  # the same law in P_inf and in P: rounding
    assert np.median(unf) < min(sds)
    assert np.all(unf < 0.5 * np.array(sds))
    if frac == 0.05:  # the rule before the filter: worse than the mirror controller there
        old = _tail(simulate_sampled_batch(scs, "unfolding", 0.01, sds, seeds=seeds, estimator="two-sample"))
        assert np.median(old) > 2 * np.median(mir)


def test_robustness_summary_aggregates_runs():
    import pandas as pd

    t = pd.DataFrame({"noise_std": [0.1, 0.1, 0.1, 0.0], "L1": [3.0] * 4, "L2": [1.0, 1.0, 2.0, 1.0],
                      "saturation": [math.inf] * 4, "controller": ["unfolding"] * 4,
                      "tail_median": [1.0, 3.0, np.nan, 0.5], "tail_p95": [2.0, 4.0, 5.0, 0.6]})
    s = robustness_summary(t)
    row = s[s["noise_std"] == 0.1].iloc[0]
    assert row["runs"] == 3 and row["tail_median"] == 3.0 and row["tail_p95"] == 5.0
    assert row["noise_frac"] == pytest.approx(0.1)


@pytest.mark.parametrize("fmi", [2, 3])
def test_controller_fmu_with_noise_is_the_studies_controller(fmu_dir, fmi):
    """The controller FMU (parameter noise_std) fed the noisy samples of a studies run returns
    the same forces and copies: the filter state travels in the FMU's controller state."""
    from billiard_unfolding.cosim.loop import _Slave, fmu_parameters

    sc = paper_example(horizon=15.0)
    r = simulate_sampled(sc, h=0.01, noise_std=0.05, seed=3)
    start, _ = fmu_parameters(sc)
    # the start value of q must lie in the table (checked at initialisation); the noisy samples
    # set afterwards need not
    ctrl = _Slave(Path(fmu_dir) / f"fmi{fmi}" / "UnfoldingController.fmu", {**start, "noise_std": 0.05},
                  "controller")
    try:
        qin = [ctrl.vr["q1"], ctrl.vr["q2"]]
        uv = [ctrl.vr["u1"], ctrl.vr["u2"]]
        cv = [ctrl.vr["copy1"], ctrl.vr["copy2"]]
        u, copies = [], []
        for k, t in enumerate(r.t):
            ctrl.set_reals(qin, r.info["q_meas"][k])
            u.append(ctrl.get_reals(uv))
            copies.append(ctrl.get_ints(cv))
            if k + 1 < len(r.t):
                ctrl.step(t, 0.01)
    finally:
        ctrl.close()
    assert np.abs(np.array(u) - r.u).max() < 1e-9
    assert np.array_equal(np.array(copies), r.info["copy_controller"])
    assert (copy_index_error(r, sc) != 0).any()  # the run has wrong picks near edges: a real test


@pytest.mark.parametrize("told", [0.01, 0.05])
def test_controller_fmu_warns_when_the_samples_are_noisier_than_told(fmu_dir, capfd, told):
    """Told noise_std = 0.01 on samples with noise 0.05, the controller FMU (FMI 2 co-simulation)
    returns the studies' forces for that case (its filter raises the level from the residuals as
    theirs does) and says so once: one doStep returns fmi2Warning, with a message that names
    noise_std and restitution.  Told the true level, it never warns."""
    from billiard_unfolding.cosim.loop import fmu_parameters
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2OK, fmi2Warning

    sc = paper_example(horizon=15.0)
    r = simulate_sampled_batch([sc], "unfolding", 0.01, 0.05, seeds=[3], assumed_noise_std=told)[0]
    start, _ = fmu_parameters(sc)
    path = str(Path(fmu_dir) / "fmi2" / "UnfoldingController.fmu")
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="UnfoldingController",
                    instanceName="controller")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    ints = {v.name for v in md.modelVariables if v.type in ("Integer", "Enumeration")}
    bools = {v.name for v in md.modelVariables if v.type == "Boolean"}
    for k, v in {**start, "noise_std": told}.items():
        if k in bools:
            fmu.setBoolean([vr[k]], [bool(v)])
            continue
        (fmu.setInteger if k in ints else fmu.setReal)([vr[k]], [int(v) if k in ints else float(v)])
    fmu.exitInitializationMode()
    u, status = [], []
    for k, t in enumerate(r.t):
        fmu.setReal([vr["q1"], vr["q2"]], list(r.info["q_meas"][k]))
        u.append(fmu.getReal([vr["u1"], vr["u2"]]))
        if k + 1 < len(r.t):
            status.append(fmu.fmi2DoStep(fmu.component, t, 0.01, 1))  # the status (doStep drops it)
    fmu.terminate()
    fmu.freeInstance()
    assert np.abs(np.array(u) - r.u).max() < 1e-9
    out = capfd.readouterr().out
    if told < 0.05:
        assert status.count(fmi2Warning) == 1 and set(status) == {fmi2OK, fmi2Warning}
        assert "noise_std = 0.01" in out and "restitution" in out, out
    else:
        assert set(status) == {fmi2OK}
        assert "noise_std" not in out


# ------------------------------------------------------------------ the two-sided update, against quadrature
def _posterior_by_quadrature(qpr, vpr, M, y, sn, L):
    """Moments of the exact posterior of (q, v) for the Gaussian prior N((qpr, vpr), M) and one
    sample y = fold(q) + noise (fold: the billiard's fold into [0, L]), by quadrature over q;
    v given q is Gaussian and linear in q (the likelihood does not depend on v)."""
    sq = math.sqrt(M[0, 0])
    q = np.linspace(qpr - 12 * sq, qpr + 12 * sq, 40001)
    c = np.floor(q / L)
    fold = np.where(c % 2 == 0, q - c * L, (c + 1) * L - q)
    logw = -0.5 * (q - qpr) ** 2 / M[0, 0] - 0.5 * (y - fold) ** 2 / sn**2
    w = np.exp(logw - logw.max())
    w /= w.sum()
    mq = float(w @ q)
    vq = float(w @ (q - mq) ** 2)
    b = M[0, 1] / M[0, 0]
    mv = vpr + b * (mq - qpr)
    pv = M[1, 1] - b * M[0, 1] + b * b * vq
    side = {int(k): float(w[c == k].sum()) for k in np.unique(c)}
    return mq, vq, mv, b * vq, pv, side


@settings(max_examples=60, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(-0.3, 0.3), st.floats(-3.0, 3.0), st.integers(-3, 3),
       st.floats(0.02, 0.08), st.floats(0.02, 0.3), st.booleans(), st.sampled_from([1.3, 0.4]))
def test_two_sided_update_is_the_exact_posterior(off, v, ynoise, copy, sn, rel_sd, upper, L):
    """Settled filter, prior near an edge line: the estimator's next state (mean and covariance
    of q and v) and its copy equal the exact posterior's moments and its more likely side,
    computed by quadrature of prior x folded likelihood."""
    # L: the table's side (0.4 < 1: the nearest edge line is found with L, not 1 / L)
    f = S.copy_estimate_function()
    sd = rel_sd * sn / 2  # settled: the prediction's variance is below noise^2 / settle
    E = (copy + 1) * L if upper else copy * L
    kq = E + off * sd  # the filter's last estimate, `off` of its std from the edge line
    p11, p12, p22 = sd * sd, 0.3 * sd * 1e-3, 1e-6
    dt = 1e-4  # no force: a crossing within dt changes nothing
    fl = S.ESTIMATOR["accel_floor"]
    F = np.array([[1.0, dt], [0.0, 1.0]])
    M = F @ np.array([[p11, p12], [p12, p22]]) @ F.T + fl * fl * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    qpr, vpr = kq + v * dt, v
    cp = int(np.floor(qpr / L))
    qtrue = qpr  # a sample near the line, on either side
    y = (qtrue - cp * L if cp % 2 == 0 else (cp + 1) * L - qtrue) + ynoise * sn
    out = [float(x) for x in f(y, cp, 0.0, 0.0, 0.0, 0.0, dt, dt, 2, v, sn, L, 1.0, kq, v, p11, p12, p22, 0.0, 0)]
    c_next, _, pred, kq_n, kv_n, p11_n, p12_n, p22_n, _, _, _ = out
    mq, vq, mv, cqv, pv, side = _posterior_by_quadrature(qpr, vpr, M, y, sn, L)
    assert pred == pytest.approx(qpr, abs=1e-12)
    assert kq_n == pytest.approx(mq, abs=2e-4 * sd)
    assert p11_n == pytest.approx(vq, rel=2e-3)
    assert kv_n == pytest.approx(mv, abs=1e-9 + 1e-6 * abs(mv))
    assert p12_n == pytest.approx(cqv, rel=2e-3, abs=1e-15)
    assert p22_n == pytest.approx(pv, rel=1e-6)
    expected = max(side, key=side.get)
    if side[expected] > 0.5 + 1e-3:  # not a tie (S.ESTIMATOR["switch"] = 0.5: the larger mass)
        assert c_next == expected, (side, c_next)


@pytest.mark.parametrize("controller", ["unfolding", "mirror"])
def test_estimator_branches_equal_the_full_estimator(controller):
    """controller_step evaluates one variant of the estimator per sample (exact, far, full):
    replayed on a recorded noisy run (its samples), it equals the full variant at every sample
    (forces, next state, diagnostics to 1e-12), both cheap variants are taken, and the compiled
    loop's forces are the replay's."""
    sc = paper_example(horizon=20.0)
    r = simulate_sampled(sc, controller, h=0.01, noise_std=0.05, seed=4)
    f, full = S.controller_step_function(controller), S.controller_step_function(controller, mode="full")
    index = S._estimator_branch_function(f.name())
    p = S.parameters(sc, noise_std=0.05)
    obs = S.observer_coefficients_function()(p, 0.01)
    x = S.initial_state(sc, controller)
    taken = {0: 0, 1: 0, 2: 0}
    worst = 0.0
    for k, q in enumerate(r.info["q_meas"]):
        args = (q, x, k * 0.01, p, np.zeros(6), obs)
        taken[int(index(*args))] += 1
        a, b = f(*args), full(*args)
        worst = max(worst, *(float(np.max(np.abs(np.array(u) - np.array(v)))) for u, v in zip(a, b, strict=True)))
        assert np.allclose(np.array(a[0]).ravel(), r.u[k], rtol=0, atol=1e-9), k
        x = np.array(a[1]).ravel()
    assert worst <= 1e-12
    assert taken[1] > 100 and taken[2] > 20, taken
    p0 = S.parameters(sc)  # without noise: the exact variant
    assert int(index(r.info["q_meas"][5], x, 0.05, p0, np.zeros(6), obs)) == 0


# ------------------------------------------------------------------ coasting through a crossing
@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 3.0), st.integers(-4, 4), st.floats(-7.0, 7.0), st.floats(1e-4, 1e-2), st.floats(-1.0, 1.0),
       st.floats(1e-5, 1e-2), st.floats(-0.9, 0.9), st.floats(1e-3, 0.05))
def test_coast_rule_is_the_crossing_probability(L, copy, off, s0, kv, sv, rho, dt):
    """coast_through(kq, kv, P, dt) = [the probability that the ball is beyond the nearest edge
    line now, or will be at t + dt moving freely, is >= ESTIMATOR["coast"], and
    sqrt(p11) <= ESTIMATOR["coast_window"] |kv| dt], against the normal tails from scipy."""
    import casadi as ca
    from scipy.stats import norm

    sym = [ca.SX.sym(n) for n in ("kq", "kv", "p11", "p12", "p22", "dt", "L")]
    f = ca.Function("coast", sym, [S.coast_through(*sym)])
    E = copy * L
    kq = E + off * s0
    p11, p12, p22 = s0 * s0, rho * s0 * sv, sv * sv
    side = 1.0 if kq >= E else -1.0
    sh = math.sqrt(p11 + 2 * dt * p12 + dt * dt * p22)
    now = norm.sf(abs(kq - E) / s0)  # mass beyond E now
    then = norm.sf(side * (kq + kv * dt - E) / sh)  # mass beyond E (seen from the mean's side) at t + dt
    beyond, known = max(now, then), s0 <= S.ESTIMATOR["coast_window"] * abs(kv) * dt
    eps = S.ESTIMATOR["coast"]
    if abs(beyond - eps) < 1e-6 * eps or abs(s0 - S.ESTIMATOR["coast_window"] * abs(kv) * dt) < 1e-9 * s0:
        return  # at a threshold: rounding decides
    assert bool(float(f(kq, kv, p11, p12, p22, dt, L))) == (beyond >= eps and known), (now, then, known)


@pytest.mark.parametrize("controller", ["unfolding", "mirror"])
def test_the_controller_coasts_through_every_settled_crossing(controller):
    """Paper's example, noise 0.05, 200 s: once the filter has settled (t >= 30 s), the force
    along axis j is exactly 0 over every sampling period in which the ball crosses an edge line
    of that axis (the crossing then costs the filter nothing), and only near one: the coasted
    periods are < 2 % of all and at each of them the ball is within two periods' travel
    (plus 0.005, 8 of the filter's settled std) of a line."""
    sc = paper_example(horizon=200.0)
    r = simulate_sampled(sc, controller, h=0.01, noise_std=0.05, seed=5)
    L = sc.table.lengths
    late = r.t[:-1] >= 30.0
    copies = np.floor(r.q_inf / L)
    for j in (0, 1):
        crossed = (copies[1:, j] != copies[:-1, j]) & late
        coasted = (r.u[:-1, j] == 0.0) & late
        assert crossed.sum() > 20
        assert coasted[crossed].all(), np.nonzero(crossed & ~coasted)[0] * 0.01
        assert coasted.sum() < 0.02 * late.sum()
        d = np.abs(r.q_inf[:-1, j] - L[j] * np.round(r.q_inf[:-1, j] / L[j]))
        travel = np.abs(np.diff(r.q_inf[:, j]))
        assert (d[coasted] < 2 * travel[coasted] + 0.005).all()


# ------------------------------------------------------------------ what the user gets wrong: noise level, restitution
def test_an_underestimated_noise_is_raised_from_the_residuals():
    """Told half the true noise (0.025 for 0.05, a user who trusts the sensor too much), the
    estimator raises the level it uses to the residuals' (within 10 % of 0.05 after 300 s) and
    the paper's example keeps its copy index over 1000 s (< 0.2 % wrong, right at the end, seeds
    1 and 4, which lost their frame for good with the level given); told twice the noise, it
    keeps the level given (a floor: overestimating costs nothing measurable)."""
    sc = paper_example(horizon=1000.0)
    rs = simulate_sampled_batch([sc] * 2, "unfolding", 0.01, 0.05, seeds=[1, 4], assumed_noise_std=0.025)
    for r in rs:
        e = copy_index_error(r, sc)
        assert (e != 0).any(axis=1).mean() < 0.002
        assert not e[-1].any()
    short = paper_example(horizon=300.0)
    for told, level in ((0.025, 0.05), (0.1, 0.1)):
        r = simulate_sampled_batch([short], "unfolding", 0.01, 0.05, seeds=[2], assumed_noise_std=told)[0]
        rp = replay_estimator(r, short, told)
        assert np.array_equal(rp["copy"], r.info["copy_controller"])  # the C loop used the level told
        assert rp["noise"][-1] == pytest.approx([level, level], rel=0.1)
    with pytest.raises(ValueError, match="assumed_noise_std must be a finite number >= 0"):
        simulate_sampled_batch([short], "unfolding", 0.01, 0.05, assumed_noise_std=-1.0)


def test_coasting_stops_when_the_residuals_exceed_the_noise_told():
    """Told a quarter of the true noise, the filter's level rises above ESTIMATOR["coast_trust"]
    noise_std: it no longer coasts (no period with the force exactly 0 once the level is raised,
    t >= 30 s), while told the true level it does (test above): a filter made confident by
    coasting must not be trusted when its residuals disagree with its model."""
    sc = paper_example(horizon=200.0)
    told = 0.0125
    r = simulate_sampled_batch([sc], "unfolding", 0.01, 0.05, seeds=[5], assumed_noise_std=told)[0]
    rp = replay_estimator(r, sc, told)
    late = r.t[:-1] >= 30.0
    assert (rp["noise"][:-1][late] > S.ESTIMATOR["coast_trust"] * told).all()
    assert not (r.u[:-1][late] == 0.0).any()
    assert np.median(r.tracking_error[-1000:]) < 0.01  # and it still tracks


@pytest.mark.parametrize("controller", ["unfolding", "mirror"])
def test_inelastic_edges_with_noise(controller):
    """e = 0.9 at the edges, noise 0.05, paper's example, 300 s: the filter, told e (the speed at
    an edge line is scaled by e in its crossing map), tracks as well as the loop without noise
    (settled error within 10 % of the noise-free run's, which the impacts' losses set) and keeps
    the copy index (< 1 % wrong, right at the end)."""
    sc = paper_example(horizon=300.0, restitution=0.9)
    clean = np.median(simulate_sampled(sc, controller, h=0.01).tracking_error[-1000:])
    for r in simulate_sampled_batch([sc] * 2, controller, 0.01, 0.05, seeds=[1, 2]):
        e = copy_index_error(r, sc)
        assert np.median(r.tracking_error[-1000:]) == pytest.approx(clean, rel=0.1)
        assert (e != 0).any(axis=1).mean() < 0.01
        assert not e[-1].any()


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan")])
def test_the_estimator_rejects_a_bad_restitution(bad):
    sc = paper_example(horizon=1.0)
    with pytest.raises(ValueError, match=r"restitution must be in \(0, 1\]"):
        S.parameters(sc, restitution=bad)
    with pytest.raises(ValueError, match=r"restitution must be in \(0, 1\]"):
        simulate_sampled_batch([sc], "unfolding", 0.01, 0.05, assumed_restitution=bad)


# ------------------------------------------------------------------ the prediction across an edge line
def _crossing_map(q, v, u, dt, L, e=1.0):
    """The unfolded motion over dt (numpy, written for this test): acceleration sigma(q) u, flipping
    where the motion reaches the edge line it heads to (the first positive root of a quadratic),
    where the speed is scaled by the restitution e."""
    c = np.floor(q / L)
    a = (1 - 2 * (c % 2)) * u
    E = np.where(v + a * dt / 2 > 0, (c + 1) * L, c * L)
    disc = v * v - 2 * a * (q - E)
    with np.errstate(invalid="ignore", divide="ignore"):
        r1, r2 = (-v + np.sqrt(disc)) / a, (-v - np.sqrt(disc)) / a
    tau = np.where((r2 > 0) & ((r2 < r1) | (r1 <= 0)), r2, r1)
    cross = (disc >= 0) & (tau > 0) & (tau <= dt)
    tau = np.where(cross, tau, 0.0)
    vt, rest = np.where(cross, e, 1.0) * (v + a * tau), dt - tau
    return (np.where(cross, E + vt * rest - 0.5 * a * rest**2, q + v * dt + 0.5 * a * dt**2),
            np.where(cross, vt - a * rest, v + a * dt))


@pytest.mark.parametrize(("off", "v", "sd", "e"), [(-1e-3, 0.2, 2e-3, 1.0), (-2e-3, 0.1, 2e-3, 1.0),
                                                   (5e-4, 0.2, 1e-3, 1.0), (-3e-3, 0.3, 1e-3, 1.0),
                                                   (-1e-3, 0.2, 2e-3, 0.7), (-3e-3, 0.3, 1e-3, 0.9)])
def test_prediction_across_an_edge_line_matches_monte_carlo(off, v, sd, e):
    """A prior straddling an edge line under a force: the estimator's prediction (mean, and the
    covariance it carries; a sample with a huge noise leaves both as they are) equals the moments
    of the prior pushed through the crossing map, by Monte Carlo.  Linearising at the mean (an
    EKF) gets cov(q, v) wrong by a factor up to 2.6 or with the wrong sign here: the crossing
    time depends on where in the prior the ball is.  With e < 1 the speed at the line is scaled
    by the restitution the estimator is told: the map then has a step there, which five sigma
    points see only coarsely (means to 0.1 / 0.25 of a std, variances conservative, up to 4x)."""
    rng = np.random.default_rng(0)
    L, u, dt, p22 = 1.0, 0.05, 0.01, 1e-6
    kq = L + off
    X = rng.multivariate_normal([kq, v], [[sd * sd, 0.0], [0.0, p22]], 400_000)
    qm, vm = _crossing_map(X[:, 0], X[:, 1], u, dt, L, e)
    C = np.cov(np.vstack([qm, vm]))
    f = S.copy_estimate_function()
    c = float(np.floor(kq / L))
    acc = (1 - 2 * (c % 2)) * u  # the unfolded force stored with the copy c
    sn = 1e4  # the sample tells nothing: the update keeps the prediction
    out = dict(zip(S._EST_OUT, (float(x) for x in f(0.5, c, 0, 0, acc, 0, dt, dt, 2, v, sn, L, e, kq, v,
                                                    sd * sd, 0.0, p22, 0.0, 0)), strict=True))
    if e == 1.0:
        assert out["pred"] == pytest.approx(qm.mean(), abs=0.02 * math.sqrt(C[0, 0]))
        assert out["kv_next"] == pytest.approx(vm.mean(), abs=0.05 * math.sqrt(C[1, 1]))
        assert out["pred_std"] ** 2 == pytest.approx(C[0, 0], rel=0.02)
        assert out["kp12_next"] == pytest.approx(C[0, 1], rel=0.25)
        assert out["kp22_next"] == pytest.approx(C[1, 1], rel=0.25)
    else:  # the speed jumps at the line: five sigma points see a step; means close, variances not too small
        assert out["pred"] == pytest.approx(qm.mean(), abs=0.1 * math.sqrt(C[0, 0]))
        assert out["kv_next"] == pytest.approx(vm.mean(), abs=0.25 * math.sqrt(C[1, 1]))
        assert 0.8 * C[0, 0] <= out["pred_std"] ** 2 <= 4 * C[0, 0]
        assert 0.8 * C[1, 1] <= out["kp22_next"] <= 4 * C[1, 1]
