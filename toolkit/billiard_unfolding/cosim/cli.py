"""``billiard-unfolding cosim``: the closed loop co-simulated with the controller FMU."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..cli import (
    check_out,
    compensation_options,
    report_run,
    scenario_from_options,
    scenario_options,
    with_compensation,
)

__all__ = ["cosim"]


@click.command()
@scenario_options
@click.option(
    "--step",
    "step",
    type=float,
    metavar="H",
    default=0.01,
    show_default=True,
    help="Communication step size (> 0); u is held over each step.",
)
@click.option("--fmi", type=click.Choice(["2", "3"]), default="2", show_default=True, help="FMI version.")
@click.option(
    "--plant",
    type=click.Choice(["fmu", "casadi"]),
    default="fmu",
    show_default=True,
    help="fmu: the RectangularBilliard FMU; casadi: the CasADi hybrid model's plant (events), stepped with u held.",
)
@click.option(
    "--observer-discretisation",
    "observer_kind",
    type=click.Choice(["discrete", "hold"]),
    default="discrete",
    show_default=True,
    help="Controller FMU's observer: discretised for the zero-order hold (converges), or the continuous one "
    "integrated with the sample held (O(h) offset).",
)
@click.option("--saturation", type=float, metavar="U", default=None, help="Bound |u_j| <= U (> 0); default none.")
@click.option(
    "--fmu-dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where the FMUs are (built there if missing or stale). Default: $BILLIARD_FMU_DIR, else a folder below "
    "the current one that `fmu build --out` wrote, else build/fmu; the run says which.",
)
@click.option(
    "--ssp",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Also write DIR/closed_loop.ssp (both FMUs connected) and run it with fmpy.",
)
@compensation_options
def cosim(out, step, fmi, plant, observer_kind, saturation, fmu_dir, ssp, compensation, restitution_guess,
          **kw) -> None:
    """Co-simulate controller FMU and plant (fmpy); same options and CSV columns as simulate."""
    from .loop import cosimulate

    scenario = with_compensation(scenario_from_options(**kw), compensation, restitution_guess)
    if not 0 < step <= scenario.horizon:
        raise click.BadParameter(f"must be in (0, T] with T = --horizon {scenario.horizon:g}, got {step}",
                                 param_hint="--step")
    check_out(out)
    if ssp is not None:
        check_out(Path(ssp) / "closed_loop.ssp", "--ssp", (".ssp",))
    spacing = scenario.horizon / (scenario.points - 1)
    if step > spacing * (1 + 1e-9):
        # the output times are communication points too: say so instead of reporting --step
        click.echo(f"note: the {scenario.points} output points are also communication points, so the "
                   f"steps are at most T/(N-1) = {spacing:.6g} s, not --step {step:g}")
    from .loop import ensure_fmus, locate_fmus

    fmu_dir, where = locate_fmus(fmu_dir)
    click.echo(where)
    try:
        ensure_fmus(fmu_dir)  # builds only what is missing or stale, before the run is timed
    except RuntimeError as exc:
        raise click.ClickException(f"building the FMUs failed: {exc}") from None
    t0 = time.perf_counter()
    try:
        sat = float("inf") if saturation is None else saturation
        result = cosimulate(scenario, step=step, fmi=int(fmi), plant=plant, fmu_dir=fmu_dir, saturation=sat,
                            observer=observer_kind)
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    except RuntimeError as exc:
        raise click.ClickException(f"the co-simulation failed: {exc}") from None
    report_run(result, time.perf_counter() - t0, out, scenario)
    if ssp is not None:
        from .ssp import run_ssp, write_ssp

        path = write_ssp(scenario, ssp, fmi=2, step=step, fmu_dir=fmu_dir)  # fmpy's SSP runner: FMI 2
        click.echo(f"wrote {path}")
        res = run_ssp(path, scenario.horizon, step)
        click.echo(
            f"fmpy simulate_ssp: {len(res)} rows, final q = ({res['plant.q1'][-1]:.6g}, {res['plant.q2'][-1]:.6g})"
        )
