"""The hybrid driver's two engines: the compiled event loop and CVODES, against the closed form and each other."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from billiard_unfolding import Table, paper_example, simulate
from billiard_unfolding.hybrid import HybridModel, Layout, compiled, contact, simulate_hybrid, simulate_plant
from billiard_unfolding.hybrid.driver import ENGINES, EventLog, forces, integrate
from test_hybrid import _Corridor

ENGINE_NAMES = ("compiled", "cvodes")


def _same_impacts(a, b, tol):
    """The same impacts (edge and time within tol); the two of a corner in either order."""
    assert len(a.impacts) == len(b.impacts)
    ka = sorted((round(i.time, 6), i.edge, i.time) for i in a.impacts)
    kb = sorted((round(i.time, 6), i.edge, i.time) for i in b.impacts)
    assert [k[1] for k in ka] == [k[1] for k in kb]
    assert max(abs(x[2] - y[2]) for x, y in zip(ka, kb, strict=True)) < tol


@pytest.mark.parametrize("engine", ENGINE_NAMES)
def test_paper_example_agrees_with_the_closed_form_to_1e11_on_every_engine(engine):
    """The paper's example over 100 s at each engine's default tolerance: the same impacts as the
    closed form, at the same times, and q_inf within 1e-11 on the whole grid."""
    sc = paper_example()
    ex = simulate(sc, method="exact")
    hy = simulate_hybrid(sc, engine=engine)
    assert hy.info["engine"] == engine
    assert len(ex.impacts) == 56
    _same_impacts(hy, ex, 1e-9)
    assert np.abs(hy.q_inf - ex.q_inf).max() <= 1e-11
    assert np.abs(hy.dq_inf - ex.dq_inf).max() <= 1e-10


@pytest.mark.parametrize(("e", "horizon", "impacts"), [(0.8, 30.0, 18), (0.5, 20.0, 12)])
def test_the_engines_agree_with_restitution(e, horizon, impacts):
    """e < 1 (no closed form): the compiled loop and CVODES, two integrators with their own event
    location, give the same impacts and states to ~1e-11."""
    sc = paper_example(restitution=e, horizon=horizon, points=int(10 * horizon) + 1)
    a, b = (simulate_hybrid(sc, engine=eng) for eng in ENGINE_NAMES)
    assert len(a.impacts) == impacts
    _same_impacts(a, b, 1e-9)
    assert np.abs(a.q_inf - b.q_inf).max() < 1e-10 and np.abs(a.dq - b.dq).max() < 1e-9


def test_compiled_events_are_located_to_rounding():
    """A free ball in a corridor: each event fires where the ball is 1e-9 past a wall, i.e.
    1e-9 / v after the hit; the compiled loop finds that time to ~1e-15 s (CVODES: ~1e-8 s)."""
    t = np.linspace(0.0, 20.0, 201)
    v = 0.73
    hits = (np.arange(1, 15) - 0.3) / v
    _, log = integrate(_Corridor(), [0.3, v], [0.0], t, 1e-13, 0.04, engine="compiled")
    assert isinstance(log, EventLog) and len(log) == 14
    assert np.abs(log.t - (hits + 1e-9 / v)).max() < 1e-12
    assert log.pre.shape == log.post.shape == (14, 2)
    wall = np.where(np.arange(14) % 2 == 0, 1.0, 0.0)  # 1, 0, 1, ...
    assert np.abs(log.pre[:, 0] - (wall + np.where(wall == 1, 1e-9, -1e-9))).max() < 1e-13
    assert np.abs(log.post[:, 0] - (wall - np.where(wall == 1, 1e-9, -1e-9))).max() < 1e-13  # mirrored
    assert np.array_equal(log.post[:, 1], -log.pre[:, 1]) and np.abs(np.abs(log.pre[:, 1]) - v).max() == 0
    assert log[3][0] == log.t[3] and np.array_equal(log[3][2], log.post[3]) and len(log[2:5]) == 3


def test_a_full_event_log_is_run_again_with_room(monkeypatch):
    sc = paper_example(horizon=30.0, points=301)
    whole = simulate_hybrid(sc, engine="compiled")
    monkeypatch.setattr(compiled, "FIRST_CAP", 2)  # 2, 16, 128 rows: the run is repeated twice
    again = simulate_hybrid(sc, engine="compiled")
    assert whole.info["events"] == again.info["events"] > 16
    assert [i.time for i in whole.impacts] == [i.time for i in again.impacts]
    assert np.array_equal(whole.q_inf, again.q_inf)


@pytest.mark.parametrize("bound", [1, 4, 5, 13])
def test_compiled_max_events_counts_every_event(bound, monkeypatch):
    """The first event past max_events stops the run, whatever the log's first capacity (4 here:
    a bound of 4 fills it, 5 and 13 grow it)."""
    monkeypatch.setattr(compiled, "FIRST_CAP", 4)
    t = np.linspace(0.0, 20.0, 201)
    _, log = integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-13, 0.04, max_events=14, engine="compiled")
    assert len(log) == 14
    with pytest.raises(RuntimeError, match=rf"more than max_events = {bound} impacts by t = "
                                           rf"{(bound + 1 - 0.3) / 0.73 + 1e-9 / 0.73:.6g} "):
        integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-13, 0.04, max_events=bound, engine="compiled")


def test_a_run_the_loop_stops_short_is_run_with_cvodes(monkeypatch):
    sc = paper_example(horizon=10.0, points=101)

    def stops(*args):
        raise compiled.LoopStopped("the state is not finite at t = 1 (refused by the test)")

    monkeypatch.setattr(compiled, "integrate", stops)
    r = simulate_hybrid(sc)
    assert r.info["engine"] == "cvodes" and r.info["compiled_stop"].startswith("the state is not finite at t = 1")
    assert np.abs(r.q_inf - simulate(sc, method="exact").q_inf).max() < 1e-10
    assert "compiled_stop" not in simulate_hybrid(sc, engine="cvodes").info


def test_the_loop_stops_short_at_a_force_that_blows_up():
    # a force 1 / (t - 0.55) between grid points (finite on the grid): the step size falls below rounding
    tab = Table(3.0, 1.0)
    model = HybridModel(lambda t: [0.0, 1.0 / (t - 0.55)])
    x0, p = contact._state(tab, [1.0, 0.5], [0.0, 0.0]), contact._plant_params(tab, 1.0)
    with pytest.raises(compiled.LoopStopped) as info:
        compiled.integrate(model, x0, p, np.linspace(0.0, 1.0, 11), 1e-13, 0.1, 100)
    why, where = str(info.value).split(" at t = ")
    lib = compiled.library(model)
    assert why in [lib.status(code) for code in (2, 3, 6)] and abs(float(where) - 0.55) < 1e-3
    assert [lib.status(c) for c in (0, 1, 7)] == ["done", "the event log is full", "unknown return code"]
    ok = compiled.integrate(model, x0, p, np.linspace(0.0, 0.5, 6), 1e-13, 0.1, 100)
    # below it: q2'' = 1 / (t - 0.55) from rest, q2 = 0.5 - (0.55 - t) ln(1 - t / 0.55) - t
    assert ok is not None and ok[0][-1, 1] == pytest.approx(0.5 - 0.05 * np.log(0.05 / 0.55) - 0.5, abs=1e-10)


def test_compiled_force_is_casadis():
    model = contact._model("controller", None, 1e-6, 5e-2, 2)
    sc = paper_example()
    p = contact._params(sc)
    rng = np.random.default_rng(7)
    xs = np.tile(contact._state(sc.table, sc.q0, sc.dq0, sc.qhat0, sc.vhat0, sc.copy0), (50, 1))
    xs[:, :8] += rng.normal(size=(50, 8))
    xs[:, model.state["s"]] = rng.choice([-1.0, 1.0], size=(50, 2))
    t = rng.uniform(0, 100, 50)
    a, b = forces(model, t, xs, p, "compiled"), forces(model, t, xs, p, "cvodes")
    assert a.shape == b.shape == (50, 2)
    assert np.allclose(a, b, rtol=1e-14, atol=1e-14)
    one = forces(model, t, xs[3], p, "compiled")  # one state at every time
    assert np.allclose(one, forces(model, t, xs[3], p, "cvodes"), rtol=1e-14, atol=1e-14)


def test_only_the_moving_components_are_stepped():
    model = contact._model("controller", None, 1e-6, 5e-2, 2)
    X = model.state
    want = list(range(X["q"].start, X["vh"].stop))  # q, dq, qhat, vhat; the bookkeeping is constant
    assert compiled._dynamic(compiled._functions(model)[0]) == want == list(range(8))


@pytest.mark.parametrize("call", [
    lambda: simulate_hybrid(paper_example(horizon=1.0, points=3), engine="heyoka"),
    lambda: simulate_plant(Table(3.0, 1.0), [1, 0.5], [0, 0], [0, 1], engine=None),
    lambda: integrate(_Corridor(), [0.3, 0.73], [0.0], [0.0, 1.0], 1e-12, 0.1, engine="CVODES"),
])
def test_engine_is_checked_by_name(call):
    with pytest.raises(ValueError, match="engine must be one of 'auto', 'compiled', 'cvodes'"):
        call()
    assert ENGINES == ("auto", "compiled", "cvodes")


@pytest.mark.parametrize("engine", ENGINE_NAMES)
def test_a_short_excursion_past_an_edge_inside_one_step_is_an_impact(engine):
    """Thrown up at 1 - 0.003 below its top height, under gravity 1: without the wall the ball would
    be past T for only 2 sqrt(0.006) = 0.15 s, inside one step of a loose tolerance; the indicator
    is sampled within the step, so the impact is seen, where the closed form puts it (to the
    tolerance's precision; CVODES locates it ~1e-4 s late at this tolerance)."""
    v = np.sqrt(2 * 0.503)  # top height 0.5 + v^2 / 2 = 1.003
    r = simulate_plant(Table(3.0, 1.0), [1.0, 0.5], [0.0, v], [0.0, 2.0], force=lambda t: [0.0, -1.0],
                       tol=1e-6, engine=engine)
    t_hit = v - np.sqrt(v**2 - 1.0)  # 0.5 + v t - t^2 / 2 = 1
    assert [i.edge for i in r.impacts] == ["T"]
    assert r.impacts[0].time == pytest.approx(t_hit, abs={"compiled": 1e-6, "cvodes": 1e-3}[engine])


class _Square:
    """A free ball in [0, 1]^2 whose transition reflects only the axis of the indicator that fired:
    at a corner the other axis's indicator is still negative after it (an EventModel)."""

    name = "square"
    state = Layout(("q", 2), ("dq", 2))
    params = Layout(("t0", 1))

    def __init__(self):
        tau, x, p = ca.SX.sym("t"), ca.SX.sym("x", 4), ca.SX.sym("p", 1)
        q, dq = x[:2], x[2:]
        eps = 1e-9
        self.dae = {"t": tau, "x": x, "p": p, "ode": ca.vertcat(dq, 0, 0),
                    "zero": ca.vertcat(q[0] + eps, 1 + eps - q[0], q[1] + eps, 1 + eps - q[1])}
        index = ca.SX.sym("index")
        rows = []
        for j in (0, 1):
            mine = ca.logic_or(index == 2 * j, index == 2 * j + 1)
            past = ca.logic_or(q[j] < 0, q[j] > 1)
            rows.append((ca.if_else(mine, ca.if_else(q[j] < 0, -q[j], ca.if_else(q[j] > 1, 2 - q[j], q[j])), q[j]),
                         ca.if_else(ca.logic_and(mine, past), -dq[j], dq[j])))
        post = ca.vertcat(rows[0][0], rows[1][0], rows[0][1], rows[1][1])
        self.transition = ca.Function("transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post},
                                      ca.event_in(), ca.event_out())
        self.force_fn = ca.Function("force", [tau, x, p], [ca.SX.zeros(2) + 0 * tau], ["t", "x", "p"], ["u"])

    def first_miss(self, xs, slack=True):
        tol = 2e-9 if slack else 1e-9
        past = np.column_stack([xs[:, 0] < -tol, xs[:, 0] > 1 + tol, xs[:, 1] < -tol, xs[:, 1] > 1 + tol])
        rows = np.nonzero(past.any(axis=1))[0]
        return None if rows.size == 0 else (int(rows[0]), int(np.argmax(past[rows[0]])))

    def rest_near_edges(self, x, p):
        return None

    def cause(self, x, p):
        return None


@pytest.mark.parametrize("engine", ENGINE_NAMES)
def test_a_corner_reflects_both_axes(engine):
    """Aimed at the corners of the square: both indicators cross at once; the transition of the
    one that fired leaves the other negative, which is applied at the same instant."""
    t = np.linspace(0.0, 10.0, 101)
    xs, log = integrate(_Square(), [0.25, 0.25, 0.5, 0.5], [0.0], t, 1e-13, 0.1, engine=engine)
    s = np.mod(0.25 + 0.5 * t, 2.0)
    wave = np.where(s <= 1.0, s, 2.0 - s)  # the triangle wave of each axis
    assert np.abs(xs[:, 0] - wave).max() < 1e-8 and np.abs(xs[:, 1] - wave).max() < 1e-8
    assert len(log) == 2 * 5  # corners at t = 1.5, 3.5, ..., 9.5, two events each


def test_the_loop_is_built_once_into_a_cache_named_by_its_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path))
    model = _Corridor()
    lib = compiled.library(model)
    assert compiled.library(model) is lib  # one build per model in a process
    (folder,) = (tmp_path / "hybrid").iterdir()
    assert sorted(p.name for p in folder.iterdir()) == ["dop853_tableau.h", "event_loop.c", "hybrid_casadi.c",
                                                        "hybrid_model.h", "libhybrid.so"]
    built = (folder / "libhybrid.so").stat().st_mtime_ns
    xs, log = compiled.integrate(_Corridor(), np.array([0.3, 0.73]), np.zeros(1), np.linspace(0.0, 2.0, 3), 1e-13,
                                 0.04, 10)  # a second model of the same code: the same library, not rebuilt
    assert (folder / "libhybrid.so").stat().st_mtime_ns == built and len(log) == 1
    assert len(list((tmp_path / "hybrid").iterdir())) == 1
    assert xs[-1, 0] == pytest.approx(2.0 - (0.3 + 0.73 * 2.0), abs=1e-12)


