"""``billiard-unfolding fmu build|validate``."""

from __future__ import annotations

from pathlib import Path

import click

__all__ = ["fmu"]


@click.group()
def fmu() -> None:
    """Build and validate the FMUs of the controller and the billiard plant."""


@fmu.command()
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Output directory: writes DIR/fmi2/*.fmu and DIR/fmi3/*.fmu.",
)
def build(out: Path) -> None:
    """Build UnfoldingController and RectangularBilliard for FMI 2.0 and 3.0 (ME + CS)."""
    from ..cli import check_out_dir
    from .build import MODELS, VERSIONS, BuildError, build_fmu

    check_out_dir(out)
    n = len(VERSIONS) * len(MODELS)
    click.echo(f"building {n} FMUs into {out} (generating C with CasADi and compiling: about 10 s each)")
    for i, (v, m) in enumerate(((v, m) for v in VERSIONS for m in MODELS), 1):
        try:
            p = build_fmu(m, v, out)
        except BuildError as exc:
            raise click.ClickException(str(exc)) from None
        click.echo(f"[{i}/{n}] wrote {p}")


@fmu.command()
@click.argument(
    "files", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
def validate(files: tuple[Path, ...]) -> None:
    """fmpy's validate_fmu plus a run of each interface type; exit status = number of problems."""
    from .validate import validate as check

    total = 0
    for f in files:
        problems = check(f)
        total += len(problems)
        click.echo(f"{f}: {len(problems)} problem(s)")
        for p in problems:
            click.echo(f"  - {p}")
    if total:
        raise SystemExit(min(total, 255))
