"""The closed loop on any reflection table as a CasADi hybrid model (impacts as events).

State ``x = (q, dq, qhat, vhat, R, c, b)``: the ball in P, the observer (unfolded), the
copy ``g = (R, c)`` (``q_inf = R q + c``; R stored column-major) and one trigger offset
``b_i`` per edge.  The DAE has one ``zero`` output per edge, the signed distance
``h_i - n_i . q`` shifted by ``b_i`` (``EDGE_EPS`` times the table's size just past the
edge, re-armed past the ball after each event, as in the rectangle's model: CasADi 3.8
misses a crossing that lands exactly on an output time).

The ``transition`` reflects the state about the edge: ``q -> s_i q``, ``dq -> S_i dq``
(the velocity reflected about the edge normal) and composes the copy, ``g -> g o s_i``.
This is exact wherever the event is located: ``g(q)`` is unchanged by it, so ``q_inf`` is
continuous to rounding, and because ``ddq_inf = R u = a`` does not depend on the copy, the
motion integrated a little past the edge in the old copy is the true one.  The edge that
fired is reflected if the ball moves out through it (even if the event came a little
early); any other edge the ball is past and moving out of is reflected too, up to
``fold_bound + 1`` passes over the edges, so a vertex hit continues straight in P_inf.
The model is a client of the event driver (:mod:`billiard_unfolding.hybrid.driver`), which
integrates it with the same retries, grid refinements and scans as the rectangle's contact
model; a crossing CasADi does not report (an output state past an armed edge) is applied at
the first output time past it, which is exact for the same reason.  Reflection keeps the
speed, so there is no resting contact and no Zeno sequence to cut.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from .._validate import positive
from ..controller import controller_function
from ..reference import FreeBallReference
from ..result import Impact, SimulationResult
from ..scenario import Scenario
from .driver import EDGE_EPS, Layout, engine_name, forces, integrate, not_finite

if TYPE_CHECKING:
    from ..tables import ReflectionTable

__all__ = [
    "EDGE_EPS",
    "ReflectionModel",
    "params_layout",
    "simulate_free_ball",
    "simulate_reflection",
    "state_layout",
]

#: an event located early: the fired edge is still reflected within this distance (x size)
LOC_TOL = 1e-4
#: a normal velocity below this fraction of the speed is a slide along the edge (no impact)
GRAZE_TOL = 1e-12


class ReflectionModel:
    """The CasADi pieces (``dae``, ``transition``, ``force_fn``) for one table, and the
    driver's interface (:class:`~billiard_unfolding.hybrid.driver.EventModel`).

    Parameters
    ----------
    table : the table (its normals and offsets enter as constants).
    force : ``"controller"`` (controller (4), parameters ``gains`` in the order of
        :meth:`~billiard_unfolding.Gains.vector`, ``y0, v, t0``) or ``"free"``
        (no force: the free ball).
    reference_fn : a smooth unfolded reference ``f(t) -> n components`` built into the
        expressions (then ``y0, v`` are unused); its derivatives are symbolic.

    Attributes
    ----------
    state, params : the layouts of ``x`` and ``p`` (:func:`state_layout`, :func:`params_layout`).
    """

    def __init__(self, table: ReflectionTable, force: str = "controller", reference_fn=None):
        if force not in ("controller", "free"):
            raise ValueError(f"force must be 'controller' or 'free', got {force!r}")
        self.table = table
        n, m = table.dim, len(table.edge_names)
        self.n, self.m = n, m
        self.name = "reflection_billiard"
        self.state, self.params = X, P = state_layout(n, m), params_layout(n)
        N, h, scale = table.normals, table.offsets, table.scale
        tau = ca.SX.sym("t")
        x = ca.SX.sym("x", X.size)
        p = ca.SX.sym("p", P.size)
        t = tau + p[P["t0"]]
        gains, y0, v = p[P["gains"]], p[P["y0"]], p[P["v"]]
        q, dq, qh, vh, Rv, c, b = (x[X[k]] for k in X.names)
        R = ca.reshape(Rv, n, n)
        if force == "controller":
            if reference_fn is None:
                y, dy, ddy = y0 + v * t, v + 0 * t, ca.SX.zeros(n) + 0 * t
            else:
                comps = reference_fn(t)
                y = ca.SX(comps) if isinstance(comps, (ca.SX, ca.DM)) else ca.vertcat(*[ca.SX(c) for c in comps])
                dy = ca.jacobian(y, tau)
                ddy = ca.jacobian(dy, tau)
            out = controller_function(n, "R")(ca.mtimes(R, q) + c, R, y, dy, ddy, qh, vh, gains)
            u, dqh, dvh = out
        else:
            u, dqh, dvh = ca.SX.zeros(n) + 0 * t, ca.SX.zeros(n), ca.SX.zeros(n)
        ode = ca.vertcat(dq, u, dqh, dvh, ca.SX.zeros(X.size - X["R"].start))
        Nc = ca.DM(N)
        dist = ca.DM(h) - ca.mtimes(Nc, q)  # signed distance per edge (>= 0 inside)
        self.dae = {"t": tau, "x": x, "p": p, "ode": ode, "zero": dist + b}
        self.force_fn = ca.Function("force", [tau, x, p], [u], ["t", "x", "p"], ["u"])

        index = ca.SX.sym("index")
        qq, vv, RR, cc = q, dq, R, c
        # a normal velocity at rounding level is a ball sliding along the edge, not an impact
        # (grazing, as on the rectangle): the reflections of a vertex passage leave it that small
        slide = GRAZE_TOL * ca.norm_2(dq)
        for pass_ in range(table.fold_bound + 1):
            for i in range(m):
                ni = ca.DM(N[i])
                d = ca.dot(ni, qq) - h[i]
                vn = ca.dot(ni, vv)
                thr = ca.if_else(index == i, -LOC_TOL * scale, 0) if pass_ == 0 else 0
                cond = ca.logic_and(d > thr, vn > slide)
                Rn = ca.mtimes(RR, ni)
                qq = ca.if_else(cond, qq - 2 * d * ni, qq)
                vv = ca.if_else(cond, vv - 2 * vn * ni, vv)
                cc = ca.if_else(cond, cc + 2 * h[i] * Rn, cc)
                RR = ca.if_else(cond, RR - 2 * ca.mtimes(Rn, ni.T), RR)
        d_all = ca.mtimes(Nc, qq) - ca.DM(h)
        b_new = ca.fmax(d_all, 0) + EDGE_EPS * scale
        post = ca.vertcat(qq, vv, qh, vh, ca.reshape(RR, n * n, 1), cc, b_new)
        self.transition = ca.Function("transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post},
                                      ca.event_in(), ca.event_out())

    # numpy views of a state row
    def R_of(self, x: np.ndarray) -> np.ndarray:
        """The copy's R from state rows (stored column-major)."""
        x = np.asarray(x)
        return x[..., self.state["R"]].reshape(*x.shape[:-1], self.n, self.n).swapaxes(-1, -2)

    # the driver's interface (:class:`~billiard_unfolding.hybrid.driver.EventModel`)
    def first_miss(self, xs: np.ndarray, slack: bool = True) -> tuple[int, int] | None:
        """First row of ``xs`` past an armed edge, and that edge (a crossing not reported).

        With ``slack``, only beyond ``EDGE_EPS`` (times the table's size) past the threshold,
        where CasADi's own event location may leave the ball; without, wherever the
        indicator is negative.
        """
        q, b = xs[:, self.state["q"]], xs[:, self.state["b"]]
        past = (q @ self.table.normals.T - self.table.offsets) > b + (EDGE_EPS * self.table.scale if slack else 0.0)
        rows = np.nonzero(past.any(axis=1))[0]
        if rows.size == 0:
            return None
        i = int(rows[0])
        return i, int(np.argmax(past[i]))

    def rest_near_edges(self, x: np.ndarray, p: np.ndarray) -> None:
        """None: reflection keeps the speed, so there is no Zeno sequence to cut."""
        return None

    def cause(self, x: np.ndarray, p: np.ndarray) -> str | None:
        """Why an integration from ``x`` cannot go on: non-finite values, a far observer, too fast impacts."""
        x = np.asarray(x, dtype=float)
        if (bad := not_finite(self, x, p)) is not None:
            return bad
        u = np.array(self.force_fn(0.0, x, p)).ravel()
        size = self.table.scale
        q_inf = self.R_of(x) @ x[self.state["q"]] + x[self.state["c"]]
        gap = float(np.max(np.abs(q_inf - x[self.state["qh"]])))
        if gap > 1e3 * size:
            return (f"the observer state qhat = {x[self.state['qh']].tolist()} is {gap:.3g} away from the ball at "
                    f"q_inf = {q_inf.tolist()}: the transient drives impacts faster than they can be located; "
                    "start the ball in a copy near the observer and the reference")
        # the time between impacts under this force from rest, or at this speed
        speed = float(np.linalg.norm(x[self.state["dq"]]))
        force = float(np.linalg.norm(u))
        flight = min(np.sqrt(2 * size / max(force, 1e-300)), size / speed if speed > 0 else np.inf)
        if flight < 1e-4:
            return (f"the force |u| = {force:.3g} and speed {speed:.3g} give an impact every {flight:.2g} s "
                    f"(the ball is at q_inf = {q_inf.tolist()}); reduce the initial distance to the "
                    "reference or the gains")
        return None


