"""For each triangle: the tiled plane with a straight line, and its fold back into the table (as Figs. 2-3)."""

from pathlib import Path

from billiard_unfolding.figures_data import LINES, line_unfolding, shape_lines
from billiard_unfolding.plotting import figure_tiling, save_figure


def main(out_dir, show=False, shapes=None):
    stem = Path(__file__).stem
    numbers, files = {}, []
    for name, tab, q0, v, T in shape_lines(shapes):
        unf = line_unfolding(tab, q0, v, T)
        fig = figure_tiling(tab, unf, title=f"{tab!r}: the line from {q0} with velocity {v}, 0 <= t <= {T}")
        files += save_figure(fig, out_dir, f"{stem}_{name}", show)
        numbers[name] = {"copies crossed": len(unf["segments"]), "impacts (ray cast in P)": len(unf["impacts"]),
                         "edges hit": "".join(e for _, e in unf["impacts"])}
    caption = ("For each triangle that tiles the plane by reflections: (a) the copies of P in P_inf "
               "(light blue: R a rotation, orange: a reflection), the table P bold, and a straight line of P_inf "
               "coloured by the copy it crosses; (b) the same line folded back into P, segment by segment in the "
               "same colours, with the impacts (ray cast in P, independently of the fold) as dots. As Figs. 2-3.")
    return {"figure": "tilings", "caption": caption, "parameters": {k: {"start": v[0], "velocity": v[1], "T": v[2]}
                                                                   for k, v in LINES.items()},
            "numbers": numbers, "files": [f.name for f in files]}


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
