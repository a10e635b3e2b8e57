"""A closed loop in the 3-D box Box(1, 0.7, 0.5): the ball in the box and the errors."""

from pathlib import Path

from billiard_unfolding import shape_example
from billiard_unfolding.figures_data import TRACKING_GAINS, tracking_report, tracking_study
from billiard_unfolding.plotting import figure_box_run, save_figure


def main(out_dir, show=False, horizon=40.0, points=801):
    stem = Path(__file__).stem
    sc = shape_example("box", gains=TRACKING_GAINS, horizon=horizon, points=points)
    st = tracking_study(sc)
    files = save_figure(figure_box_run(st, sc.table, f"controller (4) in {sc.table!r}, gains {TRACKING_GAINS}"),
                        out_dir, stem, show)
    numbers = st["numbers"]
    caption = ("Controller (4) in the box [0, 1] x [0, 0.7] x [0, 0.5]: (a) the ball and the reference in "
               "the box (CasADi hybrid model, one event per face), (b) the errors (closed form, hybrid) and the "
               "hybrid - closed form deviation, against the predicted rate 1.")
    return tracking_report("box3d", caption, horizon, points, numbers, files)


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