def state_layout(n: int, m: int) -> Layout:
    """The state of the reflection model in n dimensions with m edges: ball, observer, copy
    ``(R, c)`` (R column-major) and one trigger offset per edge."""
    return Layout(("q", n), ("dq", n), ("qh", n), ("vh", n), ("R", n * n), ("c", n), ("b", m))


def params_layout(n: int) -> Layout:
    """The parameters in n dimensions: gains (``l_j1, l_j2, k_j1, k_j2`` axis after axis), the
    free-ball reference ``y0 + v t`` and the chunk start ``t0``."""
    return Layout(("gains", 4 * n), ("y0", n), ("v", n), ("t0", 1))


@lru_cache(maxsize=16)
def _model(table: ReflectionTable, force: str, reference_fn=None) -> ReflectionModel:
    return ReflectionModel(table, force, reference_fn)


def _impacts(model: ReflectionModel, log) -> tuple[Impact, ...]:
    """One impact per reflection the transitions applied (found from ``g_pre^-1 g_post``)."""
    table, X = model.table, model.state
    gens = [table.reflection(i) for i in range(model.m)]
    out = []
    for tt, pre, post in log:
        Rp, Rq = model.R_of(pre), model.R_of(post)
        M, m = Rp.T @ Rq, Rp.T @ (post[X["c"]] - pre[X["c"]])
        if np.allclose(M, np.eye(model.n), atol=1e-9) and np.allclose(m, 0, atol=1e-9 * table.scale):
            continue
        word = _word((M, m), gens, table, table.fold_bound + 1)
        q, dq = pre[X["q"]].copy(), pre[X["dq"]].copy()
        for i in word:
            n_i, h_i = table.normals[i], table.offsets[i]
            d, vn = n_i @ q - h_i, n_i @ dq
            t_hit = max(0.0, tt - d / vn) if vn > 0 else tt  # a start on an edge: its impact at t = 0
            dq_new = dq - 2 * vn * n_i
            out.append(Impact(float(t_hit), table.edge_names[i], tuple(dq), tuple(dq_new)))
            q, dq = q - 2 * d * n_i, dq_new
    out.sort(key=lambda m: m.time)
    return tuple(out)


