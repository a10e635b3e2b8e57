"""
Beyond the rectangle: a triangle and a 3-D box
==============================================

The same controller on a table whose reflections tile the plane, the 30-60-90 triangle
with short leg 1: its copies, a straight line of the unfolded plane folded back into the
table, and controller (4) in closed loop (CasADi hybrid model, one event per edge,
checked against the closed form). Then a closed loop in the box 1 x 0.7 x 0.5.
"""

from pathlib import Path

import numpy as np
from billiard_unfolding import FreeBallReference, Scenario, Triangle306090, shape_example, simulate
from billiard_unfolding.figures_data import line_unfolding, tracking_study
from billiard_unfolding.plotting import figure_box_run, figure_tiling, figure_tracking, save_figure

out = Path("out") / "shapes"
table = Triangle306090(1.0)
print(table, "point group order", len(table.point_group()),
      "lattice basis b1, b2", table.lattice_basis.T.round(4).tolist())

# %%
# The tiling and a straight line
# ------------------------------
# A free ball is a straight line of the unfolded plane; folding it copy by copy gives the
# path in the table. The impacts come from a ray-casting billiard in P, independently.

unf = line_unfolding(table, [0.4, 0.2], [1.0, 0.55], 5.0)
print(len(unf["segments"]), "copies crossed;", len(unf["impacts"]), "impacts:",
      "".join(e for _, e in unf["impacts"]))
save_figure(figure_tiling(table, unf), out, "tiling_30_60_90")

# %%
# Closed loop
# -----------
# ``u = R^T a`` in the copy ``(R, c)``, ``a`` the observer-based PD law per unfolded axis.
# With gains (3, 2, 5, 6) on each axis the error dynamics have the eigenvalues -1, -2, -2,
# -3, so the errors decay at the rate 1.

scenario = Scenario(table, FreeBallReference(table, [0.4, 0.2], [0.5, 0.4]), gains=[3, 2, 5, 6], q0=[0.2, 0.5],
                    dq0=[1.0, -0.3], horizon=40.0, points=801)
study = tracking_study(scenario)
hy, ex = study["hybrid"], study["exact"]
print(f"{len(hy.impacts)} impacts; max |q_inf hybrid - closed form| = {study['max_dev']:.1e}; "
      f"rate predicted {study['rate']:.3f}, fitted {study['fit']['rate']:.4f}")
save_figure(figure_tracking(study, table), out, "tracking_30_60_90")

# %%
# A box in three dimensions
# -------------------------
# The rectangle's rules axis by axis; the quotient of the unfolded space is the 3-torus.

box = shape_example("box", gains=(3.0, 2.0, 5.0, 6.0), horizon=40.0, points=801)
study3 = tracking_study(box)
print(f"{box.table!r}: {len(study3['hybrid'].impacts)} impacts, max deviation {study3['max_dev']:.1e}")
r = simulate(box, method="exact")
print("final |q - y| =", float(np.round(r.tracking_error[-1], 16)))
save_figure(figure_box_run(study3, box.table), out, "box3d")
