"""Admissible references (Definition 1) and their unfolding into P_inf (Section 3).

A reference is known to the controller in unfolded form ``y_inf(t)`` with its first two
derivatives; ``y(t)`` in the table is its fold.  Three ways to get one:

* :class:`FreeBallReference` - an unforced ball in P (the paper's Section 5 example):
  ``y_inf(t) = y0 + v t`` in closed form, with analytic impact times;
* :class:`UnfoldedReference` - any admissible reference given directly in unfolded form
  by callables for ``y_inf``, ``dy_inf`` and ``ddy_inf``;
* :func:`unfold_sampled` - the Section 3 construction applied to a sampled in-table
  trajectory: it returns ``y_inf`` with the impact times and walls.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ._validate import finite_vector
from .tables import Box, ReflectionTable, Table  # noqa: F401 (the doctests use Table)

__all__ = [
    "FreeBallReference",
    "Reference",
    "SampledUnfolding",
    "UnfoldedReference",
    "free_ball_impacts",
    "impacts_agree",
    "unfold_sampled",
    "wall_name",
]


def wall_name(axis: int, side: int) -> str:
    """Edge name (``'L'``, ``'R'``, ``'B'``, ``'T'``) of the rectangle's ``q_axis = side * L_axis``."""
    return (("L", "R"), ("B", "T"))[axis][side]


class Reference:
    """Base class: an admissible reference known in unfolded form.

    Subclasses provide :meth:`y_inf`, :meth:`dy_inf`, :meth:`ddy_inf` on numpy times and
    :meth:`symbolic` on a CasADi time symbol (used inside the hybrid model's DAE).
    """

    table: ReflectionTable

    @property
    def dim(self) -> int:
        return self.table.dim

    def y_inf(self, t) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def dy_inf(self, t) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def ddy_inf(self, t) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def symbolic(self, t: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:  # pragma: no cover
        raise NotImplementedError

    def y(self, t) -> np.ndarray:
        """The reference in the table P: the fold of :meth:`y_inf`."""
        return self.table.fold(self.y_inf(t))

    def dy(self, t) -> np.ndarray:
        """The reference velocity in P."""
        return self.table.fold_velocity(self.y_inf(t), self.dy_inf(t))


@dataclass(frozen=True)
class FreeBallReference(Reference):
    """An unforced ball in P that starts at ``start`` with velocity ``velocity``.

    Its unfolding is the straight line ``y_inf(t) = start + velocity * t``.

    Examples
    --------
    >>> ref = FreeBallReference(Table(3, 1), start=[1, 0], velocity=[1, 0.2])
    >>> ref.y_inf(5.0).tolist()
    [6.0, 1.0]
    >>> [(round(t, 6), w) for t, w in ref.impacts(6.0)]
    [(2.0, 'R'), (5.0, 'L'), (5.0, 'T')]
    """

    table: ReflectionTable
    start: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.table, ReflectionTable):
            raise ValueError(f"table must be a table of billiard_unfolding.tables, got {type(self.table).__name__}")
        n = self.table.dim
        start = finite_vector("reference start", self.start, n)
        object.__setattr__(self, "start", self.table.check_in_table("reference start", start))
        object.__setattr__(self, "velocity", finite_vector("reference velocity", self.velocity, n))

    def y_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim == 1:  # (computed axis by axis over the grid, the fast order: the same values)
            return (self.start[:, None] + self.velocity[:, None] * t).T
        t = t[..., None]
        return self.start + self.velocity * t

    def dy_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim == 1:
            return np.repeat(self.velocity[:, None], t.size, axis=1).T
        t = t[..., None]
        return np.broadcast_to(self.velocity, (*t.shape[:-1], self.dim)).copy()

    def ddy_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)[..., None]
        return np.zeros((*t.shape[:-1], self.dim))

    def symbolic(self, t):
        y = ca.DM(self.start) + ca.DM(self.velocity) * t
        return y, ca.DM(self.velocity) + 0 * t, ca.DM.zeros(self.dim) + 0 * t

    def impacts(self, t_end: float) -> list[tuple[float, str]]:
        """Impacts ``(time, edge)`` in ``(0, t_end]``, in time order (then face order).

        On a box, analytically: the line crosses ``q_inf_j = k L_j`` at
        ``t = (k L_j - y0_j) / v_j``; in P that is the face ``q_j = 0`` for even k and
        ``q_j = L_j`` for odd k.  A corner hit gives one entry per face, at the same time.
        On the other tables: :func:`free_ball_impacts` (ray casting in P).
        """
        if not isinstance(self.table, Box):
            return [(t, e) for t, e in free_ball_impacts(self.table, self.start, self.velocity, t_end) if t > 0.0]
        names = self.table.edge_names
        out: list[tuple[float, str]] = []
        for axis in range(self.dim):
            v, y0, L = self.velocity[axis], self.start[axis], self.table.lengths[axis]
            if v == 0.0:
                continue
            y_end = y0 + v * t_end
            lo, hi = sorted((y0, y_end))
            k = np.arange(np.ceil(lo / L), np.floor(hi / L) + 1)
            times = (k * L - y0) / v
            for kk, tt in zip(k, times, strict=True):
                if 0.0 < tt <= t_end:
                    out.append((float(tt), names[2 * axis + int(kk) % 2]))
        return sorted(out, key=lambda p: (p[0], names.index(p[1])))