def _word(g, gens, table, depth):
    """Shortest word ``i1 i2 ...`` with ``s_i1 o s_i2 o ... = g`` (affine maps)."""
    frontier = [((), table.identity())]
    for _ in range(depth):
        new = []
        for w, P in frontier:
            for i, s in enumerate(gens):
                if w and w[-1] == i:
                    continue
                Q = table.compose(P, s)
                if np.allclose(Q[0], g[0], atol=1e-9) and np.allclose(Q[1], g[1], atol=1e-9 * table.scale):
                    return (*w, i)
                new.append(((*w, i), Q))
        frontier = new
    raise RuntimeError("a transition applied an unexpected copy change")  # pragma: no cover


def _x0(model: ReflectionModel, q0, dq0, qh0, vh0, copy) -> np.ndarray:
    table = model.table
    b = np.maximum(table.normals @ q0 - table.offsets, 0) + EDGE_EPS * table.scale
    return model.state.pack(q=q0, dq=dq0, qh=qh0, vh=vh0, R=np.asarray(copy[0]).reshape(-1, order="F"),
                            c=copy[1], b=b)


def _result(model, t, xs, p, log, y_inf, method, dy_inf=None, run: dict | None = None) -> SimulationResult:
    """The result of a run; ``run`` is what :func:`~.driver.integrate` recorded (its engine)."""
    run = run if run is not None else {"engine": "auto"}
    table, X, n = model.table, model.state, model.n
    q_raw, dq = xs[:, X["q"]], xs[:, X["dq"]]
    R = model.R_of(xs)
    c = xs[:, X["c"]]
    q_inf = np.einsum("kij,kj->ki", R, q_raw) + c
    u = forces(model, t, xs, p, run["engine"]).reshape(len(t), n)
    y = table.fold(y_inf) if np.all(np.isfinite(y_inf)) else y_inf
    q, Rf, cf = table.fold_with_copy(q_inf)
    return SimulationResult(
        t=t, q=q, dq=np.einsum("kji,kj->ki", Rf, np.einsum("kij,kj->ki", R, dq)), q_inf=q_inf,
        dq_inf=np.einsum("kij,kj->ki", R, dq), y=y, y_inf=y_inf,
        dy_inf=np.full_like(y_inf, np.nan) if dy_inf is None else dy_inf, table=table,
        u=np.einsum("kji,kj->ki", Rf, np.einsum("kij,kj->ki", R, u)),
        qhat=xs[:, X["qh"]], vhat=xs[:, X["vh"]], R=Rf, c=cf, impacts=_impacts(model, log), method=method,
        info={"events": len(log), "q_raw": q_raw, **run,
              "max_outside": float(np.max(np.maximum(q_raw @ table.normals.T - table.offsets, 0)))},
    )


