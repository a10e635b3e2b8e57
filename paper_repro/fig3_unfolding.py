"""Fig. 3: the straight line of Fig. 2 folded back into the table, segment by segment."""

from pathlib import Path

import numpy as np
from billiard_unfolding.figures_data import paper_line
from billiard_unfolding.plotting import figure_unfolding, save_figure


def main(out_dir, show=False):
    u = paper_line()
    files = save_figure(figure_unfolding(u), out_dir, Path(__file__).stem, show)
    counts = {u.labels[c]: len(u.folded_into(k)) for k, c in enumerate(u.copies)}
    segs = u.segments_in_table()
    inside = bool(np.all(u.table.contains(np.vstack(segs), tol=1e-12)))
    return {
        "figure": "Fig. 3",
        "caption": "Computation of the ball trajectory (unfolding read backwards). (a) The segment in G is "
                   "reflected about G's left edge into F, the two segments of F about its bottom edge into "
                   "E, and so on: G, F, E, C, B, A hold 1, 2, 3, 4, 5, 6 segments. (b) The 6 segments in A "
                   "are the ball's piecewise-linear path in P (Table.fold of the straight line), with the "
                   "impact edges and times (analytic, t = (k L_j - y0_j) / v_j).",
        "parameters": u.parameters,
        "numbers": {"segments per copy": counts, "segments in P": len(segs), "impact walls": u.walls,
                    "path stays in P": inside},
        "files": [f.name for f in files],
    }


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
