"""The hybrid event driver: integration with events, for any model of :class:`EventModel`.

A model describes its state and parameter vectors with :class:`Layout` (named blocks), its
continuous motion and event indicators as a DAE with ``zero`` outputs, and its impacts as a
``transition`` Function; the driver integrates it over a time grid and returns the states on
the grid and the log of events ``(t, x_pre, x_post)``, on one of two engines (:data:`ENGINES`,
:func:`integrate`): the model's CasADi Functions generated as C in the compiled event loop of
:mod:`.compiled` (the default where a C compiler is found), or CasADi's CVODES integrator
with events.  What the driver adds to CasADi's own event handling, for CVODES, is what
CasADi 3.8 (whose "event support is experimental") needed to locate every impact:

* the grid is refined internally so that no output interval exceeds ``h_max``
  (:func:`internal_grid`), and integrated in chunks of ``CHUNK`` intervals;
* CasADi 3.8 stops CVODES at the next output time or at the crossing time projected linearly
  from the last stop (``t - g / g'``), whichever is first, and locates a crossing by
  interpolating in the last CVODES step only: when the crossing lies in an earlier step,
  CVODES stops with ``CV_ILL_INPUT`` ("tout too far back").  That happens when the projection
  lies past the crossing, i.e. for a ball accelerating into an edge.  CasADi also sometimes
  does not report a crossing at all.  Both become unlikely on a denser grid, so a chunk that
  fails, or ends with a state past an armed edge (:meth:`EventModel.first_miss`), is retried
  on a 3x finer grid, up to ``RETRIES`` times;
* if CVODES still fails, the chunk is split in two, down to one output interval, where the
  first crossing is found by integrating without events (:func:`_scan`) and the impact is
  replayed there; if there is none, the model may cut the tail of a Zeno sequence
  (:meth:`EventModel.rest_near_edges`) and the interval is tried once more.  A crossing still
  missed is applied at the first output time past it, through the model's transition (which
  the models make exact wherever it is applied: they replay the impact at the crossing);
* a run stops after ``max_events`` events, and a run CVODES cannot integrate at all raises
  with the model's diagnosis of the likely cause (:meth:`EventModel.cause`).

Every model arms its edge indicators ``EDGE_EPS`` (times its size) past the edges and re-arms
them past the ball after each event, so that every indicator restarts positive: CasADi 3.8
misses a crossing that lands exactly on an output time.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import sys
from collections.abc import Iterator, Sequence
from functools import lru_cache
from typing import Protocol

import casadi as ca
import numpy as np

from .._validate import positive, time_grid

__all__ = ["CHUNK", "EDGE_EPS", "ENGINES", "MAX_EVENTS", "RETRIES", "TOL", "EventLog", "EventModel", "Layout",
           "advance", "check_force", "check_steps", "engine_name", "forces", "integrate", "internal_grid"]

#: where the edge indicators trigger: this far past an edge (times the table's size)
EDGE_EPS = 1e-9


class Layout:
    """The named blocks of a flat state or parameter vector, in their order.

    ``layout[name]`` is the block's slice (for NumPy arrays and CasADi expressions alike),
    ``layout.size`` the vector's length, :meth:`pack` builds a vector from its blocks.

    Parameters
    ----------
    *blocks : ``(name, size)`` pairs, in the vector's order.

    Examples
    --------
    >>> P = Layout(("lengths", 2), ("restitution", 1), ("t0", 1))
    >>> P["restitution"], P.size, P.names
    (slice(2, 3, None), 4, ('lengths', 'restitution', 't0'))
    >>> P.pack(lengths=[3, 1], restitution=0.5, t0=0).tolist()
    [3.0, 1.0, 0.5, 0.0]
    """

    def __init__(self, *blocks: tuple[str, int]):
        self._slices: dict[str, slice] = {}
        k = 0
        for name, size in blocks:
            if name in self._slices:
                raise ValueError(f"layout block {name!r} given twice")
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise ValueError(f"size of layout block {name!r} must be an integer >= 1, got {size!r}")
            self._slices[name] = slice(k, k + int(size))
            k += int(size)
        self.size = k

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._slices)

    def __getitem__(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"no block {name!r} in this layout; its blocks are {', '.join(self._slices)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def __iter__(self) -> Iterator[str]:
        return iter(self._slices)

    def __repr__(self) -> str:
        return "Layout(" + ", ".join(f"{n}={s.stop - s.start}" for n, s in self._slices.items()) + ")"

    def pack(self, **blocks) -> np.ndarray:
        """The vector with every block given by name (a scalar fills its whole block)."""
        missing = [n for n in self._slices if n not in blocks]
        unknown = [n for n in blocks if n not in self._slices]
        if missing or unknown:
            raise ValueError(f"pack needs exactly the blocks {', '.join(self._slices)}"
                             + (f"; missing {missing}" if missing else "")
                             + (f"; unknown {unknown}" if unknown else ""))
        out = np.empty(self.size)
        for name, sl in self._slices.items():
            v = np.asarray(blocks[name], dtype=float).reshape(-1)
            if v.size not in (1, sl.stop - sl.start):
                raise ValueError(f"block {name!r} has {sl.stop - sl.start} entries, got {v.size}")
            out[sl] = v
        return out


class EventModel(Protocol):
    """What the driver needs from a hybrid model.

    The integration runs in chunks whose own time ``tau`` starts at 0; the model's time is
    ``t = params["t0"] + tau``, and the driver sets ``t0`` to each chunk's start.
    """

    #: name of the integrators built for this model
    name: str
    #: layout of the state ``x``; its block ``"dq"`` is the ball's velocity (in diagnostics)
    state: Layout
    #: layout of the parameters ``p``; its block ``"t0"`` is the start of the chunk
    params: Layout
    #: ``t, x, p, ode, zero`` for :func:`casadi.integrator`: each ``zero`` output triggers an
    #: event when it becomes negative
    dae: dict
    #: the impact: inputs ``casadi.event_in()`` (``index`` of the indicator that fired, ``t``,
    #: ``x``, ``p``), output ``post_x``
    transition: ca.Function
    #: ``force(t, x, p) -> u``, the force on the ball (``t`` the chunk's time ``tau``)
    force_fn: ca.Function

    def first_miss(self, xs: np.ndarray, slack: bool = True) -> tuple[int, int] | None:
        """First row of the states ``xs`` past an armed edge, and that edge's indicator index.

        With ``slack``, a state only as far past the threshold as CasADi's own event location
        leaves it is not a miss; without, any state where the indicator is negative is.
        """
        ...

    def rest_near_edges(self, x: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """``x`` with the end of a Zeno sequence cut (resting contact), or None if none applies."""
        ...

    def cause(self, x: np.ndarray, p: np.ndarray) -> str | None:
        """The likely cause of an integration failure from the state ``x``, or None if none is seen."""
        ...


class EventLog(Sequence):
    """The events of a run as arrays: ``t`` (m,), ``pre`` and ``post`` (m, state size).

    A sequence of ``(t, pre, post)`` tuples, the form the CVODES path logs (a list of those
    is turned into one by :meth:`of`).
    """

    def __init__(self, t: np.ndarray, pre: np.ndarray, post: np.ndarray):
        self.t, self.pre, self.post = t, pre, post

    @classmethod
    def of(cls, log, size: int) -> EventLog:
        """``log`` (an :class:`EventLog` or a list of ``(t, pre, post)``) as an :class:`EventLog`."""
        if isinstance(log, EventLog):
            return log
        if not log:
            return cls(np.empty(0), np.empty((0, size)), np.empty((0, size)))
        return cls(np.array([e[0] for e in log], dtype=float), np.array([e[1] for e in log], dtype=float),
                   np.array([e[2] for e in log], dtype=float))

    def __len__(self) -> int:
        return self.t.size

    def __getitem__(self, k):
        if isinstance(k, slice):
            return EventLog(self.t[k], self.pre[k], self.post[k])
        return float(self.t[k]), self.pre[k], self.post[k]


class _Recorder(ca.Callback):
    """The ``transition`` Function wrapped so that every event is logged (time, pre, post)."""

    def __init__(self, transition: ca.Function, name: str = "transition_recorder"):
        ca.Callback.__init__(self)
        self._tr = transition
        self.log: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.limit = None  # stop the integration at the event after this many (a runaway loop)
        self.overflow = None  # (time, state) of the event that exceeded the limit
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
            self.overflow = (float(arg[1]), np.array(arg[2]).ravel())
            raise RuntimeError("too many events")
        out = self._tr.call(arg)
        self.log.append((float(arg[1]), np.array(arg[2]).ravel(), np.array(out[0]).ravel()))
        return out


#: at most this many internal output intervals (horizon / h_max) in one run
MAX_INTERVALS = 50_000_000


def check_steps(t: np.ndarray, h_max: float) -> None:
    """Refuse a grid whose horizon needs more than ``MAX_INTERVALS`` intervals of ``h_max``, or
    whose times do not resolve ``h_max`` (``ValueError``)."""
    need = float(np.sum(np.diff(t)) / h_max)
    if not need <= MAX_INTERVALS:
        raise ValueError(
            f"horizon T = {t[-1]:.6g} needs {need:.3g} internal steps of h_max = {h_max:g} s; at most "
            f"{MAX_INTERVALS:.0e} are supported (T <= {t[0] + MAX_INTERVALS * h_max:.6g} at this h_max)"
        )
    if t[-1] + h_max == t[-1]:
        raise ValueError(f"times up to t = {t[-1]:.6g} do not resolve h_max = {h_max:g} s in double precision")


def internal_grid(t: np.ndarray, h_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Output grid refined so no gap exceeds ``h_max``; indices of the user's points."""
    check_steps(t, h_max)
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
def _chunk_integrator(model: EventModel, rel: tuple[float, ...], tol: float):
    rec = _Recorder(model.transition, f"{model.name}_transition_recorder")
    opts = dict(transition=rec, abstol=tol, reltol=tol, max_events=100_000, max_num_steps=100_000,
                **_OPTS)
    return _integrator(model.name, "cvodes", model.dae, 0.0, list(rel), opts), rec


