"""Every table through the one toolkit: the same Scenario, simulate (hybrid and exact) and sweep.

The tables: the paper's rectangle, the three triangles whose reflections tile the plane and
boxes in 2, 3 and 4 dimensions.  Independent references: the free ball's impacts by ray
casting in P (no unfolding), the closed form against the hybrid model, and Theorem 2's
error decay.
"""

from __future__ import annotations

import numpy as np
import pytest
from billiard_unfolding import (
    Box,
    EquilateralTriangle,
    FreeBallReference,
    Impact,
    RightIsoscelesTriangle,
    Scenario,
    Table,
    Triangle306090,
    free_ball_impacts,
    impacts_agree,
    simulate,
)
from billiard_unfolding.studies import SweepSpec, run_scenario, run_sweep
from hypothesis import given, settings
from hypothesis import strategies as st

TABLES = {
    "rectangle": Table(3.0, 1.0),
    "equilateral": EquilateralTriangle(1.0),
    "right-isosceles": RightIsoscelesTriangle(1.3),
    "30-60-90": Triangle306090(0.8),
    "box2": Box(1.2, 0.7),
    "box3": Box(1.0, 0.7, 0.5),
    "box4": Box(1.0, 0.7, 0.5, 0.9),
}


def _scenario(table, horizon=30.0, points=301) -> Scenario:
    """A ball away from the reference, the observer at 0, gains with a simple dominant eigenvalue -1."""
    rng = np.random.default_rng(7)
    y0, q0 = table.sample(rng, 2)
    v = np.linspace(0.5, 0.3, table.dim)
    return Scenario(table, FreeBallReference(table, y0, v), gains=(3.0, 2.0, 5.0, 6.0), q0=q0,
                    dq0=np.linspace(-0.4, 0.6, table.dim), horizon=horizon, points=points)


@pytest.mark.parametrize("name", list(TABLES))
def test_hybrid_and_exact_agree_on_every_table(name):
    table = TABLES[name]
    sc = _scenario(table)
    hy, ex = simulate(sc, method="hybrid"), simulate(sc, method="exact")
    assert hy.dim == ex.dim == table.dim and hy.table == table
    assert len(ex.impacts) >= 10
    assert impacts_agree(hy.impacts, ex.impacts, atol=1e-6)
    assert np.max(np.abs(hy.q_inf - ex.q_inf)) <= 1e-8
    assert np.all(table.contains(hy.q, 1e-9 * table.scale)) and np.all(table.contains(ex.q, 1e-9 * table.scale))
    # Theorem 2 on every axis: the errors settle at the rate of the gains (1 here)
    assert ex.tracking_error_inf[-1] < 10 * np.exp(-0.9 * sc.horizon)


@pytest.mark.parametrize("name", list(TABLES))
def test_a_free_ball_hits_the_edges_the_ray_count_gives(name):
    """No force (the reference is the ball): the closed form's impacts are the ray-cast ones in P."""
    table = TABLES[name]
    rng = np.random.default_rng(11)
    q0 = table.sample(rng, 1)[0]
    v = rng.normal(size=table.dim)
    sc = Scenario(table, FreeBallReference(table, q0, v), q0=q0, dq0=v, qhat0=q0, vhat0=v, horizon=6.0, points=61)
    ex = simulate(sc, method="exact")
    rays = [(t, e) for t, e in free_ball_impacts(table, q0, v, 6.0) if t < 6.0]
    assert [round(i.time, 7) for i in ex.impacts] == pytest.approx([round(t, 7) for t, _ in rays], abs=1e-7)
    by_time = {}
    for t, e in rays:
        by_time.setdefault(round(t, 6), set()).add(e)
    assert all(i.edge in by_time[round(i.time, 6)] for i in ex.impacts)


