"""A second engine for the boxes' contact model: heyoka's Taylor integrator, built from its CasADi expressions.

The contact model (:class:`~billiard_unfolding.hybrid.contact.HybridModel`) is written once,
in CasADi.  This engine translates its SX graph into heyoka expressions instruction by
instruction (:func:`casadi_to_heyoka`), so the ODE and the event indicators heyoka compiles
are the model's own, and it applies the model's own ``transition`` Function (evaluated
through a CasADi buffer) at each event:

* the state entries whose derivative is not identically zero (the ball ``q, dq`` and the
  observer ``qh, vh``) are heyoka's state; the others (the copy ``c, s``, the contact flags
  ``k``, the thresholds ``b0, bL``) are constant between events and become heyoka runtime
  parameters, followed by the model's parameters ``p``;
* the contact flags ``k`` enter as numbers, one compiled integrator per contact mode (built
  on first use and cached): CasADi's conditionals on them fold away while translating, so a
  free ball's integrator holds neither the clipping of the force nor the release
  indicators.  The conditionals that remain (on the force, in a resting mode) are heyoka
  ``select`` expressions;
* each ``zero`` output that is not constant is a terminal event in the negative direction
  (the model's events trigger when an indicator becomes negative).  Its callback assembles
  the model's state ``x`` from heyoka's state and parameters, applies ``transition`` for the
  indicator that fired (the transition handles a corner itself) and writes the new state
  back; heyoka goes on in the same call or, if the contact mode changed, stops there and the
  run goes on with that mode's integrator;
* heyoka finds an event as a root of the indicator's Taylor polynomial in each step, so the
  retries, scans and refinements that the CVODES driver (:mod:`~billiard_unfolding.hybrid.driver`)
  needs to locate CasADi 3.8's events are not needed: the event time is exact to the
  integrator's tolerance (machine epsilon by default).

The hard cases are those of the model itself: restitution, corners (the transition treats
an edge within ``1e-9 L`` as hit too), grazing (an edge touched without crossing its
threshold, ``EDGE_EPS L`` past it, fires no event), resting contact and the end of a Zeno
sequence (the transition's ``rest_velocity`` and ``rest_time`` rules) and the release of a
contact (its indicator).  A model whose expressions use an operation heyoka has no
counterpart for (``floor``, ``fmod``, ...) is refused with the operation's name.  What a
Taylor integrator does not see: a force that jumps in time inside a step (a reference
written with ``if_else`` on ``t``) is taken from the branch at the step's start, and a
release indicator that jumps past zero (rather than crossing it) fires no event; the
controller's force with a smooth reference is smooth between events.

heyoka is an optional dependency (the ``peers`` extra: ``pip install 'billiard-unfolding[peers]'``).
"""

from __future__ import annotations

import contextlib
import gc
import operator
from functools import lru_cache

import casadi as ca
import numpy as np

from .._limits import check_memory
from .._validate import positive
from ..reference import FreeBallReference
from ..result import Impact, SimulationResult
from ..scenario import Scenario
from ..tables import Box
from .contact import _check_reference, _model, _params, _result, _state, state_layout
from .driver import MAX_EVENTS

__all__ = ["HeyokaEngine", "casadi_to_heyoka", "heyoka_available", "impacts_of_log", "simulate_heyoka"]


def heyoka_available() -> bool:
    """Whether heyoka can be imported (the ``peers`` extra)."""
    try:
        import heyoka  # noqa: F401
    except ImportError:
        return False
    return True


def _hy():
    try:
        import heyoka
    except ImportError:
        raise ImportError("method='heyoka' needs the heyoka package: pip install 'billiard-unfolding[peers]' "
                          "(or pip install 'heyoka>=7.13,<7.15')") from None
    return heyoka


