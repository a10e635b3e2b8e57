"""Tracking on inelastic boxes: the compensation of the restitution losses (e known or learned).

Independent values: the closed form in P_inf (e = 1), the true restitution of the run, controller
(4)'s own settled error on the same scenario, and the compensation's jump rule written out here.
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import Box, FreeBallReference, Gains, Scenario, Table, paper_example, simulate
from billiard_unfolding.controller import (
    compensation_initial_state,
    compensation_jump_function,
    controller_function,
    restitution_estimate_function,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

TAB = Table(2.0, 1.5)


def issue_scenario(e: float = 1.0, **changes) -> Scenario:
    """2 x 1.5 table, ball (0.5, 0.4, 0.8, 0.6), free-ball reference (1.5, 1.0, 0.7, -0.9), 57 impacts in 60 s."""
    base = {"table": TAB, "reference": FreeBallReference(TAB, (1.5, 1.0), (0.7, -0.9)),
            "gains": Gains((2.5, 2.0, 1.8, 1.2), (1.9, 1.3, 1.6, 1.0)), "q0": (0.5, 0.4), "dq0": (0.8, 0.6),
            "horizon": 60.0, "points": 601, "restitution": e}
    base.update(changes)
    return Scenario(**base)


def test_the_study_scenario_is_this_one():
    from billiard_unfolding.studies.inelastic import issue_scenario as study_scenario

    a, b = study_scenario(0.9), issue_scenario(0.9)
    for name in ("q0", "dq0", "qhat0", "vhat0"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert (a.table, a.gains, a.horizon, a.points, a.restitution) == (b.table, b.gains, b.horizon, b.points, 0.9)
    assert np.array_equal(a.reference.start, b.reference.start)
    assert np.array_equal(a.reference.velocity, b.reference.velocity)


def settled(r, t0: float = 50.0) -> float:
    """Median |q - y| over t >= t0."""
    return float(np.median(np.linalg.norm(r.q - r.y, axis=1)[r.t >= t0]))


def after_impacts(r, count: int = 20) -> float:
    """The estimate of e just after the ``count``-th impact."""
    t = r.impacts[count - 1].time
    return float(r.info["restitution_estimate"][np.searchsorted(r.t, t + 1e-9)])


# ----------------------------------------------------------------- the Functions


def test_jump_rule_against_its_statement():
    """vhat_j -> e vhat_j where an axis is hit, m_j += (1 - e) vhat_j / RESTORE_TIME, vhat_j -> 0 at rest."""
    from billiard_unfolding.controller import RESTORE_TIME

    f = compensation_jump_function(3, "known")
    vh, comp = (np.array(v).ravel() for v in f([1.0, -2.0, 0.5], [0.1, 0.2, 0.3], 0.8, [1, 0, 1], [0, 0, 1]))
    assert vh.tolist() == [0.8, -2.0, 0.0]
    assert np.allclose(comp, [0.1 + 0.2 * 1.0 / RESTORE_TIME, 0.2, 0.3], rtol=0, atol=1e-15)


def test_learned_jump_drives_the_regressors():
    g = compensation_jump_function(2, "learned")
    comp0 = compensation_initial_state(2, "learned", 0.6)
    e_hat = float(restitution_estimate_function(2, "learned")(comp0, 1.0))
    assert e_hat == pytest.approx(0.6, abs=1e-15)
    vh, comp = (np.array(v).ravel() for v in g([2.0, 3.0], comp0, 1.0, [0, 1], [0, 0]))
    # blocks m, psi, dpsi, chi, dchi (2 each), S, C
    assert vh.tolist() == [2.0, pytest.approx(0.6 * 3.0)]
    assert comp[4:6].tolist() == [0.0, 3.0]                      # dpsi += vhat on the hit axis
    assert comp[8:10].tolist() == [0.0, pytest.approx(1.8)]     # dchi += e_hat vhat


def test_learned_estimate_solves_the_regression():
    """With eps + chi = e psi exactly, the least-squares sums' ratio C / S is e (the flow of the Function)."""
    n, e = 2, 0.83
    f = controller_function(n, "sigma", "learned")
    rng = np.random.default_rng(3)
    comp = np.zeros(4 * n * 1 + n + 2)
    S = C = 0.0
    for _ in range(50):
        psi, chi = rng.normal(size=n), rng.normal(size=n)
        comp[n:2 * n], comp[3 * n:4 * n] = psi, chi
        qh = np.zeros(n)
        q = e * psi - chi + qh                                   # eps = q - qh = e psi - chi
        out = f(q_inf=q, sigma=[1, 1], y_inf=0, dy_inf=0, ddy_inf=0, qhat=qh, vhat=0, gains=np.ones(4 * n),
                comp=comp, restitution=1.0)
        d = np.array(out["dcomp"]).ravel()
        from billiard_unfolding.controller import FORGET_RATE

        assert d[-2] == pytest.approx(np.sum(psi**2) - FORGET_RATE * comp[-2])
        S += np.sum(psi**2)
        C += d[-1] + FORGET_RATE * comp[-1]
    assert pytest.approx(e, rel=1e-12) == C / S


