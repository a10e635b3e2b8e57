"""Fig. 1: the angle of incidence equals the angle of reflection (hybrid plant, one impact)."""

from pathlib import Path

from billiard_unfolding.figures_data import reflection_example
from billiard_unfolding.plotting import figure_reflection, save_figure


def main(out_dir, show=False):
    r = reflection_example()
    files = save_figure(figure_reflection(r), out_dir, Path(__file__).stem, show)
    return {
        "figure": "Fig. 1",
        "caption": "The angles of incidence and of reflection are equal. A free ball in the table "
                   f"P = [0, {r.table.L1:g}] x [0, {r.table.L2:g}] simulated by the CasADi hybrid plant "
                   f"(impacts as integrator events): the impact on edge {r.edge} at t = {r.time:.6g} "
                   "flips the normal velocity component and keeps the tangential one (1a).",
        "parameters": {"table": (r.table.L1, r.table.L2), "q0": r.q[0].tolist(), "dq0": r.v_before.tolist()},
        "numbers": {"impact time": r.time, "edge": r.edge, "v before": r.v_before.tolist(),
                    "v after": r.v_after.tolist(), "incidence (deg)": r.incidence,
                    "reflection (deg)": r.reflection},
        "files": [f.name for f in files],
    }


if __name__ == "__main__":
    print(main(Path("out/paper"), show=True))