def _ops(hy) -> dict:
    """CasADi operation code -> function of heyoka expressions (or floats) giving the result."""

    def select(c, a, b):
        return hy.select(c, a, b)

    def fmin(a, b):
        return select(hy.lt(a, b), a, b)

    def fmax(a, b):
        return select(hy.gt(a, b), a, b)

    def fabs(a):
        return select(hy.lt(a, 0.0), -a, a)

    def sign(a):
        return select(hy.gt(a, 0.0), 1.0, select(hy.lt(a, 0.0), -1.0, 0.0))

    return {
        ca.OP_ASSIGN: lambda a: a,
        ca.OP_ADD: operator.add,
        ca.OP_SUB: operator.sub,
        ca.OP_MUL: operator.mul,
        ca.OP_DIV: operator.truediv,
        ca.OP_NEG: operator.neg,
        ca.OP_TWICE: lambda a: 2.0 * a,
        ca.OP_SQ: lambda a: a * a,
        ca.OP_INV: lambda a: 1.0 / a,
        ca.OP_POW: operator.pow,
        ca.OP_CONSTPOW: operator.pow,
        ca.OP_SQRT: hy.sqrt,
        ca.OP_EXP: hy.exp,
        ca.OP_LOG: hy.log,
        ca.OP_SIN: hy.sin,
        ca.OP_COS: hy.cos,
        ca.OP_TAN: hy.tan,
        ca.OP_ASIN: hy.asin,
        ca.OP_ACOS: hy.acos,
        ca.OP_ATAN: hy.atan,
        ca.OP_ATAN2: hy.atan2,
        ca.OP_SINH: hy.sinh,
        ca.OP_COSH: hy.cosh,
        ca.OP_TANH: hy.tanh,
        ca.OP_ASINH: hy.asinh,
        ca.OP_ACOSH: hy.acosh,
        ca.OP_ATANH: hy.atanh,
        ca.OP_ERF: hy.erf,
        ca.OP_EQ: hy.eq,
        ca.OP_NE: hy.neq,
        ca.OP_LT: hy.lt,
        ca.OP_LE: hy.lte,
        ca.OP_NOT: lambda a: hy.eq(a, 0.0),
        ca.OP_AND: lambda a, b: hy.logical_and([a, b]),
        ca.OP_OR: lambda a, b: hy.logical_or([a, b]),
        ca.OP_IF_ELSE_ZERO: lambda c, a: select(c, a, 0.0),
        ca.OP_FMIN: fmin,
        ca.OP_FMAX: fmax,
        ca.OP_FABS: fabs,
        ca.OP_SIGN: sign,
    }


#: the same operations on two numbers (constants are folded while translating, as CasADi does)
_NUMERIC = {
    ca.OP_ASSIGN: lambda a: a,
    ca.OP_ADD: operator.add,
    ca.OP_SUB: operator.sub,
    ca.OP_MUL: operator.mul,
    ca.OP_DIV: lambda a, b: float(np.divide(np.float64(a), b)),  # IEEE: x / 0 is +-inf or nan, as in CasADi
    ca.OP_NEG: operator.neg,
    ca.OP_TWICE: lambda a: 2.0 * a,
    ca.OP_SQ: lambda a: a * a,
    ca.OP_INV: lambda a: float(np.divide(1.0, np.float64(a))),
    ca.OP_EQ: lambda a, b: float(a == b),
    ca.OP_NE: lambda a, b: float(a != b),
    ca.OP_LT: lambda a, b: float(a < b),
    ca.OP_LE: lambda a, b: float(a <= b),
    ca.OP_NOT: lambda a: float(a == 0),
    ca.OP_AND: lambda a, b: float(a != 0 and b != 0),
    ca.OP_OR: lambda a, b: float(a != 0 or b != 0),
    ca.OP_IF_ELSE_ZERO: lambda c, a: a if c != 0 else 0.0,
    ca.OP_FMIN: min,
    ca.OP_FMAX: max,
    ca.OP_FABS: abs,
    ca.OP_SIGN: lambda a: float(np.sign(a)),
}


def _op_name(code: int) -> str:
    names = [n for n in dir(ca) if n.startswith("OP_") and getattr(ca, n) == code]
    return names[0] if names else f"operation {code}"


