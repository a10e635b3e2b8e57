"""The numbers behind the paper's figures (no drawing here; see ``plotting.py``).

* :func:`reflection_example` - Fig. 1: one free-ball impact from the hybrid plant, with
  the angles of incidence and reflection measured from the edge normal.
* :func:`unfold_line` - Figs. 2-4: a straight line in ``P_inf`` (a free ball), its impact
  sequence, the copies of the table it crosses with the paper's labels ``A, B, C, ...``,
  the reflected reference frames, the folded path in P segment by segment, and its
  pieces translated into the four-billiards table ``P4``.
* :func:`torus_map` - Fig. 5: the torus map (5) (from :mod:`billiard_unfolding.torus`
  when that module exists, else the same formula here).
* :func:`decay_fit` and :func:`error_polynomial_power` - Fig. 6: the decay rate of an error
  signal measured on its envelope, and the polynomial factor ``t^m`` that repeated
  closed-loop eigenvalues put in front of ``exp(-rate t)``.

The tables beyond the rectangle (the figures ``reproduce --set shapes`` draws):
:func:`line_unfolding` (a straight line of the tiling and its fold), :func:`torus_curve`
(the torus of the lattice) and :func:`tracking_study` (hybrid and closed-form runs with
their decay rate).
"""

from __future__ import annotations

import itertools
import string
from dataclasses import dataclass, field

import numpy as np

from ._validate import finite_vector, positive
from .controller import Gains
from .reference import FreeBallReference, free_ball_impacts
from .scenario import Scenario
from .tables import ReflectionTable, Table
from .torus import torus_map as _generic_torus_map

__all__ = [
    "LINES",
    "TRACKING_GAINS",
    "TRIANGLES",
    "LineUnfolding",
    "Reflection",
    "copy_frame",
    "decay_fit",
    "error_polynomial_power",
    "line_unfolding",
    "reflection_example",
    "shape_lines",
    "shape_table",
    "torus_curve",
    "torus_implicit",
    "torus_map",
    "torus_radii",
    "tracking_report",
    "tracking_study",
    "unfold_line",
]

Copy = tuple[int, int]


# --------------------------------------------------------------------- Fig. 1
@dataclass(frozen=True)
class Reflection:
    """One impact of a free ball (Fig. 1).

    Attributes
    ----------
    q : (N, 2) positions of the ball in P on the grid ``t``.
    point : impact point on the edge.  edge : edge name.  time : impact time.
    v_before, v_after : velocity just before / after the impact (from the hybrid model).
    normal : inward unit normal of the edge.
    incidence, reflection : angles (degrees) of ``-v_before`` and ``v_after`` with the normal.
    """

    table: Table
    t: np.ndarray
    q: np.ndarray
    time: float
    edge: str
    point: np.ndarray
    v_before: np.ndarray
    v_after: np.ndarray
    normal: np.ndarray
    incidence: float
    reflection: float


_NORMALS = {"R": (-1.0, 0.0), "L": (1.0, 0.0), "T": (0.0, -1.0), "B": (0.0, 1.0)}


def _angle_to(v, n) -> float:
    v = np.asarray(v, dtype=float)
    c = abs(float(v @ n)) / float(np.linalg.norm(v))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def reflection_example(table: Table | None = None, q0=(0.5, 0.1), dq0=(1.0, 0.6), t_end: float = 2.4,
                       points: int = 241) -> Reflection:
    """Run the plant (1) unforced and return its first impact (Fig. 1).

    Examples
    --------
    >>> r = reflection_example()
    >>> r.edge, round(r.time, 9), round(r.incidence - r.reflection, 9)
    ('T', 1.5, 0.0)
    """
    from .hybrid import simulate_plant

    table = table or Table(3.0, 1.0)
    t = np.linspace(0.0, positive("t_end", t_end), int(points))
    run = simulate_plant(table, q0, dq0, t)
    if not run.impacts:
        raise ValueError(f"the ball from q0={list(q0)} with dq0={list(dq0)} hits no edge before "
                         f"t_end={t_end}; lengthen t_end")
    imp = run.impacts[0]
    if len(run.impacts) > 1 and run.impacts[1].time - imp.time < 1e-9:
        raise ValueError("the first impact is a corner hit; choose another q0 / dq0")
    vb, va = np.array(imp.v_before), np.array(imp.v_after)
    n = np.array(_NORMALS[imp.edge])
    point = np.asarray(q0, dtype=float) + vb * imp.time  # free flight up to the impact
    return Reflection(table, t, run.q, float(imp.time), imp.edge, point, vb, va, n,
                      _angle_to(vb, n), _angle_to(va, n))