def _refine(rel: np.ndarray, n: int) -> np.ndarray:
    """Each interval of ``rel`` split in ``n``: the points of ``rel`` stay at indices ``k n``."""
    if n == 1:
        return rel
    frac = np.arange(n) / n
    inner = (rel[:-1, None] + np.diff(rel)[:, None] * frac[None, :]).reshape(-1)
    return np.concatenate([inner, rel[-1:]])


#: the scan of an interval CasADi's event location cannot pass: points per level, levels,
#: and at most this many scanned impacts in a row in one output interval (a Zeno tail needs
#: a few dozen before it comes to rest; a runaway loop needs thousands and is stopped instead)
SCAN_POINTS = 64
SCAN_LEVELS = 3
MAX_SCANS = 64


@lru_cache(maxsize=16)
def _plain_integrator(model: EventModel, rel: tuple[float, ...], tol: float):
    """The model's ODE without events (no ``zero``) on the grid ``rel``."""
    dae = {key: model.dae[key] for key in ("t", "x", "p", "ode")}
    opts = dict(abstol=tol, reltol=tol, max_num_steps=100_000, **_OPTS)
    return ca.integrator(f"{model.name}_plain", "cvodes", dae, 0.0, list(rel), opts)


def _at(model: EventModel, p, t0: float) -> np.ndarray:
    """The parameters ``p`` (a copy) with the chunk start ``t0``."""
    q = np.array(p, dtype=float)
    q[model.params["t0"]] = t0
    return q


