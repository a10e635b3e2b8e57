"""The plots of the studies: convergence against a swept parameter, the success map, the
controller comparison and the noise robustness (Agg backend, the shared STYLE of
:mod:`billiard_unfolding.plotting`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..plotting import STYLE, draw_table, plt, save

__all__ = ["CONTROLLER_COLORS", "plot_compare", "plot_convergence_vs", "plot_inelastic", "plot_robustness",
           "plot_success_map"]


# Figures of ``billiard-unfolding sweep`` / ``compare``; ``table`` is a sweep table
# (a pandas DataFrame, used through its columns only).

CONTROLLER_COLORS = {"unfolding": "tab:blue", "naive": "tab:red", "mirror": "tab:green",
                     "unfolding+known": "tab:purple", "unfolding+learned": "tab:orange"}


def _group_label(row, others) -> str:
    return ", ".join(f"{c} = {row[c]:g}" if isinstance(row[c], float | int) else f"{c} = {row[c]}"
                     for c in others) or "all runs"


def plot_convergence_vs(table, column: str, path, label: str | None = None) -> Path:
    """Success rate (a), median convergence time (b), final error (c) against a swept parameter.

    One line per value of the other swept parameters
    (:func:`~billiard_unfolding.studies.metrics.convergence_by_group`), so runs that differ
    in them are never pooled.
    """
    from .metrics import convergence_by_group, swept_columns

    label = label or column
    summary = convergence_by_group(table, column)
    others = swept_columns(table, exclude=(column,))
    groups = [summary] if not others else [g for _, g in summary.groupby(others, sort=True)]
    x_all = np.asarray(table[column], dtype=float)
    fe_all = np.maximum(np.asarray(table["final_error"], dtype=float), 1e-16)
    with plt.rc_context(STYLE):
        fig, (a, b, c) = plt.subplots(1, 3, figsize=(12, 3.6))
        span = float(np.ptp(x_all)) or 1.0
        for i, g in enumerate(groups):
            col = f"C{i % 10}"
            # lines that coincide (e.g. several at success rate 0) stay visible: marker and dash differ
            sty = {"color": col, "marker": "osD^v<>"[i % 7], "ls": ["-", "--", ":", "-."][i % 4],
                   "ms": 7 - 4 * i / max(len(groups) - 1, 1), "lw": 1.4}
            lab = _group_label(g.iloc[0], others)
            xs = g[column].to_numpy(float)
            a.plot(xs, g["success_rate"], label=lab, **sty)
            b.plot(xs, g["t_conv_median"], label=lab, **sty)
            mask = np.ones(len(table), bool)
            for o in others:
                mask &= (table[o] == g.iloc[0][o]).to_numpy()
            dx = (i - (len(groups) - 1) / 2) * 0.012 * span  # side by side, not on top of each other
            c.semilogy(x_all[mask] + dx, fe_all[mask], "o", ms=3, alpha=0.6, color=col)
            c.semilogy(xs + dx, np.maximum(g["final_error_median"].to_numpy(float), 1e-16), "-", color=col, lw=1)
        a.set(title="(a) share of runs that reach $|q-y|<10^{-3}$ and stay", xlabel=label, ylabel="success rate",
              ylim=(-0.05, 1.05))
        b.set(title="(b) median convergence time (converged runs)", xlabel=label, ylabel="convergence time")
        c.axhline(1e-3, ls=":", color="k", lw=0.8)
        c.set(title="(c) final tracking error in P", xlabel=label, ylabel="$|q-y|$ at T")
        a.legend(fontsize="small", title="one line per", title_fontsize="small")
        fig.tight_layout()
        return save(fig, path)[0]


def plot_success_map(table, path) -> Path:
    """Share of converged runs per initial ball position ``(q1, q2)``, drawn in the table."""
    q1 = np.asarray(table["q1"], dtype=float)
    q2 = np.asarray(table["q2"], dtype=float)
    ok = np.asarray(table["converged"], dtype=float)
    pts = np.unique(np.column_stack([q1, q2]), axis=0)
    share = np.array([ok[(q1 == p[0]) & (q2 == p[1])].mean() for p in pts])
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6, 3.6))
        for L1, L2 in np.unique(np.column_stack([table["L1"], table["L2"]]), axis=0):
            draw_table(ax, L1, L2)
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=share, cmap="RdYlGn", vmin=0, vmax=1, s=22,
                        edgecolors="0.3", linewidths=0.4)
        fig.colorbar(sc, ax=ax, label="share of runs converged", shrink=0.7)
        ax.set(title="success over initial ball positions", xlabel="$q_1(0)$", ylabel="$q_2(0)$",
               aspect="equal")
        fig.tight_layout()
        return save(fig, path)[0]


def plot_compare(table, path) -> Path:
    """Controller comparison: (a) share converged by time t, (b) peak ``|u|``, (c) final error."""
    with plt.rc_context(STYLE):
        fig, (a, b, c) = plt.subplots(1, 3, figsize=(11, 3.4))
        names = list(dict.fromkeys(table["controller"]))
        horizon = float(np.max(table["horizon"]))
        for i, name in enumerate(names):
            g = table[table["controller"] == name]
            col = CONTROLLER_COLORS.get(name, f"C{i}")
            tc = np.sort(np.where(g["converged"], g["t_conv"], np.inf))
            frac = np.arange(1, tc.size + 1) / tc.size
            fin = np.isfinite(tc)
            a.step(np.r_[0.0, tc[fin], horizon], np.r_[0.0, frac[fin], frac[fin][-1] if fin.any() else 0.0],
                   where="post", color=col, label=name)
            b.boxplot([np.asarray(g["peak_u"], dtype=float)], positions=[i], widths=0.5,
                      boxprops={"color": col}, medianprops={"color": col})
            c.boxplot([np.maximum(np.asarray(g["final_error"], dtype=float), 1e-16)], positions=[i],
                      widths=0.5, boxprops={"color": col}, medianprops={"color": col})
        a.set(title="(a) share of runs converged by time t", xlabel="t", ylabel="share", ylim=(0, 1.02))
        a.legend()
        b.set(title="(b) peak $|u_j|$", xticks=range(len(names)), xticklabels=names)
        c.set_yscale("log")
        c.axhline(1e-3, ls=":", color="k", lw=0.8)
        c.set(title="(c) final $|q-y|$", xticks=range(len(names)), xticklabels=names)
        if max(len(n) for n in names) > 9:  # the compensations' longer names: slanted, so they do not overlap
            for ax in (b, c):
                ax.tick_params(axis="x", labelrotation=25)
                for lab in ax.get_xticklabels():
                    lab.set_horizontalalignment("right")
        fig.tight_layout()
        return save(fig, path)[0]


def plot_robustness(summary, copy_runs, path, title: str = "") -> Path:
    """Noise robustness: settled error vs noise per saturation, and the copy-index error of one run.

    ``summary`` is :func:`billiard_unfolding.studies.robustness.robustness_summary`'s table
    (median solid, 95th percentile dashed, against the noise over the shorter side);
    ``copy_runs`` is ``{estimator: (t, copy_index_error)}``
    (:func:`~billiard_unfolding.studies.robustness.copy_error_runs`), drawn per axis.
    """
    sats = sorted(set(summary["saturation"]), key=lambda v: -v)
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(sats) + 1, figsize=(4.0 * (len(sats) + 1), 3.4))
        for ax, sat in zip(axes, sats, strict=False):
            g = summary[summary["saturation"] == sat]
            for k, name in enumerate(dict.fromkeys(g["controller"])):
                h = g[g["controller"] == name].sort_values("noise_frac")
                col = CONTROLLER_COLORS.get(name)
                x = 100 * h["noise_frac"].to_numpy(float) + 0.12 * (k - 1)  # side by side where they coincide
                ax.plot(x, h["tail_median"], "o-", color=col, ms=3.5, label=f"{name} median")
                ax.plot(x, h["tail_p95"], "s--", color=col, ms=3, lw=0.9, label=f"{name} p95")
            ns = g[g["noise_std"] > 0].groupby("noise_frac")["noise_std"].median()
            ax.plot(100 * ns.index.to_numpy(float), ns.to_numpy(float), ":", color="k", lw=0.8, label="noise std")
            ax.set_yscale("log")
            ax.set(xlabel="noise std / shorter side [%]", ylabel="|q - y| over the last 10 s",
                   title="no saturation" if math.isinf(sat) else f"|u_j| <= {sat:g}")
        axes[0].legend(fontsize=7, ncol=2)
        ax = axes[-1]
        styles = {"two-sample": ("tab:purple", "rule before (two samples / vhat)"), "filter": ("tab:blue", "filter")}
        for est, (t, err) in sorted(copy_runs.items(), key=lambda kv: kv[0] == "filter"):  # the filter on top
            col, lab = styles.get(est, (None, est))
            for j, ls in ((0, "-"), (1, "--")):
                ax.plot(t, err[:, j], ls, color=col, lw=1.0, label=f"{lab}, axis {j + 1}")
        ax.set_yscale("symlog", linthresh=1)
        ax.set(xlabel="t", ylabel="copy index: controller - ball", title=title or "copy-index error, one noisy run")
        ax.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        return save(fig, path)[0]


#: colours of the compensations of the restitution losses (:mod:`.inelastic`)
COMPENSATION_COLORS = {"none": "tab:red", "known": "tab:blue", "learned": "tab:green"}


def plot_inelastic(res: dict, path, show: bool = False) -> Path:
    """The settled error against e (a) and against the gains' scale (b), measured (markers) and in
    closed form (lines), and the estimate of e after 20 impacts against the truth (c).

    ``res`` is what :func:`billiard_unfolding.studies.inelastic.study` returns.
    """
    floor = 1e-6
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        for ax, sweep, key, label in ((axes[0], "e", "e", "restitution e"),
                                      (axes[1], "gains", "scale", "gain scale g (poles times g), e = 0.9")):
            rows = [r for r in res[sweep] if sweep != "e" or r["e"] < 1.0]
            x = np.array([r[key] for r in rows])
            for comp, col in COMPENSATION_COLORS.items():
                meas = np.maximum([r[comp] for r in rows], floor)
                ax.semilogy(x, meas, "osD"[list(COMPENSATION_COLORS).index(comp)], color=col, ms=6, mfc="none",
                            label=f"{comp} (hybrid model)")
                if comp != "learned":
                    ax.semilogy(x, np.maximum([r[f"{comp}_predicted"] for r in rows], floor), "-", color=col,
                                lw=1.2, label=f"{comp} (periodic orbit, closed form)")
            ax.set_xlabel(label)
            ax.set_ylabel("median |q - y| over t >= 50 s")
        axes[0].legend(fontsize=7)
        axes[0].set_title("(a) settled error against e")
        axes[1].set_title("(b) settled error against the gains")
        ax = axes[2]
        rows = [r for r in res["e"] if r["e"] < 1.0] + list(res["gains"])
        truth = np.array([r["e"] for r in rows])
        est = np.array([r["estimate_20"] for r in rows])
        ax.plot(truth, 100 * (est - truth) / truth, "s", color=COMPENSATION_COLORS["learned"], mfc="none")
        ax.axhline(1.0, color="0.5", ls=":", lw=1)
        ax.axhline(-1.0, color="0.5", ls=":", lw=1)
        ax.set_xlabel("true restitution e")
        ax.set_ylabel("estimate after 20 impacts - e  (% of e)")
        ax.set_title("(c) learned e (initial guess 1)")
        fig.tight_layout()
        out = save(fig, path)[0]
    if show:
        print(out)
    return out