# ------------------------------------------------------------------ Figs. 2-4
def copy_frame(table: Table, copy: Copy) -> tuple[np.ndarray, np.ndarray, int]:
    """The reference frame of P (origin at its bottom-left corner) carried into ``copy``.

    Returns ``(origin, axes, handedness)``: ``axes`` rows are the images of ``e1``, ``e2``
    and ``handedness`` is +1 where the frame keeps the orientation of P's, -1 where it is
    mirrored (an odd number of reflections).

    >>> o, ax, h = copy_frame(Table(3, 1), (1, 0))
    >>> o.tolist(), ax.tolist(), h
    ([6.0, 0.0], [[-1.0, 0.0], [0.0, 1.0]], -1)
    """
    origin = table.unfold([0.0, 0.0], copy)
    s = table.unfold_velocity([1.0, 1.0], copy)
    return origin, np.diag(s), int(s[0] * s[1])


@dataclass(frozen=True)
class LineUnfolding:
    """A straight line ``y_inf(t) = start + velocity t``, ``0 <= t <= t_end``, unfolded.

    Attributes
    ----------
    impacts : ``((time, wall), ...)`` from :meth:`FreeBallReference.impacts`.
    breaks : ``(0, t_1, ..., t_n, t_end)``.
    copies : the copy ``(j1, j2)`` of each of the ``n + 1`` pieces, in order.
    labels : ``{copy: letter}``: the visited copies in order get ``A, B, C, ...``; when
        exactly one cell of ``P4`` (copies with indices 0 or 1) is not visited it gets
        ``D`` "for completeness", as in the paper.
    """

    table: Table
    start: np.ndarray
    velocity: np.ndarray
    t_end: float
    impacts: tuple[tuple[float, str], ...]
    breaks: np.ndarray
    copies: tuple[Copy, ...]
    labels: dict = field(default_factory=dict)

    @property
    def parameters(self) -> dict:
        """The line's data as the figures' reports list them: table, start, velocity, t_end."""
        return {"table": (self.table.L1, self.table.L2), "start": self.start.tolist(),
                "velocity": self.velocity.tolist(), "t_end": self.t_end}

    @property
    def reference(self) -> FreeBallReference:
        return FreeBallReference(self.table, self.start, self.velocity)

    def y_inf(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)[..., None]
        return self.start + self.velocity * t

    @property
    def walls(self) -> str:
        """The impact sequence (edges of P) as a string, e.g. ``'RTLBR'``."""
        return "".join(w for _, w in self.impacts)

    def segments_inf(self) -> list[np.ndarray]:
        """The pieces of the straight line in each copy: list of (2, 2) [start, end]."""
        b = self.breaks
        return [self.y_inf(b[k : k + 2]) for k in range(len(b) - 1)]

    def segments_in_table(self) -> list[np.ndarray]:
        """The folded path in P, one (2, 2) segment per flow interval (Fig. 3)."""
        return [self.table.fold(s) for s in self.segments_inf()]

    def folded_into(self, k: int) -> list[np.ndarray]:
        """The line from the entry into the ``k``-th copy to ``t_end``, folded into that copy.

        Copy 0 (A) gets the whole path in P (``n + 1`` segments), the last copy one segment:
        the unfolding of Section 2.1 read backwards.
        """
        c = self.copies[k]
        return [self.table.unfold(s, c) for s in self.segments_in_table()[k:]]

    def four_table(self) -> tuple[list[np.ndarray], list[tuple[np.ndarray, np.ndarray, int]]]:
        """The line mapped into ``P4`` by ``mod(q_inf, 2L)`` (Fig. 4).

        Returns ``(pieces, jumps)``: pieces are (2, 2) segments inside ``P4``; each jump is
        ``(exit point, entry point, axis)`` where the line leaves ``P4`` and reappears on the
        opposite edge.
        """
        L2 = 2.0 * self.table.lengths
        cuts = []
        for ax in (0, 1):
            v, y0 = self.velocity[ax], self.start[ax]
            if v == 0.0:
                continue
            y1 = y0 + v * self.t_end
            lo, hi = sorted((y0, y1))
            for m in np.arange(np.floor(lo / L2[ax]) + 1, np.ceil(hi / L2[ax])):
                cuts.append(((m * L2[ax] - y0) / v, ax))
        cuts.sort()
        times = [0.0] + [c for c, _ in cuts] + [self.t_end]
        pieces, offsets = [], []
        for a, b in itertools.pairwise(times):
            off = L2 * np.floor(self.y_inf(0.5 * (a + b)) / L2)
            offsets.append(off)
            pieces.append(self.y_inf([a, b]) - off)
        jumps = [(self.y_inf(tc) - offsets[i], self.y_inf(tc) - offsets[i + 1], ax)
                 for i, (tc, ax) in enumerate(cuts)]
        return pieces, jumps

    def four_translations(self) -> dict:
        """``{label: (target label, translation)}`` for the copies outside ``P4`` (Section 4)."""
        L = self.table.lengths
        out = {}
        for c in dict.fromkeys(self.copies):
            tgt = (c[0] % 2, c[1] % 2)
            if tgt != c:
                shift = -2.0 * L * (np.array(c) // 2) + 0.0
                out[self.labels[c]] = (self.labels.get(tgt, str(tgt)), shift)
        return out


def _labels(copies: list[Copy]) -> dict:
    letters = iter(string.ascii_uppercase)
    visited = list(dict.fromkeys(copies))
    missing = [c for c in ((0, 0), (1, 0), (1, 1), (0, 1)) if c not in visited]
    labels: dict = {}
    for c in visited:
        letter = next(letters)
        if letter == "D" and len(missing) == 1:
            labels[missing.pop()] = letter
            letter = next(letters)
        labels[c] = letter
    for c in missing:
        labels[c] = next(letters)
    return labels


def unfold_line(table: Table, start, velocity, t_end: float) -> LineUnfolding:
    """Unfold the free ball from ``start`` (in P) with ``velocity`` up to ``t_end``.

    The impacts come from :meth:`FreeBallReference.impacts` (analytic); a corner hit
    (two walls at once) is refused, since the figures' construction needs one edge per impact.

    Examples
    --------
    >>> u = unfold_line(Table(3, 1), [1, 0], [1, 0.3], 9.5)
    >>> u.walls, [u.labels[c] for c in u.copies]
    ('RTLBR', ['A', 'B', 'C', 'E', 'F', 'G'])
    """
    start = finite_vector("start", start, 2)
    velocity = finite_vector("velocity", velocity, 2)
    t_end = positive("t_end", t_end)
    ref = FreeBallReference(table, start, velocity)
    imp = tuple(ref.impacts(t_end))
    times = [t for t, _ in imp]
    if np.any(np.diff(times) <= 1e-12 * max(1.0, t_end)):
        raise ValueError(f"the line from {start.tolist()} with velocity {velocity.tolist()} hits a corner "
                         "before t_end; choose another velocity")
    if imp and imp[-1][0] >= t_end:
        raise ValueError("t_end falls on an impact; choose t_end between two impacts")
    breaks = np.array([0.0, *times, t_end])
    mids = 0.5 * (breaks[:-1] + breaks[1:])
    copies = [tuple(int(v) for v in table.copy_index(ref.y_inf(m))) for m in mids]
    return LineUnfolding(table, start, velocity, t_end, imp, breaks, tuple(copies), _labels(copies))


# -------------------------------------------------------------------- Fig. 5
def torus_radii(table: Table) -> tuple[float, float]:
    """``(R, r) = (L1 / (2 pi), L2 / (2 pi))`` (Section 4; needs ``L1 > L2``)."""
    if not table.L1 > table.L2:
        raise ValueError(f"the torus of Section 4 needs L1 > L2, got L1={table.L1}, L2={table.L2}")
    return table.L1 / (2 * np.pi), table.L2 / (2 * np.pi)


def torus_map(table: Table, q) -> np.ndarray:
    """The torus map (5): ``q`` (last axis 2) to ``(x, y, z)`` (last axis 3).

    Uses :func:`billiard_unfolding.torus.torus_map` when that module exists.

    >>> torus_map(Table(3, 1), [0.0, 0.0]).round(6).tolist()
    [0.63662, 0.0, 0.0]
    """
    try:
        from .torus import torus_map as tm
    except ImportError:
        tm = None
    if tm is not None:
        return np.asarray(tm(table, q), dtype=float)
    R, r = torus_radii(table)
    q = np.asarray(q, dtype=float)
    a1, a2 = np.pi * q[..., 0] / table.L1, np.pi * q[..., 1] / table.L2
    rho = R + r * np.cos(a2)
    return np.stack([rho * np.cos(a1), rho * np.sin(a1), r * np.sin(a2)], axis=-1)


def torus_implicit(table: Table, xyz) -> np.ndarray:
    """``(x^2 + y^2 + z^2 + R^2 - r^2)^2 - 4 R^2 (x^2 + y^2)``: zero on the torus.

    Uses :func:`billiard_unfolding.torus.torus_implicit` when that module exists.
    """
    try:
        from .torus import torus_implicit as ti
    except ImportError:
        ti = None
    if ti is not None:
        return np.asarray(ti(table, xyz), dtype=float)
    R, r = torus_radii(table)
    p = np.asarray(xyz, dtype=float)
    s = np.sum(p**2, axis=-1)
    return (s + R**2 - r**2) ** 2 - 4 * R**2 * (p[..., 0] ** 2 + p[..., 1] ** 2)


# -------------------------------------------------------------------- Fig. 6
def error_polynomial_power(gains: Gains, which: str = "tracking", tol: float = 1e-6) -> int:
    """Power ``m`` of the factor ``t^m`` in front of the slowest error mode.

    Per axis the estimation error has the poles of ``s^2 + l1 s + l2``; the tracking error
    those and the poles of ``s^2 + k1 s + k2``.  A dominant pole of multiplicity ``p`` gives
    ``t^(p-1) exp(-rate t)``; the largest power over the axes that attain the dominant rate
    is returned.

    >>> error_polynomial_power(Gains()), error_polynomial_power(Gains(), "estimation")
    (1, 0)
    >>> error_polynomial_power(Gains((1, 1, 1, 1), (3, 2, 3, 2)))
    0
    """
    if which not in ("tracking", "estimation"):
        raise ValueError(f"which must be 'tracking' or 'estimation', got {which!r}")
    roots = []
    for j in (0, 1):
        l1, l2, k1, k2 = gains.axis(j)
        r = list(np.roots([1.0, l1, l2]))
        if which == "tracking":
            r += list(np.roots([1.0, k1, k2]))
        roots.append(np.array(r))
    dom = max(float(np.max(r.real)) for r in roots)
    power = 0
    for r in roots:
        for lam in r[np.abs(r.real - dom) < tol]:
            power = max(power, int(np.sum(np.abs(r - lam) < tol)) - 1)
    return power


def decay_fit(t, err, lo: float = 1e-10, hi: float = 1e-2, power: int = 0,
              block: float | None = None) -> dict:
    """Decay rate of ``err(t)`` from its envelope, over the window ``lo < err < hi``.

    The envelope is sampled by the maximum of ``err`` in consecutive blocks of length
    ``block`` (give half the period of the slowest oscillation, ``pi / omega``; default 2 %
    of the time span): on an oscillating signal these are its peaks, on a smooth one its
    samples.  The fit is least squares of ``log(err_max) - power * log(t_max) = c - rate *
    t_max`` over the blocks whose maximum lies in the window, so an envelope
    ``t^power exp(-rate t)`` gives ``rate``.

    Returns ``{"rate", "power", "peaks", "t_window", "err_window"}``.

    >>> t = np.linspace(0, 60, 3001)
    >>> e = t * np.exp(-0.5 * t) * np.abs(np.cos(0.9 * t)) + 1e-16
    >>> round(decay_fit(t, e, power=1, block=np.pi / 0.9)["rate"], 2)
    0.5
    >>> round(decay_fit(t, e, block=np.pi / 0.9)["rate"], 2)
    0.47
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(err, dtype=float)
    if t.shape != e.shape or t.ndim != 1 or t.size < 3:
        raise ValueError("t and err must be 1-D arrays of the same length (>= 3)")
    if not 0.0 < lo < hi:
        raise ValueError(f"the window needs 0 < lo < hi, got lo={lo}, hi={hi}")
    span = t[-1] - t[0]
    block = 0.02 * span if block is None else positive("block", block)
    idx = np.floor((t - t[0]) / block).astype(int)
    sel = []
    for b in np.unique(idx):
        members = np.nonzero(idx == b)[0]
        k = members[np.argmax(e[members])]
        if lo < e[k] < hi and t[k] > 0:
            sel.append(k)
    sel = np.array(sel, dtype=int)
    if sel.size < 3:
        raise ValueError(f"fewer than 3 envelope samples with {lo} < err < {hi}; lengthen the horizon")
    tp, ep = t[sel], e[sel]
    slope, _ = np.polyfit(tp, np.log(ep) - power * np.log(tp), 1)
    return {"rate": float(-slope), "power": int(power), "peaks": int(sel.size),
            "t_window": (float(tp[0]), float(tp[-1])), "err_window": (float(ep.min()), float(ep.max()))}


# ------------------------------------------------- shared data of Figs. 2-6
def paper_line(t_end: float = 9.5) -> LineUnfolding:
    """The straight line of Figs. 2-4: five impacts, tables A, B, C, E, F, G (D added).

    Table ``L = (3, 1)`` of Section 5, start ``(1, 0)`` on the bottom edge, velocity
    ``(1, 0.3)`` towards the top right, so the first impact is on the right edge.  (The
    Section 5 reference itself, velocity ``(1, 0.2)``, hits the corner ``(3, 1)`` at t = 5.)

    >>> paper_line().breaks.round(3).tolist()
    [0.0, 2.0, 3.333, 5.0, 6.667, 8.0, 9.5]
    """
    return unfold_line(Table(3.0, 1.0), [1.0, 0.0], [1.0, 0.3], t_end)


def closed_loop_study(scenario, hybrid: bool = True, impacts: bool = True, lo: float = 1e-10,
                      hi: float = 1e-2) -> dict:
    """Run a scenario in closed form (and with the hybrid model) and measure the decay rates.

    ``impacts=False`` counts the closed form's impacts without locating them; their number
    (lattice crossings of ``q_inf`` in ``[0, T)``) is returned as ``"crossings"``.
    Returns a dict with the results (``"exact"``, ``"hybrid"`` or None), the predicted rate
    ``Gains.decay_rate()``, the polynomial powers, and three fits (:func:`decay_fit`) on
    the closed-form errors, in blocks of half the period of the slowest eigenvalues:
    ``"tracking"`` (with the power of the repeated eigenvalues),
    ``"tracking_naive"`` (pure exponential) and ``"estimation"``.
    """
    from .exact import simulate_exact
    from .hybrid import simulate_hybrid

    ex = simulate_exact(scenario, impacts=True if impacts else "count")
    hy = simulate_hybrid(scenario) if hybrid else None
    g = scenario.gains
    powers = {"tracking": error_polynomial_power(g, "tracking"),
              "estimation": error_polynomial_power(g, "estimation")}
    eig = g.eigenvalues()
    slow = eig[np.abs(eig.real - eig.real.max()) < 1e-6]
    omega = float(np.max(np.abs(slow.imag)))
    block = np.pi / omega if omega > 1e-9 else 1.0 / g.decay_rate()
    fits = {
        "tracking": decay_fit(ex.t, ex.tracking_error_inf, lo, hi, powers["tracking"], block),
        "tracking_naive": decay_fit(ex.t, ex.tracking_error_inf, lo, hi, 0, block),
        "estimation": decay_fit(ex.t, ex.estimation_error, lo, hi, powers["estimation"], block),
    }
    crossings = len(ex.impacts) if impacts else ex.info["impact_count"]
    return {"exact": ex, "hybrid": hy, "rate": g.decay_rate(), "powers": powers, "fits": fits,
            "eigenvalues": g.eigenvalues(), "crossings": crossings}


# ------------------------------------------------- the tables beyond the rectangle
#: shape -> (line start in P, line velocity, duration) for the tiling and torus figures
LINES = {
    "equilateral": ((0.3, 0.2), (1.0, 0.43), 4.2),
    "right-isosceles": ((0.2, 0.1), (1.0, 0.37), 4.5),
    "30-60-90": ((0.4, 0.2), (1.0, 0.55), 5.0),
}
TRIANGLES = tuple(LINES)
#: gains with a simple dominant eigenvalue -1 per axis (observer s^2+3s+2, controller s^2+5s+6),
#: so the decay is a pure exponential with the predicted rate 1
TRACKING_GAINS = (3.0, 2.0, 5.0, 6.0)



def tracking_report(figure: str, caption: str, horizon: float, points: int, numbers: dict, files) -> dict:
    """The report of a closed-loop figure of the tables beyond the rectangle (gains :data:`TRACKING_GAINS`)."""
    return {"figure": figure, "caption": caption,
            "parameters": {"gains per axis": TRACKING_GAINS, "horizon": horizon, "points": points},
            "numbers": numbers, "files": [f.name for f in files]}


def shape_lines(shapes=None):
    """``(name, table, q0, v, T)`` for each triangle of :data:`LINES` (or those named), as the figures draw them."""
    for name in shapes or LINES:
        q0, v, T = LINES[name]
        yield name, shape_table(name), q0, v, T


def shape_table(name: str) -> ReflectionTable:
    """The triangle ``name`` with side (leg) 1, as the figures draw it."""
    from .tables import make_shape

    return make_shape(name, 1.0)


def line_unfolding(table: ReflectionTable, q0, v, t_end: float, points: int = 4001) -> dict:
    """A straight line ``q0 + v t`` of P_inf, the copies it crosses and its fold into P.

    Returns ``t``, ``q_inf``, ``q`` (the fold), ``segments`` (index ranges of one copy each),
    ``copies`` (their ``(R, c)``) and ``impacts`` (ray-cast in P, independent of the fold).
    """
    t = np.linspace(0.0, t_end, points)
    q0, v = np.asarray(q0, dtype=float), np.asarray(v, dtype=float)
    x = q0 + t[:, None] * v
    q, R, c = table.fold_with_copy(x)
    key = np.round(np.concatenate([R.reshape(len(t), -1), c], axis=1), 9)
    cut = np.nonzero(np.any(np.diff(key, axis=0) != 0, axis=1))[0] + 1
    bounds = np.concatenate([[0], cut, [len(t)]])
    segments = [(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
    copies = [(R[a], c[a]) for a, _ in segments]
    return {"t": t, "q_inf": x, "q": q, "segments": segments, "copies": copies,
            "impacts": free_ball_impacts(table, q0, v, t_end)}


def torus_curve(table: ReflectionTable, q_inf, n: int = 60) -> dict:
    """The torus surface (a grid over the lattice cell) and a curve of P_inf on it."""
    B = table.lattice_basis
    s = np.linspace(0.0, 1.0, n)
    S1, S2 = np.meshgrid(s, s, indexing="ij")
    grid = np.stack([S1, S2], axis=-1) @ B.T
    return {"surface": _generic_torus_map(table, grid), "curve": _generic_torus_map(table, q_inf),
            "R": float(np.linalg.norm(B[:, 0]) / np.pi), "r": float(np.linalg.norm(B[:, 1]) / (2 * np.pi))}


def tracking_study(scenario: Scenario) -> dict:
    """Hybrid and closed-form runs, the predicted decay rate and the fitted one."""
    from . import simulate

    hy = simulate(scenario, method="hybrid")
    ex = simulate(scenario, method="exact")
    try:
        fit = decay_fit(ex.t, ex.tracking_error_inf, block=ex.t[-1] / 50)
    except ValueError:  # too short a run for a window of the decay
        fit = {"rate": float("nan"), "t_window": (float("nan"), float("nan"))}
    numbers = {"impacts (hybrid)": len(hy.impacts), "impacts (exact)": len(ex.impacts),
               "max |q_inf hybrid - exact|": float(np.max(np.abs(hy.q_inf - ex.q_inf))),
               "predicted rate": scenario.decay_rate(), "fitted rate": fit["rate"],
               "final |q - y| (hybrid)": float(hy.tracking_error[-1])}
    return {"hybrid": hy, "exact": ex, "rate": scenario.decay_rate(), "fit": fit, "numbers": numbers,
            "max_dev": float(np.max(np.abs(hy.q_inf - ex.q_inf)))}
