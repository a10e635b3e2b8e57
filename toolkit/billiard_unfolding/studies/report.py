"""``report.html`` of a sweep: the counts, the convergence table per swept parameter, the figures.

Self-contained for reading offline: inline CSS, no script, and the figures as PNG files
beside it in the output directory (relative links), so the folder can be copied or zipped.
"""

from __future__ import annotations

import datetime as _dt
import html
from pathlib import Path

__all__ = ["write_sweep_report"]

_CSS = """
body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.4;color:#222}
img{max-width:100%;border:1px solid #ddd}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:90%}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f4f4f4}
code{background:#f4f4f4;padding:0 3px}
"""


def write_sweep_report(table, out_dir: str | Path, figures: list[Path] = (), title: str = "sweep",
                       columns: tuple[str, ...] = ("e", "h")) -> Path:
    """Write ``out_dir/report.html`` for a sweep ``table``; ``figures`` are PNGs in ``out_dir``.

    For each of ``columns`` that varies, a table from
    :func:`~billiard_unfolding.studies.metrics.convergence_by_group` (one row per value of it
    and of the other swept parameters).  Returns the path.
    """
    from .. import __version__
    from .metrics import convergence_by_group

    out_dir = Path(out_dir)
    esc = html.escape
    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'>",
             f"<title>billiard-unfolding: {esc(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Sweep <code>{esc(title)}</code></h1>",
             f"<p>billiard-unfolding {esc(__version__)}, {stamp}: {len(table)} scenarios. "
             "A run converges when <code>|q - y|</code> in P stays below the tolerance to the end of "
             "the horizon.</p>",
             "<h2>Runs by solver</h2><table><tr><th>method</th><th>runs</th><th>converged</th></tr>"]
    for method, g in table.groupby("method", sort=True):
        parts.append(f"<tr><td>{esc(str(method) or 'failed')}</td><td>{len(g)}</td>"
                     f"<td>{g['converged'].mean():.1%}</td></tr>")
    parts.append("</table>")
    bad = table[table["error"] != ""]
    if len(bad):
        parts.append(f"<p>{len(bad)} scenario(s) raised; first: sid {int(bad['sid'].iloc[0])}: "
                     f"{esc(str(bad['error'].iloc[0]))}</p>")
    for col in columns:
        if col in table and table[col].nunique() > 1:
            g = convergence_by_group(table, col)
            parts.append(f"<h2>Against <code>{esc(col)}</code></h2>")
            parts.append(g.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="-", border=0))
    for f in figures:
        name = Path(f).name
        parts.append(f"<h2>{esc(Path(name).stem)}</h2><p><img src='{esc(name)}' alt='{esc(name)}'></p>")
    parts.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