def _scan(model: EventModel, x0, p, a: float, b: float, tol: float):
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
        xs = np.array(_plain_integrator(model, tuple(rel), tol)(x0=x, p=_at(model, p, t0))["xf"]).T
        miss = model.first_miss(xs, slack=False)
        if miss is None:
            return None
        i, index = miss
        t_past, x_past = t0 + rel[i], xs[i]
        if i > 0:
            t0, x = t0 + rel[i - 1], xs[i - 1]
        width = rel[0]
    return t_past, x_past, index


def _replay(model: EventModel, p, tau: float, x, index: int) -> np.ndarray:
    """The transition at chunk time ``tau`` (``p`` holds the chunk's start) for the indicator
    ``index``, then for every other edge the state is still past (a corner)."""

    def apply(idx, xx):
        return np.array(model.transition(index=idx, t=tau, x=xx, p=p)["post_x"]).ravel()

    post = apply(index, x)
    while (m := model.first_miss(post[None])) is not None:
        post = apply(m[1], post)
    return post


class _TooManyEvents(Exception):
    """An event beyond the run's budget (see ``max_events``); its argument is ``(t, x_pre, x_post)``."""


#: what the driver says when the model finds no specific cause of a failure
_NO_CAUSE = "try a smaller h_max or a looser tol"


