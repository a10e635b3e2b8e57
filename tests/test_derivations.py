"""The SymPy claims of the paper and the forms the numeric code is checked against."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from billiard_unfolding import FreeBallReference, Table
from billiard_unfolding import torus as ntorus
from billiard_unfolding.cli import main as cli_main
from billiard_unfolding.controller import error_dynamics_matrix
from billiard_unfolding.derivations import (
    CLAIM_IDS,
    GROUPS,
    VERDICTS,
    ClaimResult,
    corrected_inputs,
    forms,
    run_claims,
)
from billiard_unfolding.derivations import torus as dtorus
from billiard_unfolding.derivations import unfolding as dunfolding
from billiard_unfolding.derivations.errata import END, START, errata_markdown
from billiard_unfolding.derivations.error_dynamics import GAINS, error_matrix
from billiard_unfolding.torus import torus_implicit, torus_inverse, torus_map
from click.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]

#: what the symbolic checks prove (a claim whose check disagrees raises or flips)
EXPECTED = {
    "edges": "fails",
    "impact_law": "holds",
    "sigma_dynamics": "holds",
    "theorem1_bijection": "holds",
    "reflection_matrices": "fails",
    "theorem2_error_dynamics": "holds",
    "four_table_map": "holds",
    "four_to_table_map": "fails",
    "torus_map": "holds",
    "lemma1_implicit": "fails",
    "lemma2_local_bijection": "holds",
    "prop1_global_bijection": "holds",
    "prop1_inverse": "fails",
    "torus_geodesic": "fails",
    "example_data": "fails",
}


@pytest.fixture(scope="module")
def results() -> dict[str, ClaimResult]:
    return {r.id: r for r in run_claims()}


# -------------------------------------------------------------------- verdicts
def test_every_claim_runs_in_paper_order(results):
    assert list(results) == list(CLAIM_IDS) == list(EXPECTED)
    assert sorted(i for ids in GROUPS.values() for i in ids) == sorted(CLAIM_IDS)
    assert all(r.verdict in VERDICTS for r in results.values())


@pytest.mark.parametrize("cid", CLAIM_IDS)
def test_verdict(results, cid):
    r = results[cid]
    assert r.verdict == EXPECTED[cid], r.evidence
    assert r.statement and r.evidence and r.equation
    if r.verdict == "holds":
        assert r.residual == "0"
        assert r.correction is None
    else:
        assert r.correction and r.correction_verified is True
        cx = r.counterexample
        assert {"point", "printed", "expected", "note"} <= set(cx)
        assert cx["printed"] != cx["expected"]


def test_claim_result_rejects_bad_input():
    with pytest.raises(ValueError, match="verdict must be one of"):
        ClaimResult("x", "(1)", "s", "maybe", "e")
    with pytest.raises(ValueError, match="needs a correction"):
        ClaimResult("x", "(1)", "s", "fails", "e")
    with pytest.raises(ValueError, match="unknown claim id"):
        run_claims(only=["nope"])


# ------------------------------------------- counterexamples, re-evaluated numerically
def test_edges_counterexample(results):
    cx = results["edges"].counterexample
    L1, L2 = cx["point"]["L1"], cx["point"]["L2"]
    q1, q2 = cx["point"]["q"]
    printed = [q1 == L1, q2 == L2, q1 == 0.0, q1 == 0.0]  # R, T, L, B as printed
    corrected = [q1 == L1, q2 == L2, q1 == 0.0, q2 == 0.0]
    assert Table(L1, L2).contains([q1, q2]) and not any(printed) and corrected[3]


def test_reflection_counterexample(results):
    cx = results["reflection_matrices"].counterexample
    L1, L2 = cx["point"]["L1"], cx["point"]["L2"]
    tab = Table(L1, L2)
    ref = FreeBallReference(tab, [1.0, 0.0], [1.0, 0.2])
    # first impact, by hand: x reaches L1 at (L1 - 1)/1 = 2 before y reaches L2 at (L2 - 0)/0.2 = 5
    tau, wall = (L1 - 1.0) / 1.0, "R"
    assert tau < (L2 - 0.0) / 0.2
    assert (tau, wall) == (cx["point"]["tau_1"], cx["point"]["wall"])
    A_R_printed = np.array([[-1.0, 0, L1], [0, 1, 0], [0, 0, 1]])
    A_R = np.array([[-1.0, 0, 2 * L1], [0, 1, 0], [0, 0, 1]])
    y_tau = np.array([1.0 + tau, 0.2 * tau, 1.0])   # the ball reaches the edge q1 = L1 = 3
    assert np.allclose(y_tau[:2], ref.y(tau))
    before = y_tau[:2]                                # y_inf = y0 + v t before the first impact
    assert np.allclose((A_R_printed @ y_tau)[:2], cx["printed"])
    assert np.linalg.norm((A_R_printed @ y_tau)[:2] - before) > 1.0   # jump: not continuous
    assert np.allclose((A_R @ y_tau)[:2], before, atol=1e-12)         # corrected: continuous


def test_corrected_recursion_is_c1_at_impacts():
    """With M_k = M_{k-1} A_{w_k} a free ball unfolds to its straight line: C^1 at every impact."""
    tab = Table(2.0, 1.3)
    ref = FreeBallReference(tab, [0.4, 1.1], [-0.7, 1.9])
    imp = ref.impacts(15.0)
    eps = 1e-7
    taus = np.array([tau for tau, _ in imp])
    t = np.concatenate([taus - eps, taus + eps])
    y_inf = dunfolding.unfold_recursion(
        t, ref.y(t), imp, lambda w: np.array(forms.A_reflection(w, tab.L1, tab.L2), dtype=float))
    n = len(taus)
    jump = y_inf[n:] - y_inf[:n]
    assert np.allclose(jump, 2 * eps * ref.velocity, atol=1e-9)  # continuous, slope v on both sides
    printed = dunfolding.unfold_recursion(
        t, ref.y(t), imp, lambda w: np.array(forms.A_printed(w, tab.L1, tab.L2), dtype=float), "left")
    assert np.max(np.abs(printed[n:] - printed[:n])) > 0.5


def test_four_to_table_counterexample(results):
    cx = results["four_to_table_map"].counterexample
    L1, L2 = cx["point"]["L1"], cx["point"]["L2"]
    tab = Table(L1, L2)
    q4 = np.array(cx["point"]["q4"])
    A_R_printed = np.array([[-1.0, 0, L1], [0, 1, 0], [0, 0, 1]])
    printed = (np.linalg.inv(A_R_printed) @ [*q4, 1.0])[:2]
    assert np.allclose(printed, cx["printed"]) and not tab.contains(printed)
    assert np.allclose(tab.four_to_table(q4), cx["expected"]) and tab.contains(tab.four_to_table(q4))
    # a point of P01 meets none of the printed cases (the last one is an empty set)
    p = (1.0, 1.5)

    def inside(j1, j2):
        return j1 * L1 <= p[0] <= (j1 + 1) * L1 and j2 * L2 <= p[1] <= (j2 + 1) * L2

    cases = [inside(0, 0), inside(1, 0) and not inside(0, 0),
             inside(1, 1) and not (inside(0, 0) or inside(1, 0)),
             inside(1, 0) and not (inside(0, 0) or inside(1, 0) or inside(1, 1))]
    assert not any(cases)


def _g_printed(x, y, z, R, r):
    return (x**4 + 2 * x**2 * y**2 + 2 * x**2 * z**2 + (-2 * R**2 - 2 * r**2) * x**2 + y**4 + r**4
            + 2 * y**2 * z**2 + (R**2 - 2 * r**2 - 2) * y**2 + z**4 + (2 * R**2 - 2 * r**2) * z**2
            + R**4 - 2 * R**2 * r**2)


def test_lemma1_counterexample(results):
    cx = results["lemma1_implicit"].counterexample
    tab = Table(cx["point"]["L1"], cx["point"]["L2"])
    xyz = torus_map(tab, cx["point"]["q"])
    R, r = tab.L1 / (2 * np.pi), tab.L2 / (2 * np.pi)
    assert np.allclose(xyz, cx["point"]["xyz"])
    assert abs(torus_implicit(tab, xyz)) < 1e-12
    assert abs(_g_printed(*xyz, R, r) - cx["printed"]) < 1e-12 and abs(cx["printed"]) > 1e-2
    # the corrected g vanishes on the whole image, the printed one nowhere with y != 0
    q = np.random.default_rng(1).uniform([0, 0], [2 * tab.L1, 2 * tab.L2], size=(500, 2))
    pts = torus_map(tab, q)
    assert np.max(np.abs(torus_implicit(tab, pts))) < 1e-12
    away = np.abs(pts[:, 1]) > 0.05
    assert np.all(np.abs(_g_printed(*pts[away].T, R, r)) > 1e-4)


def test_prop1_inverse_counterexample(results):
    cx = results["prop1_inverse"].counterexample
    L1, L2 = cx["point"]["L1"], cx["point"]["L2"]
    tab = Table(L1, L2)
    x, y, z = torus_map(tab, cx["point"]["q"])
    R, r = L1 / (2 * np.pi), L2 / (2 * np.pi)
    S = x**2 + y**2 + z**2
    c2, s2 = (S - R**2 - r**2) / (2 * r * R), z / r
    c1, s1 = 2 * R * x / (R**2 - r**2 + S), 2 * R * y / (R**2 - r**2 + S)
    printed = [L1 / np.pi * np.arctan2(s1, c1), L2 / np.pi * np.arctan2(s2, c2)]
    assert np.allclose(printed, cx["printed"]) and not np.allclose(printed, cx["expected"])
    assert np.allclose(torus_inverse(tab, [x, y, z]), cx["expected"], atol=1e-12)


def _geodesic_curvature(tab, q0, v, t, h=1e-4):
    """Geodesic curvature of X(q0 + v t) by central differences in R^3."""
    def X(tt):
        return torus_map(tab, np.asarray(q0) + np.asarray(v) * tt)
    d1 = (X(t + h) - X(t - h)) / (2 * h)
    d2 = (X(t + h) - 2 * X(t) + X(t - h)) / h**2
    eps = 1e-6
    q = np.asarray(q0) + np.asarray(v) * t
    e1, e2 = np.array([eps, 0.0]), np.array([0.0, eps])
    n = np.cross(torus_map(tab, q + e1) - torus_map(tab, q - e1),
                 torus_map(tab, q + e2) - torus_map(tab, q - e2))
    n /= np.linalg.norm(n)
    return float(np.dot(np.cross(d1, d2), n) / np.linalg.norm(d1) ** 3)


def test_geodesic_counterexample(results):
    cx = results["torus_geodesic"].counterexample
    p = cx["point"]
    tab = Table(p["L1"], p["L2"])
    kg = _geodesic_curvature(tab, p["q0"], p["v"], p["t"])
    assert abs(abs(kg) - abs(cx["printed"])) < 1e-4 * abs(cx["printed"]) and abs(kg) > 0.5
    # the correction: meridians and equators are geodesics of (5)
    assert abs(_geodesic_curvature(tab, [0.7, 0.2], [0.0, 1.0], 0.3)) < 1e-5
    assert abs(_geodesic_curvature(tab, [0.7, 0.0], [1.0, 0.0], 0.3)) < 1e-5
    assert abs(_geodesic_curvature(tab, [0.7, tab.L2], [1.0, 0.0], 0.3)) < 1e-5
    assert abs(_geodesic_curvature(tab, [0.7, 0.5], [1.0, 0.0], 0.3)) > 0.1


def test_example_counterexample(results):
    cx = results["example_data"].counterexample
    tab = Table(cx["point"]["L1"], cx["point"]["L2"])
    assert not tab.contains(cx["point"]["q0"])
    assert np.allclose(tab.fold(cx["point"]["q0"]), [1.0, 0.0])


def test_derived_error_matrix_is_hurwitz_iff_gains_positive():
    A = sp.lambdify(GAINS, error_matrix(), "numpy")
    rng = np.random.default_rng(5)
    for _ in range(50):
        g = rng.uniform(-2.0, 2.0, size=4)
        stable = np.max(np.linalg.eigvals(np.array(A(*g), dtype=float)).real) < 0
        assert stable == bool(np.all(g > 0))


# --------------------------------------- numeric code against the SymPy forms (lambdify)
def _lam(expr, *args):
    return np.vectorize(sp.lambdify(args, expr, "numpy"), otypes=[float])


@pytest.fixture(scope="module")
def points():
    rng = np.random.default_rng(7)
    L = rng.uniform(0.5, 4.0, size=(300, 2))
    return {
        "L": L,
        "q_inf": rng.uniform(-30.0, 30.0, size=(300, 2)),
        "q": rng.uniform(0.0, 1.0, size=(300, 2)) * L,
        "copy": rng.integers(-9, 10, size=(300, 2)),
    }


def test_table_maps_match_sympy(points):
    x, L, j = forms.X, forms.L, forms.J
    Lv, qi, q, c = points["L"], points["q_inf"], points["q"], points["copy"]
    fold = _lam(forms.fold(x, L), x, L)(qi, Lv)
    sig = _lam(forms.sigma(x, L), x, L)(qi, Lv)
    m4 = _lam(forms.mod2L(x, L), x, L)(qi, Lv)
    cidx = _lam(forms.copy_index(x, L), x, L)(qi, Lv)
    unf = _lam(forms.unfold(x, j, L), x, j, L)(q, c.astype(float), Lv)
    f4 = _lam(forms.four_to_table(x, L), x, L)(m4, Lv)
    for n in range(len(Lv)):
        tab = Table(*Lv[n])
        assert np.allclose(tab.fold(qi[n]), fold[n], atol=1e-12)
        assert np.array_equal(tab.sigma(qi[n]), sig[n])
        assert np.allclose(tab.to_four(qi[n]), m4[n], atol=1e-12)
        assert np.array_equal(tab.copy_index(qi[n]), cidx[n])
        assert np.allclose(tab.unfold(q[n], c[n]), unf[n], atol=1e-12)
        assert np.allclose(tab.four_to_table(m4[n]), f4[n], atol=1e-12)
        assert np.allclose(tab.four_to_table(tab.to_four(qi[n])), tab.fold(qi[n]), atol=1e-12)


def test_torus_matches_sympy(points):
    Q1, Q2, L1, L2 = forms.Q1, forms.Q2, forms.L1, forms.L2
    x, y, z, R, r = sp.symbols("x y z R r", real=True)
    Lv = np.sort(points["L"], axis=1)[:, ::-1] + [0.1, 0.0]   # L1 > L2
    q = np.random.default_rng(3).uniform(0.0, 2.0, size=Lv.shape) * Lv
    fmap = sp.lambdify((Q1, Q2, L1, L2), forms.torus(), "numpy")
    fimp = sp.lambdify((x, y, z, R, r), forms.torus_implicit(x, y, z, R, r), "numpy")
    finv = sp.lambdify((x, y, z, L1, L2), forms.torus_inverse(x, y, z), "numpy")
    for n in range(len(Lv)):
        tab = Table(*Lv[n])
        xyz = np.array(fmap(*q[n], *Lv[n]), dtype=float).ravel()
        assert np.allclose(torus_map(tab, q[n]), xyz, atol=1e-12)
        off = xyz * 1.01
        Rn, rn = Lv[n] / (2 * np.pi)
        assert np.isclose(torus_implicit(tab, off), fimp(*off, Rn, rn), rtol=1e-10, atol=1e-14)
        assert np.allclose(torus_inverse(tab, xyz), np.ravel(finv(*xyz, *Lv[n])), atol=1e-9)
        assert np.allclose(torus_inverse(tab, xyz), q[n], atol=1e-9)


def test_error_matrix_matches_controller():
    A = sp.lambdify(GAINS, error_matrix(), "numpy")
    for g in np.random.default_rng(8).uniform(0.1, 9.0, size=(30, 4)):
        assert np.array_equal(np.array(A(*g), dtype=float), error_dynamics_matrix(*g))


def test_checks_can_fail(monkeypatch):
    """The symbolic checks are not vacuous: feeding them the printed forms flips them."""
    monkeypatch.setattr(forms, "torus_implicit", forms.torus_implicit_printed)
    assert run_claims(only=["lemma1_implicit"])[0].correction_verified is False
    monkeypatch.setattr(forms, "A_reflection", forms.A_printed)
    assert run_claims(only=["reflection_matrices"])[0].correction_verified is False


# --------------------------------------------------------------------- CLI, JSON
def test_verify_json(tmp_path):
    path = tmp_path / "claims.json"
    res = CliRunner().invoke(cli_main, ["verify", "--json", str(path), "--only", "edges",
                                        "--only", "torus_map"])
    assert res.exit_code == 0, res.output
    assert "edges" in res.output and "fails" in res.output and "torus_map" in res.output
    doc = json.loads(path.read_text())
    assert [d["id"] for d in doc] == ["edges", "torus_map"]
    for d in doc:
        assert {"id", "verdict", "statement", "evidence", "correction"} <= set(d)
    assert doc[0]["correction"] and doc[1]["correction"] is None


def test_verify_rejects_unknown_id():
    res = CliRunner().invoke(cli_main, ["verify", "--only", "lemma9"])
    assert res.exit_code != 0 and "unknown claim id" in res.output


# ------------------------------------------------------------ scripts and README
@pytest.mark.parametrize("group", list(GROUPS))
def test_scripts_run(group, capsys):
    out = runpy.run_path(str(ROOT / "derivations" / f"{group}.py"), run_name="derivations")["main"]()
    printed = capsys.readouterr().out
    assert [r.id for r in out] == list(GROUPS[group])
    assert all(cid in printed for cid in GROUPS[group])


def test_readme_errata_up_to_date(results):
    text = (ROOT / "README.md").read_text()
    assert START in text and END in text, "README has no errata block: run derivations/errata.py"
    block = START + text.split(START, 1)[1].split(END, 1)[0] + END
    assert block == errata_markdown(results.values()), "README errata out of date: run derivations/errata.py"


def test_errata_lists_every_failure(results):
    md = errata_markdown(results.values())
    for r in results.values():
        assert (f"**`{r.id}`**" in md) == (r.verdict == "fails")
        assert f"`{r.id}`" in md


def test_torus_claims_use_numeric_module():
    # the global bijection's numeric round trip goes through billiard_unfolding.torus
    assert dtorus._numeric_inverse_error() < 1e-12


def test_interval_reduction_refuses_a_branch_change():
    from billiard_unfolding.derivations._claim import on_open_interval

    a, L = sp.Symbol("a", real=True), forms.L
    assert on_open_interval(forms.sigma(L * a, L), a, 0, 1) == 1
    with pytest.raises(ValueError, match="changes sign"):
        on_open_interval(forms.sigma(3 * L * a, L), a, 0, 1)


def test_errata_script_writes_and_checks(results, tmp_path, capsys):
    main = runpy.run_path(str(ROOT / "derivations" / "errata.py"), run_name="errata")["main"]
    main.__globals__["run_claims"] = lambda: list(results.values())
    readme = tmp_path / "README.md"
    readme.write_text("# title\n\ntext\n")
    assert main(["--check"], readme=readme) == 1 and "out of date" in capsys.readouterr().out
    assert readme.read_text() == "# title\n\ntext\n"          # --check never writes
    assert main([], readme=readme) == 0
    assert main(["--check"], readme=readme) == 0
    text = readme.read_text()
    assert text.startswith("# title\n\ntext\n") and text.count(START) == 1
    readme.write_text(text.replace("## Errata", "## Errata (stale)") + "\nafter\n")
    assert main(["--check"], readme=readme) == 1
    assert main([], readme=readme) == 0 and readme.read_text().endswith(END + "\n\nafter\n")


# ------------------------------------- flips: a failing claim fed the corrected formula
from billiard_unfolding.derivations import example as dexample  # noqa: E402
from billiard_unfolding.derivations import table_maps as dtable  # noqa: E402
from billiard_unfolding.derivations.error_dynamics import (  # noqa: E402
    package_law,
    theorem2_error_dynamics,
)

#: claim id -> (claim function, text the printed evidence has, text the corrected one has)
FLIPS = {
    "edges": (dtable.edges, "the side(s) q2 = 0 of P are no edge", "every side of P is an edge"),
    "reflection_matrices": (dunfolding.reflection_matrices, "not the edges", "right recursion is off by up to 0.00"),
    "four_to_table_map": (dtable.four_to_table_map, "P10: case 2, M q4 - fold(q4) = (-L1, 0)",
                          "0 points get no case"),
    "lemma1_implicit": (dtorus.lemma1_implicit, "!= 0", "g - g_corrected = 0; g = 0 on the whole image"),
    "prop1_inverse": (dtorus.prop1_inverse, "-2 L1", "q1 in (L1, 2L1): 0"),
    "torus_geodesic": (dtorus.torus_geodesic, "geodesic curvature", "every straight line of P_inf is a geodesic"),
    "example_data": (dexample.example_data, "outside P", "q(0) = (1, 0) is in P"),
}


def test_every_failing_claim_has_a_flip(results):
    failing = sorted(cid for cid, r in results.items() if r.verdict == "fails")
    assert sorted(FLIPS) == sorted(corrected_inputs()) == failing


@pytest.mark.parametrize("cid", list(FLIPS))
def test_corrected_formula_flips_the_verdict(results, cid):
    """Fed its corrected formula, a failing claim holds, and both evidence texts say what was computed."""
    fn, printed_text, corrected_text = FLIPS[cid]
    printed = fn()
    assert printed.to_dict() == results[cid].to_dict()           # the defaults are the printed forms
    assert printed.verdict == "fails" and printed.residual != "0"
    assert printed_text in printed.evidence and corrected_text not in printed.evidence
    fixed = fn(*corrected_inputs()[cid])
    assert fixed.verdict == "holds", fixed.evidence
    assert fixed.residual == "0" and fixed.counterexample is None and fixed.correction is None
    assert corrected_text in fixed.evidence and printed_text not in fixed.evidence


def test_reflection_recursion_order_matters():
    """The corrected matrices with the printed left multiplication still fail (R then L on the reference)."""
    left = dunfolding.reflection_matrices(forms.A_reflection, "left")
    assert left.verdict == "fails" and "an edge point moves by 0 (R), 0 (T), 0 (L), 0 (B)" in left.evidence
    cx = left.counterexample
    # second impact of the free ball from (1, 0), velocity (1, 0.2): on L at t = 2 + 3 = 5, y_inf = (6, 1),
    # a corner (L and T at once; the claim names the last of the two in face order L, R, B, T)
    assert (cx["point"]["tau_1"], cx["point"]["wall"]) == (5.0, "T")
    assert np.allclose(cx["expected"], [6.0, 1.0]) and not np.allclose(cx["printed"], cx["expected"])


def test_lemma1_evidence_is_computed_from_g():
    g = forms.torus_implicit
    # a factor that is > 0 everywhere does not change the zero set: still holds
    pos = dtorus.lemma1_implicit(lambda *a: g(*a) * (a[0] ** 2 + a[1] ** 2 + a[2] ** 2 + 1))
    assert pos.verdict == "holds", pos.evidence
    # an extra factor with zeros off the torus (the cylinder rho = R): g vanishes on the image, yet fails
    cyl = dtorus.lemma1_implicit(lambda *a: g(*a) * (a[0] ** 2 + a[1] ** 2 - a[3] ** 2))
    assert cyl.verdict == "fails" and "other factors: 1" in cyl.evidence and cyl.residual == "0"
    # the printed g: the counterexample's value is the printed polynomial at X(q), by an independent transcription
    res = dtorus.lemma1_implicit()
    assert "the y^2 coefficient is R^2 - 2 r^2 - 2, must be -2 R^2 - 2 r^2" in res.evidence
    assert "R: sqrt(6)/3" in res.evidence      # 3 R^2 - 2 = 0: the only radius where it vanishes on the image


def test_prop1_inverse_residual_is_symbolic():
    res = dtorus.prop1_inverse()
    assert res.residual == "q1 in (L1, 2L1): -2*L1; q2 in (L2, 2L2): -2*L2"
    # an inverse that is off by a constant on one half fails there only, with that constant as residual
    shifted = dtorus.prop1_inverse(lambda *a: forms.torus_inverse(*a) + sp.Matrix([0, a[4] / 7]))
    assert shifted.verdict == "fails" and "q2 in (0, L2): L2/7" in shifted.evidence
    assert shifted.counterexample["printed"][1] == pytest.approx(shifted.counterexample["expected"][1] + 1 / 7)
    # an inverse whose atan2 arguments are not (sin, cos) is refused
    swapped = dtorus.prop1_inverse(lambda x, y, z, L1, L2: sp.Matrix(
        [L1 / sp.pi * sp.atan2(x, y), forms.torus_inverse(x, y, z, L1, L2)[1]]))
    assert swapped.verdict == "fails" and "not (sin, cos)" in swapped.evidence


def _mutated_law(ddy_sign=1, k1_sign=1):
    def law(q, s, y, dy, ddy, qh, vh, gains):
        l1, l2, k1, k2 = gains
        return package_law(q, s, y, dy, ddy_sign * ddy, qh, vh, (l1, l2, k1_sign * k1, k2))
    return law


def test_theorem2_flips_for_a_wrong_law():
    flipped = theorem2_error_dynamics(_mutated_law(ddy_sign=-1))   # feed-forward sign flipped
    assert flipped.verdict == "fails" and "ddy" in flipped.residual
    assert flipped.counterexample["point"] == {"ddy": 1} and flipped.counterexample["printed"] == -2.0
    assert flipped.correction_verified is True
    damping = theorem2_error_dynamics(_mutated_law(k1_sign=-1))     # Hurwitz iff -k1 > 0
    assert damping.verdict == "fails" and "not iff every gain > 0" in damping.evidence
    g = damping.counterexample["point"]
    A = error_dynamics_matrix(g["l1"], g["l2"], -g["k1"], g["k2"])      # the mutated loop, by hand
    assert min(g.values()) > 0
    assert np.max(np.linalg.eigvals(A).real) == pytest.approx(damping.counterexample["printed"])
    assert damping.counterexample["printed"] >= 0


def test_theorem2_reads_the_packages_controller(monkeypatch):
    """The law is the package's CasADi Function: a wrong controller_function flips the claim."""
    import casadi as ca
    from billiard_unfolding import controller
    from billiard_unfolding.derivations import error_dynamics as ded

    good = controller.controller_function()
    x = [ca.SX.sym(n, *good.sparsity_in(i).shape) for i, n in enumerate(good.name_in())]
    out = good.call(dict(zip(good.name_in(), x, strict=True)) | {"ddy_inf": -x[4]})
    bad = ca.Function("unfolding_controller", x, [out[n] for n in good.name_out()], good.name_in(),
                      good.name_out())
    monkeypatch.setattr(controller, "controller_function", lambda: bad)
    ded._derive.cache_clear()
    try:
        res = theorem2_error_dynamics()
        assert res.verdict == "fails" and "ddy" in res.residual
    finally:
        ded._derive.cache_clear()


