"""``billiard-unfolding reproduce``: regenerate every figure of the paper and ``report.html``.

The figure scripts live in ``paper_repro/`` at the root of the repository (one thin script
per figure, each with ``main(out_dir, show=False)`` returning the numbers behind its figure);
pyproject.toml maps that folder into the package as ``billiard_unfolding.paper_repro``, so a
wheel carries them.  :func:`run_figures` imports and runs them, and
:func:`write_report` writes ``report.html`` (every figure with its caption, parameters and
numbers, plus the errata table of the derivations when ``billiard_unfolding.derivations``
is present) and ``report.json`` (the same numbers, machine-readable).
"""

from __future__ import annotations

import datetime as _dt
import html
import importlib.util
import json
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import click
import numpy as np

__all__ = ["FIGURES", "SETS", "SHAPE_FIGURES", "errata", "load_figure", "repro_dir", "reproduce", "run_figures",
           "write_report"]

#: The figure scripts of the paper, in the paper's order (file stems in ``paper_repro/``).
FIGURES = (
    "fig1_reflection",
    "fig2_reflected_tables",
    "fig3_unfolding",
    "fig4_four_table",
    "fig5_torus",
    "fig6_closed_loop",
)
#: The figures of the tables beyond the rectangle: the triangles that tile the plane, a 3-D box.
SHAPE_FIGURES = (
    "shapes_triangle_tilings",
    "shapes_triangle_tori",
    "shapes_triangle_tracking",
    "shapes_box3d_run",
)
#: ``reproduce --set NAME``: name -> (figure scripts, report title)
SETS: dict[str, tuple[tuple[str, ...], str]] = {
    "paper": (FIGURES, "Trajectory tracking in rectangular billiards by unfolding the billiard table: the figures"),
    "shapes": (SHAPE_FIGURES, "Beyond the rectangle: the triangles that tile the plane, and a 3-D box"),
    "all": (FIGURES + SHAPE_FIGURES, "The paper's figures and the tables beyond the rectangle"),
}


#: The package the repository's ``paper_repro/`` folder is mapped to (pyproject.toml).
SCRIPTS_PACKAGE = "billiard_unfolding.paper_repro"


def repro_dir() -> Path:
    """The figure scripts: the repository's ``paper_repro/``, installed as ``billiard_unfolding.paper_repro``."""
    from ._resources import resource_dir

    return resource_dir(SCRIPTS_PACKAGE, "the figure scripts")


def load_figure(name: str):
    """Import the figure script ``paper_repro/<name>.py`` and return the module."""
    if name not in FIGURES + SHAPE_FIGURES:
        raise ValueError(f"unknown figure {name!r}; valid names: {', '.join(FIGURES + SHAPE_FIGURES)}")
    path = repro_dir() / f"{name}.py"
    if not path.is_file():
        raise FileNotFoundError(f"figure script {path} is missing")
    mod_name = f"paper_repro.{name}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[mod_name]
        raise
    return mod


