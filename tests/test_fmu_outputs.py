"""Every output of both FMUs checked by value against a computation written here.

The outputs are listed from each FMU's modelDescription (fmpy's ``read_model_description``);
each test builds its expected values as a dict keyed by output name and fails if that dict
does not cover every output (a new output without a check fails the suite).

* Controller, Co-Simulation: fed a known smooth unfolded path folded into P (samples away
  from the edge lines, so the true copy index is ``floor(path / L)``); the observer's update
  from its poles ``exp(lambda h)`` (discrete) or from ``expm`` of the continuous observer
  (hold), the force from law (4) on the FMU's own observer outputs, saturated at ``u_max``;
  the free-ball reference ``y0 + vy t`` and an external reference with ``ddy != 0``.
* Controller, Model Exchange: the outputs of fmpy's run against (4) at the output points.
* Plant, Co-Simulation and Model Exchange: the ball under a constant force with restitution, from the
  event-driven flights of ``tests/analytic.py`` (positions, velocities, impact times and
  counts per edge, copy index per axis), and resting contact with ``v_rest``.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from analytic import flight_state, flights
from billiard_unfolding import Gains, Table, paper_example
from billiard_unfolding.cosim.loop import _Slave, fmu_parameters
from scipy.linalg import expm

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")


def outputs(path) -> set[str]:
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return {v.name for v in md.modelVariables if v.causality == "output"}


def observer_map(l1, l2, h, kind):
    """``(Phi, Gam)`` of one axis: ``(qh, vh)+ = Phi (qh, vh) + Gam (m, a)``, written independently.

    discrete: ``Phi = [[1 - K1, h], [-K2, 1]]``, ``Gam = [[K1, h^2/2], [K2, h]]`` with the
    characteristic polynomial of Phi equal to ``(z - z1)(z - z2)``, ``z_i = exp(lambda_i h)``;
    hold: ``expm`` of the continuous observer with ``m`` and ``a`` held.
    """
    if kind == "discrete":
        z = np.exp(np.roots([1.0, l1, l2]).astype(complex) * h)
        s, p = float(np.real(z.sum())), float(np.real(z.prod()))
        K1 = 2.0 - s  # trace: 2 - K1 = z1 + z2
        K2 = (p - 1.0 + K1) / h  # det: 1 - K1 + h K2 = z1 z2
        return np.array([[1 - K1, h], [-K2, 1.0]]), np.array([[K1, h * h / 2], [K2, h]])
    M = np.zeros((4, 4))
    M[0, :3] = -l1, 1.0, l1
    M[1, 0], M[1, 2], M[1, 3] = -l2, l2, 1.0
    E = expm(M * h)
    return E[:2, :2], E[:2, 2:]


def path(t):
    """A smooth unfolded path crossing edge lines of P = [0, 3] x [0, 1] (copies -1 .. 2)."""
    return np.array([1.0 + 0.9 * t + 0.6 * np.sin(0.8 * t), 0.3 - 0.5 * t + 0.7 * np.sin(1.3 * t)])


def external_ref(t):
    return (np.array([1.2 + 0.5 * t, 0.4 + 0.2 * np.cos(t)]), np.array([0.5, -0.2 * np.sin(t)]),
            np.array([0.0, -0.2 * np.cos(t)]))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize(("observer", "external", "u_max"), [("discrete", False, np.inf), ("hold", True, 0.6)])
def test_controller_cs_outputs_by_value(fmu_dir, version, observer, external, u_max):
    from billiard_unfolding import UnfoldedReference

    f = fmu_dir / f"fmi{version}" / "UnfoldingController.fmu"
    tab = Table(3.0, 1.0)
    s = paper_example(copy0=(0, 0), q0=tab.fold(path(0.0)), qhat0=np.array([0.7, 0.5]), vhat0=np.array([0.3, -0.2]))
    if external:
        s = s.replace(reference=UnfoldedReference(tab, lambda t: external_ref(t)[0], lambda t: external_ref(t)[1],
                                                  lambda t: external_ref(t)[2]))
    ctrl, _ = fmu_parameters(s, saturation=u_max, observer=observer)
    g = s.gains
    L = tab.lengths
    steps = np.tile([0.02, 0.05, 0.03], 40)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    P = np.array([path(tt) for tt in t])  # (N, 2) unfolded
    dist = np.abs(P / L - np.round(P / L)).min()
    assert dist * L.min() > 1e-3  # no sample on an edge line: its copy is unambiguous
    copies = np.floor(P / L)
    assert len(np.unique(copies[:, 0])) >= 2 and len(np.unique(copies[:, 1])) >= 4  # edges crossed on both axes
    Q = tab.fold(P)
    names = sorted(outputs(f))
    fmu = _Slave(f, {**ctrl, "q1": Q[0, 0], "q2": Q[0, 1]}, "outputs")
    vr = {n: fmu.vr[n] for n in names}
    ints = [n for n in names if n.startswith("copy")]
    ext = [fmu.vr[n] for n in ("yext1", "yext2", "dyext1", "dyext2", "ddyext1", "ddyext2")]
    prev, saturated = None, 0
    try:
        for k, h in enumerate(steps):
            fmu.set_reals([fmu.vr["q1"], fmu.vr["q2"]], Q[k])
            if external:
                y, dy, ddy = external_ref(t[k])
                fmu.set_reals(ext, [*y, *dy, *ddy])
            else:
                y, dy, ddy = s.reference.start + s.reference.velocity * t[k], s.reference.velocity, np.zeros(2)
            got = dict(zip([n for n in names if n not in ints], fmu.get_reals([vr[n] for n in names if n not in ints]),
                           strict=True))
            got.update(zip(ints, fmu.get_ints([vr[n] for n in ints]), strict=True))
            qh = np.array([got["qhat1"], got["qhat2"]])
            vh = np.array([got["vhat1"], got["vhat2"]])
            sigma = np.where(copies[k] % 2 == 0, 1.0, -1.0)
            k1 = np.array([g.controller[0], g.controller[2]])
            k2 = np.array([g.controller[1], g.controller[3]])
            u = np.clip(sigma * (ddy + k1 * (dy - vh) + k2 * (y - qh)), -u_max, u_max)
            expected = {"copy1": copies[k, 0], "copy2": copies[k, 1], "qinf1": P[k, 0], "qinf2": P[k, 1],
                        "yinf1": y[0], "yinf2": y[1], "err1": P[k, 0] - y[0], "err2": P[k, 1] - y[1],
                        "u1": u[0], "u2": u[1], "t_sample": t[k]}
            if prev is None:
                expected.update(qhat1=s.qhat0[0], qhat2=s.qhat0[1], vhat1=s.vhat0[0], vhat2=s.vhat0[1])
            else:  # the observer's update over the last step, from that step's sample and force
                hp, m, a, qh0, vh0 = prev
                for j in (0, 1):
                    Phi, Gam = observer_map(*g.observer[2 * j : 2 * j + 2], hp, observer)
                    qn, vn = Phi @ [qh0[j], vh0[j]] + Gam @ [m[j], a[j]]
                    expected[f"qhat{j + 1}"], expected[f"vhat{j + 1}"] = qn, vn
            assert set(expected) == set(names), set(names) ^ set(expected)
            for n in names:
                assert got[n] == pytest.approx(expected[n], abs=1e-11), (k, n)
            saturated += int(np.any(np.abs(u) == u_max))
            prev = (h, P[k], sigma * u, qh, vh)
            fmu.step(t[k], h)
    finally:
        fmu.close()
    assert (saturated > 5) == (u_max < np.inf)  # the bound u_max was active in the saturated run


@pytest.mark.parametrize("version", [2, 3])
def test_controller_me_outputs_by_value(fmu_dir, version):
    """fmpy's Model Exchange run fed the folded path: at its output points every output is (4)."""
    from fmpy import simulate_fmu

    f = fmu_dir / f"fmi{version}" / "UnfoldingController.fmu"
    tab = Table(3.0, 1.0)
    s = paper_example(copy0=(0, 0), q0=tab.fold(path(0.0)), qhat0=np.array([0.7, 0.5]), vhat0=np.array([0.3, -0.2]))
    ctrl, _ = fmu_parameters(s)
    tt = np.linspace(0.0, 5.0, 5001)
    Q = tab.fold(np.array([path(x) for x in tt]))
    signals = np.array(list(zip(tt, Q[:, 0], Q[:, 1], strict=True)),
                       dtype=[("time", float), ("q1", float), ("q2", float)])
    names = sorted(outputs(f))
    res = simulate_fmu(str(f), fmi_type="ModelExchange", stop_time=5.0, output_interval=0.05,
                       start_values={k: v for k, v in ctrl.items() if k not in ("q1", "q2")}, input=signals,
                       relative_tolerance=1e-9, output=names)
    t = res["time"]
    P = np.array([path(x) for x in t])
    keep = np.abs(P / tab.lengths - np.round(P / tab.lengths)).min(axis=1) > 1e-3  # off the edge lines
    assert keep.sum() > 50
    copies = np.floor(P / tab.lengths)
    sigma = np.where(copies % 2 == 0, 1.0, -1.0)
    y = s.reference.start + s.reference.velocity * t[:, None]
    qh = np.column_stack([res["qhat1"], res["qhat2"]])
    vh = np.column_stack([res["vhat1"], res["vhat2"]])
    k1, k2 = np.array(s.gains.controller[0::2]), np.array(s.gains.controller[1::2])
    u = sigma * (k1 * (s.reference.velocity - vh) + k2 * (y - qh))
    expected = {"copy1": copies[:, 0], "copy2": copies[:, 1], "qinf1": P[:, 0], "qinf2": P[:, 1], "yinf1": y[:, 0],
                "yinf2": y[:, 1], "err1": P[:, 0] - y[:, 0], "err2": P[:, 1] - y[:, 1], "u1": u[:, 0], "u2": u[:, 1],
                "t_sample": t}
    # qhat, vhat: their start here; their trajectory against the hybrid model in test_fmu (controller ME)
    assert set(expected) | {"qhat1", "qhat2", "vhat1", "vhat2"} == set(names)
    for n, v in expected.items():
        # fmpy interpolates the input between its samples (1e-3 s apart): O(1e-7)
        np.testing.assert_allclose(np.asarray(res[n], float)[keep], v[keep], atol=1e-6, err_msg=n)
    np.testing.assert_allclose([res["qhat1"][0], res["qhat2"][0], res["vhat1"][0], res["vhat2"][0]],
                               [*s.qhat0, *s.vhat0], atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_controller_diagnostics_under_jacobi_stepping_describe_their_sample(fmu_dir, version):
    """A Jacobi master (both FMUs stepped on the outputs of the last point, the outputs read after
    the step and before the new sample is set): the controller's err, read then, describes the
    sample of the previous point, t_sample, and equals the plant's true q_inf - y_inf there
    (the plant's q unfolded with its own copy index, the reference y0 + vy t written here)."""
    s = paper_example()
    tab = s.table
    ctrl_start, plant_start = fmu_parameters(s)
    c = _Slave(fmu_dir / f"fmi{version}" / "UnfoldingController.fmu", ctrl_start, "controller")
    p = _Slave(fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu", plant_start, "plant")
    h, n = 0.01, 2000
    cvr = [c.vr[k] for k in ("u1", "u2", "err1", "err2", "t_sample")]
    pvr, pint = [p.vr["q1"], p.vr["q2"]], [p.vr["copy1"], p.vr["copy2"]]
    try:
        q, copy, u = p.get_reals(pvr), p.get_ints(pint), c.get_reals(cvr)[:2]
        true_err, recorded, stamps = [], [], []
        for k in range(n):
            t = k * h
            true_err.append(tab.unfold(np.array(q), copy) - (s.reference.start + s.reference.velocity * t))
            c.set_reals([c.vr["q1"], c.vr["q2"]], q)  # the sample at t ...
            p.set_reals([p.vr["u1"], p.vr["u2"]], u)  # ... and the force read at the last point
            c.step(t, h)
            p.step(t, h)
            out = c.get_reals(cvr)  # after the step, before the sample at t + h is set
            recorded.append(out[2:4])
            stamps.append(out[4])
            q, copy, u = p.get_reals(pvr), p.get_ints(pint), out[:2]
    finally:
        c.close()
        p.close()
    true_err, recorded = np.array(true_err), np.array(recorded)
    np.testing.assert_array_equal(stamps, np.arange(n) * h)
    np.testing.assert_allclose(recorded, true_err, rtol=0, atol=1e-12)


def copy_after(copy, wall):
    """The copy index after an impact on ``wall``: the neighbouring copy across it."""
    j = 0 if wall in "LR" else 1
    even = copy[j] % 2 == 0
    up = (wall in "RT") == even
    c = list(copy)
    c[j] += 1 if up else -1
    return tuple(c)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("e", [1.0, 0.75])
def test_plant_cs_outputs_by_value(fmu_dir, version, e):
    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    L, q0, v0, a = (2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37)
    horizon, h = 10.0, 0.01
    events = flights(L, q0, v0, a, e, horizon)
    names = sorted(outputs(f))
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1], "copy0_1": 1, "copy0_2": -2}
    p = _Slave(f, start, "plant outputs")
    ints = [n for n in names if p.types[n] in ("Integer", "Int32")]
    reals = [n for n in names if n not in ints]
    walls = ("R", "T", "L", "B")
    checked = 0
    try:
        for n in range(round(horizon / h)):
            t_end = (n + 1) * h
            p.step(n * h, h)
            got = dict(zip(reals, p.get_reals([p.vr[x] for x in reals]), strict=True))
            got.update(zip(ints, p.get_ints([p.vr[x] for x in ints]), strict=True))
            past = [ev for ev in events if ev[0] <= t_end]
            if any(abs(ev[0] - t_end) < 1e-6 for ev in events):
                continue  # an impact at the step's end: on either side by rounding
            expected = expected_plant_outputs(L, q0, v0, a, past, t_end)
            assert set(expected) == set(names), set(names) ^ set(expected)
            for x in names:
                assert got[x] == pytest.approx(expected[x], abs=1e-9), (t_end, x)
            checked += 1
    finally:
        p.close()
    assert checked > 900 and len(events) >= 5 and {ev[1] for ev in events} == set(walls)