def test_sympy_call_replays_casadi():
    """The CasADi -> SymPy replay agrees with CasADi's own numbers on the controller and a mixed Function."""
    import casadi as ca
    from billiard_unfolding.controller import controller_function
    from billiard_unfolding.derivations._casadi import sympy_call

    a = ca.SX.sym("a", 2)
    b = ca.SX.sym("b")
    mixed = ca.Function("mixed", [a, b], [ca.vertcat(a[0] - a[1] / b, ca.sin(a[0]) * ca.cos(b) ** 2,
                                                     ca.atan2(a[1], b), ca.fmin(a[0], b), ca.floor(b) - ca.sqrt(b),
                                                     ca.if_else(a[0] <= b, a[1], -a[1]))],
                     ["a", "b"], ["y"])
    f = controller_function()
    rng = np.random.default_rng(9)
    for fn in (f, mixed):
        syms = {n: sp.Matrix(sp.symbols(f"{n}_0:{fn.numel_in(i)}", real=True)) for i, n in enumerate(fn.name_in())}
        outs = sympy_call(fn, **syms)
        args = [v for m in syms.values() for v in m]
        lam = {n: sp.lambdify(args, outs[n], "numpy")
               for n in fn.name_out()}
        for _ in range(5):
            vals = {n: rng.uniform(0.2, 3.0, size=fn.numel_in(i)) for i, n in enumerate(fn.name_in())}
            want = fn(**vals)
            flat = np.concatenate(list(vals.values()))
            for n in fn.name_out():
                assert np.allclose(np.array(lam[n](*flat), dtype=float).ravel(), np.array(want[n]).ravel(),
                                   atol=1e-12)
    with pytest.raises(ValueError, match="missing"):
        sympy_call(f, q_inf=sp.Matrix([0, 0]))


