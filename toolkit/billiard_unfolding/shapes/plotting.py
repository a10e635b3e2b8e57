"""Drawing for the tables beyond the rectangle (Agg backend, the shared STYLE).

Next to :mod:`billiard_unfolding.plotting` (whose style, saving and torus drawing it
reuses): the computations stay in :mod:`.figures_data`.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..plotting import STYLE, figure_torus, save
from .geometry import ReflectionTable
from .scenario import ShapeResult

__all__ = ["draw_tile", "figure_box_run", "figure_shape_torus", "figure_tiling", "figure_tracking",
           "plot_shape_run", "tiles_near"]

BALL, REF = "tab:blue", "tab:orange"
_EVEN, _ODD = "#e8f0fa", "#fbeede"


def tiles_near(table: ReflectionTable, points, margin: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The copies of P (``(R, c)``) whose tiles meet the bounding box of ``points`` (plus ``margin``)."""
    pts = np.asarray(points, dtype=float)
    lo, hi = pts.min(axis=0) - margin - table.scale, pts.max(axis=0) + margin + table.scale
    B = table.lattice_basis
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))))
    k = np.linalg.solve(B, corners.T).T
    kr = [range(int(np.floor(k[:, j].min())) - 1, int(np.ceil(k[:, j].max())) + 1) for j in range(table.dim)]
    out = []
    cells = table.cell_copies()
    for idx in itertools.product(*kr):
        shift = B @ np.array(idx, dtype=float)
        for R, c in cells:
            cen = R @ table.centroid + c + shift
            if np.all(cen >= lo) and np.all(cen <= hi):
                out.append((R, c + shift))
    return out


def draw_tile(ax, table: ReflectionTable, g, fc=None, ec="0.45", lw=0.6, alpha=1.0, zorder=0) -> None:
    """The tile ``g(P)``, filled by orientation (det R = +1 light blue, -1 light orange)."""
    R, c = g
    V = table.vertices @ R.T + c
    if fc is None:
        fc = _EVEN if np.linalg.det(R) > 0 else _ODD
    ax.add_patch(plt.Polygon(V, closed=True, fc=fc, ec=ec, lw=lw, alpha=alpha, zorder=zorder))


def _seg_colors(n: int):
    cmap = plt.get_cmap("viridis")
    return [cmap(k / max(n - 1, 1)) for k in range(n)]


def figure_tiling(table: ReflectionTable, unf: dict, title: str = "") -> plt.Figure:
    """(a) The tiled plane with the straight line, (b) its fold into P, segment by segment."""
    with plt.rc_context(STYLE):
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.6), gridspec_kw={"width_ratios": [1.6, 1]})
        x, q = unf["q_inf"], unf["q"]
        for g in tiles_near(table, x, margin=0.1 * table.scale):
            draw_tile(a, table, g)
        draw_tile(a, table, table.identity(), fc="#c9dcf2", lw=1.4, ec="k", zorder=1)
        cols = _seg_colors(len(unf["segments"]))
        for (i0, i1), col in zip(unf["segments"], cols, strict=True):
            a.plot(x[i0:i1, 0], x[i0:i1, 1], color=col, lw=1.8, zorder=3)
            b.plot(q[i0:i1, 0], q[i0:i1, 1], color=col, lw=1.4, zorder=3)
        a.plot(*x[0], "ko", ms=4, zorder=4)
        a.annotate("", xy=x[40], xytext=x[0], arrowprops={"arrowstyle": "-|>", "color": "k"}, zorder=4)
        pad = 0.1 * table.scale
        box = np.vstack([x, table.vertices])
        a.set_xlim(box[:, 0].min() - pad, box[:, 0].max() + pad)
        a.set_ylim(box[:, 1].min() - pad, box[:, 1].max() + pad)
        a.set_aspect("equal")
        a.set_title(f"(a) copies of P in P_inf and the line q0 + v t ({len(unf['segments'])} copies)")
        draw_tile(b, table, table.identity(), fc="#f4f8fc", lw=1.4, ec="k")
        for name, (p0, p1) in zip(table.edge_names, _edges(table), strict=True):
            m = (p0 + p1) / 2
            n = table.normals[table.edge_names.index(name)]
            b.text(*(m - 0.05 * table.scale * n), name, ha="center", va="center", fontsize=10, color="0.3")
        for tt, _ in unf["impacts"]:
            k = min(int(np.searchsorted(unf["t"], tt)), len(q) - 1)
            b.plot(*q[k], ".", color="k", ms=4, zorder=4)
        b.plot(*q[0], "ko", ms=4, zorder=4)
        b.set_aspect("equal")
        b.margins(0.08)
        b.set_title(f"(b) folded into P: {len(unf['impacts'])} impacts")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


