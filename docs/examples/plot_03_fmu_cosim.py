"""
Build the FMUs and co-simulate them in fmpy
===========================================

``billiard-unfolding fmu build`` compiles the controller (4) and the billiard plant into
FMI 2.0 and 3.0 FMUs (Model Exchange and Co-Simulation) from C that CasADi generates from
the same Functions the Python side evaluates. Here they are built, validated with fmpy,
and connected in closed loop at a communication step of 0.01 s; the run is compared with
the continuous-time closed loop. (Needs a C compiler.)
"""

from pathlib import Path

import numpy as np
from billiard_unfolding import paper_example, simulate
from billiard_unfolding.cosim import cosimulate
from billiard_unfolding.fmu import build_all
from billiard_unfolding.plotting import plot_run
from fmpy import read_model_description
from fmpy.validation import validate_fmu

out = Path("out") / "fmu"
fmus = build_all(out)
for (version, name), path in sorted(fmus.items()):
    md = read_model_description(path)
    print(f"FMI {version}  {name:20s} {len(md.modelVariables):3d} variables, "
          f"validate_fmu problems: {len(validate_fmu(str(path)))}")

# %%
# Closed loop: controller FMU and plant FMU, stepped by ``cosimulate`` through fmpy
# (the force is held over each step). The paper's example from ``P_00``:

scenario = paper_example(copy=(0, 0), horizon=40.0, points=401)
cs = cosimulate(scenario, step=0.01, fmi=2, plant="fmu", fmu_dir=out)
ct = simulate(scenario, method="exact")
for key, value in cs.summary().items():
    print(f"{key:26s} {value:.3g}" if isinstance(value, float) else f"{key:26s} {value}")
print(f"max |q_inf(cosim) - q_inf(continuous)| = {np.max(np.abs(cs.q_inf - ct.q_inf)):.3f}  (order h, ZOH)")
print("wrote", plot_run(cs, out / "cosim.png"))
