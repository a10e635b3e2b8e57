"""The closed loop in the table: plant (1) with impacts as CasADi integrator events.

The rectangle's contact model, with restitution and resting contact; the event driver
(:mod:`billiard_unfolding.hybrid.driver`) integrates it.  State ``x = (q, dq, qhat, vhat, c,
s, k, b0, bL)`` (each a 2-vector, laid out by :data:`STATE`; the parameters by :data:`PARAMS`):

* ``q, dq`` the ball in P, ``qhat, vhat`` the observer (unfolded);
* ``c, s`` the unfolding bookkeeping, ``q_inf = c + s * q`` with ``s = sigma_j = +-1``
  (the copy index ``j`` is ``c / L`` for ``s = +1`` and ``c / L - 1`` for ``s = -1``);
* ``k`` the resting-contact flag per axis: 0 free, -1 resting on ``q_j = 0``, +1 on ``q_j = L_j``;
* ``b0, bL`` where the edge indicators trigger, just past the edges (see below).

The DAE has six ``zero`` outputs, each triggering when it becomes negative: the four
edges (``q1``, ``L1 - q1``, ``q2``, ``L2 - q2``, switched off along an axis in contact) and
one contact-release indicator per axis.  The driver's engine locates them (the compiled loop
to rounding, CVODES within ~1e-6 s); the ``transition`` Function then, for every edge the
ball is on while moving into it:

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

A corner: when an edge's indicator fires, another axis within ``1e-9 L`` of its own edge is
hit at the same instant only if it reaches that edge within ``CORNER_TIME`` (1e-6 s) at a
normal speed above ``GRAZE`` (1e-12) times the ball's speed; a slower axis reaches its edge
later, at its own event, and one sliding along its edge at a rounding-level normal speed
grazes it.

Grazing contact (the ball reaches an edge with zero normal velocity) is not an impact:
``s`` is unchanged; it becomes resting contact if the force pushes into the edge and
is otherwise ignored.  A resting contact ends when the normal force turns away (its release
indicator ``k_j u_j + RELEASE_EPS`` fired: the transition releases on the fired index, since
CasADi may locate the crossing where ``k_j u_j`` is still barely positive).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import casadi as ca
import numpy as np

from .._limits import check_fold_range, check_memory
from .._validate import finite_number, positive, time_grid
from .._validate import finite_vector as finite_vector_of
from ..controller import (
    compensation_initial_state,
    compensation_jump_function,
    compensation_states,
    controller_function,
    restitution_estimate_function,
)
from ..impact import impact_function
from ..reference import FreeBallReference, Reference
from ..result import Impact, SimulationResult, impact_tuple
from ..scenario import Scenario
from ..tables import Box, Table
from .driver import (
    _NO_CAUSE,
    EDGE_EPS,
    MAX_EVENTS,
    MAX_INTERVALS,
    EventLog,
    Layout,
    advance,
    check_force,
    engine_name,
    forces,
    integrate,
    not_finite,
)

__all__ = ["PARAMS", "STATE", "HeldForcePlant", "HybridModel", "simulate_hybrid", "simulate_plant"]

@lru_cache(maxsize=32)
def state_layout(n: int, compensation: str = "none") -> Layout:
    """The state ``x`` of a box in n dimensions: the ball in P, the observer (unfolded), the
    unfolding bookkeeping ``q_inf = c + s q``, the contact flags and the edge thresholds (each n),
    and with a compensation of the restitution losses its state ``comp``
    (:func:`~billiard_unfolding.controller.compensation_states`).  One shared :class:`Layout`
    per arguments (a layout is never changed)."""
    blocks = [(name, n) for name in ("q", "dq", "qh", "vh", "c", "s", "k", "b0", "bL")]
    size = sum(k for _, k in compensation_states(n, compensation))
    return Layout(*blocks, *([("comp", size)] if size else []))


@lru_cache(maxsize=32)
def params_layout(n: int, compensation: str = "none") -> Layout:
    """The parameters ``p``: the sides, the restitution, the gains (4n, in the order of
    :meth:`Gains.vector`), the free-ball reference ``y0 + v t``, the chunk start ``t0`` (the
    model's time is ``t0 + tau``), the held force ``u`` of ``force="input"``, and for
    ``compensation="learned"`` the initial guess of e (``guess``).  One shared :class:`Layout`
    per arguments."""
    blocks = [("lengths", n), ("restitution", 1), ("gains", 4 * n), ("y0", n), ("v", n), ("t0", 1), ("u", n)]
    return Layout(*blocks, *([("guess", 1)] if compensation == "learned" else []))


#: the rectangle's layouts (n = 2), which the FMUs and the co-simulation read
STATE = state_layout(2)
PARAMS = params_layout(2)
#: a corner: an axis within 1e-9 L of its edge when another axis's impact fires is hit with it
#: if it reaches the edge within this time (s) at a normal speed above GRAZE times the speed
CORNER_TIME = 1e-6
GRAZE = 1e-12
#: the contact-release indicators are ``k_j u_j + RELEASE_EPS``: strictly positive where the
#: force is exactly 0, so that a force turning away exactly on an output time is reported
#: (CasADi 3.8 sees a crossing only from > 0 to < 0 across an output interval; an indicator
#: that is exactly 0 at an output time is missed, see ``tests/test_hybrid.py``)
RELEASE_EPS = 1e-300


class HybridModel:
    """The CasADi pieces of the hybrid closed loop (or of the plant under a given force).

    Parameters
    ----------
    force : ``"controller"`` for controller (4), ``"input"`` for a force held in the
        parameters' block ``"u"`` (co-simulation), or a callable ``f(t) -> 2 values`` written
        with CasADi-compatible operations for an open-loop force in P.
    reference : the reference; a :class:`FreeBallReference` enters as parameters (so one
        model serves every free-ball scenario), any other is built into the expressions.
    rest_velocity : rebound speed below which an impact becomes resting contact.
    rest_time : for e < 1, an impact also becomes resting contact when the rest of its Zeno
        sequence under the current push (``2 e |v| / (a (1 - e))``) would last less than this.
    n : the box's dimension.
    compensation : ``"none"`` (controller (4)), ``"known"`` or ``"learned"``: the controller's
        compensation of the restitution losses (:func:`~billiard_unfolding.controller_function`);
        its state is the block ``comp`` of ``x``, and the transition applies its jump
        (:func:`~billiard_unfolding.controller.compensation_jump_function`) to every axis
        whose ``sigma`` flips.

    Attributes
    ----------
    state, params : the layouts :data:`STATE` and :data:`PARAMS` of ``x`` and ``p``.
    dae : dict with ``t, x, p, ode, zero`` for :func:`casadi.integrator`.
    transition : the ``transition`` Function (inputs ``casadi.event_in()``).
    force_fn : Function ``force(t, x, p) -> u`` (force in P before contact clipping).
    """

    def __init__(self, force: str | Callable = "controller", reference: Reference | None = None,
                 rest_velocity: float = 1e-6, rest_time: float = 5e-2, n: int = 2, compensation: str = "none"):
        if not (force in ("controller", "input") or callable(force)):
            raise ValueError(f"force must be 'controller', 'input' or a callable f(t) -> n values, got {force!r}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n (the box's dimension) must be an integer >= 1, got {n!r}")
        self.rest_velocity = positive("rest_velocity", rest_velocity)
        self.rest_time = positive("rest_time", rest_time)
        self.n = n = int(n)
        self.name = "billiard" if n == 2 else f"billiard_{n}d"
        if compensation != "none" and force != "controller":
            raise ValueError(f"compensation {compensation!r} is the controller's: it needs force='controller'")
        self.compensation = comp_kind = compensation
        self.state, self.params = X, P = state_layout(n, compensation), params_layout(n, compensation)
        tau = ca.SX.sym("t")
        x = ca.SX.sym("x", X.size)
        # the integrator runs in chunks whose own time starts at 0: the model's time is t0 + tau
        p = ca.SX.sym("p", P.size)
        t = tau + p[P["t0"]]
        L, e, gains = p[P["lengths"]], p[P["restitution"]], p[P["gains"]]
        # the e the compensation starts from: the edges' own (known) or the initial guess (learned)
        e0 = p[P["guess"]] if comp_kind == "learned" else e
        q, dq, qh, vh, c, s, k, b0, bL = (x[X[name]] for name in ("q", "dq", "qh", "vh", "c", "s", "k", "b0", "bL"))

        def force_of(xx):
            qq, cc, ss = xx[X["q"]], xx[X["c"]], xx[X["s"]]
            if force == "controller":
                if reference is None or isinstance(reference, FreeBallReference):
                    y = p[P["y0"]] + p[P["v"]] * t
                    dy = p[P["v"]] + 0 * t
                    ddy = ca.SX.zeros(n) + 0 * t
                else:
                    y, dy, ddy = reference.symbolic(t)
                args = [cc + ss * qq, ss, y, dy, ddy, xx[X["qh"]], xx[X["vh"]], gains]
                if comp_kind == "none":
                    out = controller_function(n)(*args)
                    return out[0], out[1], out[2], None
                out = controller_function(n, "sigma", comp_kind)(*args, xx[X["comp"]], e0)
                return out[0], out[1], out[2], out[3]
            if force == "input":
                return p[P["u"]] + 0 * t, ca.SX.zeros(n), ca.SX.zeros(n), None
            fu = force(t)
            u = ca.vertcat(*[ca.SX(fu[j]) for j in range(n)]) + 0 * t
            return u, ca.SX.zeros(n), ca.SX.zeros(n), None

        u, dqh, dvh, dcomp = force_of(x)
        acc = ca.if_else(k == 0, u, ca.if_else(k < 0, ca.fmax(u, 0), ca.fmin(u, 0)))
        ode = ca.vertcat(dq, acc, dqh, dvh, ca.SX.zeros(X["bL"].stop - X["c"].start))
        if dcomp is not None:
            ode = ca.vertcat(ode, dcomp)
        # the edge indicators trigger at b0 <= -EDGE_EPS L and bL >= L + EDGE_EPS L, just past
        # the edges: a crossing exactly on an output time (frequent for rational data such as
        # the paper's) is otherwise missed by CasADi 3.8, and after an event located early the
        # ball may sit slightly outside P; each transition re-arms b0, bL past the ball so every
        # indicator restarts positive.  The transition's mirror absorbs these offsets.
        off = ca.fabs(k) * L
        # indicator 2 j + side for the face q_j = side * L_j (face order), then 2 n + j the release of axis j
        zero = ca.vertcat(
            *[z for j in range(n) for z in (q[j] - b0[j] + off[j], bL[j] - q[j] + off[j])],
            *[ca.if_else(k[j] == 0, 1, k[j] * u[j] + RELEASE_EPS) for j in range(n)],
        )
        self.dae = {"t": tau, "x": x, "p": p, "ode": ode, "zero": zero}
        self.force_fn = ca.Function("force", [tau, x, p], [u], ["t", "x", "p"], ["u"])

        # ---------------------------------------------------------------- transition
        # the edge whose indicator fired is hit; the others only if within tol (corners)
        index = ca.SX.sym("index")
        tol = 1e-9 * L
        fired0 = ca.vertcat(*[index == 2 * j for j in range(n)])
        firedL = ca.vertcat(*[index == 2 * j + 1 for j in range(n)])
        at0 = ca.logic_and(ca.logic_or(q <= tol, fired0), k == 0)
        atL = ca.logic_and(ca.logic_or(q >= L - tol, firedL), k == 0)
        # another axis is hit with the fired one (a corner) only if it reaches its edge within
        # CORNER_TIME and its normal speed is above rounding (GRAZE of the speed): a slow ball
        # within tol of an edge reaches it later, at its own event, and a ball sliding along an
        # edge with a rounding-level normal speed grazes it
        graze = GRAZE * ca.norm_inf(dq)
        soon0 = ca.logic_and(q <= -dq * CORNER_TIME, dq < -graze)
        soonL = ca.logic_and(L - q <= dq * CORNER_TIME, dq > graze)
        into = ca.logic_or(ca.logic_and(at0, ca.logic_and(dq < 0, ca.logic_or(fired0, soon0))),
                           ca.logic_and(atL, ca.logic_and(dq > 0, ca.logic_or(firedL, soonL))))
        s_new = ca.if_else(into, -s, s)
        c_new = ca.if_else(ca.logic_and(into, atL), c + 2 * s * L, c)
        # the compensation's jump (the observer's velocity follows the ball's), first as if no
        # impact became resting contact: the post-impact force decides which do
        jump = None if comp_kind == "none" else compensation_jump_function(n, comp_kind)
        vh_tent, comp_tent = (vh, None) if jump is None else jump(vh, x[X["comp"]], e0, into, ca.SX.zeros(n))
        x_tent = ca.vertcat(ca.if_else(at0, 0, ca.if_else(atL, L, q)), ca.if_else(into, -e * dq, dq),
                            qh, vh_tent, c_new, s_new, k, b0, bL, *([] if jump is None else [comp_tent]))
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
        # the impact law (one Function with the plant FMU's, billiard_unfolding.impact) on the
        # speed into the edge at the crossing, -(vn - an lag), and the post-impact force into it
        law = impact_function()
        vb = law(-(vn - an * lag), -an_post, e, self.rest_velocity, self.rest_time)[0]
        d_post = vb * lag + an_post * lag**2 / 2
        vn_post = vb + an_post * lag
        q_new = ca.if_else(into, ca.if_else(atL, L - d_post, d_post), ca.if_else(at0, 0, ca.if_else(atL, L, q)))
        dq_imp = ca.if_else(into, sgn * vn_post, dq)
        pushes = ca.logic_or(ca.logic_and(at0, u_post < 0), ca.logic_and(atL, u_post > 0))
        # resting contact: the law's rule on the rebound speed (from the crossing, not from the
        # state at the event), or a graze (dq = 0) pushed onto the edge
        settles = law(ca.fabs(vn - an * lag), -an_post, e, self.rest_velocity, self.rest_time)[1]
        slow = ca.logic_or(ca.logic_and(into, settles), ca.logic_and(dq == 0, pushes))
        rest = ca.logic_and(ca.logic_or(at0, atL), slow)
        k_rest = ca.if_else(rest, ca.if_else(at0, -1, 1), k)
        dq_new = ca.if_else(rest, 0, dq_imp)
        q_new = ca.if_else(rest, ca.if_else(at0, 0, L), q_new)
        # a contact ends when the force turns away, or when its release indicator fired: CasADi
        # locates the crossing up to ~1e-6 s early, where k u is still (barely) > 0, and does
        # not report the same crossing again after the transition
        fired_release = ca.vertcat(*[index == 2 * n + j for j in range(n)])
        release = ca.logic_and(k != 0, ca.logic_or(k * u <= 0, fired_release))
        k_new = ca.if_else(release, 0, k_rest)
        b0_new = ca.fmin(q_new, 0) - EDGE_EPS * L
        bL_new = ca.fmax(q_new, L) + EDGE_EPS * L
        post = ca.vertcat(q_new, dq_new, qh, vh, c_new, s_new, k_new, b0_new, bL_new)
        if jump is not None:
            vh_post, comp_post = jump(vh, x[X["comp"]], e0, into, ca.logic_and(into, rest))
            post = ca.vertcat(q_new, dq_new, qh, vh_post, c_new, s_new, k_new, b0_new, bL_new, comp_post)
            self.estimate_fn = ca.Function("estimate", [x, p], [restitution_estimate_function(n, comp_kind)(
                x[X["comp"]], e0)], ["x", "p"], ["e_hat"])
        self.transition = ca.Function(
            "transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post}, ca.event_in(), ca.event_out()
        )

    # the driver's interface (:class:`~billiard_unfolding.hybrid.driver.EventModel`)
    def first_miss(self, xs: np.ndarray, slack: bool = True) -> tuple[int, int] | None:
        """First row of the states ``xs`` past an armed edge threshold, and that edge's indicator."""
        return _first_miss(xs, slack, self.state)

    def rest_near_edges(self, x: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """``x`` at rest on each free axis near an edge it is pushed into (the tail of a Zeno sequence)."""
        return _rest_near_edges(self, x, p)

    def cause(self, x: np.ndarray, p: np.ndarray) -> str | None:
        """Why an integration from ``x`` cannot go on: non-finite values, a far observer, too fast impacts."""
        return _diagnose(self, x, p)


@lru_cache(maxsize=16)
def _model(force, reference, rest_velocity: float, rest_time: float, n: int = 2,
           compensation: str = "none") -> HybridModel:
    return HybridModel(force, reference, rest_velocity, rest_time, n, compensation)


def _first_miss(x: np.ndarray, slack: bool = True, X: Layout = STATE) -> tuple[int, int] | None:
    """First row of ``x`` (states) past an armed edge threshold, and that edge's indicator.

    An indicator that is negative at an output time is a crossing CasADi did not report
    (with ``slack``, only beyond ``EDGE_EPS |bL|`` past the threshold: CasADi's own location
    may leave the ball that far past it; without, where the indicator itself is negative).
    """
    q, k, b0, bL = x[:, X["q"]], x[:, X["k"]], x[:, X["b0"]], x[:, X["bL"]]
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
    X = model.state
    u = np.array(model.force_fn(0.0, x, p)).ravel()
    L = np.asarray(p[model.params["lengths"]], dtype=float)
    changed = False
    for j in range(model.n):
        q, k = x[X["q"]][j], x[X["k"]][j]
        if k != 0:
            continue
        for side, pushes in ((0, u[j] < 0), (1, u[j] > 0)):
            if pushes and abs(q - side * L[j]) <= reach * L[j]:
                x[X["q"].start + j] = side * L[j]
                x[X["dq"].start + j] = 0.0
                x[X["k"].start + j] = 1.0 if side else -1.0
                x[X["b0"].start + j] = -EDGE_EPS * L[j]
                x[X["bL"].start + j] = (1 + EDGE_EPS) * L[j]
                changed = True
    return x if changed else None

def _diagnose(model, x0, p) -> str | None:
    """The likely cause of an integration failure from the state ``x0`` (None if none is seen)."""
    x0 = np.asarray(x0, dtype=float)
    if (bad := not_finite(model, x0, p)) is not None:
        return bad
    u = np.array(model.force_fn(0.0, x0, p)).ravel()
    X = model.state
    L = np.asarray(p[model.params["lengths"]], dtype=float)
    qh = x0[X["qh"]]
    q_inf = x0[X["c"]] + x0[X["s"]] * x0[X["q"]]
    gap = np.abs(q_inf - qh)
    if np.max(gap / L) > 1e3:
        return (f"the observer state qhat = {qh.tolist()} is {gap.max():.3g} away from the ball "
                f"at q_inf = {q_inf.tolist()} (copy index about {np.round(q_inf / L).astype(int).tolist()}): "
                "the transient drives impacts faster than they can be located; start the ball in a "
                "copy near the observer and the reference (copy0, observer state)")
    # the time between impacts under this force from rest: sqrt(2 L / |u|)
    fast = np.sqrt(2 * L / np.maximum(np.abs(u), 1e-300))
    speed = np.abs(x0[X["dq"]])
    flight = np.minimum(fast, np.where(speed > 0, L / np.maximum(speed, 1e-300), np.inf))
    if np.min(flight) < 1e-4:
        return (f"the force |u| = {np.abs(u).max():.3g} and speed {speed.max():.3g} give an impact every "
                f"{np.min(flight):.2g} s (the ball is at q_inf = {q_inf.tolist()}, far from the reference "
                "or with too large gains or initial velocity); reduce the initial distance to the "
                "reference (copy0, q0, observer state) or the gains")
    return None


def _cause(model, x0, p, seg) -> str:
    """What a failed integration from ``x0`` at ``seg[0]`` reports: the diagnosis, or the driver's advice."""
    return _diagnose(model, x0, p) or _NO_CAUSE


def _impacts_from_log(table: Table, log) -> tuple[Impact, ...]:
    """The impacts of an event log of the contact model (an :class:`EventLog` or a list of
    ``(t, pre, post)``), sorted by time, built from its arrays in one pass.

    An axis whose copy sign flips, or that enters resting contact, had an impact on the face its
    ball is nearest after the event, at the event's time moved back to where the motion crossed
    the face (first order: the event is located just past the ``EDGE_EPS`` offset).  Within one
    event (a corner) the axes are in order.
    """
    n = table.dim
    ev = EventLog.of(log, state_layout(n).size)
    if len(ev) == 0:
        return ()
    X = state_layout(n)  # (the blocks read here come first in every layout of n axes)
    pre, post = ev.pre, ev.post
    sl_s, sl_k = X["s"], X["k"]
    # an impact on axis j: the copy flips there, or the ball comes to rest there
    hit = pre[:, sl_s] != post[:, sl_s]
    k_post = post[:, sl_k]
    if k_post.any():
        hit |= (pre[:, sl_k] == 0) & (k_post != 0)
    rows, axes = hit.nonzero()  # events in order, axes in order within an event
    if not rows.size:
        return ()
    L = np.asarray(table.lengths, dtype=float)[axes]
    q_col, v_col = X["q"].start + axes, X["dq"].start + axes
    q_pre, speed = pre[rows, q_col], np.abs(pre[rows, v_col])
    side = post[rows, q_col] >= 0.5 * L
    overshoot = np.where(side, q_pre - L, -q_pre)
    tt = ev.t[rows]
    moving = speed != 0
    back = np.divide(overshoot, speed, out=np.zeros_like(speed), where=moving)
    t_hit = np.where(moving, np.maximum(0.0, tt - back), tt)
    if (t_hit[1:] < t_hit[:-1]).any():  # (moved back, a record may precede the previous event's)
        order = t_hit.argsort(kind="stable")
        rows, axes, side, t_hit = rows[order], axes[order], side[order], t_hit[order]
    edges = np.asarray(table.edge_names)[2 * axes + side]
    return impact_tuple(t_hit, edges, pre[rows, X["dq"]], post[rows, X["dq"]])


def _arm(table: Table) -> dict[str, np.ndarray]:
    """Initial edge thresholds, the state blocks ``b0, bL``."""
    return {"b0": -EDGE_EPS * table.lengths, "bL": (1 + EDGE_EPS) * table.lengths}


def _state(table: Table, q0, dq0, qh0=0.0, vh0=0.0, copy=None, compensation: str = "none",
           guess: float = 1.0) -> np.ndarray:
    """The initial state: the ball at ``q0, dq0`` in the copy ``copy`` (default P), free, thresholds armed,
    the compensation's state (if any) at 0."""
    n = table.dim
    c, s = table.copy_transform(table.identity_label if copy is None else copy)
    X = state_layout(n, compensation)
    x = np.empty(X.size)
    for name, v in (("q", q0), ("dq", dq0), ("qh", qh0), ("vh", vh0), ("c", c), ("s", s)):
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.size not in (1, n):
            raise ValueError(f"block {name!r} has {n} entries, got {v.size}")
        x[X[name]] = v
    x[X["k"]] = 0.0
    arm = _arm(table)
    x[X["b0"]], x[X["bL"]] = arm["b0"], arm["bL"]
    if compensation != "none":
        x[X["comp"]] = compensation_initial_state(n, compensation, guess)
    return x


def _plant_params(table: Table, e: float) -> np.ndarray:
    """Parameters of the plant alone (the gains and reference unused, no held force yet)."""
    return params_layout(table.dim).pack(lengths=table.lengths, restitution=e, gains=1.0, y0=0.0, v=0.0, t0=0.0,
                                         u=0.0)


def _params(scenario: Scenario) -> np.ndarray:
    ref = scenario.reference
    n = scenario.dim
    y0, v = (ref.start, ref.velocity) if isinstance(ref, FreeBallReference) else (np.zeros(n), np.zeros(n))
    P = params_layout(n, scenario.compensation)
    p = np.empty(P.size)  # (the blocks set one by one: a Scenario holds them checked, of their sizes)
    p[P["lengths"]] = scenario.table.lengths
    p[P["restitution"]] = scenario.restitution
    p[P["gains"]] = scenario.gains.vector()
    p[P["y0"]], p[P["v"]] = y0, v
    p[P["t0"]] = p[P["u"]] = 0.0
    if "guess" in P:
        p[P["guess"]] = scenario.restitution_guess
    return p


def simulate_hybrid(scenario: Scenario, *, tol: float | None = None, h_max: float = 0.1,
                    rest_velocity: float = 1e-6, rest_time: float = 5e-2,
                    max_events: int = MAX_EVENTS, engine: str = "auto") -> SimulationResult:
    """Simulate the closed loop in the table: the CasADi model with its impacts as events.

    Parameters
    ----------
    scenario : Scenario
    tol : absolute and relative tolerance of the integrator; default :data:`~.driver.TOL`
        of the engine that runs (1e-13 in the compiled loop, 1e-14 with CVODES).
    h_max : the event indicators are checked at least every ``h_max`` seconds.
    rest_velocity, rest_time : when an impact turns into resting contact (see :class:`HybridModel`).
    max_events : the run stops with ``RuntimeError`` after this many impacts (a diverging or
        chattering loop), instead of following it for ever.
    engine : ``"auto"`` (default: the compiled event loop where a C compiler is found, else
        CVODES), ``"compiled"`` or ``"cvodes"`` (:func:`~.driver.integrate`);
        ``info["engine"]`` of the result says which one ran.

    Examples
    --------
    >>> from billiard_unfolding import paper_example
    >>> r = simulate_hybrid(paper_example(horizon=20.0, points=201))
    >>> r.impacts[0].edge, round(r.impacts[0].time, 6), bool(r.tracking_error[-1] < 1e-2)
    ('B', 1.817177, True)
    """
    if tol is not None:
        positive("tol", tol)
    positive("h_max", h_max)
    engine_name(engine)
    check_memory(f"points = {scenario.points}", scenario.points, "hybrid point", "use fewer output points")
    if scenario.horizon / h_max <= MAX_INTERVALS:  # else the integrator's step count refuses the horizon first
        check_fold_range(scenario)
    ref = scenario.reference
    key = None if isinstance(ref, FreeBallReference) else ref
    if key is not None:
        _check_reference(ref, scenario.t)
    table = scenario.table
    if not isinstance(table, Box):
        raise ValueError(f"the contact model is the boxes' (faces along the axes); {table!r} runs the reflection "
                         "model: use billiard_unfolding.simulate")
    model = _model("controller", key, float(rest_velocity), float(rest_time), table.dim, scenario.compensation)
    x0 = _state(table, scenario.q0, scenario.dq0, scenario.qhat0, scenario.vhat0, scenario.copy0,
                scenario.compensation, scenario.restitution_guess)
    p = _params(scenario)
    t = scenario.t
    check_force(model, x0, p, t, "the controller's force (from the reference)", engine)
    if isinstance(max_events, bool) or not float(max_events).is_integer() or max_events < 1:
        raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
    info: dict = {}
    xs, log = integrate(model, x0, p, t, tol, h_max, int(max_events), engine, info)
    return _result(table, model, ref, t, xs, p, log, "hybrid", info)


def _check_reference(ref: Reference, t: np.ndarray) -> None:
    """Raise ``ValueError`` if the reference or its derivatives are not finite on ``t``."""
    for name, fn in (("y_inf", ref.y_inf), ("dy_inf", ref.dy_inf), ("ddy_inf", ref.ddy_inf)):
        v = np.asarray(fn(t), dtype=float)
        bad = np.nonzero(~np.all(np.isfinite(v.reshape(len(t), -1)), axis=1))[0]
        if bad.size:
            raise ValueError(f"the reference's {name} is not finite at t = {t[int(bad[0])]:.6g}")


def _result(table, model, ref, t, xs, p, log, method, run: dict | None = None, u=None,
            impacts=None) -> SimulationResult:
    """The result of a run from its states ``xs`` on ``t`` and its event log; ``run`` is what the
    integrator recorded (its engine); ``u``, ``impacts``: the force on the grid and the impacts
    when the caller has them, else found here.

    Every array is computed here or a view of ``xs`` (the integrator's fresh states, or their
    column-major copy), so the result holds them as they are (``owned``), frozen, without
    copying; the grid is copied only if it is writeable (a caller's array)."""
    X, n = model.state, model.n
    # column-major (each entry contiguous over the grid): the operations below on columns of xs
    # then run along the grid, a few times faster than across its rows of n entries
    xs = np.asfortranarray(xs, dtype=float)
    q_raw, dq = xs[:, X["q"]], xs[:, X["dq"]]
    c, s = xs[:, X["c"]], xs[:, X["s"]]
    q_inf = c + s * q_raw
    run = run or {}
    t = np.asarray(t, dtype=float)
    if u is None:
        u = forces(model, t, xs, p, run.get("engine", "cvodes"))
    if ref is not None:
        y_inf, dy_inf = ref.y_inf(t), ref.dy_inf(t)
        if not isinstance(ref, FreeBallReference):  # (a free ball's are fresh; another's may be its own arrays)
            y_inf, dy_inf = np.array(y_inf, dtype=float), np.array(dy_inf, dtype=float)
        y = table.fold(y_inf)
    else:
        y_inf, dy_inf = np.full((len(t), n), np.nan), np.full((len(t), n), np.nan)
        y = y_inf
    return SimulationResult(
        t=t.copy() if t.flags.writeable else t,
        q=table.fold(q_inf),
        dq=dq,
        q_inf=q_inf,
        dq_inf=s * dq,
        y=y,
        y_inf=y_inf,
        dy_inf=dy_inf,
        u=np.asarray(u, dtype=float),
        qhat=xs[:, X["qh"]],
        vhat=xs[:, X["vh"]],
        impacts=_impacts_from_log(table, log) if impacts is None else impacts,
        contact=xs[:, X["k"]].astype(int),
        method=method,
        info={**_info(model, table, t, xs, p, log, q_raw), **run},
        table=table,
        owned=True,
    )


def _info(model, table, t, xs, p, log, q_raw) -> dict:
    L = np.asarray(table.lengths, dtype=float)
    outside = max(float(-q_raw.min()), float((q_raw - L).max()), 0.0) if len(q_raw) else 0.0
    info = {"events": len(log), "q_raw": q_raw, "restitution": float(p[model.params["restitution"]][0]),
            "max_outside": outside}
    if getattr(model, "compensation", "none") != "none":
        info["compensation"] = model.compensation
        e_hat = model.estimate_fn.map(len(t))(xs.T, np.tile(p[:, None], len(t)))
        info["restitution_estimate"] = np.array(e_hat).ravel()
    return info


def simulate_plant(table: Table, q0, dq0, t, force: Callable | None = None, restitution: float = 1.0,
                   *, tol: float | None = None, h_max: float = 0.1, rest_velocity: float = 1e-6,
                   rest_time: float = 5e-2, engine: str = "auto") -> SimulationResult:
    """The plant (1) alone under an open-loop force ``force(t)`` in P (default: none).

    The reference and observer columns of the result are NaN / zero; ``tol``, ``h_max``,
    ``engine`` as in :func:`simulate_hybrid`.

    Examples
    --------
    >>> r = simulate_plant(Table(3, 1), [1, 0.5], [1, 0], [0, 1, 2, 3])
    >>> [round(i.time, 9) for i in r.impacts], np.round(r.q[-1], 9).tolist()
    ([2.0], [2.0, 0.5])
    """
    from .._validate import finite_vector
    from .._validate import restitution as check_e

    e = check_e(restitution)
    n = table.dim
    q0 = table.check_in_table("initial ball position q0", finite_vector("q0", q0, n))
    dq0 = finite_vector("initial ball velocity dq0", dq0, n)
    t = time_grid("t (time grid)", t)
    if tol is not None:
        positive("tol", tol)
    positive("h_max", h_max)
    engine_name(engine)
    f = force if force is not None else (lambda tt: [0.0] * n)
    model = HybridModel(f, None, rest_velocity, rest_time, n)
    p = _plant_params(table, e)
    x0 = _state(table, q0, dq0)
    check_force(model, x0, p, t, "force(t)", engine)
    info: dict = {}
    xs, log = integrate(model, x0, p, t, tol, h_max, engine=engine, info=info)
    return _result(table, model, None, t, xs, p, log, "plant", info)


class HeldForcePlant:
    """The hybrid model's plant stepped under a force held over each step (co-simulation).

    One CasADi integrator with events (force ``"input"``) serves every step; impacts are
    located by CVODES inside the step as by :func:`simulate_hybrid`'s CVODES engine.

    Parameters
    ----------
    table : a box (the rectangle :class:`~billiard_unfolding.Table` or any :class:`~billiard_unfolding.Box`).
    q0, dq0 : initial state in P.  restitution : e in (0, 1].
    copy : initial copy index of the unfolding bookkeeping (``q_inf = c + s q``; default P).

    Examples
    --------
    >>> pl = HeldForcePlant(Table(3, 1), [1.0, 0.5], [1.0, 0.0])
    >>> for k in range(30):
    ...     pl.step(0.1 * k, 0.1, [0.0, 0.0])
    >>> [(round(i.time, 9), i.edge) for i in pl.impacts], np.round(pl.q, 9).tolist()
    ([(2.0, 'R')], [2.0, 0.5])
    """

    def __init__(self, table: Table, q0, dq0, restitution: float = 1.0, copy=None, *,
                 tol: float = 1e-12, rest_velocity: float = 1e-6, rest_time: float = 5e-2):
        from .._validate import finite_vector
        from .._validate import restitution as check_e

        self.table = table
        e = check_e(restitution)
        n = table.dim
        q0 = table.check_in_table("initial ball position q0", finite_vector("q0", q0, n))
        dq0 = finite_vector("initial ball velocity dq0", dq0, n)
        self.tol = positive("tol", tol)
        self._model = _model("input", None, float(rest_velocity), float(rest_time), n)
        self._X, self._P = self._model.state, self._model.params
        self.x = _state(table, q0, dq0, copy=copy)
        self.p = _plant_params(table, e)
        self._log: list = []

    @property
    def q_inf(self) -> np.ndarray:
        """The ball in P_inf (the plant's own unfolding)."""
        return self.x[self._X["c"]] + self.x[self._X["s"]] * self.x[self._X["q"]]

    @property
    def q(self) -> np.ndarray:
        """The ball in P (``fold(q_inf)``)."""
        return self.table.fold(self.q_inf)

    @property
    def dq(self) -> np.ndarray:
        return self.x[self._X["dq"]].copy()

    @property
    def k(self) -> list[int]:
        """Resting-contact flags per axis (0, -1, +1)."""
        return [int(v) for v in self.x[self._X["k"]]]

    @property
    def impacts(self) -> tuple[Impact, ...]:
        return _impacts_from_log(self.table, self._log)

    def step(self, t: float, h: float, u) -> None:
        """Advance from ``t`` to ``t + h`` under the force ``u`` (in P) held constant."""
        u = finite_vector_of("force u", u, self._model.n)
        t = finite_number("step start t", t)
        if t < 0:
            raise ValueError(f"step start t must be >= 0, got {t}")
        h = positive("step h", h)
        if not t + h > t:
            raise ValueError(f"step h = {h:g} is below the time resolution at t = {t:g}")
        self.p[self._P["u"]] = u
        # the transition releases a resting contact when the force turns away (k u <= 0) inside
        # an integration; a held force turns at a step's start, where no event fires: release there
        k = self.x[self._X["k"]]
        self.x[self._X["k"]] = np.where(k * u > 0, k, 0.0)
        seg = np.array([t, t + h])
        xf, events = advance(self._model, self.x, self.p, seg, self.tol)
        self.x = xf[-1]
        self._log.extend(events)