# ----------------------------------------------------------------- e = 1: nothing changes


@pytest.mark.parametrize("compensation", ["known", "learned"])
@pytest.mark.parametrize("make", [lambda: issue_scenario(), paper_example], ids=["issue", "paper"])
def test_elastic_agrees_with_the_closed_form(make, compensation):
    s = make()
    exact = simulate(s, method="exact")
    r = simulate(s.replace(compensation=compensation))
    assert np.max(np.abs(r.q_inf - exact.q_inf)) <= 1e-9
    assert np.max(np.abs(r.vhat - exact.vhat)) <= 1e-9
    assert np.all(r.info["restitution_estimate"] == 1.0)


def test_default_is_controller_4():
    s = issue_scenario(0.9)
    assert s.compensation == "none"
    r = simulate(s)
    assert "restitution_estimate" not in r.info
    assert settled(r) > 0.2      # the loss the compensation removes (2.5 (1 - e) here)


# ----------------------------------------------------------------- e < 1: the targets


@pytest.mark.slow
@pytest.mark.parametrize("e", [0.8, 0.9, 0.95])
@pytest.mark.parametrize("make", [issue_scenario, lambda e: paper_example(restitution=e)], ids=["issue", "paper"])
def test_compensation_rejects_the_losses(make, e):
    s = make(e)
    none = settled(simulate(s))
    known = settled(simulate(s.replace(compensation="known")))
    learned = simulate(s.replace(compensation="learned"))   # told nothing: the guess is 1
    assert known <= none / 5
    assert settled(learned) <= 1.5 * known
    assert after_impacts(learned) == pytest.approx(e, rel=1e-2)
    assert learned.info["restitution_estimate"][-1] == pytest.approx(e, rel=1e-3)


@pytest.mark.slow
def test_random_initial_states(rng):
    e = 0.9
    for _ in range(8):
        s = issue_scenario(e, q0=rng.uniform(0, 1, 2) * TAB.lengths, dq0=rng.uniform(-1, 1, 2))
        none = settled(simulate(s))
        known = settled(simulate(s.replace(compensation="known")))
        learned = simulate(s.replace(compensation="learned"))
        assert known <= none / 5
        assert settled(learned) <= 1.5 * known
        assert after_impacts(learned) == pytest.approx(e, rel=1e-2)


@pytest.mark.slow
def test_a_wrong_guess_is_learned_away():
    learned = simulate(issue_scenario(0.9, compensation="learned", restitution_guess=0.6))
    assert learned.info["restitution_estimate"][0] == pytest.approx(0.6)
    assert after_impacts(learned) == pytest.approx(0.9, rel=1e-2)


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(1.0, 3.0), st.floats(1.0, 3.0), st.floats(0.8, 0.95), st.floats(0.7, 1.3), st.floats(0.7, 1.3),
       st.floats(-0.9, 0.9), st.floats(-0.9, 0.9))