def _edges(table: ReflectionTable):
    """Edge segments of a polygon, in the order of ``edge_names`` (vertex i -> i+1)."""
    V = table.vertices
    return [(V[i], V[(i + 1) % len(V)]) for i in range(len(V))]


def figure_shape_torus(tor: dict, start=None) -> plt.Figure:
    """The torus of a planar table with a curve on it (reuses the rectangle's Fig. 5 drawing)."""
    return figure_torus(tor["surface"], tor["curve"], tor["R"], start=start)


def figure_tracking(study: dict, table: ReflectionTable, title: str = "") -> plt.Figure:
    """Closed loop on a planar table: (a) P_inf, (b) P, (c) force, (d) errors vs the predicted rate."""
    hy, ex = study["hybrid"], study["exact"]
    with plt.rc_context(STYLE):
        fig, axs = plt.subplots(2, 2, figsize=(10, 7.5))
        a, b, c, d = axs.ravel()
        w = hy.t <= 8
        for g in tiles_near(table, np.vstack([hy.q_inf[w], hy.y_inf[w]])):
            draw_tile(a, table, g, alpha=0.8)
        a.plot(*hy.y_inf[w].T, color=REF, lw=1.2, label="y_inf (reference)")
        a.plot(*hy.q_inf[w].T, color=BALL, lw=1.2, label="q_inf (ball, hybrid)")
        a.plot(*hy.q_inf[0], "o", color=BALL, ms=4)
        a.plot(*hy.y_inf[0], "o", color=REF, ms=4)
        pts = np.vstack([hy.q_inf[w], hy.y_inf[w]])
        pad = 0.3 * table.scale
        a.set_xlim(pts[:, 0].min() - pad, pts[:, 0].max() + pad)
        a.set_ylim(pts[:, 1].min() - pad, pts[:, 1].max() + pad)
        a.set_aspect("equal")
        a.legend(loc="upper left", fontsize=7)
        a.set_title("(a) unfolded plane P_inf, t <= 8")
        draw_tile(b, table, table.identity(), fc="#f4f8fc", lw=1.4, ec="k")
        k = hy.t <= 20
        b.plot(*hy.q[k].T, color=BALL, lw=0.8, label="q, t <= 20")
        b.plot(*hy.q[0], "o", color=BALL, ms=4)
        b.set_aspect("equal")
        b.margins(0.05)
        b.legend(loc="upper right", fontsize=7)
        b.set_title(f"(b) table P: {len(hy.impacts)} impacts in {hy.t[-1]:g} s")
        k = hy.t <= 10
        for j in range(2):
            c.plot(hy.t[k], hy.u[k, j], lw=0.9, label=f"u{j + 1} (in P)")
        c.set_xlabel("t")
        c.legend(fontsize=7)
        c.set_title("(c) force u = R^T a in the table, t <= 10 (jumps at the impacts)")
        d.semilogy(ex.t, np.maximum(ex.tracking_error_inf, 1e-17), color=BALL, label="|q_inf - y_inf| (exact)")
        d.semilogy(hy.t, np.maximum(hy.tracking_error, 1e-17), ":", color="k", lw=1.0, label="|q - y| in P (hybrid)")
        d.semilogy(ex.t, np.maximum(ex.estimation_error, 1e-17), color="tab:green", lw=0.9, label="estimation")
        _predicted_rate(d, study)
        d.set_ylim(1e-16, 10)
        d.set_xlabel("t")
        d.legend(fontsize=7)
        d.set_title("(d) errors")
        if title:
            fig.suptitle(title, fontsize=9)
        fig.tight_layout()
    return fig


