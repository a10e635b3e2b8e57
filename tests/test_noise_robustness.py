"""The copy-index estimator with noisy samples: no change without noise, the
compiled estimator = its CasADi Function, wrong picks within the stated bound, no drift,
and the unfolding controller at least as good as the mirror one up to 5 % noise."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example
from billiard_unfolding import sampled as S
from billiard_unfolding.studies import simulate_sampled, simulate_sampled_batch
from billiard_unfolding.studies.robustness import (
    copy_index_error,
    pick_kappa,
    replay_estimator,
    robustness_summary,
    wrong_pick_bound,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from test_sampled_data import random_scenario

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