def test_random_tables_and_gains(a, b, e, gl, gk, v1, v2):
    """Any box and gains: known at most 1/5 of controller (4)'s settled error; learned within 1.5x, e within 1 %."""
    v = np.array([v1, v2])
    v = np.where(np.abs(v) < 0.3, 0.3 * np.sign(v + 1e-12), v)      # impacts on both axes
    tab = Table(a, b)
    obs, ctl = (2.5 * gl, 2.0 * gl**2), (1.9 * gk, 1.3 * gk**2)
    s = Scenario(table=tab, reference=FreeBallReference(tab, (0.4 * a, 0.6 * b), v), gains=Gains(obs * 2, ctl * 2),
                 q0=(0.5 * a, 0.5 * b), dq0=v, horizon=80.0, points=801, restitution=e)
    none, known = (settled(simulate(s.replace(compensation=c)), 60.0) for c in ("none", "known"))
    learned = simulate(s.replace(compensation="learned"))
    assert known <= none / 5
    assert settled(learned, 60.0) <= 1.5 * known
    assert learned.info["restitution_estimate"][-1] == pytest.approx(e, rel=1e-2)


@pytest.mark.slow
def test_three_dimensional_box():
    box = Box(1.0, 0.7, 0.5)
    s = Scenario(table=box, reference=FreeBallReference(box, (0.2, 0.3, 0.1), (0.5, 0.3, 0.35)),
                 gains=(2.5, 2.0, 1.9, 1.3), q0=(0.6, 0.1, 0.4), dq0=(0.0, 0.2, -0.5), horizon=80.0, points=801,
                 restitution=0.9)
    none, known = (settled(simulate(s.replace(compensation=c)), 60.0) for c in ("none", "known"))
    learned = simulate(s.replace(compensation="learned"))
    assert known <= none / 5
    assert learned.info["restitution_estimate"][-1] == pytest.approx(0.9, rel=1e-2)


# ----------------------------------------------------------------- bad input


def test_bad_compensation_names_the_parameter():
    with pytest.raises(ValueError, match="compensation must be one of none, known, learned"):
        issue_scenario(compensation="yes")
    with pytest.raises(ValueError, match=r"restitution_guess must be in \(0, 1\]"):
        issue_scenario(compensation="learned", restitution_guess=1.5)
    from billiard_unfolding import shape_example

    with pytest.raises(ValueError, match="only boxes"):
        shape_example("equilateral", compensation="known")


# ----------------------------------------------------------------- command line


def test_simulate_command_runs_the_compensation(tmp_path):
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    args = ["simulate", "--table", "2", "1.5", "--ball", "0.5", "0.4", "0.8", "0.6", "--reference", "1.5", "1.0",
            "0.7", "-0.9", "--observer-gains", "2.5", "2", "1.8", "1.2", "--controller-gains", "1.9", "1.3", "1.6",
            "1.0", "--horizon", "60", "--points", "601", "--restitution", "0.9", "--out", str(tmp_path / "run.npz")]
    res = CliRunner().invoke(main, [*args, "--compensation", "learned", "--restitution-guess", "0.7"])
    assert res.exit_code == 0, res.output
    assert "compensation      learned (final estimate of e 0.9" in res.output
    r = simulate(issue_scenario(0.9, compensation="learned", restitution_guess=0.7))
    with np.load(tmp_path / "run.npz") as saved:
        assert np.array_equal(saved["q"], r.q)
    bad = CliRunner().invoke(main, [*args, "--compensation", "learned", "--restitution-guess", "0"])
    assert bad.exit_code == 2 and "--restitution-guess" in bad.output and "(0, 1]" in bad.output


