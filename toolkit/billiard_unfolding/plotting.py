"""Drawing, with the Agg backend: the runs, the paper's figures and the tables beyond the rectangle.

The studies draw their plots with the same style in :mod:`billiard_unfolding.studies.plots`.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .result import SimulationResult
from .tables import ReflectionTable, Table

__all__ = [
    "COPY_COLORS",
    "STYLE",
    "draw_copy",
    "draw_frame",
    "draw_table",
    "draw_tile",
    "figure_box_run",
    "figure_closed_loop",
    "figure_four_table",
    "figure_readings",
    "figure_reflected_tables",
    "figure_reflection",
    "figure_shape_torus",
    "figure_tiling",
    "figure_torus",
    "figure_tracking",
    "figure_unfolding",
    "plot_run",
    "save",
    "save_figure",
    "tiles_near",
]

#: One shared style for every figure of the toolkit and of ``paper_repro/``.
STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 150,
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "lines.linewidth": 1.3,
}
BALL, REF = "tab:blue", "tab:orange"


def save(fig, path: str | Path, formats=None) -> list[Path]:
    """Save ``fig`` to ``path`` (and to each extra suffix in ``formats``), then close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for suffix in formats or [path.suffix or ".png"]:
        p = path.with_suffix(suffix)
        fig.savefig(p, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out


def draw_table(ax, L1: float, L2: float, j1: int = 0, j2: int = 0, **kw) -> None:
    """Outline of the copy ``P_{j1,j2}``."""
    ax.add_patch(plt.Rectangle((j1 * L1, j2 * L2), L1, L2, fill=False, lw=kw.pop("lw", 0.8),
                               ec=kw.pop("ec", "0.4"), **kw))


def plot_run(result: SimulationResult, path: str | Path, rate: float | None = None) -> Path:
    """The drawing of a run (``simulate --figure``).

    On the rectangle four panels: (a) P_inf, (b) P, (c) inputs, (d) errors on a log scale;
    on another table the run in P (2-D or 3-D) with its tiles, and the errors.
    """
    if result.table is not None and not isinstance(result.table, Table):
        return _plot_table_run(result, result.table, path)
    with plt.rc_context(STYLE):
        fig, axs = plt.subplots(2, 2, figsize=(10, 7))
        a, b, c, d = axs.ravel()
        a.plot(result.q_inf[:, 0], result.q_inf[:, 1], color=BALL, label="ball $q^{(\\infty)}$")
        a.plot(result.y_inf[:, 0], result.y_inf[:, 1], "--", color=REF, label="reference $y^{(\\infty)}$")
        a.set(title="(a) in $\\mathcal{P}^{(\\infty)}$", xlabel="$q_1$", ylabel="$q_2$")
        a.legend()
        L = result.q.max(axis=0)
        b.plot(result.q[:, 0], result.q[:, 1], color=BALL, lw=0.8, label="ball $q$")
        b.plot(result.y[:, 0], result.y[:, 1], "--", color=REF, lw=0.8, label="reference $y$")
        draw_table(b, max(L[0], result.y[:, 0].max()), max(L[1], result.y[:, 1].max()))
        b.set(title="(b) in $\\mathcal{P}$", xlabel="$q_1$", ylabel="$q_2$", aspect="equal")
        b.legend(loc="upper right")
        c.plot(result.t, result.u[:, 0], label="$u_1$")
        c.plot(result.t, result.u[:, 1], label="$u_2$")
        c.set(title="(c) control inputs", xlabel="t")
        c.legend()
        d.semilogy(result.t, np.maximum(result.tracking_error_inf, 1e-16), label="$|q^{(\\infty)}-y^{(\\infty)}|$")
        d.semilogy(result.t, np.maximum(result.estimation_error, 1e-16), label="estimation error")
        if rate is not None:
            e0 = max(result.tracking_error_inf[0], 1e-3)
            d.semilogy(result.t, e0 * np.exp(-rate * result.t), ":", color="k",
                       label=f"$e^{{-{rate:.3g} t}}$ (eigenvalues)")
        d.set(title="(d) errors", xlabel="t", ylim=(1e-16, None))
        d.legend()
        fig.tight_layout()
        return save(fig, path)[0]


# ------------------------------------------------------------- paper figures
# Drawing helpers of the figures in ``paper_repro/``; the numbers come from
# ``figures_data.py`` and the simulators, these functions only draw them.

#: Colours of the numbered segments of Figs. 3 and 4 (Dark2: visible on every fill colour).
SEGMENT_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#a6761d", "#e6ab02", "#666666")


def _seg_color(m: int) -> str:
    return SEGMENT_COLORS[m % len(SEGMENT_COLORS)]


#: Fill colours of the copies by orientation (j1 mod 2, j2 mod 2): A is yellow, B blue (Fig. 2).
COPY_COLORS = {(0, 0): "#fff2a8", (1, 0): "#bcd7f5", (1, 1): "#c8ecc0", (0, 1): "#f6c9d4"}


def save_figure(fig, out_dir: str | Path, stem: str, show: bool = False) -> list[Path]:
    """Save ``fig`` as ``<out_dir>/<stem>.png`` and ``.pdf`` in the shared style.

    With the Agg backend nothing can be shown on screen: ``show=True`` prints the paths.
    """
    with plt.rc_context(STYLE):
        files = save(fig, Path(out_dir) / stem, [".png", ".pdf"])
    if show:
        for f in files:
            print(f"wrote {f}")
    return files


def _arrow(ax, p, d, color, lw=1.5, **kw):
    ax.annotate("", xy=(p[0] + d[0], p[1] + d[1]), xytext=(p[0], p[1]),
                arrowprops={"arrowstyle": "-|>", "color": color, "lw": lw, "shrinkA": 0, "shrinkB": 0}, **kw)


def draw_copy(ax, table, copy, label: str | None = None, alpha: float = 1.0) -> None:
    """Filled copy ``P_{j1,j2}`` coloured by its orientation, with an optional letter."""
    j1, j2 = copy
    L1, L2 = table.L1, table.L2
    ax.add_patch(plt.Rectangle((j1 * L1, j2 * L2), L1, L2, fc=COPY_COLORS[(j1 % 2, j2 % 2)],
                               ec="0.35", lw=0.8, alpha=alpha, zorder=0))
    if label:
        ax.text((j1 + 0.5) * L1, (j2 + 0.5) * L2, label, ha="center", va="center", fontsize=16,
                color="0.45", weight="bold", zorder=1)


def draw_frame(ax, origin, axes, size: float, color: str = "tab:red") -> None:
    """A reference frame: arrows ``e1``, ``e2`` of length ``size`` from ``origin``."""
    for k, d in enumerate(axes):
        _arrow(ax, origin, size * np.asarray(d), color, lw=1.3, zorder=4)
        tip = np.asarray(origin) + 1.25 * size * np.asarray(d)
        ax.text(tip[0], tip[1], f"$e_{k + 1}$", color=color, fontsize=7, ha="center", va="center", zorder=4)


def _inside_offset(axes, size):
    """Shift a frame origin inwards so its arrows stay inside the copy."""
    return 0.25 * size * axes[1] + 0.9 * size * axes[0]


def figure_reflection(refl) -> plt.Figure:
    """Fig. 1: the path of one impact, the normal, and the two equal angles."""
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.4, 3.0))
        L1, L2 = refl.table.L1, refl.table.L2
        ax.add_patch(plt.Rectangle((0, 0), L1, L2, fc=COPY_COLORS[(0, 0)], ec="0.3", lw=1.2, zorder=0))
        before = refl.t <= refl.time
        ax.plot(refl.q[before, 0], refl.q[before, 1], color=BALL, zorder=2)
        ax.plot(refl.q[~before, 0], refl.q[~before, 1], color=REF, zorder=2)
        ax.plot(*np.vstack([refl.q[before][-1], refl.point]).T, color=BALL, zorder=2)
        ax.plot(*np.vstack([refl.point, refl.q[~before][0]]).T, color=REF, zorder=2)
        p, n = refl.point, refl.normal
        size = 0.6 * min(L1, L2)
        ax.plot(*np.vstack([p, p + 1.2 * size * n]).T, "--", color="0.3", lw=0.9)
        ax.text(*(p + 1.25 * size * n), "normal", ha="center", va="top", fontsize=8, color="0.3")
        vb, va = refl.v_before / np.linalg.norm(refl.v_before), refl.v_after / np.linalg.norm(refl.v_after)
        _arrow(ax, p - 0.7 * size * vb, 0.45 * size * vb, BALL, lw=2)
        _arrow(ax, p + 0.25 * size * va, 0.45 * size * va, REF, lw=2)
        ang_n = np.degrees(np.arctan2(n[1], n[0]))
        ang_in = np.degrees(np.arctan2(-vb[1], -vb[0]))
        ang_out = np.degrees(np.arctan2(va[1], va[0]))
        from matplotlib.patches import Arc

        for a, col, name, val in ((ang_in, BALL, "\\theta_i", refl.incidence),
                                  (ang_out, REF, "\\theta_r", refl.reflection)):
            lo, hi = sorted((a, ang_n))
            ax.add_patch(Arc(p, 0.7 * size, 0.7 * size, theta1=lo, theta2=hi, color=col, lw=1.4))
            mid = np.radians(0.5 * (lo + hi))
            side = np.sign(np.cos(mid)) * abs(n[1]) + np.sign(np.sin(mid)) * abs(n[0])
            ax.text(p[0] + 0.62 * size * np.cos(mid), p[1] + 0.75 * size * np.sin(mid),
                    f"${name} = {val:.2f}^\\circ$", color=col, ha="left" if side > 0 else "right",
                    va="center", fontsize=9)
        ax.plot(*refl.q[0], "o", color=BALL, ms=4)
        ax.plot(*p, "ko", ms=3)
        ax.text(p[0], p[1] + 0.04 * L2, f"impact on {refl.edge}, t = {refl.time:.3g}", ha="center",
                va="bottom", fontsize=8)
        ax.set(xlim=(-0.05 * L1, 1.05 * L1), ylim=(-0.1 * L2, 1.3 * L2), aspect="equal",
               xlabel="$q_1$", ylabel="$q_2$")
        ax.grid(False)
        fig.tight_layout()
    return fig


