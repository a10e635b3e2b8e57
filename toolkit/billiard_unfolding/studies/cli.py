"""``billiard-unfolding sweep SPEC.toml``, ``compare`` and ``examples`` (click)."""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import click

__all__ = ["TABLE_COLUMNS", "compare", "compare_spec", "convergence_lines", "example_specs", "examples",
           "robustness_report", "sweep"]

#: What the sweep engine imports from the ``studies`` extra.
EXTRA_MODULES = ("pandas", "dask.distributed", "pyarrow", "tqdm")


def require_studies_extra(command: str) -> None:
    """Fail in one line, naming the extra to install, when a module of the extra is missing."""
    missing = []
    for name in EXTRA_MODULES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise click.ClickException(
            f"`{command}` needs the studies extra ({', '.join(missing)} not installed): "
            "pip install 'billiard-unfolding[studies]'")


def example_specs() -> dict[str, Path]:
    """The example specs shipped with the package, by name: ``example_<name>.toml`` -> ``name``."""
    from .._resources import resource_dir

    folder = resource_dir(__package__, "the example sweep specs")
    return {p.stem.removeprefix("example_"): p for p in sorted(folder.glob("example_*.toml"))}


def _spec_path(spec_path, example):
    if example is None:
        return spec_path
    if spec_path is not None:
        raise click.UsageError("give SPEC.toml or --example NAME, not both")
    return example_specs()[example]


def _example_option(hint: str):
    return click.option("--example", type=click.Choice(sorted(example_specs())), default=None,
                        help=f"Run a shipped example spec instead of SPEC.toml (see `billiard-unfolding examples`; "
                             f"{hint}).")

_OUT_HELP = "Output directory (part files, table, figures)."


def _run(spec, out, scheduler, workers, fmt, fresh, progress, connect_timeout=5.0):
    from .._validate import writable_dir
    from .engine import OutputInUseError, SchedulerError, run_sweep

    try:
        writable_dir("output directory", out)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--out") from None
    try:
        return run_sweep(spec, out, scheduler=scheduler, workers=workers, fmt=fmt, fresh=fresh,
                         progress=progress, connect_timeout=connect_timeout)
    except SchedulerError as exc:
        raise click.ClickException(str(exc)) from None
    except OutputInUseError as exc:
        raise click.UsageError(f"--out {exc.out} holds the parts of a different sweep (the spec or the options "
                               "changed); give another --out DIR, or add --fresh to discard them") from None
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None


def _failed(run) -> None:
    """Exit non-zero (after the outputs are written) if any scenario of ``run`` raised."""
    t = run.table
    bad = t[t["error"] != ""]
    if len(bad):
        causes = bad["error"].value_counts()
        lines = [f"  {n} x {msg}" for msg, n in causes.head(3).items()]
        raise click.ClickException(f"{len(bad)} of {len(t)} scenario(s) failed; causes:\n" + "\n".join(lines))


def _report_run(run) -> None:
    t = run.table
    click.echo(f"scenarios {len(t)} in {len(run.computed) + len(run.skipped)} batches "
               f"({len(run.computed)} computed, {len(run.skipped)} reused from earlier part files)")
    for method, g in t.groupby("method", sort=True):
        click.echo(f"  {method or 'failed':8s} {len(g):6d} runs, {g['converged'].mean():6.1%} converged")
    bad = t[t["error"] != ""]
    if len(bad):
        click.echo(f"{len(bad)} scenario(s) raised; first: sid {bad['sid'].iloc[0]}: {bad['error'].iloc[0]}")
    click.echo(f"wrote {run.path}")


#: The table's columns for the spec keys ``restitution`` and ``sampling_period`` (the spec's
#: short names, which the table and its figures use).
TABLE_COLUMNS = {"restitution": "e", "sampling_period": "h"}


def convergence_lines(table) -> list[str]:
    """Per value of the swept ``e`` and ``h`` (and the other swept parameters): runs, success, medians.

    The terminal form of the convergence table of ``report.html``
    (:func:`~billiard_unfolding.studies.metrics.convergence_by_group`); empty if neither varies.
    """
    from .metrics import convergence_by_group

    cols = [c for c in ("h", "e") if c in table and table[c].nunique() > 1]
    if not cols or not (table["error"] == "").any():
        return []
    g = convergence_by_group(table[table["error"] == ""], cols[0])
    keys = [c for c in g.columns if c not in ("runs", "success_rate", "t_conv_median", "final_error_median")]
    head = "".join(f"{k:>10s}" for k in keys)
    lines = ["", f"{head} {'runs':>5s} {'converged':>10s} {'t_conv median':>14s} {'final|q-y| median':>18s}"]
    for _, r in g.iterrows():
        n_ok, n = round(r["success_rate"] * r["runs"]), int(r["runs"])
        t = "never" if math.isnan(r["t_conv_median"]) else f"{r['t_conv_median']:.2f}"
        lines.append("".join(f"{r[k]:>10g}" if isinstance(r[k], float) else f"{r[k]!s:>10s}" for k in keys)
                     + f" {n:5d} {f'{n_ok} of {n}':>10s} {t:>14s}"
                     f" {r['final_error_median']:18.3g}")
    lines.append("(e = restitution, h = sampling_period: the table's names for the spec's keys; "
                 "t_conv median over the runs that converged)")
    return lines