@dataclass(frozen=True)
class UnfoldedReference(Reference):
    """A reference given in unfolded form by three callables of time.

    Each callable maps a time to two numbers.  So that the hybrid model can evaluate it
    inside its DAE, write them with operations that CasADi symbols support
    (``+ - * /``, ``**`` and the functions of ``casadi`` or ``numpy`` such as ``sin``).

    Examples
    --------
    >>> import numpy as np
    >>> ref = UnfoldedReference(Table(3, 1), lambda t: [np.cos(t) + 1, t],
    ...                         lambda t: [-np.sin(t), 1], lambda t: [-np.cos(t), 0])
    >>> ref.y_inf(0.0).tolist(), ref.y(0.0).tolist()
    ([2.0, 0.0], [2.0, 0.0])
    """

    table: ReflectionTable
    y_inf_fn: Callable = field(repr=False)
    dy_inf_fn: Callable = field(repr=False)
    ddy_inf_fn: Callable = field(repr=False)

    @classmethod
    def from_position(cls, table: ReflectionTable, y_inf_fn: Callable) -> UnfoldedReference:
        """The reference ``y_inf(t) = y_inf_fn(t)`` with its derivatives taken symbolically.

        ``y_inf_fn`` returns the n components, written with CasADi's operations (``casadi.sin``,
        ``+``, ``*``, ...), which work on numbers and on symbols.

        Examples
        --------
        >>> import casadi as ca
        >>> ref = UnfoldedReference.from_position(Table(3, 1), lambda t: [ca.cos(t) + 1, t * t])
        >>> ref.dy_inf(1.0).round(6).tolist(), ref.ddy_inf(1.0).round(6).tolist()
        ([-0.841471, 2.0], [-0.540302, 2.0])
        """
        if not callable(y_inf_fn):
            raise ValueError("the reference must be a function t -> n components of y_inf(t)")
        tau = ca.SX.sym("t")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", FutureWarning)  # casadi's numpy-dispatch notice
                y = ca.vertcat(*[ca.SX(c) for c in y_inf_fn(tau)])
        except (TypeError, ValueError, NotImplementedError, RuntimeError) as exc:
            raise ValueError(f"the reference must return the {table.dim} components of y_inf(t), written with "
                             f"CasADi's operations: {exc}") from None
        if y.numel() != table.dim:
            raise ValueError(f"the reference must return the {table.dim} components of y_inf(t), got {y.numel()}")
        dy = ca.jacobian(y, tau)
        f = ca.Function("reference", [tau], [y, dy, ca.jacobian(dy, tau)])
        return cls(table, y_inf_fn, lambda t: f(t)[1], lambda t: f(t)[2])

    def _eval(self, fn: Callable, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        n = self.table.dim
        vals = np.array([np.asarray(fn(tt), dtype=float).reshape(n) for tt in t.reshape(-1)])
        return vals.reshape((*t.shape, n))

    def y_inf(self, t) -> np.ndarray:
        return self._eval(self.y_inf_fn, t)

    def dy_inf(self, t) -> np.ndarray:
        return self._eval(self.dy_inf_fn, t)

    def ddy_inf(self, t) -> np.ndarray:
        return self._eval(self.ddy_inf_fn, t)

    def symbolic(self, t):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # casadi's numpy-dispatch notice
            out = []
            for fn in (self.y_inf_fn, self.dy_inf_fn, self.ddy_inf_fn):
                v = fn(t)
                if isinstance(v, (ca.SX, ca.MX, ca.DM)):
                    out.append(ca.SX(v) + 0 * t)
                else:
                    out.append(ca.vertcat(*[ca.SX(v[j]) for j in range(self.table.dim)]) + 0 * t)
        return tuple(out)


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
class SampledUnfolding:
    """Result of :func:`unfold_sampled`.

    Attributes
    ----------
    t : (N,) sample times.
    y_inf : (N, n) unfolded samples.
    R, c : (N, n, n) and (N, n): the copy ``(R, c)`` of each sample (``y_inf = R y + c``).
    copies : (N, n) the copy index of each sample on a box, else None.
    impact_times : (M,) impact times, by linear interpolation to the edge.
    impact_edges : tuple of M edge names.
    """

    t: np.ndarray
    y_inf: np.ndarray
    R: np.ndarray
    c: np.ndarray
    copies: np.ndarray | None
    impact_times: np.ndarray
    impact_edges: tuple[str, ...]


def _check_samples(table: ReflectionTable, t, y, dy):
    n = table.dim
    t = np.asarray(t, dtype=float).reshape(-1)
    try:
        y = np.asarray(y, dtype=float).reshape(-1, n)
    except ValueError:
        raise ValueError(f"y must be samples of {n} coordinates, got shape {np.shape(y)}") from None
    if t.size != y.shape[0] or t.size < 2:
        raise ValueError(f"t and y must have the same number of samples, at least 2; got {t.size} times and "
                         f"{y.shape[0]} positions")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t (sample times) must be finite; entry {int(np.nonzero(~np.isfinite(t))[0][0])} is not")
    if np.any(np.diff(t) <= 0):
        k = int(np.nonzero(np.diff(t) <= 0)[0][0])
        raise ValueError(f"t (sample times) must be strictly increasing; entry {k + 1} ({t[k + 1]}) is not after "
                         f"entry {k} ({t[k]})")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"y (sampled reference) must be finite; sample "
                         f"{int(np.nonzero(~np.all(np.isfinite(y), axis=1))[0][0])} is not")
    for k in range(len(y)):
        if not bool(table.contains(y[k], 1e-9 * table.scale)):
            raise ValueError(f"y (sampled reference) sample {k} = {y[k].tolist()} lies outside the table {table!r}")
    if dy is not None:
        dy = np.asarray(dy, dtype=float).reshape(-1, n)
        if dy.shape != y.shape:
            raise ValueError(f"dy must have the same shape as y, {y.shape}; got {dy.shape}")
        if not np.all(np.isfinite(dy)):
            raise ValueError(f"dy (sampled velocities) must be finite; sample "
                             f"{int(np.nonzero(~np.all(np.isfinite(dy), axis=1))[0][0])} is not")
    return t, y, dy