def _line_axes(ax, unf, frames: bool = True, straight: bool = True, letters: bool = True):
    t = unf.table
    size = 0.28 * min(t.L1, t.L2)
    for c, lab in unf.labels.items():
        draw_copy(ax, t, c, lab if letters else None, alpha=1.0 if c in unf.copies else 0.45)
        if frames:
            from .figures_data import copy_frame

            o, axes, _ = copy_frame(t, c)
            draw_frame(ax, o + _inside_offset(axes, size), axes, size)
    if straight:
        seg = np.vstack([s[0] for s in unf.segments_inf()] + [unf.segments_inf()[-1][1]])
        ax.plot(seg[:, 0], seg[:, 1], color=BALL, lw=1.6, zorder=3, label="straight line $y^{(\\infty)}$")
        for k, (ti, _w) in enumerate(unf.impacts):
            p = unf.y_inf(ti)
            ax.plot(*p, "o", color="k", ms=3.5, zorder=5)
            ax.annotate(f"{k + 1}", p, xytext=(4, -9), textcoords="offset points", fontsize=7, zorder=5)
        ax.plot(*unf.start, "s", color=BALL, ms=4, zorder=5)
    cs = np.array(list(unf.labels))
    ax.set(xlim=(cs[:, 0].min() * t.L1 - 0.05 * t.L1, (cs[:, 0].max() + 1) * t.L1 + 0.05 * t.L1),
           ylim=(cs[:, 1].min() * t.L2 - 0.08 * t.L2, (cs[:, 1].max() + 1) * t.L2 + 0.08 * t.L2),
           aspect="equal", xlabel="$q_1^{(\\infty)}$", ylabel="$q_2^{(\\infty)}$")
    ax.grid(False)