# ----------------------------- holding claims: fed a wrong formula, the verdict flips too
from billiard_unfolding.derivations import impacts as dimpacts  # noqa: E402


def _torus_scaled(k1, k2):
    """(5) with the tube radius scaled by k2 and the angle of q1 by k1 (a wrong map for k != 1)."""
    def torus(q1=forms.Q1, q2=forms.Q2, L1=forms.L1, L2=forms.L2):
        R, r = forms.radii(L1, L2)
        rho = R + k2 * r * sp.cos(sp.pi * q2 / L2)
        return sp.Matrix([rho * sp.cos(k1 * sp.pi * q1 / L1), rho * sp.sin(k1 * sp.pi * q1 / L1),
                          k2 * r * sp.sin(sp.pi * q2 / L2)])
    return torus


#: claim id -> (claim function, a wrong formula as arguments, text the residual then has)
BREAKS = {
    "impact_law": (dimpacts.impact_law, (lambda v1, v2: {"(1a) T/B": (sp.Matrix([v1, v2]), sp.Matrix([0, 1]))},),
                   "2*v2"),
    "sigma_dynamics": (dimpacts.sigma_dynamics, (lambda x, L: -forms.sigma(x, L),), "(2) in even copies = 2*u"),
    "theorem1_bijection": (dtable.theorem1_bijection, (forms.fold, lambda q, j, L: j * L + q),
                           "fold(unfold(q, odd j)) - q = L*(1 - 2*a)"),
    "four_table_map": (dtable.four_table_map, (lambda x, L: sp.Mod(x, L),), "mod(P_{2*k + 1}) - P_1 = -L"),
    "torus_map": (dtorus.torus_map, (_torus_scaled(sp.Rational(1, 2), 1),), "2*L1"),
    "lemma2_local_bijection": (dtorus.lemma2_local_bijection, (_torus_scaled(1, 2),), "2*L2*c2"),
    "prop1_global_bijection": (dtorus.prop1_global_bijection, (forms.torus, forms.torus_implicit,
                                                               forms.torus_inverse_printed), "-2*L1"),
    "theorem2_error_dynamics": (theorem2_error_dynamics, (_mutated_law(ddy_sign=-1),), "-2*ddy"),
}


