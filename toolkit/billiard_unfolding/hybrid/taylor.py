"""A second engine for the boxes' contact model: heyoka's Taylor integrator, built from its CasADi expressions.

The contact model (:class:`~billiard_unfolding.hybrid.contact.HybridModel`) is written once,
in CasADi.  This engine translates its SX graph into heyoka expressions instruction by
instruction (:func:`casadi_to_heyoka`), so the ODE and the event indicators heyoka compiles
are the model's own, and it applies the model's own ``transition`` Function at each event:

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
  (the model's events trigger when an indicator becomes negative).  Its callback evaluates
  two CasADi Functions built on the model's ``transition`` (:func:`event_functions`), in
  place, through buffers that point at heyoka's own state and parameter arrays: the first
  assembles ``x``, applies ``transition`` for the indicator that fired (the transition
  handles a corner itself) and writes the event's row ``(t, index, x, post_x)`` and whether
  a contact flag changed; the second writes ``post_x`` back into heyoka's state and
  parameters.  The callback copies the row into the run's log (an array that grows
  four-fold when full) and heyoka goes on in the same call or, if the contact mode changed,
  stops there and the run goes on with that mode's integrator.  The two Functions run as
  CasADi's generated C (compiled once per model into the compiled event loop's cache and
  loaded with ``casadi.external``) where a C compiler is found, else as CasADi's own
  evaluation of the same Functions (the same arithmetic: ``tests/test_heyoka_engine.py``
  compares them to the bit);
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
from .contact import _check_reference, _impacts_from_log, _model, _params, _result, _state
from .driver import MAX_EVENTS, EventLog

__all__ = ["FIRST_CAP", "HeyokaEngine", "casadi_to_heyoka", "event_functions", "heyoka_available", "impacts_of_log",
           "simulate_heyoka"]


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


#: events a run has room for at first (its log grows four-fold when full, up to ``max_events``)
FIRST_CAP = 1024


class HeyokaEngine:
    """A compiled heyoka integrator for one contact model (an event model of the driver's interface).

    Parameters
    ----------
    model : the :class:`~billiard_unfolding.hybrid.contact.HybridModel` (its ``dae`` with
        ``t, x, p, ode, zero`` and its ``transition``).
    tol : heyoka's tolerance (default: machine epsilon).
    native : whether the event functions (:func:`event_functions`) run as generated C
        (CasADi's ``CodeGenerator``, compiled once per model into the cache of the compiled
        event loop, loaded with ``casadi.external``): ``None`` (default) where a C compiler
        is found, else CasADi's own evaluation of the same Functions; ``True`` requires the
        compiled ones; ``False`` never builds them.

    Attributes
    ----------
    continuous, discrete : the indices of ``x`` integrated by heyoka and those held as runtime
        parameters (constant between events).
    native : whether the event functions run as generated C.
    log : the event log of the last run (:class:`~billiard_unfolding.hybrid.driver.EventLog`).
    """

    def __init__(self, model, tol: float | None = None, native: bool | None = None):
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
        self._nx = nx = X.size
        self._cont, self._disc = _slice_of(self.continuous), _slice_of(self.discrete)
        self._modes = X["k"] if "k" in X else slice(0, 0)
        self.tol = float(np.finfo(float).eps) if tol is None else positive("tol", tol)
        if native not in (None, True, False):
            raise ValueError(f"native must be None, True or False, got {native!r}")
        self._integrators: dict[tuple, object] = {}
        self._writers: dict[tuple, tuple] = {}
        # what the event functions read and write besides heyoka's memory (fixed arrays: a buffer
        # points at them once)
        self._tb, self._p = np.zeros(1), np.zeros(model.params.size)
        self._row, self._sw = np.zeros(2 + 2 * nx), np.zeros(1)
        fns = event_functions(model, self.continuous, self.discrete)
        self.native, self._fns = _native(fns, native)
        # the force on a grid (the result's u), compiled from the model's force_fn
        tau, xv = hy.make_vars("tau"), hy.make_vars(*[f"x{i}" for i in range(nx)])
        (u,) = casadi_to_heyoka(model.force_fn, [[tau], xv, [hy.par[i] for i in range(model.params.size)]])
        self._force = hy.cfunc([hy.expression(v) if isinstance(v, float) else v for v in u], [tau, *xv])
        self._rows = np.empty((0, 2 + 2 * nx))
        self._n = self._cap = 0
        self.log = EventLog(np.empty(0), np.empty((0, nx)), np.empty((0, nx)))
        self.limit = MAX_EVENTS
        self._time_limit = hy.taylor_outcome.time_limit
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
        callbacks = [_Callback(self, i) for i, z in enumerate(zero) if not isinstance(z, float)]
        events = [hy.t_event(z, callback=cb, direction=hy.event_direction.negative)
                  for cb, z in zip(callbacks, [z for z in zero if not isinstance(z, float)], strict=True)]
        sys = [(v, hy.expression(ode[int(i)]) if isinstance(ode[int(i)], float) else ode[int(i)])
               for v, i in zip(variables, self.continuous, strict=True)]
        # heyoka holds the parameters up to the last one the expressions use (the model's
        # trailing ones, e.g. the held force of force="input", may be unused)
        ta = hy.taylor_adaptive(sys, np.zeros(len(variables)), t_events=events, tol=self.tol)
        if len(ta.pars) < self._nd:  # (the edge indicators read the last held entry, bL)
            raise ValueError(f"the model's expressions do not use its last held state entry ({len(ta.pars)} "
                             f"parameters for {self._nd} held entries)")
        self._bind(ta, mode, callbacks)
        self._integrators[mode] = ta
        return ta

    def _bind(self, ta, mode, callbacks) -> None:
        """Point the event functions' buffers at the integrator's state and held parameters."""
        state, held = ta.state, ta.pars[: self._nd]
        inputs = {"t": self._tb, "xc": state, "xd": held, "p": self._p}
        for cb in callbacks:
            cb._buffer = _Buffered(self._fns["event"], {**inputs, "index": cb._index},
                                   {"row": self._row, "switch": self._sw})
            cb._eval = cb._buffer.eval
        write = _Buffered(self._fns["write"], {"row": self._row}, {"xc": state, "xd": held})
        for cb in callbacks:
            cb._write = write.eval
        self._writers[mode] = (write, state.ctypes.data, ta.pars.ctypes.data, callbacks)

    def force(self, t: np.ndarray, xs: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The model's force ``u`` at the times ``t`` (model time) and states ``xs`` (rows, or one
        state for every time), shape (len(t), n): one call of the model's ``force_fn`` compiled
        by heyoka (vectorised over the grid)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        xs = np.asarray(xs, dtype=float)
        inputs = np.empty((1 + self._nx, t.size))
        inputs[0] = t
        inputs[1:] = xs[:, None] if xs.ndim == 1 else xs.T
        npar = self._force.nparams
        pars = np.repeat(np.asarray(p, dtype=float)[:npar, None], t.size, axis=1)
        return self._force(inputs, pars=pars).T

    def _room(self, ta) -> bool:
        """The log is full: grow it (True), or record the event past ``max_events`` and stop (False)."""
        if self._n >= self.limit:
            pre = np.empty(self._nx)
            pre[self._cont] = ta.state
            pre[self._disc] = ta.pars[: self._nd]
            self.overflow = (ta.time, pre)
            return False
        cap = min(self.limit, 4 * max(self._n, 1))
        rows = np.empty((cap, self._rows.shape[1]))
        rows[: self._n] = self._rows[: self._n]
        self._rows, self._cap = rows, cap
        return True

    def _start(self, ta, mode, time: float, x: np.ndarray) -> None:
        ta.time = time
        state, pars = ta.state, ta.pars
        state[:] = x[self._cont]
        pars[: self._nd] = x[self._disc]
        pars[self._nd :] = self._p[: len(pars) - self._nd]
        ta.reset_cooldowns()
        _, s_addr, p_addr, callbacks = self._writers[mode]
        if state.ctypes.data != s_addr or pars.ctypes.data != p_addr:  # (heyoka moved its memory)
            self._bind(ta, mode, callbacks)

    def integrate(self, x0: np.ndarray, p: np.ndarray, t: np.ndarray, max_events: int = MAX_EVENTS):
        """States on the grid ``t`` from ``x0`` at ``t[0]``, and the log of events (an :class:`EventLog`).

        The same contract as :func:`billiard_unfolding.hybrid.driver.integrate`; ``p``'s
        ``t0`` is set to 0 (heyoka's time is the model's time).  A change of contact mode
        stops heyoka at the event; the rest of the grid goes on with that mode's integrator.
        """
        nx = self._nx
        x = np.array(x0, dtype=float)
        p = np.array(p, dtype=float)
        p[self.model.params["t0"]] = 0.0
        self._p[:] = p
        t = np.asarray(t, dtype=float)
        self.limit, self.overflow, self._n = int(max_events), None, 0
        # the log's room: kept from run to run (the rows a run used are copied out at its end)
        if len(self._rows) < min(self.limit, FIRST_CAP):
            self._rows = np.empty((min(self.limit, FIRST_CAP), 2 + 2 * nx))
        self._cap = min(self.limit, len(self._rows))
        parts, done, time = [], 0, float(t[0])
        while done < len(t):
            mode = tuple(x[self._modes].tolist())
            ta = self.integrator(mode)
            self._start(ta, mode, time, x)
            self._switch = False
            # the grid from the current time (after a switch: the event's time prepended)
            fresh = t[done] != time
            grid = np.concatenate([[time], t[done:]]) if fresh else t[done:]
            collecting = gc.isenabled()  # (the collector paused: see _collector_paused)
            gc.disable()
            try:
                res = ta.propagate_grid(grid)
            finally:
                if collecting:
                    gc.enable()
            outcome, states = res[0], res[-1]
            states = states[1:] if fresh else states
            parts.append(states)
            done += len(states)
            if self._switch and self.overflow is None:
                x, time = self._rows[self._n - 1, 2 + nx :].copy(), ta.time
                continue
            if self.overflow is not None:
                t_last, pre = self.overflow
                speed = float(np.max(np.abs(pre[self.model.state["dq"]])))
                raise RuntimeError(
                    f"more than max_events = {max_events} impacts by t = {t_last:.6g} (ball speed {speed:.3g} "
                    "there): the closed loop diverges or chatters (check the gains and the force); raise "
                    "max_events for a run that really has that many impacts")
            if outcome != self._time_limit or done != len(t):
                cause = self.model.cause(x, p)
                raise RuntimeError(f"the heyoka integration stopped ({outcome}) at t = {ta.time:.6g}: "
                                   + (cause or "the state or the force is not finite there"))
        rows = self._rows[: self._n].copy()
        self.log = log = EventLog(rows[:, 0], rows[:, 2 : 2 + nx], rows[:, 2 + nx :])
        # (column-major: each entry of the state is contiguous over the grid, as the result reads them)
        xs = np.empty((len(t), nx), order="F")
        xs[:, self._cont] = parts[0] if len(parts) == 1 else np.vstack(parts)
        # the held entries on the grid: those after the last event before each time (heyoka reports
        # a grid time that is an event's time with the state before the event: so are the held ones)
        held = np.empty((len(log) + 1, self._nd))
        held[0] = np.asarray(x0, dtype=float)[self._disc]
        held[1:] = log.post[:, self._disc]
        xs.T[self._disc] = held.T.take(np.searchsorted(log.t, t, side="left"), axis=1)
        return xs, log


def event_functions(model, continuous: np.ndarray, discrete: np.ndarray) -> dict[str, ca.Function]:
    """The CasADi Functions the engine evaluates at each event and on the grid, built on the model's own.

    ``continuous`` and ``discrete`` split the model's state ``x`` into heyoka's state ``xc``
    and the held entries ``xd`` (the first of heyoka's runtime parameters):

    * ``event(index, t, xc, xd, p) -> (row, switch)``: the model's ``transition`` for the
      indicator ``index`` at ``t`` on ``x = (xc, xd)`` placed by index; ``row = (t, index,
      x, post_x)`` is the event log's row, ``switch`` is 1 where a contact flag changed;
    * ``write(row) -> (xc, xd)``: ``post_x`` of a row split back into heyoka's state and
      held entries.

    They read and write heyoka's state and parameters in place (through buffers), so an event
    costs no Python arithmetic: two evaluations and the copy of its row into the log.
    """
    X, P = model.state, model.params
    nx = X.size
    index, tau = ca.SX.sym("index"), ca.SX.sym("t")
    xc, xd, p = ca.SX.sym("xc", len(continuous)), ca.SX.sym("xd", len(discrete)), ca.SX.sym("p", P.size)
    parts: list = [None] * nx
    for j, i in enumerate(continuous):
        parts[int(i)] = xc[j]
    for j, i in enumerate(discrete):
        parts[int(i)] = xd[j]
    x = ca.vertcat(*parts)
    tr = model.transition
    post = tr(index=index, t=tau, x=x, p=p)["post_x"]
    k = X["k"] if "k" in X else slice(0, 0)
    changed = ca.SX(0) if k.stop == k.start else ca.mmax(ca.fabs(post[k] - x[k]))
    event = ca.Function("bu_hy_event", [index, tau, xc, xd, p], [ca.vertcat(tau, index, x, post), changed != 0],
                        ["index", "t", "xc", "xd", "p"], ["row", "switch"])
    row = ca.SX.sym("row", 2 + 2 * nx)
    write = ca.Function("bu_hy_write", [row], [row[[2 + nx + int(i) for i in continuous]],
                                               row[[2 + nx + int(i) for i in discrete]]],
                        ["row"], ["xc", "xd"])
    return {"event": event, "write": write}


_natives: dict[bytes, str] = {}


def _native(fns: dict[str, ca.Function], native: bool | None) -> tuple[bool, dict[str, ca.Function]]:
    """The event functions as generated C (``casadi.external`` of a library built once per model
    into the compiled event loop's cache), or CasADi's own where that is not wanted or not possible."""
    if native is False:
        return False, fns
    from ..fmu.build import BuildError, cached_loop_library, native_cache_dir
    from .compiled import _generated_c

    order = ("event", "write")
    source = _generated_c([fns[k] for k in order]).encode()
    so = _natives.get(source)
    try:
        if so is None:
            so = _natives[source] = str(cached_loop_library(native_cache_dir("hybrid"), {"heyoka_events.c": source},
                                                            "libheyoka_events.so",
                                                            "the heyoka engine's event functions"))
        return True, {k: ca.external(fns[k].name(), so) for k in order}
    except (BuildError, OSError, RuntimeError):
        if native:
            raise
        return False, fns


def _slice_of(idx: np.ndarray):
    """``idx`` as a slice if it is a contiguous range (faster indexing), else the array."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class _Buffered:
    """A CasADi Function evaluated in place on fixed NumPy arrays (``Function.buffer``):
    ``inputs`` and ``outputs`` map names (or indices) to the arrays (contiguous, of the
    Function's sizes); an input not given is empty.  ``eval()`` evaluates the Function (this
    object holds the buffer: it must stay alive while ``eval`` is used)."""

    def __init__(self, f: ca.Function, inputs: dict, outputs: dict):
        self._keep = (inputs, outputs)
        self._buf, self.eval = f.buffer()
        for name, arr in inputs.items():
            self._buf.set_arg(name if isinstance(name, int) else f.index_in(name), memoryview(arr))
        for name, arr in outputs.items():
            self._buf.set_res(name if isinstance(name, int) else f.index_out(name), memoryview(arr))


class _Callback:
    """The callback of one terminal event: the event functions evaluated on heyoka's memory, the
    row appended to the log (heyoka deep-copies callbacks with the integrator: this one is
    shared, and reaches its engine through a plain reference)."""

    def __init__(self, engine: HeyokaEngine, index: int):
        self._engine = engine
        self._index = np.array([float(index)])
        # the engine's fixed arrays, and the buffers of the event functions bound by HeyokaEngine._bind
        self._tb, self._row, self._sw = engine._tb, engine._row, engine._sw
        self._buffer = self._eval = self._write = None

    def __call__(self, ta, d_sgn) -> bool:
        e = self._engine
        n = e._n
        if n >= e._cap and not e._room(ta):
            return False
        self._tb[0] = ta.time  # (the run's t0 is 0: heyoka's time is the model's)
        self._eval()
        e._rows[n] = self._row
        e._n = n + 1
        # a corner needs no second transition: the transition treats every edge within 1e-9 L as
        # hit, and re-arms every axis's thresholds past the ball, so no indicator is negative after it
        self._write()
        if self._sw[0]:  # a contact mode changed: heyoka stops, the run goes on with that mode's integrator
            e._switch = True
            return False
        return True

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
    not to threads of one process.  ``info["engine"]`` of the result is ``"heyoka"``,
    ``info["native"]`` whether the event functions ran as generated C
    (:class:`HeyokaEngine`'s ``native``).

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
    # the force at the initial state must be finite at every time (the message of driver.check_force)
    _check_force(t, engine.force(t, x0, p))
    xs, log = engine.integrate(x0, p, t, int(max_events))  # (a non-finite state stops it with its cause)
    return _result(table, model, ref, t, xs, p, log, "heyoka", {"engine": "heyoka", "native": engine.native},
                   u=engine.force(t, xs, p), impacts=impacts_of_log(table, log))


def _check_force(t: np.ndarray, u: np.ndarray) -> None:
    finite = np.isfinite(u).all(axis=1)
    if not finite.all():
        i = int(np.argmin(finite))
        raise ValueError(f"the controller's force (from the reference) is not finite at t = {t[i]:.6g} "
                         f"(u = {u[i].tolist()}); it must be finite at every time")


@contextlib.contextmanager
def _collector_paused():
    """Python's cyclic garbage collector paused (and restored as it was) while a run integrates
    (heyoka calls back with fresh arguments at each event) and allocates its impact records (one
    per impact, none of them in a cycle): the collector's passes over the whole heap, which that
    allocation triggers, cost more than the records themselves on long runs."""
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


def impacts_of_log(table, log) -> tuple[Impact, ...]:
    """The impacts of an event log ``(t, pre, post)`` of the contact model, sorted by time: the
    contact model's own reader (:func:`billiard_unfolding.hybrid.contact._impacts_from_log`), with
    Python's cyclic garbage collector paused while it allocates the records."""
    with _collector_paused():
        return _impacts_from_log(table, log)
