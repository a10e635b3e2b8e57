"""The hybrid event driver apart from its models: named layouts, a model of its own written
here (a free ball between two walls, whose impacts are known in closed form), and the
fallbacks the driver gives every model (a start at rest just off an edge the ball is pulled
into, where CasADi 3.8's event location fails, on a box run by the reflection model)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from billiard_unfolding.hybrid import EventModel, Layout
from billiard_unfolding.hybrid.driver import integrate


def test_layout_names_the_blocks_in_order():
    P = Layout(("lengths", 2), ("restitution", 1), ("gains", 8), ("t0", 1))
    assert P.size == 12 and P.names == ("lengths", "restitution", "gains", "t0")
    assert (P["lengths"], P["restitution"], P["gains"], P["t0"]) == (slice(0, 2), slice(2, 3), slice(3, 11),
                                                                      slice(11, 12))
    v = P.pack(lengths=[3.0, 1.0], restitution=0.5, gains=np.arange(8), t0=7.0)
    assert v.tolist() == [3.0, 1.0, 0.5, 0, 1, 2, 3, 4, 5, 6, 7, 7.0]
    assert v[P["gains"]].tolist() == list(range(8)) and "gains" in P and "u" not in P
    x = ca.SX.sym("x", P.size)
    assert str(x[P["restitution"]]) == "x_2"  # the same slices index CasADi expressions


@pytest.mark.parametrize(("call", "words"), [
    (lambda: Layout(("q", 2), ("q", 1)), ["'q'", "twice"]),
    (lambda: Layout(("q", 0)), ["'q'", "integer >= 1", "0"]),
    (lambda: Layout(("q", 2.0)), ["'q'", "integer >= 1"]),
    (lambda: Layout(("q", 2))["dq"], ["'dq'", "q"]),
    (lambda: Layout(("q", 2), ("k", 1)).pack(q=[1, 2]), ["missing ['k']"]),
    (lambda: Layout(("q", 2)).pack(q=[1, 2], u=0), ["unknown ['u']"]),
    (lambda: Layout(("q", 2)).pack(q=[1, 2, 3]), ["'q'", "2 entries", "got 3"]),
])
def test_layout_refuses_bad_blocks_by_name(call, words):
    with pytest.raises((ValueError, KeyError)) as info:
        call()
    assert all(w in str(info.value) for w in words), str(info.value)


class _Corridor:
    """A free ball in [0, 1] (one axis) with elastic walls: a minimal :class:`EventModel`."""

    name = "corridor"
    state = Layout(("q", 1), ("dq", 1))
    params = Layout(("t0", 1))

    def __init__(self):
        tau, x, p = ca.SX.sym("t"), ca.SX.sym("x", 2), ca.SX.sym("p", 1)
        q, dq = x[0], x[1]
        eps = 1e-9  # the indicators trigger just past the walls
        self.dae = {"t": tau, "x": x, "p": p, "ode": ca.vertcat(dq, 0), "zero": ca.vertcat(q + eps, 1 + eps - q)}
        index = ca.SX.sym("index")
        # mirror about the wall the ball is past (exact for free motion wherever it is applied)
        q_new = ca.if_else(q < 0, -q, ca.if_else(q > 1, 2 - q, q))
        post = ca.vertcat(q_new, ca.if_else(ca.logic_or(q < 0, q > 1), -dq, dq))
        self.transition = ca.Function("transition", {"index": index, "t": tau, "x": x, "p": p, "post_x": post},
                                      ca.event_in(), ca.event_out())
        self.force_fn = ca.Function("force", [tau, x, p], [ca.SX(0) + 0 * tau], ["t", "x", "p"], ["u"])

    def first_miss(self, xs, slack=True):
        tol = 2e-9 if slack else 1e-9
        past = np.column_stack([xs[:, 0] < -tol, xs[:, 0] > 1 + tol])
        rows = np.nonzero(past.any(axis=1))[0]
        return None if rows.size == 0 else (int(rows[0]), int(np.argmax(past[rows[0]])))

    def rest_near_edges(self, x, p):
        return None

    def cause(self, x, p):
        return None


def test_the_driver_runs_any_model_of_its_interface():
    model: EventModel = _Corridor()
    q0, v = 0.3, 0.73  # no wall reached exactly on an output time (where the velocity has two values)
    t = np.linspace(0.0, 20.0, 201)  # 2.5 chunks of 250 internal intervals of 0.04 s
    xs, log = integrate(model, [q0, v], np.zeros(1), t, 1e-12, 0.04)
    # closed form: the unfolded motion q0 + v t folded into [0, 1] (a triangle wave)
    s = np.mod(q0 + v * t, 2.0)
    assert np.abs(xs[:, 0] - np.where(s <= 1.0, s, 2.0 - s)).max() < 1e-9
    assert np.allclose(xs[:, 1], np.where(s <= 1.0, v, -v), rtol=0, atol=1e-12)
    hits = (np.arange(1, 16) - q0) / v  # q0 + v t = 1, 2, ... (the walls 1, 0, 1, ...)
    assert len(log) == int(np.sum(hits <= t[-1])) == 14
    # each event fires 1e-9 past its wall, 1e-9 / v = 1.4e-9 s after the hit
    assert np.allclose([e[0] for e in log], hits[:14], rtol=0, atol=1e-8)


@pytest.mark.parametrize(("kwargs", "words"), [
    ({"x0": [0.3]}, ["x0 (initial state)", "2 entries", "q=1, dq=1", "got 1"]),
    ({"p": [0.0, 0.0]}, ["p (parameters)", "1 entries", "got 2"]),
    ({"t": [0.0, 1.0, 1.0]}, ["t (time grid)", "strictly increasing"]),
    ({"tol": 0.0}, ["tol", "> 0"]),
    ({"h_max": -1.0}, ["h_max", "> 0"]),
    ({"max_events": 0}, ["max_events", "integer >= 1"]),
    ({"max_events": 2.5}, ["max_events", "integer >= 1"]),
])
def test_integrate_refuses_bad_input_by_name(kwargs, words):
    args = {"x0": [0.3, 0.73], "p": [0.0], "t": [0.0, 1.0], "tol": 1e-12, "h_max": 0.1, "max_events": 10} | kwargs
    with pytest.raises(ValueError) as info:
        integrate(_Corridor(), **args)
    assert all(w in str(info.value) for w in words), str(info.value)


@pytest.mark.parametrize(("bound", "when"), [(5, "7.80822"), (12, "17.3973"), (13, "18.7671")])
def test_integrate_stops_at_the_first_event_beyond_max_events(bound, when):
    # 14 impacts in 20 s, the k-th at (k - 0.3) / 0.73 s (see above), in three chunks of 250
    # internal intervals: a bound of n stops the run at the impact n + 1, in any chunk
    t = np.linspace(0.0, 20.0, 201)
    _, log = integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-12, 0.04, max_events=14)
    assert len(log) == 14
    with pytest.raises(RuntimeError, match=rf"more than max_events = {bound} impacts by t = {when} "
                                           r"\(ball speed 0\.73 there\)"):
        integrate(_Corridor(), [0.3, 0.73], [0.0], t, 1e-12, 0.04, max_events=bound)


@pytest.mark.parametrize("copy", [(0, 1), (0, -1)])
def test_reflection_model_starts_at_rest_just_off_an_edge_it_is_pulled_into(copy):
    # the ball at rest 2e-6 from x2 = 0 (seen from the copy of the word), pulled into it by the
    # controller: CasADi 3.8 projects the crossing past the real one and CVODES stops inside the
    # first output interval on every grid; the driver's scan finds the crossing (closed form:
    # the ball moves as Theorem 2 says in P_inf, impacts where it crosses the copies' edges)
    # (the copies across the edges x2 = L2 and x2 = 0 of the box 1 x 2, which is the rectangle)
    from billiard_unfolding import Box, FreeBallReference, Scenario, impacts_agree, simulate
    from billiard_unfolding.hybrid import simulate_reflection

    box = Box(1.0, 2.0)
    sc = Scenario(box, FreeBallReference(box, [0.0, 0.0], [0.0, 1.0]), q0=[0.5, 2e-6], dq0=[0.0, 0.0], copy0=copy,
                  horizon=1.0, points=11)
    hy, ex = simulate_reflection(sc), simulate(sc, method="exact")
    assert np.abs(hy.q_inf - ex.q_inf).max() < 1e-9
    assert len(ex.impacts) >= 1 and impacts_agree(hy.impacts, ex.impacts, atol=1e-5)


@pytest.mark.parametrize(("gap", "far"), [(999.0, False), (1001.0, True)])
def test_reflection_model_names_a_far_observer_beyond_1000_sizes(gap, far):
    # the observer's distance to the ball in P_inf against 1000 times the table's size (the
    # diameter of the box 1 x 2, sqrt 5); at rest with gains 1 the force is the observer's pull
    from billiard_unfolding import Box
    from billiard_unfolding.hybrid.reflection import ReflectionModel, _x0

    box = Box(1.0, 2.0)
    model = ReflectionModel(box)
    x = _x0(model, np.array([0.5, 1.0]), np.zeros(2), np.array([0.5 + gap * np.sqrt(5.0), 1.0]), np.zeros(2),
            box.identity())
    p = model.params.pack(gains=1.0, y0=[0.5, 1.0], v=0.0, t0=0.0)
    cause = model.cause(x, p)
    assert (cause is not None and "the observer state" in cause) == far
    x[model.state["dq"]] = np.nan
    assert model.cause(x, p) == "the state is not finite (NaN or inf)"