def test_every_holding_claim_can_fail(results):
    assert sorted(BREAKS) == sorted(cid for cid, r in results.items() if r.verdict == "holds")


@pytest.mark.parametrize("cid", list(BREAKS))
def test_wrong_formula_flips_a_holding_claim(results, cid):
    fn, wrong, text = BREAKS[cid]
    assert fn().to_dict() == results[cid].to_dict() and results[cid].residual == "0"
    res = fn(*wrong)
    assert res.verdict == "fails", res.evidence
    assert text in res.residual, res.residual
    cx = res.counterexample
    assert cx["printed"] != cx["expected"]


def test_lemma2_counterexample_is_a_rank_drop():
    """The wrong map's counterexample is a point where its Jacobian (central differences) has rank < 2."""
    fn, wrong, _ = BREAKS["lemma2_local_bijection"]
    p = fn(*wrong).counterexample["point"]
    X = sp.lambdify((forms.Q1, forms.Q2, forms.L1, forms.L2), wrong[0](), "numpy")
    q, h = np.array([0.7, p["q2"]]), 1e-6
    J = np.column_stack([(np.ravel(X(*(q + e), p["L1"], p["L2"])) - np.ravel(X(*(q - e), p["L1"], p["L2"]))) / (2 * h)
                         for e in (np.array([h, 0.0]), np.array([0.0, h]))])
    sv = np.linalg.svd(J, compute_uv=False)
    assert sv[1] < 1e-6 * sv[0]
    # the printed map at the same point keeps rank 2
    Y = sp.lambdify((forms.Q1, forms.Q2, forms.L1, forms.L2), forms.torus(), "numpy")
    J = np.column_stack([(np.ravel(Y(*(q + e), p["L1"], p["L2"])) - np.ravel(Y(*(q - e), p["L1"], p["L2"]))) / (2 * h)
                         for e in (np.array([h, 0.0]), np.array([0.0, h]))])
    assert np.linalg.svd(J, compute_uv=False)[1] > 0.1