def expected_plant_outputs(L, q0, v0, a, past, t):
    """Every output of RectangularBilliard at t from the flights (started in copy (1, -2)) and the impacts so far."""
    q, dq = flight_state(L, q0, v0, a, past, t)
    copy = (1, -2)
    for ev in past:
        copy = copy_after(copy, ev[1])
    expected = {"q1": q[0], "q2": q[1], "dq1": dq[0], "dq2": dq[1], "impacts": len(past),
                "copy1": copy[0], "copy2": copy[1], "contact1": 0, "contact2": 0}
    for w in ("R", "T", "L", "B"):
        on_w = [ev[0] for ev in past if ev[1] == w]
        expected[f"impacts_{w}"] = len(on_w)
        expected[f"t_impact_{w}"] = on_w[-1] if on_w else -1.0
    return expected


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("e", [1.0, 0.8])
def test_plant_me_outputs_by_value(fmu_dir, version, e):
    """Model Exchange (fmpy's CVode, the impacts as state events): every output at the output
    points away from impacts, against the flights computed here."""
    from fmpy import simulate_fmu

    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    L, q0, v0, a, horizon = (2.5, 1.7), (0.4, 1.2), (-0.9, 1.3), (0.21, -0.37), 12.0
    events = flights(L, q0, v0, a, e, horizon)
    names = sorted(outputs(f))
    start = {"L1": L[0], "L2": L[1], "restitution": e, "q0_1": q0[0], "q0_2": q0[1], "dq0_1": v0[0], "dq0_2": v0[1],
             "u1": a[0], "u2": a[1], "copy0_1": 1, "copy0_2": -2}
    res = simulate_fmu(str(f), fmi_type="ModelExchange", stop_time=horizon, output_interval=0.05,
                       start_values=start, relative_tolerance=1e-10, output=names)
    checked = 0
    for row in res:
        t = row["time"]
        if min(abs(t - ev[0]) for ev in events) < 1e-3:
            continue  # at an impact: the rows before and after it
        past = [ev for ev in events if ev[0] <= t]
        expected = expected_plant_outputs(L, q0, v0, a, past, t)
        assert set(expected) == set(names), set(names) ^ set(expected)
        for x in names:  # CVode: positions, velocities and event times to its tolerance
            assert float(row[x]) == pytest.approx(expected[x], abs=1e-5), (t, x)
        checked += 1
    assert checked > 200 and len(events) >= 6


