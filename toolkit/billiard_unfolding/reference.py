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
from .table import Table

__all__ = [
    "FreeBallReference",
    "Reference",
    "SampledUnfolding",
    "UnfoldedReference",
    "unfold_sampled",
    "wall_name",
]


def wall_name(axis: int, side: int) -> str:
    """Edge name (``'R'``, ``'T'``, ``'L'``, ``'B'``) of ``q_axis = side * L_axis``."""
    return (("L", "R"), ("B", "T"))[axis][side]


class Reference:
    """Base class: an admissible reference known in unfolded form.

    Subclasses provide :meth:`y_inf`, :meth:`dy_inf`, :meth:`ddy_inf` on numpy times and
    :meth:`symbolic` on a CasADi time symbol (used inside the hybrid model's DAE).
    """

    table: Table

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
    [(2.0, 'R'), (5.0, 'T'), (5.0, 'L')]
    """

    table: Table
    start: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        start = finite_vector("reference start", self.start, 2)
        object.__setattr__(self, "start", self.table.check_in_table("reference start", start))
        object.__setattr__(self, "velocity", finite_vector("reference velocity", self.velocity, 2))

    def y_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)[..., None]
        return self.start + self.velocity * t

    def dy_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)[..., None]
        return np.broadcast_to(self.velocity, (*t.shape[:-1], 2)).copy()

    def ddy_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)[..., None]
        return np.zeros((*t.shape[:-1], 2))

    def symbolic(self, t):
        y = ca.DM(self.start) + ca.DM(self.velocity) * t
        return y, ca.DM(self.velocity) + 0 * t, ca.DM.zeros(2) + 0 * t

    def impacts(self, t_end: float) -> list[tuple[float, str]]:
        """Analytic impacts ``(time, wall)`` in ``(0, t_end]``, in time order.

        The line crosses ``q_inf_j = k L_j`` at ``t = (k L_j - y0_j) / v_j``; in P that is
        the edge ``q_j = 0`` for even k and ``q_j = L_j`` for odd k.  A corner hit gives two
        entries with the same time.
        """
        out: list[tuple[float, str]] = []
        for axis in (0, 1):
            v, y0, L = self.velocity[axis], self.start[axis], self.table.lengths[axis]
            if v == 0.0:
                continue
            y_end = y0 + v * t_end
            lo, hi = sorted((y0, y_end))
            k = np.arange(np.ceil(lo / L), np.floor(hi / L) + 1)
            times = (k * L - y0) / v
            for kk, tt in zip(k, times, strict=True):
                if 0.0 < tt <= t_end:
                    out.append((float(tt), wall_name(axis, int(kk) % 2)))
        return sorted(out, key=lambda p: (p[0], "RTLB".index(p[1])))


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

    table: Table
    y_inf_fn: Callable = field(repr=False)
    dy_inf_fn: Callable = field(repr=False)
    ddy_inf_fn: Callable = field(repr=False)

    def _eval(self, fn: Callable, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        vals = np.array([np.asarray(fn(tt), dtype=float).reshape(2) for tt in t.reshape(-1)])
        return vals.reshape((*t.shape, 2))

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
                out.append(ca.vertcat(*[ca.SX(v[0]), ca.SX(v[1])]) + 0 * t)
        return tuple(out)


@dataclass(frozen=True)
class SampledUnfolding:
    """Result of :func:`unfold_sampled`.

    Attributes
    ----------
    t : (N,) sample times.
    y_inf : (N, 2) unfolded samples.
    copies : (N, 2) copy index of each sample.
    impact_times : (M,) impact times, by linear interpolation of ``y_inf`` to the edge.
    impact_walls : tuple of M edge names.
    """

    t: np.ndarray
    y_inf: np.ndarray
    copies: np.ndarray
    impact_times: np.ndarray
    impact_walls: tuple[str, ...]


def unfold_sampled(table: Table, t, y, dy=None) -> SampledUnfolding:
    """Unfold a sampled in-table trajectory into P_inf (Section 3's construction).

    The first sample is placed in P00 (Theorem 1).  At each later sample, and for each
    axis, the copy index moves to whichever of the copies ``j - 1, j, j + 1`` puts the
    sample nearest to a prediction of it: ``y_inf[k-1] + dy_inf[k-1] dt`` when velocities
    ``dy`` (in P) are given, else the linear extrapolation of the last two unfolded samples.
    Every change of copy is an impact with the edge between the copies, located in time by
    linear interpolation.  The sampling must be fine enough that a sample does not cross
    more than one edge per axis and that the prediction error stays below the distance of
    the sample to the edge it just passed.

    Examples
    --------
    >>> tab = Table(3, 1)
    >>> ref = FreeBallReference(tab, [1, 0], [1, 0.3])
    >>> ts = np.linspace(0, 10, 401)
    >>> u = unfold_sampled(tab, ts, ref.y(ts))
    >>> bool(np.allclose(u.y_inf, ref.y_inf(ts))), u.impact_walls[:3]
    (True, ('R', 'T', 'L'))
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1, 2)
    if t.size != y.shape[0] or t.size < 2:
        raise ValueError(f"t and y must have the same number of samples, at least 2; got {t.size} times and "
                         f"{y.shape[0]} positions")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t (sample times) must be finite; entry {int(np.nonzero(~np.isfinite(t))[0][0])} is not")
    if np.any(np.diff(t) <= 0):
        i = int(np.nonzero(np.diff(t) <= 0)[0][0])
        raise ValueError(f"t (sample times) must be strictly increasing; entry {i + 1} ({t[i + 1]}) is not after "
                         f"entry {i} ({t[i]})")
    table.check_in_table("y (sampled reference)", y, tol=1e-9)
    if dy is not None:
        dy = np.asarray(dy, dtype=float).reshape(-1, 2)
        if dy.shape != y.shape:
            raise ValueError(f"dy must have the same shape as y, {y.shape}; got {dy.shape}")
        if not np.all(np.isfinite(dy)):
            raise ValueError(f"dy (sampled velocities) must be finite; sample "
                             f"{int(np.nonzero(~np.all(np.isfinite(dy), axis=1))[0][0])} is not")
    L = table.lengths
    n = t.size
    copies = np.zeros((n, 2), dtype=int)
    y_inf = np.empty((n, 2))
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
        for ax in (0, 1):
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
                walls.append(wall_name(ax, round(b / L[ax]) % 2))
        if dy is not None:
            dy_inf_prev = np.where(copies[k] % 2 == 1, -1.0, 1.0) * dy[k]
    order = np.argsort(times, kind="stable")
    return SampledUnfolding(
        t=t,
        y_inf=y_inf,
        copies=copies,
        impact_times=np.asarray(times)[order],
        impact_walls=tuple(walls[i] for i in order),
    )