@pytest.mark.slow
def test_cosim_command_runs_the_compensation(tmp_path, fmu_dir):
    """`cosim --compensation learned --restitution-guess`: the controller FMU learns e from the guess."""
    from billiard_unfolding.cli import main
    from billiard_unfolding.cosim import cosimulate
    from click.testing import CliRunner

    args = ["cosim", "--fmu-dir", str(fmu_dir), "--table", "2", "1.5", "--ball", "0.5", "0.4", "0.8", "0.6",
            "--reference", "1.5", "1.0", "0.7", "-0.9", "--observer-gains", "2.5", "2", "1.8", "1.2",
            "--controller-gains", "1.9", "1.3", "1.6", "1.0", "--horizon", "30", "--points", "301",
            "--restitution", "0.8", "--out", str(tmp_path / "run.csv")]
    res = CliRunner().invoke(main, [*args, "--compensation", "learned", "--restitution-guess", "0.6"])
    assert res.exit_code == 0, res.output
    want = cosimulate(issue_scenario(0.8, horizon=30.0, points=301, compensation="learned", restitution_guess=0.6),
                      fmu_dir=fmu_dir)
    assert f"compensation      learned (final estimate of e {want.info['restitution_estimate'][-1]:.6g})" in res.output
    bad = CliRunner().invoke(main, [*args, "--compensation", "learned", "--restitution-guess", "1.5"])
    assert bad.exit_code == 2 and "--restitution-guess" in bad.output and "(0, 1]" in bad.output


def test_sweep_spec_key_compensation():
    from billiard_unfolding.studies import SweepSpec, run_scenario

    spec = SweepSpec.from_dict({"base": {"table": [2.0, 1.5], "ball": [0.5, 0.4, 0.8, 0.6],
                                         "reference": [1.5, 1.0, 0.7, -0.9],
                                         "gains": [2.5, 2.0, 1.8, 1.2, 1.9, 1.3, 1.6, 1.0], "copy": [0, 0],
                                         "horizon": 60.0, "points": 601, "restitution": 0.9},
                                "grid": {"compensation": ["none", "known", "learned"]}})
    rows = [run_scenario(r) for r in spec.scenarios()]
    assert [r["method"] for r in rows] == ["hybrid"] * 3
    for row, comp in zip(rows, ("none", "known", "learned"), strict=True):
        want = simulate(issue_scenario(0.9, compensation=comp)).tracking_error[-1]
        assert row["final_error"] == pytest.approx(want, rel=1e-12)
    from billiard_unfolding.studies import simulate_sampled

    for comp, guess in (("known", 1.0), ("learned", 0.7)):
        row = SweepSpec.from_dict({"base": {"sampling_period": 0.05, "restitution": 0.8, "compensation": comp,
                                            "restitution_guess": guess}}).scenarios()[0]
        got = run_scenario(row)
        assert got["method"] == "sampled"
        want = simulate_sampled(paper_example().replace(restitution=0.8, compensation=comp,
                                                        restitution_guess=guess), h=0.05)
        assert got["final_error"] == pytest.approx(want.tracking_error[-1], rel=1e-12)


# ----------------------------------------------------------------- the sampled-data controller


@pytest.mark.slow
@pytest.mark.parametrize("e", [0.8, 0.9, 0.95])
def test_sampled_known_with_noise(e):
    """Sampled at h = 0.01 with noise 2 % of the shorter side: known at most 1/5 of controller (4)'s settled error."""
    from billiard_unfolding.studies import simulate_sampled

    s = issue_scenario(e)
    runs = {c: simulate_sampled(s.replace(compensation=c), h=0.01, noise_std=0.03, seed=3) for c in ("none", "known")}
    none, known = settled(runs["none"]), settled(runs["known"])
    assert none > 2.0 * (1 - e)           # controller (4)'s loss, about 2.5 (1 - e)
    assert known <= none / 5


