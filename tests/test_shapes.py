"""Tables beyond the rectangle: the three triangles that tile the plane and boxes.

Independent references: a ray-casting billiard in P itself (impact times, no unfolding),
the straight line in P_inf (free ball, vertex hits), the eigenvalues of the error
dynamics (decay rate), the rectangle's own solvers (for ``Box(L1, L2)``), and the closed
form against the CasADi hybrid model.
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import (
    CSV_COLUMNS,
    FreeBallReference,
    Impact,
    Scenario,
    Table,
    UnfoldedReference,
    csv_columns,
    free_ball_impacts,
    impacts_agree,
    make_shape,
    paper_example,
    simulate_exact,
    torus_map,
    unfold_sampled,
)
from billiard_unfolding.exact import _simulate_reflection_exact as simulate_reflection_exact
from billiard_unfolding.exact import axis_matrix
from billiard_unfolding.hybrid import simulate_free_ball, simulate_reflection
from billiard_unfolding.tables import (
    Box,
    EquilateralTriangle,
    RightIsoscelesTriangle,
    TableProtocol,
    Triangle306090,
)
from hypothesis import given, settings
from hypothesis import strategies as st

TRIANGLES = [EquilateralTriangle(1.0), RightIsoscelesTriangle(1.3), Triangle306090(0.8)]
TABLES = [*TRIANGLES, Box(1.0, 0.7, 0.5)]
IDS = ["equilateral", "right-isosceles", "30-60-90", "box3"]

#: (reference start, reference velocity, q0, dq0) per table for the closed-loop runs
RUNS = {
    "equilateral": ([0.3, 0.2], [0.7, 0.3], [0.5, 0.5], [-0.4, 0.9]),
    "right-isosceles": ([0.2, 0.1], [0.6, 0.25], [0.5, 0.3], [0.0, 0.0]),
    "30-60-90": ([0.4, 0.2], [0.5, 0.4], [0.2, 0.5], [1.0, -0.3]),
    "box3": ([0.2, 0.3, 0.1], [0.5, 0.3, 0.35], [0.6, 0.1, 0.4], [0.0, 0.2, -0.5]),
}


# ---------------------------------------------------------------- geometry
@pytest.mark.parametrize("table", TABLES, ids=IDS)
def test_protocol_and_group(table):
    assert isinstance(table, TableProtocol)
    G = table.point_group()
    assert len(G) == table.point_group_order
    assert np.allclose(np.einsum("kji,kjl->kil", G, G), np.eye(table.dim))  # orthogonal
    # |G0| copies of P fill one lattice cell: equal volumes
    assert abs(np.linalg.det(table.lattice_basis)) == pytest.approx(len(G) * table.area(), rel=1e-12)


@pytest.mark.parametrize("table", TABLES, ids=IDS)
def test_fold_with_copy_is_a_left_inverse_of_unfold(table):
    rng = np.random.default_rng(1)
    x = rng.uniform(-30, 30, (4000, table.dim))
    q, R, c = table.fold_with_copy(x)
    assert np.all(table.contains(q, 1e-12 * table.scale))
    assert np.allclose(np.einsum("kij,kj->ki", R, q) + c, x, atol=1e-12 * 30)
    # the copy is an element of W: its linear part is in the point group
    G = table.point_group().reshape(len(table.point_group()), -1)
    assert np.all(np.min(np.abs(R.reshape(len(R), 1, -1) - G[None]).max(axis=-1), axis=1) < 1e-12)
    # the fold needs at most fold_bound reflections from the cell
    cell = rng.random((4000, table.dim)) @ table.lattice_basis.T
    assert table.fold_steps(cell).max() <= table.fold_bound


@settings(max_examples=60, deadline=None)
@given(which=st.integers(0, 3), word=st.lists(st.integers(0, 5), max_size=12),
       w=st.lists(st.floats(0.05, 0.95), min_size=3, max_size=3))
def test_fold_unfold_roundtrip(which, word, w):
    table = TABLES[which]
    word = [i % len(table.edge_names) for i in word]
    if table.dim == 2:
        b = np.array(w) / np.sum(w)
        q = b @ table.vertices  # an interior point (barycentric)
    else:
        q = np.array(w) * table.lengths
    g = table.copy_of_word(word)
    x = table.place(q, g)
    q2, R, c = table.fold_with_copy(x)
    assert np.allclose(q2, q, atol=1e-10)
    assert np.allclose(R, g[0], atol=1e-10) and np.allclose(c, g[1], atol=1e-9)


def test_rectangle_through_the_protocol_is_the_table():
    tab = Table(3.0, 1.0)
    s = Box(3.0, 1.0)
    assert s == tab and isinstance(s, Table) and s.edge_names == ("L", "R", "B", "T")
    rng = np.random.default_rng(2)
    x = rng.uniform(-20, 20, (500, 2))
    assert np.array_equal(s.fold(x), tab.fold(x))
    _, R, c = s.fold_with_copy(x)
    c_t, s_t = tab.copy_transform(tab.copy_index(x))
    inside = np.all(np.abs(x / tab.lengths - np.round(x / tab.lengths)) > 1e-9, axis=1)
    assert np.allclose(np.diagonal(R, axis1=1, axis2=2)[inside], s_t[inside])
    assert np.allclose(c[inside], c_t[inside])


def test_box2_closed_loop_is_the_rectangles():
    """The generic closed form of the reflection tables on the rectangle equals the rectangle's own (paper example)."""
    sc = paper_example(horizon=40.0, points=401)
    ref = simulate_exact(sc)
    # copy P_{0,2} of the rectangle is the word T, B (edges L, R, B, T = 0..3)
    assert np.allclose(sc.table.place(sc.q0, sc.table.copy_of_word((3, 2))), sc.q0_inf)
    r = simulate_reflection_exact(sc)
    assert np.max(np.abs(r.q_inf - ref.q_inf)) < 1e-10
    assert np.max(np.abs(r.q - ref.q)) < 1e-10
    assert np.max(np.abs(r.u - ref.u)) < 1e-9
    assert [i.edge for i in ref.impacts] == [i.edge for i in r.impacts]
    assert np.allclose([i.time for i in ref.impacts], [i.time for i in r.impacts], atol=1e-9)


