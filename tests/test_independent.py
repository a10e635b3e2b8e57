"""Independent expected values: each solver checked against something it does not share.

* Theorem 2: with ``sigma^2 = 1`` the errors ``(q - y, dq - dy, q - qhat, dq - vhat)`` of each
  axis obey ``e' = A e`` with ``A`` written from law (4) (``tests/analytic.py``), whatever the (admissible)
  reference; so ``e(t) = expm(A t) e(0)`` (scipy), for references with ``ddy != 0``
  (the feed-forward term of (4)) and for the free ball.  The sampled loop (co-simulation
  of the FMUs) tends to the same prediction at order 1 in the step.
* Impacts: a small event-driven simulator of the ball under a constant force (``tests/analytic.py``:
  each axis a parabola, the impact time the root of a quadratic, the normal velocity
  reversed and scaled by e, the tangential kept) against every plant: the CasADi hybrid
  plant, the zero-order-hold plant (its CasADi segment Function and the compiled step the
  plant FMU shares) and the plant FMU; the closed loop's impacts (exact and hybrid) obey
  the reflection law and agree with each other.
"""

from __future__ import annotations

import numpy as np
import pytest
from analytic import error_states, flights, law4_matrix, theorem2_deviation
from billiard_unfolding import (
    Gains,
    HeldForcePlant,
    Table,
    UnfoldedReference,
    paper_example,
    simulate,
    simulate_plant,
)
from scipy.linalg import expm

T31 = Table(3.0, 1.0)


#: admissible references with ddy != 0 (unfolded form): crossing edges, inside P, accelerating
REFERENCES = {
    "sine": (lambda t: [1 + 0.8 * t, 0.5 + 0.3 * np.sin(t) + 0.2 * t],
             lambda t: [0.8 + 0 * t, 0.3 * np.cos(t) + 0.2],
             lambda t: [0 * t, -0.3 * np.sin(t)]),
    "inside": (lambda t: [1.5 + 0.8 * np.cos(0.7 * t), 0.5 + 0.3 * np.sin(1.1 * t)],
               lambda t: [-0.56 * np.sin(0.7 * t), 0.33 * np.cos(1.1 * t)],
               lambda t: [-0.392 * np.cos(0.7 * t), -0.363 * np.sin(1.1 * t)]),
    "accelerating": (lambda t: [0.5 + 0.1 * t + 0.02 * t**2, 0.3 - 0.4 * t + 0.5 * np.sin(0.5 * t)],
                     lambda t: [0.1 + 0.04 * t, -0.4 + 0.25 * np.cos(0.5 * t)],
                     lambda t: [0.04 + 0 * t, -0.125 * np.sin(0.5 * t)]),
}
GAINS = Gains((2.0, 1.5, 1.2, 2.0), (1.5, 2.0, 2.5, 1.2))


def reference_scenario(name, horizon=15.0, points=151):
    ref = UnfoldedReference(T31, *REFERENCES[name])
    return paper_example(reference=ref, copy0=(0, 0), q0=np.array([1.2, 0.4]), dq0=np.array([0.5, -0.3]),
                         qhat0=np.array([0.9, 0.6]), vhat0=np.array([0.2, 0.1]), horizon=horizon,
                         points=points).replace(gains=GAINS)


# ------------------------------------------------------------------ Theorem 2: the errors
@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_hybrid_tracks_non_free_references_as_theorem2_predicts(name):
    s = reference_scenario(name)
    r = simulate(s)
    assert np.abs(s.reference.ddy_inf(s.t)).max() > 0.03  # the feed-forward term matters
    assert theorem2_deviation(r, GAINS) < 1e-8
    assert r.tracking_error_inf[0] > 0.1 and r.tracking_error_inf[-1] < 1e-4
    # tracked through impacts, except the reference inside P (the ball then stays off the edges)
    assert len(r.impacts) >= 5 if name != "inside" else len(r.impacts) == 0