def unfold_sampled(table: ReflectionTable, t, y, dy=None) -> SampledUnfolding:
    """Unfold a sampled in-table trajectory into P_inf (Section 3's construction).

    The first sample is placed in P itself (P00, Theorem 1).  On a box, at each later
    sample and for each axis, the copy index moves to whichever of the copies ``j - 1, j, j + 1`` puts the
    sample nearest to a prediction of it: ``y_inf[k-1] + dy_inf[k-1] dt`` when velocities
    ``dy`` (in P) are given, else the linear extrapolation of the last two unfolded samples.
    Every change of copy is an impact with the edge between the copies, located in time by
    linear interpolation.  The sampling must be fine enough that a sample does not cross
    more than one edge per axis and that the prediction error stays below the distance of
    the sample to the edge it just passed.

    On the other tables each sample is placed in the copy, among the current one and its
    neighbours across one edge (or two, at a vertex), that lands closest to that prediction.

    Examples
    --------
    >>> tab = Table(3, 1)
    >>> ref = FreeBallReference(tab, [1, 0], [1, 0.3])
    >>> ts = np.linspace(0, 10, 401)
    >>> u = unfold_sampled(tab, ts, ref.y(ts))
    >>> bool(np.allclose(u.y_inf, ref.y_inf(ts))), u.impact_edges[:3]
    (True, ('R', 'T', 'L'))
    """
    if not isinstance(table, ReflectionTable):
        raise ValueError(f"table must be a table of billiard_unfolding.tables, got {type(table).__name__}")
    t, y, dy = _check_samples(table, t, y, dy)
    if isinstance(table, Box):
        table.check_in_table("y (sampled reference)", y, tol=1e-9)  # the samples as given, not clipped
        return _unfold_box(table, t, y, dy)
    return _unfold_reflections(table, t, y, dy)