def simulate_reflection(scenario: Scenario, *, tol: float | None = None, h_max: float = 0.1,
                        engine: str = "auto") -> SimulationResult:
    """Simulate the closed loop in any table with the reflection model (impacts as events).

    ``tol``, ``h_max`` and ``engine`` are those of :func:`~billiard_unfolding.hybrid.simulate_hybrid`.

    The reported ``q`` is ``fold(q_inf)`` (always in P), with ``R, c`` its copy; the raw
    integrator state, which may sit past an edge by the event location error, is in
    ``info["q_raw"]``.  Impacts are elastic (``scenario.restitution`` must be 1).

    Examples
    --------
    >>> from billiard_unfolding import FreeBallReference, RightIsoscelesTriangle, Scenario
    >>> tri = RightIsoscelesTriangle(1.0)
    >>> s = Scenario(tri, FreeBallReference(tri, [0.2, 0.1], [0.6, 0.25]), q0=[0.5, 0.3], horizon=20.0, points=201)
    >>> r = simulate_reflection(s)
    >>> bool(r.tracking_error[-1] < 1e-2), len(r.impacts) > 10
    (True, True)
    """
    if tol is not None:
        positive("tol", tol)
    positive("h_max", h_max)
    engine_name(engine)
    if scenario.restitution != 1.0:
        raise ValueError(f"the reflection model is elastic; restitution e = {scenario.restitution} needs the "
                         "contact model of the boxes")
    ref = scenario.reference
    free = isinstance(ref, FreeBallReference)
    model = _model(scenario.table, "controller", None if free else ref.y_inf_fn)
    x0 = _x0(model, scenario.q0, scenario.dq0, scenario.qhat0, scenario.vhat0, scenario.copy)
    n = scenario.dim
    y0 = ref.start if free else np.zeros(n)
    v = ref.velocity if free else np.zeros(n)
    p = model.params.pack(gains=scenario.gains.vector(), y0=y0, v=v, t0=0.0)
    info: dict = {}
    xs, log = integrate(model, x0, p, scenario.t, tol, h_max, engine=engine, info=info)
    return _result(model, scenario.t, xs, p, log, ref.y_inf(scenario.t), "hybrid", ref.dy_inf(scenario.t),
                   info)


def simulate_free_ball(table: ReflectionTable, q0, dq0, t, *, tol: float | None = None,
                       h_max: float = 0.1, engine: str = "auto") -> SimulationResult:
    """The free ball in the table (no force), hybrid model; reference columns NaN.

    ``tol``, ``h_max`` and ``engine`` are those of :func:`~billiard_unfolding.hybrid.simulate_hybrid`.

    Examples
    --------
    >>> from billiard_unfolding import EquilateralTriangle
    >>> r = simulate_free_ball(EquilateralTriangle(1.0), [0.5, 0.2], [1.0, 0.0], [0.0, 0.4, 0.8])
    >>> [(round(i.time, 9), i.edge) for i in r.impacts]
    [(0.384529946, 'R'), (0.615470054, 'B')]
    """
    from .._validate import finite_vector

    n = table.dim
    q0 = table.check_in_table("initial ball position q0", finite_vector("q0", q0, n))
    dq0 = finite_vector("initial ball velocity dq0", dq0, n)
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be an increasing grid of at least 2 times")
    model = _model(table, "free")
    x0 = _x0(model, q0, dq0, np.zeros(n), np.zeros(n), table.identity())
    p = model.params.pack(gains=0.0, y0=0.0, v=0.0, t0=0.0)
    engine_name(engine)
    info: dict = {}
    xs, log = integrate(model, x0, p, t, tol, h_max, engine=engine, info=info)
    return _result(model, t, xs, p, log, np.full((len(t), n), np.nan), "free", run=info)