#: more wrong formulas, each breaking one check only: (claim function, arguments, text of the residual)
ONE_CHECK_BREAKS = [
    (dimpacts.sigma_dynamics, (forms.sigma, lambda q, j, L: j * L + q), "dq_inf after - before, even j = -2*v"),
    (dtable.theorem1_bijection, (forms.fold, forms.unfold, lambda x, L: sp.floor(x / L) + 1),
     "unfold(fold(x), copy(x)) - x, even j = "),
    (dtorus.torus_map, (lambda q1=forms.Q1, q2=forms.Q2, L1=forms.L1, L2=forms.L2:
                        forms.torus(q1, q2, L1, L2) + sp.Matrix([q1, 0, 0]),), "2*L1"),
]


@pytest.mark.parametrize("case", range(len(ONE_CHECK_BREAKS)))
def test_each_check_can_fail(case):
    fn, wrong, text = ONE_CHECK_BREAKS[case]
    res = fn(*wrong)
    assert res.verdict == "fails" and text in res.residual, res.residual


# ------------------------------------------------ shape claims read the package's own rules
def test_shape_error_dynamics_reads_the_shape_controller(monkeypatch):
    """A shape controller with the feed-forward sign flipped fails <shape>_error_dynamics."""
    import casadi as ca
    from billiard_unfolding.controller import controller_function
    from billiard_unfolding.derivations import shapes as dshapes

    good = controller_function(2, "R")
    x = [ca.SX.sym(n, *good.sparsity_in(i).shape) for i, n in enumerate(good.name_in())]
    out = good.call(dict(zip(good.name_in(), x, strict=True)) | {"ddy_inf": -x[4]})
    bad = ca.Function("reflection_controller", x, [out[n] for n in good.name_out()], good.name_in(), good.name_out())
    monkeypatch.setattr(dshapes, "controller_function", lambda n, copy="sigma": bad)
    res = dshapes.right_isosceles_error_dynamics()
    assert res.verdict == "fails" and "point group" in res.residual