# ------------------------------------------------------ hybrid vs closed form
@pytest.mark.parametrize("name", IDS)
def test_hybrid_matches_exact_over_100s(name):
    table = TABLES[IDS.index(name)]
    y0, v, q0, dq0 = RUNS[name]
    sc = Scenario(table, FreeBallReference(table, y0, v), q0=q0, dq0=dq0, horizon=100.0, points=1001)
    ex, hy = simulate_reflection_exact(sc), simulate_reflection(sc)
    assert len(ex.impacts) >= 24
    assert np.max(np.abs(hy.q_inf - ex.q_inf)) <= 1e-8
    assert np.max(np.abs(hy.q - ex.q)) <= 1e-8
    assert np.all(table.contains(hy.q, 1e-12))
    assert impacts_agree(hy.impacts, ex.impacts, atol=1e-7)
    assert [i.edge for i in hy.impacts] == [i.edge for i in ex.impacts]  # no simultaneous ones here
    assert ex.tracking_error[-1] < 1e-8


@pytest.mark.parametrize("name", IDS[:3])
def test_closed_form_impacts_on_the_triangles_lie_on_their_edge_and_reflect(name):
    # each impact of the closed loop (the ball away from its reference, the observer off the ball):
    # at its time the unfolded state, expm(M_j t) z0 per axis (computed here), folds to a point on
    # the edge named, the speed is |dq_inf(t)|, the ball moves out through that edge, and v_after
    # is v_before mirrored in it
    from scipy.linalg import expm

    table = TABLES[IDS.index(name)]
    y0, v, q0, dq0 = RUNS[name]
    sc = Scenario(table, FreeBallReference(table, y0, v), gains=[3.0, 2.0, 5.0, 6.0], q0=q0, dq0=dq0,
                  qhat0=table.centroid, vhat0=[0.2, -0.1], horizon=12.0, points=121)
    r = simulate_exact(sc)
    assert len(r.impacts) >= 10
    ref = sc.reference
    Ms = [axis_matrix(*sc.gains.axis(j), ref.start[j], ref.velocity[j]) for j in (0, 1)]
    z0 = [np.array([sc.q0_inf[j], sc.dq0_inf[j], sc.qhat0[j], sc.vhat0[j], 0.0, 1.0]) for j in (0, 1)]
    for imp in r.impacts:
        z = np.array([expm(Ms[j] * imp.time) @ z0[j] for j in (0, 1)])
        i = table.edge_names.index(imp.edge)
        n = table.normals[i]
        p = table.fold(z[:, 0])
        assert abs(n @ p - table.offsets[i]) <= 1e-12 * table.scale, imp
        vb, va = np.array(imp.v_before), np.array(imp.v_after)
        assert np.linalg.norm(vb) == pytest.approx(np.linalg.norm(z[:, 1]), abs=1e-12), imp
        assert n @ vb > 0, imp
        np.testing.assert_allclose(va, vb - 2 * (n @ vb) * n, rtol=0, atol=1e-12)