def _advance(model: EventModel, x0, p, seg, tol, _rested: bool = False, limit: int | None = None,
             _scans: int = 0):
    """Integrate over the grid ``seg`` from ``x0``; returns states at ``seg[1:]`` and events.

    With ``limit``, an event beyond the first ``limit`` ones raises :class:`_TooManyEvents`.

    A chunk that fails, or ends with a state past an armed edge, is retried on a 3x finer
    grid (up to ``RETRIES`` times); if CVODES still fails, the chunk is split in two, down to
    one output interval, which is scanned without events for its first crossing (replayed
    there), or, if it has none, cut at the end of a Zeno sequence and tried once more.  A
    crossing still missed is applied at the first output time past it.
    """
    p = _at(model, p, seg[0])
    rel = seg - seg[0]
    missed = None
    for attempt in range(RETRIES + 1):
        n = 3**attempt
        grid = _refine(rel, n)
        F, rec = _chunk_integrator(model, tuple(np.round(grid[1:], 14)), tol)
        rec.log = []
        rec.limit, rec.overflow = limit, None
        try:
            xf = np.array(F(x0=x0, p=p)["xf"]).T
        except RuntimeError:
            if rec.overflow is not None:
                t_over, x_over = rec.overflow
                raise _TooManyEvents((seg[0] + t_over, x_over, x_over)) from None
            continue
        xf = xf[n - 1 :: n]
        log = [(seg[0] + tt, pre, post) for tt, pre, post in rec.log]
        miss = model.first_miss(xf)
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
        # one output interval that CVODES cannot pass on any grid: a ball accelerating into an
        # edge (a start at rest just off it, the slow bounces of a Zeno sequence) has its
        # projected crossing past the real one, often several CVODES steps past.  Find the
        # crossing without events and replay the impact there (not for a run whose model names
        # a cause: impacts every few microseconds, from a far observer or too large gains, are
        # stopped with that diagnosis)
        scan = _scans < MAX_SCANS and model.cause(x0, p) is None
        found = _scan(model, x0, p, seg[0], seg[-1], tol) if scan else None
        if found is not None:
            t_c, pre, index = found
            post = _replay(model, _at(model, p, t_c), 0.0, pre, index)
            events = [(t_c, pre, post)]
            if limit is not None and limit <= 0:
                raise _TooManyEvents(events[-1])
            if t_c >= seg[-1] - 1e-13 * max(1.0, abs(seg[-1])):  # at the interval's end (to rounding)
                return post[None], events
            xb, eb = _advance(model, post, p, np.array([t_c, seg[-1]]), tol, _rested,
                              None if limit is None else limit - 1, _scans + 1)
            return xb, events + eb
    if missed is None and not _rested:
        # one output interval that CVODES cannot pass on any grid: seen only in the tail of a
        # Zeno sequence (e close to 1: events ~10 ms apart and shrinking).  The model cuts the
        # tail (resting contact), then the interval is tried once more.
        x_rest = model.rest_near_edges(x0, p)
        if x_rest is not None:
            return _advance(model, x_rest, p, seg, tol, _rested=True, limit=limit)
    if missed is None:
        raise RuntimeError(
            f"the hybrid integration failed between t = {seg[0]:.6g} and {seg[-1]:.6g} even on a "
            f"{3**RETRIES}x finer grid (CasADi event location): " + (model.cause(x0, p) or _NO_CAUSE)
        )
    xf, log, (i, index) = missed
    t_i = seg[i + 1]
    pre = xf[i]
    post = _replay(model, p, t_i - seg[0], pre, index)
    head = [*xf[:i], post]
    events = [e for e in log if e[0] < t_i] + [(t_i, pre, post)]
    if limit is not None and len(events) > limit:
        raise _TooManyEvents(events[limit])
    if i + 2 < len(seg):
        tail, tail_events = _advance(model, post, p, seg[i + 1 :], tol,
                                     limit=None if limit is None else limit - len(events))
        head.extend(tail)
        events.extend(tail_events)
    return np.array(head), events


