"""Co-simulation through fmpy (controller FMU + plant FMU): tracking error vs communication step h.

For the paper's example and a user's own scenario (table 2.5 x 1.7, other gains, copy 0 0),
the largest tracking error in P over the last 10 s of a 60 s run, with the controller
FMU's observer discretised for the zero-order hold (``observer=0``, the default) and with
the continuous observer integrated with the sample held (``observer=1``, the FMU before),
next to the continuous loop (closed form).  Prints the table the README shows.
Run: ``.venv/bin/python bench/cosim_error_vs_h.py``.
"""

from __future__ import annotations

import numpy as np
from billiard_unfolding import FreeBallReference, Gains, Scenario, Table, paper_example, simulate_exact
from billiard_unfolding.cosim import cosimulate

STEPS = (0.05, 0.02, 0.01, 0.005, 0.002)


def user_scenario() -> Scenario:
    tab = Table(2.5, 1.7)
    return Scenario(tab, FreeBallReference(tab, [0.3, 1.2], [0.9, -0.7]), Gains((2, 1.5, 1.2, 0.8), (1.5, 1, 2, 1.3)),
                    q0=np.array([1.5, 0.4]), dq0=np.array([-0.5, 0.8]), copy0=(0, 0), horizon=60.0, points=601)


def main() -> None:
    cases = {"paper example": paper_example(horizon=60.0, points=601), "2.5 x 1.7, own gains": user_scenario()}
    print(f"{'scenario':22s} {'h':>6s} {'discrete (default)':>19s} {'hold':>10s}   continuous loop")
    for name, s in cases.items():
        ex = simulate_exact(s, impacts=False)
        late = ex.t >= 50.0
        cont = ex.tracking_error[late].max()
        for h in STEPS:
            e = {obs: cosimulate(s, step=h, observer=obs).tracking_error[late].max() for obs in ("discrete", "hold")}
            print(f"{name:22s} {h:6.3f} {e['discrete']:19.2e} {e['hold']:10.2e}   {cont:.1e}")


if __name__ == "__main__":
    main()