# ------------------------------------------------------------ free ball
@pytest.mark.parametrize("table", TABLES, ids=IDS)
def test_free_ball_impact_times_are_the_ray_cast_ones(table):
    rng = np.random.default_rng(5)
    q0 = table.sample(rng, 1)[0] * 0.8 + 0.2 * table.centroid
    v = rng.normal(size=table.dim)
    v *= 1.7 / np.linalg.norm(v)
    t = np.linspace(0.0, 20.0, 201)
    r = simulate_free_ball(table, q0, v, t)
    ray = free_ball_impacts(table, q0, v, 20.0)
    assert len(ray) >= 15
    assert [e for _, e in ray] == [i.edge for i in r.impacts]
    assert np.max(np.abs(np.subtract([tt for tt, _ in ray], [i.time for i in r.impacts]))) < 1e-9
    # and the unfolded motion is the straight line
    assert np.max(np.abs(r.q_inf - (q0 + t[:, None] * v))) < 1e-9


@pytest.mark.parametrize("table", TRIANGLES, ids=IDS[:3])
@pytest.mark.parametrize("vertex", [0, 1, 2])
def test_vertex_hit_continues_straight(table, vertex):
    """A ball aimed at a vertex: the copy changes by both edges at once, q_inf stays straight."""
    q0 = table.centroid
    target = table.vertices[vertex]
    v = (target - q0) / np.linalg.norm(target - q0)
    t_hit = np.linalg.norm(target - q0)
    t = np.linspace(0.0, 3 * t_hit, 61)
    r = simulate_free_ball(table, q0, v, t)
    assert np.max(np.abs(r.q_inf - (q0 + t[:, None] * v))) < 1e-9
    assert np.all(table.contains(r.q, 1e-12))
    # straight through a vertex of angle pi/m the line crosses the m mirrors through it: m impacts
    a, b = table.vertices[vertex - 1] - target, table.vertices[(vertex + 1) % 3] - target
    m = round(np.pi / np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
    first = [i for i in r.impacts if abs(i.time - t_hit) < 1e-9]
    assert len(first) == m
    assert [tt for tt, _ in free_ball_impacts(table, q0, v, t[-1])].count(first[0].time) <= m
    # after the vertex the ball comes back out of it, moving away: q = vertex + (t - t_hit) w
    k = np.searchsorted(t, 1.5 * t_hit)
    assert np.linalg.norm(r.q[k] - target) == pytest.approx(0.5 * t_hit, abs=1e-9)
    # the closed-loop exact solver folds the same straight line through the vertex
    assert np.allclose(table.fold(q0 + t[:, None] * v), r.q, atol=1e-9)
    # and in closed loop (ball on the reference, observer exact) both solvers pass the vertex
    # with the same number of impacts (the order around a vertex is either way round)
    sc = Scenario(table, FreeBallReference(table, q0, v), q0=q0, dq0=v, qhat0=q0, vhat0=v, horizon=t[-1], points=61)
    hy, ex = simulate_reflection(sc), simulate_reflection_exact(sc)
    assert np.max(np.abs(hy.q_inf - (q0 + t[:, None] * v))) < 1e-12
    assert np.max(np.abs(ex.q_inf - (q0 + t[:, None] * v))) < 1e-12
    assert sum(abs(i.time - t_hit) < 1e-9 for i in hy.impacts) == m
    assert sum(abs(i.time - t_hit) < 1e-9 for i in ex.impacts) == m
    assert np.allclose(hy.q, ex.q, atol=1e-12) and np.allclose(hy.c, ex.c, atol=1e-12)


@pytest.mark.parametrize("table", TRIANGLES, ids=IDS[:3])
@pytest.mark.parametrize("vertex", [0, 1, 2])
def test_a_pass_just_beside_a_vertex_crosses_its_mirrors_one_at_a_time(table, vertex):
    """A ball aimed 3e-8 beside a vertex crosses the mirrors through it 1e-8 to 1e-7 s apart: separate
    impacts at the ray caster's times (not one vertex hit), in its order."""
    q0 = table.centroid
    target = table.vertices[vertex]
    d = (target - q0) / np.linalg.norm(target - q0)
    v = target + 3e-8 * np.array([-d[1], d[0]]) - q0
    v /= np.linalg.norm(v)
    sc = Scenario(table, FreeBallReference(table, q0, v), q0=q0, dq0=v, qhat0=q0, vhat0=v, horizon=2.0, points=21)
    r = simulate_exact(sc)
    ray = [(t, e) for t, e in free_ball_impacts(table, q0, v, 2.0) if t < 2.0]
    near = [t for t, _ in ray if abs(t - np.linalg.norm(target - q0)) < 1e-6]
    assert len(near) >= 2 and np.min(np.diff(near)) > 1e-8
    assert [i.edge for i in r.impacts] == [e for _, e in ray]
    np.testing.assert_allclose([i.time for i in r.impacts], [t for t, _ in ray], rtol=0, atol=1e-12)


# ------------------------------------------------------------ decay rate
@pytest.mark.parametrize("name", ["equilateral", "30-60-90", "box3"])
def test_decay_rate_matches_the_eigenvalues(name):
    table = TABLES[IDS.index(name)]
    y0, v, q0, dq0 = RUNS[name]
    # per axis: observer s^2 + 3 s + 2 (-1, -2), controller s^2 + 5 s + 6 (-2, -3): rate 1, simple
    sc = Scenario(table, FreeBallReference(table, y0, v), gains=[3.0, 2.0, 5.0, 6.0], q0=q0, dq0=dq0, horizon=20.0,
                  points=401)
    assert sc.decay_rate() == pytest.approx(1.0)
    r = simulate_reflection(sc)
    assert len(r.impacts) >= 10
    win = (r.t >= 8.0) & (r.t <= 18.0)
    slope = np.polyfit(r.t[win], np.log(r.tracking_error_inf[win]), 1)[0]
    assert -slope == pytest.approx(1.0, rel=0.02)
    # in the table the error is no larger (fold is 1-Lipschitz)
    assert np.all(r.tracking_error[win] <= r.tracking_error_inf[win] * (1 + 1e-9) + 1e-12)


# -------------------------------------------------------------- the rest
def test_sampled_trajectory_unfolds_to_the_straight_line():
    table = Triangle306090(1.0)
    q0, v = np.array([0.3, 0.4]), np.array([0.9, -0.55])
    t = np.linspace(0.0, 10.0, 2001)
    y = simulate_free_ball(table, q0, v, t).q
    u = unfold_sampled(table, t, y)
    assert np.max(np.abs(u.y_inf - (q0 + t[:, None] * v))) < 1e-9


@pytest.mark.parametrize("table", TABLES, ids=IDS)
def test_torus_map_is_periodic_and_one_to_one_on_the_cell(table):
    rng = np.random.default_rng(3)
    x = rng.uniform(-5, 5, (300, table.dim))
    B = table.lattice_basis
    k = rng.integers(-3, 4, (300, table.dim))
    assert np.allclose(torus_map(table, x), torus_map(table, x + k @ B.T), atol=1e-12)
    cell = rng.random((400, table.dim)) @ B.T
    X = torus_map(table, cell)
    d_img = np.linalg.norm(X[:, None] - X[None], axis=-1)
    d_src = np.linalg.norm(cell[:, None] - cell[None], axis=-1)
    off = ~np.eye(len(cell), dtype=bool)
    assert np.all(d_img[off] > 0.01 * np.minimum(d_src[off], 1e-3))  # distinct points stay distinct


def test_csv_columns_generalise_the_rectangles(tmp_path):
    assert csv_columns(2) == CSV_COLUMNS
    cols = csv_columns(3)
    assert cols[:4] == ("t", "q1", "q2", "q3") and cols[-1] == "vhat3" and len(cols) == 1 + 8 * 3
    box = Box(1.0, 0.7, 0.5)
    sc = Scenario(box, FreeBallReference(box, *RUNS["box3"][:2]), q0=RUNS["box3"][2], horizon=2.0, points=21)
    path = simulate_reflection_exact(sc).save(tmp_path / "run.csv")
    head = path.read_text().splitlines()[0]
    assert head == ",".join(cols)


def test_bad_input_names_the_parameter():
    with pytest.raises(ValueError, match="side length a"):
        EquilateralTriangle(-1.0)
    with pytest.raises(ValueError, match="short leg a"):
        make_shape("30-60-90", 0.0)
    with pytest.raises(ValueError, match="shape must be one of"):
        make_shape("pentagon", 1.0)
    with pytest.raises(ValueError, match="box side L2"):
        Box(1.0, float("nan"), 1.0)
    tri = EquilateralTriangle(1.0)
    ref = FreeBallReference(tri, [0.3, 0.2], [1, 0])
    with pytest.raises(ValueError, match=r"q0 .* outside"):
        Scenario(tri, ref, q0=[0.9, 0.9])
    with pytest.raises(ValueError, match="edge indices"):
        Scenario(tri, ref, copy0=(3,))
    with pytest.raises(ValueError, match=r"restitution e = 0\.9 < 1 needs the contact model"):
        Scenario(tri, ref, restitution=0.9)


# ------------------------------------------------------------------ claims
@pytest.fixture(scope="module")
def shape_claims():
    from billiard_unfolding.derivations import run_shape_claims

    return {r.id: r for r in run_shape_claims()}


def test_every_shape_claim_holds(shape_claims):
    from billiard_unfolding.derivations import shape_claim_ids

    assert list(shape_claims) == list(shape_claim_ids())
    assert len(shape_claims) == 20
    assert {r.verdict for r in shape_claims.values()} == {"holds"}


def test_a_wrong_lattice_fails_its_claims(monkeypatch):
    """The claims are not vacuous: halve the equilateral triangle's lattice basis."""
    import sympy as sp
    from billiard_unfolding.derivations import shapes as dshapes

    class Wrong(EquilateralTriangle):
        def exact_lattice_basis(self, params=None):
            return super().exact_lattice_basis(params) / 2

    _, params, label = dshapes.TABLES["equilateral"]
    monkeypatch.setitem(dshapes.TABLES, "equilateral", (Wrong(1.0), params, label))
    dshapes._exact.cache_clear()
    try:
        assert dshapes.equilateral_group().verdict == "fails"
        assert dshapes.equilateral_torus().verdict == "holds"  # any lattice gives a torus
    finally:
        dshapes._exact.cache_clear()
    assert sp.Symbol("a", positive=True) in params


def test_verify_cli_runs_the_shape_claims():
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    out = CliRunner().invoke(main, ["verify", "--shapes", "--only", "box3_group", "--only", "impact_law"])
    assert out.exit_code == 0, out.output
    assert "box3_group" in out.output and "impact_law" in out.output and "2 claims" in out.output
    bad = CliRunner().invoke(main, ["verify", "--only", "box3_group"])
    assert bad.exit_code != 0 and "unknown claim id" in bad.output


def test_box_edge_crossing_on_an_output_time_counts_both_faces():
    """The reference of the box example crosses the edge x2 = L2, x3 = 0 at t = 34 (a grid time)."""
    from billiard_unfolding import shape_example

    sc = shape_example("box", gains=(3.0, 2.0, 5.0, 6.0), horizon=40.0, points=801)
    hy, ex = simulate_reflection(sc), simulate_reflection_exact(sc)
    at34 = sorted(i.edge for i in ex.impacts if abs(i.time - 34.0) < 1e-6)
    assert at34 == ["x2=L2", "x3=0"]
    assert impacts_agree(hy.impacts, ex.impacts)  # simultaneous reflections commute: any order


def test_figure_scripts_write_their_pngs(tmp_path):
    from billiard_unfolding.repro import SETS, run_figures

    options = {"shapes_triangle_tilings": {"shapes": ["30-60-90"]}, "shapes_triangle_tori": {"shapes": ["equilateral"]},
               "shapes_triangle_tracking": {"shapes": ["right-isosceles"], "horizon": 12.0, "points": 241},
               "shapes_box3d_run": {"horizon": 12.0, "points": 241}}
    assert set(options) == set(SETS["shapes"][0])
    for res in run_figures(tmp_path, SETS["shapes"][0], echo=None, **options):
        assert res["files"] and all((tmp_path / f).stat().st_size > 5000 for f in res["files"])
    assert len(list(tmp_path.glob("*.png"))) == 4


# ------------------------------------------------------------------- CLI
def test_simulate_shape_cli_writes_the_runs_columns(tmp_path):
    from billiard_unfolding import shape_example
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    run = CliRunner()
    out = tmp_path / "box.csv"
    res = run.invoke(main, ["simulate", "--shape", "box", "--size", "1", "--size", "0.7", "--size", "0.5",
                            "--method", "exact", "--horizon", "10", "--points", "101", "--out", str(out)])
    assert res.exit_code == 0, res.output
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text().splitlines()[0] == ",".join(csv_columns(3)) and data.shape == (101, 25)
    ref = simulate_reflection_exact(shape_example("box", horizon=10.0, points=101))
    assert np.allclose(data, ref.table_columns(), rtol=0, atol=1e-15)
    out2 = tmp_path / "tri.csv"
    res = run.invoke(main, ["simulate", "--shape", "30-60-90", "--size", "2", "--start", "0.5", "--start", "0.5",
                            "--ref-start", "1", "--ref-start", "0.2", "--ref-velocity", "0.5", "--ref-velocity", "0.4",
                            "--axis-gains", "3", "2", "5", "6", "--horizon", "10", "--points", "101",
                            "--out", str(out2)])
    assert res.exit_code == 0, res.output
    assert "impacts" in res.output and out2.read_text().splitlines()[0] == ",".join(CSV_COLUMNS)
    # the rectangle's --ball / --reference and the per-axis options are one option set on every 2-D table
    out3 = tmp_path / "tri2.csv"
    res = run.invoke(main, ["simulate", "--shape", "30-60-90", "--size", "2", "--ball", "0.5", "0.5", "1", "-0.3",
                            "--reference", "1", "0.2", "0.5", "0.4", "--axis-gains", "3", "2", "5", "6",
                            "--horizon", "10", "--points", "101", "--out", str(out3)])
    assert res.exit_code == 0, res.output
    assert np.array_equal(np.loadtxt(out2, delimiter=",", skiprows=1), np.loadtxt(out3, delimiter=",", skiprows=1))


def test_simulate_cli_refuses_options_that_do_not_fit_the_table():
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    run = CliRunner()
    res = run.invoke(main, ["simulate", "--shape", "equilateral", "--table", "3", "1"])
    assert res.exit_code == 2 and "--table gives the rectangle's sides" in res.output and "--size" in res.output
    res = run.invoke(main, ["simulate", "--size", "2"])
    assert res.exit_code == 2 and "the rectangle has 2 sides" in res.output
    res = run.invoke(main, ["simulate", "--shape", "box", "--size", "1", "--size", "2", "--size", "3", "--ball",
                            "0.1", "0.1", "0", "0"])
    assert res.exit_code == 2 and "--ball holds 2 axes; this table has 3" in res.output
    res = run.invoke(main, ["simulate", "--shape", "equilateral", "--restitution", "0.9"])
    assert res.exit_code == 2 and "e must be 1" in res.output
    res = run.invoke(main, ["simulate", "--shape", "equilateral", "--size", "0"])
    assert res.exit_code == 2 and "side length a must be a finite number > 0" in res.output
    res = run.invoke(main, ["simulate", "--shape", "box", "--size", "1", "--size", "2"])
    assert res.exit_code == 2 and "--ref-start" in res.output


def test_impacts_agree_is_strict_about_times_and_edges():
    a = [Impact(1.0, "B", (0, 0), (0, 0)), Impact(1.0, "R", (0, 0), (0, 0))]
    assert impacts_agree(a, a[::-1])
    assert not impacts_agree(a, [a[0], Impact(1.0, "L", (0, 0), (0, 0))])
    assert not impacts_agree(a, [a[0], Impact(1.1, "R", (0, 0), (0, 0))])
    assert not impacts_agree(a, a[:1])


# ------------------------------------------------------- a curved reference
@pytest.mark.parametrize("name", ["equilateral", "box3"])
def test_a_curved_reference_is_tracked_at_the_predicted_rate(name):
    """A curved y_inf (its second derivative enters the law as feedforward)."""
    table = TABLES[IDS.index(name)]
    n = table.dim

    import casadi as ca

    def ref(t):  # CasADi's functions work on numbers, arrays and symbols
        return [0.3 + 0.3 * t + 0.2 * ca.sin(t), 0.2 + 0.2 * t + 0.1 * ca.cos(2 * t), 0.25 + 0.1 * ca.sin(3 * t)][:n]

    q0 = table.centroid
    sc = Scenario(table, UnfoldedReference.from_position(table, ref), gains=[3.0, 2.0, 5.0, 6.0], q0=q0,
                  horizon=30.0, points=601)
    assert np.allclose(sc.y_inf([0.0, 1.0])[1], [float(c) for c in ref(1.0)])
    r = simulate_reflection(sc)
    assert len(r.impacts) >= 10
    win = (r.t >= 8.0) & (r.t <= 18.0)
    assert -np.polyfit(r.t[win], np.log(r.tracking_error_inf[win]), 1)[0] == pytest.approx(1.0, rel=0.02)
    assert r.tracking_error_inf[-1] < 1e-9
    with pytest.raises(ValueError, match="method 'exact' needs a free-ball reference"):
        simulate_reflection_exact(sc)
    with pytest.raises(ValueError, match=f"must return the {n} components"):
        UnfoldedReference.from_position(table, lambda t: [t] * (n + 1))