def _predicted_rate(ax, study: dict) -> None:
    """The decay Theorem 2 predicts, from the exact run's error at the start of the fit window."""
    ex, fit = study["exact"], study["fit"]
    if np.isfinite(fit["rate"]):
        t0 = fit["window"][0]
        e0 = np.interp(t0, ex.t, ex.tracking_error_inf)
        tt = np.linspace(t0, fit["window"][1], 50)
        ax.semilogy(tt, e0 * np.exp(-study["rate"] * (tt - t0)), "--", color="tab:red",
                    label=f"predicted rate {study['rate']:.3g} (fit {fit['rate']:.3g})")


def figure_box_run(study: dict, table: ReflectionTable, title: str = "") -> plt.Figure:
    """A closed loop in a 3-D box: the ball and reference in the box (3-D) and the errors."""
    hy, ex = study["hybrid"], study["exact"]
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(11, 4.8))
        a = fig.add_subplot(1, 2, 1, projection="3d")
        L = table.lengths
        for p, q in itertools.combinations(np.array(list(itertools.product(*[(0, 1)] * 3))), 2):
            if np.sum(p != q) == 1:
                a.plot(*np.column_stack([p * L, q * L]), color="0.5", lw=0.8)
        k = hy.t <= 25
        a.plot(*hy.y[k].T, color=REF, lw=0.8, label="y (reference), t <= 25")
        a.plot(*hy.q[k].T, color=BALL, lw=1.0, label="q (ball, hybrid)")
        a.scatter(*hy.q[0], color=BALL, s=12)
        a.set_box_aspect(np.array(L, dtype=float))
        a.set(xlabel="q1", ylabel="q2", zlabel="q3")
        a.legend(fontsize=7, loc="upper left")
        a.set_title(f"(a) {table!r}: {len(hy.impacts)} impacts in {hy.t[-1]:g} s")
        d = fig.add_subplot(1, 2, 2)
        d.semilogy(ex.t, np.maximum(ex.tracking_error_inf, 1e-17), color=BALL, label="|q_inf - y_inf| (exact)")
        d.semilogy(hy.t, np.maximum(hy.tracking_error, 1e-17), ":", color="k", label="|q - y| in P (hybrid)")
        d.semilogy(hy.t, np.maximum(np.linalg.norm(hy.q_inf - ex.q_inf, axis=1), 1e-17), color="tab:purple",
                   lw=0.8, label="|q_inf hybrid - exact|")
        _predicted_rate(d, study)
        d.set_ylim(1e-17, 10)
        d.set_xlabel("t")
        d.legend(fontsize=7)
        d.set_title("(b) errors")
        if title:
            fig.suptitle(title)
        fig.tight_layout()
    return fig


def plot_shape_run(result: ShapeResult, table: ReflectionTable, path: str | Path) -> Path:
    """The ``simulate --shape ... --figure`` drawing: the run in P (2-D or 3-D) and its errors."""
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(10, 4.5))
        if table.dim == 2:
            a = fig.add_subplot(1, 2, 1)
            draw_tile(a, table, table.identity(), fc="#f4f8fc", lw=1.4, ec="k")
            a.plot(*result.y.T, ".", color=REF, ms=1.5, label="y")
            a.plot(*result.q.T, color=BALL, lw=0.7, label="q")
            a.set_aspect("equal")
        else:
            a = fig.add_subplot(1, 2, 1, projection="3d")
            a.plot(*result.q[:, :3].T, color=BALL, lw=0.7, label="q")
        a.legend(fontsize=7)
        a.set_title(f"{table!r}, {result.method}: {len(result.impacts)} impacts")
        d = fig.add_subplot(1, 2, 2)
        d.semilogy(result.t, np.maximum(result.tracking_error, 1e-17), label="|q - y|")
        d.semilogy(result.t, np.maximum(result.estimation_error, 1e-17), label="estimation")
        d.set_xlabel("t")
        d.legend(fontsize=7)
        fig.tight_layout()
        path = Path(path)
        save(fig, path)
    return path
