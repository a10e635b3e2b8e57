"""A closed-loop scenario on any reflection table, its result, and the reference unfoldings.

Controller (4) carries over to every table: in the copy ``g = (R, c)`` the ball's unfolded
position is ``q_inf = R q + c`` and ``ddq_inf = R u``; the observer-based PD law computes
``a`` per unfolded axis j exactly as for the rectangle,

    a_j   = ddy_j + k_j1 (dy_j - vh_j) + k_j2 (y_j - qh_j)
    dqh_j = vh_j + l_j1 (q_inf_j - qh_j),   dvh_j = a_j + l_j2 (q_inf_j - qh_j)

and the force applied in the table is ``u = R^T a`` (R orthogonal, so ``ddq_inf = a``; for
the rectangle ``R = diag(sigma)`` and this is (4e)-(4f)).  The error dynamics are those of
Theorem 2, axis by axis (claim ``<shape>_error_dynamics``).

CSV columns of a run in n dimensions (:func:`csv_columns`): ``t``, then ``q1..qn``,
``dq1..dqn`` (ball in P), ``qinf1..qinfn`` (unfolded), ``y1..yn`` (reference in P),
``yinf1..yinfn``, ``u1..un`` (force in P), ``qhat1..qhatn``, ``vhat1..vhatn`` (observer,
unfolded); for n = 2 they are the rectangle's :data:`~billiard_unfolding.CSV_COLUMNS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from .._validate import finite_vector, has_bool, positive
from ..controller import Gains, error_dynamics_matrix
from ..result import RunErrors
from .geometry import ReflectionTable, as_shape

__all__ = [
    "SampledShapeUnfolding",
    "ShapeImpact",
    "ShapeResult",
    "ShapeScenario",
    "axis_gains",
    "csv_columns",
    "free_ball_impacts",
    "impacts_agree",
    "shape_example",
    "unfold_sampled_shape",
]

_BLOCKS = ("q", "dq", "qinf", "y", "yinf", "u", "qhat", "vhat")


def csv_columns(n: int) -> tuple[str, ...]:
    """The CSV header of a run in n dimensions (n = 2: the rectangle's columns)."""
    return ("t", *(f"{b}{j + 1}" for b in _BLOCKS for j in range(n)))


def axis_gains(gains, n: int) -> np.ndarray:
    """Gains as an (n, 4) array of ``(l_j1, l_j2, k_j1, k_j2)``, all > 0.

    ``gains`` is a :class:`~billiard_unfolding.Gains` (n = 2), one 4-tuple used for every
    axis, or n 4-tuples.
    """
    if isinstance(gains, Gains):
        if n != 2:
            raise ValueError(f"a Gains object holds 2 axes; this table has {n}: give {n} rows (l1, l2, k1, k2)")
        return np.array([gains.axis(j) for j in range(2)])
    if has_bool(gains):
        raise ValueError(f"gains must be numbers > 0, got {gains!r} (a boolean is not a number)")
    g = np.asarray(gains, dtype=float)
    if g.shape == (4,):
        g = np.tile(g, (n, 1))
    if g.shape != (n, 4):
        raise ValueError(f"gains must be 4 numbers (l1, l2, k1, k2) or {n} rows of them, got shape {g.shape}")
    for j in range(n):
        for name, v in zip(("l1", "l2", "k1", "k2"), g[j], strict=True):
            positive(f"gain {name} of axis {j + 1}", v)
    return g


@dataclass(frozen=True)
class ShapeScenario:
    """A closed-loop run on a reflection table with a free-ball (or any smooth) reference.

    Parameters
    ----------
    table : a :class:`~billiard_unfolding.shapes.ReflectionTable` (a rectangle
        :class:`~billiard_unfolding.Table` is converted by :func:`as_shape`).
    reference_start : the reference's start, a point of P (its copy is the identity).
    reference_velocity : its velocity; ``y_inf(t) = reference_start + reference_velocity t``.
    gains : see :func:`axis_gains` (default: all 1).
    q0, dq0 : the ball in P.  copy0 : the edge word of its initial copy
        (:meth:`ReflectionTable.copy_of_word`; ``()`` is P itself).
    qhat0, vhat0 : the observer (unfolded).  horizon, points : the grid ``linspace(0, T, N)``.
    reference_fn : instead of the free ball, any smooth unfolded reference: ``f(t)`` returns
        the n components of ``y_inf(t)``, written with CasADi's functions (``casadi.sin``,
        ``+``, ``*``, ...), which work on arrays and on symbols; its derivatives are taken
        symbolically.  Then ``reference_start`` and ``reference_velocity`` stay ``None``;
        only the hybrid model runs it (the closed form needs the free ball).
    """

    table: ReflectionTable
    reference_start: np.ndarray | None = None
    reference_velocity: np.ndarray | None = None
    gains: object = 1.0
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    copy0: tuple[int, ...] = ()
    qhat0: np.ndarray | None = None
    vhat0: np.ndarray | None = None
    horizon: float = 100.0
    points: int = 1001
    reference_fn: Callable | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "table", as_shape(self.table))
        n = self.table.dim
        zero = np.zeros(n)
        if self.reference_fn is None:
            if self.reference_start is None or self.reference_velocity is None:
                raise ValueError("give reference_start and reference_velocity (a free ball) or reference_fn")
            set_(self, "reference_start", self.table.check_in_table(
                "reference start", finite_vector("reference start", self.reference_start, n)))
            set_(self, "reference_velocity", finite_vector("reference velocity", self.reference_velocity, n))
        else:
            if self.reference_start is not None or self.reference_velocity is not None:
                raise ValueError("reference_fn replaces reference_start and reference_velocity: leave them None")
            if not callable(self.reference_fn):
                raise ValueError("reference_fn must be a function t -> n components of y_inf(t)")
            try:
                y0 = self.y_inf(np.zeros(1))[0]
            except (TypeError, ValueError) as exc:
                raise ValueError(f"reference_fn must return the {n} components of y_inf(t): {exc}") from None
            y0 = finite_vector("reference_fn(0)", y0, n)
            set_(self, "reference_start", self.table.fold(y0))
        g = self.gains
        if isinstance(g, (int, float)) and not isinstance(g, bool):
            g = [float(g)] * 4
        set_(self, "gains", axis_gains(g, n))
        q0 = self.reference_start if self.q0 is None else self.q0  # (fold of y_inf(0) for reference_fn)
        set_(self, "q0", self.table.check_in_table("initial ball position q0", finite_vector("q0", q0, n)))
        set_(self, "dq0", zero if self.dq0 is None else finite_vector("initial ball velocity dq0", self.dq0, n))
        set_(self, "qhat0", zero if self.qhat0 is None else finite_vector("observer qhat0", self.qhat0, n))
        set_(self, "vhat0", zero if self.vhat0 is None else finite_vector("observer vhat0", self.vhat0, n))
        set_(self, "copy0", tuple(int(i) for i in self.copy0))
        self.table.copy_of_word(self.copy0)  # validates the edge indices
        set_(self, "horizon", positive("horizon T", self.horizon))
        if isinstance(self.points, bool) or not float(self.points).is_integer() or self.points < 2:
            raise ValueError(f"points (output grid size) must be an integer >= 2, got {self.points!r}")
        set_(self, "points", int(self.points))

    @property
    def dim(self) -> int:
        return self.table.dim

    @cached_property
    def t(self) -> np.ndarray:
        t = np.linspace(0.0, self.horizon, self.points)
        t.setflags(write=False)
        return t

    @cached_property
    def copy(self) -> tuple[np.ndarray, np.ndarray]:
        """The initial copy ``(R0, c0)``."""
        return self.table.copy_of_word(self.copy0)

    @property
    def q0_inf(self) -> np.ndarray:
        return self.table.unfold(self.q0, self.copy)

    @property
    def dq0_inf(self) -> np.ndarray:
        return self.table.unfold_velocity(self.dq0, self.copy)

    def y_inf(self, t) -> np.ndarray:
        """The unfolded reference on the times ``t`` (shape ``t.shape + (n,)``)."""
        t = np.asarray(t, dtype=float)
        if self.reference_fn is not None:
            tt = t.reshape(-1)
            comps = self.reference_fn(tt)
            cols = [np.asarray(c, dtype=float) for c in comps]  # a CasADi DM becomes a column
            y = np.stack([np.broadcast_to(c.reshape(-1) if c.size == tt.size else c, tt.shape) for c in cols],
                         axis=-1)
            return y.reshape(*t.shape, self.dim)
        return self.reference_start + t[..., None] * self.reference_velocity

    def decay_rate(self) -> float:
        """``-max Re(lambda)`` over the error dynamics of every axis (Theorem 2)."""
        eig = np.concatenate([np.linalg.eigvals(error_dynamics_matrix(*row)) for row in self.gains])
        return float(-np.max(eig.real))

    def replace(self, **changes) -> ShapeScenario:
        return replace(self, **changes)


