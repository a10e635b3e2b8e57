"""Studies beyond the paper: robustness sweeps on Dask and a controller comparison.

* :func:`simulate_sampled` - the closed loop with a sampled-data controller (zero-order
  hold, noisy position samples, saturation, restitution e <= 1);
* :mod:`.controllers` - the unfolding controller (4), the naive controller in P and the
  mirror-based controller of Forni, Teel and Zaccarian (2013), all sampled;
* :class:`SweepSpec` - a TOML sweep specification (grid and/or seeded random sample);
* :func:`run_scenario`, :func:`run_sweep` - one scenario's metrics, a whole sweep on
  ``dask.distributed`` with resumable part files;
* :func:`metrics` - converged, convergence time, final error, peak ``|u|``, impact count.

The command line is ``billiard-unfolding sweep SPEC.toml`` and ``billiard-unfolding compare``.
"""

from __future__ import annotations

from .controllers import CONTROLLERS, make_controller
from .engine import SweepRun, run_batch, run_scenario, run_sweep
from .metrics import TOLERANCE, metrics
from .sampled import simulate_sampled
from .spec import SweepSpec, load_spec

__all__ = ["CONTROLLERS", "TOLERANCE", "SweepRun", "SweepSpec", "load_spec", "make_controller", "metrics",
           "run_batch", "run_scenario", "run_sweep", "simulate_sampled"]