def _sweep_figures(table, out: Path) -> list[Path]:
    from .plots import plot_convergence_vs, plot_success_map

    paths = []
    for col, label, name in (("e", "restitution e", "convergence_vs_e"),
                             ("h", "sampling period h", "convergence_vs_h")):
        if table[col].nunique() > 1:
            paths.append(plot_convergence_vs(table, col, out / f"{name}.png", label))
    if len({(a, b) for a, b in zip(table["q1"], table["q2"], strict=True)}) > 1:
        paths.append(plot_success_map(table, out / "success_map.png"))
    return paths


_common = [
    click.option("--scheduler", metavar="ADDRESS", default=None,
                 help="Address of a running Dask scheduler (tcp://host:8786); default: a LocalCluster."),
    click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True,
                 help="Worker processes of the LocalCluster (1 thread each)."),
    click.option("--format", "fmt", type=click.Choice(["parquet", "csv"]), default="parquet",
                 show_default=True, help="Format of the assembled table."),
    click.option("--fresh", is_flag=True, help="Discard part files of an earlier run in --out."),
    click.option("--no-progress", is_flag=True, help="No progress bar."),
    click.option("--connect-timeout", type=click.FloatRange(0.1, 3600), default=5.0, show_default=True,
                 metavar="SECONDS", help="How long to wait for the --scheduler to answer."),
]


def _common_options(f):
    for o in reversed(_common):
        f = o(f)
    return f


@click.command()
@click.argument("spec_path", metavar="[SPEC.toml]", required=False,
                type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_example_option("e.g. --example sweep")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help=_OUT_HELP + "  [default: out/sweeps/<spec name>]")
@_common_options
@click.option("--no-plots", is_flag=True, help="Do not draw the figures.")
def sweep(spec_path, example, out, scheduler, workers, fmt, fresh, no_progress, connect_timeout,
          no_plots) -> None:
    """Run the scenarios of SPEC.toml on Dask and write the metrics table and figures.

    A grid and/or a seeded random sample over table size, gains, reference, initial
    states, restitution, measurement noise, saturation and sampling period (format: the user
    guide, docs/guide/studies.md).  Finished batches are kept in OUT/parts; re-running the
    same command resumes an interrupted sweep.
    """
    from .spec import load_spec

    spec_path = _spec_path(spec_path, example)
    if spec_path is None:
        raise click.UsageError("give SPEC.toml or --example NAME (`billiard-unfolding examples` lists them)")
    require_studies_extra("sweep")
    try:
        spec = load_spec(spec_path)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="SPEC.toml") from None
    out = out if out is not None else Path("out") / "sweeps" / spec.name
    run = _run(spec, out, scheduler, workers, fmt, fresh, not no_progress, connect_timeout)
    _report_run(run)
    for line in convergence_lines(run.table):
        click.echo(line)
    ok = (run.table["error"] == "").any()
    figures = _sweep_figures(run.table, out) if not no_plots and ok else []
    for p in figures:
        click.echo(f"wrote {p}")
    from .report import write_sweep_report

    click.echo(f"wrote {write_sweep_report(run.table, out, figures, title=spec.name)}")
    _failed(run)