def test_a_sweep_runs_every_table(tmp_path):
    """One spec format for every table: its rows give the same runs as simulate on the same scenario."""
    specs = {
        "rectangle": {"shape": "rectangle"},
        "equilateral": {"shape": "equilateral", "L1": 1.0},
        "right-isosceles": {"shape": "right-isosceles", "L1": 1.3},
        "30-60-90": {"shape": "30-60-90", "L1": 0.8},
        "box2": {"shape": "box", "size": [1.2, 0.7], "position": [0.3, 0.2], "reference": [0.6, 0.5, 0.4, 0.3]},
        "box3": {"shape": "box"},
        "box4": {"shape": "box", "size": [1.0, 0.7, 0.5, 0.9]},
    }
    rows = []
    for name, base in specs.items():
        spec = SweepSpec.from_dict({"sweep": {"samples": 1}, "base": {**base, "horizon": 20.0, "points": 201}})
        row = spec.scenarios()[0]
        out = run_scenario(row)
        assert out["error"] == "", (name, out["error"])
        from billiard_unfolding.studies.spec import build_scenario

        sc = build_scenario(row)
        assert sc.table == TABLES[name]  # the spec's table (a default one: the table's canonical run)
        direct = simulate(sc, method="exact")
        assert out["impacts"] == len(direct.impacts)
        assert out["final_error"] == pytest.approx(float(direct.tracking_error[-1]), rel=1e-9, abs=1e-15)
        rows.append(out)
    # and the Dask sweep on a grid over the shapes, in one process
    spec = SweepSpec.from_dict({"base": {"horizon": 10.0, "points": 101},
                                "grid": {"shape": ["rectangle", "equilateral", "box"]}})
    table = run_sweep(spec, tmp_path / "sweep", in_process=True, progress=False).table
    assert list(table["shape"]) == ["rectangle", "equilateral", "box"]
    assert (table["error"] == "").all() and (table["impacts"] > 0).all()


def test_the_sampled_controllers_refuse_other_tables():
    spec = SweepSpec.from_dict({"base": {"shape": "equilateral", "sampling_period": 0.05}})
    out = run_scenario(spec.scenarios()[0])
    assert "rectangle only" in out["error"]


def _axis_loop(L, e, gains, y0, v, q0, dq0, t_out):
    """One axis of a box in closed loop, written here from (1), (2), (4): an event loop of scipy.

    The state in P ``(q, dq, qh, vh)`` with the unfolding ``q_inf = c + s q`` carried across the
    impacts (``dq -> -e dq`` on a face, ``s -> -s``, ``c`` so that ``q_inf`` is continuous); the
    observer starts at 0.  Returns ``q_inf`` on ``t_out`` and the impacts ``(time, side)``.
    """
    from scipy.integrate import solve_ivp

    l1, l2, k1, k2 = gains
    c, s, t0 = 0.0, 1.0, 0.0
    x = np.array([q0, dq0, 0.0, 0.0])
    q_inf = np.empty(len(t_out))
    impacts = []

    def rhs(t, z):
        q, _dq, qh, vh = z
        a = k1 * (v - vh) + k2 * (y0 + v * t - qh)
        return [z[1], s * a, vh + l1 * (c + s * q - qh), a + l2 * (c + s * q - qh)]

    def face0(t, z):
        return z[0]

    def face1(t, z):
        return L - z[0]

    face0.terminal = face1.terminal = True
    face0.direction = face1.direction = -1
    while True:
        sol = solve_ivp(rhs, (t0, t_out[-1]), x, events=(face0, face1), rtol=1e-12, atol=1e-14, dense_output=True)
        hits = [(ev[0], side) for side, ev in enumerate(sol.t_events) if len(ev) and ev[0] > t0]
        t1 = min(hits)[0] if hits else t_out[-1]
        sel = (t_out >= t0) & ((t_out < t1) if hits else (t_out <= t1))
        q_inf[sel] = c + s * sol.sol(t_out[sel])[0]
        if not hits:
            return q_inf, impacts
        side = min(hits)[1]
        z = sol.sol(t1)
        impacts.append((t1, side))
        if side:
            c += 2 * s * L
        s = -s
        x = np.array([side * L, -e * z[1], z[2], z[3]])
        t0 = t1


@pytest.mark.parametrize("e", [0.9, 0.7])
def test_a_3d_box_with_restitution_agrees_with_an_independent_event_loop(e):
    """The contact model on a 3-D box, e < 1: each axis is the 1-D loop, stepped by scipy's event location."""
    box = Box(1.0, 0.7, 0.5)
    y0, v = np.array([0.2, 0.3, 0.1]), np.array([0.5, 0.3, 0.35])
    q0, dq0 = np.array([0.6, 0.1, 0.4]), np.array([0.0, 0.2, -0.5])
    gains = (3.0, 2.0, 5.0, 6.0)
    sc = Scenario(box, FreeBallReference(box, y0, v), gains=gains, q0=q0, dq0=dq0, horizon=15.0, points=301,
                  restitution=e)
    r = simulate(sc, method="hybrid")
    assert not np.any(r.contact)  # no resting contact in this run: the loop above has none either
    assert len(r.impacts) >= 10
    for j in range(3):
        q_inf, imps = _axis_loop(box.lengths[j], e, gains, y0[j], v[j], q0[j], dq0[j], sc.t)
        assert np.max(np.abs(r.q_inf[:, j] - q_inf)) < 1e-7
        mine = [(i.time, i.edge) for i in r.impacts if i.edge in box.edge_names[2 * j: 2 * j + 2]]
        assert [m[1] for m in mine] == [box.edge_names[2 * j + side] for _, side in imps]
        assert np.allclose([m[0] for m in mine], [t for t, _ in imps], atol=1e-7)
    # the rebound: the normal velocity scaled by -e, the others kept
    for i in r.impacts:
        j = box.edge_names.index(i.edge) // 2
        assert i.v_after[j] == pytest.approx(-e * i.v_before[j], rel=1e-6, abs=1e-9)