def advance(model: EventModel, x0, p, seg, tol: float):
    """States at ``seg[1:]`` integrated from ``x0`` at ``seg[0]``, and the events ``(t, pre, post)``.

    One chunk of :func:`integrate`, with its retries and fallbacks (``seg`` a grid of output
    times; ``p`` the parameters, whose ``t0`` is set here to ``seg[0]``).
    """
    x0, p = _vectors(model, x0, p)
    return _advance(model, x0, p, time_grid("seg (output times)", seg), positive("tol", tol))


def not_finite(model: EventModel, x, p) -> str | None:
    """The first cause a model's diagnosis names: a state or a force that is not finite (None if both are)."""
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        return "the state is not finite (NaN or inf)"
    u = np.array(model.force_fn(0.0, x, p)).ravel()
    if not np.all(np.isfinite(u)):
        return f"the force u = {u.tolist()} is not finite (check the force or the reference)"
    return None


def forces(model: EventModel, t, xs, p, engine: str = "auto") -> np.ndarray:
    """The force ``force_fn(t_k, x_k, p)`` at each time ``t_k`` (the model's ``tau``), shape ``(len(t), n)``.

    ``xs`` holds one state per time, or one state for every time.  The compiled loop's
    generated force is used where it is built (``engine`` as in :func:`integrate`), CasADi's
    otherwise.
    """
    t = np.asarray(t, dtype=float)
    xs = np.asarray(xs, dtype=float)
    if engine != "cvodes":
        from . import compiled

        try:
            return compiled.library(model).forces(t, xs, p)
        except compiled.CompiledLoopError:
            if engine == "compiled":
                raise
    n = t.size
    X = np.tile(xs[:, None], n) if xs.ndim == 1 else xs.T
    return np.array(model.force_fn.map(n)(t, X, np.tile(np.asarray(p, dtype=float)[:, None], n))).T


def check_force(model: EventModel, x0, p, t, what: str, engine: str = "auto") -> None:
    """Raise ``ValueError`` if the force at the initial state is not finite on the grid ``t``."""
    t0 = np.asarray(p, dtype=float)[model.params["t0"]]
    u = forces(model, np.asarray(t, dtype=float) - t0, np.asarray(x0, dtype=float), p, engine)
    bad = np.nonzero(~np.all(np.isfinite(u), axis=1))[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{what} is not finite at t = {t[i]:.6g} (u = {u[i].tolist()}); "
                         "it must be finite at every time")


def _vectors(model: EventModel, x0, p) -> tuple[np.ndarray, np.ndarray]:
    """``x0`` and ``p`` as float arrays of the sizes of the model's layouts."""
    x0, p = np.asarray(x0, dtype=float).reshape(-1), np.asarray(p, dtype=float).reshape(-1)
    for name, v, layout in (("x0 (initial state)", x0, model.state), ("p (parameters)", p, model.params)):
        if v.size != layout.size:
            raise ValueError(f"{name} must have {layout.size} entries ({layout!r}), got {v.size}")
    return x0, p


#: Default bound on the events of one run (a runaway closed loop is stopped, not followed).
MAX_EVENTS = 50_000


#: the engines of :func:`integrate`
ENGINES = ("auto", "compiled", "cvodes")
#: each engine's default tolerance: what it needs for 1e-11 agreement with the closed form on
#: the paper's example over 100 s (the compiled loop: ~1e-12; CVODES at 1e-12 reaches ~1.4e-10
#: and costs ~1.3x more at 1e-14 for ~2e-12; measured by bench/bench_hybrid_engine.py)
TOL = {"compiled": 1e-13, "cvodes": 1e-14}


