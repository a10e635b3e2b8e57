"""The closed loop in the table: plant (1) with impacts as CasADi integrator events.

State ``x = (q, dq, qhat, vhat, c, s, k, b0, bL)`` (each a 2-vector):

* ``q, dq`` the ball in P, ``qhat, vhat`` the observer (unfolded);
* ``c, s`` the unfolding bookkeeping, ``q_inf = c + s * q`` with ``s = sigma_j = +-1``
  (the copy index ``j`` is ``c / L`` for ``s = +1`` and ``c / L - 1`` for ``s = -1``);
* ``k`` the resting-contact flag per axis: 0 free, -1 resting on ``q_j = 0``, +1 on ``q_j = L_j``;
* ``b0, bL`` where the edge indicators trigger, just past the edges (see below).

The DAE has six ``zero`` outputs, each triggering when it becomes negative: the four
edges (``q1``, ``L1 - q1``, ``q2``, ``L2 - q2``, switched off along an axis in contact) and
one contact-release indicator per axis.  CVODES locates them; the ``transition`` Function
then, for every edge the ball is on while moving into it:

* replays the impact at the crossing: CasADi 3.8 locates an event up to ~1e-6 s early or
  late, so the ball is then slightly before or past the edge.  With ``lag`` the time since
  the crossing (``d / v_n`` plus one Newton step), the normal velocity at the crossing is
  reflected with restitution, ``v -> -e v`` (1a)/(1b) and Remark 3, and the state is carried
  ``lag`` forward under the post-impact force (second order in ``lag``).  In closed loop
  with e = 1 the force flips with sigma and this is the exact mirror ``d -> -d``,
  ``v_n -> -v_n``, so ``q_inf = c + s q`` stays continuous to rounding whatever the
  location error.  The reported position is ``fold(q_inf)``, always in P (the raw state may
  sit outside P by the location error, for the duration of that error).  At a corner both
  components are replayed;
* flips ``s_j`` and moves ``c_j`` so that ``q_inf`` is continuous (``c_j += 2 s_j L_j`` at
  ``q_j = L_j``), which is how the controller keeps forming ``q_inf``;
* re-arms the thresholds ``b0, bL`` just past the ball (``EDGE_EPS * L`` beyond the edge, or
  beyond the ball if it sits outside), so that every indicator restarts positive: a
  crossing exactly on an output time, frequent for rational data such as the paper's, is
  otherwise missed by CasADi 3.8;
* if the force after the impact still pushes into the edge and either the rebound speed
  ``e |dq_j|`` is below ``rest_velocity`` or (e < 1) the rest of the Zeno sequence under
  that push would last less than ``rest_time`` (5e-2 s), enters resting contact instead
  (``dq_j = 0``, the normal acceleration clipped to leave only, ``k_j = -+1``): a Zeno
  sequence ends here instead of stalling the integrator or tunnelling through the edge.
  (``rest_time`` exists because CasADi 3.8 was measured to miss the crossings of bounces a
  few micrometres high that follow each other within ~10 ms.)  The rest then starts up to
  ``rest_time`` before the accumulation point of the ideal Zeno sequence.

Grazing contact (the ball reaches an edge with zero normal velocity) is not an impact:
``s`` is unchanged; it becomes resting contact if the force pushes into the edge and
is otherwise ignored.  A resting contact ends when the normal force turns away (its release
indicator ``k_j u_j + RELEASE_EPS`` fired: the transition releases on the fired index, since
CasADi may locate the crossing where ``k_j u_j`` is still barely positive).
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import sys
from collections.abc import Callable
from functools import lru_cache

import casadi as ca
import numpy as np

from ._limits import check_fold_range, check_memory
from ._validate import finite_number, positive, time_grid
from ._validate import finite_vector as finite_vector_of
from .controller import controller_function
from .reference import FreeBallReference, Reference, wall_name
from .result import Impact, SimulationResult
from .scenario import Scenario
from .table import Table

__all__ = ["HeldForcePlant", "HybridModel", "simulate_hybrid", "simulate_plant"]

NX = 18
NP = 18
EDGE_EPS = 1e-9
#: the contact-release indicators are ``k_j u_j + RELEASE_EPS``: strictly positive where the
#: force is exactly 0, so that a force turning away exactly on an output time is reported
#: (CasADi 3.8 sees a crossing only from > 0 to < 0 across an output interval; an indicator
#: that is exactly 0 at an output time is missed, see ``tests/test_mutants_hybrid.py``)
RELEASE_EPS = 1e-300
_SL = {n: slice(2 * i, 2 * i + 2) for i, n in enumerate(("q", "dq", "qh", "vh", "c", "s", "k", "b0", "bL"))}


class HybridModel:
    """The CasADi pieces of the hybrid closed loop (or of the plant under a given force).

    Parameters
    ----------
    force : ``"controller"`` for controller (4), ``"input"`` for a force held in the
        parameters ``p[16:18]`` (co-simulation), or a callable ``f(t) -> 2 values`` written
        with CasADi-compatible operations for an open-loop force in P.
    reference : the reference; a :class:`FreeBallReference` enters as parameters (so one
        model serves every free-ball scenario), any other is built into the expressions.
    rest_velocity : rebound speed below which an impact becomes resting contact.
    rest_time : for e < 1, an impact also becomes resting contact when the rest of its Zeno
        sequence under the current push (``2 e |v| / (a (1 - e))``) would last less than this.

    Attributes
    ----------
    dae : dict with ``t, x, p, ode, zero`` for :func:`casadi.integrator`.
    transition : the ``transition`` Function (inputs ``casadi.event_in()``).
    force_fn : Function ``force(t, x, p) -> u`` (force in P before contact clipping).
    """

    def __init__(self, force: str | Callable = "controller", reference: Reference | None = None,
                 rest_velocity: float = 1e-6, rest_time: float = 5e-2):
        if not (force in ("controller", "input") or callable(force)):
            raise ValueError(f"force must be 'controller', 'input' or a callable f(t) -> 2 values, got {force!r}")
        self.rest_velocity = positive("rest_velocity", rest_velocity)
        self.rest_time = positive("rest_time", rest_time)
        tau = ca.SX.sym("t")
        x = ca.SX.sym("x", NX)
        # p = (L1, L2, e, gains(8), y0(2), v(2), t0, u(2)): the integrator runs in chunks
        # whose own time starts at 0 (the model's time is t = t0 + tau); u is the held force
        # of force="input"
        p = ca.SX.sym("p", NP)
        t = tau + p[15]
        L, e, gains = p[0:2], p[2], p[3:11]
        q, dq, qh, vh, c, s, k, b0, bL = (x[_SL[n]] for n in ("q", "dq", "qh", "vh", "c", "s", "k", "b0", "bL"))

        def force_of(xx):
            qq, cc, ss = xx[_SL["q"]], xx[_SL["c"]], xx[_SL["s"]]
            if force == "controller":
                if reference is None or isinstance(reference, FreeBallReference):
                    y = p[11:13] + p[13:15] * t
                    dy = p[13:15] + 0 * t
                    ddy = ca.SX.zeros(2) + 0 * t
                else:
                    y, dy, ddy = reference.symbolic(t)
                out = controller_function()(
                    cc + ss * qq, ss, y, dy, ddy, xx[_SL["qh"]], xx[_SL["vh"]], gains
                )
                return out[0], out[1], out[2]
            if force == "input":
                return p[16:18] + 0 * t, ca.SX.zeros(2), ca.SX.zeros(2)
            fu = force(t)
            u = ca.vertcat(ca.SX(fu[0]), ca.SX(fu[1])) + 0 * t
            return u, ca.SX.zeros(2), ca.SX.zeros(2)

        u, dqh, dvh = force_of(x)
        acc = ca.if_else(k == 0, u, ca.if_else(k < 0, ca.fmax(u, 0), ca.fmin(u, 0)))
        ode = ca.vertcat(dq, acc, dqh, dvh, ca.SX.zeros(10))
        # the edge indicators trigger at b0 <= -EDGE_EPS L and bL >= L + EDGE_EPS L, just past
        # the edges: a crossing exactly on an output time (frequent for rational data such as
        # the paper's) is otherwise missed by CasADi 3.8, and after an event located early the
        # ball may sit slightly outside P; each transition re-arms b0, bL past the ball so every
        # indicator restarts positive.  The transition's mirror absorbs these offsets.
        off = ca.fabs(k) * L
        zero = ca.vertcat(
            q[0] - b0[0] + off[0], bL[0] - q[0] + off[0], q[1] - b0[1] + off[1], bL[1] - q[1] + off[1],
            ca.if_else(k[0] == 0, 1, k[0] * u[0] + RELEASE_EPS),
            ca.if_else(k[1] == 0, 1, k[1] * u[1] + RELEASE_EPS),
        )
        self.dae = {"t": tau, "x": x, "p": p, "ode": ode, "zero": zero}
        self.force_fn = ca.Function("force", [tau, x, p], [u], ["t", "x", "p"], ["u"])

        # ---------------------------------------------------------------- transition
        # the edge whose indicator fired is hit; the others only if within tol (corners)
        index = ca.SX.sym("index")
        tol = 1e-9 * L
        fired0 = ca.vertcat(index == 0, index == 2)
        firedL = ca.vertcat(index == 1, index == 3)
        at0 = ca.logic_and(ca.logic_or(q <= tol, fired0), k == 0)
        atL = ca.logic_and(ca.logic_or(q >= L - tol, firedL), k == 0)
        into = ca.logic_or(ca.logic_and(at0, dq < 0), ca.logic_and(atL, dq > 0))
        s_new = ca.if_else(into, -s, s)
        c_new = ca.if_else(ca.logic_and(into, atL), c + 2 * s * L, c)
        x_tent = ca.vertcat(ca.if_else(at0, 0, ca.if_else(atL, L, q)), ca.if_else(into, -e * dq, dq),
                            qh, vh, c_new, s_new, k, b0, bL)
        u_post = force_of(x_tent)[0]
        # Event-time correction.  In normal coordinates (d = distance inside the edge,
        # vn, an = velocity and acceleration along the inward normal) the ball crossed the
        # edge lag = d / vn before the located event (lag < 0: the event came early; one
        # Newton step on d = vn lag - an lag^2 / 2).  Replay the impact at the crossing:
        # vc = vn - an lag, rebound -e vc, then lag of motion under the post-impact force.
        # With e = 1 in closed loop (the force flips with sigma) this is the exact mirror
        # d -> -d, vn -> -vn, which keeps q_inf = c + s q continuous to rounding.
        sgn = ca.if_else(atL, -1, 1)
        d = ca.if_else(atL, L - q, q)
        vn, an, an_post = sgn * dq, sgn * acc, sgn * u_post
        vn_safe = ca.if_else(vn == 0, -1e-300, vn)
        lag0 = d / vn_safe
        lag = lag0 - (vn * lag0 - an * lag0**2 / 2 - d) / ca.if_else(vn - an * lag0 == 0, vn_safe, vn - an * lag0)
        vb = -e * (vn - an * lag)
        d_post = vb * lag + an_post * lag**2 / 2
        vn_post = vb + an_post * lag
        q_new = ca.if_else(into, ca.if_else(atL, L - d_post, d_post), ca.if_else(at0, 0, ca.if_else(atL, L, q)))
        dq_imp = ca.if_else(into, sgn * vn_post, dq)
        pushes = ca.logic_or(ca.logic_and(at0, u_post < 0), ca.logic_and(atL, u_post > 0))
        # remaining duration of the Zeno sequence if the push stayed constant: the flights
        # 2 e^n |v| / a sum to 2 e |v| / (a (1 - e))
        # (from the rebound speed at the crossing, vb, not from the state at the event)
        zeno_left = 2 * ca.fabs(vb) / (ca.fmax(ca.fabs(u_post), 1e-300) * ca.fmax(1 - e, 1e-300))
        short = ca.logic_and(e < 1, zeno_left < self.rest_time)
        slow = ca.logic_or(
            ca.logic_and(into, ca.logic_or(ca.fabs(vb) < self.rest_velocity, short)), dq == 0
        )
        rest = ca.logic_and(ca.logic_and(ca.logic_or(at0, atL), slow), pushes)
        k_rest = ca.if_else(rest, ca.if_else(at0, -1, 1), k)
        dq_new = ca.if_else(rest, 0, dq_imp)
        q_new = ca.if_else(rest, ca.if_else(at0, 0, L), q_new)
        # a contact ends when the force turns away, or when its release indicator fired: CasADi
        # locates the crossing up to ~1e-6 s early, where k u is still (barely) > 0, and does
        # not report the same crossing again after the transition
        fired_release = ca.vertcat(index == 4, index == 5)
        release = ca.logic_and(k != 0, ca.logic_or(k * u <= 0, fired_release))
        k_new = ca.if_else(release, 0, k_rest)
        b0_new = ca.fmin(q_new, 0) - EDGE_EPS * L
        bL_new = ca.fmax(q_new, L) + EDGE_EPS * L
        post = ca.vertcat(q_new, dq_new, qh, vh, c_new, s_new, k_new, b0_new, bL_new)
        self.transition = ca.Function(
            "transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post}, ca.event_in(), ca.event_out()
        )


class _Recorder(ca.Callback):
    """The ``transition`` Function wrapped so that every event is logged (time, pre, post)."""

    def __init__(self, transition: ca.Function, name: str = "transition_recorder"):
        ca.Callback.__init__(self)
        self._tr = transition
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.limit = None  # stop the integration after this many events (a runaway loop)
        self.overflow = False
        self.construct(name, {})

    def get_n_in(self):
        return self._tr.n_in()

    def get_n_out(self):
        return self._tr.n_out()

    def get_name_in(self, i):
        return self._tr.name_in(i)

    def get_name_out(self, i):
        return self._tr.name_out(i)

    def get_sparsity_in(self, i):
        return self._tr.sparsity_in(i)

    def get_sparsity_out(self, i):
        return self._tr.sparsity_out(i)

    def eval(self, arg):
        if self.limit is not None and len(self.log) >= self.limit:
            self.overflow = True
            raise RuntimeError("too many events")
        out = self._tr.call(arg)
        self.log.append((float(arg[1]), np.array(arg[2]).ravel(), np.array(out[0]).ravel()))
        return out


@lru_cache(maxsize=16)
def _model(force, reference, rest_velocity: float, rest_time: float) -> HybridModel:
    return HybridModel(force, reference, rest_velocity, rest_time)


#: at most this many internal output intervals (horizon / h_max) in one run
MAX_INTERVALS = 50_000_000


def _internal_grid(t: np.ndarray, h_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Output grid refined so no gap exceeds ``h_max``; indices of the user's points."""
    need = float(np.sum(np.diff(t)) / h_max)
    if not need <= MAX_INTERVALS:
        raise ValueError(
            f"horizon T = {t[-1]:.6g} needs {need:.3g} internal steps of h_max = {h_max:g} s; at most "
            f"{MAX_INTERVALS:.0e} are supported (T <= {t[0] + MAX_INTERVALS * h_max:.6g} at this h_max)"
        )
    if t[-1] + h_max == t[-1]:
        raise ValueError(f"times up to t = {t[-1]:.6g} do not resolve h_max = {h_max:g} s in double precision")
    m = np.maximum(1, np.ceil(np.diff(t) / h_max - 1e-9).astype(int))
    idx = np.concatenate([[0], np.cumsum(m)])
    start = np.repeat(t[:-1], m)
    step = np.repeat(np.diff(t) / m, m)
    k = np.arange(idx[-1]) - np.repeat(idx[:-1], m) + 1
    tin = np.concatenate([t[:1], start + k * step])
    tin[idx] = t
    return tin, idx