def figure_reflected_tables(unf) -> plt.Figure:
    """Fig. 2: the labelled copies, their reference frames and the straight line."""
    with plt.rc_context(STYLE):
        cs = np.array(list(unf.labels))
        w = (np.ptp(cs[:, 0]) + 1) * unf.table.L1
        h = (np.ptp(cs[:, 1]) + 1) * unf.table.L2
        fig, ax = plt.subplots(figsize=(10, max(2.5, 10 * h / w + 0.8)))
        _line_axes(ax, unf)
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
    return fig


def figure_unfolding(unf) -> plt.Figure:
    """Fig. 3: (a) the path folded back copy by copy, (b) the path in P, segments numbered."""
    with plt.rc_context(STYLE):
        fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6.6), height_ratios=(1.6, 1))
        _line_axes(a, unf, frames=False, straight=False)
        seen = []
        for k, c in enumerate(unf.copies):
            if c in seen:
                continue
            seen.append(c)
            segs = unf.folded_into(k)
            for m, s in enumerate(segs):
                a.plot(s[:, 0], s[:, 1], color=_seg_color(k + m), lw=1.3, zorder=3)
            x, y = (c[0] + 0.5) * unf.table.L1, (c[1] + 0.08) * unf.table.L2
            a.text(x, y, f"{len(segs)} segment{'s' * (len(segs) > 1)}", ha="center", va="bottom", fontsize=7,
                   zorder=5, bbox={"fc": "w", "ec": "none", "alpha": 0.7, "pad": 0.5})
        a.set_title("(a) the straight line folded back, copy by copy (G -> F -> E -> C -> B -> A)")
        t = unf.table
        b.add_patch(plt.Rectangle((0, 0), t.L1, t.L2, fc=COPY_COLORS[(0, 0)], ec="0.3", lw=1.0, zorder=0))
        segs = unf.segments_in_table()
        for m, s in enumerate(segs):
            col = _seg_color(m)
            b.plot(s[:, 0], s[:, 1], color=col, lw=1.6)
            mid = s.mean(axis=0)
            b.text(*mid, f"{m + 1}", color="w", fontsize=7, ha="center", va="center", weight="bold",
                   bbox={"boxstyle": "circle,pad=0.15", "fc": col, "ec": "none"})
        for ti, w in unf.impacts:
            p = t.fold(unf.y_inf(ti))
            b.plot(*p, "ko", ms=3)
            dx, dy, ha = {"R": (-4, 3, "right"), "L": (4, 3, "left"), "T": (0, 4, "center"),
                          "B": (0, -10, "center")}[w]
            b.annotate(f"{w}, t={ti:.3g}", p, xytext=(dx, dy), textcoords="offset points", ha=ha, fontsize=7)
        b.plot(*unf.start, "s", color=BALL, ms=4)
        b.set(xlim=(-0.03 * t.L1, 1.03 * t.L1), ylim=(-0.2 * t.L2, 1.2 * t.L2), aspect="equal",
              xlabel="$q_1$", ylabel="$q_2$",
              title=f"(b) the ball in $\\mathcal{{P}}$ (table A): {len(segs)} segments, impacts {unf.walls}")
        b.grid(False)
        fig.tight_layout()
    return fig


