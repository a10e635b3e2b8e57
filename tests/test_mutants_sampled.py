"""Tests that kill the mutants of sampled.py the other tests let live (docs/guide/mutation.md).

Oracles computed here: the ballistic motion ``q + v t + a t^2 / 2`` and its first crossing of
an edge (the quadratic's root by hand), the reflection with restitution e; the spectral radius
of the sampled PD loop (numpy eigenvalues) against the Jury bound of max_stable_period; the
eigenvalues of closed_loop_matrix against those of its two blocks.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from billiard_unfolding.sampled import (
    closed_loop_matrix,
    controller_step_function,
    max_stable_period,
    zoh_impact_function,
    zoh_segment_function,
)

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