#: internal output intervals per integrator call
CHUNK = 250
#: extra CVODES settings (BDF, the default, locates events within ~1e-6 s; Adams with
#: functional iteration was measured 15 % faster but locates them up to 4e-3 s late, and
#: then misses the next crossing of small bounces).  CVODES's own messages are silenced:
#: the CV_ILL_INPUT it reports inside CasADi's event location is handled by the retries.
_OPTS: dict = {"disable_internal_warnings": True}
#: refinements of a chunk's grid tried when CVODES fails inside CasADi's event location
RETRIES = 4


#: what CasADi 3.8 prints each time an integrator with events is built
EVENT_NOTE = "Event support is experimental"
_event_note_shown = False


def _integrator(*args):
    """``casadi.integrator(*args)``, letting CasADi's ``EVENT_NOTE`` through once per process.

    CasADi prints the note (a C++ warning routed to Python's ``sys.stderr``) every time an
    integrator with events is built, i.e. for every model and chunk grid.  It is shown once,
    in the user's own process; a worker process (a Dask worker of a sweep, started by
    ``multiprocessing``) does not repeat it between the progress lines.  Whatever else CasADi
    prints while building is passed on unchanged.
    """
    global _event_note_shown
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(buf):
            return ca.integrator(*args)
    finally:
        for line in buf.getvalue().splitlines(keepends=True):
            if EVENT_NOTE in line:
                if _event_note_shown or multiprocessing.parent_process() is not None:
                    continue
                _event_note_shown = True
            sys.stderr.write(line)