def run_figures(out_dir: str | Path, names: Iterable[str] | None = None,
                echo: Callable[[str], None] | None = print, **options) -> list[dict]:
    """Run the figure scripts into ``out_dir``; return their dicts (with ``"name"``, ``"seconds"``).

    ``options`` maps a figure name to keyword arguments of its ``main`` (e.g. a shorter horizon).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(FIGURES if names is None else names)
    results = []
    for i, name in enumerate(names, 1):
        mod = load_figure(name)
        t0 = time.perf_counter()
        res = dict(mod.main(out_dir, **options.get(name, {})))
        res["name"] = name
        res["seconds"] = time.perf_counter() - t0
        results.append(res)
        if echo is not None:
            echo(f"[{i}/{len(names)}] {res.get('figure', name)}: {name} -> "
                 f"{', '.join(res.get('files', []))} ({res['seconds']:.1f} s)")
    return results


def errata(shapes: bool = False) -> tuple[list | None, str]:
    """The derivations' claim results, or ``(None, reason)`` when they are not available.

    ``shapes``: also the claims of the tables beyond the rectangle (not claims of the paper).
    """
    try:
        from .derivations import run_claims, run_shape_claims
    except ImportError as exc:
        return None, f"billiard_unfolding.derivations is not available in this tree ({exc}); no errata table."
    try:
        res = run_claims()
        extra = run_shape_claims() if shapes else []
    except Exception as exc:  # a broken derivation must not lose the figures
        return None, f"the derivations failed to run: {type(exc).__name__}: {exc}"
    n_fail = sum(r.verdict == "fails" for r in res)
    note = f"{len(res)} claims checked with SymPy by billiard_unfolding.derivations: {n_fail} fail as printed."
    if extra:
        held = sum(c.verdict == "holds" for c in extra)
        note += (f" Then the {len(extra)} claims of the tables beyond the rectangle (not claims of the paper; "
                 f"billiard-unfolding verify --shapes): {held} hold.")
    return res + list(extra), note


# ---------------------------------------------------------------------- output
def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    return str(v)


def _kv_table(d: dict) -> str:
    rows = "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_fmt(v))}</td></tr>"
                   for k, v in d.items())
    return f"<table class='kv'>{rows}</table>"


_CSS = """
body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;line-height:1.4;color:#222}
img{max-width:100%;border:1px solid #ddd}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:90%}
th,td{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top}
table.kv th{background:#f4f4f4;font-weight:normal;white-space:nowrap}
.fails{color:#b00;font-weight:bold}.holds{color:#070}
.caption{background:#fafafa;border-left:3px solid #888;padding:.5em 1em}
"""


def write_report(out_dir: str | Path, results: list[dict], claims=None, claims_note: str = "",
                 total_seconds: float | None = None, title: str = SETS["paper"][1]) -> Path:
    """Write ``report.html`` and ``report.json`` in ``out_dir``; return the HTML path."""
    from . import __version__

    out_dir = Path(out_dir)
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        "<title>billiard-unfolding: paper figures</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>Regenerated by <code>billiard-unfolding reproduce</code> (version {html.escape(__version__)}) "
        f"on {stamp}" + (f" in {total_seconds:.1f} s" if total_seconds is not None else "") + ". "
        "Every number below comes from the toolkit (closed forms, the CasADi hybrid model, the "
        "analytic impact times); the paper's images are not available, so each figure shows "
        "what the text says it shows.</p>",
        "<p>Figures: " + ", ".join(f"<a href='#{html.escape(r['name'])}'>{html.escape(r.get('figure', ''))}</a>"
                                   for r in results) + ", <a href='#errata'>errata</a>.</p>",
    ]
    for r in results:
        files = r.get("files", [])
        parts.append(f"<h2 id='{html.escape(r['name'])}'>{html.escape(r.get('figure', r['name']))} "
                     f"<small>({html.escape(r['name'])}.py, {r['seconds']:.1f} s)</small></h2>")
        for f in files:
            if f.endswith(".png"):
                parts.append(f"<p><img src='{html.escape(f)}' alt='{html.escape(f)}'></p>")
        parts.append(f"<p class='caption'>{html.escape(r.get('caption', ''))}</p>")
        parts.append("<p>Files: " + ", ".join(f"<a href='{html.escape(f)}'>{html.escape(f)}</a>"
                                              for f in files) + "</p>")
        parts.append("<h3>Parameters</h3>" + _kv_table(r.get("parameters", {})))
        parts.append("<h3>Numbers</h3>" + _kv_table(r.get("numbers", {})))
    parts.append("<h2 id='errata'>Errata (derivations)</h2>")
    parts.append(f"<p>{html.escape(claims_note)}</p>")
    if claims:
        parts.append("<table><tr><th>claim</th><th>where</th><th>verdict</th><th>as printed</th>"
                     "<th>evidence</th><th>correction</th></tr>")
        for c in claims:
            parts.append(
                f"<tr><td>{html.escape(c.id)}</td><td>{html.escape(c.equation)}</td>"
                f"<td class='{html.escape(c.verdict)}'>{html.escape(c.verdict)}</td>"
                f"<td>{html.escape(c.statement)}</td><td>{html.escape(c.evidence)}</td>"
                f"<td>{html.escape(c.correction or '')}</td></tr>")
        parts.append("</table>")
    parts.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    payload = {
        "version": __version__,
        "figures": [_plain(r) for r in results],
        "errata": None if claims is None else [c.to_dict() for c in claims],
        "errata_note": claims_note,
    }
    (out_dir / "report.json").write_text(json.dumps(payload, indent=1), encoding="utf-8")
    return path


@click.command("reproduce")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default="out/paper",
              show_default=True, help="Folder for the PNG/PDF figures, report.html and report.json.")
@click.option("--set", "figure_set", type=click.Choice(list(SETS)), default="paper", show_default=True,
              help="paper: the paper's six figures; shapes: the triangles that tile the plane and a 3-D box; "
                   "all: both.")
def reproduce(out: Path, figure_set: str) -> None:
    """Regenerate every figure of the paper (PNG + PDF), report.html and report.json in --out.

    Example: billiard-unfolding reproduce --set shapes --out out/shapes
    """
    from .cli import check_out_dir

    check_out_dir(out)
    t0 = time.perf_counter()
    names, title = SETS[figure_set]
    try:
        results = run_figures(out, names, echo=click.echo)
    except FileNotFoundError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo("errata: running the derivations ...")
    claims, note = errata(shapes=figure_set != "paper")
    click.echo(f"errata: {note}")
    path = write_report(out, results, claims, note, time.perf_counter() - t0, title)
    click.echo(f"wrote {path} ({time.perf_counter() - t0:.1f} s in all)")