def figure_four_table(unf) -> plt.Figure:
    """Fig. 4: ``P4``, the translated segments and the dashed identifications."""
    with plt.rc_context(STYLE):
        t = unf.table
        fig, ax = plt.subplots(figsize=(8, 8 * t.L2 / t.L1 + 1.2))
        for c in ((0, 0), (1, 0), (1, 1), (0, 1)):
            draw_copy(ax, t, c, unf.labels.get(c))
        segs = unf.segments_inf()
        for m, (c, s) in enumerate(zip(unf.copies, segs, strict=True)):
            shift = 2.0 * t.lengths * (np.array(c) // 2)
            s4 = s - shift
            col = _seg_color(m)
            ax.plot(s4[:, 0], s4[:, 1], color=col, lw=1.8, zorder=3)
            mid = s4.mean(axis=0)
            src = unf.labels[c]
            dst = unf.labels.get((c[0] % 2, c[1] % 2), "?")
            ax.text(*mid, f"{m + 1}: {src}" + (f"->{dst}" if src != dst else ""), fontsize=7, zorder=5,
                    ha="center", va="bottom", bbox={"fc": "w", "ec": "none", "alpha": 0.75, "pad": 0.4})
        _, jumps = unf.four_table()
        for p_out, p_in, _axis in jumps:
            ax.plot([p_out[0], p_in[0]], [p_out[1], p_in[1]], "--", color="0.25", lw=1.0, zorder=2)
            ax.plot(*p_out, "o", mfc="w", mec="k", ms=4, zorder=4)
            ax.plot(*p_in, "o", color="k", ms=3, zorder=4)
        ax.plot(*unf.start, "s", color=BALL, ms=4, zorder=5)
        ax.plot([], [], "o", mfc="w", mec="k", ms=4, label="leaves $\\mathcal{P}^{(4)}$")
        ax.plot([], [], "o", color="k", ms=3, label="re-enters (opposite point)")
        ax.plot([], [], "--", color="0.25", lw=1.0, label="identification")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, fontsize=8)
        ax.set(xlim=(-0.05 * t.L1, 2.05 * t.L1), ylim=(-0.08 * t.L2, 2.08 * t.L2), aspect="equal",
               xlabel="$q_1^{(4)}$", ylabel="$q_2^{(4)}$")
        ax.grid(False)
        fig.tight_layout()
    return fig