def test_exact_solver_errors_follow_theorem2(rng):
    from billiard_unfolding import FreeBallReference, Scenario

    for _ in range(3):
        tab = Table(*rng.uniform(0.8, 3.0, 2))
        g = Gains(tuple(rng.uniform(0.5, 3, 4)), tuple(rng.uniform(0.5, 3, 4)))
        s = Scenario(tab, FreeBallReference(tab, rng.uniform(0, 1, 2) * tab.lengths, rng.uniform(-1.5, 1.5, 2)), g,
                     q0=rng.uniform(0, 1, 2) * tab.lengths, dq0=rng.uniform(-2, 2, 2),
                     copy0=tuple(rng.integers(-2, 3, 2)), qhat0=rng.normal(size=2), vhat0=rng.normal(size=2),
                     horizon=20.0, points=201)
        r = simulate(s, method="exact")
        assert len(r.impacts) > 3
        assert theorem2_deviation(r, g) < 1e-9


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_cosim_tracks_non_free_references_at_order_one(fmu_dir, name):
    """The sampled loop (controller FMU + plant FMU, the reference through yext, dyext,
    ddyext) tends to Theorem 2's prediction at order 1 in the step h."""
    from billiard_unfolding.cosim import cosimulate

    s = reference_scenario(name)
    dev = []
    for step in (0.01, 0.005):
        r = cosimulate(s, step=step, plant="fmu", fmu_dir=fmu_dir)
        dev.append(theorem2_deviation(r, GAINS, columns=2))  # q - y, dq - dy
        assert r.tracking_error_inf[r.t >= 10].max() < 3e-3
    assert dev[0] < 1.5e-2 and 0.4 < dev[1] / dev[0] < 0.6, dev


# ------------------------------------------------------------------------ impacts
#: (table, q0, v0, constant force, e): free and forced flights, elastic and not
FLIGHTS = [
    ((3.0, 1.0), (1.3, 0.35), (1.1, -0.73), (0.0, 0.0), 1.0),
    ((3.0, 1.0), (1.3, 0.35), (1.1, -0.73), (0.0, 0.0), 0.7),
    ((2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 1.0),
    ((2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 0.8),
]
HORIZON = 12.0


def assert_impacts_match(got, expected, tol):
    """``got``: (time, wall, v_before, v_after) rows, the same impacts as ``expected``."""
    assert len(expected) >= 6
    assert [w for _, w, _, _ in got] == [w for _, w, _, _ in expected]
    for (t, _, vb, va), (te, _, vbe, vae) in zip(got, expected, strict=True):
        assert abs(t - te) <= tol
        np.testing.assert_allclose(vb, vbe, atol=tol)
        np.testing.assert_allclose(va, vae, atol=tol)


@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS)
def test_hybrid_plant_impacts_are_analytic_reflections(L, q0, v0, a, e):
    expected = flights(L, q0, v0, a, e, HORIZON)
    r = simulate_plant(Table(*L), q0, v0, np.linspace(0, HORIZON, 25), force=lambda t: [a[0] + 0 * t, a[1] + 0 * t],
                       restitution=e)
    # velocities: the state at the located event, up to ~1e-6 s past the crossing (|a| <= 0.37)
    assert_impacts_match([(i.time, i.edge, i.v_before, i.v_after) for i in r.impacts], expected, 1e-6)
    # the same plant stepped under the force held over steps of 0.25 s (co-simulation's casadi plant)
    pl = HeldForcePlant(Table(*L), q0, v0, restitution=e)
    for k in range(round(HORIZON / 0.25)):
        pl.step(0.25 * k, 0.25, a)
    assert_impacts_match([(i.time, i.edge, i.v_before, i.v_after) for i in pl.impacts], expected, 1e-6)


@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS)
def test_zoh_plant_impacts_are_analytic_reflections(L, q0, v0, a, e):
    """The zero-order-hold plant, compiled (native.zoh_step, the plant FMU's C loop) and as
    the CasADi segment Function driven segment by segment from Python."""
    from billiard_unfolding.native import zoh_step
    from billiard_unfolding.sampled import zoh_segment_function

    expected = flights(L, q0, v0, a, e, HORIZON)
    walls = ("R", "T", "L", "B")
    # compiled, in steps of 0.37 s (several impacts per step for some)
    q, dq, k, c, got = np.array(q0, float), np.array(v0, float), (0, 0), (0, 0), []
    for n in range(round(HORIZON / 0.375)):
        q, dq, k, c, ev = zoh_step(q, dq, a, L, e=e, h=0.375, contact=k, copy=c, t0=n * 0.375)
        got += [(r[0], walls[int(r[1])], tuple(r[2:4]), tuple(r[4:6])) for r in ev]
    assert_impacts_match(got, expected, 1e-12)
    # the CasADi Function, one segment (impact) at a time
    f = zoh_segment_function()
    x, k, c, t, got = np.r_[q0, v0], np.zeros(2), np.zeros(2), 0.0, []
    while t < HORIZON:
        x, k, c, tau, hit, vb = (np.array(o).ravel() for o in f(x, k, c, a, [*L, e, 1e-6], HORIZON - t))
        t += float(tau[0])
        got += [(t, walls[i], tuple(vb), tuple(x[2:])) for i in range(4) if hit[i]]
    assert_impacts_match(got, expected, 1e-12)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("L", "q0", "v0", "a", "e"), FLIGHTS[1::2])