@lru_cache(maxsize=64)
def _chunk_integrator(model: HybridModel, rel: tuple[float, ...], tol: float):
    rec = _Recorder(model.transition)
    opts = dict(transition=rec, abstol=tol, reltol=tol, max_events=100_000, max_num_steps=100_000,
                **_OPTS)
    return _integrator("billiard", "cvodes", model.dae, 0.0, list(rel), opts), rec


def _refine(rel: np.ndarray, n: int) -> np.ndarray:
    """Each interval of ``rel`` split in ``n``: the points of ``rel`` stay at indices ``k n``."""
    if n == 1:
        return rel
    frac = np.arange(n) / n
    inner = (rel[:-1, None] + np.diff(rel)[:, None] * frac[None, :]).reshape(-1)
    return np.concatenate([inner, rel[-1:]])


def _first_miss(x: np.ndarray, slack: bool = True) -> tuple[int, int] | None:
    """First row of ``x`` (states) past an armed edge threshold, and that edge's indicator.

    An indicator that is negative at an output time is a crossing CasADi did not report
    (with ``slack``, only beyond ``EDGE_EPS |bL|`` past the threshold: CasADi's own location
    may leave the ball that far past it; without, where the indicator itself is negative).
    """
    q, k, b0, bL = x[:, _SL["q"]], x[:, _SL["k"]], x[:, _SL["b0"]], x[:, _SL["bL"]]
    slack = EDGE_EPS * np.abs(bL) if slack else 0.0
    past0 = (q < b0 - slack) & (k == 0)
    pastL = (q > bL + slack) & (k == 0)
    rows = np.nonzero(past0.any(axis=1) | pastL.any(axis=1))[0]
    if rows.size == 0:
        return None
    i = int(rows[0])
    j = int(np.argmax(past0[i] | pastL[i]))
    return i, 2 * j + (1 if pastL[i, j] else 0)