def figure_torus(surface, curve, R: float, start=None, elev: float = 35.0, azim: float = 35.0) -> plt.Figure:
    """Fig. 5: the torus surface (``surface`` (n, m, 3)) with the curve (k, 3) on it.

    The parts of the curve on the far side of the surface (outward normal pointing away
    from the viewer) are drawn thin and light, the near side dark.
    """
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(7.5, 5))
        ax = fig.add_subplot(projection="3d", computed_zorder=False)  # far curve, surface, near curve
        ax.plot_surface(surface[..., 0], surface[..., 1], surface[..., 2], color="#dce9f7", alpha=0.6,
                        linewidth=0.15, edgecolor="0.7", rstride=1, cstride=1, shade=False, zorder=2)
        rho = np.hypot(curve[:, 0], curve[:, 1])
        centre = np.column_stack([R * curve[:, 0] / rho, R * curve[:, 1] / rho, np.zeros(len(curve))])
        normal = curve - centre
        e, a = np.radians(elev), np.radians(azim)
        view = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        near = normal @ view > 0
        far_c, near_c = np.where(near, np.nan, 1.0), np.where(near, 1.0, np.nan)
        ax.plot(*(curve * far_c[:, None]).T, color="tab:red", lw=0.7, alpha=0.5, zorder=1)
        ax.plot(*(curve * near_c[:, None]).T, color="tab:red", lw=1.6, zorder=3)
        if start is not None:
            ax.scatter(*start, color="k", s=16, depthshade=False, zorder=4)
        ext = np.ptp(surface.reshape(-1, 3), axis=0)
        ax.set_box_aspect(ext)
        ax.set(xlabel="x", ylabel="y", zlabel="z")
        ax.set_zticks([-ext[2] / 2, 0, ext[2] / 2])
        ax.view_init(elev=elev, azim=azim)
        fig.tight_layout()
    return fig


def _error_panel(ax, t, err, label, color, ls="-", lw=1.2):
    ax.semilogy(t, np.maximum(err, 1e-17), ls, color=color, lw=lw, label=label)


def figure_closed_loop(run, exact, fits: dict, rate: float, powers: dict, table) -> plt.Figure:
    """Fig. 6: (a) P_inf, (b) P, (c) inputs (from ``run``), (d) errors of ``exact`` and ``run``.

    ``fits`` maps ``"tracking"``/``"estimation"`` to :func:`figures_data.decay_fit` results;
    the predicted envelopes ``t^m exp(-rate t)`` are drawn through the fitted windows.
    """
    with plt.rc_context(STYLE):
        fig, axs = plt.subplots(2, 2, figsize=(11, 7.5))
        a, b, c, d = axs.ravel()
        L1, L2 = table.L1, table.L2
        a.plot(run.q_inf[:, 0], run.q_inf[:, 1], color=BALL, label="ball $q^{(\\infty)}$")
        a.plot(run.y_inf[:, 0], run.y_inf[:, 1], "--", color=REF, label="reference $y^{(\\infty)}$")
        a.plot(*run.q_inf[0], "o", color=BALL, ms=4)
        a.plot(*run.y_inf[0], "o", color=REF, ms=4)
        a.set(title="(a) closed loop in $\\mathcal{P}^{(\\infty)}$", xlabel="$q_1^{(\\infty)}$",
              ylabel="$q_2^{(\\infty)}$")
        a.legend(loc="upper left")
        z = a.inset_axes([0.56, 0.08, 0.42, 0.4])
        early = run.t <= 15.0
        box = np.vstack([run.q_inf[early], run.y_inf[early]])
        blo, bhi = np.floor(box.min(0) / table.lengths), np.ceil(box.max(0) / table.lengths)
        for x in np.arange(blo[0], bhi[0] + 1) * L1:
            z.axvline(x, color="0.75", lw=0.5, zorder=0)
        for y in np.arange(blo[1], bhi[1] + 1) * L2:
            z.axhline(y, color="0.75", lw=0.5, zorder=0)
        z.plot(run.q_inf[early, 0], run.q_inf[early, 1], color=BALL)
        z.plot(run.y_inf[early, 0], run.y_inf[early, 1], "--", color=REF)
        z.plot(*run.q_inf[0], "o", color=BALL, ms=3)
        z.plot(*run.y_inf[0], "o", color=REF, ms=3)
        z.set_title("t <= 15, grey: copy edges", fontsize=7)
        z.tick_params(labelsize=6)
        z.grid(False)
        b.add_patch(plt.Rectangle((0, 0), L1, L2, fc=COPY_COLORS[(0, 0)], ec="0.3", lw=1.0, zorder=0))
        b.plot(run.q[:, 0], run.q[:, 1], color=BALL, lw=0.7, label="ball $q$")
        b.plot(run.y[:, 0], run.y[:, 1], "--", color=REF, lw=0.7, label="reference $y$")
        b.plot(*run.q[0], "o", color=BALL, ms=4)
        b.set(title=f"(b) in $\\mathcal{{P}}$: {len(run.impacts)} impacts", xlabel="$q_1$", ylabel="$q_2$",
              aspect="equal", xlim=(-0.05 * L1, 1.05 * L1), ylim=(-0.1 * L2, 1.45 * L2))
        b.grid(False)
        b.legend(loc="upper right", ncol=2)
        c.plot(run.t, run.u[:, 0], label="$u_1$")
        c.plot(run.t, run.u[:, 1], label="$u_2$")
        c.set(title="(c) control inputs (force in $\\mathcal{P}$)", xlabel="t")
        c.set_xlim(0, min(run.t[-1], 40.0))
        c.legend()
        _error_panel(d, exact.t, exact.tracking_error_inf, "tracking $|q^{(\\infty)}-y^{(\\infty)}|$ (exact)",
                     BALL)
        _error_panel(d, exact.t, exact.estimation_error,
                     "estimation $|(q-\\hat q, \\dot q-\\hat v)|$ (exact)", "tab:green")
        hyb = np.where(run.tracking_error_inf > 1e-15, run.tracking_error_inf, np.nan)
        _error_panel(d, run.t, hyb, "tracking (hybrid CasADi)", "k", ":", 0.9)
        for key, col in (("tracking", BALL), ("estimation", "tab:green")):
            f = fits[key]
            m = powers[key]
            t0, t1 = f["t_window"]
            tt = np.linspace(max(t0 - 10, 0.5), min(t1 + 10, exact.t[-1]), 200)
            env = tt**m * np.exp(-rate * tt)
            # anchor the predicted envelope at the first peak of the fitted window
            i0 = np.argmin(np.abs(exact.t - t0))
            e0 = (exact.tracking_error_inf if key == "tracking" else exact.estimation_error)[i0]
            env *= 3.0 * e0 / (t0**m * np.exp(-rate * t0))
            poly = {0: "", 1: "t"}.get(m, f"t^{m}")
            lab = f"predicted ${poly}\\,e^{{-{rate:.3g} t}}$"
            d.semilogy(tt, env, "-.", color=col, lw=0.9, alpha=0.8,
                       label=f"{lab} ({key}; measured {f['rate']:.3f})")
            d.axvspan(t0, t1, color=col, alpha=0.05)
        d.set(title="(d) errors (log scale), predicted decay beside", xlabel="t", ylim=(1e-16, 1e2))
        d.legend(fontsize=7, loc="lower left")
        fig.tight_layout()
    return fig