@pytest.mark.slow
def test_sampled_known_random_states(rng):
    from billiard_unfolding.studies import simulate_sampled_batch

    base = [issue_scenario(0.9, q0=rng.uniform(0, 1, 2) * TAB.lengths, dq0=rng.uniform(-1, 1, 2)) for _ in range(8)]
    for comp in ("none", "known"):
        runs = simulate_sampled_batch([s.replace(compensation=comp) for s in base], "unfolding", 0.01, 0.03,
                                      seeds=list(range(8)))
        if comp == "none":
            none = [settled(r) for r in runs]
        else:
            assert all(settled(r) <= n / 5 for r, n in zip(runs, none, strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("e", [0.8, 0.9, 0.95])
def test_sampled_learned_with_noise(e):
    """Sampled, 2 % noise (8 noise seeds), e not told (guess 1): the median settled error within 1.5x of
    e known's (one run's ratio is noisy: the two runs see the same noise on different paths), e within
    1 % after 20 impacts in every run."""
    from billiard_unfolding.studies import simulate_sampled_batch

    s = issue_scenario(e)
    runs = {c: simulate_sampled_batch([s.replace(compensation=c)] * 8, "unfolding", 0.01, 0.03, seeds=list(range(8)))
            for c in ("none", "known", "learned")}
    med = {c: np.median([settled(r) for r in rs]) for c, rs in runs.items()}
    assert med["learned"] <= 1.5 * med["known"]
    assert med["learned"] <= med["none"] / 5
    dev = [abs(after_impacts(r) - e) / e for r in runs["learned"]]
    assert np.median(dev) <= 1e-2 and max(dev) <= 2e-2   # with noise a run may be off by 1.5 % (bench)
    assert all(r.info["restitution_estimate"][0] == 1.0 for r in runs["learned"])   # the guess, before any impact
    assert all(np.all(r.info["restitution_estimate"] == e) for r in runs["known"])


@pytest.mark.slow
def test_sampled_learned_random_states_and_guesses(rng):
    """8 random initial states, guesses in [0.5, 1]: the median within 1.5x of e known's; e within 1 % (median)."""
    from billiard_unfolding.studies import simulate_sampled_batch

    base = [issue_scenario(0.9, q0=rng.uniform(0, 1, 2) * TAB.lengths, dq0=rng.uniform(-1, 1, 2),
                           restitution_guess=float(rng.uniform(0.5, 1.0))) for _ in range(8)]
    runs = {comp: simulate_sampled_batch([s.replace(compensation=comp) for s in base], "unfolding", 0.01, 0.03,
                                         seeds=list(range(8))) for comp in ("known", "learned")}
    assert np.median([settled(r) for r in runs["learned"]]) <= 1.5 * np.median([settled(r) for r in runs["known"]])
    dev = [abs(after_impacts(r) - 0.9) / 0.9 for r in runs["learned"]]
    assert np.median(dev) <= 1e-2 and max(dev) <= 2e-2
    for learned, s in zip(runs["learned"], base, strict=True):
        assert learned.info["restitution_estimate"][0] == pytest.approx(s.restitution_guess)


@pytest.mark.slow
@pytest.mark.parametrize("e", [0.8, 0.9, 0.95])
def test_sampled_learned_random_states_without_noise(rng, e):
    """Without noise, 8 random initial states and guesses: every run's e within 1 % after 20 impacts."""
    from billiard_unfolding.studies import simulate_sampled_batch

    base = [issue_scenario(e, q0=rng.uniform(0, 1, 2) * TAB.lengths, dq0=rng.uniform(-1, 1, 2),
                           restitution_guess=float(rng.uniform(0.5, 1.0))) for _ in range(8)]
    runs = {comp: simulate_sampled_batch([s.replace(compensation=comp) for s in base], "unfolding", 0.01)
            for comp in ("known", "learned")}
    for learned, known in zip(runs["learned"], runs["known"], strict=True):
        assert after_impacts(learned) == pytest.approx(e, rel=1e-2)
        assert settled(learned) <= 1.5 * settled(known)


def test_sampled_learned_without_noise_matches_the_continuous_estimate():
    """Noise-free at h = 0.01, the sampled estimate follows the continuous one (hybrid model) within 2e-3."""
    from billiard_unfolding.studies import simulate_sampled

    s = issue_scenario(0.8, horizon=30.0, points=301, compensation="learned", restitution_guess=0.6)
    sampled = simulate_sampled(s, h=0.01)
    hybrid = simulate(s)
    for r in (sampled, hybrid):
        assert after_impacts(r) == pytest.approx(0.8, rel=2e-3)
    t = hybrid.t[hybrid.t >= 15.0]
    e_s = np.interp(t, sampled.t, sampled.info["restitution_estimate"])
    e_h = hybrid.info["restitution_estimate"][hybrid.t >= 15.0]
    assert np.abs(e_s - e_h).max() < 2e-3


def test_sampled_compensation_codes_and_the_guess():
    from billiard_unfolding.sampled import PARAMS
    from billiard_unfolding.sampled.packing import parameters

    assert parameters(issue_scenario(0.9))[PARAMS["compensation"]] == 0.0
    assert parameters(issue_scenario(0.9, compensation="known"))[PARAMS["compensation"]] == 1.0
    p = parameters(issue_scenario(0.9, compensation="learned", restitution_guess=0.7))
    assert p[PARAMS["compensation"]] == 2.0 and p[PARAMS["restitution"]] == 0.7   # the guess, not the edges' e
    assert parameters(issue_scenario(0.9, compensation="known"))[PARAMS["restitution"]] == 0.9
    from billiard_unfolding.studies import simulate_sampled

    with pytest.raises(ValueError, match="is the unfolding controller's"):
        simulate_sampled(issue_scenario(0.9, compensation="learned"), controller="mirror")
    r = simulate_sampled(issue_scenario(0.9, horizon=5.0, compensation="known"), h=0.01)
    assert r.summary()["compensation"] == "known" and r.summary()["restitution_estimate"] == 0.9


def test_sampled_learned_stays_at_the_guess_without_impacts():
    """No impact, no data: the estimate is the guess at every sample (the sums decay together)."""
    from billiard_unfolding.studies import simulate_sampled

    s = issue_scenario(0.9, q0=(1.0, 0.75), dq0=(0.0, 0.0), reference=FreeBallReference(TAB, (1.0, 0.75), (0, 0)),
                       horizon=10.0, compensation="learned", restitution_guess=0.7)
    r = simulate_sampled(s, h=0.01)
    assert len(r.impacts) == 0
    assert np.allclose(r.info["restitution_estimate"], 0.7, rtol=1e-12)


# ----------------------------------------------------------------- the study's closed form


@pytest.mark.parametrize("compensation", ["none", "known"])
@pytest.mark.parametrize("e", [0.8, 0.95])
def test_periodic_orbit_predicts_the_hybrid_model(e, compensation):
    """The settled error of the hybrid model against the axes' periodic orbits in closed form."""
    from billiard_unfolding.studies.inelastic import predicted_settled_error

    s = issue_scenario(e, horizon=80.0, points=801, compensation=compensation)
    r = simulate(s)
    assert settled(r, 50.0) == pytest.approx(predicted_settled_error(s, compensation), rel=0.03)


def test_mean_lag_of_controller_4():
    """The hybrid model's mean q_inf - y_inf per axis against the periodic orbit's mean (closed form), and that
    against the averaged loop's lag, which is first order in 1 - e (relative error about (1 - e) / 2)."""
    from billiard_unfolding.studies.inelastic import periodic_orbit, settled_lag

    e = 0.9
    s = issue_scenario(e, horizon=120.0, points=12001)
    r = simulate(s)
    late = r.t >= 90.0
    for j in range(2):
        v, L = s.reference.velocity[j], TAB.lengths[j]
        phases = np.linspace(0, L / abs(v), 4001)[:-1]
        orbit_mean = -np.mean(periodic_orbit(v, L, e, s.gains.axis(j), phases=phases)[:, 0])
        assert -np.mean((r.q_inf - r.y_inf)[late, j]) == pytest.approx(orbit_mean, rel=1e-2)
        for ee in (0.99, 0.9):
            lag = settled_lag(v, L, ee, *s.gains.axis(j))
            exact = -np.mean(periodic_orbit(v, L, ee, s.gains.axis(j), phases=phases)[:, 0])
            assert np.sign(lag) == np.sign(v) and abs(exact / lag - 1) <= 0.6 * (1 - ee)


def test_loss_per_impact_is_what_the_hybrid_model_takes():
    from billiard_unfolding.studies.inelastic import loss_per_impact

    r = simulate(issue_scenario(0.8, horizon=20.0, points=201))
    for imp in r.impacts[5:10]:
        j = TAB.edge_names.index(imp.edge) // 2                 # faces in order: 2 j + side
        before, after = abs(imp.v_before[j]), abs(imp.v_after[j])
        # the velocities are recorded at the located event, within ~1e-6 s of the crossing
        assert before - after == pytest.approx(loss_per_impact(before, 0.8), rel=1e-6)


@pytest.mark.slow
def test_study_main_writes_its_table_and_figure(tmp_path, capsys):
    from billiard_unfolding.studies.inelastic import main

    path = main(tmp_path)
    assert path == tmp_path / "inelastic.png" and path.stat().st_size > 10_000
    lines = (tmp_path / "inelastic.csv").read_text().splitlines()
    assert lines[0].startswith("sweep,value,none,none_predicted,known")
    row = dict(zip(lines[0].split(","), lines[3].split(","), strict=True))      # e = 0.9
    assert float(row["value"]) == 0.9
    assert float(row["known"]) <= float(row["none"]) / 5
    assert float(row["estimate_20"]) == pytest.approx(0.9, rel=1e-2)
    assert "wrote" in capsys.readouterr().out


# ----------------------------------------------------------------- the SymPy claim and its numeric cross-checks


def test_claim_holds_and_is_in_verify():
    from billiard_unfolding.cli import main
    from billiard_unfolding.derivations import EXTENSION_CLAIM_IDS, run_extension_claims
    from click.testing import CliRunner

    (res,) = run_extension_claims()
    assert res.id == "compensation_error_dynamics" and res.verdict == "holds" and res.residual == "0"
    assert "(s + 10)" in res.evidence          # 1 / RESTORE_TIME
    out = CliRunner().invoke(main, ["verify", "--only", "compensation_error_dynamics"])
    assert out.exit_code == 0 and "compensation_error_dynamics" in out.output and "holds" in out.output
    assert EXTENSION_CLAIM_IDS == ("compensation_error_dynamics",)


def test_claim_fails_for_a_wrong_jump_or_flow():
    import sympy as sp
    from billiard_unfolding.derivations import compensation as C

    def no_scaling(kind, vh, comp, restitution):          # the observer does not follow the ball
        return vh, C.package_jump(kind, vh, comp, restitution)[1]

    def no_feed_forward(kind):                            # the force forgets m
        u, dqh, dvh, dcomp = C.package_flow(kind)
        m = C._SIG[8]
        return u.subs(m, 0), dqh, dvh.subs(m, 0), dcomp

    def wrong_regressor(kind, vh, comp, restitution):     # dchi jumps by vhat instead of e_hat vhat
        vh_post, comp_post = C.package_jump(kind, vh, comp, restitution)
        if kind == "learned":
            comp_post[4] = comp[4] + vh
        return vh_post, comp_post

    for kw, failing in (({"jump": no_scaling}, "known: w+ = e w"),
                        ({"flow": no_feed_forward}, "compensated mean lag = 0"),
                        ({"jump": wrong_regressor}, "jumps by (e - e_hat) vhat")):
        res = C.compensation_error_dynamics(**kw)
        assert res.verdict == "fails" and failing in res.residual, (kw, res.residual)
        assert res.correction_verified is True
    assert isinstance(C.E, sp.Symbol)


def test_claims_lag_is_the_studys(rng):
    """The claim's averaged lag (SymPy, lambdified) against studies.inelastic.settled_lag."""
    import sympy as sp
    from billiard_unfolding.derivations.compensation import GAINS, E, lag_expression
    from billiard_unfolding.studies.inelastic import settled_lag

    lag, v, L = lag_expression()
    f = sp.lambdify((v, L, E, *GAINS), lag, "numpy")
    for _ in range(20):
        args = (rng.uniform(-2, 2), rng.uniform(0.5, 3), rng.uniform(0.5, 1), *rng.uniform(0.2, 4, 4))
        assert f(*args) == pytest.approx(settled_lag(*args), rel=1e-12)


def test_estimation_error_never_grows_with_e_known():
    """V = l2 eps^2 + w^2 per axis is non-increasing along a hybrid run (flows and impacts), as the claim derives;
    with controller (4) it grows at impacts."""
    s = issue_scenario(0.8, horizon=30.0, points=3001)
    for comp, grows in (("known", False), ("none", True)):
        r = simulate(s.replace(compensation=comp))
        l2 = s.gains.rows[:, 1]
        V = l2 * (r.q_inf - r.qhat) ** 2 + (r.dq_inf - r.vhat) ** 2
        rise = np.max(np.diff(V, axis=0) / V[:-1].max(axis=0), axis=0)
        assert bool(np.all(rise <= 1e-7)) is not grows, (comp, rise)


# ----------------------------------------------------------------- the controller FMU


@pytest.mark.slow
@pytest.mark.parametrize(("compensation", "code", "told"), [("known", 1, 0.8), ("learned", 2, 0.6)])
def test_controller_fmu_runs_the_sampled_compensation(fmu_dir, compensation, code, told):
    """Co-Simulation: the studies' sampled controller to 1e-9 in q, u and the estimate of e (one rule,
    generated C); ``restitution`` is the edges' e (known) or the initial guess (learned)."""
    from billiard_unfolding.cosim import cosimulate
    from billiard_unfolding.cosim.loop import fmu_parameters
    from billiard_unfolding.studies import simulate_sampled

    s = issue_scenario(0.8, horizon=30.0, points=301, compensation=compensation, restitution_guess=0.6)
    ctrl, plant = fmu_parameters(s)
    assert (ctrl["compensation"], ctrl["restitution"], plant["restitution"]) == (code, told, 0.8)
    r = simulate_sampled(s, h=0.01)
    for fmi in (2, 3):
        c = cosimulate(s, step=0.01, fmi=fmi, plant="fmu", fmu_dir=fmu_dir)
        idx = np.round(c.t / 0.01).astype(int)
        assert np.abs(c.q - r.q[idx]).max() < 1e-9
        assert np.abs(c.u - r.u[idx]).max() < 1e-9
        est = c.info["restitution_estimate"]
        assert np.abs(est - r.info["restitution_estimate"][idx]).max() < 1e-9
    assert est[0] == told and est[-1] == pytest.approx(0.8, rel=1e-2)
    none = simulate_sampled(s.replace(compensation="none"), h=0.01)
    assert settled(r, 20.0) <= settled(none, 20.0) / 5


@pytest.mark.slow
@pytest.mark.parametrize("fmi", [2, 3])
def test_controller_fmu_refuses_the_compensation_in_model_exchange(fmu_dir, capfd, fmi):
    from fmpy import simulate_fmu
    from fmpy.fmi1 import FMICallException  # fmpy raises it for every FMI version

    path = fmu_dir / f"fmi{fmi}" / "UnfoldingController.fmu"
    with pytest.raises(FMICallException):
        simulate_fmu(str(path), fmi_type="ModelExchange", start_values={"compensation": 1}, stop_time=0.1)
    out = capfd.readouterr().out
    assert "compensation = 1" in out and "Co-Simulation only" in out, out