@dataclass(frozen=True)
class ShapeImpact:
    """One impact: time, edge name (or names joined by ``+`` at a vertex), velocity in P."""

    time: float
    edge: str
    v_before: tuple[float, ...]
    v_after: tuple[float, ...]


@dataclass(frozen=True)
class ShapeResult(RunErrors):
    """A run on a reflection table (arrays (N,) or (N, n); R (N, n, n), c (N, n) the copy)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_inf: np.ndarray
    dq_inf: np.ndarray
    y: np.ndarray
    y_inf: np.ndarray
    u: np.ndarray
    qhat: np.ndarray
    vhat: np.ndarray
    R: np.ndarray
    c: np.ndarray
    impacts: tuple[ShapeImpact, ...] = ()
    method: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf", "u", "qhat", "vhat", "R", "c"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def table_columns(self) -> np.ndarray:
        return np.column_stack([self.t, self.q, self.dq, self.q_inf, self.y, self.y_inf, self.u, self.qhat,
                                self.vhat])

    def save(self, path: str | Path) -> Path:
        """Write ``.csv`` (the columns :func:`csv_columns`) or ``.npz`` (every array)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".csv", ".npz"):
            raise ValueError(f"output path must end in .csv or .npz, got {path.name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        n = self.q.shape[1]
        if suffix == ".csv":
            np.savetxt(path, self.table_columns(), delimiter=",", header=",".join(csv_columns(n)),
                       comments="", fmt="%.17g")
        else:
            np.savez(path, **{k: getattr(self, k) for k in ("t", "q", "dq", "q_inf", "dq_inf", "y", "y_inf",
                                                          "u", "qhat", "vhat", "R", "c")},
                     impact_times=np.array([i.time for i in self.impacts]),
                     impact_edges=np.array([i.edge for i in self.impacts], dtype=str),
                     method=np.array(self.method))
        return path


def impacts_agree(a, b, atol: float = 1e-7) -> bool:
    """True if two impact lists agree: the same times to ``atol`` and, at each time, the same
    edges in any order (simultaneous reflections, at a vertex or a box edge, have no order)."""

    def clusters(imps):
        out = []
        for i in sorted(imps, key=lambda m: m.time):
            if out and i.time - out[-1][0] <= atol:
                out[-1][1].append(i.edge)
            else:
                out.append((i.time, [i.edge]))
        return [(t, sorted(e)) for t, e in out]

    ca, cb = clusters(a), clusters(b)
    return len(ca) == len(cb) and all(abs(x[0] - y[0]) <= atol and x[1] == y[1] for x, y in zip(ca, cb, strict=True))


def free_ball_impacts(table: ReflectionTable, q0, v, t_end: float) -> list[tuple[float, str]]:
    """Impacts ``(time, edge)`` of a free ball in P, by ray casting in P itself.

    Independent of the unfolding: from ``q``, the first edge the ray meets, the reflection
    law ``v -> v - 2 (n . v) n``, again.  At a vertex both edges are listed (same time) and
    the ball leaves as the straight continuation in P_inf (found with the fold).
    """
    q = np.asarray(q0, dtype=float).copy()
    v = np.asarray(v, dtype=float).copy()
    t, out = 0.0, []
    N, h = table.normals, table.offsets
    while True:
        vn = N @ v
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = np.where(vn > 1e-15, (h - N @ q) / vn, np.inf)
        dt = np.maximum(dt, 0.0)
        k = np.argsort(dt)
        first = dt[k[0]]
        if not np.isfinite(first) or t + first > t_end:
            return out
        t += first
        q = q + first * v
        hit = [i for i in k if dt[i] - first <= 1e-12 * (1 + first)]
        if len(hit) == 1:
            out.append((t, table.edge_names[hit[0]]))
            v = v - 2.0 * (N[hit[0]] @ v) * N[hit[0]]
            continue
        # a vertex: continue straight in the unfolded plane, reflecting about every mirror
        # through the vertex that the straight line crosses (the greedy fold of a point just past it)
        step = 1e-7 * table.scale / np.linalg.norm(v)
        p = q + step * v
        for _ in range(table.fold_bound + 2):
            viol = N @ p - h
            i = int(np.argmax(viol))
            if viol[i] <= 1e-12 * table.scale:
                break
            out.append((t, table.edge_names[i]))
            p = p - 2.0 * viol[i] * N[i]
            v = v - 2.0 * (N[i] @ v) * N[i]
        q = p - step * v


@dataclass(frozen=True)
class SampledShapeUnfolding:
    """A sampled trajectory of P unfolded: ``y_inf`` (N, n) and the copies ``R`` (N, n, n), ``c``."""

    t: np.ndarray
    y_inf: np.ndarray
    R: np.ndarray
    c: np.ndarray


def unfold_sampled_shape(table: ReflectionTable, t, y) -> SampledShapeUnfolding:
    """Unfold samples ``y_k`` of a trajectory in P (with elastic impacts) into P_inf.

    Each sample is placed in the copy among the current one and its neighbours across one
    edge (or two, at a vertex) that lands closest to the linear extrapolation of the two
    previous unfolded samples; the unfolded samples are then those of a C^1 curve when the
    sampling resolves the motion between impacts.
    """
    from .._validate import time_grid

    table = as_shape(table)
    t = time_grid("t (sample times)", t)
    try:
        y = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"y (sampled positions) must be (N, {table.dim}) numbers, got {y!r}") from None
    if y.ndim != 2 or y.shape[1] != table.dim or len(t) != len(y) or len(t) < 2:
        raise ValueError(f"y must be (N, {table.dim}) samples on the grid t (N >= 2), got {y.shape}")
    bad = np.nonzero(~np.all(np.isfinite(y), axis=1))[0]
    if bad.size:
        raise ValueError(f"y (sampled positions) must be finite; sample {int(bad[0])} is {y[bad[0]].tolist()}")
    out = np.nonzero(~table.contains(y, 1e-9 * table.scale))[0]
    if out.size:
        raise ValueError(f"y (sampled positions): sample {int(out[0])} = {y[out[0]].tolist()} lies outside the "
                         f"table {table!r} (samples must lie in P, up to 1e-9 of its diameter)")
    m = len(table.edge_names)
    g = table.identity()
    Y, Rs, cs = [table.unfold(y[0], g)], [g[0]], [g[1]]
    for k in range(1, len(t)):
        pred = Y[0] if k == 1 else Y[-1] + (Y[-1] - Y[-2]) * (t[k] - t[k - 1]) / (t[k - 1] - t[k - 2])
        cands = [g] + [table.compose(g, table.reflection(i)) for i in range(m)]
        cands += [table.compose(table.compose(g, table.reflection(i)), table.reflection(j))
                  for i in range(m) for j in range(m) if i != j]
        pts = [table.unfold(y[k], h) for h in cands]
        best = int(np.argmin([np.linalg.norm(p - pred) for p in pts]))
        g = cands[best]
        Y.append(pts[best])
        Rs.append(g[0])
        cs.append(g[1])
    return SampledShapeUnfolding(t, np.array(Y), np.array(Rs), np.array(cs))


