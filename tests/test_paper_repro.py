"""The paper's figures: every script runs, and the numbers behind them match independent values."""

import json

import numpy as np
import pytest
from billiard_unfolding import Gains, Table, paper_example, simulate
from billiard_unfolding.cli import main as cli_main
from billiard_unfolding.figures_data import (
    decay_fit,
    error_polynomial_power,
    paper_line,
    reflection_example,
    unfold_line,
)
from billiard_unfolding.repro import FIGURES, load_figure, write_report
from click.testing import CliRunner


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """One run of ``billiard-unfolding reproduce`` (defaults: the faithful figures)."""
    out = tmp_path_factory.mktemp("paper")
    res = CliRunner().invoke(cli_main, ["reproduce", "--out", str(out)])
    assert res.exit_code == 0, res.output
    report = json.loads((out / "report.json").read_text())
    return out, res.output, {f["name"]: f for f in report["figures"]}, report


def _numbers(reproduced, name):
    return reproduced[2][name]["numbers"]


# ------------------------------------------------------------------ files, report
def test_every_figure_has_png_and_pdf_named_after_its_script(reproduced):
    out, output, figs, _ = reproduced
    assert list(figs) == list(FIGURES)
    for name in FIGURES:
        png, pdf = out / f"{name}.png", out / f"{name}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 5_000
        assert f"{name}.png" in figs[name]["files"]
        assert f"] {figs[name]['figure']}: {name} -> " in output  # one progress line per figure


def test_report_html_lists_each_figure_with_caption_and_numbers(reproduced):
    out, _, figs, report = reproduced
    html = (out / "report.html").read_text()
    for name, f in figs.items():
        assert f"<img src='{name}.png'" in html
        assert f["caption"][:40].replace("'", "&#x27;") in html
    assert "Errata (derivations)" in html
    assert report["errata"] is not None, report["errata_note"]  # the derivations are part of the package
    assert len(report["errata"]) >= 15 and all(c["verdict"] in ("holds", "fails") for c in report["errata"])
    assert "torus_geodesic" in html


def test_report_without_derivations_says_so(tmp_path):
    res = [{"name": "fig1_reflection", "figure": "Fig. 1", "caption": "c", "parameters": {}, "numbers": {},
            "files": [], "seconds": 0.0}]
    path = write_report(tmp_path, res, None, "billiard_unfolding.derivations is not available")
    assert "is not available" in path.read_text()
    assert json.loads((tmp_path / "report.json").read_text())["errata"] is None


def test_unknown_figure_name_is_refused():
    with pytest.raises(ValueError, match=r"unknown figure 'fig9'.*fig1_reflection"):
        load_figure("fig9")


# ---------------------------------------------------------------------- Fig. 1
def test_fig1_angles_equal_the_analytic_angle(reproduced):
    n = _numbers(reproduced, "fig1_reflection")
    # ball from (0.5, 0.1) with velocity (1, 0.6) hits the top edge q2 = 1 at t = 0.9 / 0.6
    assert n["edge"] == "T" and n["impact time"] == pytest.approx(1.5, abs=1e-9)
    expected = np.degrees(np.arctan2(1.0, 0.6))  # angle of the velocity with the edge normal
    assert n["incidence (deg)"] == pytest.approx(expected, abs=1e-6)
    assert n["reflection (deg)"] == pytest.approx(expected, abs=1e-6)
    assert n["v after"] == pytest.approx([1.0, -0.6], abs=1e-9)


def test_reflection_example_refuses_a_run_without_impact():
    with pytest.raises(ValueError, match="hits no edge"):
        reflection_example(t_end=0.5, points=11)


# ------------------------------------------------------------------ Figs. 2 and 3
def _analytic_impacts(L, y0, v, t_end):
    """Crossings t = (k L_j - y0_j) / v_j of the straight line, with the edge of P they fold to."""
    out = []
    for j in (0, 1):
        for k in range(-10, 40):
            t = (k * L[j] - y0[j]) / v[j]
            if 0 < t <= t_end:
                out.append((t, ("LR", "BT")[j][k % 2]))
    return sorted(out)