@pytest.mark.parametrize("version", [2, 3])
def test_plant_resting_contact_and_v_rest(fmu_dir, version):
    """Dropped from height 0.08 under the push u2 = -1 (onto B at t = 0.4, speed 0.4), e = 0.5: the rebound speed 0.2 is
    below v_rest = 0.25, so the impact becomes resting contact (contact2 = -1, q2 = dq2 = 0),
    and above v_rest = 0.15, so the ball rebounds; the contact ends when the push turns away."""
    f = fmu_dir / f"fmi{version}" / "RectangularBilliard.fmu"
    for v_rest, rests in ((0.25, True), (0.15, False)):
        p = _Slave(f, {"restitution": 0.5, "q0_1": 1.0, "q0_2": 0.08, "dq0_1": 0.2, "dq0_2": 0.0, "u2": -1.0,
                       "v_rest": v_rest}, "rest")
        try:
            for n in range(50):  # to t = 0.5
                p.step(n * 0.01, 0.01)
            q2, dq2, tb = p.get_reals([p.vr["q2"], p.vr["dq2"], p.vr["t_impact_B"]])
            c1, c2, nb = p.get_ints([p.vr["contact1"], p.vr["contact2"], p.vr["impacts_B"]])
            assert tb == pytest.approx(0.4, abs=1e-12) and nb == 1 and c1 == 0
            if rests:
                assert (c2, q2, dq2) == (-1, 0.0, 0.0)
                p.set_reals([p.vr["u2"]], [1.0])  # pushed up: the contact ends, the ball lifts off
                p.step(0.5, 0.1)
                q2, dq2 = p.get_reals([p.vr["q2"], p.vr["dq2"]])
                assert p.get_ints([p.vr["contact2"]]) == [0]
                assert (q2, dq2) == (pytest.approx(0.005, abs=1e-12), pytest.approx(0.1, abs=1e-12))
            else:
                d = 0.1  # rebound at e v_hit = 0.2 under g = 1 for 0.1 s
                assert c2 == 0
                assert (q2, dq2) == (pytest.approx(0.2 * d - 0.5 * d * d, abs=1e-12),
                                     pytest.approx(0.2 - d, abs=1e-12))
        finally:
            p.close()