def figure_readings(runs: dict, fits: dict) -> plt.Figure:
    """The readings of Section 5 side by side: (a) P_inf paths, (b) tracking errors."""
    with plt.rc_context(STYLE):
        fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
        first = next(iter(runs.values()))
        a.plot(first.y_inf[:, 0], first.y_inf[:, 1], color=REF, lw=2.5, alpha=0.5, label="reference")
        styles = ["-", "--", ":", "-."]
        for (name, r), ls in zip(runs.items(), styles, strict=False):
            a.plot(r.q_inf[:, 0], r.q_inf[:, 1], ls, lw=1.0, label=name)
            err = np.where(r.tracking_error_inf > 1e-15, r.tracking_error_inf, np.nan)
            b.semilogy(r.t, err, ls, lw=1.0,
                       label=f"{name}: rate {fits[name]['rate']:.3f}")
        a.set(title="(a) ball in $\\mathcal{P}^{(\\infty)}$, each reading", xlabel="$q_1^{(\\infty)}$",
              ylabel="$q_2^{(\\infty)}$", xlim=(-1, 20), ylim=(-1, 5))
        a.legend(fontsize=7)
        b.set(title="(b) tracking error $|q^{(\\infty)}-y^{(\\infty)}|$", xlabel="t", ylim=(1e-16, 1e2))
        b.legend(fontsize=7, loc="lower left")
        fig.tight_layout()
    return fig


# ------------------------------------------------- the tables beyond the rectangle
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
        t0 = fit["t_window"][0]
        e0 = np.interp(t0, ex.t, ex.tracking_error_inf)
        tt = np.linspace(t0, fit["t_window"][1], 50)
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


def _plot_table_run(result: SimulationResult, table: ReflectionTable, path: str | Path) -> Path:
    """The run in P (2-D or 3-D) and its errors, on a table other than the rectangle."""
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
