"""Studies: sampled-data simulator, controllers, sweep engine on a Dask LocalCluster."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from billiard_unfolding import FreeBallReference, Table, paper_example, simulate_exact, simulate_hybrid
from billiard_unfolding.native import zoh_step
from billiard_unfolding.studies import SweepSpec, run_scenario, run_sweep, simulate_sampled
from billiard_unfolding.studies.controllers import observer_step_matrices
from billiard_unfolding.studies.spec import load_spec, method_for

TOL = 1e-3


def _t_conv(t, err, tol=TOL):
    """Independent of studies.metrics: last time the error was >= tol, one grid step later."""
    bad = np.nonzero(err >= tol)[0]
    if err[-1] >= tol:
        return math.nan
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


# ------------------------------------------------------------------ the plant
def _axis1(q, v, a, e, h, contact=0, t0=0.0):
    """The compiled plant step (the plant FMU's) on axis 1 of a 1 x 10 table, axis 2 at rest."""
    q2, dq2, k, c, ev = zoh_step([q, 5.0], [v, 0.0], [a, 0.0], (1.0, 10.0), e=e, h=h, contact=(contact, 0),
                                 t0=t0)
    return q2[0], dq2[0], int(k[0]), int(c[0]), ev


def test_quadratic_impact_time_and_restitution():
    # q = 0.5 + t - t^2/4 reaches L = 1 at t = 2 - sqrt(2)
    q, v, contact, copy, ev = _axis1(0.5, 1.0, -0.5, 0.8, 1.0, t0=10.0)
    t1 = 2.0 - math.sqrt(2.0)
    v_in = 1.0 - 0.5 * t1
    assert len(ev) == 1 and ev[0][1] == 0  # edge R
    assert ev[0][0] == pytest.approx(10.0 + t1, abs=1e-14)
    assert ev[0][2] == pytest.approx(v_in, abs=1e-14) and ev[0][4] == pytest.approx(-0.8 * v_in, abs=1e-14)
    s = 1.0 - t1
    assert q == pytest.approx(1.0 - 0.8 * v_in * s - 0.25 * s * s, abs=1e-14)
    assert v == pytest.approx(-0.8 * v_in - 0.5 * s, abs=1e-14)
    assert copy == 1 and contact == 0


def test_zeno_sequence_ends_in_resting_contact():
    # dropped from q = 0.1 under a = -1 with e = 0.5: impact at sqrt(0.2), rebounds e^n v
    q, v, contact, copy, ev = _axis1(0.1, 0.0, -1.0, 0.5, 5.0)
    v1 = 0.5 * math.sqrt(0.2)
    # rebounds while the rebound speed e^n v1 is >= v_rest = 1e-6, then resting contact
    n_extra = math.ceil(math.log(1e-6 / v1) / math.log(0.5))
    assert (q, v, contact) == (0.0, 0.0, -1)
    assert len(ev) == 1 + n_extra and copy == (0 if len(ev) % 2 == 0 else -1)
    assert ev[0][0] == pytest.approx(math.sqrt(0.2), abs=1e-14)
    # bounce n starts at speed e^n v1 and lasts 2 e^n v1 / |a|: the geometric sum
    times = ev[:, 0]
    expect = math.sqrt(0.2) + np.concatenate([[0.0], np.cumsum(2 * v1 * 0.5 ** np.arange(n_extra))])
    assert np.allclose(times, expect, atol=1e-12)
    # the ball comes to rest at the Zeno time sqrt(0.2) + 2 v1 / (1 - e), up to the cut-off
    assert ev[-1][0] == pytest.approx(math.sqrt(0.2) + 2 * v1 / 0.5, abs=5e-6)
    # released as soon as the held force points away from the edge
    q, v, contact, copy, _ = _axis1(0.0, 0.0, 2.0, 0.5, 0.5, contact=-1)
    assert (contact, q, v) == (0, pytest.approx(0.25), pytest.approx(1.0))


def test_corner_hit_flips_both_components_once_each():
    # from (0.5, 0.5) at velocity (1, 1) the ball reaches the corner (1, 1) at t = 0.5
    q, dq, _, c, ev = zoh_step([0.5, 0.5], [1.0, 1.0], [0.0, 0.0], (1.0, 1.0), h=0.75)
    assert sorted(ev[:, 1].tolist()) == [0.0, 1.0]  # R and T
    assert np.allclose(ev[:, 0], 0.5, atol=1e-14)
    assert np.allclose(q, [0.75, 0.75], atol=1e-14) and np.allclose(dq, [-1.0, -1.0])
    assert c.tolist() == [1, 1]


def test_discrete_observer_poles_match_continuous():
    Phi, _ = observer_step_matrices(2.0, 3.0, 0.1)
    z = np.linalg.eigvals(np.reshape(Phi, (2, 2)))
    lam = np.roots([1.0, 2.0, 3.0])
    assert np.allclose(np.sort_complex(z), np.sort_complex(np.exp(lam * 0.1)), atol=1e-12)


# ---------------------------------------------------------- sampled vs exact
@pytest.mark.parametrize("observer", ["discrete", "hold"])
def test_sampled_tends_to_closed_form_as_h_shrinks(observer):
    s = paper_example(horizon=30.0)
    errs = []
    for h in (0.02, 0.01, 0.005):
        r = simulate_sampled(s, h=h, observer=observer)
        ex = simulate_exact(s, t=r.t, impacts=False)
        errs.append(float(np.abs(r.q_inf - ex.q_inf).max()))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.5 * errs[0] and errs[2] < 0.03


def test_sampled_restitution_agrees_with_hybrid_model():
    s = paper_example(restitution=0.9, horizon=20.0, points=401)
    rh = simulate_hybrid(s)
    rs = simulate_sampled(s, h=0.0025)
    idx = np.round(rh.t / 0.0025).astype(int)
    assert np.abs(rs.q[idx] - rh.q).max() < 0.02
    assert abs(len(rs.impacts) - len(rh.impacts)) <= 1


def test_noise_is_seeded_and_bad_inputs_are_named():
    s = paper_example(horizon=5.0)
    a = simulate_sampled(s, h=0.05, noise_std=1e-3, seed=4)
    b = simulate_sampled(s, h=0.05, noise_std=1e-3, seed=4)
    assert np.array_equal(a.q, b.q) and not np.array_equal(a.info["q_meas"], a.q)
    with pytest.raises(ValueError, match="sampling period h"):
        simulate_sampled(s, h=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        simulate_sampled(s, h=0.1, noise_std=-1.0)
    with pytest.raises(ValueError, match="saturation"):
        simulate_sampled(s, h=0.1, saturation=0.0)
    with pytest.raises(ValueError, match="controller must be one of"):
        simulate_sampled(s, h=0.1, controller="pid")


def test_saturation_bounds_the_applied_force():
    r = simulate_sampled(paper_example(horizon=40.0), h=0.02, saturation=0.5)
    assert np.abs(r.u).max() <= 0.5 and np.abs(r.u).max() == 0.5


# --------------------------------------------------------------- controllers
def _opposite_sides():
    """Ball at q_inf1 = -0.3 (copy -1), reference at y_inf1 = 0.3: mirror images about the edge L."""
    tab = Table(3.0, 1.0)
    return paper_example(copy=(-1, 0), q0=np.array([0.3, 0.5]), dq0=np.array([0.5, 0.3]),
                         reference=FreeBallReference(tab, [0.3, 0.5], [-0.5, 0.3]), horizon=60.0, points=601)


def test_naive_fails_where_unfolding_converges():
    s = _opposite_sides()
    assert s.q0_inf[0] == pytest.approx(-0.3) and s.reference.y_inf(0.0)[0] == pytest.approx(0.3)
    ex = simulate_exact(s, impacts=False)
    assert ex.tracking_error[-1] < 1e-9  # unfolding controller, closed form
    unf = simulate_sampled(s, controller="unfolding", h=0.01)
    naive = simulate_sampled(s, controller="naive", h=0.01)
    t_unf = _t_conv(unf.t, unf.tracking_error)
    assert t_unf < 30.0
    assert abs(t_unf - _t_conv(ex.t, ex.tracking_error)) < 1.0
    assert math.isnan(_t_conv(naive.t, naive.tracking_error))
    assert naive.tracking_error[-1] > 100 * TOL
    assert np.median(naive.tracking_error[-1000:]) > 100 * TOL  # not a passing spike: it keeps failing


def test_sampled_unfolding_law_is_controller_4():
    from billiard_unfolding import Gains, controller_function
    from billiard_unfolding.sampled import (
        controller_step_function,
        initial_state,
        observer_coefficients_function,
        parameters,
    )

    g = Gains((1.5, 0.7, 2.0, 1.1), (0.9, 1.3, 2.2, 0.4))
    s = paper_example(copy=(1, 0), q0=np.array([2.2, 0.3]), qhat0=np.array([4.0, 0.1]),
                      vhat0=np.array([-0.3, 0.6])).replace(gains=g)
    step = controller_step_function("unfolding")
    p = parameters(s)
    u, _, _ = step([2.2, 0.3], initial_state(s), 1.7, p, np.zeros(6), observer_coefficients_function()(p, 0.05))
    u = np.array(u).ravel()
    f = controller_function()
    q_inf = s.table.unfold([2.2, 0.3], [1, 0])
    ref = s.reference
    out = f(q_inf=q_inf, sigma=s.table.sigma(q_inf), y_inf=ref.y_inf(1.7), dy_inf=ref.dy_inf(1.7),
            ddy_inf=[0, 0], qhat=[4.0, 0.1], vhat=[-0.3, 0.6], gains=g.vector())
    assert np.allclose(u, np.array(out["u"]).ravel(), atol=1e-14)


def test_mirror_controller_tracks_the_paper_example():
    r = simulate_sampled(paper_example(horizon=60.0, copy=(0, 0)), controller="mirror", h=0.01)
    assert r.tracking_error[-1] < 1e-8


# --------------------------------------------------------------------- specs
def test_spec_errors_name_the_parameter(tmp_path):
    with pytest.raises(ValueError, match="unknown parameter 'gain'"):
        SweepSpec.from_dict({"grid": {"gain": [1, 2]}})
    with pytest.raises(ValueError, match=r"\[random\] q1 must be a range"):
        SweepSpec.from_dict({"random": {"q1": [2.0, 1.0]}})
    with pytest.raises(ValueError, match="samples must be an integer >= 1"):
        SweepSpec.from_dict({"sweep": {"samples": 0}})
    row = SweepSpec.from_dict({"base": {"controller": "naive"}}).scenarios()[0]
    with pytest.raises(ValueError, match="runs sampled only"):
        method_for(row)
    p = tmp_path / "bad.toml"
    p.write_text("[base]\nball = [5.0, 0.5, 1.0, 0.0]\n")
    with pytest.raises(ValueError, match="outside the table"):
        load_spec(p)


def test_random_sample_r_depends_only_on_seed_and_r():
    def rows(n, seed=5):
        return SweepSpec.from_dict({"sweep": {"seed": seed, "samples": n},
                                    "random": {"q1": [0.5, 2.5], "dq2": [-1.0, 1.0]}}).scenarios()

    a, b = rows(3), rows(7)
    assert [(r["q1"], r["dq2"], r["noise_seed"]) for r in a] == [(r["q1"], r["dq2"], r["noise_seed"]) for r in b[:3]]
    assert all(0.5 <= r["q1"] <= 2.5 and -1.0 <= r["dq2"] <= 1.0 for r in b)
    assert rows(3, seed=6)[0]["q1"] != a[0]["q1"] and len({r["q1"] for r in b}) == 7


# ----------------------------------------------------------- sweep on Dask
SPEC = {
    "sweep": {"seed": 11, "samples": 3, "batch_size": 4},
    "base": {"horizon": 30.0, "points": 301, "copy": [0, 0]},
    "grid": {"restitution": [1.0, 0.9], "sampling_period": [0.0, 0.05]},
    "random": {"ball": [[0.2, 2.8], [0.1, 0.9], [-1.0, 1.0], [-1.0, 1.0]]},
}


@pytest.fixture(scope="module")
def client():
    from billiard_unfolding.studies.engine import local_cluster
    from dask.distributed import Client

    cluster = local_cluster(2)  # 2 worker processes, 1 thread each
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def swept(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    spec = SweepSpec.from_dict(SPEC)
    return spec, out, run_sweep(spec, out, client=client, progress=False)


def _direct(row):
    """Metrics of one row by calling the simulators directly (not through the engine)."""
    tab = Table(3.0, 1.0)
    s = paper_example(copy=(0, 0), q0=np.array([row["q1"], row["q2"]]),
                      dq0=np.array([row["dq1"], row["dq2"]]),
                      reference=FreeBallReference(tab, [1.0, 0.0], [1.0, 0.2]), horizon=30.0, points=301,
                      restitution=row["e"])
    if row["h"] == 0.0:
        r = simulate_exact(s, impacts=False) if row["e"] == 1.0 else simulate_hybrid(s)
    else:
        r = simulate_sampled(s, h=row["h"], seed=row["noise_seed"])
    err = np.linalg.norm(r.q - r.y, axis=1)
    return _t_conv(r.t, err), err[-1], np.abs(r.u).max(), r


def test_sweep_table_matches_direct_calls(swept):
    _, _, run = swept
    t = run.table
    assert list(t["sid"]) == list(range(12)) and (t["error"] == "").all()
    expect = {(1.0, 0.0): "exact", (0.9, 0.0): "hybrid"}
    for _, row in t.iterrows():
        assert row["method"] == expect.get((row["e"], row["h"]), "sampled")
        tc, fe, pu, r = _direct(row)
        assert row["final_error"] == pytest.approx(fe, rel=1e-6, abs=1e-12)
        assert row["peak_u"] == pytest.approx(pu, rel=1e-9)
        if math.isnan(tc):
            assert not row["converged"] and math.isnan(row["t_conv"])
        else:
            assert row["converged"] and row["t_conv"] == pytest.approx(tc, abs=1e-9)
        if row["method"] != "exact":
            assert row["impacts"] == len(r.impacts)
    # the same random initial states at every grid point (paired design)
    assert t.groupby("sample")["q1"].nunique().eq(1).all()
    # e = 1 converges; e = 0.9 keeps an impact-driven error (Remark 3)
    assert t[t["e"] == 1.0]["converged"].all() and not t[t["e"] == 0.9]["converged"].any()
    assert pd.read_parquet(run.path).equals(t)


def test_sweep_is_deterministic(swept, tmp_path):
    spec, _, run = swept
    again = run_sweep(spec, tmp_path / "again", in_process=True, progress=False)
    pd.testing.assert_frame_equal(again.table, run.table)
    rebatched = SweepSpec.from_dict({**SPEC, "sweep": {**SPEC["sweep"], "batch_size": 5}})
    pd.testing.assert_frame_equal(run_sweep(rebatched, tmp_path / "b5", in_process=True,
                                            progress=False).table, run.table)


def test_sweep_resumes_only_missing_batches(swept, client):
    spec, out, run = swept
    parts = sorted((out / "parts").glob("batch-*.parquet"))
    assert len(parts) == 3
    stamps = {p.name: p.stat().st_mtime_ns for p in parts}
    parts[1].unlink()
    again = run_sweep(spec, out, client=client, progress=False)
    assert again.computed == (1,) and again.skipped == (0, 2)
    for p in (parts[0], parts[2]):
        assert p.stat().st_mtime_ns == stamps[p.name]
    pd.testing.assert_frame_equal(again.table, run.table)
    other = SweepSpec.from_dict({**SPEC, "sweep": {**SPEC["sweep"], "seed": 12}})
    with pytest.raises(ValueError, match="different sweep"):
        run_sweep(other, out, client=client, progress=False)


def test_run_scenario_records_failures():
    row = SweepSpec.from_dict({}).scenarios()[0]
    row["L1"] = -1.0
    out = run_scenario(row)
    assert not out["converged"] and "L1" in out["error"] and math.isnan(out["final_error"])


# ---------------------------------------------------------------------- CLI
def test_cli_sweep_and_compare_on_a_running_scheduler(client, tmp_path):
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    spec = tmp_path / "tiny.toml"
    spec.write_text('[sweep]\nseed = 3\nsamples = 2\nbatch_size = 2\n'
                    '[base]\nhorizon = 20.0\nsampling_period = 0.05\ncopy = [0, 0]\n'
                    '[grid]\nrestitution = [1.0, 0.9]\n'
                    '[random]\nq1 = [0.5, 2.5]\n')
    addr = client.scheduler.address
    runner = CliRunner()
    res = runner.invoke(main, ["sweep", str(spec), "--out", str(tmp_path / "s"), "--scheduler", addr,
                               "--no-progress", "--format", "csv"])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(tmp_path / "s" / "results.csv")
    assert len(table) == 4 and (tmp_path / "s" / "convergence_vs_e.png").exists()
    # the printed convergence table: one row per swept e, its counts those of the written table
    printed = {float(ln.split()[0]): ln.split() for ln in res.output.splitlines() if " of " in ln}
    assert sorted(printed) == [0.9, 1.0]
    for e, row in printed.items():  # e, runs, converged "k of n", ...
        runs = table[table["e"] == e]
        assert row[1:5] == [str(len(runs)), str(int(runs["converged"].sum())), "of", str(len(runs))]
    res = runner.invoke(main, ["compare", str(spec), "--out", str(tmp_path / "c"), "--scheduler", addr])
    assert res.exit_code == 0, res.output
    assert "compare: 100%" in res.output and "sweep:" not in res.output  # the progress bar's label
    lines = {ln.split()[0]: ln.split() for ln in res.output.splitlines() if ln.split()}
    assert {"unfolding", "naive", "mirror"} <= set(lines)
    assert lines["unfolding"][1] == "4" and (tmp_path / "c" / "compare.png").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid]\nrestitution = [1.5]\n")
    res = runner.invoke(main, ["sweep", str(bad), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "restitution e must be in (0, 1]" in res.output


def test_cli_compare_robustness_report(client, tmp_path):
    """A spec that varies the noise: compare prints the settled-error table (its numbers are the
    robustness summary of the written table) and draws robustness.png."""
    from billiard_unfolding.cli import main
    from billiard_unfolding.studies.robustness import robustness_summary
    from click.testing import CliRunner

    spec = tmp_path / "noise.toml"
    spec.write_text('[sweep]\nseed = 3\nsamples = 2\nbatch_size = 4\n'
                    '[base]\nhorizon = 15.0\nsampling_period = 0.01\ncopy = [0, 0]\n'
                    '[grid]\nnoise_std = [0.0, 0.05]\nsaturation = [inf, 0.3]\n'
                    '[random]\nq1 = [0.5, 2.5]\n')
    res = CliRunner().invoke(main, ["compare", str(spec), "--out", str(tmp_path / "c"), "--scheduler",
                                    client.scheduler.address, "--no-progress"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c" / "robustness.png").exists()
    rob = robustness_summary(pd.read_parquet(tmp_path / "c" / "results.parquet"))
    row = [ln.split() for ln in res.output.splitlines() if ln.split()[:3] == ["0.05", "5.0%", "none"]]
    assert len(row) == 1
    want = rob[(rob["noise_std"] == 0.05) & np.isinf(rob["saturation"])].set_index("controller")
    got = [float(v) for v in row[0][3:]]
    assert got[0:2] == pytest.approx([want.loc["unfolding", "tail_median"], want.loc["unfolding", "tail_p95"]],
                                     rel=0.06)
    assert "copy-index error, filter" in res.output and "copy-index error, two-sample" in res.output


def test_spec_name_is_the_file_stem_with_random_parameters(tmp_path):
    from billiard_unfolding.studies import load_spec

    p = tmp_path / "my_sweep.toml"
    p.write_text('[sweep]\nsamples = 2\n[random]\nball = [[0.5, 2.5], [0.2, 0.8], [-1, 1], [-1, 1]]\n')
    assert load_spec(p).name == "my_sweep"  # not the last random column (it was "dq2")


def test_sweep_report_is_offline_and_groups_by_the_other_parameter(tmp_path):
    import re

    from billiard_unfolding.studies.plots import plot_convergence_vs
    from billiard_unfolding.studies.report import write_sweep_report

    # e = 1 converges at every h, e = 0.9 never (Remark 3): pooled, the rate would read 50 %
    rows = [{"sid": i, "sample": i % 2, "e": e, "h": h, "q1": 0.5 + i % 2, "method": "sampled", "error": "",
             "converged": e == 1.0, "t_conv": 20.0 + h if e == 1.0 else np.nan,
             "final_error": 1e-9 if e == 1.0 else 0.1}
            for i, (e, h) in enumerate((e, h) for e in (1.0, 0.9) for h in (0.0, 0.05) for _ in range(2))]
    table = pd.DataFrame(rows)
    fig = plot_convergence_vs(table, "h", tmp_path / "convergence_vs_h.png")
    path = write_sweep_report(table, tmp_path, [fig], title="t")
    text = path.read_text()
    assert "http" not in text and "<script" not in text
    srcs = re.findall(r"src='([^']+)'", text)
    assert srcs == ["convergence_vs_h.png"] and all((tmp_path / s).is_file() for s in srcs)
    section = text.split("Against <code>h</code>")[1].split("</table>")[0]
    cells = [re.findall(r"<td>([^<]*)</td>", row) for row in section.split("<tr")[2:]]
    # columns e, h, runs, success_rate, ...: one row per (e, h), never pooled over e
    assert [c[:4] for c in cells] == [["0.9", "0", "2", "0"], ["0.9", "0.05", "2", "0"],
                                      ["1", "0", "2", "1"], ["1", "0.05", "2", "1"]]


TINY = ('[sweep]\nseed = {seed}\nsamples = 2\nbatch_size = 2\n'
        '[base]\nhorizon = 30.0\nsampling_period = 0.05\ncopy = [0, 0]\n'
        '[grid]\nrestitution = [1.0, 0.9]\n'
        '[random]\nq1 = [0.5, 2.5]\n')


def test_cli_sweep_fresh_and_no_plots(client, tmp_path):
    """--no-plots draws nothing; a re-run reuses every part file; another spec in the same
    --out is refused without --fresh and recomputed with it (the table is the new spec's)."""
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    spec, out = tmp_path / "tiny.toml", tmp_path / "s"
    spec.write_text(TINY.format(seed=3))
    args = ["sweep", str(spec), "--out", str(out), "--scheduler", client.scheduler.address, "--no-progress"]
    runner = CliRunner()
    res = runner.invoke(main, [*args, "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "(2 computed, 0 reused" in res.output and not list(out.glob("*.png"))
    first = pd.read_parquet(out / "results.parquet")
    res = runner.invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "(0 computed, 2 reused" in res.output and (out / "convergence_vs_e.png").is_file()
    pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), first)
    spec.write_text(TINY.format(seed=4))
    res = runner.invoke(main, args)
    assert res.exit_code != 0 and "different sweep" in res.output and "--fresh" in res.output
    assert "fresh=True" not in res.output and "--out" in res.output  # in the command line's words
    res = runner.invoke(main, [*args, "--fresh"])
    assert res.exit_code == 0, res.output
    assert "(2 computed, 0 reused" in res.output
    again = pd.read_parquet(out / "results.parquet")
    want = SweepSpec.from_dict({"sweep": {"seed": 4, "samples": 2}, "random": {"q1": [0.5, 2.5]}}).scenarios()
    assert sorted(set(again["q1"])) == sorted({r["q1"] for r in want}) != sorted(set(first["q1"]))


def test_cli_sweep_workers_option_sizes_the_local_cluster(tmp_path, monkeypatch):
    from billiard_unfolding.cli import main
    from billiard_unfolding.studies import engine
    from click.testing import CliRunner

    class Stop(Exception):
        pass

    asked = []

    def spy(workers=2):  # records the size asked for; no second cluster beside the module's
        asked.append(workers)
        raise Stop

    monkeypatch.setattr(engine, "local_cluster", spy)
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY.format(seed=3))
    for n in ("1", "3"):
        res = CliRunner().invoke(main, ["sweep", str(spec), "--out", str(tmp_path / n), "--workers", n,
                                        "--no-progress", "--no-plots"])
        assert isinstance(res.exception, Stop), res.output
    assert asked == [1, 3]


def test_cli_compare_statistics_are_recomputed_from_its_table(client, tmp_path):
    """The printed table and summary.csv: runs, success rate, convergence-time quantiles (a run
    that does not converge counts as never), peak |u| and final error, recomputed here."""
    import math

    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY.format(seed=3))
    out = tmp_path / "c"
    res = CliRunner().invoke(main, ["compare", str(spec), "--out", str(out), "--scheduler", client.scheduler.address,
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    table = pd.read_parquet(out / "results.parquet")
    summary = pd.read_csv(out / "summary.csv").set_index("controller")
    printed = {ln.split()[0]: ln.split() for ln in res.output.splitlines() if ln.split()[:1] in
               (["unfolding"], ["naive"], ["mirror"])}
    assert set(printed) == {"unfolding", "naive", "mirror"}

    def quantile(values, p):  # the smallest value with at least a share p of the values at or below it
        v = sorted(values)
        return v[math.ceil(p * len(v)) - 1]

    for name, g in table.groupby("controller"):
        n = len(g)
        conv = g["converged"].astype(bool).tolist()
        tc = [t if c else math.inf for t, c in zip(g["t_conv"], conv, strict=True)]
        want = {"runs": n, "success_rate": sum(conv) / n, "t_conv_median": quantile(tc, 0.5),
                "t_conv_p95": quantile(tc, 0.95), "peak_u_median": float(np.median(g["peak_u"])),
                "peak_u_max": float(g["peak_u"].max()), "final_error_median": float(np.median(g["final_error"]))}
        assert n == 4
        for k, v in want.items():
            assert summary.loc[name, k] == pytest.approx(v, rel=1e-12), (name, k)
        row = printed[name]
        assert int(row[1]) == n and row[2] == f"{want['success_rate']:.1%}"
        for cell, k in ((row[3], "t_conv_median"), (row[4], "t_conv_p95")):
            assert cell == ("never" if math.isinf(want[k]) else f"{want[k]:.2f}")
        assert float(row[5]) == pytest.approx(want["peak_u_median"], abs=5e-4)
        assert float(row[6]) == pytest.approx(want["peak_u_max"], abs=5e-4)
        assert float(row[7]) == pytest.approx(want["final_error_median"], rel=1e-2)
    assert summary.loc["unfolding", "success_rate"] > 0  # something converged, so the quantiles were exercised


def test_the_table_columns_of_the_spec_keys_restitution_and_sampling_period():
    from billiard_unfolding.studies.cli import TABLE_COLUMNS

    rows = SweepSpec.from_dict({"grid": {"restitution": [0.9], "sampling_period": [0.05]}}).scenarios()
    assert TABLE_COLUMNS == {"restitution": "e", "sampling_period": "h"}
    assert {TABLE_COLUMNS["restitution"]: 0.9, TABLE_COLUMNS["sampling_period"]: 0.05}.items() <= rows[0].items()
    short = SweepSpec.from_dict({"grid": {"e": [0.9], "h": [0.05]}}).scenarios()
    assert short == rows  # the spec takes the table's names too


def test_cli_compare_runs_the_compensations_beside_the_controllers(client, tmp_path):
    """A spec that names compensations: the unfolding controller runs with each and without, the
    naive and mirror controllers without; each row is the sampled run of its own scenario."""
    from billiard_unfolding.cli import main
    from billiard_unfolding.studies import simulate_sampled
    from billiard_unfolding.studies.engine import build_scenario
    from click.testing import CliRunner

    spec = tmp_path / "comp.toml"
    spec.write_text('[sweep]\nseed = 2\nsamples = 2\nbatch_size = 2\n'
                    '[base]\nhorizon = 30.0\nsampling_period = 0.05\ncopy = [0, 0]\nrestitution = 0.85\n'
                    '[grid]\ncompensation = ["known", "learned"]\n[random]\nq1 = [0.5, 2.5]\n')
    out = tmp_path / "c"
    res = CliRunner().invoke(main, ["compare", str(spec), "--out", str(out), "--scheduler", client.scheduler.address,
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    table = pd.read_parquet(out / "results.parquet")
    pairs = set(zip(table["controller"], table["compensation"], strict=True))
    assert pairs == {("unfolding", "none"), ("unfolding", "known"), ("unfolding", "learned"), ("naive", "none"),
                     ("mirror", "none")}
    summary = pd.read_csv(out / "summary.csv").set_index("controller")
    assert set(summary.index) == {"unfolding", "unfolding+known", "unfolding+learned", "naive", "mirror"}
    assert "unfolding+learned" in res.output
    for _, row in table[table["controller"] == "unfolding"].iterrows():
        want = simulate_sampled(build_scenario(row.to_dict()), h=0.05)
        assert row["final_error"] == pytest.approx(want.tracking_error[-1], rel=1e-9)
    med = table.groupby("compensation")["final_error"].median()
    assert med["known"] < med["none"] / 5 and med["learned"] < med["none"] / 5   # the losses rejected
    from billiard_unfolding.studies.cli import _with_controllers
    from billiard_unfolding.studies.spec import SweepSpec

    with pytest.raises(ValueError, match="give compensation alone"):
        _with_controllers(SweepSpec(grid={("compensation", "e"): [("known", 0.9)]}))


def test_compare_default_set_takes_restitution_and_compensations():
    from billiard_unfolding.studies.cli import compare_spec

    rows = compare_spec(samples=2, restitution=0.9, compensation=("learned",)).scenarios()
    assert {(r["controller"], r["compensation"]) for r in rows} == {
        ("unfolding", "none"), ("unfolding", "learned"), ("naive", "none"), ("mirror", "none")}
    assert {r["e"] for r in rows} == {0.9} and len(rows) == 8
    assert {(r["controller"], r["compensation"]) for r in compare_spec(samples=1).scenarios()} == {
        ("unfolding", "none"), ("naive", "none"), ("mirror", "none")}