#: the canonical run of each table (``simulate --shape NAME`` without options):
#: (parameters, reference start, reference velocity, q0, dq0)
EXAMPLES: dict[str, tuple] = {
    "equilateral": ((1.0,), (0.3, 0.2), (0.7, 0.3), (0.5, 0.5), (-0.4, 0.9)),
    "right-isosceles": ((1.0,), (0.2, 0.1), (0.6, 0.25), (0.5, 0.3), (0.0, 0.0)),
    "30-60-90": ((1.0,), (0.4, 0.2), (0.5, 0.4), (0.2, 0.5), (1.0, -0.3)),
    "box": ((1.0, 0.7, 0.5), (0.2, 0.3, 0.1), (0.5, 0.3, 0.35), (0.6, 0.1, 0.4), (0.0, 0.2, -0.5)),
}


def shape_example(shape: str, **changes) -> ShapeScenario:
    """The canonical closed-loop run on ``shape`` (a key of :data:`EXAMPLES`): a free-ball
    reference, all gains 1 (as the paper's example), observer at 0, T = 100 s.

    Examples
    --------
    >>> s = shape_example("30-60-90")
    >>> s.table, s.q0.tolist()
    (Triangle306090(1.0), [0.2, 0.5])
    """
    from .geometry import make_shape

    if shape not in EXAMPLES:
        raise ValueError(f"shape must be one of {', '.join(EXAMPLES)}, got {shape!r}")
    params, y0, v, q0, dq0 = EXAMPLES[shape]
    base = {"table": make_shape(shape, *params), "reference_start": y0, "reference_velocity": v,
            "q0": q0, "dq0": dq0}
    base.update(changes)
    return ShapeScenario(**base)