def test_fig2_fig3_impacts_match_the_analytic_crossing_times(reproduced):
    u = paper_line()
    expected = _analytic_impacts((3.0, 1.0), (1.0, 0.0), (1.0, 0.3), u.t_end)
    assert len(expected) == 5
    n2 = _numbers(reproduced, "fig2_reflected_tables")
    assert n2["impact count"] == 5
    assert n2["impact times"] == pytest.approx([t for t, _ in expected], abs=1e-11)
    assert n2["walls (in P)"] == "".join(w for _, w in expected)
    assert [t for t, _ in u.impacts] == pytest.approx([t for t, _ in expected], abs=1e-14)


def test_fig2_tables_are_labelled_as_in_the_paper():
    u = paper_line()
    # A; B reflected about A's right edge; C about B's top; E about C's right (its left in P) ...
    want = {(0, 0): "A", (1, 0): "B", (1, 1): "C", (0, 1): "D", (2, 1): "E", (2, 2): "F", (3, 2): "G"}
    assert u.labels == want
    assert [u.labels[c] for c in u.copies] == list("ABCEFG")


def test_fig3_segments_are_the_folded_line_with_ends_on_the_edges(reproduced):
    u = paper_line()
    segs = u.segments_in_table()
    assert len(segs) == 6 and _numbers(reproduced, "fig3_unfolding")["segments in P"] == 6
    assert _numbers(reproduced, "fig3_unfolding")["segments per copy"] == {
        "A": 6, "B": 5, "C": 4, "E": 3, "F": 2, "G": 1}
    edge = {"R": (0, 3.0), "L": (0, 0.0), "T": (1, 1.0), "B": (1, 0.0)}
    for k, (_, w) in enumerate(u.impacts):
        ax, val = edge[w]
        assert segs[k][1, ax] == pytest.approx(val, abs=1e-12)  # segment k ends on the wall hit
        np.testing.assert_allclose(segs[k][1], segs[k + 1][0], atol=1e-12)  # and the path is continuous
    # each segment is straight with the velocity reflected by the walls hit so far
    v = np.array([1.0, 0.3])
    for k, s in enumerate(segs):
        d = (s[1] - s[0]) / (u.breaks[k + 1] - u.breaks[k])
        np.testing.assert_allclose(d, v, atol=1e-12)
        if k < len(u.impacts):
            v = v * (np.array([-1, 1]) if u.impacts[k][1] in "RL" else np.array([1, -1]))


def test_unfold_line_refuses_a_corner_hit():
    # the Section 5 reference itself goes through the corner (3, 1) at t = 5
    with pytest.raises(ValueError, match="corner"):
        unfold_line(Table(3, 1), [1, 0], [1, 0.2], 6.0)


# ---------------------------------------------------------------------- Fig. 4
def test_fig4_dashed_segments_join_opposite_edges_of_P4():
    u = paper_line()
    pieces, jumps = u.four_table()
    W = np.array([6.0, 2.0])
    assert len(jumps) == 2
    for p_out, p_in, ax in jumps:
        assert p_out[ax] == pytest.approx(W[ax]) and p_in[ax] == pytest.approx(0.0)
        assert p_out[1 - ax] == pytest.approx(p_in[1 - ax])
    for p in pieces:
        assert np.all(p >= -1e-12) and np.all(p <= W + 1e-12)
    moves = u.four_translations()
    assert {k: (v[0], v[1].tolist()) for k, v in moves.items()} == {
        "E": ("D", [-6.0, 0.0]), "F": ("A", [-6.0, -2.0]), "G": ("B", [-6.0, -2.0])}


# ---------------------------------------------------------------------- Fig. 5
def test_fig5_curve_lies_on_the_torus(reproduced):
    n = _numbers(reproduced, "fig5_torus")
    assert n["max |implicit torus equation| on curve"] < 1e-12
    assert n["max |map(q_inf) - map(mod(q_inf, 2L))|"] < 1e-12
    p = reproduced[2]["fig5_torus"]["parameters"]
    assert p["R"] == pytest.approx(3 / (2 * np.pi)) and p["r"] == pytest.approx(1 / (2 * np.pi))