def casadi_to_heyoka(f: ca.Function, inputs: list) -> list[list]:
    """The outputs of the SX Function ``f`` as heyoka expressions, from its instructions.

    Parameters
    ----------
    f : an SX Function whose inputs are dense (column vectors or scalars).
    inputs : one sequence per input of ``f``: the heyoka expression (or number) of each of
        its entries.

    Returns
    -------
    One list per output of ``f``, one entry per element (column-major); a structural zero,
    and any entry whose value folds to a constant, is a Python float.

    Raises
    ------
    ValueError
        If ``f`` is not an SX Function, an input is sparse or of the wrong size, or ``f``
        uses an operation heyoka has no counterpart for (named in the message).

    Examples
    --------
    >>> import heyoka as hy
    >>> x = ca.SX.sym("x", 2)
    >>> f = ca.Function("f", [x], [ca.vertcat(ca.fmax(x[0], 0) * x[1], 0)])
    >>> a, b = hy.make_vars("a", "b")
    >>> out = casadi_to_heyoka(f, [[a, b]])[0]
    >>> str(out[0]).startswith("(select("), out[1]
    (True, 0.0)
    """
    hy = _hy()
    if not isinstance(f, ca.Function) or not f.is_a("SXFunction"):
        raise ValueError(f"f must be a CasADi SX Function, got {f!r}")
    if len(inputs) != f.n_in():
        raise ValueError(f"inputs must have one entry per input of {f.name()} ({f.n_in()}), got {len(inputs)}")
    for i, given in enumerate(inputs):
        sp = f.sparsity_in(i)
        if not sp.is_dense():
            raise ValueError(f"input {f.name_in(i)!r} of {f.name()} must be dense")
        if len(given) != sp.numel():
            raise ValueError(f"input {f.name_in(i)!r} of {f.name()} has {sp.numel()} entries, got {len(given)}")
    ops = _ops(hy)
    outs = [[0.0] * f.sparsity_out(i).numel() for i in range(f.n_out())]
    rows = [_elements(f.sparsity_out(i)) for i in range(f.n_out())]
    w: list = [None] * f.sz_w()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins, out = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_CONST:
            w[out[0]] = float(f.instruction_constant(k))
        elif op == ca.OP_INPUT:
            v = inputs[ins[0]][ins[1]]
            w[out[0]] = float(v) if isinstance(v, (int, float, np.number)) else v
        elif op == ca.OP_OUTPUT:
            outs[out[0]][rows[out[0]][out[1]]] = w[ins[0]]
        else:
            args = [w[i] for i in ins]
            w[out[0]] = _apply(op, args, ops)
    return outs


def _elements(sp: ca.Sparsity) -> list[int]:
    """The element (column-major) of each nonzero of a sparsity pattern."""
    return [c * sp.size1() + r for r, c in zip(sp.row(), sp.get_col(), strict=True)]


def _apply(op: int, args: list, ops: dict):
    if all(isinstance(a, float) for a in args) and op in _NUMERIC:
        with np.errstate(divide="ignore", invalid="ignore"):
            return float(_NUMERIC[op](*args))
    if op == ca.OP_MUL and any(isinstance(a, float) and a == 0.0 for a in args):
        return 0.0  # CasADi's own SX simplification (0 * x is 0)
    if op == ca.OP_ADD and isinstance(args[0], float) and args[0] == 0.0:
        return args[1]
    if op in (ca.OP_ADD, ca.OP_SUB) and isinstance(args[1], float) and args[1] == 0.0:
        return args[0]
    if op == ca.OP_IF_ELSE_ZERO and isinstance(args[0], float):
        return args[1] if args[0] != 0 else 0.0
    fn = ops.get(op)
    if fn is None:
        raise ValueError(f"the model uses {_op_name(op)}, which has no heyoka counterpart here; "
                         "run it with method='hybrid'")
    hy = _hy()
    return fn(*[hy.expression(a) if isinstance(a, float) else a for a in args])