def test_shape_torus_checks_the_packages_map(monkeypatch):
    """A package torus map that is not lattice-periodic (q scaled by 1.1) fails <shape>_torus."""
    from billiard_unfolding import torus as storus

    good = storus.torus_map
    monkeypatch.setattr(storus, "torus_map", lambda table, q: good(table, 1.1 * np.asarray(q)))
    from billiard_unfolding.derivations import shapes as dshapes

    res = dshapes.box3_torus()
    assert res.verdict == "fails" and "periodic" in res.residual and "package map = X" in res.residual


TAB = Table(2.5, 1.7)
LV = {forms.L1: 2.5, forms.L2: 1.7}
XS = [0.0, 0.3, 1.7, 2.5, 3.1, 5.0, 6.2, -0.4, -2.5, -3.3, 11.9]


def _num(expr):
    return float(sp.N(expr.subs(LV) if hasattr(expr, "subs") else expr, 30))


@pytest.mark.parametrize("x", XS)
def test_one_axis_forms_equal_the_table(x):
    L = TAB.L1
    xs = sp.nsimplify(x)
    Ls = sp.nsimplify(L)
    q_inf = np.array([x, 0.5])
    assert _num(forms.fold(xs, Ls)) == pytest.approx(TAB.fold(q_inf)[0], abs=1e-12)
    assert _num(forms.sigma(xs, Ls)) == TAB.sigma(q_inf)[0]
    assert _num(forms.copy_index(xs, Ls)) == TAB.copy_index(q_inf)[0]
    assert _num(forms.mod2L(xs, Ls)) == pytest.approx(TAB.to_four(q_inf)[0], abs=1e-12)
    x4 = TAB.to_four(q_inf)[0]
    assert _num(forms.four_to_table(sp.nsimplify(x4), Ls)) == pytest.approx(TAB.four_to_table([x4, 0.5])[0],
                                                                            abs=1e-12)


