"""For each triangle: the torus P_inf / Lambda (|G0| copies) with the line of the tiling figure on it."""

from pathlib import Path

from billiard_unfolding.figures_data import line_unfolding, shape_lines, torus_curve
from billiard_unfolding.plotting import figure_shape_torus, save_figure


def main(out_dir, show=False, shapes=None):
    stem = Path(__file__).stem
    numbers, files = {}, []
    for name, tab, q0, v, T in shape_lines(shapes):
        unf = line_unfolding(tab, q0, v, 6 * T)
        tor = torus_curve(tab, unf["q_inf"])
        files += save_figure(figure_shape_torus(tor, start=tor["curve"][0]), out_dir, f"{stem}_{name}", show)
        numbers[name] = {"copies in the torus": tab.point_group_order, "R": tor["R"], "r": tor["r"],
                         "lattice basis b1, b2": tab.lattice_basis.T.round(6).tolist()}
    caption = ("The torus P_inf / Lambda of each triangle, made of |G0| = 6, 8, 12 copies: lattice "
               "coordinates s = B^-1 q, then the map (5) of the rectangle whose lattice is the image of Lambda "
               "(R = |b1|/pi, r = |b2|/(2 pi)), with the line of the tiling figure (six times longer) on it.")
    return {"figure": "tori", "caption": caption,
            "numbers": numbers, "files": [f.name for f in files]}


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
