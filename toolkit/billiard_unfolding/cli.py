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
from .scenario import Scenario, paper_example
from .shape_cli import run_shape_simulation, shape_options, split_shape_options
from .table import Table

__all__ = ["main", "scenario_from_options", "scenario_options"]

_PAPER = paper_example()


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(package_name="billiard-unfolding")
def main() -> None:
    """Tracking in rectangular billiards by unfolding the table (Menini, Possieri, Tornambe).

    Every option defaults to the paper's Section 5 example; see the README for how its
    ambiguous data are read.  Start with:

        billiard-unfolding simulate --out run.csv
    """


def _floats(n: int, names: str):
    return {"nargs": n, "type": float, "metavar": names}


def scenario_options(f):
    """The options shared by ``simulate`` and ``cosim`` (the scenario)."""
    p = _PAPER
    opts = [
        click.option("--table", "table", **_floats(2, "L1 L2"), default=(p.table.L1, p.table.L2),
                     show_default=True, help="Table side lengths (> 0)."),
        click.option("--ball", **_floats(4, "Q1 Q2 DQ1 DQ2"),
                     default=(*p.q0, *p.dq0), show_default=True,
                     help="Initial ball position (in P) and velocity."),
        click.option("--copy", nargs=2, type=int, metavar="J1 J2", default=p.copy0, show_default=True,
                     help="Copy P_{J1,J2} of P_inf the ball starts in (Theorem 1 uses 0 0)."),
        click.option("--reference", **_floats(4, "Y1 Y2 DY1 DY2"),
                     default=(*p.reference.start, *p.reference.velocity), show_default=True,
                     help="Free-ball reference: start in P and velocity."),
        click.option("--observer-gains", **_floats(4, "L11 L12 L21 L22"), default=p.gains.observer,
                     show_default=True, help="Observer gains l_{j,1}, l_{j,2} (> 0)."),
        click.option("--controller-gains", **_floats(4, "K11 K12 K21 K22"), default=p.gains.controller,
                     show_default=True, help="Controller gains k_{j,1}, k_{j,2} (> 0)."),
        click.option("--observer", **_floats(4, "QH1 QH2 VH1 VH2"), default=(0.0, 0.0, 0.0, 0.0),
                     show_default=True, help="Initial observer state (unfolded)."),
        click.option("--horizon", type=float, metavar="T", default=p.horizon, show_default=True,
                     help="Final time (> 0)."),
        click.option("--points", type=int, metavar="N", default=p.points, show_default=True,
                     help="Output grid size (>= 2)."),
        click.option("--restitution", type=float, metavar="E", default=1.0, show_default=True,
                     help="Restitution coefficient e in (0, 1] (Remark 3)."),
        click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
                     help="Write the run to PATH (.csv or .npz)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def scenario_from_options(table, ball, copy, reference, observer_gains, controller_gains, observer,
                          horizon, points, restitution) -> Scenario:
    """Build a validated :class:`Scenario`; bad values become ``click.BadParameter``."""
    try:
        tab = Table(*table)
        return Scenario(
            table=tab,
            reference=FreeBallReference(tab, reference[:2], reference[2:]),
            gains=Gains(tuple(observer_gains), tuple(controller_gains)),
            q0=np.array(ball[:2]),
            dq0=np.array(ball[2:]),
            copy0=tuple(copy),
            qhat0=np.array(observer[:2]),
            vhat0=np.array(observer[2:]),
            horizon=horizon,
            points=points,
            restitution=restitution,
        )
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def print_summary(result, seconds: float) -> None:
    s = result.summary()
    click.echo(f"method            {s['method']}")
    click.echo(f"impacts           {s['impacts']}")
    click.echo(f"final |q - y|     {s['final_tracking_error']:.3e}  (in P)")
    click.echo(f"final |qinf-yinf| {s['final_tracking_error_inf']:.3e}  (in P_inf)")
    click.echo(f"final estimation  {s['final_estimation_error']:.3e}")
    if s["resting_contact"]:
        click.echo("ends in resting contact with an edge")
    click.echo(f"time taken        {seconds:.3f} s")


def report_run(result, seconds: float, out) -> None:
    """Print the summary of a run and save it to ``out`` (``.csv``/``.npz``) if given."""
    print_summary(result, seconds)
    if out is not None:
        try:
            path = result.save(out)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--out") from None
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
    t0 = time.perf_counter()
    try:
        result = run(scenario, method=method)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    report_run(result, time.perf_counter() - t0, out)
    if figure is not None:
        from .plotting import plot_run

        click.echo(f"wrote {plot_run(result, figure)}")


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