def _rest_near_edges(model, x, p, reach: float = 1e-3):
    """``x`` with resting contact on each free axis within ``reach * L`` of an edge it is
    pushed into (None if there is none)."""
    x = np.array(x, dtype=float)
    u = np.array(model.force_fn(0.0, x, p)).ravel()
    L = np.asarray(p[0:2], dtype=float)
    changed = False
    for j in (0, 1):
        q, k = x[_SL["q"]][j], x[_SL["k"]][j]
        if k != 0:
            continue
        for side, pushes in ((0, u[j] < 0), (1, u[j] > 0)):
            if pushes and abs(q - side * L[j]) <= reach * L[j]:
                x[_SL["q"].start + j] = side * L[j]
                x[_SL["dq"].start + j] = 0.0
                x[_SL["k"].start + j] = 1.0 if side else -1.0
                x[_SL["b0"].start + j] = -EDGE_EPS * L[j]
                x[_SL["bL"].start + j] = (1 + EDGE_EPS) * L[j]
                changed = True
    return x if changed else None


#: the scan of an interval CasADi's event location cannot pass: points per level, levels,
#: and at most this many scanned impacts in a row in one output interval (a Zeno tail needs
#: a few dozen before it comes to rest; a runaway loop needs thousands and is stopped instead)
SCAN_POINTS = 64
SCAN_LEVELS = 3
MAX_SCANS = 64


@lru_cache(maxsize=16)
def _plain_integrator(model: HybridModel, rel: tuple[float, ...], tol: float):
    """The model's ODE without events (no ``zero``) on the grid ``rel``."""
    dae = {key: model.dae[key] for key in ("t", "x", "p", "ode")}
    opts = dict(abstol=tol, reltol=tol, max_num_steps=100_000, **_OPTS)
    return ca.integrator("billiard_plain", "cvodes", dae, 0.0, list(rel), opts)


