"""The closed form's compiled impact search against its numpy search, the fallback between them, bad input.

The two searches share no code past the numbers the closed form computes (anchors, Taylor
matrices, tolerances): ``fmu/exact/impact_search.c`` evaluates the series by Horner's rule in C,
the numpy search as matrix products over all intervals at once.  They must find the same
impacts: the same number, axes, lines and directions, times and velocities to rounding.
"""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from billiard_unfolding import Box, FreeBallReference, Gains, Scenario, Table, exact, exact_compiled, paper_example
from billiard_unfolding.exact import simulate_exact
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

CHECKS = settings(max_examples=60, deadline=timedelta(seconds=60), suppress_health_check=[HealthCheck.too_slow])


def _run(sc, search, **kw):
    old = exact.SEARCH
    exact.SEARCH = search
    try:
        return simulate_exact(sc, **kw)
    finally:
        exact.SEARCH = old


def _same_impacts(a, b, horizon):
    """The same impacts in the same order: edges exactly, times and velocities to rounding.

    Each search stops where ``|q_inf - k L|`` is below ``8 eps max(|k L|, L)``: a time is known
    to that over the normal speed (a grazing crossing, at a small speed, is known less well).
    """
    assert len(a.impacts) == len(b.impacts)
    assert [i.edge for i in a.impacts] == [i.edge for i in b.impacts]
    if a.impacts:
        ta, tb = (np.array([i.time for i in r.impacts]) for r in (a, b))
        axis = np.array([a.table.edge_names.index(i.edge) // 2 for i in a.impacts])
        speed = np.abs(np.array([i.v_before for i in a.impacts]))[np.arange(axis.size), axis]
        reach = np.abs(a.q_inf).max() + a.table.lengths.max()
        slack = 2 * 8 * np.finfo(float).eps * reach / np.maximum(speed, 1e-300)
        dt = np.abs(ta - tb)
        assert np.all(dt <= 1e-12 * max(1.0, horizon) + slack)
        accel = 10 * (1.0 + np.abs(a.u).max())  # the velocities differ by the time apart times the force
        for field in ("v_before", "v_after"):
            va, vb = (np.array([getattr(i, field) for i in r.impacts]) for r in (a, b))
            assert np.all(np.abs(va - vb) <= 1e-11 * (1.0 + np.abs(va).max()) + accel * dt[:, None])


@st.composite
def scenarios(draw):
    """A box in 2 or 3 dimensions, gains, a free-ball reference, a start inside, on an edge or on a
    corner (in any copy), observer starts, a horizon, and a grid: the scenario's or a given one."""
    n = draw(st.sampled_from([2, 2, 3]))
    L = [draw(st.floats(0.4, 4.0)) for _ in range(n)]
    table = Table(*L) if n == 2 else Box(*L)
    q0 = []
    for j in range(n):
        kind = draw(st.sampled_from(["inside", "inside", "low", "high"]))
        q0.append({"inside": draw(st.floats(0.0, 1.0)) * L[j], "low": 0.0, "high": L[j]}[kind])
    speed = st.floats(-3.0, 3.0)
    dq0 = [draw(st.one_of(speed, st.just(0.0), st.floats(-40.0, 40.0))) for _ in range(n)]
    y0 = [draw(st.floats(0.0, 1.0)) * L[j] for j in range(n)]
    v = [draw(st.one_of(speed, st.just(0.0))) for _ in range(n)]
    if draw(st.booleans()):  # the ball on its reference (errors zero: the free ball)
        y0, v = list(q0), list(dq0)
    gain = st.floats(0.3, 3.0)
    gains = Gains(tuple(draw(gain) for _ in range(2 * n)), tuple(draw(gain) for _ in range(2 * n)))
    copy0 = tuple(draw(st.integers(-3, 3)) for _ in range(n))
    horizon = draw(st.floats(0.5, 40.0))
    sc = Scenario(table=table, reference=FreeBallReference(table, y0, v), gains=gains, q0=q0, dq0=dq0,
                  copy0=copy0, qhat0=[y + draw(st.floats(-1.0, 1.0)) for y in y0],
                  vhat0=[w + draw(st.floats(-1.0, 1.0)) for w in v], horizon=horizon,
                  points=draw(st.integers(2, 200)))
    t = None
    if draw(st.booleans()):
        t0 = draw(st.sampled_from([0.0, 0.0, 0.37]))
        inner = draw(st.lists(st.floats(t0, horizon), min_size=1, max_size=60))
        t = np.unique(np.concatenate([[t0], inner, [horizon]]))
    return sc, t


@CHECKS
@given(scenarios())
def test_the_compiled_search_finds_the_numpy_searchs_impacts(case):
    sc, t = case
    a = _run(sc, "compiled", t=t)
    b = _run(sc, "numpy", t=t)
    _same_impacts(a, b, sc.horizon)
    assert np.array_equal(a.q_inf, b.q_inf)  # the grid does not depend on the search
    count = [_run(sc, s, t=t, impacts="count").info["impact_count"] for s in ("compiled", "numpy")]
    assert count == [len(a.impacts)] * 2


@pytest.mark.parametrize("name", ["paper", "corner", "many"])
def test_the_searches_agree_on_runs_with_many_impacts(name):
    """The paper's example over 2000 s (a thousand impacts); a corner start moving out of both edges;
    a fast ball on a slow reference, whose crossings are many more than the reference's (the
    compiled search runs again with room for them)."""
    if name == "paper":
        sc = paper_example(horizon=2000.0, points=2001)
    elif name == "corner":
        sc = paper_example(q0=np.array([3.0, 1.0]), dq0=np.array([0.8, 0.3]), horizon=50.0, points=51)
    else:
        sc = paper_example(dq0=np.array([60.0, -45.0]), horizon=20.0, points=21)
        sc = sc.replace(reference=FreeBallReference(sc.table, [1.0, 0.5], [0.0, 0.0]))
    a, b = _run(sc, "compiled"), _run(sc, "numpy")
    _same_impacts(a, b, sc.horizon)
    assert len(a.impacts) > {"paper": 1000, "corner": 20, "many": 100}[name]
    if name == "corner":
        assert [i.edge for i in a.impacts[:2]] == ["R", "T"] and a.impacts[1].time == 0.0


def test_without_a_compiler_the_closed_form_falls_back_to_the_numpy_search(tmp_path, monkeypatch):
    """A compiler that fails: the build error names the cause, is kept for the process, and the
    closed form runs the numpy search with the same result; ``SEARCH = "compiled"`` raises it."""
    sc = paper_example(horizon=40.0, points=401)
    want = _run(sc, "compiled")
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path / "cache"))
    cc = tmp_path / "cc"
    cc.write_text("#!/bin/sh\necho 'cc: out of order' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    exact_compiled.reset()
    try:
        with pytest.raises(exact_compiled.CompiledSearchError, match="cc: out of order"):
            exact_compiled.library()
        calls = []
        monkeypatch.setattr(exact, "_search_numpy", lambda *a: calls.append(1) or numpy_search(*a))
        got = _run(sc, "auto")
        assert calls == [1]
        _same_impacts(got, want, sc.horizon)
        with pytest.raises(exact_compiled.CompiledSearchError, match="cc: out of order"):
            _run(sc, "compiled")
        assert not any((tmp_path / "cache" / "exact").iterdir())  # nothing half-built is left
    finally:
        exact_compiled.reset()


numpy_search = exact._search_numpy


def test_the_default_runs_the_compiled_search(monkeypatch):
    sc = paper_example(horizon=20.0, points=21)
    want = _run(sc, "numpy")
    calls = []
    monkeypatch.setattr(exact, "_search_compiled", lambda *a, **k: calls.append(1) or compiled_search(*a, **k))
    monkeypatch.setattr(exact, "_search_numpy", lambda *a: pytest.fail("the numpy search ran"))
    _same_impacts(_run(sc, "auto"), want, sc.horizon)
    assert calls == [1]


compiled_search = exact._search_compiled


def test_a_library_is_built_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BILLIARD_NATIVE_DIR", str(tmp_path))
    exact_compiled.reset()
    try:
        exact_compiled.library()
        (folder,) = (tmp_path / "exact").iterdir()
        assert sorted(p.name for p in folder.iterdir()) == ["impact_search.c", "libexact.so"]
        built = (folder / "libexact.so").stat().st_mtime_ns
        exact_compiled.reset()
        exact_compiled.library()  # another process: the cached library, not rebuilt
        assert (folder / "libexact.so").stat().st_mtime_ns == built
    finally:
        exact_compiled.reset()


@pytest.mark.parametrize("search", ["compiled", "numpy"])
@pytest.mark.parametrize(("kw", "impacts"), [({"dq0": np.array([1e300, 0.0])}, True),
                                             ({"qhat0": np.array([1e307, 0.0])}, "count")])
def test_a_state_beyond_double_precision_is_refused_by_both_searches(search, kw, impacts):
    sc = paper_example(horizon=10.0, points=11, **kw)
    with pytest.raises(ValueError, match=r"q_inf1 = .*beyond 2\^52 copies.*too large for double precision"):
        _run(sc, search, impacts=impacts)


def test_the_search_setting_is_checked_by_name():
    with pytest.raises(ValueError, match=r"exact\.SEARCH must be 'auto', 'compiled' or 'numpy', got 'C'"):
        _run(paper_example(horizon=2.0, points=3), "C")