def test_plant_fmu_impacts_are_analytic_reflections(fmu_dir, version, L, q0, v0, a, e):
    """Co-Simulation steps of 0.01 s: ``t_impact_*`` and the velocity ``dq`` after each step
    with one impact equal the reflection computed here."""
    from billiard_unfolding.cosim.loop import _Slave

    expected = flights(L, q0, v0, a, e, HORIZON)
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1]}
    p = _Slave(fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu", start, "reflections")
    walls = ("R", "T", "L", "B")
    try:
        tv = [p.vr[f"t_impact_{w}"] for w in walls]
        cv = [p.vr[f"impacts_{w}"] for w in walls]
        dv = [p.vr["dq1"], p.vr["dq2"]]
        h, counts, got = 0.01, [0, 0, 0, 0], []
        for n in range(round(HORIZON / h)):
            t_end = (n + 1) * h
            p.step(n * h, h)
            times, c, dq = p.get_reals(tv), p.get_ints(cv), np.array(p.get_reals(dv))
            for w in range(4):
                if c[w] > counts[w]:
                    assert c[w] == counts[w] + 1
                    ti = times[w]
                    # free flight since the impact: back to the velocity just after it
                    va = dq - np.asarray(a) * (t_end - ti)
                    got.append((ti, walls[w], None, tuple(va)))
                counts[w] = c[w]
    finally:
        p.close()
    got.sort(key=lambda g: g[0])
    assert [w for _, w, _, _ in got] == [w for _, w, _, _ in expected]
    for (t, _, _, va), (te, _, _, vae) in zip(got, expected, strict=True):
        assert abs(t - te) <= 1e-9
        np.testing.assert_allclose(va, vae, atol=1e-9)


def _normal(wall):
    return {"R": (0, 1.0), "L": (0, -1.0), "T": (1, 1.0), "B": (1, -1.0)}[wall]


def assert_reflection(impact, e, tol):
    """The edge's normal velocity points out of P before, reversed and scaled by e after; the tangential kept."""
    j, out = _normal(impact.edge)
    vb, va = np.array(impact.v_before), np.array(impact.v_after)
    assert vb[j] * out > 0, impact
    assert va[j] == pytest.approx(-e * vb[j], abs=tol), impact
    assert va[1 - j] == pytest.approx(vb[1 - j], abs=tol), impact


def test_closed_loop_impacts_exact_and_hybrid_reflect_and_agree():
    s = paper_example(horizon=30.0, points=301)
    ex, hy = simulate(s, method="exact"), simulate(s, method="hybrid")
    assert len(ex.impacts) == len(hy.impacts) > 10
    # the speed of each axis at an impact from Theorem 2: |dq_inf| = |dy + (expm(A t) e(0))_2|
    e0 = [error_states(ex, j)[0] for j in (0, 1)]
    A = [law4_matrix(*s.gains.axis(j)) for j in (0, 1)]
    for a, b in zip(ex.impacts, hy.impacts, strict=True):
        assert_reflection(a, 1.0, 1e-12)
        assert_reflection(b, 1.0, 1e-9)
        assert a.edge == b.edge and abs(a.time - b.time) < 1e-7
        np.testing.assert_allclose(a.v_before, b.v_before, atol=1e-5)  # the hybrid's event is ~1e-6 s late
        speed = [abs(s.reference.velocity[j] + (expm(A[j] * a.time) @ e0[j])[1]) for j in (0, 1)]
        np.testing.assert_allclose(np.abs(a.v_before), speed, atol=1e-9)


@pytest.mark.parametrize("e", [0.9, 0.6])
def test_closed_loop_impacts_with_restitution_reflect(e):
    """Hybrid and sampled closed loops with e < 1: every impact obeys v_n -> -e v_n (Remark 3)."""
    from billiard_unfolding.studies import simulate_sampled

    s = paper_example(horizon=20.0, points=201, restitution=e)
    for r, tol in ((simulate(s), 1e-5), (simulate_sampled(s, h=0.01), 1e-12)):
        impacts = [i for i in r.impacts if np.any(i.v_after)]  # an entry into resting contact has v_after 0
        assert len(impacts) >= 5
        for i in impacts:
            assert_reflection(i, e, tol)