def _scan(model, x0, p, a: float, b: float, tol: float):
    """The first crossing of an armed edge in ``[a, b]`` from ``x0``, integrated without events.

    Each level integrates ``SCAN_POINTS`` equal steps of the bracket found by the previous
    one, from its last state before the crossing: after ``SCAN_LEVELS`` levels the ball is
    past the edge by at most ``(b - a) / SCAN_POINTS**SCAN_LEVELS`` s of motion.  Returns
    ``(t, x, index)``, the first output time past the edge, the state there and the edge's
    indicator, or None if the ball crosses no edge in ``[a, b]``.
    """
    t0, x = a, np.asarray(x0, dtype=float)
    width = b - a
    for _ in range(SCAN_LEVELS):
        rel = np.round(width * np.arange(1, SCAN_POINTS + 1) / SCAN_POINTS, 14)
        q = np.array(p, dtype=float)
        q[15] = t0
        xs = np.array(_plain_integrator(model, tuple(rel), tol)(x0=x, p=q)["xf"]).T
        miss = _first_miss(xs, slack=False)
        if miss is None:
            return None
        i, index = miss
        t_past, x_past = t0 + rel[i], xs[i]
        if i > 0:
            t0, x = t0 + rel[i - 1], xs[i - 1]
        width = rel[0]
    return t_past, x_past, index


def _replay(model, p, t: float, x, index: int):
    """The transition at ``t`` for the edge ``index`` (and, at a corner, the other edge too)."""
    q = np.array(p, dtype=float)
    q[15] = t

    def apply(idx, xx):
        return np.array(model.transition(index=idx, t=0.0, x=xx, p=q)["post_x"]).ravel()

    post = apply(index, x)
    while (m := _first_miss(post[None])) is not None:
        post = apply(m[1], post)
    return post


class _TooManyEvents(Exception):
    """More events in a chunk than the run's budget (see ``max_events``)."""


def _advance(model, x0, p, seg, tol, _rested: bool = False, limit: int | None = None, _scans: int = 0):
    """Integrate over the grid ``seg`` from ``x0``; returns states at ``seg[1:]`` and events.

    CasADi 3.8 stops CVODES at the next output time or at the crossing time projected
    linearly from the last stop (``t - g / g'``), whichever is first, and locates a crossing by
    interpolating in the last CVODES step only: when the crossing lies in an earlier step,
    CVODES stops with ``CV_ILL_INPUT`` ("tout too far back").  That happens when the
    projection lies past the crossing, i.e. for a ball accelerating into an edge.  CasADi also
    sometimes does not report a crossing at all (seen for an edge approached again shortly
    after a bounce, while the other axis rests on an edge).  Both become unlikely on a denser
    grid, so a chunk that fails, or ends with a state past an armed edge, is retried on a 3x
    finer grid (up to ``RETRIES`` times).  If CVODES still fails, the chunk is split in two,
    down to one output interval, where the first crossing is found by integrating without
    events (:func:`_scan`) and the impact is replayed there; if there is none, an axis near an
    edge and pushed into it is put at rest on it (the tail of a Zeno sequence) and the
    interval is tried once more.  If a crossing is still missed, the impact is applied at the
    first output time past it: the transition replays it at the crossing (``lag = d / v_n``).
    """
    p = np.array(p, dtype=float)
    p[15] = seg[0]
    rel = seg - seg[0]
    missed = None
    for attempt in range(RETRIES + 1):
        n = 3**attempt
        grid = _refine(rel, n)
        F, rec = _chunk_integrator(model, tuple(np.round(grid[1:], 14)), tol)
        rec.log = []
        rec.limit, rec.overflow = limit, False
        try:
            xf = np.array(F(x0=x0, p=p)["xf"]).T
        except RuntimeError:
            if rec.overflow:
                raise _TooManyEvents(rec.log[-1] if rec.log else (seg[0], x0, x0)) from None
            continue
        xf = xf[n - 1 :: n]
        log = [(seg[0] + tt, pre, post) for tt, pre, post in rec.log]
        miss = _first_miss(xf)
        if miss is None:
            return xf, log
        missed = (xf, log, miss)
    if missed is None and len(seg) > 2:
        # CVODES failed on every grid: split the chunk (the failure is local to one event)
        mid = len(seg) // 2
        xa, ea = _advance(model, x0, p, seg[: mid + 1], tol, _rested, limit)
        xb, eb = _advance(model, xa[-1], p, seg[mid:], tol, _rested, None if limit is None else limit - len(ea))
        return np.vstack([xa, xb]), ea + eb
    if missed is None:
        # one output interval that CVODES cannot pass on any grid.  CasADi 3.8 stops CVODES at
        # the next output time or at the crossing projected from the last one (t - g / g'),
        # whichever comes first, and locates a crossing only within CVODES's last step before
        # that stop.  A ball accelerating into an edge (a start at rest just off it, the slow
        # bounces of a Zeno sequence) has its projected crossing past the real one, often
        # several steps past.  Find the crossing without events and replay the impact there.
        # (not for a loop that _cause finds hopeless: impacts every few microseconds, from a far
        # observer or too large gains, are stopped with that diagnosis as before)
        scan = _scans < MAX_SCANS and _cause(model, x0, p, seg) == _NO_CAUSE
        found = _scan(model, x0, p, seg[0], seg[-1], tol) if scan else None
        if found is not None:
            t_c, pre, index = found
            post = _replay(model, p, t_c, pre, index)
            events = [(t_c, pre, post)]
            if t_c >= seg[-1] - 1e-13 * max(1.0, abs(seg[-1])):  # at the interval's end (to rounding)
                return post[None], events
            if limit is not None and limit <= 1:
                raise _TooManyEvents(events[-1])
            xb, eb = _advance(model, post, p, np.array([t_c, seg[-1]]), tol, _rested,
                              None if limit is None else limit - 1, _scans + 1)
            return xb, events + eb
    if missed is None and not _rested:
        # one output interval that CVODES cannot pass on any grid: seen only in the tail of a
        # Zeno sequence (e close to 1: events ~10 ms apart and shrinking).  Cut the tail: an
        # axis that is near an edge and pushed into it starts resting there, then retry once.
        x_rest = _rest_near_edges(model, x0, p)
        if x_rest is not None:
            return _advance(model, x_rest, p, seg, tol, _rested=True, limit=limit)
    if missed is None:
        raise RuntimeError(
            f"the hybrid integration failed between t = {seg[0]:.6g} and {seg[-1]:.6g} even on a "
            f"{3**RETRIES}x finer grid (CasADi event location): " + _cause(model, x0, p, seg)
        )
    xf, log, (i, index) = missed
    t_i = seg[i + 1]
    pre = xf[i]
    def apply(idx, x):
        out = model.transition(index=idx, t=t_i - seg[0], x=x, p=p)
        return np.array(out["post_x"]).ravel()

    post = apply(index, pre)
    while (m := _first_miss(post[None])) is not None:  # a corner: the other edge too
        post = apply(m[1], post)
    head = [*xf[:i], post]
    events = [e for e in log if e[0] < t_i] + [(t_i, pre, post)]
    if i + 2 < len(seg):
        tail, tail_events = _advance(model, post, p, seg[i + 1 :], tol, limit=limit)
        head.extend(tail)
        events.extend(tail_events)
    return np.array(head), events