def test_the_sampled_loop_names_the_rectangle_on_another_table():
    from billiard_unfolding import shape_example
    from billiard_unfolding.studies import simulate_sampled

    with pytest.raises(ValueError, match="run on the rectangle only"):
        simulate_sampled(shape_example("equilateral", horizon=1.0, points=11), h=0.1)


def test_the_summary_says_whether_the_run_converged_and_why_not():
    from billiard_unfolding import paper_example
    from billiard_unfolding.cli import main
    from click.testing import CliRunner

    r = simulate(paper_example(horizon=60.0, points=601), method="exact")
    s = r.summary()
    assert s["converged"] and s["tolerance"] == 1e-3 and s["final_tracking_error"] < 1e-3
    assert not r.summary(tolerance=s["final_tracking_error"] / 2)["converged"]
    assert "converged" in repr(s) and "{" not in repr(s)  # a table, not a raw dict
    inelastic = simulate(paper_example(horizon=20.0, points=201, restitution=0.9), method="hybrid").summary()
    assert not inelastic["converged"] and "Remark 3" in inelastic["why_not"]
    res = CliRunner().invoke(main, ["simulate", "--restitution", "0.9", "--horizon", "20", "--points", "201"])
    assert res.exit_code == 0 and "converged         no (final |q - y| >= 0.001); restitution e = 0.9" in res.output


@st.composite
def _free_balls(draw):
    """A table of TABLES, a start in P or on an edge, and a velocity (possibly fast, or along the edge)."""
    name = draw(st.sampled_from(list(TABLES)))
    table = TABLES[name]
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q0 = table.sample(rng, 1)[0]
    v = rng.normal(size=table.dim) * draw(st.sampled_from([0.3, 1.0, 5.0, 30.0]))
    on_edge = draw(st.sampled_from([None, "out", "in", "along"]))
    if on_edge is not None:
        i = draw(st.integers(0, len(table.edge_names) - 1))
        n_i, h_i = table.normals[i], table.offsets[i]
        q0 = q0 + (h_i - n_i @ q0) * n_i  # the foot on the edge's line
        if not table.contains(q0, 1e-12 * table.scale):
            return None
        vn = abs(n_i @ v) + 0.1
        v = v - (n_i @ v) * n_i + {"out": vn, "in": -vn, "along": 0.0}[on_edge] * n_i
    return table, q0, v, on_edge


def _rays(table, q0, v, T, along: bool):
    """The ray-cast impacts, or None for a ball sliding along an edge into a vertex: there the
    ray caster's count of the mirrors through the vertex is ambiguous (the ball lies on one)."""
    rays = [Impact(t, e, (), ()) for t, e in free_ball_impacts(table, q0, v, T) if t < T * (1 - 1e-9)]
    times = np.array([i.time for i in rays])
    if along and np.any(np.diff(times) < 1e-9):
        return None
    return rays


@settings(max_examples=60, deadline=None)
@given(_free_balls())
def test_free_ball_impacts_are_the_ray_counts_for_both_solvers(case):
    """Starts on an edge (moving out: an impact at t = 0, not before; in or along: none), fast balls, any table."""
    if case is None:
        return
    table, q0, v, on_edge = case
    T = 1.5
    sc = Scenario(table, FreeBallReference(table, q0, v), q0=q0, dq0=v, qhat0=q0, vhat0=v, horizon=T, points=16)
    ex, hy = simulate(sc, method="exact"), simulate(sc, method="hybrid")
    rays = _rays(table, q0, v, T, on_edge == "along")
    if rays is None:  # sliding into a vertex: the two solvers against each other
        rays = ex.impacts
    assert all(i.time >= 0.0 for i in hy.impacts)
    for r, atol in ((ex, 1e-6), (hy, 1e-5)):
        assert impacts_agree(r.impacts, rays, atol=atol), (r.method, [(i.time, i.edge) for i in r.impacts][:6],
                                                           [(i.time, i.edge) for i in rays][:6])
