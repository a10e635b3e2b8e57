"""
Compare the three controllers
=============================

The unfolding controller (4), the same observer and PD law in P without unfolding
(``naive``) and the mirror-based controller of Forni, Teel and Zaccarian (``mirror``), all
sampled at h = 0.01 on the same random initial states. ``billiard-unfolding compare`` runs
the same comparison from the command line.

Dask starts its worker processes by importing this script again, so the work runs under
``if __name__ == "__main__":``.
"""

from pathlib import Path

from billiard_unfolding.studies import run_sweep
from billiard_unfolding.studies.cli import compare_spec
from billiard_unfolding.studies.metrics import compare_summary
from billiard_unfolding.studies.plots import plot_compare

out = Path("out") / "compare"
spec = compare_spec(samples=6, h=0.01, horizon=60.0)

if __name__ == "__main__":
    run = run_sweep(spec, out, workers=2, fresh=True, progress=False)
    summary = compare_summary(run.table)
    print(summary.round(3).to_string(index=False))
    print("wrote", plot_compare(run.table, out / "compare.png"))