class HeyokaEngine:
    """A compiled heyoka integrator for one contact model (an event model of the driver's interface).

    Parameters
    ----------
    model : the :class:`~billiard_unfolding.hybrid.contact.HybridModel` (its ``dae`` with
        ``t, x, p, ode, zero`` and its ``transition``).
    tol : heyoka's tolerance (default: machine epsilon).

    Attributes
    ----------
    continuous, discrete : the indices of ``x`` integrated by heyoka and those held as runtime
        parameters (constant between events).
    """

    def __init__(self, model, tol: float | None = None):
        hy = _hy()
        self.model = model
        X = model.state
        dae = model.dae
        self._f = f = ca.Function("ode_zero", [dae["t"], dae["x"], dae["p"]], [dae["ode"], dae["zero"]])
        # first pass, with every entry of x a variable: those whose derivative folds to 0 are held
        probe = hy.make_vars(*[f"x{i}" for i in range(X.size)])
        ode0, _ = casadi_to_heyoka(f, [[hy.time], probe, [hy.par[i] for i in range(model.params.size)]])
        self.continuous = np.array([i for i in range(X.size) if not (isinstance(ode0[i], float) and ode0[i] == 0.0)])
        self.discrete = np.array([i for i in range(X.size) if i not in set(self.continuous.tolist())])
        if self.continuous.size == 0:
            raise ValueError("the model has no state with a non-zero derivative")
        self._nd = self.discrete.size
        self._cont, self._disc = _slice_of(self.continuous), _slice_of(self.discrete)
        self._modes = X["k"] if "k" in X else slice(0, 0)
        self.tol = float(np.finfo(float).eps) if tol is None else positive("tol", tol)
        self._integrators: dict[tuple, object] = {}
        # the transition through a CasADi buffer: one evaluation without argument conversion
        self._index, self._t = np.zeros(1), np.zeros(1)
        self._x, self._p, self._post = np.zeros(X.size), np.zeros(model.params.size), np.zeros(X.size)
        tr = model.transition
        self._tr = _Buffered(tr, {"index": self._index, "t": self._t, "x": self._x, "p": self._p},
                             {"post_x": self._post})
        self._tr_eval = self._tr._eval
        # the force on a grid (the result's u, the check of the reference), compiled from the model's force_fn
        tau = hy.make_vars("tau")
        xv = hy.make_vars(*[f"x{i}" for i in range(X.size)])
        (u,) = casadi_to_heyoka(model.force_fn, [[tau], xv, [hy.par[i] for i in range(model.params.size)]])
        self._force = hy.cfunc([hy.expression(v) if isinstance(v, float) else v for v in u], [tau, *xv])
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.limit = MAX_EVENTS
        self.overflow: tuple[float, np.ndarray] | None = None
        self._switch = False

    def integrator(self, mode: tuple[float, ...]):
        """The compiled integrator of one contact mode (the values of the state block ``k``), built on first use.

        The contact flags enter the expressions as numbers, so CasADi's conditionals on them
        fold away (a free ball's integrator has neither the force's clipping nor the release
        indicators); the copy, the thresholds and the model's parameters are runtime
        parameters.
        """
        ta = self._integrators.get(mode)
        if ta is not None:
            return ta
        hy = _hy()
        X, model = self.model.state, self.model
        names = {int(i): n for n in X for i in range(X[n].start, X[n].stop)}
        variables = hy.make_vars(*[f"{names[int(i)]}_{int(i) - X[names[int(i)]].start}" for i in self.continuous])
        variables = [variables] if len(self.continuous) == 1 else variables  # make_vars of one name: no list
        xs: list = [None] * X.size
        for v, i in zip(variables, self.continuous, strict=True):
            xs[int(i)] = v
        for j, i in enumerate(self.discrete):
            xs[int(i)] = hy.par[j]
        for j, i in enumerate(range(self._modes.start, self._modes.stop)):
            xs[i] = float(mode[j])
        params = [hy.par[self._nd + i] for i in range(model.params.size)]
        ode, zero = casadi_to_heyoka(self._f, [[hy.time], xs, params])
        events = [hy.t_event(z, callback=_Callback(self, i), direction=hy.event_direction.negative)
                  for i, z in enumerate(zero) if not isinstance(z, float)]  # a constant indicator never fires
        sys = [(v, hy.expression(ode[int(i)]) if isinstance(ode[int(i)], float) else ode[int(i)])
               for v, i in zip(variables, self.continuous, strict=True)]
        # heyoka holds the parameters up to the last one the expressions use (the model's
        # trailing ones, e.g. the held force of force="input", may be unused)
        ta = hy.taylor_adaptive(sys, np.zeros(len(variables)), t_events=events, tol=self.tol)
        self._integrators[mode] = ta
        return ta

    def force(self, t: np.ndarray, xs: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The model's force ``u`` at the times ``t`` (model time) and states ``xs`` (rows), shape (len(t), n)."""
        t = np.asarray(t, dtype=float)
        inputs = np.vstack([t[None, :], np.asarray(xs, dtype=float).T])
        pars = np.tile(np.asarray(p, dtype=float)[: self._force.nparams, None], (1, len(t)))
        return self._force(np.ascontiguousarray(inputs), pars=np.ascontiguousarray(pars)).T

    def _event(self, ta, index: int) -> bool:
        """An event of the indicator ``index``: the transition applied to heyoka's state and parameters.

        Returns False (heyoka stops) when the contact mode changes, for :meth:`integrate` to go on
        with that mode's integrator, or when the run has used up its events.  (The body runs
        once per impact: it keeps to a few NumPy operations on preallocated arrays.)"""
        state, pars = self._views  # heyoka's state and the held entries (NumPy views, no copy)
        x, log = self._x, self.log
        x[self._cont] = state
        x[self._disc] = pars
        pre = x.copy()
        time = ta.time
        if len(log) >= self.limit:
            self.overflow = (time, pre)
            return False
        self._index[0] = index
        self._t[0] = time  # the run's t0 is 0: heyoka's time is the model's
        self._tr_eval()
        # a corner needs no second transition: the transition treats every edge within 1e-9 L as
        # hit, and re-arms every axis's thresholds past the ball, so no indicator is negative after it
        post = self._post.copy()
        state[:] = post[self._cont]
        pars[:] = post[self._disc]
        log.append((time, pre, post))
        if post[self._modes].tolist() != self._mode:
            self._switch = True
            return False
        return True

    def _start(self, ta, time: float, x: np.ndarray) -> None:
        ta.time = time
        ta.state[:] = x[self._cont]
        held = np.concatenate([x[self._disc], self._p])
        ta.pars[:] = held[: len(ta.pars)]
        ta.reset_cooldowns()
        self._views = (ta.state, ta.pars[: self._nd])
        self._mode = x[self._modes].tolist()

    def integrate(self, x0: np.ndarray, p: np.ndarray, t: np.ndarray, max_events: int = MAX_EVENTS):
        """States on the grid ``t`` from ``x0`` at ``t[0]``, and the log of events ``(t, pre, post)``.

        The same contract as :func:`billiard_unfolding.hybrid.driver.integrate`; ``p``'s
        ``t0`` is set to 0 (heyoka's time is the model's time).  A change of contact mode
        stops heyoka at the event; the rest of the grid goes on with that mode's integrator.
        """
        hy = _hy()
        x = np.array(x0, dtype=float)
        p = np.array(p, dtype=float)
        p[self.model.params["t0"]] = 0.0
        self._p[:] = p
        t = np.asarray(t, dtype=float)
        self.log, self.limit, self.overflow = [], int(max_events), None
        parts, done, time = [], 0, float(t[0])
        while done < len(t):
            ta = self.integrator(tuple(x[self._modes]))
            self._start(ta, time, x)
            self._switch = False
            # the grid from the current time (after a switch: the event's time prepended)
            fresh = t[done] != time
            grid = np.concatenate([[time], t[done:]]) if fresh else t[done:]
            with _collector_paused():  # (the callbacks allocate the event log)
                res = ta.propagate_grid(grid)
            outcome, states = res[0], res[-1]
            states = states[1:] if fresh else states
            parts.append(states)
            done += len(states)
            if self._switch and self.overflow is None:
                x, time = self.log[-1][2].copy(), ta.time
                continue
            if self.overflow is not None:
                t_last, pre = self.overflow
                speed = float(np.max(np.abs(pre[self.model.state["dq"]])))
                raise RuntimeError(
                    f"more than max_events = {max_events} impacts by t = {t_last:.6g} (ball speed {speed:.3g} "
                    "there): the closed loop diverges or chatters (check the gains and the force); raise "
                    "max_events for a run that really has that many impacts")
            if outcome != hy.taylor_outcome.time_limit or done != len(t):
                cause = self.model.cause(x, p)
                raise RuntimeError(f"the heyoka integration stopped ({outcome}) at t = {ta.time:.6g}: "
                                   + (cause or "the state or the force is not finite there"))
        xs = np.empty((len(t), self.model.state.size))
        xs[:, self.continuous] = np.vstack(parts)
        # the held entries on the grid: those after the last event before each time (heyoka reports
        # a grid time that is an event's time with the state before the event: so are the held ones)
        times = np.array([e[0] for e in self.log])
        held = np.vstack([np.asarray(x0, dtype=float)[self.discrete]] + [e[2][self.discrete] for e in self.log])
        xs[:, self.discrete] = held[np.searchsorted(times, t, side="left")]
        return xs, self.log


def _slice_of(idx: np.ndarray):
    """``idx`` as a slice if it is a contiguous range (faster indexing), else the array."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class _Buffered:
    """A CasADi Function evaluated in place on fixed NumPy arrays (``Function.buffer``):
    ``inputs`` and ``outputs`` map names to the arrays; an input not given is empty."""

    def __init__(self, f: ca.Function, inputs: dict, outputs: dict):
        self._keep = (inputs, outputs)
        self._buf, self._eval = f.buffer()
        for name, arr in inputs.items():
            self._buf.set_arg(f.index_in(name), memoryview(arr))
        for name, arr in outputs.items():
            self._buf.set_res(f.index_out(name), memoryview(arr))

    def __call__(self) -> None:
        self._eval()


class _Callback:
    """The callback of one terminal event (heyoka deep-copies callbacks with the integrator:
    this one looks its engine up at call time through a plain reference)."""

    def __init__(self, engine: HeyokaEngine, index: int):
        self._event = engine._event  # (the bound method: one attribute lookup per event)
        self._index = index

    def __call__(self, ta, d_sgn) -> bool:
        return self._event(ta, self._index)

    def __deepcopy__(self, memo):
        return self


@lru_cache(maxsize=16)
def _engine(model, tol: float | None) -> HeyokaEngine:
    return HeyokaEngine(model, tol)


def simulate_heyoka(scenario: Scenario, *, tol: float | None = None, rest_velocity: float = 1e-6,
                    rest_time: float = 5e-2, max_events: int = MAX_EVENTS) -> SimulationResult:
    """Simulate the closed loop in a box with heyoka's Taylor integrator (the contact model's expressions).

    The model is :class:`~billiard_unfolding.hybrid.contact.HybridModel`, the one
    ``method="hybrid"`` integrates with CVODES; its ODE and indicators are translated into
    heyoka expressions and compiled once per model and tolerance (cached).

    Parameters
    ----------
    scenario : a Scenario on a box (the rectangle or a box in n dimensions).
    tol : heyoka's tolerance (default: machine epsilon).
    rest_velocity, rest_time : when an impact turns into resting contact (see :class:`HybridModel`).
    max_events : the run stops with ``RuntimeError`` after this many impacts.

    Notes
    -----
    The compiled engine of a model is cached per process and holds the state of the run it
    integrates: runs in parallel go to separate processes (as the sweeps' Dask workers do),
    not to threads of one process.

    Examples
    --------
    >>> from billiard_unfolding import paper_example
    >>> r = simulate_heyoka(paper_example(horizon=20.0, points=201))
    >>> r.impacts[0].edge, round(r.impacts[0].time, 6), r.method
    ('B', 1.817177, 'heyoka')
    """
    table = scenario.table
    if not isinstance(table, Box):
        raise ValueError(f"method='heyoka' integrates the boxes' contact model; {table!r} is not a box: use "
                         "method='hybrid' (the reflection model) or method='exact'")
    if isinstance(max_events, bool) or not float(max_events).is_integer() or max_events < 1:
        raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
    if tol is not None:
        positive("tol", tol)
    check_memory(f"points = {scenario.points}", scenario.points, "hybrid point", "use fewer output points")
    ref = scenario.reference
    key = None if isinstance(ref, FreeBallReference) else ref
    t = scenario.t  # (a valid grid by construction: linspace(0, T, points))
    model = _model("controller", key, float(positive("rest_velocity", rest_velocity)),
                   float(positive("rest_time", rest_time)), table.dim, scenario.compensation)
    if key is not None:
        # the reference on the grid, compiled from its CasADi form (the one the model holds)
        ref = _compiled_reference(key)
        _check_reference(ref, t)
    x0 = _state(table, scenario.q0, scenario.dq0, scenario.qhat0, scenario.vhat0, scenario.copy0,
                scenario.compensation, scenario.restitution_guess)
    p = _params(scenario)
    engine = _engine(model, None if tol is None else float(tol))
    u0 = engine.force(t, np.tile(x0, (len(t), 1)), p)
    bad = np.nonzero(~np.all(np.isfinite(u0), axis=1))[0]
    if bad.size:  # the message of driver.check_force
        i = int(bad[0])
        raise ValueError(f"the controller's force (from the reference) is not finite at t = {t[i]:.6g} "
                         f"(u = {u0[i].tolist()}); it must be finite at every time")
    xs, log = engine.integrate(x0, p, t, int(max_events))  # (a non-finite state stops it with its cause)
    with _collector_paused():
        impacts = impacts_of_log(table, log)
    return _result(table, model, ref, t, xs, p, log, "heyoka", {"engine": "heyoka"}, u=engine.force(t, xs, p),
                   impacts=impacts)


@contextlib.contextmanager
def _collector_paused():
    """Python's cyclic garbage collector paused (and restored as it was) while a run allocates its
    event log and impact records: one tuple per event and one record per impact, none of them in a
    cycle.  Its passes over the whole heap during that allocation were measured to cost more than
    the records themselves on long runs (T = 10^4 s, 9500 impacts: ~80 ms of ~180 ms)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


class _SampledReference:
    """A reference's ``y_inf, dy_inf, ddy_inf`` on a grid from one heyoka function compiled from
    its CasADi form (:meth:`Reference.symbolic`): one vectorised call instead of one per time."""

    def __init__(self, reference):
        hy = _hy()
        tau = ca.SX.sym("t")
        parts = reference.symbolic(tau)
        f = ca.Function("reference", [tau], list(parts))
        t = hy.make_vars("t")
        outs = casadi_to_heyoka(f, [[t]])
        self._n = len(outs[0])
        self._fn = hy.cfunc([hy.expression(v) if isinstance(v, float) else v for o in outs for v in o], [t])
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    def _values(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self._cache is None or self._cache[0] is not t:
            flat = t.reshape(1, -1)
            self._cache = (t, self._fn(np.ascontiguousarray(flat)).T.reshape((*t.shape, 3, self._n)))
        return self._cache[1]

    def y_inf(self, t) -> np.ndarray:
        return self._values(t)[..., 0, :]

    def dy_inf(self, t) -> np.ndarray:
        return self._values(t)[..., 1, :]

    def ddy_inf(self, t) -> np.ndarray:
        return self._values(t)[..., 2, :]


@lru_cache(maxsize=16)
def _compiled_reference(reference) -> _SampledReference:
    return _SampledReference(reference)


def _impact(time: float, edge: str, v_before: tuple, v_after: tuple) -> Impact:
    """An :class:`Impact` from fields that already have its types (Python floats, tuples of them):
    the same record as ``Impact(...)`` without its conversions, which cost more than the rest of
    a long run's result (``tests/test_heyoka_engine.py`` compares the two)."""
    imp = object.__new__(Impact)
    imp.__dict__.update(time=time, edge=edge, v_before=v_before, v_after=v_after)
    return imp


def impacts_of_log(table, log) -> tuple[Impact, ...]:
    """The impacts of an event log ``(t, pre, post)`` of the contact model, sorted by time.

    The rule of :func:`billiard_unfolding.hybrid.contact._impacts_from_log` on all events at
    once: an axis whose copy sign flips, or that enters resting contact, had an impact on the
    face its ball is nearest after the event, at the event's time moved back to where the
    motion crossed the face (first order).
    """
    if not log:
        return ()
    X = state_layout(table.dim)
    t = np.array([e[0] for e in log])
    pre = np.array([e[1] for e in log])
    post = np.array([e[2] for e in log])
    k_pre, k_post = pre[:, X["k"]], post[:, X["k"]]
    hit = (pre[:, X["s"]] != post[:, X["s"]]) | ((k_pre == 0) & (k_post != 0))
    L = table.lengths
    side = (post[:, X["q"]] >= 0.5 * L).astype(int)
    q_pre, v_pre = pre[:, X["q"]], pre[:, X["dq"]]
    overshoot = np.where(side == 1, q_pre - L, -q_pre)
    moving = v_pre != 0
    back = np.divide(overshoot, np.abs(v_pre), out=np.zeros_like(overshoot), where=moving)
    t_hit = np.where(moving, np.maximum(0.0, t[:, None] - back), t[:, None])
    rows, axes = np.nonzero(hit)
    names = table.edge_names
    v_before, v_after = pre[:, X["dq"]].tolist(), post[:, X["dq"]].tolist()
    out = [_impact(th, names[2 * j + sd], tuple(v_before[i]), tuple(v_after[i]))
           for i, j, th, sd in zip(rows.tolist(), axes.tolist(), t_hit[rows, axes].tolist(), side[rows, axes].tolist(),
                                   strict=True)]
    out.sort(key=lambda i: i.time)
    return tuple(out)
