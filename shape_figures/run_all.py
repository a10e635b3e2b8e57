"""Run every figure script of this folder into OUT (default out/shapes), then write report.html.

``python -m shape_figures.run_all [OUT]`` from the repository root: the PNG/PDF figures, and
``report.html`` / ``report.json`` (each figure with its caption, parameters and numbers, then
the SymPy claims of the new tables) written by :func:`billiard_unfolding.repro.write_report`.
"""

import importlib
import re
import sys
import time
from pathlib import Path

SCRIPTS = ("triangle_tilings", "triangle_tori", "triangle_tracking", "box3d_run")


def main(out_dir="out/shapes", show=False, report=True):
    from billiard_unfolding.derivations import run_shape_claims
    from billiard_unfolding.repro import write_report

    out_dir = Path(out_dir)
    results, t_all = [], time.perf_counter()
    for name in SCRIPTS:
        t0 = time.perf_counter()
        res = importlib.import_module(f"shape_figures.{name}").main(out_dir, show=show)
        res.update(name=name, seconds=time.perf_counter() - t0)
        results.append(res)
        print(f"{name}: {res['seconds']:.1f} s")
    if report:
        claims = run_shape_claims()
        held = sum(c.verdict == "holds" for c in claims)
        note = (f"Not claims of the paper: the {len(claims)} SymPy claims of the tables beyond the rectangle "
                f"(billiard-unfolding verify --shapes); {held} hold.")
        path = write_report(out_dir, results, claims, note, time.perf_counter() - t_all)
        # the shared writer titles the page for the paper's figures: retitle it for these
        text = re.sub(r"<h1>.*?</h1>", "<h1>Beyond the rectangle: the triangles that tile the plane, and a 3-D "
                      "box</h1>", path.read_text(encoding="utf-8"), count=1)
        text = text.replace("<title>billiard-unfolding: paper figures</title>",
                            "<title>billiard-unfolding: tables beyond the rectangle</title>")
        text = text.replace("<code>billiard-unfolding reproduce</code>", "<code>python -m shape_figures.run_all</code>")
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path}")
    return results


if __name__ == "__main__":
    main(*(sys.argv[1:2] or ["out/shapes"]), show=True)
