"""
Simulate your own table and read the result
===========================================

A 2.5 x 1.7 table, a free-ball reference of your choosing and a ball that starts at
``(0.3, 1.2)``: build the :class:`~billiard_unfolding.Scenario`, run the CasADi hybrid
model, read the impacts and the errors, and check the run against the closed form in the
unfolded plane.
"""

from pathlib import Path

import numpy as np
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, simulate
from billiard_unfolding.plotting import plot_run

out = Path("out") / "simulate"

table = Table(2.5, 1.7)
reference = FreeBallReference(table, start=[1.0, 0.5], velocity=[0.6, 0.35])
scenario = Scenario(
    table=table,
    reference=reference,
    gains=Gains(observer=(2, 1, 2, 1), controller=(2, 1, 2, 1)),
    q0=[0.3, 1.2],
    dq0=[0.9, -0.7],  # the ball starts in P_00 (copy0 defaults to (0, 0), Theorem 1)
    horizon=30.0,
    points=601,
)
result = simulate(scenario, method="hybrid")

# %%
# Reading the result
# ------------------
# :class:`~billiard_unfolding.SimulationResult` holds arrays on the output grid (``t``,
# ``q`` in P, ``q_inf`` unfolded, the reference ``y`` and ``y_inf``, the force ``u``, the
# observer state) and the list of impacts, each with its time, edge and velocities.

for key, value in result.summary().items():
    print(f"{key:26s} {value}")
for imp in result.impacts[:4]:
    print(f"t = {imp.time:7.4f}  edge {imp.edge}  v before {np.round(imp.v_before, 4)}  "
          f"after {np.round(imp.v_after, 4)}")
for t in (0.0, 10.0, 20.0, 30.0):
    k = int(np.searchsorted(result.t, t))
    print(f"t = {result.t[k]:4.1f}  |q - y| = {result.tracking_error[k]:.2e}")

# %%
# The same scenario in closed form
# --------------------------------
# In the unfolded plane the closed loop is linear; its closed-form solution is an
# independent check of the hybrid model, which located every impact as an integrator event.

exact = simulate(scenario, method="exact")
print(f"max |q_inf(hybrid) - q_inf(exact)| = {np.max(np.abs(result.q_inf - exact.q_inf)):.1e}")

# %%
# Saving and drawing
# ------------------
# ``save`` writes the command line's CSV columns (or every array to ``.npz``);
# :func:`~billiard_unfolding.plotting.plot_run` draws P_inf, P, the inputs and the errors.

print("wrote", result.save(out / "run.csv"))
print("wrote", plot_run(result, out / "run.png"))