def _cause(model, x0, p, seg) -> str:
    """The likely cause of an integration failure from the state ``x0`` at ``seg[0]``."""
    x0 = np.asarray(x0, dtype=float)
    if not np.all(np.isfinite(x0)):
        return "the state is not finite (NaN or inf)"
    u = np.array(model.force_fn(0.0, x0, p)).ravel()
    if not np.all(np.isfinite(u)):
        return f"the force u = {u.tolist()} is not finite (check the force or the reference)"
    L = np.asarray(p[0:2], dtype=float)
    q_inf = x0[_SL["c"]] + x0[_SL["s"]] * x0[_SL["q"]]
    gap = np.abs(q_inf - x0[_SL["qh"]])
    if np.max(gap / L) > 1e3:
        return (f"the observer state qhat = {x0[_SL['qh']].tolist()} is {gap.max():.3g} away from the ball "
                f"at q_inf = {q_inf.tolist()} (copy index about {np.round(q_inf / L).astype(int).tolist()}): "
                "the transient drives impacts faster than they can be located; start the ball in a "
                "copy near the observer and the reference (copy0, observer state)")
    # the time between impacts under this force from rest: sqrt(2 L / |u|)
    fast = np.sqrt(2 * L / np.maximum(np.abs(u), 1e-300))
    speed = np.abs(x0[_SL["dq"]])
    flight = np.minimum(fast, np.where(speed > 0, L / np.maximum(speed, 1e-300), np.inf))
    if np.min(flight) < 1e-4:
        return (f"the force |u| = {np.abs(u).max():.3g} and speed {speed.max():.3g} give an impact every "
                f"{np.min(flight):.2g} s (the ball is at q_inf = {q_inf.tolist()}, far from the reference "
                "or with too large gains or initial velocity); reduce the initial distance to the "
                "reference (copy0, q0, observer state) or the gains")
    return _NO_CAUSE


#: what :func:`_cause` says when it finds no specific cause
_NO_CAUSE = "try a smaller h_max or a looser tol"


def _check_force(model: HybridModel, x0, p, t, what: str) -> None:
    """Raise ``ValueError`` if the force at the initial state is not finite on the grid ``t``."""
    n = len(t)
    X = np.tile(np.asarray(x0, dtype=float)[:, None], n)
    u = np.array(model.force_fn.map(n)(np.asarray(t, dtype=float) - p[15], X, np.tile(p[:, None], n)))
    bad = np.nonzero(~np.all(np.isfinite(u), axis=0))[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{what} is not finite at t = {t[i]:.6g} (u = {u[:, i].tolist()}); "
                         "it must be finite at every time")


#: Default bound on the events of one run (a runaway closed loop is stopped, not followed).
MAX_EVENTS = 50_000


def _integrate(model: HybridModel, x0, p, t, tol, h_max, max_events: int = MAX_EVENTS):
    tin, idx = _internal_grid(np.asarray(t, dtype=float), h_max)
    xs = [np.asarray(x0, dtype=float)]
    log = []
    for k in range(0, len(tin) - 1, CHUNK):
        seg = tin[k : k + CHUNK + 1]
        try:
            xf, events = _advance(model, xs[-1], p, seg, tol, limit=max_events - len(log) + 1)
        except _TooManyEvents as exc:
            t_last, pre, _ = exc.args[0]
            speed = float(np.max(np.abs(np.asarray(pre)[_SL["dq"]])))
            raise RuntimeError(
                f"more than max_events = {max_events} impacts by t = {t_last:.6g} (ball speed {speed:.3g} there): "
                "the closed loop diverges or chatters (check the gains and the force); raise max_events for a "
                "run that really has that many impacts") from None
        xs.extend(xf)
        log.extend(events)
    return np.array(xs)[idx], log


