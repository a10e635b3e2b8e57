"""The sampled-data controller and plant from one CasADi source: FMUs = studies, convergence,
the sampled error dynamics, batched = one at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example, simulate_exact
from billiard_unfolding.cosim import cosimulate
from billiard_unfolding.sampled import closed_loop_matrix, max_stable_period, observer_step_matrices
from billiard_unfolding.studies import SweepSpec, run_batch, run_scenario, simulate_sampled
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