@pytest.mark.parametrize("version", [2, 3])
def test_controller_me_derivatives_are_law4(fmu_dir, version, rng):
    """The ODE of the outputs qhat, vhat (Model Exchange): at random states and inputs,
    ``der(qhat) = vhat + l1 (q_inf - qhat)``, ``der(vhat) = sigma u + l2 (q_inf - qhat)`` and
    ``u = sigma (k1 (vy - vhat) + k2 (y0 - qhat))`` at t = 0, written here (copy (1, 2): sigma = (-1, +1))."""
    from test_fmu import _Model

    tab = Table(3.0, 1.0)
    g = (1.3, 0.7, 2.1, 1.6), (0.9, 1.4, 1.8, 0.6)
    s = paper_example(copy=(1, 2), q0=np.array([1.0, 0.5])).replace(gains=Gains(*g))
    ctrl, _ = fmu_parameters(s)
    m = _Model(fmu_dir / f"fmi{version}" / "UnfoldingController.fmu", ctrl)
    l1, l2 = np.array(g[0][0::2]), np.array(g[0][1::2])
    k1, k2 = np.array(g[1][0::2]), np.array(g[1][1::2])
    sigma = np.array([-1.0, 1.0])
    y0, vy = s.reference.start, s.reference.velocity
    try:
        for _ in range(5):
            q = np.array([1.0, 0.5]) + rng.uniform(-0.05, 0.05, 2)  # near the committed sample: same copy
            x = rng.normal(size=4)
            m.set_states(x)
            m.set("q1", q[0])
            m.set("q2", q[1])
            qh, vh = x[:2], x[2:]
            qinf = np.array([2 * tab.L1 - q[0], 2 * tab.L2 + q[1]])  # copies 1 (odd) and 2 (even)
            u = sigma * (k1 * (vy - vh) + k2 * (y0 - qh))
            want = [*(vh + l1 * (qinf - qh)), *(sigma * u + l2 * (qinf - qh)), *u, *qinf]
            got = m.get(["der(qhat1)", "der(qhat2)", "der(vhat1)", "der(vhat2)", "u1", "u2", "qinf1", "qinf2"])
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    finally:
        m.close()
