"""For each triangle: controller (4) in closed loop (as Fig. 6), hybrid model and closed form."""

from pathlib import Path

from billiard_unfolding import shape_example
from billiard_unfolding.figures_data import TRACKING_GAINS, TRIANGLES, tracking_report, tracking_study
from billiard_unfolding.plotting import figure_tracking, save_figure


def main(out_dir, show=False, horizon=40.0, points=801, shapes=None):
    stem = Path(__file__).stem
    numbers, files = {}, []
    for name in shapes or TRIANGLES:
        sc = shape_example(name, gains=TRACKING_GAINS, horizon=horizon, points=points)
        st = tracking_study(sc)
        title = (f"{sc.table!r}: reference from {sc.reference.start.tolist()} with velocity "
                 f"{sc.reference.velocity.tolist()}, ball from {sc.q0.tolist()} with velocity {sc.dq0.tolist()},\n"
                 f"observer at 0, gains (l1, l2, k1, k2) = {TRACKING_GAINS} on each axis (eigenvalues -1, -2, -2, -3)")
        files += save_figure(figure_tracking(st, sc.table, title), out_dir, f"{stem}_{name}", show)
        numbers[name] = st["numbers"]
    caption = ("Controller (4) on each triangle, u = R^T a with a the observer-based PD law per unfolded "
               "axis: (a) ball and reference in P_inf, (b) the ball in P (CasADi hybrid model, one event per "
               "edge), (c) the force in P, (d) the errors (closed form solid, hybrid dotted) against the "
               "predicted rate -max Re(eigenvalues) = 1 (gains 3 2 5 6: a simple dominant eigenvalue).")
    return tracking_report("tracking", caption, horizon, points, numbers, files)


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