def test_a_loop_that_does_not_compile_falls_back_to_cvodes(tmp_path, monkeypatch):
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path / "cache"))
    cc = tmp_path / "cc"  # a compiler that fails, saying why
    cc.write_text("#!/bin/sh\necho 'cc: out of order' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    model = _Corridor()
    with pytest.raises(compiled.CompiledLoopError, match="compiling the hybrid event loop failed") as info:
        compiled.library(model)
    assert "cc: out of order" in str(info.value)
    t = np.linspace(0.0, 2.0, 3)
    info: dict = {}
    xs, log = integrate(model, [0.3, 0.73], [0.0], t, 1e-12, 0.04, info=info)
    assert xs[-1, 0] == pytest.approx(0.24, abs=1e-8)  # CVODES: 2 - (0.3 + 0.73 * 2)
    assert info == {"engine": "cvodes"} and len(log) == 1
    with pytest.raises(compiled.CompiledLoopError):
        integrate(model, [0.3, 0.73], [0.0], t, 1e-12, 0.04, engine="compiled")
    assert not any((tmp_path / "cache" / "hybrid").iterdir())  # nothing half-built is left


def test_a_cached_library_that_does_not_load_falls_back_to_cvodes(tmp_path, monkeypatch):
    """A library in the cache that does not load (another machine's build in a shared cache)."""
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path / "a"))
    compiled.library(_Corridor())
    (folder,) = (tmp_path / "a" / "hybrid").iterdir()
    broken = tmp_path / "b" / "hybrid" / folder.name
    broken.mkdir(parents=True)
    (broken / "libhybrid.so").write_bytes(b"not a shared library")
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path / "b"))
    with pytest.raises(compiled.CompiledLoopError, match="cannot load the compiled hybrid loop"):
        compiled.library(_Corridor())
    info: dict = {}
    integrate(_Corridor(), [0.3, 0.73], [0.0], [0.0, 1.0], 1e-12, 0.04, info=info)
    assert info == {"engine": "cvodes"}


def test_no_compiler_or_no_loop_source_is_a_compiled_loop_error(tmp_path, monkeypatch):
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(compiled.CompiledLoopError, match="no C compiler found"):
        compiled.library(_Corridor())
    monkeypatch.delenv("CC")

    def missing():
        raise FileNotFoundError("the FMU C sources are not installed (refused by the test)")

    monkeypatch.setattr(compiled, "_loop_source", missing)
    with pytest.raises(compiled.CompiledLoopError, match="not installed"):
        compiled.library(_Corridor())
    info: dict = {}
    integrate(_Corridor(), [0.3, 0.73], [0.0], [0.0, 1.0], 1e-12, 0.04, info=info)
    assert info == {"engine": "cvodes"}