def compare_spec(samples: int = 12, h: float = 0.01, horizon: float = 60.0, seed: int = 1,
                 restitution: float = 1.0, compensation=()):
    """The default comparison set: the paper's example from random initial ball states.

    ``samples`` random ball states (position uniform in P, velocity in [-1, 1]^2, copy
    ``P_00``), each run by the three controllers at sampling period ``h`` on edges of
    restitution ``restitution``; the unfolding controller also with each compensation of
    the restitution losses in ``compensation`` (``"known"``, ``"learned"``: e learned from
    the guess 1).
    """
    from .spec import SweepSpec

    spec = SweepSpec.from_dict({
        "sweep": {"seed": seed, "samples": samples, "batch_size": max(1, samples // 2), "name": "compare"},
        "base": {"horizon": horizon, "sampling_period": h, "copy": [0, 0], "restitution": restitution},
        "grid": {"compensation": list(compensation)} if list(compensation) else {},
        "random": {"ball": [[0.0, 3.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]},
    }, name="compare")
    return _with_controllers(spec)  # the three controllers, the unfolding one with each compensation


def _with_controllers(spec):
    """The spec with its controller axis replaced by the compared controllers.

    The three controllers run every scenario.  A spec that names compensations of the
    restitution losses (``compensation`` in ``[base]`` or alone in ``[grid]``) compares the
    unfolding controller with each of them, and without (controller (4)), beside the naive
    and mirror controllers (which have none).
    """
    from dataclasses import replace

    comps = [spec.base.get("compensation", "none")]
    grid = {}
    for key, values in spec.grid.items():
        if "compensation" in key and key != ("compensation",):
            others = [k for k in key if k != "compensation"]
            raise ValueError("compare runs each compensation beside the three controllers: give compensation "
                             f"alone in [grid] (or in [base]), not together with {others}")
        if key == ("compensation",):
            comps += [v[0] for v in values]
        elif key != ("controller",):
            grid[key] = values
    comps = [c for c in dict.fromkeys(comps) if c != "none"]
    base = {k: v for k, v in spec.base.items() if k != "compensation"}
    if comps:
        pairs = [("unfolding", "none"), *(("unfolding", c) for c in comps), ("naive", "none"), ("mirror", "none")]
        return replace(spec, base=base, grid={("controller", "compensation"): pairs, **grid})
    return replace(spec, base=base, grid={("controller",): [("unfolding",), ("naive",), ("mirror",)], **grid})


def _variants(table):
    """The compared variants of a comparison's table: the controller, with its compensation if any."""
    if "compensation" not in table or (table["compensation"] == "none").all():
        return table
    table = table.copy()
    table["controller"] = [c if comp == "none" else f"{c}+{comp}"
                           for c, comp in zip(table["controller"], table["compensation"], strict=True)]
    return table


def _fmt_t(x: float) -> str:
    return "never" if math.isinf(x) else f"{x:.2f}"


@click.command()
@click.argument("spec_path", metavar="[SPEC.toml]", required=False,
                type=click.Path(exists=True, dir_okay=False, path_type=Path))
@_example_option("e.g. --example robustness")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default="out/compare",
              show_default=True, help=_OUT_HELP)
@click.option("--samples", type=click.IntRange(1, 100_000), default=12, show_default=True,
              help="Random initial states of the default set (ignored with SPEC.toml).")
@click.option("--sampling-period", "h", type=float, default=0.01, show_default=True,
              help="Sampling period h of the default set (ignored with SPEC.toml).")
@click.option("--horizon", type=float, default=60.0, show_default=True,
              help="Horizon T of the default set (ignored with SPEC.toml).")
@click.option("--restitution", type=float, default=1.0, show_default=True,
              help="Coefficient of restitution e in (0, 1] of the default set's edges (ignored with SPEC.toml).")
@click.option("--compensation", "compensations", type=click.Choice(["known", "learned"]), multiple=True,
              help="Also run the unfolding controller with this compensation of the restitution losses "
                   "(repeatable; default set: e learned from the guess 1; ignored with SPEC.toml, whose "
                   "compensation key does the same).")
@_common_options
def compare(spec_path, example, out, samples, h, horizon, restitution, compensations, scheduler, workers, fmt,
            fresh, no_progress, connect_timeout) -> None:
    """Run the unfolding, naive and mirror controllers on the same scenarios and compare them.

    Without SPEC.toml: the paper's example from --samples random initial ball states,
    sampled at --sampling-period.  With SPEC.toml: its scenarios, each run by the three
    controllers (its sampling period must be > 0).  Where the spec (or --compensation) names
    compensations of the restitution losses, the unfolding controller runs with each of them
    and without, listed as e.g. ``unfolding+known``.  Prints per controller the success
    rate, the median and 95th-percentile convergence time (runs that do not converge count
    as never), the peak |u| and the median final error; writes the table, summary.csv
    and compare.png to --out.
    """
    from .metrics import compare_summary
    from .plots import plot_compare
    from .spec import check_scenarios, load_spec

    spec_path = _spec_path(spec_path, example)
    require_studies_extra("compare")
    try:
        if spec_path is None:
            spec = compare_spec(samples=samples, h=h, horizon=horizon, restitution=restitution,
                                compensation=compensations)
        else:
            spec = _with_controllers(load_spec(spec_path))
        check_scenarios(spec)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    run = _run(spec, out, scheduler, workers, fmt, fresh, False if no_progress else "compare", connect_timeout)
    _report_run(run)
    if not (run.table["error"] == "").any():
        _failed(run)
    table = _variants(run.table)
    summary = compare_summary(table)
    click.echo("")
    width = max([10, *(len(c) for c in summary["controller"])])
    click.echo(f"{'controller':<{width}s} {'runs':>5s} {'success':>8s} {'t_conv median':>14s} {'t_conv p95':>11s} "
               f"{'peak|u| median':>15s} {'peak|u| max':>12s} {'final|q-y| median':>18s}")
    for _, r in summary.iterrows():
        click.echo(f"{r['controller']:<{width}s} {r['runs']:5d} {r['success_rate']:8.1%} "
                   f"{_fmt_t(r['t_conv_median']):>14s} {_fmt_t(r['t_conv_p95']):>11s} "
                   f"{r['peak_u_median']:15.3f} {r['peak_u_max']:12.3f} {r['final_error_median']:18.2e}")
    summary.to_csv(out / "summary.csv", index=False)
    click.echo(f"wrote {out / 'summary.csv'}")
    click.echo(f"wrote {plot_compare(table, out / 'compare.png')}")
    if run.table["noise_std"].nunique() > 1:
        for line in robustness_report(run.table, out):
            click.echo(line)
    _failed(run)


def _cell(med: float, p95: float) -> str:
    return f"{med:8.2g} {p95:8.2g}"


def robustness_report(table, out: Path, max_frac: float = 0.05) -> list[str]:
    """The noise x saturation table of a comparison, ``robustness.csv`` and ``robustness.png``.

    Per noise level and saturation, per controller: the median over the runs of the
    median ``|q - y|`` over the last 10 s, and the 95th percentile over the runs of its
    95th percentile (:func:`~billiard_unfolding.studies.robustness.robustness_summary`).
    The figure adds the copy-index error over time of one run (the table's first
    unfolding scenario without saturation, at the largest noise up to ``max_frac`` of the
    shorter side) with the rule before the filter and with the filter.
    """
    import numpy as np

    from .plots import plot_robustness
    from .robustness import copy_error_runs, robustness_summary
    from .spec import build_scenario

    rob = robustness_summary(table)
    order = ("unfolding", "mirror", "naive")
    ctls = sorted(dict.fromkeys(rob["controller"]), key=lambda c: order.index(c) if c in order else len(order))
    lines = ["", "settled tracking error |q - y| over the last 10 s: median over runs, p95 over runs of each run's p95",
             f"{'noise_std':>9s} {'/L_min':>6s} {'saturation':>10s}  "
             + "  ".join(f"{c + ' median':>8s} {'p95':>8s}".rjust(17) for c in ctls)]
    keys = sorted({(n, s) for n, s in zip(rob["noise_std"], rob["saturation"], strict=True)},
                  key=lambda k: (k[0], -k[1]))  # per noise level: no saturation first
    for noise, sat in keys:
        g = rob[(rob["noise_std"] == noise) & (rob["saturation"] == sat)]
        g = g.set_index("controller")
        cells = "  ".join(_cell(g.loc[c, "tail_median"], g.loc[c, "tail_p95"]).rjust(17) if c in g.index
                          else " " * 17 for c in ctls)
        lines.append(f"{noise:9.3g} {g['noise_frac'].iloc[0]:6.1%} {'none' if math.isinf(sat) else f'{sat:g}':>10s}"
                     f"  {cells}")
    rob.to_csv(out / "robustness.csv", index=False)
    lines.append(f"wrote {out / 'robustness.csv'}")
    t = table[(table["controller"] == "unfolding") & ~np.isfinite(table["saturation"].to_numpy(float))].copy()
    frac = t["noise_std"] / np.minimum(t["L1"], t["L2"])
    t = t[frac <= max_frac + 1e-12]
    if len(t):
        row = t.loc[t["noise_std"].idxmax()].to_dict()
        sc = build_scenario(row)
        runs = copy_error_runs(sc, row["noise_std"], row["h"], seed=row["noise_seed"])
        for est, (_, err) in runs.items():
            lines.append(f"copy-index error, {est:10s} (sid {row['sid']}, noise_std {row['noise_std']:g}): "
                         f"wrong in {np.mean(np.any(err != 0, axis=1)):.2%} of the samples, "
                         f"at the end {err[-1].tolist()}, max |error| {np.abs(err).max(axis=0).tolist()}")
        title = f"copy-index error, noise_std {row['noise_std']:g} (sid {row['sid']})"
    else:
        runs, title = {}, ""
    lines.append(f"wrote {plot_robustness(rob, runs, out / 'robustness.png', title)}")
    return lines



@click.command()
def examples() -> None:
    """List the example specs shipped with the package: name, file, and its header (how to run it)."""
    for name, path in example_specs().items():
        click.echo(f"{name}  ({path})")
        for line in path.read_text(encoding="utf-8").splitlines():
            if not line.startswith("#"):
                break
            click.echo("    " + line.removeprefix("#").removeprefix(" "))
