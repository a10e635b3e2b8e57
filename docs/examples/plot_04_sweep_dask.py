"""
Run a sweep on a LocalCluster and on a running scheduler
========================================================

A sweep spec is a grid and/or a seeded random sample of scenarios
(:class:`~billiard_unfolding.studies.SweepSpec`, or a TOML file for
``billiard-unfolding sweep``). :func:`~billiard_unfolding.studies.run_sweep` runs it on
``dask.distributed``: on a LocalCluster it starts by default, or on any running scheduler
given by its address (``--scheduler tcp://host:8786`` on the command line). Both give the
same table.

Dask starts its worker processes by importing this script again, so the work runs under
``if __name__ == "__main__":`` (as in any script that starts a LocalCluster); the functions
above the guards are what the workers import.
"""

from pathlib import Path

from billiard_unfolding.studies import SweepSpec, run_sweep
from billiard_unfolding.studies.plots import plot_convergence_vs
from dask.distributed import LocalCluster

out = Path("out") / "sweep"
spec = SweepSpec.from_dict({
    "sweep": {"seed": 7, "samples": 4, "batch_size": 6},
    "base": {"horizon": 40.0, "points": 401, "copy": [0, 0]},
    "grid": {"restitution": [1.0, 0.9], "sampling_period": [0.0, 0.05]},
    "random": {"ball": [[0.0, 3.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, 1.0]]},
}, name="example")

if __name__ == "__main__":
    local = run_sweep(spec, out / "local", workers=2, fresh=True, progress=False)
    print(local.table[["e", "h", "q1", "q2", "method", "converged", "t_conv", "final_error"]].round(4).to_string())

# %%
# A running scheduler
# -------------------
# Here a scheduler is started in this process to stand for a cluster that runs elsewhere;
# ``run_sweep`` only needs its address. Only the client writes the output directory.


def on_a_scheduler():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        return run_sweep(spec, out / "remote", scheduler=cluster.scheduler_address, fresh=True, progress=False)


if __name__ == "__main__":
    remote = on_a_scheduler()
    print("same table on both:", local.table.drop(columns=["error"]).equals(remote.table.drop(columns=["error"])))

# %%
# The figure draws one line per value of the other swept parameters: runs with e < 1
# never reach the tolerance (Remark 3), so pooling them with e = 1 would hide both.

if __name__ == "__main__":
    print("wrote", plot_convergence_vs(local.table, "h", out / "convergence_vs_h.png", "sampling period h"))