def _unfold_box(table: Box, t, y, dy) -> SampledUnfolding:
    L = table.lengths
    n, dim = t.size, table.dim
    names = table.edge_names
    copies = np.zeros((n, dim), dtype=int)
    y_inf = np.empty((n, dim))
    y_inf[0] = y[0]
    dy_inf_prev = None if dy is None else dy[0].copy()
    times: list[float] = []
    walls: list[str] = []
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        if dy is not None:
            pred = y_inf[k - 1] + dy_inf_prev * dt
        elif k >= 2:
            pred = y_inf[k - 1] + (y_inf[k - 1] - y_inf[k - 2]) * dt / (t[k - 1] - t[k - 2])
        else:
            pred = y_inf[k - 1]
        for ax in range(dim):
            j0 = copies[k - 1, ax]
            cands = np.array([j0, j0 - 1, j0 + 1])  # ties (no prediction yet) keep the copy
            vals = np.where(cands % 2 == 1, (cands + 1) * L[ax] - y[k, ax], cands * L[ax] + y[k, ax])
            i = int(np.argmin(np.abs(vals - pred[ax])))
            copies[k, ax] = cands[i]
            y_inf[k, ax] = vals[i]
            if cands[i] != j0:
                b = max(cands[i], j0) * L[ax]
                a0, a1 = y_inf[k - 1, ax], y_inf[k, ax]
                frac = 0.0 if a1 == a0 else (b - a0) / (a1 - a0)
                times.append(float(t[k - 1] + np.clip(frac, 0.0, 1.0) * dt))
                walls.append(names[2 * ax + round(b / L[ax]) % 2])
        if dy is not None:
            dy_inf_prev = np.where(copies[k] % 2 == 1, -1.0, 1.0) * dy[k]
    order = np.argsort(times, kind="stable")
    s = np.where(copies % 2 == 1, -1.0, 1.0)
    return SampledUnfolding(
        t=t,
        y_inf=y_inf,
        R=s[:, :, None] * np.eye(dim),
        c=y_inf - s * y,
        copies=copies,
        impact_times=np.asarray(times)[order],
        impact_edges=tuple(walls[i] for i in order),
    )


def _unfold_reflections(table: ReflectionTable, t, y, dy) -> SampledUnfolding:
    m = len(table.edge_names)
    N, h = table.normals, table.offsets
    g = table.identity()
    Y, Rs, cs = [table.place(y[0], g)], [g[0]], [g[1]]
    times: list[float] = []
    edges: list[str] = []
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        if dy is not None:
            pred = Y[-1] + table.place_velocity(dy[k - 1], g) * dt
        elif k >= 2:
            pred = Y[-1] + (Y[-1] - Y[-2]) * dt / (t[k - 1] - t[k - 2])
        else:
            pred = Y[-1]
        words = [()] + [(i,) for i in range(m)] + [(i, j) for i in range(m) for j in range(m) if i != j]
        cands = [table.compose(g, table.copy_of_word(w)) if w else g for w in words]
        pts = [table.place(y[k], cand) for cand in cands]
        best = int(np.argmin([np.linalg.norm(p - pred) for p in pts]))
        if words[best]:
            # the crossing of the first mirror, by linear interpolation of its signed distance
            i = words[best][0]
            before = N[i] @ (g[0].T @ (Y[-1] - g[1])) - h[i]
            after = N[i] @ (g[0].T @ (pts[best] - g[1])) - h[i]
            frac = 0.0 if after == before else float(np.clip(-before / (after - before), 0.0, 1.0))
            for e in words[best]:
                times.append(float(t[k - 1] + frac * dt))
                edges.append(table.edge_names[e])
        g = cands[best]
        Y.append(pts[best])
        Rs.append(g[0])
        cs.append(g[1])
    return SampledUnfolding(t, np.array(Y), np.array(Rs), np.array(cs), None, np.asarray(times), tuple(edges))
