"""Fig. 2: the reflected tables A..G, their reference frames, a straight line with five impacts."""

from pathlib import Path

from billiard_unfolding.figures_data import copy_frame, paper_line
from billiard_unfolding.plotting import figure_reflected_tables, save_figure


def main(out_dir, show=False):
    u = paper_line()
    files = save_figure(figure_reflected_tables(u), out_dir, Path(__file__).stem, show)
    hand = {u.labels[c]: ("as A" if copy_frame(u.table, c)[2] > 0 else "mirrored") for c in u.labels}
    mirrored = ", ".join(k for k, v in sorted(hand.items()) if v == "mirrored")
    cells = ", ".join(f"{u.labels[c]} = P_{{{c[0]},{c[1]}}}" for c in u.labels)
    return {
        "figure": "Fig. 2",
        "caption": "The reflected billiard tables. The ball starts on the bottom edge of A and moves to the "
                   "top right; instead of reflecting the ball at each of its five impacts (black dots, "
                   "numbered) the table is reflected about the edge hit, so the trajectory continues "
                   f"straight through B, C, E, F and G; D completes the four-billiards block. {cells} "
                   "(P_{j1,j2} = [j1 L1, (j1+1) L1] x [j2 L2, (j2+1) L2]; the paper's sentence "
                   "'P_{0,0}, P_{0,1}, P_{1,1}, P_{1,0} are A, B, C, D' swaps the indices: B, reflected "
                   "about the right edge of A, is P_{1,0}). Red: the reference frame of A carried with each "
                   f"copy; it is mirrored (opposite handedness to A's) in {mirrored}, so A's frame and B's "
                   "cannot both be left-handed as the text says. Colours follow the orientation (A and F "
                   "yellow, B and G blue, D and E pink, C green).",
        "parameters": u.parameters,
        "numbers": {"impact count": len(u.impacts), "impact times": [round(t, 12) for t, _ in u.impacts],
                    "walls (in P)": u.walls, "copies visited": " -> ".join(u.labels[c] for c in u.copies),
                    "frame orientation": hand},
        "files": [f.name for f in files],
    }


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