def engine_name(engine: str) -> str:
    """``engine`` checked against :data:`ENGINES` (``ValueError`` naming the valid ones)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINES))}, got {engine!r}")
    return engine


def integrate(model: EventModel, x0, p, t, tol: float | None, h_max: float, max_events: int = MAX_EVENTS,
              engine: str = "auto", info: dict | None = None):
    """States on the grid ``t`` from ``x0`` at ``t[0]``, and the log of events ``(t, pre, post)``.

    Parameters
    ----------
    model : the hybrid model (:class:`EventModel`).
    x0, p : initial state and parameters, laid out as ``model.state`` and ``model.params``.
    t : increasing output times.
    tol : absolute and relative tolerance of the integrator (None: the engine's :data:`TOL`).
    h_max : the event indicators are checked at least every ``h_max`` seconds (the compiled
        loop samples them 4 times per step, in steps of at most ``4 h_max``; CVODES stops at
        output intervals of at most ``h_max``).
    max_events : more events than this raise ``RuntimeError`` (a diverging or chattering loop).
    engine : ``"compiled"``, the model's CasADi functions generated as C in the compiled
        event loop of :mod:`.compiled` (DOP853, events bracketed to rounding); ``"cvodes"``,
        CasADi's CVODES integrator with events, in chunks with the retries and scans above;
        ``"auto"`` (default), the compiled loop where a C compiler is found, CVODES
        otherwise.  A run the compiled loop stops short (a step size below rounding, a
        state that is not finite) is run again with CVODES, which diagnoses the cause.
    info : if given, ``info["engine"]`` is set to the engine that produced the result, and
        ``info["compiled_stop"]`` to why the compiled loop stopped short where CVODES took over.
    """
    x0, p = _vectors(model, x0, p)
    if tol is not None:
        positive("tol", tol)
    if isinstance(max_events, bool) or not float(max_events).is_integer() or max_events < 1:
        raise ValueError(f"max_events must be an integer >= 1, got {max_events!r}")
    engine_name(engine)
    t = time_grid("t (time grid)", t)
    check_steps(t, positive("h_max", h_max))
    if engine != "cvodes":
        from . import compiled

        try:
            out = compiled.integrate(model, x0, p, t, TOL["compiled"] if tol is None else tol, h_max,
                                     int(max_events))
        except compiled.CompiledLoopError:
            if engine == "compiled":
                raise
            out = None
        except compiled.LoopStopped as exc:
            if info is not None:
                info["compiled_stop"] = str(exc.args[0])
            out = None
        except compiled.TooManyEvents as exc:
            t_last, pre = exc.args[0]
            raise RuntimeError(_too_many(model, max_events, t_last, pre, x0, p)) from None
        if out is not None:
            if info is not None:
                info["engine"] = "compiled"
            return out
    tol = TOL["cvodes"] if tol is None else tol
    tin, idx = internal_grid(t, h_max)
    xs = [x0]
    log = []
    for k in range(0, len(tin) - 1, CHUNK):
        seg = tin[k : k + CHUNK + 1]
        try:
            xf, events = _advance(model, xs[-1], p, seg, tol, limit=max_events - len(log))
        except _TooManyEvents as exc:
            t_last, pre, _ = exc.args[0]
            raise RuntimeError(_too_many(model, max_events, t_last, pre)) from None
        xs.extend(xf)
        log.extend(events)
    if info is not None:
        info["engine"] = "cvodes"
    return np.array(xs)[idx], log


def _too_many(model: EventModel, max_events: int, t_last: float, pre, x0=None, p=None) -> str:
    """Why a run stopped at ``max_events``: the model's diagnosis of the start ``x0`` if it names
    a cause (a far observer), else a diverging or chattering loop."""
    speed = float(np.max(np.abs(np.asarray(pre)[model.state["dq"]])))
    head = f"more than max_events = {max_events} impacts by t = {t_last:.6g} (ball speed {speed:.3g} there): "
    cause = model.cause(x0, p) if x0 is not None else None
    if cause is not None:
        return head + cause
    return (head + "the closed loop diverges or chatters (check the gains and the force); raise max_events for a "
            "run that really has that many impacts")
