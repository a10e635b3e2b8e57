"""``billiard-unfolding verify``: run the SymPy checks of every claim of the paper.

After the paper's claims it checks the claims beyond the paper that the toolkit adds
(:data:`~billiard_unfolding.derivations.EXTENSION_CLAIM_IDS`: the compensation of the
restitution losses).  Prints one row per claim (id | equation | verdict | evidence, with the correction for a
claim that fails as printed); ``--json PATH`` writes every result, one object per claim.
The checks live in :mod:`billiard_unfolding.derivations` (imported only when the command
runs, so the rest of the command line does not pay for SymPy).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

__all__ = ["results_json", "verify"]


def results_json(results, timings=None) -> list[dict]:
    """The JSON document ``verify --json`` writes: a list with one object per claim."""
    claims = []
    for r in results:
        d = r.to_dict()
        if timings is not None:
            d["seconds"] = round(timings.get(r.id, 0.0), 4)
        claims.append(d)
    return claims


@click.command()
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write all results to PATH as JSON (one object per claim).")
@click.option("--only", "only", multiple=True, metavar="ID",
              help="Check only this claim id (repeatable); default: all claims.")
@click.option("--width", type=int, default=None, metavar="N",
              help="Truncate table rows to N characters.")
@click.option("--shapes", is_flag=True, default=False,
              help="Also check the claims of the tables beyond the rectangle (triangles, boxes).")
def verify(json_path, only, width, shapes) -> None:
    """Check every claim of the paper symbolically and print the verdicts."""
    from .cli import check_out
    from .derivations import CLAIM_IDS, EXTENSION_CLAIM_IDS, format_table, run_claims, run_extension_claims

    check_out(json_path, "--json", None)
    valid = list(CLAIM_IDS) + list(EXTENSION_CLAIM_IDS)
    if shapes:
        from .derivations import shape_claim_ids

        valid += list(shape_claim_ids())
    bad = [i for i in only if i not in valid]
    if bad:
        raise click.BadParameter(f"unknown claim id(s) {bad}; valid ids: {', '.join(valid)}",
                                 param_hint="--only")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    paper_only = [i for i in only if i in CLAIM_IDS]
    results = run_claims(only=paper_only or None, timings=timings) if paper_only or not only else []
    extension = [i for i in only if i in EXTENSION_CLAIM_IDS] or ([] if only else list(EXTENSION_CLAIM_IDS))
    if extension:
        results += run_extension_claims(only=extension, timings=timings)
    if shapes:
        from .derivations import run_shape_claims

        shape_ids = [i for i in only if i in shape_claim_ids()] or ([] if only else list(shape_claim_ids()))
        if shape_ids:  # the slow part (tens of seconds): one progress line per claim, on stderr
            click.echo(f"checking {len(shape_ids)} claims of the tables beyond the rectangle:", err=True)
        for k, cid in enumerate(shape_ids, 1):
            results += run_shape_claims(only=[cid], timings=timings)
            click.echo(f"  [{k}/{len(shape_ids)}] {cid}: {results[-1].verdict} ({timings[cid]:.1f} s)", err=True)
    dt = time.perf_counter() - t0
    click.echo(format_table(results, width=width))
    doc = results_json(results, timings)
    fails = [r.id for r in results if r.verdict == "fails"]
    unverified = [r.id for r in results if r.verdict == "fails" and not r.correction_verified]
    click.echo(f"\n{len(results)} claims: {len(results) - len(fails)} hold, {len(fails)} fail as printed "
               f"(corrections verified: {len(fails) - len(unverified)}/{len(fails)}); {dt:.2f} s")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(doc, indent=2) + "\n")
        click.echo(f"wrote {json_path}")
    if unverified:
        raise click.ClickException(f"corrections not verified for {unverified}")