@pytest.mark.parametrize("j", [-3, -2, -1, 0, 1, 2, 5])
def test_unfold_equals_the_table(j):
    for q in (0.0, 0.7, 2.5):
        want = TAB.unfold([q, 0.5], [j, 0])[0]
        assert _num(forms.unfold(sp.nsimplify(q), j, sp.nsimplify(TAB.L1))) == pytest.approx(want, abs=1e-12)


def test_per_axis_applies_each_axis():
    m = forms.per_axis(forms.fold, (sp.Rational(3), sp.Rational(1, 2)), (sp.Rational(2), sp.Rational(1)))
    assert list(m) == [1, sp.Rational(1, 2)]


@pytest.mark.parametrize(("wall", "image"), [("R", (2 * 2.5 - 0.4, 0.9)), ("T", (0.4, 2 * 1.7 - 0.9)),
                                             ("L", (-0.4, 0.9)), ("B", (0.4, -0.9))])
def test_reflections_mirror_about_the_edge(wall, image):
    A = forms.A_reflection(wall).subs(LV)
    p = A * sp.Matrix([sp.Rational(2, 5), sp.Rational(9, 10), 1])
    assert [float(v) for v in p] == pytest.approx([*image, 1.0])


def test_printed_matrices_are_the_papers():
    # Section 3: A_R, A_L have -1 on the first diagonal entry and +-L1 in the last column, A_T, A_B on the second
    L1, L2 = forms.L1, forms.L2
    want = {"R": [[-1, 0, L1], [0, 1, 0], [0, 0, 1]], "T": [[1, 0, 0], [0, -1, L2], [0, 0, 1]],
            "L": [[-1, 0, -L1], [0, 1, 0], [0, 0, 1]], "B": [[1, 0, 0], [0, -1, -L2], [0, 0, 1]]}
    for wall, m in want.items():
        assert forms.A_printed(wall) == sp.Matrix(m), wall