def _impacts_from_log(table: Table, log) -> tuple[Impact, ...]:
    out = []
    for tt, pre, post in log:
        for j in (0, 1):
            s_pre, s_post = pre[_SL["s"]][j], post[_SL["s"]][j]
            k_pre, k_post = pre[_SL["k"]][j], post[_SL["k"]][j]
            if s_pre != s_post or (k_pre == 0 and k_post != 0):
                L = table.lengths[j]
                side = 1 if post[_SL["q"]][j] >= 0.5 * L else 0
                # the event is located within ~1e-6 s (and past the EDGE_EPS offset): move
                # the time to where the motion crossed the edge, to first order
                q_pre, v_pre = pre[_SL["q"]][j], pre[_SL["dq"]][j]
                overshoot = (q_pre - L) if side else -q_pre
                t_hit = max(0.0, tt - overshoot / abs(v_pre)) if v_pre != 0 else tt
                out.append(Impact(float(t_hit), wall_name(j, side), tuple(pre[_SL["dq"]]),
                                  tuple(post[_SL["dq"]])))
    out.sort(key=lambda i: i.time)
    return tuple(out)


def _arm(table: Table) -> np.ndarray:
    """Initial edge thresholds ``(b0, bL)``."""
    return np.concatenate([-EDGE_EPS * table.lengths, (1 + EDGE_EPS) * table.lengths])


def _params(scenario: Scenario) -> np.ndarray:
    ref = scenario.reference
    y0, v = (ref.start, ref.velocity) if isinstance(ref, FreeBallReference) else (np.zeros(2), np.zeros(2))
    return np.concatenate(
        [scenario.table.lengths, [scenario.restitution], scenario.gains.vector(), y0, v, [0.0, 0.0, 0.0]]
    )


def simulate_hybrid(scenario: Scenario, *, tol: float = 1e-12, h_max: float = 0.1,
                    rest_velocity: float = 1e-6, rest_time: float = 5e-2,
                    max_events: int = MAX_EVENTS) -> SimulationResult:
    """Simulate the closed loop in the table with CasADi/CVODES and event location.

    Parameters
    ----------
    scenario : Scenario
    tol : CVODES absolute and relative tolerance.
    h_max : the integrator reports (internally) at least every ``h_max`` seconds.
    rest_velocity, rest_time : when an impact turns into resting contact (see :class:`HybridModel`).
    max_events : the run stops with ``RuntimeError`` after this many impacts (a diverging or
        chattering loop), instead of following it for ever.

    Examples
    --------
    >>> from billiard_unfolding import paper_example
    >>> r = simulate_hybrid(paper_example(horizon=20.0, points=201))
    >>> r.impacts[0].wall, round(r.impacts[0].time, 6), bool(r.tracking_error[-1] < 1e-2)
    ('B', 1.817177, True)
    """
    positive("tol", tol)
    positive("h_max", h_max)
    check_memory(f"points = {scenario.points}", scenario.points, "hybrid point", "use fewer output points")
    if scenario.horizon / h_max <= MAX_INTERVALS:  # else the integrator's step count refuses the horizon first
        check_fold_range(scenario)
    ref = scenario.reference
    key = None if isinstance(ref, FreeBallReference) else ref
    if key is not None:
        _check_reference(ref, scenario.t)
    model = _model("controller", key, float(rest_velocity), float(rest_time))
    table = scenario.table
    c0, s0 = table.offsets(scenario.copy0)
    x0 = np.concatenate([scenario.q0, scenario.dq0, scenario.qhat0, scenario.vhat0, c0, s0, [0, 0],
                         _arm(table)])
    p = _params(scenario)
    t = scenario.t
    _check_force(model, x0, p, t, "the controller's force (from the reference)")
    if isinstance(max_events, bool) or not float(max_events).is_integer() or max_events < 1:
        raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
    xs, log = _integrate(model, x0, p, t, tol, h_max, int(max_events))
    return _result(table, model, ref, t, xs, p, log, "hybrid")


def _check_reference(ref: Reference, t: np.ndarray) -> None:
    """Raise ``ValueError`` if the reference or its derivatives are not finite on ``t``."""
    for name, fn in (("y_inf", ref.y_inf), ("dy_inf", ref.dy_inf), ("ddy_inf", ref.ddy_inf)):
        v = np.asarray(fn(t), dtype=float)
        bad = np.nonzero(~np.all(np.isfinite(v.reshape(len(t), -1)), axis=1))[0]
        if bad.size:
            raise ValueError(f"the reference's {name} is not finite at t = {t[int(bad[0])]:.6g}")


def _result(table, model, ref, t, xs, p, log, method) -> SimulationResult:
    q_raw, dq = xs[:, _SL["q"]], xs[:, _SL["dq"]]
    c, s = xs[:, _SL["c"]], xs[:, _SL["s"]]
    q_inf = c + s * q_raw
    u = np.array(model.force_fn.map(len(t))(t, xs.T, np.tile(p[:, None], len(t)))).T
    y_inf = ref.y_inf(t) if ref is not None else np.full((len(t), 2), np.nan)
    dy_inf = ref.dy_inf(t) if ref is not None else np.full((len(t), 2), np.nan)
    return SimulationResult(
        t=t,
        q=table.fold(q_inf),
        dq=dq,
        q_inf=q_inf,
        dq_inf=s * dq,
        y=table.fold(y_inf) if ref is not None else y_inf,
        y_inf=y_inf,
        dy_inf=dy_inf,
        u=u,
        qhat=xs[:, _SL["qh"]],
        vhat=xs[:, _SL["vh"]],
        impacts=_impacts_from_log(table, log),
        contact=xs[:, _SL["k"]].astype(int),
        method=method,
        info={"events": len(log), "q_raw": q_raw,
              "max_outside": float(np.max(np.maximum(-q_raw, q_raw - table.lengths).clip(0)))},
    )