# ---------------------------------------------------------------------- Fig. 6
def test_section5_reference_is_the_printed_straight_line():
    s = paper_example()
    t = np.linspace(0, 100, 11)
    np.testing.assert_allclose(s.reference.y_inf(t), np.column_stack([t + 1, 0.2 * t]), atol=1e-13)
    r = simulate(s.replace(horizon=10.0, points=11), method="exact", impacts=False)
    np.testing.assert_allclose(r.y_inf, np.column_stack([r.t + 1, 0.2 * r.t]), atol=1e-13)


def test_fig6_measured_decay_rate_matches_the_eigenvalues(reproduced):
    n = _numbers(reproduced, "fig6_closed_loop")
    # all gains 1: every factor is s^2 + s + 1, roots -1/2 +- i sqrt(3)/2
    assert n["predicted decay rate"] == pytest.approx(0.5, abs=1e-9)
    assert abs(n["measured rate, tracking (t^m corrected)"] - 0.5) < 0.05
    assert abs(n["measured rate, estimation"] - 0.5) < 0.05
    for measured, predicted, _ in n["other readings (tracking rate measured / predicted)"].values():
        assert abs(measured - predicted) < 0.1 * predicted
    assert n["final tracking error in P (hybrid)"] < 1e-9
    # the hybrid model's events and the closed form's lattice crossings count the same impacts
    assert n["impacts (hybrid)"] == n["impacts (closed form: lattice crossings of q_inf on the grid)"]


def test_fig6_script_with_a_shorter_horizon(tmp_path):
    res = load_figure("fig6_closed_loop").main(tmp_path, horizon=60.0, points=601)
    for f in ("fig6_closed_loop", "fig6_closed_loop_readings"):
        assert (tmp_path / f"{f}.png").stat().st_size > 10_000
        assert (tmp_path / f"{f}.pdf").stat().st_size > 5_000
    n = res["numbers"]
    assert abs(n["measured rate, tracking (t^m corrected)"] - n["predicted decay rate"]) < 0.05


def test_decay_fit_recovers_a_known_envelope():
    t = np.linspace(0, 80, 4001)
    a, w = 0.3, 1.3
    e = t * np.exp(-a * t) * np.abs(np.sin(w * t + 0.4)) + 1e-17
    assert decay_fit(t, e, power=1, block=np.pi / w)["rate"] == pytest.approx(a, rel=0.01)
    assert decay_fit(t, np.exp(-a * t), block=1.0)["rate"] == pytest.approx(a, rel=1e-9)
    with pytest.raises(ValueError, match="fewer than 3"):
        decay_fit(t[:10], e[:10])


def test_error_polynomial_power_counts_repeated_poles():
    assert error_polynomial_power(Gains()) == 1  # (s^2 + s + 1)^2
    assert error_polynomial_power(Gains(), "estimation") == 0
    # observer s^2 + s + 1 (simple dominant root -1/2), controller (s + 1)^2 (faster): power 0
    assert error_polynomial_power(Gains((1, 1, 1, 1), (2, 1, 2, 1))) == 0
    # everything (s + 1)^2: a fourfold root -1 per axis
    assert error_polynomial_power(Gains((2, 1, 2, 1), (2, 1, 2, 1))) == 3


def test_reproduce_without_the_scripts_folder_fails_clearly(tmp_path, monkeypatch):
    import billiard_unfolding.repro as repro

    monkeypatch.setattr(repro, "SCRIPTS_PACKAGE", "billiard_unfolding._no_such_scripts")
    res = CliRunner().invoke(cli_main, ["reproduce", "--out", str(tmp_path / "out")])
    assert res.exit_code == 1
    assert "the figure scripts are not installed" in res.output and "reinstall" in res.output
