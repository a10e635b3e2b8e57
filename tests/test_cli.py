"""The command line: CSV columns, NPZ contents, summaries and clear errors."""

import numpy as np
import pytest
from billiard_unfolding import CSV_COLUMNS, paper_example, simulate
from billiard_unfolding.cli import main
from click.testing import CliRunner


def test_simulate_csv_matches_library(tmp_path):
    out = tmp_path / "run.csv"
    res = CliRunner().invoke(main, ["simulate", "--horizon", "10", "--points", "101", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "impacts" in res.output and "final |q - y|" in res.output and "time taken" in res.output
    header = out.read_text().splitlines()[0]
    assert header == ",".join(CSV_COLUMNS)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (101, 17)
    ref = simulate(paper_example(horizon=10.0, points=101), method="exact")
    cols = {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}
    np.testing.assert_allclose(cols["qinf1"], ref.q_inf[:, 0], atol=1e-8)
    np.testing.assert_allclose(cols["yinf2"], 0.2 * cols["t"], atol=1e-12)
    np.testing.assert_allclose(cols["u2"], ref.u[:, 1], atol=1e-7)


def test_simulate_npz_exact(tmp_path):
    out = tmp_path / "run.npz"
    res = CliRunner().invoke(main, ["simulate", "--method", "exact", "--horizon", "5", "--points", "51",
                                    "--table", "2", "1", "--ball", "0.5", "0.5", "1", "0", "--copy", "0", "0",
                                    "--out", str(out)])
    assert res.exit_code == 0, res.output
    with np.load(out) as z:
        assert z["q"].shape == (51, 2) and z["impacts"].shape[1] == 6
        assert np.all((z["q"] >= 0) & (z["q"] <= [2, 1]))


def test_bad_options_are_named():
    r = CliRunner().invoke(main, ["simulate", "--restitution", "1.5"])
    assert r.exit_code == 2 and "restitution e must be in (0, 1]" in r.output
    r = CliRunner().invoke(main, ["simulate", "--ball", "5", "0", "0", "0"])
    assert r.exit_code == 2 and "outside the table" in r.output
    r = CliRunner().invoke(main, ["simulate", "--controller-gains", "1", "0", "1", "1"])
    assert r.exit_code == 2 and "gain k12" in r.output
    r = CliRunner().invoke(main, ["simulate", "--out", "run.txt", "--horizon", "1", "--points", "3"])
    assert r.exit_code == 2 and ".csv or .npz" in r.output
    r = CliRunner().invoke(main, ["simulate", "--horizon", "-1"])
    assert r.exit_code == 2 and "horizon" in r.output


def test_help_lists_options():
    r = CliRunner().invoke(main, ["simulate", "--help"])
    for opt in ("--table", "--ball", "--reference", "--observer-gains", "--controller-gains", "--observer",
                "--horizon", "--points", "--method", "--restitution", "--out"):
        assert opt in r.output


def test_user_ball_starts_in_p00_and_summary_says_so(tmp_path):
    """A ball given with --ball starts in P_00 (Theorem 1), not in the paper example's copy (0, 2)."""
    from billiard_unfolding import FreeBallReference, Scenario, Table

    out = tmp_path / "run.csv"
    args = ["simulate", "--method", "exact", "--table", "2.5", "1.7", "--ball", "0.3", "1.2", "0.9", "-0.7",
            "--horizon", "5", "--points", "51", "--out", str(out)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert "start copy        P_{0,0}" in res.output and "q_inf(0) = (0.3, 1.2)" in res.output
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    cols = {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}
    assert (cols["qinf1"][0], cols["qinf2"][0]) == (0.3, 1.2)
    # the run is the one of an explicitly built scenario in P_00 with the paper's reference and gains
    tab = Table(2.5, 1.7)
    ref = simulate(Scenario(tab, FreeBallReference(tab, [1.0, 0.0], [1.0, 0.2]), q0=[0.3, 1.2], dq0=[0.9, -0.7],
                            horizon=5.0, points=51), method="exact")
    np.testing.assert_allclose(cols["qinf2"], ref.q_inf[:, 1], atol=1e-12)
    # --copy moves it: q_inf(0) = (2 L1 - q1, q2) in P_{1,0}
    res = CliRunner().invoke(main, [*args, "--copy", "1", "0"])
    assert res.exit_code == 0, res.output
    assert "P_{1,0}" in res.output and "q_inf(0) = (4.7, 1.2)" in res.output


def test_default_is_the_named_paper_scenario():
    res = CliRunner().invoke(main, ["simulate", "--method", "exact", "--horizon", "2", "--points", "3"])
    assert res.exit_code == 0, res.output
    assert "start copy        P_{0,2}" in res.output and "q_inf(0) = (1, 2)" in res.output
    res = CliRunner().invoke(main, ["simulate", "--method", "exact", "--horizon", "2", "--points", "3",
                                    "--scenario", "paper-p00"])
    assert "start copy        P_{0,0}" in res.output and "q_inf(0) = (1, 0)" in res.output
    res = CliRunner().invoke(main, ["simulate", "--scenario", "nope"])
    assert res.exit_code == 2 and "paper-axis-gains" in res.output


def test_casadi_event_note_at_most_once_per_process():
    """CasADi prints "Event support is experimental" per integrator built; the console sees it once
    (CVODES builds them: the engine of a run without the compiled loop)."""
    import subprocess
    import sys

    code = ("from billiard_unfolding import paper_example, simulate\n"
            "for e, T in ((1.0, 3.0), (0.9, 4.0), (0.8, 30.0)):\n"
            "    simulate(paper_example(horizon=T, points=31, restitution=e), engine='cvodes')\n"
            "from billiard_unfolding.hybrid import driver\n"
            "print(driver._chunk_integrator.cache_info().currsize)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(p.stdout.split()[-1]) >= 3  # several integrators were built
    assert p.stderr.count("Event support is experimental") == 1, p.stderr


def _columns(path):
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}


def test_simulate_options_reach_the_run(tmp_path):
    """Every scenario option non-default; the CSV checked against values computed here: the
    reference line, q_inf(0) in the copy given, the observer start, and the errors following
    Theorem 2 with the gains given (a gain or an option dropped on the way changes them)."""
    from analytic import law4_matrix
    from scipy.linalg import expm

    out, fig = tmp_path / "run.csv", tmp_path / "run.png"
    L, ball, copy = (2.5, 1.7), (0.3, 1.2, 0.9, -0.7), (1, -1)
    ref, obs = (0.4, 1.1, -0.6, 0.35), (5.0, -0.5, 0.2, 0.3)
    lg, kg = (1.5, 2.0, 2.5, 1.2), (2.0, 1.5, 1.8, 2.2)
    res = CliRunner().invoke(main, [
        "simulate", "--method", "exact", "--table", *map(str, L), "--ball", *map(str, ball), "--copy", *map(str, copy),
        "--reference", *map(str, ref), "--observer-gains", *map(str, lg), "--controller-gains", *map(str, kg),
        "--observer", *map(str, obs), "--horizon", "8", "--points", "81", "--out", str(out), "--figure", str(fig)])
    assert res.exit_code == 0, res.output
    c = _columns(out)
    t = c["t"]
    assert t[-1] == 8.0 and len(t) == 81
    np.testing.assert_allclose(c["yinf1"], ref[0] + ref[2] * t, atol=1e-12)
    np.testing.assert_allclose(c["yinf2"], ref[1] + ref[3] * t, atol=1e-12)
    # copy (1, -1): q_inf = (2 L1 - q1, -q2) and dq_inf = (-dq1, -dq2)
    assert (c["qinf1"][0], c["qinf2"][0]) == pytest.approx((2 * L[0] - ball[0], -ball[1]), abs=1e-12)
    assert (c["qhat1"][0], c["qhat2"][0], c["vhat1"][0], c["vhat2"][0]) == obs
    for j in (0, 1):
        q, dq = c[f"qinf{j + 1}"], c[f"dq{j + 1}"]
        sigma = np.where(np.floor(q / L[j]) % 2 == 0, 1.0, -1.0)
        E = np.column_stack([q - c[f"yinf{j + 1}"], sigma * dq - ref[2 + j], q - c[f"qhat{j + 1}"],
                             sigma * dq - c[f"vhat{j + 1}"]])
        A = law4_matrix(lg[2 * j], lg[2 * j + 1], kg[2 * j], kg[2 * j + 1])
        pred = np.array([expm(A * tt) @ E[0] for tt in t])
        np.testing.assert_allclose(E, pred, atol=1e-9)
    # the figure: a PNG image, drawn (not blank)
    import matplotlib.image as mpimg

    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(fig)
    assert img.shape[0] > 200 and img.shape[1] > 200 and img.std() > 0.05
    assert f"wrote {fig}" in res.output


def test_simulate_restitution_option_reaches_the_hybrid_run(tmp_path):
    """--restitution 0.7: every impact in the NPZ rebounds with v_n -> -0.7 v_n."""
    out = tmp_path / "run.npz"
    res = CliRunner().invoke(main, ["simulate", "--restitution", "0.7", "--horizon", "15", "--points", "151",
                                    "--out", str(out)])
    assert res.exit_code == 0, res.output
    with np.load(out) as z:
        imp = z["impacts"]
    bouncing = imp[np.any(imp[:, 4:6] != 0, axis=1)]  # not the entries into resting contact
    assert len(bouncing) >= 4
    for _, edge, *v in bouncing:
        j = int(edge) // 2  # L, R: axis 1; B, T: axis 2 (edge 0..3 = L, R, B, T, the face order)
        assert v[2 + j] == pytest.approx(-0.7 * v[j], abs=1e-6)
        assert v[3 - j] == pytest.approx(v[1 - j], abs=1e-6)


def _commands(cmd, path=()):
    yield path, cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, (*path, name))


def test_every_subcommand_help_ends_with_examples_that_use_its_own_options():
    import shlex

    seen = 0
    for path, _cmd in _commands(main):
        if not path:
            continue
        res = CliRunner().invoke(main, [*path, "--help"])
        assert res.exit_code == 0, res.output
        help_text = res.output
        assert "Examples:" in help_text, path
        examples = help_text.split("Examples:", 1)[1].strip().splitlines()
        for line in examples:
            argv = shlex.split(line)
            assert argv[:1 + len(path)] == ["billiard-unfolding", *path], line
            target, rest = main, argv[1:]
            while rest and rest[0] in getattr(target, "commands", {}):  # the command the line runs
                target, rest = target.commands[rest[0]], rest[1:]
            assert not hasattr(target, "commands"), line
            opts = {o for p in target.params for o in (*p.opts, *p.secondary_opts)}
            unknown = [a for a in argv if a.startswith("--") and a not in opts]
            assert not unknown, (line, unknown)
            seen += 1
    assert seen >= 10



def test_verify_shapes_reports_each_claim_as_it_is_checked_and_names_no_tracker():
    from billiard_unfolding.derivations import run_shape_claims

    res = CliRunner().invoke(main, ["verify", "--shapes", "--only", "box3_group", "--only", "right_isosceles_group"])
    assert res.exit_code == 0, res.output
    want = {r.id: r for r in run_shape_claims(only=["box3_group", "right_isosceles_group"])}
    assert "checking 2 claims of the tables beyond the rectangle" in res.stderr
    for k, cid in enumerate(["box3_group", "right_isosceles_group"], 1):
        assert f"[{k}/2] {cid}: {want[cid].verdict} (" in res.stderr
        assert want[cid].equation in res.stdout and "issue" not in want[cid].equation
