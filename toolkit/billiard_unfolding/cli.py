"""The ``billiard-unfolding`` command line (click).

Subcommands live next to what they run; each is a plain click command registered on
:data:`main` here, so ``billiard-unfolding --help`` lists them all.
"""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from .controller import Gains
from .reference import FreeBallReference
from .scenario import SCENARIOS, Scenario, named_scenario, paper_example
from .shape_cli import run_shape_simulation, shape_options, split_shape_options
from .table import Table

__all__ = ["main", "scenario_from_options", "scenario_options"]

_PAPER = paper_example()


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="billiard-unfolding")
def main() -> None:
    """Tracking in rectangular billiards by unfolding the table (Menini, Possieri, Tornambe).

    Every scenario option defaults to a named scenario, the paper's Section 5 example
    (--scenario paper; the user guide says how its ambiguous data are read).  Start with:

        billiard-unfolding simulate --out run.csv
    """


def _floats(n: int, names: str):
    return {"nargs": n, "type": float, "metavar": names}


def _show(v) -> str:
    return " ".join(f"{x:g}" for x in v)


def _pair(v) -> str:
    return ", ".join(f"{x:.6g}" for x in v)


def scenario_options(f):
    """The options shared by ``simulate`` and ``cosim`` (the scenario).

    Every option but ``--scenario`` defaults to the named scenario's value (``paper``); a
    ball given with ``--ball`` starts in ``P_{0,0}`` unless ``--copy`` says otherwise.
    """
    p = _PAPER
    opts = [
        click.option("--scenario", "scenario", type=click.Choice(list(SCENARIOS)), default="paper",
                     show_default=True,
                     help="Named scenario the other options change: "
                          + "; ".join(f"{k}: {v}" for k, v in SCENARIOS.items()) + "."),
        click.option("--table", "table", **_floats(2, "L1 L2"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.table.lengths)}", help="Table side lengths (> 0)."),
        click.option("--ball", **_floats(4, "Q1 Q2 DQ1 DQ2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.q0, *p.dq0))} in copy {_show(p.copy0)}",
                     help="Initial ball position (in P) and velocity; starts in copy P_{0,0} unless --copy is given."),
        click.option("--copy", nargs=2, type=int, metavar="J1 J2", default=None,
                     show_default="0 0 with --ball, else the scenario's",
                     help="Copy P_{J1,J2} of P_inf the ball starts in (Theorem 1 uses 0 0)."),
        click.option("--reference", **_floats(4, "Y1 Y2 DY1 DY2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.reference.start, *p.reference.velocity))}",
                     help="Free-ball reference: start in P and velocity."),
        click.option("--observer-gains", **_floats(4, "L11 L12 L21 L22"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.gains.observer)}",
                     help="Observer gains l_{j,1}, l_{j,2} (> 0)."),
        click.option("--controller-gains", **_floats(4, "K11 K12 K21 K22"), default=None,
                     show_default=f"the scenario's, paper: {_show(p.gains.controller)}",
                     help="Controller gains k_{j,1}, k_{j,2} (> 0)."),
        click.option("--observer", **_floats(4, "QH1 QH2 VH1 VH2"), default=None,
                     show_default=f"the scenario's, paper: {_show((*p.qhat0, *p.vhat0))}",
                     help="Initial observer state (unfolded)."),
        click.option("--horizon", type=float, metavar="T", default=None,
                     show_default=f"the scenario's, paper: {p.horizon:g}", help="Final time (> 0)."),
        click.option("--points", type=int, metavar="N", default=None,
                     show_default=f"the scenario's, paper: {p.points}", help="Output grid size (>= 2)."),
        click.option("--restitution", type=float, metavar="E", default=None,
                     show_default=f"the scenario's, paper: {p.restitution:g}",
                     help="Restitution coefficient e in (0, 1] (Remark 3)."),
        click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
                     help="Write the run to PATH (.csv or .npz)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def scenario_from_options(scenario="paper", table=None, ball=None, copy=None, reference=None,
                          observer_gains=None, controller_gains=None, observer=None, horizon=None,
                          points=None, restitution=None) -> Scenario:
    """Build a validated :class:`Scenario` from the named one and the options given.

    An option left as ``None`` keeps the named scenario's value; a ``ball`` given without
    ``copy`` starts in ``P_{0,0}``; with a new ``table`` and no ``reference`` the scenario's
    reference (start and velocity) is kept on the new table.  Bad values become
    ``click.BadParameter``.

    Examples
    --------
    >>> scenario_from_options().copy0
    (0, 2)
    >>> s = scenario_from_options(table=(2.5, 1.7), ball=(0.3, 1.2, 0.9, -0.7))
    >>> s.copy0, s.q0_inf.tolist()
    ((0, 0), [0.3, 1.2])
    >>> scenario_from_options(ball=(0.3, 0.2, 0, 0), copy=(1, 0)).q0_inf.tolist()
    [5.7, 0.2]
    """
    try:
        base = named_scenario(scenario)
        tab = Table(*table) if table is not None else base.table
        if reference is not None:
            ref = FreeBallReference(tab, reference[:2], reference[2:])
        elif table is not None:
            ref = FreeBallReference(tab, base.reference.start, base.reference.velocity)
        else:
            ref = base.reference
        q0, dq0, copy0 = base.q0, base.dq0, base.copy0
        if ball is not None:
            q0, dq0, copy0 = np.array(ball[:2]), np.array(ball[2:]), (0, 0)
        if copy is not None:
            copy0 = tuple(copy)
        gains = Gains(tuple(observer_gains) if observer_gains is not None else base.gains.observer,
                      tuple(controller_gains) if controller_gains is not None else base.gains.controller)
        qhat0, vhat0 = (np.array(observer[:2]), np.array(observer[2:])) if observer is not None \
            else (base.qhat0, base.vhat0)
        return Scenario(
            table=tab,
            reference=ref,
            gains=gains,
            q0=q0,
            dq0=dq0,
            copy0=copy0,
            qhat0=qhat0,
            vhat0=vhat0,
            horizon=base.horizon if horizon is None else horizon,
            points=base.points if points is None else points,
            restitution=base.restitution if restitution is None else restitution,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def print_summary(result, seconds: float, scenario: Scenario | None = None) -> None:
    s = result.summary()
    click.echo(f"method            {s['method']}")
    if scenario is not None:
        c = scenario.copy0
        click.echo(f"start copy        P_{{{c[0]},{c[1]}}}  (q(0) = ({_pair(scenario.q0)}) in P, "
                   f"q_inf(0) = ({_pair(scenario.q0_inf)}); --copy J1 J2 to change)")
    click.echo(f"impacts           {s['impacts']}")
    click.echo(f"final |q - y|     {s['final_tracking_error']:.3e}  (in P)")
    click.echo(f"final |qinf-yinf| {s['final_tracking_error_inf']:.3e}  (in P_inf)")
    click.echo(f"final estimation  {s['final_estimation_error']:.3e}")
    if s["resting_contact"]:
        click.echo("ends in resting contact with an edge")
    click.echo(f"time taken        {seconds:.3f} s")


#: figure formats ``--figure`` accepts
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def check_out(path, param_hint: str = "--out", suffixes=(".csv", ".npz")):
    """Check before any work that ``path`` can be written (``click.BadParameter`` if not)."""
    from ._validate import writable_file

    if path is None:
        return None
    try:
        return writable_file("output path", path, suffixes)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from None


def check_out_dir(path, param_hint: str = "--out"):
    """Check before any work that the folder ``path`` exists or can be created, and accepts files."""
    from ._validate import writable_dir

    if path is None:
        return None
    try:
        return writable_dir("output directory", path)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from None


def report_run(result, seconds: float, out, scenario: Scenario | None = None) -> None:
    """Print the summary of a run (with the start copy of ``scenario``) and save it to ``out`` if given."""
    print_summary(result, seconds, scenario)
    if out is not None:
        try:
            path = result.save(out)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--out") from None
        except OSError as exc:
            raise click.ClickException(f"could not write --out {out}: {exc.strerror or exc}") from None
        click.echo(f"wrote {path}")


@main.command()
@scenario_options
@click.option("--method", type=click.Choice(["hybrid", "exact"]), default="hybrid", show_default=True,
              help="hybrid: CasADi model in P with impacts as events; exact: closed form in P_inf.")
@click.option("--figure", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also draw the run (P_inf, P, inputs, errors) to this PNG/PDF.")
@shape_options
@click.pass_context
def simulate(ctx, out, method, figure, **kw) -> None:
    """Simulate the closed loop with controller (4) and print a summary."""
    from . import simulate as run

    shape_kw = split_shape_options(ctx, kw)
    if shape_kw["shape"] != "rectangle":  # the tables beyond the rectangle (shape_cli.py)
        run_shape_simulation(shape_kw, method=method, horizon=kw["horizon"], points=kw["points"], out=out,
                             figure=figure)
        return
    scenario = scenario_from_options(**kw)

    def draw(result, path):
        from .plotting import plot_run

        return plot_run(result, path)

    run_and_report(lambda: run(scenario, method=method), out, figure, draw, scenario)


def run_and_report(run, out, figure, draw, scenario: Scenario | None = None) -> None:
    """Check ``--out`` / ``--figure``, run (timed), print the summary, save, draw (``simulate``, rectangle or shape)."""
    check_out(out)
    check_out(figure, "--figure", FIGURE_SUFFIXES)
    t0 = time.perf_counter()
    try:
        result = run()
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    except RuntimeError as exc:  # the integrator gave up; the message names the cause
        raise click.ClickException(f"the simulation failed: {exc}") from None
    report_run(result, time.perf_counter() - t0, out, scenario)
    if figure is not None:
        click.echo(f"wrote {draw(result, figure)}")


def _register() -> None:
    """Attach the subcommands that live in other modules (imported lazily by click)."""
    import importlib

    for module, name in (
        ("billiard_unfolding.verify", "verify"),
        ("billiard_unfolding.fmu.cli", "fmu"),
        ("billiard_unfolding.cosim.cli", "cosim"),
        ("billiard_unfolding.repro", "reproduce"),
        ("billiard_unfolding.studies.cli", "sweep"),
        ("billiard_unfolding.studies.cli", "compare"),
        ("billiard_unfolding.studies.cli", "examples"),
    ):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue  # that part of the toolkit is not installed in this tree
            raise
        cmd = getattr(mod, name, None)
        if cmd is not None:
            main.add_command(cmd, name)


_register()