def simulate_plant(table: Table, q0, dq0, t, force: Callable | None = None, restitution: float = 1.0,
                   *, tol: float = 1e-12, h_max: float = 0.1, rest_velocity: float = 1e-6,
                   rest_time: float = 5e-2) -> SimulationResult:
    """The plant (1) alone under an open-loop force ``force(t)`` in P (default: none).

    The reference and observer columns of the result are NaN / zero.

    Examples
    --------
    >>> r = simulate_plant(Table(3, 1), [1, 0.5], [1, 0], [0, 1, 2, 3])
    >>> [round(i.time, 9) for i in r.impacts], np.round(r.q[-1], 9).tolist()
    ([2.0], [2.0, 0.5])
    """
    from ._validate import finite_vector
    from ._validate import restitution as check_e

    e = check_e(restitution)
    q0 = table.check_in_table("initial ball position q0", finite_vector("q0", q0, 2))
    dq0 = finite_vector("initial ball velocity dq0", dq0, 2)
    t = time_grid("t (time grid)", t)
    positive("tol", tol)
    positive("h_max", h_max)
    f = force if force is not None else (lambda tt: [0.0, 0.0])
    model = HybridModel(f, None, rest_velocity, rest_time)
    p = np.concatenate([table.lengths, [e], np.ones(8), np.zeros(NP - 11)])
    x0 = np.concatenate([q0, dq0, np.zeros(4), [0, 0], [1, 1], [0, 0], _arm(table)])
    _check_force(model, x0, p, t, "force(t)")
    xs, log = _integrate(model, x0, p, t, tol, h_max)
    return _result(table, model, None, t, xs, p, log, "plant")


class HeldForcePlant:
    """The hybrid model's plant stepped under a force held over each step (co-simulation).

    One CasADi integrator with events (force ``"input"``) serves every step; impacts are
    located by CVODES inside the step exactly as in :func:`simulate_hybrid`.

    Parameters
    ----------
    table : Table.  q0, dq0 : initial state in P.  restitution : e in (0, 1].
    copy : initial copy of the unfolding bookkeeping (``q_inf = c + s q``).

    Examples
    --------
    >>> pl = HeldForcePlant(Table(3, 1), [1.0, 0.5], [1.0, 0.0])
    >>> for k in range(30):
    ...     pl.step(0.1 * k, 0.1, [0.0, 0.0])
    >>> [(round(i.time, 9), i.wall) for i in pl.impacts], np.round(pl.q, 9).tolist()
    ([(2.0, 'R')], [2.0, 0.5])
    """

    def __init__(self, table: Table, q0, dq0, restitution: float = 1.0, copy=(0, 0), *,
                 tol: float = 1e-12, rest_velocity: float = 1e-6, rest_time: float = 5e-2):
        from ._validate import finite_vector
        from ._validate import restitution as check_e

        self.table = table
        e = check_e(restitution)
        q0 = table.check_in_table("initial ball position q0", finite_vector("q0", q0, 2))
        dq0 = finite_vector("initial ball velocity dq0", dq0, 2)
        self.tol = positive("tol", tol)
        self._model = _model("input", None, float(rest_velocity), float(rest_time))
        c, s = table.offsets(copy)
        self.x = np.concatenate([q0, dq0, np.zeros(4), c, s, [0, 0], _arm(table)])
        self.p = np.concatenate([table.lengths, [e], np.ones(8), np.zeros(NP - 11)])
        self._log: list = []

    @property
    def q_inf(self) -> np.ndarray:
        """The ball in P_inf (the plant's own unfolding)."""
        return self.x[_SL["c"]] + self.x[_SL["s"]] * self.x[_SL["q"]]

    @property
    def q(self) -> np.ndarray:
        """The ball in P (``fold(q_inf)``)."""
        return self.table.fold(self.q_inf)

    @property
    def dq(self) -> np.ndarray:
        return self.x[_SL["dq"]].copy()

    @property
    def k(self) -> list[int]:
        """Resting-contact flags per axis (0, -1, +1)."""
        return [int(v) for v in self.x[_SL["k"]]]

    @property
    def impacts(self) -> tuple[Impact, ...]:
        return _impacts_from_log(self.table, self._log)

    def step(self, t: float, h: float, u) -> None:
        """Advance from ``t`` to ``t + h`` under the force ``u`` (in P) held constant."""
        u = finite_vector_of("force u", u, 2)
        t = finite_number("step start t", t)
        if t < 0:
            raise ValueError(f"step start t must be >= 0, got {t}")
        h = positive("step h", h)
        if not t + h > t:
            raise ValueError(f"step h = {h:g} is below the time resolution at t = {t:g}")
        self.p[16:18] = u
        # the transition releases a resting contact when the force turns away (k u <= 0) inside
        # an integration; a held force turns at a step's start, where no event fires: release there
        k = self.x[_SL["k"]]
        self.x[_SL["k"]] = np.where(k * u > 0, k, 0.0)
        seg = np.array([t, t + h])
        xf, events = _advance(self._model, self.x, self.p, seg, self.tol)
        self.x = xf[-1]
        self._log.extend(events)
