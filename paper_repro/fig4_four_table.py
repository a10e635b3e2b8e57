"""Fig. 4: the four-billiards table P4 with the translated segments and dashed identifications."""

from pathlib import Path

import numpy as np
from billiard_unfolding.figures_data import paper_line
from billiard_unfolding.plotting import figure_four_table, save_figure


def main(out_dir, show=False):
    u = paper_line()
    files = save_figure(figure_four_table(u), out_dir, Path(__file__).stem, show)
    pieces, jumps = u.four_table()
    moves = {k: f"onto {v[0]}, shift {v[1].tolist()}" for k, v in u.four_translations().items()}
    # the pieces obtained by mod(q_inf, 2L) must be the translated copy segments
    mod_ok = bool(np.allclose(np.vstack(pieces)[[0, -1]], u.table.to_four(u.y_inf([0.0, u.t_end])),
                              atol=1e-12))
    return {
        "figure": "Fig. 4",
        "caption": "The four-billiards table P4 = P_{0,0} u P_{1,0} u P_{1,1} u P_{0,1} (A, B, C, D). The "
                   "segments in E, F, G are translated (mod 2L, Table.to_four) onto D, A, B, which have the "
                   "same orientation; each segment is numbered as in Fig. 3 with its source -> target "
                   "copy. Where the line leaves P4 (open circle) it re-enters at the opposite point (dot): "
                   "horizontal dashed segments join right/left exits, vertical ones top/bottom exits.",
        "parameters": u.parameters,
        "numbers": {"translations": moves, "dashed identifications": len(jumps),
                    "horizontal / vertical": (sum(a == 0 for *_, a in jumps), sum(a == 1 for *_, a in jumps)),
                    "pieces in P4": len(pieces), "ends agree with mod(q_inf, 2L)": mod_ok},
        "files": [f.name for f in files],
    }


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