def test_printed_four_to_table_conditions():
    conds = [c for _, c in forms.four_to_table_printed(2.5, 1.7)]
    # P00 closed; the second piece: P10 but not P00; the third: P11 outside P00 and P10; the fourth is empty
    assert [c((0.0, 0.0)) for c in conds] == [True, False, False, False]
    assert [c((2.5, 1.7)) for c in conds] == [True, False, False, False]
    assert [c((3.0, 1.0)) for c in conds] == [False, True, False, False]
    assert [c((3.0, 1.7)) for c in conds] == [False, True, False, False]
    assert [c((3.0, 2.0)) for c in conds] == [False, False, True, False]
    assert [c((5.0, 3.4)) for c in conds] == [False, False, True, False]
    assert [c((1.0, 2.0)) for c in conds] == [False, False, False, False]
    mats = [m for m, _ in forms.four_to_table_printed(2.5, 1.7)]
    AR, AT, AL = (forms.A_printed(w, 2.5, 1.7) for w in "RTL")
    assert mats[0] == sp.eye(3) and mats[1] == AR.inv()
    assert mats[2] == AR.inv() * AT.inv() and mats[3] == AR.inv() * AT.inv() * AL.inv()


@pytest.mark.parametrize("q", [(0.0, 0.0), (1.1, 0.4), (3.7, 2.9), (4.9, 1.2), (0.3, 3.3)])
def test_torus_forms_equal_the_numeric_torus(q):
    q1, q2 = (sp.nsimplify(v) for v in q)
    xyz = forms.torus(q1, q2, sp.nsimplify(2.5), sp.nsimplify(1.7))
    num = ntorus.torus_map(TAB, q)
    assert [float(v) for v in xyz] == pytest.approx(num.tolist(), abs=1e-12)
    R, r = ntorus.radii(TAB)
    assert [float(v) for v in forms.radii(2.5, 1.7)] == pytest.approx([R, r])
    assert float(forms.torus_implicit(*num, R, r)) == pytest.approx(0.0, abs=1e-12)
    inv = forms.torus_inverse(*(sp.Float(v, 30) for v in num), sp.Float(2.5, 30), sp.Float(1.7, 30))
    assert [float(v) for v in inv] == pytest.approx(ntorus.torus_inverse(TAB, num).tolist(), abs=1e-9)
    printed = forms.torus_inverse_printed(*(sp.Float(v, 30) for v in num), sp.Float(2.5, 30), sp.Float(1.7, 30))
    # the printed inverse: atan2 in (-pi, pi], so q_j in (-L_j, L_j]: q - 2 L on the far half of P4
    want = [v - 2 * L if v > L else v for v, L in zip(q, TAB.lengths, strict=True)]
    assert [float(v) for v in printed] == pytest.approx(want, abs=1e-9)


def test_torus_implicit_vanishes_on_the_torus_map():
    R, r = forms.radii()
    expr = forms.torus_implicit(*forms.torus(), R, r)
    assert sp.simplify(sp.expand_trig(expr)) == 0


def test_printed_lemma_1_differs_by_its_erratum_only():
    # Lemma 1 as printed differs from the torus' implicit equation only in the y^2 coefficient:
    # printed R^2 - 2 r^2 - 2, true -2 R^2 - 2 r^2 (the corrected form, checked above against the map)
    x, y, z = sp.symbols("x y z", real=True)
    R, r = sp.symbols("R r", positive=True)
    diff = sp.expand(forms.torus_implicit_printed(x, y, z, R, r) - forms.torus_implicit(x, y, z, R, r))
    assert sp.simplify(diff - (3 * R**2 - 2) * y**2) == 0


def test_copy_index_symbol_is_an_integer():
    # unfold's p = (-1)^j needs p^2 = 1, which holds for an integer j only
    assert sp.simplify((-1) ** (2 * forms.J)) == 1
    assert sp.simplify(forms.unfold(forms.unfold(sp.Rational(1, 3), 2 * forms.J + 1, forms.L), 0, forms.L)
                       - (2 * forms.J + 2) * forms.L + sp.Rational(1, 3)) == 0
